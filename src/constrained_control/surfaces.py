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

**Tool axis** (conventions §2): a constraint may also hold a frame axis along the inward normal
−∇h of a one-row kind (two more rows, :func:`constrained_control.constraint.axis_rows`). Their
Jacobian needs the Hessian ∇²h (three calls of ``evaluate`` with unit ṗ) and their γ the third
derivative of h. A kind may register it as an optional compiled function::

    third(prm, p, a, b, T) -> bool      # T[r] = ∇³h_r[a, b] = D_a(∇²h_r b)  (k, 3) [1/m²]

(analytic for the sphere and the cylinder; a linear kind needs none: it is zero). A curved kind
that registers none gets central differences of its own ``evaluate`` instead
(:func:`difference_points`, :func:`difference_quotient`: H at p ± δ â with δ =
:data:`THIRD_STEP`; measured on the example's ellipsoid against its analytic ``third``: a
relative error of ~1e-10 (median) to ~4e-10 (worst of 200 points), tests/test_surfaces.py).

**Rows that depend on the frame's rotation** (``rotation=True``, the built-in ``orientation``):
``evaluate`` then also gets the frame's rotation R (3, 3) and angular velocity ω (3,) [rad/s]
and writes, besides h, N = ∂h/∂p and H = d/dt N, the gradient W = ∂h/∂θ with respect to a
small world rotation θ of the frame (R → exp([θ]×) R) and its rate Hw = d/dt W, so that
Φ̇ = N ṗ + W ω::

    evaluate(prm, p, R, pdot, omega, h, N, W, H, Hw) -> bool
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
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .errors import InvalidConstraint

#: Floats of parameters per surface (``prm``): enough for every built-in kind and room for more.
NPRM = 16
#: Most rows one surface may have (a point has three degrees of freedom).
MAX_ROWS = 3
#: Step [m] of the central differences standing in for a curved kind's third derivative when it
#: registers none (see the module docstring).
THIRD_STEP = 1e-6

