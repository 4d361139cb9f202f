r"""Constraint layer: holonomic constraints Φ(q) = 0 on points of robot frames.

Each constraint holds one point of one frame — its origin, or a tool point ``offset`` in the
frame's own axes — on a surface h(p) = 0 of a registered kind
(:mod:`constrained_control.surfaces`), every row a **signed distance in metres with a
unit-length gradient** (conventions §2). The Lagrange multiplier λ of a row is then the force [N]
that the surface exerts on the robot along that row's normal. Constraints stack their rows in
order.

For Φ = h(p(q)) the module computes

.. math::

    J = N J_p, \qquad \dot J = N \dot J_p + H J_p, \qquad
    \gamma = \dot J v = N a_0 + H \dot p,

with N = ∇hᵀ, H = (∇²h ṗ)ᵀ from the surface, :math:`J_p` the point's Jacobian (world axes),
:math:`\dot p = J_p v` and :math:`a_0` the point's classical acceleration at q̈ = 0, so that
:math:`\ddot\Phi = J\ddot q + \gamma`. For a point r = R·offset away from the frame origin
(frame rotation R, LOCAL_WORLD_ALIGNED frame Jacobian :math:`[J_v; J_\omega]`, ω = J_ω v):

.. math::

    J_p = J_v - [r]_\times J_\omega, \qquad
    \dot J_p = \dot J_v - [\omega\times r]_\times J_\omega - [r]_\times \dot J_\omega, \qquad
    a_0 = a_v + \alpha\times r + \omega\times(\omega\times r).

**Rows of the frame's rotation** (conventions §2). A constraint with a tool ``axis`` a (a unit
vector in the frame's axes) on a one-row kind adds two rows holding the world axis R a along
the inward normal u = −n, n = ∇h(p): with (a, b1, b2) right-handed and orthonormal and
s_i = R c_i, (c1, c2) = (b2, −b1),

.. math::

    \Phi_i = u\cdot s_i = -n\cdot s_i, \qquad
    N_i = \partial\Phi_i/\partial p = -(\nabla^2 h\, s_i)^\top, \qquad
    W_i = \partial\Phi_i/\partial\theta = (n\times s_i)^\top,

(θ a small world rotation of the frame), i.e. the components along the tool's b1, b2 of
u × R a: zero exactly when R a = ±u, of norm sin ϑ with ϑ the angle between R a and u (the
length of the axis's component orthogonal to the normal). At alignment W_i = R b_i: λ_i is
the torque [N m] the surface exerts on the tool about its axis b_i. Rows whose value depends on
the rotation (these and the ``orientation`` kind's) enter J, J̇ and γ through

.. math::

    J = N J_p + W J_\omega, \quad
    \dot J = N \dot J_p + H J_p + W \dot J_\omega + H_w J_\omega, \quad
    \gamma = N a_0 + H \dot p + W \alpha + H_w \omega,

with :math:`H = \dot N`, :math:`H_w = \dot W` along (ṗ, ω) and α the angular acceleration at
q̈ = 0; for the axis rows :math:`H_i = -(\nabla^3 h[\dot p, s_i] + \nabla^2 h(\omega\times
s_i))^\top` and :math:`H_{w,i} = (\dot n\times s_i + n\times(\omega\times s_i))^\top`,
ṅ = ∇²h ṗ (:func:`axis_rows`; ∇²h from three evaluations of the kind with unit ṗ, ∇³h from
the kind's ``third`` or central differences, :mod:`constrained_control.surfaces`).

The compiled functions here are the only implementation; :class:`ConstraintSet` calls them
through the compiled loop (:mod:`constrained_control.compiled`), and so do the reduced model,
the controller and the truth plant.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin
from numba import njit

from .errors import InvalidArgument, InvalidConstraint, StateError
from .layout import allocate, take, take2
from .robot import Robot
from .surfaces import (
    MAX_ROWS,
    NPRM,
    Circle,
    Cylinder,
    Line,
    Plane,
    Point,
    Sphere,
    Surface,
    SurfaceTerms,
    axis_complement,
    singular_point_error,
)
from .surfaces import cross3 as _cross

__all__ = [
    "Circle",
    "ConstraintEvaluation",
    "ConstraintModelArrays",
    "ConstraintSet",
    "ConstraintTerms",
    "ConstraintWork",
    "Cylinder",
    "FrameConstraint",
    "Line",
    "Plane",
    "Point",
    "Sphere",
    "Surface",
    "SurfaceTerms",
    "check_state",
]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

#: What a row evaluation computes (the ``mode`` of the compiled functions).
MODE_PHI = 0  #: Φ only (forward kinematics at q)
MODE_JACOBIAN = 1  #: Φ and J
MODE_TERMS = 2  #: Φ, J, J̇ and γ = J̇ v (frame Jacobians and their time variation at (q, v))
MODE_DRIFT = 3  #: γ only, at any velocity (frame velocity and acceleration at q̈ = 0)
MODE_DYNAMICS = 4  #: Φ, J and γ from the joint-level kinematics of the truth plant

#: What a constraint's rows depend on (``ConstraintModelArrays.rotating``).
ROWS_POINT = 0  #: the point only (a surface kind)
ROWS_AXIS = 1  #: a one-row kind and the two rows of its tool axis (point and rotation)
ROWS_FRAME = 2  #: a kind whose rows depend on the frame's rotation (``orientation``)


# ------------------------------------------------------------------------------ layouts
class ConstraintModelArrays(NamedTuple):
    """The constant arrays of a stacked constraint (k constraints, m rows, n joints).

    Attributes:
        kinds: (k,) registry index of each constraint's surface kind.
        rows: (k,) rows of each constraint.
        start: (k + 1,) first row of each constraint (and m at the end).
        support: (k, n) 1 where joint j moves constraint c's frame, else 0.
        prm: (k, NPRM) the surfaces' parameters.
        offset: (k, 3) [m] the constrained point in the frame's own axes.
        local_point: (k, 3) [m] the constrained point in its parent joint's frame.
        rotating: (k,) ROWS_POINT, ROWS_AXIS or ROWS_FRAME.
        axis_vectors: (k, 6) c1, c2 of the tool axis in the frame's axes (ROWS_AXIS).
        local_rotation: (k, 9) the frame's rotation in its parent joint's frame (row-major).
    """

    kinds: np.ndarray
    rows: np.ndarray
    start: np.ndarray
    support: np.ndarray
    prm: np.ndarray
    offset: np.ndarray
    local_point: np.ndarray
    rotating: np.ndarray
    axis_vectors: np.ndarray
    local_rotation: np.ndarray


class ConstraintWork(NamedTuple):
    """The work arrays of one constraint evaluation.

    Attributes:
        phi: (m,) Φ [m].
        J: (m, n) ∂Φ/∂q.
        Jdot: (m, n) dJ/dt along v [1/s].
        gamma: (m,) J̇ v [m/s²].
        normals: (m, 3) unit row gradients ∇hᵀ (the world direction of each row's force).
        points: (k, 3) [m] the constrained points.
        h, N, H: (3,), (3, 3), (3, 3) one surface's rows (scratch).
        p, pdot, acc: (3,) the current point, its velocity and classical acceleration.
        Jp, dJp: (3, n) the current point's Jacobian and its time derivative.
        scratch: (8,) more scratch; ``scratch[7]`` holds the failing constraint's index.
        R: (3, 3) the current frame's rotation (rows that depend on it).
        omega, alpha: (3,) its angular velocity [rad/s] and acceleration at q̈ = 0 [rad/s²].
        Jw, dJw: (3, n) its angular Jacobian J_ω and J̇_ω.
        W, Hw: (3, 3) one constraint's ∂h/∂θ and its rate (scratch).
        hess: (3, 3) the Hessian ∇²h of a tool axis's surface row.
        third: (2, 3) ∇³h[ṗ, s_i] of a tool axis.
        tool: (2, 3) s_i = R c_i of a tool axis (world axes).
        unit, hx, Nx, Hx, T3, pp, pm, Hp, Hm: scratch of the Hessian and third-derivative calls.
    """

    phi: np.ndarray
    J: np.ndarray
    Jdot: np.ndarray
    gamma: np.ndarray
    normals: np.ndarray
    points: np.ndarray
    h: np.ndarray
    N: np.ndarray
    H: np.ndarray
    p: np.ndarray
    pdot: np.ndarray
    acc: np.ndarray
    Jp: np.ndarray
    dJp: np.ndarray
    scratch: np.ndarray
    R: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray
    Jw: np.ndarray
    dJw: np.ndarray
    W: np.ndarray
    Hw: np.ndarray
    hess: np.ndarray
    third: np.ndarray
    tool: np.ndarray
    unit: np.ndarray
    hx: np.ndarray
    Nx: np.ndarray
    Hx: np.ndarray
    T3: np.ndarray
    pp: np.ndarray
    pm: np.ndarray
    Hp: np.ndarray
    Hm: np.ndarray


@njit(cache=True, inline="always", error_model="numpy")
def constraint_model(ci, cf, oi, of, k, m, n):
    """Views of a stacked constraint's constants in (ci, cf) from offsets (oi, of).

    Returns:
        (ConstraintModelArrays, oi, of) with the offsets after it.
    """
    kinds, oi = take(ci, oi, k)
    rows, oi = take(ci, oi, k)
    start, oi = take(ci, oi, k + 1)
    support, oi = take2(ci, oi, k, n)
    prm, of = take2(cf, of, k, NPRM)
    offset, of = take2(cf, of, k, 3)
    local_point, of = take2(cf, of, k, 3)
    rotating, oi = take(ci, oi, k)
    axis_vectors, of = take2(cf, of, k, 6)
    local_rotation, of = take2(cf, of, k, 9)
    cm = ConstraintModelArrays(
        kinds,
        rows,
        start,
        support,
        prm,
        offset,
        local_point,
        rotating,
        axis_vectors,
        local_rotation,
    )
    return cm, oi, of


@njit(cache=True, inline="always", error_model="numpy")
def constraint_work(w, ow, k, m, n):
    """Views of one constraint evaluation's work arrays in w from offset ow.

    Returns:
        (ConstraintWork, ow) with the offset after it.
    """
    phi, ow = take(w, ow, m)
    J, ow = take2(w, ow, m, n)
    Jdot, ow = take2(w, ow, m, n)
    gamma, ow = take(w, ow, m)
    normals, ow = take2(w, ow, m, 3)
    points, ow = take2(w, ow, k, 3)
    h, ow = take(w, ow, MAX_ROWS)
    N, ow = take2(w, ow, MAX_ROWS, 3)
    H, ow = take2(w, ow, MAX_ROWS, 3)
    p, ow = take(w, ow, 3)
    pdot, ow = take(w, ow, 3)
    acc, ow = take(w, ow, 3)
    Jp, ow = take2(w, ow, 3, n)
    dJp, ow = take2(w, ow, 3, n)
    scratch, ow = take(w, ow, 8)
    R, ow = take2(w, ow, 3, 3)
    omega, ow = take(w, ow, 3)
    alpha, ow = take(w, ow, 3)
    Jw, ow = take2(w, ow, 3, n)
    dJw, ow = take2(w, ow, 3, n)
    W, ow = take2(w, ow, MAX_ROWS, 3)
    Hw, ow = take2(w, ow, MAX_ROWS, 3)
    hess, ow = take2(w, ow, 3, 3)
    third, ow = take2(w, ow, 2, 3)
    tool, ow = take2(w, ow, 2, 3)
    unit, ow = take(w, ow, 3)
    hx, ow = take(w, ow, MAX_ROWS)
    Nx, ow = take2(w, ow, MAX_ROWS, 3)
    Hx, ow = take2(w, ow, MAX_ROWS, 3)
    T3, ow = take2(w, ow, MAX_ROWS, 3)
    pp, ow = take(w, ow, 3)
    pm, ow = take(w, ow, 3)
    Hp, ow = take2(w, ow, MAX_ROWS, 3)
    Hm, ow = take2(w, ow, MAX_ROWS, 3)
    work = ConstraintWork(
        phi, J, Jdot, gamma, normals, points, h, N, H, p, pdot, acc, Jp, dJp, scratch,
        R, omega, alpha, Jw, dJw, W, Hw, hess, third, tool, unit, hx, Nx, Hx, T3, pp, pm, Hp, Hm,
    )  # fmt: skip
    return work, ow


@njit(cache=True, inline="always", error_model="numpy")
def _constraint_set_layout(ci, cf, w):
    """The layout of a :class:`ConstraintSet`'s own evaluation (header k, m, n)."""
    k, m, n = ci[0], ci[1], ci[2]
    cm, oi, of = constraint_model(ci, cf, 3, 0, k, m, n)
    cw, ow = constraint_work(w, 0, k, m, n)
    return (cm, cw), oi, of, ow


# ------------------------------------------------------------------- compiled kinematics
@njit(cache=True, inline="always", error_model="numpy")
def frame_point(mode, c, v, H4, J6, dJ6, A6, V6, offset, cw):
    r"""Kinematics of constraint c's point from its frame's (LOCAL_WORLD_ALIGNED) kinematics.

    Inputs are stacked per constraint: ``H4`` (4k, 4) frame placements, ``J6``/``dJ6``
    (6k, n) frame Jacobians and their time variation, ``A6``/``V6`` (6k,) classical
    accelerations at q̈ = 0 and velocities. Writes ``cw.p`` and, by mode, ``cw.Jp``
    (J_p = J_v − [r]× J_ω), ``cw.pdot`` and ``cw.dJp`` (MODE_TERMS:
    J̇_p = J̇_v − [ω×r]× J_ω − [r]× J̇_ω) or ``cw.pdot`` and ``cw.acc`` (MODE_DRIFT:
    a0 = a_v + α×r + ω×(ω×r)), with r = R·offset.
    """
    b4 = 4 * c
    r0 = H4[b4, 0] * offset[0] + H4[b4, 1] * offset[1] + H4[b4, 2] * offset[2]
    r1 = H4[b4 + 1, 0] * offset[0] + H4[b4 + 1, 1] * offset[1] + H4[b4 + 1, 2] * offset[2]
    r2 = H4[b4 + 2, 0] * offset[0] + H4[b4 + 2, 1] * offset[1] + H4[b4 + 2, 2] * offset[2]
    cw.p[0] = H4[b4, 3] + r0
    cw.p[1] = H4[b4 + 1, 3] + r1
    cw.p[2] = H4[b4 + 2, 3] + r2
    n = cw.Jp.shape[1]
    if mode == MODE_PHI:
        for i in range(3):
            cw.pdot[i] = 0.0
        return
    if mode == MODE_DRIFT:
        b6 = 6 * c
        w0, w1, w2 = V6[b6 + 3], V6[b6 + 4], V6[b6 + 5]
        x0, x1, x2 = _cross(w0, w1, w2, r0, r1, r2)  # ω × r
        cw.pdot[0] = V6[b6] + x0
        cw.pdot[1] = V6[b6 + 1] + x1
        cw.pdot[2] = V6[b6 + 2] + x2
        y0, y1, y2 = _cross(A6[b6 + 3], A6[b6 + 4], A6[b6 + 5], r0, r1, r2)  # α × r
        z0, z1, z2 = _cross(w0, w1, w2, x0, x1, x2)  # ω × (ω × r)
        cw.acc[0] = A6[b6] + y0 + z0
        cw.acc[1] = A6[b6 + 1] + y1 + z1
        cw.acc[2] = A6[b6 + 2] + y2 + z2
        return
    b6 = 6 * c
    for j in range(n):  # J_p = J_v − r × J_ω (column by column)
        a0, a1, a2 = J6[b6 + 3, j], J6[b6 + 4, j], J6[b6 + 5, j]
        x0, x1, x2 = _cross(r0, r1, r2, a0, a1, a2)
        cw.Jp[0, j] = J6[b6, j] - x0
        cw.Jp[1, j] = J6[b6 + 1, j] - x1
        cw.Jp[2, j] = J6[b6 + 2, j] - x2
    if mode == MODE_JACOBIAN:
        for i in range(3):
            cw.pdot[i] = 0.0
        return
    # MODE_TERMS: ω = J_ω v, ṙ = ω × r
    w0 = 0.0
    w1 = 0.0
    w2 = 0.0
    for j in range(n):
        w0 += J6[b6 + 3, j] * v[j]
        w1 += J6[b6 + 4, j] * v[j]
        w2 += J6[b6 + 5, j] * v[j]
    d0, d1, d2 = _cross(w0, w1, w2, r0, r1, r2)
    for i in range(3):
        acc = 0.0
        for j in range(n):
            acc += cw.Jp[i, j] * v[j]
        cw.pdot[i] = acc
    for j in range(n):
        a0, a1, a2 = J6[b6 + 3, j], J6[b6 + 4, j], J6[b6 + 5, j]
        e0, e1, e2 = dJ6[b6 + 3, j], dJ6[b6 + 4, j], dJ6[b6 + 5, j]
        x0, x1, x2 = _cross(d0, d1, d2, a0, a1, a2)
        y0, y1, y2 = _cross(r0, r1, r2, e0, e1, e2)
        cw.dJp[0, j] = dJ6[b6, j] - x0 - y0
        cw.dJp[1, j] = dJ6[b6 + 1, j] - x1 - y1
        cw.dJp[2, j] = dJ6[b6 + 2, j] - x2 - y2


@njit(cache=True, inline="always", error_model="numpy")
def joint_point(c, v, oMi_p, oMi_R, v6, a6, g, Jw, support, local_point, cw):
    r"""Kinematics of constraint c's point from its parent joint's kinematics (truth plant).

    From ``pin.crba(q, WORLD)`` and ``pin.nonLinearEffects(q, v)``: the joint placement
    (``oMi_p`` (3k,), ``oMi_R`` (3k, 3)), its local spatial velocity and its bias acceleration
    at q̈ = 0 *with gravity* (``v6``, ``a6`` (6k,): Pinocchio's ``data.v``, ``data.a_gf``,
    linear then angular, joint axes; gravity g (3,) [m/s²] is taken back out:
    :math:`a = a_{gf} + R_i^\top g` for the linear part), and the world joint Jacobians
    ``Jw`` (6, n, Pinocchio's WORLD convention: the linear rows are the velocity of the body
    point at the world origin). With the point at :math:`r` in the joint's frame,
    :math:`p = p_i + R_i r`:

    .. math::

        J_p = (J_v - [p]_\times J_\omega)\,\mathrm{diag}(\text{support}), \qquad
        a_0 = R_i\,(a + \alpha\times r + \omega\times(v + \omega\times r)).

    Writes ``cw.p``, ``cw.Jp``, ``cw.pdot`` and ``cw.acc``.
    """
    b3 = 3 * c
    b6 = 6 * c
    rl0, rl1, rl2 = local_point[0], local_point[1], local_point[2]
    for i in range(3):
        cw.p[i] = (
            oMi_p[b3 + i] + oMi_R[b3 + i, 0] * rl0 + oMi_R[b3 + i, 1] * rl1 + oMi_R[b3 + i, 2] * rl2
        )
    p0, p1, p2 = cw.p[0], cw.p[1], cw.p[2]
    n = Jw.shape[1]
    for j in range(n):
        if support[j] == 0:
            cw.Jp[0, j] = 0.0
            cw.Jp[1, j] = 0.0
            cw.Jp[2, j] = 0.0
            continue
        x0, x1, x2 = _cross(p0, p1, p2, Jw[3, j], Jw[4, j], Jw[5, j])
        cw.Jp[0, j] = Jw[0, j] - x0
        cw.Jp[1, j] = Jw[1, j] - x1
        cw.Jp[2, j] = Jw[2, j] - x2
    for i in range(3):
        acc = 0.0
        for j in range(n):
            acc += cw.Jp[i, j] * v[j]
        cw.pdot[i] = acc
    vw0, vw1, vw2 = v6[b6 + 3], v6[b6 + 4], v6[b6 + 5]
    x0, x1, x2 = _cross(vw0, vw1, vw2, rl0, rl1, rl2)
    u0, u1, u2 = v6[b6] + x0, v6[b6 + 1] + x1, v6[b6 + 2] + x2  # local velocity of the point
    y0, y1, y2 = _cross(a6[b6 + 3], a6[b6 + 4], a6[b6 + 5], rl0, rl1, rl2)
    z0, z1, z2 = _cross(vw0, vw1, vw2, u0, u1, u2)
    # a = a_gf + R_iᵀ g: the bias acceleration without gravity, joint axes
    g0 = oMi_R[b3, 0] * g[0] + oMi_R[b3 + 1, 0] * g[1] + oMi_R[b3 + 2, 0] * g[2]
    g1 = oMi_R[b3, 1] * g[0] + oMi_R[b3 + 1, 1] * g[1] + oMi_R[b3 + 2, 1] * g[2]
    g2 = oMi_R[b3, 2] * g[0] + oMi_R[b3 + 1, 2] * g[1] + oMi_R[b3 + 2, 2] * g[2]
    l0 = a6[b6] + g0 + y0 + z0
    l1 = a6[b6 + 1] + g1 + y1 + z1
    l2 = a6[b6 + 2] + g2 + y2 + z2
    for i in range(3):
        cw.acc[i] = oMi_R[b3 + i, 0] * l0 + oMi_R[b3 + i, 1] * l1 + oMi_R[b3 + i, 2] * l2


@njit(cache=True, inline="always", error_model="numpy")
def frame_rotation(mode, c, v, H4, J6, dJ6, A6, V6, cw):
    """The rotation of constraint c's frame from its LOCAL_WORLD_ALIGNED kinematics (inputs as
    :func:`frame_point`), for rows that depend on it.

    Writes ``cw.R`` and, by mode: ``cw.Jw`` = J_ω (MODE_JACOBIAN, MODE_TERMS), ``cw.omega`` =
    J_ω v and ``cw.dJw`` = J̇_ω (MODE_TERMS), ``cw.omega`` and ``cw.alpha`` (the angular
    velocity and acceleration at q̈ = 0, MODE_DRIFT); ω and α are zero otherwise.
    """
    b4 = 4 * c
    for i in range(3):
        for j in range(3):
            cw.R[i, j] = H4[b4 + i, j]
        cw.omega[i] = 0.0
        cw.alpha[i] = 0.0
    if mode == MODE_PHI:
        return
    b6 = 6 * c
    if mode == MODE_DRIFT:
        for i in range(3):
            cw.omega[i] = V6[b6 + 3 + i]
            cw.alpha[i] = A6[b6 + 3 + i]
        return
    n = cw.Jw.shape[1]
    for i in range(3):
        for j in range(n):
            cw.Jw[i, j] = J6[b6 + 3 + i, j]
    if mode == MODE_JACOBIAN:
        return
    for i in range(3):
        acc = 0.0
        for j in range(n):
            acc += J6[b6 + 3 + i, j] * v[j]
            cw.dJw[i, j] = dJ6[b6 + 3 + i, j]
        cw.omega[i] = acc


@njit(cache=True, inline="always", error_model="numpy")
def joint_rotation(c, oMi_R, v6, a6, Jw, support, local_rotation, cw):
    r"""The rotation of constraint c's frame from its parent joint's kinematics (truth plant;
    inputs as :func:`joint_point`): :math:`R = R_i R_{if}`, ω = R_i ω_i, α = R_i α_i (the
    angular parts of ``v6``, ``a6``: gravity does not enter them) and
    J_ω = (angular rows of ``Jw``) diag(support). Writes ``cw.R``, ``cw.omega``, ``cw.alpha``,
    ``cw.Jw``.
    """
    b3 = 3 * c
    b6 = 6 * c
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for m in range(3):
                acc += oMi_R[b3 + i, m] * local_rotation[3 * m + j]
            cw.R[i, j] = acc
        w = 0.0
        a = 0.0
        for m in range(3):
            w += oMi_R[b3 + i, m] * v6[b6 + 3 + m]
            a += oMi_R[b3 + i, m] * a6[b6 + 3 + m]
        cw.omega[i] = w
        cw.alpha[i] = a
    n = Jw.shape[1]
    for j in range(n):
        on = support[j] != 0
        for i in range(3):
            cw.Jw[i, j] = Jw[3 + i, j] if on else 0.0


@njit(cache=True, inline="always", error_model="numpy")
def tool_vectors(c, cm, cw):
    """s_i = R c_i (2, 3) of constraint c's tool axis, world axes, into ``cw.tool``."""
    for r in range(2):
        b = 3 * r
        for i in range(3):
            cw.tool[r, i] = (
                cw.R[i, 0] * cm.axis_vectors[c, b]
                + cw.R[i, 1] * cm.axis_vectors[c, b + 1]
                + cw.R[i, 2] * cm.axis_vectors[c, b + 2]
            )


@njit(cache=True, inline="always", error_model="numpy")
def axis_rows(cw):
    """The two rows of a tool axis (rows 1 and 2 of cw.h, N, W, H, Hw; see the module text).

    Reads the surface row's unit normal n = ``cw.N[0]`` and ṅ = ∇²h ṗ = ``cw.H[0]``, the
    Hessian ``cw.hess``, the third derivatives ``cw.third`` (∇³h[ṗ, s_i]), ``cw.tool`` (s_i)
    and ``cw.omega``: Φ_i = −n·s_i, N_i = −∇²h s_i, W_i = n × s_i,
    H_i = −(∇³h[ṗ, s_i] + ∇²h (ω × s_i)), Hw_i = ṅ × s_i + n × (ω × s_i). Row 0 gets
    W = Hw = 0.
    """
    n0, n1, n2 = cw.N[0, 0], cw.N[0, 1], cw.N[0, 2]
    m0, m1, m2 = cw.H[0, 0], cw.H[0, 1], cw.H[0, 2]
    w0, w1, w2 = cw.omega[0], cw.omega[1], cw.omega[2]
    for i in range(3):
        cw.W[0, i] = 0.0
        cw.Hw[0, i] = 0.0
    hs = cw.hess
    for r in range(2):
        row = 1 + r
        s0, s1, s2 = cw.tool[r, 0], cw.tool[r, 1], cw.tool[r, 2]
        cw.h[row] = -(n0 * s0 + n1 * s1 + n2 * s2)
        x0, x1, x2 = _cross(n0, n1, n2, s0, s1, s2)
        cw.W[row, 0], cw.W[row, 1], cw.W[row, 2] = x0, x1, x2
        o0, o1, o2 = _cross(w0, w1, w2, s0, s1, s2)  # ṡ = ω × s
        for i in range(3):
            cw.N[row, i] = -(hs[i, 0] * s0 + hs[i, 1] * s1 + hs[i, 2] * s2)
            cw.H[row, i] = -(cw.third[r, i] + hs[i, 0] * o0 + hs[i, 1] * o1 + hs[i, 2] * o2)
        y0, y1, y2 = _cross(m0, m1, m2, s0, s1, s2)
        z0, z1, z2 = _cross(n0, n1, n2, o0, o1, o2)
        cw.Hw[row, 0], cw.Hw[row, 1], cw.Hw[row, 2] = y0 + z0, y1 + z1, y2 + z2


@njit(cache=True, inline="always", error_model="numpy")
def write_rows(mode, c, v, cm, cw):
    """Constraint c's rows of Φ, J, J̇, γ and the normals from the row terms in cw.

    J = N J_p (+ W J_ω); J̇ = N J̇_p + H J_p (+ W J̇_ω + Hw J_ω) (MODE_TERMS, with γ = J̇ v);
    γ = N a0 + H ṗ (+ W α + Hw ω) (MODE_DRIFT, MODE_DYNAMICS); the terms in brackets for rows
    that depend on the frame's rotation. MODE_DRIFT writes only γ.
    """
    r0 = cm.start[c]
    k = cm.rows[c]
    n = cw.J.shape[1]
    turn = cm.rotating[c] != ROWS_POINT
    for i in range(3):
        cw.points[c, i] = cw.p[i]
    for r in range(k):
        row = r0 + r
        if mode in (MODE_DRIFT, MODE_DYNAMICS):
            g = 0.0
            for i in range(3):
                g += cw.N[r, i] * cw.acc[i] + cw.H[r, i] * cw.pdot[i]
            if turn:
                for i in range(3):
                    g += cw.W[r, i] * cw.alpha[i] + cw.Hw[r, i] * cw.omega[i]
            cw.gamma[row] = g
            if mode == MODE_DRIFT:
                continue
        cw.phi[row] = cw.h[r]
        for i in range(3):
            cw.normals[row, i] = cw.N[r, i]
        if mode == MODE_PHI:
            continue
        for j in range(n):
            d = cw.N[r, 0] * cw.Jp[0, j] + cw.N[r, 1] * cw.Jp[1, j] + cw.N[r, 2] * cw.Jp[2, j]
            if turn:
                d += cw.W[r, 0] * cw.Jw[0, j] + cw.W[r, 1] * cw.Jw[1, j] + cw.W[r, 2] * cw.Jw[2, j]
            cw.J[row, j] = d
        if mode != MODE_TERMS:
            continue
        g = 0.0
        for j in range(n):
            d = 0.0
            for i in range(3):
                d += cw.N[r, i] * cw.dJp[i, j] + cw.H[r, i] * cw.Jp[i, j]
            if turn:
                for i in range(3):
                    d += cw.W[r, i] * cw.dJw[i, j] + cw.Hw[r, i] * cw.Jw[i, j]
            cw.Jdot[row, j] = d
            g += d * v[j]
        cw.gamma[row] = g


# --------------------------------------------------------------------------- Python API
@dataclass(frozen=True)
class FrameConstraint:
    """One surface holding one point of one frame (and, optionally, one of its axes).

    Attributes:
        frame: Name of the constrained frame.
        surface: The surface (:func:`Plane`, :func:`Sphere` ... or any registered kind).
        offset: The constrained point in the frame's own axes [m] (the tool point); the
            frame's origin by default.
        axis: A tool axis in the frame's own axes (stored normalised), held along the
            surface's inward normal −∇h at the tool point by two more rows (dimensionless,
            λ in N m; conventions §2); only on a one-row kind whose rows depend on the point
            alone (plane, sphere, cylinder, a registered one-row kind). None: no axis rows.

    Raises:
        InvalidConstraint: A surface that is not a :class:`Surface`, an offset or axis that is
            not 3 finite numbers, a zero axis, an axis on a surface with no single normal, or an
            offset on a kind of the frame's rotation (``orientation``).
    """

    frame: str
    surface: Surface
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.surface, Surface):
            raise InvalidConstraint(
                f"constraint on {self.frame!r}: surface must be a Surface (Plane, Sphere ... "
                f"or make_surface(kind, ...)), got {type(self.surface).__name__}"
            )
        object.__setattr__(self, "offset", _three(self.frame, "offset", self.offset, "[m]"))
        if self.surface.rotation and any(self.offset):
            raise InvalidConstraint(
                f"constraint on {self.frame!r}: {self.surface.kind!r} holds the frame's rotation, "
                "which no tool point changes; drop the offset"
            )
        if self.axis is None:
            return
        a = np.asarray(_three(self.frame, "axis", self.axis, "(a direction in the frame's axes)"))
        norm = float(np.linalg.norm(a))
        if not norm > 1e-12:
            raise InvalidConstraint(
                f"constraint on {self.frame!r}: the tool axis is the zero vector; give a "
                "direction in the frame's axes, e.g. [0, 0, 1]"
            )
        object.__setattr__(self, "axis", tuple(float(x) for x in a / norm))
        problem = axis_refusal(self.surface)
        if problem:
            raise InvalidConstraint(f"constraint on {self.frame!r}: {problem}")

    @property
    def rows(self) -> int:
        """Number of rows of Φ this constraint contributes."""
        return self.surface.rows + (2 if self.axis is not None else 0)

    @property
    def rotating(self) -> int:
        """What its rows depend on: ROWS_POINT, ROWS_AXIS or ROWS_FRAME."""
        if self.surface.rotation:
            return ROWS_FRAME
        return ROWS_AXIS if self.axis is not None else ROWS_POINT

    @property
    def label(self) -> str:
        """``"frame: kind"`` (with the offset and the axis when there are)."""
        extra = []
        if any(self.offset):
            extra.append(f"offset {_short(self.offset)} m")
        if self.axis is not None:
            extra.append(f"axis {_short(self.axis)}")
        more = f" ({', '.join(extra)})" if extra else ""
        return f"{self.frame}: {self.surface.kind}{more}"

    @property
    def row_roles(self) -> list[str]:
        """Each row's role: ``"surface"`` (a distance [m], λ a force [N]), ``"axis"`` (a tool
        axis row, λ a torque [N m]) or ``"orientation"`` (a rotation kind's, λ in N m)."""
        if self.surface.rotation:
            return ["orientation"] * self.surface.rows
        return ["surface"] * self.surface.rows + ["axis"] * (self.rows - self.surface.rows)


