"""The surface paths' evaluation for both steps: one encoding, one set of functions.

A :class:`kdgc.control.patterns.SurfacePath` on a :class:`Plane`, :class:`Sphere` or
:class:`Cylinder` is encoded as one float block (:func:`kdgc.control.patterns.SurfacePath`
builds it) and evaluated by the functions :func:`make` returns: in plain Python by the
path's own ``__call__`` (what the numpy reference step runs), and compiled by numba into
the control step (:mod:`kdgc.control._compiled`), so the two steps evaluate the same
mathematics (docs/patterns.md):

* the timing law: the arc length s(t) of the pattern in its chart [m], at rest at both ends,
  the speed ramped up and down with the quintic smoothstep over ``ramp`` seconds;
* the pattern in the chart: w(s) = (u, v) [m] and its first two derivatives in s (a
  polyline with quintic corner blends, a circle, an Archimedean spiral by arc length);
* the chart: the surface point p(u, v) [m] (world frame), its velocity and acceleration,
  and the surface frame F = [e₁ | n × e₁ | n] (n the normal into the material) with its
  angular velocity and acceleration [rad/s, rad/s²] (world axes).

The block (offsets from its start):

======  ==============================================================================
0       chart: PLANE, SPHERE or CYLINDER
1       pattern: POLYLINE, CIRCLE or SPIRAL
2-6     speed V [m/s], ramp T_r [s], t0 [s], length L [m], duration T [s]
7-15    F0, the surface frame at the chart's origin (row-major)
16-39   the chart (CHART_*: see each chart's function)
40-     the pattern (PAT_*: see each pattern's function)
======  ==============================================================================

The output (NOUT = 33 floats): p (3), ṗ (3), p̈ (3), F (9, row-major), ω (3), α (3), and
9 floats of scratch.

Private. Plain Python with ``math`` (no allocation, no numpy call on the hot path) that
numba compiles as it is.
"""

from __future__ import annotations

import math

PLANE, SPHERE, CYLINDER = 0.0, 1.0, 2.0
POLYLINE, CIRCLE, SPIRAL = 0.0, 1.0, 2.0
K_CHART, K_PATTERN, K_SPEED, K_RAMP, K_T0, K_LENGTH, K_DURATION = 0, 1, 2, 3, 4, 5, 6
K_FRAME = 7
K_CH = 16
K_PAT = 40
#: floats of the output: p, ṗ, p̈, F (row-major), ω, α, then 9 of scratch
NOUT = 33
#: below this angle [rad] the sphere chart's coefficients (x − sin x)/x³ and the rates a'/x,
#: b'/x are evaluated by their series (to 1e-14; the closed forms lose digits below)
SERIES_BELOW = 0.3
#: Newton iterations of the spiral's angle at most
NEWTON_STEPS = 60


