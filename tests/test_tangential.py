"""The hybrid law's tangential force estimate (``HybridController(tangential=...)``,
docs/conventions.md §2.12): by default (``TANGENTIAL``) a model-based observer of the
force the robot applies, predicted half a period ahead and fused with the force sensor
below 0.02 Hz; ``TangentialEstimate(f_c, observer=False)`` the low-pass on the sensor
alone; ``tangential=None`` the paper's raw feed-through E_PE_Pᵀf. The force loop (E_F)
is untouched in all three.

* the estimate is the documented recursion on both step implementations, and τ differs
  from the paper's law by Jᵀ(f̂_P − E_PE_Pᵀf) only;
* the fallback: the sensor alone on the first call and on calls not one period apart;
* on a curved surface the estimate stays in the current tangent space;
* the acceptance of the default, measured on the Panda table slide and the paper's wall:
  sensor noise, friction, the frictionless runs against the raw law;
* the low-pass alone: the measured trade-off that keeps it from being the default.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

import kdgc
import kdgc.experiments.paper as paper
import kdgc.experiments.validation as validation
from kdgc.control.controllers import TANGENTIAL
from kdgc.control.laws import friction_cone

WALL = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
LOW_PASS_5HZ = kdgc.TangentialEstimate(cutoff=5.0, observer=False)


def _with(monkeypatch, tangential):
    """Build the experiments' hybrid controllers with this tangential estimate."""
    ctrl = functools.partial(kdgc.HybridController, tangential=tangential)
    monkeypatch.setattr(paper, "HybridController", ctrl)
    monkeypatch.setattr(validation, "HybridController", ctrl)


def _late(res, t0=0.1):
    """tangent_err [m] after t0 [s]."""
    return np.asarray(res.diagnostics["tangent_err"]).ravel()[res.t >= t0 - 1e-12]


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def _end_force_error(res, window=0.05):
    """The end force error [N], robust to sensor noise: |mean over the last ``window`` s of
    (true normal force − reference)|. res.f is the TRUE force (the robot applies, task
    coordinates), the table's normal is −z; diagnostics["f_F_d"] is the reference. (The
    metric "f_err_end" is one sample of the error; with a noisy sensor the true force
    itself ripples by ~0.4 N in the last 0.05 s, driven by the noise through the force
    loop K_F(f_d − f_meas), which the tangential estimate does not touch; the normal
    estimate, kdgc.NormalEstimate, does: tests/test_normal_estimate.py.)"""
    f_true = -res.f[:, 2]
    late = res.t >= res.t[-1] - window + 1e-12
    return abs(float(np.mean(f_true[late] - np.asarray(res.diagnostics["f_F_d"]).ravel()[late])))


def _planar(backend, tangential, **kw):
    robot = kdgc.load_robot("planar3", load_visuals=False)
    base = dict(position=kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0),
                force=kdgc.LSPB([10.0], [50.0], 1.0, 0.2), null=kdgc.Manipulability(100.0),
                backend=backend, tangential=tangential)
    base.update(kw)
    return robot, kdgc.HybridController(robot, WALL, **base)


# ------------------------------------------------------------------ the settings
def test_default_is_documented():
    robot = kdgc.load_robot("planar3", load_visuals=False)
    ctrl = kdgc.HybridController(robot, WALL, position=kdgc.ConstantReference([0.4, 0.0]))
    assert TANGENTIAL == kdgc.TangentialEstimate(cutoff=0.02, observer=True)
    assert kdgc.TangentialEstimate() == TANGENTIAL and ctrl.tangential is TANGENTIAL
    assert ctrl.f_tangential is None
    raw = kdgc.HybridController(robot, WALL, position=kdgc.ConstantReference([0.4, 0.0]),
                                tangential=None)
    raw(0.0, robot.q0, np.zeros(3), np.array([5.0, 1.0]))
    assert raw.tangential is None and raw.f_tangential is None


