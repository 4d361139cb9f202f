"""The ``constrained-control`` command line.

Every :class:`~constrained_control.errors.ConstrainedControlError` becomes one line on
stderr (``error: ...``) and exit code 2, without a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from . import __version__
from .errors import (
    ConstrainedControlError,
    RunFailed,
)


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


def _cmd_simulate(args: argparse.Namespace) -> int:
    import warnings

    from .control.controller import ChatteringWarning
    from .experiment import default_out_dir, load_experiment
    from .outputs import write_run

    exp = load_experiment(
        args.spec, controller=args.controller, duration=args.duration, seed=args.seed
    )
    out_dir = Path(args.out) if args.out else default_out_dir(args.spec)
    robot = exp.scenario.robot
    part = exp.scenario.dynamics.partition
    assert part is not None
    print(
        f"simulating {args.spec}: {robot.name}, controller {exp.description['controller']}, "
        f"{exp.settings.duration:g} s at {exp.settings.rate:g} Hz -> {out_dir}",
        file=sys.stderr,
    )
    from .viz.server import handle_termination

    handle_termination()  # SIGTERM ends a run like Ctrl-C: what was computed is written
    server = None
    on_tick = None
    scene = exp.scene()
    if args.live:
        from .viz.live import LiveView
        from .viz.server import LoopbackServer

        if not args.speed > 0:
            raise ConstrainedControlError(f"--speed must be > 0 (got {args.speed}); try 1 or 2")
        server = LoopbackServer()
        print(f"live viewer: {server.web_url}", file=sys.stderr, flush=True)
        try:
            vis = server.visualizer()
            scene.draw(vis)
            on_tick = LiveView(scene, vis, speed=args.speed)
        except BaseException:
            server.close()
            raise
    try:
        bar = _progress_bar(exp.settings.steps, enabled=not (args.quiet or args.live))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ChatteringWarning)
            result = exp.run(progress=bar, on_tick=on_tick)
        bar(None, None)
        for w in caught:
            if issubclass(w.category, ChatteringWarning):
                print(f"warning: {w.message}", file=sys.stderr)
        metrics = write_run(
            out_dir,
            result,
            joint_names=robot.joint_names,
            position_names=part.position_names,
            plant_urdf=exp.plant_urdf,
            description=exp.description,
            title=exp.scenario.spec.name if exp.scenario.spec and exp.scenario.spec.name else "",
            row_labels=exp.scenario.constraint.row_labels,
        )
        from .viz.replay import write_replay_html

        write_replay_html(out_dir / "replay.html", scene, result.log)
    finally:
        if server is not None:
            server.close()
    print(_metrics_table(metrics))
    print(f"wrote {out_dir}/: metrics.json, log.npz, plant.urdf, replay.html, fig*.png")
    if not result.ok:
        code = 130 if result.status == "interrupted" else 2
        if code == 130:
            print(f"error: {result.reason}; results so far are in {out_dir}/", file=sys.stderr)
            return code
        raise RunFailed(
            f"run {result.status}: {result.reason} (everything up to then is in {out_dir}/)"
        )
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    import json
    import time

    import numpy as np

    from .experiment import load_experiment
    from .viz.replay import build_animation
    from .viz.server import LoopbackServer, handle_termination

    run = Path(args.dir)
    try:
        metrics = json.loads((run / "metrics.json").read_text())
        log = dict(np.load(run / "log.npz"))
    except (OSError, ValueError) as exc:
        raise RunFailed(
            f"{run}: not a finished run ({exc}); give a folder written by 'simulate'"
        ) from exc
    spec = metrics.get("run", {}).get("spec")
    if not spec or not Path(spec).is_file():
        raise RunFailed(f"{run}: its spec {spec!r} is gone; it is needed to draw the scene")
    exp = load_experiment(spec, duration=float(log["t"][-1]) if log["t"].size else None)
    scene = exp.scene()
    handle_termination()
    with LoopbackServer() as server:
        print(f"replay viewer: {server.web_url}", file=sys.stderr, flush=True)
        vis = server.visualizer()
        scene.draw(vis)
        vis.set_animation(build_animation(scene, vis, log), play=True, repetitions=1)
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
        ("constraint_violation_max", "m"),
        ("torque_total_variation_sum", "N m"),
        ("chattering_time", "s"),
        ("sim_time_s", "s"),
        ("wall_time_s", "s"),
        ("realtime_factor", "x"),
    ]
    lines = []
    for key, unit in keys:
        val = m.get(key)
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


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for documentation and tests)."""
    parser = argparse.ArgumentParser(
        prog="constrained-control",
        description="Constrained robot manipulators: reduced dynamics and force-motion control.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("inspect", help="print the robot, constraint, partition and checks at q0")
    p.add_argument("spec", help="scenario spec (.toml)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=_cmd_inspect)
    p = sub.add_parser(
        "simulate", help="run the controller against the truth plant and write the results"
    )
    p.add_argument("spec", help="scenario spec (.toml)")
    p.add_argument("--out", help="output folder (default runs/<spec name>)")
    p.add_argument(
        "--controller",
        choices=["mnif", "optimal", "computed_torque"],
        help="override [controller] kind",
    )
    p.add_argument("--duration", type=float, help="override [simulation] duration [s]")
    p.add_argument("--seed", type=int, help="override the plant and noise seeds")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--live", action="store_true", help="render the run live in meshcat (127.0.0.1 only)"
    )
    p.add_argument(
        "--speed", type=float, default=1.0, help="live: simulated seconds per wall second"
    )
    p.set_defaults(func=_cmd_simulate)
    p = sub.add_parser("replay", help="open a finished run in the live meshcat viewer")
    p.add_argument("dir", help="a folder written by simulate")
    p.add_argument(
        "--seconds", type=float, help="serve this long, then exit (default: until Ctrl-C)"
    )
    p.set_defaults(func=_cmd_replay)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; return the exit code (0 ok, 2 bad input)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ConstrainedControlError as exc:
        message = " ".join(str(exc).split())  # one line, whatever the message holds
        print(f"error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
