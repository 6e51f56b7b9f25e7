"""Simulation: the closed loop of :func:`simulate`, its result and health report, the
pre-flight check, the contact models and force sensors (a wrist force-torque sensor and
its payload identification), and the engines (kdgc's own RK4 plant and MuJoCo) behind
one engine protocol (:mod:`kdgc.simulation.engines`)."""

from kdgc.simulation.contact import Contacts, SpringDamperContact
from kdgc.simulation.engines import MuJoCo
from kdgc.simulation.loop import simulate
from kdgc.simulation.result import SimulationResult
from kdgc.simulation.sensing import ForceSensor
from kdgc.simulation.wrist import PayloadEstimate, WristSensor, identify_payload

__all__ = ["Contacts", "ForceSensor", "MuJoCo", "PayloadEstimate", "SimulationResult",
           "SpringDamperContact", "WristSensor", "identify_payload", "simulate"]
