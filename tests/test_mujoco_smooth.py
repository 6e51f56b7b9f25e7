"""The MuJoCo engine's smooth height-field contact (kdgc.simulation.engines.mujoco_smooth):
MuJoCo's narrow phase for (height field, tip sphere) served from kdgc's surface.

Checked: the contact MuJoCo then holds is kdgc's (one, at the tip point, penetration
φ/‖∇φ‖ and normal ∇φ/‖∇φ‖ to round-off) at random points of a curved surface, both
materials; every other pair, of a model kdgc did not register or of a data it did not
make, still gets MuJoCo's own prisms (several contacts, a facet's normal); a surface
that fails at the tip is a ConfigurationError; the ABI check reads the headers; in
closed loop a flat HeightField presses and slides exactly as the Plane (MuJoCo's own
prisms: 6.6-20 N for 10 N).
"""

from __future__ import annotations

import os
import shutil
import warnings

import mujoco
import numpy as np
import pytest

import kdgc
from kdgc.simulation.engines import mujoco_smooth
from kdgc.simulation.engines.mujoco_model import build_spec, compile_model

A, WAVE = 0.01, 2 * np.pi / 0.1  # waves 1 cm high, 10 cm long, along y [m]


def waves(z0=-0.2, material="below", fail=None):
    def height(x, y):
        if fail is not None and y > fail:
            raise ValueError("no surface here")
        return z0 + A * np.sin(WAVE * y) + 0.5 * x * x

    return kdgc.HeightField(
        height, lambda x, y: (x, A * WAVE * np.cos(WAVE * y)),
        lambda x, y: [[1.0, 0.0], [0.0, -A * WAVE**2 * np.sin(WAVE * y)]],
        region=((-0.02, 0.02), (-0.06, 0.06)), material=material)


def _model(robot, surf):
    spec, parts = build_spec(robot, [surf], tip_radius=1e-3)
    return compile_model(spec, parts), parts


def _contacts(model, data, parts, robot, p):
    """MuJoCo's contacts with the tip at p: [(depth [m], normal into the material, point)]."""
    data.qpos[:] = p - robot.compute(robot.q0, np.zeros(3)).p
    mujoco.mj_forward(model, data)
    out = []
    for i in range(data.ncon):
        con = data.contact[i]
        into = con.frame[:3] * (1.0 if con.geom[0] == parts.tip_geom else -1.0)
        out.append((-con.dist, into, con.pos.copy()))
    return out


@pytest.mark.parametrize("material", ["below", "above"])
def test_the_contact_is_kdgcs_penetration_and_normal(cartesian, material):
    """At 200 random points 0.05-0.2 mm into the waves: one contact, its depth φ/‖∇φ‖ and
    its normal ∇φ/‖∇φ‖ to 1e-12, at the tip point; MuJoCo's own prisms at the same
    points give several contacts and a facet's normal (the test would see it)."""
    surf = waves(material=material)
    model, parts = _model(cartesian, surf)
    tip = parts.tip_geom
    hfield = parts.surface_geoms[0]
    mujoco_smooth.register(model, {(hfield, tip): surf})
    smooth, facets = mujoco_smooth.new_data(model), mujoco.MjData(model)
    before = mujoco_smooth.fallbacks()
    rng = np.random.default_rng(3)
    several, facet_normal = 0, 0.0
    for _ in range(200):
        x, y = rng.uniform(-0.01, 0.01), rng.uniform(-0.05, 0.05)
        g = surf.jacobian(np.array([x, y, 0.0]))[0]
        n = g / np.linalg.norm(g)
        p = np.array([x, y, surf._h_at(x, y)]) + rng.uniform(5e-5, 2e-4) * n
        depth = surf.phi(p)[0] / np.linalg.norm(surf.jacobian(p)[0])
        n_p = surf.jacobian(p)[0] / np.linalg.norm(surf.jacobian(p)[0])
        (d, into, at), = _contacts(model, smooth, parts, cartesian, p)
        assert d == pytest.approx(depth, abs=1e-12)
        np.testing.assert_allclose(into, n_p, atol=1e-12)
        np.testing.assert_allclose(at, p, atol=1e-15)
        theirs = _contacts(model, facets, parts, cartesian, p)
        several += len(theirs) > 1
        best = max(theirs, key=lambda c: c[0], default=(0.0, n_p, p))
        facet_normal = max(facet_normal, np.degrees(np.arccos(min(1.0, best[1] @ n_p))))
    assert several > 20 and facet_normal > 0.1  # MuJoCo's own: the prisms
    assert mujoco_smooth.fallbacks() - before == 200  # the plain MjData went to them
    # out of the material: no contact
    p = np.array([0.0, 0.0, surf._h_at(0.0, 0.0)]) - 1e-4 * surf.split(
        np.array([0.0, 0.0, surf._h_at(0.0, 0.0)])).E_F[:, 0]
    assert _contacts(model, smooth, parts, cartesian, p) == []
    # off the region (x within ±0.02 m, and a step beyond), 0.1 mm deep: none, as MuJoCo's
    for x in (0.03, -0.05):
        top = np.array([x, 0.01, surf._h_at(x, 0.01)])
        p = top + 1e-4 * surf.split(top).E_F[:, 0]
        assert _contacts(model, smooth, parts, cartesian, p) == []
        assert _contacts(model, facets, parts, cartesian, p) == []


