"""The hybrid law's force gains scheduled on the live effective mass m_F
(HybridGains.m_F0 > 0, docs/stability.md "Scheduling the force loop"): on both steps, the
m_F it reads, and a force loop that keeps its response whatever the arm's mass."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

import kdgc
from kdgc.control import stability as S
from kdgc.control.laws.hybrid import SCHEDULE_RANGE, scheduled

WALL = kdgc.Plane(point=[0.4, 0.0], normal=[1.0, 0.0])


def _heavier(c: float) -> kdgc.Robot:
    """The paper's arm with every link's mass and inertia times c (M(q) times c, so m_F
    times c)."""
    robot = kdgc.load_robot("planar3")
    for i in range(1, robot.model.njoints):
        Y = robot.model.inertias[i]
        robot.model.inertias[i] = pin.Inertia(Y.mass * c, Y.lever, Y.inertia * c)
    return robot


def _press(robot, gains, backend="auto", duration=0.4):
    """Hold the tip on the wall and step the force 0 → 10 N (a short LSPB): f(t) [N]."""
    q0 = robot.q0
    p0 = robot.compute(q0, np.zeros(robot.nv)).p
    ctrl = kdgc.HybridController(robot, WALL, gains, position=kdgc.ConstantReference(p0),
                                 force=kdgc.LSPB([0.0], [10.0], 0.02, 0.005), backend=backend)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = kdgc.simulate(robot, ctrl, kdgc.SpringDamperContact(WALL, 1e4, 10.0), q0=q0,
                            duration=duration)
    return res


def test_the_gains_follow_m_F_over_m_F0_within_the_bounds():
    K_F, I_F, D_v = scheduled(10.0, 10.0, 50.0, 2.0, [2.0, 4.0, 1e9, 0.0])
    assert np.allclose(K_F, [10.0, 21.0, 11.0 * SCHEDULE_RANGE - 1.0, 11.0 / SCHEDULE_RANGE - 1.0])
    assert np.allclose(I_F, [10.0, 20.0, 10.0 * SCHEDULE_RANGE, 10.0 / SCHEDULE_RANGE])
    assert np.allclose(D_v, [50.0, 100.0, 50.0 * SCHEDULE_RANGE, 50.0 / SCHEDULE_RANGE])


def test_both_steps_agree_and_record_the_m_F_the_stability_model_computes():
    robot = kdgc.load_robot("planar3")
    gains = kdgc.HybridGains(K_F=5.0, I_F=5.0, D_v=20.0, m_F0=3.0)
    runs = [_press(robot, gains, b, 0.15) for b in ("numpy", "auto")]
    assert np.abs(runs[0].tau - runs[1].tau).max() <= 1e-9 * np.abs(runs[0].tau).max()
    m_F = runs[1].diagnostics["m_F"][:, 0]
    for k in (0, 70, 149):
        assert m_F[k] == pytest.approx(S.effective_mass(robot, WALL, runs[1].q[k])[0, 0],
                                       rel=1e-9)


def test_a_scheduled_force_loop_responds_alike_at_a_tenth_and_ten_times_the_mass():
    """The continuous force loop's poles are invariant under the schedule; sampled at 1 kHz
    the force responses of arms 100x apart in mass stay together, fixed gains do not
    (measured: 0.10 N and 0.01 N from the design's response, against 1.6 N and 6.4 N)."""
    robot = _heavier(1.0)
    g = kdgc.HybridGains.fit(robot, WALL, kdgc.SpringDamperContact(WALL, 1e4, 10.0),
                             margin=0.5)  # scheduled, designed at this arm's m_F
    ref = _press(robot, g).diagnostics["f_F"][:, 0]
    spread = {}
    for name, gains in (("scheduled", g), ("fixed", replace(g, m_F0=0.0))):
        spread[name] = max(np.abs(_press(_heavier(c), gains).diagnostics["f_F"][:, 0]
                                  - ref).max() for c in (0.1, 10.0))
    assert spread["scheduled"] < 0.2, spread  # [N], of a 10 N step
    assert spread["fixed"] > 5.0 * spread["scheduled"], spread


def test_fit_returns_scheduled_gains_judged_at_both_ends():
    robot = kdgc.load_robot("planar3")
    contact = kdgc.SpringDamperContact(WALL, 1e5, 100.0)
    g = kdgc.HybridGains.fit(robot, WALL, contact)
    m = S.effective_mass(robot, WALL, robot.q0)
    assert g.is_scheduled and g.m_F0 == pytest.approx(float(m.min()))
    assert not kdgc.HybridGains.fit(robot, WALL, contact, schedule=False).is_scheduled
    assert not hasattr(kdgc.ImpedanceParams.fit(robot, WALL, contact), "m_F0")
    rep = S.analyse(robot, g, WALL, 1e5, 100.0, configurations=robot.q0)
    assert rep.stable and rep.damping_ratio["force"] >= 0.1 - 1e-9
