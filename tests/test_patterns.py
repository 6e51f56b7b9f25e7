"""Patterns on a surface (docs/patterns.md): the patterns' geometry and timing, the charts
lifting them onto the surfaces with exact derivatives and frames, the compiled step running
them natively (the same τ as the numpy step, no Python call per step), a closed loop on
the Panda pressing while it follows them, and bad input refused."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

import kdgc
from kdgc.control import _layout, patterns

H = 1e-6       #: central-difference step [s]
FD_TOL = 1e-6  #: relative to the derivative's scale over the path
V = 0.05       #: the speed [m/s]
C0 = np.array([0.4, 0.0, 0.0])


def implicit_ball(c, R):
    """A ball as callables: the projection chart (Python)."""
    c = np.asarray(c, dtype=float)

    def phi(p):
        return R - np.linalg.norm(p - c)

    def grad(p):
        return -(p - c) / np.linalg.norm(p - c)

    def hess(p):
        x = p - c
        r = np.linalg.norm(x)
        return -(np.eye(3) - np.outer(x, x) / r**2) / r

    return kdgc.ImplicitSurface(phi, grad, hess, dim=3)


def saddle():
    """z = 0.3 + 2(x − 0.4)² − 3y², material below: a surface of no shipped kind."""
    def phi(p):
        return 0.3 + 2.0 * (p[0] - 0.4) ** 2 - 3.0 * p[1] ** 2 - p[2]

    def grad(p):
        return np.array([4.0 * (p[0] - 0.4), -6.0 * p[1], -1.0])

    def hess(p):
        return np.diag([4.0, -6.0, 0.0])

    return kdgc.ImplicitSurface(phi, grad, hess, dim=3)


SURFACES = {
    "plane": lambda: kdgc.Plane([0.0, 0.0, 0.3], [0.0, 0.0, -1.0]),
    "tilted plane": lambda: kdgc.Plane([0.4, 0.0, 0.3], [0.3, -0.2, -1.0]),
    "ball": lambda: kdgc.Sphere(C0, 0.3),
    "bowl": lambda: kdgc.Sphere(C0 + [0, 0, 0.6], 0.3, inside=False),
    "small ball": lambda: kdgc.Sphere(C0, 0.08),   # the chart's closed forms (x > 0.3)
    "post": lambda: kdgc.Cylinder(C0, [0.0, 1.0, 0.0], 0.3),
    "pipe": lambda: kdgc.Cylinder(C0 + [0, 0, 0.6], [1.0, 1.0, 0.0], 0.3, inside=False),
    "implicit ball": lambda: implicit_ball(C0, 0.3),
    "saddle": saddle,
}
NATIVE = ("plane", "tilted plane", "ball", "bowl", "small ball", "post", "pipe")
PATTERNS = {
    "line": lambda: kdgc.Line([0.0, 0.0], [0.1, 0.02]),
    "polyline": lambda: kdgc.Polyline([[0, 0], [0.05, 0], [0.05, 0.05], [0.1, 0.02]]),
    "raster": lambda: kdgc.Raster(0.05, 0.005, 4),
    "circle": lambda: kdgc.Circle([-0.02, 0.01], 0.02, turns=1.5),
    "spiral out": lambda: kdgc.Spiral([0.01, 0.0], 0.0, 0.03, 3),
    "spiral in": lambda: kdgc.Spiral([0.0, 0.0], 0.03, 0.005, -2),
}
ORIGIN = [0.4, 0.0, 0.3]


def make(surface, pattern, **kw):
    return kdgc.SurfacePath(SURFACES[surface](), PATTERNS[pattern](), V, ORIGIN,
                            **{"ramp": 0.3, **kw})


def times(path, n=300):
    return np.linspace(path.t0, path.t0 + path.duration, n)[1:-1]


# ------------------------------------------------------------------ derivatives, on the surface
@pytest.mark.parametrize("surface", list(SURFACES))
@pytest.mark.parametrize("pattern", list(PATTERNS))
def test_the_path_is_on_the_surface_with_exact_derivatives(surface, pattern, record_property):
    path = make(surface, pattern)
    surf = path.surface
    assert path.native == (surface in NATIVE)
    out = [path(t) for t in times(path)]
    plus = [path(t + H) for t in times(path)]
    minus = [path(t - H) for t in times(path)]
    v_scale = max(np.abs(o[1]).max() for o in out)
    a_scale = max(np.abs(o[2]).max() for o in out)
    worst = 0.0
    for (p, pd, pdd), (pp, pdp, _), (pm, pdm, _) in zip(out, plus, minus, strict=True):
        assert abs(surf.phi(p)[0]) <= 1e-12
        assert p.shape == pd.shape == pdd.shape == (3,)
        worst = max(worst, np.abs((pp - pm) / (2 * H) - pd).max() / v_scale,
                    np.abs((pdp - pdm) / (2 * H) - pdd).max() / a_scale)
        assert abs(surf.jacobian(p)[0].dot(pd)) <= 1e-12  # the velocity is tangent
    record_property("worst_rel_fd", worst)
    assert worst <= FD_TOL


@pytest.mark.parametrize("surface", NATIVE)
@pytest.mark.parametrize("pattern", ["polyline", "circle", "spiral in"])
def test_the_surface_frame_and_its_rates_are_exact(surface, pattern):
    path = make(surface, pattern)
    surf = path.surface
    worst = 0.0
    for t in times(path, 120):
        F, w, a = path.frame(t)
        p = path(t)[0]
        np.testing.assert_allclose(F.T @ F, np.eye(3), atol=1e-13)
        assert np.linalg.det(F) == pytest.approx(1.0, abs=1e-13)
        n = surf.jacobian(p)[0]
        np.testing.assert_allclose(F[:, 2], n / np.linalg.norm(n), atol=1e-12)  # z: E_F
        Fp, wp, _ = path.frame(t + H)
        Fm, wm, _ = path.frame(t - H)
        worst = max(worst, np.abs(pin.log3(Fp @ Fm.T) / (2 * H) - w).max() / 0.5,
                    np.abs((wp - wm) / (2 * H) - a).max() / max(1.0, np.abs(a).max()))
    assert worst <= FD_TOL


def test_the_planar_frame_is_fixed_and_the_chart_axes_follow_the_convention():
    path = make("plane", "circle")
    F, w, a = path.frame(1.0)
    np.testing.assert_array_equal(w, 0.0)
    np.testing.assert_array_equal(a, 0.0)
    # the table (normal into the material −z): u along world x, v along world y (seen
    # from above, as on paper), F = [x | −y | −z]
    np.testing.assert_allclose(path.axis, [1, 0, 0])
    np.testing.assert_allclose(F, np.diag([1.0, -1.0, -1.0]), atol=1e-15)
    line = kdgc.SurfacePath(kdgc.Plane([0, 0, 0.3], [0, 0, -1]), kdgc.Line([0, 0], [0, 0.1]),
                            V, ORIGIN)
    np.testing.assert_allclose(line.end - line.start, [0.0, 0.1, 0.0], atol=1e-15)
    # a cylinder's default: u around the circumference, v along its axis
    cyl = kdgc.SurfacePath(SURFACES["post"](), kdgc.Line([0, 0], [0, 0.1]), V, ORIGIN)
    np.testing.assert_allclose(cyl.end - cyl.start, [0.0, 0.1, 0.0], atol=1e-15)


def test_the_sphere_chart_keeps_distances_from_its_origin():
    ball = SURFACES["ball"]()
    path = kdgc.SurfacePath(ball, kdgc.Line([0.0, 0.0], [0.3, 0.2]), V, ORIGIN)
    o = path.origin
    for t in times(path, 50):
        p = path(t)[0]
        angle = math.acos(np.clip((p - C0).dot(o - C0) / 0.09, -1.0, 1.0))
        w = np.linalg.norm(_w_of(path, t))
        assert 0.3 * angle == pytest.approx(w, rel=1e-12, abs=1e-14)  # geodesic distance


def _w_of(path, t):
    from kdgc.control.patterns import _pattern, _timing

    s = _timing(path._par, 0, t)[0]
    return np.array(_pattern(path._par, 0, s)[:2])


def test_the_cylinder_chart_is_an_isometry():
    path = kdgc.SurfacePath(SURFACES["post"](), kdgc.Line([0.0, 0.0], [0.3, 0.1]), V, ORIGIN,
                            axis=[1.0, 0.5, 0.0])
    speeds = [np.linalg.norm(path(t)[1]) for t in times(path) if
              path.t0 + path.ramp < t < path.t0 + path.duration - path.ramp]
    np.testing.assert_allclose(speeds, V, rtol=1e-12)


# ------------------------------------------------------------------ the patterns' geometry
def test_the_raster_is_passes_of_its_width_its_pitch_apart():
    width, pitch, passes = 0.06, 0.008, 5
    r = kdgc.Raster(width, pitch, passes, origin=[0.01, -0.02], direction=[0.0, 2.0])
    assert r.points.shape == (2 * passes, 2)
    d, side = np.array([0.0, 1.0]), np.array([-1.0, 0.0])
    for i in range(passes):
        a, b = r.points[2 * i], r.points[2 * i + 1]
        np.testing.assert_allclose(np.abs((b - a) @ d), width)     # a pass: its width
        np.testing.assert_allclose((a - r.points[0]) @ side, i * pitch, atol=1e-15)
        assert ((b - a) @ d > 0) == (i % 2 == 0)                   # back and forth
    assert r.length == pytest.approx(passes * width + (passes - 1) * pitch)
    assert r.blend == pytest.approx(pitch)  # the default: min(pitch, 1 cm)
    # outside the corners' windows the path is on the passes exactly, and every pass is run
    seen = set()
    for s in np.linspace(0.0, r.length, 4001):
        w, w1, _ = r.point(s)
        S = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(r.points, axis=0), axis=1))]
        if np.min(np.abs(s - S[1:-1])) > r.blend / 2:
            k = int(np.searchsorted(S, s, side="right") - 1)
            k = min(k, len(S) - 2)
            if k % 2 == 0:  # a pass (odd k: a step of the pitch)
                lane = (w - r.points[0]) @ side / pitch
                assert lane == pytest.approx(round(lane), abs=1e-12)
                seen.add(round(lane))
            assert np.linalg.norm(w1) == pytest.approx(1.0, abs=1e-15)
    assert seen == set(range(passes))


def test_corner_blends_keep_the_acceleration_bounded_and_continuous():
    r = kdgc.Raster(0.05, 0.006, 3, blend=0.004)
    path = kdgc.SurfacePath(SURFACES["plane"](), r, V, ORIGIN)
    bound = math.sqrt(2) * 1.875 * V**2 / r.blend  # |Δd| σ'max V²/β at a right angle
    cruise = [t for t in np.arange(path.t0, path.t0 + path.duration, 2e-4)
              if path.t0 + path.ramp < t < path.t0 + path.duration - path.ramp]
    acc = np.array([path(t)[2] for t in cruise])
    peak = np.linalg.norm(acc, axis=1).max()
    assert 0.9 * bound < peak <= bound * (1 + 1e-9)
    jumps = np.linalg.norm(np.diff(acc, axis=0), axis=1).max()
    assert jumps < 0.05 * bound  # continuous: no step between samples 0.2 ms apart
    # the corner is cut by (5/64)|Δd| β, the speed dips to cos(45°) V in its middle
    corner = np.array([0.05, 0.0]) + [0.0, 0.0]
    w_mid = r.point(0.05)[0]
    assert np.linalg.norm(w_mid - corner) == pytest.approx(5 / 64 * math.sqrt(2) * 0.004)
    assert np.linalg.norm(r.point(0.05)[1]) == pytest.approx(math.cos(math.pi / 4))


def test_a_polyline_reversal_and_its_blend_limit():
    p = kdgc.Polyline([[0, 0], [0.02, 0], [0.0, 0.0]], blend=0.03)
    assert p.length == pytest.approx(0.04)
    assert np.linalg.norm(p.point(0.02)[1]) == pytest.approx(0.0, abs=1e-15)  # at rest
    with pytest.raises(kdgc.ConfigurationError, match="blend <= 0.04 m"):
        kdgc.Polyline([[0, 0], [0.02, 0], [0.0, 0.0]], blend=0.05)


def test_circle_and_spiral_geometry():
    c = kdgc.Circle([0.01, -0.02], 0.03, turns=-0.75, start_angle=0.5)
    assert c.length == pytest.approx(2 * math.pi * 0.03 * 0.75)
    w0, w1, _ = c.point(0.0)
    np.testing.assert_allclose(w0, [0.01 + 0.03 * math.cos(0.5), -0.02 + 0.03 * math.sin(0.5)])
    assert math.cos(0.5) * w1[1] - math.sin(0.5) * w1[0] < 0  # clockwise
    sp = kdgc.Spiral([0.0, 0.0], 0.005, 0.04, 4)
    ths = np.linspace(0.0, 8 * math.pi, 200001)
    r = 0.005 + 0.035 / (8 * math.pi) * ths
    quad = np.trapezoid(np.sqrt(r**2 + (0.035 / (8 * math.pi)) ** 2), ths)
    assert sp.length == pytest.approx(quad, rel=1e-9)
    for s, radius in ((0.0, 0.005), (sp.length, 0.04)):
        assert np.linalg.norm(sp.point(s)[0]) == pytest.approx(radius, rel=1e-12)
    for s in np.linspace(0.0, sp.length, 50):  # by arc length: |w'| = 1
        assert np.linalg.norm(sp.point(s)[1]) == pytest.approx(1.0, rel=1e-12)


# ------------------------------------------------------------------ the timing
@pytest.mark.parametrize("surface", ["plane", "post", "saddle"])
@pytest.mark.parametrize("pattern", ["line", "circle", "spiral out", "raster"])
def test_the_speed_along_the_path_and_rest_at_the_ends(surface, pattern):
    path = make(surface, pattern, t0=0.7)
    L, T = path.length, path.duration
    assert T == pytest.approx(L / V + path.ramp)
    start, end = path.start, path.end
    for t in (0.0, path.t0, path.t0 + T, path.t0 + T + 2.0):
        p, pd, pdd = path(t)
        np.testing.assert_allclose(p, start if t <= path.t0 else end, atol=1e-15)
        np.testing.assert_array_equal(pd, 0.0)
        np.testing.assert_array_equal(pdd, 0.0)
    cruise = np.linspace(path.t0 + path.ramp, path.t0 + T - path.ramp, 400)
    blend = getattr(path.pattern, "blend", 0.0)
    corners = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path.pattern.points, axis=0),
                                                  axis=1))][1:-1] if blend else []
    s_of = [V * (t - path.t0 - path.ramp / 2) for t in cruise]
    speeds = [np.linalg.norm(path(t)[1]) for t, s in zip(cruise, s_of, strict=True)
              if not len(corners) or np.min(np.abs(s - corners)) > blend / 2]
    if surface == "saddle":  # the projection chart: V times the lift's stretch, >= V
        assert min(speeds) >= V * (1 - 1e-12) and max(speeds) < 1.2 * V
    else:
        np.testing.assert_allclose(speeds, V, rtol=1e-12)
    # the ramps: s̈ continuous, at most 1.875 V / ramp
    ramp = np.linspace(path.t0, path.t0 + path.ramp, 200)
    sdd = [kdgc.control.patterns._timing(path._par, 0, t)[2] for t in ramp]
    assert max(sdd) == pytest.approx(1.875 * V / path.ramp, rel=1e-3)
    assert sdd[0] == 0.0 and abs(sdd[-1]) < 1e-12


def test_the_sphere_speed_is_the_charts():
    path = kdgc.SurfacePath(SURFACES["ball"](), kdgc.Circle([0.0, 0.0], 0.1), V, ORIGIN)
    x = 0.1 / 0.3  # a circle about the origin runs across the radial geodesics
    for t in np.linspace(path.t0 + path.ramp, path.t0 + path.duration - path.ramp, 20):
        assert np.linalg.norm(path(t)[1]) == pytest.approx(V * math.sin(x) / x, rel=1e-12)


# ------------------------------------------------------------------ on the compiled step
ROBOTS: dict = {}


def robot_for(task):
    if task not in ROBOTS:
        ROBOTS[task] = kdgc.load_robot("panda", task=task, load_visuals=False)
    return ROBOTS[task]


def surface_at(kind, p):
    """A surface through the Panda's tip p: material below (table, ball) or beside."""
    return {"plane": lambda: kdgc.Plane(p, [0.0, 0.0, -1.0]),
            "ball": lambda: kdgc.Sphere(p - [0.0, 0.0, 0.3], 0.3),
            "post": lambda: kdgc.Cylinder(p - [0.0, 0.0, 0.3], [1.0, 0.0, 0.0], 0.3),
            "saddle": lambda: kdgc.ImplicitSurface(
                lambda x: p[2] + 2 * (x[0] - p[0]) ** 2 - 3 * (x[1] - p[1]) ** 2 - x[2],
                lambda x: np.array([4 * (x[0] - p[0]), -6 * (x[1] - p[1]), -1.0]),
                lambda x: np.diag([4.0, -6.0, 0.0]), dim=3)}[kind]()


