"""kdgc.hardware.Franka over pylibfranka against franky-sim, a server that speaks
libfranka's network protocol with an FR3 in MuJoCo, run in another process on the
loopback (tests/franka_server.py; in the client's process pylibfranka's blocking calls
starve it). Each fixture starts its server and always stops it."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from franka_server import Server

import kdgc
from kdgc.hardware import Franka, HardwareError, Safety, SafetyStop, franka, run
from kdgc.hardware._observer import observer_gains

pytest.importorskip("pylibfranka")
pytest.importorskip("franky_sim")

#: a 1 kHz loop against a server in real time: make test runs these alone, after the
#: parallel run (a loaded machine starves the server or the client and libfranka aborts)
pytestmark = pytest.mark.robot

@pytest.fixture
def server(tmp_path):
    srv = Server(tmp_path)
    try:
        yield srv
    finally:  # no orphan, whatever the test did
        srv.close()
        assert srv.proc.poll() is not None


@pytest.fixture(scope="module")
def fr3():
    return kdgc.load_robot("fr3")


def _tip(robot, q):
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.asarray(q, dtype=float))
    return data.oMf[robot.tip_id].translation.copy()


def _move(robot, q0, delta, duration=1.5, **kw):
    p0 = _tip(robot, q0)
    ref = kdgc.Quintic(p0, p0 + np.asarray(delta), duration)
    return kdgc.ImpedanceController(robot, None, position=ref,
                                    null=kdgc.JointPosture(np.asarray(q0), 2.0), **kw), p0


def test_free_space_move_holds_the_target_and_respects_the_limits(server, fr3):
    arm = Franka(server.address, fr3)
    q0 = arm.read_once().q
    ctrl, p0 = _move(fr3, q0, [0.0, 0.04, -0.03])
    res = run(arm, ctrl, 2.5)
    assert res.meta["complete"] and res.meta["interface"] == "franka"
    # the CPUs held out of deep idle while connected (root here), released by close()
    assert arm.describe()["cpu_latency"] == (0 if os.access("/dev/cpu_dma_latency", os.W_OK)
                                             else None)
    # the wait for each state polled libfranka's own UDP socket (Linux): a state came
    # within SPIN_LIMIT (2 ms) on all but a few cycles, when the server was late (polling
    # another socket, every wait would reach it)
    assert arm.describe()["wait"] == "spin" and arm.spin_timeouts < 0.1 * len(res.t)
    target = p0 + [0.0, 0.04, -0.03]
    end = _tip(fr3, server.state()["q"])  # the server's own final q
    assert np.linalg.norm(end - target) < 1e-3
    # every torque written: within 1 N m of the previous (from zero), and the efforts
    tw = res.diagnostics["tau_written"]
    steps = np.abs(np.diff(np.vstack([np.zeros(7), tw]), axis=0))
    assert steps.max() <= 1.0 + 1e-9
    assert np.all(np.abs(tw) <= np.array([87.0] * 4 + [12.0] * 3))
    # written = τ − g(q): the robot adds gravity
    data = fr3.model.createData()
    g = np.array([pin.computeGeneralizedGravity(fr3.model, data, q).copy() for q in res.q])
    later = res.t > 0.2
    assert np.allclose(tw[later][:-1], (res.tau - g)[later][:-1], atol=1e-9)
    timing = res.meta["timing"]
    assert timing["cycles"] == len(res.t) == 2501
    assert "timing (2501 cycles" in str(res.report())


def test_gravity_is_neither_missing_nor_counted_twice(server, fr3):
    """Holding still: the tip stays within 1 mm. Written with gravity (counted twice:
    the robot adds it again) the same controller lets the tip rise by centimetres."""
    arm = Franka(server.address, fr3)
    q0 = arm.read_once().q
    ctrl, p0 = _move(fr3, q0, [0.0, 0.0, 0.0], duration=0.5)
    run(arm, ctrl, 1.0)
    arm.close()  # (one client at a time)
    assert np.linalg.norm(_tip(fr3, server.state()["q"]) - p0) < 1e-3
    twice = Franka(server.address, fr3, wait="block")  # (and libfranka's blocking wait)
    assert twice.describe()["wait"] == "block"
    twice.adds_gravity = False  # the loop then writes kdgc's τ with g(q) in it
    q1 = twice.read_once().q
    ctrl, p1 = _move(fr3, q1, [0.0, 0.0, 0.0], duration=0.5)
    run(twice, ctrl, 1.0)
    assert np.linalg.norm(_tip(fr3, server.state()["q"]) - p1) > 5e-3


class _NaNAfter:
    def __init__(self, inner, t_bad):
        self.inner, self.t_bad = inner, t_bad

    def __call__(self, t):
        p, v, a = self.inner(t)
        return (np.full_like(p, np.nan), v, a) if t >= self.t_bad else (p, v, a)


def test_nan_reference_is_a_damped_stop_before_the_error(server, fr3):
    arm = Franka(server.address, fr3)
    q0 = arm.read_once().q
    p0 = _tip(fr3, q0)
    ref = _NaNAfter(kdgc.Quintic(p0, p0 + [0.0, 0.05, 0.0], 1.0), 0.5)
    ctrl = kdgc.ImpedanceController(fr3, None, position=ref,
                                    null=kdgc.JointPosture(np.asarray(q0), 2.0))
    with pytest.raises(SafetyStop, match="position reference") as err:
        run(arm, ctrl, 1.0)
    assert err.value.t == pytest.approx(0.5, abs=2e-3)
    assert np.abs(server.state(0.05)["dq"]).max() <= 0.1  # damped before we got the error
    res = err.value.result
    assert res.t[-1] < 0.5 and len(res.t) >= 490 and np.all(np.isfinite(res.tau))
    assert res.meta["stop"]["speed_at_stop"] <= 0.05


def test_server_killed_mid_run_is_a_clear_error_within_100_ms(server, fr3):
    arm = Franka(server.address, fr3)
    q0 = arm.read_once().q
    inner, _ = _move(fr3, q0, [0.0, 0.02, 0.0], duration=1.0)
    killed = []

    def ctrl(t, q, v, f):
        if t >= 0.3 and not killed:
            server.kill()
            killed.append(time.perf_counter())
        return inner(t, q, v, f)

    ctrl.dt = 1e-3
    with pytest.raises(HardwareError) as err:
        run(arm, ctrl, 2.0)
    # libfranka waits for the robot's state up to its own receive timeout (1 s, not
    # exposed; pylibfranka's blocking readOnce holds the GIL meanwhile): kdgc's connection
    # watchdog, another process, sees the robot close the connection and wakes the wait
    waited = time.perf_counter() - killed[0]
    print(f"the server was killed; the error came {waited * 1e3:.0f} ms later: {err.value}")
    assert arm.describe()["watchdog"]
    assert waited < 0.1, waited
    assert "Franka" in str(err.value) and "NetworkException" in str(err.value)
    assert "closed its connection" in str(err.value)
    assert err.value.result is not None and err.value.result.t[-1] >= 0.29


def test_the_watchdog_ends_with_the_franka_and_frees_the_robot(server, fr3):
    """close() ends the watchdog process (its copies of the sockets would keep the
    connection open): the robot takes the next client; without one, nothing is started."""
    arm = Franka(server.address, fr3)
    proc = arm._watchdog.proc
    assert proc.poll() is None
    arm.close()
    assert proc.poll() is not None
    again = Franka(server.address, fr3, watchdog=False)
    assert again.describe()["watchdog"] is False and again._watchdog is None
    res = run(again, _move(fr3, again.read_once().q, [0.0, 0.0, 0.0], duration=0.1)[0], 0.1)
    assert res.meta["complete"]
    again.close()


def test_a_compute_stall_once_is_counted_late_and_the_run_goes_on(server, fr3):
    arm = Franka(server.address, fr3)
    q0 = arm.read_once().q
    inner, _ = _move(fr3, q0, [0.0, 0.0, 0.0], duration=0.5)
    stalled = []

    def ctrl(t, q, v, f):
        if t >= 0.2 and not stalled:
            stalled.append(t)
            time.sleep(5e-3)
        return inner(t, q, v, f)

    ctrl.dt = 1e-3
    res = run(arm, ctrl, 0.5)
    assert res.meta["complete"] and res.meta["timing"]["late"] >= 1
    assert res.meta["timing"]["missed"] >= 3  # the robot's clock went on meanwhile


def test_a_model_that_differs_from_the_robots_is_refused(server):
    robot = kdgc.load_robot("fr3")
    j = robot.model.getJointId("fr3_joint4")
    inertia = robot.model.inertias[j]
    robot.model.inertias[j] = pin.Inertia(1.1 * inertia.mass, inertia.lever, inertia.inertia)
    with pytest.raises(kdgc.ModelMismatch, match=r"mass matrix differs by .* tolerance 0.01"):
        Franka(server.address, robot)


@pytest.fixture
def other_client():
    """start(address, seconds, torque): another client of the server in its own process
    (tests/franka_client.py: pushes joint 1 in torque control, ends its run with the arm
    moving), returned once it is in torque control; every one started is killed at the end
    (and each kills itself after 20 s)."""
    procs = []

    def start(address, seconds, torque):
        proc = subprocess.Popen([sys.executable, str(Path(__file__).with_name("franka_client.py")),
                                 address, str(seconds), str(torque)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(proc)
        line = proc.stdout.readline()
        assert line.strip() == "driving", line + proc.stderr.read()
        return proc

    try:
        yield start
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
            proc.wait(10)


def test_a_connection_right_after_a_run_that_left_the_arm_moving(server, fr3, other_client,
                                                                 monkeypatch):
    """franky-sim takes one client at a time: a second connection waits (in the listen
    backlog) until the first closes, and is served at once then, while the arm still moves
    (the server's joint controller brakes it: 0.1-0.16 rad/s at the first state, at rest
    ~0.35 s later). The measured tau_J is the gravity torque only at rest: the model check
    waits for it (it was a ModelMismatch: the arm moving, kdgc's g against the model's
    zeros); not at rest within franka.REST_WAIT, the gravity is not checked, and it says
    so."""
    client = other_client(server.address, 0.5, 3.0)
    arm = Franka(server.address, fr3)  # (waits for the other client's run to end)
    line = client.stdout.readline()
    assert line.startswith("ended"), line + client.stderr.read()
    ended = [float(x) for x in line.split()[1:]]
    check = arm.model_check
    print(f"the other client ended at {max(map(abs, ended)):.2f} rad/s; the check began at "
          f"{check['speed']:.3f} rad/s, at rest {check['rest_after']:.3f} s later: {check}")
    assert abs(ended[0]) > 0.2  # (it left the arm moving)
    assert check["speed"] > 10 * franka.REST_SPEED and check["rest_after"] > 0.05
    assert check["gravity_from"] == "tau_J at rest" and check["gravity_abs"] < 0.5
    arm.close()
    other_client(server.address, 0.5, 3.0)
    monkeypatch.setattr(franka, "REST_WAIT", 0.02)
    with pytest.warns(kdgc.KdgcWarning, match="gravity torque was not checked.* did not come"):
        arm = Franka(server.address, fr3)
    check = arm.model_check
    assert check["gravity_from"].startswith("not checked: the arm moved (joint ")
    assert check["gravity_abs"] is None and check["mass_rel"] < 0.01  # (M, C: checked)
    assert arm.describe()["model_check"] is check
    arm.close()


def _table_server(tmp_path, fr3, *args):
    z0 = _tip(fr3, fr3.q0)[2]
    srv = Server(tmp_path, "--table", f"{z0 - 0.005:.6f}", "--stiffness", "1e4",
                 "--damping", "100", *args)
    try:
        yield srv
    finally:
        srv.close()
        assert srv.proc.poll() is not None


@pytest.fixture
def table_server(tmp_path, fr3):
    """A server whose table top is 5 mm below the start TCP: the tip sphere (5 mm) touches
    it at the start; the contact a spring of 1e4 N/m, 100 N s/m (kdgc's MuJoCo mapping)."""
    yield from _table_server(tmp_path, fr3)


@pytest.fixture
def link_table_server(tmp_path, fr3):
    """The table server reporting as tau_J the link-side joint torque, as an FR3's torque
    sensors measure it (franky-sim's own tau_J is the torque it applies, before its joints'
    friction and armature: tests/franka_server.py --link-torque)."""
    yield from _table_server(tmp_path, fr3, "--link-torque")


def test_the_force_is_the_robots_on_the_table_the_opposite_of_O_F_ext_hat_K(table_server,
                                                                            fr3):
    """The server reports, standing in for the FR3's own estimate, the tip's MuJoCo contact
    wrench as O_F_ext_hat_K: the table pushes the robot up (+z). kdgc's f, the force the
    robot applies, points down: f = −O_F_ext_hat_K (docs/hardware.md)."""
    arm = Franka(table_server.address, fr3)
    q0 = arm.read_once().q
    ctrl, p0 = _move(fr3, q0, [0.0, 0.0, -0.01], duration=0.5)
    res = run(arm, ctrl, 1.0)
    server = table_server.state(0.0)["wrench"]  # (taken after the run: the robot holds)
    pressing = res.t > 0.6
    assert np.all(res.f[pressing, 2] < -5.0)  # the robot presses down [N]
    assert np.allclose(res.f[pressing, :2], 0.0, atol=0.5)  # (no friction in the pair)
    assert server[2] > 2.0  # the table on the robot, upwards


def test_the_observer_gives_the_tables_force_from_the_joint_torques(table_server, fr3):
    """force="observer": kdgc's momentum observer on the measured joint torques tau_J and
    the model. Pressed on the table (the arm cannot move down) it gives the force the
    server's contact has; the arm at rest in free space before, next to nothing."""
    arm = Franka(table_server.address, fr3, force="observer")
    assert arm.describe()["force"] == "observer"
    start = arm.read_once()
    assert np.abs(start.wrench[:3]).max() < 1.5, start.wrench  # touching, no force yet
    q0 = start.q
    ctrl, p0 = _move(fr3, q0, [0.0, 0.0, -0.01], duration=0.5)
    seen = []

    def pressing(t, q, v, f):
        if t >= 0.9 and not seen:  # the server's own contact force, while pressing
            seen.append((t, table_server.state(0.0)["wrench"]))
        return ctrl(t, q, v, f)

    pressing.dt = 1e-3
    res = run(arm, pressing, 1.0)
    server = -np.asarray(seen[0][1][:3])  # the table on the robot → the robot on the table
    k = np.searchsorted(res.t, seen[0][0])
    est = res.f[k - 100:k + 1].mean(axis=0)  # (the server writes its state every 0.1 s)
    print(f"observer {est.round(2)} N, server {server.round(2)} N")
    assert res.meta["complete"] and est[2] < -5.0  # the robot presses down
    assert np.abs(est - server).max() < 0.1 * abs(server[2]) + 1.0, (est, server)
    assert np.isfinite(res.f).all() and np.abs(res.f).max() < 3 * abs(server[2]) + 5.0


class _ContactLog:
    """Stands in for a Franka's pylibfranka robot (``arm._franka``) and keeps, from every
    state of the run, the server's own contact wrench, which it reports as O_F_ext_hat_K
    and which force="observer" does not read: the force the table really has, at each
    cycle."""

    def __init__(self, robot):
        self._robot, self.wrenches = robot, []

    def __getattr__(self, name):
        return getattr(self._robot, name)

    def start_torque_control(self):
        ctrl, log = self._robot.start_torque_control(), self.wrenches

        class Control:
            def readOnce(self):
                state, period = ctrl.readOnce()
                log.append(state.O_F_ext_hat_K)
                return state, period

            def writeOnce(self, cmd):
                ctrl.writeOnce(cmd)

        return Control()


def test_the_hybrid_law_presses_the_table_on_the_observers_force(link_table_server, fr3):
    """The table task (kdgc.experiments.validation.table_setup: hybrid law, slide 2 cm,
    0 → 30 N in 1 s, then held) on force="observer", its gains fitted for the observer's
    16 Hz lag: the force the server's contact has follows the reference, every cycle from
    0.1 s on, within 3 N (of 30 N), without a safety stop. (Measured: within 1.03-1.21 N,
    0.55 N at the end, in 11 of 11 runs; the observer's own error on this server is most
    of it, MuJoCo's FR3 heavier on the joints than kdgc's URDF. With the default gains the
    lag leaves the force loop a damping ratio of 0.07 and 1 of 4 runs bounced into a 100 N
    safety stop; with a wrapper that did not pass on applied(), 3 of 4. docs/hardware.md)"""
    from kdgc.control.references import LSPB
    from kdgc.experiments.validation import table_setup

    arm = Franka(link_table_server.address, fr3, force="observer")
    arm._franka = log = _ContactLog(arm._franka)
    q0 = arm.read_once().q
    ctrl, contact, _, _ = table_setup(fr3, "hybrid", q0=q0, slide=(0.0, 0.02, 0.0),
                                      force=(0.0, 30.0), stiffness=1e4, damping=100.0)
    # the observer's estimate lags the force by its first-order low-pass (K_O = 100 1/s,
    # 16 Hz): a lag in the force loop, which the gains are fitted for
    gains = observer_gains(fr3, ctrl.surface, contact, ctrl.position)
    ctrl, _, _, _ = table_setup(fr3, "hybrid", q0=q0, slide=(0.0, 0.02, 0.0),
                                force=(0.0, 30.0), stiffness=1e4, damping=100.0, gains=gains)
    seen = []

    def pressing(t, q, v, f):
        if t >= 1.4 and not seen:  # the server's state file, while it holds 30 N
            seen.append((t, link_table_server.state(0.0)["wrench"][2]))
        return ctrl(t, q, v, f)

    pressing.dt = 1e-3
    # (the loop hands a kdgc controller the torque its safety layer let through, which its
    # own observer of the joints' residual reads: a wrapper passes it on)
    pressing.applied = ctrl.applied
    res = run(arm, pressing, 1.5)
    assert res.meta["complete"] and "stop" not in res.meta
    table = np.array(log.wrenches[:len(res.t)])[:, 2]  # the table on the robot, up [N]
    # (the log is the server's contact: its state file, written every 50 ms, has it too)
    k = np.searchsorted(res.t, seen[0][0])
    assert table[k - 60:k + 1].min() - 0.1 <= seen[0][1] <= table[k - 60:k + 1].max() + 0.1
    err = table - np.array([LSPB([0.0], [30.0], 1.0, 0.2)(t)[0][0] for t in res.t])
    for a, b in ((0.1, 0.3), (0.3, 1.0), (1.0, 1.5)):
        m = (res.t >= a) & (res.t <= b)
        print(f"[{a}, {b}] s: server - reference max {np.abs(err[m]).max():.2f} mean "
              f"{err[m].mean():+.2f} N; observer - server max "
              f"{np.abs(-res.f[m, 2] - table[m]).max():.2f} N")
    late = res.t >= 0.1
    assert np.abs(err[late]).max() < 3.0, np.abs(err[late]).max()
    assert abs(err[-1]) < 1.0


def test_a_contact_force_beyond_the_bound_stops_the_run(table_server, fr3):
    arm = Franka(table_server.address, fr3)
    q0 = arm.read_once().q
    ctrl, _ = _move(fr3, q0, [0.0, 0.0, -0.02], duration=0.5)
    with pytest.raises(SafetyStop, match="contact force .* max_force = 5 N") as err:
        run(arm, ctrl, 1.0, safety=Safety(max_force=5.0))
    assert err.value.result.meta["stop"]["speed_at_stop"] <= 0.05
    assert np.abs(table_server.state(0.05)["dq"]).max() <= 0.1


def test_the_cli_holds_a_franka_and_writes_the_run(link_table_server, tmp_path, capsys):
    """kdgc franka: a hold on the robot's force, then the table task (hybrid law) on kdgc's
    observer (--force observer), each written and reported."""
    from kdgc import cli

    address = link_table_server.address
    code = cli.main(["franka", address, "--task", "hold", "--duration", "0.3",
                     "--out", str(tmp_path), "--no-progress"])
    cap = capsys.readouterr()
    assert code == 0 and "timing (301 cycles" in cap.out, cap.out + cap.err
    res = kdgc.SimulationResult.load(tmp_path / "franka_hold.npz")
    assert (tmp_path / "franka_hold.png").stat().st_size > 10_000  # its figure
    assert res.meta["interface"] == "franka" and res.diagnostics["tau_written"].shape == (301, 7)
    assert res.meta["force"] == "robot" and res.meta["wait"] == "spin"
    code = cli.main(["franka", address, "--task", "table", "--force", "observer",
                     "--wait", "block", "--duration", "0.3", "--out", str(tmp_path),
                     "--no-progress", "--max-penetration", "0.02"])
    cap = capsys.readouterr()
    assert code == 0 and "timing (301 cycles" in cap.out, cap.out + cap.err
    assert "force gains fitted for the observer's lag (16 Hz)" in cap.out, cap.out
    res = kdgc.SimulationResult.load(tmp_path / "franka_table.npz")
    assert res.meta["force"] == "observer" and res.meta["complete"]
    assert res.meta["wait"] == "block" and res.meta["safety"]["max_penetration"] == 0.02
    print(f"the observer at 0.3 s: {-res.f[-1, 2]:.2f} N (the reference 7.5 N)")
    assert abs(-res.f[-1, 2] - 7.5) < 1.0  # pressing, on the ramp to 30 N
