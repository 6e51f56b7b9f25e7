"""Objectives for the null motion: a joint-space field g(q) and its rate ġ.

The desired null velocity is q̇_null,d = Nᵀ g and its rate (needed by eqs. 32
and 38, which the paper leaves undefined) q̈_null,d = Ṅᵀ g + Nᵀ ġ
(docs/conventions.md §2.9).
Projected on the joint space, N q̇_null,d = P_null g and
N q̈_null,d = P_null (ġ − J̇ᵀ J⁺ᵀ g), both independent of the basis N.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from kdgc._checks import as_array, as_scalar
from kdgc.decomposition import JointSplit
from kdgc.errors import ConfigurationError
from kdgc.kinematics import check_one_dof_joints, manipulability_gradient
from kdgc.robot import Robot, Snapshot


class NullObjective(ABC):
    """A null-motion objective: q ↦ g (n,) [rad/s], with ġ along the motion."""

    def bind(self, robot: Robot) -> NullObjective:
        """Check the objective fits ``robot``; return self."""
        return self

    @abstractmethod
    def field(self, s: Snapshot, js: JointSplit) -> tuple[np.ndarray, np.ndarray]:
        """(g (n,) [rad/s], ġ (n,) [rad/s²]) at the snapshot."""

    def state_field(self, q: np.ndarray, v: np.ndarray):
        """(g, ġ) from the state alone, or None when the objective needs the
        kinematics. A user's objective that defines it is evaluated by it before the
        compiled step (cheaper than :meth:`field`, which needs the SVD split), so the
        two must agree; a subclass that overrides only :meth:`field` is evaluated by
        :meth:`field`."""
        return None


class Manipulability(NullObjective):
    """Maximise Yoshikawa's manipulability m(q) = √det(J Jᵀ) (paper eq. 35):
    g = κ ∇m.

    Args:
        kappa: gain κ [rad/s per unit of ∇m] ≥ 0 (the paper uses 100).
    """

    def __init__(self, kappa: float = 100.0):
        self.kappa = as_scalar(kappa, "kappa")
        if self.kappa < 0:
            raise ConfigurationError(f"kappa must be >= 0, got {self.kappa}")

    def bind(self, robot):
        check_one_dof_joints(robot.model)
        return self

    def field(self, s, js):
        _, grad, gdot = manipulability_gradient(s, js.J_pinv, js.J_pinv_dot)
        return self.kappa * grad, self.kappa * gdot

    def __repr__(self):
        return f"Manipulability(kappa={self.kappa})"


class JointPosture(NullObjective):
    """Pull the joints toward a posture q_ref: g = K · (q_ref ⊖ q).

    Args:
        q_ref: posture (nq,) [rad].
        gain: K [1/s] ≥ 0.
    """

    def __init__(self, q_ref, gain: float = 1.0):
        self.q_ref = as_array(q_ref, (None,), "q_ref")
        self.gain = as_scalar(gain, "gain")
        if self.gain < 0:
            raise ConfigurationError(f"gain must be >= 0, got {self.gain}")
        self._robot = None

    def bind(self, robot):
        as_array(self.q_ref, (robot.nq,), "q_ref")
        self._robot = robot
        return self

    def field(self, s, js):
        return self.state_field(s.q, s.v)

    def state_field(self, q, v):
        if self._robot is not None:
            dq = self._robot.difference(q, self.q_ref)
        else:
            dq = self.q_ref - q
        return self.gain * dq, -self.gain * v

    def __repr__(self):
        return f"JointPosture(gain={self.gain})"


class ZeroNullVelocity(NullObjective):
    """q̇_null,d = 0: the null motion is damped to rest."""

    def field(self, s, js):
        return self.state_field(s.q, s.v)

    def state_field(self, q, v):
        z = np.zeros_like(v)
        return z, z.copy()
