"""Replays of a finished run: a self-contained ``replay.html``, or the live viewer again."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import meshcat.animation as ma
import numpy as np

from .scene import TaskScene, _line
from .static import static_visualizer

FPS = 30


def frame_rows(t: np.ndarray, fps: int = FPS) -> np.ndarray:
    """Log rows shown at ``fps`` frames per simulated second (always the first and last)."""
    if t.size == 0:
        return np.zeros(0, dtype=int)
    times = np.arange(0.0, float(t[-1]) + 1e-12, 1.0 / fps)
    rows = np.searchsorted(t, times).clip(0, t.size - 1)
    return np.unique(np.append(rows, t.size - 1))


def build_animation(scene: TaskScene, vis: Any, log: dict[str, np.ndarray], fps: int = FPS) -> Any:
    """Record the run as a meshcat animation in ``vis`` (the scene must be drawn).

    Each frame moves the robot and the force arrows; the actual trace appears chunk by chunk
    (a segment's ``visible`` property switches on at its frame).
    """
    rows = frame_rows(log["t"], fps)
    anim = ma.Animation(default_framerate=fps)
    for i, k in enumerate(rows):
        with anim.at_frame(vis, i) as frame:
            for path, T in scene.state_transforms(
                log["q"][k], log["lam"][k], log["lam_d"][k]
            ).items():
                # meshcat's animation tracks carry position, quaternion and scale separately
                scale = np.linalg.norm(T[:3, :3], axis=0)
                R = np.eye(4)
                R[:3, :3] = T[:3, :3] / scale
                R[:3, 3] = T[:3, 3]
                frame[path].set_transform(R)
                frame[path].set_property("scale", "vector3", [float(x) for x in scale])
    # the actual trace, in chunks of 5 frames
    pts = np.array([scene.frame_positions(log["q"][k]) for k in rows])
    chunk = 5
    for c, start in enumerate(range(0, max(len(rows) - 1, 0), chunk)):
        seg = pts[start : start + chunk + 1]
        if len(seg) < 2:
            continue
        for j in range(seg.shape[1]):
            path = f"task/actual_path/{j}/{c}"
            vis[path].set_object(_line(seg[:, j], 0xD62728, 3.0))
            with anim.at_frame(vis, 0) as frame:
                frame[path].set_property("visible", "boolean", False)
            with anim.at_frame(vis, start + 1) as frame:
                frame[path].set_property("visible", "boolean", True)
    return anim


def write_replay_html(
    path: str | Path, scene: TaskScene, log: dict[str, np.ndarray], fps: int = FPS
) -> Path:
    """Write the run as one self-contained HTML file (no network fetches; plays from file://).

    The page plays the run once on opening; its playback bar (play/pause, time slider, speed,
    time readout ``t = … s``, simulated seconds) and legend are the screen-space overlay of
    :mod:`~constrained_control.viz.overlay`.

    Returns:
        The path written.
    """
    vis = static_visualizer("constrained-control replay")
    scene.draw(vis)
    if log["t"].size:
        vis.set_animation(build_animation(scene, vis, log, fps), play=True, repetitions=1)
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
        vis.set_animation(build_animation(scene, vis, log), play=True, repetitions=1)
    srcdoc = srcdoc_escape(vis.static_html())
    return (
        f'<div style="height: {height}px; width: 100%">'
        f'<iframe srcdoc="{srcdoc}" style="width: 100%; height: 100%; border: none"></iframe>'
        "</div>"
    )
