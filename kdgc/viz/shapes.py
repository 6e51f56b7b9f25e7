"""Meshcat geometry for kdgc's scene elements: constraint surfaces, paths, arrows.

All lengths in m, in the world frame of the robot. meshcat (three.js)
cylinders run along their local y axis; the helpers here return the
homogeneous transform (4, 4) that places each primitive.
"""

from __future__ import annotations

import meshcat.geometry as mg
import numpy as np
import pinocchio as pin

from ..errors import ConfigurationError, SurfaceMismatch
from ..surfaces import Cylinder, Intersection, Plane, Sphere

EY = np.array([0.0, 1.0, 0.0])
EZ = np.array([0.0, 0.0, 1.0])
#: three.js y axis → world z axis
Y_TO_Z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

SURFACE_COLOR = 0xC9A46B
DESIRED_COLOR = 0x111111
TRAJECTORY_COLOR = 0x8E44AD
FORCE_COLOR = 0xD62728
TARGET_COLOR = 0x17BECF


def rotation_between(a, b) -> np.ndarray:
    """Rotation matrix (3, 3) turning unit vector a onto unit vector b."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return pin.Quaternion.FromTwoVectors(a / np.linalg.norm(a),
                                         b / np.linalg.norm(b)).toRotationMatrix()


def homogeneous(R=None, p=None, scale=None) -> np.ndarray:
    """4×4 transform with rotation R (3, 3), translation p (3,) [m], scale (3,)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if scale is not None:
        T[:3, :3] = T[:3, :3] @ np.diag(scale)
    if p is not None:
        T[:3, 3] = p
    return T


def lift(p, z: float = 0.0) -> np.ndarray:
    """Points (..., 2) or (..., 3) [m] as 3-D points, z [m] added for 2-D input."""
    p = np.asarray(p, dtype=float)
    if p.shape[-1] == 3:
        return p
    if p.shape[-1] != 2:
        raise SurfaceMismatch(f"points must have 2 or 3 coordinates, got shape {p.shape}")
    return np.concatenate([p, np.full(p.shape[:-1] + (1,), float(z))], axis=-1)


def surface_material(color: int = SURFACE_COLOR, opacity: float = 0.45):
    """Semi-transparent Phong material for a constraint surface."""
    return mg.MeshPhongMaterial(color=color, transparent=True, opacity=opacity)


def surface_parts(surface, d: int, center, extent: float = 1.0, thickness: float = 0.03,
                  height: float = 0.12, z: float = 0.0) -> list:
    """The primitives drawing a constraint surface, on the environment side.

    Args:
        surface: :class:`~kdgc.Plane`, :class:`~kdgc.Sphere`,
            :class:`~kdgc.Cylinder` or an :class:`~kdgc.Intersection` of them.
        d: the task's position dimension (2 for planar "xy", 3 otherwise).
        center: where the scene happens (d,) or (3,) [m]; planes and cylinder
            axes are drawn around its projection.
        extent: side of a plane / length of a wall or cylinder [m].
        thickness: slab thickness behind a plane [m].
        height: for d = 2, height along z of the wall slab or disc cylinder [m].
        z: for d = 2, the height of the arm's plane [m].

    Returns:
        list of (name, meshcat geometry, 4×4 transform).

    Raises:
        ConfigurationError: a surface kind that cannot be drawn (e.g.
            :class:`~kdgc.ImplicitSurface`).
        SurfaceMismatch: the surface's dimension is not d.
    """
    if d not in (2, 3):
        raise SurfaceMismatch(f"position dimension must be 2 or 3, got {d}")
    if isinstance(surface, Intersection):
        parts = []
        for i, s in enumerate(surface.surfaces):
            parts += [(f"{name}_{i}", g, T) for name, g, T in
                      surface_parts(s, d, center, extent, thickness, height, z)]
        return parts
    sdim = getattr(surface, "dim", None)
    if sdim is not None and sdim != d:
        raise SurfaceMismatch(
            f"{type(surface).__name__} is {sdim}-D but the robot's task has {d} position "
            "coordinates; draw the surface the controller used"
        )
    c3 = lift(np.asarray(center, dtype=float)[:d], z)
    if isinstance(surface, Plane):
        n = lift(surface.normal, 0.0)
        p0 = lift(surface.point, z)
        foot = c3 - n * float(n @ (c3 - p0))
        if d == 2:
            t = np.array([-n[1], n[0], 0.0])
            R = np.column_stack([n, t, EZ])
            box = mg.Box([thickness, extent, height])
        else:
            R = rotation_between(EZ, n)
            box = mg.Box([extent, extent, thickness])
        return [("plane", box, homogeneous(R, foot + 0.5 * thickness * n))]
    if isinstance(surface, Sphere):
        c = lift(surface.center, z)
        if d == 2:
            return [("disc", mg.Cylinder(height, surface.radius), homogeneous(Y_TO_Z, c))]
        return [("sphere", mg.Sphere(surface.radius), homogeneous(None, c))]
    if isinstance(surface, Cylinder):
        a = surface.axis
        foot = surface.point + a * float(a @ (c3 - surface.point))
        return [("cylinder", mg.Cylinder(extent, surface.radius),
                 homogeneous(rotation_between(EY, a), foot))]
    raise ConfigurationError(
        f"cannot draw a {type(surface).__name__}: kdgc.viz draws Plane, Sphere, Cylinder "
        "and their Intersection; pass surface=None to leave it out"
    )


