"""Chattering, predicted and observed (outputs/metrics.py): the detector on synthetic torque
logs with a known onset, and on the paper's scenario, where the torque log chatters about
0.5 s after the prediction (the true arm is heavier than the nominal one)."""

from __future__ import annotations

import math
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from constrained_control.experiment import build_experiment
from constrained_control.outputs import compute_metrics
from constrained_control.outputs.metrics import CHATTER_FRACTION, CHATTER_WINDOW, chattering_onset
from constrained_control.scenario import Scenario
from constrained_control.spec import validate_spec

PAPER = Path(__file__).resolve().parents[1] / "robots" / "two_link" / "paper.toml"
DT = 1e-3


def smooth_log(seconds: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """A smooth two-joint torque (the paper's shapes): τ = [8 + 5 sin 1.26 t, 3 cos 1.26 t]."""
    t = np.arange(round(seconds / DT)) * DT
    return t, np.column_stack([8.0 + 5.0 * np.sin(1.26 * t), 3.0 * np.cos(1.26 * t)])


def test_detector_finds_a_known_onset_exactly() -> None:
    """A (−1)^k oscillation of 0.2 N m (1.5 % of the 13 N m peak) added from tick 1500 on
    joint 0: the onset is tick 1500's time (its alternation is only seen from the next tick,
    whose neighbours both differ from it: tick 1500 itself steps once, so ± one tick)."""
    t, tau = smooth_log()
    k0 = 1500
    tau[k0:, 0] += 0.2 * (-1.0) ** np.arange(tau.shape[0] - k0)
    onset = chattering_onset(t, tau)
    assert onset is not None
    assert abs(onset - t[k0]) <= DT + 1e-12


def test_detector_follows_a_growing_oscillation() -> None:
    """An oscillation growing 5 % a tick from 1e-12 N m (a sampled instability from round-off):
    the onset is where its amplitude passes 1 % of the peak, computed in closed form."""
    t, tau = smooth_log()
    k0 = 500
    k = np.arange(tau.shape[0] - k0)
    tau[k0:, 1] += 1e-12 * 1.05**k * (-1.0) ** k
    tau[:, 1] = np.clip(tau[:, 1], -5.0, 5.0)  # the oscillation saturates, as a real one does
    onset = chattering_onset(t, tau)
    peak = np.abs(tau[:, 1]).max()
    # a_k = |Δ²τ|/4 = A_k (1 + 2·1.05 + 1.05²)/(4 · 1.05) for A_k = 1e-12 · 1.05^k
    growth = (1 + 2 * 1.05 + 1.05**2) / (4 * 1.05)
    first = math.ceil(math.log(CHATTER_FRACTION * peak / (1e-12 * growth)) / math.log(1.05))
    assert onset is not None
    assert abs(onset - t[k0 + first]) <= 2 * DT + 1e-12


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_detector_ignores_smooth_torque_noise_and_transients(seed: int) -> None:
    """Smooth torque with white noise at 0.5 % of the peak, or at 5 % (then alternations are
    frequent, but 20 in a row have probability 2e-6 a tick), and a 10-tick start-up ringing
    of 4 N m: no onset. The same noise from tick 2000 as a (−1)^k oscillation: found."""
    rng = np.random.default_rng(seed)
    t, tau = smooth_log()
    assert chattering_onset(t, tau) is None
    assert chattering_onset(t, tau + 0.005 * 13.0 * rng.normal(size=tau.shape)) is None
    noisy = tau + 0.05 * 13.0 * rng.normal(size=tau.shape)
    assert chattering_onset(t, noisy) is None
    ringing = tau.copy()
    ringing[:10, 0] += 4.0 * (-1.0) ** np.arange(10)
    assert chattering_onset(t, ringing) is None
    ringing[2000:, 0] += 0.5 * (-1.0) ** np.arange(tau.shape[0] - 2000)
    onset = chattering_onset(t, ringing)
    assert onset is not None and abs(onset - t[2000]) <= DT + 1e-12


def test_detector_edge_cases() -> None:
    t, tau = smooth_log(0.01)
    assert chattering_onset(t[: CHATTER_WINDOW + 1], tau[: CHATTER_WINDOW + 1]) is None
    assert chattering_onset(t, np.zeros_like(tau)) is None  # no torque: nothing to flip
    blown = tau.copy()
    blown[5:] = np.inf
    assert chattering_onset(t, blown) is None


def paper_run(nominal_plant: bool) -> tuple[dict, dict[str, np.ndarray]]:
    d = tomllib.loads(PAPER.read_text(encoding="utf-8"))
    if nominal_plant:
        del d["plant"]
    exp = build_experiment(Scenario.from_spec(validate_spec(d), PAPER.parent, PAPER), duration=3.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = exp.run()
    assert result.ok, result.reason
    return compute_metrics(result, exp.scenario.robot.joint_names), result.log


def test_paper_chatters_after_the_prediction() -> None:
    """The paper's scenario: predicted at ln(0.1/0.0605) = 0.503 s (the nominal M2* = 1 kg m²),
    seen in the torque log at 1.023 s, where the shoulder's |Δτ| jumps from ≈ 0.005 to ≈ 12 N m.
    The true arm's M2* is a + b = 1.45 kg m² (qe = π/2), so its sampled loop goes unstable only
    once εφ < 0.0605/1.45, at t = ln(0.1 · 1.45/0.0605) = 0.874 s, and the oscillation then
    grows from round-off for ~0.15 s. With the nominal model as the plant the onset follows
    the prediction by the same growth time (measured 0.654 s)."""
    m, log = paper_run(nominal_plant=False)
    predicted = math.log(0.1 / (11.0**2 * 1e-3 / 2.0))
    true_crossing = math.log(0.1 * 1.45 / (11.0**2 * 1e-3 / 2.0))
    assert m["chattering_predicted_s"] == pytest.approx(predicted, abs=1.1e-3)
    onset = m["chattering_onset_s"]
    assert onset is not None and true_crossing < onset < true_crossing + 0.25
    assert onset == pytest.approx(1.023, abs=0.01)
    t, step = log["t"][1:], np.abs(np.diff(log["tau"][:, 0]))
    before = step[(t > 0.1) & (t < onset - 0.02)]
    after = step[(t > onset + 0.02) & (t < onset + 0.5)]
    assert before.max() < 0.01 and np.median(after) > 5.0
    nominal, _ = paper_run(nominal_plant=True)
    assert nominal["chattering_predicted_s"] == pytest.approx(predicted, abs=1.1e-3)
    assert predicted < nominal["chattering_onset_s"] < predicted + 0.25
