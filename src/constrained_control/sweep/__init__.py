"""Robustness sweeps: many seeded draws of a spec's uncertainty box, locally or on Dask.

- :mod:`.draws`: the per-run seeds and what a run draws (ranges in the spec, the two-link box
  by rejection);
- :mod:`.worker`: one run, where it runs (a Dask worker process, or this one);
- :mod:`.store`: ``DIR/runs.sqlite``, one row per (run, controller), committed as each finishes;
- :mod:`.summary`: ``summary.json``, the printed table, the figures;
- :mod:`.runner`: :func:`run_sweep`, which puts them together (``constrained-control sweep``).

Only :mod:`.draws` is imported by a single run (``build_experiment`` draws the spec's ranges
through it); the rest, and Dask, are imported on first use.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .runner import SweepResult, run_sweep

__all__ = ["SweepResult", "run_sweep"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module(".runner", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
