"""The hybrid law's tangential force estimate (``HybridController(tangential_filter=...)``,
docs/conventions.md §2.12): a first-order low-pass on the E_P components of the measured
force, kept in world/task axes and re-projected on the current E_P, with the force loop
(E_F) untouched.

* where the tangential force is zero (frictionless, no noise) it changes nothing, bit
  for bit: the paper's wall and the Panda table with the estimate on equal the runs
  with it off;
* it is the recursion f̂_P,k = E_PE_Pᵀ(α f̂_P,k−1 + (1 − α) f_k), and τ differs from the
  paper's law by Jᵀ(f̂_P − E_PE_Pᵀf) only, on both step implementations;
* on a curved surface the estimate stays in the current tangent space;
* the measured trade-off that keeps it off by default (``TANGENTIAL_FILTER``): little
  noise removed, the friction compensation lagging.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

import kdgc
import kdgc.experiments.paper as paper
import kdgc.experiments.validation as validation
from kdgc.controllers import TANGENTIAL_FILTER

WALL = kdgc.Plane([0.4, 0.0], [1.0, 0.0])


def _with_cutoff(monkeypatch, cutoff):
    """Build the experiments' hybrid controllers with this tangential filter."""
    ctrl = functools.partial(kdgc.HybridController, tangential_filter=cutoff)
    monkeypatch.setattr(paper, "HybridController", ctrl)
    monkeypatch.setattr(validation, "HybridController", ctrl)


def _late(res, t0=0.1):
    """tangent_err [m] after t0 [s]."""
    return np.asarray(res.diagnostics["tangent_err"]).ravel()[res.t >= t0 - 1e-12]


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def _assert_identical(a, b):
    for key in ("t", "q", "v", "tau", "p", "pdot", "f"):
        assert np.array_equal(getattr(a, key), getattr(b, key)), key
    assert a.diagnostics.keys() == b.diagnostics.keys()
    for key in a.diagnostics:
        assert np.array_equal(np.asarray(a.diagnostics[key]), np.asarray(b.diagnostics[key])), key


def test_default_is_documented():
    robot = kdgc.load_robot("planar3", load_visuals=False)
    ctrl = kdgc.HybridController(robot, WALL, position=kdgc.Constant([0.4, 0.0]))
    assert TANGENTIAL_FILTER is None and ctrl.tangential_filter is None
    assert ctrl.f_tangential is None


