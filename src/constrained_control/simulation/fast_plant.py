"""A fused, numba-compiled fast path of :class:`~.plant.TruthPlant` (same results).

``computeAllTerms(q, v)`` → per frame placement, Jacobian and classical acceleration → one
kernel (Φ, J, γ with the Baumgarte drift, |J v|∞, τ + p(t)) → ``forwardDynamics``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .. import _kernels as kn
from ..control.fast import constraint_layout, on_axis_error, surface_params
from .plant import PlantEvaluation, TruthPlant

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

__all__ = ["FastTruthPlant"]


class FastTruthPlant(TruthPlant):
    """:class:`TruthPlant` whose evaluation is one kernel between the Pinocchio calls.

    Same arguments (``robot``, ``constraints``, ``disturbance``, ``baumgarte``), attributes
    and cache of the last state (called again with the very same ``q`` and ``v`` objects,
    only the KKT solve is redone).
    """

    def __post_init__(self) -> None:
        super().__post_init__()
        cs = self.constraint
        n = self.robot.nv
        lay = constraint_layout(cs, n, 0, [])
        lay.param(kn.I_K1B, self._k1)
        lay.param(kn.I_K2B, self._k2)
        lay.work(kn.W_SCAL, kn.NSCAL)
        lay.work(kn.W_SH, kn.NSH)
        lay.work(kn.W_TOT, n)
        self._ip, self._ws = lay.build()
        o = int(self._ip[kn.W_TOT])
        self._tot = self._ws[o : o + n]
        so = int(self._ip[kn.W_SCAL])
        self._scal = self._ws[so : so + kn.NSCAL]
        self._frames = tuple(cs.frame_ids)
        self._k = len(self._frames)
        self._kinds = [surface_params(c.surface)[0] for c in cs.constraints]
        self._nzero = np.zeros(n)
        if self._k > 1:
            self._P = np.zeros(3 * self._k)
            self._JF = np.zeros((6 * self._k, n))
            self._A0 = np.zeros(3 * self._k)

    def evaluate(self, t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> PlantEvaluation:
        """Full-space constrained dynamics at (q, v) under τ + p(t) (see TruthPlant.evaluate)."""
        model, data = self.robot.model, self.data
        if q is self._last_q and v is self._last_v:
            J, drift, phi, tangency = self._last_terms
            pin.computeAllTerms(model, data, q, v)
            total = self._total(t, tau)
            qdd = pin.forwardDynamics(model, data, total, J, drift)
            return PlantEvaluation(qdd, data.lambda_c.copy(), phi, tangency)
        pin.computeAllTerms(model, data, q, v)
        frames = self._frames
        if self._k == 1:
            fid = frames[0]
            P = pin.updateFramePlacement(model, data, fid).translation
            JF = pin.getFrameJacobian(model, data, fid, _LWA)
            A0 = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).linear
        else:
            P, JF, A0 = self._P, self._JF, self._A0
            for i, fid in enumerate(frames):
                P[3 * i : 3 * i + 3] = pin.updateFramePlacement(model, data, fid).translation
                JF[6 * i : 6 * i + 6] = pin.getFrameJacobian(model, data, fid, _LWA)
                A0[3 * i : 3 * i + 3] = pin.getFrameClassicalAcceleration(
                    model, data, fid, _LWA
                ).linear
        m = self.constraint.m
        phi = np.empty(m)
        J = np.empty((m, model.nv))
        drift = np.empty(m)
        p = self.disturbance.torque(t)
        has = p is not None
        status = kn.plant_terms(
            v, P, JF, A0, tau, p if has else self._nzero, has, self._ip, phi, J,
            drift, self._ws,
        )  # fmt: skip
        if status:
            raise on_axis_error(self._kinds[int(self._scal[kn.S_FRAME])])
        tangency = float(self._scal[kn.S_TANG])
        self._last_q, self._last_v = q, v
        self._last_terms = (J, drift, phi, tangency)
        qdd = pin.forwardDynamics(model, data, self._tot, J, drift)
        return PlantEvaluation(qdd, data.lambda_c.copy(), phi, tangency)
