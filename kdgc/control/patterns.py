"""Patterns on a surface: paths given in the surface's own coordinates (u, v) [m], lifted
onto it and timed, as the controllers' position (or pose) references (docs/patterns.md).

A pattern is a path in the plane of the surface coordinates: :class:`Line`,
:class:`Polyline` (corners blended), :class:`Raster` (a boustrophedon of passes),
:class:`Circle` and :class:`Spiral`. :class:`SurfacePath` puts it on a surface through
a chart (u, v) ↦ p(u, v) ∈ {φ = 0} anchored at an origin on the surface, and times it by
a speed along the path, at rest at both ends:

    p(t) = p(w(s(t))),  ṗ = (∂p/∂w) w' ṡ,  p̈ = (∂p/∂w)(w'' ṡ² + w' s̈) + ∂²p/∂w² (w'ṡ, w'ṡ),

all exact (no finite differences). :class:`SurfacePose` adds the orientation for the
"pose" task: the tool keeps its attitude relative to the surface frame, so its axis
follows the surface normal (or a fixed tilt from it).

On a :class:`Plane`, :class:`Sphere` or :class:`Cylinder` (exact types) the compiled step
evaluates the path itself (``ctrl.step_path == "compiled"`` with no Python call per
step); on any other surface of one constraint (an :class:`ImplicitSurface`, a subclass)
the chart projects a planar lift onto the surface by Newton's method and the path is
evaluated in Python each step.

Compared by identity (``eq=False``), hashable, like the other references.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from kdgc._checks import _real_array, as_array, as_int, as_scalar
from kdgc.control import _pattern_kernel as K
from kdgc.errors import ConfigurationError, ShapeError, SurfaceMismatch
from kdgc.surfaces import Cylinder, Plane, Sphere, Surface

#: the kernel in plain Python (the compiled step compiles the same functions)
_evaluate, _timing, _pattern, _spiral_length = K.make(lambda f: f)

#: the default largest corner blend [m] (the geometry may allow less)
BLEND = 0.01
#: the default ramp of the speed at the start and at the stop [s]
RAMP = 0.2
#: the sphere chart's domain: geodesic distance from the origin below (π/2) R
SPHERE_REACH = 0.5 * math.pi
#: the projection chart's domain: the surface's normal within acos(0.2) ≈ 78° of the
#: chart's projection direction (the normal at the origin)
SLOPE_COS = 0.2
#: shortest segment of a polyline [m]
MIN_SEGMENT = 1e-9


def _point2(x, name: str) -> np.ndarray:
    return as_array(x, (2,), name).copy()


def _positive(x, name: str, what: str) -> float:
    x = as_scalar(x, name)
    if not x > 0.0:
        raise ConfigurationError(f"'{name}' must be > 0 {what}, got {x}")
    return x


class Pattern:
    """A path in surface coordinates (u, v) [m], parametrised by s [m] in [0, length].

    ``point(s)`` gives w(s) = (u, v), dw/ds and d²w/ds² (2,) each. The shipped patterns
    are encoded for the compiled step; a subclass is evaluated from the same encoding
    (its parameters), not from methods it overrides.
    """

    _kind: float
    _params: np.ndarray
    length: float

    def point(self, s):
        """(w, dw/ds, d²w/ds²) at arc length s [m] (held at the ends)."""
        s = min(max(as_scalar(s, "s"), 0.0), self.length)
        P = np.zeros(K.K_PAT + self._params.size)
        P[K.K_PATTERN] = self._kind
        P[K.K_PAT:] = self._params
        u, v, u1, v1, u2, v2 = _pattern(P, 0, s)
        return np.array([u, v]), np.array([u1, v1]), np.array([u2, v2])

    def _extent(self) -> float:
        """The largest |w| [m] on the path (a bound: the blends stay inside)."""
        raise NotImplementedError

    def _samples(self) -> int:
        """How many points check the path against a chart's domain."""
        return 256


