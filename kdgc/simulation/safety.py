"""The safety layer of :func:`kdgc.hardware.run`: what stands between the controller
and every torque an interface writes (docs/hardware.md).

Every cycle, on the torque to be written (kdgc's τ, less g(q) where the robot adds
gravity itself):

* a non-finite τ, or an exception from the controller → a damped stop;
* the effort limits: τ clipped to the tighter of the URDF's and the robot's own [N m];
* the rate limit: |τ_k − τ_{k−1}| ≤ rate·dt per joint [N m/s], the first command
  ramping up from what the arm applies at the start: zero where the robot adds gravity
  itself (τ_{−1} = 0, a Franka), g(q_0) where it does not (a simulated arm, held
  against gravity at its start);
* the watchdog: a state older than one period (missed periods) or a compute longer than
  the budget (a late cycle) is counted; more than ``max_missed`` periods in a row →
  a damped stop;
* the contact force: ‖f‖ (force part) beyond ``max_force`` [N] → a damped stop;
* the tip's speed: ‖ṗ‖ (translational, world) beyond ``max_speed`` [m/s] → a damped
  stop (a runaway: a force loop that drove the tip off its surface, stopped before it
  comes back onto it);
* the tip's penetration φ into the surface the controller is told of beyond
  ``max_penetration`` [m] → a damped stop (a surface that is not where the task says:
  the force loop pushing the tip on through the place where the force should have come).

A damped stop writes τ = g(q) − M(q) v / T (``damping="inertia"``, the default; or
g(q) − D v), less g(q) where the robot adds it, within the effort and rate bounds, until
every |v| ≤ ``stop_speed`` or for ``stop_time``, then calls the interface's ``stop()``,
and only then raises :class:`SafetyStop`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kdgc._checks import as_scalar
from kdgc.errors import ConfigurationError, KdgcError


class SafetyStop(KdgcError):
    """The safety layer stopped a run: the robot was damped and stopped before this was
    raised.

    Attributes:
        cause: what triggered the stop (a sentence).
        t: the time of the fault [s].
        result: the :class:`kdgc.SimulationResult` of the run up to the fault (the
            damped stop is in ``result.meta["stop"]``).
    """

    def __init__(self, cause: str, t: float, result=None):
        self.cause, self.t, self.result = cause, float(t), result
        super().__init__(f"safety stop at t = {t:.4f} s: {cause}; the robot was damped and "
                         f"stopped (res = err.result holds the run up to the fault)")


class HardwareError(KdgcError):
    """The robot or its connection failed (a network loss, a reflex, a real-time
    violation): no damped stop could be commanded.

    Attributes:
        t: the time of the failure [s] (nan before the first state).
        result: the run up to the failure (a :class:`kdgc.SimulationResult`) or None.
        log: the robot's own log, where it gives one (e.g. libfranka's), else [].
    """

    def __init__(self, message: str, t: float = float("nan"), result=None, log=None):
        self.t, self.result, self.log = float(t), result, list(log or [])
        super().__init__(message)


def _per_joint(value, name: str, n: int | None):
    if value is None or isinstance(value, str):
        return value
    arr = np.asarray(value, dtype=float)
    if arr.ndim > 1 or (arr.ndim == 1 and n is not None and arr.shape != (n,)):
        raise ConfigurationError(f"Safety's {name} must be a number or one value per joint, "
                                 f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ConfigurationError(f"Safety's {name} must be finite and > 0, got {value!r}")
    return arr


@dataclass(frozen=True)
class Safety:
    """The safety layer's settings (on by default; :meth:`off` is the pass-through that
    :func:`kdgc.simulate` uses).

    Args:
        effort: the bound on |τ| written [N m]: "urdf" (the robot model's effort limits),
            a number or one per joint, or None (only the robot's own bound).
        rate: the bound on the written torque's rate [N m/s], a number or one per joint
            (default 1000, Franka's), or None; the first command ramps from zero.
        damping: the damped stop's joint damping: "inertia" (the default) brakes every
            joint alike, τ = g(q) − M(q) v / ``brake_time`` (the joints' speeds decay with
            that time constant, the arm's own inertia setting each joint's damping: a
            uniform D strong enough for the shoulder is unstable on the wrist at 1 kHz, one
            stable on the wrist leaves a 1 m/s runaway of the Panda at 0.19 rad/s after 1 s),
            or D [N m s/rad], a number or one per joint: τ = g(q) − D v.
        brake_time: the time constant T [s] of the "inertia" damping (≥ 20 periods: the
            explicit step of the loop is stable for T > period / 2).
        stop_speed: the damped stop ends when every |v| ≤ this [rad/s].
        stop_time: the damped stop's longest duration [s].
        budget: the compute budget of one cycle [s] (None: half the period): a cycle
            computed later is counted as late.
        max_missed: periods in a row that may be missed or late before a damped stop.
        max_force: the bound on the contact force's magnitude ‖f‖ [N], or None.
        max_speed: the bound on the tip's translational speed ‖ṗ‖ [m/s] (world frame, at
            the model's tip), or None. A force loop that drives the tip off its surface
            (a sensor bias read as pressing, a surface that is not where it was declared)
            accelerates it through free space and brings it back onto the surface fast:
            a tip faster than this is a runaway, stopped before it strikes. The default,
            1 m/s, is far above kdgc's contact tasks (cm/s) and below a Franka's own
            Cartesian limits. A kdgc controller reports the speed its step computed; for
            any other controller the loop computes it from q, v.
        max_penetration: the bound on the tip's penetration φ [m] into the surface its
            controller is told of (positive inside), or None. A surface lower than
            declared, or none at all (a table task on a simulator without the table), lets
            the force loop push the tip on into the free space where the force should
            have come, faster and faster: the bound stops that dive at this depth, before
            the tip meets whatever is further down at speed. The default, 0.01 m, is 100 N
            on a 1e4 N/m surface (the force bound's); raise it for soft surfaces. The
            damped stop itself takes the tip 3-4 times as deep again (the rate limit
            holds the brake back: a table 8 cm below the declared plane, measured on the
            Panda, is not touched at 0.01 m, touched with 11 N at 0.02 m, struck with 807 N
            with the speed bound alone). A kdgc controller reports the penetration its step
            computed (the deepest over its force directions); other controllers are not
            bounded by it.
        enabled: False for the pass-through (no clipping, no stop; faults raise).
    """

    effort: object = "urdf"
    rate: object = 1000.0
    damping: object = "inertia"
    brake_time: float = 0.05
    stop_speed: float = 0.05
    stop_time: float = 1.0
    budget: float | None = None
    max_missed: int = 20
    max_force: float | None = 100.0
    max_speed: float | None = 1.0
    max_penetration: float | None = 0.01
    enabled: bool = True

    def __post_init__(self):
        if self.effort is not None and not isinstance(self.effort, str):
            _per_joint(self.effort, "effort", None)
        elif isinstance(self.effort, str) and self.effort != "urdf":
            raise ConfigurationError(f"Safety's effort must be 'urdf', a bound [N m] or None, "
                                     f"got {self.effort!r}")
        if isinstance(self.damping, str) and self.damping != "inertia":
            raise ConfigurationError(f"Safety's damping must be 'inertia' (τ = g − M(q) v / "
                                     f"brake_time) or a damping > 0 [N m s/rad], got "
                                     f"{self.damping!r}")
        for name in ("rate", "damping"):
            _per_joint(getattr(self, name), name, None)
        if self.damping is None:
            raise ConfigurationError("Safety's damping must be 'inertia' or > 0 [N m s/rad], "
                                     "got None")
        if not as_scalar(self.brake_time, "Safety's brake_time") > 0:
            raise ConfigurationError(f"Safety's brake_time must be > 0 [s], got "
                                     f"{self.brake_time!r}")
        for name in ("stop_speed", "stop_time"):
            if not as_scalar(getattr(self, name), f"Safety's {name}") > 0:
                raise ConfigurationError(f"Safety's {name} must be > 0, got "
                                         f"{getattr(self, name)!r}")
        if self.budget is not None and not as_scalar(self.budget, "Safety's budget") > 0:
            raise ConfigurationError(f"Safety's budget must be > 0 [s] or None, got "
                                     f"{self.budget!r}")
        if self.max_force is not None and not as_scalar(self.max_force,
                                                        "Safety's max_force") > 0:
            raise ConfigurationError(f"Safety's max_force must be > 0 [N] or None, got "
                                     f"{self.max_force!r}")
        if self.max_speed is not None and not as_scalar(self.max_speed,
                                                        "Safety's max_speed") > 0:
            raise ConfigurationError(f"Safety's max_speed must be > 0 [m/s] or None, got "
                                     f"{self.max_speed!r}")
        if self.max_penetration is not None and not as_scalar(
                self.max_penetration, "Safety's max_penetration") > 0:
            raise ConfigurationError(f"Safety's max_penetration must be > 0 [m] or None, got "
                                     f"{self.max_penetration!r}")
        if isinstance(self.max_missed, bool) or not isinstance(self.max_missed, int | np.integer) \
                or self.max_missed < 0:
            raise ConfigurationError(f"Safety's max_missed must be an integer >= 0, got "
                                     f"{self.max_missed!r}")

    @classmethod
    def off(cls) -> Safety:
        """The pass-through: τ is written as computed, nothing is counted against a bound
        and a fault raises at once (kdgc.simulate's, where nothing can get hurt)."""
        return cls(effort=None, rate=None, max_force=None, enabled=False)

    def limits(self, robot, interface, dt: float):
        """(effort bound (n,) or None [N m], largest step per period (n,) or None [N m],
        damping (n,) [N m s/rad] or None for "inertia", budget [s]) for this robot and
        interface."""
        n = robot.nv
        effort = None
        if self.effort == "urdf":
            effort = robot.effort_limit
            effort = np.where(np.isfinite(effort) & (effort > 0), effort, np.inf)
        elif self.effort is not None:
            effort = np.broadcast_to(_per_joint(self.effort, "effort", n), (n,)).astype(float)
        own = getattr(interface, "effort_limit", None)
        if own is not None and self.enabled:
            effort = np.asarray(own, float) if effort is None else np.minimum(effort, own)
        rate = None if self.rate is None else np.broadcast_to(
            _per_joint(self.rate, "rate", n), (n,)).astype(float)
        own = getattr(interface, "rate_limit", None)
        if own is not None and self.enabled:
            rate = np.asarray(own, float) if rate is None else np.minimum(rate, own)
        step = None if rate is None else rate * dt
        damping = (None if isinstance(self.damping, str) else
                   np.broadcast_to(_per_joint(self.damping, "damping", n), (n,)).astype(float))
        budget = 0.5 * dt if self.budget is None else float(self.budget)
        return effort, step, damping, budget


#: :func:`guard_kernel`'s statuses: the torque bounded; τ not finite (nothing written to
#: ``out``); the contact force, the tip's speed, the tip's penetration beyond its bound
#: (``out`` holds the bounded τ, not sent)
GUARD_OK, GUARD_NONFINITE, GUARD_FORCE, GUARD_SPEED, GUARD_DEPTH = 0, 1, 2, 3, 4


def _guard_into(tau, offset, prev, low, high, step, force, d, max_force, speed, max_speed,
                depth, max_depth, out):
    """The safety layer's checks and bounds of one cycle, in one call:

    * τ finite (its sum, as the loop's check: NaN and ±inf reach it), else
      :data:`GUARD_NONFINITE` and ``out`` untouched;
    * out = the bounds on τ − offset: the effort bounds [low, high], then the rate bound
      |out − prev| ≤ step, per joint; numpy's np.minimum(np.maximum(...)) exactly, bit for
      bit (a tie gives the second argument, as numpy's does: the sign of a zero). Neutral
      values (offset 0, bounds ±inf, step inf) leave a bound out: x − 0 and max(x, −inf)
      are x;
    * the force ‖force[:d]‖ [N] against ``max_force`` (inf: no bound): beyond it (or NaN),
      :data:`GUARD_FORCE`;
    * the tip's speed ``speed`` [m/s] against ``max_speed`` (inf: no bound): beyond it (or
      NaN), :data:`GUARD_SPEED`;
    * the tip's penetration ``depth`` [m] against ``max_depth`` (inf: no bound; −inf
      depth: none to bound): beyond it (or NaN), :data:`GUARD_DEPTH`.
    """
    total = 0.0
    for i in range(tau.shape[0]):
        total += tau[i]
    if not total - total == 0.0:  # NaN or ±inf
        return GUARD_NONFINITE
    for i in range(tau.shape[0]):
        x = tau[i] - offset[i]
        b = low[i]
        x = x if (x > b or x != x) else b
        b = high[i]
        x = x if (x < b or x != x) else b
        b = prev[i] - step[i]
        x = x if (x > b or x != x) else b
        b = prev[i] + step[i]
        x = x if (x < b or x != x) else b
        out[i] = x
    square = 0.0
    for i in range(d):
        square += force[i] * force[i]
    if not square <= max_force * max_force:  # (NaN: beyond)
        return GUARD_FORCE
    if not speed <= max_speed:
        return GUARD_SPEED
    if not depth <= max_depth:
        return GUARD_DEPTH
    return GUARD_OK


def _guard_into_numpy(tau, offset, prev, low, high, step, force, d, max_force, speed,
                      max_speed, depth, max_depth, out):
    """:func:`_guard_into` with numpy's ufuncs (arrays numba's signature does not take:
    not C-contiguous, read-only, ...; or numba missing)."""
    if not np.isfinite(np.sum(tau)):
        return GUARD_NONFINITE
    np.subtract(tau, offset, out=out)
    np.minimum(np.maximum(out, low, out=out), high, out=out)
    np.minimum(np.maximum(out, prev - step, out=out), prev + step, out=out)
    fd = np.asarray(force[:d], dtype=float)
    if not fd.dot(fd) <= max_force * max_force:
        return GUARD_FORCE
    if not speed <= max_speed:
        return GUARD_SPEED
    return GUARD_OK if depth <= max_depth else GUARD_DEPTH


def guard_kernel():
    """The per-cycle checks and bounds of the control loop, :func:`_guard_into` compiled by
    numba for float64 C-contiguous, writeable arrays (once, then loaded from numba's disk
    cache; one call in place of the loop's finiteness check, bounds and force check, a
    third of their time), so that no cycle pays for a compilation: arrays of another kind
    raise TypeError (the loop then takes :func:`_guard_into_numpy`); that function itself
    where numba cannot be imported."""
    global _GUARD
    if _GUARD is None:
        from kdgc.control.backend import numba_available

        if numba_available():
            from numba import njit

            _GUARD = njit("i8(" + ", ".join(["f8[::1]"] * 7)
                          + ", i8, f8, f8, f8, f8, f8, f8[::1])", cache=True)(_guard_into)
        else:
            _GUARD = _guard_into_numpy
    return _GUARD


_GUARD = None
