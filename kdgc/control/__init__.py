"""Control: the laws, their controllers and gains, the policies, references and null
objectives, the control step and its backends, the diagnostics and the stability model.

Nothing here simulates: a controller is a callable ``tau = ctrl(t, q, v, f)`` that runs on
kdgc's engines (:mod:`kdgc.simulation`) and on a robot alike.
"""

from kdgc.control.controllers import HybridController, ImpedanceController, OSCHybridController
from kdgc.control.gains import HybridGains, ImpedanceParams, OSCGains
from kdgc.control.null_objectives import JointPosture, Manipulability, NullObjective
from kdgc.control.policies import (
    ContactLoss,
    JointFriction,
    NormalEstimate,
    SingularityPolicy,
    TangentialEstimate,
)

__all__ = [
    "ContactLoss", "HybridController", "HybridGains", "ImpedanceController", "ImpedanceParams",
    "JointFriction", "JointPosture", "Manipulability", "NormalEstimate", "NullObjective",
    "OSCGains", "OSCHybridController", "SingularityPolicy", "TangentialEstimate",
]