def test_an_interrupt_in_the_narrow_phase_is_raised_after_mujocos_step(cartesian):
    """A KeyboardInterrupt (Ctrl-C while MuJoCo steps) inside the surface's callable: the
    call makes no contact (MuJoCo gets a count of 0, not an undefined one), and check()
    raises the KeyboardInterrupt itself after the step."""
    stop = {"now": False}

    def height(x, y):
        if stop["now"]:
            raise KeyboardInterrupt
        return -0.2 + 0.0 * x

    surf = kdgc.HeightField(height, lambda x, y: (0.0, 0.0), lambda x, y: np.zeros((2, 2)),
                            region=((-0.02, 0.02), (-0.02, 0.02)))
    model, parts = _model(cartesian, surf)
    mujoco_smooth.register(model, {(parts.surface_geoms[0], parts.tip_geom): surf})
    data = mujoco_smooth.new_data(model)
    p = np.array([0.0, 0.0, -0.2 - 1e-4])
    assert len(_contacts(model, data, parts, cartesian, p)) == 1
    stop["now"] = True
    assert _contacts(model, data, parts, cartesian, p) == []
    with pytest.raises(KeyboardInterrupt):
        mujoco_smooth.check(model)
    mujoco_smooth.check(model)  # (raised once)


def test_an_unregistered_model_keeps_mujocos_height_field(cartesian):
    """Once installed, a height field of a model kdgc did not register (built by a user)
    is MuJoCo's own: the same contacts, bit for bit, as the registered model's plain data
    (which goes to MuJoCo's function too)."""
    surf = waves()
    model, parts = _model(cartesian, surf)
    mujoco_smooth.register(model, {(parts.surface_geoms[0], parts.tip_geom): surf})
    assert mujoco_smooth.installed()
    other, _ = _model(cartesian, surf)  # not registered
    mine, theirs = mujoco.MjData(model), mujoco_smooth.new_data(other)
    p = np.array([0.003, 0.017, surf._h_at(0.003, 0.017) - 1e-4])
    a = _contacts(model, mine, parts, cartesian, p)
    b = _contacts(other, theirs, parts, cartesian, p)
    assert len(a) == len(b) >= 1
    for (da, na, pa), (db, nb, pb) in zip(a, b, strict=True):
        assert da == db and np.array_equal(na, nb) and np.array_equal(pa, pb)


def test_a_surface_failing_at_the_tip_is_a_configuration_error(cartesian):
    """The contact surface's callable starts to raise once the MuJoCo model is built (a
    user's lookup that breaks; the engine's ``edit`` hook breaks it, after the samples
    were taken; the controller has its own copy of the surface): simulate stops with a
    ConfigurationError that says so, not a silent loss of contact."""
    broken = {"now": False}

    def height(x, y):
        if broken["now"]:
            raise ValueError("the lookup broke")
        return 0.5 * x * x

    def gradient(x, y):
        return (x, 0.0 * y)

    def hessian(x, y):
        return [[1.0, 0.0], [0.0, 0.0]]

    region = ((-0.02, 0.02), (-0.02, 0.02))
    failing = kdgc.HeightField(height, gradient, hessian, region=region)
    surf = kdgc.HeightField(lambda x, y: 0.5 * x * x, gradient, hessian, region=region)
    q0 = -cartesian.compute(cartesian.q0, np.zeros(3)).p
    q0[2] -= 1e-4  # into the material

    def breaks(spec):
        broken["now"] = True

    ctrl = kdgc.HybridController(cartesian, surf, position=kdgc.ConstantReference(
                                     np.zeros(3)),
                                 force=kdgc.LSPB([0.0], [5.0], 0.1, 0.03))
    contact = kdgc.SpringDamperContact(failing, 1e5, 100.0)
    with warnings.catch_warnings(), pytest.raises(
            kdgc.ConfigurationError, match="could not evaluate the surface at the tip.*broke"):
        warnings.simplefilter("ignore", kdgc.KdgcWarning)
        kdgc.simulate(cartesian, ctrl, contact, q0=q0, duration=0.4,
                      engine=kdgc.MuJoCo(edit=breaks))


