r"""Constraint layer: holonomic constraints Φ(q) = 0 on the origins of robot frames.

Each constraint holds one frame's origin p(q) ∈ ℝ³ to a surface or curve given by
h(p) = 0, where every row of h is a **signed distance in metres with a unit-length
gradient** (DESIGN §2). The Lagrange multiplier λ of a row is then the force [N] that the
surface exerts on the robot along that row's normal, and a desired contact force is simply
λd. Several constraints stack their rows in order.

For Φ = h(p(q)) the module computes (DESIGN §2)

.. math::

    J = \nabla h^\top J_p, \qquad
    \dot J = \nabla h^\top \dot J_p + (\nabla^2 h\,\dot p)^\top J_p, \qquad
    \gamma = \dot J v = \nabla h^\top a_0 + \dot p^\top \nabla^2 h\,\dot p,

with :math:`J_p` the LOCAL_WORLD_ALIGNED linear frame Jacobian, :math:`\dot p = J_p v` and
:math:`a_0 = \dot J_p v` the frame's classical acceleration at q̈ = 0, so that
:math:`\ddot\Phi = J\ddot q + \gamma` (the second line of eq. (1) differentiated twice).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar, NamedTuple

import numpy as np
import pinocchio as pin

from .errors import InvalidConstraint, StateError
from .robot import Robot

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_IDENTITY3 = np.eye(3)
_IDENTITY3.setflags(write=False)
_ZERO_ROWS = {k: np.zeros((k, 3)) for k in (1, 2, 3)}
_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)
for _z in _ZERO_ROWS.values():
    _z.setflags(write=False)


class SurfaceTerms(NamedTuple):
    """A surface's rows evaluated at a point.

    Attributes:
        h: Signed distances (k,) [m].
        N: Unit gradients ∇hᵀ, one row each (k, 3) [-].
        Hpdot: Rows (∇²h ṗ)ᵀ (k, 3) [1/s].
    """

    h: np.ndarray
    N: np.ndarray
    Hpdot: np.ndarray


def _vector3(value: Sequence[float], what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (3,):
        raise InvalidConstraint(f"{what} must have 3 components, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise InvalidConstraint(f"{what} must be finite, got {arr.tolist()}")
    return arr


def _unit(value: Sequence[float], what: str) -> np.ndarray:
    arr = _vector3(value, what)
    norm = float(np.linalg.norm(arr))
    if norm < 1e-12:
        raise InvalidConstraint(f"{what} is the zero vector; give a nonzero direction")
    return arr / norm


def _positive(value: float, what: str) -> float:
    x = float(value)
    if not np.isfinite(x) or x <= 0.0:
        raise InvalidConstraint(f"{what} must be a positive number of metres, got {value}")
    return x


def _orthonormal_complement(a: np.ndarray) -> np.ndarray:
    """Two unit vectors (2, 3) orthogonal to unit ``a`` and to each other."""
    helper = np.eye(3)[int(np.argmin(np.abs(a)))]
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    return np.vstack([e1, e2])


def _radial(
    p: np.ndarray,
    center: tuple[float, float, float],
    axis: tuple[float, float, float],
    pdot: np.ndarray,
    what: str,
) -> tuple[float, float, list[float], list[float]]:
    """About the line through ``center`` along unit ``axis``: the axial distance a·(p − c),
    the radial distance ρ = ‖P (p − c)‖, its unit gradient u and (∇²ρ) ṗ = (P ṗ − u (u·ṗ))/ρ.

    Plain-float arithmetic: on 3-vectors it is several times cheaper than numpy calls.
    """
    a0, a1, a2 = axis
    x, y, z = p.tolist()
    d0, d1, d2 = x - center[0], y - center[1], z - center[2]
    da = a0 * d0 + a1 * d1 + a2 * d2
    w0, w1, w2 = d0 - a0 * da, d1 - a1 * da, d2 - a2 * da
    rho = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if rho < 1e-9:
        raise InvalidConstraint(
            f"the frame is on the {what}, where the distance has no gradient; "
            "start the robot away from it"
        )
    u0, u1, u2 = w0 / rho, w1 / rho, w2 / rho
    b0, b1, b2 = pdot.tolist()
    pa = a0 * b0 + a1 * b1 + a2 * b2
    s = u0 * b0 + u1 * b1 + u2 * b2
    hp = [
        (b0 - a0 * pa - u0 * s) / rho,
        (b1 - a1 * pa - u1 * s) / rho,
        (b2 - a2 * pa - u2 * s) / rho,
    ]
    return da, rho, [u0, u1, u2], hp


@dataclass(frozen=True)
class Plane:
    """Plane through ``point`` with normal ``normal``: one row n·(p − p0) [m]."""

    point: np.ndarray
    normal: np.ndarray
    _N: np.ndarray = field(repr=False, compare=False)
    kind: ClassVar[str] = "plane"
    rows: ClassVar[int] = 1
    linear: ClassVar[bool] = True

    def __init__(self, point: Sequence[float], normal: Sequence[float]) -> None:
        object.__setattr__(self, "point", _vector3(point, "plane point"))
        object.__setattr__(self, "normal", _unit(normal, "plane normal"))
        object.__setattr__(self, "_N", self.normal[None, :].copy())

    def evaluate(self, p: np.ndarray, pdot: np.ndarray) -> SurfaceTerms:
        """Return h, ∇hᵀ and (∇²h ṗ)ᵀ at the point ``p`` moving at ``pdot``."""
        h = np.array([self.normal @ (p - self.point)])
        return SurfaceTerms(h, self._N, _ZERO_ROWS[1])


@dataclass(frozen=True)
class Sphere:
    """Sphere of ``radius`` about ``center``: one row ‖p − c‖ − r [m]."""

    center: np.ndarray
    radius: float
    _c: tuple[float, float, float] = field(repr=False, compare=False)
    kind: ClassVar[str] = "sphere"
    rows: ClassVar[int] = 1
    linear: ClassVar[bool] = False

    def __init__(self, center: Sequence[float], radius: float) -> None:
        object.__setattr__(self, "center", _vector3(center, "sphere center"))
        object.__setattr__(self, "radius", _positive(radius, "sphere radius"))
        object.__setattr__(self, "_c", tuple(self.center.tolist()))

    def evaluate(self, p: np.ndarray, pdot: np.ndarray) -> SurfaceTerms:
        """Return h, ∇hᵀ and (∇²h ṗ)ᵀ at the point ``p`` moving at ``pdot``."""
        # plain floats: 3-vectors cost less in Python arithmetic than in numpy calls
        c0, c1, c2 = self._c
        x, y, z = p.tolist()
        d0, d1, d2 = x - c0, y - c1, z - c2
        rho = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if rho < 1e-9:
            raise InvalidConstraint(
                "the frame is on the sphere's centre, where the distance has no gradient; "
                "start the robot away from it"
            )
        u0, u1, u2 = d0 / rho, d1 / rho, d2 / rho
        a, b, c = pdot.tolist()
        s = u0 * a + u1 * b + u2 * c
        hp = [(a - u0 * s) / rho, (b - u1 * s) / rho, (c - u2 * s) / rho]
        return SurfaceTerms(np.array([rho - self.radius]), np.array([[u0, u1, u2]]), np.array([hp]))


@dataclass(frozen=True)
class Cylinder:
    """Infinite cylinder of ``radius`` about the axis through ``center`` along ``axis``.

    One row: distance to the axis − r [m].
    """

    center: np.ndarray
    axis: np.ndarray
    radius: float
    _c: tuple[float, float, float] = field(repr=False, compare=False)
    _a: tuple[float, float, float] = field(repr=False, compare=False)
    kind: ClassVar[str] = "cylinder"
    rows: ClassVar[int] = 1
    linear: ClassVar[bool] = False

    def __init__(self, center: Sequence[float], axis: Sequence[float], radius: float) -> None:
        object.__setattr__(self, "center", _vector3(center, "cylinder center"))
        object.__setattr__(self, "axis", _unit(axis, "cylinder axis"))
        object.__setattr__(self, "radius", _positive(radius, "cylinder radius"))
        object.__setattr__(self, "_c", tuple(self.center.tolist()))
        object.__setattr__(self, "_a", tuple(self.axis.tolist()))

    def evaluate(self, p: np.ndarray, pdot: np.ndarray) -> SurfaceTerms:
        """Return h, ∇hᵀ and (∇²h ṗ)ᵀ at the point ``p`` moving at ``pdot``."""
        _, rho, u, hp = _radial(p, self._c, self._a, pdot, "cylinder's axis")
        return SurfaceTerms(np.array([rho - self.radius]), np.array([u]), np.array([hp]))


@dataclass(frozen=True)
class Circle:
    """Circle of ``radius`` about ``center`` in the plane of unit ``normal``.

    Two rows: the distance to the circle's plane n·(p − c), then the radial distance in
    that plane minus r [m].
    """

    center: np.ndarray
    normal: np.ndarray
    radius: float
    _c: tuple[float, float, float] = field(repr=False, compare=False)
    _n: tuple[float, float, float] = field(repr=False, compare=False)
    kind: ClassVar[str] = "circle"
    rows: ClassVar[int] = 2
    linear: ClassVar[bool] = False

    def __init__(self, center: Sequence[float], normal: Sequence[float], radius: float) -> None:
        object.__setattr__(self, "center", _vector3(center, "circle center"))
        object.__setattr__(self, "normal", _unit(normal, "circle normal"))
        object.__setattr__(self, "radius", _positive(radius, "circle radius"))
        object.__setattr__(self, "_c", tuple(self.center.tolist()))
        object.__setattr__(self, "_n", tuple(self.normal.tolist()))

    def evaluate(self, p: np.ndarray, pdot: np.ndarray) -> SurfaceTerms:
        """Return h, ∇hᵀ and (∇²h ṗ)ᵀ at the point ``p`` moving at ``pdot``."""
        dn, rho, u, hp = _radial(p, self._c, self._n, pdot, "circle's axis")
        return SurfaceTerms(
            np.array([dn, rho - self.radius]),
            np.array([self._n, u]),
            np.array([[0.0, 0.0, 0.0], hp]),
        )


@dataclass(frozen=True)
class Line:
    """Straight line through ``point`` along ``direction``.

    Two rows: the distances e1·(p − p0), e2·(p − p0) along two orthonormal directions
    perpendicular to the line [m].
    """

    point: np.ndarray
    direction: np.ndarray
    _E: np.ndarray = field(repr=False, compare=False)
    kind: ClassVar[str] = "line"
    rows: ClassVar[int] = 2
    linear: ClassVar[bool] = True

    def __init__(self, point: Sequence[float], direction: Sequence[float]) -> None:
        object.__setattr__(self, "point", _vector3(point, "line point"))
        object.__setattr__(self, "direction", _unit(direction, "line direction"))
        object.__setattr__(self, "_E", _orthonormal_complement(self.direction))

    @property
    def normals(self) -> np.ndarray:
        """The two row directions e1, e2 (2, 3)."""
        return _orthonormal_complement(self.direction)

    def evaluate(self, p: np.ndarray, pdot: np.ndarray) -> SurfaceTerms:
        """Return h, ∇hᵀ and (∇²h ṗ)ᵀ at the point ``p`` moving at ``pdot``."""
        E = self._E
        return SurfaceTerms(E @ (p - self.point), E, _ZERO_ROWS[2])


@dataclass(frozen=True)
class Point:
    """A fixed point ``point``: three rows p − p0 in world axes [m]."""

    point: np.ndarray
    kind: ClassVar[str] = "point"
    rows: ClassVar[int] = 3
    linear: ClassVar[bool] = True

    def __init__(self, point: Sequence[float]) -> None:
        object.__setattr__(self, "point", _vector3(point, "point"))

    def evaluate(self, p: np.ndarray, pdot: np.ndarray) -> SurfaceTerms:
        """Return h, ∇hᵀ and (∇²h ṗ)ᵀ at the point ``p`` moving at ``pdot``."""
        return SurfaceTerms(p - self.point, _IDENTITY3, _ZERO_ROWS[3])


Surface = Plane | Sphere | Cylinder | Circle | Line | Point

#: Surface kinds by their spec name.
SURFACES: dict[str, type] = {
    cls.kind: cls for cls in (Plane, Sphere, Cylinder, Circle, Line, Point)
}


@dataclass(frozen=True)
class FrameConstraint:
    """One surface holding the origin of one frame.

    Attributes:
        frame: Name of the constrained frame.
        surface: The surface (:class:`Plane`, :class:`Sphere` ...).
    """

    frame: str
    surface: Surface

    @property
    def rows(self) -> int:
        """Number of rows of Φ this constraint contributes."""
        return self.surface.rows


class ConstraintEvaluation(NamedTuple):
    """Φ, J and γ at a state; unpacks as ``phi, J, gamma``.

    Attributes:
        phi: Constraint values Φ(q) (m,) [m].
        J: Constraint Jacobian ∂Φ/∂q (m, nv) [m/rad or -].
        gamma: Drift γ = J̇ v (m,) [m/s²].
    """

    phi: np.ndarray
    J: np.ndarray
    gamma: np.ndarray


@dataclass(frozen=True, slots=True)
class ConstraintTerms:
    """Everything the reduction needs of the constraint at one state.

    Attributes:
        phi: Φ(q) (m,) [m].
        J: ∂Φ/∂q (m, nv).
        Jdot: dJ/dt along v (m, nv) [1/s].
        gamma: J̇ v (m,) [m/s²].
        positions: Origins of the constrained frames, one row each (k, 3) [m].
        normals: Unit row gradients ∇hᵀ (m, 3): the world direction of each row's force.
    """

    phi: np.ndarray
    J: np.ndarray
    Jdot: np.ndarray
    gamma: np.ndarray
    positions: np.ndarray
    normals: np.ndarray


class ConstraintSet:
    """The stacked constraint Φ(q) = 0 of a robot (rows in the order given).

    Args:
        robot: The robot whose frames are constrained.
        constraints: The frame constraints, stacked in order.

    Raises:
        FrameNotFound: A constraint names a frame the model does not have.
        InvalidConstraint: No constraint given.
    """

    def __init__(self, robot: Robot, constraints: Sequence[FrameConstraint]) -> None:
        if not constraints:
            raise InvalidConstraint("no constraint given; add at least one [[constraint]]")
        self.robot = robot
        self.constraints = tuple(constraints)
        self.frame_ids = [robot.frame_id(c.frame) for c in self.constraints]
        self.m = sum(c.rows for c in self.constraints)
        self._data = robot.model.createData()

    @property
    def kinds(self) -> list[str]:
        """Surface kind of each constraint."""
        return [c.surface.kind for c in self.constraints]

    @property
    def row_labels(self) -> list[str]:
        """A label per row, ``"frame:kind[i]"``."""
        labels = []
        for c in self.constraints:
            for i in range(c.rows):
                suffix = f"[{i}]" if c.rows > 1 else ""
                labels.append(f"{c.frame}:{c.surface.kind}{suffix}")
        return labels

    def compute_terms(self, data: pin.Data, v: np.ndarray) -> ConstraintTerms:
        """Compute Φ, J, J̇ and γ from kinematics already in ``data``.

        ``data`` must hold ``pin.computeJointJacobiansTimeVariation(model, data, q, v)``
        for the same (q, v); this lets one owner of the Data compute kinematics once.

        Args:
            data: Pinocchio data with joint Jacobians and their time variation.
            v: Joint velocity (nv,) [rad/s].

        Returns:
            The :class:`ConstraintTerms` at the state.
        """
        model = self.robot.model
        if len(self.constraints) == 1:
            c, fid = self.constraints[0], self.frame_ids[0]
            p = pin.updateFramePlacement(model, data, fid).translation
            Jp = pin.getFrameJacobian(model, data, fid, _LWA)[:3]
            dJp = pin.getFrameJacobianTimeVariation(model, data, fid, _LWA)[:3]
            terms = c.surface.evaluate(p, Jp @ v)
            J = terms.N @ Jp
            Jdot = terms.N @ dJp
            if not c.surface.linear:
                Jdot += terms.Hpdot @ Jp
            return ConstraintTerms(terms.h, J, Jdot, Jdot @ v, p[None, :], terms.N)
        nv = model.nv
        phi = np.empty(self.m)
        J = np.empty((self.m, nv))
        Jdot = np.empty((self.m, nv))
        normals = np.empty((self.m, 3))
        positions = np.empty((len(self.constraints), 3))
        row = 0
        for k, (c, fid) in enumerate(zip(self.constraints, self.frame_ids, strict=True)):
            p = pin.updateFramePlacement(model, data, fid).translation
            Jp = pin.getFrameJacobian(model, data, fid, _LWA)[:3]
            dJp = pin.getFrameJacobianTimeVariation(model, data, fid, _LWA)[:3]
            pdot = Jp @ v
            terms = c.surface.evaluate(p, pdot)
            sl = slice(row, row + c.rows)
            phi[sl] = terms.h
            J[sl] = terms.N @ Jp
            Jdot[sl] = terms.N @ dJp + terms.Hpdot @ Jp
            normals[sl] = terms.N
            positions[k] = p
            row += c.rows
        return ConstraintTerms(phi, J, Jdot, Jdot @ v, positions, normals)

    def compute_dynamics_terms(
        self, data: pin.Data, v: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Φ (m,), J (m, nv), γ (m,)) from ``pin.computeAllTerms(model, data, q, v)``.

        What a plant's KKT solve needs and no more (no J̇ matrix): γ = ∇hᵀ a0 + ṗᵀ∇²h ṗ with
        a0 the frame's classical acceleration at q̈ = 0, which ``computeAllTerms`` leaves in
        ``data`` (its bias-acceleration pass).
        """
        model = self.robot.model
        if len(self.constraints) == 1:
            c, fid = self.constraints[0], self.frame_ids[0]
            p = pin.updateFramePlacement(model, data, fid).translation
            Jp = pin.getFrameJacobian(model, data, fid, _LWA)[:3]
            a0 = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).linear
            pdot = Jp @ v
            terms = c.surface.evaluate(p, pdot)
            gamma = terms.N @ a0
            if not c.surface.linear:
                gamma += terms.Hpdot @ pdot
            return terms.h, terms.N @ Jp, gamma
        phi = np.empty(self.m)
        J = np.empty((self.m, model.nv))
        gamma = np.empty(self.m)
        row = 0
        for c, fid in zip(self.constraints, self.frame_ids, strict=True):
            p = pin.updateFramePlacement(model, data, fid).translation
            Jp = pin.getFrameJacobian(model, data, fid, _LWA)[:3]
            a0 = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).linear
            pdot = Jp @ v
            terms = c.surface.evaluate(p, pdot)
            sl = slice(row, row + c.rows)
            phi[sl] = terms.h
            J[sl] = terms.N @ Jp
            gamma[sl] = terms.N @ a0 + terms.Hpdot @ pdot
            row += c.rows
        return phi, J, gamma

    def compute_drift(self, data: pin.Data, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """γ(q, v) = J̇ v (m,) [m/s²] at any velocity, from forward kinematics with q̈ = 0.

        Overwrites the kinematics in ``data`` (use it after the terms at the real state are
        taken). Used by the force loop for γ at the desired velocity.
        """
        model = self.robot.model
        pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
        out = np.empty(self.m)
        row = 0
        for c, fid in zip(self.constraints, self.frame_ids, strict=True):
            p = pin.updateFramePlacement(model, data, fid).translation
            a0 = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).linear
            pdot = pin.getFrameVelocity(model, data, fid, _LWA).linear
            terms = c.surface.evaluate(p, pdot)
            g = terms.N @ a0
            if not c.surface.linear:
                g = g + terms.Hpdot @ pdot
            out[row : row + c.rows] = g
            row += c.rows
        return out

    def compute_all(self, q: np.ndarray, v: np.ndarray | None = None) -> ConstraintTerms:
        """Compute :class:`ConstraintTerms` at (q, v) with this object's own Data."""
        q, v = check_state(self.robot, q, v)
        pin.computeJointJacobiansTimeVariation(self.robot.model, self._data, q, v)
        return self.compute_terms(self._data, v)

    def evaluate(self, q: np.ndarray, v: np.ndarray | None = None) -> ConstraintEvaluation:
        """Return Φ(q) (m,), J(q) (m, nv) and γ(q, v) = J̇ v (m,) at the state (q, v).

        Args:
            q: Configuration (nq,) [rad or m].
            v: Velocity (nv,) [rad/s]; zero when omitted.
        """
        t = self.compute_all(q, v)
        return ConstraintEvaluation(t.phi, t.J, t.gamma)

    def compute_phi(self, q: np.ndarray) -> np.ndarray:
        """Return only Φ(q) (m,) [m] (forward kinematics, no Jacobian)."""
        model, data = self.robot.model, self._data
        pin.forwardKinematics(model, data, q)
        if len(self.constraints) == 1:
            p = pin.updateFramePlacement(model, data, self.frame_ids[0]).translation
            return self.constraints[0].surface.evaluate(p, _ZERO3).h
        out = np.empty(self.m)
        row = 0
        zero = _ZERO3
        for c, fid in zip(self.constraints, self.frame_ids, strict=True):
            p = pin.updateFramePlacement(model, data, fid).translation
            out[row : row + c.rows] = c.surface.evaluate(p, zero).h
            row += c.rows
        return out

    def compute_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return (Φ(q) (m,), J(q) (m, nv)) without the velocity terms."""
        model, data = self.robot.model, self._data
        pin.computeJointJacobians(model, data, q)
        phi = np.empty(self.m)
        J = np.empty((self.m, model.nv))
        row = 0
        zero = np.zeros(3)
        for c, fid in zip(self.constraints, self.frame_ids, strict=True):
            p = pin.updateFramePlacement(model, data, fid).translation
            Jp = pin.getFrameJacobian(model, data, fid, _LWA)[:3]
            terms = c.surface.evaluate(p, zero)
            phi[row : row + c.rows] = terms.h
            J[row : row + c.rows] = terms.N @ Jp
            row += c.rows
        return phi, J


def check_state(
    robot: Robot, q: np.ndarray, v: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Return (q, v) as float arrays of the model's sizes, refusing wrong shapes and NaN.

    Raises:
        StateError: Wrong length or non-finite entries.
    """
    if (
        type(q) is np.ndarray
        and type(v) is np.ndarray
        and q.dtype == np.float64
        and v.dtype == np.float64
        and q.shape == (robot.nq,)
        and v.shape == (robot.nv,)
    ):
        # fast path (the control loop): right types and sizes, only finiteness to check
        if not math.isfinite(float(q @ q) + float(v @ v)):
            raise StateError("q or v has NaN or infinite entries (or absurdly large ones)")
        return q, v
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.shape != (robot.nq,):
        raise StateError(f"q has {q.size} entries, the model has nq = {robot.nq}")
    v = np.zeros(robot.nv) if v is None else np.asarray(v, dtype=float).reshape(-1)
    if v.shape != (robot.nv,):
        raise StateError(f"v has {v.size} entries, the model has nv = {robot.nv}")
    # a NaN or inf anywhere makes the sum of squares non-finite (one cheap dot each)
    if not (math.isfinite(float(q @ q)) and math.isfinite(float(v @ v))):
        raise StateError("q or v has NaN or infinite entries (or absurdly large ones)")
    return q, v
