"""Robustness: random states near and at singularities (property tests) and a long periodic
run. (Singularities, contact loss and torque limits in closed loop: tests/test_policies.py;
noisy, late sensing: tests/test_sensing.py.)"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import kdgc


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
