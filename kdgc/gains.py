"""Gains of the two laws: the outer loops of the hybrid controller (eqs. 36-38)
and the target impedances of the impedance controller (eqs. 28-30)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from ._checks import as_scalar
from .errors import ConfigurationError


def _gains(obj, positive=()):
    for name, val in asdict(obj).items():
        x = as_scalar(val, name)
        if x < 0 or (name in positive and x <= 0):
            raise ConfigurationError(
                f"{type(obj).__name__}.{name} must be {'> 0' if name in positive else '>= 0'}, "
                f"got {x}"
            )
        object.__setattr__(obj, name, x)


@dataclass(frozen=True)
class HybridGains:
    """Outer-loop gains of eqs. (36)-(38) (the paper's values by default).

    K_P [1/s²], D_P [1/s], I_P [1/s³] on the motion-controlled error;
    K_F, I_F [1/s] on the force error (dimensionless and per second);
    K_n [1/s], I_n [1/s²] on the null-velocity error;
    D_v [N s/m]: optional damping along the force-controlled directions (the
    force command gets −D_v ṙ_F; 0 in the paper). It vanishes under assumption
    (19) and keeps the contact mode damped when the force measurement is
    delayed: with a one-step delay the paper's gains are unstable against the
    1e5 N/m wall (the delayed force feedback acts as a negative damping of
    about K_env K_F 1.5 dt ≈ 1500 N s/m, more than the 1100 N s/m the loop has).
    """

    K_P: float = 1000.0
    D_P: float = 50.0
    I_P: float = 5.0
    K_F: float = 10.0
    I_F: float = 10.0
    K_n: float = 100.0
    I_n: float = 0.0
    D_v: float = 0.0

    def __post_init__(self):
        _gains(self)

    @classmethod
    def fit(cls, robot, surface, contact, dt: float = 1e-3, delay: int = 0, **kw) -> HybridGains:
        """Gains for this arm and contact with a stated margin; see
        :func:`kdgc.stability.fit_hybrid` (keywords: configurations, margin,
        force_bandwidth, motion_bandwidth, force_filter)."""
        from .stability import fit_hybrid

        return fit_hybrid(robot, surface, contact, dt=dt, delay=delay, **kw)


@dataclass(frozen=True)
class ImpedanceParams:
    """Target impedances of eqs. (28)-(30) (the paper's values by default).

    Motion-controlled: M_P [kg], D_P [N s/m], K_P [N/m]; force-controlled:
    M_F [kg], D_F [N s/m], K_F [N/m]; null: D_n, K_n (q̇_null error decays
    at the rate K_n/D_n [1/s]).
    """

    K_P: float = 1000.0
    D_P: float = 22.0
    M_P: float = 1.0
    K_F: float = 1000.0
    D_F: float = 100.0
    M_F: float = 5.0
    K_n: float = 100.0
    D_n: float = 1.0

    def __post_init__(self):
        _gains(self, positive=("M_P", "M_F", "D_n"))

    @classmethod
    def fit(cls, robot, surface, contact, dt: float = 1e-3, delay: int = 0,
            **kw) -> ImpedanceParams:
        """Parameters for this arm and contact with a stated margin; see
        :func:`kdgc.stability.fit_impedance`."""
        from .stability import fit_impedance

        return fit_impedance(robot, surface, contact, dt=dt, delay=delay, **kw)
