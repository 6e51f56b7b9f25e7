"""Health report of a run: is any number of a :class:`kdgc.SimulationResult` out of bounds?

:func:`health_report` (or ``res.report()``) works for any robot, surface and
controller. It reads the controller's per-step diagnostics (:mod:`kdgc.control.diagnostics`)
where the run has them, and the run's own arrays (τ, f, ṗ) otherwise; a value whose
data are missing (a plain callable controller, a run without a surface, an
impedance run for the force values, a result loaded from a file without its robot)
is not computed and not flagged.

=====================  ======  =======  ===================================================
name                   unit    over     value
=====================  ======  =======  ===================================================
incomplete             s       t>=0     time of the run not simulated: ``meta["duration"]``
                                        − the last sample's t (0 for a complete run; the
                                        whole duration for a run that stopped at t = 0;
                                        nan, flagged, where neither is known)
tangent_err_max        m       t>=win   max ‖E_P E_Pᵀ e‖ (diagnostic ``tangent_err``)
force_err_max          N       t>=win   max ‖f_F − f_F,d‖ (``f_F`` against ``f_F_d``)
force_err_end          N       t=end    ‖f_F − f_F,d‖ at the last sample
null_err_max           rad/s   t>=win   max ‖P_null(g − q̇)‖ (``null_err``)
null_err_end           rad/s   t=end    ``null_err`` at the last sample
peak_force             N       t>=0     max ‖f‖ of the contact force the robot applies
                                        (``res.f``), from the first sample; checked
                                        against max(5 N, 1.5 max_t ‖f_F,d‖) in a run
                                        with a force reference
impact_speed           m/s     t>=0     speed along the contact normal at the first sample
                                        with a contact force (‖``rdot_F``‖ there, else
                                        ‖n_φᵀṗ‖ with the unit normals n_φ of
                                        ``res.surface`` at ``res.p``)
effort_ratio_max       —       t>=0     max over joints and samples of |τ| / effort limit
effort_limit           —       t>=0     the same, checked (≤ 1: within the limits)
contact_lost           s       t>=0     time with a force demanded (``f_F_d`` > 1 N) while
                                        the force measured along E_F (``f_F``) is ≤
                                        :data:`CONTACT_THRESHOLD`, after the first contact
                                        (a surface task's run: in its press, pattern and
                                        retract phases only, ``diagnostics["phase"]``)
saturated_fraction     —       t>=0     share of samples where the controller clipped τ
stuck_time             s       t>=0     time the controller's stuck-arm detector was on
                                        (diagnostic ``stuck``: the arm did not move as
                                        commanded)
ringing_time           s       t>=0     time the controller's force-loop monitor saw a
                                        growing oscillation or a bouncing contact
                                        (diagnostic ``ringing``)
force_unexplained      N       t>=0     median of ‖f_obs − f‖, the force the controller's
                                        force observer finds from the model against the
                                        sensor's (diagnostic ``f_unexplained``): a few
                                        newtons held through a run is a sensor bias or an
                                        unmodelled payload; reported, not checked (named
                                        in the end-of-run warning, see warning_message)
=====================  ======  =======  ===================================================

"over" is the span of samples a value is taken over (:data:`SPANS`; the printed table
shows it): the tracking errors' ``*_max`` skip the *settling window* (``window``, 0.1 s
by default: the start-up transient of the errors, which start wherever the arm is),
``*_end`` is the last sample, and everything that can hurt the arm or its environment
— the effort, the peak force, the impact — is judged over the whole run from t = 0: a
start-up spike of the torques or of the force is as real as a late one (the usual cause:
a force reference that starts above zero with the tip already on the surface, a force
step; ramp the force reference from zero). ``effort_ratio_max`` is the same number as
``effort_limit`` (earlier releases took ``effort_limit`` after the window only); it is kept,
unchecked, so that tables written before keep their column.

A run that did not reach its end (``meta["complete"]`` False: the samples up to a
divergence, ``exc.result`` of :class:`kdgc.SimulationDiverged`) is never ok:
``incomplete`` is flagged. So is a result without any sample.

The force values are those of the hybrid controller (``f_F_d``; kdgc's impedance
controller has no force reference). ``f_F`` is the force the controller used: the
measurement, filtered when the controller has a force filter, and as given by the
sensor model when ``simulate`` had one. Joints whose effort limit is inf or 0 (none
given in the URDF) are skipped. ``contact_lost`` counts from the first sample where
every force direction is in contact: a run that never touched the surface has no
``contact_lost`` value.

The windowed values share the windows of :mod:`kdgc.experiments.metrics` (a sample at
t counts when t ≥ window − 1e-12 s) and its per-joint peak |τ|. The effort limits are the
result's ``effort_limit`` (the robot's, saved with the result, so that a loaded run is
judged like the run itself), else its robot's.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from kdgc._checks import as_scalar
from kdgc.errors import ConfigurationError, KdgcError, KdgcWarning
from kdgc.simulation.samples import max_or_nan as _max
from kdgc.simulation.samples import peak_abs as _peak
from kdgc.simulation.samples import window_mask as _window
from kdgc.simulation.timing import format_timing
from kdgc.surfaces import Surface

#: unit of every value [SI]
UNITS = {
    "incomplete": "s", "tangent_err_max": "m", "force_err_max": "N", "force_err_end": "N",
    "null_err_max": "rad/s", "null_err_end": "rad/s", "peak_force": "N",
    "impact_speed": "m/s", "effort_ratio_max": "-", "effort_limit": "-",
    "contact_lost": "s", "saturated_fraction": "-", "link_contact_depth": "m",
    "stuck_time": "s", "ringing_time": "s", "force_unexplained": "N",
}

#: default bounds (a value above its bound is flagged; None: reported, not checked).
#: ``force_err_end``: None here stands for max(:data:`FORCE_ERR_END_ABS`,
#: :data:`FORCE_ERR_END_REL` · ‖f_F,d‖ at the end), computed per run.
DEFAULT_BOUNDS = {
    "incomplete": 0.0,          # [s] a run that stopped before its end is never ok
    "tangent_err_max": 1e-3,    # [m]
    "force_err_max": None,      # [N] (impacts and force steps make it large by design)
    "force_err_end": None,      # [N] see FORCE_ERR_END_ABS, FORCE_ERR_END_REL
    "null_err_max": None,       # [rad/s]
    "null_err_end": 0.1,        # [rad/s]
    "peak_force": None,         # [N] see PEAK_FORCE_ABS, PEAK_FORCE_REL
    "impact_speed": None,       # [m/s]
    "effort_ratio_max": None,   # [-] the same as effort_limit, not checked
    "effort_limit": 1.0,        # [-] |τ| at most the URDF effort limit, from t = 0
    "contact_lost": 0.01,       # [s]
    "saturated_fraction": None,  # [-]
    "link_contact_depth": 0.0,  # [m] a link (not the tool) inside the surface (MuJoCo)
    "stuck_time": 0.0,          # [s] the arm did not move as commanded (a blocked joint)
    "ringing_time": 0.0,        # [s] the force loop rang with a growing amplitude, bounced
    "force_unexplained": None,  # [N] a sensor bias, an unmodelled payload: reported
}

#: the median ‖f_obs − f‖ [N] above which the end-of-run warning of a run it flags for
#: another reason names a sensor bias or an unmodelled payload as a likely cause
FORCE_UNEXPLAINED_HINT = 2.0

#: default bound of ``force_err_end``: the larger of 1 N and 5 % of the demanded force
FORCE_ERR_END_ABS = 1.0  # [N]
FORCE_ERR_END_REL = 0.05  # [-]

#: default bound of ``peak_force`` in a run with a force reference: the larger of 5 N and
#: 1.5 times the largest force demanded, max_t ‖f_F,d‖ (the paper's wall run: 50.0 N against
#: 75 N; its start, a force step to 10 N by design, peaks at 18.1 N); without a force
#: reference (an impedance run, free space) the peak force is reported, not checked
PEAK_FORCE_ABS = 5.0  # [N]
PEAK_FORCE_REL = 1.5  # [-]

#: name → the samples a value is taken over: "window" (t ≥ the settling window), "end"
#: (the last sample) or "run" (every sample from t = 0); the table prints it
SPANS = {
    "incomplete": "run", "tangent_err_max": "window", "force_err_max": "window",
    "force_err_end": "end", "null_err_max": "window", "null_err_end": "end",
    "peak_force": "run", "impact_speed": "run", "effort_ratio_max": "run",
    "effort_limit": "run", "contact_lost": "run", "saturated_fraction": "run",
    "link_contact_depth": "run", "force_unexplained": "run",
}

#: a force direction is in contact while the force measured along it exceeds this [N]
CONTACT_THRESHOLD = 0.1
#: the first contact is the first sample from which the contact holds this many samples
CONTACT_HOLD = 10

#: the flags :func:`kdgc.simulate` warns about at the end of a run
WARN_FLAGS = ("effort_limit", "peak_force", "contact_lost", "link_contact_depth")


@dataclass(frozen=True)
class HealthReport:
    """The checks of one run (see :mod:`kdgc.simulation.report` for every value).

    Attributes:
        ok: True when no value is out of bounds.
        flags: names of the values out of bounds, in the order of :data:`UNITS`.
        values: name → value [SI units, see :data:`UNITS`] of every value computed.
        bounds: name → the bound the value was checked against (value ≤ bound is
            ok), or None where it is only reported.
        window: the settling window [s]: the start-up time excluded from the tracking
            errors' ``*_max`` values (:data:`SPANS`; the effort and the force are judged
            from t = 0).
        timing: the control loop's timing (``meta["timing"]``, kdgc.simulation.timing),
            printed after the table, or None.
        phases: a surface task's phase change times [s] (``meta["phases"]``: phase name
            → time, None where not reached), printed after the table, or None.
    """

    ok: bool
    flags: tuple
    values: dict
    bounds: dict
    window: float = 0.1
    timing: dict | None = None
    phases: dict | None = None

    @property
    def units(self) -> dict:
        """name → unit of every value computed."""
        return {name: UNITS[name] for name in self.values}

    def span(self, name: str) -> str:
        """The samples value ``name`` is taken over, as printed: "t>=0" (the whole run),
        "t>=<window>s" (after the settling window) or "t=end" (the last sample)."""
        kind = SPANS.get(name, "run")
        return {"window": f"t>={self.window:g}s", "end": "t=end"}.get(kind, "t>=0")

    def __str__(self) -> str:
        head = "ok" if self.ok else "FLAGGED: " + ", ".join(self.flags)
        lines = [f"health report (settling window {self.window:g} s): {head}",
                 f"  {'name':<20}{'value':>12}  {'unit':<7}{'over':<10}{'bound':<14}status"]
        for name, val in self.values.items():
            bound = self.bounds.get(name)
            if bound is None:
                sbound, status = "-", "-"
            else:
                sbound = f"<= {bound:.4g}"
                status = "FLAG" if name in self.flags else "ok"
            lines.append(f"  {name:<20}{val:>12.4g}  {self.units.get(name, ''):<7}"
                         f"{self.span(name):<10}{sbound:<14}{status}")
        if "incomplete" in self.flags:
            lines.append("  (the run did not reach its end: meta['complete'] is not True; the "
                         "values cover the samples it has)")
        if not self.values:
            lines.append("  (no value could be computed from this run)")
        if self.phases:
            lines.append("surface task phases from t = " + ", ".join(
                f"{name} {'-' if when is None else f'{when:.4g} s'}"
                for name, when in self.phases.items()))
        if self.timing:
            lines.append(format_timing(self.timing))
        return "\n".join(lines)


# ------------------------------------------------------------------ the pieces
def _diag(res, key: str):
    """Diagnostic ``key`` as a float array (T, ...) of the run, or None if it has none."""
    a = (getattr(res, "diagnostics", None) or {}).get(key)
    if a is None:
        return None
    a = np.asarray(a, dtype=float)
    return a if a.ndim >= 1 and a.shape[0] == len(res.t) else None


def _force_pair(res):
    """(f_F, f_F_d) as (T, k) arrays with k ≥ 1, or None (no force reference)."""
    f_F, f_d = _diag(res, "f_F"), _diag(res, "f_F_d")
    if f_F is None or f_d is None or f_F.size != f_d.size:
        return None
    T = len(res.t)  # (T, k) by the trailing shape: reshape(0, -1) cannot infer k
    f_F = f_F.reshape(T, int(np.prod(f_F.shape[1:], dtype=int)))
    f_d = f_d.reshape(T, f_F.shape[1])
    return (f_F, f_d) if f_F.shape[1] > 0 else None


def _effort_ratios(res, after: np.ndarray):
    """Per-joint peak |τ|/effort limit over the run and for ``after`` (n,) each, nan where
    the joint has no limit (inf or 0) or ``after`` holds no sample; None without limits
    (neither the result's nor a robot's) or without any finite one."""
    lim = _effort_limits(res)
    if lim is None:
        return None
    tau = np.asarray(res.tau, dtype=float)
    if tau.ndim != 2 or lim.shape != (tau.shape[1],) or len(tau) == 0:
        return None
    has = np.isfinite(lim) & (lim > 0)
    if not has.any():
        return None
    safe = np.where(has, lim, 1.0)
    run = np.where(has, _peak(tau) / safe, np.nan)
    aft = np.where(has, _peak(tau[after]) / safe, np.nan)
    return run, aft


def _effort_limits(res) -> np.ndarray | None:
    """The joint effort limits [N m] the run is judged by: the result's (saved with it),
    else its robot's, else None."""
    lim = getattr(res, "effort_limit", None)
    if lim is None:
        robot = getattr(res, "robot", None)
        lim = None if robot is None else robot.effort_limit
    return None if lim is None else np.asarray(lim, dtype=float).ravel()


