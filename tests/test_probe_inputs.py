"""Issue 23's probe cases (items 1, 2, 4, 7 and 8): each ends in one ``error:`` line with exit
code 2 naming the right file, table and key, or in a correct run.

:data:`SPEC_CASES` and :data:`URDF_CASES` are kept in the shape of the fuzz test's seeded corpus
(``tests/test_fuzz.py``): a name, the shipped spec a case starts from and the text replacements
that make it (or the URDF text that replaces ``two_link.urdf``), so they can be folded into it.
Each runs through the command line (``simulate``, checked with the fuzz test's ``classify``)
and through the Python API.
"""

from __future__ import annotations

import base64
import shutil
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from constrained_control import ConstrainedControlError, load_robot, load_scenario
from constrained_control.control.gains import gains_from_paper
from constrained_control.errors import (
    InvalidGains,
    InvalidTrajectory,
    MimicJointRefused,
    NoPositionCoordinate,
    RobotLoadError,
    SingularMassMatrix,
    UnsafeMeshPath,
    UnsafePackageDir,
)
from constrained_control.experiment import load_experiment
from constrained_control.robot import TRUST_PACKAGE_DIRS_ENV, robot_from_urdf_text
from constrained_control.simulation.perturb import Payload, perturb_urdf
from constrained_control.surfaces import Plane
from constrained_control.task import raster_path
from constrained_control.trajectory import WaypointReference, make_motion
from test_fuzz import _cli, classify

from conftest import ROBOTS

TWO_LINK_URDF = ROBOTS / "two_link" / "two_link.urdf"
BASES = {
    "paper.toml": ROBOTS / "two_link" / "paper.toml",
    "ur5_wipe_table.toml": ROBOTS / "ur5_wipe_table.toml",
}
SECRET = "root:x:0:0:constrained-control-probe-secret"
STL = (
    "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 0.1 0 0\nvertex 0 0.1 0\n"
    "endloop\nendfacet\nendsolid t\n"
)
PLAIN_LINK2 = '<geometry><cylinder radius="0.025" length="1.0"/></geometry>'

_COSINE = 'kind = "cosine"\nstart = [-1.5707963267948966]\namplitude = 0.9\nomega = 1.26\n'
_PAPER_GAINS = (
    "alpha = 1.0                       # T11 = alpha I\n"
    "Gamma = 5.0                       # T12 = Gamma\n"
    "Rinv = 20.0 "
)
_TWO_LINK = "two_link = { a = 1.1, b = 0.35, c = 0.5 }"
_URDF_KEY = 'urdf = "two_link.urdf"'