def test_the_abi_is_read_from_the_headers(tmp_path):
    """The installed headers declare the layout this module writes; a header where
    mjPreContact or mjfCollision differ is named."""
    include = os.path.join(os.path.dirname(mujoco.__file__), "include", "mujoco")
    assert mujoco_smooth._header_errors(include) == []
    for name in ("mjdata.h", "mujoco.h"):
        shutil.copy(os.path.join(include, name), tmp_path / name)
    text = (tmp_path / "mjdata.h").read_text()
    (tmp_path / "mjdata.h").write_text(
        text.replace("mjtNum tangent[3];", "mjtNum tangent[3];\n  mjtNum extra;")
        .replace("int g1, int g2,", "int g1, int g2, int flags,"))
    errors = mujoco_smooth._header_errors(str(tmp_path))
    assert len(errors) == 2 and "mjPreContact" in errors[0] and "mjfCollision" in errors[1]
    # a field of another type before the first: seen too
    (tmp_path / "mjdata.h").write_text(
        text.replace("mjtNum dist;", "int geom[2];\n  mjtNum dist;", 1))
    errors = mujoco_smooth._header_errors(str(tmp_path))
    assert len(errors) == 1 and "'int', 'geom', 2" in errors[0]
    assert "cannot be read" in mujoco_smooth._header_errors(str(tmp_path / "none"))[0]


def test_the_option_is_checked_and_described():
    assert kdgc.MuJoCo().describe()["height_field"] == "smooth"
    assert kdgc.MuJoCo(height_field="facets").height_field == "facets"
    with pytest.raises(kdgc.ConfigurationError, match="'smooth'.*'facets'"):
        kdgc.MuJoCo(height_field="exact")


def test_a_flat_height_field_slides_as_the_plane(cartesian):
    """The point mass pressing 10 N and sliding 3 cm at 5 cm/s, μ = 0.3, on a tilted flat
    HeightField and on the same Plane: the smooth contact gives the Plane's force to 1e-6
    N; MuJoCo's own prisms jump (measured 6.6-20 N)."""
    g = np.array([0.1, -0.05])
    flat = kdgc.HeightField(lambda x, y: -0.2 + g[0] * x + g[1] * y, lambda x, y: g,
                            lambda x, y: np.zeros((2, 2)), region=((-0.03, 0.03),
                                                                    (-0.03, 0.06)))
    normal = np.r_[g, -1.0] / np.linalg.norm(np.r_[g, -1.0])  # into the material
    plane = kdgc.Plane([0.0, 0.0, -0.2], normal)
    top = np.array([0.0, 0.0, -0.2])
    q0 = top - cartesian.compute(cartesian.q0, np.zeros(3)).p + 1e-4 * normal
    out = {}
    for name, surf, engine in (("plane", plane, "mujoco"), ("smooth", flat, "mujoco"),
                               ("facets", flat, kdgc.MuJoCo(height_field="facets"))):
        end = top + 0.03 * np.array([0.0, 1.0, g[1]])
        ctrl = kdgc.HybridController(cartesian, surf,
                                     position=kdgc.LSPB(list(top), list(end), 0.8, 0.1),
                                     force=kdgc.LSPB([0.0], [10.0], 0.1, 0.03))
        contact = kdgc.SpringDamperContact(surf, 1e5, 100.0, friction=0.3)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", kdgc.KdgcWarning)
            res = kdgc.simulate(cartesian, ctrl, contact, q0=q0, duration=0.9, engine=engine)
        out[name] = res.f[(res.t > 0.2) & (res.t < 0.85), :3] @ normal
    np.testing.assert_allclose(out["smooth"], out["plane"], atol=1e-6)
    np.testing.assert_allclose(out["plane"], 10.0, atol=0.05)
    assert np.ptp(out["facets"]) > 1.0
