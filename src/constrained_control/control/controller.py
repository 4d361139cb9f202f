r"""Composed controllers: (t, q, v, λ measured) → τ, on the **nominal** model only.

:class:`MnifController` is the paper's mixed optimal/robust force–motion law:

.. math::

    u_2^* = M_2^*(\ddot x_{2d} - \tfrac{1}{\alpha}\Gamma\dot{\tilde x}_2)
          + C_2^*(\dot x_{2d} - \tfrac{1}{\alpha}\Gamma\tilde x_2) + G_2^*
          + \tfrac{1}{\alpha}(\tau_{21} + \tau_{22}) \quad (36)

with r = α ẋ̃2 + Γ x̃2 (25), the optimal term τ21 = −R⁻¹ r (53) and the robust term τ22 (62);
the force loop (20) gives u1*; and since u* = Tᵀ τ with T = [[I, ∂Ω/∂q2], [0, I]] (7),
τ[q1] = u1*, τ[q2] = u2* − (∂Ω/∂q2)ᵀ u1*. The closed loop is M2* ṙ + C2* r = τ21 + τ22 + w
with w = α δ2, and V = ½ rᵀ M2* r + ½ x̃2ᵀ K x̃2 (42) is its Lyapunov function.

Baselines with the same interface: :class:`MnifController` with ``robust=None`` (the optimal
term alone) and :class:`ComputedTorqueController` (a PD on x̃2 plus the force feed-forward).

Each step calls :meth:`ReducedDynamics.compute` once at (q, v); the force feed-forward adds
one drift evaluation and one RNEA at the desired velocity, and one gravity evaluation at the
desired configuration Ω(x2d).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from .._fast import absmax
from ..reduced import ReducedDynamics, ReducedTerms, invert_small
from ..trajectory import TaskReference
from .bounds import RegressorBound
from .force import ForceLoop
from .gains import InvalidGains, RiccatiGains
from .robust import RobustTerm


class ChatteringWarning(UserWarning):
    """The boundary layer εφ(t) fell below what the sampled controller can realise."""


class ControlStep(NamedTuple):
    """One controller output.

    Attributes:
        tau: Joint torques (nv,) [N m].
        x2d: Desired position coordinates (p,).
        lam_d: Desired multipliers (m,) [N].
        V: Lyapunov value ½ rᵀ M2* r + ½ x̃2ᵀ K x̃2 [J] (nan for the computed-torque baseline).
        rho: The ρ used by the robust term [N m] (0 without it).
        width: The boundary-layer width εφ(t) (nan without a robust term).
    """

    tau: np.ndarray
    x2d: np.ndarray
    lam_d: np.ndarray
    V: float
    rho: float
    width: float


@dataclass(eq=False)
class _ForceFeedForward:
    """Computes M1* ẍ2d + C1*(x2, ẋ2d) ẋ2d + G1*(x2d) of eq. (20) with few Pinocchio calls."""

    dynamics: ReducedDynamics

    def compute(self, t: ReducedTerms, x2d: np.ndarray, xd2d: np.ndarray, xdd2d: np.ndarray):
        dyn = self.dynamics
        model, data = dyn.robot.model, dyn.data
        part = t.partition
        f = part.f_idx
        v_d = t.T2 @ xd2d
        gamma_d = dyn.constraint.compute_drift(data, t.q, v_d)
        a_d = t.T2 @ xdd2d
        a_d[f] -= t.J1inv @ gamma_d
        inertial = pin.rnea(model, data, t.q, v_d, a_d).take(f) - t.G1
        return inertial + self._gravity_at_desired(t, x2d)

    def _gravity_at_desired(self, t: ReducedTerms, x2d: np.ndarray) -> np.ndarray:
        """G1*(x2d) = G(Ω(x2d), x2d)[q1]: Newton for Ω(x2d), warm-started at the measured q1."""
        dyn = self.dynamics
        part = t.partition
        f = part.f_idx
        # first-order guess on the manifold, q1 += ∂Ω/∂q2 (x2d − x2), then Newton (chord-free)
        qd = t.q.copy()
        dx = x2d - t.x2
        qd[part.p_idx] = x2d
        qd[f] += t.T2.take(f, axis=0) @ dx
        cs = dyn.constraint
        for _ in range(4):
            phi, J = cs.compute_jacobian(qd)
            if absmax(phi) <= 1e-11:
                break
            qd[f] -= invert_small(J.take(f, axis=1)) @ phi
        else:
            qd = dyn.solve_omega(qd).q
        G = pin.computeGeneralizedGravity(dyn.robot.model, dyn.data, qd)
        return G.take(f)


def _assemble_torque(t: ReducedTerms, u1: np.ndarray, u2: np.ndarray) -> np.ndarray:
    """τ from u1* = τ[q1] and u2* = T2ᵀ τ: τ[q2] = u2* − (∂Ω/∂q2)ᵀ u1*."""
    part = t.partition
    tau = np.empty(t.v.size)
    f, p = part.f_idx, part.p_idx
    tau[f] = u1
    tau[p] = u2 - t.T2.take(f, axis=0).T @ u1
    return tau


@dataclass(eq=False)
class MnifController:
    """The paper's controller: optimal (53) + robust (62) motion law (36), force PI loop (20).

    Args:
        dynamics: The **nominal** reduced model (its partition is frozen at :meth:`reset`).
        reference: x2d(t) and λd(t).
        gains: Riccati gains (T11 = αI, T12 = Γ, R⁻¹, K).
        force_gain: Kλ of the force loop [1/s].
        robust: The robust term; None for the optimal term alone (a baseline).
        rate: Control rate [Hz] (the force integral's sample time is 1/rate).
        rho_bound: An online bound for ρ; None to use ``robust.rho``.
        name: A label for logs.

    Attributes:
        chattering_time: Time [s] at which εφ(t) fell below the sampled-stability limit
            α ρ² Δt / (2 λmin(M2*)) (DESIGN §4), or None.
    """

    dynamics: ReducedDynamics
    reference: TaskReference
    gains: RiccatiGains
    force_gain: float
    robust: RobustTerm | None = None
    rate: float = 1000.0
    rho_bound: RegressorBound | None = None
    name: str = "mnif"
    chattering_time: float | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise InvalidGains("rate", f"control rate must be > 0 Hz, got {self.rate}")
        p = self.dynamics.n - self.dynamics.m
        if self.gains.p != p:
            raise InvalidGains(
                "shape", f"gains are for p = {self.gains.p} position coordinates, the model has {p}"
            )
        self.dt = 1.0 / self.rate
        self.force = ForceLoop(self.force_gain, self.dynamics.m)
        self._ff = _ForceFeedForward(self.dynamics)
        self._GammaA = self.gains.T12 / self.gains.alpha
        self._m2_min = math.nan
        self._steps = 0

    def reset(self, q0: np.ndarray) -> None:
        """Zero the controller's state and freeze the partition chosen at q0."""
        dyn = self.dynamics
        dyn.freeze_partition(q0)
        self.force.reset()
        self.chattering_time = None
        self._steps = 0

    def step(self, t: float, q: np.ndarray, v: np.ndarray, lam: np.ndarray) -> ControlStep:
        """Torques for the measured state (q, v) and multipliers λ at time t [s]."""
        terms = self.dynamics.compute(q, v)
        ref = self.reference
        x2d, xd2d, xdd2d = ref.motion.sample(t)
        lam_d = ref.force.sample(t)
        g = self.gains
        alpha = g.alpha
        p_idx = terms.partition.p_idx
        xt = q.take(p_idx) - x2d
        xtd = v.take(p_idx) - xd2d
        GA = self._GammaA
        r = alpha * xtd + g.T12 @ xt
        tau2 = -(g.Rinv @ r)  # (53)
        rho, width = 0.0, math.nan
        a_cmd = xdd2d - GA @ xtd
        if self.robust is not None:
            rho = self.robust.rho
            if self.rho_bound is not None:
                qdd_cmd = terms.T2 @ a_cmd + terms.dT2 @ terms.xdot2
                model = self.dynamics.robot.model
                rho = self.rho_bound.compute(model, self.dynamics.data, q, v, qdd_cmd, terms.T2)
            width = self.robust.width(t)
            tau2 = tau2 + self.robust(t, r, rho)  # (62)
            self._check_chattering(t, terms.M2, rho, width)
        u2 = terms.M2 @ a_cmd + terms.C2 @ (xd2d - GA @ xt) + terms.G2 + tau2 / alpha  # (36)
        u1 = terms.J1.T @ self.force.update(lam_d, lam, self.dt)
        u1 = u1 + self._ff.compute(terms, x2d, xd2d, xdd2d)  # (20)
        V = 0.5 * float(r @ terms.M2 @ r) + 0.5 * float(xt @ g.K @ xt)
        self._steps += 1
        return ControlStep(_assemble_torque(terms, u1, u2), x2d, lam_d, V, rho, width)

    def _check_chattering(self, t: float, M2: np.ndarray, rho: float, width: float) -> None:
        """Warn (once) and record t when εφ(t) falls below ρ²Δt / (2 λmin(M2*)) (DESIGN §4)."""
        if self.chattering_time is not None:
            return
        if self._steps % 50 == 0 or not math.isfinite(self._m2_min):
            self._m2_min = float(M2[0, 0]) if M2.shape[0] == 1 else float(np.linalg.eigvalsh(M2)[0])
        limit = rho * rho * self.dt / (2.0 * self._m2_min)  # chattering_limit, unvalidated
        if width < limit:
            self.chattering_time = t
            warnings.warn(
                f"t = {t:.3f} s: the robust term's boundary layer eps*phi(t) = {width:.3g} fell "
                f"below the sampled-stability limit rho^2 dt / (2 lambda_min(M2*)) = {limit:.3g}: "
                "the sampled controller will chatter; use a constant or floored layer "
                '(e.g. layer = "constant") or a higher rate',
                ChatteringWarning,
                stacklevel=3,
            )


@dataclass(eq=False)
class ComputedTorqueController:
    """Baseline: computed torque with a PD on x̃2 and the force feed-forward (no integral).

    u2* = M2*(ẍ2d − Kd ẋ̃2 − Kp x̃2) + C2* ẋ2 + G2*, u1* = −J1ᵀ λd + feed-forward of (20).

    Args:
        dynamics: The nominal reduced model.
        reference: x2d(t) and λd(t).
        kp: Position gain [1/s²].
        kd: Velocity gain [1/s].
        rate: Control rate [Hz].
    """

    dynamics: ReducedDynamics
    reference: TaskReference
    kp: float = 100.0
    kd: float = 20.0
    rate: float = 1000.0
    name: str = "computed_torque"
    chattering_time: float | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        for what, value in (("kp", self.kp), ("kd", self.kd), ("rate", self.rate)):
            if not (math.isfinite(value) and value > 0):
                raise InvalidGains(what, f"computed-torque {what} must be > 0, got {value}")
        self._ff = _ForceFeedForward(self.dynamics)

    def reset(self, q0: np.ndarray) -> None:
        """Freeze the partition chosen at q0."""
        dyn = self.dynamics
        dyn.freeze_partition(q0)

    def step(self, t: float, q: np.ndarray, v: np.ndarray, lam: np.ndarray) -> ControlStep:
        """Torques for the measured state at time t [s] (λ is not used: feed-forward only)."""
        terms = self.dynamics.compute(q, v)
        x2d, xd2d, xdd2d = self.reference.motion.sample(t)
        lam_d = self.reference.force.sample(t)
        p_idx = terms.partition.p_idx
        xt = q.take(p_idx) - x2d
        xtd = v.take(p_idx) - xd2d
        u2 = terms.M2 @ (xdd2d - self.kd * xtd - self.kp * xt) + terms.C2 @ terms.xdot2 + terms.G2
        u1 = -(terms.J1.T @ lam_d) + self._ff.compute(terms, x2d, xd2d, xdd2d)
        return ControlStep(_assemble_torque(terms, u1, u2), x2d, lam_d, math.nan, 0.0, math.nan)


@dataclass(eq=False)
class OpenLoopController:
    """Open-loop torques τ(t) with the controller interface (for plant checks).

    Args:
        dynamics: A reduced model; only its partition is used (to log x2).
        torque: τ(t) (nv,) [N m].
    """

    dynamics: ReducedDynamics
    torque: Callable[[float], np.ndarray]
    name: str = "open_loop"
    chattering_time: float | None = field(default=None, init=False)

    def reset(self, q0: np.ndarray) -> None:
        """Freeze the partition chosen at q0."""
        dyn = self.dynamics
        dyn.freeze_partition(q0)
        self._m = dyn.m
        self._x2 = q0.take(dyn.partition.p_idx) if dyn.partition is not None else q0

    def step(self, t: float, q: np.ndarray, v: np.ndarray, lam: np.ndarray) -> ControlStep:
        """τ(t); x2d is reported as the current x2 (there is no reference)."""
        part = self.dynamics.partition
        assert part is not None
        tau = np.asarray(self.torque(t), dtype=float)
        return ControlStep(tau, q.take(part.p_idx), np.zeros(self._m), math.nan, 0.0, math.nan)


Controller = MnifController | ComputedTorqueController | OpenLoopController
