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


# ---- the damping of the scheduled force loop from 0.1 to 13 kg (issue 24)
#: the contact of the designs: gains fit (scheduled) on the paper's arm scaled to a design
#: mass along the wall normal at q0, with a margin that leaves a ringing one can measure
STEP_K, STEP_D, STEP_MARGIN = 1e4, 10.0, 0.3
M_Q0 = float(S.effective_mass(_heavier(1.0), WALL, _heavier(1.0).q0)[0, 0])  # 12.65 kg


class _StepOnHold:
    """f_d [N]: a press 0 → 5 N (an LSPB over 0.05 s), then +1 N at t_step."""

    def __init__(self, t_step: float):
        self.press, self.t_step = kdgc.LSPB([0.0], [5.0], 0.05, 0.01), t_step

    def __call__(self, t):
        f, fd, fdd = self.press(t)
        return f + (1.0 if t >= self.t_step - 1e-9 else 0.0), fd, fdd


def _stepped(robot, gains, slide=None, t_step=0.15):
    """A run pressing 5 N on a wall through the tip at q0 (normal +x) and stepping f_d by
    1 N at t_step, holding the tip or sliding it along the wall (``slide``: a position
    reference): (the mode of the force's response fitted over 0.05 s after the step,
    :func:`stability.step_mode`; m_F [kg] at every sample; the step's sample), or None where
    the loop is unstable (the run diverges or ends in a singular configuration)."""
    p0 = robot.compute(robot.q0, np.zeros(robot.nv)).p
    wall = kdgc.Plane(point=p0, normal=[1.0, 0.0])
    ctrl = kdgc.HybridController(robot, wall, gains,
                                 position=slide or kdgc.ConstantReference(p0),
                                 force=_StepOnHold(t_step))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = kdgc.simulate(robot, ctrl, kdgc.SpringDamperContact(wall, STEP_K, STEP_D),
                                duration=t_step + 0.05)
    except (kdgc.SimulationDiverged, kdgc.SingularConfiguration):  # an unstable loop
        return None
    k = int(np.searchsorted(res.t, t_step - 1e-9))
    return (S.step_mode(res.t, res.diagnostics["f_F"][:, 0], t_step, 0.05),
            res.diagnostics["m_F"][:, 0], k)


def _cases():
    """(name, arm, slide) reaching m_F = 0.1-13 kg at the step (measured: the light 4-DOF
    arm 0.098 kg; the paper's arm scaled to 0.3, 1, 3 and 13 kg at q0; sliding 0.25 m along
    the wall in 0.3 s, stepped at 0.2 s mid-slide: the paper's arm, m_F 12.7 → 4.5 kg over
    the run, 6.0 kg at the step, and that arm scaled by 1/32, 0.40 → 0.14 kg, 0.19 kg)."""
    from kdgc.experiments.arms import light_planar

    def slide(robot):
        p0 = robot.compute(robot.q0, np.zeros(robot.nv)).p
        return kdgc.Quintic(p0, p0 + [0.0, 0.25], 0.3, t0=0.05)

    arms = [("light4", light_planar(), None)]
    arms += [(f"x{m:g}kg", _heavier(m / M_Q0), None) for m in (0.3, 1.0, 3.0, 13.0)]
    arms += [(name, r, slide(r)) for name, r in (("slide", _heavier(1.0)),
                                                 ("slide/32", _heavier(1.0 / 32)))]
    return arms


