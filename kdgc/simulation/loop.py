"""Closed-loop simulation: Pinocchio forward dynamics (ABA) with the contact
force at the tip, a zero-order-hold controller at ``dt`` and RK4 with
``substeps`` steps per control period.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from kdgc._checks import as_array, as_int, as_scalar
from kdgc.control.diagnostics import from_records
from kdgc.errors import ConfigurationError, KdgcError, ShapeError, SimulationDiverged
from kdgc.robot import Robot, require_robot
from kdgc.simulation import engines, preflight
from kdgc.simulation.contact import Contacts, require_contact_model
from kdgc.simulation.report import warn_if_unhealthy
from kdgc.simulation.result import SimulationResult
from kdgc.surfaces import Surface


def _check_controller_robot(robot: Robot, controller) -> None:
    """A controller built for another arm or task cannot drive ``robot``."""
    crobot = getattr(controller, "robot", None)
    if not isinstance(crobot, Robot) or crobot is robot:
        return
    mine = (robot.nq, robot.nv, robot.task_dim)
    theirs = (crobot.nq, crobot.nv, crobot.task_dim)
    if mine != theirs:
        raise ConfigurationError(
            f"the controller was built for '{crobot.name}' (nq = {theirs[0]}, n = {theirs[1]} "
            f"joints, task '{crobot.task}' with m = {theirs[2]}) but the simulated robot "
            f"'{robot.name}' has nq = {mine[0]}, n = {mine[1]}, task '{robot.task}' with "
            f"m = {mine[2]}; build the controller with the robot you simulate")


def _check_contact(robot: Robot, contact) -> None:
    """``contact`` is a contact model whose surfaces fit the robot's task."""
    require_contact_model(contact, "simulate's contact")
    models = contact.models if isinstance(contact, Contacts) else (contact,)
    d = robot.position_dim
    for model in models:
        surf = getattr(model, "surface", None)
        # only the dimension matters to the plant (a corner, k = d, is a valid obstacle)
        if isinstance(surf, Surface) and surf.dim is not None and surf.dim != d:
            surf.check_dim(d)


#: largest run :func:`simulate` accepts: samples, and bytes of the result's arrays
MAX_SAMPLES = 10**8
MAX_RESULT_BYTES = 4 * 2**30


def _check_run_size(robot: Robot, controller, sensor, duration: float, dt: float) -> None:
    """Refuse a run whose result would not fit in memory (before allocating it)."""
    samples = duration / dt + 1.0  # a float: may be huge (or inf) for absurd input
    m, n, d = robot.task_dim, robot.nv, robot.position_dim
    per_sample = 2 + robot.nq + 3 * n + d + 2 * m + (9 if robot.task == "pose" else 0)
    records = getattr(controller, "_records", None)
    records = records() if callable(records) else None
    if records is not None:
        per_sample += records[1].shape[0]
    if sensor is not None:
        per_sample += m
    nbytes = 8.0 * per_sample * samples
    if samples > MAX_SAMPLES or nbytes > MAX_RESULT_BYTES:
        raise ConfigurationError(
            f"duration = {duration:g} s at dt = {dt:g} s is {samples:.4g} samples; their result "
            f"would take about {nbytes / 2**30:.3g} GiB of memory ({per_sample} values of 8 "
            f"bytes per sample), more than simulate accepts ({MAX_SAMPLES:.0e} samples, "
            f"{MAX_RESULT_BYTES / 2**30:g} GiB); simulate a shorter duration or use a larger dt "
            f"(or diagnostics=False on the controller)")


def _force_demand(controller, times) -> float:
    """The largest force [N] the controller's force reference asks for at ``times`` (0
    without one, or where it cannot be evaluated)."""
    ref = getattr(controller, "force", None)
    if ref is None or not callable(ref):
        return 0.0
    try:
        return max(float(np.linalg.norm(np.asarray(ref(float(t))[0], dtype=float)))
                   for t in times)
    except Exception:  # a user reference failing: no demand to report
        return 0.0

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
    if not np.all(np.isfinite(tau)):
        raise SimulationDiverged(t, "the controller returned non-finite tau")
    return tau


