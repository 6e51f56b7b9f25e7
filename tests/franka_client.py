"""Another client of the franky-sim server (tests/franka_server.py), in its own process
(pylibfranka's blocking calls hold the GIL: two clients in one process starve each other):

    python tests/franka_client.py ADDRESS SECONDS TORQUE

It connects, starts torque control and pushes joint 1 with TORQUE [N m] (ramped up over
0.1 s; the robot adds gravity; the other joints damped), and after SECONDS [s] ends its
run as kdgc's Franka.stop() does, the last torque with ``motion_finished``, with the arm
still moving; then it exits, which closes the connection. It prints ``driving`` once in
torque control and ``ended <joint speeds>`` at its end. It kills itself after 20 s
whatever happens (SIGALRM's default action), so a test waiting on the server is never
left waiting on it.
"""

from __future__ import annotations

import os
import signal
import sys


def main() -> int:
    signal.alarm(20)
    import pylibfranka as plf

    address, duration, torque = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
    robot = plf.Robot(address, plf.RealtimeConfig.kIgnore)
    robot.set_collision_behavior([100.0] * 7, [100.0] * 7, [100.0] * 6, [100.0] * 6)
    ctrl = robot.start_torque_control()
    print("driving", flush=True)
    cmd, t = plf.Torques([0.0] * 7), 0.0
    while True:
        state, period = ctrl.readOnce()
        t += period.to_sec()
        cmd.tau_J = [torque * min(t / 0.1, 1.0)] + [-5.0 * v for v in state.dq[1:]]
        if t >= duration:
            cmd.motion_finished = True
            ctrl.writeOnce(cmd)
            print("ended", " ".join(f"{v:.4f}" for v in state.dq), flush=True)
            os._exit(0)  # (the connection closes with the process)
        ctrl.writeOnce(cmd)


if __name__ == "__main__":
    sys.exit(main())
