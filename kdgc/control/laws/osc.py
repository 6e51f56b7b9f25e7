"""The classical operational-space hybrid position/force law (Khatib 1987, Raibert-Craig
selection), the baseline the KDGC laws are compared against, as one unit: its gains
(:class:`OSCGains`), its torque (:func:`osc_torque`, run by the numpy reference step
through :func:`reference`), its compiled form and its loop model.

It states its task command with the KDGC hybrid law's gains (a* along E_P, u_F along E_F:
:func:`kernel`, its compiled form) without Ė terms or the tangential force fed through, and
maps it to the joints with the dynamically consistent inverse (:func:`osc_joint_acceleration`,
one numba-compatible function both steps run). Its loop model is the hybrid law's
(:class:`~kdgc.control.laws.hybrid.OuterLoopGains`): in rigid contact both close r̈_P = a*,
f_F = u_F and the null loop with the same gains.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from kdgc.control.laws import hybrid
from kdgc.control.laws.base import names

NAME = "osc"
FORCE = True
#: the joint-space inverse: the dynamically consistent J̄ = M⁻¹JᵀΛ and I − J̄J
JOINT_MAP = "dynamically consistent"


@dataclass(frozen=True, repr=False)
class OSCGains(hybrid.OuterLoopGains):
    """Gains of the classical operational-space hybrid law
    (:class:`~kdgc.OSCHybridController`), with the meaning and defaults of
    :class:`~kdgc.HybridGains` so that both laws can be compared with the same numbers:
    K_P, D_P, I_P on the motion error along E_P, K_F, I_F, D_v on the force along E_F, K_n,
    I_n on the null-velocity error (there through the dynamically consistent projector).
    """

    law: ClassVar[str] = NAME


#: the law's gains class
GAINS = OSCGains

#: the order of the gains in the packed block the kernel reads (G[0], G[1], ...)
assert names(OSCGains) == ("K_P", "D_P", "I_P", "K_F", "I_F", "K_n", "I_n", "D_v")


def osc_joint_acceleration(M, J, Jdot, v, a, a0):
    """q̈_c (n,) [rad/s²] of the classical operational-space law (Khatib 1987):

        q̈_c = J̄ (a − J̇q̇) + (I − J̄J) a0,   J̄ = M⁻¹Jᵀ Λ,   Λ = (J M⁻¹ Jᵀ)⁻¹,

    with the dynamically consistent (M-weighted) inverse J̄ (n, m) in place of the KDGC
    laws' J⁺ and the dynamically consistent null projector I − J̄J in place of P_null:
    M q̈_c = JᵀΛ(a − J̇q̇) + (I − JᵀJ̄ᵀ) M a0. ``a`` (m,) is the task acceleration command
    (task coordinates, world axes), ``a0`` (n,) the joint acceleration wanted in the null
    space. Written with numpy calls numba compiles too: the compiled step runs this very
    function (:mod:`kdgc.control._compiled`), the numpy reference too.
    """
    v, a, a0 = np.ascontiguousarray(v), np.ascontiguousarray(a), np.ascontiguousarray(a0)
    MiJt = np.linalg.solve(M, np.ascontiguousarray(J.T))    # M⁻¹Jᵀ (n, m)
    Lam = np.linalg.inv(J.dot(MiJt))                          # Λ (m, m) [kg; kg m²]
    Jbar = MiJt.dot(Lam)                                      # J̄ (n, m)
    return Jbar.dot(a - Jdot.dot(v) - J.dot(a0)) + a0


def osc_torque(M, h, J, Jdot, v, pdot, f, E_P, E_F, e, e_dot, a_ff, f_d, g, g_dot,
               z_P, z_F, z_n, K_P, D_P, I_P, K_F, I_F, K_n, I_n, D_v=0.0):
    """Classical operational-space hybrid position/force law (Khatib 1987, Raibert-Craig
    selection), the baseline the KDGC hybrid law is compared against:

        τ = JᵀΛ(Ω a* − J̇q̇) + JᵀΩ̃ u_F + (I − JᵀJ̄ᵀ) M a0 + h,
        a* = p̈_d + K_P e + D_P ė + I_P z_P,   Ω = E_PE_Pᵀ,   Ω̃ = E_FE_Fᵀ,
        u_F = f_d + K_F (f_d − f) + I_F z_F − D_v ṗ,   a0 = ġ + K_n (g − q̇) + I_n z_n,

    with the selection Ω, Ω̃ from the surface normal at the tip and no Ė terms (the
    classical law treats the surface as locally flat) and no feed-through of the
    tangential force. Same arguments and gains as :func:`hybrid_torque` (task vectors (m,)
    in task coordinates, world axes; f the force the robot applies [N]; τ (n,) [N m]).
    """
    a = E_P.dot(E_P.T.dot(a_ff + K_P * e + D_P * e_dot + I_P * z_P))
    u_F = f_d + K_F * (f_d - f) + I_F * z_F - D_v * pdot
    f_c = E_F.dot(E_F.T.dot(u_F))
    a0 = g_dot + K_n * (g - v) + I_n * z_n
    qdd = osc_joint_acceleration(M, J, Jdot, v, a, a0)
    return M.dot(qdd) + h + J.T.dot(f_c)


def reference(G, s, js, ts, e, e_dot, a_ff, g, g_dot, f, f_d=None, z_P=None, z_F=None,
              z_n=None, **_):
    """τ (n,) [N m] of the numpy reference step (the arguments of :func:`osc_torque`; the
    joint split js and the force estimates are not used)."""
    return osc_torque(s.M, s.h, s.J, s.Jdot, s.v, s.pdot, f, ts.E_P, ts.E_F, e, e_dot, a_ff,
                      f_d, g, g_dot, z_P, z_F, z_n, G.K_P, G.D_P, G.I_P, G.K_F, G.I_F, G.K_n,
                      G.I_n, G.D_v)


def kernel(G, m, k, l, curved, E_P, E_F, E_Pd, E_Fd, e, pd_ref, pdot, a_ff, f, f_d, f_tan,
           zP, zF, incontact, v_app, K_app, mF, a, f_c, tm, tl, tk):
    """The compiled form of the law's task command (the signature of
    :func:`kdgc.control.laws.hybrid.kernel`; curved, E_Pd, E_Fd, f_tan, incontact, v_app,
    K_app are not used: no Ė terms, no tangential force fed through, no contact-loss
    policy): writes a = E_PE_Pᵀa* (m,) and f_c = E_FE_Fᵀu_F (m,) of :func:`osc_torque` and
    returns the null loop's (K_n, I_n), which the step maps to the joints with
    :func:`osc_joint_acceleration`."""
    K_P, D_P, I_P, K_F, I_F, K_n, I_n, D_v = G[0], G[1], G[2], G[3], G[4], G[5], G[6], G[7]
    for i in range(m):  # a* = p̈_d + K_P e + D_P ė + I_P z_P, along E_P
        tm[i] = a_ff[i] + K_P * e[i] + D_P * (pd_ref[i] - pdot[i]) + I_P * zP[i]
    for j in range(l):
        s = 0.0
        for i in range(m):
            s += E_P[i, j] * tm[i]
        tl[j] = s
    for i in range(m):
        s = 0.0
        for j in range(l):
            s += E_P[i, j] * tl[j]
        a[i] = s
    for i in range(m):  # u_F = f_d + K_F (f_d − f) + I_F z_F − D_v ṗ, along E_F
        tm[i] = f_d[i] + K_F * (f_d[i] - f[i]) + I_F * zF[i] - D_v * pdot[i]
    for j in range(k):
        s = 0.0
        for i in range(m):
            s += E_F[i, j] * tm[i]
        tk[j] = s
    for i in range(m):
        s = 0.0
        for j in range(k):
            s += E_F[i, j] * tk[j]
        f_c[i] = s
    return K_n, I_n
