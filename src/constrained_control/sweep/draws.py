"""What a sweep's run draws, and from which seed.

**Seeds.** Run ``i`` of a sweep with seed ``S`` uses the seed :func:`run_seed` ``(S, i)``: the
first 63 bits of ``numpy.random.SeedSequence(S, spawn_key=(i,))`` (the ``i``-th child of
``SeedSequence(S)``, as ``SeedSequence(S).spawn`` makes them), so a run's seed depends on
``(S, i)`` only — not on how many runs there are, which worker runs it, or in which order.
That seed is the run's ``seed=`` of :func:`~constrained_control.experiment.build_experiment`
(the truth plant's box draws, the measurement noise and the ranges below), so
``constrained-control simulate SPEC --seed <seed>`` reproduces the run.

**Ranges.** A spec may give ranges ``[low, high]`` where a value is drawn per run:
``[plant] two_link`` ``a``, ``b``, ``c``; a ``[[plant.link]]``'s ``mass``; the
``[plant.payload]``'s ``mass``; ``[disturbance] phase`` and ``scale`` (a factor on ``value``
and ``amplitude``); ``[noise] q``, ``v``, ``lam``. :func:`resolve_ranges` draws them, uniformly
and in that order, from ``numpy.random.default_rng([seed, RANGE_STREAM])`` (a stream
independent of the ``default_rng(seed)`` the plant's box draws use) and returns the spec with
numbers in their place. The two-link's (a, b, c) are drawn uniformly over the *physical* part
of their box, a b >= c² (with link 1 massless: m2 = a, lc2 = c/a, I2 = b − c²/a >= 0), by
rejection: whole triples are drawn until one is physical; :func:`two_link_acceptance` is the
expected accepted fraction (exact up to quadrature).

**Box.** :func:`plant_box` names the random parts of ``[plant]``; a sweep needs at least one
(otherwise every run simulates the same plant).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..errors import SpecError
from ..spec import ScenarioSpec

__all__ = [
    "RANGE_STREAM",
    "Draw",
    "drawn_parameters",
    "has_ranges",
    "plant_box",
    "resolve_ranges",
    "run_seed",
    "two_link_acceptance",
]

#: Second word of the range generator's seed, ``default_rng([seed, RANGE_STREAM])``.
RANGE_STREAM = 0x72616E67  # "rang"
#: Most (a, b, c) triples drawn for one physical one before the box is given up on.
MAX_ATTEMPTS = 100_000


def run_seed(seed: int, run: int) -> int:
    """The seed of run ``run`` of a sweep seeded ``seed`` (both >= 0): a 63-bit integer."""
    if seed < 0 or run < 0:
        raise ValueError(f"seed {seed} and run {run} must be >= 0")
    state = np.random.SeedSequence(seed, spawn_key=(run,)).generate_state(1, np.uint64)
    return int(state[0]) >> 1


def _is_range(x: Any) -> bool:
    return isinstance(x, list)


def has_ranges(spec: ScenarioSpec) -> bool:
    """Whether the spec draws anything per run from a range."""
    ps, ds, ns = spec.plant, spec.disturbance, spec.noise
    return (
        (
            ps.two_link is not None
            and any(_is_range(x) for x in (ps.two_link.a, ps.two_link.b, ps.two_link.c))
        )
        or any(_is_range(link.mass) for link in ps.link)
        or (ps.payload is not None and _is_range(ps.payload.mass))
        or _is_range(ds.phase)
        or ds.scale is not None
        or any(_is_range(x) for x in (ns.q, ns.v, ns.lam))
    )


def plant_box(spec: ScenarioSpec) -> list[str]:
    """The random parts of ``[plant]`` (empty: every seed gives the same plant)."""
    ps = spec.plant
    out = []
    if list(ps.mass_scale) != [1.0, 1.0]:
        out.append("mass_scale")
    if list(ps.inertia_scale) != [1.0, 1.0]:
        out.append("inertia_scale")
    if ps.com_offset != 0.0:
        out.append("com_offset")
    if ps.two_link is not None:
        for name in ("a", "b", "c"):
            if _is_range(getattr(ps.two_link, name)):
                out.append(f"two_link.{name}")
    for link in ps.link:
        if _is_range(link.mass):
            out.append(f"link {link.name} mass")
    if ps.payload is not None and _is_range(ps.payload.mass):
        out.append("payload mass")
    return out


class Draw(NamedTuple):
    """A spec with its ranges drawn.

    Attributes:
        spec: The spec with a number in place of every range.
        params: The drawn values by name (``a``, ``b``, ``c``, ``<link>_mass``,
            ``payload_mass``, ``disturbance_phase``, ``disturbance_scale``, ``noise_q`` ...).
        rejections: Unphysical (a, b, c) triples drawn and rejected before the accepted one.
    """

    spec: ScenarioSpec
    params: dict[str, float]
    rejections: int


def _uniform(rng: np.random.Generator, x: float | list[float]) -> float:
    return float(rng.uniform(x[0], x[1])) if isinstance(x, list) else float(x)


def resolve_ranges(spec: ScenarioSpec, seed: int, where: str = "<dict>") -> Draw:
    """Draw every range of ``spec`` from ``seed`` (see the module's docstring).

    A spec without ranges is returned as it is (``params`` empty).

    Raises:
        SpecError: ``rho = "bounds"`` with a range of the plant's parameters or of the
            disturbance's scale (the bound would be that of one draw, not of the box); a
            two-link box whose physical part is too small to draw from; a negative seed.
    """
    if not has_ranges(spec):
        return Draw(spec, {}, 0)
    if seed < 0:
        raise SpecError(where, "", f"the seed {seed} must be >= 0 to draw the spec's ranges")
    ps, ds, ns = spec.plant, spec.disturbance, spec.noise
    box = [p for p in plant_box(spec) if p not in ("mass_scale", "inertia_scale", "com_offset")]
    if ds.scale is not None:
        box.append("disturbance scale")
    robust = spec.controller.robust
    if box and robust.rho == "bounds":
        default = "" if "rho" in robust.model_fields_set else " (the default)"
        raise SpecError(
            where,
            "[controller.robust]",
            f"rho = 'bounds'{default} is computed for one plant and disturbance, not over the "
            f"ranges of {', '.join(box)}; give rho as a number [N m] that bounds the whole box",
        )
    rng = np.random.default_rng([seed, RANGE_STREAM])
    params: dict[str, float] = {}
    rejections = 0
    plant_update: dict[str, Any] = {}
    tl = ps.two_link
    if tl is not None and any(_is_range(x) for x in (tl.a, tl.b, tl.c)):
        for attempt in range(MAX_ATTEMPTS):
            a, b, c = (_uniform(rng, x) for x in (tl.a, tl.b, tl.c))
            if a * b >= c * c:
                rejections = attempt
                break
        else:
            raise SpecError(
                where,
                "[plant] two_link",
                f"no physical (a b >= c^2) point in {MAX_ATTEMPTS} draws of the box (expected "
                f"fraction {two_link_acceptance(tl.a, tl.b, tl.c):.2g}); shrink it to its "
                "physical part",
            )
        params.update(a=a, b=b, c=c)
        plant_update["two_link"] = tl.model_copy(update={"a": a, "b": b, "c": c})
    if any(_is_range(link.mass) for link in ps.link):
        links = []
        for link in ps.link:
            if _is_range(link.mass):
                mass = _uniform(rng, link.mass)  # type: ignore[arg-type]
                params[f"{link.name}_mass"] = mass
                link = link.model_copy(update={"mass": mass})
            links.append(link)
        plant_update["link"] = links
    if ps.payload is not None and _is_range(ps.payload.mass):
        mass = _uniform(rng, ps.payload.mass)
        params["payload_mass"] = mass
        plant_update["payload"] = ps.payload.model_copy(update={"mass": mass})
    dist_update: dict[str, Any] = {}
    if _is_range(ds.phase):
        params["disturbance_phase"] = dist_update["phase"] = _uniform(rng, ds.phase)
    if ds.scale is not None:
        k = _uniform(rng, ds.scale)
        params["disturbance_scale"] = k
        dist_update.update(value=_scaled(ds.value, k), amplitude=_scaled(ds.amplitude, k))
        dist_update["scale"] = None
    noise_update: dict[str, Any] = {}
    for name in ("q", "v", "lam"):
        x = getattr(ns, name)
        if _is_range(x):
            params[f"noise_{name}"] = noise_update[name] = _uniform(rng, x)
    update: dict[str, Any] = {}
    if plant_update:
        update["plant"] = ps.model_copy(update=plant_update)
    if dist_update:
        update["disturbance"] = ds.model_copy(update=dist_update)
    if noise_update:
        update["noise"] = ns.model_copy(update=noise_update)
    return Draw(spec.model_copy(update=update), params, rejections)


def _scaled(x: float | list[float], k: float) -> float | list[float]:
    return [k * v for v in x] if isinstance(x, list) else k * x


def drawn_parameters(
    spec: ScenarioSpec, urdf_path: Path | None, seed: int, where: str = "<dict>"
) -> tuple[dict[str, float], int]:
    """Every value run ``seed`` draws: the ranges (:func:`resolve_ranges`) and, for a
    ``[plant]`` box of ``mass_scale``/``inertia_scale``/``com_offset``, each link's drawn mass
    [kg], inertia factor and centre-of-mass offset [m] (``<link>_mass``,
    ``<link>_inertia_scale``, ``<link>_com_offset_x`` ...; a link's drawn ``mass`` range, applied
    after the box, is its mass).

    Returns:
        (the values by name, the two-link rejections).
    """
    from ..simulation.perturb import Uncertainty, random_link_draws

    draw = resolve_ranges(spec, seed, where)
    ps = spec.plant
    params: dict[str, float] = {}
    box = Uncertainty(
        mass_scale=tuple(ps.mass_scale),  # type: ignore[arg-type]
        inertia_scale=tuple(ps.inertia_scale),  # type: ignore[arg-type]
        com_offset=ps.com_offset,
    )
    if not box.degenerate and urdf_path is not None:
        for d in random_link_draws(urdf_path, box, seed):
            params[f"{d.link}_mass"] = d.mass
            params[f"{d.link}_inertia_scale"] = d.inertia_scale
            for axis, x in zip("xyz", d.com_offset, strict=True):
                params[f"{d.link}_com_offset_{axis}"] = x
    params.update(draw.params)
    return params, draw.rejections


# ---------------------------------------------------------------------- the two-link box
def _bounds(x: float | list[float]) -> tuple[float, float]:
    return (float(x[0]), float(x[1])) if isinstance(x, list) else (float(x), float(x))


def _p_b_at_least(s: float, b0: float, b1: float) -> float:
    """P(b >= s) for b ~ U(b0, b1) (a point mass when b0 == b1)."""
    if b1 == b0:
        return 1.0 if b0 >= s else 0.0
    return min(max((b1 - s) / (b1 - b0), 0.0), 1.0)


def _p_ab_at_least(t: float, a: tuple[float, float], b: tuple[float, float]) -> float:
    """P(a b >= t), a ~ U(a), b ~ U(b) independent, 0 < a0, 0 < b0, t >= 0."""
    (a0, a1), (b0, b1) = a, b
    if a1 == a0:
        return _p_b_at_least(t / a0, b0, b1)
    if b1 == b0:
        return _p_b_at_least(t / b0, a0, a1)
    # 1 - (1 / |box|) ∫ clip(t/a - b0, 0, b1 - b0) da: the width is full for a <= t/b1,
    # t/a - b0 for t/b1 <= a <= t/b0, zero beyond.
    w = b1 - b0
    full = max(0.0, min(a1, t / b1) - a0) * w
    lo, hi = max(a0, t / b1), min(a1, t / b0)
    part = 0.0
    if hi > lo:
        part = t * math.log(hi / lo) - b0 * (hi - lo)
    return 1.0 - (full + part) / ((a1 - a0) * w)


def two_link_acceptance(
    a: float | list[float], b: float | list[float], c: float | list[float]
) -> float:
    """The fraction of the uniform (a, b, c) box with a b >= c² (each a number or [lo, hi]).

    P(a b >= c²) = E_c[P(a b >= c²)]: the inner probability is integrated in closed form over
    a (above), the outer one over c by adaptive quadrature (scipy's ``quad``, to 1e-10).
    """
    ab, bb, (c0, c1) = _bounds(a), _bounds(b), _bounds(c)
    if c1 == c0:
        return _p_ab_at_least(c0 * c0, ab, bb)
    from scipy.integrate import quad

    # kinks where t = c² crosses a0 b0, a0 b1, a1 b0, a1 b1
    kinks = sorted(math.sqrt(x * y) for x in ab for y in bb if c0 < math.sqrt(x * y) < c1)
    value, _ = quad(
        lambda cc: _p_ab_at_least(cc * cc, ab, bb),
        c0,
        c1,
        points=kinks or None,
        epsabs=1e-12,
        epsrel=1e-10,
        limit=200,
    )
    return float(value / (c1 - c0))


# ---------------------------------------------------------------------- column names
_UNSAFE = re.compile(r"[^A-Za-z0-9_]")


def column_name(name: str, prefix: str = "") -> str:
    """``prefix + name`` with every character other than letters, digits and ``_`` made
    ``_`` and cut to 200 characters (link and joint names come from an untrusted URDF)."""
    return (prefix + _UNSAFE.sub("_", name))[:200]
