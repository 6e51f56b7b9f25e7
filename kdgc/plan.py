"""Packing a controller into a "plan" for the compiled step (``_plan_kernel.plan_step``).

When a controller runs on the numba backend without per-step diagnostics, and
everything it uses has a compiled counterpart — a flat surface (or none), the
shipped references (:class:`Quintic`, :class:`LSPB`, :class:`Constant`,
:class:`Arc`, :class:`Stack`, :class:`HoldOrientation`), the null objectives
:class:`Manipulability`, :class:`JointPosture` (vector-space joints) or none —
its whole step after the Pinocchio pass is one compiled call. Otherwise the
controller keeps the per-law kernels with Python glue (same τ).

Layout of the packed arrays (integers ``I``, floats ``F``, state ``S``) is
defined here and read by ``plan_step``; see the comments below.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .null_space import JointPosture, Manipulability, ZeroNullVelocity
from .references import LSPB, Arc, Constant, HoldOrientation, Quintic, Stack

SEG0 = 31  # first segment triple in I


def encode_reference(ref):
    """Segments [(type, dim, params)] of a reference, or None if not encodable."""
    if isinstance(ref, Constant):
        return [(0, ref.value.size, ref.value.ravel())]
    if isinstance(ref, Quintic):
        return [(1, ref.start.size, np.r_[ref.start, ref.goal, ref.duration, ref.t0])]
    if isinstance(ref, LSPB):
        return [(2, ref.start.size, np.r_[ref.start, ref.goal, ref.duration, ref.blend,
                                          ref.t0])]
    if isinstance(ref, Arc):
        return [(3, ref.center.size, np.r_[ref.center, ref.radius, ref.start_angle,
                                           ref.goal_angle, ref.duration, ref.t0, ref.u,
                                           ref.w])]
    if isinstance(ref, Stack):
        segs = []
        for part in ref.parts:
            sub = encode_reference(part)
            if sub is None:
                return None
            segs += sub
        return segs
    return None


@dataclass
class Plan:
    """Packed controller for ``plan_step``: integer layout I and one float buffer
    B = [F (parameters) | S (state) | out (τ and step info)]."""

    I: np.ndarray
    B: np.ndarray
    F: np.ndarray
    S: np.ndarray
    out: np.ndarray

    def reset(self) -> None:
        """Zero the state (integrators, filter, held orientation, contact flags)."""
        self.S[:] = 0.0
        self.out[:] = 0.0

    # readers of the state layout (written by plan_step; see the comments in build_plan)
    def integrators(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Views of z_P (m,), z_F (m,), z_n (n,) in S."""
        n, m = self.I[1], self.I[2]
        return self.S[:m], self.S[m:2 * m], self.S[2 * m:2 * m + n]

    def filtered_force(self) -> np.ndarray | None:
        """The filtered force (m,) of the last committed step, or None (no filter yet)."""
        n, m = self.I[1], self.I[2]
        o = 2 * m + n
        return self.S[o:o + m].copy() if self.I[10] and self.S[o + m] > 0.5 else None

    def held_rotation(self) -> np.ndarray | None:
        """The held tip orientation (3, 3) of a position-only pose reference, or None."""
        n, m = self.I[1], self.I[2]
        o = 3 * m + n + 1
        held = self.I[6] and not self.I[15] and self.S[o + 9] > 0.5
        return self.S[o:o + 9].reshape(3, 3).copy() if held else None

    def contact_mask(self) -> np.ndarray | None:
        """The hybrid law's in-contact mask (k,) of the last committed step, or None."""
        n, k = self.I[1], self.I[4]
        return self.out[n + 6:n + 6 + k] > 0.5 if self.out[n + 5] > 0.5 else None