def make(jit):
    """The kernel's functions, each decorated with ``jit``: ``lambda f: f`` gives them in
    plain Python, numba's ``njit(cache=True)`` compiled. Returns ``(evaluate, timing,
    pattern, spiral_length)``:

    * ``evaluate(P, o, t, out)``: the path of the block P[o:] at t [s] into out (NOUT,);
    * ``timing(P, o, t)``: (s, ṡ, s̈) [m, m/s, m/s²];
    * ``pattern(P, o, s)``: (u, v, u', v', u'', v'') at arc length s [m] (' = d/ds);
    * ``spiral_length(r0, b, θ)``: the spiral's arc length S(θ) [m].
    """

    @jit
    def timing(P, o, t):
        V, Tr, t0 = P[o + K_SPEED], P[o + K_RAMP], P[o + K_T0]
        L, T = P[o + K_LENGTH], P[o + K_DURATION]
        if t <= t0:
            return 0.0, 0.0, 0.0
        if t >= t0 + T:  # (at rest from the end's time as the caller computes it)
            return L, 0.0, 0.0
        tau = t - t0
        if tau < Tr:  # ṡ = V σ(x), σ the quintic smoothstep, s = V T_r ∫σ
            x = tau / Tr
            return (V * Tr * x**4 * (2.5 - 3.0 * x + x * x),
                    V * x**3 * (10.0 - 15.0 * x + 6.0 * x * x),
                    V * 30.0 * x * x * (1.0 - x) ** 2 / Tr)
        if tau <= T - Tr:
            return V * (tau - 0.5 * Tr), V, 0.0
        y = (T - tau) / Tr
        return (L - V * Tr * y**4 * (2.5 - 3.0 * y + y * y),
                V * y**3 * (10.0 - 15.0 * y + 6.0 * y * y),
                -V * 30.0 * y * y * (1.0 - y) ** 2 / Tr)

    @jit
    def polyline(P, b, s):
        """N points w_i, the blend width β [m], then the points (2N), the arc lengths S_i
        at the points (N) and the unit directions d_i of the N − 1 segments (2(N − 1)).
        Corner j (1 ≤ j ≤ N − 2) is blended over |s − S_j| < β/2: with x = s − S_j and
        y = x/β + ½, w = w_j + d_{j−1} x + (d_j − d_{j−1}) β(2.5y⁴ − 3y⁵ + y⁶), so that
        w' = d_{j−1} + (d_j − d_{j−1}) σ(y) (σ the quintic smoothstep) is continuous and
        w'' = (d_j − d_{j−1}) σ'(y)/β continuous too (zero at the window's ends)."""
        N = int(P[b])
        beta = P[b + 1]
        pts = b + 2
        S = pts + 2 * N
        D = S + N
        lo, hi = 0, N - 2  # the segment: the last i with S_i <= s
        while lo < hi:
            mid = (lo + hi + 1) // 2
            if P[S + mid] <= s:
                lo = mid
            else:
                hi = mid - 1
        i = lo
        j = -1
        if i >= 1 and s - P[S + i] < 0.5 * beta:
            j = i
        elif i + 1 <= N - 2 and P[S + i + 1] - s < 0.5 * beta:
            j = i + 1
        if j < 0:
            x = s - P[S + i]
            du, dv = P[D + 2 * i], P[D + 2 * i + 1]
            return P[pts + 2 * i] + du * x, P[pts + 2 * i + 1] + dv * x, du, dv, 0.0, 0.0
        x = s - P[S + j]
        y = x / beta + 0.5
        H = y**3 * (10.0 - 15.0 * y + 6.0 * y * y)
        Hd = 30.0 * y * y * (1.0 - y) ** 2 / beta
        G = beta * y**4 * (2.5 - 3.0 * y + y * y)
        u0, v0 = P[D + 2 * (j - 1)], P[D + 2 * (j - 1) + 1]
        du, dv = P[D + 2 * j] - u0, P[D + 2 * j + 1] - v0
        return (P[pts + 2 * j] + u0 * x + du * G, P[pts + 2 * j + 1] + v0 * x + dv * G,
                u0 + du * H, v0 + dv * H, du * Hd, dv * Hd)

    @jit
    def circle(P, b, s):
        """Centre (u, v), radius r, start angle a0 [rad], sense σ = ±1 (+1 counter-
        clockwise in (u, v)): w = c + r (cos a, sin a), a = a0 + σ s/r."""
        r, sg = P[b + 2], P[b + 4]
        a = P[b + 3] + sg * s / r
        ca, sa = math.cos(a), math.sin(a)
        return (P[b] + r * ca, P[b + 1] + r * sa, -sg * sa, sg * ca, -ca / r, -sa / r)

    @jit
    def spiral_length(r0, bb, th):
        """S(θ) = ∫₀^θ √(r² + b²) dθ', r = r0 + bθ, written without cancellation."""
        if th <= 0.0:
            return 0.0
        r = r0 + bb * th
        q0, q = math.sqrt(r0 * r0 + bb * bb), math.sqrt(r * r + bb * bb)
        ab = abs(bb)
        return (0.5 * th * (r + r0) * (r * r + r0 * r0 + bb * bb) / (r * q + r0 * q0)
                + 0.5 * bb * (math.asinh(r / ab) - math.asinh(r0 / ab)))

    @jit
    def spiral(P, b, s):
        """Centre (u, v), r0 [m], b = dr/dθ [m/rad], a0 [rad], sense σ, the angle Θ [rad]
        swept: w = c + r(θ)(cos a, sin a), a = a0 + σθ, r = r0 + bθ, θ(s) by Newton on the
        arc length S(θ) = s (monotone: dS/dθ = √(r² + b²) > 0)."""
        r0, bb, sg, Th = P[b + 2], P[b + 3], P[b + 5], P[b + 6]
        # the first guess: s = r0 θ + bθ²/2 (S without its b² part)
        den = r0 + math.sqrt(max(r0 * r0 + 2.0 * bb * s, 0.0))
        th = min(max(2.0 * s / den if den > 0.0 else 0.0, 0.0), Th)
        for _ in range(NEWTON_STEPS):
            r = r0 + bb * th
            step = (spiral_length(r0, bb, th) - s) / math.sqrt(r * r + bb * bb)
            th = min(max(th - step, 0.0), Th)
            if abs(step) <= 1e-15 * (1.0 + Th):
                break
        r = r0 + bb * th
        q = 1.0 / math.sqrt(r * r + bb * bb)  # dθ/ds
        a = P[b + 4] + sg * th
        ca, sa = math.cos(a), math.sin(a)
        # dc/dθ = b e_r + σ r e_a, d²c/dθ² = 2σb e_a − r e_r (e_r = (cos a, sin a),
        # e_a = (−sin a, cos a)); c' = q dc/dθ, c'' = q² (d²c/dθ² − r b q² dc/dθ)
        t1u, t1v = bb * ca - sg * r * sa, bb * sa + sg * r * ca
        t2u, t2v = -2.0 * sg * bb * sa - r * ca, 2.0 * sg * bb * ca - r * sa
        k = r * bb * q * q
        return (P[b] + r * ca, P[b + 1] + r * sa, q * t1u, q * t1v,
                q * q * (t2u - k * t1u), q * q * (t2v - k * t1v))

    @jit
    def pattern(P, o, s):
        kind = P[o + K_PATTERN]
        b = o + K_PAT
        if kind == POLYLINE:
            return polyline(P, b, s)
        if kind == CIRCLE:
            return circle(P, b, s)
        return spiral(P, b, s)

    @jit
    def rotation(Q, c, s, k, a0, a1, a2):
        """Q (9,) row-major = c I + s [a]× + k a aᵀ (a rotation in axis-angle form: the
        sphere's exponential map, the cylinder's turn about its axis)."""
        Q[0] = c + k * a0 * a0
        Q[1] = -s * a2 + k * a0 * a1
        Q[2] = s * a1 + k * a0 * a2
        Q[3] = s * a2 + k * a1 * a0
        Q[4] = c + k * a1 * a1
        Q[5] = -s * a0 + k * a1 * a2
        Q[6] = -s * a1 + k * a2 * a0
        Q[7] = s * a0 + k * a2 * a1
        Q[8] = c + k * a2 * a2

    @jit
    def frame(P, o, Q, out):
        """out[9:18] = Q F0 (Q a rotation given row-major as 9 numbers)."""
        f = o + K_FRAME
        for i in range(3):
            for j in range(3):
                out[9 + 3 * i + j] = (Q[3 * i] * P[f + j] + Q[3 * i + 1] * P[f + 3 + j]
                                      + Q[3 * i + 2] * P[f + 6 + j])

    @jit
    def plane(P, o, u, v, ud, vd, udd, vdd, out):
        """p = o + u e₁ + v e₂ (o, e₁, e₂ at 16, 19, 22); F = F0, ω = α = 0."""
        c = o + K_CH
        for i in range(3):
            e1, e2 = P[c + 3 + i], P[c + 6 + i]
            out[i] = P[c + i] + u * e1 + v * e2
            out[3 + i] = ud * e1 + vd * e2
            out[6 + i] = udd * e1 + vdd * e2
            out[18 + i] = 0.0
            out[21 + i] = 0.0
        for i in range(9):
            out[9 + i] = P[o + K_FRAME + i]

    @jit
    def sphere(P, o, u, v, ud, vd, udd, vdd, Q, out):
        """The exponential map at the origin o = c + R r̂: θ = r̂ × (u e₁ + v e₂)/R (a
        rotation vector, A₁ = r̂ × e₁/R and A₂ = r̂ × e₂/R stored), p = c + R exp(θ) r̂,
        F = exp(θ) F0 (the frame transported along the great circle); ω = J_l(θ) θ̇ and
        its rate (J_l the left Jacobian of SO(3)); ṗ = ω × (p − c), p̈ = α × (p − c) +
        ω × (ω × (p − c)). Stored: c (16), R (19), r̂ (20), A₁ (23), A₂ (26)."""
        c = o + K_CH
        R = P[c + 3]
        th0 = u * P[c + 7] + v * P[c + 10]
        th1 = u * P[c + 8] + v * P[c + 11]
        th2 = u * P[c + 9] + v * P[c + 12]
        d0 = ud * P[c + 7] + vd * P[c + 10]
        d1 = ud * P[c + 8] + vd * P[c + 11]
        d2 = ud * P[c + 9] + vd * P[c + 12]
        g0 = udd * P[c + 7] + vdd * P[c + 10]
        g1 = udd * P[c + 8] + vdd * P[c + 11]
        g2 = udd * P[c + 9] + vdd * P[c + 12]
        x2 = th0 * th0 + th1 * th1 + th2 * th2
        x = math.sqrt(x2)
        if x > 1e-8:  # sin x/x and (1 − cos x)/x² = ½ (sin(x/2)/(x/2))²: no cancellation
            sx, sh = math.sin(x), math.sin(0.5 * x)
            a1 = sx / x
            a2 = 2.0 * sh * sh / x2
        else:
            sx, sh = x, 0.5 * x
            a1, a2 = 1.0 - x2 / 6.0, 0.5 - x2 / 24.0
        if x < SERIES_BELOW:  # b = (x − sin x)/x³, a'/x and b'/x by their series
            bc = 1.0 / 6.0 - x2 / 120.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0 * (
                1.0 - x2 / 110.0)))
            ap = -1.0 / 12.0 + x2 * (1.0 / 180.0 - x2 * (1.0 / 6720.0 - x2 * (
                1.0 / 453600.0 - x2 / 47900160.0)))
            bp = -1.0 / 60.0 + x2 * (1.0 / 1260.0 - x2 * (1.0 / 60480.0 - x2 * (
                1.0 / 4989600.0 - x2 / 622702080.0)))
        else:
            bc = (x - sx) / (x2 * x)
            ap = (x * sx - 4.0 * sh * sh) / (x2 * x2)
            bp = 2.0 * sh * sh / (x2 * x2) - 3.0 * (x - sx) / (x2 * x2 * x)
        cth = 1.0 - a2 * x2  # cos x
        rotation(Q, cth, a1, a2, th0, th1, th2)  # Q = cos x I + a1 [θ]× + a2 θθᵀ
        frame(P, o, Q, out)
        # ω = θ̇ + a2 θ×θ̇ + b θ×(θ×θ̇)
        c0, c1, c2 = th1 * d2 - th2 * d1, th2 * d0 - th0 * d2, th0 * d1 - th1 * d0  # θ×θ̇
        cc0, cc1, cc2 = th1 * c2 - th2 * c1, th2 * c0 - th0 * c2, th0 * c1 - th1 * c0
        w0 = d0 + a2 * c0 + bc * cc0
        w1 = d1 + a2 * c1 + bc * cc1
        w2 = d2 + a2 * c2 + bc * cc2
        # α = θ̈ + a2 θ×θ̈ + b θ×(θ×θ̈) + (θ·θ̇)(a'/x θ×θ̇ + b'/x θ×(θ×θ̇)) + b θ̇×(θ×θ̇)
        e0, e1, e2 = th1 * g2 - th2 * g1, th2 * g0 - th0 * g2, th0 * g1 - th1 * g0  # θ×θ̈
        ee0, ee1, ee2 = th1 * e2 - th2 * e1, th2 * e0 - th0 * e2, th0 * e1 - th1 * e0
        f0, f1, f2 = d1 * c2 - d2 * c1, d2 * c0 - d0 * c2, d0 * c1 - d1 * c0  # θ̇×(θ×θ̇)
        tt = th0 * d0 + th1 * d1 + th2 * d2
        al0 = g0 + a2 * e0 + bc * ee0 + tt * (ap * c0 + bp * cc0) + bc * f0
        al1 = g1 + a2 * e1 + bc * ee1 + tt * (ap * c1 + bp * cc1) + bc * f1
        al2 = g2 + a2 * e2 + bc * ee2 + tt * (ap * c2 + bp * cc2) + bc * f2
        # p − c = R Q r̂
        r0, r1, r2 = P[c + 4], P[c + 5], P[c + 6]
        x0 = R * (Q[0] * r0 + Q[1] * r1 + Q[2] * r2)
        x1 = R * (Q[3] * r0 + Q[4] * r1 + Q[5] * r2)
        xx2 = R * (Q[6] * r0 + Q[7] * r1 + Q[8] * r2)
        v0, v1, v2 = w1 * xx2 - w2 * x1, w2 * x0 - w0 * xx2, w0 * x1 - w1 * x0  # ω × x
        out[0], out[1], out[2] = P[c] + x0, P[c + 1] + x1, P[c + 2] + xx2
        out[3], out[4], out[5] = v0, v1, v2
        out[6] = al1 * xx2 - al2 * x1 + w1 * v2 - w2 * v1
        out[7] = al2 * x0 - al0 * xx2 + w2 * v0 - w0 * v2
        out[8] = al0 * x1 - al1 * x0 + w0 * v1 - w1 * v0
        out[18], out[19], out[20] = w0, w1, w2
        out[21], out[22], out[23] = al0, al1, al2

    @jit
    def cylinder(P, o, u, v, ud, vd, udd, vdd, Q, out):
        """The developed cylinder (an isometry): the arc s_c = k₁u + k₂v along the
        circumference and s_a = m₁u + m₂v along the axis a (k_i = e_i·t̂, m_i = e_i·a, t̂ =
        a × r̂₀ at the origin), β = s_c/R: p = c₀ + R(cos β r̂₀ + sin β t̂) + s_a a,
        F = Rot(a, β) F0, ω = β̇ a, α = β̈ a. Stored: c₀ (16, the axis point nearest the
        origin), R (19), r̂₀ (20), t̂ (23), a (26), k₁, k₂, m₁, m₂ (29-32)."""
        c = o + K_CH
        R = P[c + 3]
        k1, k2, m1, m2 = P[c + 13], P[c + 14], P[c + 15], P[c + 16]
        sc, scd, scdd = k1 * u + k2 * v, k1 * ud + k2 * vd, k1 * udd + k2 * vdd
        sa, sad, sadd = m1 * u + m2 * v, m1 * ud + m2 * vd, m1 * udd + m2 * vdd
        beta = sc / R
        cb, sb = math.cos(beta), math.sin(beta)
        for i in range(3):
            rr, tt, aa = P[c + 4 + i], P[c + 7 + i], P[c + 10 + i]
            radial = cb * rr + sb * tt
            tang = -sb * rr + cb * tt
            out[i] = P[c + i] + R * radial + sa * aa
            out[3 + i] = scd * tang + sad * aa
            out[6 + i] = scdd * tang - scd * scd / R * radial + sadd * aa
            out[18 + i] = scd / R * aa
            out[21 + i] = scdd / R * aa
        a0, a1, a2 = P[c + 10], P[c + 11], P[c + 12]
        # Rot(a, β) = cos β I + sin β [a]× + (1 − cos β) a aᵀ
        rotation(Q, cb, sb, 1.0 - cb, a0, a1, a2)
        frame(P, o, Q, out)

    @jit
    def evaluate(P, o, t, out):
        s, sd, sdd = timing(P, o, t)
        u, v, u1, v1, u2, v2 = pattern(P, o, s)
        ud, vd = u1 * sd, v1 * sd
        udd, vdd = u2 * sd * sd + u1 * sdd, v2 * sd * sd + v1 * sdd
        chart = P[o + K_CHART]
        Q = out[24:33]  # (scratch)
        if chart == PLANE:
            plane(P, o, u, v, ud, vd, udd, vdd, out)
        elif chart == SPHERE:
            sphere(P, o, u, v, ud, vd, udd, vdd, Q, out)
        else:
            cylinder(P, o, u, v, ud, vd, udd, vdd, Q, out)

    return evaluate, timing, pattern, spiral_length
