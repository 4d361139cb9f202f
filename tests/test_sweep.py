"""Robustness sweeps (``constrained_control.sweep``, ``constrained-control sweep``).

The draws against independent computations (a Monte Carlo of the two-link box, the perturbed
URDF's own numbers); the database contract (one row per (run, controller), resume, refusal of a
foreign folder, SIGTERM and SIGKILL at seeded moments); the rows of a LocalCluster against the
same runs computed in this process; the summary against the rows; bad input.
"""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import signal
import socket
import sqlite3
import statistics
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yourdfpy

import constrained_control
from constrained_control.cli import build_parser, main
from constrained_control.errors import OutputError, OutputLocked, SpecError, SweepMismatch
from constrained_control.outputs import load_run
from constrained_control.simulation.outcome import COMPLETED
from constrained_control.simulation.perturb import (
    Uncertainty,
    perturb_urdf,
    random_link_draws,
)
from constrained_control.spec import validate_spec
from constrained_control.sweep.draws import (
    has_ranges,
    plant_box,
    resolve_ranges,
    run_seed,
    two_link_acceptance,
)
from constrained_control.sweep.runner import run_inline, run_sweep
from constrained_control.sweep.store import SweepStore, read_rows
from constrained_control.sweep.summary import format_table, summarize
from constrained_control.sweep.worker import TIMING_COLUMNS, Job

REPO = Path(__file__).resolve().parents[1]
BOX = REPO / "robots" / "two_link" / "paper_box.toml"
PAPER = REPO / "robots" / "two_link" / "paper.toml"
SRC = Path(constrained_control.__file__).resolve().parents[1]
PNG = b"\x89PNG\r\n\x1a\n"
PAPER_BOX = ([0.3, 1.2], [0.1, 0.4], [0.2, 0.8])


def urdf_of(text: str) -> yourdfpy.URDF:
    return yourdfpy.URDF.load(io.StringIO(text), build_scene_graph=False, load_meshes=False)


def error_lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("error: ")]


def run_cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(["sweep", *map(str, args)])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return code, out, err


# ------------------------------------------------------------------------------ seeds, draws
def test_run_seed_is_the_ith_child_of_the_sweep_seed() -> None:
    children = np.random.SeedSequence(7).spawn(50)
    expected = [int(c.generate_state(1, np.uint64)[0]) >> 1 for c in children]
    assert [run_seed(7, i) for i in range(50)] == expected
    seeds = {run_seed(s, i) for s in range(3) for i in range(1000)}
    assert len(seeds) == 3000 and all(0 <= x < 2**63 for x in seeds)


@pytest.mark.parametrize(
    "box",
    [
        PAPER_BOX,
        ([0.5, 1.0], 0.3, [0.1, 0.7]),
        (0.8, [0.1, 0.4], [0.2, 0.6]),
        ([0.3, 1.2], [0.1, 0.4], 0.4),
    ],
)
def test_two_link_acceptance_matches_a_monte_carlo(box: tuple[Any, Any, Any]) -> None:
    rng = np.random.default_rng(1)
    n = 2_000_000
    a, b, c = (rng.uniform(x[0], x[1], n) if isinstance(x, list) else np.full(n, x) for x in box)
    mc = float(np.mean(a * b >= c * c))
    sigma = math.sqrt(mc * (1 - mc) / n)
    assert abs(two_link_acceptance(*box) - mc) <= 5 * sigma + 1e-12, (mc, two_link_acceptance(*box))


def box_spec(plant: dict[str, Any], **tables: Any) -> Any:
    data: dict[str, Any] = {
        "robot": {"urdf": str(REPO / "robots" / "two_link" / "two_link.urdf")},
        "constraint": [
            {
                "frame": "tip",
                "surface": "cylinder",
                "center": [0, 0, 0],
                "axis": [0, 1, 0],
                "radius": 1.5,
            }
        ],
        "plant": plant,
        # a number that bounds the box (rho = "bounds", the default, is refused over ranges:
        # test_rho_bounds_over_parameter_ranges_is_refused)
        "controller": {"robust": {"rho": 10.0}},
        **tables,
    }
    return validate_spec(data, "box.toml")


