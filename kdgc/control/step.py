"""The one description of a controller's step, and its packing.

A controller builds a :class:`StepSpec` at construction: the law, its gains,
the policies, the surface, the references, the null objective and the
dimensions, as named fields. Two implementations read it:

* :func:`kdgc.control.numpy_step.step`, the readable numpy reference in the paper's
  notation (``backend="numpy"``);
* :func:`kdgc.control._compiled.step`, one compiled (numba) step for both laws (the
  default), which reads the spec packed by :func:`pack` into named slots
  (:mod:`kdgc.control._layout`).

Every part has a compiled counterpart or is evaluated in Python each step and
handed to the compiled step as input (``*_mode`` fields below):

* surfaces: :class:`Plane` (and intersections of planes) with E_P, E_F built
  once; :class:`Sphere`, :class:`Cylinder` and intersections of these natively;
  any other surface (an :class:`ImplicitSurface`, a subclass) gives φ, J_φ and
  ∇²φ from Python;
* references: the shipped :class:`Quintic`, :class:`LSPB`, :class:`ConstantReference`,
  :class:`Arc`, :class:`StackedReference` of these and :class:`HoldOrientation` of these
  natively, and a :class:`SurfacePath` on a Plane, Sphere or Cylinder (and a
  :class:`SurfacePose` of one: the surface frame's orientation) (exact types: a subclass
  may change ``__call__``); any other callable is called in Python and its (value, d/dt,
  d²/dt²) handed in; a :class:`SurfaceTask` gives the position, orientation and force
  references and the phase natively (``REF_TASK``: :mod:`kdgc.control._task_kernel`, the
  same functions in both steps, its state with the controller's);
* null objectives: :class:`Manipulability`, :class:`JointPosture` (vector-space
  joints) and none natively; any other objective's field from Python.

Both implementations keep the controller's state (integrators, filtered force,
tangential force estimate and its observer, held orientation) and write their output
and diagnostics record in the same buffer, :class:`Packed`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from kdgc._surface_kernel import BLOCK, encode
from kdgc.control import _layout as L
from kdgc.control import _normal_kernel as NK
from kdgc.control import _task_kernel as TK
from kdgc.control.laws import KERNELS, LAWS, code
from kdgc.control.laws.base import Gains, packed
from kdgc.control.null_objectives import (
    JointPosture,
    Manipulability,
    NullObjective,
    ZeroNullVelocity,
)
from kdgc.control.patterns import SurfacePath, SurfacePose
from kdgc.control.policies import (
    RING_BOUNCE,
    RING_BOUNCE_TIME,
    RING_FAST,
    RING_FLOOR,
    RING_FORCE_MIN,
    RING_RATIO,
    RING_SLOW,
    RING_TIME,
    STUCK_FORCE,
    STUCK_TIME,
    ContactLoss,
    SingularityPolicy,
)
from kdgc.control.references import (
    LSPB,
    Arc,
    ConstantReference,
    HoldOrientation,
    Quintic,
    StackedReference,
)
from kdgc.control.unknown_surface import UnknownSurface
from kdgc.dynamics import task_split_at
from kdgc.surfaces import Plane, Surface, primitives
from kdgc.task_space import TaskSplit


@dataclass(frozen=True, eq=False)
class StepSpec:
    """Everything a control step depends on besides its input and state.

    Dimensions: n joints, m task coordinates (rows ``rows`` of the 6-D tip
    Jacobian), d position coordinates the surface acts on, k force-controlled
    and l = m − k motion-controlled directions, pdim coordinates of a position
    reference (3 for "pose", else m).
    """

    law: str                      #: "hybrid", "impedance" or "osc" (kdgc.control.laws.LAWS)
    nq: int                       #: size of the configuration vector
    n: int
    m: int
    d: int
    k: int
    pdim: int
    pose: bool
    rows: tuple
    dt: float                     #: control period [s]
    gains: Gains                  #: the law's gains (HybridGains, ImpedanceParams, OSCGains)
    surface: Surface | None
    use_Edot: bool                #: keep the Ė_P, Ė_F terms (False: the ablation)
    position: object              #: position (or virtual) reference, t -> (p, ṗ, p̈)
    force: object | None          #: hybrid force reference, or None
    force_dim: int                #: size of the force reference: m (task) or k (along E_F)
    null: NullObjective
    singularity: SingularityPolicy
    contact_loss: ContactLoss | None
    torque_limit: np.ndarray | None  #: per-joint limits [N m], or None
    #: the URDF's effort limits (n,) [N m] (inf where it gives none), or None (none at all):
    #: the torque of a stuck arm is clipped to them (docs/conventions.md §2.14)
    effort_limit: np.ndarray | None
    #: the URDF's viscous joint damping D (n,) [N m s/rad] added to h (h + D v), or None
    joint_damping: np.ndarray | None
    #: the compensated Coulomb friction F_c (n,) [N m] added to h as F_c tanh(v / v_s), or
    #: None; v_s = friction_speed [rad/s] (kdgc.control.policies.JointFriction)
    joint_friction: np.ndarray | None
    friction_speed: float
    #: the friction observer's low-pass coefficient α, or None (the model F_c tanh(v/v_s));
    #: its estimate is held within ±F_c (JointFriction(observer=True))
    friction_alpha: float | None
    filter_alpha: float | None    #: low-pass coefficient α of the force filter, or None
    #: low-pass coefficient α of the hybrid law's tangential force estimate, or None (the
    #: measured E_PE_Pᵀf fed through unfiltered)
    tangential_alpha: float | None
    #: the estimate is the observer fused with the sensor (else the low-pass alone)
    tangential_observer: bool
    #: fusion coefficient α of the hybrid law's normal force estimate (the force loop reads
    #: the observer fused with the sensor), or None (the force loop reads the sensor)
    normal_alpha: float | None
    #: the tangential estimate's friction cone: μ_max and the patch radius r [m] of the
    #: moment rows (TangentialEstimate.mu_max, .radius; 0 without an estimate)
    tangential_mu: float
    tangential_radius: float
    #: the normal estimate's largest deviation from the sensor [N] (NormalEstimate.band)
    normal_band: float
    #: the stuck-arm detector: the threshold [N; N m] on ‖f_obs − f‖ and the number of
    #: observer steps in a row above it (kdgc.control.policies.STUCK_FORCE, STUCK_TIME)
    stuck_force: float
    stuck_steps: int
    diagnostics: bool             #: write the diagnostics record at every step
    # how the compiled step gets each part (kdgc.control._layout codes)
    surface_mode: int
    constraints: tuple            #: native constraints (kdgc._surface_kernel blocks)
    flat_split: TaskSplit | None  #: constant E_P, E_F of a flat surface (task coordinates)
    position_mode: int
    position_segments: tuple      #: native segments ((type, dim, parameters), ...)
    hold: int                     #: orientation of a "pose" reference (HOLD_*)
    hold_rotation: np.ndarray | None
    force_mode: int
    force_segments: tuple
    null_mode: int
    null_from_state: bool         #: a Python null objective given by state_field(q, v)
    #: a surface task (kdgc.control.tasks.SurfaceTask) giving the position, orientation and
    #: force references and the phase (position_mode REF_TASK), or None
    task: object | None = None
    #: the impedance law's depth δ [m] of the virtual point for the task's force (F/K_F)
    task_depth: float = 0.0

    @property
    def l(self) -> int:
        """Number of motion-controlled directions."""
        return self.m - self.k

    @property
    def hybrid(self) -> bool:
        """The KDGC hybrid law."""
        return self.law == "hybrid"

    @property
    def commands_force(self) -> bool:
        """A law that commands the force along E_F (the KDGC hybrid law, the operational-space
        law): a force reference, the force and motion integrals, the contact mask."""
        return LAWS[self.law].FORCE

    @property
    def tangential_mode(self) -> int:
        """How the hybrid law estimates the tangential force (TAN_* of kdgc.control._layout): in
        free space (k = 0) the measured force is fed through, whatever the setting."""
        if not self.hybrid or self.tangential_alpha is None or self.k == 0:
            return L.TAN_RAW
        return L.TAN_OBSERVER if self.tangential_observer else L.TAN_LOWPASS

    @property
    def normal_fused(self) -> bool:
        """Whether the hybrid law's force loop reads the normal force estimate (never in
        free space, k = 0)."""
        return self.hybrid and self.normal_alpha is not None and self.k > 0

    @property
    def observing(self) -> bool:
        """Whether the step runs the force observer (for either estimate)."""
        return self.tangential_mode == L.TAN_OBSERVER or self.normal_fused

    @property
    def friction_observed(self) -> bool:
        """Whether the step runs the joint friction observer."""
        return self.joint_friction is not None and self.friction_alpha is not None

    @property
    def keeps_previous(self) -> bool:
        """Whether the step keeps the previous call's v, τ, h and M (an observer reads
        them)."""
        return self.observing or self.friction_observed

    @property
    def estimated(self) -> bool:
        """Whether the surface is an :class:`~kdgc.UnknownSurface` (the split from the
        step's online normal estimate)."""
        return self.surface_mode == L.SURF_ESTIMATED

    @property
    def python_parts(self) -> bool:
        """Whether some part is evaluated in Python before the compiled call."""
        return (self.surface_mode == L.SURF_PYTHON or self.position_mode == L.REF_PYTHON
                or self.force_mode == L.REF_PYTHON or self.null_mode == L.NULL_PYTHON)


# ------------------------------------------------------------------ encoding of the parts
def encode_reference(ref) -> list | None:
    """Native segments [(type, dim, parameters)] of a reference, or None (Python).

    Exact types only: a subclass may override ``__call__``, so it runs in Python.
    """
    cls = type(ref)
    if cls is ConstantReference:
        return [(L.SEG_CONSTANT, ref.value.size, ref.value.ravel())]
    if cls is Quintic:
        return [(L.SEG_QUINTIC, ref.start.size, np.r_[ref.start, ref.goal, ref.duration, ref.t0])]
    if cls is LSPB:
        return [(L.SEG_LSPB, ref.start.size,
                 np.r_[ref.start, ref.goal, ref.duration, ref.blend, ref.t0])]
    if cls is Arc:
        return [(L.SEG_ARC, ref.center.size,
                 np.r_[ref.center, ref.radius, ref.start_angle, ref.goal_angle, ref.duration,
                       ref.t0, ref.u, ref.w])]
    if cls is SurfacePath:  # on a Plane, Sphere or Cylinder (else its chart runs in Python)
        return [(L.SEG_SURFACE, 3, ref._par)] if ref.native else None
    if cls is StackedReference:  # the parts' segments one after the other, if all are native
        parts = [encode_reference(part) for part in ref.parts]
        return None if None in parts else [seg for segs in parts for seg in segs]
    return None


def encode_surface(surface) -> tuple[int, tuple]:
    """(SURF_* mode, native constraints as kdgc._surface_kernel blocks) of a surface
    (exact types, as references)."""
    if surface is None:
        return L.SURF_NONE, ()
    if isinstance(surface, UnknownSurface):
        return L.SURF_ESTIMATED, ()
    parts = primitives(surface)
    if parts is None:
        return L.SURF_PYTHON, ()
    cons = tuple(encode(parts, surface.dim or 3)[BLOCK * a:BLOCK * (a + 1)]
                 for a in range(len(parts)))
    flat = all(type(s) is Plane for s in parts)
    return (L.SURF_FLAT if flat else L.SURF_NATIVE), cons


def null_mode(null: NullObjective, nq: int, nv: int) -> tuple[int, bool]:
    """(NULL_* mode, from_state) of a null objective; from_state tells a Python objective
    evaluated by ``state_field(q, v)`` (else ``field(snapshot, split)``)."""
    cls = type(null)
    if cls is ZeroNullVelocity:
        return L.NULL_ZERO, False
    if cls is Manipulability:
        return L.NULL_MANIP, False
    if cls is JointPosture and nq == nv:
        return L.NULL_POSTURE, False
    return L.NULL_PYTHON, _trusts_state_field(null, nv, nq)


def _trusts_state_field(null, nv, nq) -> bool:
    """``state_field`` describes the objective unless ``field`` was overridden further
    down the class hierarchy (a subclass that changes only ``field``) or it returns None."""
    cls = type(null)
    f_cls = next(c for c in cls.__mro__ if "field" in c.__dict__)
    s_cls = next(c for c in cls.__mro__ if "state_field" in c.__dict__)
    if f_cls is not s_cls and issubclass(f_cls, s_cls):
        return False
    return getattr(null, "_robot", None) is not None or s_cls is not NullObjective


def build(ctrl, law: str, gains, force, force_dim: int, contact_loss) -> StepSpec:
    """The step description of a validated controller."""
    robot = ctrl.robot
    n, m, d = robot.nv, robot.task_dim, robot.position_dim
    pose = robot.task == "pose"
    surf = ctrl.surface
    k = 0 if surf is None else surf.k
    smode, cons = encode_surface(surf)
    flat_split = None
    if smode == L.SURF_FLAT:
        flat_split = task_split_at(surf, m, np.zeros(d), None)
    ref = ctrl.position
    task = getattr(ctrl, "task", None)
    hold, R_fix = L.HOLD_NONE, None
    if pose and task is None:
        hold = L.HOLD_FIRST
        if type(ref) is HoldOrientation:
            hold, R_fix, ref = L.HOLD_FIXED, ref.rotation, ref.position
        elif type(ref) is SurfacePose:  # R_d = F(t) T: the path's frame, the tool's T
            hold, R_fix, ref = L.HOLD_PATH, ref.tool, ref.path
    pdim = 3 if pose else m
    segs = encode_reference(ref) if task is None else ()
    if task is not None:  # the task's own kernel (its position and force references nominal)
        pmode = L.REF_TASK
    elif segs is None or sum(s[1] for s in segs) != pdim:
        pmode, segs, hold, R_fix = L.REF_PYTHON, (), L.HOLD_NONE, None
    else:
        pmode = L.REF_NATIVE
    fmode_ref, fsegs = L.REF_NATIVE, ()
    if force is not None and task is None:
        fsegs = encode_reference(force)
        if fsegs is None or sum(s[1] for s in fsegs) != force_dim:
            fmode_ref, fsegs = L.REF_PYTHON, ()
    nmode, from_state = null_mode(ctrl.null, robot.nq, n)
    tan = ctrl.tangential if law == "hybrid" else None
    nrm = ctrl.normal if law == "hybrid" else None
    return StepSpec(
        law=law, nq=robot.nq, n=n, m=m, d=d, k=k, pdim=pdim, pose=pose,
        rows=tuple(robot.rows.tolist()),
        dt=ctrl.dt, gains=gains, surface=surf, use_Edot=ctrl.use_Edot, position=ctrl.position,
        force=force, force_dim=force_dim, null=ctrl.null, singularity=ctrl.singularity,
        contact_loss=contact_loss, torque_limit=ctrl.torque_limit,
        effort_limit=_effort_limits(robot),
        joint_damping=robot.joint_damping,
        joint_friction=ctrl.joint_friction, friction_speed=ctrl.friction_speed,
        friction_alpha=ctrl.friction_alpha,
        filter_alpha=None if ctrl.force_filter is None else ctrl.force_filter.alpha,
        tangential_alpha=(None if law != "hybrid" or ctrl.tangential is None
                          else ctrl.tangential.alpha(ctrl.dt)),
        tangential_observer=(law == "hybrid" and ctrl.tangential is not None
                             and ctrl.tangential.observer),
        normal_alpha=(None if law != "hybrid" or ctrl.normal is None
                      else ctrl.normal.alpha(ctrl.dt)),
        tangential_mu=0.0 if tan is None else tan.mu_max,
        tangential_radius=0.0 if tan is None else tan.radius,
        normal_band=0.0 if nrm is None else nrm.band,
        stuck_force=STUCK_FORCE, stuck_steps=max(1, int(round(STUCK_TIME / ctrl.dt))),
        diagnostics=ctrl.record_diagnostics, surface_mode=smode, constraints=cons,
        flat_split=flat_split, position_mode=pmode, position_segments=tuple(segs),
        hold=hold, hold_rotation=R_fix, force_mode=fmode_ref, force_segments=tuple(fsegs),
        null_mode=nmode, null_from_state=from_state, task=task,
        task_depth=task_depth(task, law, gains))


def task_depth(task, law: str, gains) -> float:
    """The impedance law's depth δ = F/K_F [m] of its virtual point below the surface for
    the task's force F (0 for the other laws or without a task)."""
    if task is None or law != "impedance":
        return 0.0
    return task.force / gains.K_F if gains.K_F > 0.0 else 0.0


def _effort_limits(robot) -> np.ndarray | None:
    """The URDF's finite, positive effort limits (n,) [N m], inf elsewhere; None if none."""
    lim = np.asarray(robot.effort_limit, dtype=float)
    if lim.shape != (robot.nv,):
        return None
    ok = np.isfinite(lim) & (lim > 0)
    return np.where(ok, lim, np.inf) if ok.any() else None


# ------------------------------------------------------------------ packing
class Packed:
    """The packed step: integer settings ``I`` and the float buffer ``B`` with named
    views of its state, output and record (shared by both implementations)."""

    def __init__(self, spec: StepSpec):
        I, B = _pack(spec)
        self.spec = spec
        self.I, self.B = I, B
        self._views()

    def _views(self):
        I, B, spec = self.I, self.B, self.spec
        m, n, k = spec.m, spec.n, spec.k
        self.z_P = B[I[L.I_SZP]:I[L.I_SZP] + m]
        self.z_F = B[I[L.I_SZF]:I[L.I_SZF] + m]
        self.z_n = B[I[L.I_SZN]:I[L.I_SZN] + n]
        self.f_filt = B[I[L.I_SFF]:I[L.I_SFF] + m + 1]    # value, then a "set" flag
        self.f_tan = B[I[L.I_STF]:I[L.I_STF] + m + 1]     # value (world axes), "set" flag
        self.R_held = B[I[L.I_SRH]:I[L.I_SRH] + 10]       # R row-major, then a "set" flag
        sob, offs = I[L.I_SOB], L.observer_offsets(n, m)  # the force observer
        self.obs = B[sob:sob + L.observer_size(n, m)]
        self.obs_s = self.obs[offs["s"]:offs["s"] + m]
        self.obs_f = self.obs[offs["f_obs"]:offs["f_obs"] + m]
        self.obs_v = self.obs[offs["v"]:offs["v"] + n]
        self.obs_tau = self.obs[offs["tau"]:offs["tau"] + n]
        self.obs_h = self.obs[offs["h"]:offs["h"] + n]
        self.obs_M = self.obs[offs["M"]:offs["M"] + n * n].reshape(n, n)
        self.obs_fric = self.obs[offs["fric"]:offs["fric"] + n]  # the friction estimate
        self.obs_f0 = self.obs[offs["f0"]:offs["f0"] + m]  # ContactLoss.ramp's start
        self.ring = B[I[L.I_SRG]:I[L.I_SRG] + L.ring_size(k)]  # the ringing monitor
        self.task_state = B[I[L.I_STK]:I[L.I_STK] + (TK.NSTATE if spec.task is not None else 0)]
        self.normal_state = B[I[L.I_SNE]:I[L.I_SNE] + (NK.NSTATE if spec.estimated else 0)]
        self.tau = B[I[L.I_OTAU]:I[L.I_OTAU] + n]
        self.info = B[I[L.I_OINFO]:I[L.I_OINFO] + L.NO_INFO]
        self.mask = B[I[L.I_OMASK]:I[L.I_OMASK] + k]
        self.state = B[I[L.I_S0]:I[L.I_O0]]
        self.record = B[I[L.I_R0]:I[L.I_W0]]
        self.record_at = {}  # key -> (offset in the record, size)
        r0 = I[L.I_R0]
        sizes = L.record_sizes(n, m, k, spec.pdim)
        for i, (key, _, _) in enumerate(L.RECORD):
            off = I[I[L.I_REC] + i]
            if off >= 0:
                self.record_at[key] = (off - r0, sizes[key])
        self.rec = {key: self.record[o:o + s] for key, (o, s) in self.record_at.items()}
        inputs = _input_sizes(spec)
        self.x_pos, self.x_frc, self.x_surf, self.x_null = (
            B[I[slot]:I[slot] + inputs[name]] for slot, name in (
                (L.I_XPOS, "XPOS"), (L.I_XFRC, "XFRC"), (L.I_XSURF, "XSURF"),
                (L.I_XNULL, "XNULL")))

    def reset(self) -> None:
        """Zero the state, the output and the record."""
        self.B[self.I[L.I_S0]:self.I[L.I_W0]] = 0.0

    def set_gains(self, gains) -> None:
        """Write new gains (same law) into the parameters, keeping the state."""
        self.spec = replace(self.spec, gains=gains,
                            task_depth=task_depth(self.spec.task, self.spec.law, gains))
        o = self.I[L.I_OGAIN]
        self.B[o:o + self.I[L.I_NGAIN]] = packed(gains)
        if self.spec.task is not None:  # (the impedance law's δ = F/K_F follows its K_F)
            self.B[self.I[L.I_TASK] + TK.K_DEPTH] = self.spec.task_depth

    # pickling: the views are rebuilt from the arrays
    def __getstate__(self):
        return {"spec": self.spec, "I": self.I, "B": self.B}

    def __setstate__(self, st):
        self.spec, self.I, self.B = st["spec"], st["I"], st["B"]
        self._views()


def _input_sizes(spec: StepSpec) -> dict:
    """Floats of each Python input of the compiled step: the position reference (value,
    d/dt, d²/dt², then R_d for "pose"), the force reference, the surface's φ, J_φ, ∇²φ and
    the null field g, ġ."""
    m, k, d, pdim = spec.m, spec.k, spec.d, spec.pdim
    return {"XPOS": pdim + 2 * m + 9, "XFRC": spec.force_dim, "XSURF": k + k * d + k * d * d,
            "XNULL": 2 * spec.n}


def _pack(spec: StepSpec) -> tuple[np.ndarray, np.ndarray]:
    n, m, d, k, pdim = spec.n, spec.m, spec.d, spec.k, spec.pdim
    F = [0.0] * L.NF_SCALAR
    pol, cl, null = spec.singularity, spec.contact_loss, spec.null
    F[L.F_DT] = spec.dt
    F[L.F_KAPPA] = float(getattr(null, "kappa", 0.0)) if spec.null_mode == L.NULL_MANIP else 0.0
    F[L.F_POSTURE_GAIN] = null.gain if spec.null_mode == L.NULL_POSTURE else 0.0
    F[L.F_SING_THRESHOLD] = pol.threshold
    F[L.F_SING_BLEND] = pol.damping.blend
    F[L.F_SING_MAX_FACTOR] = pol.damping.max_factor
    if cl is not None:
        F[L.F_CL_THRESHOLD], F[L.F_CL_SPEED], F[L.F_CL_GAIN], F[L.F_CL_RAMP] = (
            cl.threshold, cl.approach_speed, cl.gain, cl.ramp)
    F[L.F_FILTER_ALPHA] = 0.0 if spec.filter_alpha is None else spec.filter_alpha
    F[L.F_TAN_ALPHA] = 0.0 if spec.tangential_alpha is None else spec.tangential_alpha
    F[L.F_NRM_ALPHA] = 0.0 if spec.normal_alpha is None else spec.normal_alpha
    F[L.F_TAN_MU], F[L.F_TAN_RADIUS] = spec.tangential_mu, spec.tangential_radius
    F[L.F_NRM_BAND] = spec.normal_band
    F[L.F_STUCK_FORCE], F[L.F_STUCK_STEPS] = spec.stuck_force, float(spec.stuck_steps)
    F[L.F_FRIC_SPEED] = spec.friction_speed
    F[L.F_FRIC_ALPHA] = 0.0 if spec.friction_alpha is None else spec.friction_alpha
    # the ringing monitor: the averages' coefficients exp(−dt/τ), ratio, floor, periods
    F[L.F_RING_FAST] = float(np.exp(-spec.dt / RING_FAST))
    F[L.F_RING_SLOW] = float(np.exp(-spec.dt / RING_SLOW))
    F[L.F_RING_RATIO], F[L.F_RING_FLOOR] = RING_RATIO, RING_FLOOR
    F[L.F_RING_STEPS] = float(max(1, int(round(RING_TIME / spec.dt))))
    F[L.F_RING_BOUNCE], F[L.F_RING_FORCE_MIN] = RING_BOUNCE, RING_FORCE_MIN
    F[L.F_RING_BOUNCE_STEPS] = float(max(1, int(round(RING_BOUNCE_TIME / spec.dt))))

    def put(arr) -> int:
        off = len(F)
        F.extend(np.asarray(arr, dtype=float).ravel().tolist())
        return off

    I = [0] * L.NI_FIXED
    gains = packed(spec.gains)
    I[L.I_OGAIN], I[L.I_NGAIN] = put(gains), len(gains)
    fs = spec.flat_split
    I[L.I_OEP] = put(fs.E_P if fs is not None else np.zeros(0))
    I[L.I_OEF] = put(fs.E_F if fs is not None else np.zeros(0))
    I[L.I_OLIM] = put(spec.torque_limit if spec.torque_limit is not None else np.zeros(n))
    I[L.I_OEFF] = put(spec.effort_limit if spec.effort_limit is not None
                      else np.full(n, np.inf))
    I[L.I_OQREF] = put(null.q_ref if spec.null_mode == L.NULL_POSTURE else np.zeros(n))
    I[L.I_ODAMP] = put(spec.joint_damping if spec.joint_damping is not None else np.zeros(n))
    I[L.I_OFRIC] = put(spec.joint_friction if spec.joint_friction is not None else np.zeros(n))
    I[L.I_ORFIX] = put(spec.hold_rotation if spec.hold_rotation is not None else np.eye(3))
    cons, psegs, fsegs = [], [], []
    for block in spec.constraints:
        cons.append(put(block))
    for typ, dim, par in spec.position_segments:
        psegs += [typ, dim, put(par)]
    for typ, dim, par in spec.force_segments:
        fsegs += [typ, dim, put(par)]
    I[L.I_TASK] = (put(spec.task.block(spec.law, spec.task_depth)) if spec.task is not None
                   else -1)
    I[L.I_NEST] = put(spec.surface.block()) if spec.estimated else -1
    # the Python inputs, the state, the output, the record
    o = len(F)
    lay = {}
    inputs = _input_sizes(spec)
    for name, size in (("X0", 0), ("XPOS", inputs["XPOS"]), ("XFRC", max(inputs["XFRC"], 1)),
                       ("XSURF", inputs["XSURF"]), ("XNULL", inputs["XNULL"]), ("S0", 0),
                       ("SZP", m), ("SZF", m), ("SZN", n), ("SFF", m + 1), ("STF", m + 1),
                       ("SRH", 10), ("SOB", L.observer_size(n, m)), ("SRG", L.ring_size(k)),
                       ("STK", TK.NSTATE if spec.task is not None else 0),
                       ("SNE", NK.NSTATE if spec.estimated else 0),
                       ("O0", 0), ("OTAU", n), ("OINFO", L.NO_INFO), ("OMASK", k), ("R0", 0)):
        lay[name] = o
        o += size
    rec_offsets = []
    sizes = L.record_sizes(n, m, k, pdim)
    for key, _, laws in L.RECORD:
        if (laws == "both" or laws == spec.law or (laws == "force" and spec.commands_force)
                or (laws == "task" and spec.task is not None)
                or (laws == "estimated" and spec.estimated)):
            rec_offsets.append(o)
            o += sizes[key]
        else:
            rec_offsets.append(-1)
    I[L.I_W0], I[L.I_NW] = o, L.workspace_size(n, m)
    nb = o + I[L.I_NW]
    I[L.I_STAMP] = L.LAYOUT_STAMP
    law = LAWS[spec.law]
    I[L.I_LAW] = code(spec.law)
    I[L.I_FORCE] = int(law.FORCE)
    I[L.I_MF] = int(bool(getattr(spec.gains, "is_scheduled", False)))
    I[L.I_KERNEL], I[L.I_JMAP] = KERNELS.index(law.kernel), L.JOINT_MAPS[law.JOINT_MAP]
    I[L.I_N], I[L.I_M], I[L.I_D], I[L.I_K], I[L.I_L] = n, m, d, k, m - k
    I[L.I_NQ] = spec.nq
    I[L.I_POSE], I[L.I_PDIM] = int(spec.pose), pdim
    for i, r in enumerate(spec.rows):
        I[L.I_ROW0 + i] = r
    I[L.I_SURF], I[L.I_EDOT] = spec.surface_mode, int(spec.use_Edot)
    I[L.I_POS], I[L.I_HOLD] = spec.position_mode, spec.hold
    if spec.force is None or spec.task is not None:  # (a task's force is its kernel's)
        I[L.I_FRC] = L.FRC_NONE
    else:
        I[L.I_FRC] = L.FRC_TASK if spec.force_dim == m else L.FRC_NORMAL
    I[L.I_NULL] = spec.null_mode
    I[L.I_SING] = int(spec.singularity.mode == "damped")
    I[L.I_CL] = int(spec.contact_loss is not None)
    I[L.I_FILT] = int(spec.filter_alpha is not None)
    I[L.I_TAN] = spec.tangential_mode
    I[L.I_NRM] = int(spec.normal_fused)
    I[L.I_SAT] = int(spec.torque_limit is not None)
    I[L.I_DAMP] = int(spec.joint_damping is not None)
    I[L.I_FRIC] = int(spec.joint_friction is not None)
    I[L.I_FOBS] = int(spec.friction_observed)
    I[L.I_DIAG] = int(spec.diagnostics)
    I[L.I_NPSEG] = len(psegs) // 3
    I[L.I_NFSEG] = len(fsegs) // 3 if spec.force_mode == L.REF_NATIVE else 0
    for name in ("X0", "XPOS", "XFRC", "XSURF", "XNULL", "S0", "SZP", "SZF", "SZN", "SFF",
                 "STF", "SRH", "SOB", "SRG", "STK", "SNE", "O0", "OTAU", "OINFO", "OMASK", "R0"):
        I[getattr(L, "I_" + name)] = lay[name]
    I[L.I_NB] = nb
    I[L.I_CONS] = len(I)
    I += cons
    I[L.I_PSEG] = len(I)
    I += psegs
    I[L.I_FSEG] = len(I)
    I += fsegs
    I[L.I_REC] = len(I)
    I += rec_offsets
    B = np.zeros(nb)
    B[:len(F)] = F
    return np.array(I, dtype=np.int64), B
