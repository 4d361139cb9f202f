r"""The truth plant: the real robot, its own full-space constrained dynamics, disturbances.

The plant never uses the controller's reduced model. It evolves by the KKT form of eq. (1),

.. math::

    \begin{bmatrix} M & -J^\top \\ J & 0 \end{bmatrix}
    \begin{bmatrix} \ddot q \\ \lambda \end{bmatrix} =
    \begin{bmatrix} \tau + p(t) - C\dot q - G \\
                    -\gamma - 2\omega_B J\dot q - \omega_B^2 \Phi \end{bmatrix},

solved through the Cholesky factor L of M and the Delassus matrix :math:`D = J M^{-1} J^\top`
(:func:`constrained_acceleration`, the same factorisation ``pin.forwardDynamics`` uses), with an
optional Baumgarte term ω_B that pulls drift back to Φ = 0 (ω_B = 0 gives plain index
reduction). M, C q̇ + G, the joint Jacobians and the joint kinematics come from one
``pin.computeAllTerms`` per evaluation; the constraint rows from the parent joints'
kinematics (:func:`constrained_control.constraint.joint_point`). Its robot is the perturbed
URDF (:mod:`~constrained_control.simulation.perturb`), its constraint the same surfaces on the
same frames.

One control period is a classical Runge–Kutta step (or ``substeps`` of them) of
(q̇, v̇) = (v, q̈(q, v, sat(τ) + p(t))) under the held torque: four evaluations, the first
reusing the terms of the last one (:meth:`TruthPlant.advance`).

**Drive saturation.** The drives apply the commanded τ clipped to the URDF's effort limits,
sat(τ)_j = min(max(τ_j, −e_j), e_j), *before* the external disturbance p(t) is added (p is
not the drives' output): the plant's input is sat(τ) + p(t) (:func:`total_torque`). A zero,
absent or non-finite effort limit means no saturation (e_j = ∞,
:func:`constrained_control.robot.joint_limits`); ``limits=False`` turns saturation off.

**One-sided contact.** Each row has a side s (+1, −1, or 0 for a bilateral row,
:func:`~constrained_control.simulation.outcome.contact_sides`). At every evaluation of an
actual state — the start of each RK4 step under its command (stage 1), the end of each step,
and :meth:`TruthPlant.evaluate` — the plant records the first row whose multiplier would pull,
s λ < −``contact_tolerance`` (:func:`check_contact`), in :attr:`TruthPlant.contact_event`; the
closed loop then ends the run (status ``contact_lost``). The intermediate RK4 stages are trial
states and are not checked. The dynamics themselves stay those of the bilateral constraint up
to that moment.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

import numpy as np
import pinocchio as pin
from numba import njit

from ..compiled import bind
from ..constraint import (
    ConstraintModelArrays,
    ConstraintSet,
    ConstraintWork,
    FrameConstraint,
    check_state,
    constraint_model,
    constraint_work,
)
from ..errors import InvalidDisturbance, KernelStatus, NotPicklable, StateError, echo
from ..layout import allocate, take, take2
from ..linalg import cholesky, solve_lower, solve_lower_transposed
from ..reduced import ReducedDynamics
from ..robot import Robot
from ..surfaces import singular_point_error
from .outcome import CONTACT_TOLERANCE, ContactEvent

DisturbanceKind = Literal["none", "constant", "sine", "step"]
_DISTURBANCE_CODES = {"none": 0, "constant": 1, "sine": 2, "step": 3}
_F64 = np.dtype(np.float64)
_WORLD = pin.Convention.WORLD


@njit(cache=True, inline="always", error_model="numpy")
def disturbance_torque(code, value, amplitude, frequency, phase, time, t, out):
    r"""p(t) into ``out`` (n,) [N m]: 0 (none), value (constant),
    :math:`value + amplitude\,\sin(2\pi f t + \phi)` (sine), 0 before ``time`` and value
    after (step)."""
    n = out.shape[0]
    if code == 0 or (code == 3 and t < time):
        for i in range(n):
            out[i] = 0.0
        return
    if code == 2:
        s = math.sin(2.0 * math.pi * frequency * t + phase)
        for i in range(n):
            out[i] = value[i] + amplitude[i] * s
        return
    for i in range(n):
        out[i] = value[i]


@dataclass(frozen=True)
class Disturbance:
    """Joint-torque disturbance p(t) (nv,) [N m] added to the plant's input.

    Attributes:
        kind: "none", "constant" (p = value), "sine" (value + amplitude sin(2π f t + phase)),
            "step" (0 before ``time``, value after).
        value: Constant part or step height (nv,) [N m].
        amplitude: Sine amplitude (nv,) [N m].
        frequency: Sine frequency [Hz].
        phase: Sine phase [rad].
        time: Step time [s].
    """

    kind: DisturbanceKind = "none"
    value: np.ndarray = field(default_factory=lambda: np.zeros(0))
    amplitude: np.ndarray = field(default_factory=lambda: np.zeros(0))
    frequency: float = 0.0
    phase: float = 0.0
    time: float = 0.0

    @classmethod
    def build(
        cls,
        kind: DisturbanceKind,
        nv: int,
        value: float | Sequence[float] = 0.0,
        amplitude: float | Sequence[float] = 0.0,
        frequency: float = 0.0,
        phase: float = 0.0,
        time: float = 0.0,
    ) -> Disturbance:
        """Build with scalars broadcast to nv joints; validates shapes and finiteness."""
        if kind not in _DISTURBANCE_CODES:
            raise InvalidDisturbance(
                f"unknown disturbance kind {kind!r}; use none, constant, sine or step"
            )

        def vec(x: float | Sequence[float], what: str) -> np.ndarray:
            arr = np.asarray(x, dtype=float)
            arr = np.full(nv, float(arr)) if arr.ndim == 0 else arr.reshape(-1)
            if arr.shape != (nv,) or not np.all(np.isfinite(arr)):
                raise InvalidDisturbance(
                    f"disturbance {what} must be {nv} finite numbers (one per joint) or one "
                    f"scalar, got {echo(np.asarray(x).tolist())}"
                )
            return arr

        if not all(math.isfinite(x) for x in (frequency, phase, time)):
            raise InvalidDisturbance("disturbance frequency, phase and time must be finite")
        return cls(kind, vec(value, "value"), vec(amplitude, "amplitude"), frequency, phase, time)

    def _arrays(self, nv: int) -> tuple[np.ndarray, np.ndarray]:
        value = np.zeros(nv) if self.value.size == 0 else np.asarray(self.value, float)
        amp = np.zeros(nv) if self.amplitude.size == 0 else np.asarray(self.amplitude, float)
        return np.ascontiguousarray(value), np.ascontiguousarray(amp)

    def torque(self, t: float) -> np.ndarray | None:
        """p(t) (nv,) [N m], or None when there is none."""
        if self.kind == "none":
            return None
        value, amp = self._arrays(max(self.value.size, self.amplitude.size))
        out = np.empty(value.size)
        disturbance_torque(
            _DISTURBANCE_CODES[self.kind],
            value,
            amp,
            float(self.frequency),
            float(self.phase),
            float(self.time),
            float(t),
            out,
        )
        return out

    def bound(self) -> float:
        """An upper bound of ‖p(t)‖ over all t [N m]."""
        if self.kind == "none":
            return 0.0
        if self.kind == "sine":
            return float(np.linalg.norm(self.value) + np.linalg.norm(self.amplitude))
        return float(np.linalg.norm(self.value))


@dataclass
class MeasurementNoise:
    """Gaussian noise on the measured q [rad], v [rad/s] and λ [N] (standard deviations).

    Attributes:
        q: Standard deviation on q.
        v: Standard deviation on v.
        lam: Standard deviation on λ.
        seed: Seed of the noise generator.
    """

    q: float = 0.0
    v: float = 0.0
    lam: float = 0.0
    seed: int = 0
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for what, x in (("q", self.q), ("v", self.v), ("lam", self.lam)):
            if not (math.isfinite(x) and x >= 0):
                raise InvalidDisturbance(f"noise {what} must be a standard deviation >= 0, got {x}")
        self._rng = np.random.default_rng(self.seed)

    def reset(self) -> None:
        """Restart the noise sequence from its seed (a re-run draws the same noise)."""
        self._rng = np.random.default_rng(self.seed)

    @property
    def active(self) -> bool:
        """Whether any noise is added."""
        return self.q > 0 or self.v > 0 or self.lam > 0

    def apply(
        self, q: np.ndarray, v: np.ndarray, lam: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noisy copies of (q, v, λ)."""
        rng = self._rng
        return (
            q + self.q * rng.standard_normal(q.size) if self.q else q,
            v + self.v * rng.standard_normal(v.size) if self.v else v,
            lam + self.lam * rng.standard_normal(lam.size) if self.lam else lam,
        )


