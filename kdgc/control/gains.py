"""The gains of the laws, by name: the outer loops of the hybrid controller (eqs. 36-38),
the target impedances of the impedance controller (eqs. 28-30) and the operational-space
law's gains.

Each gains class lives in its law's module (:mod:`kdgc.control.laws`) with the law's loop
model; every field carries its unit as metadata (:func:`gain_units`), which the sweeps'
axis labels, the docs and the reprs read. Each class names its law (``law``), which the
controllers, the step and :mod:`kdgc.control.stability` read instead of guessing.
"""

from __future__ import annotations

from kdgc.control.laws import GAINS, HybridGains, ImpedanceParams, OSCGains
from kdgc.control.laws.base import Gains, gain, gain_units

__all__ = ["GAINS", "Gains", "HybridGains", "ImpedanceParams", "OSCGains", "gain",
           "gain_units"]
