"""``run_sweep``: many seeded draws of a spec's uncertainty box, on this machine or a Dask cluster.

The phases (each timed in :attr:`SweepResult.timings`):

1. **setup**: the spec read and checked (a ``[plant]`` box is required), ``DIR`` opened
   (:class:`~.store.SweepStore`: lock, meta check), the scenario loaded in this process and
   warmed (the compiled loop is compiled here if it is not cached yet, so that workers only
   load it; every controller's experiment is built once for the first draw, so a spec problem
   is one error here rather than an error row per run), the cluster started — by default a
   :class:`distributed.LocalCluster` of ``workers`` processes with one thread each
   (``OMP_NUM_THREADS=1``), or a client of the scheduler at ``scheduler`` — and every worker
   warmed (:func:`~.worker.warm_worker`);
2. **runs**: the (run, controller) pairs not yet in ``DIR/runs.sqlite`` are submitted (a
   window of twice the workers' threads in flight), each row committed by this process as it
   arrives; SIGINT or SIGTERM stops submitting, cancels what is in flight and raises
   :class:`KeyboardInterrupt` (every finished run is kept; the same call resumes);
3. **outputs**: ``summary.json``, ``cdf.png``, ``error_vs_params.png``, and the worst and
   median run of each controller re-run here with every output of ``simulate`` (figures,
   ``log.npz``, ``plant.urdf``, ``replay.html``) in ``worst_<controller>/`` and
   ``median_<controller>/``.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from ..errors import (
    ConstrainedControlError,
    InvalidArgument,
    SchedulerUnreachable,
    SweepError,
    clip,
    echo,
)
from .draws import has_ranges, plant_box, run_seed, two_link_acceptance
from .store import FORMAT, SweepStore
from .summary import format_table, summarize, write_figures, write_json
from .worker import Job, SweepPlan, run_job, simulate_row, warm, warm_worker

__all__ = ["CONNECT_TIMEOUT", "SweepResult", "run_sweep"]

#: Most draws of one sweep (the runs still to do are listed in memory).
MAX_RUNS = 1_000_000
#: How long a client waits for a scheduler at ``--scheduler`` [s].
CONNECT_TIMEOUT = 5.0
#: How long the local cluster's workers may take to start [s].
LOCAL_START_TIMEOUT = 120.0
#: How long a client waits for a remote cluster's first worker [s].
WORKER_TIMEOUT = 60.0
#: Names of the example-run folders.
EXAMPLES = ("worst", "median")


@dataclass
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes:
        out: The sweep folder.
        summary: The content of ``summary.json``.
        table: The summary as text (what the CLI prints).
        new_rows: Rows computed by this call (the others were in ``runs.sqlite`` already).
        timings: Wall-clock seconds of ``setup``, ``runs`` and ``outputs``, and ``sim`` (the
            summed ``wall_time_s`` of the new rows: the simulations' own time).
        workers: The warm-up report of each worker (``worker``, ``compiled``, ``loaded``,
            ``seconds``, ``omp_num_threads``) and of this process (``client``).
    """

    out: Path
    summary: dict[str, Any]
    table: str
    new_rows: int
    timings: dict[str, float]
    workers: list[dict[str, Any]] = field(default_factory=list)


class _Stop:
    """SIGINT and SIGTERM while a sweep runs: recorded; raised as KeyboardInterrupt only while
    ``raising`` (outside the loop that commits rows, which polls :attr:`name` instead)."""

    def __init__(self) -> None:
        self.name: str | None = None
        self.raising = True
        self._old: dict[int, Any] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        first = self.name is None
        self.name = signal.Signals(signum).name
        if self.raising and first:
            raise KeyboardInterrupt(self.name)

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """Record signals without raising inside the block (Dask's code is in it: an exception
        there leaves its tasks half-done and its tracebacks on the console); raise after it."""
        self.raising = False
        try:
            yield
        finally:
            self.raising = True
        self.check()

    def check(self) -> None:
        """Raise KeyboardInterrupt if a signal was received."""
        if self.name is not None:
            raise KeyboardInterrupt(self.name)

    def __enter__(self) -> _Stop:
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, old in self._old.items():
            signal.signal(s, old)


