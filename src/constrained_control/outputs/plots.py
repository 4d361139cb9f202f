"""The paper's Figs. 2–6 as PNG files (matplotlib, Agg backend).

- ``fig2_trajectory.png``: x2 and x2d against time (paper Fig. 2);
- ``fig3_position_error.png``: x2 − x2d (Fig. 3);
- ``fig4_force_error.png``: λ − λd (Fig. 4);
- ``fig5_torque_<joint>.png``, ``fig6_torque_<joint>.png`` ...: the torque of each joint, in
  Pinocchio order (Figs. 5 and 6 for the paper's two joints; :func:`figure_name`).

Non-finite values are drawn as gaps; a figure that cannot be drawn at all (an axis range
past float64) raises, and :func:`~constrained_control.outputs.write_run` reports it.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Callable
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


def figure_name(k: int, kind: str) -> str:
    """``fig<k>_<kind>.png`` with ``kind`` reduced to letters, digits, ``_ . -`` (at most 100):
    a joint name from a URDF can hold any character, a file name cannot."""
    safe = re.sub(r"[^\w.-]", "_", kind)[:100] or "_"
    return f"fig{k}_{safe}.png"


def _plottable(x: np.ndarray) -> np.ndarray:
    """float64 values with inf replaced by NaN (a gap in the line, not an axis to infinity)."""
    y = np.array(x, dtype=float)
    y[~np.isfinite(y)] = np.nan
    return y


def figure_writers(
    log: dict[str, np.ndarray],
    joint_names: list[str],
    position_names: list[str],
    title: str = "",
) -> list[tuple[str, Callable[[Path], Path]]]:
    """The figures of a run as (file name, ``draw(path)``) pairs, in order; each draws one
    figure and saves it to ``path``."""
    t = _plottable(log["t"])
    suffix = f" — {title}" if title else ""
    style = "-" if t.size > 2 else ".-"  # a run of one or two ticks still shows its points

    def finish(fig: Figure, ax: Any, ylabel: str, heading: str, legend: bool, path: Path) -> Path:
        ax.set_xlabel("t [s]")
        ax.set_ylabel(ylabel)
        ax.set_title(heading + suffix)
        if legend:
            ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        return _save(fig, path)

    def trajectory(path: Path) -> Path:
        fig, ax = _figure()
        for i, name in enumerate(position_names):
            (line,) = ax.plot(t, _plottable(log["x2"][:, i]), style, label=f"{name}")
            ax.plot(
                t,
                _plottable(log["x2d"][:, i]),
                "--",
                color=line.get_color(),
                label=f"{name} desired",
            )
        return finish(fig, ax, "x2 [rad]", "Trajectory and desired trajectory", True, path)

    def position_error(path: Path) -> Path:
        fig, ax = _figure()
        for i, name in enumerate(position_names):
            ax.plot(t, _plottable(log["x2"][:, i] - log["x2d"][:, i]), style, label=name)
        return finish(fig, ax, "x2 - x2d [rad]", "Position error", True, path)

    def force_error(path: Path) -> Path:
        fig, ax = _figure()
        err = _plottable(log["lam"] - log["lam_d"])
        for i in range(err.shape[1]):
            ax.plot(t, err[:, i], style, label=f"row {i}")
        return finish(fig, ax, "lambda - lambda_d [N]", "Force error", True, path)

    def torque(j: int, name: str) -> Callable[[Path], Path]:
        def draw(path: Path) -> Path:
            fig, ax = _figure()
            ax.plot(t, _plottable(log["tau"][:, j]), style)
            heading = f"Torque applied to joint {j + 1} ({name})"
            return finish(fig, ax, f"tau_{j + 1} [N m]", heading, False, path)

        return draw

    out: list[tuple[str, Callable[[Path], Path]]] = [
        ("fig2_trajectory.png", trajectory),
        ("fig3_position_error.png", position_error),
        ("fig4_force_error.png", force_error),
    ]
    for j, name in enumerate(joint_names):
        out.append((figure_name(5 + j, f"torque_{name}"), torque(j, name)))
    return out


def draw_figure(draw: Callable[[Path], Path], path: Path) -> None:
    """Run one figure's ``draw`` with numpy's and matplotlib's warnings about extreme values
    silenced (an overflowing axis either draws or raises; it is not worth a console line)."""
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        warnings.simplefilter("ignore", UserWarning)
        draw(path)


def write_figures(
    out_dir: Path,
    log: dict[str, np.ndarray],
    joint_names: list[str],
    position_names: list[str],
    title: str = "",
) -> list[Path]:
    """Write the figures straight into ``out_dir`` (no staging); return their paths.

    :func:`~constrained_control.outputs.write_run` writes them as part of a run instead,
    where a figure that cannot be drawn becomes a warning in ``metrics.json``.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, draw in figure_writers(log, joint_names, position_names, title):
        draw_figure(draw, out_dir / name)
        paths.append(out_dir / name)
    return paths
