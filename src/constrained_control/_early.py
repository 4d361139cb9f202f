"""SIGINT and SIGTERM, recorded from the first import of the package in a command-line process.

The command line promises exit code 130 and one ``error:`` line for an interrupt at any moment
(README "Command line"), but importing the package (Pinocchio, numba, scipy) takes about a
second before ``cli.py`` runs: a SIGTERM then killed the process (exit 143, nothing said). So
the package imports this module first, and in a command-line process — ``constrained-control``
or ``python -m constrained_control.cli``, and only while the two signals still have their
default handlers — it records them; :func:`take_over` hands what arrived to the CLI, which
ends as interrupted. Any other program importing the package keeps its own handlers.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from types import FrameType

#: The signals received while recording: (name, time.monotonic()).
RECEIVED: list[tuple[str, float]] = []
_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_recording = False


def cli_process() -> bool:
    """Whether this process runs the command line (the console script or ``-m ...cli``)."""
    argv = list(getattr(sys, "orig_argv", ()))
    if "-m" in argv:
        i = argv.index("-m")
        return argv[i + 1 : i + 2] == ["constrained_control.cli"]
    return bool(sys.argv) and os.path.basename(sys.argv[0]) == "constrained-control"


def _record(signum: int, frame: FrameType | None) -> None:
    RECEIVED.append((signal.Signals(signum).name, time.monotonic()))


def install() -> bool:
    """Record SIGINT and SIGTERM from now on, in a command-line process, each while its
    handler is the default; whether it does."""
    global _recording
    if _recording or threading.current_thread() is not threading.main_thread():
        return _recording
    if not cli_process():
        return False
    defaults = (signal.SIG_DFL, signal.default_int_handler)
    for s in _SIGNALS:  # an ignored one (SIGINT of a background job) stays ignored
        if signal.getsignal(s) in defaults:
            signal.signal(s, _record)
            _recording = True
    return _recording


def take_over() -> list[tuple[str, float]]:
    """Stop recording (the caller installs its own handlers next); what was received."""
    global _recording
    _recording = False
    return list(RECEIVED)


install()
