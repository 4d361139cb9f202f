"""A run's outcome (simulation/outcome.py): the side rule of one-sided contacts, the statuses
and their precedence, the limit metrics, and the statuses through the CLI (exit code,
metrics.json, a folder that loads).

The synthetic logs below are built by hand, so every expected number is computed here from its
definition (counts of ticks, excursions past a limit), not by the code under test.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from constrained_control import ConstraintSet, Cylinder, FrameConstraint, Line, Plane
from constrained_control.errors import InvalidConstraint, PullingContact, SpecError
from constrained_control.outputs import load_run
from constrained_control.outputs.metrics import compute_metrics
from constrained_control.simulation.outcome import (
    COMPLETED,
    CONTACT_TOLERANCE,
    STATUSES,
    assess,
    contact_sides,
    unilateral_rows,
)
from constrained_control.simulation.simulate import SimulationResult
from constrained_control.spec import validate_spec

from conftest import stderr_lines

REPO = Path(__file__).resolve().parents[1]
TWO_LINK_URDF = REPO / "robots" / "two_link" / "two_link.urdf"
PAPER = REPO / "robots" / "two_link" / "paper.toml"
HANG = np.array([-math.pi / 2, math.pi / 2])


# ------------------------------------------------------------------------- the side rule
@pytest.fixture(scope="module")
def circle(two_link: Any) -> ConstraintSet:
    """The paper's circle (a cylinder of radius √2 about the shoulder axis) and a line, on
    the tip: one unilateral row, then two bilateral ones."""
    cyl = Cylinder([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], math.sqrt(2.0))
    return ConstraintSet(two_link, [FrameConstraint("tip", cyl)])


def test_side_is_where_the_start_is(circle: ConstraintSet) -> None:
    """Off the surface the start configuration decides: the elbow bent less than π/2 puts the
    tip outside the circle (h > 0: s = +1), more puts it inside (s = −1); the desired force
    then must push from there."""
    outside = np.array([-math.pi / 2, 1.2])
    inside = np.array([-math.pi / 2, 1.9])
    assert circle.compute_phi(outside)[0] > 1e-3 and circle.compute_phi(inside)[0] < -1e-3
    np.testing.assert_array_equal(contact_sides(circle, outside, [10.0]), [1.0])
    np.testing.assert_array_equal(contact_sides(circle, inside, [-10.0]), [-1.0])
    np.testing.assert_array_equal(contact_sides(circle, inside, [0.0]), [-1.0])
    with pytest.raises(PullingContact) as info:
        contact_sides(circle, inside, [10.0])
    err = info.value
    assert (err.row, err.constraint, err.side, err.lam_d) == (0, 0, -1.0, 10.0)
    assert "inside it" in str(err) and "bilateral = true" in str(err)
    with pytest.raises(PullingContact):
        contact_sides(circle, outside, [-0.5])


def test_side_on_the_surface_is_the_desired_force_then_plus(circle: ConstraintSet) -> None:
    assert abs(circle.compute_phi(HANG)[0]) < 1e-12
    np.testing.assert_array_equal(contact_sides(circle, HANG, [10.0]), [1.0])
    np.testing.assert_array_equal(contact_sides(circle, HANG, [-3.0]), [-1.0])
    np.testing.assert_array_equal(contact_sides(circle, HANG, [0.0]), [1.0])
    np.testing.assert_array_equal(contact_sides(circle, HANG, [-3.0], [True]), [0.0])


def test_only_one_row_surfaces_are_unilateral(two_link: Any) -> None:
    """Plane and cylinder rows unilateral by default, a line's two rows bilateral; bilateral =
    True turns a one-row surface off; bilateral = False on a line is refused."""
    p = np.array([1.0, 0.0, -1.0])
    cons = [
        FrameConstraint("tip", Plane(p, [0.0, 0.0, 1.0])),
        FrameConstraint("tip", Line(p, [1.0, 0.0, 0.0])),
    ]
    cs = ConstraintSet(two_link, cons[:1])
    assert unilateral_rows(cs) == [0] and unilateral_rows(cs, [True]) == []
    both = ConstraintSet.__new__(ConstraintSet)  # rows only: no need for a feasible pair
    both.constraints, both.k = tuple(cons), 2
    both.m = 3
    assert unilateral_rows(both) == [0]
    with pytest.raises(InvalidConstraint, match="hold both ways"):
        unilateral_rows(both, [None, False])


def test_bilateral_false_on_a_line_is_refused_in_the_spec() -> None:
    data = {
        "robot": {"urdf": str(TWO_LINK_URDF)},
        "constraint": [
            {"frame": "tip", "surface": "line", "point": [0, 0, 0], "direction": [1, 0, 0],
             "bilateral": False},
        ],
    }  # fmt: skip
    with pytest.raises(SpecError) as info:
        validate_spec(data, "x.toml")
    assert "[[constraint]] #1" in str(info.value) and "only one-row surfaces" in str(info.value)
    data["constraint"][0]["bilateral"] = "yes"
    with pytest.raises(SpecError, match="bilateral"):
        validate_spec(data, "x.toml")


# ------------------------------------------------------------------- statuses (assess)
def synthetic_log(n: int = 100, dt: float = 0.01) -> dict[str, np.ndarray]:
    """Two joints, one position coordinate, one row; perfect tracking, within every limit."""
    t = np.arange(n) * dt
    return {
        "t": t,
        "q": np.column_stack([0.1 * np.sin(t), np.full(n, 0.5)]),
        "v": np.column_stack([0.1 * np.cos(t), np.zeros(n)]),
        "tau": np.column_stack([np.full(n, 5.0), np.full(n, -3.0)]),
        "x2": np.zeros((n, 1)),
        "x2d": np.zeros((n, 1)),
        "lam": np.full((n, 1), 10.0),
        "lam_d": np.full((n, 1), 10.0),
        "phi": np.zeros((n, 1)),
        "V": np.zeros(n),
        "rho": np.zeros(n),
        "width": np.full(n, np.nan),
        "drift": np.zeros(n),
        "limit_lower": np.array([-1.0, -2.0]),
        "limit_upper": np.array([1.0, 2.0]),
        "limit_velocity": np.array([1.0, np.inf]),
        "limit_effort": np.array([10.0, np.inf]),
    }


NAMES = ["shoulder", "elbow"]
TOL = {"position_tolerance": 0.05, "force_tolerance": 2.0, "joint_names": NAMES}


def test_statuses_table_and_completed_set() -> None:
    names = [s for s, _ in STATUSES]
    assert names[0] == "interrupted" and names[-1] == "ok"
    assert names.index("joint_limit") < names.index("poor_tracking") < names.index("ok")
    assert {"ok", "joint_limit", "poor_tracking"} == COMPLETED


def test_a_run_within_everything_is_ok() -> None:
    out = assess(synthetic_log(), "ok", "", **TOL)
    assert out == ("ok", "", [])


def test_tracking_errors_over_the_last_20_percent_decide_poor_tracking() -> None:
    """An error only before the last 20 % does not count; one inside it does (position or
    force), each against its own tolerance; the errors equal the metrics'."""
    log = synthetic_log()
    log["x2"][:79, 0] = 1.0  # ticks 0..78: the last 20 % are ticks 80..99
    assert assess(log, "ok", "", **TOL).status == "ok"
    log["x2"][85, 0] = 0.06
    out = assess(log, "ok", "", **TOL)
    assert out.status == "poor_tracking" and "position error 0.06 > 0.05" in out.reason
    log["x2"][85, 0] = 0.0
    log["lam"][99, 0] = 12.5
    out = assess(log, "ok", "", **TOL)
    assert out.status == "poor_tracking" and "force error 2.5 N > 2 N" in out.reason
    result = SimulationResult("ok", "", log, None, 1.0)
    m = compute_metrics(result, NAMES)
    assert m["force_error_final"] == pytest.approx(2.5) and m["position_error_final"] == 0.0


