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
def _pinv_parts(J, Jdot, sing_mode, threshold, blend, max_factor):
    """J⁺, (JJᵀ+λ²)⁻¹, P_null, J̇⁺, info = (σ_min, σ_max, λ, status, manipulability)."""
    m, n = J.shape
    A = J @ J.T
    lam, W = np.linalg.eigh(A)
    info = np.zeros(5)
    smin = np.sqrt(max(lam[0], 0.0))
    smax = np.sqrt(max(lam[m - 1], 0.0))
    info[0], info[1] = smin, smax
    lam2 = 0.0
    if sing_mode == 1 and smax > 0.0:
        rho = smin / smax
        if rho < blend:
            lam2 = (max_factor * smax) ** 2 * (1.0 - (rho / blend) ** 2)
    elif not (smin >= threshold * smax) or smax == 0.0:
        info[3] = 1.0
        return np.zeros((n, m)), np.zeros((m, m)), np.zeros((n, n)), np.zeros((n, m)), info
    info[2] = np.sqrt(lam2)
    mval = 1.0
    for i in range(m):
        mval *= max(lam[i], 0.0)
    info[4] = np.sqrt(mval)
    Ainv = np.zeros((m, m))  # (JJᵀ + λ²)⁻¹
    Ainv0 = np.zeros((m, m))  # (JJᵀ)⁻¹
    for i in range(m):
        for j in range(m):
            s = 0.0
            s0 = 0.0
            for k in range(m):
                s += W[i, k] * W[j, k] / (lam[k] + lam2)
                s0 += W[i, k] * W[j, k] / lam[k]
            Ainv[i, j] = s
            Ainv0[i, j] = s0
    Jp = J.T @ Ainv
    P = -(J.T @ (Ainv0 @ J))
    for i in range(n):
        P[i, i] += 1.0
    Jpdot = -(Jp @ (Jdot @ Jp)) + P @ (Jdot.T @ Ainv)
    return Jp, Ainv, P, Jpdot, info


@njit(cache=True)
def _cross_cols(a, b, out, sign):
    """out[:, j] += sign · a[:, j] × b[:, j] for (3, n) arrays."""
    n = a.shape[1]
    for j in range(n):
        out[0, j] += sign * (a[1, j] * b[2, j] - a[2, j] * b[1, j])
        out[1, j] += sign * (a[2, j] * b[0, j] - a[0, j] * b[2, j])
        out[2, j] += sign * (a[0, j] * b[1, j] - a[1, j] * b[0, j])


@njit(cache=True)
def _manipulability_field(J6, J6dot, rows, J, Jdot, Jp, Jpdot, mval, kappa):
    """g = κ∇m and ġ = κ d/dt ∇m (see kinematics.manipulability_gradient)."""
    n = J6.shape[1]
    m = rows.shape[0]
    W = np.zeros((6, n))
    Wd = np.zeros((6, n))
    for a in range(m):
        for j in range(n):
            W[rows[a], j] = Jp[j, a]
            Wd[rows[a], j] = Jpdot[j, a]
    U, A, Ud, Ad = J6[:3], J6[3:], J6dot[:3], J6dot[3:]
    Wl, Wa, Wld, Wad = W[:3], W[3:], Wd[:3], Wd[3:]
    X = np.zeros((3, n))
    Xd = np.zeros((3, n))
    Y = np.zeros((3, n))
    Yd = np.zeros((3, n))
    Z = np.zeros((3, n))
    Zd = np.zeros((3, n))
    _cross_cols(U, Wl, X, 1.0)
    _cross_cols(Ud, Wl, Xd, 1.0)
    _cross_cols(U, Wld, Xd, 1.0)
    _cross_cols(Wl, A, Y, 1.0)
    _cross_cols(Wld, A, Yd, 1.0)
    _cross_cols(Wl, Ad, Yd, 1.0)
    _cross_cols(A, Wa, Z, 1.0)
    _cross_cols(Ad, Wa, Zd, 1.0)
    _cross_cols(A, Wad, Zd, 1.0)
    tr = np.zeros(n)
    trd = np.zeros(n)
    sx = np.zeros(3)
    sxd = np.zeros(3)
    for i in range(n - 1, -1, -1):  # suffix sums: S_i = Σ_{j≥i} X_j + Σ_{j>i} Z_j
        for k in range(3):
            sx[k] += X[k, i]
            sxd[k] += Xd[k, i]
        for k in range(3):
            tr[i] += A[k, i] * sx[k]
            trd[i] += Ad[k, i] * sx[k] + A[k, i] * sxd[k]
        for k in range(3):
            sx[k] += Z[k, i]
            sxd[k] += Zd[k, i]
    py = np.zeros(3)
    pyd = np.zeros(3)
    for i in range(n):  # prefix sums: P_i = Σ_{j<i} Y_j
        for k in range(3):
            tr[i] += U[k, i] * py[k]
            trd[i] += Ud[k, i] * py[k] + U[k, i] * pyd[k]
        for k in range(3):
            py[k] += Y[k, i]
            pyd[k] += Yd[k, i]
    t = 0.0
    for j in range(n):
        for a in range(m):
            t += Jp[j, a] * Jdot[a, j]
    mdot = mval * t
    return kappa * mval * tr, kappa * (mdot * tr + mval * trd)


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