#: (name, base spec, ((old, new), ...) replacements, parts the one error line must contain)
SPEC_CASES: list[tuple[str, str, tuple[tuple[str, str], ...], tuple[str, ...]]] = [
    # item 4: tracebacks
    ("ragged Gamma", "paper.toml", (("Gamma = 5.0 ", "Gamma = [[5.0, 0.0], [1.0]] "),),
     ("[controller]", "'Gamma'", "p rows of p numbers")),
    ("ragged Rinv", "paper.toml", (("Rinv = 20.0 ", "Rinv = [[20.0, 0.0], [1.0]] "),),
     ("[controller]", "'Rinv'", "p rows of p numbers")),
    ("ragged K", "paper.toml",
     (("force_gain = 20.0", "K = [[1.0, 0.0], [1.0]]\nforce_gain = 20.0"),),
     ("[controller]", "'K'", "p rows of p numbers")),
    ("ragged Q and R", "paper.toml",
     ((_PAPER_GAINS, "Q = [[1.0, 0.0], [1.0]]\nR = [[1.0, 0.0], [1.0]]\n#"),),
     ("[controller]", "'Q'", "p rows of p numbers")),
    ("ragged waypoints", "paper.toml",
     ((_COSINE, 'kind = "waypoints"\ntimes = [0.0, 1.0, 2.0]\n'
                'points = [[-1.5707963267948966], [1.0, 2.0], []]\n'),),
     ("[trajectory]", "'points'", "points of one size")),
    ("baumgarte 1e160", "paper.toml", (("baumgarte = 20.0", "baumgarte = 1e160"),),
     ("[simulation]", "'baumgarte'", "1000000")),
    ("raster edges 1e300", "ur5_wipe_table.toml",
     (("edges = [[0.0, 0.20, 0.0]", "edges = [[0.0, 1e300, 0.0]"),),
     ("[trajectory]", "raster's edges", "1000 m")),
    ("alpha 5e-324", "paper.toml", (("alpha = 1.0 ", "alpha = 5e-324 "),),
     ("[controller]", "'alpha'")),
    ("seed -5 with noise", "paper.toml",
     (("seed = 0", "seed = -5"), ("[simulation]", "[noise]\nq = 0.001\n\n[simulation]")),
     ("[simulation]", "'seed'", "greater than or equal to 0")),
    # item 7: accepted with the wrong meaning
    ("two_link with [[plant.link]]", "paper.toml",
     ((_TWO_LINK, _TWO_LINK + '\n[[plant.link]]\nname = "link2"\nmass = 2.0'),),
     ("[plant]", "two_link", "[[plant.link]]", "'link2'")),
    # item 8: refusals that named the wrong thing
    ("[initial] names a locked joint", "paper.toml",
     ((_URDF_KEY, _URDF_KEY + '\nlocked_joints = ["shoulder"]'),),
     ("[initial]", "'shoulder'", "locked")),
    ("locked_joints = { shoulder = nan }", "paper.toml",
     ((_URDF_KEY, _URDF_KEY + "\nlocked_joints = { shoulder = nan }"),),
     ("[robot]", "locked_joints.shoulder", "finite")),
    ("rate 5e-324", "paper.toml", (("rate = 1000.0 ", "rate = 5e-324 "),),
     ("[controller]", "'rate'", "0.001")),
    ("gravity 1e300", "paper.toml",
     (("gravity = [0.0, 0.0, -9.8]", "gravity = [0.0, 0.0, -1e300]"),),
     ("[robot]", "'gravity'", "at most 1000")),
    ("disturbance 1e300", "paper.toml", (("value = [1.0, 1.0]", "value = [1e300, 1.0]"),),
     ("[disturbance]", "'value'", "at most 1e+06")),
    ("payload 1e300", "paper.toml",
     ((_TWO_LINK, 'payload = { link = "link2", mass = 1e300 }'),),
     ("[plant.payload]", "'mass'", "at most 1e+06")),
    ("mass_scale low > high", "paper.toml", ((_TWO_LINK, "mass_scale = [2.0, 1.0]"),),
     ("[plant]", "'mass_scale'", "low <= high")),
    ("mass_scale low = 0", "paper.toml", ((_TWO_LINK, "mass_scale = [0.0, 1.0]"),),
     ("[plant]", "mass_scale", "greater than 0")),
]  # fmt: skip


def spec_text(base: str, replacements: tuple[tuple[str, str], ...]) -> str:
    text = BASES[base].read_text(encoding="utf-8")
    for old, new in replacements:
        assert old in text, (base, old)
        text = text.replace(old, new, 1)
    return text


def _utf7(text: str) -> str:
    """``text`` in UTF-7 with every character base64-encoded (no ``<`` left to see)."""
    raw = base64.b64encode(text.encode("utf-16-be")).decode("ascii").rstrip("=")
    return f"+{raw}-"


