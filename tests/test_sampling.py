"""What a sampled controller can realise (control/sampling.py): the sampled-stability limit
against the sampled linear map and against closed-loop runs, the automatic layer, the light
coordinates, and remedies that never propose what is already set."""

from __future__ import annotations

import math
import tomllib
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from constrained_control.control.controller import ChatteringWarning
from constrained_control.control.robust import BoundaryLayer, RobustTerm, chattering_limit
from constrained_control.control.sampling import (
    EPSILON_MARGIN,
    LightCoordinateWarning,
    ReferenceWalk,
    SampledStabilityWarning,
    chattering_remedies,
    layer_floor,
    light_coordinates,
    optimal_term_advice,
    sampled_limit,
    walk_reference,
)
from constrained_control.errors import InvalidGains, SpecError
from constrained_control.experiment import build_experiment
from constrained_control.outputs.metrics import chattering_onset
from constrained_control.scenario import Scenario
from constrained_control.spec import validate_spec

ROBOTS = Path(__file__).resolve().parents[1] / "robots"
PAPER = ROBOTS / "two_link" / "paper.toml"
XARM = ROBOTS / "xarm7_table.toml"


def spec(path: Path) -> dict[str, Any]:
    return tomllib.loads(path.read_text(encoding="utf-8"))


def scenario(d: dict[str, Any], path: Path) -> Scenario:
    return Scenario.from_spec(validate_spec(d), path.parent, path)


def sampled_map(M: np.ndarray, Rinv: np.ndarray, gain: float, dt: float) -> np.ndarray:
    """r_k+1 = A r_k inside the layer: A = I − Δt M⁻¹(R⁻¹ + gain I)."""
    p = M.shape[0]
    return np.eye(p) - dt * np.linalg.solve(M, Rinv + gain * np.eye(p))


def random_spd(rng: np.random.Generator, p: int, spread: float) -> np.ndarray:
    Q, _ = np.linalg.qr(rng.normal(size=(p, p)))
    return (Q * np.logspace(0, spread, p)) @ Q.T * 1e-3


# --------------------------------------------------------------------------- the limit
def test_limit_is_the_edge_of_the_sampled_map() -> None:
    """With R⁻¹ = b M2* (Rinv = "inertia") λmax(M⁻¹(R⁻¹ + gI)) = b + g/λmin exactly, so the
    limit ρ²Δt/(λmin(2 − Δt b)) is the edge: 1 % wider is stable, 1 % narrower is not. For
    any other R⁻¹ it is sufficient (stable 1 % wider). The margin 2 puts every eigenvalue of
    the map in [−Δt b/2, 1): a sign flip between samples shrinks ≥ 2/(Δt b) times per sample."""
    rng = np.random.default_rng(11)
    dt, rho = 1e-3, 7.0
    for _ in range(20):
        p = int(rng.integers(2, 7))
        M = random_spd(rng, p, rng.uniform(0.5, 4.0))
        lam = float(np.linalg.eigvalsh(M)[0])
        b = rng.uniform(5.0, 60.0)
        limit = sampled_limit(rho, dt, lam, b)

        def radius(width: float, R: np.ndarray) -> float:
            return float(max(abs(np.linalg.eigvals(sampled_map(M, R, rho**2 / width, dt)))))

        assert radius(1.01 * limit, b * M) < 1.0
        assert radius(0.99 * limit, b * M) > 1.0
        eig = np.linalg.eigvals(sampled_map(M, b * M, rho**2 / (EPSILON_MARGIN * limit), dt))
        assert np.all(eig.real >= -dt * b / 2 - 1e-12) and np.all(eig.real < 1.0)
        Rinv = random_spd(rng, p, 2.0) * 1e3
        beta = float(np.max(np.linalg.eigvals(np.linalg.solve(M, Rinv)).real))
        if beta * dt < 2.0:
            assert radius(1.01 * sampled_limit(rho, dt, lam, beta), Rinv) < 1.0


