"""The hybrid position/force and impedance controllers (paper eqs. 22-23,
36-38 and 31-33) for any robot, task kind and constraint surface.

A controller is called once per control period as ``tau = ctrl(t, q, v, f)``
with f the force the robot applies on the environment in task coordinates
(m,) [N; N m]. It is a thin facade: it checks the input, runs one Pinocchio
pass into its own ``pin.Data`` and one step — the compiled step
(:mod:`kdgc.control._compiled`, the default) or the numpy reference
(:mod:`kdgc.control.numpy_step`, ``backend="numpy"``), both reading the description
built at construction (:mod:`kdgc.control.step`). A rejected call raises a
:class:`kdgc.KdgcError` and leaves the state (integrators, filtered force,
tangential estimate and observer, held orientation) as it was.

A controller owns its Pinocchio data, so two controllers on one robot can run
in two threads. One controller is one control loop: a call made while another
thread is inside a call of the same controller is refused with
:class:`kdgc.ConcurrentCallError` (a non-blocking test: the call takes the
controller's one token; the running call is not disturbed). Time must not go
backwards: a call with t before the previous accepted call's raises
:class:`kdgc.ConfigurationError` (``reset()`` starts again); a repeated t is
another step at the same instant (the integrators advance by dt again, the force
observer uses the sensor alone for it, as for any call not one period after the
last).
Controllers deep-copy and pickle; a copy continues exactly like the original.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin

from kdgc._checks import as_array, as_scalar
from kdgc.control import _layout as L
from kdgc.control import numpy_step
from kdgc.control.backend import compiled_step, recompile_stale, resolve_backend
from kdgc.control.diagnostics import Diagnostics
from kdgc.control.gains import GAINS, HybridGains, ImpedanceParams, OSCGains
from kdgc.control.null_objectives import NullObjective, ZeroNullVelocity
from kdgc.control.policies import (
    RING_BOUNCE,
    RING_FAST,
    RING_FORCE_MIN,
    ContactLoss,
    LowPass,
    NormalEstimate,
    SingularityPolicy,
    TangentialEstimate,
    joint_friction,
    torque_limits,
)
from kdgc.control.references import _check_output, evaluate, evaluate_pose
from kdgc.control.step import Packed, build
from kdgc.control.tasks import PHASES, SurfaceTask
from kdgc.control.unknown_surface import UnknownSurface
from kdgc.decomposition import NullBasisContinuation
from kdgc.dynamics import task_split_at
from kdgc.errors import (
    ConcurrentCallError,
    ConfigurationError,
    KdgcError,
    KdgcWarning,
    NonFiniteError,
    SurfaceMismatch,
)
from kdgc.robot import LWA, require_robot
from kdgc.surfaces import Surface

_INF = float("inf")
#: the hybrid law's approach speed [m/s] along the guess of an UnknownSurface (its default
#: ContactLoss policy): an impact of about (D + √(K m)) v, some 7 N on a 1e5 N/m table
UNKNOWN_APPROACH_SPEED = 0.01
#: the blend [s] of the force reference after the first contact on an UnknownSurface (its
#: default ContactLoss.ramp): f_d rises from the threshold instead of stepping to it
UNKNOWN_RAMP = 0.1
_nd = np.ndarray
# Pinocchio's per-step calls, bound once
_jjtv, _crba, _nle = pin.computeJointJacobiansTimeVariation, pin.crba, pin.nonLinearEffects
_ufp, _gfj = pin.updateFramePlacement, pin.getFrameJacobian
_gfjtv = pin.getFrameJacobianTimeVariation

#: settings fixed at construction (the step description is built from them)
_FIXED = frozenset(("robot", "surface", "position", "force", "null", "dt", "contact_loss",
                    "singularity", "torque_limit", "force_filter", "tangential", "normal",
                    "backend", "use_Edot", "record_diagnostics", "friction",
                    "joint_friction", "friction_speed", "friction_alpha", "task"))
_NONFINITE = {L.BAD_T: "t", L.BAD_Q: "q", L.BAD_V: "v", L.BAD_F: "f"}

#: the default tangential force estimate of the hybrid law (``HybridController(tangential=
#: ...)``, docs/conventions.md §2.12): the model-based observer fused with the force sensor
#: below 0.02 Hz. The cutoff is set by the sensor noise the fusion lets through: on the
#: Panda table slide with ForceSensor(noise_std=0.5 N) the low-pass passes σ√(π f_c dt)
#: of it (0.0040 N at 0.02 Hz) into the motion, whose tangential compliance is ~1e-3 m/N;
#: measured (seeds 0-4, μ = 0), tangential RMS after 0.1 s at most 6.0e-6 m at 0.02 Hz,
#: 1.05e-5 m at 0.05 Hz, 1.7e-5 m at 0.1 Hz (raw feed-through: 5.8e-5 to 8.1e-5 m). The
#: price of a low cutoff is the time 1/(2π f_c) ≈ 8 s the sensor needs to correct a bias
#: of the observer (a model error: joint friction, payload)
TANGENTIAL = TangentialEstimate(cutoff=0.02, observer=True)


def _plain(x: np.ndarray) -> np.ndarray:
    """x as a C-contiguous, writeable float64 array (what the compiled step is built
    for: any other layout or a read-only buffer would make numba compile again)."""
    if x.flags.c_contiguous and x.flags.writeable:
        return x
    return np.array(x, dtype=np.float64, order="C")


class _KDGCController:
    """What both laws share: input checks, the model pass, the step, the state."""

    #: the law's name (a key of :data:`kdgc.control.gains.GAINS`) and the attribute that holds
    #: its gains, the one setting that may be replaced on a built controller
    law: str = ""
    gains_attribute: str = ""

    def __setattr__(self, name, value):
        if self.__dict__.get("_ready", False):
            if name in _FIXED:
                raise ConfigurationError(
                    f"{type(self).__name__}.{name} is fixed at construction (the step is "
                    f"built from it); build a new controller")
            if name == self.gains_attribute:
                cls = GAINS[self.law]
                if not isinstance(value, cls):
                    raise ConfigurationError(f"{name} must be a kdgc.{cls.__name__}, got "
                                             f"{type(value).__name__}")
                super().__setattr__(name, value)
                self._buf.set_gains(value)
                self.__dict__["_spec"] = self._buf.spec
                return
            if name not in self.__dict__ and not hasattr(type(self), name):
                known = sorted(k for k in self.__dict__ if not k.startswith("_"))
                raise ConfigurationError(
                    f"{type(self).__name__} has no setting {name!r}; its settings are "
                    f"{', '.join(known)} (only {self.gains_attribute!r} can be changed after "
                    "construction)")
        super().__setattr__(name, value)

    def __init__(self, robot, surface, position, null, dt, diagnostics=True, use_Edot=True,
                 singularity=None, torque_limit=None, force_filter=None, backend="auto",
                 tangential=None, normal=None, friction=None):
        self.use_Edot = _flag(use_Edot, "use_Edot")
        if singularity is None:
            singularity = SingularityPolicy()
        elif isinstance(singularity, str):
            singularity = SingularityPolicy(mode=singularity)
        if not isinstance(singularity, SingularityPolicy):
            raise ConfigurationError("singularity must be 'raise', 'damped' or a "
                                     "kdgc.SingularityPolicy")
        self.singularity = singularity
        self.robot = require_robot(robot)
        # the URDF's joint damping: the compiled step adds D v to data.nle itself; the
        # Python parts get h + D v
        self._damping = self.robot.joint_damping
        if surface is not None:
            if not isinstance(surface, Surface):
                raise ConfigurationError(
                    f"surface must be a kdgc surface (Plane, Sphere, ...) or None, got "
                    f"{type(surface).__name__}"
                )
            surface.check_dim(robot.position_dim)
        self.surface = surface
        if not callable(position):
            raise ConfigurationError("position must be a reference: t -> (value, d/dt, d2/dt2)")
        self.position = position
        self.null = (null if null is not None else ZeroNullVelocity())
        if not isinstance(self.null, NullObjective):
            raise ConfigurationError(
                f"null must be a NullObjective (Manipulability, JointPosture) or None, got "
                f"{type(null).__name__}"
            )
        self.null.bind(robot)
        self.dt = as_scalar(dt, "dt")
        if self.dt <= 0:
            raise ConfigurationError(f"dt must be > 0 [s], got {self.dt}")
        self.friction = friction  # the compensated joint friction (JointFriction), or None
        # F_c (or None), the model's v_s and the friction observer's α (None: the model)
        self.joint_friction, self.friction_speed, self.friction_alpha = joint_friction(
            self.robot, friction, self.dt)
        self.record_diagnostics = _flag(diagnostics, "diagnostics")
        self.torque_limit = torque_limits(robot, torque_limit)
        self.force_filter = (None if force_filter is None
                             else LowPass(force_filter, self.dt, "force_filter"))
        if self.law == "hybrid":  # the force estimates are the hybrid law's
            self.tangential = _tangential(tangential, self.dt)
            self.normal = _normal(normal, self.dt)
        self.backend = resolve_backend(backend)
        force_dim = self._check_references()
        spec = build(self, self.law, self.law_gains, getattr(self, "force", None), force_dim,
                     getattr(self, "contact_loss", None))
        self._buf = Packed(spec)
        self.continuation = NullBasisContinuation()
        self._held_pending = False
        self._bind()
        self._ready = True

    def _bind(self) -> None:
        """What is not copied or pickled: the Pinocchio data and the compiled function.

        The compiled step reads M, h and the tip placement in place from this data
        (data.M, data.nle, data.oMf[tip]); their addresses go into the packed settings.
        """
        robot = self.robot
        d = self.__dict__
        model, data, fid = robot.model, robot.model.createData(), robot.tip_id
        d["_model"], d["_data"], d["_fid"] = model, data, fid
        b = self._buf
        step = compiled_step() if self.backend == "numba" else None
        if step is not None:
            views = _data_views(model, data, fid)
            if views is None:  # this Pinocchio does not keep its terms in place
                step = None
            else:
                d["_views"] = views
                for slot, x in zip((L.I_PM, L.I_PH, L.I_PR, L.I_PP), views, strict=True):
                    b.I[slot] = x.ctypes.data
        d["_step"] = step
        d["_I"], d["_B"], d["_tau"], d["_spec"] = b.I, b.B, b.tau, b.spec
        d["_shapes"] = ((robot.nq,), (robot.nv,), (robot.task_dim,))
        d["_python_parts"] = b.spec.python_parts
        d["_x3"] = b.x_pos[:3 * b.spec.m].reshape(3, b.spec.m)
        # the hot path leaves q to Pinocchio's checks, which do not see a non-unit (cos, sin)
        # pair of a continuous joint: such robots take the checked path
        hot_step = step if robot.nq == robot.nv else None
        # one call at a time (ConcurrentCallError): a call takes the one token of this list
        # and gives it back; list.pop and list.append are atomic (one C call under the GIL,
        # a per-object lock without it), and cost a sixth of a Lock's acquire and release
        token = d["_token"] = [True]
        d["_hot"] = (model, data, fid, hot_step, b.I, b.B, b.tau, b.spec.python_parts,
                     token.pop, token.append)

    def __getstate__(self):
        return {k: v for k, v in self.__dict__.items()
                if k not in ("_model", "_data", "_step", "_I", "_B", "_tau", "_spec", "_hot",
                             "_views", "_x3", "_token")}

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._bind()

    def _check_references(self) -> int:
        """Evaluate the references once at t = 0 so a wrong shape fails at construction;
        return the size of the force reference (0 without one)."""
        robot = self.robot
        force_dim = 0
        try:
            if robot.task == "pose":
                evaluate_pose(self.position, 0.0, np.eye(3))
            else:
                evaluate(self.position, 0.0, (robot.task_dim,), "position reference")
            force = getattr(self, "force", None)
            if force is not None:
                val = evaluate(force, 0.0, None, "force reference")[0]
                k = self.surface.k
                if val.shape not in ((robot.task_dim,), (k,)):
                    raise ConfigurationError(
                        f"force reference has shape {val.shape}; expected ({robot.task_dim},) "
                        f"in task coordinates or ({k},) along E_F")
                force_dim = val.shape[0]
        except KdgcError:
            raise
        except Exception as exc:  # a user callable failing in its own way
            raise ConfigurationError(f"a reference raised {type(exc).__name__}: {exc} "
                                     "when evaluated at t = 0 s") from exc
        return force_dim

    def applied(self, tau) -> None:
        """Tell the controller the joint torque τ (n,) [N m] the arm actually receives over
        the period after its last call, where a safety layer clipped or rate-limited its
        output (:func:`kdgc.hardware.run` calls it every cycle): the force observer reads it
        as τ_prev. Without it the observer would read the clipped part as a contact force
        (and could call a rate-limited start a stuck arm). No effect without an observer or
        before the first call."""
        b = self._buf
        if b.spec.keeps_previous and b.obs[L.SOB_FLAG_PREV] > 0.5:
            b.obs_tau[:] = as_array(tau, (self.robot.nv,), "applied torque")

    def _applied_unchecked(self, tau, offset=None) -> None:
        """:meth:`applied` without its input check, for the control loop's every cycle (it
        hands over a finite float64 array (n,) of its own making): τ, or τ + ``offset``
        (the gravity a robot adds to what it is sent), as the observer's τ_prev."""
        b = self._buf
        if b.spec.keeps_previous and b.obs[L.SOB_FLAG_PREV] > 0.5:
            if offset is None:
                b.obs_tau[:] = tau
            else:
                np.add(tau, offset, out=b.obs_tau)

    @property
    def law_gains(self):
        """The law's gains (``gains`` of the hybrid law, ``params`` of the impedance law)."""
        return getattr(self, self.gains_attribute)

    # ----------------------------------------------------------------- state
    def reset(self) -> None:
        """Clear integrators, the filtered force, the tangential force estimate and its
        observer, the held orientation, the diagnostics and the continued null basis."""
        self._buf.reset()
        self.continuation.reset()
        self._held_pending = False

    @property
    def z_P(self) -> np.ndarray:
        """∫E_PE_Pᵀe dt (m,) [m s] (hybrid law; world/task axes)."""
        return self._buf.z_P.copy()

    @property
    def z_F(self) -> np.ndarray:
        """∫E_FE_Fᵀ(f_d − f) dt (m,) [N s] (hybrid law)."""
        return self._buf.z_F.copy()

    @property
    def z_n(self) -> np.ndarray:
        """∫P_null(g − q̇) dt (n,) [rad] (hybrid law; joint axes)."""
        return self._buf.z_n.copy()

    @property
    def R_hold(self) -> np.ndarray | None:
        """The orientation (3, 3) held for a position-only reference on the "pose"
        task: the tip's at the first accepted step (None before, and for references
        that give the orientation)."""
        R = self._buf.R_held
        return R[:9].reshape(3, 3).copy() if R[9] > 0.5 else None

    @property
    def f_filtered(self) -> np.ndarray | None:
        """The low-pass filtered force (m,) [N] of the last accepted step (None
        without a force filter or before the first step)."""
        ff, m = self._buf.f_filt, self.robot.task_dim
        return ff[:m].copy() if self.force_filter is not None and ff[m] > 0.5 else None

    @property
    def f_tangential(self) -> np.ndarray | None:
        """Hybrid law: the tangential force estimate f̂_P (m,) [N], world/task axes, that
        the last accepted step fed back (the ``tangential`` estimate; None with
        ``tangential=None``, in free space, before the first step and for the impedance
        law)."""
        ft, m = self._buf.f_tan, self.robot.task_dim
        on = self._buf.spec.tangential_mode != L.TAN_RAW
        return ft[:m].copy() if on and ft[m] > 0.5 else None

    @property
    def task_state(self) -> dict | None:
        """A surface task's state (None without a task): ``phase``, the last accepted step's
        phase ("approach", "press", "pattern", "retract", "done"; None before the first
        step), ``times``, the phase change times [s] (``SurfaceTask.phase_times``: None
        for those not known yet), ``start_point`` (3,) [m], the tip at the first step, and
        ``contact_point`` (3,) [m], the tip at the first contact (None before), world
        frame."""
        task = getattr(self, "task", None)
        if task is None:
            return None
        from kdgc.control import _task_kernel as TK

        S = self._buf.task_state
        started, touched = S[TK.S_SET] > 0.5, S[TK.S_CONTACT] > 0.5
        return {"phase": PHASES[int(S[TK.S_PHASE])] if started else None,
                "times": task.phase_times(S),
                "start_point": S[TK.S_P0:TK.S_P0 + 3].copy() if started else None,
                "contact_point": S[TK.S_PC:TK.S_PC + 3].copy() if touched else None}

    @property
    def in_contact(self) -> np.ndarray | None:
        """Hybrid law: which force directions (k,) the last accepted step treated as in
        contact (all of them without a :class:`ContactLoss` policy); None before the
        first step and for the impedance law."""
        b = self._buf
        return b.mask > 0.5 if b.info[L.O_HYBRID_DONE] > 0.5 else None

    @property
    def diagnostics(self) -> Diagnostics | dict:
        """The last accepted step's diagnostics (every key: :mod:`kdgc.control.diagnostics`);
        empty before the first step and with ``diagnostics=False``."""
        b = self._buf
        if not b.spec.diagnostics or b.info[L.O_RECORDED] < 0.5:
            return {}
        return Diagnostics(b.spec, b.record.copy(), b.record_at, self.continuation)

    @property
    def step_path(self) -> str:
        """``"compiled"`` (the compiled step, whatever the settings) or ``"reference"``
        (the numpy reference, ``backend="numpy"``). Both give the same τ (to 1e-10)."""
        return "compiled" if self._step is not None else "reference"

    @property
    def compiled_step(self) -> bool:
        """Whether the step after the Pinocchio pass is the compiled one."""
        return self._step is not None

    # ----------------------------------------------------------------- steps
    def __call__(self, t, q, v, f):
        """Joint torque τ (n,) [N m] at time t [s], state q (nq,) [rad], v (n,) [rad/s]
        and the measured force the robot applies f (m,) [N; N m], task coordinates.

        Calls must come in time order: t equal to the previous call's is accepted (another
        step at the same instant: the integrators advance by dt again and the force
        observer uses the sensor alone), t before it is refused.

        Raises:
            ShapeError, NonFiniteError: bad input (the state is then unchanged).
            ConfigurationError: t before the previous accepted call's t (the message
                names both).
            ConcurrentCallError: another thread is inside a call of this controller.
            SingularConfiguration: σ_min/σ_max of J below the singularity policy's
                threshold (with ``singularity="raise"``).
            SurfaceMismatch: the surface's split is undefined at the tip.

        Warns:
            KdgcWarning: the first time since construction or ``reset()`` that the arm
                does not move as commanded (the stuck-arm detector, docs/conventions.md
                §2.14).
        """
        # the hot path: Pinocchio and the compiled step check shapes, dtypes and
        # finiteness themselves; anything unusual goes to the checked path below
        model, data, fid, step, I, B, tau, python_parts, take, give = self._hot
        try:  # one call at a time: take the controller's one token (atomic, ~25 ns)
            take()
        except IndexError:
            raise self._concurrent() from None
        try:
            if step is not None and type(t) is float:
                try:  # Robot._kinematics, inlined (a call costs a tenth of the floor here)
                    _jjtv(model, data, q, v)
                    M = _crba(model, data, q)
                    h = _nle(model, data, q, v)
                    oMf = _ufp(model, data, fid)
                    J6, J6dot = _gfj(model, data, fid, LWA), _gfjtv(model, data, fid, LWA)
                except Exception:  # not arrays of the robot's sizes: say what is wrong below
                    return self._checked_call(t, q, v, f)
                if python_parts:
                    if not -_INF < t < _INF:
                        return self._checked_call(t, q, v, f)
                    self._python_inputs(t, q, v, M, self._passive(h, v), J6, J6dot, oMf)
                try:
                    status = step(t, q, v, f, J6, J6dot, I, B)
                except TypeError:  # not float64 arrays
                    status = -1
                if not status:
                    if python_parts:
                        self._commit_held()
                    return tau.copy()
                if status == L.OK_STUCK:  # accepted; the stuck-arm detector fired
                    if python_parts:
                        self._commit_held()
                    self._warn_detectors(t)
                    return tau.copy()
            return self._checked_call(t, q, v, f)
        finally:
            give(True)

    def _checked_call(self, t, q, v, f):
        """The step with every input checked first (and the errors of a rejected step)."""
        t = as_scalar(t, "t")
        q, v = self.robot.check_state(q, v)
        f = as_array(f, self._shapes[2], "f")
        q, v, f = _plain(q), _plain(v), _plain(f)
        M, h, J6, J6dot, oMf = self.robot._kinematics(q, v, self._data)
        h = self._passive(h, v, damping=False)  # (_kinematics' h has D v already)
        step = self._step
        if step is None:
            s = self.robot._snapshot(q, v, M, h, J6, J6dot, oMf)
            tau = numpy_step.step(self._spec, self._buf, t, s, f).copy()
            if self._buf.info[L.O_STUCK_NEW] > 0.5 or self._buf.info[L.O_RING_NEW] > 0.5:
                self._warn_detectors(t)
            return tau
        if self._python_parts:
            self._python_inputs(t, q, v, M, h, J6, J6dot, oMf)
        status = step(t, q, v, f, J6, J6dot, self._I, self._B)
        if status == L.STALE:
            recompile_stale()
            status = step(t, q, v, f, J6, J6dot, self._I, self._B)
        if status and status != L.OK_STUCK:
            self._held_pending = False
            raise self._rejection(status, t, q, v, f, J6, oMf)
        self._commit_held()
        if status == L.OK_STUCK:
            self._warn_detectors(t)
        return self._tau.copy()

    def _concurrent(self) -> ConcurrentCallError:
        """The error of a call made while another thread is inside a call."""
        return ConcurrentCallError(
            f"{type(self).__name__} called from a second thread while a call is running: one "
            "controller is one control loop, its state advances with every call; give each "
            "thread its own controller (copy.deepcopy(ctrl) before the threads start)")

    def _warn_detectors(self, t: float) -> None:
        """The warnings of a step where a detector fired for the first time: the stuck-arm
        detector (docs/conventions.md §2.14), the force loop's ringing monitor
        (docs/stability.md)."""
        info = self._buf.info
        if info[L.O_RING_NEW] > 0.5:
            growth = self._buf.rec.get("force_growth", [np.nan])[0]
            what = (f"the force error's oscillation grows at {growth:.3g} 1/s"
                    if info[L.O_RING_NEW] < L.RING_BOUNCED - 0.5 else
                    f"the force error's increments per control period (their RMS over "
                    f"{1e3 * RING_FAST:g} ms) exceed {RING_BOUNCE:g} times the demanded force "
                    f"(at least {RING_FORCE_MIN:g} N): the contact bounces")
            warnings.warn(
                f"the force loop rings with a growing amplitude (t = {t:g} s): {what} "
                "(diagnostics['ringing'] = 1, 'force_growth'), the run is heading for "
                "divergence or a bounce off the surface; lower the force gains or refit them "
                "(kdgc.HybridGains.fit, scheduled on the live effective mass), or stop the run",
                KdgcWarning, stacklevel=3)
        if not info[L.O_STUCK_NEW] > 0.5:
            return
        spec = self._spec
        warnings.warn(
            f"the arm does not move as commanded (t = {t:g} s): for {spec.stuck_steps} "
            f"control periods the force observer has seen more than {spec.stuck_force:g} N "
            f"(now {self._buf.rec.get('f_unexplained', [np.nan])[0]:.3g} N) that the force "
            "sensor does not: a joint blocked, brakes on, drives off, or an obstacle the "
            "model does not know. The force estimates read the sensor while it lasts "
            "(diagnostics['stuck'] = 1); check the arm before going on", KdgcWarning,
            stacklevel=3)

    def _commit_held(self) -> None:
        """After an accepted step with a position-only Python reference on "pose": hold
        the orientation it was given from now on."""
        if self._held_pending:
            self._held_pending = False
            R = self._buf.R_held
            if not R[9] > 0.5:
                R[:9], R[9] = self._buf.x_pos[self._spec.pdim + 2 * self._spec.m:], 1.0

    def _passive(self, h, v, damping: bool = True):
        """h (n,) [N m] with the passive joint torques the controller models: the URDF's
        damping D v (unless ``damping`` is False: an h that has it) and the compensated
        friction's model F_c tanh(v / v_s) (a new array where either is added; the compiled
        step adds both to Pinocchio's data.nle itself). The friction observer's estimate is
        the step's own (it has the state), added there on both steps."""
        if damping and self._damping is not None:
            h = h + self._damping * v
        if self.joint_friction is not None and self.friction_alpha is None:
            h = h + self.joint_friction * np.tanh(v / self.friction_speed)
        return h

    def _python_inputs(self, t, q, v, M, h, J6, J6dot, oMf) -> None:
        """Evaluate the parts without a compiled counterpart and write them as inputs."""
        spec, buf = self._spec, self._buf
        m, n, k, d, pdim = spec.m, spec.n, spec.k, spec.d, spec.pdim
        if spec.surface_mode == L.SURF_PYTHON:
            surf, p = spec.surface, oMf.translation[:d].copy()
            x = buf.x_surf
            x[:k] = as_array(surf._phi(p), (k,), "surface phi(p)")
            x[k:k + k * d] = as_array(surf._jacobian(p), (k, d), "surface gradient").ravel()
            x[k + k * d:] = as_array(surf._hessian(p), (k, d, d), "surface Hessian").ravel()
        if spec.position_mode == L.REF_PYTHON and not spec.pose:
            # a user's position reference: its (value, d/dt, d²/dt²) rows of the input
            # (the compiled step checks that they are finite)
            out = spec.position(t)
            x3, sm = self._x3, self._shapes[2]
            if type(out) is tuple and len(out) == 3:
                a, b, c = out
                if (type(a) is _nd and type(b) is _nd and type(c) is _nd and a.shape == sm
                        and b.shape == sm and c.shape == sm):
                    x3[0], x3[1], x3[2] = a, b, c
                    out = None
            if out is not None:  # anything else: checked, with the error it deserves
                x3[0], x3[1], x3[2] = _check_output(out, sm, "position reference")
        elif spec.position_mode == L.REF_PYTHON:
            R_hold = numpy_step.held_rotation(buf, oMf.rotation)
            p_d, pd, pdd, R_d, held = numpy_step.position_reference(spec, t, R_hold)
            x = buf.x_pos
            x[:pdim], x[pdim:pdim + m], x[pdim + m:pdim + 2 * m] = p_d, pd, pdd
            if spec.pose:
                x[pdim + 2 * m:] = R_d.ravel()
            self._held_pending = held
        if spec.force_mode == L.REF_PYTHON and spec.force is not None:
            buf.x_frc[:] = numpy_step.force_reference(spec, t)
        if spec.null_mode == L.NULL_PYTHON:
            if spec.null_from_state:
                g, g_dot = spec.null.state_field(q, v)
            else:
                s = self.robot._snapshot(q, v, M, h, J6, J6dot, oMf)
                g, g_dot = spec.null.field(s, spec.singularity.split(s))
            buf.x_null[:n] = as_array(g, (n,), "null field g")
            buf.x_null[n:] = as_array(g_dot, (n,), "null field rate g_dot")

    def _rejection(self, status, t, q, v, f, J6, oMf) -> KdgcError:
        """The error of a step the compiled step rejected (the numpy reference raises the
        same types for the same input)."""
        spec, info = self._spec, self._buf.info
        if status in _NONFINITE:
            name = _NONFINITE[status]
            x = {"t": np.array([t]), "q": q, "v": v, "f": f}[name]
            return NonFiniteError(name, np.flatnonzero(~np.isfinite(x)).tolist())
        if status == L.SINGULAR:
            return spec.singularity.singular(info[L.O_SMIN], info[L.O_SMAX])
        if status == L.BAD_T_ORDER:
            return numpy_step.time_order_error(t, float(self._buf.obs[L.SOB_CLOCK_T]))
        try:
            if status == L.BAD_SURFACE:
                d = spec.d
                task_split_at(spec.surface, spec.m, oMf.translation[:d].copy(),
                              (J6[:d] @ v))
                return SurfaceMismatch("the surface's split is undefined at the tip position "
                                       f"{oMf.translation[:d].tolist()}; move the tip")
            if status == L.BAD_REF:
                R = oMf.rotation
                numpy_step.position_reference(spec, t, R if spec.pose else None)
                if spec.force is not None:
                    numpy_step.force_reference(spec, t)
                return NonFiniteError("reference", [])
        except KdgcError as exc:
            return exc
        R_hold = numpy_step.held_rotation(self._buf, oMf.rotation) if spec.pose else None
        bits = int(info[L.O_DETAIL])  # the non-finite entries of τ, as a bit mask
        return numpy_step.nonfinite_torque(spec, t, R_hold,
                                           [i for i in range(spec.n) if bits >> i & 1])

    def _records(self):
        """(spec, record view, record layout) for the simulator, or None."""
        b = self._buf
        return (b.spec, b.record, b.record_at) if b.spec.diagnostics else None