def reference_for(task, kind, pattern, s0, surf):
    path = kdgc.SurfacePath(surf, PATTERNS[pattern](), V, s0.p, t0=0.1)
    if task == "position":
        return path
    return {"pose": lambda: kdgc.SurfacePose(path, s0.R),
            "hold": lambda: kdgc.HoldOrientation(path, s0.R), "first": lambda: path}[kind]()


PARITY = [("position", "path", "plane", "raster"), ("position", "path", "ball", "circle"),
          ("position", "path", "post", "spiral out"), ("position", "path", "saddle", "line"),
          ("pose", "pose", "plane", "polyline"), ("pose", "pose", "ball", "spiral in"),
          ("pose", "pose", "post", "circle"), ("pose", "hold", "ball", "raster"),
          ("pose", "first", "post", "line")]


@pytest.mark.parametrize(("task", "kind", "surface", "pattern"), PARITY)
@pytest.mark.parametrize("law", ["hybrid", "impedance"])
def test_the_compiled_step_runs_the_path_natively_and_equals_the_numpy_step(
        task, kind, surface, pattern, law, monkeypatch):
    robot = robot_for(task)
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    surf = surface_at(surface, s0.p)
    ref = reference_for(task, kind, pattern, s0, surf)

    def build(backend):
        if law == "hybrid":
            return kdgc.HybridController(robot, surf, position=ref, backend=backend,
                                         force=kdgc.LSPB([0.0], [10.0], 0.5, 0.1))
        return kdgc.ImpedanceController(robot, surf, position=ref, backend=backend)

    ref_ctrl, compiled = build("numpy"), build("numba")
    assert compiled.step_path == "compiled" and ref_ctrl.step_path == "reference"
    native = surface != "saddle"
    spec = compiled._spec
    assert spec.python_parts == (not native)
    assert spec.position_mode == (_layout.REF_NATIVE if native else _layout.REF_PYTHON)
    if kind == "pose":
        assert spec.hold == _layout.HOLD_PATH
    calls = []  # every evaluation of a path in Python goes through one of these two

    def counted(fn):
        def wrapper(*args):
            calls.append(args)
            return fn(*args)
        return wrapper

    for name in ("_evaluate", "_timing"):
        monkeypatch.setattr(patterns, name, counted(getattr(patterns, name)))
    rng = np.random.default_rng(7)
    for k in range(8):
        t = 0.45 * k
        q = robot.q0 + 0.1 * rng.normal(size=robot.nq)
        v = rng.normal(size=robot.nv)
        f = 5.0 * rng.normal(size=robot.task_dim)
        n_before = len(calls)
        tau_c = compiled(t, q, v, f)
        assert (len(calls) == n_before) == native  # no Python call for a native path
        tau_r = ref_ctrl(t, q, v, f)
        assert np.linalg.norm(tau_c - tau_r) <= 1e-10 * np.linalg.norm(tau_r)
    for z in ("z_P", "z_F", "z_n"):
        if law == "hybrid":
            np.testing.assert_allclose(getattr(compiled, z), getattr(ref_ctrl, z), rtol=1e-10,
                                       atol=1e-14)
    da, db = compiled.diagnostics, ref_ctrl.diagnostics
    np.testing.assert_allclose(da["p_d"], db["p_d"], rtol=1e-12, atol=1e-15)


