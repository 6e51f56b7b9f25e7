"""The whole compiled control step (the fast path's ``plan_step``).

References, errors, contact split, force filter, the laws for flat surfaces,
saturation and the state update in one numba call, driven by the packed plan of
:mod:`kdgc.plan`. Built on the kernels of :mod:`kdgc._kernels`; private.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._kernels import (
    _flat_qdd,
    _manipulability_field,
    _mtv,
    _mv,
    _outer,
    _pinv_parts,
    _select,
)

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
    # the joint-space split and the null field, shared by both laws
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
    contact = np.ones(k, dtype=np.bool_)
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
    if law == 0:  # the contact mask of this step (ctrl.in_contact)
        out[n + 5] = 1.0
        for j in range(k):
            out[n + 6 + j] = 1.0 if contact[j] else 0.0
    return OK
