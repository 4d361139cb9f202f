"""Task-space paths (constrained_control.task): world paths projected onto the surface, C² and
at rest at both ends; inverse kinematics on the manifold that holds Φ = 0 and puts the tool point
on p_d; a redundant arm kept at the posture nearest to the start; the pre-run refusals with
their time and cause; a closed-loop run with its task metrics and figure."""

from __future__ import annotations

import json
import math
import signal
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import minimize
from scipy.spatial import cKDTree

from constrained_control import (
    ConstraintSet,
    Cylinder,
    FrameConstraint,
    Line,
    Plane,
    ReducedDynamics,
    SpecError,
    Sphere,
    load_robot,
    load_scenario,
)
from constrained_control.errors import (
    InvalidTrajectory,
    JointLimitOnPath,
    UnreachablePath,
)
from constrained_control.outputs import load_run
from constrained_control.outputs.metrics import task_metrics
from constrained_control.outputs.plots import build_figures
from constrained_control.scenario import Scenario
from constrained_control.surfaces import Surface
from constrained_control.task import (
    PATH_RATE,
    ManifoldIK,
    SpinProfile,
    TaskPath,
    circle_path,
    plan_task,
    raster_path,
    raster_vertices,
    tool_axis_errors,
    tool_constraint,
    waypoint_path,
)

from conftest import ARMS, frame_position

PANDA_Q = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])
UR5_Q = np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0])
TABLE = Plane([0.0, 0.0, 0.40], [0.0, 0.0, 1.0])  # the Panda's hand TCP starts 1.3 cm above it


def _v(*x: float) -> np.ndarray:
    return np.array(x, dtype=float)


def _panda():
    example, locked, frame, _ = ARMS["panda"]
    return load_robot(example=example, locked_joints=locked), frame


def scenario_on(robot, frame: str, surface: Surface, q: np.ndarray, offset=(0.0, 0.0, 0.0)):
    cs = ConstraintSet(robot, [FrameConstraint(frame, surface, offset)])
    dyn = ReducedDynamics(robot, cs)
    return Scenario(robot, cs, dyn, dyn.project(q))


@pytest.fixture(scope="module")
def panda():
    return _panda()


@pytest.fixture(scope="module")
def ur5():
    return load_robot(example="ur5"), "tool0"


@pytest.fixture(scope="module")
def panda_two_laps(panda):
    """The Panda's hand TCP on the table, two laps of a 10 cm circle (3 s per lap)."""
    robot, frame = panda
    sc = scenario_on(robot, frame, TABLE, PANDA_Q)
    q_init = sc.q0.copy()
    start = sc.constraint.compute_points(q_init)[0]
    path = circle_path(TABLE, [0.45, 0.05, 0.40], 0.10, 3.0, laps=2, toward=start)
    return sc, q_init, path, plan_task(sc, path)


# ------------------------------------------------------------------------------- paths
def _h(surface: Surface, pts: np.ndarray) -> np.ndarray:
    return np.array([surface.evaluate(p).h[0] for p in pts])


SURFACES = {
    "plane": Plane([0.45, 0.0, 0.40], [0.2, 0.1, 1.0]),
    "sphere": Sphere([0.45, 0.0, 0.10], 0.30),
    "cylinder": Cylinder([0.45, 0.0, 0.10], [1.0, 0.0, 0.0], 0.30),
}


def _paths(surface: Surface) -> dict[str, TaskPath]:
    top = np.array([0.45, 0.0, 0.40])  # on each surface, or within a few mm of it
    return {
        "circle": circle_path(surface, top, 0.08, 2.0, laps=1.0, toward=top + _v(0.1, 0.0, 0.0)),
        "waypoints": waypoint_path(
            surface, [0.0, 1.0, 2.5], [top, top + _v(0.06, 0.05, 0.0), top + _v(-0.04, 0.08, 0.0)]
        ),
        "raster": raster_path(
            surface, top, [[0.10, 0.0, 0.0], [0.0, 0.06, 0.0]], spacing=0.025, speed=0.2
        ),
    }


