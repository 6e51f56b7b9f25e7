"""The wrist force-torque sensor (kdgc.WristSensor) and the payload identification
(kdgc.identify_payload), docs/sensors.md: the sign convention of a raw reading, the chain
reading → wrench (Pinocchio's force transforms, checked by hand and against RNEA), the
issue's acceptance case (identification under noise, the Panda table run with and
without the payload compensated), the payload's inertia in the loop, and bad input."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import kdgc
from kdgc.experiments import validation
from kdgc.simulation.wrist import default_poses

#: the issue's case: the sensor 5 cm from the Panda's flange (panda_link8) along its axis,
#: turned 30° about it; 0.8 kg with its centre of mass 3 cm off the axis (and 2 cm below
#: the sensor); a bias of 2 N on the sensor's z force axis (and 0.01-0.03 N m on the
#: moments)
FLANGE = "panda_link8"
OFFSET = (0.0, 0.0, 0.05, 0.0, 0.0, np.pi / 6)
MASS, COM = 0.8, np.array([0.03, 0.0, 0.02])
BIAS = np.array([0.0, 0.0, 2.0, 0.02, -0.01, 0.03])
#: a realistic noise: 0.1 N on the forces, 0.01 N m on the moments (σ per sample)
NOISE = (0.1, 0.1, 0.1, 0.01, 0.01, 0.01)


def sensor(**kw) -> kdgc.WristSensor:
    args = {"offset": OFFSET, "frame": FLANGE, "bias": BIAS, "payload": (MASS, COM)}
    return kdgc.WristSensor(**{**args, **kw})


@pytest.fixture(scope="module")
def panda():
    return kdgc.load_robot("panda", task="position", load_visuals=False)


@pytest.fixture(scope="module")
def panda_pose():
    return kdgc.load_robot("panda", task="pose", load_visuals=False)


def _frames(robot, q, s):
    """(R_s, p_s, p_tip) by hand: the sensor's rotation and origin, the tip point."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    oMf = data.oMf[robot.model.getFrameId(FLANGE)]
    R_s = oMf.rotation @ s.offset.rotation
    p_s = oMf.translation + oMf.rotation @ s.offset.translation
    return R_s, p_s, data.oMf[robot.tip_id].translation.copy()


# --------------------------------------------------------------- sign convention
def test_a_hanging_payload_reads_its_weight_and_a_pressed_tool_the_push_back(panda):
    """The raw reading is the wrench the part below the sensor exerts on the sensor: at
    rest, F = m R_sᵀ g and T = c × F (the payload pulls the sensor down); at q0 the
    Panda's flange axis points down, so F_z = +m·9.81 along the sensor's z (down). The
    robot pressing the table with 10 N (f = (0, 0, −10), the force it applies) reads the
    table pushing the tool up into the sensor: F_z = −10 N (a compression)."""
    s = kdgc.WristSensor(offset=OFFSET, frame=FLANGE, payload=(MASS, COM))
    q = panda.q0
    R_s, _, _ = _frames(panda, q, s)
    assert R_s[:, 2] @ [0.0, 0.0, -1.0] > 1 - 1e-9  # the sensor's z points down
    raw = s.reading(panda, q)
    F = MASS * R_s.T @ panda.model.gravity.linear
    np.testing.assert_allclose(raw, np.r_[F, np.cross(COM, F)], atol=1e-12)
    assert raw[2] == pytest.approx(MASS * 9.81, abs=1e-9)
    bare = kdgc.WristSensor(offset=OFFSET, frame=FLANGE)
    pressed = bare.reading(panda, q, f_tip=[0.0, 0.0, -10.0])
    assert pressed[2] == pytest.approx(-10.0, abs=1e-9)
    np.testing.assert_allclose(pressed[:2], 0.0, atol=1e-9)


