"""Johansson's explicit Riccati solution (46), the paper's gains, the Lyapunov function (42) and
the refusals of inadmissible weights (constrained_control.control.gains)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import scipy.linalg

from constrained_control.control import (
    CONDITIONS,
    InvalidGains,
    RiccatiGains,
    gains_from_paper,
    optimal_term,
    solve_riccati,
)
from constrained_control.errors import ConstrainedControlError


def random_spd(rng: np.random.Generator, p: int, spread: float = 1.0) -> np.ndarray:
    A = rng.standard_normal((p, p))
    return spread * (A @ A.T) + p * np.eye(p)


def admissible_weights(
    rng: np.random.Generator, p: int
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray]:
    """Random (Q, R) with an exact T11 = αI solution; also α, T12 and K used to build them.

    α, R ≻ 0, Q22 ≻ 0 and K ≻ 0 are drawn, T12 = R^½ Q22^½ (scipy's sqrtm, independent of the
    solver), Q11 = α² R⁻¹, Q12 = α R⁻¹ T12 − K (not symmetric: R and Q22 do not commute); K is
    shrunk until Q ≻ 0. The solution of (46) is unique, so the solver must return T12 and K.
    """
    while True:
        alpha = float(rng.uniform(0.5, 3.0))
        R = random_spd(rng, p, 0.3)
        Q22 = random_spd(rng, p, 0.3)
        T12 = np.real(scipy.linalg.sqrtm(R) @ scipy.linalg.sqrtm(Q22))
        Rinv = np.linalg.inv(R)
        K0 = random_spd(rng, p, 0.3)
        for scale in (1.0, 0.3, 0.1, 0.03, 0.01):
            K = scale * K0
            Q12 = alpha * Rinv @ T12 - K
            Q = np.block([[alpha**2 * Rinv, Q12], [Q12.T, Q22]])
            Q = 0.5 * (Q + Q.T)
            if np.linalg.eigvalsh(Q)[0] > 1e-3:
                return Q, R, alpha, T12, K


@pytest.mark.parametrize("p", [1, 2, 3, 6])
def test_random_admissible_weights_solve_to_roundoff(p: int) -> None:
    rng = np.random.default_rng(100 + p)
    for _ in range(20):
        Q, R, alpha, T12, K = admissible_weights(rng, p)
        g = solve_riccati(Q, R)
        assert g.residual() <= 1e-12
        # Independent check of the blocks of (46) against the inputs (numpy's inverse of R).
        Rinv = np.linalg.inv(R)
        scale = max(1.0, float(np.linalg.norm(Q)))
        np.testing.assert_allclose(g.T11, alpha * np.eye(p), rtol=1e-12)
        assert np.linalg.norm(g.T11.T @ Rinv @ g.T11 - Q[:p, :p]) <= 1e-12 * scale
        assert np.linalg.norm(g.T12.T @ Rinv @ g.T12 - Q[p:, p:]) <= 1e-12 * scale
        assert np.linalg.norm(g.T11.T @ Rinv @ g.T12 - Q[:p, p:] - g.K) <= 1e-12 * scale
        np.testing.assert_allclose(g.T12, T12, rtol=0, atol=1e-10 * float(np.linalg.norm(T12)))
        np.testing.assert_allclose(g.K, K, rtol=0, atol=1e-10 * float(np.linalg.norm(K)))
        np.testing.assert_array_equal(g.K, g.K.T)
        assert np.linalg.eigvalsh(g.K)[0] > 0.0
        assert np.all(np.linalg.eigvals(g.T12 / g.alpha).real > 0.0)


def test_scalar_closed_form() -> None:
    rng = np.random.default_rng(7)
    for _ in range(50):
        alpha = float(rng.uniform(0.2, 5.0))
        R = float(rng.uniform(0.01, 10.0))
        q22 = float(rng.uniform(0.1, 100.0))
        t12 = math.sqrt(R * q22)
        # Q ≻ 0 and K > 0 both hold for |q12| < α sqrt(q22/R) (scalar case).
        q12 = float(rng.uniform(-0.9, 0.9)) * alpha * math.sqrt(q22 / R)
        g = solve_riccati([[alpha**2 / R, q12], [q12, q22]], [[R]])
        assert g.alpha == pytest.approx(alpha, rel=1e-14)
        assert g.T12[0, 0] == pytest.approx(t12, rel=1e-14)
        assert g.K[0, 0] == pytest.approx(alpha * math.sqrt(q22 / R) - q12, rel=1e-14)
        assert g.Rinv[0, 0] == pytest.approx(1.0 / R, rel=1e-14)
        assert g.residual() <= 1e-14


def geometric_mean_rinv(R: np.ndarray, Q22: np.ndarray) -> np.ndarray:
    """S = R⁻¹ # Q22 by scipy's sqrtm (independent of the solver's eigh)."""
    Rh = np.real(scipy.linalg.sqrtm(R))
    Rmh = np.linalg.inv(Rh)
    return np.real(Rmh @ scipy.linalg.sqrtm(Rh @ Q22 @ Rh) @ Rmh)


