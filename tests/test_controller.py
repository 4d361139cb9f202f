"""The composed controllers against closed forms and residuals of their closed loops."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from constrained_control.control.bounds import RegressorBound
from constrained_control.control.controller import ComputedTorqueController, MnifController
from constrained_control.control.gains import gains_from_paper
from constrained_control.control.robust import BoundaryLayer, RobustTerm
from constrained_control.experiment import load_experiment
from constrained_control.scenario import load_scenario
from constrained_control.trajectory import CosineReference, ForceProfile, TaskReference
from constrained_control.verify import solve_kkt, tangent_velocity

from conftest import ROBOTS

A0, B0, C0, G = 0.8, 0.2, 0.4, 9.8


def paper_controller(robust=True):
    s = load_scenario(ROBOTS / "two_link" / "paper.toml")
    ref = TaskReference(
        CosineReference(np.array([-np.pi / 2]), np.array([0.9]), 1.26),
        ForceProfile(np.array([10.0])),
    )
    gains = gains_from_paper(1.0, 5.0, 20.0, p=1)
    rt = RobustTerm(11.0, 0.1, BoundaryLayer("constant")) if robust else None
    c = MnifController(s.dynamics, ref, gains, 20.0, rt, 1000.0)
    c.reset(s.q0)
    return s, c


def test_paper_arm_torque_equals_section_iv_closed_form():
    """τ on the paper's arm from eqs. (20), (25), (36), (53), (62) written out by hand."""
    _, c = paper_controller()
    q10 = np.pi / 2  # Ω(x2) for r = √2
    rng = np.random.default_rng(0)
    integral = 0.0
    for k in range(20):
        t = 0.37 * k
        x2 = -np.pi / 2 + 0.9 * (1 - np.cos(1.26 * t)) + 0.05 * rng.normal()
        xd2 = 0.9 * 1.26 * np.sin(1.26 * t) + 0.1 * rng.normal()
        q = np.array([x2, q10])
        v = np.array([xd2, 0.0])
        lam = 10.0 + rng.normal()
        tau = c.step(t, q, v, np.array([lam])).tau
        # the paper's closed forms (Section V) with (a, b, c) = nominal
        x2d = -np.pi / 2 + 0.9 * (1 - np.cos(1.26 * t))
        xd2d = 0.9 * 1.26 * np.sin(1.26 * t)
        xdd2d = 0.9 * 1.26**2 * np.cos(1.26 * t)
        xt, xtd = x2 - x2d, xd2 - xd2d
        M2 = A0 + B0 + 2 * C0 * np.cos(q10)
        G2 = A0 * G * np.cos(x2) + C0 * G * np.cos(q10 + x2)
        r = 1.0 * xtd + 5.0 * xt
        tau21 = -20.0 * r
        mu = 11.0 * abs(r)
        tau22 = -11.0 * np.sign(r) if mu > 0.1 else -11.0 * (11.0 * r) / 0.1
        u2 = M2 * (xdd2d - 5.0 * xtd) + 0.0 * (xd2d - 5.0 * xt) + G2 + (tau21 + tau22)
        integral += (10.0 - lam) * 1e-3
        J1 = -np.sin(q10) / np.sqrt(2.0)  # -l1 l2 sin(qe) / r
        M1 = B0 + C0 * np.cos(q10)
        C1 = C0 * xd2d * np.sin(q10)  # C1*(x2, ẋ2d)
        G1d = C0 * G * np.cos(q10 + x2d)  # G1*(x2d)
        u1 = J1 * (-10.0 - 20.0 * integral) + M1 * xdd2d + C1 * xd2d + G1d
        np.testing.assert_allclose(tau, [u2, u1], rtol=1e-10, atol=1e-10)


def random_task(spec, seed):
    """(scenario, dynamics, partition, reference, gains, rng): a cosine of random amplitudes on
    the position coordinates from x2(q0), λd = 7 N, random diagonal Γ and R⁻¹, α = 1.5."""
    s = load_scenario(ROBOTS / spec)
    dyn = s.dynamics
    p = dyn.n - dyn.m
    rng = np.random.default_rng(seed)
    part = dyn.ensure_partition(s.q0)
    x20 = s.q0.take(part.p_idx)
    ref = TaskReference(
        CosineReference(x20, 0.2 * rng.normal(size=p), 1.3), ForceProfile(np.full(dyn.m, 7.0))
    )
    gains = gains_from_paper(1.5, np.diag(rng.uniform(2, 6, p)), np.diag(rng.uniform(3, 9, p)))
    return s, dyn, part, ref, gains, rng


