"""The hybrid law's normal force estimate (``HybridController(normal=NormalEstimate(...))``,
docs/conventions.md §2.13): the force loop reads, along E_F, the tangential estimate's
observer fused with the force sensor below the cutoff, instead of the sensor itself.

* the estimate is the documented recursion, and the loop (u_F, its integral, the
  contact test, diagnostics["f_F"]) reads it; the first call and calls not one period
  apart read the sensor; in free space the setting does nothing;
* the acceptance with a noisy sensor on the Panda table slide (issue: end force error
  ≤ 0.1 N with ForceSensor(noise_std=0.5)), frictionless and with μ = 0.3, on the true
  force the robot applies, and the tangential items kept;
* perfect sensing: the acceptance still holds; a sensor bias is still the sensor's (the
  fusion trusts the sensor at low frequencies);
* the price, measured: an unmodelled tip mass enters the loop with the gain K_F.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import kdgc
import kdgc.experiments.validation as validation
from kdgc.control.laws import fused_estimate, normal_band, observer_prediction

NOISE = 0.5  # [N], the ForceSensor(noise_std=0.5)
NORMAL = kdgc.NormalEstimate()  # 1 Hz


def _true_force_error(res):
    """(true normal force − reference) per sample [N] on the table (normal −z): res.f is
    the force the robot applies, not the measured one."""
    return -res.f[:, 2] - np.asarray(res.diagnostics["f_F_d"]).ravel()


def _panda():
    return kdgc.load_robot("panda", load_visuals=False)


# ------------------------------------------------------------------ the recursion
def test_default_is_off_and_documented():
    robot = _panda()
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    table = kdgc.Plane(s0.p, [0.0, 0.0, -1.0])
    ctrl = kdgc.HybridController(robot, table, position=kdgc.ConstantReference(s0.p))
    assert ctrl.normal is None and ctrl._buf.spec.normal_fused is False
    assert NORMAL.cutoff == 1.0
    on = kdgc.HybridController(robot, table, position=kdgc.ConstantReference(s0.p), normal=NORMAL)
    assert on.normal is NORMAL and on._buf.spec.normal_fused
    assert on._buf.spec.normal_alpha == pytest.approx(np.exp(-2 * np.pi * 1.0 * 1e-3))
    free = kdgc.HybridController(robot, None, position=kdgc.ConstantReference(s0.p), normal=NORMAL)
    assert not free._buf.spec.normal_fused and not free._buf.spec.observing


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), "1", True])
def test_bad_cutoff_is_refused(bad):
    with pytest.raises(kdgc.ConfigurationError, match="NormalEstimate.cutoff"):
        kdgc.NormalEstimate(bad)


def test_bad_argument_is_refused_with_a_hint():
    robot = _panda()
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    table = kdgc.Plane(s0.p, [0.0, 0.0, -1.0])
    with pytest.raises(kdgc.ConfigurationError, match=r"NormalEstimate\(cutoff=1.0\)"):
        kdgc.HybridController(robot, table, position=kdgc.ConstantReference(s0.p), normal=1.0)
    with pytest.raises(kdgc.ConfigurationError, match="Nyquist"):
        kdgc.HybridController(robot, table, position=kdgc.ConstantReference(s0.p),
                              normal=kdgc.NormalEstimate(600.0))
    with pytest.raises(kdgc.ConfigurationError, match="fixed at construction"):
        kdgc.HybridController(robot, table, position=kdgc.ConstantReference(s0.p)).normal = NORMAL


def test_fused_estimate_is_the_documented_recursion():
    rng = np.random.default_rng(3)
    E = np.linalg.qr(rng.normal(size=(3, 1)))[0]  # one direction (E_F of a surface)
    f, f_pr, s_prev = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    alpha = 0.99
    est, s = fused_estimate(E, f, f_pr, s_prev, alpha)
    P = E @ E.T
    np.testing.assert_allclose(s, P @ (alpha * s_prev + (1 - alpha) * (f - f_pr)), rtol=1e-14)
    np.testing.assert_allclose(est, P @ f_pr + s, rtol=1e-14)
    # alpha = 0 is the sensor, alpha = 1 the observer plus the held bias
    np.testing.assert_allclose(fused_estimate(E, f, f_pr, s_prev, 0.0)[0], P @ f, atol=1e-14)
    np.testing.assert_allclose(fused_estimate(E, f, f_pr, s_prev, 1.0)[0], P @ (f_pr + s_prev),
                               atol=1e-14)
    np.testing.assert_allclose(observer_prediction(f, f_pr), 2 * f - f_pr)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_the_force_loop_reads_the_estimate(backend):
    """Three calls one period apart, then a gap: diagnostics["f_F"] is the sensor on the
    first call, the fused estimate (recomputed here from the observer) on the next two, the
    sensor again after the gap; τ differs from the sensor loop's by Jᵀ E_F (1 + K_F)
    (f_F − f̂_F) plus the integral's share."""
    robot = _panda()
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    table = kdgc.Plane(s0.p, [0.0, 0.0, -1.0])
    kw = dict(position=kdgc.ConstantReference(s0.p), force=kdgc.ConstantReference([10.0]),
              backend=backend,
              tangential=None)
    ctrl = kdgc.HybridController(robot, table, normal=NORMAL, **kw)
    alpha = ctrl._buf.spec.normal_alpha
    rng = np.random.default_rng(7)
    E_F = np.array([[0.0], [0.0], [-1.0]])
    s_state, prev, f_obs_prev = np.zeros(3), None, None
    for t in (0.0, 1e-3, 2e-3, 0.05):
        q = robot.q0 + 0.01 * rng.normal(size=robot.nq)
        v = 0.1 * rng.normal(size=robot.nv)
        f = np.array([0.0, 0.0, -10.0]) + rng.normal(size=3)
        tau = ctrl(t, q, v, f)
        s = robot.compute(q, v)
        if prev is not None and abs(t - prev[0] - 1e-3) < 1e-12:
            _, M0, h0, v0, tau0 = prev
            J_pinv = s.J.T @ np.linalg.inv(s.J @ s.J.T)
            h = s.h  # (the Panda's URDF damping is in Robot.compute's h)
            f_obs = J_pinv.T @ (tau0 - 0.5 * (h + h0) - 0.5 * (s.M + M0) @ (v - v0) / 1e-3)
            f_pr = observer_prediction(f_obs, f_obs_prev)
            est, s_state = fused_estimate(E_F, f, f_pr, s_state, alpha)
            est = normal_band(E_F, est, f, NORMAL.band)  # within its band of the sensor
            f_obs_prev = f_obs
            np.testing.assert_allclose(ctrl.diagnostics["f_F"], E_F.T @ est, rtol=1e-8)
            assert abs(ctrl.diagnostics["f_F"][0] - E_F.T @ f) > 1e-6  # not the sensor
        else:  # the first call, and after the gap: the sensor
            f_obs_prev = None
            np.testing.assert_allclose(ctrl.diagnostics["f_F"], E_F.T @ f, rtol=1e-12)
        prev = (t, s.M.copy(), s.h.copy(), v.copy(), tau.copy())