def _check_args(
    runs: Any, workers: Any, seed: Any, controllers: Any, duration: Any, scheduler: Any
) -> tuple[str, ...] | None:
    from ..experiment import CONTROLLER_KINDS

    def integer(x: Any) -> bool:
        return isinstance(x, int) and not isinstance(x, bool)

    if not integer(runs) or not 1 <= runs <= MAX_RUNS:
        raise SweepError(
            f"--runs must be a whole number from 1 to {MAX_RUNS} (got {echo(runs)}); "
            "e.g. --runs 200"
        )
    if workers is not None and (not integer(workers) or workers < 1):
        raise SweepError(
            f"--workers must be a whole number >= 1 (got {echo(workers)}); leave it out for one "
            f"per core ({os.cpu_count()})"
        )
    if not integer(seed) or seed < 0:
        raise SweepError(f"--seed must be a whole number >= 0 (got {echo(seed)})")
    if duration is not None and not (
        isinstance(duration, int | float)
        and not isinstance(duration, bool)
        and duration > 0
        and math.isfinite(duration)
    ):
        raise SweepError(f"--duration must be a number of seconds > 0 (got {echo(duration)})")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        raise InvalidArgument(
            "scheduler", "a scheduler address such as 'tcp://host:8786'", scheduler
        )
    if scheduler is not None and workers is not None:
        raise SweepError(
            "--workers sizes the local cluster; with --scheduler the cluster's own workers run "
            "the sweep: leave out --workers"
        )
    if controllers is None:
        return None
    kinds = tuple(controllers.split(",")) if isinstance(controllers, str) else tuple(controllers)
    if not all(isinstance(k, str) for k in kinds):
        raise InvalidArgument("controllers", "controller names (str)", controllers)
    kinds = tuple(k.strip() for k in kinds)
    bad = [k for k in kinds if k not in CONTROLLER_KINDS]
    if not kinds or bad:
        raise SweepError(
            f"--controllers: unknown controller {clip(repr(bad[0]) if bad else repr(''), 100)}; "
            f"give a comma-separated list of {', '.join(CONTROLLER_KINDS)}"
        )
    if len(set(kinds)) != len(kinds):
        raise SweepError("--controllers names a controller twice; give each once")
    return kinds


def _check_paths(spec: Any, out: Any, client: Any) -> None:
    """Refuse a spec or folder that is not a path, and a client that is not a Dask client."""
    for name, value in (("spec", spec), ("out", out)):
        if not isinstance(value, str | os.PathLike) or not isinstance(os.fspath(value), str):
            raise InvalidArgument(name, "a path (str or pathlib.Path)", value)
    if client is not None:
        from distributed import Client

        if not isinstance(client, Client):
            raise InvalidArgument("client", "a distributed.Client (or None)", client)


def _check_duration(scenario: Any, duration: float | None) -> None:
    """Refuse, once and before any worker starts, a run length every run would refuse
    (``--duration 1e-9``: fewer than two control ticks), as ``simulate`` does."""
    from ..experiment import is_task_space, resolve_duration
    from ..outputs.budget import check_run_budget

    spec = scenario.spec
    dyn = scenario.dynamics
    if duration is None and spec.simulation.duration is None and is_task_space(scenario):
        return  # the path's own duration and a settling second: checked by the warm-up
    run_duration = resolve_duration(scenario, None, duration)
    try:
        check_run_budget(
            run_duration,
            spec.controller.rate,
            substeps=spec.simulation.substeps,
            integrator=spec.simulation.integrator,
            nv=scenario.robot.nv,
            p=dyn.n - dyn.m,
            m=dyn.m,
        )
    except ConstrainedControlError as exc:
        what = "--duration" if duration is not None else "[simulation] duration"
        raise SweepError(f"{what}: {exc}; every run of the sweep would be refused") from exc


