"""Smoke test of benchmarks/bench_dynamics.py: it runs and prints its summary line.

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


def test_bench_dynamics_quick(tmp_path: Path) -> None:
    # Run from an unrelated folder: the script must find robots/ from its own location.
    proc = subprocess.run(
        [sys.executable, str(BENCH), "--quick"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    lines = proc.stdout.strip().splitlines()
    assert lines, f"no output; stderr:\n{proc.stderr}"
    assert LAST_LINE.match(lines[-1]), f"unexpected last line: {lines[-1]!r}"
