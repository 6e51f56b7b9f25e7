"""The stability model over the run's nominal path (kdgc.control.stability.nominal_path):
the tip on its reference and the null motion the null objective's, so the effective mass
is judged where the arm goes, not where inverse kinematics puts it."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import kdgc
from kdgc.control import stability as S
from kdgc.experiments.validation import table_setup


@pytest.fixture(scope="module")
def panda(panda_position):
    return panda_position  # kdgc.load_robot("panda")


def _tip(robot, q):
    return robot.compute(q, np.zeros(robot.nv)).p


def test_without_null_motion_a_held_reference_is_a_held_configuration(panda):
    p0 = _tip(panda, panda.q0)
    ctrl = kdgc.HybridController(panda, None, position=kdgc.ConstantReference(p0))
    times, Q = S.nominal_path(ctrl, duration=0.5)
    assert times[-1] == pytest.approx(0.5) and Q.shape == (len(times), panda.nq)
    assert np.abs(Q - panda.q0).max() < 1e-9


def test_the_path_follows_the_reference_and_predicts_the_simulated_null_drift(panda):
    ctrl, contact, q0, _ = table_setup(panda, "hybrid", slide=(0.0, 0.1, 0.0))
    times, Q = S.nominal_path(ctrl, q_start=q0, duration=1.5)
    for t, q in zip(times, Q, strict=True):  # the tip on its reference
        assert np.linalg.norm(_tip(panda, q) - ctrl.position(t)[0]) < 2e-3
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = kdgc.simulate(panda, ctrl, contact, q0=q0, duration=1.5)
    drift = np.linalg.norm(Q[-1] - q0)
    assert drift > 0.05  # the manipulability field moves the arm (measured 0.26 rad)
    sim = res.q[np.searchsorted(res.t, 1.5 - 1e-9)]
    assert np.linalg.norm(Q[-1] - sim) < 0.05 * drift  # and the path knows where (1.1 mrad)


def test_the_path_sees_the_effective_mass_the_run_meets_where_ik_does_not(fr3):
    """The FR3's null motion lowers m_F by a quarter over the slide: the simulated run
    meets 3.01-3.97 kg, the nominal path 3.00-3.97 kg, inverse kinematics along the
    reference 3.85-3.97 kg."""
    ctrl, contact, q0, _ = table_setup(fr3, "hybrid", slide=(0.0, 0.1, 0.0))
    _, Q = S.nominal_path(ctrl, q_start=q0, duration=1.5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m_run = kdgc.simulate(fr3, ctrl, contact, q0=q0, duration=1.5).diagnostics["m_F"]
    m_path = S.effective_mass(fr3, ctrl.surface, Q)
    m_ik = S.effective_mass(fr3, ctrl.surface, S.configurations_along(fr3, ctrl.position,
                                                                       q_start=q0))
    assert m_path.min() == pytest.approx(m_run.min(), rel=0.02)
    assert m_path.max() == pytest.approx(m_run.max(), rel=0.02)
    assert m_ik.min() > 1.15 * m_run.min()  # the IK path misses the lightest


def test_the_verdict_says_when_the_force_loop_is_least_damped(panda):
    ctrl, contact, q0, _ = table_setup(panda, "hybrid", slide=(0.0, 0.1, 0.0))
    rep = S.analyse_controller(ctrl, contact, q_start=q0)
    assert rep.times is not None and rep.limiting_time is not None
    assert 0.0 <= rep.limiting_time <= rep.times[-1]
    assert rep.effective_mass[0] <= rep.limiting_mass <= rep.effective_mass[1]
    assert "least damped at m_F" in str(rep) and "nominal path" in str(rep)
