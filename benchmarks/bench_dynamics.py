r"""Cost of the reduced dynamics against the Pinocchio calls it cannot avoid.

For each scenario (the paper's two-link arm, a UR5 on a sphere, a Panda on a plane) the
script loads the spec, takes its start configuration ``q0`` on the manifold and a seeded
tangent velocity ``v = T2 ẋ2`` (:func:`constrained_control.verify.tangent_velocity` with a
seeded normal ẋ2), and times at that state:

(a) **reduced**: one ``scenario.dynamics.compute(q, v)``, i.e. every reduced term
    (Φ, J, J̇, γ, M, C, G, J1⁻¹, T2, Ṫ2, M2*, C2*, G2*, M1*, C1*, G1*);
(b) **floor**: the bare Pinocchio calls those terms need, made directly on a separate
    ``model.createData()``: ``computeJointJacobiansTimeVariation``, then for each
    constrained frame ``updateFramePlacement``, ``getFrameJacobian`` and
    ``getFrameJacobianTimeVariation`` (LOCAL_WORLD_ALIGNED), then ``crba``,
    ``computeCoriolisMatrix`` and ``computeGeneralizedGravity``.

Everything (b) does is unavoidable work for (a); what (a) costs beyond it is the Python and
numpy glue of the reduction (small-matrix products, fancy indexing, allocations, checks).

Method: ``time.perf_counter_ns`` around blocks of N calls, N chosen so that a block takes
about 50 ms; 7 blocks of (a) and 7 of (b), interleaved (a b, b a, a b ...) so that drift and
machine noise (frequency scaling, other processes) hit both alike; the garbage collector is
paused inside a block, as :mod:`timeit` does. The reported time is the median per-call time
over the blocks.

Why the ratio and not the µs: absolute times depend on the CPU, its clock, the BLAS build
and the load of the machine, and change from run to run by tens of percent. Both (a) and
(b) are measured in the same process, at the same state, interleaved, so those factors
largely cancel in ``reduced / floor``: the ratio says how much the reduction layer costs
relative to the dynamics it wraps (1.00 would be no overhead at all), and it can be compared
between machines and commits. The last line of the output is that figure, for scripts::

    reduced terms / floor: two_link X.XX, ur5 X.XX, panda X.XX

Run from anywhere: ``.venv/bin/python benchmarks/bench_dynamics.py [--quick]`` (robot specs
are found relative to this file). ``--quick`` runs 3 short blocks, for smoke tests only.
"""

from __future__ import annotations

import argparse
import functools
import gc
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from constrained_control.scenario import Scenario, load_scenario
from constrained_control.verify import tangent_velocity

ROBOTS = Path(__file__).resolve().parent.parent / "robots"

#: (label in the last line, spec file relative to ``robots/``).
SPECS: tuple[tuple[str, str], ...] = (
    ("two_link", "two_link/paper.toml"),
    ("ur5", "ur5_sphere.toml"),
    ("panda", "panda_plane.toml"),
)

SEED = 20240611
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass
class Case:
    """One scenario ready to time: the two callables at a fixed state."""

    label: str
    spec: str
    nv: int
    m: int
    reduced: Callable[[], object]
    floor: Callable[[], object]


@dataclass
class Result:
    """Median per-call times [µs] of one case."""

    case: Case
    reduced_us: float
    floor_us: float
    reduced_blocks: list[float]
    floor_blocks: list[float]

    @property
    def ratio(self) -> float:
        """reduced / floor."""
        return self.reduced_us / self.floor_us


def make_floor(scenario: Scenario, q: np.ndarray, v: np.ndarray) -> Callable[[], tuple]:
    """The bare Pinocchio calls of one ``compute(q, v)``, on a Data of their own."""
    model = scenario.robot.model
    data = model.createData()
    frame_ids = tuple(scenario.constraint.frame_ids)
    jac_tv = pin.computeJointJacobiansTimeVariation
    placement = pin.updateFramePlacement
    frame_jac = pin.getFrameJacobian
    frame_djac = pin.getFrameJacobianTimeVariation
    crba = pin.crba
    coriolis = pin.computeCoriolisMatrix
    gravity = pin.computeGeneralizedGravity
    lwa = _LWA

    def floor() -> tuple:
        jac_tv(model, data, q, v)
        frames = []
        for fid in frame_ids:
            oMf = placement(model, data, fid)
            Jf = frame_jac(model, data, fid, lwa)
            dJf = frame_djac(model, data, fid, lwa)
            frames.append((oMf, Jf, dJf))
        return frames, crba(model, data, q), coriolis(model, data, q, v), gravity(model, data, q)

    return floor


