"""The table task on an FR3 through pylibfranka against franky-sim (tests/franka_server.py,
in another process), beside the same task in kdgc.simulate(engine="mujoco"): kdgc's model
is the arm the server simulates (``kdgc.hardware.franky_sim.robot()``: franky-sim's motor
armature, joint friction and damping, which its ``load_model()`` leaves out, and its MJCF's
link inertias), the gravity the server adds to every command is its own model's
(``franky_sim.gravity_model()``, ``Franka(gravity=)``), the joints' friction compensated by
the friction observer (``kdgc.JointFriction(observer=True)``)."""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest
from franka_server import Server

import kdgc
from kdgc.experiments.validation import table_setup
from kdgc.hardware import Franka, franky_sim, run

pytest.importorskip("pylibfranka")
pytest.importorskip("franky_sim")

pytestmark = pytest.mark.robot  # (a 1 kHz loop in real time: run alone, see test_franka.py)

#: the task: slide 0.1 m along +y in 1 s while the force is ramped 0 → 30 N, held to 2.5 s,
#: on a table of 1e4 N/m and 100 N s/m
TASK = dict(slide=(0.0, 0.1, 0.0), force=(0.0, 30.0), stiffness=1e4, damping=100.0)
DURATION = 2.5


def _tip(robot, q):
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.asarray(q, dtype=float))
    return data.oMf[robot.tip_id].translation.copy()


def test_the_table_task_on_the_server_tracks_as_in_mujoco(tmp_path):
    fr3 = franky_sim.robot()
    z0 = _tip(fr3, fr3.q0)[2]
    friction = kdgc.JointFriction(observer=True)
    srv = Server(tmp_path, "--table", f"{z0 - 0.005:.6f}", "--stiffness", "1e4",
                 "--damping", "100")
    try:
        arm = Franka(srv.address, fr3, gravity=franky_sim.gravity_model())
        try:
            # the model check passes with the armature declared (M(q) without it: measured
            # 0.2 % off the server's load_model(), 9 % with it)
            assert arm.model_check["mass_rel"] <= 0.01
            q0 = np.asarray(arm.read_once().q)
            ctrl, _, _, _ = table_setup(fr3, "hybrid", q0=q0, friction_compensation=friction,
                                        **TASK)
            res = run(arm, ctrl, DURATION)
        finally:
            arm.close()
    finally:
        srv.close()
    assert res.meta["complete"]
    after = res.t >= 0.1
    # the tip from the q the server sent, against the reference in the table's plane
    err = max(np.linalg.norm((_tip(fr3, q) - ctrl.position(t)[0])[:2])
              for t, q in zip(res.t[after], res.q[after], strict=True))
    f_err = abs(-res.f[-1, 2] - 30.0)  # the server's contact: the table on the robot is +z
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim_ctrl, contact, _, _ = table_setup(fr3, "hybrid", q0=q0,
                                              friction_compensation=friction, **TASK)
        mj = kdgc.simulate(fr3, sim_ctrl, contact, q0=q0, duration=DURATION, engine="mujoco")
    err_mj = mj.diagnostics["tangent_err"][mj.t >= 0.1].max()
    f_err_mj = abs(mj.diagnostics["f_F"][-1, 0] - 30.0)
    print(f"server: {err:.3e} m, {f_err:.2e} N; MuJoCo: {err_mj:.3e} m, {f_err_mj:.2e} N")
    # measured: MuJoCo 4.4e-5 m and 1.2e-4 N, every run; the server 5.0e-5 m and 1.4e-4 N
    # (1.15x, 1.17x). With kdgc's g(q) taken off for what the server adds (0.13-0.15 N m
    # off it) the end force was 0.6-0.9 mN (5-9x); told the torque written instead of the
    # one the server applied (tau_J_d: a command applied a period late, as a Franka applies
    # it) the controller's observers rang, 1.1-6.3e-4 m in some hours; kdgc's plain FR3
    # model (no armature) tracked 4.8 mm. The bounds: within 2x of MuJoCo's, at
    # most 1e-4 m and 0.1 N
    assert err <= 1e-4 and f_err <= 0.1
    assert err <= 2 * err_mj and f_err <= 2 * f_err_mj
    assert np.abs(np.diff(res.diagnostics["tau_written"], axis=0)).max() <= 1.0 + 1e-9
