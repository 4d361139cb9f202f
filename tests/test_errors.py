"""Every bad input raises the specific ConstrainedControlError subclass with a one-line,
culprit-naming message (README "Errors", errors.py)."""

from __future__ import annotations

import math
import shutil
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from constrained_control import (
    ConstrainedControlError,
    ConstraintSet,
    Cylinder,
    FrameConstraint,
    FrameNotFound,
    InfeasibleConstraint,
    InvalidConstraint,
    InvalidPartition,
    JointNotFound,
    Plane,
    RankDeficientConstraint,
    ReducedDynamics,
    RobotLoadError,
    SingularPartition,
    SpecError,
    Sphere,
    StateError,
    TooManyConstraints,
    UnknownExampleRobot,
    UnsupportedModel,
    load_robot,
    load_scenario,
)

from conftest import CYL, INIT, ROBOT, billion_laughs, cylinder

REPO = Path(__file__).resolve().parents[1]
TWO_LINK_URDF = REPO / "robots" / "two_link" / "two_link.urdf"


# A URDF with a continuous (nq = 2, nv = 1) joint "spin" under the two-link arm.
CONTINUOUS_URDF = """<?xml version="1.0"?>
<robot name="spinner">
  <link name="base"/>
  <joint name="spin" type="continuous">
    <parent link="base"/>
    <child link="turntable"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="turntable">
    <inertial>
      <mass value="1.0"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>
    </inertial>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="turntable"/>
    <child link="link1"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.3" upper="6.3" effort="200" velocity="20"/>
  </joint>
  <link name="link1"/>
  <joint name="elbow" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.3" upper="6.3" effort="200" velocity="20"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.5 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="tip_joint" type="fixed">
    <parent link="link2"/>
    <child link="tip"/>
    <origin xyz="1 0 0"/>
  </joint>
  <link name="tip"/>
</robot>
"""

WRIST = """  <joint name="wrist" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.3" upper="6.3" effort="200" velocity="20"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0.5 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </link>
"""


XXE = (
    '<?xml version="1.0"?>\n'
    '<!DOCTYPE robot [ <!ENTITY secret SYSTEM "file:///etc/passwd"> ]>\n'
    '<robot name="xxe"><link name="&secret;"/></robot>\n'
)


@pytest.fixture
def spec_dir(tmp_path: Path) -> Path:
    """A folder holding a copy of the two-link URDF, for specs that say urdf = "two_link.urdf"."""
    shutil.copy(TWO_LINK_URDF, tmp_path / "two_link.urdf")
    return tmp_path


def write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


def check_message(exc: BaseException, *parts: str) -> str:
    """Assert the message is one line and contains every part; return it."""
    assert isinstance(exc, ConstrainedControlError)
    msg = str(exc)
    assert msg, "empty message"
    assert "\n" not in msg and "\r" not in msg, f"multi-line message: {msg!r}"
    for part in parts:
        assert part in msg, f"{part!r} not in message {msg!r}"
    return msg


def load_fails(path: Path, kind: type[ConstrainedControlError]) -> ConstrainedControlError:
    """Load the spec, assert it raises exactly ``kind`` naming the spec file; return the error."""
    with pytest.raises(ConstrainedControlError) as info:
        load_scenario(path)
    exc = info.value
    assert type(exc) is kind, f"expected {kind.__name__}, got {type(exc).__name__}: {exc}"
    check_message(exc, str(path))
    return exc


# --------------------------------------------------------------------------- spec file


def test_missing_spec_file(tmp_path: Path) -> None:
    path = tmp_path / "no_such_spec.toml"
    exc = load_fails(path, SpecError)
    check_message(exc, "no_such_spec.toml", "not found")
    assert exc.path == str(path)


def test_unreadable_spec_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = write(tmp_path, "locked.toml", ROBOT + CYL)

    def deny(self: Path) -> bytes:
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "read_bytes", deny)
    exc = load_fails(path, SpecError)
    check_message(exc, "Permission denied")


def test_malformed_toml(tmp_path: Path) -> None:
    path = write(tmp_path, "bad.toml", '[robot\nurdf = "two_link.urdf"\n')
    exc = load_fails(path, SpecError)
    check_message(exc, "malformed TOML", "line 1")


# --------------------------------------------------------------------------- URDF file


def test_missing_urdf_file(tmp_path: Path) -> None:
    path = write(tmp_path, "spec.toml", '[robot]\nurdf = "nowhere.urdf"\n' + CYL)
    exc = load_fails(path, RobotLoadError)
    check_message(exc, str(tmp_path / "nowhere.urdf"), "not found")
    assert Path(exc.path) == tmp_path / "nowhere.urdf"


