"""Constraint layer: Φ, J, J̇ and γ of every registered surface kind on real arms, held to
finite differences on the configuration manifold (``pin.integrate``), with and without a tool
offset; rows stacked in order."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from constrained_control import ConstraintSet, FrameConstraint, Plane, Sphere, load_robot
from constrained_control.surfaces import Orientation

from conftest import (
    ARMS,
    AXIS_KINDS,
    ROOT,
    SURFACE_KINDS,
    frame_position,
    make_surface,
    make_tool_surface,
    phi_second_difference,
    tool_frame,
)

OFFSETS = [(0.0, 0.0, 0.0), (0.03, -0.02, 0.12)]
TOOL = (0.03, -0.02, 0.12)  # a tool point away from the frame origin
AXIS = (0.2, -0.1, 1.0)  # a tool axis, not a frame axis (normalised by FrameConstraint)


def tool_point(robot, frame: str, q: np.ndarray, offset) -> np.ndarray:
    """The frame's point at ``offset`` (frame axes), by Pinocchio's placement alone."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return data.oMf[robot.model.getFrameId(frame)].act(np.asarray(offset, dtype=float))


def central(f, h):
    return (f(h) - f(-h)) / (2 * h)


def check_against_differences(cs, model, q, v, t, rng) -> None:
    """J, J̇ and γ of ``t = cs.compute_all(q, v)`` against finite differences along the
    configuration space (``pin.integrate``): J by central differences of Φ, J̇ of J along v,
    γ = J̇ v, γ = Φ̈ along q + s v by second differences of Φ alone, and the drift at another
    velocity w against J̇(w) w."""
    h = 1e-6
    J_fd = np.column_stack(
        [
            central(lambda s, e=e: cs.compute_phi(pin.integrate(model, q, s * e)), h)
            for e in np.eye(model.nv)
        ]
    )
    assert np.max(np.abs(J_fd - t.J)) <= 2e-8
    dJ = central(lambda s: cs.compute_jacobian(pin.integrate(model, q, s * v))[1], h)
    assert np.max(np.abs(dJ - t.Jdot)) <= 1e-6 * (1 + np.abs(t.Jdot).max())
    np.testing.assert_allclose(t.gamma, t.Jdot @ v, rtol=1e-12, atol=1e-12)
    phi_dd = phi_second_difference(cs, model, q, v)
    assert np.max(np.abs(t.gamma - phi_dd)) <= 1e-5 * (1 + np.abs(t.gamma).max())
    w = rng.normal(size=model.nv)
    Jdot_w = central(lambda s: cs.compute_jacobian(pin.integrate(model, q, s * w))[1], h)
    g_w = cs.compute_drift(q, w)
    assert np.max(np.abs(g_w - Jdot_w @ w)) <= 1e-6 * (1 + np.abs(g_w).max())


@pytest.mark.parametrize("offset", OFFSETS, ids=["origin", "offset"])
@pytest.mark.parametrize("kind", SURFACE_KINDS)
def test_jacobian_and_drift_against_finite_differences(arm, kind, offset):
    robot, frame, qa = arm
    model = robot.model
    rng = np.random.default_rng(21)
    surface = make_surface(kind, tool_point(robot, frame, qa, offset), rng)
    cs = ConstraintSet(robot, [FrameConstraint(frame, surface, offset)])
    for _ in range(6):
        q = pin.integrate(model, qa, 0.1 * rng.normal(size=model.nv))
        v = rng.normal(size=model.nv)
        t = cs.compute_all(q, v)
        # the point and Φ by Pinocchio's placement and the surface alone
        p = tool_point(robot, frame, q, offset)
        np.testing.assert_allclose(t.positions[0], p, atol=1e-14)
        np.testing.assert_allclose(t.phi, surface.evaluate(p).h, atol=1e-14)
        check_against_differences(cs, model, q, v, t, rng)


def test_rows_stack_in_order():
    example, locked, frame, qa = ARMS["ur5"]
    robot = load_robot(example=example, locked_joints=locked)
    p0 = frame_position(robot, frame, qa)
    cs = ConstraintSet(
        robot,
        [
            FrameConstraint(frame, Plane(p0, [0, 0, 1])),
            FrameConstraint("wrist_1_link", Sphere([0, 0, 0], 0.2)),
        ],
    )
    assert cs.m == 2 and cs.kinds == ["plane", "sphere"]
    assert cs.row_labels == ["tool0: plane", "wrist_1_link: sphere"]
    phi, J, gamma = cs.evaluate(qa, np.ones(6))
    p_wrist = frame_position(robot, "wrist_1_link", qa)
    assert phi[0] == pytest.approx(0.0, abs=1e-12)
    assert phi[1] == pytest.approx(np.linalg.norm(p_wrist) - 0.2, abs=1e-12)
    assert J.shape == (2, 6) and gamma.shape == (2,)
    # each constraint alone gives the same rows
    single = ConstraintSet(robot, [FrameConstraint("wrist_1_link", Sphere([0, 0, 0], 0.2))])
    np.testing.assert_allclose(single.evaluate(qa, np.ones(6)).J, J[1:], atol=1e-15)
    np.testing.assert_allclose(single.evaluate(qa, np.ones(6)).gamma, gamma[1:], atol=1e-15)


