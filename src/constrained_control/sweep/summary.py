"""A sweep's summary: ``summary.json``, the table printed at the end, and two figures.

Per controller: ``runs``, the fraction of each status, and over the runs that finished (reached
their duration: ``ok``, ``poor_tracking`` or ``joint_limit``) the p50, p95 and max of
``position_error_final`` [rad or m] and ``force_error_final`` [N] (the maxima over the last 20 %
of each run; percentiles by linear interpolation, ``numpy.percentile``); ``worst`` — a run that
did not finish (diverged, left the manifold ...), else the largest ``position_error_final`` —
and ``median`` (the lower median of ``position_error_final`` over the finished runs), each with
its run, seed, status and errors (runs whose draw could not be built, status ``error``, are
counted in the fractions only).

Figures: ``cdf.png``, the empirical CDF of the two final errors per controller (log scale), and
``error_vs_params.png``, ``position_error_final`` against each drawn parameter.
"""

from __future__ import annotations

import json
import math
import os
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..simulation.outcome import COMPLETED

__all__ = ["ERRORS", "format_table", "pick_runs", "summarize", "write_figures", "write_json"]

#: The errors summarised: (column, label, unit).
ERRORS = (
    ("position_error_final", "position error, last 20 %", "rad or m"),
    ("force_error_final", "force error, last 20 %", "N"),
)
#: Most parameter panels in ``error_vs_params.png``.
MAX_PARAM_PANELS = 16


def _value(row: dict[str, Any], key: str) -> float:
    x = row.get(key)
    return float(x) if isinstance(x, int | float) and x is not None else math.nan


def _brief(row: dict[str, Any] | None) -> dict[str, Any] | None:
    if row is None:
        return None
    out = {k: row.get(k) for k in ("run", "seed", "status")}
    for key, _, _ in ERRORS:
        x = _value(row, key)
        out[key] = x if math.isfinite(x) else None
    return out


