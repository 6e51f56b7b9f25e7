"""kdgc on a robot: a Franka through pylibfranka (:class:`Franka`, the ``kdgc[franka]``
extra), and the names a robot run needs: the control loop with its safety layer
(:func:`run`), the robot interface it drives (:class:`RobotInterface`,
:class:`RobotState`) and kdgc's simulated plants behind it (:class:`SimulatedRobot`).

The loop is the one :func:`kdgc.simulate` runs on, so it lives in the layer below
(:mod:`kdgc.simulation.control_loop`, :mod:`kdgc.simulation.safety`,
:mod:`kdgc.simulation.interface`); this package adds the robots. docs/hardware.md has the
conventions."""

from kdgc.hardware.franka import Franka
from kdgc.simulation.control_loop import run
from kdgc.simulation.interface import RobotInterface, RobotState
from kdgc.simulation.safety import HardwareError, Safety, SafetyStop
from kdgc.simulation.simulated import SimulatedRobot

__all__ = ["Franka", "HardwareError", "RobotInterface", "RobotState", "Safety", "SafetyStop",
           "SimulatedRobot", "run"]
