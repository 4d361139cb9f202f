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

import hashlib
import json
import os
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

import numpy as np
import pytest

from constrained_control.errors import DamagedRun
from constrained_control.outputs import load_run

from conftest import ROBOTS, billion_laughs, stderr_lines

SEED = 20261215
PAPER = ROBOTS / "two_link" / "paper.toml"
CONSTANT = ROBOTS / "two_link" / "paper_constant_layer.toml"
BOX = ROBOTS / "two_link" / "paper_box.toml"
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


# ------------------------------------------------------------------------- issue 23's probe
# The command-line cases of the probe of main @ 72e5e69, kept as a seeded corpus: each was a
# traceback, a lost run, a second error line, exit 0 for a refusal, or exit 143.
def _write_record(folder: Path, metrics: dict) -> None:
    """metrics.json with its own sha256 recomputed (a tamperer who knows the format)."""
    out = {k: v for k, v in metrics.items() if k != "metrics_sha256"}
    out["metrics_sha256"] = "0" * 64
    text = json.dumps(out, indent=2) + "\n"
    (folder / "metrics.json").write_text(
        text.replace("0" * 64, hashlib.sha256(text.encode()).hexdigest())
    )


def _tamper_log(folder: Path, edit) -> None:
    with np.load(folder / "log.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    edit(arrays)
    with open(folder / "log.npz", "wb") as f:
        np.savez(f, **arrays)
    m = json.loads((folder / "metrics.json").read_text())
    data = (folder / "log.npz").read_bytes()
    m["files"]["log.npz"] = {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    _write_record(folder, m)


def _record(edit):
    def damage(folder: Path) -> None:
        _write_record(folder, edit(json.loads((folder / "metrics.json").read_text())))

    return damage


def _nested(folder: Path) -> None:
    text = (folder / "metrics.json").read_text().rstrip()[:-1]
    (folder / "metrics.json").write_text(text + ', "x": ' + "[" * 100_000 + "]" * 100_000 + "}")


def _flipped(folder: Path) -> None:
    data = bytearray((folder / "metrics.json").read_bytes())
    data[random.Random(SEED).randrange(len(data))] ^= 4
    (folder / "metrics.json").write_bytes(bytes(data))


def _other_robot(folder: Path) -> None:
    m = json.loads((folder / "metrics.json").read_text())
    m["run"]["spec"] = str(ROBOTS / "ur5_sphere.toml")
    _write_record(folder, m)


def _wider_q(arrays: dict) -> None:
    arrays["q"] = np.hstack([arrays["q"], arrays["q"][:, :1]])


def _text_t(arrays: dict) -> None:
    arrays["t"] = arrays["t"].astype(str)


TAMPERED = {
    "metrics.json nested 100,000 deep": _nested,
    "metrics.json edited (status)": lambda f: (f / "metrics.json").write_text(
        (f / "metrics.json").read_text().replace('"status": "ok"', '"status": "diverged"')
    ),
    "metrics.json, one bit flipped": _flipped,
    'run = "x"': _record(lambda m: m | {"run": "x"}),
    "run.spec = 12345": _record(lambda m: m | {"run": m["run"] | {"spec": 12345}}),
    "run.spec naming another robot": _other_robot,
    "q of the wrong width": lambda f: _tamper_log(f, _wider_q),
    "t as strings": lambda f: _tamper_log(f, _text_t),
}


def _replay_case(name: str, damage, complete: Path, folder: Path) -> Outcome:
    out = folder / f"tampered-{abs(hash(name)) % 10**8}"
    shutil.copytree(complete, out)
    damage(out)
    res = _cli("replay", str(out), "--seconds", "0")
    outcome = classify(f"replay, {name}", res.returncode, res.stderr, None)
    if outcome.kind != "refused":
        return Outcome(outcome.case, "BAD", f"not refused ({outcome.kind}: {outcome.detail})")
    return outcome


def test_fuzz_tampered_run_folders(tmp_path: Path, complete_run: Path) -> None:
    """``replay`` of a tampered folder: one line naming the damage (DamagedRun), exit 2."""
    with ThreadPoolExecutor(JOBS) as pool:
        outcomes = list(
            pool.map(lambda c: _replay_case(c[0], c[1], complete_run, tmp_path), TAMPERED.items())
        )
    _report("tampered run folders", outcomes)
    for o in outcomes:
        assert any(w in o.detail for w in ("metrics.json", "log.npz", "describes another")), o


def _unusual_names(folder: Path, joint: str, elbow: str, title: str) -> Path:
    """The paper's arm with its shoulder named ``joint``, its elbow ``elbow`` and the spec
    named ``title``."""
    urdf = TWO_LINK_URDF.read_text().replace('"shoulder"', f'"{joint}"')
    (folder / "two_link.urdf").write_text(urdf.replace('"elbow"', f'"{elbow}"'), "utf-8")
    text = CONSTANT.read_text().replace(
        'name = "paper_constant_layer"', "name = " + json.dumps(title)
    )
    text = text.replace("shoulder =", json.dumps(joint) + " =")
    text = text.replace("elbow =", json.dumps(elbow) + " =")
    text = text.replace('["elbow"]', json.dumps([elbow]))
    spec = folder / "spec.toml"
    spec.write_text(text, "utf-8")
    return spec


@pytest.mark.parametrize(
    ("joint", "elbow", "title"),
    [("关节" * 45, "elbow", "CJK"), ("$x$", "$\\frac{e$", "costs $\\sqrt{$")],
    ids=["90-CJK-characters", "dollars"],
)
def test_fuzz_unusual_names_keep_their_run(tmp_path: Path, joint, elbow, title) -> None:
    """A joint name of 90 CJK characters (a figure name over 255 bytes: exit 2, nothing
    written) and ``$…$`` in names (read as mathtext: every figure skipped) run completely."""
    spec = _unusual_names(tmp_path, joint, elbow, title)
    out = tmp_path / "run"
    res = _cli("simulate", str(spec), "--out", str(out), "--duration", "0.05", "--quiet")
    outcome = classify(f"names {joint[:8]}…", res.returncode, res.stderr, out)
    assert outcome.kind == "ok", outcome
    run = load_run(out)
    figures = [n for n in run.metrics["files"] if n.startswith("fig")]
    assert len(figures) == 5 and run.metrics["warnings"] == [], run.metrics["warnings"]
    assert all(len(n.encode()) <= 255 for n in figures)


def _sweep_case(name: str, folder: Path, *extra: str, prepare=None) -> Outcome:
    out = folder / f"sweep-{abs(hash(name)) % 10**8}"
    if prepare is not None:
        prepare(out)
    t0 = time.monotonic()
    res = _cli("sweep", str(BOX), "--runs", "2", "--out", str(out), "--quiet", *extra)
    outcome = classify(f"sweep, {name}", res.returncode, res.stderr, None)
    if "Exception ignored" in res.stderr:
        return Outcome(outcome.case, "BAD", "a client's __del__ printed at exit")
    if time.monotonic() - t0 > 60:
        return Outcome(outcome.case, "BAD", f"took {time.monotonic() - t0:.0f} s")
    return outcome


def _corrupt_meta_runs(out: Path) -> None:
    from constrained_control.sweep.store import SweepStore

    with SweepStore(out) as store:
        store.conn.execute("INSERT INTO meta (key, value) VALUES ('runs', 'many')")


def _linked_db(out: Path) -> None:
    out.mkdir()
    (out.parent / "precious.sqlite").write_text("keep")
    (out / "runs.sqlite").symlink_to(out.parent / "precious.sqlite")


SWEEPS = [
    ("--duration 1e-9", ("--duration", "1e-9"), None),
    ("meta.runs corrupted", (), _corrupt_meta_runs),
    ("runs.sqlite a symbolic link", (), _linked_db),
    ("--scheduler foo", ("--scheduler", "foo"), None),
    ("--scheduler ucx://", ("--scheduler", "ucx://1.2.3.4:1"), None),
    ("--scheduler, a closed port", ("--scheduler", "tcp://127.0.0.1:1"), None),
]


def test_fuzz_sweep_refusals(tmp_path: Path) -> None:
    """Each is refused before a run starts, in one line: a run length every run would refuse
    (it was exit 0 with every row an error), a damaged or linked database (a ValueError; the
    link was written through), a bad scheduler address (10 s more, then a traceback at exit)."""
    with ThreadPoolExecutor(JOBS) as pool:
        outcomes = list(
            pool.map(lambda c: _sweep_case(c[0], tmp_path, *c[1], prepare=c[2]), SWEEPS)
        )
    _report("sweep refusals", outcomes)
    assert all(o.kind == "refused" for o in outcomes), outcomes
    assert (tmp_path / "precious.sqlite").read_text() == "keep"


COMMAND_LINES = [
    [],
    ["bogus"],
    ["simulate"],
    ["simulate", str(PAPER), "--duration", "x"],
    ["simulate", str(PAPER), "--seed", "1.5"],
    ["simulate", str(PAPER), "--controller", "pid"],
    ["sweep", str(PAPER)],
    ["replay"],
    ["simulate", str(PAPER), "--duration", "nan", "--out", "unused"],
    ["simulate", str(PAPER), "--duration", "-1", "--out", "unused"],
    ["simulate", str(PAPER), "--duration", "1e-9", "--out", "unused"],
    ["simulate", str(PAPER), "--seed", "-5", "--out", "unused"],
]


def test_fuzz_command_lines_are_one_error_line(tmp_path: Path) -> None:
    """argparse's refusals printed a usage block and a second prefix; now one line, exit 2."""

    def case(argv: list[str]) -> Outcome:
        res = subprocess.run(
            [sys.executable, "-m", "constrained_control.cli", *argv],
            capture_output=True, text=True, timeout=300, check=False, cwd=tmp_path,
        )  # fmt: skip
        outcome = classify(f"argv {argv[:4]}", res.returncode, res.stderr, None)
        if "usage:" in res.stderr or res.stdout:
            return Outcome(outcome.case, "BAD", f"usage or output: {res.stderr[:200]}")
        return outcome

    with ThreadPoolExecutor(JOBS) as pool:
        outcomes = list(pool.map(case, COMMAND_LINES))
    _report("command lines", outcomes)
    assert all(o.kind == "refused" for o in outcomes), outcomes
    assert not (tmp_path / "unused").exists()


def test_fuzz_out_under_a_symbolic_link_is_refused(tmp_path: Path) -> None:
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    res = _cli("simulate", str(PAPER), "--out", str(tmp_path / "link" / "sub"), "--quiet")
    outcome = classify("--out a_symlink/sub", res.returncode, res.stderr, None)
    assert outcome.kind == "refused" and "symbolic link" in outcome.detail, outcome
    assert list((tmp_path / "real").iterdir()) == []


def test_fuzz_the_lock_is_taken_before_the_experiment_is_built(tmp_path: Path) -> None:
    """A busy folder is refused first (it was refused only after the experiment was built: 12
    s on a UR5); proof of the order: a spec that cannot be built, into a folder another
    process holds, is refused for the lock, and nothing of it is left."""
    from constrained_control.outputs import RunDirectory

    bad = tmp_path / "bad.toml"
    bad.write_text(PAPER.read_text().replace("radius = 1.414", "radius = -1.414"))
    out = tmp_path / "busy"
    with RunDirectory.open(out):
        res = _cli("simulate", str(bad), "--out", str(out), "--quiet")
    outcome = classify("busy folder", res.returncode, res.stderr, None)
    assert outcome.kind == "refused", outcome
    assert f"another run (pid {os.getpid()}) is writing into it" in outcome.detail, outcome
    res = _cli("simulate", str(bad), "--out", str(tmp_path / "fresh"), "--quiet")
    assert classify("bad spec", res.returncode, res.stderr, None).kind == "refused"
    assert not (tmp_path / "fresh").exists()  # the folder made for a refused run is removed


def _catches(pid: int, signum: int) -> bool:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) & (1 << (signum - 1)))
    return False


def test_fuzz_sigterm_while_the_package_loads_is_an_interrupt() -> None:
    """A SIGTERM in the first second, before the CLI's handlers existed, exited 143 with no
    line. Now the package records it from its first import (the process catches SIGTERM as
    soon as ``/proc`` says so: sent then, no sleep), and the command ends as interrupted."""
    for argv in (["inspect", str(PAPER)], ["simulate", str(PAPER), "--duration", "0.01"]):
        proc = subprocess.Popen(
            [sys.executable, "-m", "constrained_control.cli", *argv],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        deadline = time.monotonic() + 60
        while not _catches(proc.pid, signal.SIGTERM):
            assert proc.poll() is None and time.monotonic() < deadline, "SIGTERM never caught"
            time.sleep(0.0005)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
        lines = [ln for ln in stderr_lines(err) if not ln.startswith("simulating ")]
        assert proc.returncode == 130, (proc.returncode, err[-500:])
        assert len(lines) == 1 and lines[0].startswith("error: interrupted"), lines
