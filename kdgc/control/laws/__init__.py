"""The control laws, one module per law, and their registry.

Each law is one module: its gains (a dataclass of :class:`~kdgc.control.laws.base.Gains`
with the units as field metadata and the law's loop model as methods), its torque in the
paper's notation with the ``reference`` the numpy step calls, and its compiled ``kernel``
(the task command, as loops numba compiles into the step), with the flags the step reads:
``NAME``, ``FORCE`` (it commands a force along E_F) and ``JOINT_MAP``. What the laws share
is in :mod:`kdgc.control.laws.common` (the projector form, the force estimates) and
:mod:`kdgc.control.laws.base` (the gains' fields).

* :mod:`kdgc.control.laws.hybrid`: the KDGC hybrid position/force law (eqs. 22-23, 36-38);
* :mod:`kdgc.control.laws.impedance`: the KDGC impedance law (eqs. 28-33);
* :mod:`kdgc.control.laws.osc`: the classical operational-space hybrid law (Khatib).

A new law is a new module here, its line in :data:`LAWS`, its controller class and one line
of the compiled step's dispatch (docs/architecture.md).
"""

from __future__ import annotations

from kdgc.control.laws import hybrid, impedance, osc
from kdgc.control.laws.base import gain, gain_units
from kdgc.control.laws.common import (
    effective_masses,
    friction_cone,
    friction_observer,
    fused_estimate,
    joint_acceleration,
    joint_residual,
    normal_band,
    null_rate,
    observer_prediction,
    tangential_lowpass,
    tangential_observer,
)
from kdgc.control.laws.hybrid import HybridGains, hybrid_torque
from kdgc.control.laws.impedance import ImpedanceParams, impedance_torque
from kdgc.control.laws.osc import OSCGains, osc_joint_acceleration, osc_torque

#: the laws by name, in the order of their codes in the packed step
LAWS = {law.NAME: law for law in (hybrid, impedance, osc)}

#: the gains class of each law, by name
GAINS = {name: law.GAINS for name, law in LAWS.items()}

#: the compiled task commands, in the order the compiled step dispatches on
#: (kdgc.control._compiled: one line per kernel)
KERNELS = tuple(dict.fromkeys(law.kernel for law in LAWS.values()))

#: the laws that command a force along E_F
FORCE_LAWS = tuple(name for name, law in LAWS.items() if law.FORCE)


def code(name: str) -> int:
    """The code of a law in the packed step (its place in :data:`LAWS`)."""
    return list(LAWS).index(name)


__all__ = [
    "FORCE_LAWS", "GAINS", "KERNELS", "LAWS", "HybridGains", "ImpedanceParams", "OSCGains", "code",
    "effective_masses", "friction_cone", "friction_observer", "fused_estimate", "gain",
    "gain_units", "hybrid", "hybrid_torque", "impedance", "impedance_torque",
    "joint_acceleration", "joint_residual", "normal_band",
    "null_rate", "observer_prediction", "osc", "osc_joint_acceleration", "osc_torque",
    "tangential_lowpass", "tangential_observer",
]
