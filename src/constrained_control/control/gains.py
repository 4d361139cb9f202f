r"""Johansson's explicit solution of the algebraic Riccati equation (46) and the optimal term (53).

The reduced motion error is :math:`e = [\dot{\tilde x}_2;\ \tilde x_2]` (shape ``(2p,)``,
``p = n - m`` position coordinates, units rad/s and rad for revolute joints). Johansson's
transformation (26)

.. math::

    T = \begin{bmatrix} T_{11} & T_{12} \\ 0 & I \end{bmatrix}, \qquad
    B = \begin{bmatrix} I \\ 0 \end{bmatrix}, \qquad
    r = B^\top T e = T_{11} \dot{\tilde x}_2 + T_{12} \tilde x_2 \quad (25)

turns the nonlinear Riccati equation (41) into the algebraic equation (46)

.. math::

    \begin{bmatrix} 0 & K \\ K & 0 \end{bmatrix} + Q - T^\top B R^{-1} B^\top T = 0,

whose blocks read :math:`T_{11}^\top R^{-1} T_{11} = Q_{11}`,
:math:`T_{12}^\top R^{-1} T_{12} = Q_{22}` and :math:`K = T_{11}^\top R^{-1} T_{12} - Q_{12}`
with :math:`K = K^\top \succ 0`. Only :math:`T_{11} = \alpha I` is admissible (conventions §4): the
closed loop :math:`M_2^* \dot r + C_2^* r = \tau_2 + w` needs :math:`T_{11}` to commute with
:math:`M_2^*(x_2)` and :math:`C_2^*` at every state. So a solution needs
:math:`Q_{11} = \alpha^2 R^{-1}`; given that, Q ≻ 0 and R ≻ 0, one always exists, and it is
unique (:func:`solve_riccati`): for a symmetric :math:`Q_{12}` it is
:math:`T_{12} = R S`, :math:`K = \alpha S - Q_{12}` with the matrix geometric mean
:math:`S = R^{-1} \# Q_{22}` (the SPD solution of :math:`S R S = Q_{22}`).

Every refusal raises :class:`InvalidGains`, whose :attr:`InvalidGains.condition` is one of
:data:`CONDITIONS`.

Units (revolute joints, dimensionless α): :math:`T_{12}` [1/s], :math:`R^{-1}` [N·m·s/rad],
:math:`K` [N·m/rad], :math:`r` [rad/s], :math:`\tau_{21}` [N·m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
from numba import njit
from numpy.typing import ArrayLike, NDArray

from ..errors import InvalidGains

__all__ = [
    "CONDITIONS",
    "InvalidGains",
    "RiccatiGains",
    "gains_from_paper",
    "optimal_term",
    "solve_riccati",
]

FloatArray = NDArray[np.float64]

#: The values :attr:`InvalidGains.condition` takes, and what each means.
CONDITIONS: dict[str, str] = {
    "shape": "an array has the wrong shape (or p is inconsistent between arguments)",
    "not_finite": "an array or scalar contains NaN or inf",
    "alpha_not_positive": "the scale α of T11 = αI is not a finite positive number",
    "R_not_pd": "R (or the given R⁻¹) is not symmetric positive definite",
    "Q_not_pd": "Q (or one of its diagonal blocks) is not symmetric positive definite",
    "Q11_not_proportional_to_Rinv": "Q11 ≠ α² R⁻¹ for every α > 0 (T11 = αI is impossible)",
    "K_not_symmetric": "the K given to gains_from_paper is not symmetric",
    "K_not_spd": "K = α R⁻¹ T12 − Q12 (or the given K) is not positive definite",
    "Gamma_unstable": "−T11⁻¹ T12 = −Γ/α is not Hurwitz (the x̃2 filter is unstable)",
    "residual": "the solved gains do not satisfy eq. (46) or S R S = Q22 (ill-conditioned)",
    "boundary_layer": "an invalid boundary layer φ(t) (kind, rate or floor)",
    "robust_parameter": "an invalid robust-term parameter (ε ≤ 0, ρ < 0, Δt ≤ 0 ...)",
    "sampled_stability": "the optimal term alone is unstable at the control rate "
    "(Δt λmax(M2*⁻¹R⁻¹) ≥ 2), so no boundary layer is wide enough",
}

#: Residual of (46) (relative to max(1, ‖Q‖)) above which a solution is a bug, not roundoff.
RESIDUAL_BOUND = 1e-10


# --------------------------------------------------------------------------------------------
# small helpers


def _fro(A: FloatArray) -> float:
    return float(np.sqrt(np.sum(A * A)))


def _sym(A: FloatArray) -> FloatArray:
    return 0.5 * (A + A.T)


def _rel_asymmetry(A: FloatArray) -> float:
    """‖A − Aᵀ‖_F / ‖A‖_F (0 for the zero matrix)."""
    scale = _fro(A)
    return _fro(A - A.T) / scale if scale > 0.0 else 0.0


def _min_eig(A: FloatArray) -> float:
    return float(np.linalg.eigvalsh(_sym(A))[0])


def _is_pd(A: FloatArray) -> bool:
    """Cholesky test of a symmetric matrix (reads its lower triangle)."""
    try:
        np.linalg.cholesky(A)
    except np.linalg.LinAlgError:
        return False
    return True


def _geometric_mean_rinv(R: FloatArray, Q22: FloatArray) -> FloatArray:
    r"""The matrix geometric mean :math:`S = R^{-1} \# Q_{22}`, the SPD solution of S R S = Q22.

    With :math:`A \# B = A^{1/2} (A^{-1/2} B A^{-1/2})^{1/2} A^{1/2}` and :math:`A = R^{-1}`:
    :math:`S = R^{-1/2} (R^{1/2} Q_{22} R^{1/2})^{1/2} R^{-1/2}`; both square roots by
    ``scipy.linalg.eigh`` of symmetrised SPD matrices, the result symmetrised. Then
    :math:`S R S = R^{-1/2} C^{1/2} C^{1/2} R^{-1/2} = Q_{22}` with :math:`C = R^{1/2} Q_{22}
    R^{1/2}`. When R and Q22 commute, :math:`S = R^{-1/2} Q_{22}^{1/2}`.

    Args:
        R: ``(p, p)`` symmetric positive definite.
        Q22: ``(p, p)`` symmetric positive definite.

    Returns:
        ``(p, p)`` S, symmetric positive definite.
    """
    w, V = scipy.linalg.eigh(_sym(R))
    R_half = _sym((V * np.sqrt(w)) @ V.T)
    R_mhalf = _sym((V / np.sqrt(w)) @ V.T)
    wc, Vc = scipy.linalg.eigh(_sym(R_half @ Q22 @ R_half))
    C_half = _sym((Vc * np.sqrt(np.clip(wc, 0.0, None))) @ Vc.T)
    return _sym(R_mhalf @ C_half @ R_mhalf)


def _spd_inverse(A: FloatArray) -> FloatArray:
    """Inverse of an SPD matrix through its Cholesky factor, symmetrised."""
    factor = scipy.linalg.cho_factor(A, lower=True)
    return _sym(scipy.linalg.cho_solve(factor, np.eye(A.shape[0])))


def _finite_float(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InvalidGains("not_finite", f"{name} = {value!r} is not a number") from None
    if not math.isfinite(x):
        raise InvalidGains("not_finite", f"{name} = {x} is not finite; give a finite number")
    return x


def _as_float_array(name: str, value: Any) -> FloatArray:
    """``value`` as a float array, a ragged or non-numeric one refused (InvalidGains)."""
    if isinstance(value, str | bytes):
        raise InvalidGains("shape", f"{name} is a string; give a number, a list or a matrix")
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InvalidGains(
            "shape",
            f"{name} is not a number, a list of numbers or a matrix with rows of one length "
            f"({str(exc).split(';')[0][:120]}); give a square (p, p) matrix, a length-p list "
            "(its diagonal) or a number",
        ) from exc


def _square(name: str, A: ArrayLike, p: int | None = None) -> FloatArray:
    """A finite float ``(k, k)`` array (``(p, p)`` when p is given)."""
    arr = _as_float_array(name, A)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1] or (p is not None and arr.shape[0] != p):
        want = f"({p}, {p})" if p is not None else "square (k, k)"
        raise InvalidGains(
            "shape", f"{name} has shape {arr.shape}, expected {want}; pass a square matrix"
        )
    if arr.shape[0] == 0:
        raise InvalidGains("shape", f"{name} is empty; the reduced system needs p ≥ 1")
    if not np.all(np.isfinite(arr)):
        raise InvalidGains("not_finite", f"{name} contains NaN or inf; give finite entries")
    return arr


def _pd_or_raise(condition: str, name: str, A: FloatArray, tol: float, fix: str) -> FloatArray:
    """Check that A is symmetric (relative asymmetry ≤ tol) and positive definite."""
    asym = _rel_asymmetry(A)
    if asym > tol:
        raise InvalidGains(
            condition,
            f"{name} is not symmetric (relative asymmetry ‖A−Aᵀ‖/‖A‖ = {asym:.3g} > tol "
            f"{tol:.3g}); pass a symmetric {name}",
        )
    S = _sym(A)
    if not _is_pd(S):
        raise InvalidGains(
            condition,
            f"{name} is not positive definite (smallest eigenvalue {_min_eig(S):.6g} ≤ 0); {fix}",
        )
    return S


def _check_hurwitz(T12: FloatArray, alpha: float, what: str) -> None:
    """−T11⁻¹ T12 = −T12/α must be Hurwitz: every eigenvalue of T12/α has positive real part."""
    scaled = T12 / alpha
    if not np.all(np.isfinite(scaled)):
        raise InvalidGains(
            "not_finite",
            f"{what}/α overflows (α = {alpha:.3g}); give α and {what} of moderate size "
            "(the paper: α = 1, Γ = 5)",
        )
    eig = np.linalg.eigvals(scaled)
    worst = float(np.min(eig.real))
    if not worst > 0.0:
        raise InvalidGains(
            "Gamma_unstable",
            f"−T11⁻¹T12 = −{what}/α is not Hurwitz: an eigenvalue of {what}/α has real part "
            f"{worst:.6g} ≤ 0, so dx̃2/dt = −({what}/α) x̃2 + r/α diverges; choose {what} with "
            f"eigenvalues of positive real part (e.g. {what} = γ I, γ > 0)",
        )


# --------------------------------------------------------------------------------------------
# the gains


@dataclass(frozen=True, eq=False, repr=False)
class RiccatiGains:
    r"""A solution (T11, T12, K) of the algebraic Riccati equation (46) with its weights.

    Build it with :func:`solve_riccati` (from weights Q, R) or :func:`gains_from_paper` (from the
    paper's α, Γ, R⁻¹); both validate. The arrays are stored as read-only copies. Instances
    compare by identity (``eq=False``: numpy arrays have no single truth value).

    .. math::

        T_{11} = \alpha I,\quad T_{12} = \Gamma,\quad
        T = \begin{bmatrix} \alpha I & T_{12} \\ 0 & I \end{bmatrix} \quad (26)

    Attributes:
        alpha: The scale α > 0 of :math:`T_{11} = \alpha I` (dimensionless).
        T11: ``(p, p)``, :math:`\alpha I`.
        T12: ``(p, p)``, Γ, with :math:`T_{12}^\top R^{-1} T_{12} = Q_{22}` [1/s].
        K: ``(p, p)``, symmetric positive definite, :math:`K = \alpha R^{-1} T_{12} - Q_{12}`
            [N·m/rad]; the position part of the Lyapunov matrix (42).
        Q: ``(2p, 2p)``, the state weight of the cost (39), symmetric positive definite.
        R: ``(p, p)``, the torque weight of the cost (39), symmetric positive definite.
        Rinv: ``(p, p)``, :math:`R^{-1}`, the gain of the optimal term (53) [N·m·s/rad].
    """

    alpha: float
    T11: FloatArray
    T12: FloatArray
    K: FloatArray
    Q: FloatArray
    R: FloatArray
    Rinv: FloatArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "alpha", float(self.alpha))
        p = np.shape(self.T11)[0] if np.ndim(self.T11) == 2 else -1
        shapes = {"T11": (p, p), "T12": (p, p), "K": (p, p), "R": (p, p), "Rinv": (p, p)}
        shapes["Q"] = (2 * p, 2 * p)
        for name, shape in shapes.items():
            arr = np.array(getattr(self, name), dtype=float)
            if p < 1 or arr.shape != shape:
                raise InvalidGains(
                    "shape", f"RiccatiGains.{name} has shape {arr.shape}, expected {shape}"
                )
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    def __repr__(self) -> str:
        def span(A: FloatArray) -> str:
            w = np.linalg.eigvals(A).real
            lo, hi = float(w.min()), float(w.max())
            return f"{lo:.3g}" if math.isclose(lo, hi, rel_tol=1e-9) else f"{lo:.3g}..{hi:.3g}"

        return (
            f"RiccatiGains(p = {self.p}, alpha = {self.alpha:g}, eig T12 = {span(self.T12)}, "
            f"eig Rinv = {span(self.Rinv)}, eig K = {span(self.K)})"
        )

    @property
    def p(self) -> int:
        """Number of position coordinates p = n − m."""
        return int(self.T11.shape[0])

    @property
    def Gamma(self) -> FloatArray:
        """The paper's Γ = T12, ``(p, p)`` [1/s]."""
        return self.T12

    @property
    def T(self) -> FloatArray:
        """Johansson's transformation (26), ``(2p, 2p)``: ``[[T11, T12], [0, I]]``."""
        p = self.p
        T = np.zeros((2 * p, 2 * p))
        T[:p, :p] = self.T11
        T[:p, p:] = self.T12
        T[p:, p:] = np.eye(p)
        return T

    def filtered_error(self, xt_dot: FloatArray, xt: FloatArray) -> FloatArray:
        r"""The filtered tracking error r (eq. 25).

        .. math::

            r = T_{11} \dot{\tilde x}_2 + T_{12} \tilde x_2
              = \alpha \dot{\tilde x}_2 + \Gamma \tilde x_2 \quad (25)

        Args:
            xt_dot: ``(p,)`` velocity error :math:`\dot x_2 - \dot x_2^d` [rad/s].
            xt: ``(p,)`` position error :math:`x_2 - x_2^d` [rad].

        Returns:
            ``(p,)`` r [rad/s].
        """
        out = np.empty(self.p)
        filtered_error_into(
            self.alpha,
            self.T12,
            np.ascontiguousarray(xt_dot, float),
            np.ascontiguousarray(xt, float),
            out,
        )
        return out

    def lyapunov_matrix(self, M2: FloatArray) -> FloatArray:
        r"""The Lyapunov matrix P of eq. (42) at reduced inertia M2.

        .. math::

            P = T^\top \begin{bmatrix} M_2^* & 0 \\ 0 & K \end{bmatrix} T \quad (42)

        Args:
            M2: ``(p, p)`` reduced inertia :math:`M_2^*(x_2)` [kg·m²].

        Returns:
            ``(2p, 2p)`` P.
        """
        p = self.p
        D = np.zeros((2 * p, 2 * p))
        D[:p, :p] = M2
        D[p:, p:] = self.K
        T = self.T
        return T.T @ D @ T

    def lyapunov(self, e: FloatArray, M2: FloatArray) -> float:
        r"""The Lyapunov function V of Theorems 1–2 (P from eq. 42).

        .. math::

            V = \tfrac12 e^\top P e
              = \tfrac12 r^\top M_2^* r + \tfrac12 \tilde x_2^\top K \tilde x_2

        Args:
            e: ``(2p,)`` error :math:`[\dot{\tilde x}_2; \tilde x_2]` (eq. 23).
            M2: ``(p, p)`` reduced inertia :math:`M_2^*(x_2)` [kg·m²].

        Returns:
            V [J].
        """
        p = self.p
        xt = np.ascontiguousarray(e[p:], float)
        r = self.filtered_error(e[:p], xt)
        return float(lyapunov_value(np.ascontiguousarray(M2, float), self.K, r, xt))

    def residual(self) -> float:
        r"""Relative residual of the algebraic Riccati equation (46).

        .. math::

            \frac{\left\| \begin{bmatrix} 0 & K \\ K & 0 \end{bmatrix} + Q
            - T^\top B R^{-1} B^\top T \right\|_F}{\max(1, \|Q\|_F)} \quad (46)

        Returns:
            The residual (dimensionless); ≈ 1e-16 for a correct solution.
        """
        p = self.p
        BT = np.hstack([self.T11, self.T12])  # Bᵀ T, (p, 2p)
        lhs = self.Q - BT.T @ self.Rinv @ BT
        lhs[:p, p:] += self.K
        lhs[p:, :p] += self.K
        return _fro(lhs) / max(1.0, _fro(self.Q))


def optimal_term(gains: RiccatiGains, r: FloatArray) -> FloatArray:
    r"""The optimal term τ21 of eq. (53).

    .. math::

        \tau_{21}^* = -R^{-1} B^\top T e = -R^{-1} r \quad (53)

    Args:
        gains: The Riccati gains (only ``Rinv`` is used).
        r: ``(p,)`` filtered error (eq. 25) [rad/s].

    Returns:
        ``(p,)`` τ21 [N·m], to be applied through :math:`T_{11}^{-1}` in the motion law (36).
    """
    out = np.empty(gains.p)
    optimal_term_into(gains.Rinv, np.ascontiguousarray(r, float), out)
    return out


@njit(cache=True, inline="always", error_model="numpy")
def filtered_error_into(alpha, T12, xt_dot, xt, out):
    r"""The filtered error (25) into ``out`` (p,): :math:`r = \alpha\dot{\tilde x}_2 +
    T_{12}\tilde x_2` [rad/s]."""
    p = xt.shape[0]
    for i in range(p):
        acc = alpha * xt_dot[i]
        for j in range(p):
            acc += T12[i, j] * xt[j]
        out[i] = acc


@njit(cache=True, inline="always", error_model="numpy")
def optimal_term_into(Rinv, r, out):
    r"""The optimal term (53) into ``out`` (p,): :math:`\tau_{21} = -R^{-1} r` [N m]."""
    p = r.shape[0]
    for i in range(p):
        acc = 0.0
        for j in range(p):
            acc += Rinv[i, j] * r[j]
        out[i] = -acc


@njit(cache=True, inline="always", error_model="numpy")
def lyapunov_value(M2, K, r, xt):
    r"""The Lyapunov function (42): :math:`V = \tfrac12 r^\top M_2^* r + \tfrac12
    \tilde x_2^\top K \tilde x_2` [J]."""
    p = r.shape[0]
    a = 0.0
    b = 0.0
    for i in range(p):
        for j in range(p):
            a += r[i] * M2[i, j] * r[j]
            b += xt[i] * K[i, j] * xt[j]
    return 0.5 * a + 0.5 * b


# --------------------------------------------------------------------------------------------
# solutions


def _verify_residual(gains: RiccatiGains, accounted: float) -> None:
    """Raise unless the residual of (46) is within roundoff of what the tolerances allowed."""
    res = gains.residual()
    bound = RESIDUAL_BOUND + accounted
    if not res <= bound:
        cond_r = float(np.linalg.cond(gains.R))
        cond_q = float(np.linalg.cond(gains.Q))
        raise InvalidGains(
            "residual",
            f"the solved gains leave a residual {res:.3g} of eq. (46) (> {bound:.3g}); the "
            f"weights are too ill-conditioned (cond R = {cond_r:.3g}, cond Q = {cond_q:.3g}); "
            f"rescale R and Q to comparable magnitudes",
        )


def solve_riccati(Q: ArrayLike, R: ArrayLike, *, tol: float = 1e-9) -> RiccatiGains:
    r"""Solve the algebraic Riccati equation (46) with T11 = αI, for any admissible (Q, R).

    With :math:`T_{11} = \alpha I` the blocks of (46) read

    .. math::

        Q_{11} = \alpha^2 R^{-1}, \qquad T_{12}^\top R^{-1} T_{12} = Q_{22}, \qquad
        K = \alpha R^{-1} T_{12} - Q_{12} = K^\top \succ 0.

    *Symmetric* :math:`Q_{12}` (the usual case; ``Q12 = 0`` included): with the matrix geometric
    mean :math:`S = R^{-1} \# Q_{22}`, the SPD solution of :math:`S R S = Q_{22}`,

    .. math::

        T_{12} = R S, \qquad K = \alpha S - Q_{12},

    so :math:`T_{12}^\top R^{-1} T_{12} = S R S = Q_{22}` and K is symmetric for any SPD R and
    Q22, commuting or not. When R and Q22 commute, :math:`S = R^{-1/2} Q_{22}^{1/2}` and
    :math:`T_{12} = R^{1/2} Q_{22}^{1/2}` (Johansson's formula, the previous one of this
    function). Q12 carrying a skew part :math:`W` (what :func:`gains_from_paper` writes for a
    non-symmetric :math:`R^{-1}\Gamma`): (46) is then the algebraic Riccati equation of the
    first-order LQ problem :math:`\dot{\tilde x}_2 = v`, cost
    :math:`\int [v; \tilde x_2]^\top Q\, [v; \tilde x_2]\, dt` — whose stationarity condition is
    :math:`(K + Q_{12})^\top Q_{11}^{-1} (K + Q_{12}) = Q_{22}`, with optimal feedback
    :math:`v = -(T_{12}/\alpha)\tilde x_2` — solved for its stabilising K by
    ``scipy.linalg.solve_continuous_are`` (A = 0, B = I, Q22, R_LQ = Q11, S = Q12ᵀ); then
    :math:`T_{12} = R (K + Q_{12})/\alpha`. For a symmetric Q12 both give the same K.

    Existence and uniqueness: the LQ problem has a jointly positive definite weight Q and a
    controllable plant, so its stabilising solution exists and is positive definite. Any
    solution with K ≻ 0 and Q ≻ 0 is that one: for symmetric K,
    :math:`Q \succ 0 \iff 2\alpha\,\mathrm{sym}(T_{12}^\top K) - K R K \succ 0` (Schur
    complement), so :math:`T_{12}^\top K + K T_{12} \succ 0` and, with K ≻ 0, −T12 is Hurwitz
    (Lyapunov) — the stabilising solution. Hence (Q, R) is refused only for lack of a solution:

    - ``R_not_pd``: R not symmetric positive definite;
    - ``Q_not_pd``: Q not symmetric, or Q11 or Q22 not positive definite, or Q not positive
      definite (Q12 too large);
    - ``Q11_not_proportional_to_Rinv``: Q11 ≠ α² R⁻¹ for every α > 0 (relative ``tol``);
    - ``K_not_spd``: K = α S − Q12 not positive definite. Tested before Q ≻ 0, which implies
      it, because its message points at the cause (Q12 too large); such a Q is never PD.
    - ``Gamma_unstable``: −T12/α not Hurwitz. Kept as a guard, it cannot fail here: for the
      geometric mean, :math:`T_{12}/\alpha = R S/\alpha` is similar to the SPD matrix
      :math:`R^{1/2} S R^{1/2}/\alpha`, so its eigenvalues are real and positive; the
      Riccati solver returns the stabilising solution, −T12/α Hurwitz by construction.
    - ``residual``: S R S = Q22 or (46) off by more than 1e-10 (relative to max(1, ‖Q‖),
      plus what ``tol`` allowed): weights too ill-conditioned for double precision.

    Args:
        Q: ``(2p, 2p)`` state weight ``[[Q11, Q12], [Q12ᵀ, Q22]]`` of the cost (39),
            symmetric positive definite.
        R: ``(p, p)`` torque weight of the cost (39), symmetric positive definite.
        tol: Relative tolerance of the symmetry and proportionality tests; a skew part of
            Q12 with ‖W‖_F ≤ tol ‖Q‖_F is treated as roundoff and dropped.

    Returns:
        The validated :class:`RiccatiGains`.

    Raises:
        InvalidGains: When a condition fails (``condition`` names it).
    """
    tol = _finite_float("tol", tol)
    R_ = _square("R", R)
    p = R_.shape[0]
    Q_ = _square("Q", Q)
    if Q_.shape[0] != 2 * p:
        raise InvalidGains(
            "shape", f"Q has shape {Q_.shape} but R is {p}×{p}; Q must be {2 * p}×{2 * p}"
        )
    R_ = _pd_or_raise("R_not_pd", "R", R_, tol, "choose R symmetric positive definite")
    if _rel_asymmetry(Q_) > tol:
        raise InvalidGains(
            "Q_not_pd",
            f"Q is not symmetric (relative asymmetry {_rel_asymmetry(Q_):.3g} > tol {tol:.3g}); "
            f"the lower-left block must be Q12ᵀ",
        )
    Q_ = _sym(Q_)
    Q11, Q12, Q22 = Q_[:p, :p], Q_[:p, p:], Q_[p:, p:]
    Rinv = _spd_inverse(R_)

    # Q11 = α² R⁻¹ (least-squares α², then the relative mismatch)
    alpha2 = float(np.sum(Q11 * Rinv) / np.sum(Rinv * Rinv))
    D11 = Q11 - alpha2 * Rinv
    q11_norm = _fro(Q11)
    mismatch = _fro(D11) / q11_norm if q11_norm > 0.0 else math.inf
    if not alpha2 > 0.0:
        raise InvalidGains(
            "Q_not_pd",
            f"Q11 is not positive definite (its best fit Q11 ≈ α² R⁻¹ has α² = {alpha2:.6g} ≤ 0);"
            f" choose Q11 = α² R⁻¹ with α > 0",
        )
    if mismatch > tol:
        raise InvalidGains(
            "Q11_not_proportional_to_Rinv",
            f"Q11 is not proportional to R⁻¹ (relative mismatch ‖Q11 − α²R⁻¹‖/‖Q11‖ = "
            f"{mismatch:.3g} > tol {tol:.3g} at the best α² = {alpha2:.6g}); T11 = αI requires "
            f"Q11 = α² R⁻¹: set Q11 = α² R⁻¹ for your α (or R = α² Q11⁻¹)",
        )
    alpha = math.sqrt(alpha2)
    if not _is_pd(Q22):
        raise InvalidGains(
            "Q_not_pd",
            f"the block Q22 of Q is not positive definite (smallest eigenvalue "
            f"{_min_eig(Q22):.6g} ≤ 0); choose Q22 symmetric positive definite",
        )

    W = 0.5 * (Q12 - Q12.T)  # the skew part of Q12
    dropped = 0.0  # the part of Q12 ignored as roundoff
    if _fro(W) <= tol * _fro(Q_):
        S = _geometric_mean_rinv(R_, Q22)
        srs = _fro(S @ R_ @ S - Q22) / _fro(Q22)
        if not srs <= RESIDUAL_BOUND:
            raise InvalidGains(
                "residual",
                f"the geometric mean S = R⁻¹ # Q22 leaves a residual {srs:.3g} of S R S = Q22 "
                f"(> {RESIDUAL_BOUND:.3g}); R and Q22 are too ill-conditioned (cond R = "
                f"{np.linalg.cond(R_):.3g}, cond Q22 = {np.linalg.cond(Q22):.3g}); rescale them",
            )
        T12 = R_ @ S
        K = _sym(alpha * S - _sym(Q12))
        dropped = _fro(W)
        remedy = "Q12 = 0 gives K = α S, S = R⁻¹ # Q22"
    else:
        if not _is_pd(Q_):
            raise InvalidGains(
                "Q_not_pd",
                f"Q is not positive definite (smallest eigenvalue {_min_eig(Q_):.6g} ≤ 0): Q12 "
                f"is too large for Q11 and Q22; shrink Q12 in magnitude",
            )
        try:
            K = scipy.linalg.solve_continuous_are(
                np.zeros((p, p)), np.eye(p), Q22, alpha2 * Rinv, s=Q12.T
            )
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise InvalidGains(
                "residual",
                f"the Riccati solver found no stabilising solution for Q12 with a skew part "
                f"({exc}); the weights are too ill-conditioned (cond R = "
                f"{np.linalg.cond(R_):.3g}, cond Q = {np.linalg.cond(Q_):.3g}); rescale them",
            ) from exc
        K = _sym(K)
        T12 = R_ @ (K + Q12) / alpha
        remedy = "shrink Q12"
    if not _is_pd(K):
        raise InvalidGains(
            "K_not_spd",
            f"K = α R⁻¹T12 − Q12 is not positive definite (smallest eigenvalue "
            f"{_min_eig(K):.6g} ≤ 0): Q12 is too large; reduce Q12 ({remedy})",
        )
    if not _is_pd(Q_):
        raise InvalidGains(
            "Q_not_pd",
            f"Q is not positive definite (smallest eigenvalue {_min_eig(Q_):.6g} ≤ 0) although "
            f"Q11, Q22 and K are: Q12 makes K = α R⁻¹T12 − Q12 too large (Q ≻ 0 needs "
            f"2α sym(T12ᵀK) − K R K ≻ 0); shrink Q12 in magnitude",
        )
    _check_hurwitz(T12, alpha, "T12")

    gains = RiccatiGains(alpha=alpha, T11=alpha * np.eye(p), T12=T12, K=K, Q=Q_, R=R_, Rinv=Rinv)
    # The tolerances allowed D11 (Q11 ≠ α²R⁻¹ within tol) and a skew part of Q12 dropped as
    # roundoff; the residual may contain exactly these, plus roundoff.
    accounted = math.sqrt(_fro(D11) ** 2 + 2.0 * dropped**2) / max(1.0, _fro(Q_))
    _verify_residual(gains, accounted)
    return gains


def _infer_p(p: int | None, **arrays: Any) -> int:
    sizes = {}
    for name, value in arrays.items():
        if value is None:
            continue
        shape = _as_float_array(name, value).shape
        if len(shape) in (1, 2):
            sizes[name] = shape[0]
    found = set(sizes.values())
    if p is not None:
        found.add(int(p))
    if len(found) > 1:
        listed = ", ".join(f"{n} has p = {s}" for n, s in sizes.items())
        given = f", p = {p} given" if p is not None else ""
        raise InvalidGains(
            "shape", f"inconsistent sizes ({listed}{given}); give arrays of one size p"
        )
    size = found.pop() if found else 1
    if size < 1:
        raise InvalidGains("shape", f"p = {size}; the reduced system needs p ≥ 1")
    return int(size)


def _broadcast(name: str, value: ArrayLike, p: int) -> FloatArray:
    """Scalar → value·I, 1-D → diag(value), 2-D → as is; finite, ``(p, p)``."""
    arr = _as_float_array(name, value)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(p)
    elif arr.ndim == 1:
        arr = np.diag(arr)
    return _square(name, arr, p)


def gains_from_paper(
    alpha: float,
    Gamma: ArrayLike,
    Rinv: ArrayLike,
    K: ArrayLike | None = None,
    *,
    p: int | None = None,
    tol: float = 1e-9,
) -> RiccatiGains:
    r"""Gains from the paper's parametrisation T11 = αI, T12 = Γ, R⁻¹ (eqs. 25–26, 53).

    The weights these imply through (46) are

    .. math::

        Q_{11} = \alpha^2 R^{-1}, \qquad Q_{22} = \Gamma^\top R^{-1} \Gamma, \qquad
        Q_{12} = \alpha R^{-1} \Gamma - K,

    with K defaulting to the symmetric part of :math:`\alpha R^{-1}\Gamma` (so Q12 = 0 when
    :math:`R^{-1}\Gamma` is symmetric). The paper's α = 1, Γ = 5, R⁻¹ = 20 give K = 100 and
    Q = diag(20, 500). Checks: α > 0; R⁻¹ ≻ 0; −Γ/α Hurwitz; K symmetric ≻ 0; Q ≻ 0;
    residual of (46).

    Args:
        alpha: α > 0, the scale of :math:`T_{11} = \alpha I` (dimensionless).
        Gamma: Γ = T12 [1/s]: a scalar (Γ·I), a length-p vector (diagonal) or ``(p, p)``.
        Rinv: :math:`R^{-1}` [N·m·s/rad], same forms as ``Gamma``; symmetric positive definite.
        K: Optional K [N·m/rad], same forms; symmetric positive definite.
        p: Number of position coordinates, needed only when every argument is a scalar and
            p > 1 (it is inferred from array arguments, which must agree).
        tol: Relative tolerance of the symmetry test of K.

    Returns:
        The validated :class:`RiccatiGains`.

    Raises:
        InvalidGains: When a condition fails (``condition`` names it).
    """
    tol = _finite_float("tol", tol)
    a = _finite_float("alpha", alpha)
    if not a > 0.0:
        raise InvalidGains(
            "alpha_not_positive", f"alpha = {a:.6g} ≤ 0; T11 = αI needs α > 0 (the paper: α = 1)"
        )
    if not (math.isfinite(1.0 / a) and 0.0 < a * a < math.inf):
        raise InvalidGains(
            "alpha_not_positive",
            f"alpha = {a:.6g} is too {'small' if a < 1.0 else 'large'}: Γ/α and α² R⁻¹ overflow "
            "or vanish in floating point; give α of moderate size (the paper: α = 1)",
        )
    size = _infer_p(p, Gamma=Gamma, Rinv=Rinv, K=K)
    G = _broadcast("Gamma", Gamma, size)
    Ri = _broadcast("Rinv", Rinv, size)
    Ri = _pd_or_raise("R_not_pd", "Rinv", Ri, tol, "choose R⁻¹ symmetric positive definite")
    R_ = _spd_inverse(Ri)
    _check_hurwitz(G, a, "Gamma")

    A = a * (Ri @ G)  # α R⁻¹ Γ = T11ᵀ R⁻¹ T12
    if K is None:
        K_ = _sym(A)
    else:
        K_ = _broadcast("K", K, size)
        asym = _rel_asymmetry(K_)
        if asym > tol:
            raise InvalidGains(
                "K_not_symmetric",
                f"K is not symmetric (relative asymmetry {asym:.3g} > tol {tol:.3g}); "
                f"pass a symmetric K (or None for the symmetric part of α R⁻¹Γ)",
            )
        K_ = _sym(K_)
    if not _is_pd(K_):
        if K is None:
            fix = (
                "this is the default K = sym(α R⁻¹Γ): R⁻¹ and Γ are too far from commuting; "
                "give K (symmetric ≻ 0) or choose Γ = γ I"
            )
        else:
            fix = "choose K ≻ 0, or drop K for the default sym(α R⁻¹Γ)"
        raise InvalidGains(
            "K_not_spd",
            f"K is not positive definite (smallest eigenvalue {_min_eig(K_):.6g} ≤ 0); {fix}",
        )
    Q_ = np.empty((2 * size, 2 * size))
    Q_[:size, :size] = a * a * Ri
    Q_[:size, size:] = A - K_
    Q_[size:, :size] = (A - K_).T
    Q_[size:, size:] = _sym(G.T @ Ri @ G)
    if not _is_pd(Q_):
        raise InvalidGains(
            "Q_not_pd",
            f"the implied weight Q = [[α²R⁻¹, αR⁻¹Γ − K], [·ᵀ, ΓᵀR⁻¹Γ]] is not positive "
            f"definite (smallest eigenvalue {_min_eig(Q_):.6g} ≤ 0); bring K closer to "
            f"sym(α R⁻¹Γ) (Q ≻ 0 needs 2α sym(ΓᵀK) − K R K ≻ 0)",
        )
    gains = RiccatiGains(alpha=a, T11=a * np.eye(size), T12=G, K=K_, Q=Q_, R=R_, Rinv=Ri)
    _verify_residual(gains, 0.0)
    return gains
