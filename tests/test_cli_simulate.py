"""``constrained-control simulate`` as a subprocess: a run writes metrics.json, log.npz, the
paper's figures and plant.urdf; a run that diverges still writes them and exits 2 with one
``error: ...`` line; a bad spec value exits 2 naming the key; never a traceback."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "robots" / "two_link" / "paper.toml"
CONSTANT = REPO / "robots" / "two_link" / "paper_constant_layer.toml"
TWO_LINK_URDF = REPO / "robots" / "two_link" / "two_link.urdf"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

METRIC_KEYS = {
    "status",
    "position_error_rms",
    "position_error_final",
    "force_error_rms",
    "force_error_final",
    "constraint_violation_max",
    "torque_peak",
    "torque_total_variation",
    "sim_time_s",
    "wall_time_s",
}
LOG_KEYS = ("t", "q", "v", "x2", "x2d", "lam", "lam_d", "tau", "phi", "V")


def simulate(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    res = subprocess.run(
        [sys.executable, "-m", "constrained_control.cli", "simulate", *args],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=timeout,
        check=False,
    )
    assert "Traceback" not in res.stderr, res.stderr
    return res


def error_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("error: ")]


def load_log(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def modified_paper(tmp_path: Path, pattern: str, replacement: str) -> Path:
    """paper.toml with the URDF path made absolute and one value replaced, in tmp_path."""
    text = PAPER.read_text(encoding="utf-8")
    text, n_urdf = re.subn(r'(?m)^urdf = "two_link.urdf"', f'urdf = "{TWO_LINK_URDF}"', text)
    text, n_value = re.subn(pattern, replacement, text)
    assert n_urdf == 1 and n_value == 1
    path = tmp_path / "spec.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def constant_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, str]:
    out = tmp_path_factory.mktemp("constant") / "run"
    res = simulate(str(CONSTANT.relative_to(REPO)), "--out", str(out), "--duration", "2", "--quiet")
    assert res.returncode == 0, res.stderr
    assert error_lines(res.stderr) == []
    return out, res.stdout, res.stderr


def test_simulate_prints_metrics_table(constant_run: tuple[Path, str, str]) -> None:
    _, stdout, _ = constant_run
    for key in (
        "status",
        "position_error_final",
        "force_error_final",
        "constraint_violation_max",
        "torque_peak",
        "wall_time_s",
    ):
        assert re.search(rf"(?m)^\s+{key}\s+\S", stdout), (key, stdout)
    assert re.search(r"(?m)^\s+status\s+ok\b", stdout), stdout
    value = re.search(r"(?m)^\s+position_error_final\s+(\S+) rad", stdout)
    assert value and float(value.group(1)) <= 1e-3  # measured 3.0e-4 rad


def test_simulate_writes_metrics_json(constant_run: tuple[Path, str, str]) -> None:
    out, _, _ = constant_run
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics.keys() >= METRIC_KEYS
    assert metrics["status"] == "ok"
    assert set(metrics["torque_peak"]) == {"shoulder", "elbow"}
    assert set(metrics["torque_total_variation"]) == {"shoulder", "elbow"}
    assert all(v > 0 for v in metrics["torque_peak"].values())
    assert metrics["sim_time_s"] == pytest.approx(2.0)
    assert metrics["wall_time_s"] > 0
    # measured over 2 s: 3.0e-4 rad, 0.094 N, drift 2.2e-16 m
    assert metrics["position_error_final"] <= 1e-3
    assert metrics["force_error_final"] <= 0.2
    assert metrics["constraint_violation_max"] <= 1e-9


def test_simulate_writes_log_figures_and_plant(constant_run: tuple[Path, str, str]) -> None:
    out, _, _ = constant_run
    log = load_log(out / "log.npz")
    assert set(LOG_KEYS) <= log.keys()
    n = log["t"].shape[0]
    assert n == 2000
    for key in LOG_KEYS:
        assert log[key].shape[0] == n, key
        assert np.all(np.isfinite(log[key])), key
    assert log["q"].shape == (n, 2) and log["tau"].shape == (n, 2)
    assert log["x2"].shape == (n, 1) and log["lam"].shape == (n, 1)
    for k in range(2, 7):
        figs = sorted(out.glob(f"fig{k}*.png"))
        assert len(figs) == 1, (k, figs)
        data = figs[0].read_bytes()
        assert len(data) > 1000 and data.startswith(PNG_SIGNATURE), figs[0]
    urdf = (out / "plant.urdf").read_text()
    assert "<robot" in urdf and "shoulder" in urdf and "elbow" in urdf


@pytest.mark.parametrize("controller", ["optimal", "computed_torque"])
def test_simulate_other_controllers(controller: str, tmp_path: Path) -> None:
    res = simulate(
        str(CONSTANT),
        "--out",
        str(tmp_path),
        "--duration",
        "1",
        "--quiet",
        "--controller",
        controller,
    )
    assert res.returncode == 0, res.stderr
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["status"] == "ok"
    assert metrics["run"]["controller"] == controller
    # measured over 1 s: optimal 1.3e-2 rad, computed_torque 1.4e-2 rad
    assert metrics["position_error_final"] <= 0.05
    assert (tmp_path / "log.npz").is_file()


def test_simulate_diverging_run_exits_2_and_writes_results(tmp_path: Path) -> None:
    spec = modified_paper(tmp_path, r"(?m)^Rinv = 20\.0", "Rinv = 1e6")
    out = tmp_path / "out"
    res = simulate(str(spec), "--out", str(out), "--quiet")
    assert res.returncode == 2, (res.stdout, res.stderr)
    errors = error_lines(res.stderr)
    assert len(errors) == 1, res.stderr
    assert "diverged" in errors[0]
    assert re.search(r"t = \d+\.\d+ s", errors[0]), errors[0]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "diverged"
    assert metrics["reason"] and metrics["reason"] in errors[0]
    log = load_log(out / "log.npz")
    n = log["t"].shape[0]
    assert n >= 1
    for key in LOG_KEYS:
        assert log[key].shape[0] == n, key
    assert metrics["steps"] == n


def test_simulate_bad_spec_value_exits_2_naming_it(tmp_path: Path) -> None:
    spec = modified_paper(tmp_path, r"(?m)^epsilon = 0\.1", "epsilon = -1")
    out = tmp_path / "out"
    res = simulate(str(spec), "--out", str(out), "--quiet")
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("error: ")
    assert "epsilon" in lines[0]
    assert "[controller.robust]" in lines[0]
    assert not out.exists()


def test_simulate_names_the_constraint_rows_in_the_force_figure(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The CLI passes ConstraintSet.row_labels to the figures (in-process, figures captured)."""
    import constrained_control.outputs as outputs
    from constrained_control.cli import main

    seen: list[object] = []

    def capture(out_dir, log, joint_names, position_names, title="", row_labels=None):
        seen.append(row_labels)
        return []

    monkeypatch.setattr(outputs, "write_figures", capture)
    args = ["simulate", str(CONSTANT), "--out", str(tmp_path), "--duration", "0.05", "--quiet"]
    code = main(args)
    assert code == 0
    assert seen == [["tip:cylinder"]]