def test_constraint_refuses_bad_pieces():
    from constrained_control import InvalidConstraint

    robot = load_robot(example="ur5")
    with pytest.raises(InvalidConstraint, match="offset must be 3 finite numbers"):
        FrameConstraint("tool0", Sphere([0, 0, 0], 1.0), (0.0, 1.0))  # type: ignore[arg-type]
    with pytest.raises(InvalidConstraint, match="surface must be a Surface"):
        FrameConstraint("tool0", "sphere")  # type: ignore[arg-type]
    with pytest.raises(InvalidConstraint, match="no constraint given"):
        ConstraintSet(robot, [])


# ------------------------------------------------------------------ rows of the rotation
def axis_rows_by_geometry(robot, frame, q, c) -> np.ndarray:
    """A tool axis's two rows by plain geometry: (R b_i)·(u × R a), u = −∇h at the tool point
    (Pinocchio's placement, the surface's gradient, unit on the surface; (a, b1, b2)
    right-handed)."""
    from constrained_control.surfaces import orthonormal_complement

    p, R = tool_frame(robot, frame, q, c.offset)
    u = -c.surface.evaluate(p).N[0]
    a = np.asarray(c.axis)
    b1, b2 = orthonormal_complement(a)
    x = np.cross(u, R @ a)
    return np.array([(R @ b1) @ x, (R @ b2) @ x])


def check_rows_against_differences(robot, cs, q0, rng, count=4, spread=0.1):
    """J, J̇, γ = J̇ v, γ = Φ̈ and the drift at another velocity against central differences
    along the manifold (pin.integrate), at configurations around q0; returns (q, terms)."""
    model = robot.model
    out = []
    for _ in range(count):
        q = pin.integrate(model, q0, spread * rng.normal(size=model.nv))
        v = rng.normal(size=model.nv)
        t = cs.compute_all(q, v)
        check_against_differences(cs, model, q, v, t, rng)
        out.append((q, t))
    return out


@pytest.mark.parametrize("kind", AXIS_KINDS)
def test_axis_rows_against_finite_differences(arm, kind):
    """A tool point (offset) and a tool axis on each kind with a normal, UR5 and Panda: the
    three rows by geometry, their J, J̇ and γ by differences along the manifold."""
    robot, frame, qa = arm
    rng = np.random.default_rng(31)
    a = np.asarray(AXIS) / np.linalg.norm(AXIS)
    p0, R0 = tool_frame(robot, frame, qa, TOOL)
    surface = make_tool_surface(kind, p0, R0 @ a, rng)
    c = FrameConstraint(frame, surface, TOOL, AXIS)
    assert c.rows == 3 and c.row_roles == ["surface", "axis", "axis"]
    np.testing.assert_allclose(c.axis, a, atol=1e-15)
    cs = ConstraintSet(robot, [c])
    assert cs.row_labels == [
        f"{frame}: {kind}",
        f"{frame}: {kind} axis[0]",
        f"{frame}: {kind} axis[1]",
    ]
    np.testing.assert_allclose(cs.compute_phi(qa), 0.0, atol=1e-12)  # built aligned
    for q, t in check_rows_against_differences(robot, cs, qa, rng):
        p, _ = tool_frame(robot, frame, q, TOOL)
        np.testing.assert_allclose(t.positions[0], p, atol=1e-14)
        np.testing.assert_allclose(t.phi[0], surface.evaluate(p).h[0], atol=1e-14)
        np.testing.assert_allclose(t.phi[1:], axis_rows_by_geometry(robot, frame, q, c), atol=1e-13)


