r"""Cost of a sweep beyond its simulations, and what a second worker buys.

The sweep is ``run_sweep(robots/two_link/paper_box.toml, RUNS, ..., controllers="mnif")``
(the paper's scenario with its plant drawn over the paper's box, :mod:`constrained_control.sweep`)
on a local Dask cluster, run twice on the same draws (same seed, a fresh folder each time):
with one worker, then with two. Each sweep's **runs phase** is timed
(``SweepResult.timings["runs"]``: from the first submitted run to the last committed row; the
cluster's start, the warm-ups and the summary, figures and example runs are fixed costs, timed
apart and not counted), and the runs' own simulation time is the sum of their
``wall_time_s`` (``SimulationResult.wall_time``: the closed loop alone, from the first tick to
the last).

- **per-run overhead** = (runs phase with 1 worker − Σ simulation wall time) / Σ simulation
  wall time: what a run costs beyond its simulation — building its plant and controller from
  the URDF text and the seed, the metrics, Dask's dispatch, the result's trip back and its
  SQLite commit. Target ≤ 20 %.
- **2-worker speed-up** = runs phase with 1 worker / runs phase with 2 workers, on the same
  draws (their rows are checked equal, timings aside). Target ≥ 1.6 (on 2 free cores).

The pair (1 worker, 2 workers) is repeated ``--repeat`` times, interleaved, and each figure is
the median over the repeats. The machine must be otherwise idle for the speed-up to mean
anything: two workers need two free cores (the client is idle while they run).

The last line, for scripts::

    sweep: per-run overhead X.X %, 2-worker speed-up Y.YY

Run from anywhere: ``.venv/bin/python benchmarks/bench_sweep.py [--quick] [--runs N]
[--duration S] [--repeat K]``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

from constrained_control.sweep import run_sweep
from constrained_control.sweep.store import read_rows
from constrained_control.sweep.worker import TIMING_COLUMNS

ROBOTS = Path(__file__).resolve().parents[1] / "robots"
SPEC = ROBOTS / "two_link" / "paper_box.toml"
TARGET_OVERHEAD = 20.0  # [%]
TARGET_SPEEDUP = 1.6


def _rows(out: Path) -> dict[tuple[int, str], dict[str, object]]:
    return {
        (int(r["run"]), str(r["controller"])): {
            k: v for k, v in r.items() if k not in TIMING_COLUMNS
        }
        for r in read_rows(out)
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a few short runs (a smoke test)")
    parser.add_argument("--runs", type=int, help="draws per sweep (default 60; quick 4)")
    parser.add_argument("--duration", type=float, help="simulated s per run (default 10; quick 1)")
    parser.add_argument("--repeat", type=int, help="(1, 2)-worker pairs (default 3; quick 1)")
    args = parser.parse_args(argv)
    runs = args.runs or (4 if args.quick else 60)
    duration = args.duration or (1.0 if args.quick else 10.0)
    repeat = args.repeat or (1 if args.quick else 3)
    print(f"spec {SPEC.relative_to(ROBOTS.parent)}: {runs} draws x {duration:g} s, mnif")
    print(f"{'workers':>7s} {'runs s':>8s} {'sim s':>8s} {'sim/run s':>10s}  overhead / speed-up")
    overheads: list[float] = []
    speedups: list[float] = []
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        for k in range(repeat):
            phase: dict[int, float] = {}
            rows = {}
            for workers in (1, 2):
                out = Path(tmp) / f"r{k}w{workers}"
                res = run_sweep(
                    SPEC,
                    runs,
                    out,
                    workers=workers,
                    seed=0,
                    controllers="mnif",
                    duration=duration,
                    examples=False,
                )
                t, sim = res.timings["runs"], res.timings["sim"]
                phase[workers] = t
                rows[workers] = _rows(out)
                if workers == 1:
                    overheads.append(100.0 * (t - sim) / sim)
                    last = f"{overheads[-1]:.1f} %"
                else:
                    last = f"x {phase[1] / t:.2f}"
                print(f"{workers:7d} {t:8.2f} {sim:8.2f} {sim / runs:10.3f}  {last}")
            if rows[1] != rows[2]:
                print("error: the 1- and 2-worker sweeps gave different rows", file=sys.stderr)
                return 1
            speedups.append(phase[1] / phase[2])
    over, speed = statistics.median(overheads), statistics.median(speedups)
    print(f"same draws, same rows with 1 and 2 workers ({runs} runs)")
    print(f"targets: overhead <= {TARGET_OVERHEAD:g} %, speed-up >= {TARGET_SPEEDUP:g}")
    print(f"sweep: per-run overhead {over:.1f} %, 2-worker speed-up {speed:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
