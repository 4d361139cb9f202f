"""One run of a sweep, wherever it runs: a Dask worker process, or this one.

A worker receives the sweep's :class:`SweepPlan` once (the validated spec, the nominal URDF's
*text*, the controllers, the duration) and then :class:`Job` s (run, seed, controller). On its
first job (or :func:`warm_worker`) it builds, once per process and plan (:func:`_state`):

1. the nominal URDF, written from the plan's text into ``<cache>/sweep/<plan key>/`` (the
   truth plants are perturbed copies of it), and the :class:`~constrained_control.scenario.Scenario`
   (robot, constraint, reduced dynamics), so that it needs none of the client's files;
2. a check that it runs the client's package sources (``_cache.package_digest``): the same
   seed must give the same row on every machine;
3. the compiled loop, warmed by a 10-tick run of each controller **under a machine-wide file
   lock** in numba's cache folder: numba's cache is not safe when several processes write it at
   once (numba#4807), so the first process on a machine compiles and writes it while the others
   wait, then load it. The sweep's client warms it before it starts its workers, so they only
   load. The warm-up reports how many functions numba compiled rather than loaded.

Then each job is :func:`simulate_row`: ``build_experiment`` with the run's seed,
``Experiment.run()``, ``outputs.metrics.compute_metrics`` — no figures, no log, no replay —
and the row: the metrics' scalars, the drawn values, the status. A run whose draw cannot be
built (an unphysical plant ...) is a row with status ``error`` and the reason. A problem of
the plan itself (other sources, a spec this worker cannot build) is returned as
``{"fatal": message}`` for the client to raise: the package's exceptions do not all survive
pickling.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import socket
import sys
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConstrainedControlError, clip
from ..spec import ScenarioSpec
from .draws import column_name, drawn_parameters

__all__ = ["Job", "SweepPlan", "compile_lock", "run_job", "simulate_row", "warm", "warm_worker"]

#: Control ticks of each controller's warm-up run.
WARM_TICKS = 10
#: Metric values that are timings (they differ between runs of the same seed).
TIMING_COLUMNS = ("wall_time_s", "realtime_factor")
_LOCK_NAME = ".constrained-control-compile.lock"


@dataclass(frozen=True)
class SweepPlan:
    """What every run of a sweep shares (sent to each worker once).

    Attributes:
        key: sha256 of the plan (spec, URDF, controllers, duration).
        spec: The validated spec, its ``[robot]`` pointing at ``urdf_name`` (no example name,
            no package folders: the URDF comes as text).
        urdf_text: The nominal URDF's text.
        urdf_name: Its file name.
        controllers: The controllers every draw runs.
        duration: Override of ``[simulation] duration`` [s], or None.
        sources: The client's ``package_digest()``.
        version: The client's package version.
    """

    key: str
    spec: ScenarioSpec
    urdf_text: str
    urdf_name: str
    controllers: tuple[str, ...]
    duration: float | None
    sources: str
    version: str

    @classmethod
    def build(
        cls,
        spec: ScenarioSpec,
        urdf_text: str,
        urdf_name: str,
        controllers: tuple[str, ...],
        duration: float | None,
    ) -> SweepPlan:
        """The plan of a sweep of ``spec`` whose robot is ``urdf_text``."""
        from .. import __version__
        from .._cache import package_digest

        robot = spec.robot.model_copy(
            update={"urdf": urdf_name, "example": None, "package_dirs": []}
        )
        local = spec.model_copy(update={"robot": robot})
        h = hashlib.sha256()
        for part in (local.model_dump_json(), urdf_text, repr(controllers), repr(duration)):
            h.update(part.encode())
            h.update(b"\0")
        return cls(
            h.hexdigest(),
            local,
            urdf_text,
            urdf_name,
            tuple(controllers),
            duration,
            package_digest(),
            __version__,
        )


@dataclass(frozen=True)
class Job:
    """One run: draw ``run`` (seed ``seed``) under ``controller``."""

    run: int
    seed: int
    controller: str


# ------------------------------------------------------------------------ compiled code
def _numba_cache() -> Path:
    from numba.core import config

    from .._cache import cache_dir

    folder = getattr(config, "CACHE_DIR", "") or os.environ.get("NUMBA_CACHE_DIR", "")
    return Path(folder) if folder else cache_dir() / "numba"


@contextlib.contextmanager
def compile_lock() -> Iterator[None]:
    """Hold the machine-wide lock of numba's cache folder (one compiling process at a time)."""
    folder = _numba_cache()
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder / _LOCK_NAME, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def cache_counts() -> tuple[int, int]:
    """(loaded, compiled): numba's cache hits and misses so far over the package's compiled
    functions and the generated loop module, in this process."""
    from numba.core.dispatcher import Dispatcher

    hits = misses = 0
    for name, mod in list(sys.modules.items()):
        if mod is None or not (
            name.startswith("constrained_control") or name.startswith("cc_loop_")
        ):
            continue
        for value in list(vars(mod).values()):
            if isinstance(value, Dispatcher):
                stats = value.stats
                hits += sum(stats.cache_hits.values())
                misses += sum(stats.cache_misses.values())
    return hits, misses


