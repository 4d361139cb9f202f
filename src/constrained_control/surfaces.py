r"""Surface kinds: the one place where a surface's geometry is written.

A constraint holds a point p of a robot frame on a surface. A **surface kind** says, as compiled
functions of that point, what its rows are (conventions §2):

.. math::

    h(p) \in \mathbb{R}^k \ [\mathrm{m}], \qquad
    N = \nabla h^\top \in \mathbb{R}^{k\times 3}, \qquad
    H = (\nabla^2 h\,\dot p)^\top \in \mathbb{R}^{k\times 3}\ [1/\mathrm{s}],

each row a **signed distance with a unit gradient** (so the multiplier of a row is the force
[N] the surface exerts along that row's normal), ``k ≤ 3``. Everything else — J, J̇, γ, the
reduced model, the controller, the truth plant, the spec, ``inspect``, the viewer — is derived
from these three quantities by the rest of the toolkit.

The interface of a kind's compiled ``evaluate`` (an ``@numba.njit`` function)::

    evaluate(prm, p, pdot, h, N, H) -> bool

- ``prm``: ``(NPRM,)`` float64, the surface's parameters as its ``params`` function packed them;
- ``p``, ``pdot``: ``(3,)`` the point [m] and its velocity [m/s], world axes;
- ``h`` ``(3,)``, ``N`` ``(3, 3)``, ``H`` ``(3, 3)``: outputs; the kind writes its first
  ``rows`` entries / rows (the others are ignored);
- returns False where the rows have no gradient (a point on a sphere's centre, on a cylinder's
  axis), True otherwise.

A kind is registered once with :func:`register_surface`: its name (the spec's ``surface = ...``),
its number of rows, ``evaluate``, a pydantic model of its spec keys, a function packing the
validated keys into ``prm``, and its drawing. The built-in kinds below are registered the same
way; ``examples/custom_surface.py`` registers an ellipsoid from outside the package. The
compiled closed loop dispatches over the registry (:mod:`constrained_control.compiled`).
"""

from __future__ import annotations

import difflib
import inspect
import math
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Annotated, Any, NamedTuple

import numpy as np
from numba import njit
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from .errors import InvalidConstraint

#: Floats of parameters per surface (``prm``): enough for every built-in kind and room for more.
NPRM = 16
#: Most rows one surface may have (a point has three degrees of freedom).
MAX_ROWS = 3

__all__ = [
    "MAX_ROWS",
    "NPRM",
    "Circle",
    "Cylinder",
    "Line",
    "Plane",
    "Point",
    "Sphere",
    "Surface",
    "SurfaceDrawing",
    "SurfaceKeys",
    "SurfaceKind",
    "SurfaceTerms",
    "make_surface",
    "register_surface",
    "registered_kinds",
    "surface_kind",
]


# ------------------------------------------------------------------------------------ types
class SurfaceTerms(NamedTuple):
    """A surface's rows evaluated at a point.

    Attributes:
        h: Signed distances (k,) [m].
        N: Unit gradients ∇hᵀ, one row each (k, 3) [-].
        Hpdot: Rows (∇²h ṗ)ᵀ (k, 3) [1/s].
    """

    h: np.ndarray
    N: np.ndarray
    Hpdot: np.ndarray


class SurfaceDrawing(NamedTuple):
    """One drawn piece of a surface, in world coordinates.

    Attributes:
        geometry: A meshcat geometry (or a meshcat object such as a line, carrying its material).
        material: Its meshcat material, or None for objects that carry one.
        transform: (4, 4) placement of the geometry in world.
        samples: Points of the drawn shape in world coordinates (s, 3) [m]; each satisfies
            h = 0 (the viewer tests check it).
    """

    geometry: Any
    material: Any
    transform: np.ndarray
    samples: np.ndarray


