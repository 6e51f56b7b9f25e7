"""The online normal estimate of an :class:`kdgc.UnknownSurface` for both steps: one
encoding, one set of functions.

The estimator (docs/unknown_surface.md) is encoded as one float block (its parameters)
and run by the functions :func:`make` returns: in plain Python by the numpy reference
step, and compiled by numba into the control step (:mod:`kdgc.control._compiled`), so
that the two steps run the same arithmetic. Its state is kept with the controller's
(zeroed by ``reset()``, committed only by an accepted step).

One period (dt_k = t − t_prev [s]; the first call and a repeated t take dt_k = dt, 0):

* contact: the measured force along the estimate, n̂ᵀf, above f_th [N] (the first
  time: t_c is latched and the estimate starts from the guess);
* the measurement: the force with its part along the tip's velocity removed,
  z = f − (fᵀṗ / ‖ṗ‖²) ṗ (Coulomb friction lies along the slip, which is tangent to the
  surface: z is along the normal at any μ), ẑ = z/‖z‖, with the weight
  w = σ((t − t_c)/T_s) w_v, w_v = ‖ṗ‖² / (‖ṗ‖² + v_s²) (σ a smoothstep: the impact settles
  after the first contact; at rest the slip is not seen and the estimate holds), and w = 0
  where ‖z‖ < ½‖f‖ (the velocity is then mostly along the force);
* the filter, on the unit sphere: the innovation e = w (I − n̂n̂ᵀ) ẑ, the rate
  ω_n = (I − n̂n̂ᵀ) C ṗ + k₁ e [1/s] (the estimate's time derivative, ṅ̂ = ω_n: the
  Ė_F the laws use), C ← C + dt_k k₂ e ṗᵀ / (‖ṗ‖² + v_s²) (the normal's rate per unit
  of tip velocity [1/m]: the surface's shape operator along the path, learnt), and
  n̂ ← (n̂ + dt_k ω_n) / ‖n̂ + dt_k ω_n‖;
* the confidence, in [0, 1]: w (1 when the tip slides well above v_s after the impact, 0
  before contact, at rest and at the impact).

Out of contact after the first contact, the estimate and C are held (ω_n = 0).

The block (offsets from its start): the guess g (3, unit, into the material), k₁ [1/s],
k₂ [1/s²], v_s [m/s], f_th [N], T_s [s], the plan-view flag (1: the laws that command a
force track the position reference's projection along g, Π = I − ggᵀ, see ``plan``).

The state (:data:`NSTATE` floats): S_SET, S_CONTACT (the first contact seen), t_c [s],
S_TSET, t_prev [s], n̂ (3), C (9, row-major) [1/m], p_c (3) [m] (the tip at the last
step in contact; before the first, at the first step), S_IN (in contact at the last
step).

The output (:data:`NOUT` floats): n̂ (3) used by this step, ω_n (3) [1/s], φ̂ = n̂ᵀ(p −
p_c) [m], the confidence, the contact flag, the learnt normal curvature along the slide
κ = −ṗᵀCṗ/‖ṗ‖² [1/m] (> 0 convex, as a ball pressed from outside; 0 below v_s, where
the slide's direction is the noise's).

Private. Plain Python with ``math`` that numba compiles as it is.
"""

from __future__ import annotations

import math

# --- the block
P_GUESS, P_K1, P_K2, P_VS, P_FTH, P_SETTLE, P_PLAN = 0, 3, 4, 5, 6, 7, 8
NPAR = 9

# --- the state
S_SET, S_CONTACT, S_TC, S_TSET, S_T = 0, 1, 2, 3, 4
S_N = 5
S_C = 8
S_PC = 17
S_IN = 20
NSTATE = 21

# --- the output
O_N, O_RATE, O_PHI, O_CONF, O_IN, O_CURV = 0, 3, 6, 7, 8, 9
NOUT = 10

#: the measurement is not trusted where removing its part along ṗ leaves less than this
#: fraction of the force (the velocity is then mostly along the force: an impact)
Z_MIN = 0.5