def _polyline_params(pts: np.ndarray, blend):
    """(parameters, length, blend) of a polyline through ``pts`` (N, 2)."""
    seg = np.diff(pts, axis=0)
    lens = np.linalg.norm(seg, axis=1)
    short = np.flatnonzero(lens < MIN_SEGMENT)
    if short.size:
        i = int(short[0])
        raise ConfigurationError(
            f"points {i} and {i + 1} of the path are {lens[i]:.3g} m apart: a segment must "
            f"be at least {MIN_SEGMENT:g} m long; drop the repeated point")
    N = pts.shape[0]
    if N > 2:
        # corner j takes |s − S_j| < blend/2: the windows must stay apart and on the path
        limit = min(2.0 * lens[0], 2.0 * lens[-1], *(lens[1:-1].tolist() or [np.inf]))
        if blend is None:
            blend = min(BLEND, limit)
        else:
            blend = _positive(blend, "blend", "[m] (the corners' blend width along the path)")
            if blend > limit * (1 + 1e-12):
                raise ConfigurationError(
                    f"blend = {blend} m does not fit the path: the corners' blends must not "
                    f"overlap (at most the shortest inner segment, twice an end segment: "
                    f"{limit:.6g} m here); give blend <= {limit:.6g} m")
            blend = min(blend, limit)
    else:
        blend = 0.0 if blend is None else _positive(
            blend, "blend", "[m] (the corners' blend width along the path)")
    S = np.r_[0.0, np.cumsum(lens)]
    d = seg / lens[:, None]
    params = np.r_[float(N), blend, pts.ravel(), S, d.ravel()]
    return params, float(S[-1]), blend


@dataclass(frozen=True, eq=False)
class Polyline(Pattern):
    """Straight segments through ``points`` (N, 2) [m] in surface coordinates, each corner
    blended over ``blend`` [m] of path (a quintic blend of the direction: velocity and
    acceleration stay continuous; the path cuts the corner by (5/64)|d_j − d_{j−1}| blend,
    and the speed dips to cos(θ/2) of its value in the corner's middle, θ the turn).

    Args:
        points: N >= 2 points (u, v) [m]; consecutive points distinct.
        blend: the blend width [m] along the path (> 0); None: the largest the segments
            allow, at most 1 cm (:data:`BLEND`).
    """

    points: np.ndarray
    blend: float | None = None

    def __post_init__(self):
        pts = _real_array(self.points, ("N", 2), "points")
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
            raise ShapeError("points", ("N >= 2", 2), pts.shape,
                             hint="give the path's points as rows (u, v) [m]")
        pts = as_array(pts, pts.shape, "points").copy()
        params, length, blend = _polyline_params(pts, self.blend)
        pts.flags.writeable = False
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "blend", blend)
        object.__setattr__(self, "length", length)
        object.__setattr__(self, "_kind", K.POLYLINE)
        object.__setattr__(self, "_params", params)

    def _extent(self):
        return float(np.linalg.norm(self.points, axis=1).max())

    def _samples(self):
        return max(256, 16 * self.points.shape[0])


@dataclass(frozen=True, eq=False)
class Line(Pattern):
    """A straight line from ``start`` to ``end`` (u, v) [m] in surface coordinates."""

    start: np.ndarray
    end: np.ndarray

    def __post_init__(self):
        a, b = _point2(self.start, "start"), _point2(self.end, "end")
        params, length, _ = _polyline_params(np.array([a, b]), None)
        object.__setattr__(self, "start", a)
        object.__setattr__(self, "end", b)
        object.__setattr__(self, "length", length)
        object.__setattr__(self, "_kind", K.POLYLINE)
        object.__setattr__(self, "_params", params)

    def _extent(self):
        return float(max(np.linalg.norm(self.start), np.linalg.norm(self.end)))


