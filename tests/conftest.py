"""Shared fixtures: the robots of the test-suite and constraint surfaces built through them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from constrained_control import (
    Circle,
    ConstraintSet,
    Cylinder,
    FrameConstraint,
    Line,
    Plane,
    Point,
    ReducedDynamics,
    Sphere,
    load_robot,
    registered_kinds,
)
from constrained_control import make_surface as _make
from constrained_control.robot import Robot

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = ROOT / "robots"
EXAMPLES = ROOT / "examples"


def _absolute_pythonpath() -> None:
    """The notebooks (run as tests by nbmake, after tests/) start kernels in notebooks/, where a
    relative ``PYTHONPATH`` (a development checkout's ``PYTHONPATH=src``) resolves to nothing:
    the kernels would import whichever ``constrained_control`` is installed, not the sources
    under test. Make its entries absolute, relative to where pytest was started."""
    import os

    entries = os.environ.get("PYTHONPATH", "")
    if entries:
        parts = entries.split(os.pathsep)
        os.environ["PYTHONPATH"] = os.pathsep.join(os.path.abspath(e) if e else e for e in parts)


_absolute_pythonpath()


def _import_example(name: str):
    """Import examples/<name>.py once (registering what it registers)."""
    import importlib.util
    import sys

    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def stderr_lines(text: str) -> list[str]:
    """Standard error's lines without the one-time announcement that the control loop is
    being compiled (printed by any process that finds no cached machine code; see
    constrained_control.compiled)."""
    return [
        ln for ln in text.strip().splitlines()
        if not ln.startswith("constrained-control: compiling the control loop")
    ]  # fmt: skip


#: The example's ellipsoid is registered for the whole session, so that every test that runs
#: over the registered surface kinds runs over a kind defined outside the package too.
CUSTOM_SURFACE = _import_example("custom_surface")
#: The kinds of the point (surfaces: rows h(p)); FRAME_KINDS: rows of the frame's rotation.
SURFACE_KINDS = [k.name for k in registered_kinds() if not k.rotation]
FRAME_KINDS = [k.name for k in registered_kinds() if k.rotation]
BUILTIN_KINDS = ["plane", "sphere", "cylinder", "circle", "line", "point", "orientation"]
assert [k.name for k in registered_kinds()][: len(BUILTIN_KINDS)] == BUILTIN_KINDS
assert "ellipsoid" in SURFACE_KINDS and FRAME_KINDS == ["orientation"]
#: The kinds a tool axis can be held on (one row, a normal).
AXIS_KINDS = ["plane", "sphere", "cylinder", "ellipsoid"]

#: (example name, locked joints, constrained frame, a configuration away from singularities)
ARMS = {
    "ur5": ("ur5", (), "tool0", np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.3])),
    "panda": (
        "panda",
        ("panda_finger_joint1", "panda_finger_joint2"),
        "panda_hand_tcp",
        np.array([0.1, -0.3, 0.2, -2.2, 0.1, 2.0, 0.785]),
    ),
}


@pytest.fixture(scope="session")
def two_link() -> Robot:
    return load_robot(ROBOTS / "two_link" / "two_link.urdf", gravity=[0.0, 0.0, -9.8])


@pytest.fixture(scope="session", params=sorted(ARMS))
def arm(request: pytest.FixtureRequest) -> tuple[Robot, str, np.ndarray]:
    example, locked, frame, qa = ARMS[request.param]
    return load_robot(example=example, locked_joints=locked), frame, qa


def frame_position(robot: Robot, frame: str, q: np.ndarray) -> np.ndarray:
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return data.oMf[robot.model.getFrameId(frame)].translation.copy()


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x)


def _perpendicular(a: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    u = rng.normal(size=3)
    return _unit(u - (u @ a) * a)


def make_surface(kind: str, p0: np.ndarray, rng: np.random.Generator):
    """A surface of ``kind`` passing through ``p0`` (so the start is on the manifold)."""
    r = 0.3
    if kind == "plane":
        return Plane(p0, _unit(rng.normal(size=3)))
    if kind == "sphere":
        return Sphere(p0 - r * _unit(rng.normal(size=3)), r)
    if kind == "cylinder":
        a = _unit(rng.normal(size=3))
        return Cylinder(p0 - r * _perpendicular(a, rng) + 0.1 * a, a, r)
    if kind == "circle":
        n = _unit(rng.normal(size=3))
        return Circle(p0 - r * _perpendicular(n, rng), n, r)
    if kind == "line":
        d = _unit(rng.normal(size=3))
        return Line(p0 + 0.2 * d, d)
    if kind == "point":
        return Point(p0)
    if kind == "ellipsoid":
        a = np.array([0.30, 0.25, 0.20])
        w = _unit(rng.normal(size=3))
        return _make("ellipsoid", center=p0 - a * w, semi_axes=a)
    raise ValueError(f"no test surface for kind {kind!r}: add one to conftest.make_surface")


def make_tool_surface(kind: str, p0: np.ndarray, inward: np.ndarray, rng: np.random.Generator):
    """A one-row surface of ``kind`` through ``p0`` whose inward normal −∇h at p0 is the unit
    vector ``inward`` (a tool axis along ``inward`` starts aligned)."""
    r = 0.3
    u = _unit(np.asarray(inward, dtype=float))
    if kind == "plane":
        return Plane(p0, -u)
    if kind == "sphere":
        return Sphere(p0 + r * u, r)
    if kind == "cylinder":
        a = _perpendicular(u, rng)
        return Cylinder(p0 + r * u + 0.1 * a, a, r)
    if kind == "ellipsoid":
        A = np.array([0.30, 0.25, 0.20])
        w = _unit(-A * u)  # p0 = c + A w has ∇f ∝ w / A ∝ −u
        return _make("ellipsoid", center=p0 - A * w, semi_axes=A)
    raise ValueError(f"no tool surface for kind {kind!r}: add one to conftest.make_tool_surface")


def tool_frame(robot: Robot, frame: str, q: np.ndarray, offset) -> tuple[np.ndarray, np.ndarray]:
    """(the point at ``offset`` (frame axes) [m], the frame's rotation) at q, by Pinocchio."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    M = data.oMf[robot.model.getFrameId(frame)]
    return M.act(np.asarray(offset, dtype=float)), M.rotation.copy()


def make_dynamics(robot: Robot, frame: str, kind: str, qa: np.ndarray, seed: int = 0):
    rng = np.random.default_rng(seed)
    surface = make_surface(kind, frame_position(robot, frame, qa), rng)
    cs = ConstraintSet(robot, [FrameConstraint(frame, surface)])
    return cs, ReducedDynamics(robot, cs)


# ---------------------------------------------------------------- spec fragments (TOML text)
SQRT2 = "1.4142135623730951"
ROBOT = '[robot]\nurdf = "two_link.urdf"\n'
INIT = "[initial]\njoints = { shoulder = -1.5707963267948966, elbow = 1.5707963267948966 }\n"


def phi_second_difference(cs, model, q: np.ndarray, v: np.ndarray, h: float = 1e-4) -> np.ndarray:
    """Φ̈ along v by the central second difference of Φ(q ⊕ s v) (independent of J and γ)."""
    return (
        cs.compute_phi(pin.integrate(model, q, h * v))
        - 2 * cs.compute_phi(q)
        + cs.compute_phi(pin.integrate(model, q, -h * v))
    ) / h**2


def cylinder(radius: str = SQRT2, frame: str = "tip") -> str:
    """The paper's constraint: the tip on a cylinder about the shoulder axis (y)."""
    return (
        "[[constraint]]\n"
        f'frame = "{frame}"\n'
        'surface = "cylinder"\n'
        "center = [0.0, 0.0, 0.0]\n"
        "axis = [0.0, 1.0, 0.0]\n"
        f"radius = {radius}\n"
    )


CYL = cylinder()


def billion_laughs(levels: int = 10) -> str:
    """The classic entity-expansion bomb: 10**levels copies of "lol" once expanded."""
    decls = ['  <!ENTITY lol0 "lol">']
    for i in range(1, levels):
        decls.append(f'  <!ENTITY lol{i} "{f"&lol{i - 1};" * 10}">')
    return (
        '<?xml version="1.0"?>\n'
        "<!DOCTYPE robot [\n" + "\n".join(decls) + "\n]>\n"
        f'<robot name="bomb"><link name="&lol{levels - 1};"/></robot>\n'
    )
