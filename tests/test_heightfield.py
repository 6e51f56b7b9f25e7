"""kdgc.HeightField: a surface z = h(x, y) from callables, simulated on kdgc's engine (in
Python) and on MuJoCo (an hfield geom sampled over its region).

On MuJoCo the tip's contact with it is, by default, computed from the smooth surface
(``MuJoCo(height_field="smooth")``, kdgc.simulation.engines.mujoco_smooth): the same
penetration and normal as kdgc's contact, so both engines hold the same force. MuJoCo's
own height field (``height_field="facets"``) is tested too; its numbers
(docs/mujoco.md, "Height fields"): on waves of 1 cm and 10 cm period (curvature κ up to
39.5 1/m), the tip sphere 0.1 mm deep, MuJoCo's deepest contact has kdgc's depth within
κ s²/8 (the facets' chord) and a normal off the smooth one by at most 0.56° (s = 0.5 mm)
and 1.13° (s = 1 mm), κ s / 2 = 0.57° and 1.13°. MuJoCo makes one contact per facet the
sphere overlaps, so its contact is stiffer than K on a curved height field (1.0 to 5.1 K,
mean 2.2 K, with the 1 mm tip sphere and s = 0.5 mm; 2000 points).
"""

from __future__ import annotations

import math
import warnings

import mujoco
import numpy as np
import pytest

import kdgc
import kdgc.ik
from kdgc.simulation.describe import describe_surface
from kdgc.simulation.engines.mujoco_model import build_spec, compile_model

A, PERIOD = 0.01, 0.1  # the waves: 1 cm high, 10 cm long, along y [m]
WAVE = 2 * np.pi / PERIOD  # [1/m]
KAPPA = A * WAVE**2  # their largest curvature, 39.5 1/m



def waves(z0=0.0, y0=0.0, material="below", region=((-0.02, 0.02), (-0.06, 0.06)),
          spacing=5e-4):
    """z = z0 + A sin(2π (y − y0) / PERIOD)."""
    return kdgc.HeightField(
        lambda x, y: z0 + A * np.sin(WAVE * (y - y0)),
        lambda x, y: (0.0, A * WAVE * np.cos(WAVE * (y - y0))),
        lambda x, y: [[0.0, 0.0], [0.0, -A * WAVE**2 * np.sin(WAVE * (y - y0))]],
        region=region, spacing=spacing, material=material)


def bump(material="above"):
    """A quadratic bump z = 0.3 − 2 (x − 0.1)² − 5 (x − 0.1) y − 8 y² (a ceiling by default)."""
    return kdgc.HeightField(
        lambda x, y: 0.3 - 2.0 * (x - 0.1) ** 2 - 5.0 * (x - 0.1) * y - 8.0 * y**2,
        lambda x, y: np.array([-4.0 * (x - 0.1) - 5.0 * y, -5.0 * (x - 0.1) - 16.0 * y]),
        lambda x, y: np.array([[-4.0, -5.0], [-5.0, -16.0]]),
        region=((0.0, 0.2), (-0.1, 0.1)), material=material)


# ------------------------------------------------------------------ geometry
@pytest.mark.parametrize("make", [waves, lambda: waves(material="above"), bump,
                                  lambda: bump("below")],
                         ids=["waves", "waves-above", "bump-above", "bump"])
def test_phi_gradient_and_hessian_match_finite_differences(make, rng):
    surf = make()
    sign = 1.0 if surf.material == "below" else -1.0
    eps = 1e-6
    for _ in range(20):
        p = np.r_[rng.uniform(0.0, 0.2), rng.uniform(-0.06, 0.06), rng.uniform(-0.05, 0.35)]
        h = surf._height(p[0], p[1])
        assert surf.phi(p)[0] == pytest.approx(sign * (h - p[2]), abs=1e-15)
        J, H = surf.jacobian(p)[0], surf.hessian(p)[0]
        E = np.eye(3) * eps
        J_fd = np.array([(surf.phi(p + e)[0] - surf.phi(p - e)[0]) / (2 * eps) for e in E])
        H_fd = np.array([(surf.jacobian(p + e)[0] - surf.jacobian(p - e)[0]) / (2 * eps)
                         for e in E]).T
        np.testing.assert_allclose(J, J_fd, atol=1e-7)
        np.testing.assert_allclose(H, H_fd, atol=1e-6 * max(1.0, np.abs(H).max()))
        assert J[2] == -sign and not H[:, 2].any() and not H[2].any()
        # the split: E_F is the unit normal into the material
        np.testing.assert_allclose(surf.split(p).E_F[:, 0], J / np.linalg.norm(J), atol=1e-12)