def test_a_path_survives_a_copy_and_a_pickle_of_its_controller():
    import copy
    import pickle

    robot = robot_for("pose")
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    surf = surface_at("ball", s0.p)
    ctrl = kdgc.HybridController(robot, surf, position=reference_for(
        "pose", "pose", "circle", s0, surf), force=kdgc.LSPB([0.0], [10.0], 0.5, 0.1))
    for other in (copy.deepcopy(ctrl), pickle.loads(pickle.dumps(ctrl))):
        for t in (0.0, 0.5, 1.0):
            np.testing.assert_allclose(other(t, robot.q0, np.zeros(7), np.zeros(6)),
                                       ctrl(t, robot.q0, np.zeros(7), np.zeros(6)), rtol=1e-12)
            ctrl.reset()
            other.reset()


# ------------------------------------------------------------------ closed loop
def closed_loop(task, surface, pattern):
    """The Panda presses 10 N (ramped over 0.5 s) while following the pattern at 5 cm/s
    from t0 = 0.5 s on kdgc's engine: (tangential error max, RMS [m], depth [m], normal
    force min and max [N], orientation error max [rad] or None) over the pattern's run."""
    from kdgc.experiments.paper import D_ENV, K_ENV

    robot = robot_for(task)
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    surf = surface_at(surface, s0.p)
    pat = {"circle": kdgc.Circle([-0.02, 0.0], 0.02), "raster": kdgc.Raster(0.06, 0.01, 3)}
    path = kdgc.SurfacePath(surf, pat[pattern], V, s0.p, t0=0.5)
    ref = kdgc.SurfacePose(path, s0.R) if task == "pose" else path
    ctrl = kdgc.HybridController(robot, surf, position=ref,
                                 force=kdgc.LSPB([0.0], [10.0], 0.5, 0.1),
                                 null=kdgc.Manipulability(10.0))
    assert ctrl.step_path == "compiled" and not ctrl._spec.python_parts
    res = kdgc.simulate(robot, ctrl, kdgc.SpringDamperContact(surf, K_ENV, D_ENV),
                        duration=round(0.5 + path.duration + 0.3, 3))
    run = (res.t >= 0.5) & (res.t <= 0.5 + path.duration)
    pd = np.array([path(t)[0] for t in res.t[run]])
    n = np.array([surf.jacobian(x)[0] for x in pd])
    err = res.p[run] - pd
    depth = np.einsum("ij,ij->i", err, n)
    tangential = np.linalg.norm(err - depth[:, None] * n, axis=1)
    f_n = np.einsum("ij,ij->i", res.f[run, :3], n)
    ang = None
    if task == "pose":
        ang = max(np.linalg.norm(pin.log3(ref(t)[0].rotation @ R.T))
                  for t, R in zip(res.t[run], res.R[run], strict=True))
    return (tangential.max(), np.sqrt(np.mean(tangential**2)), depth.mean(), f_n.min(),
            f_n.max(), ang)


