"""Objects that carry work arrays, shared between threads (README "Errors", "Threads").

Three threads on one ``Experiment.run()``, on one ``ReducedDynamics.compute`` and on one
``ConstraintSet.evaluate`` must each get exactly what one thread alone gets: their methods hold
the object's lock, so calls are serialized. Before, they shared the work arrays and the
Pinocchio Data unguarded and, with the interpreter switching threads often, gave wrong numbers
without an error. The interpreter's switch interval is made tiny here so that an unguarded
object is interleaved in nearly every call (seeded states, exact comparisons).
"""

from __future__ import annotations

import contextlib
import sys
import threading
import warnings
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from constrained_control.experiment import load_experiment
from constrained_control.scenario import load_scenario

from conftest import ROBOTS

PAPER = ROBOTS / "two_link" / "paper.toml"
THREADS = 3
#: Calls per thread: with the switch interval below, an unguarded object gave about 15 wrong
#: results in 3 x 1000 (ConstraintSet.evaluate, ReducedDynamics.compute).
CALLS = 1000


@contextlib.contextmanager
def fast_switching(interval: float = 1e-5) -> Iterator[None]:
    """The interpreter offers the GIL to another thread every ``interval`` s (default 5 ms)."""
    old = sys.getswitchinterval()
    sys.setswitchinterval(interval)
    try:
        yield
    finally:
        sys.setswitchinterval(old)


def in_threads(work: Callable[[int], Any], n: int = THREADS) -> list[Any]:
    """``work(i)`` in ``n`` threads started together, switching often; their results (or the
    first error)."""
    start = threading.Barrier(n)
    results: list[Any] = [None] * n
    errors: list[BaseException] = []

    def run(i: int) -> None:
        start.wait()
        try:
            results[i] = work(i)
        except BaseException as exc:  # reported below
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(i,), daemon=True) for i in range(n)]
    with fast_switching():
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=900)
    assert not any(t.is_alive() for t in threads), "a thread hung (a deadlock?)"
    if errors:
        raise errors[0]
    return results


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(PAPER)


def states(scenario, count: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``count`` seeded states (q, v) on the manifold and its tangent space."""
    rng = np.random.default_rng(seed)
    dyn = scenario.dynamics
    out = []
    for _ in range(count):
        q = scenario.q0.copy()
        q[0] += rng.uniform(-1.0, 1.0)
        q = dyn.project(q)
        v = dyn.project_velocity(q, rng.normal(size=q.size))
        out.append((q, v))
    return out


def test_three_threads_on_one_experiment_run_get_the_serial_run() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        exp = load_experiment(PAPER, duration=0.5)
        serial = exp.run()
        assert serial.status == "ok"
        results = in_threads(lambda i: exp.run())
    for r in results:
        assert r.status == serial.status
        for key in ("q", "v", "tau", "lam"):
            np.testing.assert_array_equal(r.log[key], serial.log[key], err_msg=key)


def test_three_threads_on_one_reduced_dynamics_get_the_serial_terms(scenario) -> None:
    dyn = scenario.dynamics
    work = [states(scenario, CALLS, seed) for seed in range(THREADS)]
    serial = [[dyn.compute(q, v) for q, v in w] for w in work]
    tau = np.array([0.3, -0.2])
    forward = [[dyn.forward(q, v, tau) for q, v in w] for w in work]

    def compute(i: int) -> list[Any]:
        return [(dyn.compute(q, v), dyn.forward(q, v, tau)) for q, v in work[i]]

    results = in_threads(compute)
    for i, got in enumerate(results):
        for k, (terms, fwd) in enumerate(got):
            for name in ("M2", "C2", "G2", "T2", "dT2"):
                np.testing.assert_array_equal(
                    getattr(terms, name), getattr(serial[i][k], name), err_msg=f"{name} #{k}"
                )
            np.testing.assert_array_equal(fwd.qdd, forward[i][k].qdd)
            np.testing.assert_array_equal(fwd.lam, forward[i][k].lam)


def test_three_threads_on_one_constraint_set_get_the_serial_rows(scenario) -> None:
    cs = scenario.constraint
    work = [states(scenario, CALLS, 10 + seed) for seed in range(THREADS)]
    serial = [[cs.evaluate(q, v) for q, v in w] for w in work]
    results = in_threads(lambda i: [cs.evaluate(q, v) for q, v in work[i]])
    for i, got in enumerate(results):
        for k, ev in enumerate(got):
            for a, b in zip(ev, serial[i][k], strict=True):
                np.testing.assert_array_equal(a, b, err_msg=f"thread {i}, state {k}")
