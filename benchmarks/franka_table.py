"""The table task on an FR3 through pylibfranka against franky-sim, on demand (not a
test: it runs two 2.5 s tasks on the server and two MuJoCo simulations):

    python benchmarks/franka_table.py [spin|block]   (the Franka's wait; default spin)

A plane at the start tip, slide 0.1 m along +y in 1 s, the force ramped 0 → 30 N, held to
2.5 s, Franka's rate limit on; printed beside the same task in
kdgc.simulate(engine="mujoco") with the same contact (1e4 N/m, 100 N s/m) on the same
model: the end force from the server's contact and the tangential error after 0.1 s from
the q it sent.

kdgc's model is franky-sim's FR3 as it simulates it (``Robot.with_joints`` with its MJCF's
motor armature, joint friction and damping, ``kdgc.hardware.franky_sim.robot()``; its
``load_model()`` leaves the armature out, as libfranka's does, and the model check takes
that into account); the gravity the server adds to every command is its own model's
(``franky_sim.gravity_model()``, given as ``Franka(gravity=)``, as a real Franka's would
be). Run twice: the joints' friction compensated by its model
(``kdgc.JointFriction()``, F_c tanh(v / v_s)) and by the friction observer
(``kdgc.JointFriction(observer=True)``).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from franka_server import Server  # noqa: E402

import kdgc  # noqa: E402
from kdgc.experiments.validation import table_setup  # noqa: E402
from kdgc.hardware import Franka, SafetyStop, franky_sim, run  # noqa: E402


def _tip(robot, q):
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.asarray(q, dtype=float))
    return data.oMf[robot.tip_id].translation.copy()


def _on_server(fr3, z0, friction, wait="spin"):
    srv = Server(Path(tempfile.mkdtemp()), "--table", f"{z0 - 0.005:.6f}", "--stiffness",
                 "1e4", "--damping", "100")
    try:
        arm = Franka(srv.address, fr3, wait=wait, gravity=franky_sim.gravity_model())
        q0 = np.asarray(arm.read_once().q)
        ctrl, _, _, _ = table_setup(fr3, "hybrid", friction_compensation=friction, **_task(q0))
        try:
            res = run(arm, ctrl, 2.5)
        except SafetyStop as exc:
            print(f"franky-sim: {exc}")
            return None
        finally:
            arm.close()
    finally:
        srv.close()
    after = res.t >= 0.1
    err = max(np.linalg.norm((_tip(fr3, q) - ctrl.position(t)[0])[:2])
              for t, q in zip(res.t[after], res.q[after], strict=True))
    return q0, res, err


def _task(q0):
    return dict(q0=q0, slide=(0.0, 0.1, 0.0), force=(0.0, 30.0), stiffness=1e4, damping=100.0)


def main(wait: str = "spin") -> int:
    fr3 = franky_sim.robot()  # kdgc's FR3 with franky-sim's joints
    z0 = _tip(fr3, fr3.q0)[2]
    code = 0
    for label, friction in (("friction model", kdgc.JointFriction()),
                            ("friction observer", kdgc.JointFriction(observer=True))):
        out = _on_server(fr3, z0, friction, wait)
        if out is None:
            code = 1
            continue
        q0, res, err = out
        ctrl_sim, contact, _, _ = table_setup(fr3, "hybrid", friction_compensation=friction,
                                              **_task(q0))
        mj = kdgc.simulate(fr3, ctrl_sim, contact, q0=q0, duration=2.5, engine="mujoco")
        err_sim = mj.diagnostics["tangent_err"][mj.t >= 0.1].max()
        f_srv, f_sim = abs(-res.f[-1, 2] - 30.0), abs(mj.diagnostics["f_F"][-1, 0] - 30.0)
        last = -res.f[-100:, 2] - 30.0
        print(f"  (franky-sim, the last 0.1 s: mean {last.mean():+.5f} N, std {last.std():.5f} N, "
              f"max {np.abs(last).max():.5f} N)")
        print(f"{label}:")
        print(f"  franky-sim: end force error {f_srv:.4f} N, tangential error {err:.3e} m, "
              f"stuck {bool(res.diagnostics['stuck'].any())}")
        print(f"  MuJoCo:     end force error {f_sim:.4f} N, tangential error {err_sim:.3e} m; "
              f"ratios {err / err_sim:.2f} (tangential), {f_srv / max(f_sim, 1e-12):.2f} "
              "(force)")
    return code


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:2]))
