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
    RING_BOUNCE,
    RING_BOUNCE_TIME,
    RING_FAST,
    RING_FLOOR,
    RING_FORCE_MIN,
    RING_RATIO,
    RING_SLOW,
    RING_TIME,
    growth_rate,
)
from kdgc.experiments.paper import paper_setup


def _packed(dt):
    """The monitor's constants as the step packs them (kdgc.control.step)."""
    P = np.zeros(L.NF_SCALAR)
    P[L.F_RING_FAST], P[L.F_RING_SLOW] = np.exp(-dt / RING_FAST), np.exp(-dt / RING_SLOW)
    P[L.F_RING_RATIO], P[L.F_RING_FLOOR] = RING_RATIO, RING_FLOOR
    P[L.F_RING_STEPS] = round(RING_TIME / dt)
    P[L.F_RING_BOUNCE], P[L.F_RING_FORCE_MIN] = RING_BOUNCE, RING_FORCE_MIN
    P[L.F_RING_BOUNCE_STEPS] = round(RING_BOUNCE_TIME / dt)
    return P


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
    assert ringing.max() == 1.0 and res.t[-1] - first >= 0.1  # (measured 0.444 vs 0.557 s)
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
    P, state = _packed(dt), np.zeros(L.ring_size(1))
    est = []
    for k in range(3000):
        t = k * dt
        eps = np.array([np.exp(sigma * (t - 1.5)) * np.sin(2 * np.pi * 30.0 * t)])
        state, ringing, g = ringing_monitor(P, state, eps, np.array([10.0]), True)
        est.append(g)
    late = np.mean(est[2500:])
    expected = max(sigma, -1.0 / (2.0 * RING_SLOW))
    assert late == pytest.approx(expected, rel=0.25, abs=1.0)
    assert (ringing == L.RING_GROWTH) == (sigma >= 8.0)


def test_growth_rate_inverts_the_averages_ratio():
    for sigma in (-5.0, 0.0, 3.0, 12.0):
        ratio = (1 + 2 * sigma * RING_SLOW) / (1 + 2 * sigma * RING_FAST)
        assert growth_rate(ratio) == pytest.approx(sigma, abs=1e-9)


def test_an_oscillation_beyond_the_demanded_force_is_a_bouncing_contact():
    """ε alternating at the sampling frequency's Nyquist, ±A about f_d = 10 N (its increment
    2A every period): beyond A = RING_BOUNCE/2 f_d = 15 N (the force would go below zero) the
    bounce test fires after RING_BOUNCE_TIME, below it nothing does (a steady oscillation:
    no growth either); a demand below RING_FORCE_MIN counts as that."""
    dt = 1e-3
    P = _packed(dt)
    for A, f_d, fires in ((16.0, 10.0, True), (14.0, 10.0, False), (1.6, 0.2, True),
                          (1.4, 0.2, False)):
        state, first = np.zeros(L.ring_size(1)), None
        for k in range(500):
            state, fired, _ = ringing_monitor(P, state, np.array([A * (-1.0) ** k]),
                                              np.array([f_d]), True)
            if fired and first is None:
                first = (k, fired)
        assert (first is not None) == fires, (A, f_d)
        if fires:  # the running mean of the first increments, then RING_BOUNCE_TIME of it
            assert first == (round(RING_BOUNCE_TIME / dt), L.RING_BOUNCED)


def _table_task(robot, K_F, stiffness):
    """The stability grid's task (benchmarks/stability_grid.py): a plane at the start tip,
    10 N ramped over 0.2 s, a 0.1 m slide."""
    s = robot.compute(robot.q0, np.zeros(robot.nv))
    surface = kdgc.Plane(s.p, [0.0, 0.0, -1.0])
    ctrl = kdgc.HybridController(robot, surface, kdgc.HybridGains(K_F=K_F, I_F=K_F),
                                 position=kdgc.Quintic(s.p, s.p + [0.0, 0.1, 0.0], 1.0),
                                 force=kdgc.LSPB([0.0], [10.0], 0.2, 0.05),
                                 null=kdgc.Manipulability(10.0), singularity="damped")
    return ctrl, kdgc.SpringDamperContact(surface, stiffness=stiffness, damping=100.0)


def test_a_bouncing_contact_is_flagged_long_before_it_diverges():
    """The Panda at K_F = 10 on 1e6 N/m (one of the stability grid's diverging runs): the
    loop throws the tip off the surface within milliseconds and it bounces until the state
    is non-finite at 0.94 s; the bounce test warns at 0.065 s."""
    robot = kdgc.load_robot("panda", task="position", load_visuals=False)
    ctrl, contact = _table_task(robot, 10.0, 1e6)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(kdgc.SimulationDiverged) as err:
            kdgc.simulate(robot, ctrl, contact, duration=2.0)
    res = err.value.result
    first = res.t[np.argmax(res.diagnostics["ringing"] > 0.5)]
    assert res.diagnostics["ringing"].max() == 1.0 and res.t[-1] - first >= 0.5
    messages = [str(w.message) for w in caught if "rings with a growing amplitude" in
                str(w.message)]
    assert len(messages) == 1 and "the contact bounces" in messages[0]


class _Stepped:
    """The paper's force reference, set to ``to`` [N] from t = ``at`` [s] on."""

    def __init__(self, at, to):
        self.ref, self.at, self.to = kdgc.LSPB([10.0, 0.0], [50.0, 0.0], 1.0, 0.2), at, to

    def __call__(self, t):
        f, fd, fdd = self.ref(t)
        if t >= self.at - 1e-9:
            return np.array([self.to(f[0]), 0.0]), np.zeros(2), np.zeros(2)
        return f, fd, fdd


@pytest.mark.parametrize("at, to", [(0.5, lambda f: f + 20.0), (0.5, lambda f: f - 20.0),
                                    (1.2, lambda f: 0.0)])
def test_a_step_of_the_demanded_force_is_not_flagged(at, to):
    """The paper's run with f_d stepped by ±20 N at 0.5 s, or released to 0 at 1.2 s (the
    tip lifts off): the force rings at ζ ≈ 0.08 after the step and settles. The power of
    the force error's increment jumps and then decays; a monitor whose short average is
    above 1.5 times the long one for 0.1 s in a row fired there 0.1 s after the step."""
    robot, _, contact = paper_setup("hybrid")
    ctrl = kdgc.HybridController(robot, contact.surface, kdgc.HybridGains(),
                                 position=kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0),
                                 force=_Stepped(at, to), null=kdgc.Manipulability(100.0))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = kdgc.simulate(robot, ctrl, contact, duration=1.5)
    assert res.diagnostics["ringing"].max() == 0.0
    assert not [w for w in caught if "rings with a growing amplitude" in str(w.message)]


def test_sensor_noise_is_not_flagged(panda_table):
    """The Panda table with ForceSensor(noise_std=0.5 N): no warning, no ringing."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = panda_table(sensor=kdgc.ForceSensor(noise_std=0.5, seed=0))
    assert res.diagnostics["ringing"].max() == 0.0
    assert not [w for w in caught if "rings with a growing amplitude" in str(w.message)]
