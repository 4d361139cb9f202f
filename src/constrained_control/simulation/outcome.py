"""What a run's outcome is: one-sided contacts, the URDF's limits, and an honest status.

Plain Python (no compiled code), shared by the closed loop (:mod:`.simulate`), the truth plant
(:mod:`.plant`) and the metrics (:mod:`constrained_control.outputs.metrics`), so that the numbers
a status is decided on are the numbers ``metrics.json`` reports.

**Statuses** (README "Statuses"), in order of precedence — the first that applies is the run's:

=====================  ==========================================================  ==========
status                 meaning                                                     run
=====================  ==========================================================  ==========
``interrupted``        SIGINT/SIGTERM (or Ctrl-C) during the run                   cut short
``diverged``           non-finite state, past ``max_position_error`` or            cut short
                       ``max_torque``, or a singular KKT system
``left_manifold``      Ω(x2) has no solution (the projection failed)               cut short
``singular_partition`` cond(J1) too large for the fixed partition                  cut short
``contact_lost``       a unilateral row's multiplier would pull                    cut short
``joint_limit``        q left the URDF's position limits (by > 1e-9)               complete
``poor_tracking``      over the last 20 %: position or force error above           complete
                       ``[simulation] tolerance``
``ok``                 none of the above                                           complete
=====================  ==========================================================  ==========

Exactly one of the "cut short" statuses can apply (the one that stopped the run). Drive
saturation (commanded |τ| above an effort limit, the plant applying the limit) and joint
velocities above their limits are **warnings** of any run (``metrics.json`` ``warnings``), not
statuses: the plant models saturation, so a run that saturates and still tracks did track.

**Unilateral contact: the side rule.** A row h of a one-row surface (plane, sphere, cylinder,
a registered one-row kind) is unilateral unless its ``[[constraint]]`` says ``bilateral =
true``. Its multiplier λ is the force the surface exerts on the robot along ∇h (conventions §2),
so the surface *pushes* the tool toward the side it is on. The side the tool starts on, s = ±1:

1. the sign of h at the start configuration *as given* (``[initial]``, before it is projected
   onto the surface), when |h| there exceeds :data:`SIDE_TOLERANCE` (a task-space path starts
   at its inverse-kinematics solution, on the surface: step 2);
2. otherwise (the start is on the surface) the sign of the row's desired force λd;
3. otherwise (λd = 0 too) +1: the side ∇h points to — along a plane's normal, outside a sphere
   or a cylinder.

The surface pushes when s λ ≥ 0; the contact is lost at the first *actual* state of the plant
(the start of each RK4 step under the new command, and the end of each step) where
s λ < −:data:`CONTACT_TOLERANCE`. A desired force that pulls (s λd < 0) is refused before the
run (:func:`contact_sides`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from ..errors import InvalidConstraint, PullingContact

if TYPE_CHECKING:
    from ..constraint import ConstraintSet

#: |λ| [N] a unilateral row may pull by before the contact counts as lost: round-off of the
#: KKT solve at λ ≈ 0 (about 1e-13 N on the shipped robots), not a modelling allowance.
CONTACT_TOLERANCE = 1e-6
#: |h| [m] below which the start configuration counts as on the surface (side rule step 2).
SIDE_TOLERANCE = 1e-6
#: How far q may pass a position limit [rad or m] before the run is ``joint_limit``
#: (round-off: the reference check allows the same).
LIMIT_TOLERANCE = 1e-9
#: The last fraction of a run's ticks over which ``*_final`` metrics and the tolerance apply.
FINAL_FRACTION = 0.2
#: Default ``[simulation] tolerance`` of an ``ok`` run, over the last 20 %: position
#: ‖x2 − x2d‖ [rad or m] and force ‖λ − λd‖ [N].
DEFAULT_POSITION_TOLERANCE = 0.05
DEFAULT_FORCE_TOLERANCE = 2.0

#: Statuses in order of precedence, with what each means (the table above).
STATUSES: tuple[tuple[str, str], ...] = (
    ("interrupted", "a signal ended the run"),
    ("diverged", "non-finite state, past max_position_error or max_torque, or singular KKT"),
    ("left_manifold", "the projection onto the constraint failed"),
    ("singular_partition", "the fixed partition became singular"),
    ("contact_lost", "a unilateral contact would have had to pull"),
    ("joint_limit", "q left the URDF's position limits"),
    ("poor_tracking", "position or force error above [simulation] tolerance (last 20 %)"),
    ("ok", "reached its duration within the limits and the tolerance"),
)
#: Statuses of runs that reached their duration (their metrics cover the whole run).
COMPLETED = frozenset({"ok", "joint_limit", "poor_tracking"})

#: Log entries that are constants of the run, not one row per tick: the plant's joint
#: limits (nv,) each, inf where there is none (present when ``[robot] limits`` is on) ...
LIMIT_KEYS = ("limit_lower", "limit_upper", "limit_velocity", "limit_effort")
#: ... and, for a ``contact_lost`` run, (3,): [time s, row, λ N].
CONTACT_KEY = "contact_lost"


class ContactEvent(NamedTuple):
    """The moment a unilateral contact was lost.

    Attributes:
        time: When [s] (an actual state: the start or the end of an RK4 step).
        row: The constraint row.
        lam: Its multiplier then [N] (pulling: s λ < −CONTACT_TOLERANCE).
        side: The row's side s (+1 or −1).
    """

    time: float
    row: int
    lam: float
    side: float


class RunOutcome(NamedTuple):
    """A run's status, the reason and the warnings (:func:`assess`)."""

    status: str
    reason: str
    warnings: list[str]


