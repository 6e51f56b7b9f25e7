"""A surface task's references for both steps: one encoding, one set of functions.

A :class:`kdgc.control.tasks.SurfaceTask` is encoded as one float block (its parameters,
the retract's timing and its :class:`~kdgc.control.patterns.SurfacePath`'s block) and run
by the functions :func:`make` returns: in plain Python by the numpy reference step, and
compiled by numba into the control step (:mod:`kdgc.control._compiled`), so that the two
steps run the same arithmetic (docs/surface_tasks.md). The task has a state, kept with the
controller's (zeroed by ``reset()``, committed only by an accepted step): the first step's
time, tip position and rotation (the approach starts there), the tool's rotation in the
surface frame, and the first contact's time and tip position, from which the press, the
pattern and the retract are timed.

The block (offsets from its start):

=======  ==========================================================================
0        the law: 0 the hybrid law, 1 the impedance law
1-7      F [N], f_th [N], v_app [m/s], T_f [s] (the force ramp), T_a [s] (the
         alignment), δ [m] (the impedance law's depth of the virtual point for F),
         the orientation: 1 a fixed tool rotation (below), 0 the tool's own turned
         onto the normal at the first step
8-16     the tool's rotation T in the surface frame, row-major (when fixed)
17-19    p_s, the pattern's start point (world) [m]
20-28    F_s, the surface frame at the pattern's start, row-major
29-35    the retract's timing: the pattern kernel's timing block (V, T_r, 0, d, d/V + T_r
         at its offsets 2-6)
36-      the pattern's SurfacePath block (its t0 = 0)
=======  ==========================================================================

The state (:data:`NSTATE` floats): S_SET, t₀, p₀ (3), R₀ (9, row-major), T (9), the
alignment's axis a (3) and angle β [rad], S_CONTACT, t_c, p_c (3), the last phase.

The output (:data:`NOUT` floats): p_d (3), ṗ_d (3), p̈_d (3), R_d (9, row-major), ω_d (3),
α_d (3) (world axes), the force along the normal f_n [N] (the hybrid law), the phase, the
speed v [m/s] of the velocity loop along E_F (into the material > 0), the velocity mode
(1: the force loop is off along E_F, the velocity loop holds v), then the path's output.

Private. Plain Python with ``math`` that numba compiles as it is.
"""

from __future__ import annotations

import math

from kdgc.control import _pattern_kernel as PK

#: the phases, their codes (``diagnostics["phase"]``)
APPROACH, PRESS, PATTERN, RETRACT, DONE = 0.0, 1.0, 2.0, 3.0, 4.0
PHASES = ("approach", "press", "pattern", "retract", "done")

# --- the block
(K_LAW, K_FORCE, K_THRESHOLD, K_SPEED, K_RAMP, K_ALIGN, K_DEPTH, K_FIXED) = range(8)
K_TOOL = 8
K_PS = 17
K_FS = 20
K_RET = 29
K_PATH = 36

# --- the state
S_SET, S_T0 = 0, 1
S_P0 = 2
S_R0 = 5
S_TOOL = 14
S_AXIS = 23
S_ANGLE = 26
S_CONTACT, S_TC = 27, 28
S_PC = 29
S_PHASE = 32
NSTATE = 33

# --- the output
O_P, O_V, O_A, O_R, O_W, O_AL = 0, 3, 6, 9, 18, 21
O_FN, O_PHASE, O_SPEED, O_VELOCITY = 24, 25, 26, 27
O_PATH = 28
NOUT = O_PATH + PK.NOUT

#: below this sine of the angle between the tool axis and the normal, the alignment turns
#: about no axis (they are parallel) or about the tool's x axis (anti-parallel)
PARALLEL = 1e-12


