r"""The force loop (20): a PI law on the measured multipliers λ.

.. math::

    u_1^* = J_1^{*\top}\Big(-\lambda_d - K_\lambda \int (\lambda_d - \lambda)\,dt\Big)
          + M_1^*(x_2)\,\ddot x_{2d} + C_1^*(x_2, \dot x_{2d})\,\dot x_{2d} + G_1^*(x_{2d})
    \quad (20)

With λ̃ = λd − λ and the motion held on x2d, substituting (20) into the force equation (18)
gives λ̃ + Kλ ∫λ̃ dt = J1⁻ᵀ δ1 (21): zero force error for a constant δ1, O(δ̇1/Kλ) otherwise
(conventions §4). The feed-forward terms are evaluated in one inverse-dynamics call:
:math:`M_1^*\ddot x_{2d} + C_1^*(x_2,\dot x_{2d})\dot x_{2d}
= [\mathrm{RNEA}(q, v_d, T_2\ddot x_{2d} + \dot T_2(v_d)\dot x_{2d}) - G(q)]_{q_1}` with
:math:`v_d = T_2\dot x_{2d}` and :math:`\dot T_2(v_d)\dot x_{2d} = [-J_1^{-1}\gamma(q, v_d); 0]`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .gains import InvalidGains


@njit(cache=True, inline="always", error_model="numpy")
def force_loop_update(integral, lam_d, lam, dt, gain, out):
    r"""One sample of the force PI loop (20): ∫λ̃ += (λd − λ) Δt (rectangle rule), then
    ``out`` = −λd − Kλ ∫λ̃ (the bracket of (20)), all (m,) [N, N s]."""
    for i in range(integral.shape[0]):
        integral[i] = integral[i] + (lam_d[i] - lam[i]) * dt
        out[i] = -lam_d[i] - gain * integral[i]


@dataclass
class ForceLoop:
    """State and gain of the force PI loop (20).

    Attributes:
        gain: Kλ > 0 [1/s].
        integral: ∫(λd − λ) dt (m,) [N s], the loop's state.
    """

    gain: float
    m: int
    integral: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gain) and self.gain > 0.0):
            raise InvalidGains(
                "force_gain", f"force gain K_lambda = {self.gain} must be > 0 (the paper: ~20)"
            )
        self.integral = np.zeros(self.m)

    def reset(self) -> None:
        """Zero the integral."""
        self.integral = np.zeros(self.m)

    def update(self, lam_d: np.ndarray, lam: np.ndarray, dt: float) -> np.ndarray:
        """Integrate λ̃ = λd − λ over one sample (rectangle rule); return the PI force.

        Args:
            lam_d: Desired multipliers (m,) [N].
            lam: Measured multipliers (m,) [N].
            dt: Sample time [s].

        Returns:
            The bracket of (20), −λd − Kλ ∫λ̃ dt (m,) [N].
        """
        lam_d_ = np.ascontiguousarray(np.broadcast_to(lam_d, (self.m,)), dtype=float)
        lam_ = np.ascontiguousarray(np.broadcast_to(lam, (self.m,)), dtype=float)
        integral = self.integral.copy()
        out = np.empty(self.m)
        force_loop_update(integral, lam_d_, lam_, float(dt), float(self.gain), out)
        self.integral = integral
        return out


__all__ = [
    "ForceLoop",
    "force_loop_update",
]
