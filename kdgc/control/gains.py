"""Gains of the two laws: the outer loops of the hybrid controller (eqs. 36-38) and the
target impedances of the impedance controller (eqs. 28-30).

Every field carries its unit as metadata (:func:`gain_units`): the sweeps' axis labels,
the docs and the reprs read it from here. Each gains class names its law (``law``), which
the controllers, the step and :mod:`kdgc.control.stability` read instead of guessing.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import ClassVar

from kdgc._checks import as_scalar
from kdgc.errors import ConfigurationError


def gain(default: float, unit: str, meaning: str):
    """A gain field: its default, unit ("-" for dimensionless) and meaning."""
    return field(default=default, metadata={"unit": unit, "meaning": meaning})


def gain_units(gains) -> dict:
    """Field name → unit of a gains class or instance (e.g. ``{"K_P": "1/s²", ...}``)."""
    return {f.name: f.metadata["unit"] for f in fields(gains)}


def _check(obj, positive=()):
    for name, val in asdict(obj).items():
        if isinstance(val, bool):
            raise ConfigurationError(
                f"{type(obj).__name__}.{name} must be a number [{gain_units(obj)[name]}], got "
                f"{val!r} (a bool)")
        x = as_scalar(val, name)
        if x < 0 or (name in positive and x <= 0):
            raise ConfigurationError(
                f"{type(obj).__name__}.{name} must be {'> 0' if name in positive else '>= 0'} "
                f"[{gain_units(obj)[name]}], got {x}")
        object.__setattr__(obj, name, x)


def _repr(obj) -> str:
    """``HybridGains(K_P=1000, ...)``: evaluates back to the same gains."""
    body = ", ".join(f"{k}={v!r}" for k, v in asdict(obj).items())
    return f"{type(obj).__name__}({body})"


def _str(obj) -> str:
    """``HybridGains: K_P = 1000 [1/s²], ...``: the values with their units."""
    units = gain_units(obj)
    body = ", ".join(f"{k} = {v:g} [{units[k]}]" for k, v in asdict(obj).items())
    return f"{type(obj).__name__}: {body}"


@dataclass(frozen=True, repr=False)
class _OuterLoopGains:
    """The outer-loop gains of eqs. (36)-(38), shared by the two hybrid laws (the KDGC
    law's :class:`HybridGains` and the operational-space law's :class:`OSCGains`:
    the same fields, units and defaults, so both laws can be run with the same
    numbers; each class names its own law)."""

    K_P: float = gain(1000.0, "1/s²", "stiffness of the motion loop on e_P")
    D_P: float = gain(50.0, "1/s", "damping of the motion loop on ė_P")
    I_P: float = gain(5.0, "1/s³", "integral of the motion loop on ∫e_P")
    K_F: float = gain(10.0, "-", "proportional gain of the force loop on f_d − f")
    I_F: float = gain(10.0, "1/s", "integral gain of the force loop on ∫(f_d − f)")
    K_n: float = gain(100.0, "1/s", "gain of the null loop on the null-velocity error")
    I_n: float = gain(0.0, "1/s²", "integral gain of the null loop")
    D_v: float = gain(0.0, "N s/m", "damping along the force-controlled directions")

    def __post_init__(self):
        _check(self)

    __repr__, __str__ = _repr, _str

    @classmethod
    def fit(cls, robot, surface, contact, dt: float = 1e-3, delay: int = 0, *,
            configurations=None, margin: float = 0.1, force_bandwidth=None,
            motion_bandwidth=None, force_filter=None, reference=None):
        """Gains for this arm and contact with a stated margin
        (:func:`kdgc.control.stability.fit_gains` documents every argument).

        Every gain is set, none kept from the paper's: the motion loop is a PD at
        ζ = 0.8 of bandwidth ω = min(31.6, 0.03/dt) [rad/s] (K_P = ω², D_P = 1.6ω,
        I_P = 0: at dt = 1e-3 s K_P = 900 [1/s²], D_P = 48 [1/s], I_P = 0), the null loop
        K_n = min(100, 0.3/dt) [1/s], I_n = 0, and the force loop the largest K_F = I_F
        up to ``force_bandwidth`` (default 20) keeping a damping ratio of ``margin`` at the
        effective masses along E_F met along ``reference`` (the task's position
        reference; else at robot.q0 or the given ``configurations``), with the least
        D_v [N s/m] that gives it.

        Args:
            robot, surface, contact: the arm, the task's surface and its
                :class:`kdgc.SpringDamperContact`; dt [s], delay [samples].
            configurations, margin, force_bandwidth, motion_bandwidth [rad/s],
            force_filter [Hz], reference: see ``fit_gains``.

        Raises:
            ConfigurationError: a bad argument, or no force gain keeps the margin.
            SingularConfiguration: the tip cannot move along E_F at a configuration.
        """
        from kdgc.control.stability import fit_gains

        return fit_gains(cls, robot, surface, contact, dt=dt, delay=delay,
                         configurations=configurations, margin=margin,
                         force_bandwidth=force_bandwidth, motion_bandwidth=motion_bandwidth,
                         force_filter=force_filter, reference=reference)


@dataclass(frozen=True, repr=False)
class HybridGains(_OuterLoopGains):
    """Outer-loop gains of eqs. (36)-(38) (the paper's values by default).

    D_v [N s/m]: optional damping along the force-controlled directions (the force
    command gets −D_v ṙ_F; 0 in the paper). It vanishes under assumption (19) and keeps
    the contact mode damped when the force measurement is delayed: with a one-step delay
    the paper's gains are unstable against the 1e5 N/m wall (the delayed force feedback
    acts as a negative damping of about K_env K_F 1.5 dt ≈ 1500 N s/m, more than the
    1100 N s/m the loop has).
    """

    law: ClassVar[str] = "hybrid"


@dataclass(frozen=True, repr=False)
class ImpedanceParams:
    """Target impedances of eqs. (28)-(30) (the paper's values by default): the
    q̇_null error decays at the rate K_n/D_n [1/s]."""

    law: ClassVar[str] = "impedance"

    K_P: float = gain(1000.0, "N/m", "target stiffness along E_P")
    D_P: float = gain(22.0, "N s/m", "target damping along E_P")
    M_P: float = gain(1.0, "kg", "target mass along E_P")
    K_F: float = gain(1000.0, "N/m", "target stiffness along E_F")
    D_F: float = gain(100.0, "N s/m", "target damping along E_F")
    M_F: float = gain(5.0, "kg", "target mass along E_F")
    K_n: float = gain(100.0, "-", "null-loop gain (rate K_n/D_n)")
    D_n: float = gain(1.0, "-", "null-loop damping (rate K_n/D_n)")

    def __post_init__(self):
        _check(self, positive=("M_P", "M_F", "D_n"))

    __repr__, __str__ = _repr, _str

    @classmethod
    def fit(cls, robot, surface, contact, dt: float = 1e-3, delay: int = 0, *,
            configurations=None, margin: float = 0.1, force_bandwidth=None,
            motion_bandwidth=None, force_filter=None, reference=None) -> ImpedanceParams:
        """Parameters for this arm and contact with a stated margin
        (:func:`kdgc.control.stability.fit_gains` documents every argument).

        Every parameter is set, none kept from the paper's: along E_P K_P = ω² [N/m],
        D_P = 1.6ω [N s/m], M_P = 1 [kg] with ω = min(31.6, 0.03/dt) [rad/s] (at
        dt = 1e-3 s: 900, 48, 1); along E_F M_F = 1 [kg], K_F = 100·k [N/m] for the largest
        k up to ``force_bandwidth`` (default 20) keeping a damping ratio of ``margin`` at
        the effective masses along E_F met along ``reference`` (else at robot.q0 or the
        given ``configurations``), D_F = 2√(K_F M_F) [N s/m]; the null loop
        K_n = min(100, 0.3/dt), D_n = 1.

        Args:
            robot, surface, contact: the arm, the task's surface and its
                :class:`kdgc.SpringDamperContact`; dt [s], delay [samples].
            configurations, margin, force_bandwidth, motion_bandwidth [rad/s],
            force_filter [Hz], reference: see ``fit_gains``.

        Raises:
            ConfigurationError: a bad argument, or no force gain keeps the margin.
            SingularConfiguration: the tip cannot move along E_F at a configuration.
        """
        from kdgc.control.stability import fit_gains

        return fit_gains(cls, robot, surface, contact, dt=dt, delay=delay,
                         configurations=configurations, margin=margin,
                         force_bandwidth=force_bandwidth, motion_bandwidth=motion_bandwidth,
                         force_filter=force_filter, reference=reference)


@dataclass(frozen=True, repr=False)
class OSCGains(_OuterLoopGains):
    """Gains of the classical operational-space hybrid law
    (:class:`~kdgc.OSCHybridController`), with the meaning and defaults of
    :class:`HybridGains` so that both laws can be compared with the same numbers: K_P,
    D_P, I_P on the motion error along E_P, K_F, I_F, D_v on the force along E_F, K_n,
    I_n on the null-velocity error (there through the dynamically consistent projector).
    """

    law: ClassVar[str] = "osc"


#: the gains class of each law, by name
GAINS = {cls.law: cls for cls in (HybridGains, ImpedanceParams, OSCGains)}
