"""The KDGC impedance law (paper eqs. 31-33 with the target impedances 28-30), as one
unit: its gains (:class:`ImpedanceParams`), its torque in the paper's notation
(:func:`impedance_torque`, run by the numpy reference step through :func:`reference`), its
compiled form (:func:`kernel`) and its loop model for :mod:`kdgc.control.stability` (the
methods of the gains). The reference and the kernel are written side by side and held to
1e-10 by ``tests/test_step_parity.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from kdgc.control.laws.base import Gains, gain, names
from kdgc.control.laws.common import joint_acceleration, null_rate

NAME = "impedance"
#: the law sets the force through the target impedance, it commands none along E_F
FORCE = False
#: the joint-space inverse of the task command: the KDGC projector form (J⁺, P_null)
JOINT_MAP = "projector"


@dataclass(frozen=True, repr=False)
class ImpedanceParams(Gains):
    """Target impedances of eqs. (28)-(30) (the paper's values by default): the
    q̇_null error decays at the rate K_n/D_n [1/s]."""

    law: ClassVar[str] = NAME
    POSITIVE: ClassVar[tuple] = ("M_P", "M_F", "D_n")

    K_P: float = gain(1000.0, "N/m", "target stiffness along E_P")
    D_P: float = gain(22.0, "N s/m", "target damping along E_P")
    M_P: float = gain(1.0, "kg", "target mass along E_P")
    K_F: float = gain(1000.0, "N/m", "target stiffness along E_F")
    D_F: float = gain(100.0, "N s/m", "target damping along E_F")
    M_F: float = gain(5.0, "kg", "target mass along E_F")
    K_n: float = gain(100.0, "-", "null-loop gain (rate K_n/D_n)")
    D_n: float = gain(1.0, "-", "null-loop damping (rate K_n/D_n)")

    # ---- the loop model (kdgc.control.stability)
    def motion_loop(self) -> tuple:
        """(K, D, I) of one motion-controlled coordinate in free motion, r̈ = −K e − D ė
        with K = K_P/M_P [1/s²], D = D_P/M_P [1/s], I = 0 (eq. 28)."""
        return self.K_P / self.M_P, self.D_P / self.M_P, 0.0

    def null_loop(self) -> tuple:
        """(K, I) of the null-velocity loop: the rate K_n/D_n [1/s], no integral (eq. 30)."""
        return self.K_n / self.D_n, 0.0

    def force_loop(self, x, xd, y, z, m: float) -> tuple:
        """The force held over a period along one force-controlled direction as a row
        over the sampled loop's state (eq. 32: ẍ = a_k + (y_k − f)/m with
        a_k = −(D_F ẋ_k + K_F x_k + y_k)/M_F, the error measured from the virtual
        trajectory: the held "force" is m a_k + y_k), and False: no integral state. x, xd,
        y, z: rows of the penetration [m], its rate [m/s], the measured force [N] and an
        unused integral; m the effective mass [kg]."""
        acc = -(self.D_F * xd + self.K_F * x + y) / self.M_F
        return m * acc + y, False

    @classmethod
    def designed(cls, w: float, w_null: float):
        """Along E_P K_P = w² [N/m], D_P = 1.6w [N s/m], M_P = 1 [kg] (a PD at ζ = 0.8 of
        bandwidth w [rad/s]); along E_F M_F = 1 [kg] and the default K_F, D_F (``fit``
        picks them with :meth:`with_force_gain`); the null loop K_n = w_null, D_n = 1."""
        return cls(K_P=w * w, D_P=1.6 * w, M_P=1.0, M_F=1.0, K_n=w_null, D_n=1.0)

    def with_force_gain(self, kf: float, m_design: float | None = None):
        """The gains fit tries for the force gain kf (``m_design``: unused, the impedance
        law's gains are not scheduled): the target stiffness along E_F
        K_F = 100·kf [N/m], critically damped, D_F = 2√(K_F M_F) [N s/m]."""
        K_F = kf * 100.0
        yield replace(self, K_F=K_F, D_F=2.0 * np.sqrt(K_F * self.M_F))


#: the law's gains class
GAINS = ImpedanceParams

#: the order of the gains in the packed block the kernel reads (G[0], G[1], ...)
assert names(ImpedanceParams) == ("K_P", "D_P", "M_P", "K_F", "D_F", "M_F", "K_n", "D_n")


def impedance_torque(M, h, J, Jdot, v, pdot, f, J_pinv, P_null,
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
    a = (a_ff + E_P.dot(E_P.T.dot((D_P * e_dot + K_P * e - f) / M_P))
         + E_F.dot(E_F.T.dot((D_F * e_dot + K_F * e - f) / M_F)))
    if E_P_dot is not None:
        pdot_d = pdot + e_dot
        a = a + E_P.dot(E_P_dot.T.dot(pdot_d)) + E_F.dot(E_F_dot.T.dot(pdot_d))
    w = null_rate(J_pinv, Jdot, g, g_dot, g - v, K_n / D_n)
    qdd = joint_acceleration(J_pinv, P_null, Jdot, v, E_P, E_P_dot, E_F, E_F_dot, pdot, a, w)
    return M.dot(qdd) + h + J.T.dot(f)


def reference(G, s, js, ts, e, e_dot, a_ff, g, g_dot, f, **_):
    """τ (n,) [N m] of the numpy reference step: the law's parameters G, the Pinocchio
    pass s, the joint split js, the task split ts, the virtual trajectory's error e,
    e_dot and p̈_v a_ff, the null field g, g_dot and the measured force f (the arguments
    of :func:`impedance_torque`; the force laws' front end is not used)."""
    return impedance_torque(
        s.M, s.h, s.J, s.Jdot, s.v, s.pdot, f, js.J_pinv, js.P_null,
        ts.E_P, ts.E_P_dot, ts.E_F, ts.E_F_dot, e, e_dot, a_ff, g, g_dot,
        G.K_P, G.D_P, G.M_P, G.K_F, G.D_F, G.M_F, G.K_n, G.D_n)


def kernel(G, m, k, l, curved, E_P, E_F, E_Pd, E_Fd, e, pd_ref, pdot, a_ff, f, f_d, f_tan,
           zP, zF, incontact, v_app, K_app, mF, a, f_c, tm, tl, tk):
    """The compiled form of the law's task command (the signature of
    :func:`kdgc.control.laws.hybrid.kernel`; the force laws' inputs f_d, f_tan, zP, zF,
    incontact, v_app, K_app are not used): writes a (m,) and f_c = f (m,) of
    :func:`impedance_torque` and returns the null loop's (K_n/D_n, 0)."""
    K_P, D_P, M_P, K_F, D_F, M_F, K_n, D_n = G[0], G[1], G[2], G[3], G[4], G[5], G[6], G[7]
    for i in range(m):  # the target impedances (28)-(29) through eq. (32)
        tm[i] = (D_P * (pd_ref[i] - pdot[i]) + K_P * e[i] - f[i]) / M_P
    for j in range(l):
        s = 0.0
        for i in range(m):
            s += E_P[i, j] * tm[i]
        tl[j] = s
    for i in range(m):
        s = a_ff[i]
        for j in range(l):
            s += E_P[i, j] * tl[j]
        a[i] = s
    for i in range(m):
        tm[i] = (D_F * (pd_ref[i] - pdot[i]) + K_F * e[i] - f[i]) / M_F
    for j in range(k):
        s = 0.0
        for i in range(m):
            s += E_F[i, j] * tm[i]
        tk[j] = s
    for i in range(m):
        for j in range(k):
            a[i] += E_F[i, j] * tk[j]
    if curved:  # Ė_Pᵀṗ_v and Ė_Fᵀṗ_v along E_P, E_F
        for j in range(l):
            s = 0.0
            for i in range(m):
                s += E_Pd[i, j] * pd_ref[i]
            tl[j] = s
        for j in range(k):
            s = 0.0
            for i in range(m):
                s += E_Fd[i, j] * pd_ref[i]
            tk[j] = s
        for i in range(m):
            for j in range(l):
                a[i] += E_P[i, j] * tl[j]
            for j in range(k):
                a[i] += E_F[i, j] * tk[j]
    for i in range(m):
        f_c[i] = f[i]
    return K_n / D_n, 0.0
