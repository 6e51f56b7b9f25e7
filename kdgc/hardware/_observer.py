"""kdgc's estimate of the contact force from a robot's measured joint torques and the model
(:class:`kdgc.hardware.Franka`'s ``force="observer"``, docs/hardware.md).

A generalized-momentum observer (De Luca's) on the **links' own** dynamics: τ_J is
measured on the link side of the gear, as an FR3's torque sensors are, so what the
drive spends before the sensor, the motor inertia (a model's armature,
``Robot.with_joints``), the joints' friction and damping, is not in what it reads. With
M_L(q) = M(q) − diag(armature), p = M_L(q) v and the links' dynamics
M_L q̈ + C(q, v) v + g(q) = τ_J + τ_ext (τ_ext the joint torque of the external forces
on the robot), ṗ = τ_J + Cᵀv − g + τ_ext, and

    r = K_O (p − p(0) − ∫ (τ_J + Cᵀv − g + r) dt)

follows τ_ext through a first-order low-pass, ṙ = K_O (τ_ext − r), without q̈. The tip
wrench the robot applies (kdgc's f, world, at the tip point) is then the least-squares
solution of J6ᵀ f = −r (J6 the tip's 6-D LOCAL_WORLD_ALIGNED Jacobian; damped near a
singularity). At the first state the arm is taken at rest: r starts at g − τ_J (the
static estimate), not at zero, so a run that starts in contact does not see the force
ramp up from nothing.

It reads the **measured** torque, not the one commanded: an arm that cannot move (a
joint or the tool blocked, the brakes on) shows what its joints really transmit, and
the estimate stays the physical force (the controller's own observer, which reads its
command, needs the bounds of docs/conventions.md §2.14 there). Every torque the model
does not know (joint friction, a payload) is in it.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from kdgc.robot import LWA, mass_matrix

#: the observer's gain K_O [1/s]: the bandwidth of the estimate (16 Hz)
OBSERVER_GAIN = 100.0
#: the damping λ² of the least-squares solve for the wrench [-]
WRENCH_DAMPING = 1e-6
#: the estimate's bandwidth [Hz]: its first-order low-pass, K_O / 2π (16 Hz)
OBSERVER_BANDWIDTH = OBSERVER_GAIN / (2.0 * np.pi)
#: the force loop's least damping ratio :func:`observer_gains` fits for [-]
OBSERVER_MARGIN = 0.3


def observer_gains(robot, surface, contact, reference=None):
    """Hybrid-law gains for a force loop closed on this observer's estimate:
    ``kdgc.HybridGains.fit`` with the estimate's low-pass (:data:`OBSERVER_BANDWIDTH`) as
    the force filter, a lag in the loop, and a damping ratio of :data:`OBSERVER_MARGIN`
    (the default gains keep 0.07 with that lag on the FR3 table task, docs/hardware.md).
    Build the controller without a force filter of its own: the lag is the observer's.

    Args:
        robot, surface, contact, reference: as ``HybridGains.fit``'s (the arm, the task's
            surface, its :class:`kdgc.SpringDamperContact`, the position reference).
    """
    from kdgc.control.gains import HybridGains

    return HybridGains.fit(robot, surface, contact, reference=reference,
                           force_filter=OBSERVER_BANDWIDTH, margin=OBSERVER_MARGIN)


class MomentumObserver:
    """The momentum observer of ``robot`` (a kdgc.Robot, fixed base, nq = nv)."""

    def __init__(self, robot, gain: float = OBSERVER_GAIN):
        self.model, self.data, self.tip = robot.model, robot.model.createData(), robot.tip_id
        self.gain = float(gain)
        # (the motor inertia is before the sensor: the links' own mass matrix)
        self.armature = np.asarray(robot.model.armature, dtype=float).copy()
        n = robot.nv
        self.r = np.zeros(n)
        self._integral = None
        self._p0 = None

    def reset(self) -> None:
        """Start again: the next state is taken at rest."""
        self._integral = None

    def static(self, q, tau_J) -> np.ndarray:
        """The wrench (6,) [N, N m] of an arm at rest (v = 0, q̈ = 0): f from g(q) − τ_J."""
        g = pin.computeGeneralizedGravity(self.model, self.data, q)
        return self._wrench(q, g - tau_J)

    def __call__(self, q, v, tau_J, dt: float) -> np.ndarray:
        """The wrench (6,) [N, N m] the robot applies at the tip, world, after the state
        (q, v, τ_J) reached ``dt`` [s] after the previous one."""
        model, data = self.model, self.data
        M = mass_matrix(model, data, q) - np.diag(self.armature)
        C = pin.computeCoriolisMatrix(model, data, q, v)
        g = pin.computeGeneralizedGravity(model, data, q)
        p = M @ v
        if self._integral is None:  # the first state: at rest, r = τ_ext = g − τ_J
            self.r = g - tau_J
            self._p0 = p
            self._integral = -self.r / self.gain
        else:
            self._integral += (tau_J + C.T @ v - g + self.r) * dt
            self.r = self.gain * (p - self._p0 - self._integral)
        return self._wrench(q, self.r)

    def _wrench(self, q, tau_ext) -> np.ndarray:
        """f (6,) with J6ᵀ f = −τ_ext in the least-squares sense."""
        J = pin.computeFrameJacobian(self.model, self.data, q, self.tip, LWA)
        return -np.linalg.solve(J @ J.T + WRENCH_DAMPING * np.eye(6), J @ tau_ext)