def simulate(robot: Robot, controller, contact=None, q0=None, v0=None, duration: float = 1.5,
             dt: float | None = None, substeps: int = 10, progress: bool = False,
             sensor=None, engine="kdgc") -> SimulationResult:
    """Simulate ``controller`` driving ``robot`` against ``contact``.

    At every control instant t_k = k·dt the state and the contact force are
    sampled, τ_k = controller(t_k, q_k, v_k, f_k) is computed and held
    (zero-order hold) while the engine integrates ``substeps`` steps of
    dt/substeps (RK4 on either engine by default).

    Args:
        robot: the arm (its Pinocchio model is the plant; gravity included).
        controller: a kdgc controller or any callable (t, q, v, f) -> τ; its
            ``reset()`` is called first if it has one.
        contact: a contact model (e.g. :class:`SpringDamperContact`) or None.
        q0, v0: initial state (default robot.q0 and zero) [rad, rad/s].
        duration: simulated time [s]; the last sample is at ``duration``.
        dt: control period [s] (default ``controller.dt``).
        substeps: RK4 steps per control period, an integer >= 1 (default 10).
        progress: show a tqdm progress bar.
        sensor: optional callable (t, f_true) -> f_measured applied to the
            force given to the controller (e.g. :class:`kdgc.ForceSensor` with
            noise, bias, delay); ``res.f`` keeps the true force and
            ``res.diagnostics["f_measured"]`` the measured one.
        engine: the plant: "kdgc" (kdgc's own simulator,
            :mod:`kdgc.simulation.engines.kdgc_engine`), "mujoco"
            (a MuJoCo model of the same arm with MuJoCo's own contact solver; the
            contact must be a :class:`SpringDamperContact` on a Plane, Sphere, Cylinder
            or Intersection, docs/mujoco.md) or :class:`kdgc.MuJoCo` options (e.g.
            ``kdgc.MuJoCo(collisions="all")``). ``meta["engine"]`` records it.

    Raises:
        ConfigurationError: a bad setting (a surface instead of a contact model, a
            controller built for another robot, a non-integer ``substeps``, ...).
        SurfaceMismatch: the contact's surface has another dimension than the task.
        ShapeError: the controller returned τ of the wrong shape.
        SimulationDiverged: the state or τ became non-finite (the time is reported).
        ModelMismatch: (MuJoCo) the MuJoCo model's M(q) or h(q, v) differ from Pinocchio's.

    A :class:`KdgcError` raised by the controller or the sensor propagates
    unchanged, with a note giving the simulated time it was raised at.
    """
    robot = require_robot(robot)
    if not callable(controller):
        raise ConfigurationError("controller must be callable (t, q, v, f) -> tau")
    _check_controller_robot(robot, controller)
    if contact is not None:
        _check_contact(robot, contact)
    if sensor is not None and not callable(sensor):
        raise ConfigurationError(
            f"sensor must be a callable (t, f_true) -> f_measured (e.g. kdgc.ForceSensor), "
            f"got {type(sensor).__name__}")
    if dt is None:
        dt = getattr(controller, "dt", None)
        if dt is None:
            raise ConfigurationError("give dt: the controller has no 'dt' attribute")
    dt = as_scalar(dt, "dt")
    cdt = as_scalar(getattr(controller, "dt", dt), "controller.dt")
    if dt <= 0 or abs(cdt - dt) > 1e-12 * dt:
        raise ConfigurationError(f"dt = {dt} s does not match the controller's dt = {cdt} s")
    duration = as_scalar(duration, "duration")
    substeps = as_int(substeps, "substeps", minimum=1)
    engine = engines.resolve(engine)
    if not isinstance(progress, bool | np.bool_):
        raise ConfigurationError(f"progress must be True or False, got {progress!r}")
    if duration <= 0:
        raise ConfigurationError(f"duration must be > 0 [s], got {duration}")
    _check_run_size(robot, controller, sensor, duration, dt)
    steps = control_steps(duration, dt)
    q = as_array(robot.q0 if q0 is None else q0, (robot.nq,), "q0").copy()
    v = as_array(np.zeros(robot.nv) if v0 is None else v0, (robot.nv,), "v0").copy()
    if hasattr(controller, "reset"):
        controller.reset()
    if sensor is not None and hasattr(sensor, "reset"):
        sensor.reset()
    # what would make the run go wrong: a flipped surface, a pulling force reference
    # (errors), a tangential force reference, gains outside the stable region (warnings)
    verdict = preflight.check(robot, controller, contact, q, sensor)
    plant = engine.plant(robot, contact, dt, substeps)
    m, d = robot.task_dim, robot.position_dim
    T = steps + 1
    out = {
        "t": np.arange(T) * dt, "q": np.empty((T, robot.nq)), "v": np.empty((T, robot.nv)),
        "tau": np.empty((T, robot.nv)), "p": np.empty((T, d)), "pdot": np.empty((T, m)),
        "f": np.zeros((T, m)), "energy": np.empty(T),
    }
    R = np.empty((T, 3, 3)) if robot.task == "pose" else None
    diags: dict[str, list] = {}
    # a kdgc controller writes one record per step (kdgc.control.diagnostics): kept row by row
    # in a preallocated array, its lazy keys computed once after the run
    records = getattr(controller, "_records", None)
    records = records() if callable(records) else None
    if records is not None:
        rec_spec, rec_view, rec_at = records
        rec_rows = np.empty((T, rec_view.shape[0]))
    h = dt / substeps

    def finish(n: int) -> SimulationResult:
        """The result of the first n samples (all of them, or a run that stopped)."""
        o = {key: val[:n] for key, val in out.items()}
        model, data = robot.model, plant.data
        o["energy"] = np.array([pin.computeKineticEnergy(model, data, qk, vk)
                                + pin.computePotentialEnergy(model, data, qk)
                                for qk, vk in zip(o["q"], o["v"], strict=True)])
        diag = {key: np.asarray(vals[:n], dtype=float) for key, vals in diags.items()
                if len(vals) >= n}
        if records is not None:
            diag.update(from_records(rec_spec, rec_rows[:n], rec_at))
        meta = {"robot": getattr(robot, "name", ""), "task": robot.task, "dt": dt,
                "substeps": substeps, "duration": duration, "complete": n == T,
                **engine.describe()}
        if isinstance(getattr(controller, "law", None), str) and controller.law:
            meta["law"] = controller.law  # (a kdgc controller's; the figures name it)
        report = getattr(plant, "contact_report", None)
        if report is not None:  # (MuJoCo, collisions="all") the links' contacts
            extra_diag, extra_meta = report(o["t"])
            diag.update(extra_diag)
            meta.update(extra_meta)
        return SimulationResult(**o, R=None if R is None else R[:n], diagnostics=diag,
                                meta=meta,
                                robot=robot, surface=getattr(contact, "surface", None),
                                reference=getattr(controller, "position", None),
                                effort_limit=robot.effort_limit.copy())

    it = range(T)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"simulate {getattr(robot, 'name', '')}", unit="step",
                  leave=False)
    for k in it:
        t = k * dt
        # one Pinocchio pass: the contact force, the tip placement and Jacobian at q_k
        f_pos, J6 = plant.observe(q, v, t)
        f = np.zeros(m)
        if contact is not None:  # (the compiled contact force needs no check)
            if plant.trusted_force:
                f[:f_pos.shape[0]] = f_pos
            else:
                f[:d] = as_array(f_pos, (d,), "contact force")
        try:
            if sensor is None:
                f_meas = f
            else:
                f_meas = as_array(sensor(t, f), (m,), "sensor output (measured force)")
                diags.setdefault("f_measured", []).append(f_meas)
            tau = _controller_output(controller(t, q, v, f_meas), robot.nv, t)
        except KdgcError as exc:
            # SimulationDiverged already reports the time in its message
            if isinstance(exc, SimulationDiverged):
                exc.result = finish(k)
            elif hasattr(exc, "add_note"):
                exc.add_note(f"raised at t = {t:.4f} s of the simulation")
            raise
        out["q"][k], out["v"][k], out["tau"][k], out["f"][k] = q, v, tau, f
        out["p"][k] = plant.tip_translation[:d]
        if R is not None:
            R[k] = plant.tip_rotation
        out["pdot"][k] = J6[robot.rows] @ v
        if records is not None:
            rec_rows[k] = rec_view
        else:
            for key, val in getattr(controller, "diagnostics", {}).items():
                diags.setdefault(key, []).append(val)
        if k == steps:
            break
        q, v = plant.advance(q, v, tau, h, t, substeps)
        if not (np.isfinite(q).all() and np.isfinite(v).all()):
            said = getattr(plant, "warnings", None)  # (MuJoCo) what the engine reported
            # (kdgc's plant) a contact term its RK4 step cannot integrate, else the model's
            limit = getattr(plant, "step_limit", None)
            try:
                limit = None if limit is None or contact is None else \
                    limit(out["q"][k], out["v"][k], h, out["f"][:k + 1],
                          _force_demand(controller, out["t"][:k + 2]))
            except Exception:  # (a diagnosis failing must not hide the divergence)
                limit = None
            exc = SimulationDiverged(t, f"MuJoCo: {said[-1].strip()}" if said else "",
                                     cause=limit or preflight.divergence_cause(verdict))
            exc.result = finish(k + 1)
            raise exc
    res = finish(T)
    # one KdgcWarning, at the caller, if the run exceeded the effort limits or the peak
    # force bound, lost the contact or had links touching the surface
    warn_if_unhealthy(res, stacklevel=2)
    return res
