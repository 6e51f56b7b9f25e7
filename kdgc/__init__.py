"""kdgc: compliant motion control of kinematically redundant arms.

Implements the kinematically decomposed and geometrically compatible (KDGC)
model of a redundant arm and, on top of it, a hybrid position/force controller
and an impedance controller with explicit control of the null motion.

Layout (docs/architecture.md): the arm and its geometry at the top level
(:mod:`kdgc.robot`, :mod:`kdgc.decomposition`, :mod:`kdgc.task_space`,
:mod:`kdgc.surfaces`, :mod:`kdgc.dynamics`), :mod:`kdgc.control` (laws, controllers,
gains, policies, references, null objectives, the step, stability),
:mod:`kdgc.simulation` (the loop, results, contacts, sensors, engines), and
:mod:`kdgc.hardware`, :mod:`kdgc.experiments`, :mod:`kdgc.sweep`, :mod:`kdgc.viz`,
imported when first used.
"""

from kdgc import _moved
from kdgc._version import __version__  # noqa: F401 (kdgc.__version__)
from kdgc.control.controllers import HybridController, ImpedanceController, OSCHybridController
from kdgc.control.gains import HybridGains, ImpedanceParams, OSCGains
from kdgc.control.null_objectives import JointPosture, Manipulability, NullObjective
from kdgc.control.patterns import (
    Circle,
    Line,
    Polyline,
    Raster,
    Spiral,
    SurfacePath,
    SurfacePose,
)
from kdgc.control.policies import (
    ContactLoss,
    JointFriction,
    NormalEstimate,
    SingularityPolicy,
    TangentialEstimate,
)
from kdgc.control.references import (
    LSPB,
    Arc,
    ConstantReference,
    HoldOrientation,
    Quintic,
    StackedReference,
)
from kdgc.control.tasks import Approach, Retract, SurfaceTask
from kdgc.control.unknown_surface import UnknownSurface
from kdgc.decomposition import DampedLeastSquares, JointSplit, NullBasisContinuation, decompose
from kdgc.dynamics import KDGCModel, kdgc_model, task_split
from kdgc.errors import (
    CheckFailed,
    ConcurrentCallError,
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
    UnnormalizedConfiguration,
    URDFError,
)
from kdgc.registry import ROBOTS, RobotDescription, load_robot
from kdgc.robot import Robot, Snapshot
from kdgc.simulation import (
    Contacts,
    ForceSensor,
    MuJoCo,
    PayloadEstimate,
    SimulationResult,
    SpringDamperContact,
    WristSensor,
    identify_payload,
    simulate,
)
from kdgc.simulation.safety import HardwareError, SafetyStop
from kdgc.surfaces import (
    Cylinder,
    HeightField,
    ImplicitSurface,
    Intersection,
    Plane,
    Sphere,
    Surface,
)
from kdgc.task_space import TaskSplit
from kdgc.tool import Tool

__all__ = [
    "LSPB", "ROBOTS", "Approach", "Arc", "CheckFailed", "Circle", "ConcurrentCallError",
    "ConfigurationError", "ConstantReference", "ContactLoss", "Contacts", "Cylinder",
    "DampedLeastSquares", "ForceSensor", "HardwareError", "HeightField", "HoldOrientation",
    "HybridController", "HybridGains", "ImpedanceController", "ImpedanceParams", "ImplicitSurface",
    "Intersection",
    "JointFriction", "JointPosture", "JointSplit", "KDGCModel", "KdgcError", "KdgcWarning", "Line",
    "Manipulability", "ModelMismatch", "MuJoCo", "NonFiniteError", "NormalEstimate",
    "NullBasisContinuation", "NullObjective", "OSCGains", "OSCHybridController", "PayloadEstimate",
    "Plane", "Polyline", "Quintic", "Raster", "Retract", "Robot", "RobotDescription", "SafetyStop",
    "ShapeError", "SimulationDiverged", "SimulationResult", "SingularConfiguration",
    "SingularityPolicy", "Snapshot", "Sphere", "Spiral", "SpringDamperContact", "StackedReference",
    "Surface", "SurfaceMismatch", "SurfacePath", "SurfacePose", "SurfaceTask",
    "TangentialEstimate", "TaskSplit", "Tool", "URDFError", "UnknownFrameError", "UnknownSurface",
    "UnnormalizedConfiguration", "WristSensor", "decompose", "identify_payload", "kdgc_model",
    "load_robot", "simulate", "task_split",
]

#: subpackages imported on first use (pandas, Dask, meshcat and matplotlib stay unloaded
#: until a sweep, a replay or an experiment needs them)
_LAZY = ("experiments", "hardware", "sweep", "viz")
_moved.install()


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return importlib.import_module(f"kdgc.{name}")
    if name in _moved.NAMES:
        return _moved.name(name)
    raise AttributeError(f"module 'kdgc' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
