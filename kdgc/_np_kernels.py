"""The per-step kernels in numpy: the numpy backend's counterpart of :mod:`kdgc._kernels`.

Same signatures and results as the compiled ``hybrid_step``/``impedance_step``
(so the controllers drive both with one piece of glue), built on the reference
laws of :mod:`kdgc.laws` and the batched traces of :mod:`kdgc.kinematics`. On
arrays this small numpy costs about a microsecond per call whatever the size,
so the step is written to make few calls:

* J⁺ = Jᵀ(JJᵀ)⁻¹ from one inverse, with the cheap bounds σ_min ≥ 1/√tr((JJᵀ)⁻¹),
  σ_max ≤ √tr(JJᵀ) deciding whether the singularity policy can be in play (or
  σ_min/σ_max < FAST_RHO, where the inverse would lose accuracy); only then the
  SVD of :func:`kdgc.decomposition._split` (the same formulas as the compiled
  kernels and the same errors);
* ∇m and d/dt ∇m from :func:`kdgc.kinematics._pinv_traces` (a few matrix products).

Private; the controllers pick it for ``backend="numpy"``.
"""

from __future__ import annotations

import numpy as np

from .decomposition import Damping, _split
from .errors import SingularConfiguration
from .kinematics import _pinv_traces
from .laws import hybrid_torque, impedance_torque

#: as in the compiled kernels: the inverse of JJᵀ only where σ_min/σ_max is
#: certainly above this (J⁺ exact to about 1e-12), else the SVD
FAST_RHO = 1e-2
_inv = np.linalg.inv
_det = np.linalg.det
_LinAlgError = np.linalg.LinAlgError
_EYES: dict = {}


def _eye(n):
    I = _EYES.get(n)
    if I is None:
        I = _EYES[n] = np.eye(n)
        I.flags.writeable = False
    return I


def pinv_parts(J, Jdot, sing_mode, threshold, blend, max_factor, with_dot=True):
    """J⁺, P_null, J̇⁺ (or None), info = (σ_min, σ_max, λ, status, manipulability).

    ``status`` 1 means J is singular for the policy "raise" (``sing_mode`` 0,
    σ_min < threshold·σ_max); the arrays are then None. With ``sing_mode`` 1
    (damped) J⁺ is the damped inverse below ``blend``. Away from singularities
    σ_min, σ_max in ``info`` are the bounds, else the exact values.
    """
    m, n = J.shape
    A = J.dot(J.T)
    trA = J.ravel().dot(J.ravel())
    try:
        Ainv = _inv(A)
    except _LinAlgError:
        Ainv = None
    if Ainv is not None:
        X = Ainv.dot(J)  # J⁺ᵀ
        trAi = X.ravel().dot(X.ravel())  # ‖(JJᵀ)⁻¹J‖² = tr (JJᵀ)⁻¹
        limit = max(blend if sing_mode == 1 else threshold, FAST_RHO)
        # σ_min/σ_max ≥ 1/√(tr JJᵀ · tr (JJᵀ)⁻¹): the policy is not in play, and the
        # inverse is accurate, when the bound clears the limit (NaN takes the SVD)
        if trA * trAi * limit * limit < 1.0:
            J_pinv = X.T
            P = _eye(n) - J_pinv.dot(J)
            det = _det(A)
            info = [trAi ** -0.5, trA ** 0.5, 0.0, 0.0, det ** 0.5 if det > 0.0 else 0.0]
            if not with_dot:
                return J_pinv, P, None, info
            # J̇⁺ᵀ = (JJᵀ)⁻¹J̇ P_null − J⁺ᵀJ̇ᵀJ⁺ᵀ
            Jpdot_T = Ainv.dot(Jdot).dot(P) - X.dot(Jdot.T).dot(X)
            return J_pinv, P, Jpdot_T.T, info
    # near the limit: the SVD split, exactly as the reference path
    damping = Damping(blend, max_factor) if sing_mode == 1 else None
    try:
        js = _split(J, Jdot, False, threshold, damping)
    except SingularConfiguration as exc:
        return None, None, None, [exc.sigma_min, exc.sigma_max, 0.0, 1.0, 0.0]
    S = js.singular_values
    info = [float(S[-1]), float(S[0]), js.damping, 0.0, float(np.prod(S))]
    return js.J_pinv, js.P_null, js.J_pinv_dot, info