def test_the_grid_is_the_same_whether_the_callables_broadcast_or_not():
    """math.sin does not take arrays (point by point), np.linalg.norm of [x, y] takes them
    wrongly (a scalar: caught by the spot check, point by point); np.sin broadcasts."""
    region = ((0.3, 0.34), (-0.02, 0.02))
    a = waves(region=region)
    b = kdgc.HeightField(lambda x, y: A * math.sin(WAVE * y),
                         lambda x, y: (0.0, A * WAVE * math.cos(WAVE * y)),
                         lambda x, y: [[0.0, 0.0], [0.0, 0.0]], region=region)
    c = kdgc.HeightField(lambda x, y: A * np.sin(WAVE * y) + 0.0 * np.linalg.norm([x, y]),
                         lambda x, y: np.array([0.0, A * WAVE * np.cos(WAVE * y)]),
                         lambda x, y: np.zeros((2, 2)), region=region)
    ga, gb, gc = a.grid(), b.grid(), c.grid()
    assert ga[2].shape == (82, 82) and ga[3].shape == (82, 82, 2)  # (a step off the edges)
    for u, v, w in zip(ga, gb, gc, strict=True):
        np.testing.assert_array_equal(u, v)
        np.testing.assert_array_equal(u, w)
    np.testing.assert_allclose(np.diff(ga[0]), 5e-4, rtol=1e-9)
    assert ga[0][0] < 0.3 < ga[0][1] and ga[0][-2] < 0.34 < ga[0][-1]  # it covers the region


def test_bad_callables_and_parameters_are_configuration_errors():
    good = dict(height=lambda x, y: 0.0, gradient=lambda x, y: (0.0, 0.0),
                hessian=lambda x, y: np.zeros((2, 2)), region=((0, 1), (0, 1)), spacing=0.01)
    cases = {
        "must be a callable": dict(height=0.3),
        "gradient.*shape": dict(gradient=lambda x, y: 0.0),
        "region's centre \\(0.5, 0.5\\).*ZeroDivisionError": dict(height=lambda x, y: 1 / 0),
        "hessian\\(x, y\\) at the region's centre": dict(
            hessian=lambda x, y: [[np.nan, 0.0], [0.0, 0.0]]),
        "material must be 'below'": dict(material="inside"),
        "x_min < x_max": dict(region=((1, 0), (0, 1))),
        "coarser spacing": dict(spacing=1e-7),
        "at most the region's smaller side": dict(spacing=2.0),
    }
    for match, change in cases.items():
        with pytest.raises(kdgc.ConfigurationError, match=match) as info:
            kdgc.HeightField(**{**good, **change})
        assert isinstance(info.value, kdgc.KdgcError)
    # a surface undefined where MuJoCo samples it (its grid starts below the region's
    # corner, by 0.38 and 0.28 of a step): named where
    dome = kdgc.HeightField(lambda x, y: np.sqrt(0.25 - (x - 0.5) ** 2),
                            lambda x, y: (0.0, 0.0), lambda x, y: np.zeros((2, 2)),
                            region=((0.0, 1.0), (0.0, 1.0)), spacing=0.1)
    with pytest.raises(kdgc.ConfigurationError, match=r"at \(-0.0382, -0.02762\) m"), \
            np.errstate(invalid="ignore"):
        dome.grid()
    with pytest.raises(kdgc.SurfaceMismatch, match="3-D"):
        waves().check_dim(2)
    with pytest.raises(kdgc.SurfaceMismatch, match="3-D"):
        waves().phi([0.0, 0.0])
    assert describe_surface(waves()).startswith("height field z = h(x, y) over x in [-0.02")