def _data_views(model, data, fid):
    """(data.M, data.nle, R_tip, p_tip) as arrays over the data's own memory, or None if
    this Pinocchio does not keep crba's M, nonLinearEffects' h and the tip placement
    there (checked on one pass, so the compiled step never reads stale terms)."""
    views = (data.M, data.nle, data.oMf[fid].rotation, data.oMf[fid].translation)
    q = pin.randomConfiguration(model) if np.all(np.isfinite(model.upperPositionLimit)) \
        else pin.neutral(model)
    v = np.linspace(0.1, 0.4, model.nv)
    _jjtv(model, data, q, v)
    M, h = _crba(model, data, q), _nle(model, data, q, v)
    oMf = _ufp(model, data, fid)
    ok = (all(not x.flags.owndata for x in views) and views[0].flags.f_contiguous
          and views[2].flags.f_contiguous and np.array_equal(views[0], M)
          and np.array_equal(views[0], views[0].T) and np.array_equal(views[1], h)
          and np.array_equal(views[2], oMf.rotation) and np.array_equal(views[3], oMf.translation))
    return views if ok else None


def _estimate(value, cls, name: str, form: str, none_means: str, number_hint: str,
              dt: float):
    """The validated ``tangential`` or ``normal`` argument of the hybrid controller: None,
    or an instance of the estimate class ``cls`` whose cutoff is below the Nyquist
    frequency of dt (``number_hint`` formats a number given instead: ``{}`` is the value)."""
    if value is None:
        return None
    if not isinstance(value, cls):
        hint = ""
        if isinstance(value, int | float | np.number) and not isinstance(value, bool):
            hint = number_hint.format(repr(value))
        raise ConfigurationError(f"{name} must be a kdgc.{form} or None ({none_means}), got "
                                 f"{value!r}{hint}")
    value.alpha(dt)  # the cutoff is below the Nyquist frequency of dt
    return value


