"""The mutation check's own machinery plants what it says (the check itself runs in CI: ``make
mutation``, tests/mutation/run.py)."""

from __future__ import annotations

import os
import subprocess
import sys

from conftest import ROOT

# In a fresh, interpreted process: a re-registration here would recompile the loop for the
# rest of the suite.
_SCRIPT = """
import numpy as np
import conftest
from tests.mutation.plugin import mutate_kind, restore_kind
from constrained_control import make_surface

rng = np.random.default_rng(3)
p, pdot = rng.normal(size=3), rng.normal(size=3)
for kind, row in (("sphere", 0), ("circle", 1), ("point", 2), ("ellipsoid", 0)):
    s = conftest.make_surface(kind, rng.normal(size=3), rng)
    ref = s.evaluate(p, pdot)
    original = mutate_kind(kind, "flip", row)
    # A Surface keeps its kind object: rebuild it from the registry, as a spec would.
    mutated = make_surface(kind, **s.values.model_dump()).evaluate(p, pdot)
    sign = np.ones(s.rows); sign[row] = -1.0
    assert np.allclose(mutated.h, sign * ref.h) and np.allclose(mutated.N, sign[:, None] * ref.N)
    assert np.allclose(mutated.Hpdot, sign[:, None] * ref.Hpdot)
    restore_kind(original)
    again = make_surface(kind, **s.values.model_dump()).evaluate(p, pdot)
    assert np.array_equal(again.h, ref.h)
    if not s.linear:
        mutate_kind(kind, "curvature")
        flat = make_surface(kind, **s.values.model_dump()).evaluate(p, pdot)
        assert np.array_equal(flat.h, ref.h) and not flat.Hpdot.any() and ref.Hpdot.any()
        restore_kind(original)
print("ok")
"""


def test_registry_mutants_are_planted_and_removed():
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(ROOT / "tests"), str(ROOT / "src")])
    out = subprocess.run(
        [sys.executable, "-c", _SCRIPT], cwd=ROOT, env=env, capture_output=True, text=True,
        check=False, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-3000:]


def test_the_mutants_cover_every_kind_and_the_named_formulas():
    out = subprocess.run(
        [sys.executable, str(ROOT / "tests" / "mutation" / "run.py"), "--list"],
        cwd=ROOT, capture_output=True, text=True, check=True, timeout=300,
    )  # fmt: skip
    names = {line.split()[0] for line in out.stdout.splitlines() if line.strip()}
    for kind in ("plane", "sphere", "cylinder", "circle", "line", "point", "ellipsoid"):
        assert f"{kind}:flip:0" in names and f"{kind}:curvature" in names
    assert {"circle:flip:1", "point:flip:2"} <= names
    assert {"T2", "T2dot", "C2*", "tau22"} <= names
    # Curvature mutants of linear kinds are listed as equivalent, the others are not.
    lines = {line.split()[0]: line for line in out.stdout.splitlines() if line.strip()}
    assert (
        "equivalent" in lines["plane:curvature"] and "equivalent" not in lines["sphere:curvature"]
    )
