"""The shipped surfaces' constraints for compiled code: one encoding, one function.

Both compiled users of a surface — the control step (:mod:`kdgc.control._compiled`, the
controller's surface) and the simulator's contact (:mod:`kdgc.simulation.engines.kdgc_engine`, the
environment's) — encode each constraint of a :class:`Plane`, :class:`Sphere`
or :class:`Cylinder` (an :class:`Intersection` flattened by
:func:`kdgc.surfaces.primitives`) as one block of ``BLOCK`` floats and evaluate
it with :func:`constraint`, the same mathematics as the surfaces' ``_phi``,
``_jacobian`` and ``_hessian``:

====  ==================================================================
0     kind: PLANE, SPHERE or CYLINDER
1     sign: +1 material inside (sphere, cylinder), −1 outside
2     plane offset (φ = nᵀp − offset) or radius R [m]
3-5   plane normal n, sphere centre c or a point c on the cylinder axis [m]
6-14  cylinder: P = I − aaᵀ (row-major), the projector off the axis a
====  ==================================================================

Private. The encoding is plain numpy; :func:`compiled` compiles the function
(numba) on first use.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

BLOCK = 15
PLANE, SPHERE, CYLINDER = 0.0, 1.0, 2.0
#: below this distance from the centre (sphere) or axis (cylinder) ∇φ does not exist
RHO_MIN = 1e-12


def encode(surfaces, d: int) -> np.ndarray:
    """The blocks (len(surfaces) · BLOCK,) of shipped surfaces in d = 2 or 3 dimensions."""
    from kdgc.surfaces import Plane, Sphere

    out = np.zeros(BLOCK * len(surfaces))
    for a, s in enumerate(surfaces):
        b = out[BLOCK * a:BLOCK * (a + 1)]
        if type(s) is Plane:
            b[0], b[2], b[3:3 + d] = PLANE, s.offset, s.normal
        elif type(s) is Sphere:
            b[0], b[1], b[2], b[3:3 + d] = SPHERE, s.sign, s.radius, s.center
        else:
            b[0], b[1], b[2], b[3:6] = CYLINDER, s.sign, s.radius, s.point
            b[6:15] = s.P.ravel()
    return out


def constraint(B, b, p, pdot, d):
    """(φ, ∇φ, ∇²φ ṗ, ok) of the block B[b:b + BLOCK] at p (d,) [m], ṗ (d,) [m/s]: φ
    [m], then ∇φ and ∇²φṗ [1/s] as three components each (0 beyond d), and whether
    ∇φ exists (False at a sphere's centre or on a cylinder's axis)."""
    kind, sign, r = B[b], B[b + 1], B[b + 2]
    if kind == PLANE:  # φ = nᵀp − offset, ∇φ = n, ∇²φ = 0
        s = 0.0
        for i in range(d):
            s += B[b + 3 + i] * p[i]
        n2 = B[b + 5] if d == 3 else 0.0
        return s - r, B[b + 3], B[b + 4], n2, 0.0, 0.0, 0.0, True
    x0 = p[0] - B[b + 3]
    x1 = p[1] - B[b + 4]
    x2 = p[2] - B[b + 5] if d == 3 else 0.0
    v0, v1 = pdot[0], pdot[1]
    v2 = pdot[2] if d == 3 else 0.0
    if kind == CYLINDER:  # the offset from the axis, P (p − c), and its rate P ṗ
        P = b + 6
        y0 = B[P] * x0 + B[P + 1] * x1 + B[P + 2] * x2
        y1 = B[P + 3] * x0 + B[P + 4] * x1 + B[P + 5] * x2
        x2 = B[P + 6] * x0 + B[P + 7] * x1 + B[P + 8] * x2
        x0, x1 = y0, y1
        w0 = B[P] * v0 + B[P + 1] * v1 + B[P + 2] * v2
        w1 = B[P + 3] * v0 + B[P + 4] * v1 + B[P + 5] * v2
        v2 = B[P + 6] * v0 + B[P + 7] * v1 + B[P + 8] * v2
        v0, v1 = w0, w1
    rho = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2) if d == 3 else np.sqrt(x0 * x0 + x1 * x1)
    phi = sign * (r - rho)  # R − ‖x‖ (material inside) or ‖x‖ − R
    if rho < RHO_MIN:
        return phi, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False
    u0, u1, u2 = x0 / rho, x1 / rho, x2 / rho
    uv = u0 * v0 + u1 * v1 + u2 * v2
    c = -sign / rho  # ∇²φ ṗ = −s (P − uuᵀ) ṗ / ρ (P = I for the sphere)
    return (phi, -sign * u0, -sign * u1, -sign * u2, c * (v0 - u0 * uv), c * (v1 - u1 * uv),
            c * (v2 - u2 * uv), True)


@lru_cache(maxsize=1)
def compiled():
    """:func:`constraint` compiled by numba (inlined into its callers, cached on disk)."""
    from numba import njit

    return njit(cache=True, inline="always")(constraint)
