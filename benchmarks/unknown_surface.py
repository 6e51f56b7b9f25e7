"""A surface the controller is not told, the issue's full matrix (not a test: about 60
runs of 2-15 s each, a few minutes):

    python benchmarks/unknown_surface.py [--engines kdgc,mujoco] [--mu 0,0.3,0.6]
                                         [--cases tilted,sphere,...] [--figure PATH]

The Panda ("position" task, hybrid law) holds 10 N while sliding at 5 cm/s, from 1 cm above
the surface along the guess (straight down), with a force sensor of noise σ = 0.5 N, on
the surfaces of kdgc.experiments.unknown_surface (a plane tilted 30°, a ball of radius
0.15 m, a cylinder of radius 0.1 m around and along, a sinusoidal height of 1 cm
amplitude and 10 cm wavelength, a kdgc.HeightField: a MuJoCo height field there), μ ∈
{0, 0.3, 0.6}, on kdgc's engine and on MuJoCo. Each case runs twice: the
controller given no surface (kdgc.UnknownSurface) and given the true one; then a 20°
wrong guess, and the ablation that must fail (the flat plane of the guess given as if it
were the surface, on the tilted plane). Printed (markdown), from the first contact + 0.3 s
to the slide's end: the normal's angle error (mean, 95th percentile, max) [°], the normal
force's RMS error against 10 N [N] and its least value over the whole contact [N], the
tip's largest distance from its reference on the surface [mm], unknown / known side by
side with their ratio, and whether the issue's bounds hold.
"""

from __future__ import annotations

import argparse
import time
import warnings

from kdgc.experiments import unknown_surface as us
from kdgc.experiments.metrics import check_acceptance

A = us.ACCEPTANCE


def passes(m: dict) -> bool:
    """The issue's bounds on one unknown-surface run (unknown_surface.acceptance, the rows
    run() keeps in its meta)."""
    return all(ok for _, _, ok in check_acceptance(m, us.acceptance()).values())


def run(name: str, mu: float, engine: str, **kw) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        _, m = us.run(name, mu, engine=engine, **kw)
    m["wall"] = time.perf_counter() - t0
    return m


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--engines", default="kdgc,mujoco")
    ap.add_argument("--mu", default="0,0.3,0.6")
    ap.add_argument("--cases", default=",".join(us.CASES))
    ap.add_argument("--figure", default=None, help="write the side-by-side figure of the "
                    "tilted plane (μ = 0.3, kdgc's engine) to this PNG")
    args = ap.parse_args()
    engines, mus = args.engines.split(","), [float(x) for x in args.mu.split(",")]
    print("| engine | surface | μ | angle mean / p95 / max [°] | force RMS unknown / known "
          "[N] (ratio) | force min [N] | distance max unknown / known [mm] (ratio) | "
          "bounds |")
    print("|---|---|---|---|---|---|---|---|")
    failed = 0
    for engine in engines:
        for name in args.cases.split(","):
            for mu in mus:
                u = run(name, mu, engine)
                k = run(name, mu, engine, known=True)
                ok = passes(u)
                failed += not ok
                print(f"| {engine} | {name} | {mu:g} | {u['angle_mean_deg']:.2f} / "
                      f"{u['angle_p95_deg']:.2f} / {u['angle_max_deg']:.2f} | "
                      f"{u['force_rms']:.3f} / {k['force_rms']:.3f} "
                      f"({u['force_rms'] / k['force_rms']:.2f}) | {u['force_min']:.2f} | "
                      f"{1e3 * u['distance_max']:.3f} / {1e3 * k['distance_max']:.3f} "
                      f"({u['distance_max'] / k['distance_max']:.2f}) | "
                      f"{'yes' if ok else 'NO'} |", flush=True)
    print()
    for engine in engines:
        for name in ("tilted", "sphere"):
            g = run(name, 0.3, engine, guess_error=20.0)
            print(f"{engine}, {name}, μ = 0.3, the guess 20° off: angle at contact + 0.3 s "
                  f"{g['angle_at_settle_deg']:.2f}° (bound {A['guess_recovered_deg']}°), mean "
                  f"{g['angle_mean_deg']:.2f}°, distance max {1e3 * g['distance_max']:.3f} mm")
        f = run("tilted", 0.3, engine, flat=True)
        verdict = ("fails, as it must" if f["force_rms"] > A["force_rms"]
                   else "PASSES: the test cannot tell them apart")
        print(f"{engine}, the ablation (the flat guess given as the surface) on the tilted "
              f"plane: force RMS {f['force_rms']:.2f} N (bound {A['force_rms']} N: {verdict}),"
              f" distance max {1e3 * f['distance_max']:.3f} mm")
    print(f"\n{failed} unknown-surface run(s) outside the bounds")
    if args.figure:
        from kdgc.experiments.unknown_surface import figure

        figure(args.figure)
        print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
