"""kdgc's contact force estimate from measured joint torques (Franka's force="observer",
kdgc/hardware/_observer.py), on the FR3's model integrated here: no robot needed."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import kdgc
from kdgc.hardware._observer import OBSERVER_GAIN, MomentumObserver
from kdgc.robot import LWA


@pytest.fixture(scope="module")
def fr3():
    return kdgc.load_robot("fr3")


def _jacobian(robot, q):
    return pin.computeFrameJacobian(robot.model, robot.model.createData(), q, robot.tip_id,
                                    LWA)


def test_a_moving_arm_pushed_at_the_tip_gives_the_force_it_applies(fr3):
    """The arm moves under joint torques while its tip applies f (the environment pushes
    back with −f): the estimate converges to f, with the observer's time constant."""
    model, data = fr3.model, fr3.model.createData()
    f_true = np.array([3.0, -2.0, -10.0, 0.0, 0.0, 0.0])  # [N], the robot on its world
    q, v = fr3.q0.copy(), np.zeros(7)
    D = fr3.joint_damping
    obs = MomentumObserver(fr3)
    dt, sub = 1e-3, 20
    errors = []
    held = pin.computeGeneralizedGravity(model, data, q).copy()  # (at rest at the start)
    for k in range(400):
        t = k * dt
        # the state's τ_J: the torque held over the last period (franky-sim's)
        f_est = obs(q, v, held, dt)
        errors.append(np.abs(f_est[:3] - f_true[:3]).max())
        q_d = fr3.q0 + 0.2 * np.sin(2 * np.pi * 1.5 * t + np.arange(7))  # it moves
        tau_J = held = (pin.computeGeneralizedGravity(model, data, q)
                        + 20.0 * (q_d - q) - 1.0 * v)
        for _ in range(sub):  # the plant: M q̈ + C v + g + D v = τ_J − J6ᵀ f
            tau_ext = -_jacobian(fr3, q).T @ f_true
            a = pin.aba(model, data, q, v, tau_J + tau_ext - D * v)
            v = v + a * dt / sub
            q = q + v * dt / sub
    assert 0.2 < np.abs(v).max() < 5.0  # (it did move)
    settled = int(10 / OBSERVER_GAIN / dt)  # 10 time constants
    assert max(errors[settled:]) < 0.2, max(errors[settled:])


def test_an_arm_that_cannot_move_shows_what_its_joints_transmit(fr3):
    """Blocked (v = 0): with the drives off or the brakes on, the joints transmit gravity
    alone, and the estimate is no force, whatever the controller commands; pushing
    against a rigid obstacle, they transmit g + the push, and the estimate is the push.
    (The controller's own observer, which reads its command, needs docs/conventions.md
    §2.14's bounds there.)"""
    model, data = fr3.model, fr3.model.createData()
    q, v = fr3.q0.copy(), np.zeros(7)
    g = pin.computeGeneralizedGravity(model, data, q).copy()
    push = np.array([0.0, 0.0, -20.0, 0.0, 0.0, 0.0])
    for tau_J, expected in ((g, np.zeros(6)), (g + _jacobian(fr3, q).T @ push, push)):
        obs = MomentumObserver(fr3)
        out = [obs(q, v, tau_J, 1e-3) for _ in range(2000)]
        # (1e-3 N: the least-squares solve's damping)
        assert np.abs(np.array(out) - expected).max() < 1e-3
        assert np.allclose(obs.static(q, tau_J), expected, atol=1e-3)
