r"""The robust term τ22 of eq. (62) (Corless–Leitmann with a time-varying boundary layer).

With the Lyapunov function of (42), :math:`V = \tfrac12 e^\top P e`, the input direction is
:math:`B_T^\top \nabla_e V = B^\top T e = r` (eq. 44; conventions §4), so (58) gives
:math:`\mu = \rho\, r` and the robust term (62) is

.. math::

    \tau_{22}^* = \begin{cases}
        -\rho\, \mu / \|\mu\| & \|\mu\| > \varepsilon \varphi(t) \\
        -\rho\, \mu / (\varepsilon \varphi(t)) & \|\mu\| \le \varepsilon \varphi(t)
    \end{cases} \quad (62)

where ρ bounds the lumped disturbance, :math:`\|w\| \le \rho` (28), :math:`w = T_{11}\delta_2`.
Eq. (64) as printed, :math:`-[T_{11}\ T_{12}]\, e\, \rho`, drops the normalisation by
:math:`\|\mu\|`; (62) is the Corless–Leitmann form implemented here. The term is bounded by ρ
and continuous for φ > 0; as φ → 0 it tends to the discontinuous unit vector −ρ r/‖r‖, which a
sampled controller cannot realise (see :func:`chattering_limit`).

Units (revolute joints): r [rad/s], ρ [N·m], μ and εφ [N·m·rad/s], τ22 [N·m]; τ22 enters the
motion law (36) through :math:`T_{11}^{-1}`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numba import njit
from numpy.typing import NDArray

from constrained_control.control.gains import InvalidGains

__all__ = ["BoundaryLayer", "RobustTerm", "chattering_limit", "robust_term"]

FloatArray = NDArray[np.float64]
LayerKind = Literal["exponential", "constant", "exponential_floor"]
_KINDS = ("exponential", "constant", "exponential_floor")
#: The code of each boundary-layer kind in the compiled loop.
LAYER_CODES = {"constant": 0, "exponential": 1, "exponential_floor": 2}


@njit(cache=True, inline="always", error_model="numpy")
def layer_profile(code, rate, floor, t):
    r"""φ(t) of a boundary layer (``code`` from :data:`LAYER_CODES`): 1 (constant),
    :math:`e^{-\lambda t}` (exponential), :math:`\max(e^{-\lambda t}, \varphi_{\min})`
    (exponential_floor); times before 0 count as 0."""
    if code == 0:
        return 1.0
    value = math.exp(-rate * t) if t > 0.0 else 1.0
    if code == 2 and value < floor:
        return floor
    return value


@njit(cache=True, inline="always", error_model="numpy")
def robust_term_into(r, rho, width, out):
    r"""The robust term (62) with μ = ρ r into ``out`` (p,):

    .. math::

        \tau_{22}^* = \begin{cases}
            -\rho\, r/\|r\| & \rho\|r\| > \varepsilon\varphi \\
            -\rho^2 r/(\varepsilon\varphi) & \rho\|r\| \le \varepsilon\varphi
        \end{cases} \quad (62)

    with ``width`` = εφ(t); r = 0 (or ρ = 0) gives 0, also at φ = 0.
    """
    p = r.shape[0]
    rr = 0.0
    for i in range(p):
        rr += r[i] * r[i]
    norm_r = math.sqrt(rr)
    norm_mu = rho * norm_r
    if norm_mu > width:
        gain = -rho / norm_r
    elif norm_mu == 0.0:
        gain = 0.0
    else:
        gain = -rho * rho / width
    for i in range(p):
        out[i] = gain * r[i]


def _positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    """``float(value)``, finite and > 0 (≥ 0 with allow_zero), else InvalidGains."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InvalidGains("robust_parameter", f"{name} = {value!r} is not a number") from None
    ok = math.isfinite(x) and (x >= 0.0 if allow_zero else x > 0.0)
    if not ok:
        need = "≥ 0" if allow_zero else "> 0"
        raise InvalidGains(
            "robust_parameter", f"{name} = {x!r} is invalid; {name} must be finite and {need}"
        )
    return x


