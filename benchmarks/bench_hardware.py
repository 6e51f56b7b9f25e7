"""The control loop's own time per cycle on a Franka, against franky-sim.

    python benchmarks/bench_hardware.py [seconds]

Starts franky-sim (tests/franka_server.py, another process on the loopback), runs an
impedance controller holding the FR3's tip through pylibfranka for 10 s at 1 kHz, and
prints, per cycle, p50 and p99 of

* the loop's own time: from readOnce's return to the next readOnce call, less the time in
  libfranka's writeOnce — the state conversion, the controller, the safety layer, the
  logging, the command object; libfranka's two calls (the wait in readOnce, the send in
  writeOnce) are excluded, and printed apart;
* the controller step alone, timed in the same run;
* the overhead, own − step, split into the loop's part (the safety layer, the logging:
  ``diagnostics["compute_time"]`` less the step) and the interface's (the state's
  conversion to numpy, the command object). The target: p99 of the own time <= 100 us,
  overhead <= 2x the step; CI does not gate on timing.

The server runs on the last core and the loop on the others where the machine has more
than one (``os.sched_setaffinity``), as a robot's PC keeps its control loop off the other
work.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))


class Timed:
    """The controller, with the time of each call [s]."""

    def __init__(self, ctrl):
        self.ctrl, self.dt, self.times = ctrl, ctrl.dt, []
        self.position, self.surface = ctrl.position, ctrl.surface
        self._buf = ctrl._buf  # (its step's info: the tip speed the safety layer bounds)
        self.applied = ctrl.applied  # (the torque the safety layer let through, passed on)

    def reset(self):
        self.ctrl.reset()

    def _records(self):  # the controller's diagnostics, logged by the loop as in a run
        return self.ctrl._records()

    def __call__(self, t, q, v, f):
        t0 = time.perf_counter()
        tau = self.ctrl(t, q, v, f)
        self.times.append(time.perf_counter() - t0)
        return tau


OWN = "loop's own time"


def measure(seconds: float, wait: str) -> dict:
    """One run of ``seconds`` against a new server, the Franka's ``wait`` as given: the
    per-cycle times [s] of the docstring's rows, and the loop's late/missed counts."""
    from franka_server import Server

    import kdgc
    from kdgc.hardware import Franka, run

    fr3 = kdgc.load_robot("fr3")
    with tempfile.TemporaryDirectory() as tmp:
        server = Server(Path(tmp))  # (on the last core, this process on the others)
        try:
            arm = Franka(server.address, fr3, wait=wait)
            q0 = arm.read_once().q
            s0 = fr3.compute(q0, np.zeros(7))
            ctrl = kdgc.ImpedanceController(fr3, None, position=kdgc.ConstantReference(s0.p),
                                            null=kdgc.JointPosture(q0, 2.0))
            timed = Timed(ctrl)
            res = run(arm, timed, seconds)
            arm.close()
        finally:
            server.close()
    calls, returns = np.array(arm.read_calls), np.array(arm.read_returns)
    write = np.array(arm.write_times)[100:len(calls) + 99]
    cycle = (calls[1:] - returns[:-1])[100:]  # (the first 0.1 s warms the caches)
    write = write[:len(cycle)]
    own = cycle - write
    step = np.array(timed.times)[100:len(own) + 100]
    wait_t = (returns - calls)[100:]
    loop_part = res.diagnostics["compute_time"][100:len(own) + 100]  # read → write call
    return {"rows": {OWN: own, "controller step": step,
                     "overhead (own - step)": own - step,
                     "  in the loop": loop_part - step,
                     "  in the interface": own - loop_part,
                     "libfranka writeOnce": write, "own + writeOnce": cycle,
                     "wait for the state": wait_t},
            "cycles": len(own), "wait": arm.describe()["wait"],
            "late": res.meta["timing"]["late"], "missed": res.meta["timing"]["missed"]}


def main(seconds: float = 10.0) -> None:
    us = 1e6
    runs = {wait: measure(seconds, wait) for wait in ("block", "spin")}
    print(f"FR3 on franky-sim, {seconds:g} s at 1 kHz per run (pylibfranka, impedance "
          f"controller, diagnostics on); Franka(wait='spin'), the default, against "
          f"wait='block' (the baseline: libfranka's blocking receive), measured in this run")
    print(f"  {'':<24}{'block p50':>11}{'p99':>9}   {'spin p50':>10}{'p99':>9}   "
          f"{'spin/block p50':>15}{'p99':>7}")
    b, s = runs["block"]["rows"], runs["spin"]["rows"]
    for name in b:
        pb, ps = (np.percentile(b[name], (50, 99)) * us, np.percentile(s[name], (50, 99)) * us)
        ratio = ("" if name.startswith("  ") or name.startswith("overhead") else
                 f"{ps[0] / pb[0]:15.2f}{ps[1] / pb[1]:7.2f}")
        print(f"  {name:<24}{pb[0]:9.1f}us{pb[1]:8.1f}us   {ps[0]:8.1f}us{ps[1]:8.1f}us   "
              f"{ratio}")
    for wait, r in runs.items():
        x = r["rows"]
        ratio = (np.percentile(x["overhead (own - step)"], 50)
                 / np.percentile(x["controller step"], 50))
        print(f"  {wait} (as run: {r['wait']}): {r['cycles']} cycles, overhead / step (p50) "
              f"{ratio:.2f} (target <= 2), own p99 "
              f"{np.percentile(x[OWN], 99) * us:.1f} us (target <= 100 us); "
              f"late {r['late']}, missed {r['missed']}")


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 10.0)
