"""Robot layer: a URDF (or an example-robot-data robot) as a Pinocchio model.

First box of the pipeline (conventions §1). :func:`load_robot` reads and checks the URDF,
builds the kinematic/dynamic :class:`pinocchio.Model`, locks the requested joints,
applies a gravity override and keeps what is needed to build the visual and collision
geometry later (for rendering). Only models with ``nq == nv`` (revolute and prismatic
joints) are accepted, since the reduction of :mod:`constrained_control.reduced` works in
joint coordinates.

A URDF is untrusted input (README "Errors"). Before Pinocchio sees it, its size is bounded
(:data:`MAX_URDF_BYTES`, :data:`MAX_LINKS` links and joints, :data:`MAX_DEPTH` joints in a
chain, :data:`MAX_NESTING` levels of XML, :data:`MAX_NAME` characters per name: Pinocchio's
parser crashes on a 5,000-link chain); every mesh and texture it names must lie inside the
allowed roots (:mod:`constrained_control.mesh_paths`); and after it is built, its inertial
parameters must be those of rigid bodies and M(q) must be positive definite
(:func:`check_nominal_inertias`).
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import math
import os
import tempfile
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
import pinocchio as pin

from . import _validate as arg
from . import _xml
from .errors import (
    InconsistentInertia,
    InvalidArgument,
    JointNotFound,
    MimicJointRefused,
    ModelTooLarge,
    RobotLoadError,
    SingularMassMatrix,
    UnknownExampleRobot,
    UnsafePackageDir,
    UnsupportedModel,
    clip,
    echo,
    echo_names,
    echo_path,
    os_problem,
)
from .mesh_paths import allowed_roots, check_geometry_model, check_urdf_meshes

#: Short names for the example-robot-data URDFs most used with this toolkit. Every other URDF
#: of the package is reachable by its file stem (e.g. ``"double_pendulum_simple"``).
EXAMPLE_ALIASES: dict[str, str] = {
    "ur3": "ur_description/urdf/ur3_robot.urdf",
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "ur10": "ur_description/urdf/ur10_robot.urdf",
    "panda": "panda_description/urdf/panda.urdf",
    "double_pendulum": "double_pendulum_description/urdf/double_pendulum.urdf",
}

#: Largest URDF [bytes] (the largest example-robot-data URDF has 133 kB).
MAX_URDF_BYTES = 10_000_000
#: Most ``<link>`` (and most ``<joint>``) elements; Pinocchio's parser needs memory and stack
#: growing with the chain and crashes (segmentation fault) at a 5,000-link chain.
MAX_LINKS = 1000
#: Most joints from the root to any link.
MAX_DEPTH = 256
#: Most levels of XML elements inside elements (a URDF needs 6).
MAX_NESTING = 64
#: Most characters of a robot, link or joint name.
MAX_NAME = 200

_EIG_TOL = 1e-12  # [kg m²] allowed negative eigenvalue / triangle-inequality slack
#: M(q) counts as singular when λmin(M) <= _SINGULAR_RATIO λmax(M).
_SINGULAR_RATIO = 1e-12
#: Random configurations (seeded) tried when M is singular at the neutral configuration.
_MASS_MATRIX_TRIALS = 3
#: A body heavier than this [kg] makes M(q) unresolvable next to a robot's other bodies.
MAX_BODY_MASS = 1e6


def example_robots_dir() -> Path:
    """Return the ``robots`` folder shipped by the installed ``example-robot-data`` wheel.

    Found through the package metadata, so the (version-pinning) loaders package is not
    needed (conventions §8).

    Raises:
        RobotLoadError: When example-robot-data is not installed.
    """
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:
        raise RobotLoadError(
            "example-robot-data",
            "the example-robot-data package is not installed; pip install example-robot-data",
        ) from exc
    return Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))


def available_example_robots() -> dict[str, Path]:
    """Map every example robot name to its URDF path (aliases first, then file stems)."""
    root = example_robots_dir()
    found: dict[str, Path] = {}
    for alias, rel in EXAMPLE_ALIASES.items():
        if (root / rel).is_file():
            found[alias] = root / rel
    for path in sorted(root.glob("*/urdf/*.urdf")):
        found.setdefault(path.stem, path)
    return found


def resolve_example_robot(name: str) -> tuple[Path, list[Path]]:
    """Return (URDF path, package directories) of an example-robot-data robot.

    Raises:
        UnknownExampleRobot: When ``name`` is not one of :func:`available_example_robots`.
        InvalidArgument: ``name`` is not a str.
    """
    arg.string(name, "name")
    robots = available_example_robots()
    if name not in robots:
        raise UnknownExampleRobot(name, sorted(robots))
    # Meshes are written package://example-robot-data/robots/..., so the package
    # directory is the parent of the folder named example-robot-data.
    return robots[name], [example_robots_dir().parent.parent]


def normalised_urdf_text(path: str, data: bytes | str) -> str:
    """The URDF text every reader of this robot gets, decoded and checked once.

    The bytes (or text) are parsed with entities, DTDs and network access off, in whatever
    encoding the document declares (:func:`constrained_control._xml.parse`), and any DOCTYPE
    or entity is refused. The result is the text Pinocchio (the nominal model), yourdfpy (the
    truth plant, :mod:`~constrained_control.simulation.perturb`) and the checks here all read:
    the file's own text when it is UTF-8 (or declares nothing else), otherwise (UTF-16,
    UTF-7 ...) the parsed document written out again as text without an XML declaration. A
    ``str`` is taken as decoded already: an XML declaration naming another encoding is dropped.

    Raises:
        RobotLoadError: Malformed XML, an unsupported encoding, or a DOCTYPE / ENTITY
            declaration (whatever the encoding it is written in).
        ModelTooLarge: More than :data:`MAX_URDF_BYTES`, or XML nested deeper than libxml2's
            256 levels.
    """
    if len(data) > MAX_URDF_BYTES:
        unit = "bytes" if isinstance(data, bytes) else "characters"
        raise ModelTooLarge(
            path,
            "bytes",
            len(data),
            MAX_URDF_BYTES,
            f"{len(data)} {unit}, more than the {MAX_URDF_BYTES} a URDF may have",
        )
    text = data if isinstance(data, str) else _xml.utf8_view(data)
    if text is not None:
        _refuse_declarations(path, text)
    try:
        root = _xml.parse(data)
    except _xml.XmlRefused as exc:
        raise _xml_refusal(path, exc, data) from exc
    if isinstance(data, str):
        enc = _xml.declared_encoding(data)
        return data if enc is None or enc in _xml.UTF8_NAMES else _xml.strip_declaration(data)
    return text if text is not None else _xml.serialise(root)


def _refuse_declarations(path: str, text: str) -> None:
    found = _xml.doctype_line(text)
    if found is not None:
        kind, line = found
        raise RobotLoadError(
            path,
            f"line {line}: XML {kind} declarations are refused "
            "(entity expansion is unsafe); remove them and write the values out",
        )


def _xml_refusal(path: str, exc: _xml.XmlRefused, data: bytes | str) -> RobotLoadError:
    if exc.kind == "depth":
        return ModelTooLarge(
            path,
            "nesting",
            257,
            MAX_NESTING,
            f"XML elements nested more than {MAX_NESTING} deep; a URDF needs 6 levels",
        )
    if exc.kind == "doctype":
        enc = _xml.declared_encoding(data) if isinstance(data, str) else None
        if isinstance(data, bytes):
            head = data[:200].decode("latin-1")
            enc = _xml.declared_encoding(head)
        written = f" (written in the declared encoding {echo(enc)})" if enc else ""
        return RobotLoadError(
            path,
            f"{exc.problem}{written}: XML DOCTYPE and ENTITY declarations are refused "
            "(entity expansion is unsafe); remove them and write the values out",
        )
    return RobotLoadError(path, f"{exc.problem}; fix the file")


def read_urdf_text(path: str | Path) -> str:
    """Read a URDF file and return :func:`normalised_urdf_text` of its bytes.

    Raises:
        RobotLoadError: Missing, unreadable, malformed or unsafe (one line).
        ModelTooLarge: Larger than :data:`MAX_URDF_BYTES`.
        InvalidArgument: ``path`` is not a path.
    """
    file = arg.path(path, "path")
    label = str(file)
    try:
        if not file.is_file():
            raise RobotLoadError(label, "file not found; check the path (relative to the spec)")
        size = file.stat().st_size
        if size > MAX_URDF_BYTES:
            raise ModelTooLarge(
                label,
                "bytes",
                size,
                MAX_URDF_BYTES,
                f"file is {size} bytes, more than the {MAX_URDF_BYTES} a URDF may have",
            )
        with file.open("rb") as handle:
            data = handle.read(MAX_URDF_BYTES + 1)
    except OSError as exc:
        raise RobotLoadError(label, os_problem(exc, label)) from exc
    return normalised_urdf_text(label, data)


def check_urdf_text(path: str, text: str) -> ET.Element:
    """Refuse URDF text that is not plain, well-formed XML with a ``<robot>`` root, or that is
    too large for Pinocchio; return the parsed ``<robot>`` element.

    XML entity and DOCTYPE declarations are refused outright, whatever the encoding they are
    written in (:func:`normalised_urdf_text`): they are never needed in a URDF and entity
    expansion ("billion laughs") can hang a parser or exhaust memory. The size bounds
    (:data:`MAX_URDF_BYTES`, :data:`MAX_NESTING`, :data:`MAX_LINKS`, :data:`MAX_DEPTH`,
    :data:`MAX_NAME`) are checked before Pinocchio parses anything.

    Raises:
        RobotLoadError: Naming the line and what is wrong.
        ModelTooLarge: A size bound is exceeded (its ``quantity``, ``value`` and ``limit``).
        InvalidArgument: ``text`` is not a str.
    """
    arg.string(text, "text")
    text = normalised_urdf_text(path, text)
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise RobotLoadError(path, f"malformed XML ({clip(str(exc))}); fix the file") from exc
    if root.tag != "robot":
        raise RobotLoadError(path, f"root element is <{echo(root.tag)[1:-1]}>, expected <robot>")
    if root.find("link") is None:
        raise RobotLoadError(path, "the <robot> has no <link>; a URDF needs at least one link")
    _check_urdf_size(path, root)
    return root


def check_mimic_joints(path: str, root: ET.Element, locked: Sequence[str]) -> None:
    """Refuse a ``<mimic>`` joint that is not locked.

    Pinocchio builds a mimic joint as an independent joint (one more coordinate, actuated on
    its own), which is not the robot the URDF describes; this toolkit does not model the
    coupling. A locked mimic joint (the Panda's second finger) is held at its value.

    Raises:
        MimicJointRefused: Naming the joint, the joint it mimics and the fix.
    """
    for joint in root.findall("joint"):
        mimic = joint.find("mimic")
        name = str(joint.get("name") or "")
        if mimic is None or joint.get("type") == "fixed" or name in locked:
            continue
        leader = str(mimic.get("joint") or "")
        raise MimicJointRefused(
            path,
            name,
            leader,
            f"joint {echo(name)} mimics {echo(leader)} (<mimic>), a coupling this toolkit does "
            "not model (Pinocchio would make it a joint of its own, driven independently); lock "
            "it ([robot] locked_joints) or remove its <mimic> element to make it an independent "
            "joint",
        )


def _check_urdf_size(path: str, root: ET.Element) -> None:
    nesting = _nesting(root)
    if nesting > MAX_NESTING:
        raise ModelTooLarge(
            path,
            "nesting",
            nesting,
            MAX_NESTING,
            f"XML elements nested more than {MAX_NESTING} deep; a URDF needs 6 levels",
        )
    links, joints = root.findall("link"), root.findall("joint")
    for kind, items in (("link", links), ("joint", joints)):
        if len(items) > MAX_LINKS:
            raise ModelTooLarge(
                path,
                f"{kind}s",
                len(items),
                MAX_LINKS,
                f"{len(items)} <{kind}> elements, more than the {MAX_LINKS} a model may have; "
                "split the robot into smaller URDFs",
            )
    named = [("robot", root)] + [("link", el) for el in links] + [("joint", el) for el in joints]
    for kind, el in named:
        name = el.get("name") or ""
        if len(name) > MAX_NAME:
            raise ModelTooLarge(
                path,
                "name",
                len(name),
                MAX_NAME,
                f"a {kind} name {echo(name, 40)} is longer than {MAX_NAME} characters; shorten it",
            )
    parent: dict[str, str] = {}
    for joint in joints:
        p, c = joint.find("parent"), joint.find("child")
        if p is not None and c is not None and p.get("link") and c.get("link"):
            parent.setdefault(str(c.get("link")), str(p.get("link")))
    depth: dict[str, int] = {}
    for link in parent:
        chain: list[str] = []
        node: str | None = link
        while node is not None and node not in depth and node not in chain:
            chain.append(node)
            node = parent.get(node)
        base = depth.get(node, 0) if node is not None else -1
        for k, name in enumerate(reversed(chain)):
            depth[name] = base + k + 1
        deepest = depth.get(link, 0)
        if deepest > MAX_DEPTH:
            raise ModelTooLarge(
                path,
                "depth",
                deepest,
                MAX_DEPTH,
                f"link {echo(link, 40)} is {deepest} joints from the root, more than the "
                f"{MAX_DEPTH} a chain may have",
            )


def _nesting(root: ET.Element) -> int:
    deepest = 0
    stack = [(root, 1)]
    while stack:
        el, level = stack.pop()
        deepest = max(deepest, level)
        if deepest > MAX_NESTING:
            break
        stack.extend((child, level + 1) for child in el)
    return deepest


@contextlib.contextmanager
def _captured_stderr() -> Iterator[list[str]]:
    """Capture what C++ code writes to file descriptor 2 (urdfdom's parse errors).

    Yields a list that, after the block, holds the captured lines; nothing reaches the
    terminal, so a refused URDF gives one error line, not the parser's log too.
    """
    lines: list[str] = []
    try:
        saved = os.dup(2)
    except OSError:  # no stderr to redirect
        yield lines
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            raw = tmp.read(64_000).decode("utf-8", "replace")
            lines.extend(ln.strip() for ln in raw.splitlines() if ln.strip())


def _parser_message(exc: BaseException, lines: Sequence[str]) -> str:
    errors = [ln for ln in lines if ln.lower().startswith("error")]
    first = errors[0] if errors else ""
    return clip(f"{exc}: {first}" if first else str(exc))


@dataclass(eq=False)
class Robot:
    """A fixed-base robot as a Pinocchio model, with joints optionally locked.

    Attributes:
        model: The :class:`pinocchio.Model` after locking (the one every later stage uses).
        name: A display name (the URDF's robot name or the example name).
        urdf_path: The URDF the model was built from (None when built from XML text).
        package_dirs: Folders searched for ``package://`` and relative mesh paths.
        locked_joints: Names of the joints locked at their reference position.
        full_model: The model before locking.
        q_reference: Configuration of ``full_model`` at which locked joints are held (a locked
            joint's value there is its :attr:`locked_values` entry; the others are zero).
        urdf_text: The URDF text the model was built from.
        allowed_roots: The folders its meshes and textures may be read from (symbolic
            links resolved; see :mod:`constrained_control.mesh_paths`). Empty: the URDF's
            folder, ``package_dirs`` and the example-robot-data tree.
    """

    model: pin.Model
    name: str
    urdf_path: Path | None
    package_dirs: list[Path] = field(default_factory=list)
    locked_joints: tuple[str, ...] = ()
    full_model: pin.Model | None = None
    q_reference: np.ndarray | None = None
    urdf_text: str | None = None
    allowed_roots: tuple[Path, ...] = ()
    locked_values: tuple[float, ...] = ()

    @property
    def locked(self) -> dict[str, float]:
        """Locked joint name → the value it is locked at [rad or m] (0 for the list form)."""
        values = self.locked_values or (0.0,) * len(self.locked_joints)
        return dict(zip(self.locked_joints, values, strict=True))

    @property
    def limits(self) -> JointLimits:
        """The URDF's joint limits of :attr:`model` (after locking); see :func:`joint_limits`."""
        return joint_limits(self.model)

    def __repr__(self) -> str:
        locked = f", locked {list(self.locked_joints)}" if self.locked_joints else ""
        src = f", {self.urdf_path.name}" if self.urdf_path is not None else ""
        return f"Robot({self.name}: nv = {self.nv}{locked}{src})"

    @property
    def nq(self) -> int:
        """Number of configuration coordinates (equals :attr:`nv`)."""
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        """Number of velocity coordinates (joints)."""
        return int(self.model.nv)

    @property
    def joint_names(self) -> list[str]:
        """Names of the movable joints, in Pinocchio (q, v, τ) order."""
        return [str(n) for n in list(self.model.names)[1:]]

    @property
    def joint_names_v(self) -> list[str]:
        """A name per velocity index (nv,): the joint's name, or ``name[k]`` for a
        multi-DOF joint's k-th coordinate."""
        out: list[str] = []
        for i in range(1, self.model.njoints):
            name, nv = str(self.model.names[i]), int(self.model.joints[i].nv)
            out.extend([name] if nv == 1 else [f"{name}[{k}]" for k in range(nv)])
        return out

    @property
    def frame_names(self) -> list[str]:
        """Names of all frames (links, joints, fixed frames) of the model."""
        return [str(f.name) for f in self.model.frames]

    def frame_id(self, name: str) -> int:
        """Return the index of frame ``name``.

        Raises:
            FrameNotFound: Listing the model's frames when there is none of that name.
            InvalidArgument: ``name`` is not a str.
        """
        from .errors import FrameNotFound

        arg.string(name, "name")
        if not self.model.existFrame(name):
            raise FrameNotFound(name, self.frame_names)
        return int(self.model.getFrameId(name))

    def joint_v_index(self, name: str) -> int:
        """Return the velocity index (column of J, entry of v and τ) of joint ``name``.

        Raises:
            JointNotFound: Listing the movable joints when there is none of that name.
            InvalidArgument: ``name`` is not a str.
        """
        arg.string(name, "name")
        names = self.joint_names_v
        if name not in names:
            raise JointNotFound(name, names)
        return names.index(name)

    def neutral(self) -> np.ndarray:
        """The neutral configuration (all joints at zero) (nq,) [rad or m]."""
        return np.asarray(pin.neutral(self.model), dtype=float)

    @cached_property
    def visual_model(self) -> pin.GeometryModel:
        """The visual geometry (built on first use, after locking; its files checked).

        Raises:
            UnsafeMeshPath: A mesh or texture outside :attr:`allowed_roots`.
            RobotLoadError: Pinocchio cannot load the geometry.
        """
        return self._build_geometry(pin.GeometryType.VISUAL)

    @cached_property
    def collision_model(self) -> pin.GeometryModel:
        """The collision geometry (built on first use, after locking; its files checked).

        The viewer loads it too (hidden), so it obeys the same rule as :attr:`visual_model`.
        """
        return self._build_geometry(pin.GeometryType.COLLISION)

    @property
    def roots(self) -> tuple[Path, ...]:
        """The folders this robot's meshes and textures may be read from."""
        if self.allowed_roots:
            return self.allowed_roots
        own = [self.urdf_path.parent] if self.urdf_path is not None else []
        return allowed_roots([*own, *self.package_dirs])

    def _build_geometry(self, kind: pin.GeometryType) -> pin.GeometryModel:
        full = self.full_model if self.full_model is not None else self.model
        dirs = [str(p) for p in self.package_dirs]
        label = str(self.urdf_path) if self.urdf_path is not None else "<urdf text>"
        roots = self.roots
        text = self.urdf_text
        if text is None and self.urdf_path is not None:
            text = read_urdf_text(self.urdf_path)
        # what assimp will open, checked before it opens it; then what the viewer will open
        check_urdf_meshes(label, check_urdf_text(label, text or ""), dirs, roots)
        try:
            with _captured_stderr():
                geom = pin.buildGeomFromUrdfString(full, text or "", kind, package_dirs=dirs)
        except (RuntimeError, ValueError, OSError) as exc:
            raise RobotLoadError(
                label,
                f"cannot load its {kind.name.lower()} geometry ({clip(str(exc))}); "
                "check the mesh paths or add their folder to package_dirs",
            ) from exc
        check_geometry_model(geom, roots, label)
        if self.locked_joints and self.full_model is not None:
            ids = [int(self.full_model.getJointId(n)) for n in self.locked_joints]
            _, geom = pin.buildReducedModel(self.full_model, geom, ids, self.q_reference)
        return geom


_LOCKED = "a list of joint names or a mapping name -> value [rad or m]"


def _locked_argument(value: object) -> dict[str, float]:
    """``locked_joints`` as name → value: a list of names locks at zero."""
    if isinstance(value, Mapping):
        out: dict[str, float] = {}
        for name, x in value.items():
            if not isinstance(name, str):
                raise InvalidArgument("locked_joints", _LOCKED, value)
            if isinstance(x, bool) or not isinstance(x, int | float | np.integer | np.floating):
                raise InvalidArgument("locked_joints", _LOCKED, value)
            out[name] = float(x)
        return out
    return dict.fromkeys(arg.strings(value, "locked_joints"), 0.0)


def locked_configuration(full: pin.Model, locked: Mapping[str, float], label: str) -> np.ndarray:
    """The configuration of ``full`` at which ``locked`` joints are held (the others at zero).

    A revolute or prismatic joint takes its value [rad or m]; a continuous joint (nq = 2)
    its angle as (cos, sin); any other joint only 0 (its neutral configuration).

    Raises:
        JointNotFound: A name the model's movable joints do not have.
        RobotLoadError: A value that is not finite, outside the joint's position limits
            (when the URDF gives lower < upper), or nonzero for a multi-DOF joint.
    """
    q = np.asarray(pin.neutral(full), dtype=float)
    movable = [str(n) for n in list(full.names)[1:]]
    for joint, value in locked.items():
        if joint not in movable:
            raise JointNotFound(joint, movable)
        if not math.isfinite(value):
            raise RobotLoadError(
                label, f"joint {echo(joint)} is locked at {value}; give a finite value"
            )
        if value == 0.0:
            continue
        j = int(full.getJointId(joint))
        nq, nv, iq = int(full.nqs[j]), int(full.nvs[j]), int(full.idx_qs[j])
        if nv != 1 or nq not in (1, 2):
            raise RobotLoadError(
                label,
                f"joint {echo(joint)} has {nv} degrees of freedom: it can be locked at 0 only "
                "(its neutral configuration); list it without a value",
            )
        if nq == 2:  # continuous: (cos, sin)
            q[iq : iq + 2] = [math.cos(value), math.sin(value)]
            continue
        lo, hi = float(full.lowerPositionLimit[iq]), float(full.upperPositionLimit[iq])
        if lo < hi and not lo - 1e-12 <= value <= hi + 1e-12:
            raise RobotLoadError(
                label,
                f"joint {echo(joint)} is locked at {value:.6g}, outside its position limits "
                f"[{lo:.6g}, {hi:.6g}]; lock it inside them",
            )
        q[iq] = value
    return q


class JointLimits(NamedTuple):
    """A model's joint limits per velocity coordinate (nv,), as the URDF gives them, with
    "no limit" written as infinity.

    The URDF's ``<limit lower upper velocity effort>``: a joint whose ``lower`` is not below
    its ``upper`` (both absent: 0 and 0) has no position limit (±inf); a ``velocity`` or
    ``effort`` that is zero, absent or not finite is no limit (inf). Pinocchio's "unlimited"
    values (±1.8e308) count as no limit too.

    Attributes:
        lower: Lower position limits [rad or m].
        upper: Upper position limits [rad or m].
        velocity: Velocity limits |q̇| [rad/s or m/s].
        effort: Effort limits |τ| [N m or N] (the drives' saturation).
    """

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

    @classmethod
    def none(cls, nv: int) -> JointLimits:
        """No limits at all (``[robot] limits = false``)."""
        inf = np.full(nv, np.inf)
        return cls(-inf, inf.copy(), inf.copy(), inf.copy())

    @property
    def any(self) -> bool:
        """Whether any joint has any limit."""
        return bool(
            np.any(np.isfinite(self.lower))
            or np.any(np.isfinite(self.upper))
            or np.any(np.isfinite(self.velocity))
            or np.any(np.isfinite(self.effort))
        )


_UNLIMITED = 1e300


def joint_limits(model: pin.Model) -> JointLimits:
    """The joint limits of ``model`` (see :class:`JointLimits` for absent and zero limits).

    Only one-coordinate joints (nq = nv) are modelled here, as everywhere in the toolkit, so
    the position limits are indexed like v.
    """
    nv = int(model.nv)
    lo = np.asarray(model.lowerPositionLimit, dtype=float).copy()
    hi = np.asarray(model.upperPositionLimit, dtype=float).copy()
    vel = np.asarray(model.velocityLimit, dtype=float).copy()
    eff = np.asarray(model.effortLimit, dtype=float).copy()
    if lo.size != nv:  # nq != nv: no position limits per velocity coordinate
        lo, hi = np.full(nv, -np.inf), np.full(nv, np.inf)
    ranged = np.isfinite(lo) & np.isfinite(hi) & (lo < hi)
    lo = np.where(ranged & (lo > -_UNLIMITED), lo, -np.inf)
    hi = np.where(ranged & (hi < _UNLIMITED), hi, np.inf)

    def positive(x: np.ndarray) -> np.ndarray:
        return np.where(np.isfinite(x) & (x > 0.0) & (x < _UNLIMITED), x, np.inf)

    return JointLimits(lo, hi, positive(vel), positive(eff))


def _check_nq_equals_nv(model: pin.Model, path: str) -> None:
    bad = [
        str(model.names[i])
        for i in range(1, model.njoints)
        if model.joints[i].nq != model.joints[i].nv
    ]
    if bad:
        raise UnsupportedModel(
            bad,
            f"{path}: joints {', '.join(bad)} have nq != nv (continuous, spherical or free "
            "joints); lock them ([robot] locked_joints) or give them limits (revolute)",
        )


def load_robot(
    urdf: str | Path | None = None,
    *,
    example: str | None = None,
    locked_joints: Sequence[str] | Mapping[str, float] = (),
    gravity: Sequence[float] | np.ndarray | None = None,
    package_dirs: Sequence[str | Path] = (),
    base_dir: str | Path | None = None,
    trust_package_dirs: bool | None = None,
) -> Robot:
    """Load a robot from a URDF file or from example-robot-data by name.

    Args:
        urdf: Path of a URDF file; relative paths are taken relative to ``base_dir``.
        example: Name of an example-robot-data robot (``"ur5"``, ``"panda"`` ...); exactly
            one of ``urdf`` and ``example`` must be given.
        locked_joints: Joint names to lock at zero (e.g. the Panda's fingers), or a mapping
            name → value [rad or m] locking each joint at its value (:func:`locked_configuration`).
        gravity: Gravity vector (3,) [m/s²] overriding Pinocchio's default (0, 0, −9.81).
        package_dirs: Extra folders to resolve ``package://`` mesh paths. Each widens where
            meshes and textures may be read from, so none may be the file-system root, the
            home folder (or a folder holding it) or a folder above ``base_dir``
            (:func:`check_package_dirs`) unless ``trust_package_dirs``.
        base_dir: Folder relative paths are resolved against (the spec file's folder; the
            current directory when None). Given, it is searched for meshes too.
        trust_package_dirs: Accept any ``package_dirs`` folder. None (the default): true only
            when the environment variable :data:`TRUST_PACKAGE_DIRS_ENV` is ``1``.

    Returns:
        The loaded :class:`Robot`.

    Raises:
        RobotLoadError: Missing, unreadable, unsafe or malformed URDF, or a path too long
            for the operating system.
        ModelTooLarge: The URDF exceeds a size bound (:func:`check_urdf_text`).
        UnsafeMeshPath: A mesh or texture outside the allowed roots (the URDF's folder,
            ``package_dirs``, ``base_dir``, the example-robot-data tree).
        InconsistentInertia, SingularMassMatrix: Unphysical inertial parameters
            (:func:`check_nominal_inertias`).
        UnsafePackageDir: A ``package_dirs`` folder too wide (:func:`check_package_dirs`).
        MimicJointRefused: A ``<mimic>`` joint that is not locked (:func:`check_mimic_joints`).
        UnknownExampleRobot: Unknown example name.
        JointNotFound: A locked joint that the model does not have.
        RobotLoadError: A locked value that is not finite, outside the joint's position
            limits, or given for a joint of more than one degree of freedom.
        UnsupportedModel: Joints with nq != nv left unlocked.
        InvalidArgument: An argument of the wrong type, or a gravity that is not 3 finite
            numbers.
    """
    urdf_path = arg.path(urdf, "urdf", optional=True)
    example = arg.string(example, "example", optional=True)
    locked = _locked_argument(locked_joints)
    g = arg.vector(gravity, "gravity", 3) if gravity is not None else None
    extra_dirs = arg.paths(package_dirs, "package_dirs")
    base_arg = arg.path(base_dir, "base_dir", optional=True)
    if (urdf_path is None) == (example is None):
        raise RobotLoadError("<none>", "give exactly one of urdf=... and example=...")
    if trust_package_dirs is not None and not isinstance(trust_package_dirs, bool):
        raise InvalidArgument("trust_package_dirs", "a bool or None", trust_package_dirs)
    base = base_arg if base_arg is not None else Path.cwd()
    dirs: list[Path] = [p if p.is_absolute() else base / p for p in extra_dirs]
    if example is not None:
        path, erd = resolve_example_robot(example)
        name = example
    else:
        assert urdf_path is not None
        path = urdf_path if urdf_path.is_absolute() else base / urdf_path
        name = path.stem
        erd = []
    trusted = trust_package_dirs if trust_package_dirs is not None else _trusted_by_env()
    if not trusted:
        check_package_dirs(str(path), list(zip(extra_dirs, dirs, strict=True)), base)
    dirs.extend(erd)
    dirs.append(path.parent)
    if base_arg is not None:
        dirs.append(base)

    text = read_urdf_text(path)
    return robot_from_urdf_text(
        text,
        path=path,
        name=example or name,
        locked_joints=locked,
        gravity=g,
        package_dirs=dirs,
    )


#: The environment variable that, set to ``1``, trusts every ``package_dirs`` folder (the
#: explicit opt-in of README "Errors"; a spec cannot set it).
TRUST_PACKAGE_DIRS_ENV = "CONSTRAINED_CONTROL_TRUST_PACKAGE_DIRS"


def _trusted_by_env() -> bool:
    return os.environ.get(TRUST_PACKAGE_DIRS_ENV, "").strip() == "1"


def check_package_dirs(urdf: str, folders: Sequence[tuple[Path, Path]], base: Path) -> None:
    """Refuse ``package_dirs`` folders that would let a robot read far beyond its own files.

    A package folder widens where meshes and textures may come from (and the viewer embeds
    them in ``replay.html``), so it may not be the file-system root, the home folder or a
    folder holding it, nor a folder above ``base`` (the spec's own folder), symbolic links
    followed. ``base`` itself is allowed (it is searched anyway), and so is any folder inside
    or beside it. Set :data:`TRUST_PACKAGE_DIRS_ENV` to ``1`` (or pass
    ``trust_package_dirs=True`` to :func:`load_robot`) to accept any folder.

    Args:
        urdf: The URDF (for messages).
        folders: (folder as given, folder resolved against ``base``) pairs.
        base: The spec's folder (the current directory for the Python API).

    Raises:
        UnsafePackageDir: Naming the folder, where it resolves to and the fix.
    """
    real_base = Path(os.path.realpath(base))
    home = Path(os.path.realpath(Path.home())) if _home_known() else None
    for given, folder in folders:
        real = Path(os.path.realpath(folder))
        if real == real_base:
            continue
        if real == Path(real.anchor):
            why = "the file-system root"
        elif home is not None and (real == home or home.is_relative_to(real)):
            why = "the home folder" if real == home else "a folder holding the home folder"
        elif real_base.is_relative_to(real):
            why = "a folder above the spec's folder"
        else:
            continue
        raise UnsafePackageDir(
            urdf,
            str(given),
            str(real),
            f"package_dirs entry {echo_path(given)} resolves to {echo_path(real)}, {why}: it "
            "would let the robot's meshes and textures be read from any file there (and "
            "embedded in replay.html); name the folder that holds the meshes, inside or beside "
            f"the spec's folder, or set {TRUST_PACKAGE_DIRS_ENV}=1 to trust it",
        )


def _home_known() -> bool:
    try:
        Path.home()
    except (RuntimeError, KeyError):
        return False
    return True


def robot_from_urdf_text(
    text: str,
    *,
    path: Path | None = None,
    name: str | None = None,
    locked_joints: Sequence[str] | Mapping[str, float] = (),
    gravity: Sequence[float] | np.ndarray | None = None,
    package_dirs: Sequence[Path] = (),
) -> Robot:
    """Build a :class:`Robot` from URDF text (see :func:`load_robot` for the arguments).

    ``path`` is where the text came from (for messages and geometry), if anywhere. Meshes
    and textures may be read from ``path``'s folder, ``package_dirs`` and the
    example-robot-data tree only.
    """
    arg.string(text, "text")
    file = arg.path(path, "path", optional=True)
    name = arg.string(name, "name", optional=True)
    locked = _locked_argument(locked_joints)
    g = arg.vector(gravity, "gravity", 3) if gravity is not None else None
    dirs = arg.paths(package_dirs, "package_dirs")
    label = str(file) if file is not None else f"<{name}>" if name else "<urdf text>"
    text = normalised_urdf_text(label, text)
    root = check_urdf_text(label, text)
    check_mimic_joints(label, root, list(locked))
    roots = allowed_roots([*([file.parent] if file is not None else []), *dirs])
    check_urdf_meshes(label, root, [str(d) for d in dirs], roots)
    try:
        with _captured_stderr() as log:
            full = pin.buildModelFromXML(text)
    except (RuntimeError, ValueError) as exc:
        raise RobotLoadError(
            label, f"Pinocchio cannot build a model ({_parser_message(exc, log)})"
        ) from exc
    if full.nv == 0:
        raise RobotLoadError(label, "the model has no movable joint")

    q_ref = locked_configuration(full, locked, label)
    if locked:
        ids = [int(full.getJointId(j)) for j in locked]
        model = pin.buildReducedModel(full, ids, q_ref)
    else:
        model = full
    if model.nv == 0:
        raise RobotLoadError(label, "every joint is locked; leave at least one free")
    _check_nq_equals_nv(model, label)
    check_nominal_inertias(label, root, model)
    if g is not None:
        model.gravity.linear = g
        full.gravity.linear = g
    robot_name = name or root.get("name") or "robot"
    return Robot(
        model=model,
        name=robot_name,
        urdf_path=file,
        package_dirs=list(dirs),
        locked_joints=tuple(locked),
        full_model=full,
        q_reference=q_ref,
        urdf_text=text,
        allowed_roots=roots,
        locked_values=tuple(locked.values()),
    )


# --------------------------------------------------------------------------------------------
# Physical consistency of the nominal model
# --------------------------------------------------------------------------------------------


class InertiaWarning(UserWarning):
    """A nominal link's inertia violates the triangle inequality: no rigid body has it, but
    M(q) stays positive definite, so the model is used as given (fix the URDF)."""


def check_inertial(
    link: str,
    mass: float | None,
    origin: np.ndarray,
    inertia: np.ndarray,
    *,
    triangle: Literal["refuse", "warn"] = "refuse",
) -> None:
    """Refuse inertial parameters that no rigid body has.

    Args:
        link: Link name (for the message).
        mass: Mass [kg].
        origin: Pose of the inertial frame in the link frame (4, 4); its translation is the COM.
        inertia: Inertia about the COM (3, 3) [kg m²], in the inertial frame's axes.
        triangle: What a triangle-inequality violation does: ``"refuse"`` (raise) or
            ``"warn"`` (an :class:`InertiaWarning`; for vendors' nominal URDFs, which often
            have one and still give a positive definite M(q)).

    Raises:
        InconsistentInertia: Mass not > 0, a non-finite number, a non-symmetric or indefinite
            inertia, or (``triangle="refuse"``) principal moments violating the triangle
            inequality I1 + I2 >= I3.
    """
    if mass is None or not math.isfinite(mass):
        raise InconsistentInertia(link, f"mass {mass} is not a finite number; give a mass > 0 kg")
    if mass <= 0.0:
        raise InconsistentInertia(link, f"mass {mass} kg is not positive; give a mass > 0 kg")
    if not np.all(np.isfinite(origin)):
        raise InconsistentInertia(
            link, "the centre of mass / inertial origin is not finite; give finite numbers"
        )
    if not np.all(np.isfinite(inertia)):
        raise InconsistentInertia(link, "the inertia has non-finite entries; give finite numbers")
    scale = max(1.0, float(np.max(np.abs(inertia))))
    if np.max(np.abs(inertia - inertia.T)) > _EIG_TOL * scale:
        raise InconsistentInertia(link, "the inertia tensor is not symmetric; fix ixy, ixz, iyz")
    moments = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    shown = ", ".join(f"{m:.6g}" for m in moments)
    if moments[0] < -_EIG_TOL:
        raise InconsistentInertia(
            link,
            f"inertia is not positive semi-definite (principal moments {shown} kg m²); "
            "make the products of inertia smaller than the moments (all eigenvalues >= 0)",
        )
    i1, i2, i3 = moments  # ascending: the binding permutation is i1 + i2 >= i3
    if i1 + i2 < i3 - _EIG_TOL:
        problem = (
            f"inertia violates the triangle inequality (principal moments {shown} kg m²); "
            "no rigid body has one principal moment larger than the sum of the other two, "
            f"raise the smaller ones or lower {i3:.6g}"
        )
        if triangle == "refuse":
            raise InconsistentInertia(link, problem)
        warnings.warn(
            f"link {echo(link)}: {problem} (used as given: M(q) is checked instead)",
            InertiaWarning,
            stacklevel=3,
        )


_INERTIA_KEYS = ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")


def _numbers(el: ET.Element | None, key: str, count: int, link: str, what: str) -> list[float]:
    if el is None or el.get(key) is None:
        return [0.0] * count  # absent: Pinocchio's default (it built the model)
    raw = str(el.get(key))
    try:
        values = [float(x) for x in raw.split()]
    except ValueError:
        values = []
    if len(values) != count:
        raise InconsistentInertia(
            link, f"{what} {echo(raw, 60)} is not {count} number(s); fix the <inertial>"
        )
    return values


def link_inertials(root: ET.Element) -> dict[str, tuple[float, np.ndarray, np.ndarray] | None]:
    """Link name → (mass [kg], inertial origin (4, 4), inertia about the COM (3, 3) [kg m²])
    as written in a parsed URDF, or None for a link without ``<inertial>``."""
    out: dict[str, tuple[float, np.ndarray, np.ndarray] | None] = {}
    for link in root.findall("link"):
        name = str(link.get("name") or "")
        inertial = link.find("inertial")
        if inertial is None:
            out[name] = None
            continue
        (mass,) = _numbers(inertial.find("mass"), "value", 1, name, "mass")
        origin_el = inertial.find("origin")
        xyz = _numbers(origin_el, "xyz", 3, name, "inertial origin xyz")
        rpy = _numbers(origin_el, "rpy", 3, name, "inertial origin rpy")
        origin = np.eye(4)
        origin[:3, :3] = pin.rpy.rpyToMatrix(*rpy) if np.all(np.isfinite(rpy)) else np.nan
        origin[:3, 3] = xyz
        inertia_el = inertial.find("inertia")
        ixx, iyy, izz, ixy, ixz, iyz = (
            _numbers(inertia_el, key, 1, name, key)[0] for key in _INERTIA_KEYS
        )
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        out[name] = (mass, origin, inertia)
    return out


def check_nominal_inertias(label: str, root: ET.Element, model: pin.Model) -> None:
    """Refuse a nominal model that no physical robot has, or whose M(q) is singular.

    The rule (README "Errors"):

    1. Every link's ``<inertial>`` is finite and physical, as the truth plant's are
       (:func:`check_inertial`: mass > 0, inertia symmetric positive semi-definite) — except
       a **massless link**: mass 0 *and* inertia 0 (a mass of zero has no rotational
       inertia, I = ∫ r² dm). A link without ``<inertial>`` is massless. A violated triangle
       inequality is an :class:`InertiaWarning`, not a refusal: 9 of the 47
       example-robot-data robots (Allegro, ANYmal, Go1, Romeo ...) ship such links, and
       M(q), checked next, is what the dynamics need.
    2. M(q) must be positive definite at a generic configuration: it is checked at the
       neutral configuration and, where it is singular there (the paper's two-link arm,
       whose link 1 is massless, is singular with the elbow straight), at seeded random
       configurations within the joint limits. A model singular at all of them has joints
       that move no mass (massless links, a mass on the joint's axis, a zero axis) and is
       refused, naming those joints and their massless links.

    Raises:
        InconsistentInertia: Rule 1, naming the link.
        SingularMassMatrix: Rule 2, naming the joints and links.
        RobotLoadError: The model's kinematics are not finite.
    """
    inertials = link_inertials(root)
    massless: set[str] = set()
    for link, values in inertials.items():
        if values is None:
            massless.add(link)
            continue
        mass, origin, inertia = values
        if mass == 0.0 and np.all(np.isfinite(origin)):
            if np.all(inertia == 0.0):
                massless.add(link)
                continue
            raise InconsistentInertia(
                link,
                "mass 0 kg with a nonzero inertia: a massless link has no rotational inertia "
                "(I = integral of r^2 dm = 0); give it a mass > 0 kg or an inertia of zero",
            )
        check_inertial(link, mass, origin, inertia, triangle="warn")
    _check_mass_matrix(label, model, massless)


def _check_mass_matrix(label: str, model: pin.Model, massless: set[str]) -> None:
    data = model.createData()
    rng = np.random.default_rng(0)
    lo = np.nan_to_num(np.asarray(model.lowerPositionLimit, float), nan=-math.pi)
    hi = np.nan_to_num(np.asarray(model.upperPositionLimit, float), nan=math.pi)
    lo, hi = np.clip(lo, -math.pi, math.pi), np.clip(hi, -math.pi, math.pi)
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    configurations = [np.asarray(pin.neutral(model), float)] + [
        rng.uniform(lo, hi) for _ in range(_MASS_MATRIX_TRIALS)
    ]
    ratio, vectors = 0.0, np.eye(model.nv)
    for q in configurations:
        M = np.asarray(pin.crba(model, data, q), float)
        M = np.triu(M) + np.triu(M, 1).T
        if not np.all(np.isfinite(M)):
            bad = [
                str(model.names[j])
                for j in range(1, model.njoints)
                if not np.all(np.isfinite(model.jointPlacements[j].homogeneous))
            ]
            where = f" (joint placements of {echo_names(bad)})" if bad else ""
            raise RobotLoadError(
                label, f"M(q) is not finite{where}; give finite joint origins and axes"
            )
        eig, vecs = np.linalg.eigh(M)
        ratio = float(eig[0] / eig[-1]) if eig[-1] > 0.0 else 0.0
        if eig[0] > _SINGULAR_RATIO * eig[-1] and eig[-1] > 0.0:
            return
        vectors = vecs[:, eig <= _SINGULAR_RATIO * max(float(eig[-1]), 0.0)]
    heavy = [
        (float(model.inertias[j].mass), j)
        for j in range(1, model.njoints)
        if not float(model.inertias[j].mass) <= MAX_BODY_MASS
    ]
    if heavy:
        mass, j = max(heavy)
        carried_by = [
            str(f.name) for f in model.frames if f.type == pin.FrameType.BODY and f.parentJoint == j
        ]
        raise SingularMassMatrix(
            label,
            [str(model.names[j])],
            carried_by,
            ratio,
            f"M(q) cannot be resolved in double precision (lambda_min/lambda_max = {ratio:.2g}): "
            f"joint {echo(str(model.names[j]))} carries {mass:.3g} kg (links "
            f"{echo_names(carried_by)}), more than {MAX_BODY_MASS:g} kg; give the links and "
            "payload masses a robot can have",
        )
    weight = np.linalg.norm(vectors, axis=1) if vectors.size else np.ones(model.nv)
    joints: list[str] = []
    links: list[str] = []
    for j in range(1, model.njoints):
        idx, nv = int(model.idx_vs[j]), int(model.nvs[j])
        if nv and float(np.max(weight[idx : idx + nv])) > 0.1:
            joints.append(str(model.names[j]))
            links.extend(
                str(f.name)
                for f in model.frames
                if f.type == pin.FrameType.BODY and f.parentJoint == j and str(f.name) in massless
            )
    carried = f" (massless links: {echo_names(links)})" if links else ""
    raise SingularMassMatrix(
        label,
        joints,
        links,
        ratio,
        f"M(q) is singular at every configuration tried (the neutral one and "
        f"{_MASS_MATRIX_TRIALS} random ones; lambda_min/lambda_max = {ratio:.2g}): joints "
        f"{echo_names(joints)} move no mass{carried}; give those links mass and inertia, "
        "check the joint axes, or lock the joints",
    )


def robot_summary(robot: Robot) -> dict[str, Any]:
    """A JSON-friendly description of the robot (name, nv, joints, locked joints and values)."""
    return {
        "name": robot.name,
        "urdf": str(robot.urdf_path) if robot.urdf_path else None,
        "nv": robot.nv,
        "joints": robot.joint_names,
        "locked_joints": list(robot.locked_joints),
        "locked_values": list(robot.locked.values()),
        "gravity": [float(x) for x in robot.model.gravity.linear],
    }


__all__ = [
    "EXAMPLE_ALIASES",
    "MAX_BODY_MASS",
    "MAX_DEPTH",
    "MAX_LINKS",
    "MAX_NAME",
    "MAX_NESTING",
    "MAX_URDF_BYTES",
    "TRUST_PACKAGE_DIRS_ENV",
    "InertiaWarning",
    "Robot",
    "available_example_robots",
    "check_inertial",
    "check_mimic_joints",
    "check_nominal_inertias",
    "check_package_dirs",
    "check_urdf_text",
    "example_robots_dir",
    "link_inertials",
    "load_robot",
    "normalised_urdf_text",
    "read_urdf_text",
    "resolve_example_robot",
    "robot_from_urdf_text",
    "robot_summary",
]
