"""The fused closed loop: every compiled entry point of the toolkit, in one place.

Each entry point is a short composition of the compiled functions that sit next to their
classes — constraint rows (:mod:`~constrained_control.constraint`), the reduction
(:mod:`~constrained_control.reduced`), the references (:mod:`~constrained_control.trajectory`),
the control law (:mod:`~constrained_control.control`), the truth plant
(:mod:`~constrained_control.simulation.plant`) — between two Pinocchio calls, so that a
control step or a plant stage costs one kernel call per gap between Pinocchio calls. The
readable API (``ConstraintSet``, ``ReducedDynamics``, the controllers' ``step``, the plant's
``evaluate``) and the closed loop call these same entry points: there is no second copy.

This file is not imported as a module. :mod:`constrained_control.compiled` writes its text,
followed by the generated dispatches over the surface registry (``surface_rows(kind, prm, p,
pdot, h, N, H)`` for kinds of the point, ``frame_rows(kind, prm, p, R, pdot, omega, h, N, W,
H, Hw)`` for kinds of the frame's rotation, ``surface_third(kind, ...)`` for the third
derivative a tool axis needs), into a module of the user's cache folder, and imports that;
numba caches its machine code there. (It contains no ``from __future__`` import for that
reason.)

Every entry point returns a :class:`~constrained_control.errors.KernelStatus` (or, where
documented, a plain result) and writes into the packed arrays it is given.
"""

from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from constrained_control.constraint import (
    MODE_DRIFT,
    MODE_DYNAMICS,
    MODE_JACOBIAN,
    MODE_PHI,
    MODE_TERMS,
    ROWS_FRAME,
    ROWS_POINT,
    _constraint_set_layout,
    axis_rows,
    frame_point,
    frame_rotation,
    joint_point,
    joint_rotation,
    tool_vectors,
    write_rows,
)
from constrained_control.control.bounds import (
    inertia_weighted_bound,
    inertia_weighted_rho,
    regressor_bound,
)
from constrained_control.control.controller import (
    FEEDFORWARD_COMMANDED,
    LAW_MNIF,
    METRIC_INERTIA,
    assemble_torque,
    commanded_feed_forward,
    computed_torque_law,
    controller_layout,
    feed_forward,
    motion_law,
    predict_chattering,
    predict_desired_configuration,
    remember_desired_configuration,
)
from constrained_control.control.force import force_loop_update
from constrained_control.control.robust import (
    layer_profile,
    robust_term_inertia_into,
    robust_term_into,
)
from constrained_control.errors import KernelStatus
from constrained_control.layout import KERNEL
from constrained_control.reduced import (
    SINGULAR_CONDITION,
    forward_from_terms,
    invert_small,
    partition_inverse,
    reduce_dynamics,
    reduced_layout,
    tangent_basis,
    tangent_basis_rate,
)
from constrained_control.simulation.plant import (
    baumgarte_drift,
    check_contact,
    constrained_acceleration,
    plant_layout,
    rk4_stage,
    start_step,
    total_torque,
)
from constrained_control.trajectory import sample_force, sample_motion

#: The entry points (what compiled.loop checks for cached machine code).
ENTRY_POINTS = (
    "constraint_rows",
    "reduced_terms",
    "newton_terms",
    "reduced_forward",
    "controller_terms",
    "controller_newton",
    "controller_torque",
    "plant_stage",
    "plant_reuse",
)

#: Plain-int copies of the statuses (a returned IntEnum member would be boxed through pickle).
OK = int(KernelStatus.OK)
NON_FINITE = int(KernelStatus.NON_FINITE)
SINGULAR_PARTITION = int(KernelStatus.SINGULAR_PARTITION)
INVALID_RHO = int(KernelStatus.INVALID_RHO)
SINGULAR_POINT = int(KernelStatus.SINGULAR_POINT)
NEWTON_NEEDED = int(KernelStatus.NEWTON_NEEDED)

if TYPE_CHECKING:  # defined by the generated module (see constrained_control.compiled)
    from constrained_control._rows import frame_rows, surface_rows, surface_third