# -------------------------------------------------------------------- the chain
def test_the_force_transform_is_the_hand_computation(panda_pose, rng):
    """Without payload and bias, the reading of a tip wrench (f, τ) (world axes, moment
    about the tip) is −(R_sᵀ f ; R_sᵀ (τ + (p_tip − p_s) × f)), by hand; and the wrench
    the sensor turns it into is (f, τ) again."""
    s = kdgc.WristSensor(offset=OFFSET, frame=FLANGE)
    for _ in range(5):
        q = panda_pose.q0 + 0.3 * rng.standard_normal(7)
        f, tau = rng.standard_normal(3) * 20, rng.standard_normal(3)
        R_s, p_s, p_t = _frames(panda_pose, q, s)
        hand = -np.r_[R_s.T @ f, R_s.T @ (tau + np.cross(p_t - p_s, f))]
        raw = s.reading(panda_pose, q, f_tip=np.r_[f, tau])
        np.testing.assert_allclose(raw, hand, atol=1e-12)
        np.testing.assert_allclose(s.wrench(panda_pose, q, raw), np.r_[f, tau], atol=1e-12)


@pytest.mark.parametrize("task", ["position", "pose"])
def test_reading_then_wrench_gives_the_tip_force_back(task, rng):
    """The round trip, without noise: the reading at (q, v, a) with the payload and the
    bias, turned back with the exact estimate, is the contact force at the tip (world
    axes; for "pose" with the moment about the tip) to 1e-10: at rest with the static
    compensation, in motion with v and a."""
    robot = kdgc.load_robot("panda", task=task, load_visuals=False)
    s = sensor()
    for _ in range(5):
        q = robot.q0 + 0.3 * rng.standard_normal(7)
        v, a = rng.standard_normal(7), 5 * rng.standard_normal(7)
        f = rng.standard_normal(robot.task_dim) * 20
        raw = s.reading(robot, q, f_tip=f)
        np.testing.assert_allclose(s.wrench(robot, q, raw), f, atol=1e-10)
        raw = s.reading(robot, q, v, a, f)
        np.testing.assert_allclose(s.wrench(robot, q, raw, v, a), f, atol=1e-10)
        # the static compensation leaves the payload's inertia in the force
        assert np.abs(s.wrench(robot, q, raw) - f).max() > 0.1
        w6 = s.tip_wrench(robot, q, raw, v, a)
        np.testing.assert_allclose(w6[robot.rows], f, atol=1e-10)
        if task == "position":  # a point contact: no moment about the tip
            np.testing.assert_allclose(w6[3:], 0.0, atol=1e-10)


def test_the_payload_inertia_is_rnea_of_the_arm_carrying_it(panda, rng):
    """The reading's payload wrench is the one the wrist transmits: J_sᵀ(−(raw − b)) =
    RNEA(arm + payload) − RNEA(arm) at any (q, v, a) (J_s the sensor frame's LOCAL
    Jacobian), with the payload appended to the Pinocchio model at the sensor frame
    (WristSensor.mount_on)."""
    s = sensor()
    carried = s.mount_on(panda)
    assert pin.computeTotalMass(carried.model) == pytest.approx(
        pin.computeTotalMass(panda.model) + MASS)
    d0, d1 = panda.model.createData(), carried.model.createData()
    fid = panda.model.getFrameId(FLANGE)
    for _ in range(5):
        q = panda.q0 + 0.3 * rng.standard_normal(7)
        v, a = rng.standard_normal(7), 5 * rng.standard_normal(7)
        dtau = pin.rnea(carried.model, d1, q, v, a) - pin.rnea(panda.model, d0, q, v, a)
        pin.computeJointJacobians(panda.model, d0, q)
        pin.framesForwardKinematics(panda.model, d0, q)
        J_s = s.offset.toActionMatrixInverse() @ pin.getFrameJacobian(
            panda.model, d0, fid, pin.ReferenceFrame.LOCAL)
        raw = s.reading(panda, q, v, a)
        np.testing.assert_allclose(J_s.T @ -(raw - BIAS), dtau, atol=1e-10)


