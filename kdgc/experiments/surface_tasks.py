"""The surface task from free space (issue 25, docs/surface_tasks.md): the Panda with a
0.1 m, 0.5 kg tool wipes a raster over a ball (from 2 cm above it) and over a post (from
2 cm beside it), "pose" task, 10 N at 5 cm/s, μ = 0.3, on either engine; with or without
a wrist force-torque sensor between the flange and the tool.

:func:`wipe_setup` builds the run (robot, controller, contact, start configuration,
duration), :func:`wipe` runs it and :func:`task_metrics` measures it against
:data:`ACCEPTANCE`: after the first contact plus :data:`SETTLE` until the pattern ends,
the tool centre point's distance from the pattern's point along the surface, the force
along the normal against its 10 N, the tool axis against the normal; over the whole run
the largest contact force (the impact) and |τ| against the effort limits.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from kdgc.control.controllers import HybridController, ImpedanceController
from kdgc.control.patterns import Raster
from kdgc.control.tasks import SurfaceTask
from kdgc.errors import ConfigurationError
from kdgc.ik import solve_pose
from kdgc.registry import load_robot
from kdgc.simulation import simulate
from kdgc.simulation.contact import SpringDamperContact
from kdgc.simulation.wrist import WristSensor, identify_payload
from kdgc.surfaces import Cylinder, Sphere
from kdgc.tool import Tool

#: the tool: its centre point 0.1 m along the flange's axis, 0.5 kg, its centre of mass
#: 7.5 cm along the axis (below a 5 cm sensor)
TOOL_OFFSET, TOOL_MASS, TOOL_COM = (0.0, 0.0, 0.1), 0.5, (0.0, 0.0, 0.075)
#: the task: a raster of PASSES passes PITCH apart, WIDTH wide, at FORCE and SPEED
FORCE, SPEED, WIDTH, PITCH, PASSES = 10.0, 0.05, 0.08, 0.02, 5
#: the start's distance from the surface along the normal [m]; Coulomb friction μ
GAP, MU = 0.02, 0.3
#: the ball's radius, the post's radius [m]
BALL_RADIUS, POST_RADIUS = 0.2, 0.1
#: the wrist sensor: 5 cm from the flange (panda_link8) along its axis, turned 30° about
#: it, a bias of 2 N on its z force axis (and 0.01-0.03 N m on the moments), noise σ of a
#: real sensor for the identification (0.1 N, 0.01 N m)
FLANGE = "panda_link8"
SENSOR_OFFSET = (0.0, 0.0, 0.05, 0.0, 0.0, np.pi / 6)
SENSOR_BIAS = (0.0, 0.0, 2.0, 0.02, -0.01, 0.03)
SENSOR_NOISE = (0.1, 0.1, 0.1, 0.01, 0.01, 0.01)
#: the metrics are taken from the first contact plus SETTLE [s] to the pattern's end; the
#: impact is the largest contact force over the first IMPACT [s] of the contact
SETTLE, IMPACT = 0.2, 0.02
#: the issue's bounds: tracking [m], force [N] (within it of FORCE), tool axis [deg],
#: impact [N], effort ratio [-]
ACCEPTANCE = {"tracking_max": 1e-4, "force_err_max": 0.1, "axis_angle_max_deg": 0.2,
              "peak_force": 15.0, "effort_ratio_max": 1.0}
#: the Panda's start for a tool pointing forward (+x), from which the post's start pose is
#: solved (its q6 half a turn from q0's)
_FORWARD = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 3.14, 0.785])


def panda_with_tool():
    """The Panda ("pose" task) with the tool of :data:`TOOL_OFFSET`, :data:`TOOL_MASS`."""
    return load_robot("panda", task="pose", load_visuals=False,
                      tool=Tool(TOOL_OFFSET, mass=TOOL_MASS, com=TOOL_COM))


def wrist_sensor(estimate=None, noise_std=0.0, seed=0) -> WristSensor:
    """The wrist sensor of :data:`SENSOR_OFFSET` with the tool as its payload (the tool's
    mass and centre of mass in the sensor frame) and :data:`SENSOR_BIAS`."""
    off = pin.SE3(pin.rpy.rpyToMatrix(*SENSOR_OFFSET[3:]), np.array(SENSOR_OFFSET[:3]))
    com = off.actInv(np.array(TOOL_COM))  # the tool's centre of mass in the sensor frame
    return WristSensor(offset=SENSOR_OFFSET, frame=FLANGE, bias=SENSOR_BIAS,
                       payload=(TOOL_MASS, com), noise_std=noise_std, seed=seed,
                       estimate=estimate)


def identified_sensor(robot, seed: int = 1) -> WristSensor:
    """The wrist sensor with its payload and bias identified (kdgc.identify_payload) under
    :data:`SENSOR_NOISE` at the default poses, then read without noise."""
    est = identify_payload(robot, wrist_sensor(noise_std=SENSOR_NOISE, seed=seed))
    return wrist_sensor(estimate=est)


def uncompensated_sensor() -> WristSensor:
    """The wrist sensor read without any compensation: no payload, no bias removed."""
    return wrist_sensor(estimate=(0.0, np.zeros(3), np.zeros(6)))


def _post_rotation(n: np.ndarray) -> np.ndarray:
    """The tool's rotation at the post's start: its axis along n (horizontal), its x axis
    up (the Panda's wrist half a turn from q0's)."""
    up = np.array([0.0, 0.0, 1.0])
    return np.column_stack((up, np.cross(n, up), n))


def wipe_task(surface: str = "ball", passes: int = PASSES, **kw):
    """(surface, task, its start placement) of the issue's wipe: on "ball" a Sphere of
    radius 0.2 m whose top is 2 cm below the Panda's tool at q0, the raster centred on the
    top, the tool's axis along the normal from its start; on "post" a vertical Cylinder of
    radius 0.1 m in front of the arm, the raster's passes around it, started 2 cm beside
    it with the tool horizontal (a fixed tool rotation in the surface frame). ``kw`` go
    to :class:`SurfaceTask`."""
    robot = panda_with_tool()
    tip = robot.tip_placement(robot.q0).translation
    origin = (-0.5 * WIDTH, -0.5 * PITCH * (passes - 1))
    pattern = Raster(WIDTH, PITCH, passes, origin=origin)
    if surface == "ball":
        surf = Sphere(tip - [0.0, 0.0, GAP + BALL_RADIUS], BALL_RADIUS)
        task = SurfaceTask(surf, pattern, tip - [0.0, 0.0, GAP], **kw)
    elif surface == "post":
        centre = np.array([0.45 + GAP + POST_RADIUS, 0.0, 0.0])
        surf = Cylinder(centre, [0.0, 0.0, 1.0], POST_RADIUS)
        origin_3d = [centre[0] - POST_RADIUS, 0.0, 0.75]
        probe = SurfaceTask(surf, pattern, origin_3d)
        task = SurfaceTask(surf, pattern, origin_3d, rotation=_post_rotation(probe.normal),
                           **kw)
    else:
        raise ConfigurationError(f"surface must be 'ball' or 'post', got {surface!r}")
    return surf, task, task.start_pose(GAP)


def wipe_setup(surface: str = "ball", passes: int = PASSES, law: str = "hybrid",
               sensor=None, friction: float = MU, **kw):
    """(robot, controller, contact, q0, duration, task) of the wipe (:func:`wipe_task`):
    the start configuration solved for the start placement (kdgc.ik.solve_pose), the
    contact a spring-damper (1e5 N/m, 100 N s/m) with Coulomb friction ``friction``, the
    duration the task's expected one plus 0.2 s. ``sensor`` is unused here (it goes to
    simulate)."""
    robot = panda_with_tool()
    surf, task, start = wipe_task(surface, passes, **kw)
    q_init = robot.q0 if surface == "ball" else _FORWARD
    q0 = solve_pose(robot, start, q_init)
    if law == "hybrid":
        ctrl = HybridController(robot, surf, task=task)
    elif law == "impedance":
        ctrl = ImpedanceController(robot, surf, task=task)
    else:
        raise ConfigurationError(f"law must be 'hybrid' or 'impedance', got {law!r}")
    contact = SpringDamperContact(surf, 1e5, 100.0, friction=friction)
    duration = round(task.expected_duration(GAP) + 0.2, 3)
    return robot, ctrl, contact, q0, duration, task


def wipe(surface: str = "ball", engine="kdgc", passes: int = PASSES, sensor=None,
         law: str = "hybrid", **kw):
    """The wipe run (:func:`wipe_setup`) on ``engine``, its metrics (:func:`task_metrics`)
    in ``res.meta["task_metrics"]``."""
    robot, ctrl, contact, q0, duration, task = wipe_setup(surface, passes, law, **kw)
    res = simulate(robot, ctrl, contact, q0=q0, duration=duration, engine=engine,
                   sensor=sensor)
    res.meta["experiment"] = f"surface task: raster on the {surface}"
    res.meta["task_metrics"] = task_metrics(res, task, ctrl)
    return res


def task_metrics(res, task: SurfaceTask, ctrl=None) -> dict:
    """The wipe's numbers: from the first contact plus :data:`SETTLE` to the pattern's end,
    ``tracking_max`` [m] (the tip's distance from the pattern's point p_d, the path at t −
    t_p, along the surface: p − p_d without its component along the normal at p_d),
    ``force_min``, ``force_max`` [N] and ``force_err_max`` [N] (the contact force along
    the normal at the tip, against the task's force), ``axis_angle_max_deg`` (the tool
    axis, the tip's z, against the normal at the tip); over the whole run
    ``peak_force`` [N] (max ‖f‖: the press's ramp's overshoot), ``impact_peak`` [N] (max
    ‖f‖ over the first :data:`IMPACT` of the contact), ``effort_ratio_max`` and
    ``effort_ratio_first`` (max |τ|/effort limit over the run and its first 0.1 s); the
    phase times [s] (``res.meta["phases"]``), the landing point's distance from the
    pattern's start [m], and ``reference_gap`` [m], the step's p_d against the path
    evaluated at t − t_p in Python."""
    phases = res.meta.get("phases") or (ctrl.task_state["times"] if ctrl is not None else None)
    if not phases or phases.get("press") is None:
        raise ConfigurationError("the run never touched the surface: no task metrics")
    t = res.t
    t_c, t_p, t_r = phases["press"], phases["pattern"], phases["retract"]
    win = (t >= t_c + SETTLE) & (t <= t_r)
    surf = task.surface
    pd = np.array([task.path(max(tk - t_p, 0.0))[0] if tk >= t_p else task.start
                   for tk in t[win]])
    gap = float(np.abs(pd - res.diagnostics["p_d"][win, :3]).max())
    n_d = np.array([surf.jacobian(x)[0] for x in pd])
    n_d /= np.linalg.norm(n_d, axis=1)[:, None]
    err = res.p[win] - pd
    tangential = err - np.einsum("ij,ij->i", err, n_d)[:, None] * n_d
    n = np.array([surf.jacobian(x)[0] for x in res.p[win]])
    n /= np.linalg.norm(n, axis=1)[:, None]
    f_n = np.einsum("ij,ij->i", res.f[win, :3], n)
    cos = np.clip(np.einsum("ij,ij->i", res.R[win][:, :, 2], n), -1.0, 1.0)
    fnorm = np.linalg.norm(res.f[:, :3], axis=1)
    impact = (t >= t_c) & (t <= t_c + IMPACT)
    lim = res.effort_limit
    ratio = np.abs(res.tau) / lim
    first = t <= 0.1 + 1e-12
    landing = np.asarray(res.meta.get("contact_point") if res.meta.get("contact_point")
                         is not None else ctrl.task_state["contact_point"])
    return {
        "tracking_max": float(np.linalg.norm(tangential, axis=1).max()),
        "tracking_rms": float(np.sqrt(np.mean(np.sum(tangential**2, axis=1)))),
        "force_min": float(f_n.min()), "force_max": float(f_n.max()),
        "force_err_max": float(np.abs(f_n - task.force).max()),
        "axis_angle_max_deg": float(np.degrees(np.arccos(cos)).max()),
        "peak_force": float(fnorm.max()), "impact_peak": float(fnorm[impact].max()),
        "effort_ratio_max": float(ratio.max()), "effort_ratio_first": float(ratio[first].max()),
        "landing_offset": float(np.linalg.norm(landing - task.start)),
        "reference_gap": gap, **{f"t_{k}": v for k, v in phases.items()},
    }
