"""A surface the controller is not told: E_F estimated online (docs/unknown_surface.md).

``HybridController(robot, UnknownSurface(guess=...), ...)`` (or the impedance law) runs
with no geometry: at every step the normal n̂ (world axes, into the material) is estimated
from the measured contact force, corrected for friction with the tip's velocity, and the
split is built from it, E_F = n̂ and E_P its tangent plane, with Ė_F = ṅ̂ and Ė_P the
exact derivatives of the estimate's own dynamics (:mod:`kdgc.control._normal_kernel`, the
same functions in both steps). Before the first contact the estimate is the guess: the
hybrid law approaches along it (its :class:`~kdgc.ContactLoss` policy, on by default with
an unknown surface), and the estimate starts at the first contact.
"""

from __future__ import annotations

import numpy as np

from kdgc._checks import as_array, as_number
from kdgc.control import _normal_kernel as NK
from kdgc.errors import ConfigurationError, SurfaceMismatch
from kdgc.surfaces import Surface
from kdgc.task_space import TaskSplit, split_from_constraint

#: the guess when none is given: a table below the tip (material at lower z)
DOWN = (0.0, 0.0, -1.0)


class UnknownSurface(Surface):
    """The controller's surface when its geometry is not known: the normal estimated
    online from the contact force and the tip's motion.

    The estimate n̂ (unit, world axes, into the material) follows the measured force f
    (the force the robot applies [N]) with its part along the tip's velocity ṗ removed:
    Coulomb friction lies along the slip, and the slip is tangent to the surface, so
    z = f − (fᵀṗ/‖ṗ‖²) ṗ points along the normal whatever the friction coefficient. A
    second-order filter on the unit sphere, of bandwidth ω (critically damped), fuses it
    with a learnt rate of the normal per unit of tip velocity (the surface's curvature
    along the path), so that the estimate follows a curved surface without lag. The split
    is E_F = n̂ with Ė_F = ṅ̂, the rate of the filter itself, and E_P its tangent plane
    (docs/unknown_surface.md has the derivation, and where it cannot work: a contact that
    does not slide, where the normal is seen through the force alone, and friction near
    the cone; a corner).

    Args:
        guess: the initial normal (3,), into the material (any length; normalised). The
            default, (0, 0, −1), is a table below the tip.
        bandwidth: ω [rad/s] of the filter: k₁ = 2ω [1/s], k₂ = ω² [1/s²]. Higher follows
            faster and passes more of the sensor's noise.
        threshold: f_th [N]: contact is the force along n̂ above it (the estimate runs only
            in contact, and starts at the first).
        slip_speed: v_s [m/s]: below it the velocity's correction fades out (at rest only
            the force is seen).
        settle: T_s [s]: the measurement's weight rises from 0 at the first contact to 1
            after it (a smoothstep), while the impact's normal velocity dies out.
        plan_view: the laws that command a force (the hybrid law) track the position
            reference in plan view: its projection along the guess g, e = (I − ggᵀ)(p_d − p),
            since the surface's height under it is not known (the contact sets it). False:
            the reference as given (its height matters wherever the estimate is off:
            the tip goes to the foot of the estimated normal through p_d). The impedance law
            always takes the reference as given (its virtual point sets the force).

    The diagnostics of a run (``res.diagnostics``): ``normal_hat`` (3,) the estimate used
    at each step, ``normal_rate`` (3,) [1/s] its rate ṅ̂, ``normal_confidence`` in [0, 1]
    (0 before contact and at rest, 1 sliding well above v_s once the impact settled).

    Example: ``HybridController(robot, UnknownSurface(guess=[0, 0, -1]), position=...,
    force=...)``.
    """

    dim = 3
    k = 1
    flat = False

    def __init__(self, guess=DOWN, bandwidth: float = 30.0, threshold: float = 1.0,
                 slip_speed: float = 0.01, settle: float = 0.02, plan_view: bool = True):
        g = as_array(DOWN if guess is None else guess, (None,), "guess")
        if g.shape != (3,):
            raise SurfaceMismatch(
                f"UnknownSurface: 'guess' must be a 3-D normal (x, y, z), got shape {g.shape}; "
                "the estimate works in 3-D (the 'position' and 'pose' tasks)")
        ng = float(np.linalg.norm(g))
        if not ng > 0.0:
            raise ConfigurationError(
                "UnknownSurface: 'guess' must be a non-zero vector, into the material (e.g. "
                "[0, 0, -1] for a table below the tip)")
        self.guess = g / ng
        self.bandwidth = as_number(bandwidth, "UnknownSurface.bandwidth", "[rad/s]")
        self.threshold = as_number(threshold, "UnknownSurface.threshold", "[N]")
        self.slip_speed = as_number(slip_speed, "UnknownSurface.slip_speed", "[m/s]")
        self.settle = as_number(settle, "UnknownSurface.settle", "[s]", positive=False)
        if not isinstance(plan_view, bool | np.bool_):
            raise ConfigurationError(
                f"UnknownSurface: 'plan_view' must be True or False, got {plan_view!r}")
        self.plan_view = bool(plan_view)
        self._freeze()

    def check_dim(self, d: int) -> None:
        """Raise :class:`SurfaceMismatch` unless the task is 3-D (the estimate is a 3-D
        normal)."""
        if d != 3:
            raise SurfaceMismatch(
                f"UnknownSurface estimates a 3-D normal, but the task has {d} position "
                "coordinates; use it with the 'position' or 'pose' task (load_robot(..., "
                "task='position')), or give a planar task its known surface")

    # the nominal geometry (the guess, a plane through the tip): what the checks that run
    # before a run see (the stability model, the pre-flight's flipped-normal test); its
    # split (Surface.split) is the one before the first contact: E_F = the guess, Ė = 0
    def _phi(self, p):
        return np.zeros(1)

    def _jacobian(self, p):
        return self.guess[None, :].copy()

    def _hessian(self, p):
        return np.zeros((1, 3, 3))

    def block(self) -> np.ndarray:
        """The estimator's parameters (:mod:`kdgc.control._normal_kernel`'s block)."""
        b = np.zeros(NK.NPAR)
        b[NK.P_GUESS:NK.P_GUESS + 3] = self.guess
        b[NK.P_K1], b[NK.P_K2] = 2.0 * self.bandwidth, self.bandwidth ** 2
        b[NK.P_VS], b[NK.P_FTH], b[NK.P_SETTLE] = self.slip_speed, self.threshold, self.settle
        b[NK.P_PLAN] = float(self.plan_view)
        return b

    def __repr__(self):
        return (f"UnknownSurface(guess={self.guess.round(6).tolist()}, "
                f"bandwidth={self.bandwidth:g}, threshold={self.threshold:g}, "
                f"slip_speed={self.slip_speed:g}, settle={self.settle:g}, "
                f"plan_view={self.plan_view})")


def estimated_split(n: np.ndarray, rate: np.ndarray | None, phi: float, m: int) -> TaskSplit:
    """The split of an estimate n̂ (3,) with its rate ṅ̂ (3,) [1/s] (None: Ė = 0), in task
    coordinates (m,)."""
    G = n[None, :]
    return split_from_constraint(G, None if rate is None else rate[None, :],
                                 phi=np.array([phi]), where="UnknownSurface").embed(m)
