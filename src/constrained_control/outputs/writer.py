"""Writing a run: :func:`write_run` (every file, as one transaction) and :func:`write_log`."""

from __future__ import annotations

import functools
import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import OutputError
from ..simulation.simulate import SimulationResult
from .metrics import compute_metrics, json_safe
from .plots import draw_figure, figure_writers
from .rundir import RunDirectory

__all__ = ["FileWriter", "write_log", "write_run"]

#: A file writer for :func:`write_run`'s ``extra_files``: writes the file at the path given,
#: and returns None or a list of warnings for ``metrics.json``.
FileWriter = Callable[[Path], Any]


def write_log(path: Path, log: dict[str, np.ndarray], **meta: Any) -> Path:
    """Write the log arrays (and JSON-encoded metadata under ``meta``) to ``path`` (.npz)."""
    arrays: dict[str, Any] = dict(log)
    arrays["meta"] = np.array(json.dumps(json_safe(meta), allow_nan=False))
    np.savez_compressed(path, **arrays)
    return path


def _failure(name: str, exc: BaseException) -> str:
    text = " ".join(str(exc).split())[:200]
    return f"{name} not written: {type(exc).__name__}: {text}"


def write_run(
    out_dir: str | Path | RunDirectory,
    result: SimulationResult,
    *,
    joint_names: list[str],
    position_names: list[str],
    plant_urdf: str | None = None,
    description: dict[str, Any] | None = None,
    title: str = "",
    figures: bool = True,
    extra_files: Mapping[str, FileWriter] | None = None,
    interrupted: Callable[[], str | None] | None = None,
    row_labels: list[str] | None = None,
    row_units: list[str] | None = None,
) -> dict[str, Any]:
    """Write a run's ``log.npz``, ``plant.urdf``, figures, extra files and, last,
    ``metrics.json`` into ``out_dir``, replacing the previous run there only once all exist.

    A figure or extra file that cannot be drawn is left out and named in the metrics'
    ``warnings``; every non-finite metric is written as null and named there too.

    Args:
        out_dir: The folder, or a :class:`~.rundir.RunDirectory` already held (the CLI takes
            the folder before simulating, so a bad folder is refused before the run).
        result: The run.
        joint_names: Names of the joints (log columns of q, v, tau).
        position_names: Names of the position coordinates (columns of x2).
        plant_urdf: The truth plant's URDF text (written as ``plant.urdf``).
        description: The run's settings (``metrics.json``'s ``run``).
        title: Appended to the figures' titles.
        figures: Draw the paper's figures.
        extra_files: More files by name (``"replay.html"`` ...), each written by its writer.
        interrupted: Called between files; returns a description of a signal received since
            the run ended (then the remaining figures and extra files are skipped and an
            ``ok`` status becomes ``interrupted``), or None.
        row_labels: One label per constraint row for Fig. 4's legend
            (``ConstraintSet.row_labels``); ``"row i"`` when None.
        row_units: The unit of each row's λ (``ConstraintSet.row_units``): rows in N m (a tool
            axis, an orientation) go into ``moment_error_*`` instead of the force errors, and
            Fig. 4 marks them; all "N" when None.

    Returns:
        The metrics as written (with ``warnings``, ``format_version`` and ``files``, the
        manifest: each file's bytes and sha256).

    Raises:
        OutputError: The folder cannot take the run, or a file could not be written (the
            previous run is kept; the error carries the metrics).
    """
    metrics = compute_metrics(result, joint_names, row_units)
    metrics["run"] = description or {}
    own = not isinstance(out_dir, RunDirectory)
    rd = RunDirectory.open(out_dir) if not isinstance(out_dir, RunDirectory) else out_dir
    warnings: list[str] = list(result.warnings)  # the run's (saturation ...), then writing's
    try:
        stage = rd.stage()
        try:
            stage.write(
                "log.npz",
                lambda path: write_log(
                    path,
                    result.log,
                    joint_names=joint_names,
                    position_names=position_names,
                    simulation_status=result.status,
                    simulation_reason=result.reason,
                    **(description or {}),
                ),
            )
            if plant_urdf is not None:
                stage.write("plant.urdf", lambda path: path.write_text(plant_urdf, "utf-8"))
            writers: list[tuple[str, FileWriter]] = []
            if figures:
                drawings = figure_writers(
                    result.log,
                    joint_names,
                    position_names,
                    title,
                    row_labels,
                    row_units=row_units,
                )
                for name, draw in drawings:
                    writers.append((name, functools.partial(draw_figure, draw)))
            writers.extend((extra_files or {}).items())
            note = None
            for k, (name, writer) in enumerate(writers):
                note = interrupted() if interrupted is not None else None
                if note is not None:
                    skipped = ", ".join(n for n, _ in writers[k:])
                    warnings.append(f"not written after the signal: {skipped}")
                    break
                try:
                    more = stage.write(name, writer)
                except OSError:
                    raise
                except Exception as exc:  # a drawing that fails is reported, not fatal
                    warnings.append(_failure(name, exc))
                    continue
                if isinstance(more, list):
                    warnings.extend(str(w) for w in more)
            if note is None and interrupted is not None:
                note = interrupted()
            if note is not None:
                if metrics["status"] == "ok":
                    metrics["status"] = "interrupted"
                    metrics["reason"] = f"{note} (the run itself had completed)"
                else:
                    metrics["reason"] = f"{metrics['reason']}; then {note}"
            nonfinite: list[str] = []
            safe = json_safe(metrics, found=nonfinite)
            if nonfinite:
                warnings.append(f"non-finite values written as null: {', '.join(nonfinite)}")
            safe["warnings"] = warnings
            return stage.commit(safe)
        except BaseException:
            stage.abort()
            raise
    except OSError as exc:
        raise OutputError(
            str(rd.path),
            f"could not write the run ({exc}); the folder keeps its previous run",
            metrics=json_safe(metrics),
        ) from exc
    finally:
        if own:
            rd.close()
