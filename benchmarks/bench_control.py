r"""Cost of one controller step against the Pinocchio calls it cannot avoid, and loop speed.

For each scenario (the paper's two-link arm, a UR5 on a sphere, a Panda on a plane) the
script loads the experiment (:func:`constrained_control.experiment.load_experiment`), resets
its controller at ``q0`` and fixes a state on the manifold near the reference at
t = 0.7 s: x2 = x2d(t) + δ (q1 = Ω(x2) by ``dynamics.solve_omega``), v = T2 (ẋ2d(t) + δ̇)
(:func:`constrained_control.verify.tangent_velocity`), λ = λd(t), with δ, δ̇ seeded
normal draws of 1e-3 (the size of the tracking errors of the closed-loop runs). At that
state it times:

(a) **step**: one ``controller.step(t, q, v, λ)`` (the whole control law: reduced terms,
    motion law (36), robust term and online ρ bound, force loop and feed-forward (20));
(b) **floor**: the bare Pinocchio calls that step needs, with the arguments it uses, on a
    separate ``model.createData()`` of the nominal model:

    - reduced terms: ``computeJointJacobiansTimeVariation(q, v)``; per constrained frame
      ``updateFramePlacement``, ``getFrameJacobian`` and ``getFrameJacobianTimeVariation``
      (LOCAL_WORLD_ALIGNED); ``crba(q)``, ``computeCoriolisMatrix(q, v)``,
      ``computeGeneralizedGravity(q)``;
    - force feed-forward: ``forwardKinematics(q, v_d, 0)`` and per frame
      ``getFrameClassicalAcceleration``, ``getFrameVelocity`` (γ at v_d = T2 ẋ2d; the frame
      placement at q is the one already taken); ``rnea(q, v_d, a_d)``; for G1*(x2d) the
      converged Newton check ``forwardKinematics(q_d)`` + ``updateFramePlacement`` per frame
      and ``computeGeneralizedGravity(q_d)``, q_d = Ω(x2d);
    - with an online ρ bound (``controller.rho_bound``: UR5 and Panda)
      ``computeJointTorqueRegressor(q, v, q̈_cmd)``.

Before timing, the floor's M, C, G are checked against ``dynamics.compute(q, v)``, its
feed-forward against the step's force-coordinate torque, and its regressor against the
step's ρ, so that the floor computes what the step uses.

Then, in the same process, the closed loop of the paper's scenario is run
(``load_experiment(robots/two_link/paper.toml, duration=10).run()``) and its speed reported as
simulated seconds per wall-clock second, and the same for ``ur5_sphere`` (2 s); ``--quick``
runs 0.5 s of each.

Timing method (shared with ``bench_dynamics.py``, whose helpers it imports):
``time.perf_counter_ns`` around blocks of N calls (N chosen so that a block lasts about
50 ms), 7 blocks of (a) and 7 of (b) interleaved, the garbage collector paused inside a
block, the median per-call time over the blocks. The step mutates the force loop's integral,
but with λ = λd it adds zero to it, so every timed step does the same work.

The ratio step / floor is the figure to compare between machines and commits (1.00 would
be a controller whose Python glue costs nothing); the last two lines, for scripts::

    paper scenario: X.X simulated s per wall s
    controller step / floor: two_link X.XX, ur5 X.XX, panda X.XX

Targets (printed next to the measurements, not enforced): step / floor ≤ 2 and the paper's
scenario ≥ 25 simulated s per wall s.

Run from anywhere: ``.venv/bin/python benchmarks/bench_control.py [--quick]``.
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import math
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import numpy as np
import pinocchio as pin

from constrained_control.control.controller import ChatteringWarning
from constrained_control.experiment import Experiment, load_experiment
from constrained_control.simulation.simulate import SimulationResult
from constrained_control.verify import tangent_velocity


def _load_sibling(name: str) -> ModuleType:
    """Import ``benchmarks/<name>.py`` (this folder is not a package)."""
    path = Path(__file__).resolve().parent / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


_bd = _load_sibling("bench_dynamics")
ROBOTS: Path = _bd.ROBOTS
SPECS: tuple[tuple[str, str], ...] = _bd.SPECS
SEED: int = _bd.SEED
time_block = _bd.time_block
calibrate = _bd.calibrate
spread = _bd.spread

T_STEP = 0.7  # [s], the time of the timed step
OFFSET = 1e-3  # scale of the seeded x2 − x2d [rad] and ẋ2 − ẋ2d [rad/s]
TARGET_RATIO = 2.0
TARGET_SIM_SPEED = 25.0
PAPER = "two_link/paper.toml"
UR5 = "ur5_sphere.toml"
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass
class Case:
    """One scenario ready to time: the two callables at a fixed state."""

    label: str
    spec: str
    nv: int
    m: int
    bound: bool
    step: Callable[[], object]
    floor: Callable[[], object]


@dataclass
class Result:
    """Median per-call times [µs] of one case."""

    case: Case
    step_us: float
    floor_us: float
    step_blocks: list[float]
    floor_blocks: list[float]

    @property
    def ratio(self) -> float:
        """step / floor."""
        return self.step_us / self.floor_us


@dataclass
class State:
    """The fixed state of the timed step and the arguments the step derives from it."""

    t: float
    q: np.ndarray
    v: np.ndarray
    lam: np.ndarray
    v_d: np.ndarray  # T2 ẋ2d
    a_d: np.ndarray  # T2 ẍ2d + Ṫ2(v_d) ẋ2d
    q_d: np.ndarray  # Ω(x2d)
    qdd_cmd: np.ndarray  # T2 a_cmd + Ṫ2 ẋ2 (the regressor's acceleration)


def fixed_state(exp: Experiment) -> State:
    """(q, v, λ) near the reference at ``T_STEP`` and what the step computes from them."""
    dyn = exp.scenario.dynamics
    part = dyn.ensure_partition(exp.scenario.q0)
    p, f = part.p_idx, part.f_idx
    t = T_STEP
    x2d, xd2d, xdd2d = exp.reference.motion.sample(t)
    rng = np.random.default_rng(SEED)
    q = np.array(exp.scenario.q0, dtype=float)
    q[p] = x2d + OFFSET * rng.standard_normal(p.size)
    rep = dyn.solve_omega(q)
    if not rep.converged:
        raise SystemExit(f"{exp.scenario.path}: no Ω(x2) near x2d({t}) (|Φ| = {rep.residual:.3g})")
    q = rep.q
    v = np.asarray(tangent_velocity(dyn, q, xd2d + OFFSET * rng.standard_normal(p.size)), float)
    lam = np.array(exp.reference.force.sample(t), dtype=float)

    terms = dyn.compute(q, v)
    v_d = terms.T2 @ xd2d
    gamma_d = dyn.constraint.compute_drift(q, v_d)
    a_d = terms.T2 @ xdd2d
    a_d[f] -= terms.J1inv @ gamma_d
    qd = q.copy()
    qd[p] = x2d
    rep_d = dyn.solve_omega(qd)
    if not rep_d.converged:
        raise SystemExit(f"{exp.scenario.path}: no Ω(x2d({t})) (|Φ| = {rep_d.residual:.3g})")
    gains = exp.controller.gains
    a_cmd = xdd2d - (gains.T12 / gains.alpha) @ (v[p] - xd2d)
    qdd_cmd = terms.T2 @ a_cmd + terms.dT2 @ terms.xdot2
    return State(t, q, v, lam, v_d, a_d, rep_d.q, qdd_cmd)


def make_floor(exp: Experiment, s: State) -> Callable[[], tuple]:
    """The bare Pinocchio calls of one ``controller.step``, on a Data of their own."""
    model = exp.scenario.robot.model
    data = model.createData()
    frame_ids = tuple(exp.scenario.constraint.frame_ids)
    bound = exp.controller.rho_bound is not None
    q, v, v_d, a_d, q_d, qdd_cmd = s.q, s.v, s.v_d, s.a_d, s.q_d, s.qdd_cmd
    zero = np.zeros(model.nv)
    jac_tv = pin.computeJointJacobiansTimeVariation
    placement = pin.updateFramePlacement
    frame_jac = pin.getFrameJacobian
    frame_djac = pin.getFrameJacobianTimeVariation
    crba = pin.crba
    coriolis = pin.computeCoriolisMatrix
    gravity = pin.computeGeneralizedGravity
    fk = pin.forwardKinematics
    frame_acc = pin.getFrameClassicalAcceleration
    frame_vel = pin.getFrameVelocity
    rnea = pin.rnea
    regressor = pin.computeJointTorqueRegressor
    lwa = _LWA

    def floor() -> tuple:
        # reduced terms at (q, v)
        jac_tv(model, data, q, v)
        frames = []
        for fid in frame_ids:
            oMf = placement(model, data, fid)
            Jf = frame_jac(model, data, fid, lwa)
            dJf = frame_djac(model, data, fid, lwa)
            frames.append((oMf, Jf, dJf))
        M = crba(model, data, q)
        C = coriolis(model, data, q, v)
        G = gravity(model, data, q)
        # force feed-forward: γ(q, v_d), RNEA, G(Ω(x2d)) after the converged Newton check
        fk(model, data, q, v_d, zero)
        drift = []
        for fid in frame_ids:
            a0 = frame_acc(model, data, fid, lwa)
            pdot = frame_vel(model, data, fid, lwa)
            drift.append((a0, pdot))
        tau_d = rnea(model, data, q, v_d, a_d)
        fk(model, data, q_d)
        for fid in frame_ids:
            placement(model, data, fid)
        G_d = gravity(model, data, q_d)
        Y = regressor(model, data, q, v, qdd_cmd) if bound else None
        return frames, M, C, G, drift, tau_d, G_d, Y

    return floor


def check_floor(exp: Experiment, s: State, floor: Callable[[], tuple]) -> None:
    """Refuse to time a floor that does not compute what the step uses.

    M, C, G and J against ``dynamics.compute(q, v)``; the feed-forward (RNEA at v_d, a_d and
    G at q_d) against the step's torque on the force coordinates; the regressor against the
    step's ρ. Pinocchio returns copies, so every output of one floor call can be compared.
    """
    dyn = exp.scenario.dynamics
    ctrl = exp.controller
    where = f"{exp.scenario.path}: floor"
    terms = dyn.compute(s.q, s.v)
    frames, M, C, G, _, tau_d, G_d, Y = floor()
    for name, got, want in (("M", M, terms.M), ("C", C, terms.C), ("G", G, terms.G)):
        if not np.allclose(got, want, rtol=1e-12, atol=1e-12):
            raise SystemExit(f"{where} {name} differs from dynamics.compute().{name}")
    ct = terms.constraint
    row = 0
    constraints = exp.scenario.constraint.constraints
    for k, ((oMf, Jf, _), c) in enumerate(zip(frames, constraints, strict=True)):
        sl = slice(row, row + c.rows)
        if not np.allclose(oMf.translation, ct.positions[k], atol=1e-12):
            raise SystemExit(f"{where} frame {c.frame} position differs from compute()")
        if not np.allclose(ct.normals[sl] @ Jf[:3], ct.J[sl], atol=1e-12):
            raise SystemExit(f"{where} frame {c.frame} Jacobian differs from compute().J")
        row += c.rows

    ctrl.reset(exp.scenario.q0)  # force integral 0, and λ = λd keeps it 0
    out = ctrl.step(s.t, s.q, s.v, s.lam)
    f = terms.partition.f_idx
    # (20) with ∫λ̃ = 0: u1* = −J1ᵀ λd + [RNEA(q, v_d, a_d) − G(q) + G(q_d)]_q1 = τ[q1]
    u1 = -(terms.J1.T @ s.lam) + (tau_d - G + G_d).take(f)
    scale = 1.0 + float(np.max(np.abs(u1)))
    if not np.allclose(out.tau.take(f), u1, rtol=0.0, atol=1e-8 * scale):
        raise SystemExit(
            f"{where} feed-forward (RNEA at v_d, a_d; G at Ω(x2d)) differs from the step's "
            f"tau[q1]: {out.tau.take(f)} vs {u1}"
        )
    if ctrl.rho_bound is not None:
        b = ctrl.rho_bound
        T2 = terms.T2
        per = np.abs(T2.T @ Y) @ b.theta_bound
        lumped = math.sqrt(float(per @ per))
        norm_t2 = math.sqrt(float(np.vdot(T2, T2)))
        rho = b.margin * b.alpha * (lumped + norm_t2 * b.disturbance_bound)
        if not math.isclose(rho, out.rho, rel_tol=1e-9):
            raise SystemExit(f"{where} regressor gives rho = {rho:.6g}, the step {out.rho:.6g}")


def build_case(label: str, spec: str) -> Case:
    """Load an experiment, fix the state and bind (a) and (b) to it."""
    exp = load_experiment(ROBOTS / spec)
    ctrl = exp.controller
    ctrl.reset(exp.scenario.q0)
    s = fixed_state(exp)
    floor = make_floor(exp, s)
    check_floor(exp, s, floor)
    ctrl.reset(exp.scenario.q0)
    step = functools.partial(ctrl.step, s.t, s.q, s.v, s.lam)
    bound = getattr(ctrl, "rho_bound", None) is not None
    dyn = exp.scenario.dynamics
    return Case(label, spec, exp.scenario.robot.nv, dyn.m, bound, step, floor)


def measure(case: Case, blocks: int, block_ms: float) -> Result:
    """Median per-call times of (a) and (b) over interleaved blocks (bench_dynamics' method)."""
    return Result(case, *_bd.measure_pair(case.step, case.floor, blocks, block_ms))


def run_scenario(spec: str, duration: float) -> SimulationResult:
    """The closed loop of a spec over ``duration`` seconds (its wall time excludes loading)."""
    return load_experiment(ROBOTS / spec, duration=duration).run()


def sim_speed(res: SimulationResult) -> float:
    """Simulated seconds per wall-clock second."""
    return res.sim_time / res.wall_time


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick",
        action="store_true",
        help="3 short blocks and 0.5 s runs (smoke test; numbers are noisy)",
    )
    parser.add_argument("--blocks", type=int, default=None, help="blocks per measurement (7)")
    parser.add_argument("--block-ms", type=float, default=None, help="target block length (50)")
    args = parser.parse_args(argv)
    blocks = args.blocks or (3 if args.quick else 7)
    block_ms = args.block_ms or (2.0 if args.quick else 50.0)
    paper_s, ur5_s = (0.5, 0.5) if args.quick else (10.0, 2.0)
    warnings.filterwarnings("ignore", category=ChatteringWarning)

    print(
        f"pinocchio {pin.__version__}, numpy {np.__version__}, python {sys.version.split()[0]}; "
        f"{blocks} interleaved blocks of ~{block_ms:g} ms, median per call; "
        f"step at t = {T_STEP} s, x2 - x2d ~ {OFFSET:g} (seed {SEED})"
    )
    results = [measure(build_case(label, spec), blocks, block_ms) for label, spec in SPECS]

    header = (
        f"{'spec':<22} {'nv':>3} {'m':>3} {'rho':>6} {'step µs':>8} {'(spread)':>9} "
        f"{'floor µs':>9} {'(spread)':>9} {'ratio':>6}  target"
    )
    print(header)
    print("-" * len(header))
    for r in results:
        print(
            f"{r.case.spec:<22} {r.case.nv:>3} {r.case.m:>3} "
            f"{'bound' if r.case.bound else 'fixed':>6} {r.step_us:>8.1f} "
            f"{spread(r.step_blocks):>9} {r.floor_us:>9.1f} {spread(r.floor_blocks):>9} "
            f"{r.ratio:>6.2f}  <= {TARGET_RATIO:g}"
        )

    runs = [(PAPER, paper_s, run_scenario(PAPER, paper_s)), (UR5, ur5_s, run_scenario(UR5, ur5_s))]
    for spec, duration, res in runs:
        ticks = res.log["t"].size
        print(
            f"closed loop {spec} ({duration:g} s): status {res.status}, {ticks} ticks in "
            f"{res.wall_time:.2f} s wall ({1e6 * res.wall_time / max(ticks, 1):.0f} µs per tick), "
            f"{sim_speed(res):.1f} simulated s per wall s (target >= {TARGET_SIM_SPEED:g})"
        )
    print(f"paper scenario: {sim_speed(runs[0][2]):.1f} simulated s per wall s")
    print("controller step / floor: " + ", ".join(f"{r.case.label} {r.ratio:.2f}" for r in results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