# ----------------------------------------------------------------------------- constraint
@njit(cache=True, inline="always", error_model="numpy")
def pose_rows(mode, c, cm, cw):
    """The rows of constraint c when they depend on its frame's rotation (``cm.rotating[c]``,
    the frame's rotation already in ``cw.R``, ``cw.omega``, ``cw.alpha``).

    A rotation kind writes its own (``frame_rows``). A one-row kind with a tool axis: its row,
    then the Hessian ∇²h (three evaluations with unit ṗ: row j of ``cw.hess`` = ∇²h e_j), the
    third derivatives ∇³h[ṗ, s_i] (not in MODE_PHI and MODE_JACOBIAN, where ṗ = 0: zero) and
    the two axis rows (constraint.axis_rows). Returns False where the rows have no gradient.
    """
    kind = cm.kinds[c]
    prm = cm.prm[c]
    if cm.rotating[c] == ROWS_FRAME:
        return frame_rows(kind, prm, cw.p, cw.R, cw.pdot, cw.omega, cw.h, cw.N, cw.W, cw.H, cw.Hw)
    if not surface_rows(kind, prm, cw.p, cw.pdot, cw.h, cw.N, cw.H):
        return False
    tool_vectors(c, cm, cw)
    for j in range(3):
        for i in range(3):
            cw.unit[i] = 1.0 if i == j else 0.0
        if not surface_rows(kind, prm, cw.p, cw.unit, cw.hx, cw.Nx, cw.Hx):
            return False
        for i in range(3):
            cw.hess[j, i] = cw.Hx[0, i]
    if mode in (MODE_PHI, MODE_JACOBIAN):
        for r in range(2):
            for i in range(3):
                cw.third[r, i] = 0.0
    else:
        for r in range(2):
            ok = surface_third(
                kind, prm, cw.p, cw.pdot, cw.tool[r], cw.T3, cw.pp, cw.pm, cw.hx, cw.Nx, cw.Hp,
                cw.Hm,
            )  # fmt: skip
            if not ok:
                return False
            for i in range(3):
                cw.third[r, i] = cw.T3[0, i]
    axis_rows(cw)
    return True


@njit(cache=True, inline="always", error_model="numpy")
def stack_frame_rows(mode, v, H4, J6, dJ6, A6, V6, cm, cw):
    """The rows of every constraint from its frame's kinematics (see constraint.frame_point,
    constraint.frame_rotation).

    Returns -1, or the index of the first constraint whose point is where its surface has no
    gradient (also left in ``cw.scratch[7]``).
    """
    for c in range(cm.kinds.shape[0]):
        frame_point(mode, c, v, H4, J6, dJ6, A6, V6, cm.offset[c], cw)
        if cm.rotating[c] == ROWS_POINT:
            ok = surface_rows(cm.kinds[c], cm.prm[c], cw.p, cw.pdot, cw.h, cw.N, cw.H)
        else:
            frame_rotation(mode, c, v, H4, J6, dJ6, A6, V6, cw)
            ok = pose_rows(mode, c, cm, cw)
        if not ok:
            cw.scratch[7] = c
            return c
        write_rows(mode, c, v, cm, cw)
    return -1


@njit(cache=True, inline="always", error_model="numpy")
def stack_joint_rows(v, oMi_p, oMi_R, v6, a6, g, Jw, cm, cw):
    """The rows of every constraint from the parent joints' kinematics (truth plant):
    Φ, J, γ and the normals (MODE_DYNAMICS). Returns -1 or the failing constraint."""
    for c in range(cm.kinds.shape[0]):
        joint_point(c, v, oMi_p, oMi_R, v6, a6, g, Jw, cm.support[c], cm.local_point[c], cw)
        if cm.rotating[c] == ROWS_POINT:
            ok = surface_rows(cm.kinds[c], cm.prm[c], cw.p, cw.pdot, cw.h, cw.N, cw.H)
        else:
            joint_rotation(c, oMi_R, v6, a6, Jw, cm.support[c], cm.local_rotation[c], cw)
            ok = pose_rows(MODE_DYNAMICS, c, cm, cw)
        if not ok:
            cw.scratch[7] = c
            return c
        write_rows(MODE_DYNAMICS, c, v, cm, cw)
    return -1


@njit(**KERNEL)
def constraint_rows(mode, v, H4, J6, dJ6, A6, V6, ci, cf, w):
    """A ConstraintSet's own evaluation (``mode``: constraint.MODE_*); -1 or the failing c."""
    (cm, cw), _, _, _ = _constraint_set_layout(ci, cf, w)
    return stack_frame_rows(mode, v, H4, J6, dJ6, A6, V6, cm, cw)


# ----------------------------------------------------------------------------- reduced
#: The largest float64: a partition is singular past it (an infinite or NaN condition number).
LARGEST_FLOAT = 1.7976931348623157e308