def _tangential(tangential, dt: float) -> TangentialEstimate | None:
    """The validated ``tangential`` argument of the hybrid controller."""
    return _estimate(tangential, TangentialEstimate, "tangential",
                     "TangentialEstimate(cutoff=f_c [Hz], observer=True or False)",
                     "the measured tangential force fed through, the paper's law",
                     " (a cutoff alone: kdgc.TangentialEstimate(cutoff={}, observer=False) "
                     "is the low-pass on the sensor alone)", dt)


def _normal(normal, dt: float) -> NormalEstimate | None:
    """The validated ``normal`` argument of the hybrid controller."""
    return _estimate(normal, NormalEstimate, "normal", "NormalEstimate(cutoff=f_c [Hz])",
                     "the force loop reads the measured force, the paper's law",
                     " (a cutoff: kdgc.NormalEstimate(cutoff={}))", dt)


def _task(task, robot, surface, given: dict):
    """The validated ``task`` argument of a controller and the surface it runs on: a
    :class:`SurfaceTask` on a 3-D position task, without the references it gives."""
    if not isinstance(task, SurfaceTask):
        raise ConfigurationError(f"task must be a kdgc.SurfaceTask or None, got "
                                 f"{type(task).__name__}")
    robot = require_robot(robot)
    if robot.task not in ("position", "pose"):
        raise ConfigurationError(
            f"a SurfaceTask needs a robot loaded with task 'position' or 'pose' (the pattern "
            f"is on a surface in 3-D), got task {robot.task!r}")
    for name, value in given.items():
        if value is not None:
            raise ConfigurationError(
                f"give either task= or {name}=: the SurfaceTask gives the controller its "
                f"{name.replace('_', ' ')} (its approach: kdgc.Approach); drop {name}=")
    if surface is None:
        return task.surface
    if surface is not task.surface:
        raise ConfigurationError(
            "the controller's surface is not the SurfaceTask's: the task's pattern is drawn on "
            "task.surface; give HybridController(robot, task.surface, task=task) (or "
            "surface=None)")
    return surface