@contextlib.contextmanager
def _cluster(workers: int | None, scheduler: str | None, client: Any) -> Iterator[tuple[Any, str]]:
    """A Dask client: ``client`` as given, one of ``scheduler``, or of a new LocalCluster."""
    if client is not None:
        yield client, "the given client"
        return
    from distributed import Client, LocalCluster

    if scheduler is not None:
        t0 = time.monotonic()
        _probe_scheduler(scheduler)  # a bad address or a closed port: refused without a Client
        try:
            cl = Client(scheduler, timeout=f"{CONNECT_TIMEOUT}s", set_as_default=False)
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            _abandon_client(exc)
            raise SchedulerUnreachable(
                scheduler,
                f"no Dask scheduler answered at {clip(repr(scheduler), 200)} within "
                f"{time.monotonic() - t0:.0f} s ({clip(str(exc) or type(exc).__name__, 200)}); "
                "start one with `dask scheduler` or leave out --scheduler",
            ) from exc
        try:
            try:
                cl.wait_for_workers(1, timeout=WORKER_TIMEOUT)
            except (TimeoutError, OSError) as exc:
                raise SchedulerUnreachable(
                    scheduler,
                    f"the scheduler at {clip(repr(scheduler), 200)} has had no worker for "
                    f"{WORKER_TIMEOUT:.0f} s; start some with `dask worker {clip(scheduler, 200)}`",
                ) from exc
            yield cl, f"the scheduler at {scheduler}"
        finally:
            with contextlib.suppress(Exception):
                cl.close(timeout=10)
        return
    n = workers or os.cpu_count() or 1
    env = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    try:
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            silence_logs=logging.ERROR,
            env=env,
        )
    except Exception as exc:  # Dask raises assorted types (OSError, TimeoutError, RuntimeError)
        raise SweepError(
            f"could not start a local Dask cluster of {n} workers "
            f"({clip(f'{type(exc).__name__}: {exc}', 300)}); try fewer --workers"
        ) from exc
    try:
        cl = Client(cluster, set_as_default=False)
        try:
            try:
                cl.wait_for_workers(n, timeout=LOCAL_START_TIMEOUT)
            except (TimeoutError, OSError) as exc:
                raise SweepError(
                    f"the local Dask cluster started {len(cl.nthreads())} of {n} workers in "
                    f"{LOCAL_START_TIMEOUT:.0f} s; try fewer --workers"
                ) from exc
            yield cl, f"{n} local worker{'s' if n != 1 else ''}"
        finally:
            with contextlib.suppress(Exception):
                cl.close(timeout=10)
    finally:
        with contextlib.suppress(Exception):
            cluster.close(timeout=20)


#: The Dask protocols a ``--scheduler`` address may use (TCP underneath).
SCHEDULER_PROTOCOLS = ("tcp", "tls", "ws", "wss")


