"""The stability model (kdgc.control.stability) against simulation over a grid.

Run on demand (a few minutes; not part of the test suite):

    python benchmarks/stability_grid.py [--duration 2.0] [--json out.json] [--signals DIR]
        [--noise 0.5]

For each arm (the paper's planar arm, the Panda, the xArm 7, the Kinova j2s6s200 and a
hand-written light 4-DOF planar arm), start pose (q0 and ``--poses`` − 1 drawn at
random, seeded), force gain K_F (= I_F), contact stiffness and force-measurement delay,
it builds the hybrid controller of a Panda-table-like task (a plane at the start tip,
press 10 N ramped from zero over 0.2 s, slide 0.1 m), asks the model for its verdict
over the run's nominal path (``stability.analyse_controller``) and simulates the run for
``duration`` seconds. It also prints how much m_F changes over each run and when the
force loop's ringing monitor fired against when a run diverged. The simulated outcome is
"unstable" when the run diverges (non-finite state), the tip leaves the surface while
more than 1 N is demanded after it first pressed (a bounce: an unstable loop's
oscillation grows until the contact opens, and the arm may come back elsewhere, where
the loop is stable), the contact force exceeds 10× the 10 N pressed, or the force rings
with a growing amplitude (its oscillation over the last 0.2 s larger than over 0.2-0.4
s, and larger than 1 N); the table prints the verdicts and the mismatches.

``--signals DIR`` saves each run's input of the ringing monitor and what the monitor made
of it (time, f_F, f_F_d, in_contact, ringing, force_growth, phi) as an npz per run, for
designing the monitor offline (docs/stability.md, "Watching the force loop run");
``--noise`` [N] adds the force sensor's noise to every run (seeded per point).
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


def kinova() -> kdgc.Robot:
    """example-robot-data's Kinova j2s6s200, position task, at a bent start pose."""
    from kdgc.registry import example_robot_data_share

    urdf = (example_robot_data_share()
            / "example-robot-data/robots/kinova_description/robots/kinova.urdf")
    robot = kdgc.Robot.from_urdf(urdf, "j2s6s200_end_effector", task="position",
                                 load_visuals=False)
    robot.q0 = robot.configuration(np.array([4.8, 2.9, 1.0, 4.2, 1.4, 1.3]))  # bent
    return robot


def arms():
    out = {"planar3": kdgc.load_robot("planar3", load_visuals=False),
           "panda": kdgc.load_robot("panda", task="position", load_visuals=False),
           "xarm7": kdgc.load_robot("xarm7", task="position", load_visuals=False),
           "light4": light_planar()}
    try:
        out["kinova"] = kinova()
    except Exception as exc:  # noqa: BLE001 (the grid runs without it)
        print(f"kinova not loaded: {exc}")
    return out


def start_poses(robot, count, rng, spread=0.6, include_q0=True):
    """``count`` start configurations: robot.q0 (unless ``include_q0`` is False) and
    configurations drawn at random (seeded by ``rng``) within ±``spread`` [rad] of it, inside
    the joint limits, with σ_min/σ_max ≥ 0.05."""
    import pinocchio as pin

    out = [robot.q0] if include_q0 else []
    lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    finite = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
    for _ in range(2000):
        if len(out) >= count:
            break
        q = pin.integrate(robot.model, robot.q0, rng.uniform(-spread, spread, robot.nv))
        if np.any((q < lo)[finite] | (q > hi)[finite]):
            continue
        sv = np.linalg.svd(robot.compute(q, np.zeros(robot.nv)).J, compute_uv=False)
        if sv[-1] >= 0.05 * sv[0]:
            out.append(q)
    return out


#: the force pressed [N], ramped from zero over RAMP [s] (as every shipped task: a force step
#: with the tip on the surface bounces a well-damped loop off it too)
FORCE, RAMP = 10.0, 0.2
#: a contact force beyond this many times FORCE is not a stable run's (a bounce)
BOUND = 10.0