def hidden_doctype_urdf() -> bytes:
    """The two-link URDF declared UTF-7 with a DOCTYPE and an entity hidden in a processing
    instruction: read as UTF-8 (what the old check and Pinocchio saw) it is plain XML; read as
    UTF-7 (what lxml and yourdfpy honour) it defines and uses an entity."""
    text = TWO_LINK_URDF.read_text(encoding="utf-8").split("-->", 1)[1]
    hidden = f'?><!DOCTYPE robot [<!ENTITY e "{SECRET}">]><?y'
    text = text.replace('<robot name="two_link">', f'<robot name="{_utf7("&")}e;">')
    head = f'<?xml version="1.0" encoding="UTF-7"?>\n<?x {_utf7(hidden)}?>'
    return (head + text).encode("ascii")


def utf16_urdf() -> bytes:
    text = TWO_LINK_URDF.read_text(encoding="utf-8")
    text = text.replace('<?xml version="1.0"?>', '<?xml version="1.0" encoding="UTF-16"?>')
    return text.encode("utf-16")


def mimic_urdf() -> str:
    text = TWO_LINK_URDF.read_text(encoding="utf-8")
    old = '<child link="link2"/>'
    assert old in text
    return text.replace(old, old + '\n    <mimic joint="shoulder" multiplier="1" offset="0"/>')


def one_dof_urdf() -> str:
    return """<?xml version="1.0"?>
<robot name="one">
  <link name="base"/>
  <joint name="j" type="revolute">
    <parent link="base"/><child link="l"/>
    <axis xyz="0 -1 0"/><limit lower="-3" upper="3" effort="100" velocity="10"/>
  </joint>
  <link name="l">
    <inertial><origin xyz="0.5 0 0"/><mass value="1"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <joint name="tip_joint" type="fixed"><parent link="l"/><child link="tip"/>
    <origin xyz="1 0 0"/></joint>
  <link name="tip"/>
</robot>
"""


ONE_DOF_SPEC = """[robot]
urdf = "two_link.urdf"
[[constraint]]
frame = "tip"
surface = "plane"
point = [0.0, 0.0, 0.0]
normal = [0.0, 0.0, 1.0]
"""

#: (name, URDF bytes or text for two_link.urdf, spec text (None: paper.toml), parts | None)
#: parts None: the run must be ok.
URDF_CASES: list[tuple[str, Callable[[], bytes | str], str | None, tuple[str, ...] | None]] = [
    ("1-DoF URDF with a plane", one_dof_urdf, ONE_DOF_SPEC,
     ("[[constraint]]", "no position coordinate", "nv = 1")),
    ("<mimic> joint", mimic_urdf, None, ("'elbow'", "mimics 'shoulder'", "locked_joints")),
    ("UTF-7 DOCTYPE hidden in a PI", hidden_doctype_urdf, None, ("DOCTYPE", "'utf-7'")),
    ("UTF-16 URDF", utf16_urdf, None, None),
]  # fmt: skip


def _write_case(folder: Path, urdf: bytes | str, spec: str) -> Path:
    folder.mkdir(parents=True)
    data = urdf.encode("utf-8") if isinstance(urdf, str) else urdf
    (folder / "two_link.urdf").write_bytes(data)
    path = folder / "spec.toml"
    path.write_text(spec, encoding="utf-8")
    return path


def _check_cli(name: str, spec: Path, parts: tuple[str, ...] | None) -> str:
    """Run ``simulate``; return "" when the outcome is right, else what is wrong."""
    out = spec.parent / "run"
    res = _cli("simulate", str(spec), "--out", str(out), "--duration", "0.02", "--quiet")
    outcome = classify(name, res.returncode, res.stderr, out)
    want = "ok" if parts is None else "refused"
    if outcome.kind != want:
        return f"{name}: {outcome.kind} (want {want}): {outcome.detail} {res.stderr[-400:]}"
    if parts is not None:
        line = next(ln for ln in res.stderr.splitlines() if ln.startswith("error: "))
        missing = [p for p in (str(spec), *parts) if p not in line]
        if missing:
            return f"{name}: {missing} not in {line!r}"
    return ""