class PlantEvaluation(NamedTuple):
    """The plant's accelerations and contact multipliers at a state.

    Attributes:
        qdd: Joint accelerations (nv,) [rad/s²].
        lam: Multipliers (m,) [N] (the surface's force on the robot along each row's normal).
        phi: Constraint values (m,) [m].
        tangency: |J v|∞ [m/s], the velocity-level drift.
    """

    qdd: np.ndarray
    lam: np.ndarray
    phi: np.ndarray
    tangency: float


# ------------------------------------------------------------------------------ layouts
class PlantConstants(NamedTuple):
    """The plant's constants: ``flags`` (2,) disturbance code, baumgarte on;
    ``scalars`` (6,) 2ω_B, ω_B², frequency, phase, step time, contact tolerance [N];
    ``value``, ``amplitude`` (n,); ``gravity`` (3,) [m/s²]; ``effort`` (n,) the drives'
    effort limits [N m or N] (inf: none); ``side`` (m,) each row's side s (+1, −1; 0:
    bilateral)."""

    flags: np.ndarray
    scalars: np.ndarray
    value: np.ndarray
    amplitude: np.ndarray
    gravity: np.ndarray
    effort: np.ndarray
    side: np.ndarray


class PlantWork(NamedTuple):
    """The plant's work arrays (n joints, m rows).

    Attributes:
        qdd: (n,) q̈. lam: (m,) λ [N]. total: (n,) sat(τ) + p(t).
        drift: (m,) γ + 2ω_B J v + ω_B² Φ. L: (n, n) Cholesky factor of M.
        Yt: (m, n) (L⁻¹Jᵀ)ᵀ. D, LD: (m, m) the Delassus matrix and its factor.
        free, tmp: (n,) M⁻¹(τ − C q̇ − G) and scratch; rhs: (m,) scratch.
        q0, v0: (n,) the state at the start of an RK4 step; qs, vs: (n,) the state of the next
            stage (what Pinocchio is evaluated at); sq, sv: (n,) the running RK4 sums.
        tangency: (1,) |J v|∞ [m/s]; phi_max: (1,) |Φ|∞ [m].
        contact: (3,) the first pulling evaluation since the last reset: row (−1: none), time
            [s], λ [N].
    """

    qdd: np.ndarray
    lam: np.ndarray
    total: np.ndarray
    drift: np.ndarray
    L: np.ndarray
    Yt: np.ndarray
    D: np.ndarray
    LD: np.ndarray
    free: np.ndarray
    tmp: np.ndarray
    rhs: np.ndarray
    q0: np.ndarray
    v0: np.ndarray
    qs: np.ndarray
    vs: np.ndarray
    sq: np.ndarray
    sv: np.ndarray
    tangency: np.ndarray
    phi_max: np.ndarray
    contact: np.ndarray


