"""The kdgc command line (``kdgc --help`` lists the commands, from :data:`COMMANDS`).

Every run of ``paper``, ``panda`` and ``curved`` writes <run>.png (figure),
<run>.npz (arrays), metrics.json and <run>.html: a meshcat replay that plays
from disk in any browser, with no server.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
from pathlib import Path

import numpy as np

#: every subcommand: name -> (synopsis, one-line description); ``kdgc --help`` prints
#: this table and every parser registered in :func:`build_parser` must have a row
COMMANDS = {
    "paper": ("paper [hybrid|impedance|all] --out DIR [--engine mujoco]",
              "the paper's wall experiment, Figs. 3-4"),
    "panda": ("panda [position|pose|all] --out DIR [--engine mujoco]",
              "the Panda on a table, both controllers"),
    "curved": ("curved --out DIR [--engine mujoco]", "curved surfaces with/without Ė; xArm 7"),
    "compare": ("compare --out DIR [--engine mujoco]",
                "the KDGC hybrid law against the operational-space hybrid law"),
    "unknown": ("unknown [SURFACE|all] --out DIR [--engine mujoco] [--mu MU]",
                "a surface the controller is not told: the normal estimated online"),
    "view": ("view ROBOT|URDF [--tip FRAME] [--html PATH] [--no-wait]",
             "a registry robot or a URDF at q0 in meshcat"),
    "robots": ("robots", "list the robot registry"),
    "summary": ("summary", "decomposition summary of each robot"),
    "sweep": ("sweep SPEC.toml --out DIR", "a task over a grid of gains/contacts on Dask"),
    "franka": ("franka ADDRESS [--task table|hold] [--model franky-sim] --out DIR",
               "the table task on a Franka at an address (real or simulated)"),
}

DESCRIPTION = """\
kdgc: compliant motion control of kinematically redundant arms (hybrid
position/force and impedance control on the KDGC model).

commands:
{table}

paper, panda, curved and unknown write, for every run, <run>.png (figure),
<run>.npz (arrays), metrics.json and <run>.html: a meshcat replay (robot,
surface, desired path, tip trajectory, force arrow) that plays from disk in any
browser, with no server.

Run 'kdgc COMMAND --help' for the options of a command.
"""

VIEW_DESCRIPTION = """\
Show a registry robot at its start configuration q0, or any URDF arm at its
neutral configuration, in meshcat.

  kdgc view ROBOT                        a live viewer (a local web server) that
                                         stays up until Ctrl-C
  kdgc view ROBOT --html PATH --no-wait  a self-contained HTML page (no server)
  kdgc view ROBOT --html PATH            the page, then the live viewer
  kdgc view arm.urdf --tip tool0         your own arm, loaded as
                                         kdgc.Robot.from_urdf(path, tip_frame=...,
                                         locked_joints="auto")

