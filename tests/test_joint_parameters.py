"""A robot's joint parameters (Robot.with_joints: motor armature, Coulomb friction,
damping) in the dynamics of both engines and of the controllers, and franky-sim's FR3
(kdgc.hardware.franky_sim) read from its MJCF."""

from __future__ import annotations

import numpy as np
import pytest

import kdgc


@pytest.fixture(scope="module")
def franky_fr3():
    """kdgc.hardware.franky_sim.robot(), built once (it loads the FR3, ~1 s); the tests
    only read it."""
    pytest.importorskip("franky_sim")
    from kdgc.hardware import franky_sim

    return franky_sim.robot()


def test_the_armature_is_on_the_diagonal_of_M_and_the_original_is_kept(fr3, rng):
    arm = rng.uniform(0.05, 0.3, fr3.nv)
    heavy = fr3.with_joints(armature=arm, friction=0.5, damping=[0.1] * fr3.nv)
    q, v = fr3.q0 + rng.uniform(-0.2, 0.2, fr3.nv), rng.uniform(-0.5, 0.5, fr3.nv)
    a, b = fr3.compute(q, v), heavy.compute(q, v)
    assert np.allclose(b.M - a.M, np.diag(arm), atol=1e-12)
    assert np.allclose(b.h - a.h, (0.1 - fr3.model.damping) * v, atol=1e-12)
    assert np.allclose(heavy.model.friction, 0.5)
    assert np.all(fr3.model.armature == 0.0) and np.allclose(fr3.model.friction, 0.2)
    tau = rng.uniform(-1, 1, fr3.nv)
    qdd = heavy.forward_dynamics(q, v, tau)
    assert np.allclose(b.M @ qdd + b.h, tau, atol=1e-9)  # (h with D v: the plant's −D v)


def test_mujoco_simulates_the_declared_joints(fr3):
    """The MuJoCo engine builds its joints from the model (its start-up check compares
    the armature, damping and friction with Pinocchio's); with the armature the arm falls
    slower under the same torque."""
    heavy = fr3.with_joints(armature=0.5)
    drops = []
    for robot in (fr3, heavy):
        plant = kdgc.hardware.SimulatedRobot(robot, None, "mujoco", 1e-3, 1, robot.q0)
        for _ in range(50):  # no gravity compensation: the arm falls for 50 ms
            plant.read_state()
            plant.write(np.zeros(7))
        drops.append(np.linalg.norm(plant.read_state().q - robot.q0))
    assert drops[1] < 0.8 * drops[0], drops


def test_bad_joint_parameters_are_refused(fr3):
    for kw, match in ((dict(armature=-0.1), "armature must be >= 0"),
                      (dict(friction=[0.1, 0.2]), "friction"),
                      (dict(damping=float("nan")), "damping"),
                      (dict(armature=True), "armature must be a number")):
        with pytest.raises(kdgc.KdgcError, match=match):
            fr3.with_joints(**kw)


def test_franky_sims_fr3_has_the_joints_of_its_mjcf(franky_fr3):
    pytest.importorskip("franky_sim")
    from kdgc.hardware import franky_sim

    j = franky_sim.joints()
    assert np.allclose(j["armature"], [0.195] * 4 + [0.074] * 3)
    assert np.allclose(j["friction"], [1.137] * 4 + [0.763, 0.44, 0.248])
    assert np.allclose(j["damping"], 0.21)
    assert np.allclose(franky_fr3.model.armature, j["armature"])


def _franky_sim_states(seed: int, count: int = 5):
    """franky-sim's own MuJoCo arm (its MujocoSimulator, as the server builds it) at
    ``count`` configurations drawn about its start (seeded, σ = 0.3 rad), at rest: yields
    (its arm, the MuJoCo model and data, the arm joints' dof addresses, q [rad]) with the
    state set and forwarded (mj_forward); the simulator is cleaned up after."""
    import mujoco
    from franky_sim.mujoco_simulator import MujocoSimulator

    sim = MujocoSimulator()
    arm = sim.add_robot()
    sim.init()
    sim.start()
    try:
        mjm, mjd = sim._mj_model, sim._mj_data
        joints = [mjm.joint(f"robot0_fr3_joint{i}") for i in range(1, 8)]
        dofs = [int(j.dofadr[0]) for j in joints]
        qadr = [int(j.qposadr[0]) for j in joints]
        rng = np.random.default_rng(seed)
        for _ in range(count):
            q = np.array(arm.initial_q) + rng.normal(0.0, 0.3, 7)
            mjd.qpos[qadr], mjd.qvel[:] = q, 0.0
            mujoco.mj_forward(mjm, mjd)
            yield arm, mjm, mjd, dofs, q
    finally:
        sim.cleanup()


def test_franky_sims_fr3_is_the_arm_franky_sim_simulates(fr3, franky_fr3):
    """kdgc.hardware.franky_sim.robot() against franky-sim's own MuJoCo model (its
    MujocoSimulator, as the server builds it): M(q), armature included, and g(q) equal at
    random configurations to 1e-12; kdgc's FR3 URDF with franky-sim's joints alone is
    0.4-0.7 % off in M(q) and 0.1-0.2 N m in g(q) (its hand and fingers, the links'
    principal axes)."""
    pytest.importorskip("franky_sim")
    import mujoco
    import pinocchio as pin

    from kdgc.hardware import franky_sim
    from kdgc.robot import mass_matrix

    urdf = fr3.with_joints(**franky_sim.joints())  # (a new robot: fr3 is kept)
    off = []
    for _, mjm, mjd, dofs, q in _franky_sim_states(0):
        full = np.zeros((mjm.nv, mjm.nv))
        mujoco.mj_fullM(mjm, mjd, full)
        M_mj, g_mj = full[np.ix_(dofs, dofs)], mjd.qfrc_bias[dofs]
        for robot, keep in ((franky_fr3, None), (urdf, off)):
            data = robot.model.createData()
            M = mass_matrix(robot.model, data, q)
            g = pin.computeGeneralizedGravity(robot.model, data, q)
            rel = np.linalg.norm(M - M_mj) / np.linalg.norm(M_mj)
            if keep is None:
                assert rel < 1e-12 and np.abs(g - g_mj).max() < 1e-12
            else:
                keep.append(rel)
    assert min(off) > 3e-3  # (the URDF's links are not franky-sim's)


def test_franky_sims_gravity_model_is_what_its_server_adds(franky_fr3):
    """kdgc.hardware.franky_sim.gravity_model(): what franky-sim's arm adds to a torque it
    is sent (BaseRobot.torque_control: zero sent, its gravity applied), to 1e-12 at random
    configurations; the simulated arm's own g(q) (franky_sim.robot()) is 0.13-0.15 N m off
    it (the difference Franka(gravity=) removes)."""
    pytest.importorskip("franky_sim")
    import pinocchio as pin

    from kdgc.hardware import franky_sim

    added, plant = franky_sim.gravity_model(), franky_fr3.model
    off = []
    for arm, _, _, _, q in _franky_sim_states(1):
        arm.torque_control(np.zeros(7))
        applied = np.array(arm._applied_torques)
        g = pin.computeGeneralizedGravity(added, added.createData(), q)
        assert np.abs(g - applied).max() < 1e-12
        off.append(np.abs(pin.computeGeneralizedGravity(plant, plant.createData(), q)
                          - applied).max())
    print(f"the simulated arm's g(q) off what the server adds: {min(off):.3f}-"
          f"{max(off):.3f} N m")
    assert min(off) > 0.02