# ------------------------------------------------------------------ kdgc's engine
def test_spring_damper_force_is_along_the_normal_on_kdgc_engine():
    """SpringDamperContact on the waves (Python path): f = (K δ + D δ̇) n, δ = φ/‖∇φ‖,
    n = ∇φ/‖∇φ‖, and a tip pressed with 10 N on kdgc's engine is pushed along n."""
    surf = waves(z0=0.3)
    contact = kdgc.SpringDamperContact(surf, 1e5, 100.0)
    p = np.array([0.0, 0.011, 0.3 + A * np.sin(WAVE * 0.011) - 2e-4])
    v = np.array([0.01, 0.02, -0.003])
    g = surf.jacobian(p)[0]
    n = g / np.linalg.norm(g)
    f = contact.force(p, v)
    np.testing.assert_allclose(f, (1e5 * surf.phi(p)[0] / np.linalg.norm(g) + 100 * n @ v) * n)
    assert contact.penetration(p)[0] == pytest.approx(surf.phi(p)[0] / np.linalg.norm(g))

    p0, z0, y0 = _panda_waves()
    surf = waves(z0, y0, region=_region(p0))
    res = _press(surf, np.pi / 4, "kdgc")
    fa = res.f[-1, :3]
    na = surf.jacobian(res.p[-1])[0]
    assert np.linalg.norm(fa) == pytest.approx(10.0, abs=0.01)
    assert np.linalg.norm(np.cross(fa / np.linalg.norm(fa), na / np.linalg.norm(na))) < 1e-9


# ------------------------------------------------------------------ MuJoCo's hfield
@pytest.mark.parametrize("material", ["below", "above"])
@pytest.mark.parametrize("spacing, normal_bound", [(5e-4, 0.65), (1e-3, 1.2)])
def test_mujoco_height_field_has_kdgc_depth_and_a_facet_normal(cartesian, material, spacing,
                                                               normal_bound):
    """MuJoCo's own height field (a model built here, not registered with the smooth
    contact: MuJoCo's prisms). The tip sphere (1 mm) 0.1 mm deep at 200 random points of
    the waves' region: MuJoCo's deepest contact has kdgc's depth φ/‖∇φ‖ within the
    facets' chord κ s²/8 and a normal within about κ s / 2 of the smooth normal
    (measured: 0.56° and 1.13°, bounds 0.65° and 1.2°); the force of all its contacts
    points within that of the normal, and is 0.9 to 6 K δ (several facets touched:
    measured 0.95 to 5.1)."""
    surf = waves(z0=-0.2, material=material, spacing=spacing)
    spec, parts = build_spec(cartesian, [surf], tip_radius=1e-3)
    model = compile_model(spec, parts)
    data = mujoco.MjData(model)
    tip0 = cartesian.compute(cartesian.q0, np.zeros(3)).p
    rng = np.random.default_rng(7)
    chord = KAPPA * spacing**2 / 8
    deepest, normal, summed, stiffer = [], [], [], []
    for _ in range(200):
        x, y = rng.uniform(-0.01, 0.01), rng.uniform(-0.05, 0.05)
        on = np.array([x, y, surf._h_at(x, y)])
        n = surf.jacobian(on)[0] / np.linalg.norm(surf.jacobian(on)[0])
        p = on + 1e-4 * n  # into the material
        depth = surf.phi(p)[0] / np.linalg.norm(surf.jacobian(p)[0])
        data.qpos[:] = p - tip0
        mujoco.mj_forward(model, data)
        force, best = np.zeros(3), (0.0, None)
        for i in range(data.ncon):
            con = data.contact[i]
            nc = con.frame[:3] * (1.0 if con.geom[0] == parts.tip_geom else -1.0)  # into it
            force += -con.dist * nc
            best = max(best, (-con.dist, nc), key=lambda b: b[0])
        deepest.append(abs(best[0] - depth) / (chord + 0.01 * depth))
        normal.append(np.degrees(np.arccos(min(1.0, best[1] @ n))))
        summed.append(np.degrees(np.arccos(min(1.0, force @ n / np.linalg.norm(force)))))
        stiffer.append(np.linalg.norm(force) / depth)
    assert max(deepest) <= 1.0
    assert max(normal) <= normal_bound
    assert max(summed) <= normal_bound
    assert 0.9 <= min(stiffer) and max(stiffer) <= 6.0


