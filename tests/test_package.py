"""The package's public surface: namespaces export only their API, public objects have short
reprs."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import types
from pathlib import Path

import numpy as np
import pytest

import constrained_control as cc

ROBOTS = Path(__file__).resolve().parents[1] / "robots"


def public_modules() -> list[str]:
    """Every module of the package whose dotted name has no private part (``_cache``), except
    ``fused`` (the loop's template, imported only through ``compiled.loop()``)."""
    names = []
    for info in pkgutil.walk_packages(cc.__path__, "constrained_control."):
        parts = info.name.split(".")[1:]
        if any(p.startswith("_") for p in parts) or parts == ["fused"]:
            continue
        names.append(info.name)
    return sorted(names)


def test_package_namespace_is_its_api() -> None:
    """``dir(constrained_control)`` holds ``__all__`` and the subpackages, nothing imported for
    the implementation (``Any``, ``Path``, ``TYPE_CHECKING``, ``annotations`` ...)."""
    public = {
        n
        for n, v in vars(cc).items()
        if not n.startswith("_") and not isinstance(v, types.ModuleType)
    }
    assert public == set(cc.__all__) - {"__version__"}
    for leaked in ("Any", "Path", "TYPE_CHECKING", "annotations", "configure_numba_cache"):
        assert not hasattr(cc, leaked), leaked


@pytest.mark.parametrize("name", public_modules())
def test_every_public_module_declares_its_api(name: str) -> None:
    """Each public module has ``__all__``; every name in it exists and is the module's own (or
    a re-export from inside the package), never a typing, stdlib or numpy helper."""
    mod = importlib.import_module(name)
    exported = getattr(mod, "__all__", None)
    assert exported is not None, f"{name} has no __all__"
    assert len(set(exported)) == len(exported)
    for n in exported:
        assert hasattr(mod, n), f"{name}.__all__ names {n!r}, which it does not define"
        obj = getattr(mod, n)
        origin = getattr(obj, "__module__", None)
        if inspect.isclass(obj) or inspect.isfunction(obj):
            assert origin is not None and origin.startswith("constrained_control"), (name, n)
    for helper in ("Any", "Path", "np", "TYPE_CHECKING", "annotations", "dataclass"):
        assert helper not in exported, (name, helper)


@pytest.fixture(scope="module")
def experiment():
    from constrained_control.experiment import load_experiment

    return load_experiment(ROBOTS / "ur5_sphere.toml", duration=0.5)


def test_public_objects_have_short_reprs(experiment) -> None:
    """One line of at most 200 characters that names the robot (not the whole pin.Model, the
    arrays or the pydantic spec), for every object a user meets on the way to a run."""
    e = experiment
    s = e.scenario
    objects = [
        s, s.robot, s.constraint, s.dynamics, e.controller, e.plant, e, e.controller.gains,
        e.controller.rho_bound, e.controller.robust, e.reference, s.dynamics.compute(s.q0),
    ]  # fmt: skip
    for obj in objects:
        text = repr(obj)
        assert "\n" not in text and len(text) <= 200, (type(obj).__name__, len(text), text[:300])
    for obj in objects[:7]:
        assert "ur5" in repr(obj), repr(obj)
    g = e.controller.gains
    k = np.linalg.eigvalsh(0.5 * (g.K + g.K.T))  # the spec's Gamma = 10, R^-1 = 40 M2*(q0)
    assert "alpha = 1" in repr(g) and "eig T12 = 10," in repr(g)
    assert f"eig K = {k[0]:.3g}..{k[-1]:.3g})" in repr(g)
    assert "rho = online bound" in repr(e.controller)


def test_controller_reprs_name_their_settings(experiment) -> None:
    from constrained_control.control.controller import ComputedTorqueController

    dyn, ref = experiment.scenario.dynamics, experiment.reference
    ct = ComputedTorqueController(dyn, ref, kp=50.0, kd=12.0)
    assert repr(ct) == "ComputedTorqueController(ur5, 1000 Hz; kp = 50, kd = 12)"
