"""Small dense linear algebra for the compiled loop (allocation-free, numba-inlined).

numpy's linear algebra costs 10–25 µs a call on the few-by-few matrices of a control step,
more than Pinocchio's whole dynamics (conventions §8), so the loop factorises and solves with
these. Each is written once and used by the reduced dynamics and the truth plant alike.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["cholesky", "solve_lower", "solve_lower_transposed"]


@njit(cache=True, inline="always", error_model="numpy")
def cholesky(A, L, upper):
    r"""The Cholesky factor :math:`L L^\top = A` of a small symmetric positive definite A into
    the lower triangle of ``L`` (its strict upper triangle is left as it is).

    Args:
        A: (n, n) symmetric; its upper triangle is read when ``upper``, else its lower one.
        L: (n, n) output.
        upper: Which triangle of A to read.

    Returns:
        False when A is not (numerically) positive definite, True otherwise.
    """
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            t = A[j, i] if upper else A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / L[j, j]
    return True


@njit(cache=True, inline="always", error_model="numpy")
def solve_lower(L, b, x):
    """x = L⁻¹ b by forward substitution (L lower triangular (n, n); x may be b)."""
    n = L.shape[0]
    for i in range(n):
        t = b[i]
        for k in range(i):
            t -= L[i, k] * x[k]
        x[i] = t / L[i, i]


@njit(cache=True, inline="always", error_model="numpy")
def solve_lower_transposed(L, b, x):
    """x = L⁻ᵀ b by back substitution (L lower triangular (n, n); x may be b)."""
    n = L.shape[0]
    for i in range(n - 1, -1, -1):
        t = b[i]
        for k in range(i + 1, n):
            t -= L[k, i] * x[k]
        x[i] = t / L[i, i]
