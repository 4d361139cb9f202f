"""Constraint layer: every row is a signed distance with a unit gradient (DESIGN §2)."""

from __future__ import annotations

import numpy as np
import pytest

from constrained_control import (
    Circle,
    ConstraintSet,
    Cylinder,
    FrameConstraint,
    Line,
    Plane,
    Point,
    Sphere,
    load_robot,
)

from conftest import ARMS, SURFACE_KINDS, frame_position, make_surface


def exact_distance(surface, p):
    """Independent geometric distances, row by row."""
    if isinstance(surface, Plane):
        return [surface.normal @ (p - surface.point)]
    if isinstance(surface, Sphere):
        return [np.linalg.norm(p - surface.center) - surface.radius]
    if isinstance(surface, Cylinder):
        d = p - surface.center
        return [np.linalg.norm(np.cross(surface.axis, d)) - surface.radius]
    if isinstance(surface, Circle):
        d = p - surface.center
        return [surface.normal @ d, np.linalg.norm(np.cross(surface.normal, d)) - surface.radius]
    if isinstance(surface, Line):
        return [None, None]
    if isinstance(surface, Point):
        return list(p - surface.point)
    raise TypeError


@pytest.mark.parametrize("kind", SURFACE_KINDS)
def test_rows_are_signed_distances_with_unit_gradients(kind):
    rng = np.random.default_rng(3)
    surface = make_surface(kind, np.array([0.4, 0.1, 0.3]), rng)
    for _ in range(50):
        p = rng.normal(size=3)
        pdot = rng.normal(size=3)
        h, N, Hp = surface.evaluate(p, pdot)
        assert h.shape == (surface.rows,) and N.shape == (surface.rows, 3)
        np.testing.assert_allclose(np.linalg.norm(N, axis=1), 1.0, atol=1e-14)
        for row, expect in enumerate(exact_distance(surface, p)):
            if expect is not None:
                assert h[row] == pytest.approx(expect, abs=1e-12)
        if kind == "line":
            # distance to the line = norm of the two rows
            d = p - surface.point
            dist = np.linalg.norm(d - (d @ surface.direction) * surface.direction)
            assert np.linalg.norm(h) == pytest.approx(dist, abs=1e-12)
            np.testing.assert_allclose(N @ surface.direction, 0.0, atol=1e-14)
        # gradient and Hessian term against central differences of h
        eps = 1e-6
        for e in np.eye(3):
            fd = (surface.evaluate(p + eps * e, pdot).h - surface.evaluate(p - eps * e, pdot).h) / (
                2 * eps
            )
            np.testing.assert_allclose(N @ e, fd, atol=1e-8)
        dN = (
            surface.evaluate(p + eps * pdot, pdot).N - surface.evaluate(p - eps * pdot, pdot).N
        ) / (2 * eps)
        np.testing.assert_allclose(Hp, dN, atol=1e-7)
        # a step of -h along the gradient lands on a distance surface (one row at a time)
        if kind in ("plane", "sphere", "cylinder"):
            assert surface.evaluate(p - h[0] * N[0], pdot).h[0] == pytest.approx(0.0, abs=1e-12)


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
    assert cs.row_labels == ["tool0:plane", "wrist_1_link:sphere"]
    phi, J, gamma = cs.evaluate(qa, np.ones(6))
    p_wrist = frame_position(robot, "wrist_1_link", qa)
    assert phi[0] == pytest.approx(0.0, abs=1e-12)
    assert phi[1] == pytest.approx(np.linalg.norm(p_wrist) - 0.2, abs=1e-12)
    assert J.shape == (2, 6) and gamma.shape == (2,)
    # each constraint alone gives the same rows
    single = ConstraintSet(robot, [FrameConstraint("wrist_1_link", Sphere([0, 0, 0], 0.2))])
    np.testing.assert_allclose(single.evaluate(qa, np.ones(6)).J, J[1:], atol=1e-15)


def test_surface_normals_are_refused_when_singular():
    from constrained_control import InvalidConstraint

    s = Sphere([0, 0, 0], 0.5)
    with pytest.raises(InvalidConstraint, match="centre"):
        s.evaluate(np.zeros(3), np.zeros(3))
    c = Cylinder([0, 0, 0], [0, 0, 1], 0.5)
    with pytest.raises(InvalidConstraint, match="axis"):
        c.evaluate(np.array([0, 0, 3.0]), np.zeros(3))