def axis_refusal(surface: Surface) -> str:
    """Why a tool axis cannot be held on ``surface`` ("" when it can)."""
    if surface.rotation:
        return (
            f"a tool axis needs a surface with a normal; {surface.kind!r} holds the frame's "
            "rotation itself (its own axis and direction)"
        )
    if surface.rows != 1:
        return (
            f"a tool axis needs a surface with one normal (plane, sphere, cylinder or a "
            f"registered one-row kind); {surface.kind!r} has {surface.rows} rows and no single "
            "normal"
        )
    return ""


def _three(frame: str, what: str, value: Any, unit: str) -> tuple[float, float, float]:
    try:
        x = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        x = np.zeros(0)
    if x.shape != (3,) or not np.all(np.isfinite(x)):
        shown = str(value)[:80]
        raise InvalidConstraint(
            f"constraint on {frame!r}: {what} must be 3 finite numbers {unit}, got {shown}"
        )
    return (float(x[0]), float(x[1]), float(x[2]))


def _short(x: Sequence[float]) -> str:
    return "[" + ", ".join(f"{float(v):.4g}" for v in x) + "]"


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
    """Everything the reduction needs of the constraint at one state (copies).

    Attributes:
        phi: Φ(q) (m,) [m].
        J: ∂Φ/∂q (m, nv).
        Jdot: dJ/dt along v (m, nv) [1/s].
        gamma: J̇ v (m,) [m/s²].
        positions: The constrained points, one row each (k, 3) [m].
        normals: Unit row gradients ∇hᵀ (m, 3): the world direction of each row's force.
    """

    phi: np.ndarray
    J: np.ndarray
    Jdot: np.ndarray
    gamma: np.ndarray
    positions: np.ndarray
    normals: np.ndarray


