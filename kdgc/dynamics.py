"""The KDGC model: kinematically decomposed and geometrically compatible
coordinates (paper eq. 15) and dynamic equations (eq. 18).

With x̄̇ = (ṙ_P; ṙ_F; q̇_null), the transform of eq. (15) is

    q̇ = T x̄̇,   T = [J⁺ | N] · blkdiag([E_P | E_F], I) = [J⁺E_P | J⁺E_F | N]

(R(JR)⁻¹ = J⁺ for any orthonormal row basis R, docs/conventions.md §2.1), its inverse is
T⁻¹ = [E_PᵀJ; E_FᵀJ; Nᵀ], and eq. (18) reads

    τ = M T x̄̈ + h̃ + Jᵀ(E_P f_P + E_F f_F) + N τ_null,    h̃ = M Ṫ x̄̇ + h     (eq. 23)

with Ṫ = [J̇⁺E + J⁺Ė | Ṅ]. The closed loops of the hybrid law decouple when
Ã = [M J⁺E_P | Jᵀ E_F | M N] (eq. 27) is nonsingular.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from kdgc._checks import as_array
from kdgc.decomposition import JointSplit, decompose
from kdgc.errors import ConfigurationError, ShapeError
from kdgc.robot import Robot, Snapshot, require_robot
from kdgc.surfaces import Surface
from kdgc.task_space import TaskSplit, free_space_split


def _require_surface(surface) -> None:
    if surface is not None and not isinstance(surface, Surface):
        raise ConfigurationError(
            f"surface must be a kdgc surface (Plane, Sphere, Cylinder, ImplicitSurface, "
            f"Intersection) or None for free space, got {type(surface).__name__}")


def _require_snapshot(snapshot) -> None:
    if not isinstance(snapshot, Snapshot):
        raise ConfigurationError(
            f"snapshot must be a kdgc.Snapshot, got {type(snapshot).__name__}; build one "
            "with robot.compute(q, v)")


def task_split(surface, snapshot: Snapshot) -> TaskSplit:
    """E_P, E_F and Ė_P, Ė_F of ``surface`` at the snapshot, in task coordinates (m).

    ``surface=None`` means free space (E_P = I, no force-controlled direction).
    For the "pose" task the surface acts on the position rows only.

    Raises:
        ConfigurationError: ``surface`` is not a surface, or ``snapshot`` not a Snapshot.
        SurfaceMismatch: the surface does not fit the task (dimension, k) or its split is
            undefined at the tip.
    """
    _require_surface(surface)
    _require_snapshot(snapshot)
    d = snapshot.p.shape[0]
    return task_split_at(surface, snapshot.J.shape[0], snapshot.p, snapshot.pdot[:d])


def task_split_at(surface, m: int, p: np.ndarray, pdot: np.ndarray | None) -> TaskSplit:
    """:func:`task_split` from the tip position p (d,) [m] and velocity ṗ (d,) [m/s]
    (``pdot`` may be None for a flat surface)."""
    d = p.shape[0]
    if surface is None:
        return free_space_split(m, d)
    if surface.flat:  # E_P, E_F are constant and Ė = 0: build them once per task size
        cache = surface.__dict__.setdefault("_split_cache", {})
        ts = cache.get(m)
        if ts is None:
            surface.check_dim(d)
            ts = cache[m] = surface.split(p, np.zeros(d)).embed(m)
        return TaskSplit(ts.E_P, ts.E_F, ts.E_P_dot, ts.E_F_dot, surface._phi(p), ts.J_phi)
    surface.check_dim(d)
    return surface.split(p, pdot).embed(m)


@dataclass(eq=False)
class KDGCModel:
    """The KDGC model at one state; built by :func:`kdgc_model`.

    Attributes:
        snapshot: M, h, J, J̇, p, ṗ at (q, v).
        joint: the joint-space split (J⁺, N, Ṅ, ...).
        split: the task-space split (E_P, E_F, Ė_P, Ė_F), in task coordinates.
    """

    snapshot: Snapshot
    joint: JointSplit
    split: TaskSplit

    @cached_property
    def T(self) -> np.ndarray:
        """The transform of eq. (15), (n, n): q̇ = T (ṙ_P; ṙ_F; q̇_null)."""
        Jp = self.joint.J_pinv
        return np.hstack([Jp @ self.split.E, self.joint.N])

    @cached_property
    def T_inv(self) -> np.ndarray:
        """T⁻¹ = [EᵀJ; Nᵀ] (n, n)."""
        return np.vstack([self.split.E.T @ self.snapshot.J, self.joint.N.T])

    @cached_property
    def T_dot(self) -> np.ndarray:
        """Ṫ = [J̇⁺E + J⁺Ė | Ṅ] (n, n) [1/s]."""
        js, ts = self.joint, self.split
        return np.hstack([js.J_pinv_dot @ ts.E + js.J_pinv @ ts.E_dot, js.Ndot])

    @cached_property
    def velocities(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ṙ_P (l,), ṙ_F (k,), q̇_null (r,)) = (E_Pᵀṗ, E_Fᵀṗ, Nᵀq̇)."""
        s, ts = self.snapshot, self.split
        return ts.E_P.T @ s.pdot, ts.E_F.T @ s.pdot, self.joint.N.T @ s.v

    @cached_property
    def h_tilde(self) -> np.ndarray:
        """h̃ = M Ṫ x̄̇ + h (eq. 23) (n,) [N m]."""
        s = self.snapshot
        xdot = np.concatenate(self.velocities)
        return s.M @ (self.T_dot @ xdot) + s.h

    @cached_property
    def A_tilde(self) -> np.ndarray:
        """Ã = [M J⁺E_P | Jᵀ E_F | M N] (eq. 27), (n, n)."""
        s, js, ts = self.snapshot, self.joint, self.split
        return np.hstack([s.M @ (js.J_pinv @ ts.E_P), s.J.T @ ts.E_F, s.M @ js.N])

    @property
    def A_condition(self) -> float:
        """2-norm condition number of Ã (basis independent; ∞ where Ã is singular)."""
        sv = np.linalg.svd(self.A_tilde, compute_uv=False)
        return float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")

    def accelerations(self, qdd) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(r̈_P, r̈_F, q̈_null) for a joint acceleration q̈ (n,) [rad/s²].

        r̈ = Eᵀp̈ + Ėᵀṗ with p̈ = J q̈ + J̇ q̇, and q̈_null = Nᵀq̈ + Ṅᵀq̇ (the
        time derivatives of the velocities in this gauge).
        """
        s, js, ts = self.snapshot, self.joint, self.split
        qdd = as_array(qdd, (s.v.shape[0],), "qdd")
        pdd = s.J @ qdd + s.Jdot @ s.v
        return (ts.E_P.T @ pdd + ts.E_P_dot.T @ s.pdot,
                ts.E_F.T @ pdd + ts.E_F_dot.T @ s.pdot,
                js.N.T @ qdd + js.Ndot.T @ s.v)

    def torque(self, rdd_P, rdd_F, qdd_null, f_P=None, f_F=None, tau_null=None) -> np.ndarray:
        """Right side of eq. (18): the joint torque (n,) [N m] that produces the
        given accelerations under the given decomposed forces.

        Args:
            rdd_P, rdd_F, qdd_null: r̈_P (l,), r̈_F (k,), q̈_null (r,).
            f_P, f_F: force the robot applies along E_P (l,) and E_F (k,) [N].
            tau_null: null-space torque τ_null (r,) [N m].

        Raises:
            ShapeError, NonFiniteError: an argument of the wrong size (l + k = m task
                coordinates, r = n − m null coordinates) or not finite.
        """
        s, ts, js = self.snapshot, self.split, self.joint
        sizes = {"P": ts.l, "F": ts.k, "null": js.r}
        rdd_P = _sized(rdd_P, "rdd_P", "P", sizes)
        rdd_F = _sized(rdd_F, "rdd_F", "F", sizes)
        qdd_null = _sized(qdd_null, "qdd_null", "null", sizes)
        if f_P is not None:
            f_P = _sized(f_P, "f_P", "P", sizes)
        if f_F is not None:
            f_F = _sized(f_F, "f_F", "F", sizes)
        if tau_null is not None:
            tau_null = _sized(tau_null, "tau_null", "null", sizes)
        xdd = np.concatenate([rdd_P, rdd_F, qdd_null])
        tau = s.M @ (self.T @ xdd) + self.h_tilde
        if f_P is not None:
            tau = tau + s.J.T @ (ts.E_P @ f_P)
        if f_F is not None:
            tau = tau + s.J.T @ (ts.E_F @ f_F)
        if tau_null is not None:
            tau = tau + js.N @ tau_null
        return tau


def _sized(x, name: str, part: str, sizes: dict) -> np.ndarray:
    """``x`` as a finite (sizes[part],) array, with a hint on the sizes of the parts."""
    try:
        return as_array(x, (sizes[part],), name)
    except ShapeError as exc:
        raise ShapeError(
            name, exc.expected, exc.got, message=str(exc),
            hint=f"this model has l = {sizes['P']} motion-controlled directions (rdd_P, f_P), "
                 f"k = {sizes['F']} force-controlled directions (rdd_F, f_F) and r = "
                 f"{sizes['null']} null coordinates (qdd_null, tau_null)") from exc


def kdgc_model(robot: Robot, q, v, surface=None, snapshot: Snapshot | None = None) -> KDGCModel:
    """Build the KDGC model of ``robot`` at (q, v) for a constraint ``surface``.

    One Pinocchio pass, one SVD of J and one split of J_φ.

    Args:
        robot: the arm.
        q, v: state (nq,), (n,) [rad, rad/s].
        surface: a :class:`kdgc.Surface` or None (free space).
        snapshot: reuse an existing snapshot instead of recomputing it.

    Raises:
        KdgcError: ``robot`` is not a Robot.
        ConfigurationError: ``surface`` is not a surface or None, ``snapshot`` not a
            Snapshot.
        ShapeError, NonFiniteError: bad q or v.
        SingularConfiguration: J has lost rank at q.
        SurfaceMismatch: the surface does not fit the task or its split is undefined.
    """
    require_robot(robot)
    _require_surface(surface)
    if snapshot is not None:
        _require_snapshot(snapshot)
    s = snapshot if snapshot is not None else robot.compute(q, v)
    return KDGCModel(s, decompose(s.J, s.Jdot, with_R=False), task_split(surface, s))