def test_two_link_draws_are_uniform_over_the_physical_part_of_the_box() -> None:
    spec = box_spec({"two_link": dict(zip("abc", PAPER_BOX, strict=True))})
    draws = [resolve_ranges(spec, run_seed(3, i)) for i in range(3000)]
    abc = np.array([[d.params[k] for k in "abc"] for d in draws])
    lo, hi = np.array([x[0] for x in PAPER_BOX]), np.array([x[1] for x in PAPER_BOX])
    assert np.all(abc >= lo) and np.all(abc <= hi)
    assert np.all(abc[:, 0] * abc[:, 1] >= abc[:, 2] ** 2)
    for d in draws[:5]:  # the spec holds the drawn numbers
        tl = d.spec.plant.two_link
        assert (tl.a, tl.b, tl.c) == (d.params["a"], d.params["b"], d.params["c"])
    # rejected fraction: rejections / all triples drawn, against the exact acceptance
    rejected = sum(d.rejections for d in draws)
    frac = rejected / (rejected + len(draws))
    expected = 1 - two_link_acceptance(*PAPER_BOX)
    assert abs(frac - expected) < 0.02, (frac, expected)
    # uniform over the physical part: its mean is that of accepted uniform points
    rng = np.random.default_rng(5)
    pts = rng.uniform(lo, hi, size=(400_000, 3))
    pts = pts[pts[:, 0] * pts[:, 1] >= pts[:, 2] ** 2]
    se = pts.std(axis=0) / math.sqrt(len(draws))
    assert np.all(np.abs(abc.mean(axis=0) - pts.mean(axis=0)) < 5 * se), (abc.mean(0), pts.mean(0))


def test_resolve_ranges_draws_every_range_within_it_and_keeps_numbers() -> None:
    spec = box_spec(
        {
            "two_link": {"a": 1.0, "b": [0.2, 0.3], "c": 0.4},
            "payload": {"link": "link2", "mass": [0.1, 0.5]},
        },
        disturbance={
            "kind": "sine",
            "value": [1.0, -2.0],
            "amplitude": 0.5,
            "phase": [0.0, 3.0],
            "scale": [-1.0, 1.0],
        },
        noise={"q": [0.0, 1e-3], "lam": 0.2},
    )
    assert has_ranges(spec)
    assert plant_box(spec) == ["two_link.b", "payload mass"]
    d1, d2 = resolve_ranges(spec, 11), resolve_ranges(spec, 11)
    assert d1.params == d2.params and d1.params != resolve_ranges(spec, 12).params
    p = d1.params
    assert set(p) == {  # a, b, c all three (the two-link's columns), even the numbers
        "a",
        "b",
        "c",
        "payload_mass",
        "disturbance_phase",
        "disturbance_scale",
        "noise_q",
    }
    assert 0.2 <= p["b"] <= 0.3 and 0.1 <= p["payload_mass"] <= 0.5
    assert 0.0 <= p["disturbance_phase"] <= 3.0 and -1 <= p["disturbance_scale"] <= 1
    s = d1.spec
    assert (s.plant.two_link.a, s.plant.two_link.c) == (1.0, 0.4)
    assert s.plant.payload.mass == p["payload_mass"]
    # a link's mass range (two_link and [[plant.link]] together are refused: issue 23)
    links = box_spec({"link": [{"name": "link2", "mass": [0.9, 1.1]}]})
    assert plant_box(links) == ["link link2 mass"]
    drawn = resolve_ranges(links, 11)
    assert 0.9 <= drawn.params["link2_mass"] <= 1.1
    assert drawn.spec.plant.link[0].mass == drawn.params["link2_mass"]
    k = p["disturbance_scale"]
    assert s.disturbance.value == [k * 1.0, k * -2.0] and s.disturbance.amplitude == k * 0.5
    assert s.disturbance.scale is None and s.disturbance.phase == p["disturbance_phase"]
    assert s.noise.q == p["noise_q"] and s.noise.lam == 0.2
    assert not has_ranges(s) and plant_box(s) == []


