"""The notebooks in ``notebooks/``: committed without outputs, and runnable top to bottom.

Each notebook must be valid nbformat v4 with the ``python3`` kernelspec and carry no stored
outputs, execution counts or widget state (the repository rule: notebooks are committed
without outputs). Running them top to bottom is nbmake's job: ``pytest`` collects
``notebooks/*.ipynb`` too (``--nbmake`` and ``testpaths`` in pyproject.toml).
"""

from __future__ import annotations

from pathlib import Path

import nbformat
import pytest

from conftest import ROOT

NOTEBOOKS_DIR = ROOT / "notebooks"
EXPECTED = [
    "01_reproduce_paper.ipynb",
    "02_your_robot_on_a_surface.ipynb",
    "03_tuning.ipynb",
    "04_surface_tasks.ipynb",
]
NOTEBOOKS = sorted(NOTEBOOKS_DIR.glob("*.ipynb"))


def _ids(path: Path) -> str:
    return path.stem


def test_the_notebooks_exist() -> None:
    names = [p.name for p in NOTEBOOKS]
    for name in EXPECTED:
        assert name in names, f"notebooks/{name} is missing"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids)
def test_committed_without_outputs(path: Path) -> None:
    nb = nbformat.read(path, as_version=nbformat.NO_CONVERT)
    assert nb.nbformat == 4, f"{path.name}: nbformat {nb.nbformat}, expected 4"
    nbformat.validate(nb)
    kernelspec = nb.metadata.get("kernelspec", {})
    assert kernelspec.get("name") == "python3", f"{path.name}: kernelspec {kernelspec}"
    assert kernelspec.get("display_name") == "Python 3", f"{path.name}: kernelspec {kernelspec}"
    assert "widgets" not in nb.metadata, f"{path.name}: stored widget state (an output)"
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, f"{path.name}: no code cells"
    for i, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        assert cell.outputs == [], f"{path.name}: cell {i} has stored outputs"
        assert cell.execution_count is None, f"{path.name}: cell {i} has an execution count"


def test_make_notebooks_opens_them_in_jupyterlab() -> None:
    """The README's command: ``make notebooks`` installs the ``notebooks`` extra (jupyterlab,
    which a plain ``make setup`` does not bring) into .venv, then runs ``jupyter lab
    notebooks/``. Checked as ``make -n`` prints it from a fresh clone (no .venv)."""
    import shutil
    import subprocess
    import tomllib

    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"
    ]
    assert any(req.startswith("jupyterlab") for req in extras["notebooks"])
    assert not any(req.startswith("jupyterlab") for req in extras["dev"])
    assert "`make notebooks`" in (ROOT / "README.md").read_text(encoding="utf-8")
    if shutil.which("make") is None:
        pytest.skip("no make")
    env = {"PATH": "/usr/bin:/bin", "HOME": "/nonexistent"}
    out = subprocess.run(
        ["make", "-n", "-C", str(ROOT), "notebooks", "VENV=/nonexistent/venv"],
        capture_output=True, text=True, check=True, env=env,
    ).stdout  # fmt: skip
    lines = out.splitlines()
    install = next(i for i, ln in enumerate(lines) if "'.[dev,notebooks]'" in ln)
    launch = next(i for i, ln in enumerate(lines) if "jupyter lab notebooks/" in ln)
    assert install < launch and "-m venv /nonexistent/venv" in out
