"""Scenario specs: the shipped specs load, inspect cleanly, and the Python API matches."""

from __future__ import annotations

import numpy as np
import pytest

from constrained_control import (
    ConstraintSet,
    FrameConstraint,
    ReducedDynamics,
    Scenario,
    Sphere,
    load_robot,
    load_scenario,
)
from constrained_control.inspection import inspect_scenario

from conftest import ROBOTS

SPECS = {
    "two_link/paper.toml": (2, 1, ["elbow"]),
    "ur5_sphere.toml": (6, 1, None),
    "panda_plane.toml": (7, 1, None),
    "ur5_line.toml": (6, 2, None),
}


@pytest.mark.parametrize("name", sorted(SPECS))
def test_shipped_specs_load_and_inspect(name):
    nv, m, force = SPECS[name]
    s = load_scenario(ROBOTS / name)
    assert s.robot.nv == nv and s.constraint.m == m
    if force:
        assert s.dynamics.partition.force_names == force
    report = inspect_scenario(s)
    assert report.phi_max <= 1e-12
    assert report.kkt_qdd_error <= 1e-9 and report.kkt_lambda_error <= 1e-9
    assert report.skew_residual <= 1e-6
    assert len(report.M2_eigenvalues) == nv - m and min(report.M2_eigenvalues) > 0
    assert np.isfinite(report.cond_J1) and report.cond_J1 >= 1.0
    text = report.format()
    for word in ("partition", "cond(J1)", "eig(M2*)", "skew", "KKT"):
        assert word in text


def test_public_api_from_a_file():
    s = load_scenario(ROBOTS / "ur5_sphere.toml")
    phi, J, gamma = s.constraint.evaluate(s.q0, np.zeros(6))
    assert phi.shape == (1,) and J.shape == (1, 6) and gamma.shape == (1,)
    q = s.dynamics.project(s.q0 + 0.05)
    assert abs(s.constraint.evaluate(q).phi[0]) <= 1e-12
    v = s.dynamics.project_velocity(q, np.ones(6))
    qdd, lam = s.dynamics.forward(q, v, np.zeros(6))
    assert qdd.shape == (6,) and lam.shape == (1,)
    assert s.robot.model.nq == 6


def test_same_objects_without_a_file():
    """The spec and the Python constructors build the same model and the same answers."""
    s = load_scenario(ROBOTS / "ur5_sphere.toml")
    robot = load_robot(example="ur5")
    cs = ConstraintSet(robot, [FrameConstraint("tool0", Sphere([0.30, 0.10, 0.30], 0.35))])
    dyn = ReducedDynamics(robot, cs)
    q = dyn.project(np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0]))
    np.testing.assert_allclose(q, s.q0, atol=1e-12)
    v = dyn.project_velocity(q, np.arange(6.0))
    tau = np.linspace(-1, 1, 6)
    a, b = dyn.forward(q, v, tau), s.dynamics.forward(q, v, tau)
    np.testing.assert_allclose(a.qdd, b.qdd, atol=1e-12)
    np.testing.assert_allclose(a.lam, b.lam, atol=1e-12)


def test_from_dict(tmp_path):
    s = Scenario.from_dict(
        {
            "robot": {"urdf": str(ROBOTS / "two_link" / "two_link.urdf"), "gravity": [0, 0, -9.8]},
            "constraint": [
                {
                    "frame": "tip",
                    "surface": "cylinder",
                    "center": [0.0, 0.0, 0.0],
                    "axis": [0.0, 1.0, 0.0],
                    "radius": 1.2,
                }
            ],
            "initial": {"joints": {"shoulder": -1.0, "elbow": 1.5}},
        }
    )
    assert s.q0[0] == -1.0  # q2 (shoulder, chosen by QR) held, q1 (elbow) solved
    assert s.dynamics.partition.force_names == ["elbow"]
    assert abs(s.constraint.evaluate(s.q0).phi[0]) <= 1e-12


def test_tool_point_and_axis_keys_reach_the_constraint():
    """``offset`` and ``axis`` of a [[constraint]] become the FrameConstraint's tool point and
    axis; on a cylinder ``axis`` stays the cylinder's and the tool axis is ``tool_axis``."""
    import pinocchio as pin

    from conftest import ARMS, tool_frame

    example, _, frame, qa = ARMS["ur5"]
    robot = load_robot(example=example)
    offset = [0.0, 0.02, 0.1]
    p0, R0 = tool_frame(robot, frame, qa, offset)
    z = R0[:, 2]
    base = {"robot": {"example": "ur5"}, "initial": {"q": qa.tolist()}}
    plane = {"frame": frame, "surface": "plane", "point": p0.tolist(), "normal": (-z).tolist()}
    s = Scenario.from_dict({**base, "constraint": [{**plane, "offset": offset, "axis": [0, 0, 2]}]})
    (c,) = s.constraint.constraints
    assert c.offset == tuple(offset) and c.axis == (0.0, 0.0, 1.0) and s.constraint.m == 3
    np.testing.assert_allclose(s.q0, qa, atol=1e-9)  # aligned already: projection stays
    # the cylinder keeps its own axis; tool_axis is the tool's
    axis = np.cross(z, [1.0, 0.0, 0.0])
    cyl = {"frame": frame, "surface": "cylinder", "center": (p0 + 0.3 * z).tolist(),
           "axis": axis.tolist(), "radius": 0.3, "offset": offset}  # fmt: skip
    s = Scenario.from_dict({**base, "constraint": [{**cyl, "tool_axis": [0.0, 0.0, 1.0]}]})
    (c,) = s.constraint.constraints
    np.testing.assert_allclose(c.surface.axis, axis / np.linalg.norm(axis), atol=1e-15)
    assert c.axis == (0.0, 0.0, 1.0) and s.constraint.m == 3
    s = Scenario.from_dict({**base, "constraint": [cyl]})
    assert s.constraint.constraints[0].axis is None and s.constraint.m == 1
    # an orientation: its own axis and direction, 2 rows; full: 3 rows
    rpy = pin.rpy.matrixToRpy(R0).tolist()
    full = {"frame": frame, "surface": "orientation", "full": True, "rpy": rpy}
    s = Scenario.from_dict({**base, "constraint": [{**plane, "offset": offset}, full]})
    assert s.constraint.m == 4 and s.constraint.row_units == ["N", "N m", "N m", "N m"]
    np.testing.assert_allclose(s.constraint.compute_phi(s.q0), 0.0, atol=1e-12)
