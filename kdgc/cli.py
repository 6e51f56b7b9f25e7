"""The ``kdgc`` command line.

    kdgc paper [hybrid|impedance|all] --out DIR   figures, metrics.json, npz, HTML replays
    kdgc panda [position|pose|all] --out DIR       the Panda on a table
    kdgc curved --out DIR                          curved surfaces, another arm
    kdgc view ROBOT [--html PATH] [--no-wait]      the robot at q0 in meshcat
    kdgc robots                                    the registry

Every run writes <run>.png (figure), <run>.npz (arrays), metrics.json and
<run>.html: a meshcat replay (robot, surface, desired path, tip trajectory,
force arrow) that plays from disk in any browser, with no server.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def _write_runs(runs: dict, out: Path, title_of, html: bool = True,
                replay_speed: float = 0.5) -> bool:
    from .experiments import format_table, plot_run

    out.mkdir(parents=True, exist_ok=True)
    metrics_path = out / "metrics.json"
    allm = json.loads(metrics_path.read_text()) if metrics_path.exists() else {}
    ok_all = True
    for name, res in runs.items():
        res.save(out / f"{name}.npz")
        plot_run(res, out / f"{name}.png", title=title_of(name))
        allm[name] = res.meta["metrics"]
        rows = {k: (v["measured"], v["required"], v["passed"])
                for k, v in res.meta["acceptance"].items()}
        print(format_table(f"{name}  ({out / (name + '.png')})", rows))
        if html:
            _write_replay(res, out / f"{name}.html", title_of(name), replay_speed)
        ok_all &= all(r[2] for r in rows.values())
    metrics_path.write_text(json.dumps(allm, indent=2))
    print(f"metrics written to {metrics_path}")
    return ok_all


def _write_replay(res, path: Path, title: str, speed: float) -> None:
    """The meshcat HTML replay of one run (skipped with a note if it cannot be drawn)."""
    from . import viz
    from .errors import KdgcError

    if getattr(res, "robot", None) is None:
        print(f"  replay skipped: the result carries no robot ({path.name})")
        return
    try:
        viz.export_html(res, path, title=title, speed=speed)
    except KdgcError as exc:
        print(f"  replay skipped: {exc}")
        return
    print(f"  replay: {path} (open it in a browser; plays at {speed:g}x real time)")


def _output_dir(out) -> Path:
    """Create the --out folder (and check it is writable) before any simulation runs."""
    import tempfile

    from .errors import ConfigurationError

    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise ConfigurationError(
            f"cannot write the results to --out '{out}': {exc.strerror or exc}; choose a folder "
            "you can write to (it is created if missing)") from exc
    return out


def _html_opts(args) -> dict:
    from .errors import ConfigurationError

    if not args.replay_speed > 0:
        raise ConfigurationError(f"--replay-speed must be > 0, got {args.replay_speed}")
    return {"html": not args.no_html, "replay_speed": args.replay_speed}


def cmd_paper(args) -> int:
    from .experiments import paper_wall

    opts = _html_opts(args)
    out = _output_dir(args.out)
    kinds = ["hybrid", "impedance"] if args.kind == "all" else [args.kind]
    runs = {k: paper_wall(k, progress=not args.no_progress) for k in kinds}
    titles = {"hybrid": "Paper, Fig. 3: hybrid position/force control, planar 3-DOF arm, wall "
                        "x = 0.4 m",
              "impedance": "Paper, Fig. 4: impedance control, planar 3-DOF arm, wall x = 0.4 m"}
    ok = _write_runs(runs, out, titles.get, **opts)
    return 0 if ok or not args.strict else 1


def cmd_panda(args) -> int:
    from .experiments.validation import panda_table

    opts = _html_opts(args)
    out = _output_dir(args.out)
    tasks = ["position", "pose"] if args.task == "all" else [args.task]
    runs = {}
    for task in tasks:
        runs[f"{task}_hybrid"] = panda_table(task, "hybrid", progress=not args.no_progress)
        runs[f"{task}_impedance"] = panda_table(task, "impedance",
                                                progress=not args.no_progress)
    ok = _write_runs(runs, out,
                     lambda n: f"Panda on a frictionless table, task {n.replace('_', ', ')}: "
                               "slide 0.2 m along +y pressing 10 -> 30 N", **opts)
    return 0 if ok or not args.strict else 1


def cmd_curved(args) -> int:
    from .experiments.validation import (
        ablation_acceptance,
        other_arm_table,
        panda_sphere,
        planar_arc,
    )

    opts = _html_opts(args)
    out = _output_dir(args.out)
    progress = not args.no_progress
    runs = {"planar_arc": planar_arc(True, progress=progress),
            "planar_arc_no_Edot": planar_arc(False, progress=progress),
            "panda_sphere": panda_sphere(True, progress=progress),
            "panda_sphere_no_Edot": panda_sphere(False, progress=progress),
            "xarm7_table": other_arm_table(progress=progress)}
    # the runs without Ė are expected to be worse: they pass when they show the degradation
    for name in ("planar_arc", "panda_sphere"):
        ablation_acceptance(runs[f"{name}_no_Edot"], runs[name])
    ok = _write_runs(runs, out, lambda n: n.replace("_", " "), **opts)
    return 0 if ok or not args.strict else 1


def cmd_view(args) -> int:
    """The robot at its start configuration in meshcat (live, or an HTML file)."""
    import time

    from . import viz
    from .registry import load_robot

    robot = load_robot(args.robot, task=args.task)
    if args.html:
        path = viz.show(robot).save_html(args.html, title=f"{robot.name} at q0")
        print(f"wrote {path} (open it in a browser; no server needed)")
        if args.no_wait:
            return 0
    with viz.view(robot) as scene:
        scene.title = f"{robot.name} at q0"
        print(f"meshcat viewer of '{robot.name}' at q0: {scene.url}")
        if args.open:
            scene.window.open()
        if args.no_wait:
            return 0
        print("press Ctrl-C to stop the viewer")
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            print()
    return 0


def cmd_robots(args) -> int:
    from .registry import ROBOTS

    for name, d in ROBOTS.items():
        print(f"{name:<10} task={d.task:<9} tip={d.tip_frame:<16} {d.doc}")
    return 0


def cmd_summary(args) -> int:
    """Registry and a decomposition summary per robot."""
    from . import decompose, load_robot
    from .registry import ROBOTS

    for name in ROBOTS:
        r = load_robot(name, load_visuals=False)
        js = decompose(r.compute(r.q0, np.zeros(r.nv)))
        print(f"{name}: n={r.nv} m={r.task_dim} r={r.redundancy} "
              f"sigma={np.array2string(js.singular_values, precision=4)} "
              f"manipulability={js.manipulability:.4g}")
    return 0


def _add_html_args(p) -> None:
    p.add_argument("--no-html", action="store_true", help="do not write the HTML replays")
    p.add_argument("--replay-speed", type=float, default=0.5,
                   help="playback speed of the HTML replays (1 = real time; default 0.5)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="kdgc", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("paper", help="run the paper's wall experiment (Figs. 3 and 4)")
    p.add_argument("kind", nargs="?", default="all", choices=["hybrid", "impedance", "all"])
    p.add_argument("--out", default="results/paper", help="output folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--strict", action="store_true", help="exit 1 if a threshold is missed")
    _add_html_args(p)
    p.set_defaults(func=cmd_paper)
    p = sub.add_parser("panda", help="the Panda on a table (hybrid and impedance)")
    p.add_argument("task", nargs="?", default="all", choices=["position", "pose", "all"])
    p.add_argument("--out", default="results/panda", help="output folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--strict", action="store_true", help="exit 1 if a threshold is missed")
    _add_html_args(p)
    p.set_defaults(func=cmd_panda)
    p = sub.add_parser("curved", help="curved surfaces (with and without the Ė terms) and xArm 7")
    p.add_argument("--out", default="results/curved", help="output folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--strict", action="store_true",
                   help="exit 1 if a threshold is missed (the runs without Ė must show a "
                        "y_err_max at least 5x that of the runs with Ė)")
    _add_html_args(p)
    p.set_defaults(func=cmd_curved)
    p = sub.add_parser("view", help="show a registry robot at its start configuration in meshcat")
    p.add_argument("robot", help="a registry name (see 'kdgc robots')")
    p.add_argument("--task", default=None, help="task kind (default the robot's own)")
    p.add_argument("--html", metavar="PATH", default=None,
                   help="write a self-contained HTML page of the scene (no server)")
    p.add_argument("--no-wait", action="store_true",
                   help="do not wait for Ctrl-C (with --html: do not start a live viewer)")
    p.add_argument("--open", action="store_true", help="open the viewer in a web browser")
    p.set_defaults(func=cmd_view)
    p = sub.add_parser("robots", help="list the robot registry")
    p.set_defaults(func=cmd_robots)
    p = sub.add_parser("summary", help="decomposition summary of every registry robot")
    p.set_defaults(func=cmd_summary)
    args = parser.parse_args(argv)
    from .errors import KdgcError

    try:
        return args.func(args)
    except KdgcError as exc:
        print(f"kdgc: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