__all__ = [
    "MAX_ROWS",
    "NPRM",
    "Circle",
    "Cylinder",
    "Line",
    "Orientation",
    "Plane",
    "Point",
    "PoseTerms",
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


class PoseTerms(NamedTuple):
    """A kind's rows at a frame pose (any kind; W and Homega are zero for point kinds).

    Attributes:
        h: The rows (k,) [m, or dimensionless for rotation rows].
        N: ∂h/∂p (k, 3).
        W: ∂h/∂θ (k, 3), θ a small world rotation of the frame.
        Hpdot: d/dt N along (ṗ, ω) (k, 3).
        Homega: d/dt W along (ṗ, ω) (k, 3).
    """

    h: np.ndarray
    N: np.ndarray
    W: np.ndarray
    Hpdot: np.ndarray
    Homega: np.ndarray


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
        rotation: True when the rows depend on the frame's rotation (``evaluate`` then takes
            R and ω; see the module docstring).
        third: The optional compiled ``third(prm, p, a, b, T) -> bool`` (None: zero for a
            linear kind, central differences of ``evaluate`` otherwise).
        row_count: ``row_count(keys) -> int`` when the number of rows depends on the keys
            (``rows`` is then the most); None: always ``rows``.
        check_start: ``check_start(surface, p, R) -> str | None``: why a start with the point
            at p and the frame at rotation R is refused (e.g. more than 90° from the held
            orientation), or None.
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
    rotation: bool = False
    third: Any = None
    row_count: Callable[[Any], int] | None = None
    check_start: Callable[..., str | None] | None = None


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
    rotation: bool = False,
    third: Any = None,
    row_count: Callable[[Any], int] | None = None,
    check_start: Callable[..., str | None] | None = None,
) -> SurfaceKind:
    """Register a surface kind; from then on every stage of the toolkit knows it.

    Args:
        name: The spec's ``surface = "<name>"`` (an identifier).
        rows: Number of rows, 1 to 3 (the most, with ``row_count``).
        evaluate: ``@numba.njit`` function ``evaluate(prm, p, pdot, h, N, H) -> bool`` writing
            h (signed distances [m]), N = ∇hᵀ (unit rows) and H = (∇²h ṗ)ᵀ (see the module
            docstring); with ``rotation=True``
            ``evaluate(prm, p, R, pdot, omega, h, N, W, H, Hw) -> bool``.
        keys: Pydantic model (subclass of :class:`SurfaceKeys`) of the spec keys.
        params: Packs a validated ``keys`` instance into a ``(NPRM,)`` float array.
        draw: ``draw(surface, anchor, extent) -> list[SurfaceDrawing]`` for the viewer.
        linear: True when H is identically zero.
        singular: Name of the place where ``evaluate`` returns False (for error messages).
        rotation: The rows depend on the frame's rotation (see the module docstring).
        third: Optional ``@numba.njit`` ``third(prm, p, a, b, T) -> bool`` writing
            T[r] = ∇³h_r[a, b] (what a tool axis on the kind needs; see the module docstring).
        row_count: ``row_count(keys) -> int`` when the rows depend on the keys.
        check_start: ``check_start(surface, p, R) -> str | None``, refusing a start.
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
    for what, fn in (("evaluate", evaluate), ("third", third)):
        if fn is None and what == "third":
            continue
        if not (hasattr(fn, "py_func") or (interpreted and callable(fn))):
            raise InvalidConstraint(
                f"surface kind {name!r}: {what} must be a numba @njit function (it runs inside "
                "the compiled control loop)"
            )
    if rotation and third is not None:
        raise InvalidConstraint(
            f"surface kind {name!r}: a kind whose rows depend on the rotation takes no third "
            "(no tool axis is held on it)"
        )
    import hashlib

    src = _function_source(evaluate)
    if src is not None and third is not None:
        more = _function_source(third)
        src = None if more is None else src + more
    digest = hashlib.sha256((src or "").encode()).hexdigest() if src is not None else ""
    same = _BY_NAME.get(name)
    if same is not None and not replace and _same_definition(same, evaluate, rows, digest):
        return same  # the same file registering the same function again (see below)
    if check and not interpreted:
        _check_compiles(name, evaluate, rotation, third)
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
            name,
            rows,
            evaluate,
            keys,
            params,
            draw,
            linear,
            singular,
            index,
            digest,
            bool(rotation),
            third,
            row_count,
            check_start,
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


def _check_compiles(name: str, evaluate: Any, rotation: bool = False, third: Any = None) -> None:
    """Compile ``evaluate`` (and ``third``) inside an allocation-free function, as the loop
    does."""
    from numba import types
    from numba.core.errors import NumbaError

    from .layout import KERNEL

    options = {k: v for k, v in KERNEL.items() if k != "cache"}
    vec, mat = types.float64[::1], types.float64[:, ::1]
    probes: list[tuple[str, Any, tuple[Any, ...], str]] = []
    if rotation:

        @njit(**options)
        def probe_pose(prm, p, R, pdot, omega, h, N, W, H, Hw):
            return evaluate(prm, p, R, pdot, omega, h, N, W, H, Hw)

        signature = (vec, vec, mat, vec, vec, vec, mat, mat, mat, mat)
        probes.append(("evaluate(prm, p, R, pdot, omega, h, N, W, H, Hw)", probe_pose, signature,
                       "h, N, W, H, Hw"))  # fmt: skip
    else:

        @njit(**options)
        def probe(prm, p, pdot, h, N, H):
            return evaluate(prm, p, pdot, h, N, H)

        probes.append(("evaluate(prm, p, pdot, h, N, H)", probe, (vec,) * 4 + (mat, mat),
                       "h, N, H"))  # fmt: skip
    if third is not None:

        @njit(**options)
        def probe_third(prm, p, a, b, T):
            return third(prm, p, a, b, T)

        probes.append(("third(prm, p, a, b, T)", probe_third, (vec,) * 4 + (mat,), "T"))
    for call, fn, signature, outputs in probes:
        try:
            fn.compile(signature)
        except NumbaError as exc:
            first = next((ln.strip() for ln in str(exc).splitlines() if ln.strip()), "")
            raise InvalidConstraint(
                f"surface kind {name!r}: {call} does not compile for the control loop, which "
                f"allocates no arrays (write it with scalars and the output arrays {outputs}; "
                f"no np.array/np.zeros or array arithmetic): {first[:160]}"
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
    n_rows: int = field(default=-1, repr=False)

    def __post_init__(self) -> None:
        if self.n_rows < 0:
            object.__setattr__(self, "n_rows", self.surface_kind.rows)

    @property
    def kind(self) -> str:
        """The kind's name (``"sphere"`` ...)."""
        return self.surface_kind.name

    @property
    def rows(self) -> int:
        """Rows this surface contributes to Φ."""
        return self.n_rows

    @property
    def rotation(self) -> bool:
        """Whether its rows depend on the frame's rotation (``orientation``)."""
        return self.surface_kind.rotation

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
            InvalidConstraint: At a point where the rows have no gradient, or for a kind whose
                rows depend on the frame's rotation (use :meth:`evaluate_pose`).
        """
        if self.rotation:
            raise InvalidConstraint(
                f"the {self.kind}'s rows depend on the frame's rotation: evaluate them with "
                "evaluate_pose(p, R, pdot, omega)"
            )
        p_ = _vec3(p)
        v_ = np.zeros(3) if pdot is None else _vec3(pdot)
        h = np.zeros(MAX_ROWS)
        N = np.zeros((MAX_ROWS, 3))
        H = np.zeros((MAX_ROWS, 3))
        if not self.surface_kind.evaluate(self.prm, p_, v_, h, N, H):
            raise singular_point_error(self.surface_kind)
        k = self.rows
        return SurfaceTerms(h[:k].copy(), N[:k].copy(), H[:k].copy())

    def evaluate_pose(
        self,
        p: Sequence[float],
        R: np.ndarray,
        pdot: Sequence[float] | None = None,
        omega: Sequence[float] | None = None,
    ) -> PoseTerms:
        """The rows at a frame pose: point p [m], rotation R (3, 3), moving at ṗ [m/s] and
        ω [rad/s] (zero when omitted). Any kind: point kinds ignore R and ω (W = Hw = 0).

        Raises:
            InvalidConstraint: Where the rows have no gradient.
        """
        p_ = _vec3(p)
        v_ = np.zeros(3) if pdot is None else _vec3(pdot)
        w_ = np.zeros(3) if omega is None else _vec3(omega)
        R_ = np.ascontiguousarray(R, dtype=float).reshape(3, 3)
        h = np.zeros(MAX_ROWS)
        N, W, H, Hw = (np.zeros((MAX_ROWS, 3)) for _ in range(4))
        if self.rotation:
            ok = self.surface_kind.evaluate(self.prm, p_, R_, v_, w_, h, N, W, H, Hw)
        else:
            ok = self.surface_kind.evaluate(self.prm, p_, v_, h, N, H)
        if not ok:
            raise singular_point_error(self.surface_kind)
        k = self.rows
        return PoseTerms(h[:k].copy(), N[:k].copy(), W[:k].copy(), H[:k].copy(), Hw[:k].copy())

    def third(self, p: Sequence[float], a: Sequence[float], b: Sequence[float]) -> np.ndarray:
        """The third derivative ∇³h_r[a, b] = D_a(∇²h_r b) (k, 3) of each row at p.

        From the kind's registered ``third``; zero for a linear kind; otherwise the central
        differences the compiled loop uses (:func:`difference_points`, step
        :data:`THIRD_STEP`).

        Raises:
            InvalidConstraint: A kind whose rows depend on the rotation, or a point where the
                rows have no gradient.
        """
        if self.rotation:
            raise InvalidConstraint(f"the {self.kind}'s rows have no third derivative in p")
        kind = self.surface_kind
        p_, a_, b_ = _vec3(p), _vec3(a), _vec3(b)
        T = np.zeros((MAX_ROWS, 3))
        if kind.third is not None:
            ok = kind.third(self.prm, p_, a_, b_, T)
        elif kind.linear:
            ok = True
        else:
            pp, pm, hs = np.zeros(3), np.zeros(3), np.zeros(MAX_ROWS)
            Ns, Hp, Hm = (np.zeros((MAX_ROWS, 3)) for _ in range(3))
            scale = difference_points(p_, a_, pp, pm)
            ok = scale == 0.0 or (
                kind.evaluate(self.prm, pp, b_, hs, Ns, Hp)
                and kind.evaluate(self.prm, pm, b_, hs, Ns, Hm)
            )
            if scale != 0.0:
                difference_quotient(Hp, Hm, scale, T)
        if not ok:
            raise singular_point_error(kind)
        return T[: self.rows].copy()

    def check_start(self, p: Sequence[float], R: np.ndarray) -> str | None:
        """Why a start with the point at p and the frame at rotation R is refused, or None
        (the kind's ``check_start``; None for kinds without one)."""
        fn = self.surface_kind.check_start
        if fn is None:
            return None
        return fn(self, _vec3(p), np.asarray(R, dtype=float).reshape(3, 3))

    def draw(self, anchor: np.ndarray, extent: float = 0.6) -> list[SurfaceDrawing]:
        """The kind's drawing of this surface near ``anchor`` (see :class:`SurfaceKind`)."""
        return self.surface_kind.draw(self, np.asarray(anchor, dtype=float), float(extent))


def _vec3(x: Any) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=float).reshape(3)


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
        where = f"key {loc!r}: " if loc else ""
        raise InvalidConstraint(f"{sk.name}: {where}{msg}{shown}") from exc
    prm = np.zeros(NPRM)
    packed = np.asarray(sk.params(values), dtype=float).reshape(-1)
    if packed.size > NPRM or not np.all(np.isfinite(packed)):
        raise InvalidConstraint(f"{sk.name}: params must be at most {NPRM} finite floats")
    prm[: packed.size] = packed
    prm.flags.writeable = False
    rows = sk.rows if sk.row_count is None else int(sk.row_count(values))
    if not 1 <= rows <= sk.rows:
        raise InvalidConstraint(f"{sk.name}: row_count gave {rows} rows, not 1 to {sk.rows}")
    return Surface(sk, values, prm, rows)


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


