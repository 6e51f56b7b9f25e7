"""Inverse kinematics for start configurations: place the tip at a point."""

from __future__ import annotations

import numpy as np

from kdgc._checks import as_array
from kdgc.decomposition import decompose
from kdgc.errors import ConfigurationError, KdgcError
from kdgc.robot import Robot


def solve_position(robot: Robot, p_target, q_init=None, tol: float = 1e-12,
                   max_iter: int = 100, within_limits: bool = True) -> np.ndarray:
    """Configuration whose tip position is ``p_target``, nearest to ``q_init``.

    Newton steps q ← q ⊕ J_pos⁺ (p_target − p) on the position rows only
    (minimum-norm: the null motion is not used), so the answer depends on where
    it starts: from a stretched or neutral pose the steps can wind the joints
    several turns. Start from a bent pose near the one wanted
    (``q_init=robot.configuration(angles)``).

    Args:
        robot: the arm.
        p_target: tip position (d,) [m], world frame.
        q_init: start of the iteration (nq,) (default robot.q0).
        tol: stop when ‖p_target − p‖ < tol [m].
        max_iter: iteration limit.
        within_limits: refuse a solution outside the URDF joint limits (one-value
            joints with finite limits) instead of returning it (default).

    Raises:
        ConfigurationError: ``within_limits`` is not a bool.
        KdgcError: no convergence (target out of reach or singular), or a solution
            outside the joint limits (the joints and their limits are named).
    """
    if not isinstance(within_limits, bool | np.bool_):
        raise ConfigurationError(
            f"within_limits must be True (refuse a solution outside the joint limits) or "
            f"False, got {within_limits!r}")
    d = robot.position_dim
    p_target = as_array(p_target, (d,), "p_target")
    q = as_array(robot.q0 if q_init is None else q_init, (robot.nq,), "q_init").copy()
    err = np.inf
    for _ in range(max_iter):
        s = robot.compute(q, np.zeros(robot.nv))
        e = p_target - s.p
        err = float(np.linalg.norm(e))
        if err < tol:
            if within_limits:
                _check_limits(robot, q, p_target)
            return q
        js = decompose(s.J6[:d], with_R=False)
        q = robot.integrate(q, js.J_pinv @ e)
    raise KdgcError(f"inverse kinematics did not converge (residual {err:.2e} m); the target "
                    f"{p_target.tolist()} may be out of reach")


def _check_limits(robot: Robot, q: np.ndarray, p_target: np.ndarray) -> None:
    """Raise unless every one-value joint of ``q`` is within its finite URDF limits."""
    model, bad = robot.model, []
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        if joint.nq != 1:
            continue
        i = joint.idx_q
        lo, hi = float(model.lowerPositionLimit[i]), float(model.upperPositionLimit[i])
        if np.isfinite(lo) and np.isfinite(hi) and not lo - 1e-9 <= q[i] <= hi + 1e-9:
            bad.append(f"{model.names[jid]} = {q[i]:.3f} outside [{lo:.3f}, {hi:.3f}]")
    if bad:
        raise KdgcError(
            f"inverse kinematics reached the target {p_target.tolist()} only outside the "
            f"joint limits ({'; '.join(bad)}); start it from a pose nearer the one wanted, "
            "q_init=robot.configuration(angles) [rad], or pass within_limits=False")