@dataclass(frozen=True, eq=False)
class Raster(Pattern):
    """A boustrophedon: ``passes`` lines of length ``width`` [m], ``pitch`` [m] apart,
    run back and forth, joined by steps of ``pitch``; the corners blended as in
    :class:`Polyline` (by default over the pitch, at most 1 cm).

    Args:
        width: length of each pass [m] > 0.
        pitch: distance between passes [m] > 0.
        passes: number of passes, an integer >= 1.
        origin: start of the first pass (u, v) [m].
        direction: the first pass's direction (u, v) (any length); the passes stack to its
            left (+90° in (u, v)).
        blend: the corners' blend width [m] (<= pitch); None: min(pitch, 1 cm).
    """

    width: float
    pitch: float
    passes: int
    origin: np.ndarray = (0.0, 0.0)
    direction: np.ndarray = (1.0, 0.0)
    blend: float | None = None

    def __post_init__(self):
        width = _positive(self.width, "width", "[m] (the length of each pass)")
        pitch = _positive(self.pitch, "pitch", "[m] (the distance between passes)")
        passes = as_int(self.passes, "passes (the number of lines)", minimum=1)
        origin = _point2(self.origin, "origin")
        d = _point2(self.direction, "direction")
        nd = float(np.hypot(*d))
        if not nd > 0.0:
            raise ConfigurationError("Raster: 'direction' must be a non-zero (u, v) vector, "
                                     f"got {d.tolist()}; give the first pass's direction")
        d = d / nd
        side = np.array([-d[1], d[0]])
        pts = []
        for i in range(passes):
            a = origin + i * pitch * side
            ends = (a, a + width * d) if i % 2 == 0 else (a + width * d, a)
            pts.extend(ends)
        pts = np.array(pts)
        params, length, blend = _polyline_params(pts, self.blend)
        pts.flags.writeable = False
        for name, value in (("width", width), ("pitch", pitch), ("passes", passes),
                            ("origin", origin), ("direction", d), ("blend", blend),
                            ("points", pts), ("length", length), ("_kind", K.POLYLINE),
                            ("_params", params)):
            object.__setattr__(self, name, value)

    def _extent(self):
        return float(np.linalg.norm(self.points, axis=1).max())

    def _samples(self):
        return max(256, 16 * self.points.shape[0])


def _turns(x) -> float:
    turns = as_scalar(x, "turns")
    if turns == 0.0:
        raise ConfigurationError("'turns' must be non-zero (> 0 counter-clockwise in (u, v), "
                                 "< 0 clockwise), got 0")
    return turns


@dataclass(frozen=True, eq=False)
class Circle(Pattern):
    """A circle of ``radius`` [m] about ``center`` (u, v) [m], run ``turns`` times (> 0
    counter-clockwise in (u, v), < 0 clockwise; a fraction is an arc), from the angle
    ``start_angle`` [rad] (0: the point center + (radius, 0))."""

    center: np.ndarray
    radius: float
    turns: float = 1.0
    start_angle: float = 0.0

    def __post_init__(self):
        c = _point2(self.center, "center")
        r = _positive(self.radius, "radius", "[m]")
        turns = _turns(self.turns)
        a0 = as_scalar(self.start_angle, "start_angle")
        for name, value in (("center", c), ("radius", r), ("turns", turns),
                            ("start_angle", a0), ("length", 2.0 * math.pi * r * abs(turns)),
                            ("_kind", K.CIRCLE),
                            ("_params", np.r_[c, r, a0, math.copysign(1.0, turns)])):
            object.__setattr__(self, name, value)

    def _extent(self):
        return float(np.linalg.norm(self.center)) + self.radius

    def _samples(self):
        return max(256, int(64 * abs(self.turns)))


@dataclass(frozen=True, eq=False)
class Spiral(Pattern):
    """An Archimedean spiral about ``center`` (u, v) [m], its radius going linearly with
    the angle from ``r0`` to ``r1`` [m] over ``turns`` turns (> 0 counter-clockwise in
    (u, v), < 0 clockwise), from ``start_angle`` [rad]; run at the speed along its arc."""

    center: np.ndarray
    r0: float
    r1: float
    turns: float
    start_angle: float = 0.0

    def __post_init__(self):
        c = _point2(self.center, "center")
        r0, r1 = as_scalar(self.r0, "r0"), as_scalar(self.r1, "r1")
        if r0 < 0 or r1 < 0:
            raise ConfigurationError(f"Spiral radii must be >= 0 [m], got r0 = {r0}, r1 = {r1}")
        if abs(r1 - r0) <= 1e-9 * max(r0, r1, 1e-3):
            raise ConfigurationError(
                f"Spiral r0 = {r0} m and r1 = {r1} m are equal: that is a circle, give "
                "kdgc.Circle(center, radius, turns)")
        turns = _turns(self.turns)
        a0 = as_scalar(self.start_angle, "start_angle")
        Th = 2.0 * math.pi * abs(turns)
        bb = (r1 - r0) / Th
        params = np.r_[c, r0, bb, a0, math.copysign(1.0, turns), Th]
        length = _spiral_length(r0, bb, Th)
        for name, value in (("center", c), ("r0", r0), ("r1", r1), ("turns", turns),
                            ("start_angle", a0), ("length", length), ("_kind", K.SPIRAL),
                            ("_params", params)):
            object.__setattr__(self, name, value)

    def _extent(self):
        return float(np.linalg.norm(self.center)) + max(self.r0, self.r1)

    def _samples(self):
        return max(256, int(64 * abs(self.turns)))