def _incomplete(res, t: np.ndarray) -> float | None:
    """Time of the run not simulated [s] (0 for a complete run), nan where a run stopped
    (or has no sample) and its duration is unknown, None where nothing says (a result
    built by hand, without ``meta["complete"]``, with samples)."""
    meta = res.meta if isinstance(getattr(res, "meta", None), dict) else {}
    complete = meta.get("complete")
    if complete is True and len(t):
        return 0.0
    if complete is None and len(t):
        return None
    try:
        duration = float(meta.get("duration", np.nan))
    except (TypeError, ValueError):
        duration = float("nan")
    missing = duration - float(t[-1]) if len(t) else duration
    # a stopped run (or one without samples) is never ok, whatever its last time says
    return missing if missing > 0.0 else float("nan")


#: the demanded force along E_F [N] above which a sample without contact counts as lost: a
#: force ramped from zero asks for less at its start than the contact test can see
LOST_DEMAND = 1.0


#: the phases of a surface task (``diagnostics["phase"]``) in which it demands a contact:
#: the press, the pattern and the retract (whose force ramps down before it leaves)
_PRESSING = (1.0, 3.0)


def _contact_lost(res, f_F: np.ndarray, f_d: np.ndarray):
    """(mask (T,) of the samples out of contact while a force is demanded, index of the
    first contact), or None when no sample is in contact. In a surface task's run only its
    phases from the first contact to the retract count (its approach demands the contact
    threshold until it touches, its retract leaves on purpose)."""
    touching = f_F > CONTACT_THRESHOLD
    full = touching.all(axis=1)
    phase = _diag(res, "phase")
    if phase is not None and len(phase) == len(full):
        full &= (phase >= _PRESSING[0]) & (phase <= _PRESSING[1])
    # the first contact: the first sample from which it holds for CONTACT_HOLD samples (a
    # noisy sensor's reading crosses the threshold for a sample or two before any contact)
    n_hold = min(CONTACT_HOLD, len(full))
    if n_hold > 1:
        held = np.convolve(full.astype(float), np.ones(n_hold), mode="valid") >= n_hold - 0.5
        full = np.zeros_like(full)
        full[:held.size] = held
    full = np.flatnonzero(full)
    if full.size == 0:
        return None
    lost = ((f_d > LOST_DEMAND) & ~touching).any(axis=1)
    if phase is not None and len(phase) == len(lost):
        lost &= (phase >= _PRESSING[0]) & (phase <= _PRESSING[1])
    lost[:full[0]] = False
    return lost, int(full[0])