def test_joint_limit_comes_before_poor_tracking_and_is_measured() -> None:
    log = synthetic_log()
    log["q"][40:43, 0] = [1.02, 1.3, 1.1]  # past the upper limit 1.0 by up to 0.3
    log["lam"][95, 0] = 20.0
    out = assess(log, "ok", "", **TOL)
    assert out.status == "joint_limit"
    assert (
        out.reason.startswith("t = 0.400 s: joint 'shoulder'")
        and "0.3 past its upper" in out.reason
    )
    assert "force error" in out.reason  # both problems are said, the first decides
    m = compute_metrics(SimulationResult(out.status, out.reason, log, None, 1.0), NAMES)
    assert m["joint_limit_violation_max"] == pytest.approx(0.3)


def test_a_cut_short_run_keeps_its_status_and_still_warns() -> None:
    log = synthetic_log()
    log["q"][10, 0] = 5.0
    log["tau"][:7, 0] = 11.0
    out = assess(log, "contact_lost", "t = 0.1 s: contact lost", **TOL)
    assert out.status == "contact_lost" and out.reason == "t = 0.1 s: contact lost"
    assert len(out.warnings) == 1 and "saturated for 0.07 s" in out.warnings[0]


def test_saturation_time_counts_ticks_above_the_effort_limit() -> None:
    """|τ| above the limit at 7 + 3 ticks of joint 0 (both signs; equal to it is not above),
    joint 1 unlimited: 0.10 s per joint 0, 0.10 s in total; a velocity past its limit warns."""
    log = synthetic_log()
    log["tau"][:7, 0] = 10.5
    log["tau"][50:53, 0] = -12.0
    log["tau"][60, 0] = 10.0
    log["tau"][:, 1] = 1e6  # no limit
    log["v"][70, 0] = 1.5
    result = SimulationResult("ok", "", log, None, 1.0)
    out = assess(log, "ok", "", **TOL)
    assert out.status == "ok"  # saturation alone is a warning
    assert any("saturated for 0.1 s" in w and "shoulder 0.1 s (limit 10)" in w for w in out[2])
    assert any("joint 'shoulder' moved at 1.5" in w and "t = 0.700 s" in w for w in out[2])
    m = compute_metrics(result, NAMES)
    assert m["saturation_time_s"] == {"shoulder": pytest.approx(0.1), "elbow": 0.0}
    assert m["saturation_time_total_s"] == pytest.approx(0.1)
    assert m["joint_limit_violation_max"] == 0.0
    log["tau"][80:82, 1] = 0.0
    log["limit_effort"][1] = 1.0
    m = compute_metrics(SimulationResult("ok", "", log, None, 1.0), NAMES)
    assert m["saturation_time_s"]["elbow"] == pytest.approx(0.98)
    assert m["saturation_time_total_s"] == pytest.approx(0.98)  # union, not the sum (1.08)