class FrameInputs:
    """Gathers the frame kinematics the compiled row functions read, from a Pinocchio Data.

    For one constraint the arrays Pinocchio returns are passed as they are; for several they
    are stacked into preallocated buffers (4k × 4, 6k × n, 6k).
    """

    def __init__(self, model: pin.Model, frame_ids: Sequence[int]) -> None:
        self.model = model
        self.frame_ids = tuple(int(f) for f in frame_ids)
        k, n = len(self.frame_ids), model.nv
        self.single = k == 1
        self.H4 = np.zeros((4 * k, 4))
        self.J6 = np.zeros((6 * k, n))
        self.dJ6 = np.zeros((6 * k, n))
        self.A6 = np.zeros(6 * k)
        self.V6 = np.zeros(6 * k)

    def placements(self, data: pin.Data) -> np.ndarray:
        """(4k, 4) frame placements (forward kinematics must be in ``data``)."""
        model = self.model
        if self.single:
            return pin.updateFramePlacement(model, data, self.frame_ids[0]).homogeneous
        H = self.H4
        for i, fid in enumerate(self.frame_ids):
            H[4 * i : 4 * i + 4] = pin.updateFramePlacement(model, data, fid).homogeneous
        return H

    def jacobians(self, data: pin.Data) -> np.ndarray:
        """(6k, n) LOCAL_WORLD_ALIGNED frame Jacobians (joint Jacobians must be in ``data``)."""
        model = self.model
        if self.single:
            return pin.getFrameJacobian(model, data, self.frame_ids[0], _LWA)
        J = self.J6
        for i, fid in enumerate(self.frame_ids):
            J[6 * i : 6 * i + 6] = pin.getFrameJacobian(model, data, fid, _LWA)
        return J

    def jacobian_rates(self, data: pin.Data) -> np.ndarray:
        """(6k, n) their time variation (``computeJointJacobiansTimeVariation`` first)."""
        model = self.model
        if self.single:
            return pin.getFrameJacobianTimeVariation(model, data, self.frame_ids[0], _LWA)
        J = self.dJ6
        for i, fid in enumerate(self.frame_ids):
            J[6 * i : 6 * i + 6] = pin.getFrameJacobianTimeVariation(model, data, fid, _LWA)
        return J

    def motions(self, data: pin.Data) -> tuple[np.ndarray, np.ndarray]:
        """(A6, V6): classical accelerations and velocities (6k,) (second-order kinematics)."""
        model = self.model
        if self.single:
            fid = self.frame_ids[0]
            return (
                pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector,
                pin.getFrameVelocity(model, data, fid, _LWA).vector,
            )
        A, V = self.A6, self.V6
        for i, fid in enumerate(self.frame_ids):
            A[6 * i : 6 * i + 6] = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector
            V[6 * i : 6 * i + 6] = pin.getFrameVelocity(model, data, fid, _LWA).vector
        return A, V


