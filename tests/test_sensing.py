"""Sensing (kdgc.simulation.sensing.ForceSensor and the controller's force filter): the
sensor's bias, delay and noise, a closed loop on a noisy, late sensor, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

import kdgc

WALL = kdgc.Plane([0.4, 0.0], [1.0, 0.0])


@pytest.fixture(scope="module")
def planar3():
    return kdgc.load_robot("planar3", load_visuals=False)


def _paper_hybrid(robot, **kw):
    gains = kw.pop("gains", kdgc.HybridGains())
    return kdgc.HybridController(
        robot, WALL, gains, position=kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0),
        force=kdgc.LSPB([10.0, 0.0], [50.0, 0.0], 1.0, 0.2), null=kdgc.Manipulability(100),
        **kw)


def raises(cls, fn, *args, **kwargs):
    """Call fn, expect ``cls`` (a KdgcError), return (error, message)."""
    with pytest.raises(cls) as exc:
        fn(*args, **kwargs)
    assert isinstance(exc.value, kdgc.KdgcError), type(exc.value)
    return exc.value, str(exc.value)


# ------------------------------------------------------------- the sensor model
def test_force_sensor_model():
    sensor = kdgc.ForceSensor(noise_std=0.0, bias=1.0, delay_steps=1)
    f1, f2 = np.array([5.0, 0.0]), np.array([7.0, 0.0])
    np.testing.assert_array_equal(sensor(0.0, f1), [6.0, 1.0])
    np.testing.assert_array_equal(sensor(0.001, f2), [6.0, 1.0])  # one step late
    np.testing.assert_array_equal(sensor(0.002, f2), [8.0, 1.0])
    noisy = kdgc.ForceSensor(noise_std=0.5, seed=3)
    x = np.array([noisy(0.0, np.zeros(1))[0] for _ in range(4000)])
    assert abs(x.std() - 0.5) < 0.03 and abs(x.mean()) < 0.03


@pytest.mark.slow
def test_paper_run_with_noise_and_delay_is_stable(planar3):
    """0.5 N noise and a one-step delay: the paper's gains alone go unstable against the
    1e5 N/m wall (delayed force feedback acts as negative damping, see HybridGains);
    with the damping D_v = 2000 N s/m along E_F the run is stable."""
    gains = kdgc.HybridGains(D_v=2000.0)
    ctrl = _paper_hybrid(planar3, gains=gains)
    sensor = kdgc.ForceSensor(noise_std=0.5, delay_steps=1, seed=1)
    res = kdgc.simulate(planar3, ctrl, kdgc.SpringDamperContact(WALL), duration=1.5,
                        sensor=sensor)
    t, D = res.t, res.diagnostics
    err = np.abs(res.f[:, 0] - D["f_F_d"][:, 0])  # true force against the reference
    w = (t >= 0.1) & (t <= 1.0)
    assert err[w].max() < 2.5 and np.sqrt(np.mean(err[w] ** 2)) < 0.5
    assert err[t >= 1.2].max() < 1.5
    assert D["tangent_err"][(t >= 0.05) & (t <= 1.0)].max() < 1e-4
    assert not np.array_equal(D["f_measured"][:, 0], res.f[:, 0])


def test_low_pass_filter_smooths_measured_force(planar3):
    ctrl = _paper_hybrid(planar3, force_filter=50.0)
    q, v = planar3.q0, np.zeros(3)
    ctrl(0.0, q, v, np.array([10.0, 0.0]))
    ctrl(0.001, q, v, np.array([20.0, 0.0]))
    alpha = np.exp(-2 * np.pi * 50.0 * 1e-3)
    assert ctrl.diagnostics["f_F"][0] == pytest.approx(alpha * 10 + (1 - alpha) * 20)


# ------------------------------------------------------------------ bad input
def test_force_sensor_bias_not_numeric():
    _, msg = raises(kdgc.ConfigurationError, kdgc.ForceSensor, bias="a")
    assert "bias" in msg and "'a'" in msg


def test_force_sensor_bias_of_another_length_than_the_force():
    sensor = kdgc.ForceSensor(bias=[1.0, 2.0, 3.0])
    err, msg = raises(kdgc.ShapeError, sensor, 0.0, np.zeros(2))
    assert err.name == "bias" and err.expected == (2,) and err.got == (3,)
    assert "scalar bias or one value per coordinate" in msg
    np.testing.assert_array_equal(sensor(0.0, np.zeros(3)), [1.0, 2.0, 3.0])


@pytest.mark.parametrize("delay", [1.5, -1, "1"])
def test_force_sensor_delay_must_be_a_non_negative_integer(delay):
    _, msg = raises(kdgc.ConfigurationError, kdgc.ForceSensor, delay_steps=delay)
    assert "delay_steps must be an integer >= 0" in msg


def test_force_sensor_call_is_documented():
    doc = kdgc.ForceSensor.__call__.__doc__
    assert doc and "[N]" in doc


@pytest.mark.parametrize("seed", [-1, "x", 1.5])
def test_force_sensor_bad_seed(seed):
    _, msg = raises(kdgc.ConfigurationError, kdgc.ForceSensor, seed=seed)
    assert "seed" in msg and "integer >= 0" in msg


def test_force_sensor_seed_none_and_integral_still_work():
    assert kdgc.ForceSensor(seed=None).seed is None
    a, b = kdgc.ForceSensor(noise_std=1.0, seed=3), kdgc.ForceSensor(noise_std=1.0,
                                                                      seed=np.int64(3))
    np.testing.assert_array_equal(a(0.0, np.zeros(2)), b(0.0, np.zeros(2)))
