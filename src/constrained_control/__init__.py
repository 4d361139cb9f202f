"""constrained-control: robot manipulators held to a surface or curve.

Pipeline (conventions §1): :mod:`~constrained_control.robot` (URDF → Pinocchio model) →
:mod:`~constrained_control.constraint` (Φ, J, γ) → :mod:`~constrained_control.reduced`
(partition, Ω, T2, reduced dynamics eqs. 9–10) → :mod:`~constrained_control.control` (the
paper's controller) → :mod:`~constrained_control.simulation` (the truth plant and the sampled
loop) → :mod:`~constrained_control.outputs` and :mod:`~constrained_control.viz`.
:func:`load_scenario` builds the model from a TOML spec, :func:`load_experiment` the whole run.
"""

import typing as _typing

from . import _cache, _early  # noqa: F401  (_early: a CLI records SIGINT, SIGTERM while it loads)

_cache.configure_numba_cache()  # before any compiled function is defined: cache outside sources

__version__ = "0.1.0"

from .constraint import (  # noqa: E402
    ConstraintEvaluation,
    ConstraintSet,
    FrameConstraint,
)
from .errors import (  # noqa: E402
    ConstrainedControlError,
    FrameNotFound,
    InconsistentInertia,
    InfeasibleConstraint,
    InvalidArgument,
    InvalidConstraint,
    InvalidDisturbance,
    InvalidGains,
    InvalidPartition,
    InvalidSimulation,
    InvalidTrajectory,
    InvalidUncertainty,
    JointNotFound,
    ModelTooLarge,
    RankDeficientConstraint,
    RobotLoadError,
    RunFailed,
    SingularMassMatrix,
    SingularPartition,
    SpecError,
    StateError,
    TooManyConstraints,
    UnknownExampleRobot,
    UnsafeMeshPath,
    UnsupportedModel,
    ViewerError,
)
from .reduced import ForwardResult, Partition, ReducedDynamics, ReducedTerms  # noqa: E402
from .robot import Robot, available_example_robots, load_robot  # noqa: E402
from .scenario import Scenario, load_scenario  # noqa: E402
from .surfaces import (  # noqa: E402
    Circle,
    Cylinder,
    Line,
    Plane,
    Point,
    Sphere,
    Surface,
    SurfaceKeys,
    SurfaceKind,
    make_surface,
    register_surface,
    registered_kinds,
)

if _typing.TYPE_CHECKING:
    from pathlib import Path

    from .experiment import Experiment


def load_experiment(path: "str | Path", **overrides: object) -> "Experiment":
    """Load a spec and build its closed-loop run (``overrides``: ``controller``, ``duration``,
    ``seed``, as :func:`constrained_control.experiment.build_experiment` takes them).

    See :func:`constrained_control.experiment.load_experiment` (imported lazily: the control
    and simulation stages are not needed to inspect a model).
    """
    from .experiment import load_experiment as _load

    return _load(path, **overrides)


__all__ = [
    "Circle",
    "ConstrainedControlError",
    "ConstraintEvaluation",
    "ConstraintSet",
    "Cylinder",
    "ForwardResult",
    "FrameConstraint",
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
    "JointNotFound",
    "Line",
    "ModelTooLarge",
    "Partition",
    "Plane",
    "Point",
    "RankDeficientConstraint",
    "ReducedDynamics",
    "ReducedTerms",
    "Robot",
    "RobotLoadError",
    "RunFailed",
    "Scenario",
    "SingularMassMatrix",
    "SingularPartition",
    "SpecError",
    "Sphere",
    "StateError",
    "Surface",
    "SurfaceKeys",
    "SurfaceKind",
    "TooManyConstraints",
    "UnknownExampleRobot",
    "UnsafeMeshPath",
    "UnsupportedModel",
    "ViewerError",
    "__version__",
    "available_example_robots",
    "load_experiment",
    "load_robot",
    "load_scenario",
    "make_surface",
    "register_surface",
    "registered_kinds",
]
