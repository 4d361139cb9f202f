"""Bounds on a run's work and output, checked before it starts.

A run's cost is known from its settings alone: ``duration × rate`` control ticks, each with
``substeps`` RK4 steps of 4 stages (one plant evaluation each), and a log of one row of
:func:`log_columns` float64 values per tick, preallocated for the whole run. A run past
:data:`MAX_RK_STAGES` or :data:`MAX_LOG_BYTES`, or with fewer than :data:`MIN_TICKS` ticks,
is refused with the numbers and the fix, before anything is allocated or simulated.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from ..errors import RunSizeError

#: At most this many plant evaluations (RK4 stages: ticks × substeps × 4); about 20 min of
#: the fast path's two-link plant.
MAX_RK_STAGES = 10**8
#: At most this many bytes of log (float64 columns × ticks); the loop holds it in memory.
MAX_LOG_BYTES = 2**30
#: A run needs at least this many control ticks (one tick has no time step to report).
MIN_TICKS = 2
#: ``replay.html`` holds at most this many frames (longer runs are shown at a lower frame
#: rate): 10 min at 30 frames per simulated second.
MAX_REPLAY_FRAMES = 18_000
#: Disk space estimated for ``replay.html`` when its meshes are not known: meshes and meshcat's
#: JavaScript, then per frame.
REPLAY_FIXED_BYTES = 16 * 2**20
REPLAY_FRAME_BYTES = 4096
#: With the meshes known (``mesh_bytes``): the replay embeds them in base64 (×4/3, measured
#: ×1.39 with msgpack on the UR5's 6.7 MB), meshcat's JavaScript, the overlay, and per frame
#: per moving object (measured 1.9 kB a frame for the two-link arm, 2.4 kB for the UR5).
REPLAY_MESH_FACTOR = 1.5
REPLAY_PAGE_BYTES = 64 * 2**10
REPLAY_OBJECT_FRAME_BYTES = 512
#: meshcat's JavaScript when its file cannot be found (0.85 MB in meshcat 0.3.2).
REPLAY_SCRIPT_BYTES = 2**20
#: Disk space estimated for each figure (PNG at 110 dpi: 20–50 kB measured).
FIGURE_BYTES = 128 * 2**10
MEASURED_FIGURE_BYTES = 64 * 2**10
#: metrics.json, plant.urdf and the lock: a margin.
OTHER_BYTES = 2**20
#: The same with plant.urdf's size known (``urdf_bytes``).
RECORD_BYTES = 256 * 2**10
#: Log columns a task-space run adds (p_d, p_tool, axis_error).
TASK_COLUMNS = 7


class RunBudget(NamedTuple):
    """A run's size, from its settings.

    Attributes:
        ticks: Control ticks (duration × rate).
        rk_stages: Plant evaluations of the fixed-step integrator (ticks × substeps × 4),
            or None for the adaptive one.
        log_columns: float64 values logged per tick.
        log_bytes: The log's size in memory (ticks × columns × 8) [bytes]; ``log.npz`` is
            compressed, so at most this on disk.
        disk_bytes: Disk space the run's folder needs, an upper estimate [bytes].
    """

    ticks: int
    rk_stages: int | None
    log_columns: int
    log_bytes: int
    disk_bytes: int


def log_columns(nv: int, p: int, m: int) -> int:
    """float64 values per log row: t; q, v, tau (nv each); x2, x2d (p); lam, lam_d, phi (m);
    V, rho, width, drift."""
    return 1 + 3 * nv + 2 * p + 3 * m + 4


def _human(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} PB"  # pragma: no cover


def check_run_budget(
    duration: float,
    rate: float,
    *,
    substeps: int = 1,
    integrator: str = "rk4",
    nv: int,
    p: int,
    m: int,
    mesh_bytes: int | None = None,
    urdf_bytes: int | None = None,
    task: bool = False,
) -> RunBudget:
    """Check a run's size before it starts; return it.

    Args:
        duration: Simulated time [s].
        rate: Control rate [Hz].
        substeps: RK4 steps per control period.
        integrator: ``"rk4"`` (fixed step, counted) or ``"scipy"`` (adaptive, not counted).
        nv: Joints; ``p`` position coordinates; ``m`` constraint rows.
        mesh_bytes: The bytes of the robot's visual meshes (the replay embeds them), when
            known: then :attr:`RunBudget.disk_bytes` is sized from the run's real outputs
            (meshcat's script, the meshes, the frames, the figures); else from fixed margins.
        urdf_bytes: The bytes of ``plant.urdf``, when known.
        task: A task-space run (its log has the tool paths).

    Raises:
        RunSizeError: A duration or rate that is not a finite positive number, fewer than
            :data:`MIN_TICKS` ticks, more than :data:`MAX_RK_STAGES` plant evaluations, or a
            log over :data:`MAX_LOG_BYTES` (the message gives the numbers and the fix).
    """
    duration, rate, substeps = float(duration), float(rate), int(substeps)
    for name, value in (("duration", duration), ("rate", rate)):
        if not (math.isfinite(value) and value > 0):
            raise RunSizeError(
                "ticks", value, MIN_TICKS, f"{name} = {value} must be > 0 and finite"
            )
    what = f"duration = {duration:.6g} s at rate = {rate:.6g} Hz"
    fix = "shorten the duration (--duration, [simulation] duration) or lower [controller] rate"
    ticks_f = duration * rate
    if math.isfinite(ticks_f) and round(ticks_f) < MIN_TICKS:
        raise RunSizeError(
            "ticks",
            ticks_f,
            MIN_TICKS,
            f"{what} gives {round(ticks_f)} control tick(s); a run needs at least {MIN_TICKS}: "
            f"make the duration at least {MIN_TICKS / rate:.3g} s",
        )
    cols = log_columns(nv, p, m)
    log_f = ticks_f * cols * 8.0
    if not log_f <= MAX_LOG_BYTES:
        raise RunSizeError(
            "log_bytes",
            log_f,
            MAX_LOG_BYTES,
            f"{what} is {ticks_f:.3g} ticks, a log of {_human(log_f)} ({cols} float64 columns a "
            f"tick), over the limit of {_human(MAX_LOG_BYTES)} (at most "
            f"{MAX_LOG_BYTES // (cols * 8):.3g} ticks); {fix}",
        )
    ticks = round(ticks_f)
    stages: int | None = None
    if integrator == "rk4":
        stages_f = ticks_f * substeps * 4.0
        if not stages_f <= MAX_RK_STAGES:
            raise RunSizeError(
                "rk_stages",
                stages_f,
                MAX_RK_STAGES,
                f"{what} with substeps = {substeps} is {stages_f:.3g} RK4 stages (ticks x "
                f"substeps x 4), over the limit of {MAX_RK_STAGES:.3g}; lower [simulation] "
                f"substeps, or {fix}",
            )
        stages = ticks * substeps * 4
    frames = int(min(duration * 30.0, MAX_REPLAY_FRAMES) + 2)
    figures = 3 + nv + (1 if task else 0)
    if mesh_bytes is None:
        disk = (
            ticks * cols * 8
            + REPLAY_FIXED_BYTES
            + frames * REPLAY_FRAME_BYTES
            + figures * FIGURE_BYTES
            + OTHER_BYTES
        )
    else:
        replay = (
            replay_script_bytes()
            + REPLAY_PAGE_BYTES
            + int(REPLAY_MESH_FACTOR * mesh_bytes)
            + frames * (nv + 4) * REPLAY_OBJECT_FRAME_BYTES
        )
        log = ticks * (cols + (TASK_COLUMNS if task else 0)) * 8  # at most, before compression
        disk = log + replay + figures * MEASURED_FIGURE_BYTES + RECORD_BYTES + (urdf_bytes or 0)
    return RunBudget(ticks, stages, cols, ticks * cols * 8, disk)


def replay_script_bytes() -> int:
    """The size of meshcat's JavaScript, which every ``replay.html`` inlines (found without
    importing meshcat); :data:`REPLAY_SCRIPT_BYTES` when it cannot be found."""
    import importlib.util
    import os

    try:
        spec = importlib.util.find_spec("meshcat")
        roots = list(spec.submodule_search_locations or []) if spec is not None else []
    except (ImportError, ValueError):
        roots = []
    for root in roots:
        path = os.path.join(root, "viewer", "dist", "main.min.js")
        try:
            return os.path.getsize(path)
        except OSError:
            continue
    return REPLAY_SCRIPT_BYTES


__all__ = [
    "MAX_LOG_BYTES",
    "MAX_REPLAY_FRAMES",
    "MAX_RK_STAGES",
    "MIN_TICKS",
    "RunBudget",
    "check_run_budget",
    "log_columns",
]
