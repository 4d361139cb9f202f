"""A scenario: a robot, its constraint, its reduced dynamics and a start state.

:func:`load_scenario` builds one from a TOML spec (:mod:`constrained_control.spec`);
:meth:`Scenario.from_dict` from a mapping of the same shape; or compose the pieces
directly from :mod:`~constrained_control.robot`, :mod:`~constrained_control.constraint`
and :mod:`~constrained_control.reduced`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from .constraint import ConstraintSet, FrameConstraint
from .errors import (
    ConstrainedControlError,
    JointNotFound,
    NoPositionCoordinate,
    SpecError,
    TooManyConstraints,
    echo,
)
from .reduced import ReducedDynamics, check_rank
from .robot import Robot, load_robot
from .spec import ConstraintSpec, ScenarioSpec, read_spec, validate_spec
from .surfaces import Surface, make_surface


def build_surface(spec: ConstraintSpec) -> Surface:
    """Turn a validated ``[[constraint]]`` table into its surface (any registered kind)."""
    return make_surface(spec.surface, **spec.surface_keys)


@dataclass(eq=False)
class Scenario:
    """Everything a run needs, built and checked.

    Attributes:
        robot: The robot (``robot.model`` is the Pinocchio model after locking).
        constraint: The stacked constraint Φ(q) = 0.
        dynamics: The reduced dynamics (owns Pinocchio's Data).
        q0: Start configuration on the manifold (nq,).
        spec: The validated spec (None when built without one).
        path: The spec file (None when built without one).
    """

    robot: Robot
    constraint: ConstraintSet
    dynamics: ReducedDynamics
    q0: np.ndarray
    spec: ScenarioSpec | None = None
    path: Path | None = None

    def __repr__(self) -> str:
        where = f"{self.path.name}: " if self.path is not None else ""
        return (
            f"Scenario({where}{self.robot.name}, nv = {self.robot.nv}, "
            f"{'; '.join(self.constraint.labels)}, q0 = {np.array2string(self.q0, precision=3)})"
        )

    @classmethod
    def from_spec(cls, spec: ScenarioSpec, base_dir: Path, path: Path | None = None) -> Scenario:
        """Build from a validated spec; relative paths are taken relative to ``base_dir``.

        Raises:
            ConstrainedControlError: Any problem, its message prefixed with the spec file
                and the table it comes from.
        """
        where = str(path) if path is not None else "<dict>"
        with _Context(f"{where}: [robot]"):
            robot = load_robot(
                spec.robot.urdf,
                example=spec.robot.example,
                locked_joints=spec.robot.locked_joints,
                gravity=spec.robot.gravity,
                package_dirs=spec.robot.package_dirs,
                base_dir=base_dir,
            )
        items = []
        for i, c in enumerate(spec.constraint):
            with _Context(f"{where}: [[constraint]] #{i + 1}"):
                robot.frame_id(c.frame)
                items.append(FrameConstraint(c.frame, build_surface(c), c.tool_point, c.held_axis))
        constraint = ConstraintSet(robot, items)
        with _Context(f"{where}: [initial]"):
            q = _initial_configuration(robot, spec, where)
        with _Context(f"{where}: [[constraint]]"):
            # Refused before anything is computed (or compiled) for a model left without motion.
            if robot.nv == 1:
                raise NoPositionCoordinate(constraint.m, robot.nv)
            if constraint.m > robot.nv:
                raise TooManyConstraints(constraint.m, robot.nv)
            if constraint.m == robot.nv:
                # As many rows as joints: redundant rows are the likelier mistake.
                _, J = constraint.compute_jacobian(q)
                check_rank(J)
                raise TooManyConstraints(constraint.m, robot.nv)
        with _Context(f"{where}: [partition] force_coordinates"):
            dynamics = ReducedDynamics(
                robot, constraint, force_coordinates=spec.partition.force_coordinates
            )
        with _Context(f"{where}: [initial] (projecting onto the constraint)"):
            q0 = dynamics.project(q)
            constraint.check_start(q0)  # a tool axis along +∇h, an orientation past 90°
            dynamics.compute(q0)  # refuses a singular fixed partition at the start
        return cls(robot, constraint, dynamics, q0, spec, path)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base_dir: str | Path = ".") -> Scenario:
        """Build from a mapping shaped like the TOML spec."""
        return cls.from_spec(validate_spec(data), Path(base_dir))


def _initial_configuration(robot: Robot, spec: ScenarioSpec, where: str) -> np.ndarray:
    init = spec.initial
    if init.q is not None:
        if len(init.q) != robot.nq:
            raise SpecError(
                where,
                "[initial]",
                f"key 'q' has {len(init.q)} values, the robot has nq = {robot.nq} "
                f"({', '.join(robot.joint_names)})",
            )
        return np.array(init.q, dtype=float)
    q = robot.neutral()
    for name, value in (init.joints or {}).items():
        if name in robot.locked:
            raise SpecError(
                where,
                "[initial]",
                f"key 'joints': joint {echo(name)} is locked ([robot] locked_joints, at "
                f"{robot.locked[name]:g}); drop it from [initial] joints, or unlock it",
            )
        if name not in robot.joint_names_v:
            raise JointNotFound(name, robot.joint_names_v)
        q[robot.joint_v_index(name)] = value
    return q


class _Context:
    """Prefix the message of a ConstrainedControlError raised inside the block."""

    def __init__(self, where: str) -> None:
        self.where = where

    def __enter__(self) -> None:
        return None

    def __exit__(self, et: type | None, exc: BaseException | None, tb: Any) -> Literal[False]:
        if isinstance(exc, ConstrainedControlError) and not isinstance(exc, SpecError):
            msg = str(exc)
            if not msg.startswith(self.where.split(":")[0]):
                exc.args = (f"{self.where}: {msg}",)
        return False


def load_scenario(path: str | Path) -> Scenario:
    """Load a scenario spec (TOML) and build everything it describes.

    Args:
        path: The spec file.

    Returns:
        The :class:`Scenario`, its start configuration already on the manifold.

    Raises:
        ConstrainedControlError: Any problem with the spec, the URDF or the constraint; the
            message names the file, the table and the key.
    """
    spec, base = read_spec(path)
    return Scenario.from_spec(spec, base, Path(path))


__all__ = [
    "Scenario",
    "build_surface",
    "load_scenario",
]
