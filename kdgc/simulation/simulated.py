"""kdgc's simulated plants (kdgc's own RK4 engine and MuJoCo) behind the robot interface:
the robot :func:`kdgc.simulate` runs on, and a robot to try :func:`kdgc.hardware.run` and
its safety layer on without one."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from kdgc._checks import as_array, as_int, as_scalar
from kdgc.errors import ConfigurationError, SimulationDiverged
from kdgc.robot import require_robot
from kdgc.simulation import engines, preflight
from kdgc.simulation.interface import RobotState


def force_demand(controller, times) -> float:
    """The largest force [N] the controller's force reference asks for at ``times`` (0
    without one, or where it cannot be evaluated)."""
    ref = getattr(controller, "force", None)
    if ref is None or not callable(ref):
        return 0.0
    try:
        return max(float(np.linalg.norm(np.asarray(ref(float(t))[0], dtype=float)))
                   for t in times)
    except Exception:  # noqa: BLE001 (a user reference failing: no demand to report)
        return 0.0


class SimulatedRobot:
    """A simulated arm as a :class:`kdgc.hardware.RobotInterface`.

    Every ``write(τ)`` holds τ for one period ``dt`` while the engine integrates
    (``substeps`` RK4 steps on kdgc's engine, MuJoCo's own steps on MuJoCo); every
    ``read_state()`` returns the state at t = k·dt with the contact wrench the robot
    applies at the tip (world frame) and the tip's kinematics. The plant does not add
    gravity (``adds_gravity = False``): the torque written is the whole joint torque.

    Args:
        robot: the arm (its Pinocchio model is the plant's).
        contact: a contact model (e.g. :class:`kdgc.SpringDamperContact`) or None.
        engine: "kdgc", "mujoco" or :class:`kdgc.MuJoCo` options (see :func:`kdgc.simulate`).
        dt: the control period [s].
        substeps: RK4 steps per period on kdgc's engine (an integer >= 1).
        q0, v0: the initial state (default robot.q0 and zero) [rad, rad/s].

    Attributes:
        tau_measured is None in its states (a simulation measures no joint torque).
    """

    adds_gravity = False
    effort_limit = None
    rate_limit = None

    def __init__(self, robot, contact=None, engine="kdgc", dt: float = 1e-3,
                 substeps: int = 10, q0=None, v0=None):
        robot = require_robot(robot)
        self.robot, self.contact = robot, contact
        self.dt = as_scalar(dt, "dt")
        if not self.dt > 0:
            raise ConfigurationError(f"dt must be > 0 [s], got {dt}")
        self.substeps = as_int(substeps, "substeps", minimum=1)
        self.engine = engines.resolve(engine)
        self.q = as_array(robot.q0 if q0 is None else q0, (robot.nq,), "q0").copy()
        self.v = as_array(np.zeros(robot.nv) if v0 is None else v0, (robot.nv,), "v0").copy()
        self.plant = self.engine.plant(robot, contact, self.dt, self.substeps)
        self.verdict = None  # the pre-flight verdict, for the cause of a divergence
        self.controller = None  # (set by simulate) its force reference, for that cause too
        self._forces = []  # the sampled forces the robot applied (world axes) [N]
        self._k = 0
        self._t = 0.0
        self._h = self.dt / self.substeps
        self._m, self._d, self._rows = robot.task_dim, robot.position_dim, robot.rows
        self._R = robot.task == "pose"
        self.contact_report = getattr(self.plant, "contact_report", None)
        self._tau = None  # the torque held over the last period (None before the first)

    def read_state(self) -> RobotState:
        """The state at t = k·dt: q, v, the wrench the robot applies (world), the tip."""
        plant, q, v = self.plant, self.q, self.v
        self._t = t = self._k * self.dt
        f_pos, J6 = plant.observe(q, v, t)
        wrench = None
        if self.contact is not None:
            wrench = np.zeros(6)
            if plant.trusted_force:
                wrench[self._rows[:f_pos.shape[0]]] = f_pos
            else:
                wrench[:self._d] = as_array(f_pos, (self._d,), "contact force")
            self._forces.append(wrench[:self._d])
        return RobotState(t, q, v, None, wrench, "world", plant.tip_translation[:self._d],
                          plant.tip_rotation if self._R else None, J6[self._rows] @ v)

    def write(self, tau) -> None:
        """Hold τ (n,) [N m] over the period: the engine advances to t + dt.

        Raises:
            SimulationDiverged: the state became non-finite.
        """
        t = self._t
        q, v = self.plant.advance(self.q, self.v, tau, self._h, t, self.substeps)
        if not (np.isfinite(q).all() and np.isfinite(v).all()):
            said = getattr(self.plant, "warnings", None)  # (MuJoCo) what the engine reported
            raise SimulationDiverged(t, f"MuJoCo: {said[-1].strip()}" if said else "",
                                     cause=self._step_limit(t) or
                                     preflight.divergence_cause(self.verdict))
        self.q, self.v = q, v
        self._tau = tau
        self._k += 1

    def acceleration(self) -> np.ndarray:
        """The joint acceleration q̈ (n,) [rad/s²] at the last state read, under the torque
        held over the period that ended there and the contact (the left limit at t_k: what
        the arm's acceleration is when the state is sampled, before the new torque); before
        the first write under g(q) (the arm held against gravity). The engine's own
        dynamics: kdgc's plant's ABA, MuJoCo's qacc. For a sensor that declares
        ``needs_state`` (kdgc.WristSensor: its payload's inertia)."""
        tau = self._tau
        if tau is None:
            model = self.robot.model
            tau = pin.computeGeneralizedGravity(model, model.createData(), self.q).copy()
        return np.array(self.plant.acceleration(self.q, self.v, tau, self._t), dtype=float)

    def _step_limit(self, t: float) -> str | None:
        """(kdgc's plant) the contact term its RK4 step cannot integrate, for the message
        of a divergence, or None (then the stability model's verdict is the cause)."""
        limit = getattr(self.plant, "step_limit", None)
        if limit is None or self.contact is None:
            return None
        try:
            times = np.arange(self._k + 2) * self.dt
            forces = np.array(self._forces) if self._forces else np.zeros((1, self._d))
            return limit(self.q, self.v, self._h, forces,
                         force_demand(self.controller, times))
        except Exception:  # noqa: BLE001 (a diagnosis failing must not hide the divergence)
            return None

    def stop(self) -> None:
        """The end of the run (nothing to do for a simulation)."""

    def describe(self) -> dict:
        """The engine's description and the substeps (kept in ``meta``)."""
        return {"substeps": self.substeps, **self.engine.describe()}
