"""``constrained-control simulate`` as a subprocess: a run writes metrics.json, log.npz, the
paper's figures and plant.urdf; a run that diverges still writes them and exits 2 with one
``error: ...`` line; a bad spec value exits 2 naming the key; never a traceback."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from constrained_control.outputs import load_run

from conftest import stderr_lines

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
    # the constant layer never chatters: neither predicted nor seen, said in words
    for key in ("chattering_predicted_s", "chattering_onset_s"):
        assert re.search(rf"(?m)^\s+{key}\s+never$", stdout), (key, stdout)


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
    lines = stderr_lines(res.stderr)
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("error: ")
    assert "epsilon" in lines[0]
    assert "[controller.robust]" in lines[0]
    assert not out.exists()


# ------------------------------------------------- the output folder: checked, locked, whole


def simulate_popen(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "constrained_control.cli", "simulate", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
    )


#: A run that would take minutes to simulate: a refusal that returns at all came before it.
LONG = ("--duration", "2000", "--quiet")


def assert_refused(res: subprocess.CompletedProcess[str], words: str) -> str:
    """Exit 2, exactly one stderr line, an error naming ``words``, and no run started."""
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = stderr_lines(res.stderr)
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert words in lines[0], lines[0]
    assert "simulating" not in res.stderr and res.stdout == ""
    return lines[0]


def test_out_that_is_a_file_is_refused_before_simulating(tmp_path: Path) -> None:
    target = tmp_path / "afile"
    target.write_text("keep me")
    res = simulate(str(PAPER), "--out", str(target), *LONG, timeout=60)
    assert_refused(res, "is a file, not a folder")
    assert target.read_text() == "keep me"
    res = simulate(str(PAPER), "--out", str(target / "run"), *LONG, timeout=60)
    assert_refused(res, "is a file, not a folder")


def test_out_with_a_too_long_name_is_refused_and_echoed_bounded(tmp_path: Path) -> None:
    name = "n" * 5000
    res = simulate(str(PAPER), "--out", str(tmp_path / name), *LONG, timeout=60)
    line = assert_refused(res, "the file system allows 255 per name")
    assert name not in line and len(line) < 450, len(line)  # the echo is about 200 characters


def test_read_only_out_is_refused_before_simulating(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    if os.geteuid() == 0:  # root writes anywhere a mode allows: make the folder immutable
        made = subprocess.run(["chattr", "+i", str(ro)], capture_output=True, check=False)
        if made.returncode != 0:
            pytest.skip(f"running as root and chattr +i failed: {made.stderr!r}")
    else:
        ro.chmod(0o555)
    try:
        res = simulate(str(PAPER), "--out", str(ro), *LONG, timeout=60)
        assert_refused(res, "is not writable")
        res = simulate(str(PAPER), "--out", str(ro / "run"), *LONG, timeout=60)
        assert_refused(res, f"cannot be created: {ro} is not writable")
    finally:
        if os.geteuid() == 0:
            subprocess.run(["chattr", "-i", str(ro)], check=False)
        ro.chmod(0o755)
    assert list(ro.iterdir()) == []


def test_unbounded_runs_are_refused_before_they_start(tmp_path: Path) -> None:
    out = tmp_path / "out"
    res = simulate(str(PAPER), "--out", str(out), "--duration", "1e9", timeout=60)
    assert_refused(res, "1e+12 ticks, a log of 128 TB")
    spec = modified_paper(tmp_path, r"(?m)^substeps = 1$", "substeps = 10000000")
    res = simulate(str(spec), "--out", str(out), timeout=60)
    assert_refused(res, "4e+11 RK4 stages")
    assert not out.exists()


def _wait_for(predicate: Any, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)


def test_second_run_into_a_folder_is_refused_first_intact(tmp_path: Path) -> None:
    out = tmp_path / "shared"
    first = simulate_popen(str(PAPER), "--out", str(out), "--duration", "3", "--quiet")
    try:
        lock = out / ".lock"
        _wait_for(lambda: lock.exists() and lock.read_text().strip() == str(first.pid))
        first.send_signal(signal.SIGSTOP)  # hold it mid-run, lock taken
        second = simulate(str(PAPER), "--out", str(out), "--duration", "0.2", "--quiet")
        line = assert_refused(second, f"another run (pid {first.pid}) is writing into it")
        assert "give another --out" in line
    finally:
        first.send_signal(signal.SIGCONT)
        _, stderr = first.communicate(timeout=120)
    assert first.returncode == 0, stderr
    run = load_run(out)
    assert run.status == "ok" and run.log["t"].shape == (3000,)


@pytest.fixture(scope="module")
def two_tick_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shortest run allowed: 2 ticks, every file written (figures of two points)."""
    out = tmp_path_factory.mktemp("two_ticks") / "run"
    res = simulate(str(PAPER), "--out", str(out), "--duration", "0.002", "--seed", "7", "--quiet")
    assert res.returncode == 0, res.stderr
    return out


