"""The run folder (outputs/rundir.py, outputs/__init__.py, outputs/budget.py): pre-flight checks,
the lock, the staged switch-over that a kill at any moment cannot turn into a mix of two runs,
load_run's verdicts on damaged folders, the bounds on a run's size, and metrics that stay valid
JSON for a run that blew up."""

from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import shutil
import signal
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from constrained_control.errors import (
    DamagedRun,
    InvalidArgument,
    OutputError,
    OutputLocked,
    RunSizeError,
)
from constrained_control.outputs import (
    RunDirectory,
    check_out_dir,
    check_run_budget,
    load_run,
    write_run,
)
from constrained_control.outputs import rundir as rundir_module
from constrained_control.outputs.budget import MAX_LOG_BYTES, MAX_RK_STAGES, log_columns
from constrained_control.outputs.metrics import json_safe
from constrained_control.outputs.rundir import LOCK_NAME, PENDING_NAME, STAGING_PREFIX
from constrained_control.simulation.simulate import SimulationResult

JOINTS = ["shoulder", "elbow"]
POSITIONS = ["shoulder"]


def fake_result(n: int = 20, seed: int = 0, status: str = "ok", scale: float = 1.0):
    """A SimulationResult with a log of the simulate loop's shapes (nv = 2, p = 1, m = 1)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    log = {
        "t": t,
        "q": rng.normal(size=(n, 2)),
        "v": rng.normal(size=(n, 2)),
        "tau": scale * rng.normal(size=(n, 2)),
        "x2": rng.normal(size=(n, 1)),
        "x2d": rng.normal(size=(n, 1)),
        "lam": scale * rng.normal(size=(n, 1)),
        "lam_d": np.full((n, 1), 10.0),
        "phi": np.zeros((n, 1)),
        "V": rng.random(n),
        "rho": np.full(n, 11.0),
        "width": np.full(n, 0.1),
        "drift": np.zeros(n),
    }
    return SimulationResult(status, "" if status == "ok" else "because", log, None, 0.01)


def small_file(text: str) -> Callable[[Path], None]:
    def write(path: Path) -> None:
        path.write_bytes(text.encode() * 50)

    return write


def write_fake(
    out: Path | RunDirectory, tag: str, extra: dict[str, str] | None = None, **kw: Any
) -> dict[str, Any]:
    """A run identified by ``tag`` (in metrics.json's run.tag), with small extra files."""
    files = {name: small_file(f"{tag}:{name}") for name in (extra or {"replay.html": ""})}
    return write_run(
        out,
        fake_result(seed=len(tag)),
        joint_names=JOINTS,
        position_names=POSITIONS,
        plant_urdf=f"<robot name='{tag}'/>",
        description={"tag": tag},
        figures=kw.pop("figures", False),
        extra_files=files,
        **kw,
    )


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write_record(folder: Path, metrics: dict[str, Any]) -> None:
    """Write ``metrics.json`` as a writer that recomputes its own sha256 would (a careful
    tamperer): the damage must then be found by what load_run checks of the content."""
    out = {k: v for k, v in metrics.items() if k != "metrics_sha256"}
    out["metrics_sha256"] = "0" * 64
    text = json.dumps(out, indent=2) + "\n"
    digest = hashlib.sha256(text.encode()).hexdigest()
    (folder / "metrics.json").write_text(text.replace("0" * 64, digest))


def tamper_log(folder: Path, edit: Callable[[dict[str, Any], dict[str, Any]], None]) -> None:
    """Rewrite log.npz through ``edit(arrays, meta)``, with a manifest and a record to match."""
    with np.load(folder / "log.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("meta")))
    edit(arrays, meta)
    if meta is not None:
        arrays["meta"] = np.array(json.dumps(meta))
    with open(folder / "log.npz", "wb") as f:
        np.savez(f, **arrays)
    m = json.loads((folder / "metrics.json").read_text())
    data = (folder / "log.npz").read_bytes()
    m["files"]["log.npz"] = {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    write_record(folder, m)


def naive_view_consistent(folder: Path) -> bool:
    """What a reader of folder/metrics.json alone sees: no metrics.json, or every file its
    manifest lists present in the folder with the listed sha256."""
    target = folder / "metrics.json"
    if not target.exists():
        return True
    files = json.loads(target.read_text())["files"]
    return all(
        (folder / n).is_file() and sha256(folder / n) == e["sha256"] for n, e in files.items()
    )


# ------------------------------------------------------------------ writing and reading back


def test_write_run_then_load_run_round_trip(tmp_path: Path) -> None:
    out = tmp_path / "run"
    metrics = write_fake(out, "A", figures=True)
    run = load_run(out)
    assert run.status == "ok" and run.metrics["run"]["tag"] == "A"
    assert run.metrics == metrics
    # the manifest lists every file but metrics.json, with the true sizes and hashes
    names = {p.name for p in out.iterdir() if not p.name.startswith(".")}
    assert set(metrics["files"]) | {"metrics.json"} == names
    for name, entry in metrics["files"].items():
        assert entry["bytes"] == (out / name).stat().st_size
        assert entry["sha256"] == sha256(out / name)
    assert {f"fig{k}" for k in range(2, 7)} <= {n.split("_")[0] for n in names}
    np.testing.assert_array_equal(run.log["tau"], fake_result(seed=1).log["tau"])
    assert run.meta["joint_names"] == JOINTS and run.meta["simulation_status"] == "ok"
    # nothing of the transaction is left behind but the lock
    assert {p.name for p in out.iterdir() if p.name.startswith(".")} == {LOCK_NAME}


def test_figure_names_fit_the_file_system_in_bytes(tmp_path: Path) -> None:
    """A joint name of 90 CJK characters (270 bytes, under the 200-character limit) made a
    figure name over 255 bytes: the run was lost (exit 2, nothing written). Names are now cut
    by bytes, whole characters kept."""
    joint = "关节" * 45
    out = tmp_path / "run"
    metrics = write_run(
        out,
        fake_result(),
        joint_names=[joint, "elbow"],
        position_names=[joint],
        figures=True,
    )
    names = [n for n in metrics["files"] if n.startswith("fig5_")]
    assert len(names) == 1 and metrics["warnings"] == []
    assert len(names[0].encode()) <= 255 and names[0].startswith("fig5_torque_关节")
    assert load_run(out).status == "ok"
    from constrained_control.outputs.plots import FIGURE_KIND_BYTES, figure_name

    for kind in ("é" * 300, "关" * 80, "a" * 300, "x"):
        name = figure_name(7, kind)
        body = name[len("fig7_") : -len(".png")]
        assert len(body.encode()) <= FIGURE_KIND_BYTES and body == kind[: len(body)]


def test_names_with_dollars_are_drawn_literally_not_as_mathtext(tmp_path: Path) -> None:
    """``$…$`` in the spec's name or a joint's was parsed as mathtext; one that does not parse
    skipped every figure. Now all are drawn, with the dollars as written."""
    out = tmp_path / "run"
    metrics = write_run(
        out,
        fake_result(),
        joint_names=["$\\frac{x$", "$e$"],
        position_names=["$\\frac{x$"],
        title="costs $5 and $\\sqrt{",
        row_labels=["tip: $\\alpha"],
        figures=True,
    )
    assert metrics["warnings"] == []
    assert {n for n in metrics["files"] if n.startswith("fig")} == {
        "fig2_trajectory.png",
        "fig3_position_error.png",
        "fig4_force_error.png",
        "fig5_torque___frac_x_.png",
        "fig6_torque__e_.png",
    }
    from constrained_control.outputs.plots import build_figures

    figs = build_figures(fake_result().log, ["$e$", "b"], ["$e$"], title="$5", row_labels=["$x$"])
    fig = figs["fig5_torque__e_.png"]
    fig.canvas.draw()
    (title,) = [ax.title for ax in fig.axes]
    assert title.get_text() == "Torque applied to joint 1 (\\$e\\$) — \\$5"
    # drawn as text, the dollars as written (not mathtext)
    assert title._preprocess_math(title.get_text()) == (
        "Torque applied to joint 1 ($e$) — $5",
        False,
    )


def test_rerun_removes_stale_files_keeps_others(tmp_path: Path) -> None:
    out = tmp_path / "run"
    write_fake(out, "A", {"replay.html": "", "fig9_old.png": "", "fig7_torque_x.png": ""})
    (out / "notes.txt").write_text("mine")
    (out / "fig8_legacy.png").write_bytes(b"an earlier version's figure")
    write_fake(out, "B", {"replay.html": ""})
    run = load_run(out)
    assert run.metrics["run"]["tag"] == "B"
    left = {p.name for p in out.iterdir() if not p.name.startswith(".")}
    assert left == {"metrics.json", "log.npz", "plant.urdf", "replay.html", "notes.txt"}
    assert (out / "notes.txt").read_text() == "mine"


def test_planted_symlinks_are_replaced_not_followed(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    targets = {}
    for name in ("metrics.json", "log.npz", "fig2_trajectory.png", "fig9_old.png"):
        target = tmp_path / f"precious-{name}"
        target.write_text(f"do not touch {name}")
        (out / name).symlink_to(target)
        targets[name] = target
    pending_target = tmp_path / "precious-dir"
    pending_target.mkdir()
    (pending_target / "keep").write_text("x")
    (out / PENDING_NAME).symlink_to(pending_target)
    write_fake(out, "A", figures=True)
    for name, target in targets.items():
        assert target.read_text() == f"do not touch {name}"
        assert not (out / name).is_symlink()
    assert not (out / "fig9_old.png").exists()
    assert (pending_target / "keep").read_text() == "x"
    assert load_run(out).metrics["run"]["tag"] == "A"


def test_lock_link_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (tmp_path / "elsewhere").write_text("x")
    (out / LOCK_NAME).symlink_to(tmp_path / "elsewhere")
    with pytest.raises(OutputError, match="symbolic link"):
        RunDirectory.open(out)
    assert (tmp_path / "elsewhere").read_text() == "x"


def test_second_writer_is_refused_naming_the_holder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(rundir_module, "_LOCK_PATIENCE", 0.1)
    out = tmp_path / "run"
    write_fake(out, "A")
    with RunDirectory.open(out) as held:
        with pytest.raises(OutputLocked) as info:
            write_fake(out, "B")
        assert info.value.pid == os.getpid()
        assert f"pid {os.getpid()}" in str(info.value)
        with pytest.raises(DamagedRun, match="still being written"):
            load_run(out)
        write_fake(held, "C")  # the holder itself writes
    assert load_run(out).metrics["run"]["tag"] == "C"
    write_fake(out, "D")  # released
    assert load_run(out).metrics["run"]["tag"] == "D"


def test_lock_of_a_killed_holder_does_not_block(tmp_path: Path) -> None:
    out = tmp_path / "run"
    write_fake(out, "A")
    pid = os.fork()
    if pid == 0:  # the child takes the lock and dies without releasing it
        RunDirectory.open(out)
        os.kill(os.getpid(), signal.SIGKILL)
    os.waitpid(pid, 0)
    assert (out / LOCK_NAME).read_text().strip() == str(pid)
    write_fake(out, "B")
    assert load_run(out).metrics["run"]["tag"] == "B"


def test_interruption_while_writing_is_the_status(tmp_path: Path) -> None:
    out = tmp_path / "run"
    calls = []

    def interrupted() -> str | None:
        calls.append(1)
        return "SIGTERM received while writing the outputs" if len(calls) > 2 else None

    metrics = write_fake(
        out,
        "A",
        {"replay.html": "", "fig7_a.png": "", "fig8_b.png": ""},
        interrupted=interrupted,
    )
    run = load_run(out)
    assert run.status == "interrupted" == metrics["status"]
    assert "SIGTERM" in run.metrics["reason"]
    assert set(run.metrics["files"]) == {"log.npz", "plant.urdf", "replay.html", "fig7_a.png"}
    assert any("fig8_b.png" in w for w in run.metrics["warnings"])
    # a failed run keeps its status; the signal is added to its reason
    metrics = write_run(
        out,
        fake_result(status="diverged"),
        joint_names=JOINTS,
        position_names=POSITIONS,
        figures=False,
        interrupted=lambda: "SIGINT received while writing the outputs",
    )
    assert metrics["status"] == "diverged"
    assert metrics["reason"] == "because; then SIGINT received while writing the outputs"


def test_a_failing_figure_is_a_warning_not_a_lost_run(tmp_path: Path) -> None:
    def broken(path: Path) -> None:
        path.write_bytes(b"half a figure")
        raise np.linalg.LinAlgError("Eigenvalues did not converge")

    out = tmp_path / "run"
    metrics = write_run(
        out,
        fake_result(),
        joint_names=JOINTS,
        position_names=POSITIONS,
        figures=False,
        extra_files={"replay.html": broken},
    )
    assert metrics["warnings"] == [
        "replay.html not written: LinAlgError: Eigenvalues did not converge"
    ]
    assert not (out / "replay.html").exists()
    assert load_run(out).status == "ok"


def test_disk_full_while_writing_keeps_the_previous_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    write_fake(out, "A")

    def full(path: Path) -> None:
        path.write_bytes(b"x" * 100)
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(OutputError, match="No space left on device") as info:
        write_run(
            out,
            fake_result(),
            joint_names=JOINTS,
            position_names=POSITIONS,
            figures=False,
            extra_files={"replay.html": full},
        )
    assert "the folder keeps its previous run" in str(info.value)
    assert info.value.metrics is not None and info.value.metrics["status"] == "ok"
    assert load_run(out).metrics["run"]["tag"] == "A"
    assert not [p for p in out.iterdir() if p.name.startswith(STAGING_PREFIX)]


def test_metrics_of_a_blown_up_run_are_strict_json(tmp_path: Path) -> None:
    result = fake_result(n=3, scale=1e300)
    result.log["lam"][1, 0] = np.inf
    result.log["x2"][2, 0] = np.nan
    metrics = write_run(
        tmp_path / "run",
        result,
        joint_names=JOINTS,
        position_names=POSITIONS,
        figures=True,
    )

    def refuse(name: str) -> None:
        raise AssertionError(f"non-JSON constant {name}")

    text = (tmp_path / "run" / "metrics.json").read_text()
    parsed = json.loads(text, parse_constant=refuse)
    assert parsed["force_error_rms"] is None and parsed["position_error_rms"] is None
    assert any("non-finite" in w and "force_error_rms" in w for w in metrics["warnings"])
    figures = [n for n in metrics["files"] if n.startswith("fig")]
    assert len(figures) == 5, metrics["warnings"]  # drawn, with the non-finite points as gaps


def test_json_safe_names_every_non_finite_value() -> None:
    found: list[str] = []
    out = json_safe(
        {"a": np.float64(np.inf), "b": [1.0, np.nan], "c": {"d": np.int64(3)}, "e": True},
        found=found,
    )
    assert out == {"a": None, "b": [1.0, None], "c": {"d": 3}, "e": True}
    assert found == ["a", "b[1]"]


# ----------------------------------------------------------------- a kill at every moment


def _count_and_kill(kill_at: int | None, fn: Callable[[], None]) -> int:
    """In a forked child: run ``fn`` with every file-system mutation counted, SIGKILL the
    child just before mutation number ``kill_at``; return the count (or -9 when killed)."""
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        os.close(read)
        count = 0
        for name in ("open", "mkdir", "rename", "replace", "unlink", "rmdir", "fsync"):
            real = getattr(os, name)

            def counted(*a: Any, _real: Any = real, **k: Any) -> Any:
                nonlocal count
                if kill_at is not None and count == kill_at:
                    os.kill(os.getpid(), signal.SIGKILL)
                count += 1
                return _real(*a, **k)

            setattr(os, name, counted)
        try:
            fn()
        except BaseException:
            os._exit(3)
        os.write(write, str(count).encode())
        os._exit(0)
    os.close(write)
    with os.fdopen(read) as f:
        text = f.read()
    _, status = os.waitpid(pid, 0)
    if os.WIFSIGNALED(status):
        assert os.WTERMSIG(status) == signal.SIGKILL
        return -9
    assert os.WEXITSTATUS(status) == 0
    return int(text)


def test_sigkill_at_every_file_operation_leaves_one_complete_run(tmp_path: Path) -> None:
    """Run A is in the folder; run B (different files) is written by a child killed before
    its k-th file-system operation, for every k. After each kill: the folder reads as A or
    as B, complete (load_run, then again after the next writer cleaned up), and a reader of
    metrics.json alone never sees a mix."""
    base = tmp_path / "base"
    write_fake(base, "A", {"replay.html": "", "fig7_old.png": "", "fig8_old.png": ""})
    b_files = {"replay.html": "", "fig9_new.png": ""}

    def write_b(out: Path) -> Callable[[], None]:
        return lambda: write_fake(out, "B", b_files)

    probe = tmp_path / "probe"
    shutil.copytree(base, probe)
    total = _count_and_kill(None, write_b(probe))
    assert total > 20  # the transaction is many operations: each is a moment to kill
    seen = set()
    for k in range(total):
        out = tmp_path / f"k{k}"
        shutil.copytree(base, out)
        assert _count_and_kill(k, write_b(out)) == -9
        assert naive_view_consistent(out), k
        run = load_run(out)
        tag = run.metrics["run"]["tag"]
        seen.add(tag)
        expected = (
            {"log.npz", "plant.urdf", "replay.html", "fig7_old.png", "fig8_old.png"}
            if tag == "A"
            else {"log.npz", "plant.urdf", "replay.html", "fig9_new.png"}
        )
        assert set(run.metrics["files"]) == expected, k
        assert run.log["tau"].shape == (20, 2)
        visible = {p.name for p in out.iterdir() if not p.name.startswith(".")}
        assert visible == expected | {"metrics.json"}, (k, visible)
        # the next writer finds a clean folder
        with RunDirectory.open(out):
            hidden = {p.name for p in out.iterdir() if p.name.startswith(".")}
            assert hidden == {LOCK_NAME}, (k, hidden)
    assert seen == {"A", "B"}  # both outcomes happened: the kills spanned the commit


def test_load_run_reads_through_a_cut_switch_over_in_a_read_only_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Killed after the commit point: the new run waits in .pending. A reader that cannot
    finish the switch-over (read-only) still reads the new run, complete."""
    out = tmp_path / "run"
    write_fake(out, "A", {"replay.html": "", "fig7_old.png": ""})
    real = rundir_module.finish_switch_over
    monkeypatch.setattr(rundir_module, "finish_switch_over", lambda p: False)
    write_fake(out, "B", {"replay.html": ""})  # committed to .pending, not switched over
    monkeypatch.setattr(rundir_module, "finish_switch_over", real)
    assert (out / PENDING_NAME / "metrics.json").is_file()
    monkeypatch.setattr(rundir_module.os, "access", lambda *a, **k: False)
    run = load_run(out)
    assert run.metrics["run"]["tag"] == "B"
    assert run.files["log.npz"].parent.name == PENDING_NAME
    monkeypatch.undo()
    run = load_run(out)  # writable: the switch-over is finished
    assert run.metrics["run"]["tag"] == "B" and not (out / PENDING_NAME).exists()
    assert not (out / "fig7_old.png").exists()


# ---------------------------------------------------------------- load_run on damaged folders


@pytest.fixture
def good_run(tmp_path: Path) -> Path:
    out = tmp_path / "run"
    write_fake(out, "A")
    return out


def test_load_run_missing_metrics(good_run: Path) -> None:
    (good_run / "metrics.json").unlink()
    with pytest.raises(DamagedRun, match=re.escape("no metrics.json: not a finished run")) as info:
        load_run(good_run)
    assert info.value.name == "metrics.json"
    (good_run / f"{STAGING_PREFIX}123-abc").mkdir()
    with pytest.raises(DamagedRun, match="killed while writing"):
        load_run(good_run)


def test_load_run_truncated_log(good_run: Path) -> None:
    data = (good_run / "log.npz").read_bytes()
    (good_run / "log.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(DamagedRun, match=r"log.npz is \d+ bytes but metrics.json lists") as info:
        load_run(good_run)
    assert info.value.name == "log.npz"


def test_load_run_altered_file(good_run: Path) -> None:
    data = bytearray((good_run / "replay.html").read_bytes())
    data[0] ^= 1
    (good_run / "replay.html").write_bytes(bytes(data))
    with pytest.raises(DamagedRun, match=re.escape("replay.html does not match its sha256")):
        load_run(good_run)


def test_load_run_missing_file(good_run: Path) -> None:
    (good_run / "plant.urdf").unlink()
    with pytest.raises(DamagedRun, match=re.escape("plant.urdf is missing")):
        load_run(good_run)


@pytest.mark.parametrize(
    "edit",
    [
        lambda m: "{ not json",
        lambda m: json.dumps({k: v for k, v in m.items() if k != "files"}),
        lambda m: json.dumps(m | {"files": {"../../etc/passwd": m["files"]["log.npz"]}}),
        lambda m: json.dumps(m | {"files": {"log.npz": {"bytes": "12", "sha256": "x"}}}),
    ],
    ids=["not-json", "no-manifest", "bad-name", "bad-entry"],
)
def test_load_run_corrupted_manifest(good_run: Path, edit: Callable[[dict], str]) -> None:
    m = json.loads((good_run / "metrics.json").read_text())
    (good_run / "metrics.json").write_text(edit(m))
    with pytest.raises(
        DamagedRun, match=re.escape("metrics.json is not valid JSON with a file manifest")
    ):
        load_run(good_run)


def test_load_run_log_that_does_not_load(good_run: Path) -> None:
    """A log that matches a (rewritten) manifest but is not an npz archive."""
    bad = b"PK\x03\x04 not really a zip"
    (good_run / "log.npz").write_bytes(bad)
    m = json.loads((good_run / "metrics.json").read_text())
    m["files"]["log.npz"] = {"bytes": len(bad), "sha256": hashlib.sha256(bad).hexdigest()}
    write_record(good_run, m)
    with pytest.raises(DamagedRun, match=r"log.npz does not load \(BadZipFile"):
        load_run(good_run)


def test_the_manifest_covers_metrics_json(good_run: Path) -> None:
    """metrics.json ends with its own sha256 (of its text with those digits zeroed); an edit of
    the record itself (a status made ok, a metric improved) is refused."""
    text = (good_run / "metrics.json").read_text()
    m = json.loads(text)
    digest = m["metrics_sha256"]
    assert text.endswith(f'"metrics_sha256": "{digest}"\n}}\n')
    assert hashlib.sha256(text.replace(digest, "0" * 64).encode()).hexdigest() == digest
    assert load_run(good_run).metrics == m
    for old, new in (('"status": "ok"', '"status": "diverged"'), ('"tag": "A"', '"tag": "B"')):
        (good_run / "metrics.json").write_text(text.replace(old, new, 1))
        with pytest.raises(DamagedRun, match="does not match its own sha256") as info:
            load_run(good_run)
        assert info.value.name == "metrics.json"
    (good_run / "metrics.json").write_text(json.dumps({k: v for k, v in m.items()}))
    with pytest.raises(DamagedRun, match="does not end with its own sha256"):
        load_run(good_run)


def test_load_run_refuses_every_flipped_byte_of_metrics_json(good_run: Path) -> None:
    """A seeded fuzz: any one byte of metrics.json changed is DamagedRun, nothing else."""
    data = (good_run / "metrics.json").read_bytes()
    rng = np.random.default_rng(20261221)
    for pos in rng.choice(len(data), size=60, replace=False):
        damaged = bytearray(data)
        damaged[pos] ^= 1 << int(rng.integers(8))
        (good_run / "metrics.json").write_bytes(bytes(damaged))
        with pytest.raises(DamagedRun):
            load_run(good_run)
    (good_run / "metrics.json").write_bytes(data)
    assert load_run(good_run).status == "ok"


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda m: "nested", "not valid JSON"),
        (lambda m: m | {"run": "x"}, "no 'run' of the right type"),
        (lambda m: m | {"run": {"spec": 12345}}, "run.spec that is not a file path"),
        (lambda m: m | {"run": {"spec": ""}}, "run.spec that is not a file path"),
        (lambda m: m | {"status": 5}, "no 'status' of the right type"),
        (lambda m: m | {"reason": None}, "no 'reason' of the right type"),
        (lambda m: m | {"warnings": "x"}, "no 'warnings' of the right type"),
        (lambda m: m | {"warnings": [1]}, "warnings that are not text"),
        (lambda m: m | {"format_version": 1}, "format_version 1, not 2"),
        (lambda m: m | {"format_version": "2"}, "format_version ?, not 2"),
        (lambda m: {k: v for k, v in m.items() if k != "status"}, "no 'status'"),
        (lambda m: [m], "not valid JSON with a file manifest"),
    ],
    ids=[
        "nested-100000", "run-str", "spec-int", "spec-empty", "status-int", "reason-null",
        "warnings-str", "warnings-int", "old-format", "format-str", "no-status", "a-list",
    ],
)  # fmt: skip
def test_load_run_refuses_a_damaged_record(good_run: Path, edit: Callable, words: str) -> None:
    """Records whose own sha256 was recomputed (so only their content can tell)."""
    m = json.loads((good_run / "metrics.json").read_text())
    edited = edit(m)
    if edited == "nested":  # 100,000 levels: too deep for json itself, so written as text
        text = json.dumps(m)[:-1] + ', "x": ' + "[" * 100_000 + "]" * 100_000 + "}"
        (good_run / "metrics.json").write_text(text)
    elif isinstance(edited, dict):
        write_record(good_run, edited)
    else:
        (good_run / "metrics.json").write_text(json.dumps(edited))
    with pytest.raises(DamagedRun, match=re.escape(words)) as info:
        load_run(good_run)
    assert info.value.name == "metrics.json"


def _set(key: str, value: Any) -> Callable[[dict, dict], None]:
    def edit(arrays: dict, meta: dict) -> None:
        arrays[key] = value(arrays[key]) if callable(value) else value

    return edit


def _meta(key: str, value: Any) -> Callable[[dict, dict], None]:
    def edit(arrays: dict, meta: dict) -> None:
        meta[key] = value

    return edit


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (_set("q", lambda q: np.hstack([q, q[:, :1]])), "array 'q' has shape (20, 3), not (20, 2)"),
        (_set("tau", lambda a: a[:, :1]), "array 'tau' has shape (20, 1), not (20, 2)"),
        (_set("x2", lambda a: np.hstack([a, a])), "array 'x2' has shape (20, 2), not (20, 1)"),
        (_set("lam_d", lambda a: np.hstack([a, a])), "array 'lam_d' has shape (20, 2)"),
        (_set("t", lambda t: t.astype(str)), "array 't' holds str"),
        (_set("t", lambda t: t[::-1].copy()), "times t are not finite and increasing"),
        (_set("t", lambda t: np.where(t > 0.005, np.nan, t)), "not finite and increasing"),
        (_set("V", lambda v: v[:5]), "array 'V' has shape (5,), not (20,)"),
        (_set("q", lambda q: q.astype(np.complex128)), "array 'q' holds complex128"),
        (_set("q", lambda q: q.astype(np.int64)), "array 'q' holds int64"),
        (_set("limit_effort", np.ones(3)), "array 'limit_effort' has shape (3,), not (2,)"),
        (_meta("joint_names", "shoulder"), "no joint_names"),
        (_meta("position_names", [1]), "no position_names"),
    ],
    ids=[
        "q-width", "tau-width", "x2-width", "lam_d-width", "t-strings", "t-backwards", "t-nan",
        "V-short", "q-complex", "q-int", "limits-width", "joints-str", "positions-int",
    ],
)  # fmt: skip
def test_load_run_refuses_a_damaged_log(good_run: Path, edit: Callable, words: str) -> None:
    """Logs rewritten with a manifest and a record to match: the arrays must still be the
    float arrays of the run's joints, position coordinates and rows."""
    tamper_log(good_run, edit)
    with pytest.raises(DamagedRun, match=re.escape(words)) as info:
        load_run(good_run)
    assert info.value.name == "log.npz"


def test_load_run_refuses_a_log_without_meta(good_run: Path) -> None:
    def drop(arrays: dict, meta: dict) -> None:
        meta.clear()

    tamper_log(good_run, drop)
    with pytest.raises(DamagedRun, match="no joint_names"):
        load_run(good_run)


@pytest.mark.parametrize("path", [None, 5, b"/tmp", ["run"]])
def test_load_run_of_a_non_path_is_a_typed_error(path: Any) -> None:
    with pytest.raises(InvalidArgument, match="argument 'path' must be a folder path"):
        load_run(path)
    with pytest.raises(InvalidArgument):
        check_out_dir(path)


def test_load_run_not_a_folder(tmp_path: Path) -> None:
    with pytest.raises(DamagedRun, match="does not exist"):
        load_run(tmp_path / "nothing")
    (tmp_path / "file").write_text("x")
    with pytest.raises(DamagedRun, match="is not a folder"):
        load_run(tmp_path / "file")


# ------------------------------------------------------------------------ pre-flight checks


def test_check_out_dir_refusals(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "file").write_text("x")
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    cases = {
        tmp_path / "file": "is a file, not a folder",
        tmp_path / "file" / "sub": "cannot be created: .* is a file",
        tmp_path / "link": "is a symbolic link",
        tmp_path / ("x" * 300): "is 300 bytes; the file system allows 255",
        Path("/" + "/".join(["d" * 200] * 21)): "pass the file system's limit of 4096",
    }
    for path, message in cases.items():
        with pytest.raises(OutputError, match=message):
            check_out_dir(path)
        assert not os.path.lexists(path) or path.name in ("file", "link")
    assert check_out_dir(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()  # nothing created
    free = shutil.disk_usage(tmp_path).free
    with pytest.raises(OutputError, match=r"needs about .* MB and its file system has"):
        check_out_dir(tmp_path / "new", needed_bytes=free * 2)


def test_check_out_dir_refuses_a_folder_under_a_symbolic_link(tmp_path: Path) -> None:
    """``--out a_symlink/sub`` wrote through the link; now it is refused like DIR itself being
    one, naming the link and the real path, and nothing is created at its target."""
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    for out in (tmp_path / "link" / "sub", tmp_path / "link" / "a" / "b"):
        with pytest.raises(OutputError, match="lies under a symbolic link") as info:
            check_out_dir(out)
        assert str(tmp_path / "link") in str(info.value)
        assert str(tmp_path / "real" / "sub") in str(info.value) or "a/b" in str(info.value)
        with pytest.raises(OutputError, match="lies under a symbolic link"):
            write_fake(out, "A")
    assert list((tmp_path / "real").iterdir()) == []


def test_abandon_removes_only_a_folder_holding_nothing_but_the_lock(tmp_path: Path) -> None:
    rd = RunDirectory.open(tmp_path / "new")
    rd.abandon()
    assert not (tmp_path / "new").exists()
    write_fake(tmp_path / "kept", "A")
    rd = RunDirectory.open(tmp_path / "kept")
    rd.abandon()
    assert load_run(tmp_path / "kept").metrics["run"]["tag"] == "A"
    with (
        RunDirectory.open(tmp_path / "kept") as rd,
        pytest.raises(OutputError, match=r"needs about .* MB and its file system has"),
    ):
        rd.check_space(shutil.disk_usage(tmp_path).free * 2)


def test_check_out_dir_read_only() -> None:
    """A folder the user cannot write (checked as an unprivileged user when run as root)."""
    base = Path(tempfile.mkdtemp(prefix="cc-ro-", dir="/tmp"))
    try:
        base.chmod(0o755)
        ro = base / "ro"
        ro.mkdir(mode=0o555)
        ro.chmod(0o555)
        pid = os.fork()
        if pid == 0:  # pragma: no cover - the child
            code = 1
            try:
                if os.geteuid() == 0:
                    os.setuid(65534)
                cases = {
                    ro: "is not writable",
                    ro / "sub": f"cannot be created: {ro} is not writable",
                }
                for path, message in cases.items():
                    try:
                        check_out_dir(path)
                    except OutputError as exc:
                        assert str(exc).endswith(message) or message in str(exc), str(exc)
                    else:
                        raise AssertionError(path)
                code = 0
            finally:
                os._exit(code)
        _, status = os.waitpid(pid, 0)
        assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0
    finally:
        shutil.rmtree(base)


# ------------------------------------------------------------------------------- run budget


def test_budget_counts() -> None:
    b = check_run_budget(10.0, 1000.0, substeps=2, nv=2, p=1, m=1)
    assert b.ticks == 10_000
    assert b.rk_stages == 10_000 * 2 * 4
    assert b.log_columns == 1 + 3 * 2 + 2 * 1 + 3 * 1 + 4 == log_columns(2, 1, 1)
    assert b.log_bytes == 10_000 * 16 * 8
    assert b.disk_bytes > b.log_bytes
    assert check_run_budget(1.0, 100.0, integrator="scipy", nv=6, p=5, m=1).rk_stages is None


def test_disk_budget_is_sized_from_the_real_outputs() -> None:
    """The pre-flight asked 18.6 MB for the paper's 10 s run (a fixed 16 MiB for the replay),
    which writes 2.4 MB here. With the meshes' and plant.urdf's sizes known it is an upper
    bound of the same order: the raw log, meshcat's script, the meshes in base64, the frames."""
    from constrained_control.outputs.budget import replay_script_bytes

    paper = check_run_budget(10.0, 1000.0, nv=2, p=1, m=1, mesh_bytes=0, urdf_bytes=2404)
    written = 2_370_000  # measured: log.npz 0.74 MB, replay.html 1.45 MB, the figures 0.16 MB
    assert 1.5e6 < paper.disk_bytes < 4e6 and paper.disk_bytes > written
    assert check_run_budget(10.0, 1000.0, nv=2, p=1, m=1).disk_bytes > 18e6  # meshes unknown
    assert replay_script_bytes() > 500_000  # meshcat's main.min.js, found without importing
    ur5 = check_run_budget(3.0, 1000.0, nv=6, p=5, m=1, mesh_bytes=6_661_207)
    assert 10_345_035 + 693_384 < ur5.disk_bytes < 2 * (10_345_035 + 693_384)  # measured


def test_log_columns_match_a_real_log() -> None:
    log = fake_result().log
    assert sum(int(np.prod(a.shape[1:])) for a in log.values()) == log_columns(2, 1, 1)


@pytest.mark.parametrize(
    ("args", "quantity", "words"),
    [
        ((1e9, 1000.0), "log_bytes", ["1e+12 ticks", "128 TB", "16 float64 columns"]),
        ((1e6, 1000.0), "log_bytes", ["1e+09 ticks", "over the limit of 1.07 GB"]),
        ((0.001, 1000.0), "ticks", ["1 control tick", "at least 0.002 s"]),
        ((1e-9, 1000.0), "ticks", ["0 control tick"]),
        ((float("inf"), 1000.0), "ticks", ["duration = inf"]),
        ((float("nan"), 1000.0), "ticks", ["duration = nan"]),
    ],
)
def test_budget_refusals(args: tuple[float, float], quantity: str, words: list[str]) -> None:
    with pytest.raises(RunSizeError) as info:
        check_run_budget(*args, nv=2, p=1, m=1)
    assert info.value.quantity == quantity
    for w in words:
        assert w in str(info.value)


def test_budget_rk_stages_and_log_limits_are_the_documented_ones() -> None:
    with pytest.raises(RunSizeError) as info:
        check_run_budget(10.0, 1000.0, substeps=10**7, nv=2, p=1, m=1)
    assert info.value.quantity == "rk_stages" and info.value.limit == MAX_RK_STAGES
    assert "4e+11 RK4 stages" in str(info.value) and "substeps" in str(info.value)
    # at the limit of RK4 stages, and over it with one substep more
    at_limit = MAX_RK_STAGES / 4 / 10 / 1000.0  # [s] at 1 kHz with 10 substeps
    assert check_run_budget(at_limit, 1000.0, substeps=10, nv=2, p=1, m=1).rk_stages == (
        MAX_RK_STAGES
    )
    with pytest.raises(RunSizeError, match="RK4 stages"):
        check_run_budget(at_limit, 1000.0, substeps=11, nv=2, p=1, m=1)
    # the largest two-link log allowed, and one tick more
    most = MAX_LOG_BYTES // (16 * 8)
    assert check_run_budget(most / 1000.0, 1000.0, integrator="scipy", nv=2, p=1, m=1).ticks == most
    with pytest.raises(RunSizeError, match="a log of"):
        check_run_budget((most + 1) / 1000.0, 1000.0, integrator="scipy", nv=2, p=1, m=1)


# --------------------------------------------------------------- forces and moments apart
def test_rows_in_newton_metres_are_moments_not_forces(tmp_path: Path) -> None:
    """A tool axis's rows (λ in N m) stay out of the force errors [N] and give the moment
    errors [N m]; each checked against the norm of its own rows, computed here."""
    from constrained_control.errors import ConstrainedControlError
    from constrained_control.outputs import compute_metrics

    n = 50
    rng = np.random.default_rng(9)
    res = fake_result(n=n)
    res.log["lam"] = rng.normal(size=(n, 3))
    res.log["lam_d"] = np.column_stack([np.full(n, 15.0), np.zeros(n), np.zeros(n)])
    res.log["phi"] = np.zeros((n, 3))
    err = res.log["lam"] - res.log["lam_d"]
    fin = slice(int(0.8 * n), n)
    units = ["N", "N m", "N m"]
    m = compute_metrics(res, JOINTS, units)
    force, moment = np.abs(err[:, 0]), np.hypot(err[:, 1], err[:, 2])
    assert m["force_error_rms"] == pytest.approx(np.sqrt(np.mean(force**2)), rel=1e-12)
    assert m["force_error_final"] == pytest.approx(force[fin].max(), rel=1e-12)
    assert m["moment_error_rms"] == pytest.approx(np.sqrt(np.mean(moment**2)), rel=1e-12)
    assert m["moment_error_final"] == pytest.approx(moment[fin].max(), rel=1e-12)
    # without units (or all in N) every row is a force, and there is no moment error
    every = compute_metrics(res, JOINTS)
    total = np.linalg.norm(err, axis=1)
    assert every["force_error_rms"] == pytest.approx(np.sqrt(np.mean(total**2)), rel=1e-12)
    assert "moment_error_rms" not in every
    assert compute_metrics(res, JOINTS, ["N"] * 3) == every
    # an orientation alone: no force rows, a zero force error
    only = compute_metrics(res, JOINTS, ["N m"] * 3)
    assert only["force_error_rms"] == 0.0 and only["moment_error_rms"] > 0.0
    with pytest.raises(ConstrainedControlError, match="one per row"):
        compute_metrics(res, JOINTS, ["N", "N m"])
    written = write_run(
        tmp_path / "run", res, joint_names=JOINTS, position_names=POSITIONS, figures=False,
        row_units=units,
    )  # fmt: skip
    assert written["moment_error_final"] == m["moment_error_final"]
    assert written["force_error_final"] == m["force_error_final"]
