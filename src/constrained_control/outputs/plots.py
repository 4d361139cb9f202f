"""The paper's Figs. 2–6 as PNG files (matplotlib, Agg backend).

- ``fig2_trajectory.png``: x2 (solid, in colour) and x2d (dashed, black, drawn on top) against
  time (paper Fig. 2), with a lower panel of x2 − x2d, since the two coincide at the upper
  panel's scale;
- ``fig3_position_error.png``: x2 − x2d (Fig. 3);
- ``fig4_force_error.png``: λ − λd, one line per constraint row, labelled by the constraint
  (e.g. ``tip:cylinder``) (Fig. 4); rows whose λ is a torque (a tool axis, an orientation)
  are labelled with their unit, N m;
- ``fig5_torque_<joint>.png``, ``fig6_torque_<joint>.png`` ...: the torque of each joint, in
  Pinocchio order (Figs. 5 and 6 for the paper's two joints; :func:`figure_name`);
- ``fig_task_path.png`` (a task-space run, whose log has ``p_d`` and ``p_tool``): the desired
  and actual tool paths seen perpendicular to the path's best-fit plane (the tangent plane for
  a plane; :func:`path_view`), and the distance between them against time.

Non-finite values are drawn as gaps; a figure that cannot be drawn at all (an axis range past
float64) raises, and :func:`~constrained_control.outputs.write_run` reports it.

A run that lost a one-sided contact (the log's ``contact_lost``: [t, row, λ]) has that moment
marked on every figure against time: a red dotted vertical line with a legend entry giving the
time, the row and λ. The torque figures draw the joint's effort limit (the log's
``limit_effort``, when finite) as dash-dotted lines at ±e, in the legend when the commanded
torque passed it (the plant applied the limit).

The y-range of the force-error and torque figures ignores the start-up transient (the first
reading is the contact force before the first command, with τ = 0): it is set by the data after
the first :data:`TRANSIENT_FRACTION` of the run (:func:`robust_limits`). When the transient goes
off that scale, its window is shaded, a triangle marks where it leaves the scale and a legend
entry gives its extreme value and time, so nothing is hidden.

:func:`build_figures` returns the :class:`~matplotlib.figure.Figure` objects (for tests and
notebooks); :func:`write_figures` saves them.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..errors import ConstrainedControlError

#: The start-up window excluded from the y-scale of Figs. 4–6, as a fraction of the run.
TRANSIENT_FRACTION = 0.02
#: Padding of the y-range, as a fraction of the data's span.
MARGIN = 0.05
#: The colour and style of the desired trajectory in Fig. 2 (the actual ones are C0, C1 ...).
DESIRED_STYLE: dict[str, Any] = {"color": "black", "linestyle": "--", "linewidth": 1.2}


class Limits(NamedTuple):
    """A y-range set without the start-up transient.

    Attributes:
        low: Lower y-limit.
        high: Upper y-limit.
        t_transient: End of the excluded window [s] (``t[0] + TRANSIENT_FRACTION · duration``).
        clipped: Whether some data in the window lie outside [low, high].
        extreme: The value in the window farthest outside [low, high] (0 if none).
        t_extreme: Its time [s] (``t[0]`` if none).
    """

    low: float
    high: float
    t_transient: float
    clipped: bool
    extreme: float
    t_extreme: float


def robust_limits(t: np.ndarray, y: np.ndarray, fraction: float = TRANSIENT_FRACTION) -> Limits:
    """The y-range of ``y(t)`` from the samples after the start-up window, padded by MARGIN.

    The rule: the window is ``t ≤ t[0] + fraction · (t[-1] − t[0])``; the range is the min and
    max of the finite samples after it, widened by ``MARGIN`` of their span (of their magnitude,
    or 1, for a constant signal). With no sample after the window, all samples set it.

    Args:
        t: ``(k,)`` times [s], increasing.
        y: ``(k,)`` or ``(k, c)`` values (all columns share the range).
        fraction: Length of the excluded window as a fraction of the run.

    Returns:
        The :class:`Limits`.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float).reshape(t.size, -1)
    t_end = float(t[0] + fraction * (t[-1] - t[0])) if t.size else 0.0
    after = t > t_end
    rest = y[after]
    rest = rest[np.isfinite(rest)]
    if rest.size == 0:
        rest = y[np.isfinite(y)]
    t0 = float(t[0]) if t.size else 0.0
    if rest.size == 0:
        return Limits(-1.0, 1.0, t_end, False, 0.0, t0)
    lo, hi = float(rest.min()), float(rest.max())
    span = hi - lo
    pad = MARGIN * span if span > 0 else MARGIN * max(abs(hi), 1.0)
    low, high = lo - pad, hi + pad
    with np.errstate(invalid="ignore"):
        excess = np.where(np.isfinite(y), np.maximum(low - y, y - high), -np.inf)
    excess[after] = -np.inf
    if not np.any(excess > 0):
        return Limits(low, high, t_end, False, 0.0, t0)
    k, c = np.unravel_index(int(np.argmax(excess)), excess.shape)
    return Limits(low, high, t_end, True, float(y[k, c]), float(t[k]))