def test_limit_reduces_to_chattering_limit_and_refuses_an_unstable_optimal_term() -> None:
    assert sampled_limit(11.0, 1e-3, 1.0) == pytest.approx(chattering_limit(1.0, 11.0, 1e-3, 1.0))
    assert sampled_limit(11.0, 1e-3, 1.0) == pytest.approx(0.0605)
    assert math.isinf(sampled_limit(11.0, 1e-3, 1.0, beta=2000.0))
    assert math.isinf(sampled_limit(11.0, 1e-3, 0.0))


@pytest.mark.parametrize(("factor", "chatters"), [(1.15, False), (0.85, True)])
def test_limit_decides_chattering_of_the_closed_loop(factor: float, chatters: bool) -> None:
    """The paper's arm with the nominal model as the plant (the limit is the plant's: a heavier
    true arm moves it, see test_metrics), a constant layer at 1.15 / 0.85 times the limit
    ρ²Δt/(λmin(2 − Δt R⁻¹)) = 121e-3/(1 · 1.98) = 0.0611 (ρ = 11, R⁻¹ = 20, M2* = 1): the
    torque log chatters (chattering_onset) exactly below it. Measured: 0.85 → onset 1 ms;
    1.15 → none."""
    d = spec(PAPER)
    del d["plant"]
    limit = 11.0**2 * 1e-3 / (1.0 * (2.0 - 1e-3 * 20.0))
    d["controller"]["robust"].update(layer="constant", epsilon=factor * limit)
    exp = build_experiment(scenario(d, PAPER), duration=3.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = exp.run()
    assert result.ok, result.reason
    onset = chattering_onset(result.log["t"], result.log["tau"])
    assert (onset is not None) == chatters
    # the online prediction uses ρ²Δt/(2λmin) = 0.0605, 1 % below: it agrees on both sides
    assert any(w.category is ChatteringWarning for w in caught) == chatters


# ------------------------------------------------------------------ the automatic layer
def test_auto_layer_of_the_paper_arm() -> None:
    """M2* = 1 kg m² all along the circle (the elbow is fixed), ρ = 11, R⁻¹ = 20: the floor is
    2 × 0.0611 = 0.1222; a constant layer by default, ε = width / floor for exponential_floor."""
    d = spec(PAPER)
    d["controller"]["robust"] = {"rho": 11.0}
    exp = build_experiment(scenario(d, PAPER), duration=2.0)
    robust = exp.controller.robust
    assert robust is not None and robust.layer.kind == "constant"
    expected = 2.0 * 121e-3 / (2.0 - 20e-3)
    assert robust.epsilon == pytest.approx(expected, rel=1e-9)
    auto = exp.description["layer_auto"]
    assert auto["width"] == pytest.approx(expected, rel=1e-9)
    assert auto["lambda_min_M2"] == pytest.approx(1.0, rel=1e-12)
    assert "light_coordinates" not in auto
    d["controller"]["robust"] = {"rho": 11.0, "layer": "exponential_floor", "floor": 0.25}
    exp = build_experiment(scenario(d, PAPER), duration=2.0)
    assert exp.controller.robust.epsilon == pytest.approx(expected / 0.25, rel=1e-9)
    assert exp.controller.robust.width(100.0) == pytest.approx(expected, rel=1e-9)


def test_auto_layer_runs_the_paper_without_chattering() -> None:
    """The paper's scenario with only ε and φ left to "auto": no chattering, predicted or seen,
    and the force error of the constant-layer variant (measured 0.094 N at ε = 0.1; here
    0.10 N at ε = 0.122, |x̃2| 3.3e-4 rad)."""
    d = spec(PAPER)
    del d["controller"]["robust"]["epsilon"], d["controller"]["robust"]["layer"]
    exp = build_experiment(scenario(d, PAPER), duration=10.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = exp.run()
    assert result.ok and result.chattering_time is None
    assert not [w for w in caught if w.category is ChatteringWarning]
    assert chattering_onset(result.log["t"], result.log["tau"]) is None
    fin = slice(8000, None)
    assert np.abs(result.log["lam"][fin] - result.log["lam_d"][fin]).max() <= 0.2
    assert np.abs(result.log["x2"][fin] - result.log["x2d"][fin]).max() <= 1e-3


def test_rho_along_the_reference_is_the_online_bound() -> None:
    """With rho = "bounds" the walk evaluates the controller's own bound at the reference
    states: at t = 0 the arm is at rest on x2d(0), where the online ρ of the first tick is the
    same number."""
    exp = build_experiment(scenario(spec(ROBOTS / "ur5_sphere.toml"), ROBOTS / "ur5_sphere.toml"))
    c = exp.controller
    walk = walk_reference(
        exp.scenario.dynamics, exp.reference, exp.scenario.q0, 1.0, c.rate, c.gains.Rinv, 0.0,
        c.rho_bound, samples=5,
    )  # fmt: skip
    c.reset(exp.scenario.q0)
    out = c.step(0.0, exp.scenario.q0, exp.scenario.dynamics.project_velocity(
        exp.scenario.q0, np.zeros(6)), np.zeros(1))  # fmt: skip
    # the sine reference starts moving (ẋ2d(0) ≠ 0): at rest the commanded q̈ differs
    assert walk.rho[0] > 0.0 and out.rho > 0.0
    assert walk.rho[0] == pytest.approx(out.rho, rel=0.5)
    assert np.all(walk.rho > 0.0)


# ------------------------------------------------------------------- light coordinates
def test_xarm_wrist_is_named_with_the_trade_off() -> None:
    """xArm7 (example-robot-data), spec with no tuning: joint 7 carries λmin(M2*) = 1.37e-4
    kg m² (3.1e-3 without it), so the automatic layer is 23× what the other joints need; the
    warning names joint7 and the numbers of each remedy, the inertia-weighted layer among
    them. (The paper's Euclidean layer and a fixed ρ = 10 N m; the defaults have neither.)"""
    d = spec(XARM)
    d["controller"]["robust"] = {"metric": "euclidean", "rho": 10.0}
    with pytest.warns(LightCoordinateWarning) as caught:
        exp = build_experiment(scenario(d, XARM), duration=1.0)
    auto = exp.description["layer_auto"]
    assert auto["light_coordinates"] == ["joint7"]
    assert auto["lambda_min_M2"] == pytest.approx(1.37e-4, rel=0.05)
    assert auto["lambda_min_without"] == pytest.approx(3.12e-3, rel=0.05)
    text = str(caught[0].message)
    assert "joint7" in text and 'locked_joints = ["joint7"]' in text
    # the layer's bound on |x̃2|, ε/(ρ Γ), exceeds the divergence limit (3 rad): it is void;
    # with joint7 locked it would not be (measured 14.9 rad and 0.65 rad)
    assert auto["position_bound"] == pytest.approx(auto["width"] / (10.0 * 5.0), rel=1e-12)
    assert auto["position_bound"] > 3.0 > auto["position_bound_without"]
    assert f"{auto['position_bound']:.3g} (> max_position_error = 3)" in text
    width_without = auto["width_without"]
    assert auto["width"] / width_without >= 10.0
    assert f"{width_without:.3g}" in text
    rate = 1000.0 * auto["width"] / width_without
    assert f"{rate:.3g} Hz" in text
    assert 'metric = "inertia"' in text


def test_euclidean_layer_remedies_hold_on_the_xarm() -> None:
    """The numbers the light-coordinate warning promises for each remedy hold (Euclidean
    layer, ρ from the bounds): locking joint7 gives the layer it states (no warning then) and
    a smaller error; a 4× rate gives a 4× thinner layer (ℓ ∝ Δt, up to the (2 − Δt β)
    factor); a poor_tracking reason names joint7 and the thinner layer. Measured: 0.082 rad
    poor_tracking; locked ε 1.25 as promised, 0.011 rad ok."""
    from constrained_control.outputs import compute_metrics

    d = spec(XARM)
    d["controller"]["robust"] = {"metric": "euclidean"}
    exp = build_experiment(scenario(d, XARM))
    auto = exp.description["layer_auto"]
    result = exp.run()
    m = compute_metrics(result, exp.scenario.robot.joint_names)
    assert m["chattering_predicted_s"] is None and m["chattering_onset_s"] is None
    tolerance = exp.settings.position_tolerance
    assert m["status"] == ("ok" if m["position_error_final"] <= tolerance else "poor_tracking")
    if m["status"] == "poor_tracking":  # the reason names the cause and what would help
        assert "joint7" in result.reason and "light" in result.reason
        assert f"eps = {auto['width_without']:.3g}" in result.reason
        assert 'metric = "inertia"' in result.reason

    locked = spec(XARM)
    locked["controller"]["robust"] = {"metric": "euclidean"}
    locked["robot"]["locked_joints"] = ["joint7"]
    locked["initial"]["q"] = locked["initial"]["q"][:6]
    with warnings.catch_warnings():
        warnings.simplefilter("error", LightCoordinateWarning)
        exp7 = build_experiment(scenario(locked, XARM))
    assert exp7.controller.robust.epsilon == pytest.approx(auto["width_without"], rel=0.05)
    m7 = compute_metrics(exp7.run(), exp7.scenario.robot.joint_names)
    assert m7["status"] == "ok"
    assert m7["position_error_final"] <= 0.5 * m["position_error_final"]

    fast = spec(XARM)
    fast["controller"]["robust"] = {"metric": "euclidean"}
    fast["controller"]["rate"] = 4000.0
    exp4 = build_experiment(scenario(fast, XARM))  # the same reference, walked only
    assert exp4.controller.robust.epsilon == pytest.approx(auto["width"] / 4.0, rel=0.03)


def test_xarm_runs_ok_with_defaults() -> None:
    """The issue's "done when": the xArm7 spec, no gains given (so rho = "bounds", epsilon =
    "auto", the inertia-weighted layer), runs ok at 1 kHz for 10 s with a bounded error and no
    chattering, predicted or seen, and no light-coordinate warning (the weighted layer has no
    light coordinate). Measured: 0.0043 rad, 0.009 N, ε = 0.11."""
    from constrained_control.outputs import compute_metrics

    d = spec(XARM)
    assert set(d["controller"]) == {"kind"}
    with warnings.catch_warnings():
        warnings.simplefilter("error", LightCoordinateWarning)
        exp = build_experiment(scenario(d, XARM))
    assert exp.settings.duration == 10.0 and exp.settings.rate == 1000.0
    assert exp.controller.robust.metric == "inertia" and exp.controller.rho_bound is not None
    auto = exp.description["layer_auto"]
    assert auto["metric"] == "inertia" and "light_coordinates" not in auto
    result = exp.run()
    m = compute_metrics(result, exp.scenario.robot.joint_names)
    assert m["status"] == "ok", result.reason
    assert m["position_error_final"] <= 0.2 * exp.settings.position_tolerance
    assert m["force_error_final"] <= 0.05
    assert m["chattering_predicted_s"] is None and m["chattering_onset_s"] is None


def run_metric(path: Path, metric: str, **changes: Any) -> tuple[dict[str, Any], Any, Any]:
    """Run ``path`` with epsilon = "auto" and the given layer metric; (metrics, exp, result)."""
    from constrained_control.outputs import compute_metrics

    d = spec(path)
    robust = d["controller"].setdefault("robust", {})
    robust.pop("epsilon", None)
    robust["metric"] = metric
    for key, value in changes.items():
        robust[key] = value
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LightCoordinateWarning)
        exp = build_experiment(scenario(d, path))
        result = exp.run()
    return compute_metrics(result, exp.scenario.robot.joint_names), exp, result


@pytest.mark.parametrize(
    ("path", "gain"),
    [(XARM, 10.0), (ROBOTS / "panda_plane.toml", 1.15)],
    ids=["xarm7", "panda"],
)
def test_inertia_layer_keeps_the_assumptions_and_lowers_the_error(path: Path, gain: float) -> None:
    """The inertia-weighted layer against the paper's Euclidean layer, both automatic, on the
    xArm7 (λmin(M2*) 1.4e-4 kg m²) and the Panda (with its sinusoidal disturbance). The proof's
    assumptions hold on both runs: (i) ‖w‖ ≤ ρ in the layer's own norm (the online bound;
    checked against the true plant's RNEA in test_controller), (ii) Corless–Leitmann's
    r·(τ22 + w) ≤ εφ/4 with a bounded, continuous term (test_robust), (iii) a layer the sampled
    loop realises: εφ above the sampled limit at every tick of the run, with no chattering
    predicted or seen. The final error drops: measured xArm 0.082 → 0.0043 rad (19×), Panda
    0.0128 → 0.0103 rad (1.24×); ``gain`` is the least factor asserted."""
    errors = {}
    for metric in ("euclidean", "inertia"):
        m, exp, result = run_metric(path, metric)
        errors[metric] = m["position_error_final"]
        print(
            path.name, metric, m["status"], f"eps {exp.controller.robust.epsilon:.3g}",
            f"pos {m['position_error_final']:.3g}", f"force {m['force_error_final']:.3g}",
            f"peak {max(m['torque_peak'].values()):.3g}",
        )  # fmt: skip
        assert m["chattering_predicted_s"] is None and m["chattering_onset_s"] is None, metric
        assert result.log["t"][-1] >= exp.settings.duration - 2e-3, metric  # ran to the end
        auto = exp.description["layer_auto"]
        dt = 1.0 / exp.settings.rate
        lam = 1.0 if metric == "inertia" else auto["lambda_min_M2"]
        run_limit = result.log["rho"] ** 2 * dt / (lam * (2.0 - dt * auto["optimal_bandwidth"]))
        assert np.all(result.log["width"] >= run_limit), metric
        if metric == "inertia":
            assert m["status"] == "ok", result.reason
    assert errors["inertia"] * gain <= errors["euclidean"], errors


def test_light_wrists_that_leave_a_useful_bound_do_not_warn() -> None:
    """The UR5 on its sphere with epsilon = "auto": its wrists are light (locking wrist_1 and
    wrist_3 would thin the layer 15×) but the layer still bounds |x̃2| by ε/(ρ Γ) = 0.16 rad,
    under the 3 rad divergence limit: named in the description, no warning. Lowering the limit
    to 0.1 rad makes it a warning."""
    path = ROBOTS / "ur5_sphere.toml"
    d = spec(path)
    del d["controller"]["robust"]["epsilon"]
    d["controller"]["robust"]["metric"] = "euclidean"
    with warnings.catch_warnings():
        warnings.simplefilter("error", LightCoordinateWarning)
        exp = build_experiment(scenario(d, path), duration=2.0)
    auto = exp.description["layer_auto"]
    assert auto["light_coordinates"] == ["wrist_1_joint", "wrist_3_joint"]
    assert 0.1 < auto["position_bound"] < 3.0
    d["simulation"]["max_position_error"] = 0.1
    with pytest.warns(LightCoordinateWarning, match="wrist_1_joint, wrist_3_joint are too light"):
        build_experiment(scenario(d, path), duration=2.0)


def test_light_coordinates_follow_the_inertia() -> None:
    """A synthetic walk: M2* = diag(1, 0.5, 1e-4) → the third coordinate, 5000× lighter than
    the next, is named; diag(1, 0.5, 0.2) → none; two light ones → both."""

    def walk(diag: list[float]) -> ReferenceWalk:
        M = np.diag(diag)
        return ReferenceWalk(
            np.linspace(0, 1, 3), np.array([M] * 3), np.full(3, 5.0), np.full(3, 20.0),
            20.0 * M, 1e-3, ("a", "b", "c"),
        )  # fmt: skip

    light = light_coordinates(walk([1.0, 0.5, 1e-4]))
    assert light is not None and light.names == ("c",)
    assert light.ratio == pytest.approx(0.5 / 1e-4, rel=1e-9)
    assert light_coordinates(walk([1.0, 0.5, 0.2])) is None
    both = light_coordinates(walk([1.0, 2e-4, 1e-4]))
    assert both is not None and both.names == ("b", "c")
    floor = layer_floor(walk([1.0, 0.5, 1e-4]), 1000.0)
    assert floor.width == pytest.approx(2.0 * 25e-3 / (1e-4 * (2 - 20e-3)), rel=1e-9)


# ---------------------------------------------------------------- hints match the cause
def remedies(kind: str, eps: float, floor: float = 0.0, auto: Any = None) -> list[str]:
    robust = RobustTerm(11.0, eps, BoundaryLayer(kind, 1.0, floor))
    M2 = np.diag([1.0, 1e-3])
    return chattering_remedies(robust, 1000.0, 0.05, 0.06, M2, ["big", "small"], auto)


def test_remedies_never_propose_what_is_set() -> None:
    for kind, floor in (("constant", 0.0), ("exponential", 0.0), ("exponential_floor", 0.3)):
        text = " | ".join(remedies(kind, 0.1, floor))
        assert f'layer = "{kind}"' not in text, text
        assert "locking small" in text  # the light coordinate, 1000× lighter
    assert "Hz" not in " | ".join(remedies("exponential", 0.1))  # no rate keeps up with e^-t
    assert "epsilon >= 0.12" in " | ".join(remedies("constant", 0.1))
    walk = ReferenceWalk(
        np.zeros(1), np.eye(2)[None], np.full(1, 11.0), np.zeros(1), np.eye(2), 1e-3,
        ("big", "small"),
    )  # fmt: skip
    auto = layer_floor(walk, 1000.0)
    text = " | ".join(remedies("constant", 0.05, auto=auto))
    assert 'epsilon = "auto"' not in text and "epsilon_margin" in text


def test_chattering_warning_on_a_constant_layer_does_not_propose_it() -> None:
    """The issue's case: a layer already constant but too thin. The warning names the width,
    the limit and what applies: a wider ε, a higher rate (no 'layer = "constant"')."""
    d = spec(PAPER)
    d["controller"]["robust"].update(layer="constant", epsilon=0.03)
    exp = build_experiment(scenario(d, PAPER), duration=0.2)
    with pytest.warns(ChatteringWarning) as caught:
        exp.run()
    text = str(caught[0].message)
    assert "0.03" in text and "0.0605" in text
    assert 'layer = "constant"' not in text
    assert "epsilon >= 0.121" in text and "a rate of 4.03e+03 Hz" in text


def test_unstable_optimal_term_is_named_with_an_applicable_fix() -> None:
    """Δt λmax(M2*⁻¹R⁻¹) ≥ 2: a warning with a given R⁻¹ (it proposes Rinv = "inertia"), a
    warning naming the bandwidth when Rinv = "inertia" is already set, and a refusal with
    epsilon = "auto" (no layer helps)."""
    d = spec(PAPER)
    d["controller"]["Rinv"] = 5000.0
    with pytest.warns(SampledStabilityWarning, match=r"= 5 >= 2.*Rinv = \"inertia\""):
        build_experiment(scenario(d, PAPER), duration=0.5)
    d["controller"].update(Rinv="inertia", bandwidth=3000.0)
    with pytest.warns(SampledStabilityWarning) as caught:
        build_experiment(scenario(d, PAPER), duration=0.5)
    text = str(caught[0].message)
    assert "bandwidth below 2e+03" in text and 'Rinv = "inertia"' not in text
    del d["controller"]["robust"]["epsilon"], d["controller"]["robust"]["layer"]
    with pytest.raises(InvalidGains, match=r"sampled_stability.*bandwidth below") as exc:
        build_experiment(scenario(d, PAPER), duration=0.5)
    assert exc.value.condition == "sampled_stability"


def test_optimal_term_advice_is_empty_when_stable() -> None:
    exp = build_experiment(scenario(spec(PAPER), PAPER), duration=0.5)
    c = exp.controller
    walk = walk_reference(
        exp.scenario.dynamics, exp.reference, exp.scenario.q0, 0.5, 1000.0, c.gains.Rinv, 11.0,
        samples=3,
    )  # fmt: skip
    assert optimal_term_advice(walk, 1000.0, "given", 20.0) == ""
    text = optimal_term_advice(walk, 5.0, "given", 20.0)
    assert "= 4 >= 2" in text and "above 10 Hz" in text and "down by 2x" in text


@pytest.mark.parametrize(
    ("robust", "match", "absent"),
    [
        ({"layer": "exponential"}, "exponential_floor", 'set epsilon = "auto"'),
        ({"epsilon": 0.1, "epsilon_margin": 3.0}, 'set epsilon = "auto"', "exponential_floor"),
    ],
)
def test_spec_refusals_name_the_cause(robust: dict[str, Any], match: str, absent: str) -> None:
    """epsilon = "auto" (the default) with the paper's shrinking layer is refused naming the
    two layers that keep a floor; epsilon_margin beside a numeric ε is refused too."""
    d = spec(PAPER)
    d["controller"]["robust"] = robust
    with pytest.raises(SpecError, match=match) as exc:
        validate_spec(d)
    assert absent not in str(exc.value)
    assert "\n" not in str(exc.value)


def test_rinv_defaults_to_the_inertia() -> None:
    """No Rinv: R⁻¹ = bandwidth × M2*(q0) (bandwidth 20 by default)."""
    path = ROBOTS / "ur5_sphere.toml"
    d = spec(path)
    for key in ("Rinv", "bandwidth"):
        d["controller"].pop(key)
    exp = build_experiment(scenario(d, path), duration=0.5)
    M2 = exp.scenario.dynamics.compute(exp.scenario.q0).M2
    np.testing.assert_allclose(exp.controller.gains.Rinv, 20.0 * M2, rtol=1e-12, atol=1e-14)


def test_robot_defaults_and_the_papers() -> None:
    """With nothing but kind = "mnif" the defaults are read from the robot: rho = "bounds",
    epsilon = "auto", a constant layer, the inertia metric, the commanded force feed-forward.
    A number for ε brings the paper's: the exponential layer, the Euclidean metric, (20)'s
    desired feed-forward. Each can be set against its default, and reaches the controller."""
    d = spec(XARM)
    cs = validate_spec(d).controller
    assert cs.robust.rho == "bounds" and cs.robust.epsilon == "auto"
    assert (cs.robust.layer_kind, cs.robust.metric_kind) == ("constant", "inertia")
    assert cs.feedforward_kind == "commanded"
    d["controller"]["robust"] = {"epsilon": 0.1}
    cs = validate_spec(d).controller
    assert (cs.robust.layer_kind, cs.robust.metric_kind) == ("exponential", "euclidean")
    assert cs.feedforward_kind == "desired"
    d["controller"]["robust"] = {"metric": "euclidean"}
    d["controller"]["force_feedforward"] = "desired"
    exp = build_experiment(scenario(d, XARM), duration=0.2)
    assert exp.controller.robust.metric == "euclidean"
    assert exp.controller.force_feedforward == "desired"
    assert exp.description["layer_metric"] == "euclidean"
    assert exp.description["force_feedforward"] == "desired"
    paper = validate_spec(spec(PAPER)).controller
    assert paper.robust.metric_kind == "euclidean" and paper.feedforward_kind == "desired"
    with pytest.raises(SpecError, match="metric"):
        validate_spec({**spec(XARM), "controller": {"robust": {"metric": "diagonal"}}})