def _flag(x, name: str) -> bool:
    if not isinstance(x, bool | np.bool_):
        raise ConfigurationError(f"{name} must be True or False, got {x!r}")
    return bool(x)


class HybridController(_KDGCController):
    """Hybrid position/force control on the KDGC model (eqs. 22-23, 36-38).

    Closed loop (assumptions 19-21): r̈_P = u_P, f_F = u_F, q̈_null = u_null.

    Args:
        robot: the arm.
        surface: the constraint surface (None: free space, all motion-controlled).
        gains: :class:`HybridGains`.
        position: position reference p_d(t) (m,) [m]; for "pose" a reference
            returning (pin.SE3, twist (6,), acceleration (6,)), or a position
            reference (3,) (the start orientation is then held).
        force: desired force the robot applies, f_d(t): (m,) in task
            coordinates or (k,) along E_F [N]; None = no force.
        null: null objective (:class:`Manipulability`, :class:`JointPosture`) or
            None for q̇_null,d = 0.
        dt: control period [s]; the integrators sum at this rate.
        diagnostics: record per-step diagnostics (default): ``self.diagnostics``
            after each step, every key documented in :mod:`kdgc.control.diagnostics`.
        use_Edot: keep the Ė_P, Ė_F terms (default). False drops them, as if the
            surface were flat: an ablation that shows they matter on curved surfaces.
        singularity: "raise" (default), "damped" or a :class:`SingularityPolicy`.
        torque_limit: None (default), "urdf" (the URDF effort limits) or limits
            (n,) [N m]: τ is clipped, ``diagnostics["saturated"]`` counts joints.
        force_filter: cutoff [Hz] of a first-order low-pass on the measured
            force, or None (default). It filters the force loop's feedback too, and
            can destabilise it (kdgc.control.stability models it).
        tangential: how the law estimates the tangential force f̂_P [N] (m,), world/task
            axes, that it feeds forward, f_c = E_FE_Fᵀu_F + f̂_P, so that friction along
            the surface is rejected: a :class:`TangentialEstimate`, default
            :data:`TANGENTIAL` (the observer fused with the sensor below 0.02 Hz), or
            None: the measured E_PE_Pᵀf itself (the paper's law, which feeds the
            sensor's noise into the motion). The observer is the force the robot
            applied over the last period from the model, f_obs = J⁺ᵀ(τ_prev − h̄ −
            M̄ Δv/Δt) [N] (τ_prev [N m]: the torque this controller returned at its
            previous call, after saturation; M̄ [kg m²], h̄ [N m]: trapezoid averages
            over the period; Δv [rad/s], Δt [s]; J⁺ the law's, damped near
            singularities), predicted half a period ahead, 2 f_obs,k − f_obs,k−1; the
            force sensor corrects its bias below the cutoff f_c [Hz] (complementary
            fusion, a first-order low-pass on the E_P components, kept in world/task
            axes and re-projected on the current E_P every step). On the first call
            after construction or ``reset()``, and whenever the call is not one period
            after the previous one (Δt outside [dt/2, 2 dt]), that step uses the sensor
            alone (E_PE_Pᵀf) and the observer restarts. In free space
            (``surface=None``) the measured force is fed through whatever the setting
            (there is no friction to reject). It needs a model of the
            dynamics: every unmodelled tangential torque (joint friction, a payload)
            is in f_obs until the sensor has corrected it (time constant 1/(2π f_c) ≈
            8 s); with perfect sensing it is not bit-for-bit the paper's law, only
            close (docs/conventions.md §2.12). ``TangentialEstimate(f_c,
            observer=False)`` is a low-pass on the sensor alone. Either estimate is kept in
            the friction cone of the measured normal force (‖f̂_P‖ ≤ μ_max‖E_Fᵀf‖,
            ``TangentialEstimate.mu_max``), and while the arm does not move as commanded
            (the stuck-arm detector, docs/conventions.md §2.14) the observer's estimate is
            replaced by the sensor's. The force loop (E_F),
            its integral, ``force_filter`` and ``contact_loss`` are untouched.
            ``f_tangential`` is the estimate of the last step.
        normal: how the force loop reads the normal force f̂_F [N] (along E_F, world/task
            axes): None (default), the measured force (the paper's law), or a
            :class:`NormalEstimate`: the same observer fused with the sensor below its
            cutoff (1 Hz by default), which keeps the sensor's noise out of the force the
            robot applies (Panda table, ForceSensor(noise_std=0.5 N): the true force's
            error 0.47-0.53 N RMS with the sensor, 0.021-0.040 N with the estimate; its
            end error 0.03-0.92 N against at most 0.015 N) but passes the
            model's errors into the force loop with the gain K_F (an unmodelled tip mass
            δm acts as a negative mass K_F δm along E_F; docs/conventions.md §2.13). The
            estimate is kept within ±``NormalEstimate.band`` [N] of the measured force
            (§2.14). The force integral, the contact-loss test and ``diagnostics["f_F"]``
            read f̂_F.
        contact_loss: a :class:`ContactLoss` policy (anti-windup and bounded
            approach velocity when the tip leaves the surface), or None
            (default: the paper's law, unchanged).
        task: a :class:`kdgc.SurfaceTask` (docs/surface_tasks.md): it gives the position,
            orientation and force references, the contact-loss policy (its
            :class:`kdgc.Approach`) and the phase (``diagnostics["phase"]``,
            ``task_state``), evaluated by the step itself (natively in the compiled step);
            then ``position``, ``force`` and ``contact_loss`` are not given and become
            the task's nominal references (as if the contact were made at t = 0, what the
            stability model judges). ``surface`` is the task's (or None).
        backend: "auto" (default) or "numba": the compiled step
            (:mod:`kdgc.control._compiled`), whatever the other settings; "numpy": the numpy
            reference (:mod:`kdgc.control.numpy_step`, the same τ to 1e-10), also used where
            numba cannot be imported. ``step_path`` tells which one runs.
        friction: None (default), "urdf" or a :class:`~kdgc.JointFriction`: compensate the
            joints' Coulomb friction F_c [N m] in the law's model of the passive torques,
            h + D v + F_c tanh(v / v_s) (docs/conventions.md §2.15). Off by default: it
            is for an arm whose joints have that friction (MuJoCo simulates the URDF's;
            kdgc's own engine does not).
    """

    def __init__(self, robot, surface=None, gains: HybridGains | None = None, position=None,
                 force=None, null=None, dt: float = 1e-3, diagnostics: bool = True,
                 use_Edot: bool = True, singularity=None, torque_limit=None,
                 force_filter=None, contact_loss: ContactLoss | None = None,
                 backend: str = "auto", tangential=TANGENTIAL, normal=None, friction=None,
                 task=None):
        self.gains = gains or HybridGains()
        if not isinstance(self.gains, HybridGains):
            raise ConfigurationError("gains must be a kdgc.HybridGains")
        self.task = task
        if task is not None:
            surface = _task(task, robot, surface, {"position": position, "force": force,
                                                   "contact_loss": contact_loss})
            position = task.nominal_position(require_robot(robot).task == "pose")
            force, contact_loss = task.nominal_force(), task.approach.policy
        if position is None:
            raise ConfigurationError("HybridController needs a position reference")
        if force is not None and not callable(force):
            raise ConfigurationError("force must be a reference t -> (value, d/dt, d2/dt2)")
        if force is not None and surface is None:
            raise ConfigurationError("a force reference needs a constraint surface: without one "
                                     "there is no force-controlled direction")
        self.force = force
        if contact_loss is not None and not isinstance(contact_loss, ContactLoss):
            raise ConfigurationError("contact_loss must be a kdgc.ContactLoss or None")
        if contact_loss is None and isinstance(surface, UnknownSurface):
            # an unknown surface: approach along the guess until the first contact
            contact_loss = ContactLoss(threshold=surface.threshold,
                                       approach_speed=UNKNOWN_APPROACH_SPEED,
                                       ramp=UNKNOWN_RAMP)
        self.contact_loss = contact_loss
        super().__init__(robot, surface, position, null, dt, diagnostics, use_Edot,
                         singularity, torque_limit, force_filter, backend, tangential, normal,
                         friction)

    law, gains_attribute = "hybrid", "gains"


