"""Scalar figures of merit of a run (``metrics.json``).

Norms are over the position coordinates (for position errors, rad or m) and over the
constraint rows (for force errors, N); ``*_final`` is the maximum over the last 20 % of the
run's ticks; RMS is over all ticks. Rows whose multiplier is a torque (a tool axis's, an
orientation's: ``ConstraintSet.row_units`` "N m") are kept out of the force errors and give
``moment_error_rms`` and ``moment_error_final`` [N m] instead.

A task-space run (``[trajectory] space = "task"``) logs the desired and actual tool points
``p_d``, ``p_tool`` (k, 3) [m] and, with a tool ``axis``, ``axis_error`` (k,) [rad]; its
metrics add ``task_position_error_rms`` and ``task_position_error_final`` [m] (the distance
|p_tool − p_d|) and ``task_orientation_error_max`` [rad].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import ConstrainedControlError
from ..simulation.simulate import SimulationResult

FINAL_FRACTION = 0.2


def _final_slice(n: int) -> slice:
    return slice(max(0, math.floor(n * (1.0 - FINAL_FRACTION))), n)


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
    ``lyapunov_initial``/``lyapunov_final`` [J], ``chattering_time`` [s or null], ``steps``,
    ``sim_time_s``, ``wall_time_s``, ``realtime_factor`` (simulated s per wall s); for a
    task-space run also ``task_position_error_rms``, ``task_position_error_final`` [m] and,
    with a tool axis, ``task_orientation_error_max`` [rad] (:func:`task_metrics`).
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
    tau = log["tau"]
    tv = np.abs(np.diff(tau, axis=0)).sum(axis=0) if n > 1 else np.zeros(tau.shape[1])
    V = log["V"]
    dt = float(log["t"][1] - log["t"][0]) if n > 1 else 0.0
    sim_time = float(log["t"][-1] + dt)

    def finite(x: float) -> float | None:
        return float(x) if math.isfinite(x) else None

    out.update(
        position_error_rms=float(np.sqrt(np.mean(pos**2))),
        position_error_final=float(pos[fin].max()),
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
        chattering_time=result.chattering_time,
        sim_time_s=sim_time,
        wall_time_s=float(result.wall_time),
        realtime_factor=float(sim_time / result.wall_time) if result.wall_time > 0 else None,
        projections=int(result.extra.get("projections", 0)),
    )
    out.update(task_metrics(log))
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