def test_probe_cases_through_the_cli(tmp_path: Path) -> None:
    jobs: list[tuple[str, Path, tuple[str, ...] | None]] = []
    for i, (name, base, replacements, parts) in enumerate(SPEC_CASES):
        folder = tmp_path / f"spec{i}"
        spec = _write_case(folder, TWO_LINK_URDF.read_bytes(), spec_text(base, replacements))
        jobs.append((name, spec, parts))
    for i, (name, make, text, parts) in enumerate(URDF_CASES):
        spec_body = text if text is not None else BASES["paper.toml"].read_text(encoding="utf-8")
        jobs.append((name, _write_case(tmp_path / f"urdf{i}", make(), spec_body), parts))
    with ThreadPoolExecutor(2) as pool:
        problems = [p for p in pool.map(lambda job: _check_cli(*job), jobs) if p]
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize(
    ("name", "base", "replacements", "parts"), SPEC_CASES, ids=[c[0] for c in SPEC_CASES]
)
def test_probe_spec_cases_through_the_python_api(
    tmp_path: Path, name: str, base: str, replacements, parts: tuple[str, ...]
) -> None:
    spec = _write_case(tmp_path / "case", TWO_LINK_URDF.read_bytes(), spec_text(base, replacements))
    with pytest.raises(ConstrainedControlError) as info:
        load_experiment(spec)
    msg = str(info.value)
    assert "\n" not in msg
    for part in (str(spec), *parts):
        assert part in msg, f"{part!r} not in {msg!r}"


# ------------------------------------------------------------------------- Python API (item 4)


@pytest.mark.parametrize("argument", ["Gamma", "Rinv", "K"])
def test_ragged_gain_matrices_are_invalid_gains(argument: str) -> None:
    kwargs = {"alpha": 1.0, "Gamma": 5.0, "Rinv": 20.0, "K": None, argument: [[1.0, 0.0], [1.0]]}
    with pytest.raises(InvalidGains) as info:
        gains_from_paper(**kwargs)
    assert info.value.condition == "shape" and argument in str(info.value)


@pytest.mark.parametrize("alpha", [5e-324, 1e-200, 1e200])
def test_alpha_that_over_or_underflows_is_invalid_gains(alpha: float) -> None:
    with pytest.raises(InvalidGains) as info:
        gains_from_paper(alpha, 5.0, 20.0)
    assert info.value.condition == "alpha_not_positive" and "alpha" in str(info.value)


def test_ragged_waypoints_are_invalid_trajectories() -> None:
    ragged = [[0.0], [1.0, 2.0], []]
    with pytest.raises(InvalidTrajectory, match="waypoint points"):
        make_motion("waypoints", 1, np.zeros(1), times=[0.0, 1.0, 2.0], points=ragged)
    with pytest.raises(InvalidTrajectory, match="waypoint points"):
        WaypointReference(np.array([0.0, 1.0, 2.0]), ragged)  # type: ignore[arg-type]
    with pytest.raises(InvalidTrajectory, match="k points of p values"):
        WaypointReference(np.array([0.0, 1.0]), np.zeros((2, 0)))


@pytest.mark.parametrize(
    "edges", [[[0.0, 1e300, 0.0], [0.15, 0.0, 0.0]], [[0.2, 0.0, 0.0], [0.0, 1e200, 0.0]]]
)
def test_raster_edges_that_overflow_are_invalid_trajectories(edges) -> None:
    table = Plane([0.0, 0.0, 0.3], [0.0, 0.0, 1.0])
    with pytest.raises(InvalidTrajectory, match="edges"):
        raster_path(table, [0.4, 0.0, 0.3], edges, 0.05, 0.15)
    with pytest.raises(InvalidTrajectory, match="edges"):
        raster_path(table, [0.4, 0.0, 0.3], [[0.2, 0.0], [0.1]], 0.05, 0.15)


