"""Robot layer: a URDF (or an example-robot-data robot) as a Pinocchio model.

First box of the pipeline (DESIGN §1). :func:`load_robot` reads and checks the URDF,
builds the kinematic/dynamic :class:`pinocchio.Model`, locks the requested joints,
applies a gravity override and keeps what is needed to build the visual and collision
geometry later (for rendering). Only models with ``nq == nv`` (revolute and prismatic
joints) are accepted, since the reduction of :mod:`constrained_control.reduced` works in
joint coordinates.
"""

from __future__ import annotations

import importlib.metadata
import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from .errors import JointNotFound, RobotLoadError, UnknownExampleRobot, UnsupportedModel

#: Short names for the example-robot-data URDFs most used with this toolkit. Every other URDF
#: of the package is reachable by its file stem (e.g. ``"double_pendulum_simple"``).
EXAMPLE_ALIASES: dict[str, str] = {
    "ur3": "ur_description/urdf/ur3_robot.urdf",
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "ur10": "ur_description/urdf/ur10_robot.urdf",
    "panda": "panda_description/urdf/panda.urdf",
    "double_pendulum": "double_pendulum_description/urdf/double_pendulum.urdf",
}

_MAX_URDF_BYTES = 50_000_000


def example_robots_dir() -> Path:
    """Return the ``robots`` folder shipped by the installed ``example-robot-data`` wheel.

    Found through the package metadata, so the (version-pinning) loaders package is not
    needed (DESIGN §6).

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
    """
    robots = available_example_robots()
    if name not in robots:
        raise UnknownExampleRobot(name, sorted(robots))
    # Meshes are written package://example-robot-data/robots/..., so the package
    # directory is the parent of the folder named example-robot-data.
    return robots[name], [example_robots_dir().parent.parent]


def check_urdf_text(path: str, text: str) -> None:
    """Refuse URDF text that is not plain, well-formed XML with a ``<robot>`` root.

    XML entity and DOCTYPE declarations are refused outright: they are never needed in a
    URDF and entity expansion ("billion laughs") can hang a parser or exhaust memory.

    Raises:
        RobotLoadError: Naming the line and what is wrong.
    """
    match = re.search(r"<!\s*(DOCTYPE|ENTITY)", text, flags=re.IGNORECASE)
    if match:
        line = text.count("\n", 0, match.start()) + 1
        raise RobotLoadError(
            path,
            f"line {line}: XML {match.group(1).upper()} declarations are refused "
            "(entity expansion is unsafe); remove them and write the values out",
        )
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise RobotLoadError(path, f"malformed XML ({exc}); fix the file") from exc
    if root.tag != "robot":
        raise RobotLoadError(path, f"root element is <{root.tag}>, expected <robot>")
    if root.find("link") is None:
        raise RobotLoadError(path, "the <robot> has no <link>; a URDF needs at least one link")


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
        q_reference: Configuration of ``full_model`` at which locked joints are held.
    """

    model: pin.Model
    name: str
    urdf_path: Path | None
    package_dirs: list[Path] = field(default_factory=list)
    locked_joints: tuple[str, ...] = ()
    full_model: pin.Model | None = None
    q_reference: np.ndarray | None = None
    urdf_text: str | None = None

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
        """
        from .errors import FrameNotFound

        if not self.model.existFrame(name):
            raise FrameNotFound(name, self.frame_names)
        return int(self.model.getFrameId(name))

    def joint_v_index(self, name: str) -> int:
        """Return the velocity index (column of J, entry of v and τ) of joint ``name``.

        Raises:
            JointNotFound: Listing the movable joints when there is none of that name.
        """
        names = self.joint_names_v
        if name not in names:
            raise JointNotFound(name, names)
        return names.index(name)

    def neutral(self) -> np.ndarray:
        """The neutral configuration (all joints at zero) (nq,) [rad or m]."""
        return np.asarray(pin.neutral(self.model), dtype=float)

    @cached_property
    def visual_model(self) -> pin.GeometryModel:
        """The visual geometry (built on first use, after locking)."""
        return self._build_geometry(pin.GeometryType.VISUAL)

    @cached_property
    def collision_model(self) -> pin.GeometryModel:
        """The collision geometry (built on first use, after locking)."""
        return self._build_geometry(pin.GeometryType.COLLISION)

    def _build_geometry(self, kind: pin.GeometryType) -> pin.GeometryModel:
        full = self.full_model if self.full_model is not None else self.model
        dirs = [str(p) for p in self.package_dirs]
        try:
            if self.urdf_path is not None:
                geom = pin.buildGeomFromUrdf(full, str(self.urdf_path), kind, package_dirs=dirs)
            else:
                geom = pin.buildGeomFromUrdfString(
                    full, self.urdf_text or "", kind, package_dirs=dirs
                )
        except (RuntimeError, ValueError, OSError) as exc:
            raise RobotLoadError(
                str(self.urdf_path),
                f"cannot load its {kind.name.lower()} geometry ({exc}); "
                "check the mesh paths or add their folder to package_dirs",
            ) from exc
        if self.locked_joints and self.full_model is not None:
            ids = [int(self.full_model.getJointId(n)) for n in self.locked_joints]
            _, geom = pin.buildReducedModel(self.full_model, geom, ids, self.q_reference)
        return geom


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
    locked_joints: Sequence[str] = (),
    gravity: Sequence[float] | None = None,
    package_dirs: Sequence[str | Path] = (),
    base_dir: str | Path | None = None,
) -> Robot:
    """Load a robot from a URDF file or from example-robot-data by name.

    Args:
        urdf: Path of a URDF file; relative paths are taken relative to ``base_dir``.
        example: Name of an example-robot-data robot (``"ur5"``, ``"panda"`` ...); exactly
            one of ``urdf`` and ``example`` must be given.
        locked_joints: Joint names to lock at zero (e.g. the Panda's fingers).
        gravity: Gravity vector (3,) [m/s²] overriding Pinocchio's default (0, 0, −9.81).
        package_dirs: Extra folders to resolve ``package://`` mesh paths.
        base_dir: Folder relative paths are resolved against (the spec file's folder).

    Returns:
        The loaded :class:`Robot`.

    Raises:
        RobotLoadError: Missing, unsafe or malformed URDF.
        UnknownExampleRobot: Unknown example name.
        JointNotFound: A locked joint that the model does not have.
        UnsupportedModel: Joints with nq != nv left unlocked.
    """
    if (urdf is None) == (example is None):
        raise RobotLoadError("<none>", "give exactly one of urdf=... and example=...")
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    dirs: list[Path] = []
    for d in package_dirs:
        p = Path(d)
        dirs.append(p if p.is_absolute() else base / p)
    if example is not None:
        path, extra = resolve_example_robot(example)
        dirs.extend(extra)
        name = example
    else:
        path = Path(urdf)  # type: ignore[arg-type]
        if not path.is_absolute():
            path = base / path
        name = path.stem
    dirs.extend([path.parent, base])

    if not path.is_file():
        raise RobotLoadError(str(path), "file not found; check the path (relative to the spec)")
    if path.stat().st_size > _MAX_URDF_BYTES:
        raise RobotLoadError(str(path), f"file is larger than {_MAX_URDF_BYTES} bytes")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise RobotLoadError(str(path), f"cannot read it as UTF-8 text ({exc})") from exc
    return robot_from_urdf_text(
        text,
        path=path,
        name=example or name,
        locked_joints=locked_joints,
        gravity=gravity,
        package_dirs=dirs,
    )


