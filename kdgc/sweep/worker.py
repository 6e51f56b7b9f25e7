"""What a Dask worker (or the client, for a serial sweep) runs: one point -> one row.

:func:`evaluate_point` never raises for a point: a run that diverges or raises (also
``SystemExit``; only ``KeyboardInterrupt`` stops the sweep) is a row with ``diverged`` /
``error`` set. :func:`warm` is what the worker plugin runs once per
worker process: it imports kdgc, loads the arm and runs a few steps, so the compiled
(Numba) kernels are loaded from their disk cache once per worker, not once per point.
"""

from __future__ import annotations

import math
import os
import time
import traceback
import warnings

#: the health-report values stored per point (kdgc.simulation.report.UNITS, in that order)
METRICS = ("tangent_err_max", "force_err_max", "force_err_end", "null_err_max",
           "null_err_end", "peak_force", "impact_speed", "effort_ratio_max", "effort_limit",
           "contact_lost", "saturated_fraction", "stuck_time")

#: the other values of a row: (name, unit, meaning)
COLUMNS = (
    ("ok", "-", "the health report found nothing out of bounds"),
    ("flags", "-", "the health report's flags, comma-separated"),
    ("diverged", "-", "kdgc.SimulationDiverged was raised"),
    ("t_diverged", "s", "its time (.t), else NaN"),
    ("error", "-", "the exception of a point that raised (type: message), else empty"),
    ("predicted_stable", "-", "1/0 by kdgc.control.stability.analyse_controller, NaN where it "
                              "does not apply (a user's task)"),
    ("stability_margin", "-", "the least damping ratio of the stability model"),
    ("wall_time", "s", "time to build and simulate the point"),
    ("warnings", "-", "the KdgcWarnings of the run, ' | '-separated"),
)

#: how many times this process warmed a task up (task -> count; checked by the tests)
WARMED: dict = {}


def _empty_row() -> dict:
    row = {m: math.nan for m in METRICS}
    row.update(ok=False, flags="", diverged=False, t_diverged=math.nan, error="",
               predicted_stable=math.nan, stability_margin=math.nan, wall_time=math.nan,
               warnings="")
    return row


def _fill_report(row: dict, res) -> None:
    rep = res.report()
    for m in METRICS:
        row[m] = float(rep.values.get(m, math.nan))
    row["ok"] = bool(rep.ok)
    row["flags"] = ",".join(rep.flags)


def evaluate_point(task_ref: str, settings: dict, seed: int, paths=()) -> dict:
    """Run one point and return its row (metrics, divergence, error, wall time)."""
    from kdgc.errors import SimulationDiverged
    from kdgc.simulation.result import SimulationResult
    from kdgc.sweep import tasks as T

    row = _empty_row()
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            if task_ref in T.BUILTIN:
                task = T.builtin(task_ref)
                setup = T.build(task, settings, seed)
                try:
                    row["predicted_stable"], row["stability_margin"] = \
                        T.predicted_stability(task, settings, setup)
                except Exception:  # noqa: BLE001 (the model does not apply: NaN)
                    pass
                res = T.simulate_setup(setup)
            else:
                fn = T.resolve_user(task_ref, paths)
                res = fn(dict(settings), seed)
                if not isinstance(res, SimulationResult):
                    raise TypeError(f"the task function {task_ref!r} returned "
                                    f"{type(res).__name__}, not a kdgc.SimulationResult")
            _fill_report(row, res)
        except SimulationDiverged as exc:
            row["diverged"] = True
            row["t_diverged"] = float(exc.t)
            row["error"] = f"SimulationDiverged: {exc}"
        except KeyboardInterrupt:  # (stops the sweep: the rows so far are stored)
            raise
        except BaseException as exc:  # noqa: BLE001 (a point that raises is a row, not the end)
            # (SystemExit too: a task's sys.exit() must not end a serial sweep silently,
            # nor take a Dask worker down)
            row["error"] = f"{type(exc).__name__}: {exc}"
            if isinstance(exc, SystemExit):
                row["error"] += f" (the task called sys.exit({exc.code!r}))"
            if os.environ.get("KDGC_SWEEP_TRACEBACK"):
                row["error"] += "\n" + traceback.format_exc()
    row["wall_time"] = time.perf_counter() - t0
    msgs = []
    for w in caught:
        text = str(w.message).split(";")[0]
        if text not in msgs:
            msgs.append(text)
    row["warnings"] = " | ".join(msgs)
    return row


def warm(task_ref: str, settings: dict, paths=()) -> None:
    """Import and compile what a point of ``task_ref`` needs, once per process."""
    if task_ref in WARMED:
        return
    from kdgc.sweep import tasks as T

    if task_ref in T.BUILTIN:
        task = T.builtin(task_ref)
        s = dict(settings)
        s["duration"] = 2 * float(s["dt"])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                T.simulate_setup(T.build(task, s, 0))
            except Exception:  # noqa: BLE001 (a bad first point is reported by its row)
                pass
    else:
        try:
            T.resolve_user(task_ref, paths)
        except Exception:  # noqa: BLE001
            pass
    WARMED[task_ref] = WARMED.get(task_ref, 0) + 1


def warm_count(task_ref: str | None = None) -> int:
    """How many times this process warmed ``task_ref`` (all tasks if None)."""
    if task_ref is None:
        return sum(WARMED.values())
    return WARMED.get(task_ref, 0)
