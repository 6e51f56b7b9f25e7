"""Per-step cost of the control laws against Pinocchio's own per-step terms.

Run on demand (not part of the test suite):

    python benchmarks/bench_step.py [--json out.json] [--repeat 2000]

For each robot/task it measures, in the same run, the median/p90/p99 time of
one control step (hybrid and impedance, manipulability null objective, no
per-step diagnostics) and of the "Pinocchio floor" (crba, nonLinearEffects,
frame Jacobian and its time variation called from Python), in interleaved
blocks, and prints the ratio law / floor. It also
measures the simulator: simulated seconds per wall second for the paper's
hybrid run (1.5 s, RK4, 10 substeps).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import pinocchio as pin

import kdgc
from kdgc.fast import numba_available


def _stats(fns, repeat, block=200, warmup=20):
    """Per-call times of several callables, measured in interleaved blocks.

    Each round runs every callable for ``block`` timed calls (after ``warmup``
    untimed ones, so its code and data are warm), until each has ``repeat``
    samples. Interleaving shares the machine's slow and fast phases between the
    law and the floor, so their ratio is stable even when absolute times drift.
    """
    samples = {k: [] for k in fns}
    pc = time.perf_counter
    while len(next(iter(samples.values()))) < repeat:
        for k, fn in fns.items():
            for _ in range(warmup):
                fn()
            ts = samples[k]
            for _ in range(block):
                t0 = pc()
                fn()
                ts.append(pc() - t0)
    out = {}
    for k, ts in samples.items():
        ts = np.asarray(ts) * 1e6
        out[k] = {"median_us": float(np.median(ts)), "p90_us": float(np.percentile(ts, 90)),
                  "p99_us": float(np.percentile(ts, 99))}
    return out


def _setup(name, task, backend="auto"):
    robot = kdgc.load_robot(name, task=task, load_visuals=False)
    s = robot.compute(robot.q0, np.zeros(robot.nv))
    if robot.position_dim == 2:
        surf = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
        pos = kdgc.Quintic(s.p, s.p + [0.0, 0.8], 1.0)
        frc = kdgc.LSPB([10.0], [50.0], 1.0, 0.2)
    else:
        surf = kdgc.Plane(s.p, [0.0, 0.0, -1.0])
        pos = kdgc.Quintic(s.p, s.p + [0.0, 0.2, 0.0], 1.0)
        if task == "pose":
            pos = kdgc.HoldOrientation(pos, s.R)
        frc = kdgc.LSPB([10.0], [30.0], 1.0, 0.2)
    null = kdgc.Manipulability(10.0)
    hyb = kdgc.HybridController(robot, surf, position=pos, force=frc, null=null,
                                diagnostics=False, backend=backend)
    imp = kdgc.ImpedanceController(robot, surf, position=pos, null=null, diagnostics=False,
                                   backend=backend)
    return robot, hyb, imp


def floor_fn(robot, q, v):
    model, data, fid = robot.model, robot.data, robot.tip_id
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def fn():
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        pin.crba(model, data, q)
        pin.nonLinearEffects(model, data, q, v)
        pin.updateFramePlacement(model, data, fid)
        pin.getFrameJacobian(model, data, fid, lwa)
        pin.getFrameJacobianTimeVariation(model, data, fid, lwa)

    return fn


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the results to this file")
    ap.add_argument("--repeat", type=int, default=2000)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    out = {"steps": {}, "simulation": {}}
    print(f"{'case':<40}{'median us':>10}{'p90':>9}{'p99':>9}{'x floor':>9}")
    backends = ["numpy"] + (["numba"] if numba_available() else [])
    for name, task in [("planar3", "xy"), ("panda", "position"), ("panda", "pose")]:
        robot = kdgc.load_robot(name, task=task, load_visuals=False)
        q = robot.q0 + 0.05 * rng.standard_normal(robot.nv)
        v = 0.1 * rng.standard_normal(robot.nv)
        f = np.zeros(robot.task_dim)
        fns = {"pinocchio floor": floor_fn(robot, q, v)}
        for backend in backends:
            _, hyb, imp = _setup(name, task, backend)
            for law, c in (("hybrid", hyb), ("impedance", imp)):
                c(0.5, q, v, f)  # compile (numba) before timing
                fns[f"{law} {backend}"] = lambda c=c, q=q, v=v, f=f: c(0.5, q, v, f)
        rows = _stats(fns, args.repeat)
        floor = rows["pinocchio floor"]
        for law, st in rows.items():
            st["ratio_to_floor"] = st["median_us"] / floor["median_us"]
            print(f"{name + '/' + task + ' ' + law:<40}{st['median_us']:>10.1f}"
                  f"{st['p90_us']:>9.1f}{st['p99_us']:>9.1f}{st['ratio_to_floor']:>9.1f}")
        out["steps"][f"{name}/{task}"] = rows
    # the simulator: the paper's hybrid run (diagnostics on, as for its figures), timed
    # around simulate() only; best of three (the machine's speed drifts between phases)
    for backend in backends[::-1]:
        robot, ctrl, contact = kdgc.experiments.paper_setup("hybrid", backend=backend)
        kdgc.simulate(robot, ctrl, contact, duration=0.05)  # compile the kernels first
        walls = []
        for _ in range(3):
            t0 = time.perf_counter()
            kdgc.simulate(robot, ctrl, contact, duration=1.5, dt=1e-3, substeps=10)
            walls.append(time.perf_counter() - t0)
        wall = min(walls)
        out["simulation"][f"paper_hybrid {backend}"] = {
            "simulated_s": 1.5, "wall_s": wall, "wall_s_all": walls,
            "realtime_factor": 1.5 / wall}
        print(f"paper hybrid simulation ({backend}, diagnostics on): 1.5 s simulated in "
              f"{wall:.2f} s wall, best of 3 ({1.5 / wall:.2f}x real time; all: "
              f"{', '.join(f'{w:.2f}' for w in walls)} s)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
