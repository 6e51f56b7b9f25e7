"""Inverse kinematics for start configurations: place the tip at a point."""

from __future__ import annotations

import numpy as np

from kdgc._checks import as_array
from kdgc.decomposition import decompose
from kdgc.errors import KdgcError
from kdgc.robot import Robot


def solve_position(robot: Robot, p_target, q_init=None, tol: float = 1e-12,
                   max_iter: int = 100) -> np.ndarray:
    """Configuration whose tip position is ``p_target``, nearest to ``q_init``.

    Newton steps q ← q ⊕ J_pos⁺ (p_target − p) on the position rows only
    (minimum-norm: the null motion is not used).

    Args:
        robot: the arm.
        p_target: tip position (d,) [m], world frame.
        q_init: start of the iteration (default robot.q0).
        tol: stop when ‖p_target − p‖ < tol [m].
        max_iter: iteration limit.

    Raises:
        KdgcError: no convergence (target out of reach or singular).
    """
    d = robot.position_dim
    p_target = as_array(p_target, (d,), "p_target")
    q = as_array(robot.q0 if q_init is None else q_init, (robot.nq,), "q_init").copy()
    err = np.inf
    for _ in range(max_iter):
        s = robot.compute(q, np.zeros(robot.nv))
        e = p_target - s.p
        err = float(np.linalg.norm(e))
        if err < tol:
            return q
        js = decompose(s.J6[:d], with_R=False)
        q = robot.integrate(q, js.J_pinv @ e)
    raise KdgcError(f"inverse kinematics did not converge (residual {err:.2e} m); the target "
                    f"{p_target.tolist()} may be out of reach")
