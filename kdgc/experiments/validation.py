"""Validation beyond the paper (docs/conventions.md §4): the Panda on a table, curved
surfaces in closed loop, and any other URDF arm through the same code.

All runs press on a frictionless spring-damper surface (K_env = 1e5 N/m,
D_env = 100 N s/m) while sliding along it, with the null motion maximising
manipulability, 1 kHz control, RK4 with 10 substeps.

Every run starts with the tip on the surface and no force, and its force reference
ramps from zero (an LSPB from 0 N): a reference that starts above zero is a force step,
which the force loop answers at once with its full gain, (1 + K_F) times the step at
the tip, and which drove the joint torques of the first milliseconds to 65 % (Panda)
and 122 % (xArm 7) of the effort limits with a 10 N start (docs/conventions.md §4).
The torques are judged against the effort limits over the whole run, from t = 0.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from kdgc.control.controllers import (
    HybridController,
    HybridGains,
    ImpedanceController,
    ImpedanceParams,
    OSCHybridController,
)
from kdgc.control.gains import OSCGains
from kdgc.control.null_objectives import Manipulability
from kdgc.control.references import LSPB, Arc, HoldOrientation, Quintic
from kdgc.errors import ConfigurationError
from kdgc.experiments.metrics import acceptance_meta, check_acceptance, compute_metrics
from kdgc.ik import solve_position
from kdgc.registry import load_robot
from kdgc.robot import Robot
from kdgc.simulation import SimulationResult, simulate
from kdgc.simulation.contact import SpringDamperContact
from kdgc.surfaces import Plane, Sphere

K_ENV, D_ENV = 1e5, 100.0
#: κ for the Panda: with κ = 100 the initial null error times K_n exceeds joint 2's
#: effort limit at t = 0 (docs/conventions.md §4)
PANDA_KAPPA = 10.0

ACCEPTANCE = {
    "table": {
        "y_err_max": ("<=", 3e-5), "f_err_max": ("<=", 0.02), "f_err_end": ("<=", 2e-3),
        "null_err_max": ("<=", 5e-4), "tau_limit_ratio_after_max": ("<=", 1.0),
    },
    "table_pose": {"ori_err_deg_max": ("<=", 0.01)},
    "table_impedance": {"y_err_max": ("<=", 5e-5), "null_err_max": ("<=", 5e-3),
                        "tau_limit_ratio_after_max": ("<=", 1.0)},
    "arc": {"y_err_max": ("<=", 2e-4), "tau_limit_ratio_after_max": ("<=", 1.0)},
    "other_arm": {"f_err_end": ("<=", 0.05), "tau_limit_ratio_after_max": ("<=", 1.0)},
}

#: an ablation run without the Ė terms passes when its y_err_max is at least this many
#: times that of the same run with them (the expected degradation, measured ~9x and ~14x)
ABLATION_FACTOR = 5.0


def _finish(res: SimulationResult, robot: Robot, name: str, acceptance: dict,
            f_desired=None, **meta) -> SimulationResult:
    m = compute_metrics(res, f_desired=f_desired, effort_limit=robot.effort_limit,
                        tau_from=0.0)  # the whole run: the force ramps from zero
    m["tau_limit_ratio_after_max"] = float(np.max(m["tau_limit_ratio_after"]))
    if res.R is not None:
        ang = np.degrees([np.linalg.norm(pin.log3(res.R[0].T @ R)) for R in res.R])
        late = ang[res.t >= 0.05 - 1e-12]
        m["ori_err_deg_max"] = float(late.max()) if late.size else float("nan")
        m["ori_err_deg_max_all"] = float(ang.max())
    rows = check_acceptance(m, acceptance)
    res.meta.update({"experiment": name, "metrics": m, **meta,
                     "acceptance": acceptance_meta(rows)})
    return res


def ablation_acceptance(ablation: SimulationResult, reference: SimulationResult,
                        factor: float = ABLATION_FACTOR) -> SimulationResult:
    """Judge a run without the Ė terms against the same run with them.

    The ablation is expected to be worse: its ``y_err_max`` must be at least
    ``factor`` times the reference's (instead of below the absolute bound of
    the curved runs); its other thresholds are kept. Replaces
    ``ablation.meta["acceptance"]`` and records ``meta["ablation_of"]``.

    Returns:
        ``ablation``, updated.
    """
    ref_y = reference.meta["metrics"]["y_err_max"]
    acc = {k: v for k, v in ACCEPTANCE["arc"].items() if k != "y_err_max"}
    acc = {"y_err_max": (">=", factor * ref_y), **acc}
    rows = check_acceptance(ablation.meta["metrics"], acc)
    ablation.meta["acceptance"] = acceptance_meta(rows)
    ablation.meta["ablation_of"] = {"experiment": reference.meta.get("experiment"),
                                    "y_err_max": ref_y, "factor": factor}
    return ablation


def table_setup(robot: Robot, controller: str = "hybrid", kappa: float = PANDA_KAPPA,
                q0=None, slide=(0.0, 0.2, 0.0), force=(0.0, 30.0), gains=None,
                stiffness: float = K_ENV, damping: float = D_ENV, friction: float = 0.0,
                dt: float = 1e-3, force_filter=None, normal=None,
                friction_compensation=None):
    """The table experiment before it runs: (controller, contact, q0, f_desired(t) or None).

    The table is at the tool's initial height, material below (normal −z).
    Position: quintic over ``slide`` [m] in 1 s; force: LSPB ``force`` [N] along E_F
    (blend 0.2 s), from zero by default (a start above zero is a force step at t = 0,
    a start-up spike of the torques: see the module's docstring); the "pose" task holds
    the start orientation. The impedance law's
    virtual z is below the table so that its rest force follows the same profile
    (``f_desired(t)`` [N]).

    Args:
        robot: a robot with task "position" or "pose".
        controller: "hybrid", "impedance" or "osc" (:class:`kdgc.OSCHybridController`, the
            operational-space baseline, with the hybrid run's references).
        kappa: manipulability gain κ.
        q0: start configuration (default robot.q0).
        slide: displacement of the tip along the table [m], world frame.
        force: start and end of the pressing force reference [N] (default 0 → 30 N).
        gains: HybridGains / ImpedanceParams (None: the defaults).
        stiffness, damping, friction: the table's K [N/m], D [N s/m] and μ.
        dt: control period [s]; force_filter: the controller's force filter [Hz] or None.
        normal: the hybrid law's normal force estimate (:class:`kdgc.NormalEstimate`) or
            None (the force loop reads the sensor, the default).
        friction_compensation: the controller's ``friction`` (None, "urdf" or a
            :class:`kdgc.JointFriction`: the joints' Coulomb friction in the law's model).
    """
    if robot.position_dim != 3:
        raise ConfigurationError("table_experiment needs a 3-D task ('position' or 'pose')")
    if controller not in ("hybrid", "impedance", "osc"):
        raise ConfigurationError(f"controller must be 'hybrid', 'impedance' or 'osc', got "
                                 f"{controller!r}")
    q0 = robot.q0 if q0 is None else np.asarray(q0, dtype=float)
    s = robot.compute(q0, np.zeros(robot.nv))
    p0 = s.p.copy()
    table = Plane(point=p0, normal=[0.0, 0.0, -1.0])
    contact = SpringDamperContact(table, stiffness, damping, friction=friction)
    slide = np.asarray(slide, dtype=float)
    null = Manipulability(kappa)
    if controller == "hybrid":
        pos = Quintic(p0, p0 + slide, 1.0)
        ctrl = HybridController(robot, table, HybridGains() if gains is None else gains,
                                position=HoldOrientation(pos, s.R) if robot.task == "pose"
                                else pos,
                                force=LSPB([force[0]], [force[1]], 1.0, 0.2), null=null,
                                dt=dt, force_filter=force_filter, normal=normal,
                                friction=friction_compensation)
        return ctrl, contact, q0, None
    if controller == "osc":  # the operational-space baseline: the same references and gains
        pos = Quintic(p0, p0 + slide, 1.0)
        ctrl = OSCHybridController(robot, table, OSCGains() if gains is None else gains,
                                   position=HoldOrientation(pos, s.R) if robot.task == "pose"
                                   else pos, force=LSPB([force[0]], [force[1]], 1.0, 0.2),
                                   null=null, dt=dt, force_filter=force_filter,
                                   friction=friction_compensation)
        return ctrl, contact, q0, None
    params = ImpedanceParams() if gains is None else gains
    k_eff = params.K_F * stiffness / (params.K_F + stiffness)
    depth = LSPB([force[0] / k_eff], [force[1] / k_eff], 1.0, 0.2)
    xy = Quintic(p0[:2], p0[:2] + slide[:2], 1.0)

    def virtual(t):
        (a, ad, add), (z, zd, zdd) = xy(t), depth(t)
        return np.r_[a, p0[2] - z], np.r_[ad, -zd], np.r_[add, -zdd]

    ctrl = ImpedanceController(robot, table, params,
                               position=HoldOrientation(virtual, s.R)
                               if robot.task == "pose" else virtual, null=null, dt=dt,
                               force_filter=force_filter, friction=friction_compensation)
    return ctrl, contact, q0, lambda t: k_eff * depth(t)[0][0]


def table_experiment(robot: Robot, controller: str = "hybrid", kappa: float = PANDA_KAPPA,
                     q0=None, slide=(0.0, 0.2, 0.0), force=(0.0, 30.0),
                     duration: float = 1.5, progress: bool = False,
                     name: str | None = None, friction: float = 0.0,
                     sensor=None, engine="kdgc", normal=None) -> SimulationResult:
    """Any 3-D arm slides on a horizontal table while pressing on it
    (:func:`table_setup`), simulated and judged against the acceptance thresholds.

    Args:
        robot: a robot with task "position" or "pose".
        controller: "hybrid" or "impedance" (virtual z below the table so the
            rest force follows the same profile).
        kappa: manipulability gain κ.
        q0: start configuration (default robot.q0).
        slide: displacement of the tip along the table [m], world frame.
        force: start and end of the pressing force reference [N] (default 0 → 30 N,
            ramped from zero).
        duration: simulated time [s].
        friction: Coulomb coefficient μ of the table (0: frictionless).
        sensor: optional force sensor model (e.g. :class:`kdgc.ForceSensor`).
        engine: "kdgc", "mujoco" or :class:`kdgc.MuJoCo` options (:func:`kdgc.simulate`).
        normal: the hybrid law's normal force estimate (:class:`kdgc.NormalEstimate`) or
            None (the default: the force loop reads the sensor).
    """
    ctrl, contact, q0, f_of_t = table_setup(robot, controller, kappa, q0, slide, force,
                                            friction=friction, normal=normal)
    if controller == "hybrid":
        acc = dict(ACCEPTANCE["table"])
        if robot.task == "pose":
            acc.update(ACCEPTANCE["table_pose"])
        f_desired = None
    else:
        acc = dict(ACCEPTANCE["table_impedance"])
        f_desired = np.array([[f_of_t(t)] for t in np.arange(
            int(round(duration / 1e-3)) + 1) * 1e-3])
    res = simulate(robot, ctrl, contact, q0=q0, duration=duration, progress=progress,
                   sensor=sensor, engine=engine)
    res.meta["friction"] = friction
    return _finish(res, robot, name or f"{robot.name}_table/{robot.task}/{controller}", acc,
                   f_desired=f_desired, kappa=kappa, controller=controller)


def panda_table(task: str = "position", controller: str = "hybrid",
                kappa: float = PANDA_KAPPA, progress: bool = False, friction: float = 0.0,
                sensor=None, slide=(0.0, 0.2, 0.0), engine="kdgc",
                normal=None) -> SimulationResult:
    """The Panda slides 0.2 m along +y on a table while pressing 0 → 30 N
    (docs/conventions.md §4).

    Args:
        task: "position" (m = 3, r = 4) or "pose" (m = 6, r = 1, orientation held).
        controller: "hybrid" or "impedance".
        kappa: manipulability gain (10: see :data:`PANDA_KAPPA`).
        friction: Coulomb coefficient μ of the table (0: frictionless).
        sensor: optional force sensor model (e.g. :class:`kdgc.ForceSensor`).
        slide: displacement of the tip along the table [m], world frame.
        engine: "kdgc", "mujoco" or :class:`kdgc.MuJoCo` options (:func:`kdgc.simulate`).
        normal: the hybrid law's normal force estimate (:class:`kdgc.NormalEstimate`) or
            None (the default: the force loop reads the sensor).
    """
    if task not in ("position", "pose"):
        raise ConfigurationError(f"task must be 'position' or 'pose', got {task!r}")
    robot = load_robot("panda", task=task)
    return table_experiment(robot, controller, kappa, progress=progress, slide=slide,
                            name=f"panda_table/{task}/{controller}", friction=friction,
                            sensor=sensor, engine=engine, normal=normal)


def planar_arc(use_Edot: bool = True, kappa: float = 100.0,
               progress: bool = False, engine="kdgc") -> SimulationResult:
    """The planar arm follows an arc of a circular obstacle while pressing on it.

    Disc obstacle: center (0.7, 0) m, radius 0.3 m; the tip goes from the
    angle π + 0.5 to π − 0.5 rad (through (0.4, 0) m) in 1 s (quintic), pressing
    0 → 50 N (ramped from zero). ``use_Edot=False`` drops the Ė terms (ablation).
    """
    robot = load_robot("planar3")
    c, R = np.array([0.7, 0.0]), 0.3
    disc = Sphere(center=c, radius=R)
    arc = Arc(center=c, radius=R, start_angle=np.pi + 0.5, goal_angle=np.pi - 0.5, duration=1.0)
    q0 = solve_position(robot, arc(0.0)[0], robot.q0)
    ctrl = HybridController(robot, disc, HybridGains(), position=arc,
                            force=LSPB([0.0], [50.0], 1.0, 0.2), null=Manipulability(kappa),
                            use_Edot=use_Edot)
    res = simulate(robot, ctrl, SpringDamperContact(disc, K_ENV, D_ENV), q0=q0, duration=1.5,
                   progress=progress, engine=engine)
    return _finish(res, robot, f"planar_arc/{'with' if use_Edot else 'without'}_Edot",
                   ACCEPTANCE["arc"], use_Edot=use_Edot)


def panda_sphere(use_Edot: bool = True, kappa: float = PANDA_KAPPA,
                 progress: bool = False, engine="kdgc") -> SimulationResult:
    """The Panda ("position") slides over the top of a ball of radius 0.3 m
    along a great-circle arc (0.6 rad, ≈ 0.17 m along +y) pressing 0 → 30 N (ramped
    from zero)."""
    robot = load_robot("panda", task="position")
    s = robot.compute(robot.q0, np.zeros(robot.nv))
    R = 0.3
    c = s.p - np.array([0.0, 0.0, R])
    ball = Sphere(center=c, radius=R)
    arc = Arc(center=c, radius=R, start_angle=np.pi / 2, goal_angle=np.pi / 2 - 0.6,
              duration=1.0, u=[0.0, 1.0, 0.0], w=[0.0, 0.0, 1.0])
    ctrl = HybridController(robot, ball, HybridGains(), position=arc,
                            force=LSPB([0.0], [30.0], 1.0, 0.2), null=Manipulability(kappa),
                            use_Edot=use_Edot)
    res = simulate(robot, ctrl, SpringDamperContact(ball, K_ENV, D_ENV), duration=1.5,
                   progress=progress, engine=engine)
    return _finish(res, robot, f"panda_sphere/{'with' if use_Edot else 'without'}_Edot",
                   ACCEPTANCE["arc"], use_Edot=use_Edot)


def other_arm_table(progress: bool = False, engine="kdgc") -> SimulationResult:
    """The UFactory xArm 7 from example-robot-data runs the table experiment,
    loaded with :meth:`Robot.from_urdf` and nothing arm-specific."""
    from kdgc.registry import example_robot_data_share

    share = example_robot_data_share()
    robot = Robot.from_urdf(share / "example-robot-data/robots/xarm_description/urdf/xarm7.urdf",
                            tip_frame="link_eef", task="position", package_dirs=[share],
                            q0=[0.0, -0.3, 0.0, 0.9, 0.0, 1.2, 0.0], name="xarm7")
    res = table_experiment(robot, "hybrid", PANDA_KAPPA, progress=progress,
                           name="xarm7_table/position/hybrid", engine=engine)
    acc = check_acceptance(res.meta["metrics"], ACCEPTANCE["other_arm"])
    res.meta["acceptance"] = acceptance_meta(acc)
    return res
