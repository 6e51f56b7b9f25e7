"""Inverse kinematics for start configurations: place the tip at a point, or at a pose."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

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


def solve_pose(robot: Robot, placement, q_init=None, tol: float = 1e-12,
               max_iter: int = 200, within_limits: bool = True) -> np.ndarray:
    """Configuration whose tip placement is ``placement`` (position and rotation), nearest
    to ``q_init``: Newton steps q ← q ⊕ J⁺ log₆(T_target T⁻¹) on the full 6-D Jacobian
    (LOCAL_WORLD_ALIGNED: the error is the twist, world axes, that takes the tip there;
    minimum-norm, the null motion unused), halved where a step would grow the error. As
    :func:`solve_position`, the answer depends on where it starts.

    Args:
        robot: the arm (a 3-D arm of at least 6 joints: the pose has 6 coordinates).
        placement: the tip's placement, a ``pin.SE3`` or a 4x4 homogeneous matrix [m],
            world frame (e.g. :meth:`kdgc.SurfaceTask.start_pose`).
        q_init: start of the iteration (nq,) (default robot.q0).
        tol: stop when the error's norm ‖(p error [m], rotation error [rad])‖ < tol.
        max_iter: iteration limit.
        within_limits: refuse a solution outside the URDF joint limits.

    Raises:
        ConfigurationError: a placement that is not one, a planar arm.
        KdgcError: no convergence, or a solution outside the joint limits.
    """
    if not isinstance(within_limits, bool | np.bool_):
        raise ConfigurationError(
            f"within_limits must be True (refuse a solution outside the joint limits) or "
            f"False, got {within_limits!r}")
    if robot.position_dim != 3 or robot.nv < 6:
        raise ConfigurationError(
            f"solve_pose places the tip in 3-D (6 coordinates) and needs an arm of at least "
            f"6 joints moving in 3-D; {robot.name!r} has {robot.nv} joints and a "
            f"{robot.position_dim}-D task: use solve_position")
    if isinstance(placement, pin.SE3):
        H = np.array(placement.homogeneous, dtype=float)
    else:
        H = as_array(placement, (4, 4), "placement")
    H = as_array(H, (4, 4), "placement")
    R = H[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-9 or np.linalg.det(R) < 0 \
            or np.abs(H[3] - [0.0, 0.0, 0.0, 1.0]).max() > 1e-12:
        raise ConfigurationError(
            "placement must be a pin.SE3 or a 4x4 homogeneous matrix [[R, p], [0, 0, 0, 1]] "
            "with R a rotation matrix (orthonormal, det +1)")
    target = pin.SE3(R.copy(), H[:3, 3].copy())
    q = as_array(robot.q0 if q_init is None else q_init, (robot.nq,), "q_init").copy()

    def error(q):
        M = robot.tip_placement(q)
        # the world twist that takes M to the target: log6 of target·M⁻¹, its linear part
        # moved to the tip's point (LOCAL_WORLD_ALIGNED)
        dw = pin.log3(target.rotation @ M.rotation.T)
        return np.r_[target.translation - M.translation, dw]

    e = error(q)
    err = float(np.linalg.norm(e))
    for _ in range(max_iter):
        if err < tol:
            if within_limits:
                _check_limits(robot, q, H[:3, 3])
            return q
        s = robot.compute(q, np.zeros(robot.nv))
        step = decompose(s.J6, with_R=False).J_pinv @ e
        for _ in range(30):  # halve a step that does not reduce the error
            q_new = robot.integrate(q, step)
            e_new = error(q_new)
            if float(np.linalg.norm(e_new)) < err:
                break
            step = 0.5 * step
        q, e, err = q_new, e_new, float(np.linalg.norm(e_new))
    raise KdgcError(f"inverse kinematics did not converge (error {err:.2e}); the placement "
                    f"{H[:3, 3].tolist()} may be out of reach, or start it nearer "
                    "(q_init=robot.configuration(angles) [rad])")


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
