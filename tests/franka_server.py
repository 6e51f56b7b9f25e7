"""A franky-sim server for kdgc's Franka tests: franky-sim's FR3 in MuJoCo, speaking
libfranka's network protocol, run as its own process (``python tests/franka_server.py``;
pylibfranka's blocking calls starve a server thread in the client's process).

What it adds to franky-sim's scene (``--table Z``, or ``--table tcp`` for a table that
touches the tip at the FR3's start pose):

* a tip sphere of radius ``--radius`` [m] centred on the hand's TCP (``fr3_hand_tcp``,
  0.1034 m along the hand's z axis), and a table whose top is at height Z [m];
* one contact between them (an explicit MuJoCo pair: nothing else touches the table),
  with MuJoCo's solref/solimp from kdgc's mapping of a :class:`kdgc.SpringDamperContact`
  of stiffness ``--stiffness`` [N/m] and damping ``--damping`` [N s/m]
  (:func:`kdgc.simulation.engines.mujoco_contact.contact_params`), so the table behaves
  as kdgc's spring-damper on the plane z = Z + radius seen by the TCP;
* **a stand-in for the robot's estimate**: franky-sim leaves ``O_F_ext_hat_K`` at zero
  (a real FR3 estimates it from its joint torques); this server reports the tip's
  MuJoCo contact wrench there instead, in Franka's convention: the wrench the
  environment applies on the robot, base frame, moment about the TCP;
* with ``--link-torque``, **a stand-in for the robot's torque sensors**: franky-sim
  reports as ``tau_J`` the torque it applies (its command plus gravity), before its
  joints' friction (1.137 N m on joints 1-4), damping and motor armature; an FR3
  measures ``tau_J`` on the link side of the gear (libfranka: "measured link-side joint
  torque"). This server then reports the applied torque less those three, from MuJoCo:
  what the joint transmits to the link (kdgc's force observer reads it as that).

The first line it prints is ``kdgc-franka-server <address>`` once it listens; then,
each time the robot's motion ends, nothing; on SIGTERM it exits. With ``--state FILE``
it writes the server's own q and tip contact force to FILE (JSON) every 100 ms and at
exit, for the tests to measure the run from the server's side.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

SERVER = Path(__file__).resolve()


def loopback_address() -> str:
    """The loopback address this process's servers listen on: 127.0.0.1, or one address
    per worker of a parallel test run (pytest -n: gw0 -> 127.0.0.20, gw1 -> 127.0.0.21, ...),
    so that two workers' servers do not contend for libfranka's fixed port."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    return f"127.0.0.{20 + int(worker[2:])}" if worker.startswith("gw") else "127.0.0.1"


class Server:
    """This server as a process (started here, stopped by :meth:`close`) and its state
    file: what the tests and benchmarks/bench_hardware.py run against."""

    def __init__(self, tmp_path, *args):
        self.state_file = tmp_path / "server_state.json"
        self.proc = subprocess.Popen(
            [sys.executable, str(SERVER), "--state", str(self.state_file),
             "--hostname", loopback_address(), *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env={**os.environ, "PYTHONPATH": str(SERVER.parent.parent)})
        line = []
        reader = threading.Thread(target=lambda: line.append(self.proc.stdout.readline()),
                                  daemon=True)
        reader.start()
        reader.join(60.0)
        if not line or not line[0].startswith("kdgc-franka-server"):
            self.close()
            raise RuntimeError(f"the franky-sim server did not start: {line} "
                               f"{self.proc.stderr.read() if self.proc.poll() is not None else ''}")
        self.address = line[0].split()[-1]
        # the server on the last core, this process (the client's 1 kHz loop) on the others,
        # as a robot's PC keeps its control loop to itself: on a shared core the two fight
        # and the loop runs late (the FR3 table task then tracks 1.2-5.5e-4 m, not 8.6e-5)
        self._affinity = None
        cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
        if len(cores) > 1:
            try:
                os.sched_setaffinity(self.proc.pid, {cores[-1]})
                self._affinity = set(cores)
                os.sched_setaffinity(0, set(cores[:-1]))
            except OSError:  # (not allowed here: both stay where the kernel puts them)
                self._affinity = None

    def state(self, wait: float = 0.2) -> dict:
        """The server's own state (q, dq, TCP, the tip wrench), a moment from now."""
        time.sleep(wait)
        return json.loads(self.state_file.read_text())

    def kill(self):
        self.proc.send_signal(signal.SIGKILL)

    def close(self):
        if self._affinity is not None:  # this process back on every core it had
            os.sched_setaffinity(0, self._affinity)
            self._affinity = None
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)


