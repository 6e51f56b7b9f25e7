"""Named slots of a packed control step, read by both implementations.

A controller describes its step once (:class:`kdgc.control.step.StepSpec`) and packs it
into two arrays (:func:`kdgc.control.step.pack`):

* ``I`` (int64): settings and offsets, read through the ``I_*`` names below;
* ``B`` (float64), one buffer ``[parameters | inputs | state | output | record | workspace]``:
  parameters at the ``F_*`` names (then constant arrays), *inputs* written by
  Python before a compiled call for the parts evaluated in Python (a user's
  reference, an ``ImplicitSurface``, a user null objective), the controller's
  *state* (integrators, filtered force, tangential force estimate and observer, held
  orientation), the step's *output* (τ, singular values, saturation, contact mask),
  the diagnostics *record* and a *workspace* for the compiled step's temporaries (no
  allocation per step).

The numpy reference (:mod:`kdgc.control.numpy_step`) and the compiled step
(:mod:`kdgc.control._compiled`) read the same slots, so a setting is added in one
place. Private: only kdgc's own modules use these names.

The compiled step is cached on disk by numba, which freezes these integers into
the machine code; :data:`LAYOUT_STAMP` is packed into ``I[I_STAMP]`` and checked
by the compiled step, which is recompiled when a cached copy was built from
another layout (see :func:`kdgc.control.backend.compiled_step`).
"""

from __future__ import annotations

import zlib
from pathlib import Path

# --- integer settings I[...] ------------------------------------------------------------
(I_STAMP, I_LAW, I_NQ, I_N, I_M, I_D, I_K, I_L, I_POSE, I_PDIM,
 I_ROW0, _R1, _R2, _R3, _R4, _R5,  # the m task rows of the 6-D Jacobian (padded to 6)
 I_SURF, I_EDOT, I_POS, I_HOLD, I_FRC, I_NULL,
 I_SING, I_CL, I_FILT, I_TAN, I_NRM, I_SAT, I_DIAG, I_DAMP,
 I_NPSEG, I_NFSEG, I_PSEG, I_FSEG, I_CONS,   # counts and offsets (in I) of encoded parts
 I_OEP, I_OEF, I_OLIM, I_OQREF, I_ORFIX, I_ODAMP,  # offsets (in B) of constant arrays
 I_X0, I_S0, I_O0, I_R0, I_NB,               # offsets (in B) of the buffer's parts, size
 I_XPOS, I_XFRC, I_XSURF, I_XNULL,           # offsets (in B) of the Python inputs
 I_SZP, I_SZF, I_SZN, I_SFF, I_STF, I_SRH,   # offsets (in B) of the state
 I_SOB,                                      # (the force observer's state)
 I_SRG,                                      # (the force loop's ringing monitor)
 I_OTAU, I_OINFO, I_OMASK,                   # offsets (in B) of the output
 I_REC,                                      # offset (in I) of the record's offsets
 I_W0, I_NW,                                 # offset (in B) and size of the workspace
 I_PM, I_PH, I_PR, I_PP,                     # addresses of M, h, R_tip, p_tip in pin.Data
 I_OEFF,                                     # offset (in B) of the effort limits
 I_OGAIN, I_NGAIN,                           # offset (in B) and count of the law's gains
 I_FORCE, I_KERNEL, I_JMAP,                  # the law's flags (kdgc.control.laws)
 I_FRIC, I_OFRIC,                            # joint friction compensated, offset (in B)
 I_MF,                                       # the law's gains follow the live m_F
 I_FOBS,                                     # the joint friction observed (not modelled)
 I_TASK, I_STK,                              # offsets (in B) of a surface task's block and state
 I_NEST, I_SNE,                              # offsets (in B) of an unknown surface's estimator
 NI_FIXED) = range(83)

