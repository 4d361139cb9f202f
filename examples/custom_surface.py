r"""A surface kind defined outside the package: an ellipsoid, registered once.

After :func:`constrained_control.register_surface` the kind is known everywhere: the spec
(``surface = "ellipsoid"`` with its own keys), ``inspect``, ``forward``, the compiled closed
loop, the viewer and the metrics. This file is the whole definition:

- its row, φ = f/‖∇f‖ with f = Σ((p − c)ᵢ/aᵢ)² − 1: zero on the ellipsoid, negative inside,
  a signed distance to first order (its gradient is the unit outward normal on the surface),
  so its multiplier is the contact force [N] along that normal;
- the row's gradient ∇φ and its second derivative along the point's velocity, ∇²φ ṗ, written
  out below (f is quadratic: ∇f = A d, ∇²f = A = diag(2/aᵢ²), d = p − c; with g = ‖∇f‖:
  ∇g = A∇f/g, ∇φ = ∇f/g − f∇g/g², and d/dt of that along ṗ);
- its third derivative ∇³φ[a, b] = D_a(∇²φ b) (optional: what a tool ``axis`` held along the
  ellipsoid's normal needs for γ; without it the toolkit differences ``ellipsoid_rows``);
- its spec keys (``center``, ``semi_axes``), how they are packed, and its drawing.

Run it::

    python examples/custom_surface.py --out runs/ellipsoid

It simulates the UR5's ``tool0`` held on the ellipsoid (``examples/custom_surface.toml``: a
short motion, 10 N, the uncertain plant of ``robots/ur5_sphere.toml``) through the same
compiled loop as the built-in surfaces, and writes a normal run folder (``metrics.json``,
``log.npz``, ``plant.urdf``, ``replay.html``, the figures).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Annotated

import numpy as np
from numba import njit
from pydantic import Field, field_validator

from constrained_control import SurfaceKeys, register_surface
from constrained_control.surfaces import SurfaceDrawing, homogeneous, surface_material

HERE = Path(__file__).resolve().parent
SPEC = HERE / "custom_surface.toml"

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]


class EllipsoidKeys(SurfaceKeys):
    """``surface = "ellipsoid"``: ``center`` and ``semi_axes`` [m] (along x, y, z)."""

    center: Vec3
    semi_axes: Vec3

    @field_validator("semi_axes")
    @classmethod
    def _positive(cls, v: list[float]) -> list[float]:
        if not all(x > 0.0 for x in v):
            raise ValueError(f"semi-axes must be positive lengths [m], got {v}")
        return v


@njit(cache=True, error_model="numpy")
def ellipsoid_rows(prm, p, pdot, h, N, H):
    """One row φ = f/‖∇f‖ [m]; prm = (c, a). Writes h[0], N[0] = ∇φᵀ, H[0] = (∇²φ ṗ)ᵀ."""
    f = -1.0
    g2 = 0.0
    fdot = 0.0
    for i in range(3):
        ai = prm[3 + i]
        di = p[i] - prm[i]
        f += (di / ai) * (di / ai)
        gi = 2.0 * di / (ai * ai)  # ∇f
        g2 += gi * gi
        fdot += gi * pdot[i]
    g = math.sqrt(g2)
    if g < 1e-12:
        return False  # the centre: f has no gradient
    # ġ = ∇g·ṗ with ∇g = A ∇f / g
    gdot = 0.0
    for i in range(3):
        ai = prm[3 + i]
        Ai = 2.0 / (ai * ai)
        gi = Ai * (p[i] - prm[i])
        gdot += Ai * gi / g * pdot[i]
    h[0] = f / g
    for i in range(3):
        ai = prm[3 + i]
        Ai = 2.0 / (ai * ai)
        gi = Ai * (p[i] - prm[i])  # ∇f_i
        dgi = Ai * gi / g  # ∇g_i
        N[0, i] = gi / g - f * dgi / (g * g)
        # d/dt ∇g_i = A_i (A_i ṗ_i)/g − A_i ∇f_i ġ/g²
        ddgi = Ai * Ai * pdot[i] / g - Ai * gi * gdot / (g * g)
        H[0, i] = (
            Ai * pdot[i] / g
            - gi * gdot / (g * g)
            - fdot * dgi / (g * g)
            - f * ddgi / (g * g)
            + 2.0 * f * dgi * gdot / (g * g * g)
        )
    return True


@njit(cache=True, error_model="numpy")
def ellipsoid_third(prm, p, a, b, T):
    """T[0] = ∇³φ[a, b] = D_a(∇²φ b) [1/m²]; prm = (c, a).

    With F = ∇f, g = ‖F‖, G = ∇g = A F/g and D_x the derivative along x:
    ∇²φ b = A b/g − F (G·b)/g² − (F·b) G/g² − f D_b G/g² + 2 f G (G·b)/g³, differentiated
    term by term along a (D_a F = A a, D_a g = G·a, D_a G = A A a/g − A F (G·a)/g²).
    """
    f = -1.0
    g2 = 0.0
    for i in range(3):
        di = p[i] - prm[i]
        f += (di / prm[3 + i]) * (di / prm[3 + i])
        Fi = 2.0 * di / (prm[3 + i] * prm[3 + i])
        g2 += Fi * Fi
    g = math.sqrt(g2)
    if g < 1e-12:
        return False
    fa = fb = ga = gb = aAb = 0.0
    for i in range(3):
        Ai = 2.0 / (prm[3 + i] * prm[3 + i])
        Fi = Ai * (p[i] - prm[i])
        Gi = Ai * Fi / g
        fa += Fi * a[i]
        fb += Fi * b[i]
        ga += Gi * a[i]
        gb += Gi * b[i]
        aAb += Ai * a[i] * b[i]
    Gab = 0.0  # D_a (G·b) = (D_a G)·b
    for i in range(3):
        Ai = 2.0 / (prm[3 + i] * prm[3 + i])
        Fi = Ai * (p[i] - prm[i])
        Gab += (Ai * Ai * a[i] / g - Ai * Fi * ga / (g * g)) * b[i]
    g3 = g * g * g
    for i in range(3):
        Ai = 2.0 / (prm[3 + i] * prm[3 + i])
        Fi = Ai * (p[i] - prm[i])
        Gi = Ai * Fi / g
        Ga = Ai * Ai * a[i] / g - Ai * Fi * ga / (g * g)
        Gb = Ai * Ai * b[i] / g - Ai * Fi * gb / (g * g)
        DaGb = (
            -Ai * Ai * b[i] * ga / (g * g)
            - Ai * Ai * a[i] * gb / (g * g)
            - Ai * Fi * Gab / (g * g)
            + 2.0 * Ai * Fi * gb * ga / g3
        )
        T[0, i] = (
            -Ai * b[i] * ga / (g * g)
            - Ai * a[i] * gb / (g * g)
            - Fi * Gab / (g * g)
            + 2.0 * Fi * gb * ga / g3
            - aAb * Gi / (g * g)
            - fb * Ga / (g * g)
            + 2.0 * fb * Gi * ga / g3
            - fa * Gb / (g * g)
            - f * DaGb / (g * g)
            + 2.0 * f * Gb * ga / g3
            + 2.0 * fa * Gi * gb / g3
            + 2.0 * f * Ga * gb / g3
            + 2.0 * f * Gi * Gab / g3
            - 6.0 * f * Gi * gb * ga / (g3 * g)
        )
    return True


def ellipsoid_params(keys: EllipsoidKeys) -> np.ndarray:
    """prm = (c, a)."""
    return np.array([*keys.center, *keys.semi_axes])


def draw_ellipsoid(surface, anchor, extent):
    """The ellipsoid as a translucent meshcat ellipsoid, with points of it as samples."""
    import meshcat.geometry as g

    c = np.asarray(surface.center, dtype=float)
    a = np.asarray(surface.semi_axes, dtype=float)
    u = np.random.default_rng(0).normal(size=(60, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    samples = c + u * a
    T = homogeneous(np.eye(3), c)
    return [SurfaceDrawing(g.Ellipsoid(list(a)), surface_material(), T, samples)]


ELLIPSOID = register_surface(
    "ellipsoid",
    rows=1,
    evaluate=ellipsoid_rows,
    keys=EllipsoidKeys,
    params=ellipsoid_params,
    draw=draw_ellipsoid,
    singular="the ellipsoid's centre",
    third=ellipsoid_third,
)


def main(argv: list[str] | None = None) -> int:
    """Simulate the example spec and write its run folder; exit code as the CLI's."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/ellipsoid", help="output folder")
    parser.add_argument("--duration", type=float, help="override [simulation] duration [s]")
    args = parser.parse_args(argv)
    from constrained_control.cli import main as cli_main

    cli_args = ["simulate", str(SPEC), "--out", args.out, "--quiet"]
    if args.duration is not None:
        cli_args += ["--duration", str(args.duration)]
    return cli_main(cli_args)


if __name__ == "__main__":
    sys.exit(main())
