r"""Paths on the surface in world terms (``[trajectory] space = "task"``).

A user states a surface task as a path of the tool point in world coordinates; the controller
tracks x2d(t), the position coordinates of the frozen partition. This module turns one into the
other:

1. **A world path** (:class:`TaskPath`): a ``circle`` (:func:`circle_path`), ``waypoints``
   (:func:`waypoint_path`) or a ``raster`` wiping pattern (:func:`raster_path`), each a C²
   curve p(t) [m] at rest at both ends. Every point is *projected onto the tool point's
   surface* h(p) = 0 by Newton steps along the gradient, :math:`p \leftarrow p - h\,N/|N|^2`
   (:func:`project_onto`); a point given more than :data:`OFF_SURFACE_TOLERANCE` from the
   surface is refused as off the surface, with its time.
2. **Inverse kinematics on the manifold** (:class:`ManifoldIK`) at every sample of the path
   (:data:`PATH_RATE`): q with the stacked residual

   .. math::

       e(q) = \begin{bmatrix} \Phi(q) \\ T_t^\top (p(q) - p_d(t)) \\ \psi(q) - \psi_d(t)
       \end{bmatrix} = 0,

   Φ the scenario's constraint rows (the tool point on the surface, and whatever else the
   scenario constrains), :math:`T_t` (3 × 2) a basis of the tangent plane at p_d, and ψ the
   *spin*: the angle about the surface normal of one tool axis, measured in the tangent plane
   from a world direction g (both fixed at ``[initial]``: the frame axis least aligned with the
   normal there, and its projection onto the tangent plane at the path's first point, so ψ = 0
   is the start orientation). The spin is held at ψd = 0 unless a ``spin`` profile is given.
   Gauss–Newton steps with the (damped) pseudo-inverse of the task Jacobian J_e, plus the
   projection of the pull towards a reference posture q_ref onto the null space of J_e,

   .. math::

       \Delta q = -J_e^{+} e + (I - J_e^{+} J_e)(q_{ref} - q),

   warm-started from the previous sample. Its fixed points are e = 0 with q − q_ref orthogonal
   to the null space: the KKT conditions of min ‖q − q_ref‖² subject to e(q) = 0. So a
   redundant arm takes, at every point of the path, the solution **nearest (in joint space,
   unweighted) to the start posture** — a function of the path point and the spin only, which
   returns to the start posture whenever the path does (no null-space drift over laps).
3. **The start configuration** is the solution at the path's first point nearest to
   ``[initial]`` (q_ref = the ``[initial]`` configuration); every later sample uses q_ref = the
   start configuration.
4. **x2d(t)** = q(t)[position coordinates], a clamped C² cubic spline through the samples
   (:class:`~constrained_control.trajectory.WaypointReference`, which the compiled loop
   samples). Unless ``[partition]`` fixes them, the force coordinates are the ones whose J1
   stays best conditioned along the whole path.
5. **Checks before the run**, over the whole path (:func:`plan_task`): reachability (the
   inverse kinematics converged), URDF joint position limits, joint velocity limits along
   q̇(t), partition conditioning cond(J1) ≤ :data:`MAX_CONDITION`, and that x2d(t) maps back
   (through Ω) onto p_d(t) between the samples to :data:`SPLINE_TOLERANCE`. Each refusal is one
   line with the time and the cause.

After a run, :meth:`TaskPlan.annotate` adds ``p_d`` (the desired tool point), ``p_tool`` (the
tool point at the logged q) and, when the tool constraint has an ``axis``, ``axis_error`` (the
angle between the tool axis and the inward normal) to the log; the task metrics and
``fig_task_path.png`` are computed from those columns.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import pinocchio as pin
from scipy.interpolate import BSpline, CubicSpline, make_interp_spline

from .constraint import ConstraintSet
from .errors import (
    ConstrainedControlError,
    InvalidConstraint,
    InvalidTrajectory,
    JointLimitOnPath,
    SingularPartition,
    SpecError,
    TaskPathError,
    UnreachablePath,
    echo,
)
from .reduced import Partition, partition_condition
from .surfaces import Surface, orthonormal_complement
from .trajectory import WaypointReference

if TYPE_CHECKING:
    from .scenario import Scenario
    from .spec import TrajectorySpec

__all__ = [
    "CirclePath",
    "IKSolution",
    "ManifoldIK",
    "RasterPath",
    "SpinProfile",
    "TaskPath",
    "TaskPlan",
    "WaypointPath",
    "circle_path",
    "path_from_spec",
    "plan_from_spec",
    "plan_task",
    "project_onto",
    "raster_path",
    "tool_constraint",
    "waypoint_path",
]

#: Samples of the path per second for the inverse kinematics (and the x2d spline's knots) [Hz].
PATH_RATE = 200.0
#: Most samples a path may have (500 s at PATH_RATE).
MAX_PATH_SAMPLES = 100_001
#: Most passes of a raster.
MAX_RASTER_PASSES = 10_000
#: Longest edge of a raster [m] (its lengths and pass count must stay finite numbers).
MAX_RASTER_EDGE = 1e3
#: A given point (circle centre, waypoint, raster corner) farther than this from the surface is
#: refused as off the surface [m].
OFF_SURFACE_TOLERANCE = 0.05
#: |h| at which a projection onto the surface stops [m].
PROJECTION_TOLERANCE = 1e-12
#: The inverse kinematics' tolerance on every residual row [m or rad].
IK_TOLERANCE = 1e-11
#: Its tolerance on the null-space pull (the optimality of the posture) [rad or m].
POSTURE_TOLERANCE = 1e-9
#: Gauss–Newton iterations allowed per sample (then up to POLISH_ITERATIONS on the task alone).
IK_MAX_ITERATIONS = 200
POLISH_ITERATIONS = 20
#: Largest joint motion between two samples [rad or m] (40 rad/s at PATH_RATE): more is a jump
#: of the inverse kinematics to another branch (a singularity on the path).
MAX_SAMPLE_STEP = 0.2
#: Largest partition conditioning ‖J‖_F ‖J1⁻¹‖_F along the path (as for joint-space references).
MAX_CONDITION = 100.0
#: Worst distance allowed between the tool point that x2d(t) gives (through Ω) and p_d(t)
#: between the samples [m].
SPLINE_TOLERANCE = 1e-6
#: At most this many partitions are compared when choosing the force coordinates for a path.
MAX_PARTITIONS_COMPARED = 200

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _at(t: float) -> str:
    return f"t = {t:.3f} s"


def _unit(v: np.ndarray) -> np.ndarray:
    return np.asarray(v, dtype=float) / float(np.linalg.norm(v))


def _skew(r: np.ndarray) -> np.ndarray:
    """[r]×, so that [r]× b = r × b (numpy's cross is slow for single vectors)."""
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


# ------------------------------------------------------------------------ the surface
def _gradient(surface: Surface, p: Any, t: float) -> tuple[float, np.ndarray]:
    try:
        terms = surface.evaluate(p)
    except InvalidConstraint as exc:
        raise UnreachablePath(
            t, math.nan, f"the path point {np.round(p, 4).tolist()} at {_at(t)}: {exc}"
        ) from exc
    return float(terms.h[0]), terms.N[0].copy()


def project_onto(surface: Surface, p: Sequence[float] | np.ndarray, t: float = 0.0) -> np.ndarray:
    """The point of a one-row surface reached from p by Newton steps along the gradient.

    Args:
        surface: The surface (one row: plane, sphere, cylinder ...).
        p: A world point (3,) [m].
        t: The path time of the point [s] (for the message).

    Returns:
        The projected point (3,) [m], with |h| ≤ :data:`PROJECTION_TOLERANCE`.

    Raises:
        UnreachablePath: The surface has no gradient there, or Newton does not converge.
    """
    q = np.array(p, dtype=float).reshape(3)
    h = math.inf
    for _ in range(60):
        h, N = _gradient(surface, q, t)
        if abs(h) <= PROJECTION_TOLERANCE:
            return q
        g = float(N @ N)
        if not (math.isfinite(h) and g > 1e-24):
            break
        q = q - (h / g) * N
    raise UnreachablePath(
        t,
        abs(h),
        f"the path point at {_at(t)} does not project onto the {surface.kind} "
        f"(|h| = {abs(h):.3g} m after 60 Newton steps); move the path onto the surface",
    )


def _normal(surface: Surface, p: np.ndarray, t: float) -> np.ndarray:
    """The unit outward normal ∇h/|∇h| at p."""
    _, N = _gradient(surface, p, t)
    return _unit(N)


def _check_on_surface(surface: Surface, label: str, p: np.ndarray, t: float) -> None:
    h, _ = _gradient(surface, np.asarray(p, dtype=float), t)
    if not abs(h) <= OFF_SURFACE_TOLERANCE:
        raise UnreachablePath(
            t,
            abs(h),
            f"the path is off the surface: its {label} {np.round(p, 4).tolist()} (at {_at(t)}) "
            f"is {abs(h):.3g} m from the {surface.kind}, more than {OFF_SURFACE_TOLERANCE} m; "
            "give points on the surface",
        )


# ------------------------------------------------------------------------ world paths
class WorldCurve(Protocol):
    """A C² world curve at rest at both ends, before projection onto the surface."""

    @property
    def duration(self) -> float:
        """Its duration [s]."""
        ...

    def points(self, t: np.ndarray) -> np.ndarray:
        """Its points (k, 3) [m] at times t (k,) [s], held before 0 and after the end."""
        ...


def _ramp_integral(s: np.ndarray) -> np.ndarray:
    """∫₀ˢ of the quintic smoothstep σ(u) = u³(10 − 15u + 6u²), for s clipped to [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    return s**4 * (2.5 - 3.0 * s + s * s)


def _quintic(s: np.ndarray) -> np.ndarray:
    """The rest-to-rest quintic σ(s) = 10s³ − 15s⁴ + 6s⁵ (σ', σ'' zero at 0 and 1)."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


@dataclass(frozen=True, eq=False)
class CirclePath:
    r"""``circle``: around ``center`` in the tangent plane there, at 2π/period rad/s.

    The angle :math:`\theta(t) = \tfrac{2\pi}{T_p}S(t)`: the angular rate ramps up over
    :math:`T_r = \min(T_p/4, \text{laps}\,T_p)` with the quintic smoothstep, holds 2π/period,
    and ramps down over the last :math:`T_r`, so the path is C² and at rest at both ends; it
    lasts laps × period + T_r and turns exactly ``laps`` times.

    Attributes:
        center: The centre on the surface (3,) [m].
        normal: The unit normal there (3,) (the circle turns positively about it).
        start: Unit tangent (3,): the direction of the first point from the centre.
        radius: [m].
        period: One lap at full rate [s].
        laps: Turns (> 0, fractional allowed).
    """

    center: np.ndarray
    normal: np.ndarray
    start: np.ndarray
    radius: float
    period: float
    laps: float

    @property
    def ramp(self) -> float:
        """T_r [s]."""
        return min(self.period / 4.0, self.laps * self.period)

    @property
    def duration(self) -> float:
        """laps × period + T_r [s]."""
        return self.laps * self.period + self.ramp

    def angle(self, t: np.ndarray) -> np.ndarray:
        """θ(t) [rad]."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        T, Tr = self.duration, self.ramp
        S = np.where(
            t < Tr,
            Tr * _ramp_integral(t / Tr),
            np.where(
                t <= T - Tr, 0.5 * Tr + (t - Tr), (T - Tr) - Tr * _ramp_integral((T - t) / Tr)
            ),
        )
        return (2.0 * math.pi / self.period) * S

    def points(self, t: np.ndarray) -> np.ndarray:
        """The circle's points in the tangent plane (k, 3) [m]."""
        th = self.angle(t)[:, None]
        e2 = np.cross(self.normal, self.start)
        return self.center + self.radius * (np.cos(th) * self.start + np.sin(th) * e2)


@dataclass(frozen=True, eq=False)
class WaypointPath:
    """``waypoints``: a quintic spline through world points (C⁴), with zero velocity and
    acceleration at both ends, so that the path held before 0 and after the end is C².

    Attributes:
        times: Strictly increasing times (k,) [s], the first 0.
        waypoints: The points (k, 3) [m] (already on the surface).
    """

    times: np.ndarray
    waypoints: np.ndarray
    _spline: BSpline = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        rest = [(1, np.zeros(3)), (2, np.zeros(3))]
        spline = make_interp_spline(self.times, self.waypoints, k=5, bc_type=(rest, rest))
        object.__setattr__(self, "_spline", spline)

    @property
    def duration(self) -> float:
        """The last time [s]."""
        return float(self.times[-1])

    def points(self, t: np.ndarray) -> np.ndarray:
        """The spline's points (k, 3) [m]."""
        return np.asarray(self._spline(np.clip(t, 0.0, self.duration)), dtype=float)


@dataclass(frozen=True, eq=False)
class RasterPath:
    """``raster``: straight segments between vertices, each rest-to-rest.

    Each segment of length L takes 15 L / (8 v) s (v = ``speed``) along the quintic σ, whose
    peak rate is 15/8: the tool reaches ``speed`` mid-segment, stops at every vertex, and the
    path is C² (velocity and acceleration vanish at the vertices).

    Attributes:
        vertices: (k, 3) [m] the corners of the boustrophedon, in order.
        times: (k,) [s] when the tool is at each vertex.
        speed: The peak tool speed [m/s].
    """

    vertices: np.ndarray
    times: np.ndarray
    speed: float

    @property
    def duration(self) -> float:
        """When the last pass ends [s]."""
        return float(self.times[-1])

    def points(self, t: np.ndarray) -> np.ndarray:
        """Points (k, 3) [m]."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        i = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, self.times.size - 2)
        t0, t1 = self.times[i], self.times[i + 1]
        s = _quintic((t - t0) / (t1 - t0))[:, None]
        a, b = self.vertices[i], self.vertices[i + 1]
        return np.asarray(a + s * (b - a))


@dataclass(frozen=True, eq=False)
class TaskPath:
    """A world curve on a surface: its points projected onto the surface.

    Attributes:
        kind: ``"circle"``, ``"waypoints"`` or ``"raster"``.
        curve: The world curve.
        surface: The tool point's surface (one row).
    """

    kind: str
    curve: CirclePath | WaypointPath | RasterPath
    surface: Surface

    @property
    def duration(self) -> float:
        """[s]."""
        return self.curve.duration

    def sample(self, t: Sequence[float] | np.ndarray) -> np.ndarray:
        """p_d at times t (k,) [s]: the curve's points projected onto the surface (k, 3) [m].

        Raises:
            UnreachablePath: A point that does not project (with its time).
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        raw = self.curve.points(t)
        return np.array(
            [project_onto(self.surface, p, float(s)) for p, s in zip(raw, t, strict=True)]
        )


def _check_samples(duration: float, what: str) -> None:
    limit = (MAX_PATH_SAMPLES - 1) / PATH_RATE
    if not (math.isfinite(duration) and duration <= limit):
        raise InvalidTrajectory(
            f"the {what} lasts {duration:.4g} s, longer than the {limit:g} s a task path may; "
            "shorten it"
        )


def _floats(value: Any, what: str) -> np.ndarray:
    """``value`` as a float array; ragged lists or non-numbers are an InvalidTrajectory."""
    if isinstance(value, str | bytes):
        raise InvalidTrajectory(f"{what} must be numbers [m], got {echo(value)}")
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InvalidTrajectory(
            f"{what} must be numbers [m] in lists of one length, got {echo(value)}"
        ) from exc


def _vec3(value: Any, what: str) -> np.ndarray:
    arr = _floats(value, what).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InvalidTrajectory(f"{what} must be 3 finite numbers [m], got {echo(value)}")
    return arr


def _positive(value: float, what: str) -> float:
    x = float(value)
    if not (math.isfinite(x) and x > 0.0):
        raise InvalidTrajectory(f"{what} must be > 0, got {echo(value)}")
    return x


def circle_path(
    surface: Surface,
    center: Sequence[float],
    radius: float,
    period: float,
    laps: float = 1.0,
    toward: Sequence[float] | np.ndarray | None = None,
) -> TaskPath:
    """A circle on the surface around ``center`` (projected onto it first).

    The circle lies in the tangent plane at the projected centre, turns positively about the
    outward normal there, starts at its point nearest to ``toward`` (the tool point at
    ``[initial]``; any point when None) and is projected onto the surface.

    Args:
        surface: The tool point's surface.
        center: [m], within :data:`OFF_SURFACE_TOLERANCE` of the surface.
        radius: [m].
        period: One lap [s].
        laps: Turns (> 0).
        toward: Where to start (3,) [m].

    Raises:
        InvalidTrajectory: Non-positive radius, period or laps; a path too long.
        UnreachablePath: The centre is off the surface or a point does not project.
    """
    c = _vec3(center, "the circle's center")
    radius = _positive(radius, "the circle's radius [m]")
    period = _positive(period, "the circle's period [s]")
    laps = _positive(laps, "the circle's laps")
    _check_on_surface(surface, "center", c, 0.0)
    c0 = project_onto(surface, c, 0.0)
    n = _normal(surface, c0, 0.0)
    d = None
    if toward is not None:
        d = _vec3(toward, "toward") - c0
        d = d - (d @ n) * n
    if d is None or float(np.linalg.norm(d)) < 1e-9:
        d = orthonormal_complement(n)[0]
    curve = CirclePath(c0, n, _unit(d), radius, period, laps)
    _check_samples(curve.duration, "circle")
    return TaskPath("circle", curve, surface)


def waypoint_path(
    surface: Surface, times: Sequence[float], points: Sequence[Sequence[float]]
) -> TaskPath:
    """A spline through world points (each projected onto the surface), at rest at the ends
    (:class:`WaypointPath`).

    Raises:
        InvalidTrajectory: Fewer than 2 points, times not starting at 0 or not increasing,
            points not of 3 finite values, a path too long.
        UnreachablePath: A waypoint off the surface (with its time).
    """
    t = _floats(times, "the waypoint times").reshape(-1)
    pts = _floats(points, "the waypoints")
    if t.size < 2 or pts.ndim != 2 or pts.shape != (t.size, 3):
        raise InvalidTrajectory(
            "task-space waypoints need k >= 2 times and k points of 3 values [m] each "
            f"(got {t.size} times and points of shape {pts.shape})"
        )
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(pts))):
        raise InvalidTrajectory("waypoint times and points must be finite")
    if t[0] != 0.0 or np.any(np.diff(t) <= 0):
        raise InvalidTrajectory(f"waypoint times must start at 0 and increase: {t.tolist()[:8]}")
    _check_samples(float(t[-1]), "waypoint path")
    on = []
    for i, (p, s) in enumerate(zip(pts, t, strict=True)):
        _check_on_surface(surface, f"waypoint #{i + 1}", p, float(s))
        on.append(project_onto(surface, p, float(s)))
    return TaskPath("waypoints", WaypointPath(t, np.array(on)), surface)