# ------------------------------------------------------------------ the acceptance
@pytest.mark.parametrize("friction", [0.0, 0.3])
def test_sensor_noise_is_kept_out_of_the_force(panda_table, friction):
    """Panda table slide, ForceSensor(noise_std=0.5 N), seeds 0-4: the true force's end
    error ≤ 0.1 N on the last sample (measured ≤ 0.0144 N) and on every sample of the last
    50 ms (≤ 0.052 N), against 0.03-0.92 N and 0.89-2.05 N with the sensor loop (its RMS
    after 0.1 s: 0.47-0.53 N, with the estimate 0.021-0.040 N). The tangential items keep
    their bounds (RMS at most 5.1e-6 and 6.4e-6 m)."""
    ends, late_max = [], []
    for seed in range(5):
        res = panda_table(sensor=kdgc.ForceSensor(noise_std=NOISE, seed=seed),
                          friction=friction, normal=NORMAL)
        err = _true_force_error(res)
        ends.append(abs(err[-1]))
        late_max.append(np.abs(err[res.t >= res.t[-1] - 0.05 + 1e-12]).max())
        assert np.sqrt(np.mean(err[res.t >= 0.1] ** 2)) <= 0.06, seed
        tan = np.asarray(res.diagnostics["tangent_err"]).ravel()[res.t >= 0.1 - 1e-12]
        assert np.sqrt(np.mean(tan ** 2)) <= (1e-5 if friction == 0.0 else 2.5e-5), seed
    assert max(ends) <= 0.1 and max(late_max) <= 0.1, (ends, late_max)
    # without the estimate the same runs miss it (the noise passes K_F/(1 + K_F))
    raw = panda_table(sensor=kdgc.ForceSensor(noise_std=NOISE, seed=0), friction=friction)
    assert np.sqrt(np.mean(_true_force_error(raw)[raw.t >= 0.1] ** 2)) > 0.3


