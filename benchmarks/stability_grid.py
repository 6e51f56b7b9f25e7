"""The stability model (kdgc.control.stability) against simulation over a grid.

Run on demand (a few minutes; not part of the test suite):

    python benchmarks/stability_grid.py [--duration 2.0] [--json out.json]

For each arm (the paper's planar arm, the Panda, the xArm 7, the Kinova j2s6s200
and a hand-written light 4-DOF planar arm), force gain K_F (= I_F), contact
stiffness and force-measurement delay, it builds the hybrid controller of a
Panda-table-like task (a plane at the start tip, press 10 N, slide 0.1 m), asks
the model for its verdict at the start configuration and simulates the run for
``duration`` seconds. The simulated outcome is "unstable" when the run diverges
(non-finite state) or the contact force rings with a growing amplitude (its
oscillation over the last 0.2 s larger than over 0.2-0.4 s, and larger than 1 N);
the table prints the verdicts and the mismatches.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

import numpy as np

import kdgc
from kdgc.control import stability
from kdgc.experiments.arms import light_planar


def arms():
    out = {"planar3": kdgc.load_robot("planar3", load_visuals=False),
           "panda": kdgc.load_robot("panda", task="position", load_visuals=False),
           "xarm7": kdgc.load_robot("xarm7", task="position", load_visuals=False),
           "light4": light_planar()}
    try:
        from kdgc.registry import example_robot_data_share

        share = example_robot_data_share()
        urdf = share / "example-robot-data/robots/kinova_description/robots/kinova.urdf"
        kinova = kdgc.Robot.from_urdf(urdf, "j2s6s200_end_effector", task="position",
                                      load_visuals=False)
        kinova.q0 = kinova.configuration(np.array([4.8, 2.9, 1.0, 4.2, 1.4, 1.3]))  # bent
        out["kinova"] = kinova
    except Exception as exc:  # noqa: BLE001 (the grid runs without it)
        print(f"kinova not loaded: {exc}")
    return out


def task(robot, K_F, stiffness, delay, dt=1e-3):
    """(controller, contact, sensor) of the table task for this arm."""
    s = robot.compute(robot.q0, np.zeros(robot.nv))
    d = robot.position_dim
    if d == 2:
        normal = np.array([1.0, 0.0])
        slide = np.array([0.0, 0.1])
    else:
        normal = np.array([0.0, 0.0, -1.0])
        slide = np.array([0.0, 0.1, 0.0])
    surface = kdgc.Plane(s.p, normal)
    gains = kdgc.HybridGains(K_F=K_F, I_F=K_F)
    ctrl = kdgc.HybridController(robot, surface, gains, position=kdgc.Quintic(s.p, s.p + slide,
                                                                              1.0),
                                 force=kdgc.ConstantReference([10.0]),
                                 null=kdgc.Manipulability(10.0),
                                 dt=dt, singularity="damped")
    contact = kdgc.SpringDamperContact(surface, stiffness=stiffness, damping=100.0)
    sensor = kdgc.ForceSensor(delay_steps=delay) if delay else None
    return ctrl, contact, sensor


def simulated_unstable(robot, ctrl, contact, sensor, duration):
    try:
        res = kdgc.simulate(robot, ctrl, contact, duration=duration, sensor=sensor)
    except kdgc.SimulationDiverged:
        return True, "diverged"
    except kdgc.KdgcError as exc:  # e.g. a singular configuration after the tip flew off
        return True, type(exc).__name__
    f = np.linalg.norm(res.f, axis=1)
    t = res.t
    end = t >= duration - 0.2
    late = np.ptp(f[end])
    early = np.ptp(f[(t >= 0.2) & (t < 0.4)])
    if np.mean(f[end] < 1.0) > 0.5:  # 10 N demanded: the tip bounced off and stays off
        return True, f"contact lost (ringing {early:.2g} N before)"
    grows = late > max(1.0, early)
    return bool(grows), f"ringing {early:.2g} -> {late:.2g} N"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    rows = []
    t0 = time.perf_counter()
    grid = list(itertools.product(arms().items(), (1.0, 3.0, 10.0, 40.0), (1e3, 1e4, 1e5, 1e6),
                                  (0, 1)))
    for (name, robot), K_F, K, delay in grid:
        ctrl, contact, sensor = task(robot, K_F, K, delay)
        rep = stability.analyse_controller(ctrl, contact, delay=delay)
        sim, why = simulated_unstable(robot, ctrl, contact, sensor, args.duration)
        rows.append({"arm": name, "K_F": K_F, "stiffness": K, "delay": delay,
                     "m_F": rep.effective_mass[0], "model_stable": rep.stable,
                     "force_radius": rep.spectral_radius["force"],
                     "force_damping_ratio": rep.damping_ratio["force"],
                     "sim_stable": not sim, "sim": why})
        r = rows[-1]
        mark = "" if r["model_stable"] == r["sim_stable"] else "  <-- mismatch"
        verdict = {True: "stable", False: "UNSTABLE"}
        print(f"{name:<8} K_F {K_F:>6g} K {K:>8.0e} delay {delay}  m_F {r['m_F']:7.3f} kg  "
              f"rho {r['force_radius']:.4f}  model {verdict[r['model_stable']]:8}"
              f" sim {verdict[r['sim_stable']]:8} ({why}){mark}", flush=True)
    agree = sum(r["model_stable"] == r["sim_stable"] for r in rows)
    print(f"\n{agree}/{len(rows)} points agree ({100 * agree / len(rows):.1f} %) in "
          f"{time.perf_counter() - t0:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
