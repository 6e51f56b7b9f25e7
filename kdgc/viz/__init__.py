"""meshcat visualisation of kdgc robots and runs, on Pinocchio's ``MeshcatVisualizer``.

::

    from kdgc import viz

    scene = viz.show(robot, q)                  # robot at q (recorded, no server)
    scene = viz.replay(res, speed=0.5)          # a run: surface, paths, force, animation
    viz.export_html(res, "run.html")            # self-contained replay, plays from disk
    scene.inline()                              # in a notebook cell (offline)
    with viz.view(robot) as live:               # live viewer: a local meshcat server
        print(live.url); live.play(res, speed=0.25)

What a replay shows (world frame, SI units): the robot (its URDF meshes,
``package://`` paths resolved when the robot was loaded), the constraint
surface as a semi-transparent solid on its environment side (φ > 0), the
desired path sampled from the controller's position reference (a thin black
tube), the tip trajectory (a translucent purple tube around it), the desired
point p_d(t) (a translucent cyan ball) and the tip (a dark purple ball), both
drawn over the robot, and the force the robot applies on the environment as
a red arrow from the tip into the environment, its length proportional to |f|.
Planes and balls are drawn only around the tip trajectory (a patch, a cap),
so the robot stays visible. The camera frames the task (the tip's path, the surface
and the force arrow over the run), not the whole arm, and the caption names the run.
COLLADA meshes are embedded in a compact form (:mod:`kdgc.viz.meshes`).

Nothing here starts a process unless a live viewer is requested (``live=True``,
:func:`view`); HTML export needs no server. Importing this module needs no
display.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kdgc.errors import ConfigurationError
from kdgc.viz import _meshcat, shapes  # noqa: F401  (_meshcat first: imports meshcat quietly)
from kdgc.viz._window import RecordingWindow, start_server, stop_server
from kdgc.viz.scene import Scene, path_radius_for

__all__ = ["RecordingWindow", "Scene", "desired_path", "export_html", "replay", "run_title",
           "show", "start_server", "stop_server", "tip_path", "view"]


def show(robot, q=None, **kwargs) -> Scene:
    """The robot at q (nq,) [rad] (default ``robot.q0``); kwargs go to :class:`Scene`."""
    return Scene(robot, q=q, **kwargs)


def view(robot, q=None, **kwargs) -> Scene:
    """A live viewer (starts a local meshcat server; see ``Scene.url``, ``Scene.close``)."""
    return Scene(robot, q=q, live=True, **kwargs)


def desired_path(res, reference="auto", d: int | None = None) -> np.ndarray | None:
    """Desired tip positions (T, d) [m] at the samples of a run.

    Args:
        res: a :class:`kdgc.SimulationResult`.
        reference: a position reference t ↦ (value, d/dt, d²/dt²) (a pose
            reference returns a ``pin.SE3``; its translation is used), "auto"
            for ``res.reference`` falling back to the ``p_d`` diagnostic, or
            None for no path.
        d: position dimension (default ``res.p.shape[1]``).
    """
    d = int(res.p.shape[1]) if d is None else int(d)
    if reference is None:
        return None
    if isinstance(reference, str):
        if reference != "auto":
            raise ConfigurationError(f"reference must be a callable, 'auto' or None, "
                                     f"got {reference!r}")
        reference = getattr(res, "reference", None)
        if reference is None:
            pd = res.diagnostics.get("p_d")
            return None if pd is None else np.asarray(pd, dtype=float)[:, :d]
    if not callable(reference):
        raise ConfigurationError("reference must be callable t -> (value, d/dt, d2/dt2)")
    out = []
    for t in res.t:
        val = reference(float(t))[0]
        val = getattr(val, "translation", val)
        val = np.asarray(val, dtype=float).ravel()
        if val.shape[0] < d:
            raise ConfigurationError(
                f"the position reference returns {val.shape[0]} values at t = {t:g} s; "
                f"expected at least {d} position coordinates")
        out.append(val[:d])
    return np.array(out)


def tip_path(res, robot) -> np.ndarray:
    """Tip positions (T, 3) [m] of a run, by forward kinematics of ``res.q``."""
    return np.array([robot.tip_placement(q).translation for q in res.q])


def replay(res, robot=None, surface="auto", reference="auto", speed: float = 1.0,
           fps: float = 30.0, force_scale: float | None = None, live: bool = False,
           title: str | None = None, robot_visible: bool = True, loop: bool = True,
           surface_extent: float | None = None, geometry: str = "visual",
           framing: str = "task") -> Scene:
    """A scene replaying a run: robot, surface, desired path, tip trajectory, force arrow.

    Args:
        res: a :class:`kdgc.SimulationResult`.
        robot: the robot (default ``res.robot``; needed for results loaded from npz).
        surface: the constraint surface, "auto" for ``res.surface``, or None.
        reference: see :func:`desired_path`.
        speed: playback speed, 1 = real time, 0.5 = twice slower.
        fps: animation frames per second of playback.
        force_scale: arrow length per newton [m/N]; default 0.25 m for the largest force.
        live: also mirror the scene to a live viewer (local server).
        title: caption of the HTML page (default: the run's name,
            ``res.meta["experiment"]``, and what it is: robot, law, surface, as the
            figures' titles (:func:`kdgc.simulation.describe.describe_run`)).
        robot_visible: False draws everything but the robot.
        loop: repeat the animation.
        surface_extent: size of a drawn plane / cylinder [m]; by default a plane
            is a square patch around the tip trajectory (0.06 m margin in 3-D; a
            wall as long as the trajectory plus 0.1 m at each end), a 3-D sphere
            the cap of the ball around it, and a cylinder as long as the span of
            the tip trajectory plus 0.2 m (planar) or 0.25 m (3-D), at least 0.3 m.
            Giving it draws planes as squares of that side and balls whole.
        geometry: "visual" or "collision" meshes.
        framing: what the camera is fitted to: "task" (default) the tip's path, the
            desired path, the drawn surface and the force arrow over the whole run
            (the arrow stays in view), so that the task fills the view however large
            the arm — with the whole arm too where it is not much larger than the task
            (:data:`ARM_IN_VIEW`); "all": everything drawn, the whole arm included.

    Raises:
        ConfigurationError: no robot, a result that does not match the robot, a
            surface that cannot be drawn, or bad playback settings.
    """
    robot = robot if robot is not None else getattr(res, "robot", None)
    if robot is None:
        raise ConfigurationError(
            "the result carries no robot (results loaded from npz do not); pass robot=, e.g. "
            f"kdgc.load_robot({res.meta.get('robot', 'name')!r})")
    if framing not in ("task", "all"):
        raise ConfigurationError(f"framing must be 'task' (the tip's path, the surface and "
                                 f"the force arrow) or 'all' (the whole scene), got "
                                 f"{framing!r}")
    scene = Scene(robot, q=np.asarray(res.q)[0], live=live, robot_visible=robot_visible,
                  geometry=geometry)
    try:
        tips = tip_path(res, robot)
        robot_size = float(np.max(np.ptp(scene._robot_points, axis=0)))
        scene.path_radius = path_radius_for(max(robot_size, float(np.max(np.ptp(tips, axis=0)))))
        if isinstance(surface, str):
            if surface != "auto":
                raise ConfigurationError(f"surface must be a Surface, 'auto' or None, "
                                         f"got {surface!r}")
            surface = getattr(res, "surface", None)
        if surface is not None:
            span = float(np.max(tips.max(axis=0) - tips.min(axis=0)))
            fit = surface_extent is None  # planes and balls drawn around the tip path only
            if fit:
                surface_extent = max(0.3, span + (0.2 if robot.position_dim == 2 else 0.25))
            drawn = len(scene._points)
            scene.draw_surface(surface, center=0.5 * (tips.min(axis=0) + tips.max(axis=0)),
                               extent=surface_extent, path=tips if fit else None)
            task_points = scene._points[drawn:]
        else:
            task_points = []
        desired = desired_path(res, reference, d=robot.position_dim)
        # the tip trajectory is a translucent tube around the (thinner, dark) desired path,
        # so both show where they coincide
        if desired is not None:
            scene.draw_path(desired, name="desired", color=shapes.DESIRED_COLOR,
                            label="desired path", radius=0.5 * scene.path_radius)
        scene.draw_path(tips, name="trajectory", color=shapes.TRAJECTORY_COLOR,
                        label="tip trajectory", opacity=0.45)
        scene.animate(res, speed=speed, fps=fps, loop=loop, force_scale=force_scale,
                      desired=desired)
        if framing == "task":
            pts = _task_points(scene, res, tips, desired, task_points, force_scale)
            both = np.vstack([pts, scene._robot_points])
            if _diagonal(both) <= ARM_IN_VIEW * _diagonal(pts):  # a small arm stays whole
                pts = both
            scene.frame(points=pts)
        else:
            scene.frame()
        scene.title = title or run_title(res)
    except Exception:
        scene.close()
        raise
    return scene


#: the task camera keeps the whole arm in view when the box of the arm and the task is at
#: most this many times the task's own (its diagonal): the paper's planar arm stays whole,
#: a Panda on its table or a Baxter's task fills the view
ARM_IN_VIEW = 2.0


def _diagonal(points) -> float:
    return float(np.linalg.norm(np.ptp(points, axis=0)))


def _task_points(scene, res, tips, desired, surface_points, force_scale) -> np.ndarray:
    """What the task camera fits [m], world frame: the tip's path (as a tube), the desired
    path, the drawn surface and the tip of the force arrow at every sample."""
    from kdgc.viz import playback

    r = scene.path_radius
    pts = [tips - r, tips + r] + [np.atleast_2d(p) for p in surface_points]
    if desired is not None:
        pts.append(shapes.lift(np.asarray(desired, dtype=float)[:, :scene.d], scene.plane_z))
    f = np.asarray(res.f, dtype=float)
    scale = playback.default_force_scale(f, scene.d) if force_scale is None else force_scale
    if scale is not None:
        arrows = np.array([scene._force3(fk) for fk in f])
        pts.append(tips + float(scale) * arrows)
    return np.vstack(pts)


def run_title(res) -> str:
    """A replay's caption: the run's name (``res.meta["experiment"]``) and what it is
    (robot, law, surface: :func:`kdgc.experiments.plots.describe_run`)."""
    from kdgc.simulation.describe import describe_run

    parts = describe_run(res)  # ends with "run <experiment>" when the run has a name
    if res.meta.get("experiment"):
        parts = [str(res.meta["experiment"])] + parts[:-1]
    return " · ".join(parts) or "kdgc simulation"


def export_html(res, path, title: str | None = None, **kwargs) -> Path:
    """Write a self-contained HTML replay of a run (see :func:`replay`); returns the path.

    The page embeds meshcat's viewer and the whole animation: it plays when
    opened from disk in any browser, with no server and no network.
    """
    scene = replay(res, title=title, **kwargs)
    try:
        return scene.save_html(path, title=scene.title)
    finally:
        scene.close()
