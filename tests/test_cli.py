"""The ``constrained-control`` command line, run as a subprocess: ``inspect`` reports, and bad
input gives exit code 2 and exactly one ``error: ...`` line on stderr, never a traceback."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import CYL, INIT, ROBOT, billion_laughs, cylinder, stderr_lines

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "robots" / "two_link" / "paper.toml"
TWO_LINK_URDF = REPO / "robots" / "two_link" / "two_link.urdf"


def run_cli(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "constrained_control.cli", *args],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=timeout,
        check=False,
    )


def test_inspect_paper_text() -> None:
    res = run_cli("inspect", str(PAPER))
    assert res.returncode == 0, res.stderr
    # Nothing on stderr but, on a machine where the loop is not compiled yet, the one-line
    # announcement that it is being compiled.
    assert stderr_lines(res.stderr) == [], res.stderr
    out = res.stdout
    assert "force q1 = ['elbow']" in out
    assert "position q2 = ['shoulder']" in out
    phi = re.search(r"\|Phi\|\s+(\S+) m", out)
    eig = re.search(r"eig\(M2\*\)\s+\[([^\]]*)\]", out)
    skew = re.search(r"skew\s+\|N \+ N\^T\| / scale = (\S+)", out)
    kkt = re.search(r"vs KKT\s+qdd rel\. err (\S+), lambda rel\. err (\S+)", out)
    assert phi and eig and skew and kkt, out
    assert float(phi.group(1)) < 1e-12
    eigenvalues = [float(x) for x in eig.group(1).split()]
    assert len(eigenvalues) == 1 and eigenvalues[0] > 0
    assert float(skew.group(1)) < 1e-6
    assert float(kkt.group(1)) < 1e-9
    assert float(kkt.group(2)) < 1e-9


def test_inspect_paper_json() -> None:
    res = run_cli("inspect", "--json", str(PAPER))
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    assert report["robot"] == "two_link"
    assert report["nv"] == 2 and report["m"] == 1
    assert report["force_coordinates"] == ["elbow"]
    assert report["position_coordinates"] == ["shoulder"]
    assert report["partition_fixed"] is True
    assert report["kkt_qdd_error"] < 1e-9
    assert report["kkt_lambda_error"] < 1e-9
    assert report["phi_max"] < 1e-12
    assert len(report["M2_eigenvalues"]) == 1 and report["M2_eigenvalues"][0] > 0
    assert report["skew_residual"] < 1e-6
    assert report["cond_J1"] == pytest.approx(1.0)


def test_inspect_json_is_deterministic() -> None:
    first = json.loads(run_cli("inspect", "--json", str(PAPER)).stdout)
    second = json.loads(run_cli("inspect", "--json", str(PAPER)).stdout)
    assert first == second


# Each case: (file name -> text to write in tmp_path, spec file to inspect, culprits in the line).
BAD_INPUTS = [
    pytest.param({}, "missing.toml", ["missing.toml", "not found"], id="missing_file"),
    pytest.param(
        {"bad.toml": "[robot\n" + CYL},
        "bad.toml",
        ["bad.toml", "malformed TOML"],
        id="malformed_toml",
    ),
    pytest.param(
        {"spec.toml": ROBOT + cylinder(frame="tipp") + INIT},
        "spec.toml",
        ["spec.toml", "'tipp'", "valid frames", "tip"],
        id="unknown_frame",
    ),
    pytest.param(
        {"spec.toml": ROBOT + 'urdff = "x.urdf"\n' + CYL + INIT},
        "spec.toml",
        ["spec.toml", "[robot]", "'urdff'", "'urdf'"],
        id="unknown_key",
    ),
    pytest.param(
        {"spec.toml": ROBOT + cylinder(radius="5.0") + INIT},
        "spec.toml",
        ["spec.toml", "|Phi| = "],
        id="unreachable_surface",
    ),
    pytest.param(
        {"spec.toml": ROBOT + CYL + '[partition]\nforce_coordinates = ["shoulder"]\n' + INIT},
        "spec.toml",
        ["spec.toml", "cond(J1)", "'shoulder'"],
        id="singular_partition",
    ),
    pytest.param(
        {"bomb.urdf": billion_laughs(), "spec.toml": '[robot]\nurdf = "bomb.urdf"\n' + CYL},
        "spec.toml",
        ["bomb.urdf", "DOCTYPE"],
        id="entity_expansion_urdf",
    ),
    pytest.param(
        {"spec.toml": '[robot]\nexample = "ur55"\n' + CYL},
        "spec.toml",
        ["'ur55'", "ur5,"],
        id="unknown_example",
    ),
    pytest.param(
        {"spec.toml": '[robot]\nurdf = "nowhere.urdf"\n' + CYL},
        "spec.toml",
        ["nowhere.urdf", "not found"],
        id="missing_urdf",
    ),
]


@pytest.mark.parametrize(("files", "spec", "culprits"), BAD_INPUTS)
def test_bad_input_one_error_line(
    tmp_path: Path, files: dict[str, str], spec: str, culprits: list[str]
) -> None:
    shutil.copy(TWO_LINK_URDF, tmp_path / "two_link.urdf")
    for name, text in files.items():
        (tmp_path / name).write_text(text, encoding="utf-8")
    start = time.perf_counter()
    res = run_cli("inspect", str(tmp_path / spec), timeout=30.0)
    elapsed = time.perf_counter() - start
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    assert "Traceback" not in res.stderr
    assert res.stdout == ""
    lines = stderr_lines(res.stderr)
    assert len(lines) == 1, res.stderr
    assert res.stderr.endswith(lines[0] + "\n")
    line = lines[0]
    assert line.startswith("error: "), line
    for culprit in culprits:
        assert culprit in line, f"{culprit!r} not in {line!r}"
    assert elapsed < 20.0


def test_console_script_version() -> None:
    script = Path(sys.executable).parent / "constrained-control"
    if not script.exists():
        pytest.skip("console script not installed next to this interpreter")
    res = subprocess.run(
        [str(script), "--version"], capture_output=True, text=True, timeout=60, check=False
    )
    assert res.returncode == 0
    assert re.fullmatch(r"constrained-control \d+\.\d+\.\d+\S*\n", res.stdout), res.stdout


def test_every_subcommand_has_a_description_and_documented_options() -> None:
    """``COMMAND --help`` says what the command does (a description, not only the usage) and
    every option has a help text."""
    import argparse

    from constrained_control.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert set(sub.choices) == {"inspect", "simulate", "sweep", "replay"}
    for name, p in sub.choices.items():
        assert p.description and len(p.description) > 80, name
        for action in p._actions:
            if action.dest != "help":
                assert action.help, (name, action.dest)
    res = run_cli("simulate", "--help")
    assert res.returncode == 0 and "--live" in res.stdout and "--speed X" in res.stdout
    assert "truth plant" in res.stdout  # the description is printed


def test_readme_usage_lines_match_the_parser() -> None:
    """The README's "Command line" block has one usage line per subcommand, naming every
    option and positional argument the parser has (so --live, --speed ... are not missing)."""
    import argparse

    from constrained_control.cli import build_parser

    readme = (REPO / "README.md").read_text(encoding="utf-8")
    block = readme.split("## Command line", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    usage = {}
    for line in block.replace("\\\n", " ").splitlines():
        words = line.split()
        if len(words) >= 2 and words[0] == "constrained-control":
            usage[words[1]] = line
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, p in sub.choices.items():
        assert name in usage, f"no usage line for {name}"
        for action in p._actions:
            if action.dest == "help":
                continue
            shown = action.option_strings[0] if action.option_strings else action.metavar
            assert shown and shown in usage[name], (name, shown, usage[name])
            if action.option_strings and action.metavar:
                assert f"{shown} {action.metavar}" in usage[name], (name, shown)


# ------------------------------------------------------------------ tool point and tool axis
UR5 = '[robot]\nexample = "ur5"\n'
UR5_INIT = "[initial]\nq = [0.0, -1.2, 1.5, -1.9, -1.57, 0.3]\n"
#: tool0's z axis and origin at UR5_INIT, to 1e-4 (a plane normal to z keeps the axis aligned)
TOOL_Z = "[0.0292, 0.0008, -0.9996]"
TOOL0 = "[0.6257, 0.1092, 0.2899]"


def _plane(extra: str, normal: str = "[0.0, 0.0, 1.0]", point: str = TOOL0) -> str:
    return (
        f'[[constraint]]\nframe = "tool0"\nsurface = "plane"\npoint = {point}\n'
        f"normal = {normal}\n{extra}"
    )


TOOL_INPUTS = [
    pytest.param(_plane("offset = [0.0, 0.1]\n"), ["[[constraint]] #1", "'offset'", "3 finite"],
                 id="offset_length"),
    pytest.param(_plane('offset = [0.0, "x", 0.1]\n'), ["'offset'", "3 finite"], id="offset_text"),
    pytest.param(_plane("axis = [0.0, 1.0]\n"), ["'axis'", "3 finite numbers", "frame's axes"],
                 id="axis_length"),
    pytest.param(_plane("axis = [0.0, 0.0, 0.0]\n"), ["'axis'", "zero vector"], id="axis_zero"),
    pytest.param(
        '[[constraint]]\nframe = "tool0"\nsurface = "line"\npoint = [0.4, 0.1, 0.4]\n'
        "direction = [1.0, 0.0, 0.0]\naxis = [0.0, 0.0, 1.0]\n",
        ["'axis'", "one normal", "'line' has 2 rows"],
        id="axis_on_line",
    ),
    pytest.param(
        '[[constraint]]\nframe = "tool0"\nsurface = "orientation"\naxis = [0.0, 0.0, 1.0]\n'
        "direction = [0.0, 0.0, -1.0]\ntool_axis = [0.0, 0.0, 1.0]\n",
        ["'tool_axis'", "'orientation' holds the frame's rotation"],
        id="axis_on_orientation",
    ),
    pytest.param(
        _plane("axis = [0.0, 0.0, 1.0]\ntool_axis = [0.0, 0.0, 1.0]\n"),
        ["given twice"],
        id="axis_twice",
    ),
    pytest.param(
        _plane("axis = [0.0, 0.0, 1.0]\n", normal=TOOL_Z),
        ["[initial]", "'tool0'", "points away from the plane", "180 degrees"],
        id="axis_points_away",
    ),
    pytest.param(
        '[[constraint]]\nframe = "tool0"\nsurface = "orientation"\nfull = true\n',
        ["[[constraint]] #1", "full = true needs rpy"],
        id="orientation_without_rpy",
    ),
    pytest.param(
        '[[constraint]]\nframe = "tool0"\nsurface = "orientation"\naxis = [0.0, 0.0, 1.0]\n'
        "direction = [0.0, 0.0, 0.0]\n",
        ["[[constraint]] #1", "'direction'", "zero vector"],
        id="orientation_direction_zero",
    ),
    pytest.param(
        '[[constraint]]\nframe = "tool0"\nsurface = "orientation"\naxis = [0.0, 0.0, 1.0]\n'
        "direction = [0.0, 0.0, -1.0]\noffset = [0.0, 0.0, 0.1]\n",
        ["[[constraint]] #1", "'offset'", "no tool point changes"],
        id="orientation_with_offset",
    ),
]  # fmt: skip


@pytest.mark.parametrize(("table", "culprits"), TOOL_INPUTS)
def test_bad_tool_point_and_axis_one_error_line(
    tmp_path: Path, table: str, culprits: list[str]
) -> None:
    spec = tmp_path / "spec.toml"
    spec.write_text(UR5 + table + UR5_INIT, encoding="utf-8")
    res = run_cli("inspect", str(spec), timeout=300.0)
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    assert "Traceback" not in res.stderr and res.stdout == ""
    lines = stderr_lines(res.stderr)
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    for culprit in culprits:
        assert culprit in lines[0], f"{culprit!r} not in {lines[0]!r}"


def test_inspect_reports_the_tool_point_and_axis(tmp_path: Path) -> None:
    """A tool point 10 cm along tool0's z, its z axis normal to a plane: three rows, the axis
    rows' λ in N m."""
    spec = tmp_path / "spec.toml"
    normal = "[-0.0292, -0.0008, 0.9996]"  # −(tool z): the tool presses into the plane
    point = "[0.6287, 0.1093, 0.1899]"  # 10 cm below tool0
    table = _plane("offset = [0.0, 0.0, 0.1]\naxis = [0.0, 0.0, 1.0]\n", normal, point)
    spec.write_text(UR5 + table + UR5_INIT, encoding="utf-8")
    res = run_cli("inspect", "--json", str(spec), timeout=300.0)
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    assert report["m"] == 3
    assert report["constraints"] == ["tool0: plane (offset [0, 0, 0.1] m, axis [0, 0, 1])"]
    assert report["row_labels"] == ["tool0: plane", "tool0: plane axis[0]", "tool0: plane axis[1]"]
    assert report["row_units"] == ["N", "N m", "N m"]
    assert report["phi_max"] < 1e-12 and report["kkt_lambda_error"] < 1e-9
    text = run_cli("inspect", str(spec), timeout=300.0).stdout
    assert "tool0: plane axis[0] [N m]" in text and "[N, N m, N m] at rest" in text
    assert "(m; dimensionless rotation rows)" in text


