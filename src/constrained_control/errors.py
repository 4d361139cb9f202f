"""Exception hierarchy of constrained-control.

Every error the toolkit raises on bad input derives from :class:`ConstrainedControlError`.
Each subclass carries the data that explains it (the valid names, the condition number,
the residual ...) as attributes, and its message is one line that names the problem and
says how to fix it. The CLI prints that line and exits with code 2.
"""

from __future__ import annotations

from collections.abc import Sequence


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
        where = f"{path}: {location}: " if location else f"{path}: "
        super().__init__(where + problem)


class RobotLoadError(ConstrainedControlError):
    """A URDF could not be read or turned into a Pinocchio model.

    Attributes:
        path: The URDF file.
    """

    def __init__(self, path: str, problem: str) -> None:
        self.path = path
        self.problem = problem
        super().__init__(f"URDF {path}: {problem}")


class UnknownExampleRobot(ConstrainedControlError):
    """The named example-robot-data robot does not exist.

    Attributes:
        name: The name asked for.
        available: The names that exist.
    """

    def __init__(self, name: str, available: Sequence[str]) -> None:
        import difflib

        self.name = name
        self.available = list(available)
        close = difflib.get_close_matches(name, self.available, n=3)
        hint = f" (did you mean {', '.join(map(repr, close))}?)" if close else ""
        super().__init__(
            f"unknown example robot {name!r}{hint}; choose one of: {', '.join(self.available)}"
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
        import difflib

        self.name = name
        self.valid = list(valid)
        close = difflib.get_close_matches(name, self.valid, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        super().__init__(
            f"unknown {self.kind} {name!r}{hint}; valid {self.kind}s: {', '.join(self.valid)}"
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


class InconsistentInertia(ConstrainedControlError):
    """A link's inertial parameters are not those of a physical rigid body.

    Attributes:
        link: The link (``"link2"``, ``"payload"`` ...).
        problem: What is wrong and how to fix it.
    """

    def __init__(self, link: str, problem: str) -> None:
        self.link = link
        self.problem = problem
        super().__init__(f"link {link!r}: {problem}")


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