def test_rho_bounds_over_parameter_ranges_is_refused() -> None:
    spec = box_spec(
        {"two_link": {"a": [0.8, 1.0], "b": 0.3, "c": 0.4}},
        controller={"robust": {"rho": "bounds"}},
    )
    with pytest.raises(SpecError, match="rho = 'bounds' is computed for one plant"):
        resolve_ranges(spec, 0)
    # the default is "bounds" too, and the message says it was not written
    spec = box_spec({"two_link": {"a": [0.8, 1.0], "b": 0.3, "c": 0.4}}, controller={})
    with pytest.raises(SpecError, match=r"rho = 'bounds' \(the default\) is computed"):
        resolve_ranges(spec, 0)


@pytest.mark.parametrize(
    ("plant", "message"),
    [
        (
            {"two_link": {"a": [1.2, 0.3], "b": 0.2, "c": 0.1}},
            "key 'a': a range [low, high] needs low <= high",
        ),
        (
            {"two_link": {"a": [0.3, 0.4], "b": [0.1, 0.2], "c": [0.5, 0.8]}},
            "no (a, b, c) in this box is physical",
        ),
        (
            {"payload": {"link": "link2", "mass": [0.0, 1.0]}},
            "key 'mass.0': Input should be greater than 0",
        ),
    ],
)
def test_bad_ranges_are_one_line_naming_the_key(plant: dict[str, Any], message: str) -> None:
    with pytest.raises(SpecError) as info:
        box_spec(plant)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_link_draws_are_those_perturb_urdf_applies() -> None:
    """Each drawn mass, inertia factor and COM offset, read back from the perturbed URDF."""
    from constrained_control.robot import resolve_example_robot

    path, _ = resolve_example_robot("ur5")
    box = Uncertainty(mass_scale=(0.7, 1.3), inertia_scale=(0.5, 1.5), com_offset=0.01)
    nominal = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False)
    draws = random_link_draws(path, box, seed=42)
    text = perturb_urdf(path, uncertainty=box, seed=42)
    plant = urdf_of(text)
    massive = [k.name for k in nominal.robot.links if k.inertial is not None and k.inertial.mass]
    assert [d.link for d in draws] == massive and len(massive) >= 6
    for d in draws:
        old = nominal.link_map[d.link].inertial
        new = plant.link_map[d.link].inertial
        assert new.mass == pytest.approx(old.mass * d.mass_scale, rel=1e-12) == d.mass
        assert np.allclose(new.inertia, old.inertia * d.inertia_scale, rtol=1e-12, atol=1e-15)
        assert np.allclose(new.origin[:3, 3] - old.origin[:3, 3], d.com_offset, atol=1e-12)
        assert max(abs(x) for x in d.com_offset) <= 0.01


def test_a_single_run_of_a_box_spec_draws_its_plant_from_its_seed() -> None:
    """``simulate --seed S`` builds the plant run S of a sweep would: link 2 realises (a, b, c)."""
    from constrained_control.experiment import build_experiment
    from constrained_control.scenario import load_scenario

    scenario = load_scenario(BOX)
    seed = run_seed(0, 3)
    exp = build_experiment(scenario, duration=0.01, seed=seed)
    drawn = exp.description["draws"]
    assert drawn == resolve_ranges(scenario.spec, seed).params
    link2 = urdf_of(exp.plant_urdf).link_map["link2"].inertial
    a, b, c = drawn["a"], drawn["b"], drawn["c"]
    assert link2.mass == pytest.approx(a, rel=1e-12)  # m2 = a / l1^2, l1 = 1
    assert link2.origin[0, 3] == pytest.approx(c / a, rel=1e-12)
    assert link2.inertia[1, 1] == pytest.approx(b - c * c / a, rel=1e-9, abs=1e-12)


