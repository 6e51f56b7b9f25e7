"""The timing of a run's control loop (:func:`kdgc.hardware.run`, and :func:`kdgc.simulate`
on the same loop): the compute time per cycle, late and missed cycles.

A cycle's compute time is the loop's own time from the state being read to the torque
being written: the controller, the safety layer and the logging (on a robot also the
state conversion of the interface is outside it; the wait for the next state is never in
it). A cycle is late when it computed longer than the budget; periods are missed when
two states read in a row are more than one period apart.
"""

from __future__ import annotations

import numpy as np


def timing_summary(compute: np.ndarray, budget: float, late: int, missed: int,
                   longest_missed: int) -> dict:
    """The summary kept in ``SimulationResult.meta["timing"]`` (JSON-serialisable).

    Args:
        compute: the compute time of every cycle that wrote a torque (k,) [s].
        budget: the compute budget of a cycle [s].
        late: cycles computed later than the budget.
        missed: periods without a state (a gap of g periods between two states counts
            g − 1).
        longest_missed: the longest run of periods in a row that were missed or late.
    """
    c = np.asarray(compute, dtype=float)
    c = c[np.isfinite(c)]
    stat = (lambda f: float(f(c))) if c.size else (lambda f: float("nan"))
    return {"cycles": int(c.size), "compute_p50": stat(np.median),
            "compute_p99": stat(lambda x: np.percentile(x, 99)), "compute_max": stat(np.max),
            "budget": float(budget), "late": int(late), "missed": int(missed),
            "longest_missed_run": int(longest_missed)}


def format_timing(summary: dict) -> str:
    """The timing as the lines :meth:`kdgc.SimulationResult.report` prints."""
    us = 1e6
    return "\n".join([
        f"timing ({summary['cycles']} cycles, budget {summary['budget'] * us:.0f} us):",
        f"  compute per cycle  p50 {summary['compute_p50'] * us:.1f} us, "
        f"p99 {summary['compute_p99'] * us:.1f} us, max {summary['compute_max'] * us:.1f} us",
        f"  late cycles {summary['late']}, missed periods {summary['missed']}, longest run "
        f"of misses {summary['longest_missed_run']}"])
