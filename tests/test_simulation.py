"""The closed loop against the truth plant (conventions §3–§5): the force loop's closed form (21),
the plant against the reduced model (10), the Lyapunov function (42) of the nominal loop, the
paper's scenario and its chattering, UR5/Panda convergence, divergence, noise and replay.

Every run is seeded; the numbers behind each bound were measured on this machine and are
stated next to it.
"""

from __future__ import annotations

import math
import re
import tomllib
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from constrained_control import ReducedDynamics, load_robot, load_scenario
from constrained_control.control.controller import ChatteringWarning, OpenLoopController
from constrained_control.experiment import build_experiment
from constrained_control.outputs import compute_metrics
from constrained_control.scenario import Scenario
from constrained_control.simulation.plant import Disturbance, TruthPlant
from constrained_control.simulation.simulate import (
    LogRow,
    SimulationResult,
    SimulationSettings,
    simulate,
)
from constrained_control.spec import validate_spec

ROBOTS = Path(__file__).resolve().parents[1] / "robots"
PAPER = "two_link/paper.toml"
CONSTANT = "two_link/paper_constant_layer.toml"
UR5 = "ur5_sphere.toml"
PANDA = "panda_plane.toml"
HANG = -math.pi / 2


def spec_dict(rel: str) -> dict[str, Any]:
    return tomllib.loads((ROBOTS / rel).read_text(encoding="utf-8"))


def scenario_from(d: dict[str, Any], rel: str) -> Scenario:
    """A scenario from an edited spec dict; relative URDF paths resolve from the spec's folder."""
    return Scenario.from_spec(validate_spec(d), (ROBOTS / rel).parent)


def nominal(rel: str) -> dict[str, Any]:
    """The spec with no [plant] table (truth plant = nominal model) and no disturbance."""
    d = spec_dict(rel)
    d.pop("plant", None)
    d["disturbance"] = {"kind": "none"}
    return d


def run(
    d: dict[str, Any], rel: str, **overrides: Any
) -> tuple[SimulationResult, dict[str, Any], list[type[Warning]]]:
    """Build and run; return the result, its metrics and the warning categories emitted."""
    scenario = scenario_from(d, rel)
    exp = build_experiment(scenario, **overrides)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = exp.run()
    return result, compute_metrics(result, scenario.robot.joint_names), [w.category for w in caught]


# ----------------------------------------------------------------------------- 1. force loop
@pytest.mark.parametrize("controller", ["mnif", "optimal"])
def test_force_loop_rejects_constant_disturbance_with_rate_k_lambda(controller: str) -> None:
    """Motion held exactly (nominal plant, x2d = −π/2 constant, start on it): only the force
    loop acts. The elbow is the force coordinate and T2 = [1; 0] (∂Ω/∂q2 = 0 on the circle), so
    an elbow disturbance enters only the force equation: λ̃ + Kλ∫λ̃ = J1⁻ᵀδ1 (21) must reject it
    through the integral, λ̃ decaying like exp(−Kλ t).

    The constant layer (φ = 1) keeps the robust term at exactly 0 while r = 0; with the paper's
    φ = e^(−t) the sampled term amplifies round-off once εφ is below the chattering limit
    (measured: λ̃ jumps to 3.2 N at ~1 s), which is test 4's subject, not this one's.
    Measured (both controllers): λ̃(0.01 s) = 2.56 N, max |λ̃| over the last 20 % 1.2e-14 N,
    |x̃2| = 0 exactly, fitted rate 20.2027 1/s = −ln(1 − Kλ Δt)/Δt.
    """
    d = spec_dict(CONSTANT)
    del d["plant"]
    d["trajectory"]["amplitude"] = 0.0
    d["disturbance"] = {"kind": "constant", "value": [0.0, 2.0]}  # elbow only [N m]
    result, _, _ = run(d, CONSTANT, controller=controller, duration=3.0)
    assert result.ok, result.reason
    log = result.log
    t = log["t"]
    lt = (log["lam_d"] - log["lam"])[:, 0]
    dt = 1e-3
    k_lambda = 20.0

    assert np.max(np.abs(log["x2"] - log["x2d"])) <= 1e-12  # motion held
    assert np.all(log["x2d"] == HANG)
    n = t.size
    assert n == 3000
    assert np.max(np.abs(lt[int(0.8 * n) :])) <= 1e-6
    # initially off by |δ1 / J1| = 2 N m / (1/√2 m/rad) ≈ 2.83 N: rejected by the integral
    assert abs(lt[np.searchsorted(t, 0.01)]) > 2.0

    sel = (t >= 0.2) & (t <= 1.0)
    rate = -np.polyfit(t[sel], np.log(np.abs(lt[sel])), 1)[0]
    assert rate == pytest.approx(k_lambda, rel=0.05)
    # sharper: the sampled loop is λ̃_k+1 = (1 − Kλ Δt) λ̃_k exactly
    assert rate == pytest.approx(-math.log(1.0 - k_lambda * dt) / dt, rel=1e-4)


