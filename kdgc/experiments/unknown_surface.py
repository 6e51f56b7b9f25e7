"""A surface the controller is not told (docs/unknown_surface.md): the Panda ("position"
task, hybrid law) holds 10 N while sliding at 5 cm/s on a surface its controller knows
only as a guess of the normal, :class:`kdgc.UnknownSurface`, next to the same run with the
true surface given.

The tip starts :data:`GAP` above the surface along the guess (straight down) at
:data:`START`; the slide is stated in plan view, as a user who does not know the surface
states it (a path of the horizontal plane, LSPB timing at :data:`SPEED`), and the
controller with an unknown surface tracks it in plan view (``plan_view``); the controller
given the surface tracks the same path lifted onto the surface. The surfaces
(:data:`CASES`): a plane tilted 30° about the slide's normal (the guess is the flat one),
a ball of radius 0.15 m (a circle of radius 5 cm in plan view: the normal 19.5° off the
vertical, turning all the way round), a cylinder of radius 0.1 m slid around it (±40°
about its top: 0.14 m of plan, as far as a 10 N push on its side goes) and along it (20°
off its top), and a sinusoidal height of 1 cm amplitude and 10 cm wavelength slid across
its waves (the normal swings ±32°, the radius of curvature 2.5 cm at the crests).

:func:`run` runs one case and :func:`metrics` measures it, from the first contact plus
:data:`SETTLE` to the slide's end: the angle between the estimated and the true normal at
the tip, the true normal force against 10 N, the tip's distance from its reference on the
surface (the plan-view point carried along the guess onto the surface); over the whole
contact, the least normal force (no loss of contact).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from kdgc.control.controllers import HybridController
from kdgc.control.null_objectives import Manipulability
from kdgc.control.policies import ContactLoss, NormalEstimate
from kdgc.control.references import LSPB, ConstantReference
from kdgc.control.unknown_surface import UnknownSurface
from kdgc.errors import ConfigurationError
from kdgc.experiments.metrics import acceptance_meta, check_acceptance
from kdgc.ik import solve_position
from kdgc.registry import load_robot
from kdgc.simulation import simulate
from kdgc.simulation.contact import SpringDamperContact
from kdgc.simulation.sensing import ForceSensor
from kdgc.surfaces import Cylinder, HeightField, Plane, Sphere

#: the task: the normal force [N], the slide's speed [m/s] and its blend [s], the length of
#: the slide [m], the tip's start [m] (world) and its gap above the surface [m]
FORCE, SPEED, BLEND, LENGTH = 10.0, 0.05, 0.2, 0.3
START, GAP = np.array([0.45, -0.15, 0.40]), 0.01
#: the slide's direction in plan view and the direction across it
ALONG, ACROSS = np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])
#: the guess: straight down (a table)
GUESS = np.array([0.0, 0.0, -1.0])
#: the contact: stiffness [N/m], damping [N s/m]; the sensor's noise σ [N]; the contact
#: test of the estimator and of the approach [N] (six σ above the noise)
STIFFNESS, DAMPING, NOISE, THRESHOLD = 1e5, 100.0, 0.5, 3.0
#: the approach speed along the guess [m/s]
APPROACH = 0.02
#: the blend of the force reference after the first contact [s] (ContactLoss.ramp: f_d
#: rises from the threshold to 10 N instead of stepping, which overshot to 15-18 N)
RAMP = 0.1
#: the metrics start SETTLE [s] after the first contact
SETTLE = 0.3
#: the issue's bounds: the normal's angle (mean, 95th percentile) [deg], the normal force's
#: RMS error [N], the distance from the reference [m], the angle 0.3 s after contact from a
#: 20° wrong guess [deg]
ACCEPTANCE = {"angle_mean_deg": 1.0, "angle_p95_deg": 3.0, "force_rms": 0.5,
              "distance_max": 1e-3, "guess_recovered_deg": 2.0}
#: the least normal force [N] of a run that did not lose the contact (the health report's
#: contact threshold, kdgc.simulation.report.CONTACT_THRESHOLD)
CONTACT_FORCE = 0.1
#: the cases
CASES = ("tilted", "sphere", "cylinder_around", "cylinder_along", "sine")


@dataclass(frozen=True)
class Case:
    """One surface: the true surface, the plan-view path c(s) (3,) [m] of the arc length s of
    the plan path [m], its length [m], and the surface's height z(x, y) [m] above a plan
    point (to lift the path onto it)."""

    surface: object
    path: object
    length: float
    height: object
    #: the plan-view path is the straight line p0 + s ALONG (a native LSPB reference)
    line: bool = True


def case(name: str, p0: np.ndarray) -> Case:
    """The case ``name`` (one of :data:`CASES`) for a tip starting at p0 (3,) [m]."""
    up = np.array([0.0, 0.0, 1.0])
    top = p0 - GAP * up  # the surface's point under the start

    def line(s):
        return p0 + s * ALONG

    if name == "tilted":
        a = np.radians(30.0)
        n = np.sin(a) * ALONG - np.cos(a) * up
        return Case(Plane(top, n), line, LENGTH,
                    lambda x, y: top[2] + (n[0] * (x - top[0]) + n[1] * (y - top[1])) / -n[2])
    if name == "sphere":
        r, rc = 0.15, 0.05
        c = p0 - rc * ALONG
        c[2] = top[2] - np.sqrt(r * r - rc * rc)
        return Case(Sphere(c, r), lambda s: c * [1, 1, 0] + [0, 0, p0[2]]
                    + rc * (np.cos(s / rc) * ALONG + np.sin(s / rc) * ACROSS), LENGTH,
                    lambda x, y: c[2] + np.sqrt(r * r - (x - c[0]) ** 2 - (y - c[1]) ** 2),
                    line=False)
    if name == "cylinder_around":
        r, th = 0.1, np.radians(40.0)
        c = p0 + r * np.sin(th) * ALONG
        c[2] = top[2] - r * np.cos(th)
        return Case(Cylinder(c, ACROSS, r), line, 2.0 * r * np.sin(th),
                    lambda x, y: c[2] + np.sqrt(r * r - (ALONG @ ([x, y, 0.0] - c)) ** 2))
    if name == "cylinder_along":
        r, th = 0.1, np.radians(20.0)
        c = p0 - r * np.sin(th) * ACROSS
        c[2] = top[2] - r * np.cos(th)
        return Case(Cylinder(c, ALONG, r), line, LENGTH,
                    lambda x, y: c[2] + np.sqrt(r * r - (ACROSS @ ([x, y, 0.0] - c)) ** 2))
    if name == "sine":
        return Case(sine_surface(top), line, LENGTH,
                    lambda x, y: top[2] + 0.01 * np.sin(2 * np.pi * (ALONG @ ([x, y, 0] - top))
                                                        / 0.1))
    raise ConfigurationError(f"unknown case {name!r}; the cases are {', '.join(CASES)}")


def sine_surface(origin, amplitude: float = 0.01, wavelength: float = 0.1,
                 along=ALONG, half_width: float = 0.06,
                 length: float = LENGTH + 0.06, spacing: float = 5e-4) -> HeightField:
    """The height z = z₀ + A sin(2π uᵀ(p − p₀)/λ) over the plane through ``origin`` (3,) [m]
    (u = ``along``, horizontal), material below, as a :class:`~kdgc.HeightField` over the
    slide's strip (``length`` along u from ``origin``, 3 cm before it, ``half_width`` to
    either side [m]: where the MuJoCo engine builds it)."""
    o, u = np.asarray(origin, dtype=float), np.asarray(along, dtype=float)
    k, A = 2.0 * np.pi / wavelength, amplitude

    def arg(x, y):
        return k * (u[0] * (x - o[0]) + u[1] * (y - o[1]))

    def height(x, y):
        return o[2] + A * np.sin(arg(x, y))

    def gradient(x, y):
        c = A * k * np.cos(arg(x, y))
        return c * u[0], c * u[1]

    def hessian(x, y):
        return -A * k * k * np.sin(arg(x, y)) * np.outer(u[:2], u[:2])

    w = np.array([-u[1], u[0]])
    ends = [o[:2] - 0.03 * u[:2] + a * w for a in (-half_width, half_width)]
    ends += [e + length * u[:2] for e in ends]
    lo, hi = np.min(ends, axis=0), np.max(ends, axis=0)
    return HeightField(height, gradient, hessian,
                       region=((lo[0], hi[0]), (lo[1], hi[1])), spacing=spacing,
                       material="below")


def arc_length(L: float, t: float):
    """The LSPB arc length s(t) [m] over L [m] at :data:`SPEED`, blends :data:`BLEND`: (s,
    ṡ, s̈)."""
    T, a = L / SPEED + BLEND, SPEED / BLEND
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t < BLEND:
        return 0.5 * a * t * t, a * t, a
    if t < T - BLEND:
        return 0.5 * a * BLEND ** 2 + SPEED * (t - BLEND), SPEED, 0.0
    if t < T:
        tt = T - t
        return L - 0.5 * a * tt * tt, a * tt, -a
    return L, 0.0, 0.0


def reference(c: Case, on_surface: bool, z0: float):
    """The position reference t ↦ (p_d, ṗ_d, p̈_d): the plan-view path at the height z0
    [m], or lifted onto the surface (central differences of 0.1 ms)."""
    h = 1e-4

    def pos(t):
        p = c.path(arc_length(c.length, t)[0]).copy()
        p[2] = c.height(p[0], p[1]) if on_surface else z0
        return p

    def ref(t):
        p, pp, pm = pos(t), pos(t + h), pos(t - h)
        return p, (pp - pm) / (2 * h), (pp - 2 * p + pm) / (h * h)

    return ref


def _case(name: str, p0: np.ndarray, length: float | None, guess_error: float):
    """(the :class:`Case` of ``name`` from the tip's start p0 (3,) [m], its slide ``length``
    [m] (None: the case's), the guess (3,) turned by ``guess_error`` [deg] about the slide)."""
    c = case(name, p0)
    if length is not None:
        c = replace(c, length=float(length))
    a = np.radians(guess_error)
    return c, np.cos(a) * GUESS + np.sin(a) * np.cross(ALONG, GUESS)


def setup(name: str, mu: float = 0.3, known: bool = False, guess_error: float = 0.0,
          flat: bool = False, noise: float = NOISE, seed: int = 1, bandwidth: float = 30.0,
          length: float | None = None, stiffness: float = STIFFNESS):
    """(robot, controller, contact, q0, duration [s], case, sensor, guess) of one run.

    Args:
        name: the surface (:data:`CASES`).
        mu: the surface's Coulomb friction coefficient.
        known: give the controller the true surface (the side-by-side run).
        guess_error: the guess turned by this angle [deg] about the slide's direction.
        flat: the ablation: the controller given the flat plane of the guess as if it were
            the surface (a known, wrong surface).
        noise: the force sensor's noise σ [N]; seed: its seed.
        bandwidth: the estimator's ω [rad/s].
        length: the plan-view length of the slide [m] (None: the case's; the ball's circle
            is as long, around from its start; around the cylinder, at most the case's).
        stiffness: the contact's K [N/m] (its damping stays :data:`DAMPING`).
    """
    robot = load_robot("panda", task="position")
    q0 = solve_position(robot, START, robot.q0)
    p0 = robot.compute(q0, np.zeros(robot.nv)).p.copy()
    c, guess = _case(name, p0, length, guess_error)
    if known:
        surf = c.surface
    elif flat:
        surf = Plane(p0 - GAP * np.array([0.0, 0.0, 1.0]), GUESS)
    else:
        surf = UnknownSurface(guess=guess, bandwidth=bandwidth, threshold=THRESHOLD)
    if c.line and not (known or flat):  # the plan-view line: compiled, no Python per step
        position = LSPB(p0, p0 + c.length * ALONG, c.length / SPEED + BLEND, BLEND)
    else:
        position = reference(c, known or flat, p0[2])
    ctrl = HybridController(
        robot, surf, position=position,
        force=ConstantReference([FORCE]), null=Manipulability(10.0),
        contact_loss=ContactLoss(threshold=THRESHOLD, approach_speed=APPROACH, ramp=RAMP),
        normal=NormalEstimate())
    contact = SpringDamperContact(c.surface, stiffness, DAMPING, friction=mu)
    duration = round(c.length / SPEED + BLEND + 0.6, 3)
    sensor = ForceSensor(noise_std=noise, seed=seed) if noise > 0 else None
    return robot, ctrl, contact, q0, duration, c, sensor, guess


def run(name: str, mu: float = 0.3, known: bool = False, engine="kdgc",
        guess_error: float = 0.0, flat: bool = False, noise: float = NOISE, seed: int = 1,
        bandwidth: float = 30.0, progress: bool = False, length: float | None = None,
        stiffness: float = STIFFNESS):
    """Run one case (:func:`setup`'s arguments; ``engine``: "kdgc" or "mujoco") and
    measure it: (the :class:`~kdgc.SimulationResult`, :func:`metrics`)."""
    robot, ctrl, contact, q0, duration, c, sensor, guess = setup(
        name, mu, known, guess_error, flat, noise, seed, bandwidth, length, stiffness)
    res = simulate(robot, ctrl, contact, q0=q0, duration=duration, sensor=sensor,
                   engine=engine, progress=progress)
    res.meta.update(case=name, mu=mu, known=known, flat=flat, guess_error_deg=guess_error)
    m = metrics(res, c, guess)
    res.meta["metrics"] = m
    res.meta["acceptance"] = acceptance_meta(check_acceptance(m, acceptance(known or flat)))
    return res, m


def acceptance(known: bool = False) -> dict:
    """The issue's bounds on one run, as :func:`kdgc.experiments.metrics.check_acceptance`
    takes them: the normal's angle (mean, 95th percentile) [°] for an unknown surface, the
    normal force's RMS error [N], the tip's largest distance from its reference [m] and no
    loss of contact (the least normal force at least :data:`CONTACT_FORCE`) for every
    run."""
    rows = {} if known else {"angle_mean_deg": ("<=", ACCEPTANCE["angle_mean_deg"]),
                             "angle_p95_deg": ("<=", ACCEPTANCE["angle_p95_deg"])}
    rows.update(force_rms=("<=", ACCEPTANCE["force_rms"]),
                distance_max=("<=", ACCEPTANCE["distance_max"]),
                force_min=(">=", CONTACT_FORCE))
    return rows


def on_surface(surface, p: np.ndarray, g: np.ndarray) -> np.ndarray:
    """The point of ``surface`` on the line p + λg (Newton on φ, from λ = 0)."""
    x = p.copy()
    for _ in range(30):
        phi = surface.phi(x)[0]
        slope = float(surface.jacobian(x)[0] @ g)
        if abs(slope) < 1e-9:
            break
        step = phi / slope
        x = x - step * g
        if abs(step) < 1e-12:
            break
    return x


def metrics(res, c: Case, guess: np.ndarray) -> dict:
    """The run's numbers (the module docstring): ``contact_time`` [s], ``angle_mean_deg``,
    ``angle_p95_deg``, ``angle_max_deg`` (None with a known surface), ``angle_at_settle_deg``
    (at the first contact plus :data:`SETTLE`), ``force_rms`` [N], ``force_min`` [N] (over
    the whole contact after its first 50 ms), ``distance_max``, ``distance_mean`` [m]."""
    D = res.diagnostics
    tr = traces(res, c, guess)
    fn, ang = tr["force"], tr["angle_deg"]
    # the first contact: the hybrid law's contact test, else the true normal force above it
    inc = (np.ravel(D["in_contact"]) > 0.5) if "in_contact" in D else fn > THRESHOLD
    if not inc.any():
        return {"contact_time": None}
    ic = int(np.flatnonzero(inc)[0])
    tc = float(res.t[ic])
    t_slide_end = c.length / SPEED + BLEND
    win = (res.t >= tc + SETTLE) & (res.t <= max(t_slide_end, tc + SETTLE))
    out = {"contact_time": tc}
    if ang is not None:
        out.update(angle_mean_deg=float(ang[win].mean()),
                   angle_p95_deg=float(np.percentile(ang[win], 95)),
                   angle_max_deg=float(ang[win].max()),
                   angle_at_settle_deg=float(ang[np.searchsorted(res.t, tc + SETTLE)]))
    out["force_rms"] = float(np.sqrt(np.mean((fn[win] - FORCE) ** 2)))
    out["force_min"] = float(fn[ic + 50:].min()) if ic + 50 < len(fn) else float("nan")
    d = tr["distance"][win]
    out["distance_max"], out["distance_mean"] = float(d.max()), float(d.mean())
    return out


def traces(res, c: Case, guess: np.ndarray) -> dict:
    """Per step: ``t`` [s], ``angle_deg`` (the estimate against the true normal; None with a
    known surface), ``force`` (the true normal force [N]), ``distance`` [m] (the tip from its
    reference on the surface: the plan-view point carried along the guess onto it), the
    series :func:`metrics` takes its numbers from."""
    n_true = np.array([c.surface.split(p).E_F[:, 0] for p in res.p])
    ang = None
    if "normal_hat" in res.diagnostics:
        dots = np.einsum("ij,ij->i", res.diagnostics["normal_hat"], n_true)
        ang = np.degrees(np.arccos(np.clip(dots, -1.0, 1.0)))
    ref = reference(c, False, float(res.p[0, 2]))
    pd = np.array([on_surface(c.surface, ref(float(t))[0], guess) for t in res.t])
    return {"t": res.t, "angle_deg": ang, "force": np.einsum("ij,ij->i", res.f[:, :3], n_true),
            "distance": np.linalg.norm(pd - res.p, axis=1)}


def figure(path=None, name: str = "tilted", mu: float = 0.3, engine="kdgc",
           results: dict | None = None, length: float | None = None):
    """The side-by-side figure: the controller given no surface and given the true one (and
    the flat-plane ablation) on one case: the normal's angle error, the normal force and the
    tip's distance from its reference, against time. Returns the matplotlib figure (saved
    to ``path`` when given).

    ``results``: the runs to draw, {"unknown": res, "known": res, "flat": res} (any of them;
    from :func:`run` with this case, μ and ``length``), instead of running the three."""
    import matplotlib

    if path is not None:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # key: (its label, setup()'s arguments, its line style and colour)
    kinds = {"unknown": ("unknown surface (estimated)", {}, "-", "C0"),
             "known": ("true surface given", {"known": True}, "--", "C1"),
             "flat": ("flat guess given (ablation)", {"flat": True}, ":", "C2")}
    runs = []
    for key, (label, kw, style, color) in kinds.items():
        if results is None:
            robot, ctrl, contact, q0, duration, c, sensor, guess = setup(
                name, mu, length=length, **kw)
            res = simulate(robot, ctrl, contact, q0=q0, duration=duration, sensor=sensor,
                           engine=engine)
        elif key in results:  # (its case from its start: the tip at q0, p0)
            res = results[key]
            c, guess = _case(name, res.p[0], length, res.meta.get("guess_error_deg", 0.0))
        else:
            continue
        runs.append((label, style, color, traces(res, c, guess)))
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for label, style, color, tr in runs:
        if tr["angle_deg"] is not None:
            ax[0].plot(tr["t"], tr["angle_deg"], style, color=color, lw=0.8, label=label)
        ax[1].plot(tr["t"], tr["force"], style, color=color, lw=0.8, label=label)
        ax[2].plot(tr["t"], 1e3 * tr["distance"], style, color=color, lw=0.8, label=label)
    ax[0].axhline(0.0, color="C1", ls="--", lw=0.8, label="true surface given (exact)")
    ax[0].set(ylabel="normal's angle error [°]", ylim=(0, 10))
    ax[1].set(ylabel="normal force [N]", ylim=(0, 20))
    ax[2].set(ylabel="distance from reference [mm]", xlabel="t [s]", yscale="log",
              ylim=(1e-3, 100))
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=7, loc="upper right")
    if results:  # (the engine the given runs ran on)
        engine = next(iter(results.values())).meta.get("engine", engine)
    ax[0].set_title(f"{name}, μ = {mu:g}, sensor σ = {NOISE} N, {engine} engine")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=90)
    return fig
