r"""The truth plant: the real robot, its own full-space constrained dynamics, disturbances.

The plant never uses the controller's reduced model. It evolves by the KKT form of eq. (1),

.. math::

    \begin{bmatrix} M & -J^\top \\ J & 0 \end{bmatrix}
    \begin{bmatrix} \ddot q \\ \lambda \end{bmatrix} =
    \begin{bmatrix} \tau + p(t) - C\dot q - G \\
                    -\gamma - 2\omega_B J\dot q - \omega_B^2 \Phi \end{bmatrix},

solved by ``pin.forwardDynamics`` (Cholesky of M and the Delassus matrix), with an optional
Baumgarte term ω_B that pulls drift back to Φ = 0 (ω_B = 0 gives plain index reduction).
Its robot is the perturbed URDF (:mod:`~constrained_control.simulation.perturb`), its
constraint the same surfaces on the same frames.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np
import pinocchio as pin

from .._fast import absmax
from ..constraint import ConstraintSet, FrameConstraint
from ..errors import (
    InvalidDisturbance,
    echo,
)
from ..reduced import ReducedDynamics
from ..robot import Robot

DisturbanceKind = Literal["none", "constant", "sine", "step"]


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
        if kind not in ("none", "constant", "sine", "step"):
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

    def torque(self, t: float) -> np.ndarray | None:
        """p(t) (nv,) [N m], or None when there is none."""
        if self.kind == "none":
            return None
        if self.kind == "constant":
            return self.value
        if self.kind == "step":
            return self.value if t >= self.time else None
        return self.value + self.amplitude * math.sin(2 * math.pi * self.frequency * t + self.phase)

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


@dataclass(eq=False)
class TruthPlant:
    """The real robot held on its constraint, driven by τ + p(t).

    Args:
        robot: The real (perturbed) robot.
        constraints: The same frame constraints as the controller's (rebuilt on ``robot``).
        disturbance: p(t).
        baumgarte: ω_B [rad/s] of the drift stabilisation (0: none).
    """

    robot: Robot
    constraints: Sequence[FrameConstraint]
    disturbance: Disturbance = field(default_factory=Disturbance)
    baumgarte: float = 0.0

    def __post_init__(self) -> None:
        self.constraint = ConstraintSet(self.robot, list(self.constraints))
        self.data = self.robot.model.createData()
        self.projector = ReducedDynamics(self.robot, self.constraint)
        if not (math.isfinite(self.baumgarte) and self.baumgarte >= 0):
            raise InvalidDisturbance(f"baumgarte must be >= 0 rad/s, got {self.baumgarte}")
        self._k1 = 2.0 * self.baumgarte
        self._k2 = self.baumgarte**2
        self._last_q: np.ndarray | None = None
        self._last_v: np.ndarray | None = None
        self._last_terms: tuple[np.ndarray, np.ndarray, np.ndarray, float] = (
            np.zeros(0),
            np.zeros(0),
            np.zeros(0),
            0.0,
        )

    @property
    def m(self) -> int:
        """Constraint rows."""
        return self.constraint.m

    def evaluate(self, t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> PlantEvaluation:
        """Full-space constrained dynamics at (q, v) under τ + p(t).

        The constraint terms of the last state are kept: called again with the very same
        ``q`` and ``v`` objects (the first RK stage after the end-of-tick evaluation), only
        the KKT solve is redone.
        """
        model, data = self.robot.model, self.data
        if q is self._last_q and v is self._last_v:
            J, drift, phi, tangency = self._last_terms
            pin.computeAllTerms(model, data, q, v)
            total = self._total(t, tau)
            qdd = pin.forwardDynamics(model, data, total, J, drift)
            return PlantEvaluation(qdd.copy(), data.lambda_c.copy(), phi, tangency)
        pin.computeAllTerms(model, data, q, v)
        phi, J, gamma = self.constraint.compute_dynamics_terms(data, v)
        Jv = J @ v
        drift = gamma + self._k1 * Jv + self._k2 * phi if self._k1 else gamma
        tangency = absmax(Jv)
        self._last_q, self._last_v = q, v
        self._last_terms = (J, drift, phi, tangency)
        qdd = pin.forwardDynamics(model, data, self._total(t, tau), J, drift)
        return PlantEvaluation(qdd.copy(), data.lambda_c.copy(), phi, tangency)

    def _total(self, t: float, tau: np.ndarray) -> np.ndarray:
        p = self.disturbance.torque(t)
        return tau if p is None else tau + p

    def project(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Put (q, v) back on the manifold and its tangent space (drift handling)."""
        q = self.projector.project(q)
        return q, self.projector.project_velocity(q, v)
