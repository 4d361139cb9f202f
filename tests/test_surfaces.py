"""Surface kinds: every registered kind's rows, held to geometry and to finite differences.

Runs over every registered kind — the six built-in ones and the ellipsoid that
``examples/custom_surface.py`` registers from outside the package (see conftest).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from numba.core import config as numba_config

from constrained_control import InvalidConstraint, make_surface, register_surface, registered_kinds
from constrained_control.surfaces import line_normals, surface_kind

from conftest import BUILTIN_KINDS, EXAMPLES, ROOT, SURFACE_KINDS
from conftest import make_surface as surface_through


def independent_rows(surface, p: np.ndarray) -> list[float]:
    """Each row's value by plain geometry (no code shared with the surfaces)."""
    k = surface.kind
    if k == "plane":
        return [surface.normal @ (p - surface.point)]
    if k == "sphere":
        return [np.linalg.norm(p - surface.center) - surface.radius]
    if k == "cylinder":
        return [np.linalg.norm(np.cross(surface.axis, p - surface.center)) - surface.radius]
    if k == "circle":
        d = p - surface.center
        return [surface.normal @ d, np.linalg.norm(np.cross(surface.normal, d)) - surface.radius]
    if k == "line":
        return list(line_normals(surface) @ (p - surface.point))
    if k == "point":
        return list(p - surface.point)
    if k == "ellipsoid":
        c, a = surface.center, surface.semi_axes
        f = np.sum(((p - c) / a) ** 2) - 1.0
        return [f / np.linalg.norm(2.0 * (p - c) / a**2)]
    raise AssertionError(f"no independent geometry for {k!r}: add it here")


def random_points(rng: np.random.Generator, surface, count: int) -> np.ndarray:
    """Points around the surface (its drawing's samples, moved off it)."""
    anchor = np.array([0.4, 0.1, 0.3])
    samples = np.vstack([d.samples for d in surface.draw(anchor)])
    picks = samples[rng.integers(0, len(samples), count)]
    return picks + 0.2 * rng.normal(size=(count, 3))


@pytest.mark.parametrize("kind", SURFACE_KINDS)
def test_rows_match_geometry_and_finite_differences(kind):
    rng = np.random.default_rng(3)
    surface = surface_through(kind, np.array([0.4, 0.1, 0.3]), rng)
    for p in random_points(rng, surface, 40):
        pdot = rng.normal(size=3)
        h, N, H = surface.evaluate(p, pdot)
        assert h.shape == (surface.rows,) and N.shape == H.shape == (surface.rows, 3)
        np.testing.assert_allclose(h, independent_rows(surface, p), atol=1e-12)
        if kind == "line":  # the two rows span the distance to the line, normal to it
            d = p - surface.point
            dist = np.linalg.norm(d - (d @ surface.direction) * surface.direction)
            assert np.linalg.norm(h) == pytest.approx(dist, abs=1e-12)
            np.testing.assert_allclose(N @ surface.direction, 0.0, atol=1e-14)
        # ∇h against central differences of h, ∇²h ṗ against central differences of ∇h
        eps = 1e-6
        for e in np.eye(3):
            fd = (surface.evaluate(p + eps * e).h - surface.evaluate(p - eps * e).h) / (2 * eps)
            np.testing.assert_allclose(N @ e, fd, atol=1e-8)
        dN = (surface.evaluate(p + eps * pdot).N - surface.evaluate(p - eps * pdot).N) / (2 * eps)
        np.testing.assert_allclose(H, dN, atol=1e-7)
        if surface.linear:
            assert np.all(H == 0.0)


@pytest.mark.parametrize("kind", SURFACE_KINDS)
def test_drawing_lies_on_the_surface_with_unit_normals(kind):
    rng = np.random.default_rng(4)
    surface = surface_through(kind, np.array([0.2, -0.1, 0.5]), rng)
    drawings = surface.draw(np.array([0.2, -0.1, 0.5]))
    assert drawings, "a kind must draw something"
    for d in drawings:
        assert d.transform.shape == (4, 4) and d.samples.ndim == 2 and d.samples.shape[1] == 3
        for p in d.samples:
            h, N, _ = surface.evaluate(p)
            assert np.max(np.abs(h)) <= 1e-9
            # on the surface every row is a signed distance: unit gradient
            np.testing.assert_allclose(np.linalg.norm(N, axis=1), 1.0, atol=1e-9)


