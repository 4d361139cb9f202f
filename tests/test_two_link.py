"""The paper's 2-DOF arm (Section V) realised as a URDF (conventions §5), against closed forms."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from constrained_control import ConstraintSet, Cylinder, FrameConstraint, ReducedDynamics
from constrained_control.scenario import load_scenario

from conftest import ROBOTS

A0, B0, C0, G = 0.8, 0.2, 0.4, 9.8
L1 = L2 = 1.0


def closed_form(q, v, a=A0, b=B0, c=C0, g=G):
    """conventions §5 in Pinocchio order (shoulder, elbow), C the Christoffel matrix."""
    qs, qe = q
    vs, ve = v
    ce, se = np.cos(qe), np.sin(qe)
    M = np.array([[a + b + 2 * c * ce, b + c * ce], [b + c * ce, b]])
    C = np.array([[-c * se * ve, -c * se * (vs + ve)], [c * se * vs, 0.0]])
    Gv = np.array([a * g * np.cos(qs) + c * g * np.cos(qs + qe), c * g * np.cos(qs + qe)])
    return M, C, Gv


def test_urdf_matches_the_paper_nominal_model(two_link):
    rng = np.random.default_rng(0)
    model = two_link.model
    data = model.createData()
    for _ in range(50):
        q = rng.uniform(-np.pi, np.pi, 2)
        v = rng.normal(size=2) * 2
        M, C, Gv = closed_form(q, v)
        assert np.max(np.abs(pin.crba(model, data, q) - M)) <= 1e-12
        assert np.max(np.abs(pin.computeCoriolisMatrix(model, data, q, v) - C)) <= 1e-12
        assert np.max(np.abs(pin.computeGeneralizedGravity(model, data, q) - Gv)) <= 1e-12


@pytest.mark.parametrize("r", [np.sqrt(2.0), 1.2, 1.7])
def test_reduced_terms_equal_section_v(two_link, r):
    """Section V: with the elbow as force coordinate, x2 = shoulder, q10 = Ω fixed."""
    cs = ConstraintSet(two_link, [FrameConstraint("tip", Cylinder([0, 0, 0], [0, 1, 0], r))])
    dyn = ReducedDynamics(two_link, cs, force_coordinates=["elbow"])
    q10 = np.arccos((r**2 - L1**2 - L2**2) / (2 * L1 * L2))  # the paper's Ω(x2)
    rng = np.random.default_rng(1)
    for _ in range(20):
        x2, xd2 = rng.uniform(-np.pi, np.pi), rng.normal()
        q = dyn.project(np.array([x2, q10 + 0.05 * rng.normal()]))
        assert q[0] == x2  # q2 held, q1 solved
        assert q[1] == pytest.approx(q10, abs=1e-12)
        v = np.array([xd2, 0.0])
        t = dyn.compute(q, v)
        c10, s10 = np.cos(q10), np.sin(q10)
        # reduced motion equation (10)
        assert t.M2[0, 0] == pytest.approx(A0 + B0 + 2 * C0 * c10, abs=1e-12)
        assert t.C2[0, 0] == pytest.approx(0.0, abs=1e-12)
        assert t.G2[0] == pytest.approx(A0 * G * np.cos(x2) + C0 * G * np.cos(q10 + x2), abs=1e-12)
        # force equation (9): M1*, C1*, G1*
        assert t.M1[0, 0] == pytest.approx(B0 + C0 * c10, abs=1e-12)
        assert t.C1[0, 0] == pytest.approx(C0 * xd2 * s10, abs=1e-12)
        assert t.G1[0] == pytest.approx(C0 * G * np.cos(q10 + x2), abs=1e-12)
        # J: the paper's squared form has J = -2 l1 l2 sin q10; the signed distance divides
        # it by 2r, so λ here is the paper's λ times 2r and is a force in newtons.
        rho = np.sqrt(L1**2 + L2**2 + 2 * L1 * L2 * np.cos(q10))
        assert t.J1[0, 0] == pytest.approx(-2 * L1 * L2 * s10 / (2 * rho), abs=1e-12)
        np.testing.assert_allclose(t.T2[:, 0], [1.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(t.dT2, 0.0, atol=1e-12)


def test_paper_spec_loads_at_the_hanging_start():
    s = load_scenario(ROBOTS / "two_link" / "paper.toml")
    assert s.robot.joint_names == ["shoulder", "elbow"]
    np.testing.assert_allclose(s.q0, [-np.pi / 2, np.pi / 2], atol=1e-12)
    assert s.dynamics.partition.force_names == ["elbow"]
    assert s.robot.model.gravity.linear[2] == -9.8
    phi, J, gamma = s.constraint.evaluate(s.q0)
    assert abs(phi[0]) <= 1e-12
    assert J.shape == (1, 2) and gamma.shape == (1,)