def test_a_signal_while_the_modules_load_is_deferred_to_a_safe_point() -> None:
    """While deferred, SIGTERM is only recorded (so it cannot surface inside a C extension's
    import as "ImportError: initialization failed", seen on a cold machine); arming then
    raises the interrupt, naming it. Armed, the first signal raises at once."""
    import os
    import signal

    from constrained_control.cli import _Signals

    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        signals = _Signals()
        signals.install(deferred=True)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)
        assert [name for name, _ in signals.received] == ["SIGTERM"]
        with pytest.raises(KeyboardInterrupt, match="SIGTERM while loading"):
            signals.arm()
        fresh = _Signals()
        fresh.install(deferred=True)
        fresh.arm()  # nothing received: armed, no raise
        with pytest.raises(KeyboardInterrupt, match="SIGINT"):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)


def test_an_interrupt_wrapped_by_a_library_is_an_interrupt(monkeypatch, capsys) -> None:
    """An ImportError whose cause is the KeyboardInterrupt (what a C extension's failed
    initialisation raises) ends the command as interrupted: exit 130, one line, no traceback.
    Any other exception is not swallowed."""
    from constrained_control import cli

    def interrupted_import(args):
        try:
            raise KeyboardInterrupt("SIGTERM")
        except KeyboardInterrupt as exc:
            raise ImportError("initialization failed") from exc

    monkeypatch.setattr(cli, "_cmd_inspect", interrupted_import)
    assert cli.main(["inspect", "x.toml"]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: interrupted (SIGTERM)"]

    def broken(args):
        raise ImportError("something else")

    monkeypatch.setattr(cli, "_cmd_inspect", broken)
    with pytest.raises(ImportError, match="something else"):
        cli.main(["inspect", "x.toml"])


def test_argparse_refusals_are_one_error_line(capsys) -> None:
    """argparse printed a usage block and a second ``prog: error:`` prefix; now one line."""
    from constrained_control import cli

    for argv in (["simulate"], ["inspect", "a.toml", "--bogus"], ["sweep", "a.toml"], []):
        with pytest.raises(SystemExit) as info:
            cli.main(argv)
        assert info.value.code == 2
        err = capsys.readouterr().err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: constrained-control"), err
        assert "usage:" not in err and "--help" in lines[0]


def test_only_a_command_line_process_records_signals_while_loading(monkeypatch) -> None:
    """The package's first import records SIGINT/SIGTERM in the CLI's process only (any other
    program keeps its handlers); the CLI then ends as interrupted (tests/test_fuzz.py)."""
    import signal

    from constrained_control import _early

    cases = [
        (["python", "-m", "constrained_control.cli", "inspect", "a"], ["-m"], True),
        (["python", "/b/constrained-control", "simulate"], ["/b/constrained-control"], True),
        (["python", "-m", "constrained_control.viz.server", "1"], ["-m"], False),
        (["python", "-m", "pytest"], ["/venv/bin/pytest"], False),
        (["python", "script.py"], ["script.py"], False),
    ]  # fmt: skip
    for orig, argv, expected in cases:
        monkeypatch.setattr(sys, "orig_argv", orig)
        monkeypatch.setattr(sys, "argv", argv)
        assert _early.cli_process() is expected, orig
    assert signal.getsignal(signal.SIGTERM) is not _early._record  # pytest imported it
