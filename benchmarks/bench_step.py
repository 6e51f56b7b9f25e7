"""Per-step cost of the controllers against Pinocchio's own per-step terms.

Run on demand (not part of the test suite):

    python benchmarks/bench_step.py [--json out.json] [--repeat 3000]

Every controller is built with its default arguments (diagnostics on, the
compiled step, singularity "raise", no policies, the default tangential
estimate) and the manipulability null objective of the paper (κ = 10 on the
Panda). Each controller is timed as it runs in a loop: every call
``ctrl(t, q, v, f)`` is one control period after the previous one (t advances
by the controller's dt), so the default tangential observer runs as in a
simulation; at a repeated t it would restart on the force sensor in every
timed call (and a controller may refuse a t that does not advance). In one
run, in interleaved warm blocks, it measures the median/p90/p99 time of one
call and of the "Pinocchio floor" — crba, nonLinearEffects, the frame Jacobian and
its time variation called from Python, the terms any controller needs — and
prints the ratio step / floor:

* Panda hybrid "pose" (shipped references: HoldOrientation of a Quintic, LSPB force);
* Panda hybrid "position" with a user-written Python reference (a closure), with
  the callable's own time printed beside it and subtracted;
* Panda hybrid "position" on a Sphere (curved: Ė terms);
* Panda hybrid "position" on an UnknownSurface, in contact (the normal estimated online);
* Panda impedance "pose";
* the numpy reference (``backend="numpy"``) on the same Panda "pose" case, and the
  paper's planar arm, for scale.

It then times the simulator: the paper's hybrid run (1.5 s, RK4 with 10
substeps, diagnostics on), best of three, as a real-time factor.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time

import numpy as np
import pinocchio as pin

import kdgc


def _stats(fns, repeat, block=200, warmup=20):
    """Per-call times of several callables, measured in interleaved blocks.

    Each round runs every callable for ``block`` timed calls (after ``warmup``
    untimed ones, so its code and data are warm), until each has ``repeat``
    samples. Interleaving shares the machine's slow and fast phases between the
    steps and the floor, so their ratio is stable even when absolute times drift.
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


def stepper(ctrl, q, v, f, t0: float):
    """A callable making one call of ``ctrl`` as in a control loop: the k-th call is at
    t = t0 + k·dt [s] (dt = ctrl.dt), with the state q, v and the force f held."""
    dt = ctrl.dt
    times = (t0 + k * dt for k in itertools.count(1))
    return lambda: ctrl(next(times), q, v, f)


def step_fns(cases, q, v, t0: float = 0.5) -> tuple[dict, dict]:
    """name -> timed callable for each case of :func:`panda_cases` (each controller
    called once at ``t0`` first, to compile or load its step), and name -> the name of
    the user callable's own timing to subtract."""
    fns, own = {}, {}
    for name, (ctrl, f, callable_time) in cases.items():
        ctrl(t0, q, v, f)  # compile (or load the cache) before timing
        fns[name] = stepper(ctrl, q, v, f, t0)
        if callable_time is not None:
            fns[name + " (the callable alone)"] = callable_time
            own[name] = name + " (the callable alone)"
    return fns, own


def floor_fn(robot, q, v):
    """The Pinocchio terms of one step, called from Python (the floor)."""
    model, data, fid = robot.model, robot.model.createData(), robot.tip_id
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def fn():
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        pin.crba(model, data, q)
        pin.nonLinearEffects(model, data, q, v)
        pin.updateFramePlacement(model, data, fid)
        pin.getFrameJacobian(model, data, fid, lwa)
        pin.getFrameJacobianTimeVariation(model, data, fid, lwa)

    return fn