def warm(scenario: Any, controllers: tuple[str, ...], seed: int = 0) -> dict[str, Any]:
    """Run each controller for :data:`WARM_TICKS` ticks under :func:`compile_lock`.

    Returns:
        ``loaded`` and ``compiled`` (numba cache hits and misses during the warm-up) and
        ``seconds``.

    Raises:
        ConstrainedControlError: The experiment of a controller cannot be built.
    """
    from ..experiment import build_experiment

    assert scenario.spec is not None
    duration = WARM_TICKS / scenario.spec.controller.rate
    t0 = time.perf_counter()
    with compile_lock():
        hits0, misses0 = cache_counts()
        for controller in controllers:
            exp = build_experiment(scenario, controller=controller, duration=duration, seed=seed)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                exp.run()
        hits, misses = cache_counts()
    return {
        "loaded": hits - hits0,
        "compiled": misses - misses0,
        "seconds": time.perf_counter() - t0,
    }


# ------------------------------------------------------------------------ one run
def _plain(value: Any) -> Any:
    if isinstance(value, bool | np.bool_):
        return int(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return float(value)
    return value


def simulate_row(
    scenario: Any,
    job: Job,
    duration: float | None = None,
    reference_condition: float | None = None,
) -> dict[str, Any]:
    """Run ``job`` on ``scenario`` (its spec's ranges drawn from the job's seed); its row.

    ``reference_condition`` is ``check_reference``'s result for the scenario and duration
    when known (:func:`~constrained_control.experiment.build_experiment`).

    Returns:
        ``run``, ``seed``, ``controller``, ``status``, ``reason``, the scalar metrics (per-joint
        ones as ``<key>_<joint>``), ``param_<name>`` for every drawn value and
        ``draw_rejections``. A run that cannot be built has status ``error``.
    """
    from ..experiment import build_experiment
    from ..outputs.metrics import compute_metrics

    head: dict[str, Any] = {"run": job.run, "seed": job.seed, "controller": job.controller}
    drawn: dict[str, Any] = {}
    robot = scenario.robot
    try:
        params, rejections = drawn_parameters(
            scenario.spec, robot.urdf_path, job.seed, str(scenario.path or "<dict>")
        )
        for name, value in params.items():
            drawn[column_name(name, "param_")] = float(value)
        drawn["draw_rejections"] = rejections
        exp = build_experiment(
            scenario,
            controller=job.controller,
            duration=duration,
            seed=job.seed,
            reference_condition=reference_condition,
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # chattering: the metrics have it (predicted, onset)
            result = exp.run()
        metrics = compute_metrics(result, robot.joint_names, scenario.constraint.row_units)
    except ConstrainedControlError as exc:
        return {**head, "status": "error", "reason": clip(str(exc)), **drawn}
    row = dict(head)
    for key, value in metrics.items():
        if isinstance(value, dict):
            for name, x in value.items():
                row[column_name(f"{key}_{name}")] = _plain(x)
        else:
            row[key] = _plain(value)
    row.update(drawn)
    return row


# ------------------------------------------------------------------------ worker state
@dataclass
class _State:
    key: str
    scenario: Any
    report: dict[str, Any]
    condition: float  # check_reference's result (the same for every draw)


_STATES: dict[str, _State] = {}


def _plan_folder(plan: SweepPlan) -> Path:
    from .._cache import cache_dir

    folder = cache_dir() / "sweep" / plan.key[:20]
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / plan.urdf_name
    if not path.is_file() or path.read_text(encoding="utf-8") != plan.urdf_text:
        tmp = folder / f".{plan.urdf_name}.{os.getpid()}.tmp"
        tmp.write_text(plan.urdf_text, encoding="utf-8")
        os.replace(tmp, path)
    return folder


def _state(plan: SweepPlan) -> _State:
    """This process's scenario for ``plan``, built and warmed once."""
    state = _STATES.get(plan.key)
    if state is not None:
        return state
    from .. import __version__
    from .._cache import package_digest
    from ..errors import SweepError
    from ..experiment import build_reference, check_reference, plan_task_path, resolve_duration
    from ..scenario import Scenario

    where = f"worker {socket.gethostname()} (pid {os.getpid()})"
    if plan.sources != package_digest():
        raise SweepError(
            f"{where} runs other constrained-control sources (version {__version__}) than the "
            f"client (version {plan.version}); install the same version on every worker"
        )
    omp = os.environ.get("OMP_NUM_THREADS")
    scenario = Scenario.from_spec(plan.spec, _plan_folder(plan))
    report = warm(scenario, plan.controllers)
    report.update(worker=where, omp_num_threads=omp)
    task = plan_task_path(scenario)
    duration = resolve_duration(scenario, task, plan.duration)
    condition = check_reference(scenario, build_reference(scenario, task), duration)
    _STATES.clear()  # one plan at a time
    state = _STATES[plan.key] = _State(plan.key, scenario, report, condition)
    return state


def warm_worker(plan: SweepPlan) -> dict[str, Any]:
    """Build and warm this process for ``plan``; its warm-up report (or ``{"fatal": ...}``)."""
    try:
        return dict(_state(plan).report)
    except ConstrainedControlError as exc:
        return {"fatal": clip(str(exc), 1000)}


def run_job(plan: SweepPlan, job: Job) -> dict[str, Any]:
    """The row of ``job`` (or ``{"fatal": ...}`` when this worker cannot run the plan)."""
    try:
        state = _state(plan)
    except ConstrainedControlError as exc:
        return {"fatal": clip(str(exc), 1000)}
    return simulate_row(state.scenario, job, plan.duration, state.condition)
