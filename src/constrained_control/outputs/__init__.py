"""Outputs of a run: ``metrics.json``, ``log.npz``, the paper's figures, ``plant.urdf``.

:func:`write_run` writes all of them into one folder, whatever the run's status: a run cut
short (diverged, left the manifold ...) still leaves everything it computed.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ..simulation.simulate import SimulationResult
from .metrics import compute_metrics
from .plots import build_figures, write_figures

__all__ = ["build_figures", "compute_metrics", "write_figures", "write_log", "write_run"]


def write_log(path: Path, log: dict[str, np.ndarray], **meta: Any) -> Path:
    """Write the log arrays (and JSON-encoded metadata under ``meta``) to ``path`` (.npz)."""
    arrays: dict[str, Any] = dict(log)
    arrays["meta"] = np.array(json.dumps(meta, default=str))
    np.savez_compressed(path, **arrays)
    return path


def write_run(
    out_dir: str | Path,
    result: SimulationResult,
    *,
    joint_names: list[str],
    position_names: list[str],
    plant_urdf: str | None = None,
    description: dict[str, Any] | None = None,
    title: str = "",
    figures: bool = True,
    row_labels: list[str] | None = None,
) -> dict[str, Any]:
    """Write ``metrics.json``, ``log.npz``, figures and ``plant.urdf`` into ``out_dir``.

    ``row_labels`` names the constraint rows in Fig. 4's legend (``ConstraintSet.row_labels``;
    ``"row i"`` when None).

    Returns:
        The metrics dict (also written).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if plant_urdf is not None:
        (out / "plant.urdf").write_text(plant_urdf, encoding="utf-8")
    metrics = compute_metrics(result, joint_names)
    metrics["run"] = description or {}
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, default=str) + "\n")
    write_log(
        out / "log.npz",
        result.log,
        joint_names=joint_names,
        position_names=position_names,
        status=result.status,
        reason=result.reason,
        **(description or {}),
    )
    if figures and result.log["t"].size > 1:
        write_figures(out, result.log, joint_names, position_names, title, row_labels)
    return metrics