# ------------------------------------------------------------- what a tool axis needs of a kind
ONE_ROW_KINDS = [k for k in SURFACE_KINDS if surface_kind(k).rows == 1]


@pytest.mark.parametrize("kind", ONE_ROW_KINDS)
def test_third_derivative_against_differences_of_the_curvature(kind):
    """∇³h[a, b] (the kind's ``third``, zero for a linear kind) against central differences of
    the kind's own H = ∇²h b along a; symmetric in (a, b)."""
    rng = np.random.default_rng(12)
    surface = surface_through(kind, np.array([0.4, 0.1, 0.3]), rng)
    for p in random_points(rng, surface, 30):
        a, b = rng.normal(size=3), rng.normal(size=3)
        T = surface.third(p, a, b)
        assert T.shape == (1, 3)
        eps = 1e-6
        fd = (surface.evaluate(p + eps * a, b).Hpdot - surface.evaluate(p - eps * a, b).Hpdot) / (
            2 * eps
        )
        np.testing.assert_allclose(T, fd, atol=1e-6 * (1 + np.abs(fd).max()))
        np.testing.assert_allclose(surface.third(p, b, a), T, rtol=1e-12, atol=1e-12)
        if surface.linear:
            assert np.all(T == 0.0)
    assert surface.surface_kind.third is not None or surface.linear, (
        f"{kind} is curved: give it a third derivative (or the loop differences it)"
    )


def test_central_differences_stand_in_for_a_missing_third_derivative():
    """The differences the loop uses for a curved kind without ``third`` (step THIRD_STEP),
    against the analytic third of the sphere and of the example's ellipsoid (measured: median
    ~1e-10, worst ~4e-10 relative on 200 points around the ellipsoid)."""
    from constrained_control.surfaces import difference_points, difference_quotient

    rng = np.random.default_rng(13)
    worst = {}
    for kind in ("sphere", "ellipsoid"):
        surface = surface_through(kind, np.array([0.4, 0.1, 0.3]), rng)
        sk = surface.surface_kind
        errors = []
        for p in random_points(rng, surface, 200):
            a, b = rng.normal(size=3), rng.normal(size=3)
            pp, pm, hs = np.zeros(3), np.zeros(3), np.zeros(3)
            Hp, Hm, Ns, T = (np.zeros((3, 3)) for _ in range(4))
            scale = difference_points(p, a, pp, pm)
            assert scale == pytest.approx(np.linalg.norm(a))
            assert sk.evaluate(surface.prm, pp, b, hs, Ns, Hp)
            assert sk.evaluate(surface.prm, pm, b, hs, Ns, Hm)
            difference_quotient(Hp, Hm, scale, T)
            exact = surface.third(p, a, b)[0]
            errors.append(np.abs(T[0] - exact).max() / np.abs(exact).max())
        worst[kind] = max(errors)
        assert np.median(errors) <= 1e-9, (kind, np.median(errors))
    assert max(worst.values()) <= 2e-8, worst
    # a = 0: nothing to difference
    assert difference_points(np.ones(3), np.zeros(3), np.zeros(3), np.zeros(3)) == 0.0


def test_signs_point_outward():
    """Positive outside, negative inside: the multiplier of a pushing surface is positive."""
    s = make_surface("sphere", center=[0, 0, 0], radius=0.5)
    assert s.evaluate([1.0, 0, 0]).h[0] == pytest.approx(0.5)
    assert s.evaluate([0.1, 0, 0]).h[0] == pytest.approx(-0.4)
    pl = make_surface("plane", point=[0, 0, 0.4], normal=[0, 0, 2.0])
    assert pl.evaluate([5.0, -3.0, 1.4]).h[0] == pytest.approx(1.0)
    cy = make_surface("cylinder", center=[0, 0, 0], axis=[0, 0, 1], radius=0.3)
    assert cy.evaluate([0.0, 1.0, 7.0]).h[0] == pytest.approx(0.7)
    e = make_surface("ellipsoid", center=[0.35, 0.1, 0.3], semi_axes=[0.3, 0.25, 0.2])
    assert e.evaluate([0.35 + 0.6, 0.1, 0.3]).h[0] > 0.0
    assert e.evaluate([0.36, 0.1, 0.3]).h[0] < 0.0
    assert e.evaluate([0.65, 0.1, 0.3]).h[0] == pytest.approx(0.0, abs=1e-15)
    np.testing.assert_allclose(e.evaluate([0.65, 0.1, 0.3]).N[0], [1.0, 0.0, 0.0], atol=1e-15)