def assert_solves_46(g: RiccatiGains, Q: np.ndarray, R: np.ndarray, bound: float) -> None:
    """The blocks of (46) against the inputs (numpy's inverse of R), K symmetric ≻ 0."""
    p = R.shape[0]
    Rinv = np.linalg.inv(R)
    scale = max(1.0, float(np.linalg.norm(Q)))
    assert g.residual() <= bound
    assert np.linalg.norm(g.T11.T @ Rinv @ g.T11 - Q[:p, :p]) <= bound * scale
    assert np.linalg.norm(g.T12.T @ Rinv @ g.T12 - Q[p:, p:]) <= bound * scale
    assert np.linalg.norm(g.T11.T @ Rinv @ g.T12 - Q[:p, p:] - g.K) <= bound * scale
    np.testing.assert_array_equal(g.K, g.K.T)
    assert np.linalg.eigvalsh(g.K)[0] > 0.0
    assert np.all(np.linalg.eigvals(g.T12 / g.alpha).real > 0.0)


def test_non_commuting_weights_solve_through_the_geometric_mean() -> None:
    """The issue's example: refused by T12 = R^½ Q22^½, solved by T12 = R S, K = S."""
    R = np.array([[1.0, 0.5], [0.5, 1.0]])
    Q22 = np.diag([1.0, 4.0])
    assert np.linalg.norm(R @ Q22 - Q22 @ R) > 1.0
    Q = np.block([[np.linalg.inv(R), np.zeros((2, 2))], [np.zeros((2, 2)), Q22]])
    g = solve_riccati(Q, R)
    assert_solves_46(g, Q, R, 1e-12)
    S = geometric_mean_rinv(R, Q22)
    np.testing.assert_allclose(S @ R @ S, Q22, rtol=0, atol=1e-12)
    assert g.alpha == pytest.approx(1.0, rel=1e-14)
    np.testing.assert_allclose(g.T12, R @ S, rtol=0, atol=1e-12)
    np.testing.assert_allclose(g.K, S, rtol=0, atol=1e-12)
    # the previous formula would have given a non-symmetric K = R^-½ Q22^½
    old = np.linalg.inv(np.real(scipy.linalg.sqrtm(R))) @ np.real(scipy.linalg.sqrtm(Q22))
    assert np.linalg.norm(old - old.T) > 0.1