class PlantArrays(NamedTuple):
    """Everything a plant evaluation reads and writes."""

    cm: ConstraintModelArrays
    pc: PlantConstants
    cw: ConstraintWork
    pw: PlantWork


@njit(cache=True, inline="always", error_model="numpy")
def plant_layout(ci, cf, w):
    """The layout of a :class:`TruthPlant` (header k, m, n)."""
    k, m, n = ci[0], ci[1], ci[2]
    cm, oi, of = constraint_model(ci, cf, 3, 0, k, m, n)
    flags, oi = take(ci, oi, 2)
    scalars, of = take(cf, of, 6)
    value, of = take(cf, of, n)
    amplitude, of = take(cf, of, n)
    gravity, of = take(cf, of, 3)
    effort, of = take(cf, of, n)
    side, of = take(cf, of, m)
    cw, ow = constraint_work(w, 0, k, m, n)
    qdd, ow = take(w, ow, n)
    lam, ow = take(w, ow, m)
    total, ow = take(w, ow, n)
    drift, ow = take(w, ow, m)
    L, ow = take2(w, ow, n, n)
    Yt, ow = take2(w, ow, m, n)
    D, ow = take2(w, ow, m, m)
    LD, ow = take2(w, ow, m, m)
    free, ow = take(w, ow, n)
    tmp, ow = take(w, ow, n)
    rhs, ow = take(w, ow, m)
    q0, ow = take(w, ow, n)
    v0, ow = take(w, ow, n)
    qs, ow = take(w, ow, n)
    vs, ow = take(w, ow, n)
    sq, ow = take(w, ow, n)
    sv, ow = take(w, ow, n)
    tangency, ow = take(w, ow, 1)
    phi_max, ow = take(w, ow, 1)
    contact, ow = take(w, ow, 3)
    pw = PlantWork(
        qdd,
        lam,
        total,
        drift,
        L,
        Yt,
        D,
        LD,
        free,
        tmp,
        rhs,
        q0,
        v0,
        qs,
        vs,
        sq,
        sv,
        tangency,
        phi_max,
        contact,
    )
    pc = PlantConstants(flags, scalars, value, amplitude, gravity, effort, side)
    return PlantArrays(cm, pc, cw, pw), oi, of, ow


