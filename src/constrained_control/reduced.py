r"""Reduced dynamics on the constraint manifold (McClamroch–Wang; paper §II, DESIGN §3).

The joint vector is split into m *force coordinates* q1 and n − m *position coordinates*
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
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pinocchio as pin
import scipy.linalg

from .constraint import ConstraintSet, ConstraintTerms, check_state
from .errors import (
    InfeasibleConstraint,
    InvalidPartition,
    RankDeficientConstraint,
    SingularPartition,
    StateError,
    TooManyConstraints,
)
from .robot import Robot

#: A fixed partition whose conditioning exceeds this is refused as singular.
SINGULAR_CONDITION = 1e8
#: An automatic partition is re-chosen when its conditioning exceeds this.
REPARTITION_CONDITION = 10.0


def invert_small(A: np.ndarray) -> np.ndarray:
    """Inverse of a small square matrix, closed form for sizes 1–3 (no LAPACK call).

    ``np.linalg`` costs ~10–25 µs a call on tiny matrices, more than Pinocchio's whole
    dynamics (DESIGN §6); the cofactor formulas cost ~1–3 µs. Callers monitor the
    conditioning separately.

    Raises:
        np.linalg.LinAlgError: When A is exactly singular.
    """
    n = A.shape[0]
    if n == 1:
        a = A[0, 0]
        if a == 0.0:
            raise np.linalg.LinAlgError("singular matrix")
        return np.array([[1.0 / a]])
    if n == 2:
        a, b, c, d = A[0, 0], A[0, 1], A[1, 0], A[1, 1]
        det = a * d - b * c
        if det == 0.0:
            raise np.linalg.LinAlgError("singular matrix")
        return np.array([[d, -b], [-c, a]]) / det
    if n == 3:
        cof = np.cross(A[[1, 2, 0]], A[[2, 0, 1]])  # rows: cofactor rows of A
        det = float(A[0] @ cof[0])
        if det == 0.0:
            raise np.linalg.LinAlgError("singular matrix")
        return cof.T / det
    return np.linalg.inv(A)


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
    T2_template: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        f = np.array(self.force, dtype=np.intp)
        p = np.array(self.position, dtype=np.intp)
        template = np.zeros((len(self.names), len(self.position)))
        template[p, np.arange(len(p))] = 1.0
        object.__setattr__(self, "f_idx", f)
        object.__setattr__(self, "p_idx", p)
        object.__setattr__(self, "T2_template", template)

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
    r"""Conditioning of a partition, ‖J‖_F ‖J1⁻¹‖_F.

    An upper bound of cond₂(J1) that also accounts for J2, so that a scalar J1 (m = 1),
    whose own cond is always 1, still reads large when q1 has little authority over Φ.
    It bounds ‖∂Ω/∂q2‖ = ‖J1⁻¹ J2‖ ≤ ‖J1⁻¹‖ ‖J‖.
    """
    return math.sqrt(float(np.vdot(J, J)) * float(np.vdot(J1inv, J1inv)))


@dataclass(frozen=True, slots=True)
class ReducedTerms:
    """Every term of the reduced model at one state (q, v) on the manifold.

    Shapes use n = nv, m = constraint rows, p = n − m.

    Attributes:
        q: Configuration (n,) [rad or m].
        v: Velocity (n,) [rad/s].
        partition: The partition these terms use.
        constraint: Φ, J, J̇, γ at the state.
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
        cond_J1: Partition conditioning ‖J‖_F ‖J1⁻¹‖_F (see :func:`partition_condition`).
    """

    q: np.ndarray
    v: np.ndarray
    partition: Partition
    constraint: ConstraintTerms
    M: np.ndarray
    C: np.ndarray
    G: np.ndarray
    J1: np.ndarray
    J1inv: np.ndarray
    T2: np.ndarray
    dT2: np.ndarray
    M2: np.ndarray
    C2: np.ndarray
    G2: np.ndarray
    M1: np.ndarray
    C1: np.ndarray
    G1: np.ndarray
    cond_J1: float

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
        f = self.partition.f_idx
        resid = self.M.take(f, axis=0) @ qdd + self.C.take(f, axis=0) @ self.v
        return np.asarray(self.J1inv.T @ (resid + self.G.take(f) - tau.take(f)))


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


@dataclass(eq=False)
class ReducedDynamics:
    """The reduced model of a constrained robot (eqs. 2–10): owns Pinocchio's Data.

    One :meth:`compute` call runs each Pinocchio algorithm once for the state and returns
    every term as a frozen :class:`ReducedTerms`; later stages reuse it instead of asking
    Pinocchio again.

    Args:
        robot: The robot.
        constraint: Its stacked constraint.
        force_coordinates: Joint names of q1 (m of them) to fix the partition; chosen by
            column-pivoted QR of J at the first state when omitted (and re-chosen when it
            becomes ill-conditioned).
        newton_tol: Tolerance on ‖Φ‖∞ [m] for Ω(q2).
        newton_max_iter: Newton iterations allowed.

    Raises:
        TooManyConstraints: m ≥ nv.
        InvalidPartition: Wrong number of force coordinates or duplicates.
        JointNotFound: An unknown force-coordinate name.
    """

    robot: Robot
    constraint: ConstraintSet
    force_coordinates: Sequence[str] | None = None
    newton_tol: float = 1e-13
    newton_max_iter: int = 50
    repartition_condition: float = REPARTITION_CONDITION
    partition: Partition | None = field(default=None, init=False)
    repartitions: list[RepartitionEvent] = field(default_factory=list, init=False)

    def __post_init__(self) -> None:
        if self.constraint.robot is not self.robot:
            raise StateError("the constraint was built for another Robot object")
        self.m = self.constraint.m
        self.n = self.robot.nv
        if self.m >= self.n:
            raise TooManyConstraints(self.m, self.n)
        self.data = self.robot.model.createData()
        self._last_search = 0.0
        names = tuple(self.robot.joint_names_v)
        if self.force_coordinates is not None:
            fc = list(self.force_coordinates)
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

    # ------------------------------------------------------------------ partition
    def ensure_partition(self, q: np.ndarray) -> Partition:
        """Return the partition, choosing it by QR of J(q) when none is set yet."""
        if self.partition is None:
            _, J = self.constraint.compute_jacobian(q)
            self.partition = choose_partition(J, self.robot.joint_names_v)
        return self.partition

    def freeze_partition(self, q: np.ndarray) -> Partition:
        """Choose the partition at q if none is set, and fix it (no automatic re-partition).

        A controller tracking x2d(t) needs x2 to keep its meaning for the whole run.
        """
        part = self.ensure_partition(q)
        if not part.fixed:
            part = dataclasses.replace(part, fixed=True)
            self.partition = part
        return part

    def _inverse_J1(self, J: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """Return (J1, J1⁻¹, conditioning), re-partitioning or refusing when singular."""
        part = self.partition if self.partition is not None else self.ensure_partition(q)
        J1 = J.take(part.f_idx, axis=1)
        try:
            J1inv = invert_small(J1)
            cond = partition_condition(J, J1inv)
        except np.linalg.LinAlgError:
            J1inv, cond = np.full_like(J1, np.nan), math.inf
        if cond > self.repartition_condition or not math.isfinite(cond):
            return self._handle_conditioning(J, q, part, J1, J1inv, cond)
        return J1, J1inv, cond

    def _handle_conditioning(
        self,
        J: np.ndarray,
        q: np.ndarray,
        part: Partition,
        J1: np.ndarray,
        J1inv: np.ndarray,
        cond: float,
    ) -> tuple[np.ndarray, np.ndarray, float]:
        # Look for a better partition only when the conditioning has doubled since the
        # last look that found none (hysteresis: no QR at every step of a long stretch).
        if not part.fixed and (not math.isfinite(cond) or cond > 2.0 * self._last_search):
            new = choose_partition(J, part.names)
            if new.force != part.force:
                J1n = J.take(new.f_idx, axis=1)
                J1invn = invert_small(J1n)
                condn = partition_condition(J, J1invn)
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
                    return J1n, J1invn, condn
            self._last_search = cond
        if not math.isfinite(cond) or cond > SINGULAR_CONDITION:
            raise SingularPartition(
                cond,
                part.force_names,
                f"force coordinates {part.force_names} give a singular J1 here "
                f"(cond(J1) = {cond:.3g}); choose other [partition] force_coordinates "
                "or remove them to choose automatically",
            )
        return J1, J1inv, cond

    # ------------------------------------------------------------------ manifold
    def solve_omega(self, q: np.ndarray) -> NewtonReport:
        """Newton's method on Φ(q1, q2) = 0 for q1 with q2 held (eq. 2), warm-started at q.

        Steps are halved while they do not reduce ‖Φ‖ (a damped Newton), so a start far
        from the manifold does not run away.
        """
        q = np.array(q, dtype=float)
        part = self.ensure_partition(q)
        f = list(part.force)
        phi, J = self.constraint.compute_jacobian(q)
        res = float(np.max(np.abs(phi)))
        it = 0
        while res > self.newton_tol and it < self.newton_max_iter:
            it += 1
            try:
                step = invert_small(J.take(f, axis=1)) @ phi
            except np.linalg.LinAlgError:
                break
            alpha = 1.0
            while True:
                trial = q.copy()
                trial[f] -= alpha * step
                phi_t, J_t = self.constraint.compute_jacobian(trial)
                res_t = float(np.max(np.abs(phi_t)))
                if res_t < res or alpha < 1e-4:
                    break
                alpha *= 0.5
            if not res_t < res:
                break
            q, phi, J, res = trial, phi_t, J_t, res_t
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
        q, _ = check_state(self.robot, q)
        rep = self.solve_omega(q)
        if rep.converged:
            return rep.q
        ls = self._least_squares(q)
        if ls.residual < 1e-6:
            if self.partition is not None and not self.partition.fixed:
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
        q, v = check_state(self.robot, q, v)
        _, J = self.constraint.compute_jacobian(q)
        _, J1inv, _ = self._inverse_J1(J, q)
        part = self.partition
        assert part is not None
        out = v.copy()
        pos = list(part.position)
        out[list(part.force)] = -J1inv @ (J[:, pos] @ v[pos])
        return out

    # ------------------------------------------------------------------ dynamics
    def compute(self, q: np.ndarray, v: np.ndarray | None = None) -> ReducedTerms:
        """Compute every reduced term at (q, v), calling each Pinocchio algorithm once.

        Args:
            q: Configuration on the manifold (nq,).
            v: Velocity tangent to it (nv,); zero when omitted.

        Returns:
            The :class:`ReducedTerms`.

        Raises:
            SingularPartition: A fixed partition that is singular at q.
        """
        q, v = check_state(self.robot, q, v)
        model, data = self.robot.model, self.data
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        ct = self.constraint.compute_terms(data, v)
        M = pin.crba(model, data, q).copy()
        C = pin.computeCoriolisMatrix(model, data, q, v).copy()
        G = pin.computeGeneralizedGravity(model, data, q).copy()
        return self._reduce(q, v, ct, M, C, G)

    def _reduce(
        self,
        q: np.ndarray,
        v: np.ndarray,
        ct: ConstraintTerms,
        M: np.ndarray,
        C: np.ndarray,
        G: np.ndarray,
    ) -> ReducedTerms:
        J1, J1inv, cond = self._inverse_J1(ct.J, q)
        part = self.partition
        assert part is not None
        f = part.f_idx
        T2 = part.T2_template.copy()
        dT2 = np.zeros_like(T2)
        if self.m == 1:
            s = -J1inv[0, 0]
            T2[f[0]] = ct.J[0].take(part.p_idx) * s
            dT2[f[0]] = (ct.Jdot[0] @ T2) * s
        else:
            T2[f] = -J1inv @ ct.J.take(part.p_idx, axis=1)
            dT2[f] = -J1inv @ (ct.Jdot @ T2)
        MT2 = M @ T2
        CT = M @ dT2 + C @ T2
        T2t = T2.T
        return ReducedTerms(
            q=q,
            v=v,
            partition=part,
            constraint=ct,
            M=M,
            C=C,
            G=G,
            J1=J1,
            J1inv=J1inv,
            T2=T2,
            dT2=dT2,
            M2=T2t @ MT2,
            C2=T2t @ CT,
            G2=T2t @ G,
            M1=MT2.take(f, axis=0),
            C1=CT.take(f, axis=0),
            G1=G.take(f),
            cond_J1=cond,
        )

    def forward(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> ForwardResult:
        r"""Constrained forward dynamics through the reduced model (eqs. 9–10).

        .. math::

            M_2^*\ddot x_2 = T_2^\top\tau - C_2^*\dot x_2 - G_2^*,\qquad
            \ddot q = T_2\ddot x_2 + \dot T_2\dot x_2,

        then λ from the force equation (9).

        Args:
            q: Configuration on the manifold (nq,).
            v: Velocity tangent to it (nv,) [rad/s].
            tau: Joint torques (nv,) [N m].

        Returns:
            :class:`ForwardResult` (q̈ (nv,), λ (m,)).

        Raises:
            StateError: When v is not tangent to the manifold (‖J v‖ too large) or τ is bad.
        """
        tau = np.asarray(tau, dtype=float).reshape(-1)
        if tau.shape != (self.n,) or not np.all(np.isfinite(tau)):
            raise StateError(f"tau must be {self.n} finite numbers, got {tau.tolist()}")
        t = self.compute(q, v)
        return self.forward_from_terms(t, tau)

    def forward_from_terms(self, t: ReducedTerms, tau: np.ndarray) -> ForwardResult:
        """:meth:`forward` from already computed terms."""
        Jv = t.constraint.J @ t.v
        scale = 1e-8 * (1.0 + float(np.abs(t.constraint.J).max()) * float(np.abs(t.v).max()))
        if float(np.abs(Jv).max()) > scale:
            raise StateError(
                f"v is not tangent to the manifold (|J v| = {np.abs(Jv).max():.3g}); "
                "use ReducedDynamics.project_velocity(q, v)"
            )
        xd2 = t.xdot2
        rhs = t.T2.T @ tau - t.C2 @ xd2 - t.G2
        xdd2 = np.linalg.solve(t.M2, rhs)
        qdd = t.T2 @ xdd2 + t.dT2 @ xd2
        return ForwardResult(qdd, t.compute_force(qdd, tau))


class RepartitionWarning(UserWarning):
    """Emitted when the force coordinates are re-chosen along a motion."""
