"""Kinematic decomposition of the joint space (paper eqs. 1-9).

The right singular vectors of the task Jacobian J = U [Σ̃ 0] [R N]ᵀ split q̇
into a part that moves the task, R q̇_net, and the null motion N q̇_null.
The laws only need J⁺ = R (JR)⁻¹ and the projector P_null = N Nᵀ = I − J⁺J,
which do not depend on which orthonormal basis LAPACK returns; N itself is
needed only for quantities stored in null coordinates, and those use a basis
continued from step to step (:class:`NullBasisContinuation`).

Time derivatives are analytic (docs/conventions.md §2), never finite differences
of an SVD basis:

* J̇⁺ = −J⁺ J̇ J⁺ + P_null J̇ᵀ (J Jᵀ)⁻¹
* Ṅ = −J⁺ J̇ N            (gauge Nᵀ Ṅ = 0)
* Ṙ = P_null J̇ᵀ J⁺ᵀ R      (gauge Rᵀ Ṙ = 0)
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from kdgc._checks import as_array, as_scalar
from kdgc.errors import (
    CheckFailed,
    ConfigurationError,
    KdgcError,
    NonFiniteError,
    ShapeError,
    SingularConfiguration,
)

#: default relative rank threshold σ_min/σ_max below which J counts as singular
SINGULAR_TOL = 1e-8


@dataclass(frozen=True, eq=False)
class JointSplit:
    """The joint-space split of one Jacobian J (m×n, full row rank).

    Attributes:
        J: the Jacobian (m, n).
        Jdot: its time derivative (m, n), or None.
        J_pinv: J⁺ = Jᵀ (J Jᵀ)⁻¹ = R (JR)⁻¹ (n, m).
        N: orthonormal basis of the null space of J (n, r).
        R: orthonormal basis of the row space of J (n, m).
        P_null: null-space projector I − J⁺J = N Nᵀ (n, n).
        singular_values: σ_1 ≥ … ≥ σ_m of J (m,).
        JJt_inv: (J Jᵀ)⁻¹ (m, m).
        J_pinv_dot: d/dt J⁺ (n, m), or None without Jdot.
        Ndot: Ṅ = −J⁺ J̇ N (n, r), or None.
        Rdot: Ṙ = P_null J̇ᵀ J⁺ᵀ R (n, m), or None.
        damping: damping λ applied to J⁺ (0: exact pseudo-inverse).
    """

    J: np.ndarray
    Jdot: np.ndarray | None
    J_pinv: np.ndarray
    N: np.ndarray
    R: np.ndarray
    P_null: np.ndarray
    singular_values: np.ndarray
    JJt_inv: np.ndarray
    J_pinv_dot: np.ndarray | None
    Ndot: np.ndarray | None
    Rdot: np.ndarray | None
    damping: float = 0.0

    @property
    def m(self) -> int:
        """Task dimension."""
        return self.J.shape[0]

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.J.shape[1]

    @property
    def r(self) -> int:
        """Degree of redundancy n − m."""
        return self.N.shape[1]

    @property
    def condition(self) -> float:
        """Condition number σ_max / σ_min of J (inf at an exact singularity)."""
        s_min = self.singular_values[-1]
        if s_min == 0.0:
            return float("inf")
        return float(self.singular_values[0] / s_min)

    @property
    def manipulability(self) -> float:
        """Yoshikawa's manipulability m(q) = √det(J Jᵀ) = Π σ_i."""
        return float(np.prod(self.singular_values))

    def with_null_basis(self, N: np.ndarray) -> JointSplit:
        """The same split expressed with another orthonormal null basis N' = N Q.

        Ṅ is recomputed in the same gauge (Ṅ' = −J⁺J̇N' = Ṅ Q).
        """
        N = as_array(N, self.N.shape, "N")
        Ndot = None if self.Jdot is None else -self.J_pinv @ (self.Jdot @ N)
        return replace(self, N=N, Ndot=Ndot)

    def check(self, tol: float = 1e-12) -> dict:
        """Verify the paper's properties (3)-(8) and the derivative gauges.

        Residuals are relative (divided by the norm of the quantities compared).

        Returns:
            name → residual.

        Raises:
            CheckFailed: if any residual exceeds ``tol``.
        """
        tol = as_scalar(tol, "tol")
        J, Jp, N, R = self.J, self.J_pinv, self.N, self.R
        n, m = self.n, self.m
        I_n = np.eye(n)
        nJ = np.linalg.norm(J)
        JR = J @ R
        res = {
            "(3) J+J = R R^T": _nrm(Jp @ J - R @ R.T),
            "(4) I - J+J = N N^T": _nrm(I_n - Jp @ J - N @ N.T),
            "(5) R^T R = I": _nrm(R.T @ R - np.eye(m)),
            "(6) N^T N = I": _nrm(N.T @ N - np.eye(self.r)),
            "(5-6) R^T N = 0": _nrm(R.T @ N),
            "(6) J N = 0": _nrm(J @ N) / nJ,
            "(7) (JR)^-1 J = R^T": _nrm(np.linalg.solve(JR, J) - R.T),
            "(8) R (JR)^-1 = J+": _nrm(R @ np.linalg.inv(JR) - Jp) / _nrm(Jp),
            "(8) J+ J + N N^T = I": _nrm(Jp @ J + N @ N.T - I_n),
            "J J+ = I": _nrm(J @ Jp - np.eye(m)),
        }
        if self.Jdot is not None:
            sc = max(_nrm(self.Ndot), _nrm(self.J_pinv_dot) / _nrm(Jp), 1.0)
            res["d/dt(J N) = 0"] = _nrm(self.Jdot @ N + J @ self.Ndot) / (nJ * sc)
            res["N^T Ndot = 0"] = _nrm(N.T @ self.Ndot) / sc
            res["d/dt(J J+) = 0"] = (_nrm(self.Jdot @ Jp + J @ self.J_pinv_dot)
                                     / (nJ * _nrm(Jp) * sc))
            if self.Rdot is not None:
                res["R^T Rdot = 0"] = _nrm(R.T @ self.Rdot) / sc
        res = {k: float(v) for k, v in res.items()}
        failed = {k: v for k, v in res.items() if not v <= tol}
        if failed:
            raise CheckFailed(failed, res, tol)
        return res


