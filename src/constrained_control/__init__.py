"""constrained-control: robot manipulators held to a surface or curve.

Pipeline (DESIGN §1): :mod:`~constrained_control.robot` (URDF → Pinocchio model) →
:mod:`~constrained_control.constraint` (Φ, J, γ) → :mod:`~constrained_control.reduced`
(partition, Ω, T2, reduced dynamics eqs. 9–10) → :mod:`~constrained_control.control` (the
paper's controller) → :mod:`~constrained_control.simulation` (the truth plant and the sampled
loop) → :mod:`~constrained_control.outputs` and :mod:`~constrained_control.viz`.
:func:`load_scenario` builds the model from a TOML spec, :func:`load_experiment` the whole run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__version__ = "0.1.0"

from .constraint import (
    Circle,
    ConstraintEvaluation,
    ConstraintSet,
    Cylinder,
    FrameConstraint,
    Line,
    Plane,
    Point,
    Sphere,
)
from .errors import (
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
from .reduced import ForwardResult, Partition, ReducedDynamics, ReducedTerms
from .robot import Robot, available_example_robots, load_robot
from .scenario import Scenario, load_scenario


def load_experiment(path: str | Path, **overrides: Any) -> Any:
    """Load a spec and build its closed-loop run.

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
]