def corners(geometry, T) -> np.ndarray:
    """Points (N, 3) [m] bounding a placed primitive (box corners, cylinder ends, ...)."""
    if isinstance(geometry, mg.Box):
        half = 0.5 * np.asarray(geometry.lengths, dtype=float)
    elif isinstance(geometry, mg.Sphere):
        half = np.full(3, float(geometry.radius))
    elif isinstance(geometry, mg.Cylinder):
        r = float(max(geometry.radiusTop, geometry.radiusBottom))
        half = np.array([r, 0.5 * float(geometry.height), r])
    else:
        return T[:3, 3][None].copy()
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return (T[:3, :3] @ (signs * half).T).T + T[:3, 3]


def grid(lo, hi, z: float, spacing: float = 0.1, color: int = 0x9A9A9A):
    """Line segments of a square grid covering [lo, hi] (2,) [m] at height z [m]."""
    x0, y0 = np.floor(np.asarray(lo[:2]) / spacing) * spacing
    x1, y1 = np.ceil(np.asarray(hi[:2]) / spacing) * spacing
    segs = []
    for x in np.arange(x0, x1 + 0.5 * spacing, spacing):
        segs += [[x, y0, z], [x, y1, z]]
    for y in np.arange(y0, y1 + 0.5 * spacing, spacing):
        segs += [[x0, y, z], [x1, y, z]]
    pts = np.asarray(segs, dtype=np.float32).T
    return mg.LineSegments(mg.PointsGeometry(pts), mg.LineBasicMaterial(color=color))


def polyline(points, color: int):
    """A meshcat line through points (N, 3) [m]."""
    pts = np.asarray(points, dtype=np.float32)
    return mg.Line(mg.PointsGeometry(pts.T), mg.LineBasicMaterial(color=color, linewidth=2))


class Arrow:
    """An arrow of variable length starting at a given point.

    Three nodes: ``base`` (placed at the tail, its y axis along the arrow),
    ``base/shaft`` (a unit cylinder stretched along y) and ``base/head`` (a cone).

    Args:
        width: shaft radius [m]; the head is 2.5× wider and 6× as long as this.
        color: RGB as an int.
    """

    def __init__(self, width: float = 0.006, color: int = FORCE_COLOR):
        if not width > 0:
            raise ConfigurationError(f"arrow width must be > 0 [m], got {width}")
        self.width = float(width)
        self.head = 6.0 * self.width
        self.color = color
        self._dir = np.array([1.0, 0.0, 0.0])

    def objects(self):
        """(name, geometry, material) of the shaft and the head."""
        mat = mg.MeshPhongMaterial(color=self.color)
        return [("shaft", mg.Cylinder(1.0, self.width), mat),
                ("head", mg.Cylinder(self.head, radiusTop=0.0, radiusBottom=2.5 * self.width),
                 mat)]

    def pose(self, tip, vector) -> dict:
        """Node transforms for an arrow from ``tip`` (3,) along ``vector`` (3,) [m].

        The vector's length is the arrow's length; a zero vector keeps the last
        direction with (almost) zero length.

        Returns:
            name → (position (3,), quaternion [x, y, z, w], scale (3,)).
        """
        v = np.asarray(vector, dtype=float)
        L = float(np.linalg.norm(v))
        if L > 1e-12:
            self._dir = v / L
        L = max(L, 1e-6)
        u = self._dir
        h = min(self.head, L)
        shaft = max(L - h, 1e-6)
        q = pin.Quaternion(rotation_between(EY, u)).coeffs()  # x, y, z, w
        ident = np.array([0.0, 0.0, 0.0, 1.0])
        return {
            "": (np.asarray(tip, dtype=float), q, np.ones(3)),
            "shaft": (np.array([0.0, 0.5 * shaft, 0.0]), ident, np.array([1.0, shaft, 1.0])),
            "head": (np.array([0.0, L - 0.5 * h, 0.0]), ident, np.full(3, h / self.head)),
        }


def transform_of(position, quaternion, scale) -> np.ndarray:
    """4×4 transform from position (3,), quaternion [x, y, z, w] and scale (3,)."""
    x, y, z, w = quaternion
    R = pin.Quaternion(w, x, y, z).toRotationMatrix()
    return homogeneous(R, position, scale)
