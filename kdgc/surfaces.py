"""Constraint surfaces φ(p) = 0 (paper eq. 11).

Convention (written once, here): the environment occupies the side φ > 0, so
the force direction E_F = +∇φ/‖∇φ‖ points **into** the environment. For the
shipped surfaces φ is a signed distance [m] (positive = penetration depth), except a
:class:`HeightField`'s (the vertical gap h(x, y) − z [m]).

Every surface gives, at a position p (d,) [m] in the world frame (d = 2 for a
planar "xy" task, 3 otherwise):

* ``phi(p)`` (k,) [m], ``jacobian(p)`` J_φ (k, d), ``hessian(p)`` ∇²φ (k, d, d) [1/m],
* ``jacobian_dot(p, pdot)`` J̇_φ (k, d) [1/s], rows (∇²φ_a ṗ)ᵀ,
* ``split(p, pdot)`` the geometrically compatible split E_P, E_F (eqs. 12-14).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np

from kdgc._checks import _real_array, as_array, as_int, as_scalar
from kdgc.errors import ConfigurationError, KdgcError, ShapeError, SurfaceMismatch
from kdgc.task_space import TaskSplit, split_from_constraint


class Surface(ABC):
    """A set of k constraints φ(p) = 0 on the tip position (environment at φ > 0)."""

    #: position dimension d (2 or 3); None if it adapts to the input
    dim: int | None = None
    #: number of constraints k
    k: int = 1
    #: True when J_φ is constant (planes): E_P, E_F are then computed once
    flat: bool = False

    def __setattr__(self, name, value):
        if self.__dict__.get("_frozen", False):
            raise ConfigurationError(
                f"{type(self).__name__}.{name} cannot be changed after construction "
                "(controllers cache what they derive from it); build a new surface"
            )
        super().__setattr__(name, value)

    def _freeze(self) -> None:
        """Make the surface immutable (arrays read-only, attributes fixed)."""
        for value in self.__dict__.values():
            if isinstance(value, np.ndarray):
                value.flags.writeable = False
        object.__setattr__(self, "_frozen", True)

    @abstractmethod
    def _phi(self, p: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def _jacobian(self, p: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def _hessian(self, p: np.ndarray) -> np.ndarray: ...

    def _point(self, p, name: str = "p") -> np.ndarray:
        if self.dim is None:
            return as_array(p, (None,), name)
        try:
            return as_array(p, (self.dim,), name)
        except ShapeError as exc:
            got = exc.got
            if got is None or len(got) != 1 or not isinstance(got[0], int) or got[0] == self.dim:
                raise  # not a position of another dimension (None, complex, a matrix, ...)
            raise SurfaceMismatch(
                f"{type(self).__name__} is {self.dim}-D but '{name}' has shape "
                f"{exc.got}; use a surface of the task's position dimension (2 for the "
                "'xy' task, 3 for 'position' and 'pose')"
            ) from exc

    def check_dim(self, d: int) -> None:
        """Raise :class:`SurfaceMismatch` unless the surface fits position dimension d."""
        if type(d) is not int:
            d = as_int(d, "the position dimension d (2 or 3)", minimum=1)
        if self.dim is not None and self.dim != d:
            raise SurfaceMismatch(
                f"{type(self).__name__} is {self.dim}-D but the task has {d} position "
                f"coordinates; build the surface with {d}-D points and vectors"
            )
        if self.k >= d:
            raise SurfaceMismatch(
                f"{self.k} constraints leave no motion-controlled direction in {d}-D; "
                f"use at most {d - 1}"
            )

    def phi(self, p) -> np.ndarray:
        """Constraint values φ(p) (k,) [m]; > 0 inside the environment."""
        return self._phi(self._point(p))

    def jacobian(self, p) -> np.ndarray:
        """J_φ(p) = ∂φ/∂p (k, d), world frame."""
        return self._jacobian(self._point(p))

    def hessian(self, p) -> np.ndarray:
        """∇²φ_a(p) for each constraint (k, d, d) [1/m]."""
        return self._hessian(self._point(p))

    def jacobian_dot(self, p, pdot) -> np.ndarray:
        """Time variation of J_φ along ṗ (k, d) [1/s]: rows (∇²φ_a ṗ)ᵀ."""
        p = self._point(p)
        pdot = as_array(pdot, p.shape, "pdot")
        return self._hessian(p) @ pdot

    def split(self, p, pdot=None) -> TaskSplit:
        """The geometrically compatible split at p (eqs. 12-14), with Ė if ṗ is given.

        Args:
            p: tip position (d,) [m].
            pdot: tip velocity (d,) [m/s], or None.

        Raises:
            SurfaceMismatch: wrong dimension, or ∇φ = 0 / dependent constraints at p.
        """
        p = self._point(p)
        self.check_dim(p.shape[0])
        G = self._jacobian(p)
        Gdot = None
        if pdot is not None:
            pdot = as_array(pdot, p.shape, "pdot")
            Gdot = self._hessian(p) @ pdot
        return split_from_constraint(G, Gdot, phi=self._phi(p), where=type(self).__name__)

    def intersect(self, other: Surface) -> Intersection:
        """The intersection of two surfaces (k = k₁ + k₂ constraints)."""
        return Intersection(self, other)


def _unit(v, name: str) -> np.ndarray:
    v = as_array(v, (None,), name)
    with np.errstate(over="ignore", under="ignore"):
        nv = np.linalg.norm(v)
    if not 1e-150 < nv < 1e150:  # vᵀv would under- or overflow: scale by max |v_i| first
        vmax = float(np.max(np.abs(v))) if v.size else 0.0
        if vmax == 0.0:
            raise ConfigurationError(
                f"'{name}' must be a non-zero vector, got {v.tolist()}; give a direction "
                "(any length, it is normalised)")
        v = v / vmax
        nv = np.linalg.norm(v)
    return v / nv


def _flag(x, cls: str, name: str) -> bool:
    if not isinstance(x, bool | np.bool_):
        raise ConfigurationError(
            f"{cls}: '{name}' must be True or False, got {x!r}; True when the material is "
            f"inside the surface")
    return bool(x)


class Plane(Surface):
    """A flat wall (a line for d = 2): φ = nᵀ(p − p₀) [m].

    Args:
        point: a point p₀ on the plane (d,) [m].
        normal: normal pointing **into** the environment (d,); normalised here.

    Example: the paper's wall, material at x > 0.4 m:
        ``Plane(point=[0.4, 0.0], normal=[1.0, 0.0])``
    """

    flat = True

    def __init__(self, point, normal):
        self.point = as_array(point, (None,), "point")
        if self.point.shape[0] not in (2, 3):
            raise ShapeError("point", ("2 or 3",), self.point.shape,
                             hint="give a point (x, y) for the 'xy' task or (x, y, z) [m]")
        self.normal = _unit(as_array(normal, self.point.shape, "normal"), "normal")
        self.dim = self.point.shape[0]
        self.offset = float(self.normal @ self.point)  # φ = nᵀp − offset
        if not np.isfinite(self.offset):
            raise ConfigurationError(
                f"Plane: n·point overflows for point {self.point.tolist()}; give a point on "
                "the plane of a reasonable size [m]")
        self._freeze()

    def _phi(self, p):
        return np.array([self.normal.dot(p) - self.offset])

    def _jacobian(self, p):
        return self.normal[None, :].copy()

    def _hessian(self, p):
        return np.zeros((1, self.dim, self.dim))

    def __repr__(self):
        return f"Plane(point={self.point.tolist()}, normal={self.normal.tolist()})"


class Sphere(Surface):
    """A sphere (a circle for d = 2).

    φ = R − ‖p − c‖ when the environment is inside (``inside=True``, a ball or
    disc obstacle pressed from outside), φ = ‖p − c‖ − R when it is outside (a
    bowl pressed from inside) [m].

    Args:
        center: c (d,) [m].
        radius: R [m], > 0.
        inside: whether the material is inside the sphere.
    """

    def __init__(self, center, radius, inside: bool = True):
        self.center = as_array(center, (None,), "center")
        if self.center.shape[0] not in (2, 3):
            raise ShapeError("center", ("2 or 3",), self.center.shape,
                             hint="give a center (x, y) for the 'xy' task or (x, y, z) [m]")
        self.radius = as_scalar(radius, "radius")
        if self.radius <= 0:
            raise ConfigurationError(f"radius must be > 0 [m], got {self.radius}")
        self.inside = _flag(inside, "Sphere", "inside")
        self.sign = 1.0 if self.inside else -1.0
        self.dim = self.center.shape[0]
        self._freeze()

    def _radial(self, p):
        x = p - self.center
        rho = np.linalg.norm(x)
        if rho < 1e-12:
            raise SurfaceMismatch(
                "the gradient of the sphere constraint vanishes at its center "
                f"{self.center.tolist()}; the tip must not be at the center"
            )
        return x, rho

    def _phi(self, p):
        return np.array([self.sign * (self.radius - np.linalg.norm(p - self.center))])

    def _jacobian(self, p):
        x, rho = self._radial(p)
        return (-self.sign * x / rho)[None, :]

    def _hessian(self, p):
        x, rho = self._radial(p)
        u = x / rho
        return (-self.sign * (np.eye(self.dim) - np.outer(u, u)) / rho)[None]

    def __repr__(self):
        return f"Sphere(center={self.center.tolist()}, radius={self.radius}, inside={self.inside})"


class Cylinder(Surface):
    """An infinite circular cylinder in 3-D.

    With d = (I − aaᵀ)(p − c) the offset from the axis: φ = R − ‖d‖ (material
    inside, ``inside=True``) or ‖d‖ − R (material outside) [m].

    Args:
        point: a point c on the axis (3,) [m].
        axis: axis direction a (3,); normalised here.
        radius: R [m], > 0.
        inside: whether the material is inside the cylinder.
    """

    dim = 3

    def __init__(self, point, axis, radius, inside: bool = True):
        self.point = as_array(point, (3,), "point")
        self.axis = _unit(as_array(axis, (3,), "axis"), "axis")
        self.radius = as_scalar(radius, "radius")
        if self.radius <= 0:
            raise ConfigurationError(f"radius must be > 0 [m], got {self.radius}")
        self.inside = _flag(inside, "Cylinder", "inside")
        self.sign = 1.0 if self.inside else -1.0
        self.P = np.eye(3) - np.outer(self.axis, self.axis)
        self._freeze()

    def _offset(self, p):
        d = self.P @ (p - self.point)
        rho = np.linalg.norm(d)
        if rho < 1e-12:
            raise SurfaceMismatch(
                "the gradient of the cylinder constraint vanishes on its axis; the tip "
                "must not be on the axis"
            )
        return d, rho

    def _phi(self, p):
        return np.array([self.sign * (self.radius - np.linalg.norm(self.P @ (p - self.point)))])

    def _jacobian(self, p):
        d, rho = self._offset(p)
        return (-self.sign * d / rho)[None, :]

    def _hessian(self, p):
        d, rho = self._offset(p)
        u = d / rho
        return (-self.sign * (self.P - np.outer(u, u)) / rho)[None]

    def __repr__(self):
        return (f"Cylinder(point={self.point.tolist()}, axis={self.axis.tolist()}, "
                f"radius={self.radius}, inside={self.inside})")


class ImplicitSurface(Surface):
    """Any constraint φ(p) = 0 given as callables.

    Args:
        phi: p ↦ φ (k,) (a scalar is taken as k = 1).
        grad: p ↦ J_φ (k, d) (a (d,) vector is taken as k = 1).
        hess: p ↦ ∇²φ (k, d, d) (a (d, d) matrix is taken as k = 1).
        dim: position dimension d (2 or 3); None infers it from the input.
        k: number of constraints.

    The environment must be on the side φ > 0. For :class:`SpringDamperContact`
    the penetration is taken as φ/‖∇φ‖ (exact for a signed distance).
    """

    def __init__(self, phi, grad, hess, dim: int | None = None, k: int = 1):
        for name, f in (("phi", phi), ("grad", grad), ("hess", hess)):
            if not callable(f):
                raise ConfigurationError(f"ImplicitSurface: '{name}' must be callable")
        self._f, self._g, self._h = phi, grad, hess
        if dim is not None:
            try:
                d = as_int(dim, "dim")
            except ConfigurationError:
                d = 0
            if d not in (2, 3):
                raise ConfigurationError(
                    f"ImplicitSurface: dim must be None (any), 2 (the 'xy' task) or 3 "
                    f"('position' and 'pose'), got {dim!r}")
            dim = d
        self.dim = dim
        self.k = as_int(k, "ImplicitSurface: k (the number of constraints)", minimum=1)
        self._freeze()

    def _call(self, f, p, shape, name):
        out = _real_array(f(p), shape, f"ImplicitSurface.{name}(p)")
        if self.k == 1 and out.shape == shape[1:]:
            out = out[None]
        return as_array(out, shape, f"ImplicitSurface.{name}(p)")

    def _phi(self, p):
        return self._call(lambda x: np.atleast_1d(self._f(x)), p, (self.k,), "phi")

    def _jacobian(self, p):
        return self._call(self._g, p, (self.k, p.shape[0]), "grad")

    def _hessian(self, p):
        return self._call(self._h, p, (self.k, p.shape[0], p.shape[0]), "hess")


#: the most samples a HeightField's MuJoCo grid may have (MuJoCo keeps them as float32)
HEIGHTFIELD_MAX_SAMPLES = 4_000_000
#: where a HeightField's MuJoCo grid starts below the region's low corner, in steps along
#: x and y (different irrational fractions: round coordinates miss the facets' edges)
GRID_SHIFT = np.array([(3.0 - 5.0**0.5) / 2.0, 2.0**0.5 - 1.0 - 0.138])
#: HeightField's material sides: φ = h − z ("below") or z − h ("above")
_MATERIALS = {"below": 1.0, "above": -1.0}


class HeightField(Surface):
    """A surface z = h(x, y) over the xy plane of the world frame (3-D), given by callables.

    φ = h(x, y) − z when the material is below the surface (``material="below"``: a table
    with bumps, pressed from above) and φ = z − h(x, y) when it is above
    (``material="above"``: a ceiling, pressed from below) [m], p = (x, y, z) [m] in the
    world frame. With s = +1 (below) or −1 (above):

        ∇φ = s (h_x, h_y, −1),    ∇²φ = s [[∂²h, 0], [0, 0]] (∂²h the 2×2 xy block) [1/m].

    φ is **not** a signed distance: it is the vertical gap, and ‖∇φ‖ = √(1 + |∇h|²) ≥ 1.
    The penetration :class:`~kdgc.SpringDamperContact` takes, δ = φ/‖∇φ‖, is the depth
    below the tangent plane at (x, y, h(x, y)): the distance to the surface to first
    order in the depth (its relative error grows as κ δ, κ the curvature [1/m]: below
    0.03 % on waves of 1 cm and 10 cm period, κ ≤ 40 1/m, at δ = 0.1 mm).

    kdgc's own engine evaluates the callables wherever the tip is (in Python, as an
    :class:`ImplicitSurface`). The MuJoCo engine builds a MuJoCo height field (an
    ``hfield`` geom) over ``region`` only, sampled every ``spacing`` (docs/mujoco.md),
    and takes the tip's contact with it from the callables (kdgc's penetration and the
    smooth normal, ``MuJoCo(height_field="smooth")``): there the tip must stay within the
    region. With ``MuJoCo(height_field="facets")`` the contact is MuJoCo's own, a facet's
    normal off the smooth one by about κ · spacing / 2, a contact per facet touched.

    Args:
        height: (x, y) ↦ h [m], x and y [m] floats (world frame).
        gradient: (x, y) ↦ (∂h/∂x, ∂h/∂y) [-].
        hessian: (x, y) ↦ the 2×2 matrix of the second derivatives of h [1/m].
        region: ((x_min, x_max), (y_min, y_max)) [m], world frame: where the MuJoCo
            engine builds the surface.
        spacing: the step of the MuJoCo grid [m] > 0 (see :meth:`grid`); at most
            HEIGHTFIELD_MAX_SAMPLES (4e6) samples in all.
        material: "below" or "above".

    The MuJoCo grid (:meth:`grid`) calls ``height`` and ``gradient`` on arrays of x and y
    when they broadcast (checked against point-by-point calls at a few samples), point
    by point otherwise. The callables are checked (shapes, finite values) at the
    region's centre here.

    Example: a table at z = 0.3 m with waves of 1 cm along y (period 10 cm), material
    below::

        k = 2 * np.pi / 0.1
        HeightField(lambda x, y: 0.3 + 0.01 * np.sin(k * y),
                    lambda x, y: (0.0, 0.01 * k * np.cos(k * y)),
                    lambda x, y: [[0.0, 0.0], [0.0, -0.01 * k**2 * np.sin(k * y)]],
                    region=((0.3, 0.6), (-0.2, 0.2)))
    """

    dim = 3

    def __init__(self, height, gradient, hessian, region, spacing: float = 5e-4,
                 material: str = "below"):
        for name, f in (("height", height), ("gradient", gradient), ("hessian", hessian)):
            if not callable(f):
                raise ConfigurationError(
                    f"HeightField: '{name}' must be a callable (x, y) -> "
                    f"{_HF_RETURNS[name]}, got {type(f).__name__}")
        if not isinstance(material, str) or material not in _MATERIALS:
            raise ConfigurationError(
                f"HeightField: material must be 'below' (φ = h − z: pressed from above) or "
                f"'above' (φ = z − h: pressed from below), got {material!r}")
        self._height, self._gradient, self._hess = height, gradient, hessian
        self.material = material
        self.sign = _MATERIALS[material]
        self.region = as_array(region, (2, 2), "HeightField: region ((x_min, x_max), "
                                               "(y_min, y_max)) [m]")
        extent = self.region[:, 1] - self.region[:, 0]
        if not np.all(extent > 0) or not np.all(np.isfinite(extent)):
            raise ConfigurationError(
                f"HeightField: region must be ((x_min, x_max), (y_min, y_max)) with x_min < "
                f"x_max and y_min < y_max [m], got {self.region.tolist()}")
        self.spacing = as_scalar(spacing, "HeightField: spacing [m]")
        if not 0 < self.spacing <= extent.min():
            raise ConfigurationError(
                f"HeightField: spacing must be > 0 and at most the region's smaller side "
                f"{extent.min():g} m (two samples along each axis), got {self.spacing} m")
        # samples along x and y: from GRID_SHIFT steps below the low corner to the high one
        # or beyond (the round-off of an exact multiple adds none)
        counts = np.ceil((extent / self.spacing + GRID_SHIFT) * (1.0 - 1e-12)) + 1.0
        if counts[0] * counts[1] > HEIGHTFIELD_MAX_SAMPLES:
            raise ConfigurationError(
                f"HeightField: a spacing of {self.spacing:g} m over the region "
                f"{self.region.tolist()} m makes {counts[0]:.3g} × {counts[1]:.3g} samples, "
                f"more than {HEIGHTFIELD_MAX_SAMPLES:.0e}; give a coarser spacing or a "
                f"smaller region (the part of the surface the tip reaches)")
        self.shape = (int(counts[1]), int(counts[0]))  # (rows along y, columns along x)
        xc, yc = (float(c) for c in self.region.mean(axis=1))
        for name, f in (("height", self._h_at), ("gradient", self._g_at),
                        ("hessian", self._H_at)):
            try:
                f(xc, yc)
            except Exception as exc:  # a user callable: any error is a configuration error
                what = (str(exc) if isinstance(exc, KdgcError)
                        else f"it raised {type(exc).__name__}: {exc}")
                raise ConfigurationError(
                    f"HeightField: {name}(x, y) at the region's centre ({xc:g}, {yc:g}) m: "
                    f"{what}; it must take two floats x, y [m] and return "
                    f"{_HF_RETURNS[name]}, finite") from exc
        self._freeze()

    # the callables at one point, checked (a float, or a float array, is taken as is)
    def _h_at(self, x: float, y: float) -> float:
        v = self._height(x, y)
        if isinstance(v, float) and math.isfinite(v):  # (NumPy's float64 is a float)
            return float(v)
        return as_scalar(v, "HeightField.height(x, y)")

    def _g_at(self, x: float, y: float) -> np.ndarray:
        return _floats(self._gradient(x, y), (2,), "HeightField.gradient(x, y)")

    def _H_at(self, x: float, y: float) -> np.ndarray:
        return _floats(self._hess(x, y), (2, 2), "HeightField.hessian(x, y)")

    def _phi(self, p):
        return np.array([self.sign * (self._h_at(float(p[0]), float(p[1])) - p[2])])

    def _jacobian(self, p):
        g = self._g_at(float(p[0]), float(p[1]))
        return (self.sign * np.array([g[0], g[1], -1.0]))[None, :]

    def _hessian(self, p):
        out = np.zeros((1, 3, 3))
        out[0, :2, :2] = self.sign * self._H_at(float(p[0]), float(p[1]))
        return out

    def grid(self):
        """The samples of the MuJoCo height field, world frame: (x (nx,) [m], y (ny,) [m],
        h (ny, nx) [m], ∇h (ny, nx, 2) [-]), row i at y[i] and column j at x[j].

        The grid steps by ``spacing`` and covers the region, from GRID_SHIFT (0.38 and
        0.28) of a step below its low corner to less than a step beyond its high one: points
        of round coordinates, such as a tip resting at the region's centre, are then not on
        a facet's edge, where MuJoCo makes a contact with each facet (twice the force) and
        the force chatters.

        Raises:
            ConfigurationError: a callable gives a non-finite value in the region.
        """
        ny, nx = self.shape
        x0, y0 = self.region[:, 0] - GRID_SHIFT * self.spacing
        x = x0 + self.spacing * np.arange(nx)
        y = y0 + self.spacing * np.arange(ny)
        h, g = self.values(*np.meshgrid(x, y))
        for name, v in (("height", h), ("gradient", g)):
            bad = ~np.isfinite(v.reshape(ny, nx, -1)).all(axis=-1)
            if bad.any():
                i, j = np.argwhere(bad)[0]
                raise ConfigurationError(
                    f"HeightField: {name}(x, y) is not finite at ({x[j]:.4g}, {y[i]:.4g}) m, "
                    f"where the MuJoCo engine samples it (the region {self.region.tolist()} "
                    f"m and up to a step beyond); give a surface defined there, or a smaller "
                    f"region")
        return x, y, h, g

    def values(self, X, Y):
        """(h (X.shape) [m], ∇h (X.shape + (2,)) [-]) at the points (X, Y) [m], world
        frame, arrays of one shape: one call of each callable on the arrays when it
        broadcasts, point by point otherwise (:meth:`_sampled`); not checked finite.

        Raises:
            ConfigurationError: a callable fails at a point (the point is named)."""
        return (self._sampled(self._height, self._h_at, X, Y, ()),
                self._sampled(self._gradient, self._g_at, X, Y, (2,)))

    @staticmethod
    def _sampled(f, at, X, Y, shape: tuple) -> np.ndarray:
        """f over the grid (X, Y): one call on the arrays if f broadcasts (its values equal
        point-by-point calls ``at(x, y)`` at a few samples), point by point otherwise."""
        n = X.size
        picks = sorted({0, n - 1, n // 2, X.shape[1] - 1, n - X.shape[1], n // 3, 2 * n // 3})
        try:
            with np.errstate(all="ignore"):
                out = f(X, Y)
            if shape and type(out) in (tuple, list) and len(out) == 2:  # e.g. (0.0, array)
                out = np.broadcast_arrays(*(_real_array(o, (), "") for o in out))
            out = _real_array(out, (), "")
            if shape:  # (2,) or (2, ny, nx) -> (ny, nx, 2)
                out = np.moveaxis(np.broadcast_to(
                    out.reshape(out.shape + (1, 1)) if out.shape == shape else out,
                    shape + X.shape), 0, -1)
            else:
                out = np.broadcast_to(out, X.shape)
            for k in picks:
                i, j = divmod(k, X.shape[1])
                if not np.allclose(out[i, j], at(float(X[i, j]), float(Y[i, j])),
                                   rtol=1e-9, atol=1e-12):
                    raise ValueError("not elementwise")
            return np.array(out, dtype=float)
        except Exception:  # does not broadcast: point by point
            pass
        out = np.empty(X.shape + shape)
        for i in range(X.shape[0]):
            for j in range(X.shape[1]):
                x, y = float(X[i, j]), float(Y[i, j])
                try:
                    out[i, j] = at(x, y)
                except Exception as exc:  # a user callable: say where it failed
                    raise ConfigurationError(
                        f"HeightField: at ({x:.4g}, {y:.4g}) m, where the MuJoCo engine "
                        f"samples the surface (its region and up to a step beyond), {exc}; "
                        f"give a surface defined (finite) there, or a smaller region") from exc
        return out

    def __repr__(self):
        return (f"HeightField(region={self.region.tolist()}, spacing={self.spacing}, "
                f"material={self.material!r})")


def _floats(v, shape: tuple, name: str) -> np.ndarray:
    """``v`` (a user callable's value) as a finite float array of ``shape``: numbers in
    a list or a tuple are taken without :func:`as_array`'s slow path, anything else
    (text, None, complex, another shape) gets its message."""
    if type(v) in (tuple, list):
        try:
            a = np.asarray(v)
        except (TypeError, ValueError):
            a = None
        if a is not None and a.dtype == np.float64:
            v = a
    return as_array(v, shape, name)


_HF_RETURNS = {"height": "the height z [m]", "gradient": "(∂h/∂x, ∂h/∂y) [-]",
               "hessian": "the 2×2 matrix of second derivatives [1/m]"}


class Intersection(Surface):
    """Several constraints at once: φ = (φ₁; φ₂; …), k = Σ kᵢ.

    Example: a tip constrained to a line where a plane cuts a cylinder.
    """

    def __init__(self, *surfaces: Surface):
        if len(surfaces) < 2:
            raise ConfigurationError("Intersection needs at least two surfaces")
        for i, s in enumerate(surfaces):
            if not isinstance(s, Surface):
                raise ConfigurationError(
                    f"Intersection argument {i} must be a kdgc surface (Plane, Sphere, "
                    f"Cylinder, ImplicitSurface, ...), got {type(s).__name__}")
        dims = {s.dim for s in surfaces if s.dim is not None}
        if len(dims) > 1:
            raise SurfaceMismatch(f"surfaces of different dimensions {sorted(dims)} cannot meet")
        self.surfaces = tuple(surfaces)
        self.flat = all(s.flat for s in surfaces)
        self.dim = dims.pop() if dims else None
        self.k = sum(s.k for s in surfaces)
        self._freeze()

    def _phi(self, p):
        return np.concatenate([s._phi(p) for s in self.surfaces])

    def _jacobian(self, p):
        return np.vstack([s._jacobian(p) for s in self.surfaces])

    def _hessian(self, p):
        return np.concatenate([s._hessian(p) for s in self.surfaces])

    def __repr__(self):
        return "Intersection(" + ", ".join(map(repr, self.surfaces)) + ")"


def primitives(surface) -> list | None:
    """The shipped surfaces (exact :class:`Plane`, :class:`Sphere`, :class:`Cylinder`)
    whose constraints make up ``surface``, in the order of its φ (an
    :class:`Intersection` flattened), or None when any part is another kind of surface
    (an :class:`ImplicitSurface`, a :class:`HeightField`, a subclass): what the compiled
    code can evaluate (the others are evaluated in Python)."""
    if type(surface) in (Plane, Sphere, Cylinder):
        return [surface]
    if type(surface) is Intersection:
        parts = [primitives(s) for s in surface.surfaces]
        return None if None in parts else [s for part in parts for s in part]
    return None

