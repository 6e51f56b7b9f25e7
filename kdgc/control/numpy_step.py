"""The reference control step in numpy, in the paper's notation.

This is what ``backend="numpy"`` runs and what the tests hold the compiled
step (:mod:`kdgc.control._compiled`) to. It reads the same description
(:class:`kdgc.control.step.StepSpec`) and writes the same buffer
(:class:`kdgc.control.step.Packed`: state, output, diagnostics record). One step:

1. the joint-space split of J (eqs. 1-9): J⁺, P_null = N Nᵀ, J̇⁺ (SVD);
2. the task-space split of the surface at the tip (eqs. 10-14): E_P, E_F, Ė;
3. the references: e = p_d − p (and log₃(R_d Rᵀ) for "pose"), ṗ_d, p̈_d, f_d;
4. the null field g (q̇_null,d = Nᵀg) and ġ of the null objective;
5. the law, its module's ``reference`` (:mod:`kdgc.control.laws`:
   :func:`~kdgc.control.laws.hybrid.hybrid_torque`, eqs. 22-23, 36-38,
   :func:`~kdgc.control.laws.impedance.impedance_torque`, eqs. 31-33, or
   :func:`~kdgc.control.laws.osc.osc_torque`), after the front end of the laws that
   command a force (the force reference, the integrals, the contact mask) and, for the
   hybrid law, its force estimates when the controller has them: the observer
   (:func:`kdgc.control.laws.tangential_observer`,
   :func:`kdgc.control.laws.observer_prediction`), the
   tangential estimate fed through (:func:`kdgc.control.laws.fused_estimate` along E_P, or
   :func:`kdgc.control.laws.tangential_lowpass`) and the normal one its force loop reads
   (:func:`kdgc.control.laws.fused_estimate` along E_F), kept physical
   (:func:`kdgc.control.laws.friction_cone`, :func:`kdgc.control.laws.normal_band`) and
   switched to the sensor while the stuck-arm detector is on (docs/conventions.md §2.14);
6. saturation, the record, and the state update (only after the step succeeded,
   so a rejected call leaves the state unchanged).

The helpers that evaluate a user's reference in Python are shared with the
compiled path, which calls them for the parts it has no compiled counterpart of.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin

from kdgc.control import _layout as L
from kdgc.control import _normal_kernel as NK
from kdgc.control import _task_kernel as TK
from kdgc.control.laws import (
    LAWS,
    effective_masses,
    friction_cone,
    friction_observer,
    fused_estimate,
    joint_residual,
    normal_band,
    observer_prediction,
    tangential_lowpass,
    tangential_observer,
)
from kdgc.control.patterns import _evaluate as _path_evaluate
from kdgc.control.patterns import _timing as _path_timing
from kdgc.control.policies import (
    RING_COUNT_CAP,
    blend_reference,
    growth_rate,
    loss_threshold,
)
from kdgc.control.references import evaluate, evaluate_pose
from kdgc.control.unknown_surface import estimated_split
from kdgc.dynamics import task_split
from kdgc.errors import ConfigurationError, NonFiniteError
from kdgc.robot import Snapshot
from kdgc.task_space import TaskSplit

_log3 = pin.log3
#: a surface task's kernel in plain Python (the compiled step compiles the same functions)
_task_start, _task_reference, _task_commit = TK.make(
    lambda f: f, (_path_evaluate, _path_timing))[:3]
#: an unknown surface's normal estimate in plain Python (the compiled step compiles it too)
_normal_start, _normal_estimate, _normal_plan = NK.make(lambda f: f)


def surface_split(spec, s: Snapshot) -> TaskSplit:
    """E_P, E_F, Ė_P, Ė_F in task coordinates at the snapshot (eqs. 10-14)."""
    ts = task_split(spec.surface, s)
    if not spec.use_Edot or spec.surface is None or spec.surface.flat:
        # Ė = 0: a flat surface, free space, or the ablation that pretends the surface is flat
        ts = TaskSplit(ts.E_P, ts.E_F, None, None, ts.phi, ts.J_phi)
    return ts


def estimated_surface_split(spec, buf, t: float, s: Snapshot, f_meas: np.ndarray):
    """An :class:`~kdgc.UnknownSurface`'s split at t from its normal estimate: (the split
    in task coordinates, the estimator's pending state, its output
    (:mod:`kdgc.control._normal_kernel`'s layout)); the state is committed at the end of an
    accepted step."""
    o = int(buf.I[L.I_NEST])
    st = buf.normal_state.copy()
    if not st[NK.S_SET] > 0.5:
        _normal_start(buf.B, o, st, 0, s.p)
    out = np.zeros(NK.NOUT)
    _normal_estimate(buf.B, o, st, 0, t, s.p, s.pdot, f_meas, spec.dt, out)
    n = out[NK.O_N:NK.O_N + 3].copy()
    rate = out[NK.O_RATE:NK.O_RATE + 3].copy() if spec.use_Edot else None
    return estimated_split(n, rate, float(out[NK.O_PHI]), spec.m), st, out


def position_reference(spec, t: float, R_hold):
    """(p_d (pdim,), ṗ_d (m,), p̈_d (m,), R_d (3, 3) or None, held) at t.

    For "pose", ṗ_d and p̈_d are the twist and its rate [m/s, rad/s; m/s², rad/s²];
    a position-only reference holds the orientation ``R_hold`` (``held`` is then True).
    """
    if spec.pose:
        p_d, R_d, twist, acc = evaluate_pose(spec.position, t, R_hold)
        return p_d, twist, acc, R_d, R_d is R_hold
    p_d, pd, pdd = evaluate(spec.position, t, (spec.m,), "position reference")
    return p_d, pd, pdd, None, False


def task_reference(spec, buf, t: float, s: Snapshot):
    """A surface task's references at t: (p_d (3,), ṗ_d (m,), p̈_d (m,), R_d (3, 3) or None,
    its pending state, its output (kdgc.control._task_kernel's layout)); the state is the
    controller's with the first step's latch, committed at the end of an accepted step."""
    o = int(buf.I[L.I_TASK])
    st = buf.task_state.copy()
    if not st[TK.S_SET] > 0.5:
        _task_start(buf.B, o, st, 0, t, s.p, s.R)
    out = np.zeros(TK.NOUT)
    _task_reference(buf.B, o, st, 0, t, out)
    m = spec.m
    pd, pdd = np.zeros(m), np.zeros(m)
    pd[:3], pdd[:3] = out[TK.O_V:TK.O_V + 3], out[TK.O_A:TK.O_A + 3]
    R_d = None
    if spec.pose:
        pd[3:], pdd[3:] = out[TK.O_W:TK.O_W + 3], out[TK.O_AL:TK.O_AL + 3]
        R_d = out[TK.O_R:TK.O_R + 9].reshape(3, 3).copy()
    return out[TK.O_P:TK.O_P + 3].copy(), pd, pdd, R_d, st, out


def force_reference(spec, t: float) -> np.ndarray:
    """The hybrid force reference's value at t: (m,) in task coordinates or (k,) along
    E_F [N], as the controller was built with."""
    val = evaluate(spec.force, t, None, "force reference")[0]
    if val.shape != (spec.force_dim,):
        raise ConfigurationError(
            f"force reference has shape {val.shape} at t = {t} s, but {(spec.force_dim,)} "
            "when the controller was built; a reference must keep its shape")
    return val


#: a reference value this large overflows the law's products (gains × errors)
OVERFLOW = 1e150


def nonfinite_torque(spec, t: float, R_hold, indices) -> NonFiniteError:
    """The error of a step whose τ overflowed, naming the reference that caused it when a
    reference's value is too large for the law's products."""
    try:
        outs = [("position reference", position_reference(spec, t, R_hold)[:3])]
        if spec.force is not None:
            outs.append(("force reference", (force_reference(spec, t),)))
    except Exception:  # noqa: BLE001 (the reference fails: then it is the culprit anyway)
        outs = []
    for name, values in outs:
        if any(np.abs(x).max(initial=0.0) > OVERFLOW for x in values):
            return NonFiniteError(f"tau (controller output): the {name}'s value at t = {t:g} s "
                                  "is too large and overflows it", [int(i) for i in indices])
    return NonFiniteError("tau (controller output)", [int(i) for i in indices])


def time_order_error(t: float, t_prev: float) -> ConfigurationError:
    """The error of a call whose t is before the previous accepted call's."""
    return ConfigurationError(
        f"t = {float(t)!r} s is before the previous call's t = {float(t_prev)!r} s: time "
        "must not go backwards (the integrators and the force observer advance with it); "
        "call reset() to start again from an earlier time")


def held_rotation(buf, R: np.ndarray) -> np.ndarray:
    """The held orientation of a position-only "pose" reference (the tip's at the first
    accepted step)."""
    if buf.R_held[9] > 0.5:
        return buf.R_held[:9].reshape(3, 3).copy()
    return R.copy()


def ringing_monitor(P, state, eps, f_demand, in_contact: bool):
    """The force loop's ringing monitor (docs/stability.md, "Watching the force loop run";
    its constants: :data:`kdgc.control.policies.RING_FAST` ..., packed in P at the
    ``F_RING_*`` slots of :mod:`kdgc.control._layout`): from its state (the
    :data:`kdgc.control._layout.SRG_SET` ... layout), this period's force error
    ε = E_Fᵀ(f_d − f) (k,) [N] and demanded force E_Fᵀf_d (k,) [N], (the new state, which of
    its tests fires now: 0, ``RING_GROWTH`` or ``RING_BOUNCED`` (growth first), the growth
    rate σ [1/s] of the force error's oscillation it measures). Out of contact it restarts."""
    k = eps.shape[0]
    new = state.copy()
    o = L.NSRG
    prev, Ps = state[o:o + k], state[o + k:o + 2 * k]
    Pl, Pd = state[o + 2 * k:o + 3 * k], state[o + 3 * k:o + 4 * k]
    growth = 0.0
    if not in_contact or k == 0:
        new[L.SRG_SET] = new[L.SRG_COUNT] = new[L.SRG_BOUNCE] = 0.0
        return new, 0, growth
    n = state[L.SRG_SET]  # errors seen in contact so far: this is the n-th increment
    if n > 0.5:
        d2 = (eps - prev) ** 2
        # the mean of the increments so far until the average's own weight is the smaller
        # (both start unbiased: a first small increment would make the long one too small)
        a_fast = min(P[L.F_RING_FAST], 1.0 - 1.0 / n)
        a_slow = min(P[L.F_RING_SLOW], 1.0 - 1.0 / n)
        Ps = a_fast * Ps + (1.0 - a_fast) * d2
        Pl = a_slow * Pl + (1.0 - a_slow) * d2
        Pd = a_fast * Pd + (1.0 - a_fast) * f_demand ** 2
        new[L.SRG_SET] = min(n + 1.0, RING_COUNT_CAP)
        ratio = np.where(Pl > 0.0, Ps / np.where(Pl > 0.0, Pl, 1.0), 1.0)
        growth = growth_rate(float(ratio.max()))
        above = bool(np.any((np.sqrt(Ps) > P[L.F_RING_FLOOR]) & (ratio > P[L.F_RING_RATIO])))
        bounce = bool(np.any(Ps > P[L.F_RING_BOUNCE] ** 2
                             * np.maximum(Pd, P[L.F_RING_FORCE_MIN] ** 2)))
        new[L.SRG_COUNT] = state[L.SRG_COUNT] + 1.0 if above else 0.0
        new[L.SRG_BOUNCE] = state[L.SRG_BOUNCE] + 1.0 if bounce else 0.0
    else:
        new[L.SRG_SET] = 1.0
        new[L.SRG_COUNT] = new[L.SRG_BOUNCE] = 0.0
    new[o:o + k], new[o + k:o + 2 * k] = eps, Ps
    new[o + 2 * k:o + 3 * k], new[o + 3 * k:o + 4 * k] = Pl, Pd
    fired = (L.RING_GROWTH if new[L.SRG_COUNT] >= P[L.F_RING_STEPS] else
             L.RING_BOUNCED if new[L.SRG_BOUNCE] >= P[L.F_RING_BOUNCE_STEPS] else 0)
    return new, fired, growth


def step(spec, buf, t: float, s: Snapshot, f_meas: np.ndarray) -> np.ndarray:
    """One control step on validated input; returns τ (n,) [N m] (saturated).

    Args:
        spec: the step description; buf: its packed buffer (state, output, record).
        t: time [s]; s: the Pinocchio pass at (q, v); f_meas: the force the robot
            applies, measured, task coordinates (m,) [N; N m].
    """
    m, d, force = spec.m, spec.d, spec.commands_force
    clock = buf.obs
    if clock[L.SOB_CLOCK_SET] > 0.5 and t < clock[L.SOB_CLOCK_T]:
        raise time_order_error(t, float(clock[L.SOB_CLOCK_T]))
    # the compensated joint friction τ̂_f [N m]: the model's is in s.h already (the
    # controller's _passive); the observer's is added here (it needs the previous call)
    tau_f = None
    if spec.friction_observed:
        ob = buf.obs
        tau_f = buf.obs_fric.copy()  # held where the last call is not one period back
        dt_k = t - ob[L.SOB_T]
        if ob[L.SOB_FLAG_PREV] > 0.5 and 0.5 * spec.dt <= dt_k <= 2.0 * spec.dt:
            # (the stored h has the last estimate in it: its model part is h − τ̂_f)
            r = joint_residual(s.M, buf.obs_M, s.h, buf.obs_h - buf.obs_fric, s.v,
                               buf.obs_v, buf.obs_tau, dt_k)
            tau_f = friction_observer(r, s.J.T.dot(f_meas), buf.obs_fric,
                                      spec.friction_alpha, spec.joint_friction)
        s = replace(s, h=s.h + tau_f)
    elif spec.joint_friction is not None:
        tau_f = spec.joint_friction * np.tanh(s.v / spec.friction_speed)
    js = spec.singularity.split(s)
    if spec.estimated:  # an unknown surface: the split of its online normal estimate
        ts, n_state, n_out = estimated_surface_split(spec, buf, t, s, f_meas)
    else:
        ts = surface_split(spec, s)
    R_hold = held_rotation(buf, s.R) if spec.pose else None
    task = spec.task is not None
    if task:  # a surface task: its kernel (the phase from its state)
        p_d, pd_ref, a_ff, R_d, t_state, t_out = task_reference(spec, buf, t, s)
        held = False
        if not (np.all(np.isfinite(p_d)) and np.all(np.isfinite(pd_ref))
                and np.all(np.isfinite(a_ff))):
            raise NonFiniteError("reference", [])
    else:
        p_d, pd_ref, a_ff, R_d, held = position_reference(spec, t, R_hold)
    e = np.zeros(m)
    e[:spec.pdim] = p_d - s.p[:spec.pdim]
    if spec.pose:
        e[3:] = _log3(R_d.dot(s.R.T))
    if spec.estimated and force and buf.B[int(buf.I[L.I_NEST]) + NK.P_PLAN] > 0.5:
        pd_ref, a_ff = pd_ref.copy(), a_ff.copy()  # the reference in plan view
        _normal_plan(buf.B, int(buf.I[L.I_NEST]), s.pdot, e, pd_ref, a_ff)
    e_dot = pd_ref - s.pdot
    f = f_meas
    if spec.filter_alpha is not None and buf.f_filt[m] > 0.5:
        f = spec.filter_alpha * buf.f_filt[:m] + (1.0 - spec.filter_alpha) * f_meas
    g, g_dot = spec.null.field(s, js)
    G = spec.gains
    if force:  # the front end of the laws that command a force
        f_d = np.zeros(m)
        if task:  # the task's force along the normal
            f_d = ts.E_F.dot(np.array([t_out[TK.O_FN]]))
        elif spec.force is not None:
            val = force_reference(spec, t)
            f_d = val if spec.force_dim == m else ts.E_F.dot(val)
        # the force observer (either estimate) and the estimates; f_loop: what the force
        # loop reads (the sensor, or along E_F the normal estimate)
        f_P = f_obs = f_pr = None  # f_P: the measured E_PE_Pᵀf, or its estimate
        f_loop, s_new = f, None
        mode = spec.tangential_mode
        stuck_n, stuck, residual = 0.0, False, 0.0  # the stuck-arm detector (§2.14)
        if spec.observing:
            ob = buf.obs
            dt_k = t - ob[L.SOB_T]
            stuck_n = ob[L.SOB_STUCK_N]
            if ob[L.SOB_FLAG_PREV] > 0.5 and 0.5 * spec.dt <= dt_k <= 2.0 * spec.dt:
                f_obs = tangential_observer(js.J_pinv, s.M, buf.obs_M, s.h, buf.obs_h, s.v,
                                            buf.obs_v, buf.obs_tau, dt_k)
                # what the observer sees that the sensor does not
                residual = float(np.linalg.norm(f_obs - f))
                stuck_n = stuck_n + 1.0 if residual > spec.stuck_force else 0.0
            stuck = stuck_n >= spec.stuck_steps
            if f_obs is not None and not stuck:
                f_pr = observer_prediction(f_obs, buf.obs_f if ob[L.SOB_FLAG_OBS] > 0.5
                                           else None)
                s_new = np.zeros(m)
            else:  # the first call, not one period after the last, or a stuck arm: the
                s_new = buf.obs_s.copy()  # sensor alone; s held (the observer's bias)
        if mode == L.TAN_LOWPASS:
            f_P = tangential_lowpass(
                ts.E_P, f, buf.f_tan[:m] if buf.f_tan[m] > 0.5 else None, spec.tangential_alpha)
        elif mode == L.TAN_OBSERVER:
            if f_pr is not None:
                f_P, s_P = fused_estimate(ts.E_P, f, f_pr, buf.obs_s, spec.tangential_alpha)
                s_new = s_new + s_P
            else:
                f_P = ts.E_P.dot(ts.E_P.T.dot(f))
        if f_P is not None:  # a tangential force is friction: inside the cone
            f_P = friction_cone(f_P, ts.E_F, f, spec.tangential_mu, spec.tangential_radius, d)
        if spec.normal_fused:
            if f_pr is not None:
                f_F, s_F = fused_estimate(ts.E_F, f, f_pr, buf.obs_s, spec.normal_alpha)
                s_new = s_new + s_F
                f_F = normal_band(ts.E_F, f_F, f, spec.normal_band)  # near the sensor
                f_loop = f - ts.E_F.dot(ts.E_F.T.dot(f)) + f_F
            if f_P is None:
                f_P = ts.E_P.dot(ts.E_P.T.dot(f))
        cl = spec.contact_loss
        t_engaged, f0 = buf.obs[L.SOB_ENGAGED], buf.obs_f0[:ts.k].copy()
        was_in = bool((buf.mask > 0.5).all())  # (engaged at the last period)
        contact = np.ones(ts.k, dtype=bool)
        if cl is not None and ts.k:
            contact = ts.E_F.T.dot(f_loop) > loss_threshold(cl.threshold, cl.ramp, t,
                                                            t_engaged, was_in)
        task_contact = bool(contact.all())
        if task and t_out[TK.O_VELOCITY] > 0.5:  # the task's velocity mode along E_F
            contact = np.zeros(ts.k, dtype=bool)
        if cl is not None and cl.ramp > 0.0 and ts.k and contact.all():
            f_d = f_d.copy()  # (blended in place: the reference's own array is left alone)
            t_engaged = blend_reference(ts.E_F, f_loop, f_d, f0, np.empty(ts.k), t,
                                        t_engaged, cl.threshold, cl.ramp, was_in)
        E_Fc, E_Fa = ts.E_F[:, contact], ts.E_F[:, ~contact]
        z_F_prev = buf.z_F if contact.all() else np.zeros(m)  # anti-windup
        dt = spec.dt
        # (anti-windup: the motion integral is held while the arm is stuck)
        z_P = buf.z_P if stuck else buf.z_P + dt * ts.E_P.dot(ts.E_P.T.dot(e))
        z_F = z_F_prev + dt * E_Fc.dot(E_Fc.T.dot(f_d - f_loop))
        z_n = buf.z_n + dt * js.P_null.dot(g - s.v)
        m_F = (effective_masses(s.M, s.J, ts.E_F)  # (k,) [kg], for gains that follow it
               if getattr(G, "is_scheduled", False) and ts.k else None)
        ring = ringing_monitor(buf.B, buf.ring, ts.E_F.T.dot(f_d - f_loop), ts.E_F.T.dot(f_d),
                               bool(contact.all()))
        v_app = 0.0 if cl is None else cl.approach_speed
        if task:  # the approach's, or the retract's away from the surface
            v_app = float(t_out[TK.O_SPEED])
        front = dict(f_d=f_d, f_P=f_P, z_P=z_P, z_F=z_F, z_n=z_n, E_Fa=E_Fa, E_Fc=E_Fc,
                     v_app=v_app,
                     K_app=0.0 if cl is None else cl.gain, m_F=m_F, contact=contact)
    else:
        f_loop, front = f, {}
        if task:  # the task's contact test: the force along E_F above f_th
            thr = buf.B[int(buf.I[L.I_TASK]) + TK.K_THRESHOLD]
            task_contact = bool(np.all(ts.E_F.T.dot(f) > thr))
    # the law (kdgc.control.laws: the reference in the law's module)
    tau = LAWS[spec.law].reference(G, s, js, ts, e, e_dot, a_ff, g, g_dot, f_loop, **front)
    if not np.all(np.isfinite(tau)):
        raise nonfinite_torque(spec, t, R_hold, np.flatnonzero(~np.isfinite(tau)))
    tau_cmd, lim = tau, spec.torque_limit
    if force and stuck and spec.effort_limit is not None:  # a stuck arm: the URDF's limits
        lim = spec.effort_limit if lim is None else np.minimum(lim, spec.effort_limit)
    n_sat = 0
    if lim is not None:
        n_sat = int(np.count_nonzero(np.abs(tau) > lim))
        tau = np.clip(tau, -lim, lim)
    # ---- output and record
    S = js.singular_values
    info = buf.info
    info[L.O_SMIN], info[L.O_SMAX], info[L.O_LAMBDA] = S[-1], S[0], js.damping
    info[L.O_NSAT], info[L.O_TMAX] = n_sat, np.abs(tau_cmd).max()
    info[L.O_SPEED] = np.sqrt(s.pdot[:d].dot(s.pdot[:d]))
    info[L.O_DEPTH] = float(np.max(ts.phi)) if np.size(ts.phi) else -np.inf
    buf.tau[:] = tau
    if spec.diagnostics:
        rec = buf.rec
        e_P = ts.E_P.T.dot(e)
        rec["e_P"][:] = e_P
        rec["tangent_err"][0] = np.linalg.norm(ts.E_P[:d].dot(e_P))
        rec["f_F"][:] = ts.E_F.T.dot(f_loop)
        rec["phi"][:] = ts.phi
        rec["null_err"][0] = np.linalg.norm(js.P_null.dot(g - s.v))
        rec["damping"][0] = js.damping
        rec["damped"][0] = float(js.damping > 0.0)
        rec["saturated"][0] = n_sat
        rec["tau_cmd_max"][0] = info[L.O_TMAX]
        rec["p_d"][:] = p_d
        if force:
            rec["f_F_d"][:] = ts.E_F.T.dot(f_d)
            rec["f_d"][:] = f_d
            rec["in_contact"][0] = float(contact.all())
            rec["rdot_F"][:] = ts.E_F.T.dot(s.pdot)
            rec["stuck"][0] = float(stuck)
            rec["f_unexplained"][0] = residual
            rec["ringing"][0], rec["force_growth"][0] = float(ring[1] > 0), ring[2]
        else:
            rec["e_F"][:] = ts.E_F.T.dot(e)
        rec["_J"][:] = s.J.ravel()
        rec["_M"][:] = s.M.ravel()
        rec["_E_P"][:] = ts.E_P.ravel()
        rec["_E_F"][:] = ts.E_F.ravel()
        rec["_g"][:] = g
        rec["_v"][:] = s.v
        rec["tau_friction"][:] = 0.0 if tau_f is None else tau_f
        if task:
            rec["phase"][0] = t_out[TK.O_PHASE]
        if spec.estimated:
            rec["normal_hat"][:] = n_out[NK.O_N:NK.O_N + 3]
            rec["normal_rate"][:] = n_out[NK.O_RATE:NK.O_RATE + 3]
            rec["normal_confidence"][0] = n_out[NK.O_CONF]
            rec["curvature"][0] = n_out[NK.O_CURV]
        info[L.O_RECORDED] = 1.0
    # ---- state, committed only now that the step succeeded
    if force:
        buf.z_P[:], buf.z_F[:], buf.z_n[:] = z_P, z_F, z_n
        buf.mask[:] = contact
        buf.obs[L.SOB_ENGAGED] = t_engaged
        buf.obs_f0[:ts.k] = f0
        info[L.O_HYBRID_DONE] = 1.0
    if spec.filter_alpha is not None:
        buf.f_filt[:m], buf.f_filt[m] = f, 1.0
    if force and mode != L.TAN_RAW:
        buf.f_tan[:m], buf.f_tan[m] = f_P, 1.0
    info[L.O_STUCK_NEW] = 0.0
    if force and spec.observing:
        ob = buf.obs
        ob[L.SOB_STUCK_N], ob[L.SOB_STUCK] = stuck_n, float(stuck)
        if stuck and not ob[L.SOB_WARNED] > 0.5:  # the first time: the controller warns
            ob[L.SOB_WARNED], info[L.O_STUCK_NEW] = 1.0, 1.0
        buf.obs_s[:] = s_new
        if f_obs is not None:
            buf.obs_f[:], ob[L.SOB_FLAG_OBS] = f_obs, 1.0
        else:
            ob[L.SOB_FLAG_OBS] = 0.0
    if spec.keeps_previous:  # the previous call, for the observers
        ob = buf.obs
        ob[L.SOB_FLAG_PREV], ob[L.SOB_T] = 1.0, t
        buf.obs_v[:], buf.obs_tau[:], buf.obs_h[:], buf.obs_M[:] = s.v, tau, s.h, s.M
        if spec.friction_observed:
            buf.obs_fric[:] = tau_f
    info[L.O_RING_NEW] = 0.0
    if force:
        buf.ring[:] = ring[0]
        if ring[1] and not buf.ring[L.SRG_WARNED] > 0.5:  # the first time: the controller warns
            buf.ring[L.SRG_WARNED], info[L.O_RING_NEW] = 1.0, float(ring[1])
    if held and not buf.R_held[9] > 0.5:
        buf.R_held[:9], buf.R_held[9] = R_d.ravel(), 1.0
    if task:  # the task's state: its start, its first contact, its phase
        _task_commit(t_state, 0, t, s.p, task_contact, t_out[TK.O_PHASE])
        buf.task_state[:] = t_state
    if spec.estimated:  # the normal estimate's state
        buf.normal_state[:] = n_state
    clock[L.SOB_CLOCK_T], clock[L.SOB_CLOCK_SET] = t, 1.0
    return tau