@pytest.mark.parametrize(("task", "surface", "pattern"), [
    ("position", "plane", "circle"), ("position", "plane", "raster"),
    ("position", "ball", "circle"), ("position", "ball", "raster"), ("pose", "ball", "circle"),
    ("pose", "plane", "raster")])
def test_the_panda_follows_the_pattern_while_pressing(task, surface, pattern, record_property):
    t_max, t_rms, depth, f_min, f_max, ang = closed_loop(task, surface, pattern)
    for name, value in (("tangential_max_m", t_max), ("tangential_rms_m", t_rms),
                        ("depth_m", depth), ("f_min_N", f_min), ("f_max_N", f_max),
                        ("orientation_max_rad", ang)):
        record_property(name, value)
    # measured (docs/patterns.md): 2.6-4.0 µm max, 0.75-1.5 µm RMS, 10-16 µrad
    assert t_max < 2e-5 and t_rms < 5e-6
    assert depth == pytest.approx(10.0 / 1e5, rel=0.05)  # the contact's f/K
    assert 9.8 < f_min <= f_max < 10.2
    if ang is not None:
        assert ang < 1e-4


# ------------------------------------------------------------------ bad input
def test_bad_input_is_refused_with_how_to_fix():
    plane, ball = SURFACES["plane"](), SURFACES["ball"]()
    circle = kdgc.Circle([0.0, 0.0], 0.02)
    with pytest.raises(kdgc.ConfigurationError, match="'width' must be > 0"):
        kdgc.Raster(-0.05, 0.005, 3)
    with pytest.raises(kdgc.ConfigurationError, match="'pitch' must be > 0"):
        kdgc.Raster(0.05, 0.0, 3)
    with pytest.raises(kdgc.ConfigurationError, match="passes"):
        kdgc.Raster(0.05, 0.005, 0)
    with pytest.raises(kdgc.ConfigurationError, match="'speed' must be > 0"):
        kdgc.SurfacePath(plane, circle, 0.0, ORIGIN)
    with pytest.raises(kdgc.NonFiniteError, match="origin"):
        kdgc.SurfacePath(plane, circle, V, [0.4, np.nan, 0.3])
    with pytest.raises(kdgc.NonFiniteError, match="center"):
        kdgc.Circle([np.nan, 0.0], 0.02)
    with pytest.raises(kdgc.ConfigurationError, match=r"beyond the sphere chart's domain.*"
                                                      r"shrink the pattern"):
        kdgc.SurfacePath(ball, kdgc.Circle([0.0, 0.0], 0.48), V, ORIGIN)
    with pytest.raises(kdgc.ConfigurationError, match="leaves the chart's domain"):
        kdgc.SurfacePath(SURFACES["implicit ball"](), kdgc.Line([0, 0], [0.45, 0]), V, ORIGIN)
    with pytest.raises(kdgc.ConfigurationError, match="give ramp <="):
        kdgc.SurfacePath(plane, kdgc.Line([0, 0], [0.005, 0]), V, ORIGIN)
    with pytest.raises(kdgc.ConfigurationError, match="along the surface normal"):
        kdgc.SurfacePath(plane, circle, V, ORIGIN, axis=[0.0, 0.0, 2.0])
    with pytest.raises(kdgc.ConfigurationError, match="drop the repeated point"):
        kdgc.Polyline([[0, 0], [0.01, 0], [0.01, 0]])
    with pytest.raises(kdgc.ConfigurationError, match="that is a circle"):
        kdgc.Spiral([0, 0], 0.02, 0.02, 2)
    with pytest.raises(kdgc.ConfigurationError, match="'turns' must be non-zero"):
        kdgc.Circle([0, 0], 0.02, turns=0)
    with pytest.raises(kdgc.SurfaceMismatch, match="one constraint in 3-D"):
        kdgc.SurfacePath(kdgc.Plane([0.4, 0.0], [1.0, 0.0]), circle, V, ORIGIN)
    with pytest.raises(kdgc.SurfaceMismatch, match="sphere's center"):
        kdgc.SurfacePath(ball, circle, V, C0)
    implicit = kdgc.SurfacePath(SURFACES["saddle"](), circle, V, ORIGIN)
    with pytest.raises(kdgc.ConfigurationError, match=r"third derivatives.*HoldOrientation"):
        kdgc.SurfacePose(implicit)
    with pytest.raises(kdgc.ConfigurationError, match="third derivatives"):
        implicit.frame(0.0)
    with pytest.raises(kdgc.ConfigurationError, match="rotation matrix"):
        kdgc.SurfacePose(kdgc.SurfacePath(plane, circle, V, ORIGIN), 2 * np.eye(3))


def test_surface_pose_defaults_to_the_surface_frame_and_keeps_a_tilt():
    path = kdgc.SurfacePath(SURFACES["ball"](), kdgc.Circle([-0.03, 0.0], 0.03), V, ORIGIN)
    pose = kdgc.SurfacePose(path)
    for t in (0.0, 0.7, 1.9):
        M, tw, acc = pose(t)
        F, w, a = path.frame(t)
        np.testing.assert_allclose(M.rotation, F, atol=1e-15)
        np.testing.assert_allclose(M.translation, path(t)[0])
        np.testing.assert_allclose(tw, np.r_[path(t)[1], w])
        np.testing.assert_allclose(acc, np.r_[path(t)[2], a])
    tilt = pin.exp3(np.array([0.0, 0.3, 0.0]))
    tilted = kdgc.SurfacePose(path, path.frame(path.t0)[0] @ tilt)
    for t in (0.0, 0.7, 1.9):  # the tilt from the normal is kept along the path
        np.testing.assert_allclose(path.frame(t)[0].T @ tilted(t)[0].rotation, tilt,
                                   atol=1e-14)
