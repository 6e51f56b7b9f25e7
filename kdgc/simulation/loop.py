"""Closed-loop simulation: Pinocchio forward dynamics (ABA) with the contact
force at the tip, a zero-order-hold controller at ``dt`` and RK4 with
``substeps`` steps per control period.

The loop is the one robots run on (:mod:`kdgc.simulation.control_loop`), with the plant behind the
robot interface (:class:`kdgc.hardware.SimulatedRobot`) and the pass-through safety
(:meth:`kdgc.hardware.Safety.off`): a simulation's torque is applied as the controller
computed it (the effort limits are reported by the health report, not clipped), and a
non-finite torque raises :class:`SimulationDiverged` at once.
"""

from __future__ import annotations

import numpy as np

from kdgc._checks import as_array, as_int, as_scalar
from kdgc.errors import ConfigurationError
from kdgc.robot import Robot, require_robot
from kdgc.simulation import engines, preflight
from kdgc.simulation.contact import Contacts, require_contact_model
from kdgc.simulation.control_loop import control_steps, loop
from kdgc.simulation.report import warn_if_unhealthy
from kdgc.simulation.result import SimulationResult
from kdgc.simulation.safety import Safety
from kdgc.simulation.simulated import SimulatedRobot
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
            ``res.diagnostics["f_measured"]`` the measured one. A sensor with the
            attribute ``needs_state = True`` (:class:`kdgc.WristSensor`) is called
            (t, f_true, robot, q, v, a) -> f_measured instead, a the plant's joint
            acceleration [rad/s²] under the torque held over the last period (None for
            a sensor whose ``needs_acceleration`` is False).
        engine: the plant: "kdgc" (kdgc's own simulator,
            :mod:`kdgc.simulation.engines.kdgc_engine`), "mujoco"
            (a MuJoCo model of the same arm with MuJoCo's own contact solver; the
            contact must be a :class:`SpringDamperContact` on a Plane, Sphere, Cylinder
            or Intersection, docs/mujoco.md) or :class:`kdgc.MuJoCo` options (e.g.
            ``kdgc.MuJoCo(collisions="all")``). ``meta["engine"]`` records it.

    The loop is :mod:`kdgc.simulation.control_loop`'s (the one robots run on) with the pass-through
    safety: ``diagnostics["compute_time"]`` [s] and ``meta["timing"]`` hold the loop's own
    time per control step (the controller and the logging; the engine's integration is
    not in it), printed by ``res.report()``.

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
            f"sensor must be a callable (t, f_true) -> f_measured (e.g. kdgc.ForceSensor, "
            f"kdgc.WristSensor), "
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
    # the plant as a robot interface, on the loop robots run on (kdgc.simulation.control_loop) with
    # the pass-through safety: the torque is applied as computed, a fault raises at once
    plant = SimulatedRobot(robot, contact, engine, dt, substeps, q, v)
    plant.verdict, plant.controller = verdict, controller
    res = loop(plant, controller, robot, steps, dt, Safety.off(), progress=progress,
               sensor=sensor, meta={"duration": duration}, check_first=False)
    # one KdgcWarning, at the caller, if the run exceeded the effort limits, lost the
    # contact or had links touching the surface
    warn_if_unhealthy(res, stacklevel=2)
    return res