# ------------------------------------------------------------------------------ the store
def test_store_one_row_per_pair_columns_added_meta_checked(tmp_path: Path) -> None:
    meta = {"format": "1", "spec_sha256": "x", "seed": "0", "controllers": "mnif", "runs": "4"}
    with SweepStore(tmp_path / "d") as store:
        store.check_meta(meta)
        store.insert({"run": 0, "seed": 5, "controller": "mnif", "status": "ok", "e": 1.5})
        store.insert({"run": 1, "seed": 6, "controller": "mnif", "status": "error", "reason": "r"})
        with pytest.raises(sqlite3.IntegrityError):
            store.insert({"run": 0, "seed": 5, "controller": "mnif", "status": "ok", "new": 1})
        assert "new" not in store._columns()  # the failed insert's column went with it
        with pytest.raises(OutputLocked, match="another sweep"):
            SweepStore(tmp_path / "d")
        assert store.done() == {(0, "mnif"), (1, "mnif")}
    rows = read_rows(tmp_path / "d")
    assert [(r["run"], r["e"], r["reason"]) for r in rows] == [(0, 1.5, None), (1, None, "r")]
    with SweepStore(tmp_path / "d") as store:
        store.check_meta({**meta, "runs": "10"})  # may grow
        store.check_meta({**meta, "runs": "2"})
        assert store.meta()["runs"] == "10"
        with pytest.raises(SweepMismatch, match=r"--seed '0', not '1'"):
            store.check_meta({**meta, "seed": "1"})
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="is not empty and holds no sweep"):
        SweepStore(tmp_path / "other")
    (tmp_path / "foreign").mkdir()
    sqlite3.connect(tmp_path / "foreign" / "runs.sqlite").execute("CREATE TABLE t (x)").close()
    (tmp_path / "garbage").mkdir()
    (tmp_path / "garbage" / "runs.sqlite").write_bytes(b"not a database, " * 100)
    for name in ("foreign", "garbage"):
        with pytest.raises(OutputError, match="is not a sweep database"):
            SweepStore(tmp_path / name)
        # again, not OutputLocked: the refused open released the folder's lock
        with pytest.raises(OutputError, match="is not a sweep database"):
            SweepStore(tmp_path / name)


def test_summary_of_rows_against_an_independent_computation() -> None:
    rows = [
        {
            "run": i,
            "seed": 100 + i,
            "controller": "mnif",
            "status": "ok",
            "position_error_final": x,
            "force_error_final": 2 * x,
        }
        for i, x in enumerate([0.5, 0.1, 0.4, 0.2, 0.3])
    ]
    rows.append(
        {
            "run": 5,
            "seed": 105,
            "controller": "mnif",
            "status": "diverged",
            "position_error_final": 0.05,
        }
    )
    # a draw that could not be built: counted, never the worst (there is nothing to re-run)
    rows.append({"run": 6, "seed": 106, "controller": "mnif", "status": "error", "reason": "x"})
    s = summarize(rows, ["mnif"])["controllers"]["mnif"]
    ok = [0.5, 0.1, 0.4, 0.2, 0.3]
    assert s["runs"] == 7 and s["status"] == {"diverged": 1 / 7, "error": 1 / 7, "ok": 5 / 7}
    p = s["position_error_final"]
    assert p["p50"] == pytest.approx(statistics.median(ok))
    assert p["p95"] == pytest.approx(statistics.quantiles(ok, n=20, method="inclusive")[18])
    assert p["max"] == 0.5 and s["force_error_final"]["max"] == 1.0
    assert s["worst_seed"] == 105 and s["worst"]["status"] == "diverged"  # not ok is worst
    assert s["median"]["run"] == 4  # errors sorted: 0.1, 0.2, 0.3 (run 4), 0.4, 0.5
    table = format_table({"controllers": {"mnif": s}})
    assert "mnif" in table and "diverged 14.3%, error 14.3%" in table and "105" in table