@dataclass(frozen=True)
class BoundaryLayer:
    r"""The boundary-layer profile φ(t) of eq. (62), with 0 < φ(t) ≤ 1.

    .. math::

        \varphi(t) = \begin{cases}
            e^{-\lambda t} & \text{exponential (the paper: } \lambda = 1\text{)} \\
            1 & \text{constant (a fixed layer of width } \varepsilon\text{, eq. 61)} \\
            \max(e^{-\lambda t}, \varphi_{\min}) & \text{exponential\_floor}
        \end{cases}

    The exponential kind is the paper's: its layer shrinks to zero, so the term becomes
    discontinuous and a sampled controller chatters once εφ(t) < :func:`chattering_limit`.
    A floor at or above that limit keeps the layer realisable. Times before 0 are treated as 0.

    Attributes:
        kind: ``"exponential"``, ``"constant"`` or ``"exponential_floor"``.
        rate: λ > 0 [1/s] of the exponential kinds (ignored by ``"constant"``).
        floor: φ_min, 0 < φ_min ≤ 1, for ``"exponential_floor"``; must stay 0 otherwise.

    Raises:
        InvalidGains: ``condition="boundary_layer"`` on an invalid kind, rate or floor.
    """

    kind: LayerKind = "exponential"
    rate: float = 1.0
    floor: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise InvalidGains(
                "boundary_layer",
                f"unknown boundary-layer kind {self.kind!r}; valid kinds: {', '.join(_KINDS)}",
            )
        try:
            rate, floor = float(self.rate), float(self.floor)
        except (TypeError, ValueError):
            raise InvalidGains(
                "boundary_layer",
                f"rate = {self.rate!r} and floor = {self.floor!r} must be numbers",
            ) from None
        if not (math.isfinite(rate) and rate > 0.0):
            raise InvalidGains(
                "boundary_layer", f"boundary-layer rate = {rate!r} must be finite and > 0 [1/s]"
            )
        if self.kind == "exponential_floor":
            if not (0.0 < floor <= 1.0):
                raise InvalidGains(
                    "boundary_layer",
                    f"boundary-layer floor = {floor!r} must satisfy 0 < floor ≤ 1 for kind "
                    f"'exponential_floor'",
                )
        elif floor != 0.0:
            raise InvalidGains(
                "boundary_layer",
                f"boundary-layer floor = {floor!r} only applies to kind 'exponential_floor' "
                f"(kind is {self.kind!r}); drop the floor or change the kind",
            )
        object.__setattr__(self, "rate", rate)
        object.__setattr__(self, "floor", floor)

    def phi(self, t: float) -> float:
        """φ(t), dimensionless, in (0, 1] (may underflow to 0.0 for the pure exponential).

        Args:
            t: Time [s].

        Returns:
            φ(t).
        """
        return float(layer_profile(LAYER_CODES[self.kind], self.rate, self.floor, float(t)))


def robust_term(r: FloatArray, rho: float, epsilon: float, phi: float) -> FloatArray:
    r"""The robust term τ22 of eq. (62) with μ = ρ r.

    .. math::

        \tau_{22}^* = \begin{cases}
            -\rho\, r/\|r\| & \rho\|r\| > \varepsilon\varphi \\
            -\rho^2 r/(\varepsilon\varphi) & \rho\|r\| \le \varepsilon\varphi
        \end{cases} \quad (62)

    (Eq. 64 as printed drops the normalisation by ‖μ‖; this is the Corless–Leitmann form.)
    ‖τ22‖ ≤ ρ always; inside the layer the gain is ρ²/(εφ). Not validated, for speed: pass
    ρ ≥ 0, ε > 0, φ ≥ 0 (:class:`RobustTerm` validates). r = 0 (or ρ = 0) gives 0, also at φ = 0.

    Args:
        r: ``(p,)`` float array, the filtered error (eq. 25) [rad/s].
        rho: ρ ≥ 0, the bound (28) on ‖w‖ [N·m].
        epsilon: ε > 0, the boundary-layer width [N·m·rad/s].
        phi: φ(t) ∈ [0, 1], the boundary-layer profile at this time.

    Returns:
        ``(p,)`` τ22 [N·m] (a new array).
    """
    r_ = np.ascontiguousarray(r, dtype=float)
    out = np.empty(r_.size)
    robust_term_into(r_, float(rho), float(epsilon) * float(phi), out)
    return out


