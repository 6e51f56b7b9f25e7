"""Run metrics (SI units) over fixed windows: the tracking errors skip the start-up
ringing of the force step (0.05 s for the motion, 0.1 s for the force and the null motion).

* ``y_err_*``: tangential position error |E_Pᵀ(p_d − p)| [m] over 0.05 ≤ t ≤ 1.0 s;
* ``f_err_*``: |f_F − f_F,d| [N] over 0.1 ≤ t ≤ 1.0 s; ``f_err_end``, ``f_end`` at
  the last sample;
* ``null_err_*``: ‖q̇_null,d − q̇_null‖ [rad/s] (gauge invariant) for t ≥ 0.1 s and
  at the end;
* ``tau_peak`` per joint [N m] and ``tau_limit_ratio`` = peak / URDF effort limit;
* ``saturated_fraction``: share of samples where the controller clipped τ.

A metric whose window holds no sample (a run shorter than the window) is
``nan``; :func:`check_acceptance` reports it as not passed.
"""

from __future__ import annotations

import numpy as np

from kdgc._checks import as_array
from kdgc.errors import ConfigurationError, ShapeError
from kdgc.simulation.result import SimulationResult
from kdgc.simulation.samples import max_or_nan as _max
from kdgc.simulation.samples import peak_abs as _peak
from kdgc.simulation.samples import rms_or_nan as _rms
from kdgc.simulation.samples import window_mask as _window

Y_WINDOW = (0.05, 1.0)
F_WINDOW = (0.1, 1.0)
NULL_FROM = 0.1


#: the controller diagnostics the metrics and figures read
REQUIRED_DIAGNOSTICS = ("tangent_err", "f_F", "null_err")


def require_diagnostics(res: SimulationResult, keys=REQUIRED_DIAGNOSTICS,
                        what: str = "the metrics") -> dict:
    """The run's diagnostics, or a clear error if the controller did not record them.

    Raises:
        ConfigurationError: a diagnostic in ``keys`` is missing.
    """
    D = getattr(res, "diagnostics", None) or {}
    missing = [k for k in keys if k not in D]
    if missing:
        raise ConfigurationError(
            f"{what} need the controller's diagnostics, but this run lacks "
            f"{', '.join(repr(k) for k in missing)}; simulate with a kdgc controller built with "
            "diagnostics=True (the default)")
    return D


def compute_metrics(res: SimulationResult, f_desired: np.ndarray | None = None,
                    effort_limit: np.ndarray | None = None, tau_from: float = 0.0) -> dict:
    """The standard metrics of a run.

    ``f_F`` (the ``f_err_*`` and ``f_end`` metrics) is the force along E_F that
    the controller used: the measured force, filtered when the controller has a
    force filter, and as reported by the sensor model when ``simulate`` was given
    one; ``res.f`` is the true contact force.

    Metrics whose time window holds no sample are ``nan``.

    Args:
        res: a simulation result with the controller's diagnostics.
        f_desired: desired force along E_F per sample (T, k) [N]; default the
            hybrid controller's ``f_F_d`` diagnostic.
        effort_limit: joint effort limits (n,) for ``tau_limit_ratio``.
        tau_from: ignore torques before this time [s] in ``tau_peak_after``.

    Raises:
        ConfigurationError: the run has no controller diagnostics (its controller
            was built with ``diagnostics=False``).
        ShapeError: ``f_desired`` or ``effort_limit`` of the wrong size.
    """
    D = require_diagnostics(res)
    t = res.t
    y = D["tangent_err"]
    wy = _window(t, *Y_WINDOW)
    f_F = D["f_F"].reshape(len(t), -1)
    fd = D.get("f_F_d") if f_desired is None else f_desired
    out = {
        "y_err_max": _max(y[wy]),
        "y_err_rms": _rms(y[wy]),
    }
    if fd is not None and f_F.shape[1] > 0:
        fd = np.asarray(fd, dtype=float)
        if fd.shape[0] != len(t) or fd.size != f_F.size:
            raise ShapeError("f_desired", f_F.shape, fd.shape,
                             hint="give the desired force along E_F at every sample of the run")
        fd = fd.reshape(len(t), -1)
        fe = np.linalg.norm(f_F - fd, axis=1)
        wf = _window(t, *F_WINDOW)
        out.update({
            "f_err_max": _max(fe[wf]),
            "f_err_rms": _rms(fe[wf]),
            "f_err_end": float(fe[-1]),
        })
    if f_F.shape[1] > 0:
        out["f_end"] = float(f_F[-1, 0]) if f_F.shape[1] == 1 else float(np.linalg.norm(f_F[-1]))
    ne = D["null_err"]
    wn = _window(t, NULL_FROM)
    out["null_err_max"] = _max(ne[wn])
    out["null_err_end"] = float(ne[-1])
    out["tau_peak"] = _peak(res.tau).tolist()
    after = _window(t, tau_from)
    out["tau_peak_after"] = _peak(res.tau[after]).tolist()
    if effort_limit is not None:
        lim = as_array(effort_limit, (res.tau.shape[1],), "effort_limit")
        out["tau_limit_ratio"] = (_peak(res.tau) / lim).tolist()
        out["tau_limit_ratio_after"] = (_peak(res.tau[after]) / lim).tolist()
    if "saturated" in D:
        out["saturated_fraction"] = float(np.mean(D["saturated"] > 0))
    if "sigma_min" in D:
        out["sigma_min_min"] = float(D["sigma_min"].min())
    return out


def check_acceptance(metrics: dict, acceptance: dict) -> dict:
    """Compare metrics with thresholds.

    ``acceptance`` maps a metric name to ("<=", bound), (">=", bound) or
    ("near", target, tol). A missing or ``nan`` metric never passes.

    Returns:
        name → (measured, description of the bound, passed).

    Raises:
        ConfigurationError: an unknown kind of bound.
    """
    rows = {}
    for key, spec in acceptance.items():
        val = metrics.get(key)
        if spec[0] == "<=":
            ok = val is not None and val <= spec[1]
            rows[key] = (val, f"<= {spec[1]:g}", bool(ok))
        elif spec[0] == ">=":
            ok = val is not None and val >= spec[1]
            rows[key] = (val, f">= {spec[1]:g}", bool(ok))
        elif spec[0] == "near":
            ok = val is not None and abs(val - spec[1]) <= spec[2]
            rows[key] = (val, f"{spec[1]:.4f} ± {spec[2]:g}", bool(ok))
        else:
            raise ConfigurationError(
                f"unknown acceptance kind {spec[0]!r} for {key!r}; use ('<=', bound), "
                "('>=', bound) or ('near', target, tol)")
    return rows


def acceptance_meta(rows: dict) -> dict:
    """The rows of :func:`check_acceptance` as stored in ``res.meta["acceptance"]``:
    name → {"measured", "required", "passed"} (JSON-serialisable)."""
    return {k: {"measured": v, "required": b, "passed": ok} for k, (v, b, ok) in rows.items()}


def format_table(name: str, rows: dict) -> str:
    """A plain-text table of measured values against thresholds."""
    lines = [f"{name}", f"  {'metric':<28}{'measured':>14}  {'required':<22}ok"]
    for key, (val, bound, ok) in rows.items():
        sval = "n/a" if val is None else f"{val:.4g}"
        lines.append(f"  {key:<28}{sval:>14}  {bound:<22}{'yes' if ok else 'NO'}")
    return "\n".join(lines)
