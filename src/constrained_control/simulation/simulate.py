"""The closed loop: a sampled controller (zero-order hold) driving the truth plant.

At each control tick t_k = k Δt (Δt = 1/rate) the controller reads (q, v, λ) — with optional
noise — and returns τ_k, held over [t_k, t_k+1) while the plant is integrated (fixed-step RK4
with ``substeps`` steps, or scipy's adaptive RK45). λ is the plant's contact force at the tick
under the previous command (what a force sensor reads). Drift from Φ = 0 is held by the
plant's Baumgarte term and/or a projection after each tick, and reported.

A run that diverges, leaves the manifold's regular region (projection fails), meets a
singular partition or loses a one-sided contact (the plant's multiplier on a unilateral row
would pull) stops with a status and a reason; the log up to that tick is kept. A run that
reaches its duration is then judged (:func:`~constrained_control.simulation.outcome.assess`):
``joint_limit`` when q left the URDF's position limits, ``poor_tracking`` when its errors over
the last 20 % exceed the tolerance, else ``ok``; drive saturation and joint velocities above
their limits are warnings (``extra["warnings"]``). The table of statuses and their precedence
is in :mod:`~constrained_control.simulation.outcome`.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

from ..compiled import bind
from ..errors import (
    ConstrainedControlError,
    InfeasibleConstraint,
    InvalidSimulation,
    SingularPartition,
    StateError,
)
from ..layout import KERNEL
from .outcome import (
    COMPLETED,
    CONTACT_KEY,
    DEFAULT_FORCE_TOLERANCE,
    DEFAULT_POSITION_TOLERANCE,
    assess,
    contact_reason,
    limit_log,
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
        position_tolerance: Largest ‖x2 − x2d‖ over the last 20 % of an ``ok`` run [rad or m]
            (beyond it: ``poor_tracking``).
        force_tolerance: Largest ‖λ − λd‖ over the last 20 % of an ``ok`` run [N].
    """

    duration: float = 10.0
    rate: float = 1000.0
    substeps: int = 1
    integrator: Integrator = "rk4"
    drift: DriftHandling = "both"
    max_position_error: float = 3.0
    max_torque: float = 1e4
    projection_tolerance: float = 1e-10
    position_tolerance: float = DEFAULT_POSITION_TOLERANCE
    force_tolerance: float = DEFAULT_FORCE_TOLERANCE

    def __post_init__(self) -> None:
        numbers = ("duration", "rate", "max_position_error", "max_torque", "position_tolerance")
        for name in (*numbers, "projection_tolerance", "force_tolerance", "substeps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise InvalidSimulation(
                    f"[simulation] {name} must be a number, got {type(value).__name__}"
                )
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
            (
                self.position_tolerance > 0 and self.force_tolerance > 0,
                "tolerance position and force must be > 0",
            ),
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
        status: "ok", "poor_tracking", "joint_limit", "contact_lost", "diverged",
            "left_manifold", "singular_partition" or "interrupted"
            (:mod:`~constrained_control.simulation.outcome`: meanings and precedence).
        reason: One line saying why the status is not ok (empty when ok).
        log: Arrays by name, one row per control tick: ``t`` (k,), ``q``, ``v``, ``tau``
            (the commanded torque) (k, nv), ``x2``, ``x2d`` (k, p), ``lam``, ``lam_d``,
            ``phi`` (k, m), ``V``, ``rho``, ``width``, ``drift`` (k,); and constants of the
            run: ``limit_lower``, ``limit_upper``, ``limit_velocity``, ``limit_effort`` (nv,)
            (the plant's joint limits, inf where there is none; with limits on), and
            ``contact_lost`` (3,) [t s, row, λ N] (a contact_lost run).
        chattering_time: When the controller predicted chattering [s], or None.
        wall_time: Seconds of wall-clock time the run took.
        extra: ``projections`` (how many ticks needed a projection), ``repartitions``
            (automatic re-partitions of the plant's projector) and ``warnings`` (drive
            saturation, joint velocities above their limits: one line each).
    """

    status: str
    reason: str
    log: dict[str, np.ndarray]
    chattering_time: float | None
    wall_time: float
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when the status is ``ok`` (reached its duration, within the joint limits and
        the tolerance)."""
        return self.status == "ok"

    @property
    def completed(self) -> bool:
        """True when the run reached its duration (``ok``, ``joint_limit``, ``poor_tracking``)."""
        return self.status in COMPLETED

    @property
    def warnings(self) -> list[str]:
        """The run's warnings (drive saturation, joint velocities above their limits)."""
        return list(self.extra.get("warnings", []))

    @property
    def sim_time(self) -> float:
        """Simulated seconds reached."""
        t = self.log["t"]
        return float(t[-1]) if t.size else 0.0


# ------------------------------------------------------------------------------- the log
class LogRow(NamedTuple):
    """Named views of one row of the log table (n joints, p position coordinates, m rows)."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    x2: np.ndarray
    x2d: np.ndarray
    lam: np.ndarray
    lam_d: np.ndarray
    phi: np.ndarray
    V: np.ndarray
    rho: np.ndarray
    width: np.ndarray
    drift: np.ndarray


@njit(cache=True, inline="always", error_model="numpy")
def log_columns(table, n, p, m):
    """The columns of the log table (rows × width) as named 2-D views; returns (LogRow, width)."""
    o = 0
    t = table[:, o : o + 1]
    o += 1
    q = table[:, o : o + n]
    o += n
    v = table[:, o : o + n]
    o += n
    tau = table[:, o : o + n]
    o += n
    x2 = table[:, o : o + p]
    o += p
    x2d = table[:, o : o + p]
    o += p
    lam = table[:, o : o + m]
    o += m
    lam_d = table[:, o : o + m]
    o += m
    phi = table[:, o : o + m]
    o += m
    V = table[:, o : o + 1]
    o += 1
    rho = table[:, o : o + 1]
    o += 1
    width = table[:, o : o + 1]
    o += 1
    drift = table[:, o : o + 1]
    o += 1
    row = LogRow(t, q, v, tau, x2, x2d, lam, lam_d, phi, V, rho, width, drift)
    return row, o


@njit(**KERNEL)
def record_tick(table, k, t, q, v, tau, x2d, lam, lam_d, V, rho, width, p_idx, out):
    """Write tick k's row (all but Φ and drift) and return in ``out`` max|x2 − x2d| and
    max|τ| (inf when not finite)."""
    n, p, m = q.shape[0], x2d.shape[0], lam.shape[0]
    cols, _ = log_columns(table, n, p, m)
    cols.t[k, 0] = t
    tmax = 0.0
    s = 0.0
    for i in range(n):
        cols.q[k, i] = q[i]
        cols.v[k, i] = v[i]
        cols.tau[k, i] = tau[i]
        tmax = max(tmax, abs(tau[i]))
        s += tau[i]
    err = 0.0
    for j in range(p):
        x = q[p_idx[j]]
        cols.x2[k, j] = x
        cols.x2d[k, j] = x2d[j]
        err = max(err, abs(x - x2d[j]))
        s += x - x2d[j]
    for i in range(m):
        cols.lam[k, i] = lam[i]
        cols.lam_d[k, i] = lam_d[i]
    cols.V[k, 0] = V
    cols.rho[k, 0] = rho
    cols.width[k, 0] = width
    finite = np.isfinite(s)
    out[0] = err if finite else np.inf
    out[1] = tmax if finite else np.inf


class RunLog:
    """The log table of a run (rows × columns) and its named columns."""

    def __init__(self, steps: int, n: int, p: int, m: int) -> None:
        _, width = log_columns(np.zeros((1, 1024)), n, p, m)
        self.table = np.zeros((max(steps, 1), width))
        self.columns, _ = log_columns(self.table, n, p, m)
        self.k = 0

    def trimmed(self) -> dict[str, np.ndarray]:
        """The rows written so far, by name (copies; 1-D for scalar columns)."""
        out = {}
        for name, col in zip(LogRow._fields, self.columns, strict=True):
            a = col[: self.k].copy()
            out[name] = a[:, 0] if a.shape[1] == 1 and name in _SCALAR_COLUMNS else a
        return out


_SCALAR_COLUMNS = frozenset({"t", "V", "rho", "width", "drift"})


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
        The :class:`SimulationResult` (never raises for a failing run: it reports it), its
        status judged by :func:`~constrained_control.simulation.outcome.assess`.

    The plant's and the controller's locks are held for the whole run (their "Threads"): a
    run of them in another thread, or one of their methods called there, waits for it.
    """
    with contextlib.ExitStack() as held:
        for part in (plant, controller):  # always in this order: no two runs can deadlock
            lock = getattr(part, "_lock", None)
            if lock is not None:
                held.enter_context(lock)
        return _closed_loop(plant, controller, q0, v0, settings, noise, progress, on_tick)


def _closed_loop(
    plant: TruthPlant,
    controller: Any,
    q0: np.ndarray,
    v0: np.ndarray | None,
    settings: SimulationSettings | None,
    noise: MeasurementNoise | None,
    progress: Callable[[int, int], None] | None,
    on_tick: Callable[[float, np.ndarray, np.ndarray, np.ndarray], None] | None,
) -> SimulationResult:
    """:func:`simulate`'s loop (with the plant's and the controller's locks held)."""
    settings = settings or SimulationSettings()
    nv = plant.robot.nv
    q, v = plant.project(np.asarray(q0, float), np.zeros(nv) if v0 is None else np.asarray(v0))
    controller.reset(q)
    if noise is not None:
        noise.reset()
    part = controller.dynamics.partition
    p_idx = np.asarray(part.p_idx, dtype=np.int64)
    steps = settings.steps
    dt = 1.0 / settings.rate
    project = settings.drift in ("projection", "both")
    log = RunLog(steps, nv, p_idx.size, plant.m)
    table = log.table
    cols = log.columns
    tau = np.zeros(nv)
    checks = np.zeros(2)
    status, reason = "ok", ""
    try:  # one-time compilation (or cache loading) is not part of the run's time
        plant.warm_up(q, v, tau)
        lam = plant.evaluate(0.0, q, v, tau).lam
        warm_up = getattr(controller, "warm_up", None)
        if warm_up is not None:
            warm_up(q, v, lam)
        plant.reset_contact()  # the reading at rest with τ = 0 is before any command
        record_tick(table, 0, 0.0, q, v, tau, np.zeros(p_idx.size), lam, lam, 0.0, 0.0, 0.0,
                    p_idx, checks)  # fmt: skip
    except KeyboardInterrupt:
        status, reason = "interrupted", "interrupted before the first tick (while compiling)"
        steps = 0
    contact = plant.arrays.pw.contact
    row_labels = plant.constraint.row_labels
    wall0 = time.perf_counter()
    projections = 0
    fused = hasattr(controller, "compute_torque")
    noisy = noise is not None and noise.active
    pa = plant.arrays
    cw, pw = pa.cw, pa.pw
    max_err, max_tau = settings.max_position_error, settings.max_torque
    substeps, rk4 = settings.substeps, settings.integrator == "rk4"
    tol = settings.projection_tolerance
    t = 0.0
    record = bind(record_tick)  # compiled by the warm-up: skip numba's type dispatch
    if fused:  # the controller's output arrays (persistent from here on)
        ctl = controller.arrays.ctl
        compute_torque = controller.compute_torque
        tau, x2d, lam_d = ctl.tau, ctl.x2d, ctl.lam_d
        robust = bool(controller.arrays.cc.flags[1])
    try:
        for k in range(steps):
            t = k * dt
            qm, vm, lm = noise.apply(q, v, lam) if noisy else (q, v, lam)  # type: ignore[union-attr]
            if fused:
                compute_torque(t, qm, vm, lm)
                V, rho, width = ctl.V[0], ctl.rho[0], ctl.width[0]
                if not robust:
                    rho, width = 0.0, math.nan
            else:
                out = controller.step(t, qm, vm, lm)
                tau, x2d, lam_d = out.tau, out.x2d, out.lam_d
                V, rho, width = out.V, out.rho, out.width
            record(table, k, t, q, v, tau, x2d, lam, lam_d, V, rho, width, p_idx, checks)
            log.k = k + 1
            if on_tick is not None:
                on_tick(t, q, lam, lam_d)
            err, tmax = checks[0], checks[1]
            if not (math.isfinite(err) and math.isfinite(tmax)):
                status, reason = "diverged", f"t = {t:.3f} s: non-finite state or torque"
                break
            if err > max_err or tmax > max_tau:
                status = "diverged"
                reason = (
                    f"t = {t:.3f} s: |x2 - x2d| = {err:.3g} (limit {max_err:g})"
                    f", |tau| = {tmax:.3g} N m (limit {max_tau:g}); "
                    "lower the gains or the uncertainty, or raise the control rate"
                )
                break
            if rk4:
                q, v = plant.advance(t, q, v, tau, dt, substeps)
            else:
                q, v = _scipy_period(plant, t, q, v, tau, dt)
            drift = float(pw.phi_max[0])
            cols.phi[k] = cw.phi
            cols.drift[k, 0] = drift
            if project and (drift > tol or pw.tangency[0] > 1e-9):
                q, v = plant.project(q, v)
                plant.evaluate(t + dt, q, v, tau)
                projections += 1
            lam = pw.lam.copy()
            if contact[0] >= 0.0:
                event = plant.contact_event
                assert event is not None
                force = getattr(getattr(controller, "reference", None), "force", None)
                status, reason = (
                    "contact_lost",
                    contact_reason(
                        event,
                        row_labels[event.row],
                        None if force is None else float(force.sample(event.time)[event.row]),
                        0.0 if force is None else float(force.ramp_time),
                        getattr(controller, "force_feedforward", None),
                    ),
                )
                break
            if progress is not None and k % 100 == 0:
                progress(k, steps)
    except InfeasibleConstraint as exc:
        status, reason = "left_manifold", f"t = {t:.3f} s: {exc}"
    except SingularPartition as exc:
        status, reason = "singular_partition", f"t = {t:.3f} s: {exc}"
    except StateError as exc:
        status, reason = "diverged", f"t = {t:.3f} s: {exc}"
    except KeyboardInterrupt:
        status, reason = "interrupted", f"interrupted at t = {t:.3f} s"
    except ConstrainedControlError as exc:
        status, reason = "diverged", f"t = {t:.3f} s: {exc}"
    wall = time.perf_counter() - wall0
    if progress is not None:
        progress(log.k, steps)
    out = log.trimmed()
    if plant.limits:
        out.update(limit_log(plant.joint_limits))
    event = plant.contact_event
    if status == "contact_lost" and event is not None:
        out[CONTACT_KEY] = np.array([event.time, float(event.row), event.lam])
    outcome = assess(
        out,
        status,
        reason,
        position_tolerance=settings.position_tolerance,
        force_tolerance=settings.force_tolerance,
        joint_names=plant.robot.joint_names_v,
        force_rows=np.array([u == "N" for u in plant.constraint.row_units], dtype=bool),
    )
    reason = outcome.reason
    auto: Any = getattr(controller, "auto_layer", None)
    if (
        outcome.status == "poor_tracking"
        and "position error" in reason
        and getattr(auto, "light", None) is not None
    ):  # the cause is known: the light coordinates' wide layer; say what would help
        reason = f"{reason}; {auto.poor_tracking_hint()}"
    return SimulationResult(
        status=outcome.status,
        reason=reason,
        log=out,
        chattering_time=getattr(controller, "chattering_time", None),
        wall_time=wall,
        extra={
            "repartitions": len(plant.projector.repartitions),
            "projections": projections,
            "warnings": outcome.warnings,
        },
    )


def _scipy_period(
    plant: TruthPlant, t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """One control period with scipy's RK45 (rtol 1e-9), then the end-of-period evaluation."""
    nv = q.size

    def rhs(s: float, y: np.ndarray) -> np.ndarray:
        return np.concatenate([y[nv:], plant.evaluate(s, y[:nv], y[nv:], tau).qdd])

    sol = solve_ivp(rhs, (t, t + dt), np.concatenate([q, v]), rtol=1e-9, atol=1e-11)
    if not sol.success:
        raise StateError(f"integrator failed ({sol.message})")
    q, v = sol.y[:nv, -1].copy(), sol.y[nv:, -1].copy()
    plant.evaluate(t + dt, q, v, tau)
    return q, v


__all__ = [
    "SimulationResult",
    "SimulationSettings",
    "simulate",
]
