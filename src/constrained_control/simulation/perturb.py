"""The truth plant's model: a robot whose real inertial parameters differ from the URDF.

A controller is designed on the nominal URDF; the simulated plant it drives has other masses,
centres of mass and inertias. :func:`perturb_urdf` writes that plant as URDF text, so any run
can be replayed from the file. Three kinds of change, applied in this order:

1. seeded random draws inside an :class:`Uncertainty` box, one draw per link with mass > 0;
2. :class:`LinkOverride` s, each replacing only the fields it gives (e.g. the paper's
   (a, b, c) through :func:`two_link_parameters`);
3. a :class:`Payload`: a new link ``payload`` fixed to a named link by ``payload_joint``.

Every link changed or added is checked to be physically consistent (positive mass, finite
numbers, a symmetric positive semi-definite inertia whose principal moments satisfy the
triangle inequality); a refusal raises :class:`InconsistentInertia`.

:func:`dynamic_parameters` gives the vector θ (10 per body) that is linear in the dynamics,
τ = Y(q, v, a) θ, and :func:`parameter_bounds` an elementwise bound on |θ_true − θ_nominal|
over an uncertainty box (the size of the uncertainty a robust controller must absorb).

URDFs are read and written with yourdfpy, from the same checked text Pinocchio builds the
nominal model from (:func:`constrained_control.robot.normalised_urdf_text`: decoded once,
whatever the declared encoding, with no DOCTYPE or entity): pass ``text=robot.urdf_text`` to
build the plant from exactly the nominal robot's text. Mesh file names are kept exactly as written
(``package://...`` stays ``package://...``); relative mesh paths stay relative to the
*original* URDF's folder, so load a perturbed URDF written elsewhere with that folder in
``package_dirs``.
"""

from __future__ import annotations

import copy
import io
import math
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from itertools import product
from pathlib import Path

import numpy as np
import pinocchio as pin
import yourdfpy

from .. import _xml
from ..errors import (
    FrameNotFound,
    InconsistentInertia,
    InvalidUncertainty,
    JointNotFound,
    RobotLoadError,
    clip,
)
from ..robot import (
    check_inertial,
    check_urdf_text,
    locked_configuration,
    read_urdf_text,
)

__all__ = [
    "InconsistentInertia",
    "InvalidUncertainty",
    "LinkDraw",
    "LinkOverride",
    "Payload",
    "Uncertainty",
    "check_inertial",
    "dynamic_parameters",
    "parameter_bounds",
    "perturb_urdf",
    "random_link_draws",
    "two_link_parameters",
]

#: Six inertia components (ixx, iyy, izz, ixy, ixz, iyz) [kg m²].
Inertia6 = tuple[float, float, float, float, float, float]
Vec3 = tuple[float, float, float]

#: Name of the link (and fixed joint) :func:`perturb_urdf` adds for a :class:`Payload`.
PAYLOAD_LINK = "payload"
PAYLOAD_JOINT = "payload_joint"

#: Top-level URDF elements yourdfpy reads and writes; the others are copied verbatim.
_YOURDFPY_TAGS = frozenset({"link", "joint", "material"})

_EIG_TOL = 1e-12  # [kg m²] allowed negative eigenvalue / triangle-inequality slack


@dataclass(frozen=True)
class LinkOverride:
    """Replace some inertial fields of one link (the fields left None are kept).

    Attributes:
        link: Name of the URDF link.
        mass: New mass [kg] (> 0).
        com: New centre of mass (3,) [m], in the link frame.
        inertia: New inertia (ixx, iyy, izz, ixy, ixz, iyz) [kg m²] about the centre of mass,
            in link-frame axes (giving it resets the ``<inertial>`` rotation to identity).
    """

    link: str
    mass: float | None = None
    com: Vec3 | None = None
    inertia: Inertia6 | None = None


