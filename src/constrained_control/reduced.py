r"""Reduced dynamics on the constraint manifold (McClamroch–Wang; paper §II, conventions §3).

The joint vector is split into m *force coordinates* q1 and p = n − m *position coordinates*
q2 so that J1 = ∂Φ/∂q1 (m × m) is well conditioned. On the manifold q1 = Ω(q2) (eq. 2),
found by Newton's method, and

.. math::

    \frac{\partial\Omega}{\partial q_2} = -J_1^{-1}J_2, \qquad
    T_2 = \begin{bmatrix}\partial\Omega/\partial q_2\\ I\end{bmatrix}, \qquad
    \dot T_2 = \begin{bmatrix}-J_1^{-1}\dot J\,T_2\\ 0\end{bmatrix},

(the x2-columns of T in eq. (7)), so that q̇ = T2 ẋ2 and q̈ = T2 ẍ2 + Ṫ2 ẋ2. The reduced
motion equation (10) and the force equation (9) are

.. math::

    M_2^* = T_2^\top M T_2,\quad C_2^* = T_2^\top (M\dot T_2 + C T_2),\quad
    G_2^* = T_2^\top G,\quad u_2^* = T_2^\top\tau,

    (M\ddot q + C\dot q + G)_{q_1} = \tau_{q_1} + J_1^\top\lambda ,

with M1* = (M T2)[q1 rows], C1* = (M Ṫ2 + C T2)[q1 rows], G1* = G[q1 rows]. Rows and
columns keep Pinocchio's joint order: T2 is (nv, n − m) with its q1 rows equal to ∂Ω/∂q2 and
its q2 rows the identity.

The compiled functions below are the only implementation of these formulas: the readable
:class:`ReducedDynamics` and the fused control loop both call them.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin
import scipy.linalg
from numba import njit

from .compiled import bind
from .constraint import (
    ConstraintSet,
    ConstraintTerms,
    FrameInputs,
    check_state,
    constraint_model,
    constraint_work,
)
from .errors import (
    InfeasibleConstraint,
    InvalidArgument,
    InvalidPartition,
    KernelStatus,
    RankDeficientConstraint,
    SingularPartition,
    StateError,
    TooManyConstraints,
    echo,
)
from .layout import allocate, take, take2
from .linalg import cholesky, solve_lower, solve_lower_transposed
from .robot import Robot
from .surfaces import singular_point_error

#: A fixed partition whose conditioning exceeds this is refused as singular.
SINGULAR_CONDITION = 1e8
#: An automatic partition is re-chosen when its conditioning exceeds this.
REPARTITION_CONDITION = 10.0
#: ‖Φ(q)‖∞ [m] above which :meth:`ReducedDynamics.compute` and ``forward`` refuse q as off
#: the manifold: 10⁴ times Newton's tolerance (1e-13 m), 10 times the truth plant's projection
#: tolerance (1e-10 m), a micrometre's thousandth.
MANIFOLD_TOLERANCE = 1e-9


# ------------------------------------------------------------------------------ layouts
class PartitionArrays(NamedTuple):
    """The partition as index arrays: ``f_idx`` (m,) of q1, ``p_idx`` (p,) of q2."""

    f_idx: np.ndarray
    p_idx: np.ndarray


class ReducedWork(NamedTuple):
    """The reduced terms at one state (shapes with n joints, m rows, p = n − m).

    Attributes:
        q, v: (n,) the state.
        M, C: (n, n) mass and Christoffel Coriolis matrices; G: (n,) gravity.
        J1, J1inv: (m, m) the force-coordinate block of J and its inverse.
        T2, dT2: (n, p) the tangent basis and its time derivative.
        JdT2: (m, p) J̇ T2 (scratch). MT2, CT: (n, p) M T2 and M Ṫ2 + C T2.
        M2, C2: (p, p) and G2 (p,): the reduced model (10).
        M1, C1: (m, p) and G1 (m,): the force equation (9).
        qdd: (n,), lam: (m,), xdd2: (p,): the results of :func:`reduced_forward`.
        rhs, step: (p,), (m,) scratch; L: (p, p) Cholesky factor (scratch).
        cond: (1,) the partition conditioning ‖J‖_F ‖J1⁻¹‖_F.
        Wm: (m, m) scratch of the inversions.
    """

    q: np.ndarray
    v: np.ndarray
    M: np.ndarray
    C: np.ndarray
    G: np.ndarray
    J1: np.ndarray
    J1inv: np.ndarray
    T2: np.ndarray
    dT2: np.ndarray
    JdT2: np.ndarray
    MT2: np.ndarray
    CT: np.ndarray
    M2: np.ndarray
    C2: np.ndarray
    G2: np.ndarray
    M1: np.ndarray
    C1: np.ndarray
    G1: np.ndarray
    qdd: np.ndarray
    lam: np.ndarray
    xdd2: np.ndarray
    rhs: np.ndarray
    step: np.ndarray
    L: np.ndarray
    cond: np.ndarray
    Wm: np.ndarray


@njit(cache=True, inline="always", error_model="numpy")
def partition_model(ci, oi, m, p):
    """Views of the partition's index arrays in ci from offset oi; returns (arrays, oi)."""
    f_idx = ci[oi : oi + m]
    oi += m
    p_idx = ci[oi : oi + p]
    oi += p
    return PartitionArrays(f_idx, p_idx), oi


