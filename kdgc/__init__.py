"""kdgc: compliant motion control of kinematically redundant arms.

Implements the kinematically decomposed and geometrically compatible (KDGC)
model of a redundant arm and, on top of it, a hybrid position/force controller
and an impedance controller with explicit control of the null motion.
"""

from . import experiments  # noqa: F401
from .decomposition import JointSplit, NullBasisContinuation, decompose
from .errors import (
    ConfigurationError,
    KdgcError,
    NonFiniteError,
    ShapeError,
    SimulationDiverged,
    SingularConfiguration,
    SurfaceMismatch,
    UnknownFrameError,
    URDFError,
)
from .registry import ROBOTS, RobotDescription, load_robot
from .robot import Robot, Snapshot

__version__ = "0.1.0"

__all__ = [
    "ROBOTS",
    "ConfigurationError",
    "JointSplit",
    "KdgcError",
    "NonFiniteError",
    "NullBasisContinuation",
    "Robot",
    "RobotDescription",
    "ShapeError",
    "SimulationDiverged",
    "SingularConfiguration",
    "Snapshot",
    "SurfaceMismatch",
    "URDFError",
    "UnknownFrameError",
    "decompose",
    "load_robot",
]

from .contact import SpringDamperContact  # noqa: E402
from .controllers import (  # noqa: E402
    HybridController,
    HybridGains,
    ImpedanceController,
    ImpedanceParams,
)
from .model import KDGCModel, kdgc_model, task_split  # noqa: E402
from .null_space import JointPosture, Manipulability, NullObjective  # noqa: E402
from .references import LSPB, Arc, Constant, HoldOrientation, Quintic, Stack  # noqa: E402
from .simulation import SimulationResult, simulate  # noqa: E402
from .surfaces import Cylinder, ImplicitSurface, Intersection, Plane, Sphere, Surface  # noqa: E402
from .task_space import TaskSplit  # noqa: E402

__all__ += [
    "LSPB", "Arc", "Constant", "Cylinder", "HoldOrientation", "HybridController", "HybridGains",
    "ImpedanceController", "ImpedanceParams", "ImplicitSurface", "Intersection", "JointPosture",
    "KDGCModel", "Manipulability", "NullObjective", "Plane", "Quintic", "SimulationResult",
    "Sphere", "SpringDamperContact", "Stack", "Surface", "TaskSplit", "kdgc_model", "simulate",
    "task_split",
]
