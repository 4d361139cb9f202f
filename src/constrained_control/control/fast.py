r"""A fused, numba-compiled fast path of :class:`~.controller.MnifController`.

:class:`FastMnifController` computes exactly what :class:`MnifController` does (the same
formulas, the same Pinocchio calls, rounding aside), but everything between two Pinocchio calls
is one kernel of :mod:`constrained_control._kernels`:

    Pinocchio (J̇ kinematics, frames, M, C, G) → kernel A (Φ, J, J̇, J1⁻¹, T2, Ṫ2, M2*, C2*, G2*,
    the errors, r, τ21, u2* without τ22, V, v_d, T2 ẍ2d, the guess of Ω(x2d))
    → Pinocchio (forward kinematics at (q, v_d), frame accelerations) → kernel D (γ_d, a_d)
    → RNEA → (Newton for Ω(x2d): joint Jacobians → kernel N) → G(Ω(x2d)) [→ regressor]
    → kernel B (ρ, τ22, u2*, force loop (20), τ).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import pinocchio as pin

from .. import _kernels as kn
from ..constraint import (
    Circle,
    ConstraintSet,
    Cylinder,
    Line,
    Plane,
    Point,
    Sphere,
    check_state,
)
from ..errors import InvalidConstraint, SingularPartition
from ..trajectory import CosineReference, SineReference
from .controller import ChatteringWarning, ControlStep, MnifController
from .gains import InvalidGains

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_F64 = np.dtype(np.float64)
_ND = np.ndarray
_jac_tv = pin.computeJointJacobiansTimeVariation
_jac = pin.computeJointJacobians
_placement = pin.updateFramePlacement
_frame_jac = pin.getFrameJacobian
_frame_djac = pin.getFrameJacobianTimeVariation
_frame_acc = pin.getFrameClassicalAcceleration
_frame_vel = pin.getFrameVelocity
_crba = pin.crba
_coriolis = pin.computeCoriolisMatrix
_gravity = pin.computeGeneralizedGravity
_fk = pin.forwardKinematics
_rnea = pin.rnea
_regressor = pin.computeJointTorqueRegressor

__all__ = ["FastMnifController", "Layout", "constraint_layout"]


def surface_params(surface: Any) -> tuple[int, np.ndarray]:
    """(kind code, 12 floats) of a surface for the kernels."""
    sp = np.zeros(kn.NSURF)
    if isinstance(surface, Plane):
        sp[0:3], sp[3:6] = surface.point, surface.normal
        return kn.KIND_PLANE, sp
    if isinstance(surface, Sphere):
        sp[0:3], sp[3] = surface.center, surface.radius
        return kn.KIND_SPHERE, sp
    if isinstance(surface, Cylinder):
        sp[0:3], sp[3:6], sp[6] = surface.center, surface.axis, surface.radius
        return kn.KIND_CYLINDER, sp
    if isinstance(surface, Circle):
        sp[0:3], sp[3:6], sp[6] = surface.center, surface.normal, surface.radius
        return kn.KIND_CIRCLE, sp
    if isinstance(surface, Line):
        sp[0:3], sp[3:9] = surface.point, surface._E.reshape(-1)
        return kn.KIND_LINE, sp
    if isinstance(surface, Point):
        sp[0:3] = surface.point
        return kn.KIND_POINT, sp
    raise TypeError(f"no fast path for surface {type(surface).__name__}")


_AXIS_WHAT = {
    kn.KIND_SPHERE: None,
    kn.KIND_CYLINDER: "cylinder's axis",
    kn.KIND_CIRCLE: "circle's axis",
}


def on_axis_error(kind: int) -> InvalidConstraint:
    """The reference's error for a frame where a surface's distance has no gradient."""
    what = _AXIS_WHAT.get(kind)
    if what is None:
        return InvalidConstraint(
            "the frame is on the sphere's centre, where the distance has no gradient; "
            "start the robot away from it"
        )
    return InvalidConstraint(
        f"the frame is on the {what}, where the distance has no gradient; "
        "start the robot away from it"
    )


class Layout:
    """Packs sizes/offsets (``ip``), parameters (``prm``) and the work space (``ws``)."""

    def __init__(self, n: int, m: int, p: int, k: int) -> None:
        self.ip = np.zeros(kn.IP_HEADER, dtype=np.int64)
        self.ip[kn.I_N], self.ip[kn.I_M], self.ip[kn.I_P], self.ip[kn.I_K] = n, m, p, k
        self._ints: list[int] = []
        self._prm: list[float] = []
        self._ws = 0
        self._work_keys: list[int] = []

    def ints(self, key: int, values: Sequence[int]) -> None:
        self.ip[key] = kn.IP_HEADER + len(self._ints)
        self._ints.extend(int(x) for x in values)

    def param(self, key: int, values: Any) -> None:
        arr = np.atleast_1d(np.asarray(values, dtype=float)).reshape(-1)
        self.ip[key] = len(self._prm)
        self._prm.extend(arr.tolist())

    def work(self, key: int, size: int) -> None:
        self.ip[key] = self._ws
        self._ws += max(int(size), 1)
        self._work_keys.append(key)

    def build(self) -> tuple[np.ndarray, np.ndarray]:
        """(ip, ws): ws holds the parameters, then the work space."""
        prm = [*self._prm, 0.0]
        for key in self._work_keys:
            self.ip[key] += len(prm)
        ip = np.concatenate([self.ip, np.asarray(self._ints, dtype=np.int64)])
        ws = np.zeros(len(prm) + self._ws)
        ws[: len(prm)] = prm
        return ip, ws


def constraint_layout(cs: ConstraintSet, n: int, p: int, f_idx: Sequence[int]) -> Layout:
    """A layout with the constraint's surfaces and the partition's indices filled in."""
    lay = Layout(n, cs.m, p, len(cs.constraints))
    kinds, params = [], []
    for c in cs.constraints:
        kind, sp = surface_params(c.surface)
        kinds.append(kind)
        params.append(sp)
    lay.ints(kn.I_OKIND, kinds)
    lay.ints(kn.I_OROWS, [c.rows for c in cs.constraints])
    lay.param(kn.I_SURF, np.concatenate(params))
    lay.ints(kn.I_OF, list(f_idx))
    lay.ints(kn.I_OP, [i for i in range(n) if i not in set(f_idx)])
    return lay


class FastMnifController(MnifController):
    """:class:`MnifController` with its step fused into numba kernels (same results).

    Built with the same arguments as :class:`MnifController` (``dynamics``, ``reference``,
    ``gains``, ``force_gain``, ``robust``, ``rate``, ``rho_bound``, ``name``).
    """

    def __post_init__(self) -> None:
        super().__post_init__()
        self._ready = False

    @classmethod
    def from_controller(cls, ctrl: MnifController) -> FastMnifController:
        """The fast twin of a reference controller (same dynamics, reference, gains ...)."""
        return cls(
            ctrl.dynamics,
            ctrl.reference,
            ctrl.gains,
            ctrl.force_gain,
            ctrl.robust,
            ctrl.rate,
            ctrl.rho_bound,
            name=ctrl.name,
        )

    def reset(self, q0: np.ndarray) -> None:
        """Zero the controller's state and freeze the partition chosen at q0."""
        super().reset(q0)
        self._setup()

    def warm_up(self, q0: np.ndarray, v0: np.ndarray, lam: np.ndarray) -> None:
        """Run one step (compiling the kernels, or loading them from numba's cache), then
        reset: the controller's state is as after :meth:`reset`."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ChatteringWarning)
            self.step(0.0, q0, v0, lam)
        self.reset(q0)

    def _setup(self) -> None:
        dyn = self.dynamics
        part = dyn.partition
        assert part is not None
        cs = dyn.constraint
        n, m = dyn.n, dyn.m
        p = n - m
        g = self.gains
        lay = constraint_layout(cs, n, p, part.force)
        ip = lay.ip
        motion = self.reference.motion
        if isinstance(motion, CosineReference):
            ip[kn.I_MOTION] = 0
            lay.param(kn.I_MSTART, motion.start)
            lay.param(kn.I_MAMP, motion.amplitude)
            lay.param(kn.I_MPHASE, np.zeros(p))
            lay.param(kn.I_OMEGA, motion.omega)
        elif isinstance(motion, SineReference):
            ip[kn.I_MOTION] = 1
            lay.param(kn.I_MSTART, motion.start)
            lay.param(kn.I_MAMP, motion.amplitude)
            lay.param(kn.I_MPHASE, motion.phase)
            lay.param(kn.I_OMEGA, motion.omega)
        else:
            ip[kn.I_MOTION] = 2
            for key in (kn.I_MSTART, kn.I_MAMP, kn.I_MPHASE):
                lay.param(key, np.zeros(p))
            lay.param(kn.I_OMEGA, 0.0)
        lay.param(kn.I_ALPHA, g.alpha)
        lay.param(kn.I_RINV, g.Rinv)
        lay.param(kn.I_T12, g.T12)
        lay.param(kn.I_GA, self._GammaA)
        lay.param(kn.I_K2, g.K)
        lay.param(kn.I_KLAM, self.force.gain)
        lay.param(kn.I_DT, self.dt)
        bound = self.robust is not None and self.rho_bound is not None
        ip[kn.I_ROBUST] = 1 if self.robust is not None else 0
        ip[kn.I_BOUND] = 1 if bound else 0
        if bound:
            b = self.rho_bound
            assert b is not None
            theta = np.asarray(b.theta_bound, dtype=float).reshape(-1)
            ip[kn.I_NTH] = theta.size
            lay.param(kn.I_THETA, theta)
            lay.param(kn.I_MARGIN, b.margin)
            lay.param(kn.I_DBAR, b.disturbance_bound)
        else:
            for key in (kn.I_THETA, kn.I_MARGIN, kn.I_DBAR):
                lay.param(key, 0.0)
        lay.param(kn.I_EPS, self.robust.epsilon if self.robust is not None else 0.0)
        lay.param(kn.I_K1B, 0.0)
        lay.param(kn.I_K2B, 0.0)
        sizes = {
            kn.W_PHI: m, kn.W_J: m * n, kn.W_JDOT: m * n, kn.W_J1INV: m * m, kn.W_T2: n * p,
            kn.W_DT2: n * p, kn.W_M2: p * p, kn.W_C2: p * p, kn.W_G1: m, kn.W_U2: p, kn.W_TAU21: p,
            kn.W_R: p, kn.W_XT: p, kn.W_X2D: p, kn.W_XD2D: p, kn.W_XDD2D: p, kn.W_VD: n, kn.W_AD: n,
            kn.W_QD: n, kn.W_QDDC: n, kn.W_SCAL: kn.NSCAL, kn.W_JN: m * n, kn.W_PHIN: m,
            kn.W_INERT: m, kn.W_TAU: n, kn.W_GAM: m, kn.W_TOT: n, kn.W_MT2: n * p, kn.W_CT: n * p,
            kn.W_JN1: m * m, kn.W_SH: kn.NSH, kn.W_J1: m * m, kn.W_JDT2: m * p, kn.W_P4: 4 * p,
            kn.W_B: 3 * m + p, kn.W_MFF: m * m,
        }  # fmt: skip
        for key, size in sizes.items():
            lay.work(key, size)
        self._ip, ws = lay.build()
        self._ws = ws

        def seg(key: int, size: int) -> np.ndarray:
            o = int(self._ip[key])
            return ws[o : o + size]

        self._x2d_w = seg(kn.W_X2D, p)
        self._xd2d_w = seg(kn.W_XD2D, p)
        self._xdd2d_w = seg(kn.W_XDD2D, p)
        self._vd = seg(kn.W_VD, n)
        self._ad = seg(kn.W_AD, n)
        self._qd = seg(kn.W_QD, n)
        self._qddc = seg(kn.W_QDDC, n)
        self._tau = seg(kn.W_TAU, n)
        self._scal = seg(kn.W_SCAL, kn.NSCAL)
        self._M2 = seg(kn.W_M2, p * p).reshape(p, p)
        self._kinds = [surface_params(c.surface)[0] for c in cs.constraints]
        self._frames = tuple(cs.frame_ids)
        self._k = len(self._frames)
        if self._k > 1:
            self._P = np.zeros(3 * self._k)
            self._JF = np.zeros((6 * self._k, n))
            self._DJF = np.zeros((6 * self._k, n))
            self._A0 = np.zeros(3 * self._k)
            self._P2 = np.zeros(3 * self._k)
            self._PD = np.zeros(3 * self._k)
        self._zero = np.zeros(n)
        self._Ydummy = np.zeros((n, 1))
        self._JFdummy = np.zeros((6, n))
        if self.robust is not None:
            layer = self.robust.layer
            self._layer_kind = {"constant": 0, "exponential": 1, "exponential_floor": 2}[layer.kind]
            self._layer_rate, self._layer_floor = layer.rate, layer.floor
            self._eps = self.robust.epsilon
        self._shape = (n,)
        self._mshape = (m,)
        self._nth = int(ip[kn.I_NTH])
        self._external = int(ip[kn.I_MOTION]) == 2
        # whether the first-order guess of Ω(x2d) met the tolerance at the last step: then the
        # next step checks it with forward kinematics alone (same iterates, fewer calls)
        self._guess_was_exact = False
        self._ready = True

    # ------------------------------------------------------------------ step
    def step(self, t: float, q: np.ndarray, v: np.ndarray, lam: np.ndarray) -> ControlStep:
        """Torques for the measured state (q, v) and multipliers λ at time t [s]."""
        if not self._ready:  # step before reset: the reference would choose a partition here
            self.dynamics.ensure_partition(np.asarray(q, dtype=float))
            self._setup()
        dyn = self.dynamics
        model, data = dyn.robot.model, dyn.data
        if not (
            type(q) is np.ndarray
            and type(v) is np.ndarray
            and q.dtype == _F64
            and v.dtype == _F64
            and q.shape == self._shape
            and v.shape == self._shape
        ):
            q, v = check_state(dyn.robot, q, v)
        ip, ws = self._ip, self._ws
        frames = self._frames
        k1 = self._k == 1
        f0 = frames[0]
        # reduced terms at (q, v)
        _jac_tv(model, data, q, v)
        if k1:
            fid = f0
            P = _placement(model, data, fid).translation
            JF = _frame_jac(model, data, fid, _LWA)
            DJF = _frame_djac(model, data, fid, _LWA)
        else:
            P, JF, DJF = self._P, self._JF, self._DJF
            for i, fid in enumerate(frames):
                P[3 * i : 3 * i + 3] = _placement(model, data, fid).translation
                JF[6 * i : 6 * i + 6] = _frame_jac(model, data, fid, _LWA)
                DJF[6 * i : 6 * i + 6] = _frame_djac(model, data, fid, _LWA)
        M = _crba(model, data, q)
        C = _coriolis(model, data, q, v)
        G = _gravity(model, data, q)
        ref = self.reference
        if self._external:
            x2d_s, xd2d_s, xdd2d_s = ref.motion.sample(t)
            self._x2d_w[:] = x2d_s
            self._xd2d_w[:] = xd2d_s
            self._xdd2d_w[:] = xdd2d_s
        status = kn.controller_terms(t, q, v, P, JF, DJF, M, C, G, ip, ws)
        if status:
            self._fail(status)
        lam_d = ref.force.sample(t)
        # γ at the desired velocity (used by kernel B), RNEA at (v_d, T2 ẍ2d)
        vd = self._vd
        _fk(model, data, q, vd, self._zero)
        if k1:
            P2 = _placement(model, data, f0).translation
            A0 = _frame_acc(model, data, f0, _LWA).linear
            PD = _frame_vel(model, data, f0, _LWA).linear
        else:
            P2, A0, PD = self._P2, self._A0, self._PD
            for i, fid in enumerate(frames):
                P2[3 * i : 3 * i + 3] = _placement(model, data, fid).translation
                A0[3 * i : 3 * i + 3] = _frame_acc(model, data, fid, _LWA).linear
                PD[3 * i : 3 * i + 3] = _frame_vel(model, data, fid, _LWA).linear
        tau_d = _rnea(model, data, q, vd, self._ad)
        # G1*(x2d): Newton for Ω(x2d) from the first-order guess (as the reference)
        cs = dyn.constraint
        cdata = cs._data
        qd = self._qd
        check_first = self._guess_was_exact
        for it in range(4):
            if it or check_first:  # a cheap check first: forward kinematics and Φ only
                _fk(model, cdata, qd)
                if k1:
                    P = _placement(model, cdata, f0).translation
                else:
                    P = self._P
                    for i, fid in enumerate(frames):
                        P[3 * i : 3 * i + 3] = _placement(model, cdata, fid).translation
                status = kn.controller_newton(P, self._JFdummy, True, ip, ws)
                if status == 1:
                    if not it:
                        self._guess_was_exact = True
                    break
                if not it:
                    self._guess_was_exact = False
                if status == 4:
                    self._fail(status)
            _jac(model, cdata, qd)
            if k1:
                P = _placement(model, cdata, f0).translation
                JF = _frame_jac(model, cdata, f0, _LWA)
            else:
                P, JF = self._P, self._JF
                for i, fid in enumerate(frames):
                    P[3 * i : 3 * i + 3] = _placement(model, cdata, fid).translation
                    JF[6 * i : 6 * i + 6] = _frame_jac(model, cdata, fid, _LWA)
            status = kn.controller_newton(P, JF, False, ip, ws)
            if status == 1:
                if not it:
                    self._guess_was_exact = True
                break
            if status < 0:
                raise np.linalg.LinAlgError("singular matrix")
            if status:
                self._fail(status)
        else:
            qd[:] = dyn.solve_omega(qd.copy()).q
        G_d = _gravity(model, data, qd)
        robust = self.robust
        rho, width = 0.0, math.nan
        Y = self._Ydummy
        if robust is not None:
            rho = robust.rho
            # robust.width(t) = ε φ(t), inlined (BoundaryLayer.phi)
            lk = self._layer_kind
            if lk == 0:
                width = self._eps
            else:
                phi_t = math.exp(-self._layer_rate * t) if t > 0.0 else 1.0
                if lk == 2 and phi_t < self._layer_floor:
                    phi_t = self._layer_floor
                width = self._eps * phi_t
            if self.rho_bound is not None:
                Y = _regressor(model, data, q, v, self._qddc)
                if Y.shape[1] != self._nth:
                    raise ValueError(
                        f"rho_bound.theta_bound has {self._nth} entries, the regressor "
                        f"{Y.shape[1]} columns"
                    )
        if type(lam) is not np.ndarray or lam.dtype != _F64 or lam.shape != self._mshape:
            # as the reference's λd − λ: broadcast, or refuse a wrong size
            lam = np.broadcast_to(np.asarray(lam, dtype=float), self._mshape).copy()
        lam_d_arr = lam_d if type(lam_d) is np.ndarray else np.asarray(lam_d, dtype=float)
        force = self.force
        integral = force.integral.copy()
        status = kn.controller_torque(
            P2, A0, PD, tau_d, G_d, Y, lam, lam_d_arr, integral, width, rho, ip, ws
        )
        if status:
            self._fail(status)
        force.integral = integral
        scal = self._scal
        if robust is not None:
            rho = float(scal[kn.S_RHO])
            self._check_chattering(t, self._M2, rho, width)
        self._steps += 1
        return ControlStep(
            self._tau.copy(), self._x2d_w.copy(), lam_d, float(scal[kn.S_V]), rho, width
        )

    def _fail(self, status: int) -> None:
        scal = self._scal
        if status == 1:
            from ..errors import StateError

            raise StateError("q or v has NaN or infinite entries (or absurdly large ones)")
        if status == 2:
            cond = float(scal[kn.S_COND])
            part = self.dynamics.partition
            assert part is not None
            raise SingularPartition(
                cond,
                part.force_names,
                f"force coordinates {part.force_names} give a singular J1 here "
                f"(cond(J1) = {cond:.3g}); choose other [partition] force_coordinates "
                "or remove them to choose automatically",
            )
        if status == 3:
            rho = float(scal[kn.S_RHO])
            raise InvalidGains(
                "robust_parameter", f"rho = {rho!r} is invalid; rho must be finite and ≥ 0"
            )
        if status == 4:
            raise on_axis_error(self._kinds[int(scal[kn.S_FRAME])])
        raise RuntimeError(f"fast controller kernel status {status}")