def test_axis_multipliers_are_torques_about_the_tool_axes():
    """On a plane (no curvature), at alignment, the axis rows' Jacobian is (R b_i)ᵀ J_ω: the
    generalized force Jᵀλ of row i is the torque λ_i R b_i [N m] at the frame; and the rows
    vanish for R a = ±(−∇h) only (|Φ| = sin of the angle between R a and −∇h)."""
    from constrained_control.surfaces import orthonormal_complement

    example, locked, frame, qa = ARMS["ur5"]
    robot = load_robot(example=example, locked_joints=locked)
    a = np.asarray(AXIS) / np.linalg.norm(AXIS)
    p0, R0 = tool_frame(robot, frame, qa, TOOL)
    cs = ConstraintSet(robot, [FrameConstraint(frame, Plane(p0, -(R0 @ a)), TOOL, AXIS)])
    _, J = cs.compute_jacobian(qa)
    data = robot.model.createData()
    pin.computeJointJacobians(robot.model, data, qa)
    Jw = pin.getFrameJacobian(
        robot.model, data, robot.model.getFrameId(frame), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    )[3:]
    b1, b2 = orthonormal_complement(a)
    np.testing.assert_allclose(J[1], (R0 @ b1) @ Jw, atol=1e-14)
    np.testing.assert_allclose(J[2], (R0 @ b2) @ Jw, atol=1e-14)
    rng = np.random.default_rng(32)
    for _ in range(5):
        q = pin.integrate(robot.model, qa, 0.4 * rng.normal(size=6))
        _, R = tool_frame(robot, frame, q, TOOL)
        angle = np.arccos(np.clip((R @ a) @ (R0 @ a), -1, 1))
        assert np.linalg.norm(cs.compute_phi(q)[1:]) == pytest.approx(np.sin(angle), abs=1e-13)


@pytest.mark.parametrize("full", [False, True], ids=["axis", "full"])
def test_orientation_rows_against_finite_differences(arm, full):
    """The orientation kind (a frame axis along a world direction; the whole rotation) with a
    surface on the same frame: rows by geometry, J, J̇, γ by differences, on UR5 and Panda."""
    from constrained_control import make_surface as make
    from test_surfaces import independent_orientation_rows

    robot, frame, qa = arm
    rng = np.random.default_rng(33)
    p0, R0 = tool_frame(robot, frame, qa, TOOL)
    R1 = R0 @ pin.exp3(0.2 * rng.normal(size=3))
    if full:
        o = make("orientation", full=True, rpy=pin.rpy.matrixToRpy(R1))
    else:
        o = make("orientation", axis=[0.0, 1.0, 0.0], direction=R1 @ np.array([0.0, 1.0, 0.0]))
    cons = [
        FrameConstraint(frame, make_surface("sphere", p0, rng), TOOL),
        FrameConstraint(frame, o),
    ]
    cs = ConstraintSet(robot, cons)
    assert cs.m == 1 + o.rows and cs.row_roles == ["surface"] + ["orientation"] * o.rows
    assert cs.row_units == ["N"] + ["N m"] * o.rows
    for q, t in check_rows_against_differences(robot, cs, qa, rng):
        _, R = tool_frame(robot, frame, q, TOOL)
        np.testing.assert_allclose(t.phi[1:], independent_orientation_rows(o, R), atol=1e-13)


