"""The compiled control step (numba): one function for every law.

``step(t, q, v, f, J6, J6dot, I, B)`` runs everything after the
Pinocchio pass — references, the task-space split of the surface, the
joint-space split, the null field, the law, saturation, the diagnostics record
and the state update — reading the packed description of :mod:`kdgc.control.step`
through the named slots of :mod:`kdgc.control._layout`. It returns a status code
(``_layout.OK`` or the reason the step was rejected; the state is then
unchanged) and writes τ to the output part of ``B``.

The mathematics is that of the numpy reference, :mod:`kdgc.control.numpy_step` with
:mod:`kdgc.control.laws` (the tests hold the two to 1e-10), written as loops for
numba. What is a law's own — its task command from its gains — is its module's
``kernel`` (:mod:`kdgc.control.laws.hybrid`, ...), compiled in here; the rest (the splits,
the references, the null field, the force laws' front end: force reference, estimates,
contact mask, integrals; the joint map of the task command, saturation, the record) is
the step's. The pseudo-inverse comes from a Cholesky inverse of J Jᵀ away from
singularities (J⁺ = Jᵀ(JJᵀ)⁻¹, P_null = I − J⁺J) and from the SVD near them
(the formulas of :func:`kdgc.decomposition._split`). Private.
"""

from __future__ import annotations

import numpy as np
from numba import carray, farray, njit, types
from numba.extending import intrinsic

from kdgc._surface_kernel import compiled as _compiled_constraint
from kdgc.control import _normal_kernel, _pattern_kernel, _task_kernel
from kdgc.control._layout import (
    BAD_F,
    BAD_Q,
    BAD_REF,
    BAD_SHAPE,
    BAD_SURFACE,
    BAD_T,
    BAD_T_ORDER,
    BAD_TAU,
    BAD_V,
    F_CL_GAIN,
    F_CL_RAMP,
    F_CL_SPEED,
    F_CL_THRESHOLD,
    F_DT,
    F_FILTER_ALPHA,
    F_FRIC_ALPHA,
    F_FRIC_SPEED,
    F_KAPPA,
    F_NRM_ALPHA,
    F_NRM_BAND,
    F_POSTURE_GAIN,
    F_RING_BOUNCE,
    F_RING_BOUNCE_STEPS,
    F_RING_FAST,
    F_RING_FLOOR,
    F_RING_FORCE_MIN,
    F_RING_RATIO,
    F_RING_SLOW,
    F_RING_STEPS,
    F_SING_BLEND,
    F_SING_MAX_FACTOR,
    F_SING_THRESHOLD,
    F_STUCK_FORCE,
    F_STUCK_STEPS,
    F_TAN_ALPHA,
    F_TAN_MU,
    F_TAN_RADIUS,
    FRC_NONE,
    FRC_TASK,
    HOLD_FIRST,
    HOLD_FIXED,
    HOLD_PATH,
    I_CL,
    I_CONS,
    I_D,
    I_DAMP,
    I_DIAG,
    I_EDOT,
    I_FILT,
    I_FOBS,
    I_FORCE,
    I_FRC,
    I_FRIC,
    I_FSEG,
    I_HOLD,
    I_JMAP,
    I_K,
    I_KERNEL,
    I_L,
    I_M,
    I_MF,
    I_N,
    I_NEST,
    I_NFSEG,
    I_NGAIN,
    I_NPSEG,
    I_NQ,
    I_NRM,
    I_NULL,
    I_NW,
    I_ODAMP,
    I_OEF,
    I_OEFF,
    I_OEP,
    I_OFRIC,
    I_OGAIN,
    I_OINFO,
    I_OLIM,
    I_OMASK,
    I_OQREF,
    I_ORFIX,
    I_OTAU,
    I_PDIM,
    I_PH,
    I_PM,
    I_POS,
    I_POSE,
    I_PP,
    I_PR,
    I_PSEG,
    I_REC,
    I_ROW0,
    I_SAT,
    I_SFF,
    I_SING,
    I_SNE,
    I_SOB,
    I_SRG,
    I_SRH,
    I_STAMP,
    I_STF,
    I_STK,
    I_SURF,
    I_SZF,
    I_SZN,
    I_SZP,
    I_TAN,
    I_TASK,
    I_W0,
    I_XFRC,
    I_XNULL,
    I_XPOS,
    I_XSURF,
    JMAP_CONSISTENT,
    LAYOUT_STAMP,
    NNEST,
    NPATH,
    NSOB,
    NSRG,
    NTASK,
    NULL_MANIP,
    NULL_POSTURE,
    NULL_PYTHON,
    O_DEPTH,
    O_DETAIL,
    O_HYBRID_DONE,
    O_LAMBDA,
    O_NSAT,
    O_RECORDED,
    O_RING_NEW,
    O_SMAX,
    O_SMIN,
    O_SPEED,
    O_STUCK_NEW,
    O_TMAX,
    OK,
    OK_STUCK,
    R_CURVATURE,
    R_DAMPED,
    R_DAMPING,
    R_E_F,
    R_E_P,
    R_EFM,
    R_EPM,
    R_F_D,
    R_F_F,
    R_F_F_D,
    R_F_UNEXPLAINED,
    R_FORCE_GROWTH,
    R_G,
    R_IN_CONTACT,
    R_J,
    R_M,
    R_NORMAL_CONF,
    R_NORMAL_HAT,
    R_NORMAL_RATE,
    R_NULL_ERR,
    R_P_D,
    R_PHASE,
    R_PHI,
    R_RDOT_F,
    R_RINGING,
    R_SATURATED,
    R_STUCK,
    R_TANGENT_ERR,
    R_TAU_CMD_MAX,
    R_TAU_FRICTION,
    R_V,
    REF_NATIVE,
    REF_TASK,
    RING_BOUNCED,
    RING_GROWTH,
    SEG_ARC,
    SEG_CONSTANT,
    SEG_QUINTIC,
    SEG_SURFACE,
    SINGULAR,
    SOB_CLOCK_SET,
    SOB_CLOCK_T,
    SOB_ENGAGED,
    SOB_FLAG_OBS,
    SOB_FLAG_PREV,
    SOB_STUCK,
    SOB_STUCK_N,
    SOB_T,
    SOB_WARNED,
    SRG_BOUNCE,
    SRG_COUNT,
    SRG_SET,
    SRG_WARNED,
    STALE,
    SURF_ESTIMATED,
    SURF_FLAT,
    SURF_NATIVE,
    SURF_NONE,
    TAN_LOWPASS,
    TAN_OBSERVER,
)
from kdgc.control.laws import KERNELS, osc_joint_acceleration
from kdgc.control.policies import (
    RING_COUNT_CAP,
    RING_FAST,
    RING_SLOW,
    blend_reference,
    growth_rate,
    loss_threshold,
)
from kdgc.task_space import GRAD_TOL

_constraint = _compiled_constraint()
#: a surface path's evaluation: the functions SurfacePath.__call__ runs, compiled
_pattern = _pattern_kernel.make(njit(cache=True))
_surface_path = _pattern[0]
assert _pattern_kernel.NOUT <= NPATH
#: a surface task's references and state: the functions the numpy step runs, compiled
_task_start, _task_reference, _task_commit = _task_kernel.make(njit(cache=True), _pattern)[:3]
assert _task_kernel.NSTATE + _task_kernel.NOUT <= NTASK
_normal_start, _normal_estimate, _normal_plan = _normal_kernel.make(njit(cache=True))
assert _normal_kernel.NSTATE + _normal_kernel.NOUT <= NNEST


@intrinsic
def _as_pointer(typingctx, address):
    """The float64 pointer at an integer address (for :func:`_unowned`)."""
    sig = types.CPointer(types.float64)(types.intp)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

    return sig, codegen


@njit(cache=True, inline="always")
def _data_views(I, n):
    """M (n, n), h (n,), the tip rotation R (3, 3) and position p (3,) read in place from
    the controller's own ``pin.Data`` (data.M, data.nle, data.oMf[tip]), whose addresses
    the controller writes into I when it creates the data. Pinocchio's crba returns
    M symmetric and keeps it so in data.M; data.M and R are column-major."""
    M = carray(_as_pointer(I[I_PM]), (n, n))  # symmetric: its transpose is itself
    h = carray(_as_pointer(I[I_PH]), (n,))
    R = farray(_as_pointer(I[I_PR]), (3, 3))
    p = carray(_as_pointer(I[I_PP]), (3,))
    return M, h, R, p


@njit(cache=True, inline="always")
def _observer_slots(sob, m, n):
    """Offsets in B of the force observer's state after its NSOB scalars: the fusion
    state s (m), the last f_obs (m), v (n), τ (n), h (n) and M (n × n) of the last call."""
    o_s = sob + NSOB
    o_f = o_s + m
    o_v = o_f + m
    o_tau = o_v + n
    o_h = o_tau + n
    return o_s, o_f, o_v, o_tau, o_h, o_h + n


