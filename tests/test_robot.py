"""Robot layer: URDF and example-robot-data loading, locking, gravity, geometry."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from constrained_control import load_robot
from constrained_control.robot import (
    available_example_robots,
    example_robots_dir,
    resolve_example_robot,
)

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
    # the full model has the mimic finger as a joint of its own, which load_robot refuses
    path, _ = resolve_example_robot("panda")
    full = pin.buildModelFromUrdf(str(path))
    locked = load_robot(
        example="panda", locked_joints=["panda_finger_joint1", "panda_finger_joint2"]
    )
    assert full.nv == 9 and locked.nv == 7
    assert "panda_hand_tcp" in locked.frame_names
    assert locked.locked_joints == ("panda_finger_joint1", "panda_finger_joint2")
    # locking does not change the arm's inertia at a configuration (fingers at zero)
    q = np.array([0.1, -0.3, 0.2, -2.2, 0.1, 2.0, 0.785])
    qf = np.concatenate([q, [0.0, 0.0]])
    Mf = pin.crba(full, full.createData(), qf)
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


# ------------------------------------------------------------------ locking at a value
def test_joint_locked_at_a_value_reaches_the_model():
    """The UR5 with its wrist joints locked at values: the reduced model's tool0 placement at
    the free joints' q equals forward kinematics of the full model with the locked values put
    in (and differs from locking at zero, so the value is not ignored)."""
    values = {"wrist_2_joint": -1.1, "wrist_3_joint": 0.7}
    robot = load_robot(example="ur5", locked_joints=values)
    zero = load_robot(example="ur5", locked_joints=list(values))
    full = load_robot(example="ur5")
    assert robot.nv == 4 and robot.locked == values and zero.locked == dict.fromkeys(values, 0.0)
    q = np.array([0.3, -1.2, 1.5, -1.9])
    qf = np.concatenate([q, [-1.1, 0.7]])  # the UR5's joints in order: the wrists last

    def tool(model: pin.Model, qq: np.ndarray) -> pin.SE3:
        data = model.createData()
        pin.framesForwardKinematics(model, data, qq)
        return data.oMf[model.getFrameId("tool0")]

    want = tool(full.model, qf)
    got = tool(robot.model, q)
    np.testing.assert_allclose(got.homogeneous, want.homogeneous, atol=1e-12)
    assert np.linalg.norm(tool(zero.model, q).translation - want.translation) > 1e-2
    # the mass matrix of the free joints too
    Mf = pin.crba(full.model, full.model.createData(), qf)
    Ml = pin.crba(robot.model, robot.model.createData(), q)
    np.testing.assert_allclose(np.triu(Ml), np.triu(Mf[:4, :4]), atol=1e-12)


def test_locked_value_from_the_spec_reaches_the_truth_plant():
    """``locked_joints = { name = value }`` in a spec: the nominal model and the truth plant's
    (rebuilt from the perturbed URDF text) hold the joint at the same value."""
    from constrained_control.experiment import build_experiment
    from constrained_control.scenario import Scenario

    spec = {
        "robot": {"example": "ur5", "locked_joints": {"wrist_3_joint": 0.9}},
        "constraint": [
            {"frame": "tool0", "surface": "line", "point": [0.5, 0.1, 0.3],
             "direction": [0.0, 1.0, 0.0]},
        ],
        "initial": {"q": [0.0, -1.2, 1.5, -1.9, -1.57]},
        "simulation": {"duration": 0.01},
    }  # fmt: skip
    scenario = Scenario.from_dict(spec)
    exp = build_experiment(scenario)
    q = scenario.q0
    frames = []
    for model in (scenario.robot.model, exp.plant.robot.model):
        data = model.createData()
        pin.framesForwardKinematics(model, data, q)
        frames.append(data.oMf[model.getFrameId("tool0")].homogeneous.copy())
    np.testing.assert_allclose(frames[0], frames[1], atol=1e-12)
    assert exp.plant.robot.locked == {"wrist_3_joint": 0.9}


@pytest.mark.parametrize(
    ("locked", "needle"),
    [
        ({"wrist_3_joint": float("nan")}, "finite"),
        ({"elbow_joint": 4.0}, "outside its position limits [-3.14159, 3.14159]"),
        ({"no_such_joint": 0.1}, "no_such_joint"),
        ({"wrist_3_joint": "x"}, "mapping"),
    ],
)
def test_bad_locked_values_are_refused_in_one_line(locked, needle):
    from constrained_control.errors import ConstrainedControlError

    with pytest.raises(ConstrainedControlError) as info:
        load_robot(example="ur5", locked_joints=locked)
    message = str(info.value)
    assert needle in message and "\n" not in message


# ------------------------------------------------------------------------ joint limits
LIMITS_URDF = """<robot name="lim">
  <link name="base"/>
  <link name="a"><inertial><mass value="1"/><origin xyz="0.5 0 0"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="b"><inertial><mass value="1"/><origin xyz="0.5 0 0"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="c"><inertial><mass value="1"/><origin xyz="0.5 0 0"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="given" type="revolute"><parent link="base"/><child link="a"/>
    <axis xyz="0 0 1"/><limit lower="-1.5" upper="2.0" effort="30" velocity="3"/></joint>
  <joint name="zero" type="revolute"><parent link="a"/><child link="b"/>
    <origin xyz="1 0 0"/><axis xyz="0 0 1"/><limit effort="0" velocity="0"/></joint>
  <joint name="slide" type="prismatic"><parent link="b"/><child link="c"/>
    <origin xyz="1 0 0"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0" effort="0" velocity="0"/></joint>
</robot>"""


def test_zero_or_absent_limits_are_no_limits():
    """A URDF's absent or zero limits (Pinocchio reads them as 0): no position range, no
    velocity limit, no saturation (inf); given ones are kept."""
    from constrained_control.robot import robot_from_urdf_text

    robot = robot_from_urdf_text(LIMITS_URDF)
    lim = robot.limits
    inf = np.inf
    np.testing.assert_array_equal(lim.lower, [-1.5, -inf, -inf])
    np.testing.assert_array_equal(lim.upper, [2.0, inf, inf])
    np.testing.assert_array_equal(lim.velocity, [3.0, inf, inf])
    np.testing.assert_array_equal(lim.effort, [30.0, inf, inf])
    assert lim.any
    assert not robot_from_urdf_text(LIMITS_URDF).limits.none(3).any


def test_shipped_robot_limits_are_read():
    lim = load_robot(example="ur5").limits
    np.testing.assert_allclose(lim.effort, [150, 150, 150, 28, 28, 28])
    np.testing.assert_allclose(lim.upper[2], np.pi)
    two = load_robot(ROBOTS / "two_link" / "two_link.urdf").limits
    np.testing.assert_allclose(two.effort, [200, 200])
    np.testing.assert_allclose(two.lower, [-6.3, -6.3])