def test_without_limits_in_the_log_there_are_no_limit_metrics() -> None:
    log = synthetic_log()
    for key in ("limit_lower", "limit_upper", "limit_velocity", "limit_effort"):
        del log[key]
    log["tau"][:, 0] = 1e3
    m = compute_metrics(SimulationResult("ok", "", log, None, 1.0), NAMES)
    assert not {"saturation_time_s", "saturation_time_total_s", "joint_limit_violation_max"} & set(
        m
    )
    assert assess(log, "ok", "", **TOL) == ("ok", "", [])


def test_contact_tolerance_is_round_off_sized() -> None:
    assert 1e-9 <= CONTACT_TOLERANCE <= 1e-5


# ------------------------------------------------------------------ statuses via the CLI
def cli(*args: str) -> subprocess.CompletedProcess[str]:
    res = subprocess.run(
        [sys.executable, "-m", "constrained_control.cli", "simulate", *args],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=300,
        check=False,
    )
    assert "Traceback" not in res.stderr, res.stderr
    return res


def paper_variant(tmp_path: Path, edits: list[tuple[str, str]], name: str = "spec.toml") -> Path:
    text = PAPER.read_text(encoding="utf-8")
    text = text.replace('urdf = "two_link.urdf"', f'urdf = "{TWO_LINK_URDF}"')
    for old, new in edits:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_cli_poor_tracking_at_10_hz_says_so_and_saturates(tmp_path: Path) -> None:
    """Issue 10's false ok: the paper's arm controlled at 10 Hz. The drives saturate at the
    URDF's 200 N m, the force error is hundreds of N: status poor_tracking, exit 2, one error
    line, the saturation a warning, the folder loads with the status and the limit metrics.
    (Measured over 10 s: force error 303 N, elbow saturated 4.6 s, peak command 253 N m.)"""
    spec = paper_variant(tmp_path, [("rate = 1000.0  ", "rate = 10.0  ")])
    out = tmp_path / "run"
    res = cli(str(spec), "--out", str(out), "--quiet")
    assert res.returncode == 2, res.stderr
    errors = [ln for ln in stderr_lines(res.stderr) if ln.startswith("error: ")]
    assert len(errors) == 1 and errors[0].startswith("error: run poor_tracking: over the last")
    assert any(ln.startswith("warning: the drives saturated") for ln in stderr_lines(res.stderr))
    run = load_run(out)
    m = run.metrics
    assert m["status"] == "poor_tracking" and run.meta["simulation_status"] == "poor_tracking"
    assert m["force_error_final"] > 5.0
    assert m["saturation_time_s"]["elbow"] > 0.5 and m["saturation_time_total_s"] > 0.5
    assert m["joint_limit_violation_max"] == 0.0
    assert any("saturated" in w for w in m["warnings"])
    assert np.max(np.abs(run.log["tau"][:, 1])) > 200.0  # commanded; the plant applied 200
    np.testing.assert_array_equal(run.log["limit_effort"], [200.0, 200.0])


