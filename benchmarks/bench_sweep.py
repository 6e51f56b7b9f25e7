"""Sweep speed-up on the local Dask cluster: the same ~400-point sweep with 1 and with 2
worker processes (the paper's hybrid law, short runs), wall times and their ratio.

    .venv/bin/python benchmarks/bench_sweep.py             # 20 x 20 points, 0.3 s runs
    .venv/bin/python benchmarks/bench_sweep.py --side 10 --duration 0.2 --workers 1 2 4

Each sweep runs in a fresh folder, without pictures; the worker counts are run in turn,
``--repeat`` times (default 3), and the medians are compared (one run on this 2-core
machine varies by up to 20 %). "wall" is the whole
kdgc.sweep.run call (cluster start, worker warm-up, points, store); "points" is the
time from the first point submitted to the last row stored. The ratio of a run to the
first is printed for both. The load average is printed first: on a busy machine the
ratios mean little.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np


def spec(side: int, duration: float) -> dict:
    """side x side points: K_F over 2-30, the wall's stiffness over 1e3-5e4 N/m (a region
    where the runs are stable, so that every point costs about the same)."""
    return {"task": "paper-hybrid", "duration": duration, "seed": 0,
            "grid": {"gains.K_F": [float(v) for v in np.geomspace(2.0, 30.0, side)],
                     "contact.stiffness": [float(v) for v in np.geomspace(1e3, 5e4, side)]}}


def main(argv=None) -> None:
    from kdgc import sweep

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--side", type=int, default=20, help="points per axis (default 20: 400)")
    ap.add_argument("--duration", type=float, default=0.3, help="simulated time [s]")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeat", type=int, default=3, help="runs of each worker count")
    args = ap.parse_args(argv)
    s = spec(args.side, args.duration)
    n = args.side ** 2
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} "
          f"{os.getloadavg()[2]:.2f} on {os.cpu_count()} cores; {n} points of "
          f"{args.duration:g} s")
    runs: dict = {w: [] for w in args.workers}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeat):
            for w in args.workers:
                t0 = time.perf_counter()
                res = sweep.run(s, os.path.join(tmp, f"w{w}_{r}"), workers=w, progress=False,
                                plots=False)
                wall = time.perf_counter() - t0
                assert res.ran == n and not res.failed, (res.ran, res.failed)
                runs[w].append((wall, res.compute_time))
                print(f"  {w} worker{'s' if w > 1 else ' '}: wall {wall:7.2f} s (startup "
                      f"{res.startup_time:5.2f} s, points {res.compute_time:7.2f} s, "
                      f"{n / res.compute_time:6.1f} points/s)", flush=True)
    med = {w: (float(np.median([a for a, _ in v])), float(np.median([b for _, b in v])))
           for w, v in runs.items()}
    w0 = args.workers[0]
    for w in args.workers[1:]:
        print(f"speed-up {w} vs {w0} workers (medians of {args.repeat}): wall "
              f"{med[w0][0] / med[w][0]:.2f}x, points {med[w0][1] / med[w][1]:.2f}x")


if __name__ == "__main__":  # (the local cluster's worker processes re-import this file)
    main()