def test_bad_settings_say_how_to_fix():
    for bad in (-1.0, 0.0, np.nan, np.inf, "5", [5.0], True, None):
        with pytest.raises(kdgc.ConfigurationError, match="TangentialEstimate.cutoff"):
            kdgc.TangentialEstimate(cutoff=bad)
    for bad in (1, "yes", None):
        with pytest.raises(kdgc.ConfigurationError, match="observer must be True"):
            kdgc.TangentialEstimate(observer=bad)
    robot = kdgc.load_robot("planar3", load_visuals=False)
    ref = kdgc.ConstantReference([0.4, 0.0])
    with pytest.raises(kdgc.ConfigurationError, match=r"TangentialEstimate\(cutoff=5.0, "
                                                      r"observer=False\)"):
        kdgc.HybridController(robot, WALL, position=ref, tangential=5.0)
    for bad in ("observer", True, kdgc.ContactLoss()):
        with pytest.raises(kdgc.ConfigurationError, match="tangential must be"):
            kdgc.HybridController(robot, WALL, position=ref, tangential=bad)
    with pytest.raises(kdgc.ConfigurationError, match=r"\(0, 50\]"):  # Nyquist of dt
        kdgc.HybridController(robot, WALL, position=ref, dt=1e-2,
                              tangential=kdgc.TangentialEstimate(60.0))
    with pytest.raises(kdgc.ConfigurationError, match="fixed at construction"):
        kdgc.HybridController(robot, WALL, position=ref).tangential = None
    with pytest.raises(TypeError):  # the impedance law has no tangential feed-through
        kdgc.ImpedanceController(robot, WALL, position=ref, tangential=TANGENTIAL)


