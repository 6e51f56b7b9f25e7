"""Compiled kernels of the control laws (the fast path, optional ``kdgc[fast]``).

The same mathematics as :mod:`kdgc.laws` (the reference implementation),
:func:`kdgc.decomposition.decompose` and
:func:`kdgc.kinematics.manipulability_gradient`, written as explicit loops
for numba: one call per control step after the Pinocchio pass. The
pseudo-inverse comes from the eigen-decomposition of J Jᵀ = W Λ Wᵀ (Λ = σ²),
J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹ and P_null = I − Jᵀ(JJᵀ)⁻¹J = I − RRᵀ, equal to the
SVD formulas of the numpy path.

Everything here is private; :mod:`kdgc.fast` decides whether it is used.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: the inverse of JJᵀ is used only where σ_min/σ_max is certainly above this (cond JJᵀ
#: ≤ 1e4: J⁺ exact to about 1e-12); below it the SVD, whatever the singularity policy
FAST_RHO = 1e-2


@njit(cache=True)
def _mv(A, x):
    m, n = A.shape
    out = np.zeros(m)
    for i in range(m):
        s = 0.0
        for j in range(n):
            s += A[i, j] * x[j]
        out[i] = s
    return out


@njit(cache=True)
def _mtv(A, x):
    m, n = A.shape
    out = np.zeros(n)
    for i in range(m):
        xi = x[i]
        for j in range(n):
            out[j] += A[i, j] * xi
    return out


@njit(cache=True)
def _proj(E, x):
    """E Eᵀ x."""
    return _mv(E, _mtv(E, x))


@njit(cache=True)
def _mm(A, B):
    """A B with loops (no BLAS call: faster for the small matrices here)."""
    m, kk = A.shape
    n = B.shape[1]
    out = np.zeros((m, n))
    for i in range(m):
        for p in range(kk):
            a = A[i, p]
            if a != 0.0:
                for j in range(n):
                    out[i, j] += a * B[p, j]
    return out


@njit(cache=True)
def _mtm(A, B):
    """Aᵀ B with loops."""
    kk, m = A.shape
    n = B.shape[1]
    out = np.zeros((m, n))
    for p in range(kk):
        for i in range(m):
            a = A[p, i]
            if a != 0.0:
                for j in range(n):
                    out[i, j] += a * B[p, j]
    return out


@njit(cache=True)
def _chol_inverse(A):
    """(A⁻¹, √det A, ok) of a symmetric positive definite matrix by Cholesky."""
    m = A.shape[0]
    L = np.zeros((m, m))
    sqrt_det = 1.0
    for j in range(m):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return L, 0.0, False
        L[j, j] = np.sqrt(s)
        sqrt_det *= L[j, j]
        for i in range(j + 1, m):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    Li = np.zeros((m, m))  # L⁻¹ (lower triangular)
    for j in range(m):
        Li[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, m):
            s = 0.0
            for k in range(j, i):
                s -= L[i, k] * Li[k, j]
            Li[i, j] = s / L[i, i]
    return _mtm(Li, Li), sqrt_det, True


@njit(cache=True)
def _pinv_parts(J, Jdot, sing_mode, threshold, blend, max_factor):
    """J⁺, (JJᵀ+λ²)⁻¹, P_null, J̇⁺, info = (σ_min, σ_max, λ, status, manipulability).

    Away from singularities: Cholesky inverses, and σ_min ≥ 1/√tr((JJᵀ)⁻¹),
    σ_max ≤ √tr(JJᵀ) as bounds (their ratio is at most m times too small), so
    the thresholds (and FAST_RHO) are certainly not crossed when the bound ratio
    exceeds them.
    Otherwise (or if Cholesky fails): the SVD and the formulas of the numpy path
    (N Nᵀ for the projector, well defined at the singularity itself); info then
    holds the exact σ_min, σ_max, else the bounds.
    """
    m, n = J.shape
    A = _mm(J, J.T)
    info = np.zeros(5)
    A0inv, sqrt_det, ok = _chol_inverse(A)
    exact = not ok
    if ok:
        trA = 0.0
        trAi = 0.0
        for i in range(m):
            trA += A[i, i]
            trAi += A0inv[i, i]
        smin, smax = 1.0 / np.sqrt(trAi), np.sqrt(trA)
        limit = max(blend if sing_mode == 1 else threshold, FAST_RHO)
        exact = not (smin > limit * smax)
    if exact:
        # near a singularity: the SVD, exactly as the numpy path (decomposition._split)
        U, Sv, Vt = np.linalg.svd(J)
        smin, smax = Sv[m - 1], Sv[0]
        sqrt_det = 1.0
        for i in range(m):
            sqrt_det *= Sv[i]
    info[0], info[1], info[4] = smin, smax, sqrt_det
    lam2 = 0.0
    if sing_mode == 1 and smax > 0.0:
        rho = smin / smax
        if rho < blend:
            lam2 = (max_factor * smax) ** 2 * (1.0 - (rho / blend) ** 2)
    elif not (smin >= threshold * smax) or smax == 0.0:
        info[3] = 1.0
        return np.zeros((n, m)), np.zeros((m, m)), np.zeros((n, n)), np.zeros((n, m)), info
    info[2] = np.sqrt(lam2)
    if exact:
        # J⁺ = R diag(σ/(σ²+λ²)) Uᵀ, (JJᵀ+λ²)⁻¹ = U diag(1/(σ²+λ²)) Uᵀ, P = N Nᵀ
        Ainv = np.zeros((m, m))
        Jp = np.zeros((n, m))
        for k in range(m):
            d2 = Sv[k] ** 2 + lam2
            for i in range(m):
                for j in range(m):
                    Ainv[i, j] += U[i, k] * U[j, k] / d2
            for i in range(n):
                for j in range(m):
                    Jp[i, j] += Vt[k, i] * (Sv[k] / d2) * U[j, k]
        P = np.zeros((n, n))
        for k in range(m, n):
            for i in range(n):
                for j in range(n):
                    P[i, j] += Vt[k, i] * Vt[k, j]
    else:
        Ainv = A0inv
        Jp = _mtm(J, Ainv)
        G = _mm(A0inv, J)  # P = I − Jᵀ (JJᵀ)⁻¹ J
        P = np.empty((n, n))
        for i in range(n):
            for j in range(i, n):
                s = 0.0
                for k in range(m):
                    s += J[k, i] * G[k, j]
                P[i, j] = P[j, i] = (1.0 if i == j else 0.0) - s
    X = _mm(Jdot, Jp)  # J̇⁺ = −J⁺ (J̇ J⁺) + P (J̇ᵀ (JJᵀ+λ²)⁻¹)
    Y = _mtm(Jdot, Ainv)
    Jpdot = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            s = 0.0
            for k in range(m):
                s -= Jp[i, k] * X[k, j]
            for k in range(n):
                s += P[i, k] * Y[k, j]
            Jpdot[i, j] = s
    return Jp, Ainv, P, Jpdot, info


@njit(cache=True)
def _cross_at(a, b, j, sign, out):
    """out += sign · a[:, j] × b[:, j] (out (3,))."""
    out[0] += sign * (a[1, j] * b[2, j] - a[2, j] * b[1, j])
    out[1] += sign * (a[2, j] * b[0, j] - a[0, j] * b[2, j])
    out[2] += sign * (a[0, j] * b[1, j] - a[1, j] * b[0, j])


@njit(cache=True)
def _manipulability_field(J6, J6dot, rows, J, Jdot, Jp, Jpdot, mval, kappa):
    """g = κ∇m and ġ = κ d/dt ∇m (see kinematics.manipulability_gradient), with the
    cross products of the O(n) trace formula accumulated column by column."""
    n = J6.shape[1]
    m = rows.shape[0]
    W = np.zeros((6, n))  # W[rows] = J⁺ᵀ, Wd[rows] = J̇⁺ᵀ
    Wd = np.zeros((6, n))
    for a in range(m):
        for j in range(n):
            W[rows[a], j] = Jp[j, a]
            Wd[rows[a], j] = Jpdot[j, a]
    U, A, Ud, Ad = J6[:3], J6[3:], J6dot[:3], J6dot[3:]
    Wl, Wa, Wld, Wad = W[:3], W[3:], Wd[:3], Wd[3:]
    out = np.zeros(2 * n + 12)  # tr, trd, then four (3,) accumulators
    sx = out[2 * n:2 * n + 3]
    sxd = out[2 * n + 3:2 * n + 6]
    py = out[2 * n + 6:2 * n + 9]
    pyd = out[2 * n + 9:2 * n + 12]
    for i in range(n - 1, -1, -1):  # S_i = Σ_{j≥i} u_j × w_j + Σ_{j>i} a_j × ω_j
        _cross_at(U, Wl, i, 1.0, sx)
        _cross_at(Ud, Wl, i, 1.0, sxd)
        _cross_at(U, Wld, i, 1.0, sxd)
        t0 = 0.0
        t1 = 0.0
        for k in range(3):
            t0 += A[k, i] * sx[k]
            t1 += Ad[k, i] * sx[k] + A[k, i] * sxd[k]
        out[i] = t0
        out[n + i] = t1
        _cross_at(A, Wa, i, 1.0, sx)
        _cross_at(Ad, Wa, i, 1.0, sxd)
        _cross_at(A, Wad, i, 1.0, sxd)
    for i in range(n):  # P_i = Σ_{j<i} w_j × a_j
        t0 = 0.0
        t1 = 0.0
        for k in range(3):
            t0 += U[k, i] * py[k]
            t1 += Ud[k, i] * py[k] + U[k, i] * pyd[k]
        out[i] += t0
        out[n + i] += t1
        _cross_at(Wl, A, i, 1.0, py)
        _cross_at(Wld, A, i, 1.0, pyd)
        _cross_at(Wl, Ad, i, 1.0, pyd)
    t = 0.0
    for j in range(n):
        for a in range(m):
            t += Jp[j, a] * Jdot[a, j]
    mdot = mval * t
    g = np.empty(n)
    gdot = np.empty(n)
    for i in range(n):
        g[i] = kappa * mval * out[i]
        gdot[i] = kappa * (mdot * out[i] + mval * out[n + i])
    return g, gdot


@njit(cache=True)
def _select(J6, rows):
    m = rows.shape[0]
    n = J6.shape[1]
    J = np.empty((m, n))
    for a in range(m):
        for j in range(n):
            J[a, j] = J6[rows[a], j]
    return J


@njit(cache=True)
def _drift(Jp, Ainv, P, Jdot, v, pdot, E_P, E_P_dot, E_F, E_F_dot, a):
    """J⁺(a − J̇v + ĖEᵀṗ) + P J̇ᵀ(JJᵀ)⁻¹ṗ (the task and drift terms of laws.joint_acceleration)."""
    w = a - _mv(Jdot, v) + _mv(E_P_dot, _mtv(E_P, pdot)) + _mv(E_F_dot, _mtv(E_F, pdot))
    return _mv(Jp, w) + _mv(P, _mtv(Jdot, _mv(Ainv, pdot)))


@njit(cache=True)
def _null(P, Jp, Jdot, v, g, gdot, K, z, I):
    w = gdot - _mtv(Jdot, _mtv(Jp, g)) + K * (g - v)
    if I != 0.0:
        w = w + I * z
    return _mv(P, w)


@njit(cache=True)
def hybrid_step(M, h, J6, J6dot, rows, v, f, E_P, E_P_dot, E_F, E_F_dot, E_Fc, E_Fa, e,
                pdot_d, a_ff, f_d, z_P, z_F, z_n, gains, dt, null_mode, kappa, g_in, gdot_in,
                sing_mode, threshold, blend, max_factor):
    """One hybrid step. gains = (K_P, D_P, I_P, K_F, I_F, K_n, I_n, D_v, v_app, K_app);
    e = p_d − p and ṗ_d (the reference velocity) in task coordinates.

    Returns τ, z_P, z_F, z_n (updated), g, info (σ_min, σ_max, λ, status, m).
    """
    J = _select(J6, rows)
    Jdot = _select(J6dot, rows)
    Jp, Ainv, P, Jpdot, info = _pinv_parts(J, Jdot, sing_mode, threshold, blend, max_factor)
    n = v.shape[0]
    if info[3] != 0.0:
        return np.zeros(n), z_P, z_F, z_n, g_in, info
    pdot = _mv(J, v)
    if null_mode == 1:
        g, gdot = _manipulability_field(J6, J6dot, rows, J, Jdot, Jp, Jpdot, info[4], kappa)
    else:
        g, gdot = g_in, gdot_in
    K_P, D_P, I_P, K_F, I_F, K_n, I_n, D_v, v_app, K_app = (
        gains[0], gains[1], gains[2], gains[3], gains[4], gains[5], gains[6], gains[7],
        gains[8], gains[9])
    zP = z_P + dt * _proj(E_P, e)
    zF = z_F + dt * _proj(E_Fc, f_d - f)
    zn = z_n + dt * _mv(P, g - v)
    e_dot = pdot_d - pdot
    a = _proj(E_P, a_ff + K_P * e + D_P * e_dot + I_P * zP) + _mv(E_P, _mtv(E_P_dot, pdot_d))
    if E_Fa.shape[1] > 0:
        a = a + _mv(E_Fa, K_app * (v_app - _mtv(E_Fa, pdot)))
    f_c = _proj(E_Fc, f_d + K_F * (f_d - f) + I_F * zF - D_v * pdot) + _proj(E_P, f)
    qdd = (_drift(Jp, Ainv, P, Jdot, v, pdot, E_P, E_P_dot, E_F, E_F_dot, a)
           + _null(P, Jp, Jdot, v, g, gdot, K_n, zn, I_n))
    tau = _mv(M, qdd) + h + _mtv(J, f_c)
    return tau, zP, zF, zn, g, info


@njit(cache=True)
def impedance_step(M, h, J6, J6dot, rows, v, f, E_P, E_P_dot, E_F, E_F_dot, e, pdot_d, a_ff,
                   params, null_mode, kappa, g_in, gdot_in, sing_mode, threshold, blend,
                   max_factor):
    """One impedance step. params = (K_P, D_P, M_P, K_F, D_F, M_F, K_n, D_n).

    Returns τ, g, info (σ_min, σ_max, λ, status, m).
    """
    J = _select(J6, rows)
    Jdot = _select(J6dot, rows)
    Jp, Ainv, P, Jpdot, info = _pinv_parts(J, Jdot, sing_mode, threshold, blend, max_factor)
    n = v.shape[0]
    if info[3] != 0.0:
        return np.zeros(n), g_in, info
    pdot = _mv(J, v)
    if null_mode == 1:
        g, gdot = _manipulability_field(J6, J6dot, rows, J, Jdot, Jp, Jpdot, info[4], kappa)
    else:
        g, gdot = g_in, gdot_in
    K_P, D_P, M_P, K_F, D_F, M_F, K_n, D_n = (params[0], params[1], params[2], params[3],
                                              params[4], params[5], params[6], params[7])
    e_dot = pdot_d - pdot
    a = (a_ff + _mv(E_P, _mtv(E_P_dot, pdot_d)) + _mv(E_F, _mtv(E_F_dot, pdot_d))
         + _proj(E_P, (D_P * e_dot + K_P * e - f) / M_P)
         + _proj(E_F, (D_F * e_dot + K_F * e - f) / M_F))
    qdd = (_drift(Jp, Ainv, P, Jdot, v, pdot, E_P, E_P_dot, E_F, E_F_dot, a)
           + _null(P, Jp, Jdot, v, g, gdot, K_n / D_n, v, 0.0))
    tau = _mv(M, qdd) + h + _mtv(J, f)
    return tau, g, info


@njit(cache=True)
def _outer(E):
    """E Eᵀ (m, m)."""
    m, k = E.shape
    out = np.zeros((m, m))
    for i in range(m):
        for j in range(m):
            s = 0.0
            for c in range(k):
                s += E[i, c] * E[j, c]
            out[i, j] = s
    return out


@njit(cache=True)
def _flat_qdd(J, Jdot, Jp, Ainv, P, v, pdot, a, g, gdot, Kn, In, zn):
    """q̈_c of laws.joint_acceleration with laws.null_rate for a flat surface (Ė = 0):
    J⁺(a − J̇q̇) + P (J̇ᵀ((JJᵀ)⁻¹ṗ − J⁺ᵀg) + ġ + K_n(g − q̇) + I_n z_n)."""
    m, n = J.shape
    r = np.empty(m)
    y = np.empty(m)
    for i in range(m):
        s = a[i]
        for j in range(n):
            s -= Jdot[i, j] * v[j]
        r[i] = s
        s = 0.0
        for j in range(m):
            s += Ainv[i, j] * pdot[j]
        for j in range(n):
            s -= Jp[j, i] * g[j]
        y[i] = s
    w = np.empty(n)
    for j in range(n):
        s = gdot[j] + Kn * (g[j] - v[j]) + In * zn[j]
        for i in range(m):
            s += Jdot[i, j] * y[i]
        w[j] = s
    qdd = np.empty(n)
    for i in range(n):
        s = 0.0
        for j in range(m):
            s += Jp[i, j] * r[j]
        for j in range(n):
            s += P[i, j] * w[j]
        qdd[i] = s
    return qdd
