"""The paper's figures as matplotlib objects: desired and actual told apart, legends naming the
constraints, y-ranges not set by the start-up transient (constrained_control.outputs.plots)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import to_rgba
from matplotlib.lines import Line2D

from constrained_control.errors import ConstrainedControlError
from constrained_control.outputs.plots import (
    TRANSIENT_FRACTION,
    build_figures,
    robust_limits,
    write_figures,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
LABELS = ["tip:cylinder", "tool0:circle[1]"]


def synthetic_log(spike: bool = True) -> dict[str, np.ndarray]:
    """10 s at 1 kHz: two position coordinates tracking to 1e-4, two constraint rows and two
    joints with a start-up spike at t = 0 (the first force reading and torque)."""
    rng = np.random.default_rng(5)
    t = np.arange(10001) * 1e-3
    x2d = np.column_stack([np.sin(t), -1.5 + 0.9 * (1 - np.cos(1.26 * t))])
    x2 = x2d + 1e-4 * rng.standard_normal(x2d.shape)
    lam_d = np.full((t.size, 2), 10.0)
    lam = lam_d + np.column_stack([np.sin(5 * t), 0.5 * np.cos(3 * t)])
    tau = np.column_stack([6.0 + 2.0 * np.sin(t), 11.0 + np.cos(2 * t)])
    if spike:
        lam[0, 0] = lam_d[0, 0] - 14.2
        tau[0, 1] = 60.0
    return {"t": t, "x2": x2, "x2d": x2d, "lam": lam, "lam_d": lam_d, "tau": tau}


def lines_with_data(ax) -> list[Line2D]:
    return [ln for ln in ax.get_lines() if len(np.atleast_1d(ln.get_xdata())) > 2]


def test_desired_and_actual_differ_in_colour_and_style() -> None:
    log = synthetic_log()
    fig = build_figures(log, ["j1", "j2"], ["a", "b"], "test")["fig2_trajectory.png"]
    top, bottom = fig.axes
    lines = lines_with_data(top)
    for i in range(2):
        (actual,) = [ln for ln in lines if np.array_equal(ln.get_ydata(), log["x2"][:, i])]
        (desired,) = [ln for ln in lines if np.array_equal(ln.get_ydata(), log["x2d"][:, i])]
        assert to_rgba(actual.get_color()) != to_rgba(desired.get_color())
        assert actual.get_linestyle() != desired.get_linestyle()
        # the desired line is drawn on top of the (thicker) actual one
        assert desired.get_zorder() > actual.get_zorder()
        assert actual.get_linewidth() > desired.get_linewidth()
    # where they coincide, the lower panel shows x2 − x2d, at its own scale
    errors = lines_with_data(bottom)
    for i in range(2):
        assert any(
            np.allclose(ln.get_ydata(), log["x2"][:, i] - log["x2d"][:, i], rtol=0, atol=0)
            for ln in errors
        )
    lo, hi = bottom.get_ylim()
    assert hi - lo < 1e-2  # the error's scale, not the trajectory's (≈ 2 rad)
    assert top.get_shared_x_axes().joined(top, bottom)


def test_force_legend_names_the_constraints() -> None:
    log = synthetic_log()
    fig = build_figures(log, ["j1", "j2"], ["a", "b"], row_labels=LABELS)["fig4_force_error.png"]
    (ax,) = fig.axes
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert texts[:2] == LABELS and "off scale" in texts[2] and len(texts) == 3
    # without labels, rows are numbered
    fig = build_figures(log, ["j1", "j2"], ["a", "b"])["fig4_force_error.png"]
    texts = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert texts[:2] == ["row 0", "row 1"]
    with pytest.raises(ConstrainedControlError, match="one per row"):
        build_figures(log, ["j1", "j2"], ["a", "b"], row_labels=["only one"])


@pytest.mark.parametrize(
    ("name", "column", "key"),
    [("fig4_force_error.png", None, "lam"), ("fig6_torque_j2.png", 1, "tau")],
)
def test_y_range_excludes_the_start_up_spike(name: str, column: int | None, key: str) -> None:
    log = synthetic_log()
    t = log["t"]
    y = log["lam"] - log["lam_d"] if key == "lam" else log["tau"][:, [column]]
    (ax,) = build_figures(log, ["j1", "j2"], ["a", "b"], row_labels=LABELS)[name].axes
    lo, hi = ax.get_ylim()
    rest = y[t > TRANSIENT_FRACTION * t[-1]]
    assert lo <= rest.min() and rest.max() <= hi  # the rest is on scale ...
    assert not (lo <= y[0].min() and y[0].max() <= hi)  # ... the spike is not
    assert hi - lo < 1.2 * (rest.max() - rest.min())  # and it did not widen the range
    # the spike is marked: a shaded window, named in the legend with its value
    assert ax.patches, "no shaded transient window"
    notes = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(f"off scale: {y[0, 0]:.3g}" in n for n in notes), notes


def test_without_a_spike_nothing_is_clipped_or_marked() -> None:
    log = synthetic_log(spike=False)
    figs = build_figures(log, ["j1", "j2"], ["a", "b"])
    for name, y in (
        ("fig4_force_error.png", log["lam"] - log["lam_d"]),
        ("fig5_torque_j1.png", log["tau"][:, [0]]),
    ):
        (ax,) = figs[name].axes
        lo, hi = ax.get_ylim()
        assert lo <= y.min() and y.max() <= hi
        assert not ax.patches
        legend = ax.get_legend()
        texts = [t.get_text() for t in legend.get_texts()] if legend else []
        assert not any("off scale" in t for t in texts), texts


def test_robust_limits_rule() -> None:
    t = np.linspace(0.0, 5.0, 501)
    y = np.cos(t)
    y[:3] = [40.0, -3.0, 0.5]  # the first 2 % is t ≤ 0.1 s: samples 0–10
    lim = robust_limits(t, y)
    rest = y[t > 0.1]
    span = rest.max() - rest.min()
    assert lim.t_transient == pytest.approx(0.1)
    assert lim.low == pytest.approx(rest.min() - 0.05 * span)
    assert lim.high == pytest.approx(rest.max() + 0.05 * span)
    assert lim.clipped and lim.extreme == 40.0 and lim.t_extreme == 0.0
    # a constant signal gets a non-empty range
    flat = robust_limits(t, np.full(t.size, 2.0))
    assert flat.low < 2.0 < flat.high and not flat.clipped
    # NaN samples are ignored
    y[200] = np.nan
    assert robust_limits(t, y).high == pytest.approx(lim.high)


def test_write_figures_saves_every_figure(tmp_path: Path) -> None:
    log = synthetic_log()
    paths = write_figures(tmp_path, log, ["j1", "j2"], ["a", "b"], "t", row_labels=LABELS)
    names = [p.name for p in paths]
    assert names == [
        "fig2_trajectory.png",
        "fig3_position_error.png",
        "fig4_force_error.png",
        "fig5_torque_j1.png",
        "fig6_torque_j2.png",
    ]
    for p in paths:
        data = p.read_bytes()
        assert len(data) > 1000 and data.startswith(PNG_SIGNATURE)


def test_rows_in_newton_metres_are_marked_in_the_force_figure() -> None:
    """A tool axis's rows (λ in N m) beside a force row: each legend entry says its unit."""
    log = synthetic_log(spike=False)
    units = ["N", "N m"]
    fig = build_figures(log, ["j1", "j2"], ["a", "b"], row_labels=LABELS, row_units=units)
    (ax,) = fig["fig4_force_error.png"].axes
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert texts == [f"{LABELS[0]} [N]", f"{LABELS[1]} [N m]"]
    assert ax.get_ylabel() == "lambda - lambda_d [N, N m]"
    (plain,) = build_figures(log, ["j1", "j2"], ["a", "b"], row_labels=LABELS)[
        "fig4_force_error.png"
    ].axes
    assert plain.get_ylabel() == "lambda - lambda_d [N]"
    with pytest.raises(ConstrainedControlError, match="row_units has 1 units for 2"):
        build_figures(log, ["j1", "j2"], ["a", "b"], row_units=["N"])