# ----------------------------------------------------------- compiled helpers of every kind
@njit(cache=True, inline="always", error_model="numpy")
def cross3(a0, a1, a2, b0, b1, b2):
    """a × b of two vectors given by their components."""
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True, inline="always", error_model="numpy")
def difference_points(p, a, pp, pm):
    """p ± δ â into pp, pm (δ = THIRD_STEP, â = a/|a|); returns |a| (0: a = 0).

    With :func:`difference_quotient`, the central difference that stands in for ∇³h[a, b]
    of a curved kind that registers no ``third``: D_a(∇²h b) ≈ |a| (H(p + δâ; b) −
    H(p − δâ; b)) / (2δ), H(p; b) = ∇²h(p) b from the kind's ``evaluate``.
    """
    s = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    if s == 0.0:
        return 0.0
    for i in range(3):
        step = THIRD_STEP * a[i] / s
        pp[i] = p[i] + step
        pm[i] = p[i] - step
    return s


@njit(cache=True, inline="always", error_model="numpy")
def difference_quotient(Hp, Hm, scale, T):
    """T = scale (Hp − Hm) / (2δ), every row (see :func:`difference_points`)."""
    c = scale / (2.0 * THIRD_STEP)
    for r in range(Hp.shape[0]):
        for i in range(3):
            T[r, i] = c * (Hp[r, i] - Hm[r, i])