@njit(cache=True, inline="always", error_model="numpy")
def reduced_work(w, ow, n, m, p):
    """Views of the reduced terms in w from offset ow; returns (ReducedWork, ow)."""
    q, ow = take(w, ow, n)
    v, ow = take(w, ow, n)
    M, ow = take2(w, ow, n, n)
    C, ow = take2(w, ow, n, n)
    G, ow = take(w, ow, n)
    J1, ow = take2(w, ow, m, m)
    J1inv, ow = take2(w, ow, m, m)
    T2, ow = take2(w, ow, n, p)
    dT2, ow = take2(w, ow, n, p)
    JdT2, ow = take2(w, ow, m, p)
    MT2, ow = take2(w, ow, n, p)
    CT, ow = take2(w, ow, n, p)
    M2, ow = take2(w, ow, p, p)
    C2, ow = take2(w, ow, p, p)
    G2, ow = take(w, ow, p)
    M1, ow = take2(w, ow, m, p)
    C1, ow = take2(w, ow, m, p)
    G1, ow = take(w, ow, m)
    qdd, ow = take(w, ow, n)
    lam, ow = take(w, ow, m)
    xdd2, ow = take(w, ow, p)
    rhs, ow = take(w, ow, p)
    step, ow = take(w, ow, m)
    L, ow = take2(w, ow, p, p)
    cond, ow = take(w, ow, 1)
    Wm, ow = take2(w, ow, m, m)
    rw = ReducedWork(
        q,
        v,
        M,
        C,
        G,
        J1,
        J1inv,
        T2,
        dT2,
        JdT2,
        MT2,
        CT,
        M2,
        C2,
        G2,
        M1,
        C1,
        G1,
        qdd,
        lam,
        xdd2,
        rhs,
        step,
        L,
        cond,
        Wm,
    )
    return rw, ow


@njit(cache=True, inline="always", error_model="numpy")
def reduced_layout(ci, cf, w):
    """The layout of a :class:`ReducedDynamics` (header k, m, n, p)."""
    k, m, n, p = ci[0], ci[1], ci[2], ci[3]
    cm, oi, of = constraint_model(ci, cf, 4, 0, k, m, n)
    part, oi = partition_model(ci, oi, m, p)
    cw, ow = constraint_work(w, 0, k, m, n)
    rw, ow = reduced_work(w, ow, n, m, p)
    return (cm, part, cw, rw), oi, of, ow


# ------------------------------------------------------------------- compiled formulas
@njit(cache=True, inline="always", error_model="numpy")
def invert_small(A, out, W):
    """out = A⁻¹ for a small square A (closed forms for sizes 1–3, Gauss–Jordan with
    partial pivoting beyond, in the scratch W of A's shape). Returns False when A is exactly
    singular.

    ``np.linalg`` costs ~10–25 µs a call on tiny matrices, more than Pinocchio's whole
    dynamics (conventions §8); these cost well under a microsecond compiled.
    """
    n = A.shape[0]
    if n == 1:
        if A[0, 0] == 0.0:
            return False
        out[0, 0] = 1.0 / A[0, 0]
        return True
    if n == 2:
        a, b, c, d = A[0, 0], A[0, 1], A[1, 0], A[1, 1]
        det = a * d - b * c
        if det == 0.0:
            return False
        out[0, 0], out[0, 1], out[1, 0], out[1, 1] = d / det, -b / det, -c / det, a / det
        return True
    if n == 3:
        c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
        c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
        c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
        det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
        if det == 0.0:
            return False
        out[0, 0] = c00 / det
        out[1, 0] = c01 / det
        out[2, 0] = c02 / det
        out[0, 1] = (A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]) / det
        out[1, 1] = (A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]) / det
        out[2, 1] = (A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]) / det
        out[0, 2] = (A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]) / det
        out[1, 2] = (A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]) / det
        out[2, 2] = (A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]) / det
        return True
    for i in range(n):
        for j in range(n):
            W[i, j] = A[i, j]
            out[i, j] = 1.0 if i == j else 0.0
    for col in range(n):
        piv = col
        best = abs(W[col, col])
        for r in range(col + 1, n):
            if abs(W[r, col]) > best:
                best = abs(W[r, col])
                piv = r
        if best == 0.0:
            return False
        if piv != col:
            for j in range(n):
                W[col, j], W[piv, j] = W[piv, j], W[col, j]
                out[col, j], out[piv, j] = out[piv, j], out[col, j]
        d = W[col, col]
        for j in range(n):
            W[col, j] /= d
            out[col, j] /= d
        for r in range(n):
            if r != col:
                f = W[r, col]
                if f != 0.0:
                    for j in range(n):
                        W[r, j] -= f * W[col, j]
                        out[r, j] -= f * out[col, j]
    return True


@njit(cache=True, inline="always", error_model="numpy")
def partition_inverse(J, f_idx, J1, J1inv, W):
    r"""J1 = J[:, q1] and its inverse; returns the conditioning ‖J‖_F ‖J1⁻¹‖_F (inf when J1
    is singular).

    ‖J‖_F ‖J1⁻¹‖_F bounds cond₂(J1) from above and also sees J2, so that a scalar J1 (m = 1),
    whose own cond is always 1, still reads large when q1 has little authority over Φ
    (it bounds ‖∂Ω/∂q2‖ = ‖J1⁻¹ J2‖ ≤ ‖J1⁻¹‖ ‖J‖).
    """
    m = J1.shape[0]
    for i in range(m):
        for j in range(m):
            J1[i, j] = J[i, f_idx[j]]
    if not invert_small(J1, J1inv, W):
        return math.inf
    sj = 0.0
    for i in range(J.shape[0]):
        for j in range(J.shape[1]):
            sj += J[i, j] * J[i, j]
    si = 0.0
    for i in range(m):
        for j in range(m):
            si += J1inv[i, j] * J1inv[i, j]
    return math.sqrt(sj * si)


