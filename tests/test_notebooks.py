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
