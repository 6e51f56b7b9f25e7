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
    the thresholds are certainly not crossed when the bound ratio exceeds them.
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
        limit = blend if sing_mode == 1 else threshold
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
    """J⁺(a − J̇v + ĖEᵀṗ) + P J̇ᵀ(JJᵀ)⁻¹ṗ (laws.joint_acceleration without N a_null)."""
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
    """q̈_c of laws.joint_acceleration + null_command for a flat surface (Ė = 0):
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


# ----------------------------------------------------------------------------
# The whole control step after the Pinocchio pass, driven by a packed "plan"
# (see kdgc/plan.py for the layout): references, errors, contact split, force
# filter, law, saturation and the state update, in one call.
# ----------------------------------------------------------------------------

# status codes returned by plan_step
OK, SINGULAR, BAD_Q, BAD_V, BAD_F, BAD_T, BAD_REF, BAD_TAU = 0, 1, 2, 3, 4, 5, 6, 7


@njit(cache=True)
def _quintic(t, T, t0):
    tau = min(max((t - t0) / T, 0.0), 1.0)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    sd = 30 * tau**2 * (1 - tau) ** 2 / T
    sdd = 60 * tau * (1 - tau) * (1 - 2 * tau) / T**2
    return s, sd, sdd


@njit(cache=True)
def _lspb(t, T, tb, t0):
    V = 1.0 / (T - tb)
    a = V / tb
    tau = min(max(t - t0, 0.0), T)
    inside = t0 <= t <= t0 + T
    if tau < tb:
        return 0.5 * a * tau**2, (a * tau if inside else 0.0), (a if inside else 0.0)
    if tau <= T - tb:
        return V * (tau - 0.5 * tb), V, 0.0
    rest = T - tau
    return 1.0 - 0.5 * a * rest**2, (a * rest if inside else 0.0), (-a if inside else 0.0)


@njit(cache=True)
def _eval_segments(I, F, first, nseg, t, val, d1, d2):
    """Evaluate a reference encoded as segments (type, dim, offset) into val, d1, d2."""
    pos = 0
    for s in range(nseg):
        typ = I[first + 3 * s]
        dim = I[first + 3 * s + 1]
        off = I[first + 3 * s + 2]
        if typ == 0:  # constant
            for i in range(dim):
                val[pos + i] = F[off + i]
                d1[pos + i] = 0.0
                d2[pos + i] = 0.0
        elif typ == 1 or typ == 2:  # quintic or LSPB segment from start to goal
            if typ == 1:
                sc, scd, scdd = _quintic(t, F[off + 2 * dim], F[off + 2 * dim + 1])
            else:
                sc, scd, scdd = _lspb(t, F[off + 2 * dim], F[off + 2 * dim + 1],
                                      F[off + 2 * dim + 2])
            for i in range(dim):
                st = F[off + i]
                delta = F[off + dim + i] - st
                val[pos + i] = st + sc * delta
                d1[pos + i] = scd * delta
                d2[pos + i] = scdd * delta
        else:  # arc: center, radius, th0, th1, T, t0, u, w
            R = F[off + dim]
            th0 = F[off + dim + 1]
            dth = F[off + dim + 2] - th0
            sc, scd, scdd = _quintic(t, F[off + dim + 3], F[off + dim + 4])
            th, thd, thdd = th0 + sc * dth, scd * dth, scdd * dth
            c, sn = np.cos(th), np.sin(th)
            ou = off + dim + 5
            ow = ou + dim
            for i in range(dim):
                radial = c * F[ou + i] + sn * F[ow + i]
                tangent = -sn * F[ou + i] + c * F[ow + i]
                val[pos + i] = F[off + i] + R * radial
                d1[pos + i] = R * thd * tangent
                d2[pos + i] = R * thdd * tangent - R * thd**2 * radial
        pos += dim


@njit(cache=True)
def _log3(R):
    """Rotation vector of R (3,) (the inverse of the exponential map)."""
    w0 = 0.5 * (R[2, 1] - R[1, 2])
    w1 = 0.5 * (R[0, 2] - R[2, 0])
    w2 = 0.5 * (R[1, 0] - R[0, 1])
    s = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)  # sin θ
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)  # cos θ
    th = np.arctan2(s, c)
    out = np.empty(3)
    if c > -0.99:
        f = 0.5 + th * th / 12.0 + 7.0 * th**4 / 720.0 if s < 1e-6 else th / s
        out[0], out[1], out[2] = f * w0, f * w1, f * w2
        return out
    # near π: the axis from the symmetric part, the sign from the skew part
    for i in range(3):
        out[i] = np.sqrt(max((R[i, i] - c) / (1.0 - c), 0.0))
    if w0 < 0:
        out[0] = -out[0]
    if w1 < 0:
        out[1] = -out[1]
    if w2 < 0:
        out[2] = -out[2]
    nrm = np.sqrt(out[0] ** 2 + out[1] ** 2 + out[2] ** 2)
    for i in range(3):
        out[i] *= th / nrm
    return out


@njit(cache=True)
def _all_finite(x):
    for i in range(x.size):
        if not np.isfinite(x.flat[i]):
            return False
    return True


@njit(cache=True)
def plan_step(t, q, v, f_in, M, h, J6, J6dot, H, I, B):
    """One control step; returns a status code, writes τ to out[:n] and updates S.

    H is the tip placement (4, 4) in the world; B = [F | S | out] (one buffer, so
    that the call has few arguments to unbox).
    """
    nF, nS = I[29], I[30]
    F = B[:nF]
    S = B[nF:nF + nS]
    out = B[nF + nS:]
    p3 = H[:3, 3]
    if not np.isfinite(t):
        return BAD_T
    if not _all_finite(q):
        return BAD_Q
    if not _all_finite(v):
        return BAD_V
    if not _all_finite(f_in):
        return BAD_F
    law, n, m, k, pose = I[0], I[1], I[2], I[4], I[6]
    null_mode, sing_mode, cl_on, filt_on, sat_on = I[7], I[8], I[9], I[10], I[11]
    fmode, npos, nfrc, hold = I[12], I[13], I[14], I[15]
    rows = I[16:16 + m]
    oEF, olim, oqref, oRfix, oeP, oeF = I[23], I[24], I[25], I[26], I[27], I[28]
    seg0 = 31
    E_F = F[oEF:oEF + m * k].reshape((m, k))
    # state layout
    sz_F, sz_n, sff = m, 2 * m, 2 * m + n
    sRh = 3 * m + n + 1
    # references
    pdim = 3 if pose else m
    pv, pd1, pd2 = np.empty(pdim), np.empty(pdim), np.empty(pdim)
    _eval_segments(I, F, seg0, npos, t, pv, pd1, pd2)
    if not (_all_finite(pv) and _all_finite(pd1) and _all_finite(pd2)):
        return BAD_REF
    e = np.empty(m)
    pd_ref = np.zeros(m)
    a_ff = np.zeros(m)
    for i in range(pdim):
        e[i] = pv[i] - p3[i]
        pd_ref[i] = pd1[i]
        a_ff[i] = pd2[i]
    Rhold = np.empty((3, 3))
    if pose:
        if hold:
            for i in range(9):
                Rhold.flat[i] = F[oRfix + i]
        elif S[sRh + 9] > 0.5:
            for i in range(9):
                Rhold.flat[i] = S[sRh + i]
        else:
            for i in range(3):
                for j in range(3):
                    Rhold[i, j] = H[i, j]
        Rerr = np.empty((3, 3))  # R_d R_tipᵀ
        for i in range(3):
            for j in range(3):
                Rerr[i, j] = Rhold[i, 0] * H[j, 0] + Rhold[i, 1] * H[j, 1] + Rhold[i, 2] * H[j, 2]
        w = _log3(Rerr)
        e[3], e[4], e[5] = w[0], w[1], w[2]
    # measured force, optionally filtered
    f = f_in
    if filt_on and S[sff + m] > 0.5:
        alpha = F[16]
        f = np.empty(m)
        for i in range(m):
            f[i] = alpha * S[sff + i] + (1.0 - alpha) * f_in[i]
    # null objective given by the state
    g_in = np.zeros(n if null_mode != 1 else 0)  # unused by the manipulability objective
    gdot_in = np.zeros(n if null_mode != 1 else 0)
    if null_mode == 2:
        gain = F[17]
        for i in range(n):
            g_in[i] = gain * (F[oqref + i] - q[i])
            gdot_in[i] = -gain * v[i]
    nm = 1 if null_mode == 1 else 0
    if law == 0:
        f_d = np.zeros(m)
        if fmode != 0:
            fdim = m if fmode == 1 else k
            fv, fd1, fd2 = np.empty(fdim), np.empty(fdim), np.empty(fdim)
            _eval_segments(I, F, seg0 + 3 * npos, nfrc, t, fv, fd1, fd2)
            if not _all_finite(fv):
                return BAD_REF
            if fmode == 1:
                f_d[:] = fv
            else:
                f_d = _mv(E_F, fv)
        # contact split (anti-windup and approach velocity while free)
        kc = k
        contact = np.ones(k, dtype=np.bool_)
        if cl_on:
            fF = _mtv(E_F, f)
            kc = 0
            for j in range(k):
                contact[j] = fF[j] > F[15]
                if contact[j]:
                    kc += 1
        E_Fc = np.empty((m, kc))
        E_Fa = np.empty((m, k - kc))
        ic = 0
        ia = 0
        for j in range(k):
            if contact[j]:
                E_Fc[:, ic] = E_F[:, j]
                ic += 1
            else:
                E_Fa[:, ia] = E_F[:, j]
                ia += 1
        z_F = S[sz_F:sz_F + m] if kc == k else np.zeros(m)
        J = _select(J6, rows) if m < 6 else J6
        Jdot = _select(J6dot, rows) if m < 6 else J6dot
        Jp, Ainv, P, Jpdot, info = _pinv_parts(J, Jdot, sing_mode, F[12], F[13], F[14])
        if info[3] != 0.0:
            out[n + 1], out[n + 2] = info[0], info[1]
            return SINGULAR
        if nm == 1:
            g, gdot = _manipulability_field(J6, J6dot, rows, J, Jdot, Jp, Jpdot, info[4],
                                            F[11])
        else:
            g, gdot = g_in, gdot_in
        K_P, D_P, I_P, K_F, I_F = F[1], F[2], F[3], F[4], F[5]
        K_n, I_n, D_v, v_app, K_app = F[6], F[7], F[8], F[9], F[10]
        dt = F[0]
        pdot = _mv(J, v)
        eP = F[oeP:oeP + m * m].reshape((m, m))
        eFc = F[oeF:oeF + m * m].reshape((m, m)) if kc == k else _outer(E_Fc)
        gv = np.empty(n)
        for i in range(n):
            gv[i] = g[i] - v[i]
        zP = np.empty(m)
        zF = np.empty(m)
        zn = np.empty(n)
        for i in range(m):
            sP = 0.0
            sF = 0.0
            for j in range(m):
                sP += eP[i, j] * e[j]
                sF += eFc[i, j] * (f_d[j] - f[j])
            zP[i] = S[i] + dt * sP
            zF[i] = z_F[i] + dt * sF
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += P[i, j] * gv[j]
            zn[i] = S[sz_n + i] + dt * s
        w1 = np.empty(m)
        c = np.empty(m)
        for i in range(m):
            w1[i] = a_ff[i] + K_P * e[i] + D_P * (pd_ref[i] - pdot[i]) + I_P * zP[i]
            c[i] = f_d[i] + K_F * (f_d[i] - f[i]) + I_F * zF[i] - D_v * pdot[i]
        a = np.empty(m)
        f_c = np.empty(m)
        for i in range(m):
            sa = 0.0
            sc = 0.0
            for j in range(m):
                sa += eP[i, j] * w1[j]
                sc += eFc[i, j] * c[j] + eP[i, j] * f[j]
            a[i] = sa
            f_c[i] = sc
        if k - kc > 0:
            a = a + _mv(E_Fa, K_app * (v_app - _mtv(E_Fa, pdot)))
        qdd = _flat_qdd(J, Jdot, Jp, Ainv, P, v, pdot, a, g, gdot, K_n, I_n, zn)
        tau = np.empty(n)
        for i in range(n):
            s = h[i]
            for j in range(n):
                s += M[i, j] * qdd[j]
            for r_ in range(m):
                s += J[r_, i] * f_c[r_]
            tau[i] = s
    else:
        J = _select(J6, rows) if m < 6 else J6
        Jdot = _select(J6dot, rows) if m < 6 else J6dot
        Jp, Ainv, P, Jpdot, info = _pinv_parts(J, Jdot, sing_mode, F[12], F[13], F[14])
        if info[3] != 0.0:
            out[n + 1], out[n + 2] = info[0], info[1]
            return SINGULAR
        if nm == 1:
            g, gdot = _manipulability_field(J6, J6dot, rows, J, Jdot, Jp, Jpdot, info[4],
                                            F[11])
        else:
            g, gdot = g_in, gdot_in
        K_P, D_P, M_P, K_F, D_F, M_F, K_n, D_n = (F[1], F[2], F[3], F[4], F[5], F[6], F[7],
                                                  F[8])
        pdot = _mv(J, v)
        eP = F[oeP:oeP + m * m].reshape((m, m))
        eF = F[oeF:oeF + m * m].reshape((m, m))
        wP = np.empty(m)
        wF = np.empty(m)
        for i in range(m):
            ed = pd_ref[i] - pdot[i]
            wP[i] = (D_P * ed + K_P * e[i] - f[i]) / M_P
            wF[i] = (D_F * ed + K_F * e[i] - f[i]) / M_F
        a = a_ff + _mv(eP, wP) + _mv(eF, wF)
        qdd = _flat_qdd(J, Jdot, Jp, Ainv, P, v, pdot, a, g, gdot, K_n / D_n, 0.0, v)
        tau = _mv(M, qdd) + h + _mtv(J, f)
        zP = S[0:m].copy()
        zF = S[sz_F:sz_F + m].copy()
        zn = S[sz_n:sz_n + n].copy()
    out[n + 1], out[n + 2], out[n + 3] = info[0], info[1], info[2]
    if info[3] != 0.0:
        return SINGULAR
    if not _all_finite(tau):
        return BAD_TAU
    nsat = 0
    tmax = 0.0
    for i in range(n):
        ti = tau[i]
        tmax = max(tmax, abs(ti))
        if sat_on:
            lim = F[olim + i]
            if ti > lim:
                ti = lim
                nsat += 1
            elif ti < -lim:
                ti = -lim
                nsat += 1
        out[i] = ti
    out[n] = nsat
    out[n + 4] = tmax
    # commit the state only now that the step succeeded
    S[0:m] = zP
    S[sz_F:sz_F + m] = zF
    S[sz_n:sz_n + n] = zn
    if filt_on:
        S[sff:sff + m] = f
        S[sff + m] = 1.0
    if pose and not hold and S[sRh + 9] < 0.5:
        for i in range(9):
            S[sRh + i] = Rhold.flat[i]
        S[sRh + 9] = 1.0
    return OK