#: Most UTF-8 bytes of the ``<kind>`` part of a figure's file name (the file system's limit
#: is 255 bytes per name; a joint name of 200 CJK characters is 600).
FIGURE_KIND_BYTES = 100


def figure_name(k: int, kind: str) -> str:
    """``fig<k>_<kind>.png`` with ``kind`` reduced to letters, digits, ``_ . -`` and cut to at
    most :data:`FIGURE_KIND_BYTES` bytes of UTF-8 (whole characters): a joint name from a URDF
    can hold any character, a file name cannot, and its length limit is in bytes."""
    safe = re.sub(r"[^\w.-]", "_", kind)[:FIGURE_KIND_BYTES]
    while len(safe.encode("utf-8")) > FIGURE_KIND_BYTES:
        safe = safe[:-1]
    return f"fig{k}_{safe or '_'}.png"


def plain(text: str) -> str:
    """``text`` as matplotlib draws it literally: ``$`` escaped (a name such as ``$x$``
    would be read as mathtext, and one that does not parse fails the whole figure)."""
    return str(text).replace("$", r"\$")


def _plottable(x: Any) -> np.ndarray:
    """float64 values with inf replaced by NaN (a gap in the line, not an axis to infinity)."""
    y = np.array(x, dtype=float)
    y[~np.isfinite(y)] = np.nan
    return y


def _figure(rows: int = 1) -> tuple[Figure, list[Axes]]:
    """A figure drawn by the Agg canvas directly: no pyplot and no global backend switch, so
    a notebook's inline plotting is left alone."""
    if rows == 1:
        fig = Figure(figsize=(6.4, 3.6))
        FigureCanvasAgg(fig)
        return fig, [fig.add_subplot()]
    fig = Figure(figsize=(6.4, 4.8))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=True, gridspec_kw={"height_ratios": [2.2, 1.0]})
    return fig, list(axes)


def _apply_limits(ax: Axes, t: np.ndarray, y: np.ndarray, unit: str) -> Limits:
    """Set the y-range by :func:`robust_limits`; mark an off-scale transient.

    The mark: the excluded window shaded, a triangle on the axis edge where the transient
    leaves the scale, and a legend entry with its extreme value and time.
    """
    lim = robust_limits(t, y)
    ax.set_ylim(lim.low, lim.high)
    if lim.clipped:
        ax.axvspan(
            float(t[0]),
            lim.t_transient,
            color="0.5",
            alpha=0.25,
            linewidth=0,
            label=f"start-up transient, off scale: {lim.extreme:.3g} {unit} "
            f"at t = {lim.t_extreme:.3g} s",
        )
        edge = lim.high if lim.extreme > lim.high else lim.low
        ax.plot(
            [lim.t_extreme],
            [edge],
            marker="^" if edge == lim.high else "v",
            color="0.25",
            markersize=6,
            clip_on=False,
            zorder=5,
        )
    return lim


def _finish(ax: Axes, ylabel: str, title: str, legend: bool, xlabel: bool = True) -> None:
    if xlabel:
        ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    if legend:
        ax.legend(fontsize=7, loc="best", framealpha=0.9)
    ax.grid(alpha=0.3)