def _sampled(path: TaskPath, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points, finite-difference velocities and accelerations from before 0 to past the end."""
    t = np.arange(-3 * dt, path.duration + 3 * dt, dt)
    p = path.sample(t)
    return p, np.diff(p, axis=0) / dt, np.diff(p, n=2, axis=0) / dt**2


@pytest.mark.parametrize("surface_name", sorted(SURFACES))
@pytest.mark.parametrize("kind", ["circle", "waypoints", "raster"])
def test_paths_lie_on_the_surface_are_c2_and_at_rest_at_both_ends(
    kind: str, surface_name: str
) -> None:
    surface = SURFACES[surface_name]
    path = _paths(surface)[kind]
    p, v, a = _sampled(path, 4e-4)
    assert np.max(np.abs(_h(surface, p))) <= 1e-9
    # C² (held before 0 and after the end too): the largest step of the finite-difference
    # acceleration halves with the time step; at a jump of the acceleration it would not
    jump = np.linalg.norm(np.diff(a, axis=0), axis=1).max()
    _, _, a2 = _sampled(path, 2e-4)
    jump2 = np.linalg.norm(np.diff(a2, axis=0), axis=1).max()
    assert jump2 <= 0.6 * jump and jump <= 0.05 * np.linalg.norm(a, axis=1).max()
    # at rest at both ends, and held there
    speed = np.linalg.norm(v, axis=1)
    assert speed[:4].max() <= 1e-3 * speed.max()
    assert speed[-4:].max() <= 1e-3 * speed.max()
    np.testing.assert_allclose(path.sample([path.duration + 1.0]), p[-1:], atol=1e-12)


def test_circle_turns_its_laps_at_its_period_on_the_surface() -> None:
    sphere = SURFACES["sphere"]
    path = circle_path(sphere, [0.45, 0.0, 0.40], 0.08, 2.0, laps=2.0)
    c = path.curve
    assert path.duration == pytest.approx(2 * 2.0 + 2.0 / 4)
    assert c.angle(np.array([path.duration]))[0] == pytest.approx(4 * math.pi, abs=1e-12)
    mid = np.linspace(c.ramp, path.duration - c.ramp, 50)
    rate = np.gradient(c.angle(mid), mid)
    np.testing.assert_allclose(rate, 2 * math.pi / 2.0, rtol=1e-9)
    # projected along the sphere's gradient (radially): a circle of radius R r / √(R² + r²)
    # about the normal through the centre
    p = path.sample(np.linspace(0.0, path.duration, 400)) - c.center
    radial = p - (p @ c.normal)[:, None] * c.normal
    R, r = 0.30, 0.08
    np.testing.assert_allclose(np.linalg.norm(radial, axis=1), R * r / math.hypot(R, r), rtol=1e-9)


def test_raster_covers_the_rectangle_at_the_spacing() -> None:
    plane = Plane([0.0, 0.0, 0.40], [0.0, 0.0, 1.0])
    corner, u, v = np.array([0.3, -0.1, 0.4]), np.array([0.2, 0.0, 0.0]), np.array([0.0, 0.13, 0.0])
    spacing, speed = 0.03, 0.1
    path = raster_path(plane, corner, [u, v], spacing=spacing, speed=speed)
    verts, used = raster_vertices(corner, np.array([u, v]), spacing)
    assert used <= spacing and verts.shape[0] == 2 * (math.ceil(0.13 / spacing) + 1)
    p = path.sample(np.linspace(0.0, path.duration, 20001))
    # every path point inside the rectangle
    a, b = (p - corner) @ u / (u @ u), (p - corner) @ v / (v @ v)
    assert a.min() >= -1e-9 and a.max() <= 1 + 1e-9 and b.min() >= -1e-9 and b.max() <= 1 + 1e-9
    # every point of the rectangle within spacing / 2 of the path (the path's samples are
    # at most 0.13 mm apart along it)
    ga, gb = np.meshgrid(np.linspace(0, 1, 41), np.linspace(0, 1, 41))
    grid = corner + ga.reshape(-1, 1) * u + gb.reshape(-1, 1) * v
    gap, _ = cKDTree(p).query(grid)
    assert gap.max() <= spacing / 2 + 1e-4
    # ... and not closer: the passes are not denser than needed (the mid-line between passes)
    assert gap.max() >= used / 2 - 1e-3
    # the peak speed of every segment is `speed`
    dt = path.duration / 20000
    assert np.linalg.norm(np.diff(p, axis=0), axis=1).max() / dt == pytest.approx(speed, rel=1e-3)


def test_spin_profile_is_a_clamped_spline_held_outside_its_times() -> None:
    spin = SpinProfile.from_spec([[0.0, 0.0], [1.0, 0.5], [2.0, 0.2]])
    assert spin.sample(np.array([-1.0, 0.0, 1.0, 2.0, 5.0])) == pytest.approx(
        [0.0, 0.0, 0.5, 0.2, 0.2]
    )
    assert SpinProfile.from_spec(0.3).sample(np.array([0.0, 7.0])) == pytest.approx([0.3, 0.3])
    assert SpinProfile.from_spec("free").free
    with pytest.raises(InvalidTrajectory, match="increase"):
        SpinProfile.from_spec([[1.0, 0.0], [0.5, 0.1]])


# --------------------------------------------------------------------- inverse kinematics
def _spin_angle(robot, frame: str, q: np.ndarray, q_ref: np.ndarray, n: np.ndarray) -> float:
    """The spin as documented, from Pinocchio's placements alone: the angle about the normal n
    (of a plane) from the frame axis least aligned with n at q_ref to the same axis at q, both
    projected onto the plane."""
    data = robot.model.createData()
    fid = robot.model.getFrameId(frame)
    pin.framesForwardKinematics(robot.model, data, q_ref)
    R0 = data.oMf[fid].rotation.copy()
    pin.framesForwardKinematics(robot.model, data, q)
    R = data.oMf[fid].rotation
    k = int(np.argmin(np.abs(R0.T @ n)))
    a0, a = R0[:, k] - (R0[:, k] @ n) * n, R[:, k] - (R[:, k] @ n) * n
    return math.atan2(np.cross(a0, a) @ n, a0 @ a)


@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_ik_holds_the_constraint_puts_the_tool_point_on_the_path_and_holds_the_spin(
    arm: str, request: pytest.FixtureRequest
) -> None:
    robot, frame = request.getfixturevalue(arm)
    q = UR5_Q if arm == "ur5" else PANDA_Q
    offset = (0.0, 0.0, 0.05)  # a 5 cm tool along the frame's z axis (down, for both arms)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    M = data.oMf[robot.model.getFrameId(frame)]
    tool = M.translation + M.rotation @ offset
    plane = Plane(tool, [0.0, 0.0, 1.0])
    sc = scenario_on(robot, frame, plane, q, offset)
    q_init = sc.q0.copy()
    spin = SpinProfile(times=np.array([0.0, 3.0]), angles=np.array([0.0, 0.4]))
    path = circle_path(plane, tool + _v(-0.05, 0.0, 0.0), 0.05, 3.0, toward=tool)
    plan = plan_task(sc, path, spin)
    assert np.array_equal(sc.q0, plan.q_start)  # the scenario starts where the path does
    tips = []
    for k in range(0, plan.times.size, 7):
        qk = plan.q[k]
        assert np.max(np.abs(sc.constraint.compute_phi(qk))) <= 1e-10
        tip = sc.constraint.compute_points(qk)[0]  # the offset point (constraint.py's kernel)
        assert np.linalg.norm(tip - plan.p_d[k]) <= 1e-9
        psi = _spin_angle(robot, frame, qk, q_init, plane.normal)
        assert psi == pytest.approx(spin.sample(np.array([plan.times[k]]))[0], abs=1e-8)
        tips.append(tip)
    # the offset moved the tool point, not the frame origin, onto the path
    origin = frame_position(robot, frame, plan.q[plan.times.size // 2])
    assert np.linalg.norm(origin - plan.p_d[plan.times.size // 2]) > 0.04


def test_free_spin_leaves_it_to_the_posture_and_small_arms_are_refused(ur5, two_link) -> None:
    robot, frame = ur5
    p0 = frame_position(robot, frame, UR5_Q)
    plane = Plane(p0, [0.0, 0.0, 1.0])
    sc = scenario_on(robot, frame, plane, UR5_Q)
    plan = plan_task(
        sc, circle_path(plane, p0 + _v(-0.03, 0, 0), 0.03, 1.5, toward=p0), SpinProfile(free=True)
    )
    assert plan.describe()["spin"] == "free"
    for k in range(0, plan.times.size, 50):
        assert np.max(np.abs(sc.constraint.compute_phi(plan.q[k]))) <= 1e-10
        assert np.linalg.norm(sc.constraint.compute_points(plan.q[k])[0] - plan.p_d[k]) <= 1e-9
    # the paper's planar arm: 1 constraint row + 2 tangential + the spin > its 2 joints
    cyl = Cylinder([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], math.sqrt(2.0))
    cs = ConstraintSet(two_link, [FrameConstraint("tip", cyl)])
    q = np.array([-math.pi / 2, math.pi / 2])
    with pytest.raises(InvalidTrajectory, match=r"holds 4 rows .* the robot has 2 joints"):
        ManifoldIK(cs, 0, q, cs.compute_points(q)[0])


def test_x2d_spline_maps_back_onto_the_path(panda_two_laps) -> None:
    sc, _, path, plan = panda_two_laps
    assert plan.describe()["spline_max_error"] <= 1e-6
    # independently of the plan's own check: at times between the samples
    dyn = sc.dynamics
    for t in np.linspace(0.013, path.duration - 0.013, 9):
        k = int(t * PATH_RATE)
        q = plan.q[k].copy()
        q[plan.partition.p_idx] = plan.motion.sample(float(t)).x
        rep = dyn.solve_omega(q)
        assert rep.converged
        tip = sc.constraint.compute_points(rep.q)[0]
        assert np.linalg.norm(tip - path.sample([t])[0]) <= 1e-6


def test_redundant_panda_keeps_the_posture_nearest_to_the_start(panda_two_laps) -> None:
    """Each sample is argmin |q − q_start| on the task's solution set (checked against SLSQP),
    so the null-space motion cannot drift: after each lap the posture is the start's again.
    The bound: the plan is no farther from q_start than SLSQP's minimiser (+1e-7 rad)."""
    sc, q_init, path, plan = panda_two_laps
    theta = path.curve.angle(plan.times)
    for lap in (1, 2):
        k = int(np.argmin(np.abs(theta - 2 * math.pi * lap)))
        assert abs(theta[k] - 2 * math.pi * lap) < 1e-9
        assert np.max(np.abs(plan.q[k] - plan.q_start)) <= 1e-8
    ik = ManifoldIK(sc.constraint, 0, q_init, plan.p_d[0])
    for k in (plan.times.size // 7, plan.times.size // 3):
        e1, e2 = ik.tangent(plan.p_d[k], 0.0)

        def task(q, k=k, e1=e1, e2=e2):
            return ik.residual(q, plan.p_d[k], e1, e2, 0.0)

        best = minimize(
            lambda q: 0.5 * np.sum((q - plan.q_start) ** 2),
            plan.q[k] + 0.05,
            jac=lambda q: q - plan.q_start,
            constraints=[{"type": "eq", "fun": lambda q: task(q)[0], "jac": lambda q: task(q)[1]}],
            method="SLSQP",
            options={"ftol": 1e-14, "maxiter": 500},
        )
        assert best.success
        d_plan = np.linalg.norm(plan.q[k] - plan.q_start)
        assert d_plan <= np.linalg.norm(best.x - plan.q_start) + 1e-7
        np.testing.assert_allclose(plan.q[k], best.x, atol=1e-6)
        assert d_plan > 0.1  # the path does move the arm: the check is not vacuous
    # without the posture term (every step from the previous sample: minimum-norm steps) the
    # null-space motion drifts: the same two laps end elsewhere
    q = plan.q_start.copy()
    for k in range(1, plan.times.size):
        q = ik.solve(q, plan.p_d[k], 0.0, q).q
    assert np.max(np.abs(q - plan.q_start)) > 1e-2


def test_start_is_the_ik_solution_at_the_first_point_nearest_to_initial(panda_two_laps) -> None:
    sc, q_init, _, plan = panda_two_laps
    ik = ManifoldIK(sc.constraint, 0, q_init, plan.p_d[0])
    e1, e2 = ik.tangent(plan.p_d[0], 0.0)
    res = minimize(
        lambda q: 0.5 * np.sum((q - q_init) ** 2),
        q_init,
        jac=lambda q: q - q_init,
        constraints=[
            {
                "type": "eq",
                "fun": lambda q: ik.residual(q, plan.p_d[0], e1, e2, 0.0)[0],
                "jac": lambda q: ik.residual(q, plan.p_d[0], e1, e2, 0.0)[1],
            }
        ],
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    )
    assert res.success
    np.testing.assert_allclose(plan.q_start, res.x, atol=1e-6)
    assert np.linalg.norm(plan.q_start - q_init) > 0.01  # [initial] is not on the path


# ------------------------------------------------------------------------ refusals
def test_out_of_reach_is_refused_with_its_time(panda) -> None:
    robot, frame = panda
    sc = scenario_on(robot, frame, TABLE, PANDA_Q)
    start = sc.constraint.compute_points(sc.q0)[0]
    path = waypoint_path(TABLE, [0.0, 3.0], [start, start + _v(0.8, 0.0, 0.0)])
    with pytest.raises(UnreachablePath) as info:
        plan_task(sc, path)
    err = info.value
    msg = str(err)
    assert "\n" not in msg and "out of reach" in msg and f"t = {err.time:.3f} s" in msg
    # refused where the hand is far out, not at the start: beyond 0.8 m from the shoulder
    shoulder = np.array([0.0, 0.0, 0.333])
    assert 0.5 < err.time < 3.0
    assert np.linalg.norm(path.sample([err.time])[0] - shoulder) > 0.8
    assert np.linalg.norm(start - shoulder) < 0.55


def test_joint_position_limit_is_refused_with_its_time_and_joint(panda_two_laps) -> None:
    _, _, path, plan = panda_two_laps
    # the joint that moves most, given a limit halfway along its excursion
    swing = np.max(plan.q, axis=0) - plan.q_start
    j = int(np.argmax(swing))
    robot, frame = _panda()  # a fresh model: its limits are changed
    upper = np.array(robot.model.upperPositionLimit)
    upper[j] = plan.q_start[j] + 0.5 * swing[j]
    robot.model.upperPositionLimit = upper
    sc = scenario_on(robot, frame, TABLE, PANDA_Q)
    with pytest.raises(JointLimitOnPath) as info:
        plan_task(sc, path)
    err = info.value
    first = int(np.argmax(plan.q[:, j] > upper[j]))  # from the unlimited plan
    assert err.joint == robot.joint_names_v[j] and err.quantity == "position"
    assert err.time == pytest.approx(plan.times[first], abs=1e-9)
    assert err.limit == pytest.approx(upper[j])
    msg = str(err)
    assert "\n" not in msg and repr(err.joint) in msg and f"t = {err.time:.3f} s" in msg


def test_joint_velocity_limit_is_refused_with_its_time_and_joint(panda) -> None:
    robot, frame = panda
    sc = scenario_on(robot, frame, TABLE, PANDA_Q)
    start = sc.constraint.compute_points(sc.q0)[0]
    fast = circle_path(TABLE, [0.45, 0.0, 0.40], 0.10, 0.5, toward=start)
    with pytest.raises(JointLimitOnPath) as info:
        plan_task(sc, fast)
    err = info.value
    assert err.quantity == "velocity" and abs(err.value) > err.limit
    # the same path without velocity limits: finite differences of q(t) past the limit then
    free, _ = _panda()
    free.model.velocityLimit = np.full(free.nv, np.inf)
    sc2 = scenario_on(free, frame, TABLE, PANDA_Q)
    plan = plan_task(sc2, circle_path(TABLE, [0.45, 0.0, 0.40], 0.10, 0.5, toward=start))
    qd = np.gradient(plan.q, plan.times, axis=0)
    j = robot.joint_names_v.index(err.joint)
    over = np.abs(qd[:, j]) > robot.model.velocityLimit[j]
    first = plan.times[int(np.argmax(over))]
    assert over.any() and abs(err.time - first) <= 2.0 / PATH_RATE
    assert "\n" not in str(err) and "rad/s" in str(err)


def test_points_off_the_surface_are_refused_with_their_time() -> None:
    with pytest.raises(UnreachablePath, match=r"off the surface.*center.*t = 0\.000 s"):
        circle_path(TABLE, [0.45, 0.0, 0.50], 0.05, 2.0)
    with pytest.raises(UnreachablePath, match=r"waypoint #2.*t = 1\.500 s") as info:
        waypoint_path(TABLE, [0.0, 1.5], [[0.4, 0.0, 0.4], [0.5, 0.0, 0.3]])
    assert info.value.distance == pytest.approx(0.1)
    with pytest.raises(UnreachablePath, match="corner"):
        raster_path(TABLE, [0.4, 0.0, 0.4], [[0.1, 0.0, 0.0], [0.0, 0.1, 0.2]], 0.02, 0.1)
    # a sphere's centre has no normal: the point does not project
    with pytest.raises(UnreachablePath, match=r"t = 0\.000 s"):
        circle_path(Sphere([0.0, 0.0, 0.0], 0.04), [0.0, 0.0, 0.0], 0.01, 1.0)


@pytest.mark.parametrize("spacing", [0.0, -0.01, math.nan])
def test_raster_spacing_must_be_positive(spacing: float) -> None:
    with pytest.raises(InvalidTrajectory, match="spacing must be > 0"):
        raster_path(TABLE, [0.4, 0.0, 0.4], [[0.1, 0.0, 0.0], [0.0, 0.1, 0.0]], spacing, 0.1)


def test_path_needs_one_constraint_with_a_one_row_surface(ur5) -> None:
    robot, frame = ur5
    p = frame_position(robot, frame, UR5_Q)
    two = ConstraintSet(
        robot, [FrameConstraint(frame, Plane(p, [0, 0, 1])), FrameConstraint("wrist_2_link", TABLE)]
    )
    with pytest.raises(InvalidTrajectory, match="exactly one"):
        tool_constraint(two)
    line = ConstraintSet(robot, [FrameConstraint(frame, Line(p, [1, 0, 0]))])
    with pytest.raises(InvalidTrajectory, match="'line' has 2 rows"):
        tool_constraint(line)


# ------------------------------------------------------------------------ metrics, figure
@dataclass(frozen=True)
class AxisConstraint(FrameConstraint):
    """A FrameConstraint with a tool ``axis`` (the field another branch adds)."""

    axis: tuple[float, float, float] | None = None


def test_orientation_error_is_the_angle_between_the_tool_axis_and_the_inward_normal(
    ur5,
) -> None:
    """With the axis free (no axis rows) the flange tilts along the path and ``axis_error`` is
    that tilt, by independent geometry; with the axis held (two more rows) the planned path
    keeps it along the normal."""
    robot, frame = ur5
    p0 = frame_position(robot, frame, UR5_Q)
    plane = Plane(p0, [0.0, 0.0, 1.0])
    path = circle_path(plane, p0 + _v(-0.04, 0.0, 0.0), 0.04, 2.0, toward=p0)
    data = robot.model.createData()
    fid = robot.model.getFrameId(frame)

    def tilt(q: np.ndarray) -> float:  # the frame's z axis against the inward normal −z
        pin.framesForwardKinematics(robot.model, data, q)
        z = data.oMf[fid].rotation[:, 2]
        return math.atan2(math.hypot(z[0], z[1]), -z[2])

    def planned(cs: ConstraintSet) -> dict[str, np.ndarray]:
        dyn = ReducedDynamics(robot, cs)
        plan = plan_task(Scenario(robot, cs, dyn, dyn.project(UR5_Q)), path)
        log = {"t": plan.times, "q": plan.q}
        plan.annotate(log)
        return log

    held = ConstraintSet(robot, [AxisConstraint(frame, plane, axis=(0.0, 0.0, 2.0))])
    log = planned(ConstraintSet(robot, [FrameConstraint(frame, plane)]))
    assert "axis_error" not in log  # no axis, no orientation error ...
    assert "task_orientation_error_max" not in task_metrics(log)
    expected = [tilt(q) for q in log["q"]]
    log["axis_error"] = tool_axis_errors(held, 0, log["q"], log["p_tool"])  # ... measured here
    np.testing.assert_allclose(log["axis_error"], expected, atol=1e-12)
    # full precision near zero: a tilt of 1e-10 rad reads 1e-10, not acos's floor 2.1e-8
    small = 1e-10
    q_one = log["q"][:1].copy()
    pin.framesForwardKinematics(robot.model, data, q_one[0])
    R = data.oMf[fid].rotation
    a_exact = R.T @ _v(0.0, 0.0, -1.0)  # the frame axis along the inward normal at q
    side = np.cross(a_exact, _v(1.0, 0.0, 0.0))
    a_tilted = a_exact + small * side / np.linalg.norm(side)
    tilted = ConstraintSet(robot, [AxisConstraint(frame, plane, axis=tuple(a_tilted))])
    err = tool_axis_errors(tilted, 0, q_one, log["p_tool"][:1])
    assert err is not None
    assert err[0] == pytest.approx(small, rel=1e-4)
    assert 0.01 < max(expected) < 0.5  # UR5's flange is tilted by about 0.03 rad at the start
    np.testing.assert_allclose(log["p_tool"], log["p_d"], atol=1e-9)
    m = task_metrics(log)
    assert m["task_orientation_error_max"] == pytest.approx(max(expected))
    # the axis held: the rows keep it along the normal all along the path
    log = planned(held)
    assert max(tilt(q) for q in log["q"]) < 1e-9
    assert np.all(log["axis_error"] < 1e-9)  # atan2: no floor near zero (acos's is 2.1e-8)
    assert task_metrics(log)["task_orientation_error_max"] == float(np.max(log["axis_error"]))
    np.testing.assert_allclose(log["p_tool"], log["p_d"], atol=1e-9)


def test_task_metrics_are_the_rms_and_final_maximum_of_the_distance() -> None:
    t = np.arange(100) * 0.01
    p_d = np.zeros((100, 3))
    d = np.where(t < 0.8, 1e-3, 2e-3)
    p_tool = p_d + d[:, None] * np.array([0.6, 0.0, 0.8])
    m = task_metrics({"t": t, "p_d": p_d, "p_tool": p_tool})
    assert m["task_position_error_rms"] == pytest.approx(math.sqrt(0.8 * 1e-6 + 0.2 * 4e-6))
    assert m["task_position_error_final"] == pytest.approx(2e-3)
    assert task_metrics({"t": t}) == {}


def test_task_path_figure_draws_both_paths_in_the_surface_plane() -> None:
    t = np.linspace(0.0, 2.0, 400, endpoint=False)  # one lap, each point once
    th = math.pi * t
    p_d = np.column_stack([0.5 + 0.05 * np.cos(th), 0.05 * np.sin(th), np.full_like(t, 0.4)])
    p_tool = p_d + 1e-4
    log = {
        "t": t,
        "x2": np.zeros((t.size, 1)),
        "x2d": np.zeros((t.size, 1)),
        "lam": np.zeros((t.size, 1)),
        "lam_d": np.zeros((t.size, 1)),
        "tau": np.zeros((t.size, 1)),
    }
    assert "fig_task_path.png" not in build_figures(log, ["j"], ["j"])
    log.update(p_d=p_d, p_tool=p_tool)
    fig = build_figures(log, ["j"], ["j"])["fig_task_path.png"]
    left, right = fig.axes
    desired = next(ln for ln in left.get_lines() if ln.get_label() == "desired p_d")
    xy = np.column_stack([desired.get_xdata(), desired.get_ydata()])
    # a 50 mm circle seen face-on: every point 50 mm from the centre
    np.testing.assert_allclose(np.linalg.norm(xy - xy.mean(axis=0), axis=1), 50.0, rtol=1e-6)
    (err,) = right.get_lines()
    np.testing.assert_allclose(err.get_ydata(), 1e3 * math.sqrt(3) * 1e-4, rtol=1e-9)


# ------------------------------------------------------------------------------ specs
UR5_CIRCLE = """
name = "ur5_circle"
[robot]
example = "ur5"

[[constraint]]
frame = "tool0"
surface = "plane"
point = [0.0, 0.0, 0.29]
normal = [0.0, 0.0, 1.0]

[initial]
q = [0.0, -1.2, 1.5, -1.9, -1.57, 0.0]

[trajectory]
space = "task"
kind = "circle"
center = [0.55, 0.10, 0.29]
radius = {radius}
period = 2.0
force = 10.0
force_ramp = 0.5

[controller]
kind = "mnif"
alpha = 1.0
Gamma = 10.0
Rinv = "inertia"
bandwidth = 40.0

[controller.robust]
rho = "bounds"
epsilon = 25.0
layer = "constant"

[plant]
seed = 1
mass_scale = [0.9, 1.1]
inertia_scale = [0.9, 1.1]
payload = {{ link = "wrist_3_link", mass = 0.3, com = [0.0, 0.0, 0.03] }}

[simulation]
duration = 2.5
"""


@pytest.fixture()
def restore_signals():
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, handler in saved.items():
        signal.signal(s, handler)


@pytest.mark.parametrize(
    ("table", "match"),
    [
        ('space = "task"\nkind = "cosine"', "space = 'task' takes kind"),
        ('space = "task"\nkind = "circle"\ncenter = [0, 0, 0.4]\nradius = 0.1', "needs center"),
        (
            'space = "task"\nkind = "circle"\ncenter = [0, 0, 0.4]\nradius = 0.1\nperiod = 1\n'
            "amplitude = 0.3",
            "'amplitude' is not used",
        ),
        ('kind = "sine"\nradius = 0.1', "'radius' is not used by space = 'joint'"),
        (
            'space = "task"\nkind = "raster"\ncorner = [0, 0, 0.4]\n'
            "edges = [[0.1, 0, 0], [0, 0.1, 0]]\nspacing = -0.02\nspeed = 0.1",
            "key 'spacing': the raster's spacing must be > 0 m",
        ),
        (
            'space = "task"\nkind = "waypoints"\ntimes = [0, 1]\npoints = [[0.5, 0.1], [0.5, 0.2]]',
            "3 values",
        ),
    ],
)
def test_trajectory_table_is_validated(table: str, match: str, tmp_path: Path) -> None:
    spec = tmp_path / "s.toml"
    base = UR5_CIRCLE.split("[trajectory]")[0]
    spec.write_text(base + "[trajectory]\n" + table + "\n", encoding="utf-8")
    with pytest.raises(SpecError, match=match) as info:
        load_scenario(spec)
    assert "[trajectory]" in str(info.value) and "\n" not in str(info.value)


def test_unreachable_spec_path_exits_2_with_one_error_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], restore_signals
) -> None:
    from constrained_control.cli import main

    spec = tmp_path / "far.toml"
    spec.write_text(UR5_CIRCLE.format(radius=1.5), encoding="utf-8")
    code = main(["simulate", str(spec), "--out", str(tmp_path / "run"), "--quiet"])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("error: ")]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err
    assert "far.toml: [trajectory]: the path is out of reach at t = 0.000 s" in lines[0]
    assert not (tmp_path / "run" / "metrics.json").exists()