# ----------------------------------------------------------------- 2. plant vs reduced model
def test_nominal_plant_open_loop_follows_reduced_model() -> None:
    """The truth plant (full-space KKT, RK4 at 1 kHz, no drift handling) against an
    independent adaptive integration of the reduced model (eq. 10) under the same held τ.
    Measured: max |x2_plant − x2_reduced| = 2.2e-13 rad over 1 s, drift 2.1e-15 m; the wrist
    moves 1.5 rad, so the comparison is not of a resting arm.
    """
    scenario = load_scenario(ROBOTS / UR5)
    robot = scenario.robot
    q0 = scenario.q0.copy()
    G0 = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q0).copy()
    pattern = np.array([1.0, -0.8, 0.6, -0.4, 0.3, -0.2])

    def torque(t: float) -> np.ndarray:
        return G0 + 0.5 * math.sin(2.0 * t) * pattern

    plant = TruthPlant(robot, scenario.constraint.constraints, Disturbance(), baumgarte=0.0)
    ctrl = OpenLoopController(scenario.dynamics, torque)
    settings = SimulationSettings(duration=1.0, rate=1000.0, integrator="rk4", drift="none")
    result = simulate(plant, ctrl, q0, None, settings)
    # open loop: the run completes; its "tracking" of the rest reference is not the subject
    assert result.completed, result.reason
    assert result.extra["projections"] == 0
    x2_plant = result.log["x2"]
    assert x2_plant.shape == (1000, 5)
    assert np.ptp(x2_plant, axis=0).max() > 0.5  # it moves

    part = scenario.dynamics.partition
    assert part is not None
    red = ReducedDynamics(robot, scenario.constraint, force_coordinates=part.force_names)
    p_idx = part.p_idx
    p = p_idx.size
    warm = [q0.copy()]

    def rhs(_t: float, y: np.ndarray, tau: np.ndarray) -> np.ndarray:
        x2, xd2 = y[:p], y[p:]
        q = warm[0].copy()
        q[p_idx] = x2
        rep = red.solve_omega(q)
        assert rep.converged
        warm[0] = rep.q
        T2 = red.compute(rep.q).T2
        terms = red.compute(rep.q, T2 @ xd2)
        xdd2 = np.linalg.solve(terms.M2, terms.T2.T @ tau - terms.C2 @ xd2 - terms.G2)
        return np.concatenate([xd2, xdd2])

    y = np.concatenate([q0[p_idx], np.zeros(p)])
    x2_red = [y[:p].copy()]
    dt = 1e-3
    for k in range(x2_plant.shape[0] - 1):  # zero-order hold: τ(t_k) over [t_k, t_k+1)
        sol = solve_ivp(
            rhs,
            (k * dt, (k + 1) * dt),
            y,
            args=(torque(k * dt),),
            method="DOP853",
            rtol=1e-11,
            atol=1e-12,
        )
        assert sol.success
        y = sol.y[:, -1]
        x2_red.append(y[:p].copy())
    assert np.max(np.abs(x2_plant - np.array(x2_red))) <= 1e-6
    assert np.max(result.log["drift"]) <= 1e-9