def state_near(dyn, q0, part, sample, rng, dx, dv):
    """(q, v, ẋ2) on the manifold near the reference sample: x2 = x2d + dx·N(0, 1), ẋ2 = ẋ2d +
    dv·N(0, 1), q = Ω(x2) from q0 and v = T2 ẋ2."""
    p = sample.x.size
    q = q0.copy()
    q[part.p_idx] = sample.x + dx * rng.normal(size=p)
    q = dyn.solve_omega(q).q
    xd2 = sample.xd + dv * rng.normal(size=p)
    return q, tangent_velocity(dyn, q, xd2), xd2


@pytest.mark.filterwarnings("ignore::constrained_control.control.controller.ChatteringWarning")
@pytest.mark.parametrize("metric", ["euclidean", "inertia"])
@pytest.mark.parametrize("spec", ["ur5_sphere.toml", "panda_plane.toml", "ur5_line.toml"])
def test_closed_loop_identities_on_the_nominal_model(spec, metric):
    """Apply τ to the nominal model's KKT dynamics: M2* ṙ + C2* r = τ21 + τ22 and, on the
    reference, λ = λd + Kλ ∫λ̃ (eqs. 21, 36-37 with w = 0). For the inertia-weighted layer
    τ22 = −ρ̂ M2* r / max(‖r‖_M, ε/ρ̂) with ρ̂ = ρ √tr(M2*⁻¹), M2* from the reduced model at the
    state: the loop's term, read back through the physics."""
    s, dyn, part, ref, gains, rng = random_task(spec, 1)
    rt = RobustTerm(4.0, 0.5, BoundaryLayer("constant"), metric)
    c = MnifController(dyn, ref, gains, 15.0, rt, 1000.0)
    c.reset(s.q0)
    model = s.robot.model
    for k in range(10):
        t = 0.21 * k
        sample = ref.motion.sample(t)
        q, v, xd2 = state_near(dyn, s.q0, part, sample, rng, 0.02, 0.05)
        lam = rng.normal(size=dyn.m)
        out = c.step(t, q, v, lam)
        terms = dyn.compute(q, v)
        kkt = solve_kkt(model, q, v, out.tau, terms.constraint.J, terms.constraint.gamma)
        xdd2 = kkt.qdd.take(part.p_idx)
        xt, xtd = q.take(part.p_idx) - sample.x, xd2 - sample.xd
        r = gains.alpha * xtd + gains.T12 @ xt
        rdot = gains.alpha * (xdd2 - sample.xdd) + gains.T12 @ xtd
        tau21 = -gains.Rinv @ r
        if metric == "inertia":
            M2 = 0.5 * (terms.M2 + terms.M2.T)
            rho_hat = 4.0 * np.sqrt(np.trace(np.linalg.inv(M2)))
            assert out.rho == pytest.approx(rho_hat, rel=1e-12)
            tau22 = rt(t, r, rho_hat, M2)
        else:
            tau22 = rt(t, r)
        resid = terms.M2 @ rdot + terms.C2 @ r - (tau21 + tau22)
        assert np.max(np.abs(resid)) <= 1e-9 * (1 + np.max(np.abs(out.tau)))
    # on the reference exactly (zero error), the force equation gives λ = λd + Kλ I
    t = 0.5
    sample = ref.motion.sample(t)
    q = s.q0.copy()
    q[part.p_idx] = sample.x
    q = dyn.solve_omega(q).q
    v = tangent_velocity(dyn, q, sample.xd)
    before = c.integral.copy()
    lam_meas = np.full(dyn.m, 3.0)
    out = c.step(t, q, v, lam_meas)
    integral = before + (out.lam_d - lam_meas) * c.dt
    terms = dyn.compute(q, v)
    kkt = solve_kkt(model, q, v, out.tau, terms.constraint.J, terms.constraint.gamma)
    np.testing.assert_allclose(kkt.lam, out.lam_d + 15.0 * integral, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(kkt.qdd.take(part.p_idx), sample.xdd, atol=1e-8)


def test_computed_torque_baseline_closed_loop():
    """On the nominal model: ẍ̃2 + Kd ẋ̃2 + Kp x̃2 = 0 and λ = λd."""
    s = load_scenario(ROBOTS / "ur5_sphere.toml")
    dyn = s.dynamics
    p = dyn.n - dyn.m
    part = dyn.ensure_partition(s.q0)
    ref = TaskReference(
        CosineReference(s.q0.take(part.p_idx), np.full(p, 0.1), 1.0), ForceProfile(np.array([5.0]))
    )
    c = ComputedTorqueController(dyn, ref, kp=50.0, kd=12.0)
    c.reset(s.q0)
    rng = np.random.default_rng(2)
    q = s.q0.copy()
    q[part.p_idx] += 0.03 * rng.normal(size=p)
    q = dyn.solve_omega(q).q
    v = tangent_velocity(dyn, q, 0.1 * rng.normal(size=p))
    t = 0.4
    out = c.step(t, q, v, np.zeros(1))
    terms = dyn.compute(q, v)
    kkt = solve_kkt(s.robot.model, q, v, out.tau, terms.constraint.J, terms.constraint.gamma)
    sample = ref.motion.sample(t)
    e = q.take(part.p_idx) - sample.x
    ed = v.take(part.p_idx) - sample.xd
    edd = kkt.qdd.take(part.p_idx) - sample.xdd
    np.testing.assert_allclose(edd + 12.0 * ed + 50.0 * e, 0.0, atol=1e-9)
    # on the reference the force feed-forward is exact
    q2 = s.q0.copy()
    q2[part.p_idx] = sample.x
    q2 = dyn.solve_omega(q2).q
    v2 = tangent_velocity(dyn, q2, sample.xd)
    out = c.step(t, q2, v2, np.zeros(1))
    terms = dyn.compute(q2, v2)
    kkt = solve_kkt(s.robot.model, q2, v2, out.tau, terms.constraint.J, terms.constraint.gamma)
    np.testing.assert_allclose(kkt.lam, [5.0], atol=1e-8)


def test_chattering_is_predicted_only_below_the_sampled_limit():
    """φ = e^(−t), ε = 0.1, ρ = 11, Δt = 1 ms, M2* = 1: chatter from t = ln(0.1 / 0.0605)."""
    from constrained_control.control.controller import ChatteringWarning

    s = load_scenario(ROBOTS / "two_link" / "paper.toml")
    ref = TaskReference(
        CosineReference(np.array([-np.pi / 2]), np.array([0.0]), 1.0), ForceProfile(np.zeros(1))
    )
    gains = gains_from_paper(1.0, 5.0, 20.0, p=1)
    c = MnifController(
        s.dynamics, ref, gains, 20.0, RobustTerm(11.0, 0.1, BoundaryLayer("exponential")), 1000.0
    )
    c.reset(s.q0)
    expected = np.log(0.1 / (11.0**2 * 1e-3 / 2.0))
    with pytest.warns(ChatteringWarning, match="chatter"):
        for k in range(1000):
            c.step(k * 1e-3, s.q0, np.zeros(2), np.zeros(1))
    assert c.chattering_time == pytest.approx(expected, abs=1.1e-3)
    quiet = MnifController(
        s.dynamics, ref, gains, 20.0, RobustTerm(11.0, 0.1, BoundaryLayer("constant")), 1000.0
    )
    quiet.reset(s.q0)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", ChatteringWarning)
        for k in range(1000):
            quiet.step(k * 1e-3, s.q0, np.zeros(2), np.zeros(1))
    assert quiet.chattering_time is None


@pytest.mark.parametrize("metric", ["euclidean", "inertia"])
@pytest.mark.parametrize("spec", ["ur5_sphere.toml", "panda_plane.toml", "xarm7_table.toml"])
def test_online_rho_bounds_the_true_uncertainty(spec, metric):
    """‖w‖ = α‖T2ᵀ(p − (τ_true − τ_nominal))‖ ≤ ρ at random states and accelerations; for the
    inertia-weighted layer ‖w‖_{M⁻¹} = ‖L⁻¹w‖ ≤ ρ̂ (M2* = L Lᵀ). τ_true − τ_nominal is
    Pinocchio's RNEA on the two models, not the regressor the bound is built from."""
    exp = load_experiment(ROBOTS / spec)
    bound = exp.controller.rho_bound
    assert isinstance(bound, RegressorBound)
    nominal, true = exp.scenario.robot.model, exp.plant.robot.model
    dn, dt_ = nominal.createData(), true.createData()
    dyn = exp.controller.dynamics
    rng = np.random.default_rng(3)
    worst, used = 0.0, 0
    for _ in range(50):
        rep = dyn.solve_omega(exp.scenario.q0 + 0.1 * rng.normal(size=dyn.n))
        if not rep.converged:  # q2 with no Ω(q2) nearby: not a state of the constrained robot
            continue
        used += 1
        q = rep.q
        v = tangent_velocity(dyn, q, rng.normal(size=dyn.n - dyn.m))
        a = rng.normal(size=dyn.n) * 3
        terms = dyn.compute(q, v)
        M2 = 0.5 * (terms.M2 + terms.M2.T) if metric == "inertia" else None
        rho = bound.compute(nominal, dn, q, v, a, terms.T2, M2)
        mismatch = pin.rnea(true, dt_, q, v, a) - pin.rnea(nominal, dn, q, v, a)
        p = exp.plant.disturbance.torque(rng.uniform(0, 5))
        if p is None:  # kind = "none"
            p = np.zeros(dyn.n)
        w = exp.controller.gains.alpha * (terms.T2.T @ (p - mismatch))
        if M2 is not None:
            w = np.linalg.solve(np.linalg.cholesky(M2), w)
        worst = max(worst, float(np.linalg.norm(w)) / rho)
    print(spec, "max |w| / rho", worst, "states", used)
    assert used >= 40
    assert 0.05 < worst <= 1.0  # a real, not vacuous, bound


@pytest.mark.filterwarnings("ignore::constrained_control.control.controller.ChatteringWarning")
@pytest.mark.parametrize("law", ["mnif", "computed_torque"])
@pytest.mark.parametrize("spec", ["ur5_sphere.toml", "panda_plane.toml", "ur5_line.toml"])
def test_commanded_feedforward_makes_the_force_loop_exact_off_the_reference(spec, law):
    """With force_feedforward = "commanded" the nominal KKT multipliers are λd + Kλ ∫λ̃ (mnif)
    or λd (computed torque) at states off the reference, tracking errors and all: the force
    equation (9) is fed the acceleration the motion law commands. With the paper's "desired"
    feed-forward they are off by J1⁻ᵀ M1*(ẍ2 − ẍ2d) (measured there: up to tens of N)."""
    s, dyn, part, ref, gains, rng = random_task(spec, 4)
    model = s.robot.model

    def make(feedforward):
        if law == "mnif":
            rt = RobustTerm(4.0, 0.5, BoundaryLayer("constant"), "inertia")
            return MnifController(dyn, ref, gains, 15.0, rt, 1000.0, force_feedforward=feedforward)
        return ComputedTorqueController(dyn, ref, 80.0, 15.0, force_feedforward=feedforward)

    commanded, desired = make("commanded"), make("desired")
    commanded.reset(s.q0)
    desired.reset(s.q0)
    off = 0.0
    for k in range(8):
        t = 0.17 * k
        sample = ref.motion.sample(t)
        q, v, _ = state_near(dyn, s.q0, part, sample, rng, 0.03, 0.1)
        lam = rng.normal(size=dyn.m)
        terms = dyn.compute(q, v)
        J, gamma = terms.constraint.J, terms.constraint.gamma
        before = commanded.integral.copy() if law == "mnif" else np.zeros(dyn.m)
        out = commanded.step(t, q, v, lam)
        kkt = solve_kkt(model, q, v, out.tau, J, gamma)
        expected = out.lam_d.copy()
        if law == "mnif":
            expected += 15.0 * (before + (out.lam_d - lam) * commanded.dt)
        np.testing.assert_allclose(kkt.lam, expected, rtol=1e-8, atol=1e-7)
        paper = solve_kkt(model, q, v, desired.step(t, q, v, lam).tau, J, gamma)
        off = max(off, float(np.abs(paper.lam - expected).max()))
    assert off > 0.1  # the paper's feed-forward leaks the motion error into λ