def _probe_scheduler(address: str) -> None:
    """Refuse an address that is malformed, of another protocol, or whose port does not
    accept a TCP connection within :data:`CONNECT_TIMEOUT` — before a Dask client exists (a
    client whose connection failed spends 10 s closing in its ``__del__`` and prints a
    traceback there)."""
    import socket

    from distributed.comm.addressing import parse_address, parse_host_port

    shown = clip(repr(address), 200)

    def unreachable(why: str) -> SchedulerUnreachable:
        return SchedulerUnreachable(
            address,
            f"no Dask scheduler answered at {shown} ({why}); start one with `dask scheduler` "
            "or leave out --scheduler",
        )

    try:
        protocol, location = parse_address(address, strict=True)
        host, port = parse_host_port(location)
    except (ValueError, TypeError) as exc:
        raise SchedulerUnreachable(
            address,
            f"--scheduler {shown} is not an address like tcp://host:8786 ({clip(str(exc), 200)})",
        ) from exc
    if protocol not in SCHEDULER_PROTOCOLS:
        raise SchedulerUnreachable(
            address,
            f"--scheduler {shown} uses protocol {protocol!r}; give one of "
            f"{', '.join(SCHEDULER_PROTOCOLS)} (e.g. tcp://host:8786)",
        )
    if not isinstance(port, int) or not 0 < port < 65536:
        raise SchedulerUnreachable(
            address, f"--scheduler {shown} needs a port from 1 to 65535 (e.g. tcp://host:8786)"
        )
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT):
            pass
    except OSError as exc:
        raise unreachable(clip(exc.strerror or type(exc).__name__, 200)) from exc
    # then Dask's own handshake, with a deadline (a port that accepts and stays silent would
    # hold a client's connection open without end)
    import asyncio

    from distributed.comm import connect

    async def handshake() -> None:
        comm = await connect(address, timeout=CONNECT_TIMEOUT)
        await comm.close()

    try:
        asyncio.run(asyncio.wait_for(handshake(), CONNECT_TIMEOUT + 1.0))
    except (OSError, TimeoutError, ValueError) as exc:
        why = f"no Dask handshake within {CONNECT_TIMEOUT:.0f} s: {type(exc).__name__}"
        raise unreachable(why) from exc


def _abandon_client(exc: BaseException) -> None:
    """Mark the client a failed ``Client(...)`` left behind as closed, so its ``__del__``
    neither waits 10 s nor prints a traceback at exit."""
    from distributed import Client

    tb = exc.__traceback__
    while tb is not None:
        obj = tb.tb_frame.f_locals.get("self")
        if isinstance(obj, Client):
            with contextlib.suppress(Exception):
                obj.status = "closed"
                obj._loop_runner.stop()
            return
        tb = tb.tb_next


def _fatal(report: dict[str, Any]) -> None:
    if "fatal" in report:
        raise SweepError(str(report["fatal"]))


def _warm_workers(cl: Any, plan: SweepPlan, stop: _Stop) -> list[dict[str, Any]]:
    """Warm every connected worker (one task each, pinned to it); their reports."""
    addresses = sorted(cl.nthreads())
    futures = [
        cl.submit(warm_worker, plan, workers=[a], allow_other_workers=False, pure=False)
        for a in addresses
    ]
    try:
        while not all(f.done() for f in futures):
            if stop.name is not None:
                raise KeyboardInterrupt(stop.name)
            time.sleep(0.02)
    finally:
        if not all(f.done() for f in futures):
            with contextlib.suppress(Exception):
                cl.cancel(futures, force=True)
    reports = cl.gather(futures)
    for r in reports:
        _fatal(r)
    return list(reports)


def _spec_digest(text: bytes) -> str:
    return hashlib.sha256(text).hexdigest()


def _progress(total: int, initial: int, failed: int, enabled: bool) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    bar = tqdm(
        total=total, initial=initial, unit="run", desc="sweep", file=sys.stderr, mininterval=0.5
    )
    bar.set_postfix(failed=failed, refresh=False)
    return bar