def test_singular_points_are_refused_by_name():
    with pytest.raises(InvalidConstraint, match="sphere's centre"):
        make_surface("sphere", center=[0, 0, 0], radius=0.5).evaluate(np.zeros(3))
    with pytest.raises(InvalidConstraint, match="cylinder's axis"):
        make_surface("cylinder", center=[0, 0, 0], axis=[0, 0, 1], radius=0.5).evaluate([0, 0, 3.0])
    with pytest.raises(InvalidConstraint, match="ellipsoid's centre"):
        make_surface("ellipsoid", center=[1, 2, 3], semi_axes=[1, 1, 1]).evaluate([1, 2, 3])


def test_bad_keys_name_the_key():
    with pytest.raises(InvalidConstraint, match="sphere: key 'center'"):
        make_surface("sphere", center=[0, 0], radius=1.0)
    with pytest.raises(InvalidConstraint, match="sphere: key 'radius'"):
        make_surface("sphere", center=[0, 0, 0], radius=-1.0)
    with pytest.raises(InvalidConstraint, match="zero vector"):
        make_surface("plane", point=[0, 0, 0], normal=[0, 0, 0])
    with pytest.raises(InvalidConstraint, match="semi-axes must be positive"):
        make_surface("ellipsoid", center=[0, 0, 0], semi_axes=[1, 0, 1])
    with pytest.raises(InvalidConstraint, match=r"unknown surface 'sphre' \(did you mean 'sphere'"):
        make_surface("sphre", center=[0, 0, 0], radius=1.0)


def test_registry_order_and_duplicates():
    names = [k.name for k in registered_kinds()]
    assert names[: len(BUILTIN_KINDS)] == BUILTIN_KINDS
    assert [k.index for k in registered_kinds()] == list(range(len(names)))
    assert surface_kind("ellipsoid").source_digest, "the example's source is hashed"
    sphere, plane = surface_kind("sphere"), surface_kind("plane")
    with pytest.raises(InvalidConstraint, match="already registered"):
        register_surface(
            "sphere",
            rows=1,
            evaluate=plane.evaluate,
            keys=sphere.keys,
            params=sphere.params,
            draw=sphere.draw,
        )
    assert [k.name for k in registered_kinds()] == names  # nothing changed


_REGISTRATION_SCRIPT = """
import numpy as np
from numba import njit
from constrained_control import register_surface, registered_kinds, SurfaceKeys
from constrained_control.errors import InvalidConstraint
from constrained_control.surfaces import surface_kind

class Keys(SurfaceKeys):
    height: float

@njit
def allocating(prm, p, pdot, h, N, H):
    d = p - prm[0:3]          # an array temporary: the loop allocates nothing
    h[0] = d[2]
    return True

try:
    register_surface("slab", rows=1, evaluate=allocating, keys=Keys,
                     params=lambda k: np.array([0.0, 0.0, k.height]), draw=lambda s, a, e: [])
except InvalidConstraint as exc:
    print("refused:", exc)
assert "slab" not in [k.name for k in registered_kinds()]

@njit
def slab(prm, p, pdot, h, N, H):
    h[0] = p[2] - prm[2]
    N[0, 0] = 0.0
    N[0, 1] = 0.0
    N[0, 2] = 1.0
    H[0, 0] = 0.0
    H[0, 1] = 0.0
    H[0, 2] = 0.0
    return True

k = register_surface("slab", rows=1, evaluate=slab, keys=Keys,
                     params=lambda k: np.array([0.0, 0.0, k.height]), draw=lambda s, a, e: [],
                     linear=True)
k2 = register_surface("slab", rows=1, evaluate=slab, keys=Keys,
                      params=lambda k: np.array([0.0, 0.0, 2 * k.height]),
                      draw=lambda s, a, e: [], linear=True, replace=True)
print("index", k.index, k2.index, surface_kind("slab") is k2, len(registered_kinds()))
"""