_EMPTY1 = np.zeros(0)
_EMPTY2 = np.zeros((0, 0))


class ConstraintSet:
    """The stacked constraint Φ(q) = 0 of a robot (rows in the order given).

    Owns the constant arrays of the constraint (its *model*, :attr:`model_arrays`) and, for
    its own evaluation methods, a Pinocchio ``Data`` and work arrays. Other stages (the
    reduced model, the controller, the plant) copy the constants into their own packed
    arrays with :meth:`fill_model` and evaluate the rows with their own Data.

    **Threads**: the evaluation methods share the work arrays and the Data, so each holds the
    object's lock (re-entrant) for the whole call: calls from several threads are serialized
    and give the serial results. For parallel speed use one object per thread (or process).
    It pickles as its inputs (``robot``, ``constraints``) and is rebuilt on unpickling.

    Args:
        robot: The robot whose frames are constrained.
        constraints: The frame constraints, stacked in order (a list, also of one).

    Raises:
        InvalidArgument: ``robot`` is not a :class:`~constrained_control.robot.Robot`, or
            ``constraints`` is not a list (a single :class:`FrameConstraint` included).
        FrameNotFound: A constraint names a frame the model does not have.
        InvalidConstraint: No constraint given, or a constraint that is not a
            :class:`FrameConstraint`.
    """

    def __init__(self, robot: Robot, constraints: Sequence[FrameConstraint]) -> None:
        from . import compiled

        if not isinstance(robot, Robot):
            raise InvalidArgument("robot", "a Robot (load_robot(...))", robot)
        if isinstance(constraints, FrameConstraint | str | bytes) or not isinstance(
            constraints, Sequence
        ):
            raise InvalidArgument(
                "constraints", "a list of FrameConstraint objects (one: [constraint])", constraints
            )
        if not constraints:
            raise InvalidConstraint("no constraint given; add at least one [[constraint]]")
        for c in constraints:
            if not isinstance(c, FrameConstraint):
                raise InvalidConstraint(
                    f"constraints must be FrameConstraint objects, got {type(c).__name__}"
                )
        self._lock = threading.RLock()
        self.robot = robot
        self.constraints = tuple(constraints)
        self.frame_ids = [robot.frame_id(c.frame) for c in self.constraints]
        self.k = len(self.constraints)
        self.m = sum(c.rows for c in self.constraints)
        self.n = robot.nv
        self._kernels = compiled.loop()
        packed = allocate(_constraint_set_layout, [self.k, self.m, self.n], work=True)
        self._packed = packed
        self.model_arrays: ConstraintModelArrays = packed.views[0]
        self._work: ConstraintWork = packed.views[1]
        self.fill_model(self.model_arrays)
        self._data = robot.model.createData()
        self._frames = FrameInputs(robot.model, self.frame_ids)

    def __repr__(self) -> str:
        return f"ConstraintSet({self.robot.name}: {'; '.join(self.labels)}, m = {self.m})"

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle as the inputs; unpickling builds a new set (its own Data and arrays)."""
        return (ConstraintSet, (self.robot, list(self.constraints)))

    # ------------------------------------------------------------------ description
    @property
    def kinds(self) -> list[str]:
        """Surface kind of each constraint."""
        return [c.surface.kind for c in self.constraints]

    @property
    def labels(self) -> list[str]:
        """``"frame: kind"`` of each constraint."""
        return [c.label for c in self.constraints]

    @property
    def row_labels(self) -> list[str]:
        """A label per row, ``"frame: kind"`` (``"frame: kind[i]"`` for multi-row surfaces,
        ``"frame: kind axis[i]"`` for the two rows of a tool axis)."""
        labels = []
        for c in self.constraints:
            k = c.surface.rows
            for i in range(k):
                suffix = f"[{i}]" if k > 1 else ""
                labels.append(f"{c.frame}: {c.surface.kind}{suffix}")
            for i in range(c.rows - k):
                labels.append(f"{c.frame}: {c.surface.kind} axis[{i}]")
        return labels

    @property
    def row_roles(self) -> list[str]:
        """Each row's role (:attr:`FrameConstraint.row_roles`): ``"surface"``, ``"axis"`` or
        ``"orientation"``."""
        return [role for c in self.constraints for role in c.row_roles]

    @property
    def row_units(self) -> list[str]:
        """The unit of each row's multiplier: ``"N"`` for surface rows, ``"N m"`` for rows of
        the rotation (a tool axis, an orientation)."""
        return ["N" if role == "surface" else "N m" for role in self.row_roles]

    def broadcast_force(self, value: float) -> np.ndarray:
        """λd (m,) for one number: ``value`` [N] on every surface row, 0 N m on the rows of
        the rotation (a contact force is pressed, a tool axis or an orientation only held)."""
        return np.array([float(value) if r == "surface" else 0.0 for r in self.row_roles])

    def check_start(self, q: np.ndarray) -> None:
        """Refuse a start whose tool axis points away from its surface, or whose orientation
        is 90° or more from the one held (there the rows' other zero lies: R a = +∇h).

        Raises:
            InvalidConstraint: Naming the frame, the angle and the fix.
        """
        q, _ = check_state(self.robot, q)
        model, data = self.robot.model, self._data
        with self._lock:
            pin.framesForwardKinematics(model, data, q)
            points = self.compute_points(q)
            rotations = [data.oMf[fid].rotation.copy() for fid in self.frame_ids]
        for c, R, p in zip(self.constraints, rotations, points, strict=True):
            if c.surface.rotation:
                why = c.surface.check_start(p, R)
                if why:
                    raise InvalidConstraint(f"constraint on {c.frame!r}: {why}")
                continue
            if c.axis is None:
                continue
            n = c.surface.evaluate(p).N[0]
            cos = float((R @ np.asarray(c.axis)) @ (-n / np.linalg.norm(n)))
            if cos > 0.0:
                continue
            angle = math.degrees(math.acos(max(-1.0, min(1.0, cos))))
            raise InvalidConstraint(
                f"constraint on {c.frame!r}: at the start the tool axis {_short(c.axis)} points "
                f"away from the {c.surface.kind} ({angle:.0f} degrees from the inward normal "
                "-grad h; the axis rows hold it only within 90 degrees); start with the axis "
                "pointing into the surface ([initial]), or give the opposite axis"
            )

    @property
    def row_slices(self) -> list[slice]:
        """The rows of each constraint."""
        out, row = [], 0
        for c in self.constraints:
            out.append(slice(row, row + c.rows))
            row += c.rows
        return out

    def fill_model(self, cm: ConstraintModelArrays) -> None:
        """Write this constraint's constants into a stage's :class:`ConstraintModelArrays`."""
        model = self.robot.model
        row = 0
        for c, (con, fid) in enumerate(zip(self.constraints, self.frame_ids, strict=True)):
            frame = model.frames[fid]
            cm.kinds[c] = con.surface.surface_kind.index
            cm.rows[c] = con.rows
            cm.start[c] = row
            row += con.rows
            cm.prm[c] = con.surface.prm
            cm.offset[c] = con.offset
            # the point in its parent joint's frame: iMf · offset
            cm.local_point[c] = frame.placement.act(np.asarray(con.offset, dtype=float))
            cm.rotating[c] = con.rotating
            cm.axis_vectors[c] = 0.0
            if con.axis is not None:
                cm.axis_vectors[c] = axis_complement(np.asarray(con.axis)).reshape(-1)
            cm.local_rotation[c] = np.asarray(frame.placement.rotation).reshape(-1)
            joint = int(frame.parentJoint)
            support = set(int(j) for j in model.supports[joint])
            cm.support[c] = 0
            for j in support:
                if j == 0:
                    continue
                idx, nvj = int(model.joints[j].idx_v), int(model.joints[j].nv)
                cm.support[c, idx : idx + nvj] = 1
        cm.start[self.k] = row

    # ------------------------------------------------------------------ evaluation
    def _run(self, mode: int, v: np.ndarray, *frames: np.ndarray) -> None:
        pk = self._packed
        bad = self._kernels.constraint_rows(mode, v, *frames, pk.ci, pk.cf, pk.w)
        if bad >= 0:
            raise singular_point_error(self.constraints[bad].surface.surface_kind)

    def compute_all(self, q: np.ndarray, v: np.ndarray | None = None) -> ConstraintTerms:
        """Φ, J, J̇, γ, the points and the normals at (q, v) (copies)."""
        q, v = check_state(self.robot, q, v)
        model, data, fr = self.robot.model, self._data, self._frames
        with self._lock:
            pin.computeJointJacobiansTimeVariation(model, data, q, v)
            H4, J6, dJ6 = fr.placements(data), fr.jacobians(data), fr.jacobian_rates(data)
            self._run(MODE_TERMS, v, H4, J6, dJ6, _EMPTY1, _EMPTY1)
            w = self._work
            return ConstraintTerms(
                w.phi.copy(),
                w.J.copy(),
                w.Jdot.copy(),
                w.gamma.copy(),
                w.points.copy(),
                w.normals.copy(),
            )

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
        q, _ = check_state(self.robot, q)
        with self._lock:
            pin.forwardKinematics(self.robot.model, self._data, q)
            H4 = self._frames.placements(self._data)
            self._run(MODE_PHI, _EMPTY1, H4, _EMPTY2, _EMPTY2, _EMPTY1, _EMPTY1)
            return self._work.phi.copy()

    def compute_points(self, q: np.ndarray) -> np.ndarray:
        """The constrained points at q (k, 3) [m], world axes."""
        with self._lock:
            self.compute_phi(q)
            return self._work.points.copy()

    def compute_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return (Φ(q) (m,), J(q) (m, nv)) without the velocity terms."""
        q, _ = check_state(self.robot, q)
        model, data, fr = self.robot.model, self._data, self._frames
        with self._lock:
            pin.computeJointJacobians(model, data, q)
            H4, J6 = fr.placements(data), fr.jacobians(data)
            self._run(MODE_JACOBIAN, _EMPTY1, H4, J6, _EMPTY2, _EMPTY1, _EMPTY1)
            return self._work.phi.copy(), self._work.J.copy()

    def compute_drift(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """γ(q, v) = J̇ v (m,) [m/s²] at any velocity (forward kinematics with q̈ = 0)."""
        q, v = check_state(self.robot, q, v)
        model, data, fr = self.robot.model, self._data, self._frames
        with self._lock:
            pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
            H4 = fr.placements(data)
            A6, V6 = fr.motions(data)
            self._run(MODE_DRIFT, v, H4, _EMPTY2, _EMPTY2, A6, V6)
            return self._work.gamma.copy()


def check_state(robot: Robot, q: Any, v: Any | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Return (q, v) as float arrays of the model's sizes, refusing wrong shapes and NaN.

    Raises:
        StateError: Wrong type, wrong length or non-finite entries.
    """
    if (
        type(q) is np.ndarray
        and type(v) is np.ndarray
        and q.dtype == np.float64
        and v.dtype == np.float64
        and q.shape == (robot.nq,)
        and v.shape == (robot.nv,)
        and q.flags.c_contiguous
        and v.flags.c_contiguous
    ):
        # fast path (the control loop): right types and sizes, only finiteness to check
        if not math.isfinite(float(q @ q) + float(v @ v)):
            raise StateError("q or v has NaN or infinite entries (or absurdly large ones)")
        return q, v
    try:
        q = np.ascontiguousarray(q, dtype=float).reshape(-1)
        v = np.zeros(robot.nv) if v is None else np.ascontiguousarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise StateError(f"q and v must be arrays of numbers ({exc})") from exc
    if q.shape != (robot.nq,):
        raise StateError(f"q has {q.size} entries, the model has nq = {robot.nq}")
    if v.shape != (robot.nv,):
        raise StateError(f"v has {v.size} entries, the model has nv = {robot.nv}")
    # a NaN or inf anywhere makes the sum of squares non-finite (one cheap dot each)
    if not (math.isfinite(float(q @ q)) and math.isfinite(float(v @ v))):
        raise StateError("q or v has NaN or infinite entries (or absurdly large ones)")
    return q, v
