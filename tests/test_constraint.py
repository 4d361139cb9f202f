"""Constraint layer: Φ, J, J̇ and γ of every registered surface kind on real arms, held to
finite differences on the configuration manifold (``pin.integrate``), with and without a tool
offset; rows stacked in order."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from constrained_control import ConstraintSet, FrameConstraint, Plane, Sphere, load_robot

from conftest import ARMS, SURFACE_KINDS, frame_position, make_surface

OFFSETS = [(0.0, 0.0, 0.0), (0.03, -0.02, 0.12)]


def tool_point(robot, frame: str, q: np.ndarray, offset) -> np.ndarray:
    """The frame's point at ``offset`` (frame axes), by Pinocchio's placement alone."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return data.oMf[robot.model.getFrameId(frame)].act(np.asarray(offset, dtype=float))


def central(f, h):
    return (f(h) - f(-h)) / (2 * h)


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
        # γ = Φ̈ along q(s) = q + s v (q̈ = 0), by second differences of Φ alone
        h2 = 1e-4
        phi_dd = (
            cs.compute_phi(pin.integrate(model, q, h2 * v))
            - 2 * cs.compute_phi(q)
            + cs.compute_phi(pin.integrate(model, q, -h2 * v))
        ) / h2**2
        assert np.max(np.abs(t.gamma - phi_dd)) <= 1e-5 * (1 + np.abs(t.gamma).max())
        # γ at another velocity, from second-order kinematics (the drift the controller uses)
        w = rng.normal(size=model.nv)
        Jdot_w = central(lambda s: cs.compute_jacobian(pin.integrate(model, q, s * w))[1], h)
        g_w = cs.compute_drift(q, w)
        assert np.max(np.abs(g_w - Jdot_w @ w)) <= 1e-6 * (1 + np.abs(g_w).max())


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