# how the law's task command is mapped to the joints (a law's JOINT_MAP)
JMAP_PROJECTOR, JMAP_CONSISTENT = 0, 1
JOINT_MAPS = {"projector": JMAP_PROJECTOR, "dynamically consistent": JMAP_CONSISTENT}
# how each part of the step is given to the compiled step
SURF_NONE, SURF_FLAT, SURF_NATIVE, SURF_PYTHON = 0, 1, 2, 3
#: an UnknownSurface: the split from the online normal estimate (kdgc.control._normal_kernel)
SURF_ESTIMATED = 4
REF_NATIVE, REF_PYTHON = 0, 1                          # position / force references
#: the position (and orientation, and force) of a surface task (kdgc.control._task_kernel)
REF_TASK = 2
#: orientation of a "pose" reference: none, a fixed rotation, the tip's at the first step, or
#: the surface frame of a native SurfacePath times a fixed tool rotation (SurfacePose)
HOLD_NONE, HOLD_FIXED, HOLD_FIRST, HOLD_PATH = 0, 1, 2, 3
FRC_NONE, FRC_TASK, FRC_NORMAL = 0, 1, 2               # force reference (m,) or (k,)
NULL_ZERO, NULL_MANIP, NULL_POSTURE, NULL_PYTHON = 0, 1, 2, 3
TAN_RAW, TAN_LOWPASS, TAN_OBSERVER = 0, 1, 2           # the hybrid law's tangential estimate
#: native reference segments; SEG_SURFACE: a SurfacePath (kdgc.control._pattern_kernel's block)
SEG_CONSTANT, SEG_QUINTIC, SEG_LSPB, SEG_ARC, SEG_SURFACE = 0, 1, 2, 3, 4

# --- scalar parameters B[F_*] (the law's gains are a block of their own, at I[I_OGAIN], in
# the order of the gains' fields: kdgc.control.laws.base.packed) -------------------------------
(F_DT, F_KAPPA, F_POSTURE_GAIN, F_SING_THRESHOLD, F_SING_BLEND, F_SING_MAX_FACTOR,
 F_CL_THRESHOLD, F_CL_SPEED, F_CL_GAIN, F_FILTER_ALPHA, F_TAN_ALPHA, F_NRM_ALPHA,
 F_TAN_MU, F_TAN_RADIUS, F_NRM_BAND, F_STUCK_FORCE, F_STUCK_STEPS, F_FRIC_SPEED,
 F_RING_FAST, F_RING_SLOW, F_RING_RATIO, F_RING_FLOOR, F_RING_STEPS,  # (policies.RING_*)
 F_FRIC_ALPHA,                                                       # (JointFriction.cutoff)
 F_RING_BOUNCE, F_RING_FORCE_MIN, F_RING_BOUNCE_STEPS,               # (policies.RING_*)
 F_CL_RAMP,                                                          # (ContactLoss.ramp)
 NF_SCALAR) = range(29)

# --- output B[I_OINFO + O_*] ---------------------------------------------------------------
#: O_DETAIL: after a BAD_TAU step, the non-finite entries of τ as a bit mask (Σ 2^i);
#: O_STUCK_NEW: 1 on the step the stuck-arm detector fired for the first time (else 0);
#: O_RING_NEW: on the step the ringing monitor fired for the first time, RING_GROWTH or
#: RING_BOUNCED (which of its tests fired; else 0);
#: O_SPEED: the tip's translational speed ‖ṗ[:d]‖ [m/s] (world) at the step's state (the
#: control loop's bound on it, kdgc.hardware.Safety.max_speed, reads it);
#: O_DEPTH: the tip's deepest penetration max_j φ_j [m] into the surface the step is told
#: of (positive inside), −inf without a force direction (the control loop's bound on it,
#: kdgc.hardware.Safety.max_penetration, reads it)
(O_SMIN, O_SMAX, O_LAMBDA, O_NSAT, O_TMAX, O_HYBRID_DONE, O_RECORDED, O_DETAIL,
 O_STUCK_NEW, O_RING_NEW, O_SPEED, O_DEPTH, NO_INFO) = range(13)