def test_offsets_in_every_form_are_the_same_placement(panda):
    M = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, np.pi / 6), np.array([0.0, 0.0, 0.05]))
    for offset in (OFFSET, M, M.homogeneous):
        s = kdgc.WristSensor(offset=offset, frame=FLANGE, payload=(MASS, COM))
        assert s.offset.isApprox(M, 1e-12)
    assert kdgc.WristSensor(offset=(0.1, 0.2, 0.3)).offset.translation.tolist() == [0.1, 0.2,
                                                                                    0.3]
    # the default frame is the flange: the robot's flange_frame, else its tip frame
    s = kdgc.WristSensor(payload=(MASS, COM))
    assert s.frame_name(panda) == getattr(panda, "flange_frame", panda.tip_frame)


# ----------------------------------------------------------- the identification
@pytest.mark.parametrize("seed", range(5))
def test_the_acceptance_case_is_identified(panda, seed):
    """The issue's case with noise σ = 0.1 N on the forces and 0.01 N m on the moments,
    27 default poses of 100 averaged readings: mass within 2 %, centre of mass within
    2 mm, force bias within 0.05 N (measured over seeds 0-9: at most 0.061 %, 0.11 mm,
    0.0058 N, and 0.00064 N m on the torque bias)."""
    est = kdgc.identify_payload(panda, sensor(noise_std=NOISE, seed=seed))
    assert abs(est.mass - MASS) <= 0.02 * MASS
    assert np.linalg.norm(est.com - COM) <= 2e-3
    assert np.abs(est.bias[:3] - BIAS[:3]).max() <= 0.05
    assert np.abs(est.bias[3:] - BIAS[3:]).max() <= 0.005
    assert est.poses.shape == (27, 7)
    np.testing.assert_array_less(est.residual, 0.05)  # the noise averaged over 100 samples


def test_without_noise_the_identification_is_exact(panda):
    est = kdgc.identify_payload(panda, sensor(), samples=1)
    assert est.mass == pytest.approx(MASS, abs=1e-10)
    np.testing.assert_allclose(est.com, COM, atol=1e-10)
    np.testing.assert_allclose(est.bias, BIAS, atol=1e-10)
    np.testing.assert_allclose(est.residual, 0.0, atol=1e-10)
    # the identified sensor compensates as well as the exact one
    s = sensor(estimate=est)
    raw = s.reading(panda, panda.q0, f_tip=[1.0, 2.0, -30.0])
    np.testing.assert_allclose(s.wrench(panda, panda.q0, raw), [1.0, 2.0, -30.0], atol=1e-9)


def test_samples_measured_on_a_robot_give_the_same_estimate(panda):
    """(q, raw) pairs, or two arrays, with the sensor's mounting as ``mount``."""
    s = sensor(noise_std=NOISE, seed=3)
    Q = default_poses(panda)
    W = np.array([s.reading(panda, q) for q in Q])
    pairs = kdgc.identify_payload(panda, list(zip(Q, W, strict=True)), mount=s)
    arrays = kdgc.identify_payload(panda, (Q, W), mount=s)
    for est in (pairs, arrays):
        assert abs(est.mass - MASS) <= 0.02 * MASS
        assert np.linalg.norm(est.com - COM) <= 2e-3
        assert np.abs(est.bias[:3] - BIAS[:3]).max() <= 0.05
    np.testing.assert_array_equal(pairs.com, arrays.com)


def test_a_simulated_hold_of_a_pose_is_the_static_reading(panda):
    """What identify_payload assumes: held at rest by g(q) on kdgc's engine (the plant
    carrying the payload), the sensor reads, with the plant's acceleration, the static
    reading at every sample (the compensated force with a zero payload estimate: the
    payload's weight, transported to the tip), to 1e-9 N."""
    s = sensor(estimate=(0.0, np.zeros(3), BIAS), inertia="sensed")
    robot = s.mount_on(panda)
    q = default_poses(robot)[5]
    data = robot.model.createData()

    def hold(t, q, v, f):
        return pin.computeGeneralizedGravity(robot.model, data, q).copy()

    res = kdgc.simulate(robot, hold, None, q0=q, duration=0.05, dt=1e-3, sensor=s)
    static = s.wrench(robot, q, sensor(noise_std=0.0).reading(robot, q))
    np.testing.assert_allclose(static, -MASS * robot.model.gravity.linear, atol=1e-9)
    np.testing.assert_allclose(res.diagnostics["f_measured"], np.tile(static, (51, 1)),
                               atol=1e-9)


