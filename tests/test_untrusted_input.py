"""Untrusted input (issue 10, input side): hostile URDFs, meshes, specs and arguments.

Every hostile input built here must be refused with the exact error class and a one-line,
bounded message naming the culprit, and no file outside the allowed roots may reach a
``replay.html``; benign robots with meshes and textures must still load and render.
"""

from __future__ import annotations

import base64
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from constrained_control import (
    ConstrainedControlError,
    RobotLoadError,
    Scenario,
    SpecError,
    load_robot,
    load_scenario,
)
from constrained_control.cli import main
from constrained_control.errors import (
    InconsistentInertia,
    InvalidArgument,
    ModelTooLarge,
    SingularMassMatrix,
    UnsafeMeshPath,
)
from constrained_control.mesh_paths import allowed_roots, check_geometry_model
from constrained_control.robot import MAX_DEPTH, MAX_LINKS, Robot, robot_from_urdf_text
from constrained_control.spec import MAX_SPEC_NESTING, read_spec, validate_spec
from constrained_control.viz.replay import write_replay_html

from conftest import ROBOTS, stderr_lines

REPO = Path(__file__).resolve().parents[1]
TWO_LINK = ROBOTS / "two_link" / "two_link.urdf"
PAPER = ROBOTS / "two_link" / "paper.toml"
#: A message may echo ~200 characters of each input; none comes near this.
MESSAGE_BOUND = 1500

SECRET = "root:x:0:0:constrained-control-test-secret"
DAE_MARKER = "benign-dae-7f3a"
TEXTURE_BYTES = b"\x89PNG\r\n\x1a\n benign texture bytes 51c9"

LINK2_VISUAL = '<geometry><cylinder radius="0.025" length="1.0"/></geometry>'


def dae(init_from: str | None = None, marker: str = DAE_MARKER) -> str:
    """A one-triangle COLLADA file; with ``init_from``, one texture image referencing it."""
    images = (
        f'<library_images><image id="tex" name="tex"><init_from>{init_from}</init_from>'
        "</image></library_images>"
        if init_from is not None
        else ""
    )
    return f"""<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit name="meter" meter="1"/><up_axis>Z_UP</up_axis></asset>
  {images}
  <library_geometries>
    <geometry id="{marker}" name="{marker}"><mesh>
      <source id="p"><float_array id="pa" count="9">0 0 0 0.1 0 0 0 0.1 0</float_array>
        <technique_common><accessor source="#pa" count="3" stride="3">
          <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/>
        </accessor></technique_common></source>
      <vertices id="v"><input semantic="POSITION" source="#p"/></vertices>
      <triangles count="1"><input semantic="VERTEX" source="#v" offset="0"/><p>0 1 2</p></triangles>
    </mesh></geometry>
  </library_geometries>
  <library_visual_scenes><visual_scene id="S" name="S">
    <node id="n" name="n"><instance_geometry url="#{marker}"/></node>
  </visual_scene></library_visual_scenes>
  <scene><instance_visual_scene url="#S"/></scene>
</COLLADA>
"""


OBJ_TRIANGLE = "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nf 1 2 3\n"
STL_TRIANGLE = (
    "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 0.1 0 0\nvertex 0 0.1 0\n"
    "endloop\nendfacet\nendsolid t\n"
)


def mesh_robot(folder: Path, filename: str) -> Path:
    """The paper's two-link arm in ``folder``, link 2 drawn by the mesh ``filename``."""
    folder.mkdir(parents=True, exist_ok=True)
    text = TWO_LINK.read_text(encoding="utf-8")
    assert LINK2_VISUAL in text
    text = text.replace(LINK2_VISUAL, f'<geometry><mesh filename="{filename}"/></geometry>')
    urdf = folder / "two_link.urdf"
    urdf.write_text(text, encoding="utf-8")
    return urdf


def mesh_spec(folder: Path, filename: str) -> Path:
    """``paper.toml`` next to :func:`mesh_robot`'s URDF."""
    mesh_robot(folder, filename)
    spec = folder / "paper.toml"
    shutil.copy(PAPER, spec)
    return spec


def one_line(exc: BaseException, *parts: str) -> str:
    """Assert a one-line message of bounded length containing ``parts``; return it."""
    assert isinstance(exc, ConstrainedControlError)
    msg = str(exc)
    assert msg and "\n" not in msg and "\r" not in msg, repr(msg[:300])
    assert len(msg) <= MESSAGE_BOUND, f"{len(msg)} characters: {msg[:300]}..."
    for part in parts:
        assert part in msg, f"{part!r} not in {msg!r}"
    return msg