#: the ringing monitor's tests (O_RING_NEW): a growing oscillation, a bouncing contact
RING_GROWTH, RING_BOUNCED = 1, 2

# --- status codes of a step ------------------------------------------------------------------
OK, SINGULAR, BAD_Q, BAD_V, BAD_F, BAD_T, BAD_REF, BAD_TAU, BAD_SURFACE, BAD_SHAPE, STALE = \
    range(11)
#: t before the previous accepted call's (rejected); OK_STUCK: accepted, and a detector fired
#: for the first time since construction or reset(): the stuck-arm detector (O_STUCK_NEW)
#: or the force loop's ringing monitor (O_RING_NEW); the controller warns
BAD_T_ORDER, OK_STUCK = 11, 12

# --- the diagnostics record: key, size (a function of the dimensions), laws ----------------
#: eager keys, written by both implementations at every step (see kdgc.control.diagnostics for
#: their meaning and units); keys starting with "_" are raw blocks for the lazy keys; the
#: laws column: "both" (every law), "force" (the laws that command a force, a law's FORCE),
#: "task" (a controller running a surface task) or one law's name
RECORD = (
    ("e_P", "l", "both"), ("tangent_err", "1", "both"), ("f_F", "k", "both"),
    ("phi", "k", "both"), ("null_err", "1", "both"), ("damping", "1", "both"),
    ("damped", "1", "both"), ("saturated", "1", "both"), ("tau_cmd_max", "1", "both"),
    ("p_d", "pdim", "both"),
    ("f_F_d", "k", "force"), ("f_d", "m", "force"), ("in_contact", "1", "force"),
    ("rdot_F", "k", "force"), ("e_F", "k", "impedance"),
    ("stuck", "1", "force"), ("f_unexplained", "1", "force"),
    ("ringing", "1", "force"), ("force_growth", "1", "force"),
    ("_J", "m*n", "both"), ("_M", "n*n", "both"), ("_E_P", "m*l", "both"),
    ("_E_F", "m*k", "both"), ("_g", "n", "both"), ("_v", "n", "both"),
    ("tau_friction", "n", "both"),
    ("phase", "1", "task"),
    ("normal_hat", "3", "estimated"), ("normal_rate", "3", "estimated"),
    ("normal_confidence", "1", "estimated"), ("curvature", "1", "estimated"),
)
#: slots of each record key's offset (in B) at I[I[I_REC] + R_*]; -1 where the law has none
(R_E_P, R_TANGENT_ERR, R_F_F, R_PHI, R_NULL_ERR, R_DAMPING, R_DAMPED, R_SATURATED,
 R_TAU_CMD_MAX, R_P_D, R_F_F_D, R_F_D, R_IN_CONTACT, R_RDOT_F, R_E_F, R_STUCK,
 R_F_UNEXPLAINED, R_RINGING, R_FORCE_GROWTH, R_J, R_M, R_EPM, R_EFM, R_G, R_V,
 R_TAU_FRICTION, R_PHASE, R_NORMAL_HAT, R_NORMAL_RATE, R_NORMAL_CONF, R_CURVATURE, NR) = range(32)

assert NR == len(RECORD)


def record_sizes(n: int, m: int, k: int, pdim: int) -> dict:
    """Size of each record entry for n joints, m task coordinates, k constraints."""
    env = {"n": n, "m": m, "k": k, "l": m - k, "pdim": pdim}
    return {key: eval(size, {}, env) for key, size, _ in RECORD}  # noqa: S307 (own table)


#: floats of the workspace a surface path's evaluation takes (kdgc.control._pattern_kernel's
#: NOUT, rounded up)
NPATH = 40


#: floats of the workspace a surface task takes: its pending state and its output
#: (kdgc.control._task_kernel's NSTATE and NOUT, rounded up)
NTASK = 100

#: floats of the workspace an unknown surface's estimate takes: its pending state and its
#: output (kdgc.control._normal_kernel's NSTATE and NOUT, rounded up)
NNEST = 32