@dataclass(frozen=True)
class Payload:
    """A rigid body the controller does not know about, fixed to a link.

    Attributes:
        link: Name of the link carrying it (e.g. ``"wrist_3_link"``).
        mass: Its mass [kg] (> 0).
        com: Its centre of mass (3,) [m], in the carrying link's frame.
        inertia: (ixx, iyy, izz, ixy, ixz, iyz) [kg m²] about its centre of mass, in the
            carrying link's axes; zeros (the default) make it a point mass.
    """

    link: str
    mass: float
    com: Vec3 = (0.0, 0.0, 0.0)
    inertia: Inertia6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Uncertainty:
    """A box of inertial uncertainty, drawn independently for every link with mass > 0.

    Each such link gets its own uniform draw: ``mass *= U(mass_scale)``, ``inertia *=
    U(inertia_scale)`` (one scalar per link, so the tensor stays consistent) and ``com +=
    U(-com_offset, com_offset)`` per axis of the link frame.

    Attributes:
        mass_scale: (low, high) factor on each link's mass, 0 < low <= high.
        inertia_scale: (low, high) factor on each link's inertia about its COM, 0 <= low <= high.
        com_offset: Largest offset of the centre of mass per axis [m], >= 0.

    Raises:
        InvalidUncertainty: An empty box, a non-finite bound or a non-positive mass factor.
    """

    mass_scale: tuple[float, float] = (1.0, 1.0)
    inertia_scale: tuple[float, float] = (1.0, 1.0)
    com_offset: float = 0.0

    def __post_init__(self) -> None:
        for name, (lo, hi), positive in (
            ("mass_scale", self.mass_scale, True),
            ("inertia_scale", self.inertia_scale, False),
        ):
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
                raise InvalidUncertainty(
                    name, f"({lo}, {hi}) is not a finite (low, high) pair; give low <= high"
                )
            if lo < 0.0 or (positive and lo == 0.0):
                floor = "0 < low" if positive else "0 <= low"
                raise InvalidUncertainty(
                    name, f"low = {lo} would give unphysical plants; give {floor} <= high"
                )
        if not (math.isfinite(self.com_offset) and self.com_offset >= 0.0):
            raise InvalidUncertainty(
                "com_offset", f"{self.com_offset} m is not a finite number >= 0"
            )

    @property
    def degenerate(self) -> bool:
        """True when the box holds only the nominal plant (scales (1, 1), offset 0)."""
        return (
            self.mass_scale == (1.0, 1.0)
            and self.inertia_scale == (1.0, 1.0)
            and self.com_offset == 0.0
        )


#: One link's draw: mass factor, inertia factor, COM offset (3,) [m].
_Draw = tuple[float, float, np.ndarray]


# --------------------------------------------------------------------------------------------
# Consistency checks
# --------------------------------------------------------------------------------------------


def _inertia_matrix(link: str, values: Sequence[float], what: str) -> np.ndarray:
    vals = np.asarray(values, dtype=float).reshape(-1)
    if vals.shape != (6,):
        raise InconsistentInertia(
            link, f"{what} needs 6 numbers (ixx, iyy, izz, ixy, ixz, iyz), got {vals.size}"
        )
    ixx, iyy, izz, ixy, ixz, iyz = vals
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def _vec3(link: str, values: Sequence[float], what: str) -> np.ndarray:
    vec = np.asarray(values, dtype=float).reshape(-1)
    if vec.shape != (3,):
        raise InconsistentInertia(link, f"{what} needs 3 numbers (x, y, z) [m], got {vec.size}")
    return vec


# --------------------------------------------------------------------------------------------
# Writing the perturbed URDF
# --------------------------------------------------------------------------------------------


@dataclass
class _Nominal:
    """The nominal URDF as read: yourdfpy's model and the elements yourdfpy drops."""

    urdf: yourdfpy.URDF
    extras: list[ET.Element]  # top-level <gazebo>, <transmission> ... kept verbatim
    text: str  # the checked text both were read from