def franky_joints() -> dict:
    """franky-sim's FR3 joint parameters (:func:`kdgc.hardware.franky_sim.joints`): the
    ``Robot.with_joints`` arguments that make kdgc's FR3 the arm this server simulates."""
    from kdgc.hardware import franky_sim

    return franky_sim.joints()


def _start_tcp_height() -> float:
    """The TCP's height [m] at the FR3's start pose (kdgc's, franky-sim's home)."""
    import pinocchio as pin

    import kdgc

    fr3 = kdgc.load_robot("fr3")
    data = fr3.model.createData()
    pin.framesForwardKinematics(fr3.model, data, fr3.q0)
    return float(data.oMf[fr3.tip_id].translation[2])


def _table_scene(sim, z: float, radius: float, stiffness: float, damping: float):
    """Add the tip sphere, the table and their contact to franky-sim's scene (before
    the server starts); returns a function that turns MuJoCo's contact into the wrench."""
    import mujoco

    import kdgc
    from kdgc.simulation.engines.mujoco_contact import contact_params

    hand = next(b for b in sim.worldbody.iter("body") if b.get("name") == "robot0_hand")
    ET.SubElement(hand, "geom", name="kdgc_tip", type="sphere", size=f"{radius}",
                  pos="0 0 0.1034", contype="0", conaffinity="0", rgba="0.9 0.2 0.2 1",
                  mass="0")
    ET.SubElement(sim.worldbody, "geom", name="kdgc_table", type="box",
                  size="0.6 0.6 0.05", pos=f"0.5 0 {z - 0.05}", contype="0",
                  conaffinity="0", rgba="0.6 0.5 0.4 1")
    # Â of the hand (MuJoCo's inverse effective mass at qpos0) from a first compile
    first = mujoco.MjModel.from_xml_string(ET.tostring(sim.scene, encoding="unicode"))
    inv_weight = float(first.body_invweight0[first.body("robot0_hand").id][0])
    plane = kdgc.Plane([0.0, 0.0, z + radius], [0.0, 0.0, -1.0])
    params = contact_params(kdgc.SpringDamperContact(plane, stiffness, damping), inv_weight)
    contact = sim.scene.find("contact")
    ET.SubElement(contact, "pair", geom1="kdgc_tip", geom2="kdgc_table", condim="1",
                  solref=" ".join(f"{x:.10g}" for x in params["solref"]),
                  solimp=" ".join(f"{x:.10g}" for x in params["solimp"]))


def _tip_wrench(mjm, mjd, tip: int, tcp) -> np.ndarray:
    """O_F_ext_hat_K's stand-in: the wrench the table applies on the robot (6,), base
    frame, moment about the TCP."""
    import mujoco

    w = np.zeros(6)
    f6 = np.zeros(6)
    for i in range(mjd.ncon):
        con = mjd.contact[i]
        if tip not in (con.geom[0], con.geom[1]):
            continue
        mujoco.mj_contactForce(mjm, mjd, i, f6)
        on_geom2 = con.frame.reshape(3, 3).T @ f6[:3]  # geom1 on geom2, world
        on_robot = on_geom2 if con.geom[1] == tip else -on_geom2
        w[:3] += on_robot
        w[3:] += np.cross(con.pos - tcp, on_robot)
    return w


