"""The control loop: one for robots and simulations.

:func:`run` drives a controller on any :class:`~kdgc.hardware.RobotInterface` through
the safety layer (:mod:`kdgc.simulation.safety`); :func:`kdgc.simulate` is this same loop
on :class:`~kdgc.hardware.SimulatedRobot` with the pass-through safety
(:meth:`Safety.off`), so both return the same :class:`kdgc.SimulationResult`.

Every cycle k: read the state (t_k, q_k, v_k, the wrench), τ_k = controller(t_k, q_k,
v_k, f_k), log, take g(q_k) off where the robot adds gravity, the safety layer, write.
The last state read (t = duration) is logged and followed by the interface's ``stop()``
instead of a write.
"""

from __future__ import annotations

import gc
import math
import time

import numpy as np
import pinocchio as pin

from kdgc._checks import as_array, as_scalar
from kdgc.control import _layout as L
from kdgc.control.controllers import _KDGCController
from kdgc.control.diagnostics import from_records
from kdgc.errors import ConfigurationError, KdgcError, ShapeError, SimulationDiverged
from kdgc.robot import LWA, Robot, mass_matrix
from kdgc.simulation import preflight
from kdgc.simulation.interface import check_state, gravity_model_of, require_interface
from kdgc.simulation.result import SimulationResult
from kdgc.simulation.safety import (
    GUARD_DEPTH,
    GUARD_NONFINITE,
    GUARD_SPEED,
    HardwareError,
    Safety,
    SafetyStop,
    _guard_into_numpy,
    guard_kernel,
)
from kdgc.simulation.timing import timing_summary


def control_steps(duration: float, dt: float) -> int:
    """The number of control periods of ``dt`` [s] in ``duration`` [s] (both > 0).

    Raises:
        ConfigurationError: ``duration`` is not a whole number of periods (to 1e-9 s), or
            is shorter than one period.
    """
    steps = int(round(duration / dt))
    if abs(steps * dt - duration) > 1e-9:
        raise ConfigurationError(f"duration {duration} s is not a multiple of dt = {dt} s")
    if steps < 1:
        raise ConfigurationError(
            f"duration {duration} s is shorter than one control period dt = {dt} s; simulate "
            f"at least one period")
    return steps