def test_closed_loop_circle_on_a_plane_follows_the_path(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], restore_signals
) -> None:
    """UR5 with ±10 % mass and inertia and an unknown 0.3 kg payload: measured
    task_position_error_rms 0.22 mm, final 0.31 mm; the bound is 0.5 mm."""
    from constrained_control.cli import main

    spec = tmp_path / "ur5_circle.toml"
    spec.write_text(UR5_CIRCLE.format(radius=0.06), encoding="utf-8")
    out = tmp_path / "run"
    assert main(["simulate", str(spec), "--out", str(out), "--quiet"]) == 0
    assert "task_position_error_rms" in capsys.readouterr().out
    run = load_run(out)
    m = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert m["status"] == "ok"
    assert m["task_position_error_rms"] < 5e-4 and m["task_position_error_final"] < 5e-4
    assert "task_orientation_error_max" not in m  # no tool axis
    assert "fig_task_path.png" in m["files"]
    assert (out / "fig_task_path.png").read_bytes().startswith(b"\x89PNG")
    desc = m["run"]["task_path"]
    assert desc["kind"] == "circle" and desc["spline_max_error"] <= 1e-6
    log = run.log
    # the metric comes from the folder: the logged tool point against the logged p_d
    d = np.linalg.norm(log["p_tool"] - log["p_d"], axis=1)
    assert m["task_position_error_rms"] == pytest.approx(float(np.sqrt(np.mean(d**2))))
    # the logged p_d is on the plane and is the circle: 6 cm around the (projected) centre
    assert np.max(np.abs(log["p_d"][:, 2] - 0.29)) <= 1e-9
    r = np.linalg.norm(log["p_d"][:, :2] - [0.55, 0.10], axis=1)
    assert np.max(np.abs(r - 0.06)) <= 1e-9


def test_a_task_path_runs_to_its_end_unless_a_duration_is_given(tmp_path: Path) -> None:
    """Without ``[simulation] duration`` a path is never cut short: the run lasts the path
    (1 lap of 2 s, plus the quarter-period ramps at both ends: 2.5 s) plus TASK_SETTLE."""
    from constrained_control import load_experiment
    from constrained_control.experiment import DEFAULT_DURATION, TASK_SETTLE

    no_duration = UR5_CIRCLE.format(radius=0.06).replace("[simulation]\nduration = 2.5\n", "")
    assert "duration" not in no_duration
    spec = tmp_path / "circle.toml"
    spec.write_text(no_duration, encoding="utf-8")
    exp = load_experiment(spec)
    assert exp.settings.duration == pytest.approx(2.5 + TASK_SETTLE, abs=1e-12)
    assert exp.settings.duration != DEFAULT_DURATION
    assert load_experiment(spec, duration=1.25).settings.duration == 1.25
    spec.write_text(no_duration + "[simulation]\nduration = 4.0\n", encoding="utf-8")
    assert load_experiment(spec).settings.duration == 4.0
