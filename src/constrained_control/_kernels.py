"""Numba kernels of the fused control-loop fast path.

Used by :mod:`.control.fast` and :mod:`.simulation.fast_plant`.

Everything between two Pinocchio calls of a controller step or a plant evaluation is one
kernel call. The kernels take two packed arrays besides their inputs:

- ``ip`` (int64): sizes, flags and offsets (the ``I_*`` indices below);
- ``ws`` (float64): the constant parameters (gains, reference, surfaces ...) followed by the
  work space (every intermediate and output), at offsets in ``ip``.

A surface is a kind code (``KIND_*``) and 12 floats (see :func:`surface_params` in
``control/fast.py``); its rows are the signed distances of :mod:`constrained_control.constraint`
with the same formulas. Status codes returned: 0 ok, 1 non-finite state, 2 singular partition
(cond in ``ws[S_COND]``), 3 invalid ρ (in ``ws[S_RHO]``), 4 frame on a surface's axis / centre
(the frame index in ``ws[S_FRAME]``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

KIND_PLANE, KIND_SPHERE, KIND_CYLINDER, KIND_CIRCLE, KIND_LINE, KIND_POINT = 0, 1, 2, 3, 4, 5
NSURF = 12  # floats per surface

# ip header
I_N, I_M, I_P, I_K, I_MOTION, I_BOUND, I_ROBUST, I_NTH = 0, 1, 2, 3, 4, 5, 6, 7
I_OF, I_OP, I_OKIND, I_OROWS = 8, 9, 10, 11
# prm offsets (in ip)
I_ALPHA, I_RINV, I_T12, I_GA, I_K2, I_MSTART, I_MAMP, I_MPHASE = 12, 13, 14, 15, 16, 17, 18, 19
I_OMEGA, I_KLAM, I_DT, I_THETA, I_MARGIN, I_DBAR, I_SURF, I_EPS = 20, 21, 22, 23, 24, 25, 26, 27
I_K1B, I_K2B = 28, 29
# ws offsets (in ip)
W_PHI, W_J, W_JDOT, W_J1INV, W_T2, W_DT2, W_M2, W_C2, W_G1 = 30, 31, 32, 33, 34, 35, 36, 37, 38
W_U2, W_TAU21, W_R, W_XT, W_X2D, W_XD2D, W_XDD2D, W_VD, W_AD = 39, 40, 41, 42, 43, 44, 45, 46, 47
W_QD, W_QDDC, W_SCAL, W_JN, W_PHIN, W_INERT, W_TAU, W_GAM, W_TOT = (
    48,
    49,
    50,
    51,
    52,
    53,
    54,
    55,
    56,
)
W_MT2, W_CT, W_JN1, W_SH, W_J1, W_JDT2, W_P4, W_B, W_MFF = 57, 58, 59, 60, 61, 62, 63, 64, 65
IP_HEADER = 72
#: scratch floats of _constraint (h 3, N 9, H 9, radial 8)
NSH = 29
# scalars in ws[ip[W_SCAL] + ...]
S_V, S_COND, S_RHO, S_FRAME, S_TANG = 0, 1, 2, 3, 4
NSCAL = 8

MODE_TERMS, MODE_PLANT, MODE_DRIFT, MODE_PHI_J, MODE_PHI = 0, 1, 2, 3, 4


@njit(cache=True, error_model="numpy", inline="always")
def _radial(sp, x, y, z, b0, b1, b2, out):
    """Radial distance about the axis (sp[3:6]) through sp[0:3]; see constraint._radial.

    out[0] = axial distance, out[1] = ρ, out[2:5] = u, out[5:8] = (∇²ρ) ṗ.
    Returns False on the axis.
    """
    a0, a1, a2 = sp[3], sp[4], sp[5]
    d0, d1, d2 = x - sp[0], y - sp[1], z - sp[2]
    da = a0 * d0 + a1 * d1 + a2 * d2
    w0, w1, w2 = d0 - a0 * da, d1 - a1 * da, d2 - a2 * da
    rho = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if rho < 1e-9:
        return False
    u0, u1, u2 = w0 / rho, w1 / rho, w2 / rho
    pa = a0 * b0 + a1 * b1 + a2 * b2
    s = u0 * b0 + u1 * b1 + u2 * b2
    out[0] = da
    out[1] = rho
    out[2], out[3], out[4] = u0, u1, u2
    out[5] = (b0 - a0 * pa - u0 * s) / rho
    out[6] = (b1 - a1 * pa - u1 * s) / rho
    out[7] = (b2 - a2 * pa - u2 * s) / rho
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _surface(kind, sp, x, y, z, b0, b1, b2, h, N, H, tmp):
    """Rows of one surface at p = (x, y, z) moving at ṗ = (b0, b1, b2): h, N = ∇hᵀ, H = (∇²h ṗ)ᵀ
    (N and H row-major 3 × 3 in 9 floats).

    Returns (rows, linear, ok).
    """
    for i in range(9):
        N[i] = 0.0
        H[i] = 0.0
    if kind == KIND_PLANE:
        h[0] = sp[3] * (x - sp[0]) + sp[4] * (y - sp[1]) + sp[5] * (z - sp[2])
        N[0], N[1], N[2] = sp[3], sp[4], sp[5]
        return 1, True, True
    if kind == KIND_SPHERE:
        d0, d1, d2 = x - sp[0], y - sp[1], z - sp[2]
        rho = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if rho < 1e-9:
            return 1, False, False
        u0, u1, u2 = d0 / rho, d1 / rho, d2 / rho
        s = u0 * b0 + u1 * b1 + u2 * b2
        h[0] = rho - sp[3]
        N[0], N[1], N[2] = u0, u1, u2
        H[0] = (b0 - u0 * s) / rho
        H[1] = (b1 - u1 * s) / rho
        H[2] = (b2 - u2 * s) / rho
        return 1, False, True
    if kind in (KIND_CYLINDER, KIND_CIRCLE):
        if not _radial(sp, x, y, z, b0, b1, b2, tmp):
            return 1, False, False
        r = 0
        if kind == KIND_CIRCLE:
            h[0] = tmp[0]
            N[0], N[1], N[2] = sp[3], sp[4], sp[5]
            r = 1
        h[r] = tmp[1] - sp[6]
        N[3 * r + 0], N[3 * r + 1], N[3 * r + 2] = tmp[2], tmp[3], tmp[4]
        H[3 * r + 0], H[3 * r + 1], H[3 * r + 2] = tmp[5], tmp[6], tmp[7]
        return r + 1, False, True
    if kind == KIND_LINE:
        d0, d1, d2 = x - sp[0], y - sp[1], z - sp[2]
        for i in range(2):
            e0, e1, e2 = sp[3 + 3 * i], sp[4 + 3 * i], sp[5 + 3 * i]
            h[i] = e0 * d0 + e1 * d1 + e2 * d2
            N[3 * i + 0], N[3 * i + 1], N[3 * i + 2] = e0, e1, e2
        return 2, True, True
    # point
    h[0], h[1], h[2] = x - sp[0], y - sp[1], z - sp[2]
    N[0], N[4], N[8] = 1.0, 1.0, 1.0
    return 3, True, True


@njit(cache=True, error_model="numpy", inline="always")
def _constraint(mode, P, JF, DJF, A0, PD, v, prm, ip, phi, J, Jdot, gamma):
    """Stack the rows of all frames. Returns -1 when fine, else the index of the failing frame.

    mode: MODE_TERMS (Φ, J, J̇ with ṗ = Jp v), MODE_PLANT (Φ, J, γ = N a0 + H ṗ, ṗ = Jp v),
    MODE_DRIFT (γ with ṗ = PD), MODE_PHI_J (Φ, J at ṗ = 0), MODE_PHI (Φ only).
    """
    n = ip[I_N]
    k = ip[I_K]
    o = ip[W_SH]
    h = prm[o : o + 3]
    N = prm[o + 3 : o + 12]
    H = prm[o + 12 : o + 21]
    tmp = prm[o + 21 : o + 29]
    row = 0
    for c in range(k):
        kind = ip[ip[I_OKIND] + c]
        o = ip[I_SURF]
        x, y, z = P[3 * c], P[3 * c + 1], P[3 * c + 2]
        b0 = b1 = b2 = 0.0
        if mode == MODE_DRIFT:
            b0, b1, b2 = PD[3 * c], PD[3 * c + 1], PD[3 * c + 2]
        elif mode in (MODE_TERMS, MODE_PLANT):
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            for j in range(n):
                s0 += JF[6 * c, j] * v[j]
                s1 += JF[6 * c + 1, j] * v[j]
                s2 += JF[6 * c + 2, j] * v[j]
            b0, b1, b2 = s0, s1, s2
        rows, linear, ok = _surface(
            kind, prm[o + NSURF * c : o + NSURF * (c + 1)], x, y, z, b0, b1, b2, h, N, H, tmp
        )
        if not ok:
            return c
        for i in range(rows):
            rr = row + i
            if mode != MODE_DRIFT:
                phi[rr] = h[i]
            if mode != MODE_DRIFT and mode != MODE_PHI:
                for j in range(n):
                    J[rr, j] = (
                        N[3 * i + 0] * JF[6 * c, j]
                        + N[3 * i + 1] * JF[6 * c + 1, j]
                        + N[3 * i + 2] * JF[6 * c + 2, j]
                    )
            if mode == MODE_TERMS:
                for j in range(n):
                    val = (
                        N[3 * i + 0] * DJF[6 * c, j]
                        + N[3 * i + 1] * DJF[6 * c + 1, j]
                        + N[3 * i + 2] * DJF[6 * c + 2, j]
                    )
                    if not linear:
                        val += (
                            H[3 * i + 0] * JF[6 * c, j]
                            + H[3 * i + 1] * JF[6 * c + 1, j]
                            + H[3 * i + 2] * JF[6 * c + 2, j]
                        )
                    Jdot[rr, j] = val
            elif mode in (MODE_PLANT, MODE_DRIFT):
                g = (
                    N[3 * i + 0] * A0[3 * c]
                    + N[3 * i + 1] * A0[3 * c + 1]
                    + N[3 * i + 2] * A0[3 * c + 2]
                )
                if not linear:
                    g += H[3 * i + 0] * b0 + H[3 * i + 1] * b1 + H[3 * i + 2] * b2
                gamma[rr] = g
        row += rows
    return -1


@njit(cache=True, error_model="numpy")
def _invert(A, out):
    """out = A⁻¹ (the closed forms of reduced.invert_small for sizes 1–3). False when singular."""
    n = A.shape[0]
    if n == 1:
        if A[0, 0] == 0.0:
            return False
        out[0, 0] = 1.0 / A[0, 0]
        return True
    if n == 2:
        a, b, c, d = A[0, 0], A[0, 1], A[1, 0], A[1, 1]
        det = a * d - b * c
        if det == 0.0:
            return False
        out[0, 0], out[0, 1], out[1, 0], out[1, 1] = d / det, -b / det, -c / det, a / det
        return True
    if n == 3:
        cof = np.empty((3, 3))
        for i in range(3):
            r1 = A[(i + 1) % 3]
            r2 = A[(i + 2) % 3]
            cof[i, 0] = r1[1] * r2[2] - r1[2] * r2[1]
            cof[i, 1] = r1[2] * r2[0] - r1[0] * r2[2]
            cof[i, 2] = r1[0] * r2[1] - r1[1] * r2[0]
        det = A[0, 0] * cof[0, 0] + A[0, 1] * cof[0, 1] + A[0, 2] * cof[0, 2]
        if det == 0.0:
            return False
        for i in range(3):
            for j in range(3):
                out[i, j] = cof[j, i] / det
        return True
    # Gauss–Jordan with partial pivoting
    W = A.copy()
    for i in range(n):
        for j in range(n):
            out[i, j] = 1.0 if i == j else 0.0
    for col in range(n):
        piv = col
        best = abs(W[col, col])
        for r in range(col + 1, n):
            if abs(W[r, col]) > best:
                best = abs(W[r, col])
                piv = r
        if best == 0.0:
            return False
        if piv != col:
            for j in range(n):
                W[col, j], W[piv, j] = W[piv, j], W[col, j]
                out[col, j], out[piv, j] = out[piv, j], out[col, j]
        d = W[col, col]
        for j in range(n):
            W[col, j] /= d
            out[col, j] /= d
        for r in range(n):
            if r != col:
                f = W[r, col]
                if f != 0.0:
                    for j in range(n):
                        W[r, j] -= f * W[col, j]
                        out[r, j] -= f * out[col, j]
    return True


@njit(cache=True, error_model="numpy")
def _mat(ws, ip, key, rows, cols):
    o = ip[key]
    return ws[o : o + rows * cols].reshape((rows, cols))


@njit(cache=True, error_model="numpy")
def _vec(ws, ip, key, size):
    o = ip[key]
    return ws[o : o + size]


@njit(cache=True, error_model="numpy")
def _partition_inverse(J, fi, m, J1inv, J1):
    """J1 = J[:, f] and its inverse into J1inv.

    Returns the conditioning ‖J‖_F ‖J1⁻¹‖_F (inf when J1 is singular).
    """
    for i in range(m):
        for j in range(m):
            J1[i, j] = J[i, fi[j]]
    if not _invert(J1, J1inv):
        return math.inf
    sj = 0.0
    for i in range(J.shape[0]):
        for j in range(J.shape[1]):
            sj += J[i, j] * J[i, j]
    si = 0.0
    for i in range(m):
        for j in range(m):
            si += J1inv[i, j] * J1inv[i, j]
    return math.sqrt(sj * si)


@njit(cache=True, error_model="numpy")
def controller_terms(t, q, v, P, JF, DJF, M, C, G, ip, ws):
    """Kernel A: reduced terms, errors, r, τ21, the motion law without τ22, V, v_d, T2 ẍ2d
    (the desired acceleration without its γ_d part), the first-order guess of Ω(x2d)."""
    prm = ws
    n, m, p = ip[I_N], ip[I_M], ip[I_P]
    fi = ip[ip[I_OF] : ip[I_OF] + m]
    pi = ip[ip[I_OP] : ip[I_OP] + p]
    sc = _vec(ws, ip, W_SCAL, NSCAL)
    s = 0.0
    for j in range(n):
        s += q[j] * q[j] + v[j] * v[j]
    if not math.isfinite(s):
        return 1
    phi = _vec(ws, ip, W_PHI, m)
    J = _mat(ws, ip, W_J, m, n)
    Jdot = _mat(ws, ip, W_JDOT, m, n)
    bad = _constraint(MODE_TERMS, P, JF, DJF, P, P, v, prm, ip, phi, J, Jdot, phi)
    if bad >= 0:
        sc[S_FRAME] = bad
        return 4
    J1inv = _mat(ws, ip, W_J1INV, m, m)
    J1s = _mat(ws, ip, W_J1, m, m)
    cond = _partition_inverse(J, fi, m, J1inv, J1s)
    sc[S_COND] = cond
    if not math.isfinite(cond) or cond > 1e8:
        return 2
    T2 = _mat(ws, ip, W_T2, n, p)
    dT2 = _mat(ws, ip, W_DT2, n, p)
    T2[:, :] = 0.0
    dT2[:, :] = 0.0
    for j in range(p):
        T2[pi[j], j] = 1.0
    for i in range(m):
        for j in range(p):
            acc = 0.0
            for jj in range(m):
                acc += J1inv[i, jj] * J[jj, pi[j]]
            T2[fi[i], j] = -acc
    JdT2 = _mat(ws, ip, W_JDT2, m, p)
    for i in range(m):
        for j in range(p):
            acc = 0.0
            for jj in range(n):
                acc += Jdot[i, jj] * T2[jj, j]
            JdT2[i, j] = acc
    for i in range(m):
        for j in range(p):
            acc = 0.0
            for jj in range(m):
                acc += J1inv[i, jj] * JdT2[jj, j]
            dT2[fi[i], j] = -acc
    MT2 = _mat(ws, ip, W_MT2, n, p)
    CT = _mat(ws, ip, W_CT, n, p)
    for i in range(n):
        for j in range(p):
            a = 0.0
            b = 0.0
            c = 0.0
            for jj in range(n):
                a += M[i, jj] * T2[jj, j]
                b += M[i, jj] * dT2[jj, j]
                c += C[i, jj] * T2[jj, j]
            MT2[i, j] = a
            CT[i, j] = b + c
    M2 = _mat(ws, ip, W_M2, p, p)
    C2 = _mat(ws, ip, W_C2, p, p)
    p4 = _vec(ws, ip, W_P4, 4 * p)
    G2 = p4[0:p]
    for i in range(p):
        g = 0.0
        for jj in range(n):
            g += T2[jj, i] * G[jj]
        G2[i] = g
        for j in range(p):
            a = 0.0
            b = 0.0
            for jj in range(n):
                a += T2[jj, i] * MT2[jj, j]
                b += T2[jj, i] * CT[jj, j]
            M2[i, j] = a
            C2[i, j] = b
    G1 = _vec(ws, ip, W_G1, m)
    Mff = _mat(ws, ip, W_MFF, m, m)
    for i in range(m):
        G1[i] = G[fi[i]]
        for j in range(m):
            Mff[i, j] = M[fi[i], fi[j]]
    # reference sample
    x2d = _vec(ws, ip, W_X2D, p)
    xd2d = _vec(ws, ip, W_XD2D, p)
    xdd2d = _vec(ws, ip, W_XDD2D, p)
    kind = ip[I_MOTION]
    if kind != 2:
        st = prm[ip[I_MSTART] : ip[I_MSTART] + p]
        A = prm[ip[I_MAMP] : ip[I_MAMP] + p]
        w = prm[ip[I_OMEGA]]
        if kind == 0:
            cw, sw = math.cos(w * t), math.sin(w * t)
            for j in range(p):
                x2d[j] = st[j] + A[j] * (1.0 - cw)
                xd2d[j] = A[j] * (w * sw)
                xdd2d[j] = A[j] * (w * w * cw)
        else:
            ph = prm[ip[I_MPHASE] : ip[I_MPHASE] + p]
            for j in range(p):
                arg = w * t + ph[j]
                sa, ca = math.sin(arg), math.cos(arg)
                x2d[j] = st[j] + A[j] * sa
                xd2d[j] = A[j] * w * ca
                xdd2d[j] = -A[j] * w * w * sa
    alpha = prm[ip[I_ALPHA]]
    Rinv = _mat(prm, ip, I_RINV, p, p)
    T12 = _mat(prm, ip, I_T12, p, p)
    GA = _mat(prm, ip, I_GA, p, p)
    K = _mat(prm, ip, I_K2, p, p)
    xt = _vec(ws, ip, W_XT, p)
    xtd = p4[p : 2 * p]
    for j in range(p):
        xt[j] = q[pi[j]] - x2d[j]
        xtd[j] = v[pi[j]] - xd2d[j]
    r = _vec(ws, ip, W_R, p)
    for i in range(p):
        acc = 0.0
        for j in range(p):
            acc += T12[i, j] * xt[j]
        r[i] = alpha * xtd[i] + acc
    tau21 = _vec(ws, ip, W_TAU21, p)
    a_cmd = p4[2 * p : 3 * p]
    bvec = p4[3 * p : 4 * p]
    for i in range(p):
        acc = 0.0
        ga = 0.0
        gb = 0.0
        for j in range(p):
            acc += Rinv[i, j] * r[j]
            ga += GA[i, j] * xtd[j]
            gb += GA[i, j] * xt[j]
        tau21[i] = -acc
        a_cmd[i] = xdd2d[i] - ga
        bvec[i] = xd2d[i] - gb
    u2 = _vec(ws, ip, W_U2, p)
    V1 = 0.0
    V2 = 0.0
    for i in range(p):
        a = 0.0
        b = 0.0
        rm = 0.0
        xk = 0.0
        for j in range(p):
            a += M2[i, j] * a_cmd[j]
            b += C2[i, j] * bvec[j]
            rm += r[j] * M2[j, i]
            xk += xt[j] * K[j, i]
        u2[i] = a + b + G2[i]
        V1 += rm * r[i]
        V2 += xk * xt[i]
    sc[S_V] = 0.5 * V1 + 0.5 * V2
    vd = _vec(ws, ip, W_VD, n)
    ad = _vec(ws, ip, W_AD, n)
    qdd = _vec(ws, ip, W_QDDC, n)
    qd = _vec(ws, ip, W_QD, n)
    bound = ip[I_BOUND] != 0
    for i in range(n):
        a = 0.0
        b = 0.0
        c = 0.0
        for j in range(p):
            a += T2[i, j] * xd2d[j]
            b += T2[i, j] * xdd2d[j]
            if bound:
                c += T2[i, j] * a_cmd[j] + dT2[i, j] * v[pi[j]]
        vd[i] = a
        ad[i] = b
        qdd[i] = c
        qd[i] = q[i]
    for j in range(p):
        qd[pi[j]] = x2d[j]
    for i in range(m):
        acc = 0.0
        for j in range(p):
            acc += T2[fi[i], j] * (x2d[j] - q[pi[j]])
        qd[fi[i]] += acc
    return 0


@njit(cache=True, error_model="numpy")
def controller_newton(P, JF, check_only, ip, ws):
    """Kernel N: one Newton check/step of Ω(x2d) at ws's q_d. 1: converged, 0: stepped,
    2: not converged (check_only: J not given), -1: singular J1, 4: frame on an axis."""
    prm = ws
    n, m = ip[I_N], ip[I_M]
    fi = ip[ip[I_OF] : ip[I_OF] + m]
    phi = _vec(ws, ip, W_PHIN, m)
    J = _mat(ws, ip, W_JN, m, n)
    mode = MODE_PHI if check_only else MODE_PHI_J
    bad = _constraint(mode, P, JF, JF, P, P, P, prm, ip, phi, J, J, phi)
    if bad >= 0:
        ws[ip[W_SCAL] + S_FRAME] = bad
        return 4
    amax = 0.0
    tot = 0.0
    for i in range(m):
        tot += phi[i]
        if abs(phi[i]) > amax:
            amax = abs(phi[i])
    if not math.isfinite(tot):
        amax = math.inf
    if amax <= 1e-11:
        return 1
    if check_only:
        return 2
    J1 = _mat(ws, ip, W_J1, m, m)
    for i in range(m):
        for j in range(m):
            J1[i, j] = J[i, fi[j]]
    inv = _mat(ws, ip, W_JN1, m, m)
    if not _invert(J1, inv):
        return -1
    qd = _vec(ws, ip, W_QD, n)
    for i in range(m):
        acc = 0.0
        for j in range(m):
            acc += inv[i, j] * phi[j]
        qd[fi[i]] -= acc
    return 0


@njit(cache=True, error_model="numpy")
def controller_torque(P, A0, PD, tau_d, G_d, Y, lam, lam_d, integral, width, rho, ip, ws):
    """Kernel B: γ(q, v_d) and the feed-forward of (20), ρ (online bound), τ22 (62), u2* (36),
    the force loop (20), τ (into ws).

    tau_d = RNEA(q, v_d, T2 ẍ2d); the desired acceleration's γ_d part [−J1⁻¹ γ_d; 0] enters
    as −M[:, q1] J1⁻¹ γ_d (RNEA is affine in q̈ with slope M).
    """
    prm = ws
    n, m, p = ip[I_N], ip[I_M], ip[I_P]
    fi = ip[ip[I_OF] : ip[I_OF] + m]
    pi = ip[ip[I_OP] : ip[I_OP] + p]
    sc = _vec(ws, ip, W_SCAL, NSCAL)
    T2 = _mat(ws, ip, W_T2, n, p)
    alpha = prm[ip[I_ALPHA]]
    r = _vec(ws, ip, W_R, p)
    bb = _vec(ws, ip, W_B, 3 * m + p)
    tau2 = bb[3 * m : 3 * m + p]
    tau21 = _vec(ws, ip, W_TAU21, p)
    for i in range(p):
        tau2[i] = tau21[i]
    # γ at the desired velocity and the feed-forward M1* ẍ2d + C1*(x2, ẋ2d) ẋ2d − G1*
    gam = _vec(ws, ip, W_GAM, m)
    bad = _constraint(MODE_DRIFT, P, Y, Y, A0, PD, P, prm, ip, gam, Y, Y, gam)
    if bad >= 0:
        sc[S_FRAME] = bad
        return 4
    J1inv = _mat(ws, ip, W_J1INV, m, m)
    Mff = _mat(ws, ip, W_MFF, m, m)
    G1 = _vec(ws, ip, W_G1, m)
    corr = bb[2 * m : 3 * m]
    for i in range(m):
        acc = 0.0
        for j in range(m):
            acc += J1inv[i, j] * gam[j]
        corr[i] = acc
    inert = _vec(ws, ip, W_INERT, m)
    for i in range(m):
        acc = 0.0
        for j in range(m):
            acc += Mff[i, j] * corr[j]
        inert[i] = (tau_d[fi[i]] - acc) - G1[i]
    if ip[I_ROBUST] != 0:
        if ip[I_BOUND] != 0:
            nth = ip[I_NTH]
            th = prm[ip[I_THETA] : ip[I_THETA] + nth]
            lumped = 0.0
            for i in range(p):
                per = 0.0
                for c in range(nth):
                    acc = 0.0
                    for jj in range(n):
                        acc += T2[jj, i] * Y[jj, c]
                    per += abs(acc) * th[c]
                lumped += per * per
            nt2 = 0.0
            for i in range(n):
                for j in range(p):
                    nt2 += T2[i, j] * T2[i, j]
            rho = prm[ip[I_MARGIN]] * alpha * (math.sqrt(lumped) + math.sqrt(nt2) * prm[ip[I_DBAR]])
        sc[S_RHO] = rho
        if not rho >= 0.0 or rho == math.inf:
            return 3
        rr = 0.0
        for i in range(p):
            rr += r[i] * r[i]
        norm_r = math.sqrt(rr)
        norm_mu = rho * norm_r
        if norm_mu > width:
            gain = -rho / norm_r
        elif norm_mu == 0.0:
            gain = 0.0
        else:
            gain = -rho * rho / width
        for i in range(p):
            tau2[i] = tau2[i] + gain * r[i]
    else:
        sc[S_RHO] = 0.0
    u2 = _vec(ws, ip, W_U2, p)
    dt = prm[ip[I_DT]]
    kl = prm[ip[I_KLAM]]
    J = _mat(ws, ip, W_J, m, n)
    inert = _vec(ws, ip, W_INERT, m)
    pi_f = bb[0:m]
    for i in range(m):
        integral[i] = integral[i] + (lam_d[i] - lam[i]) * dt
        pi_f[i] = -lam_d[i] - kl * integral[i]
    tau = _vec(ws, ip, W_TAU, n)
    u1 = bb[m : 2 * m]
    for i in range(m):
        acc = 0.0
        for jj in range(m):
            acc += J[jj, fi[i]] * pi_f[jj]
        u1[i] = acc + (inert[i] + G_d[fi[i]])
        tau[fi[i]] = u1[i]
    for j in range(p):
        acc = 0.0
        for i in range(m):
            acc += T2[fi[i], j] * u1[i]
        tau[pi[j]] = (u2[j] + tau2[j] / alpha) - acc
    return 0


@njit(cache=True, error_model="numpy")
def plant_terms(v, P, JF, A0, tau, dist, has_dist, ip, phi, J, drift, ws):
    """Plant kernel: Φ, J, γ, the Baumgarte drift, |J v|∞ (ws[S_TANG]) and τ + p(t) (ws TOT)."""
    prm = ws
    n, m = ip[I_N], ip[I_M]
    bad = _constraint(MODE_PLANT, P, JF, JF, A0, P, v, prm, ip, phi, J, J, drift)
    sc = _vec(ws, ip, W_SCAL, NSCAL)
    if bad >= 0:
        sc[S_FRAME] = bad
        return 4
    k1 = prm[ip[I_K1B]]
    k2 = prm[ip[I_K2B]]
    amax = 0.0
    tot = 0.0
    for i in range(m):
        jv = 0.0
        for j in range(n):
            jv += J[i, j] * v[j]
        tot += jv
        if abs(jv) > amax:
            amax = abs(jv)
        if k1 != 0.0:
            drift[i] = drift[i] + k1 * jv + k2 * phi[i]
    sc[S_TANG] = amax if math.isfinite(tot) else math.inf
    out = _vec(ws, ip, W_TOT, n)
    for j in range(n):
        out[j] = tau[j] + dist[j] if has_dist else tau[j]
    return 0