def manipulability_field(J6, J6dot, Jdot, J_pinv, J_pinv_dot, mval, kappa):
    """(g, ġ) = κ(∇m, d/dt ∇m) of Yoshikawa's manipulability m = ``mval``
    (see :func:`kdgc.kinematics.manipulability_gradient`)."""
    tr = _pinv_traces(J6, J6dot, J_pinv, J_pinv_dot)
    km = kappa * mval
    g = km * tr[0]
    return g, g * np.vdot(J_pinv.T, Jdot) + km * tr[1]


def _field(null_mode, J6, J6dot, Jdot, Jp, Jpdot, info, kappa, g_in, gdot_in):
    if null_mode == 1:
        return manipulability_field(J6, J6dot, Jdot, Jp, Jpdot, info[4], kappa)
    return g_in, gdot_in


def hybrid_step(M, h, J6, J6dot, rows, v, f, E_P, E_P_dot, E_F, E_F_dot, E_Fc, E_Fa, e,
                pdot_d, a_ff, f_d, z_P, z_F, z_n, gains, dt, null_mode, kappa, g_in, gdot_in,
                sing_mode, threshold, blend, max_factor):
    """One hybrid step (as ``kdgc._kernels.hybrid_step``); E_P_dot = E_F_dot = None
    for Ė = 0. Returns τ, z_P, z_F, z_n (updated), g, info."""
    m = rows.shape[0]
    J, Jdot = J6[:m], J6dot[:m]  # the task rows are the first m
    Jp, P, Jpdot, info = pinv_parts(J, Jdot, sing_mode, threshold, blend, max_factor,
                                    null_mode == 1)
    if info[3]:
        return None, z_P, z_F, z_n, g_in, info
    pdot = J.dot(v)
    g, gdot = _field(null_mode, J6, J6dot, Jdot, Jp, Jpdot, info, kappa, g_in, gdot_in)
    K_P, D_P, I_P, K_F, I_F, K_n, I_n, D_v, v_app, K_app = gains.tolist()
    zP = z_P + dt * E_P.dot(E_P.T.dot(e))
    zF = z_F + dt * E_Fc.dot(E_Fc.T.dot(f_d - f))
    zn = z_n + dt * P.dot(g - v)
    tau = hybrid_torque(M, h, J, Jdot, v, pdot, f, Jp, P, E_P, E_P_dot, E_F, E_F_dot, e,
                        pdot_d - pdot, a_ff, f_d, g, gdot, zP, zF, zn, K_P, D_P, I_P, K_F, I_F,
                        K_n, I_n, E_Fa if E_Fa.shape[1] else None, v_app, K_app, D_v)
    return tau, zP, zF, zn, g, info


def impedance_step(M, h, J6, J6dot, rows, v, f, E_P, E_P_dot, E_F, E_F_dot, e, pdot_d, a_ff,
                   params, null_mode, kappa, g_in, gdot_in, sing_mode, threshold, blend,
                   max_factor):
    """One impedance step (as ``kdgc._kernels.impedance_step``). Returns τ, g, info."""
    m = rows.shape[0]
    J, Jdot = J6[:m], J6dot[:m]
    Jp, P, Jpdot, info = pinv_parts(J, Jdot, sing_mode, threshold, blend, max_factor,
                                    null_mode == 1)
    if info[3]:
        return None, g_in, info
    pdot = J.dot(v)
    g, gdot = _field(null_mode, J6, J6dot, Jdot, Jp, Jpdot, info, kappa, g_in, gdot_in)
    tau = impedance_torque(M, h, J, Jdot, v, pdot, f, Jp, P, E_P, E_P_dot, E_F, E_F_dot, e,
                           pdot_d - pdot, a_ff, g, gdot, *params.tolist())
    return tau, g, info
