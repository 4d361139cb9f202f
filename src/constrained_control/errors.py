"""Exception hierarchy of constrained-control.

Every error the toolkit raises on bad input derives from :class:`ConstrainedControlError`.
Each subclass carries the data that explains it (the valid names, the condition number,
the residual ...) as attributes, and its message is one line that names the problem and
says how to fix it. The CLI prints that line and exits with code 2.

Input is untrusted, so a message never echoes more than about :data:`ECHO_LIMIT` characters
of it: every value, name or path taken from a spec, a URDF or an argument goes through
:func:`echo` (a bounded ``repr``), :func:`echo_path` or :func:`echo_names`, and text from a
library's exception through :func:`clip`.
"""

from __future__ import annotations

import errno
import reprlib
from collections.abc import Iterable, Sequence
from enum import IntEnum
from os import PathLike, fspath

#: Characters of one input value (a name, a spec value, a path) an error message echoes.
ECHO_LIMIT = 200

#: Characters of a list of names (valid frames, joints ...) an error message echoes.
LIST_LIMIT = 1000

_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxlist = _REPR.maxtuple = _REPR.maxset = _REPR.maxdict = 8
_REPR.maxstring = _REPR.maxother = ECHO_LIMIT


def echo(value: object, limit: int = ECHO_LIMIT) -> str:
    """``repr(value)`` for an error message: one line, at most about ``limit`` characters.

    A longer string is cut and its length given (``'aaaa…' (10485760 characters)``); other
    values are abbreviated by :mod:`reprlib` (nested and long containers elided).
    """
    if isinstance(value, str):
        shown = repr(value[: limit + 1])
        if len(shown) <= limit + 2 and len(value) <= limit:
            return shown
        keep = min(len(value), limit)
        while len(shown := repr(value[:keep])) > limit + 2:  # escapes widen the repr
            keep = keep * 3 // 4
        return f"{shown}… ({len(value)} characters)"
    try:
        text = _REPR.repr(value)
    except Exception:  # a hostile __repr__: say what it is, not what it claims
        text = f"<{type(value).__name__}>"
    return clip(text, limit)


