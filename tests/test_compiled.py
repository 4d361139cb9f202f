"""The compiled loop: bound to the registry, cached in the user's cache folder, announced once."""

from __future__ import annotations

import os
import subprocess
import sys
import types
from pathlib import Path

import pytest
from numba.core import config as numba_config

from constrained_control import compiled, surfaces
from constrained_control._cache import cache_dir, sources_digest

from conftest import ROOT

pytestmark = pytest.mark.skipif(
    bool(numba_config.DISABLE_JIT), reason="about compiled code (the mutation check runs without)"
)


def test_loop_module_lives_in_the_cache_folder_and_binds_every_kind():
    mod = compiled.loop()
    path = Path(mod.__file__)
    assert path.parent == cache_dir() / "loop"
    assert path.name.startswith("cc_loop_")
    text = path.read_text()
    for kind in surfaces.registered_kinds():  # the generated dispatch names every kind
        assert f"_rows_{kind.index} = _kind_at({kind.index}).evaluate  # {kind.name}" in text
    assert compiled.loop() is mod  # built once per registry version
    # numba's machine code is cached under the user's cache folder, never in the sources.
    assert Path(numba_config.CACHE_DIR).is_relative_to(cache_dir() / "numba")
    assert Path(numba_config.CACHE_DIR).name == sources_digest()[:16]
    # (An index left by a module that no longer exists is not this version's doing.)
    in_sources = [
        p for p in (ROOT / "src").rglob("*.nbi")
        if (p.parent.parent / f"{p.name.split('.')[0]}.py").exists()
    ]  # fmt: skip
    assert in_sources == []


_REGISTER = """
from pathlib import Path
from constrained_control import compiled, surfaces
before = compiled.loop()
kind = surfaces.surface_kind("sphere")
surfaces.register_surface("sphere_copy", rows=kind.rows, evaluate=kind.evaluate, keys=kind.keys,
                          params=kind.params, draw=kind.draw, check=False)
after = compiled.loop()
assert after is not before and after.__file__ != before.__file__
assert "sphere_copy" in Path(after.__file__).read_text()
assert "sphere_copy" not in Path(before.__file__).read_text()
print(Path(after.__file__).parent)
"""


def test_a_new_registration_makes_a_new_module(tmp_path):
    """In a fresh process (a new kind here would recompile the loop for the rest of the suite),
    with its own cache folder."""
    env = dict(os.environ, CONSTRAINED_CONTROL_CACHE=str(tmp_path))
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run(
        [sys.executable, "-c", _REGISTER], env=env, capture_output=True, text=True, check=False
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert Path(out.stdout.strip()) == tmp_path / "loop"


def test_cold_kernels_reads_numba_index_files(tmp_path, monkeypatch):
    module = types.ModuleType("cc_loop_fake")
    module.__file__ = str(tmp_path / "cc_loop_fake.py")
    module.ENTRY_POINTS = ("alpha", "beta")
    monkeypatch.setattr(numba_config, "CACHE_DIR", str(tmp_path / "numba"))
    assert compiled.cold_kernels(module) == ["alpha", "beta"]  # no cache folder yet
    (tmp_path / "numba" / "x").mkdir(parents=True)
    (tmp_path / "numba" / "x" / "cc_loop_fake.alpha-12.py311.nbi").write_text("")
    assert compiled.cold_kernels(module) == ["beta"]


def test_compilation_is_announced_once_per_process(capsys, monkeypatch):
    monkeypatch.setattr(compiled, "_ANNOUNCED", [False])
    compiled.announce_compilation(Path("/somewhere"), ["a", "b"])
    compiled.announce_compilation(Path("/somewhere"), ["a", "b"])
    err = capsys.readouterr().err
    assert err.count("compiling the control loop") == 1
    assert "2 kernels" in err and "/somewhere" in err


def test_only_a_real_compilation_of_the_package_is_announced(capsys, monkeypatch):
    """The announcement waits for numba to start compiling (``numba:compile``, fired after a
    cache miss) a function of the package or of the generated loop: loading cached kernels, or
    compiling someone else's function, says nothing, however many kernels are still cold."""
    from types import SimpleNamespace

    from numba.core import event

    monkeypatch.setattr(compiled, "_ANNOUNCED", [False])
    compiled.listen_for_compilation(["a", "b", "c"])
    compiled.listen_for_compilation(["a", "b", "c"])  # one listener per process
    assert len(compiled._LISTENING) == 1

    def compile_event(module: str) -> None:
        fake = SimpleNamespace(py_func=SimpleNamespace(__module__=module))
        event.start_event("numba:compile", data={"dispatcher": fake, "args": ()})
        event.end_event("numba:compile", data={"dispatcher": fake, "args": ()})

    compile_event("my_own_module")
    assert "compiling the control loop" not in capsys.readouterr().err
    compile_event("cc_loop_0123abcd")
    compile_event("constrained_control.reduced")
    err = capsys.readouterr().err
    assert err.count("compiling the control loop") == 1 and "3 kernels" in err


def test_the_numba_cache_follows_the_toolkit_cache_unless_the_user_chose_one(tmp_path):
    script = "import os, constrained_control; print(os.environ['NUMBA_CACHE_DIR'])"
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["CONSTRAINED_CONTROL_CACHE"] = str(tmp_path / "cc")
    out = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True
    )
    chosen = Path(out.stdout.strip())
    assert chosen.parent == tmp_path / "cc" / "numba" and len(chosen.name) == 16
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "mine")
    out = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == str(tmp_path / "mine")
