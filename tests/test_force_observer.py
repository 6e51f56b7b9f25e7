"""kdgc's contact force estimate from measured joint torques (Franka's force="observer",
kdgc/hardware/_observer.py), on the FR3's model integrated here: no robot needed."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from kdgc.hardware._observer import OBSERVER_GAIN, MomentumObserver
from kdgc.robot import LWA


def _jacobian(robot, q):
    return pin.computeFrameJacobian(robot.model, robot.model.createData(), q, robot.tip_id,
                                    LWA)


def _moving_arm_pushed_at_the_tip(arm, f_true, steps: int = 400, dt: float = 1e-3,
                                  sub: int = 20):
    """The arm moving under a joint PD about a sinusoid (0.2 rad, 1.5 Hz) while its tip
    applies f_true (the environment pushes back with −f_true), integrated in ``sub``
    steps a period: the plant (M_L + armature) q̈ + C v + g + D v = τ_m + τ_ext, the state's
    τ_J the link-side torque, τ_m − armature q̈ − D v (what an FR3's sensors measure, after
    the drive). Returns (the observer's error per period [N], the largest joint speed at
    the end [rad/s])."""
    model, data = arm.model, arm.model.createData()
    D = np.zeros(arm.nv) if arm.joint_damping is None else arm.joint_damping
    q, v = arm.q0.copy(), np.zeros(arm.nv)
    obs = MomentumObserver(arm)
    errors = []
    tau_J = pin.computeGeneralizedGravity(model, data, q).copy()  # (at rest at the start)
    for k in range(steps):
        t = k * dt
        f_est = obs(q, v, tau_J, dt)
        errors.append(np.abs(f_est[:3] - f_true[:3]).max())
        q_d = arm.q0 + 0.2 * np.sin(2 * np.pi * 1.5 * t + np.arange(arm.nv))  # it moves
        tau_m = pin.computeGeneralizedGravity(model, data, q) + 20.0 * (q_d - q) - 1.0 * v
        for _ in range(sub):
            tau_ext = -_jacobian(arm, q).T @ f_true
            a = pin.aba(model, data, q, v, tau_m + tau_ext - D * v)
            v = v + a * dt / sub
            q = q + v * dt / sub
        a = pin.aba(model, data, q, v, tau_m - _jacobian(arm, q).T @ f_true - D * v)
        tau_J = tau_m - model.armature * a - D * v  # (link side: after the drive)
    return errors, float(np.abs(v).max())


def test_a_moving_arm_pushed_at_the_tip_gives_the_force_it_applies(fr3):
    """The arm moves under joint torques while its tip applies f (the environment pushes
    back with −f): the estimate converges to f, with the observer's time constant."""
    errors, speed = _moving_arm_pushed_at_the_tip(fr3, np.array([3.0, -2.0, -10.0, 0, 0, 0]))
    assert 0.2 < speed < 5.0  # (it did move)
    settled = int(10 / OBSERVER_GAIN / 1e-3)  # 10 time constants
    assert max(errors[settled:]) < 0.2, max(errors[settled:])


def test_the_motor_inertia_and_the_drives_damping_are_before_the_sensor(fr3):
    """An FR3 whose drives carry a motor inertia (franky-sim's armature, 0.195/0.074 kg m²)
    and damping, moving while its tip applies f: the link-side torque τ_J, what an FR3's
    sensors measure, is the motor torque less what the drive spends, armature q̈ and D v.
    The observer takes the model's armature out of M (the links' own dynamics): its
    estimate converges to f; with the armature left in, it is off by newtons."""
    from kdgc.hardware import franky_sim

    arm = fr3.with_joints(**franky_sim.joints())
    errors, speed = _moving_arm_pushed_at_the_tip(arm, np.array([3.0, -2.0, -10.0, 0, 0, 0]))
    assert 0.2 < speed < 5.0  # (it did move)
    settled = int(10 / OBSERVER_GAIN / 1e-3)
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