def make(jit, pattern):
    """The kernel's functions, each decorated with ``jit`` (``lambda f: f``: plain Python;
    numba's ``njit(cache=True)``: compiled), ``pattern`` the pattern kernel's functions made
    with the same ``jit`` (:func:`kdgc.control._pattern_kernel.make`). Returns ``(start,
    reference, commit, smooth)``:

    * ``start(P, o, S, s, t, p, R)``: the first step's latch into the state S[s:] (t₀, the
      tip's p₀ (3,) and R₀ (3, 3), the tool's rotation T in the surface frame, the
      alignment's axis and angle);
    * ``reference(P, o, S, s, t, out)``: the references at t [s] into out (NOUT,);
    * ``commit(S, s, t, p, contact, phase)``: after an accepted step, the first contact
      (the step's contact test ``contact`` passed in the approach) and the phase;
    * ``smooth(x)``: the quintic smoothstep σ(x) and its first two derivatives in x.
    """
    evaluate, timing = pattern[0], pattern[1]

    @jit
    def smooth(x):
        if x <= 0.0:
            return 0.0, 0.0, 0.0
        if x >= 1.0:
            return 1.0, 0.0, 0.0
        return (x**3 * (10.0 - 15.0 * x + 6.0 * x * x), 30.0 * x * x * (1.0 - x) ** 2,
                60.0 * x * (1.0 - x) * (1.0 - 2.0 * x))

    @jit
    def rotate(a0, a1, a2, angle, M, o, out, oo):
        """out[oo:oo+9] = Rot(a, angle) M[o:o+9] (row-major 3x3; a unit)."""
        c, sn = math.cos(angle), math.sin(angle)
        one = 1.0 - c
        q0 = c + one * a0 * a0
        q1 = -sn * a2 + one * a0 * a1
        q2 = sn * a1 + one * a0 * a2
        q3 = sn * a2 + one * a1 * a0
        q4 = c + one * a1 * a1
        q5 = -sn * a0 + one * a1 * a2
        q6 = -sn * a1 + one * a2 * a0
        q7 = sn * a0 + one * a2 * a1
        q8 = c + one * a2 * a2
        for j in range(3):
            m0, m1, m2 = M[o + j], M[o + 3 + j], M[o + 6 + j]
            out[oo + j] = q0 * m0 + q1 * m1 + q2 * m2
            out[oo + 3 + j] = q3 * m0 + q4 * m1 + q5 * m2
            out[oo + 6 + j] = q6 * m0 + q7 * m1 + q8 * m2

    @jit
    def target(P, fs, ot, R, i, j):
        """(F_s T R₀ᵀ)[i, j], T the fixed tool rotation at P[ot:] (row-major)."""
        q = 0.0
        for c in range(3):
            rt = (P[fs + 3 * i] * P[ot + c] + P[fs + 3 * i + 1] * P[ot + 3 + c]
                  + P[fs + 3 * i + 2] * P[ot + 6 + c])
            q += rt * R[j, c]
        return q

    @jit
    def start(P, o, S, s, t, p, R):
        S[s + S_SET] = 1.0
        S[s + S_T0] = t
        for i in range(3):
            S[s + S_P0 + i] = p[i]
            for j in range(3):
                S[s + S_R0 + 3 * i + j] = R[i, j]
        fs = o + K_FS
        if P[o + K_FIXED] > 0.5:  # the turn Q = F_s T R₀ᵀ onto the fixed target, by its log
            ot = o + K_TOOL
            for i in range(9):
                S[s + S_TOOL + i] = P[ot + i]
            q0, q1, q2 = target(P, fs, ot, R, 0, 0), target(P, fs, ot, R, 0, 1), \
                target(P, fs, ot, R, 0, 2)
            q3, q4, q5 = target(P, fs, ot, R, 1, 0), target(P, fs, ot, R, 1, 1), \
                target(P, fs, ot, R, 1, 2)
            q6, q7, q8 = target(P, fs, ot, R, 2, 0), target(P, fs, ot, R, 2, 1), \
                target(P, fs, ot, R, 2, 2)
            w0, w1, w2 = 0.5 * (q7 - q5), 0.5 * (q2 - q6), 0.5 * (q3 - q1)
            sn = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
            cs = 0.5 * (q0 + q4 + q8 - 1.0)
            beta = math.atan2(sn, cs)
            if cs > -0.99 and sn > PARALLEL:
                a0, a1, a2 = w0 / sn, w1 / sn, w2 / sn
            elif cs > 0.0:  # no turn
                a0, a1, a2 = 0.0, 0.0, 1.0
                beta = 0.0
            else:  # near π: the axis from the symmetric part, its sign from the skew part
                a0 = math.sqrt(max((q0 - cs) / (1.0 - cs), 0.0))
                a1 = math.sqrt(max((q4 - cs) / (1.0 - cs), 0.0))
                a2 = math.sqrt(max((q8 - cs) / (1.0 - cs), 0.0))
                if a0 >= a1 and a0 >= a2:  # signs relative to the largest component
                    a1 = math.copysign(a1, q1 + q3)
                    a2 = math.copysign(a2, q2 + q6)
                elif a1 >= a2:
                    a0 = math.copysign(a0, q1 + q3)
                    a2 = math.copysign(a2, q5 + q7)
                else:
                    a0 = math.copysign(a0, q2 + q6)
                    a1 = math.copysign(a1, q5 + q7)
                if a0 * w0 + a1 * w1 + a2 * w2 < 0.0:
                    a0, a1, a2 = -a0, -a1, -a2
                na = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
                a0, a1, a2 = a0 / na, a1 / na, a2 / na
        else:  # the smallest turn of the tool's z axis z₀ onto the normal n (F_s's z)
            z0, z1, z2 = R[0, 2], R[1, 2], R[2, 2]
            n0, n1, n2 = P[fs + 2], P[fs + 5], P[fs + 8]
            c0, c1, c2 = z1 * n2 - z2 * n1, z2 * n0 - z0 * n2, z0 * n1 - z1 * n0
            sn = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
            cs = z0 * n0 + z1 * n1 + z2 * n2
            beta = math.atan2(sn, cs)
            if sn > PARALLEL:
                a0, a1, a2 = c0 / sn, c1 / sn, c2 / sn
            elif cs > 0.0:  # along it already
                a0, a1, a2 = n0, n1, n2
                beta = 0.0
            else:  # anti-parallel: half a turn about the tool's x axis
                a0, a1, a2 = R[0, 0], R[1, 0], R[2, 0]
            rotate(a0, a1, a2, beta, S, s + S_R0, S, s + S_TOOL)  # R_al = Rot(a, β) R₀
            for j in range(3):  # T = F_sᵀ R_al, column by column
                r0, r1, r2 = S[s + S_TOOL + j], S[s + S_TOOL + 3 + j], S[s + S_TOOL + 6 + j]
                S[s + S_TOOL + j] = P[fs] * r0 + P[fs + 3] * r1 + P[fs + 6] * r2
                S[s + S_TOOL + 3 + j] = P[fs + 1] * r0 + P[fs + 4] * r1 + P[fs + 7] * r2
                S[s + S_TOOL + 6 + j] = P[fs + 2] * r0 + P[fs + 5] * r1 + P[fs + 8] * r2
        S[s + S_AXIS], S[s + S_AXIS + 1], S[s + S_AXIS + 2] = a0, a1, a2
        S[s + S_ANGLE] = beta

    @jit
    def reference(P, o, S, s, t, out):
        op = o + K_PATH
        F, fth, v_app = P[o + K_FORCE], P[o + K_THRESHOLD], P[o + K_SPEED]
        Tf, Ta, delta = P[o + K_RAMP], P[o + K_ALIGN], P[o + K_DEPTH]
        impedance = P[o + K_LAW] > 0.5
        t0, tc = S[s + S_T0], S[s + S_TC]
        contact = S[s + S_CONTACT] > 0.5
        T_path = P[op + PK.K_DURATION]
        ro = o + K_RET
        T_ret = P[ro + PK.K_DURATION]
        # the phase, from the first contact's time t_c
        phase = APPROACH
        tp = tr = tm = 0.0
        if contact:
            tp = max(tc + Tf, t0 + Ta)  # the pattern starts
            tr = tp + T_path            # the retract starts: the force ramps down
            tm = tr + Tf                # ... then the motion away
            if t < tp:
                phase = PRESS
            elif t < tr:
                phase = PATTERN
            elif t < tm + T_ret:
                phase = RETRACT
            else:
                phase = DONE
        # the point, its rates, the rotation and its rates (world)
        ps, fs = o + K_PS, o + K_FS
        h = 0.0  # the first tip's height along the normal from p_s (< 0: above)
        for i in range(3):
            h += P[fs + 3 * i + 2] * (S[s + S_P0 + i] - P[ps + i])
        if phase <= PRESS:  # turned from the first tip's pose onto the pattern's start
            if Ta > 0.0:
                sg, sgd, sgdd = smooth((t - t0) / Ta)
                sgd, sgdd = sgd / Ta, sgdd / (Ta * Ta)
            else:
                sg, sgd, sgdd = 1.0, 0.0, 0.0
            for i in range(3):
                n_i = P[fs + 3 * i + 2]
                w_i = S[s + S_P0 + i] - P[ps + i] - h * n_i  # the tangential offset
                out[O_P + i] = P[ps + i] + w_i * (1.0 - sg)
                out[O_V + i] = -w_i * sgd
                out[O_A + i] = -w_i * sgdd
                out[O_W + i] = S[s + S_AXIS + i] * S[s + S_ANGLE] * sgd
                out[O_AL + i] = S[s + S_AXIS + i] * S[s + S_ANGLE] * sgdd
            if sg < 1.0:  # R_d = Rot(a, β σ) R₀
                rotate(S[s + S_AXIS], S[s + S_AXIS + 1], S[s + S_AXIS + 2],
                       S[s + S_ANGLE] * sg, S, s + S_R0, out, O_R)
            else:  # R_d = F_s T
                for i in range(3):
                    for j in range(3):
                        out[O_R + 3 * i + j] = (P[fs + 3 * i] * S[s + S_TOOL + j]
                                                + P[fs + 3 * i + 1] * S[s + S_TOOL + 3 + j]
                                                + P[fs + 3 * i + 2] * S[s + S_TOOL + 6 + j])
        else:  # on the pattern, from t_p (held at its end after it)
            evaluate(P, op, t - tp, out[O_PATH:])
            for i in range(3):
                out[O_P + i] = out[O_PATH + i]
                out[O_V + i] = out[O_PATH + 3 + i]
                out[O_A + i] = out[O_PATH + 6 + i]
                out[O_W + i] = out[O_PATH + 18 + i]
                out[O_AL + i] = out[O_PATH + 21 + i]
                for j in range(3):  # R_d = F(t − t_p) T
                    out[O_R + 3 * i + j] = (out[O_PATH + 9 + 3 * i] * S[s + S_TOOL + j]
                                            + out[O_PATH + 10 + 3 * i] * S[s + S_TOOL + 3 + j]
                                            + out[O_PATH + 11 + 3 * i] * S[s + S_TOOL + 6 + j])
        # the force along the normal and, for the impedance law, the virtual point's depth
        # below the surface along it (x, ẋ, ẍ)
        velocity = 0.0
        speed = v_app
        fn = fth
        x = xd = xdd = 0.0
        if phase == APPROACH:
            x, xd = h + v_app * (t - t0), v_app
        elif phase == PRESS or phase == PATTERN:
            r, rd, rdd = smooth((t - tc) / Tf)
            fn = fth + (F - fth) * r
            xc = h + v_app * (tc - t0)  # the virtual point's depth at the contact
            x = xc + (delta - xc) * r
            xd, xdd = (delta - xc) * rd / Tf, (delta - xc) * rdd / (Tf * Tf)
        elif phase == RETRACT and t < tm:
            r, rd, rdd = smooth((t - tr) / Tf)
            fn = F - (F - fth) * r
            x, xd, xdd = delta * (1.0 - r), -delta * rd / Tf, -delta * rdd / (Tf * Tf)
        else:  # away from the surface along the normal: the velocity loop
            sr, srd, srdd = timing(P, ro, t - tm)
            fn = 0.0
            velocity = 1.0
            speed = -srd
            x, xd, xdd = -sr, -srd, -srdd
        out[O_FN], out[O_PHASE], out[O_SPEED], out[O_VELOCITY] = fn, phase, speed, velocity
        if impedance:  # p_v = p_d + x n: n = F_s's z before the pattern, the frame's after
            if phase <= PRESS:
                for i in range(3):
                    n_i = P[fs + 3 * i + 2]
                    out[O_P + i] += x * n_i
                    out[O_V + i] += xd * n_i
                    out[O_A + i] += xdd * n_i
            else:  # ṅ = ω × n, n̈ = α × n + ω × (ω × n)
                n0, n1, n2 = out[O_PATH + 11], out[O_PATH + 14], out[O_PATH + 17]
                w0, w1, w2 = out[O_W], out[O_W + 1], out[O_W + 2]
                b0, b1, b2 = out[O_AL], out[O_AL + 1], out[O_AL + 2]
                d0, d1, d2 = w1 * n2 - w2 * n1, w2 * n0 - w0 * n2, w0 * n1 - w1 * n0
                e0 = b1 * n2 - b2 * n1 + w1 * d2 - w2 * d1
                e1 = b2 * n0 - b0 * n2 + w2 * d0 - w0 * d2
                e2 = b0 * n1 - b1 * n0 + w0 * d1 - w1 * d0
                out[O_P] += x * n0
                out[O_P + 1] += x * n1
                out[O_P + 2] += x * n2
                out[O_V] += xd * n0 + x * d0
                out[O_V + 1] += xd * n1 + x * d1
                out[O_V + 2] += xd * n2 + x * d2
                out[O_A] += xdd * n0 + 2.0 * xd * d0 + x * e0
                out[O_A + 1] += xdd * n1 + 2.0 * xd * d1 + x * e1
                out[O_A + 2] += xdd * n2 + 2.0 * xd * d2 + x * e2

    @jit
    def commit(S, s, t, p, contact, phase):
        if contact and not S[s + S_CONTACT] > 0.5:
            S[s + S_CONTACT] = 1.0
            S[s + S_TC] = t
            for i in range(3):
                S[s + S_PC + i] = p[i]
        S[s + S_PHASE] = phase

    return start, reference, commit, smooth
