"""Compensation of the joints' Coulomb friction (kdgc.JointFriction, docs/conventions.md
§2.15): h + D v + F_c tanh(v / v_s) in the law's model, on both steps, and what it does on
an arm whose joints have that friction (the FR3, 0.2 N m per joint, in MuJoCo)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import kdgc


@pytest.fixture(scope="module")
def fr3():
    return kdgc.load_robot("fr3")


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


def test_both_steps_agree_with_friction_over_a_closed_loop_run(fr3):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        runs = [kdgc.simulate(fr3, _hold(fr3, "urdf", b), None, duration=0.2, engine="mujoco")
                for b in ("numpy", "auto")]
    tau = [r.tau for r in runs]
    assert np.abs(tau[0] - tau[1]).max() <= 1e-9 * np.abs(tau[0]).max()


def test_it_removes_the_task_error_the_null_motion_meets_in_joint_friction(fr3):
    """MuJoCo simulates the URDF's friction: the null motion (the manipulability field)
    pushes the joints against it and the tip leaves its target, unless the law's model
    includes it."""
    err = {}
    for name, friction in (("off", None), ("urdf", "urdf")):
        res = kdgc.simulate(fr3, _hold(fr3, friction), None, duration=1.0, engine="mujoco")
        err[name] = np.linalg.norm(res.diagnostics["e_P"][res.t >= 0.2], axis=1).max()
    assert err["off"] > 5e-4  # (measured 1.3 mm)
    assert err["urdf"] < 0.25 * err["off"], err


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
    with pytest.raises(kdgc.ConfigurationError, match="fixed at construction"):
        _hold(fr3, None).friction = "urdf"