def _nrm(a: np.ndarray) -> float:
    return float(np.linalg.norm(a)) if a.size else 0.0


@dataclass(frozen=True)
class DampedLeastSquares:
    """Damped least squares near singularities, blended in smoothly.

    With ρ = σ_min/σ_max, below ``blend`` the pseudo-inverse becomes
    J⁺_λ = R diag(σ_i/(σ_i² + λ²)) Uᵀ with

        λ² = (max_factor · σ_max)² · (1 − (ρ/blend)²),

    zero at ρ = blend and (max_factor·σ_max)² at ρ = 0, so the task-space
    command stays bounded (‖J⁺_λ‖ ≤ 1/(2λ)) while J⁺ is exact away from
    singularities. The null projector stays I − RRᵀ; J̇⁺ and Ṅ use J⁺_λ
    (λ̇ is neglected), so the laws lose their exactness while damped: the
    controllers flag it in their diagnostics.

    Attributes:
        blend: ρ below which damping starts (0 < blend < 1).
        max_factor: λ at ρ = 0 relative to σ_max.
    """

    blend: float = 0.05
    max_factor: float = 0.05

    def __post_init__(self):
        blend = as_scalar(self.blend, "DampedLeastSquares.blend")
        max_factor = as_scalar(self.max_factor, "DampedLeastSquares.max_factor")
        if not (0.0 < blend < 1.0 and max_factor > 0.0):
            raise ConfigurationError(
                f"DampedLeastSquares needs 0 < blend < 1 and max_factor > 0, got blend = {blend}, "
                f"max_factor = {max_factor}; e.g. DampedLeastSquares(blend=0.05, max_factor=0.05)")
        object.__setattr__(self, "blend", blend)
        object.__setattr__(self, "max_factor", max_factor)

    def lam2(self, S: np.ndarray) -> float:
        """λ² [units of J²] for the singular values S (descending)."""
        rho = S[-1] / S[0]
        if rho >= self.blend:
            return 0.0
        return (self.max_factor * S[0]) ** 2 * (1.0 - (rho / self.blend) ** 2)