def random_symmetric_q12_weights(
    rng: np.random.Generator, p: int
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Seeded SPD R, Q22 (not commuting), α, Q11 = α² R⁻¹ and a symmetric Q12 small enough
    that K = α S − Q12 ≻ 0 and Q ≻ 0; also S = R⁻¹ # Q22 (sqrtm)."""
    while True:
        alpha = float(rng.uniform(0.5, 3.0))
        R = random_spd(rng, p, 0.5)
        Q22 = random_spd(rng, p, 2.0)
        S = geometric_mean_rinv(R, Q22)
        Q12 = rng.standard_normal((p, p))
        Q12 = 0.5 * (Q12 + Q12.T)
        Q12 *= rng.uniform(0.05, 0.9) * alpha * np.linalg.eigvalsh(S)[0] / np.linalg.norm(Q12, 2)
        Q = np.block([[alpha**2 * np.linalg.inv(R), Q12], [Q12.T, Q22]])
        Q = 0.5 * (Q + Q.T)
        if np.linalg.eigvalsh(Q)[0] > 1e-3:
            return Q, R, alpha, S


@pytest.mark.parametrize("p", [2, 3, 6])
def test_random_weights_with_symmetric_q12(p: int) -> None:
    rng = np.random.default_rng(200 + p)
    for _ in range(20):
        Q, R, alpha, S = random_symmetric_q12_weights(rng, p)
        assert np.linalg.norm(R @ Q[p:, p:] - Q[p:, p:] @ R) > 1e-3  # not commuting
        g = solve_riccati(Q, R)
        assert_solves_46(g, Q, R, 1e-12)
        scale = float(np.linalg.norm(S))
        np.testing.assert_allclose(g.T12, R @ S, rtol=0, atol=1e-11 * scale * np.linalg.norm(R))
        np.testing.assert_allclose(g.K, alpha * S - Q[:p, p:], rtol=0, atol=1e-11 * alpha * scale)
        # K is also the stabilising solution of the LQ Riccati equation of ẋ = v with the joint
        # weight Q (an independent route: scipy's Schur-method ARE solver)
        K_lq = scipy.linalg.solve_continuous_are(
            np.zeros((p, p)), np.eye(p), Q[p:, p:], Q[:p, :p], s=Q[p:, :p]
        )
        np.testing.assert_allclose(g.K, K_lq, rtol=0, atol=1e-9 * float(np.linalg.norm(K_lq)))


def test_commuting_weights_give_the_previous_formula() -> None:
    """R and Q22 with a shared eigenbasis: T12 = R S = R^½ Q22^½, K = α R^-½ Q22^½ − Q12."""
    rng = np.random.default_rng(31)
    for p in (1, 2, 4):
        for _ in range(10):
            U, _ = np.linalg.qr(rng.standard_normal((p, p)))
            R = U @ np.diag(rng.uniform(0.05, 5.0, p)) @ U.T
            Q22 = U @ np.diag(rng.uniform(0.5, 50.0, p)) @ U.T
            alpha = float(rng.uniform(0.5, 2.0))
            T12_old = np.real(scipy.linalg.sqrtm(R) @ scipy.linalg.sqrtm(Q22))
            K_old = alpha * np.linalg.inv(R) @ T12_old
            Q12 = 0.3 * 0.5 * (K_old + K_old.T)  # symmetric, K = 0.7 K_old ≻ 0
            Q = np.block([[alpha**2 * np.linalg.inv(R), Q12], [Q12.T, Q22]])
            g = solve_riccati(Q, R)
            assert_solves_46(g, Q, R, 1e-12)
            tol = 1e-11 * float(np.linalg.norm(T12_old))
            np.testing.assert_allclose(g.T12, T12_old, rtol=0, atol=tol)
            np.testing.assert_allclose(
                g.K, K_old - Q12, rtol=0, atol=1e-11 * float(np.linalg.norm(K_old))
            )


def test_skew_q12_solves_and_the_solution_is_unique() -> None:
    """Q12 with a skew part: the solution is the one (46) admits, whichever T12 built Q."""
    R = np.array([[2.0, 0.5], [0.5, 1.0]])
    Q22 = np.diag([1.0, 9.0])
    Rinv = np.linalg.inv(R)
    # T12 = R^½ Q22^½ (not R S): αR⁻¹T12 is not symmetric, Q12 carries its skew part
    T12 = np.real(scipy.linalg.sqrtm(R) @ scipy.linalg.sqrtm(Q22))
    A = Rinv @ T12
    Q12 = 0.5 * (A - A.T)
    Q = np.block([[Rinv, Q12], [Q12.T, Q22]])
    g = solve_riccati(Q, R)
    assert_solves_46(g, Q, R, 1e-12)
    np.testing.assert_allclose(g.T12, T12, rtol=0, atol=1e-11)
    np.testing.assert_allclose(g.K, 0.5 * (A + A.T), rtol=0, atol=1e-11)
    # a skew part below tol·‖Q‖ is roundoff: the geometric-mean solution of the symmetric part,
    # continuous with the Riccati solver's solution just above the threshold
    Q12s = 0.1 * np.eye(2)
    base = np.block([[Rinv, Q12s], [Q12s, Q22]])
    g0 = solve_riccati(base, R)
    for eps, path in ((1e-12, "mean"), (1e-6, "are")):
        Qe = base.copy()
        Qe[0, 3] += eps
        Qe[3, 0] += eps
        ge = solve_riccati(Qe, R)
        assert_solves_46(ge, Qe, R, 1e-12 if path == "are" else 1e-10)
        np.testing.assert_allclose(ge.K, g0.K, rtol=0, atol=10 * eps * float(np.linalg.norm(R)))


def test_every_admissible_weight_is_solved() -> None:
    """Q ≻ 0, R ≻ 0, Q11 = α² R⁻¹ and any Q12 (symmetric or not): never refused."""
    rng = np.random.default_rng(41)
    solved = 0
    while solved < 200:
        p = int(rng.integers(2, 5))
        alpha = float(rng.uniform(0.3, 3.0))
        R = random_spd(rng, p, float(rng.uniform(0.1, 3.0)))
        Q22 = random_spd(rng, p, float(rng.uniform(0.1, 3.0)))
        Q12 = rng.standard_normal((p, p)) * float(rng.uniform(0.0, 2.0))
        if rng.uniform() < 0.5:
            Q12 = 0.5 * (Q12 + Q12.T)
        Q = np.block([[alpha**2 * np.linalg.inv(R), Q12], [Q12.T, Q22]])
        Q = 0.5 * (Q + Q.T)
        if np.linalg.eigvalsh(Q)[0] <= 1e-6:
            continue
        assert_solves_46(solve_riccati(Q, R), Q, R, 1e-10)
        solved += 1


def test_gains_from_paper_round_trip_through_the_weights() -> None:
    """Any paper gains (α, Γ, R⁻¹, K = sym(αR⁻¹Γ)): solve_riccati of their weights returns them."""
    rng = np.random.default_rng(43)
    done = 0
    while done < 30:
        p = int(rng.integers(2, 5))
        alpha = float(rng.uniform(0.5, 2.0))
        Rinv = random_spd(rng, p, 1.0)
        Gamma = random_spd(rng, p, 1.0) + 0.3 * rng.standard_normal((p, p))
        try:
            g = gains_from_paper(alpha, Gamma, Rinv)
        except InvalidGains:
            continue  # (K or Q not positive definite for this draw)
        h = solve_riccati(g.Q, g.R)
        assert_solves_46(h, g.Q, g.R, 1e-10)
        np.testing.assert_allclose(h.T12, Gamma, rtol=0, atol=1e-8 * float(np.linalg.norm(Gamma)))
        np.testing.assert_allclose(h.K, g.K, rtol=0, atol=1e-8 * float(np.linalg.norm(g.K)))
        done += 1


def test_paper_gains() -> None:
    g = gains_from_paper(1.0, 5.0, 20.0)
    assert g.p == 1
    assert g.K[0, 0] == pytest.approx(100.0, rel=1e-15)
    np.testing.assert_allclose(g.Q, np.diag([20.0, 500.0]), rtol=1e-15, atol=0)
    assert g.R[0, 0] == pytest.approx(0.05, rel=1e-15)
    np.testing.assert_array_equal(g.Gamma, [[5.0]])
    assert g.residual() <= 1e-15
    # Solving (46) from those weights returns the paper's gains.
    h = solve_riccati(g.Q, g.R)
    assert h.alpha == pytest.approx(1.0, rel=1e-14)
    assert h.T12[0, 0] == pytest.approx(5.0, rel=1e-14)
    assert h.K[0, 0] == pytest.approx(100.0, rel=1e-14)
    # Scalars broadcast to p × p when p is given.
    g3 = gains_from_paper(1.0, 5.0, 20.0, p=3)
    np.testing.assert_allclose(g3.K, 100.0 * np.eye(3), rtol=1e-15)
    np.testing.assert_allclose(g3.Q, np.diag([20.0] * 3 + [500.0] * 3), rtol=1e-15)


def test_gains_from_paper_matrices_round_trip() -> None:
    """Commuting SPD R⁻¹ and Γ: Q12 = 0, and solve_riccati recovers Γ and K."""
    rng = np.random.default_rng(11)
    p = 3
    U, _ = np.linalg.qr(rng.standard_normal((p, p)))
    Rinv = U @ np.diag([5.0, 20.0, 40.0]) @ U.T
    Gamma = U @ np.diag([2.0, 5.0, 9.0]) @ U.T
    g = gains_from_paper(2.0, Gamma, Rinv)
    assert np.linalg.norm(g.Q[:p, p:]) <= 1e-12 * np.linalg.norm(g.Q)
    np.testing.assert_allclose(g.K, 2.0 * Rinv @ Gamma, rtol=0, atol=1e-12 * 1000)
    h = solve_riccati(g.Q, g.R)
    assert h.residual() <= 1e-12
    np.testing.assert_allclose(h.T12, Gamma, rtol=0, atol=1e-11 * float(np.linalg.norm(Gamma)))
    np.testing.assert_allclose(h.K, g.K, rtol=0, atol=1e-11 * float(np.linalg.norm(g.K)))
    # Diagonal vectors broadcast to diagonal matrices; p is inferred.
    d = gains_from_paper(1.0, [5.0, 3.0], 20.0)
    np.testing.assert_allclose(d.K, np.diag([100.0, 60.0]), rtol=1e-15)


def test_gains_from_paper_non_symmetric_rinv_gamma() -> None:
    """R⁻¹Γ not symmetric: K is its symmetric part and Q12 its skew part; (46) still holds."""
    Rinv = np.diag([10.0, 20.0])
    Gamma = np.array([[4.0, 0.5], [0.0, 5.0]])
    g = gains_from_paper(1.0, Gamma, Rinv)
    A = Rinv @ Gamma
    np.testing.assert_allclose(g.K, 0.5 * (A + A.T), rtol=1e-15)
    np.testing.assert_allclose(g.Q[:2, 2:], 0.5 * (A - A.T), rtol=1e-15, atol=1e-15)
    assert g.residual() <= 1e-14


def test_explicit_k_in_gains_from_paper() -> None:
    g = gains_from_paper(1.0, 5.0, 20.0, K=80.0)
    np.testing.assert_allclose(g.Q, [[20.0, 20.0], [20.0, 500.0]], rtol=1e-15)
    assert g.residual() <= 1e-15


def test_lyapunov_identity() -> None:
    rng = np.random.default_rng(3)
    for p in (1, 2, 4):
        Q, R, *_ = admissible_weights(rng, p)
        g = solve_riccati(Q, R)
        for _ in range(10):
            e = rng.standard_normal(2 * p)
            M2 = random_spd(rng, p)
            T = np.block([[g.T11, g.T12], [np.zeros((p, p)), np.eye(p)]])
            P = T.T @ np.block([[M2, np.zeros((p, p))], [np.zeros((p, p)), g.K]]) @ T
            v_matrix = 0.5 * e @ P @ e
            r = g.alpha * e[:p] + g.T12 @ e[p:]
            v_split = 0.5 * r @ M2 @ r + 0.5 * e[p:] @ g.K @ e[p:]
            assert g.lyapunov(e, M2) == pytest.approx(v_matrix, rel=1e-12)
            assert g.lyapunov(e, M2) == pytest.approx(v_split, rel=1e-12)
            np.testing.assert_allclose(g.lyapunov_matrix(M2), P, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(g.filtered_error(e[:p], e[p:]), r, rtol=1e-14)
            assert g.lyapunov(e, M2) > 0.0
            # Bᵀ T e = r (eq. 44) and the optimal term (53).
            np.testing.assert_allclose(T[:p] @ e, r, rtol=1e-13)
            np.testing.assert_allclose(optimal_term(g, r), -np.linalg.solve(R, r), rtol=1e-10)


def test_gains_are_read_only() -> None:
    g = gains_from_paper(1.0, 5.0, 20.0)
    with pytest.raises(ValueError):
        g.K[0, 0] = 1.0
    with pytest.raises(AttributeError):
        g.alpha = 2.0  # type: ignore[misc]
    assert isinstance(g, RiccatiGains)


# ---------------------------------------------------------------------------------- refusals


def refused(condition: str, fn: Callable[..., object], *args: Any, **kwargs: Any) -> InvalidGains:
    with pytest.raises(InvalidGains) as info:
        fn(*args, **kwargs)
    err = info.value
    assert isinstance(err, ConstrainedControlError)
    assert err.condition == condition
    assert condition in CONDITIONS
    message = str(err)
    assert condition in message
    assert "\n" not in message
    return err


def test_refuses_q11_not_proportional_to_rinv() -> None:
    R = np.diag([1.0, 2.0])
    Q = np.diag([1.0, 1.0, 3.0, 3.0])  # Q11 = I, R⁻¹ = diag(1, ½)
    err = refused("Q11_not_proportional_to_Rinv", solve_riccati, Q, R)
    assert "mismatch" in str(err)
    # A mismatch just inside the tolerance is accepted.
    Q_ok = np.diag([1.0, 0.5 * (1 + 1e-12), 3.0, 3.0])
    assert solve_riccati(Q_ok, R).residual() <= 1e-10


def test_refuses_k_not_spd_when_q12_too_large() -> None:
    # p = 1, α = 1, R = 1, q22 = 4: K = 2 − q12 ≤ 0 for q12 ≥ 2.
    err = refused("K_not_spd", solve_riccati, [[1.0, 2.5], [2.5, 4.0]], [[1.0]])
    assert "-0.5" in str(err)
    # p = 2: one direction of K negative.
    Q = np.diag([1.0, 1.0, 4.0, 4.0])
    Q[0, 2] = Q[2, 0] = 3.0
    refused("K_not_spd", solve_riccati, Q, np.eye(2))
    # gains_from_paper with a negative K.
    refused("K_not_spd", gains_from_paper, 1.0, 5.0, 20.0, K=-1.0)


def test_refuses_q_not_pd() -> None:
    # Q12 very negative: K = 2 − q12 > 0 but Q indefinite.
    refused("Q_not_pd", solve_riccati, [[1.0, -3.0], [-3.0, 4.0]], [[1.0]])
    # Q22 indefinite.
    refused("Q_not_pd", solve_riccati, np.diag([1.0, 1.0, 4.0, -1.0]), np.eye(2))
    # Q11 = −R⁻¹.
    refused("Q_not_pd", solve_riccati, np.diag([-1.0, 4.0]), [[1.0]])
    # Q not symmetric.
    refused("Q_not_pd", solve_riccati, [[1.0, 0.5], [0.0, 4.0]], [[1.0]])
    # The paper's parametrisation with K far from sym(α R⁻¹ Γ).
    refused("Q_not_pd", gains_from_paper, 1.0, 5.0, 20.0, K=1000.0)


def test_refuses_r_not_pd() -> None:
    refused("R_not_pd", solve_riccati, np.eye(4), np.diag([1.0, -1.0]))
    refused("R_not_pd", solve_riccati, np.eye(4), [[1.0, 0.3], [0.0, 1.0]])
    refused("R_not_pd", solve_riccati, np.eye(2), [[0.0]])
    refused("R_not_pd", gains_from_paper, 1.0, 5.0, -20.0)


def test_refuses_non_symmetric_explicit_k() -> None:
    """Only a K given to gains_from_paper can be non-symmetric: solve_riccati builds K."""
    refused("K_not_symmetric", gains_from_paper, 1.0, 5.0, 20.0, K=[[100.0, 1.0], [0.0, 100.0]])


def test_refuses_k_not_spd_for_non_commuting_weights() -> None:
    R = np.array([[1.0, 0.5], [0.5, 1.0]])
    Q22 = np.diag([1.0, 4.0])
    S = geometric_mean_rinv(R, Q22)
    Q12 = 1.1 * float(np.linalg.eigvalsh(S)[-1]) * np.eye(2)  # K = S − Q12 has λmin < 0
    Q = np.block([[np.linalg.inv(R), Q12], [Q12, Q22]])
    err = refused("K_not_spd", solve_riccati, Q, R)
    assert "Q12 is too large" in str(err)
    assert np.linalg.eigvalsh(Q)[0] < 0.0  # such a Q has no solution: it is not PD either


def test_refuses_unstable_gamma() -> None:
    refused("Gamma_unstable", gains_from_paper, 1.0, -5.0, 20.0)
    refused("Gamma_unstable", gains_from_paper, 1.0, [[1.0, 0.0], [0.0, 0.0]], 20.0)


def test_refuses_bad_shapes_and_values() -> None:
    refused("shape", solve_riccati, np.eye(3), np.eye(2))
    refused("shape", solve_riccati, np.eye(4), np.ones((2, 3)))
    refused("not_finite", solve_riccati, np.diag([1.0, np.nan]), [[1.0]])
    refused("alpha_not_positive", gains_from_paper, 0.0, 5.0, 20.0)
    refused("not_finite", gains_from_paper, math.inf, 5.0, 20.0)
    refused("shape", gains_from_paper, 1.0, np.eye(2), np.eye(3))
    refused("shape", gains_from_paper, 1.0, np.eye(2), 20.0, p=3)


def test_spec_weights_that_do_not_commute_build_gains() -> None:
    """``[controller] Q = ..., R = ...`` in a spec reaches solve_riccati: the example solves."""
    from constrained_control.experiment import build_gains
    from constrained_control.spec import ControllerSpec

    R = [[1.0, 0.5], [0.5, 1.0]]
    Rinv = np.linalg.inv(R)
    Q = np.zeros((4, 4))
    Q[:2, :2] = 4.0 * Rinv  # α = 2
    Q[2:, 2:] = np.diag([1.0, 4.0])
    g = build_gains(ControllerSpec(Q=Q.tolist(), R=R), p=2)
    assert g.alpha == pytest.approx(2.0, rel=1e-14)
    assert_solves_46(g, Q, np.array(R), 1e-12)
