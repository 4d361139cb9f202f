r"""Desired motion x2d(t) of the position coordinates and desired contact force λd(t).

Motion references (p = n − m position coordinates, values in rad or m):

- :class:`CosineReference`: the paper's form :math:`x_{2d}(t) = x_0 + A\,(1 - \cos\omega t)`
  (Section V: x0 = −π/2, A = 0.9, ω = 1.26 rad/s), which starts at rest at x0;
- :class:`SineReference`: :math:`x_0 + A \sin(\omega t + \varphi)`;
- :class:`WaypointReference`: a C² cubic spline through joint-space waypoints, at rest at both
  ends (``scipy.interpolate.CubicSpline`` with clamped ends), held after the last one. A spec's
  waypoints must start where the run starts, at x2(0) (within
  :data:`WAYPOINT_START_TOLERANCE`), or be offsets from it (``relative = true``):
  :func:`make_motion` refuses a first waypoint elsewhere, which would be a step.

Force references (m constraint rows, newtons): :class:`ForceProfile`, a constant λd or a
C² (quintic smoothstep) ramp from zero to λd over ``ramp_time`` seconds.

Every reference is sampled by one compiled function (:func:`sample_motion`,
:func:`sample_force`) from its packed arrays (:class:`MotionArrays`); ``sample(t)`` in Python
and the control loop call the same function.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np
from numba import njit
from scipy.interpolate import CubicSpline

from .errors import InvalidTrajectory
from .layout import take

#: Kinds of packed motion (``MotionArrays.kind``).
MOTION_COSINE, MOTION_SINE, MOTION_SPLINE = 0, 1, 2
#: How far [rad or m] a spec's first waypoint may be from x2(0), per coordinate: the 4
#: decimals ``inspect`` prints (−1.5708 for −π/2 is 3.7e-6 off) pass; a step does not.
WAYPOINT_START_TOLERANCE = 1e-3


class MotionSample(NamedTuple):
    """x2d, ẋ2d, ẍ2d at one time, each (p,) [rad, rad/s, rad/s²] (or m for prismatic)."""

    x: np.ndarray
    xd: np.ndarray
    xdd: np.ndarray


class MotionArrays(NamedTuple):
    """A motion reference packed for :func:`sample_motion`.

    Attributes:
        kind: (1,) MOTION_COSINE, MOTION_SINE or MOTION_SPLINE.
        omega: (1,) ω [rad/s] of the analytic kinds.
        start, amplitude, phase: (p,) x0, A and φ of the analytic kinds.
        breaks: (K + 1,) the spline's breakpoints [s] (K ≥ 1).
        coeffs: (4, K, p) its polynomial coefficients, highest power first
            (``scipy.interpolate.PPoly`` convention).
    """

    kind: np.ndarray
    omega: np.ndarray
    start: np.ndarray
    amplitude: np.ndarray
    phase: np.ndarray
    breaks: np.ndarray
    coeffs: np.ndarray


@njit(cache=True, inline="always", error_model="numpy")
def motion_arrays(ci, cf, oi, of, p, K):
    """Views of a packed motion in (ci, cf) from (oi, of); returns (MotionArrays, oi, of)."""
    kind, oi = take(ci, oi, 1)
    omega, of = take(cf, of, 1)
    start, of = take(cf, of, p)
    amplitude, of = take(cf, of, p)
    phase, of = take(cf, of, p)
    breaks, of = take(cf, of, K + 1)
    coeffs = cf[of : of + 4 * K * p].reshape((4, K, p))
    of += 4 * K * p
    return MotionArrays(kind, omega, start, amplitude, phase, breaks, coeffs), oi, of


@njit(cache=True, inline="always", error_model="numpy")
def _motion_layout(ci, cf):
    """A motion packed on its own (header p, K)."""
    ma, oi, of = motion_arrays(ci, cf, 2, 0, ci[0], ci[1])
    return ma, oi, of


@njit(cache=True, inline="always", error_model="numpy")
def sample_motion(ma, t, x, xd, xdd):
    r"""x2d(t), ẋ2d(t), ẍ2d(t) of a packed motion into x, xd, xdd (p,).

    Cosine: :math:`x_0 + A(1 - \cos\omega t)`; sine: :math:`x_0 + A\sin(\omega t + \varphi)`;
    spline: the cubic of the interval holding t (clamped to the first interval before 0),
    held at its last value, at rest, after the last breakpoint.
    """
    p = x.shape[0]
    kind = ma.kind[0]
    w = ma.omega[0]
    if kind == MOTION_COSINE:
        c, s = math.cos(w * t), math.sin(w * t)
        for j in range(p):
            A = ma.amplitude[j]
            x[j] = ma.start[j] + A * (1.0 - c)
            xd[j] = A * w * s
            xdd[j] = A * w * w * c
        return
    if kind == MOTION_SINE:
        for j in range(p):
            arg = w * t + ma.phase[j]
            A = ma.amplitude[j]
            s, c = math.sin(arg), math.cos(arg)
            x[j] = ma.start[j] + A * s
            xd[j] = A * w * c
            xdd[j] = -A * w * w * s
        return
    b = ma.breaks
    K = b.shape[0] - 1
    if t >= b[K]:  # held after the last breakpoint
        s = b[K] - b[K - 1]
        for j in range(p):
            c0, c1, c2, c3 = (
                ma.coeffs[0, K - 1, j],
                ma.coeffs[1, K - 1, j],
                ma.coeffs[2, K - 1, j],
                ma.coeffs[3, K - 1, j],
            )
            x[j] = ((c0 * s + c1) * s + c2) * s + c3
            xd[j] = 0.0
            xdd[j] = 0.0
        return
    lo, hi = 0, K - 1
    while lo < hi:  # the last interval whose start is <= t
        mid = (lo + hi + 1) // 2
        if b[mid] <= t:
            lo = mid
        else:
            hi = mid - 1
    s = t - b[lo]
    for j in range(p):
        c0, c1, c2, c3 = (
            ma.coeffs[0, lo, j],
            ma.coeffs[1, lo, j],
            ma.coeffs[2, lo, j],
            ma.coeffs[3, lo, j],
        )
        x[j] = ((c0 * s + c1) * s + c2) * s + c3
        xd[j] = (3.0 * c0 * s + 2.0 * c1) * s + c2
        xdd[j] = 6.0 * c0 * s + 2.0 * c1


@njit(cache=True, inline="always", error_model="numpy")
def sample_force(value, ramp_time, t, out):
    r"""λd(t) into out (m,): ``value``, reached from 0 by the quintic smoothstep
    :math:`s^3(10 - 15 s + 6 s^2)`, s = t/T, over T = ``ramp_time`` (none when T ≤ 0)."""
    m = out.shape[0]
    if ramp_time <= 0.0 or t >= ramp_time:
        for i in range(m):
            out[i] = value[i]
        return
    s = max(t, 0.0) / ramp_time
    g = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
    for i in range(m):
        out[i] = value[i] * g


class MotionReference(Protocol):
    """Anything with ``sample(t)``, a dimension ``p`` and packed arrays for the loop."""

    @property
    def p(self) -> int:
        """Number of position coordinates."""
        ...

    def sample(self, t: float) -> MotionSample:
        """x2d, ẋ2d, ẍ2d at time t [s]."""
        ...

    def pack(self) -> MotionParts:
        """The packed form (:class:`MotionParts`)."""
        ...


class MotionParts(NamedTuple):
    """The parameters of a packed motion (what :func:`motion_arrays` slices)."""

    kind: int
    omega: float
    start: np.ndarray
    amplitude: np.ndarray
    phase: np.ndarray
    breaks: np.ndarray
    coeffs: np.ndarray


def fill_motion(ma: MotionArrays, parts: MotionParts) -> None:
    """Write a motion's parameters into packed views."""
    ma.kind[0] = parts.kind
    ma.omega[0] = parts.omega
    ma.start[:] = parts.start
    ma.amplitude[:] = parts.amplitude
    ma.phase[:] = parts.phase
    ma.breaks[:] = parts.breaks
    ma.coeffs[:] = parts.coeffs