@njit(cache=True, inline="always")
def _observer_f0(sob, m, n):
    """Offset in B of ContactLoss.ramp's blend start f_0 (k) in the observers' state: after
    M (n × n) and the friction estimate (n) (layout.observer_offsets' "f0")."""
    return _observer_slots(sob, m, n)[5] + n * n + n


@njit(cache=True, inline="always")
def _unowned(B):
    """The contiguous vector B without numba's reference counting: views of it (the
    workspace, the state) and calls with it then cost a pointer computation instead of
    two atomic operations each. Valid while B is alive, i.e. during the call that B
    was passed to."""
    return carray(_as_pointer(B.ctypes.data), (B.shape[0],))


#: the inverse of JJᵀ is used only where σ_min/σ_max is certainly above this (cond JJᵀ
#: ≤ 1e4: J⁺ exact to about 1e-12); below it the SVD, whatever the singularity policy
FAST_RHO = 1e-2


# ------------------------------------------------------------------ small linear algebra
@njit(cache=True)
def _mm(A, B):
    """A B as a new array (the exact SVD path and the curved split; the common path
    writes into the workspace with :func:`_mm_to`)."""
    out = np.empty((A.shape[0], B.shape[1]))
    _mm_to(A, B, out)
    return out


@njit(cache=True)
def _norm(x):
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i] * x[i]
    return np.sqrt(s)


@njit(cache=True)
def _cross(a, b):
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@njit(cache=True)
def _all_finite(x):
    """Whether every entry of the vector x is finite."""
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return False
    return True


@njit(cache=True)
def _friction_cone(f_P, E_F, f, mu, radius, d, tk):
    """f_P (m,) scaled back into the friction cone of f in place, as laws.friction_cone
    (tk: k floats)."""
    _mv_to(E_F.T, f, tk)
    f_n = _norm(tk)
    m = f_P.shape[0]
    for lo, hi, bound in ((0, d, mu * f_n), (d, m, mu * radius * f_n)):
        if hi > lo:
            s = 0.0
            for i in range(lo, hi):
                s += f_P[i] * f_P[i]
            size = np.sqrt(s)
            if size > bound:
                c = bound / size
                for i in range(lo, hi):
                    f_P[i] = f_P[i] * c


# ------------------------------------------------------------------ joint-space split
@njit(cache=True)
def _pinv_svd(J, sing_mode, threshold, blend, max_factor, Jp, Ainv, P):
    """The exact path near singularities, as the numpy reference (decomposition._split):
    J⁺ = R diag(σ/(σ²+λ²)) Uᵀ, (JJᵀ+λ²)⁻¹ = U diag(1/(σ²+λ²)) Uᵀ and P_null = N Nᵀ
    (defined at the singularity itself) into Jp, Ainv, P; returns (σ_min, σ_max, λ,
    √det JJᵀ, singular), singular True where the policy "raise" rejects J."""
    m, n = J.shape
    U, Sv, Vt = np.linalg.svd(J)
    smin, smax = Sv[m - 1], Sv[0]
    sqrt_det = 1.0
    for i in range(m):
        sqrt_det *= Sv[i]
    lam2 = 0.0
    if sing_mode == 1 and smax > 0.0:
        rho = smin / smax
        if rho < blend:
            lam2 = (max_factor * smax) ** 2 * (1.0 - (rho / blend) ** 2)
    elif not (smin >= threshold * smax) or smax == 0.0:
        return smin, smax, 0.0, sqrt_det, True
    Ainv[:, :] = 0.0
    Jp[:, :] = 0.0
    P[:, :] = 0.0
    for k in range(m):
        d2 = Sv[k] ** 2 + lam2
        for i in range(m):
            for j in range(m):
                Ainv[i, j] += U[i, k] * U[j, k] / d2
        for i in range(n):
            for j in range(m):
                Jp[i, j] += Vt[k, i] * (Sv[k] / d2) * U[j, k]
    for k in range(m, n):
        for i in range(n):
            for j in range(n):
                P[i, j] += Vt[k, i] * Vt[k, j]
    return smin, smax, np.sqrt(lam2), sqrt_det, False


@njit(cache=True)
def _pinv_dot_to(Jdot, Jp, Ainv, P, X, Y, Jpdot):
    """J̇⁺ = −J⁺(J̇J⁺) + P_null(J̇ᵀ(JJᵀ + λ²)⁻¹) into Jpdot (X, Y: workspace)."""
    n, m = Jp.shape
    _mm_to(Jdot, Jp, X)
    _mm_to(Jdot.T, Ainv, Y)
    for i in range(n):
        for j in range(m):
            s = 0.0
            for c in range(m):
                s -= Jp[i, c] * X[c, j]
            for c in range(n):
                s += P[i, c] * Y[c, j]
            Jpdot[i, j] = s


# ------------------------------------------------------------------ null field
@njit(cache=True)
def _cross_at(a, b, j, out):
    """out += a[:, j] × b[:, j] (out (3,))."""
    out[0] += a[1, j] * b[2, j] - a[2, j] * b[1, j]
    out[1] += a[2, j] * b[0, j] - a[0, j] * b[2, j]
    out[2] += a[0, j] * b[1, j] - a[1, j] * b[0, j]


# ------------------------------------------------------------------ references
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
def _eval_segments(I, B, first, nseg, t, val, d1, d2, scratch):
    """A reference encoded as segments (type, dim, offset in B) into val, d1, d2; a surface
    path leaves its whole output (kdgc.control._pattern_kernel: p, ṗ, p̈, the surface frame
    F, ω, α) in scratch (NPATH,)."""
    pos = 0
    for s in range(nseg):
        typ = I[first + 3 * s]
        dim = I[first + 3 * s + 1]
        off = I[first + 3 * s + 2]
        if typ == SEG_CONSTANT:
            for i in range(dim):
                val[pos + i] = B[off + i]
                d1[pos + i] = 0.0
                d2[pos + i] = 0.0
        elif typ <= 2:  # quintic or LSPB segment from start to goal
            if typ == SEG_QUINTIC:
                sc, scd, scdd = _quintic(t, B[off + 2 * dim], B[off + 2 * dim + 1])
            else:
                sc, scd, scdd = _lspb(t, B[off + 2 * dim], B[off + 2 * dim + 1],
                                      B[off + 2 * dim + 2])
            for i in range(dim):
                st = B[off + i]
                delta = B[off + dim + i] - st
                val[pos + i] = st + sc * delta
                d1[pos + i] = scd * delta
                d2[pos + i] = scdd * delta
        elif typ == SEG_ARC:  # center (dim), radius, θ0, θ1, T, t0, u (dim), w (dim)
            R = B[off + dim]
            th0 = B[off + dim + 1]
            dth = B[off + dim + 2] - th0
            sc, scd, scdd = _quintic(t, B[off + dim + 3], B[off + dim + 4])
            th, thd, thdd = th0 + sc * dth, scd * dth, scdd * dth
            c, sn = np.cos(th), np.sin(th)
            ou = off + dim + 5
            ow = ou + dim
            for i in range(dim):
                radial = c * B[ou + i] + sn * B[ow + i]
                tangent = -sn * B[ou + i] + c * B[ow + i]
                val[pos + i] = B[off + i] + R * radial
                d1[pos + i] = R * thd * tangent
                d2[pos + i] = R * thdd * tangent - R * thd**2 * radial
        elif typ == SEG_SURFACE:  # a pattern on a surface (3 coordinates)
            _surface_path(B, off, t, scratch)
            for i in range(3):
                val[pos + i] = scratch[i]
                d1[pos + i] = scratch[3 + i]
                d2[pos + i] = scratch[6 + i]
        pos += dim


@njit(cache=True)
def _log3(R, out):
    """out = the rotation vector of R (3,) (the inverse of the exponential map)."""
    w0 = 0.5 * (R[2, 1] - R[1, 2])
    w1 = 0.5 * (R[0, 2] - R[2, 0])
    w2 = 0.5 * (R[1, 0] - R[0, 1])
    s = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)  # sin θ
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)  # cos θ
    th = np.arctan2(s, c)
    if c > -0.99:
        f = 0.5 + th * th / 12.0 + 7.0 * th**4 / 720.0 if s < 1e-6 else th / s
        out[0], out[1], out[2] = f * w0, f * w1, f * w2
        return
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


# ------------------------------------------------------------------ task-space split
@njit(cache=True)
def _constraints(I, B, p, pdot, k, d, phi, G, Gd):
    """φ (k,), J_φ (k, d) and J̇_φ = ∇²φ ṗ (k, d) of the native constraints (blocks of
    kdgc._surface_kernel at the offsets I[I[I_CONS] + c]); False where a gradient is
    undefined (the centre of a sphere, the axis of a cylinder)."""
    for c in range(k):
        phi[c], g0, g1, g2, h0, h1, h2, ok = _constraint(B, I[I[I_CONS] + c], p, pdot, d)
        if not ok:
            return False
        G[c, 0], G[c, 1], Gd[c, 0], Gd[c, 1] = g0, g1, h0, h1
        if d == 3:
            G[c, 2], Gd[c, 2] = g2, h2
    return True


