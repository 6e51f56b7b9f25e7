"""Run metrics (SI units) with the windows fixed by the project's issues.

* ``y_err_*``: tangential position error |E_Pᵀ(p_d − p)| [m] over 0.05 ≤ t ≤ 1.0 s;
* ``f_err_*``: |f_F − f_F,d| [N] over 0.1 ≤ t ≤ 1.0 s; ``f_err_end``, ``f_end`` at
  the last sample;
* ``null_err_*``: ‖q̇_null,d − q̇_null‖ [rad/s] (gauge invariant) for t ≥ 0.1 s and
  at the end;
* ``tau_peak`` per joint [N m] and ``tau_limit_ratio`` = peak / URDF effort limit;
* ``saturated_fraction``: share of samples where the controller clipped τ.
"""

from __future__ import annotations

import numpy as np

from ..simulation import SimulationResult

Y_WINDOW = (0.05, 1.0)
F_WINDOW = (0.1, 1.0)
NULL_FROM = 0.1


def _window(t, lo, hi=np.inf):
    return (t >= lo - 1e-12) & (t <= hi + 1e-12)


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else 0.0


def compute_metrics(res: SimulationResult, f_desired: np.ndarray | None = None,
                    effort_limit: np.ndarray | None = None, tau_from: float = 0.0) -> dict:
    """The standard metrics of a run.

    Args:
        res: a simulation result with the controller's diagnostics.
        f_desired: desired force along E_F per sample (T, k) [N]; default the
            hybrid controller's ``f_F_d`` diagnostic.
        effort_limit: joint effort limits (n,) for ``tau_limit_ratio``.
        tau_from: ignore torques before this time [s] in ``tau_peak_after``.
    """
    t, D = res.t, res.diagnostics
    y = D["tangent_err"]
    wy = _window(t, *Y_WINDOW)
    f_F = D["f_F"].reshape(len(t), -1)
    fd = D.get("f_F_d") if f_desired is None else f_desired
    out = {
        "y_err_max": float(y[wy].max()),
        "y_err_rms": _rms(y[wy]),
    }
    if fd is not None and f_F.shape[1] > 0:
        fd = np.asarray(fd).reshape(len(t), -1)
        fe = np.linalg.norm(f_F - fd, axis=1)
        wf = _window(t, *F_WINDOW)
        out.update({
            "f_err_max": float(fe[wf].max()),
            "f_err_rms": _rms(fe[wf]),
            "f_err_end": float(fe[-1]),
        })
    if f_F.shape[1] > 0:
        out["f_end"] = float(f_F[-1, 0]) if f_F.shape[1] == 1 else float(np.linalg.norm(f_F[-1]))
    ne = D["null_err"]
    wn = _window(t, NULL_FROM)
    out["null_err_max"] = float(ne[wn].max()) if wn.any() else 0.0
    out["null_err_end"] = float(ne[-1])
    out["tau_peak"] = np.abs(res.tau).max(axis=0).tolist()
    after = _window(t, tau_from)
    out["tau_peak_after"] = np.abs(res.tau[after]).max(axis=0).tolist()
    if effort_limit is not None:
        lim = np.asarray(effort_limit, dtype=float)
        out["tau_limit_ratio"] = (np.abs(res.tau).max(axis=0) / lim).tolist()
        out["tau_limit_ratio_after"] = (np.abs(res.tau[after]).max(axis=0) / lim).tolist()
    if "saturated" in D:
        out["saturated_fraction"] = float(np.mean(D["saturated"] > 0))
    if "sigma_min" in D:
        out["sigma_min_min"] = float(D["sigma_min"].min())
    return out


def check_acceptance(metrics: dict, acceptance: dict) -> dict:
    """Compare metrics with thresholds.

    ``acceptance`` maps a metric name to ("<=", bound) or ("near", target, tol).

    Returns:
        name → (measured, description of the bound, passed).
    """
    rows = {}
    for key, spec in acceptance.items():
        val = metrics.get(key)
        if spec[0] == "<=":
            ok = val is not None and val <= spec[1]
            rows[key] = (val, f"<= {spec[1]:g}", bool(ok))
        elif spec[0] == "near":
            ok = val is not None and abs(val - spec[1]) <= spec[2]
            rows[key] = (val, f"{spec[1]:.4f} ± {spec[2]:g}", bool(ok))
        else:
            raise ValueError(f"unknown acceptance kind {spec[0]!r}")
    return rows


def format_table(name: str, rows: dict) -> str:
    """A plain-text table of measured values against thresholds."""
    lines = [f"{name}", f"  {'metric':<28}{'measured':>14}  {'required':<22}ok"]
    for key, (val, bound, ok) in rows.items():
        sval = "n/a" if val is None else f"{val:.4g}"
        lines.append(f"  {key:<28}{sval:>14}  {bound:<22}{'yes' if ok else 'NO'}")
    return "\n".join(lines)