def raster_vertices(
    corner: np.ndarray, edges: np.ndarray, spacing: float
) -> tuple[np.ndarray, float]:
    """The boustrophedon's vertices over the rectangle corner + a·u + b·v, a, b ∈ [0, 1].

    Passes run along the first edge u; they are ⌈|v|/spacing⌉ + 1, equally spaced along the
    second edge v by |v| / ⌈|v|/spacing⌉ ≤ ``spacing``, the first through ``corner`` and the
    last through corner + v (so the whole rectangle is within spacing/2 of a pass). Returns the
    vertices (2 per pass) and the pass spacing used [m].
    """
    u, v = edges
    lv = float(np.linalg.norm(v))
    steps = max(1, math.ceil(lv / spacing - 1e-9))
    d = v / steps
    out = []
    for j in range(steps + 1):
        base = corner + j * d
        out.extend([base, base + u] if j % 2 == 0 else [base + u, base])
    return np.array(out), lv / steps


def raster_path(
    surface: Surface,
    corner: Sequence[float],
    edges: Sequence[Sequence[float]],
    spacing: float,
    speed: float,
) -> TaskPath:
    """A boustrophedon wiping pattern over the rectangle ``corner`` + ``edges`` on the surface.

    Passes along ``edges[0]``, stepping along ``edges[1]`` by at most ``spacing`` (see
    :func:`raster_vertices`); every segment rest-to-rest at peak speed ``speed``
    (:class:`RasterPath`); every point projected onto the surface.

    Args:
        surface: The tool point's surface.
        corner: The first point [m].
        edges: Two vectors (2, 3) [m], not parallel: the rectangle's sides from ``corner``.
        spacing: Largest distance between passes [m] (> 0).
        speed: Peak tool speed [m/s] (> 0).

    Raises:
        InvalidTrajectory: Spacing or speed ≤ 0, zero or parallel edges, too many passes or
            a path too long.
        UnreachablePath: A corner of the rectangle off the surface (with the time it is met).
    """
    c = _vec3(corner, "the raster's corner")
    e = _floats(edges, "the raster's edges")
    if e.shape != (2, 3) or not np.all(np.isfinite(e)):
        raise InvalidTrajectory(
            f"the raster's edges must be two vectors of 3 finite numbers [m], got {echo(edges)}"
        )
    if not (math.isfinite(float(spacing)) and float(spacing) > 0.0):
        raise InvalidTrajectory(
            f"the raster's spacing must be > 0 m (the distance between passes), got {echo(spacing)}"
        )
    speed = _positive(speed, "the raster's speed [m/s]")
    with np.errstate(over="ignore"):  # an overflowing length is refused just below
        lu, lv = float(np.linalg.norm(e[0])), float(np.linalg.norm(e[1]))
    if not (math.isfinite(lu) and math.isfinite(lv) and lu <= MAX_RASTER_EDGE >= lv):
        raise InvalidTrajectory(
            f"the raster's edges are {lu:.3g} m and {lv:.3g} m long, more than the "
            f"{MAX_RASTER_EDGE:g} m a raster may have; give the rectangle's sides [m]"
        )
    if lu < 1e-9 or lv < 1e-9:
        raise InvalidTrajectory("the raster's edges must be nonzero vectors")
    if float(np.linalg.norm(np.cross(e[0], e[1]))) < 1e-6 * lu * lv:
        raise InvalidTrajectory(
            "the raster's two edges are parallel; give two sides of a rectangle"
        )
    ratio = lv / float(spacing)
    passes = math.ceil(ratio - 1e-9) + 1 if ratio <= MAX_RASTER_PASSES else MAX_RASTER_PASSES + 1
    if passes > MAX_RASTER_PASSES:
        raise InvalidTrajectory(
            f"the raster needs {passes if ratio <= MAX_RASTER_PASSES else 'more'} passes "
            f"(edge {lv:.3g} m at spacing "
            f"{float(spacing):.3g} m), more than {MAX_RASTER_PASSES}; raise the spacing"
        )
    verts, _ = raster_vertices(c, e, float(spacing))
    lengths = np.linalg.norm(np.diff(verts, axis=0), axis=1)
    times = np.concatenate([[0.0], np.cumsum(15.0 * lengths / (8.0 * speed))])
    _check_samples(float(times[-1]), "raster")
    corners = {
        "corner": c,
        "corner + edges[0]": c + e[0],
        "corner + edges[1]": c + e[1],
        "corner + edges[0] + edges[1]": c + e[0] + e[1],
    }
    for label, p in corners.items():
        k = int(np.argmin(np.linalg.norm(verts - p, axis=1)))
        _check_on_surface(surface, label, p, float(times[k]))
    return TaskPath("raster", RasterPath(verts, times, speed), surface)