def _no_spline(p: int) -> tuple[np.ndarray, np.ndarray]:
    return np.array([0.0, 1.0]), np.zeros((4, 1, p))


class _Sampled:
    """``sample(t)`` through the compiled sampler on this reference's own packed arrays."""

    def pack(self) -> MotionParts:  # pragma: no cover - each reference defines it
        raise NotImplementedError

    @property
    def arrays(self) -> MotionArrays:
        """This reference packed for the compiled sampler."""
        from .layout import allocate

        cached = self.__dict__.get("_arrays")
        if cached is None:
            parts = self.pack()
            pk = allocate(_motion_layout, [parts.start.size, parts.breaks.size - 1])
            fill_motion(pk.views, parts)
            cached = pk.views
            object.__setattr__(self, "_arrays", cached)
        return cached

    def sample(self, t: float) -> MotionSample:
        """x2d, ẋ2d, ẍ2d at time t [s]."""
        ma = self.arrays
        p = ma.start.size
        x, xd, xdd = np.empty(p), np.empty(p), np.empty(p)
        sample_motion(ma, float(t), x, xd, xdd)
        return MotionSample(x, xd, xdd)


def _floats(value: object, what: str) -> np.ndarray:
    """``value`` as a float array; ragged lists or non-numbers are an InvalidTrajectory."""
    if isinstance(value, str | bytes):
        raise InvalidTrajectory(f"{what} must be numbers, got a string")
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InvalidTrajectory(
            f"{what} must be numbers, lists of one length (got {str(exc).split(';')[0][:120]})"
        ) from exc