def test_central_differences_for_a_kind_without_third_derivative_in_the_loop():
    """A copy of the sphere registered without its ``third``: the loop's central differences
    give the tool axis's J̇ and γ of the analytic sphere (in a fresh, interpreted process: a new
    kind here would recompile the loop for the rest of the suite)."""
    import os
    import subprocess
    import sys

    script = f"""
import numpy as np, pinocchio as pin
import conftest
from constrained_control import ConstraintSet, FrameConstraint, load_robot, make_surface
from constrained_control.surfaces import register_surface, surface_kind
k = surface_kind("sphere")
register_surface("sphere_fd", rows=1, evaluate=k.evaluate, keys=k.keys, params=k.params,
                 draw=k.draw, check=False)
assert surface_kind("sphere_fd").third is None
robot = load_robot(example="ur5")
qa = conftest.ARMS["ur5"][3]
p0, R0 = conftest.tool_frame(robot, "tool0", qa, {TOOL!r})
a = np.array({AXIS!r}) / np.linalg.norm({AXIS!r})
s = conftest.make_tool_surface("sphere", p0, R0 @ a, np.random.default_rng(1))
keys = s.values.model_dump()
cs = [ConstraintSet(robot, [FrameConstraint("tool0", make_surface(n, **keys), {TOOL!r}, {AXIS!r})])
      for n in ("sphere", "sphere_fd")]
rng = np.random.default_rng(2)
worst = 0.0
for _ in range(5):
    q = pin.integrate(robot.model, qa, 0.1 * rng.normal(size=6)); v = rng.normal(size=6)
    exact, fd = (c.compute_all(q, v) for c in cs)
    assert np.array_equal(exact.J, fd.J)
    scale = 1 + np.abs(exact.Jdot).max()
    worst = max(worst, np.abs(fd.Jdot - exact.Jdot).max() / scale,
                np.abs(fd.gamma - exact.gamma).max() / (1 + np.abs(exact.gamma).max()),
                np.abs(cs[1].compute_drift(q, v) - exact.gamma).max() / scale)
print(worst)
"""
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    env["PYTHONPATH"] = os.pathsep.join(
        [*(p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p), str(ROOT / "tests")]
    )
    out = subprocess.run(
        [sys.executable, "-c", script], cwd=ROOT, env=env, capture_output=True, text=True,
        check=False, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    worst = float(out.stdout.strip().splitlines()[-1])
    assert worst <= 1e-8, worst  # measured: ~1e-10


def test_axis_and_rows_refuse_bad_pieces():
    from constrained_control import InvalidConstraint
    from constrained_control import make_surface as make

    plane = Plane([0, 0, 0], [0, 0, 1])
    with pytest.raises(InvalidConstraint, match="axis must be 3 finite numbers"):
        FrameConstraint("tool0", plane, (0, 0, 0), (0.0, 1.0))  # type: ignore[arg-type]
    with pytest.raises(InvalidConstraint, match="axis must be 3 finite numbers"):
        FrameConstraint("tool0", plane, (0, 0, 0), (0.0, np.nan, 1.0))
    with pytest.raises(InvalidConstraint, match="tool axis is the zero vector"):
        FrameConstraint("tool0", plane, (0, 0, 0), (0.0, 0.0, 0.0))
    for kind, keys in (
        ("line", {"point": [0, 0, 0], "direction": [1, 0, 0]}),
        ("point", {"point": [0, 0, 0]}),
        ("circle", {"center": [0, 0, 0], "normal": [0, 0, 1], "radius": 0.2}),
    ):
        with pytest.raises(InvalidConstraint, match=f"'{kind}' has .* rows and no single normal"):
            FrameConstraint("tool0", make(kind, **keys), (0, 0, 0), (0, 0, 1))
    o = make("orientation", axis=[0, 0, 1], direction=[1, 0, 0])
    with pytest.raises(InvalidConstraint, match="holds the frame's rotation itself"):
        FrameConstraint("tool0", o, (0, 0, 0), (0, 0, 1))
    with pytest.raises(InvalidConstraint, match="no tool point changes; drop the offset"):
        FrameConstraint("tool0", o, (0.0, 0.0, 0.1))
    assert FrameConstraint("tool0", o, (0.0, 0.0, 0.0)).rows == 2


def test_start_with_the_axis_pointing_away_is_refused():
    """The axis rows vanish for R a = +∇h too: a start there is refused, by name."""
    from constrained_control import InvalidConstraint

    example, locked, frame, qa = ARMS["ur5"]
    robot = load_robot(example=example, locked_joints=locked)
    p0, R0 = tool_frame(robot, frame, qa, TOOL)
    a = np.asarray(AXIS) / np.linalg.norm(AXIS)
    into = ConstraintSet(robot, [FrameConstraint(frame, Plane(p0, -(R0 @ a)), TOOL, AXIS)])
    into.check_start(qa)  # along −∇h: fine
    away = ConstraintSet(robot, [FrameConstraint(frame, Plane(p0, R0 @ a), TOOL, AXIS)])
    np.testing.assert_allclose(away.compute_phi(qa), 0.0, atol=1e-12)  # on the manifold ...
    with pytest.raises(InvalidConstraint, match=r"points away from the plane \(180 degrees"):
        away.check_start(qa)  # ... but on its other branch
    o = ConstraintSet(robot, [FrameConstraint(frame, Orientation(a, -(R0 @ a)))])
    with pytest.raises(InvalidConstraint, match="180 degrees from the direction"):
        o.check_start(qa)


def test_force_broadcast_and_units_by_row():
    example, locked, frame, qa = ARMS["ur5"]
    robot = load_robot(example=example, locked_joints=locked)
    p0, R0 = tool_frame(robot, frame, qa, TOOL)
    cs = ConstraintSet(
        robot,
        [
            FrameConstraint(frame, Plane(p0, -R0[:, 2]), TOOL, (0, 0, 1)),
            FrameConstraint("wrist_1_link", Sphere([0, 0, 0], 0.2)),
        ],
    )
    assert cs.m == 4 and cs.row_roles == ["surface", "axis", "axis", "surface"]
    assert cs.row_units == ["N", "N m", "N m", "N"]
    np.testing.assert_array_equal(cs.broadcast_force(15.0), [15.0, 0.0, 0.0, 15.0])
    assert cs.labels[0] == "tool0: plane (offset [0.03, -0.02, 0.12] m, axis [0, 0, 1])"
