r"""An online bound ρ(q, v, t) on the lumped uncertainty ‖w‖ (Assumption 5, eq. 28).

The truth plant differs from the nominal model by inertial parameters Δθ (10 per body) and a
disturbance p(t). In joint space that mismatch is :math:`Y(q, \dot q, \ddot q)\,\Delta\theta - p`
with Y Pinocchio's joint-torque regressor (``rnea = Y θ``); on the manifold it enters the
reduced dynamics as :math:`\delta_2 = T_2^\top (p - Y\Delta\theta)` and the closed loop as
:math:`w = \alpha\,\delta_2`. For a box :math:`|\Delta\theta_j| \le \bar\theta_j` and
:math:`\|p\| \le \bar p`,

.. math::

    \|w\| \le \rho = \kappa\,\alpha\,\big(\,\big\|\,|T_2^\top Y|\,\bar\theta\,\big\|
                   + \|T_2\|_F\,\bar p\big)

evaluated at the commanded acceleration, with a safety factor κ ≥ 1 (``margin``).

For the inertia-weighted layer (``metric = "inertia"``, :mod:`~constrained_control.control.robust`)
the bound is on :math:`\|w\|_{M^{-1}} = \|L^{-1} w\|` with :math:`M_2^* = L L^\top`. Since
:math:`L^{-1} w = \alpha\,(T_2 L^{-\top})^\top (p - Y\Delta\theta)`, it is the same bound with
the inertia-normalised tangent basis :math:`\hat T_2 = T_2 L^{-\top}` (for which
:math:`\hat T_2^\top M \hat T_2 = I`) in place of T2 (:func:`inertia_weighted_bound`); a fixed ρ
becomes :math:`\hat\rho = \rho\,\|L^{-1}\|_F = \rho\sqrt{\operatorname{tr} M_2^{*-1}} \ge
\rho/\sqrt{\lambda_{\min}(M_2^*)}` (:func:`inertia_weighted_rho`). A light coordinate carries
little of the regressor's torque, so ρ̂ stays near ρ/√λmax instead of ρ/√λmin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numba import njit

from ..linalg import cholesky
from .gains import InvalidGains


@njit(cache=True, inline="always", error_model="numpy")
def regressor_bound(T2, Y, theta_bound, alpha, margin, disturbance_bound):
    r"""ρ = κ α (‖ |T2ᵀ Y| θ̄ ‖ + ‖T2‖_F p̄) [N m] for T2 (n, p), Y (n, nθ), θ̄ (nθ,)."""
    n, p = T2.shape[0], T2.shape[1]
    lumped = 0.0
    for i in range(p):
        per = 0.0
        for c in range(theta_bound.shape[0]):
            acc = 0.0
            for r in range(n):
                acc += T2[r, i] * Y[r, c]
            per += abs(acc) * theta_bound[c]
        lumped += per * per
    nt2 = 0.0
    for r in range(n):
        for i in range(p):
            nt2 += T2[r, i] * T2[r, i]
    return margin * alpha * (math.sqrt(lumped) + math.sqrt(nt2) * disturbance_bound)


@njit(cache=True, inline="always", error_model="numpy")
def inertia_normalised_basis(T2, L, T2h):
    r""":math:`\hat T_2 = T_2 L^{-\top}` into ``T2h`` (n, p), L the lower Cholesky factor of
    M2* (p, p): each row solves :math:`L\,\hat t = t` (forward substitution)."""
    n, p = T2.shape[0], T2.shape[1]
    for r in range(n):
        for i in range(p):
            t = T2[r, i]
            for k in range(i):
                t -= L[i, k] * T2h[r, k]
            T2h[r, i] = t / L[i, i]


@njit(cache=True, inline="always", error_model="numpy")
def inertia_weighted_bound(T2, M2, Y, theta_bound, alpha, margin, disturbance_bound, L, T2h):
    r"""ρ̂ ≥ ‖w‖_{M⁻¹}: :func:`regressor_bound` on :math:`\hat T_2 = T_2 L^{-\top}`, M2* = L Lᵀ.

    ``L`` (p, p) and ``T2h`` (n, p) are scratch (they receive L and T̂2). Returns −1.0 when M2*
    is not positive definite (the caller reports it), else ρ̂ [N m /√(kg m²)].
    """
    if not cholesky(M2, L, False):
        return -1.0
    inertia_normalised_basis(T2, L, T2h)
    return regressor_bound(T2h, Y, theta_bound, alpha, margin, disturbance_bound)


@njit(cache=True, inline="always", error_model="numpy")
def inertia_weighted_rho(rho, M2, L, x):
    r"""ρ̂ = ρ ‖L⁻¹‖_F = ρ √tr(M2*⁻¹) ≥ ‖w‖_{M⁻¹} for ‖w‖ ≤ ρ; ``L`` (p, p), ``x`` (p,)
    scratch. Returns −1.0 when M2* is not positive definite."""
    if not cholesky(M2, L, False):
        return -1.0
    p = M2.shape[0]
    total = 0.0
    for c in range(p):  # column c of L⁻¹: L x = e_c, x[i] = 0 for i < c
        for i in range(p):
            t = 1.0 if i == c else 0.0
            if i < c:
                x[i] = 0.0
                continue
            for k in range(c, i):
                t -= L[i, k] * x[k]
            x[i] = t / L[i, i]
            total += x[i] * x[i]
    return rho * math.sqrt(total)


__all__ = [
    "RegressorBound",
    "inertia_normalised_basis",
    "inertia_weighted_bound",
    "inertia_weighted_rho",
    "regressor_bound",
]


@dataclass(frozen=True, repr=False)
class RegressorBound:
    """ρ from the regressor over a parameter box plus a disturbance bound.

    Attributes:
        theta_bound: Elementwise bound on |θ_true − θ_nominal| (10 nb,).
        disturbance_bound: Bound on ‖p(t)‖ [N m].
        alpha: The scale α of T11 = αI.
        margin: Safety factor κ ≥ 1.
    """

    theta_bound: np.ndarray
    disturbance_bound: float
    alpha: float
    margin: float = 1.2

    def __repr__(self) -> str:
        theta = np.asarray(self.theta_bound, dtype=float)
        top = float(np.max(theta)) if theta.size else 0.0
        return (
            f"RegressorBound({theta.size} parameters, max bound {top:.3g}, disturbance <= "
            f"{self.disturbance_bound:g} N m, alpha = {self.alpha:g}, margin = {self.margin:g})"
        )

    def __post_init__(self) -> None:
        if not (self.margin >= 1.0 and math.isfinite(self.margin)):
            raise InvalidGains("robust_parameter", f"rho margin must be >= 1, got {self.margin}")
        if self.disturbance_bound < 0 or np.any(np.asarray(self.theta_bound) < 0):
            raise InvalidGains("robust_parameter", "uncertainty bounds must be >= 0")

    def compute(
        self,
        model: pin.Model,
        data: pin.Data,
        q: np.ndarray,
        v: np.ndarray,
        qdd: np.ndarray,
        T2: np.ndarray,
        M2: np.ndarray | None = None,
    ) -> float:
        """ρ at a state and commanded joint acceleration qdd (nv,), T2 (nv, p) [N m]; with
        ``M2`` (p, p), ρ̂ ≥ ‖w‖_{M2*⁻¹} of the inertia-weighted layer [N m/√(kg m²)]."""
        Y = pin.computeJointTorqueRegressor(model, data, q, v, qdd)
        T2_ = np.ascontiguousarray(T2, dtype=float)
        theta = np.ascontiguousarray(self.theta_bound, dtype=float)
        args = (float(self.alpha), float(self.margin), float(self.disturbance_bound))
        if M2 is None:
            return float(regressor_bound(T2_, Y, theta, *args))
        p = T2_.shape[1]
        M = np.ascontiguousarray(0.5 * (M2 + np.transpose(M2)), dtype=float)
        value = float(
            inertia_weighted_bound(T2_, M, Y, theta, *args, np.zeros((p, p)), np.empty_like(T2_))
        )
        if value < 0.0:
            raise InvalidGains("robust_parameter", "M2* is not positive definite at this state")
        return value