@njit(cache=True)
def _tangent_basis(E_F):
    """E_P (d, d − k) from E_F (d, k), as task_space._tangent_basis."""
    d, k = E_F.shape
    out = np.empty((d, d - k))
    if d == 2:
        out[0, 0] = -E_F[1, 0]
        out[1, 0] = E_F[0, 0]
        return out
    if k == 2:
        t = _cross(E_F[:, 0].copy(), E_F[:, 1].copy())
        nt = _norm(t)
        for i in range(3):
            out[i, 0] = t[i] / nt
        return out
    n = E_F[:, 0].copy()
    i0 = 0
    for i in range(1, 3):
        if abs(n[i]) < abs(n[i0]):
            i0 = i
    t1 = -n * n[i0]
    t1[i0] += 1.0
    nt = _norm(t1)
    for i in range(3):
        t1[i] /= nt
    t2 = _cross(n, t1)
    for i in range(3):
        out[i, 0] = t1[i]
        out[i, 1] = t2[i]
    return out


@njit(cache=True)
def _split(G, Gd, with_dot):
    """(ok, E_P, E_F, Ė_P, Ė_F) of J_φ = G (k, d), J̇_φ = Gd, as
    task_space.split_from_constraint."""
    k, d = G.shape
    l = d - k
    E_Pd = np.zeros((d, l))
    E_Fd = np.zeros((d, k))
    if k == 1:
        g = G[0].copy()
        ng = _norm(g)
        if not ng > GRAD_TOL:
            return False, np.zeros((d, l)), np.zeros((d, k)), E_Pd, E_Fd
        E_F = np.empty((d, 1))
        for i in range(d):
            E_F[i, 0] = g[i] / ng
        E_P = _tangent_basis(E_F)
        if with_dot:
            nG = 0.0
            for i in range(d):
                nG += E_F[i, 0] * Gd[0, i]
            for i in range(d):
                E_Fd[i, 0] = (Gd[0, i] - E_F[i, 0] * nG) / ng
            GdE = _mm(Gd, E_P)  # (1, l)
            for i in range(d):
                for j in range(l):
                    E_Pd[i, j] = -(g[i] / ng**2) * GdE[0, j]
        return True, E_P, E_F, E_Pd, E_Fd
    S = _mm(G, G.T)
    lam, W = np.linalg.eigh(S)
    if not lam[0] > (GRAD_TOL**2) * max(lam[k - 1], 1.0):
        return False, np.zeros((d, l)), np.zeros((d, k)), E_Pd, E_Fd
    sq = np.sqrt(lam)
    S_isqrt = _mm(W / sq, W.T)
    E_F = _mm(G.T, S_isqrt)
    E_P = _tangent_basis(E_F)
    if with_dot:
        Sdot = _mm(Gd, G.T) + _mm(G, Gd.T)
        Bm = _mm(_mm(W.T, Sdot), W)
        for i in range(k):
            for j in range(k):
                Bm[i, j] /= sq[i] + sq[j]
        Xdot = _mm(_mm(W, Bm), W.T)  # d/dt S^(1/2)
        E_Fd = _mm(Gd.T, S_isqrt) - _mm(G.T, _mm(_mm(S_isqrt, Xdot), S_isqrt))
        G_pinv = _mm(G.T, _mm(S_isqrt, S_isqrt))
        E_Pd = -_mm(G_pinv, _mm(Gd, E_P))
    return True, E_P, E_F, E_Pd, E_Fd


@njit(cache=True)
def _embed(X, m, cols, identity):
    """X (d, c) in the first d rows of an (m, cols) array; the extra rows and columns
    hold an identity block when ``identity`` (the orientation rows of E_P)."""
    d, c = X.shape
    out = np.zeros((m, cols))
    for i in range(d):
        for j in range(c):
            out[i, j] = X[i, j]
    if identity:
        for i in range(m - d):
            out[d + i, c + i] = 1.0
    return out


# ------------------------------------------------------------------ workspace
@njit(cache=True, inline="always")
def _take(W, o, size):
    """A vector view of ``size`` floats of the workspace at o, and the next offset."""
    return W[o:o + size], o + size


@njit(cache=True, inline="always")
def _take2(W, o, rows, cols):
    """A C-contiguous (rows, cols) view of the workspace at o, and the next offset (a
    view of known layout: the compiler can vectorize the loops over it)."""
    return carray(_as_pointer(W.ctypes.data + 8 * o), (rows, cols)), o + rows * cols


@njit(cache=True)
def _mv_to(A, x, out):
    """out = A x."""
    m, n = A.shape
    for i in range(m):
        s = 0.0
        for j in range(n):
            s += A[i, j] * x[j]
        out[i] = s


@njit(cache=True)
def _mv2_to(A, x, C, y, out):
    """out = A x + C y."""
    for i in range(A.shape[0]):
        s = 0.0
        for j in range(A.shape[1]):
            s += A[i, j] * x[j]
        for j in range(C.shape[1]):
            s += C[i, j] * y[j]
        out[i] = s


@njit(cache=True)
def _norm_mv(A, x, rows):
    """‖(A x)[:rows]‖."""
    ss = 0.0
    for i in range(rows):
        s = 0.0
        for j in range(A.shape[1]):
            s += A[i, j] * x[j]
        ss += s * s
    return np.sqrt(ss)


@njit(cache=True)
def _mm_to(A, B, out):
    """out = A B."""
    m, kk = A.shape
    n = B.shape[1]
    for i in range(m):
        for j in range(n):
            s = 0.0
            for c in range(kk):
                s += A[i, c] * B[c, j]
            out[i, j] = s


@njit(cache=True)
def _proj_to(E, x, tmp, out):
    """out = E Eᵀ x (tmp: E.shape[1] floats)."""
    _mv_to(E.T, x, tmp)
    _mv_to(E, tmp, out)


@njit(cache=True)
def _pinv_fast(J, limit, A, L, Li, Ainv, Jp, P):
    """J⁺ = Jᵀ(JJᵀ)⁻¹, (JJᵀ)⁻¹ and P_null = I − J⁺J away from singularities, from a
    Cholesky factor of JJᵀ, into the given arrays: (ok, σ_min bound, σ_max bound,
    √det JJᵀ). σ_min ≥ 1/√tr((JJᵀ)⁻¹) and σ_max ≤ √tr(JJᵀ) are bounds (their ratio is
    at most m times too small), so the policy's threshold (and FAST_RHO) is certainly
    not crossed where the bound ratio clears ``limit``; ``ok`` is False otherwise (or
    where JJᵀ is not numerically positive definite): the caller then takes the SVD
    path, :func:`_pinv_svd`."""
    m, n = J.shape
    trA = 0.0
    for i in range(m):
        for j in range(i, m):
            s = 0.0
            for c in range(n):
                s += J[i, c] * J[j, c]
            A[i, j] = s
            A[j, i] = s
        trA += A[i, i]
    sqrt_det = 1.0
    for j in range(m):
        s = A[j, j]
        for c in range(j):
            s -= L[j, c] * L[j, c]
        if not s > 0.0:
            return False, 0.0, 0.0, 0.0
        L[j, j] = np.sqrt(s)
        sqrt_det *= L[j, j]
        for i in range(j + 1, m):
            s = A[i, j]
            for c in range(j):
                s -= L[i, c] * L[j, c]
            L[i, j] = s / L[j, j]
    for j in range(m):  # Li = L⁻¹ (lower triangular)
        for i in range(j):
            Li[i, j] = 0.0
        Li[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, m):
            s = 0.0
            for c in range(j, i):
                s -= L[i, c] * Li[c, j]
            Li[i, j] = s / L[i, i]
    trAi = 0.0
    for i in range(m):  # (JJᵀ)⁻¹ = Liᵀ Li
        for j in range(i, m):
            s = 0.0
            for c in range(j, m):
                s += Li[c, i] * Li[c, j]
            Ainv[i, j] = s
            Ainv[j, i] = s
        trAi += Ainv[i, i]
    smin, smax = 1.0 / np.sqrt(trAi), np.sqrt(trA)
    if not smin > limit * smax:
        return False, smin, smax, sqrt_det
    _mm_to(J.T, Ainv, Jp)  # J⁺ = Jᵀ (JJᵀ)⁻¹
    for i in range(n):  # P_null = I − J⁺J
        for j in range(i, n):
            s = 0.0
            for c in range(m):
                s += Jp[i, c] * J[c, j]
            P[i, j] = (1.0 if i == j else 0.0) - s
            P[j, i] = P[i, j]
    return True, smin, smax, sqrt_det


