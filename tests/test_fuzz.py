"""A seeded fuzz of the command line: mutated specs, hostile URDFs, signals while running or
writing, and two runs into one folder.

Every outcome must be one of:

- **ok**: exit 0, and the run folder loads (``load_run``) with status ``ok``;
- **refused**: exit 2 and exactly one ``error:`` line on stderr (besides ``warning:`` lines,
  the "simulating ..." line and the one-time compilation notice), bounded, no traceback, and
  nothing half-written: the folder has no ``metrics.json``, or it loads;
- **failed run**: exit 2, one ``error: run <status>`` line, and the folder loads with that
  status (what was computed is written);
- **interrupted** (signal cases): exit 130 or killed, and the folder holds either the previous
  complete run or the new one — never a half-written one.

The counts of each outcome are printed (``pytest -s tests/test_fuzz.py``) and quoted in the
README's "Errors" section. Seeded: the same cases run every time.
"""

from __future__ import annotations

import random
import re
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest

from constrained_control.errors import DamagedRun
from constrained_control.outputs import load_run

from conftest import ROBOTS, billion_laughs, stderr_lines

SEED = 20261215
PAPER = ROBOTS / "two_link" / "paper.toml"
CONSTANT = ROBOTS / "two_link" / "paper_constant_layer.toml"
TWO_LINK_URDF = ROBOTS / "two_link" / "two_link.urdf"
#: The CLI bounds its messages at about this many characters (cli.MESSAGE_LIMIT and margin).
MESSAGE_BOUND = 1500
SECRET = "root:x:0:0:constrained-control-fuzz-secret"
JOBS = 2


@dataclass(frozen=True)
class Outcome:
    case: str
    kind: str  # ok, refused, failed_run, interrupted, or BAD
    detail: str


