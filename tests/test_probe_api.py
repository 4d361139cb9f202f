"""The Python API cases of issue 23's probe: every misuse is a typed error (a subclass of
ConstrainedControlError) naming the problem, never a TypeError, ValueError or AttributeError
from deep inside; values that were accepted with the wrong meaning are refused; and pickling
either rebuilds an equal object (Scenario, ReducedDynamics, ConstraintSet) or refuses, saying
what to send instead (Experiment, the controllers, the plant)."""

from __future__ import annotations

import copy
import math
import pickle
import warnings

import numpy as np
import pytest

from constrained_control.constraint import ConstraintSet, FrameConstraint
from constrained_control.errors import (
    ConstrainedControlError,
    InvalidArgument,
    InvalidSimulation,
    NotPicklable,
    StateError,
)
from constrained_control.experiment import build_experiment, load_experiment
from constrained_control.reduced import ReducedDynamics
from constrained_control.scenario import Scenario, load_scenario
from constrained_control.simulation.simulate import SimulationSettings
from constrained_control.surfaces import Plane

from conftest import ROBOTS

PAPER = ROBOTS / "two_link" / "paper.toml"
BOX = ROBOTS / "two_link" / "paper_box.toml"


@pytest.fixture(scope="module")
def experiment():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_experiment(PAPER, duration=0.05)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(PAPER)