# ----------------------------------------------------------------------------- contact
def _side_words(kind: str, side: float) -> str:
    if kind == "plane":
        return "on the side its normal points to" if side > 0 else "on the side opposite its normal"
    if kind in ("sphere", "cylinder", "ellipsoid"):
        return "outside it" if side > 0 else "inside it"
    return "on its h > 0 side (where the gradient points)" if side > 0 else "on its h < 0 side"


def unilateral_rows(cs: ConstraintSet, bilateral: Sequence[bool | None] | None = None) -> list[int]:
    """The unilateral rows of ``cs``: the distance row (the first) of each constraint whose
    surface has one row, unless its ``bilateral`` entry is True (None: the default)."""
    flags = list(bilateral) if bilateral is not None else [None] * cs.k
    if len(flags) != cs.k:
        raise InvalidConstraint(f"bilateral needs {cs.k} entries (one per constraint)")
    rows: list[int] = []
    for con, rows_of, flag in zip(cs.constraints, cs.row_slices, flags, strict=True):
        one_row = con.surface.rows == 1
        if flag is False and not one_row:
            raise InvalidConstraint(
                f"{con.label}: a {con.surface.kind} surface has {con.surface.rows} rows, which "
                "hold both ways; only one-row surfaces can be unilateral"
            )
        if one_row and flag is not True:
            rows.append(int(rows_of.start))
    return rows