def test_malformed_urdf_xml(tmp_path: Path) -> None:
    write(tmp_path, "broken.urdf", '<robot name="x"><link name="a"></robot>\n')
    path = write(tmp_path, "spec.toml", '[robot]\nurdf = "broken.urdf"\n' + CYL)
    exc = load_fails(path, RobotLoadError)
    check_message(exc, str(tmp_path / "broken.urdf"), "malformed XML", "line 1")


@pytest.mark.parametrize("text", [billion_laughs(), XXE], ids=["billion_laughs", "external_entity"])
def test_urdf_entity_declarations_refused_quickly(tmp_path: Path, text: str) -> None:
    urdf = write(tmp_path, "bomb.urdf", text)
    path = write(tmp_path, "spec.toml", '[robot]\nurdf = "bomb.urdf"\n' + CYL)
    tracemalloc.start()
    start = time.perf_counter()
    try:
        exc = load_fails(path, RobotLoadError)
        elapsed = time.perf_counter() - start
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    check_message(exc, str(urdf), "DOCTYPE", "line 2")
    assert elapsed < 3.0, f"took {elapsed:.1f} s"
    assert peak < 20_000_000, f"peak Python allocation {peak} bytes"


def test_urdf_root_not_robot(tmp_path: Path) -> None:
    urdf = write(tmp_path, "model.urdf", '<?xml version="1.0"?>\n<sdf><model name="m"/></sdf>\n')
    path = write(tmp_path, "spec.toml", '[robot]\nurdf = "model.urdf"\n' + CYL)
    exc = load_fails(path, RobotLoadError)
    check_message(exc, str(urdf), "<sdf>", "<robot>")


def test_unknown_example_robot(tmp_path: Path) -> None:
    path = write(tmp_path, "spec.toml", '[robot]\nexample = "ur55"\n' + CYL)
    exc = load_fails(path, UnknownExampleRobot)
    assert isinstance(exc, UnknownExampleRobot)
    msg = check_message(exc, "'ur55'")
    assert exc.name == "ur55"
    assert {"ur5", "panda"} <= set(exc.available)
    assert "ur55" not in exc.available
    listed = msg.split("choose one of:")[1].replace(" ", "").split(",")
    assert "ur5" in listed and "panda" in listed


# --------------------------------------------------------------------------- names


def test_unknown_frame(spec_dir: Path) -> None:
    path = write(spec_dir, "spec.toml", ROBOT + cylinder(frame="tipp") + INIT)
    exc = load_fails(path, FrameNotFound)
    assert isinstance(exc, FrameNotFound)
    msg = check_message(exc, "'tipp'", "[[constraint]] #1", "valid frames")
    assert exc.name == "tipp"
    assert {"tip", "link2", "base"} <= set(exc.valid)
    assert "tip" in msg.split("valid frames:")[1].replace(" ", "").split(",")


def test_unknown_locked_joint(spec_dir: Path) -> None:
    text = '[robot]\nurdf = "two_link.urdf"\nlocked_joints = ["wrist"]\n' + CYL + INIT
    exc = load_fails(write(spec_dir, "spec.toml", text), JointNotFound)
    assert isinstance(exc, JointNotFound)
    check_message(exc, "'wrist'", "[robot]", "shoulder", "elbow")
    assert exc.name == "wrist"
    assert exc.valid == ["shoulder", "elbow"]


def test_unknown_force_coordinate(spec_dir: Path) -> None:
    text = ROBOT + CYL + '[partition]\nforce_coordinates = ["knee"]\n' + INIT
    exc = load_fails(write(spec_dir, "spec.toml", text), JointNotFound)
    assert isinstance(exc, JointNotFound)
    check_message(exc, "'knee'", "[partition]", "shoulder", "elbow")
    assert exc.valid == ["shoulder", "elbow"]


def test_unknown_initial_joint(spec_dir: Path) -> None:
    text = ROBOT + CYL + "[initial]\njoints = { shouldr = -1.0 }\n"
    exc = load_fails(write(spec_dir, "spec.toml", text), JointNotFound)
    check_message(exc, "'shouldr'", "[initial]", "shoulder")


# --------------------------------------------------------------------------- spec content

PLANE_ZERO_NORMAL = (
    '[[constraint]]\nframe = "tip"\nsurface = "plane"\n'
    "point = [0.0, 0.0, 0.0]\nnormal = [0.0, 0.0, 0.0]\n"
)

