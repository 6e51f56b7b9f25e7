"""The KDGC hybrid position/force law (paper eqs. 22-23 with the outer loops 36-38), as
one unit: its gains (:class:`HybridGains`), its torque in the paper's notation
(:func:`hybrid_torque`, what the numpy reference step runs through :func:`reference`), its
compiled form (:func:`kernel`, the task command the compiled step runs) and its loop model
for :mod:`kdgc.control.stability` (the methods of the gains: ``motion_loop``,
``null_loop``, ``force_loop``, ``designed``, ``with_force_gain``).

The reference and the kernel are written side by side: the kernel as loops numba compiles
(no allocation, no call), the reference with numpy; ``tests/test_step_parity.py`` holds the
two steps to 1e-10. The kernel feeds the tangential force f_tan through (eq. 20 without
assuming it is zero). The force-commanding laws share the step's front end: the force
reference, the force estimates (:mod:`kdgc.control.laws.common`), the contact mask and the
integrals z_P, z_F, z_n.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from kdgc.control.laws.base import Gains, gain, names
from kdgc.control.laws.common import joint_acceleration, null_rate

NAME = "hybrid"
#: the law commands a force along E_F (a force reference, the integrals, the contact mask)
FORCE = True
#: the joint-space inverse of the task command: the KDGC projector form (J⁺, P_null)
JOINT_MAP = "projector"


@dataclass(frozen=True, repr=False)
class OuterLoopGains(Gains):
    """The outer-loop gains of eqs. (36)-(38), shared by the two hybrid laws (the KDGC
    law's :class:`HybridGains` and the operational-space law's
    :class:`~kdgc.control.laws.osc.OSCGains`: the same fields, units, defaults and loop
    model, so both laws can be run with the same numbers; each class names its own law)."""

    K_P: float = gain(1000.0, "1/s²", "stiffness of the motion loop on e_P")
    D_P: float = gain(50.0, "1/s", "damping of the motion loop on ė_P")
    I_P: float = gain(5.0, "1/s³", "integral of the motion loop on ∫e_P")
    K_F: float = gain(10.0, "-", "proportional gain of the force loop on f_d − f")
    I_F: float = gain(10.0, "1/s", "integral gain of the force loop on ∫(f_d − f)")
    K_n: float = gain(100.0, "1/s", "gain of the null loop on the null-velocity error")
    I_n: float = gain(0.0, "1/s²", "integral gain of the null loop")
    D_v: float = gain(0.0, "N s/m", "damping along the force-controlled directions")

    # ---- the loop model (kdgc.control.stability)
    def motion_loop(self) -> tuple:
        """(K, D, I) of one motion-controlled coordinate, r̈ = −K e − D ė − I ∫e
        [1/s², 1/s, 1/s³] (eq. 36 in rigid contact)."""
        return self.K_P, self.D_P, self.I_P

    def null_loop(self) -> tuple:
        """(K, I) of the null-velocity loop, q̈_null = −K ė − I ∫ė [1/s, 1/s²] (eq. 38)."""
        return self.K_n, self.I_n

    def force_loop(self, x, xd, y, z, m: float) -> tuple:
        """The force held over a period in one force-controlled direction as a row over
        the sampled loop's state, and whether the loop uses its integral state:
        u_k = f_d + K_F(f_d − y_k) + I_F z_k − D_v ẋ_k with f_d = 0 (eq. 37), where x, xd,
        y, z are the rows of the penetration [m], its rate [m/s], the measured force [N]
        and the force integral [N s]; m the effective mass [kg] (unused)."""
        return -self.K_F * y + self.I_F * z - self.D_v * xd, self.I_F != 0.0

    @classmethod
    def designed(cls, w: float, w_null: float):
        """The motion loop a PD at ζ = 0.8 of bandwidth w [rad/s] (K_P = w², D_P = 1.6w,
        I_P = 0: the law makes r̈_P = u_P exactly on the model, a PD leaves no steady
        error), the null loop K_n = w_null [1/s], I_n = 0; the force loop at the
        defaults (``fit`` then picks it with :meth:`with_force_gain`)."""
        return cls(K_P=w * w, D_P=1.6 * w, I_P=0.0, K_n=w_null, I_n=0.0)

    def with_force_gain(self, kf: float, m_design: float | None = None):
        """The gains fit tries for the force gain kf (``m_design`` [kg]: unused, these
        gains are not scheduled), in order of preference:
        K_F = I_F = kf [-, 1/s] with the least damping D_v [N s/m] first (0, then 13
        values from 10 to 1e4: it offsets the negative damping of a delayed
        measurement)."""
        for dv in (0.0, *np.geomspace(10.0, 1e4, 13)):
            yield replace(self, K_F=kf, I_F=kf, D_v=dv)


#: the scheduled force gains follow m_F / m_F0 within [1/SCHEDULE_RANGE, SCHEDULE_RANGE]
#: (beyond it they stay at the bound: m_F → ∞ is the singular configuration the
#: singularity policy handles, m_F → 0 a tip that does not load the contact)
SCHEDULE_RANGE = 100.0


def scheduled(K_F: float, I_F: float, D_v: float, m_F0: float, m_F):
    """The force gains at the effective masses m_F (k,) [kg] of gains designed at m_F0 [kg]
    (docs/stability.md, "Scheduling the force loop"): with s = m_F/m_F0 (bounded by
    :data:`SCHEDULE_RANGE`), 1 + K_F → (1 + K_F) s, I_F → I_F s, D_v → D_v s, which keeps the
    poles of the force loop m_F ẍ = u_F − f against a spring-damper contact where they are
    at m_F0 (every coefficient of its characteristic polynomial scales with m_F).
    Returns (K_F, I_F, D_v), each (k,)."""
    s = np.clip(np.asarray(m_F, dtype=float) / m_F0, 1.0 / SCHEDULE_RANGE, SCHEDULE_RANGE)
    return (1.0 + K_F) * s - 1.0, I_F * s, D_v * s


@dataclass(frozen=True, repr=False)
class HybridGains(OuterLoopGains):
    """Outer-loop gains of eqs. (36)-(38) (the paper's values by default).

    D_v [N s/m]: optional damping along the force-controlled directions (the force
    command gets −D_v ṙ_F; 0 in the paper). It vanishes under assumption (19) and keeps
    the contact mode damped when the force measurement is delayed: with a one-step delay
    the paper's gains are unstable against the 1e5 N/m wall (the delayed force feedback
    acts as a negative damping of about K_env K_F 1.5 dt ≈ 1500 N s/m, more than the
    1100 N s/m the loop has).
    """

    law: ClassVar[str] = NAME

    m_F0: float = gain(0.0, "kg", "effective mass along E_F the force gains are designed at "
                                  "(0: fixed gains; > 0: scheduled on the live m_F)")

    @property
    def is_scheduled(self) -> bool:
        """Whether the force gains follow the live effective mass (m_F0 > 0)."""
        return self.m_F0 > 0.0

    def force_loop(self, x, xd, y, z, m: float) -> tuple:
        """As :meth:`OuterLoopGains.force_loop`, with the scheduled gains at the effective
        mass m [kg] when m_F0 > 0 (:func:`scheduled`)."""
        if not self.is_scheduled:
            return super().force_loop(x, xd, y, z, m)
        K_F, I_F, D_v = (float(g[0]) for g in scheduled(self.K_F, self.I_F, self.D_v,
                                                         self.m_F0, [m]))
        return -K_F * y + I_F * z - D_v * xd, I_F != 0.0

    def with_force_gain(self, kf: float, m_design: float | None = None):
        """As :meth:`OuterLoopGains.with_force_gain`; with ``m_design`` [kg] the candidates
        are scheduled, designed at that effective mass (m_F0 = m_design)."""
        for g in super().with_force_gain(kf):
            yield g if m_design is None else replace(g, m_F0=float(m_design))


#: the law's gains class
GAINS = HybridGains

#: the order of the gains in the packed block the kernel reads (G[0], G[1], ...)
assert names(HybridGains) == ("K_P", "D_P", "I_P", "K_F", "I_F", "K_n", "I_n", "D_v", "m_F0")


def hybrid_torque(M, h, J, Jdot, v, pdot, f, J_pinv, P_null,
                  E_P, E_P_dot, E_F, E_F_dot, e, e_dot, a_ff, f_d, g, g_dot,
                  z_P, z_F, z_n, K_P, D_P, I_P, K_F, I_F, K_n, I_n,
                  E_Fa=None, v_app=0.0, K_app=0.0, D_v=0.0, f_P=None, E_Fc=None,
                  m_F=None, m_F0=0.0, contact=None):
    """Hybrid position/force law, eqs. (22)-(23) with the outer loops (36)-(38).

    Args:
        M, h, J, Jdot, v, pdot: model terms (n,n), (n,), (m,n), (m,n), (n,), (m,).
        f: force the robot applies (m,) [N]; its E_P part (0 on a frictionless
            surface, eq. 20) is fed back so that (24) holds even when it is not.
        J_pinv, P_null: J⁺ = Jᵀ(JJᵀ)⁻¹ (n,m) and I − J⁺J (n,n).
        E_P, E_P_dot, E_F, E_F_dot: the task split (m,l), (m,l), (m,k), (m,k);
            E_P_dot = E_F_dot = None for Ė = 0 (flat surface, free space).
        e, e_dot, a_ff: p_d − p, ṗ_d − ṗ, p̈_d (m,) in task coordinates.
        f_d: desired force (m,) [N] (only its E_F part is used).
        g, g_dot: null field, q̇_null,d = Nᵀg (n,).
        z_P, z_F, z_n: integrals of E_PE_Pᵀe (m,) [m s], E_FE_Fᵀ(f_d − f) (m,)
            [N s], P_null(g − q̇) (n,) [rad], kept in world/joint axes.
        K_P, D_P, I_P, K_F, I_F, K_n, I_n: the gains of (36)-(38).
        E_Fa: force directions currently out of contact (m, ka), a subset of
            E_F, or None: there the force loop is replaced by the approach
            velocity loop r̈_F = K_app (v_app − E_Faᵀṗ) [m/s², with v_app in m/s].
        E_Fc: with E_Fa, the force directions in contact (m, k − ka), the other columns
            of E_F: the force command is E_FcE_Fcᵀu_F there (not E_FE_Fᵀu_F −
            E_FaE_Faᵀu_F, which cancels large terms in floating point).
        D_v: damping along the force-controlled directions [N s/m]: the force
            command gets −D_v ṙ_F. Zero under assumption (19) (ṙ_F = 0), so it
            leaves eqs. (24)-(26) unchanged; it restores the damping of the
            contact mode that a measurement delay removes (0 in the paper).
        f_P: the tangential force fed back (m,) [N], world/task axes, in the span of
            E_P: an estimate of E_PE_Pᵀf (:func:`fused_estimate`, :func:`tangential_lowpass`),
            or None for the
            measured E_PE_Pᵀf itself (the paper's law).
        m_F, m_F0, contact: with m_F0 > 0 [kg] the force gains K_F, I_F, D_v are
            scheduled per force direction on its effective mass m_F (k,) [kg]
            (:func:`scheduled`); contact (k,) bool: the directions in contact (the
            columns of E_Fc), None for all.

    Returns:
        τ (n,) [N m].
    """
    # E_P u_P, eq. (36): r̈_P,d = E_Pᵀp̈_d + Ė_Pᵀṗ_d, e_P = E_Pᵀ(p_d − p)
    a = E_P.dot(E_P.T.dot(a_ff + K_P * e + D_P * e_dot + I_P * z_P))
    if E_P_dot is not None:
        a = a + E_P.dot(E_P_dot.T.dot(pdot + e_dot))
    # E_F u_F, eq. (37), plus the measured tangential force (zero under eq. 20)
    if f_P is None:
        f_P = E_P.dot(E_P.T.dot(f))
    if m_F0 > 0.0:  # the gains of each force direction at its effective mass
        KF, IF, Dv = scheduled(K_F, I_F, D_v, m_F0, m_F)
        u = (E_F.T.dot(f_d) + KF * E_F.T.dot(f_d - f) + IF * E_F.T.dot(z_F)
             - Dv * E_F.T.dot(pdot))  # (k,) along E_F's columns
        c = np.ones(E_F.shape[1], dtype=bool) if contact is None else contact
        f_c = E_F[:, c].dot(u[c]) + f_P
        if E_Fa is not None and E_Fa.shape[1]:
            a = a + E_Fa.dot(K_app * (v_app - E_Fa.T.dot(pdot)))
    else:
        u_F = f_d + K_F * (f_d - f) + I_F * z_F
        if D_v != 0.0:
            u_F = u_F - D_v * pdot
        if E_Fa is not None and E_Fa.shape[1]:
            f_c = E_Fc.dot(E_Fc.T.dot(u_F)) + f_P
            a = a + E_Fa.dot(K_app * (v_app - E_Fa.T.dot(pdot)))
        else:
            f_c = E_F.dot(E_F.T.dot(u_F)) + f_P
    w = null_rate(J_pinv, Jdot, g, g_dot, g - v, K_n, z_n, I_n)
    qdd = joint_acceleration(J_pinv, P_null, Jdot, v, E_P, E_P_dot, E_F, E_F_dot, pdot, a, w)
    return M.dot(qdd) + h + J.T.dot(f_c)


def reference(G, s, js, ts, e, e_dot, a_ff, g, g_dot, f, f_d=None, f_P=None, z_P=None,
              z_F=None, z_n=None, E_Fa=None, E_Fc=None, v_app=0.0, K_app=0.0, m_F=None,
              contact=None):
    """τ (n,) [N m] of the numpy reference step (:mod:`kdgc.control.numpy_step`): the
    law's gains G, the Pinocchio pass s, the joint split js, the task split ts and the
    step's front end (references, the force the loop reads f, its estimates and the
    integrals; the arguments of :func:`hybrid_torque`)."""
    return hybrid_torque(
        s.M, s.h, s.J, s.Jdot, s.v, s.pdot, f, js.J_pinv, js.P_null,
        ts.E_P, ts.E_P_dot, ts.E_F, ts.E_F_dot, e, e_dot, a_ff, f_d, g, g_dot,
        z_P, z_F, z_n, G.K_P, G.D_P, G.I_P, G.K_F, G.I_F, G.K_n, G.I_n,
        E_Fa=E_Fa if E_Fa is not None and E_Fa.shape[1] else None,
        v_app=v_app, K_app=K_app, D_v=G.D_v, f_P=f_P, E_Fc=E_Fc, m_F=m_F, m_F0=G.m_F0,
        contact=contact)


def kernel(G, m, k, l, curved, E_P, E_F, E_Pd, E_Fd, e, pd_ref, pdot, a_ff, f, f_d, f_tan,
           zP, zF, incontact, v_app, K_app, mF, a, f_c, tm, tl, tk):
    """The compiled form of the law's task command (numba compiles it into the step,
    :mod:`kdgc.control._compiled`): writes the task acceleration command a (m,) and the
    force command f_c (m,) of :func:`hybrid_torque` and returns the null loop's (K, I),
    which the step's joint map (the projector form) turns into τ.

    G: the packed gains (the order of :class:`HybridGains`' fields); f: the force the
    loop reads (m,) [N]; f_tan: the tangential force fed through (m,) [N]; incontact (k,)
    the contact mask; tm (m,), tl (l,), tk (k,): scratch. Task vectors in task coordinates
    (world axes); mF (k,) the effective mass along each column of E_F [kg], which the
    force gains follow when m_F0 > 0 (:func:`scheduled`)."""
    K_P, D_P, I_P, K_F, I_F, K_n, I_n, D_v = G[0], G[1], G[2], G[3], G[4], G[5], G[6], G[7]
    m_F0 = G[8]
    for i in range(m):  # u_P of eq. (36), in task coordinates
        tm[i] = a_ff[i] + K_P * e[i] + D_P * (pd_ref[i] - pdot[i]) + I_P * zP[i]
    for j in range(l):  # a = E_P E_Pᵀ u_P
        s = 0.0
        for i in range(m):
            s += E_P[i, j] * tm[i]
        tl[j] = s
    for i in range(m):
        s = 0.0
        for j in range(l):
            s += E_P[i, j] * tl[j]
        a[i] = s
    if curved:  # r̈_P,d = E_Pᵀp̈_d + Ė_Pᵀṗ_d
        for j in range(l):
            s = 0.0
            for i in range(m):
                s += E_Pd[i, j] * pd_ref[i]
            tl[j] = s
        for i in range(m):
            for j in range(l):
                a[i] += E_P[i, j] * tl[j]
    for i in range(m):  # the tangential force fed through
        f_c[i] = f_tan[i]
    for j in range(k):
        if incontact[j] > 0.5:  # u_F of eq. (37) along E_F's column j
            KF, IF, Dv = K_F, I_F, D_v
            if m_F0 > 0.0:  # the gains at this direction's effective mass
                sc = min(max(mF[j] / m_F0, 1.0 / SCHEDULE_RANGE), SCHEDULE_RANGE)
                KF, IF, Dv = (1.0 + K_F) * sc - 1.0, I_F * sc, D_v * sc
            s = 0.0
            for i in range(m):
                s += E_F[i, j] * (f_d[i] + KF * (f_d[i] - f[i]) + IF * zF[i] - Dv * pdot[i])
            for i in range(m):
                f_c[i] += E_F[i, j] * s
        else:  # approach velocity loop r̈_F = K_app (v_app − ṙ_F)
            rd = 0.0
            for i in range(m):
                rd += E_F[i, j] * pdot[i]
            for i in range(m):
                a[i] += E_F[i, j] * K_app * (v_app - rd)
    return K_n, I_n