def test_one_dof_robot_with_a_plane_is_refused_before_any_computation(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from constrained_control.constraint import ConstraintSet

    def boom(*args, **kwargs):
        raise AssertionError("computed (and compiled) a Jacobian for a model without motion")

    monkeypatch.setattr(ConstraintSet, "compute_jacobian", boom)
    spec = _write_case(tmp_path / "one", one_dof_urdf(), ONE_DOF_SPEC)
    with pytest.raises(NoPositionCoordinate) as info:
        load_scenario(spec)
    assert (info.value.rows, info.value.nv) == (1, 1)
    assert "no position coordinate" in str(info.value) and "[[constraint]]" in str(info.value)


def test_truth_plant_with_a_huge_payload_names_the_mass() -> None:
    plant = perturb_urdf(TWO_LINK_URDF, payload=Payload("link2", 1e300))
    with pytest.raises(SingularMassMatrix) as info:
        robot_from_urdf_text(plant, name="two_link (truth plant)", gravity=[0.0, 0.0, -9.8])
    msg = str(info.value)
    assert "1e+300 kg" in msg and "payload" in msg and "move no mass" not in msg
    assert "truth plant" in msg


# ------------------------------------------------------------------------- mimic (item 7)


def test_mimic_joint_is_refused_unless_locked() -> None:
    with pytest.raises(MimicJointRefused) as info:
        robot_from_urdf_text(mimic_urdf())
    assert (info.value.joint, info.value.leader) == ("elbow", "shoulder")
    assert "lock it" in str(info.value) and "<mimic>" in str(info.value)
    robot = robot_from_urdf_text(mimic_urdf(), locked_joints=["elbow"])
    assert robot.nv == 1


def test_panda_loads_with_its_mimic_finger_locked_only() -> None:
    with pytest.raises(MimicJointRefused, match="panda_finger_joint2"):
        load_robot(example="panda")
    fingers = ["panda_finger_joint1", "panda_finger_joint2"]
    assert load_robot(example="panda", locked_joints=fingers).nv == 7


# ------------------------------------------------------------------------- XML (issue item 2)


def test_utf7_doctype_hidden_from_the_utf8_view_is_refused(tmp_path: Path) -> None:
    urdf = tmp_path / "two_link.urdf"
    urdf.write_bytes(hidden_doctype_urdf())
    for load in (lambda: load_robot(urdf), lambda: perturb_urdf(urdf)):
        with pytest.raises(RobotLoadError) as info:
            load()
        assert "DOCTYPE" in str(info.value) and SECRET not in str(info.value)


def test_plain_utf7_doctype_is_refused(tmp_path: Path) -> None:
    decl = '<!DOCTYPE robot [<!ENTITY e "x">]>'
    body = '<robot name="&e;"><link name="a"/></robot>\n'
    urdf = tmp_path / "r.urdf"
    urdf.write_bytes(f'<?xml version="1.0" encoding="UTF-7"?>\n{_utf7(decl)}\n{body}'.encode())
    with pytest.raises(RobotLoadError, match="DOCTYPE"):
        load_robot(urdf)


def test_utf16_urdf_loads_the_same_robot_and_plant(tmp_path: Path) -> None:
    urdf = tmp_path / "two_link.urdf"
    urdf.write_bytes(utf16_urdf())
    robot = load_robot(urdf, gravity=[0.0, 0.0, -9.8])
    nominal = load_robot(TWO_LINK_URDF, gravity=[0.0, 0.0, -9.8])
    assert robot.joint_names == nominal.joint_names
    q = np.array([0.3, 1.1])
    M = pin.crba(robot.model, robot.model.createData(), q)
    np.testing.assert_allclose(M, pin.crba(nominal.model, nominal.model.createData(), q))
    assert robot.urdf_text is not None and "encoding" not in robot.urdf_text
    plant = perturb_urdf(urdf, text=robot.urdf_text)
    assert plant == perturb_urdf(urdf)  # the file, read the same way
    assert '<mass value="0.8"' in plant


def test_nominal_and_plant_read_the_same_text(tmp_path: Path) -> None:
    """The plant is built from the nominal robot's own text when given it, not the file."""
    urdf = tmp_path / "two_link.urdf"
    shutil.copy(TWO_LINK_URDF, urdf)
    robot = load_robot(urdf)
    urdf.write_text(TWO_LINK_URDF.read_text().replace('value="0.8"', 'value="5.0"'))
    assert '<mass value="0.8"' in perturb_urdf(urdf, text=robot.urdf_text)


# ------------------------------------------------------------------------- package_dirs (item 1)


def _leak_case(folder: Path, package_dirs: str, mesh: str) -> Path:
    text = TWO_LINK_URDF.read_text(encoding="utf-8")
    assert PLAIN_LINK2 in text
    urdf = text.replace(PLAIN_LINK2, f'<geometry><mesh filename="{mesh}"/></geometry>')
    spec = BASES["paper.toml"].read_text(encoding="utf-8")
    spec = spec.replace(_URDF_KEY, f"{_URDF_KEY}\npackage_dirs = {package_dirs}", 1)
    return _write_case(folder, urdf, spec)


@pytest.fixture
def secret_stl(tmp_path: Path) -> Path:
    """A valid STL outside every allowed root whose bytes carry a recognisable secret."""
    outside = tmp_path / "outside"
    outside.mkdir()
    path = outside / "secret.stl"
    path.write_text(STL.replace("solid t", "solid " + SECRET, 1), encoding="utf-8")
    return path


def _leaks(folder: Path, secret: Path, *texts: str) -> list[str]:
    data = secret.read_bytes()
    needles = [SECRET.encode(), data, base64.b64encode(data)]
    found = [t[:80] for t in texts if any(n.decode() in t for n in needles)]
    for path in folder.rglob("*"):
        if path.is_file() and any(n in path.read_bytes() for n in needles):
            found.append(str(path))
    return found


@pytest.mark.parametrize("package_dirs", ['["/"]', '["../../../.."]'])
def test_package_dirs_cannot_open_the_whole_disk(
    tmp_path: Path, secret_stl: Path, package_dirs: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv(TRUST_PACKAGE_DIRS_ENV, raising=False)  # the CLI inherits it too
    spec = _leak_case(tmp_path / "a" / "b" / "case", package_dirs, str(secret_stl))
    with pytest.raises(UnsafePackageDir) as info:
        load_scenario(spec)
    assert "package_dirs" in str(info.value) and TRUST_PACKAGE_DIRS_ENV in str(info.value)
    out = spec.parent / "run"
    res = _cli("simulate", str(spec), "--out", str(out), "--duration", "0.02", "--quiet")
    outcome = classify("package_dirs", res.returncode, res.stderr, out)
    assert outcome.kind == "refused" and "package_dirs" in outcome.detail, outcome
    assert not _leaks(tmp_path / "a", secret_stl, res.stdout, res.stderr)


def test_package_dirs_home_and_root_refused_beside_allowed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    home = tmp_path / "home"
    robot_dir = home / "robots" / "arm"
    robot_dir.mkdir(parents=True)
    shutil.copy(TWO_LINK_URDF, robot_dir / "two_link.urdf")
    (home / "robots" / "meshes").mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.delenv(TRUST_PACKAGE_DIRS_ENV, raising=False)
    urdf = robot_dir / "two_link.urdf"
    for bad, why in (("/", "root"), (str(home), "home folder"), ("..", "above the spec")):
        with pytest.raises(UnsafePackageDir, match=why):
            load_robot(urdf, package_dirs=[bad], base_dir=robot_dir)
    # a folder beside the spec's, inside it, or the spec's own folder is fine
    for good in ("../meshes", ".", str(robot_dir)):
        load_robot(urdf, package_dirs=[good], base_dir=robot_dir)
    # the explicit opt-in (outside the spec, which is untrusted input)
    load_robot(urdf, package_dirs=["/"], base_dir=robot_dir, trust_package_dirs=True)
    monkeypatch.setenv(TRUST_PACKAGE_DIRS_ENV, "1")
    load_robot(urdf, package_dirs=["/"], base_dir=robot_dir)


def test_trusted_package_dirs_still_type_check_meshes_by_content(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    secret = tmp_path / "outside" / "secret.stl"
    secret.parent.mkdir()
    secret.write_text(SECRET + "\n")  # not an STL
    monkeypatch.setenv(TRUST_PACKAGE_DIRS_ENV, "1")
    spec = _leak_case(tmp_path / "case", '["/"]', str(secret))
    with pytest.raises(UnsafeMeshPath, match="not an STL"):
        load_scenario(spec)


def test_mesh_and_texture_inside_the_robot_folder_are_type_checked(tmp_path: Path) -> None:
    # a secret renamed .stl inside the robot's folder: before, it was embedded as a mesh
    spec = _leak_case(tmp_path / "case", "[]", "leak.stl")
    (spec.parent / "leak.stl").write_text(SECRET + "\n")
    with pytest.raises(UnsafeMeshPath, match="not an STL"):
        load_scenario(spec)
    (spec.parent / "leak.stl").write_text("v 0 0 0\n" + SECRET + "\n")
    with pytest.raises(UnsafeMeshPath, match="not an STL"):
        load_scenario(spec)
    # a DAE whose texture is a text file
    spec = _leak_case(tmp_path / "dae", "[]", "tri.dae")
    from test_untrusted_input import dae

    (spec.parent / "tri.dae").write_text(dae("notes.png"), encoding="utf-8")
    (spec.parent / "notes.png").write_text(SECRET + "\n")
    with pytest.raises(UnsafeMeshPath, match="not an image"):
        load_scenario(spec)


def test_dae_texture_outside_through_package_dirs_is_refused(tmp_path: Path) -> None:
    from test_untrusted_input import TEXTURE_BYTES, dae

    texture = tmp_path / "outside" / "secret.png"
    texture.parent.mkdir()
    texture.write_bytes(TEXTURE_BYTES + SECRET.encode())  # a PNG by its first bytes
    spec = _leak_case(tmp_path / "a" / "b" / "case", '["../../.."]', "tri.dae")
    (spec.parent / "tri.dae").write_text(dae(str(texture)), encoding="utf-8")
    with pytest.raises(UnsafePackageDir):
        load_scenario(spec)
    spec.write_text(spec.read_text().replace('package_dirs = ["../../.."]', "package_dirs = []"))
    with pytest.raises(UnsafeMeshPath, match="outside"):
        load_scenario(spec)


def test_utf16_dae_with_an_entity_texture_is_refused(tmp_path: Path) -> None:
    """The old check looked for b"init_from" in the raw bytes, which UTF-16 hides."""
    from test_untrusted_input import dae

    spec = _leak_case(tmp_path / "case", "[]", "tri.dae")
    text = dae("&secret;").replace(
        '<?xml version="1.0" encoding="utf-8"?>',
        '<?xml version="1.0" encoding="UTF-16"?>\n<!DOCTYPE c [<!ENTITY secret "/etc/passwd">]>',
    )
    (spec.parent / "tri.dae").write_bytes(text.encode("utf-16"))
    with pytest.raises(UnsafeMeshPath, match="DOCTYPE"):
        load_scenario(spec)
    (spec.parent / "tri.dae").write_bytes(dae("/etc/passwd").encode("utf-16"))
    with pytest.raises(UnsafeMeshPath):
        load_scenario(spec)


def test_environment_opt_in_is_documented() -> None:
    readme = (ROBOTS.parent / "README.md").read_text(encoding="utf-8")
    assert TRUST_PACKAGE_DIRS_ENV in readme
