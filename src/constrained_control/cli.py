"""The ``constrained-control`` command line.

Every :class:`~constrained_control.errors.ConstrainedControlError` becomes one line on
stderr (``error: ...``) and exit code 2, without a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from . import __version__
from .errors import ConstrainedControlError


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