def _link_torque(mjm, mjd, dofs) -> np.ndarray:
    """The joints' link-side torque (7,) [N m] over the last step: the torque applied less
    what the drive spends on its own friction, damping and armature (an FR3's torque
    sensors are on the link side of the gear)."""
    import mujoco

    tau = mjd.qfrc_applied[dofs] + mjd.qfrc_passive[dofs] - mjm.dof_armature[dofs] * mjd.qacc[dofs]
    friction = np.zeros(mjm.nv)
    rows = mjd.efc_type[:mjd.nefc] == mujoco.mjtConstraint.mjCNSTR_FRICTION_DOF
    np.add.at(friction, mjd.efc_id[:mjd.nefc][rows], mjd.efc_force[:mjd.nefc][rows])
    return tau + friction[dofs]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table", default=None,
                    help="table top height [m], or 'tcp': under the tip sphere at the FR3's "
                         "start pose (kdgc.load_robot('fr3').q0), touching it")
    ap.add_argument("--radius", type=float, default=0.005, help="tip sphere radius [m]")
    ap.add_argument("--stiffness", type=float, default=1e4, help="table stiffness [N/m]")
    ap.add_argument("--damping", type=float, default=100.0, help="table damping [N s/m]")
    ap.add_argument("--link-torque", action="store_true",
                    help="report as tau_J the link-side joint torque (an FR3's, measured after "
                         "the gear) instead of franky-sim's applied torque")
    ap.add_argument("--state", default=None, help="file the server's state is written to")
    ap.add_argument("--hostname", default="127.0.0.1")
    args = ap.parse_args(argv)
    if args.table == "tcp":
        args.table = _start_tcp_height() - args.radius
    elif args.table is not None:
        args.table = float(args.table)

    import franky_sim
    import mujoco
    from franky_sim.mujoco_simulator import FrankaMujocoRobot, MujocoSimulator

    sim = MujocoSimulator()
    holder: dict = {}

    class TableRobot(FrankaMujocoRobot):
        """franky-sim's FR3 reporting the tip's contact wrench as O_F_ext_hat_K."""

        @property
        def state(self):
            st = super().state
            w, tau = holder.get("wrench"), holder.get("tau_link")
            if w is not None:
                st = st.replace(O_F_ext_hat_K=tuple(w.tolist()))
            return st if tau is None else st.replace(tau_J=tuple(tau.tolist()))

    def write_state(robot, tcp):
        w = holder.get("wrench")
        with open(args.state + ".tmp", "w") as fh:
            json.dump({"q": [float(x) for x in robot.inner_state.q],
                       "dq": [float(x) for x in robot.inner_state.dq], "tcp": tcp.tolist(),
                       "steps": holder["n"], "wrench": None if w is None else w.tolist()}, fh)
        os.replace(args.state + ".tmp", args.state)

    with sim:
        robot = sim.add_robot()
        robot.__class__ = TableRobot  # (franky-sim's add_robot builds its own class)
        if args.table is not None:
            _table_scene(sim, args.table, args.radius, args.stiffness, args.damping)

        def after_step(s):
            mjm, mjd = s.model, s.data
            if "hand" not in holder:
                holder["tip"] = mjm.geom("kdgc_tip").id if args.table is not None else None
                holder["hand"] = mjm.body("robot0_hand").id
                holder["n"] = 0
                holder["dofs"] = [int(mjm.joint(f"robot0_fr3_joint{i}").dofadr[0])
                                  for i in range(1, 8)]
            if holder["tip"] is not None or args.link_torque:
                # (mj_step leaves the contact forces of the state it started from: the
                # forces at the state the server sends, as a sensor reads them at its
                # instant and as kdgc's MuJoCo engine gives them, need the forward pass
                # at it; the next step recomputes it all)
                mujoco.mj_forward(mjm, mjd)
            rot = mjd.xmat[holder["hand"]].reshape(3, 3)
            tcp = mjd.xpos[holder["hand"]] + rot @ np.array([0.0, 0.0, 0.1034])
            if holder["tip"] is not None:
                holder["wrench"] = _tip_wrench(mjm, mjd, holder["tip"], tcp)
            if args.link_torque:
                holder["tau_link"] = _link_torque(mjm, mjd, holder["dofs"])
            holder["n"] += 1
            holder["tcp"] = tcp
            if args.state and holder["n"] % 50 == 0:
                write_state(robot, tcp)

        sim.register_post_step_callback(after_step)
        with franky_sim.SimulationServer(sim, hostname_candidates=[args.hostname]) as server:
            def bye(*_):
                server.running = False

            signal.signal(signal.SIGTERM, bye)
            print(f"kdgc-franka-server {robot.hostname}", flush=True)
            server.run_forever()
            if args.state and "tcp" in holder:
                write_state(robot, holder["tcp"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