def contact_sides(
    cs: ConstraintSet,
    q_start: np.ndarray,
    lam_d: np.ndarray,
    bilateral: Sequence[bool | None] | None = None,
) -> np.ndarray:
    """The side s of every row (+1, −1; 0 for a bilateral row), by the rule of the module.

    Args:
        cs: The constraint (the plant's or the nominal one: the same surfaces).
        q_start: The start configuration as given, before projection (nq,).
        lam_d: The rows' desired forces after any ramp (m,) [N].
        bilateral: Per constraint: True (both ways), False (unilateral) or None (default).

    Returns:
        (m,) float: the sides.

    Raises:
        PullingContact: A desired force that pulls on a unilateral row (s λd < 0), naming
            the row, the side and the fix.
        InvalidConstraint: ``bilateral = False`` on a surface of several rows, or ``lam_d`` of
            the wrong size.
    """
    lam_d = np.asarray(lam_d, dtype=float).reshape(-1)
    if lam_d.shape != (cs.m,):
        raise InvalidConstraint(f"lam_d needs {cs.m} values (one per row), got {lam_d.size}")
    sides = np.zeros(cs.m)
    rows = unilateral_rows(cs, bilateral)
    if not rows:
        return sides
    h = cs.compute_phi(np.asarray(q_start, dtype=float))
    labels = cs.row_labels
    owner = {sl.start: c for c, sl in enumerate(cs.row_slices)}
    for r in rows:
        if abs(h[r]) > SIDE_TOLERANCE:
            s, why = math.copysign(1.0, float(h[r])), f"h = {h[r]:.3g} m at the start"
        elif lam_d[r] != 0.0:
            s, why = (
                math.copysign(1.0, float(lam_d[r])),
                "the start is on it: the desired force's side",
            )
        else:
            s, why = 1.0, "the start is on it and no force is desired"
        if s * lam_d[r] < 0.0:
            kind = cs.constraints[owner[r]].surface.kind
            raise PullingContact(
                r,
                owner[r],
                s,
                float(lam_d[r]),
                f"{labels[r]}: the tool starts {_side_words(kind, s)} ({why}), where the "
                f"surface can only push with lambda {'>=' if s > 0 else '<='} 0, but the desired "
                f"force {lam_d[r]:g} N would pull; start on the other side, give a force of the "
                "other sign, or set bilateral = true",
            )
        sides[r] = s
    return sides


def contact_reason(
    event: ContactEvent,
    label: str,
    lam_d: float | None = None,
    ramp_time: float = 0.0,
    feedforward: str | None = None,
) -> str:
    """The one-line reason of a ``contact_lost`` run.

    Args:
        event: The loss.
        label: The row's label.
        lam_d: The row's desired force at the event [N], when known.
        ramp_time: The desired force's ramp [s] (``force_ramp``): a loss during the ramp is
            named as such, since a ramp from 0 N leaves a one-sided contact no preload against
            the model's error at the first commands.
        feedforward: The controller's ``force_feedforward``: with the paper's ``"desired"``
            a motion transient moves λ in the nominal model too, and ``"commanded"`` is named
            as a remedy.
    """
    if ramp_time > 0.0 and event.time < ramp_time and lam_d is not None:
        fix = (
            f"the desired force was still ramping up from 0 N (lambda_d = {lam_d:.3g} N, "
            f"force_ramp = {ramp_time:g} s), so the contact had no preload against the model's "
            "error: drop force_ramp (press with the full force from the first command), or set "
            "bilateral = true for a slot or a rail"
        )
    else:
        fix = "raise the desired force, or set bilateral = true for a slot or a rail"
    if feedforward == "desired":
        fix += (
            '; [controller] force_feedforward = "commanded" keeps the motion law\'s '
            "transients out of lambda (the paper's (20) feeds forward the desired motion)"
        )
    return (
        f"t = {event.time:.3f} s: contact lost on row {event.row} ({label}): lambda = "
        f"{event.lam:.3g} N would pull (the surface only pushes, s lambda >= 0 with s = "
        f"{event.side:+.0f}); {fix}"
    )


# ----------------------------------------------------------------------------- metrics
def final_slice(n: int) -> slice:
    """The ticks of the last :data:`FINAL_FRACTION` of a run of ``n`` ticks."""
    return slice(max(0, math.floor(n * (1.0 - FINAL_FRACTION))), n)


