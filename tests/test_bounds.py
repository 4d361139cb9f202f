"""The bound ρ on the lumped uncertainty (control/bounds.py) in both layer metrics: each row of
the box bound is attained at a vertex of the parameter box, and the inertia-weighted ρ̂ is the
same bound on the inertia-normalised basis T̂2 = T2 L⁻ᵀ. (Against the true plant's RNEA:
tests/test_controller.py::test_online_rho_bounds_the_true_uncertainty.)"""

from __future__ import annotations

import math

import numpy as np
import pytest

from constrained_control.control.bounds import (
    inertia_normalised_basis,
    inertia_weighted_bound,
    inertia_weighted_rho,
    regressor_bound,
)


def problem(rng: np.random.Generator, n: int, p: int, nth: int):
    T2 = rng.normal(size=(n, p))
    Y = rng.normal(size=(n, nth))
    theta = rng.uniform(0.0, 1.0, size=nth)
    Q, _ = np.linalg.qr(rng.normal(size=(p, p)))
    M2 = (Q * np.logspace(0, -4, p)) @ Q.T
    return T2, Y, theta, 0.5 * (M2 + M2.T)


@pytest.mark.parametrize("seed", range(5))
def test_box_bound_is_attained_row_by_row(seed: int) -> None:
    """ρ = ‖ |A| θ̄ ‖ with A = T2ᵀY: every Δθ in the box gives ‖AΔθ‖ ≤ ρ, and row i reaches
    (|A|θ̄)_i at the vertex Δθ = sign(A_i) θ̄, so no smaller box bound exists row by row."""
    rng = np.random.default_rng(seed)
    T2, Y, theta, _ = problem(rng, 7, 5, 30)
    rho = regressor_bound(T2, Y, theta, 1.0, 1.0, 0.0)
    A = T2.T @ Y
    rows = np.abs(A) @ theta
    assert rho == pytest.approx(float(np.linalg.norm(rows)), rel=1e-12)
    for _ in range(500):
        d = theta * rng.choice([-1.0, 1.0], size=theta.size) * rng.uniform(0, 1, size=theta.size)
        assert np.linalg.norm(A @ d) <= rho * (1 + 1e-12)
    for i in range(A.shape[0]):
        vertex = np.sign(A[i]) * theta
        assert abs(A[i] @ vertex) == pytest.approx(rows[i], rel=1e-12)
    # α and κ scale it; the disturbance adds ‖T2‖_F p̄
    assert regressor_bound(T2, Y, theta, 2.0, 1.5, 0.3) == pytest.approx(
        3.0 * (rho + np.linalg.norm(T2) * 0.3), rel=1e-12
    )


@pytest.mark.parametrize("seed", range(5))
def test_inertia_bound_is_the_box_bound_on_the_normalised_basis(seed: int) -> None:
    """T̂2 = T2 L⁻ᵀ makes the reduced inertia the identity (T̂2ᵀ M T̂2 = I for M2* = T2ᵀ M T2),
    and ρ̂ bounds ‖L⁻¹ w‖ for every w = α T2ᵀ(p − YΔθ) of the box and ‖p‖ ≤ p̄."""
    rng = np.random.default_rng(100 + seed)
    n, p = 7, 6
    T2, Y, theta, _ = problem(rng, n, p, 40)
    B = rng.normal(size=(n, n))
    M = B @ B.T + 1e-3 * np.eye(n)  # a joint-space inertia
    M2 = T2.T @ M @ T2
    L = np.linalg.cholesky(M2)
    T2h = np.empty_like(T2)
    inertia_normalised_basis(T2, L, T2h)
    np.testing.assert_allclose(T2h, T2 @ np.linalg.inv(L).T, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(T2h.T @ M @ T2h, np.eye(p), atol=1e-8)
    alpha, margin, pbar = 1.3, 1.0, 0.2
    rho_hat = inertia_weighted_bound(
        T2, M2, Y, theta, alpha, margin, pbar, np.zeros((p, p)), np.empty_like(T2)
    )
    assert rho_hat == pytest.approx(regressor_bound(T2h, Y, theta, alpha, margin, pbar), rel=1e-12)
    worst = 0.0
    for _ in range(500):
        d = theta * rng.choice([-1.0, 1.0], size=theta.size)
        u = rng.normal(size=n)
        w = alpha * T2.T @ (pbar * u / np.linalg.norm(u) - Y @ d)
        worst = max(worst, float(np.linalg.norm(np.linalg.solve(L, w))) / rho_hat)
    assert 0.05 < worst <= 1.0


def test_fixed_rho_in_the_inertia_norm() -> None:
    """ρ̂ = ρ √tr(M2*⁻¹) ≥ ρ/√λmin(M2*) ≥ ‖L⁻¹w‖ for every ‖w‖ ≤ ρ; −1 for a matrix that is not
    positive definite."""
    rng = np.random.default_rng(7)
    for p in (1, 2, 4, 7):
        _, _, _, M2 = problem(rng, p + 1, p, 3)
        got = inertia_weighted_rho(2.5, M2, np.zeros((p, p)), np.zeros(p))
        assert got == pytest.approx(2.5 * math.sqrt(np.trace(np.linalg.inv(M2))), rel=1e-9)
        assert got >= 2.5 / math.sqrt(np.linalg.eigvalsh(M2)[0]) * (1 - 1e-12)
    bad = np.array([[1.0, 2.0], [2.0, 1.0]])
    assert inertia_weighted_rho(1.0, bad, np.zeros((2, 2)), np.zeros(2)) == -1.0
    assert (
        inertia_weighted_bound(
            np.eye(2), bad, np.eye(2), np.ones(2), 1.0, 1.0, 0.0, np.zeros((2, 2)), np.eye(2)
        )
        == -1.0
    )
