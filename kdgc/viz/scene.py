"""A meshcat scene of one robot: :class:`Scene`.

The scene is always recorded in memory (:class:`~kdgc.viz._window.RecordingWindow`),
so :meth:`Scene.html` writes a self-contained page without any server. With
``live=True`` meshcat's zmq/web server is started as a subprocess and every
command is mirrored to it; :meth:`Scene.close` (or leaving a ``with`` block)
stops that process.

Lengths are in m, times in s, forces in N, in the robot's world frame.
"""

from __future__ import annotations

import html as _html
import math
import warnings
from pathlib import Path

import meshcat
import numpy as np
import pinocchio as pin
from pinocchio.visualize import MeshcatVisualizer
from pinocchio.visualize.meshcat_visualizer import DaeMeshGeometry

from kdgc._checks import as_array, as_scalar
from kdgc.errors import ConfigurationError
from kdgc.robot import require_robot
from kdgc.viz import meshes, playback, shapes
from kdgc.viz._window import RecordingWindow, start_server, stop_server

#: vertical field of view set on meshcat's camera [deg] (meshcat's default, 75°, distorts)
CAMERA_FOV_DEG = 40.0
#: default viewing directions (from the target towards the camera), world axes
VIEW_PLANAR = np.array([0.0, -0.55, 1.0])
VIEW_3D = np.array([1.3, 0.95, 0.65])


#: default radius of a drawn path, as a fraction of the scene's size (the robot's
#: largest extent; in a replay, or the tip path's if larger)
PATH_RADIUS_FRACTION = 0.006
#: bounds of that default radius [m]
PATH_RADIUS_RANGE = (0.002, 0.012)


def path_radius_for(size: float) -> float:
    """Default path radius [m] for a scene ``size`` [m] across."""
    return float(np.clip(PATH_RADIUS_FRACTION * float(size), *PATH_RADIUS_RANGE))


def _hex(color: int) -> str:
    return f"#{int(color):06x}"


def _mesh_bounds(geometry_object):
    """(lo, hi) (3,) [m] of a geometry's mesh as Pinocchio loaded it, before the URDF's
    mesh scale; None where unknown."""
    try:
        geometry_object.geometry.computeLocalAABB()
        box = geometry_object.geometry.aabb_local
        lo, hi = np.asarray(box.min_, dtype=float), np.asarray(box.max_, dtype=float)
    except (AttributeError, RuntimeError):
        return None
    scale = np.asarray(geometry_object.meshScale, dtype=float)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))) or np.any(scale == 0):
        return None
    a, b = lo / scale, hi / scale
    return np.minimum(a, b), np.maximum(a, b)


class _Visualizer(MeshcatVisualizer):
    """Pinocchio's meshcat visualizer, with COLLADA meshes sent as binary arrays, one
    mesh per material with the file's material (:func:`kdgc.viz.meshes.mesh_parts`,
    about a fifth of the text); a file it does not convert, or one whose material
    the URDF overrides, in the compact form of :func:`kdgc.viz.meshes.compact_dae`
    (drawn whole by meshcat's viewer, about half the size), else as it is."""

    def loadMeshFromFile(self, geometry_object):
        obj = super().loadMeshFromFile(geometry_object)
        if isinstance(obj, DaeMeshGeometry) and not any(obj.img_resources.values()):
            bounds = _mesh_bounds(geometry_object)
            if not geometry_object.overrideMaterial:
                parts = meshes.mesh_parts(geometry_object.meshPath, bounds)
                if parts:
                    return meshes.MeshParts(parts)
            data = meshes.compact_dae(geometry_object.meshPath, bounds)
            if data is not None:
                obj.dae_raw = data
        return obj