# ------------------------------------------------------------------------- the charts
def _unit3(v, name) -> np.ndarray:
    v = as_array(v, (3,), name)
    n = float(np.linalg.norm(v))
    if not n > 0.0:
        raise ConfigurationError(f"'{name}' must be a non-zero vector, got {v.tolist()}")
    return v / n


def _tangent_axis(n, axis, default) -> np.ndarray:
    """e₁: ``axis`` (or ``default``) projected onto the plane normal to n, unit."""
    h = default if axis is None else _unit3(axis, "axis")
    e1 = h - h.dot(n) * n
    ne = float(np.linalg.norm(e1))
    if ne < 1e-6:
        raise ConfigurationError(
            f"'axis' {h.tolist()} is along the surface normal {n.tolist()} at the origin: "
            "give a direction along the surface (the chart's u axis)")
    return e1 / ne


def _default_axis(n) -> np.ndarray:
    """The world x axis, or the world z axis where the normal is within 25° of x."""
    return np.array([0.0, 0.0, 1.0]) if abs(n[0]) > 0.9 else np.array([1.0, 0.0, 0.0])


def _on_implicit(surface, p, name="origin"):
    """The point of φ = 0 reached from p by Newton steps along the gradient."""
    x = p.copy()
    for _ in range(60):
        phi = float(surface._phi(x)[0])
        g = surface._jacobian(x)[0]
        gg = float(g.dot(g))
        if not gg > 0.0:
            raise SurfaceMismatch(
                f"the surface's gradient vanishes at {x.tolist()} while projecting the "
                f"{name} onto it; give an {name} nearer the surface")
        step = phi / gg * g
        x = x - step
        if abs(phi) <= 1e-14 and float(np.abs(step).max()) <= 1e-15 * (1 + np.abs(x).max()):
            break
    if not abs(float(surface._phi(x)[0])) <= 1e-12:
        raise SurfaceMismatch(
            f"Newton's method did not reach the surface from the {name} {p.tolist()} "
            f"(phi = {float(surface._phi(x)[0]):.3g} m after 60 steps); give an {name} "
            "nearer the surface")
    return x


def _normal(surface, p) -> np.ndarray:
    g = surface._jacobian(p)[0]
    ng = float(np.linalg.norm(g))
    if not ng > 0.0:
        raise SurfaceMismatch(f"the surface's gradient vanishes at {p.tolist()}: it has no "
                              "normal there; move the origin")
    return g / ng


