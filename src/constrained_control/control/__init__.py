"""The controller of Section IV: Riccati gains, optimal term (53) and robust term (62).

- :mod:`~constrained_control.control.gains`: Johansson's explicit solution of the algebraic
  Riccati equation (46) with T11 = αI (:func:`solve_riccati` from weights Q, R;
  :func:`gains_from_paper` from the paper's α, Γ, R⁻¹), the filtered error r (25), the
  Lyapunov function (42) and the optimal term τ21 = −R⁻¹ r (53).
- :mod:`~constrained_control.control.robust`: the Corless–Leitmann robust term τ22 (62) with a
  boundary layer εφ(t), and the smallest layer a sampled controller can realise.
- :mod:`~constrained_control.control.sampling`: that limit read from the robot along the
  reference (``epsilon = "auto"``), the coordinates too light for the rate, and the remedies.

Bad gains raise :class:`InvalidGains` (a ``ConstrainedControlError``) naming the failed
condition.
"""

from constrained_control.control.gains import (
    CONDITIONS,
    InvalidGains,
    RiccatiGains,
    gains_from_paper,
    optimal_term,
    solve_riccati,
)
from constrained_control.control.robust import (
    BoundaryLayer,
    RobustTerm,
    chattering_limit,
    robust_term,
)
from constrained_control.control.sampling import (
    LayerFloor,
    LightCoordinateWarning,
    SampledStabilityWarning,
    layer_floor,
    sampled_limit,
    walk_reference,
)

__all__ = [
    "CONDITIONS",
    "BoundaryLayer",
    "InvalidGains",
    "LayerFloor",
    "LightCoordinateWarning",
    "RiccatiGains",
    "RobustTerm",
    "SampledStabilityWarning",
    "chattering_limit",
    "gains_from_paper",
    "layer_floor",
    "optimal_term",
    "robust_term",
    "sampled_limit",
    "solve_riccati",
    "walk_reference",
]