# ------------------------------------------------------------------- 3. Lyapunov function
def check_lyapunov_decreases(V: np.ndarray) -> None:
    assert V[0] > 0
    assert np.all(np.isfinite(V))
    dV = np.diff(V)
    # The brief's claim: non-increasing up to 1e-9 V(0). Measured max increase: 1.1e-10 V(0)
    # (two-link), 1.9e-10 V(0) (UR5), both at the floor the zero-order hold leaves on a moving
    # reference (they shrink ~rate³: none / 3e-12 V(0) at 4 kHz).
    assert np.all(dV <= 1e-9 * V[0])
    # Sharper: strictly non-increasing while V > 1e-6 V(0) (first increase measured at
    # V = 1.1e-8 V(0) two-link, 2.7e-8 V(0) UR5).
    above = V[:-1] > 1e-6 * V[0]
    assert np.all(dV[above] <= 0.0)
    assert V[-1] <= 1e-3 * V[0]


def test_lyapunov_decreases_two_link_nominal() -> None:
    """Nominal plant, no disturbance, optimal term only: M2* ṙ + C2* r = −R⁻¹ r, so V (42)
    decreases. The reference starts 0.1 rad above the hanging arm, so V(0) > 0 (measured
    V(0) = 0.625 J, V(2 s) = 2.9e-8 V(0)).
    """
    d = nominal(PAPER)
    d["trajectory"]["start"] = [HANG + 0.1]
    result, _, _ = run(d, PAPER, controller="optimal", duration=2.0)
    assert result.ok, result.reason
    assert result.log["x2"][0, 0] == pytest.approx(HANG, abs=1e-12)  # q0 stays hanging
    check_lyapunov_decreases(result.log["V"])


def test_lyapunov_decreases_ur5_nominal() -> None:
    """The same on the UR5 sphere (time-varying 5×5 M2*): the sine reference starts with
    ẋ2d(0) ≠ 0, so V(0) > 0 (measured V(0) = 0.0445 J, V(2 s) = 4.3e-8 V(0)).
    """
    result, _, _ = run(nominal(UR5), UR5, controller="optimal", duration=2.0)
    assert result.ok, result.reason
    check_lyapunov_decreases(result.log["V"])


# ----------------------------------------------------------------- 4. the paper's scenario
@pytest.fixture(scope="module")
def paper_runs() -> dict[str, tuple[SimulationResult, dict[str, Any], list[type[Warning]]]]:
    """10 s runs: the paper's (φ = e^(−t)), its constant-layer variant, and the paper's plant
    with the optimal term alone. ~2.3 s each."""
    return {
        "paper": run(spec_dict(PAPER), PAPER),
        "constant": run(spec_dict(CONSTANT), CONSTANT),
        "optimal": run(spec_dict(PAPER), PAPER, controller="optimal"),
    }


def test_paper_scenario_tracks_but_chatters(paper_runs: dict[str, Any]) -> None:
    """Measured: position_error_final 2.7e-4 rad, chattering predicted at 0.503 s,
    force_error_final 4.45 N, torque TV 1.72e5 N m (constant layer: 64 N m, 2700× less)."""
    result, m, caught = paper_runs["paper"]
    _, m_const, _ = paper_runs["constant"]
    assert result.ok, result.reason
    assert m["position_error_final"] <= 1e-3
    assert result.chattering_time is not None
    assert 0.3 < result.chattering_time < 0.8
    assert m["chattering_predicted_s"] == result.chattering_time
    assert m["chattering_onset_s"] is not None and m["chattering_onset_s"] > result.chattering_time
    assert ChatteringWarning in caught
    assert m["force_error_final"] > 1.0
    assert m["torque_total_variation_sum"] > 100.0 * m_const["torque_total_variation_sum"]


def test_paper_constant_layer_tracks_without_chattering(paper_runs: dict[str, Any]) -> None:
    """Measured: position_error_final 3.0e-4 rad, force_error_final 0.094 N (conventions §4's
    study: |x̃2| ≤ 3.3e-4 rad, |λ − λd| ≤ 0.16 N)."""
    result, m, caught = paper_runs["constant"]
    assert result.ok, result.reason
    assert m["position_error_final"] <= 1e-3
    assert m["force_error_final"] <= 0.2
    assert result.chattering_time is None
    assert m["chattering_predicted_s"] is None and m["chattering_onset_s"] is None
    assert ChatteringWarning not in caught


