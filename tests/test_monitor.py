"""The force loop's ringing monitor (docs/stability.md, "Watching the force loop run"): a
growing oscillation of the force error is a KdgcWarning, a diagnostics flag and a
health-report flag before the run diverges, on both steps; a run that settles is none."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import kdgc
from kdgc.control import _layout as L
from kdgc.control.numpy_step import ringing_monitor
from kdgc.control.policies import (
    RING_FAST,
    RING_FLOOR,
    RING_RATIO,
    RING_SLOW,
    RING_TIME,
    growth_rate,
)
from kdgc.experiments.paper import paper_setup


def _diverging_run(backend="auto"):
    """The paper's arm with K_F = I_F = 90 against its wall: the force loop's mode grows
    and the run diverges at 0.557 s."""
    robot, ctrl, contact = paper_setup("hybrid", backend=backend,
                                       gains=kdgc.HybridGains(K_F=90.0, I_F=90.0))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(kdgc.SimulationDiverged) as err:
            kdgc.simulate(robot, ctrl, contact, duration=1.0)
    return err.value.result, [str(w.message) for w in caught]


@pytest.mark.parametrize("backend", ["numpy", "auto"])
def test_a_diverging_force_loop_is_flagged_before_it_diverges(backend):
    res, messages = _diverging_run(backend)
    ringing = res.diagnostics["ringing"]
    first = res.t[np.argmax(ringing > 0.5)]
    assert ringing.max() == 1.0 and res.t[-1] - first >= 0.015  # (measured 0.532 vs 0.557 s)
    assert sum("rings with a growing amplitude" in m for m in messages) == 1  # warned once
    assert res.diagnostics["force_growth"][res.t >= first].max() > 5.0  # [1/s]
    rep = res.report()
    assert "ringing_time" in rep.flags and rep.values["ringing_time"] > 0.0


def test_both_steps_flag_alike():
    """The two steps fed the same states (the numpy run's, as recorded: in closed loop the
    growing mode amplifies their rounding apart) ring at the same step with the same σ."""
    run, _ = _diverging_run("numpy")
    out = {}
    for backend in ("numpy", "auto"):
        robot, ctrl, _ = paper_setup("hybrid", backend=backend,
                                     gains=kdgc.HybridGains(K_F=90.0, I_F=90.0))
        rows = []
        for t, q, v, f in zip(run.t, run.q, run.v, run.f, strict=True):
            try:
                ctrl(float(t), q, v, f)
            except kdgc.KdgcError:
                break
            d = ctrl.diagnostics
            rows.append((float(d["ringing"]), float(d["force_growth"])))
        out[backend] = np.array(rows)
    n = min(len(out["numpy"]), len(out["auto"]))
    assert n > 500 and out["numpy"][:n, 0].max() == 1.0
    assert np.array_equal(out["numpy"][:n, 0], out["auto"][:n, 0])
    assert np.allclose(out["numpy"][:n, 1], out["auto"][:n, 1], rtol=1e-9, atol=1e-9)


def test_a_run_that_settles_is_not_flagged():
    robot, ctrl, contact = paper_setup("hybrid")  # rings at ζ ≈ 0.08, decaying
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = kdgc.simulate(robot, ctrl, contact, duration=1.5)
    assert res.diagnostics["ringing"].max() == 0.0
    assert res.report().values["ringing_time"] == 0.0


@pytest.mark.parametrize("sigma", [-20.0, 0.0, 8.0, 20.0])
def test_it_measures_the_growth_rate_of_an_oscillation(sigma):
    """ε = A e^{σt} sin(2π 30 t): the monitor's σ converges to the signal's (within 25 %,
    or 1 1/s of zero); a decay faster than 1/(2 RING_SLOW) reads as that bound (the long
    average then holds the past)."""
    dt = 1e-3
    P = np.zeros(L.NF_SCALAR)
    P[L.F_RING_FAST], P[L.F_RING_SLOW] = np.exp(-dt / RING_FAST), np.exp(-dt / RING_SLOW)
    P[L.F_RING_RATIO], P[L.F_RING_FLOOR] = RING_RATIO, RING_FLOOR
    P[L.F_RING_STEPS] = RING_TIME / dt
    state = np.zeros(L.ring_size(1))
    est = []
    for k in range(3000):
        t = k * dt
        eps = np.array([np.exp(sigma * (t - 1.5)) * np.sin(2 * np.pi * 30.0 * t)])
        state, ringing, g = ringing_monitor(P, state, eps, True)
        est.append(g)
    late = np.mean(est[2500:])
    expected = max(sigma, -1.0 / (2.0 * RING_SLOW))
    assert late == pytest.approx(expected, rel=0.25, abs=1.0)
    assert ringing == (sigma >= 8.0)


def test_growth_rate_inverts_the_averages_ratio():
    for sigma in (-5.0, 0.0, 3.0, 12.0):
        ratio = (1 + 2 * sigma * RING_SLOW) / (1 + 2 * sigma * RING_FAST)
        assert growth_rate(ratio) == pytest.approx(sigma, abs=1e-9)