def _vector(value: float | Sequence[float] | np.ndarray, p: int, what: str) -> np.ndarray:
    arr = _floats(value, what)
    if arr.ndim == 0:
        arr = np.full(p, float(arr))
    arr = arr.reshape(-1)
    if arr.shape != (p,):
        raise InvalidTrajectory(f"{what} has {arr.size} values, expected {p} (or one scalar)")
    if not np.all(np.isfinite(arr)):
        raise InvalidTrajectory(f"{what} must be finite, got {arr.tolist()[:8]}")
    return arr


def _amplitude_text(amplitude: np.ndarray) -> str:
    a = np.abs(np.asarray(amplitude, dtype=float))
    return f"|A| <= {float(a.max()):.3g}" if a.size else "A = []"


@dataclass(frozen=True, repr=False)
class CosineReference(_Sampled):
    r"""The paper's :math:`x_{2d}(t) = x_0 + A\,(1 - \cos\omega t)`.

    Attributes:
        start: x0 (p,) [rad].
        amplitude: A (p,) [rad].
        omega: ω [rad/s].
    """

    start: np.ndarray
    amplitude: np.ndarray
    omega: float

    def __repr__(self) -> str:
        return (
            f"CosineReference(p = {self.p}, omega = {self.omega:g} rad/s, "
            f"{_amplitude_text(self.amplitude)})"
        )

    @property
    def p(self) -> int:
        """Number of position coordinates."""
        return int(np.asarray(self.start).size)

    def pack(self) -> MotionParts:
        """The packed form."""
        b, c = _no_spline(self.p)
        z = np.zeros(self.p)
        st, A = np.asarray(self.start, float), np.asarray(self.amplitude, float)
        return MotionParts(MOTION_COSINE, float(self.omega), st, A, z, b, c)


@dataclass(frozen=True, repr=False)
class SineReference(_Sampled):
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

    def __repr__(self) -> str:
        return (
            f"SineReference(p = {self.p}, omega = {self.omega:g} rad/s, "
            f"{_amplitude_text(self.amplitude)})"
        )

    @property
    def p(self) -> int:
        """Number of position coordinates."""
        return int(np.asarray(self.start).size)

    def pack(self) -> MotionParts:
        """The packed form."""
        b, c = _no_spline(self.p)
        st, A = np.asarray(self.start, float), np.asarray(self.amplitude, float)
        return MotionParts(
            MOTION_SINE, float(self.omega), st, A, np.asarray(self.phase, float), b, c
        )