def test_cli_limits_off_and_joint_limit_refusal(tmp_path: Path) -> None:
    """An amplitude of 20 rad against ±6.3 rad: refused before the run, one line naming the
    time, the joint and the limit (exit 2, nothing written); with [robot] limits = false the
    check is off and the run has no limit metrics."""
    spec = paper_variant(tmp_path, [("amplitude = 0.9", "amplitude = 20.0")])
    res = cli(str(spec), "--out", str(tmp_path / "a"), "--quiet", "--duration", "2")
    assert res.returncode == 2
    lines = stderr_lines(res.stderr)
    assert len(lines) == 1, lines
    assert re.search(r"joint 'shoulder' to \S+ rad at t = \S+ s, past its upper position "
                     r"limit 6\.3 rad", lines[0]), lines[0]  # fmt: skip
    assert not (tmp_path / "a" / "metrics.json").exists()
    off = paper_variant(
        tmp_path,
        [("amplitude = 0.9", "amplitude = 20.0"), ("gravity = [", "limits = false\ngravity = [")],
        "off.toml",
    )
    res = cli(str(off), "--out", str(tmp_path / "b"), "--quiet", "--duration", "1")
    metrics = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert "saturation_time_s" not in metrics and "joint_limit_violation_max" not in metrics
    assert metrics["run"]["limits"] is False
    assert metrics["status"] in ("ok", "poor_tracking", "diverged"), metrics["reason"]
    assert res.returncode == (0 if metrics["status"] == "ok" else 2)


CONSTANT = REPO / "robots" / "two_link" / "paper_constant_layer.toml"


def constant_variant(tmp_path: Path, edits: list[tuple[str, str]], name: str) -> Path:
    text = CONSTANT.read_text(encoding="utf-8")
    text = text.replace('urdf = "two_link.urdf"', f'urdf = "{TWO_LINK_URDF}"')
    for old, new in edits:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


UNILATERAL = (
    next(ln for ln in CONSTANT.read_text().splitlines() if ln.startswith("bilateral")),
    "",
)


def test_cli_contact_lost_is_written_and_marked(tmp_path: Path) -> None:
    """The constant-layer paper run made unilateral, with an elbow torque step of −10 N m at
    t = 1.0005 s: λ falls by √2 · 10 N from ≈ 10 N to ≈ −4.1 N (tests/test_simulation.py), a
    pull. From the CLI: exit 2, one ``error: run contact_lost`` line with the time and row, the
    folder loads with the event in its log, and the figures are written."""
    spec = constant_variant(
        tmp_path,
        [
            UNILATERAL,
            ('kind = "constant"\nvalue = [1.0, 1.0]', 'kind = "step"\nvalue = [0.0, -10.0]\n'
             "time = 1.0005"),
        ],
        "lost.toml",
    )  # fmt: skip
    out = tmp_path / "run"
    res = cli(str(spec), "--out", str(out), "--quiet", "--duration", "1.5")
    assert res.returncode == 2, res.stderr
    errors = [ln for ln in stderr_lines(res.stderr) if ln.startswith("error: ")]
    assert len(errors) == 1, errors
    assert errors[0].startswith("error: run contact_lost: t = 1.001 s: contact lost on row 0")
    assert "everything up to then" in errors[0]
    run = load_run(out)
    assert run.metrics["status"] == "contact_lost" and run.metrics["run"]["contact_sides"] == [1.0]
    t_lost, row, lam = run.log["contact_lost"]
    assert (t_lost, row) == (pytest.approx(1.001, abs=1e-12), 0.0)
    assert lam == pytest.approx(float(run.log["lam"][-1, 0]) - 10.0 * math.sqrt(2.0), abs=0.05)
    assert run.log["t"][-1] == pytest.approx(1.0)
    assert (out / "fig4_force_error.png").is_file()