def test_two_tick_run_writes_everything(two_tick_run: Path) -> None:
    run = load_run(two_tick_run)
    assert run.status == "ok" and run.log["t"].shape == (2,)
    assert run.metrics["warnings"] == []
    figs = sorted(n for n in run.files if n.startswith("fig"))
    assert len(figs) == 5 and "replay.html" in run.files and "plant.urdf" in run.files


def _kill_while_writing(base: Path, out: Path, sig: int, delay: float) -> tuple[int, str]:
    """Copy ``base`` to ``out``, start a new run into it, send ``sig`` ``delay`` s after its
    staging folder appears; return the exit code and stderr."""
    shutil.copytree(base, out)
    (out / "fig9_stale.png").write_bytes(b"an earlier version's figure")
    proc = simulate_popen(str(PAPER), "--out", str(out), "--duration", "0.3", "--quiet")
    try:
        _wait_for(lambda: any(p.name.startswith(".staging-") for p in out.iterdir()))
        time.sleep(delay)
        proc.send_signal(sig)
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "Traceback" not in stderr, stderr
    return proc.returncode, stderr


def test_signals_while_writing_leave_one_complete_run_with_its_true_status(
    two_tick_run: Path, tmp_path: Path
) -> None:
    """SIGKILL and SIGTERM at seeded moments while the outputs are written: the folder holds
    the previous complete run or the new complete one (load_run), and the status is true."""
    rng = np.random.default_rng(10)
    # writing takes 0.75-1.1 s here (measured from the staging folder to metrics.json)
    trials = [(signal.SIGKILL, d) for d in rng.uniform(0.0, 0.5, 2)]
    trials += [(signal.SIGTERM, d) for d in rng.uniform(0.0, 0.5, 2)]
    base_metrics = load_run(two_tick_run).metrics
    outs = [tmp_path / f"trial{i}" for i in range(len(trials))]
    with ThreadPoolExecutor(max_workers=2) as pool:  # two at a time: the test's wall time
        results = list(
            pool.map(lambda i: _kill_while_writing(two_tick_run, outs[i], *trials[i]), range(4))
        )
    outcomes = []
    for (sig, _), out, (code, stderr) in zip(trials, outs, results, strict=True):
        run = load_run(out)
        previous = run.metrics == base_metrics
        if previous:  # killed before the switch-over: the earlier run, untouched
            assert sig == signal.SIGKILL and code == -signal.SIGKILL
            assert (out / "fig9_stale.png").exists()
        else:  # the new run, complete, stale figures gone
            assert run.log["t"].shape == (300,)
            assert not (out / "fig9_stale.png").exists()
            if code == 130:
                assert sig == signal.SIGTERM
                assert run.status == "interrupted", run.metrics
                assert "SIGTERM received while writing the outputs" in run.metrics["reason"]
                assert error_lines(stderr)[-1].startswith("error: interrupted: SIGTERM")
            else:  # the signal came after the commit (SIGTERM while Python shuts down: -15)
                assert run.status == "ok", (code, run.metrics)
                assert code in (0, -sig), code
        outcomes.append((sig, code, run.status, previous))
    # the signals did land while writing: a killed writer, an interrupted one
    assert any(s == signal.SIGKILL and c == -9 for s, c, _, _ in outcomes), outcomes
    assert any(s == signal.SIGTERM and st == "interrupted" for s, _, st, _ in outcomes), outcomes