@dataclass(frozen=True, repr=False)
class WaypointReference(_Sampled):
    """A C² cubic spline through waypoints, at rest at both ends, held after the last.

    Attributes:
        times: Strictly increasing times (k,) [s], the first 0.
        points: Waypoints (k, p).
    """

    times: np.ndarray
    points: np.ndarray
    _spline: CubicSpline = field(init=False, repr=False, compare=False)

    def __repr__(self) -> str:
        t = np.asarray(self.times, dtype=float)
        return f"WaypointReference({t.size} points over {t[-1]:g} s, p = {self.p})"

    def __post_init__(self) -> None:
        t = _floats(self.times, "waypoint times")
        pts = _floats(self.points, "waypoint points")
        if t.ndim != 1 or t.size < 2 or pts.ndim != 2 or pts.shape[0] != t.size or not pts.size:
            raise InvalidTrajectory(
                "waypoints need k >= 2 times and k points of p values each "
                f"(got {t.size} times and points of shape {pts.shape})"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(pts))):
            raise InvalidTrajectory("waypoint times and points must be finite")
        if t[0] != 0.0 or np.any(np.diff(t) <= 0):
            raise InvalidTrajectory(
                f"waypoint times must start at 0 and increase: {t.tolist()[:8]}"
            )
        object.__setattr__(self, "_spline", CubicSpline(t, pts, axis=0, bc_type="clamped"))

    @property
    def p(self) -> int:
        """Number of position coordinates."""
        return int(np.asarray(self.points).shape[1])

    def pack(self) -> MotionParts:
        """The packed form: scipy's spline coefficients."""
        sp = self._spline
        z = np.zeros(self.p)
        return MotionParts(
            MOTION_SPLINE, 0.0, z, z, z, np.asarray(sp.x, float), np.asarray(sp.c, float)
        )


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
        value = np.ascontiguousarray(self.value, dtype=float).reshape(-1)
        if not np.all(np.isfinite(value)):
            raise InvalidTrajectory(f"desired force must be finite, got {value.tolist()[:8]}")
        object.__setattr__(self, "value", value)
        if not (math.isfinite(self.ramp_time) and self.ramp_time >= 0.0):
            raise InvalidTrajectory(f"force ramp_time must be >= 0 s, got {self.ramp_time}")

    def sample(self, t: float) -> np.ndarray:
        """λd at time t [s] (m,)."""
        out = np.empty(self.value.size)
        sample_force(self.value, float(self.ramp_time), float(t), out)
        return out


@dataclass(frozen=True, repr=False)
class TaskReference:
    """The whole task: a motion reference for x2 and a force profile for λ.

    Attributes:
        motion: x2d(t).
        force: λd(t).
    """

    motion: MotionReference
    force: ForceProfile

    def __repr__(self) -> str:
        lam = np.array2string(np.asarray(self.force.value), precision=3)
        ramp = f", ramp {self.force.ramp_time:g} s" if self.force.ramp_time > 0 else ""
        return f"TaskReference({self.motion!r}; lambda_d = {lam} N{ramp})"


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
    relative: bool = False,
    names: Sequence[str] | None = None,
) -> MotionReference:
    """Build a motion reference of ``kind`` ("cosine", "sine", "waypoints") for p coordinates.

    For ``"waypoints"``, ``start`` is x2(0), where the run starts: the first point must be
    within :data:`WAYPOINT_START_TOLERANCE` of it (per coordinate), or, with ``relative``, the
    points are offsets from it (the first within the tolerance of 0).

    Args:
        names: The position coordinates' names, for messages (``x2[j]`` otherwise).

    Raises:
        InvalidTrajectory: Unknown kind or malformed parameters; waypoints that do not start
            at x2(0) (one line naming the coordinate, its value and x2(0)).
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
        pts = _floats(points, "waypoint points")
        if pts.ndim != 2 or pts.shape[1] != p or pts.shape[0] == 0:
            raise InvalidTrajectory(
                f"each waypoint needs {p} values (one per position coordinate), "
                f"got shape {pts.shape}"
            )
        label = list(names) if names is not None else [f"x2[{j}]" for j in range(p)]
        first = pts[0] if relative else pts[0] - start
        j = int(np.argmax(np.abs(first))) if np.all(np.isfinite(first)) else 0
        if not abs(first[j]) <= WAYPOINT_START_TOLERANCE:
            if relative:
                problem = (
                    f"the first relative waypoint moves {label[j]} by {first[j]:.6g} from "
                    f"x2(0) = {start[j]:.6g}: offsets start at 0 (within "
                    f"{WAYPOINT_START_TOLERANCE:g}), make the first point 0"
                )
            else:
                problem = (
                    f"the first waypoint puts {label[j]} at {pts[0, j]:.6g} but the run starts "
                    f"at x2(0) = {start[j]:.6g} (off by {abs(first[j]):.3g} > "
                    f"{WAYPOINT_START_TOLERANCE:g}, a step): start the points at x2(0), or set "
                    "relative = true to give offsets from it"
                )
            raise InvalidTrajectory(problem)
        if relative:
            pts = pts + start
        return WaypointReference(_floats(times, "waypoint times"), pts)
    raise InvalidTrajectory(f"unknown trajectory kind {kind!r}; use cosine, sine or waypoints")


__all__ = [
    "MOTION_COSINE",
    "MOTION_SINE",
    "MOTION_SPLINE",
    "WAYPOINT_START_TOLERANCE",
    "CosineReference",
    "ForceProfile",
    "MotionArrays",
    "MotionParts",
    "MotionReference",
    "MotionSample",
    "SineReference",
    "TaskReference",
    "WaypointReference",
    "make_motion",
    "sample_force",
    "sample_motion",
]
