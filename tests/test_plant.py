"""The truth plant, held to the physics for every registered surface kind.

- its KKT solve against ``pin.forwardDynamics`` (Pinocchio's own factorisation) and its
  constraint rows, taken from the parent joints' kinematics, against the frame-level rows of
  ``ConstraintSet``;
- a closed loop on the UR5 per kind (the six built-in kinds and the example's ellipsoid): every
  logged state lies on Φ = 0, evaluated independently (Pinocchio's frame placement and the
  surface's value only), and control periods picked from the log are re-integrated by an
  independent integrator (scipy's RK45 on a KKT system built from ``pin.crba``, ``pin.rnea``
  and finite differences of Φ alone, with the same Baumgarte term and disturbance), landing on
  the next logged state.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from constrained_control import ConstraintSet, FrameConstraint
from constrained_control.scenario import Scenario
from constrained_control.simulation.plant import Disturbance, TruthPlant

from conftest import ARMS, SURFACE_KINDS, frame_position, make_surface

OFFSET = (0.02, -0.01, 0.08)  # a tool point away from the frame origin


def _tool_point(robot, frame, q, offset=OFFSET):
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return data.oMf[robot.model.getFrameId(frame)].act(np.asarray(offset, dtype=float))


@pytest.mark.parametrize("kind", SURFACE_KINDS)
def test_plant_matches_pinocchio_and_the_frame_rows(arm, kind):
    robot, frame, qa = arm
    rng = np.random.default_rng(5)
    surface = make_surface(kind, _tool_point(robot, frame, qa), rng)
    check_plant_against_pinocchio(robot, [FrameConstraint(frame, surface, OFFSET)], qa, rng, 5)


def check_plant_against_pinocchio(robot, cons, qa, rng, samples: int) -> None:
    """The plant with a sine disturbance and Baumgarte 15 rad/s at random states near qa: its
    J, γ and Φ against ConstraintSet's, its q̈ and λ against pin.forwardDynamics with the
    Baumgarte drift γ + 2·15 J v + 15² Φ, its tangency against max |J v|."""
    dist = Disturbance.build("sine", robot.nv, 0.3, 0.2, 0.7, 0.4)
    plant = TruthPlant(robot, cons, dist, baumgarte=15.0)
    cs = ConstraintSet(robot, cons)
    model = robot.model
    for _ in range(samples):
        q = pin.integrate(model, qa, 0.05 * rng.normal(size=model.nv))
        v = rng.normal(size=model.nv)
        tau = rng.normal(size=model.nv) * 3.0
        t = float(rng.uniform(0, 2))
        ev = plant.evaluate(t, q, v, tau)
        terms = cs.compute_all(q, v)
        np.testing.assert_allclose(plant.arrays.cw.J, terms.J, atol=1e-12)
        np.testing.assert_allclose(plant.arrays.cw.gamma, terms.gamma, atol=1e-10)
        np.testing.assert_allclose(ev.phi, terms.phi, atol=1e-14)
        drift = terms.gamma + 30.0 * (terms.J @ v) + 225.0 * terms.phi
        data = model.createData()
        qdd = pin.forwardDynamics(model, data, q, v, tau + dist.torque(t), terms.J, drift)
        np.testing.assert_allclose(ev.qdd, qdd, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(ev.lam, data.lambda_c, rtol=1e-10, atol=1e-10)
        assert ev.tangency == pytest.approx(np.max(np.abs(terms.J @ v)), rel=1e-12)


def _spec(kind: str) -> tuple[dict, np.ndarray]:
    """A closed-loop scenario on the UR5 with the tool point on a surface of ``kind``."""
    example, locked, frame, qa = ARMS["ur5"]
    from constrained_control import load_robot

    robot = load_robot(example=example, locked_joints=locked)
    surface = make_surface(kind, frame_position(robot, frame, qa), np.random.default_rng(8))
    p = robot.nv - surface.rows
    spec = {
        "robot": {"example": example},
        "constraint": [{"frame": frame, "surface": kind, **surface.values.model_dump()}],
        "initial": {"q": qa.tolist()},
        "trajectory": {
            "kind": "sine",
            "amplitude": [0.05] * p,
            "omega": 2.0,
            "force": 5.0,
            "force_ramp": 0.05,
        },
        "controller": {"kind": "mnif", "Gamma": 10.0, "Rinv": "inertia", "bandwidth": 40.0,
                       "robust": {"rho": 2.0, "epsilon": 25.0, "layer": "constant"}},
        "plant": {"seed": 3, "mass_scale": [0.9, 1.1], "inertia_scale": [0.9, 1.1]},
        "disturbance": {"kind": "sine", "value": 0.2, "amplitude": 0.2, "frequency": 1.0},
        "simulation": {"duration": 0.15, "drift": "baumgarte", "baumgarte": 20.0},
    }  # fmt: skip
    return spec, qa


def _independent_rhs(plant: TruthPlant, tau: np.ndarray, omega_b: float):
    """(q̇, v̇) of the plant from Pinocchio's M and C q̇ + G and Φ by finite differences."""
    model = plant.robot.model
    data = model.createData()
    surfaces = [(model.getFrameId(c.frame), c.offset, c.surface) for c in plant.constraints]

    def phi(q: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(model, data, q)
        rows = [s.evaluate(data.oMf[f].act(np.asarray(off))).h for f, off, s in surfaces]
        return np.concatenate(rows)

    return _rhs_with(plant, phi, tau, omega_b), phi


@pytest.mark.filterwarnings("ignore::constrained_control.control.controller.ChatteringWarning")
@pytest.mark.parametrize("kind", SURFACE_KINDS)
def test_closed_loop_plant_is_the_physics(kind):
    from constrained_control.experiment import build_experiment

    spec, _ = _spec(kind)
    scenario = Scenario.from_dict(spec)
    exp = build_experiment(scenario)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = exp.run()
    assert res.status == "ok", res.reason
    log = res.log
    rhs, phi = _independent_rhs(exp.plant, np.zeros(0), 20.0)
    # every logged state on the constraint, by the plant robot's placement and Φ alone
    drift = max(float(np.max(np.abs(phi(q)))) for q in log["q"])
    assert drift <= 1e-11, drift  # measured: ~4e-13
    # the surface pushes: the contact force heads for the commanded 5 N
    assert np.all(log["lam"][-20:] > 2.0)
    # control periods re-integrated independently land on the next logged state
    dt = float(log["t"][1] - log["t"][0])
    nv = exp.plant.robot.nv
    for k in (3, 60, len(log["t"]) - 2):
        rhs, _ = _independent_rhs(exp.plant, log["tau"][k], 20.0)
        y0 = np.concatenate([log["q"][k], log["v"][k]])
        sol = solve_ivp(rhs, (log["t"][k], log["t"][k] + dt), y0, rtol=1e-12, atol=1e-13)
        assert sol.success
        q1, v1 = sol.y[:nv, -1], sol.y[nv:, -1]
        # measured: ~4e-14 rad and ~4e-11 rad/s (finite differences of Φ set the floor)
        assert np.max(np.abs(q1 - log["q"][k + 1])) <= 1e-12
        assert np.max(np.abs(v1 - log["v"][k + 1])) <= 1e-9 * (1 + np.abs(v1).max())


# ----------------------------------------------------------------- drive saturation
def test_saturated_torque_is_the_kkt_solve_with_the_clipped_torque(arm):
    """A held torque above the effort limits: the plant's q̈ and λ are Pinocchio's KKT solve
    with sat(τ) = clip(τ, −e, e) *plus* the disturbance (saturation before p(t)), not with τ,
    nor with clip(τ + p); one RK4 period under τ lands where a plant without limits lands under
    sat(τ), exactly."""
    robot, frame, qa = arm
    rng = np.random.default_rng(11)
    model = robot.model
    effort = np.asarray(model.effortLimit, dtype=float)
    assert np.all(np.isfinite(effort)) and np.all(effort > 0)
    surface = make_surface("sphere", _tool_point(robot, frame, qa), rng)
    cons = [FrameConstraint(frame, surface, OFFSET)]
    dist = Disturbance.build("sine", robot.nv, 0.4, 0.3, 0.7, 0.4)
    plant = TruthPlant(robot, cons, dist, baumgarte=15.0)
    free = TruthPlant(robot, cons, dist, baumgarte=15.0, limits=False)
    np.testing.assert_array_equal(plant.effort_limit, effort)
    assert np.all(np.isinf(free.effort_limit))
    cs = ConstraintSet(robot, cons)
    q = pin.integrate(model, qa, 0.05 * rng.normal(size=model.nv))
    v = rng.normal(size=model.nv)
    # every other joint beyond its limit (both signs), the others within
    tau = np.where(np.arange(model.nv) % 2 == 0, 1.7, 0.4) * effort * rng.choice([-1, 1], model.nv)
    t = 0.9
    sat = np.clip(tau, -effort, effort)
    assert np.any(sat != tau) and np.any(sat == tau)
    ev = plant.evaluate(t, q, v, tau)
    terms = cs.compute_all(q, v)
    drift = terms.gamma + 30.0 * (terms.J @ v) + 225.0 * terms.phi

    def kkt(total: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        data = model.createData()
        qdd = pin.forwardDynamics(model, data, q, v, total, terms.J, drift)
        return qdd.copy(), data.lambda_c.copy()

    p = dist.torque(t)
    qdd, lam = kkt(sat + p)
    np.testing.assert_allclose(ev.qdd, qdd, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(ev.lam, lam, rtol=1e-10, atol=1e-10)
    for wrong in (tau + p, np.clip(tau + p, -effort, effort)):  # no saturation; after p(t)
        assert np.max(np.abs(kkt(wrong)[0] - ev.qdd)) > 1e-3
    # without limits the plant applies τ itself
    np.testing.assert_allclose(free.evaluate(t, q, v, tau).qdd, kkt(tau + p)[0], rtol=1e-10)
    # one period held: the saturating plant under τ = the free plant under sat(τ)
    q1, v1 = plant.advance(t, q, v, tau, 1e-3, 2)
    q2, v2 = free.advance(t, q, v, sat, 1e-3, 2)
    np.testing.assert_array_equal(q1, q2)
    np.testing.assert_array_equal(v1, v2)


# ------------------------------------------------------------ one-sided contact rule
def _hanging_arm(two_link, side: float):
    """The paper's arm hanging on its circle (the cylinder about the shoulder axis), at rest:
    with τ = 0 the circle holds it with λ = −4.435 N (inspect), i.e. it pulls inward."""
    from constrained_control import Cylinder

    cyl = Cylinder([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], math.sqrt(2.0))
    plant = TruthPlant(two_link, [FrameConstraint("tip", cyl)], Disturbance(), 0.0, sides=[side])
    q = np.array([-math.pi / 2, math.pi / 2])
    return plant, q, np.zeros(2)


def test_contact_pulling_is_recorded_with_its_time_row_and_force(two_link):
    """Side +1 (the tool outside the circle: the surface pushes with λ ≥ 0): at rest with
    τ = 0, λ = −4.435 N pulls, so the evaluation records row 0, its time and λ; on side −1 the
    same λ pushes and nothing is recorded."""
    plant, q, v = _hanging_arm(two_link, +1.0)
    assert plant.contact_event is None
    ev = plant.evaluate(0.25, q, v, np.zeros(2))
    assert ev.lam[0] == pytest.approx(-4.435, abs=1e-3)
    event = plant.contact_event
    assert event is not None
    assert (event.row, event.time, event.side) == (0, 0.25, 1.0)
    assert event.lam == ev.lam[0]
    plant.evaluate(0.5, q, v, np.zeros(2))  # the first event is kept
    assert plant.contact_event.time == 0.25
    plant.reset_contact()
    assert plant.contact_event is None
    inside, q, v = _hanging_arm(two_link, -1.0)
    inside.evaluate(0.25, q, v, np.zeros(2))
    assert inside.contact_event is None
    both, q, v = _hanging_arm(two_link, 0.0)
    both.evaluate(0.25, q, v, np.zeros(2))
    assert both.contact_event is None


def test_contact_tolerance_separates_round_off_from_a_pull(two_link):
    """λ is affine in the elbow torque at a fixed state: choose τ for λ = −1e-8 N (round-off:
    not a loss, tolerance 1e-6 N) and λ = −1e-4 N (a pull: recorded); λ = +1e-4 N pushes."""
    plant, q, v = _hanging_arm(two_link, +1.0)
    lam0 = plant.evaluate(0.0, q, v, np.zeros(2)).lam[0]
    lam1 = plant.evaluate(0.0, q, v, np.array([0.0, 1.0])).lam[0]
    slope = lam1 - lam0  # N per N m of elbow torque
    assert abs(slope) > 0.1
    for target, lost in ((-1e-8, False), (-1e-4, True), (1e-4, False)):
        plant.reset_contact()
        tau = np.array([0.0, (target - lam0) / slope])
        lam = plant.evaluate(0.0, q, v, tau).lam[0]
        assert lam == pytest.approx(target, abs=1e-10)
        assert (plant.contact_event is not None) == lost, (target, lam)


@pytest.mark.parametrize("reuse", [True, False], ids=["reused-terms", "new-state"])
def test_contact_is_checked_at_the_start_of_a_period_under_its_command(two_link, reuse):
    """``advance`` from rest under a pulling command: the loss is recorded at the period's
    start (the RK4 step's first stage, an actual state) with the λ of an evaluation there,
    whether the step reuses the last evaluation's terms (the loop's path: the same arrays) or
    evaluates anew (other arrays)."""
    plant, q, v = _hanging_arm(two_link, +1.0)
    plant.evaluate(1.0, q, v, np.array([0.0, 5.0]))  # pushing: λ > 0, nothing recorded
    assert plant.contact_event is None
    tau = np.zeros(2)
    want = TruthPlant(plant.robot, plant.constraints).evaluate(1.0, q, v, tau).lam[0]
    assert want < -1.0
    plant.advance(1.0, q if reuse else q.copy(), v if reuse else v.copy(), tau, 1e-3, 1)
    event = plant.contact_event
    assert event is not None and event.time == 1.0 and event.row == 0
    assert event.lam == pytest.approx(want, rel=1e-12)


# ------------------------------------------------------------------ rows of the rotation
TOOL_AXIS = (0.2, -0.1, 1.0)


def _rotation_case(robot, frame, qa, case: str) -> list[dict]:
    """Spec tables of a case with rows of the frame's rotation, aligned at qa: a tool point
    and axis on a plane or a sphere, or a tool point on a plane and the whole orientation."""
    from conftest import make_tool_surface, tool_frame

    p0, R0 = tool_frame(robot, frame, qa, OFFSET)
    a = np.asarray(TOOL_AXIS) / np.linalg.norm(TOOL_AXIS)
    kind = "sphere" if case == "axis-sphere" else "plane"
    surface = make_tool_surface(kind, p0, R0 @ a, np.random.default_rng(9))
    table = {"frame": frame, "surface": kind, **surface.values.model_dump(), "offset": list(OFFSET)}
    if case.startswith("axis-"):
        return [{**table, "axis": list(TOOL_AXIS)}]
    rpy = pin.rpy.matrixToRpy(R0).tolist()
    return [table, {"frame": frame, "surface": "orientation", "full": True, "rpy": rpy}]


def _constraints(robot, tables) -> list[FrameConstraint]:
    from constrained_control.spec import validate_spec

    spec = validate_spec({"robot": {"example": "ur5"}, "constraint": tables})
    from constrained_control.scenario import build_surface

    return [
        FrameConstraint(c.frame, build_surface(c), c.tool_point, c.held_axis)
        for c in spec.constraint
    ]


@pytest.mark.parametrize("case", ["axis-plane", "axis-sphere", "orientation-full"])
def test_plant_rows_of_the_rotation_match_pinocchio_and_the_frame_rows(arm, case):
    """The plant's rows from the joint kinematics (joint_rotation) against the frame rows, and
    its q̈, λ against pin.forwardDynamics, for a tool axis and an orientation."""
    robot, frame, qa = arm
    rng = np.random.default_rng(6)
    cons = _constraints(robot, _rotation_case(robot, frame, qa, case))
    check_plant_against_pinocchio(robot, cons, qa, rng, 4)


def _independent_phi(plant: TruthPlant):
    """Φ(q) of the plant's constraints by Pinocchio's placements and plain geometry: surface
    rows by the surface's value, a tool axis's rows as (R b_i)·(u × R a) with u = −∇h, an
    orientation's as sin θ k of R_dᵀ R = exp(θ [k]×)."""
    from constrained_control.surfaces import orthonormal_complement
    from test_surfaces import independent_orientation_rows

    model = plant.robot.model
    data = model.createData()
    items = [(model.getFrameId(c.frame), c) for c in plant.constraints]

    def phi(q: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(model, data, q)
        rows = []
        for f, c in items:
            M = data.oMf[f]
            if c.surface.rotation:
                rows.append(independent_orientation_rows(c.surface, M.rotation))
                continue
            p = M.act(np.asarray(c.offset))
            rows.append(c.surface.evaluate(p).h)
            if c.axis is not None:
                u = -c.surface.evaluate(p).N[0]
                a = np.asarray(c.axis)
                b1, b2 = orthonormal_complement(a)
                x = np.cross(u, M.rotation @ a)
                rows.append(np.array([(M.rotation @ b1) @ x, (M.rotation @ b2) @ x]))
        return np.concatenate(rows)

    return phi


@pytest.mark.filterwarnings("ignore::constrained_control.control.controller.ChatteringWarning")
@pytest.mark.parametrize("case", ["axis-plane", "orientation-full"])
def test_closed_loop_with_rows_of_the_rotation_is_the_physics(case):
    """A closed loop on the UR5 with a tool point and a tool axis on a plane, and with a tool
    point on a plane and the whole orientation held: logged states on Φ = 0 (independent
    geometry), control periods re-integrated independently, the surface row pressing at 5 N
    and the rows of the rotation at 0 N m (a scalar force goes to the surface rows)."""
    from constrained_control.experiment import build_experiment

    spec, qa = _spec("plane")
    example, locked, frame, _ = ARMS["ur5"]
    from constrained_control import load_robot

    robot = load_robot(example=example, locked_joints=locked)
    spec["constraint"] = _rotation_case(robot, frame, qa, case)
    m = 3 if case == "axis-plane" else 4
    spec["trajectory"]["amplitude"] = [0.05] * (robot.nv - m)
    exp = build_experiment(Scenario.from_dict(spec))
    np.testing.assert_array_equal(exp.reference.force.value, [5.0] + [0.0] * (m - 1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = exp.run()
    assert res.status == "ok", res.reason
    log = res.log
    phi = _independent_phi(exp.plant)
    drift = max(float(np.max(np.abs(phi(q)))) for q in log["q"])
    assert drift <= 1e-11, drift  # measured: ~4e-14 (axis), ~8e-15 (orientation)
    assert np.all(log["lam"][-20:, 0] > 2.0)
    dt = float(log["t"][1] - log["t"][0])
    nv = exp.plant.robot.nv
    for k in (3, len(log["t"]) - 2):
        rhs = _rhs_with(exp.plant, phi, log["tau"][k], 20.0)
        y0 = np.concatenate([log["q"][k], log["v"][k]])
        sol = solve_ivp(rhs, (log["t"][k], log["t"][k] + dt), y0, rtol=1e-12, atol=1e-13)
        assert sol.success
        q1, v1 = sol.y[:nv, -1], sol.y[nv:, -1]
        # measured: ~1e-14 rad and ~1e-11 rad/s
        assert np.max(np.abs(q1 - log["q"][k + 1])) <= 1e-12
        assert np.max(np.abs(v1 - log["v"][k + 1])) <= 1e-9 * (1 + np.abs(v1).max())


def _rhs_with(plant: TruthPlant, phi, tau: np.ndarray, omega_b: float):
    """(q̇, v̇) of the plant from Pinocchio's M and C q̇ + G, the disturbance, and the given
    Φ(q) with J and γ by finite differences (a KKT solve with Baumgarte's ω_b)."""
    model = plant.robot.model
    data = model.createData()
    dist = plant.disturbance

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        n = model.nv
        q, v = y[:n], y[n:]
        h = 1e-6
        J = np.column_stack([(phi(q + h * e) - phi(q - h * e)) / (2 * h) for e in np.eye(n)])
        h2 = 1e-4
        gamma = (phi(q + h2 * v) - 2 * phi(q) + phi(q - h2 * v)) / h2**2
        drift = gamma + 2 * omega_b * (J @ v) + omega_b**2 * phi(q)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        b = pin.rnea(model, data, q, v, np.zeros(n))
        p = dist.value + dist.amplitude * math.sin(2 * math.pi * dist.frequency * t + dist.phase)
        m = J.shape[0]
        K = np.block([[M, -J.T], [J, np.zeros((m, m))]])
        sol = np.linalg.solve(K, np.concatenate([tau + p - b, -drift]))
        return np.concatenate([v, sol[:n]])

    return rhs
