"""The hybrid position/force and impedance controllers (paper eqs. 22-23,
36-38 and 31-33) for any robot, task kind and constraint surface.

A controller is called once per control period as ``tau = ctrl(t, q, v, f)``
with f the force the robot applies on the environment in task coordinates
(m,) [N; N m]. It validates its input; a rejected call raises a
:class:`kdgc.KdgcError` and leaves its state (integrators, null basis) as it was.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin

from . import _np_kernels
from ._checks import as_array, as_scalar
from .decomposition import NullBasisContinuation, _split
from .errors import ConfigurationError, KdgcError, NonFiniteError, SingularConfiguration
from .fast import kernels, resolve_backend
from .gains import HybridGains, ImpedanceParams
from .laws import hybrid_torque, impedance_torque
from .model import task_split, task_split_at
from .null_space import NullObjective, ZeroNullVelocity, kernel_null_mode
from .plan import build_plan
from .policies import ContactLoss, LowPass, SingularityPolicy, torque_limits
from .references import evaluate, evaluate_pose
from .robot import LWA, Snapshot, require_robot
from .surfaces import Surface

_EMPTY = np.zeros(0)
_F64 = np.dtype(np.float64)
_INF = float("inf")
# Pinocchio's per-step calls, bound once for the compiled step
_jjtv, _crba, _nle = pin.computeJointJacobiansTimeVariation, pin.crba, pin.nonLinearEffects
_ufp, _gfj = pin.updateFramePlacement, pin.getFrameJacobian
_gfjtv = pin.getFrameJacobianTimeVariation
_log3 = pin.log3


_FIXED = frozenset(("robot", "surface", "position", "force", "null", "dt", "contact_loss",
                    "singularity", "torque_limit", "force_filter", "backend", "use_Edot",
                    "record_diagnostics"))


class _KDGCController:
    """What both laws share: input checks, the model pass, references, diagnostics."""

    #: attribute that may be replaced on a built controller (the gains), with its type
    _TUNABLE: tuple = ()

    def __setattr__(self, name, value):
        if self.__dict__.get("_ready", False):
            if name in _FIXED:
                raise ConfigurationError(
                    f"{type(self).__name__}.{name} is fixed at construction (the compiled step "
                    f"and caches are built from it); build a new controller")
            if self._TUNABLE and name == self._TUNABLE[0]:
                if not isinstance(value, self._TUNABLE[1]):
                    raise ConfigurationError(f"{name} must be a kdgc.{self._TUNABLE[1].__name__}")
                super().__setattr__(name, value)
                self._retune()
                return
        super().__setattr__(name, value)

    def _retune(self) -> None:
        """Rebuild what is derived from the gains, keeping the controller's state."""
        self._pack_gains()
        if self._plan is not None:
            state, out = self._plan.S.copy(), self._plan.out.copy()
            self._build_plan()
            self._plan.S[:], self._plan.out[:] = state, out
            self.z_P, self.z_F, self.z_n = self._plan.integrators()

    def _pack_gains(self) -> None:
        """Gains as the flat vector the kernels read."""

    def _check_references(self) -> None:
        """Evaluate the references once at t = 0 so a wrong shape fails at construction."""
        robot = self.robot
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
        except KdgcError:
            raise
        except Exception as exc:  # a user callable failing in its own way
            raise ConfigurationError(f"a reference raised {type(exc).__name__}: {exc} "
                                     "when evaluated at t = 0 s") from exc

    def _build_plan(self) -> None:
        robot = self.robot
        self._plan = build_plan(self)
        if self._plan is not None:
            self._plan_ctx = ((robot.nq,), (robot.nv,), (robot.task_dim,), robot.model,
                              robot.data, robot.tip_id, self._plan.out[:robot.nv],
                              kernels().plan_step, self._plan.B, self._plan.I)

    def __init__(self, robot, surface, position, null, dt, diagnostics=True, use_Edot=True,
                 singularity=None, torque_limit=None, force_filter=None, backend="auto"):
        self.use_Edot = bool(use_Edot)
        if singularity is None:
            singularity = SingularityPolicy()
        elif isinstance(singularity, str):
            singularity = SingularityPolicy(mode=singularity)
        if not isinstance(singularity, SingularityPolicy):
            raise ConfigurationError("singularity must be 'raise', 'damped' or a "
                                     "kdgc.SingularityPolicy")
        self.singularity = singularity
        self.robot = require_robot(robot)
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
        self.record_diagnostics = bool(diagnostics)
        self.torque_limit = torque_limits(robot, torque_limit)
        self.force_filter = None if force_filter is None else LowPass(force_filter, self.dt)
        self.continuation = NullBasisContinuation()
        self._rows = np.asarray(robot.rows, dtype=np.int64)
        self._shapes = ((robot.nq,), (robot.nv,), (robot.task_dim,))
        self.backend = resolve_backend(backend)
        mode = kernel_null_mode(self.null, robot.q0, robot.nv)
        kernel_ok = mode is not None
        self._null_mode = 0 if mode is None else mode
        if self.backend == "numba" and not kernel_ok:
            self.backend = "numpy"  # the objective needs the numpy kinematics
        # the per-step kernels: compiled, or their numpy counterparts when no per-step
        # diagnostics are recorded (with diagnostics the reference step is as fast)
        if self.backend == "numba":
            self._K = kernels()
        else:
            self._K = _np_kernels if kernel_ok and not self.record_diagnostics else None
        # numpy kernels take None for Ė = 0 (flat surface, free space, or the ablation)
        self._no_Edot = self.backend == "numpy" and (surface is None or surface.flat
                                                     or not self.use_Edot)
        # without diagnostics a flat surface's split is built once (its φ is not needed)
        self._split_const = None
        if not self.record_diagnostics and (surface is None or surface.flat):
            d, m = robot.position_dim, robot.task_dim
            ts = task_split_at(surface, m, np.zeros(d), None)
            self._split_const = replace(
                ts, phi=np.full(ts.k, np.nan),
                E_P_dot=None if self._no_Edot else ts.E_P_dot,
                E_F_dot=None if self._no_Edot else ts.E_F_dot)
        pol = singularity  # (mode, threshold, blend, max_factor) as the kernels take them
        self._sing = (1 if pol.mode == "damped" else 0, pol.threshold, pol.damping.blend,
                      pol.damping.max_factor)
        all_in = np.ones(0 if surface is None else surface.k, dtype=bool)
        all_in.flags.writeable = False  # shared by every step (it becomes self.in_contact)
        self._no_contact_split = (all_in, None)
        self._check_references()
        self._pack_gains()
        self._plan = None
        if self.backend == "numba" and not self.record_diagnostics:
            self._build_plan()
        self.reset()
        self._ready = True

    # ----------------------------------------------------------------- state
    def reset(self) -> None:
        """Clear integrators, the continued null basis and the held orientation."""
        m, n = self.robot.task_dim, self.robot.nv
        self.z_P = np.zeros(m)
        self.z_F = np.zeros(m)
        self.z_n = np.zeros(n)
        self.R_hold = None
        self.f_filtered = None
        self.in_contact = None
        self.continuation.reset()
        self.diagnostics: dict = {}
        pl = getattr(self, "_plan", None)
        if pl is not None:  # the compiled step keeps its state in the plan: views of it
            pl.reset()
            self.z_P, self.z_F, self.z_n = pl.integrators()

    # ------------------------------------------------- state kept by the compiled step
    @property
    def R_hold(self) -> np.ndarray | None:
        """The orientation (3, 3) held for a position-only reference on the "pose"
        task: the tip's at the first accepted step (None before, and for references
        that give the orientation)."""
        pl = self._plan
        return self.__dict__.get("_R_hold") if pl is None else pl.held_rotation()

    @R_hold.setter
    def R_hold(self, value):
        self.__dict__["_R_hold"] = value

    @property
    def f_filtered(self) -> np.ndarray | None:
        """The low-pass filtered force (m,) [N] of the last accepted step (None
        without a force filter or before the first step)."""
        pl = self._plan
        return self.__dict__.get("_f_filtered") if pl is None else pl.filtered_force()

    @f_filtered.setter
    def f_filtered(self, value):
        self.__dict__["_f_filtered"] = value

    @property
    def in_contact(self) -> np.ndarray | None:
        """Hybrid law: which force directions (k,) the last accepted step treated as in
        contact (all of them without a :class:`ContactLoss` policy); None before the
        first step and for the impedance law."""
        pl = self._plan
        return self.__dict__.get("_in_contact") if pl is None else pl.contact_mask()

    @in_contact.setter
    def in_contact(self, value):
        self.__dict__["_in_contact"] = value

    @property
    def compiled_step(self) -> bool:
        """Whether the whole step after the Pinocchio pass is one compiled call."""
        return self._plan is not None

    @property
    def step_path(self) -> str:
        """How a step runs: ``"compiled"`` (one numba call after the Pinocchio pass),
        ``"kernels"`` (per-step kernels, compiled or numpy, with Python glue) or
        ``"reference"`` (the numpy reference on a Snapshot and a JointSplit: the numpy
        backend with diagnostics, or a null objective that needs the full kinematics).
        All give the same τ (to 1e-10)."""
        if self._plan is not None:
            return "compiled"
        return "kernels" if self._K is not None else "reference"

    def _call_plan(self, t, q, v, f):
        """The compiled step (numba backend, no diagnostics, compiled references)."""
        sq, sv, sf, model, data, fid, tau_view, step, B, Iv = self._plan_ctx
        if not (type(q) is np.ndarray and q.shape == sq and q.dtype == _F64):
            q = as_array(q, sq, "q")
        if not (type(v) is np.ndarray and v.shape == sv and v.dtype == _F64):
            v = as_array(v, sv, "v")
        if not (type(f) is np.ndarray and f.shape == sf and f.dtype == _F64):
            f = as_array(f, sf, "f")
        if type(t) is not float:
            t = as_scalar(t, "t")
        _jjtv(model, data, q, v)
        M = _crba(model, data, q)
        h = _nle(model, data, q, v)
        oMf = _ufp(model, data, fid)
        status = step(t, q, v, f, M, h, _gfj(model, data, fid, LWA),
                      _gfjtv(model, data, fid, LWA), oMf.homogeneous, Iv, B)
        if status:
            self._plan_error(status, t, q, v, f)
        return tau_view.copy()

    def _plan_error(self, status, t, q, v, f):
        """Raise the error the numpy path raises for the same input."""
        K = kernels()
        for code, name, x in ((K.BAD_T, "t", np.array([t])), (K.BAD_Q, "q", q),
                              (K.BAD_V, "v", v), (K.BAD_F, "f", f)):
            if status == code:
                raise NonFiniteError(name, np.flatnonzero(~np.isfinite(x)).tolist())
        n = self.robot.nv
        if status == K.SINGULAR:
            self._kernel_info(np.array([self._plan.out[n + 1], self._plan.out[n + 2], 0.0, 1.0]))
        if status == K.BAD_REF:
            self._reference(t, np.zeros(self.robot.position_dim), np.eye(3))
            if getattr(self, "force", None) is not None:
                evaluate(self.force, t, None, "force reference")
            raise NonFiniteError("reference", [])
        raise NonFiniteError("tau (controller output)", [])

    # ----------------------------------------------------------------- steps
    def _check_inputs(self, t, q, v, f):
        sq, sv, sf = self._shapes
        if (type(q) is np.ndarray and type(v) is np.ndarray and type(f) is np.ndarray
                and q.shape == sq and v.shape == sv and f.shape == sf and q.dtype == _F64
                and v.dtype == _F64 and f.dtype == _F64 and type(t) is float
                and q.dot(q) + v.dot(v) + f.dot(f) + t * t < _INF):
            return t, q, v, f  # well-formed and finite (x·x is NaN or inf otherwise)
        t = as_scalar(t, "t")
        q, v = self.robot.check_state(q, v)
        f = as_array(f, sf, "f")
        return t, q, v, f

    def _filter(self, f):
        """Measured force after the optional low-pass filter (state committed later)."""
        if self.force_filter is None:
            return f
        return self.force_filter.step(self.f_filtered, f)

    def _decompose(self, s):
        pol = self.singularity
        if pol.mode == "damped":
            return _split(s.J, s.Jdot, False, 0.0, pol.damping)
        try:
            return _split(s.J, s.Jdot, False, pol.threshold, None)
        except SingularConfiguration as exc:
            raise SingularConfiguration(
                exc.sigma_min, exc.sigma_max, "J",
                hint=f"sigma_min/sigma_max is below the controller's threshold "
                     f"{pol.threshold:g}; move away from the singular configuration or build "
                     "the controller with singularity='damped'") from exc

    def _saturate(self, tau):
        if self.torque_limit is None:
            return tau, 0
        sat = np.abs(tau) > self.torque_limit
        if not sat.any():
            return tau, 0
        return np.clip(tau, -self.torque_limit, self.torque_limit), int(sat.sum())

    def _prepare(self, t, q, v):
        """Model pass, splits, reference errors and null field at one step."""
        robot = self.robot
        s = robot._compute(q, v)
        js = self._decompose(s)
        ts = task_split(self.surface, s)
        if not self.use_Edot:  # ablation: pretend the surface is flat (Ė = 0)
            ts = replace(ts, E_P_dot=np.zeros_like(ts.E_P_dot), E_F_dot=np.zeros_like(ts.E_F_dot))
        e, pd_ref, a_ff, p_d, R_hold = self._reference(t, s.p, s.R)
        g, g_dot = self.null.field(s, js)
        return s, js, ts, e, pd_ref - s.pdot, a_ff, p_d, g, g_dot, R_hold

    def _reference(self, t, p, R):
        """(e = p_d − p, ṗ_d, p̈_d, p_d, held rotation) in task coordinates."""
        if self.robot.task == "pose":
            R_hold = self.R_hold if self.R_hold is not None else R.copy()
            p_d, R_d, twist_d, acc_d = evaluate_pose(self.position, t, R_hold)
            e = np.concatenate((p_d - p, _log3(R_d.dot(R.T))))
            # held only if the reference gave no orientation (evaluate_pose used R_hold)
            return e, twist_d, acc_d, p_d, R_hold if R_d is R_hold else None
        p_d, pd_d, a_ff = evaluate(self.position, t, (self.robot.task_dim,),
                                   "position reference")
        return p_d - p, pd_d, a_ff, p_d, None

    def _fast_prepare(self, t, q, v):
        """The fast path's model pass, split and references (no Snapshot, no SVD)."""
        robot = self.robot
        M, h, J6, J6dot, oMf = robot._kinematics(q, v)
        d = robot.position_dim
        p = oMf.translation[:d].copy()
        R = oMf.rotation
        surf = self.surface
        if self._split_const is not None:  # E_P, E_F constant, Ė = 0, φ not needed
            ts = self._split_const
        else:
            pdot_pos = None if surf is None or surf.flat else J6[:d].dot(v)
            ts = task_split_at(surf, robot.task_dim, p, pdot_pos)
            if not self.use_Edot:  # ablation: pretend the surface is flat (Ė = 0)
                ts = (replace(ts, E_P_dot=None, E_F_dot=None) if self._no_Edot else
                      replace(ts, E_P_dot=np.zeros_like(ts.E_P_dot),
                              E_F_dot=np.zeros_like(ts.E_F_dot)))
        e, pd_ref, a_ff, p_d, R_hold = self._reference(t, p, R)
        if self._null_mode == 0:
            g_in, gdot_in = self.null.state_field(q, v)
        else:
            g_in = gdot_in = _EMPTY
        return M, h, J6, J6dot, p, R, ts, e, pd_ref, a_ff, p_d, R_hold, g_in, gdot_in

    def _kernel_info(self, info):
        if info[3] != 0.0:
            if self.singularity.mode == "damped":  # only J = 0 is singular when damped
                raise SingularConfiguration(info[0], info[1], "J")
            raise SingularConfiguration(
                info[0], info[1], "J",
                hint=f"sigma_min/sigma_max is below the controller's threshold "
                     f"{self.singularity.threshold:g}; move away from the singular configuration "
                     "or build the controller with singularity='damped'")

    def _fast_snapshot(self, q, v, M, h, J6, J6dot, p, R):
        """A Snapshot from the fast path's arrays (only built for diagnostics)."""
        rows = self._rows
        J = J6[rows]
        return Snapshot(q=q, v=v, M=M.copy(), h=h.copy(), J=J, Jdot=J6dot[rows], p=p,
                        pdot=J @ v, R=R.copy(), J6=J6, J6dot=J6dot, task=self.robot.task,
                        p3=self.robot.data.oMf[self.robot.tip_id].translation.copy())

    def _finish(self, tau, s, js, ts, e, f, g, R_hold, extra):
        """Check and saturate τ, commit the state shared by both laws, record diagnostics."""
        if not (tau.dot(tau) < _INF or np.all(np.isfinite(tau))):
            raise NonFiniteError("tau (controller output)", np.flatnonzero(~np.isfinite(tau)))
        tau_cmd = tau
        tau, n_sat = self._saturate(tau)
        if self.force_filter is not None:
            self.f_filtered = f
        if R_hold is not None and self.R_hold is None:
            self.R_hold = R_hold
        if self.record_diagnostics:
            N = self.continuation.align(js.N)
            self.continuation.commit(N)
            A = np.hstack([s.M @ (js.J_pinv @ ts.E_P), s.J.T @ ts.E_F, s.M @ N])
            svA = np.linalg.svd(A, compute_uv=False)
            d = self.robot.position_dim
            eP_pos = ts.E_P[:d] @ (ts.E_P[:d].T @ e[:d])
            qn, qn_d = N.T @ s.v, N.T @ g
            self.diagnostics = {
                "e_P": ts.E_P.T @ e,
                "tangent_err": float(np.linalg.norm(eP_pos)),
                "f_F": ts.E_F.T @ f,
                "phi": ts.phi.copy(),
                "qdot_null": qn,
                "qdot_null_d": qn_d,
                "null_err": float(np.linalg.norm(js.P_null @ (g - s.v))),
                "sigma_min": float(js.singular_values[-1]),
                "cond_J": js.condition,
                "cond_A": float(svA[0] / svA[-1]) if svA[-1] > 0 else float("inf"),
                "damping": js.damping,
                "damped": float(js.damping > 0.0),
                "saturated": float(n_sat),
                "tau_cmd_max": float(np.abs(tau_cmd).max()),
                **extra,
            }
        return tau

    def __call__(self, t, q, v, f):
        """Joint torque τ (n,) [N m] at time t [s], state (q, v), measured force f (m,) [N]."""
        if self._plan is not None:
            return self._call_plan(t, q, v, f)
        t, q, v, f = self._check_inputs(t, q, v, f)
        if self._K is not None:
            return self._call_fast(t, q, v, f)
        return self._call_numpy(t, q, v, f)

    def _call_numpy(self, t, q, v, f):
        raise NotImplementedError

    def _call_fast(self, t, q, v, f):
        raise NotImplementedError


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
        diagnostics: record per-step diagnostics in ``self.diagnostics``.
        use_Edot: keep the Ė_P, Ė_F terms (default). False drops them, as if the
            surface were flat: an ablation that shows they matter on curved surfaces.
        singularity: "raise" (default), "damped" or a :class:`SingularityPolicy`.
        torque_limit: None (default), "urdf" (the URDF effort limits) or limits
            (n,) [N m]: τ is clipped, ``diagnostics["saturated"]`` counts joints.
        force_filter: cutoff [Hz] of a first-order low-pass on the measured
            force, or None (default).
        contact_loss: a :class:`ContactLoss` policy (anti-windup and bounded
            approach velocity when the tip leaves the surface), or None
            (default: the paper's law, unchanged).
        backend: "auto" (compiled kernels when numba is installed), "numpy" (the
            laws of :mod:`kdgc.laws`: the reference step with diagnostics, the numpy
            kernels without) or "numba"; ``step_path`` tells which one runs.
    """

    def __init__(self, robot, surface=None, gains: HybridGains | None = None, position=None,
                 force=None, null=None, dt: float = 1e-3, diagnostics: bool = True,
                 use_Edot: bool = True, singularity=None, torque_limit=None,
                 force_filter=None, contact_loss: ContactLoss | None = None,
                 backend: str = "auto"):
        self.gains = gains or HybridGains()
        if not isinstance(self.gains, HybridGains):
            raise ConfigurationError("gains must be a kdgc.HybridGains")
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
        self.contact_loss = contact_loss
        super().__init__(robot, surface, position, null, dt, diagnostics, use_Edot,
                         singularity, torque_limit, force_filter, backend)

    _TUNABLE = ("gains", HybridGains)

    def _pack_gains(self):
        G, cl = self.gains, self.contact_loss
        self._gain_vec = np.array([G.K_P, G.D_P, G.I_P, G.K_F, G.I_F, G.K_n, G.I_n, G.D_v,
                                   0.0 if cl is None else cl.approach_speed,
                                   0.0 if cl is None else cl.gain])

    def _contact_split(self, ts, f):
        """(in-contact mask (k,), E_F of the approach directions, integral to start from)."""
        cl = self.contact_loss
        if cl is None or not ts.k:
            return self._no_contact_split + (self.z_F,)
        contact = ts.E_F.T @ f > cl.threshold
        if contact.all():
            return contact, None, self.z_F
        return contact, ts.E_F[:, ~contact], np.zeros_like(self.z_F)  # anti-windup

    def _force_ref(self, t, ts):
        m = self.robot.task_dim
        if self.force is None:
            return np.zeros(m)
        val = evaluate(self.force, t, None, "force reference")[0]
        if val.shape == (m,):
            return val
        if val.shape == (ts.k,):
            return ts.E_F.dot(val)
        raise ConfigurationError(
            f"force reference has shape {val.shape}; expected ({m},) in task coordinates "
            f"or ({ts.k},) along E_F"
        )

    def _call_numpy(self, t, q, v, f):
        """The reference step (:mod:`kdgc.laws`) on validated input."""
        s, js, ts, e, e_dot, a_ff, p_d, g, g_dot, R_hold = self._prepare(t, q, v)
        f_d = self._force_ref(t, ts)
        f = self._filter(f)
        contact, E_Fa, z_F_prev = self._contact_split(ts, f)
        eF_c = ts.E_F[:, contact]
        dt = self.dt
        z_P = self.z_P + dt * (ts.E_P @ (ts.E_P.T @ e))
        z_F = z_F_prev + dt * (eF_c @ (eF_c.T @ (f_d - f)))
        z_n = self.z_n + dt * (js.P_null @ (g - s.v))
        G, gv = self.gains, self._gain_vec
        tau = hybrid_torque(
            s.M, s.h, s.J, s.Jdot, s.v, s.pdot, f, js.J_pinv, js.P_null,
            ts.E_P, ts.E_P_dot, ts.E_F, ts.E_F_dot, e, e_dot, a_ff, f_d, g, g_dot,
            z_P, z_F, z_n, G.K_P, G.D_P, G.I_P, G.K_F, G.I_F, G.K_n, G.I_n,
            E_Fa=E_Fa, v_app=gv[8], K_app=gv[9], D_v=G.D_v,
        )
        return self._commit(tau, s, js, ts, e, f, f_d, g, R_hold, p_d, contact, z_P, z_F, z_n)

    def _commit(self, tau, s, js, ts, e, f, f_d, g, R_hold, p_d, contact, z_P, z_F, z_n):
        tau = self._finish(tau, s, js, ts, e, f, g, R_hold,
                           {"f_F_d": ts.E_F.T @ f_d, "p_d": np.array(p_d, dtype=float),
                            "f_d": f_d, "in_contact": float(contact.all()),
                            "rdot_F": ts.E_F.T @ s.pdot} if self.record_diagnostics else {})
        # the state (not a fixed attribute): set without the guard of __setattr__
        self.__dict__.update(z_P=z_P, z_F=z_F, z_n=z_n, _in_contact=contact)
        return tau

    def _call_fast(self, t, q, v, f):
        (M, h, J6, J6dot, p, R, ts, e, pd_ref, a_ff, p_d, R_hold, g_in,
         gdot_in) = self._fast_prepare(t, q, v)
        f_d = self._force_ref(t, ts)
        f = self._filter(f)
        contact, E_Fa, z_F_prev = self._contact_split(ts, f)
        if E_Fa is None:
            E_Fc, E_Fa = ts.E_F, ts.E_F[:, :0]
        else:
            E_Fc = ts.E_F[:, contact]
        sm, thr, blend, mf = self._sing
        tau, z_P, z_F, z_n, g, info = self._K.hybrid_step(
            M, h, J6, J6dot, self._rows, v, f, ts.E_P, ts.E_P_dot, ts.E_F, ts.E_F_dot, E_Fc,
            E_Fa, e, pd_ref, a_ff, f_d, self.z_P, z_F_prev, self.z_n, self._gain_vec, self.dt,
            self._null_mode, getattr(self.null, "kappa", 0.0), g_in, gdot_in, sm, thr, blend, mf)
        self._kernel_info(info)
        if self.record_diagnostics:
            s = self._fast_snapshot(q, v, M, h, J6, J6dot, p, R)
            js = self._decompose(s)
        else:
            s = js = None
        return self._commit(tau, s, js, ts, e, f, f_d, g, R_hold, p_d, contact, z_P, z_F, z_n)


class ImpedanceController(_KDGCController):
    """Impedance control on the KDGC model (eqs. 31-33).

    Closed loop: the decoupled target impedances (28)-(30),
    f_P = M_P ë_P + D_P ė_P + K_P e_P, f_F = M_F ë_F + D_F ė_F + K_F e_F,
    0 = D_n ë_null + K_n ė_null.

    Args:
        robot, surface, null, dt, diagnostics, use_Edot, singularity, torque_limit,
            force_filter, backend: as for :class:`HybridController`.
        params: :class:`ImpedanceParams`.
        position: the *virtual* trajectory p_v(t) (m,) [m] (or a pose
            reference), which sets both the motion- and force-controlled
            directions; pushing it into the surface by δ gives a force of
            about K_F·K_env/(K_F + K_env)·δ at rest.
    """

    def __init__(self, robot, surface=None, params: ImpedanceParams | None = None,
                 position=None, null=None, dt: float = 1e-3, diagnostics: bool = True,
                 use_Edot: bool = True, singularity=None, torque_limit=None,
                 force_filter=None, backend: str = "auto"):
        self.params = params or ImpedanceParams()
        if not isinstance(self.params, ImpedanceParams):
            raise ConfigurationError("params must be a kdgc.ImpedanceParams")
        if position is None:
            raise ConfigurationError("ImpedanceController needs a (virtual) position reference")
        super().__init__(robot, surface, position, null, dt, diagnostics, use_Edot,
                         singularity, torque_limit, force_filter, backend)

    _TUNABLE = ("params", ImpedanceParams)

    def _pack_gains(self):
        P = self.params
        self._param_vec = np.array([P.K_P, P.D_P, P.M_P, P.K_F, P.D_F, P.M_F, P.K_n, P.D_n])

    def _call_numpy(self, t, q, v, f):
        """The reference step (:mod:`kdgc.laws`) on validated input."""
        s, js, ts, e, e_dot, a_ff, p_d, g, g_dot, R_hold = self._prepare(t, q, v)
        f = self._filter(f)
        P = self.params
        tau = impedance_torque(
            s.M, s.h, s.J, s.Jdot, s.v, s.pdot, f, js.J_pinv, js.P_null,
            ts.E_P, ts.E_P_dot, ts.E_F, ts.E_F_dot, e, e_dot, a_ff, g, g_dot,
            P.K_P, P.D_P, P.M_P, P.K_F, P.D_F, P.M_F, P.K_n, P.D_n,
        )
        return self._finish(tau, s, js, ts, e, f, g, R_hold,
                            {"e_F": ts.E_F.T @ e, "p_d": np.array(p_d, dtype=float)})

    def _call_fast(self, t, q, v, f):
        (M, h, J6, J6dot, p, R, ts, e, pd_ref, a_ff, p_d, R_hold, g_in,
         gdot_in) = self._fast_prepare(t, q, v)
        f = self._filter(f)
        sm, thr, blend, mf = self._sing
        tau, g, info = self._K.impedance_step(
            M, h, J6, J6dot, self._rows, v, f, ts.E_P, ts.E_P_dot, ts.E_F, ts.E_F_dot, e,
            pd_ref, a_ff, self._param_vec, self._null_mode, getattr(self.null, "kappa", 0.0),
            g_in, gdot_in, sm, thr, blend, mf)
        self._kernel_info(info)
        if self.record_diagnostics:
            s = self._fast_snapshot(q, v, M, h, J6, J6dot, p, R)
            js = self._decompose(s)
        else:
            s = js = None
        return self._finish(tau, s, js, ts, e, f, g, R_hold,
                            {"e_F": ts.E_F.T @ e, "p_d": np.array(p_d, dtype=float)}
                            if self.record_diagnostics else {})