def state(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    q = scenario.q0.copy()
    v = scenario.dynamics.project_velocity(q, np.array([0.3, -0.1]))
    return q, v


# ------------------------------------------------------------------------------- pickling
def test_a_scenario_pickles_and_comes_back_equal(scenario) -> None:
    """Rebuilt from its inputs: the same robot, constraint, partition and start, each stage
    with its own Data and arrays, and the same numbers."""
    back = pickle.loads(pickle.dumps(scenario))
    assert isinstance(back, Scenario) and back is not scenario
    assert back.dynamics.constraint is back.constraint and back.constraint.robot is back.robot
    assert back.dynamics.robot is back.robot
    np.testing.assert_array_equal(back.q0, scenario.q0)
    assert back.dynamics.partition == scenario.dynamics.partition
    assert back.spec == scenario.spec and back.path == scenario.path
    q, v = state(scenario)
    a, b = scenario.dynamics.compute(q, v), back.dynamics.compute(q, v)
    for name in ("M2", "C2", "G2", "T2", "dT2"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    for x, y in zip(
        scenario.constraint.evaluate(q, v), back.constraint.evaluate(q, v), strict=True
    ):
        np.testing.assert_array_equal(x, y)
    assert back.dynamics._packed.w is not scenario.dynamics._packed.w


def test_reduced_dynamics_pickles_with_its_partition(scenario) -> None:
    dyn = ReducedDynamics(scenario.robot, scenario.constraint)
    dyn.freeze_partition(scenario.q0)
    back = pickle.loads(pickle.dumps(dyn))
    assert back.partition == dyn.partition and back.partition.fixed
    np.testing.assert_array_equal(back._part_arrays.f_idx, dyn._part_arrays.f_idx)
    q, v = state(scenario)
    np.testing.assert_array_equal(
        back.forward(q, v, [0.1, 0.2]).qdd, dyn.forward(q, v, [0.1, 0.2]).qdd
    )


@pytest.mark.parametrize("what", ["experiment", "controller", "plant"])
def test_an_experiment_refuses_pickling_saying_what_to_send(experiment, what) -> None:
    obj = {
        "experiment": experiment,
        "controller": experiment.controller,
        "plant": experiment.plant,
    }[what]
    for attempt in (pickle.dumps, copy.deepcopy, copy.copy):
        with pytest.raises(NotPicklable, match="cannot be pickled") as info:
            attempt(obj)
        assert "load_experiment" in str(info.value)
    if what == "experiment":
        assert str(PAPER.resolve()) in str(info.value)


# ------------------------------------------------------------------- untyped errors before
def test_forward_with_a_string_torque_is_a_state_error(scenario) -> None:
    q, v = state(scenario)
    with pytest.raises(StateError, match="tau must be 2 finite numbers"):
        scenario.dynamics.forward(q, v, "ab")
    with pytest.raises(StateError, match="tau must be 2 finite numbers"):
        scenario.dynamics.forward(q, v, [[1.0], [1.0, 2.0]])


def test_constraint_set_needs_a_robot_and_a_list(scenario) -> None:
    c = FrameConstraint("tip", Plane([0, 0, 0], [0, 0, 1]))
    with pytest.raises(InvalidArgument, match="argument 'constraints' must be a list"):
        ConstraintSet(scenario.robot, c)
    with pytest.raises(InvalidArgument, match="argument 'robot' must be a Robot"):
        ConstraintSet(None, [c])
    with pytest.raises(InvalidArgument, match="argument 'constraints'"):
        ConstraintSet(scenario.robot, 5)
    with pytest.raises(InvalidArgument, match="argument 'constraint' must be a ConstraintSet"):
        ReducedDynamics(scenario.robot, [c])


@pytest.mark.parametrize(
    ("t", "lam", "words"),
    [
        (0.0, np.zeros(5), "lam must be 1 numbers"),
        (0.0, "ab", "lam must be 1 numbers"),
        (0.0, [[1.0], [1.0, 2.0]], "lam must be 1 numbers"),
        (0.0, np.array([math.nan]), "lam has NaN or infinite entries"),
        (0.0, np.array([math.inf]), "lam has NaN or infinite entries"),
        (math.nan, np.zeros(1), "t must be a finite number"),
        (math.inf, np.zeros(1), "t must be a finite number"),
        ("0", np.zeros(1), None),  # a number as text: accepted as float("0")
        (None, np.zeros(1), "t must be a number of seconds"),
    ],
)
def test_a_controller_step_refuses_bad_time_and_force(experiment, t, lam, words) -> None:
    ctl = experiment.controller
    q = experiment.scenario.q0
    ctl.reset(q)
    if words is None:
        out = ctl.step(t, q, np.zeros(2), lam)
        assert np.all(np.isfinite(out.tau))
        return
    with pytest.raises(StateError, match=words):
        ctl.step(t, q, np.zeros(2), lam)
    ctl.reset(q)
    out = ctl.step(0.0, q, np.zeros(2), np.zeros(1))  # the controller still works
    assert np.all(np.isfinite(out.tau))


@pytest.mark.parametrize(
    "q0",
    ["x", np.zeros(5), np.array([math.nan, 0.0]), [[1.0], [2.0, 3.0]], None],
    ids=["str", "wrong-size", "nan", "ragged", "none"],
)
def test_controller_reset_checks_its_start(experiment, q0) -> None:
    """``reset(x)`` ignored its argument (any x was accepted); it is the run's start."""
    with pytest.raises(StateError):
        experiment.controller.reset(q0)
    experiment.controller.reset(experiment.scenario.q0)


@pytest.mark.parametrize(
    ("overrides", "argument"),
    [
        ({"duration": "1"}, "duration"),
        ({"duration": math.nan}, "duration"),
        ({"duration": -1.0}, "duration"),
        ({"duration": True}, "duration"),
        ({"seed": 1.5}, "seed"),
        ({"seed": "1"}, "seed"),
        ({"seed": -5}, "seed"),
        ({"seed": True}, "seed"),
        ({"controller": "pid"}, "controller"),
        ({"durration": 1.0}, "durration"),
    ],
)
def test_load_experiment_refuses_overrides_of_the_wrong_type(overrides, argument) -> None:
    """``load_experiment(duration="1", seed=1.5)`` was accepted (as 1.0 s and seed 1.5)."""
    with pytest.raises(InvalidArgument, match=f"argument {argument!r}"):
        load_experiment(PAPER, **overrides)


def test_build_experiment_needs_a_scenario() -> None:
    with pytest.raises(InvalidArgument, match="argument 'scenario' must be a Scenario"):
        build_experiment(str(PAPER))


def test_simulation_settings_of_the_wrong_type() -> None:
    with pytest.raises(InvalidSimulation, match="duration must be a number"):
        SimulationSettings(duration="1")  # type: ignore[arg-type]
    with pytest.raises(InvalidSimulation, match="substeps must be a number"):
        SimulationSettings(substeps=None)  # type: ignore[arg-type]


def test_plant_evaluate_with_a_string_torque(experiment) -> None:
    q = experiment.scenario.q0
    with pytest.raises(StateError, match="tau must be 2 finite numbers"):
        experiment.plant.evaluate(0.0, q, np.zeros(2), "ab")


@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [({"out": None}, "out"), ({"out": 5}, "out"), ({"client": "x"}, "client")],
)
def test_run_sweep_refuses_arguments_of_the_wrong_type(tmp_path, kwargs, argument) -> None:
    from constrained_control.sweep import run_sweep

    args = {"out": tmp_path / "sweep"} | kwargs
    with pytest.raises(InvalidArgument, match=f"argument {argument!r}"):
        run_sweep(BOX, 2, **args)
    assert not (tmp_path / "sweep").exists()


def test_every_refusal_here_is_a_constrained_control_error() -> None:
    for cls in (InvalidArgument, NotPicklable, StateError, InvalidSimulation):
        assert issubclass(cls, ConstrainedControlError)
