"""pytest plugin that plants one registry mutant before the tests run.

``CC_MUTANT=kind:<name>:flip:<row>`` negates one row of a registered surface kind (its
distance, gradient and curvature together: h, N, H, and W, Hw for a kind of the frame's
rotation); ``CC_MUTANT=kind:<name>:curvature`` drops the kind's curvature term H (the second
derivative along ṗ, which makes γ = J̇ v; Hw, the rate of the rotation gradient, for a kind of
the rotation); ``CC_MUTANT=kind:<name>:third`` makes the kind's registered third derivative
∇³h[a, b] zero (what a tool axis's γ needs). The kind is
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
    """Re-register surface kind ``name`` with ``mode`` = "flip" (row ``row`` negated),
    "curvature" (H, or Hw for a kind of the rotation, set to zero) or "third" (its third
    derivative zero); returns the original kind (for :func:`restore_kind`)."""
    from constrained_control.surfaces import surface_kind

    kind = surface_kind(name)
    evaluate = kind.evaluate
    third = kind.third
    if mode == "flip" and not 0 <= row < kind.rows:
        raise ValueError(f"{name} has {kind.rows} rows, no row {row}")
    if mode == "flip" and kind.rotation:

        def mutant(prm, p, R, pdot, omega, h, N, W, H, Hw):  # type: ignore[no-untyped-def]
            ok = evaluate(prm, p, R, pdot, omega, h, N, W, H, Hw)
            h[row] = -h[row]
            N[row, :] = -N[row, :]
            W[row, :] = -W[row, :]
            H[row, :] = -H[row, :]
            Hw[row, :] = -Hw[row, :]
            return ok

    elif mode == "flip":

        def mutant(prm: Any, p: Any, pdot: Any, h: Any, N: Any, H: Any) -> Any:
            ok = evaluate(prm, p, pdot, h, N, H)
            h[row] = -h[row]
            N[row, :] = -N[row, :]
            H[row, :] = -H[row, :]
            return ok

    elif mode == "curvature" and kind.rotation:

        def mutant(prm, p, R, pdot, omega, h, N, W, H, Hw):  # type: ignore[no-untyped-def]
            ok = evaluate(prm, p, R, pdot, omega, h, N, W, H, Hw)
            H[:, :] = 0.0
            Hw[:, :] = 0.0
            return ok

    elif mode == "curvature":

        def mutant(prm: Any, p: Any, pdot: Any, h: Any, N: Any, H: Any) -> Any:
            ok = evaluate(prm, p, pdot, h, N, H)
            H[:, :] = 0.0
            return ok

    elif mode == "third":
        if third is None:
            raise ValueError(f"{name} registers no third derivative")
        mutant = evaluate

        def zero(prm: Any, p: Any, a: Any, b: Any, T: Any) -> Any:
            ok = third(prm, p, a, b, T)
            T[:, :] = 0.0
            return ok

        third = zero if not hasattr(kind.third, "py_func") else _jit(zero)
    else:
        raise ValueError(f"unknown mutation mode {mode!r}")
    if mutant is not evaluate and hasattr(evaluate, "py_func"):
        mutant = _jit(mutant)
    _register(kind, mutant, third)
    return kind


def _register(kind: Any, evaluate: Any, third: Any) -> None:
    from constrained_control.surfaces import register_surface

    register_surface(
        kind.name,
        rows=kind.rows,
        evaluate=evaluate,
        keys=kind.keys,
        params=kind.params,
        draw=kind.draw,
        linear=kind.linear,
        singular=kind.singular,
        replace=True,
        check=False,
        rotation=kind.rotation,
        third=third,
        row_count=kind.row_count,
        check_start=kind.check_start,
    )


def _jit(fn: Any) -> Any:
    from numba import njit

    return njit(fn)


def restore_kind(kind: Any) -> None:
    """Register ``kind`` (as returned by :func:`mutate_kind`) again, unmutated."""
    _register(kind, kind.evaluate, kind.third)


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
