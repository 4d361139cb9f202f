"""constrained-control: robot manipulators held to a surface or curve.

Pipeline (DESIGN §1): :mod:`~constrained_control.robot` (URDF → Pinocchio model) →
:mod:`~constrained_control.constraint` (Φ, J, γ) → :mod:`~constrained_control.reduced`
(partition, Ω, T2, reduced dynamics eqs. 9–10). :func:`load_scenario` builds all of them
from a TOML spec.
"""

from __future__ import annotations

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
    InfeasibleConstraint,
    InvalidConstraint,
    InvalidPartition,
    JointNotFound,
    RankDeficientConstraint,
    RobotLoadError,
    SingularPartition,
    SpecError,
    StateError,
    TooManyConstraints,
    UnknownExampleRobot,
    UnsupportedModel,
)
from .reduced import ForwardResult, Partition, ReducedDynamics, ReducedTerms
from .robot import Robot, available_example_robots, load_robot
from .scenario import Scenario, load_scenario

__all__ = [
    "Circle",
    "ConstrainedControlError",
    "ConstraintEvaluation",
    "ConstraintSet",
    "Cylinder",
    "ForwardResult",
    "FrameConstraint",
    "FrameNotFound",
    "InfeasibleConstraint",
    "InvalidConstraint",
    "InvalidPartition",
    "JointNotFound",
    "Line",
    "Partition",
    "Plane",
    "Point",
    "RankDeficientConstraint",
    "ReducedDynamics",
    "ReducedTerms",
    "Robot",
    "RobotLoadError",
    "Scenario",
    "SingularPartition",
    "SpecError",
    "Sphere",
    "StateError",
    "TooManyConstraints",
    "UnknownExampleRobot",
    "UnsupportedModel",
    "__version__",
    "available_example_robots",
    "load_robot",
    "load_scenario",
]