class ImpedanceController(_KDGCController):
    """Impedance control on the KDGC model (eqs. 31-33).

    Closed loop: the decoupled target impedances (28)-(30),
    f_P = M_P ë_P + D_P ė_P + K_P e_P, f_F = M_F ë_F + D_F ė_F + K_F e_F,
    0 = D_n ë_null + K_n ė_null.

    Args:
        robot, surface, null, dt, diagnostics, use_Edot, singularity, torque_limit,
            force_filter, backend, friction: as for :class:`HybridController`.
        params: :class:`ImpedanceParams`.
        position: the *virtual* trajectory p_v(t) (m,) [m] (or a pose
            reference), which sets both the motion- and force-controlled
            directions; pushing it into the surface by δ gives a force of
            about K_F·K_env/(K_F + K_env)·δ at rest.
        task: a :class:`kdgc.SurfaceTask`: the virtual trajectory from it (approach along
            the normal at the approach's speed, the virtual point pressed δ = F/K_F below
            the surface from the first contact, the pattern, the retract;
            docs/surface_tasks.md); ``position`` is then not given.
    """

    def __init__(self, robot, surface=None, params: ImpedanceParams | None = None,
                 position=None, null=None, dt: float = 1e-3, diagnostics: bool = True,
                 use_Edot: bool = True, singularity=None, torque_limit=None,
                 force_filter=None, backend: str = "auto", friction=None, task=None):
        self.params = params or ImpedanceParams()
        if not isinstance(self.params, ImpedanceParams):
            raise ConfigurationError("params must be a kdgc.ImpedanceParams")
        self.task = task
        if task is not None:
            surface = _task(task, robot, surface, {"position": position})
            position = task.nominal_position(require_robot(robot).task == "pose")
        if position is None:
            raise ConfigurationError("ImpedanceController needs a (virtual) position reference")
        super().__init__(robot, surface, position, null, dt, diagnostics, use_Edot,
                         singularity, torque_limit, force_filter, backend, friction=friction)

    law, gains_attribute = "impedance", "params"


