"""Smoke tests of benchmarks/bench_dynamics.py, bench_control.py and bench_sweep.py: they
run and print their summary lines.

No timing is asserted: machines are noisy.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_dynamics.py"
LAST_LINE = re.compile(
    r"^reduced terms / floor: two_link \d+\.\d\d, ur5 \d+\.\d\d, panda \d+\.\d\d$"
)
BENCH_CONTROL = BENCH.with_name("bench_control.py")
CONTROL_LAST_LINE = re.compile(
    r"^controller step / floor: two_link \d+\.\d\d, ur5 \d+\.\d\d, panda \d+\.\d\d$"
)
CONTROL_SIM_LINE = re.compile(r"^paper scenario: \d+(\.\d+)? simulated s per wall s$")


def run_quick(script: Path, cwd: Path) -> list[str]:
    """Run a benchmark with --quick from an unrelated folder (it must find robots/ from its
    own location); return its output lines."""
    proc = subprocess.run(
        [sys.executable, str(script), "--quick"],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    lines = proc.stdout.strip().splitlines()
    assert len(lines) >= 2, f"too little output:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    return lines


def test_bench_dynamics_quick(tmp_path: Path) -> None:
    lines = run_quick(BENCH, tmp_path)
    assert LAST_LINE.match(lines[-1]), f"unexpected last line: {lines[-1]!r}"


def test_bench_control_quick(tmp_path: Path) -> None:
    lines = run_quick(BENCH_CONTROL, tmp_path)
    assert CONTROL_LAST_LINE.match(lines[-1]), f"unexpected last line: {lines[-1]!r}"
    assert CONTROL_SIM_LINE.match(lines[-2]), f"unexpected second-to-last line: {lines[-2]!r}"


BENCH_SWEEP = BENCH.with_name("bench_sweep.py")
SWEEP_LAST_LINE = re.compile(r"^sweep: per-run overhead -?\d+\.\d %, 2-worker speed-up \d+\.\d\d$")


def test_bench_sweep_quick(tmp_path: Path) -> None:
    lines = run_quick(BENCH_SWEEP, tmp_path)
    assert SWEEP_LAST_LINE.match(lines[-1]), f"unexpected last line: {lines[-1]!r}"
    assert lines[-3].startswith("same draws, same rows with 1 and 2 workers"), lines
