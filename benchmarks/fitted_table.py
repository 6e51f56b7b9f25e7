"""The table task with fit's (scheduled) gains on every arm, from random start poses.

Run on demand (about a minute; not part of the test suite):

    python benchmarks/fitted_table.py [--poses 3] [--seed 1]

For each arm (the registry's, a hand-written light 4-DOF planar arm and the Kinova
j2s6s200), ``--poses`` start poses drawn at random (seeded) around the arm's q0 within its
joint limits, among those with σ_min/σ_max ≥ 0.05: a plane at the start tip (a line for
the planar arms), slide 0.1 m in 1 s, press 10 → 30 N (an LSPB from 10 N, the issue's
task), κ = 10 manipulability, gains from ``HybridGains.fit`` (scheduled on the live m_F)
judged over the run's nominal path; 1.5 s on kdgc's engine. It prints per run the end force
error [N], the tangential error after 0.1 s [m], the largest |τ|/effort limit after 10 ms
and the m_F range, against the issue's targets (0.05 N, 1e-4 m, 1).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

import kdgc
from kdgc.control import stability
from kdgc.experiments.arms import light_planar

sys.path.insert(0, str(Path(__file__).resolve().parent))
from stability_grid import kinova, start_poses  # noqa: E402

K_ENV, D_ENV = 1e5, 100.0


def arms():
    out = {name: kdgc.load_robot(name, load_visuals=False) for name in kdgc.ROBOTS}
    out["light4"] = light_planar()
    out["kinova"] = kinova()
    return out


def poses(robot, rng, count):
    """``count`` start configurations within ±0.5 rad of q0 with σ_min/σ_max ≥ 0.05."""
    return start_poses(robot, count, rng, spread=0.5, include_q0=False)


def run(robot, q0, motion_bandwidth=None):
    s = robot.compute(q0, np.zeros(robot.nv))
    if robot.position_dim == 2:
        normal, slide = np.array([1.0, 0.0]), np.array([0.0, 0.1])
    else:
        normal, slide = np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.1, 0.0])
    plane = kdgc.Plane(point=s.p[:robot.position_dim], normal=normal)
    contact = kdgc.SpringDamperContact(plane, K_ENV, D_ENV)
    pos = kdgc.Quintic(s.p[:robot.position_dim], s.p[:robot.position_dim] + slide, 1.0)
    force = kdgc.LSPB([10.0], [30.0], 1.0, 0.2)
    null = kdgc.Manipulability(10.0)
    ctrl = kdgc.HybridController(robot, plane, position=pos, force=force, null=null,
                                 torque_limit="urdf")
    _, Q = stability.nominal_path(ctrl, q_start=q0, duration=1.5)
    gains = kdgc.HybridGains.fit(robot, plane, contact, configurations=Q,
                                 motion_bandwidth=motion_bandwidth)
    ctrl = kdgc.HybridController(robot, plane, gains, position=pos, force=force, null=null,
                                 torque_limit="urdf")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = kdgc.simulate(robot, ctrl, contact, q0=q0, duration=1.5)
    d = res.diagnostics
    t = res.t
    lim = np.where(np.isfinite(robot.effort_limit) & (robot.effort_limit > 0),
                   robot.effort_limit, np.inf)
    effort = float(np.max(np.abs(res.tau[t >= 0.01]) / lim))
    return dict(force_err=abs(d["f_F"][-1, 0] - 30.0),
                tangent_err=float(d["tangent_err"][t >= 0.1].max()), effort=effort,
                m_F=(float(d["m_F"].min()), float(d["m_F"].max())), gains=gains,
                complete=bool(res.meta.get("complete", True)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--motion-bandwidth", type=float, default=None,
                    help="fit's motion bandwidth [rad/s] (default: fit's own, 30 at 1 kHz)")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    print(f"{'arm':<8} {'pose':>4} {'force err N':>12} {'tangent m':>10} {'|tau|/lim':>9} "
          f"{'m_F kg':>13} {'K_F':>6} {'ok':>3}")
    passed = total = 0
    for name, robot in arms().items():
        for i, q0 in enumerate(poses(robot, rng, args.poses)):
            try:
                r = run(robot, q0, args.motion_bandwidth)
            except kdgc.KdgcError as exc:
                print(f"{name:<8} {i:>4} {type(exc).__name__}: {str(exc)[:90]}")
                total += 1
                continue
            ok = r["force_err"] <= 0.05 and r["tangent_err"] <= 1e-4 and r["effort"] <= 1.0
            passed += ok
            total += 1
            print(f"{name:<8} {i:>4} {r['force_err']:>12.4f} {r['tangent_err']:>10.2e} "
                  f"{r['effort']:>9.2f} {r['m_F'][0]:>6.2f}-{r['m_F'][1]:<6.2f} "
                  f"{r['gains'].K_F:>6.2f} {'yes' if ok else 'no':>3}")
    print(f"{passed} of {total} runs within the targets")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