@pytest.mark.skipif(
    bool(numba_config.DISABLE_JIT), reason="checks the compiler (the mutation check runs without)"
)
def test_registration_refuses_allocating_functions_and_replaces_in_place():
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(_REGISTRATION_SCRIPT)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        check=False,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.splitlines()
    assert lines[0].startswith("refused: surface kind 'slab': evaluate(prm, p, pdot, h, N, H)")
    assert "allocates no arrays" in lines[0] and len(lines[0]) < 400
    n_builtin = len(BUILTIN_KINDS)
    assert lines[1] == f"index {n_builtin} {n_builtin} True {n_builtin + 1}"


def test_the_same_definition_imported_twice_registers_once():
    """A kind's module imported a second time under another name (a script that numba's cache
    loader imports by name, say) registers nothing new; another definition is still refused."""
    import importlib.util

    before = registered_kinds()
    spec = importlib.util.spec_from_file_location(
        "custom_surface_again", EXAMPLES / "custom_surface.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert registered_kinds() == before
    assert module.ELLIPSOID is surface_kind("ellipsoid")
    sphere = surface_kind("sphere")
    with pytest.raises(InvalidConstraint, match="already registered"):
        register_surface(
            "ellipsoid", rows=1, evaluate=sphere.evaluate, keys=sphere.keys,
            params=sphere.params, draw=sphere.draw,
        )  # fmt: skip


# ----------------------------------------------------------------------------- orientation
def _orientations(rng: np.random.Generator):
    """An axis form (frame z held along a world direction) and a full form, near R0."""
    import pinocchio as pin

    R0 = pin.exp3(rng.normal(size=3))
    a = np.array([0.0, 0.0, 1.0])
    d = R0 @ pin.exp3(0.3 * rng.normal(size=3)) @ a
    rpy = pin.rpy.matrixToRpy(R0 @ pin.exp3(0.3 * rng.normal(size=3)))
    return R0, [make_surface("orientation", axis=a, direction=d),
                make_surface("orientation", full=True, rpy=rpy)]  # fmt: skip


def independent_orientation_rows(surface, R: np.ndarray) -> np.ndarray:
    """The rows by plain geometry: u × R a along the tool's b1, b2 (axis form), sin θ k of
    E = R_dᵀ R = exp(θ [k]×) (full form)."""
    import pinocchio as pin

    from constrained_control.surfaces import orthonormal_complement, rotation_from_rpy

    if surface.full:
        E = rotation_from_rpy(surface.rpy).T @ R
        phi = pin.log3(E)
        theta = np.linalg.norm(phi)
        return np.sin(theta) * phi / theta
    b1, b2 = orthonormal_complement(surface.axis)
    x = np.cross(surface.direction, R @ surface.axis)
    return np.array([(R @ b1) @ x, (R @ b2) @ x])


def test_orientation_rows_match_geometry_and_finite_differences():
    """h against geometry; W = ∂h/∂θ (R → exp([θ]×) R) and Hw = dW/dt along R(t) = exp(t[ω]×) R
    against central differences; N = H = 0 (the rows ignore the point); W = the tool's axes at
    alignment (λ is a torque about them)."""
    import pinocchio as pin

    from constrained_control.surfaces import rotation_from_rpy

    rng = np.random.default_rng(14)
    for _ in range(4):
        R0, surfaces = _orientations(rng)
        for s in surfaces:
            assert s.rows == (3 if s.full else 2) and s.rotation
            for _ in range(5):
                R = R0 @ pin.exp3(0.2 * rng.normal(size=3))
                p, pdot, w = rng.normal(size=(3, 3))
                t = s.evaluate_pose(p, R, pdot, w)
                np.testing.assert_allclose(t.h, independent_orientation_rows(s, R), atol=1e-12)
                assert not t.N.any() and not t.Hpdot.any()
                eps = 1e-6
                W_fd = np.column_stack([
                    (s.evaluate_pose(p, pin.exp3(eps * e) @ R).h
                     - s.evaluate_pose(p, pin.exp3(-eps * e) @ R).h) / (2 * eps)
                    for e in np.eye(3)
                ])  # fmt: skip
                np.testing.assert_allclose(t.W, W_fd, atol=1e-8)
                Hw_fd = (
                    s.evaluate_pose(p, pin.exp3(eps * w) @ R).W
                    - s.evaluate_pose(p, pin.exp3(-eps * w) @ R).W
                ) / (2 * eps)
                np.testing.assert_allclose(t.Homega, Hw_fd, atol=1e-8)
            # at the held orientation: rows zero, gradients the tool's axes
            if s.full:
                Rd = rotation_from_rpy(s.rpy)
                t = s.evaluate_pose(p, Rd)
                np.testing.assert_allclose(t.h, 0.0, atol=1e-15)
                np.testing.assert_allclose(t.W, Rd.T, atol=1e-12)  # row i = R_d e_i
            else:
                from constrained_control.surfaces import orthonormal_complement, rotation_z_to

                Rd = rotation_z_to(s.direction) @ pin.exp3(
                    np.array([0.0, 0.0, 0.7])
                )  # R a = d, a = z
                np.testing.assert_allclose(Rd @ s.axis, s.direction, atol=1e-12)
                t = s.evaluate_pose(p, Rd)
                np.testing.assert_allclose(t.h, 0.0, atol=1e-12)
                b1, b2 = orthonormal_complement(s.axis)
                np.testing.assert_allclose(t.W, np.vstack([Rd @ b1, Rd @ b2]), atol=1e-12)
            assert s.draw(np.zeros(3)), "a kind must draw something"


def test_orientation_keys_and_starts_are_checked():
    with pytest.raises(InvalidConstraint, match="full = true needs rpy"):
        make_surface("orientation", full=True)
    with pytest.raises(InvalidConstraint, match="rpy is the rotation held with full = true"):
        make_surface("orientation", axis=[0, 0, 1], direction=[1, 0, 0], rpy=[0, 0, 0])
    with pytest.raises(InvalidConstraint, match="drop direction and axis"):
        make_surface("orientation", full=True, rpy=[0, 0, 0], axis=[0, 0, 1])
    with pytest.raises(InvalidConstraint, match=r"needs axis \(a frame axis\) and direction"):
        make_surface("orientation", axis=[0, 0, 1])
    with pytest.raises(InvalidConstraint, match="key 'direction': the direction is the zero"):
        make_surface("orientation", axis=[0, 0, 1], direction=[0, 0, 0])
    with pytest.raises(InvalidConstraint, match="depend on the frame's rotation"):
        make_surface("orientation", axis=[0, 0, 1], direction=[1, 0, 0]).evaluate(np.zeros(3))
    s = make_surface("orientation", axis=[0, 0, 1], direction=[0, 0, -1])
    assert s.check_start(np.zeros(3), np.diag([1.0, -1.0, -1.0])) is None  # z along −z: held
    assert "180 degrees" in s.check_start(np.zeros(3), np.eye(3))
    f = make_surface("orientation", full=True, rpy=[0.0, 0.0, 0.0])
    assert f.check_start(np.zeros(3), np.eye(3)) is None
    assert "rotated by 100 degrees" in f.check_start(
        np.zeros(3), np.array([[1, 0, 0], [0, np.cos(1.745), -np.sin(1.745)],
                               [0, np.sin(1.745), np.cos(1.745)]])
    )  # fmt: skip
    sphere = surface_kind("sphere")
    with pytest.raises(InvalidConstraint, match="takes no third"):
        register_surface("o2", rows=2, evaluate=sphere.evaluate, keys=sphere.keys,
                         params=sphere.params, draw=sphere.draw, rotation=True,
                         third=sphere.third, check=False)  # fmt: skip
