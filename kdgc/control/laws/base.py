"""What every law's gains share: the unit of each field as metadata, the checks, the
reprs and ``fit``.

A law's gains are a frozen dataclass deriving from :class:`Gains`, each field declared
with :func:`gain` (its default, its unit and its meaning). The unit is read from here by
the sweeps' axis labels, the docs, ``str(gains)`` and the figures (:func:`gain_units`).
The compiled step reads the gains as a block of floats in the order of the fields
(:func:`packed`).
"""

from __future__ import annotations

from dataclasses import asdict, field, fields
from typing import ClassVar

from kdgc._checks import as_scalar
from kdgc.errors import ConfigurationError


def gain(default: float, unit: str, meaning: str):
    """A gain field: its default, unit ("-" for dimensionless) and meaning."""
    return field(default=default, metadata={"unit": unit, "meaning": meaning})


def gain_units(gains) -> dict:
    """Field name → unit of a gains class or instance (e.g. ``{"K_P": "1/s²", ...}``)."""
    return {f.name: f.metadata["unit"] for f in fields(gains)}


def names(gains) -> tuple:
    """The field names of a gains class or instance, in their packed order."""
    return tuple(f.name for f in fields(gains))


def packed(gains) -> list:
    """The gains as floats in the order of their fields (what a law's compiled kernel
    reads, ``G[0]``, ``G[1]``, ...)."""
    return [float(v) for v in asdict(gains).values()]


class Gains:
    """Base of a law's gains dataclass: checks every field at construction (a finite
    number, ≥ 0, > 0 for the names in ``POSITIVE``), a repr that evaluates back to the
    same gains, a str with the units, and :meth:`fit`."""

    law: ClassVar[str] = ""
    #: fields that must be > 0 (not only >= 0)
    POSITIVE: ClassVar[tuple] = ()

    def __post_init__(self):
        units = gain_units(self)
        for name, val in asdict(self).items():
            if isinstance(val, bool):
                raise ConfigurationError(
                    f"{type(self).__name__}.{name} must be a number [{units[name]}], got "
                    f"{val!r} (a bool)")
            x = as_scalar(val, name)
            positive = name in self.POSITIVE
            if x < 0 or (positive and x <= 0):
                raise ConfigurationError(
                    f"{type(self).__name__}.{name} must be {'> 0' if positive else '>= 0'} "
                    f"[{units[name]}], got {x}")
            object.__setattr__(self, name, x)

    def __repr__(self) -> str:
        """``HybridGains(K_P=1000, ...)``: evaluates back to the same gains."""
        body = ", ".join(f"{k}={v!r}" for k, v in asdict(self).items())
        return f"{type(self).__name__}({body})"

    def __str__(self) -> str:
        """``HybridGains: K_P = 1000 [1/s²], ...``: the values with their units."""
        units = gain_units(self)
        body = ", ".join(f"{k} = {v:g} [{units[k]}]" for k, v in asdict(self).items())
        return f"{type(self).__name__}: {body}"

    @classmethod
    def fit(cls, robot, surface, contact, dt: float = 1e-3, delay: int = 0, *,
            configurations=None, margin: float = 0.1, force_bandwidth=None,
            motion_bandwidth=None, force_filter=None, reference=None, schedule=True):
        """Gains of this law for this arm and contact with a stated margin
        (:func:`kdgc.control.stability.fit_gains` documents every argument).

        Every gain is set, none kept from the paper's (the law's module says how:
        ``cls.designed`` for the motion and null loops, ``with_force_gain`` for the force
        loop). The motion loop is a PD at ζ = 0.8 of bandwidth ω = min(50, 0.05/dt)
        [rad/s]: for the hybrid laws K_P = ω², D_P = 1.6ω, I_P = 0 (at dt = 1e-3 s
        K_P = 2500 [1/s²], D_P = 80 [1/s], I_P = 0), for the impedance law K_P = ω² [N/m],
        D_P = 1.6ω [N s/m], M_P = 1 [kg] (2500, 80, 1); the null loop K_n =
        min(100, 0.3/dt).
        The force loop gets the largest gain up to ``force_bandwidth`` (default 20) that
        keeps a damping ratio of ``margin`` at the effective masses along E_F met along
        ``reference`` (else at robot.q0 or the given ``configurations``): K_F = I_F with
        the least D_v [N s/m] that gives it (hybrid laws), K_F = 100·k [N/m] critically
        damped with M_F = 1 [kg] (impedance). With ``schedule`` (default) the hybrid law's
        force gains are scheduled on the live effective mass (``HybridGains.m_F0``, the
        smallest m_F met); the other laws' are fixed.

        Args:
            robot, surface, contact: the arm, the task's surface and its
                :class:`kdgc.SpringDamperContact`; dt [s], delay [samples].
            configurations, margin, force_bandwidth, motion_bandwidth [rad/s],
            force_filter [Hz], reference, schedule: see ``fit_gains``.

        Raises:
            ConfigurationError: a bad argument, or no force gain keeps the margin.
            SingularConfiguration: the tip cannot move along E_F at a configuration.
        """
        from kdgc.control.stability import fit_gains

        return fit_gains(cls, robot, surface, contact, dt=dt, delay=delay,
                         configurations=configurations, margin=margin,
                         force_bandwidth=force_bandwidth, motion_bandwidth=motion_bandwidth,
                         force_filter=force_filter, reference=reference, schedule=schedule)
