"""What the laws share, as functions of the per-step arrays only: the projector form of
the KDGC laws' joint acceleration and the force estimates of the force-commanding laws.

The KDGC laws (:mod:`kdgc.control.laws.hybrid`, :mod:`kdgc.control.laws.impedance`) are
written in the projector form of docs/conventions.md §2 (J⁺ = R(JR)⁻¹,
P_null = N Nᵀ, transport-gauge Ṅ and Ė_P), so they never need R and are
independent of the null basis N that LAPACK returns. Both reduce to

    τ = M q̈_c + h + Jᵀ f_c,
    q̈_c = J⁺ (a − J̇ q̇ + Ė Eᵀ ṗ) + P_null J̇ᵀ (J Jᵀ)⁻¹ ṗ + N a_null,

where J⁺(… − J̇q̇ …) + P_null J̇ᵀ(JJᵀ)⁻¹ṗ is M⁻¹(h̃ − h) of eq. (23) written out;
:func:`null_rate` folds the last two terms into one projection.
Shapes: n joints, m task coordinates; all task vectors are (m,) in task
coordinates (world axes, LOCAL_WORLD_ALIGNED at the tip).

These functions do no validation: the controllers in :mod:`kdgc.control.controllers`
check their input and call them. A compiled kernel may replace them as long
as it returns the same τ. Products are written ``A.dot(x)`` rather than ``A @ x``:
on arrays this small the method call costs half as much.
"""

from __future__ import annotations

import numpy as np


def joint_acceleration(J_pinv, P_null, Jdot, v, E_P, E_P_dot, E_F, E_F_dot, pdot, a, w):
    """q̈_c (n,) [rad/s²] of eq. (15): J⁺(a − J̇q̇ + ĖEᵀṗ) + P_null w.

    ``a`` (m,) is the task acceleration command and ``w`` (n,) the null rate of
    :func:`null_rate`. ``E_P_dot = E_F_dot = None`` stands for Ė = 0 (a flat
    surface, or free space).
    """
    r = a - Jdot.dot(v)
    if E_P_dot is not None:
        r = r + E_P_dot.dot(E_P.T.dot(pdot)) + E_F_dot.dot(E_F.T.dot(pdot))
    return J_pinv.dot(r) + P_null.dot(w)


def null_rate(J_pinv, Jdot, g, g_dot, gv, K, z=None, I=0.0):
    """w (n,) with P_null w = M⁻¹(h̃ − h)|null + N a_null, the null part of q̈_c.

    With gv = g − q̇ and q̇_null,d = Nᵀg,

        P_null w = P_null(ġ − J̇ᵀJ⁺ᵀg + K gv + I z) + P_null J̇ᵀ(JJᵀ)⁻¹ṗ
                 = P_null(ġ − J̇ᵀJ⁺ᵀ gv + K gv + I z)

    ((JJᵀ)⁻¹ṗ = J⁺ᵀq̇): N(q̈_null,d + K ė_null + I ∫ė_null) of eq. (38) plus the
    drift term of eq. (23), and N(q̈_null,d + D_n⁻¹K_n ė_null) of eq. (32) with
    K = K_n/D_n. The same holds with the damped J⁺ = Jᵀ(JJᵀ + λ²)⁻¹.
    """
    w = g_dot + K * gv - Jdot.T.dot(J_pinv.T.dot(gv))
    if z is not None and I != 0.0:
        w = w + I * z
    return w


def joint_residual(M, M_prev, h, h_prev, v, v_prev, tau_prev, dt_k):
    """The joint torque (n,) [N m] the model does not explain over the last period:

        r_k = τ_k−1 − ½(h_k + h_k−1) − ½(M_k + M_k−1)(v_k − v_k−1)/Δt,

    τ_k−1 (n,) [N m] the torque of the previous call (after saturation), held over
    [t_k−1, t_k] (Δt = ``dt_k`` [s]): M q̈ + h + Jᵀf = τ averaged over that period, with M
    and h by the trapezoid rule and q̈ by the difference of v (n,) [rad/s]. What the joints
    transmit to the environment (Jᵀf) and every torque the model does not know (joint
    friction, a payload error) is in it."""
    return tau_prev - 0.5 * (h + h_prev) - (0.5 * (M + M_prev)).dot(v - v_prev) / dt_k


def tangential_observer(J_pinv, M, M_prev, h, h_prev, v, v_prev, tau_prev, dt_k):
    """The force the robot applied over the last period from the model, f_obs (m,) [N]:
    the :func:`joint_residual` in task coordinates,

        f_obs,k = J⁺ᵀ (τ_k−1 − ½(h_k + h_k−1) − ½(M_k + M_k−1)(v_k − v_k−1)/Δt),

    with the law's J⁺ (damped near singularities: there J J⁺ ≠ I and the estimate is
    biased, like the law). Every torque the model does not know (joint friction, a payload
    error) is in it.
    """
    return J_pinv.T.dot(joint_residual(M, M_prev, h, h_prev, v, v_prev, tau_prev, dt_k))