def _load_urdf(urdf_path: Path, text: str | None = None) -> _Nominal:
    """The nominal URDF, read once: ``text`` (the nominal robot's ``urdf_text``) or the
    file's checked text, and yourdfpy given those very characters (as UTF-8 without a
    declaration), never the file to decode by itself."""
    path = Path(urdf_path)
    if text is None:
        if not path.is_file():
            raise RobotLoadError(str(path), "file not found; check the path")
        text = read_urdf_text(path)  # decoded once, no DOCTYPE/ENTITY in any encoding
    root = check_urdf_text(str(path), text)  # well-formed, <robot> root, size bounds
    body = _xml.strip_declaration(text).encode("utf-8")
    try:
        urdf = yourdfpy.URDF.load(
            io.BytesIO(body),
            build_scene_graph=False,
            load_meshes=False,
            mesh_dir=str(path.parent),
            # Keep mesh file names as written (the default handler makes them absolute).
            filename_handler=yourdfpy.filename_handler_null,
        )
    except Exception as exc:  # yourdfpy/lxml raise assorted types on bad files
        raise RobotLoadError(str(path), f"yourdfpy cannot read it ({clip(str(exc))})") from exc
    extras = [el for el in root if el.tag not in _YOURDFPY_TAGS]
    return _Nominal(urdf, extras, text)


def _is_massive(link: yourdfpy.Link) -> bool:
    inertial = link.inertial
    return inertial is not None and inertial.mass is not None and inertial.mass > 0.0


def _new_inertial(
    link: yourdfpy.Link, draw: _Draw | None, overrides: Sequence[LinkOverride]
) -> yourdfpy.Inertial:
    """A checked copy of ``link``'s inertial after a random draw and then the overrides.

    Args:
        link: The nominal link (not modified).
        draw: (mass factor, inertia factor, COM offset (3,) [m]), or None.
        overrides: Overrides of this link, applied in order.

    Raises:
        InconsistentInertia: The result is not a physical rigid body.
    """
    old = link.inertial
    origin = np.eye(4) if old is None or old.origin is None else np.array(old.origin, float)
    inertia = (
        np.zeros((3, 3)) if old is None or old.inertia is None else np.array(old.inertia, float)
    )
    mass = None if old is None or old.mass is None else float(old.mass)
    if draw is not None and mass is not None:
        mass_factor, inertia_factor, offset = draw
        mass *= float(mass_factor)
        inertia = inertia * float(inertia_factor)
        origin[:3, 3] += np.asarray(offset, dtype=float)
    for override in overrides:
        if override.mass is not None:
            mass = float(override.mass)
        if override.com is not None:
            origin[:3, 3] = _vec3(link.name, override.com, "com")
        if override.inertia is not None:
            inertia = _inertia_matrix(link.name, override.inertia, "inertia")
            origin[:3, :3] = np.eye(3)
    check_inertial(link.name, mass, origin, inertia)
    return yourdfpy.Inertial(origin=origin, mass=mass, inertia=inertia)


def _payload_inertial(payload: Payload) -> yourdfpy.Inertial:
    origin = np.eye(4)
    origin[:3, 3] = _vec3(PAYLOAD_LINK, payload.com, "payload com")
    inertia = _inertia_matrix(PAYLOAD_LINK, payload.inertia, "payload inertia")
    check_inertial(PAYLOAD_LINK, float(payload.mass), origin, inertia)
    return yourdfpy.Inertial(origin=origin, mass=float(payload.mass), inertia=inertia)


def _check_names(
    urdf: yourdfpy.URDF, overrides: Sequence[LinkOverride], payload: Payload | None
) -> None:
    valid = [link.name for link in urdf.robot.links]
    for name in [o.link for o in overrides] + ([payload.link] if payload else []):
        if name not in valid:
            raise FrameNotFound(name, valid)
    if payload is not None and (
        PAYLOAD_LINK in valid or PAYLOAD_JOINT in [j.name for j in urdf.robot.joints]
    ):
        raise RobotLoadError(
            urdf.robot.name,
            f"already has a link {PAYLOAD_LINK!r} or joint {PAYLOAD_JOINT!r}; rename it to "
            "add a payload",
        )


