r"""Cost of one control period of the truth plant against MuJoCo's RK4 step, on the same arms.

For the UR5 (frame ``tool0``) and the Panda (fingers locked, frame ``panda_hand_tcp``), each
holding its tool point on a fixed world point (three equality rows: the toolkit's ``point``
surface; MuJoCo's ``connect`` equality on the same body and anchor), from the same state, under
the same torque held over each period (gravity compensation at the start plus sines of
0.5 M_jj(q0) N m at 0.7 Hz, so that both arms move along their constraint by about a tenth of a
radian; both restart from the start state every 0.2 s of simulated time, before the
sagging of the held gravity compensation makes them fast):

(a) **plant period**: one :meth:`TruthPlant.advance` of Δt = 1 ms (a classical RK4 step:
    four evaluations of the full-space KKT dynamics, the first reusing the terms of the
    period's start) and the drift handling of :func:`~constrained_control.simulation.simulate`
    (Baumgarte in the dynamics, a projection when |Φ| > 1e-10 m or |J v| > 1e-9 m/s);
(b) **mujoco rk4**: one ``mujoco.mj_step`` of a model compiled from the same URDF (visual and
    collision geometry removed, locked joints fixed) with ``integrator="RK4"`` and
    ``timestep = 1 ms`` (MuJoCo's RK4 also takes four evaluations per step; its equality is
    soft, with MuJoCo's default solver parameters).

The two are timed in the same process, in interleaved blocks (``bench_dynamics``' method), and
their ratio is reported. Then each runs 1 s from the start state and the largest constraint
violation each holds is printed: |Φ|∞ for the plant, the distance of MuJoCo's anchor from its
world point.

The last line, for scripts::

    plant period / mujoco rk4: ur5 X.XX, panda X.XX

Target (printed, not enforced): ≤ 1.5. Needs the ``bench`` extra (``mujoco``).

Run from anywhere: ``.venv/bin/python benchmarks/bench_plant.py [--quick]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import numpy as np
import pinocchio as pin

from constrained_control import FrameConstraint, Point, load_robot
from constrained_control.robot import resolve_example_robot
from constrained_control.simulation.plant import Disturbance, TruthPlant

TARGET = 1.5
DT = 1e-3
BAUMGARTE = 20.0
PROJECTION_TOLERANCE = 1e-10
RESET = 0.2  # [s] simulated time after which both start again from the same state

#: (label, example, locked joints, frame, start configuration)
ARMS = (
    ("ur5", "ur5", (), "tool0", np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.3])),
    (
        "panda",
        "panda",
        ("panda_finger_joint1", "panda_finger_joint2"),
        "panda_hand_tcp",
        np.array([0.1, -0.3, 0.2, -2.2, 0.1, 2.0, 0.785]),
    ),
)


def _load_sibling(name: str) -> ModuleType:
    path = Path(__file__).resolve().parent / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


_bd = _load_sibling("bench_dynamics")


@dataclass
class Case:
    """One arm ready to time."""

    label: str
    nv: int
    period: Callable[[], object]
    mj_step: Callable[[], object]
    plant_violation: Callable[[float], float]
    mujoco_violation: Callable[[float], float]


def _mujoco_model(urdf_text: str, locked: tuple[str, ...]) -> str:
    """The URDF reduced to what MuJoCo's dynamics needs: no geometry, locked joints fixed."""
    text = re.sub(r"<visual>.*?</visual>", "", urdf_text, flags=re.S)
    text = re.sub(r"<collision>.*?</collision>", "", text, flags=re.S)
    for name in locked:
        text = re.sub(
            rf'(<joint[^>]*name="{re.escape(name)}"[^>]*type=")[a-z]+(")', r"\1fixed\2", text
        )
    return text