@njit(cache=True, inline="always", error_model="numpy")
def tangent_basis(J, J1inv, f_idx, p_idx, T2):
    """T2 = [∂Ω/∂q2; I] in joint order, ∂Ω/∂q2 = −J1⁻¹ J2 (eq. 7)."""
    m, p = f_idx.shape[0], p_idx.shape[0]
    T2[:, :] = 0.0
    for j in range(p):
        T2[p_idx[j], j] = 1.0
    for i in range(m):
        for j in range(p):
            acc = 0.0
            for r in range(m):
                acc += J1inv[i, r] * J[r, p_idx[j]]
            T2[f_idx[i], j] = -acc


@njit(cache=True, inline="always", error_model="numpy")
def tangent_basis_rate(Jdot, J1inv, T2, f_idx, JdT2, dT2):
    """Ṫ2 = [−J1⁻¹ J̇ T2; 0] (from d/dt (J T2) = 0)."""
    m, n, p = Jdot.shape[0], Jdot.shape[1], T2.shape[1]
    for i in range(m):
        for j in range(p):
            acc = 0.0
            for r in range(n):
                acc += Jdot[i, r] * T2[r, j]
            JdT2[i, j] = acc
    dT2[:, :] = 0.0
    for i in range(m):
        for j in range(p):
            acc = 0.0
            for r in range(m):
                acc += J1inv[i, r] * JdT2[r, j]
            dT2[f_idx[i], j] = -acc


@njit(cache=True, inline="always", error_model="numpy")
def reduce_dynamics(M, C, G, T2, dT2, f_idx, rw):
    """M2* = T2ᵀ M T2, C2* = T2ᵀ (M Ṫ2 + C T2), G2* = T2ᵀ G (eq. 10) and the q1 rows
    M1* = (M T2)[q1], C1* = (M Ṫ2 + C T2)[q1], G1* = G[q1] (eq. 9), into ``rw``."""
    n, p = T2.shape[0], T2.shape[1]
    m = f_idx.shape[0]
    for i in range(n):
        for j in range(p):
            a = 0.0
            b = 0.0
            for r in range(n):
                a += M[i, r] * T2[r, j]
                b += M[i, r] * dT2[r, j] + C[i, r] * T2[r, j]
            rw.MT2[i, j] = a
            rw.CT[i, j] = b
    for i in range(p):
        g = 0.0
        for r in range(n):
            g += T2[r, i] * G[r]
        rw.G2[i] = g
        for j in range(p):
            a = 0.0
            b = 0.0
            for r in range(n):
                a += T2[r, i] * rw.MT2[r, j]
                b += T2[r, i] * rw.CT[r, j]
            rw.M2[i, j] = a
            rw.C2[i, j] = b
    for i in range(m):
        rw.G1[i] = G[f_idx[i]]
        for j in range(p):
            rw.M1[i, j] = rw.MT2[f_idx[i], j]
            rw.C1[i, j] = rw.CT[f_idx[i], j]


@njit(cache=True, inline="always", error_model="numpy")
def cholesky_solve(A, b, L, x):
    """x = A⁻¹ b for a small symmetric positive definite A (its lower triangle is read);
    L receives the Cholesky factor. Returns False when A is not positive definite."""
    if not cholesky(A, L, False):
        return False
    solve_lower(L, b, x)
    solve_lower_transposed(L, x, x)
    return True


@njit(cache=True)
def force_equation(rw, f_idx, qdd, tau, lam):
    r"""The multipliers from the force equation (9): λ = J1⁻ᵀ (M q̈ + C q̇ + G − τ)[q1]."""
    m, n = f_idx.shape[0], qdd.shape[0]
    for i in range(m):
        acc = 0.0
        for j in range(m):
            fj = f_idx[j]
            res = rw.G[fj] - tau[fj]
            for r in range(n):
                res += rw.M[fj, r] * qdd[r] + rw.C[fj, r] * rw.v[r]
            acc += rw.J1inv[j, i] * res
        lam[i] = acc


@njit(cache=True, inline="always", error_model="numpy")
def forward_from_terms(rw, part, tau):
    r"""Constrained forward dynamics through the reduced model into rw.qdd, rw.lam:

    M2* ẍ2 = T2ᵀ τ − C2* ẋ2 − G2* (10), q̈ = T2 ẍ2 + Ṫ2 ẋ2, then λ from (9).
    Returns False when M2* is not positive definite.
    """
    n, p = rw.T2.shape[0], rw.T2.shape[1]
    for i in range(p):
        acc = -rw.G2[i]
        for r in range(n):
            acc += rw.T2[r, i] * tau[r]
        for j in range(p):
            acc -= rw.C2[i, j] * rw.v[part.p_idx[j]]
        rw.rhs[i] = acc
    if not cholesky_solve(rw.M2, rw.rhs, rw.L, rw.xdd2):
        return False
    for i in range(n):
        acc = 0.0
        for j in range(p):
            acc += rw.T2[i, j] * rw.xdd2[j] + rw.dT2[i, j] * rw.v[part.p_idx[j]]
        rw.qdd[i] = acc
    force_equation(rw, part.f_idx, rw.qdd, tau, rw.lam)
    return True


# ------------------------------------------------------------------------- partitions
@dataclass(frozen=True)
class Partition:
    """Split of the joints into force coordinates q1 and position coordinates q2.

    Attributes:
        force: Velocity indices of q1 (m,), in the order of the force coordinates.
        position: Velocity indices of q2 (n − m,), increasing.
        names: Joint names of all velocity indices (nv,).
        fixed: True when the user chose it (never re-partitioned automatically).
    """

    force: tuple[int, ...]
    position: tuple[int, ...]
    names: tuple[str, ...]
    fixed: bool = False
    f_idx: np.ndarray = field(init=False, repr=False, compare=False)
    p_idx: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "f_idx", np.array(self.force, dtype=np.intp))
        object.__setattr__(self, "p_idx", np.array(self.position, dtype=np.intp))

    @property
    def force_names(self) -> list[str]:
        """Joint names of the force coordinates q1."""
        return [self.names[i] for i in self.force]

    @property
    def position_names(self) -> list[str]:
        """Joint names of the position coordinates q2."""
        return [self.names[i] for i in self.position]

    @classmethod
    def from_force_indices(
        cls, force: Sequence[int], names: Sequence[str], fixed: bool = False
    ) -> Partition:
        """Build the partition whose force coordinates are the velocity indices ``force``."""
        f = tuple(int(i) for i in force)
        pos = tuple(i for i in range(len(names)) if i not in f)
        return cls(f, pos, tuple(names), fixed)


