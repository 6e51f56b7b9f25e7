"""Simulation: the closed loop of :func:`simulate`, its result and health report, the
pre-flight check, the contact models and force sensors, and the engines (kdgc's own RK4
plant and MuJoCo) behind one engine protocol (:mod:`kdgc.simulation.engines`)."""

from kdgc.simulation.contact import Contacts, SpringDamperContact
from kdgc.simulation.engines import MuJoCo
from kdgc.simulation.loop import simulate
from kdgc.simulation.result import SimulationResult
from kdgc.simulation.sensing import ForceSensor

__all__ = ["Contacts", "ForceSensor", "MuJoCo", "SimulationResult", "SpringDamperContact",
           "simulate"]