def workspace_size(n: int, m: int) -> int:
    """Floats of the compiled step's workspace for n joints and m task coordinates."""
    return 12 * (n + 6) ** 2 + 16 * m * m + 48 * (n + m) + n + 64 + NPATH + NTASK + NNEST


def observer_size(n: int, m: int) -> int:
    """Floats of the observers' state (:data:`SOB_*` offsets within it)."""
    return 3 * m + NSOB + 4 * n + n * n


#: the observers' state at B[I[I_SOB] + ...] (the force observer's and the joint friction
#: observer's: both read the previous call): the previous force observer output's "set"
#: flag, the previous call's "set" flag and t (written by the observing steps), the last
#: accepted call's t and its "set" flag (every controller: t must not go backwards), the
#: stuck-arm detector's count of observer steps in a row above its threshold, its flag and
#: whether it has warned, the time the force loop last engaged (ContactLoss.ramp); then
#: the fusion state s (m, world axes: its E_P part for the tangential estimate, its E_F
#: part for the normal one), the previous observer output
#: f_obs (m), then v (n), τ (n, after saturation), h (n, with the compensated friction) and
#: M (n×n, row-major) of that call, the joint friction estimate τ̂_f (n) it compensated,
#: and the start of ContactLoss.ramp's blend along each force direction (k of m floats)
(SOB_FLAG_OBS, SOB_FLAG_PREV, SOB_T, SOB_CLOCK_T, SOB_CLOCK_SET, SOB_STUCK_N, SOB_STUCK,
 SOB_WARNED, SOB_ENGAGED, NSOB) = range(10)


def observer_offsets(n: int, m: int) -> dict:
    """Offsets of the observer's state parts (relative to I[I_SOB])."""
    o = NSOB
    out = {"flag_obs": SOB_FLAG_OBS, "flag_prev": SOB_FLAG_PREV, "t": SOB_T}
    for name, size in (("s", m), ("f_obs", m), ("v", n), ("tau", n), ("h", n), ("M", n * n),
                       ("fric", n), ("f0", m)):
        out[name] = o
        o += size
    return out


#: sources compiled into the step from other modules than kdgc/control/_compiled.py (numba
#: checks only that file's date before loading its cached step): the laws' kernels and the
#: native surfaces, the surface paths, the surface tasks and the ringing monitor's growth rate
#: (policies.growth_rate)
_KERNEL_SOURCES = (*sorted((Path(__file__).parent / "laws").glob("*.py")),
                   Path(__file__).parent.parent / "_surface_kernel.py",
                   Path(__file__).parent / "_pattern_kernel.py",
                   Path(__file__).parent / "_task_kernel.py",
                   Path(__file__).parent / "_normal_kernel.py",
                   Path(__file__).parent / "policies.py")


def _stamp() -> int:
    names = [name for name in globals() if name.isupper() and isinstance(globals()[name], int)]
    text = ";".join(f"{n}={globals()[n]}" for n in sorted(names)) + repr(RECORD)
    crc = zlib.crc32(text.encode())
    for path in _KERNEL_SOURCES:
        crc = zlib.crc32(path.read_bytes(), crc)
    return crc & 0x7FFFFFFF


#: fingerprint of this layout (numbers above) and of the kernels' sources, checked by the
#: compiled step (a cached step built from other numbers or sources is recompiled)
LAYOUT_STAMP = _stamp()


#: the ringing monitor's state at B[I[I_SRG] + ...]: the number of errors seen in contact
#: (0: none, restarted out of contact), its counts of periods in a row of a growing
#: oscillation and of a bouncing contact, whether it has warned, then per force direction
#: the previous error ε (k), the short and the long average power of its increment (k, k)
#: and the short average of the demanded force's square (k)
SRG_SET, SRG_COUNT, SRG_BOUNCE, SRG_WARNED, NSRG = range(5)


def ring_size(k: int) -> int:
    """Floats of the ringing monitor's state for k force directions."""
    return NSRG + 4 * k
