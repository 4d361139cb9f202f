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
