"""Compensation of the joints' Coulomb friction (kdgc.JointFriction, docs/conventions.md
§2.15): h + D v + τ̂_f in the law's model, τ̂_f = F_c tanh(v / v_s) (the model) or the
friction observer's estimate, on both steps, and what it does on an arm whose joints have
that friction (the FR3, 0.2 N m per joint, in MuJoCo)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import kdgc


def _hold(robot, friction, backend="auto"):
    p0 = robot.compute(robot.q0, np.zeros(robot.nv)).p
    return kdgc.HybridController(robot, None, position=kdgc.ConstantReference(p0),
                                 null=kdgc.Manipulability(10.0), friction=friction,
                                 backend=backend)


@pytest.mark.parametrize("backend", ["numpy", "auto"])
def test_the_compensation_adds_F_c_tanh_v_over_v_s_to_the_torque(fr3, rng, backend):
    F = rng.uniform(0.1, 1.0, fr3.nv)
    fric = kdgc.JointFriction(F, speed=0.02)
    for _ in range(5):
        q = fr3.q0 + rng.uniform(-0.3, 0.3, fr3.nv)
        v = rng.uniform(-0.05, 0.05, fr3.nv)
        off, on = _hold(fr3, None, backend), _hold(fr3, fric, backend)
        f = np.zeros(fr3.task_dim)
        d = on(0.0, q, v, f) - off(0.0, q, v, f)  # (a first call: no observer history)
        assert np.allclose(d, F * np.tanh(v / 0.02), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("friction", ["urdf", kdgc.JointFriction(observer=True)],
                         ids=["model", "observer"])
def test_both_steps_agree_with_friction_over_a_closed_loop_run(fr3, friction):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        runs = [kdgc.simulate(fr3, _hold(fr3, friction, b), None, duration=0.2,
                              engine="mujoco") for b in ("numpy", "auto")]
    tau = [r.tau for r in runs]
    assert np.abs(tau[0] - tau[1]).max() <= 1e-9 * np.abs(tau[0]).max()
    fric = [r.diagnostics["tau_friction"] for r in runs]
    assert np.abs(fric[0] - fric[1]).max() <= 1e-9
    assert np.abs(fric[1]).max() > 0.1  # [N m] (it compensates something)


def _table(robot, friction, duration=2.5, backend="auto", engine="mujoco"):
    from kdgc.experiments.validation import table_setup

    ctrl, contact, q0, _ = table_setup(robot, "hybrid", slide=(0.0, 0.1, 0.0),
                                       force=(0.0, 30.0), stiffness=1e4, damping=100.0,
                                       friction_compensation=friction)
    if backend != "auto":
        ctrl = kdgc.HybridController(robot, ctrl.surface, ctrl.gains, position=ctrl.position,
                                     force=ctrl.force, null=ctrl.null, friction=friction,
                                     backend=backend)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return kdgc.simulate(robot, ctrl, contact, q0=q0, duration=duration, engine=engine)


@pytest.mark.parametrize("backend", ["numpy", "auto"])
def test_the_observer_is_the_residual_low_passed_within_F_c(fr3, backend):
    """Recomputed step by step from a table run in MuJoCo (its q, v, τ, f and the model):
    τ̂_f,k = clip(α τ̂_f,k−1 + (1 − α)(r_k − J_kᵀf_k), −F_c, F_c), r_k the joint residual of
    the last period (h with the URDF's damping, M by the trapezoid rule)."""
    fric = kdgc.JointFriction(observer=True, cutoff=50.0)
    res = _table(fr3, fric, duration=0.15, backend=backend)
    est = res.diagnostics["tau_friction"]
    alpha, F_c, dt = np.exp(-2 * np.pi * 50.0 * 1e-3), fr3.model.friction, 1e-3
    prev = fr3.compute(res.q[0], res.v[0])
    assert np.all(est[0] == 0.0)  # the first call: no previous period
    for k in range(1, len(res.t)):
        s = fr3.compute(res.q[k], res.v[k])
        r = (res.tau[k - 1] - 0.5 * (s.h + prev.h)
             - 0.5 * (s.M + prev.M) @ (res.v[k] - res.v[k - 1]) / dt - s.J.T @ res.f[k])
        expect = np.clip(alpha * est[k - 1] + (1 - alpha) * r, -F_c, F_c)
        assert np.allclose(est[k], expect, rtol=1e-9, atol=1e-9), k
        prev = s
    assert np.abs(est).max() == pytest.approx(0.2)  # (it reached its bound F_c)


def test_the_observer_sees_the_stiction_the_model_cannot(fr3):
    """The FR3 table task in MuJoCo (its joints' 0.2 N m frictionloss, stiction included):
    the model's compensation is zero at rest and leaves the stick-slip of the null motion
    in the tip's path; the observer takes it out (measured 2.5e-4 m against 3.8e-5 m, the
    end force 2.6e-3 N against 4.7e-5 N)."""
    err, f_end = {}, {}
    for name, friction in (("model", kdgc.JointFriction()),
                           ("observer", kdgc.JointFriction(observer=True))):
        res = _table(fr3, friction)
        err[name] = res.diagnostics["tangent_err"][res.t >= 0.1].max()
        f_end[name] = abs(res.diagnostics["f_F"][-1, 0] - 30.0)
        assert np.all(np.abs(res.diagnostics["tau_friction"]) <= fr3.model.friction + 1e-12)
    assert err["observer"] <= 1e-4 < err["model"], err
    assert f_end["observer"] <= 1e-3, f_end


@pytest.mark.parametrize("backend", ["numpy", "auto"])
def test_the_observer_adds_at_most_F_c_where_the_arm_is_blocked(fr3, backend):
    """An arm that cannot move (called at its start q, at rest, for 0.5 s while the table
    task's reference slides on and the sensor reads 10 N): the joints' residual is the
    blocking torque, far beyond friction; the estimate stays a friction torque, within
    ±F_c."""
    from kdgc.experiments.validation import table_setup

    F_c = 0.3
    ctrls = [table_setup(fr3, "hybrid", slide=(0.0, 0.1, 0.0), friction_compensation=fr)[0]
             for fr in (None, kdgc.JointFriction(F_c, observer=True))]
    if backend != "auto":
        ctrls = [kdgc.HybridController(fr3, c.surface, c.gains, position=c.position,
                                       force=c.force, null=c.null, friction=c.friction,
                                       backend=backend) for c in ctrls]
    f = np.array([0.0, 0.0, 10.0])
    v = np.zeros(fr3.nv)
    top = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (the stuck-arm detector warns)
        for k in range(500):
            tau = [c(k * 1e-3, fr3.q0, v, f) for c in ctrls]
            est = ctrls[1].diagnostics["tau_friction"]
            assert np.all(np.abs(est) <= F_c + 1e-12)
            top = max(top, float(np.abs(tau[0] - fr3.compute(fr3.q0, v).h).max()))
    print(f"residual {top:.1f} N m")
    assert top > 10 * F_c  # (the residual the estimate did not follow) [N m]
    assert np.abs(est).max() == pytest.approx(F_c)


def test_friction_settings_are_checked(fr3):
    assert _hold(fr3, None).joint_friction is None
    assert np.allclose(_hold(fr3, "urdf").joint_friction, fr3.model.friction)
    assert np.allclose(_hold(fr3, kdgc.JointFriction(0.5)).joint_friction, 0.5)
    for bad, match in (("coulomb", "friction must be None, 'urdf'"),
                       (0.3, "friction must be None, 'urdf'"),
                       (kdgc.JointFriction([1.0, 2.0]), "one friction torque per joint")):
        with pytest.raises(kdgc.KdgcError, match=match):
            _hold(fr3, bad)
    with pytest.raises(kdgc.ConfigurationError, match="speed must be > 0"):
        kdgc.JointFriction(0.2, speed=0.0)
    with pytest.raises(kdgc.ConfigurationError, match="finite and >= 0"):
        kdgc.JointFriction(-1.0)
    with pytest.raises(kdgc.ConfigurationError, match="observer must be True"):
        kdgc.JointFriction(observer="yes")
    for cutoff in (0.0, float("nan"), True):
        with pytest.raises(kdgc.ConfigurationError, match="JointFriction.cutoff"):
            kdgc.JointFriction(observer=True, cutoff=cutoff)
    with pytest.raises(kdgc.ConfigurationError, match="Nyquist|0, 500"):
        _hold(fr3, kdgc.JointFriction(observer=True, cutoff=600.0))
    with pytest.raises(kdgc.ConfigurationError, match="fixed at construction"):
        _hold(fr3, None).friction = "urdf"
