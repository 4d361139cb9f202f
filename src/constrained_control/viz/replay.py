"""Replays of a finished run: a self-contained ``replay.html``, or the live viewer again."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import meshcat.animation as ma
import numpy as np

from ..outputs.budget import MAX_REPLAY_FRAMES
from .scene import TaskScene, _line
from .static import static_visualizer

FPS = 30


def frame_rows(t: np.ndarray, fps: float = FPS) -> np.ndarray:
    """Log rows shown at ``fps`` frames per simulated second (always the first and last)."""
    if t.size == 0:
        return np.zeros(0, dtype=int)
    end = float(t[-1]) if np.isfinite(t[-1]) else 0.0
    times = np.arange(0.0, end + 1e-12, 1.0 / fps)
    rows = np.searchsorted(t, times).clip(0, t.size - 1)
    return np.unique(np.append(rows, t.size - 1))


def replay_fps(t: np.ndarray, fps: int = FPS, max_frames: int = MAX_REPLAY_FRAMES) -> float:
    """The frame rate of a replay: ``fps``, lowered so that a long run has at most
    ``max_frames`` frames."""
    end = float(t[-1]) if t.size and np.isfinite(t[-1]) else 0.0
    return float(fps) if end * fps <= max_frames else max_frames / end


#: Forces beyond this are drawn at this size [N] (an arrow longer than any scene; the log
#: keeps the true value).
FORCE_DRAW_LIMIT = 1e6


def _drawable(x: np.ndarray) -> np.ndarray:
    y = np.nan_to_num(np.asarray(x, dtype=float), nan=0.0, posinf=FORCE_DRAW_LIMIT)
    return np.clip(y, -FORCE_DRAW_LIMIT, FORCE_DRAW_LIMIT)


def _split(T: np.ndarray) -> tuple[np.ndarray, list[float]] | None:
    """A transform as meshcat's animation tracks want it (a rigid transform and a scale), or
    None when it is not a finite, invertible one."""
    if not np.all(np.isfinite(T)):
        return None
    scale = np.linalg.norm(T[:3, :3], axis=0)
    if not (np.all(scale > 1e-12) and np.all(np.isfinite(scale))):
        return None
    R = np.eye(4)
    R[:3, :3] = T[:3, :3] / scale
    R[:3, 3] = T[:3, 3]
    if not np.allclose(R[:3, :3].T @ R[:3, :3], np.eye(3), atol=1e-6):
        return None
    return R, [float(x) for x in scale]


def build_animation(
    scene: TaskScene,
    vis: Any,
    log: dict[str, np.ndarray],
    fps: float = FPS,
    notes: list[str] | None = None,
) -> Any:
    """Record the run as a meshcat animation in ``vis`` (the scene must be drawn).

    Each frame moves the robot and the force arrows; the actual trace appears chunk by chunk
    (a segment's ``visible`` property switches on at its frame). A state that gives no finite
    transform (a run that blew up) keeps the previous frame's pose, and forces are drawn at
    most :data:`FORCE_DRAW_LIMIT` N; both are reported in ``notes``.
    """
    rows = frame_rows(log["t"], fps)
    anim = ma.Animation(default_framerate=fps)
    skipped = 0
    clipped = bool(
        np.any(~(np.abs(log["lam"][rows]) <= FORCE_DRAW_LIMIT))
        or np.any(~(np.abs(log["lam_d"][rows]) <= FORCE_DRAW_LIMIT))
    )
    with np.errstate(all="ignore"):
        for i, k in enumerate(rows):
            q = log["q"][k]
            if not np.all(np.isfinite(q)):
                skipped += 1
                continue
            transforms = scene.state_transforms(
                q, _drawable(log["lam"][k]), _drawable(log["lam_d"][k])
            )
            with anim.at_frame(vis, i) as frame:
                for path, T in transforms.items():
                    # meshcat's animation tracks carry position, quaternion and scale apart
                    parts = _split(T)
                    if parts is None:
                        skipped += 1
                        continue
                    frame[path].set_transform(parts[0])
                    frame[path].set_property("scale", "vector3", parts[1])
        # the actual trace, in chunks of 5 frames
        pts = np.array([scene.frame_positions(log["q"][k]) for k in rows])
    chunk = 5
    for c, start in enumerate(range(0, max(len(rows) - 1, 0), chunk)):
        seg = pts[start : start + chunk + 1]
        if len(seg) < 2 or not np.all(np.isfinite(seg)):
            continue
        for j in range(seg.shape[1]):
            path = f"task/actual_path/{j}/{c}"
            vis[path].set_object(_line(seg[:, j], 0xD62728, 3.0))
            with anim.at_frame(vis, 0) as frame:
                frame[path].set_property("visible", "boolean", False)
            with anim.at_frame(vis, start + 1) as frame:
                frame[path].set_property("visible", "boolean", True)
    if notes is not None:
        if skipped:
            notes.append(f"replay: {skipped} non-finite poses not drawn (the run blew up)")
        if clipped:
            notes.append(f"replay: forces beyond {FORCE_DRAW_LIMIT:g} N drawn at that size")
    return anim


def write_replay_html(
    path: str | Path,
    scene: TaskScene,
    log: dict[str, np.ndarray],
    fps: int = FPS,
    notes: list[str] | None = None,
) -> Path:
    """Write the run as one self-contained HTML file (no network fetches; plays from file://).

    A run longer than :data:`~constrained_control.outputs.budget.MAX_REPLAY_FRAMES` frames
    at ``fps`` is shown at a lower frame rate (said in ``notes``), so the file stays bounded.
    The page plays the run once on opening; its playback bar (play/pause, time slider, speed,
    time readout ``t = … s``, simulated seconds) and legend are the screen-space overlay of
    :mod:`~constrained_control.viz.overlay`.

    Returns:
        The path written.
    """
    vis = static_visualizer("constrained-control replay")
    scene.draw(vis)
    if log["t"].size:
        rate = replay_fps(log["t"], fps)
        if rate < fps and notes is not None:
            notes.append(
                f"replay: {rate:.3g} frames per simulated second (at most "
                f"{MAX_REPLAY_FRAMES} frames)"
            )
        vis.set_animation(build_animation(scene, vis, log, rate, notes), play=True, repetitions=1)
    out = Path(path)
    out.write_text(vis.static_html(), encoding="utf-8")
    return out


def inline_html(
    scene: TaskScene, log: dict[str, np.ndarray] | None = None, height: int = 400
) -> str:
    """The scene (and, given a log, the run's animation) as an iframe for a notebook cell.

    The page is the same self-contained HTML as ``replay.html``, embedded with ``srcdoc``
    (escaped as meshcat's own ``render_static`` does), so no server is needed.
    """
    from meshcat.visualizer import srcdoc_escape

    vis = static_visualizer("constrained-control")
    scene.draw(vis)
    if log is not None and log["t"].size:
        rate = replay_fps(log["t"])
        vis.set_animation(build_animation(scene, vis, log, rate), play=True, repetitions=1)
    srcdoc = srcdoc_escape(vis.static_html())
    return (
        f'<div style="height: {height}px; width: 100%">'
        f'<iframe srcdoc="{srcdoc}" style="width: 100%; height: 100%; border: none"></iframe>'
        "</div>"
    )


__all__ = [
    "FORCE_DRAW_LIMIT",
    "FPS",
    "MAX_REPLAY_FRAMES",
    "build_animation",
    "frame_rows",
    "inline_html",
    "replay_fps",
    "write_replay_html",
]