@njit(cache=True, inline="always", error_model="numpy")
def zero_third(T):
    """T = 0: the third derivative of a linear kind."""
    for r in range(T.shape[0]):
        for i in range(3):
            T[r, i] = 0.0
    return True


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


@njit(cache=True, error_model="numpy")
def sphere_third(prm, p, a, b, T):
    """∇³h[a, b] = −(P a (u·b) + P b (u·a) + u (a·P b))/ρ² with P = I − u uᵀ [1/m²]."""
    d0, d1, d2 = p[0] - prm[0], p[1] - prm[1], p[2] - prm[2]
    rho = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if rho < 1e-9:
        return False
    u0, u1, u2 = d0 / rho, d1 / rho, d2 / rho
    ua = u0 * a[0] + u1 * a[1] + u2 * a[2]
    ub = u0 * b[0] + u1 * b[1] + u2 * b[2]
    aPb = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] - ua * ub
    k = 1.0 / (rho * rho)
    T[0, 0] = -k * ((a[0] - u0 * ua) * ub + (b[0] - u0 * ub) * ua + u0 * aPb)
    T[0, 1] = -k * ((a[1] - u1 * ua) * ub + (b[1] - u1 * ub) * ua + u1 * aPb)
    T[0, 2] = -k * ((a[2] - u2 * ua) * ub + (b[2] - u2 * ub) * ua + u2 * aPb)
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