def _perturb(
    nominal: _Nominal,
    *,
    overrides: Sequence[LinkOverride],
    draw: Callable[[], _Draw] | None,
    payload: Payload | None,
) -> yourdfpy.URDF:
    """A perturbed copy of the nominal URDF (draws, then overrides, then the payload)."""
    urdf = copy.deepcopy(nominal.urdf)
    _check_names(urdf, overrides, payload)
    for link in urdf.robot.links:
        link_draw = draw() if draw is not None and _is_massive(link) else None
        mine = [o for o in overrides if o.link == link.name]
        if link_draw is not None or mine:
            link.inertial = _new_inertial(link, link_draw, mine)
    if payload is not None:
        urdf.robot.links.append(
            yourdfpy.Link(name=PAYLOAD_LINK, inertial=_payload_inertial(payload))
        )
        urdf.robot.joints.append(
            yourdfpy.Joint(
                name=PAYLOAD_JOINT,
                type="fixed",
                parent=payload.link,
                child=PAYLOAD_LINK,
                origin=np.eye(4),
            )
        )
    return urdf


def _to_text(urdf: yourdfpy.URDF, extras: Sequence[ET.Element], header: str) -> str:
    # write_xml_string() gives bytes, unindented, declared encoding='ASCII' (non-ASCII as
    # character references); re-indent with the standard library for a readable file.
    root = ET.fromstring(urdf.write_xml_string())
    root.extend(copy.deepcopy(list(extras)))
    ET.indent(root, space="  ")
    body = ET.tostring(root, encoding="unicode")
    comment = header
    while "--" in comment:  # "--" may not appear inside an XML comment
        comment = comment.replace("--", "- -")
    return f'<?xml version="1.0"?>\n<!-- {comment} -->\n{body}\n'


def _random_draw(uncertainty: Uncertainty, seed: int) -> Callable[[], _Draw]:
    rng = np.random.default_rng(seed)
    (m_lo, m_hi), (i_lo, i_hi), d = (
        uncertainty.mass_scale,
        uncertainty.inertia_scale,
        uncertainty.com_offset,
    )

    def draw() -> _Draw:
        return (
            float(rng.uniform(m_lo, m_hi)),
            float(rng.uniform(i_lo, i_hi)),
            rng.uniform(-d, d, size=3),
        )

    return draw


@dataclass(frozen=True)
class LinkDraw:
    """One link's random draw inside an :class:`Uncertainty` box (what :func:`perturb_urdf`
    applies before the overrides).

    Attributes:
        link: The URDF link.
        mass: Its drawn mass [kg] (nominal × ``mass_scale``).
        mass_scale: The drawn mass factor.
        inertia_scale: The drawn factor on its inertia about the centre of mass.
        com_offset: The drawn offset of its centre of mass (3,) [m], in the link frame.
    """

    link: str
    mass: float
    mass_scale: float
    inertia_scale: float
    com_offset: Vec3


def random_link_draws(
    urdf_path: Path, uncertainty: Uncertainty, seed: int = 0, *, text: str | None = None
) -> list[LinkDraw]:
    """The random draws :func:`perturb_urdf` makes for ``(uncertainty, seed)``, one per link
    with mass > 0 in file order (the same generator, in the same order).

    ``text``: the nominal URDF's checked text (``robot.urdf_text``) instead of the file's.

    Raises:
        RobotLoadError: The URDF cannot be read.
    """
    nominal = _load_urdf(Path(urdf_path), text)
    draw = _random_draw(uncertainty, seed)
    out = []
    for link in nominal.urdf.robot.links:
        if not _is_massive(link):
            continue
        mass_factor, inertia_factor, offset = draw()
        out.append(
            LinkDraw(
                link.name,
                float(link.inertial.mass) * mass_factor,
                mass_factor,
                inertia_factor,
                (float(offset[0]), float(offset[1]), float(offset[2])),
            )
        )
    return out