# ------------------------------------------------------------------- compiled formulas
@njit(cache=True, inline="always", error_model="numpy")
def constrained_acceleration(M, nle, total, J, drift, pw):
    r"""q̈ and λ of the KKT system: :math:`M\ddot q = \tau_{tot} - b + J^\top\lambda`,
    :math:`J\ddot q = -\gamma_B`, into ``pw.qdd``, ``pw.lam``.

    With :math:`M = LL^\top`, :math:`Y = L^{-1}J^\top`, :math:`D = Y^\top Y = J M^{-1} J^\top`:
    :math:`\ddot q_f = M^{-1}(\tau_{tot} - b)`, :math:`D\lambda = -\gamma_B - J\ddot q_f`,
    :math:`\ddot q = \ddot q_f + L^{-\top} Y \lambda`. M's upper triangle is read. Returns
    False when M or D is not positive definite.
    """
    n, m = M.shape[0], J.shape[0]
    L = pw.L
    if not cholesky(M, L, True):
        return False
    for i in range(n):  # free acceleration: L Lᵀ q̈f = total − b
        pw.tmp[i] = total[i] - nle[i]
    solve_lower(L, pw.tmp, pw.tmp)
    solve_lower_transposed(L, pw.tmp, pw.free)
    for c in range(m):  # Yᵀ = (L⁻¹ Jᵀ)ᵀ, one row per constraint row
        solve_lower(L, J[c], pw.Yt[c])
    for a in range(m):  # D = Yᵀ Y and its Cholesky factor
        for b in range(m):
            acc = 0.0
            for i in range(n):
                acc += pw.Yt[a, i] * pw.Yt[b, i]
            pw.D[a, b] = acc
    if not cholesky(pw.D, pw.LD, False):
        return False
    for a in range(m):  # rhs = −γ_B − J q̈f, then D λ = rhs
        acc = -drift[a]
        for i in range(n):
            acc -= J[a, i] * pw.free[i]
        pw.rhs[a] = acc
    solve_lower(pw.LD, pw.rhs, pw.lam)
    solve_lower_transposed(pw.LD, pw.lam, pw.lam)
    for i in range(n):  # q̈ = q̈f + L⁻ᵀ (Y λ)
        acc = 0.0
        for a in range(m):
            acc += pw.Yt[a, i] * pw.lam[a]
        pw.tmp[i] = acc
    solve_lower_transposed(L, pw.tmp, pw.tmp)
    for i in range(n):
        pw.qdd[i] = pw.free[i] + pw.tmp[i]
    return True


