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

    def reset(self):
        self.ctrl.reset()

    def _records(self):  # the controller's diagnostics, logged by the loop as in a run
        return self.ctrl._records()

    def __call__(self, t, q, v, f):
        t0 = time.perf_counter()
        tau = self.ctrl(t, q, v, f)
        self.times.append(time.perf_counter() - t0)
        return tau


def main(seconds: float = 10.0) -> None:
    from franka_server import Server

    import kdgc
    from kdgc.hardware import Franka, run

    fr3 = kdgc.load_robot("fr3")
    with tempfile.TemporaryDirectory() as tmp:
        server = Server(Path(tmp))  # (on the last core, this process on the others)
        try:
            arm = Franka(server.address, fr3)
            q0 = arm.read_once().q
            s0 = fr3.compute(q0, np.zeros(7))
            ctrl = kdgc.ImpedanceController(fr3, None, position=kdgc.ConstantReference(s0.p),
                                            null=kdgc.JointPosture(q0, 2.0))
            timed = Timed(ctrl)
            res = run(arm, timed, seconds)
        finally:
            server.close()
    calls, returns = np.array(arm.read_calls), np.array(arm.read_returns)
    write = np.array(arm.write_times)[100:len(calls) + 99]
    cycle = (calls[1:] - returns[:-1])[100:]  # (the first 0.1 s warms the caches)
    write = write[:len(cycle)]
    own = cycle - write
    step = np.array(timed.times)[100:len(own) + 100]
    wait = (returns - calls)[100:]
    loop_part = res.diagnostics["compute_time"][100:len(own) + 100]  # read → write call
    us = 1e6
    print(f"FR3 on franky-sim, {seconds:g} s at 1 kHz, {len(own)} cycles "
          f"(pylibfranka, impedance controller, diagnostics on)")
    for name, x in (("loop's own time", own), ("controller step", step),
                    ("overhead (own - step)", own - step),
                    ("  in the loop", loop_part - step),
                    ("  in the interface", own - loop_part),
                    ("libfranka writeOnce", write), ("own + writeOnce", cycle),
                    ("wait in readOnce", wait)):
        print(f"  {name:<22} p50 {np.percentile(x, 50) * us:7.1f} us   "
              f"p99 {np.percentile(x, 99) * us:7.1f} us")
    ratio = np.percentile(own - step, 50) / np.percentile(step, 50)
    print(f"  overhead / step (p50) {ratio:.2f} (target <= 2); own p99 target <= 100 us")
    print(f"  the loop's timing: late {res.meta['timing']['late']}, missed "
          f"{res.meta['timing']['missed']}")


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 10.0)
