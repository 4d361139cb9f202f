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

The force feed-forward of (20), :math:`M_1^*\ddot x_{2d} + C_1^*(x_2, \dot x_{2d})\dot x_{2d}
+ G_1^*(x_{2d})`, is evaluated with one inverse-dynamics call: with
:math:`v_d = T_2\dot x_{2d}`, RNEA is affine in q̈ with slope M, so

.. math::

    M_1^*\ddot x_{2d} + C_1^*\dot x_{2d} =
    \big[\mathrm{RNEA}(q, v_d, T_2\ddot x_{2d}) - G(q)\big]_{q_1}
    - M_{q_1 q_1} J_1^{-1}\gamma(q, v_d),

since :math:`\dot T_2(v_d)\dot x_{2d} = [-J_1^{-1}\gamma(q, v_d); 0]`; and
:math:`G_1^*(x_{2d}) = G(\Omega(x_{2d}))_{q_1}` with Ω(x2d) by Newton, warm-started by
extrapolating the solutions of the previous ticks.

Baselines with the same interface: :class:`MnifController` with ``robust=None`` (the optimal
term alone) and :class:`ComputedTorqueController` (a PD on x̃2 plus the force feed-forward).

A step is Pinocchio calls and two compiled kernels between them
(:mod:`constrained_control.fused`): ``controller_terms`` (reduced terms, reference, errors,
motion law without τ22, Lyapunov value, v_d, the predicted Ω(x2d)) and ``controller_torque``
(γ(q, v_d), the feed-forward, ρ, τ22, the force loop, τ).