@njit(cache=True, inline="always", error_model="numpy")
def baumgarte_drift(v, pc, cw, pw):
    r"""γ_B = γ + 2ω_B J v + ω_B² Φ into ``pw.drift``, and |J v|∞, |Φ|∞."""
    m, n = cw.J.shape[0], cw.J.shape[1]
    k1, k2 = pc.scalars[0], pc.scalars[1]
    tang = 0.0
    phimax = 0.0
    for i in range(m):
        jv = 0.0
        for j in range(n):
            jv += cw.J[i, j] * v[j]
        tang = max(tang, abs(jv))
        phimax = max(phimax, abs(cw.phi[i]))
        pw.drift[i] = cw.gamma[i] + k1 * jv + k2 * cw.phi[i]
    pw.tangency[0] = tang if np.isfinite(tang) else np.inf
    pw.phi_max[0] = phimax if np.isfinite(phimax) else np.inf


@njit(cache=True, inline="always", error_model="numpy")
def total_torque(t, tau, pc, pw):
    """sat(τ) + p(t) into ``pw.total``: the commanded τ clipped to the drives' effort limits
    ``pc.effort`` (inf: none), then the external disturbance added (it is not the drives')."""
    disturbance_torque(
        pc.flags[0],
        pc.value,
        pc.amplitude,
        pc.scalars[2],
        pc.scalars[3],
        pc.scalars[4],
        t,
        pw.total,
    )
    for i in range(tau.shape[0]):
        lim = pc.effort[i]
        pw.total[i] += min(max(tau[i], -lim), lim)


@njit(cache=True, inline="always", error_model="numpy")
def check_contact(t, pc, pw):
    """Record in ``pw.contact`` the first row whose multiplier pulls, s λ < −tolerance (s the
    row's side, 0 for a bilateral row), unless one is recorded already."""
    if pw.contact[0] >= 0.0:
        return
    tol = pc.scalars[5]
    for i in range(pw.lam.shape[0]):
        s = pc.side[i]
        if s != 0.0 and s * pw.lam[i] < -tol:
            pw.contact[0] = i
            pw.contact[1] = t
            pw.contact[2] = pw.lam[i]
            return


@njit(cache=True, inline="always", error_model="numpy")
def start_step(q, v, pw):
    """Make (q, v) the start of an RK4 step and of its first stage."""
    for i in range(q.shape[0]):
        pw.q0[i] = q[i]
        pw.v0[i] = v[i]
        pw.qs[i] = q[i]
        pw.vs[i] = v[i]


@njit(cache=True, inline="always", error_model="numpy")
def rk4_stage(stage, h, pw):
    r"""Accumulate RK4 stage ``stage`` (1–4) whose derivative is (vs, qdd) and set the next
    stage's state (qs, vs); after stage 4, (qs, vs) is the step's result

    .. math:: y_1 = y_0 + \tfrac{h}{6}(k_1 + 2k_2 + 2k_3 + k_4).
    """
    n = pw.qdd.shape[0]
    wgt = 1.0 if stage == 1 or stage == 4 else 2.0
    for i in range(n):
        if stage == 1:
            pw.sq[i] = 0.0
            pw.sv[i] = 0.0
        pw.sq[i] += wgt * pw.vs[i]
        pw.sv[i] += wgt * pw.qdd[i]
    if stage == 4:
        for i in range(n):
            pw.qs[i] = pw.q0[i] + h / 6.0 * pw.sq[i]
            pw.vs[i] = pw.v0[i] + h / 6.0 * pw.sv[i]
        return
    step = h if stage == 3 else 0.5 * h
    for i in range(n):
        vi = pw.vs[i]
        pw.qs[i] = pw.q0[i] + step * vi
        pw.vs[i] = pw.v0[i] + step * pw.qdd[i]