def figure_builders(
    log: dict[str, np.ndarray],
    joint_names: Sequence[str],
    position_names: Sequence[str],
    title: str = "",
    row_labels: Sequence[str] | None = None,
    *,
    row_units: Sequence[str] | None = None,
) -> list[tuple[str, Callable[[], Figure]]]:
    """The figures of a run's log as (file name, ``build() -> Figure``) pairs, in order.

    Args:
        log: The run's log (``t``, ``x2``, ``x2d``, ``lam``, ``lam_d``, ``tau``; see
            :mod:`constrained_control.outputs`).
        joint_names: The joints, in Pinocchio order (one torque figure each).
        position_names: The position coordinates x2.
        title: Appended to every figure's title (the spec's name).
        row_labels: One label per constraint row for Fig. 4's legend (e.g.
            ``ConstraintSet.row_labels``: ``"tip: cylinder"``); ``"row i"`` when None.
        row_units: The unit of each row's λ (``ConstraintSet.row_units``: "N", or "N m" for
            a tool axis's or an orientation's rows, which Fig. 4 then marks); "N" when None.

    Raises:
        ConstrainedControlError: When ``row_labels`` or ``row_units`` has not one entry per
            constraint row.
    """
    t = _plottable(log["t"])
    suffix = f" — {plain(title)}" if title else ""
    position_names = [plain(n) for n in position_names]
    x2, x2d = _plottable(log["x2"]), _plottable(log["x2d"])
    err = _plottable(np.asarray(log["lam"]) - np.asarray(log["lam_d"]))
    tau = _plottable(log["tau"])
    style = "-" if t.size > 2 else ".-"  # a run of one or two ticks still shows its points
    m = err.shape[1]
    labels = [f"row {i}" for i in range(m)] if row_labels is None else list(map(plain, row_labels))
    if len(labels) != m:
        raise ConstrainedControlError(
            f"row_labels has {len(labels)} labels for {m} constraint rows; give one per row "
            f"(ConstraintSet.row_labels)"
        )
    mark = _event_marker(log, labels)
    effort = np.asarray(log.get("limit_effort", np.full(tau.shape[1], np.inf)), dtype=float)
    units = ["N"] * m if row_units is None else list(row_units)
    if len(units) != m:
        raise ConstrainedControlError(
            f"row_units has {len(units)} units for {m} constraint rows; give one per row "
            f"(ConstraintSet.row_units)"
        )
    mixed = any(u != "N" for u in units)
    if mixed:  # torques beside forces: each line says its unit
        labels = [f"{label} [{u}]" for label, u in zip(labels, units, strict=True)]

    def trajectory() -> Figure:
        fig, (top, bottom) = _figure(rows=2)
        for i, name in enumerate(position_names):
            top.plot(
                t,
                x2[:, i],
                style,
                color=f"C{i}",
                linewidth=2.2,
                label=f"{name} (actual x2)",
                zorder=2,
            )
            bottom.plot(t, x2[:, i] - x2d[:, i], style, color=f"C{i}", linewidth=1.0, label=name)
        for i, name in enumerate(position_names):
            label = f"{name} desired x2d" if len(position_names) == 1 else "desired x2d (each)"
            top.plot(t, x2d[:, i], **DESIRED_STYLE, label=label if i == 0 else None, zorder=3)
        mark(top)
        mark(bottom, label=False)
        _finish(top, "x2 [rad]", "Trajectory and desired trajectory" + suffix, True, xlabel=False)
        bottom.axhline(0.0, **DESIRED_STYLE)
        _finish(bottom, "x2 - x2d [rad]", "", False)
        return fig

    def position_error() -> Figure:
        fig, (ax,) = _figure()
        for i, name in enumerate(position_names):
            ax.plot(t, x2[:, i] - x2d[:, i], style, label=name)
        mark(ax)
        _finish(ax, "x2 - x2d [rad]", "Position error" + suffix, True)
        return fig

    def force_error() -> Figure:
        fig, (ax,) = _figure()
        for i in range(m):
            ax.plot(t, err[:, i], style, label=labels[i])
        _apply_limits(ax, t, err, "N or N m" if mixed else "N")
        mark(ax)
        if mixed:
            _finish(ax, "lambda - lambda_d [N, N m]", "Force and moment error" + suffix, True)
        else:
            _finish(ax, "lambda - lambda_d [N]", "Force error" + suffix, True)
        return fig

    def torque(j: int, name: str) -> Callable[[], Figure]:
        def build() -> Figure:
            fig, (ax,) = _figure()
            ax.plot(t, tau[:, j], style)
            lim = _apply_limits(ax, t, tau[:, j], "N m")
            e = float(effort[j])
            saturated = bool(np.isfinite(e) and np.any(np.abs(tau[:, j]) > e))
            if np.isfinite(e):
                for sign in (1.0, -1.0):
                    ax.axhline(
                        sign * e,
                        color="0.35",
                        linestyle="-.",
                        linewidth=0.9,
                        label=f"effort limit ±{e:.3g} N m (saturated)"
                        if saturated and sign > 0
                        else None,
                    )
                ax.set_ylim(lim.low, lim.high)
            marked = mark(ax)
            heading = f"Torque applied to joint {j + 1} ({plain(name)})" + suffix
            _finish(ax, f"tau_{j + 1} [N m]", heading, lim.clipped or saturated or marked)
            return fig

        return build

    out: list[tuple[str, Callable[[], Figure]]] = [
        ("fig2_trajectory.png", trajectory),
        ("fig3_position_error.png", position_error),
        ("fig4_force_error.png", force_error),
    ]
    for j, name in enumerate(joint_names):
        out.append((figure_name(5 + j, f"torque_{name}"), torque(j, name)))
    if "p_d" in log and "p_tool" in log:
        out.append(("fig_task_path.png", lambda: task_path_figure(log, title, labels)))
    return out


