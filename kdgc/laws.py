"""The two control laws as functions of the per-step arrays only.

Both laws are written in the projector form of SPEC §2 (J⁺ = R(JR)⁻¹,
P_null = N Nᵀ, transport-gauge Ṅ and Ė_P), so they never need R and are
independent of the null basis N that LAPACK returns. Both reduce to

    τ = M q̈_c + h + Jᵀ f_c,
    q̈_c = J⁺ (a − J̇ q̇ + Ė Eᵀ ṗ) + P_null J̇ᵀ (J Jᵀ)⁻¹ ṗ + N a_null,

where J⁺(… − J̇q̇ …) + P_null J̇ᵀ(JJᵀ)⁻¹ṗ is M⁻¹(h̃ − h) of eq. (23) written out.
Shapes: n joints, m task coordinates; all task vectors are (m,) in task
coordinates (world axes, LOCAL_WORLD_ALIGNED at the tip).

These functions do no validation: the controllers in :mod:`kdgc.controllers`
check their input and call them. A compiled kernel may replace them as long
as it returns the same τ.
"""

from __future__ import annotations


def joint_acceleration(J_pinv, JJt_inv, P_null, Jdot, v, pdot, E_P, E_P_dot, E_F, E_F_dot, a,
                       Na_null):
    """q̈_c (n,) [rad/s²] that realises the task acceleration command ``a`` (m,)
    and the null acceleration N a_null (n,) under eq. (15)."""
    EdEt_pdot = E_P_dot @ (E_P.T @ pdot) + E_F_dot @ (E_F.T @ pdot)
    return (J_pinv @ (a - Jdot @ v + EdEt_pdot) + P_null @ (Jdot.T @ (JJt_inv @ pdot))
            + Na_null)


def null_command(P_null, J_pinv, Jdot, v, g, g_dot, K, z=None, I=0.0):
    """N a_null = P_null (ġ − J̇ᵀJ⁺ᵀg + K (g − q̇) + I z) (n,) [rad/s²].

    With q̇_null,d = Nᵀg this is N(q̈_null,d + K ė_null + I ∫ė_null), eq. (38),
    and N(q̈_null,d + D_n⁻¹K_n ė_null) of eq. (32) with K = K_n/D_n.
    """
    w = g_dot - Jdot.T @ (J_pinv.T @ g) + K * (g - v)
    if z is not None and I != 0.0:
        w = w + I * z
    return P_null @ w


def hybrid_torque(M, h, J, Jdot, v, pdot, f, J_pinv, JJt_inv, P_null,
                  E_P, E_P_dot, E_F, E_F_dot, e, e_dot, a_ff, f_d, g, g_dot,
                  z_P, z_F, z_n, K_P, D_P, I_P, K_F, I_F, K_n, I_n,
                  E_Fa=None, v_app=0.0, K_app=0.0, D_v=0.0):
    """Hybrid position/force law, eqs. (22)-(23) with the outer loops (36)-(38).

    Args:
        M, h, J, Jdot, v, pdot: model terms (n,n), (n,), (m,n), (m,n), (n,), (m,).
        f: force the robot applies (m,) [N]; its E_P part (0 on a frictionless
            surface, eq. 20) is fed back so that (24) holds even when it is not.
        J_pinv, JJt_inv, P_null: J⁺ (n,m), (JJᵀ)⁻¹ (m,m), I − J⁺J (n,n).
        E_P, E_P_dot, E_F, E_F_dot: the task split (m,l), (m,l), (m,k), (m,k).
        e, e_dot, a_ff: p_d − p, ṗ_d − ṗ, p̈_d (m,) in task coordinates.
        f_d: desired force (m,) [N] (only its E_F part is used).
        g, g_dot: null field, q̇_null,d = Nᵀg (n,).
        z_P, z_F, z_n: integrals of E_PE_Pᵀe (m,) [m s], E_FE_Fᵀ(f_d − f) (m,)
            [N s], P_null(g − q̇) (n,) [rad], kept in world/joint axes.
        K_P, D_P, I_P, K_F, I_F, K_n, I_n: the gains of (36)-(38).
        E_Fa: force directions currently out of contact (m, ka), a subset of
            E_F, or None: there the force loop is replaced by the approach
            velocity loop r̈_F = K_app (v_app − E_Faᵀṗ) [m/s², with v_app in m/s].
        D_v: damping along the force-controlled directions [N s/m]: the force
            command gets −D_v ṙ_F. Zero under assumption (19) (ṙ_F = 0), so it
            leaves eqs. (24)-(26) unchanged; it restores the damping of the
            contact mode that a measurement delay removes (0 in the paper).

    Returns:
        τ (n,) [N m].
    """
    eP = E_P @ E_P.T
    eF = E_F @ E_F.T
    pdot_d = pdot + e_dot
    # E_P u_P, eq. (36): r̈_P,d = E_Pᵀp̈_d + Ė_Pᵀṗ_d, e_P = E_Pᵀ(p_d − p)
    a = eP @ (a_ff + K_P * e + D_P * e_dot + I_P * z_P) + E_P @ (E_P_dot.T @ pdot_d)
    # E_F u_F, eq. (37), plus the measured tangential force (zero under eq. 20)
    if E_Fa is not None and E_Fa.shape[1]:
        eF = eF - E_Fa @ E_Fa.T
        a = a + E_Fa @ (K_app * (v_app - E_Fa.T @ pdot))
    f_c = eF @ (f_d + K_F * (f_d - f) + I_F * z_F - D_v * pdot) + eP @ f
    Na = null_command(P_null, J_pinv, Jdot, v, g, g_dot, K_n, z_n, I_n)
    qdd = joint_acceleration(J_pinv, JJt_inv, P_null, Jdot, v, pdot, E_P, E_P_dot, E_F, E_F_dot,
                             a, Na)
    return M @ qdd + h + J.T @ f_c


def impedance_torque(M, h, J, Jdot, v, pdot, f, J_pinv, JJt_inv, P_null,
                     E_P, E_P_dot, E_F, E_F_dot, e, e_dot, a_ff, g, g_dot,
                     K_P, D_P, M_P, K_F, D_F, M_F, K_n, D_n):
    """Impedance law, eqs. (31)-(33), with the external null torque τ_null = 0.

    Args:
        e, e_dot, a_ff: p_v − p, ṗ_v − ṗ, p̈_v (m,) for the virtual trajectory
            p_v, which sets both the motion- and the force-controlled directions.
        f: force the robot applies (m,) [N].
        K_P, D_P, M_P, K_F, D_F, M_F, K_n, D_n: the target impedances (28)-(30).
        (other arguments as in :func:`hybrid_torque`)

    Returns:
        τ (n,) [N m].
    """
    eP = E_P @ E_P.T
    eF = E_F @ E_F.T
    pdot_d = pdot + e_dot
    a = (a_ff + E_P @ (E_P_dot.T @ pdot_d) + E_F @ (E_F_dot.T @ pdot_d)
         + eP @ ((D_P * e_dot + K_P * e - f) / M_P)
         + eF @ ((D_F * e_dot + K_F * e - f) / M_F))
    Na = null_command(P_null, J_pinv, Jdot, v, g, g_dot, K_n / D_n)
    qdd = joint_acceleration(J_pinv, JJt_inv, P_null, Jdot, v, pdot, E_P, E_P_dot, E_F, E_F_dot,
                             a, Na)
    return M @ qdd + h + J.T @ f
