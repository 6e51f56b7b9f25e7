"""Robustness: singularities, contact loss, torque limits, noisy sensing, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import kdgc
from kdgc.experiments import compute_metrics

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


# ------------------------------------------------------------- singularities
def _to_stretch(robot, mode):
    # the target (0.55, -0.55) m lies beyond the reach 0.75 m: the arm stretches out
    return kdgc.HybridController(robot, None, position=kdgc.Quintic([0.4, -0.4], [0.55, -0.55],
                                                                    1.0),
                                 null=None, singularity=mode)


TAU_BOUND_DAMPED = 800.0  # [N m], measured peak 706 N m (URDF effort limit 1000 N m)


def test_damped_policy_keeps_tau_bounded_at_the_stretched_singularity(planar3):
    res = kdgc.simulate(planar3, _to_stretch(planar3, "damped"), None, duration=1.5)
    D = res.diagnostics
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.tau))
    assert np.abs(res.tau).max() < TAU_BOUND_DAMPED
    assert np.linalg.norm(res.p, axis=1).max() == pytest.approx(0.75, abs=1e-5)  # stretched
    assert D["damped"].max() == 1.0 and D["damping"].max() > 0.0
    assert D["cond_J"].max() > 1e3  # it really got close to the singularity
    assert D["damped"][0] == 0.0  # exact law away from it


def test_default_policy_raises_with_sigma_min(planar3):
    with pytest.raises(kdgc.SingularConfiguration, match=r"sigma_min = [0-9.e+-]+") as info:
        kdgc.simulate(planar3, _to_stretch(planar3, "raise"), None, duration=1.5)
    assert info.value.sigma_min / info.value.sigma_max < 1e-2
    assert "singularity='damped'" in str(info.value)


def test_singularity_policy_validation():
    with pytest.raises(kdgc.ConfigurationError, match="raise, damped"):
        kdgc.SingularityPolicy(mode="ignore")
    with pytest.raises(kdgc.ConfigurationError, match="blend"):
        kdgc.DampedLeastSquares(blend=1.5)


def test_damping_matches_the_exact_pseudo_inverse_away_from_singularities(planar3):
    s = planar3.compute(planar3.q0, np.zeros(3))
    exact = kdgc.decompose(s)
    damped = kdgc.decompose(s.J, s.Jdot, damping=kdgc.DampedLeastSquares())
    assert damped.damping == 0.0
    np.testing.assert_allclose(damped.J_pinv, exact.J_pinv, atol=1e-14)


def test_damped_pseudo_inverse_is_bounded():
    J = np.array([[1.0, 0.0, 0.0], [0.0, 1e-9, 0.0]])
    pol = kdgc.DampedLeastSquares(blend=0.05, max_factor=0.2)
    js = kdgc.decompose(J, np.zeros_like(J), damping=pol)
    assert js.damping == pytest.approx(0.2, rel=1e-6)
    assert np.linalg.norm(js.J_pinv, 2) <= 1.0 / (2 * js.damping) + 1e-12
    with pytest.raises(kdgc.SingularConfiguration):
        kdgc.decompose(J)


# ------------------------------------------------------- contact loss, re-contact
APPROACH = 0.05  # [m/s]
RECONTACT_PEAK_BOUND = 100.0  # [N]; measured 82.5 N against f_d = 50 N


@pytest.fixture(scope="module")
def wall_removed(planar3):
    """Wall at 0.4 m removed at t = 0.5 s; another wall at 0.42 m appears at t = 0.6 s."""
    c1 = kdgc.SpringDamperContact(WALL, 1e5, 100.0, active=lambda t: t < 0.5)
    c2 = kdgc.SpringDamperContact(kdgc.Plane([0.42, 0.0], [1.0, 0.0]), 1e5, 100.0,
                                  active=lambda t: t >= 0.6)
    ctrl = _paper_hybrid(planar3, contact_loss=kdgc.ContactLoss(approach_speed=APPROACH))
    with pytest.warns(kdgc.KdgcWarning, match="contact"):  # the run says it lost the contact
        res = kdgc.simulate(planar3, ctrl, kdgc.Contacts(c1, c2), duration=1.5)
    assert "contact_lost" in res.report().flags
    return res


@pytest.mark.slow
def test_contact_loss_bounds_the_approach_speed(wall_removed):
    res = wall_removed
    t, D = res.t, res.diagnostics
    free = (t > 0.5) & (res.f[:, 0] == 0.0)
    assert free.sum() > 100  # it flew free for a while
    assert D["in_contact"][free].max() == 0.0
    t_back = t[(t > 0.6) & (res.f[:, 0] > 0.0)][0]  # first touch of the new wall
    flight = (t > 0.5) & (t < t_back)
    assert D["rdot_F"][flight].max() < APPROACH  # speed along E_F stays below v_app
    assert res.p[t > 0.5, 0].max() < 0.42 + 0.002  # never runs far through the new wall
    assert np.all(np.isfinite(res.tau))


@pytest.mark.slow
def test_recontact_peak_force_is_bounded(wall_removed):
    res = wall_removed
    t = res.t
    back = t >= 0.6
    assert res.f[back, 0].max() > 40.0  # it did touch the new wall
    assert res.f[back, 0].max() < RECONTACT_PEAK_BOUND
    assert res.f[-1, 0] == pytest.approx(50.0, abs=0.1)  # force loop resumed, no wind-up


@pytest.mark.slow
def test_without_contact_loss_policy_the_arm_flies_off(planar3):
    c1 = kdgc.SpringDamperContact(WALL, 1e5, 100.0, active=lambda t: t < 0.5)
    ctrl = _paper_hybrid(planar3)
    try:
        res = kdgc.simulate(planar3, ctrl, c1, duration=0.7)
    except kdgc.SimulationDiverged:
        return
    assert res.diagnostics["rdot_F"][res.t > 0.5].max() > 10 * APPROACH


def test_contact_loss_validation():
    with pytest.raises(kdgc.ConfigurationError, match="approach_speed"):
        kdgc.ContactLoss(approach_speed=0.0)


# -------------------------------------------------------------- torque limits
@pytest.mark.slow
def test_torque_saturation_reported():
    robot = kdgc.load_robot("panda", load_visuals=False)
    s = robot.compute(robot.q0, np.zeros(7))
    table = kdgc.Plane(s.p, [0.0, 0.0, -1.0])
    # kappa = 100: the initial null error times K_n exceeds joint 2's effort limit
    # (docs/conventions.md §4)
    ctrl = kdgc.HybridController(robot, table, position=kdgc.Quintic(s.p, s.p + [0, 0.2, 0], 1),
                                 force=kdgc.LSPB([10.0], [30.0], 1.0, 0.2),
                                 null=kdgc.Manipulability(100.0), torque_limit="urdf")
    res = kdgc.simulate(robot, ctrl, kdgc.SpringDamperContact(table), duration=0.2)
    lim = robot.effort_limit
    assert np.all(np.abs(res.tau) <= lim + 1e-12)
    D = res.diagnostics
    assert D["saturated"][0] >= 1 and D["tau_cmd_max"][0] > lim.min()
    m = compute_metrics(res, effort_limit=lim)
    assert 0.0 < m["saturated_fraction"] < 0.5
    assert max(m["tau_limit_ratio"]) <= 1.0 + 1e-12


def test_torque_limit_validation(planar3):
    with pytest.raises(kdgc.ConfigurationError, match="torque limits"):
        _paper_hybrid(planar3, torque_limit=[-1.0, 1.0, 1.0])
    with pytest.raises(kdgc.ConfigurationError, match="'urdf'"):
        _paper_hybrid(planar3, torque_limit="max")


# ------------------------------------------------------------------- sensing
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


# --------------------------------------------------------------- property tests
@pytest.fixture(scope="module")
def arms():
    return {"planar3": kdgc.load_robot("planar3", load_visuals=False),
            "panda": kdgc.load_robot("panda", load_visuals=False),
            "panda_pose": kdgc.load_robot("panda", task="pose", load_visuals=False)}


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(["planar3", "panda", "panda_pose"]),
       seed=st.integers(0, 2**31 - 1), scale=st.sampled_from([0.0, 1e-6, 0.3, 1.0, 3.0]))
def test_decomposition_identities_or_singular_error(arms, name, seed, scale):
    robot = arms[name]
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, robot.nq) * scale
    v = rng.normal(size=robot.nv)
    s = robot.compute(q, v)
    try:
        js = kdgc.decompose(s, tol=1e-6)
    except kdgc.SingularConfiguration as exc:
        assert exc.sigma_min < 1e-6 * exc.sigma_max
        return
    js.check(tol=1e-9)
    assert np.all(np.isfinite(js.J_pinv)) and np.all(np.isfinite(js.Ndot))


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), scale=st.sampled_from([0.0, 0.3, 1.0]),
       mode=st.sampled_from(["raise", "damped"]))
def test_controller_never_returns_nan(arms, seed, scale, mode):
    robot = arms["panda"]
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, robot.nq) * scale
    s = robot.compute(q, np.zeros(robot.nv))
    ctrl = kdgc.HybridController(robot, None, position=kdgc.ConstantReference(s.p),
                                 null=kdgc.Manipulability(10.0), singularity=mode)
    try:
        tau = ctrl(0.0, q, rng.normal(size=7), np.zeros(3))
    except kdgc.SingularConfiguration:
        assert mode == "raise"
        return
    assert np.all(np.isfinite(tau))


# ------------------------------------------------------------- long periodic run
@pytest.mark.slow
def test_panda_10s_periodic_run_does_not_drift():
    robot = kdgc.load_robot("panda", load_visuals=False)
    s = robot.compute(robot.q0, np.zeros(7))
    p0 = s.p.copy()
    table = kdgc.Plane(p0, [0.0, 0.0, -1.0])
    period, amp = 2.0, 0.1
    w = 2 * np.pi / period

    def wave(t):  # starts at rest: y = amp (1 - cos w t) / 2
        c, sn = np.cos(w * t), np.sin(w * t)
        return (p0 + [0.0, amp * (1 - c) / 2, 0.0], np.array([0.0, amp * w * sn / 2, 0.0]),
                np.array([0.0, amp * w * w * c / 2, 0.0]))

    ctrl = kdgc.HybridController(robot, table, position=wave, force=kdgc.ConstantReference([20.0]),
                                 null=kdgc.Manipulability(10.0))
    res = kdgc.simulate(robot, ctrl, kdgc.SpringDamperContact(table), duration=10.0)
    t, D = res.t, res.diagnostics
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.tau))
    cycles = [(t >= k * period) & (t < (k + 1) * period) for k in range(1, 5)]
    null_max = [D["null_err"][c].max() for c in cycles]
    assert max(null_max) < 5e-4 and null_max[-1] <= 1.5 * null_max[0] + 1e-6
    # energy at the same phase of each cycle (the start of cycles 1..5): the null motion
    # still climbs toward maximal manipulability, so it settles geometrically, never drifts
    idx = [int(round(k * period / res.dt)) for k in range(1, 6)]
    dE = np.abs(np.diff(res.energy[idx]))
    assert np.all(np.diff(dE) < 0) and dE[-1] < 0.02 and dE[-1] < 0.1 * dE[0]
    err = np.abs(D["f_F"][:, 0] - 20.0)
    assert err[t >= 1.0].max() < 0.05
    assert D["tangent_err"][t >= 0.05].max() < 3e-5