# ------------------------------------------------------------------------------ spin
@dataclass(frozen=True, eq=False)
class SpinProfile:
    """ψd(t): the spin about the normal from the start orientation [rad].

    ``SpinProfile()`` holds it at 0 (the start value); ``SpinProfile(value=a)`` at a constant;
    ``SpinProfile(times=..., angles=...)`` follows a clamped C² spline through (time, angle)
    pairs, held before the first and after the last; ``SpinProfile(free=True)`` leaves the spin
    to the posture term (no spin row: for arms with too few joints to hold it).
    """

    value: float = 0.0
    times: np.ndarray | None = None
    angles: np.ndarray | None = None
    free: bool = False
    _spline: CubicSpline | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not math.isfinite(self.value):
            raise InvalidTrajectory(f"spin must be finite [rad], got {self.value}")
        if self.times is None and self.angles is None:
            return
        if self.times is None or self.angles is None:
            raise InvalidTrajectory("a spin profile needs both times and angles")
        t = np.asarray(self.times, dtype=float).reshape(-1)
        a = np.asarray(self.angles, dtype=float).reshape(-1)
        if (
            t.size != a.size
            or t.size < 1
            or not (np.all(np.isfinite(t)) and np.all(np.isfinite(a)))
        ):
            raise InvalidTrajectory(
                "spin needs [time, angle] pairs of finite numbers ([s], [rad]), at least one"
            )
        if np.any(np.diff(t) <= 0):
            raise InvalidTrajectory(f"spin times must increase: {t.tolist()[:8]}")
        if t.size >= 2:
            object.__setattr__(self, "_spline", CubicSpline(t, a, bc_type="clamped"))
        else:
            object.__setattr__(self, "value", float(a[0]))

    @classmethod
    def from_spec(cls, spin: Any) -> SpinProfile:
        """From ``[trajectory] spin``: None, a number, ``"free"`` or [[time, angle], ...]."""
        if spin is None:
            return cls()
        if isinstance(spin, str):
            if spin != "free":
                raise InvalidTrajectory(f"spin must be a number, pairs or 'free', got {echo(spin)}")
            return cls(free=True)
        if isinstance(spin, int | float):
            return cls(value=float(spin))
        pairs = np.asarray(spin, dtype=float)
        if pairs.ndim != 2 or pairs.shape[1] != 2:
            raise InvalidTrajectory(f"spin pairs must be [time, angle] each, got {echo(spin)}")
        return cls(times=pairs[:, 0], angles=pairs[:, 1])

    def sample(self, t: np.ndarray) -> np.ndarray:
        """ψd at times t (k,) [rad]."""
        t = np.asarray(t, dtype=float)
        if self._spline is None or self.times is None:
            return np.full(t.shape, self.value)
        tt = np.asarray(self.times, dtype=float)
        return np.asarray(self._spline(np.clip(t, tt[0], tt[-1])), dtype=float)


