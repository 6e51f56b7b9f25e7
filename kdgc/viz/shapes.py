"""Meshcat geometry for kdgc's scene elements: constraint surfaces, paths, arrows.

All lengths in m, in the world frame of the robot. meshcat (three.js)
cylinders run along their local y axis; the helpers here return the
homogeneous transform (4, 4) that places each primitive.
"""

from __future__ import annotations

import meshcat.geometry as mg
import numpy as np
import pinocchio as pin

from kdgc.errors import ConfigurationError, SurfaceMismatch
from kdgc.surfaces import Cylinder, HeightField, Intersection, Plane, Sphere

EY = np.array([0.0, 1.0, 0.0])
EZ = np.array([0.0, 0.0, 1.0])
#: three.js y axis → world z axis
Y_TO_Z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

SURFACE_COLOR = 0xC9A46B
DESIRED_COLOR = 0x111111
TRAJECTORY_COLOR = 0x8E44AD
FORCE_COLOR = 0xD62728
TARGET_COLOR = 0x17BECF
TIP_COLOR = 0x4A235A

#: margin [m] around the tip path of a drawn plane patch / sphere cap (3-D), wall (planar)
PATCH_MARGIN_3D = 0.06
PATCH_MARGIN_2D = 0.1
#: smallest side [m] of a plane patch fitted to a path
PATCH_MIN_SIDE = 0.2
#: the most vertices along each side of a drawn HeightField patch
HEIGHT_FIELD_VERTICES = 121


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


#: three.js render orders: translucent surfaces, then paths, then markers (drawn last)
ORDER_SURFACE, ORDER_PATH, ORDER_MARKER = 0, 5, 10


def surface_material(color: int = SURFACE_COLOR, opacity: float = 0.45):
    """Semi-transparent Phong material for a constraint surface.

    It does not write depth, so paths drawn after it (:data:`ORDER_PATH`) are
    not hidden by it; the robot still hides them.
    """
    return mg.MeshPhongMaterial(color=color, transparent=True, opacity=opacity,
                                depthWrite=False)


