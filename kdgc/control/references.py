"""Reference trajectories: callables t ↦ (value, d/dt, d²/dt²).

Any callable with that signature is accepted wherever a reference is asked
for; the classes here cover the paper's experiment. Values are in SI units of
whatever they describe ([m] for a position, [N] for a force).

The reference classes hold arrays, so they compare by identity (``eq=False``):
``a == b`` is True only for the same object, and they are hashable.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from kdgc._checks import _real_array, as_array, as_scalar
from kdgc.errors import ConfigurationError, KdgcError, ShapeError

_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False

#: shortest duration (and LSPB blend) [s]: T² stays a normal float and 1/T² finite
MIN_DURATION = 1e-150


def _vec(x, name):
    if x is None:
        raise ShapeError(name, ("k",), None, hint=f"pass a number or an array for '{name}'")
    a = _real_array(x, ("k",), name)  # (np.shape of a ragged list would raise)
    if a.ndim > 1:  # a (1, k) start would make every value, velocity and acceleration (1, k)
        raise ShapeError(name, ("k",), a.shape,
                         hint=f"a reference's '{name}' is a number or a vector (k,); give "
                              f"np.ravel({name}) if its entries are meant")
    return np.atleast_1d(as_array(a, a.shape, name)).astype(float)


@dataclass(frozen=True, eq=False)
class Quintic:
    """Straight line from ``start`` to ``goal`` in ``duration`` seconds with the
    quintic time scaling s = 10τ³ − 15τ⁴ + 6τ⁵ (zero velocity and acceleration
    at both ends); held at the ends outside [t0, t0 + duration].

    Args:
        start, goal: end points (same shape), in the units of the quantity
            described ([m] for positions, [N] for forces, [rad] for angles).
        duration: T [s] > 0.
        t0: start time [s].

    Compared by identity (``a == b`` only for the same object), hashable.
    """

    start: np.ndarray
    goal: np.ndarray
    duration: float
    t0: float = 0.0

    def __post_init__(self):
        _init_segment(self)

    def scaling(self, t: float) -> tuple[float, float, float]:
        """(s, ṡ, s̈) of the normalised time scaling at t."""
        T = self.duration
        tau = min(max((t - self.t0) / T, 0.0), 1.0)
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        sd = 30 * tau**2 * (1 - tau) ** 2 / T
        sdd = 60 * tau * (1 - tau) * (1 - 2 * tau) / T**2
        return s, sd, sdd

    def __call__(self, t):
        s, sd, sdd = self.scaling(as_scalar(t, "t"))
        d = self.goal - self.start
        return self.start + s * d, sd * d, sdd * d


@dataclass(frozen=True, eq=False)
class LSPB:
    """Linear segment with parabolic blends from ``start`` to ``goal``.

    Constant acceleration for ``blend`` seconds, constant velocity, constant
    deceleration for the last ``blend`` seconds; held outside the interval.

    Args:
        start, goal: end values (same shape), in the units of the quantity
            described ([m] for positions, [N] for forces, [rad] for angles).
        duration: T [s] > 0.
        blend: blend time t_b [s], 0 < t_b ≤ T/2.
        t0: start time [s].

    Compared by identity (``a == b`` only for the same object), hashable.
    """

    start: np.ndarray
    goal: np.ndarray
    duration: float
    blend: float = 0.2
    t0: float = 0.0

    def __post_init__(self):
        _init_segment(self)
        b = as_scalar(self.blend, "blend")
        if not 0.0 < b <= self.duration / 2:
            raise ConfigurationError(
                f"LSPB blend must be in (0, duration/2] = (0, {self.duration / 2}] s, got {b}"
            )
        if b < MIN_DURATION:  # the acceleration 1/((T − t_b) t_b) would overflow
            raise ConfigurationError(
                f"LSPB blend = {b!r} s is too short: the blend acceleration 1/((T - t_b) t_b) "
                f"overflows; give a blend >= {MIN_DURATION:g} s")
        object.__setattr__(self, "blend", b)

    def scaling(self, t: float) -> tuple[float, float, float]:
        """(s, ṡ, s̈) of the normalised LSPB profile at t."""
        T, tb = self.duration, self.blend
        V = 1.0 / (T - tb)
        a = V / tb
        tau = min(max(t - self.t0, 0.0), T)
        inside = self.t0 <= t <= self.t0 + T
        if tau < tb:
            return 0.5 * a * tau**2, a * tau if inside else 0.0, a if inside else 0.0
        if tau <= T - tb:
            return V * (tau - 0.5 * tb), V, 0.0
        rest = T - tau
        return 1.0 - 0.5 * a * rest**2, a * rest if inside else 0.0, -a if inside else 0.0

    def __call__(self, t):
        s, sd, sdd = self.scaling(as_scalar(t, "t"))
        d = self.goal - self.start
        return self.start + s * d, sd * d, sdd * d


def _init_segment(obj):
    start = _vec(obj.start, "start")
    goal = _vec(obj.goal, "goal")
    if start.shape != goal.shape:
        raise ShapeError("goal", start.shape, goal.shape)
    dur = as_scalar(obj.duration, "duration")
    if dur <= 0:
        raise ConfigurationError(f"duration must be > 0 [s], got {dur}")
    if dur < MIN_DURATION:  # T² would underflow and the acceleration 1/T² overflow
        raise ConfigurationError(
            f"duration = {dur!r} s is too short: its square underflows and the acceleration "
            f"(~1/T^2) is not representable; give a duration >= {MIN_DURATION:g} s")
    object.__setattr__(obj, "start", start)
    object.__setattr__(obj, "goal", goal)
    object.__setattr__(obj, "duration", dur)
    object.__setattr__(obj, "t0", as_scalar(obj.t0, "t0"))


@dataclass(frozen=True, eq=False)
class Arc:
    """A circular arc p = c + R (cos θ u + sin θ w), θ from ``start_angle`` to
    ``goal_angle`` with the quintic time scaling (zero velocity and
    acceleration at both ends).

    Args:
        center: c (2,) or (3,) [m].
        radius: R [m] > 0.
        start_angle, goal_angle: θ at t0 and t0 + duration [rad].
        duration: [s] > 0.
        u, w: orthonormal in-plane axes (3-D only; default x and y).
        t0: start time [s].
    """

    center: np.ndarray
    radius: float
    start_angle: float
    goal_angle: float
    duration: float
    u: np.ndarray | None = None
    w: np.ndarray | None = None
    t0: float = 0.0

    def __post_init__(self):
        c = _vec(self.center, "center")
        if c.shape not in ((2,), (3,)):
            raise ShapeError("center", ("2 or 3",), c.shape,
                             hint="give the arc's center as (x, y) or (x, y, z) [m]")
        d = c.shape[0]
        u = np.eye(d)[0] if self.u is None else _vec(self.u, "u")
        w = np.eye(d)[1] if self.w is None else _vec(self.w, "w")
        if u.shape != c.shape or w.shape != c.shape:
            raise ShapeError("u/w", c.shape, u.shape if u.shape != c.shape else w.shape)
        if abs(u @ u - 1) > 1e-9 or abs(w @ w - 1) > 1e-9 or abs(u @ w) > 1e-9:
            raise ConfigurationError("Arc axes u and w must be orthonormal")
        radius = as_scalar(self.radius, "radius")
        if radius <= 0:
            raise ConfigurationError(f"Arc radius must be > 0 [m], got {radius}")
        object.__setattr__(self, "radius", radius)
        for name in ("start_angle", "goal_angle"):
            object.__setattr__(self, name, as_scalar(getattr(self, name), name))
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "u", u)
        object.__setattr__(self, "w", w)
        object.__setattr__(self, "_angle", Quintic([self.start_angle], [self.goal_angle],
                                                   self.duration, self.t0))

    def __call__(self, t):
        th, thd, thdd = (x[0] for x in self._angle(t))
        c, s = np.cos(th), np.sin(th)
        R, u, w = self.radius, self.u, self.w
        radial = c * u + s * w
        tangent = -s * u + c * w
        return (self.center + R * radial, R * thd * tangent,
                R * thdd * tangent - R * thd**2 * radial)


@dataclass(frozen=True, eq=False)
class ConstantReference:
    """A constant reference (zero derivatives)."""

    value: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "value", _vec(self.value, "value"))

    def __call__(self, t):
        as_scalar(t, "t")  # (unused, but a bad time is refused as by the other references)
        z = np.zeros_like(self.value)
        return self.value.copy(), z, z.copy()


@dataclass(frozen=True, eq=False)
class StackedReference:
    """Concatenate references coordinate-wise, e.g. an x profile and a y profile.

    Example (the paper's impedance run, virtual x by LSPB and y by quintic):
        ``StackedReference(LSPB(0.41, 0.46, 1.0, 0.2), Quintic(-0.4, 0.4, 1.0))``
    """

    parts: tuple = field(default=())

    def __init__(self, *parts):
        if not parts:
            raise ConfigurationError(
                "StackedReference needs at least one reference, e.g. "
                "StackedReference(LSPB(0.41, 0.46, 1.0, 0.2), "
                "Quintic(-0.4, 0.4, 1.0))")
        for i, r in enumerate(parts):
            if not callable(r):
                raise ConfigurationError(
                    f"StackedReference part {i} must be a reference t -> (value, d/dt, d2/dt2), "
                    f"got "
                    f"{type(r).__name__}")
        object.__setattr__(self, "parts", tuple(parts))

    def __call__(self, t):
        outs = [evaluate(r, t, None, f"StackedReference part {i}")
                for i, r in enumerate(self.parts)]
        return tuple(np.concatenate([o[i] for o in outs]) for i in range(3))


@dataclass(frozen=True, eq=False)
class HoldOrientation:
    """A "pose" reference from a position reference and a fixed rotation.

    Returns (pin.SE3(R, p_d), (ṗ_d; 0), (p̈_d; 0)).

    Args:
        position: a position reference (3,) [m].
        rotation: the rotation to hold (3, 3), world from tip.
    """

    position: object
    rotation: np.ndarray

    def __post_init__(self):
        if not callable(self.position):
            raise ConfigurationError(
                f"HoldOrientation: 'position' must be a position reference t -> (p (3,), "
                f"dp/dt, d2p/dt2), got {type(self.position).__name__}")
        R = as_array(self.rotation, (3, 3), "rotation")
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-9 or np.linalg.det(R) < 0:
            raise ConfigurationError("HoldOrientation: 'rotation' must be a rotation matrix "
                                     "(orthonormal, det +1)")
        object.__setattr__(self, "rotation", R)

    def __call__(self, t):
        p, pd, pdd = evaluate(self.position, t, (3,), "position reference")
        z = _ZERO3
        return pin.SE3(self.rotation, p), np.concatenate((pd, z)), np.concatenate((pdd, z))


def evaluate(ref, t, shape, name: str):
    """Call a reference and validate its (value, d/dt, d²/dt²) output.

    Raises:
        KdgcError: not callable or wrong return structure.
        ShapeError / NonFiniteError: bad values (``shape=None`` accepts any 1-D shape).
    """
    if not callable(ref):
        raise KdgcError(f"{name} must be callable t -> (value, d/dt, d2/dt2), got {ref!r}")
    return _check_output(ref(t), shape, name)


_F64 = np.dtype(np.float64)
_INF = float("inf")


def _check_output(out, shape, name: str):
    """Validate a reference's (value, d/dt, d²/dt²) output (see :func:`evaluate`)."""
    if type(out) is tuple and len(out) == 3:  # fast path: three finite 1-D float arrays
        a, b, c = out
        if (type(a) is np.ndarray and type(b) is np.ndarray and type(c) is np.ndarray
                and a.ndim == 1 and a.dtype == _F64 and b.dtype == _F64 and c.dtype == _F64
                and a.shape == b.shape == c.shape and (shape is None or a.shape == shape)
                and a.dot(a) + b.dot(b) + c.dot(c) < _INF):
            return out
    if not (isinstance(out, tuple | list) and len(out) == 3):
        if isinstance(out, tuple | list):
            got = f"a {type(out).__name__} of length {len(out)}"
        else:
            got = f"a {type(out).__name__}"
        raise KdgcError(f"{name} must return a tuple of 3 (value, d/dt, d2/dt2), "
                        f"it returned {got}; return the value and its first two time "
                        "derivatives")
    names = (f"{name} value", f"{name} d/dt", f"{name} d2/dt2")
    # (a ragged list or text is refused with its own message, not by np.atleast_1d)
    val, d1, d2 = (np.atleast_1d(_real_array(x, shape or ("k",), nm))
                   for x, nm in zip(out, names, strict=True))
    if shape is None:
        shape = val.shape
        if len(shape) != 1:
            raise ShapeError(f"{name} value", ("k",), shape)
    return (as_array(val, shape, names[0]), as_array(d1, shape, names[1]),
            as_array(d2, shape, names[2]))


def evaluate_pose(ref, t, R_hold):
    """Evaluate a "pose" reference.

    Accepts (pin.SE3, twist (6,), acceleration (6,)) or a position reference
    (3,) whose orientation is held at ``R_hold``.

    Returns:
        (p_d (3,), R_d (3, 3), twist_d (6,), acc_d (6,)).
    """
    if not callable(ref):
        raise KdgcError(f"pose reference must be callable, got {ref!r}")
    if type(ref) is HoldOrientation:  # what its __call__ returns, without building an SE3
        p, pd, pdd = evaluate(ref.position, t, (3,), "position reference")
        return p, ref.rotation, np.concatenate((pd, _ZERO3)), np.concatenate((pdd, _ZERO3))
    out = ref(t)
    if isinstance(out, tuple | list) and len(out) == 3 and isinstance(out[0], pin.SE3):
        M, d1, d2 = out
        return (as_array(M.translation, (3,), "pose reference translation"),
                as_array(M.rotation, (3, 3), "pose reference rotation"),
                as_array(d1, (6,), "pose reference twist"),
                as_array(d2, (6,), "pose reference acceleration"))
    p, pd, pdd = _check_output(out, (3,), "pose reference (position only)")
    return p, R_hold, np.concatenate((pd, _ZERO3)), np.concatenate((pdd, _ZERO3))