def tracking_errors(
    log: dict[str, np.ndarray], force_rows: np.ndarray | None = None
) -> tuple[float, float]:
    """(position_error_final [rad or m], force_error_final [N]): the largest ‖x2 − x2d‖ and
    ‖λ − λd‖ over the last 20 % of the ticks (NaN for an empty log).

    Args:
        log: The run's log.
        force_rows: (m,) bool, the rows whose λ is a force [N] (``ConstraintSet.row_units``
            == "N"); the others (a tool axis's, an orientation's: moments [N m]) are not part
            of the force error. None: every row.
    """
    n = int(np.asarray(log["t"]).size)
    if n == 0:
        return math.nan, math.nan
    fin = final_slice(n)
    with np.errstate(all="ignore"):
        pos = np.linalg.norm(np.asarray(log["x2"])[fin] - np.asarray(log["x2d"])[fin], axis=1)
        err = np.asarray(log["lam"])[fin] - np.asarray(log["lam_d"])[fin]
        if force_rows is not None:
            err = err[:, np.asarray(force_rows, dtype=bool).reshape(-1)]
        force = np.linalg.norm(err, axis=1)
        return float(pos.max()), float(force.max()) if force.size else math.nan


def _period(log: dict[str, np.ndarray]) -> float:
    t = np.asarray(log["t"])
    return float(t[1] - t[0]) if t.size > 1 else 0.0


def saturation_times(log: dict[str, np.ndarray]) -> tuple[np.ndarray, float] | None:
    """Seconds each joint's drive saturated (commanded |τ| > its effort limit, held for a
    control period) and seconds any did; None without ``limit_effort`` in the log."""
    if "limit_effort" not in log:
        return None
    tau = np.asarray(log["tau"], dtype=float)
    with np.errstate(invalid="ignore"):
        over = np.abs(tau) > np.asarray(log["limit_effort"], dtype=float)
    dt = _period(log)
    return over.sum(axis=0) * dt, float(np.any(over, axis=1).sum() * dt)


class LimitViolation(NamedTuple):
    """The worst excursion past a position limit: ``amount`` [rad or m] (0 when none), and
    its joint index, tick, the side ("lower"/"upper"), the limit, and the first tick past it."""

    amount: float
    joint: int
    tick: int
    side: str
    limit: float
    first_tick: int


def limit_violation(log: dict[str, np.ndarray]) -> LimitViolation | None:
    """How far q passed the position limits (None without them in the log)."""
    if "limit_lower" not in log or "limit_upper" not in log:
        return None
    q = np.asarray(log["q"], dtype=float)
    if q.shape[0] == 0:
        return LimitViolation(0.0, -1, -1, "", math.nan, -1)
    lo, hi = np.asarray(log["limit_lower"], float), np.asarray(log["limit_upper"], float)
    with np.errstate(invalid="ignore"):
        below, above = lo - q, q - hi
    excess = np.nan_to_num(np.maximum(below, above), nan=0.0, neginf=0.0)
    k, j = np.unravel_index(int(np.argmax(excess)), excess.shape)
    amount = max(0.0, float(excess[k, j]))
    if amount <= 0.0:
        return LimitViolation(0.0, -1, -1, "", math.nan, -1)
    side = "lower" if below[k, j] >= above[k, j] else "upper"
    past = np.flatnonzero(np.any(excess > LIMIT_TOLERANCE, axis=1))
    first = int(past[0]) if past.size else int(k)
    return LimitViolation(
        amount, int(j), int(k), side, float(lo[j] if side == "lower" else hi[j]), first
    )


def _velocity_warning(log: dict[str, np.ndarray], names: Sequence[str]) -> str | None:
    if "limit_velocity" not in log:
        return None
    v = np.abs(np.asarray(log["v"], dtype=float))
    vmax = np.asarray(log["limit_velocity"], dtype=float)
    with np.errstate(invalid="ignore"):
        ratio = np.nan_to_num(v / vmax, nan=0.0)
    if ratio.size == 0 or not np.any(ratio > 1.0):
        return None
    k, j = (int(x) for x in np.unravel_index(int(np.argmax(ratio)), ratio.shape))
    t = float(np.asarray(log["t"])[k])
    return (
        f"joint {names[j]!r} moved at {v[k, j]:.3g} (rad or m)/s at t = {t:.3f} s, past its "
        f"velocity limit {vmax[j]:.3g}"
    )