def test_paper_robust_term_matters(paper_runs: dict[str, Any]) -> None:
    """Measured: optimal only 1.87e-2 rad vs mnif 2.7e-4 rad (68×), as conventions §4's ≈ 2e-2."""
    result, m_opt, caught = paper_runs["optimal"]
    _, m_mnif, _ = paper_runs["paper"]
    assert result.ok, result.reason
    assert ChatteringWarning not in caught
    assert m_opt["position_error_final"] > 10.0 * m_mnif["position_error_final"]
    assert m_opt["position_error_final"] > 10.0 * paper_runs["constant"][1]["position_error_final"]


# ---------------------------------------------------------------------- 5. UR5 and Panda
@pytest.mark.parametrize(
    ("rel", "pos_bound", "force_bound"),
    [
        # measured (seed of the spec): mnif 6.6e-3 rad, 0.255 N; optimal 7.8e-2 rad (11.8×).
        # (seeds 5, 11: 7.7e-3 / 7.3e-3 rad, 0.27 / 0.24 N; optimal 8.0e-2 / 7.9e-2 rad)
        (UR5, 0.02, 0.5),
        # measured: mnif 1.11e-2 rad, 0.099 N; optimal 0.205 rad (18×).
        # (seeds 5, 11: 1.0e-2 / 1.2e-2 rad, 0.10 / 0.10 N; optimal 0.218 / 0.217 rad)
        (PANDA, 0.03, 0.3),
    ],
)
def test_arm_scenarios_converge(rel: str, pos_bound: float, force_bound: float) -> None:
    """6 s with ≥ 20 % mass/inertia uncertainty, a payload and a sine disturbance."""
    result, m, caught = run(spec_dict(rel), rel)
    assert m["status"] == "ok", result.reason
    assert m["position_error_final"] <= pos_bound
    assert m["force_error_final"] <= force_bound
    assert m["constraint_violation_max"] <= 1e-9
    assert result.chattering_time is None and ChatteringWarning not in caught
    base, m_opt, _ = run(spec_dict(rel), rel, controller="optimal")
    # the baseline completes, but off by more than the default tolerance of 0.05 rad
    assert base.status == "poor_tracking", base.reason
    assert "position error" in base.reason and m_opt["position_error_final"] > 0.05
    assert m_opt["position_error_final"] >= 3.0 * m["position_error_final"]


# ----------------------------------------------------------------------------- 6. divergence
@pytest.mark.parametrize(
    "max_torque",
    [
        None,  # stops on |τ| > 1e4 N m (commanded) at t = 0.002 s (measured)
        1e300,  # stops on |x̃2| > 3 rad at t = 0.004 s (measured |x̃2| = 70 rad)
    ],
)
def test_diverging_run_stops_with_readable_log(max_torque: float | None) -> None:
    """R⁻¹ = 1e6 at 1 kHz: Δt R⁻¹ / M2* = 1000 ≫ 2, the sampled loop explodes. (With the
    URDF's 200 N m drives it cannot explode in x̃2: the drives saturate and the run ends
    poor_tracking; the second case has [robot] limits = false.)"""
    d = spec_dict(PAPER)
    d["controller"]["Rinv"] = 1e6
    if max_torque is not None:
        d["simulation"]["max_torque"] = max_torque
        d["robot"]["limits"] = False
    result, m, _ = run(d, PAPER)
    assert result.status == "diverged"
    assert not result.ok
    match = re.match(r"t = (\d+\.\d{3}) s", result.reason)
    assert match, result.reason
    log = result.log
    k = log["t"].size
    assert k >= 1
    assert float(match.group(1)) == pytest.approx(log["t"][-1], abs=1e-9)
    assert result.sim_time == pytest.approx(log["t"][-1])
    for name in LogRow._fields:  # the per-tick columns (the limit_* constants are per joint)
        arr = log[name]
        assert arr.shape[0] == k, name
        assert np.all(np.isfinite(arr)), name
    assert ("limit_effort" in log) == (max_torque is None)
    assert m["status"] == "diverged"
    assert m["reason"] == result.reason
    assert m["steps"] == k