def _impact_speed(res, fn: np.ndarray):
    """Speed along the contact normal at the first sample with a contact force [m/s]."""
    hit = np.flatnonzero(fn > 0.0)
    if hit.size == 0:
        return None
    i = int(hit[0])
    rdot = _diag(res, "rdot_F")
    if rdot is not None and rdot.reshape(len(res.t), -1).shape[1] > 0:
        return float(np.linalg.norm(rdot.reshape(len(res.t), -1)[i]))
    surf = getattr(res, "surface", None)
    if not isinstance(surf, Surface):
        return None
    d = res.p.shape[1]
    try:
        G = np.atleast_2d(surf.jacobian(res.p[i]))
    except (KdgcError, ValueError, ArithmeticError):  # a user surface failing there
        return None
    norms = np.linalg.norm(G, axis=1, keepdims=True)
    if G.shape[1] != d or not np.all(norms > 0):
        return None
    return float(np.linalg.norm((G / norms) @ np.asarray(res.pdot, dtype=float)[i, :d]))


def _bounds(bounds) -> dict:
    """The default bounds updated with the user's (validated)."""
    out = dict(DEFAULT_BOUNDS)
    if bounds is None:
        return out
    if not isinstance(bounds, dict):
        raise ConfigurationError(
            f"bounds must be a dict name -> bound (or None), got {type(bounds).__name__}; "
            f"names: {', '.join(UNITS)}")
    for name, bound in bounds.items():
        if name not in UNITS:
            raise ConfigurationError(
                f"unknown bound {name!r}; the report checks {', '.join(UNITS)}")
        if bound is None:
            out[name] = None
            continue
        try:
            if isinstance(bound, bool | np.bool_):
                raise TypeError("a bool is not a bound")
            out[name] = as_scalar(bound, f"bounds[{name!r}]")
        except (TypeError, KdgcError) as exc:
            raise ConfigurationError(
                f"bounds[{name!r}] must be a finite number [{UNITS[name]}] or None (not "
                f"checked), got {bound!r}") from exc
    return out