def _saturation_warning(log: dict[str, np.ndarray], names: Sequence[str]) -> str | None:
    sat = saturation_times(log)
    if sat is None or sat[1] <= 0.0:
        return None
    per, total = sat
    eff = np.asarray(log["limit_effort"], dtype=float)
    which = ", ".join(
        f"{names[j]} {per[j]:.3g} s (limit {eff[j]:.3g})" for j in map(int, np.flatnonzero(per > 0))
    )
    return (
        f"the drives saturated for {total:.3g} s (the commanded torque above the URDF's effort "
        f"limit; the plant applied the limit): {which}"
    )


def assess(
    log: dict[str, np.ndarray],
    status: str,
    reason: str,
    *,
    position_tolerance: float,
    force_tolerance: float,
    joint_names: Sequence[str],
    force_rows: np.ndarray | None = None,
) -> RunOutcome:
    """The run's status by the precedence of the module's table, its reason and warnings.

    A run that was cut short keeps its status and reason; one that reached its duration
    (``status == "ok"``) becomes ``joint_limit`` or ``poor_tracking`` when they apply. The
    force tolerance judges the rows ``force_rows`` (:func:`tracking_errors`; None: all).
    """
    names = list(joint_names)
    warnings = [w for w in (_saturation_warning(log, names), _velocity_warning(log, names)) if w]
    if status != "ok":
        return RunOutcome(status, reason, warnings)
    problems: list[tuple[str, str]] = []
    viol = limit_violation(log)
    if viol is not None and viol.amount > LIMIT_TOLERANCE:
        t = np.asarray(log["t"])
        problems.append(
            (
                "joint_limit",
                f"t = {t[viol.first_tick]:.3f} s: joint {names[viol.joint]!r} left its position "
                f"limits (by up to {viol.amount:.3g} past its {viol.side} limit "
                f"{viol.limit:.4g}, at t = {t[viol.tick]:.3f} s); the truth plant has no end "
                "stops: move the reference away from the limit or track it more closely",
            )
        )
    pos, force = tracking_errors(log, force_rows)
    bad = []
    if not pos <= position_tolerance:
        bad.append(f"position error {pos:.3g} > {position_tolerance:g} (rad or m)")
    if not (force <= force_tolerance or (force_rows is not None and not np.any(force_rows))):
        bad.append(f"force error {force:.3g} N > {force_tolerance:g} N")
    if bad:
        sat = saturation_times(log)
        why = f"; the drives saturated for {sat[1]:.3g} s" if sat is not None and sat[1] else ""
        problems.append(
            (
                "poor_tracking",
                f"over the last 20 %: {' and '.join(bad)} ([simulation] tolerance){why}",
            )
        )
    if not problems:
        return RunOutcome("ok", "", warnings)
    return RunOutcome(problems[0][0], "; ".join(p for _, p in problems), warnings)


def limit_log(limits: Any) -> dict[str, np.ndarray]:
    """The log's :data:`LIMIT_KEYS` entries of a :class:`~constrained_control.robot.JointLimits`."""
    return {
        "limit_lower": np.asarray(limits.lower, dtype=float).copy(),
        "limit_upper": np.asarray(limits.upper, dtype=float).copy(),
        "limit_velocity": np.asarray(limits.velocity, dtype=float).copy(),
        "limit_effort": np.asarray(limits.effort, dtype=float).copy(),
    }


__all__ = [
    "COMPLETED",
    "CONTACT_KEY",
    "CONTACT_TOLERANCE",
    "DEFAULT_FORCE_TOLERANCE",
    "DEFAULT_POSITION_TOLERANCE",
    "FINAL_FRACTION",
    "LIMIT_KEYS",
    "LIMIT_TOLERANCE",
    "SIDE_TOLERANCE",
    "STATUSES",
    "ContactEvent",
    "LimitViolation",
    "RunOutcome",
    "assess",
    "contact_reason",
    "contact_sides",
    "final_slice",
    "limit_log",
    "limit_violation",
    "saturation_times",
    "tracking_errors",
    "unilateral_rows",
]
