"""The robust term (62), its boundary layer φ(t) and the sampled chattering limit
(constrained_control.control.robust)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from constrained_control.control import (
    BoundaryLayer,
    InvalidGains,
    RobustTerm,
    chattering_limit,
    robust_term,
)

RHO, EPS = 11.0, 0.1  # the paper's ρ ≈ 11 and ε0 = 0.1


def unit(rng: np.random.Generator, p: int) -> np.ndarray:
    u = rng.standard_normal(p)
    return u / np.linalg.norm(u)


def test_bounded_by_rho() -> None:
    rng = np.random.default_rng(0)
    term = RobustTerm(RHO, EPS)
    inside = outside = 0
    for _ in range(5000):
        p = int(rng.integers(1, 7))
        t = float(rng.uniform(0.0, 20.0))
        r = unit(rng, p) * 10.0 ** rng.uniform(-12, 2)
        tau = term(t, r)
        assert tau.shape == (p,)
        assert np.linalg.norm(tau) <= RHO * (1 + 1e-12)
        if RHO * np.linalg.norm(r) > term.width(t):
            outside += 1
        else:
            inside += 1
    assert inside > 500 and outside > 500  # both branches exercised


def test_continuous_across_the_layer() -> None:
    rng = np.random.default_rng(1)
    for _ in range(200):
        p = int(rng.integers(1, 7))
        rho = float(rng.uniform(0.1, 50.0))
        eps = float(rng.uniform(1e-3, 1.0))
        phi = float(rng.uniform(1e-3, 1.0))
        u = unit(rng, p)
        edge = eps * phi / rho  # ‖μ‖ = ρ‖r‖ = εφ
        tau_in = robust_term(u * edge * (1 - 1e-9), rho, eps, phi)
        tau_out = robust_term(u * edge * (1 + 1e-9), rho, eps, phi)
        assert np.linalg.norm(tau_in - tau_out) <= 1e-6 * np.linalg.norm(tau_out)
        np.testing.assert_allclose(tau_out, -rho * u, rtol=1e-12, atol=1e-12 * rho)


def test_direction_is_minus_r() -> None:
    rng = np.random.default_rng(2)
    for _ in range(500):
        p = int(rng.integers(1, 7))
        r = unit(rng, p) * 10.0 ** rng.uniform(-8, 1)
        tau = robust_term(r, RHO, EPS, float(rng.uniform(0.0, 1.0)))
        cos = float(tau @ r) / (np.linalg.norm(tau) * np.linalg.norm(r))
        assert cos == pytest.approx(-1.0, abs=1e-12)


def test_limit_phi_to_zero_is_unit_vector() -> None:
    rng = np.random.default_rng(3)
    term = RobustTerm(RHO, EPS, BoundaryLayer("exponential"))
    assert term.layer.phi(60.0) < 1e-25
    for _ in range(100):
        r = rng.standard_normal(int(rng.integers(1, 7))) * 10.0 ** rng.uniform(-6, 1)
        np.testing.assert_allclose(
            term(60.0, r), -RHO * r / np.linalg.norm(r), rtol=1e-12, atol=1e-12 * RHO
        )
    # φ underflows to 0 at very large t: r = 0 still gives 0, not NaN.
    assert term.layer.phi(1e4) == 0.0
    np.testing.assert_array_equal(term(1e4, np.zeros(3)), np.zeros(3))
    np.testing.assert_array_equal(robust_term(np.ones(2), 0.0, EPS, 1.0), np.zeros(2))


def test_linear_inside_the_layer() -> None:
    rng = np.random.default_rng(4)
    for _ in range(200):
        p = int(rng.integers(1, 7))
        phi = float(rng.uniform(0.05, 1.0))
        r = unit(rng, p) * EPS * phi / RHO * float(rng.uniform(0.01, 0.49))
        gain = RHO**2 / (EPS * phi)
        tau = robust_term(r, RHO, EPS, phi)
        np.testing.assert_allclose(tau, -gain * r, rtol=1e-12)
        np.testing.assert_allclose(robust_term(2.0 * r, RHO, EPS, phi), 2.0 * tau, rtol=1e-12)


def test_rho_override() -> None:
    term = RobustTerm(RHO, EPS, BoundaryLayer("constant"))
    r = np.array([3.0, 4.0])
    np.testing.assert_allclose(term(0.0, r), -RHO * r / 5.0, rtol=1e-15)
    np.testing.assert_allclose(term(0.0, r, rho=2.0), -2.0 * r / 5.0, rtol=1e-15)
    np.testing.assert_array_equal(term(0.0, r, rho=0.0), np.zeros(2))


def test_boundary_layer_values() -> None:
    exp = BoundaryLayer()
    for t in (0.0, 0.5, 1.0, 3.0, 10.0):
        assert exp.phi(t) == pytest.approx(math.exp(-t), rel=1e-15)
    assert exp.phi(-1.0) == 1.0
    assert BoundaryLayer("exponential", rate=2.0).phi(1.5) == pytest.approx(math.exp(-3.0))
    const = BoundaryLayer("constant")
    assert [const.phi(t) for t in (0.0, 1.0, 100.0)] == [1.0, 1.0, 1.0]
    floor = BoundaryLayer("exponential_floor", rate=1.0, floor=0.05)
    assert floor.phi(1.0) == pytest.approx(math.exp(-1.0), rel=1e-15)
    t_floor = -math.log(0.05)
    assert floor.phi(t_floor - 1e-6) > 0.05
    assert floor.phi(t_floor + 1e-6) == 0.05
    assert floor.phi(100.0) == 0.05
    assert BoundaryLayer("exponential_floor", floor=1.0).phi(5.0) == 1.0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"kind": "gaussian"},
        {"rate": 0.0},
        {"rate": -1.0},
        {"rate": math.nan},
        {"rate": math.inf},
        {"kind": "exponential_floor", "floor": 0.0},
        {"kind": "exponential_floor", "floor": 1.5},
        {"kind": "exponential", "floor": 0.1},
        {"kind": "constant", "floor": 0.1},
    ],
)
def test_invalid_boundary_layer(kwargs: dict[str, object]) -> None:
    with pytest.raises(InvalidGains) as info:
        BoundaryLayer(**kwargs)  # type: ignore[arg-type]
    assert info.value.condition == "boundary_layer"
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "rho, epsilon", [(RHO, 0.0), (RHO, -0.1), (RHO, math.nan), (-1.0, EPS), (math.inf, EPS)]
)
def test_invalid_robust_term(rho: float, epsilon: float) -> None:
    with pytest.raises(InvalidGains) as info:
        RobustTerm(rho, epsilon)
    assert info.value.condition == "robust_parameter"
    assert "robust_parameter" in str(info.value)


def test_invalid_rho_override() -> None:
    term = RobustTerm(RHO, EPS)
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(InvalidGains) as info:
            term(0.0, np.ones(2), rho=bad)
        assert info.value.condition == "robust_parameter"


def test_chattering_limit_paper_arm() -> None:
    assert chattering_limit(1.0, 11.0, 1e-3, 1.0) == pytest.approx(0.0605, abs=1e-12)
    # α does not enter (T11⁻¹ in the motion law (36) cancels the α in r).
    assert chattering_limit(2.0, 11.0, 1e-3, 1.0) == chattering_limit(1.0, 11.0, 1e-3, 1.0)
    assert chattering_limit(1.0, 11.0, 1e-4, 2.0) == pytest.approx(121e-4 / 4.0, rel=1e-15)
    for args in [(0.0, 11.0, 1e-3, 1.0), (1.0, -1.0, 1e-3, 1.0), (1.0, 11.0, 0.0, 1.0)]:
        with pytest.raises(InvalidGains) as info:
            chattering_limit(*args)
        assert info.value.condition == "robust_parameter"
    with pytest.raises(InvalidGains):
        chattering_limit(1.0, 11.0, 1e-3, 0.0)


def sampled_loop(alpha: float, M2: np.ndarray, dt: float, epsilon: float) -> np.ndarray:
    """|r| over a sampled run of M2 ẍ = u with the motion law (36) (C = G = 0, no w).

    u = M2(−Γ/α ẋ) + τ22/α, held for Δt (exact zero-order hold), constant layer εφ = ε.
    Returns ‖r_k‖ for every sample.
    """
    p = M2.shape[0]
    gamma = 5.0
    term = RobustTerm(RHO, epsilon, BoundaryLayer("constant"))
    Minv = np.linalg.inv(M2)
    rng = np.random.default_rng(5)
    u0 = unit(rng, p)
    # start inside the layer: r = α v + Γ x with x = 0
    x = np.zeros(p)
    v = u0 * 1e-3 * epsilon / RHO / alpha
    norms = []
    for _ in range(3000):
        r = alpha * v + gamma * x
        norms.append(float(np.linalg.norm(r)))
        u = M2 @ (-gamma / alpha * v) + term(0.0, r) / alpha
        a = Minv @ u
        x, v = x + v * dt + 0.5 * a * dt * dt, v + a * dt
    return np.array(norms)


@pytest.mark.parametrize("alpha", [0.5, 1.0, 2.0])
@pytest.mark.parametrize("m2", [[[1.0]], [[1.3, 0.4], [0.4, 2.0]]])
def test_sampled_loop_chatters_below_the_limit(alpha: float, m2: list[list[float]]) -> None:
    M2 = np.array(m2)
    dt = 1e-3
    limit = chattering_limit(alpha, RHO, dt, float(np.linalg.eigvalsh(M2)[0]))
    stable = sampled_loop(alpha, M2, dt, 1.1 * limit)
    assert stable[-1] <= 1e-8 * stable[0]
    eps = 0.9 * limit
    chatter = sampled_loop(alpha, M2, dt, eps)
    assert chatter[-1] >= 1e3 * chatter[0]
    assert chatter[-100:].min() >= 0.5 * eps / RHO  # it keeps leaving the layer


# ------------------------------------------------------- the inertia-weighted layer
def random_inertia(rng: np.random.Generator, p: int, spread: float = 4.0) -> np.ndarray:
    """A random SPD M2* with eigenvalues from 1 down to 10^-spread (a light wrist)."""
    Q, _ = np.linalg.qr(rng.normal(size=(p, p)))
    return (Q * np.logspace(0, -spread, p)) @ Q.T


def test_inertia_term_is_the_euclidean_term_where_the_inertia_is_the_identity() -> None:
    """Closed form: with M2* = L Lᵀ, τ22 = L τ̂(Lᵀ r) where τ̂ is (62) at ρ̂; M2* = I gives (62)."""
    rng = np.random.default_rng(11)
    for _ in range(200):
        p = int(rng.integers(1, 8))
        M = random_inertia(rng, p)
        L = np.linalg.cholesky(M)
        r = rng.normal(size=p) * 10.0 ** rng.uniform(-4, 1)
        rho, eps, phi = rng.uniform(0.1, 20), rng.uniform(1e-3, 1), rng.uniform(0.05, 1)
        got = robust_term(r, rho, eps, phi, M)
        expected = L @ robust_term(L.T @ r, rho, eps, phi)
        np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-12 * np.abs(expected).max())
        np.testing.assert_array_equal(
            robust_term(r, rho, eps, phi, np.eye(p)), robust_term(r, rho, eps, phi)
        )
    assert np.all(robust_term(np.zeros(3), 5.0, 0.1, 0.0, np.eye(3)) == 0.0)


def test_inertia_term_keeps_corless_leitmann_assumptions() -> None:
    """The proof's three facts, for every w with ‖w‖_{M⁻¹} ≤ ρ̂ (the bound (28) in the dual
    norm): r·(τ22 + w) ≤ 0 outside the layer, ≤ εφ/4 inside (attained by the worst w at
    ‖r‖_M = εφ/(2ρ̂)); ‖τ22‖_{M⁻¹} ≤ ρ̂; τ22 continuous across the layer's edge. M2* spans
    four decades, as on the xArm7."""
    rng = np.random.default_rng(12)
    rho, eps = 3.0, 0.2
    worst_inside = 0.0
    for _ in range(2000):
        p = int(rng.integers(2, 8))
        M = random_inertia(rng, p)
        Minv = np.linalg.inv(M)
        r = rng.normal(size=p) * 10.0 ** rng.uniform(-3, 0)
        nr = math.sqrt(r @ M @ r)
        tau = robust_term(r, rho, eps, 1.0, M)
        assert math.sqrt(tau @ Minv @ tau) <= rho * (1 + 1e-12)
        w_star = rho * M @ r / nr  # the worst disturbance: r·w = ρ̂ ‖r‖_M
        assert math.sqrt(w_star @ Minv @ w_star) == pytest.approx(rho, rel=1e-9)
        u = rng.normal(size=p)
        w_rand = rho * rng.uniform() * u / math.sqrt(u @ Minv @ u)
        for w in (w_star, w_rand):
            cross = float(r @ (tau + w))
            if rho * nr > eps:
                assert cross <= 1e-12 * rho * nr
            else:
                assert cross <= eps / 4.0 * (1 + 1e-12)
                worst_inside = max(worst_inside, cross)
        # at ‖r‖_M = ε/(2ρ̂) the worst w attains ε/4 exactly
        r_half = r * (eps / (2 * rho * nr))
        t_half = robust_term(r_half, rho, eps, 1.0, M)
        w_half = rho * M @ r_half / math.sqrt(r_half @ M @ r_half)
        assert float(r_half @ (t_half + w_half)) == pytest.approx(eps / 4.0, rel=1e-9)
        # continuity at the edge ρ̂‖r‖_M = ε
        edge = r * (eps / (rho * nr))
        np.testing.assert_allclose(
            robust_term(edge * (1 - 1e-9), rho, eps, 1.0, M),
            robust_term(edge * (1 + 1e-9), rho, eps, 1.0, M),
            rtol=1e-7,
            atol=1e-12,
        )
    assert worst_inside > 0.0


def sampled_loop_weighted(M2: np.ndarray, dt: float, epsilon: float, metric: str) -> np.ndarray:
    """‖r_k‖ of the sampled loop of :func:`sampled_loop` (α = 1), with either metric, started
    inside the layer along M2*'s lightest direction mixed with its heaviest."""
    gamma = 5.0
    term = RobustTerm(RHO, epsilon, BoundaryLayer("constant"), metric)  # type: ignore[arg-type]
    Minv = np.linalg.inv(M2)
    _, V = np.linalg.eigh(M2)
    x = np.zeros(M2.shape[0])
    v = (V[:, 0] + V[:, -1]) * 1e-4 * epsilon / RHO
    norms = []
    for _ in range(3000):
        r = v + gamma * x
        norms.append(float(np.linalg.norm(r)))
        u = M2 @ (-gamma * v) + term(0.0, r, M2=M2)
        a = Minv @ u
        x, v = x + v * dt + 0.5 * a * dt * dt, v + a * dt
    return np.array(norms)