class OSCHybridController(_KDGCController):
    """The classical operational-space hybrid position/force law (Khatib 1987), the
    baseline the KDGC laws are compared against (:func:`kdgc.control.laws.osc_torque`):

        τ = JᵀΛ(Ω a* − J̇q̇) + JᵀΩ̃ u_F + (I − JᵀJ̄ᵀ) M a0 + h,   Λ = (J M⁻¹ Jᵀ)⁻¹,

    with the selection Ω = E_PE_Pᵀ of the motion and Ω̃ = E_FE_Fᵀ of the force directions
    from the surface normal at the tip, the dynamically consistent inverse J̄ = M⁻¹JᵀΛ and
    null projector I − J̄J, the motion loop a* = p̈_d + K_P e + D_P ė + I_P ∫e, the force loop
    u_F = f_d + K_F(f_d − f) + I_F ∫(f_d − f) − D_v ṗ and the null loop a0 = ġ + K_n(g − q̇)
    + I_n ∫P_null(g − q̇), with q̇_null,d = Nᵀg from the same null objectives.

    What it lacks against :class:`HybridController`, by design: no Ė terms (the surface is
    taken as flat at the tip), no tangential force fed through (friction is not rejected),
    and Λ couples the motion command into the force directions (the force loop's integral
    absorbs it). There is no damped mode (``singularity="damped"``) and no force estimate
    or contact-loss policy: the law as the textbooks state it.

    Args:
        robot, surface, position, force, null, dt, diagnostics, torque_limit,
            force_filter, backend, friction: as for :class:`HybridController`.
        gains: :class:`OSCGains` (the meaning and defaults of :class:`HybridGains`).
        singularity: "raise" (default) or a :class:`SingularityPolicy` in that mode.
    """

    def __init__(self, robot, surface=None, gains: OSCGains | None = None, position=None,
                 force=None, null=None, dt: float = 1e-3, diagnostics: bool = True,
                 singularity=None, torque_limit=None, force_filter=None,
                 backend: str = "auto", friction=None):
        self.gains = gains or OSCGains()
        if not isinstance(self.gains, OSCGains):
            raise ConfigurationError(f"gains must be a kdgc.OSCGains (the meaning and defaults "
                                     f"of kdgc.HybridGains), got {type(self.gains).__name__}")
        if position is None:
            raise ConfigurationError("OSCHybridController needs a position reference")
        if force is not None and not callable(force):
            raise ConfigurationError("force must be a reference t -> (value, d/dt, d2/dt2)")
        if force is not None and surface is None:
            raise ConfigurationError("a force reference needs a constraint surface: without one "
                                     "there is no force-controlled direction")
        mode = getattr(singularity, "mode", singularity)
        if mode == "damped":
            raise ConfigurationError(
                "the operational-space law has no damped mode (Λ = (J M⁻¹ Jᵀ)⁻¹ is exact or "
                "undefined); use singularity='raise', or the KDGC HybridController for "
                "singularity='damped'")
        self.force = force
        self.contact_loss = None
        self.task = None
        super().__init__(robot, surface, position, null, dt, diagnostics, False,
                         singularity, torque_limit, force_filter, backend, friction=friction)

    law, gains_attribute = "osc", "gains"