# ------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--runs", "0"], "--runs must be a whole number from 1 to 1000000"),
        (["--runs", "3", "--workers", "0"], "--workers must be a whole number >= 1"),
        (["--runs", "3", "--seed", "-1"], "--seed must be a whole number >= 0"),
        (["--runs", "3", "--controllers", "mnif,pid"], "unknown controller 'pid'"),
        (["--runs", "3", "--controllers", "mnif,mnif"], "names a controller twice"),
        (
            ["--runs", "3", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"],
            "leave out --workers",
        ),
    ],
)
def test_bad_arguments_are_one_error_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, args: list[str], message: str
) -> None:
    code, _, err = run_cli(capsys, BOX, "--out", tmp_path / "d", *args)
    assert code == 2 and len(error_lines(err)) == 1 and message in err, err
    assert not (tmp_path / "d").exists()


def test_a_spec_without_a_plant_box_is_refused(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    code, _, err = run_cli(capsys, PAPER, "--runs", "5", "--out", tmp_path / "d")
    assert code == 2 and len(error_lines(err)) == 1, err
    assert "[plant] has no box, so every run would simulate the same plant" in err


def test_an_unreachable_scheduler_is_one_error_line_within_10_s(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    code, _, err = run_cli(
        capsys,
        BOX,
        "--runs",
        "2",
        "--out",
        tmp_path / "d",
        "--scheduler",
        f"tcp://127.0.0.1:{port}",
    )
    elapsed = time.monotonic() - t0
    assert code == 2 and len(error_lines(err)) == 1, err
    assert f"no Dask scheduler answered at 'tcp://127.0.0.1:{port}'" in err
    assert elapsed < 10.0, elapsed


def test_sweep_help_describes_the_command() -> None:
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    text = sub.choices["sweep"].format_help()  # type: ignore[attr-defined]
    for word in ("--runs", "--workers", "--scheduler", "--controllers", "runs.sqlite", "resume"):
        assert word in text, word


# ------------------------------------------------------------------------------ a sweep
RUNS, CONTROLLERS, DURATION = 4, ("mnif", "optimal"), 0.3


class Swept:
    """A sweep run by the CLI in a subprocess (its client, like its workers, has only the
    built-in surface kinds, so its warm-up is what the workers load)."""

    def __init__(self, out: Path, stdout: str, stderr: str) -> None:
        self.out, self.stdout, self.stderr = out, stdout, stderr
        self.summary = json.loads((out / "summary.json").read_text())


def cli_env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(SRC)}


@pytest.fixture(scope="module")
def swept(tmp_path_factory: pytest.TempPathFactory) -> Swept:
    out = tmp_path_factory.mktemp("sweep") / "box"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "constrained_control.cli",
            "sweep",
            str(BOX),
            "--runs",
            str(RUNS),
            "--out",
            str(out),
            "--workers",
            "2",
            "--controllers",
            ",".join(CONTROLLERS),
            "--duration",
            str(DURATION),
        ],
        cwd=tmp_path_factory.getbasetemp(),
        env=cli_env(),
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert res.returncode == 0 and error_lines(res.stderr) == [], res.stderr
    assert "Traceback" not in res.stderr
    return Swept(out, res.stdout, res.stderr)


def numeric(row: dict[str, Any]) -> dict[str, float]:
    return {
        k: float(v)
        for k, v in row.items()
        if isinstance(v, int | float) and k not in TIMING_COLUMNS and v is not None
    }