ROBOT is a registry name ('kdgc robots') or the path of a URDF file. For a
URDF, --tip names the task frame (default: the end of the longest chain, which
is printed with the other chain ends), the joints that do not move it are
locked (--lock), and package:// mesh paths are looked up in --package-dir
(default: the URDF's folder and the folders above it). kdgc prints the tip
frame, the joints and which joints it locked.

With --no-wait and no --html, the live viewer is started and stopped again at
once (a check that it works): its URL is not served once kdgc has exited.
"""


def _command_table() -> str:
    width = max(len(syn) for syn, _ in COMMANDS.values()) + 2
    return "\n".join(f"  {syn:<{width}}{text}" for syn, text in COMMANDS.values())


def _write_runs(runs: dict, out: Path, title_of, html: bool = True,
                replay_speed: float = 0.5) -> bool:
    from kdgc.experiments import format_table, plot_run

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
    from kdgc import viz
    from kdgc.errors import KdgcError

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

    from kdgc.errors import ConfigurationError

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


def _progress(args) -> bool:
    """Whether to draw progress bars: not with --no-progress, and only when stderr is a
    terminal (in a log or a pipe a bar's carriage-return redraws are not erased, and its
    lines end up inside the metrics tables printed on stdout)."""
    if args.no_progress:
        return False
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # replaced or closed stderr
        return False


def _html_opts(args) -> dict:
    from kdgc.errors import ConfigurationError

    if not args.replay_speed > 0:
        raise ConfigurationError(f"--replay-speed must be > 0, got {args.replay_speed}")
    return {"html": not args.no_html, "replay_speed": args.replay_speed}


def cmd_paper(args) -> int:
    from kdgc.experiments import paper_wall

    opts = _html_opts(args)
    out = _output_dir(args.out)
    kinds = ["hybrid", "impedance"] if args.kind == "all" else [args.kind]
    runs = _run_engines(args, lambda engine: {
        k: paper_wall(k, progress=_progress(args), engine=engine) for k in kinds})
    titles = {"hybrid": "Paper, Fig. 3: hybrid position/force control, planar 3-DOF arm, wall "
                        "x = 0.4 m",
              "impedance": "Paper, Fig. 4: impedance control, planar 3-DOF arm, wall x = 0.4 m"}
    ok = _write_runs(runs, out, lambda n: _title(titles, n), **opts)
    return 0 if ok or not args.strict else 1


def _title(titles: dict, name: str) -> str:
    """The title of a run, "(MuJoCo)" added for a run on MuJoCo."""
    if name.endswith("_mujoco"):
        return titles[name[:-7]] + " (MuJoCo)"
    return titles[name]


def cmd_panda(args) -> int:
    from kdgc.experiments.validation import panda_table

    opts = _html_opts(args)
    out = _output_dir(args.out)
    tasks = ["position", "pose"] if args.task == "all" else [args.task]

    def make(engine):
        runs = {}
        for task in tasks:
            for law in ("hybrid", "impedance"):
                runs[f"{task}_{law}"] = panda_table(task, law, progress=_progress(args),
                                                    engine=engine)
        return runs

    runs = _run_engines(args, make)
    ok = _write_runs(runs, out,
                     lambda n: f"Panda on a frictionless table, task "
                               f"{n.removesuffix('_mujoco').replace('_', ', ')}: slide 0.2 m "
                               f"along +y pressing 0 -> 30 N"
                               f"{' (MuJoCo)' if n.endswith('_mujoco') else ''}", **opts)
    return 0 if ok or not args.strict else 1


def cmd_compare(args) -> int:
    from kdgc.experiments import comparison

    out = _output_dir(args.out)
    engine = _engine(args)
    df, results = comparison.compare(engine=engine)
    df.to_csv(out / "comparison.csv", index=False)
    table = comparison.markdown(df)
    (out / "comparison.md").write_text(table + "\n")
    comparison.plot(results, out / "comparison.png")
    print(table)
    print(f"written: {out / 'comparison.csv'}, {out / 'comparison.md'}, "
          f"{out / 'comparison.png'}")
    return 0


def cmd_curved(args) -> int:
    from kdgc.experiments.validation import (
        ablation_acceptance,
        other_arm_table,
        panda_sphere,
        planar_arc,
    )

    opts = _html_opts(args)
    out = _output_dir(args.out)
    progress = _progress(args)

    def make(engine):
        runs = {"planar_arc": planar_arc(True, progress=progress, engine=engine),
                "planar_arc_no_Edot": planar_arc(False, progress=progress, engine=engine),
                "panda_sphere": panda_sphere(True, progress=progress, engine=engine),
                "panda_sphere_no_Edot": panda_sphere(False, progress=progress, engine=engine),
                "xarm7_table": other_arm_table(progress=progress, engine=engine)}
        # the runs without Ė are expected to be worse: they pass when they show it
        for name in ("planar_arc", "panda_sphere"):
            ablation_acceptance(runs[f"{name}_no_Edot"], runs[name])
        return runs

    runs = _run_engines(args, make)
    ok = _write_runs(runs, out, lambda n: n.replace("_", " "), **opts)
    return 0 if ok or not args.strict else 1


def cmd_unknown(args) -> int:
    """The unknown-surface runs (docs/unknown_surface.md): on each surface the controller
    given no surface (kdgc.UnknownSurface) and given the true one, their files and the
    side-by-side figure <surface>_side_by_side.png."""
    from kdgc.errors import ConfigurationError
    from kdgc.experiments import unknown_surface as us

    if not (args.mu >= 0.0 and np.isfinite(args.mu)):
        raise ConfigurationError(f"--mu must be a friction coefficient >= 0, got {args.mu}")
    if args.length is not None and not (args.length > 0.0 and np.isfinite(args.length)):
        raise ConfigurationError(f"--length must be a slide length > 0 [m], got {args.length}")
    opts = _html_opts(args)
    out = _output_dir(args.out)
    names = us.CASES if args.surface == "all" else (args.surface,)
    progress = _progress(args)

    def make(engine):
        return {f"{name}_{key}": us.run(name, args.mu, known=known, engine=engine,
                                        length=args.length, progress=progress)[0]
                for name in names for key, known in (("unknown", False), ("known", True))}

    runs = _run_engines(args, make)
    ok = _write_runs(runs, out, lambda n: n.replace("_", " ") + f", μ = {args.mu:g}", **opts)
    for suffix in ("", "_mujoco") if args.engine == "mujoco" else ("",):
        for name in names:
            path = out / f"{name}_side_by_side{suffix}.png"
            us.figure(path, name, args.mu, length=args.length,
                      results={key: runs[f"{name}_{key}{suffix}"] for key in ("unknown",
                                                                             "known")})
            print(f"side by side: {path}")
    return 0 if ok or not args.strict else 1


#: how many folders above a URDF's own ``kdgc view`` searches for package:// meshes
PACKAGE_DIR_LEVELS = 5


def _chain_ends(model) -> list[tuple[str, int]]:
    """(name, joints on its chain) of the body frames no other body frame hangs below,
    most joints first (ties in the model's frame order)."""
    import pinocchio as pin

    def dofs(frame):
        return sum(model.joints[j].nv for j in model.supports[frame.parentJoint] if j > 0)

    bodies = [f for f in model.frames if f.type == pin.FrameType.BODY]
    parents = {f.parentFrame for f in model.frames}
    ids = {f.name: i for i, f in enumerate(model.frames)}
    ends = [f for f in bodies if ids[f.name] not in parents and dofs(f) > 0]
    return sorted(((f.name, dofs(f)) for f in ends), key=lambda e: -e[1])


def _view_urdf(args):
    """The Robot of ``kdgc view PATH.urdf`` (tip frame, locks and package dirs from the
    options), and the lines that say what was loaded."""
    import pinocchio as pin

    from kdgc.errors import ConfigurationError, URDFError
    from kdgc.robot import Robot
    from kdgc.urdf import validate_urdf

    path = validate_urdf(args.robot)
    if args.package_dir:
        dirs = [Path(d) for d in args.package_dir]
    else:
        dirs = [path.resolve().parent, *path.resolve().parents[1:PACKAGE_DIR_LEVELS + 1]]
    lock = _lock_arg("auto" if args.lock is None else args.lock)
    lines = []
    tip = args.tip
    if tip is None:
        try:
            model = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # pinocchio raises ValueError/RuntimeError
            raise URDFError(path, f"Pinocchio could not build the model: {exc}") from exc
        ends = _chain_ends(model)
        if not ends:
            raise ConfigurationError(
                f"{path.name}: no link is moved by a joint, so there is no tip frame to "
                "choose; pass --tip FRAME")
        tip = ends[0][0]
        others = ", ".join(f"{n} ({k} joints)" for n, k in ends[1:6])
        lines.append(f"tip frame '{tip}' (the end of the longest chain, {ends[0][1]} "
                     f"joints; choose another with --tip FRAME"
                     + (f"; other chain ends: {others})" if others else ")"))
    robot = Robot.from_urdf(path, tip_frame=tip, task=args.task or "position",
                            package_dirs=[str(d) for d in dirs if d.is_dir()],
                            locked_joints=lock)
    lines.append(f"{robot.name}: {robot.nv} joints ({', '.join(robot.joint_names)}), "
                 f"tip frame '{robot.tip_frame}', task '{robot.task}'")
    if robot.locked_joints:
        how = "do not move the tip" if lock == "auto" else "were given with --lock"
        lines.append(f"locked {len(robot.locked_joints)} joints that {how}: "
                     + ", ".join(robot.locked_joints))
    else:
        lines.append("no joint locked")
    return robot, lines


def _lock_arg(text: str):
    """``--lock``: "auto", "none" (no joint) or joint names separated by commas."""
    if text == "none":
        return ()
    if text == "auto":
        return text
    return [j.strip() for j in text.split(",") if j.strip()]


def _is_urdf_path(text: str) -> bool:
    """Whether the ROBOT argument of ``kdgc view`` names a file rather than a registry robot."""
    import os

    return text.lower().endswith(".urdf") or os.sep in text or Path(text).is_file()


def cmd_view(args) -> int:
    """The robot at its start configuration in meshcat (live, or an HTML file)."""
    import time

    from kdgc import viz
    from kdgc.errors import ConfigurationError
    from kdgc.registry import ROBOTS, load_robot

    if args.open and args.no_wait:
        raise ConfigurationError(
            "--open needs a live viewer that stays up, and --no-wait stops it at once; drop "
            "--no-wait (Ctrl-C stops the viewer), or write a page with --html PATH and open "
            "that file in a browser")
    if args.robot not in ROBOTS and _is_urdf_path(args.robot):
        robot, lines = _view_urdf(args)
        for line in lines:
            print(line)
    elif args.robot not in ROBOTS:
        raise ConfigurationError(
            f"unknown robot {args.robot!r}: not a registry robot ({', '.join(ROBOTS)}) nor "
            "a URDF file; give a registry name or the path of a .urdf file")
    else:
        extra = {}
        if args.tip is not None:
            extra["tip_frame"] = args.tip
        if args.lock is not None:
            extra["locked_joints"] = _lock_arg(args.lock)
        if args.package_dir:
            extra["package_dirs"] = args.package_dir
        robot = load_robot(args.robot, task=args.task, **extra)
    if args.html:
        path = viz.show(robot).save_html(args.html, title=f"{robot.name} at q0")
        print(f"wrote {path} (open it in a browser; no server needed)")
        if args.no_wait:
            return 0
    banner = io.StringIO()
    with contextlib.redirect_stdout(banner):  # meshcat's own "open ... URL" banner
        scene = viz.view(robot)
    for line in banner.getvalue().splitlines():
        if "visualizer by visiting" not in line and not line.startswith("http"):
            print(line)
    with scene:
        scene.title = f"{robot.name} at q0"
        url = scene.url
        if not args.no_wait:
            print(f"meshcat viewer of '{robot.name}' at q0: {url}")
            if args.open:
                scene.window.open()
            print("press Ctrl-C to stop the viewer")
            try:
                while True:
                    time.sleep(1.0)
            except KeyboardInterrupt:
                print()
    if args.no_wait:
        print(f"started a live meshcat viewer of '{robot.name}' at {url} and stopped it again "
              "(--no-wait): nothing serves that URL now. To look at the robot, run without "
              "--no-wait (the viewer stays up until Ctrl-C), or write a page that needs no "
              "server with --html PATH --no-wait.")
    return 0


def cmd_robots(args) -> int:
    from kdgc.registry import ROBOTS

    for name, d in ROBOTS.items():
        print(f"{name:<10} task={d.task:<9} tip={d.tip_frame:<16} {d.doc}")
    return 0


def cmd_summary(args) -> int:
    """Registry and a decomposition summary per robot."""
    from kdgc import decompose, load_robot
    from kdgc.registry import ROBOTS

    for name in ROBOTS:
        r = load_robot(name, load_visuals=False)
        js = decompose(r.compute(r.q0, np.zeros(r.nv)))
        print(f"{name}: n={r.nv} m={r.task_dim} r={r.redundancy} "
              f"sigma={np.array2string(js.singular_values, precision=4)} "
              f"manipulability={js.manipulability:.4g}")
    return 0


def _add_engine_arg(p) -> None:
    p.add_argument("--engine", default="kdgc", choices=["kdgc", "mujoco"],
                   help="the plant: kdgc's own simulator (default) or MuJoCo's contact solver; "
                        "with mujoco the runs are also made on kdgc's engine and both "
                        "engines' metrics are printed side by side (MuJoCo's files get the "
                        "suffix _mujoco)")
    p.add_argument("--collisions", default="tip", choices=["tip", "all"],
                   help="(mujoco) which bodies touch the surface: the tip only (default) or "
                        "all links too (link-surface contacts are reported)")


def _engine(args):
    """The engine of --engine / --collisions ("kdgc" or kdgc.MuJoCo options)."""
    from kdgc.errors import ConfigurationError

    if args.engine == "kdgc":
        if args.collisions != "tip":
            raise ConfigurationError("--collisions all needs --engine mujoco (kdgc's engine "
                                     "has a contact at the tip only)")
        return "kdgc"
    from kdgc.simulation.engines import MuJoCo

    return MuJoCo(collisions=args.collisions)


def _run_engines(args, make) -> dict:
    """``make(engine)`` → {name: result} on kdgc's engine, and with --engine mujoco also on
    MuJoCo (names suffixed _mujoco); prints both engines' metrics side by side."""
    engine = _engine(args)
    runs = make("kdgc")
    if engine == "kdgc":
        return runs
    mj = {f"{name}_mujoco": res for name, res in make(engine).items()}
    print(_side_by_side(runs, mj))
    return {**runs, **mj}


def _side_by_side(runs: dict, mj: dict) -> str:
    """The metrics of each run on both engines, with MuJoCo's thresholds."""
    lines = []
    for name, res in runs.items():
        other = mj[f"{name}_mujoco"]
        acc = other.meta["acceptance"]
        keys = list(dict.fromkeys([*acc, *res.meta["acceptance"]]))
        lines.append(f"{name}: kdgc engine vs MuJoCo ({other.meta.get('mujoco_version', '')})")
        lines.append(f"  {'metric':<28}{'kdgc':>14}{'mujoco':>14}  {'required (mujoco)':<22}ok")
        for key in keys:
            a = res.meta["metrics"].get(key)
            b = other.meta["metrics"].get(key)
            if key in acc:
                req, ok = acc[key]["required"], "yes" if acc[key]["passed"] else "NO"
            else:
                req, ok = "-", ""
            fa = "n/a" if not isinstance(a, float | int) else f"{a:.4g}"
            fb = "n/a" if not isinstance(b, float | int) else f"{b:.4g}"
            lines.append(f"  {key:<28}{fa:>14}{fb:>14}  {req!s:<22}{ok}")
        contacts = other.meta.get("link_contacts")
        if contacts:
            for c in contacts:
                lines.append(f"  link-surface contact: {c['link']} from t = {c['first_t']:.3f} s"
                             f" to {c['last_t']:.3f} s, deepest {c['max_depth'] * 1e3:.2f} mm")
    return "\n".join(lines)


def _add_run_args(p, out: str, strict: str) -> None:
    """The options of a command that runs simulations and writes their files: --out,
    --no-progress, --strict (its help ``strict``), the engine's and the replays'."""
    p.add_argument("--out", default=out, help="output folder")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bar (there is none when stderr is not a terminal)")
    p.add_argument("--strict", action="store_true", help=strict)
    _add_engine_arg(p)
    _add_html_args(p)


def _add_html_args(p) -> None:
    p.add_argument("--no-html", action="store_true", help="do not write the HTML replays")
    p.add_argument("--replay-speed", type=float, default=0.5,
                   help="playback speed of the HTML replays (1 = real time; default 0.5)")


def cmd_franka(args) -> int:
    """The table task (or a hold) on a Franka through kdgc.hardware (docs/hardware.md)."""
    import numpy as np

    from kdgc.control.policies import JointFriction
    from kdgc.experiments.validation import table_setup
    from kdgc.hardware import Franka, Safety, SafetyStop, run
    from kdgc.registry import load_robot

    gravity = None  # (the gravity the robot adds: kdgc's model's, or franky-sim's own)
    if args.model == "franky-sim":  # the FR3 with franky-sim's motor armature and friction
        from kdgc.hardware import franky_sim

        robot, gravity = franky_sim.robot(), franky_sim.gravity_model()
    else:
        robot = load_robot("fr3")
    friction = {"none": None, "model": JointFriction(),
                "observer": JointFriction(observer=True)}[args.friction]
    arm = Franka(args.address, robot, force=args.force, realtime=args.realtime,
                 wait=args.wait, gravity=gravity)
    q0 = arm.read_once().q
    if args.task == "table":  # a plane at the start tip, slide 0.1 m along +y, 0 -> 30 N
        # (ramped from zero: a 10 N start is a step the force loop answers with 110 N at
        # the tip, which Franka's 1 N m per cycle rate limit cannot follow)
        task = dict(q0=q0, slide=(0.0, 0.1, 0.0), force=(0.0, 30.0),
                    friction_compensation=friction, stiffness=args.stiffness,
                    damping=args.contact_damping)
        ctrl, contact, _, _ = table_setup(robot, "hybrid", **task)
        if args.force == "observer":  # its 16 Hz low-pass is a lag in the force loop: the
            # default gains keep a damping ratio of 0.07 with it (docs/hardware.md)
            from kdgc.hardware._observer import OBSERVER_BANDWIDTH, observer_gains

            gains = observer_gains(robot, ctrl.surface, contact, ctrl.position)
            ctrl, _, _, _ = table_setup(robot, "hybrid", gains=gains, **task)
            print(f"kdgc: the force gains fitted for the observer's lag "
                  f"({OBSERVER_BANDWIDTH:.0f} Hz) against {args.stiffness:g} N/m: "
                  f"K_F = {gains.K_F:.3g}, I_F = {gains.I_F:.3g} 1/s, D_v = {gains.D_v:.3g} "
                  f"N s/m")
    else:
        from kdgc.control.controllers import ImpedanceController
        from kdgc.control.null_objectives import JointPosture
        from kdgc.control.references import ConstantReference

        p0 = robot.compute(q0, np.zeros(robot.nv)).p
        ctrl = ImpedanceController(robot, None, position=ConstantReference(p0),
                                   null=JointPosture(q0, 2.0), friction=friction)
    out = _output_dir(args.out)
    try:
        res = run(arm, ctrl, args.duration, progress=not args.no_progress,
                  safety=Safety(max_penetration=args.max_penetration or None))
        code = 0
    except SafetyStop as exc:
        print(f"kdgc: {exc}", file=sys.stderr)
        res, code = exc.result, 1
    finally:
        arm.close()
    path = res.save(out / f"franka_{args.task}.npz")
    print(res.report())
    print(f"wrote {path}")
    if len(res.t) > 1:  # the run's six panels (force, tangential error, ..., joint speeds)
        from kdgc.experiments.plots import plot_run

        task = {"table": "the table task", "hold": "holding the start tip"}[args.task]
        figure = out / f"franka_{args.task}.png"
        plot_run(res, figure, title=f"Franka at {args.address}: {task}"
                 + ("" if res.meta.get("complete", True) else " (stopped)"))
        print(f"wrote {figure}")
    return code


def build_parser() -> argparse.ArgumentParser:
    """The ``kdgc`` argument parser (one subparser per row of :data:`COMMANDS`)."""
    parser = argparse.ArgumentParser(
        prog="kdgc", usage="kdgc [-h] COMMAND ...",
        description=DESCRIPTION.format(table=_command_table()),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    # the command table of the description lists the commands; argparse's own list would
    # repeat it (wrapped), so it is suppressed
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                help=argparse.SUPPRESS)

    def add(name, formatter_class=argparse.HelpFormatter, description=None):
        text = COMMANDS[name][1]
        return sub.add_parser(name, prog=f"kdgc {name}", help=text,
                              description=description or text[0].upper() + text[1:] + ".",
                              formatter_class=formatter_class)

    p = add("paper")
    p.add_argument("kind", nargs="?", default="all", choices=["hybrid", "impedance", "all"])
    _add_run_args(p, "results/paper", "exit 1 if a threshold is missed")
    p.set_defaults(func=cmd_paper)
    p = add("panda")
    p.add_argument("task", nargs="?", default="all", choices=["position", "pose", "all"])
    _add_run_args(p, "results/panda", "exit 1 if a threshold is missed")
    p.set_defaults(func=cmd_panda)
    p = add("curved")
    _add_run_args(p, "results/curved", "exit 1 if a threshold is missed (the runs without Ė "
                  "must show a y_err_max at least 5x that of the runs with Ė)")
    p.set_defaults(func=cmd_curved)
    p = add("compare")
    p.add_argument("--out", default="results/compare", help="output folder")
    _add_engine_arg(p)
    p.set_defaults(func=cmd_compare)
    from kdgc.experiments.unknown_surface import CASES  # (kdgc is imported already)

    p = add("unknown")
    p.add_argument("surface", nargs="?", default="tilted", choices=[*CASES, "all"],
                   help="the surface (kdgc.experiments.unknown_surface.CASES; default tilted, "
                        "a plane tilted 30° with the flat plane as the guess)")
    p.add_argument("--mu", type=float, default=0.3, help="friction coefficient (default 0.3)")
    p.add_argument("--length", type=float, default=None,
                   help="the slide's length [m] (default the case's: 0.3 m, around the "
                        "cylinder its ±40°)")
    _add_run_args(p, "results/unknown", "exit 1 if a bound is missed")
    p.set_defaults(func=cmd_unknown)
    p = add("view", argparse.RawDescriptionHelpFormatter, VIEW_DESCRIPTION)
    p.add_argument("robot", help="a registry name (see 'kdgc robots') or the path of a URDF")
    p.add_argument("--task", default=None,
                   help="task kind (default the robot's own; for a URDF 'position')")
    p.add_argument("--tip", metavar="FRAME", default=None,
                   help="tip frame (default: the registry's; for a URDF the end of the "
                        "longest chain)")
    p.add_argument("--lock", metavar="auto|none|J1,J2", default=None,
                   help="joints to lock: 'auto' (those that do not move the tip; the default "
                        "for a URDF), 'none', or names separated by commas")
    p.add_argument("--package-dir", metavar="DIR", action="append", default=None,
                   help="folder resolving package:// mesh paths (repeatable; default for a "
                        "URDF: its folder and the folders above it)")
    p.add_argument("--html", metavar="PATH", default=None,
                   help="write a self-contained HTML page of the scene (no server)")
    p.add_argument("--no-wait", action="store_true",
                   help="exit at once: with --html, only write the page; without it, the "
                        "live viewer is started and stopped again (its URL then serves "
                        "nothing)")
    p.add_argument("--open", action="store_true",
                   help="open the live viewer in a web browser (not with --no-wait)")
    p.set_defaults(func=cmd_view)
    p = add("robots")
    p.set_defaults(func=cmd_robots)
    p = add("summary")
    p.set_defaults(func=cmd_summary)
    from kdgc.sweep import cli as sweep_cli  # (light: dask is imported when a sweep runs)

    p = add("sweep", argparse.RawDescriptionHelpFormatter, sweep_cli.DESCRIPTION)
    sweep_cli.add_arguments(p)
    p.set_defaults(func=sweep_cli.main)
    p = add("franka")
    p.add_argument("address", help="the robot's host name or IP address (franky-sim: 127.0.0.1)")
    p.add_argument("--task", default="table", choices=["table", "hold"],
                   help="table: a plane at the start tip, slide 0.1 m pressing 0 -> 30 N "
                        "(hybrid law); hold: the impedance law holding the start tip")
    p.add_argument("--force", default="robot", choices=["robot", "observer"],
                   help="the force the controller reads: robot (the robot's own estimate, "
                        "-O_F_ext_hat_K; franky-sim leaves it at zero) or observer (kdgc's "
                        "momentum observer on the measured joint torques tau_J and the "
                        "model, docs/hardware.md)")
    p.add_argument("--model", default="fr3", choices=["fr3", "franky-sim"],
                   help="kdgc's model of the arm: fr3 (kdgc.load_robot('fr3'), a real FR3) "
                        "or franky-sim (the FR3 with franky-sim's motor armature, joint "
                        "friction, damping and link inertias, which its load_model() does "
                        "not report, and the gravity it adds to every command taken off as "
                        "its own model's)")
    p.add_argument("--friction", default="observer", choices=["none", "model", "observer"],
                   help="the joints' Coulomb friction compensated by the friction observer "
                        "(default; within the model's F_c), the model F_c tanh(v/v_s), or "
                        "not (docs/conventions.md §2.15)")
    p.add_argument("--duration", type=float, default=2.5,
                   help="run length [s] (the table task: a 1 s slide, then a hold)")
    p.add_argument("--stiffness", type=float, default=1e4,
                   help="the table's contact stiffness [N/m] the task is planned for, and "
                        "with --force observer the force gains fitted for (default 1e4, "
                        "tests/franka_server.py's table; a stiffer table needs its own)")
    p.add_argument("--contact-damping", type=float, default=100.0,
                   help="the table's contact damping [N s/m] (default 100)")
    p.add_argument("--max-penetration", type=float, default=0.01,
                   help="the safety layer's bound on the tip's depth into the table [m] "
                        "(default 0.01: 100 N on a 1e4 N/m table; a table lower than the "
                        "start tip, or none, is stopped there; raise it for a soft "
                        "surface, 0 for no bound)")
    p.add_argument("--realtime", default="ignore", choices=["ignore", "enforce"],
                   help="enforce on a real robot (a real-time kernel)")
    p.add_argument("--wait", default="spin", choices=["spin", "block"],
                   help="how each cycle waits for the robot's state: spin (poll libfranka's "
                        "socket: the core stays awake, one core at 100 %%) or block "
                        "(libfranka's blocking receive; docs/hardware.md)")
    p.add_argument("--out", default="results/franka", help="output folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_franka)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from kdgc.errors import KdgcError

    try:
        return args.func(args)
    except KdgcError as exc:
        print(f"kdgc: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
