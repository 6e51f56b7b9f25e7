"""A generated walk over the public API of kdgc (``kdgc.__all__``): every constructor,
function and method a user calls is given, one argument at a time, a value of the
wrong type (None, a string, a list of strings, a dict, a complex number, an object()),
of the wrong shape, or out of range, the other arguments valid. Each case must raise a
:class:`kdgc.KdgcError`: never a raw Python/numpy/Pinocchio exception, never a silent
acceptance.

Each case is one test id, ``<callable>-<argument>-<bad value>``. Before its first bad
case, the valid call of each callable is made once, so that a case cannot pass
because another argument was wrong.

Left out on purpose:

* ``None`` where it is documented (an optional argument: ``surface=None`` is free space,
  ``Jdot=None`` no derivatives, ``seed=None`` a fresh generator, ...), see ``none_ok``;
* the constructors of the result containers kdgc builds and returns (JointSplit,
  TaskSplit, Snapshot, KDGCModel, SimulationResult, RobotDescription; their methods
  that take user input are walked), the abstract bases (Surface's methods are walked
  on the shipped surfaces, NullObjective), the exception and warning classes and the
  ROBOTS mapping (see NOT_WALKED; a new public name must be added to one or the other);
* conversions that are documented, listed in ``skip`` next to each callable (an
  integral float where an integer is asked for, a number of any shape where any shape
  is documented, ...).

A number is never a bool: every argument whose valid value is a float is also given
True (NumPy would read it as 1: ``MuJoCo(tip_radius=True)`` was a 1 m tip ball).

Cases that fail in a module outside this change (another engineer fixes it) are
marked ``xfail(strict=False)`` with the reason (see XFAIL).
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
import pytest

import kdgc
from kdgc.registry import ROBOTS

NAN, INF = float("nan"), float("inf")

#: the wrong types every argument is given
WRONG_TYPES = (
    ("None", None),
    ("str", "a"),
    ("strs", ["a", "b"]),
    ("dict", {"a": 1}),
    ("complex", 1 + 1j),
    ("object", object()),
)


class Lazy:
    """A value built from the shared environment when the case runs."""

    def __init__(self, build):
        self.build = build

    def __repr__(self):
        return "Lazy"


def resolve(E, value):
    return value.build(E) if isinstance(value, Lazy) else value


def lazy(attr: str) -> Lazy:
    return Lazy(lambda E: getattr(E, attr))


@functools.cache
def env() -> SimpleNamespace:
    """Robots, surfaces, references and controllers shared by the cases (built once).

    A rejected call leaves a controller or a sensor as it was, so they can be shared."""
    E = SimpleNamespace()
    E.r = kdgc.load_robot("planar3", load_visuals=False)
    E.urdf = str(ROBOTS["planar3"].urdf_path())
    E.q0, E.v0 = E.r.q0.copy(), np.zeros(3)
    E.wall = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
    E.wall3 = kdgc.Plane([0.4, 0.0, 0.0], [1.0, 0.0, 0.0])
    E.floor = kdgc.Plane([0.0, -0.5], [0.0, -1.0])
    E.sphere = kdgc.Sphere([0.5, 0.0], 0.1)
    E.implicit = kdgc.ImplicitSurface(lambda p: p[0] - 0.4, lambda p: np.array([1.0, 0.0]),
                                      lambda p: np.zeros((2, 2)))
    E.snapshot = E.r.compute(E.q0, np.array([0.1, -0.2, 0.3]))
    E.model = kdgc.kdgc_model(E.r, E.q0, np.array([0.1, -0.2, 0.3]), E.wall)
    E.js = kdgc.decompose(np.eye(2, 3), np.zeros((2, 3)))
    E.position = kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0)
    E.force = kdgc.LSPB([10.0, 0.0], [50.0, 0.0], 1.0, 0.2)
    E.quintic, E.lspb = kdgc.Quintic([0.0], [1.0], 1.0), kdgc.LSPB([0.0], [1.0], 1.0, 0.2)
    E.arc = kdgc.Arc([0.4, 0.0], 0.1, 0.0, 1.0, 1.0)
    E.constant = kdgc.ConstantReference([1.0, 2.0])
    E.stack = kdgc.StackedReference(kdgc.ConstantReference([0.4]), kdgc.Quintic(-0.4, 0.4, 1.0))
    E.hold = kdgc.HoldOrientation(kdgc.ConstantReference([0.1, 0.2, 0.3]), np.eye(3))
    E.table = kdgc.Plane([0.0, 0.0, 0.3], [0.0, 0.0, -1.0])
    E.ball3 = kdgc.Sphere([0.4, 0.0, 0.0], 0.3)
    E.saddle = kdgc.ImplicitSurface(lambda p: 0.3 - 3.0 * p[1] ** 2 - p[2],
                                    lambda p: np.array([0.0, -6.0 * p[1], -1.0]),
                                    lambda p: np.diag([0.0, -6.0, 0.0]), dim=3)
    E.circle = kdgc.Circle([-0.02, 0.0], 0.02)
    E.path = kdgc.SurfacePath(E.table, E.circle, 0.05, [0.4, 0.0, 0.3])
    E.saddle_path = kdgc.SurfacePath(E.saddle, E.circle, 0.05, [0.4, 0.0, 0.3])
    E.surface_pose = kdgc.SurfacePose(E.path)
    E.surface_task = kdgc.SurfaceTask(E.table, E.circle, [0.4, 0.0, 0.3])
    E.hybrid = kdgc.HybridController(E.r, E.wall, position=E.position, force=E.force,
                                     null=kdgc.Manipulability(100.0))
    E.impedance = kdgc.ImpedanceController(
        E.r, E.wall, position=kdgc.StackedReference(kdgc.LSPB(0.41, 0.46, 1.0, 0.2),
                                          kdgc.Quintic(-0.4, 0.4, 1.0)))
    E.contact = kdgc.SpringDamperContact(E.wall)
    E.sensor = kdgc.ForceSensor(noise_std=0.1, seed=1)
    E.wrist = kdgc.WristSensor(offset=[0.0, 0.0, 0.05], payload=(0.5, [0.0, 0.0, 0.02]),
                               noise_std=0.1, seed=1)
    E.other_robot = kdgc.load_robot("panda", task="position", load_visuals=False)
    return E


def _phi(p):
    return p[0] - 0.4


def _grad(p):
    return np.array([1.0, 0.0])


def _hess(p):
    return np.zeros((2, 2))


def _height(x, y):
    return 0.3 + 0.01 * np.sin(60.0 * y)


def _height_gradient(x, y):
    return (0.0, 0.6 * np.cos(60.0 * y))


def _height_hessian(x, y):
    return [[0.0, 0.0], [0.0, -36.0 * np.sin(60.0 * y)]]


def _returning(value):
    """An ImplicitSurface whose phi returns ``value`` (a user callable gone wrong)."""
    return kdgc.ImplicitSurface(lambda p: value, _grad, _hess)


@dataclass
class Spec:
    """One callable of the walk.

    Attributes:
        name: the id prefix.
        target: E -> the callable.
        args: argument name -> valid value (Lazy values are built from the environment).
        none_ok: arguments for which None is documented (not a bad value).
        extra: argument -> [(label, bad value)]: wrong shapes, out-of-range values.
        skip: argument -> labels of generated values that are legitimately accepted
            (each with its reason in a comment where the spec is written).
        walk: the arguments given bad values (default: all).
        only_extra: arguments given only their ``extra`` values (the argument is not
            user input of its own, e.g. the surface a method is called on).
    """

    name: str
    target: object
    args: dict
    none_ok: frozenset = frozenset()
    extra: dict = field(default_factory=dict)
    skip: dict = field(default_factory=dict)
    walk: tuple | None = None
    only_extra: frozenset = frozenset()


def _numeric_extras(value):
    """Generated bad values for a numeric argument: NaN/inf, complex, another shape."""
    if isinstance(value, bool) or value is None:
        return []
    if isinstance(value, int):
        return [("nan", NAN), ("fraction", 1.5)]
    if isinstance(value, float):
        return [("nan", NAN), ("inf", INF), ("vector", [value, value]), ("bool", True)]
    if isinstance(value, list | tuple | np.ndarray):
        try:
            a = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            return []
        if a.size == 0:
            return []
        nan = a.copy()
        nan.flat[0] = NAN
        return [("nan-array", nan), ("complex-array", a + 1j),
                ("longer", np.append(a.ravel(), 0.0)), ("matrix", np.atleast_2d(a)[None])]
    return []


def _s(*labels):
    return frozenset(labels)


F2 = [0.4, 0.0]
Q0, V0 = list(ROBOTS["planar3"].q0), [0.0, 0.0, 0.0]
SPECS = [
    # ----------------------------------------------------------- surfaces
    Spec("Plane", lambda E: kdgc.Plane, {"point": [0.4, 0.0], "normal": [1.0, 0.0]},
         extra={"point": [("1-D", [0.4]), ("4-D", [0.0] * 4)],
                "normal": [("zero", [0.0, 0.0]), ("3-D", [1.0, 0.0, 0.0])]}),
    Spec("Sphere", lambda E: kdgc.Sphere, {"center": [0.5, 0.0], "radius": 0.1, "inside": True},
         extra={"center": [("1-D", [0.5])], "radius": [("zero", 0.0), ("negative", -0.1)],
                "inside": [("int", 1)]},
         skip={"center": _s("longer")}),  # a 3-D center is a 3-D sphere
    Spec("Cylinder", lambda E: kdgc.Cylinder,
         {"point": [0.0, 0.0, 0.0], "axis": [0.0, 0.0, 1.0], "radius": 0.1, "inside": False},
         extra={"point": [("2-D", [0.0, 0.0])], "axis": [("zero", [0.0] * 3), ("2-D", [0.0, 1.0])],
                "radius": [("negative", -0.1)]}),
    Spec("ImplicitSurface", lambda E: kdgc.ImplicitSurface,
         {"phi": _phi, "grad": _grad, "hess": _hess, "dim": 2, "k": 1},
         none_ok=_s("dim"),  # dim=None: adapts to the input
         extra={"dim": [("5", 5), ("1", 1), ("bool", True), ("2.5", 2.5)],
                "k": [("zero", 0), ("negative", -1), ("bool", True)]}),
    Spec("HeightField", lambda E: kdgc.HeightField,
         {"height": _height, "gradient": _height_gradient, "hessian": _height_hessian,
          "region": [[0.3, 0.5], [-0.1, 0.1]], "spacing": 1e-3, "material": "below"},
         extra={"height": [("returns a vector", lambda x, y: [x, y]),
                           ("returns nan", lambda x, y: NAN),
                           ("takes one argument", lambda p: 0.0)],
                "gradient": [("returns a scalar", lambda x, y: 0.0),
                             ("returns complex", lambda x, y: (1j, 0.0))],
                "hessian": [("returns a vector", lambda x, y: [0.0, 0.0])],
                "region": [("empty x", [[0.5, 0.3], [-0.1, 0.1]]), ("1-D", [0.3, 0.5])],
                "spacing": [("zero", 0.0), ("negative", -1e-3), ("above the region", 1.0),
                            ("too fine", 1e-7)],
                "material": [("inside", "inside")]}),
    Spec("UnknownSurface", lambda E: kdgc.UnknownSurface,
         {"guess": [0.0, 0.0, -1.0], "bandwidth": 30.0, "threshold": 1.0, "slip_speed": 0.01,
          "settle": 0.02, "plan_view": True},
         none_ok=_s("guess"),  # guess=None: the default, a table below
         extra={"guess": [("zero", [0.0, 0.0, 0.0]), ("2-D", [0.0, -1.0])],
                "bandwidth": [("zero", 0.0), ("negative", -1.0), ("bool", True)],
                "threshold": [("zero", 0.0)], "slip_speed": [("zero", 0.0)],
                "settle": [("negative", -0.1)], "plan_view": [("int", 1)]}),
    Spec("Intersection", lambda E: lambda a, b: kdgc.Intersection(a, b),
         {"a": lazy("wall"), "b": lazy("floor")},
         extra={"b": [("3-D", lazy("wall3"))]}),
    Spec("Intersection(*)", lambda E: lambda surfaces: kdgc.Intersection(*surfaces),
         {"surfaces": Lazy(lambda E: (E.wall, E.floor))}, only_extra=_s("surfaces"),
         extra={"surfaces": [("none", ()), ("one", Lazy(lambda E: (E.wall,)))]}),
    Spec("Surface.phi", lambda E: E.wall.phi, {"p": F2},
         extra={"p": [("3-D", [0.4, 0.0, 0.0])]}),
    Spec("Surface.jacobian", lambda E: E.sphere.jacobian, {"p": F2},
         extra={"p": [("center", [0.5, 0.0])]}),
    Spec("Surface.hessian", lambda E: E.sphere.hessian, {"p": F2}),
    Spec("Surface.jacobian_dot", lambda E: E.sphere.jacobian_dot, {"p": F2, "pdot": [0.1, 0.0]}),
    Spec("Surface.split", lambda E: E.sphere.split, {"p": F2, "pdot": [0.1, 0.0]},
         none_ok=_s("pdot"),  # pdot=None: no derivatives
         extra={"p": [("center", [0.5, 0.0])]}),
    # (dim=None: a 3-D p fits, but the 2-D gradient of this surface does not)
    Spec("ImplicitSurface.split", lambda E: E.implicit.split, {"p": F2, "pdot": [0.1, 0.0]},
         none_ok=_s("pdot")),
    Spec("ImplicitSurface(phi returns)", lambda E: lambda surface: surface.split(F2),
         {"surface": lazy("implicit")}, only_extra=_s("surface"),
         extra={"surface": [(label, Lazy(lambda E, v=v: _returning(v))) for label, v in
                            (*WRONG_TYPES, ("nan", NAN), ("two values", [1.0, 2.0]))]}),
    Spec("Surface.check_dim", lambda E: E.wall.check_dim, {"d": 2},
         extra={"d": [("3", 3), ("zero", 0)]}),
    Spec("ImplicitSurface.check_dim", lambda E: E.implicit.check_dim, {"d": 2},
         extra={"d": [("1 (k = 1 leaves no motion)", 1)]}),
    Spec("Surface.intersect", lambda E: E.wall.intersect, {"other": lazy("floor")}),
    # --------------------------------------------------------- references
    Spec("Quintic", lambda E: kdgc.Quintic,
         {"start": [0.4, -0.4], "goal": [0.4, 0.4], "duration": 1.0, "t0": 0.0},
         extra={"start": [("ragged", [[1.0, 2.0], [3.0]])],
                "duration": [("zero", 0.0), ("negative", -1.0), ("tiny", 1e-300)]}),
    Spec("LSPB", lambda E: kdgc.LSPB,
         {"start": [0.0], "goal": [1.0], "duration": 1.0, "blend": 0.2, "t0": 0.0},
         extra={"duration": [("zero", 0.0), ("shorter than 2 blends", 0.3)],
                "blend": [("zero", 0.0), ("over half", 0.6), ("tiny", 1e-320)]}),
    Spec("Arc", lambda E: kdgc.Arc,
         {"center": [0.4, 0.0], "radius": 0.1, "start_angle": 0.0, "goal_angle": 1.0,
          "duration": 1.0, "u": [1.0, 0.0], "w": [0.0, 1.0], "t0": 0.0},
         none_ok=_s("u", "w"),  # default axes x and y
         extra={"center": [("1-D", [0.0]), ("4-D", [0.0] * 4)],
                "radius": [("zero", 0.0), ("negative", -1.0)],
                "u": [("not unit", [2.0, 0.0])], "w": [("parallel", [1.0, 0.0])],
                "duration": [("zero", 0.0)]}),
    Spec("ConstantReference", lambda E: kdgc.ConstantReference, {"value": [1.0, 2.0]},
         # a constant of any shape is a constant
         skip={"value": _s("longer", "matrix")}),
    Spec("StackedReference", lambda E: lambda a, b: kdgc.StackedReference(a, b),
         {"a": lazy("quintic"), "b": lazy("constant")}),
    Spec("StackedReference(*)", lambda E: lambda parts: kdgc.StackedReference(*parts),
         {"parts": Lazy(lambda E: (E.quintic,))}, only_extra=_s("parts"),
         extra={"parts": [("none", ())]}),
    Spec("HoldOrientation", lambda E: kdgc.HoldOrientation,
         {"position": lazy("position"), "rotation": np.eye(3)},
         extra={"rotation": [("scaled", 2 * np.eye(3)), ("reflection", np.diag([1.0, 1.0, -1.0])),
                             ("2x2", np.eye(2))]}),
    *(Spec(f"{name}(t)", lambda E, a=attr: getattr(E, a), {"t": 0.5},
           extra={"t": [("vector", [0.0, 1.0])]})
      for name, attr in (("Quintic", "quintic"), ("LSPB", "lspb"), ("Arc", "arc"),
                         ("ConstantReference", "constant"), ("StackedReference", "stack"),
                         ("HoldOrientation", "hold"))),
    # ------------------------------------------------------------ patterns
    Spec("Line", lambda E: kdgc.Line, {"start": [0.0, 0.0], "end": [0.1, 0.0]},
         extra={"end": [("the start", [0.0, 0.0]), ("3-D", [0.1, 0.0, 0.0])]}),
    Spec("Polyline", lambda E: kdgc.Polyline,
         {"points": [[0.0, 0.0], [0.05, 0.0], [0.05, 0.05]], "blend": 0.005},
         none_ok=_s("blend"),  # the largest the segments allow, at most 1 cm
         extra={"points": [("one point", [[0.0, 0.0]]), ("3 columns", np.zeros((3, 3))),
                           ("1-D", [0.0, 0.1]), ("repeated", [[0, 0], [0.1, 0], [0.1, 0]]),
                           ("ragged", [[0.0, 0.0], [1.0]])],
                "blend": [("zero", 0.0), ("negative", -0.01), ("too long", 0.2)]},
         # (a longer list of points is a longer path)
         skip={"points": _s("longer")}),
    Spec("Raster", lambda E: kdgc.Raster,
         {"width": 0.05, "pitch": 0.005, "passes": 3, "origin": [0.0, 0.0],
          "direction": [1.0, 0.0], "blend": 0.004},
         none_ok=_s("blend"),  # min(pitch, 1 cm)
         extra={"width": [("zero", 0.0), ("negative", -0.05)],
                "pitch": [("zero", 0.0), ("negative", -0.005)],
                "passes": [("zero", 0), ("negative", -2)],
                "direction": [("zero", [0.0, 0.0])],
                "blend": [("zero", 0.0), ("above the pitch", 0.006)]}),
    Spec("Circle", lambda E: kdgc.Circle,
         {"center": [0.0, 0.0], "radius": 0.02, "turns": 1.0, "start_angle": 0.0},
         extra={"radius": [("zero", 0.0), ("negative", -0.02)], "turns": [("zero", 0.0)]}),
    Spec("Spiral", lambda E: kdgc.Spiral,
         {"center": [0.0, 0.0], "r0": 0.0, "r1": 0.03, "turns": 2.0, "start_angle": 0.0},
         extra={"r0": [("negative", -0.01), ("r1", 0.03)], "r1": [("negative", -0.01)],
                "turns": [("zero", 0.0)]}),
    Spec("Circle.point", lambda E: E.circle.point, {"s": 0.01}),
    Spec("SurfacePath", lambda E: kdgc.SurfacePath,
         {"surface": lazy("table"), "pattern": lazy("circle"), "speed": 0.05,
          "origin": [0.4, 0.0, 0.3], "axis": [1.0, 0.0, 0.0], "ramp": 0.2, "t0": 0.0},
         none_ok=_s("axis"),  # the world x axis projected
         extra={"surface": [("2-D", lazy("wall")), ("3-D line", Lazy(lambda E: kdgc.Intersection(
                    E.table, E.wall3)))],
                "pattern": [("a reference", lazy("quintic"))],
                "speed": [("zero", 0.0), ("negative", -0.05)],
                "axis": [("along the normal", [0.0, 0.0, 1.0]), ("zero", [0.0, 0.0, 0.0])],
                "ramp": [("zero", 0.0), ("longer than the path", 10.0)]}),
    Spec("SurfacePath(sphere)", lambda E: kdgc.SurfacePath,
         {"surface": lazy("ball3"), "pattern": lazy("circle"), "speed": 0.05,
          "origin": [0.4, 0.0, 0.3]}, only_extra=_s("pattern", "origin"),
         extra={"pattern": [("beyond the hemisphere", kdgc.Circle([0.0, 0.0], 0.5))],
                "origin": [("the center", [0.4, 0.0, 0.0])]}),
    Spec("SurfacePath(saddle)", lambda E: kdgc.SurfacePath,
         {"surface": lazy("saddle"), "pattern": lazy("circle"), "speed": 0.05,
          "origin": [0.4, 0.0, 0.3]}, only_extra=_s("pattern"),
         extra={"pattern": [("off the chart", kdgc.Line([0.0, 0.0], [0.0, 1.0]))]}),
    Spec("SurfacePath.frame", lambda E: E.path.frame, {"t": 0.5},
         extra={"t": [("vector", [0.0, 1.0])]}),
    Spec("SurfacePath.frame(saddle)", lambda E: lambda: E.saddle_path.frame(0.5), {}),
    Spec("SurfacePose", lambda E: kdgc.SurfacePose,
         {"path": lazy("path"), "rotation": np.diag([1.0, -1.0, -1.0])},
         none_ok=_s("rotation"),  # the surface frame itself
         extra={"path": [("a Python chart", lazy("saddle_path")),
                         ("a reference", lazy("quintic"))],
                "rotation": [("scaled", 2 * np.eye(3)), ("reflection", np.diag([1.0, 1.0, -1.0])),
                             ("2x2", np.eye(2))]}),
    *(Spec(f"{name}(t)", lambda E, a=attr: getattr(E, a), {"t": 0.5},
           extra={"t": [("vector", [0.0, 1.0])]})
      for name, attr in (("SurfacePath", "path"), ("SurfacePath(saddle)", "saddle_path"),
                         ("SurfacePose", "surface_pose"))),
    # ----------------------------------------------------------- surface tasks
    Spec("Approach", lambda E: kdgc.Approach,
         {"speed": 0.01, "threshold": 1.0, "gain": 200.0, "align": 0.5},
         extra={"speed": [("zero", 0.0), ("negative", -0.01)],
                "threshold": [("zero", 0.0), ("negative", -1.0)], "gain": [("zero", 0.0)],
                "align": [("negative", -0.5)]}),
    Spec("Retract", lambda E: kdgc.Retract, {"distance": 0.02, "speed": 0.01, "ramp": 0.2},
         extra={"distance": [("zero", 0.0), ("shorter than its ramps", 0.001)],
                "speed": [("zero", 0.0), ("negative", -0.01)], "ramp": [("zero", 0.0)]}),
    Spec("SurfaceTask", lambda E: kdgc.SurfaceTask,
         {"surface": lazy("table"), "pattern": lazy("circle"), "origin": [0.4, 0.0, 0.3],
          "force": 10.0, "speed": 0.05, "approach": kdgc.Approach(),
          "retract": kdgc.Retract(), "ramp": 0.1, "axis": [1.0, 0.0, 0.0],
          "rotation": np.diag([1.0, -1.0, -1.0]), "speed_ramp": 0.2},
         none_ok=_s("axis", "rotation"),  # the world x axis projected; the normal's frame
         extra={"surface": [("a Python surface", lazy("saddle")), ("2-D", lazy("wall"))],
                "pattern": [("a reference", lazy("quintic"))],
                "force": [("zero", 0.0), ("below the threshold", 0.5)],
                "speed": [("zero", 0.0)], "ramp": [("zero", 0.0), ("negative", -0.1)],
                "approach": [("a ContactLoss", kdgc.ContactLoss())],
                "retract": [("an Approach", kdgc.Approach())],
                "rotation": [("scaled", 2 * np.eye(3)),
                             ("reflection", np.diag([1.0, 1.0, -1.0]))],
                "speed_ramp": [("zero", 0.0), ("longer than the path", 10.0)]}),
    Spec("SurfaceTask.start_pose", lambda E: E.surface_task.start_pose, {"gap": 0.02},
         extra={"gap": [("negative", -0.01)]}),
    Spec("SurfaceTask.expected_duration", lambda E: E.surface_task.expected_duration,
         {"gap": 0.02}, extra={"gap": [("negative", -0.01)]}),
    Spec("HybridController(task)", lambda E: kdgc.HybridController,
         {"robot": lazy("other_robot"), "surface": lazy("table"), "task": lazy("surface_task"),
          "position": None, "force": None, "contact_loss": None},
         walk=("robot", "surface", "task", "position", "force", "contact_loss"),
         none_ok=_s("surface", "position", "force", "contact_loss"),
         only_extra=_s("robot", "surface"),
         extra={"robot": [("planar", lazy("r"))],
                "surface": [("another surface", lazy("ball3"))],
                "task": [("a path", lazy("path"))],
                "position": [("a reference", lazy("path"))],
                "force": [("a reference", lazy("quintic"))],
                "contact_loss": [("a policy", kdgc.ContactLoss())]}),
    Spec("ImpedanceController(task)", lambda E: kdgc.ImpedanceController,
         {"robot": lazy("other_robot"), "surface": None, "task": lazy("surface_task"),
          "position": None}, walk=("task", "position"), none_ok=_s("position"),
         extra={"task": [("a path", lazy("path"))],
                "position": [("a reference", lazy("path"))]}),
    # ----------------------------------------------------------- policies
    Spec("SingularityPolicy", lambda E: kdgc.SingularityPolicy,
         {"mode": "damped", "threshold": 0.01, "damping": kdgc.DampedLeastSquares()},
         extra={"mode": [("unknown", "exact")],
                "threshold": [("zero", 0.0), ("one", 1.0), ("negative", -0.1)]}),
    Spec("ContactLoss", lambda E: kdgc.ContactLoss,
         {"threshold": 1.0, "approach_speed": 0.05, "gain": 50.0},
         extra={k: [("zero", 0.0), ("negative", -1.0)]
                for k in ("threshold", "approach_speed", "gain")}),
    Spec("TangentialEstimate", lambda E: kdgc.TangentialEstimate,
         {"cutoff": 0.02, "observer": True, "mu_max": 1.0, "radius": 0.05},
         extra={"cutoff": [("zero", 0.0), ("negative", -1.0), ("NaN", NAN), ("inf", INF),
                           ("bool", True), ("vector", [1.0, 2.0])],
                "observer": [("int", 1)],
                **{k: [("negative", -1.0), ("NaN", NAN), ("inf", INF), ("bool", True),
                       ("vector", [1.0, 2.0])] for k in ("mu_max", "radius")}}),
    Spec("JointFriction", lambda E: kdgc.JointFriction, {"torque": 0.2, "speed": 0.01},
         extra={"torque": [("negative", -1.0), ("NaN", NAN), ("inf", INF), ("bool", True),
                           ("unknown", "coulomb"), ("matrix", [[1.0], [2.0]])],
                "speed": [("zero", 0.0), ("negative", -1.0), ("NaN", NAN), ("inf", INF),
                          ("bool", True), ("vector", [1.0, 2.0])]},
         # (a vector is one friction torque per joint: its length is checked against the
         # robot's when a controller is built, tests/test_friction.py)
         skip={"torque": {"vector"}}),
    Spec("NormalEstimate", lambda E: kdgc.NormalEstimate, {"cutoff": 1.0, "band": 5.0},
         extra={k: [("zero", 0.0), ("negative", -1.0), ("NaN", NAN), ("inf", INF),
                    ("bool", True), ("vector", [1.0, 2.0])] for k in ("cutoff", "band")}),
    Spec("DampedLeastSquares", lambda E: kdgc.DampedLeastSquares,
         {"blend": 0.05, "max_factor": 0.05},
         extra={"blend": [("zero", 0.0), ("one", 1.0)],
                "max_factor": [("zero", 0.0), ("negative", -1.0)]}),
    # -------------------------------------------------------------- gains
    Spec("HybridGains", lambda E: kdgc.HybridGains,
         {k: 1.0 for k in ("K_P", "D_P", "I_P", "K_F", "I_F", "K_n", "I_n", "D_v")},
         extra={k: [("negative", -1.0)]
                for k in ("K_P", "D_P", "I_P", "K_F", "I_F", "K_n", "I_n", "D_v")}),
    Spec("OSCGains", lambda E: kdgc.OSCGains,
         {k: 1.0 for k in ("K_P", "D_P", "I_P", "K_F", "I_F", "K_n", "I_n", "D_v")},
         extra={k: [("negative", -1.0), ("bool", True)]
                for k in ("K_P", "D_P", "I_P", "K_F", "I_F", "K_n", "I_n", "D_v")}),
    Spec("ImpedanceParams", lambda E: kdgc.ImpedanceParams,
         {k: 1.0 for k in ("K_P", "D_P", "M_P", "K_F", "D_F", "M_F", "K_n", "D_n")},
         extra={k: [("negative", -1.0)] + ([("zero", 0.0)] if k in ("M_P", "M_F", "D_n") else [])
                for k in ("K_P", "D_P", "M_P", "K_F", "D_F", "M_F", "K_n", "D_n")}),
    *(Spec(f"{cls.__name__}.fit", lambda E, c=cls: c.fit,
           {"robot": lazy("r"), "surface": lazy("wall"), "contact": lazy("contact"),
            "dt": 1e-3, "delay": 0, "configurations": [Q0], "margin": 0.1,
            "force_bandwidth": 10.0, "motion_bandwidth": 20.0, "force_filter": 300.0,
            "reference": lazy("position")},
           # surface=None: free space (the contact is then not used); the others: defaults
           none_ok=_s("surface", "configurations", "force_bandwidth", "motion_bandwidth",
                      "force_filter", "reference"),
           extra={"robot": [("a name", "planar3"), ("another robot", lazy("other_robot"))],
                  "surface": [("3-D", lazy("wall3"))],
                  "contact": [("a surface", lazy("wall")),
                              ("Contacts", Lazy(lambda E: kdgc.Contacts(E.contact, E.contact)))],
                  "dt": [("zero", 0.0), ("negative", -1e-3)],
                  "delay": [("negative", -1)],
                  "configurations": [("none", np.zeros((0, 3))), ("other nq", np.zeros((2, 4))),
                                     ("one number", 0.5)],
                  "margin": [("zero", 0.0), ("one", 1.0)],
                  "force_bandwidth": [("zero", 0.0), ("negative", -1.0),
                                      ("below the smallest gain", 0.01)],
                  "motion_bandwidth": [("zero", 0.0), ("negative", -1.0),
                                       ("above 0.15/dt", 1e4)],
                  "force_filter": [("zero", 0.0), ("above Nyquist", 1e9)],
                  "reference": [("wrong size", kdgc.ConstantReference([0.4, 0.0, 0.0]))]},
           )
      for cls in (kdgc.HybridGains, kdgc.ImpedanceParams)),
    # ----------------------------------------------------- decomposition
    Spec("decompose", lambda E: kdgc.decompose,
         {"J": np.eye(2, 3), "Jdot": np.zeros((2, 3)), "with_R": True, "tol": 1e-8,
          "damping": kdgc.DampedLeastSquares()},
         none_ok=_s("Jdot", "damping"),  # no derivatives; exact pseudo-inverse
         extra={"J": [("wide", np.ones((3, 2))), ("no rows", np.zeros((0, 3))),
                      ("1-D", [1.0, 0.0, 0.0]), ("zero", np.zeros((2, 3))),
                      ("tiny", 1e-200 * np.eye(2, 3)), ("huge", 1e200 * np.eye(2, 3))],
                "Jdot": [("other shape", np.zeros((3, 3)))],
                "tol": [("negative", -1.0), ("above one", 2.0)]}),
    Spec("decompose(no damping)", lambda E: kdgc.decompose, {"J": np.eye(2, 3)},
         only_extra=_s("J"),
         extra={"J": [("singular", np.array([[1.0, 0, 0], [1.0, 0, 0]])),
                      ("tiny", 1e-200 * np.eye(2, 3)), ("huge", 1e200 * np.eye(2, 3))]}),
    Spec("JointSplit.check", lambda E: E.js.check, {"tol": 1e-12},
         # a negative tolerance fails every identity: CheckFailed (a KdgcError)
         extra={"tol": [("negative", -1.0)]}),
    Spec("JointSplit.with_null_basis", lambda E: E.js.with_null_basis,
         {"N": np.array([[0.0], [0.0], [-1.0]])}),
    Spec("TaskSplit.embed", lambda E: E.sphere.split(F2).embed, {"m": 2},
         extra={"m": [("below d", 1)]}),
    Spec("NullBasisContinuation()", lambda E: kdgc.NullBasisContinuation(), {"js": lazy("js")}),
    Spec("NullBasisContinuation.align", lambda E: _continued(E).align,
         {"N": np.array([[0.0], [0.0], [1.0]])}),
    Spec("NullBasisContinuation.commit", lambda E: kdgc.NullBasisContinuation().commit,
         {"N": np.array([[0.0], [0.0], [1.0]])},
         # a non-finite basis is refused when it is aligned to (above), not stored
         skip={"N": _s("nan-array")}),
    # ----------------------------------------------------------- null space
    Spec("Manipulability", lambda E: kdgc.Manipulability, {"kappa": 100.0},
         extra={"kappa": [("negative", -1.0)]}),
    Spec("JointPosture", lambda E: kdgc.JointPosture, {"q_ref": [0.0, 0.5, 0.5], "gain": 1.0},
         extra={"gain": [("negative", -1.0)]},
         # the size of q_ref is checked against the robot when a controller binds it
         skip={"q_ref": _s("longer")}),
    # ------------------------------------------------------------- sensing
    Spec("ForceSensor", lambda E: kdgc.ForceSensor,
         {"noise_std": 0.1, "bias": [0.5, 0.0], "delay_steps": 1, "seed": 3},
         none_ok=_s("seed"),  # a fresh random generator
         extra={"noise_std": [("negative", -1.0)], "delay_steps": [("negative", -1)],
                "seed": [("negative", -1)]},
         # bias: a number or one per coordinate, of any length (checked at the call)
         skip={"bias": _s("longer")}),
    Spec("ForceSensor(t, f)", lambda E: E.sensor, {"t": 0.0, "f": [1.0, 2.0]},
         # the force of any task size is sensed (a scalar bias)
         skip={"f": _s("longer")}),
    Spec("ForceSensor(bias)(t, f)", lambda E: kdgc.ForceSensor(bias=[1.0, 2.0, 3.0]),
         {"t": 0.0, "f": [1.0, 2.0, 3.0]}, only_extra=_s("f"), walk=("f",),
         extra={"f": [("other length than bias", [1.0, 2.0])]}),
    Spec("WristSensor", lambda E: kdgc.WristSensor,
         {"offset": [0.0, 0.0, 0.05, 0.0, 0.0, 0.5], "frame": "link3", "bias": [0.0] * 6,
          "payload": (0.5, [0.0, 0.0, 0.02]), "noise_std": 0.1, "seed": 3,
          "estimate": (0.5, [0.0, 0.0, 0.02], [0.0] * 6), "inertia": "sensed"},
         none_ok=_s("offset", "frame", "seed", "estimate"),  # identity, flange, fresh, exact
         extra={"offset": [("not a rotation", 2.0 * np.eye(4)), ("3x3", np.eye(3))],
                "payload": [("negative mass", (-0.5, [0.0, 0.0, 0.0])),
                            ("2-D com", (0.5, [0.0, 0.0]))],
                "noise_std": [("negative", -0.1)], "seed": [("negative", -1)],
                "estimate": [("two values", (0.5, [0.0, 0.0, 0.0]))],
                "inertia": [("unknown", "exact")]},
         # any name is a frame's until the robot is known (UnknownFrameError at use)
         skip={"frame": _s("str")}),
    Spec("WristSensor.reading", lambda E: E.wrist.reading,
         {"robot": lazy("r"), "q": Q0, "v": V0, "a": V0, "f_tip": [1.0, 2.0]},
         none_ok=_s("v", "a", "f_tip"),  # at rest, no contact
         extra={"robot": [("another robot", lazy("other_robot"))]}),
    *(Spec(f"WristSensor.{name}", lambda E, n=name: getattr(E.wrist, n),
           {"robot": lazy("r"), "q": Q0, "reading": [0.0, 0.0, 5.0, 0.0, 0.0, 0.0], "v": V0,
            "a": V0}, none_ok=_s("v", "a"))  # the static compensation
      for name in ("wrench", "tip_wrench")),
    Spec("WristSensor(t, f, robot, q, v, a)", lambda E: E.wrist,
         {"t": 0.0, "f": [1.0, 2.0], "robot": lazy("r"), "q": Q0, "v": V0, "a": V0},
         none_ok=_s("v", "a")),  # zero
    Spec("WristSensor.mount_on", lambda E: E.wrist.mount_on, {"robot": lazy("r")}),
    Spec("WristSensor.with_estimate", lambda E: E.wrist.with_estimate,
         {"estimate": (0.4, [0.0, 0.0, 0.01], [0.1] * 6)}, none_ok=_s("estimate")),
    Spec("identify_payload", lambda E: kdgc.identify_payload,
         {"robot": lazy("other_robot"), "source": lazy("wrist"), "poses": None, "mount": None,
          "samples": 2},
         none_ok=_s("poses", "mount"),  # the default poses, the sensor's own mounting
         extra={"robot": [("without gravity", lazy("r"))], "samples": [("zero", 0)],
                "source": [("one pair", [([0.0] * 7, [0.0] * 6)]),
                           ("two poses", ([[0.0] * 7] * 2, [[0.0] * 6] * 2))],
                "poses": [("two", [[0.0] * 7] * 2), ("one joint short", [[0.0] * 6] * 5)]}),
    # ------------------------------------------------------------- contact
    Spec("SpringDamperContact", lambda E: kdgc.SpringDamperContact,
         {"surface": lazy("wall"), "stiffness": 1e5, "damping": 100.0, "clamp_tension": False,
          "active": lambda t: True},
         none_ok=_s("active"),  # always active
         extra={"stiffness": [("negative", -1.0)], "damping": [("negative", -1.0)]}),
    Spec("Contacts", lambda E: lambda a, b: kdgc.Contacts(a, b),
         {"a": lazy("contact"), "b": lazy("contact")},
         extra={"b": [("a surface", lazy("wall"))]}),
    Spec("MuJoCo", lambda E: kdgc.MuJoCo,
         {"timestep": 1e-4, "integrator": "RK4", "collisions": "tip", "tip_radius": 1e-3,
          "impedance": 1e-3, "friction_damping": 100.0, "edit": lambda spec: None,
          "check": True},
         none_ok=_s("timestep", "friction_damping", "edit"),  # the defaults
         extra={"timestep": [("negative", -1e-4)], "integrator": [("unknown", "verlet")],
                "collisions": [("unknown", "links")], "tip_radius": [("zero", 0.0)],
                "impedance": [("one", 1.0)], "friction_damping": [("negative", -1.0)]}),
    Spec("SpringDamperContact.force", lambda E: E.contact.force,
         {"p": [0.41, 0.0], "pdot": [0.0, 0.0], "t": 0.0}),
    Spec("SpringDamperContact.penetration", lambda E: E.contact.penetration, {"p": [0.41, 0.0]}),
    # --------------------------------------------------------------- model
    Spec("kdgc_model", lambda E: kdgc.kdgc_model,
         {"robot": lazy("r"), "q": Q0, "v": V0, "surface": lazy("wall")},
         none_ok=_s("surface"),  # free space
         extra={"robot": [("another robot", lazy("other_robot"))],
                "surface": [("3-D", lazy("wall3"))]}),
    # with a snapshot, q and v are not used (documented: "reuse an existing snapshot")
    Spec("kdgc_model(snapshot)", lambda E: kdgc.kdgc_model,
         {"robot": lazy("r"), "q": None, "v": None, "snapshot": lazy("snapshot")},
         walk=("snapshot",), none_ok=_s("snapshot")),
    Spec("task_split", lambda E: kdgc.task_split,
         {"surface": lazy("wall"), "snapshot": lazy("snapshot")},
         none_ok=_s("surface"),
         extra={"surface": [("3-D", lazy("wall3"))]}),
    Spec("KDGCModel.torque", lambda E: E.model.torque,
         {"rdd_P": [1.0], "rdd_F": [0.5], "qdd_null": [0.2], "f_P": [0.0], "f_F": [1.0],
          "tau_null": [0.0]},
         none_ok=_s("f_P", "f_F", "tau_null")),  # no force, no null torque
    Spec("KDGCModel.accelerations", lambda E: E.model.accelerations, {"qdd": [0.1, 0.2, 0.3]}),
    # ------------------------------------------------------ robot, registry
    Spec("load_robot", lambda E: kdgc.load_robot,
         {"name": "planar3", "task": "xy", "gravity": [0.0, 0.0, 0.0], "load_visuals": False},
         none_ok=_s("task", "gravity"),  # the robot's default task; Pinocchio's gravity
         extra={"name": [("unknown", "nope")], "task": [("unsupported", "pose")]}),
    Spec("Robot.from_urdf", lambda E: kdgc.Robot.from_urdf,
         {"path": lazy("urdf"), "tip_frame": "tip", "task": "xy", "package_dirs": [],
          "locked_joints": (), "gravity": [0.0, 0.0, 0.0], "q0": [0.0, 0.5, 0.5],
          "name": "p3", "load_visuals": False},
         # locked_joints=None: no locked joints (documented, as ())
         none_ok=_s("package_dirs", "gravity", "q0", "name", "locked_joints"),
         extra={"path": [("missing", "/nonexistent/robot.urdf")],
                "tip_frame": [("unknown", "tool0")], "locked_joints": [("unknown", ["nope"])]},
         # a name is any string
         skip={"name": _s("str")}),
    Spec("load_robot(tool)", lambda E: kdgc.load_robot,
         {"name": "planar3", "load_visuals": False, "tool": kdgc.Tool([0.0, 0.0, 0.1])},
         walk=("tool",), none_ok=_s("tool"),  # no tool
         extra={"tool": [("an offset", [0.0, 0.0, 0.1]), ("a number", 0.1)]}),
    Spec("Robot.from_urdf(tool)", lambda E: kdgc.Robot.from_urdf,
         {"path": lazy("urdf"), "tip_frame": "tip", "task": "xy", "load_visuals": False,
          "tool": kdgc.Tool([0.0, 0.0, 0.1], mass=0.5)},
         walk=("tip_frame", "tool"), none_ok=_s("tool"),
         extra={"tip_frame": [("unknown", "tool0"), ("the fixed base", "base_link")],
                "tool": [("an offset", [0.0, 0.0, 0.1])]},
         skip={"tip_frame": _s("str")}),  # "a" is an unknown frame: in extra already
    Spec("Tool", lambda E: kdgc.Tool,
         {"offset": [0.0, 0.0, 0.1], "mass": 0.5, "com": [0.0, 0.0, 0.05],
          "inertia": [[1e-3, 0.0, 0.0], [0.0, 1e-3, 0.0], [0.0, 0.0, 1e-3]]},
         none_ok=_s("inertia"),  # a point mass
         extra={"offset": [("2-D", [0.0, 0.1]), ("3x3", np.eye(3)),
                           ("a scaled 4x4", np.diag([2.0, 1.0, 1.0, 1.0])),
                           ("a reflection", np.diag([1.0, 1.0, -1.0, 1.0]))],
                "mass": [("negative", -0.5), ("zero, with an inertia", 0.0)],
                "com": [("2-D", [0.0, 0.0])],
                "inertia": [("negative moment", np.diag([1e-3, 1e-3, -1e-3])),
                            ("not symmetric", [[1e-3, 1e-4, 0.0], [0.0, 1e-3, 0.0],
                                               [0.0, 0.0, 1e-3]]),
                            ("triangle", np.diag([1e-3, 1e-3, 3e-3])),
                            ("3-vector", [1e-3, 1e-3, 1e-3])]}),
    Spec("Robot.with_tool", lambda E: E.r.with_tool, {"tool": kdgc.Tool([0.0, 0.0, 0.1])},
         none_ok=_s("tool"),  # no tool
         extra={"tool": [("an offset", [0.0, 0.0, 0.1]), ("a number", 0.1)]}),
    Spec("Robot", lambda E: kdgc.Robot,
         {"model": Lazy(lambda E: E.r.model), "tip_frame": "tip", "task": "xy",
          "q0": [0.0, 0.5, 0.5]},
         none_ok=_s("q0"),  # the neutral configuration
         extra={"tip_frame": [("unknown", "tool0")], "task": [("too big", "pose")]}),
    Spec("Robot.compute", lambda E: E.r.compute, {"q": Q0, "v": V0}),
    Spec("Robot.check_state", lambda E: E.r.check_state, {"q": Q0, "v": V0}),
    Spec("Robot.forward_dynamics", lambda E: E.r.forward_dynamics,
         {"q": Q0, "v": V0, "tau": [0.0, 0.0, 0.0], "f": [0.0, 0.0]},
         none_ok=_s("f")),  # no tip force
    Spec("Robot.kinetic_energy", lambda E: E.r.kinetic_energy, {"q": Q0, "v": V0}),
    Spec("Robot.potential_energy", lambda E: E.r.potential_energy, {"q": Q0}),
    Spec("Robot.tip_placement", lambda E: E.r.tip_placement, {"q": Q0}),
    Spec("Robot.difference", lambda E: E.r.difference, {"q0": Q0, "q1": Q0}),
    Spec("Robot.integrate", lambda E: E.r.integrate, {"q": Q0, "dq": [0.1, 0.0, 0.0]}),
    Spec("Robot.with_task", lambda E: E.r.with_task, {"task": "xy"},
         extra={"task": [("unknown", "joint")]}),
    # --------------------------------------------------------- controllers
    Spec("HybridController", lambda E: kdgc.HybridController,
         {"robot": lazy("r"), "surface": lazy("wall"), "gains": kdgc.HybridGains(),
          "position": lazy("position"), "force": lazy("force"),
          "null": kdgc.Manipulability(10.0), "dt": 1e-3, "diagnostics": True,
          "use_Edot": True, "singularity": "damped", "torque_limit": 50.0,
          "force_filter": 100.0, "contact_loss": kdgc.ContactLoss(), "backend": "numpy",
          "tangential": kdgc.TangentialEstimate(20.0, observer=False),
          "normal": kdgc.NormalEstimate(1.0)},
         # (surface=None is free space, then a force reference is refused: not a bad value)
         none_ok=_s("surface", "gains", "force", "null", "singularity", "torque_limit",
                    "force_filter", "contact_loss", "tangential", "normal"),
         extra={"robot": [("not a robot", lazy("wall"))],
                "surface": [("3-D", lazy("wall3"))],
                "position": [("wrong size", kdgc.ConstantReference([0.4, 0.0, 0.0]))],
                "force": [("wrong size", kdgc.ConstantReference([1.0, 2.0, 3.0]))],
                "dt": [("zero", 0.0), ("negative", -1e-3)],
                "torque_limit": [("negative", -1.0), ("two joints", [1.0, 2.0]),
                                 ("unknown", "max")],
                "force_filter": [("zero", 0.0), ("negative", -1.0), ("NaN", NAN),
                                 ("above Nyquist", 600.0)],
                "tangential": [("a cutoff alone", 20.0), ("policy", kdgc.ContactLoss()),
                               ("above Nyquist", kdgc.TangentialEstimate(600.0))],
                "normal": [("a cutoff alone", 1.0), ("policy", kdgc.TangentialEstimate()),
                           ("above Nyquist", kdgc.NormalEstimate(600.0))],
                "backend": [("unknown", "cuda")]},
         ),
    Spec("OSCHybridController", lambda E: kdgc.OSCHybridController,
         {"robot": lazy("r"), "surface": lazy("wall"), "gains": kdgc.OSCGains(),
          "position": lazy("position"), "force": lazy("force"),
          "null": kdgc.Manipulability(10.0), "dt": 1e-3, "diagnostics": True,
          "singularity": "raise", "torque_limit": 50.0, "force_filter": 100.0,
          "backend": "numpy"},
         none_ok=_s("surface", "gains", "force", "null", "singularity", "torque_limit",
                    "force_filter"),
         extra={"robot": [("not a robot", lazy("wall"))],
                "gains": [("hybrid gains", kdgc.HybridGains())],
                "singularity": [("damped", "damped")],
                "position": [("wrong size", kdgc.ConstantReference([0.4, 0.0, 0.0]))],
                "force": [("wrong size", kdgc.ConstantReference([1.0, 2.0, 3.0]))],
                "dt": [("zero", 0.0)], "torque_limit": [("negative", -1.0)],
                "force_filter": [("above Nyquist", 600.0)], "backend": [("unknown", "cuda")]},
         ),
    Spec("ImpedanceController", lambda E: kdgc.ImpedanceController,
         {"robot": lazy("r"), "surface": lazy("wall"), "params": kdgc.ImpedanceParams(),
          "position": lazy("position"), "null": None, "dt": 1e-3, "diagnostics": False,
          "use_Edot": False, "singularity": None, "torque_limit": None,
          "force_filter": None, "backend": "auto"},
         none_ok=_s("surface", "params", "null", "singularity", "torque_limit", "force_filter"),
         extra={"dt": [("zero", 0.0)],
                "position": [("wrong size", kdgc.ConstantReference([0.4]))]}),
    *(Spec(f"{name}(t, q, v, f)", lambda E, a=attr: getattr(E, a),
           {"t": 0.0, "q": Q0, "v": V0, "f": [0.0, 0.0]})
      for name, attr in (("HybridController", "hybrid"), ("ImpedanceController", "impedance"))),
    Spec("HybridController.gains=", lambda E: lambda gains: setattr(E.hybrid, "gains", gains),
         {"gains": kdgc.HybridGains()},
         extra={"gains": [("impedance params", kdgc.ImpedanceParams())]}),
    # ---------------------------------------------------------- simulation
    Spec("simulate", lambda E: kdgc.simulate,
         {"robot": lazy("r"), "controller": lazy("hybrid"), "contact": lazy("contact"),
          "q0": Q0, "v0": V0, "duration": 0.002, "dt": 1e-3, "substeps": 1,
          "progress": False, "sensor": kdgc.ForceSensor()},
         none_ok=_s("contact", "q0", "v0", "dt", "sensor"),  # no contact, defaults
         extra={"robot": [("another robot", lazy("other_robot"))],
                "contact": [("a surface", lazy("wall"))],
                "duration": [("zero", 0.0), ("negative", -1.0), ("not a multiple", 0.0015),
                             ("1e7 s", 1e7), ("1e300 s", 1e300)],
                "dt": [("other than the controller's", 2e-3), ("zero", 0.0)],
                "substeps": [("zero", 0)]}),
    Spec("simulate(engine)", lambda E: kdgc.simulate,
         {"robot": lazy("r"), "controller": lazy("hybrid"), "contact": lazy("contact"),
          "duration": 0.002, "engine": "kdgc"}, walk=("engine",),
         extra={"engine": [("unknown", "bullet"),
                           ("MuJoCo, 1e12 steps per period",
                            Lazy(lambda E: kdgc.MuJoCo(timestep=1e-15)))]}),
    Spec("SimulationResult.save", lambda E: _result().save,
         {"path": Lazy(lambda E: _result_folder() / "saved.npz")},
         skip={"path": _s("str")}),  # any string is a path (and would write a file here)
    Spec("SimulationResult.report", lambda E: _result().report,
         {"bounds": {"peak_force": 100.0, "incomplete": None}, "window": 0.1},
         none_ok=_s("bounds"),  # the default bounds
         extra={"bounds": [("unknown name", {"peak": 1.0}), ("bool bound", {"peak_force": True}),
                           ("text bound", {"effort_limit": "1"}),
                           ("nan bound", {"incomplete": NAN})],
                "window": [("negative", -0.1), ("bool", True)]}),
    Spec("SimulationResult.load", lambda E: kdgc.SimulationResult.load,
         {"path": Lazy(lambda E: _saved_result())},
         extra={"path": [("missing", "/nonexistent/run.npz"), ("a URDF", lazy("urdf"))]}),
]


def _continued(E):
    cont = kdgc.NullBasisContinuation()
    cont.commit(np.array([[0.0], [0.0], [1.0]]))
    return cont


@functools.cache
def _result_folder():
    import tempfile
    from pathlib import Path

    return Path(tempfile.mkdtemp(prefix="kdgc_walk_"))


@functools.cache
def _result():
    E = env()
    return kdgc.simulate(E.r, E.hybrid, E.contact, duration=0.002)


@functools.cache
def _saved_result():
    return str(_result().save(_result_folder() / "run.npz"))


#: (callable name, argument, label or "*") -> why the case fails where the author of this
#: walk may not edit (another engineer fixes those modules)
_ROBOT = "kdgc/robot.py, fixed by another engineer"
_CONTACT = "kdgc/simulation/contact.py, outside this change"
XFAIL: dict[tuple[str, str, str], str] = {
}


def _cases():
    for spec in SPECS:
        for arg, valid in spec.args.items():
            if spec.walk is not None and arg not in spec.walk:
                continue
            if arg in spec.only_extra:
                bad = []
            else:
                bad = [] if arg in spec.none_ok else [WRONG_TYPES[0]]
                bad += list(WRONG_TYPES[1:]) + _numeric_extras(valid)
            bad += spec.extra.get(arg, [])
            skip = spec.skip.get(arg, frozenset())
            for label, value in bad:
                if label in skip:
                    continue
                case_id = f"{spec.name}-{arg}-{label}"
                reason = (XFAIL.get((spec.name, arg, label)) or XFAIL.get((spec.name, arg, "*"))
                          or XFAIL.get((spec.name, "*", "*")))
                marks = [pytest.mark.xfail(strict=False, reason=reason)] if reason else []
                yield pytest.param(spec, arg, value, id=case_id, marks=marks)


_VALID: dict[str, bool] = {}


def _valid_call_works(spec: Spec) -> None:
    """The spec's valid call succeeds (once per spec)."""
    if spec.name not in _VALID:
        E = env()
        spec.target(E)(**{k: resolve(E, v) for k, v in spec.args.items()})
        _VALID[spec.name] = True