def test_too_few_or_degenerate_poses_are_refused(panda, planar3_gravity):
    s = sensor()
    with pytest.raises(kdgc.ConfigurationError, match="at least 3 poses"):
        kdgc.identify_payload(panda, s, poses=default_poses(panda)[:2])
    # turning only the last joint, whose axis is vertical at q0: gravity does not move in
    # the sensor frame
    turned = np.array([panda.q0 + np.r_[np.zeros(6), t] for t in (-1.0, 0.0, 1.0, 2.0)])
    with pytest.raises(kdgc.ConfigurationError, match="do not turn the sensor") as exc:
        kdgc.identify_payload(panda, s, poses=turned)
    assert "poses=None" in str(exc.value)
    # two orientations only: gravity's directions on a line
    two = np.repeat(default_poses(panda)[[0, 26]], 3, axis=0)
    with pytest.raises(kdgc.ConfigurationError, match="do not turn the sensor"):
        kdgc.identify_payload(panda, s, poses=two)
    # a planar arm turning in a vertical plane spans a circle: identifiable
    flat = kdgc.WristSensor(payload=(0.5, (0.01, 0.02, 0.0)), bias=(0.1,) * 6)
    est = kdgc.identify_payload(planar3_gravity, flat, samples=1)
    assert est.mass == pytest.approx(0.5, abs=1e-9)


def test_bad_identification_inputs_are_refused(panda, planar3):
    s = sensor()
    with pytest.raises(kdgc.ConfigurationError, match="no gravity"):
        kdgc.identify_payload(planar3, kdgc.WristSensor())
    with pytest.raises(kdgc.ConfigurationError, match="mount"):
        kdgc.identify_payload(panda, s, mount=s)
    Q = default_poses(panda)
    W = np.array([s.reading(panda, q) for q in Q])
    with pytest.raises(kdgc.ConfigurationError, match="leave poses=None"):
        kdgc.identify_payload(panda, (Q, W), poses=Q)
    with pytest.raises(kdgc.ConfigurationError, match="one reading per pose"):
        kdgc.identify_payload(panda, (Q, W[:-1]))
    with pytest.raises(kdgc.ConfigurationError, match="source must be"):
        kdgc.identify_payload(panda, "sensor")
    with pytest.raises(kdgc.ConfigurationError, match="mount must be"):
        kdgc.identify_payload(panda, (Q, W), mount="panda_link8")
    with pytest.raises(kdgc.KdgcError):
        kdgc.identify_payload(panda, [(Q[0], W[0][:5])] * 3)
    with pytest.raises(kdgc.KdgcError):
        kdgc.identify_payload(panda, s, poses=Q[:, :6])


# -------------------------------------------------------------- the closed loop
def _table_end_error(robot, wrist, **kw) -> tuple[float, float]:
    """(end error, mean error over the last 0.1 s) [N] of the true normal force against
    the 30 N demanded, the Panda table run (position task, kdgc's engine)."""
    ctrl, contact, q0, _ = validation.table_setup(robot, **kw)
    res = kdgc.simulate(robot, ctrl, contact, q0=q0, duration=1.5, sensor=wrist)
    f_n = -res.f[:, 2]
    return f_n[-1] - 30.0, f_n[-100:].mean() - 30.0


