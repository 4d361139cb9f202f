"""The numba fast path gives the reference's results: step, plant, closed loop, errors."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from constrained_control.control.controller import ChatteringWarning, MnifController
from constrained_control.control.fast import FastMnifController
from constrained_control.errors import SingularPartition
from constrained_control.experiment import Experiment, load_experiment
from constrained_control.reduced import ReducedDynamics
from constrained_control.simulation.fast_plant import FastTruthPlant
from constrained_control.simulation.plant import TruthPlant
from constrained_control.simulation.simulate import SimulationResult, simulate
from constrained_control.verify import tangent_velocity

from conftest import ROBOTS

SPECS = [
    "two_link/paper.toml",
    "two_link/paper_constant_layer.toml",
    "ur5_sphere.toml",
    "panda_plane.toml",
    "ur5_line.toml",
]
TOL = 1e-10


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = max(float(np.max(np.abs(a))) if a.size else 0.0, 1e-300)
    return float(np.max(np.abs(a - b))) / scale if a.size else 0.0


def _reference_controller(exp: Experiment) -> MnifController:
    ctrl = exp.controller
    assert type(ctrl) is MnifController
    return ctrl


def _fast_controller(exp: Experiment) -> FastMnifController:
    ref = _reference_controller(exp)
    return FastMnifController(
        ref.dynamics,
        ref.reference,
        ref.gains,
        ref.force_gain,
        ref.robust,
        ref.rate,
        ref.rho_bound,
        name=ref.name,
    )


def _fast_plant(plant: TruthPlant) -> FastTruthPlant:
    return FastTruthPlant(plant.robot, plant.constraints, plant.disturbance, plant.baumgarte)


@pytest.fixture(scope="module", params=SPECS)
def experiment(request: pytest.FixtureRequest) -> Experiment:
    return load_experiment(ROBOTS / request.param, duration=2.0, fast=False)


def _states(exp: Experiment, count: int = 20, seed: int = 7):
    dyn = exp.scenario.dynamics
    part = dyn.ensure_partition(exp.scenario.q0)
    p = part.p_idx
    rng = np.random.default_rng(seed)
    for _ in range(count):
        t = float(rng.uniform(0.0, 2.0))
        x2d, xd2d, _ = exp.reference.motion.sample(t)
        q = np.array(exp.scenario.q0, dtype=float)
        q[p] = x2d + 1e-2 * rng.standard_normal(p.size)
        rep = dyn.solve_omega(q)
        assert rep.converged
        q = rep.q
        v = np.asarray(
            tangent_velocity(dyn, q, xd2d + 0.1 * rng.standard_normal(p.size)), dtype=float
        )
        lam = np.asarray(exp.reference.force.sample(t), float) + rng.standard_normal(dyn.m)
        yield t, q, v, lam


def test_controller_step_matches_reference(experiment: Experiment) -> None:
    ref = _reference_controller(experiment)
    fast = _fast_controller(experiment)
    q0 = experiment.scenario.q0
    ref.reset(q0)
    fast.reset(q0)
    for attr in ("dynamics", "gains", "robust", "rho_bound", "dt", "name"):
        assert getattr(fast, attr) is getattr(ref, attr) or getattr(fast, attr) == getattr(
            ref, attr
        )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ChatteringWarning)
        for t, q, v, lam in _states(experiment):  # consecutive: the force integral accumulates
            a = ref.step(t, q, v, lam)
            b = fast.step(t, q, v, lam)
            assert _rel(a.tau, b.tau) <= TOL
            assert _rel(a.x2d, b.x2d) <= TOL
            assert _rel(a.lam_d, b.lam_d) <= TOL
            assert math.isclose(a.V, b.V, rel_tol=TOL, abs_tol=1e-300)
            assert math.isclose(a.rho, b.rho, rel_tol=TOL, abs_tol=1e-300)
            assert (math.isnan(a.width) and math.isnan(b.width)) or math.isclose(
                a.width, b.width, rel_tol=TOL
            )
            assert isinstance(b.V, float) and isinstance(b.rho, float)
            assert _rel(ref.force.integral, fast.force.integral) <= TOL
        # many more steps along one state: the integral keeps growing identically
        for k in range(200):
            a = ref.step(0.001 * k, q, v, lam)
            b = fast.step(0.001 * k, q, v, lam)
            assert _rel(a.tau, b.tau) <= TOL
    assert ref.chattering_time == fast.chattering_time


def test_plant_matches_reference(experiment: Experiment) -> None:
    ref = experiment.plant
    fast = _fast_plant(ref)
    assert fast.m == ref.m and fast.robot is ref.robot
    rng = np.random.default_rng(3)
    n = ref.robot.nv
    for _ in range(20):
        q = experiment.scenario.q0 + 0.05 * rng.standard_normal(n)
        v = rng.standard_normal(n)
        tau = 5.0 * rng.standard_normal(n)
        t = float(rng.uniform(0.0, 2.0))
        a = ref.evaluate(t, q, v, tau)
        b = fast.evaluate(t, q, v, tau)
        assert _rel(a.qdd, b.qdd) <= TOL
        assert _rel(a.lam, b.lam) <= TOL
        assert np.max(np.abs(a.phi - b.phi)) <= TOL * (1.0 + np.max(np.abs(a.phi)))
        assert math.isclose(a.tangency, b.tangency, rel_tol=TOL, abs_tol=1e-14)
        # the same objects again (the cached constraint terms), another torque
        tau2 = tau + 1.0
        a2 = ref.evaluate(t, q, v, tau2)
        b2 = fast.evaluate(t, q, v, tau2)
        assert b2.phi is b.phi
        assert _rel(a2.qdd, b2.qdd) <= TOL
        assert _rel(a2.lam, b2.lam) <= TOL
    qp, vp = fast.project(q, v)
    qr, vr = ref.project(q, v)
    assert _rel(qr, qp) <= TOL and _rel(vr, vp) <= TOL


def _run(exp: Experiment, fast: bool, duration: float) -> tuple[SimulationResult, list]:
    ctrl: MnifController = _fast_controller(exp) if fast else _reference_controller(exp)
    plant = _fast_plant(exp.plant) if fast else exp.plant
    settings = exp.settings
    settings = type(settings)(**{**settings.__dict__, "duration": duration})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = simulate(plant, ctrl, exp.scenario.q0, None, settings, exp.noise)
    return res, [w for w in caught if issubclass(w.category, ChatteringWarning)]


# The chattering runs (paper.toml after t ≈ 0.5 s, ur5_line.toml from t = 0) are chaotic: a
# discontinuous robust term sampled below its stability limit amplifies rounding (the reference
# itself moves by ~20 N m after a 1e-14 change of q0 on ur5_line), so they are compared over the
# stretch where rounding has not been amplified yet.
LOOPS = [
    ("two_link/paper_constant_layer.toml", 2.0),
    ("ur5_sphere.toml", 2.0),
    ("panda_plane.toml", 2.0),
    ("two_link/paper.toml", 1.0),
]


@pytest.mark.parametrize(("spec", "duration"), LOOPS)
def test_closed_loop_matches_reference(spec: str, duration: float) -> None:
    exp = load_experiment(ROBOTS / spec, duration=duration, fast=False)
    a, wa = _run(exp, False, duration)
    b, wb = _run(exp, True, duration)
    assert a.status == b.status == "ok"
    assert a.log.keys() == b.log.keys()
    for key in a.log:
        assert a.log[key].shape == b.log[key].shape
        if a.log[key].size:
            err = np.max(np.abs(a.log[key] - b.log[key])) / (1.0 + np.max(np.abs(a.log[key])))
            assert err <= 1e-8, key
    assert a.chattering_time == b.chattering_time
    assert len(wa) == len(wb)
    assert a.extra == b.extra


def test_chattering_warning_as_reference() -> None:
    exp = load_experiment(ROBOTS / "two_link/paper.toml", duration=0.6, fast=False)
    a, wa = _run(exp, False, 0.6)
    b, wb = _run(exp, True, 0.6)
    assert a.chattering_time is not None and abs(a.chattering_time - 0.503) < 1e-9
    assert b.chattering_time == a.chattering_time
    assert len(wa) == len(wb) == 1
    assert str(wa[0].message) == str(wb[0].message)
    assert wa[0].filename == wb[0].filename  # same stack level: the caller of step


@pytest.mark.parametrize(
    "joint",
    [
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    ],
)
def test_singular_partition_as_reference(joint: str) -> None:
    """Each UR5 joint as the force coordinate of the sphere: wrist 3 has no authority over the
    tool0 origin (J1 ~ 1e-19), so both controllers refuse it with the same error."""
    exp = load_experiment(ROBOTS / "ur5_sphere.toml", duration=1.0, fast=False)
    base = _reference_controller(exp)
    scen = exp.scenario
    outcomes = []
    for cls in (MnifController, FastMnifController):
        dyn = ReducedDynamics(scen.robot, scen.constraint, force_coordinates=[joint])
        ctrl = cls(
            dyn, base.reference, base.gains, base.force_gain, base.robust, base.rate,
            base.rho_bound, name=base.name,
        )  # fmt: skip
        ctrl.reset(scen.q0)
        q = scen.q0.copy()
        v = np.zeros(q.size)
        lam = np.array([5.0])
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ChatteringWarning)
                outcomes.append(("ok", ctrl.step(0.3, q, v, lam).tau))
        except SingularPartition as exc:
            outcomes.append(("singular", str(exc).split("(cond")[0]))
    assert outcomes[0][0] == outcomes[1][0]
    if outcomes[0][0] == "singular":
        assert outcomes[0][1] == outcomes[1][1]
    else:
        assert _rel(outcomes[0][1], outcomes[1][1]) <= 1e-8
    assert (outcomes[0][0] == "singular") == (joint == "wrist_3_joint")


def test_factory_switch() -> None:
    exp = load_experiment(ROBOTS / "two_link/paper_constant_layer.toml", duration=0.1)
    assert type(exp.controller) is FastMnifController
    assert type(exp.plant) is FastTruthPlant
    ref = load_experiment(ROBOTS / "two_link/paper_constant_layer.toml", duration=0.1, fast=False)
    assert type(ref.controller) is MnifController
    assert type(ref.plant) is TruthPlant
    ct = load_experiment(ROBOTS / "two_link/paper.toml", duration=0.1, controller="computed_torque")
    assert type(ct.plant) is FastTruthPlant  # the plant's fast path serves every controller
    assert type(ct.controller) is not FastMnifController
    assert exp.description["fast_path"] and not ref.description["fast_path"]


def _multi_frame_setup(rows: str, motion: str):
    """UR5 with two constrained frames (tool0 and wrist_1_link), built at a given q0."""
    from constrained_control import (
        ConstraintSet,
        FrameConstraint,
        Plane,
        Point,
        Sphere,
        load_robot,
    )
    from constrained_control.control.gains import gains_from_paper
    from constrained_control.control.robust import BoundaryLayer, RobustTerm
    from constrained_control.simulation.plant import Disturbance
    from constrained_control.trajectory import ForceProfile, TaskReference, make_motion

    from conftest import frame_position

    robot = load_robot(example="ur5")
    q0 = np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.3])
    p_tool = frame_position(robot, "tool0", q0)
    p_wrist = frame_position(robot, "wrist_1_link", q0)
    if rows == "sphere+plane":  # m = 2, one nonlinear row
        tool = Sphere(p_tool - np.array([0.0, 0.0, 0.3]), 0.3)
    else:  # "point+plane": m = 4 (the general inverse)
        tool = Point(p_tool)
    constraints = [
        FrameConstraint("tool0", tool),
        FrameConstraint("wrist_1_link", Plane(p_wrist, [0.3, 0.2, 1.0])),
    ]
    cs = ConstraintSet(robot, constraints)
    dyn = ReducedDynamics(robot, cs)
    part = dyn.freeze_partition(q0)
    p = dyn.n - dyn.m
    x20 = q0.take(part.p_idx)
    mot = make_motion(
        motion,
        p,
        x20,
        amplitude=0.05,
        omega=1.3,
        phase=0.2,
        times=[0.0, 0.5, 1.0],
        points=[x20, x20 + 0.02, x20 - 0.01],
    )
    reference = TaskReference(mot, ForceProfile(np.linspace(5.0, -3.0, dyn.m), 0.2))
    gains = gains_from_paper(1.0, 5.0, 20.0, p=p)
    robust = RobustTerm(3.0, 10.0, BoundaryLayer("exponential_floor", 2.0, 0.3))
    args = (dyn, reference, gains, 20.0, robust, 1000.0, None)
    plant_args = (robot, constraints, Disturbance.build("sine", 6, 0.5, 0.2, 1.0), 10.0)
    return q0, args, plant_args


@pytest.mark.parametrize("rows", ["sphere+plane", "point+plane"])
@pytest.mark.parametrize("motion", ["cosine", "sine", "waypoints"])
def test_multi_frame_matches_reference(rows: str, motion: str) -> None:
    q0, args, plant_args = _multi_frame_setup(rows, motion)
    dyn = args[0]
    ref, fast = MnifController(*args), FastMnifController(*args)
    ref.reset(q0)
    fast.reset(q0)
    p_idx = dyn.partition.p_idx
    rng = np.random.default_rng(11)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ChatteringWarning)
        for _ in range(20):
            t = float(rng.uniform(0.0, 1.5))
            q = q0.copy()
            q[p_idx] = ref.reference.motion.sample(t).x + 1e-2 * rng.standard_normal(p_idx.size)
            q = dyn.solve_omega(q).q
            v = np.asarray(tangent_velocity(dyn, q, 0.1 * rng.standard_normal(p_idx.size)))
            lam = rng.standard_normal(dyn.m)
            a, b = ref.step(t, q, v, lam), fast.step(t, q, v, lam)
            assert _rel(a.tau, b.tau) <= TOL
            assert _rel(a.x2d, b.x2d) <= TOL
            assert math.isclose(a.V, b.V, rel_tol=TOL, abs_tol=1e-300)
            assert math.isclose(a.width, b.width, rel_tol=TOL)
    assert ref.chattering_time == fast.chattering_time
    pr, pf = TruthPlant(*plant_args), FastTruthPlant(*plant_args)
    for _ in range(10):
        q = q0 + 0.05 * rng.standard_normal(6)
        v, tau = rng.standard_normal(6), rng.standard_normal(6)
        a, b = pr.evaluate(0.4, q, v, tau), pf.evaluate(0.4, q, v, tau)
        assert _rel(a.qdd, b.qdd) <= TOL and _rel(a.lam, b.lam) <= TOL
        assert np.max(np.abs(a.phi - b.phi)) <= 1e-14
        assert math.isclose(a.tangency, b.tangency, rel_tol=TOL, abs_tol=1e-14)