def surface_parts(surface, d: int, center, extent: float = 1.0, thickness: float = 0.03,
                  height: float = 0.12, z: float = 0.0, path=None,
                  margin: float | None = None) -> list:
    """The primitives drawing a constraint surface, on the environment side.

    Without ``path``: a plane is a square slab of side ``extent``, a sphere a
    whole ball. With ``path`` (the tip's trajectory) only the part of the
    surface around the path is drawn, so that the surface does not hide the
    robot: a plane is a square slab covering the path's projection plus
    ``margin`` on each side (at least :data:`PATCH_MIN_SIDE`), a planar wall
    as long as the path along it plus 2 ``margin``, a 3-D sphere a round cap
    of the ball (a translucent shell, with a few meridians and parallels)
    around the path's middle direction from the centre, reaching ``margin``
    beyond the path. Discs and cylinders are drawn as without a path.

    Args:
        surface: :class:`~kdgc.Plane`, :class:`~kdgc.Sphere`,
            :class:`~kdgc.Cylinder`, :class:`~kdgc.HeightField` (a mesh over its region,
            or over the path's plan view plus ``margin`` within it) or an
            :class:`~kdgc.Intersection` of them.
        d: the task's position dimension (2 for planar "xy", 3 otherwise).
        center: where the scene happens (d,) or (3,) [m]; planes and cylinder
            axes are drawn around its projection.
        extent: side of a plane / length of a wall or cylinder [m] (used for
            planes only without ``path``).
        thickness: slab thickness behind a plane [m].
        height: for d = 2, height along z of the wall slab or disc cylinder [m].
        z: for d = 2, the height of the arm's plane [m].
        path: tip positions (N, d) or (N, 3) [m], or None.
        margin: around the path [m]; default :data:`PATCH_MARGIN_3D` (3-D) or
            :data:`PATCH_MARGIN_2D` (planar).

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
                      surface_parts(s, d, center, extent, thickness, height, z, path, margin)]
        return parts
    sdim = getattr(surface, "dim", None)
    if sdim is not None and sdim != d:
        raise SurfaceMismatch(
            f"{type(surface).__name__} is {sdim}-D but the robot's task has {d} position "
            "coordinates; draw the surface the controller used"
        )
    c3 = lift(np.asarray(center, dtype=float)[:d], z)
    if path is not None:
        path = lift(np.asarray(path, dtype=float)[:, :d], z)
        if path.ndim != 2 or path.shape[0] < 1 or not np.all(np.isfinite(path)):
            raise ConfigurationError("path must be finite points (N, 2) or (N, 3) [m]")
        if margin is None:
            margin = PATCH_MARGIN_2D if d == 2 else PATCH_MARGIN_3D
        margin = float(margin)
        if not margin >= 0:
            raise ConfigurationError(f"margin must be >= 0 [m], got {margin}")
    if isinstance(surface, Plane):
        n = lift(surface.normal, 0.0)
        p0 = lift(surface.point, z)
        if d == 2:
            t = np.array([-n[1], n[0], 0.0])
            R = np.column_stack([n, t, EZ])
            if path is not None:  # as long as the path along the wall, plus margins
                s = (path - p0) @ t
                c3 = p0 + t * 0.5 * float(s.min() + s.max()) + EZ * float(c3[2] - p0[2])
                extent = max(float(s.max() - s.min()) + 2 * margin, PATCH_MIN_SIDE)
            foot = c3 - n * float(n @ (c3 - p0))
            box = mg.Box([thickness, extent, height])
        else:
            R = rotation_between(EZ, n)
            if path is not None:  # a square patch around the path's projection
                uv = (path - p0) @ R[:, :2]
                lo, hi = uv.min(axis=0), uv.max(axis=0)
                c3 = p0 + R[:, :2] @ (0.5 * (lo + hi))
                extent = max(float(np.max(hi - lo)) + 2 * margin, PATCH_MIN_SIDE)
            foot = c3 - n * float(n @ (c3 - p0))
            box = mg.Box([extent, extent, thickness])
        return [("plane", box, homogeneous(R, foot + 0.5 * thickness * n))]
    if isinstance(surface, Sphere):
        c = lift(surface.center, z)
        if d == 2:
            return [("disc", mg.Cylinder(height, surface.radius), homogeneous(Y_TO_Z, c))]
        if path is not None:
            cap = sphere_cap(c, surface.radius, path, margin)
            return [("sphere", cap, np.eye(4)), ("sphere_lines", cap_lines(cap), np.eye(4))]
        return [("sphere", mg.Sphere(surface.radius), homogeneous(None, c))]
    if isinstance(surface, Cylinder):
        a = surface.axis
        foot = surface.point + a * float(a @ (c3 - surface.point))
        return [("cylinder", mg.Cylinder(extent, surface.radius),
                 homogeneous(rotation_between(EY, a), foot))]
    if isinstance(surface, HeightField):
        patch = height_field_patch(surface, path, 0.0 if margin is None else margin)
        return [("height_field", patch, np.eye(4)),
                ("height_field_lines", patch_lines(patch), np.eye(4))]
    raise ConfigurationError(
        f"cannot draw a {type(surface).__name__}: kdgc.viz draws Plane, Sphere, Cylinder, "
        "HeightField and their Intersection; pass surface=None to leave it out"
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
    elif isinstance(geometry, (MeshGeometry, mg.LineSegments)):
        v = (geometry.vertices if isinstance(geometry, MeshGeometry)
             else np.asarray(geometry.geometry.position).T).astype(float)
        v = v @ T[:3, :3].T + T[:3, 3]
        return np.array([v.min(axis=0), v.max(axis=0)])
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
    """A meshcat line through points (N, 3) [m] (one pixel wide: WebGL ignores line widths)."""
    pts = np.asarray(points, dtype=np.float32)
    return mg.Line(mg.PointsGeometry(pts.T), mg.LineBasicMaterial(color=color, linewidth=2))


class MeshGeometry(mg.Geometry):
    """A triangle mesh with vertex normals, for lit materials.

    (meshcat's ``TriangularMeshGeometry`` sends no normals, and three.js draws
    such a mesh black with a Phong material.)

    Args:
        vertices: (N, 3) [m].
        faces: (M, 3) vertex indices, counter-clockwise seen from outside.
        normals: (N, 3) unit vertex normals.
    """

    def __init__(self, vertices, faces, normals):
        super().__init__()
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float32)
        self.faces = np.ascontiguousarray(faces, dtype=np.uint32)
        self.normals = np.ascontiguousarray(normals, dtype=np.float32)
        if (self.vertices.ndim != 2 or self.vertices.shape[1] != 3
                or self.normals.shape != self.vertices.shape
                or self.faces.ndim != 2 or self.faces.shape[1] != 3):
            raise ConfigurationError("MeshGeometry needs vertices (N, 3), faces (M, 3) and "
                                     "normals (N, 3)")

    def lower(self, object_data):
        return {
            "uuid": self.uuid,
            "type": "BufferGeometry",
            "data": {
                "attributes": {"position": mg.pack_numpy_array(self.vertices.T),
                               "normal": mg.pack_numpy_array(self.normals.T)},
                "index": mg.pack_numpy_array(self.faces.T),
            },
        }


class Ordered(mg.Mesh):
    """A mesh with a three.js ``renderOrder``: among transparent objects, higher
    orders are drawn later (over the others where their material has
    ``depthTest=False``, see :func:`on_top_material`)."""

    def __init__(self, geometry, material, render_order: int = ORDER_MARKER):
        super().__init__(geometry, material)
        self.render_order = int(render_order)

    def lower(self):
        data = super().lower()
        data["object"]["renderOrder"] = self.render_order
        return data


def on_top_material(color: int, opacity: float = 1.0):
    """A Phong material drawn over the robot and the surfaces (no depth test)."""
    return mg.MeshPhongMaterial(color=color, transparent=True, opacity=float(opacity),
                                depthTest=False, depthWrite=False)


def path_material(color: int, opacity: float = 1.0):
    """A Phong material for a path tube, drawn in three.js' transparent pass (after the
    translucent surfaces, see :data:`ORDER_PATH`) even when opaque."""
    return mg.MeshPhongMaterial(color=color, transparent=True, opacity=float(opacity),
                                depthWrite=opacity >= 1)


def simplify_polyline(points, tol: float) -> np.ndarray:
    """The polyline's vertices (K, 3) [m] that keep it within ``tol`` [m]
    (Ramer-Douglas-Peucker); consecutive repeated points are dropped."""
    pts = np.asarray(points, dtype=float)
    if len(pts) > 1:
        step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        pts = pts[np.concatenate([[True], step > 1e-12])]
    if len(pts) <= 2:
        return pts
    keep = np.zeros(len(pts), dtype=bool)
    keep[[0, -1]] = True
    stack = [(0, len(pts) - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, b = pts[i], pts[j]
        ab = b - a
        L2 = float(ab @ ab)
        seg = pts[i + 1:j] - a
        if L2 > 0:
            s = np.clip(seg @ ab / L2, 0.0, 1.0)
            dist = np.linalg.norm(seg - s[:, None] * ab, axis=1)
        else:
            dist = np.linalg.norm(seg, axis=1)
        k = int(np.argmax(dist))
        if dist[k] > tol:
            m = i + 1 + k
            keep[m] = True
            stack += [(i, m), (m, j)]
    return pts[keep]


def _perpendicular(t: np.ndarray) -> np.ndarray:
    a = EZ if abs(t[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    n = np.cross(t, a)
    return n / np.linalg.norm(n)


def tube(points, radius: float, sides: int = 10, tol: float | None = None):
    """A closed tube of ``radius`` [m] along the polyline points (N, 3) [m].

    The polyline is first simplified to within ``tol`` [m] (default radius / 4).

    Returns:
        a :class:`MeshGeometry`, or None when the points do not move (draw a ball).
    """
    radius = float(radius)
    if not radius > 0:
        raise ConfigurationError(f"tube radius must be > 0 [m], got {radius}")
    pts = simplify_polyline(points, 0.25 * radius if tol is None else tol)
    if len(pts) < 2:
        return None
    seg = np.diff(pts, axis=0)
    seg /= np.linalg.norm(seg, axis=1, keepdims=True)
    tang = np.vstack([seg[:1], seg[:-1] + seg[1:], seg[-1:]])
    bad = np.linalg.norm(tang, axis=1) < 1e-9  # a path that turns back on itself
    tang[bad] = np.vstack([seg, seg[-1:]])[bad]
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    # rotation-minimising frames (parallel transport of the first normal)
    n = _perpendicular(tang[0])
    ang = 2 * np.pi * np.arange(sides) / sides
    cos, sin = np.cos(ang), np.sin(ang)
    verts, norms = [], []
    for k, t in enumerate(tang):
        if k:
            n = n - (n @ t) * t
            nn = np.linalg.norm(n)
            n = n / nn if nn > 1e-9 else _perpendicular(t)
        b = np.cross(t, n)
        ring = np.outer(cos, n) + np.outer(sin, b)
        offset = ring
        if 0 < k < len(pts) - 1:  # a mitred joint: no pinch at a bend
            bend = seg[k] - seg[k - 1]
            nb = np.linalg.norm(bend)
            if nb > 1e-9:
                bend /= nb
                half_cos = max(0.5 * float(np.linalg.norm(seg[k] + seg[k - 1])), 0.25)
                offset = ring + np.outer(ring @ bend, bend) * (1.0 / half_cos - 1.0)
        verts.append(pts[k] + radius * offset)
        norms.append(ring)
    K = len(pts)
    faces = []
    i = np.arange(sides)
    j = (i + 1) % sides
    for k in range(K - 1):
        a, c = k * sides, (k + 1) * sides
        faces += [np.column_stack([a + i, a + j, c + j]), np.column_stack([a + i, c + j, c + i])]
    # end caps: a centre vertex and a copy of the end ring each, facing along ∓ the tangent
    c0, c1 = K * sides, K * sides + sides + 1
    verts = np.vstack(verts + [pts[:1], verts[0], pts[-1:], verts[-1]])
    norms = np.vstack(norms + [np.tile(-tang[0], (sides + 1, 1)),
                               np.tile(tang[-1], (sides + 1, 1))])
    faces += [np.column_stack([np.full(sides, c0), c0 + 1 + j, c0 + 1 + i]),
              np.column_stack([np.full(sides, c1), c1 + 1 + i, c1 + 1 + j])]
    return MeshGeometry(verts, np.vstack(faces), norms)


def sphere_cap(center, radius: float, path, margin: float, rings: int = 18,
               segments: int = 64) -> MeshGeometry:
    """A round cap of a sphere (world frame) around the middle of the directions of
    the points ``path`` (N, 3) [m] seen from the centre, reaching ``margin`` [m] (along the
    sphere) beyond the farthest point, as a mesh with outward normals."""
    c = np.asarray(center, dtype=float)
    R = float(radius)
    u = np.asarray(path, dtype=float) - c
    ln = np.linalg.norm(u, axis=1)
    u = u[ln > 1e-12] / ln[ln > 1e-12, None]
    # the middle of the directions' bounding box (not their mean: a run dwells at its end)
    axis = 0.5 * (u.min(axis=0) + u.max(axis=0)) if len(u) else EZ
    if np.linalg.norm(axis) < 1e-9:  # the path surrounds the centre: the whole sphere
        axis, half = EZ, np.pi
    else:
        axis = axis / np.linalg.norm(axis)
        half = float(np.max(np.arccos(np.clip(u @ axis, -1.0, 1.0)))) if len(u) else 0.0
        half = min(np.pi, half + margin / R)
    e1 = _perpendicular(axis)
    e2 = np.cross(axis, e1)
    theta = np.linspace(0.0, half, rings + 1)[1:]
    phi = 2 * np.pi * np.arange(segments) / segments
    dirs = [axis[None]]
    for th in theta:
        dirs.append(np.cos(th) * axis + np.sin(th) * (np.outer(np.cos(phi), e1)
                                                      + np.outer(np.sin(phi), e2)))
    dirs = np.vstack(dirs)
    i = np.arange(segments)
    j = (i + 1) % segments
    faces = [np.column_stack([np.zeros(segments, dtype=int), 1 + i, 1 + j])]
    for r in range(rings - 1):
        a, b = 1 + r * segments, 1 + (r + 1) * segments
        faces += [np.column_stack([a + i, b + i, b + j]), np.column_stack([a + i, b + j, a + j])]
    geom = MeshGeometry(c + R * dirs, np.vstack(faces), dirs)
    geom.grid = (rings, segments)
    return geom


def height_field_patch(surface: HeightField, path=None, margin: float = 0.0,
                       vertices: int = HEIGHT_FIELD_VERTICES) -> MeshGeometry:
    """A :class:`~kdgc.HeightField` as a mesh (world frame): over its region, or over the
    plan view (x, y) of ``path`` (N, 3) [m] plus ``margin`` [m] clipped to the region; at
    most ``vertices`` along each side, normals out of the material.

    Raises:
        ConfigurationError: the path's plan view lies outside the region.
    """
    (x0, x1), (y0, y1) = surface.region
    if path is not None:
        # the plan view plus the margin, at least two of the surface's steps wide
        half = np.maximum(margin, surface.spacing)
        lo = np.asarray(path, dtype=float)[:, :2].min(axis=0) - half
        hi = np.asarray(path, dtype=float)[:, :2].max(axis=0) + half
        x0, y0 = max(x0, lo[0]), max(y0, lo[1])
        x1, y1 = min(x1, hi[0]), min(y1, hi[1])
        if not (x0 < x1 and y0 < y1):
            raise ConfigurationError(
                f"the path's plan view does not meet the HeightField's region "
                f"{surface.region.tolist()} m: draw the surface without the path, or give "
                f"the HeightField the region the tip goes through")
    step = max(x1 - x0, y1 - y0) / (vertices - 1)
    xs = np.linspace(x0, x1, max(2, int(np.ceil((x1 - x0) / step - 1e-9)) + 1))
    ys = np.linspace(y0, y1, max(2, int(np.ceil((y1 - y0) / step - 1e-9)) + 1))
    X, Y = np.meshgrid(xs, ys)
    h, g = surface.values(X, Y)
    points = np.column_stack([X.ravel(), Y.ravel(), h.ravel()])
    up = np.column_stack([-g[..., 0].ravel(), -g[..., 1].ravel(), np.ones(X.size)])
    normals = surface.sign * up / np.linalg.norm(up, axis=1, keepdims=True)
    nx = len(xs)
    r, c = np.meshgrid(np.arange(len(ys) - 1), np.arange(nx - 1), indexing="ij")
    a = (r * nx + c).ravel()
    faces = np.vstack([np.column_stack([a, a + 1, a + nx + 1]),
                       np.column_stack([a, a + nx + 1, a + nx])])
    if surface.sign < 0:  # seen from below: the other winding
        faces = faces[:, ::-1]
    geom = MeshGeometry(points, faces, normals)
    geom.grid = (len(ys), nx)
    return geom


def patch_lines(patch: MeshGeometry, color: int = 0x8C6D3F, lines: int = 6):
    """Line segments along a few rows and columns of a :func:`height_field_patch` (they
    show its relief through the translucent surface)."""
    ny, nx = patch.grid
    v = patch.vertices
    segs = []
    for i in np.unique(np.linspace(0, ny - 1, lines).round().astype(int)):
        row = i * nx + np.arange(nx)
        segs.append(np.column_stack([row[:-1], row[1:]]))
    for j in np.unique(np.linspace(0, nx - 1, lines).round().astype(int)):
        col = np.arange(ny) * nx + j
        segs.append(np.column_stack([col[:-1], col[1:]]))
    pts = v[np.vstack(segs).ravel()].astype(np.float32)
    return mg.LineSegments(mg.PointsGeometry(pts.T), mg.LineBasicMaterial(color=color))


def cap_lines(cap: MeshGeometry, color: int = 0x8C6D3F, parallels: int = 3,
              meridians: int = 8):
    """Line segments along a few parallels and meridians of a :func:`sphere_cap`
    (they show its curvature through the translucent surface)."""
    rings, segments = cap.grid
    v = cap.vertices
    segs = []
    for r in np.unique(np.linspace(0, rings - 1, parallels + 1).round().astype(int)[1:]):
        ring = 1 + r * segments + np.arange(segments)
        segs += [np.column_stack([ring, np.roll(ring, -1)])]
    for m in range(0, segments, max(1, segments // meridians)):
        line = np.concatenate([[0], 1 + np.arange(rings) * segments + m])
        segs += [np.column_stack([line[:-1], line[1:]])]
    pts = v[np.vstack(segs).ravel()].astype(np.float32)
    return mg.LineSegments(mg.PointsGeometry(pts.T), mg.LineBasicMaterial(color=color))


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