def perturb_urdf(
    urdf_path: Path,
    *,
    overrides: Sequence[LinkOverride] = (),
    uncertainty: Uncertainty | None = None,
    payload: Payload | None = None,
    seed: int = 0,
    text: str | None = None,
) -> str:
    """Write the truth plant's URDF: the nominal one with other inertial parameters.

    Random draws (one per link with mass > 0, in file order, from
    ``numpy.random.default_rng(seed)``) come first, then the overrides (in order; each replaces
    only the fields it gives), then the payload. The same arguments always give the same text.

    Args:
        urdf_path: The nominal URDF.
        overrides: Explicit inertial parameters for some links.
        uncertainty: Box of random perturbations (None: no random change).
        payload: An extra body fixed to a link (link ``payload``, fixed joint ``payload_joint``).
        seed: Seed of the random draws.
        text: The nominal URDF's checked text (``robot.urdf_text``, what the nominal model was
            built from); None: the file's, read and checked here the same way.

    Returns:
        The URDF XML text (a comment on its second line records how it was made). Mesh file
        names are kept as written; links come before joints, and top-level elements yourdfpy
        does not model (``<gazebo>``, ``<transmission>`` ...) are copied after them.

    Raises:
        RobotLoadError: The URDF cannot be read, or already has a link named ``payload``.
        FrameNotFound: An override or the payload names a link the URDF does not have.
        InconsistentInertia: A changed or added link would not be a physical rigid body.
    """
    nominal = _load_urdf(Path(urdf_path), text)
    draw = _random_draw(uncertainty, seed) if uncertainty is not None else None
    out = _perturb(nominal, overrides=overrides, draw=draw, payload=payload)
    header = (
        f"truth plant written by constrained_control.simulation.perturb from "
        f"{Path(urdf_path).name}: uncertainty={uncertainty}, seed={seed}, "
        f"overrides={list(overrides)}, payload={payload}"
    )
    return _to_text(out, nominal.extras, header)


# --------------------------------------------------------------------------------------------
# The paper's 2-DOF arm
# --------------------------------------------------------------------------------------------


def two_link_parameters(a: float, b: float, c: float, l1: float = 1.0) -> LinkOverride:
    """Link 2's inertial parameters realising the paper's (a, b, c) (conventions §5).

    With link 1 massless, a = m2 l1², b = I2 + m2 lc2², c = m2 l1 lc2, hence m2 = a / l1²,
    lc2 = c / (m2 l1) and I2 = b − c² / a. M is then [[a + b + 2c cos qe, b + c cos qe],
    [b + c cos qe, b]] and G = [a g cos qs + c g cos(qs + qe), c g cos(qs + qe)].

    Args:
        a: Paper's a [kg m²] (> 0).
        b: Paper's b [kg m²].
        c: Paper's c [kg m²].
        l1: Length of link 1 [m] (the elbow's offset along link 1's x axis in the URDF).

    Returns:
        An override of ``link2``: mass m2, COM (lc2, 0, 0), inertia I2 on all three axes (only
        the moment about the joint axis matters for the planar arm; equal moments keep the
        tensor consistent). Link 1 must be massless in the URDF (as in two_link.urdf).

    Raises:
        InconsistentInertia: When a <= 0, l1 <= 0 or a b < c² (I2 < 0: M indefinite).
    """
    values = f"(a, b, c) = ({a:g}, {b:g}, {c:g})"
    if not all(math.isfinite(x) for x in (a, b, c, l1)):
        raise InconsistentInertia("link2", f"{values}, l1 = {l1:g}: give finite numbers")
    if l1 <= 0.0:
        raise InconsistentInertia("link2", f"l1 = {l1:g} m must be positive")
    if a <= 0.0:
        raise InconsistentInertia(
            "link2", f"{values} is not physical: a = m2 l1^2 must be positive"
        )
    m2 = a / l1**2
    lc2 = c / (m2 * l1)
    i2 = b - m2 * lc2**2
    if i2 < -_EIG_TOL * max(1.0, abs(b)):
        raise InconsistentInertia(
            "link2",
            f"{values} is not physical: a b < c^2 makes M indefinite "
            f"(a b = {a * b:g}, c^2 = {c * c:g}); choose a b >= c^2",
        )
    i2 = max(i2, 0.0)  # a b == c^2 up to rounding: a point mass
    return LinkOverride("link2", mass=m2, com=(lc2, 0.0, 0.0), inertia=(i2, i2, i2, 0.0, 0.0, 0.0))


