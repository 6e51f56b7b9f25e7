"""Contact models for the simulator.

Convention: a contact model returns the force the **robot applies on the
environment** (position coordinates, world axes) [N]; the environment pushes
the robot with the opposite force. This is the f of τ = M q̈ + h + Jᵀ f and
what the controllers expect as measurement (docs/conventions.md §1).
"""

from __future__ import annotations

import math

import numpy as np

from kdgc._checks import as_array, as_scalar
from kdgc.errors import ConfigurationError
from kdgc.surfaces import Plane, Surface


class SpringDamperContact:
    """Unilateral spring-damper contact on any surface (the paper's eq. 34).

    For each constraint a with penetration δ_a = φ_a/‖∇φ_a‖ > 0 [m] (exact
    for a signed-distance φ) and unit normal n_a = ∇φ_a/‖∇φ_a‖ (into the
    environment), the robot applies

        f_a = (K δ_a + D δ̇_a) n_a + μ f_n,a v_t / √(‖v_t‖² + v_s²),
        δ̇_a = n_aᵀ ṗ,   f_n,a = max(K δ_a + D δ̇_a, 0),   v_t = (I − n_a n_aᵀ) ṗ,

    and nothing where δ_a ≤ 0. The second term is Coulomb friction on the tangent
    plane (the force the robot applies along its own sliding velocity, μ f_n at
    speeds well above the slip speed v_s), regularised below v_s so that it is a
    smooth function of ṗ (at rest it vanishes, as a sticking contact would need a
    constraint). μ = 0 (the default) is the paper's frictionless wall, unchanged.

    Args:
        surface: the constraint surface.
        stiffness: K [N/m] ≥ 0 (the paper: 1e5).
        damping: D [N s/m] ≥ 0 (the paper: 100).
        clamp_tension: if True, never pull (clip K δ + D δ̇ at 0). The paper's
            model (default False) can pull briefly while the tip leaves fast.
        active: optional schedule t ↦ bool [s]: the surface exists only while
            it returns True (e.g. a wall removed mid-run).
        friction: Coulomb coefficient μ ≥ 0 (0: frictionless).
        slip_speed: v_s [m/s] > 0, the speed below which friction is regularised.

    :func:`kdgc.simulate` evaluates this force compiled
    (:mod:`kdgc.simulation.engines.kdgc_engine`, the same operations) on the shipped
    surfaces without a schedule, and calls :meth:`force` otherwise (a subclass, an
    ImplicitSurface, ``active``); the parameters are read when the simulation starts.
    """

    def __init__(self, surface: Surface, stiffness: float = 1e5, damping: float = 100.0,
                 clamp_tension: bool = False, active=None, friction: float = 0.0,
                 slip_speed: float = 1e-3):
        if active is not None and not callable(active):
            raise ConfigurationError("active must be a callable t -> bool or None")
        self.active = active
        if not isinstance(surface, Surface):
            raise ConfigurationError("SpringDamperContact needs a kdgc surface")
        from kdgc.control.unknown_surface import UnknownSurface

        if isinstance(surface, UnknownSurface):
            raise ConfigurationError(
                "SpringDamperContact needs the real surface: an UnknownSurface is the "
                "controller's estimate of one and has no geometry; give the contact the "
                "surface the tip touches (Plane, Sphere, Cylinder, ImplicitSurface, ...) and "
                "the controller the UnknownSurface")
        self.surface = surface
        self.stiffness = as_scalar(stiffness, "stiffness")
        self.damping = as_scalar(damping, "damping")
        if self.stiffness < 0 or self.damping < 0:
            raise ConfigurationError("stiffness and damping must be >= 0")
        if not isinstance(clamp_tension, bool | np.bool_):
            raise ConfigurationError(f"clamp_tension must be True or False, got {clamp_tension!r}")
        self.clamp_tension = bool(clamp_tension)
        self.friction = as_scalar(friction, "friction")
        self.slip_speed = as_scalar(slip_speed, "slip_speed")
        if self.friction < 0 or not self.slip_speed > 0:
            raise ConfigurationError(
                f"friction must be >= 0 and slip_speed > 0 [m/s], got friction = {self.friction},"
                f" slip_speed = {self.slip_speed}")

    def _friction(self, n, pdot, mag):
        """μ f_n v_t / √(‖v_t‖² + v_s²) (see the class docstring)."""
        vt = pdot - n * (n @ pdot)
        return (self.friction * max(mag, 0.0) / math.sqrt(vt @ vt + self.slip_speed ** 2)) * vt

    def _point(self, p, name: str) -> np.ndarray:
        d = self.surface.dim
        return as_array(p, (None,) if d is None else (d,), name)

    def force(self, p, pdot, t: float = 0.0) -> np.ndarray:
        """Force the robot applies (d,) [N] at tip position p (d,) [m], velocity ṗ (d,)
        [m/s], time t [s] (world frame, position coordinates).

        Raises:
            ShapeError, NonFiniteError: p, ṗ or t of the wrong shape or not finite.
        """
        p = self._point(p, "p")
        return self._force(p, as_array(pdot, p.shape, "pdot"), as_scalar(t, "t"))

    def _force(self, p: np.ndarray, pdot: np.ndarray, t: float = 0.0) -> np.ndarray:
        """:meth:`force` on checked input (the simulator's plant calls it directly)."""
        surf = self.surface
        if self.active is not None and not self.active(t):
            return np.zeros(p.shape[0])
        if type(surf) is Plane:  # the unit normal is the gradient: φ = nᵀp − offset
            n = surf.normal
            phi = n.dot(p) - surf.offset
            if not phi > 0.0:
                return np.zeros(p.shape[0])
            mag = self.stiffness * phi + self.damping * n.dot(pdot)
            if self.clamp_tension and mag < 0.0:
                mag = 0.0
            if self.friction:
                return mag * n + self._friction(n, pdot, mag)
            return mag * n
        if surf.k == 1:  # one constraint: the common case, without loops
            phi = surf._phi(p)[0]
            if not phi > 0.0:
                return np.zeros(p.shape[0])
            g = surf._jacobian(p)[0]
            ng = math.sqrt(g @ g)
            n = g / ng
            mag = self.stiffness * phi / ng + self.damping * (n @ pdot)
            if self.clamp_tension and mag < 0.0:
                mag = 0.0
            if self.friction:
                return mag * n + self._friction(n, pdot, mag)
            return mag * n
        f = np.zeros(p.shape[0])
        phi = surf._phi(p)
        if not np.any(phi > 0.0):
            return f
        G = surf._jacobian(p)
        for a in np.flatnonzero(phi > 0.0):
            ng = np.linalg.norm(G[a])
            n = G[a] / ng
            mag = self.stiffness * phi[a] / ng + self.damping * (n @ pdot)
            if self.clamp_tension:
                mag = max(mag, 0.0)
            f += mag * n
            if self.friction:
                f += self._friction(n, pdot, mag)
        return f

    def penetration(self, p) -> np.ndarray:
        """Penetration depths δ (k,) [m] (positive inside the environment) at the tip
        position p (d,) [m]."""
        p = self._point(p, "p")
        phi = self.surface._phi(p)
        G = self.surface._jacobian(p)
        return phi / np.linalg.norm(G, axis=1)

    def __repr__(self):
        fr = f", friction={self.friction}" if self.friction else ""
        return (f"SpringDamperContact({self.surface!r}, stiffness={self.stiffness}, "
                f"damping={self.damping}{fr})")


