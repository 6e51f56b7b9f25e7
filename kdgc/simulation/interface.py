"""The robot interface: the few operations a torque-controlled arm offers, the protocol
:func:`kdgc.hardware.run` drives (a robot, :class:`kdgc.hardware.Franka`, or kdgc's own
simulated plants, :class:`kdgc.hardware.SimulatedRobot`).

Units and frames (docs/hardware.md):

* time t [s] since the interface's first state; q [rad], v [rad/s]; torques [N m];
* the wrench is the force [N] and moment [N m] that the **robot applies** on its
  environment at the tip point, in the **world** frame (the robot's base frame; kdgc's
  world is the base of a fixed arm), ordered (fx, fy, fz, mx, my, mz): kdgc's convention
  (docs/conventions.md, "Force f"). An interface whose robot reports the opposite (the
  wrench the environment applies on the robot, e.g. Franka's ``O_F_ext_hat_K``) negates it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from kdgc.errors import ConfigurationError

#: the frames a state's wrench may be given in
WRENCH_FRAMES = ("world",)


@dataclass(slots=True, eq=False)
class RobotState:
    """One state of the arm, as an interface reads it.

    Attributes:
        t: time [s] since the interface's first state (the robot's own clock).
        q: joint positions (nq,) [rad].
        v: joint velocities (n,) [rad/s].
        tau_measured: the measured joint torques (n,) [N m] (Franka: ``tau_J``, which
            holds gravity), or None when the interface has none.
        wrench: the wrench the robot applies at the tip (6,) [N, N m] in ``frame``, or
            None when the interface has no force measurement (the controller gets zero).
        frame: the frame of ``wrench``: "world" (the robot's base frame).
        p, R, pdot: the tip position (d,) [m], rotation (3, 3) and task velocity (m,),
            world, when the interface computed them already (kdgc's simulated plants);
            None on a robot (the loop computes them from q, v after the run).
        tau_applied: the torque (n,) [N m] the robot reports it applied over the period
            that ended at this state, as written (without gravity where the robot adds
            it; Franka: ``tau_J_d``), or None. The loop hands it, with the gravity the robot
            added, to the controller's ``applied()`` before the controller's step, in
            place of the torque it wrote: a robot that applies a command a period late
            (a Franka does, from the next 1 kHz cycle) would otherwise have the
            controller's residual observers read the difference as friction or contact.
    """

    t: float
    q: np.ndarray
    v: np.ndarray
    tau_measured: np.ndarray | None = None
    wrench: np.ndarray | None = None
    frame: str = "world"
    p: np.ndarray | None = None
    R: np.ndarray | None = None
    pdot: np.ndarray | None = None
    tau_applied: np.ndarray | None = None


@runtime_checkable
class RobotInterface(Protocol):
    """What :func:`kdgc.hardware.run` needs of an arm.

    Attributes:
        robot: the kdgc model of the arm (:class:`kdgc.Robot`): its gravity, effort
            limits and kinematics are the loop's.
        dt: the control period [s] (the robot's own rate; Franka: 1e-3).
        adds_gravity: True when the robot adds g(q) to every torque written (Franka does):
            the loop then writes kdgc's τ − g(q).
        gravity_model: optional: the ``pinocchio.Model`` (or a :class:`kdgc.Robot`) whose
            g(q) the robot adds, where that is the robot's own model and not kdgc's (a
            Franka adds its own model's gravity, with the load set on it); without it (or
            None) the loop takes off kdgc's g(q). A model that differs from what the
            robot adds leaves the difference on the arm as a steady torque disturbance.
        effort_limit: the robot's own bound on the written torque (n,) [N m], or None.
        rate_limit: the robot's own bound on the written torque's rate (n,) [N m/s], or
            None.
    """

    robot: object
    dt: float
    adds_gravity: bool
    effort_limit: np.ndarray | None
    rate_limit: np.ndarray | None

    def read_state(self) -> RobotState:
        """The newest state; blocks until the next period's state is there."""

    def write(self, tau: np.ndarray) -> None:
        """Command the torque (n,) [N m] (without gravity when ``adds_gravity``) held for
        the coming period; exactly one write follows every read but the last."""

    def stop(self) -> None:
        """End the run: no torque is written after it (a robot switches to its own
        holding controller; a simulation ends). Called once, also after a fault."""

    def describe(self) -> dict:
        """The interface, JSON-serialisable (kept in ``SimulationResult.meta``)."""


def gravity_model_of(model, nq: int, nv: int, name: str, hint: str = ""):
    """The ``pinocchio.Model`` of the gravity a robot adds (``model``: that model, or a
    :class:`kdgc.Robot` holding it; None stays None: kdgc's own), checked against the arm's
    nq, nv; else a ConfigurationError naming the argument ``name`` (``hint``: where such a
    model comes from, appended to the message)."""
    import pinocchio as pin

    if model is None:
        return None
    got = getattr(model, "model", model)  # (a kdgc.Robot's)
    if not isinstance(got, pin.Model) or (got.nq, got.nv) != (nq, nv):
        raise ConfigurationError(
            f"{name} must be the model of the gravity the robot adds: a kdgc.Robot or a "
            f"pinocchio.Model with the arm's nq = {nq}, nv = {nv}{hint}; got "
            f"{type(model).__name__}"
            + (f" with nq = {got.nq}, nv = {got.nv}" if isinstance(got, pin.Model) else ""))
    return got


def require_interface(interface) -> None:
    """Raise ConfigurationError unless ``interface`` offers the :class:`RobotInterface`."""
    missing = [name for name in ("read_state", "write", "stop")
               if not callable(getattr(interface, name, None))]
    missing += [name for name in ("robot", "dt") if not hasattr(interface, name)]
    if missing:
        raise ConfigurationError(
            f"interface must be a robot interface (kdgc.hardware.RobotInterface: read_state(), "
            f"write(tau), stop(), robot, dt), but {type(interface).__name__} has no "
            f"{', '.join(missing)}; use kdgc.hardware.Franka(...), "
            f"kdgc.hardware.SimulatedRobot(...) or implement the protocol")


def check_state(state, nq: int, nv: int) -> None:
    """Raise ConfigurationError when an interface's first state does not fit the arm."""
    if not isinstance(state, RobotState):
        raise ConfigurationError(
            f"the interface's read_state() returned {type(state).__name__}, not a "
            f"kdgc.hardware.RobotState")
    q, v = np.asarray(state.q), np.asarray(state.v)
    if q.shape != (nq,) or v.shape != (nv,):
        raise ConfigurationError(
            f"the interface's state has q {q.shape} and v {v.shape}, but the arm has nq = {nq}, "
            f"n = {nv}: give the interface the kdgc model of the robot it drives")
    if state.wrench is not None:
        if state.frame not in WRENCH_FRAMES:
            raise ConfigurationError(
                f"the interface's wrench is in frame {state.frame!r}; the loop takes it in "
                f"{', '.join(WRENCH_FRAMES)} (the robot's base frame): turn it there")
        if np.shape(state.wrench) != (6,):
            raise ConfigurationError(
                f"the interface's wrench has shape {np.shape(state.wrench)}, expected (6,) "
                f"(fx, fy, fz [N], mx, my, mz [N m])")
