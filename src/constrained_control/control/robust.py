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

**The inertia-weighted layer** (``metric = "inertia"``, conventions §4) is the same law in the
coordinates where the reduced inertia is the identity. With the Cholesky factor
:math:`M_2^* = L L^\top`, :math:`\hat r = L^\top r` and :math:`\hat w = L^{-1} w`:

.. math::

    \tau_{22}^* = L\,\hat\tau_{22}, \qquad \hat\tau_{22} = \begin{cases}
        -\hat\rho\, \hat r/\|\hat r\| & \hat\rho\|\hat r\| > \varepsilon\varphi \\
        -\hat\rho^2 \hat r/(\varepsilon\varphi) & \hat\rho\|\hat r\| \le \varepsilon\varphi
    \end{cases}
    \quad\text{i.e.}\quad
    \tau_{22}^* = -\frac{\hat\rho}{\max(\|r\|_{M}, \varepsilon\varphi/\hat\rho)}\,M_2^* r,

with :math:`\|r\|_M = \sqrt{r^\top M_2^* r}` and :math:`\hat\rho \ge \|w\|_{M^{-1}} =
\sqrt{w^\top M_2^{*-1} w}` (28) in the dual norm. Since :math:`r^\top\tau_{22} =
\hat r^\top\hat\tau_{22}` and :math:`r^\top w = \hat r^\top\hat w \le \|\hat r\|\,\hat\rho`,
Corless–Leitmann's argument holds word for word: :math:`r^\top(\tau_{22} + w) \le 0` outside the
layer and :math:`\le \varepsilon\varphi/4` inside, the term is continuous for φ > 0, and
:math:`\|\tau_{22}\|_{M^{-1}} \le \hat\rho`. Inside the layer it is the gain
:math:`(\hat\rho^2/\varepsilon\varphi)\,M_2^*`: the same bandwidth on every coordinate, where
the Euclidean layer's gain :math:`(\rho^2/\varepsilon\varphi)\,I` is what the lightest coordinate
admits, imposed on all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numba import njit
from numpy.typing import NDArray

from constrained_control.control.gains import InvalidGains

__all__ = [
    "METRIC_CODES",
    "BoundaryLayer",
    "LayerMetric",
    "RobustTerm",
    "chattering_limit",
    "robust_term",
]

FloatArray = NDArray[np.float64]
LayerKind = Literal["exponential", "constant", "exponential_floor"]
_KINDS = ("exponential", "constant", "exponential_floor")
#: The code of each boundary-layer kind in the compiled loop.
LAYER_CODES = {"constant": 0, "exponential": 1, "exponential_floor": 2}
LayerMetric = Literal["euclidean", "inertia"]
#: The code of each layer metric in the compiled loop (``ControllerConstants.flags[4]``).
METRIC_CODES = {"euclidean": 0, "inertia": 1}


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
def layer_gain(norm_r, rho, width):
    r"""The scalar g of τ22 = g r (or g M2* r): −ρ/‖r‖ outside the layer (ρ‖r‖ > εφ =
    ``width``), −ρ²/(εφ) inside, 0 at r = 0 or ρ = 0 (also at φ = 0); ‖r‖ in the layer's norm."""
    norm_mu = rho * norm_r
    if norm_mu > width:
        return -rho / norm_r
    if norm_mu == 0.0:
        return 0.0
    return -rho * rho / width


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
    gain = layer_gain(math.sqrt(rr), rho, width)
    for i in range(p):
        out[i] = gain * r[i]


@njit(cache=True, inline="always", error_model="numpy")
def robust_term_inertia_into(r, M2, rho, width, Mr, out):
    r"""The inertia-weighted robust term (module docstring) into ``out`` (p,):

    .. math::

        \tau_{22}^* = \begin{cases}
            -\hat\rho\, M_2^* r/\|r\|_M & \hat\rho\|r\|_M > \varepsilon\varphi \\
            -\hat\rho^2 M_2^* r/(\varepsilon\varphi) & \hat\rho\|r\|_M \le \varepsilon\varphi
        \end{cases}

    with :math:`\|r\|_M^2 = r^\top M_2^* r`, ``width`` = εφ(t), ρ̂ the bound on
    :math:`\|w\|_{M^{-1}}`; M2 (p, p) symmetric positive definite; ``Mr`` (p,) receives
    :math:`M_2^* r`. r = 0 (or ρ̂ = 0) gives 0, also at φ = 0.
    """
    p = r.shape[0]
    rr = 0.0
    for i in range(p):
        acc = 0.0
        for j in range(p):
            acc += M2[i, j] * r[j]
        Mr[i] = acc
        rr += r[i] * acc
    gain = layer_gain(math.sqrt(rr) if rr > 0.0 else 0.0, rho, width)
    for i in range(p):
        out[i] = gain * Mr[i]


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