def test_sweep_rows_one_per_draw_and_controller(swept: Swept) -> None:
    rows = read_rows(swept.out)
    assert sorted((r["run"], r["controller"]) for r in rows) == sorted(
        (i, c) for i in range(RUNS) for c in CONTROLLERS
    )
    for r in rows:
        assert r["seed"] == run_seed(0, r["run"]) and r["status"] == "ok"
        a, b, c = r["param_a"], r["param_b"], r["param_c"]
        assert 0.3 <= a <= 1.2 and 0.1 <= b <= 0.4 and 0.2 <= c <= 0.8 and a * b >= c * c
        assert r["sim_time_s"] == pytest.approx(DURATION) and r["steps"] == 300
        for key in (
            "position_error_final",
            "force_error_final",
            "torque_peak_shoulder",
            "projections",
        ):
            assert r[key] is not None, key
    by = {(r["run"], r["controller"]): r for r in rows}
    for i in range(RUNS):  # the controllers ran on the same draws
        assert by[i, "mnif"]["param_a"] == by[i, "optimal"]["param_a"]


def test_cluster_rows_equal_the_same_runs_in_this_process(swept: Swept) -> None:
    for r in read_rows(swept.out):
        mine = run_inline(BOX, Job(r["run"], r["seed"], r["controller"]), DURATION)
        ours, theirs = numeric(mine), numeric(r)
        assert ours.keys() == theirs.keys()
        for k, x in ours.items():
            assert abs(x - theirs[k]) <= 1e-12 * max(1.0, abs(x)), (k, x, theirs[k])


def test_a_running_cluster_gives_the_same_rows(swept: Swept, tmp_path: Path) -> None:
    """``--scheduler ADDRESS``: the same seeds give the same rows through a cluster the sweep
    did not start (here one started in this process, reached by its address)."""
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        res = run_sweep(
            BOX,
            2,
            tmp_path / "remote",
            scheduler=cluster.scheduler_address,
            controllers=CONTROLLERS,
            duration=DURATION,
            examples=False,
        )
    assert res.new_rows == 2 * len(CONTROLLERS)
    local = {(r["run"], r["controller"]): numeric(r) for r in read_rows(swept.out)}
    for r in read_rows(tmp_path / "remote"):
        theirs, ours = numeric(r), local[r["run"], r["controller"]]
        assert theirs.keys() == ours.keys()
        for k, x in ours.items():
            assert abs(x - theirs[k]) <= 1e-12 * max(1.0, abs(x)), (k, x, theirs[k])


def test_workers_load_the_compiled_loop_without_compiling(swept: Swept) -> None:
    workers = [w for w in swept.summary["workers"] if w["worker"] != "client"]
    assert len(workers) == 2
    for w in workers:
        assert w["compiled"] == 0 and w["loaded"] > 0, w
        assert w["omp_num_threads"] == "1"


def test_summary_and_figures(swept: Swept) -> None:
    summary = json.loads((swept.out / "summary.json").read_text())
    rows = read_rows(swept.out)
    for c in CONTROLLERS:
        mine = [r for r in rows if r["controller"] == c]
        s = summary["controllers"][c]
        errs = [r["position_error_final"] for r in mine]
        assert s["runs"] == RUNS and s["status"] == {"ok": 1.0}
        assert s["position_error_final"]["p50"] == pytest.approx(statistics.median(errs), rel=1e-12)
        assert s["position_error_final"]["max"] == max(errs)
        assert s["force_error_final"]["max"] == max(r["force_error_final"] for r in mine)
        worst = max(mine, key=lambda r: r["position_error_final"])
        assert s["worst_seed"] == worst["seed"]
    d = summary["draws"]
    assert d["two_link_rejected_fraction_expected"] == pytest.approx(
        1 - two_link_acceptance(*PAPER_BOX)
    )
    per_run = {r["run"]: r["draw_rejections"] for r in rows}
    assert d["two_link_rejected_fraction"] == sum(per_run.values()) / (sum(per_run.values()) + RUNS)
    for name in ("cdf.png", "error_vs_params.png"):
        assert (swept.out / name).read_bytes().startswith(PNG)
    assert "worst seed" in swept.stdout and "two-link box:" in swept.stdout
    for c in CONTROLLERS:  # the printed table: runs, ok fraction, p50 ... and the worst seed
        line = next(x for x in swept.stdout.splitlines() if x.startswith(c + " "))
        assert line.split()[1:3] == [str(RUNS), "100.0%"]
        assert line.split()[-1] == str(summary["controllers"][c]["worst_seed"])
    assert "sweep:" in swept.stderr and "failed=0" in swept.stderr  # the progress bar