# ------------------------------------------------------------------ the report
def _is_result(res) -> bool:
    """Whether ``res`` is a run's result (the report reads these fields; the report is
    below :mod:`kdgc.simulation.result` in the import graph, which calls it)."""
    return all(hasattr(res, name) for name in ("t", "q", "tau", "f", "diagnostics", "meta",
                                               "robot"))


def health_report(res, bounds: dict | None = None,
                  window: float = 0.1) -> HealthReport:
    """The health report of a run: every value of :mod:`kdgc.simulation.report`, flagged where out
    of bounds.

    Default bounds (:data:`DEFAULT_BOUNDS`; a value ≤ its bound is ok):

    * ``incomplete`` ≤ 0 [s]: the run reached its end (``meta["complete"]``); a run that
      diverged or stopped, or a result without samples, is never ok;
    * ``tangent_err_max`` ≤ 1e-3 [m];
    * ``force_err_end`` ≤ max(1 N, 5 % of ‖f_F,d‖ at the end) [N];
    * ``null_err_end`` ≤ 0.1 [rad/s];
    * ``effort_limit`` ≤ 1.0 [-]: |τ| within the URDF effort limits over the whole run,
      from t = 0;
    * ``peak_force`` ≤ max(5 N, 1.5 max_t ‖f_F,d‖) [N] over the whole run, in a run with a
      force reference (:data:`PEAK_FORCE_ABS`, :data:`PEAK_FORCE_REL`);
    * ``contact_lost`` ≤ 0.01 [s];
    * ``link_contact_depth`` ≤ 0 [m]: no link but the tool inside the surface (MuJoCo
      engine with ``collisions="all"``);
    * ``stuck_time`` ≤ 0 [s]: the stuck-arm detector of the controller's force observer
      never fired (docs/conventions.md §2.14);
    * ``ringing_time`` ≤ 0 [s]: the force loop's ringing monitor never fired
      (docs/stability.md);
    * ``force_err_max``, ``null_err_max``, ``impact_speed``, ``effort_ratio_max``,
      ``saturated_fraction``: reported, not checked.

    Args:
        res: the run (from :func:`kdgc.simulate` or :meth:`SimulationResult.load`).
        bounds: name → bound overriding a default (None: do not check that value),
            e.g. ``{"effort_limit": 1.5, "peak_force": 100.0}``.
        window: the settling window [s] ≥ 0: start-up time excluded from the tracking
            errors' ``*_max`` values (``tangent_err_max``, ``force_err_max``,
            ``null_err_max``); nothing else is windowed.

    Raises:
        ConfigurationError: ``res`` is not a SimulationResult, an unknown name or a
            non-numeric bound in ``bounds``, a negative or non-finite ``window``.
    """
    if not _is_result(res):
        raise ConfigurationError(
            f"health_report needs a kdgc.SimulationResult (from kdgc.simulate), got "
            f"{type(res).__name__}")
    try:
        if isinstance(window, bool | np.bool_):
            raise TypeError("a bool is not a time")
        window = as_scalar(window, "window")
    except (TypeError, KdgcError) as exc:
        raise ConfigurationError(f"window must be a finite time >= 0 [s], got {window!r}") \
            from exc
    if window < 0:
        raise ConfigurationError(f"window must be a finite time >= 0 [s], got {window}")
    bnd = _bounds(bounds)
    t = np.asarray(res.t, dtype=float)
    T = len(t)
    after = _window(t, window)
    has_after = bool(after.any())
    values: dict[str, float] = {}
    missing = _incomplete(res, t)
    if missing is not None:
        values["incomplete"] = missing

    tang = _diag(res, "tangent_err")
    if tang is not None and has_after:
        values["tangent_err_max"] = _max(tang[after])
    pair = _force_pair(res)
    if pair is not None:
        f_F, f_d = pair
        fe = np.linalg.norm(f_F - f_d, axis=1)
        if has_after:
            values["force_err_max"] = _max(fe[after])
        if T:
            values["force_err_end"] = float(fe[-1])
            if bounds is None or "force_err_end" not in bounds:
                bnd["force_err_end"] = max(FORCE_ERR_END_ABS,
                                           FORCE_ERR_END_REL * float(np.linalg.norm(f_d[-1])))
            if bounds is None or "peak_force" not in bounds:
                bnd["peak_force"] = max(PEAK_FORCE_ABS, PEAK_FORCE_REL * float(
                    np.linalg.norm(f_d, axis=1).max()))
    null = _diag(res, "null_err")
    if null is not None and T:
        if has_after:
            values["null_err_max"] = _max(null[after])
        values["null_err_end"] = float(null[-1])
    f = np.asarray(res.f, dtype=float)
    d = np.asarray(res.p).shape[1] if np.ndim(res.p) == 2 else 0
    fn = np.linalg.norm(f[:, :d], axis=1) if T else np.zeros(0)
    if T and (getattr(res, "surface", None) is not None or fn.any()):
        values["peak_force"] = float(fn.max())
        speed = _impact_speed(res, fn)
        if speed is not None:
            values["impact_speed"] = speed
    ratios = _effort_ratios(res, after)
    if ratios is not None:  # over the whole run: a start-up spike counts (SPANS)
        values["effort_ratio_max"] = values["effort_limit"] = float(np.nanmax(ratios[0]))
    if pair is not None and T > 1:
        lost = _contact_lost(res, *pair)
        if lost is not None:
            values["contact_lost"] = float(lost[0].sum()) * float(t[1] - t[0])
    sat = _diag(res, "saturated")
    if sat is not None and T:
        values["saturated_fraction"] = float(np.mean(sat > 0))

    link_depth = _diag(res, "link_contact_depth")  # (MuJoCo engine, collisions="all")
    if link_depth is not None and T:
        values["link_contact_depth"] = float(link_depth.max())

    stuck = _diag(res, "stuck")  # (a hybrid controller with a force observer)
    if stuck is not None and T > 1:
        values["stuck_time"] = float(np.sum(stuck > 0.5)) * float(t[1] - t[0])
    ringing = _diag(res, "ringing")  # (the laws that command a force)
    if ringing is not None and T > 1:
        values["ringing_time"] = float(np.sum(ringing > 0.5)) * float(t[1] - t[0])

    unexplained = _diag(res, "f_unexplained")  # (a hybrid controller's force observer)
    if unexplained is not None and T:
        values["force_unexplained"] = float(np.median(unexplained))

    values = {name: values[name] for name in UNITS if name in values}
    used = {name: bnd[name] for name in values}
    flags = tuple(name for name, val in values.items()
                  if used[name] is not None and not val <= used[name])  # nan is flagged
    meta = res.meta if isinstance(getattr(res, "meta", None), dict) else {}
    timing, phases = meta.get("timing"), meta.get("phases")
    return HealthReport(ok=not flags, flags=flags, values=values, bounds=used,
                        window=window, timing=timing if isinstance(timing, dict) else None,
                        phases=phases if isinstance(phases, dict) else None)


