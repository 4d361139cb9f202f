"""Arms no test was tuned for, each with the README's recipe and no gains: the table of
README "Arms no test was written for".

For each arm (example-robot-data): a one-sided plane z = h under the constrained frame at q0,
a sine of 0.2 rad at 1 rad/s on every position coordinate pressing with 10 N, ``[controller]
kind = "mnif"`` and nothing else (so ``rho = "bounds"``, ``epsilon = "auto"``, ``Rinv =
"inertia"`` and the inertia-weighted layer), a ±20 % box on every link's mass and inertia; 10 s at
1 kHz. Joints that do not move the frame (another arm, a head) are locked at 0. With
``--metric euclidean`` the paper's Euclidean layer is used instead, for comparison.

Run:  python examples/arms_without_tuning.py [--metric inertia|euclidean] [--arms xarm7 z1 ...]
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from constrained_control import load_robot
from constrained_control.experiment import build_experiment
from constrained_control.outputs import compute_metrics
from constrained_control.scenario import Scenario

#: name: (constrained frame, q0 of the joints that move it)
ARMS: dict[str, tuple[str, list[float]]] = {
    "xarm7": ("link_eef", [0.0, 0.3, 0.0, 1.2, 0.0, 0.9, 0.0]),
    "panda": ("panda_hand", [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]),
    "baxter": ("left_hand_link", [0.0, -0.55, 0.0, 1.2, 0.0, 0.9, 0.0]),
    "z1": ("link06", [0.0, 1.0, -1.0, 0.3, 0.0, 0.0]),
    "ur10": ("tool0", [0.0, -1.2, 1.5, -1.9, -1.57, 0.0]),
    "so101": ("gripper_frame_link", [0.0, -0.8, 0.8, 0.6, 0.0]),
}


def recipe(name: str, metric: str | None, feedforward: str | None = None) -> dict[str, Any]:
    """The README's spec for arm ``name`` (a dict, as a TOML file would give)."""
    frame, q_arm = ARMS[name]
    model = load_robot(example=name).model
    fid = model.getFrameId(frame)
    if fid >= model.nframes:
        raise SystemExit(f"{name}: no frame {frame!r}")
    support = set(model.supports[model.frames[fid].parentJoint]) - {0}
    moving = [j for j in range(1, model.njoints) if j in support]
    locked = [model.names[j] for j in range(1, model.njoints) if j not in support]
    if len(moving) != len(q_arm):
        raise SystemExit(f"{name}: {len(moving)} joints move {frame}, q0 has {len(q_arm)}")
    q = pin.neutral(model)
    for j, value in zip(moving, q_arm, strict=True):
        q[model.joints[j].idx_q] = value
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    h = float(data.oMf[fid].translation[2])
    spec: dict[str, Any] = {
        "name": f"{name}_table",
        "robot": {"example": name},
        "constraint": [
            {"frame": frame, "surface": "plane", "point": [0.0, 0.0, h], "normal": [0, 0, 1.0]}
        ],
        "initial": {"q": q_arm},
        "trajectory": {"kind": "sine", "amplitude": 0.2, "omega": 1.0, "force": 10.0},
        "controller": {"kind": "mnif"},
        "plant": {"mass_scale": [0.8, 1.2], "inertia_scale": [0.8, 1.2]},
    }
    if locked:
        spec["robot"]["locked_joints"] = locked
    if metric is not None:
        spec["controller"]["robust"] = {"metric": metric}
    if feedforward is not None:
        spec["controller"]["force_feedforward"] = feedforward
    return spec


def measure(name: str, metric: str | None, feedforward: str | None = None) -> str:
    """One markdown row: arm, frame, h, p, λmin(M2*), ε, status, errors, torque peak."""
    spec = recipe(name, metric, feedforward)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        exp = build_experiment(Scenario.from_dict(spec, base_dir=Path.cwd()))
        result = exp.run()
    m = compute_metrics(result, exp.scenario.robot.joint_names)
    auto = exp.description.get("layer_auto", {})
    light = auto.get("light_coordinates")
    lam = f"{auto.get('lambda_min_M2', float('nan')):.2g}" + (
        f" ({', '.join(light)})" if light else ""
    )
    n_warn = sum(1 for w in caught if "too light" in str(w.message))
    h = spec["constraint"][0]["point"][2]
    peak = max(m["torque_peak"].values())
    return (
        f"| {name} | `{spec['constraint'][0]['frame']}`, {h:.2f} m | {exp.controller.gains.p} "
        f"| {lam}{' warned' if n_warn else ''} | {auto.get('metric', '-')} "
        f"| {exp.controller.robust.epsilon:.3g} | {m['status']} "
        f"| {m['position_error_rms']:.2g} / {m['position_error_final']:.2g} rad "
        f"| {m['force_error_final']:.2g} N | {peak:.3g} N m |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--metric", choices=("inertia", "euclidean"), default=None,
        help="the layer's metric (default: the spec's default, inertia)",
    )  # fmt: skip
    parser.add_argument(
        "--feedforward", choices=("commanded", "desired"), default=None,
        help="the force feed-forward (default: the spec's default, commanded)",
    )  # fmt: skip
    parser.add_argument("--arms", nargs="*", default=list(ARMS), choices=list(ARMS))
    args = parser.parse_args()
    np.set_printoptions(precision=3)
    print(
        "| arm | frame, h | p | λmin(M2*) [kg m²] | metric | auto ε | status "
        "| position error RMS / last 20 % | force error, last 20 % | torque peak |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in args.arms:
        print(measure(name, args.metric, args.feedforward), flush=True)


if __name__ == "__main__":
    main()