def _run_jobs(
    cl: Any,
    plan: SweepPlan,
    jobs: list[Job],
    store: SweepStore,
    stop: _Stop,
    on_row: Callable[[dict[str, Any]], None],
) -> float:
    """Submit ``jobs`` (a bounded window in flight) and commit each row as it arrives.

    Returns:
        The summed ``wall_time_s`` of the rows.

    Raises:
        KeyboardInterrupt: A signal (after cancelling what is in flight).
        SweepError: A worker cannot run the plan, or a task failed unexpectedly.
    """
    from distributed import as_completed

    plan_future = cl.scatter(plan, broadcast=True, hash=False)
    pending = iter(jobs)
    inflight: dict[str, tuple[Any, Job]] = {}
    ac = as_completed(loop=cl.loop)
    window = 2
    checked = -math.inf
    sim = 0.0

    def top_up() -> None:
        nonlocal window, checked
        if time.monotonic() - checked > 2.0:  # a remote cluster may grow
            window = max(2, 2 * sum(cl.nthreads().values()))
            checked = time.monotonic()
        while len(inflight) < window:
            job = next(pending, None)
            if job is None:
                return
            fut = cl.submit(run_job, plan_future, job, pure=False)
            inflight[fut.key] = (fut, job)
            ac.add(fut)

    try:
        top_up()
        while inflight:
            if stop.name is not None:
                raise KeyboardInterrupt(stop.name)
            batch = ac.next_batch(block=False)
            if not batch:
                time.sleep(0.02)
                continue
            for fut in batch:
                _, job = inflight.pop(fut.key)
                if fut.status != "finished":
                    exc = fut.exception() if fut.status == "error" else None
                    raise SweepError(
                        f"run {job.run} ({job.controller}, seed {job.seed}) failed on a worker: "
                        f"{clip(f'{type(exc).__name__}: {exc}' if exc else fut.status, 400)}; "
                        "the finished runs are saved: run the same command to resume"
                    )
                row = fut.result()
                _fatal(row)
                store.insert(row)
                sim += float(row.get("wall_time_s") or 0.0)
                on_row(row)
            top_up()
    finally:
        if inflight:
            with contextlib.suppress(Exception):
                cl.cancel([f for f, _ in inflight.values()], force=True)
    return sim


