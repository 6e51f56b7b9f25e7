"""The paper's numerical experiment: the planar 3-DOF arm slides along a
frictionless wall at x = 0.4 m while pressing on it (docs/conventions.md §3).

* position reference (0.4, −0.4) → (0.4, 0.4) m in 1 s, quintic time scaling;
* hybrid: force reference 10 → 50 N (LSPB, blend 0.2 s), gains K_P = 1000,
  D_P = 50, I_P = 5, K_F = 10, I_F = 10, K_n = 100, I_n = 0, the measured force fed
  through along E_P as in eq. (22) (``tangential=None``, not the controllers' default
  observer);
* impedance: virtual x-reference 0.41 → 0.46 m (same LSPB timing), K_P = 1000,
  D_P = 22, M_P = 1, K_F = 1000, D_F = 100, M_F = 5, K_n = 100, D_n = 1;
* null motion maximising manipulability, κ = 100; wall K_env = 1e5 N/m,
  D_env = 100 N s/m; 1 kHz control, RK4 with 10 substeps, 1.5 s.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from kdgc.control.controllers import (
    HybridController,
    HybridGains,
    ImpedanceController,
    ImpedanceParams,
    OSCHybridController,
)
from kdgc.control.gains import OSCGains
from kdgc.control.null_objectives import Manipulability
from kdgc.control.references import LSPB, Quintic, StackedReference
from kdgc.errors import ConfigurationError
from kdgc.experiments.metrics import acceptance_meta, check_acceptance, compute_metrics
from kdgc.registry import load_robot
from kdgc.simulation import SimulationResult, simulate
from kdgc.simulation.contact import SpringDamperContact
from kdgc.surfaces import Plane

WALL_X = 0.4  # [m]
K_ENV = 1e5  # [N/m]
D_ENV = 100.0  # [N s/m]
KINDS = ("hybrid", "impedance")
#: what paper_setup builds: the paper's two laws, and the operational-space baseline
SETUP_KINDS = (*KINDS, "osc")

#: the paper's gains of the hybrid law (eqs. 36-38) and target impedances (eqs. 28-30)
PAPER_HYBRID_GAINS = HybridGains(K_P=1000, D_P=50, I_P=5, K_F=10, I_F=10, K_n=100, I_n=0)
PAPER_IMPEDANCE_PARAMS = ImpedanceParams(K_P=1000, D_P=22, M_P=1, K_F=1000, D_F=100, M_F=5,
                                         K_n=100, D_n=1)

#: the bounds each shipped run is held to (checked by the tests, printed by the CLI)
ACCEPTANCE = {
    "hybrid": {
        "y_err_max": ("<=", 5e-5), "y_err_rms": ("<=", 2e-5),
        "f_err_max": ("<=", 1.5), "f_err_rms": ("<=", 0.2), "f_err_end": ("<=", 0.01),
        "null_err_max": ("<=", 0.05), "null_err_end": ("<=", 1e-4),
    },
    "impedance": {
        "y_err_max": ("<=", 5e-5), "null_err_max": ("<=", 5e-3),
        # f_end: filled in with K_F K_env / (K_F + K_env) (x_v,end − 0.4) ± 0.05 N
    },
}


#: on MuJoCo's contact (engine="mujoco", frictionless): twice the bounds of the hybrid
#: run, and the impedance end force within 1 % of the rest force
ACCEPTANCE_MUJOCO = {
    "hybrid": {"y_err_max": ("<=", 1e-4), "f_err_rms": ("<=", 0.4), "f_err_end": ("<=", 0.02),
               "null_err_max": ("<=", 0.1)},
    "impedance": {"y_err_max": ("<=", 1e-4), "null_err_max": ("<=", 1e-2)},
}


def wall_static_force(K_F: float, x_virtual: np.ndarray) -> np.ndarray:
    """Rest force of the impedance loop against the wall [N]:
    K_F K_env / (K_F + K_env) · (x_v − 0.4), zero where x_v ≤ 0.4 m."""
    return K_F * K_ENV / (K_F + K_ENV) * np.clip(np.asarray(x_virtual) - WALL_X, 0.0, None)


def paper_setup(kind: str = "hybrid", kappa: float = 100.0, backend: str = "auto",
                friction: float = 0.0, gains=None, stiffness: float = K_ENV,
                damping: float = D_ENV, force=(10.0, 50.0), virtual=(0.41, 0.46),
                dt: float = 1e-3, force_filter=None, robot=None, tangential=None,
                normal=None):
    """The paper's wall experiment before it runs: (robot, controller, contact).

    Args:
        kind: "hybrid" (Fig. 3), "impedance" (Fig. 4) or "osc" (the operational-space
            baseline, :class:`kdgc.OSCHybridController`, with the hybrid run's references
            and gain numbers).
        kappa: manipulability gain κ of eq. (35).
        backend: the controller's backend ("auto", "numpy" or "numba").
        friction: Coulomb coefficient μ of the wall (0: the paper's frictionless wall).
        gains: HybridGains / ImpedanceParams (None: the paper's).
        stiffness, damping: the wall's K_env [N/m] and D_env [N s/m].
        force: (start, end) of the hybrid law's force reference along E_F [N].
        virtual: (start, end) x of the impedance law's virtual trajectory [m].
        dt: control period [s]; force_filter: the controller's force filter [Hz] or None.
        robot: the arm (None: the paper's planar3).
        tangential: the hybrid law's tangential force estimate (None: the paper's eq. 22,
            the measured force fed through; ``kdgc.control.controllers.TANGENTIAL`` is the
            controllers' default observer, docs/conventions.md §2.12).
        normal: the hybrid law's normal force estimate (:class:`kdgc.NormalEstimate`, §2.13)
            or None (the paper's force loop, which reads the sensor).

    The controller records diagnostics (the figures need them); simulate it with
    ``kdgc.simulate(robot, ctrl, contact, duration=1.5, dt=1e-3, substeps=10)``.
    """
    if kind not in SETUP_KINDS:
        raise ConfigurationError(f"unknown experiment '{kind}'; choose one of "
                                 f"{', '.join(SETUP_KINDS)}")
    robot = load_robot("planar3") if robot is None else robot
    wall = Plane(point=[WALL_X, 0.0], normal=[1.0, 0.0])
    contact = SpringDamperContact(wall, stiffness=stiffness, damping=damping, friction=friction)
    null = Manipulability(kappa=kappa)
    y_ref = Quintic(start=[-0.4], goal=[0.4], duration=1.0)
    if kind == "hybrid":
        ctrl = HybridController(
            robot, wall, gains=PAPER_HYBRID_GAINS if gains is None else gains,
            position=Quintic(start=[0.4, -0.4], goal=[0.4, 0.4], duration=1.0),
            force=LSPB(start=[force[0], 0.0], goal=[force[1], 0.0], duration=1.0, blend=0.2),
            null=null, dt=dt, backend=backend, force_filter=force_filter,
            tangential=tangential, normal=normal)
    elif kind == "osc":  # the operational-space baseline, with the paper's gain numbers
        ctrl = OSCHybridController(
            robot, wall, gains=OSCGains(**asdict(PAPER_HYBRID_GAINS)) if gains is None else gains,
            position=Quintic(start=[0.4, -0.4], goal=[0.4, 0.4], duration=1.0),
            force=LSPB(start=[force[0], 0.0], goal=[force[1], 0.0], duration=1.0, blend=0.2),
            null=null, dt=dt, backend=backend, force_filter=force_filter)
    else:
        x_virtual = LSPB(start=[virtual[0]], goal=[virtual[1]], duration=1.0, blend=0.2)
        ctrl = ImpedanceController(
            robot, wall, params=PAPER_IMPEDANCE_PARAMS if gains is None else gains,
            position=StackedReference(x_virtual, y_ref), null=null, dt=dt, backend=backend,
            force_filter=force_filter)
    return robot, ctrl, contact


def paper_wall(kind: str = "hybrid", duration: float = 1.5, kappa: float = 100.0,
               progress: bool = False, substeps: int = 10, friction: float = 0.0,
               sensor=None, engine="kdgc", tangential=None,
               normal=None) -> SimulationResult:
    """Run the paper's wall experiment.

    Args:
        kind: "hybrid" (Fig. 3) or "impedance" (Fig. 4).
        duration: simulated time [s] (the references end at 1 s).
        kappa: manipulability gain κ of eq. (35).
        progress: show a progress bar.
        substeps: RK4 steps per 1 ms control period.
        friction: Coulomb coefficient μ of the wall (0: the paper's frictionless wall).
        sensor: optional force sensor model (e.g. :class:`kdgc.ForceSensor`).
        engine: "kdgc", "mujoco" or :class:`kdgc.MuJoCo` options (see
            :func:`kdgc.simulate`); on MuJoCo the thresholds are
            :data:`ACCEPTANCE_MUJOCO`.
        tangential: the hybrid law's tangential estimate (None: the paper's eq. 22; see
            :func:`paper_setup`).
        normal: the hybrid law's normal force estimate (None: the paper's force loop; see
            :func:`paper_setup`).

    Returns:
        The :class:`SimulationResult`; ``meta["metrics"]`` holds the metrics and
        ``meta["acceptance"]`` the comparison with the thresholds.
    """
    robot, ctrl, contact = paper_setup(kind, kappa, friction=friction, tangential=tangential,
                                       normal=normal)
    res = simulate(robot, ctrl, contact, q0=robot.q0, duration=duration, dt=1e-3,
                   substeps=substeps, progress=progress, sensor=sensor, engine=engine)
    on_mujoco = res.meta.get("engine") == "mujoco"
    acceptance = dict((ACCEPTANCE_MUJOCO if on_mujoco else ACCEPTANCE)[kind])
    f_desired = None
    if kind == "impedance":
        xv = res.diagnostics["p_d"][:, 0]
        f_desired = wall_static_force(ctrl.params.K_F, xv)[:, None]
        res.diagnostics["f_F_d"] = f_desired
        target = float(f_desired[-1, 0])
        acceptance["f_end"] = ("near", target, 0.01 * target if on_mujoco else 0.05)
    metrics = compute_metrics(res, f_desired=f_desired, effort_limit=robot.effort_limit)
    rows = check_acceptance(metrics, acceptance)
    res.meta.update({
        "experiment": f"paper_wall/{kind}", "kind": kind, "kappa": kappa, "friction": friction,
        "metrics": metrics,
        "acceptance": acceptance_meta(rows),
    })
    return res