@dataclass(frozen=True, eq=False)
class SurfacePath:
    """A pattern on a surface, timed: a position reference t ↦ (p, ṗ, p̈) (3,) [m, m/s,
    m/s²], world frame, the point on the surface (φ(p) = 0) at every t.

    The chart (docs/patterns.md) is anchored at ``origin`` projected onto the surface, with
    the u axis along ``axis`` projected onto the tangent plane there and (e₁, e₂, N)
    right-handed, N = −n the surface's outward normal (n = E_F, into the material): seen
    from the robot's side, u to the right, v up, as on a sheet of paper.

    * :class:`Plane`: p = o + u e₁ + v e₂ (an isometry).
    * :class:`Sphere`: geodesic normal coordinates at o (the exponential map): the point
      at geodesic distance ρ = |w| from o in the direction of w = u e₁ + v e₂. Distances
      from o are exact, lengths across them shrink by sin(ρ/R)/(ρ/R); the pattern must stay
      within ρ < (π/2) R (the hemisphere about o, scale >= 2/π).
    * :class:`Cylinder`: the developed cylinder (an isometry): arc along the circumference ×
      along the axis, in any direction ``axis`` gives (default: u around the
      circumference, v along the cylinder's axis).
    * any other surface of one constraint in 3-D (:class:`ImplicitSurface`, a subclass):
      the planar lift o + u e₁ + v e₂ moved along the normal at o onto φ = 0 (Newton on
      φ); evaluated in Python each step. Its derivatives from the implicit function
      theorem use φ's gradient and Hessian; the surface must stay within 78° of the tangent
      plane at o.

    The timing: s(t) runs over the pattern's length L at ``speed`` V, from rest at ``t0``
    to rest at t0 + duration, duration = L/V + ramp: the speed goes up as V σ((t −
    t0)/ramp) (σ the quintic smoothstep, so ṡ, s̈ continuous) and down alike; the path is
    held at its ends outside. The speed is V along the pattern in (u, v): on the surface
    too for the plane and the cylinder, within the sphere chart's scale there.

    Args:
        surface: the surface (3-D, one constraint).
        pattern: :class:`Line`, :class:`Polyline`, :class:`Raster`, :class:`Circle` or
            :class:`Spiral`, in surface coordinates [m].
        speed: V [m/s] > 0.
        origin: the chart's origin (3,) [m], world frame, projected onto the surface (the
            point of (u, v) = (0, 0)).
        axis: the direction (3,) of the u axis at the origin, world frame (projected onto
            the tangent plane); None: the world x axis (z where the normal is within 25° of
            x); on a cylinder, around the circumference.
        ramp: the time of the speed's ramps [s] > 0 (its peak acceleration 1.875 V/ramp).
        t0: start time [s].

    Raises:
        ConfigurationError: a bad value, a pattern leaving the chart's domain, a path
            shorter than the ramps take (V · ramp).
        SurfaceMismatch: the surface is not a 3-D surface of one constraint, or the
            origin cannot be projected onto it.
    """

    surface: Surface
    pattern: Pattern
    speed: float
    origin: np.ndarray
    axis: np.ndarray | None = None
    ramp: float = RAMP
    t0: float = 0.0

    def __post_init__(self):
        surf, pat = self.surface, self.pattern
        if not isinstance(surf, Surface):
            raise ConfigurationError(
                f"SurfacePath: 'surface' must be a kdgc surface (Plane, Sphere, Cylinder, "
                f"ImplicitSurface), got {type(surf).__name__}")
        if surf.k != 1 or surf.dim not in (3, None):
            raise SurfaceMismatch(
                f"SurfacePath needs a surface of one constraint in 3-D, got "
                f"{type(surf).__name__} (k = {surf.k}, dim = {surf.dim}); a pattern is drawn "
                "on a surface, not on a curve or an intersection")
        if not isinstance(pat, Pattern):
            raise ConfigurationError(
                f"SurfacePath: 'pattern' must be kdgc.Line, Polyline, Raster, Circle or "
                f"Spiral, got {type(pat).__name__}; for another path give a position "
                "reference t -> (p, dp/dt, d2p/dt2)")
        V = _positive(self.speed, "speed", "[m/s] (the speed along the path)")
        ramp = _positive(self.ramp, "ramp", "[s] (the time of the speed's ramps)")
        t0 = as_scalar(self.t0, "t0")
        origin = as_array(self.origin, (3,), "origin").copy()
        L = pat.length
        if L < V * ramp:
            raise ConfigurationError(
                f"the pattern is {L:.6g} m long, shorter than the ramps take at {V} m/s "
                f"(speed x ramp = {V * ramp:.6g} m); give ramp <= {L / V:.6g} s or a speed "
                f"<= {L / ramp:.6g} m/s")
        chart, block, o, n, e1 = self._chart(surf, origin)
        e2 = np.cross(-n, e1)
        F0 = np.column_stack((e1, np.cross(n, e1), n))
        P = np.zeros(K.K_PAT + pat._params.size)
        P[K.K_CHART], P[K.K_PATTERN] = chart, pat._kind
        P[K.K_SPEED], P[K.K_RAMP], P[K.K_T0] = V, ramp, t0
        P[K.K_LENGTH], P[K.K_DURATION] = L, L / V + ramp
        P[K.K_FRAME:K.K_FRAME + 9] = F0.ravel()
        P[K.K_CH:K.K_CH + block.size] = block
        P[K.K_PAT:] = pat._params
        P.flags.writeable = False
        for name, value in (("speed", V), ("ramp", ramp), ("t0", t0), ("origin", o),
                            ("axis", e1), ("_e2", e2), ("_n0", n), ("_F0", F0), ("_par", P),
                            ("native", chart != _IMPLICIT)):
            object.__setattr__(self, name, value)
        self._check_domain()

    # ---------------------------------------------------------------- the chart
    def _chart(self, surf, origin):
        """(chart code, chart block, origin on the surface, normal n, e₁)."""
        cls = type(surf)
        if cls is Plane:
            n = surf.normal
            o = origin - (n.dot(origin) - surf.offset) * n
            e1 = _tangent_axis(n, self.axis, _default_axis(n))
            return K.PLANE, np.r_[o, e1, np.cross(-n, e1)], o, n, e1
        if cls is Sphere:
            x = origin - surf.center
            rho = float(np.linalg.norm(x))
            if not rho > 1e-9 * surf.radius:
                raise SurfaceMismatch("SurfacePath: the origin is at the sphere's center; give "
                                      "a point on (or near) the sphere")
            rh = x / rho
            o = surf.center + surf.radius * rh
            n = -surf.sign * rh
            e1 = _tangent_axis(n, self.axis, _default_axis(n))
            e2 = np.cross(-n, e1)
            R = surf.radius
            return (K.SPHERE, np.r_[surf.center, R, rh, np.cross(rh, e1) / R,
                                    np.cross(rh, e2) / R], o, n, e1)
        if cls is Cylinder:
            a = surf.axis
            c0 = surf.point + a * a.dot(origin - surf.point)
            x = origin - c0
            rho = float(np.linalg.norm(x))
            if not rho > 1e-9 * surf.radius:
                raise SurfaceMismatch("SurfacePath: the origin is on the cylinder's axis; give "
                                      "a point on (or near) the cylinder")
            rh = x / rho
            R = surf.radius
            o = c0 + R * rh
            n = -surf.sign * rh
            e1 = _tangent_axis(n, self.axis, np.cross(a, -n))
            e2 = np.cross(-n, e1)
            th = np.cross(a, rh)
            return (K.CYLINDER, np.r_[c0, R, rh, th, a, e1.dot(th), e2.dot(th), e1.dot(a),
                                      e2.dot(a)], o, n, e1)
        o = _on_implicit(surf, origin)
        n = _normal(surf, o)
        e1 = _tangent_axis(n, self.axis, _default_axis(n))
        return _IMPLICIT, np.r_[o, e1, np.cross(-n, e1), n], o, n, e1

    def _check_domain(self):
        surf, pat = self.surface, self.pattern
        if type(surf) is Sphere:
            reach = pat._extent()
            limit = SPHERE_REACH * surf.radius
            if reach >= limit:
                raise ConfigurationError(
                    f"the pattern reaches {reach:.6g} m from the chart's origin, beyond the "
                    f"sphere chart's domain (geodesic distance < (pi/2) R = {limit:.6g} m, the "
                    "hemisphere about the origin); shrink the pattern or move the origin "
                    "nearer its middle")
        elif not self.native:  # the projection chart: try it along the path
            for s in np.linspace(0.0, pat.length, pat._samples()):
                w = pat.point(s)[0]
                self._lift(w, np.zeros(2), np.zeros(2), where=f"s = {s:.6g} m of the path")

    def _lift(self, w, wd, wdd, where):
        """The projection chart: (p, ṗ, p̈) of w, ẇ, ẅ (2,) each."""
        surf, n0 = self.surface, self._n0
        E = np.column_stack((self.axis, self._e2))
        p0 = self.origin + E.dot(w)
        lam = 0.0
        for _ in range(60):
            p = p0 + lam * n0
            phi = float(surf._phi(p)[0])
            g = surf._jacobian(p)[0]
            gn = float(g.dot(n0))
            if not gn > SLOPE_COS * float(np.linalg.norm(g)):
                raise ConfigurationError(
                    f"the pattern leaves the chart's domain at {where}: the surface turns more "
                    f"than {math.degrees(math.acos(SLOPE_COS)):.0f} deg from the tangent plane "
                    "at the origin (or away from it); shrink the pattern or move the origin")
            step = phi / gn
            lam -= step
            if abs(step) <= 1e-15 * (1.0 + abs(lam)) and abs(phi) <= 1e-13:
                break
        p = p0 + lam * n0
        g = surf._jacobian(p)[0]
        gn = float(g.dot(n0))
        if not (abs(float(surf._phi(p)[0])) <= 1e-12 and gn > SLOPE_COS * np.linalg.norm(g)):
            raise ConfigurationError(
                f"the pattern leaves the chart's domain at {where}: Newton's method does not "
                "reach the surface along its normal at the origin; shrink the pattern or move "
                "the origin")
        Ewd, Ewdd = E.dot(wd), E.dot(wdd)
        pd = Ewd - (g.dot(Ewd) / gn) * n0          # g·ṗ = 0
        H = surf._hessian(p)[0]
        pdd = Ewdd - ((pd.dot(H.dot(pd)) + g.dot(Ewdd)) / gn) * n0  # ṗᵀHṗ + g·p̈ = 0
        return p, pd, pdd

    # ---------------------------------------------------------------- the path
    @property
    def length(self) -> float:
        """The pattern's length L [m] (in surface coordinates)."""
        return self.pattern.length

    @property
    def duration(self) -> float:
        """L/V + ramp [s]: the path runs from t0 to t0 + duration."""
        return float(self._par[K.K_DURATION])

    def _evaluate(self, t) -> np.ndarray:
        out = np.empty(K.NOUT)
        _evaluate(self._par, 0, t, out)
        return out

    def __call__(self, t):
        t = as_scalar(t, "t")
        if self.native:
            out = self._evaluate(t)
            return out[0:3], out[3:6], out[6:9]
        s, sd, sdd = _timing(self._par, 0, t)
        u, v, u1, v1, u2, v2 = _pattern(self._par, 0, s)
        return self._lift(np.array([u, v]), np.array([u1, v1]) * sd,
                          np.array([u2 * sd * sd + u1 * sdd, v2 * sd * sd + v1 * sdd]),
                          where=f"t = {t:g} s")

    def frame(self, t):
        """The surface frame at the path's point at t: (F (3, 3), ω (3,), α (3,)): F =
        [e₁ | n × e₁ | n] (world from surface, n the normal into the material, e₁ the u
        axis carried along), its angular velocity [rad/s] and acceleration [rad/s²], world
        axes. On the shipped surfaces only (the projection chart's frame would need ∇³φ)."""
        t = as_scalar(t, "t")
        if not self.native:
            raise ConfigurationError(_NO_FRAME.format(type(self.surface).__name__))
        out = self._evaluate(t)
        return out[9:18].reshape(3, 3), out[18:21], out[21:24]

    @property
    def start(self) -> np.ndarray:
        """The path's first point (3,) [m] (where the tip should be at t0)."""
        return self(self.t0)[0].copy()

    @property
    def end(self) -> np.ndarray:
        """The path's last point (3,) [m]."""
        return self(self.t0 + self.duration)[0].copy()


