"""kdgc on a robot: the control loop with its safety layer (:func:`run`), the robot
interface it drives (:class:`RobotInterface`, :class:`RobotState`), kdgc's simulated
plants behind it (:class:`SimulatedRobot`) and a Franka through pylibfranka
(:class:`Franka`, the ``kdgc[franka]`` extra). docs/hardware.md has the conventions."""

from kdgc.hardware.franka import Franka
from kdgc.hardware.interface import RobotInterface, RobotState
from kdgc.hardware.loop import run
from kdgc.hardware.safety import HardwareError, Safety, SafetyStop
from kdgc.hardware.simulated import SimulatedRobot

__all__ = ["Franka", "HardwareError", "RobotInterface", "RobotState", "Safety", "SafetyStop",
           "SimulatedRobot", "run"]