# ------------------------------------------------------------------- 7. measurement noise
def noisy_constant_layer() -> dict[str, Any]:
    d = spec_dict(CONSTANT)
    d["noise"] = {"lam": 0.5}
    return d


def test_force_noise_keeps_tracking() -> None:
    """σλ = 0.5 N on the measured force. Measured over 3 s: position_error_final 1.9e-4 rad
    (the force loop's elbow torque does not reach the shoulder's motion on this circle),
    force_error_final 0.126 N (0.094 N without noise, over 10 s)."""
    result, m, _ = run(noisy_constant_layer(), CONSTANT, duration=3.0)
    assert result.ok, result.reason
    assert m["position_error_final"] <= 2e-3
    assert m["force_error_final"] <= 0.5


def test_noise_is_deterministic_per_seed() -> None:
    def log_of(seed: int) -> dict[str, np.ndarray]:
        return run(noisy_constant_layer(), CONSTANT, duration=0.5, seed=seed)[0].log

    a, b, c = log_of(0), log_of(0), log_of(1)
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert not np.array_equal(a["lam"], c["lam"])
    assert not np.array_equal(a["tau"], c["tau"])


def test_rerunning_an_experiment_reproduces_its_log() -> None:
    exp = build_experiment(scenario_from(noisy_constant_layer(), CONSTANT), duration=0.3, seed=3)
    a, b = exp.run(), exp.run()
    for name in a.log:
        np.testing.assert_array_equal(a.log[name], b.log[name], err_msg=name)


# ----------------------------------------------------------------------- 8. plant.urdf replay
@pytest.mark.parametrize("rel", [PAPER, UR5])
def test_plant_urdf_replays_the_truth_plant(rel: str, tmp_path: Path) -> None:
    """Measured: replayed vs plant max |ΔM| = 0; plant vs nominal 0.47 (paper's (a, b, c)) and
    0.093 (UR5's seeded draws and payload)."""
    scenario = load_scenario(ROBOTS / rel)
    exp = build_experiment(scenario, duration=1.0)
    path = tmp_path / "plant.urdf"
    path.write_text(exp.plant_urdf, encoding="utf-8")
    gravity = [float(x) for x in scenario.robot.model.gravity.linear]
    if rel == PAPER:
        assert gravity == [0.0, 0.0, -9.8]
    replay = load_robot(path, gravity=gravity)
    models = {
        "replay": replay.model,
        "plant": exp.plant.robot.model,
        "nominal": scenario.robot.model,
    }
    assert replay.nv == scenario.robot.nv
    q = np.random.default_rng(7).uniform(-math.pi, math.pi, scenario.robot.nq)
    M = {k: pin.crba(mdl, mdl.createData(), q).copy() for k, mdl in models.items()}
    G = {
        k: pin.computeGeneralizedGravity(mdl, mdl.createData(), q).copy()
        for k, mdl in models.items()
    }
    assert np.max(np.abs(M["replay"] - M["plant"])) <= 1e-12
    assert np.max(np.abs(G["replay"] - G["plant"])) <= 1e-12
    assert np.max(np.abs(M["plant"] - M["nominal"])) > 1e-3


# ------------------------------------------------------------------ 9. one-sided contact
def stepped(delta: float, step_time: float = 1.0005, bilateral: bool | None = None) -> dict:
    """The constant-layer paper run (λd = 10 N, the tip on the circle: side +1, the surface
    pushes outward with λ ≥ 0) with an elbow torque step δ [N m] at ``step_time`` (between
    ticks). On this circle T2 = [1; 0], so the step enters only the force equation and, at
    the state it hits, changes λ by −J1⁻ᵀ δ = √2 δ (J1 = ∂Φ/∂qe = −1/√2 at qe = π/2)."""
    d = spec_dict(CONSTANT)
    d["constraint"][0].pop("bilateral")
    if bilateral is not None:
        d["constraint"][0]["bilateral"] = bilateral
    d["disturbance"] = {"kind": "step", "value": [0.0, delta], "time": step_time}
    return d


