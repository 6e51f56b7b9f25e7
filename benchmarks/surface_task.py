"""The surface task from free space, the issue's full case (not a test: ten runs of about
15 s each, a minute or two):

    python benchmarks/surface_task.py [--passes 5]

The Panda with a 0.1 m, 0.5 kg tool ("pose" task) wipes a raster of 5 passes, 2 cm pitch,
8 cm wide at 10 N and 5 cm/s (μ = 0.3) over a ball of radius 0.2 m from 2 cm above it and
over a post (a vertical cylinder of radius 0.1 m) from 2 cm beside it, on kdgc's engine and
on MuJoCo (kdgc.experiments.surface_tasks.wipe); then on the ball with the wrist sensor
(5 cm from the flange, turned 30°, the tool its payload): its payload identified and
removed, and not compensated at all. Printed: from the first contact + 0.2 s to the
pattern's end the tip's largest distance from the pattern along the surface, the normal
force's range and its largest error against 10 N, the tool axis' largest angle from the
normal; over the whole run the largest contact force (the impact and the press) and
max |τ|/effort limit (and over its first 0.1 s); the first contact's time.
"""

from __future__ import annotations

import argparse
import time
import warnings

from kdgc.experiments import surface_tasks as st

COLUMNS = (("tracking max [µm]", "tracking_max", 1e6, "{:.2f}"),
           ("normal force [N]", None, None, None),
           ("\\|f − 10 N\\| max [N]", "force_err_max", 1.0, "{:.4f}"),
           ("tool axis max [°]", "axis_angle_max_deg", 1.0, "{:.4f}"),
           ("impact peak [N]", "impact_peak", 1.0, "{:.2f}"),
           ("peak force [N]", "peak_force", 1.0, "{:.2f}"),
           ("effort ratio", "effort_ratio_max", 1.0, "{:.3f}"),
           ("… first 0.1 s", "effort_ratio_first", 1.0, "{:.3f}"),
           ("contact at [s]", "t_press", 1.0, "{:.3f}"))


def row(label: str, m: dict) -> str:
    """A row of the table (markdown)."""
    cells = [label]
    for _, key, scale, fmt in COLUMNS:
        if key is None:
            cells.append(f"{m['force_min']:.4f}–{m['force_max']:.4f}")
        else:
            cells.append(fmt.format(m[key] * scale))
    return "| " + " | ".join(cells) + " |"


def run(label: str, **kw) -> dict:
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = st.wipe(**kw)
    m = res.meta["task_metrics"]
    print(row(label, m), f"({time.perf_counter() - t0:.1f} s, {len(caught)} warning(s))",
          flush=True)
    for w in caught:
        print(f"    warning: {str(w.message)[:160]}")
    return m


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--passes", type=int, default=st.PASSES)
    args = ap.parse_args(argv)
    print(f"raster {args.passes} passes x {st.WIDTH * 100:g} cm, pitch {st.PITCH * 100:g} cm, "
          f"{st.FORCE:g} N at {st.SPEED * 100:g} cm/s, mu = {st.MU:g}, start {st.GAP * 100:g} cm "
          f"off; bounds: {st.ACCEPTANCE}")
    print("| run | " + " | ".join(c[0] for c in COLUMNS) + " |")
    print("|---" * (len(COLUMNS) + 1) + "|")
    results = {}
    for surface in ("ball", "post"):
        for engine in ("kdgc", "mujoco"):
            results[(surface, engine)] = run(f"{surface}, {engine}", surface=surface,
                                             engine=engine, passes=args.passes)
    robot = st.panda_with_tool()
    sensor = st.identified_sensor(robot)
    est = sensor.estimate
    print(f"(wrist sensor identified under noise: mass {est.mass:.6f} kg (true "
          f"{st.TOOL_MASS}), com {est.com.round(6).tolist()} m, force bias z {est.bias[2]:.6f} "
          f"N (true {st.SENSOR_BIAS[2]}))")
    for surface in ("ball", "post"):
        results[(surface, "identified")] = run(f"{surface}, kdgc, sensor identified",
                                               surface=surface, passes=args.passes,
                                               sensor=sensor)
        results[(surface, "none")] = run(f"{surface}, kdgc, sensor uncompensated",
                                         surface=surface, passes=args.passes,
                                         sensor=st.uncompensated_sensor())
    ok = all(m["tracking_max"] <= st.ACCEPTANCE["tracking_max"]
             and m["force_err_max"] <= st.ACCEPTANCE["force_err_max"]
             and m["axis_angle_max_deg"] <= st.ACCEPTANCE["axis_angle_max_deg"]
             and m["peak_force"] <= st.ACCEPTANCE["peak_force"]
             and m["effort_ratio_max"] <= st.ACCEPTANCE["effort_ratio_max"]
             for key, m in results.items() if key[1] != "none")
    print("acceptance (every run but the uncompensated sensor's):", "met" if ok else "NOT MET")


if __name__ == "__main__":
    main()