def choose_partition(J: np.ndarray, names: Sequence[str]) -> Partition:
    """Choose force coordinates by column-pivoted QR of J (m × nv).

    The first m pivot columns are the best-conditioned square block J1.

    Raises:
        RankDeficientConstraint: When J does not have full row rank.
    """
    m = J.shape[0]
    check_rank(J)
    _, _, piv = scipy.linalg.qr(J, pivoting=True, mode="economic")
    return Partition.from_force_indices(sorted(int(i) for i in piv[:m]), names)


def check_rank(J: np.ndarray, tol: float = 1e-9) -> None:
    """Refuse a constraint Jacobian (m × nv) without full row rank.

    Raises:
        RankDeficientConstraint: With the singular values.
    """
    m = J.shape[0]
    s = np.linalg.svd(J, compute_uv=False)
    rank = int(np.sum(s > tol * max(1.0, float(s[0]) if s.size else 1.0)))
    if rank < m:
        raise RankDeficientConstraint(
            rank,
            m,
            s.tolist(),
            f"the constraint Jacobian J has rank {rank} < {m} rows (singular values "
            f"{np.array2string(s, precision=3)}): constraints are redundant or the frame is "
            "at a kinematic singularity; remove a duplicate row or change the start",
        )


def partition_condition(J: np.ndarray, J1inv: np.ndarray) -> float:
    r"""Conditioning of a partition, ‖J‖_F ‖J1⁻¹‖_F (see :func:`partition_inverse`)."""
    return math.sqrt(float(np.vdot(J, J)) * float(np.vdot(J1inv, J1inv)))