def refuses(kind: type[ConstrainedControlError], fn, *args, **kwargs) -> ConstrainedControlError:
    """Call ``fn``; assert it raises exactly ``kind``; return the error."""
    with pytest.raises(ConstrainedControlError) as info:
        fn(*args, **kwargs)
    assert type(info.value) is kind, f"{type(info.value).__name__}: {info.value}"
    return info.value


def replay_payload(html: str) -> bytes:
    """Every meshcat command embedded in a replay.html, decoded (msgpack bytes)."""
    blobs = re.findall(r'cc_cmd\("([A-Za-z0-9+/=]+)"\);', html)
    assert blobs, "no commands in the page"
    return b"".join(base64.b64decode(b) for b in blobs)


def write_replay(scenario: Scenario, path: Path) -> bytes:
    from constrained_control.viz.scene import TaskScene

    scene = TaskScene(
        scenario.robot, scenario.dynamics, scenario.constraint.constraints, scenario.q0
    )
    log = {k: np.zeros((0, 2)) for k in ("q", "lam", "lam_d")} | {"t": np.zeros(0)}
    write_replay_html(path, scene, log)
    return replay_payload(path.read_text(encoding="utf-8"))


@pytest.fixture
def secret(tmp_path: Path) -> Path:
    """A file outside every allowed root, holding a recognisable secret."""
    outside = tmp_path / "outside"
    outside.mkdir()
    path = outside / "secret.txt"
    path.write_text(SECRET + "\n", encoding="utf-8")
    return path


# --------------------------------------------------------------------------- meshes


def test_benign_dae_with_texture_is_embedded_in_the_replay(tmp_path: Path) -> None:
    robot_dir = tmp_path / "robot"
    spec = mesh_spec(robot_dir, "meshes/tri.dae")
    (robot_dir / "meshes").mkdir()
    (robot_dir / "meshes" / "tri.dae").write_text(dae("textures/tex.png"), encoding="utf-8")
    (robot_dir / "meshes" / "textures").mkdir()
    (robot_dir / "meshes" / "textures" / "tex.png").write_bytes(TEXTURE_BYTES)
    payload = write_replay(load_scenario(spec), tmp_path / "replay.html")
    assert DAE_MARKER.encode() in payload  # the mesh itself
    assert base64.b64encode(TEXTURE_BYTES) in payload  # its texture, as a data URL


@pytest.mark.parametrize(
    "reference", ["{secret}", "../../outside/secret.txt", "file://{secret}"], ids=str
)
def test_dae_texture_outside_the_roots_is_refused(
    tmp_path: Path, secret: Path, reference: str
) -> None:
    robot_dir = tmp_path / "robot"
    urdf = mesh_robot(robot_dir, "meshes/tri.dae")
    (robot_dir / "meshes").mkdir()
    ref = reference.format(secret=secret)
    (robot_dir / "meshes" / "tri.dae").write_text(dae(ref), encoding="utf-8")
    exc = refuses(UnsafeMeshPath, load_robot, urdf)
    one_line(exc, "texture", "tri.dae", "outside", str(urdf))
    assert isinstance(exc, UnsafeMeshPath)
    assert Path(str(exc.resolved)) == secret.resolve()


def test_dae_texture_etc_passwd_is_refused_and_never_embedded(tmp_path: Path) -> None:
    """The issue's probe: tri.dae whose texture is /etc/passwd."""
    robot_dir = tmp_path / "robot"
    spec = mesh_spec(robot_dir, "tri.dae")
    (robot_dir / "tri.dae").write_text(dae("/etc/passwd"), encoding="utf-8")
    exc = refuses(UnsafeMeshPath, load_scenario, spec)
    one_line(exc, "'/etc/passwd'", "tri.dae", "outside")
    # a robot built around the load-time check still refuses at geometry time
    benign_dir = tmp_path / "benign"
    urdf = mesh_robot(benign_dir, "tri.dae")
    (benign_dir / "tri.dae").write_text(dae(), encoding="utf-8")
    robot = load_robot(urdf)
    (benign_dir / "tri.dae").write_text(dae("/etc/passwd"), encoding="utf-8")
    exc = refuses(UnsafeMeshPath, lambda: robot.visual_model)
    one_line(exc, "'/etc/passwd'")