# ------------------------------------------------------------------------------- class
@dataclass(eq=False, repr=False)
class TruthPlant:
    """The real robot held on its constraint, driven by τ + p(t).

    Owns its Pinocchio Data and its packed arrays; reads M, C q̇ + G, the joint Jacobians and
    the joint kinematics from the Data's arrays after ``computeAllTerms``.

    **Threads**: its methods share the Data, the arrays and the state between calls (the last
    evaluation, the contact record), so each holds the plant's lock (re-entrant) for the whole
    call, and :func:`~constrained_control.simulation.simulate.simulate` holds it for the whole
    run: calls from several threads are serialized. Not picklable
    (:class:`~constrained_control.errors.NotPicklable`).

    Args:
        robot: The real (perturbed) robot.
        constraints: The same frame constraints as the controller's (rebuilt on ``robot``).
        disturbance: p(t).
        baumgarte: ω_B [rad/s] of the drift stabilisation (0: none).
        limits: Apply the URDF's effort limits as drive saturation (and report the URDF's
            joint limits in :attr:`joint_limits`); False: no limits at all.
        sides: Each row's side s (m,): +1 or −1 for a unilateral row, 0 for a bilateral one
            (:func:`~constrained_control.simulation.outcome.contact_sides`); None: every row
            bilateral.
        contact_tolerance: |λ| [N] a unilateral row may pull by (round-off) before the
            contact counts as lost.
    """

    robot: Robot
    constraints: Sequence[FrameConstraint]
    disturbance: Disturbance = field(default_factory=Disturbance)
    baumgarte: float = 0.0
    limits: bool = True
    sides: Sequence[float] | np.ndarray | None = None
    contact_tolerance: float = CONTACT_TOLERANCE

    def __repr__(self) -> str:
        return (
            f"TruthPlant({self.robot.name}: nv = {self.robot.nv}, "
            f"{'; '.join(self.constraint.labels)}, disturbance {self.disturbance.kind}, "
            f"baumgarte = {self.baumgarte:g} rad/s)"
        )

    def __reduce_ex__(self, protocol: Any) -> Any:
        raise NotPicklable(
            "TruthPlant",
            "pickle the spec's path (and the overrides) and build the experiment where it runs "
            "(load_experiment(path, ...))",
        )

    def __post_init__(self) -> None:
        from .. import compiled
        from ..robot import JointLimits, joint_limits

        self._lock = threading.RLock()
        if not (math.isfinite(self.baumgarte) and self.baumgarte >= 0):
            raise InvalidDisturbance(f"baumgarte must be >= 0 rad/s, got {self.baumgarte}")
        if not (math.isfinite(self.contact_tolerance) and self.contact_tolerance >= 0):
            raise InvalidDisturbance(
                f"contact_tolerance must be >= 0 N, got {self.contact_tolerance}"
            )
        self.constraint = ConstraintSet(self.robot, list(self.constraints))
        self.projector = ReducedDynamics(self.robot, self.constraint)
        model = self.robot.model
        self.model = model
        self.data = model.createData()
        n, m, k = model.nv, self.constraint.m, self.constraint.k
        self._kernels = compiled.loop()
        packed = allocate(plant_layout, [k, m, n], work=True)
        self._packed = packed
        a: PlantArrays = packed.views
        self._a = a
        self.constraint.fill_model(a.cm)
        d = self.disturbance
        if d.kind != "none" and max(d.value.size, d.amplitude.size) != n:
            raise InvalidDisturbance(
                f"the disturbance has {max(d.value.size, d.amplitude.size)} values, the plant "
                f"has {n} joints"
            )
        value, amp = d._arrays(n)
        a.pc.flags[0] = _DISTURBANCE_CODES[d.kind]
        a.pc.flags[1] = 1 if self.baumgarte > 0 else 0
        a.pc.scalars[:] = [
            2.0 * self.baumgarte,
            self.baumgarte**2,
            d.frequency,
            d.phase,
            d.time,
            self.contact_tolerance,
        ]
        a.pc.value[:] = value
        a.pc.amplitude[:] = amp
        a.pc.gravity[:] = model.gravity.linear
        self.joint_limits: JointLimits = joint_limits(model) if self.limits else JointLimits.none(n)
        a.pc.effort[:] = self.joint_limits.effort
        sides = np.zeros(m) if self.sides is None else np.asarray(self.sides, dtype=float)
        if sides.shape != (m,) or not np.all(np.isin(sides, (-1.0, 0.0, 1.0))):
            raise InvalidDisturbance(
                f"sides must be {m} values of +1, -1 or 0 (one per constraint row), got "
                f"{echo(np.asarray(self.sides).tolist())}"
            )
        a.pc.side[:] = sides
        self.reset_contact()
        data = self.data
        joints = [int(model.frames[f].parentJoint) for f in self.constraint.frame_ids]
        self._joints = joints
        self._single = k == 1
        if k == 1:
            j = joints[0]
            self._views = (
                data.oMi[j].translation,
                data.oMi[j].rotation,
                data.v[j].vector,
                data.a_gf[j].vector,
            )
        else:
            self._buffers = (
                np.zeros(3 * k),
                np.zeros((3 * k, 3), order="F"),
                np.zeros(6 * k),
                np.zeros(6 * k),
            )
        self._J = data.J
        self._M = data.M
        self._nle = data.nle
        self._q_eval: np.ndarray | None = None
        self._v_eval: np.ndarray | None = None
        self._n = n
        self._shape = (n,)
        self._advance = self._make_advance()

    @property
    def m(self) -> int:
        """Constraint rows."""
        return self.constraint.m

    @property
    def arrays(self) -> PlantArrays:
        """The packed arrays (views; valid until the next evaluation)."""
        return self._a

    @property
    def effort_limit(self) -> np.ndarray:
        """The drives' effort limits (nv,) [N m or N] (inf: no saturation)."""
        return self._a.pc.effort.copy()

    @property
    def contact_event(self) -> ContactEvent | None:
        """The first evaluation of an actual state, since :meth:`reset_contact`, at which a
        unilateral row would pull (None when there was none)."""
        c = self._a.pw.contact
        if c[0] < 0.0:
            return None
        row = int(c[0])
        return ContactEvent(float(c[1]), row, float(c[2]), float(self._a.pc.side[row]))

    def reset_contact(self) -> None:
        """Forget any recorded contact loss (the closed loop calls it before its first tick:
        the reading at rest with τ = 0, before any command, does not count)."""
        with self._lock:
            self._a.pw.contact[:] = [-1.0, math.nan, math.nan]

    def _joint_views(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if len(self._joints) == 1:
            return self._views
        data = self.data
        P, R, V, A = self._buffers
        for c, j in enumerate(self._joints):
            P[3 * c : 3 * c + 3] = data.oMi[j].translation
            R[3 * c : 3 * c + 3] = data.oMi[j].rotation
            V[6 * c : 6 * c + 6] = data.v[j].vector
            A[6 * c : 6 * c + 6] = data.a_gf[j].vector
        return P, R, V, A

    def _fail(self, status: int) -> None:
        if status == KernelStatus.SINGULAR_POINT:
            bad = int(self._a.cw.scratch[7])
            raise singular_point_error(self.constraint.constraints[bad].surface.surface_kind)
        raise StateError(
            "the truth plant's KKT system is singular or not finite here (M or J M⁻¹ Jᵀ not "
            "positive definite): the state diverged or the constraint rows are dependent"
        )

    def evaluate(self, t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> PlantEvaluation:
        """Full-space constrained dynamics at (q, v) under sat(τ) + p(t) (copies); a pulling
        unilateral row is recorded (:attr:`contact_event`).

        Args:
            t: Time [s] (for p(t)).
            q: Configuration (nq,).
            v: Velocity (nv,).
            tau: Commanded joint torques (nv,) [N m] (saturated at the effort limits).
        """
        q, v = check_state(self.robot, q, v)
        try:
            tau = np.ascontiguousarray(tau, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise StateError(f"tau must be {self._n} finite numbers, got {echo(tau)}") from exc
        if tau.shape != (self._n,) or not np.all(np.isfinite(tau)):
            raise StateError(f"tau must be {self._n} finite numbers")
        with self._lock:
            self._stage(0, float(t), q, v, tau, 0.0)
            self._q_eval, self._v_eval = q, v
            pw = self._a.pw
            return PlantEvaluation(
                pw.qdd.copy(), pw.lam.copy(), self._a.cw.phi.copy(), float(pw.tangency[0])
            )

    def advance(
        self, t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray, dt: float, substeps: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """Integrate one control period [t, t + dt) under the held τ with ``substeps``
        classical RK4 steps, and evaluate the plant at the end (λ, Φ, |J v| in
        :attr:`arrays` describe the end state under τ).

        The first stage of a step reuses the terms of the last evaluation when (q, v) are the
        very arrays that evaluation returned or was given (the loop passes back what this
        method returned); otherwise it evaluates.

        Returns:
            (q, v) at t + dt (new arrays).
        """
        shape, f64 = self._shape, _F64
        if not (
            type(q) is np.ndarray and q.dtype == f64 and q.shape == shape and q.flags.c_contiguous
            and type(v) is np.ndarray and v.dtype == f64 and v.shape == shape
            and v.flags.c_contiguous
        ):  # fmt: skip
            q, v = check_state(self.robot, q, v)
        if not (
            type(tau) is np.ndarray and tau.dtype == f64 and tau.shape == shape
            and tau.flags.c_contiguous
        ):  # fmt: skip
            tau = np.ascontiguousarray(tau, dtype=float).reshape(-1)
            if tau.shape != shape:
                raise StateError(f"tau must be {self._n} numbers")
        with self._lock:
            return self._advance(float(t), q, v, tau, float(dt), int(substeps))

    def warm_up(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> None:
        """Run one short period from (q, v) (compiling the kernels, or loading them from the
        cache), then evaluate at (q, v) again: the plant is as after ``evaluate(0, q, v, tau)``."""
        with self._lock:
            self.evaluate(0.0, q, v, tau)
            q_eval, v_eval = self._q_eval, self._v_eval
            assert q_eval is not None and v_eval is not None
            self.advance(0.0, q_eval, v_eval, tau, 1e-6, 1)
            self._advance = self._make_advance()  # now with the compiled entry points
            self.evaluate(0.0, q, v, tau)

    def _make_advance(self) -> Any:
        """``advance`` as a closure over everything it reads (local lookups only)."""
        model, data = self.model, self.data
        pw = self._a.pw
        pk = self._packed
        ci, cf, w = pk.ci, pk.cf, pk.w
        reuse, stage_kernel = bind(self._kernels.plant_reuse), bind(self._kernels.plant_stage)
        qs, vs = pw.qs, pw.vs
        J, M, b = self._J, self._M, self._nle
        crba, nle, world = pin.crba, pin.nonLinearEffects, _WORLD
        single = self._single
        views = self._views if single else self._buffers
        joint_views = self._joint_views

        def stage(mode: int, t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray,
                  h: float) -> None:  # fmt: skip
            crba(model, data, q, world)
            nle(model, data, q, v)
            P, R, V, A = views if single else joint_views()
            status = stage_kernel(mode, t, q, v, tau, h, P, R, V, A, J, M, b, ci, cf, w)
            if status:
                self._fail(status)

        def advance(t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray, dt: float,
                    substeps: int) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
            h = dt / substeps
            for s in range(substeps):
                ts = t + s * h
                if q is self._q_eval and v is self._v_eval:
                    status = reuse(ts, q, v, tau, h, M, b, ci, cf, w)
                    if status:
                        self._fail(status)
                else:
                    stage(1, ts, q, v, tau, h)
                half = ts + 0.5 * h
                stage(2, half, qs, vs, tau, h)
                stage(3, half, qs, vs, tau, h)
                stage(4, ts + h, qs, vs, tau, h)
                q, v = qs.copy(), vs.copy()
                stage(0, ts + h, q, v, tau, h)
                self._q_eval, self._v_eval = q, v
            return q, v

        self._stage = stage
        return advance

    def project(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Put (q, v) back on the manifold and its tangent space (drift handling)."""
        with self._lock:
            q = self.projector.project(q)
            self._q_eval = None
            return q, self.projector.project_velocity(q, v)

    def describe(self) -> dict[str, Any]:
        """A JSON-friendly summary."""
        return {
            "robot": self.robot.name,
            "m": self.m,
            "baumgarte": self.baumgarte,
            "limits": self.limits,
            "sides": [float(x) for x in self._a.pc.side],
        }


__all__ = [
    "Disturbance",
    "MeasurementNoise",
    "PlantEvaluation",
    "TruthPlant",
    "baumgarte_drift",
    "constrained_acceleration",
    "disturbance_torque",
    "rk4_stage",
    "total_torque",
]