def test_perfect_sensing_keeps_the_acceptance(panda_table):
    """No noise: the table acceptance holds, the end force error stays within 2e-3 N of
    the sensor loop's (measured 7e-4 against 4e-4 N), the tangential error unchanged."""
    raw, est = panda_table(), panda_table(normal=NORMAL)
    assert all(a["passed"] for a in est.meta["acceptance"].values()), est.meta["acceptance"]
    assert abs(_true_force_error(est)[-1]) <= 2e-3
    a, b = est.meta["metrics"], raw.meta["metrics"]
    assert abs(a["y_err_max"] - b["y_err_max"]) <= 0.05 * b["y_err_max"]


def test_a_sensor_bias_is_still_the_sensors(panda_table):
    """The fusion trusts the sensor below the cutoff: with a 2 N bias the force at rest is
    the one the biased sensor reports, as with the sensor loop (the estimate cannot know
    the bias either). Both true end forces within 0.1 N of the 28 N the biased sensor
    reports, not the 30 N demanded (measured at 1.5 s: 27.93 N with the sensor loop, whose
    force integral is still settling from below after the 0 → 30 N ramp, 28.05 N with the
    estimate; 27.97 and 28.02 N at 2.5 s)."""
    bias = np.array([0.0, 0.0, -2.0])  # reads 2 N more pressing than applied
    runs = [panda_table(sensor=kdgc.ForceSensor(bias=bias), normal=n) for n in (None, NORMAL)]
    ends = [-r.f[-1, 2] for r in runs]
    assert all(abs(end - (30.0 - 2.0)) <= 0.1 for end in ends), ends


def _with_tip_mass(mass):
    """The Panda plant carrying ``mass`` [kg] at the tip that the controller's model
    (another load of the same URDF) does not know."""
    plant = _panda()
    fid = plant.tip_id
    jid = plant.model.frames[fid].parentJoint
    plant.model.inertias[jid] = plant.model.inertias[jid] + pin.Inertia(
        mass, plant.model.frames[fid].placement.translation, np.zeros((3, 3)))
    plant.data = plant.model.createData()
    return plant


def test_the_price_an_unmodelled_tip_mass():
    """The observer's error δm·(tip acceleration) enters the loop with the gain K_F = 10:
    0.1 kg unknown at the tip still runs (true force RMS after 0.1 s 0.16 N, the sensor loop
    0.05 N); 0.3 kg diverged within 30 ms before the estimate was kept within its band of
    the sensor (docs/conventions.md §2.14): it now runs with the estimate on the band, the
    force spoilt (0.62 N RMS), and runs with the sensor loop."""
    robot = _panda()
    for mass, rms in ((0.1, 0.3), (0.3, 1.0)):
        plant = _with_tip_mass(mass)
        ctrl, contact, q0, _ = validation.table_setup(robot, normal=NORMAL)
        res = kdgc.simulate(plant, ctrl, contact, q0=q0, duration=1.5)
        err = np.sqrt(np.mean(_true_force_error(res)[res.t >= 0.1] ** 2))
        assert err <= rms
        if mass == 0.3:
            assert err > 0.3  # (the price: worse than the sensor loop's below)
        raw, contact, q0, _ = validation.table_setup(robot)
        res = kdgc.simulate(plant, raw, contact, q0=q0, duration=1.5)
        assert np.sqrt(np.mean(_true_force_error(res)[res.t >= 0.1] ** 2)) <= 0.2


@pytest.mark.parametrize(("name", "cutoff"), [("panda-table", 1.0), ("paper-hybrid", 2.0),
                                              ("panda-table", 0.0)])
def test_a_sweep_sets_the_cutoff(name, cutoff):
    """``normal.cutoff`` [Hz] of the hybrid sweep tasks (0: the sensor loop, the default)."""
    from kdgc.sweep import tasks

    task = tasks.builtin(name)
    assert task.defaults["normal.cutoff"] == 0.0
    setup = tasks.build(task, {**task.defaults, "normal.cutoff": cutoff}, seed=0)
    got = setup.controller.normal
    assert (got is None) if cutoff == 0.0 else (got.cutoff == cutoff)
    assert "normal.cutoff" not in tasks.builtin("panda-table-impedance").defaults
