"""Smoke tests of the benchmarks (bench_dynamics, bench_control, bench_plant, bench_sweep):
they run and print their summary lines.

No timing is asserted: machines are noisy.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np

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


BENCH_PLANT = BENCH.with_name("bench_plant.py")
PLANT_LAST_LINE = re.compile(r"^plant period / mujoco rk4: ur5 \d+\.\d\d, panda \d+\.\d\d$")


def test_bench_plant_quick(tmp_path: Path) -> None:
    """MuJoCo is in the dev extras (through ``bench``): this runs wherever the tests run."""
    lines = run_quick(BENCH_PLANT, tmp_path)
    assert PLANT_LAST_LINE.match(lines[-1]), f"unexpected last line: {lines[-1]!r}"
    # Both arms report the violation each simulator holds: the plant's hard constraint stays
    # on the manifold; MuJoCo's soft equality holds its gap finite.
    rows = [ln.split() for ln in lines if ln.startswith(("ur5 ", "panda "))]
    assert len(rows) == 2, lines
    for cols in rows:
        plant_phi, mujoco_gap = float(cols[-4]), float(cols[-3])  # before "<= target"
        assert plant_phi < 1e-8 and np.isfinite(mujoco_gap), cols


BENCH_SWEEP = BENCH.with_name("bench_sweep.py")
SWEEP_LAST_LINE = re.compile(r"^sweep: per-run overhead -?\d+\.\d %, 2-worker speed-up \d+\.\d\d$")


def test_bench_sweep_quick(tmp_path: Path) -> None:
    lines = run_quick(BENCH_SWEEP, tmp_path)
    assert SWEEP_LAST_LINE.match(lines[-1]), f"unexpected last line: {lines[-1]!r}"
    assert lines[-3].startswith("same draws, same rows with 1 and 2 workers"), lines
