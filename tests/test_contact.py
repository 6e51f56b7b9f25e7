"""Contact models (kdgc.simulation.contact): the spring-damper's friction, Contacts, and what
simulate accepts as a contact model. (The compiled contact force the plant steps with:
tests/test_plant.py.)"""

from __future__ import annotations

import numpy as np
import pytest

import kdgc

WALL = kdgc.Plane([0.4, 0.0], [1.0, 0.0])


@pytest.fixture(scope="module")
def planar3():
    return kdgc.load_robot("planar3", load_visuals=False)


def _hybrid(robot, **kw):
    kw.setdefault("position", kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0))
    return kdgc.HybridController(
        robot, WALL, force=kdgc.LSPB([10.0, 0.0], [50.0, 0.0], 1.0, 0.2),
        null=kdgc.Manipulability(100.0), **kw)


def raises(cls, fn, *args, **kwargs):
    """Call fn, expect ``cls`` (a KdgcError), return (error, message)."""
    with pytest.raises(cls) as exc:
        fn(*args, **kwargs)
    assert isinstance(exc.value, kdgc.KdgcError), type(exc.value)
    return exc.value, str(exc.value)


# ------------------------------------------------------------ the force model
def test_friction_is_coulomb_on_the_tangent_plane():
    """Above the slip speed the robot applies μ f_n along its sliding velocity (the surface
    resists the slide); below it the force is regularised; μ = 0 is bit for bit the
    frictionless model."""
    wall = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
    dry = kdgc.SpringDamperContact(wall, 1e5, 100.0, friction=0.3, slip_speed=1e-3)
    wet = kdgc.SpringDamperContact(wall, 1e5, 100.0)
    p = np.array([0.4001, 0.0])
    f = dry.force(p, np.array([0.0, 0.2]))
    fn = 1e5 * 1e-4
    assert f[0] == pytest.approx(fn, rel=1e-9) and f[1] == pytest.approx(0.3 * fn, rel=1e-4)
    slow = dry.force(p, np.array([0.0, 1e-4]))[1]
    assert 0 < slow < 0.3 * fn * 0.11  # regularised: ≈ μ f_n v/v_s
    frictionless = wet.force(p, np.array([0.0, 0.2]))
    assert frictionless[1] == 0.0 and frictionless[0] == pytest.approx(fn, rel=1e-9)
    with pytest.raises(kdgc.ConfigurationError, match="friction"):
        kdgc.SpringDamperContact(wall, friction=-0.1)


# ------------------------------------------------- Contacts, what is a contact model
def test_simulate_wrong_dimension_inside_contacts(planar3):
    good = kdgc.SpringDamperContact(WALL)
    bad = kdgc.SpringDamperContact(kdgc.Plane([0.0, 0.5, 0.0], [0.0, 1.0, 0.0]))
    raises(kdgc.SurfaceMismatch, kdgc.simulate, planar3, _hybrid(planar3),
           kdgc.Contacts(good, bad), duration=0.01)


def test_simulate_with_a_surface_instead_of_a_contact_model(planar3):
    _, msg = raises(kdgc.ConfigurationError, kdgc.simulate, planar3, _hybrid(planar3), WALL,
                    duration=0.01)
    assert "contact model" in msg and "kdgc.SpringDamperContact(surface" in msg


def test_simulate_with_an_object_without_force(planar3):
    _, msg = raises(kdgc.ConfigurationError, kdgc.simulate, planar3, _hybrid(planar3),
                    object(), duration=0.01)
    assert "force(p, pdot, t)" in msg


def test_contacts_of_a_surface():
    _, msg = raises(kdgc.ConfigurationError, kdgc.Contacts, WALL)
    assert "kdgc.SpringDamperContact(surface" in msg


def test_contacts_of_a_surface_after_a_model():
    _, msg = raises(kdgc.ConfigurationError, kdgc.Contacts, kdgc.SpringDamperContact(WALL),
                    WALL)
    assert "argument 1" in msg