@pytest.mark.parametrize("m2", [[[1.0]], [[1.3, 0.4], [0.4, 2.0]], [[1.0, 0.0], [0.0, 1e-4]]])
def test_inertia_layer_limit_is_rho_hat_squared_dt_over_two(m2: list[list[float]]) -> None:
    """In the coordinates where M2* = I the sampled limit is ρ̂²Δt/2 whatever M2*: stable at
    1.1×, chattering at 0.9×. The Euclidean layer needs ρ²Δt/(2λmin): 10⁴ × wider on
    diag(1, 1e-4), and chatters at the inertia layer's width."""
    M2 = np.array(m2)
    dt = 1e-3
    limit = RHO**2 * dt / 2.0
    stable = sampled_loop_weighted(M2, dt, 1.1 * limit, "inertia")
    assert stable[-1] <= 1e-8 * stable[0]
    chatter = sampled_loop_weighted(M2, dt, 0.9 * limit, "inertia")
    assert chatter[-1] >= 1e3 * chatter[0]
    lam = float(np.linalg.eigvalsh(M2)[0])
    assert chattering_limit(1.0, RHO, dt, lam) == pytest.approx(limit / lam, rel=1e-12)
    if lam < 0.5:
        euclid = sampled_loop_weighted(M2, dt, 1.1 * limit, "euclidean")
        assert euclid[-1] >= 1e3 * euclid[0]


def test_inertia_metric_is_validated_and_needs_m2() -> None:
    with pytest.raises(InvalidGains, match="unknown layer metric"):
        RobustTerm(1.0, 0.1, metric="diagonal")  # type: ignore[arg-type]
    term = RobustTerm(1.0, 0.1, BoundaryLayer("constant"), "inertia")
    with pytest.raises(InvalidGains, match="needs M2"):
        term(0.0, np.ones(2))
    np.testing.assert_allclose(
        term(0.0, np.ones(2), M2=np.diag([4.0, 1.0])),
        robust_term(np.ones(2), 1.0, 0.1, 1.0, np.diag([4.0, 1.0])),
    )
