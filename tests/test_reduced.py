"""Reduced dynamics on the manifold, checked by finite differences and a full-space KKT solve.

For the UR5 and the Panda (fingers locked) and every surface kind, at 20 seeded points of
the manifold: Φ after ``project``; J and γ against finite differences (with ``pin.integrate``);
J T2 = 0; ∂Ω/∂q2 and Ṫ2 against finite differences along the manifold; Property 3
(Ṁ2* − 2C2* skew); ``forward`` against the KKT system and, for ``point``, against
``pin.constraintDynamics``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from constrained_control.reduced import ReducedDynamics, choose_partition
from constrained_control.verify import (
    manifold_neighbours,
    relative_error,
    skew_residual,
    solve_kkt,
    tangent_velocity,
)

from conftest import SURFACE_KINDS, make_dynamics, phi_second_difference

N_POINTS = 20


def manifold_points(dyn: ReducedDynamics, qa: np.ndarray, seed: int):
    """Yield (q, v, xdot2) at N_POINTS seeded points with the partition frozen at each."""
    rng = np.random.default_rng(seed)
    model = dyn.robot.model
    count = 0
    while count < N_POINTS:
        q_guess = pin.integrate(model, qa, 0.15 * rng.normal(size=model.nv))
        dyn.partition = None
        q = dyn.project(q_guess)
        _, J = dyn.constraint.compute_jacobian(q)
        dyn.partition = dataclasses.replace(
            choose_partition(J, dyn.robot.joint_names_v), fixed=True
        )
        xdot2 = rng.normal(size=dyn.n - dyn.m)
        yield q, tangent_velocity(dyn, q, xdot2), xdot2
        count += 1


def central(f, h):
    return (f(h) - f(-h)) / (2 * h)


def check_motion_and_forward(dyn, q, v, xdot2, t, rng):
    """At a manifold state with its terms t = dyn.compute(q, v): q̈ = T2 ẍ2 + Ṫ2 ẋ2 keeps Φ̈ =
    J q̈ + γ = 0; Property 3 (Ṁ2* − 2C2* skew-symmetric, Ṁ2* by differences along the manifold);
    forward() against the independent full-space KKT solve and Pinocchio's constrained forward
    dynamics with the same J and γ. Returns (τ, forward's result) for further checks."""
    model = dyn.robot.model
    qdd = t.T2 @ rng.normal(size=dyn.n - dyn.m) + t.dT2 @ xdot2
    assert np.max(np.abs(t.constraint.J @ qdd + t.constraint.gamma)) <= 1e-10 * (
        1 + np.abs(qdd).max()
    )
    assert skew_residual(dyn, q, xdot2) <= 1e-6
    tau = rng.normal(size=model.nv) * 5 + t.G
    fwd = dyn.forward(q, v, tau)
    kkt = solve_kkt(model, q, v, tau, t.constraint.J, t.constraint.gamma)
    assert relative_error(fwd.qdd, kkt.qdd) <= 1e-9
    assert relative_error(fwd.lam, kkt.lam) <= 1e-9
    data = model.createData()
    a = pin.forwardDynamics(model, data, q, v, tau, t.constraint.J, t.constraint.gamma)
    assert relative_error(fwd.qdd, a) <= 1e-9
    return tau, fwd


@pytest.mark.parametrize("kind", SURFACE_KINDS)
def test_reduced_terms_on_manifold(arm, kind):
    robot, frame, qa = arm
    cs, dyn = make_dynamics(robot, frame, kind, qa, seed=7)
    model = robot.model
    checked = 0
    for q, v, xdot2 in manifold_points(dyn, qa, seed=11):
        t = dyn.compute(q, v)
        f, p = list(t.partition.force), list(t.partition.position)

        # On the manifold after project.
        assert np.max(np.abs(t.constraint.phi)) <= 1e-12

        # J against central differences of Φ along every joint (on the Lie group).
        h = 1e-6
        J_fd = np.column_stack(
            [
                central(lambda s, e=e: cs.compute_phi(pin.integrate(model, q, s * e)), h)
                for e in np.eye(model.nv)
            ]
        )
        assert np.max(np.abs(J_fd - t.constraint.J)) <= 1e-8

        # γ = J̇ v against the central difference of J(q(t)) v and of Φ(q(t)) twice.
        dJv = central(lambda s: cs.compute_jacobian(pin.integrate(model, q, s * v))[1] @ v, h)
        assert relative_error(t.constraint.gamma, dJv) <= 1e-6
        phi_dd = phi_second_difference(cs, model, q, v)
        assert relative_error(t.constraint.gamma, phi_dd) <= 1e-5
        # J̇ itself (not only J̇ v) against the difference of J along v.
        dJ = central(lambda s: cs.compute_jacobian(pin.integrate(model, q, s * v))[1], h)
        assert relative_error(t.constraint.Jdot, dJ) <= 1e-6

        # T2 spans the tangent space: J T2 = 0, and its q2 rows are the identity.
        assert np.max(np.abs(t.constraint.J @ t.T2)) <= 1e-12 * (1 + np.abs(t.T2).max())
        np.testing.assert_array_equal(t.T2[p], np.eye(len(p)))

        # ∂Ω/∂q2 against differences of Newton solves Ω(q2 ± h e_j).
        h = 1e-5
        for j in range(len(p)):
            e = np.zeros(len(p))
            e[j] = 1.0
            qp, qm = manifold_neighbours(dyn, q, e, h)
            np.testing.assert_allclose(
                (qp[f] - qm[f]) / (2 * h), t.dOmega[:, j], atol=1e-6, rtol=1e-6
            )

        # Ṫ2 against the difference of T2 along the manifold curve x2 + s ẋ2.
        qp, qm = manifold_neighbours(dyn, q, xdot2, h)
        dT2_fd = (dyn.compute(qp).T2 - dyn.compute(qm).T2) / (2 * h)
        assert relative_error(t.dT2, dT2_fd) <= 1e-6
        # ... and q̈ = T2 ẍ2 + Ṫ2 ẋ2 is what keeps Φ̈ = J q̈ + γ = 0.
        rng = np.random.default_rng(checked)
        tau, fwd = check_motion_and_forward(dyn, q, v, xdot2, t, rng)

        if kind == "point":
            qdd_pin, lam_pin = point_contact_dynamics(dyn, q, v, tau)
            assert relative_error(fwd.qdd, qdd_pin) <= 1e-9
            assert relative_error(fwd.lam, lam_pin) <= 1e-9
        checked += 1
    assert checked == N_POINTS


def point_contact_dynamics(dyn: ReducedDynamics, q, v, tau):
    """pin.constraintDynamics with a CONTACT_3D constraint between the frame and the world."""
    model = dyn.robot.model
    (c,) = dyn.constraint.constraints
    fr = model.frames[model.getFrameId(c.frame)]
    cm = pin.RigidConstraintModel(
        pin.ContactType.CONTACT_3D,
        model,
        fr.parentJoint,
        fr.placement,
        0,
        pin.SE3(np.eye(3), c.surface.point),
        pin.LOCAL_WORLD_ALIGNED,
    )
    cms = pin.StdVec_RigidConstraintModel()
    cms.append(cm)
    cds = pin.StdVec_RigidConstraintData()
    cds.append(cm.createData())
    data = model.createData()
    pin.initConstraintDynamics(model, data, cms, cds)
    settings = pin.ProximalSettings(1e-14, 1e-12, 20)
    qdd = pin.constraintDynamics(model, data, q, v, tau, cms, cds, settings)
    return qdd.copy(), data.lambda_c.copy()


def test_lambda_is_the_normal_force_in_newtons(two_link):
    """With a unit-gradient row, Jᵀλ is the joint torque of a force λ n at the frame."""
    from constrained_control import ConstraintSet, FrameConstraint, Plane

    robot = two_link
    q = np.array([-1.0, 1.2])
    p0 = robot.model.createData()
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    tip = robot.model.getFrameId("tip")
    p0 = data.oMf[tip].translation.copy()
    n = np.array([1.0, 0.0, 1.0]) / np.sqrt(2)
    cs = ConstraintSet(robot, [FrameConstraint("tip", Plane(p0, n))])
    dyn = ReducedDynamics(robot, cs)
    t = dyn.compute(q)
    lam = dyn.forward_from_terms(t, np.zeros(2)).lam
    pin.computeJointJacobians(robot.model, data, q)
    Jp = pin.getFrameJacobian(robot.model, data, tip, pin.LOCAL_WORLD_ALIGNED)[:3]
    force = lam[0] * n  # [N] on the robot at the tip, along the plane's normal
    np.testing.assert_allclose(Jp.T @ force, t.constraint.J.T @ lam, atol=1e-12)
    # the robot at rest, limp: the plane holds it, so M q̈ + G = Jᵀλ with Φ̈ = 0
    qdd = dyn.forward_from_terms(t, np.zeros(2)).qdd
    np.testing.assert_allclose(t.M @ qdd + t.G, Jp.T @ force, atol=1e-10)


def test_project_moves_all_joints_when_q2_admits_no_solution(two_link):
    """Far from the circle, Ω(q2) alone has no solution: project falls back to least squares."""
    from constrained_control import ConstraintSet, Cylinder, FrameConstraint

    cs = ConstraintSet(two_link, [FrameConstraint("tip", Cylinder([0.3, 0, 0.0], [0, 1, 0], 1.9))])
    dyn = ReducedDynamics(two_link, cs)
    q = dyn.project(np.array([-1.5, 0.0]))
    assert np.max(np.abs(cs.compute_phi(q))) <= 1e-12


def test_automatic_repartition_along_a_motion(two_link):
    """On a plane the best force coordinate changes along a motion: re-chosen and reported."""
    from constrained_control import ConstraintSet, FrameConstraint, Plane
    from constrained_control.reduced import RepartitionWarning

    # tip on the vertical plane x = 1.2: moving the shoulder from -1.2 to +1.2
    cs = ConstraintSet(two_link, [FrameConstraint("tip", Plane([1.2, 0, 0], [1, 0, 0]))])
    dyn = ReducedDynamics(two_link, cs)
    q = dyn.project(np.array([-1.2, 1.5]))
    first = dyn.ensure_partition(q).force_names
    with pytest.warns(RepartitionWarning):
        for _ in range(300):
            t = dyn.compute(q)
            # walk up the plane (tip height increasing) along the current tangent
            tangent = t.T2[:, 0] / np.linalg.norm(t.T2[:, 0])
            height_rate = np.cos(q[0]) * tangent[0] + np.cos(q.sum()) * tangent.sum()
            tangent = tangent if height_rate > 0 else -tangent
            q = dyn.project(q + 0.005 * tangent)
    assert dyn.repartitions, "expected at least one automatic re-partition"
    ev = dyn.repartitions[0]
    assert list(ev.old) == first and ev.new != ev.old
    assert ev.cond_after < ev.cond_before
    # a fixed partition is never changed
    fixed = ReducedDynamics(two_link, cs, force_coordinates=first)
    fixed.compute(dyn.project(np.array([-1.2, 1.5])))
    assert fixed.repartitions == []


def test_forward_refuses_a_configuration_off_the_manifold(arm) -> None:
    """|Φ(q)| above MANIFOLD_TOLERANCE (1e-9 m): forward and compute raise StateError naming
    |Φ| and the fix; 1e-11 m off passes; off_manifold=True evaluates anyway, and there the
    reduced forward still equals the full-space KKT solve with J(q), γ(q, v) (the same
    formulas, at a q no constrained state has)."""
    from constrained_control.errors import StateError
    from constrained_control.reduced import MANIFOLD_TOLERANCE

    robot, frame, qa = arm
    cs, dyn = make_dynamics(robot, frame, "sphere", qa, seed=3)
    q, v, _ = next(manifold_points(dyn, qa, seed=5))
    part = dyn.partition
    assert part is not None
    tau = np.random.default_rng(1).normal(size=dyn.n)
    for offset, refused in ((1e-11, False), (1e-6, True)):
        off = q.copy()
        off[part.f_idx[0]] += offset / max(abs(dyn.compute(q).J1[0, 0]), 1e-3)
        res = float(np.max(np.abs(cs.compute_phi(off))))
        assert (res > MANIFOLD_TOLERANCE) == refused
        v = dyn.project_velocity(off, v)  # tangent at off: only q's distance is tested
        if refused:
            for call in (lambda: dyn.forward(off, v, tau), lambda: dyn.compute(off, v)):
                with pytest.raises(StateError) as exc:
                    call()
                text = str(exc.value)
                assert f"|Phi(q)| = {res:.3g} m" in text and "project(q)" in text
                assert "off_manifold=True" in text
            fwd = dyn.forward(off, v, tau, off_manifold=True)
            t = dyn.compute(off, v, off_manifold=True)
            kkt = solve_kkt(robot.model, off, v, tau, t.constraint.J, t.constraint.gamma)
            assert relative_error(fwd.qdd, kkt.qdd) <= 1e-9
        else:
            dyn.forward(off, v, tau)


TOOL = (0.03, -0.02, 0.12)
TOOL_AXIS = (0.2, -0.1, 1.0)


def _rotation_constraints(robot, frame, qa, case: str):
    """The constraints of a case with rows of the frame's rotation (conftest's surfaces)."""
    from constrained_control import ConstraintSet, FrameConstraint, make_surface

    from conftest import make_tool_surface, tool_frame

    rng = np.random.default_rng(41)
    p0, R0 = tool_frame(robot, frame, qa, TOOL)
    a = np.asarray(TOOL_AXIS) / np.linalg.norm(TOOL_AXIS)
    if case.startswith("axis-"):
        surface = make_tool_surface(case[5:], p0, R0 @ a, rng)
        return ConstraintSet(robot, [FrameConstraint(frame, surface, TOOL, TOOL_AXIS)])
    if case == "orientation-full":
        o = make_surface("orientation", full=True, rpy=pin.rpy.matrixToRpy(R0))
    else:
        o = make_surface("orientation", axis=[1.0, 0.0, 0.0], direction=R0[:, 0])
    plane = make_tool_surface("plane", p0, R0 @ a, rng)
    return ConstraintSet(robot, [FrameConstraint(frame, plane, TOOL), FrameConstraint(frame, o)])


@pytest.mark.parametrize(
    "case", ["axis-plane", "axis-sphere", "axis-cylinder", "axis-ellipsoid", "orientation-full"]
)
def test_reduced_terms_with_rows_of_the_rotation(arm, case):
    """A tool axis (on each kind with a normal) or an orientation with a tool point, UR5 and
    Panda: on the manifold after project; J T2 = 0; Ṫ2 by differences along the manifold;
    q̈ = T2 ẍ2 + Ṫ2 ẋ2 keeps Φ̈ = 0; Property 3; forward against the full-space KKT solve and
    Pinocchio's constrained forward dynamics."""
    robot, frame, qa = arm
    cs = _rotation_constraints(robot, frame, qa, case)
    dyn = ReducedDynamics(robot, cs)
    rng = np.random.default_rng(42)
    for count, (q, v, xdot2) in enumerate(manifold_points(dyn, qa, seed=43)):
        if count == 6:
            break
        t = dyn.compute(q, v)
        assert np.max(np.abs(t.constraint.phi)) <= 1e-12
        assert np.max(np.abs(t.constraint.J @ t.T2)) <= 1e-12 * (1 + np.abs(t.T2).max())
        h = 1e-5
        qp, qm = manifold_neighbours(dyn, q, xdot2, h)
        dT2_fd = (dyn.compute(qp).T2 - dyn.compute(qm).T2) / (2 * h)
        assert relative_error(t.dT2, dT2_fd) <= 1e-6
        check_motion_and_forward(dyn, q, v, xdot2, t, rng)
