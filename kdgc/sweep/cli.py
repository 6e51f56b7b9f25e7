"""``kdgc sweep SPEC.toml --out DIR``: run a sweep (registered by kdgc/cli.py)."""

from __future__ import annotations

import sys

SYNOPSIS = "sweep SPEC.toml --out DIR"
SUMMARY = "a task over a grid of gains/contacts on Dask"

DESCRIPTION = """\
Run a task over a grid of gains/contacts on Dask: one simulation per point of a
grid (or a random sample) of the task's settings, on a local Dask cluster (one
worker process per core) or an existing one.

Every row (the point's settings, its seed, the health-report metrics, whether
it diverged, its wall time) is stored in DIR/sweep.sqlite as it finishes. A
sweep that was stopped (Ctrl-C, a killed client, a lost worker) continues with
--resume, which runs only the missing points. At the end DIR holds
results.csv, best.csv and best.md (the best points) and PNG stability maps and
heatmaps.

examples:
  kdgc sweep sweeps/paper_hybrid.toml --out results/sweep_hybrid
  kdgc sweep sweeps/paper_hybrid.toml --out results/sweep_hybrid --resume
  kdgc sweep spec.toml --out DIR --scheduler tcp://10.0.0.1:8786
  kdgc sweep --out DIR --plots-only
  kdgc sweep --out DIR --rerun 17

The spec format is in docs/sweeps.md.
"""


def _workers(text: str) -> int:
    import argparse

    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0 (0: serial, in this process), "
                                         f"got {n}")
    return n


def add_arguments(p) -> None:
    p.add_argument("spec", metavar="SPEC.toml", nargs="?", default=None,
                   help="the sweep spec (docs/sweeps.md); not needed with --rerun or "
                        "--plots-only (DIR holds it)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="the sweep folder (store, tables, pictures)")
    p.add_argument("--workers", type=_workers, default=None, metavar="N",
                   help="worker processes of the local cluster (default: one per core; "
                        "0: serial, in this process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="use an existing Dask cluster (e.g. tcp://host:8786)")
    p.add_argument("--resume", action="store_true",
                   help="continue the sweep stored in DIR: run only the missing points")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-plots", action="store_true", help="write the tables, no pictures")
    p.add_argument("--plots-only", action="store_true",
                   help="run nothing: redraw the tables and pictures from DIR")
    p.add_argument("--rerun", type=int, default=None, metavar="INDEX",
                   help="run point INDEX of DIR again, alone, and compare it with its row")


def main(args) -> int:
    from kdgc.errors import ConfigurationError
    from kdgc.sweep import plots
    from kdgc.sweep.runner import rerun, run, spec_of
    from kdgc.sweep.spec import load as load_spec
    from kdgc.sweep.worker import METRICS

    if args.plots_only:
        spec = spec_of(args.out)
        if args.spec is not None:  # its [plots] and [best] (the points must be the same)
            given = load_spec(args.spec)
            if given.hash != spec.hash:
                raise ConfigurationError(
                    f"'{args.out}' holds another sweep than {args.spec}; give its own spec "
                    f"or none (the stored one is used)")
            spec.plots, spec.best = given.plots, given.best
        for f in plots.write_all(args.out, spec):
            print(f"wrote {f}")
        return 0
    if args.rerun is not None:
        from kdgc.sweep.table import load

        df = load(args.out)
        if args.rerun not in df.index:
            raise ConfigurationError(f"point {args.rerun} has no row in '{args.out}' yet; "
                                     f"it has rows for {len(df)} points")
        row = rerun(args.out, args.rerun)
        stored = df.loc[args.rerun]
        same = True
        print(f"point {args.rerun}: {'metric':<20}{'stored':>14}{'re-run':>14}")
        for m in (*METRICS, "diverged", "t_diverged"):
            a, b = stored[m], row[m]
            eq = (a == b) or (a != a and b != b)
            same &= bool(eq)
            print(f"  {m:<26}{a!s:>14.14}{b!s:>14.14}  {'' if eq else 'DIFFERENT'}")
        print("same metrics" if same else "the re-run differs from the stored row")
        return 0 if same else 1
    if args.spec is None:
        raise ConfigurationError("give the spec: kdgc sweep SPEC.toml --out DIR (the spec "
                                 "format is in docs/sweeps.md)")
    try:
        res = run(args.spec, args.out, workers=args.workers, scheduler=args.scheduler,
                  resume=args.resume, progress=not args.no_progress,
                  plots=not args.no_plots)
    except KeyboardInterrupt:
        from kdgc.sweep.store import Store

        try:
            with Store(args.out, create=False) as store:
                n, total = store.count(), store.meta().get("points", "?")
        except ConfigurationError:  # (stopped before the store was created)
            n, total = 0, "?"
        print(f"\nstopped: {n} of {total} rows are stored in {args.out}; continue with "
              f"kdgc sweep {args.spec} --out {args.out} --resume", file=sys.stderr)
        return 130
    df = res.table
    n_div = int(df["diverged"].sum()) if len(df) else 0
    n_err = int(((df["error"] != "") & ~df["diverged"]).sum()) if len(df) else 0
    where = (f"{res.workers} workers" if res.workers else "serial" if res.ran else
             "nothing to run")
    print(f"sweep {args.out}: {res.points} points, {res.stored_before} stored before, "
          f"{res.ran} run now ({where}) in {res.wall_time:.1f} s "
          f"(startup {res.startup_time:.1f} s); {n_div} diverged, {n_err} raised")
    for f in res.figures:
        print(f"wrote {f}")
    if res.failed:
        print(f"{len(res.failed)} points could not be run by the cluster (not stored): "
              f"{', '.join(map(str, sorted(res.failed)[:10]))}; first: "
              f"{next(iter(res.failed.values()))}; run again with --resume", file=sys.stderr)
        return 1
    return 0
