"""The examples run as a user runs them, and what they write is held to the geometry."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pinocchio as pin

from constrained_control import load_robot
from constrained_control.outputs import load_run

from conftest import EXAMPLES, ROOT


def run_example(name: str, *args: str) -> subprocess.CompletedProcess[str]:
    """``python examples/<name> ARGS`` from the repository root, as a user runs it; it must exit
    0 (its stderr tail is the message otherwise)."""
    res = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    return res


def test_custom_surface_example_holds_the_tool_on_the_ellipsoid(tmp_path):
    """``python examples/custom_surface.py --out DIR`` writes a normal run folder, and the
    logged configurations put tool0 on the ellipsoid: f = Σ((p − c)ᵢ/aᵢ)² − 1 evaluated on the
    nominal UR5 (not the perturbed plant.urdf, whose kinematics are the same) is ≤ 1e-9."""
    out = tmp_path / "ellipsoid"
    run_example("custom_surface.py", "--out", str(out), "--duration", "1")
    run = load_run(out)  # complete and intact: every file matches the manifest
    for name in ("metrics.json", "log.npz", "plant.urdf", "replay.html"):
        assert name in run.files, sorted(run.files)
    assert run.metrics["status"] == "ok", run.metrics
    q = np.load(out / "log.npz")["q"]
    assert q.shape[0] >= 999 and np.all(np.isfinite(q))

    robot = load_robot(example="ur5")
    model = robot.model
    data = model.createData()
    fid = model.getFrameId("tool0")
    c = np.array([0.35, 0.10, 0.30])
    a = np.array([0.30, 0.25, 0.20])
    f = np.empty(q.shape[0])
    for k, qk in enumerate(q):
        pin.framesForwardKinematics(model, data, qk)
        d = (data.oMf[fid].translation - c) / a
        f[k] = d @ d - 1.0
    assert np.max(np.abs(f)) <= 1e-9, np.max(np.abs(f))
    # The tool moved along the surface (the check is not passed by standing still).
    assert np.ptp(q, axis=0).max() > 0.05


def test_arms_without_tuning_runs_the_readme_recipe():
    """``python examples/arms_without_tuning.py --arms z1 so101`` prints the README table's rows:
    the recipe's spec on arms no test was tuned for, ok with the defaults (the inertia-weighted
    layer, the commanded feed-forward), with errors well inside the default tolerance."""
    res = run_example("arms_without_tuning.py", "--arms", "z1", "so101")
    rows = [line for line in res.stdout.splitlines() if line.startswith(("| z1", "| so101"))]
    assert len(rows) == 2, res.stdout
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[4] == "inertia" and cells[6] == "ok", row
        final = float(cells[7].split("/")[1].split()[0])
        assert final < 0.01, row  # rad, against the 0.05 rad tolerance