def replay(folder: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "constrained_control.cli", "replay", str(folder), "--seconds", "0"],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=60,
        check=False,
    )


def test_replay_of_a_damaged_folder_is_one_line(two_tick_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "damaged"
    shutil.copytree(two_tick_run, out)
    res = replay(out)
    assert res.returncode == 0 and "replay viewer: http://127.0.0.1:" in res.stderr, res.stderr
    data = (out / "log.npz").read_bytes()
    (out / "log.npz").write_bytes(data[:100])
    res = replay(out)
    assert res.returncode == 2, res.stderr
    assert stderr_lines(res.stderr) == [
        f"error: {out}: log.npz is 100 bytes but metrics.json lists {len(data)} (truncated or "
        "replaced); rerun simulate"
    ]


def test_huge_force_is_written_with_warnings_not_a_crash(tmp_path: Path) -> None:
    spec = modified_paper(tmp_path, r"(?m)^force = 10\.0", "force = 1e300")
    out = tmp_path / "out"
    res = simulate(str(spec), "--out", str(out), "--duration", "0.2", "--quiet")
    assert res.returncode == 2, res.stderr  # the run diverges at once: |tau| ~ 1e300
    assert "diverged" in error_lines(res.stderr)[-1]
    run = load_run(out)
    assert run.status == "diverged"
    assert {"replay.html", "plant.urdf", "log.npz"} <= set(run.files)
    assert len([n for n in run.files if n.startswith("fig")]) == 5
    assert any("non-finite values written as null" in w for w in run.metrics["warnings"])

    def refuse(name: str) -> None:
        raise AssertionError(name)

    json.loads((out / "metrics.json").read_text(), parse_constant=refuse)


def test_simulate_names_the_constraint_rows_in_the_force_figure(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The CLI passes ConstraintSet.row_labels to the figures (in-process, figures captured)."""
    import constrained_control.outputs.writer as writer
    from constrained_control.cli import main

    seen: list[object] = []

    def capture(log, joint_names, position_names, title="", row_labels=None, *, row_units=None):
        seen.append((row_labels, row_units))
        return []

    monkeypatch.setattr(writer, "figure_writers", capture)
    args = ["simulate", str(CONSTANT), "--out", str(tmp_path), "--duration", "0.05", "--quiet"]
    code = main(args)
    assert code == 0
    assert seen == [(["tip: cylinder"], ["N"])]


def test_simulate_with_a_tool_axis_reports_moments_apart(tmp_path: Path) -> None:
    """The shipped Panda wipe with the hand's z axis held normal to the table (3 rows): the run
    writes the axis rows' errors as moments [N m], the force error over the plane's row alone
    (both against the log), and the tool-axis angle as the task orientation error."""
    from constrained_control.cli import main

    text = (REPO / "robots" / "panda_wipe.toml").read_text(encoding="utf-8")
    text, n = re.subn(r"(?m)^normal = \[0.0, 0.0, 1.0\]$", "\\g<0>\naxis = [0.0, 0.0, 1.0]", text)
    assert n == 1
    spec = tmp_path / "wipe_axis.toml"
    spec.write_text(text, encoding="utf-8")
    out = tmp_path / "run"
    assert main(["simulate", str(spec), "--out", str(out), "--duration", "0.05", "--quiet"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    log = load_log(out / "log.npz")
    err = log["lam"] - log["lam_d"]
    assert err.shape[1] == 3
    fin = slice(int(np.floor(0.8 * err.shape[0])), err.shape[0])
    assert metrics["force_error_final"] == pytest.approx(np.abs(err[fin, 0]).max(), rel=1e-12)
    moment = np.linalg.norm(err[:, 1:], axis=1)
    assert metrics["moment_error_final"] == pytest.approx(moment[fin].max(), rel=1e-12)
    assert metrics["moment_error_rms"] == pytest.approx(np.sqrt(np.mean(moment**2)), rel=1e-12)
    assert 0.0 <= metrics["task_orientation_error_max"] < 1e-3  # held along the normal