**Threads**: a controller's methods share its Data, its packed arrays and its state (the force
integral, the Ω history), so each holds the controller's lock (re-entrant) for the whole call,
and :func:`~constrained_control.simulation.simulate.simulate` holds it for the whole run: calls
from several threads are serialized (a second thread's step waits for the run to end). A
controller is not picklable (:class:`~constrained_control.errors.NotPicklable`): send the spec
and build it where it runs.
"""

from __future__ import annotations

import math
import threading
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin
from numba import njit

from ..compiled import bind
from ..constraint import (
    _LWA,
    ConstraintModelArrays,
    ConstraintWork,
    FrameInputs,
    check_state,
    constraint_model,
    constraint_work,
)
from ..errors import KernelStatus, NotPicklable, StateError, echo
from ..layout import allocate, take, take2
from ..linalg import cholesky, solve_lower, solve_lower_transposed
from ..reduced import (
    PartitionArrays,
    ReducedDynamics,
    ReducedWork,
    partition_model,
    reduced_work,
    singular_partition_error,
)
from ..surfaces import singular_point_error
from ..trajectory import MotionArrays, TaskReference, fill_motion, motion_arrays
from .bounds import RegressorBound
from .gains import (
    InvalidGains,
    RiccatiGains,
    filtered_error_into,
    lyapunov_value,
    optimal_term_into,
)
from .robust import LAYER_CODES, METRIC_CODES, RobustTerm
from .sampling import LayerFloor, chattering_advice

__all__ = [
    "ChatteringWarning",
    "ComputedTorqueController",
    "ControlStep",
    "Controller",
    "MnifController",
    "OpenLoopController",
]

#: Laws of the fused step (``ControllerConstants.flags[0]``).
LAW_MNIF, LAW_COMPUTED_TORQUE = 0, 1
#: The inertia-weighted layer's code in ``ControllerConstants.flags[4]``.
METRIC_INERTIA = METRIC_CODES["inertia"]
#: The force feed-forward of (20) (``ControllerConstants.flags[5]``): the paper's M1* ẍ2d, or
#: M1* times the commanded acceleration (:func:`commanded_feed_forward`).
FEEDFORWARD_CODES = {"desired": 0, "commanded": 1}
FEEDFORWARD_COMMANDED = FEEDFORWARD_CODES["commanded"]
#: Tolerance [m] on ‖Φ(Ω(x2d))‖∞ for the desired configuration of the feed-forward. Ω(x2d)
#: only enters G1*(x2d) = G(Ω(x2d))[q1]: 1e-9 m moves it by ‖∂G/∂q‖·1e-9 ≈ 1e-8 N m on these
#: arms, and it lets the cubic extrapolation of the previous ticks' solutions pass without a
#: Newton step (a tighter bound would be met only by stepping every other tick, the
#: extrapolation amplifying the accepted residuals ~15 times).
OMEGA_TOL = 1e-9
#: Solutions Ω(x2d) kept from previous ticks to extrapolate the next one (cubic).
HISTORY = 4
#: Ticks between two evaluations of λmin(M2*) for the chattering prediction.
EIG_PERIOD = 50


class ChatteringWarning(UserWarning):
    """The boundary layer εφ(t) fell below what the sampled controller can realise.

    The message names the width, the limit ρ²Δt/(2λmin(M2*)), ρ and λmin(M2*) at that tick,
    and the remedies that apply to this controller's settings
    (:func:`~constrained_control.control.sampling.chattering_advice`). It is a prediction:
    the oscillation starts from round-off and is seen in the torque log later (``metrics.json``'s
    ``chattering_onset_s``).
    """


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


# ------------------------------------------------------------------------------ layouts
class ControllerConstants(NamedTuple):
    """The controller's constants (p position coordinates, m rows, nθ regressor columns).

    Attributes:
        flags: (6,) law (LAW_*), robust term on, online ρ bound on, layer code, layer metric
            (``robust.METRIC_CODES``), force feed-forward (:data:`FEEDFORWARD_CODES`).
        alpha, dt, force_gain, kp, kd, rho, epsilon, layer_rate, layer_floor, margin,
            disturbance_bound, omega_tol, ramp_time: (1,) each: α, Δt [s], Kλ [1/s], the
            computed-torque gains, ρ [N m] (fixed), ε, the layer's rate and floor, the ρ
            bound's margin κ and disturbance bound p̄ [N m], the Ω(x2d) tolerance [m], the
            force ramp [s].
        Rinv, T12, GA, K: (p, p) R⁻¹, Γ = T12, Γ/α and K.
        theta: (nθ,) the bound θ̄ on |Δθ|.
        lam_value: (m,) λd after the ramp [N].
    """

    flags: np.ndarray
    alpha: np.ndarray
    dt: np.ndarray
    force_gain: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    rho: np.ndarray
    epsilon: np.ndarray
    layer_rate: np.ndarray
    layer_floor: np.ndarray
    margin: np.ndarray
    disturbance_bound: np.ndarray
    omega_tol: np.ndarray
    ramp_time: np.ndarray
    Rinv: np.ndarray
    T12: np.ndarray
    GA: np.ndarray
    K: np.ndarray
    theta: np.ndarray
    lam_value: np.ndarray


class ControllerWork(NamedTuple):
    """The controller's work arrays and state (p, m, n as above).

    Attributes:
        x2d, xd2d, xdd2d: (p,) the reference sample.
        xt, xtd: (p,) x̃2 = x2 − x2d and its rate.
        r, tau21, tau22, a_cmd, bvec, u2: (p,) r (25), τ21 (53), τ22 (62),
            ẍ2d − (Γ/α) ẋ̃2, ẋ2d − (Γ/α) x̃2 and u2* (36).
        lam_d, corr, inert, pi_f, u1, integral, gamma_d: (m,) λd, J1⁻¹γ_d, the feed-forward's
            inertial part, the PI bracket of (20), u1*, ∫(λd − λ) dt (the loop's state) and
            γ(q, v_d).
        vd, ad, qdd_cmd, qd, tau: (n,) v_d = T2 ẋ2d, T2 ẍ2d, the commanded q̈ (for the
            regressor), Ω(x2d) (the Newton iterate) and τ.
        history: (HISTORY, n) Ω(x2d) of the last ticks (newest first); history_t their times.
        V, rho, width, m2_min, chattering_time, steps, history_count: (1,) each; the
            chattering time is −1 until predicted.
        J1d, J1dinv: (m, m) J1 at Ω(x2d) and its inverse (the Newton iteration's).
        S: (p, p) scratch of the eigenvalue bisection.
        L2, T2h, Mr: (p, p), (n, p), (p,) the inertia-weighted layer's Cholesky factor of M2*,
            T2 L⁻ᵀ and M2* r (or the columns of L⁻¹).
        acc: (p,) ẍ2c of the commanded feed-forward.
    """

    x2d: np.ndarray
    xd2d: np.ndarray
    xdd2d: np.ndarray
    xt: np.ndarray
    xtd: np.ndarray
    r: np.ndarray
    tau21: np.ndarray
    tau22: np.ndarray
    a_cmd: np.ndarray
    bvec: np.ndarray
    u2: np.ndarray
    lam_d: np.ndarray
    corr: np.ndarray
    inert: np.ndarray
    pi_f: np.ndarray
    u1: np.ndarray
    integral: np.ndarray
    gamma_d: np.ndarray
    vd: np.ndarray
    ad: np.ndarray
    qdd_cmd: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    history: np.ndarray
    history_t: np.ndarray
    V: np.ndarray
    rho: np.ndarray
    width: np.ndarray
    m2_min: np.ndarray
    chattering_time: np.ndarray
    steps: np.ndarray
    history_count: np.ndarray
    J1d: np.ndarray
    J1dinv: np.ndarray
    S: np.ndarray
    L2: np.ndarray
    T2h: np.ndarray
    Mr: np.ndarray
    acc: np.ndarray


class ControllerArrays(NamedTuple):
    """Everything a fused controller step reads and writes."""

    cm: ConstraintModelArrays
    part: PartitionArrays
    motion: MotionArrays
    cc: ControllerConstants
    cw: ConstraintWork
    cd: ConstraintWork
    rw: ReducedWork
    ctl: ControllerWork


@njit(cache=True, inline="always", error_model="numpy")
def controller_constants(ci, cf, oi, of, p, m, nth):
    """Views of the controller's constants from (oi, of); returns (constants, oi, of)."""
    flags, oi = take(ci, oi, 6)
    alpha, of = take(cf, of, 1)
    dt, of = take(cf, of, 1)
    force_gain, of = take(cf, of, 1)
    kp, of = take(cf, of, 1)
    kd, of = take(cf, of, 1)
    rho, of = take(cf, of, 1)
    epsilon, of = take(cf, of, 1)
    layer_rate, of = take(cf, of, 1)
    layer_floor, of = take(cf, of, 1)
    margin, of = take(cf, of, 1)
    disturbance_bound, of = take(cf, of, 1)
    omega_tol, of = take(cf, of, 1)
    ramp_time, of = take(cf, of, 1)
    Rinv, of = take2(cf, of, p, p)
    T12, of = take2(cf, of, p, p)
    GA, of = take2(cf, of, p, p)
    K, of = take2(cf, of, p, p)
    theta, of = take(cf, of, nth)
    lam_value, of = take(cf, of, m)
    cc = ControllerConstants(
        flags,
        alpha,
        dt,
        force_gain,
        kp,
        kd,
        rho,
        epsilon,
        layer_rate,
        layer_floor,
        margin,
        disturbance_bound,
        omega_tol,
        ramp_time,
        Rinv,
        T12,
        GA,
        K,
        theta,
        lam_value,
    )
    return cc, oi, of


@njit(cache=True, inline="always", error_model="numpy")
def controller_work(w, ow, n, m, p):
    """Views of the controller's work arrays from ow; returns (ControllerWork, ow)."""
    x2d, ow = take(w, ow, p)
    xd2d, ow = take(w, ow, p)
    xdd2d, ow = take(w, ow, p)
    xt, ow = take(w, ow, p)
    xtd, ow = take(w, ow, p)
    r, ow = take(w, ow, p)
    tau21, ow = take(w, ow, p)
    tau22, ow = take(w, ow, p)
    a_cmd, ow = take(w, ow, p)
    bvec, ow = take(w, ow, p)
    u2, ow = take(w, ow, p)
    lam_d, ow = take(w, ow, m)
    corr, ow = take(w, ow, m)
    inert, ow = take(w, ow, m)
    pi_f, ow = take(w, ow, m)
    u1, ow = take(w, ow, m)
    integral, ow = take(w, ow, m)
    gamma_d, ow = take(w, ow, m)
    vd, ow = take(w, ow, n)
    ad, ow = take(w, ow, n)
    qdd_cmd, ow = take(w, ow, n)
    qd, ow = take(w, ow, n)
    tau, ow = take(w, ow, n)
    history, ow = take2(w, ow, HISTORY, n)
    history_t, ow = take(w, ow, HISTORY)
    V, ow = take(w, ow, 1)
    rho, ow = take(w, ow, 1)
    width, ow = take(w, ow, 1)
    m2_min, ow = take(w, ow, 1)
    chattering_time, ow = take(w, ow, 1)
    steps, ow = take(w, ow, 1)
    history_count, ow = take(w, ow, 1)
    J1d, ow = take2(w, ow, m, m)
    J1dinv, ow = take2(w, ow, m, m)
    S, ow = take2(w, ow, p, p)
    L2, ow = take2(w, ow, p, p)
    T2h, ow = take2(w, ow, n, p)
    Mr, ow = take(w, ow, p)
    acc, ow = take(w, ow, p)
    ctl = ControllerWork(
        x2d,
        xd2d,
        xdd2d,
        xt,
        xtd,
        r,
        tau21,
        tau22,
        a_cmd,
        bvec,
        u2,
        lam_d,
        corr,
        inert,
        pi_f,
        u1,
        integral,
        gamma_d,
        vd,
        ad,
        qdd_cmd,
        qd,
        tau,
        history,
        history_t,
        V,
        rho,
        width,
        m2_min,
        chattering_time,
        steps,
        history_count,
        J1d,
        J1dinv,
        S,
        L2,
        T2h,
        Mr,
        acc,
    )
    return ctl, ow


@njit(cache=True, inline="always", error_model="numpy")
def controller_layout(ci, cf, w):
    """The layout of a fused controller (header k, m, n, p, K spline intervals, nθ)."""
    k, m, n, p, K, nth = ci[0], ci[1], ci[2], ci[3], ci[4], ci[5]
    cm, oi, of = constraint_model(ci, cf, 6, 0, k, m, n)
    part, oi = partition_model(ci, oi, m, p)
    motion, oi, of = motion_arrays(ci, cf, oi, of, p, K)
    cc, oi, of = controller_constants(ci, cf, oi, of, p, m, nth)
    cw, ow = constraint_work(w, 0, k, m, n)
    cd, ow = constraint_work(w, ow, k, m, n)
    rw, ow = reduced_work(w, ow, n, m, p)
    ctl, ow = controller_work(w, ow, n, m, p)
    return ControllerArrays(cm, part, motion, cc, cw, cd, rw, ctl), oi, of, ow


# ------------------------------------------------------------------- compiled formulas
@njit(cache=True, inline="always", error_model="numpy")
def motion_law(rw, cc, ctl):
    r"""u2* of (36) without τ22 into ``ctl.u2``, with r (25), τ21 (53) and V (42).

    .. math::

        u_2^* = M_2^*(\ddot x_{2d} - \tfrac{\Gamma}{\alpha}\dot{\tilde x}_2)
              + C_2^*(\dot x_{2d} - \tfrac{\Gamma}{\alpha}\tilde x_2) + G_2^*
              + \tfrac{1}{\alpha}\tau_{21}
    """
    p = ctl.xt.shape[0]
    alpha = cc.alpha[0]
    filtered_error_into(alpha, cc.T12, ctl.xtd, ctl.xt, ctl.r)
    optimal_term_into(cc.Rinv, ctl.r, ctl.tau21)
    for i in range(p):
        ga = 0.0
        gb = 0.0
        for j in range(p):
            ga += cc.GA[i, j] * ctl.xtd[j]
            gb += cc.GA[i, j] * ctl.xt[j]
        ctl.a_cmd[i] = ctl.xdd2d[i] - ga
        ctl.bvec[i] = ctl.xd2d[i] - gb
    for i in range(p):
        acc = rw.G2[i] + ctl.tau21[i] / alpha
        for j in range(p):
            acc += rw.M2[i, j] * ctl.a_cmd[j] + rw.C2[i, j] * ctl.bvec[j]
        ctl.u2[i] = acc
    ctl.V[0] = lyapunov_value(rw.M2, cc.K, ctl.r, ctl.xt)


@njit(cache=True, inline="always", error_model="numpy")
def computed_torque_law(rw, cc, ctl, xdot2):
    r"""The computed-torque baseline: :math:`u_2^* = M_2^*(\ddot x_{2d} - K_d\dot{\tilde x}_2
    - K_p\tilde x_2) + C_2^*\dot x_2 + G_2^*`; ``a_cmd`` is the bracket."""
    p = ctl.xt.shape[0]
    kp, kd = cc.kp[0], cc.kd[0]
    for i in range(p):
        ctl.a_cmd[i] = ctl.xdd2d[i] - kd * ctl.xtd[i] - kp * ctl.xt[i]
        ctl.tau21[i] = 0.0
    for i in range(p):
        acc = rw.G2[i]
        for j in range(p):
            acc += rw.M2[i, j] * ctl.a_cmd[j] + rw.C2[i, j] * xdot2[j]
        ctl.u2[i] = acc
    ctl.V[0] = np.nan


@njit(cache=True, inline="always", error_model="numpy")
def feed_forward(rw, part, ctl, tau_d, G_d):
    r"""The feed-forward of (20) into ``ctl.inert``: :math:`[\mathrm{RNEA}(q, v_d,
    T_2\ddot x_{2d}) - G(q)]_{q_1} - M_{q_1q_1}J_1^{-1}\gamma_d + G(\Omega(x_{2d}))_{q_1}`."""
    m = part.f_idx.shape[0]
    for i in range(m):
        acc = 0.0
        for j in range(m):
            acc += rw.J1inv[i, j] * ctl.gamma_d[j]
        ctl.corr[i] = acc
    for i in range(m):
        fi = part.f_idx[i]
        acc = 0.0
        for j in range(m):
            acc += rw.M[fi, part.f_idx[j]] * ctl.corr[j]
        ctl.inert[i] = tau_d[fi] - acc - rw.G[fi] + G_d[fi]


@njit(cache=True, inline="always", error_model="numpy")
def commanded_feed_forward(rw, ctl, tau2, alpha):
    r"""The feed-forward of ``force_feedforward = "commanded"`` into ``ctl.inert``: the force
    equation (9) at the measured state and the acceleration the motion law commands,

    .. math::

        M_1^*(x_2)\,\ddot x_{2c} + C_1^*(x_2, \dot x_2)\,\dot x_2 + G_1^*(x_2), \qquad
        \ddot x_{2c} = M_2^{*-1}(u_2^* + \tau_{22}/\alpha - C_2^*\dot x_2 - G_2^*),

    in place of (20)'s :math:`M_1^*\ddot x_{2d} + C_1^*(x_2, \dot x_{2d})\dot x_{2d} +
    G_1^*(x_{2d})`: in the nominal model λ = λd + Kλ ∫λ̃ then holds at every state, where (20)
    adds :math:`J_1^{-\top}M_1^*(\ddot x_2 - \ddot x_{2d})` and the velocity and position
    errors' terms. ``ctl.acc`` receives ẍ2c, ``ctl.L2`` the Cholesky factor of M2*. Returns
    False when M2* is not positive definite."""
    p = ctl.acc.shape[0]
    m = ctl.inert.shape[0]
    for i in range(p):
        acc = ctl.u2[i] + tau2[i] / alpha - rw.G2[i]
        for j in range(p):
            acc -= rw.C2[i, j] * (ctl.xtd[j] + ctl.xd2d[j])
        ctl.acc[i] = acc
    if not cholesky(rw.M2, ctl.L2, False):
        return False
    solve_lower(ctl.L2, ctl.acc, ctl.acc)
    solve_lower_transposed(ctl.L2, ctl.acc, ctl.acc)
    for i in range(m):
        acc = rw.G1[i]
        for j in range(p):
            acc += rw.M1[i, j] * ctl.acc[j] + rw.C1[i, j] * (ctl.xtd[j] + ctl.xd2d[j])
        ctl.inert[i] = acc
    return True


@njit(cache=True, inline="always", error_model="numpy")
def assemble_torque(rw, part, ctl, tau2, alpha):
    r"""τ from u1* = τ[q1] and u2* = T2ᵀ τ (with the robust term ``tau2``/α added to u2*):
    τ[q2] = u2* − (∂Ω/∂q2)ᵀ u1*."""
    m, p = part.f_idx.shape[0], part.p_idx.shape[0]
    for i in range(m):
        ctl.tau[part.f_idx[i]] = ctl.u1[i]
    for j in range(p):
        acc = 0.0
        for i in range(m):
            acc += rw.T2[part.f_idx[i], j] * ctl.u1[i]
        ctl.tau[part.p_idx[j]] = ctl.u2[j] + tau2[j] / alpha - acc


@njit(cache=True, inline="always", error_model="numpy")
def predict_desired_configuration(t, q, part, rw, ctl):
    r"""A first guess of Ω(x2d(t)) into ``ctl.qd``: q2 = x2d, and q1 from the solutions of
    the previous ticks.

    At the time of the newest solution, that solution; at equal steps after k ≥ 2 of them,
    the polynomial extrapolation of degree k − 1 (k ≤ :data:`HISTORY`: cubic, error
    O(Δt⁴ q⁗) ≈ 1e-12 rad at 1 kHz); otherwise the first-order guess
    :math:`q_1 + \partial\Omega/\partial q_2\,(x_{2d} - x_2)` at the measured state.
    """
    n = q.shape[0]
    m, p = part.f_idx.shape[0], part.p_idx.shape[0]
    count = int(ctl.history_count[0])
    ht = ctl.history_t
    for i in range(n):
        ctl.qd[i] = q[i]
    if count >= 1 and t == ht[0]:
        for i in range(m):
            ctl.qd[part.f_idx[i]] = ctl.history[0, part.f_idx[i]]
    else:
        # how many of the newest solutions are equally spaced, one step apart from t
        dt0 = t - ht[0]
        k = 1 if count >= 1 and dt0 > 0.0 else 0
        while k < count and abs((ht[k - 1] - ht[k]) - dt0) <= 1e-9 * (1.0 + dt0):
            k += 1
        if k >= 2:
            # Newton's backward extrapolation: coefficients (-1)^(j+1) C(k, j+1), j = 0..k-1
            for i in range(m):
                f = part.f_idx[i]
                acc = 0.0
                c = 1.0
                for j in range(k):
                    c = c * (k - j) / (j + 1)  # C(k, j + 1)
                    acc += (c if j % 2 == 0 else -c) * ctl.history[j, f]
                ctl.qd[f] = acc
        else:
            for i in range(m):
                f = part.f_idx[i]
                acc = 0.0
                for j in range(p):
                    acc += rw.T2[f, j] * (ctl.x2d[j] - q[part.p_idx[j]])
                ctl.qd[f] = q[f] + acc
    for j in range(p):
        ctl.qd[part.p_idx[j]] = ctl.x2d[j]


@njit(cache=True, inline="always", error_model="numpy")
def remember_desired_configuration(t, ctl):
    """Keep the converged Ω(x2d(t)) as the newest solution (a repeated time replaces it)."""
    n = ctl.qd.shape[0]
    H = ctl.history.shape[0]
    if not (ctl.history_count[0] >= 1.0 and t == ctl.history_t[0]):
        for r in range(H - 1, 0, -1):
            ctl.history_t[r] = ctl.history_t[r - 1]
            for i in range(n):
                ctl.history[r, i] = ctl.history[r - 1, i]
        ctl.history_count[0] = min(ctl.history_count[0] + 1.0, float(H))
    ctl.history_t[0] = t
    for i in range(n):
        ctl.history[0, i] = ctl.qd[i]


@njit(cache=True, inline="always", error_model="numpy")
def smallest_eigenvalue(A, S):
    r"""λmin of a small symmetric positive semi-definite A, by bisection on the
    positive-definiteness of A − sI (a Cholesky attempt in the scratch S per step; 60 steps
    from [0, trace A] give ~1e-18 relative resolution). Returns 0 when A is not PD."""
    n = A.shape[0]
    if n == 1:
        return A[0, 0]
    lo, hi = 0.0, 0.0
    for i in range(n):
        hi += A[i, i]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        pd = True
        for j in range(n):
            s = A[j, j] - mid
            for k in range(j):
                s -= S[j, k] * S[j, k]
            if not s > 0.0:
                pd = False
                break
            S[j, j] = math.sqrt(s)
            for i in range(j + 1, n):
                t = A[i, j]
                for k in range(j):
                    t -= S[i, k] * S[j, k]
                S[i, j] = t / S[j, j]
        if pd:
            lo = mid
        else:
            hi = mid
    return lo


@njit(cache=True, inline="always", error_model="numpy")
def predict_chattering(t, rw, cc, ctl, rho, width):
    r"""Record (once) the time at which εφ(t) falls below the sampled-stability limit
    :math:`\rho^2\Delta t/(2\lambda_{\min}(M_2^*))` (see robust.chattering_limit);
    λmin(M2*) is refreshed every EIG_PERIOD ticks. With the inertia-weighted layer the loop
    is the Euclidean one in coordinates where M2* = I: the limit is :math:`\hat\rho^2\Delta
    t/2`."""
    if ctl.chattering_time[0] >= 0.0:
        return
    if cc.flags[4] == METRIC_INERTIA:
        ctl.m2_min[0] = 1.0
    else:
        steps = int(ctl.steps[0])
        if steps % EIG_PERIOD == 0 or not ctl.m2_min[0] > 0.0:
            ctl.m2_min[0] = smallest_eigenvalue(rw.M2, ctl.S)
    lam = ctl.m2_min[0]
    if lam > 0.0:
        limit = rho * rho * cc.dt[0] / (2.0 * lam)
        if width < limit:
            ctl.chattering_time[0] = t


# --------------------------------------------------------------------------- the classes
_EMPTY1 = np.zeros(0)
_EMPTY2 = np.zeros((0, 0))


class _FusedStep:
    """The fused step shared by the Mnif and computed-torque controllers.

    Owns its Pinocchio Data (of the nominal model) and its packed arrays; the reduced model
    it is given provides the constraint's constants and the partition (frozen at
    :meth:`reset`). Each method holds the controller's lock (the module's "Threads").
    """

    dynamics: ReducedDynamics
    reference: TaskReference
    rate: float
    name: str
    force_feedforward: str
    chattering_time: float | None

    def _build(
        self,
        law: int,
        gains: RiccatiGains | None,
        force_gain: float,
        robust: RobustTerm | None,
        rho_bound: RegressorBound | None,
        kp: float,
        kd: float,
    ) -> None:
        from .. import compiled

        dyn = self.dynamics
        if not isinstance(dyn, ReducedDynamics):
            raise StateError(f"dynamics must be a ReducedDynamics, got {type(dyn).__name__}")
        self._lock = threading.RLock()
        self._law = law
        self._gains = gains
        self._force_gain = force_gain
        self._robust = robust
        self._rho_bound = rho_bound
        self._kp, self._kd = kp, kd
        self.dt = 1.0 / self.rate
        self._kernels = compiled.loop()
        self._model = dyn.robot.model
        self._data = self._model.createData()
        self._frames_q = FrameInputs(self._model, dyn.constraint.frame_ids)
        self._frames_d = FrameInputs(self._model, dyn.constraint.frame_ids)
        self._packed: Any = None
        self._ready = False
        self._steps = 0

    def _setup(self) -> None:
        """Pack the constants (after the partition is frozen)."""
        dyn = self.dynamics
        part = dyn.partition
        assert part is not None
        n, m = dyn.n, dyn.m
        p = n - m
        parts = self.reference.motion.pack()
        K = parts.breaks.size - 1
        bound = self._rho_bound
        nth = 0 if bound is None else int(np.asarray(bound.theta_bound).size)
        packed = allocate(controller_layout, [dyn.constraint.k, m, n, p, K, nth], work=True)
        a: ControllerArrays = packed.views
        dyn.constraint.fill_model(a.cm)
        a.part.f_idx[:] = part.force
        a.part.p_idx[:] = part.position
        fill_motion(a.motion, parts)
        cc = a.cc
        robust = self._robust
        cc.flags[0] = self._law
        cc.flags[1] = 1 if robust is not None else 0
        cc.flags[2] = 1 if (robust is not None and bound is not None) else 0
        cc.flags[3] = LAYER_CODES[robust.layer.kind] if robust is not None else 0
        cc.flags[4] = METRIC_CODES[robust.metric] if robust is not None else 0
        cc.flags[5] = FEEDFORWARD_CODES[self.force_feedforward]
        g = self._gains
        cc.alpha[0] = g.alpha if g is not None else 1.0
        cc.dt[0] = self.dt
        cc.force_gain[0] = self._force_gain
        cc.kp[0], cc.kd[0] = self._kp, self._kd
        if robust is not None:
            cc.rho[0] = robust.rho
            cc.epsilon[0] = robust.epsilon
            cc.layer_rate[0] = robust.layer.rate
            cc.layer_floor[0] = robust.layer.floor
        if bound is not None:
            cc.margin[0] = bound.margin
            cc.disturbance_bound[0] = bound.disturbance_bound
            cc.theta[:] = np.asarray(bound.theta_bound, dtype=float).reshape(-1)
        cc.omega_tol[0] = OMEGA_TOL
        cc.ramp_time[0] = self.reference.force.ramp_time
        value = np.asarray(self.reference.force.value, dtype=float).reshape(-1)
        if value.size != m:
            raise StateError(f"the desired force has {value.size} values for {m} rows")
        cc.lam_value[:] = value
        if g is not None:
            cc.Rinv[:] = g.Rinv
            cc.T12[:] = g.T12
            cc.GA[:] = g.T12 / g.alpha
            cc.K[:] = g.K
        self._packed = packed
        self._a = a
        self._zero = np.zeros(n)
        self._Ydummy = np.zeros((n, max(nth, 1)))
        self._shape = (n,)
        self._mshape = (m,)
        # V, rho and width are consecutive in the work array: read them in one call
        ctl = a.ctl
        work = packed.w
        assert work is not None
        base = work.__array_interface__["data"][0]
        at = (ctl.V.__array_interface__["data"][0] - base) // 8
        self._outputs = work[at : at + 3]
        assert self._outputs.base is not None and np.shares_memory(self._outputs, ctl.width)
        self._ready = True
        self._compute = self._make_compute()

    def __reduce_ex__(self, protocol: Any) -> Any:
        raise NotPicklable(
            type(self).__name__,
            "pickle the spec's path (and the overrides) and build the experiment where it runs "
            "(load_experiment(path, ...))",
        )

    def reset(self, q0: np.ndarray) -> None:
        """Zero the controller's state (force integral, Ω history, chattering) for a run that
        starts at ``q0``, and freeze the partition: the one chosen at ``q0`` when none is
        chosen yet, else the one set (a frozen partition is kept).

        Raises:
            StateError: ``q0`` is not nq finite numbers.
        """
        q0, _ = check_state(self.dynamics.robot, q0)
        with self._lock:
            self.dynamics.freeze_partition(q0)
            self._setup()
            self.chattering_time = None
            self._a.ctl.chattering_time[0] = -1.0
            self._steps = 0

    def warm_up(self, q0: np.ndarray, v0: np.ndarray, lam: np.ndarray) -> None:
        """Run one step (compiling the kernels, or loading them from the cache), then reset:
        the controller's state is as after :meth:`reset`."""
        with self._lock, warnings.catch_warnings():
            warnings.simplefilter("ignore", ChatteringWarning)
            self.step(0.0, q0, v0, lam)
            if self._ready:  # once more, through the Newton iteration for Ω (tolerance 0)
                self._a.cc.omega_tol[0] = 0.0
                try:
                    self.step(0.0, q0, v0, lam)
                finally:
                    self._a.cc.omega_tol[0] = OMEGA_TOL
        self.reset(q0)

    @property
    def integral(self) -> np.ndarray:
        """∫(λd − λ) dt (m,) [N s], the force loop's state (a copy)."""
        with self._lock:
            if not self._ready:
                return np.zeros(self.dynamics.m)
            return self._a.ctl.integral.copy()

    def step(self, t: float, q: np.ndarray, v: np.ndarray, lam: np.ndarray) -> ControlStep:
        """Torques for the measured state (q, v) and multipliers λ at time t [s].

        Raises:
            StateError: t is not a finite number, q or v not nq finite numbers, λ not m finite
                numbers (one per constraint row).
        """
        with self._lock:
            if not self._ready:  # step before reset: choose and freeze the partition here
                self.reset(q)
            self._compute(t, q, v, lam)
            ctl = self._a.ctl
            V, rho, width = self._outputs.tolist()
            if self._robust is None:
                rho, width = 0.0, math.nan
            return ControlStep(ctl.tau.copy(), ctl.x2d.copy(), ctl.lam_d.copy(), V, rho, width)

    def compute_torque(self, t: float, q: np.ndarray, v: np.ndarray, lam: np.ndarray) -> None:
        """The step without packaging its result (read it from :attr:`arrays`): for loops."""
        with self._lock:
            if not self._ready:
                self.reset(q)
            self._compute(t, q, v, lam)

    def _make_compute(self) -> Callable[[float, np.ndarray, np.ndarray, np.ndarray], None]:
        """The step's Python part as a closure over everything it reads (local lookups only):
        the state's checks, the Pinocchio calls and the two kernels."""
        model, data = self._model, self._data
        k = self._kernels
        terms, torque = bind(k.controller_terms), bind(k.controller_torque)
        pk = self._packed
        ci, cf, w = pk.ci, pk.cf, pk.w
        ctl = self._a.ctl
        vd, ad, qdd_cmd, qd = ctl.vd, ctl.ad, ctl.qdd_cmd, ctl.qd
        zero, Ydummy = self._zero, self._Ydummy
        bound = bool(self._a.cc.flags[2])
        robot = self.dynamics.robot
        fr, fd = self._frames_q, self._frames_d
        single = fr.single
        fid = fr.frame_ids[0]
        jac_tv, crba = pin.computeJointJacobiansTimeVariation, pin.crba
        coriolis, gravity = pin.computeCoriolisMatrix, pin.computeGeneralizedGravity
        fk, rnea, regressor = pin.forwardKinematics, pin.rnea, pin.computeJointTorqueRegressor
        place, fjac, fdjac = (
            pin.updateFramePlacement,
            pin.getFrameJacobian,
            pin.getFrameJacobianTimeVariation,
        )
        facc, fvel, lwa = pin.getFrameClassicalAcceleration, pin.getFrameVelocity, _LWA
        shape, mshape, f64, ndarray = self._shape, self._mshape, np.dtype(np.float64), np.ndarray
        newton_needed = int(KernelStatus.NEWTON_NEEDED)
        chattering = ctl.chattering_time
        iterate = self._iterate_omega
        m = self.dynamics.m

        def compute(t: float, q: np.ndarray, v: np.ndarray, lam: np.ndarray) -> None:
            if not (type(t) is float and t - t == 0.0):  # NaN and inf give NaN
                t = _finite_time(t)
            if not (
                type(q) is ndarray
                and type(v) is ndarray
                and q.dtype == f64
                and v.dtype == f64
                and q.shape == shape
                and v.shape == shape
                and q.flags.c_contiguous
                and v.flags.c_contiguous
            ):
                q, v = check_state(robot, q, v)
            if type(lam) is not ndarray or lam.dtype != f64 or lam.shape != mshape:
                lam = _measured_force(lam, m)
            for x in lam.tolist():
                if x - x != 0.0:  # NaN or infinite
                    raise StateError(
                        f"lam has NaN or infinite entries ({echo(lam.tolist())}); give the "
                        "measured contact force, m finite numbers [N]"
                    )
            jac_tv(model, data, q, v)
            if single:
                H4 = place(model, data, fid).homogeneous
                J6 = fjac(model, data, fid, lwa)
                dJ6 = fdjac(model, data, fid, lwa)
            else:
                H4, J6, dJ6 = fr.placements(data), fr.jacobians(data), fr.jacobian_rates(data)
            status = terms(
                t, q, v, H4, J6, dJ6, crba(model, data, q), coriolis(model, data, q, v),
                gravity(model, data, q), ci, cf, w,
            )  # fmt: skip
            if status:
                self._fail(status)
            fk(model, data, q, vd, zero)
            if single:
                A6 = facc(model, data, fid, lwa).vector
                V6 = fvel(model, data, fid, lwa).vector
            else:
                A6, V6 = fr.motions(data)
            tau_d = rnea(model, data, q, vd, ad)
            Y = regressor(model, data, q, v, qdd_cmd) if bound else Ydummy
            fk(model, data, qd)
            Hd = place(model, data, fid).homogeneous if single else fd.placements(data)
            G_d = gravity(model, data, qd)
            status = torque(t, H4, A6, V6, tau_d, Hd, G_d, Y, lam, ci, cf, w)
            if status == newton_needed:
                status = iterate(t, H4, A6, V6, tau_d, Y, lam)
            if status:
                self._fail(status)
            if chattering[0] >= 0.0 and self.chattering_time is None:
                self._warn_chattering(float(chattering[0]))

        return compute

    def _iterate_omega(self, t, H4, A6, V6, tau_d, Y, lam):
        """Newton steps on Ω(x2d) when the predicted point misses the tolerance, then the
        second kernel again; the readable damped Newton of ReducedDynamics as a last resort."""
        model, data, k = self._model, self._data, self._kernels
        fd = self._frames_d
        pk = self._packed
        ci, cf, w = pk.ci, pk.cf, pk.w
        ctl = self._a.ctl
        qd = ctl.qd
        for _ in range(6):
            pin.computeJointJacobians(model, data, qd)
            status = k.controller_newton(fd.placements(data), fd.jacobians(data), ci, cf, w)
            if status not in (KernelStatus.OK, KernelStatus.NEWTON_NEEDED):
                return status
            pin.forwardKinematics(model, data, qd)
            Hd = fd.placements(data)
            G_d = pin.computeGeneralizedGravity(model, data, qd)
            status = k.controller_torque(t, H4, A6, V6, tau_d, Hd, G_d, Y, lam, ci, cf, w)
            if status != KernelStatus.NEWTON_NEEDED:
                return status
        qd[:] = self.dynamics.solve_omega(qd.copy()).q
        pin.forwardKinematics(model, data, qd)
        Hd = fd.placements(data)
        G_d = pin.computeGeneralizedGravity(model, data, qd)
        ctl.history_count[0] = 0.0  # the iteration failed: do not extrapolate from it
        self._a.cc.omega_tol[0] = 1e300  # accept this solution ...
        status = k.controller_torque(t, H4, A6, V6, tau_d, Hd, G_d, Y, lam, ci, cf, w)
        self._a.cc.omega_tol[0] = OMEGA_TOL  # ... then demand the tolerance again
        return status

    @property
    def arrays(self) -> ControllerArrays:
        """The packed arrays of the last step (views; valid until the next step)."""
        return self._a

    def _warn_chattering(self, t: float) -> None:
        ctl = self._a.ctl
        self.chattering_time = t
        rho, width, lam = float(ctl.rho[0]), float(ctl.width[0]), float(ctl.m2_min[0])
        limit = rho * rho * self.dt / (2.0 * lam)
        advice = ""
        if self._robust is not None:
            part = self.dynamics.partition
            names = part.position_names if part is not None else []
            auto = getattr(self, "auto_layer", None)
            advice = "; " + chattering_advice(
                self._robust, self.rate, width, limit, self._a.rw.M2.copy(), names, auto
            )
        if self._robust is not None and self._robust.metric == "inertia":
            what = (
                f"the inertia-weighted layer's sampled-stability limit rho^^2 dt / 2 = "
                f"{limit:.3g} (rho^ = {rho:.3g} N m/sqrt(kg m^2), the bound in the M2*^-1 norm)"
            )
        else:
            what = (
                f"the sampled-stability limit rho^2 dt / (2 lambda_min(M2*)) = {limit:.3g} "
                f"(rho = {rho:.3g} N m, lambda_min(M2*) = {lam:.3g} kg m^2)"
            )
        warnings.warn(
            f"t = {t:.3f} s: the robust term's boundary layer eps*phi(t) = {width:.3g} fell "
            f"below {what}: the sampled controller will chatter once round-off has grown"
            f"{advice}",
            ChatteringWarning,
            stacklevel=4,
        )

    def _fail(self, status: int) -> None:
        a = self._a
        if status == KernelStatus.NON_FINITE:
            raise StateError("q or v has NaN or infinite entries (or absurdly large ones)")
        if status == KernelStatus.SINGULAR_PARTITION:
            part = self.dynamics.partition
            raise singular_partition_error(float(a.rw.cond[0]), part.force_names if part else [])
        if status == KernelStatus.SINGULAR_POINT:
            bad = int(max(a.cw.scratch[7], a.cd.scratch[7]))
            kind = self.dynamics.constraint.constraints[bad].surface.surface_kind
            raise singular_point_error(kind)
        if status == KernelStatus.INVALID_RHO:
            raise InvalidGains(
                "robust_parameter",
                f"rho = {float(a.ctl.rho[0])!r} is invalid; rho must be finite and ≥ 0",
            )
        raise StateError(f"the controller step failed ({KernelStatus(status).name})")


@dataclass(eq=False, repr=False)
class MnifController(_FusedStep):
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
        auto_layer: The automatic layer (``epsilon = "auto"``,
            :func:`~constrained_control.control.sampling.layer_floor`) that set ``robust``'s ε,
            or None; it words the remedies of a :class:`ChatteringWarning`.
        force_feedforward: ``"desired"`` (the paper's (20): M1* ẍ2d) or ``"commanded"`` (M1*
            times the acceleration the motion law commands, :func:`commanded_feed_forward`).

    Attributes:
        chattering_time: Time [s] at which εφ(t) fell below the sampled-stability limit
            ρ² Δt / (2 λmin(M2*)) (conventions §4), or None.
    """

    dynamics: ReducedDynamics
    reference: TaskReference
    gains: RiccatiGains
    force_gain: float
    robust: RobustTerm | None = None
    rate: float = 1000.0
    rho_bound: RegressorBound | None = None
    name: str = "mnif"
    auto_layer: LayerFloor | None = None
    force_feedforward: str = "desired"
    chattering_time: float | None = field(default=None, init=False)

    def __repr__(self) -> str:
        g = self.gains
        rb = self.robust
        if rb is None:
            robust = "no robust term"
        else:
            rho = "online bound" if self.rho_bound is not None else f"{rb.rho:g} N m"
            auto = " (auto)" if self.auto_layer is not None else ""
            robust = (
                f"rho = {rho}, eps = {rb.epsilon:.3g}{auto}, {rb.layer.kind} layer"
                f"{', inertia metric' if rb.metric == 'inertia' else ''}"
            )
        return (
            f"MnifController({self.name}: {self.dynamics.robot.name}, p = {g.p}, "
            f"{self.rate:g} Hz; alpha = {g.alpha:g}, K_lambda = {self.force_gain:g}; {robust})"
        )

    def __post_init__(self) -> None:
        if not (isinstance(self.rate, int | float) and math.isfinite(self.rate) and self.rate > 0):
            raise InvalidGains("rate", f"control rate must be > 0 Hz, got {self.rate}")
        if not (math.isfinite(self.force_gain) and self.force_gain > 0.0):
            raise InvalidGains(
                "force_gain",
                f"force gain K_lambda = {self.force_gain} must be > 0 (the paper: ~20)",
            )
        p = self.dynamics.n - self.dynamics.m
        if self.gains.p != p:
            raise InvalidGains(
                "shape", f"gains are for p = {self.gains.p} position coordinates, the model has {p}"
            )
        if self.reference.motion.p != p:
            raise InvalidGains(
                "shape",
                f"the reference moves {self.reference.motion.p} coordinates, the model has {p}",
            )
        _check_feedforward(self.force_feedforward)
        self._build(LAW_MNIF, self.gains, self.force_gain, self.robust, self.rho_bound, 0.0, 0.0)


@dataclass(eq=False, repr=False)
class ComputedTorqueController(_FusedStep):
    """Baseline: computed torque with a PD on x̃2 and the force feed-forward (no integral).

    u2* = M2*(ẍ2d − Kd ẋ̃2 − Kp x̃2) + C2* ẋ2 + G2*, u1* = −J1ᵀ λd + feed-forward of (20).

    Args:
        dynamics: The nominal reduced model.
        reference: x2d(t) and λd(t).
        kp: Position gain [1/s²].
        kd: Velocity gain [1/s].
        rate: Control rate [Hz].
        force_feedforward: As :class:`MnifController`'s.
    """

    dynamics: ReducedDynamics
    reference: TaskReference
    kp: float = 100.0
    kd: float = 20.0
    rate: float = 1000.0
    name: str = "computed_torque"
    force_feedforward: str = "desired"
    chattering_time: float | None = field(default=None, init=False)

    def __repr__(self) -> str:
        return (
            f"ComputedTorqueController({self.dynamics.robot.name}, {self.rate:g} Hz; "
            f"kp = {self.kp:g}, kd = {self.kd:g})"
        )

    def __post_init__(self) -> None:
        for what, value in (("kp", self.kp), ("kd", self.kd), ("rate", self.rate)):
            if not (math.isfinite(value) and value > 0):
                raise InvalidGains(what, f"computed-torque {what} must be > 0, got {value}")
        _check_feedforward(self.force_feedforward)
        self._build(LAW_COMPUTED_TORQUE, None, 1.0, None, None, float(self.kp), float(self.kd))


def _finite_time(t: Any) -> float:
    """``t`` as a finite float, or StateError."""
    try:
        value = float(t)
    except (TypeError, ValueError) as exc:
        raise StateError(f"t must be a number of seconds, got {type(t).__name__}") from exc
    if not math.isfinite(value):
        raise StateError(f"t must be a finite number of seconds, got {value}")
    return value


def _measured_force(lam: Any, m: int) -> np.ndarray:
    """λ as m float64 values (a scalar is broadcast), or StateError."""
    try:
        return np.ascontiguousarray(np.broadcast_to(np.asarray(lam, dtype=float), (m,)))
    except (TypeError, ValueError) as exc:
        raise StateError(
            f"lam must be {m} numbers (one per constraint row) or one number, got "
            f"{type(lam).__name__} {echo(lam)}"
        ) from exc


def _check_feedforward(value: str) -> None:
    if value not in FEEDFORWARD_CODES:
        raise InvalidGains(
            "force_feedforward",
            f"unknown force feed-forward {value!r}; valid: {', '.join(FEEDFORWARD_CODES)}",
        )


@dataclass(eq=False, repr=False)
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

    def __repr__(self) -> str:
        return f"OpenLoopController({self.dynamics.robot.name})"

    def reset(self, q0: np.ndarray) -> None:
        """Freeze the partition chosen at q0."""
        dyn = self.dynamics
        dyn.freeze_partition(q0)
        self._m = dyn.m

    def step(self, t: float, q: np.ndarray, v: np.ndarray, lam: np.ndarray) -> ControlStep:
        """τ(t); x2d is reported as the current x2 (there is no reference)."""
        part = self.dynamics.partition
        assert part is not None
        tau = np.asarray(self.torque(t), dtype=float)
        return ControlStep(tau, q.take(part.p_idx), np.zeros(self._m), math.nan, 0.0, math.nan)


Controller = MnifController | ComputedTorqueController | OpenLoopController