class Scene:
    """A robot in meshcat, with kdgc's drawings (surface, paths, force arrow).

    Args:
        robot: a :class:`kdgc.Robot` with geometry (``load_visuals=True``).
        q: configuration to show (nq,) [rad]; default ``robot.q0``.
        live: also start a live meshcat viewer (a local web server); see :attr:`url`.
        geometry: "visual" or "collision" meshes.
        grid: draw a 0.1 m grid under the scene (on the floor z = 0, or just
            below the arm's plane for planar tasks).
        robot_visible: draw the robot (False gives the same scene without it,
            e.g. as a reference picture).

    Raises:
        ConfigurationError: the robot has no geometry of that kind.
    """

    ROBOT_NODE = "robot"
    KDGC_NODE = "kdgc"

    def __init__(self, robot, q=None, live: bool = False, geometry: str = "visual",
                 grid: bool = True, robot_visible: bool = True):
        robot = require_robot(robot)
        if geometry not in ("visual", "collision"):
            raise ConfigurationError(f"geometry must be 'visual' or 'collision', got {geometry!r}")
        gm = robot.visual_model if geometry == "visual" else robot.collision_model
        if gm is None:
            raise ConfigurationError(
                f"robot '{robot.name}' has no {geometry} geometry; load it with "
                "load_visuals=True and package_dirs= that resolve its package:// mesh paths"
            )
        self.robot = robot
        self.d = robot.position_dim
        self._live = start_server() if live else None
        self.window = RecordingWindow(self._live)
        self.vis = meshcat.Visualizer(window=self.window)
        self.viz = _Visualizer(robot.model, None, gm)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # meshcat's get_image notice
            self.viz.initViewer(viewer=self.vis)
        self.viz.loadViewerModel(rootNodeName=self.ROBOT_NODE)
        self.robot_visible = bool(robot_visible)
        if not self.robot_visible:
            self.vis[self.ROBOT_NODE].set_property("visible", False)
        self._legend: dict[str, int] = {}
        self._points: list[np.ndarray] = []
        self._arrow: shapes.Arrow | None = None
        self._camera = None
        self._framing = None
        #: caption of the HTML page
        self.title: str | None = None
        # meshcat's own 20 m grid and axes are replaced by a grid fitted to the scene
        self.vis["/Axes"].set_property("visible", False)
        self.vis["/Grid"].set_property("visible", False)
        self.grid = bool(grid)
        self.vis["/Background"].set_property("top_color", [0.98, 0.98, 0.98])
        self.vis["/Background"].set_property("bottom_color", [0.78, 0.80, 0.84])
        self.q = None
        self.display(robot.q0 if q is None else q)
        self._robot_points = self._body_points(self.q)
        size = float(np.max(self._robot_points.max(axis=0) - self._robot_points.min(axis=0)))
        #: default radius [m] of drawn paths (the tip trajectory; the desired path is half)
        self.path_radius = path_radius_for(size)
        self.frame()

    # ------------------------------------------------------------ robot
    def _check_q(self, q) -> np.ndarray:
        return as_array(q, (self.robot.nq,), "q")

    def display(self, q) -> None:
        """Show the robot at configuration q (nq,) [rad]."""
        q = self._check_q(q)
        self.viz.display(q)
        self.q = q

    def _body_points(self, q) -> np.ndarray:
        """Points (N, 3) [m] bounding the robot at q: joint origins, the tip and the
        corners of each visual's bounding box."""
        model, data = self.viz.model, self.viz.data
        gm, gd = self.viz.visual_model, self.viz.visual_data
        pin.forwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, gm, gd)
        pts = [data.oMi[i].translation.copy() for i in range(model.njoints)]
        pts.append(self.robot.tip_placement(q).translation.copy())
        signs = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)])
        for gid, g in enumerate(gm.geometryObjects):
            try:
                g.geometry.computeLocalAABB()
                box = g.geometry.aabb_local
                lo, hi = np.asarray(box.min_), np.asarray(box.max_)
            except (AttributeError, RuntimeError):  # geometry without a bounding box
                continue
            if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
                continue
            corners = lo + signs * (hi - lo)
            M = gd.oMg[gid]
            pts.extend(corners @ M.rotation.T + M.translation)
        return np.array(pts)

    def tip(self, q=None) -> np.ndarray:
        """Tip position (3,) [m] at q (default: the configuration shown)."""
        return self.robot.tip_placement(self.q if q is None else self._check_q(q)).translation

    @property
    def plane_z(self) -> float:
        """For planar tasks, the height [m] of the tip's plane (z of the tip at q)."""
        return float(self.tip()[2])

    # ------------------------------------------------------------ drawings
    def _node(self, name: str):
        return self.vis[f"{self.KDGC_NODE}/{name}"]

    def draw_surface(self, surface, center=None, extent: float | None = None,
                     opacity: float = 0.45, color: int = shapes.SURFACE_COLOR,
                     label: str = "constraint surface (environment side)", path=None,
                     margin: float | None = None) -> None:
        """Draw a constraint surface, as a solid on its environment side (φ > 0).

        Plane: a thin slab (3-D) or a vertical wall slab (planar "xy" task);
        Sphere: a ball, or for the planar task a disc extruded along z;
        Cylinder: a finite piece of it; HeightField: a mesh over its region;
        Intersection: each part. With ``path`` only the part around the path is
        drawn (a square patch of a plane, a wall as long as the path, a cap of a
        ball, the height field over the path's plan view; see
        :func:`kdgc.viz.shapes.surface_parts`), so the robot stays visible.

        Args:
            surface: the surface (its dimension must match the task).
            center: where to centre planes and cylinder pieces (d,) [m]; default the tip.
            extent: size of planes / length of walls and cylinders [m] (default
                1.0 m for the planar task, 0.5 m in 3-D); with ``path``, the
                length of cylinders only.
            opacity: 0 (invisible) … 1 (opaque).
            color: RGB as an int.
            label: legend entry in the HTML page.
            path: tip positions (N, d) or (N, 3) [m] the drawing is fitted to, or None.
            margin: room around the path [m] (default 0.06 m in 3-D, 0.1 m planar).
        """
        if center is None:
            center = self.tip()
        center = as_array(center, (None,), "center")
        if center.shape[0] not in (self.d, 3):
            raise ConfigurationError(f"center must have {self.d} or 3 coordinates [m], "
                                     f"got shape {center.shape}")
        if extent is None:
            extent = 1.0 if self.d == 2 else 0.5
        extent = as_scalar(extent, "extent")
        if extent <= 0:
            raise ConfigurationError(f"extent must be > 0 [m], got {extent}")
        if path is not None:
            path = as_array(path, (None, None), "path")
            if path.shape[1] not in (self.d, 3):
                raise ConfigurationError(f"path must have {self.d} or 3 coordinates [m], "
                                         f"got shape {path.shape}")
        if margin is not None:
            margin = as_scalar(margin, "margin")
        parts = shapes.surface_parts(surface, self.d, center[: self.d], extent=extent,
                                     z=self.plane_z, path=path, margin=margin)
        self._node("surface").delete()
        mat = shapes.surface_material(color, opacity)
        for name, geom, T in parts:
            node = self._node(f"surface/{name}")
            if isinstance(geom, meshcat.geometry.Object):  # with its own material (lines)
                node.set_object(geom)
            else:
                node.set_object(geom, mat)
            node.set_transform(T)
            self._points.append(shapes.corners(geom, T))
        self._legend[label] = color

    def draw_path(self, points, name: str = "path", color: int = shapes.DESIRED_COLOR,
                  label: str | None = None, radius: float | None = None,
                  opacity: float = 1.0) -> None:
        """Draw a path through points (N, d) or (N, 3) [m] as a tube.

        WebGL draws lines one pixel wide whatever their width, so the path is
        a tube of ``radius`` (node ``kdgc/<name>/tube``; a ball where the
        points do not move) around the exact polyline (node ``kdgc/<name>``).
        For the planar task, 2-D points are drawn in the tip's plane.

        Args:
            points: the path's points.
            name: node name.
            color: RGB as an int.
            label: legend entry (default the name).
            radius: of the tube [m]; default :attr:`path_radius`.
            opacity: of the tube, 0 … 1 (a translucent tube shows a path inside it).
        """
        pts = as_array(points, (None, None), name)
        if pts.shape[0] < 2 or pts.shape[1] not in (2, 3):
            raise ConfigurationError(f"'{name}' needs at least 2 points of 2 or 3 coordinates, "
                                     f"got shape {pts.shape}")
        radius = self.path_radius if radius is None else as_scalar(radius, "radius")
        opacity = as_scalar(opacity, "opacity")
        if radius <= 0 or not 0 < opacity <= 1:
            raise ConfigurationError(f"radius must be > 0 [m] and 0 < opacity <= 1, got "
                                     f"radius={radius}, opacity={opacity}")
        pts = shapes.lift(pts, self.plane_z)
        self._node(name).set_object(shapes.polyline(pts, color))
        tube = shapes.tube(pts, radius)
        mat = shapes.path_material(color, opacity)
        node = self._node(f"{name}/tube")
        if tube is None:  # a path that stays at one point
            node.set_object(shapes.Ordered(meshcat.geometry.Sphere(2.0 * radius), mat,
                                           shapes.ORDER_PATH))
            node.set_transform(shapes.homogeneous(None, pts[0]))
        else:
            node.set_object(shapes.Ordered(tube, mat, shapes.ORDER_PATH))
            node.set_transform(np.eye(4))
        self._points += [pts.min(axis=0) - radius, pts.max(axis=0) + radius]
        self._legend[label or name] = color

    def _force3(self, f) -> np.ndarray:
        f = as_array(f, (None,), "f")
        if f.shape[0] < self.d:
            raise ConfigurationError(f"force needs at least {self.d} entries [N], "
                                     f"got shape {f.shape}")
        return shapes.lift(f[: self.d], 0.0)

    def draw_force(self, f, at=None, scale: float = 0.005, width: float = 0.006,
                   label: str = "force the robot applies (arrow length ∝ |f|)") -> None:
        """Draw a force as an arrow from the contact point along f (into the environment).

        Args:
            f: force the robot applies on the environment, task coordinates (m,)
                [N] (the first d entries are used).
            at: contact point (d,) or (3,) [m]; default the tip.
            scale: arrow length per newton [m/N].
            width: shaft radius [m].
        """
        f3 = self._force3(f)
        scale = as_scalar(scale, "scale")
        if scale <= 0:
            raise ConfigurationError(f"scale must be > 0 [m/N], got {scale}")
        tip = self.tip() if at is None else shapes.lift(as_array(at, (None,), "at"),
                                                        self.plane_z)
        if self._arrow is None or self._arrow.width != width:
            self._arrow = shapes.Arrow(width)
            for name, geom, mat in self._arrow.objects():
                self._node(f"force/{name}").set_object(geom, mat)
        self._set_arrow(tip, scale * f3)
        self._legend[label] = self._arrow.color

    def _set_arrow(self, tip, vector) -> None:
        for sub, (p, quat, s) in self._arrow.pose(tip, vector).items():
            node = self._node("force" + (f"/{sub}" if sub else ""))
            node.set_transform(shapes.transform_of(p, quat, s))

    def draw_marker(self, p, name: str = "target", radius: float = 0.012,
                    color: int = shapes.TARGET_COLOR, label: str | None = None,
                    opacity: float = 1.0, on_top: bool = False) -> None:
        """A small sphere at p (d,) or (3,) [m].

        Args:
            radius: [m].
            opacity: 0 … 1.
            on_top: drawn over the robot and the surfaces (not hidden inside a
                gripper), after every other object.
        """
        p3 = shapes.lift(as_array(p, (None,), "p"), self.plane_z)
        radius = as_scalar(radius, "radius")
        opacity = as_scalar(opacity, "opacity")
        if radius <= 0 or not 0 < opacity <= 1:
            raise ConfigurationError(f"radius must be > 0 [m] and 0 < opacity <= 1, got "
                                     f"radius={radius}, opacity={opacity}")
        node = self._node(name)
        ball = meshcat.geometry.Sphere(radius)
        if on_top:
            node.set_object(shapes.Ordered(ball, shapes.on_top_material(color, opacity),
                                           shapes.ORDER_MARKER))
        else:
            node.set_object(ball, meshcat.geometry.MeshPhongMaterial(
                color=color, opacity=opacity, transparent=opacity < 1))
        node.set_transform(shapes.homogeneous(None, p3))
        if label:
            self._legend[label] = color

    # ------------------------------------------------------------ camera
    def set_camera(self, target, position) -> None:
        """Look from ``position`` (3,) at ``target`` (3,) [m], world frame.

        meshcat's orbit controls always turn around the world origin, so the
        whole scene (robot and drawings, the ``/meshcat`` node) is shifted by
        −target and the camera placed at position − target.
        """
        target = as_array(target, (3,), "target")
        position = as_array(position, (3,), "position")
        off = position - target
        if np.linalg.norm(off) < 1e-6:
            raise ConfigurationError("camera position and target coincide")
        shift = shapes.homogeneous(None, -target)
        self.vis.set_transform(shift)
        # the camera node is rotated so that its y axis is the world z axis
        cam = self.vis["/Cameras/default/rotated/<object>"]
        cam.set_property("position", [float(off[0]), float(off[2]), float(-off[1])])
        cam.set_property("fov", CAMERA_FOV_DEG)
        self._camera = (target, position)
        self._framing = None  # a camera set by hand is kept as it is

    def frame(self, direction=None, margin: float = 1.2, aspect: float = 1.25,
              points=None) -> None:
        """Point the camera at everything drawn so far (robot, surface, paths), or at
        ``points``.

        The view is fitted to the points' extent seen from ``direction``.

        Args:
            direction: from the target towards the camera (3,); default an
                oblique top view for planar tasks, an isometric view in 3-D.
            margin: ≥ 1, extra room around the fitted extent.
            aspect: width / height of the picture assumed for the fit.
            points: the points (k, 3) [m], world frame, to fit, e.g. the task's (the tip's
                path, the surface, the force arrow: :func:`kdgc.viz.replay` frames those);
                None: everything drawn, the robot included.
        """
        if direction is None:
            direction = VIEW_PLANAR if self.d == 2 else VIEW_3D
        u = as_array(direction, (3,), "direction")
        if np.linalg.norm(u[:2]) < 1e-9 * max(np.linalg.norm(u), 1e-300):
            raise ConfigurationError("direction must be a non-zero vector, not along ±z")
        margin = as_scalar(margin, "margin")
        aspect = as_scalar(aspect, "aspect")
        if margin < 1 or aspect <= 0:
            raise ConfigurationError("margin must be >= 1 and aspect > 0")
        u = u / np.linalg.norm(u)
        if points is None:
            pts = np.vstack([self._robot_points] + [np.atleast_2d(p) for p in self._points])
        else:
            pts = as_array(points, (None, 3), "points")
            if pts.shape[0] == 0:
                raise ConfigurationError("points must hold at least one point (k, 3) [m]")
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        if self.grid:
            z = 0.0 if self.d == 3 else min(0.0, self.plane_z - 0.03)
            pad = 0.1
            self._node("grid").set_object(shapes.grid(lo[:2] - pad, hi[:2] + pad, z))
        # camera basis: looking along -u, world z up on screen
        right = np.cross(-u, shapes.EZ)
        right /= np.linalg.norm(right)
        up = np.cross(right, -u)
        x, y, depth = pts @ right, pts @ up, pts @ u
        target = (right * 0.5 * (x.min() + x.max()) + up * 0.5 * (y.min() + y.max())
                  + u * 0.5 * (depth.min() + depth.max()))
        hx = max(0.5 * float(x.max() - x.min()), 0.1)
        hy = max(0.5 * float(y.max() - y.min()), 0.1)
        tan = math.tan(math.radians(CAMERA_FOV_DEG) / 2)
        dist = margin * max(hy / tan, hx / (aspect * tan)) + 0.5 * float(depth.max() - depth.min())
        self.set_camera(target, target + dist * u)
        self._framing = (u, margin, None if points is None else pts)

    # ------------------------------------------------------------ animation
    def animate(self, res, speed: float = 1.0, fps: float = 30.0, loop: bool = True,
                force_scale: float | None = None, desired=None, play: bool = True):
        """Record a meshcat animation of a run (plays in the HTML page and the live viewer).

        Args:
            res: a :class:`kdgc.SimulationResult` of this robot (anything with
                ``t`` (T,) [s], ``q`` (T, nq) [rad] and ``f`` (T, m) [N]).
            speed: playback speed, 1 = real time, 0.25 = four times slower.
            fps: animation frames per second of playback.
            loop: repeat forever (else play once).
            force_scale: arrow length per newton [m/N]; default 0.25 m for the
                largest force of the run; no arrow when the force is always zero.
            desired: desired positions (T, d) [m] to move a marker along, or None.
            play: start playing when the page opens.

        Returns:
            the ``meshcat.animation.Animation``.
        """
        return playback.record_animation(self, res, speed=speed, fps=fps, loop=loop,
                                         force_scale=force_scale, desired=desired, play=play)

    def play(self, res, speed: float = 1.0, fps: float = 30.0, force_scale: float | None = None):
        """Step the live viewer through a run at ``speed`` × real time (blocks).

        Args:
            res: a :class:`kdgc.SimulationResult` of this robot.
            speed: 1 = real time, 0.25 = four times slower.
            fps: updates per second of wall-clock time.
            force_scale: arrow length per newton [m/N] (default as in :meth:`animate`).

        Raises:
            ConfigurationError: the scene has no live viewer (use :meth:`animate`
                and :meth:`html` instead).
        """
        playback.play_live(self, res, speed=speed, fps=fps, force_scale=force_scale)

    # ------------------------------------------------------------ output
    @property
    def live(self) -> bool:
        """Whether a live viewer (server process) is attached."""
        return self._live is not None

    @property
    def url(self) -> str | None:
        """URL of the live viewer (open it in a browser), or None."""
        return self.window.web_url

    def overlay(self, title: str | None = None) -> str:
        """HTML of the caption shown over the page: title, legend, controls hint."""
        rows = []
        if title:
            rows.append(f"<b>{_html.escape(title)}</b>")
        if self._legend:
            rows.append(" &nbsp; ".join(
                f'<span style="white-space: nowrap"><span class="sw" style="background:'
                f'{_hex(color)}"></span>{_html.escape(label)}</span>'
                for label, color in self._legend.items()))
        hint = "drag: rotate, right-drag: pan, wheel: zoom"
        info = getattr(self, "_animation_info", None)
        if info:
            hint = (f"replay at {info['speed']:g}× real time ({info['duration']:g} s "
                    f"simulated; Open Controls → Animations to pause or scrub); {hint}")
        rows.append(f'<span style="color: #555">{hint}</span>')
        return "<br>".join(rows)

    def html(self, title: str | None = None) -> str:
        """The scene as one self-contained HTML page (no server, no network).

        Args:
            title: page title and caption (default :attr:`title`).
        """
        title = title or self.title or "kdgc"
        return self.window.get_scene(title=title, overlay=self.overlay(title))

    def save_html(self, path, title: str | None = None) -> Path:
        """Write :meth:`html` to ``path``; returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.html(title or self.title or path.stem), encoding="utf-8")
        return path

    def inline(self, height: int = 420, title: str | None = None, aspect: float = 2.0):
        """An IPython HTML object showing the scene in a notebook cell (offline).

        The page is embedded in an ``<iframe srcdoc=...>``, so it needs neither
        a server nor a network connection and keeps working in saved notebooks.

        Args:
            height: of the frame [px]; it is as wide as the cell.
            title: caption (default :attr:`title`).
            aspect: width / height the automatic camera is fitted to (a camera
                set with :meth:`set_camera` is kept).
        """
        from IPython.display import HTML

        saved = self._camera, self._framing
        if self._framing is not None:
            self.frame(self._framing[0], self._framing[1], aspect=aspect,
                       points=self._framing[2])
        try:
            doc = self.html(title).replace("&", "&amp;").replace('"', "&quot;")
        finally:
            if saved[1] is not None:
                self.set_camera(*saved[0])
                self._framing = saved[1]
        return HTML(f'<div><iframe srcdoc="{doc}" style="width: 100%; height: {int(height)}px; '
                    'border: 1px solid #ccc"></iframe></div>')

    def _repr_html_(self):
        return self.inline().data

    def close(self) -> None:
        """Stop the live viewer's server process (no-op without one)."""
        if self._live is not None:
            stop_server(self._live)
            self._live = None
            self.window.live = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self):
        where = f"live at {self.url}" if self.live else "recorded (no server)"
        return f"<kdgc.viz.Scene of '{self.robot.name}', {where}>"