def _region(p0):
    """The Panda's waves' region [m], about its tip at q0."""
    return (p0[0] - 0.02, p0[0] + 0.02), (p0[1] - 0.03, p0[1] + 0.08)


def _panda_waves():
    """(tip at q0, z0, y0) of the Panda's waves: the tip at q0 on the surface, phase 0."""
    robot = _panda()
    p0 = robot.compute(robot.q0, np.zeros(7)).p
    return p0, p0[2], p0[1]


_ROBOTS: dict = {}


def _panda():
    if "panda" not in _ROBOTS:
        _ROBOTS["panda"] = kdgc.load_robot("panda", task="position", load_visuals=False)
    return _ROBOTS["panda"]


def _press(surf, phase, engine):
    """The Panda pressing 0 → 10 N (LSPB over 0.3 s) at the point of the waves' ``phase``,
    held there (0.5 s)."""
    robot = _panda()
    p0, _, y0 = _panda_waves()
    y = y0 + phase / WAVE
    target = np.array([p0[0], y, surf._h_at(p0[0], y)])
    q0 = kdgc.ik.solve_position(robot, target, robot.q0)
    ctrl = kdgc.HybridController(robot, surf, position=kdgc.ConstantReference(target),
                                 force=kdgc.LSPB([0.0], [10.0], 0.3, 0.1),
                                 null=kdgc.Manipulability(10.0))
    contact = kdgc.SpringDamperContact(surf, 1e5, 100.0)
    with warnings.catch_warnings():  # (MuJoCo's force may ring where facets meet: judged)
        warnings.simplefilter("ignore", kdgc.KdgcWarning)
        return kdgc.simulate(robot, ctrl, contact, q0=q0, duration=0.5, engine=engine)


@pytest.mark.parametrize("phase", [0.0, np.pi / 4, 5 * np.pi / 4],
                         ids=["steepest", "near a crest", "near a trough"])
def test_mujoco_presses_like_kdgc_on_the_waves(phase):
    """The Panda holds 10 N on the slope of the waves (1 mm tip sphere): the normal force
    (its mean over the last 50 ms) within 1 % on both engines and along the smooth normal
    within 0.5°, MuJoCo's force along kdgc's within 0.05°, and the tip as deep on both
    (MuJoCo's smooth contact is kdgc's penetration: 1e-4 m within 2 %, the soft
    constraint's raised mass aside)."""
    p0, z0, y0 = _panda_waves()
    surf = waves(z0, y0, region=_region(p0))
    a, b = _press(surf, phase, "kdgc"), _press(surf, phase, "mujoco")
    assert a.meta["complete"] and b.meta["complete"]
    assert b.meta["height_field"] == "smooth"
    for res in (a, b):
        f = res.f[-50:, :3].mean(axis=0)
        g = surf.jacobian(res.p[-1])[0]
        n = g / np.linalg.norm(g)
        assert f @ n == pytest.approx(10.0, rel=0.01)
        assert np.degrees(np.arccos(min(1.0, f @ n / np.linalg.norm(f)))) < 0.5
    fa, fb = a.f[-50:, :3].mean(axis=0), b.f[-50:, :3].mean(axis=0)
    assert np.degrees(np.arccos(min(1.0, fa @ fb / np.linalg.norm(fa) / np.linalg.norm(fb)))) < 0.05
    depth = kdgc.SpringDamperContact(surf).penetration
    assert depth(a.p[-1])[0] == pytest.approx(1e-4, rel=1e-3)
    assert depth(b.p[-1])[0] == pytest.approx(1e-4, rel=0.02)