SPEC_CASES = [
    pytest.param(
        ROBOT + CYL.replace('"cylinder"', '"torus"'),
        ["[[constraint]] #1", "unknown surface", "'torus'", "cylinder"],
        id="unknown_surface",
    ),
    pytest.param(
        ROBOT + 'urdff = "two_link.urdf"\n' + CYL,
        ["[robot]", "unknown key 'urdff'", "did you mean 'urdf'"],
        id="unknown_key_robot",
    ),
    pytest.param(
        ROBOT + CYL.replace("radius", "radus"),
        ["[[constraint]] #1", "'radus'", "did you mean 'radius'"],
        id="unknown_key_constraint",
    ),
    pytest.param(
        ROBOT + CYL + "[task]\nduration = 1.0\n",
        ["unknown table or key 'task'", "robot", "constraint"],
        id="unknown_table",
    ),
    pytest.param(
        ROBOT + cylinder(radius='"big"'),
        ["[[constraint]] #1", "key 'radius'", "'big'"],
        id="wrong_type",
    ),
    pytest.param(
        ROBOT + CYL.replace("center = [0.0, 0.0, 0.0]", "center = [0.0, 0.0]"),
        ["[[constraint]] #1", "key 'center'", "3 items", "[0.0, 0.0]"],
        id="wrong_vector_length",
    ),
    pytest.param(
        ROBOT + cylinder(radius="nan"),
        ["[[constraint]] #1", "key 'radius'", "finite", "nan"],
        id="nan",
    ),
    pytest.param(
        ROBOT + cylinder(radius="-1.0"),
        ["[[constraint]] #1", "key 'radius'", "greater than 0", "-1.0"],
        id="negative_radius",
    ),
    pytest.param(
        ROBOT + PLANE_ZERO_NORMAL,
        ["[[constraint]] #1", "key 'normal'", "zero vector"],
        id="zero_plane_normal",
    ),
    pytest.param(
        '[robot]\nurdf = "two_link.urdf"\nexample = "ur5"\n' + CYL,
        ["[robot]", "exactly one of 'example' and 'urdf'"],
        id="urdf_and_example",
    ),
    pytest.param(
        "[robot]\ngravity = [0.0, 0.0, -9.8]\n" + CYL,
        ["[robot]", "exactly one of 'example' and 'urdf'"],
        id="neither_urdf_nor_example",
    ),
    pytest.param(
        ROBOT + CYL + "[initial]\nq = [0.0, 1.0, 2.0]\n",
        ["[initial]", "'q'", "3 values", "nq = 2", "shoulder, elbow"],
        id="initial_q_wrong_length",
    ),
]


@pytest.mark.parametrize(("text", "parts"), SPEC_CASES)
def test_spec_error(spec_dir: Path, text: str, parts: list[str]) -> None:
    path = write(spec_dir, "spec.toml", text)
    exc = load_fails(path, SpecError)
    assert isinstance(exc, SpecError)
    check_message(exc, *parts)
    assert exc.path == str(path)


# --------------------------------------------------------------------------- constraint / partition


def test_unreachable_surface(spec_dir: Path) -> None:
    # Reach of the arm is l1 + l2 = 2 m, so no configuration is closer than 5 - 2 = 3 m to the
    # cylinder of radius 5 m; the start (tip at sqrt(2) m from the axis) is 5 - sqrt(2) away.
    path = write(spec_dir, "spec.toml", ROBOT + cylinder(radius="5.0") + INIT)
    exc = load_fails(path, InfeasibleConstraint)
    assert isinstance(exc, InfeasibleConstraint)
    check_message(exc, "|Phi| = ", f"{exc.residual:.3g} m")
    assert exc.residual > 0
    assert 3.0 - 1e-9 <= exc.residual <= 5.0 - math.sqrt(2.0) + 1e-9
    assert exc.iterations > 0


def test_too_many_constraint_rows(spec_dir: Path) -> None:
    text = ROBOT + '[[constraint]]\nframe = "tip"\nsurface = "point"\npoint = [1.0, 0.0, 1.0]\n'
    exc = load_fails(write(spec_dir, "spec.toml", text), TooManyConstraints)
    assert isinstance(exc, TooManyConstraints)
    check_message(exc, "3 constraint rows", "2 joints")
    assert (exc.rows, exc.nv) == (3, 2)


def test_too_many_constraint_rows_does_not_blame_partition(spec_dir: Path) -> None:
    # The spec has no [partition]; the error belongs to the [[constraint]] tables.
    text = ROBOT + '[[constraint]]\nframe = "tip"\nsurface = "point"\npoint = [1.0, 0.0, 1.0]\n'
    exc = load_fails(write(spec_dir, "spec.toml", text), TooManyConstraints)
    check_message(exc, "[[constraint]]")
    assert "[partition]" not in str(exc)


