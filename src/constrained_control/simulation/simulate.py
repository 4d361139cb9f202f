"""The closed loop: a sampled controller (zero-order hold) driving the truth plant.

At each control tick t_k = k Δt (Δt = 1/rate) the controller reads (q, v, λ) — with optional
noise — and returns τ_k, held over [t_k, t_k+1) while the plant is integrated (fixed-step RK4
with ``substeps`` steps, or scipy's adaptive RK45). λ is the plant's contact force at the tick
under the previous command (what a force sensor reads). Drift from Φ = 0 is held by the
plant's Baumgarte term and/or a projection after each tick, and reported.

A run that diverges, leaves the manifold's regular region (projection fails) or meets a
singular partition stops with a status and a reason; the log up to that tick is kept.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from scipy.integrate import solve_ivp

from .._fast import absmax
from ..errors import (
    InfeasibleConstraint,
    InvalidSimulation,
    SingularPartition,
    StateError,
)
from .plant import MeasurementNoise, TruthPlant

DriftHandling = Literal["projection", "baumgarte", "both", "none"]
Integrator = Literal["rk4", "scipy"]


@dataclass(frozen=True)
class SimulationSettings:
    """How to run the loop.

    Attributes:
        duration: Simulated time [s].
        rate: Controller rate [Hz] (ZOH period 1/rate).
        substeps: RK4 steps per control period.
        integrator: "rk4" (fixed step) or "scipy" (RK45, rtol 1e-9).
        drift: "projection", "baumgarte" (set on the plant), "both" or "none".
        max_position_error: |x̃2|∞ beyond which the run is declared diverged [rad or m].
        max_torque: |τ|∞ beyond which the run is declared diverged [N m].
        projection_tolerance: Drift |Φ|∞ [m] above which (q, v) are projected back (with
            "projection" or "both"); also when |J v|∞ exceeds 1e-9.
    """

    duration: float = 10.0
    rate: float = 1000.0
    substeps: int = 1
    integrator: Integrator = "rk4"
    drift: DriftHandling = "both"
    max_position_error: float = 3.0
    max_torque: float = 1e4
    projection_tolerance: float = 1e-10

    def __post_init__(self) -> None:
        checks = [
            (self.duration > 0 and math.isfinite(self.duration), "duration must be > 0 s"),
            (self.rate > 0 and math.isfinite(self.rate), "rate must be > 0 Hz"),
            (self.substeps >= 1, "substeps must be >= 1"),
            (self.integrator in ("rk4", "scipy"), "integrator must be rk4 or scipy"),
            (
                self.drift in ("projection", "baumgarte", "both", "none"),
                "drift must be projection, baumgarte, both or none",
            ),
            (self.max_position_error > 0, "max_position_error must be > 0"),
            (self.max_torque > 0, "max_torque must be > 0"),
        ]
        for ok, problem in checks:
            if not ok:
                raise InvalidSimulation(f"[simulation] {problem}")

    @property
    def steps(self) -> int:
        """Number of control ticks."""
        return round(self.duration * self.rate)


@dataclass
class SimulationResult:
    """What a run produced (possibly cut short).

    Attributes:
        status: "ok", "diverged", "left_manifold", "singular_partition" or "interrupted".
        reason: One line saying why the run stopped early (empty when ok).
        log: Arrays by name, one row per control tick: ``t`` (k,), ``q``, ``v``, ``tau``
            (k, nv), ``x2``, ``x2d`` (k, p), ``lam``, ``lam_d``, ``phi`` (k, m), ``V``,
            ``rho``, ``width``, ``drift`` (k,).
        chattering_time: When the controller predicted chattering [s], or None.
        wall_time: Seconds of wall-clock time the run took.
        extra: ``projections`` (how many ticks needed a projection) and ``repartitions``
            (automatic re-partitions of the plant's projector).
    """

    status: str
    reason: str
    log: dict[str, np.ndarray]
    chattering_time: float | None
    wall_time: float
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when the run reached its duration."""
        return self.status == "ok"

    @property
    def sim_time(self) -> float:
        """Simulated seconds reached."""
        t = self.log["t"]
        return float(t[-1]) if t.size else 0.0


class _Log:
    def __init__(self, n: int, nv: int, p: int, m: int) -> None:
        self.k = 0
        self.arrays = {
            "t": np.zeros(n),
            "q": np.zeros((n, nv)),
            "v": np.zeros((n, nv)),
            "tau": np.zeros((n, nv)),
            "x2": np.zeros((n, p)),
            "x2d": np.zeros((n, p)),
            "lam": np.zeros((n, m)),
            "lam_d": np.zeros((n, m)),
            "phi": np.zeros((n, m)),
            "V": np.zeros(n),
            "rho": np.zeros(n),
            "width": np.zeros(n),
            "drift": np.zeros(n),
        }

    def trimmed(self) -> dict[str, np.ndarray]:
        return {k: a[: self.k].copy() for k, a in self.arrays.items()}


def simulate(
    plant: TruthPlant,
    controller: Any,
    q0: np.ndarray,
    v0: np.ndarray | None = None,
    settings: SimulationSettings | None = None,
    noise: MeasurementNoise | None = None,
    progress: Callable[[int, int], None] | None = None,
    on_tick: Callable[[float, np.ndarray, np.ndarray, np.ndarray], None] | None = None,
) -> SimulationResult:
    """Run the sampled closed loop from (q0, v0).

    Args:
        plant: The truth plant.
        controller: Anything with ``reset(q0)`` and ``step(t, q, v, lam) -> ControlStep``
            (:class:`~constrained_control.control.controller.MnifController` ...); its
            ``dynamics.partition`` names the position coordinates logged as x2.
        q0: Start configuration (nv,), put on the plant's manifold first.
        v0: Start velocity (nv,), projected on the tangent space (zero when omitted).
        settings: :class:`SimulationSettings`.
        noise: Measurement noise, or None.
        progress: Called as ``progress(k, steps)`` every 100 ticks.
        on_tick: Called as ``on_tick(t, q, lam, lam_d)`` at every tick (the live viewer).

    Returns:
        The :class:`SimulationResult` (never raises for a failing run: it reports it).
    """
    settings = settings or SimulationSettings()
    nv = plant.robot.nv
    q, v = plant.project(np.asarray(q0, float), np.zeros(nv) if v0 is None else np.asarray(v0))
    controller.reset(q)
    if noise is not None:
        noise.reset()
    part = controller.dynamics.partition
    p_idx = part.p_idx
    steps = settings.steps
    dt = 1.0 / settings.rate
    h = dt / settings.substeps
    project = settings.drift in ("projection", "both")
    log = _Log(steps, nv, p_idx.size, plant.m)
    A = log.arrays
    tau = np.zeros(nv)
    lam = plant.evaluate(0.0, q, v, tau).lam
    warm_up = getattr(controller, "warm_up", None)
    if warm_up is not None:
        warm_up(q, v, lam)  # one-time compilation (fast path) is not part of the run's time
    wall0 = time.perf_counter()
    status, reason = "ok", ""
    projections = 0
    ode_rhs = _make_rhs(plant)
    try:
        for k in range(steps):
            t = k * dt
            qm, vm, lm = (
                (q, v, lam) if noise is None or not noise.active else noise.apply(q, v, lam)
            )
            out = controller.step(t, qm, vm, lm)
            tau = out.tau
            row = log.k
            A["t"][row] = t
            A["q"][row] = q
            A["v"][row] = v
            A["tau"][row] = tau
            x2 = q.take(p_idx)
            A["x2"][row] = x2
            A["x2d"][row] = out.x2d
            A["lam"][row] = lam
            A["lam_d"][row] = out.lam_d
            A["V"][row] = out.V
            A["rho"][row] = out.rho
            A["width"][row] = out.width
            log.k += 1
            if on_tick is not None:
                on_tick(t, q, lam, out.lam_d)
            err = absmax(x2 - out.x2d)
            tmax = absmax(tau)
            if not (math.isfinite(err) and math.isfinite(tmax)):
                status, reason = "diverged", f"t = {t:.3f} s: non-finite state or torque"
                break
            if err > settings.max_position_error or tmax > settings.max_torque:
                status = "diverged"
                reason = (
                    f"t = {t:.3f} s: |x2 - x2d| = {err:.3g} (limit {settings.max_position_error:g})"
                    f", |tau| = {tmax:.3g} N m (limit {settings.max_torque:g}); "
                    "lower the gains or the uncertainty, or raise the control rate"
                )
                break
            if settings.integrator == "rk4":
                for j in range(settings.substeps):
                    q, v = _rk4(plant, t + j * h, q, v, tau, h)
            else:
                sol = solve_ivp(
                    ode_rhs,
                    (t, t + dt),
                    np.concatenate([q, v]),
                    args=(tau,),
                    rtol=1e-9,
                    atol=1e-11,
                    method="RK45",
                )
                if not sol.success:
                    status, reason = "diverged", f"t = {t:.3f} s: integrator failed ({sol.message})"
                    break
                q, v = sol.y[:nv, -1].copy(), sol.y[nv:, -1].copy()
            ev = plant.evaluate(t + dt, q, v, tau)
            drift = absmax(ev.phi)
            A["phi"][row] = ev.phi
            A["drift"][row] = drift
            if project and (drift > settings.projection_tolerance or ev.tangency > 1e-9):
                q, v = plant.project(q, v)
                ev = plant.evaluate(t + dt, q, v, tau)
                projections += 1
            lam = ev.lam
            if progress is not None and k % 100 == 0:
                progress(k, steps)
    except InfeasibleConstraint as exc:
        status, reason = "left_manifold", f"t = {A['t'][max(log.k - 1, 0)]:.3f} s: {exc}"
    except SingularPartition as exc:
        status, reason = "singular_partition", f"t = {A['t'][max(log.k - 1, 0)]:.3f} s: {exc}"
    except StateError as exc:
        status, reason = "diverged", f"t = {A['t'][max(log.k - 1, 0)]:.3f} s: {exc}"
    except KeyboardInterrupt:
        status, reason = "interrupted", f"interrupted at t = {A['t'][max(log.k - 1, 0)]:.3f} s"
    if progress is not None:
        progress(log.k, steps)
    return SimulationResult(
        status=status,
        reason=reason,
        log=log.trimmed(),
        chattering_time=getattr(controller, "chattering_time", None),
        wall_time=time.perf_counter() - wall0,
        extra={
            "repartitions": len(plant.projector.repartitions),
            "projections": projections,
        },
    )


def _rk4(
    plant: TruthPlant, t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray, h: float
) -> tuple[np.ndarray, np.ndarray]:
    """One classical Runge–Kutta step of (q̇, v̇) = (v, q̈(q, v, τ + p(t)))."""
    a1 = plant.evaluate(t, q, v, tau).qdd
    h2 = 0.5 * h
    q2, v2 = q + h2 * v, v + h2 * a1
    a2 = plant.evaluate(t + h2, q2, v2, tau).qdd
    q3, v3 = q + h2 * v2, v + h2 * a2
    a3 = plant.evaluate(t + h2, q3, v3, tau).qdd
    q4, v4 = q + h * v3, v + h * a3
    a4 = plant.evaluate(t + h, q4, v4, tau).qdd
    h6 = h / 6.0
    return (
        q + h6 * (v + 2.0 * (v2 + v3) + v4),
        v + h6 * (a1 + 2.0 * (a2 + a3) + a4),
    )


def _make_rhs(plant: TruthPlant) -> Callable[[float, np.ndarray, np.ndarray], np.ndarray]:
    nv = plant.robot.nv

    def rhs(t: float, y: np.ndarray, tau: np.ndarray) -> np.ndarray:
        q, v = y[:nv], y[nv:]
        return np.concatenate([v, plant.evaluate(t, q, v, tau).qdd])

    return rhs