def test_cli_refuses_a_pulling_desired_force_and_a_bad_locked_value(tmp_path: Path) -> None:
    """Start outside the circle (elbow 1.2 rad < π/2: h > 0, the surface pushes outward) with
    λd = −10 N (a pull): one line naming the constraint and the fix, nothing written. A joint
    locked past its URDF limit (±6.3 rad): one line with the limits."""
    spec = constant_variant(
        tmp_path,
        [
            UNILATERAL,
            ("elbow = 1.5707963267948966", "elbow = 1.2"),
            ("force = 10.0", "force = -10.0"),
        ],
        "pull.toml",
    )
    res = cli(str(spec), "--out", str(tmp_path / "a"), "--quiet", "--duration", "1")
    lines = stderr_lines(res.stderr)
    assert res.returncode == 2 and len(lines) == 1, lines
    assert "[[constraint]] #1" in lines[0] and "would pull" in lines[0], lines[0]
    assert "outside it" in lines[0] and "bilateral = true" in lines[0]
    assert not (tmp_path / "a" / "metrics.json").exists()
    locked = constant_variant(
        tmp_path, [("gravity = [", "locked_joints = { elbow = 7.0 }\ngravity = [")], "lock.toml"
    )
    res = cli(str(locked), "--out", str(tmp_path / "b"), "--quiet", "--duration", "1")
    lines = stderr_lines(res.stderr)
    assert res.returncode == 2 and len(lines) == 1, lines
    assert "'elbow' is locked at 7" in lines[0] and "[-6.3, 6.3]" in lines[0], lines[0]


def test_a_contact_lost_during_the_force_ramp_says_so() -> None:
    """A ramp from 0 N leaves a one-sided contact no preload: the hint names the ramp and the
    desired force then, not "raise the desired force" (already rising)."""
    from constrained_control.simulation.outcome import ContactEvent, contact_reason

    event = ContactEvent(time=0.0, row=0, lam=-1.91, side=1.0)
    during = contact_reason(event, "link_eef: plane", lam_d=0.0, ramp_time=0.5)
    assert "still ramping up from 0 N" in during and "force_ramp = 0.5 s" in during
    assert "drop force_ramp" in during and "raise the desired force" not in during
    after = contact_reason(event._replace(time=0.7), "link_eef: plane", lam_d=10.0, ramp_time=0.5)
    assert "raise the desired force" in after and "ramping" not in after
    assert "\n" not in during and "\n" not in after
    # the commanded feed-forward is proposed only when it is not the one in use
    paper = contact_reason(event._replace(time=0.7), "row", 10.0, 0.0, "desired")
    assert 'force_feedforward = "commanded"' in paper
    assert "force_feedforward" not in contact_reason(event, "row", 10.0, 0.0, "commanded")


def test_a_contact_lost_to_the_papers_feedforward_names_the_commanded_one() -> None:
    """The UR10 of examples/arms_without_tuning.py (the README's recipe) with the inertia-weighted
    layer and (20)'s desired feed-forward: the motion law's catch-up at t = 0 (the reference
    moves, the arm is at rest) pushes λ to 51 N and then through 0 at t ≈ 0.048 s; the reason
    names force_feedforward = "commanded", with which the same run keeps the contact
    (λ > 5 N over the first second)."""
    import warnings

    from constrained_control.experiment import build_experiment
    from constrained_control.scenario import Scenario

    from conftest import EXAMPLES, _import_example

    recipe = _import_example("arms_without_tuning").recipe
    results = {}
    for feedforward in ("desired", "commanded"):
        spec = recipe("ur10", "inertia", feedforward)
        spec["simulation"] = {"duration": 1.0}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            exp = build_experiment(Scenario.from_dict(spec, base_dir=EXAMPLES))
        results[feedforward] = exp.run()
    lost = results["desired"]
    assert lost.status == "contact_lost" and 0.0 < float(lost.log["t"][-1]) < 0.2, lost.reason
    assert 'force_feedforward = "commanded"' in lost.reason and "\n" not in lost.reason
    kept = results["commanded"]
    assert kept.status == "ok", kept.reason
    assert float(kept.log["lam"][1:, 0].min()) > 5.0