# --------------------------------------------------------------- inverse kinematics
def tool_constraint(constraint: ConstraintSet) -> int:
    """The index of the one constraint that holds a point on a surface (the tool point's).

    Raises:
        InvalidTrajectory: None or several carry a surface, or its surface has more than one
            row (a curve or a point has no paths "on" it).
    """
    carrying = [i for i, c in enumerate(constraint.constraints) if c.surface.kind != "orientation"]
    if len(carrying) != 1:
        labels = ", ".join(constraint.labels)
        raise InvalidTrajectory(
            f"a task-space path moves the one tool point held on a surface; this scenario has "
            f"{len(carrying)} constraints with a surface ({labels}): keep exactly one "
            "[[constraint]] with a surface, or use space = 'joint'"
        )
    c = constraint.constraints[carrying[0]]
    if c.surface.rows != 1:
        raise InvalidTrajectory(
            f"a task-space path lies on a surface of one row (plane, sphere, cylinder ...); "
            f"the tool point's {c.surface.kind!r} has {c.surface.rows} rows (a curve or a "
            "point): use space = 'joint'"
        )
    return carrying[0]


@dataclass(frozen=True, eq=False)
class IKSolution:
    """One inverse-kinematics solve.

    Attributes:
        q: The configuration (nq,).
        residual: max |e| [m or rad] at q.
        posture: |(I − J⁺J)(q_ref − q)| at q: 0 at the nearest solution [rad or m].
        iterations: Gauss–Newton iterations spent.
        converged: Whether the task holds (residual ≤ :data:`IK_TOLERANCE`); the posture is
            optimal to :data:`POSTURE_TOLERANCE` unless the iterations ran out.
        distance: |p(q) − p_d| [m].
    """

    q: np.ndarray
    residual: float
    posture: float
    iterations: int
    converged: bool
    distance: float


