"""Geometrically compatible split of the task space (paper eqs. 10-14).

From the constraint Jacobian J_φ (k×d) the task velocity splits into the
force-controlled directions E_F (d×k, the row space of J_φ) and the
motion-controlled directions E_P (d×l, its null space), ṗ = E_P ṙ_P + E_F ṙ_F.

Bases and their time derivatives (docs/conventions.md §2.6, the same formulas
as for R and N):

* E_F = J_φᵀ (J_φ J_φᵀ)^(-1/2): the orthonormal basis of the row space closest
  to the constraint gradients; for k = 1 the unit normal ∇φ/‖∇φ‖, pointing into
  the environment. It is a function of p and Ė_F is its exact derivative
  (k = 1: Ė_F = (I − nnᵀ)(∇²φ ṗ)/‖∇φ‖).
* E_P: a deterministic orthonormal basis of the tangent space (d = 2: E_F
  rotated by +90°; k = 2 in 3-D: the cross product), with the transport-gauge
  derivative Ė_P = −J_φ⁺ J̇_φ E_P (E_Pᵀ Ė_P = 0). The control laws depend on
  E_P only through E_P E_Pᵀ, E_P Ė_Pᵀ and Ė_P E_Pᵀ, which are basis-free.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from kdgc._checks import as_int
from kdgc.errors import SurfaceMismatch

#: smallest admissible ‖∇φ‖ (and singular value of J_φ for k > 1)
GRAD_TOL = 1e-10


@dataclass(frozen=True, eq=False)
class TaskSplit:
    """E_P, E_F and their time derivatives, in the coordinates they were built in.

    Attributes:
        E_P: motion-controlled directions (m, l), orthonormal columns.
        E_F: force-controlled directions (m, k), orthonormal, into the environment.
        E_P_dot: Ė_P (m, l) [1/s], or None.
        E_F_dot: Ė_F (m, k) [1/s], or None.
        phi: constraint values φ(p) (k,) [m] (empty in free space).
        J_phi: constraint Jacobian (k, d) in position coordinates.
    """

    E_P: np.ndarray
    E_F: np.ndarray
    E_P_dot: np.ndarray | None
    E_F_dot: np.ndarray | None
    phi: np.ndarray
    J_phi: np.ndarray

    @property
    def k(self) -> int:
        """Number of force-controlled directions."""
        return self.E_F.shape[1]

    @property
    def l(self) -> int:
        """Number of motion-controlled directions."""
        return self.E_P.shape[1]

    @property
    def E(self) -> np.ndarray:
        """[E_P | E_F] (m, m), an orthogonal matrix."""
        return np.hstack([self.E_P, self.E_F])

    @property
    def E_dot(self) -> np.ndarray:
        """[Ė_P | Ė_F] (m, m)."""
        return np.hstack([self.E_P_dot, self.E_F_dot])

    def embed(self, m: int) -> TaskSplit:
        """Extend a position split (d = 3) to the 6-D "pose" task.

        The surface constrains the position rows only; the three orientation
        coordinates join the motion-controlled space:
        E_P = blkdiag(E_P, I₃), E_F = [E_F; 0].
        """
        d = self.E_P.shape[0]
        if m == d:
            return self
        if type(m) is not int or m < d:
            m = as_int(m, f"the task size m (>= the {d} position coordinates)", minimum=d)
        extra = m - d
        Z = np.zeros
        E_P = np.block([[self.E_P, Z((d, extra))], [Z((extra, self.l)), np.eye(extra)]])
        E_F = np.vstack([self.E_F, Z((extra, self.k))])
        E_P_dot = E_F_dot = None
        if self.E_P_dot is not None:
            E_P_dot = np.block([[self.E_P_dot, Z((d, extra))], [Z((extra, self.l + extra))]])
            E_F_dot = np.vstack([self.E_F_dot, Z((extra, self.k))])
        return TaskSplit(E_P, E_F, E_P_dot, E_F_dot, self.phi, self.J_phi)


@lru_cache(maxsize=16)
def free_space_split(m: int, d: int | None = None) -> TaskSplit:
    """No constraint: every task coordinate is motion-controlled (E_P = I, k = 0).

    The arrays are shared and read-only.
    """
    Z = np.zeros
    arrays = (np.eye(m), Z((m, 0)), Z((m, m)), Z((m, 0)), Z(0), Z((0, d or m)))
    for a in arrays:
        a.flags.writeable = False
    return TaskSplit(*arrays)


def _tangent_basis(E_F: np.ndarray) -> np.ndarray:
    d, k = E_F.shape
    if d == 2:
        n = E_F[:, 0]
        return np.array([[-n[1]], [n[0]]])
    if k == 2:
        t = np.cross(E_F[:, 0], E_F[:, 1])
        return (t / np.linalg.norm(t))[:, None]
    n = E_F[:, 0]
    e = np.zeros(3)
    e[int(np.argmin(np.abs(n)))] = 1.0
    t1 = e - n * (n @ e)
    t1 /= np.linalg.norm(t1)
    return np.column_stack([t1, np.cross(n, t1)])


def split_from_constraint(G, Gdot=None, phi=None, where: str = "surface") -> TaskSplit:
    """E_P, E_F (and Ė_P, Ė_F when J̇_φ is given) from J_φ (k, d), d ∈ {2, 3}.

    Raises:
        SurfaceMismatch: ∇φ = 0 (k = 1) or dependent constraints (k > 1) at p.
    """
    k, d = G.shape
    if k == 1:
        g = G[0]
        ng = float(np.linalg.norm(g))
        if not ng > GRAD_TOL:
            raise SurfaceMismatch(
                f"{where}: the gradient of phi vanishes at this point (|grad phi| = {ng:.1e}), "
                "so no force direction is defined; move the tip or fix phi"
            )
        n = g / ng
        E_F = n[:, None]
        S_isqrt = None
    else:
        S = G @ G.T
        lam, W = np.linalg.eigh(S)
        if not lam[0] > (GRAD_TOL**2) * max(lam[-1], 1.0):
            raise SurfaceMismatch(
                f"{where}: the {k} constraints are dependent at this point (singular values "
                f"of J_phi {np.sqrt(np.clip(lam, 0, None))[::-1]}); they must meet transversally"
            )
        sq = np.sqrt(lam)
        S_isqrt = (W / sq) @ W.T
        E_F = G.T @ S_isqrt
    E_P = _tangent_basis(E_F)
    E_P_dot = E_F_dot = None
    if Gdot is not None:
        if k == 1:
            E_F_dot = ((np.eye(d) - np.outer(n, n)) @ Gdot[0] / ng)[:, None]
            G_pinv = (g / ng**2)[:, None]
        else:
            Sdot = Gdot @ G.T + G @ Gdot.T
            B = W.T @ Sdot @ W
            Xdot = W @ (B / (sq[:, None] + sq[None, :])) @ W.T  # d/dt S^(1/2)
            E_F_dot = Gdot.T @ S_isqrt - G.T @ (S_isqrt @ Xdot @ S_isqrt)
            G_pinv = G.T @ (S_isqrt @ S_isqrt)
        E_P_dot = -G_pinv @ (Gdot @ E_P)
    return TaskSplit(E_P, E_F, E_P_dot, E_F_dot,
                     np.zeros(k) if phi is None else phi, G)