def check_floor(scenario: Scenario, q: np.ndarray, v: np.ndarray, floor: Callable) -> None:
    """Refuse to time a floor that does not compute what ``compute`` uses.

    Compares M, C, G, the frame origins and N·Jp (= J) with ``compute(q, v)``.
    """
    terms = scenario.dynamics.compute(q, v)
    ct = terms.constraint
    frames, M, C, G = floor()
    where = f"{scenario.path}: floor"
    for name, got, want in (("M", M, terms.M), ("C", C, terms.C), ("G", G, terms.G)):
        if not np.allclose(got, want, rtol=1e-12, atol=1e-12):
            raise SystemExit(f"{where} {name} differs from compute().{name}")
    row = 0
    for k, ((placement, Jf, _), c) in enumerate(
        zip(frames, scenario.constraint.constraints, strict=True)
    ):
        sl = slice(row, row + c.rows)
        if not np.allclose(placement.translation, ct.positions[k], atol=1e-12):
            raise SystemExit(f"{where} frame {c.frame} position differs from compute()")
        if not np.allclose(ct.normals[sl] @ Jf[:3], ct.J[sl], atol=1e-12):
            raise SystemExit(f"{where} frame {c.frame} Jacobian differs from compute().J")
        row += c.rows


def build_case(label: str, spec: str) -> Case:
    """Load a spec and bind (a) and (b) to its start state and a seeded tangent velocity."""
    scenario = load_scenario(ROBOTS / spec)
    dyn = scenario.dynamics
    q = np.array(scenario.q0, dtype=float)
    rng = np.random.default_rng(SEED)
    xdot2 = rng.standard_normal(dyn.n - dyn.m)
    v = np.asarray(tangent_velocity(dyn, q, xdot2), dtype=float)
    floor = make_floor(scenario, q, v)
    check_floor(scenario, q, v, floor)
    reduced = functools.partial(dyn.compute, q, v)
    return Case(label, spec, scenario.robot.nv, dyn.m, reduced, floor)


def time_block(fn: Callable[[], object], n: int) -> float:
    """Per-call time [ns] of ``n`` back-to-back calls, with the garbage collector paused."""
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        t0 = time.perf_counter_ns()
        for _ in range(n):
            fn()
        t1 = time.perf_counter_ns()
    finally:
        if gc_was_enabled:
            gc.enable()
    return (t1 - t0) / n


def calibrate(fn: Callable[[], object], block_ns: float) -> int:
    """Number of calls that makes one block last about ``block_ns``."""
    n = 1
    while True:
        elapsed = time_block(fn, n) * n
        if elapsed >= 0.2 * block_ns or n >= 1 << 24:
            break
        n *= 2
    return max(1, round(n * block_ns / max(elapsed, 1.0)))


def measure_pair(
    code: Callable[[], object], floor: Callable[[], object], blocks: int, block_ms: float
) -> tuple[float, float, list[float], list[float]]:
    """Median per-call µs of ``code`` and ``floor`` over interleaved blocks, and the blocks.

    Shared with ``bench_control.py``: the same method for both benchmarks.
    """
    block_ns = block_ms * 1e6
    for _ in range(3):  # warm caches and allocator
        code()
        floor()
    n_code = calibrate(code, block_ns)
    n_floor = calibrate(floor, block_ns)
    cod: list[float] = []
    flo: list[float] = []
    for i in range(blocks):
        if i % 2 == 0:
            cod.append(time_block(code, n_code))
            flo.append(time_block(floor, n_floor))
        else:
            flo.append(time_block(floor, n_floor))
            cod.append(time_block(code, n_code))
    return (
        statistics.median(cod) / 1e3,
        statistics.median(flo) / 1e3,
        [t / 1e3 for t in cod],
        [t / 1e3 for t in flo],
    )


def measure(case: Case, blocks: int, block_ms: float) -> Result:
    """Median per-call times of (a) and (b) over interleaved blocks."""
    return Result(case, *measure_pair(case.reduced, case.floor, blocks, block_ms))


def spread(values: list[float]) -> str:
    """Relative half-range of the blocks, as a noise indicator."""
    med = statistics.median(values)
    return f"±{50.0 * (max(values) - min(values)) / med:.0f}%"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick", action="store_true", help="3 short blocks (smoke test; numbers are noisy)"
    )
    parser.add_argument("--blocks", type=int, default=None, help="blocks per measurement (7)")
    parser.add_argument("--block-ms", type=float, default=None, help="target block length (50)")
    args = parser.parse_args(argv)
    blocks = args.blocks or (3 if args.quick else 7)
    block_ms = args.block_ms or (2.0 if args.quick else 50.0)

    print(
        f"pinocchio {pin.__version__}, numpy {np.__version__}, python {sys.version.split()[0]}; "
        f"{blocks} interleaved blocks of ~{block_ms:g} ms, median per call"
    )
    results = [measure(build_case(label, spec), blocks, block_ms) for label, spec in SPECS]

    header = (
        f"{'spec':<22} {'nv':>3} {'m':>3} {'reduced µs':>11} {'(spread)':>9} "
        f"{'floor µs':>9} {'(spread)':>9} {'ratio':>6}"
    )
    print(header)
    print("-" * len(header))
    for r in results:
        print(
            f"{r.case.spec:<22} {r.case.nv:>3} {r.case.m:>3} {r.reduced_us:>11.1f} "
            f"{spread(r.reduced_blocks):>9} {r.floor_us:>9.1f} {spread(r.floor_blocks):>9} "
            f"{r.ratio:>6.2f}"
        )
    print("reduced terms / floor: " + ", ".join(f"{r.case.label} {r.ratio:.2f}" for r in results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