def panda_cases():
    """name -> (controller, f, own time of a user callable or None)."""
    pose = kdgc.load_robot("panda", task="pose", load_visuals=False)
    position = pose.with_task("position")
    s = pose.compute(pose.q0, np.zeros(pose.nv))
    table = kdgc.Plane(s.p, [0.0, 0.0, -1.0])
    slide = kdgc.Quintic(s.p, s.p + [0.0, 0.2, 0.0], 1.0)
    press = kdgc.LSPB([10.0], [30.0], 1.0, 0.2)
    null = kdgc.Manipulability(10.0)

    def user_reference(t):  # a user's own trajectory: a closure returning three arrays
        return slide(t)

    ball = kdgc.Sphere(s.p + [0.0, 0.0, -0.3], 0.3)
    held = kdgc.HoldOrientation(slide, s.R)
    return {
        "hybrid pose": (kdgc.HybridController(pose, table, position=held, force=press,
                                              null=null), np.zeros(6), None),
        "hybrid position, user reference": (
            kdgc.HybridController(position, table, position=user_reference, force=press,
                                  null=null), np.zeros(3), lambda: user_reference(0.5)),
        "hybrid position, Sphere": (kdgc.HybridController(position, ball, position=slide,
                                                          force=press, null=null),
                                    np.zeros(3), None),
        "hybrid position, UnknownSurface": (
            kdgc.HybridController(position, kdgc.UnknownSurface(), position=slide,
                                  force=press, null=null),
            np.array([0.5, 0.0, -10.0]), None),  # (in contact: the estimate runs)
        "impedance pose": (kdgc.ImpedanceController(pose, table, position=held, null=null),
                           np.zeros(6), None),
        "hybrid pose, numpy reference": (
            kdgc.HybridController(pose, table, position=held, force=press, null=null,
                                  backend="numpy"), np.zeros(6), None),
    }, pose


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the results to this file")
    ap.add_argument("--repeat", type=int, default=3000)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    out = {"steps": {}, "simulation": {}}
    cases, robot = panda_cases()
    q = robot.q0 + 0.05 * rng.standard_normal(robot.nv)
    v = 0.1 * rng.standard_normal(robot.nv)
    fns = {"pinocchio floor": floor_fn(robot, q, v)}
    steps, own = step_fns(cases, q, v)
    fns.update(steps)
    planar = kdgc.load_robot("planar3", load_visuals=False)
    pc = kdgc.HybridController(planar, kdgc.Plane([0.4, 0.0], [1.0, 0.0]),
                               position=kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0),
                               force=kdgc.LSPB([10.0], [50.0], 1.0, 0.2),
                               null=kdgc.Manipulability(100.0))
    qp, vp = planar.q0, np.array([0.1, -0.2, 0.3])
    fns["planar3 floor"] = floor_fn(planar, qp, vp)
    fns.update(step_fns({"planar3 hybrid xy (paper)": (pc, np.zeros(2), None)}, qp, vp)[0])
    rows = _stats(fns, args.repeat)
    print(f"{'case':<50}{'median us':>10}{'p90':>8}{'p99':>8}{'x floor':>9}")
    for name, st in rows.items():
        floor = rows["planar3 floor" if name.startswith("planar3") else "pinocchio floor"]
        med = st["median_us"]
        if name in own:
            med -= rows[own[name]]["median_us"]
            st["median_minus_callable_us"] = med
        st["ratio_to_floor"] = med / floor["median_us"]
        label = name + (" − callable" if name in own else "")
        print(f"{label:<50}{med:>10.2f}{st['p90_us']:>8.1f}{st['p99_us']:>8.1f}"
              f"{st['ratio_to_floor']:>9.2f}")
    out["steps"] = rows
    # the simulator: the paper's hybrid run (diagnostics on, as for its figures), timed
    # around simulate() only; best of three (the machine's speed drifts between phases)
    for backend in ("auto", "numpy"):
        robot, ctrl, contact = kdgc.experiments.paper_setup("hybrid", backend=backend)
        kdgc.simulate(robot, ctrl, contact, duration=0.05)  # compile first
        walls = []
        for _ in range(3):
            t0 = time.perf_counter()
            kdgc.simulate(robot, ctrl, contact, duration=1.5, dt=1e-3, substeps=10)
            walls.append(time.perf_counter() - t0)
        wall = min(walls)
        label = "compiled" if backend == "auto" else "numpy reference"
        out["simulation"][f"paper_hybrid {label}"] = {
            "simulated_s": 1.5, "wall_s": wall, "wall_s_all": walls,
            "realtime_factor": 1.5 / wall}
        print(f"paper hybrid simulation ({label}, diagnostics on): 1.5 s simulated in "
              f"{wall:.3f} s wall, best of 3 ({1.5 / wall:.1f}x real time; all: "
              f"{', '.join(f'{w:.3f}' for w in walls)} s)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