class ManifoldIK:
    """Inverse kinematics of the tool point on the manifold Φ(q) = 0 (see the module's text).

    Args:
        constraint: The scenario's constraint set (all its rows are held).
        tool: Index of the tool point's constraint (:func:`tool_constraint`).
        q_init: The configuration that fixes the spin's zero (``[initial]``).
        p_first: The path's first point (3,) [m] (where the spin's reference direction is
            taken).
        spin: Whether the spin row is held (False: ``spin = "free"``).

    Raises:
        InvalidTrajectory: The arm has fewer joints than the rows to hold.
    """

    def __init__(
        self,
        constraint: ConstraintSet,
        tool: int,
        q_init: np.ndarray,
        p_first: np.ndarray,
        spin: bool = True,
    ) -> None:
        self.constraint = constraint
        self.robot = constraint.robot
        self.model = self.robot.model
        self.data = self.model.createData()
        self.tool = tool
        c = constraint.constraints[tool]
        self.surface = c.surface
        self.frame_id = constraint.frame_ids[tool]
        self.offset = np.asarray(c.offset, dtype=float)
        self.spin = spin
        rows = constraint.m + 2 + (1 if spin else 0)
        if rows > self.robot.nv:
            extra = " (or spin = 'free')" if spin else ""
            raise InvalidTrajectory(
                f"a task-space path holds {rows} rows (the constraint's {constraint.m}, 2 "
                f"tangential{', the spin' if spin else ''}) but the robot has {self.robot.nv} "
                f"joints; use a robot with at least {rows} joints{extra} or space = 'joint'"
            )
        _, _, R0, _ = self.kinematics(q_init)
        n = _normal(self.surface, np.asarray(p_first, dtype=float), 0.0)
        k = int(np.argmin(np.abs(R0.T @ n)))  # the frame axis least aligned with the normal
        self.axis = np.eye(3)[k]
        g = R0 @ self.axis
        self.reference = _unit(g - (g @ n) * n)

    def kinematics(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(p (3,), J_p (3, nv), R (3, 3), J_ω (3, nv)) of the tool point at q (world axes)."""
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        M = pin.updateFramePlacement(model, data, self.frame_id)
        J = pin.getFrameJacobian(model, data, self.frame_id, _LWA)
        R = M.rotation.copy()
        r = R @ self.offset
        Jw = J[3:].copy()
        Jp = J[:3] - _skew(r) @ Jw
        return M.translation + r, Jp, R, Jw

    def tangent(self, p_d: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(e1, e2): the tangent basis at p_d, e1 the spin's reference direction projected.

        Raises:
            TaskPathError: The reference direction is along the normal (the surface has turned
                by 90° from the start).
        """
        n = _normal(self.surface, p_d, t)
        g = self.reference - (self.reference @ n) * n
        if float(np.linalg.norm(g)) < 0.05:
            if self.spin:
                raise TaskPathError(
                    t,
                    f"at {_at(t)} the surface has turned by about 90 degrees from the path's "
                    "start, where the spin about the normal is no longer defined by the start "
                    "orientation; shorten the path or give spin = 'free'",
                )
            g = orthonormal_complement(n)[0]
        e1 = _unit(g)
        return e1, _cross(n, e1)

    def residual(
        self, q: np.ndarray, p_d: np.ndarray, e1: np.ndarray, e2: np.ndarray, psi_d: float
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """(e, J_e, |p − p_d|) at q: Φ, the tangential error and the spin error (module text)."""
        phi, J = self.constraint.compute_jacobian(q)
        p, Jp, R, Jw = self.kinematics(q)
        d = p - p_d
        T = np.vstack([e1, e2])
        rows = [phi, T @ d]
        jac = [J, T @ Jp]
        if self.spin:
            a = R @ self.axis
            x, y = float(a @ e1), float(a @ e2)
            r2 = x * x + y * y
            psi = math.atan2(y, x)
            err = (psi - psi_d + math.pi) % (2.0 * math.pi) - math.pi
            grad = (x * _cross(a, e2) - y * _cross(a, e1)) / max(r2, 1e-12)
            rows.append(np.array([err]))
            jac.append((grad @ Jw)[None, :])
        return np.concatenate(rows), np.vstack(jac), float(np.linalg.norm(d))

    def solve(
        self,
        q: np.ndarray,
        p_d: np.ndarray,
        psi_d: float,
        q_ref: np.ndarray,
        t: float = 0.0,
        max_iterations: int = IK_MAX_ITERATIONS,
    ) -> IKSolution:
        """The solution at (p_d, ψd) nearest to q_ref, from the warm start q.

        Args:
            q: Warm start (nq,).
            p_d: The desired tool point (3,) [m] on the surface.
            psi_d: The desired spin [rad].
            q_ref: The posture to stay near (nq,).
            t: The path time (for messages).
            max_iterations: Gauss–Newton iterations allowed.
        """
        q = np.array(q, dtype=float)
        e1, e2 = self.tangent(p_d, t)
        e, J, dist = self.residual(q, p_d, e1, e2, psi_d)
        it = 0
        while True:
            U, s, Vt = np.linalg.svd(J, full_matrices=False)
            rank = int(np.sum(s > 1e-9 * max(float(s[0]), 1e-12)))
            Vr = Vt[:rank]
            pull = q_ref - q
            pull = pull - Vr.T @ (Vr @ pull)
            res, post = float(np.max(np.abs(e))), float(np.linalg.norm(pull))
            if res <= IK_TOLERANCE and (post <= POSTURE_TOLERANCE or it >= max_iterations):
                # converged when the task holds (the posture may be only nearly optimal)
                return IKSolution(q, res, post, it, True, dist)
            if it >= max_iterations + POLISH_ITERATIONS:
                return IKSolution(q, res, post, it, False, dist)
            it += 1
            mu2 = 1e-12 if rank == s.size else 1e-8
            step = -(Vt.T * (s / (s * s + mu2))) @ (U.T @ e)
            # past max_iterations: Gauss–Newton on the task alone, to polish it
            dq = step + pull if it <= max_iterations else step
            big = float(np.max(np.abs(dq)))
            if big > 0.3:  # a trust region: far starts do not overshoot
                dq *= 0.3 / big
            alpha = 1.0
            while True:
                trial = q + alpha * dq
                e_t, J_t, d_t = self.residual(trial, p_d, e1, e2, psi_d)
                res_t = float(np.max(np.abs(e_t)))
                if res_t <= max(res, 1e-9) or alpha < 1e-3:
                    break
                alpha *= 0.5
            q, e, J, dist = trial, e_t, J_t, d_t


# ------------------------------------------------------------------------------- plan
@dataclass(frozen=True, eq=False)
class TaskPlan:
    """A task-space path turned into x2d(t), checked over the whole path.

    Attributes:
        path: The world path on the surface.
        spin: ψd(t).
        times: Sample times (K,) [s] (at :data:`PATH_RATE`).
        p_d: Desired tool points (K, 3) [m].
        q: Inverse-kinematics solutions (K, nq).
        q_start: The start configuration (nq,) (= q[0]).
        partition: The partition x2d(t) is written in.
        motion: x2d(t) (p coordinates), a clamped C² spline through q[:, position].
        tool: Index of the tool point's constraint.
        constraint: The scenario's constraint set.
        summary: Numbers of the plan for ``metrics.json``'s ``run`` (see :meth:`describe`).
    """

    path: TaskPath
    spin: SpinProfile
    times: np.ndarray
    p_d: np.ndarray
    q: np.ndarray
    q_start: np.ndarray
    partition: Partition
    motion: WaypointReference
    tool: int
    constraint: ConstraintSet
    summary: dict[str, Any]

    def describe(self) -> dict[str, Any]:
        """A JSON-friendly summary: ``kind``, ``duration`` [s], ``samples``, ``rate`` [Hz],
        ``ik_max_iterations``, ``spline_max_error`` [m], ``max_cond_J1``,
        ``max_posture_distance`` (max |q(t) − q_start|∞) and ``max_posture_residual``
        (max |(I − J⁺J)(q_start − q)|: 0 when every sample is the nearest solution) [rad or m],
        ``start_distance_from_initial`` [rad or m], ``force_coordinates``, ``spin``."""
        return dict(self.summary)

    def desired_points(self, t: Sequence[float] | np.ndarray) -> np.ndarray:
        """p_d(t) (k, 3) [m], held after the path's end."""
        return self.path.sample(t)

    def annotate(self, log: dict[str, np.ndarray]) -> None:
        """Add ``p_d``, ``p_tool`` (k, 3) [m] and, with a tool ``axis``, ``axis_error`` (k,)
        [rad] to a run's log (at its ticks ``t`` and configurations ``q``)."""
        t = np.asarray(log["t"], dtype=float)
        q = np.asarray(log["q"], dtype=float)
        raw = self.path.curve.points(t) if t.size else np.zeros((0, 3))
        p_d = np.full((t.size, 3), np.nan)
        pts = np.full((t.size, 3), np.nan)
        for k in range(t.size):  # a point that cannot be computed is NaN, never a lost run
            try:
                p_d[k] = project_onto(self.path.surface, raw[k], float(t[k]))
                if np.all(np.isfinite(q[k])):
                    pts[k] = self.constraint.compute_points(q[k])[self.tool]
            except ConstrainedControlError:
                continue
        log["p_d"] = p_d
        log["p_tool"] = pts
        errors = tool_axis_errors(self.constraint, self.tool, q, pts)
        if errors is not None:
            log["axis_error"] = errors


def tool_axis_errors(
    constraint: ConstraintSet, tool: int, q: np.ndarray, points: np.ndarray
) -> np.ndarray | None:
    """The angle [rad] between the tool ``axis`` (R·axis) and the inward normal −∇h/|∇h| at
    each configuration (k,), or None when the tool constraint has no ``axis``."""
    c = constraint.constraints[tool]
    axis = getattr(c, "axis", None)
    if axis is None:
        return None
    a = _unit(np.asarray(axis, dtype=float).reshape(3))
    model = constraint.robot.model
    data = model.createData()
    fid = constraint.frame_ids[tool]
    out = np.full(q.shape[0], np.nan)
    for k in range(q.shape[0]):
        if not (np.all(np.isfinite(q[k])) and np.all(np.isfinite(points[k]))):
            continue
        pin.framesForwardKinematics(model, data, q[k])
        w = data.oMf[fid].rotation @ a
        try:
            N = c.surface.evaluate(points[k]).N[0]
        except InvalidConstraint:
            continue
        inward = -N / np.linalg.norm(N)
        # atan2(|w x u|, w . u), not acos(w . u): acos loses half the digits near 0 (its
        # floor is sqrt(2 eps) = 2.1e-8 rad), where a held axis lives.
        out[k] = math.atan2(float(np.linalg.norm(np.cross(w, inward))), float(w @ inward))
    return out


def _joint_names(scenario: Scenario) -> list[str]:
    return list(scenario.robot.joint_names_v)


def _best_partition(J: np.ndarray, names: Sequence[str]) -> Partition:
    """The force coordinates whose worst cond(J1) over the samples J (K, m, n) is least."""
    _, m, n = J.shape
    combos = list(
        itertools.islice(itertools.combinations(range(n), m), MAX_PARTITIONS_COMPARED + 1)
    )
    if len(combos) > MAX_PARTITIONS_COMPARED:
        from .reduced import choose_partition

        return choose_partition(J[0], names)
    normJ = np.sqrt(np.einsum("kij,kij->k", J, J))
    best, best_worst = combos[0], math.inf
    for f in combos:
        J1 = J[:, :, list(f)]
        det = np.linalg.det(J1)
        if np.any(np.abs(det) < 1e-300):
            continue
        inv = np.linalg.inv(J1)
        worst = float(np.max(normJ * np.sqrt(np.einsum("kij,kij->k", inv, inv))))
        if worst < best_worst:
            best, best_worst = f, worst
    return Partition.from_force_indices(best, names)


def plan_task(
    scenario: Scenario,
    path: TaskPath,
    spin: SpinProfile | None = None,
    rate: float = PATH_RATE,
    limits: bool = True,
) -> TaskPlan:
    """Inverse kinematics along the path, the checks, and x2d(t).

    Side effects on the scenario: ``scenario.q0`` becomes the start configuration, and, unless
    the scenario's ``[partition]`` fixes the force coordinates, ``scenario.dynamics.partition``
    becomes the one best conditioned along the path (not yet frozen).

    Args:
        scenario: The scenario; its ``q0`` is the ``[initial]`` configuration.
        path: The world path (on the tool point's surface).
        spin: ψd(t) (held at the start value when None).
        rate: Samples per second [Hz].
        limits: Check the URDF's joint position and velocity limits (``[robot] limits``).

    Raises:
        InvalidTrajectory: No single tool surface, too few joints.
        UnreachablePath: A point out of reach (with its time and the distance left).
        TaskPathError: A jump of the inverse kinematics, the spin undefined (with the time).
        JointLimitOnPath: A joint past its position or velocity limit (time and joint).
        SingularPartition: cond(J1) > :data:`MAX_CONDITION` on the path (with the time).
    """
    spin = spin or SpinProfile()
    cs, dyn, robot = scenario.constraint, scenario.dynamics, scenario.robot
    tool = tool_constraint(cs)
    own = cs.constraints[tool].surface
    if own.kind != path.surface.kind or not np.array_equal(own.prm, path.surface.prm):
        raise InvalidTrajectory(
            f"the path lies on a {path.surface!r}, the tool point on a {own!r}: build the path "
            "on the tool point's surface"
        )
    if not (math.isfinite(rate) and rate > 0.0):
        raise InvalidTrajectory(f"the path's sample rate must be > 0 Hz, got {echo(rate)}")
    T = path.duration
    K = max(2, math.ceil(T * rate) + 1)
    if K > MAX_PATH_SAMPLES:
        raise InvalidTrajectory(f"the path needs {K} samples, more than {MAX_PATH_SAMPLES}")
    times = np.linspace(0.0, T, K)
    p_d = path.sample(times)
    psi = spin.sample(times)
    q_init = np.array(scenario.q0, dtype=float)
    ik = ManifoldIK(cs, tool, q_init, p_d[0], spin=not spin.free)

    def solved(k: int, warm: np.ndarray, ref: np.ndarray, iterations: int) -> IKSolution:
        sol = ik.solve(warm, p_d[k], float(psi[k]), ref, float(times[k]), iterations)
        if not sol.converged:
            where = f"{_at(float(times[k]))}, at {np.round(p_d[k], 4).tolist()} m"
            cause = (
                f"the inverse kinematics stops {sol.distance:.3g} m from the desired point"
                if sol.distance > 1e-6
                else f"the arm is at full stretch or a singularity (residual {sol.residual:.3g})"
            )
            raise UnreachablePath(
                float(times[k]),
                sol.distance,
                f"the path is out of reach at {where}: {cause}; move the path closer to the "
                "robot, shrink it or change [initial]",
            )
        return sol

    first = solved(0, q_init, q_init, 4 * IK_MAX_ITERATIONS)
    q_start = first.q
    Q = np.empty((K, robot.nq))
    Q[0] = q_start
    worst_iter, worst_post, worst_kkt = first.iterations, 0.0, first.posture
    for k in range(1, K):
        sol = solved(k, Q[k - 1], q_start, IK_MAX_ITERATIONS)
        step = float(np.max(np.abs(sol.q - Q[k - 1])))
        if step > MAX_SAMPLE_STEP:
            raise TaskPathError(
                float(times[k]),
                f"the inverse kinematics jumps by {step:.3g} rad between samples at "
                f"{_at(float(times[k]))}: the path passes a singularity of the arm, or the "
                "posture nearest to the start changes branch; move or shorten the path, or "
                "change [initial]",
            )
        Q[k] = sol.q
        worst_iter = max(worst_iter, sol.iterations)
        worst_post = max(worst_post, float(np.max(np.abs(sol.q - q_start))))
        worst_kkt = max(worst_kkt, sol.posture)

    names = _joint_names(scenario)
    if limits:
        _check_position_limits(robot.model, names, times, Q)

    # the partition: the user's, or the best conditioned along the path
    Js = np.array([cs.compute_jacobian(q)[1] for q in Q])
    if dyn.force_coordinates is not None and dyn.partition is not None:
        part = dyn.partition
    else:
        part = _best_partition(Js, names)
        dyn.partition = part
    conds = _conditions(Js, part)
    bad = np.flatnonzero(~(conds <= MAX_CONDITION))
    if bad.size:
        k = int(bad[0])
        raise SingularPartition(
            float(conds[k]),
            part.force_names,
            f"along the path the force coordinates {part.force_names} become singular at "
            f"{_at(float(times[k]))} (cond(J1) = {conds[k]:.3g} > {MAX_CONDITION:g}); change the "
            "path or [partition] force_coordinates",
        )

    motion = WaypointReference(times, Q[:, part.p_idx])
    if limits:
        _check_velocity_limits(robot.model, names, times, Q)
    spline_error = _check_spline(scenario, path, motion, part, times, Q, tool)
    scenario.q0 = q_start.copy()
    summary = {
        "kind": path.kind,
        "duration": T,
        "samples": K,
        "rate": rate,
        "ik_max_iterations": worst_iter,
        "spline_max_error": spline_error,
        "max_cond_J1": float(np.max(conds)),
        "max_posture_distance": worst_post,
        "max_posture_residual": worst_kkt,
        "start_distance_from_initial": float(np.linalg.norm(q_start - q_init)),
        "force_coordinates": part.force_names,
        "spin": "free" if spin.free else "held" if spin.times is None else "profile",
    }
    return TaskPlan(path, spin, times, p_d, Q, q_start.copy(), part, motion, tool, cs, summary)


def _conditions(Js: np.ndarray, part: Partition) -> np.ndarray:
    out = np.empty(Js.shape[0])
    for k, J in enumerate(Js):
        try:
            out[k] = partition_condition(J, np.linalg.inv(J.take(part.f_idx, axis=1)))
        except np.linalg.LinAlgError:
            out[k] = math.inf
    return out


def _units(model: pin.Model) -> list[str]:
    """The unit of each velocity coordinate's position: "m" for prismatic joints, else "rad"."""
    units = ["rad"] * model.nv
    for joint in list(model.joints)[1:]:
        kind = joint.shortname().removeprefix("JointModel")
        for i in range(int(joint.idx_v), int(joint.idx_v) + int(joint.nv)):
            units[i] = "m" if kind.startswith("P") else "rad"
    return units


def check_joint_limits(
    model: pin.Model,
    names: Sequence[str],
    times: np.ndarray,
    Q: np.ndarray,
    Qd: np.ndarray,
    what: str,
    fix_position: str,
    fix_velocity: str,
) -> None:
    """q(t) within the URDF's position limits and |q̇(t)| within its velocity limits, at the
    samples ``times`` (K,) of ``Q``, ``Qd`` (K, nv); refuses the earliest sample past one.

    The rule of :func:`constrained_control.robot.joint_limits` for absent and zero limits.
    ``what`` names the motion in the message (``"the desired trajectory"``), ``fix_*`` end it.

    Raises:
        JointLimitOnPath: The time, the joint, the value and the limit, in one line.
    """
    _check_position_limits(model, names, times, Q, what=what, fix=fix_position)
    _check_velocity_limits(model, names, times, Q, Qd, what=what, fix=fix_velocity)


def _check_position_limits(
    model: pin.Model,
    names: Sequence[str],
    times: np.ndarray,
    Q: np.ndarray,
    what: str = "following the path",
    fix: str = "move the path or change [initial] (the start posture)",
) -> None:
    """q(t) within the URDF's position limits (unlimited joints have huge bounds, a joint
    without a range, lower >= upper, none); refuses the earliest sample past one."""
    from .robot import joint_limits

    lim = joint_limits(model)
    lo, hi = lim.lower, lim.upper
    unit = _units(model)
    tol = 1e-9
    below, above = (Q - lo) < -tol, (Q - hi) > tol
    hits = np.argwhere(below | above)
    if not hits.size:
        return
    k, j = (int(x) for x in hits[np.argmin(hits[:, 0])])
    side, limit = ("lower", lo[j]) if below[k, j] else ("upper", hi[j])
    raise JointLimitOnPath(
        float(times[k]),
        names[j],
        "position",
        float(Q[k, j]),
        float(limit),
        f"{what} takes joint {names[j]!r} to {Q[k, j]:.4g} {unit[j]} at "
        f"{_at(float(times[k]))}, past its {side} position limit {limit:.4g} {unit[j]}; {fix}",
    )


def _check_velocity_limits(
    model: pin.Model,
    names: Sequence[str],
    times: np.ndarray,
    Q: np.ndarray,
    Qd: np.ndarray | None = None,
    what: str = "following the path",
    fix: str = "slow the path (period, times or speed)",
) -> None:
    """|q̇_j(t)| ≤ the URDF's velocity limit: at the samples of ``Qd`` when given, else along
    the clamped spline of q(t) (= T2 ẋ2d)."""
    from .robot import joint_limits

    vmax = joint_limits(model).velocity
    limited = np.isfinite(vmax)
    if not np.any(limited):
        return
    unit = _units(model)
    if Qd is None:
        dense = np.linspace(0.0, float(times[-1]), 2 * times.size - 1)
        qd = CubicSpline(times, Q, axis=0, bc_type="clamped")(dense, 1)
    else:
        dense, qd = np.asarray(times, dtype=float), np.asarray(Qd, dtype=float)
    over = (np.abs(qd) > vmax) & limited
    hits = np.argwhere(over)
    if hits.size:
        k, j = (int(x) for x in hits[np.argmin(hits[:, 0])])
        raise JointLimitOnPath(
            float(dense[k]),
            names[j],
            "velocity",
            float(qd[k, j]),
            float(vmax[j]),
            f"{what} moves joint {names[j]!r} at {abs(qd[k, j]):.3g} {unit[j]}/s at "
            f"{_at(float(dense[k]))}, past its velocity limit {vmax[j]:.3g} {unit[j]}/s; {fix}",
        )


def _check_spline(
    scenario: Scenario,
    path: TaskPath,
    motion: WaypointReference,
    part: Partition,
    times: np.ndarray,
    Q: np.ndarray,
    tool: int,
) -> float:
    """The worst |p(Ω(x2d(t))) − p_d(t)| at the midpoints between samples [m] (refused above
    :data:`SPLINE_TOLERANCE`)."""
    mids = 0.5 * (times[1:] + times[:-1])
    targets = path.sample(mids)
    dyn, cs = scenario.dynamics, scenario.constraint
    worst = 0.0
    for k, t in enumerate(mids):
        q = Q[k].copy()
        q[part.p_idx] = motion.sample(float(t)).x
        rep = dyn.solve_omega(q)
        err = (
            float(np.linalg.norm(cs.compute_points(rep.q)[tool] - targets[k]))
            if rep.converged
            else math.inf
        )
        if not err <= SPLINE_TOLERANCE:
            raise TaskPathError(
                float(t),
                f"x2d(t) misses the path by {err:.3g} m at {_at(float(t))} (more than "
                f"{SPLINE_TOLERANCE:g} m): the path changes too fast for its {PATH_RATE:g} Hz "
                "samples; slow it",
            )
        worst = max(worst, err)
    return worst


# ----------------------------------------------------------------------------- spec
TASK_KINDS = ("circle", "waypoints", "raster")


def path_from_spec(tr: TrajectorySpec, surface: Surface, toward: np.ndarray) -> TaskPath:
    """The world path of a validated ``[trajectory]`` with ``space = "task"``.

    Args:
        tr: The table.
        surface: The tool point's surface.
        toward: The tool point at ``[initial]`` (where a circle starts from).
    """
    if tr.kind == "circle":
        assert tr.center is not None and tr.radius is not None and tr.period is not None
        return circle_path(surface, tr.center, tr.radius, tr.period, tr.laps, toward=toward)
    if tr.kind == "waypoints":
        assert tr.times is not None and tr.points is not None
        return waypoint_path(surface, tr.times, tr.points)
    if tr.kind == "raster":
        assert tr.corner is not None and tr.edges is not None
        assert tr.spacing is not None and tr.speed is not None
        return raster_path(surface, tr.corner, tr.edges, tr.spacing, tr.speed)
    raise InvalidTrajectory(f"unknown task-space kind {tr.kind!r}; use {', '.join(TASK_KINDS)}")


def plan_from_spec(scenario: Scenario) -> TaskPlan:
    """:func:`plan_task` for the scenario's ``[trajectory]`` (``space = "task"``).

    Raises:
        SpecError: Naming the file and ``[trajectory]``, for every problem of the path.
    """
    spec = scenario.spec
    where = str(scenario.path or "<dict>")
    if spec is None or spec.trajectory is None or spec.trajectory.space != "task":
        raise SpecError(where, "[trajectory]", "the scenario has no space = 'task' trajectory")
    tr = spec.trajectory
    try:
        tool = tool_constraint(scenario.constraint)
        surface = scenario.constraint.constraints[tool].surface
        toward = scenario.constraint.compute_points(scenario.q0)[tool]
        path = path_from_spec(tr, surface, toward)
        return plan_task(scenario, path, SpinProfile.from_spec(tr.spin), limits=spec.robot.limits)
    except SpecError:
        raise
    except ConstrainedControlError as exc:
        msg = str(exc)
        if not msg.startswith(where):
            exc.args = (f"{where}: [trajectory]: {msg}",)
        raise