@njit(cache=True)
def _manipulability_to(J6, J6dot, rows, Jdot, Jp, Jpdot, mval, kappa, W, Wd, acc, g, gdot):
    """g = κ∇m and ġ = κ d/dt ∇m into g, gdot (as :func:`_manipulability_field`), with
    W, Wd (6, n) and acc (2n + 12) from the workspace."""
    n = J6.shape[1]
    m = rows.shape[0]
    W[:, :] = 0.0
    Wd[:, :] = 0.0
    acc[:] = 0.0
    for a in range(m):
        for j in range(n):
            W[rows[a], j] = Jp[j, a]
            Wd[rows[a], j] = Jpdot[j, a]
    U, A, Ud, Ad = J6[:3], J6[3:], J6dot[:3], J6dot[3:]
    Wl, Wa, Wld, Wad = W[:3], W[3:], Wd[:3], Wd[3:]
    sx = acc[2 * n:2 * n + 3]
    sxd = acc[2 * n + 3:2 * n + 6]
    py = acc[2 * n + 6:2 * n + 9]
    pyd = acc[2 * n + 9:2 * n + 12]
    for i in range(n - 1, -1, -1):  # S_i = Σ_{j≥i} u_j × w_j + Σ_{j>i} a_j × ω_j
        _cross_at(U, Wl, i, sx)
        _cross_at(Ud, Wl, i, sxd)
        _cross_at(U, Wld, i, sxd)
        t0 = 0.0
        t1 = 0.0
        for k in range(3):
            t0 += A[k, i] * sx[k]
            t1 += Ad[k, i] * sx[k] + A[k, i] * sxd[k]
        acc[i] = t0
        acc[n + i] = t1
        _cross_at(A, Wa, i, sx)
        _cross_at(Ad, Wa, i, sxd)
        _cross_at(A, Wad, i, sxd)
    for i in range(n):  # P_i = Σ_{j<i} w_j × a_j
        t0 = 0.0
        t1 = 0.0
        for k in range(3):
            t0 += U[k, i] * py[k]
            t1 += Ud[k, i] * py[k] + U[k, i] * pyd[k]
        acc[i] += t0
        acc[n + i] += t1
        _cross_at(Wl, A, i, py)
        _cross_at(Wld, A, i, pyd)
        _cross_at(Wl, Ad, i, pyd)
    t = 0.0
    for j in range(n):
        for a in range(m):
            t += Jp[j, a] * Jdot[a, j]
    mdot = mval * t
    for i in range(n):
        g[i] = kappa * mval * acc[i]
        gdot[i] = kappa * (mdot * acc[i] + mval * acc[n + i])


@njit(cache=True)
def _effective_masses(M, J, E_F, n, m, k, Lc, w, out):
    """out (k,) = (e_jᵀ J M⁻¹ Jᵀ e_j)⁻¹ [kg] for the columns e_j of E_F
    (laws.effective_masses), by a Cholesky factor Lc (n×n) of M; w: n floats."""
    for i in range(n):  # M = L Lᵀ
        for j in range(i + 1):
            s = M[i, j]
            for c in range(j):
                s -= Lc[i, c] * Lc[j, c]
            if i == j:
                Lc[i, i] = np.sqrt(s) if s > 0.0 else np.nan
            else:
                Lc[i, j] = s / Lc[j, j]
    for c in range(k):  # eᵀJ M⁻¹ Jᵀe = ‖L⁻¹ Jᵀe‖²
        for i in range(n):
            s = 0.0
            for a in range(m):
                s += J[a, i] * E_F[a, c]
            for j in range(i):
                s -= Lc[i, j] * w[j]
            w[i] = s / Lc[i, i]
        s = 0.0
        for i in range(n):
            s += w[i] * w[i]
        out[c] = 1.0 / s


@njit(cache=True)
def _record(I, B, force, n, m, d, k, l, pdim, e, f, f_d, phi, P, gv, lam, nsat, tmax, p_d,
            E_P, E_F, pdot, incontact, J, M, g, v, tl, tk, tm, stuck, residual, ringing,
            growth):
    """Write the diagnostics record (kdgc.control.diagnostics) of a successful step."""
    rec = I[I_REC]
    _mv_to(E_P.T, e, tl)
    for i in range(l):
        B[I[rec + R_E_P] + i] = tl[i]
    B[I[rec + R_TANGENT_ERR]] = _norm_mv(E_P, tl, d)  # ‖E_P E_Pᵀ e‖, position rows
    _mv_to(E_F.T, f, tk)
    for j in range(k):
        B[I[rec + R_F_F] + j] = tk[j]
        B[I[rec + R_PHI] + j] = phi[j]
    B[I[rec + R_NULL_ERR]] = _norm_mv(P, gv, n)  # ‖P_null (g − q̇)‖
    B[I[rec + R_DAMPING]] = lam
    B[I[rec + R_DAMPED]] = 1.0 if lam > 0.0 else 0.0
    B[I[rec + R_SATURATED]] = nsat
    B[I[rec + R_TAU_CMD_MAX]] = tmax
    for i in range(pdim):
        B[I[rec + R_P_D] + i] = p_d[i]
    if force:  # the laws that command a force (hybrid, osc)
        all_in = 1.0
        _mv_to(E_F.T, f_d, tk)
        for j in range(k):
            B[I[rec + R_F_F_D] + j] = tk[j]
            if incontact[j] < 0.5:
                all_in = 0.0
        _mv_to(E_F.T, pdot, tk)
        for j in range(k):
            B[I[rec + R_RDOT_F] + j] = tk[j]
        for i in range(m):
            B[I[rec + R_F_D] + i] = f_d[i]
        B[I[rec + R_IN_CONTACT]] = all_in
        B[I[rec + R_STUCK]] = 1.0 if stuck else 0.0
        B[I[rec + R_F_UNEXPLAINED]] = residual
        B[I[rec + R_RINGING]] = 1.0 if ringing > 0 else 0.0
        B[I[rec + R_FORCE_GROWTH]] = growth
    else:
        _mv_to(E_F.T, e, tk)
        for j in range(k):
            B[I[rec + R_E_F] + j] = tk[j]
    oJ, oM, oEP, oEF = I[rec + R_J], I[rec + R_M], I[rec + R_EPM], I[rec + R_EFM]
    for i in range(m):
        for j in range(n):
            B[oJ + i * n + j] = J[i, j]
        for j in range(l):
            B[oEP + i * l + j] = E_P[i, j]
        for j in range(k):
            B[oEF + i * k + j] = E_F[i, j]
    for i in range(n):
        for j in range(n):
            B[oM + i * n + j] = M[i, j]
        B[I[rec + R_G] + i] = g[i]
        B[I[rec + R_V] + i] = v[i]


# ------------------------------------------------------------------ the step
_VEC = types.Array(types.float64, 1, "A", readonly=True)
_MAT = types.Array(types.float64, 2, "A", readonly=True)
#: one signature for inputs of any layout and writeability (never compiled again for
#: a read-only buffer or a column slice); B is the controller's own buffer
STEP_SIGNATURE = types.int64(types.float64, _VEC, _VEC, _VEC, _MAT, _MAT,
                             types.Array(types.int64, 1, "A", readonly=True),
                             types.Array(types.float64, 1, "C"))


#: the operational-space law's joint acceleration: the numpy reference's own function
_osc_joint_acceleration = njit(cache=True)(osc_joint_acceleration)
#: the ringing monitor's growth rate: the numpy reference's own function
_growth_rate = njit(cache=True)(growth_rate)
_loss_threshold = njit(cache=True)(loss_threshold)
_blend_reference = njit(cache=True)(blend_reference)
#: the laws' task commands (kdgc.control.laws.KERNELS, the kernels in the laws' modules),
#: dispatched on I[I_KERNEL] in the step: a law with a kernel of its own adds a line there
_kernel0, _kernel1, _kernel2 = (njit(cache=True)(kernel) for kernel in KERNELS)