# ------------------------------------------------------------------------------ results
class ReducedTerms:
    """Every term of the reduced model at one state (q, v) on the manifold (a frozen copy).

    Shapes use n = nv, m = constraint rows, p = n − m. Arrays are read-only views of one
    private copy of the work arrays, made when the terms were computed.

    Attributes:
        q: Configuration (n,) [rad or m].
        v: Velocity (n,) [rad/s].
        partition: The partition these terms use.
        constraint: Φ, J, J̇, γ, the points and normals at the state.
        M: Joint-space mass matrix (n, n) [kg m²].
        C: Christoffel-consistent Coriolis matrix (n, n) [kg m²/s].
        G: Generalized gravity (n,) [N m].
        J1: Force-coordinate block of J (m, m).
        J1inv: Its inverse (m, m).
        T2: Tangent basis [∂Ω/∂q2; I] in joint order (n, p).
        dT2: Its time derivative (n, p) [1/s].
        M2: Reduced mass matrix M2* (p, p) (eq. 10).
        C2: Reduced Coriolis matrix C2* (p, p) (eq. 10).
        G2: Reduced gravity G2* (p,) (eq. 10).
        M1: Force-equation inertia M1* (m, p) (eq. 9).
        C1: Force-equation Coriolis C1* (m, p) (eq. 9).
        G1: Force-equation gravity G1* (m,) (eq. 9).
        cond_J1: Partition conditioning ‖J‖_F ‖J1⁻¹‖_F (see :func:`partition_inverse`).
    """

    __slots__ = ("_buf", "_constraint", "_constraint_places", "_places", "cond_J1", "partition")
    _NAMES = frozenset(ReducedWork._fields)

    def __init__(
        self,
        buf: np.ndarray,
        places: dict[str, tuple[int, int, tuple[int, ...]]],
        partition: Partition,
        constraint: ConstraintTerms | Sequence[tuple[int, int, tuple[int, ...]]],
    ) -> None:
        buf.flags.writeable = False
        self._buf = buf
        self._places = places
        self.partition = partition
        if isinstance(constraint, ConstraintTerms):
            self._constraint: ConstraintTerms | None = constraint
            self._constraint_places: Sequence[tuple[int, int, tuple[int, ...]]] = ()
        else:  # built on first use (views of the same copy): most callers never read it
            self._constraint = None
            self._constraint_places = constraint
        offset = places["cond"][0]
        self.cond_J1 = float(buf[offset])

    @property
    def constraint(self) -> ConstraintTerms:
        """Φ, J, J̇, γ, the points and normals at the state (views of the same copy)."""
        if self._constraint is None:
            buf = self._buf
            self._constraint = ConstraintTerms(
                *(buf[o:e].reshape(shape) for o, e, shape in self._constraint_places)
            )
        return self._constraint

    def __getattr__(self, name: str) -> np.ndarray:
        places = object.__getattribute__(self, "_places")
        if name not in places:
            raise AttributeError(name)
        offset, end, shape = places[name]
        return object.__getattribute__(self, "_buf")[offset:end].reshape(shape)

    def __repr__(self) -> str:
        return (
            f"ReducedTerms(q = {np.array2string(self.q, precision=4)}, "
            f"force q1 = {self.partition.force_names}, cond_J1 = {self.cond_J1:.3g})"
        )

    @property
    def x2(self) -> np.ndarray:
        """Position coordinates x2 = q2 (p,)."""
        return self.q.take(self.partition.p_idx)

    @property
    def xdot2(self) -> np.ndarray:
        """Position-coordinate velocities ẋ2 (p,)."""
        return self.v.take(self.partition.p_idx)

    @property
    def dOmega(self) -> np.ndarray:
        """∂Ω/∂q2 = −J1⁻¹ J2 (m, p)."""
        return self.T2.take(self.partition.f_idx, axis=0)

    def compute_force(self, qdd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        r"""Multipliers λ (m,) [N] from the force equation (9) at this state.

        .. math:: \lambda = J_1^{-\top}\,(M\ddot q + C\dot q + G - \tau)_{q_1}
        """
        qdd_ = np.ascontiguousarray(qdd, dtype=float).reshape(-1)
        tau_ = np.ascontiguousarray(tau, dtype=float).reshape(-1)
        n = self.q.size
        if qdd_.shape != (n,) or tau_.shape != (n,):
            raise StateError(f"qdd and tau must have {n} entries each")
        lam = np.zeros(self.partition.f_idx.size)
        work = ReducedWork(*(getattr(self, name) for name in ReducedWork._fields))
        force_equation(work, self.partition.f_idx.astype(np.int64), qdd_, tau_, lam)
        return lam


class ForwardResult(NamedTuple):
    """Constrained forward dynamics; unpacks as ``qdd, lam``.

    Attributes:
        qdd: Joint accelerations q̈ (nv,) [rad/s²].
        lam: Lagrange multipliers λ (m,) [N]: the surface's force on the robot along each row.
    """

    qdd: np.ndarray
    lam: np.ndarray


@dataclass(frozen=True)
class RepartitionEvent:
    """A change of force coordinates made automatically along a motion.

    Attributes:
        q: Configuration where it happened (nv,).
        old: Force-coordinate names before.
        new: Force-coordinate names after.
        cond_before: Partition conditioning before.
        cond_after: Partition conditioning after.
    """

    q: np.ndarray
    old: tuple[str, ...]
    new: tuple[str, ...]
    cond_before: float
    cond_after: float


@dataclass
class NewtonReport:
    """Outcome of a Newton solve for Ω(q2).

    Attributes:
        q: The last iterate (nv,).
        residual: ‖Φ(q)‖∞ [m].
        iterations: Iterations spent.
        converged: Whether ``residual <= tol``.
    """

    q: np.ndarray
    residual: float
    iterations: int
    converged: bool


class ReducedDynamics:
    """The reduced model of a constrained robot (eqs. 2–10): owns a Pinocchio Data.

    One :meth:`compute` call runs each Pinocchio algorithm once for the state and one
    compiled function for every reduced term, and returns a frozen :class:`ReducedTerms`.

    **Threads**: the methods share the Data, the work arrays and the partition, so each
    holds the object's lock (re-entrant) for the whole call: calls from several threads are
    serialized and give the serial results (for parallel speed, one object per thread or
    process). **Pickling** stores the inputs (robot, constraint, settings) and the partition;
    unpickling builds a new object with its own Data and arrays.

    Args:
        robot: The robot.
        constraint: Its stacked constraint.
        force_coordinates: Joint names of q1 (m of them) to fix the partition; chosen by
            column-pivoted QR of J at the first state when omitted (and re-chosen when it
            becomes ill-conditioned).
        newton_tol: Tolerance on ‖Φ‖∞ [m] for Ω(q2).
        newton_max_iter: Newton iterations allowed.
        repartition_condition: Conditioning above which an automatic partition is re-chosen.

    Raises:
        TooManyConstraints: m ≥ nv.
        InvalidPartition: Wrong number of force coordinates or duplicates.
        JointNotFound: An unknown force-coordinate name.
    """

    def __init__(
        self,
        robot: Robot,
        constraint: ConstraintSet,
        force_coordinates: Sequence[str] | None = None,
        newton_tol: float = 1e-13,
        newton_max_iter: int = 50,
        repartition_condition: float = REPARTITION_CONDITION,
    ) -> None:
        from . import compiled

        if not isinstance(constraint, ConstraintSet):
            raise InvalidArgument("constraint", "a ConstraintSet", constraint)
        if constraint.robot is not robot:
            raise StateError("the constraint was built for another Robot object")
        self._lock = threading.RLock()
        self.robot = robot
        self.constraint = constraint
        self.force_coordinates = force_coordinates
        self.newton_tol = float(newton_tol)
        self.newton_max_iter = int(newton_max_iter)
        self.repartition_condition = float(repartition_condition)
        self.repartitions: list[RepartitionEvent] = []
        self.m = constraint.m
        self.n = robot.nv
        if self.m >= self.n:
            raise TooManyConstraints(self.m, self.n)
        self.p = self.n - self.m
        self._kernels = compiled.loop()
        self._packed = allocate(reduced_layout, [constraint.k, self.m, self.n, self.p], work=True)
        cm, self._part_arrays, self._cw, self._rw = self._packed.views
        constraint.fill_model(cm)
        assert self._packed.w is not None
        self._w: np.ndarray = self._packed.w
        self._places = _places(self._w, self._rw)
        self._cw_places = _places(self._w, self._cw)
        self._ct_places: tuple[tuple[int, int, tuple[int, ...]], ...] | None = None
        self._reduced_entry: tuple[Any, Any] | None = None
        self.data = robot.model.createData()
        self._frames = FrameInputs(robot.model, constraint.frame_ids)
        self._last_search = 0.0
        self._partition: Partition | None = None
        names = tuple(self.robot.joint_names_v)
        if force_coordinates is not None:
            fc = list(force_coordinates)
            if len(fc) != self.m:
                raise InvalidPartition(
                    fc,
                    self.m,
                    f"{len(fc)} force coordinates given for {self.m} constraint rows; "
                    f"name exactly {self.m} joints",
                )
            if len(set(fc)) != len(fc):
                raise InvalidPartition(fc, self.m, f"force coordinates {fc} repeat a joint")
            idx = [self.robot.joint_v_index(name) for name in fc]
            self.partition = Partition(
                tuple(idx), tuple(i for i in range(self.n) if i not in idx), names, fixed=True
            )

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle as the inputs and the partition (see the class's docstring)."""
        args = (
            self.robot,
            self.constraint,
            self.force_coordinates,
            self.newton_tol,
            self.newton_max_iter,
            self.repartition_condition,
        )
        state = {
            "partition": self._partition,
            "repartitions": list(self.repartitions),
            "last_search": self._last_search,
        }
        return (ReducedDynamics, args, state)

    def __setstate__(self, state: dict[str, Any]) -> None:
        with self._lock:
            self.partition = state["partition"]
            self.repartitions = list(state["repartitions"])
            self._last_search = float(state["last_search"])

    def __repr__(self) -> str:
        part = self._partition
        where = f"force q1 = {part.force_names}" if part is not None else "partition not chosen"
        return (
            f"ReducedDynamics({self.robot.name}: n = {self.n}, m = {self.m}, {where}; "
            f"{'; '.join(self.constraint.labels)})"
        )

    # ------------------------------------------------------------------ partition
    @property
    def partition(self) -> Partition | None:
        """The current partition (None until chosen)."""
        return self._partition

    @partition.setter
    def partition(self, part: Partition | None) -> None:
        if part is not None and not isinstance(part, Partition):
            raise InvalidArgument("partition", "a Partition or None", part)
        if part is not None and (len(part.force) != self.m or len(part.names) != self.n):
            raise InvalidPartition(
                list(part.force_names), self.m, f"a partition needs {self.m} force coordinates"
            )
        with self._lock:
            if part is not None:
                self._part_arrays.f_idx[:] = part.force
                self._part_arrays.p_idx[:] = part.position
            self._partition = part

    def ensure_partition(self, q: np.ndarray) -> Partition:
        """Return the partition, choosing it by QR of J(q) when none is set yet."""
        with self._lock:
            if self._partition is None:
                _, J = self.constraint.compute_jacobian(q)
                self.partition = choose_partition(J, self.robot.joint_names_v)
            assert self._partition is not None
            return self._partition

    def freeze_partition(self, q: np.ndarray) -> Partition:
        """Choose the partition at q if none is set, and fix it (no automatic re-partition).

        A controller tracking x2d(t) needs x2 to keep its meaning for the whole run.
        """
        with self._lock:
            part = self.ensure_partition(q)
            if not part.fixed:
                part = dataclasses.replace(part, fixed=True)
                self.partition = part
            return part

    def _check_conditioning(self, q: np.ndarray, cond: float) -> bool:
        """React to the partition conditioning of the last kernel run.

        Returns True when the partition was changed (the caller recomputes), False to keep it.

        Raises:
            SingularPartition: A singular partition that cannot be (or may not be) changed.
        """
        part = self._partition
        assert part is not None
        if cond <= self.repartition_condition and math.isfinite(cond):
            return False
        J = self._cw.J
        # Look for a better partition only when the conditioning has doubled since the
        # last look that found none (hysteresis: no QR at every step of a long stretch).
        if not part.fixed and (not math.isfinite(cond) or cond > 2.0 * self._last_search):
            new = choose_partition(J, part.names)
            if new.force != part.force:
                J1n = J.take(new.f_idx, axis=1)
                try:
                    condn = partition_condition(J, np.linalg.inv(J1n))
                except np.linalg.LinAlgError:
                    condn = math.inf
                if condn < 0.5 * cond:
                    event = RepartitionEvent(
                        q.copy(), tuple(part.force_names), tuple(new.force_names), cond, condn
                    )
                    self.repartitions.append(event)
                    warnings.warn(
                        f"re-partitioned: force coordinates {event.old} -> {event.new} "
                        f"(conditioning {cond:.3g} -> {condn:.3g})",
                        RepartitionWarning,
                        stacklevel=4,
                    )
                    self.partition = new
                    self._last_search = 0.0
                    return True
            self._last_search = cond
        if not math.isfinite(cond) or cond > SINGULAR_CONDITION:
            raise singular_partition_error(cond, part.force_names)
        return False

    # ------------------------------------------------------------------ kernels
    def _fail(self, status: int) -> None:
        if status == KernelStatus.SINGULAR_POINT:
            bad = int(self._cw.scratch[7])
            raise singular_point_error(self.constraint.constraints[bad].surface.surface_kind)
        if status == KernelStatus.SINGULAR_PARTITION:
            part = self._partition
            raise singular_partition_error(math.inf, part.force_names if part else [])
        raise StateError(f"the reduced model failed ({KernelStatus(status).name})")

    def _newton_point(self, q: np.ndarray) -> tuple[float, int]:
        """Φ, J, J1⁻¹ and the Newton step J1⁻¹Φ at q (into the work arrays); (‖Φ‖∞, status)."""
        model, data, fr = self.robot.model, self.data, self._frames
        pin.computeJointJacobians(model, data, q)
        pk = self._packed
        status = self._kernels.newton_terms(
            fr.placements(data), fr.jacobians(data), pk.ci, pk.cf, pk.w
        )
        if status == KernelStatus.SINGULAR_POINT:
            self._fail(status)
        phi = self._cw.phi
        res = float(np.max(np.abs(phi))) if np.all(np.isfinite(phi)) else math.inf
        return res, int(status)

    # ------------------------------------------------------------------ manifold
    def solve_omega(self, q: np.ndarray) -> NewtonReport:
        """Newton's method on Φ(q1, q2) = 0 for q1 with q2 held (eq. 2), warm-started at q.

        Steps are halved while they do not reduce ‖Φ‖ (a damped Newton), so a start far
        from the manifold does not run away.
        """
        with self._lock:
            q, _ = check_state(self.robot, q)
            q = q.copy()
            part = self.ensure_partition(q)
            f = part.f_idx
            res, status = self._newton_point(q)
            it = 0
            while res > self.newton_tol and it < self.newton_max_iter:
                if status != KernelStatus.OK:
                    break
                it += 1
                step = self._rw.step.copy()
                alpha = 1.0
                while True:
                    trial = q.copy()
                    trial[f] -= alpha * step
                    res_t, status_t = self._newton_point(trial)
                    if res_t < res or alpha < 1e-4:
                        break
                    alpha *= 0.5
                if not res_t < res:
                    break
                q, res, status = trial, res_t, status_t
            return NewtonReport(q, res, it, res <= self.newton_tol)

    def _least_squares(self, q: np.ndarray) -> NewtonReport:
        """Levenberg–Marquardt on all joints: the smallest joint motion onto Φ = 0."""
        q = np.array(q, dtype=float)
        phi, J = self.constraint.compute_jacobian(q)
        res = float(np.max(np.abs(phi)))
        mu = 1e-6
        it = 0
        while res > self.newton_tol and it < 200:
            it += 1
            step = J.T @ np.linalg.solve(J @ J.T + mu * np.eye(self.m), phi)
            trial = q - step
            phi_t, J_t = self.constraint.compute_jacobian(trial)
            res_t = float(np.max(np.abs(phi_t)))
            if res_t < res:
                q, phi, J, res = trial, phi_t, J_t, res_t
                mu = max(mu * 0.3, 1e-12)
            else:
                mu *= 10.0
                if mu > 1e6:
                    break
        return NewtonReport(q, res, it, res <= self.newton_tol)

    def project(self, q: np.ndarray) -> np.ndarray:
        """Put a configuration on the manifold Φ(q) = 0.

        First Newton on q1 with q2 held (q1 = Ω(q2)); if that fails (q2 admits no
        solution), the smallest motion of all joints (Levenberg–Marquardt), then Newton
        again to polish.

        Args:
            q: Configuration (nq,), near the manifold.

        Returns:
            A configuration (nq,) with ‖Φ‖∞ ≤ ``newton_tol`` (1e-13 m by default).

        Raises:
            InfeasibleConstraint: When no nearby solution is found; says the residual.
        """
        with self._lock:
            q, _ = check_state(self.robot, q)
            rep = self.solve_omega(q)
            if rep.converged:
                return rep.q
            ls = self._least_squares(q)
            if ls.residual < 1e-6:
                if self._partition is not None and not self._partition.fixed:
                    self.partition = None  # choose afresh where we landed
                polished = self.solve_omega(ls.q)
                if polished.converged:
                    return polished.q
                ls = polished
            best = min(rep.residual, ls.residual)
            raise InfeasibleConstraint(
                best,
                rep.iterations + ls.iterations,
                f"cannot reach the constraint surface: Newton stopped at |Phi| = {best:.3g} m "
                f"after {rep.iterations + ls.iterations} iterations; the surface may be out of "
                "reach: move it closer or start nearer to it ([initial] q)",
            )

    def project_velocity(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Return the velocity tangent to the manifold that keeps v's position coordinates.

        v_t = T2 v[q2], so that J v_t = 0 and ẋ2 is unchanged.
        """
        with self._lock:
            q, v = check_state(self.robot, q, v)
            self.ensure_partition(q)
            while True:
                _, status = self._newton_point(q)  # J, J1⁻¹ and T2 at q
                if not self._check_conditioning(q, float(self._rw.cond[0])):
                    break
            if status != KernelStatus.OK:
                self._fail(status)
            part = self._partition
            assert part is not None
            T2 = self._rw.T2
            out = T2 @ v.take(part.p_idx)
            return np.asarray(out)

    # ------------------------------------------------------------------ dynamics
    def compute(
        self, q: np.ndarray, v: np.ndarray | None = None, *, off_manifold: bool = False
    ) -> ReducedTerms:
        """Compute every reduced term at (q, v), calling each Pinocchio algorithm once.

        Args:
            q: Configuration on the manifold (nq,): ‖Φ(q)‖∞ ≤ :data:`MANIFOLD_TOLERANCE`.
            v: Velocity tangent to it (nv,); zero when omitted.
            off_manifold: Evaluate the terms' formulas at a q off the manifold too (they are
                then not the reduced model of any state of the constrained robot).

        Returns:
            The :class:`ReducedTerms` (a frozen copy).

        Raises:
            SingularPartition: A fixed partition that is singular at q.
            StateError: q is off the manifold (naming ‖Φ(q)‖ and the fix), unless
                ``off_manifold``.
        """
        with self._lock:
            q, v = check_state(self.robot, q, v)
            self.ensure_partition(q)
            model, data, fr = self.robot.model, self.data, self._frames
            pin.computeJointJacobiansTimeVariation(model, data, q, v)
            H4, J6, dJ6 = fr.placements(data), fr.jacobians(data), fr.jacobian_rates(data)
            M = pin.crba(model, data, q)
            C = pin.computeCoriolisMatrix(model, data, q, v)
            G = pin.computeGeneralizedGravity(model, data, q)
            pk = self._packed
            kernel = self._reduced_entry
            if kernel is None or kernel[0] is not self._kernels:
                kernel = (self._kernels, self._kernels.reduced_terms)
            while True:
                status = kernel[1](q, v, H4, J6, dJ6, M, C, G, pk.ci, pk.cf, pk.w)
                if status == KernelStatus.SINGULAR_POINT:
                    self._fail(status)
                if not self._check_conditioning(q, float(self._rw.cond[0])):
                    break
            if status != KernelStatus.OK:
                self._fail(status)
            if self._reduced_entry is None or self._reduced_entry[0] is not self._kernels:
                # compiled now: bind its entry point once (skips numba's per-call dispatch; looking
                # the overload up costs more than the call, so never per call)
                self._reduced_entry = (self._kernels, bind(self._kernels.reduced_terms))
            if not off_manifold:
                phi = self._cw.phi.tolist()  # (m,) floats: cheaper than numpy reductions this small
                res = max(map(abs, phi), default=0.0)
                if any(x != x for x in phi):
                    res = math.nan
                if not res <= MANIFOLD_TOLERANCE:
                    raise StateError(
                        f"q is off the constraint manifold: |Phi(q)| = {res:.3g} m > "
                        f"{MANIFOLD_TOLERANCE:g} m; put it on first with "
                        "ReducedDynamics.project(q) (or pass off_manifold=True to evaluate "
                        "there anyway)"
                    )
            return self._terms()

    def _terms(self) -> ReducedTerms:
        part = self._partition
        assert part is not None
        places = self._ct_places
        if places is None:
            cw = self._cw_places
            places = self._ct_places = tuple(cw[n] for n in _CONSTRAINT_TERMS)
        return ReducedTerms(self._w.copy(), self._places, part, places)

    def forward(
        self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, *, off_manifold: bool = False
    ) -> ForwardResult:
        r"""Constrained forward dynamics through the reduced model (eqs. 9–10).

        .. math::

            M_2^*\ddot x_2 = T_2^\top\tau - C_2^*\dot x_2 - G_2^*,\qquad
            \ddot q = T_2\ddot x_2 + \dot T_2\dot x_2,

        then λ from the force equation (9).

        Args:
            q: Configuration on the manifold (nq,): ‖Φ(q)‖∞ ≤ :data:`MANIFOLD_TOLERANCE`.
            v: Velocity tangent to it (nv,) [rad/s].
            tau: Joint torques (nv,) [N m].
            off_manifold: Evaluate at a q off the manifold too (the result is then not the
                motion of the constrained robot; see :meth:`compute`).

        Returns:
            :class:`ForwardResult` (q̈ (nv,), λ (m,)).

        Raises:
            StateError: When q is off the manifold (unless ``off_manifold``), v is not tangent
                to it (‖J v‖ too large) or τ is bad.
        """
        try:
            tau_ = np.ascontiguousarray(tau, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise StateError(
                f"tau must be {self.n} finite numbers, got {type(tau).__name__} {echo(tau)}"
            ) from exc
        if tau_.shape != (self.n,) or not np.all(np.isfinite(tau_)):
            raise StateError(f"tau must be {self.n} finite numbers, got {np.shape(tau)}")
        with self._lock:
            self.compute(q, v, off_manifold=off_manifold)
            return self._forward(tau_)

    def _forward(self, tau: np.ndarray) -> ForwardResult:
        cw = self._cw
        Jv = cw.J @ self._rw.v
        scale = 1e-8 * (1.0 + float(np.abs(cw.J).max()) * float(np.abs(self._rw.v).max()))
        if float(np.abs(Jv).max()) > scale:
            raise StateError(
                f"v is not tangent to the manifold (|J v| = {np.abs(Jv).max():.3g}); "
                "use ReducedDynamics.project_velocity(q, v)"
            )
        pk = self._packed
        if not self._kernels.reduced_forward(tau, pk.ci, pk.cf, pk.w):
            raise StateError("M2* is not positive definite here; the reduced model is singular")
        return ForwardResult(self._rw.qdd.copy(), self._rw.lam.copy())

    def forward_from_terms(self, t: ReducedTerms, tau: np.ndarray) -> ForwardResult:
        """:meth:`forward` at the state of already computed terms."""
        with self._lock:
            return self.forward(t.q, t.v, tau, off_manifold=True)


def singular_partition_error(cond: float, force_names: Sequence[str]) -> SingularPartition:
    """The error for a singular fixed partition."""
    return SingularPartition(
        cond,
        list(force_names),
        f"force coordinates {list(force_names)} give a singular J1 here "
        f"(cond(J1) = {cond:.3g}); choose other [partition] force_coordinates "
        "or remove them to choose automatically",
    )


def _places(w: np.ndarray, views: Any) -> dict[str, tuple[int, int, tuple[int, ...]]]:
    """First and past-the-end offsets (in floats) and shape of each named view into w."""
    base = w.__array_interface__["data"][0]
    out = {}
    for name, arr in zip(views._fields, views, strict=True):
        if isinstance(arr, np.ndarray):
            start = (arr.__array_interface__["data"][0] - base) // 8
            out[name] = (start, start + arr.size, arr.shape)
    return out


#: The fields of ConstraintWork that make a ConstraintTerms, in its order.
_CONSTRAINT_TERMS = ("phi", "J", "Jdot", "gamma", "points", "normals")


class RepartitionWarning(UserWarning):
    """Emitted when the force coordinates are re-chosen along a motion."""


__all__ = [
    "MANIFOLD_TOLERANCE",
    "REPARTITION_CONDITION",
    "SINGULAR_CONDITION",
    "ForwardResult",
    "NewtonReport",
    "Partition",
    "ReducedDynamics",
    "ReducedTerms",
    "RepartitionEvent",
    "RepartitionWarning",
    "check_rank",
    "cholesky_solve",
    "choose_partition",
    "force_equation",
    "forward_from_terms",
    "invert_small",
    "partition_condition",
    "partition_inverse",
    "reduce_dynamics",
    "singular_partition_error",
    "tangent_basis",
    "tangent_basis_rate",
]
