"""The paper's Figs. 2–6 as PNG files (matplotlib, Agg backend).

- ``fig2_trajectory.png``: x2 and x2d against time (paper Fig. 2);
- ``fig3_position_error.png``: x2 − x2d (Fig. 3);
- ``fig4_force_error.png``: λ − λd (Fig. 4);
- ``fig5_torque_<joint>.png``, ``fig6_torque_<joint>.png`` ...: the torque of each joint, in
  Pinocchio order (Figs. 5 and 6 for the paper's two joints).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


def _figure() -> tuple[Figure, Any]:
    """A figure drawn by the Agg canvas directly: no pyplot and no global backend switch, so
    a notebook's inline plotting is left alone."""
    fig = Figure(figsize=(6.4, 3.6))
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def write_figures(
    out_dir: Path,
    log: dict[str, np.ndarray],
    joint_names: list[str],
    position_names: list[str],
    title: str = "",
) -> list[Path]:
    """Write the figures into ``out_dir``; return their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    t = log["t"]
    paths: list[Path] = []
    suffix = f" — {title}" if title else ""

    def finish(fig: Figure, ax: Any, ylabel: str, title: str, name: str, legend: bool) -> None:
        ax.set_xlabel("t [s]")
        ax.set_ylabel(ylabel)
        ax.set_title(title + suffix)
        if legend:
            ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        paths.append(_save(fig, out_dir / name))

    fig, ax = _figure()
    for i, name in enumerate(position_names):
        (line,) = ax.plot(t, log["x2"][:, i], label=f"{name}")
        ax.plot(t, log["x2d"][:, i], "--", color=line.get_color(), label=f"{name} desired")
    finish(fig, ax, "x2 [rad]", "Trajectory and desired trajectory", "fig2_trajectory.png", True)

    fig, ax = _figure()
    for i, name in enumerate(position_names):
        ax.plot(t, log["x2"][:, i] - log["x2d"][:, i], label=name)
    finish(fig, ax, "x2 - x2d [rad]", "Position error", "fig3_position_error.png", True)

    fig, ax = _figure()
    err = log["lam"] - log["lam_d"]
    for i in range(err.shape[1]):
        ax.plot(t, err[:, i], label=f"row {i}")
    finish(fig, ax, "lambda - lambda_d [N]", "Force error", "fig4_force_error.png", True)

    for j, name in enumerate(joint_names):
        fig, ax = _figure()
        ax.plot(t, log["tau"][:, j])
        title = f"Torque applied to joint {j + 1} ({name})"
        finish(fig, ax, f"tau_{j + 1} [N m]", title, f"fig{5 + j}_torque_{name}.png", False)
    return paths