def robot_from_urdf_text(
    text: str,
    *,
    path: Path | None = None,
    name: str | None = None,
    locked_joints: Sequence[str] = (),
    gravity: Sequence[float] | None = None,
    package_dirs: Sequence[Path] = (),
) -> Robot:
    """Build a :class:`Robot` from URDF text (see :func:`load_robot` for the arguments).

    ``path`` is where the text came from (for messages and geometry), if anywhere.
    """
    label = str(path) if path is not None else "<urdf text>"
    check_urdf_text(label, text)
    try:
        full = pin.buildModelFromXML(text)
    except (RuntimeError, ValueError) as exc:
        raise RobotLoadError(label, f"Pinocchio cannot build a model ({exc})") from exc
    if full.nv == 0:
        raise RobotLoadError(label, "the model has no movable joint")

    locked = tuple(locked_joints)
    movable = [str(n) for n in list(full.names)[1:]]
    for joint in locked:
        if joint not in movable:
            raise JointNotFound(joint, movable)
    q_ref = np.asarray(pin.neutral(full), dtype=float)
    if locked:
        ids = [int(full.getJointId(j)) for j in locked]
        model = pin.buildReducedModel(full, ids, q_ref)
    else:
        model = full
    if model.nv == 0:
        raise RobotLoadError(label, "every joint is locked; leave at least one free")
    _check_nq_equals_nv(model, label)
    if gravity is not None:
        g = np.asarray(gravity, dtype=float)
        model.gravity.linear = g
        full.gravity.linear = g
    robot_name = name or ET.fromstring(text).get("name") or "robot"
    return Robot(
        model=model,
        name=robot_name,
        urdf_path=path,
        package_dirs=list(package_dirs),
        locked_joints=locked,
        full_model=full,
        q_reference=q_ref,
        urdf_text=text,
    )


def robot_summary(robot: Robot) -> dict[str, Any]:
    """A JSON-friendly description of the robot (name, nv, joints, locked joints)."""
    return {
        "name": robot.name,
        "urdf": str(robot.urdf_path) if robot.urdf_path else None,
        "nv": robot.nv,
        "joints": robot.joint_names,
        "locked_joints": list(robot.locked_joints),
        "gravity": [float(x) for x in robot.model.gravity.linear],
    }