def build_case(label: str, example: str, locked: tuple[str, ...], frame: str, qa: np.ndarray):
    """The plant and the MuJoCo model of one arm, at the same state, with their step closures."""
    import mujoco

    robot = load_robot(example=example, locked_joints=locked)
    model = robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, qa)
    fid = model.getFrameId(frame)
    p0 = data.oMf[fid].translation.copy()
    plant = TruthPlant(robot, [FrameConstraint(frame, Point(p0))], Disturbance(), BAUMGARTE)
    q, v = plant.project(qa.copy(), np.zeros(model.nv))
    hold = pin.computeGeneralizedGravity(model, model.createData(), q).copy()
    amplitude = 0.5 * np.diag(pin.crba(model, model.createData(), q))  # ~0.5 rad/s² each
    tau = hold.copy()
    plant.evaluate(0.0, q, v, tau)
    q_start = q.copy()
    state = {"q": q, "v": v, "t": 0.0}

    def torque(t: float) -> None:
        """Gravity compensation at the start plus sines of 0.5 M_jj N m at 0.7 Hz: the arm
        moves along its constraint."""
        tau[:] = hold + amplitude * np.sin(2.0 * np.pi * 0.7 * t + np.arange(model.nv))

    def period() -> None:
        if state["t"] >= RESET:  # back to the start: every block times the same motion
            state["q"], state["v"], state["t"] = q_start.copy(), np.zeros(model.nv), 0.0
        torque(state["t"])
        q1, v1 = plant.advance(state["t"], state["q"], state["v"], tau, DT)
        pw = plant.arrays.pw
        if pw.phi_max[0] > PROJECTION_TOLERANCE or pw.tangency[0] > 1e-9:
            q1, v1 = plant.project(q1, v1)
            plant.evaluate(state["t"] + DT, q1, v1, tau)
        state["q"], state["v"], state["t"] = q1, v1, state["t"] + DT

    # MuJoCo: the same URDF (its joint order is the URDF's, which is Pinocchio's here)
    path, _ = resolve_example_robot(example)
    m = mujoco.MjModel.from_xml_string(_mujoco_model(path.read_text(), locked))
    mujoco.mj_saveLastXML(str(_tmp() / f"{label}.xml"), m)
    xml = (_tmp() / f"{label}.xml").read_text()
    parent = model.frames[fid].parentJoint
    body = str(model.names[parent])  # the joint's child link is the MuJoCo body
    link = _child_link(path.read_text(), body)
    anchor = model.frames[fid].placement.translation
    where = " ".join(f"{x:.17g}" for x in anchor)
    eq = f'<equality><connect body1="{link}" anchor="{where}"/></equality>'
    xml = xml.replace("</mujoco>", eq + "</mujoco>")
    m = mujoco.MjModel.from_xml_string(xml)
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    m.opt.timestep = DT
    m.eq_data[0, 3:6] = p0  # the anchor's world point (body2 is the world)
    d = mujoco.MjData(m)
    if m.nq != model.nq:
        raise SystemExit(f"{label}: MuJoCo has nq = {m.nq}, Pinocchio {model.nq}")
    d.qpos[:] = q
    d.qvel[:] = 0.0
    d.qfrc_applied[:] = tau
    mujoco.mj_forward(m, d)
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link)

    clock = {"t": 0.0}

    def mj_step() -> None:
        if clock["t"] >= RESET:
            d.qpos[:] = q_start
            d.qvel[:] = 0.0
            clock["t"] = 0.0
        torque(clock["t"])
        d.qfrc_applied[:] = tau
        mujoco.mj_step(m, d)
        clock["t"] += DT

    def plant_violation(seconds: float) -> float:
        state["t"] = RESET
        worst = 0.0
        for _ in range(round(seconds / DT)):
            period()
            worst = max(worst, float(plant.arrays.pw.phi_max[0]))
        return worst

    def mujoco_violation(seconds: float) -> float:
        clock["t"] = RESET
        worst = 0.0
        for _ in range(round(seconds / DT)):
            mj_step()
            pt = d.xpos[bid] + d.xmat[bid].reshape(3, 3) @ anchor
            worst = max(worst, float(np.linalg.norm(pt - p0)))
        return worst

    return Case(label, model.nv, period, mj_step, plant_violation, mujoco_violation)


def _child_link(urdf: str, joint: str) -> str:
    m = re.search(rf'<joint[^>]*name="{re.escape(joint)}".*?<child\s+link="([^"]+)"', urdf, re.S)
    if m is None:
        raise SystemExit(f"joint {joint!r} not found in the URDF")
    return m.group(1)


def _tmp() -> Path:
    import tempfile

    folder = Path(tempfile.gettempdir()) / "cc-bench-plant"
    folder.mkdir(exist_ok=True)
    return folder


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short blocks (smoke test)")
    args = parser.parse_args(argv)
    try:
        import mujoco
    except ImportError:
        print("bench_plant needs MuJoCo: pip install -e '.[bench]'", file=sys.stderr)
        return 2
    blocks, block_ms = (3, 2.0) if args.quick else (7, 50.0)
    seconds = 0.1 if args.quick else 1.0
    warnings.simplefilter("ignore")
    print(
        f"pinocchio {pin.__version__}, mujoco {mujoco.__version__}, python "
        f"{sys.version.split()[0]}; {blocks} interleaved blocks of ~{block_ms:g} ms, median"
    )
    cases = [build_case(*arm) for arm in ARMS]
    header = (
        f"{'arm':<7} {'nv':>3} {'period µs':>10} {'(spread)':>9} {'mj_step µs':>11} "
        f"{'(spread)':>9} {'ratio':>6} {'|Phi| plant m':>14} {'|gap| mujoco m':>15}  target"
    )
    print(header)
    print("-" * len(header))
    ratios = []
    for c in cases:
        per, mj, per_b, mj_b = _bd.measure_pair(c.period, c.mj_step, blocks, block_ms)
        ratios.append((c.label, per / mj))
        vp, vm = c.plant_violation(seconds), c.mujoco_violation(seconds)
        print(
            f"{c.label:<7} {c.nv:>3} {per:>10.1f} {_bd.spread(per_b):>9} {mj:>11.1f} "
            f"{_bd.spread(mj_b):>9} {per / mj:>6.2f} {vp:>14.2e} {vm:>15.2e}  <= {TARGET:g}"
        )
    print("plant period / mujoco rk4: " + ", ".join(f"{k} {r:.2f}" for k, r in ratios))
    return 0


if __name__ == "__main__":
    sys.exit(main())
