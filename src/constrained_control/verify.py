r"""Independent checks of the reduced model, used by ``inspect`` and by the tests.

Nothing here is on a control path: these functions recompute what
:mod:`constrained_control.reduced` derives, by other means.

- :func:`solve_kkt`: full-space constrained dynamics (conventions §3)

  .. math::

      \begin{bmatrix} M & -J^\top \\ J & 0 \end{bmatrix}
      \begin{bmatrix} \ddot q \\ \lambda \end{bmatrix} =
      \begin{bmatrix} \tau - C\dot q - G \\ -\gamma \end{bmatrix}

  with M from ``pin.crba`` and C q̇ + G from ``pin.rnea`` (not the reduced terms).
- :func:`skew_residual`: Property 3, with Ṁ2* by central differences along the manifold.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from .reduced import ReducedDynamics, ReducedTerms


class KKTResult(NamedTuple):
    """Full-space constrained dynamics; unpacks as ``qdd, lam``."""

    qdd: np.ndarray
    lam: np.ndarray


def solve_kkt(
    model: pin.Model,
    q: np.ndarray,
    v: np.ndarray,
    tau: np.ndarray,
    J: np.ndarray,
    gamma: np.ndarray,
) -> KKTResult:
    """Solve the full-space KKT system for (q̈ (nv,), λ (m,)).

    Args:
        model: Pinocchio model.
        q, v, tau: State and joint torques (nv,).
        J: Constraint Jacobian (m, nv).
        gamma: Drift J̇ v (m,).
    """
    data = model.createData()
    M = pin.crba(model, data, q).copy()
    b = pin.rnea(model, data, q, v, np.zeros(model.nv)).copy()  # C q̇ + G
    m = J.shape[0]
    K = np.block([[M, -J.T], [J, np.zeros((m, m))]])
    rhs = np.concatenate([tau - b, -gamma])
    sol = np.linalg.solve(K, rhs)
    return KKTResult(sol[: model.nv], sol[model.nv :])


def relative_error(a: np.ndarray, b: np.ndarray) -> float:
    """max|a − b| / max(1, max|b|)."""
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


def manifold_neighbours(
    dyn: ReducedDynamics, q: np.ndarray, xdot2: np.ndarray, h: float
) -> tuple[np.ndarray, np.ndarray]:
    """Configurations Ω at x2 ± h ẋ2 (q2 moved, q1 solved by Newton), for central differences."""
    part = dyn.ensure_partition(q)
    out = []
    for sign in (1.0, -1.0):
        qs = q.copy()
        qs[list(part.position)] += sign * h * xdot2
        rep = dyn.solve_omega(qs)
        out.append(rep.q)
    return out[0], out[1]


def skew_residual(dyn: ReducedDynamics, q: np.ndarray, xdot2: np.ndarray, h: float = 1e-5) -> float:
    r"""Relative skew-symmetry residual of N = Ṁ2* − 2 C2* at (q, T2 ẋ2) (Property 3).

    Ṁ2* is the central difference of M2* along the manifold curve x2(t) = x2 + t ẋ2, so
    the check does not rely on Ṁ = C + Cᵀ.

    Returns:
        ‖N + Nᵀ‖_F / (‖Ṁ2*‖_F + 2‖C2*‖_F).
    """
    t = dyn.compute(q, dyn.project_velocity(q, _lift(dyn, q, xdot2)))
    qp, qm = manifold_neighbours(dyn, q, xdot2, h)
    dM2 = (dyn.compute(qp).M2 - dyn.compute(qm).M2) / (2 * h)
    N = dM2 - 2 * t.C2
    scale = float(np.linalg.norm(dM2) + 2 * np.linalg.norm(t.C2))
    return float(np.linalg.norm(N + N.T) / max(scale, 1e-300))


def _lift(dyn: ReducedDynamics, q: np.ndarray, xdot2: np.ndarray) -> np.ndarray:
    part = dyn.ensure_partition(q)
    v = np.zeros(dyn.n)
    v[list(part.position)] = xdot2
    return v


def tangent_velocity(dyn: ReducedDynamics, q: np.ndarray, xdot2: np.ndarray) -> np.ndarray:
    """The joint velocity T2 ẋ2 (nv,) tangent to the manifold with position rates ẋ2."""
    return dyn.project_velocity(q, _lift(dyn, q, xdot2))


def compare_with_kkt(
    dyn: ReducedDynamics, terms: ReducedTerms, tau: np.ndarray
) -> tuple[float, float]:
    """Relative errors (q̈, λ) of :meth:`ReducedDynamics.forward` against :func:`solve_kkt`."""
    fwd = dyn.forward_from_terms(terms, tau)
    c = terms.constraint
    kkt = solve_kkt(dyn.robot.model, terms.q, terms.v, tau, c.J, c.gamma)
    return relative_error(fwd.qdd, kkt.qdd), relative_error(fwd.lam, kkt.lam)


__all__ = [
    "KKTResult",
    "compare_with_kkt",
    "manifold_neighbours",
    "relative_error",
    "skew_residual",
    "solve_kkt",
    "tangent_velocity",
]