def test_the_table_run_with_the_identified_payload(panda):
    """The Panda's table run (position task, kdgc's engine, the plant and the controller
    carrying the payload) with the wrist sensor in the loop and the payload identified
    under noise: the true force ends within 0.1 N of 30 N (measured +0.0039 N; the same
    run without a sensor ends at +0.0005 N; 0.0034 N is the estimate's error, the
    mass's 0.25 g and the bias's 1.3 mN), with the sensor's noise too (+0.070 N at the
    end, +0.016 N over the last 0.1 s). The same sensor with its payload estimate set to
    zero (the real one 0.8 kg) passes the payload's weight, 7.85 N, for contact force:
    the run ends +7.67 N off."""
    noisy = sensor(noise_std=NOISE, seed=1)
    est = kdgc.identify_payload(panda, noisy)
    robot = noisy.mount_on(panda)
    end, _ = _table_end_error(robot, sensor(estimate=est))
    assert abs(end) <= 0.01, end
    end, last = _table_end_error(robot, sensor(noise_std=NOISE, seed=2, estimate=est))
    assert abs(end) <= 0.1 and abs(last) <= 0.05, (end, last)
    zero, _ = _table_end_error(robot, sensor(estimate=(0.0, np.zeros(3), est.bias)))
    assert 7.0 <= zero <= 8.0, zero  # several newtons: the weight m g = 7.85 N


def test_the_payload_inertia_in_the_force_loop(panda):
    """inertia="sensed" leaves the payload's inertia in the force: it acts on the force
    loop as a negative mass K_F m along E_F (docs/conventions.md §2.13), so the sensor
    loop needs K_F m < Λ_F (Panda table: K_F = 10, Λ_F ≈ 5 kg): 0.3 kg runs (ends
    +0.0005 N, as without a sensor), 1 kg diverges (at 26 ms). inertia="compensated"
    (the plant's acceleration known) runs 0.8 kg (+0.0005 N)."""
    light = kdgc.WristSensor(offset=OFFSET, frame=FLANGE, payload=(0.3, COM), inertia="sensed")
    end, _ = _table_end_error(light.mount_on(panda), light)
    assert abs(end) <= 0.01, end
    heavy = kdgc.WristSensor(offset=OFFSET, frame=FLANGE, payload=(1.0, COM), inertia="sensed")
    with pytest.raises((kdgc.SimulationDiverged, kdgc.SingularConfiguration)):
        _table_end_error(heavy.mount_on(panda), heavy)
    exact = sensor(inertia="compensated")
    end, _ = _table_end_error(exact.mount_on(panda), exact)
    assert abs(end) <= 0.01, end


def test_the_loop_hands_the_sensor_the_state_and_keeps_force_sensor(panda):
    """A sensor with ``needs_state`` gets (t, f, robot, q, v, a); f_measured is the
    wrench of its raw reading; a ForceSensor is still called (t, f)."""
    calls = []

    class Probe:
        needs_state = True

        def __call__(self, t, f, robot, q, v, a):
            calls.append((t, f.copy(), robot, q.copy(), v.copy(), None if a is None else
                          a.copy()))
            return f

    ctrl, contact, q0, _ = validation.table_setup(panda)
    kdgc.simulate(panda, ctrl, contact, q0=q0, duration=0.01, sensor=Probe())
    assert len(calls) == 11 and calls[0][2] is panda
    np.testing.assert_array_equal(calls[0][3], q0)
    assert all(c[5] is not None and c[5].shape == (7,) for c in calls)
    ctrl.reset()
    res = kdgc.simulate(panda, ctrl, contact, q0=q0, duration=0.01,
                        sensor=kdgc.ForceSensor(bias=1.0))
    np.testing.assert_allclose(res.diagnostics["f_measured"], res.f + 1.0)