class SurfaceKeys(BaseModel):
    """Base of a kind's spec keys: strict, finite, unknown keys refused, frozen."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True, frozen=True)


Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
PositiveFloat = Annotated[float, Field(gt=0.0)]


def _nonzero(v: list[float], what: str) -> list[float]:
    if math.sqrt(sum(x * x for x in v)) < 1e-12:
        raise ValueError(f"the {what} is the zero vector; give a nonzero direction")
    return v


@dataclass(frozen=True, eq=False)
class SurfaceKind:
    """A registered surface kind (see the module docstring for the interface).

    Attributes:
        name: The spec's ``surface = "<name>"``.
        rows: Rows per surface, 1 ≤ rows ≤ 3.
        evaluate: The compiled ``evaluate(prm, p, pdot, h, N, H) -> bool``.
        keys: Pydantic model of the spec keys (a :class:`SurfaceKeys` subclass).
        params: ``params(keys) -> (NPRM,)`` float array for ``evaluate``.
        draw: ``draw(surface, anchor, extent) -> list[SurfaceDrawing]``; ``anchor`` (3,) is the
            constrained point at the start (patches of unbounded shapes are centred near it),
            ``extent`` [m] the size of unbounded shapes.
        linear: True when H is identically zero (planes, lines, points): nothing curves.
        singular: What to call the place where ``evaluate`` returns False, for messages
            (e.g. ``"the sphere's centre"``).
        index: Position in the registry (what the compiled loop dispatches on).
        source_digest: Hash of the source the kind's functions come from (keys the compiled
            loop's cache; see :mod:`constrained_control.compiled`).
    """

    name: str
    rows: int
    evaluate: Any
    keys: type[SurfaceKeys]
    params: Callable[[Any], np.ndarray]
    draw: Callable[..., list[SurfaceDrawing]]
    linear: bool = False
    singular: str = "a point where the surface has no normal"
    index: int = -1
    source_digest: str = ""


_LOCK = threading.Lock()
_REGISTRY: list[SurfaceKind] = []
_BY_NAME: dict[str, SurfaceKind] = {}
#: Incremented by every registration; the compiled loop is rebuilt when it changes.
_VERSION = [0]


def _function_source(fn: Any) -> str | None:
    """The text of the file defining ``fn`` (None when it has no file, e.g. a REPL cell)."""
    py = getattr(fn, "py_func", fn)
    try:
        path = inspect.getsourcefile(py)
        if path is None:
            return None
        with open(path, encoding="utf-8") as f:
            return f.read()
    except (OSError, TypeError):
        return None


def register_surface(
    name: str,
    *,
    rows: int,
    evaluate: Any,
    keys: type[SurfaceKeys],
    params: Callable[[Any], np.ndarray],
    draw: Callable[..., list[SurfaceDrawing]],
    linear: bool = False,
    singular: str = "a point where the surface has no normal",
    replace: bool = False,
    check: bool = True,
) -> SurfaceKind:
    """Register a surface kind; from then on every stage of the toolkit knows it.

    Args:
        name: The spec's ``surface = "<name>"`` (an identifier).
        rows: Number of rows, 1 to 3.
        evaluate: ``@numba.njit`` function ``evaluate(prm, p, pdot, h, N, H) -> bool`` writing
            h (signed distances [m]), N = ∇hᵀ (unit rows) and H = (∇²h ṗ)ᵀ (see the module
            docstring).
        keys: Pydantic model (subclass of :class:`SurfaceKeys`) of the spec keys.
        params: Packs a validated ``keys`` instance into a ``(NPRM,)`` float array.
        draw: ``draw(surface, anchor, extent) -> list[SurfaceDrawing]`` for the viewer.
        linear: True when H is identically zero.
        singular: Name of the place where ``evaluate`` returns False (for error messages).
        replace: Allow re-registering an existing name (it keeps its index); otherwise a
            duplicate name is refused — unless it is the same function from the same file
            (a module imported twice), which returns the registered kind unchanged.
        check: Compile ``evaluate`` once now, the way the control loop will (without
            numba's reference-counted memory), so that a function the loop cannot run —
            one that allocates arrays, say ``d = p - c`` on arrays — is refused here with a
            clear message instead of failing inside the loop's compilation.

    Returns:
        The registered :class:`SurfaceKind`.

    Raises:
        InvalidConstraint: A bad name, row count, key model or a duplicate name.
    """
    if not (isinstance(name, str) and name.isidentifier()):
        raise InvalidConstraint(f"surface kind name {name!r} must be an identifier")
    if not (isinstance(rows, int) and 1 <= rows <= MAX_ROWS):
        raise InvalidConstraint(f"surface kind {name!r}: rows must be 1, 2 or 3, got {rows!r}")
    if not (isinstance(keys, type) and issubclass(keys, SurfaceKeys)):
        raise InvalidConstraint(f"surface kind {name!r}: keys must subclass SurfaceKeys")
    from numba.core import config as numba_config

    # NUMBA_DISABLE_JIT=1 (the mutation check): njit returns the Python function itself.
    interpreted = bool(getattr(numba_config, "DISABLE_JIT", False))
    if not (hasattr(evaluate, "py_func") or (interpreted and callable(evaluate))):
        raise InvalidConstraint(
            f"surface kind {name!r}: evaluate must be a numba @njit function (it runs inside "
            "the compiled control loop)"
        )
    import hashlib

    src = _function_source(evaluate)
    digest = hashlib.sha256((src or "").encode()).hexdigest() if src is not None else ""
    same = _BY_NAME.get(name)
    if same is not None and not replace and _same_definition(same, evaluate, rows, digest):
        return same  # the same file registering the same function again (see below)
    if check and not interpreted:
        _check_compiles(name, evaluate)
    with _LOCK:
        old = _BY_NAME.get(name)
        if old is not None and not replace and _same_definition(old, evaluate, rows, digest):
            # The same file registering the same function again: a module imported twice
            # (run as a script and imported by name, say when numba loads its cached code).
            return old
        if old is not None and not replace:
            raise InvalidConstraint(
                f"surface kind {name!r} is already registered; pass replace=True to redefine it"
            )
        index = old.index if old is not None else len(_REGISTRY)
        kind = SurfaceKind(
            name, rows, evaluate, keys, params, draw, linear, singular, index, digest
        )
        if old is not None:
            _REGISTRY[index] = kind
        else:
            _REGISTRY.append(kind)
        _BY_NAME[name] = kind
        _VERSION[0] += 1
    return kind


def _same_definition(old: SurfaceKind, evaluate: Any, rows: int, digest: str) -> bool:
    """Whether ``evaluate`` is the registered kind's function defined again by the same file."""
    name = getattr(getattr(evaluate, "py_func", evaluate), "__qualname__", None)
    was = getattr(getattr(old.evaluate, "py_func", old.evaluate), "__qualname__", None)
    return bool(digest) and digest == old.source_digest and name == was and rows == old.rows


def _check_compiles(name: str, evaluate: Any) -> None:
    """Compile ``evaluate`` inside an allocation-free function, as the loop does."""
    from numba import types
    from numba.core.errors import NumbaError

    from .layout import KERNEL

    @njit(**{k: v for k, v in KERNEL.items() if k != "cache"})
    def probe(prm, p, pdot, h, N, H):
        return evaluate(prm, p, pdot, h, N, H)

    vec, mat = types.float64[::1], types.float64[:, ::1]
    try:
        probe.compile((vec, vec, vec, vec, mat, mat))
    except NumbaError as exc:
        first = next((ln.strip() for ln in str(exc).splitlines() if ln.strip()), "")
        raise InvalidConstraint(
            f"surface kind {name!r}: evaluate(prm, p, pdot, h, N, H) does not compile for the "
            "control loop, which allocates no arrays (write it with scalars and the output "
            f"arrays h, N, H; no np.array/np.zeros or array arithmetic): {first[:160]}"
        ) from exc


def registered_kinds() -> tuple[SurfaceKind, ...]:
    """Every registered kind, in registry order."""
    with _LOCK:
        return tuple(_REGISTRY)


def registry_version() -> int:
    """A counter that changes with every registration."""
    return _VERSION[0]


def surface_kind(name: str) -> SurfaceKind:
    """The registered kind called ``name``.

    Raises:
        InvalidConstraint: Unknown name (listing the registered ones).
    """
    kind = _BY_NAME.get(name) if isinstance(name, str) else None
    if kind is None:
        valid = [k.name for k in registered_kinds()]
        close = difflib.get_close_matches(str(name), valid, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise InvalidConstraint(
            f"unknown surface {str(name)[:60]!r}{hint}; valid surfaces: {', '.join(valid)}"
        )
    return kind


def kind_at(index: int) -> SurfaceKind:
    """The kind registered at ``index`` (what the generated dispatch binds)."""
    return _REGISTRY[index]


# ---------------------------------------------------------------------------- surfaces
@dataclass(frozen=True, eq=False)
class Surface:
    """One surface: a registered kind and its validated parameters.

    Attributes read like the spec keys (``sphere.center``, ``sphere.radius``; vectors as numpy
    arrays, directions normalised).

    Attributes:
        surface_kind: The registered kind.
        values: The validated spec keys.
        prm: ``(NPRM,)`` the packed parameters (read-only).
    """

    surface_kind: SurfaceKind
    values: SurfaceKeys
    prm: np.ndarray = field(repr=False)

    @property
    def kind(self) -> str:
        """The kind's name (``"sphere"`` ...)."""
        return self.surface_kind.name

    @property
    def rows(self) -> int:
        """Rows this surface contributes to Φ."""
        return self.surface_kind.rows

    @property
    def linear(self) -> bool:
        """Whether its curvature term H is identically zero."""
        return self.surface_kind.linear

    def __getattr__(self, name: str) -> Any:
        values = object.__getattribute__(self, "values")
        if name in type(values).model_fields:
            value = getattr(values, name)
            if isinstance(value, list):
                arr = np.asarray(value, dtype=float)
                if name in _DIRECTIONS:
                    arr = arr / np.linalg.norm(arr)
                return arr
            return value
        raise AttributeError(name)

    def __repr__(self) -> str:
        items = ", ".join(f"{k}={v!r}" for k, v in self.values.model_dump().items())
        return f"{self.kind}({items})"

    def evaluate(self, p: Sequence[float], pdot: Sequence[float] | None = None) -> SurfaceTerms:
        """h, ∇hᵀ and (∇²h ṗ)ᵀ at the point p [m] moving at ṗ [m/s] (zero when omitted).

        Raises:
            InvalidConstraint: At a point where the rows have no gradient.
        """
        p_ = np.ascontiguousarray(p, dtype=float).reshape(3)
        v_ = np.zeros(3) if pdot is None else np.ascontiguousarray(pdot, dtype=float).reshape(3)
        h = np.zeros(MAX_ROWS)
        N = np.zeros((MAX_ROWS, 3))
        H = np.zeros((MAX_ROWS, 3))
        if not self.surface_kind.evaluate(self.prm, p_, v_, h, N, H):
            raise singular_point_error(self.surface_kind)
        k = self.rows
        return SurfaceTerms(h[:k].copy(), N[:k].copy(), H[:k].copy())

    def draw(self, anchor: np.ndarray, extent: float = 0.6) -> list[SurfaceDrawing]:
        """The kind's drawing of this surface near ``anchor`` (see :class:`SurfaceKind`)."""
        return self.surface_kind.draw(self, np.asarray(anchor, dtype=float), float(extent))


#: Keys normalised to unit length when read as attributes.
_DIRECTIONS = frozenset({"normal", "axis", "direction"})


def singular_point_error(kind: SurfaceKind) -> InvalidConstraint:
    """The error for a constrained point where ``kind``'s rows have no gradient."""
    return InvalidConstraint(
        f"the constrained point is on {kind.singular}, where the {kind.name}'s distance has "
        "no gradient; start the robot away from it"
    )


def make_surface(kind: str | SurfaceKind, /, **keys: Any) -> Surface:
    """Build a surface of a registered kind from its keys (the spec's, as Python values).

    Raises:
        InvalidConstraint: Unknown kind, or keys its model refuses (one line naming the key).
    """
    sk = kind if isinstance(kind, SurfaceKind) else surface_kind(kind)
    clean = {
        k: (np.asarray(v, dtype=float).tolist() if _is_vector(v) else v) for k, v in keys.items()
    }
    clean = {
        k: (float(v) if isinstance(v, int | np.floating) and not isinstance(v, bool) else v)
        for k, v in clean.items()
    }
    try:
        values = sk.keys.model_validate(clean)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(x) for x in err.get("loc", ()) if not isinstance(x, int))
        msg = str(err.get("msg", "invalid")).removeprefix("Value error, ")
        got = err.get("input")
        shown = "" if isinstance(got, dict) else f" (got {str(got)[:60]})"
        raise InvalidConstraint(f"{sk.name}: key {loc!r}: {msg}{shown}") from exc
    prm = np.zeros(NPRM)
    packed = np.asarray(sk.params(values), dtype=float).reshape(-1)
    if packed.size > NPRM or not np.all(np.isfinite(packed)):
        raise InvalidConstraint(f"{sk.name}: params must be at most {NPRM} finite floats")
    prm[: packed.size] = packed
    prm.flags.writeable = False
    return Surface(sk, values, prm)


def _is_vector(v: Any) -> bool:
    return isinstance(v, np.ndarray | list | tuple)


# ------------------------------------------------------------------ geometry helpers (numpy)
def orthonormal_complement(a: np.ndarray) -> np.ndarray:
    """Two unit vectors (2, 3) orthogonal to unit ``a`` and to each other (deterministic)."""
    helper = np.eye(3)[int(np.argmin(np.abs(a)))]
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    return np.vstack([e1, e2])


def rotation_y_to(direction: np.ndarray) -> np.ndarray:
    """A rotation (3, 3) taking the local y axis (meshcat cylinders) to unit ``direction``."""
    y = np.array([0.0, 1.0, 0.0])
    d = direction / np.linalg.norm(direction)
    c = float(y @ d)
    if c > 1 - 1e-12:
        return np.eye(3)
    if c < -1 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    axis = np.cross(y, d)
    axis /= np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    angle = math.acos(c)
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * (K @ K)


def rotation_z_to(direction: np.ndarray) -> np.ndarray:
    """A rotation (3, 3) taking the local z axis to unit ``direction``."""
    Rzy = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # z → y
    return rotation_y_to(direction) @ Rzy


def homogeneous(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The (4, 4) transform of rotation R and translation p."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def surface_material(opacity: float = 0.35) -> Any:
    """The translucent material of drawn surfaces."""
    import meshcat.geometry as g

    return g.MeshPhongMaterial(color=SURFACE_COLOR, opacity=opacity, transparent=True)


def polyline(points: np.ndarray, color: int, width: float = 3.0, loop: bool = False) -> Any:
    """A meshcat line (or closed loop) through ``points`` (s, 3)."""
    import meshcat.geometry as g

    geom = g.PointsGeometry(np.asarray(points, dtype=np.float32).T)
    mat = g.LineBasicMaterial(color=color, linewidth=width)
    return (g.LineLoop if loop else g.Line)(geom, mat)


SURFACE_COLOR = 0x3C8DDB


# =============================================================== the built-in surface kinds
# plane ------------------------------------------------------------------------------------
class PlaneKeys(SurfaceKeys):
    """``surface = "plane"``: a point on it and its normal (world axes)."""

    point: Vec3
    normal: Vec3

    @field_validator("normal")
    @classmethod
    def _n(cls, v: list[float]) -> list[float]:
        return _nonzero(v, "normal")


@njit(cache=True, error_model="numpy")
def plane_rows(prm, p, pdot, h, N, H):
    """One row n·(p − p0) [m]; prm = (p0, n)."""
    h[0] = prm[3] * (p[0] - prm[0]) + prm[4] * (p[1] - prm[1]) + prm[5] * (p[2] - prm[2])
    for i in range(3):
        N[0, i] = prm[3 + i]
        H[0, i] = 0.0
    return True


def _plane_params(k: PlaneKeys) -> np.ndarray:
    n = np.asarray(k.normal, float)
    return np.concatenate([k.point, n / np.linalg.norm(n)])


def _draw_plane(s: Surface, anchor: np.ndarray, extent: float) -> list[SurfaceDrawing]:
    import meshcat.geometry as g

    n = s.normal
    centre = anchor - float(n @ (anchor - s.point)) * n  # the anchor's foot on the plane
    R = rotation_z_to(n)
    uv = np.random.default_rng(0).uniform(-extent / 2, extent / 2, size=(40, 2))
    samples = centre + np.column_stack([uv, np.zeros(len(uv))]) @ R.T
    box = g.Box([extent, extent, 0.002])
    return [SurfaceDrawing(box, surface_material(), homogeneous(R, centre), samples)]


# sphere -----------------------------------------------------------------------------------
class SphereKeys(SurfaceKeys):
    """``surface = "sphere"``: centre and radius [m]."""

    center: Vec3
    radius: PositiveFloat


@njit(cache=True, error_model="numpy")
def sphere_rows(prm, p, pdot, h, N, H):
    """One row ‖p − c‖ − r [m]; prm = (c, r). ∇h = u = (p − c)/ρ, ∇²h ṗ = (ṗ − u(u·ṗ))/ρ."""
    d0, d1, d2 = p[0] - prm[0], p[1] - prm[1], p[2] - prm[2]
    rho = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if rho < 1e-9:
        return False
    u0, u1, u2 = d0 / rho, d1 / rho, d2 / rho
    s = u0 * pdot[0] + u1 * pdot[1] + u2 * pdot[2]
    h[0] = rho - prm[3]
    N[0, 0], N[0, 1], N[0, 2] = u0, u1, u2
    H[0, 0] = (pdot[0] - u0 * s) / rho
    H[0, 1] = (pdot[1] - u1 * s) / rho
    H[0, 2] = (pdot[2] - u2 * s) / rho
    return True


def _sphere_params(k: SphereKeys) -> np.ndarray:
    return np.array([*k.center, k.radius])


def _draw_sphere(s: Surface, anchor: np.ndarray, extent: float) -> list[SurfaceDrawing]:
    import meshcat.geometry as g

    u = np.random.default_rng(0).normal(size=(60, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    T = homogeneous(np.eye(3), s.center)
    return [SurfaceDrawing(g.Sphere(s.radius), surface_material(), T, s.center + s.radius * u)]


# cylinder and circle (radial distance about an axis) --------------------------------------
@njit(cache=True, inline="always", error_model="numpy")
def _radial(prm, p, pdot):
    """About the line through c = prm[0:3] along unit a = prm[3:6]:
    (ok, a·(p − c), ρ, u (3 floats), (∇²ρ) ṗ (3 floats)).

    ρ = ‖P(p − c)‖ with P = I − a aᵀ, u = P(p − c)/ρ, (∇²ρ) ṗ = (P ṗ − u (u·ṗ))/ρ.
    ok is False on the axis.
    """
    a0, a1, a2 = prm[3], prm[4], prm[5]
    d0, d1, d2 = p[0] - prm[0], p[1] - prm[1], p[2] - prm[2]
    da = a0 * d0 + a1 * d1 + a2 * d2
    w0, w1, w2 = d0 - a0 * da, d1 - a1 * da, d2 - a2 * da
    rho = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if rho < 1e-9:
        return False, da, rho, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    u0, u1, u2 = w0 / rho, w1 / rho, w2 / rho
    pa = a0 * pdot[0] + a1 * pdot[1] + a2 * pdot[2]
    s = u0 * pdot[0] + u1 * pdot[1] + u2 * pdot[2]
    h0 = (pdot[0] - a0 * pa - u0 * s) / rho
    h1 = (pdot[1] - a1 * pa - u1 * s) / rho
    h2 = (pdot[2] - a2 * pa - u2 * s) / rho
    return True, da, rho, u0, u1, u2, h0, h1, h2


class CylinderKeys(SurfaceKeys):
    """``surface = "cylinder"``: a point of the axis, its direction, the radius [m]."""

    center: Vec3
    axis: Vec3
    radius: PositiveFloat

    @field_validator("axis")
    @classmethod
    def _a(cls, v: list[float]) -> list[float]:
        return _nonzero(v, "axis")


@njit(cache=True, error_model="numpy")
def cylinder_rows(prm, p, pdot, h, N, H):
    """One row: distance to the axis − r [m]; prm = (c, a, r)."""
    ok, _, rho, u0, u1, u2, h0, h1, h2 = _radial(prm, p, pdot)
    if not ok:
        return False
    h[0] = rho - prm[6]
    N[0, 0], N[0, 1], N[0, 2] = u0, u1, u2
    H[0, 0], H[0, 1], H[0, 2] = h0, h1, h2
    return True


def _cylinder_params(k: CylinderKeys) -> np.ndarray:
    a = np.asarray(k.axis, float)
    return np.array([*k.center, *(a / np.linalg.norm(a)), k.radius])


def _draw_cylinder(s: Surface, anchor: np.ndarray, extent: float) -> list[SurfaceDrawing]:
    import meshcat.geometry as g

    a = s.axis
    centre = s.center + float(a @ (anchor - s.center)) * a
    R = rotation_y_to(a)
    rng = np.random.default_rng(0)
    theta = rng.uniform(0, 2 * math.pi, 60)
    y = rng.uniform(-extent / 2, extent / 2, 60)
    local = np.column_stack([s.radius * np.cos(theta), y, s.radius * np.sin(theta)])
    geom = g.Cylinder(extent, s.radius)
    return [
        SurfaceDrawing(geom, surface_material(0.25), homogeneous(R, centre), centre + local @ R.T)
    ]


class CircleKeys(SurfaceKeys):
    """``surface = "circle"``: centre, the normal of its plane, radius [m]."""

    center: Vec3
    normal: Vec3
    radius: PositiveFloat

    @field_validator("normal")
    @classmethod
    def _n(cls, v: list[float]) -> list[float]:
        return _nonzero(v, "normal")


@njit(cache=True, error_model="numpy")
def circle_rows(prm, p, pdot, h, N, H):
    """Two rows: n·(p − c), then the radial distance in that plane − r [m]; prm = (c, n, r)."""
    ok, da, rho, u0, u1, u2, h0, h1, h2 = _radial(prm, p, pdot)
    if not ok:
        return False
    h[0] = da
    h[1] = rho - prm[6]
    for i in range(3):
        N[0, i] = prm[3 + i]
        H[0, i] = 0.0
    N[1, 0], N[1, 1], N[1, 2] = u0, u1, u2
    H[1, 0], H[1, 1], H[1, 2] = h0, h1, h2
    return True


def _circle_params(k: CircleKeys) -> np.ndarray:
    n = np.asarray(k.normal, float)
    return np.array([*k.center, *(n / np.linalg.norm(n)), k.radius])


def _draw_circle(s: Surface, anchor: np.ndarray, extent: float) -> list[SurfaceDrawing]:
    e1, e2 = orthonormal_complement(s.normal)
    theta = np.linspace(0, 2 * math.pi, 129)[:-1]
    pts = s.center + s.radius * (np.outer(np.cos(theta), e1) + np.outer(np.sin(theta), e2))
    return [SurfaceDrawing(polyline(pts, SURFACE_COLOR, 4.0, loop=True), None, np.eye(4), pts)]


# line -------------------------------------------------------------------------------------
class LineKeys(SurfaceKeys):
    """``surface = "line"``: a point on it and its direction."""

    point: Vec3
    direction: Vec3

    @field_validator("direction")
    @classmethod
    def _d(cls, v: list[float]) -> list[float]:
        return _nonzero(v, "direction")


@njit(cache=True, error_model="numpy")
def line_rows(prm, p, pdot, h, N, H):
    """Two rows e_i·(p − p0) [m] along two orthonormal directions e1, e2 ⊥ the line;
    prm = (p0, e1, e2)."""
    for r in range(2):
        acc = 0.0
        for i in range(3):
            e = prm[3 + 3 * r + i]
            acc += e * (p[i] - prm[i])
            N[r, i] = e
            H[r, i] = 0.0
        h[r] = acc
    return True


def _line_params(k: LineKeys) -> np.ndarray:
    d = np.asarray(k.direction, float)
    E = orthonormal_complement(d / np.linalg.norm(d))
    return np.concatenate([k.point, E.reshape(-1)])


def _draw_line(s: Surface, anchor: np.ndarray, extent: float) -> list[SurfaceDrawing]:
    d = s.direction
    foot = s.point + float(d @ (anchor - s.point)) * d
    pts = foot + np.outer(np.linspace(-extent / 2, extent / 2, 41), d)
    return [SurfaceDrawing(polyline(pts, SURFACE_COLOR, 4.0), None, np.eye(4), pts)]


# point ------------------------------------------------------------------------------------
class PointKeys(SurfaceKeys):
    """``surface = "point"``: the fixed point [m]."""

    point: Vec3


@njit(cache=True, error_model="numpy")
def point_rows(prm, p, pdot, h, N, H):
    """Three rows p − p0 in world axes [m]; prm = p0."""
    for r in range(3):
        h[r] = p[r] - prm[r]
        for i in range(3):
            N[r, i] = 1.0 if i == r else 0.0
            H[r, i] = 0.0
    return True


def _point_params(k: PointKeys) -> np.ndarray:
    return np.asarray(k.point, float)


def _draw_point(s: Surface, anchor: np.ndarray, extent: float) -> list[SurfaceDrawing]:
    import meshcat.geometry as g

    mat = g.MeshPhongMaterial(color=SURFACE_COLOR)
    return [SurfaceDrawing(g.Sphere(0.015), mat, homogeneous(np.eye(3), s.point), s.point[None])]


register_surface(
    "plane",
    rows=1,
    evaluate=plane_rows,
    keys=PlaneKeys,
    params=_plane_params,
    draw=_draw_plane,
    linear=True,
    check=False,
)
register_surface(
    "sphere",
    rows=1,
    evaluate=sphere_rows,
    keys=SphereKeys,
    params=_sphere_params,
    draw=_draw_sphere,
    singular="the sphere's centre",
    check=False,
)
register_surface(
    "cylinder",
    rows=1,
    evaluate=cylinder_rows,
    keys=CylinderKeys,
    params=_cylinder_params,
    draw=_draw_cylinder,
    singular="the cylinder's axis",
    check=False,
)
register_surface(
    "circle",
    rows=2,
    evaluate=circle_rows,
    keys=CircleKeys,
    params=_circle_params,
    draw=_draw_circle,
    singular="the circle's axis",
    check=False,
)
register_surface(
    "line",
    rows=2,
    evaluate=line_rows,
    keys=LineKeys,
    params=_line_params,
    draw=_draw_line,
    linear=True,
    check=False,
)
register_surface(
    "point",
    rows=3,
    evaluate=point_rows,
    keys=PointKeys,
    params=_point_params,
    draw=_draw_point,
    linear=True,
    check=False,
)


# ------------------------------------------------------------ constructors of the built-ins
def Plane(point: Sequence[float], normal: Sequence[float]) -> Surface:
    """Plane through ``point`` with normal ``normal``: one row n·(p − p0) [m]."""
    return make_surface("plane", point=point, normal=normal)


def Sphere(center: Sequence[float], radius: float) -> Surface:
    """Sphere of ``radius`` about ``center``: one row ‖p − c‖ − r [m]."""
    return make_surface("sphere", center=center, radius=radius)


def Cylinder(center: Sequence[float], axis: Sequence[float], radius: float) -> Surface:
    """Infinite cylinder of ``radius`` about the axis through ``center`` along ``axis``:
    one row, the distance to the axis − r [m]."""
    return make_surface("cylinder", center=center, axis=axis, radius=radius)


def Circle(center: Sequence[float], normal: Sequence[float], radius: float) -> Surface:
    """Circle of ``radius`` about ``center`` in the plane of ``normal``: two rows, n·(p − c)
    and the radial distance in that plane − r [m]."""
    return make_surface("circle", center=center, normal=normal, radius=radius)


def Line(point: Sequence[float], direction: Sequence[float]) -> Surface:
    """Straight line through ``point`` along ``direction``: two rows, the distances along two
    orthonormal directions perpendicular to it [m] (:attr:`line_normals`)."""
    return make_surface("line", point=point, direction=direction)


def Point(point: Sequence[float]) -> Surface:
    """The fixed point ``point``: three rows p − p0 in world axes [m]."""
    return make_surface("point", point=point)


def line_normals(surface: Surface) -> np.ndarray:
    """The two row directions (2, 3) of a ``line`` surface."""
    return np.asarray(surface.prm[3:9]).reshape(2, 3).copy()


def surface_keys_table(kinds: Mapping[str, SurfaceKind] | None = None) -> dict[str, list[str]]:
    """Spec keys per registered kind (for docs and ``inspect``)."""
    src = kinds if kinds is not None else {k.name: k for k in registered_kinds()}
    return {name: list(k.keys.model_fields) for name, k in src.items()}