def pick_runs(
    rows: Sequence[dict[str, Any]],
) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
    """(worst, median) of one controller's rows (see the module's docstring); runs whose
    draw could not be built (status ``error``) are left out: there is nothing to re-run."""
    rows = [r for r in rows if r.get("status") != "error"]
    if not rows:
        return None, None

    def badness(r: dict[str, Any]) -> tuple[int, float, int]:
        x = _value(r, "position_error_final")
        return (
            int(r.get("status") not in COMPLETED),
            x if not math.isnan(x) else math.inf,
            -int(r["run"]),
        )

    worst = max(rows, key=badness)
    ok = sorted(
        (r for r in rows if r.get("status") in COMPLETED), key=lambda r: (badness(r)[1], r["run"])
    )
    median = ok[(len(ok) - 1) // 2] if ok else None
    return worst, median


def summarize(
    rows: Sequence[dict[str, Any]], controllers: Sequence[str], **extra: Any
) -> dict[str, Any]:
    """The summary of a sweep's rows (``extra`` is added at the top level)."""
    out: dict[str, Any] = dict(extra)
    per: dict[str, Any] = {}
    for c in controllers:
        mine = [r for r in rows if r["controller"] == c]
        n = len(mine)
        counts = Counter(str(r.get("status")) for r in mine)
        ok = [r for r in mine if r.get("status") in COMPLETED]
        entry: dict[str, Any] = {
            "runs": n,
            "status": {k: counts[k] / n for k in sorted(counts)} if n else {},
        }
        for key, _, _ in ERRORS:
            vals = np.array([_value(r, key) for r in ok])
            vals = vals[np.isfinite(vals)]
            entry[key] = (
                {
                    "p50": float(np.percentile(vals, 50)),
                    "p95": float(np.percentile(vals, 95)),
                    "max": float(vals.max()),
                }
                if vals.size
                else {"p50": None, "p95": None, "max": None}
            )
        worst, median = pick_runs(mine)
        entry["worst"] = _brief(worst)
        entry["median"] = _brief(median)
        entry["worst_seed"] = worst["seed"] if worst is not None else None
        per[c] = entry
    out["controllers"] = per
    return out


def _g(x: Any) -> str:
    return f"{x:.3g}" if isinstance(x, float) else "-" if x is None else str(x)


def format_table(summary: dict[str, Any]) -> str:
    """The per-controller summary as a text table."""
    head = (
        f"{'controller':16s} {'runs':>5s} {'ok':>7s}   {'position error (last 20 %)':^28s}   "
        f"{'force error [N] (last 20 %)':^28s}   {'worst seed':>19s}"
    )
    sub = f"{'':16s} {'':>5s} {'':>7s}   {'p50':>8s} {'p95':>9s} {'max':>9s}   " + (
        f"{'p50':>8s} {'p95':>9s} {'max':>9s}   {'':>19s}"
    )
    lines = [head, sub]
    for c, e in summary["controllers"].items():
        ok = e["status"].get("ok", 0.0)
        p, f = e["position_error_final"], e["force_error_final"]
        lines.append(
            f"{c:16s} {e['runs']:5d} {100 * ok:6.1f}%   {_g(p['p50']):>8s} {_g(p['p95']):>9s} "
            f"{_g(p['max']):>9s}   {_g(f['p50']):>8s} {_g(f['p95']):>9s} {_g(f['max']):>9s}   "
            f"{_g(e['worst_seed']):>19s}"
        )
        others = {k: v for k, v in e["status"].items() if k != "ok"}
        if others:
            lines.append(
                f"{'':16s} not ok: " + ", ".join(f"{k} {100 * v:.1f}%" for k, v in others.items())
            )
    return "\n".join(lines)


def _replace(path: Path, write: Any) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_json(path: Path, summary: dict[str, Any]) -> None:
    """Write ``summary`` as JSON (non-finite numbers as null), replacing ``path`` atomically."""
    from ..outputs.metrics import json_safe

    text = json.dumps(json_safe(summary), indent=2, allow_nan=False) + "\n"
    _replace(path, lambda p: p.write_text(text, encoding="utf-8"))


def _save(fig: Any, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    _replace(path, lambda p: fig.savefig(p, format="png", dpi=110))


def write_figures(
    out: Path,
    rows: Sequence[dict[str, Any]],
    controllers: Sequence[str],
    title: str = "",
) -> list[Path]:
    """Write ``cdf.png`` and (when something was drawn) ``error_vs_params.png`` into ``out``."""
    import warnings

    from matplotlib.figure import Figure

    paths = []
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fig = Figure(figsize=(10, 4.2))
        axes = fig.subplots(1, 2)
        for ax, (key, label, unit) in zip(axes, ERRORS, strict=True):
            for c in controllers:
                mine = [r for r in rows if r["controller"] == c]
                vals = np.sort([_value(r, key) for r in mine if r.get("status") in COMPLETED])
                vals = vals[np.isfinite(vals)]
                failed = len(mine) - vals.size
                if vals.size == 0:
                    continue
                # the empirical CDF over all the controller's runs (those not ok never arrive)
                x = np.concatenate([vals[:1], vals])
                y = np.arange(0, vals.size + 1) / max(len(mine), 1)
                note = f", {failed} not ok" if failed else ""
                ax.step(x, y, where="post", label=f"{c} ({len(mine)} runs{note})")
            if all(v > 0 for line in ax.get_lines() for v in line.get_xdata()) and ax.get_lines():
                ax.set_xscale("log")
            ax.set_xlabel(f"{label} [{unit}]")
            ax.set_ylabel("fraction of runs")
            ax.set_ylim(0.0, 1.02)
            ax.grid(True, which="both", alpha=0.3)
            if ax.get_lines():
                ax.legend(loc="lower right", fontsize=8)
        fig.suptitle(
            f"{title}: final errors over the draws" if title else "final errors over the draws"
        )
        fig.tight_layout()
        path = out / "cdf.png"
        _save(fig, path)
        paths.append(path)

        params = sorted({k for r in rows for k in r if k.startswith("param_")})
        params = [p for p in params if len({r.get(p) for r in rows if r.get(p) is not None}) > 1]
        if params:
            shown = params[:MAX_PARAM_PANELS]
            cols = min(3, len(shown))
            nrows = math.ceil(len(shown) / cols)
            fig = Figure(figsize=(4.2 * cols, 3.3 * nrows))
            grid = np.atleast_1d(fig.subplots(nrows, cols, squeeze=False)).ravel()
            for ax, p in zip(grid, shown, strict=False):
                for k, c in enumerate(controllers):
                    mine = [r for r in rows if r["controller"] == c and r.get(p) is not None]
                    ok = [r for r in mine if r.get("status") in COMPLETED]
                    bad = [r for r in mine if r.get("status") not in COMPLETED]
                    x = np.array([_value(r, p) for r in ok])
                    y = np.array([_value(r, "position_error_final") for r in ok])
                    ax.scatter(x, y, s=9, color=f"C{k}", label=c, alpha=0.7)
                    if bad:
                        xb = np.array([_value(r, p) for r in bad])
                        yb = np.array([_value(r, "position_error_final") for r in bad])
                        ax.scatter(xb, yb, s=24, marker="x", color=f"C{k}")
                ax.set_xlabel(p.removeprefix("param_"))
                ax.set_ylabel("position error, last 20 %")
                ys = [v for coll in ax.collections for v in np.asarray(coll.get_offsets())[:, 1]]
                if ys and all(math.isfinite(v) and v > 0 for v in ys):
                    ax.set_yscale("log")
                ax.grid(True, alpha=0.3)
            for ax in grid[len(shown) :]:
                ax.set_visible(False)
            grid[0].legend(fontsize=8)
            more = (
                f" (first {len(shown)} of {len(params)} parameters)"
                if len(params) > len(shown)
                else ""
            )
            fig.suptitle(f"error against the drawn parameters{more}; x: not ok")
            fig.tight_layout()
            path = out / "error_vs_params.png"
            _save(fig, path)
            paths.append(path)
    return paths