@njit(inline="always")
def reduce_at(q, v, H4, J6, dJ6, M, C, G, cm, part, cw, rw, limit):
    """Constraint rows and every reduced term at (q, v) into cw and rw (eqs. 7, 9, 10);
    SINGULAR_PARTITION when the partition's condition number exceeds ``limit``."""
    if stack_frame_rows(MODE_TERMS, v, H4, J6, dJ6, cw.scratch, cw.scratch, cm, cw) >= 0:
        return SINGULAR_POINT
    n = q.shape[0]
    for i in range(n):
        rw.q[i] = q[i]
        rw.v[i] = v[i]
        rw.G[i] = G[i]
        for j in range(n):
            rw.M[i, j] = M[i, j]
            rw.C[i, j] = C[i, j]
    cond = partition_inverse(cw.J, part.f_idx, rw.J1, rw.J1inv, rw.Wm)
    rw.cond[0] = cond
    if not cond <= limit:
        return SINGULAR_PARTITION
    tangent_basis(cw.J, rw.J1inv, part.f_idx, part.p_idx, rw.T2)
    tangent_basis_rate(cw.Jdot, rw.J1inv, rw.T2, part.f_idx, rw.JdT2, rw.dT2)
    reduce_dynamics(rw.M, rw.C, rw.G, rw.T2, rw.dT2, part.f_idx, rw)
    return OK


@njit(**KERNEL)
def reduced_terms(q, v, H4, J6, dJ6, M, C, G, ci, cf, w):
    """Every reduced term at (q, v) (ReducedDynamics.compute): Φ, J, J̇, γ, J1⁻¹, T2, Ṫ2,
    M2*, C2*, G2*, M1*, C1*, G1*; the conditioning in ``rw.cond``."""
    (cm, part, cw, rw), _, _, _ = reduced_layout(ci, cf, w)
    return reduce_at(q, v, H4, J6, dJ6, M, C, G, cm, part, cw, rw, LARGEST_FLOAT)


@njit(**KERNEL)
def newton_terms(H4, J6, ci, cf, w):
    """Φ, J, J1⁻¹, T2 at q and the Newton step J1⁻¹ Φ (in ``rw.step``) for Ω(q2)."""
    (cm, part, cw, rw), _, _, _ = reduced_layout(ci, cf, w)
    if stack_frame_rows(MODE_JACOBIAN, cw.scratch, H4, J6, J6, cw.scratch, cw.scratch, cm, cw) >= 0:
        return SINGULAR_POINT
    cond = partition_inverse(cw.J, part.f_idx, rw.J1, rw.J1inv, rw.Wm)
    rw.cond[0] = cond
    if not np.isfinite(cond):
        return SINGULAR_PARTITION
    tangent_basis(cw.J, rw.J1inv, part.f_idx, part.p_idx, rw.T2)
    m = rw.step.shape[0]
    for i in range(m):
        acc = 0.0
        for j in range(m):
            acc += rw.J1inv[i, j] * cw.phi[j]
        rw.step[i] = acc
    return OK


@njit(**KERNEL)
def reduced_forward(tau, ci, cf, w):
    """Constrained forward dynamics through the reduced terms in w (ReducedDynamics.forward).
    Returns False when M2* is not positive definite."""
    (_, part, _, rw), _, _, _ = reduced_layout(ci, cf, w)
    return forward_from_terms(rw, part, tau)