# ------------------------------------------------------------------ the recursion
@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_observer_is_the_documented_recursion(backend):
    """Calls one period apart: f̂_P = E_PE_Pᵀ(f_pr + s) with f_obs = J⁺ᵀ(τ_prev − h̄ −
    M̄Δv/Δt), f_pr = 2f_obs,k − f_obs,k−1 and s the low-pass of f − f_pr; the sensor alone
    on the first call and after a gap (Δt = 3 dt); τ(on) − τ(raw) = Jᵀ(f̂_P − E_PE_Pᵀf):
    the force loop (E_F), its integral and everything else are the paper's law."""
    robot, on = _planar(backend, TANGENTIAL)
    _, off = _planar(backend, None)
    alpha = TANGENTIAL.alpha(1e-3)
    assert alpha == np.exp(-2 * np.pi * 0.02 * 1e-3)
    rng = np.random.default_rng(3)
    prev = f_obs_prev = None
    s = np.zeros(2)
    P = np.diag([0.0, 1.0])  # the wall's E_P is ±y
    times = [1e-3 * k for k in range(12)] + [0.014 + 1e-3 * k for k in range(6)]
    for t in times:
        q = robot.q0 + 0.05 * rng.normal(size=3)
        v = rng.normal(size=3)
        f = np.array([20.0 + rng.normal(), 3.0 * rng.normal()])
        snap = robot.compute(q, v)
        M, h, J = snap.M.copy(), snap.h.copy(), snap.J.copy()
        t_on, t_off = on(t, q, v, f), off(t, q, v, f)
        if prev is not None and abs(t - prev["t"] - 1e-3) < 1e-9:
            r = prev["tau"] - 0.5 * (h + prev["h"]) - 0.5 * (M + prev["M"]) @ (v - prev["v"]) / (
                t - prev["t"])
            f_obs = np.linalg.solve(J @ J.T, J @ r)  # J⁺ᵀr, J⁺ = Jᵀ(JJᵀ)⁻¹
            f_pr = f_obs if f_obs_prev is None else 2 * f_obs - f_obs_prev
            s = P @ (alpha * s + (1 - alpha) * (f - f_pr))
            est, f_obs_prev = P @ f_pr + s, f_obs
        else:  # the first call and the one after the gap: the sensor alone
            est, f_obs_prev = P @ f, None
        # inside the friction cone of the measured normal force (docs/conventions.md §2.14)
        est = friction_cone(est, np.array([[1.0], [0.0]]), f, TANGENTIAL.mu_max,
                            TANGENTIAL.radius, 2)
        np.testing.assert_allclose(on.f_tangential, est, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(t_on - t_off, J.T @ (est - P @ f), rtol=1e-8, atol=1e-8)
        np.testing.assert_array_equal(on.z_F, off.z_F)
        np.testing.assert_array_equal(on.z_P, off.z_P)
        assert on.diagnostics["f_F"] == off.diagnostics["f_F"]
        prev = dict(t=t, tau=t_on, M=M, h=h, v=v)
    assert np.abs(t_on).max() > 0 and not np.array_equal(t_on, t_off)
    on.reset()
    assert on.f_tangential is None and not on._buf.obs.any()


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_observer_uses_the_saturated_torque(backend):
    """τ_prev is the torque the controller returned (after saturation): with a tight
    limit the estimate is that of the clipped torque."""
    robot, ctrl = _planar(backend, TANGENTIAL, torque_limit=5.0)
    v0, v1 = np.array([0.1, -0.2, 0.3]), np.array([0.12, -0.25, 0.31])
    tau0 = ctrl(0.0, robot.q0, v0, np.array([20.0, 1.0]))
    assert np.abs(tau0).max() == 5.0
    ctrl(1e-3, robot.q0, v1, np.array([20.0, 1.0]))
    s0, s1 = robot.compute(robot.q0, v0), robot.compute(robot.q0, v1)
    r = tau0 - 0.5 * (s0.h + s1.h) - s1.M @ (v1 - v0) / 1e-3
    f_obs = np.linalg.solve(s1.J @ s1.J.T, s1.J @ r)
    s = (1 - TANGENTIAL.alpha(1e-3)) * (1.0 - f_obs[1])
    est = friction_cone(np.array([0.0, f_obs[1] + s]), np.array([[1.0], [0.0]]),
                        np.array([20.0, 1.0]), TANGENTIAL.mu_max, TANGENTIAL.radius, 2)
    assert abs(f_obs[1] + s) > 20.0  # (outside the cone: scaled back onto μ_max·20 N)
    np.testing.assert_allclose(ctrl.f_tangential, est, rtol=1e-9)


@pytest.mark.filterwarnings("ignore:the arm does not move as commanded")  # random states
@pytest.mark.parametrize("observer", [True, False])
def test_estimate_is_reprojected_on_a_curved_surface(observer):
    """On a ball E_P rotates with the tip: the estimate stays in the current tangent
    space (no component along the current normal), the same on both steps; the low-pass
    alone is the recursion re-projected on the current E_P."""
    robot = kdgc.load_robot("panda", task="position", load_visuals=False)
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    ball = kdgc.Sphere(s0.p + [0.0, 0.0, -0.3], 0.3)
    tan = kdgc.TangentialEstimate(5.0, observer=observer)
    kw = dict(position=kdgc.Quintic(s0.p, s0.p + [0.0, 0.05, 0.0], 1.0),
              force=kdgc.ConstantReference([10.0]), null=kdgc.Manipulability(5.0), tangential=tan)
    ctrls = [kdgc.HybridController(robot, ball, backend=b, **kw) for b in ("numpy", "numba")]
    alpha = tan.alpha(1e-3)
    rng = np.random.default_rng(4)
    q = robot.q0.copy()
    est = None
    for k in range(30):
        q = q + 0.01 * rng.normal(size=robot.nv)  # the tip wanders: E_P turns
        v = 0.1 * rng.normal(size=robot.nv)
        f = np.array([4.0, -3.0, 12.0]) + rng.normal(size=3)
        taus = [c(1e-3 * k, q, v, f) for c in ctrls]
        np.testing.assert_allclose(taus[1], taus[0], rtol=1e-10,
                                   atol=1e-10 * np.abs(taus[0]).max())
        ts = kdgc.task_split(ball, robot.compute(q, v))
        P = ts.E_P @ ts.E_P.T
        est = P @ f if est is None else P @ (alpha * est + (1 - alpha) * f)
        for c in ctrls:
            if not observer:
                np.testing.assert_allclose(c.f_tangential, est, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(c.f_tangential, ctrls[0].f_tangential, rtol=1e-9,
                                       atol=1e-9 * np.abs(ctrls[0].f_tangential).max())
            assert abs(ts.E_F[:, 0] @ c.f_tangential) < 1e-9 * (
                1 + np.abs(c.f_tangential).max())


# ------------------------------------------------------------------ acceptance (measured)
@pytest.mark.parametrize("friction", [0.0, 0.3])
def test_sensor_noise_is_kept_out_of_the_motion(panda_table, friction):
    """Panda table slide, ForceSensor(noise_std=0.5 N), seeds 0-4, the default controller:
    tangential RMS after 0.1 s ≤ 1e-5 m frictionless and ≤ 2.5e-5 m with μ = 0.3 (measured:
    at most 6.0e-6 and 7.2e-6 m; the raw law 5.8e-5-8.1e-5 m). End force error
    (_end_force_error, the mean error over the last 0.05 s): ≤ 0.1 N on average over the
    seeds, ≤ 0.15 N each. Seed 2 exceeds 0.1 N (0.113 N at μ = 0, 0.132 N at μ = 0.3)
    as it does with the raw law (0.112, 0.126 N): the force loop (untouched by the
    tangential estimate) follows the noise below its bandwidth; the other seeds
    0.000-0.066 N. The issue's end force item is met by the normal estimate
    (tests/test_normal_estimate.py::test_sensor_noise_is_kept_out_of_the_force)."""
    errs = []
    for seed in range(5):
        res = panda_table(sensor=kdgc.ForceSensor(noise_std=0.5, seed=seed), friction=friction)
        assert _rms(_late(res)) <= (1e-5 if friction == 0.0 else 2.5e-5), seed
        errs.append(_end_force_error(res))
    assert max(errs) <= 0.15 and np.mean(errs) <= 0.1, errs


def test_friction_is_rejected(panda_table):
    """No noise, μ = 0.3, the default controller: tangential error max after 0.1 s ≤ 5e-5
    m and f_err_end ≤ 0.01 N on the paper's wall and the Panda table (measured: wall
    2.4e-5 m, table 1.15e-5 m; the raw law 2.0e-5 and 5.3e-5 m: its half-period delay
    at the stop, where friction acts like a stiff damper μN/v_s, the prediction removes)."""
    for tangential in (None, TANGENTIAL):  # the paper's law (paper_wall's) and the default
        wall = paper.paper_wall("hybrid", friction=0.3, tangential=tangential)
        assert _late(wall).max() <= 5e-5 and wall.meta["metrics"]["f_err_end"] <= 0.01
    table = panda_table(task="position", friction=0.3)
    assert _late(table).max() <= 5e-5 and table.meta["metrics"]["f_err_end"] <= 0.01


@pytest.mark.parametrize("run", ["paper_wall", "panda_table"])
def test_frictionless_runs_change_negligibly(monkeypatch, panda_table, run):
    """Frictionless, perfect sensing: the acceptance still passes and the metrics stay
    those of the raw law (y_err_max within 5 %, f_err_end within 1e-3 N). Not bit for bit:
    the observer's estimate of a zero tangential force is small, not zero."""
    def go(tangential):
        _with(monkeypatch, tangential)
        return (paper.paper_wall("hybrid", tangential=tangential) if run == "paper_wall"
                else panda_table())

    raw, obs = go(None), go(TANGENTIAL)
    assert obs.meta["metrics"] != raw.meta["metrics"]  # the observer did run
    assert all(a["passed"] for a in obs.meta["acceptance"].values())
    a, b = obs.meta["metrics"], raw.meta["metrics"]
    assert abs(a["y_err_max"] - b["y_err_max"]) <= 0.05 * b["y_err_max"]
    assert abs(a["f_err_end"] - b["f_err_end"]) <= 1e-3
    assert np.abs(obs.tau - raw.tau).max() <= 0.05  # [N m]


def test_low_pass_alone_trade_off_as_measured(monkeypatch, panda_table):
    """Why the low-pass on the sensor alone (observer=False) is not the default: on the
    Panda table with ForceSensor(0.5 N), 5 Hz removes little of the noise that moves the
    tip (it lies below the motion loop's ~3 Hz corner, which a low-pass passes) while,
    with friction μ = 0.3 and no noise, the lag of its friction compensation multiplies
    the tangential error (docs/conventions.md §2.12; measured 5.7e-5 -> 4.7e-5 m and
    2.0e-5 -> 3.6e-4 m RMS)."""
    def runs():
        noisy = panda_table(sensor=kdgc.ForceSensor(noise_std=0.5, seed=1))
        friction = panda_table(friction=0.3)
        return _rms(_late(noisy)), _rms(_late(friction))

    _with(monkeypatch, None)
    noise_off, friction_off = runs()
    _with(monkeypatch, LOW_PASS_5HZ)
    noise_on, friction_on = runs()
    assert noise_on < noise_off < 1.5 * noise_on  # some noise removed, not much
    assert friction_on > 10 * friction_off        # the lag costs more than that