def require_contact_model(model, where: str = "contact"):
    """Raise a clear error unless ``model`` is a contact model (has ``force(p, ṗ, t)``).

    Raises:
        ConfigurationError: a surface was given instead of a contact model, or an
            object without a callable ``force``.
    """
    if isinstance(model, Surface):
        raise ConfigurationError(
            f"{where} must be a contact model, got the surface {model!r}; wrap it in a "
            f"contact model: kdgc.SpringDamperContact(surface, stiffness=..., damping=...)"
        )
    if not callable(getattr(model, "force", None)):
        raise ConfigurationError(
            f"{where} must be a contact model with a method force(p, pdot, t) -> f [N] "
            f"(e.g. kdgc.SpringDamperContact(surface, ...)), got {type(model).__name__}"
        )
    return model


class Contacts:
    """Several contact models at once; their forces add up.

    The first model's surface is reported as the scene's surface.
    """

    def __init__(self, *models):
        if not models:
            raise ConfigurationError("Contacts needs at least one contact model")
        for i, model in enumerate(models):
            require_contact_model(model, f"Contacts argument {i}")
        self.models = models
        self.surface = getattr(models[0], "surface", None)

    def force(self, p, pdot, t: float = 0.0):
        """Sum of the models' forces (d,) [N]."""
        return sum(m.force(p, pdot, t) for m in self.models)