def decompose(J, Jdot=None, *, with_R: bool = True, tol: float = SINGULAR_TOL,
              damping: DampedLeastSquares | None = None) -> JointSplit:
    """Split the joint space of a Jacobian (paper eqs. 1-9).

    Args:
        J: task Jacobian (m, n), m ≤ n, or a :class:`kdgc.Snapshot` (then J and
            J̇ are taken from it and ``Jdot`` must be None). Any reference frame:
            the split is that of the matrix.
        Jdot: its time derivative (m, n) [1/s], or None (no derivatives).
        with_R: also form R and Ṙ (not needed by the control laws).
        tol: J counts as singular when σ_min < tol · σ_max (ignored with damping).
        damping: a :class:`DampedLeastSquares` policy: near singularities J⁺ becomes the
            damped least-squares inverse instead of raising; the applied λ is
            ``JointSplit.damping``.

    Raises:
        ShapeError, NonFiniteError: bad input.
        SingularConfiguration: J has (numerically) lost rank; σ_min in the message.
    """
    if hasattr(J, "J") and hasattr(J, "Jdot"):
        if Jdot is not None:
            raise ConfigurationError(
                "decompose got a Snapshot and a Jdot: the Snapshot already carries J and "
                "Jdot; give either a snapshot, decompose(snapshot), or J and Jdot, "
                "decompose(J, Jdot)")
        J, Jdot = J.J, J.Jdot
    J = as_array(J, (None, None), "J")
    if not isinstance(with_R, bool | np.bool_):
        raise ConfigurationError(f"with_R must be True or False, got {with_R!r}")
    if damping is not None and not isinstance(damping, DampedLeastSquares):
        raise ConfigurationError(
            f"damping must be a kdgc.DampedLeastSquares (e.g. DampedLeastSquares(blend=0.05)) or "
            f"None, got "
            f"{type(damping).__name__}")
    tol = as_scalar(tol, "tol")
    if not 0.0 <= tol <= 1.0:
        raise ConfigurationError(
            f"tol must be in [0, 1] (a ratio sigma_min/sigma_max), got {tol}; the default "
            f"is {SINGULAR_TOL:g}")
    m, n = J.shape
    if m > n or m == 0:
        raise ShapeError(
            "J", ("m <= n, m >= 1", n), J.shape,
            message=f"J must have at least one row and at most as many rows (task "
                    f"coordinates) as columns (joints); got {m} x {n}",
            hint="choose a task with at most as many coordinates as the arm has joints, or "
                 "pass the Jacobian untransposed (m x n)")
    if Jdot is not None:
        Jdot = as_array(Jdot, (m, n), "Jdot")
    return _split(J, Jdot, with_R, tol, damping)


def _split(J, Jdot, with_R, tol, damping) -> JointSplit:
    """:func:`decompose` on validated arrays."""
    m, n = J.shape
    try:
        U, S, Vt = np.linalg.svd(J, full_matrices=True)
    except np.linalg.LinAlgError as exc:  # LAPACK did not converge (finite J: very rare)
        raise ConfigurationError(
            f"the SVD of J ({m} x {n}) did not converge ({exc}); check the Jacobian "
            "(its scale, its entries)") from exc
    if not S[0] <= 1e150:  # σ² would overflow
        raise _unrepresentable(S)
    lam2 = 0.0
    if damping is not None and S[0] > 0.0:
        lam2 = damping.lam2(S)
    elif not S[-1] >= tol * S[0] or S[0] == 0.0:
        raise SingularConfiguration(S[-1], S[0], "J")
    den = S**2 + lam2
    if not (den[0] <= 1e300 and den[-1] >= 1e-300):  # J+ or (J J^T)^-1 would over/underflow
        raise _unrepresentable(S)
    Sinv = S / den
    Rb = Vt[:m].T
    N = Vt[m:].T.copy()
    J_pinv = (Rb * Sinv) @ U.T
    JJt_inv = (U / den) @ U.T
    P_null = N @ N.T
    J_pinv_dot = Ndot = Rdot = None
    if Jdot is not None:
        JpJd = J_pinv @ Jdot
        J_pinv_dot = -JpJd @ J_pinv + P_null @ (Jdot.T @ JJt_inv)
        Ndot = -JpJd @ N
        if with_R:
            Rdot = P_null @ (Jdot.T @ (J_pinv.T @ Rb))
    return JointSplit(
        J=J, Jdot=Jdot, J_pinv=J_pinv, N=N, R=Rb.copy(), P_null=P_null,
        singular_values=S, JJt_inv=JJt_inv, J_pinv_dot=J_pinv_dot, Ndot=Ndot,
        Rdot=Rdot if with_R else None, damping=float(np.sqrt(lam2)),
    )