def chattering_limit(alpha: float, rho: float, dt: float, m2_min_eig: float) -> float:
    r"""The smallest boundary layer εφ a controller sampled every Δt can realise (conventions §4).

    Inside the layer the loop gain is ρ²/(εφ): the closed loop :math:`M_2^*\dot r = \tau_{22}
    + \dots` becomes :math:`\dot r = -\tfrac{\rho^2}{\varepsilon\varphi} M_2^{*-1} r`, and a
    zero-order hold of period Δt maps :math:`r_{k+1} = (I - \Delta t \tfrac{\rho^2}
    {\varepsilon\varphi} M_2^{*-1}) r_k`, which is stable only while

    .. math::

        \varepsilon\varphi(t) > \frac{\rho^2 \Delta t}{2\, \lambda_{\min}(M_2^*)}.

    Below it r flips sign every sample: the term chatters between ±ρ. α does **not** enter:
    the motion law (36) applies :math:`T_{11}^{-1}\tau_{22}` and :math:`r = \alpha\dot{\tilde
    x}_2 + \dots` scales back by α (checked by a sampled simulation in the tests for α = ½, 2).
    conventions §4 prints :math:`\alpha\rho^2\Delta t/(2\lambda_{\min})`, which agrees only at
    α = 1; ``alpha`` is validated and kept in the signature for callers written against it.
    The optimal term's gain tightens the limit slightly, to
    :math:`\rho^2\Delta t / (2\lambda_{\min}(M_2^*) - \Delta t\,\lambda_{\max}(R^{-1}))`
    (in general :math:`\rho^2\Delta t/(\lambda_{\min}(M_2^*)(2 - \Delta t\,\lambda_{\max}
    (M_2^{*-1}R^{-1})))`, :func:`constrained_control.control.sampling.sampled_limit`, which
    ``epsilon = "auto"`` uses along the reference).
    The paper's arm (ρ = 11, Δt = 1 ms, λmin(M2*) = 1 kg·m²): 0.0605.

    Args:
        alpha: α > 0 of T11 = αI (does not change the limit, see above).
        rho: ρ ≥ 0 [N·m].
        dt: Control period Δt > 0 [s].
        m2_min_eig: λmin(M2*) > 0 over the motion [kg·m²].

    Returns:
        The limit on εφ(t) [N·m·rad/s].

    Raises:
        InvalidGains: ``condition="robust_parameter"`` on an invalid argument.
    """
    _positive("alpha", alpha)
    rho_ = _positive("rho", rho, allow_zero=True)
    dt_ = _positive("dt", dt)
    lam = _positive("m2_min_eig", m2_min_eig)
    return rho_ * rho_ * dt_ / (2.0 * lam)


@dataclass(frozen=True)
class RobustTerm:
    """The robust term (62) with its parameters, callable per control step.

    Attributes:
        rho: ρ ≥ 0, the bound (28) on ‖w‖ [N·m]; overridable per call.
        epsilon: ε > 0, the boundary-layer width (the paper: ε0 = 0.1) [N·m·rad/s].
        layer: The profile φ(t) (default: the paper's e^(−t)).

    Raises:
        InvalidGains: ``condition="robust_parameter"`` when ε ≤ 0 or ρ < 0 (or not finite).
    """

    rho: float
    epsilon: float
    layer: BoundaryLayer = field(default_factory=BoundaryLayer)

    def __post_init__(self) -> None:
        object.__setattr__(self, "rho", _positive("rho", self.rho, allow_zero=True))
        object.__setattr__(self, "epsilon", _positive("epsilon", self.epsilon))
        if not isinstance(self.layer, BoundaryLayer):
            raise InvalidGains(
                "boundary_layer",
                f"layer must be a BoundaryLayer, got {type(self.layer).__name__}",
            )

    def width(self, t: float) -> float:
        """The layer width εφ(t) [N·m·rad/s]."""
        return self.epsilon * self.layer.phi(t)

    def __call__(self, t: float, r: FloatArray, rho: float | None = None) -> FloatArray:
        """τ22 at time t (eq. 62).

        Args:
            t: Time [s].
            r: ``(p,)`` float array, the filtered error (eq. 25) [rad/s].
            rho: Optional per-step ρ ≥ 0 (an online bound); defaults to ``self.rho``.

        Returns:
            ``(p,)`` τ22 [N·m].

        Raises:
            InvalidGains: When the override ρ is negative or not finite.
        """
        if rho is None:
            rho = self.rho
        elif not rho >= 0.0 or rho == math.inf:
            raise InvalidGains(
                "robust_parameter", f"rho = {rho!r} is invalid; rho must be finite and ≥ 0"
            )
        return robust_term(r, rho, self.epsilon, self.layer.phi(t))