@njit(cache=True, error_model="numpy")
def cylinder_third(prm, p, a, b, T):
    """∇³h[a, b] = −(Q a (u·b) + Q b (u·a) + u (a·Q b))/ρ² with Q = I − ĉĉᵀ − u uᵀ
    (ĉ the cylinder's axis, u the radial unit vector) [1/m²]."""
    ok, _, rho, u0, u1, u2, _, _, _ = _radial(prm, p, a)
    if not ok:
        return False
    c0, c1, c2 = prm[3], prm[4], prm[5]
    ca = c0 * a[0] + c1 * a[1] + c2 * a[2]
    cb = c0 * b[0] + c1 * b[1] + c2 * b[2]
    ua = u0 * a[0] + u1 * a[1] + u2 * a[2]
    ub = u0 * b[0] + u1 * b[1] + u2 * b[2]
    aQb = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] - ca * cb - ua * ub
    k = 1.0 / (rho * rho)
    T[0, 0] = -k * ((a[0] - c0 * ca - u0 * ua) * ub + (b[0] - c0 * cb - u0 * ub) * ua + u0 * aQb)
    T[0, 1] = -k * ((a[1] - c1 * ca - u1 * ua) * ub + (b[1] - c1 * cb - u1 * ub) * ua + u1 * aQb)
    T[0, 2] = -k * ((a[2] - c2 * ca - u2 * ua) * ub + (b[2] - c2 * cb - u2 * ub) * ua + u2 * aQb)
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


# orientation (rows of the frame's rotation) ---------------------------------------------------
class OrientationKeys(SurfaceKeys):
    """``surface = "orientation"``: a frame ``axis`` (frame axes) held along a world
    ``direction`` (2 rows), or with ``full = true`` the frame's whole rotation ``rpy`` = [roll,
    pitch, yaw] [rad] (world, URDF convention R = Rz(yaw) Ry(pitch) Rx(roll); 3 rows)."""

    direction: Vec3 | None = None
    axis: Vec3 | None = None
    full: bool = False
    rpy: Vec3 | None = None

    @field_validator("direction", "axis")
    @classmethod
    def _d(cls, v: list[float] | None, info: Any) -> list[float] | None:
        return v if v is None else _nonzero(v, str(info.field_name))

    @model_validator(mode="after")
    def _one_form(self) -> OrientationKeys:
        if self.full:
            if self.direction is not None or self.axis is not None:
                raise ValueError(
                    "full = true holds the whole rotation, given by rpy; drop direction and axis"
                )
            if self.rpy is None:
                raise ValueError(
                    "full = true needs rpy = [roll, pitch, yaw] [rad], the frame's rotation to "
                    "hold (world axes, URDF convention)"
                )
        else:
            if self.rpy is not None:
                raise ValueError("rpy is the rotation held with full = true; add full = true")
            if self.direction is None or self.axis is None:
                raise ValueError(
                    "an orientation needs axis (a frame axis) and direction (the world direction "
                    "to hold it along), or full = true with rpy"
                )
        return self


