"""kdgc: compliant motion control of kinematically redundant arms.

Implements the kinematically decomposed and geometrically compatible (KDGC)
model of a redundant arm and, on top of it, a hybrid position/force controller
and an impedance controller with explicit control of the null motion.
"""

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