def _event_marker(log: dict[str, np.ndarray], labels: Sequence[str]) -> Callable[..., bool]:
    """``mark(ax, label=True)``: draw the contact loss of the log on ``ax`` (a red dotted line
    at its time, in the legend unless ``label`` is False); returns whether it drew one."""
    event = np.asarray(log.get("contact_lost", ()), dtype=float).reshape(-1)

    def mark(ax: Axes, label: bool = True) -> bool:
        if event.size != 3 or not np.isfinite(event[0]):
            return False
        row = int(event[1])
        what = labels[row] if 0 <= row < len(labels) else f"row {row}"
        ax.axvline(
            float(event[0]),
            color="red",
            linestyle=":",
            linewidth=1.4,
            label=f"contact lost ({what}, lambda = {event[2]:.3g} N) at t = {event[0]:.3f} s"
            if label
            else None,
        )
        return True

    return mark


def path_view(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The centre (3,) and two in-plane unit axes (2, 3) of the best-fit plane of ``points``
    (k, 3): the mean, and — about the plane's normal (the least principal direction, turned to
    point along its largest world component) — u, the world axis most perpendicular to the
    normal projected onto the plane, and v = n × u (for a table z = const: u = x, v = y).
    Non-finite rows are ignored."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if pts.shape[0] == 0:
        return np.zeros(3), np.eye(3)[:2]
    c = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - c, full_matrices=True)
    n = vt[2]
    n = n if n[int(np.argmax(np.abs(n)))] > 0 else -n
    w = np.eye(3)[int(np.argmin(np.abs(n)))]
    u = w - (w @ n) * n
    u /= np.linalg.norm(u)
    return c, np.vstack([u, np.cross(n, u)])