def test_duplicate_constraint_is_rank_deficient_two_link(spec_dir: Path) -> None:
    # m = nv = 2 but the rows are one row twice: the true fault is rank 1, not "no motion".
    path = write(spec_dir, "spec.toml", ROBOT + CYL + CYL + INIT)
    exc = load_fails(path, RankDeficientConstraint)
    assert isinstance(exc, RankDeficientConstraint)
    check_message(exc, "rank 1 < 2", "[[constraint]]")
    assert (exc.rank, exc.rows) == (1, 2)


def test_duplicate_constraint_is_rank_deficient_three_link(tmp_path: Path) -> None:
    text = TWO_LINK_URDF.read_text(encoding="utf-8")
    anchor = '  <joint name="tip_joint" type="fixed">\n    <parent link="link2"/>'
    assert anchor in text
    text = text.replace(anchor, WRIST + anchor.replace("link2", "link3"))
    write(tmp_path, "three_link.urdf", text)
    spec = '[robot]\nurdf = "three_link.urdf"\n' + CYL + CYL + INIT
    exc = load_fails(write(tmp_path, "spec.toml", spec), RankDeficientConstraint)
    assert isinstance(exc, RankDeficientConstraint)
    check_message(exc, "rank 1 < 2")
    assert (exc.rank, exc.rows) == (1, 2)
    assert len(exc.singular_values) == 2
    assert exc.singular_values[1] < 1e-9 < exc.singular_values[0]


def test_singular_fixed_partition(spec_dir: Path) -> None:
    # The shoulder turns the tip about the cylinder's own axis: dPhi/dshoulder = 0 exactly.
    text = ROBOT + CYL + '[partition]\nforce_coordinates = ["shoulder"]\n' + INIT
    exc = load_fails(write(spec_dir, "spec.toml", text), SingularPartition)
    assert isinstance(exc, SingularPartition)
    check_message(exc, "cond(J1)", "'shoulder'")
    assert exc.force_coordinates == ["shoulder"]
    assert exc.condition_number > 1e8


def test_wrong_number_of_force_coordinates(spec_dir: Path) -> None:
    text = ROBOT + CYL + '[partition]\nforce_coordinates = ["shoulder", "elbow"]\n' + INIT
    exc = load_fails(write(spec_dir, "spec.toml", text), InvalidPartition)
    assert isinstance(exc, InvalidPartition)
    check_message(exc, "2 force coordinates", "1 constraint rows", "[partition]")
    assert exc.force_coordinates == ["shoulder", "elbow"]
    assert exc.rows == 1


# --------------------------------------------------------------------------- nq != nv


def test_continuous_joint_unsupported(tmp_path: Path) -> None:
    urdf = write(tmp_path, "spinner.urdf", CONTINUOUS_URDF)
    path = write(tmp_path, "spec.toml", '[robot]\nurdf = "spinner.urdf"\n' + CYL + INIT)
    exc = load_fails(path, UnsupportedModel)
    assert isinstance(exc, UnsupportedModel)
    check_message(exc, "spin", "nq != nv", "locked_joints", str(urdf))
    assert exc.joints == ["spin"]


def test_continuous_joint_locked_loads(tmp_path: Path) -> None:
    write(tmp_path, "spinner.urdf", CONTINUOUS_URDF)
    text = '[robot]\nurdf = "spinner.urdf"\nlocked_joints = ["spin"]\n' + CYL + INIT
    scenario = load_scenario(write(tmp_path, "spec.toml", text))
    assert scenario.robot.joint_names == ["shoulder", "elbow"]
    assert scenario.robot.nq == scenario.robot.nv == 2
    assert scenario.robot.locked_joints == ("spin",)
    phi, _, _ = scenario.constraint.evaluate(scenario.q0)
    assert np.max(np.abs(phi)) < 1e-12


# --------------------------------------------------------------------------- Python API


@pytest.fixture(scope="module")
def two_link():
    return load_robot(TWO_LINK_URDF, gravity=[0.0, 0.0, -9.8])


@pytest.fixture(scope="module")
def paper_dynamics(two_link):
    cs = ConstraintSet(two_link, [FrameConstraint("tip", Cylinder([0, 0, 0], [0, 1, 0], 2**0.5))])
    dyn = ReducedDynamics(two_link, cs, force_coordinates=["elbow"])
    q0 = dyn.project(np.array([-np.pi / 2, np.pi / 2]))
    return dyn, q0


