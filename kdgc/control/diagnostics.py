"""Per-step diagnostics of the controllers: every key, its meaning and units.

After each accepted step ``ctrl.diagnostics`` maps these names to values (a
float, or an array for vector quantities); :func:`kdgc.simulate` stacks them
into ``res.diagnostics`` with the time as first axis. Both backends write the
same record (:mod:`kdgc.control._layout`); the *lazy* keys need a decomposition that
the step does not (σ of J, the null basis N continued in time, the condition
of Ã) and are computed from the record when read (for ``ctrl.diagnostics``) or
once after a run from the stored records (for ``res.diagnostics``).

================  ======  =====================================================  =========
key               shape   meaning                                                units
================  ======  =====================================================  =========
e_P               (l,)    motion-controlled error E_Pᵀ(p_d − p)                  m; rad
tangent_err       ()      ‖E_P E_Pᵀ e‖ over the position rows                    m
f_F               (k,)    force along E_F the force loop read, E_Fᵀf (after the  N
                          filter; the estimate f̂_F with a NormalEstimate)
phi               (k,)    constraint values φ(p) (> 0: penetration; with an      m
                          UnknownSurface n̂ᵀ(p − p_c), p_c the tip at the last
                          step in contact)
null_err          ()      ‖P_null(g − q̇)‖ = ‖N(q̇_null,d − q̇_null)‖ (basis-free)  rad/s
damping           ()      damping λ of the damped least squares (0: exact law)   as J
damped            ()      1 while the damped inverse is active, else 0           —
saturated         ()      number of joints whose torque was clipped               —
tau_cmd_max       ()      max |τ| before saturation                              N m
p_d               (pdim,) position reference (pdim = 3 for "pose", else m)        m
f_F_d             (k,)    hybrid: desired force along E_F, E_Fᵀf_d              N
f_d               (m,)    hybrid: desired force in task coordinates             N; N m
in_contact        ()      hybrid: 1 when every force direction is in contact     —
rdot_F            (k,)    hybrid: velocity along E_F, E_Fᵀṗ                      m/s
e_F               (k,)    impedance: error along E_F, E_Fᵀ(p_v − p)              m
stuck             ()      hybrid: 1 while the force observer's stuck-arm         —
                          detector is on (the arm does not move as commanded:
                          ‖f_obs − f‖ > STUCK_FORCE for STUCK_TIME, see
                          kdgc.control.policies; the force estimates then read
                          the sensor), else 0 (always 0 without an observer)
f_unexplained     ()      hybrid: ‖f_obs − f‖, the force the observer sees that  N; N m
                          the sensor does not (0 where the observer did not run)
ringing           ()      hybrid: 1 while the force loop's ringing monitor sees  —
                          a growing oscillation of E_Fᵀ(f_d − f) (for RING_TIME)
                          or a bouncing contact (its increments beyond
                          RING_BOUNCE times the demanded force, for
                          RING_BOUNCE_TIME; docs/stability.md), else 0
force_growth      ()      hybrid: the growth rate σ of that oscillation the      1/s
                          monitor measures (> 0 growing, < 0 decaying)
tau_friction      (n,)    the joint friction torque the law compensated, τ̂_f    N m
                          (JointFriction: the model F_c tanh(v/v_s) or the
                          friction observer's estimate; 0 without)
phase             ()      a surface task's phase (kdgc.SurfaceTask, only with    —
                          one): 0 approach, 1 press, 2 pattern, 3 retract, 4
                          done (kdgc.control.tasks.PHASES), from the state at
                          the step's start (the first contact's step is still 0)
normal_hat        (3,)    an UnknownSurface's normal estimate n̂ this step used   —
                          (E_F = n̂; world axes, unit, into the material; the
                          guess before the first contact)
normal_rate       (3,)    its rate ṅ̂ = Ė_F, from the estimator's own dynamics    1/s
                          (docs/unknown_surface.md)
normal_confidence ()      its measurement's weight in [0, 1]: 0 before contact,  —
                          at rest and during the impact, 1 sliding well above
                          the estimator's slip_speed
curvature         ()      an UnknownSurface's learnt normal curvature along the  1/m
                          slide, −ṗᵀCṗ/‖ṗ‖² (> 0 convex: 1/R on a ball of radius
                          R pressed from outside; 0 below its slip_speed and
                          out of contact)
sigma_min         ()      lazy: smallest singular value of J                     as J
cond_J            ()      lazy: σ_max/σ_min of J                                 —
cond_A            ()      lazy: 2-norm condition of Ã = [M J⁺E_P | JᵀE_F | M N]  —
qdot_null         (r,)    lazy: q̇_null = Nᵀq̇ in a basis continued in time        rad/s
qdot_null_d       (r,)    lazy: q̇_null,d = Nᵀg in the same basis                 rad/s
m_F               (k,)    lazy: the effective mass along each column of E_F,     kg
                          (e_jᵀ J M⁻¹ Jᵀ e_j)⁻¹, which scheduled force gains
                          follow (HybridGains.m_F0 > 0)
================  ======  =====================================================  =========

Frames: task coordinates are world axes at the tip (LOCAL_WORLD_ALIGNED, see
docs/conventions.md §1); forces are what the robot applies. For r > 1 the
continued basis of ``qdot_null`` has holonomy; ``null_err`` is basis-free. Read
from ``ctrl.diagnostics`` step by step, ``qdot_null`` is continued from the
basis of the previous read.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from kdgc.control._layout import RECORD
from kdgc.control.laws.common import effective_masses
from kdgc.decomposition import NullBasisContinuation

#: the record's keys of size 1 (read as floats)
_SCALARS = frozenset(key for key, size, _ in RECORD if size == "1")
#: the keys computed from the record when read
LAZY = ("sigma_min", "cond_J", "cond_A", "qdot_null", "qdot_null_d", "m_F")


def _blocks(spec, rows: np.ndarray, at: dict):
    """J (T, m, n), M (T, n, n), E_P (T, m, l), E_F (T, m, k), g, v (T, n), λ (T,)."""
    T, n, m, k = rows.shape[0], spec.n, spec.m, spec.k

    def get(key, shape):
        o, s = at[key]
        return rows[:, o:o + s].reshape((T,) + shape)

    return (get("_J", (m, n)), get("_M", (n, n)), get("_E_P", (m, m - k)), get("_E_F", (m, k)),
            get("_g", (n,)), get("_v", (n,)), get("damping", ())[:, ...])


def _condition(S: np.ndarray) -> np.ndarray:
    """σ_max/σ_min of each row of singular values (T, r) (inf where σ_min = 0)."""
    with np.errstate(divide="ignore"):
        return np.where(S[:, -1] > 0, S[:, 0] / S[:, -1], np.inf)


def lazy_values(spec, rows: np.ndarray, at: dict, continuation: NullBasisContinuation):
    """The lazy keys for records ``rows`` (T, R) in time order: name -> (T, ...) array.

    ``continuation`` carries the null basis across calls (it is advanced here).
    """
    J, M, E_P, E_F, g, v, lam = _blocks(spec, rows, at)
    m = spec.m
    U, S, Vt = np.linalg.svd(J, full_matrices=True)
    lam2 = lam.reshape(-1, 1) ** 2
    # J⁺ as the controller used it (damped where λ > 0): V diag(σ/(σ² + λ²)) Uᵀ
    Jp = np.einsum("tki,tk,tjk->tij", Vt[:, :m], S / (S**2 + lam2), U)
    N = np.empty((J.shape[0], spec.n, spec.n - m))
    for i in range(J.shape[0]):
        N[i] = continuation.align(Vt[i, m:].T)
        continuation.commit(N[i])
    A = np.concatenate([M @ (Jp @ E_P), np.swapaxes(J, 1, 2) @ E_F, M @ N], axis=2)
    sA = np.linalg.svd(A, compute_uv=False)
    return {"sigma_min": S[:, -1], "cond_J": _condition(S), "cond_A": _condition(sA),
            "qdot_null": np.einsum("tir,ti->tr", N, v),
            "qdot_null_d": np.einsum("tir,ti->tr", N, g), "m_F": effective_masses(M, J, E_F)}


class Diagnostics(Mapping):
    """The diagnostics of one step (see the module docstring for every key).

    A read-only mapping over a copy of the step's record; the lazy keys are
    computed on first read.
    """

    def __init__(self, spec, record: np.ndarray, at: dict, continuation):
        self._spec, self._rec, self._at, self._cont = spec, record, at, continuation
        self._lazy: dict | None = None

    def _keys(self):
        return [k for k in self._at if not k.startswith("_")] + list(LAZY)

    def __iter__(self):
        return iter(self._keys())

    def __len__(self):
        return len(self._keys())

    def __contains__(self, key):
        return key in LAZY or (key in self._at and not key.startswith("_"))

    def __getitem__(self, key):
        if key in LAZY:
            if self._lazy is None:
                self._lazy = lazy_values(self._spec, self._rec[None], self._at, self._cont)
            val = self._lazy[key][0]
            return float(val) if np.ndim(val) == 0 else val.copy()
        if key.startswith("_") or key not in self._at:
            raise KeyError(f"{key!r} is not a diagnostic of this controller; known: "
                           f"{', '.join(self._keys())}")
        o, s = self._at[key]
        val = self._rec[o:o + s]
        return float(val[0]) if _scalar(key) else val.copy()

    def __repr__(self):
        return f"Diagnostics({', '.join(self._keys())})"


def _scalar(key: str) -> bool:
    return key in _SCALARS


def from_records(spec, rows: np.ndarray, at: dict) -> dict:
    """``res.diagnostics`` of a run: name -> (T, ...) array from the stored records."""
    out = {}
    for key, (o, s) in at.items():
        if key.startswith("_"):
            continue
        out[key] = rows[:, o] if _scalar(key) else rows[:, o:o + s].copy()
    out.update(lazy_values(spec, rows, at, NullBasisContinuation()))
    return out