@njit([STEP_SIGNATURE], cache=True)
def step(t, q, v, f_in, J6, J6dot, I, B):
    """One control step (see the module docstring); returns a status code.

    Temporaries live in the workspace part of B (nothing is allocated on the common
    paths: flat surfaces, the compiled references and null objectives)."""
    if I[I_STAMP] != LAYOUT_STAMP:
        return STALE
    n_, m_ = I[I_N], I[I_M]
    if (q.shape[0] != I[I_NQ] or v.shape[0] != n_ or f_in.shape[0] != m_
            or J6.shape[0] != 6 or J6.shape[1] != n_ or J6dot.shape[0] != 6
            or J6dot.shape[1] != n_):
        return BAD_SHAPE
    M, h, Rtip, p = _data_views(I, n_)
    B = _unowned(B)
    if not np.isfinite(t):
        return BAD_T
    if not _all_finite(q):
        return BAD_Q
    if not _all_finite(v):
        return BAD_V
    if not _all_finite(f_in):
        return BAD_F
    sob_ = I[I_SOB]  # t must not go backwards (a repeated t is a step at the same instant)
    if B[sob_ + SOB_CLOCK_SET] > 0.5 and t < B[sob_ + SOB_CLOCK_T]:
        return BAD_T_ORDER
    if I[I_DAMP] != 0:  # the URDF's joint damping: h + D v, into data.nle (fresh each call)
        od = I[I_ODAMP]
        for j in range(n_):
            h[j] += B[od + j] * v[j]
    n, m, d, k, l = I[I_N], I[I_M], I[I_D], I[I_K], I[I_L]
    pose, pdim = I[I_POSE], I[I_PDIM]
    rows = I[I_ROW0:I_ROW0 + m]
    oi = I[I_OINFO]
    W = B[I[I_W0]:I[I_W0] + I[I_NW]]  # the workspace
    o = 0
    # ---- the compensated joint friction τ̂_f, added to h (laws.friction_observer)
    tf, o = _take(W, o, n)
    tf[:] = 0.0
    if I[I_FRIC] != 0:
        of = I[I_OFRIC]
        if I[I_FOBS] != 0:  # the observer: the residual of the last period, within ±F_c
            sob = I[I_SOB]
            o_s, o_f, o_v, o_tau, o_h, o_M = _observer_slots(sob, m, n)
            o_fr = o_M + n * n
            dt_k = t - B[sob + SOB_T]
            if B[sob + SOB_FLAG_PREV] > 0.5 and 0.5 * B[F_DT] <= dt_k <= 2.0 * B[F_DT]:
                alpha_f = B[F_FRIC_ALPHA]
                for i in range(n):
                    s = 0.0
                    for j in range(n):
                        s += (M[i, j] + B[o_M + i * n + j]) * (v[j] - B[o_v + j])
                    jtf = 0.0
                    for ir in range(m):
                        jtf += J6[rows[ir], i] * f_in[ir]
                    # (the stored h has the last estimate in it: its model part is h − τ̂_f)
                    res_f = (B[o_tau + i] - 0.5 * (h[i] + B[o_h + i] - B[o_fr + i])
                             - 0.5 * s / dt_k)
                    est_f = alpha_f * B[o_fr + i] + (1.0 - alpha_f) * (res_f - jtf)
                    tf[i] = min(max(est_f, -B[of + i]), B[of + i])
            else:  # held where the last call is not one period back
                for i in range(n):
                    tf[i] = B[o_fr + i]
        else:  # the model: F_c tanh(v / v_s)
            vs = B[F_FRIC_SPEED]
            for i in range(n):
                tf[i] = B[of + i] * np.tanh(v[i] / vs)
        for i in range(n):
            h[i] += tf[i]
    # ---- kinematics of the tip
    J, o = _take2(W, o, m, n)
    Jdot, o = _take2(W, o, m, n)
    for a in range(m):
        for j in range(n):
            J[a, j] = J6[rows[a], j]
            Jdot[a, j] = J6dot[rows[a], j]
    pdot, o = _take(W, o, m)
    _mv_to(J, v, pdot)
    # ---- task-space split E_P (m, l), E_F (m, k), Ė (only when curved), φ (k)
    surf = I[I_SURF]
    curved = False
    # an unknown surface (kdgc.control._normal_kernel): its pending state and its output
    nst, o = _take(W, o, _normal_kernel.NSTATE)
    nout, o = _take(W, o, _normal_kernel.NOUT)
    phi, o = _take(W, o, k)
    G, o = _take2(W, o, k, d)
    Gd, o = _take2(W, o, k, d)
    if surf == SURF_NONE:
        E_P, o = _take2(W, o, m, m)
        E_P[:, :] = 0.0
        for i in range(m):
            E_P[i, i] = 1.0
        E_F, o = _take2(W, o, m, 0)
        E_Pd, E_Fd = E_P, E_F  # unused (not curved)
    elif surf == SURF_FLAT:
        E_P = B[I[I_OEP]:I[I_OEP] + m * l].reshape((m, l))
        E_F = B[I[I_OEF]:I[I_OEF] + m * k].reshape((m, k))
        E_Pd, E_Fd = E_P, E_F  # unused (not curved)
        _constraints(I, B, p, pdot, k, d, phi, G, Gd)
    else:
        if surf == SURF_ESTIMATED:  # an unknown surface: its normal estimate's split
            for i in range(_normal_kernel.NSTATE):
                nst[i] = B[I[I_SNE] + i]
            if not nst[_normal_kernel.S_SET] > 0.5:
                _normal_start(B, I[I_NEST], nst, 0, p)
            _normal_estimate(B, I[I_NEST], nst, 0, t, p, pdot, f_in, B[F_DT], nout)
            phi[0] = nout[_normal_kernel.O_PHI]
            for i in range(3):
                G[0, i] = nout[_normal_kernel.O_N + i]
                Gd[0, i] = nout[_normal_kernel.O_RATE + i]
        elif surf == SURF_NATIVE:
            if not _constraints(I, B, p, pdot, k, d, phi, G, Gd):
                return BAD_SURFACE
        else:  # SURF_PYTHON: φ, J_φ, ∇²φ evaluated in Python at this p
            xs = I[I_XSURF]
            for c in range(k):
                phi[c] = B[xs + c]
                for i in range(d):
                    G[c, i] = B[xs + k + c * d + i]
                    s = 0.0
                    for j in range(d):
                        s += B[xs + k + k * d + (c * d + i) * d + j] * pdot[j]
                    Gd[c, i] = s
        curved = I[I_EDOT] != 0
        ok, E_P3, E_F3, E_Pd3, E_Fd3 = _split(G, Gd, curved)
        if not ok:
            return BAD_SURFACE
        E_P = _embed(E_P3, m, l, True)
        E_F = _embed(E_F3, m, k, False)
        E_Pd = _embed(E_Pd3, m, l, False)
        E_Fd = _embed(E_Fd3, m, k, False)
    # ---- position reference: e = p_d − p, ṗ_d, p̈_d in task coordinates
    e, o = _take(W, o, m)
    pd_ref, o = _take(W, o, m)
    a_ff, o = _take(W, o, m)
    p_d, o = _take(W, o, pdim)
    Rd, o = _take2(W, o, 3, 3)
    e[:] = 0.0
    pd_ref[:] = 0.0
    a_ff[:] = 0.0
    path, o = _take(W, o, NPATH)  # a surface path's output
    # a surface task (kdgc.control._task_kernel): its pending state and its output
    tst, o = _take(W, o, _task_kernel.NSTATE)
    tout, o = _take(W, o, _task_kernel.NOUT)
    task = I[I_TASK] >= 0
    task_contact = False  # (the step's contact test, for the task's first contact)
    if task:
        for i in range(_task_kernel.NSTATE):
            tst[i] = B[I[I_STK] + i]
    if I[I_POS] == REF_TASK:  # the task's references at t (its state: the first contact)
        if not tst[_task_kernel.S_SET] > 0.5:
            _task_start(B, I[I_TASK], tst, 0, t, p, Rtip)
        _task_reference(B, I[I_TASK], tst, 0, t, tout)
        for i in range(3):
            p_d[i] = tout[_task_kernel.O_P + i]
            pd_ref[i] = tout[_task_kernel.O_V + i]
            a_ff[i] = tout[_task_kernel.O_A + i]
            if pose:
                pd_ref[3 + i] = tout[_task_kernel.O_W + i]
                a_ff[3 + i] = tout[_task_kernel.O_AL + i]
                for j in range(3):
                    Rd[i, j] = tout[_task_kernel.O_R + 3 * i + j]
        if not (_all_finite(p_d) and _all_finite(pd_ref) and _all_finite(a_ff)):
            return BAD_REF
    elif I[I_POS] == REF_NATIVE:
        _eval_segments(I, B, I[I_PSEG], I[I_NPSEG], t, p_d, pd_ref, a_ff, path)
        if not (_all_finite(p_d) and _all_finite(pd_ref) and _all_finite(a_ff)):
            return BAD_REF
        if pose and I[I_HOLD] == HOLD_PATH:  # R_d = F T, (ω, α) of the surface frame
            src = I[I_ORFIX]
            for i in range(3):
                pd_ref[3 + i] = path[18 + i]
                a_ff[3 + i] = path[21 + i]
                for j in range(3):
                    Rd[i, j] = (path[9 + 3 * i] * B[src + j] + path[10 + 3 * i] * B[src + 3 + j]
                                + path[11 + 3 * i] * B[src + 6 + j])
            if not (_all_finite(pd_ref) and _all_finite(a_ff) and _all_finite(path[9:18])):
                return BAD_REF
        elif pose:
            hold = I[I_HOLD]
            srh = I[I_SRH]
            if hold == HOLD_FIXED:
                src = I[I_ORFIX]
            elif B[srh + 9] > 0.5:  # HOLD_FIRST, held since the first step
                src = srh
            else:
                src = -1
            for i in range(3):
                for j in range(3):
                    Rd[i, j] = Rtip[i, j] if src < 0 else B[src + 3 * i + j]
    else:  # evaluated in Python: value, d/dt, d²/dt² (pose: p, twist, acc, then R_d)
        xp = I[I_XPOS]
        for i in range(pdim):
            p_d[i] = B[xp + i]
        for i in range(m):
            pd_ref[i] = B[xp + pdim + i]
            a_ff[i] = B[xp + pdim + m + i]
        if pose:
            for i in range(3):
                for j in range(3):
                    Rd[i, j] = B[xp + pdim + 2 * m + 3 * i + j]
        if not (_all_finite(p_d) and _all_finite(pd_ref) and _all_finite(a_ff)):
            return BAD_REF
    for i in range(pdim):
        e[i] = p_d[i] - p[i]
    if (surf == SURF_ESTIMATED and I[I_FORCE] != 0
            and B[I[I_NEST] + _normal_kernel.P_PLAN] > 0.5):  # the reference in plan view
        _normal_plan(B, I[I_NEST], pdot, e, pd_ref, a_ff)
    if pose:
        Rerr, o = _take2(W, o, 3, 3)  # R_d R_tipᵀ
        for i in range(3):
            for j in range(3):
                Rerr[i, j] = (Rd[i, 0] * Rtip[j, 0] + Rd[i, 1] * Rtip[j, 1]
                              + Rd[i, 2] * Rtip[j, 2])
        _log3(Rerr, e[3:6])
    # ---- measured force, optionally low-pass filtered
    f, o = _take(W, o, m)
    sff = I[I_SFF]
    if I[I_FILT] != 0 and B[sff + m] > 0.5:
        alpha = B[F_FILTER_ALPHA]
        for i in range(m):
            f[i] = alpha * B[sff + i] + (1.0 - alpha) * f_in[i]
    else:
        f[:] = f_in
    # ---- joint-space split: J⁺, P_null (and J̇⁺ for the manipulability field)
    null = I[I_NULL]
    sing = I[I_SING]
    limit = max(B[F_SING_BLEND] if sing == 1 else B[F_SING_THRESHOLD], FAST_RHO)
    A_, o = _take2(W, o, m, m)
    L_, o = _take2(W, o, m, m)
    Li_, o = _take2(W, o, m, m)
    Ainv, o = _take2(W, o, m, m)
    Jp, o = _take2(W, o, n, m)
    P, o = _take2(W, o, n, n)
    X_, o = _take2(W, o, m, m)
    Y_, o = _take2(W, o, n, m)
    Jpdot, o = _take2(W, o, n, m)
    fast, smin, smax, sqrt_det = _pinv_fast(J, limit, A_, L_, Li_, Ainv, Jp, P)
    lam = 0.0
    if not fast:  # near the policy's limit: the SVD, as the reference
        smin, smax, lam, sqrt_det, singular = _pinv_svd(
            J, sing, B[F_SING_THRESHOLD], B[F_SING_BLEND], B[F_SING_MAX_FACTOR], Jp, Ainv, P)
        if singular:
            B[oi + O_SMIN], B[oi + O_SMAX] = smin, smax
            return SINGULAR
    if null == NULL_MANIP:
        _pinv_dot_to(Jdot, Jp, Ainv, P, X_, Y_, Jpdot)
    # ---- the null field g (q̇_null,d = Nᵀg) and ġ
    g, o = _take(W, o, n)
    gdot, o = _take(W, o, n)
    if null == NULL_MANIP:
        W6, o = _take2(W, o, 6, n)
        W6d, o = _take2(W, o, 6, n)
        acc, o = _take(W, o, 2 * n + 12)
        _manipulability_to(J6, J6dot, rows, Jdot, Jp, Jpdot, sqrt_det, B[F_KAPPA], W6, W6d,
                           acc, g, gdot)
    elif null == NULL_POSTURE:
        gain, oq = B[F_POSTURE_GAIN], I[I_OQREF]
        for i in range(n):
            g[i] = gain * (B[oq + i] - q[i])
            gdot[i] = -gain * v[i]
    elif null == NULL_PYTHON:
        xn = I[I_XNULL]
        for i in range(n):
            g[i] = B[xn + i]
            gdot[i] = B[xn + n + i]
    else:
        g[:] = 0.0
        gdot[:] = 0.0
    gv, o = _take(W, o, n)
    for i in range(n):
        gv[i] = g[i] - v[i]
    # ---- the law: task acceleration command a (m,), force command f_c (m,), null rate
    a, o = _take(W, o, m)
    f_c, o = _take(W, o, m)
    f_d, o = _take(W, o, m)
    f_tan, o = _take(W, o, m)  # the tangential force fed back (hybrid law)
    dv, o = _take(W, o, n)  # the tangential observer: Δv/Δt, the residual torque,
    rob, o = _take(W, o, n)  # f_obs, its prediction, the new low-pass state
    fob, o = _take(W, o, m)
    fpr, o = _take(W, o, m)
    snew, o = _take(W, o, m)
    fl, o = _take(W, o, m)  # the force the force loop reads (hybrid law)
    fl[:] = f
    obs_ok = False
    stuck = False
    residual = 0.0
    tk, o = _take(W, o, max(k, 1))
    tl, o = _take(W, o, max(l, 1))
    tm, o = _take(W, o, m)
    contact = B[I[I_OMASK]:I[I_OMASK] + k]  # written (as 0/1) only if the step succeeds
    incontact, o = _take(W, o, k)
    zP, o = _take(W, o, m)
    zF, o = _take(W, o, m)
    zn, o = _take(W, o, n)
    zP[:] = B[I[I_SZP]:I[I_SZP] + m]
    zF[:] = B[I[I_SZF]:I[I_SZF] + m]
    zn[:] = B[I[I_SZN]:I[I_SZN] + n]
    f_d[:] = 0.0
    dt = B[F_DT]
    force = I[I_FORCE] != 0
    srg = I[I_SRG]  # the ringing monitor's state, its update, its output
    nrg = NSRG + 4 * k
    rnew, o = _take(W, o, nrg)
    for i in range(nrg):
        rnew[i] = B[srg + i]
    ringing = 0  # which of its tests fired: 0, RING_GROWTH or RING_BOUNCED
    growth = 0.0
    t_engaged = B[sob_ + SOB_ENGAGED]  # when the force loop last engaged (ContactLoss.ramp)
    rf0, o = _take(W, o, max(k, 1))  # the blend's start f_0 along E_F (k)
    of0_ = _observer_f0(sob_, m, n)
    for j in range(k):
        rf0[j] = B[of0_ + j]
    if force:  # the force front end of the laws that command a force (hybrid, osc)
        frc = I[I_FRC]
        if frc != FRC_NONE:
            fdim = m if frc == FRC_TASK else k
            fv, o = _take(W, o, fdim)
            if I[I_NFSEG] > 0:  # native segments
                fd1, o = _take(W, o, fdim)
                fd2, o = _take(W, o, fdim)
                _eval_segments(I, B, I[I_FSEG], I[I_NFSEG], t, fv, fd1, fd2, path)
                if not _all_finite(fv):
                    return BAD_REF
            else:  # evaluated in Python
                for i in range(fdim):
                    fv[i] = B[I[I_XFRC] + i]
            if frc == FRC_TASK:
                f_d[:] = fv
            else:
                _mv_to(E_F, fv, f_d)
        if task:  # the task's force along the normal (k = 1)
            for i in range(m):
                f_d[i] = E_F[i, 0] * tout[_task_kernel.O_FN]
        # the force observer (either estimate) and the estimates, world axes
        # (laws.tangential_observer, observer_prediction, fused_estimate): f_tan, the
        # tangential force fed back; fl, the force the force loop reads (the sensor, or
        # along E_F the normal estimate)
        stf, tan, sob = I[I_STF], I[I_TAN], I[I_SOB]
        nrm = I[I_NRM] != 0
        alpha_t, alpha_n = B[F_TAN_ALPHA], B[F_NRM_ALPHA]
        dt_k = t - B[sob + SOB_T]
        observing = tan == TAN_OBSERVER or nrm
        if observing and B[sob + SOB_FLAG_PREV] > 0.5:
            obs_ok = 0.5 * dt <= dt_k <= 2.0 * dt  # one period after the last call
        o_s, o_f, o_v, o_tau, o_h, o_M = _observer_slots(sob, m, n)
        stuck_n = B[sob + SOB_STUCK_N] if observing else 0.0  # the stuck-arm detector
        if obs_ok:
            for i in range(n):
                dv[i] = (v[i] - B[o_v + i]) / dt_k
            for i in range(n):  # τ_prev − ½(h + h_prev) − ½(M + M_prev) Δv/Δt
                s = 0.0
                for j in range(n):
                    s += (M[i, j] + B[o_M + i * n + j]) * dv[j]
                rob[i] = B[o_tau + i] - 0.5 * (h[i] + B[o_h + i]) - 0.5 * s
            _mv_to(Jp.T, rob, fob)  # f_obs = J⁺ᵀ r
            s = 0.0  # ‖f_obs − f‖: what the observer sees that the sensor does not
            for i in range(m):
                s += (fob[i] - f[i]) ** 2
            residual = np.sqrt(s)
            stuck_n = stuck_n + 1.0 if residual > B[F_STUCK_FORCE] else 0.0
        stuck = observing and stuck_n >= B[F_STUCK_STEPS]
        fuse = obs_ok and not stuck  # (a stuck arm: the sensor alone, s held)
        if fuse:
            pred = B[sob + SOB_FLAG_OBS] > 0.5
            for i in range(m):  # predicted half a period ahead
                fpr[i] = 2.0 * fob[i] - B[o_f + i] if pred else fob[i]
            snew[:] = 0.0
        if tan == TAN_OBSERVER and fuse:  # fused with the sensor along E_P
            for i in range(m):
                tm[i] = alpha_t * B[o_s + i] + (1.0 - alpha_t) * (f[i] - fpr[i])
            _proj_to(E_P, tm, tl, snew)
            _proj_to(E_P, fpr, tl, f_tan)
            for i in range(m):
                f_tan[i] += snew[i]
        elif tan == TAN_LOWPASS and B[stf + m] > 0.5:
            for i in range(m):
                tm[i] = alpha_t * B[stf + i] + (1.0 - alpha_t) * f[i]
            _proj_to(E_P, tm, tl, f_tan)
        else:
            _proj_to(E_P, f, tl, f_tan)
        if tan != 0:  # a tangential force is friction: inside the cone (laws.friction_cone)
            _friction_cone(f_tan, E_F, f, B[F_TAN_MU], B[F_TAN_RADIUS], d, tk)
        if nrm and fuse:  # fused with the sensor along E_F (a and f_c: scratch here)
            for i in range(m):
                tm[i] = alpha_n * B[o_s + i] + (1.0 - alpha_n) * (f[i] - fpr[i])
            _proj_to(E_F, tm, tk, a)
            _proj_to(E_F, fpr, tk, tm)
            for i in range(m):
                snew[i] += a[i]
                tm[i] += a[i]  # f̂_F, then within ±band of the sensor (laws.normal_band)
            _mv_to(E_F.T, f, tk)
            band = B[F_NRM_BAND]
            for j in range(k):
                s = 0.0
                for i in range(m):
                    s += E_F[i, j] * tm[i]
                tk[j] += min(max(s - tk[j], -band), band)
            _mv_to(E_F, tk, a)  # the band-limited f̂_F
            _proj_to(E_F, f, tk, f_c)
            for i in range(m):
                fl[i] = f[i] - f_c[i] + a[i]
        all_in = True
        _mv_to(E_F.T, fl, tk)  # E_Fᵀ f, as the force loop reads it
        was_in = True  # engaged at the last period (the contact mask of the last step)
        for j in range(k):
            if not contact[j] > 0.5:
                was_in = False
        thr_loss = _loss_threshold(B[F_CL_THRESHOLD], B[F_CL_RAMP], t, t_engaged, was_in)
        for j in range(k):
            incontact[j] = 1.0
            if I[I_CL] != 0 and not tk[j] > thr_loss:
                incontact[j] = 0.0
                all_in = False
        task_contact = all_in
        if task and tout[_task_kernel.O_VELOCITY] > 0.5:  # the task's velocity mode
            for j in range(k):
                incontact[j] = 0.0
            all_in = False
        if not all_in:
            zF[:] = 0.0  # anti-windup: the force integral restarts from zero
        # the force reference blended in after the loop engages (policies.blend_reference)
        if I[I_CL] != 0 and B[F_CL_RAMP] > 0.0 and k > 0 and all_in:
            t_engaged = _blend_reference(E_F, fl, f_d, rf0, tk, t, t_engaged,
                                         B[F_CL_THRESHOLD], B[F_CL_RAMP], was_in)
        # integrals of E_PE_Pᵀe, E_FcE_Fcᵀ(f_d − f), P_null(g − q̇) at the control rate
        if not stuck:  # (anti-windup: held while the arm is stuck)
            _proj_to(E_P, e, tl, tm)
            for i in range(m):
                zP[i] += dt * tm[i]
        for j in range(k):
            if incontact[j] > 0.5:
                s = 0.0
                for i in range(m):
                    s += E_F[i, j] * (f_d[i] - fl[i])
                for i in range(m):
                    zF[i] += dt * E_F[i, j] * s
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += P[i, j] * gv[j]
            zn[i] += dt * s
        # the force loop's ringing monitor (numpy_step.ringing_monitor): tk = ε = E_Fᵀ(f_d − f)
        if not all_in or k == 0:
            rnew[SRG_SET] = 0.0
            rnew[SRG_COUNT] = 0.0
            rnew[SRG_BOUNCE] = 0.0
        else:
            for j in range(k):
                s = 0.0
                for i in range(m):
                    s += E_F[i, j] * (f_d[i] - fl[i])
                tk[j] = s
            nseen = B[srg + SRG_SET]  # this is the nseen-th increment in contact
            if nseen > 0.5:
                af = min(B[F_RING_FAST], 1.0 - 1.0 / nseen)  # (the mean so far, first)
                asl = min(B[F_RING_SLOW], 1.0 - 1.0 / nseen)
                fmin2 = B[F_RING_FORCE_MIN] * B[F_RING_FORCE_MIN]
                bounce2 = B[F_RING_BOUNCE] * B[F_RING_BOUNCE]
                rmax = -np.inf
                above = False
                bounce = False
                for j in range(k):
                    d2 = (tk[j] - B[srg + NSRG + j]) ** 2
                    ps = af * B[srg + NSRG + k + j] + (1.0 - af) * d2
                    pl = asl * B[srg + NSRG + 2 * k + j] + (1.0 - asl) * d2
                    fdj = 0.0  # the demanded force E_Fᵀ f_d along j
                    for i in range(m):
                        fdj += E_F[i, j] * f_d[i]
                    pd = af * B[srg + NSRG + 3 * k + j] + (1.0 - af) * fdj * fdj
                    rnew[NSRG + k + j] = ps
                    rnew[NSRG + 2 * k + j] = pl
                    rnew[NSRG + 3 * k + j] = pd
                    r = ps / pl if pl > 0.0 else 1.0
                    rmax = max(rmax, r)
                    if np.sqrt(ps) > B[F_RING_FLOOR] and r > B[F_RING_RATIO]:
                        above = True
                    if ps > bounce2 * max(pd, fmin2):
                        bounce = True
                rnew[SRG_SET] = min(nseen + 1.0, RING_COUNT_CAP)
                growth = _growth_rate(rmax, RING_FAST, RING_SLOW)
                rnew[SRG_COUNT] = B[srg + SRG_COUNT] + 1.0 if above else 0.0
                rnew[SRG_BOUNCE] = B[srg + SRG_BOUNCE] + 1.0 if bounce else 0.0
            else:
                rnew[SRG_SET] = 1.0
                rnew[SRG_COUNT] = 0.0
                rnew[SRG_BOUNCE] = 0.0
            for j in range(k):
                rnew[NSRG + j] = tk[j]
            if rnew[SRG_COUNT] >= B[F_RING_STEPS]:
                ringing = RING_GROWTH
            elif rnew[SRG_BOUNCE] >= B[F_RING_BOUNCE_STEPS]:
                ringing = RING_BOUNCED
    if task and not force:  # the task's contact test: the force along E_F above f_th
        _mv_to(E_F.T, f, tk)
        task_contact = True
        for j in range(k):
            if not tk[j] > B[I[I_TASK] + _task_kernel.K_THRESHOLD]:
                task_contact = False
    mF, o = _take(W, o, max(k, 1))  # the effective mass along each force direction
    if force and k > 0 and I[I_MF] != 0:  # (only for gains that follow it)
        Lc, o = _take2(W, o, n, n)
        wv, o = _take(W, o, n)
        _effective_masses(M, J, E_F, n, m, k, Lc, wv, mF)
    # ---- the law's task command (kdgc.control.laws: the kernel in the law's module): a (m,),
    # f_c (m,) and the null loop's gains
    G = B[I[I_OGAIN]:I[I_OGAIN] + I[I_NGAIN]]
    v_app, K_app = B[F_CL_SPEED], B[F_CL_GAIN]
    if task:  # (the task's velocity along E_F: the approach, or the retract away from it)
        v_app = tout[_task_kernel.O_SPEED]
    if I[I_KERNEL] == 0:
        K, In = _kernel0(G, m, k, l, curved, E_P, E_F, E_Pd, E_Fd, e, pd_ref, pdot, a_ff, fl,
                         f_d, f_tan, zP, zF, incontact, v_app, K_app, mF, a, f_c, tm, tl, tk)
    elif I[I_KERNEL] == 1:
        K, In = _kernel1(G, m, k, l, curved, E_P, E_F, E_Pd, E_Fd, e, pd_ref, pdot, a_ff, fl,
                         f_d, f_tan, zP, zF, incontact, v_app, K_app, mF, a, f_c, tm, tl, tk)
    else:
        K, In = _kernel2(G, m, k, l, curved, E_P, E_F, E_Pd, E_Fd, e, pd_ref, pdot, a_ff, fl,
                         f_d, f_tan, zP, zF, incontact, v_app, K_app, mF, a, f_c, tm, tl, tk)
    qdd, o = _take(W, o, n)
    if I[I_JMAP] == JMAP_CONSISTENT:
        # ---- q̈_c = J̄(a − J̇q̇) + (I − J̄J) a0, a0 = ġ + K gv + I z_n: the very function
        # the numpy reference calls (laws.osc_joint_acceleration)
        a0, o = _take(W, o, n)
        for j in range(n):
            a0[j] = gdot[j] + K * gv[j] + In * zn[j]
        qdd[:] = _osc_joint_acceleration(M, J, Jdot, v, a, a0)
    else:
        # ---- q̈_c = J⁺(a − J̇q̇ + ĖEᵀṗ) + P_null w, w = ġ + K gv − J̇ᵀJ⁺ᵀgv + I z_n (laws)
        r, o = _take(W, o, m)
        for i in range(m):
            s = a[i]
            for j in range(n):
                s -= Jdot[i, j] * v[j]
            r[i] = s
        if curved:
            _mv_to(E_P.T, pdot, tl)
            _mv_to(E_F.T, pdot, tk)
            _mv2_to(E_Pd, tl, E_Fd, tk, tm)  # Ė_P E_Pᵀṗ + Ė_F E_Fᵀṗ
            for i in range(m):
                r[i] += tm[i]
        _mv_to(Jp.T, gv, tm)  # J⁺ᵀ gv
        w, o = _take(W, o, n)
        for j in range(n):
            s = gdot[j] + K * gv[j] + In * zn[j]
            for i in range(m):
                s -= Jdot[i, j] * tm[i]
            w[j] = s
        _mv2_to(Jp, r, P, w, qdd)
    ot = I[I_OTAU]
    tau = B[ot:ot + n]  # written only below, after the finiteness check
    tmp_tau, o = _take(W, o, n)
    for i in range(n):
        s = h[i]
        for j in range(n):
            s += M[i, j] * qdd[j]
        for c in range(m):
            s += J[c, i] * f_c[c]
        tmp_tau[i] = s
    B[oi + O_SMIN], B[oi + O_SMAX], B[oi + O_LAMBDA] = smin, smax, lam
    if not _all_finite(tmp_tau):
        bits = 0.0  # which entries (a bit mask, for the error's message)
        for i in range(n):
            if not np.isfinite(tmp_tau[i]):
                bits += 2.0 ** i
        B[oi + O_DETAIL] = bits
        return BAD_TAU
    # ---- saturation, output, record, state
    nsat = 0
    tmax = 0.0
    sat = I[I_SAT] != 0
    for i in range(n):
        ti = tmp_tau[i]
        tmax = max(tmax, abs(ti))
        if sat or stuck:  # (a stuck arm: within the URDF's effort limits too)
            lim = B[I[I_OLIM] + i] if sat else np.inf
            if stuck:
                lim = min(lim, B[I[I_OEFF] + i])
            if ti > lim:
                ti = lim
                nsat += 1
            elif ti < -lim:
                ti = -lim
                nsat += 1
        tau[i] = ti
    B[oi + O_NSAT] = nsat
    B[oi + O_TMAX] = tmax
    speed = 0.0
    for i in range(d):
        speed += pdot[i] * pdot[i]
    B[oi + O_SPEED] = np.sqrt(speed)
    depth = -np.inf
    for j in range(k):
        if phi[j] > depth or phi[j] != phi[j]:
            depth = phi[j]
    B[oi + O_DEPTH] = depth
    B[oi + O_DETAIL] = 0.0
    B[oi + O_STUCK_NEW] = 0.0
    if I[I_DIAG] != 0:
        _record(I, B, force, n, m, d, k, l, pdim, e, fl, f_d, phi, P, gv, lam, nsat, tmax, p_d,
                E_P, E_F, pdot, incontact, J, M, g, v, tl, tk, tm, stuck, residual,
                ringing, growth)
        otf = I[I[I_REC] + R_TAU_FRICTION]
        for i in range(n):
            B[otf + i] = tf[i]
        if task:
            B[I[I[I_REC] + R_PHASE]] = tout[_task_kernel.O_PHASE]
        if surf == SURF_ESTIMATED:
            onh, onr = I[I[I_REC] + R_NORMAL_HAT], I[I[I_REC] + R_NORMAL_RATE]
            for i in range(3):
                B[onh + i] = nout[_normal_kernel.O_N + i]
                B[onr + i] = nout[_normal_kernel.O_RATE + i]
            B[I[I[I_REC] + R_NORMAL_CONF]] = nout[_normal_kernel.O_CONF]
            B[I[I[I_REC] + R_CURVATURE]] = nout[_normal_kernel.O_CURV]
        B[oi + O_RECORDED] = 1.0
    # commit the state only now that the step succeeded
    B[I[I_SZP]:I[I_SZP] + m] = zP
    B[I[I_SZF]:I[I_SZF] + m] = zF
    B[I[I_SZN]:I[I_SZN] + n] = zn
    if I[I_FILT] != 0:
        B[sff:sff + m] = f
        B[sff + m] = 1.0
    if I[I_TAN] != 0:
        stf = I[I_STF]
        B[stf:stf + m] = f_tan
        B[stf + m] = 1.0
    if I[I_TAN] == TAN_OBSERVER or I[I_NRM] != 0:
        sob = I[I_SOB]
        o_s, o_f, o_v, o_tau, o_h, o_M = _observer_slots(sob, m, n)
        if fuse:  # (else the low-pass state is held)
            for i in range(m):
                B[o_s + i] = snew[i]
        if obs_ok:  # (else the prediction restarts)
            for i in range(m):
                B[o_f + i] = fob[i]
        B[sob + SOB_STUCK_N] = stuck_n
        B[sob + SOB_STUCK] = 1.0 if stuck else 0.0
        if stuck and not B[sob + SOB_WARNED] > 0.5:  # the first time: the controller warns
            B[sob + SOB_WARNED] = 1.0
            B[oi + O_STUCK_NEW] = 1.0
        B[sob + SOB_FLAG_OBS] = 1.0 if obs_ok else 0.0
    if I[I_TAN] == TAN_OBSERVER or I[I_NRM] != 0 or I[I_FOBS] != 0:  # the previous call
        sob = I[I_SOB]
        o_s, o_f, o_v, o_tau, o_h, o_M = _observer_slots(sob, m, n)
        B[sob + SOB_FLAG_PREV] = 1.0
        B[sob + SOB_T] = t
        for i in range(n):
            B[o_v + i] = v[i]
            B[o_tau + i] = tau[i]
            B[o_h + i] = h[i]
            for j in range(n):
                B[o_M + i * n + j] = M[i, j]
            B[o_M + n * n + i] = tf[i]  # (the friction estimate, after M)
    srh = I[I_SRH]
    if pose and I[I_HOLD] == HOLD_FIRST and not B[srh + 9] > 0.5:
        for i in range(3):
            for j in range(3):
                B[srh + 3 * i + j] = Rd[i, j]
        B[srh + 9] = 1.0
    B[oi + O_RING_NEW] = 0.0
    if force:  # the contact mask of this step (ctrl.in_contact), the ringing monitor
        B[oi + O_HYBRID_DONE] = 1.0
        contact[:] = incontact
        B[sob_ + SOB_ENGAGED] = t_engaged
        for j in range(k):
            B[of0_ + j] = rf0[j]
        for i in range(nrg):
            B[srg + i] = rnew[i]
        if ringing > 0 and not B[srg + SRG_WARNED] > 0.5:  # the first time: it warns
            B[srg + SRG_WARNED] = 1.0
            B[oi + O_RING_NEW] = float(ringing)
    if task:  # the task's state: its start, its first contact, its phase
        _task_commit(tst, 0, t, p, task_contact, tout[_task_kernel.O_PHASE])
        for i in range(_task_kernel.NSTATE):
            B[I[I_STK] + i] = tst[i]
    if surf == SURF_ESTIMATED:  # the normal estimate's state
        for i in range(_normal_kernel.NSTATE):
            B[I[I_SNE] + i] = nst[i]
    B[sob_ + SOB_CLOCK_T] = t
    B[sob_ + SOB_CLOCK_SET] = 1.0
    return OK_STUCK if B[oi + O_STUCK_NEW] > 0.5 or B[oi + O_RING_NEW] > 0.5 else OK