def echo_path(path: object, limit: int = ECHO_LIMIT) -> str:
    """A path for an error message: one line, at most about ``limit`` characters.

    A longer path keeps its start and its end (the file name), with its length:
    ``/tmp/aaa…aaa/robot.urdf (4000 characters)``. Unprintable characters are escaped.
    """
    if path is None:
        return "<none>"
    if not isinstance(path, str | PathLike):
        return echo(path, limit)
    text = str(fspath(path))
    if len(text) <= limit:
        return _printable(text)
    half = max(limit // 2, 1)
    return f"{_printable(text[:half])}…{_printable(text[-half:])} ({len(text)} characters)"


def _printable(text: str) -> str:
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def echo_names(names: Iterable[object], limit: int = LIST_LIMIT) -> str:
    """A comma-separated list of names for an error message, at most about ``limit``
    characters (each name bounded by :func:`echo`'s limit), then ``… (+N more)``."""
    items = [str(n) if isinstance(n, str) else echo(n) for n in names]
    out: list[str] = []
    used = 0
    for i, item in enumerate(items):
        if len(item) > ECHO_LIMIT:
            item = item[:ECHO_LIMIT] + "…"
        if out and used + len(item) > limit:
            return ", ".join(out) + f", … (+{len(items) - i} more)"
        out.append(item)
        used += len(item) + 2
    return ", ".join(out)


def clip(text: str, limit: int = 2 * ECHO_LIMIT) -> str:
    """Free text (a library's exception message) on one line, at most ``limit`` characters."""
    one = " ".join(str(text)[: 4 * limit].split())
    return one if len(one) <= limit else one[:limit] + "…"


def os_problem(exc: OSError, path: str) -> str:
    """What an OSError on ``path`` means, in a few words (no echo of the path itself)."""
    if exc.errno == errno.ENAMETOOLONG:
        longest = max((len(part) for part in str(path).split("/")), default=0)
        return (
            f"the path is too long for the operating system ({len(path)} characters, the "
            f"longest name in it {longest}; usually at most 4096 and 255); shorten it"
        )
    reason = exc.strerror or type(exc).__name__
    return f"cannot read it ({reason}); check the path and its permissions"


def suggest(name: object, valid: Sequence[str], n: int = 1) -> list[str]:
    """Close matches of ``name`` among ``valid`` (none for a non-str or an overlong name)."""
    import difflib

    if not isinstance(name, str) or len(name) > ECHO_LIMIT:
        return []
    return difflib.get_close_matches(name, [v for v in valid if isinstance(v, str)], n=n)


class KernelStatus(IntEnum):
    """What a compiled kernel of the closed loop returns: one meaning per code, everywhere.

    The index of a failing constraint, or the value that made a kernel stop, is left in the
    kernel's work arrays (see the kernel's docstring); :func:`raise_for_status` turns a
    status into the exception the readable API raises.
    """

    OK = 0  #: done
    NON_FINITE = 1  #: q, v or an intermediate is NaN or infinite
    SINGULAR_PARTITION = 2  #: cond(J1) beyond the singular bound (or J1 exactly singular)
    INVALID_RHO = 3  #: the robust term's bound ρ is negative, NaN or infinite
    SINGULAR_POINT = 4  #: a constrained point where its surface's rows have no gradient
    NEWTON_NEEDED = 5  #: Ω(x2d) is not converged at the predicted point: iterate, then retry
    NOT_CONVERGED = 6  #: an iteration (Newton) did not converge


class ConstrainedControlError(Exception):
    """Root of every error raised by constrained-control on bad input or a failed run."""


class SpecError(ConstrainedControlError):
    """A scenario spec (TOML) is missing, malformed or invalid.

    Attributes:
        path: The spec file (or ``"<dict>"`` when built from a mapping).
        location: Where in the spec, e.g. ``"[[constraint]] #2, key 'radius'"``.
    """

    def __init__(self, path: str, location: str, problem: str) -> None:
        self.path = path
        self.location = location
        self.problem = problem
        shown = echo_path(path)
        where = f"{shown}: {location}: " if location else f"{shown}: "
        super().__init__(where + problem)


class RobotLoadError(ConstrainedControlError):
    """A URDF could not be read or turned into a Pinocchio model.

    Attributes:
        path: The URDF file.
    """

    def __init__(self, path: str, problem: str) -> None:
        self.path = path
        self.problem = problem
        super().__init__(f"URDF {echo_path(path)}: {problem}")


class ModelTooLarge(RobotLoadError):
    """A URDF exceeds a size bound checked before it reaches Pinocchio.

    Attributes:
        path: The URDF file (or ``"<urdf text>"``).
        quantity: What is too large: ``"bytes"``, ``"links"``, ``"joints"``, ``"depth"``
            (the longest chain of joints), ``"nesting"`` (XML elements inside elements) or
            ``"name"`` (characters of one robot, link or joint name).
        value: Its value in this URDF.
        limit: The bound.
    """

    def __init__(self, path: str, quantity: str, value: int, limit: int, problem: str) -> None:
        self.quantity = quantity
        self.value = value
        self.limit = limit
        super().__init__(path, problem)


class UnsafeMeshPath(RobotLoadError):
    """A mesh or texture resolves outside the folders a robot may read files from.

    The allowed roots are the URDF's folder, the ``package_dirs`` and the
    example-robot-data tree (README "Errors"); the viewer would embed the file's bytes in
    ``replay.html`` or send them to its clients.

    Attributes:
        path: The URDF.
        reference: The reference as written (the URDF's ``filename`` or a mesh file's
            texture reference).
        resolved: The file it resolves to (symbolic links followed), or None.
        referrer: The file holding the reference (the URDF or a mesh file).
        roots: The allowed roots.
    """

    def __init__(
        self,
        path: str,
        reference: str,
        resolved: str | None,
        referrer: str,
        roots: Sequence[str],
        problem: str,
    ) -> None:
        self.reference = reference
        self.resolved = resolved
        self.referrer = referrer
        self.roots = list(roots)
        super().__init__(path, problem)


class InvalidArgument(ConstrainedControlError):
    """A Python API function got an argument of the wrong type, shape or value.

    Attributes:
        argument: The parameter's name (``"gravity"``, ``"urdf"`` ...).
        expected: What it must be.
        got: The value given (the object itself).
    """

    def __init__(self, argument: str, expected: str, got: object) -> None:
        self.argument = argument
        self.expected = expected
        self.got = got
        kind = type(got).__name__
        super().__init__(f"argument {argument!r} must be {expected}; got {kind} {echo(got)}")


class UnknownExampleRobot(ConstrainedControlError):
    """The named example-robot-data robot does not exist.

    Attributes:
        name: The name asked for.
        available: The names that exist.
    """

    def __init__(self, name: str, available: Sequence[str]) -> None:
        self.name = name
        self.available = list(available)
        close = suggest(name, self.available, n=3)
        hint = f" (did you mean {', '.join(map(repr, close))}?)" if close else ""
        super().__init__(
            f"unknown example robot {echo(name)}{hint}; choose one of: {', '.join(self.available)}"
        )


class UnsupportedModel(ConstrainedControlError):
    """The model has joints the reduction cannot handle (nq != nv).

    Attributes:
        joints: Names of the offending joints.
    """

    def __init__(self, joints: Sequence[str], problem: str) -> None:
        self.joints = list(joints)
        super().__init__(problem)


class _UnknownName(ConstrainedControlError):
    kind = "name"

    def __init__(self, name: str, valid: Sequence[str]) -> None:
        self.name = name
        self.valid = list(valid)
        close = suggest(name, self.valid, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        super().__init__(
            f"unknown {self.kind} {echo(name)}{hint}; valid {self.kind}s: {echo_names(self.valid)}"
        )


class FrameNotFound(_UnknownName):
    """A constraint names a frame the model does not have.

    Attributes:
        name: The frame asked for.
        valid: The model's frame names.
    """

    kind = "frame"


class JointNotFound(_UnknownName):
    """A locked joint or force coordinate names a joint the model does not have.

    Attributes:
        name: The joint asked for.
        valid: The joint names that could be meant.
    """

    kind = "joint"


class InvalidConstraint(ConstrainedControlError):
    """A constraint's geometry is invalid (zero normal, negative radius, NaN ...)."""


class PullingContact(InvalidConstraint):
    """The desired force of a unilateral contact row pulls (the surface can only push).

    Attributes:
        row: The constraint row.
        constraint: The index of its ``[[constraint]]`` (from 0).
        side: The side the tool starts on (+1, −1).
        lam_d: The desired force [N].
    """

    def __init__(self, row: int, constraint: int, side: float, lam_d: float, problem: str) -> None:
        self.row = int(row)
        self.constraint = int(constraint)
        self.side = float(side)
        self.lam_d = float(lam_d)
        super().__init__(problem)


class InfeasibleConstraint(ConstrainedControlError):
    """No configuration satisfying Φ(q) = 0 could be found from the given start.

    Attributes:
        residual: ‖Φ‖ [m] where the Newton iteration stopped.
        iterations: Iterations spent.
    """

    def __init__(self, residual: float, iterations: int, problem: str) -> None:
        self.residual = residual
        self.iterations = iterations
        super().__init__(problem)


class RankDeficientConstraint(ConstrainedControlError):
    """The constraint Jacobian J (m × nv) does not have full row rank m.

    Attributes:
        rank: Numerical rank of J.
        rows: Number of constraint rows m.
        singular_values: Singular values of J.
    """

    def __init__(
        self, rank: int, rows: int, singular_values: Sequence[float], problem: str
    ) -> None:
        self.rank = rank
        self.rows = rows
        self.singular_values = list(singular_values)
        super().__init__(problem)


class SingularPartition(ConstrainedControlError):
    """The force-coordinate block J1 (m × m) is singular or ill-conditioned.

    Attributes:
        condition_number: cond(J1) (inf when exactly singular).
        force_coordinates: Joint names of the force coordinates q1.
    """

    def __init__(
        self, condition_number: float, force_coordinates: Sequence[str], problem: str
    ) -> None:
        self.condition_number = condition_number
        self.force_coordinates = list(force_coordinates)
        super().__init__(problem)


class StateError(ConstrainedControlError):
    """A state (q, v, τ) has the wrong shape or is not finite."""


class InvalidPartition(ConstrainedControlError):
    """The user's force coordinates are not m distinct joints of the model.

    Attributes:
        force_coordinates: The names given.
        rows: Number of constraint rows m they must match.
    """

    def __init__(self, force_coordinates: Sequence[str], rows: int, problem: str) -> None:
        self.force_coordinates = list(force_coordinates)
        self.rows = rows
        super().__init__(problem)


class TooManyConstraints(ConstrainedControlError):
    """The constraint rows leave no motion: m ≥ nv.

    Attributes:
        rows: Number of constraint rows m.
        nv: Number of joints.
    """

    def __init__(self, rows: int, nv: int) -> None:
        self.rows = rows
        self.nv = nv
        super().__init__(
            f"{rows} constraint rows on a robot with {nv} joints leave no motion on the "
            f"manifold (need m < nv); remove constraints or unlock joints"
        )


class InvalidGains(ConstrainedControlError):
    """Controller gains or weights that admit no valid controller.

    The message is one line: the failed condition, the numbers that show it, and the fix.

    Attributes:
        condition: Short name of the failed condition, a key of :data:`CONDITIONS`
            (e.g. ``"Q11_not_proportional_to_Rinv"``, ``"K_not_spd"``, ``"Q_not_pd"``,
            ``"R_not_pd"``, ``"K_not_symmetric"``, ``"Gamma_unstable"``).
        problem: The message without the ``condition`` prefix.
    """

    def __init__(self, condition: str, problem: str) -> None:
        self.condition = condition
        self.problem = problem
        super().__init__(f"invalid gains [{condition}]: {problem}")


class SingularMassMatrix(ConstrainedControlError):
    """The nominal model's joint-space inertia M(q) is singular at every configuration tried.

    Some joints then move no mass (massless links, or a mass on the joint's axis), so
    M(q) q̈ = τ has no unique solution and the reduced dynamics cannot be formed.

    Attributes:
        path: The URDF.
        joints: The joints spanning M's null space.
        links: The massless links those joints carry.
        eigenvalue: λmin(M) / λmax(M) at the last configuration tried.
    """

    def __init__(
        self,
        path: str,
        joints: Sequence[str],
        links: Sequence[str],
        eigenvalue: float,
        problem: str,
    ) -> None:
        self.path = path
        self.joints = list(joints)
        self.links = list(links)
        self.eigenvalue = eigenvalue
        super().__init__(f"URDF {echo_path(path)}: {problem}")


class InconsistentInertia(ConstrainedControlError):
    """A link's inertial parameters are not those of a physical rigid body.

    Attributes:
        link: The link (``"link2"``, ``"payload"`` ...).
        problem: What is wrong and how to fix it.
    """

    def __init__(self, link: str, problem: str) -> None:
        self.link = link
        self.problem = problem
        super().__init__(f"link {echo(link)}: {problem}")


class InvalidUncertainty(ConstrainedControlError):
    """An :class:`Uncertainty` box is empty or would produce unphysical plants.

    Attributes:
        field: The offending field (``"mass_scale"`` ...).
        problem: What is wrong and how to fix it.
    """

    def __init__(self, field: str, problem: str) -> None:
        self.field = field
        self.problem = problem
        super().__init__(f"Uncertainty.{field}: {problem}")


class InvalidSimulation(ConstrainedControlError):
    """Simulation settings are invalid."""


class InvalidDisturbance(ConstrainedControlError):
    """A disturbance or noise specification is malformed."""


class InvalidTrajectory(ConstrainedControlError):
    """A reference trajectory or force profile is malformed."""


class TaskPathError(InvalidTrajectory):
    """A task-space path (:mod:`constrained_control.task`) cannot be followed; says when.

    Attributes:
        time: The path time of the problem [s].
    """

    def __init__(self, time: float, problem: str) -> None:
        self.time = float(time)
        super().__init__(problem)


class UnreachablePath(TaskPathError):
    """A path point is off the surface, does not project onto it, or is out of the arm's reach.

    Attributes:
        time: The path time of the point [s].
        distance: How far it is [m]: from the surface (off the surface) or from the tool point
            the inverse kinematics reached (out of reach); NaN when it has no meaning.
    """

    def __init__(self, time: float, distance: float, problem: str) -> None:
        self.distance = float(distance)
        super().__init__(time, problem)


class JointLimitOnPath(TaskPathError):
    """Following a task-space path takes a joint past its URDF position or velocity limit.

    Attributes:
        time: When [s].
        joint: The joint's name.
        quantity: ``"position"`` [rad or m] or ``"velocity"`` [rad/s or m/s].
        value: The joint's value then.
        limit: The limit it passes.
    """

    def __init__(
        self, time: float, joint: str, quantity: str, value: float, limit: float, problem: str
    ) -> None:
        self.joint = joint
        self.quantity = quantity
        self.value = float(value)
        self.limit = float(limit)
        super().__init__(time, problem)


class ViewerError(ConstrainedControlError):
    """The meshcat server could not be started or reached."""


class RunFailed(ConstrainedControlError):
    """A simulation stopped early (diverged, left the manifold ...); its results are written."""


def _clip(text: str, limit: int = 200) -> str:
    """``text`` shortened to about ``limit`` characters: its start and end around ``...``."""
    if len(text) <= limit:
        return text
    tail = max(limit // 4, 1)
    head = max(limit - tail - 30, 1)
    return f"{text[:head]}...{text[-tail:]} ({len(text)} characters)"


def bounded_repr(value: object, limit: int = 200) -> str:
    """``repr(value)``, shortened to about ``limit`` characters for an error message.

    A longer repr keeps its start and its end (a path's file name is at its end) around
    ``...`` and says how long it was, so an echoed input can never flood a terminal.
    """
    return _clip(repr(value), limit)


class RunSizeError(InvalidSimulation):
    """A run too short to report, or whose work or log would exceed the bounds.

    Raised before the run starts (:func:`~constrained_control.outputs.check_run_budget`).

    Attributes:
        quantity: What is too large (``"ticks"``, ``"rk_stages"``, ``"log_bytes"``).
        value: Its value for this run.
        limit: The bound.
    """

    def __init__(self, quantity: str, value: float, limit: float, problem: str) -> None:
        self.quantity = quantity
        self.value = value
        self.limit = limit
        super().__init__(problem)


class OutputError(ConstrainedControlError):
    """An output folder that cannot take a run, or a run's files that could not be written.

    Attributes:
        path: The folder.
        problem: What is wrong and how to fix it.
        metrics: The run's metrics when the run was computed but its files could not be
            written (so the numbers are not lost), else None.
    """

    def __init__(self, path: str, problem: str, metrics: dict[str, object] | None = None) -> None:
        self.path = path
        self.problem = problem
        self.metrics = metrics
        super().__init__(f"{_clip(str(path))}: {problem}")


class OutputLocked(OutputError):
    """Another process holds the output folder's lock (a run is writing into it).

    Attributes:
        pid: The process id recorded by the lock's holder (None when unknown).
    """

    def __init__(self, path: str, pid: int | None, problem: str) -> None:
        self.pid = pid
        super().__init__(path, problem)


class DamagedRun(ConstrainedControlError):
    """A run folder that is not a complete, intact run (:func:`~.outputs.load_run`).

    Attributes:
        path: The folder.
        problem: What is missing or corrupt.
        name: The file concerned (``"metrics.json"``, ``"log.npz"`` ...), or None.
    """

    def __init__(self, path: str, problem: str, name: str | None = None) -> None:
        self.path = path
        self.problem = problem
        self.name = name
        super().__init__(f"{_clip(str(path))}: {problem}")


class SweepError(ConstrainedControlError):
    """A sweep (``constrained-control sweep``) cannot start or go on.

    Attributes:
        problem: What is wrong and how to fix it.
    """

    def __init__(self, problem: str) -> None:
        self.problem = problem
        super().__init__(problem)


class SweepMismatch(SweepError):
    """A sweep folder made for another spec, seed, controllers, duration or version.

    Attributes:
        path: The folder.
        key: What differs (``"spec"``, ``"seed"`` ...).
        stored: Its value in the folder.
        given: Its value now.
    """

    def __init__(self, path: str, key: str, stored: str, given: str) -> None:
        self.path = path
        self.key = key
        self.stored = stored
        self.given = given
        super().__init__(
            f"{_clip(str(path))} holds a sweep made with {key} {echo(stored)}, not {echo(given)}; "
            "give another --out, or the same settings to resume it"
        )


class SchedulerUnreachable(SweepError):
    """No Dask scheduler answered at the address given (``--scheduler``).

    Attributes:
        address: The address.
    """

    def __init__(self, address: str, problem: str) -> None:
        self.address = address
        super().__init__(problem)


__all__ = [
    "ECHO_LIMIT",
    "LIST_LIMIT",
    "ConstrainedControlError",
    "DamagedRun",
    "FrameNotFound",
    "InconsistentInertia",
    "InfeasibleConstraint",
    "InvalidArgument",
    "InvalidConstraint",
    "InvalidDisturbance",
    "InvalidGains",
    "InvalidPartition",
    "InvalidSimulation",
    "InvalidTrajectory",
    "InvalidUncertainty",
    "JointLimitOnPath",
    "JointNotFound",
    "KernelStatus",
    "ModelTooLarge",
    "OutputError",
    "OutputLocked",
    "RankDeficientConstraint",
    "RobotLoadError",
    "RunFailed",
    "RunSizeError",
    "SchedulerUnreachable",
    "SingularMassMatrix",
    "SingularPartition",
    "SpecError",
    "StateError",
    "SweepError",
    "SweepMismatch",
    "TaskPathError",
    "TooManyConstraints",
    "UnknownExampleRobot",
    "UnreachablePath",
    "UnsafeMeshPath",
    "UnsupportedModel",
    "ViewerError",
    "bounded_repr",
    "clip",
    "echo",
    "echo_names",
    "echo_path",
    "os_problem",
    "suggest",
]


class MimicJointRefused(UnsupportedModel):
    """A URDF joint has a ``<mimic>`` element and is not locked.

    Pinocchio would build it as a joint of its own, actuated independently, which is not the
    robot the URDF describes; the coupling is not modelled. Lock the joint or remove the
    ``<mimic>``.

    Attributes:
        path: The URDF.
        joint: The mimic joint.
        leader: The joint it mimics.
    """

    def __init__(self, path: str, joint: str, leader: str, problem: str) -> None:
        self.path = path
        self.joint = joint
        self.leader = leader
        super().__init__([joint], f"URDF {echo_path(path)}: {problem}")


class UnsafePackageDir(RobotLoadError):
    """A ``package_dirs`` folder would let a robot read files far beyond its own.

    A package folder may not be the file-system root, the home folder (or a folder holding
    it), or a folder above the spec's own folder, unless the user trusts it explicitly
    (README "Errors").

    Attributes:
        path: The URDF.
        folder: The folder as given.
        resolved: Where it resolves to (symbolic links followed).
    """

    def __init__(self, path: str, folder: str, resolved: str, problem: str) -> None:
        self.folder = folder
        self.resolved = resolved
        super().__init__(path, problem)


class NoPositionCoordinate(TooManyConstraints):
    """The constraint rows leave no position coordinate: m ≥ nv (e.g. a plane on a 1-DoF arm).

    Attributes:
        rows: Number of constraint rows m.
        nv: Number of joints.
    """

    def __init__(self, rows: int, nv: int) -> None:
        super().__init__(rows, nv)
        self.args = (
            f"{rows} constraint row(s) on a robot with {nv} joint(s) leave no position "
            f"coordinate (m = {rows} >= nv = {nv}; the reduced dynamics need nv - m >= 1); "
            "remove constraints, unlock joints or use a robot with more joints",
        )


__all__ += ["MimicJointRefused", "NoPositionCoordinate", "UnsafePackageDir"]


class NotPicklable(ConstrainedControlError):
    """An object that holds compiled kernels, Pinocchio work data and a run's state cannot be
    pickled (nor copied): a copy would not be the same object in another process.

    Attributes:
        kind: The class refused (``"Experiment"``, ``"MnifController"`` ...).
        instead: What to send instead, e.g. the spec path and the overrides.
    """

    def __init__(self, kind: str, instead: str) -> None:
        self.kind = kind
        self.instead = instead
        super().__init__(
            f"a {kind} cannot be pickled or copied (it holds compiled kernels, Pinocchio work "
            f"data and the state of a run); {instead}"
        )


__all__ += ["NotPicklable"]