def test_worst_and_median_runs_have_every_output_and_reproduce_their_rows(swept: Swept) -> None:
    summary = json.loads((swept.out / "summary.json").read_text())
    rows = {(r["run"], r["controller"]): r for r in read_rows(swept.out)}
    for c in CONTROLLERS:
        for role in ("worst", "median"):
            folder = swept.out / f"{role}_{c}"
            run = load_run(folder)  # a complete, verified run folder
            names = set(run.metrics["files"])
            assert {"log.npz", "plant.urdf", "replay.html", "fig2_trajectory.png"} <= names
            brief = summary["controllers"][c][role]
            row = rows[brief["run"], c]
            assert (
                run.metrics["run"]["seed"] == row["seed"] and run.metrics["run"]["controller"] == c
            )
            assert run.metrics["position_error_final"] == pytest.approx(
                row["position_error_final"], rel=1e-12
            )
            link2 = urdf_of((folder / "plant.urdf").read_text()).link_map["link2"].inertial
            assert link2.mass == pytest.approx(row["param_a"], rel=1e-12)
            assert link2.origin[0, 3] == pytest.approx(row["param_c"] / row["param_a"], rel=1e-12)


def test_resume_skips_what_is_done_and_extends(swept: Swept, tmp_path: Path) -> None:
    out = tmp_path / "copy"
    shutil.copytree(swept.out, out)
    before = {(r["run"], r["controller"]): r for r in read_rows(out)}
    again = run_sweep(BOX, RUNS, out, workers=1, controllers=CONTROLLERS, duration=DURATION)
    assert (
        again.new_rows == 0 and {(r["run"], r["controller"]): r for r in read_rows(out)} == before
    )
    more = run_sweep(
        BOX, RUNS + 1, out, workers=1, controllers=CONTROLLERS, duration=DURATION, examples=False
    )
    rows = read_rows(out)
    assert more.new_rows == 2 and len(rows) == 2 * (RUNS + 1)
    assert all(before[k] == r for r in rows if (k := (r["run"], r["controller"])) in before)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (["--seed", "1"], "made with --seed '0', not '1'"),
        (["--controllers", "mnif"], "made with --controllers 'mnif,optimal', not 'mnif'"),
        (["--duration", "0.4"], "made with --duration '0.3', not '0.4'"),
    ],
)
def test_a_folder_of_another_sweep_is_refused(
    swept: Any, capsys: pytest.CaptureFixture[str], change: list[str], message: str
) -> None:
    base = {"--seed": "0", "--controllers": "mnif,optimal", "--duration": "0.3"}
    base[change[0]] = change[1]
    args = [x for kv in base.items() for x in kv]
    code, _, err = run_cli(capsys, BOX, "--runs", RUNS, "--out", swept.out, *args)
    assert code == 2 and len(error_lines(err)) == 1 and message in err, err