@pytest.mark.parametrize("engine", ["kdgc", "mujoco"])
def test_the_plant_acceleration_is_the_dynamics_under_the_held_torque(panda, engine):
    """SimulatedRobot.acceleration(), the a the loop hands a WristSensor: at every sample
    of the table run (in contact), Pinocchio's forward dynamics under the torque held
    over the last period and the contact force of the sample (kdgc's engine: 5e-14,
    MuJoCo's qacc: 4e-8 rad/s² of up to 9.6)."""
    if engine == "mujoco":
        pytest.importorskip("mujoco")
    from kdgc.simulation.simulated import SimulatedRobot

    ctrl, contact, q0, _ = validation.table_setup(panda)
    ctrl.reset()
    plant = SimulatedRobot(panda, contact, engine, 1e-3, 10, q0)
    state = plant.read_state()
    np.testing.assert_allclose(plant.acceleration(), 0.0, atol=1e-9)  # held by g(q0)
    tau = None
    for _ in range(300):
        state = plant.read_state()
        f = state.wrench[:3]
        if tau is not None:
            np.testing.assert_allclose(plant.acceleration(),
                                       panda.forward_dynamics(state.q, state.v, tau, f),
                                       atol=1e-6)
        tau = ctrl(state.t, state.q, state.v, f)
        plant.write(tau)
    assert f[2] < -5.0  # pressing by then


# -------------------------------------------------------------------- bad input
@pytest.mark.parametrize("kw, match", [
    ({"offset": (0.0, 0.0)}, "offset must be"),
    ({"offset": np.eye(3)}, "offset must be"),
    ({"offset": 2 * np.eye(4)}, "not a rigid placement"),
    ({"offset": (0.0, 0.0, np.nan)}, "finite"),
    ({"offset": "flange"}, "offset must be"),
    ({"frame": 3}, "frame must be"),
    ({"bias": (1.0, 2.0)}, "bias"),
    ({"payload": 0.8}, "payload must be"),
    ({"payload": (-0.8, COM)}, ">= 0"),
    ({"payload": (0.8, (0.0, 0.0))}, "com"),
    ({"noise_std": -0.1}, ">= 0"),
    ({"noise_std": (0.1, 0.1)}, "noise_std must be"),
    ({"noise_std": True}, "noise_std must be"),
    ({"seed": -1}, "seed"),
    ({"estimate": (0.8, COM)}, "estimate must be"),
    ({"estimate": (0.8, COM, (1.0,))}, "estimate bias"),
    ({"inertia": "exact"}, "inertia must be"),
])
def test_bad_sensor_arguments_are_refused(kw, match):
    with pytest.raises(kdgc.KdgcError, match=match):
        kdgc.WristSensor(**kw)


def test_bad_chain_inputs_are_refused(panda):
    s = sensor()
    with pytest.raises(kdgc.UnknownFrameError, match="no_such_frame"):
        kdgc.WristSensor(frame="no_such_frame").reading(panda, panda.q0)
    with pytest.raises(kdgc.ShapeError, match="f_tip"):
        s.reading(panda, panda.q0, f_tip=np.zeros(6))  # a position task: 3 values
    with pytest.raises(kdgc.ShapeError, match="reading"):
        s.wrench(panda, panda.q0, np.zeros(3))
    with pytest.raises(kdgc.NonFiniteError):
        s.wrench(panda, panda.q0, np.full(6, np.nan))
    with pytest.raises(kdgc.ShapeError):
        s.reading(panda, panda.q0, a=np.zeros(6))
    with pytest.raises(kdgc.KdgcError, match="expected a kdgc.Robot"):
        s.reading("panda", panda.q0)


def test_mounting_the_payload_keeps_the_robots_tool():
    """mount_on copies the robot with its tool (TCP frame, flange, tool mass) kept."""
    robot = kdgc.load_robot("panda", task="pose", tool=kdgc.Tool((0.0, 0.0, 0.1), mass=0.5))
    sensor = kdgc.WristSensor(offset=(0.0, 0.0, 0.05), frame="panda_link8",
                              payload=(0.8, (0.03, 0.0, 0.02)))
    mounted = sensor.mount_on(robot)
    assert mounted.tool == robot.tool and mounted.flange_frame == robot.flange_frame
    assert mounted.tip_frame == robot.tip_frame
    zero = np.zeros(robot.nv)
    g = mounted.compute(robot.q0, zero).h - robot.compute(robot.q0, zero).h
    assert np.abs(g).max() > 0.1  # [N m] (the payload's weight is in it)