def rotation_from_rpy(rpy: Sequence[float]) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (3, 3) of rpy = [roll, pitch, yaw] [rad] (URDF)."""
    r, p, y = (float(x) for x in rpy)
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y),
                              math.sin(y))  # fmt: skip
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def axis_complement(axis: np.ndarray) -> np.ndarray:
    """(c1, c2) (2, 3) = (b2, −b1) for a unit frame axis a, with (a, b1, b2) right-handed and
    orthonormal (b1, b2 from :func:`orthonormal_complement`): the rows u·(R c_i) of an axis
    held along u then have the gradients R b1, R b2 at alignment (conventions §2)."""
    b1, b2 = orthonormal_complement(np.asarray(axis, dtype=float))
    return np.vstack([b2, -b1])


def _orientation_params(k: OrientationKeys) -> np.ndarray:
    if k.full:
        assert k.rpy is not None
        return np.concatenate([[1.0], rotation_from_rpy(k.rpy).reshape(-1)])
    d = np.asarray(k.direction, float)
    a = np.asarray(k.axis, float)
    C = axis_complement(a / np.linalg.norm(a))
    return np.concatenate([[0.0], d / np.linalg.norm(d), C.reshape(-1)])


@njit(cache=True, inline="always", error_model="numpy")
def _alignment(d0, d1, d2, s0, s1, s2, w0, w1, w2):
    """(d·s, s × d, (ω × s) × d): a fixed world direction d against a frame vector s moving
    with ω. Its gradient with respect to a world rotation θ of the frame is s × d, and
    d/dt (s × d) = (ω × s) × d."""
    x0, x1, x2 = cross3(s0, s1, s2, d0, d1, d2)
    o0, o1, o2 = cross3(w0, w1, w2, s0, s1, s2)
    y0, y1, y2 = cross3(o0, o1, o2, d0, d1, d2)
    return d0 * s0 + d1 * s1 + d2 * s2, x0, x1, x2, y0, y1, y2


@njit(cache=True, error_model="numpy")
def orientation_rows(prm, p, R, pdot, omega, h, N, W, H, Hw):
    """Rows of the frame's rotation R (dimensionless); prm = (0, d, c1, c2) or (1, R_d).

    Axis form: h_i = d·(R c_i), i = 1, 2 (c1 = b2, c2 = −b1 in the frame's axes; zero exactly
    when R a = ±d). Full form: h = vee of the skew part of E = R_dᵀ R, h_i = ½ (d_k·r_j −
    d_j·r_k) with (i, j, k) cyclic, r_j and d_j the columns of R and R_d (|h| = sin of the
    rotation angle of E). N = H = 0; W and Hw from :func:`_alignment`.
    """
    for r in range(3):
        for i in range(3):
            N[r, i] = 0.0
            H[r, i] = 0.0
    w0, w1, w2 = omega[0], omega[1], omega[2]
    if prm[0] == 0.0:
        for r in range(2):
            b = 4 + 3 * r
            s0 = R[0, 0] * prm[b] + R[0, 1] * prm[b + 1] + R[0, 2] * prm[b + 2]
            s1 = R[1, 0] * prm[b] + R[1, 1] * prm[b + 1] + R[1, 2] * prm[b + 2]
            s2 = R[2, 0] * prm[b] + R[2, 1] * prm[b + 1] + R[2, 2] * prm[b + 2]
            v, x0, x1, x2, y0, y1, y2 = _alignment(prm[1], prm[2], prm[3], s0, s1, s2, w0, w1, w2)
            h[r] = v
            W[r, 0], W[r, 1], W[r, 2] = x0, x1, x2
            Hw[r, 0], Hw[r, 1], Hw[r, 2] = y0, y1, y2
        return True
    for r in range(3):
        j = (r + 1) % 3
        k = (r + 2) % 3
        # d_k · r_j − d_j · r_k (R_d row-major in prm[1:10]: R_d[i, c] = prm[1 + 3 i + c])
        v, x0, x1, x2, y0, y1, y2 = _alignment(
            prm[1 + k], prm[4 + k], prm[7 + k], R[0, j], R[1, j], R[2, j], w0, w1, w2
        )
        u, e0, e1, e2, f0, f1, f2 = _alignment(
            prm[1 + j], prm[4 + j], prm[7 + j], R[0, k], R[1, k], R[2, k], w0, w1, w2
        )
        h[r] = 0.5 * (v - u)
        W[r, 0], W[r, 1], W[r, 2] = 0.5 * (x0 - e0), 0.5 * (x1 - e1), 0.5 * (x2 - e2)
        Hw[r, 0], Hw[r, 1], Hw[r, 2] = 0.5 * (y0 - f0), 0.5 * (y1 - f1), 0.5 * (y2 - f2)
    return True


def _orientation_rows_count(k: OrientationKeys) -> int:
    return 3 if k.full else 2


def _orientation_start(s: Surface, p: np.ndarray, R: np.ndarray) -> str | None:
    """Refuse a start more than 90° from the held orientation (the rows' gradient vanishes
    there and their other zero, the opposite orientation, lies beyond)."""
    if s.full:
        Rd = rotation_from_rpy(s.rpy)
        c = (float(np.trace(Rd.T @ R)) - 1.0) / 2.0
        if c > 0.0:
            return None
        angle = math.degrees(math.acos(max(-1.0, min(1.0, c))))
        return (
            f"at the start the frame is rotated by {angle:.0f} degrees from the orientation "
            "rpy held (full = true holds it within 90 degrees); start nearer to it ([initial])"
        )
    a = R @ s.axis
    c = float(a @ s.direction)
    if c > 0.0:
        return None
    angle = math.degrees(math.acos(max(-1.0, min(1.0, c))))
    return (
        f"at the start the frame axis {np.round(s.axis, 3).tolist()} is {angle:.0f} degrees from "
        f"the direction {np.round(s.direction, 3).tolist()} (held only within 90 degrees); "
        "start with the axis nearer to it ([initial])"
    )


def _draw_orientation(s: Surface, anchor: np.ndarray, extent: float) -> list[SurfaceDrawing]:
    """The held direction (or the held frame's three axes) as lines from the anchor."""
    length = extent / 4
    if s.full:
        Rd = rotation_from_rpy(s.rpy)
        out = []
        for j, color in enumerate((0xD62728, 0x2CA02C, 0x1F77B4)):
            pts = anchor + np.outer(np.linspace(0.0, length, 2), Rd[:, j])
            out.append(SurfaceDrawing(polyline(pts, color, 3.0), None, np.eye(4), anchor[None]))
        return out
    pts = anchor + np.outer(np.linspace(0.0, length, 2), s.direction)
    return [SurfaceDrawing(polyline(pts, SURFACE_COLOR, 4.0), None, np.eye(4), anchor[None])]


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
    third=sphere_third,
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
    third=cylinder_third,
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
register_surface(
    "orientation",
    rows=3,
    evaluate=orientation_rows,
    keys=OrientationKeys,
    params=_orientation_params,
    draw=_draw_orientation,
    check=False,
    rotation=True,
    row_count=_orientation_rows_count,
    check_start=_orientation_start,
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


def Orientation(
    axis: Sequence[float] | None = None,
    direction: Sequence[float] | None = None,
    *,
    rpy: Sequence[float] | None = None,
) -> Surface:
    """The frame's rotation held: its ``axis`` (frame axes) along the world ``direction``
    (2 rows), or, with ``rpy`` = [roll, pitch, yaw] [rad], the whole rotation (3 rows)."""
    if rpy is not None:
        return make_surface("orientation", full=True, rpy=rpy)
    return make_surface("orientation", axis=axis, direction=direction)


def line_normals(surface: Surface) -> np.ndarray:
    """The two row directions (2, 3) of a ``line`` surface."""
    return np.asarray(surface.prm[3:9]).reshape(2, 3).copy()


def surface_keys_table(kinds: Mapping[str, SurfaceKind] | None = None) -> dict[str, list[str]]:
    """Spec keys per registered kind (for docs and ``inspect``)."""
    src = kinds if kinds is not None else {k.name: k for k in registered_kinds()}
    return {name: list(k.keys.model_fields) for name, k in src.items()}