def test_api_negative_sphere_radius() -> None:
    with pytest.raises(InvalidConstraint) as info:
        Sphere(center=[0, 0, 0], radius=-1)
    assert type(info.value) is InvalidConstraint
    check_message(info.value, "sphere: key 'radius'", "greater than 0", "-1")


def test_api_zero_plane_normal() -> None:
    with pytest.raises(InvalidConstraint) as info:
        Plane([0, 0, 0], [0, 0, 0])
    assert type(info.value) is InvalidConstraint
    check_message(info.value, "plane: key 'normal'", "zero vector")


def test_api_unknown_frame(two_link) -> None:
    with pytest.raises(FrameNotFound) as info:
        ConstraintSet(two_link, [FrameConstraint("nope", Sphere([0, 0, 0], 1.0))])
    exc = info.value
    assert type(exc) is FrameNotFound
    check_message(exc, "'nope'", "tip")
    assert "tip" in exc.valid


def test_api_forward_non_tangent_velocity(paper_dynamics) -> None:
    dyn, q0 = paper_dynamics
    # At q0 = (-pi/2, pi/2), dPhi/dshoulder = 0 and |dPhi/delbow| = 1: elbow motion leaves
    # the surface.
    with pytest.raises(StateError) as info:
        dyn.forward(q0, np.array([0.0, 1.0]), np.zeros(2))
    assert type(info.value) is StateError
    check_message(info.value, "not tangent", "|J v|", "project_velocity")
    # ... and a tangent velocity is accepted.
    qdd, lam = dyn.forward(q0, dyn.project_velocity(q0, np.array([1.0, 1.0])), np.zeros(2))
    assert np.all(np.isfinite(qdd)) and lam.shape == (1,)


def test_api_forward_wrong_q_length(paper_dynamics) -> None:
    dyn, _ = paper_dynamics
    with pytest.raises(StateError) as info:
        dyn.forward(np.zeros(3), np.zeros(2), np.zeros(2))
    assert type(info.value) is StateError
    check_message(info.value, "q has 3 entries", "nq = 2")


# --------------------------------------------------------------------------- bounded echoes


def test_echo_is_one_bounded_line() -> None:
    from constrained_control.errors import ECHO_LIMIT, echo

    huge = "a\n" * 5_000_000
    shown = echo(huge)
    assert "\n" not in shown and len(shown) <= ECHO_LIMIT + 60
    assert shown.endswith("(10000000 characters)")
    assert echo("tipp") == "'tipp'"  # short values are their repr
    nested: list = []
    for _ in range(3000):  # deeper than the recursion limit of repr()
        nested = [nested]
    assert len(echo(nested)) <= ECHO_LIMIT + 3
    assert len(echo(list(range(1_000_000)))) <= ECHO_LIMIT + 3

    class Hostile:
        def __repr__(self) -> str:
            raise RuntimeError("no")

    assert echo(Hostile()).startswith("<Hostile")  # reprlib survives a failing __repr__


def test_echo_path_keeps_both_ends_and_echo_names_caps_the_list() -> None:
    from constrained_control.errors import LIST_LIMIT, echo_names, echo_path

    path = "/tmp/" + "d" * 5000 + "/robot.urdf"
    shown = echo_path(path)
    assert shown.startswith("/tmp/ddd") and "/robot.urdf (5016 characters)" in shown
    assert len(shown) < 260
    assert echo_path("a\nb") == "a\\nb"  # one line
    names = [f"link_{i}" for i in range(10_000)]
    listed = echo_names(names)
    assert len(listed) <= LIST_LIMIT + 30 and listed.endswith("more)")
    shown_count = listed.count("link_")
    assert listed.endswith(f"(+{10_000 - shown_count} more)")


def test_unknown_name_of_10_mb_is_bounded(two_link) -> None:
    name = "t" * 10_000_000
    with pytest.raises(FrameNotFound) as info:
        two_link.frame_id(name)
    msg = check_message(info.value, "valid frames", "tip", "(10000000 characters)")
    assert len(msg) < 600
    assert info.value.name == name  # the data is kept whole, only the message is bounded


def test_bounded_repr_keeps_both_ends_and_says_the_length() -> None:
    from constrained_control.errors import bounded_repr

    assert bounded_repr("short") == "'short'"
    value = "/very/" + "x" * 5000 + "/name.toml"
    text = bounded_repr(value)
    assert len(text) <= 230
    assert text.startswith("'/very/xxx") and text.endswith(
        f"name.toml' ({len(value) + 2} characters)"
    )