@pytest.mark.parametrize("spec, arg, bad", list(_cases()))
def test_bad_argument_raises_a_kdgc_error(spec, arg, bad):
    _valid_call_works(spec)
    E = env()
    kwargs = {k: resolve(E, v) for k, v in spec.args.items()}
    kwargs[arg] = resolve(E, bad)
    fn = spec.target(E)
    with pytest.raises(kdgc.KdgcError) as exc:
        fn(**kwargs)
    assert str(exc.value), "the error has no message"


#: public names that are not walked, and why
NOT_WALKED = {
    "ROBOTS": "a read-only mapping of RobotDescription entries (load_robot is walked)",
    "RobotDescription": "registry entries built by kdgc; their load() is load_robot's",
    "Snapshot": "returned by Robot.compute, not built from user input",
    "NullObjective": "an abstract base (Manipulability and JointPosture are walked)",
    "PayloadEstimate": "returned by identify_payload (WristSensor's estimate is walked)",
}


def test_every_public_name_is_walked():
    """A name added to kdgc.__all__ is walked here or listed in NOT_WALKED."""
    walked = {re.split(r"[.(]", spec.name)[0] for spec in SPECS}
    missing = [name for name in kdgc.__all__
               if name not in walked and name not in NOT_WALKED
               and not (isinstance(getattr(kdgc, name), type)
                        and issubclass(getattr(kdgc, name), BaseException | Warning))]
    assert not missing, f"add these public names to the walk (or to NOT_WALKED): {missing}"