def test_a_folder_of_another_spec_is_refused(
    swept: Any, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    spec = tmp_path / "paper_box.toml"
    text = BOX.read_text().replace(
        'urdf = "two_link.urdf"', f'urdf = "{BOX.parent / "two_link.urdf"}"'
    )
    spec.write_text(text.replace("c = [0.2, 0.8]", "c = [0.2, 0.7]"))
    code, _, err = run_cli(
        capsys,
        spec,
        "--runs",
        RUNS,
        "--out",
        swept.out,
        "--controllers",
        "mnif,optimal",
        "--duration",
        "0.3",
    )
    assert code == 2 and len(error_lines(err)) == 1 and "made with the spec (sha256" in err, err


# ------------------------------------------------------------------------------ kills
def _descendants(pid: int) -> set[int]:
    parents: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents[int(stat.parent.name)] = int(fields[1])
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        kids = {c for c, pp in parents.items() if pp == p}
        out |= kids
        todo.extend(kids)
    return out


def _count(db: Path) -> int:
    if not db.exists():
        return 0
    try:
        return len(read_rows(db.parent))
    except (sqlite3.Error, Exception):
        return 0


def test_sigterm_and_sigkill_at_seeded_moments_lose_no_run_and_duplicate_none(
    tmp_path: Path,
) -> None:
    """A sweep is stopped by SIGTERM after k1 rows, then killed by SIGKILL after k2 more,
    then resumed: every row stored before a signal is still there unchanged, none is twice,
    and the resumed sweep completes."""
    rng = np.random.default_rng(2024)
    runs = 12
    out = tmp_path / "killed"
    db = out / "runs.sqlite"
    cmd = [
        sys.executable,
        "-m",
        "constrained_control.cli",
        "sweep",
        str(BOX),
        "--runs",
        str(runs),
        "--out",
        str(out),
        "--workers",
        "1",
        "--controllers",
        "mnif",
        "--duration",
        "1",
        "--quiet",
    ]
    env = cli_env()
    snapshots: list[dict[tuple[int, str], dict[str, Any]]] = []
    for sig, k in (
        (signal.SIGTERM, int(rng.integers(1, 5))),
        (signal.SIGKILL, int(rng.integers(1, 5))),
    ):
        start = _count(db)
        proc = subprocess.Popen(
            cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        kids: set[int] = set()
        try:
            deadline = time.monotonic() + 120
            polls = 0
            while _count(db) < start + k and proc.poll() is None and time.monotonic() < deadline:
                if polls % 20 == 0:
                    kids |= _descendants(proc.pid)
                polls += 1
                time.sleep(0.01)
            kids |= _descendants(proc.pid)
            assert proc.poll() is None, proc.communicate()
            proc.send_signal(sig)
            _, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        assert "Traceback" not in err, err
        if sig == signal.SIGTERM:
            assert proc.returncode == 130, err
            lines = error_lines(err)
            assert (
                len(lines) == 1 and "interrupted (SIGTERM" in lines[0] and "resume" in lines[0]
            ), err
        else:
            assert proc.returncode == -signal.SIGKILL
        # the local workers do not outlive their client
        deadline = time.monotonic() + 20
        while (
            alive := {p for p in kids if Path(f"/proc/{p}").exists()}
        ) and time.monotonic() < deadline:
            time.sleep(0.2)
        for p in alive:  # our own leftovers, by pid
            os.kill(p, signal.SIGKILL)
        assert not alive, alive
        rows = read_rows(out)
        keys = [(r["run"], r["controller"]) for r in rows]
        assert len(keys) == len(set(keys)) and len(keys) >= start + k
        mine = {key: r for key, r in zip(keys, rows, strict=True)}
        for snap in snapshots:
            assert all(mine[key] == r for key, r in snap.items())
        snapshots.append(mine)
    res = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and error_lines(res.stderr) == [], res.stderr
    rows = read_rows(out)
    assert sorted((r["run"], r["controller"]) for r in rows) == [(i, "mnif") for i in range(runs)]
    final = {(r["run"], r["controller"]): r for r in rows}
    assert all(final[key] == r for key, r in snapshots[-1].items())
    # every run reached its duration (1 s is short for the force loop: some end poor_tracking)
    assert all(r["status"] in COMPLETED for r in rows), Counter(r["status"] for r in rows)
