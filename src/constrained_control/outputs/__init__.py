"""Outputs of a run: ``metrics.json``, ``log.npz``, the paper's figures, ``plant.urdf``.

:func:`write_run` writes all of them into one folder as one transaction (:mod:`.rundir`):
whatever the run's status — a run cut short (diverged, left the manifold, interrupted) still
leaves everything it computed — and whatever kills the process when, the folder holds either
the previous complete run or the new one. :func:`load_run` reads a run back and verifies it;
:func:`check_out_dir` and :func:`check_run_budget` refuse a bad folder or an unbounded run
before it starts.

The writers (:func:`write_run`, :func:`write_log`, :func:`compute_metrics`,
:func:`write_figures`) need matplotlib and the simulation; they are imported on first use, so
checking a folder or reading a run back stays light.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .budget import RunBudget, check_run_budget
from .rundir import RunDirectory, RunRecord, check_out_dir, load_run

if TYPE_CHECKING:
    from .metrics import compute_metrics
    from .plots import build_figures, write_figures
    from .writer import write_log, write_run

_LAZY = {
    "build_figures": ".plots",
    "compute_metrics": ".metrics",
    "write_figures": ".plots",
    "write_log": ".writer",
    "write_run": ".writer",
}

__all__ = [
    "RunBudget",
    "RunDirectory",
    "RunRecord",
    "build_figures",
    "check_out_dir",
    "check_run_budget",
    "compute_metrics",
    "load_run",
    "write_figures",
    "write_log",
    "write_run",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