def make(jit):
    """The kernel's functions, each decorated with ``jit`` (``lambda f: f``: plain Python;
    numba's ``njit(cache=True)``: compiled). Returns ``(start, estimate, plan)``:

    * ``start(P, o, S, s, p)``: the first step's latch into the state S[s:] (the guess,
      C = 0, p_c = p);
    * ``estimate(P, o, S, s, t, p, pdot, f, dt, out)``: this step's estimate into out
      (NOUT,) and the state S[s:] advanced to the next step's (the caller keeps it only
      when the step is accepted); p, ṗ, f: the tip's position [m], velocity [m/s] and the
      measured force [N] (world axes, the first three entries read);
    * ``plan(P, o, pdot, e, pd_ref, a_ff)``: the plan view of the position reference, in
      place: e ← Π e, ṗ_d ← Π ṗ_d + ggᵀṗ (so that ė = Π(ṗ_d − ṗ)), p̈_d ← Π p̈_d (the
      first three entries; the height along g is the contact's, not the reference's).
    """

    @jit
    def start(P, o, S, s, p):
        S[s + S_SET] = 1.0
        S[s + S_CONTACT] = 0.0
        S[s + S_TSET] = 0.0
        S[s + S_IN] = 0.0
        for i in range(3):
            S[s + S_N + i] = P[o + P_GUESS + i]
            S[s + S_PC + i] = p[i]
        for i in range(9):
            S[s + S_C + i] = 0.0

    @jit
    def estimate(P, o, S, s, t, p, pdot, f, dt, out):
        n0, n1, n2 = S[s + S_N], S[s + S_N + 1], S[s + S_N + 2]
        f0, f1, f2 = f[0], f[1], f[2]
        v0, v1, v2 = pdot[0], pdot[1], pdot[2]
        dt_k = dt
        if S[s + S_TSET] > 0.5:
            dt_k = t - S[s + S_T]
            if dt_k > 2.0 * dt:  # a late call: the filter does not jump
                dt_k = 2.0 * dt
        fn = n0 * f0 + n1 * f1 + n2 * f2
        contact = fn > P[o + P_FTH]
        out[O_N], out[O_N + 1], out[O_N + 2] = n0, n1, n2
        pc0, pc1, pc2 = S[s + S_PC], S[s + S_PC + 1], S[s + S_PC + 2]
        out[O_PHI] = n0 * (p[0] - pc0) + n1 * (p[1] - pc1) + n2 * (p[2] - pc2)
        out[O_RATE] = out[O_RATE + 1] = out[O_RATE + 2] = 0.0
        out[O_CONF] = out[O_CURV] = 0.0
        out[O_IN] = 1.0 if contact else 0.0
        S[s + S_T], S[s + S_TSET] = t, 1.0
        S[s + S_IN] = 1.0 if contact else 0.0
        if not contact:
            return
        if not S[s + S_CONTACT] > 0.5:  # the first contact: the estimate starts here
            S[s + S_CONTACT], S[s + S_TC] = 1.0, t
        for i in range(3):
            S[s + S_PC + i] = p[i]
        vs = P[o + P_VS]
        speed2 = v0 * v0 + v1 * v1 + v2 * v2
        # the measurement: f without its part along the slip (friction lies along it)
        z0, z1, z2 = f0, f1, f2
        w_v = speed2 / (speed2 + vs * vs) if speed2 > 0.0 else 0.0
        if speed2 > 0.0:
            c = (f0 * v0 + f1 * v1 + f2 * v2) / speed2
            z0, z1, z2 = f0 - c * v0, f1 - c * v1, f2 - c * v2
        nz = math.sqrt(z0 * z0 + z1 * z1 + z2 * z2)
        nf = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
        # its weight: from zero at the first contact to one once the impact has settled
        x = (t - S[s + S_TC]) / P[o + P_SETTLE] if P[o + P_SETTLE] > 0.0 else 1.0
        w = 1.0 if x >= 1.0 else (0.0 if x <= 0.0 else x * x * x * (10.0 - 15.0 * x
                                                                     + 6.0 * x * x))
        w *= w_v  # (at rest the slip is not seen: the estimate holds)
        if not (nz > 0.0 and nz >= Z_MIN * nf):
            w = 0.0
        e0 = e1 = e2 = 0.0
        if w > 0.0:
            z0, z1, z2 = z0 / nz, z1 / nz, z2 / nz
            nzd = n0 * z0 + n1 * z1 + n2 * z2
            e0, e1, e2 = w * (z0 - nzd * n0), w * (z1 - nzd * n1), w * (z2 - nzd * n2)
        # the rate: the learnt shape along ṗ, off the estimate, plus the innovation's pull
        C = s + S_C
        r0 = S[C] * v0 + S[C + 1] * v1 + S[C + 2] * v2
        r1 = S[C + 3] * v0 + S[C + 4] * v1 + S[C + 5] * v2
        r2 = S[C + 6] * v0 + S[C + 7] * v1 + S[C + 8] * v2
        rn = n0 * r0 + n1 * r1 + n2 * r2
        if speed2 >= vs * vs:  # the curvature along the slide: ṅ = −κ ṗ on a ball, κ = 1/R
            out[O_CURV] = -(v0 * r0 + v1 * r1 + v2 * r2) / speed2
        k1 = P[o + P_K1]
        w0 = r0 - rn * n0 + k1 * e0
        w1 = r1 - rn * n1 + k1 * e1
        w2 = r2 - rn * n2 + k1 * e2
        out[O_RATE], out[O_RATE + 1], out[O_RATE + 2] = w0, w1, w2
        out[O_CONF] = w
        g = dt_k * P[o + P_K2] / (speed2 + vs * vs)
        e = (e0, e1, e2)
        for i in range(3):
            gi = g * e[i]
            S[C + 3 * i] += gi * v0
            S[C + 3 * i + 1] += gi * v1
            S[C + 3 * i + 2] += gi * v2
        if w0 != 0.0 or w1 != 0.0 or w2 != 0.0:  # (at rest it holds, to the last bit)
            a0, a1, a2 = n0 + dt_k * w0, n1 + dt_k * w1, n2 + dt_k * w2
            na = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
            S[s + S_N], S[s + S_N + 1], S[s + S_N + 2] = a0 / na, a1 / na, a2 / na

    @jit
    def plan(P, o, pdot, e, pd_ref, a_ff):
        g0, g1, g2 = P[o + P_GUESS], P[o + P_GUESS + 1], P[o + P_GUESS + 2]
        ge = g0 * e[0] + g1 * e[1] + g2 * e[2]
        gv = g0 * (pd_ref[0] - pdot[0]) + g1 * (pd_ref[1] - pdot[1]) + g2 * (pd_ref[2] - pdot[2])
        ga = g0 * a_ff[0] + g1 * a_ff[1] + g2 * a_ff[2]
        e[0], e[1], e[2] = e[0] - ge * g0, e[1] - ge * g1, e[2] - ge * g2
        for i in range(3):
            gi = P[o + P_GUESS + i]
            pd_ref[i] = pd_ref[i] - gv * gi
        a_ff[0], a_ff[1], a_ff[2] = a_ff[0] - ga * g0, a_ff[1] - ga * g1, a_ff[2] - ga * g2

    return start, estimate, plan