def task(robot, K_F, stiffness, delay, q0=None, dt=1e-3, noise=0.0, seed=0):
    """(controller, contact, sensor) of the table task for this arm, from q0; ``noise``
    [N]: the sensor's noise (ForceSensor(noise_std=noise, seed=seed))."""
    q0 = robot.q0 if q0 is None else q0
    s = robot.compute(q0, np.zeros(robot.nv))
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
                                 force=kdgc.LSPB([0.0], [FORCE], RAMP, 0.25 * RAMP),
                                 null=kdgc.Manipulability(10.0),
                                 dt=dt, singularity="damped")
    contact = kdgc.SpringDamperContact(surface, stiffness=stiffness, damping=100.0)
    sensor = (kdgc.ForceSensor(delay_steps=delay, noise_std=noise, seed=seed)
              if delay or noise else None)
    return ctrl, contact, sensor


#: the run's signals a replay of the ringing monitor needs (its input ε = f_F_d − f_F in
#: contact, and what the controller's own monitor made of it), saved by ``--signals``
SIGNALS = ("f_F", "f_F_d", "in_contact", "force_growth", "ringing", "phi")


def simulated_unstable(robot, ctrl, contact, sensor, duration, q0, signals=None):
    """(unstable, why, t_diverged or None, t the ringing monitor fired or None, the
    relative change of m_F over the run) of one simulated run; ``signals`` (a path):
    an npz of the run's time and SIGNALS diagnostics there."""
    t_div = None
    try:
        res = kdgc.simulate(robot, ctrl, contact, duration=duration, sensor=sensor, q0=q0)
    except kdgc.SimulationDiverged as exc:
        res, t_div = exc.result, float(exc.result.t[-1])
    except kdgc.KdgcError as exc:  # e.g. a singular configuration after the tip flew off
        return True, type(exc).__name__, None, None, np.nan
    d = res.diagnostics
    if signals is not None:
        np.savez_compressed(signals, t=res.t, dt=ctrl.dt, **{k: d[k] for k in SIGNALS if k in d})
    ring = d["ringing"] if "ringing" in d else np.zeros(len(res.t))
    t_ring = float(res.t[np.argmax(ring > 0.5)]) if ring.max() > 0.5 else None
    m_F = d["m_F"][np.isfinite(d["m_F"]).all(axis=1), 0] if "m_F" in d else np.array([np.nan])
    change = float(np.ptp(m_F) / np.min(m_F)) if m_F.size else np.nan
    if t_div is not None:
        return True, "diverged", t_div, t_ring, change
    f = np.linalg.norm(res.f, axis=1)
    t = res.t
    # the tip off the surface while more than 1 N is demanded, after it first pressed
    demand = d["f_F_d"][:, 0] > 1.0
    off = (d["phi"][:, 0] < 0.0) & demand
    pressed = np.flatnonzero(d["phi"][:, 0] > 0.0)
    if pressed.size and off[pressed[0]:].any():
        k = pressed[0] + int(np.argmax(off[pressed[0]:]))
        return True, f"contact lost at {t[k]:.3f} s", None, t_ring, change
    if f.max() > BOUND * FORCE:
        k = int(np.argmax(f))
        return True, f"force {f[k]:.3g} N at {t[k]:.3f} s", None, t_ring, change
    end = t >= duration - 0.2
    late = np.ptp(f[end])
    early = np.ptp(f[(t >= 0.2) & (t < 0.4)])
    grows = late > max(1.0, early)
    return bool(grows), f"ringing {early:.2g} -> {late:.2g} N", None, t_ring, change


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--poses", type=int, default=2,
                    help="start poses per arm: q0 and random ones (seeded)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--json")
    ap.add_argument("--noise", type=float, default=0.0,
                    help="the force sensor's noise [N] (ForceSensor(noise_std=...), seeded)")
    ap.add_argument("--signals", metavar="DIR",
                    help="save each run's monitor input (time, f_F, f_F_d, in_contact, ...) "
                         "as DIR/<arm>_p<pose>_KF<K_F>_K<stiffness>_d<delay>.npz")
    args = ap.parse_args(argv)
    if args.signals:
        Path(args.signals).mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    rows = []
    t0 = time.perf_counter()
    points = [(name, robot, i, q0) for name, robot in arms().items()
              for i, q0 in enumerate(start_poses(robot, args.poses, rng))]
    grid = list(itertools.product(points, (1.0, 3.0, 10.0, 40.0), (1e3, 1e4, 1e5, 1e6),
                                  (0, 1)))
    verdict = {True: "stable", False: "UNSTABLE"}
    for i, ((name, robot, pose, q0), K_F, K, delay) in enumerate(grid):
        ctrl, contact, sensor = task(robot, K_F, K, delay, q0, noise=args.noise, seed=i)
        try:  # over the run's nominal path from q0
            rep = stability.analyse_controller(ctrl, contact, delay=delay, q_start=q0,
                                               duration=args.duration)
        except kdgc.KdgcError as exc:
            print(f"{name:<8} pose {pose} K_F {K_F:g} K {K:.0e} delay {delay}: no verdict "
                  f"({type(exc).__name__})")
            continue
        run = f"{name}_p{pose}_KF{K_F:g}_K{K:.0e}_d{delay}"
        sig = None if not args.signals else Path(args.signals) / f"{run}.npz"
        sim, why, t_div, t_ring, change = simulated_unstable(robot, ctrl, contact, sensor,
                                                             args.duration, q0, sig)
        rows.append({"run": run, "arm": name, "pose": pose, "K_F": K_F, "stiffness": K,
                     "delay": delay,
                     "m_F": rep.effective_mass[0], "m_F_change": change,
                     "model_stable": rep.stable,
                     "force_radius": rep.spectral_radius["force"],
                     "force_damping_ratio": rep.damping_ratio["force"],
                     "sim_stable": not sim, "sim": why, "t_diverged": t_div, "t_ringing": t_ring})
        r = rows[-1]
        mark = "" if r["model_stable"] == r["sim_stable"] else "  <-- mismatch"
        ring = "" if t_ring is None else f" ringing at {t_ring:.3f} s"
        print(f"{name:<8} pose {pose} K_F {K_F:>4g} K {K:>6.0e} delay {delay}  m_F "
              f"{r['m_F']:7.3f} kg (+{100 * change:.0f} %)  rho {r['force_radius']:.4f}  model "
              f"{verdict[r['model_stable']]:8} sim {verdict[r['sim_stable']]:8} ({why}){ring}"
              f"{mark}", flush=True)
    n = len(rows)
    agree = sum(r["model_stable"] == r["sim_stable"] for r in rows)
    missed = sum(r["model_stable"] and not r["sim_stable"] for r in rows)
    moving = sum(r["m_F_change"] >= 0.3 for r in rows)
    div = [r for r in rows if r["t_diverged"] is not None]
    lead = np.array([r["t_diverged"] - r["t_ringing"] for r in div if r["t_ringing"] is not None])
    early = int(np.sum(lead >= 0.1 - 1e-9))
    fast = sum(r["t_diverged"] < 0.1 for r in div)  # no monitor warns 0.1 s ahead of these
    quiet = [r for r in rows if r["sim_stable"]]
    false = sum(r["t_ringing"] is not None for r in quiet)
    other = [r for r in rows if not r["sim_stable"] and r["t_diverged"] is None]
    fired = sum(r["t_ringing"] is not None for r in other)
    q = np.percentile(lead, [10, 50, 90]) if lead.size else [np.nan] * 3
    print(f"\n{agree}/{n} points agree ({100 * agree / max(n, 1):.1f} %), {missed} "
          f"'model stable, simulation unstable'; {moving} points where m_F changes by >= 30 % "
          f"over the run; the ringing monitor warned >= 0.1 s before {early} of {len(div)} "
          f"divergences ({fast} diverge before t = 0.1 s; it warned before {lead.size}, "
          f"lead time 10/50/90 %: {q[0]:.3f}/{q[1]:.3f}/{q[2]:.3f} s), fired on {false} of "
          f"{len(quiet)} stable runs and on {fired} of the {len(other)} other unstable ones "
          f"(bounces, forces, growing rings); {time.perf_counter() - t0:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
