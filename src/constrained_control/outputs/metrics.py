"""Scalar figures of merit of a run (``metrics.json``).

Norms are over the position coordinates (for position errors, rad or m) and over the
constraint rows (for force errors, N); ``*_final`` is the maximum over the last 20 % of the
run's ticks; RMS is over all ticks. Rows whose multiplier is a torque (a tool axis's, an
orientation's: ``ConstraintSet.row_units`` "N m") are kept out of the force errors and give
``moment_error_rms`` and ``moment_error_final`` [N m] instead.

Chattering is reported twice: ``chattering_predicted_s``, when the controller predicted it
(the boundary layer εφ(t) crossing the sampled-stability limit ρ²Δt/(2λmin(M2*)), conventions
§4), and ``chattering_onset_s``, when the torque log shows it (:func:`chattering_onset`). The
two differ: below the limit the sampled loop inside the layer is unstable, but the
oscillation starts from round-off and needs time to grow (the paper's run: predicted at
0.503 s, seen at 1.023 s).

A task-space run (``[trajectory] space = "task"``) logs the desired and actual tool points
``p_d``, ``p_tool`` (k, 3) [m] and, with a tool ``axis``, ``axis_error`` (k,) [rad]; its
metrics add ``task_position_error_rms`` and ``task_position_error_final`` [m] (the distance
|p_tool − p_d|) and ``task_orientation_error_max`` [rad].

With the URDF's limits on (``[robot] limits``, the log's ``limit_*`` entries), the metrics add
``saturation_time_s`` (per joint: seconds its commanded |τ| exceeded its effort limit, held
for a control period, so the plant applied the limit), ``saturation_time_total_s`` (seconds any
joint did) and ``joint_limit_violation_max`` [rad or m] (how far q passed a position limit,
0 when it never did). ``metrics.json``'s ``warnings`` lists the run's warnings (saturation,
velocity limits: ``SimulationResult.warnings``) and those of writing the run.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import ConstrainedControlError
from ..simulation.outcome import (
    FINAL_FRACTION,
    final_slice,
    limit_violation,
    saturation_times,
    tracking_errors,
)
from ..simulation.simulate import SimulationResult

#: Chattering detector (:func:`chattering_onset`): consecutive alternating ticks needed.
CHATTER_WINDOW = 20
#: Chattering detector: the alternating amplitude must exceed this fraction of the joint's
#: peak |τ| over the run.
CHATTER_FRACTION = 0.01


def chattering_onset(
    t: np.ndarray,
    tau: np.ndarray,
    window: int = CHATTER_WINDOW,
    fraction: float = CHATTER_FRACTION,
) -> float | None:
    r"""When the torque log starts to chatter [s], or None if it never does.

    A sampled loop that is unstable inside the boundary layer flips r, and with it τ, at every
    sample: τ_j ≈ c + A(−1)^k. The detector looks for exactly that signature, joint by joint:

    - tick k (1 ≤ k ≤ N − 2) *alternates* on joint j when the torque steps before and after it
      have opposite signs, :math:`(	au_{k+1} - 	au_k)(	au_k - 	au_{k-1}) < 0`, with an
      alternating amplitude :math:`a_k = |	au_{k+1} - 2	au_k + 	au_{k-1}|/4` (exactly A for
      c + A(−1)^k) above ``fraction`` (1 %) of that joint's peak |τ| over the run;
    - the onset is the time of the first tick that begins ``window`` (20) consecutive
      alternating ticks on one joint.

    A smooth torque never alternates (its second difference is O(τ̈ Δt²)); a start-up
    transient alternates a few ticks at most; white noise alternates 20 times in a row with
    probability 2⁻¹⁹ ≈ 2e-6 per tick, and only counts when it is 1 % of the peak torque.

    Args:
        t: (N,) tick times [s].
        tau: (N, n) joint torques [N m].
        window: Consecutive alternating ticks needed (≥ 2).
        fraction: Threshold on the alternating amplitude, as a fraction of the peak |τ_j|.

    Returns:
        The onset time [s], or None.
    """
    tau = np.asarray(tau, dtype=float)
    t = np.asarray(t, dtype=float)
    if tau.ndim != 2 or tau.shape[0] < window + 2 or window < 2:
        return None
    with np.errstate(all="ignore"):
        d = np.diff(tau, axis=0)  # (N-1, n): d[i] = τ[i+1] − τ[i]
        alternating = d[1:] * d[:-1] < 0.0  # tick i+1
        amplitude = np.abs(d[1:] - d[:-1]) / 4.0
        peak = np.max(np.abs(np.where(np.isfinite(tau), tau, 0.0)), axis=0)
        flags = alternating & (amplitude > fraction * peak) & (peak > 0.0)
    kernel = np.ones(window, dtype=int)
    first: int | None = None
    for j in range(tau.shape[1]):
        runs = np.convolve(flags[:, j].astype(int), kernel, mode="valid")
        hits = np.flatnonzero(runs == window)
        if hits.size and (first is None or hits[0] < first):
            first = int(hits[0])
    return None if first is None else float(t[first + 1])


_final_slice = final_slice


def compute_metrics(
    result: SimulationResult,
    joint_names: list[str],
    row_units: Sequence[str] | None = None,
) -> dict[str, Any]:
    """The metrics of a run.

    ``row_units`` gives each constraint row's unit (``ConstraintSet.row_units``): the force
    errors are over the "N" rows (0 when there are none), and rows in "N m" (a tool axis, an
    orientation) add ``moment_error_rms`` and ``moment_error_final`` [N m]. Without it every
    row counts as a force.

    Keys: ``status``, ``reason``, ``position_error_rms``, ``position_error_final`` (rad or m),
    ``force_error_rms``, ``force_error_final`` [N], (with rows in N m) ``moment_error_rms``,
    ``moment_error_final`` [N m], ``constraint_violation_max`` [m] (drift before projection),
    ``torque_peak`` (per joint, N m), ``torque_total_variation`` (per joint and
    ``torque_total_variation_sum``: Σ|τ_k+1 − τ_k|, a chattering measure, N m),
    ``lyapunov_initial``/``lyapunov_final`` [J], ``chattering_predicted_s`` (the controller's
    prediction) and ``chattering_onset_s`` (:func:`chattering_onset` on the torque log) [s or
    null], ``steps``,
    ``sim_time_s``, ``wall_time_s``, ``realtime_factor`` (simulated s per wall s); for a
    task-space run also ``task_position_error_rms``, ``task_position_error_final`` [m] and,
    with a tool axis, ``task_orientation_error_max`` [rad] (:func:`task_metrics`); with limits
    on, ``saturation_time_s``, ``saturation_time_total_s``, ``joint_limit_violation_max``
    (:func:`limit_metrics`).
    """
    with np.errstate(all="ignore"):  # a run that blew up gives inf, reported as such
        return _compute(result, joint_names, row_units)


def _compute(
    result: SimulationResult, joint_names: list[str], row_units: Sequence[str] | None
) -> dict[str, Any]:
    log = result.log
    n = int(log["t"].size)
    out: dict[str, Any] = {"status": result.status, "reason": result.reason, "steps": n}
    if n == 0:
        out.update(sim_time_s=0.0, wall_time_s=result.wall_time)
        return out
    pos = np.linalg.norm(log["x2"] - log["x2d"], axis=1)
    err = np.asarray(log["lam"]) - np.asarray(log["lam_d"])
    units = ["N"] * err.shape[1] if row_units is None else list(row_units)
    if len(units) != err.shape[1]:
        raise ConstrainedControlError(
            f"row_units has {len(units)} units for {err.shape[1]} constraint rows; give one per "
            "row (ConstraintSet.row_units)"
        )
    is_force = np.array([u == "N" for u in units], dtype=bool).reshape(-1)
    force = np.linalg.norm(err[:, is_force], axis=1)
    moment = np.linalg.norm(err[:, ~is_force], axis=1)
    fin = _final_slice(n)
    pos_final, _ = tracking_errors(log)
    tau = log["tau"]
    tv = np.abs(np.diff(tau, axis=0)).sum(axis=0) if n > 1 else np.zeros(tau.shape[1])
    V = log["V"]
    dt = float(log["t"][1] - log["t"][0]) if n > 1 else 0.0
    sim_time = float(log["t"][-1] + dt)

    def finite(x: float) -> float | None:
        return float(x) if math.isfinite(x) else None

    out.update(
        position_error_rms=float(np.sqrt(np.mean(pos**2))),
        position_error_final=pos_final,
        position_error_max=float(pos.max()),
        force_error_rms=float(np.sqrt(np.mean(force**2))),
        force_error_final=float(force[fin].max()),
        **(
            {
                "moment_error_rms": float(np.sqrt(np.mean(moment**2))),
                "moment_error_final": float(moment[fin].max()),
            }
            if not is_force.all()
            else {}
        ),
        constraint_violation_max=float(log["drift"].max()),
        torque_peak={
            name: float(x) for name, x in zip(joint_names, np.abs(tau).max(axis=0), strict=True)
        },
        torque_total_variation={name: float(x) for name, x in zip(joint_names, tv, strict=True)},
        torque_total_variation_sum=float(tv.sum()),
        lyapunov_initial=finite(V[0]),
        lyapunov_final=finite(V[-1]),
        chattering_predicted_s=result.chattering_time,
        chattering_onset_s=chattering_onset(log["t"], tau),
        sim_time_s=sim_time,
        wall_time_s=float(result.wall_time),
        realtime_factor=float(sim_time / result.wall_time) if result.wall_time > 0 else None,
        projections=int(result.extra.get("projections", 0)),
    )
    out.update(task_metrics(log))
    out.update(limit_metrics(log, joint_names))
    return out


def limit_metrics(log: dict[str, np.ndarray], joint_names: list[str]) -> dict[str, Any]:
    """The limit metrics of a log with the plant's ``limit_*`` entries (empty without them).

    ``saturation_time_s``: per joint, the seconds its drive saturated (commanded |τ| above
    the effort limit, each tick's torque held for one control period); ``saturation_time_total_s``:
    the seconds at least one drive did; ``joint_limit_violation_max``: the largest excursion of
    q past a position limit [rad or m] (0 when none).
    """
    out: dict[str, Any] = {}
    sat = saturation_times(log)
    if sat is not None:
        per, total = sat
        out["saturation_time_s"] = {
            name: float(x) for name, x in zip(joint_names, per, strict=True)
        }
        out["saturation_time_total_s"] = total
    viol = limit_violation(log)
    if viol is not None:
        out["joint_limit_violation_max"] = viol.amount
    return out


def task_metrics(log: dict[str, np.ndarray]) -> dict[str, Any]:
    """The task-space metrics of a log with ``p_d`` and ``p_tool`` (empty without them).

    ``task_position_error_rms``: RMS over the ticks of |p_tool − p_d| [m];
    ``task_position_error_final``: its maximum over the last 20 % [m];
    ``task_orientation_error_max``: the largest ``axis_error`` [rad] (the angle between the tool
    axis and the inward normal), when logged.
    """
    if "p_d" not in log or "p_tool" not in log:
        return {}
    n = int(np.asarray(log["p_d"]).shape[0])
    if n == 0:
        return {}
    with np.errstate(all="ignore"):
        d = np.linalg.norm(np.asarray(log["p_tool"]) - np.asarray(log["p_d"]), axis=1)
        out: dict[str, Any] = {
            "task_position_error_rms": float(np.sqrt(np.mean(d**2))),
            "task_position_error_final": float(d[_final_slice(n)].max()),
        }
        if "axis_error" in log:
            a = np.asarray(log["axis_error"], dtype=float)
            out["task_orientation_error_max"] = float(np.max(a)) if a.size else None
    return out


def json_safe(value: Any, path: str = "", found: list[str] | None = None) -> Any:
    """``value`` with numpy scalars made Python numbers and non-finite floats made None
    (JSON has no inf or NaN); the dotted keys of the non-finite ones go into ``found``."""
    if isinstance(value, dict):
        return {
            str(k): json_safe(v, f"{path}.{k}" if path else str(k), found) for k, v in value.items()
        }
    if isinstance(value, list | tuple):
        return [json_safe(v, f"{path}[{i}]", found) for i, v in enumerate(value)]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist(), path, found)
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        x = float(value)
        if math.isfinite(x):
            return x
        if found is not None:
            found.append(path)
        return None
    if value is None or isinstance(value, str):
        return value
    return str(value)


__all__ = [
    "CHATTER_FRACTION",
    "CHATTER_WINDOW",
    "FINAL_FRACTION",
    "chattering_onset",
    "compute_metrics",
    "json_safe",
    "limit_metrics",
    "task_metrics",
]