def test_sliding_across_the_waves_on_both_engines():
    """10 N while the tip slides 5 cm across the waves at 5 cm/s (LSPB in y, the point on
    the surface): every engine completes and tracks the path within 0.15 mm. kdgc's
    normal force stays 10 N within 0.01 N, MuJoCo's with the smooth contact within
    0.05 N, along the smooth normal within 0.05°. MuJoCo's own height field
    (``height_field="facets"``) averages 10 N within 1 % but its facets make the force
    rough, as the prisms under the tip come and go (measured: between 1.9 and 24.6 N,
    standard deviation 1.9 N; its direction within 0.52° of the smooth normal): the reason
    the smooth contact is the default."""
    robot = _panda()
    p0, z0, y0 = _panda_waves()
    surf = waves(z0, y0, region=_region(p0))
    ys = kdgc.LSPB([y0], [y0 + 0.05], 1.2, 0.2, t0=0.4)  # 5 cm/s between the blends

    def path(t):
        (y,), (yd,), (ydd,) = ys(t)
        hy = A * WAVE * np.cos(WAVE * (y - y0))
        hyy = -A * WAVE**2 * np.sin(WAVE * (y - y0))
        return (np.array([p0[0], y, surf._h_at(p0[0], y)]), np.array([0.0, yd, hy * yd]),
                np.array([0.0, ydd, hyy * yd * yd + hy * ydd]))

    ctrl = kdgc.HybridController(robot, surf, position=path,
                                 force=kdgc.LSPB([0.0], [10.0], 0.3, 0.1),
                                 null=kdgc.Manipulability(10.0))
    contact = kdgc.SpringDamperContact(surf, 1e5, 100.0)
    out = {}
    engines = {"kdgc": "kdgc", "smooth": kdgc.MuJoCo(),
               "facets": kdgc.MuJoCo(height_field="facets")}
    for name, engine in engines.items():
        with warnings.catch_warnings():  # (the facets' rough force is judged below)
            warnings.simplefilter("ignore", kdgc.KdgcWarning)
            res = kdgc.simulate(robot, ctrl, contact, duration=1.7, engine=engine)
        assert res.meta["complete"]
        assert res.p[-1, 1] - y0 == pytest.approx(0.05, abs=2e-4)
        sliding = (res.t > 0.45) & (res.t < 1.6)
        n = np.array([g / np.linalg.norm(g) for g in
                      (surf.jacobian(p)[0] for p in res.p[sliding])])
        f = res.f[sliding, :3]
        fn = np.einsum("ij,ij->i", f, n)
        err = np.abs(res.p[sliding, 1] - [path(t)[0][1] for t in res.t[sliding]])
        assert err.max() < 1.5e-4
        out[name] = fn, np.degrees(np.arccos(np.clip(fn / np.linalg.norm(f, axis=1), -1, 1)))
    fn, angle = out["kdgc"]
    np.testing.assert_allclose(fn, 10.0, atol=0.01)
    fn, angle = out["smooth"]
    np.testing.assert_allclose(fn, 10.0, atol=0.05)
    assert angle.max() < 0.05
    fn, angle = out["facets"]
    assert fn.mean() == pytest.approx(10.0, rel=0.01)
    assert fn.min() > 0.5 and fn.max() < 35.0 and fn.std() < 3.5
    assert fn.std() > 0.5  # rough: what the smooth contact removes
    assert angle[fn > 5.0].max() < 1.0


def test_intersections_and_refusals_on_mujoco(cartesian):
    """A HeightField cut by a wall is two geoms (the hfield and a plane); an Intersection
    holding a surface MuJoCo cannot represent is refused by name (it raised a TypeError)."""
    wall = kdgc.Plane([0.015, 0.0, 0.0], [1.0, 0.0, 0.0])
    spec, parts = build_spec(cartesian, [kdgc.Intersection(waves(-0.2), wall)])
    model = compile_model(spec, parts)
    assert [model.geom_type[g] for g in parts.surface_geoms] == [
        mujoco.mjtGeom.mjGEOM_HFIELD, mujoco.mjtGeom.mjGEOM_PLANE]
    assert model.nhfield == 1 and tuple(model.hfield_nrow) == (242,)
    odd = kdgc.ImplicitSurface(lambda p: p[0] - 0.4, lambda p: np.array([1.0, 0.0, 0.0]),
                               lambda p: np.zeros((3, 3)), dim=3)
    with pytest.raises(kdgc.ConfigurationError, match="MuJoCo cannot represent.*HeightField"):
        build_spec(cartesian, [kdgc.Intersection(wall, odd)])