def _write_example(
    scenario: Any,
    run: int,
    seed: int,
    controller: str,
    folder: Path,
    duration: float | None,
    role: str,
) -> None:
    """Re-run draw ``run`` (seed ``seed``) under ``controller`` here and write every output of
    ``simulate`` into ``folder``, unless ``folder`` holds that run already."""
    import warnings

    from ..experiment import build_experiment
    from ..outputs import load_run, write_run
    from ..viz.replay import write_replay_html

    with contextlib.suppress(ConstrainedControlError, OSError, ValueError):
        old = load_run(folder).metrics.get("run", {})
        sweep = old.get("sweep", {})
        if (
            old.get("seed") == seed
            and old.get("controller") == controller
            and sweep.get("run") == run
            and sweep.get("duration") == duration
        ):
            return
    exp = build_experiment(scenario, controller=controller, duration=duration, seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = exp.run()
    scene = exp.scene()

    def replay(path: Path) -> list[str]:
        notes: list[str] = []
        write_replay_html(path, scene, result.log, notes=notes)
        return notes

    part = exp.scenario.dynamics.partition
    assert part is not None
    spec = exp.scenario.spec
    name = spec.name if spec is not None and spec.name else ""
    description = dict(exp.description)
    description["sweep"] = {"run": run, "role": role, "duration": duration}
    write_run(
        folder,
        result,
        joint_names=exp.scenario.robot.joint_names,
        position_names=part.position_names,
        plant_urdf=exp.plant_urdf,
        description=description,
        title=f"{name} ({role} {controller}, seed {seed})".strip(),
        extra_files={"replay.html": replay},
        row_labels=exp.scenario.constraint.row_labels,
        row_units=exp.scenario.constraint.row_units,
    )


def run_sweep(
    spec: str | Path,
    runs: int,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    seed: int = 0,
    controllers: Sequence[str] | str | None = None,
    duration: float | None = None,
    progress: bool = False,
    client: Any = None,
    examples: bool = True,
) -> SweepResult:
    """Run ``runs`` seeded draws of ``spec``'s uncertainty box under each controller.

    Run ``i`` draws its plant (and the spec's other ranges) from :func:`~.draws.run_seed`
    ``(seed, i)``; every controller runs on the same draws. Results go to ``out``
    (``runs.sqlite``, ``summary.json``, figures, the worst and median runs); calling again with
    the same arguments resumes, skipping the runs stored.

    Args:
        spec: The scenario spec (.toml); its ``[plant]`` must have a box.
        runs: Number of draws (>= 1).
        out: The sweep folder (new, empty, or one made by the same sweep).
        workers: Worker processes of the local cluster (default: one per core).
        scheduler: Address of a running Dask scheduler (``tcp://host:8786``) instead.
        seed: The sweep's seed (>= 0).
        controllers: Controllers to compare (default: the spec's ``[controller] kind``).
        duration: Override of ``[simulation] duration`` [s].
        progress: Show a progress bar (runs, failures so far) on standard error.
        client: An existing ``distributed.Client`` to run on (then ``workers`` and
            ``scheduler`` are ignored).
        examples: Re-run and write the worst and median run of each controller.

    Returns:
        The :class:`SweepResult`.

    Raises:
        SweepError: Bad arguments, a spec without a ``[plant]`` box, a worker that cannot run
            the plan; :class:`~constrained_control.errors.SweepMismatch` for a folder made by
            another sweep; :class:`~constrained_control.errors.SchedulerUnreachable`.
        ConstrainedControlError: A spec that cannot be built (the message names it).
        KeyboardInterrupt: SIGINT or SIGTERM (what finished is saved).
    """
    t0 = time.perf_counter()
    kinds_arg = _check_args(runs, workers, seed, controllers, duration, scheduler)
    _check_paths(spec, out, client)
    from .. import __version__
    from ..errors import SpecError, os_problem
    from ..spec import read_spec

    spec_obj, _ = read_spec(spec)
    spec_path = Path(spec)
    try:
        spec_text = spec_path.read_bytes()
    except OSError as exc:
        raise SpecError(str(spec_path), "", os_problem(exc, str(spec_path))) from exc
    if not plant_box(spec_obj):
        raise SweepError(
            f"{clip(str(spec_path), 200)}: [plant] has no box, so every run would simulate the "
            "same plant; give ranges: mass_scale = [lo, hi], inertia_scale, com_offset, "
            "two_link = { a = [lo, hi], ... }, or a link's or the payload's mass = [lo, hi]"
        )
    kinds = kinds_arg or (spec_obj.controller.kind,)
    dur = float(duration) if duration is not None else None
    meta = {
        "format": FORMAT,
        "spec_sha256": _spec_digest(spec_text),
        "seed": str(seed),
        "controllers": ",".join(kinds),
        "duration": repr(dur),
        "version": __version__,
        "runs": str(runs),
    }
    timings: dict[str, float] = {}
    reports: list[dict[str, Any]] = []
    new_rows = 0
    with _Stop() as stop, SweepStore(out) as store:
        total = runs * len(kinds)
        try:
            store.check_meta(meta)
            from ..scenario import load_scenario

            scenario = load_scenario(spec_path)
            _check_duration(scenario, dur)
            robot = scenario.robot
            urdf_text = robot.urdf_text or ""
            store.check_meta({"urdf_sha256": _spec_digest(urdf_text.encode())})
            done = store.done()
            jobs = [
                Job(i, run_seed(seed, i), c)
                for i in range(runs)
                for c in kinds
                if (i, c) not in done
            ]
            sim = 0.0
            if jobs:
                plan = SweepPlan.build(
                    spec_obj,
                    urdf_text,
                    (robot.urdf_path.name if robot.urdf_path is not None else "robot.urdf"),
                    kinds,
                    dur,
                )
                with contextlib.ExitStack() as stack:
                    # a local cluster starts once this process has compiled (or loaded) the loop,
                    # so that its workers only load it; a remote scheduler is reached first, so
                    # that an address without one is refused at once
                    cl = None
                    if scheduler is not None or client is not None:
                        with stop.deferred():
                            cl, _ = stack.enter_context(_cluster(workers, scheduler, client))
                    client_report = warm(scenario, kinds, seed=jobs[0].seed)
                    client_report["worker"] = "client"
                    reports.append(client_report)
                    with stop.deferred():
                        if cl is None:
                            cl, _ = stack.enter_context(_cluster(workers, scheduler, client))
                        reports.extend(_warm_workers(cl, plan, stop))
                    timings["setup"] = time.perf_counter() - t0
                    t1 = time.perf_counter()
                    failed = sum(1 for r in store.rows(runs, kinds) if r.get("status") != "ok")
                    bar = _progress(total, total - len(jobs), failed, progress)
                    counts = {"failed": failed}

                    def on_row(row: dict[str, Any]) -> None:
                        if row.get("status") != "ok":
                            counts["failed"] += 1
                        if bar is not None:
                            bar.set_postfix(failed=counts["failed"], refresh=False)
                            bar.update(1)

                    stop.raising = False
                    try:
                        sim = _run_jobs(cl, plan, jobs, store, stop, on_row)
                    except (OSError, TimeoutError) as exc:  # the cluster went away
                        raise SweepError(
                            f"lost the Dask cluster ({clip(f'{type(exc).__name__}: {exc}', 300)})"
                            "; the finished runs are saved: run the same command to resume"
                        ) from exc
                    finally:
                        stop.raising = True
                        if bar is not None:
                            bar.close()
                    new_rows = len(jobs)
                    timings["runs"] = time.perf_counter() - t1
            else:
                timings["setup"] = time.perf_counter() - t0
                timings["runs"] = 0.0
            timings["sim"] = sim
            t2 = time.perf_counter()
            stop.check()
            rows = store.rows(runs, kinds)
            draws: dict[str, Any] = {
                "plant_box": plant_box(spec_obj),
                "ranges": has_ranges(spec_obj),
            }
            tl = spec_obj.plant.two_link
            if tl is not None and any(isinstance(x, list) for x in (tl.a, tl.b, tl.c)):
                per_run = {r["run"]: int(r.get("draw_rejections") or 0) for r in rows}
                drawn = sum(per_run.values()) + len(per_run)
                draws["two_link_rejected_fraction"] = (
                    sum(per_run.values()) / drawn if drawn else None
                )
                draws["two_link_rejected_fraction_expected"] = 1.0 - two_link_acceptance(
                    tl.a, tl.b, tl.c
                )
            summary = summarize(
                rows,
                kinds,
                spec=str(spec_path.resolve()),
                seed=seed,
                runs=runs,
                duration=dur,
                draws=draws,
            )
            title = spec_obj.name or spec_path.stem
            write_json(store.path / "summary.json", summary)
            write_figures(store.path, rows, kinds, title)
            if examples:
                for c in kinds:
                    entry = summary["controllers"][c]
                    for role in EXAMPLES:
                        brief = entry[role]
                        if brief is not None:
                            _write_example(
                                scenario,
                                int(brief["run"]),
                                int(brief["seed"]),
                                c,
                                store.path / f"{role}_{c}",
                                dur,
                                role,
                            )
            timings["outputs"] = time.perf_counter() - t2
            summary["timing_s"] = dict(timings)
            summary["workers"] = reports
            write_json(store.path / "summary.json", summary)
        except KeyboardInterrupt as exc:
            wanted = {(i, c) for i in range(runs) for c in kinds}
            saved = len(store.done() & wanted)
            raise KeyboardInterrupt(
                f"{exc}: {saved} of {total} runs are saved in {clip(str(store.path), 200)}"
                "; run the same command to resume"
            ) from None
    return SweepResult(store.path, summary, format_table(summary), new_rows, timings, reports)


def run_inline(spec: str | Path, job: Job, duration: float | None = None) -> dict[str, Any]:
    """The row of ``job`` computed in this process from the spec file (for checks)."""
    from ..scenario import load_scenario

    return simulate_row(load_scenario(spec), job, duration)
