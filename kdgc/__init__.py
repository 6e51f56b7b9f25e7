"""kdgc: compliant motion control of kinematically redundant arms.

Implements the kinematically decomposed and geometrically compatible (KDGC)
model of a redundant arm and, on top of it, a hybrid position/force controller
and an impedance controller with explicit control of the null motion.
"""

from . import experiments  # noqa: F401
from .contact import Contacts, SpringDamperContact
from .controllers import HybridController, HybridGains, ImpedanceController, ImpedanceParams
from .decomposition import Damping, JointSplit, NullBasisContinuation, decompose
from .engines import MuJoCo
from .errors import (
    CheckFailed,
    ConfigurationError,
    KdgcError,
    KdgcWarning,
    ModelMismatch,
    NonFiniteError,
    ShapeError,
    SimulationDiverged,
    SingularConfiguration,
    SurfaceMismatch,
    UnknownFrameError,
    URDFError,
)
from .model import KDGCModel, kdgc_model, task_split
from .null_space import JointPosture, Manipulability, NullObjective
from .policies import ContactLoss, NormalEstimate, SingularityPolicy, TangentialEstimate
from .references import LSPB, Arc, Constant, HoldOrientation, Quintic, Stack
from .registry import ROBOTS, RobotDescription, load_robot
from .robot import Robot, Snapshot
from .sensing import ForceSensor
from .simulation import SimulationResult, simulate
from .surfaces import Cylinder, ImplicitSurface, Intersection, Plane, Sphere, Surface
from .task_space import TaskSplit

__version__ = "0.1.0"

__all__ = [
    "ModelMismatch", "MuJoCo", "NormalEstimate", "TangentialEstimate",
    "LSPB", "ROBOTS", "Arc", "CheckFailed", "ConfigurationError", "Constant", "ContactLoss",
    "Contacts", "Cylinder", "Damping", "ForceSensor", "HoldOrientation", "HybridController",
    "HybridGains", "ImpedanceController", "ImpedanceParams", "ImplicitSurface", "Intersection",
    "JointPosture", "JointSplit", "KDGCModel", "KdgcError", "KdgcWarning", "Manipulability",
    "NonFiniteError", "NullBasisContinuation", "NullObjective", "Plane", "Quintic", "Robot",
    "RobotDescription", "ShapeError", "SimulationDiverged", "SimulationResult",
    "SingularConfiguration", "SingularityPolicy", "Snapshot", "Sphere", "SpringDamperContact",
    "Stack", "Surface", "SurfaceMismatch", "TaskSplit", "URDFError", "UnknownFrameError",
    "decompose", "kdgc_model", "load_robot", "simulate", "task_split",
]