def _cli(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "constrained_control.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def classify(case: str, rc: int, stderr: str, out: Path | None) -> Outcome:
    """Which of the admissible outcomes this is, or BAD with the reason."""
    if "Traceback" in stderr:
        return Outcome(case, "BAD", f"traceback (exit {rc}): {stderr[-600:]}")
    lines = stderr_lines(stderr)
    errors = [ln for ln in lines if ln.startswith("error: ")]
    others = [ln for ln in lines if not ln.startswith(("error: ", "warning: ", "simulating "))]
    if others:
        return Outcome(case, "BAD", f"stray stderr lines: {others[:3]}")
    if any(len(ln) > MESSAGE_BOUND for ln in lines):
        return Outcome(case, "BAD", "an unbounded message")
    loaded = None
    if out is not None and (out / "metrics.json").exists():
        try:
            loaded = load_run(out)
        except DamagedRun as exc:
            return Outcome(case, "BAD", f"the folder does not load: {exc}")
    if rc == 0:
        if errors:
            return Outcome(case, "BAD", f"exit 0 with {errors}")
        if out is not None and (loaded is None or loaded.metrics["status"] != "ok"):
            return Outcome(case, "BAD", "exit 0 without an ok run folder")
        return Outcome(case, "ok", "")
    if rc == 2:
        if len(errors) != 1:
            return Outcome(case, "BAD", f"exit 2 with {len(errors)} error lines: {lines[:4]}")
        if errors[0].startswith("error: run "):
            status = errors[0].split()[2].rstrip(":")
            if loaded is None or loaded.metrics["status"] != status:
                return Outcome(case, "BAD", f"{errors[0][:120]} but the folder does not say so")
            return Outcome(case, "failed_run", status)
        return Outcome(case, "refused", errors[0][:160])
    if rc in (130, -signal.SIGKILL, -signal.SIGTERM):
        return Outcome(case, "interrupted", "" if loaded is None else loaded.metrics["status"])
    return Outcome(case, "BAD", f"exit {rc}: {lines[-3:]}")


def _report(title: str, outcomes: list[Outcome]) -> None:
    counts = Counter(o.kind for o in outcomes)
    print(
        f"\nfuzz {title}: {len(outcomes)} cases: "
        + ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
    )
    bad = [o for o in outcomes if o.kind == "BAD"]
    assert not bad, "\n".join(f"{o.case}: {o.detail}" for o in bad)


# ------------------------------------------------------------------------- spec mutations
_VALUES = [
    "-1", "0", "1e300", "-1e300", "nan", "inf", "-inf", "5e-324", "-5", "1e9", '"text"',
    "true", "[]", "[1, 2, 3]", "{ a = 1 }", '"' + "x" * 300 + '"', "[nan, 1.0]", '""',
]  # fmt: skip
_KEY_LINE = re.compile(r"^(\s*)([A-Za-z_][\w.]*)(\s*=\s*)(.+?)(\s*#.*)?$")


def mutate_spec(text: str, rng: random.Random) -> tuple[str, str]:
    """One seeded mutation of a spec's text, and what it was."""
    lines = text.splitlines()
    keyed = [
        i for i, ln in enumerate(lines) if _KEY_LINE.match(ln) and not ln.lstrip().startswith("#")
    ]
    headers = [i for i, ln in enumerate(lines) if ln.startswith("[")]
    op = rng.choice(
        ["value", "value", "value", "delete", "duplicate", "rename", "table", "truncate", "garbage"]
    )
    if op in ("value", "delete", "duplicate", "rename"):
        i = rng.choice(keyed)
        m = _KEY_LINE.match(lines[i])
        assert m is not None
        indent, key, eq, _, _ = m.groups()
        if op == "value":
            new = rng.choice(_VALUES)
            lines[i] = f"{indent}{key}{eq}{new}"
            what = f"{key} = {new[:20]}"
        elif op == "delete":
            del lines[i]
            what = f"{key} deleted"
        elif op == "duplicate":
            lines.insert(i, lines[i])
            what = f"{key} twice"
        else:
            typo = key[:-1] + chr(ord(key[-1]) ^ 1) if len(key) > 1 else key + "x"
            lines[i] = f"{indent}{typo}{eq}{m.group(4)}"
            what = f"{key} -> {typo}"
    elif op == "table":
        i = rng.choice(headers)
        lines[i] = lines[i].replace("]", "_x]", 1)
        what = f"table {lines[i]}"
    elif op == "truncate":
        cut = rng.randrange(1, len(text))
        return text[:cut], f"truncated at {cut}"
    else:
        i = rng.randrange(len(lines))
        junk = "".join(rng.choice("=[]{}\"'\\#\x00\x7f é") for _ in range(12))
        lines.insert(i, junk)
        what = "garbage line"
    return "\n".join(lines) + "\n", what


def _spec_case(index: int, folder: Path) -> Outcome:
    rng = random.Random(SEED * 1000 + index)
    base = rng.choice([PAPER, CONSTANT])
    text, what = mutate_spec(base.read_text(), rng)
    case_dir = folder / f"spec{index}"
    case_dir.mkdir()
    shutil.copy(TWO_LINK_URDF, case_dir / "two_link.urdf")
    spec = case_dir / "spec.toml"
    spec.write_text(text, encoding="utf-8", errors="surrogateescape")
    case = f"spec #{index} ({base.name}: {what})"
    if index % 2:
        res = _cli("inspect", str(spec))
        return classify(case, res.returncode, res.stderr, None)
    out = case_dir / "run"
    res = _cli("simulate", str(spec), "--out", str(out), "--duration", "0.02", "--quiet")
    return classify(case, res.returncode, res.stderr, out)


def test_fuzz_spec_mutations(tmp_path: Path) -> None:
    with ThreadPoolExecutor(JOBS) as pool:
        outcomes = list(pool.map(lambda i: _spec_case(i, tmp_path), range(24)))
    _report("spec mutations", outcomes)
    kinds = Counter(o.kind for o in outcomes)
    assert kinds["refused"] >= 6  # the fuzz does reach the validation, not only happy paths


# ------------------------------------------------------------------------- hostile URDFs
def _urdf_attacks(rng: random.Random, folder: Path) -> list[tuple[str, str]]:
    text = TWO_LINK_URDF.read_text()
    secret = folder / "secret.txt"
    secret.write_text(SECRET)
    mesh = '<visual><geometry><mesh filename="{}"/></geometry></visual>'
    inject = text.replace("</link>", mesh + "</link>", 1)
    cut = rng.randrange(50, len(text) - 50)
    flipped = list(text)
    for _ in range(8):
        flipped[rng.randrange(len(flipped))] = rng.choice('<>"&\x00/')
    return [
        ("billion laughs", billion_laughs()),
        ("5000-link chain", _chain(5000)),
        (
            "NaN origin",
            text.replace('<origin xyz="1 0 0" rpy="0 0 0"/>', '<origin xyz="nan 0 0"/>', 1),
        ),
        ("negative mass", text.replace('<mass value="0.8"/>', '<mass value="-0.8"/>')),
        ("mesh by absolute path", inject.format(str(secret))),
        ("mesh by ../", inject.format("../" * 12 + str(secret).lstrip("/"))),
        ("mesh by package://..", inject.format("package://../../" + str(secret).lstrip("/"))),
        (f"truncated at {cut}", text[:cut]),
        ("8 bytes flipped", "".join(flipped)),
        ("empty", ""),
    ]


def _chain(n: int) -> str:
    parts = ['<robot name="chain">', '<link name="l0"/>']
    for i in range(1, n + 1):
        parts.append(
            f'<link name="l{i}"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" '
            f'iyy="0.1" iyz="0" izz="0.1"/></inertial></link><joint name="j{i}" type="revolute">'
            f'<parent link="l{i - 1}"/><child link="l{i}"/><origin xyz="0 0 0.1"/>'
            '<axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
        )
    return "\n".join([*parts, "</robot>"])


def _urdf_case(index: int, name: str, urdf: str, folder: Path) -> Outcome:
    case_dir = folder / f"urdf{index}"
    case_dir.mkdir()
    (case_dir / "two_link.urdf").write_text(urdf, encoding="utf-8", errors="surrogateescape")
    spec = case_dir / "spec.toml"
    spec.write_text(PAPER.read_text())
    out = case_dir / "run"
    res = _cli("simulate", str(spec), "--out", str(out), "--duration", "0.02", "--quiet")
    outcome = classify(f"urdf #{index} ({name})", res.returncode, res.stderr, out)
    leaked = [p.name for p in out.glob("*") if p.is_file() and SECRET.encode() in p.read_bytes()]
    if leaked:
        return Outcome(outcome.case, "BAD", f"the secret file leaked into {leaked}")
    return outcome


def test_fuzz_hostile_urdfs(tmp_path: Path) -> None:
    attacks = _urdf_attacks(random.Random(SEED), tmp_path)
    with ThreadPoolExecutor(JOBS) as pool:
        outcomes = list(pool.map(lambda a: _urdf_case(a[0], *a[1], tmp_path), enumerate(attacks)))
    _report("hostile URDFs", outcomes)
    assert Counter(o.kind for o in outcomes)["refused"] >= 7


# ------------------------------------------------------------------------- signals
@pytest.fixture(scope="module")
def complete_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A complete earlier run (the 'previous run' a killed rerun must leave intact)."""
    out = tmp_path_factory.mktemp("fuzz") / "previous"
    res = _cli("simulate", str(CONSTANT), "--out", str(out), "--duration", "0.2", "--quiet")
    assert res.returncode == 0, res.stderr
    return out


def _signal_case(index: int, complete: Path, folder: Path) -> Outcome:
    rng = random.Random(SEED + 7 * index)
    out = folder / f"sig{index}"
    shutil.copytree(complete, out)
    sig = rng.choice([signal.SIGTERM, signal.SIGKILL])
    delay = rng.uniform(1.0, 6.0)
    proc = subprocess.Popen(
        [sys.executable, "-m", "constrained_control.cli", "simulate", str(CONSTANT), "--out",
         str(out), "--duration", "2", "--quiet"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    time.sleep(delay)
    proc.send_signal(sig)
    try:
        _, stderr = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        proc.kill()
        return Outcome(f"signal #{index}", "BAD", f"{sig.name} after {delay:.1f} s: no exit")
    case = f"signal #{index} ({sig.name} after {delay:.1f} s)"
    outcome = classify(case, proc.returncode, stderr, out)
    if outcome.kind in ("BAD",):
        return outcome
    try:  # the previous complete run or the new complete one, never a mixture
        run = load_run(out)
    except DamagedRun as exc:
        return Outcome(case, "BAD", f"neither run is left: {exc}")
    return Outcome(case, outcome.kind, run.metrics["status"])


def test_fuzz_signals_while_running_and_writing(tmp_path: Path, complete_run: Path) -> None:
    with ThreadPoolExecutor(JOBS) as pool:
        outcomes = list(pool.map(lambda i: _signal_case(i, complete_run, tmp_path), range(6)))
    _report("signals", outcomes)


# ------------------------------------------------------------------------- shared folder
def _launch(out: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "constrained_control.cli", "simulate", str(CONSTANT), "--out",
         str(out), "--duration", "0.5", "--quiet"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def test_fuzz_two_runs_into_one_folder(tmp_path: Path) -> None:
    """Two runs started 0–3 s apart into one folder: the second waits for a briefly held lock
    or is refused naming the holder; the folder ends as one complete run, never a mixture."""
    outcomes = []
    rng = random.Random(SEED)
    for trial in range(2):
        out = tmp_path / f"shared{trial}"
        first = _launch(out)
        time.sleep(rng.uniform(0.0, 3.0))
        second = _launch(out)
        for name, proc in (("first", first), ("second", second)):
            _, err = proc.communicate(timeout=300)
            outcome = classify(f"two runs #{trial} ({name})", proc.returncode, err, out)
            if outcome.kind == "refused" and "another run" not in outcome.detail:
                outcome = Outcome(
                    outcome.case, "BAD", f"refused for another reason: {outcome.detail}"
                )
            outcomes.append(outcome)
        assert load_run(out).metrics["status"] == "ok"
    _report("two runs into one folder", outcomes)
