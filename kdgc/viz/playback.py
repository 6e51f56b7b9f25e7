"""Replaying a run in a :class:`~kdgc.viz.Scene`: the recorded meshcat
animation (HTML page, live viewer) and real-time stepping of a live viewer.

Times in s, lengths in m, forces in N.
"""

from __future__ import annotations

import math
import time

import meshcat.animation
import numpy as np
import pinocchio as pin

from kdgc._checks import as_array, as_scalar
from kdgc.errors import ConfigurationError
from kdgc.viz import shapes

#: length of the force arrow for the largest force of a run, by default [m]
ARROW_LENGTH = 0.25
#: radii of the desired-point and tip markers, in path radii (``Scene.path_radius``)
TARGET_RADIUS = 4.0
TIP_RADIUS = 2.0


def check_result(res, robot):
    """(q (T, nq), t (T,), f (T, m)) of a result, checked against the robot."""
    for name in ("t", "q", "f"):
        if not hasattr(res, name):
            raise ConfigurationError(f"expected a kdgc.SimulationResult, got {type(res).__name__}")
    t = as_array(res.t, (None,), "res.t")
    q = as_array(res.q, (len(t), robot.nq), "res.q")
    f = as_array(res.f, (len(t), None), "res.f")
    if len(t) < 2 or np.any(np.diff(t) <= 0):
        raise ConfigurationError("res.t must hold at least two increasing times [s]")
    return q, t, f


def check_speed(speed, fps) -> tuple[float, float]:
    """Playback speed (× real time) and frame rate [1/s], both > 0."""
    speed, fps = as_scalar(speed, "speed"), as_scalar(fps, "fps")
    if speed <= 0 or fps <= 0:
        raise ConfigurationError(f"speed and fps must be > 0, got speed={speed}, fps={fps}")
    return speed, fps


def default_force_scale(f: np.ndarray, d: int) -> float | None:
    """[m/N] making the largest force :data:`ARROW_LENGTH` long; None if f is always 0."""
    fmax = float(np.linalg.norm(f[:, :d], axis=1).max())
    return ARROW_LENGTH / fmax if fmax > 0 else None


def record_animation(scene, res, speed=1.0, fps=30.0, loop=True, force_scale=None,
                     desired=None, play=True):
    """See :meth:`kdgc.viz.Scene.animate`."""
    q, t, f = check_result(res, scene.robot)
    speed, fps = check_speed(speed, fps)
    duration = float(t[-1] - t[0])
    n_frames = int(math.floor(duration / speed * fps + 1e-9)) + 1
    idx = np.searchsorted(t, t[0] + np.arange(n_frames) / fps * speed - 1e-9)
    idx = np.clip(idx, 0, len(t) - 1)
    if force_scale is None:
        force_scale = default_force_scale(f, scene.d)
    tips = np.array([scene.robot.tip_placement(qk).translation for qk in q])
    r = scene.path_radius
    if desired is not None:
        desired = shapes.lift(as_array(desired, (len(t), None), "desired")[:, : scene.d],
                              scene.plane_z)
        # drawn over the robot, translucent and larger than the tip marker, so that both
        # show where the tip follows p_d closely
        scene.draw_marker(desired[0], name="target", radius=TARGET_RADIUS * r, opacity=0.5,
                          on_top=True, label="desired position p_d(t)")
    scene.draw_marker(tips[0], name="tip", radius=TIP_RADIUS * r, color=shapes.TIP_COLOR,
                      on_top=True, label="tip position p(t)")
    if force_scale is not None:
        force_scale = as_scalar(force_scale, "force_scale")
        scene.draw_force(f[0], scale=force_scale)
    for k in idx[:: max(1, len(idx) // 8)]:  # frame the camera on the whole motion
        scene._points.append(scene._body_points(q[k]))
    anim = meshcat.animation.Animation(default_framerate=fps)
    viz = scene.viz
    model, data, gm, gd = viz.model, viz.data, viz.visual_model, viz.visual_data
    names = [viz.getViewerNodeName(g, pin.GeometryType.VISUAL) for g in gm.geometryObjects]
    kdgc_node = scene.KDGC_NODE
    for i, k in enumerate(idx):
        with anim.at_frame(scene.vis, i) as frame:
            pin.forwardKinematics(model, data, q[k])
            pin.updateGeometryPlacements(model, data, gm, gd)
            for gid, name in enumerate(names):
                frame[name].set_transform(gd.oMg[gid].homogeneous)
            frame[f"{kdgc_node}/tip"].set_property(
                "position", "vector3", [float(x) for x in tips[k]])
            if force_scale is not None:
                pose = scene._arrow.pose(tips[k], force_scale * scene._force3(f[k]))
                for sub, (p, quat, s) in pose.items():
                    node = frame[f"{kdgc_node}/force" + (f"/{sub}" if sub else "")]
                    node.set_property("position", "vector3", [float(x) for x in p])
                    node.set_property("quaternion", "quaternion", [float(x) for x in quat])
                    node.set_property("scale", "vector3", [float(x) for x in s])
            if desired is not None:
                frame[f"{kdgc_node}/target"].set_property(
                    "position", "vector3", [float(x) for x in desired[k]])
    scene.display(q[0])
    scene.vis.set_animation(anim, play=play, repetitions=math.inf if loop else 1)
    scene._animation_info = {"speed": speed, "duration": duration, "frames": n_frames}
    return anim


def play_live(scene, res, speed=1.0, fps=30.0, force_scale=None) -> None:
    """See :meth:`kdgc.viz.Scene.play`."""
    if not scene.live:
        raise ConfigurationError("play() needs a live viewer: build the scene with "
                                 "live=True, or use animate() and save_html()")
    q, t, f = check_result(res, scene.robot)
    speed, fps = check_speed(speed, fps)
    if force_scale is None:
        force_scale = default_force_scale(f, scene.d)
    start = time.perf_counter()
    while True:
        k = int(np.searchsorted(t, t[0] + (time.perf_counter() - start) * speed))
        k = min(k, len(t) - 1)
        scene.display(q[k])
        if force_scale is not None:
            scene.draw_force(f[k], scale=force_scale)
        if k == len(t) - 1:
            return
        time.sleep(1.0 / fps)  # the sample shown follows the wall clock