# ----------------------------------------------------------------------------- controller
@njit(**KERNEL)
def controller_terms(t, q, v, H4, J6, dJ6, M, C, G, ci, cf, w):
    """First kernel of a controller step, after the Pinocchio calls at (q, v).

    Reduced terms at (q, v); the reference at t; the errors; the motion law without τ22
    (mnif: (25), (53), (36), (42); computed torque: its PD law); v_d = T2 ẋ2d and T2 ẍ2d
    for the feed-forward's inverse dynamics; the commanded q̈ for the regressor; the
    predicted Ω(x2d(t)).
    """
    a, _, _, _ = controller_layout(ci, cf, w)
    cm, part, cc, cw, rw, ctl = a.cm, a.part, a.cc, a.cw, a.rw, a.ctl
    n = q.shape[0]
    s = 0.0
    for i in range(n):
        s += q[i] * q[i] + v[i] * v[i]
    if not np.isfinite(s):
        return NON_FINITE
    status = reduce_at(q, v, H4, J6, dJ6, M, C, G, cm, part, cw, rw, SINGULAR_CONDITION)
    if status != OK:
        return status
    sample_motion(a.motion, t, ctl.x2d, ctl.xd2d, ctl.xdd2d)
    sample_force(cc.lam_value, cc.ramp_time[0], t, ctl.lam_d)
    p = part.p_idx.shape[0]
    xdot2 = rw.xdd2  # scratch: the controller does not use the reduced forward dynamics
    for j in range(p):
        xdot2[j] = v[part.p_idx[j]]
        ctl.xt[j] = q[part.p_idx[j]] - ctl.x2d[j]
        ctl.xtd[j] = xdot2[j] - ctl.xd2d[j]
    if cc.flags[0] == LAW_MNIF:
        motion_law(rw, cc, ctl)
    else:
        computed_torque_law(rw, cc, ctl, xdot2)
    for i in range(n):
        a_ = 0.0
        b_ = 0.0
        c_ = 0.0
        for j in range(p):
            a_ += rw.T2[i, j] * ctl.xd2d[j]
            b_ += rw.T2[i, j] * ctl.xdd2d[j]
            c_ += rw.T2[i, j] * ctl.a_cmd[j] + rw.dT2[i, j] * xdot2[j]
        ctl.vd[i] = a_
        ctl.ad[i] = b_
        ctl.qdd_cmd[i] = c_
    predict_desired_configuration(t, q, part, rw, ctl)
    return OK


@njit(**KERNEL)
def controller_newton(Hd, Jd, ci, cf, w):
    """One Newton step for Ω(x2d) on the iterate ``ctl.qd``: OK when already within the
    tolerance (no step), NEWTON_NEEDED after a step, SINGULAR_* when it cannot step."""
    a, _, _, _ = controller_layout(ci, cf, w)
    cm, part, cd, ctl = a.cm, a.part, a.cd, a.ctl
    if stack_frame_rows(MODE_JACOBIAN, cd.scratch, Hd, Jd, Jd, cd.scratch, cd.scratch, cm, cd) >= 0:
        return SINGULAR_POINT
    m = part.f_idx.shape[0]
    res = 0.0
    for i in range(m):
        res = max(res, abs(cd.phi[i]))
    if res <= a.cc.omega_tol[0]:
        return OK
    J1, J1inv = ctl.J1d, ctl.J1dinv
    for i in range(m):
        for j in range(m):
            J1[i, j] = cd.J[i, part.f_idx[j]]
    if not invert_small(J1, J1inv, a.rw.Wm):
        return SINGULAR_PARTITION
    for i in range(m):
        acc = 0.0
        for j in range(m):
            acc += J1inv[i, j] * cd.phi[j]
        ctl.qd[part.f_idx[i]] -= acc
    return NEWTON_NEEDED