def _controller_output(tau, n: int, t: float) -> np.ndarray:
    """τ (n,) from the controller, or ShapeError / SimulationDiverged."""
    try:
        tau = np.asarray(tau, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ShapeError("tau (controller output)", (n,), (type(tau).__name__,),
                         hint="the controller must return n joint torques [N m]") from exc
    if tau.shape != (n,):
        raise ShapeError("tau (controller output)", (n,), tau.shape,
                         hint=f"the controller must return one torque per joint ({n} values "
                              "[N m])")
    if not math.isfinite(tau.sum()):  # NaN and ±inf reach the sum (a third of np.isfinite's
        raise SimulationDiverged(t, "the controller returned non-finite tau")  # time)
    return tau


_FLOAT = np.dtype(np.float64)


def _as_slice(rows):
    """``rows`` (indices) as a slice where they are a range (a view, not a copy, of the
    wrench each cycle), else as they are."""
    rows = np.asarray(rows)
    if rows.ndim == 1 and rows.size and np.array_equal(rows, np.arange(rows[0],
                                                                       rows[0] + rows.size)):
        return slice(int(rows[0]), int(rows[0]) + rows.size)
    return rows


def _records_of(controller):
    records = getattr(controller, "_records", None)
    return records() if callable(records) else None


def _fault_cause(exc: BaseException) -> str:
    """The sentence a SafetyStop gives for an exception of the controller."""
    if isinstance(exc, SimulationDiverged):
        return "the controller returned a non-finite torque"
    return f"the controller raised {type(exc).__name__}: {exc}"


def run(interface, controller, duration: float, safety: Safety | None = None,
        progress: bool = False) -> SimulationResult:
    """Drive ``controller`` on a robot (or a simulated one) for ``duration`` seconds.

    Args:
        interface: a :class:`kdgc.hardware.RobotInterface` (e.g.
            :class:`kdgc.hardware.Franka`, :class:`kdgc.hardware.SimulatedRobot`).
        controller: a kdgc controller or any callable (t, q, v, f) -> τ [N m] (with
            gravity: the loop takes g(q) off where the robot adds it itself); its
            ``reset()`` is called first; its ``dt`` must be the interface's period; its
            ``applied(τ)``, where it has one, is handed the torque the safety layer let
            through each cycle (a function wrapping a kdgc controller passes it on:
            ``wrapper.applied = ctrl.applied``, else the controller's residual observers
            read a clipped torque as contact; docs/hardware.md).
        duration: the run's length [s], a whole number of periods.
        safety: the safety layer (None: :class:`Safety`'s defaults, on).
        progress: show a tqdm progress bar.

    Returns:
        a :class:`kdgc.SimulationResult`: the samples (t from the robot's clock), the
        controller's diagnostics, ``diagnostics["tau_written"]`` (the torque written
        each cycle, as sent: without gravity where the robot adds it; the last sample
        repeats the torque held at the stop), ``diagnostics["compute_time"]`` [s],
        ``diagnostics["tau_measured"]`` where the robot measures it, and
        ``meta["timing"]`` (printed by ``res.report()``) and ``meta["interface"]``.

    Raises:
        SafetyStop: the safety layer stopped the run (raised after the damped stop).
        HardwareError: the robot or its connection failed (with ``.result``).

    Python's cyclic garbage collector is disabled during the run (``gc.disable()``, restored
    after it): a collection inside a cycle would make it late.
        ConfigurationError: a bad argument; the pre-flight checks of :func:`kdgc.simulate`
            on the measured start state (a flipped surface, a pulling force reference).
    """
    require_interface(interface)
    safety = Safety() if safety is None else safety
    if not isinstance(safety, Safety):
        raise ConfigurationError(f"safety must be a kdgc.hardware.Safety, got "
                                 f"{type(safety).__name__}; Safety.off() is the pass-through")
    if not callable(controller):
        raise ConfigurationError("controller must be callable (t, q, v, f) -> tau")
    if not isinstance(progress, bool | np.bool_):
        raise ConfigurationError(f"progress must be True or False, got {progress!r}")
    robot = interface.robot
    if not isinstance(robot, Robot):
        raise ConfigurationError(f"the interface's robot must be a kdgc.Robot (the model of "
                                 f"the arm it drives), got {type(robot).__name__}")
    dt = as_scalar(interface.dt, "interface.dt")
    cdt = getattr(controller, "dt", None)
    if cdt is not None and abs(as_scalar(cdt, "controller.dt") - dt) > 1e-12 * dt:
        raise ConfigurationError(f"the controller's dt = {cdt} s is not the interface's period "
                                 f"{dt} s; build the controller with dt={dt}")
    duration = as_scalar(duration, "duration")
    if duration <= 0:
        raise ConfigurationError(f"duration must be > 0 [s], got {duration}")
    steps = control_steps(duration, dt)
    if hasattr(controller, "reset"):
        controller.reset()
    # Python's cyclic garbage collector is held for the run (a collection in a cycle is a
    # late cycle; the loop's objects are freed by reference counting), and restored after
    collecting = gc.isenabled()
    gc.disable()
    try:
        return loop(interface, controller, robot, steps, dt, safety, progress=progress,
                    meta={"duration": duration},
                    preflight_contact=getattr(interface, "contact", None))
    finally:
        if collecting:
            gc.enable()


def loop(interface, controller, robot: Robot, steps: int, dt: float, safety: Safety,
         progress: bool = False, sensor=None, meta: dict | None = None,
         preflight_contact=None, check_first: bool = True) -> SimulationResult:
    """The loop of :func:`run` and :func:`kdgc.simulate` (arguments checked by them).

    Args:
        preflight_contact: the contact model of :mod:`kdgc.simulation.preflight`'s checks on
            the first state, or None (kdgc.simulate runs them itself, before the plant).
        check_first: check the first state's shapes and frame.
    """
    n, m, d = robot.nv, robot.task_dim, robot.position_dim
    rows = robot.rows
    guard = safety.enabled
    effort, step, damping, budget = safety.limits(robot, interface, dt)
    adds_gravity = bool(getattr(interface, "adds_gravity", False))
    max_force = safety.max_force
    max_speed = safety.max_speed if guard else None
    max_penetration = safety.max_penetration if guard else None
    max_missed = safety.max_missed
    gdata = robot.model.createData() if (adds_gravity or guard) else None
    # the gravity the robot adds: its own model's where the interface gives one, else kdgc's
    added = gravity_model_of(getattr(interface, "gravity_model", None) if adds_gravity
                             else None, robot.nq, robot.nv, "the interface's gravity_model")
    added = robot.model if added is None else added
    added_data = gdata if added is robot.model else added.createData()

    def gravity(q):
        return pin.computeGeneralizedGravity(robot.model, gdata, q)

    T = steps + 1
    out = {"t": np.empty(T), "q": np.empty((T, robot.nq)), "v": np.empty((T, n)),
           "tau": np.empty((T, n)), "f": np.zeros((T, m))}
    kin = {"p": np.empty((T, d)), "pdot": np.empty((T, m))}
    R = np.empty((T, 3, 3)) if robot.task == "pose" else None
    compute = np.zeros(T)
    log_written = guard or adds_gravity
    written = np.zeros((T, n)) if log_written else None
    measured = None
    diags: dict[str, list] = {}
    records = _records_of(controller)
    if records is not None:
        rec_spec, rec_view, rec_at = records
        rec_rows = np.empty((T, rec_view.shape[0]))
    counts = {"late": 0, "missed": 0, "run": 0, "longest": 0}
    stop_info: dict = {}
    done = {"stopped": False}
    has_kin = [True]  # the interface gives p, pdot (and R): a simulated plant
    # the surface of the result: a simulation's contact's, else the controller's (a robot)
    surface = (getattr(interface.contact, "surface", None) if hasattr(interface, "contact")
               else getattr(controller, "surface", None))

    def finish(k: int) -> SimulationResult:
        """The result of the first k samples."""
        o = {key: val[:k] for key, val in out.items()}
        model, data = robot.model, robot.model.createData()
        if has_kin[0]:
            o.update({key: val[:k] for key, val in kin.items()})
            Rk = None if R is None else R[:k]
        else:  # a robot: the tip from q, v after the run
            o["p"], o["pdot"] = np.empty((k, d)), np.empty((k, m))
            Rk = None if R is None else np.empty((k, 3, 3))
            for i in range(k):
                J = pin.computeFrameJacobian(model, data, o["q"][i], robot.tip_id, LWA)
                o["p"][i] = data.oMf[robot.tip_id].translation[:d]
                o["pdot"][i] = J[rows] @ o["v"][i]
                if Rk is not None:
                    Rk[i] = data.oMf[robot.tip_id].rotation
        o["energy"] = np.array([pin.computeKineticEnergy(model, data, qk, vk)
                                + pin.computePotentialEnergy(model, data, qk)
                                for qk, vk in zip(o["q"], o["v"], strict=True)])
        diag = {key: np.asarray(vals[:k], dtype=float) for key, vals in diags.items()
                if len(vals) >= k}
        if records is not None:
            diag.update(from_records(rec_spec, rec_rows[:k], rec_at))
        if written is not None:
            diag["tau_written"] = written[:k].copy()
        if measured is not None:
            diag["tau_measured"] = measured[:k].copy()
        diag["compute_time"] = compute[:k].copy()
        timing = timing_summary(compute[:k], budget, counts["late"], counts["missed"],
                                counts["longest"])
        info = {"robot": getattr(robot, "name", ""), "task": robot.task, "dt": dt,
                **(meta or {}), "complete": k == T}
        tool = getattr(robot, "tool", None)
        if tool is not None:  # (a saved run keeps the tool: flange_frame, TCP, mass)
            info["tool"] = {"flange_frame": robot.flange_frame, **tool.to_dict()}
        describe = getattr(interface, "describe", None)
        info.update(describe() if callable(describe) else
                    {"interface": type(interface).__name__})
        info["timing"] = timing
        if guard:
            info["safety"] = {"effort": None if effort is None else effort.tolist(),
                              "rate": None if step is None else (step / dt).tolist(),
                              "max_force": max_force, "max_speed": max_speed,
                              "max_penetration": max_penetration, "budget": budget,
                              "max_missed": max_missed}
        if stop_info:
            info["stop"] = dict(stop_info)
        report = getattr(interface, "contact_report", None)
        if report is not None:  # (MuJoCo, collisions="all") the links' contacts
            extra_diag, extra_meta = report(o["t"])
            diag.update(extra_diag)
            info.update(extra_meta)
        if isinstance(getattr(controller, "law", None), str) and controller.law:
            info["law"] = controller.law  # (a kdgc controller's; the figures name it)
        reference = getattr(controller, "position", None)
        task = getattr(controller, "task_state", None)
        if task is not None:  # a surface task: its phase times, its landing point
            info["phases"] = task["times"]
            info["contact_point"] = (None if task["contact_point"] is None
                                     else task["contact_point"].tolist())
            reference = None  # (its position attribute is nominal: the p_d diagnostic is it)
        return SimulationResult(**o, R=Rk, diagnostics=diag, meta=info, robot=robot,
                                surface=surface, reference=reference,
                                effort_limit=robot.effort_limit.copy())

    neg_effort = None if effort is None else -effort
    maximum, minimum = np.maximum, np.minimum

    def limited(tau_w, prev):
        """The safety layer's bounds on the torque to write (effort, then rate), a new
        array (np.minimum/np.maximum: a third of np.clip's time on 7 joints)."""
        if effort is not None:
            tau_w = minimum(maximum(tau_w, neg_effort), effort)
        if step is not None:
            tau_w = minimum(maximum(tau_w, prev - step), prev + step)
        elif effort is None:
            tau_w = tau_w.copy()
        return tau_w

    def hardware_error(exc, k: int, t: float):
        """A kdgc HardwareError of an interface failure, with the run up to it."""
        res = finish(k)
        if isinstance(exc, HardwareError):
            exc.result = exc.result or res
            return exc
        err = HardwareError(f"the robot interface failed at t = {t:.4f} s: "
                            f"{type(exc).__name__}: {exc}", t=t, result=res,
                            log=getattr(exc, "log", None))
        err.__cause__ = exc
        return err

    def stop_interface():
        done["stopped"] = True
        try:
            interface.stop()
        except Exception:  # noqa: BLE001 (stopping after a fault: the fault is the error)
            pass

    def damped_stop(state, prev, cause: str, k: int, exc=None):
        """Damp the arm (τ = g(q) − D v, rate-limited), stop the interface, raise."""
        t_fault = state.t
        res = finish(k)
        t_end = state.t + safety.stop_time
        cycles = 0
        try:
            while True:
                q, v = np.asarray(state.q), np.asarray(state.v)
                if damping is None:  # "inertia": every joint's speed decays alike, in T
                    brake = -(mass_matrix(robot.model, gdata, q) @ v) / safety.brake_time
                else:
                    brake = -damping * v
                tau_w = brake if adds_gravity else gravity(q) + brake
                prev = limited(tau_w, prev)
                interface.write(prev)
                state = interface.read_state()
                cycles += 1
                if np.max(np.abs(state.v)) <= safety.stop_speed or state.t >= t_end:
                    break
        except Exception as failure:  # the connection failed while damping
            stop_interface()
            raise hardware_error(failure, k, state.t) from exc
        stop_interface()
        stop_info.update({"cause": cause, "t": float(t_fault), "damping_cycles": cycles,
                          "speed_at_stop": float(np.max(np.abs(state.v)))})
        res.meta["stop"] = dict(stop_info)
        err = SafetyStop(cause, t_fault, result=res)
        if exc is not None:
            raise err from exc
        raise err

    it = range(T)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"run {getattr(robot, 'name', '')}", unit="cycle", leave=False)
    clock = time.perf_counter
    # a kdgc controller is told the torque the safety layer let through (its force observer
    # reads the torque of the last period; the clipped part is no contact force)
    applied = getattr(controller, "applied", None) if guard else None
    applied = applied if callable(applied) else None
    # a kdgc controller's own applied() (not a subclass's): its unchecked entry, handed
    # the written torque and the gravity the robot adds (the loop's arrays are checked)
    applied_fast = (controller._applied_unchecked if applied is not None
                    and getattr(type(controller), "applied", None) is _KDGCController.applied
                    else None)
    tell_applied = applied is not None
    # the hot path's names, looked up once (each cycle: the state, the controller, the log,
    # the safety layer and the write, with no allocation of the loop's own but f)
    read, write = interface.read_state, interface.write
    out_t, out_q, out_v, out_tau, out_f = (out[key] for key in ("t", "q", "v", "tau", "f"))
    kin_p, kin_pdot = kin["p"], kin["pdot"]
    model = robot.model
    generalized_gravity = pin.computeGeneralizedGravity
    f_rows = _as_slice(rows)  # the task's rows of the wrench: a view where they are a range
    # a sensor that declares ``needs_state`` (a kdgc.WristSensor) is called
    # sensor(t, f, robot, q, v, a), a the interface's joint acceleration where it has one
    # (a simulated plant) and the sensor does not decline it (needs_acceleration False),
    # else None; any other sensor(t, f)
    stateful = sensor is not None and getattr(sensor, "needs_state", False) is True
    accel = (getattr(interface, "acceleration", None)
             if stateful and getattr(sensor, "needs_acceleration", True) else None)
    accel = accel if callable(accel) else None
    zeros, ndarray, isfinite, shape_n = np.zeros, np.ndarray, math.isfinite, (n,)
    if written is not None:  # the bounds of the written torque, neutral where there are none
        guard_cycle = guard_kernel()
        inf = np.full(n, np.inf)
        b_low = -inf if effort is None or not guard else np.ascontiguousarray(neg_effort, float)
        b_high = inf if effort is None or not guard else np.ascontiguousarray(effort, float)
        b_step = inf if step is None or not guard else np.ascontiguousarray(step, float)
        zero_n = np.zeros(n)
    # (the kernel checks τ's finiteness, the force and the speed too, on every cycle that
    # writes, and its numpy twin on the last state, which writes nothing)
    fused = written is not None
    force_bound = max_force if guard and max_force is not None else math.inf
    force_dim = d if guard and max_force is not None else 0
    # the tip's speed for Safety.max_speed: a kdgc controller's step computes it (its info
    # block, O_SPEED); for any other controller the loop does, from q, v
    speed_bound = math.inf if max_speed is None else float(max_speed)
    info = getattr(getattr(controller, "_buf", None), "info", None)
    info = info if isinstance(info, np.ndarray) and info.shape == (L.NO_INFO,) else None
    speed_info = info if max_speed is not None else None
    # the tip's penetration for Safety.max_penetration: a kdgc controller's step reports it
    # (O_DEPTH); any other controller's is not bounded (-inf: none)
    depth_info = info if max_penetration is not None else None
    depth_bound = math.inf if max_penetration is None else float(max_penetration)
    o_depth = L.O_DEPTH
    speed_rows = np.asarray(rows)[:d]  # (the task's position rows: world x, y, z)
    vdata = robot.model.createData() if max_speed is not None and speed_info is None else None
    tip_id, o_speed = robot.tip_id, L.O_SPEED

    def tip_speed(q, v) -> float:
        """‖ṗ‖ [m/s] of the tip, world, at (q, v), from Pinocchio (a controller without a
        kdgc step: a kdgc controller's is read from its info block)."""
        pin.forwardKinematics(model, vdata, q, v)
        lin = pin.getFrameVelocity(model, vdata, tip_id, LWA).linear[speed_rows]
        return math.sqrt(lin.dot(lin))
    # the last torque written: the first command ramps from what the arm applies at the
    # start, zero where the robot adds gravity itself (a Franka), g(q0) where it does not
    # (a simulated arm starts held against gravity); set at the first state
    prev = np.zeros(n)
    t_prev = 0.0
    state = None
    kin_on = False
    g_q = None

    def controller_fault(exc, k: int, t: float, state):
        """A controller that raised (or returned a non-finite τ) at sample k: the error
        with the run up to k (no safety layer), else the damped stop."""
        if not guard:
            if isinstance(exc, SimulationDiverged):
                exc.result = finish(k)
            elif isinstance(exc, KdgcError) and hasattr(exc, "add_note"):
                exc.add_note(f"raised at t = {t:.4f} s of the simulation")
            raise exc
        out_t[k], out_q[k], out_v[k] = state.t, state.q, state.v
        damped_stop(state, prev, _fault_cause(exc), k, exc)

    def breach(status: int, k: int, t: float, state, f_meas, speed, depth):
        """The damped stop for a guard kernel's status at sample k (not GUARD_OK)."""
        if status == GUARD_NONFINITE:
            controller_fault(SimulationDiverged(t, "the controller returned non-finite tau"),
                             k, t, state)
        fd = np.asarray(f_meas[:d], dtype=float)
        f_norm = math.sqrt(fd.dot(fd))  # the contact force measured [N]
        if status == GUARD_DEPTH:
            damped_stop(state, prev, f"the tip is {depth:.4g} m inside the surface its "
                        f"controller is told of, beyond the bound max_penetration = "
                        f"{max_penetration:g} m, with {f_norm:.3g} N of contact force "
                        f"measured: the surface is not where the task says (lower, or not "
                        f"there: the force loop pushing on for a force that does not come), or "
                        f"softer than the bound allows (raise max_penetration); "
                        f"docs/hardware.md", k + 1)
        if status == GUARD_SPEED:
            damped_stop(state, prev, f"the tip speed {speed:.4g} m/s is beyond the bound "
                        f"max_speed = {max_speed:g} m/s, with {f_norm:.3g} N of contact force "
                        f"measured (a runaway: the force loop driving the tip off its surface, "
                        f"e.g. on a biased force sensor, or into a surface that is not there, "
                        f"the force it waits for never measured: a table task with no table, "
                        f"a force estimate that reads zero; docs/hardware.md)", k + 1)
        damped_stop(state, prev, f"the contact force {f_norm:.4g} N is beyond the bound "
                    f"max_force = {max_force:g} N", k + 1)

    try:
        for k in it:
            try:
                state = read()
            except KdgcError as exc:  # the interface's own (a simulation's refusal, ...)
                if not isinstance(exc, HardwareError):
                    raise
                stop_interface()
                raise hardware_error(exc, k, t_prev) from None
            except Exception as exc:
                stop_interface()
                raise hardware_error(exc, k, t_prev) from exc
            c0 = clock()
            t = state.t
            q = state.q
            v = state.v
            if k == 0:
                if check_first:
                    check_state(state, robot.nq, n)
                    if state.tau_measured is not None:
                        measured = np.empty((T, n))
                kin_on = has_kin[0] = state.p is not None
                if guard and not adds_gravity:
                    prev = gravity(np.asarray(q)).copy()
                if preflight_contact is not None:
                    preflight.check(robot, controller, preflight_contact, np.asarray(q))
            elif guard:  # the watchdog: periods without a state
                gap = int(round((t - t_prev) / dt)) - 1
                if gap > 0:
                    counts["missed"] += gap
                    counts["run"] += gap
                    counts["longest"] = max(counts["longest"], counts["run"])
                    if counts["run"] > max_missed:
                        out_t[k], out_q[k], out_v[k] = t, q, v
                        damped_stop(state, prev, f"the watchdog: {counts['run']} periods in a "
                                    f"row missed or late (more than max_missed = "
                                    f"{max_missed})", k)
            t_prev = t
            if k and tell_applied and state.tau_applied is not None:
                # the torque the robot says it applied over the last period (a command
                # applied a period late is not the one written): to the controller's
                # residual observers, with the gravity it added (g at the last state)
                if applied_fast is not None:
                    applied_fast(state.tau_applied, g_q)
                else:
                    applied(state.tau_applied + g_q if adds_gravity else state.tau_applied)
            wrench = state.wrench
            f = zeros(m) if wrench is None else wrench[f_rows]
            try:
                if sensor is None:
                    f_meas = f
                else:
                    f_meas = as_array(sensor(t, f) if not stateful else
                                      sensor(t, f, robot, q, v,
                                             None if accel is None else accel()),
                                      (m,), "sensor output (measured force)")
                    diags.setdefault("f_measured", []).append(f_meas)
                tau = controller(t, q, v, f_meas)
                # a float64 array (n,) as it is, finite (the sum of 7 floats: a fifth of
                # tau.sum()'s time; the guard kernel's check where it runs below), anything
                # else through the checks
                if not (type(tau) is ndarray and tau.dtype is _FLOAT and tau.shape == shape_n
                        and (fused or isfinite(sum(tau.tolist())))):
                    tau = _controller_output(tau, n, t)
            except Exception as exc:
                controller_fault(exc, k, t, state)
            out_t[k] = t
            out_q[k] = q
            out_v[k] = v
            out_tau[k] = tau
            out_f[k] = f
            if kin_on:
                kin_p[k] = state.p
                kin_pdot[k] = state.pdot
                if R is not None:
                    R[k] = state.R
            if measured is not None:
                measured[k] = state.tau_measured
            if records is not None:
                rec_rows[k] = rec_view
            else:
                for key, val in getattr(controller, "diagnostics", {}).items():
                    diags.setdefault(key, []).append(val)
            if fused:  # (the bounds' inputs: the force part checked, the tip's speed)
                dk = force_dim if wrench is not None else 0
                speed = (speed_info[o_speed] if speed_info is not None else
                         tip_speed(q, v) if max_speed is not None else 0.0)
                depth = depth_info[o_depth] if depth_info is not None else -math.inf
            if k == steps:  # the last state: no write, the interface's stop
                if fused:  # (its checks: τ, the force, the speed, the penetration; the
                    # bounded τ unused)
                    written[k] = prev
                    status = _guard_into_numpy(tau, zero_n, prev, b_low, b_high, b_step,
                                               f_meas, dk, force_bound, speed, speed_bound,
                                               depth, depth_bound, zero_n.copy())
                    if status:
                        breach(status, k, t, state, f_meas, speed, depth)
                compute[k] = clock() - c0
                break
            if written is None:  # (the pass-through on a plant: τ as computed)
                tau_w = tau
            else:  # τ − g(q) where the robot adds it, then the bounds, into the log's row
                tau_w = written[k]
                if adds_gravity:
                    g_q = generalized_gravity(added, added_data, q)
                # τ finite, limited(τ − g(q), prev) bit for bit, the force, the speed and
                # the penetration within their bounds: one compiled call
                try:
                    status = guard_cycle(tau, g_q if adds_gravity else zero_n, prev, b_low,
                                         b_high, b_step, f_meas, dk, force_bound, speed,
                                         speed_bound, depth, depth_bound, tau_w)
                except TypeError:  # (τ or f not C-contiguous, read-only, ...)
                    status = _guard_into_numpy(tau, g_q if adds_gravity else zero_n, prev,
                                               b_low, b_high, b_step, f_meas, dk, force_bound,
                                               speed, speed_bound, depth, depth_bound, tau_w)
                if status:
                    tau_w[:] = prev  # (not sent: the damped stop follows the held torque)
                    breach(status, k, t, state, f_meas, speed, depth)
                # what the arm gets, for the controller's residual observers (where the
                # robot reports what it applied, that comes at the next state instead)
                if guard and state.tau_applied is None:
                    if applied_fast is not None:
                        applied_fast(tau_w, g_q)
                    elif applied is not None:
                        applied(tau_w + g_q if adds_gravity else tau_w)
            prev = tau_w
            c1 = clock()
            compute[k] = c1 - c0
            if guard:
                if c1 - c0 > budget:
                    counts["late"] += 1
                    counts["run"] += 1
                    counts["longest"] = max(counts["longest"], counts["run"])
                elif counts["run"]:
                    counts["run"] = 0
            try:
                write(tau_w)
            except SimulationDiverged as exc:
                exc.result = finish(k + 1)
                raise
            except KdgcError as exc:
                if not isinstance(exc, HardwareError):
                    raise
                stop_interface()
                raise hardware_error(exc, k + 1, t) from None
            except Exception as exc:
                stop_interface()
                raise hardware_error(exc, k + 1, t) from exc
        done["stopped"] = True
        interface.stop()
    finally:
        if not done["stopped"]:  # an error raised above (a SafetyStop has stopped already)
            stop_interface()
    return finish(T)