def test_without_the_check_the_viewer_would_embed_the_file(
    tmp_path: Path, secret: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The leak is real: Pinocchio's DaeMeshGeometry base64-embeds any init_from, and the
    replay would carry it. (If a Pinocchio release stops doing so, revisit mesh_paths.)"""
    from pinocchio.visualize.meshcat_visualizer import DaeMeshGeometry

    from constrained_control import mesh_paths
    from constrained_control import robot as robot_module

    robot_dir = tmp_path / "robot"
    spec = mesh_spec(robot_dir, "tri.dae")
    (robot_dir / "tri.dae").write_text(dae(str(secret)), encoding="utf-8")
    resources = DaeMeshGeometry(str(robot_dir / "tri.dae")).img_resources
    assert base64.b64encode(secret.read_bytes()).decode() in "".join(resources.values())
    for module in (mesh_paths, robot_module):
        for name in ("check_urdf_meshes", "check_geometry_model"):
            if hasattr(module, name):
                monkeypatch.setattr(module, name, lambda *a, **k: None)
    payload = write_replay(load_scenario(spec), tmp_path / "replay.html")
    assert base64.b64encode(secret.read_bytes()) in payload  # what the checks prevent


def test_hostile_collision_mesh_is_refused(tmp_path: Path, secret: Path) -> None:
    """The viewer loads the collision model too (hidden): its meshes obey the same rule."""
    secret_stl = secret.with_suffix(".stl")
    secret_stl.write_text(STL_TRIANGLE)
    urdf = mesh_robot(tmp_path / "robot", "tri.stl")
    (tmp_path / "robot" / "tri.stl").write_text(STL_TRIANGLE)
    text = urdf.read_text(encoding="utf-8").replace(
        '</link>\n  <joint name="tip_joint"',
        f'<collision><geometry><mesh filename="{secret_stl}"/></geometry></collision>'
        '</link>\n  <joint name="tip_joint"',
    )
    assert str(secret_stl) in text
    urdf.write_text(text, encoding="utf-8")
    exc = refuses(UnsafeMeshPath, load_robot, urdf)
    one_line(exc, "secret.stl", "outside")


def test_dae_entity_declarations_are_refused(tmp_path: Path) -> None:
    robot_dir = tmp_path / "robot"
    urdf = mesh_robot(robot_dir, "tri.dae")
    text = dae("&secret;").replace(
        "<COLLADA", '<!DOCTYPE c [<!ENTITY secret "/etc/passwd">]>\n<COLLADA', 1
    )
    (robot_dir / "tri.dae").write_text(text, encoding="utf-8")
    exc = refuses(UnsafeMeshPath, load_robot, urdf)
    one_line(exc, "tri.dae", "DOCTYPE")


def test_obj_mtllib_escaping_the_robot_folder_is_refused(tmp_path: Path) -> None:
    robot_dir = tmp_path / "a" / "b" / "robot"
    urdf = mesh_robot(robot_dir, "tri.obj")
    (tmp_path / "a" / "secret.mtl").write_text("newmtl m\nKd 1 0 0\n", encoding="utf-8")
    (robot_dir / "tri.obj").write_text("mtllib ../../secret.mtl\n" + OBJ_TRIANGLE)
    exc = refuses(UnsafeMeshPath, load_robot, urdf)
    one_line(exc, "'../../secret.mtl'", "tri.obj", "outside")


def test_obj_material_map_outside_the_roots_is_refused(tmp_path: Path) -> None:
    robot_dir = tmp_path / "robot"
    urdf = mesh_robot(robot_dir, "tri.obj")
    (robot_dir / "tri.obj").write_text("mtllib tri.mtl\n" + OBJ_TRIANGLE)
    (robot_dir / "tri.mtl").write_text("newmtl m\nmap_Kd -s 1 1 1 /etc/hostname\n")
    exc = refuses(UnsafeMeshPath, load_robot, urdf)
    one_line(exc, "'/etc/hostname'", "tri.mtl", "outside")


def test_benign_obj_with_material_loads_and_renders(tmp_path: Path) -> None:
    robot_dir = tmp_path / "robot"
    spec = mesh_spec(robot_dir, "tri.obj")
    (robot_dir / "tri.obj").write_text("mtllib tri.mtl\n" + OBJ_TRIANGLE + "# obj-marker-2b\n")
    (robot_dir / "tri.mtl").write_text("newmtl m\nmap_Kd tex.png\n")
    (robot_dir / "tex.png").write_bytes(TEXTURE_BYTES)
    payload = write_replay(load_scenario(spec), tmp_path / "replay.html")
    assert b"obj-marker-2b" in payload


@pytest.mark.parametrize(
    "reference",
    [
        "{secret_stl}",
        "file://{secret_stl}",
        "../outside/secret.stl",
        "package://../outside/secret.stl",
    ],
    ids=["absolute", "file_scheme", "dotdot", "package_dotdot"],
)
def test_mesh_outside_the_roots_is_refused(tmp_path: Path, secret: Path, reference: str) -> None:
    secret_stl = secret.with_suffix(".stl")
    secret_stl.write_text(STL_TRIANGLE.replace("solid t", "solid " + SECRET))
    urdf = mesh_robot(tmp_path / "robot", reference.format(secret_stl=secret_stl))
    exc = refuses(UnsafeMeshPath, load_robot, urdf)
    one_line(exc, "mesh", "secret.stl", "outside", "package_dirs")
    assert isinstance(exc, UnsafeMeshPath) and exc.referrer == str(urdf)


def test_symlinks_out_of_the_roots_are_refused(tmp_path: Path, secret: Path) -> None:
    robot_dir = tmp_path / "robot"
    urdf = mesh_robot(robot_dir, "link.stl")
    secret_stl = secret.with_suffix(".stl")
    secret_stl.write_text(STL_TRIANGLE)
    (robot_dir / "link.stl").symlink_to(secret_stl)
    exc = refuses(UnsafeMeshPath, load_robot, urdf)
    one_line(exc, "'link.stl'", "outside")
    # a texture symlink out of the folder, inside a benign DAE
    (robot_dir / "link.stl").unlink()
    urdf = mesh_robot(robot_dir, "tri.dae")
    (robot_dir / "tri.dae").write_text(dae("tex.png"), encoding="utf-8")
    (robot_dir / "tex.png").symlink_to(secret)
    exc = refuses(UnsafeMeshPath, load_robot, urdf)
    one_line(exc, "'tex.png'", "outside")


def test_symlinks_inside_the_roots_are_followed(tmp_path: Path) -> None:
    robot_dir = tmp_path / "robot"
    urdf = mesh_robot(robot_dir, "link.stl")
    (robot_dir / "real").mkdir()
    (robot_dir / "real" / "link.stl").write_text(STL_TRIANGLE)
    (robot_dir / "link.stl").symlink_to(robot_dir / "real" / "link.stl")
    robot = load_robot(urdf)
    assert len(robot.visual_model.geometryObjects) == 4


def test_package_dirs_grant_a_folder(tmp_path: Path) -> None:
    """The fix the message suggests works: the mesh's folder in package_dirs."""
    meshes = tmp_path / "shared_meshes"
    meshes.mkdir()
    (meshes / "link.stl").write_text(STL_TRIANGLE)
    urdf = mesh_robot(tmp_path / "robot", "../shared_meshes/link.stl")
    refuses(UnsafeMeshPath, load_robot, urdf)
    robot = load_robot(urdf, package_dirs=[meshes])
    assert any(
        Path(g.meshPath).resolve() == (meshes / "link.stl").resolve()
        for g in robot.visual_model.geometryObjects
    )


def test_device_or_fifo_as_mesh_is_refused(tmp_path: Path) -> None:
    robot_dir = tmp_path / "robot"
    urdf = mesh_robot(robot_dir, "pipe.stl")
    os.mkfifo(robot_dir / "pipe.stl")  # reading it would block forever
    exc = refuses(UnsafeMeshPath, load_robot, urdf)
    one_line(exc, "'pipe.stl'", "not a regular file")


def test_mesh_format_whose_references_are_not_checked_is_refused(tmp_path: Path) -> None:
    # glTF buffers are files assimp reads into vertices, which the viewer then sends
    robot_dir = tmp_path / "robot"
    urdf = mesh_robot(robot_dir, "link.gltf")
    (robot_dir / "link.gltf").write_text('{"buffers": [{"uri": "/etc/passwd"}]}')
    exc = refuses(UnsafeMeshPath, load_robot, urdf)
    one_line(exc, "'link.gltf'", ".stl")


def test_geometry_model_check_refuses_a_mesh_path_outside(tmp_path: Path, secret: Path) -> None:
    """check_geometry_model sees what the viewer opens, whatever built the model."""
    robot = load_robot(example="ur5")
    geom = robot.visual_model.copy()
    check_geometry_model(geom, robot.roots)  # the real one passes
    secret_stl = secret.with_suffix(".stl")
    secret_stl.write_text(STL_TRIANGLE)
    geom.geometryObjects[0].meshPath = str(secret_stl)
    exc = refuses(UnsafeMeshPath, check_geometry_model, geom, robot.roots)
    one_line(exc, "secret.stl", "outside")


def test_hand_built_robot_is_checked_when_its_geometry_is_built(tmp_path: Path) -> None:
    robot_dir = tmp_path / "robot"
    text = mesh_robot(robot_dir, "tri.dae").read_text(encoding="utf-8")
    (robot_dir / "tri.dae").write_text(dae("/etc/passwd"), encoding="utf-8")
    model = pin.buildModelFromXML(text)
    robot = Robot(model=model, name="x", urdf_path=None, package_dirs=[robot_dir], urdf_text=text)
    exc = refuses(UnsafeMeshPath, lambda: robot.visual_model)
    one_line(exc, "'/etc/passwd'")


def test_allowed_roots_narrow_the_example_robot_data_package_dir() -> None:
    fingers = ["panda_finger_joint1", "panda_finger_joint2"]
    robot = load_robot(example="panda", locked_joints=fingers)
    share = robot.package_dirs[0]
    assert (share / "example-robot-data").is_dir()
    assert Path(os.path.realpath(share)) not in robot.roots  # not all of share/
    erd = Path(os.path.realpath(share / "example-robot-data" / "robots"))
    assert erd in robot.roots
    assert allowed_roots([share]) == (erd,)


@pytest.mark.parametrize(
    "spec", sorted(p.relative_to(ROBOTS) for p in ROBOTS.rglob("*.toml")), ids=str
)
def test_shipped_specs_still_load_and_render(spec: Path, tmp_path: Path) -> None:
    scenario = load_scenario(ROBOTS / spec)
    payload = write_replay(scenario, tmp_path / "replay.html")
    meshes = [
        Path(g.meshPath)
        for g in scenario.robot.visual_model.geometryObjects
        if Path(g.meshPath).suffix.lower() in (".dae", ".stl")
    ]
    if scenario.robot.name in ("ur5", "panda"):
        assert meshes
    for mesh in meshes:  # each visual mesh is in the page, as the viewer reads it
        head = mesh.read_text() if mesh.suffix.lower() == ".dae" else mesh.read_bytes()
        assert (head[:300].encode() if isinstance(head, str) else head[:300]) in payload, mesh


# --------------------------------------------------------------------------- model size


def chain(n: int, name_length: int = 0) -> str:
    """A URDF chain of n revolute joints, each link 1 kg."""
    pad = "x" * name_length
    parts = ['<robot name="chain">', f'<link name="l0{pad}"/>']
    for i in range(1, n + 1):
        parts.append(
            f'<link name="l{i}{pad}"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" '
            'ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>'
            f'<joint name="j{i}" type="revolute"><parent link="l{i - 1}{pad}"/>'
            f'<child link="l{i}{pad}"/><origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>'
            '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
        )
    parts.append("</robot>")
    return "\n".join(parts)


@pytest.fixture
def no_pinocchio_parse(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if Pinocchio's URDF parser is reached."""

    def parse(*args: object, **kwargs: object) -> None:
        raise AssertionError("the URDF reached pin.buildModelFromXML")

    monkeypatch.setattr(pin, "buildModelFromXML", parse)


def test_5000_link_chain_is_refused_before_pinocchio(tmp_path: Path, no_pinocchio_parse) -> None:
    urdf = tmp_path / "chain.urdf"
    urdf.write_text(chain(5000))
    exc = refuses(ModelTooLarge, load_robot, urdf)
    one_line(exc, "5001 <link>", str(MAX_LINKS), str(urdf))
    assert isinstance(exc, ModelTooLarge)
    assert (exc.quantity, exc.value, exc.limit) == ("links", 5001, MAX_LINKS)


def test_deep_chain_is_refused_before_pinocchio(tmp_path: Path, no_pinocchio_parse) -> None:
    exc = refuses(ModelTooLarge, robot_from_urdf_text, chain(MAX_DEPTH + 1))
    one_line(exc, f"'l{MAX_DEPTH + 1}'", f"{MAX_DEPTH + 1} joints from the root")
    assert isinstance(exc, ModelTooLarge) and exc.quantity == "depth"


def test_chain_at_the_depth_bound_loads() -> None:
    robot = robot_from_urdf_text(chain(MAX_DEPTH))
    assert robot.nv == MAX_DEPTH


def test_deeply_nested_xml_is_refused(no_pinocchio_parse) -> None:
    text = chain(1).replace("</robot>", "<x>" * 100 + "</x>" * 100 + "</robot>")
    exc = refuses(ModelTooLarge, robot_from_urdf_text, text)
    one_line(exc, "nested more than")
    assert isinstance(exc, ModelTooLarge) and exc.quantity == "nesting"


def test_overlong_link_name_is_refused(no_pinocchio_parse) -> None:
    exc = refuses(ModelTooLarge, robot_from_urdf_text, chain(2, name_length=10_000))
    one_line(exc, "link name", "longer than 200")


def test_urdf_file_too_large_is_refused(tmp_path: Path, no_pinocchio_parse) -> None:
    urdf = tmp_path / "big.urdf"
    urdf.write_text(chain(2).replace("</robot>", "<!--" + "x" * 10_000_001 + "--></robot>"))
    exc = refuses(ModelTooLarge, load_robot, urdf)
    one_line(exc, "bytes", str(urdf))


def test_urdf_parser_errors_become_one_line(capfd: pytest.CaptureFixture[str]) -> None:
    """urdfdom writes its errors to stderr: they end up in the message, not the terminal."""
    text = chain(1).replace('<origin xyz="0 0 0.1"/>', '<origin xyz="nan 0 0.1"/>')
    exc = refuses(RobotLoadError, robot_from_urdf_text, text)
    one_line(exc, "Pinocchio cannot build a model", "nan")
    assert capfd.readouterr().err == ""


# --------------------------------------------------------------------------- inertias


def two_link_with(tmp_path: Path, *changes: tuple[str, str]) -> Path:
    text = TWO_LINK.read_text(encoding="utf-8")
    for old, new in changes:
        assert old in text
        text = text.replace(old, new, 1)
    path = tmp_path / "two_link.urdf"
    path.write_text(text, encoding="utf-8")
    return path


MASS = '<mass value="0.8"/>'
IXX = 'ixx="0" ixy="0" ixz="0" iyy="0"'
COM = '<origin xyz="0.5 0 0" rpy="0 0 0"/>\n      <mass'


@pytest.mark.parametrize(
    ("changes", "parts"),
    [
        ([(MASS, '<mass value="nan"/>')], ["mass nan", "finite"]),
        ([(MASS, '<mass value="-1"/>')], ["not positive"]),
        ([(IXX, IXX.replace('ixx="0"', 'ixx="nan"'))], ["non-finite"]),
        ([(IXX, IXX.replace('ixx="0"', 'ixx="-1"'))], ["positive semi-definite"]),
        ([(COM, COM.replace('xyz="0.5 0 0"', 'xyz="inf 0 0"'))], ["origin is not finite"]),
        (
            [(MASS, '<mass value="0"/>'), (IXX, IXX.replace('ixx="0"', 'ixx="0.1"'))],
            ["mass 0 kg with a nonzero inertia"],
        ),
    ],
    ids=[
        "nan_mass",
        "negative_mass",
        "nan_inertia",
        "negative_diagonal",
        "inf_com",
        "massless_spinning",
    ],
)
def test_unphysical_nominal_inertia_is_refused(tmp_path: Path, changes, parts) -> None:
    urdf = two_link_with(tmp_path, *changes)
    exc = refuses(InconsistentInertia, load_robot, urdf)
    one_line(exc, "'link2'", *parts)


def test_nominal_triangle_violation_is_a_warning(tmp_path: Path) -> None:
    """Vendors' URDFs often violate it (9 of the 47 example-robot-data robots) and M(q) stays
    positive definite: the nominal model warns; the truth plant's links still refuse it."""
    from constrained_control.robot import InertiaWarning, check_inertial

    urdf = two_link_with(tmp_path, ('izz="0"/>', 'izz="0.05"/>'))
    with pytest.warns(InertiaWarning, match="'link2'.*triangle inequality"):
        robot = load_robot(urdf)
    M = pin.crba(robot.model, robot.model.createData(), np.array([0.0, 1.0]))
    assert np.linalg.eigvalsh(M)[0] > 0.0
    inertia = np.diag([0.0, 0.0, 0.05])
    exc = refuses(InconsistentInertia, check_inertial, "link2", 0.8, np.eye(4), inertia)
    one_line(exc, "triangle inequality")


def test_model_whose_mass_matrix_is_singular_is_refused(tmp_path: Path) -> None:
    # link 2 massless too: nothing moves any mass, M(q) = 0
    urdf = two_link_with(tmp_path, (MASS, '<mass value="0"/>'))
    exc = refuses(SingularMassMatrix, load_robot, urdf)
    one_line(exc, "singular", "shoulder", "elbow", "link1", "link2")
    assert isinstance(exc, SingularMassMatrix)
    assert exc.joints == ["shoulder", "elbow"] and {"link1", "link2"} <= set(exc.links)


def test_zero_joint_axis_is_refused(tmp_path: Path) -> None:
    urdf = two_link_with(tmp_path, ('<axis xyz="0 -1 0"/>', '<axis xyz="0 0 0"/>'))
    exc = refuses(SingularMassMatrix, load_robot, urdf)
    one_line(exc, "shoulder")


def test_paper_arm_with_its_massless_link_still_loads(two_link) -> None:
    """Link 1 has no mass, so M(q) is singular with the elbow straight (det M = a b - c² cos²
    qe = 0 at qe = 0): the rule looks beyond the neutral configuration."""
    data = two_link.model.createData()
    M0 = pin.crba(two_link.model, data, np.zeros(2))
    a, b, c = 0.8, 0.2, 0.4  # the paper's nominal parameters
    assert abs(np.linalg.det(M0) - (a * b - c**2)) <= 1e-12  # singular at the neutral q
    M1 = pin.crba(two_link.model, data, np.array([0.0, 1.0]))
    assert np.linalg.det(M1) == pytest.approx(a * b - c**2 * np.cos(1.0) ** 2, rel=1e-12)


# --------------------------------------------------------------------------- specs


def test_toml_nested_900_deep_is_refused(tmp_path: Path) -> None:
    spec = tmp_path / "deep.toml"
    spec.write_text("x = " + "[" * 900 + "]" * 900 + "\n")
    exc = refuses(SpecError, read_spec, spec)
    one_line(exc, str(spec), "nested too deep")


def test_toml_nested_beyond_the_bound_is_refused(tmp_path: Path) -> None:
    depth = MAX_SPEC_NESTING + 4
    spec = tmp_path / "deep.toml"
    spec.write_text("x = " + "[" * depth + "]" * depth + "\n")
    exc = refuses(SpecError, read_spec, spec)
    one_line(exc, f"nested more than {MAX_SPEC_NESTING}")
    nested: list = []
    for _ in range(5000):
        nested = [nested]
    exc = refuses(SpecError, validate_spec, {"robot": {"example": "ur5"}, "x": nested})
    one_line(exc, "nested more than")


def test_spec_file_too_large_is_refused(tmp_path: Path) -> None:
    spec = tmp_path / "big.toml"
    spec.write_text('name = "' + "n" * 10_000_000 + '"\n')
    exc = refuses(SpecError, load_scenario, spec)
    one_line(exc, "bytes", "big.toml")


def paper_dict(**top: object) -> dict:
    import tomllib

    data = tomllib.loads(PAPER.read_text(encoding="utf-8"))
    data.update(top)
    return data


@pytest.mark.parametrize(
    ("top", "parts"),
    [
        ({"name": "n" * 10_000_000}, ["name", "at most 200", "10000000 characters"]),
        ({"name": "two\nlines"}, ["name", "one line"]),
        ({"description": "d" * 5000}, ["description", "at most 4000"]),
    ],
    ids=["10MB_name", "multiline_name", "long_description"],
)
def test_spec_name_and_description_are_bounded(top: dict, parts: list[str]) -> None:
    exc = refuses(SpecError, validate_spec, paper_dict(**top), "paper.toml")
    one_line(exc, *parts)


@pytest.mark.parametrize(
    "change",
    [
        lambda d: d["constraint"][0].update(frame="f" * 10_000_000),
        lambda d: d["robot"].update(locked_joints=["j" * 10_000_000]),
        lambda d: d["initial"].update(joints={"k" * 10_000_000: 0.0}),
        lambda d: d.update({"k" * 10_000_000: 1}),
        lambda d: d["controller"].update(kind="k" * 10_000_000),
        lambda d: d["trajectory"].update(amplitude=[[0.0] * 1_000_000]),
    ],
    ids=["frame", "locked_joint", "initial_joint", "unknown_key", "literal", "big_list"],
)
def test_spec_errors_echo_a_bounded_part_of_the_input(change) -> None:
    data = paper_dict()
    change(data)
    exc = refuses(SpecError, validate_spec, data, "paper.toml")
    one_line(exc, "paper.toml")


def test_run_settings_echo_a_bounded_part_of_the_input(tmp_path: Path) -> None:
    """A value checked after validation (the disturbance, by the plant) is echoed bounded."""
    from constrained_control import InvalidDisturbance, load_experiment

    spec = tmp_path / "paper.toml"
    text = PAPER.read_text(encoding="utf-8").replace(
        "value = [1.0, 1.0]", "value = [" + "1.0, " * 100_000 + "1.0]"
    )
    assert "1.0, 1.0, 1.0" in text
    spec.write_text(text, encoding="utf-8")
    shutil.copy(TWO_LINK, tmp_path / "two_link.urdf")
    exc = refuses(InvalidDisturbance, load_experiment, spec)
    one_line(exc, "disturbance value", "2 finite numbers")


def test_long_urdf_path_is_one_line(tmp_path: Path) -> None:
    spec = tmp_path / "spec.toml"
    spec.write_text(PAPER.read_text(encoding="utf-8").replace("two_link.urdf", "u" * 251 + ".urdf"))
    exc = refuses(RobotLoadError, load_scenario, spec)
    one_line(exc, "too long for the operating system", "the longest name in it 256")
    deep = tmp_path / "/".join(["d" * 200] * 30) / "robot.urdf"
    exc = refuses(RobotLoadError, load_robot, deep)
    one_line(exc, "too long", "characters")


def test_long_spec_path_is_one_line(tmp_path: Path) -> None:
    exc = refuses(SpecError, load_scenario, tmp_path / ("s" * 300 + ".toml"))
    one_line(exc, "too long for the operating system")


# --------------------------------------------------------------------------- Python API


@pytest.mark.parametrize(
    "gravity",
    [[0.0, 0.0, float("nan")], [0.0, 0.0, float("inf")], [0.0, -9.81], "down", [[0, 0, -9.81]]],
    ids=["nan", "inf", "two", "str", "matrix"],
)
def test_load_robot_refuses_bad_gravity(gravity) -> None:
    exc = refuses(InvalidArgument, load_robot, TWO_LINK, gravity=gravity)
    one_line(exc, "'gravity'", "3 finite numbers")
    assert isinstance(exc, InvalidArgument) and exc.argument == "gravity"


@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [
        ({"urdf": 123}, "urdf"),
        ({"urdf": ["two_link.urdf"]}, "urdf"),
        ({"example": 5}, "example"),
        ({"example": "panda", "locked_joints": "panda_finger_joint1"}, "locked_joints"),
        ({"example": "ur5", "locked_joints": [1, 2]}, "locked_joints"),
        ({"example": "ur5", "package_dirs": 5}, "package_dirs"),
        ({"example": "ur5", "package_dirs": "meshes"}, "package_dirs"),
        ({"example": "ur5", "base_dir": 3.0}, "base_dir"),
        ({"urdf": "a\x00b.urdf"}, "urdf"),
    ],
    ids=str,
)
def test_load_robot_refuses_wrong_argument_types(kwargs: dict, argument: str) -> None:
    exc = refuses(InvalidArgument, load_robot, **kwargs)
    one_line(exc, repr(argument))
    assert isinstance(exc, InvalidArgument) and exc.argument == argument


def test_robot_methods_refuse_wrong_types(two_link) -> None:
    # frame_id(5) used to raise Boost.Python's ArgumentError from model.existFrame
    for method in (two_link.frame_id, two_link.joint_v_index):
        exc = refuses(InvalidArgument, method, 5)
        one_line(exc, "'name'", "a str")
    exc = refuses(InvalidArgument, robot_from_urdf_text, TWO_LINK.read_bytes())
    one_line(exc, "'text'")


@pytest.mark.parametrize("path", [123, None, ["paper.toml"], b"paper.toml"], ids=repr)
def test_load_scenario_refuses_wrong_types(path) -> None:
    exc = refuses(InvalidArgument, load_scenario, path)
    one_line(exc, "'path'")


def test_from_dict_refuses_non_mappings() -> None:
    exc = refuses(InvalidArgument, Scenario.from_dict, "robots/two_link/paper.toml")
    one_line(exc, "'data'", "mapping")
    exc = refuses(InvalidArgument, validate_spec, paper_dict(), 42)
    one_line(exc, "'path'")


# --------------------------------------------------------------------------- command line


def hostile_spec(tmp_path: Path) -> Path:
    robot_dir = tmp_path / "robot"
    spec = mesh_spec(robot_dir, "tri.dae")
    (robot_dir / "tri.dae").write_text(dae("/etc/passwd"), encoding="utf-8")
    return spec


@pytest.mark.parametrize("command", ["inspect", "simulate"])
def test_cli_hostile_mesh_exits_2_with_one_error_line(tmp_path: Path, command: str) -> None:
    spec = hostile_spec(tmp_path)
    out = tmp_path / "run"
    args = [command, str(spec)] + (["--out", str(out), "--quiet"] if command == "simulate" else [])
    proc = subprocess.run(
        [sys.executable, "-m", "constrained_control.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PYTHONPATH": str(REPO / "src")},
    )
    assert proc.returncode == 2, proc.stderr
    lines = stderr_lines(proc.stderr)
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert "'/etc/passwd'" in lines[0] and "tri.dae" in lines[0]
    assert "root:x:0:0" not in proc.stdout + proc.stderr
    assert not (out / "replay.html").exists()


def test_cli_bad_urdf_and_huge_name_are_one_bounded_line(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "two_link.urdf").write_text(
        TWO_LINK.read_text(encoding="utf-8").replace('xyz="1 0 0"', 'xyz="nan 0 0"')
    )
    spec = tmp_path / "paper.toml"
    shutil.copy(PAPER, spec)
    assert main(["inspect", str(spec)]) == 2
    err = capfd.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "nan" in err[0], err
    spec.write_text(PAPER.read_text(encoding="utf-8").replace('"paper"', '"' + "n" * 300_000 + '"'))
    assert main(["inspect", str(spec)]) == 2
    err = capfd.readouterr().err.splitlines()
    assert len(err) == 1 and len(err[0]) <= MESSAGE_BOUND and "at most 200" in err[0], err
