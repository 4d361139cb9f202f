r"""What a controller sampled every Δt can realise, read from the robot along the reference.

Inside the robust term's boundary layer the closed loop (conventions §4) is
:math:`M_2^*\dot r = -(R^{-1} + \tfrac{\rho^2}{\varepsilon\varphi} I)\, r + \dots`, and a
zero-order hold of period Δt maps
:math:`r_{k+1} = (I - \Delta t\, M_2^{*-1}(R^{-1} + \tfrac{\rho^2}{\varepsilon\varphi} I))\, r_k`.
With :math:`\beta = \lambda_{\max}(M_2^{*-1}R^{-1})` it is stable (no sign flip of r from one
sample to the next) while

.. math::

    \varepsilon\varphi(t) > \ell = \frac{\rho^2\,\Delta t}
        {\lambda_{\min}(M_2^*)\,(2 - \Delta t\,\beta)} ,

the sampled-stability limit (:func:`sampled_limit`; it is the limit of
:func:`~constrained_control.control.robust.chattering_limit`, ρ²Δt/(2λmin), tightened by the
optimal term's share Δt β ≪ 2). When Δt β ≥ 2 the optimal term alone is unstable at that
rate, and no layer helps.

``epsilon = "auto"`` (:func:`layer_floor`) walks the reference x2d(t) on the manifold
(q = Ω(x2d(t)), v = T2 ẋ2d, q̈ = T2 ẍ2d + Ṫ2 ẋ2d; ρ fixed or the regressor bound at those
states), takes the largest ℓ met and sets the layer's floor to :data:`EPSILON_MARGIN` = 2
times it. At κ times the limit the sampled map's eigenvalues inside the layer are at least
1 − Δtβ − (2 − Δtβ)/κ: κ = 1 is the edge (−1); at κ = 2 they lie in [−Δtβ/2, 1), so r
decays and any sign flip between samples shrinks at least 2/(Δtβ) times per sample (100 at
1 kHz for β = 20 /s), with room for ρ and λmin of the actual run to differ from the
reference's by √2 and 2.

The price of the floor is the layer's width: inside it the robust term is a gain ρ²/ε, and
Corless–Leitmann's argument bounds ‖r‖ only to ε/ρ, hence ‖x̃2‖ to ε/(ρ λmin(sym Γ)). ℓ scales
with 1/λmin(M2*), so one light coordinate (a wrist whose inertia is 1e-4 kg m²) forces a thick
layer on every coordinate. :func:`light_coordinates` names the fewest (≤ 3) position
coordinates whose locking would thin the layer :data:`LIGHT_RATIO` = 10 times or more; they are
*too light to control at the rate* (:meth:`LayerFloor.too_light`, a
:class:`LightCoordinateWarning`) when the bound on ‖x̃2‖ the layer leaves exceeds the run's own
divergence limit ``[simulation] max_position_error``: the robust term then guarantees nothing.
The warning states the trade-off in numbers: a higher rate (ℓ ∝ Δt), locking those joints (the
M2* of the locked robot is the principal submatrix without them: T2's other columns are
unchanged), the inertia-weighted layer, or the wide layer.

**The inertia-weighted layer** (``metric = "inertia"``,
:mod:`~constrained_control.control.robust`) is the Euclidean layer in the coordinates
:math:`\hat r = L^\top r` where M2* = L Lᵀ is the identity; there the closed loop inside the
layer is :math:`\dot{\hat r} = -(\hat R^{-1} + \tfrac{\hat\rho^2}{\varepsilon\varphi} I)\hat r`
with :math:`\hat R^{-1} = L^{-1}R^{-1}L^{-\top}` (the same eigenvalues as M2*⁻¹R⁻¹), so the
limit is the one above with λmin = 1 and ρ̂ (the bound on ‖w‖ in the M2*⁻¹ norm):

.. math:: \hat\ell = \frac{\hat\rho^2\,\Delta t}{2 - \Delta t\,\beta}.

At κ times it the gain inside the layer is :math:`(2 - \Delta t\beta)/(\kappa\Delta t)\,M_2^*`
(≈ 1000 M2* /s at 1 kHz, κ = 2) on every coordinate, where the Euclidean layer's is
:math:`\lambda_{\min}(M_2^*)(2 - \Delta t\beta)/(\kappa\Delta t)\,I`: the lightest
coordinate's gain imposed on all. No coordinate is then too light (:func:`light_coordinates`
returns None): a light coordinate only carries less of ρ̂.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.linalg

from ..errors import InvalidGains
from .bounds import inertia_weighted_rho

if TYPE_CHECKING:
    from ..reduced import ReducedDynamics
    from ..trajectory import TaskReference
    from .bounds import RegressorBound
    from .robust import RobustTerm

__all__ = [
    "EPSILON_MARGIN",
    "LIGHT_RATIO",
    "LayerFloor",
    "LightCoordinateWarning",
    "LightCoordinates",
    "ReferenceWalk",
    "SampledStabilityWarning",
    "chattering_advice",
    "chattering_remedies",
    "layer_floor",
    "light_coordinates",
    "optimal_term_advice",
    "sampled_limit",
    "walk_reference",
]

#: Factor of the automatic layer over the largest sampled-stability limit on the reference.
EPSILON_MARGIN = 2.0
#: A set of coordinates is "too light" when locking it would thin the layer this many times.
LIGHT_RATIO = 10.0
#: Samples of the reference walked by :func:`walk_reference` (as ``check_reference``).
SAMPLES = 200
#: Most coordinates named as one light set.
MAX_LIGHT = 3
#: The automatic width when ρ = 0 along the whole reference (the robust term is then zero).
ZERO_RHO_WIDTH = 1.0


class SampledStabilityWarning(UserWarning):
    """The optimal term alone is unstable at the control rate (Δt λmax(M2*⁻¹R⁻¹) ≥ 2)."""


class LightCoordinateWarning(UserWarning):
    """Position coordinates so light that they set a thick boundary layer for all the others."""


def sampled_limit(rho: float, dt: float, lambda_min: float, beta: float = 0.0) -> float:
    r"""The smallest layer εφ a loop sampled every Δt realises (module docstring).

    .. math:: \ell = \frac{\rho^2\Delta t}{\lambda_{\min}(M_2^*)\,(2 - \Delta t\,\beta)}

    Args:
        rho: ρ ≥ 0 [N m].
        dt: Control period Δt > 0 [s].
        lambda_min: λmin(M2*) > 0 [kg m²].
        beta: λmax(M2*⁻¹R⁻¹) ≥ 0 [1/s], the optimal term's bandwidth (0: the robust term alone,
            ρ²Δt/(2λmin) of :func:`~constrained_control.control.robust.chattering_limit`).

    Returns:
        ℓ [N m rad/s]; inf when Δt β ≥ 2 (the optimal term alone is unstable) or λmin ≤ 0.
    """
    room = 2.0 - dt * beta
    if not (room > 0.0 and lambda_min > 0.0):
        return math.inf
    return rho * rho * dt / (lambda_min * room)


@dataclass(frozen=True, eq=False)
class ReferenceWalk:
    """The reduced inertia, ρ and the optimal term's bandwidth along x2d(t).

    Attributes:
        times: (k,) sample times [s].
        M2: (k, p, p) M2*(Ω(x2d(t))) [kg m²].
        rho: (k,) ρ at the reference state [N m] (fixed, or the regressor bound there).
        beta: (k,) λmax(M2*⁻¹R⁻¹) [1/s].
        Rinv: (p, p) the optimal term's gain R⁻¹.
        dt: The control period [s].
        names: The position coordinates' joint names (p,).
        metric: The layer's metric; for ``"inertia"`` ``rho`` is ρ̂, the bound on ‖w‖ in the
            M2*⁻¹ norm [N m/√(kg m²)].
    """

    times: np.ndarray
    M2: np.ndarray
    rho: np.ndarray
    beta: np.ndarray
    Rinv: np.ndarray
    dt: float
    names: tuple[str, ...]
    metric: str = "euclidean"

    def __repr__(self) -> str:
        return (
            f"ReferenceWalk({len(self.times)} samples over {self.times[-1]:g} s, "
            f"p = {len(self.names)}, dt = {self.dt:g} s)"
        )

    @property
    def lambda_min(self) -> np.ndarray:
        """(k,) λmin(M2*) along the reference [kg m²]."""
        return np.array([np.linalg.eigvalsh(M)[0] for M in self.M2])

    def limits(self, keep: Sequence[int] | None = None) -> np.ndarray:
        """(k,) the sampled limit ℓ along the reference; with ``keep``, of the robot whose
        other position coordinates are locked (M2* and R⁻¹ restricted to ``keep``)."""
        out = np.empty(len(self.times))
        for i, M in enumerate(self.M2):
            if self.metric == "inertia":  # λmin = 1 where M2* = I (module docstring)
                if keep is not None:
                    raise ValueError("locking applies to the Euclidean layer only")
                out[i] = sampled_limit(float(self.rho[i]), self.dt, 1.0, float(self.beta[i]))
                continue
            if keep is None:
                lam, beta = float(np.linalg.eigvalsh(M)[0]), float(self.beta[i])
            else:
                idx = np.asarray(keep, dtype=int)
                Mk = M[np.ix_(idx, idx)]
                lam = float(np.linalg.eigvalsh(Mk)[0])
                beta = _bandwidth(self.Rinv[np.ix_(idx, idx)], Mk)
            out[i] = sampled_limit(float(self.rho[i]), self.dt, lam, beta)
        return out


def _bandwidth(Rinv: np.ndarray, M2: np.ndarray) -> float:
    """λmax(M2*⁻¹R⁻¹), the largest generalized eigenvalue of (R⁻¹, M2*)."""
    sym = 0.5 * (Rinv + Rinv.T)
    return float(scipy.linalg.eigh(sym, 0.5 * (M2 + M2.T), eigvals_only=True)[-1])


def walk_reference(
    dynamics: ReducedDynamics,
    reference: TaskReference,
    q0: np.ndarray,
    duration: float,
    rate: float,
    Rinv: np.ndarray,
    rho: float,
    bound: RegressorBound | None = None,
    samples: int = SAMPLES,
    metric: str = "euclidean",
) -> ReferenceWalk:
    """Follow Ω(x2d(t)) over the run and read M2*, ρ and λmax(M2*⁻¹R⁻¹) there.

    Args:
        dynamics: The nominal reduced model (its partition fixed).
        reference: x2d(t).
        q0: The start configuration (the first Newton guess).
        duration: The run's length [s].
        rate: The control rate [Hz].
        Rinv: (p, p) R⁻¹ of the optimal term.
        rho: ρ [N m] when fixed (ignored with ``bound``).
        bound: The online bound of ``rho = "bounds"``, evaluated at (q, T2 ẋ2d, T2 ẍ2d + Ṫ2 ẋ2d).
        samples: Number of equally spaced times in [0, duration].
        metric: The layer's metric: ``"inertia"`` reads ρ̂, the bound in the M2*⁻¹ norm
            (:func:`~constrained_control.control.bounds.inertia_weighted_bound`, or
            ρ √tr(M2*⁻¹) for a fixed ρ).

    Returns:
        The :class:`ReferenceWalk`.
    """
    part = dynamics.ensure_partition(q0)
    model = dynamics.robot.model
    data = model.createData()
    q = np.array(q0, dtype=float)
    times = np.linspace(0.0, float(duration), int(samples))
    M2s, rhos, betas = [], [], []
    Rinv = np.asarray(Rinv, dtype=float)
    for t in times:
        s = reference.motion.sample(float(t))
        q[list(part.position)] = s.x
        q = dynamics.solve_omega(q).q
        T2 = dynamics.compute(q).T2
        v = T2 @ s.xd
        terms = dynamics.compute(q, v)
        M2 = 0.5 * (terms.M2 + terms.M2.T)
        M2s.append(M2)
        betas.append(_bandwidth(Rinv, M2))
        inertia = metric == "inertia"
        if bound is not None:
            qdd = terms.T2 @ s.xdd + terms.dT2 @ s.xd
            rhos.append(bound.compute(model, data, q, v, qdd, terms.T2, M2 if inertia else None))
        elif inertia:
            p = M2.shape[0]
            rhos.append(float(inertia_weighted_rho(float(rho), M2, np.zeros((p, p)), np.zeros(p))))
        else:
            rhos.append(float(rho))
    return ReferenceWalk(
        times,
        np.array(M2s),
        np.array(rhos),
        np.array(betas),
        Rinv,
        1.0 / float(rate),
        tuple(part.position_names),
        metric,
    )


@dataclass(frozen=True)
class LightCoordinates:
    """Position coordinates too light for the rate: locking them thins the layer ``ratio``×.

    Attributes:
        names: Their joint names.
        lambda_min: λmin(M2*) along the reference, with them [kg m²].
        lambda_without: λmin(M2*) along the reference without them [kg m²].
        limit_without: The largest sampled limit without them [N m rad/s].
        ratio: The largest limit with them over the largest without them.
    """

    names: tuple[str, ...]
    lambda_min: float
    lambda_without: float
    limit_without: float
    ratio: float


def light_coordinates(walk: ReferenceWalk, ratio: float = LIGHT_RATIO) -> LightCoordinates | None:
    """The fewest (≤ 3) position coordinates whose locking thins the layer ≥ ``ratio`` times.

    At the sample of the largest limit, the k lightest eigenvectors of M2* name the k
    coordinates that carry most of them (k = 1, 2, 3 in turn); the limit along the whole
    reference is recomputed with those coordinates locked (M2* and R⁻¹ without their rows and
    columns, ρ unchanged) and compared with the limit as it is.

    Returns:
        The first set that qualifies, or None (also when fewer than 2 coordinates move).
    """
    p = len(walk.names)
    if walk.metric == "inertia":  # no coordinate sets the layer for the others
        return None
    limits = walk.limits()
    worst = float(limits.max())
    if p < 2 or not math.isfinite(worst):
        return None
    k_star = int(np.argmax(limits))
    _, V = np.linalg.eigh(walk.M2[k_star])
    lam = float(walk.lambda_min.min())
    for k in range(1, min(MAX_LIGHT, p - 1) + 1):
        weight = np.sum(V[:, :k] ** 2, axis=1)
        light = sorted(int(i) for i in np.argsort(-weight)[:k])
        keep = [i for i in range(p) if i not in light]
        without = float(walk.limits(keep).max())
        if without > 0.0 and worst / without >= ratio:
            lam_without = min(float(np.linalg.eigvalsh(M[np.ix_(keep, keep)])[0]) for M in walk.M2)
            return LightCoordinates(
                tuple(walk.names[i] for i in light), lam, lam_without, without, worst / without
            )
    return None


@dataclass(frozen=True)
class LayerFloor:
    """The automatic boundary layer: ``margin`` times the largest sampled limit on the reference.

    Attributes:
        width: The floor of the layer's width εφ [N m rad/s] (ε itself for a constant layer).
        margin: Its factor over ``limit`` (:data:`EPSILON_MARGIN`).
        limit: The largest sampled-stability limit met along the reference [N m rad/s].
        time: When it is met [s].
        rho: ρ there [N m].
        lambda_min: λmin(M2*) there [kg m²].
        beta: λmax(M2*⁻¹R⁻¹) there [1/s].
        rate: The control rate [Hz].
        gamma_min: λmin(sym Γ) [1/s] of the filter r = αẋ̃2 + Γx̃2 (inf when not given).
        light: The coordinates too light for this rate, or None.
        metric: The layer's metric. For ``"inertia"``, ``rho`` is ρ̂ [N m/√(kg m²)],
            ``lambda_min`` the smallest λmin(M2*) along the reference, and the limit ρ̂²Δt/(2 −
            Δtβ).
    """

    width: float
    margin: float
    limit: float
    time: float
    rho: float
    lambda_min: float
    beta: float
    rate: float
    gamma_min: float = math.inf
    light: LightCoordinates | None = None
    metric: str = "euclidean"

    def r_bound(self, width: float | None = None) -> float:
        """Corless–Leitmann's ultimate bound on ‖r‖ inside a layer of ``width`` (this one's by
        default): ε/ρ [rad/s] (0 when ρ = 0). For the inertia metric the bound ε/ρ̂ is on
        ‖r‖_M = √(rᵀM2*r); in the Euclidean norm it is ε/(ρ̂ √λmin(M2*)) at worst (a light
        coordinate's share; a heavy one's is √(λmin/λ) times smaller)."""
        w = self.width if width is None else width
        if not self.rho > 0.0:
            return 0.0
        if self.metric == "inertia":
            return w / (self.rho * math.sqrt(self.lambda_min))
        return w / self.rho

    def position_bound(self, width: float | None = None) -> float:
        """The bound it gives on ‖x̃2‖: ‖r‖ ≤ R and dx̃2/dt = (r − Γx̃2)/α give
        ‖x̃2‖ ≤ R / λmin(sym Γ) [rad or m]."""
        return self.r_bound(width) / self.gamma_min if self.gamma_min > 0.0 else math.inf

    def too_light(self, max_position_error: float) -> bool:
        """Whether to warn: light coordinates set a layer whose bound on ‖x̃2‖ exceeds the run's
        divergence limit (``[simulation] max_position_error``): the robust term then guarantees
        nothing on this robot at this rate."""
        return self.light is not None and self.position_bound() > max_position_error

    def describe(self) -> dict[str, Any]:
        """A JSON-friendly summary (``metrics.json``'s ``run.layer_auto``)."""
        out: dict[str, Any] = {
            "epsilon": "auto",
            "metric": self.metric,
            "width": self.width,
            "margin": self.margin,
            "sampled_limit": self.limit,
            "at_time_s": self.time,
            "rho": self.rho,
            "lambda_min_M2": self.lambda_min,
            "optimal_bandwidth": self.beta,
            "r_bound": self.r_bound(),
            "position_bound": self.position_bound(),
        }
        if self.light is not None:
            out["light_coordinates"] = list(self.light.names)
            out["lambda_min_without"] = self.light.lambda_without
            out["width_without"] = self.margin * self.light.limit_without
            out["position_bound_without"] = self.position_bound(out["width_without"])
        return out

    def light_warning(self, max_position_error: float) -> str:
        """The one-line warning naming the light coordinates and the trade-off (needs light)."""
        light = self.light
        assert light is not None
        names = ", ".join(light.names)
        verb = "is" if len(light.names) == 1 else "are"
        return (
            f"{names} {verb} too light to control at {self.rate:g} Hz: lambda_min(M2*) = "
            f"{light.lambda_min:.3g} kg m^2 along the reference ({light.lambda_without:.3g} "
            f"without {names}), so the boundary layer must be eps = {self.width:.3g} "
            f"({self.margin:g} x the sampled limit rho^2 dt / (lambda_min (2 - dt beta)) = "
            f"{self.limit:.3g} at t = {self.time:.2f} s, rho = {self.rho:.3g} N m), and the "
            f"robust term holds |r| only to eps/rho = {self.r_bound():.3g} rad/s, |x2 - x2d| to "
            f"{self.position_bound():.3g} (> max_position_error = {max_position_error:g}): "
            f"it guarantees nothing here. What would help: {self.light_remedies()}, or keep this "
            "wide layer (the optimal term alone then holds the error)"
        )

    def light_remedies(self) -> str:
        """What would thin a layer the light coordinates force (needs light): locking them,
        with the layer and bound that gives, or the rate that gives the same layer."""
        light = self.light
        assert light is not None
        names = ", ".join(light.names)
        thin = self.margin * light.limit_without
        locked = ", ".join(f'"{n}"' for n in light.names)
        return (
            f"lock {names} ([robot] locked_joints = [{locked}]: eps = {thin:.3g}, |x2 - x2d| <= "
            f"{self.position_bound(thin):.3g}), or a rate of {self.rate * light.ratio:.3g} Hz "
            f'(the same eps = {thin:.3g}), or [controller.robust] metric = "inertia" (a layer '
            f"weighted by M2*: a light coordinate no longer thickens it for the others)"
        )

    def poor_tracking_hint(self) -> str:
        """Why a run on this layer may track poorly, and what would help (needs light)."""
        light = self.light
        assert light is not None
        names = ", ".join(light.names)
        return (
            f'epsilon = "auto" set a wide boundary layer, eps = {self.width:.3g} (|x2 - x2d| <= '
            f"{self.position_bound():.3g} guaranteed), because {names} "
            f"{'is' if len(light.names) == 1 else 'are'} light (lambda_min(M2*) = "
            f"{light.lambda_min:.3g} kg m^2 along the reference, {light.lambda_without:.3g} "
            f"without): {self.light_remedies()}"
        )


def layer_floor(
    walk: ReferenceWalk,
    rate: float,
    margin: float = EPSILON_MARGIN,
    gamma: np.ndarray | None = None,
) -> LayerFloor:
    """The automatic layer of ``epsilon = "auto"`` from a walk of the reference.

    Args:
        walk: The reference walk.
        rate: The control rate [Hz].
        margin: The layer's factor over the largest limit.
        gamma: Γ = T12 (p, p), for the bound on ‖x̃2‖ (None: no bound).

    Raises:
        InvalidGains: ``condition="sampled_stability"`` when the optimal term alone is unstable
            somewhere on the reference (Δt λmax(M2*⁻¹R⁻¹) ≥ 2: no layer is wide enough).
    """
    limits = walk.limits()
    k = int(np.argmax(limits))
    limit = float(limits[k])
    if walk.metric == "inertia":
        lam = float(walk.lambda_min.min())
    else:
        lam = float(np.linalg.eigvalsh(walk.M2[k])[0])
    if not math.isfinite(limit):
        raise InvalidGains(
            "sampled_stability",
            f"no boundary layer is wide enough at t = {walk.times[k]:.2f} s: the optimal term "
            f"alone is unstable at {rate:g} Hz (dt lambda_max(M2*^-1 R^-1) = "
            f"{walk.beta[k] * walk.dt:.3g} >= 2); lower R^-1 or raise the rate",
        )
    gamma_min = math.inf
    if gamma is not None:
        G = np.asarray(gamma, dtype=float)
        gamma_min = float(np.linalg.eigvalsh(0.5 * (G + G.T))[0])
    # ρ = 0 on the whole reference (no [plant] box, no disturbance bound): the robust term is
    # zero whatever ε, so any positive width is exact; 1 keeps the number readable.
    width = margin * limit if limit > 0.0 else ZERO_RHO_WIDTH
    return LayerFloor(
        width=width,
        margin=margin,
        limit=limit,
        time=float(walk.times[k]),
        rho=float(walk.rho[k]),
        lambda_min=lam,
        beta=float(walk.beta[k]),
        rate=float(rate),
        gamma_min=gamma_min,
        light=light_coordinates(walk),
        metric=walk.metric,
    )


def optimal_term_advice(walk: ReferenceWalk, rate: float, rinv_form: str, bandwidth: float) -> str:
    """The one-line message when the optimal term alone is unstable at the rate ('' if not).

    Args:
        walk: The reference walk.
        rate: The control rate [Hz].
        rinv_form: How R⁻¹ was given: ``"inertia"`` (bandwidth × M2*(q0)), ``"weights"``
            (Q, R) or ``"given"`` (a number, list or matrix).
        bandwidth: ``[controller] bandwidth`` [1/s] (used with ``"inertia"``).
    """
    dt = 1.0 / rate
    k = int(np.argmax(walk.beta))
    x = float(walk.beta[k]) * dt
    if x < 2.0:
        return ""
    name = walk.names[int(np.argmin(np.diag(walk.M2[k])))]
    head = (
        f"the optimal term alone is unstable at {rate:g} Hz: dt lambda_max(M2*^-1 R^-1) = "
        f"{x:.3g} >= 2 at t = {walk.times[k]:.2f} s (lambda_min(M2*) = "
        f"{float(np.linalg.eigvalsh(walk.M2[k])[0]):.3g} kg m^2, the lightest coordinate "
        f"{name}), so every sample overshoots; "
    )
    faster = f"raise [controller] rate above {rate * x / 2.0:.3g} Hz"
    if rinv_form == "inertia":
        fix = (
            f"lower [controller] bandwidth below {bandwidth * 2.0 / x:.3g} 1/s (now {bandwidth:g})"
        )
    elif rinv_form == "weights":
        fix = f'raise R (R^-1 is {x / 2.0:.3g} x too stiff) or use Rinv = "inertia"'
    else:
        fix = (
            f'use Rinv = "inertia" (R^-1 = bandwidth x M2*(q0), stable for bandwidth < '
            f"{2.0 * rate:g} 1/s) or scale Rinv down by {x / 2.0:.3g}x or more"
        )
    return head + fix + ", or " + faster


def chattering_advice(
    robust: RobustTerm,
    rate: float,
    width: float,
    limit: float,
    M2: np.ndarray | None,
    names: Sequence[str],
    auto: LayerFloor | None = None,
    margin: float = EPSILON_MARGIN,
) -> str:
    """``"what would help: "`` and the :func:`chattering_remedies`, joined (one line)."""
    remedies = chattering_remedies(robust, rate, width, limit, M2, names, auto, margin)
    return "what would help: " + "; ".join(remedies)


def chattering_remedies(
    robust: RobustTerm,
    rate: float,
    width: float,
    limit: float,
    M2: np.ndarray | None,
    names: Sequence[str],
    auto: LayerFloor | None = None,
    margin: float = EPSILON_MARGIN,
) -> list[str]:
    """What would stop a predicted chattering, for this controller's own settings.

    Never proposes what is already set: the layer kind in use, ``epsilon = "auto"`` when the
    layer is automatic, a rate for a layer that shrinks to zero (no rate keeps up with it).

    Args:
        robust: The robust term (its ε and layer).
        rate: The control rate [Hz].
        width: εφ(t) when the limit was crossed.
        limit: The sampled limit ρ²Δt/(2 λmin(M2*)) then.
        M2: M2* then (p, p), to name a light coordinate; None to skip that remedy.
        names: The position coordinates' joint names.
        auto: The automatic layer when ``epsilon = "auto"`` set it.
        margin: The factor over the limit the remedies aim for.

    Returns:
        The remedies, each one clause naming the setting and the value it needs.
    """
    need = margin * limit
    eps = robust.epsilon
    kind = robust.layer.kind
    helps: list[str] = []
    if kind == "exponential":
        if need <= eps:
            helps.append(
                f'a floor under the shrinking layer: layer = "exponential_floor" with floor '
                f">= {need / eps:.3g}"
            )
        helps.append(
            f'layer = "constant" with epsilon >= {need:.3g} (or epsilon = "auto", which sets '
            "it from the robot)"
        )
    elif kind == "exponential_floor":
        floor = robust.layer.floor
        if auto is not None:
            helps.append(
                f"raise [controller.robust] epsilon_margin to {auto.margin * need / width:.3g} "
                f"(now {auto.margin:g}: the run met a limit {limit:.3g} above the reference's "
                f"{auto.limit:.3g})"
            )
        elif need <= eps:
            helps.append(f"raise the layer's floor to >= {need / eps:.3g} (now {floor:g})")
        else:
            helps.append(f"raise epsilon to >= {need / floor:.3g} (now {eps:g}, floor {floor:g})")
    else:  # constant
        if auto is not None:
            helps.append(
                f"raise [controller.robust] epsilon_margin to {auto.margin * need / width:.3g} "
                f"(now {auto.margin:g}: the run met a limit {limit:.3g} above the reference's "
                f"{auto.limit:.3g})"
            )
        else:
            helps.append(f'epsilon >= {need:.3g} (now {eps:g}; or epsilon = "auto")')
    if kind != "exponential" and width > 0.0:
        helps.append(f"a rate of {rate * need / width:.3g} Hz or more (now {rate:g})")
    if M2 is not None and M2.shape[0] >= 2:
        w, V = np.linalg.eigh(0.5 * (M2 + M2.T))
        j = int(np.argmax(np.abs(V[:, 0])))
        keep = [i for i in range(M2.shape[0]) if i != j]
        lam_without = float(np.linalg.eigvalsh(M2[np.ix_(keep, keep)])[0])
        if lam_without >= 2.0 * float(w[0]) and robust.metric == "euclidean":
            helps.append(
                f"locking {names[j]} (lambda_min(M2*) = {w[0]:.3g} kg m^2 with it, "
                f"{lam_without:.3g} without: a {lam_without / w[0]:.3g} x thinner layer)"
            )
            helps.append(
                f'[controller.robust] metric = "inertia" (a layer weighted by M2*, which '
                f"{names[j]} no longer thickens for the others)"
            )
    return helps