def friction_observer(r, Jtf, est_prev, alpha, F_c):
    """The joint friction observer's estimate τ̂_f (n,) [N m] (docs/conventions.md §2.15):
    the :func:`joint_residual` r (n,) less what the joints transmit to the measured contact
    force, Jᵀf (n,) [N m], low-passed and held within ±F_c (n,) [N m]:

        τ̂_f,k = clip(α τ̂_f,k−1 + (1 − α)(r_k − J_kᵀf_k), −F_c, F_c)."""
    return np.clip(alpha * est_prev + (1.0 - alpha) * (r - Jtf), -F_c, F_c)


def observer_prediction(f_obs, f_obs_prev=None):
    """The observer's force predicted to the middle of the coming period, f_pr (m,) [N]:
    2 f_obs,k − f_obs,k−1, or f_obs,k alone on the first observer step (``f_obs_prev``
    None). f_obs,k (:func:`tangential_observer`) is the mean over the last period, i.e.
    the force at t_k − dt/2."""
    return f_obs if f_obs_prev is None else 2.0 * f_obs - f_obs_prev


def fused_estimate(E, f, f_pr, s_prev, alpha):
    """The observer's prediction f_pr (m,) fused with the measured force f (m,) [N] along
    the directions E (m, j) (E_P: the tangential estimate, E_F: the normal one), and the
    fusion state s (m,) [N], world/task axes (docs/conventions.md §2.12):

        s_k = EEᵀ(α s_k−1 + (1 − α)(f_k − f_pr)),   f̂_k = EEᵀ f_pr + s_k:

    the sensor below the cutoff f_c of α = exp(−2π f_c dt) (s: the observer's bias), the
    observer above. s is re-projected on the current E every step (E rotates on a curved
    surface, the estimate stays along it).
    """
    s = E.dot(E.T.dot(alpha * s_prev + (1.0 - alpha) * (f - f_pr)))
    return E.dot(E.T.dot(f_pr)) + s, s


def friction_cone(f_P, E_F, f, mu_max, radius, d):
    """The tangential estimate f̂_P (m,) [N; N m] kept inside the friction cone of the
    measured force f (m,) [N], world/task axes (docs/conventions.md §2.14): with the normal
    force f_n = ‖E_Fᵀf‖ [N], the force rows are scaled back to ‖f̂_P[:d]‖ ≤ μ_max f_n and
    the moment rows (the "pose" task, m > d) to ‖f̂_P[d:]‖ ≤ μ_max r f_n (friction over a
    patch of radius r [m]). A tangential contact force is friction: an estimate outside
    the cone is not a contact force (an arm that cannot move shows its blocking torque
    there)."""
    f_n = np.linalg.norm(E_F.T.dot(f))
    out = f_P
    for lo, hi, bound in ((0, d, mu_max * f_n), (d, f_P.shape[0], mu_max * radius * f_n)):
        if hi > lo:
            size = np.linalg.norm(f_P[lo:hi])
            if size > bound:
                if out is f_P:
                    out = f_P.copy()
                out[lo:hi] = f_P[lo:hi] * (bound / size)
    return out


def normal_band(E_F, f_F, f, band):
    """The normal estimate f̂_F (m,) [N], in the span of E_F (m, k), kept within ± ``band``
    [N] of the measured force f (m,) along each force direction: E_F(c + clip(E_Fᵀf̂_F −
    c, −band, band)), c = E_Fᵀf (docs/conventions.md §2.14)."""
    c = E_F.T.dot(f)
    return E_F.dot(c + np.clip(E_F.T.dot(f_F) - c, -band, band))


def tangential_lowpass(E_P, f, s_prev, alpha):
    """The tangential force estimate f̂_P (m,) [N] of the hybrid law without its observer
    (``TangentialEstimate(observer=False)``, docs/conventions.md §2.12), world/task axes: a
    first-order low-pass on the E_P components of the measured force f (m,) [N],
    re-projected on the current tangent space (E_P rotates on a curved surface),
    f̂_P,k = E_PE_Pᵀ(α f̂_P,k−1 + (1 − α) f_k), α = exp(−2π f_c dt), with f̂_P,0 = E_PE_Pᵀf_0
    (``s_prev`` None: the first step). (With the observer the estimate is
    :func:`fused_estimate` along E_P.)
    """
    if s_prev is not None:
        f = alpha * s_prev + (1.0 - alpha) * f
    return E_P.dot(E_P.T.dot(f))


def effective_masses(M, J, E_F):
    """The effective mass of the tip along each force direction, m_F,j = (e_jᵀ J M⁻¹ Jᵀ e_j)⁻¹
    (k,) [kg] for the columns e_j of E_F (m, k), J (m, n) in task coordinates (world axes):
    what the force loop of that direction pushes against (docs/stability.md). The
    scheduled force gains follow it (:func:`kdgc.control.laws.hybrid.scheduled`); with one
    force direction it is the m_F of :func:`kdgc.control.stability.effective_mass`.
    Stacks of them work alike: M (T, n, n), J (T, m, n), E_F (T, m, k) -> (T, k)."""
    W = np.swapaxes(J, -1, -2) @ E_F     # Jᵀ e_j (…, n, k)
    X = np.linalg.solve(M, W)             # M⁻¹ Jᵀ e_j
    with np.errstate(divide="ignore"):
        return 1.0 / np.einsum("...ij,...ij->...j", W, X)