def test_a_pulling_contact_ends_the_run_at_the_right_time_and_row(tmp_path: Path) -> None:
    """δ = −10 N m: λ jumps from ≈ 10 N by √2 δ = −14.1 N to ≈ −4.1 N, a pull. The first
    actual state with the step is the end of the period [1.000, 1.001] s: the run ends there,
    contact_lost, row 0; its log ends at the tick before (t = 1.000 s) and holds the event; the
    folder written from it loads and its figures mark the moment.
    Measured: λ = −4.09 N at t = 1.001 s (the log's last λ 10.05 N)."""
    from constrained_control.outputs import load_run, write_run
    from constrained_control.outputs.plots import build_figures

    result, m, _ = run(stepped(-10.0), CONSTANT, duration=1.5)
    assert result.status == "contact_lost", result.reason
    assert re.match(r"t = 1\.001 s: contact lost on row 0 \(tip: cylinder\): lambda = -4\.\d+ N",
                    result.reason), result.reason  # fmt: skip
    t_lost, row, lam = result.log["contact_lost"]
    assert t_lost == pytest.approx(1.001, abs=1e-12) and row == 0
    last = float(result.log["lam"][-1, 0])
    assert last == pytest.approx(10.0, abs=0.05)
    assert lam == pytest.approx(last + math.sqrt(2.0) * -10.0, abs=0.05)
    assert result.log["t"][-1] == pytest.approx(1.0)
    assert m["status"] == "contact_lost" and m["steps"] == 1001
    out = tmp_path / "run"
    write_run(out, result, joint_names=["shoulder", "elbow"], position_names=["shoulder"],
              row_labels=["tip: cylinder"])  # fmt: skip
    loaded = load_run(out)
    assert loaded.status == "contact_lost" and loaded.metrics["reason"] == result.reason
    np.testing.assert_array_equal(loaded.log["contact_lost"], result.log["contact_lost"])
    figures = build_figures(loaded.log, ["shoulder", "elbow"], ["shoulder"], "", ["tip: cylinder"])
    for name, fig in figures.items():
        marks = [ln for ax in fig.axes for ln in ax.get_lines()
                 if ln.get_color() == "red" and np.allclose(ln.get_xdata(), t_lost)]  # fmt: skip
        assert marks, name
        labels = [txt.get_text() for ax in fig.axes if ax.get_legend() for txt in ax.get_legend().get_texts()]  # fmt: skip  # noqa: E501
        assert any("contact lost (tip: cylinder" in x for x in labels), (name, labels)


def test_a_pushing_step_keeps_the_contact() -> None:
    """δ = +10 N m pushes harder (λ ≈ 24 N at the step); the force loop brings it back.
    Measured: λ between 8.67 and 24.2 N after t = 0, force error 0.094 N (last 20 %)."""
    result, m, _ = run(stepped(+10.0), CONSTANT, duration=2.0)
    assert result.status == "ok", result.reason
    assert np.min(result.log["lam"][1:, 0]) > 5.0
    assert m["force_error_final"] <= 0.2


def test_a_bilateral_constraint_keeps_running_through_the_pull() -> None:
    """The pulling step with bilateral = true: the surface holds the tip both ways (λ < 0 for a
    while), the run reaches its duration and tracks. Measured: min λ = −5.26 N, 0.094 N."""
    result, m, _ = run(stepped(-10.0, bilateral=True), CONSTANT, duration=2.0)
    assert result.status == "ok", result.reason
    assert "contact_lost" not in result.log
    assert np.min(result.log["lam"][:, 0]) < -3.0
    assert m["force_error_final"] <= 0.2


def test_shipped_scenarios_declare_their_contacts() -> None:
    """Every shipped spec with a one-row surface either keeps it unilateral or says
    bilateral = true with a justification on the same line."""
    for path in sorted(ROBOTS.rglob("*.toml")):
        spec = tomllib.loads(path.read_text(encoding="utf-8"))
        for c in spec["constraint"]:
            if c["surface"] in ("plane", "sphere", "cylinder") and c.get("bilateral"):
                line = next(
                    ln for ln in path.read_text().splitlines() if ln.startswith("bilateral")
                )
                assert "#" in line and len(line.split("#", 1)[1].strip()) > 20, (path, line)