def _unrepresentable(S: np.ndarray) -> KdgcError:
    """The error for a J whose σ² leave the floating-point range."""
    if S[0] == 0.0 or 1e-150 <= S[0] <= 1e150:  # a sensible scale: J is (nearly) singular
        return SingularConfiguration(
            S[-1], S[0], "J",
            hint="(J J^T)^-1 is not representable in floating point here; move away from the "
                 "singular configuration, raise 'tol' or pass damping=DampedLeastSquares()")
    size = "small" if S[0] < 1e-150 else "large"
    return ConfigurationError(
        f"J is too {size} to decompose: sigma_max = {S[0]:.3e}, sigma_min = {S[-1]:.3e}, so "
        f"sigma^2 and J+ / (J J^T)^-1 leave the floating-point range (|sigma| must be within "
        f"[1e-150, 1e150]); express J in SI units (m, rad) or decompose J / c for a scale c "
        f"(the split of c J has the same N, R and P_null, and J+ / c)")


def procrustes_align(B: np.ndarray, B_prev: np.ndarray) -> np.ndarray:
    """Rotate the orthonormal basis B (n, r) to the best fit of B_prev.

    Returns B W Zᵀ where W S Zᵀ = svd(Bᵀ B_prev) (orthogonal Procrustes):
    the basis of the same subspace closest to B_prev in the Frobenius norm.
    """
    if B.shape[1] == 1:  # one null direction: the rotation is a sign
        d = float(B[:, 0].dot(B_prev[:, 0]))
        if d != d:  # NaN (the SVD below would raise too)
            bad = B if not np.isfinite(B).all() else B_prev
            raise NonFiniteError("B" if bad is B else "B_prev",
                                 np.flatnonzero(~np.isfinite(bad)).tolist())
        return -B if d < 0.0 else B
    try:
        W, _, Zt = np.linalg.svd(B.T @ B_prev)
    except np.linalg.LinAlgError as exc:  # NaN in a basis
        bad = B if not np.isfinite(B).all() else B_prev
        raise NonFiniteError("B" if bad is B else "B_prev",
                             np.flatnonzero(~np.isfinite(bad)).tolist()) from exc
    return B @ (W @ Zt)


class NullBasisContinuation:
    """A null-space basis that moves continuously from step to step.

    LAPACK's null basis flips sign (r = 1) or rotates arbitrarily (r > 1)
    between consecutive steps; anything stored in null coordinates across
    steps (∫ė_null, logs, plots of q̇_null) needs this continued basis.

    Example:
        >>> cont = NullBasisContinuation()
        >>> js = cont(decompose(J, Jdot))      # js.N is continuous in time

    For r > 1 the continued basis has holonomy (it does not return to itself
    after a closed loop in q); prefer gauge-invariant quantities such as
    ‖q̇_null,d − q̇_null‖ for reporting.
    """

    def __init__(self):
        self.N_prev: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the previous basis (the next one is taken as LAPACK returns it)."""
        self.N_prev = None

    def align(self, N: np.ndarray) -> np.ndarray:
        """Return N rotated to the best fit of the previous basis (no state change)."""
        if type(N) is not np.ndarray or N.ndim != 2 or N.dtype != np.float64:
            N = as_array(N, (None, None), "N")
        if self.N_prev is None or self.N_prev.shape != N.shape or N.shape[1] == 0:
            return N
        return procrustes_align(N, self.N_prev)

    def commit(self, N: np.ndarray) -> None:
        """Store N as the previous basis."""
        if type(N) is not np.ndarray or N.ndim != 2 or N.dtype != np.float64:
            N = as_array(N, (None, None), "N")
        self.N_prev = N

    def __call__(self, js: JointSplit) -> JointSplit:
        """Align ``js`` to the previous basis, store it and return the aligned split."""
        if not isinstance(js, JointSplit):
            raise ConfigurationError(
                f"NullBasisContinuation is called with a kdgc.JointSplit (from "
                f"kdgc.decompose(J, Jdot)), got {type(js).__name__}")
        N = self.align(js.N)
        self.commit(N)
        return js if N is js.N else js.with_null_basis(N)