def task_path_figure(
    log: dict[str, np.ndarray], title: str = "", row_labels: Sequence[str] | None = None
) -> Figure:
    """The desired (dashed black) and actual (solid) tool paths in the view plane of
    :func:`path_view` [mm], and |p_tool − p_d| against time [mm] (with a contact loss marked)."""
    suffix = f" — {plain(title)}" if title else ""
    t = _plottable(log["t"])
    pd = _plottable(np.asarray(log["p_d"]).reshape(-1, 3))
    pa = _plottable(np.asarray(log["p_tool"]).reshape(-1, 3))
    c, axes = path_view(pd)
    ud, ua = 1e3 * (pd - c) @ axes.T, 1e3 * (pa - c) @ axes.T
    fig = Figure(figsize=(10.0, 4.4))
    FigureCanvasAgg(fig)
    left, right = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.2, 1.0]})
    left.plot(ua[:, 0], ua[:, 1], "-", color="C0", linewidth=2.2, label="actual tool point")
    left.plot(ud[:, 0], ud[:, 1], **DESIRED_STYLE, label="desired p_d")
    if ud.shape[0]:
        left.plot(ud[:1, 0], ud[:1, 1], "o", color="C2", markersize=6, label="start")
    left.set_aspect("equal", adjustable="datalim")
    left.set_xlabel("u [mm]")
    left.set_ylabel("v [mm]")
    left.set_title("Tool path on the surface" + suffix)
    left.legend(fontsize=7, loc="best", framealpha=0.9)
    left.grid(alpha=0.3)
    err = 1e3 * np.linalg.norm(pa - pd, axis=1)
    right.plot(t, err, "-" if t.size > 2 else ".-", color="C3")
    m = np.asarray(log["lam"]).reshape(t.size, -1).shape[1] if "lam" in log else 0
    labels = (
        list(map(plain, row_labels)) if row_labels is not None else [f"row {i}" for i in range(m)]
    )
    marked = _event_marker(log, labels)(right)
    _finish(right, "|p_tool - p_d| [mm]", "Distance from the desired point", marked)
    fig.text(
        0.01,
        0.01,
        f"view plane through {np.round(c, 3).tolist()} m, axes "
        f"u = {np.round(axes[0], 3).tolist()}, v = {np.round(axes[1], 3).tolist()}",
        fontsize=6,
        color="0.35",
    )
    return fig


def build_figures(
    log: dict[str, np.ndarray],
    joint_names: Sequence[str],
    position_names: Sequence[str],
    title: str = "",
    row_labels: Sequence[str] | None = None,
    *,
    row_units: Sequence[str] | None = None,
) -> dict[str, Figure]:
    """The figures of :func:`figure_builders`, built (for tests and notebooks), by file name."""
    return {
        name: build()
        for name, build in figure_builders(
            log, joint_names, position_names, title, row_labels, row_units=row_units
        )
    }


def figure_writers(
    log: dict[str, np.ndarray],
    joint_names: Sequence[str],
    position_names: Sequence[str],
    title: str = "",
    row_labels: Sequence[str] | None = None,
    *,
    row_units: Sequence[str] | None = None,
) -> list[tuple[str, Callable[[Path], Path]]]:
    """The figures as (file name, ``draw(path)``) pairs: each builds one figure and saves it
    (PNG, 110 dpi)."""

    def saver(build: Callable[[], Figure]) -> Callable[[Path], Path]:
        def draw(path: Path) -> Path:
            fig = build()
            fig.tight_layout()
            fig.savefig(path, dpi=110)
            return path

        return draw

    builders = figure_builders(
        log, joint_names, position_names, title, row_labels, row_units=row_units
    )
    return [(name, saver(build)) for name, build in builders]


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
    joint_names: Sequence[str],
    position_names: Sequence[str],
    title: str = "",
    row_labels: Sequence[str] | None = None,
    *,
    row_units: Sequence[str] | None = None,
) -> list[Path]:
    """Write the figures straight into ``out_dir`` (no staging); return their paths.

    :func:`~constrained_control.outputs.write_run` writes them as part of a run instead, where
    a figure that cannot be drawn becomes a warning in ``metrics.json``.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    drawings = figure_writers(
        log, joint_names, position_names, title, row_labels, row_units=row_units
    )
    for name, draw in drawings:
        draw_figure(draw, out_dir / name)
        paths.append(out_dir / name)
    return paths


__all__ = [
    "DESIRED_STYLE",
    "FIGURE_KIND_BYTES",
    "MARGIN",
    "TRANSIENT_FRACTION",
    "Limits",
    "build_figures",
    "draw_figure",
    "figure_builders",
    "figure_name",
    "figure_writers",
    "path_view",
    "plain",
    "robust_limits",
    "task_path_figure",
    "write_figures",
]
