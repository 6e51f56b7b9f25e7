"""Replay the force loop's ringing monitor on the stability grid's saved signals.

    python benchmarks/stability_grid.py --json grid.json --signals signals/
    python benchmarks/ringing_replay.py grid.json signals/ [--ratio 2 --bounce 3 ...]

Each run's record (benchmarks/stability_grid.py ``--signals``) holds the monitor's input,
ε = f_F_d − f_F and the demanded force f_F_d along E_F in contact, and what the controller's
own monitor made of it (``ringing``, ``force_growth``). This script feeds the input to
:func:`kdgc.control.numpy_step.ringing_monitor` (the numpy step's own function, the
compiled step's twin) with the constants of kdgc.control.policies or the ones given here,
checks that the shipped constants give the recorded diagnostics exactly (``--check``), and
prints how early the monitor warns on the diverging runs and how often it fires on the
others (docs/stability.md, "Watching the force loop run").
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from kdgc.control import _layout as L
from kdgc.control import policies as pol
from kdgc.control.numpy_step import ringing_monitor


def packed(dt, ratio=pol.RING_RATIO, floor=pol.RING_FLOOR, time=pol.RING_TIME,
           bounce=pol.RING_BOUNCE, force_min=pol.RING_FORCE_MIN,
           bounce_time=pol.RING_BOUNCE_TIME, fast=pol.RING_FAST, slow=pol.RING_SLOW):
    """The monitor's slots of the packed parameters, as kdgc.control.step packs them."""
    P = np.zeros(L.NF_SCALAR)
    P[L.F_RING_FAST], P[L.F_RING_SLOW] = np.exp(-dt / fast), np.exp(-dt / slow)
    P[L.F_RING_RATIO], P[L.F_RING_FLOOR] = ratio, floor
    P[L.F_RING_STEPS] = float(max(1, int(round(time / dt))))
    P[L.F_RING_BOUNCE], P[L.F_RING_FORCE_MIN] = bounce, force_min
    P[L.F_RING_BOUNCE_STEPS] = float(max(1, int(round(bounce_time / dt))))
    return P


def replay(rec, **constants):
    """(ringing (T,), force_growth (T,)) of the monitor over a saved run."""
    t, eps, f_d = rec["t"], rec["f_F_d"] - rec["f_F"], rec["f_F_d"]
    P = packed(float(rec["dt"]), **constants)
    state = np.zeros(L.ring_size(eps.shape[1]))
    ringing, growth = np.zeros(len(t)), np.zeros(len(t))
    for i in range(len(t)):
        state, fired, growth[i] = ringing_monitor(P, state, eps[i], f_d[i],
                                                  bool(rec["in_contact"][i] > 0.5))
        ringing[i] = float(fired > 0)
    return ringing, growth


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("grid", help="the grid's --json output")
    ap.add_argument("signals", help="the grid's --signals directory")
    ap.add_argument("--check", action="store_true",
                    help="compare the replay with the recorded diagnostics (shipped constants)")
    for name in ("ratio", "floor", "time", "bounce", "force_min", "bounce_time", "fast",
                 "slow"):
        ap.add_argument(f"--{name.replace('_', '-')}", type=float, dest=name)
    args = ap.parse_args(argv)
    constants = {k: v for k, v in vars(args).items()
                 if k not in ("grid", "signals", "check") and v is not None}
    rows = json.loads(Path(args.grid).read_text())
    lead, fast, stable, other, differ = [], 0, [0, 0], [0, 0], 0
    for r in rows:
        path = Path(args.signals) / f"{r['run']}.npz"
        if not path.exists():  # the run raised before it could be recorded
            continue
        rec = np.load(path)
        ringing, growth = replay(rec, **constants)
        if args.check and not (np.array_equal(ringing, rec["ringing"])
                               and np.array_equal(growth, rec["force_growth"])):
            differ += 1
        t_ring = float(rec["t"][np.argmax(ringing > 0.5)]) if ringing.max() > 0.5 else None
        if r["t_diverged"] is not None:
            fast += r["t_diverged"] < 0.1
            lead.append(-np.inf if t_ring is None else r["t_diverged"] - t_ring)
        else:
            tally = stable if r["sim_stable"] else other
            tally[0] += t_ring is not None
            tally[1] += 1
    lead = np.array(lead)
    warned = lead[np.isfinite(lead)]
    q = np.percentile(warned, [10, 50, 90]) if warned.size else [np.nan] * 3
    print(f"warned >= 0.1 s before {int(np.sum(lead >= 0.1 - 1e-9))} of {lead.size} "
          f"divergences ({fast} diverge before t = 0.1 s; warned before {warned.size}, lead "
          f"10/50/90 %: {q[0]:.3f}/{q[1]:.3f}/{q[2]:.3f} s); fired on {stable[0]} of "
          f"{stable[1]} stable runs and on {other[0]} of {other[1]} other unstable ones")
    if args.check:
        print(f"replay == recorded diagnostics on {lead.size + stable[1] + other[1] - differ} "
              f"of {lead.size + stable[1] + other[1]} runs")


if __name__ == "__main__":
    main()