# --------------------------------------------------------------------------------------------
# Dynamic parameters and their uncertainty
# --------------------------------------------------------------------------------------------


def dynamic_parameters(model: pin.Model) -> np.ndarray:
    """The inertial parameter vector θ, linear in the dynamics: rnea(q, v, a) = Y(q, v, a) θ.

    Y is ``pinocchio.computeJointTorqueRegressor(model, data, q, v, a)`` (nv, 10 (njoints − 1)).

    Args:
        model: A Pinocchio model.

    Returns:
        θ (10 (njoints − 1),): per body (joints 1 .. njoints − 1, fixed links merged),
        [m, m cx, m cy, m cz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz] in the joint frame, inertias
        about the joint frame's origin [kg, kg m, kg m²].
    """
    return np.concatenate(
        [
            np.asarray(model.inertias[i].toDynamicParameters(), dtype=float).reshape(-1)
            for i in range(1, model.njoints)
        ]
    )


def _model_from_text(
    text: str, locked_joints: Sequence[str] | Mapping[str, float], source: str
) -> pin.Model:
    try:
        full = pin.buildModelFromXML(text)
    except (RuntimeError, ValueError) as exc:
        raise RobotLoadError(source, f"Pinocchio cannot build a model ({exc})") from exc
    if not locked_joints:
        return full
    movable = [str(n) for n in list(full.names)[1:]]
    for joint in locked_joints:
        if joint not in movable:
            raise JointNotFound(joint, movable)
    locked = (
        {str(k): float(v) for k, v in locked_joints.items()}
        if isinstance(locked_joints, Mapping)
        else dict.fromkeys(locked_joints, 0.0)
    )
    ids = [int(full.getJointId(j)) for j in locked]
    return pin.buildReducedModel(full, ids, locked_configuration(full, locked, source))


def _corner_draws(uncertainty: Uncertainty) -> list[_Draw]:
    (m_lo, m_hi), (i_lo, i_hi), d = (
        uncertainty.mass_scale,
        uncertainty.inertia_scale,
        uncertainty.com_offset,
    )
    corners = set(product({m_lo, m_hi}, {i_lo, i_hi}, {-d, d}, {-d, d}, {-d, d}))
    return [(m, i, np.array([x, y, z])) for m, i, x, y, z in sorted(corners)]


class _BodyMap:
    """Where a link's inertia lands in θ: its body (joint) and its pose in that joint's frame."""

    def __init__(self, model: pin.Model, source: str) -> None:
        self.model = model
        self.source = source
        self.size = 10 * (model.njoints - 1)

    def delta(self, link: str, new: yourdfpy.Inertial, old: yourdfpy.Inertial | None) -> np.ndarray:
        """θ change (size,) when ``link``'s inertial goes from ``old`` to ``new``."""
        if not self.model.existFrame(link, pin.BODY):
            raise RobotLoadError(self.source, f"Pinocchio has no body frame for link {link!r}")
        frame = self.model.frames[self.model.getFrameId(link, pin.BODY)]
        out = np.zeros(self.size)
        joint = int(frame.parentJoint)
        if joint == 0:  # fixed to the world: not in θ
            return out
        theta = self._theta(frame.placement, new)
        if old is not None and old.mass:
            theta = theta - self._theta(frame.placement, old)
        out[10 * (joint - 1) : 10 * joint] = theta
        return out

    @staticmethod
    def _theta(placement: pin.SE3, inertial: yourdfpy.Inertial) -> np.ndarray:
        origin = np.eye(4) if inertial.origin is None else np.asarray(inertial.origin, float)
        inertia = np.zeros((3, 3)) if inertial.inertia is None else inertial.inertia
        rot = origin[:3, :3]
        body = pin.Inertia(float(inertial.mass), origin[:3, 3].copy(), rot @ inertia @ rot.T)
        return np.asarray(placement.act(body).toDynamicParameters(), dtype=float)