# ------------------------------------------------------------ end-of-run warning
def _joint_name(res, j: int) -> str:
    names = getattr(getattr(res, "robot", None), "joint_names", ())
    return f"'{names[j]}'" if len(names) == res.tau.shape[1] else f"v[{j}]"


#: the remedy for a start-up spike, in the end-of-run warning
_START_UP = ("typically a force reference that starts above zero with the tip already on the "
             "surface, a force step the force loop answers with its full gain; ramp the force "
             "reference from zero (e.g. kdgc.LSPB(start=[0.0], goal=[f], duration=..., "
             "blend=...))")


def warning_message(res, report: HealthReport) -> str | None:
    """What :func:`kdgc.simulate` warns about at the end of ``res`` (the flags of
    :data:`WARN_FLAGS`), or None."""
    parts = []
    if "effort_limit" in report.flags:
        lim = _effort_limits(res)
        ratio = np.abs(res.tau) / np.where(np.isfinite(lim) & (lim > 0), lim, np.inf)
        k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        spike = ""
        if res.t[k] < report.window - 1e-12:
            late = ratio[_window(res.t, report.window)]
            spike = (f"; a start-up spike ({late.max() if late.size else float('nan'):.3g} "
                     f"after t = {report.window:g} s): {_START_UP}")
        parts.append(
            f"the joint torques exceeded the URDF effort limits: max |tau|/effort limit = "
            f"{report.values['effort_limit']:.3g} at t = {res.t[k]:.4g} s (joint "
            f"{_joint_name(res, j)}: {abs(res.tau[k, j]):.4g} N m against {lim[j]:.4g} N m)"
            f"{spike}; the real arm cannot apply these torques: saturate them with "
            f"torque_limit='urdf' on the controller, or use gains fitted to this arm and "
            f"contact (kdgc.HybridGains.fit / kdgc.ImpedanceParams.fit)")
    if "peak_force" in report.flags:
        fn = np.linalg.norm(np.asarray(res.f, dtype=float)[:, :res.p.shape[1]], axis=1)
        k = int(np.argmax(fn))
        start = f": {_START_UP}" if res.t[k] < report.window - 1e-12 else ""
        parts.append(
            f"the contact force peaked at {report.values['peak_force']:.4g} N at t = "
            f"{res.t[k]:.4g} s, above its bound {report.bounds['peak_force']:.4g} N "
            f"(max({PEAK_FORCE_ABS:g} N, {PEAK_FORCE_REL:g} x the largest force demanded) "
            f"unless bounds= says otherwise){start}")
    if "contact_lost" in report.flags:
        lost, first = _contact_lost(res, *_force_pair(res))
        idx = np.flatnonzero(lost)
        in_contact = _diag(res, "in_contact")
        if in_contact is not None and np.any(in_contact[idx] == 0.0):
            # a ContactLoss policy noticed it (without one, in_contact is always 1)
            fix = ("the controller's ContactLoss policy took over meanwhile; if the tip "
                   "bounced off on impact, lower ContactLoss.approach_speed or use gains fitted "
                   "to this arm and contact (kdgc.HybridGains.fit); check that the surface is "
                   "where the controller expects it")
        else:
            fix = ("give the controller contact_loss=kdgc.ContactLoss(...) to approach the "
                   "surface again at a bounded speed; if the tip bounced, use gains fitted to "
                   "this arm and contact (kdgc.HybridGains.fit); check the surface and the "
                   "force reference")
        parts.append(
            f"the tip lost the contact for {report.values['contact_lost']:.4g} s while a "
            f"force was demanded (bound {report.bounds['contact_lost']:g} s): the force "
            f"measured along E_F was <= {CONTACT_THRESHOLD:g} N at {idx.size} samples "
            f"between t = {res.t[idx[0]]:.4g} s and {res.t[idx[-1]]:.4g} s, after the first "
            f"contact at t = {res.t[first]:.4g} s; {fix}")
    if "link_contact_depth" in report.flags:
        links = ", ".join(f"{c['link']} from t = {c['first_t']:.4g} s (deepest "
                          f"{c['max_depth']:.3g} m)" for c in res.meta.get("link_contacts", []))
        parts.append(
            f"links other than the tool touched the surface: {links or 'see meta'}; the "
            f"controller does not know these contacts (only the tip's force is measured): "
            f"keep the links clear, e.g. with a null objective, or move the surface")
    if not parts:
        return None
    unexplained = report.values.get("force_unexplained")
    if unexplained is not None and unexplained > FORCE_UNEXPLAINED_HINT:
        parts.append(
            f"throughout the run the controller's force observer found a force "
            f"{unexplained:.3g} N (median) away from the sensor's (diagnostics"
            f"['f_unexplained']): a force sensor bias or a payload the model does not have "
            f"is a likely cause; zero the sensor with the arm in free space, or identify the "
            f"payload (kdgc.identify_payload) and give the robot its tool")
    return ("; ".join(parts) + " (res.report() lists every check; "
            "kdgc.simulation.report.health_report "
            "takes other bounds)")


def warn_if_unhealthy(res, stacklevel: int = 2) -> HealthReport:
    """Issue one :class:`kdgc.KdgcWarning` if ``res`` exceeded the effort limits or the
    peak force bound, lost the contact or had links touching the surface (default bounds,
    :data:`WARN_FLAGS`); return its report.

    ``stacklevel`` as for :func:`warnings.warn`, counted from the caller of this function
    (2: the warning points at the caller's caller).
    """
    report = health_report(res)
    msg = warning_message(res, report)
    if msg is not None:
        warnings.warn(msg, KdgcWarning, stacklevel=stacklevel + 1)
    return report


__all__ = ["CONTACT_THRESHOLD", "DEFAULT_BOUNDS", "FORCE_ERR_END_ABS", "FORCE_ERR_END_REL",
           "FORCE_UNEXPLAINED_HINT",
           "PEAK_FORCE_ABS", "PEAK_FORCE_REL", "SPANS", "UNITS", "WARN_FLAGS", "HealthReport",
           "health_report", "warn_if_unhealthy", "warning_message"]