@njit(**KERNEL)
def controller_torque(t, H4, A6, V6, tau_d, Hd, G_d, Y, lam, ci, cf, w):
    """Second kernel of a controller step, after the Pinocchio calls at (q, v_d) and q_d.

    Checks Ω(x2d) at ``ctl.qd`` (NEWTON_NEEDED, with no state changed, when it is not within
    the tolerance); γ(q, v_d) and the feed-forward of (20); ρ (fixed or the regressor bound)
    and τ22 (62), with the chattering prediction; the force loop (20); τ.
    """
    a, _, _, _ = controller_layout(ci, cf, w)
    cm, part, cc, cd, rw, ctl = a.cm, a.part, a.cc, a.cd, a.rw, a.ctl
    if stack_frame_rows(MODE_PHI, cd.scratch, Hd, Y, Y, cd.scratch, cd.scratch, cm, cd) >= 0:
        return SINGULAR_POINT
    m = part.f_idx.shape[0]
    res = 0.0
    for i in range(m):
        res = max(res, abs(cd.phi[i]))
    if not res <= cc.omega_tol[0]:
        return NEWTON_NEEDED
    if stack_frame_rows(MODE_DRIFT, ctl.vd, H4, Y, Y, A6, V6, cm, cd) >= 0:
        return SINGULAR_POINT
    for i in range(m):
        ctl.gamma_d[i] = cd.gamma[i]
    feed_forward(rw, part, ctl, tau_d, G_d)
    p = part.p_idx.shape[0]
    alpha = cc.alpha[0]
    rho = 0.0
    width = np.nan
    for i in range(p):
        ctl.tau22[i] = 0.0
    if cc.flags[1] != 0:
        width = cc.epsilon[0] * layer_profile(cc.flags[3], cc.layer_rate[0], cc.layer_floor[0], t)
        rho = cc.rho[0]
        inertia = cc.flags[4] == METRIC_INERTIA
        if inertia:
            if cc.flags[2] != 0:
                rho = inertia_weighted_bound(
                    rw.T2, rw.M2, Y, cc.theta, alpha, cc.margin[0], cc.disturbance_bound[0],
                    ctl.L2, ctl.T2h,
                )  # fmt: skip
            else:
                rho = inertia_weighted_rho(rho, rw.M2, ctl.L2, ctl.Mr)
            if rho < 0.0:  # M2* not positive definite: NaN or a broken model
                return NON_FINITE
        elif cc.flags[2] != 0:
            rho = regressor_bound(rw.T2, Y, cc.theta, alpha, cc.margin[0], cc.disturbance_bound[0])
        ctl.rho[0] = rho
        if not (rho >= 0.0 and rho < np.inf):
            return INVALID_RHO
        if inertia:
            robust_term_inertia_into(ctl.r, rw.M2, rho, width, ctl.Mr, ctl.tau22)
        else:
            robust_term_into(ctl.r, rho, width, ctl.tau22)
        predict_chattering(t, rw, cc, ctl, rho, width)
    ctl.rho[0] = rho
    ctl.width[0] = width
    if cc.flags[5] == FEEDFORWARD_COMMANDED and not commanded_feed_forward(
        rw, ctl, ctl.tau22, alpha
    ):
        return NON_FINITE
    if cc.flags[0] == LAW_MNIF:
        force_loop_update(ctl.integral, ctl.lam_d, lam, cc.dt[0], cc.force_gain[0], ctl.pi_f)
    else:
        for i in range(m):
            ctl.pi_f[i] = -ctl.lam_d[i]
    for i in range(m):
        acc = ctl.inert[i]
        for j in range(m):
            acc += rw.J1[j, i] * ctl.pi_f[j]
        ctl.u1[i] = acc
    assemble_torque(rw, part, ctl, ctl.tau22, alpha)
    remember_desired_configuration(t, ctl)
    ctl.steps[0] += 1.0
    return OK


# ----------------------------------------------------------------------------- truth plant
@njit(**KERNEL)
def plant_stage(mode, t, q, v, tau, h, oMi_p, oMi_R, v6, a6, Jw, M, nle, ci, cf, w):
    """One evaluation of the truth plant after ``pin.crba(q, WORLD)`` and
    ``pin.nonLinearEffects(q, v)``: Φ, J, γ from the joint kinematics, the Baumgarte drift,
    sat(τ) + p(t), q̈ and λ (KKT); at an actual state (``mode`` 0 or 1) a pulling unilateral
    row is recorded (``check_contact``); then ``mode`` 1–4 takes RK4 stage ``mode`` of step h
    (mode 1 first makes (q, v) the step's start) and 0 evaluates only."""
    a, _, _, _ = plant_layout(ci, cf, w)
    pw = a.pw
    if mode == 1:
        start_step(q, v, pw)
    if stack_joint_rows(v, oMi_p, oMi_R, v6, a6, a.pc.gravity, Jw, a.cm, a.cw) >= 0:
        return SINGULAR_POINT
    baumgarte_drift(v, a.pc, a.cw, pw)
    total_torque(t, tau, a.pc, pw)
    if not constrained_acceleration(M, nle, pw.total, a.cw.J, pw.drift, pw):
        return NON_FINITE
    if mode <= 1:
        check_contact(t, a.pc, pw)
    if mode >= 1:
        rk4_stage(mode, h, pw)
    return OK


@njit(**KERNEL)
def plant_reuse(t, q, v, tau, h, M, nle, ci, cf, w):
    """RK4 stage 1 at the state of the last evaluation, (q, v): its M, C q̇ + G, J and γ_B with
    the new sat(τ) + p(t); a pulling unilateral row is recorded."""
    a, _, _, _ = plant_layout(ci, cf, w)
    pw = a.pw
    start_step(q, v, pw)
    total_torque(t, tau, a.pc, pw)
    if not constrained_acceleration(M, nle, pw.total, a.cw.J, pw.drift, pw):
        return NON_FINITE
    check_contact(t, a.pc, pw)
    rk4_stage(1, h, pw)
    return OK