def build_plan(ctrl) -> Plan | None:
    """The plan of a controller, or None when some part has no compiled counterpart."""
    from .controllers import HybridController

    robot = ctrl.robot
    surf = ctrl.surface
    if surf is not None and not surf.flat:
        return None
    n, m, d = robot.nv, robot.task_dim, robot.position_dim
    pose = robot.task == "pose"
    null = ctrl.null
    # exact types: the plan restates these objectives, a subclass may change them
    if type(null) is Manipulability:
        null_mode = 1
    elif type(null) is ZeroNullVelocity:
        null_mode = 0
    elif type(null) is JointPosture and robot.nq == robot.nv:
        null_mode = 2
    else:
        return None
    ref = ctrl.position
    hold = 0
    R_fix = np.eye(3)
    if pose and isinstance(ref, HoldOrientation):
        hold, R_fix, ref = 1, ref.rotation, ref.position
    pos_segs = encode_reference(ref)
    pdim = 3 if pose else m
    if pos_segs is None or sum(s[1] for s in pos_segs) != pdim:
        return None
    from .model import task_split_at

    ts = task_split_at(surf, m, np.zeros(d), None)
    k, lcount = ts.k, ts.l
    hybrid = isinstance(ctrl, HybridController)
    frc_segs, fmode = [], 0
    if hybrid and ctrl.force is not None:
        frc_segs = encode_reference(ctrl.force)
        if frc_segs is None:
            return None
        fdim = sum(s[1] for s in frc_segs)
        if fdim == m:
            fmode = 1
        elif fdim == k:
            fmode = 2
        else:
            return None
    if hybrid:
        G, cl = ctrl.gains, ctrl.contact_loss
        law_par = [G.K_P, G.D_P, G.I_P, G.K_F, G.I_F, G.K_n, G.I_n, G.D_v,
                   0.0 if cl is None else cl.approach_speed, 0.0 if cl is None else cl.gain]
        cl_thr = 0.0 if cl is None else cl.threshold
    else:
        P = ctrl.params
        law_par = [P.K_P, P.D_P, P.M_P, P.K_F, P.D_F, P.M_F, P.K_n, P.D_n, 0.0, 0.0]
        cl, cl_thr = None, 0.0
    pol = ctrl.singularity
    F = [ctrl.dt, *law_par, getattr(null, "kappa", 0.0), pol.threshold, pol.damping.blend,
         pol.damping.max_factor, cl_thr,
         ctrl.force_filter.alpha if ctrl.force_filter is not None else 0.0,
         getattr(null, "gain", 0.0)]
    assert len(F) == 18

    def put(arr):
        off = len(F)
        F.extend(np.asarray(arr, dtype=float).ravel().tolist())
        return off

    oEP, oEF = put(ts.E_P), put(ts.E_F)
    olim = put(ctrl.torque_limit if ctrl.torque_limit is not None else np.zeros(n))
    oqref = put(null.q_ref if null_mode == 2 else np.zeros(n))
    oRfix = put(R_fix)
    oeP, oeF = put(ts.E_P @ ts.E_P.T), put(ts.E_F @ ts.E_F.T)  # constant projectors
    segs = []
    for typ, dim, par in pos_segs + frc_segs:
        segs += [typ, dim, put(par)]
    rows = list(robot.rows) + [0] * (6 - m)
    # out: τ (n), saturated count, σ_min, σ_max, λ, max |τ|, a committed-hybrid-step flag,
    # the contact mask (k)
    nS, nO = 3 * m + n + 11, n + 6 + k
    Ivec = [0 if hybrid else 1, n, m, d, k, lcount, int(pose), null_mode,
            1 if pol.mode == "damped" else 0, int(cl is not None),
            int(ctrl.force_filter is not None), int(ctrl.torque_limit is not None), fmode,
            len(pos_segs), len(frc_segs), hold, *rows, oEP, oEF, olim, oqref, oRfix, oeP, oeF,
            len(F), nS, *segs]
    assert len(Ivec) == SEG0 + len(segs)
    nF = len(F)
    B = np.concatenate([np.array(F, dtype=float), np.zeros(nS + nO)])
    return Plan(I=np.array(Ivec, dtype=np.int64), B=B, F=B[:nF], S=B[nF:nF + nS],
                out=B[nF + nS:])
