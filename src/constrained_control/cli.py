"""The ``constrained-control`` command line.

Every :class:`~constrained_control.errors.ConstrainedControlError` becomes one line on
stderr (``error: ...``, at most :data:`MESSAGE_LIMIT` characters) and exit code 2, without a
traceback; so does a command line argparse refuses (:class:`_Parser`: no usage block). SIGINT
or SIGTERM at any moment — from the package's first import (:mod:`._early`) — ends as
``error: interrupted ...`` and exit code 130.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import Any, NoReturn

from . import __version__, _early
from .errors import (
    ConstrainedControlError,
    DamagedRun,
    OutputError,
    RunFailed,
    _clip,
    bounded_repr,
)

#: Most characters of the ``error:`` line (messages bound what they echo; this bounds the rest).
MESSAGE_LIMIT = 2000


def _cmd_inspect(args: argparse.Namespace) -> int:
    from .inspection import inspect_scenario
    from .scenario import load_scenario

    scenario = load_scenario(args.spec)
    report = inspect_scenario(scenario)
    if args.json:
        print(json.dumps(report.to_dict(), indent=2))
    else:
        print(f"scenario     {args.spec}")
        print(report.format())
    return 0


class _Signals:
    """SIGINT and SIGTERM, recorded: while armed, the first one raises KeyboardInterrupt (so
    the run stops at its tick and keeps what it computed); every later one, and every one
    while the outputs are written, is only recorded (so the files are finished, with the
    true status)."""

    def __init__(self) -> None:
        self.received: list[tuple[str, float]] = _early.take_over()  # while the package loaded
        self.armed = True
        self._disarmed_at = 0.0

    def install(self, deferred: bool = False) -> None:
        """Take over SIGINT and SIGTERM; ``deferred``: only record them until :meth:`arm` (an
        exception raised inside a C extension's import, scipy's for one, comes out as an
        ``ImportError: initialization failed`` instead of the interrupt)."""
        self.armed = not deferred
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self._handle)

    def arm(self) -> None:
        """From now on the first signal raises KeyboardInterrupt; one received while deferred
        raises it now."""
        if self.received:
            self.armed = False
            raise KeyboardInterrupt(f"{self.first_name()} while loading")
        self.armed = True

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.received.append((signal.Signals(signum).name, time.monotonic()))
        if self.armed:
            self.armed = False
            raise KeyboardInterrupt(signal.Signals(signum).name)

    def disarm(self) -> None:
        """From now on, signals are only recorded (the first call marks the run's end)."""
        self.armed = False
        if not self._disarmed_at:
            self._disarmed_at = time.monotonic()

    def first_name(self) -> str:
        return self.received[0][0] if self.received else "a signal"

    def while_writing(self) -> str | None:
        """The first signal received since :meth:`disarm`, described, or None."""
        for name, at in self.received:
            if at >= self._disarmed_at:
                return (
                    f"{name} received while writing the outputs, "
                    f"{at - self._disarmed_at:.2f} s after the run ended"
                )
        return None


def _check_number(name: str, value: float | None, zero: bool = False) -> None:
    """Refuse a numeric option that is NaN, infinite, negative, or zero unless ``zero``."""
    if value is not None and not (math.isfinite(value) and (value >= 0 if zero else value > 0)):
        raise ConstrainedControlError(
            f"{name} must be a finite number {'>=' if zero else '>'} 0 (got {bounded_repr(value)})"
        )


def _visual_bytes(robot: Any) -> int:
    """The bytes of the robot's visual mesh files (what ``replay.html`` embeds)."""
    seen: set[str] = set()
    total = 0
    for geom in robot.visual_model.geometryObjects:
        path = str(getattr(geom, "meshPath", "") or "")
        if path and path not in seen and os.path.isfile(path):
            seen.add(path)
            total += os.path.getsize(path)
    return total


def _cmd_simulate(args: argparse.Namespace) -> int:
    import warnings

    from .outputs import RunDirectory, check_out_dir, check_run_budget

    if args.out:
        out_dir = Path(args.out)
    else:
        from .experiment import default_out_dir

        out_dir = default_out_dir(args.spec)
    check_out_dir(out_dir)  # a file, a link, a read-only folder, a bad name: refused now
    _check_number("--duration", args.duration)
    if args.seed is not None and args.seed < 0:
        raise ConstrainedControlError(f"--seed must be a whole number >= 0 (got {args.seed})")
    if args.live and not args.speed > 0:
        raise ConstrainedControlError(
            f"--speed must be > 0 (got {bounded_repr(args.speed)}); try 1 or 2"
        )
    if args.live:
        _check_number("--speed", args.speed)
    signals = _Signals()
    signals.install(deferred=True)  # the modules load, C extensions included, uninterrupted
    from .control.controller import ChatteringWarning
    from .experiment import load_experiment
    from .outputs import write_run

    signals.arm()

    # the folder's lock first: a second run into it is refused at once, not after the build
    created = not os.path.lexists(out_dir)
    rundir = RunDirectory.open(out_dir)
    try:
        exp = load_experiment(
            args.spec, controller=args.controller, duration=args.duration, seed=args.seed
        )
        robot = exp.scenario.robot
        # the replay draws both geometries: build them (and check their files) before the run
        robot.visual_model, robot.collision_model  # noqa: B018
        dyn = exp.scenario.dynamics
        part = dyn.partition
        assert part is not None
        st = exp.settings
        budget = check_run_budget(
            st.duration,
            st.rate,
            substeps=st.substeps,
            integrator=st.integrator,
            nv=robot.nv,
            p=dyn.n - dyn.m,
            m=dyn.m,
            mesh_bytes=_visual_bytes(robot),
            urdf_bytes=len(exp.plant_urdf.encode("utf-8")),
            task=exp.task is not None,
        )
        rundir.check_space(budget.disk_bytes)
    except BaseException:
        if created:
            rundir.abandon()  # nothing of the refused run is left
        rundir.close()
        raise
    shown = _clip(str(out_dir))
    with rundir:
        print(
            f"simulating {_clip(args.spec)}: {robot.name}, controller "
            f"{exp.description['controller']}, {exp.settings.duration:g} s at "
            f"{exp.settings.rate:g} Hz -> {shown}",
            file=sys.stderr,
        )
        server = None
        on_tick = None
        scene = exp.scene()
        try:
            if args.live:
                from .viz.live import LiveView
                from .viz.server import LoopbackServer

                server = LoopbackServer()
                print(f"live viewer: {server.web_url}", file=sys.stderr, flush=True)
                vis = server.visualizer()
                scene.draw(vis)
                on_tick = LiveView(scene, vis, speed=args.speed)
            shown_bar = _progress_bar(exp.settings.steps, enabled=not (args.quiet or args.live))

            def bar(k: int | None, n: int | None) -> None:
                if k is not None and n is not None and k >= n:
                    signals.disarm()  # the loop is over: a signal now must not lose its result
                shown_bar(k, n)

            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", ChatteringWarning)
                try:
                    result = exp.run(progress=bar, on_tick=on_tick)
                except KeyboardInterrupt:
                    raise KeyboardInterrupt(
                        f"{signals.first_name()} before the first tick; nothing was written"
                    ) from None
                signals.disarm()
            bar(None, None)
        finally:
            if server is not None:
                server.close()
        signals.disarm()
        if result.status == "interrupted":
            result = dataclasses.replace(result, reason=f"{signals.first_name()}: {result.reason}")
        for w in caught:
            if issubclass(w.category, ChatteringWarning):
                print(f"warning: {w.message}", file=sys.stderr)
        if on_tick is not None and on_tick.failure:
            print(f"warning: {on_tick.failure}", file=sys.stderr)
        from .viz.replay import write_replay_html

        def replay(path: Path) -> list[str]:
            notes: list[str] = []
            write_replay_html(path, scene, result.log, notes=notes)
            return notes

        spec = exp.scenario.spec
        title = spec.name if spec is not None and spec.name else ""
        try:
            metrics = write_run(
                rundir,
                result,
                joint_names=robot.joint_names,
                position_names=part.position_names,
                plant_urdf=exp.plant_urdf,
                description=exp.description,
                title=title,
                extra_files={"replay.html": replay},
                interrupted=signals.while_writing,
                row_labels=exp.scenario.constraint.row_labels,
                row_units=exp.scenario.constraint.row_units,
            )
        except OutputError as exc:
            if exc.metrics:
                print(_metrics_table(exc.metrics))
            raise
    print(_metrics_table(metrics))
    for w in metrics["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    names = ", ".join(_short_names(metrics["files"]))
    print(f"wrote {shown}/: metrics.json, {names}")
    if metrics["status"] == "interrupted":  # a signal after the commit changes nothing
        print(
            f"error: {metrics['status']}: {metrics['reason']}; what was computed is in {shown}/",
            file=sys.stderr,
        )
        return 130
    if metrics["status"] != "ok":
        from .simulation.outcome import COMPLETED

        where = "the whole run" if metrics["status"] in COMPLETED else "everything up to then"
        raise RunFailed(f"run {metrics['status']}: {metrics['reason']} ({where} is in {shown}/)")
    return 0


def _short_names(files: dict[str, Any]) -> list[str]:
    """The run's file names, the figures folded into ``fig*.png``."""
    names = [n for n in files if not n.startswith("fig")]
    return names + (["fig*.png"] if len(names) < len(files) else [])


def _cmd_replay(args: argparse.Namespace) -> int:
    import time

    from .outputs import load_run

    run = load_run(args.dir)  # a damaged folder is refused before the heavy imports
    _check_number("--seconds", args.seconds, zero=True)
    from .experiment import load_experiment
    from .viz.replay import build_animation, replay_fps
    from .viz.server import LoopbackServer, handle_termination

    spec = run.metrics["run"].get("spec")  # a str or None (load_run checks it)
    if not spec or not Path(spec).is_file():
        raise RunFailed(
            f"{_clip(str(args.dir))}: its spec {bounded_repr(spec)} is gone; it is needed to "
            "draw the scene"
        )
    log = run.log
    t = log["t"]
    duration = float(t[-1] + (t[1] - t[0])) if t.size >= 2 else None  # the span simulated
    exp = load_experiment(spec, duration=duration)
    _check_same_robot(args.dir, run, exp)
    scene = exp.scene()
    handle_termination()
    with LoopbackServer() as server:
        print(f"replay viewer: {server.web_url}", file=sys.stderr, flush=True)
        vis = server.visualizer()
        scene.draw(vis)
        anim = build_animation(scene, vis, log, replay_fps(log["t"]))
        vis.set_animation(anim, play=True, repetitions=1)
        try:
            if args.seconds is not None:
                time.sleep(args.seconds)
            else:
                print("press Ctrl-C to stop", file=sys.stderr, flush=True)
                while True:
                    time.sleep(3600)
        except KeyboardInterrupt:
            pass
    return 0


def _check_same_robot(folder: str, run: Any, exp: Any) -> None:
    """Refuse a run whose spec now describes another robot than the one its log moved."""
    joints = list(exp.scenario.robot.joint_names)
    part = exp.scenario.dynamics.partition
    positions = list(part.position_names) if part is not None else []
    logged, logged_positions = run.meta["joint_names"], run.meta["position_names"]
    if joints != logged or positions != logged_positions:
        raise DamagedRun(
            folder,
            f"its spec {bounded_repr(run.metrics['run']['spec'])} now describes another robot "
            f"(joints {bounded_repr(joints)}, position coordinates {bounded_repr(positions)}) "
            f"than its log (joints {bounded_repr(logged)}, position coordinates "
            f"{bounded_repr(logged_positions)}); restore the spec or rerun simulate",
            "metrics.json",
        )


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .sweep import run_sweep

    result = run_sweep(
        args.spec,
        args.runs,
        args.out,
        workers=args.workers,
        scheduler=args.scheduler,
        seed=args.seed,
        controllers=args.controllers,
        duration=args.duration,
        progress=not args.quiet,
    )
    print(result.table)
    draws = result.summary.get("draws", {})
    if draws.get("two_link_rejected_fraction") is not None:
        print(
            f"two-link box: {100 * draws['two_link_rejected_fraction']:.1f} % of the (a, b, c) "
            f"draws rejected as unphysical (a b < c^2; expected "
            f"{100 * draws['two_link_rejected_fraction_expected']:.1f} %)"
        )
    t = result.timings
    print(
        f"{result.new_rows} new runs in {t.get('runs', 0.0):.1f} s ({t.get('sim', 0.0):.1f} s of "
        f"simulation), setup {t.get('setup', 0.0):.1f} s, outputs {t.get('outputs', 0.0):.1f} s"
    )
    names = sorted(p.name + ("/" if p.is_dir() else "") for p in result.out.iterdir())
    shown = ", ".join(
        n for n in names if not n.startswith(".") and not n.endswith(("-wal", "-shm"))
    )
    print(f"wrote {_clip(str(result.out))}/: {shown}")
    return 0


def _progress_bar(total: int, enabled: bool) -> Any:
    if not enabled:
        return lambda k, n: None
    from tqdm import tqdm

    bar = tqdm(total=total, unit="tick", file=sys.stderr, leave=False, mininterval=0.5)

    def update(k: int | None, n: int | None) -> None:
        if k is None:
            bar.close()
            return
        bar.update(k - bar.n)

    return update


def _metrics_table(m: dict[str, object]) -> str:
    keys = [
        ("status", ""),
        ("position_error_rms", "rad"),
        ("position_error_final", "rad"),
        ("force_error_rms", "N"),
        ("force_error_final", "N"),
        ("moment_error_rms", "N m"),
        ("moment_error_final", "N m"),
        ("constraint_violation_max", "m"),
        ("torque_total_variation_sum", "N m"),
        ("chattering_predicted_s", "s"),
        ("chattering_onset_s", "s"),
        ("sim_time_s", "s"),
        ("wall_time_s", "s"),
        ("realtime_factor", "x"),
    ]
    for key, unit in (
        ("task_position_error_rms", "m"),
        ("task_position_error_final", "m"),
        ("task_orientation_error_max", "rad"),
    ):
        if key in m:  # a task-space run
            keys.insert(keys.index(("force_error_rms", "N")), (key, unit))
    lines = []
    for key, unit in keys:
        if key.startswith("moment_") and key not in m:  # no rows of the rotation
            continue
        val = m.get(key)
        if val is None and key.startswith("chattering_"):
            lines.append(f"  {key:28s} {'never':>12s}")
            continue
        text = f"{val:.4g}" if isinstance(val, float) else str(val)
        lines.append(f"  {key:28s} {text:>12s} {unit}")
    peaks = m.get("torque_peak")
    if isinstance(peaks, dict):
        lines.append(
            "  torque_peak                  "
            + ", ".join(f"{k} {v:.3g}" for k, v in peaks.items())
            + " N m"
        )
    return "\n".join(lines)


class _Parser(argparse.ArgumentParser):
    """argparse's parser, whose refusals are one ``error:`` line and exit code 2 (no usage
    block, no second prefix); ``--help`` shows the usage."""

    def error(self, message: str) -> NoReturn:
        text = " ".join(str(message)[: 4 * MESSAGE_LIMIT].split())
        line = f"{self.prog}: {text}; see {self.prog} --help"
        if len(line) > MESSAGE_LIMIT:
            line = line[:MESSAGE_LIMIT] + "…"
        self.exit(2, f"error: {line}\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for documentation and tests)."""
    parser = _Parser(
        prog="constrained-control",
        description=(
            "Robot manipulators held to surfaces: load a URDF and a TOML scenario spec, build "
            "the constraint manifold and the reduced dynamics, and run Mnif's robust optimal "
            "force-motion controller against a perturbed truth plant. Each subcommand has its "
            "own --help."
        ),
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser(
        "inspect",
        help="print the robot, constraint, partition and checks at q0",
        description=(
            "Load SPEC and print, without simulating: the robot (nv, joints, locked joints), "
            "the constraints (m, kinds), the partition (force and position coordinates, "
            "cond(J1)) and, at the start configuration, |Phi|, the eigenvalues of M2*, the "
            "skew-symmetry residual of dM2*/dt - 2 C2*, the force that holds the limp robot "
            "at rest, and the agreement of the reduced forward dynamics with a full-space KKT "
            "solve."
        ),
    )
    p.add_argument("spec", metavar="SPEC", help="scenario spec (.toml)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=_cmd_inspect)
    p = sub.add_parser(
        "simulate",
        help="run the controller against the truth plant and write the results",
        description=(
            "Run SPEC's controller at its rate (zero-order hold) against the truth plant (the "
            "spec's [plant] perturbation of the URDF, with its disturbance and noise), print "
            "a metrics table, and write DIR/: metrics.json, log.npz, the paper's figures "
            "(fig*.png), plant.urdf and replay.html. Exit code 0 for an ok run, 2 for bad "
            "input or a failed run (its results are written), 130 when interrupted."
        ),
    )
    p.add_argument("spec", metavar="SPEC", help="scenario spec (.toml)")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/<spec name>)")
    p.add_argument(
        "--controller",
        choices=["mnif", "optimal", "computed_torque"],
        help="override [controller] kind",
    )
    p.add_argument("--duration", type=float, metavar="S", help="override [simulation] duration [s]")
    p.add_argument("--seed", type=int, metavar="N", help="override the plant and noise seeds")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--live",
        action="store_true",
        help="draw the run live in meshcat as it is computed (served on 127.0.0.1 only)",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="X",
        help="with --live: simulated seconds per wall second (default 1)",
    )
    p.set_defaults(func=_cmd_simulate)
    p = sub.add_parser(
        "sweep",
        help="run many seeded draws of the spec's uncertainty box, locally or on a Dask cluster",
        description=(
            "Run --runs draws of the spec's [plant] box (and of its other ranges), each "
            "controller on the same draws, on a local Dask cluster (one process per worker) "
            "or on the Dask scheduler at --scheduler. Results go to DIR/runs.sqlite (one row "
            "per run and controller, committed as each finishes) and DIR/summary.json, with "
            "the CDF of the final errors, the errors against each drawn parameter, and every "
            "output of the worst and median run of each controller (worst_<controller>/, "
            "median_<controller>/). Run the same command again to resume."
        ),
    )
    p.add_argument("spec", metavar="SPEC", help="scenario spec (.toml) with a [plant] box")
    p.add_argument("--runs", type=int, required=True, metavar="N", help="number of draws (>= 1)")
    p.add_argument(
        "--out", required=True, metavar="DIR", help="sweep folder (new, empty, or to resume)"
    )
    p.add_argument(
        "--workers", type=int, metavar="K", help="local worker processes (default: one per core)"
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="address of a running Dask scheduler, e.g. tcp://host:8786",
    )
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the sweep (default 0)")
    p.add_argument(
        "--controllers",
        metavar="LIST",
        help="comma-separated controllers to compare, e.g. mnif,optimal,computed_torque "
        "(default: the spec's [controller] kind)",
    )
    p.add_argument("--duration", type=float, metavar="T", help="override [simulation] duration [s]")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_sweep)
    p = sub.add_parser(
        "replay",
        help="open a finished run in the live meshcat viewer",
        description=(
            "Check the run folder DIR written by simulate (every file against the manifest of "
            "its metrics.json), rebuild its scene from the spec it names, and play the run in "
            "a meshcat viewer served on 127.0.0.1 (the URL is printed), with the same playback "
            "bar as replay.html."
        ),
    )
    p.add_argument("dir", metavar="DIR", help="a folder written by simulate")
    p.add_argument(
        "--seconds",
        type=float,
        metavar="S",
        help="serve this long, then exit (default: until Ctrl-C)",
    )
    p.set_defaults(func=_cmd_replay)
    return parser


def _show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: Any = None,
    line: str | None = None,
) -> None:
    """Print a warning as one ``warning: ...`` line (no source location, no code line)."""
    text = " ".join(str(message)[: 4 * MESSAGE_LIMIT].split())
    print(f"warning: {text[:MESSAGE_LIMIT]}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; return the exit code (0 ok, 2 bad input, 130 interrupted)."""
    import warnings

    shown = warnings.showwarning
    warnings.showwarning = _show_warning
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        _take_signals()
        parser = build_parser()
        args = parser.parse_args(argv)
        return int(args.func(args))
    except ConstrainedControlError as exc:
        # one line, no echoed input longer than ~200 characters, and bounded as a whole
        message = " ".join(_clip(word) for word in str(exc)[: 4 * MESSAGE_LIMIT].split())
        if len(message) > MESSAGE_LIMIT:
            message = message[:MESSAGE_LIMIT] + "…"
        print(f"error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        return _interrupted(exc)
    except Exception as exc:
        # an interrupt that a library turned into its own error (a C extension's import fails
        # with ImportError "initialization failed", its cause the KeyboardInterrupt)
        cause = _interrupt_in_chain(exc)
        if cause is None:
            raise
        return _interrupted(cause)
    finally:
        warnings.showwarning = shown
        if _in_main_thread():
            for signum, handler in handlers.items():
                if handler is not None:
                    signal.signal(signum, handler)


def _raise_interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


def _take_signals() -> None:
    """From here on SIGTERM, like SIGINT, raises KeyboardInterrupt (each command may install
    its own handlers); one received while the package loaded (:mod:`._early`) raises now."""
    received = _early.take_over()
    if _in_main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(signum) is not signal.SIG_IGN:  # nohup's stay ignored
                signal.signal(signum, _raise_interrupt)
    if received:
        raise KeyboardInterrupt(f"{received[0][0]} while loading")


def _in_main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _interrupted(exc: KeyboardInterrupt) -> int:
    """The one line of an interrupted command, and its exit status 130."""
    detail = " ".join(str(exc).split())
    print(f"error: interrupted{f' ({detail})' if detail else ''}", file=sys.stderr)
    return 130


def _interrupt_in_chain(exc: BaseException) -> KeyboardInterrupt | None:
    """The KeyboardInterrupt among ``exc``'s causes and contexts, or None."""
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, KeyboardInterrupt):
            return cur
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return None


__all__ = [
    "MESSAGE_LIMIT",
    "build_parser",
    "main",
]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
