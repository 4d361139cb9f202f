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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numba import njit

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


__all__ = ["RegressorBound", "regressor_bound"]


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
    ) -> float:
        """ρ at a state and commanded joint acceleration qdd (nv,), T2 (nv, p)."""
        Y = pin.computeJointTorqueRegressor(model, data, q, v, qdd)
        return float(
            regressor_bound(
                np.ascontiguousarray(T2, dtype=float),
                Y,
                np.ascontiguousarray(self.theta_bound, dtype=float),
                float(self.alpha),
                float(self.margin),
                float(self.disturbance_bound),
            )
        )
