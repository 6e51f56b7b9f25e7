"""Null objectives (kdgc.control.null_objectives): the field g(q) [rad/s] each one asks the
null motion to follow, and what a controller accepts as one."""

from __future__ import annotations

import numpy as np
import pytest

import kdgc
from kdgc.kinematics import manipulability_gradient

SEED = 4419


def test_manipulability_objective_uses_the_gradient(panda_position, sample_state):
    """g = κ ∇m and ġ = κ d/dt ∇m (the gradient itself: tests/test_model.py)."""
    robot = panda_position
    q, v = sample_state(robot, np.random.default_rng(SEED), spread=0.8, max_condition=200.0)
    s = robot.compute(q, v)
    js = kdgc.decompose(s.J, s.Jdot)
    g, gd = kdgc.Manipulability(kappa=10.0).bind(robot).field(s, js)
    _, grad, gdot = manipulability_gradient(s, js.J_pinv, js.J_pinv_dot)
    assert np.allclose(g, 10.0 * grad, atol=0, rtol=1e-15)
    assert np.allclose(gd, 10.0 * gdot, atol=0, rtol=1e-15)


def test_a_controller_refuses_what_is_not_a_null_objective(planar3):
    wall = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
    ref = kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0)
    with pytest.raises(kdgc.ConfigurationError, match="NullObjective"):
        kdgc.HybridController(robot=planar3, surface=wall, position=ref, null="manipulability")


def test_a_joint_posture_of_another_size_than_the_arm_is_refused(planar3):
    """JointPosture's q_ref [rad] is checked against the robot when a controller binds it."""
    wall = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
    ref = kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0)
    with pytest.raises(kdgc.ShapeError, match="q_ref"):
        kdgc.HybridController(planar3, wall, position=ref, null=kdgc.JointPosture(np.zeros(7)))