def robust_term(
    r: FloatArray, rho: float, epsilon: float, phi: float, M2: FloatArray | None = None
) -> FloatArray:
    r"""The robust term τ22 of eq. (62) with μ = ρ r (with ``M2``: the inertia-weighted layer).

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
        M2: ``(p, p)`` M2*(q) [kg·m²] for the inertia-weighted layer (module docstring; ρ is
            then ρ̂, the bound on ‖w‖ in the M2*⁻¹ norm [N·m/√(kg·m²)]); None for (62).

    Returns:
        ``(p,)`` τ22 [N·m] (a new array).
    """
    r_ = np.ascontiguousarray(r, dtype=float)
    out = np.empty(r_.size)
    width = float(epsilon) * float(phi)
    if M2 is None:
        robust_term_into(r_, float(rho), width, out)
    else:
        M = np.ascontiguousarray(M2, dtype=float)
        robust_term_inertia_into(r_, M, float(rho), width, np.empty(r_.size), out)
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
        rho: ρ ≥ 0, the bound (28) on ‖w‖ [N·m]; overridable per call. With the inertia
            metric the loop converts it to ρ̂ = ρ √tr(M2*⁻¹) ≥ ‖w‖_{M⁻¹} (or bounds ρ̂ from the
            regressor directly, :func:`~constrained_control.control.bounds.regressor_bound`).
        epsilon: ε > 0, the boundary-layer width (the paper: ε0 = 0.1) [N·m·rad/s].
        layer: The profile φ(t) (default: the paper's e^(−t)).
        metric: ``"euclidean"`` (the paper's (62)) or ``"inertia"`` (the layer weighted by
            M2*, module docstring).

    Raises:
        InvalidGains: ``condition="robust_parameter"`` when ε ≤ 0 or ρ < 0 (or not finite),
            or on an unknown metric.
    """

    rho: float
    epsilon: float
    layer: BoundaryLayer = field(default_factory=BoundaryLayer)
    metric: LayerMetric = "euclidean"

    def __post_init__(self) -> None:
        object.__setattr__(self, "rho", _positive("rho", self.rho, allow_zero=True))
        object.__setattr__(self, "epsilon", _positive("epsilon", self.epsilon))
        if self.metric not in METRIC_CODES:
            raise InvalidGains(
                "robust_parameter",
                f"unknown layer metric {self.metric!r}; valid metrics: {', '.join(METRIC_CODES)}",
            )
        if not isinstance(self.layer, BoundaryLayer):
            raise InvalidGains(
                "boundary_layer",
                f"layer must be a BoundaryLayer, got {type(self.layer).__name__}",
            )

    def width(self, t: float) -> float:
        """The layer width εφ(t) [N·m·rad/s]."""
        return self.epsilon * self.layer.phi(t)

    def __call__(
        self, t: float, r: FloatArray, rho: float | None = None, M2: FloatArray | None = None
    ) -> FloatArray:
        """τ22 at time t (eq. 62).

        Args:
            t: Time [s].
            r: ``(p,)`` float array, the filtered error (eq. 25) [rad/s].
            rho: Optional per-step ρ ≥ 0 (an online bound); defaults to ``self.rho`` (for the
                inertia metric: ρ̂, the bound in the M2*⁻¹ norm).
            M2: ``(p, p)`` M2*(q), needed by the inertia metric (ignored by the Euclidean one).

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
        if self.metric == "inertia":
            if M2 is None:
                raise InvalidGains(
                    "robust_parameter",
                    'the inertia-weighted layer needs M2*: pass M2, or use metric = "euclidean"',
                )
            return robust_term(r, rho, self.epsilon, self.layer.phi(t), M2)
        return robust_term(r, rho, self.epsilon, self.layer.phi(t))