@pytest.mark.parametrize("m_design", [1.0, 0.1])
def test_the_scheduled_force_loop_keeps_the_design_damping_from_0_1_to_13_kg(m_design):
    """A 1 N step of f_d on a 5 N hold: the ringing's damping ratio measured from the force
    (stability.step_mode) stays within 25 % of the design (stability.force_mode at m_F0),
    holding or sliding, from 0.098 to 13 kg, for gains designed at 1 kg and at 0.1 kg (fit's
    own choice for a task whose lightest m_F is 0.1 kg); it is what the sampled model
    predicts at the live m_F (within 2 %). Measured: 0.99-1.14 and 0.82-0.99 times the
    design. Fixed gains leave the band (designed at 1 kg: they diverge at 0.098 kg, ring at
    2.6x the design's ζ at 0.3 kg, 0.25x at 13 kg). docs/stability.md has the table."""
    g = kdgc.HybridGains.fit(_heavier(m_design / M_Q0), WALL,
                             kdgc.SpringDamperContact(WALL, STEP_K, STEP_D), margin=STEP_MARGIN)
    assert g.m_F0 == pytest.approx(m_design)
    design = S.force_mode(g, STEP_K, STEP_D).damping_ratio
    fixed = replace(g, m_F0=0.0)
    reached, off = [], []
    for name, robot, slide in _cases():
        t_step = 0.2 if slide else 0.15
        run = _stepped(robot, g, slide, t_step)
        assert run is not None, f"{name}: the scheduled loop diverged"
        mode, m_F, k = run
        reached.append(m_F[k])
        ratio = mode.damping_ratio / design
        assert 0.75 <= ratio <= 1.25, (name, m_F[k], mode.damping_ratio, design)
        model = S.force_mode(g, STEP_K, STEP_D, m=m_F[k]).damping_ratio
        assert mode.damping_ratio == pytest.approx(model, rel=0.02), (name, m_F[k])
        if slide is not None:  # m_F changes during the run
            assert m_F.max() > 2.5 * m_F.min(), name
        run = _stepped(robot, fixed, slide, t_step)
        off.append(run is None or not 0.75 <= run[0].damping_ratio / design <= 1.25)
    assert min(reached) <= 0.1 and max(reached) >= 13.0 - 1e-6, reached
    assert any(off), off


def test_the_damping_measured_from_a_response_is_the_modes():
    """step_mode reads ζ and ω_n of a sampled second-order step response, whatever its final
    value, and the slower pole of an overdamped one; force_mode is the model's least damped
    mode, or the slowest real one but the integral's."""
    t = np.arange(0.0, 0.3, 1e-3)
    for zeta, w in ((0.1, 300.0), (0.6, 100.0)):
        wd, tau = w * np.sqrt(1.0 - zeta**2), np.clip(t - 0.1, 0.0, None)
        y = 5.0 + (t > 0.1) * (1.0 - np.exp(-zeta * w * tau) * (
            np.cos(wd * tau) + zeta / np.sqrt(1.0 - zeta**2) * np.sin(wd * tau)))
        mode = S.step_mode(t, y, 0.1)
        assert (mode.damping_ratio, mode.natural_frequency) == pytest.approx((zeta, w))
    y = 2.0 + (t > 0.1) * (1.0 - 1.2 * np.exp(-30.0 * (t - 0.1)) + 0.2 * np.exp(-400.0 * (t - 0.1)))
    mode = S.step_mode(t, y, 0.1)
    assert mode.damping_ratio == 1.0 and mode.time_constant == pytest.approx(1.0 / 30.0)
    with pytest.raises(kdgc.ConfigurationError, match="no mode"):
        S.step_mode(t, np.ones_like(t), 0.1)
    g = kdgc.HybridGains(K_F=1.0, I_F=1.0, D_v=500.0, m_F0=3.0)  # overdamped at 3 kg
    eig = S.force_loop("hybrid", g, 3.0, 1e4, 10.0, 1e-3)
    mode = S.force_mode(g, 1e4, 10.0)
    assert mode.damping_ratio == 1.0 and np.all(np.isreal(eig))
    rates = np.sort(-np.log(eig.real[eig.real > 0]) / 1e-3)  # slowest first: the integral's
    assert rates[0] == pytest.approx(0.5, rel=0.05) and -mode.s.real == pytest.approx(rates[1])
    with pytest.raises(kdgc.ConfigurationError, match="give m"):
        S.force_mode(replace(g, m_F0=0.0), 1e4, 10.0)
