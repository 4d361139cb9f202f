"""pytest plugin that plants one registry mutant before the tests run.

``CC_MUTANT=kind:<name>:flip:<row>`` negates one row of a registered surface kind (its
distance, gradient and curvature together); ``CC_MUTANT=kind:<name>:curvature`` drops the
kind's curvature term H (the second derivative along ṗ, which makes γ = J̇ v). The kind is
re-registered in place (``replace=True``), so every stage that reads the registry — the
readable classes and the generated closed loop alike — sees the mistake. Source mutants (T2,
Ṫ2, C2*, τ22 ...) are planted by run.py in a copy of the sources instead, and this plugin only
checks that the copy is the one imported (``CC_MUTANT_SOURCE``).

Load it with ``pytest -p tests.mutation.plugin`` (run.py does).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest


def mutate_kind(name: str, mode: str, row: int = 0) -> Any:
    """Re-register surface kind ``name`` with ``mode`` = "flip" (row ``row`` negated) or
    "curvature" (H set to zero); returns the original kind (for :func:`restore_kind`)."""
    from constrained_control.surfaces import register_surface, surface_kind

    kind = surface_kind(name)
    evaluate = kind.evaluate
    if mode == "flip":
        if not 0 <= row < kind.rows:
            raise ValueError(f"{name} has {kind.rows} rows, no row {row}")

        def mutant(prm: Any, p: Any, pdot: Any, h: Any, N: Any, H: Any) -> Any:
            ok = evaluate(prm, p, pdot, h, N, H)
            h[row] = -h[row]
            N[row, :] = -N[row, :]
            H[row, :] = -H[row, :]
            return ok

    elif mode == "curvature":

        def mutant(prm: Any, p: Any, pdot: Any, h: Any, N: Any, H: Any) -> Any:
            ok = evaluate(prm, p, pdot, h, N, H)
            H[:, :] = 0.0
            return ok

    else:
        raise ValueError(f"unknown mutation mode {mode!r}")
    register_surface(
        name,
        rows=kind.rows,
        evaluate=mutant if not hasattr(evaluate, "py_func") else _jit(mutant),
        keys=kind.keys,
        params=kind.params,
        draw=kind.draw,
        linear=kind.linear,
        singular=kind.singular,
        replace=True,
        check=False,
    )
    return kind


def _jit(fn: Any) -> Any:
    from numba import njit

    return njit(fn)


def restore_kind(kind: Any) -> None:
    """Register ``kind`` (as returned by :func:`mutate_kind`) again, unmutated."""
    from constrained_control.surfaces import register_surface

    register_surface(
        kind.name,
        rows=kind.rows,
        evaluate=kind.evaluate,
        keys=kind.keys,
        params=kind.params,
        draw=kind.draw,
        linear=kind.linear,
        singular=kind.singular,
        replace=True,
        check=False,
    )


def pytest_sessionstart(session: pytest.Session) -> None:
    """Plant the mutant named by the environment (after conftest.py registered its kinds)."""
    source = os.environ.get("CC_MUTANT_SOURCE")
    if source:
        import constrained_control

        where = Path(constrained_control.__file__).resolve()
        if not where.is_relative_to(Path(source).resolve()):
            raise pytest.UsageError(f"mutated sources in {source} not imported (got {where})")
    spec = os.environ.get("CC_MUTANT", "")
    if not spec.startswith("kind:"):
        return
    parts = spec.split(":")
    name, mode = parts[1], parts[2]
    mutate_kind(name, mode, int(parts[3]) if mode == "flip" else 0)
