r"""Desired motion x2d(t) of the position coordinates and desired contact force λd(t).

Motion references (p = n − m position coordinates, values in rad or m):

- :class:`CosineReference`: the paper's form :math:`x_{2d}(t) = x_0 + A\,(1 - \cos\omega t)`
  (Section V: x0 = −π/2, A = 0.9, ω = 1.26 rad/s), which starts at rest at x0;
- :class:`SineReference`: :math:`x_0 + A \sin(\omega t + \varphi)`;
- :class:`WaypointReference`: a C² cubic spline through joint-space waypoints, at rest at both
  ends (``scipy.interpolate.CubicSpline`` with clamped ends), held after the last one.

Force references (m constraint rows, newtons): :class:`ForceProfile`, a constant λd or a
C² (quintic smoothstep) ramp from zero to λd over ``ramp_time`` seconds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np
from scipy.interpolate import CubicSpline

from .errors import (
    InvalidTrajectory,
)


class MotionSample(NamedTuple):
    """x2d, ẋ2d, ẍ2d at one time, each (p,) [rad, rad/s, rad/s²] (or m for prismatic)."""

    x: np.ndarray
    xd: np.ndarray
    xdd: np.ndarray


class MotionReference(Protocol):
    """Anything with ``sample(t) -> MotionSample`` and a dimension ``p``."""

    @property
    def p(self) -> int:
        """Number of position coordinates."""
        ...

    def sample(self, t: float) -> MotionSample:
        """x2d, ẋ2d, ẍ2d at time t [s]."""
        ...


def _vector(value: float | Sequence[float] | np.ndarray, p: int, what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(p, float(arr))
    arr = arr.reshape(-1)
    if arr.shape != (p,):
        raise InvalidTrajectory(f"{what} has {arr.size} values, expected {p} (or one scalar)")
    if not np.all(np.isfinite(arr)):
        raise InvalidTrajectory(f"{what} must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class CosineReference:
    r"""The paper's :math:`x_{2d}(t) = x_0 + A\,(1 - \cos\omega t)`.

    Attributes:
        start: x0 (p,) [rad].
        amplitude: A (p,) [rad].
        omega: ω [rad/s].
    """

    start: np.ndarray
    amplitude: np.ndarray
    omega: float

    @property
    def p(self) -> int:
        """Number of position coordinates."""
        return int(self.start.size)

    def sample(self, t: float) -> MotionSample:
        """x2d, ẋ2d, ẍ2d at time t [s]."""
        w = self.omega
        c, s = math.cos(w * t), math.sin(w * t)
        A = self.amplitude
        return MotionSample(self.start + A * (1.0 - c), A * (w * s), A * (w * w * c))


@dataclass(frozen=True)
class SineReference:
    r""":math:`x_{2d}(t) = x_0 + A \sin(\omega t + \varphi)`.

    Attributes:
        start: x0 (p,).
        amplitude: A (p,).
        omega: ω [rad/s].
        phase: φ (p,) [rad].
    """

    start: np.ndarray
    amplitude: np.ndarray
    omega: float
    phase: np.ndarray

    @property
    def p(self) -> int:
        """Number of position coordinates."""
        return int(self.start.size)

    def sample(self, t: float) -> MotionSample:
        """x2d, ẋ2d, ẍ2d at time t [s]."""
        w = self.omega
        arg = w * t + self.phase
        s, c = np.sin(arg), np.cos(arg)
        A = self.amplitude
        return MotionSample(self.start + A * s, A * w * c, -A * w * w * s)


@dataclass(frozen=True)
class WaypointReference:
    """A C² cubic spline through waypoints, at rest at both ends, held after the last.

    Attributes:
        times: Strictly increasing times (k,) [s], the first 0.
        points: Waypoints (k, p).
    """

    times: np.ndarray
    points: np.ndarray
    _spline: CubicSpline = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=float)
        pts = np.asarray(self.points, dtype=float)
        if t.ndim != 1 or t.size < 2 or pts.shape[0] != t.size or pts.ndim != 2:
            raise InvalidTrajectory(
                "waypoints need k >= 2 times and k points of p values each "
                f"(got {t.size} times and points of shape {pts.shape})"
            )
        if t[0] != 0.0 or np.any(np.diff(t) <= 0):
            raise InvalidTrajectory(f"waypoint times must start at 0 and increase: {t.tolist()}")
        object.__setattr__(self, "_spline", CubicSpline(t, pts, axis=0, bc_type="clamped"))

    @property
    def p(self) -> int:
        """Number of position coordinates."""
        return int(np.asarray(self.points).shape[1])

    def sample(self, t: float) -> MotionSample:
        """x2d, ẋ2d, ẍ2d at time t [s]."""
        end = float(self.times[-1])
        if t >= end:
            last = np.asarray(self.points[-1], dtype=float)
            return MotionSample(last.copy(), np.zeros(self.p), np.zeros(self.p))
        sp = self._spline
        return MotionSample(sp(t), sp(t, 1), sp(t, 2))


@dataclass(frozen=True)
class ForceProfile:
    """Desired contact force λd(t) (m,) [N]: constant, or a C² ramp from 0 over ``ramp_time``.

    Attributes:
        value: λd (m,) [N] (the surface's force on the robot along each row's normal).
        ramp_time: Duration of the quintic smoothstep ramp [s]; 0 for a constant.
    """

    value: np.ndarray
    ramp_time: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.ramp_time) and self.ramp_time >= 0.0):
            raise InvalidTrajectory(f"force ramp_time must be >= 0 s, got {self.ramp_time}")

    def sample(self, t: float) -> np.ndarray:
        """λd at time t [s] (m,)."""
        if self.ramp_time <= 0.0 or t >= self.ramp_time:
            return self.value
        s = max(t, 0.0) / self.ramp_time
        return self.value * (s * s * s * (10.0 - 15.0 * s + 6.0 * s * s))


@dataclass(frozen=True)
class TaskReference:
    """The whole task: a motion reference for x2 and a force profile for λ.

    Attributes:
        motion: x2d(t).
        force: λd(t).
    """

    motion: MotionReference
    force: ForceProfile


def make_motion(
    kind: str,
    p: int,
    start: np.ndarray,
    *,
    amplitude: float | Sequence[float] = 0.0,
    omega: float = 1.0,
    phase: float | Sequence[float] = 0.0,
    times: Sequence[float] | None = None,
    points: Sequence[Sequence[float]] | None = None,
) -> MotionReference:
    """Build a motion reference of ``kind`` ("cosine", "sine", "waypoints") for p coordinates.

    Raises:
        InvalidTrajectory: Unknown kind or malformed parameters.
    """
    start = _vector(start, p, "trajectory start")
    if not math.isfinite(omega):
        raise InvalidTrajectory(f"trajectory omega must be finite, got {omega}")
    if kind == "cosine":
        return CosineReference(start, _vector(amplitude, p, "trajectory amplitude"), float(omega))
    if kind == "sine":
        return SineReference(
            start,
            _vector(amplitude, p, "trajectory amplitude"),
            float(omega),
            _vector(phase, p, "trajectory phase"),
        )
    if kind == "waypoints":
        if times is None or points is None:
            raise InvalidTrajectory("waypoints need 'times' and 'points'")
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != p:
            raise InvalidTrajectory(
                f"each waypoint needs {p} values (one per position coordinate), "
                f"got shape {pts.shape}"
            )
        return WaypointReference(np.asarray(times, dtype=float), pts)
    raise InvalidTrajectory(f"unknown trajectory kind {kind!r}; use cosine, sine or waypoints")