_IMPLICIT = 3.0
_NO_FRAME = ("the surface frame's angular acceleration on a {} needs the third derivatives "
             "of phi, which a surface does not give: follow the normal on a Plane, Sphere or "
             "Cylinder, or hold the orientation (kdgc.HoldOrientation(path, R))")


@dataclass(frozen=True, eq=False)
class SurfacePose:
    """A "pose" reference from a :class:`SurfacePath`: the tool keeps its attitude relative
    to the surface frame, so its axis follows the surface normal (or a fixed tilt from
    it): R_d(t) = F(t) T, T = F(t₀)ᵀ R₀ constant, F the path's :meth:`SurfacePath.frame`.

    Returns (pin.SE3(R_d, p_d), (ṗ_d; ω_d), (p̈_d; α_d)) (world axes, as the pose task reads
    a reference: docs/conventions.md §1).

    Args:
        path: the position along the surface (a Plane, Sphere or Cylinder).
        rotation: R₀ (3, 3), world from tip, at the path's start; None: the surface frame
            itself (the tip's z axis along the normal into the material, its x axis along
            the pattern's u axis).
    """

    path: SurfacePath
    rotation: np.ndarray | None = None

    def __post_init__(self):
        path = self.path
        if not isinstance(path, SurfacePath):
            raise ConfigurationError(
                f"SurfacePose: 'path' must be a kdgc.SurfacePath, got {type(path).__name__}")
        if not path.native:
            raise ConfigurationError(_NO_FRAME.format(type(path.surface).__name__))
        F = path.frame(path.t0)[0]
        if self.rotation is None:
            R = F.copy()
        else:
            R = as_array(self.rotation, (3, 3), "rotation").copy()
            if np.abs(R.T @ R - np.eye(3)).max() > 1e-9 or np.linalg.det(R) < 0:
                raise ConfigurationError("SurfacePose: 'rotation' must be a rotation matrix "
                                         "(orthonormal, det +1)")
        tool = F.T @ R
        R.flags.writeable = False
        tool.flags.writeable = False
        object.__setattr__(self, "rotation", R)
        object.__setattr__(self, "tool", tool)

    def __call__(self, t):
        t = as_scalar(t, "t")
        out = self.path._evaluate(t)
        R = out[9:18].reshape(3, 3).dot(self.tool)
        return (pin.SE3(R, out[0:3].copy()), np.concatenate((out[3:6], out[18:21])),
                np.concatenate((out[6:9], out[21:24])))
