"""Robot layer: URDF and example-robot-data loading, locking, gravity, geometry."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from constrained_control import load_robot
from constrained_control.robot import available_example_robots, example_robots_dir

from conftest import ROBOTS


def test_example_robots_found_without_loaders_package():
    robots = available_example_robots()
    for name in ("ur5", "panda", "double_pendulum"):
        assert robots[name].is_file()
    assert example_robots_dir().name == "robots"


def test_ur5_by_name():
    r = load_robot(example="ur5")
    assert r.nv == 6 and r.nq == 6
    assert "tool0" in r.frame_names
    assert r.joint_names[0] == "shoulder_pan_joint"


def test_panda_fingers_locked():
    full = load_robot(example="panda")
    locked = load_robot(
        example="panda", locked_joints=["panda_finger_joint1", "panda_finger_joint2"]
    )
    assert full.nv == 9 and locked.nv == 7
    assert "panda_hand_tcp" in locked.frame_names
    assert locked.locked_joints == ("panda_finger_joint1", "panda_finger_joint2")
    # locking does not change the arm's inertia at a configuration (fingers at zero)
    q = np.array([0.1, -0.3, 0.2, -2.2, 0.1, 2.0, 0.785])
    qf = np.concatenate([q, [0.0, 0.0]])
    Mf = pin.crba(full.model, full.model.createData(), qf)
    Ml = pin.crba(locked.model, locked.model.createData(), q)
    np.testing.assert_allclose(Ml, Mf[:7, :7], atol=1e-12)


def test_gravity_override():
    r = load_robot(example="ur5", gravity=[0.0, 0.0, -1.62])
    np.testing.assert_array_equal(r.model.gravity.linear, [0.0, 0.0, -1.62])
    G = pin.computeGeneralizedGravity(r.model, r.model.createData(), np.zeros(6))
    G_earth = pin.computeGeneralizedGravity(
        load_robot(example="ur5").model, load_robot(example="ur5").model.createData(), np.zeros(6)
    )
    np.testing.assert_allclose(G, G_earth * 1.62 / 9.81, atol=1e-12)


def test_relative_urdf_path_is_taken_relative_to_base_dir(tmp_path: Path):
    shutil.copy(ROBOTS / "two_link" / "two_link.urdf", tmp_path / "arm.urdf")
    r = load_robot("arm.urdf", base_dir=tmp_path)
    assert r.urdf_path == tmp_path / "arm.urdf"
    assert r.joint_names == ["shoulder", "elbow"]


def test_visual_geometry_with_package_meshes():
    r = load_robot(example="ur5")
    geoms = r.visual_model.geometryObjects
    assert len(geoms) >= 6
    for g in geoms:
        assert Path(g.meshPath).is_file(), g.meshPath  # package:// resolved to a real file


def test_visual_geometry_after_locking_and_primitives(two_link):
    kinds = sorted(type(g.geometry).__name__ for g in two_link.visual_model.geometryObjects)
    assert kinds == ["Box", "Cylinder", "Cylinder", "Sphere"]
    locked = load_robot(
        example="panda", locked_joints=["panda_finger_joint1", "panda_finger_joint2"]
    )
    gm = locked.visual_model
    assert max(g.parentJoint for g in gm.geometryObjects) <= locked.model.njoints - 1


def test_continuous_joint_locked_loads(tmp_path: Path):
    urdf = tmp_path / "c.urdf"
    urdf.write_text(
        """<robot name="c">
  <link name="a"/>
  <link name="b"><inertial><mass value="1"/>
    <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <link name="c"><inertial><mass value="1"/>
    <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <joint name="spin" type="continuous"><parent link="a"/><child link="b"/>
    <axis xyz="0 0 1"/></joint>
  <joint name="hinge" type="revolute"><parent link="b"/><child link="c"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"""
    )
    r = load_robot(urdf, locked_joints=["spin"])
    assert r.joint_names == ["hinge"] and r.nq == r.nv == 1


@pytest.mark.parametrize("name", ["double_pendulum", "double_pendulum_simple"])
def test_other_example_robots_load(name):
    r = load_robot(example=name)
    assert r.nq == r.nv >= 2
