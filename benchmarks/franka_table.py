"""The table task on an FR3 through pylibfranka against franky-sim, on demand (not a
test: it ended in a safety stop once in three fresh-clone runs, a 100 N contact transient at
0.4 s, and its tracking is bounded by the FR3's joint friction; docs/hardware.md):

    python benchmarks/franka_table.py

A plane at the start tip, slide 0.1 m along +y in 1 s, the force ramped 0 → 30 N, held to
2.5 s, Franka's rate limit on; printed beside the same task in
kdgc.simulate(engine="mujoco") with the same contact (1e4 N/m, 100 N s/m): the end force
from the server's contact and the tangential error after 0.1 s from the q it sent.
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
from kdgc.hardware import Franka, SafetyStop, run  # noqa: E402


def _tip(robot, q):
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.asarray(q, dtype=float))
    return data.oMf[robot.tip_id].translation.copy()


def main() -> int:
    fr3 = kdgc.load_robot("fr3")
    z0 = _tip(fr3, fr3.q0)[2]
    srv = Server(Path(tempfile.mkdtemp()), "--table", f"{z0 - 0.005:.6f}", "--stiffness",
                 "1e4", "--damping", "100")
    try:
        arm = Franka(srv.address, fr3)
        q0 = np.asarray(arm.read_once().q)
        kw = dict(q0=q0, slide=(0.0, 0.1, 0.0), force=(0.0, 30.0), stiffness=1e4,
                  damping=100.0)
        ctrl, contact, _, _ = table_setup(fr3, "hybrid", **kw)
        try:
            res = run(arm, ctrl, 2.5)
        except SafetyStop as exc:
            print(f"franky-sim: {exc}")
            return 1
        finally:
            arm.close()
    finally:
        srv.close()
    after = res.t >= 0.1
    err = max(np.linalg.norm((_tip(fr3, q) - ctrl.position(t)[0])[:2])
              for t, q in zip(res.t[after], res.q[after], strict=True))
    ctrl_sim, contact, _, _ = table_setup(fr3, "hybrid", **kw)
    sim = kdgc.simulate(fr3, ctrl_sim, contact, q0=q0, duration=2.5, engine="mujoco")
    err_sim = sim.diagnostics["tangent_err"][sim.t >= 0.1].max()
    print(f"franky-sim: end force {-res.f[-1, 2]:.4f} N, tangential error {err:.3e} m, "
          f"stuck {bool(res.diagnostics['stuck'].any())}")
    print(f"MuJoCo:     end force {sim.diagnostics['f_F'][-1, 0]:.4f} N, tangential error "
          f"{err_sim:.3e} m; ratio {err / err_sim:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
