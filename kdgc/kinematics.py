"""Second-order kinematics: ∂J/∂q of the LOCAL_WORLD_ALIGNED tip Jacobian.

For a chain of one-degree-of-freedom joints (revolute, prismatic, continuous),
with column j of the tip Jacobian written (u_j; a_j) (tip-point velocity and
angular velocity per unit joint rate, world axes):

    ∂u_j/∂q_i = a_i × u_j  (i ≤ j),   a_j × u_i  (i > j)       (symmetric in i, j)
    ∂a_j/∂q_i = a_i × a_j  (i < j),   0          (i ≥ j)

Columns of joints outside the tip's support are zero, so the index order of
Pinocchio (parents before children) is all the formula needs. Time
derivatives follow by the product rule with J̇. (docs/conventions.md §2.10:
Pinocchio's ``getFrameKinematicHessian`` does not give this for
LOCAL_WORLD_ALIGNED.)
"""

from __future__ import annotations

from functools import cache

import numpy as np

from kdgc.errors import ConfigurationError
from kdgc.robot import Snapshot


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


# --- the O(n) traces tr(W ∂J/∂q_i), batched into a few matrix products ---------------
# Rows of the stacked Jacobian X = [J6; J̇6] (12, n) are u, a, u̇, ȧ (3 each) and those of
# the stacked weight Y = [W; Ẇ] the same for w, ω, ẇ, ω̇. Every cross product the trace
# formula needs is a fixed linear combination of the per-column outer products
# X[p, j] Y[q, j], so one (19, 144) constant matrix gives them all at once.
_U, _A, _UD, _AD = 0, 3, 6, 9  # row offsets in X (and w, ω, ẇ, ω̇ in Y)


def _cross_rows(p0: int, q0: int) -> np.ndarray:
    """(3, 144) map from the flattened outer products to x × y, with x the rows
    p0..p0+2 of X and y the rows q0..q0+2 of Y."""
    C = np.zeros((3, 144))
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        C[k, (p0 + i) * 12 + q0 + j] += 1.0
        C[k, (p0 + j) * 12 + q0 + i] -= 1.0
    return C


# rows: x_j = u_j × w_j, z_j = a_j × ω_j, y_j = w_j × a_j, then their time derivatives,
# then a zero row (index 18) used as padding
_CROSS = np.vstack([
    _cross_rows(_U, _U), _cross_rows(_A, _A), -_cross_rows(_A, _U),
    _cross_rows(_UD, _U) + _cross_rows(_U, _UD), _cross_rows(_AD, _A) + _cross_rows(_A, _AD),
    -(_cross_rows(_AD, _U) + _cross_rows(_A, _UD)), np.zeros((1, 144)),
])
_CROSS.flags.writeable = False


@cache
def _trace_constants(n: int):
    """Index and matrices of :func:`_traces` for n joints (read-only)."""
    ge = np.tril(np.ones((n, n)))      # [j, i] = 1 for j ≥ i
    gt = np.tril(np.ones((n, n)), -1)  # j > i
    lt = np.triu(np.ones((n, n)), 1)   # j < i
    z = 18
    # G rows = [P; S; Ṗ; Ṡ; P; S] (18): S = Σ_{j≥i} x + Σ_{j>i} z, P = Σ_{j<i} y, from
    # the rows of Q = _CROSS · outer (19, n) picked for each of the three triangular
    # masks (index z: the zero row)
    by_ge = [z] * 3 + [0, 1, 2] + [z] * 3 + [9, 10, 11] + [z] * 3 + [0, 1, 2]
    by_gt = [z] * 3 + [3, 4, 5] + [z] * 3 + [12, 13, 14] + [z] * 3 + [3, 4, 5]
    by_lt = [6, 7, 8] + [z] * 3 + [15, 16, 17] + [z] * 3 + [6, 7, 8] + [z] * 3
    sel = np.array([by_ge, by_gt, by_lt]).T  # (18, 3)
    idx = (sel[:, :, None] * n + np.arange(n)).reshape(18, 3 * n)
    masks = np.vstack([ge, gt, lt])  # (3n, n)
    # tr = Σ rows 0-5 of [J6; J6; J̇6]·G, ṫr = Σ rows 6-17
    ones = np.zeros((2, 18))
    ones[0, :6] = 1.0
    ones[1, 6:] = 1.0
    for a in (idx, masks, ones):
        a.flags.writeable = False
    return idx, masks, ones


def _traces(J6: np.ndarray, J6dot: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """(2, n): tr(W ∂J/∂q_i) and its time derivative for all i, in O(n).

    J6, J6dot: the tip Jacobian and its derivative (6, n) (LOCAL_WORLD_ALIGNED,
    rows u, a); Y = [W; Ẇ] (12, n), W the weight of the Jacobian entries (rows
    w: linear, ω: angular). With the column formulas of the module docstring,

        Σ_j W_jᵀ ∂J_j/∂q_i = a_i·Σ_{j≥i} u_j × w_j + u_i·Σ_{j<i} w_j × a_j
                             + a_i·Σ_{j>i} a_j × ω_j;

    the derivative follows by the product rule. The partial sums are products
    with triangular masks; everything is a handful of small matrix products.
    """
    n = J6.shape[1]
    idx, masks, ones = _trace_constants(n)
    XX = np.concatenate((J6, J6, J6dot))  # rows of the final products; X = XX[6:]
    X = XX[6:]
    outer = (X[:, None, :] * Y[None, :, :]).reshape(144, n)
    G = _CROSS.dot(outer).take(idx).dot(masks)  # (18, n)
    return ones.dot(XX * G)


def _pinv_traces(J6: np.ndarray, J6dot: np.ndarray, J_pinv: np.ndarray,
                 J_pinv_dot: np.ndarray) -> np.ndarray:
    """(2, n): tr(J⁺ ∂J/∂q_i) and its time derivative, for the task rows (the first
    m of the 6-D Jacobian) weighted by J⁺ᵀ and J̇⁺ᵀ."""
    m, n = J_pinv.shape[1], J6.shape[1]
    if m == 6:
        Y = np.concatenate((J_pinv.T, J_pinv_dot.T))
    else:  # the weights of the rows outside the task are zero
        Y = np.zeros((12, n))
        Y[:m] = J_pinv.T
        Y[6:6 + m] = J_pinv_dot.T
    return _traces(J6, J6dot, Y)


def manipulability_gradient(s: Snapshot, J_pinv: np.ndarray, J_pinv_dot: np.ndarray):
    """Yoshikawa's manipulability m = √det(J Jᵀ), ∇m and d/dt ∇m.

    ∂m/∂q_i = m·tr(J⁺ ∂J/∂q_i);  d/dt ∂m/∂q_i = ṁ·tr(J⁺∂_iJ) + m[tr(J̇⁺∂_iJ) + tr(J⁺ d/dt ∂_iJ)],
    ṁ = m·tr(J⁺J̇) (docs/conventions.md §2.9). The traces are computed in O(n) from the column
    formulas of ∂J/∂q, without forming the (m, n, n) tensor
    (:func:`jacobian_hessian` is the reference the tests compare with).

    Returns:
        (m, ∇m (n,), d/dt ∇m (n,)).
    """
    J = s.J
    mval = float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))
    tr, trd = _pinv_traces(s.J6, s.J6dot, J_pinv, J_pinv_dot)
    mdot = mval * float(np.vdot(J_pinv.T, s.Jdot))
    return mval, mval * tr, mdot * tr + mval * trd