def _constant(draw: _Draw) -> Callable[[], _Draw]:
    return lambda: draw


def parameter_bounds(
    urdf_path: Path,
    uncertainty: Uncertainty | None,
    payload: Payload | None = None,
    overrides: Sequence[LinkOverride] = (),
    samples: int = 64,
    seed: int = 0,
    locked_joints: Sequence[str] | Mapping[str, float] = (),
    text: str | None = None,
) -> np.ndarray:
    """Elementwise bound on |θ_true − θ_nominal| over an uncertainty box.

    The nominal θ is that of ``urdf_path`` as written (what the controller knows); the truth
    plants are those of ``perturb_urdf(urdf_path, overrides=..., uncertainty=...,
    payload=...)``, the payload counting in full (the controller does not know it).

    θ is linear in each link's inertia and the links are drawn independently, so Δθ is a sum of
    per-link terms and its extremes are the sums of the per-link extremes. Each link's extremes
    are taken over the draws of seeds ``seed .. seed + samples − 1`` (the very draws
    :func:`perturb_urdf` makes) and over the box's 32 corners (extreme mass and inertia factors,
    ±com_offset per axis); the bound is max(|Σ max|, |Σ min|) × 1.1 (+1e-12 on the entries that
    change, for rounding). It is empirical, not a proof: θ is quadratic in the COM offset, so a
    link's extreme can lie off the corners, which the 10 % margin is there to absorb. Summing
    per link matters where fixed links are merged into one body (the Panda's hand and fingers):
    drawing every link at the same corner would miss mixed-sign combinations.

    Args:
        urdf_path: The nominal URDF.
        uncertainty: The box (None: no random change, only overrides and payload).
        payload: An unknown payload carried by every truth plant.
        overrides: Explicit inertial parameters of the truth plant (applied after the draws).
        samples: Number of random draws per link (>= 0).
        seed: First seed of the random draws.
        locked_joints: Joints locked (at zero, or name → value), as in the nominal robot
            (``load_robot``).
        text: The nominal URDF's checked text (``robot.urdf_text``) instead of the file's.

    Returns:
        The bound (10 (njoints − 1),), ordered as :func:`dynamic_parameters`; exactly zero for
        the parameters no draw, override or payload changes.

    Raises:
        RobotLoadError, FrameNotFound, InconsistentInertia: As :func:`perturb_urdf`.
        JointNotFound: A locked joint the model does not have.
        ValueError: ``samples`` negative.
    """
    if samples < 0:
        raise ValueError(f"samples = {samples} must be >= 0")
    path = Path(urdf_path)
    nominal = _load_urdf(path, text)
    urdf = nominal.urdf
    _check_names(urdf, overrides, payload)
    model = _model_from_text(nominal.text, locked_joints, str(path))
    bodies = _BodyMap(model, str(path))

    draw_sets: list[dict[str, _Draw]] = []  # one per sample or corner: link name → draw
    if uncertainty is not None and not uncertainty.degenerate:
        massive = [link.name for link in urdf.robot.links if _is_massive(link)]
        for k in range(samples):
            draw = _random_draw(uncertainty, seed + k)
            draw_sets.append({name: draw() for name in massive})
        for corner in _corner_draws(uncertainty):
            draw_sets.append(dict.fromkeys(massive, corner))
    if not draw_sets:
        draw_sets.append({})

    hi = np.zeros(bodies.size)
    lo = np.zeros(bodies.size)
    for link in urdf.robot.links:
        mine = [o for o in overrides if o.link == link.name]
        deltas = [
            bodies.delta(link.name, _new_inertial(link, draws.get(link.name), mine), link.inertial)
            for draws in draw_sets
            if link.name in draws or mine
        ]
        if deltas:
            hi += np.max(deltas, axis=0)
            lo += np.min(deltas, axis=0)
    if payload is not None:
        change = bodies.delta(payload.link, _payload_inertial(payload), None)
        hi += change
        lo += change
    raw = np.maximum(np.abs(hi), np.abs(lo))
    return 1.1 * raw + 1e-12 * (raw > 0.0)
