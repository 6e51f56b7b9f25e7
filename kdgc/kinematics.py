"""Second-order kinematics: ∂J/∂q of the LOCAL_WORLD_ALIGNED tip Jacobian.

For a chain of one-degree-of-freedom joints (revolute, prismatic, continuous),
with column j of the tip Jacobian written (u_j; a_j) (tip-point velocity and
angular velocity per unit joint rate, world axes):

    ∂u_j/∂q_i = a_i × u_j  (i ≤ j),   a_j × u_i  (i > j)       (symmetric in i, j)
    ∂a_j/∂q_i = a_i × a_j  (i < j),   0          (i ≥ j)

Columns of joints outside the tip's support are zero, so the index order of
Pinocchio (parents before children) is all the formula needs. Time
derivatives follow by the product rule with J̇. (SPEC §2: Pinocchio's
``getFrameKinematicHessian`` does not give this for LOCAL_WORLD_ALIGNED.)
"""

from __future__ import annotations

import numpy as np

from .errors import ConfigurationError
from .robot import TASK_ROWS, Snapshot


def check_one_dof_joints(model) -> None:
    """Raise :class:`ConfigurationError` unless every joint has one velocity."""
    bad = [model.names[i] for i in range(1, model.njoints) if model.joints[i].nv != 1]
    if bad:
        raise ConfigurationError(
            f"second-order kinematics (manipulability gradient) needs one-DOF joints; "
            f"joints {bad} have more; lock them or use a JointPosture null objective"
        )


def _hessian_from_columns(U, A):
    """(6, n, n) tensor H[:, j, i] = ∂J[:, j]/∂q_i from u (3, n), a (3, n)."""
    n = U.shape[1]
    C1 = np.cross(A.T[:, None, :], U.T[None, :, :])  # [i, j] = a_i × u_j
    C2 = np.cross(A.T[:, None, :], A.T[None, :, :])  # [i, j] = a_i × a_j
    iu = np.triu(np.ones((n, n), dtype=bool))[:, :, None]
    su = np.triu(np.ones((n, n), dtype=bool), 1)[:, :, None]
    lin = np.where(iu, C1, C1.transpose(1, 0, 2))
    ang = np.where(su, C2, 0.0)
    return np.concatenate([lin, ang], axis=2).transpose(2, 1, 0)


def jacobian_hessian(s: Snapshot, rows=None, with_dot: bool = True):
    """∂J/∂q and its time derivative along v, for the task rows.

    Args:
        s: a snapshot (its J6, J6dot are LOCAL_WORLD_ALIGNED at the tip).
        rows: rows of the 6-D Jacobian (default: those of the snapshot's task).
        with_dot: also return d/dt ∂J/∂q.

    Returns:
        H (m, n, n) with H[:, j, i] = ∂J[:, j]/∂q_i, and Ḣ (same shape) or None.
    """
    if rows is None:
        rows = {"xy": [0, 1], "position": [0, 1, 2], "pose": list(range(6))}[s.task]
    U, A = s.J6[:3], s.J6[3:]
    H = _hessian_from_columns(U, A)[rows]
    if not with_dot:
        return H, None
    Ud, Ad = s.J6dot[:3], s.J6dot[3:]
    n = U.shape[1]
    C1d = np.cross(Ad.T[:, None, :], U.T[None, :, :]) + np.cross(A.T[:, None, :], Ud.T[None, :, :])
    C2d = np.cross(Ad.T[:, None, :], A.T[None, :, :]) + np.cross(A.T[:, None, :], Ad.T[None, :, :])
    iu = np.triu(np.ones((n, n), dtype=bool))[:, :, None]
    su = np.triu(np.ones((n, n), dtype=bool), 1)[:, :, None]
    lin = np.where(iu, C1d, C1d.transpose(1, 0, 2))
    ang = np.where(su, C2d, 0.0)
    Hd = np.concatenate([lin, ang], axis=2).transpose(2, 1, 0)[rows]
    return H, Hd


def _cross(a, b):
    """Cross products along axis 0 of (3, ...) arrays (faster than np.cross for small n)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _trace_terms(U, A, Wl, Wa, Ud, Ad, Wld, Wad):
    """tr(W ∂J/∂q_i) for all i and its time derivative, in O(n).

    W is the (6, n) weight of the Jacobian entries (rows w: linear, ω: angular).
    With the column formulas of the module docstring,

        Σ_j W_jᵀ ∂J_j/∂q_i = a_i·Σ_{j≥i} u_j × w_j + u_i·Σ_{j<i} w_j × a_j
                             + a_i·Σ_{j>i} a_j × ω_j.

    The derivative follows by the product rule (U̇, Ȧ, Ẇ given).
    """
    X, Xd = _cross(U, Wl), _cross(Ud, Wl) + _cross(U, Wld)
    Y, Yd = _cross(Wl, A), _cross(Wld, A) + _cross(Wl, Ad)
    Z, Zd = _cross(A, Wa), _cross(Ad, Wa) + _cross(A, Wad)
    S = np.cumsum((X + Z)[:, ::-1], axis=1)[:, ::-1] - Z  # Σ_{j≥i} X + Σ_{j>i} Z
    Sd = np.cumsum((Xd + Zd)[:, ::-1], axis=1)[:, ::-1] - Zd
    P = np.cumsum(Y, axis=1) - Y  # Σ_{j<i} Y
    Pd = np.cumsum(Yd, axis=1) - Yd
    tr = (A * S).sum(0) + (U * P).sum(0)
    trd = (Ad * S).sum(0) + (A * Sd).sum(0) + (Ud * P).sum(0) + (U * Pd).sum(0)
    return tr, trd


def manipulability_gradient(s: Snapshot, J_pinv: np.ndarray, J_pinv_dot: np.ndarray):
    """Yoshikawa's manipulability m = √det(J Jᵀ), ∇m and d/dt ∇m.

    ∂m/∂q_i = m·tr(J⁺ ∂J/∂q_i);  d/dt ∂m/∂q_i = ṁ·tr(J⁺∂_iJ) + m[tr(J̇⁺∂_iJ) + tr(J⁺ d/dt ∂_iJ)],
    ṁ = m·tr(J⁺J̇) (SPEC §2). The traces are computed in O(n) from the column
    formulas of ∂J/∂q, without forming the (m, n, n) tensor
    (:func:`jacobian_hessian` is the reference the tests compare with).

    Returns:
        (m, ∇m (n,), d/dt ∇m (n,)).
    """
    rows = list(TASK_ROWS[s.task])
    n = s.J6.shape[1]
    W = np.zeros((6, n))
    W[rows] = J_pinv.T
    Wd = np.zeros((6, n))
    Wd[rows] = J_pinv_dot.T
    U, A, Ud, Ad = s.J6[:3], s.J6[3:], s.J6dot[:3], s.J6dot[3:]
    J = s.J
    mval = float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))
    tr, trd = _trace_terms(U, A, W[:3], W[3:], Ud, Ad, Wd[:3], Wd[3:])
    mdot = mval * float(np.einsum("ij,ji->", J_pinv, s.Jdot))
    return mval, mval * tr, mdot * tr + mval * trd
