"""How fast the paper's runs are on MuJoCo, against kdgc's engine in the same run.

    python benchmarks/bench_mujoco.py

Prints, for the paper's hybrid and impedance runs (1.5 s, 1 kHz control, 10 substeps,
diagnostics on), the median wall time of 5 runs on each engine, the real-time factor
(simulated time / wall time; the target on MuJoCo is >= 5) and MuJoCo's time as a ratio
of kdgc's. The first run of each engine (compilation, model building) is not timed.
"""

from __future__ import annotations

import statistics
import time

import kdgc
from kdgc.experiments.paper import paper_setup

DURATION = 1.5  # [s]


def wall(kind: str, engine: str, repeats: int = 5) -> float:
    """Median wall time [s] of the paper's run of ``kind`` on ``engine``."""
    times = []
    for i in range(repeats + 1):
        robot, ctrl, contact = paper_setup(kind)
        t0 = time.perf_counter()
        kdgc.simulate(robot, ctrl, contact, duration=DURATION, engine=engine)
        if i:  # the first run warms the caches
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    print(f"paper runs, {DURATION} s simulated; median of 5 (wall [s], real-time factor)")
    for kind in ("hybrid", "impedance"):
        base = wall(kind, "kdgc")
        mj = wall(kind, "mujoco")
        print(f"  {kind:<10} kdgc {base:.3f} s ({DURATION / base:.1f}x)   mujoco {mj:.3f} s "
              f"({DURATION / mj:.1f}x real time, target >= 5)   mujoco/kdgc = {mj / base:.2f}")


if __name__ == "__main__":
    main()
