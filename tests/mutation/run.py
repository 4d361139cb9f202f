"""The mutation check: plant deliberate mistakes and require the physics tests to catch them.

A test-suite that only compares an implementation with its twin stays green when both are
wrong the same way. This check plants one mistake at a time and runs the physics tests (finite
differences, the full-space KKT solve, the closed-form cases, re-integration of logged states)
against it; every mutant must make them fail.

Mutants:

- for every registered surface kind (the built-in ones and the example's ellipsoid): the sign
  of each row flipped (distance, gradient and curvature together), and the curvature term
  dropped (H = 0, so γ = J̇ v loses the surface's second derivative). For a linear kind H is
  identically zero and the second mutant is *equivalent* (no program can tell them apart);
  the check confirms H = 0 on random samples and lists it as such;
- for every kind that registers a third derivative ∇³h[a, b] (sphere, cylinder, the example's
  ellipsoid): that derivative made zero (a tool axis's γ and J̇ lose it);
- in a copy of the sources: a 0.1 % perturbation of each of T2, Ṫ2, C2*, τ22 (the paper's
  eqs. 7, 10 and 62), the inertia-weighted layer (its term off by 0.1 %, applied along r, its
  norm squared, its normalised basis and its fixed-ρ conversion), the commanded force
  feed-forward (its M1* ẍ2c off by 0.1 %, ẍ2c without τ22), and a few more (M2*, G2*, the
  force loop's sign, the Cholesky factor of the KKT solve, Baumgarte's sign, the drives'
  saturation and its order with the disturbance, the one-sided contact's sign rule, its
  tolerance and where it is checked), the sampled-stability limit of ``epsilon = "auto"`` and
  the chattering detector's amplitude; the rows of a tool axis (the sign of their rotation
  gradient, their third-derivative term, their rate term n × (ω × s)), the orientation rows'
  rate ((ω × s) × d) and the central differences standing in for a missing third derivative
  (their step).

The tests run with ``NUMBA_DISABLE_JIT=1`` (the compiled functions run as Python: the same
source, no compilation per mutant), first unmutated (they must pass), then once per mutant
with ``-x``. Exit status 0 when every non-equivalent mutant was caught, 1 otherwise.

Usage::

    python tests/mutation/run.py [--jobs N] [--only SUBSTRING] [--list]
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "src"

#: The physics tests, cheapest and most discriminating first (``-x`` stops at the first
#: failure, so a caught mutant costs seconds).
TESTS = [
    "tests/test_surfaces.py",
    "tests/test_constraint.py",
    "tests/test_reduced.py",
    "tests/test_robust.py",
    "tests/test_bounds.py",
    "tests/test_controller.py",
    "tests/test_plant.py",
    "tests/test_two_link.py",
    # the formulas read off the robot and the torque log (no compiled code, seconds each)
    "tests/test_sampling.py::test_limit_is_the_edge_of_the_sampled_map",
    "tests/test_sampling.py::test_light_coordinates_follow_the_inertia",
    "tests/test_metrics.py::test_detector_finds_a_known_onset_exactly",
    "tests/test_metrics.py::test_detector_follows_a_growing_oscillation",
]


@dataclass(frozen=True)
class Mutant:
    """One deliberate mistake.

    Attributes:
        name: Short identifier (``sphere:flip:0``, ``T2`` ...).
        what: What the mistake is, in words.
        kind: ``CC_MUTANT`` value for registry mutants ("" for source mutants).
        path: Source file (relative to src/) for a source mutant.
        old: Text replaced (must occur exactly once in ``path``).
        new: Replacement.
        equivalent: Why the mutant cannot change any behaviour ("" when it can).
    """

    name: str
    what: str
    kind: str = ""
    path: str = ""
    old: str = ""
    new: str = ""
    equivalent: str = ""


SOURCE_MUTANTS = [
    Mutant(
        "T2",
        "T2 = [∂Ω/∂q2; I] with ∂Ω/∂q2 off by 0.1 % (eq. 7)",
        path="constrained_control/reduced.py",
        old="    T2[f_idx[i], j] = -acc",  # (the spaces: not dT2's line)
        new="    T2[f_idx[i], j] = -1.001 * acc",
    ),
    Mutant(
        "T2dot",
        "Ṫ2 = [−J1⁻¹ J̇ T2; 0] off by 0.1 %",
        path="constrained_control/reduced.py",
        old="dT2[f_idx[i], j] = -acc",
        new="dT2[f_idx[i], j] = -1.001 * acc",
    ),
    Mutant(
        "C2*",
        "C2* = T2ᵀ (M Ṫ2 + C T2) off by 0.1 % (eq. 10)",
        path="constrained_control/reduced.py",
        old="rw.C2[i, j] = b",
        new="rw.C2[i, j] = 1.001 * b",
    ),
    Mutant(
        "tau22",
        "the robust term τ22* off by 0.1 % (eq. 62)",
        path="constrained_control/control/robust.py",
        old="out[i] = gain * r[i]",
        new="out[i] = 1.001 * gain * r[i]",
    ),
    Mutant(
        "tau22-inertia",
        "the inertia-weighted robust term off by 0.1 %",
        path="constrained_control/control/robust.py",
        old="out[i] = gain * Mr[i]",
        new="out[i] = 1.001 * gain * Mr[i]",
    ),
    Mutant(
        "tau22-inertia-unweighted",
        "the inertia-weighted robust term applied along r instead of M2* r",
        path="constrained_control/control/robust.py",
        old="out[i] = gain * Mr[i]",
        new="out[i] = gain * r[i]",
    ),
    Mutant(
        "inertia-norm",
        "‖r‖_M of the inertia-weighted layer computed as ‖r‖_M² (the square root dropped)",
        path="constrained_control/control/robust.py",
        old="gain = layer_gain(math.sqrt(rr) if rr > 0.0 else 0.0, rho, width)",
        new="gain = layer_gain(rr, rho, width)",
    ),
    Mutant(
        "inertia-basis",
        "the inertia-normalised basis T2 L⁻ᵀ with one sub-diagonal term of L dropped",
        path="constrained_control/control/bounds.py",
        old="                t -= L[i, k] * T2h[r, k]",
        new="                t -= 0.0 * L[i, k] * T2h[r, k]",
    ),
    Mutant(
        "inertia-rho",
        "the fixed ρ's conversion ρ √tr(M2*⁻¹) without the square root",
        path="constrained_control/control/bounds.py",
        old="    return rho * math.sqrt(total)",
        new="    return rho * total",
    ),
    Mutant(
        "feedforward-commanded",
        "the commanded force feed-forward's M1* ẍ2c off by 0.1 %",
        path="constrained_control/control/controller.py",
        old="acc += rw.M1[i, j] * ctl.acc[j] + rw.C1[i, j]",
        new="acc += 1.001 * rw.M1[i, j] * ctl.acc[j] + rw.C1[i, j]",
    ),
    Mutant(
        "feedforward-commanded-robust",
        "the commanded acceleration ẍ2c without the robust term τ22",
        path="constrained_control/control/controller.py",
        old="acc = ctl.u2[i] + tau2[i] / alpha - rw.G2[i]",
        new="acc = ctl.u2[i] - rw.G2[i]",
    ),
    Mutant(
        "M2*",
        "M2* = T2ᵀ M T2 off by 0.1 % (eq. 10)",
        path="constrained_control/reduced.py",
        old="rw.M2[i, j] = a",
        new="rw.M2[i, j] = 1.001 * a",
    ),
    Mutant(
        "G2*",
        "G2* = T2ᵀ G off by 0.1 % (eq. 10)",
        path="constrained_control/reduced.py",
        old="rw.G2[i] = g",
        new="rw.G2[i] = 1.001 * g",
    ),
    Mutant(
        "force-loop",
        "the force loop integrates λ − λd instead of λd − λ (eq. 20)",
        path="constrained_control/control/force.py",
        old="integral[i] + (lam_d[i] - lam[i]) * dt",
        new="integral[i] + (lam[i] - lam_d[i]) * dt",
    ),
    Mutant(
        "saturation",
        "the drives apply the commanded τ past the URDF's effort limits (no saturation)",
        path="constrained_control/simulation/plant.py",
        old="pw.total[i] += min(max(tau[i], -lim), lim)",
        new="pw.total[i] += tau[i]",
    ),
    Mutant(
        "saturation-order",
        "saturation applied after the disturbance: sat(τ + p) instead of sat(τ) + p",
        path="constrained_control/simulation/plant.py",
        old="pw.total[i] += min(max(tau[i], -lim), lim)",
        new="pw.total[i] = min(max(pw.total[i] + tau[i], -lim), lim)",
    ),
    Mutant(
        "contact-sign",
        "the one-sided contact's sign rule flipped (a push counts as lost, a pull does not)",
        path="constrained_control/simulation/plant.py",
        old="if s != 0.0 and s * pw.lam[i] < -tol:",
        new="if s != 0.0 and s * pw.lam[i] > tol:",
    ),
    Mutant(
        "contact-tolerance",
        "no tolerance: round-off at λ ≈ 0 counts as a lost contact",
        path="constrained_control/simulation/plant.py",
        old="if s != 0.0 and s * pw.lam[i] < -tol:",
        new="if s != 0.0 and s * pw.lam[i] < 0.0:",
    ),
    Mutant(
        "contact-stage",
        "the contact not checked at the start of an RK4 step (under the new command)",
        path="constrained_control/fused.py",
        old="    if mode <= 1:\n        check_contact(t, a.pc, pw)",
        new="    if mode == 0:\n        check_contact(t, a.pc, pw)",
    ),
    Mutant(
        "axis-sign",
        "the tool axis rows' rotation gradient W = s × n instead of n × s",
        path="constrained_control/constraint.py",
        old="x0, x1, x2 = _cross(n0, n1, n2, s0, s1, s2)",
        new="x0, x1, x2 = _cross(s0, s1, s2, n0, n1, n2)",
    ),
    Mutant(
        "axis-third",
        "the tool axis rows' H without the third derivative ∇³h[ṗ, s]",
        path="constrained_control/constraint.py",
        old="cw.H[row, i] = -(cw.third[r, i] + hs[i, 0]",
        new="cw.H[row, i] = -(0.0 * cw.third[r, i] + hs[i, 0]",
    ),
    Mutant(
        "axis-rate",
        "the tool axis rows' Hw without n × (ω × s)",
        path="constrained_control/constraint.py",
        old="y0 + z0, y1 + z1, y2 + z2",
        new="y0, y1, y2",
    ),
    Mutant(
        "orientation-rate",
        "the orientation rows' Hw = d × (ω × s) instead of (ω × s) × d",
        path="constrained_control/surfaces.py",
        old="y0, y1, y2 = cross3(o0, o1, o2, d0, d1, d2)",
        new="y0, y1, y2 = cross3(d0, d1, d2, o0, o1, o2)",
    ),
    Mutant(
        "third-differences",
        "the central differences standing in for ∇³h divided by δ instead of 2δ",
        path="constrained_control/surfaces.py",
        old="c = scale / (2.0 * THIRD_STEP)",
        new="c = scale / THIRD_STEP",
    ),
    Mutant(
        "cholesky",
        "the small Cholesky factor (truth plant's KKT solve, reduced forward) off by 0.05 %",
        path="constrained_control/linalg.py",
        old="L[j, j] = math.sqrt(s)",
        new="L[j, j] = math.sqrt(1.001 * s)",
    ),
    Mutant(
        "baumgarte",
        "Baumgarte's position term with the wrong sign (γ_B = γ + 2ω J v − ω² Φ)",
        path="constrained_control/simulation/plant.py",
        old="pw.drift[i] = cw.gamma[i] + k1 * jv + k2 * cw.phi[i]",
        new="pw.drift[i] = cw.gamma[i] + k1 * jv - k2 * cw.phi[i]",
    ),
    Mutant(
        "sampled-limit",
        "the sampled-stability limit without the optimal term's share, ρ²Δt/(2λmin) for "
        'ρ²Δt/(λmin(2 − Δt β)) (epsilon = "auto" a few % too thin)',
        path="constrained_control/control/sampling.py",
        old="return rho * rho * dt / (lambda_min * room)",
        new="return rho * rho * dt / (lambda_min * 2.0)",
    ),
    Mutant(
        "chatter-amplitude",
        "the chattering detector's alternating amplitude |Δ²τ|/2 for |Δ²τ|/4 (twice A)",
        path="constrained_control/outputs/metrics.py",
        old="amplitude = np.abs(d[1:] - d[:-1]) / 4.0",
        new="amplitude = np.abs(d[1:] - d[:-1]) / 2.0",
    ),
]


def _linear_curvature_is_zero(kind_name: str) -> bool:
    """H = 0 at 200 random (p, ṗ) for a surface of ``kind_name`` (from the suite's factory)."""
    import numpy as np

    sys.path.insert(0, str(ROOT / "tests"))
    import conftest  # the suite's surfaces (registers the example's kinds too)

    rng = np.random.default_rng(7)
    for _ in range(20):
        surface = conftest.make_surface(kind_name, rng.normal(size=3), rng)
        for _ in range(10):
            rows = surface.evaluate(rng.normal(size=3), rng.normal(size=3))
            if np.any(rows.Hpdot != 0.0):
                return False
    return True


def registry_mutants() -> list[Mutant]:
    """Two kinds of mutants for every kind the suite registers (see the module docstring)."""
    os.environ["NUMBA_DISABLE_JIT"] = "1"  # listing the kinds needs no compilation
    sys.path.insert(0, str(ROOT / "tests"))
    from constrained_control import registered_kinds

    import conftest  # noqa: F401  (registers the example's ellipsoid, as the suite does)

    out = []
    for kind in registered_kinds():
        for r in range(kind.rows):
            out.append(
                Mutant(
                    f"{kind.name}:flip:{r}",
                    f"{kind.name}: the sign of row {r} flipped",
                    kind=f"kind:{kind.name}:flip:{r}",
                )
            )
        equivalent = ""
        if kind.linear:
            if not _linear_curvature_is_zero(kind.name):
                raise SystemExit(f"{kind.name} is registered linear=True but H is not zero")
            equivalent = "linear kind: H is identically zero (checked on 200 samples)"
        out.append(
            Mutant(
                f"{kind.name}:curvature",
                f"{kind.name}: curvature term H dropped (γ loses the surface's curvature)"
                if not kind.rotation
                else f"{kind.name}: rate Hw of the rotation gradient dropped",
                kind=f"kind:{kind.name}:curvature",
                equivalent=equivalent,
            )
        )
        if kind.third is not None:
            out.append(
                Mutant(
                    f"{kind.name}:third",
                    f"{kind.name}: third derivative ∇³h[a, b] zero (a tool axis's γ loses it)",
                    kind=f"kind:{kind.name}:third",
                )
            )
    return out


@dataclass(frozen=True)
class Outcome:
    mutant: Mutant
    status: str  # "caught", "SURVIVED", "equivalent", "ERROR", "passes" (baseline)
    detail: str
    seconds: float


def _environment(cache: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        NUMBA_DISABLE_JIT="1",
        CONSTRAINED_CONTROL_CACHE=str(cache),
        PYTHONDONTWRITEBYTECODE="1",
        MPLBACKEND="Agg",
    )
    env.pop("CC_MUTANT", None)
    env.pop("CC_MUTANT_SOURCE", None)
    return env


def _pytest(env: dict[str, str], first_failure: bool) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider"]
    cmd += ["-p", "tests.mutation.plugin", "--no-header", "-rf"]
    if first_failure:
        cmd.append("-x")
    return subprocess.run(
        cmd + TESTS, cwd=ROOT, env=env, capture_output=True, text=True, check=False
    )


def _first_failure(out: str) -> str:
    m = re.search(r"^FAILED (\S+)", out, re.MULTILINE)
    return m.group(1) if m else ""


def run_mutant(mutant: Mutant, cache: Path) -> Outcome:
    """Run the tests against one mutant (a baseline when ``mutant.name`` is "none")."""
    t0 = time.perf_counter()
    if mutant.equivalent:
        return Outcome(mutant, "equivalent", mutant.equivalent, 0.0)
    env = _environment(cache)
    tmp = None
    try:
        if mutant.kind:
            env["CC_MUTANT"] = mutant.kind
            env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(SRC)])
        elif mutant.path:
            tmp = Path(tempfile.mkdtemp(prefix="cc-mutant-"))
            shutil.copytree(SRC / "constrained_control", tmp / "constrained_control")
            target = tmp / mutant.path
            text = target.read_text(encoding="utf-8")
            if text.count(mutant.old) != 1:
                return Outcome(
                    mutant,
                    "ERROR",
                    f"{mutant.old!r} occurs {text.count(mutant.old)} times "
                    f"in {mutant.path} (update the mutant)",
                    0.0,
                )
            target.write_text(text.replace(mutant.old, mutant.new), encoding="utf-8")
            env["CC_MUTANT_SOURCE"] = str(tmp)
            env["PYTHONPATH"] = os.pathsep.join([str(tmp), str(ROOT)])
        else:
            env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(SRC)])
        baseline = not (mutant.kind or mutant.path)
        res = _pytest(env, first_failure=not baseline)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    dt = time.perf_counter() - t0
    tail = (res.stdout + res.stderr).strip().splitlines()[-1:] or [""]
    if baseline:
        status = "passes" if res.returncode == 0 else "ERROR"
        return Outcome(mutant, status, tail[0], dt)
    if res.returncode == 1:
        return Outcome(mutant, "caught", _first_failure(res.stdout) or tail[0], dt)
    if res.returncode == 0:
        return Outcome(mutant, "SURVIVED", tail[0], dt)
    return Outcome(mutant, "ERROR", f"pytest exit {res.returncode}: {tail[0]}", dt)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=max(1, min(4, os.cpu_count() or 1)))
    parser.add_argument("--only", default="", help="run the mutants whose name contains this")
    parser.add_argument("--list", action="store_true", help="list the mutants and exit")
    args = parser.parse_args(argv)
    mutants = registry_mutants() + SOURCE_MUTANTS
    if args.only:
        mutants = [m for m in mutants if args.only in m.name]
    if args.list:
        for m in mutants:
            print(
                f"{m.name:22s} {m.what}" + (f"  [equivalent: {m.equivalent}]" * bool(m.equivalent))
            )
        return 0
    cache = Path(tempfile.mkdtemp(prefix="cc-mutation-cache-"))
    t0 = time.perf_counter()
    try:
        base = run_mutant(Mutant("none", "no mutation"), cache)
        print(f"baseline (no mutation, NUMBA_DISABLE_JIT=1): {base.status}, {base.detail} "
              f"[{base.seconds:.0f} s]", flush=True)  # fmt: skip
        if base.status != "passes":
            print(
                "the physics tests must pass unmutated before mutants mean anything",
                file=sys.stderr,
            )
            return 1
        outcomes: list[Outcome] = []
        with cf.ThreadPoolExecutor(max_workers=args.jobs) as pool:
            futures = {pool.submit(run_mutant, m, cache): m for m in mutants}
            for fut in cf.as_completed(futures):
                o = fut.result()
                outcomes.append(o)
                print(f"  {o.status:10s} {o.mutant.name:22s} {o.detail}  [{o.seconds:.0f} s]",
                      flush=True)  # fmt: skip
    finally:
        shutil.rmtree(cache, ignore_errors=True)
    counts = {
        s: sum(o.status == s for o in outcomes)
        for s in ("caught", "equivalent", "SURVIVED", "ERROR")
    }
    print(
        f"mutants: {len(outcomes)}, caught {counts['caught']}, equivalent {counts['equivalent']}, "
        f"survived {counts['SURVIVED']}, errors {counts['ERROR']} "
        f"[{time.perf_counter() - t0:.0f} s]"
    )
    return 0 if counts["SURVIVED"] == 0 and counts["ERROR"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