@pytest.mark.parametrize("run", ["paper_wall", "panda_table"])
def test_frictionless_runs_are_unchanged_bit_for_bit(monkeypatch, run):
    """The estimate on (5 Hz) against off: the same run, to the last bit, where the
    tangential force is zero."""
    def go():
        return paper.paper_wall("hybrid") if run == "paper_wall" else validation.panda_table()

    _with_cutoff(monkeypatch, None)
    off = go()
    _with_cutoff(monkeypatch, 5.0)
    on = go()
    _assert_identical(on, off)
    assert on.meta["metrics"] == off.meta["metrics"]


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_estimate_is_a_low_pass_on_E_P_only(backend):
    """f̂_P follows the recursion, and τ(on) − τ(off) = Jᵀ(f̂_P − E_PE_Pᵀf): the force
    loop (E_F), its integral and everything else are those of the paper's law."""
    robot = kdgc.load_robot("planar3", load_visuals=False)
    kw = dict(position=kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0),
              force=kdgc.LSPB([10.0], [50.0], 1.0, 0.2), null=kdgc.Manipulability(100.0),
              backend=backend)
    on = kdgc.HybridController(robot, WALL, tangential_filter=10.0, **kw)
    off = kdgc.HybridController(robot, WALL, tangential_filter=None, **kw)
    alpha = np.exp(-2 * np.pi * 10.0 * 1e-3)
    assert on.tangential_filter.alpha == alpha
    rng = np.random.default_rng(3)
    est = None
    for k in range(20):
        q = robot.q0 + 0.05 * rng.normal(size=3)
        v = rng.normal(size=3)
        f = np.array([20.0 + rng.normal(), 3.0 * rng.normal()])
        t_on, t_off = on(1e-3 * k, q, v, f), off(1e-3 * k, q, v, f)
        f_P = np.array([0.0, f[1]])  # the wall's E_P is ±y
        est = f_P if est is None else np.array([0.0, alpha * est[1] + (1 - alpha) * f[1]])
        np.testing.assert_allclose(on.f_tangential, est, rtol=1e-14, atol=1e-14)
        J = robot.compute(q, v).J
        np.testing.assert_allclose(t_on - t_off, J.T @ (est - f_P), rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(on.z_F, off.z_F)
        np.testing.assert_array_equal(on.z_P, off.z_P)
        assert on.diagnostics["f_F"] == off.diagnostics["f_F"]
    on.reset()
    assert on.f_tangential is None


def test_estimate_is_reprojected_on_a_curved_surface():
    """On a ball E_P rotates with the tip: the estimate is the recursion re-projected on
    the current E_P, so it has no component along the current normal (both steps)."""
    robot = kdgc.load_robot("panda", task="position", load_visuals=False)
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    ball = kdgc.Sphere(s0.p + [0.0, 0.0, -0.3], 0.3)
    kw = dict(position=kdgc.Quintic(s0.p, s0.p + [0.0, 0.05, 0.0], 1.0),
              force=kdgc.Constant([10.0]), null=kdgc.Manipulability(5.0),
              tangential_filter=5.0)
    ctrls = [kdgc.HybridController(robot, ball, backend=b, **kw) for b in ("numpy", "numba")]
    alpha = ctrls[0].tangential_filter.alpha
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
            np.testing.assert_allclose(c.f_tangential, est, rtol=1e-10, atol=1e-12)
            assert abs(ts.E_F[:, 0] @ c.f_tangential) < 1e-12


def test_friction_is_rejected_without_the_estimate():
    """The default (estimate off) with friction μ = 0.3 and no noise: the measured
    tangential force is fed through, so friction is rejected (measured: paper wall
    tangent_err max 2.0e-5 m after 0.1 s, f_err_end 1.5e-3 N; Panda table RMS 2.0e-5 m,
    max 5.4e-5 m at t = 1.11 s, after the stop, f_err_end 4.8e-4 N)."""
    wall = paper.paper_wall("hybrid", friction=0.3)
    assert _late(wall).max() <= 5e-5 and wall.meta["metrics"]["f_err_end"] <= 0.01
    table = validation.panda_table(task="position", friction=0.3)
    assert _rms(_late(table)) <= 5e-5 and _late(table).max() <= 6e-5
    assert table.meta["metrics"]["f_err_end"] <= 0.01


def test_low_pass_trade_off_as_measured(monkeypatch):
    """Why the estimate is off by default: on the Panda table with ForceSensor(0.5 N),
    5 Hz removes little of the noise that moves the tip (it lies below the motion loop's
    ~3 Hz corner, which a low-pass passes) while, with friction μ = 0.3 and no noise,
    the lag of its friction compensation multiplies the tangential error (docs/
    conventions.md §2.12; measured 5.7e-5 -> 4.7e-5 m and 2.0e-5 -> 3.6e-4 m RMS)."""
    def runs():
        noisy = validation.panda_table(sensor=kdgc.ForceSensor(noise_std=0.5, seed=1))
        friction = validation.panda_table(friction=0.3)
        return _rms(_late(noisy)), _rms(_late(friction))

    _with_cutoff(monkeypatch, None)
    noise_off, friction_off = runs()
    _with_cutoff(monkeypatch, 5.0)
    noise_on, friction_on = runs()
    assert noise_on < noise_off < 1.5 * noise_on  # some noise removed, not much
    assert friction_on > 10 * friction_off        # the lag costs more than that
