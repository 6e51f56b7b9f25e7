"""A tool on the flange (kdgc.Tool, docs/conventions.md §2.16): its TCP is the tip frame (at
flange placement · offset, Jacobian transported), its mass is in M(q), h and g(q) on both
engines and in the stability model, a controller holds the TCP, bad input is refused."""

from __future__ import annotations

import copy
import pickle

import mujoco
import numpy as np
import pinocchio as pin
import pytest

import kdgc
from kdgc.control.stability import effective_mass
from kdgc.simulation.engines import check_dynamics
from kdgc.simulation.engines.mujoco_model import build_spec, compile_model
from kdgc.tool import TOOL_FRAME

#: a tool with everything off-axis: rotated and translated TCP, centre of mass off the
#: TCP and off the flange's axis, an inertia with products
INERTIA = np.array([[2e-3, 1e-4, -2e-4], [1e-4, 3e-3, 5e-5], [-2e-4, 5e-5, 1.5e-3]])
RPY = (0.3, -0.2, 0.5)
XYZ = (0.02, -0.01, 0.12)
COM = (0.01, 0.02, 0.06)
MASS = 0.8


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


#: the convention the docs state, written out: R = Rz(yaw) Ry(pitch) Rx(roll)
R_RPY = _rz(RPY[2]) @ _ry(RPY[1]) @ _rx(RPY[0])
H = np.eye(4)
H[:3, :3], H[:3, 3] = R_RPY, XYZ


def _skew(r):
    return np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])


@pytest.fixture(scope="module")
def bare():
    return kdgc.load_robot("panda", task="pose", load_visuals=False)


@pytest.fixture(scope="module")
def tooled():
    tool = kdgc.Tool(XYZ + RPY, mass=MASS, com=COM, inertia=INERTIA)
    return kdgc.load_robot("panda", task="pose", load_visuals=False, tool=tool)


def _configurations(robot, k=4):
    rng = np.random.default_rng(3)
    lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    return [robot.q0] + [rng.uniform(lo, hi) for _ in range(k - 1)]


def _flange(bare, q):
    """(placement, J6 LOCAL_WORLD_ALIGNED) of the bare robot's tip frame, the flange."""
    s = bare.compute(q, np.zeros(bare.nv))
    return bare.tip_placement(q), s.J6


# ------------------------------------------------------------------ kinematics
@pytest.mark.parametrize("form", ["xyz", "xyzrpy", "matrix", "se3"])
def test_tcp_is_flange_placement_times_offset(bare, form):
    """In every form the tip frame is the TCP at flange · offset (the rpy convention
    R = Rz(yaw) Ry(pitch) Rx(roll) checked against elementary rotations), at several q."""
    offset, R = {"xyz": (XYZ, np.eye(3)), "xyzrpy": (XYZ + RPY, R_RPY),
                 "matrix": (H, R_RPY), "se3": (pin.SE3(R_RPY, np.array(XYZ)), R_RPY)}[form]
    robot = kdgc.load_robot("panda", task="pose", load_visuals=False,
                            tool=kdgc.Tool(offset))
    assert robot.tip_frame == TOOL_FRAME and robot.flange_frame == bare.tip_frame
    assert robot.model.frames[robot.tip_id].type == pin.FrameType.OP_FRAME
    for q in _configurations(robot):
        F = bare.tip_placement(q)
        T = robot.tip_placement(q)
        np.testing.assert_allclose(T.translation, F.translation + F.rotation @ np.array(XYZ),
                                   atol=1e-14)
        np.testing.assert_allclose(T.rotation, F.rotation @ R, atol=1e-14)
        s = robot.compute(q, np.zeros(7))
        np.testing.assert_allclose(s.p, T.translation, atol=1e-15)
        np.testing.assert_allclose(s.R, T.rotation, atol=1e-15)
    # the offset moved the tip by 0.12 m along the flange's z (this can fail)
    assert np.linalg.norm(robot.tip_placement(robot.q0).translation
                          - bare.tip_placement(bare.q0).translation) > 0.1


def test_tcp_jacobian_is_the_flange_jacobian_transported_and_the_velocity(bare, tooled):
    """J at the TCP is the flange's, transported: v_tcp = v_f − [r]× ω, ω the same
    (r = p_tcp − p_f, world axes); and J v is the finite-difference rate of the TCP's
    position and rotation."""
    rng = np.random.default_rng(7)
    for q in _configurations(tooled):
        F, J6f = _flange(bare, q)
        s = tooled.compute(q, np.zeros(7))
        r = s.p3 - F.translation
        np.testing.assert_allclose(s.J6[:3], J6f[:3] - _skew(r) @ J6f[3:], atol=1e-13)
        np.testing.assert_allclose(s.J6[3:], J6f[3:], atol=1e-13)
        v, eps = rng.normal(size=7), 1e-6
        a = tooled.tip_placement(tooled.integrate(q, -eps * v))
        b = tooled.tip_placement(tooled.integrate(q, eps * v))
        np.testing.assert_allclose((b.translation - a.translation) / (2 * eps), s.J6[:3] @ v,
                                   atol=1e-8)
        w = pin.log3(b.rotation @ a.rotation.T) / (2 * eps)
        np.testing.assert_allclose(w, s.J6[3:] @ v, atol=1e-8)


# -------------------------------------------------------------------- dynamics
def test_tool_mass_in_gravity_and_mass_matrix_closed_form(bare, tooled):
    """g(q) gains J_comᵀ m (−g_vec) and M(q) gains m J_comᵀ J_com + J_ωᵀ R I Rᵀ J_ω, with
    the centre of mass and the inertia in the flange frame (written from the bare arm's
    flange Jacobian, not from Pinocchio's inertia algebra); M stays symmetric PD."""
    gvec = bare.gravity
    db, dt = bare.model.createData(), tooled.model.createData()
    for q in _configurations(tooled):
        F, J6f = _flange(bare, q)
        r = F.rotation @ np.array(COM)  # flange origin → centre of mass, world axes
        J_com = J6f[:3] - _skew(r) @ J6f[3:]
        dg = (pin.computeGeneralizedGravity(tooled.model, dt, q)
              - pin.computeGeneralizedGravity(bare.model, db, q))
        np.testing.assert_allclose(dg, J_com.T @ (MASS * -gvec), atol=1e-12)
        assert np.abs(dg).max() > 0.1  # 0.8 kg on a lever: a torque this test can see
        I_world = F.rotation @ INERTIA @ F.rotation.T
        dM = MASS * J_com.T @ J_com + J6f[3:].T @ I_world @ J6f[3:]
        s_t, s_b = tooled.compute(q, np.zeros(7)), bare.compute(q, np.zeros(7))
        np.testing.assert_allclose(s_t.M - s_b.M, dM, atol=1e-12)
        np.testing.assert_allclose(s_t.M, s_t.M.T, atol=1e-14)
        assert np.linalg.eigvalsh(s_t.M).min() > 0.0


def test_point_mass_at_the_tcp_adds_its_mass_to_the_task_inertia_and_stability(bare):
    """A point mass m at the TCP adds exactly m I₃ to the position task's inertia
    Λ = (J M⁻¹ Jᵀ)⁻¹ (Woodbury), and the stability model's effective mass along a wall's
    normal n is 1 / nᵀ(Λ + m I)⁻¹ n: the tool is in the model the gains are judged on."""
    m = 0.5
    arm = bare.with_task("position")
    robot = arm.with_tool(kdgc.Tool((0, 0, 0.1), mass=m, com=(0, 0, 0.1)))
    flange = arm.with_tool(kdgc.Tool((0, 0, 0.1)))  # the same TCP, no mass
    n = np.array([0.3, -0.2, -1.0])
    n /= np.linalg.norm(n)
    for q in _configurations(robot, 3):
        s0, s1 = flange.compute(q, np.zeros(7)), robot.compute(q, np.zeros(7))
        L0 = np.linalg.inv(s0.J @ np.linalg.solve(s0.M, s0.J.T))
        L1 = np.linalg.inv(s1.J @ np.linalg.solve(s1.M, s1.J.T))
        np.testing.assert_allclose(L1 - L0, m * np.eye(3), atol=1e-9)
        wall = kdgc.Plane(s1.p, -n)  # E_F = n (into the material)
        mF = effective_mass(robot, wall, [q])
        np.testing.assert_allclose(mF, 1.0 / (n @ np.linalg.solve(L0 + m * np.eye(3), n)),
                                   rtol=1e-9)
        assert mF.item() > effective_mass(flange, wall, [q]).item() + 0.1 * m


def test_mujoco_model_has_the_tool(bare, tooled):
    """The MuJoCo model built from the robot passes the dynamics check at 1e-9 (M, h),
    its flange body carries the tool's mass, and the tip site and sphere are at the TCP."""
    spec, parts = build_spec(tooled)
    mjm = compile_model(spec, parts)
    check_dynamics(tooled, mjm, parts, rtol=1e-9)
    spec_b, parts_b = build_spec(bare)
    mjb = compile_model(spec_b, parts_b)
    assert mjm.body_mass[parts.tip_body] == pytest.approx(
        mjb.body_mass[parts_b.tip_body] + MASS, abs=1e-12)
    with pytest.raises(kdgc.ModelMismatch):  # the bare arm's MuJoCo model is not this one
        check_dynamics(tooled, mjb, parts_b, rtol=1e-9)
    d = mujoco.MjData(mjm)
    for q in _configurations(tooled, 2):
        d.qpos[:] = q
        mujoco.mj_forward(mjm, d)
        T = tooled.tip_placement(q)
        site = mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_SITE, "kdgc_tip")
        np.testing.assert_allclose(d.site_xpos[site], T.translation, atol=1e-12)
        np.testing.assert_allclose(d.site_xmat[site].reshape(3, 3), T.rotation, atol=1e-12)
        np.testing.assert_allclose(d.geom_xpos[parts.tip_geom], T.translation, atol=1e-12)


def test_free_fall_agrees_between_engines(bare, tooled):
    """Zero torque for 0.3 s: the arm with the tool falls alike on both engines (1e-9
    rad), and differently from the arm without it (0.19 rad: the comparison can fail)."""
    def zero(t, q, v, f):
        return np.zeros(7)

    zero.dt = 1e-3
    a = kdgc.simulate(tooled, zero, None, duration=0.3)
    b = kdgc.simulate(tooled, zero, None, duration=0.3, engine="mujoco")
    c = kdgc.simulate(bare, zero, None, duration=0.3)
    assert np.abs(a.q[-1] - a.q[0]).max() > 1.0
    assert np.abs(a.q - b.q).max() < 1e-9
    assert np.abs(a.q - c.q).max() > 0.1


# ------------------------------------------------------------------ controllers
PANDA_TOOL = kdgc.Tool((0.0, 0.0, 0.1), mass=0.5, com=(0.0, 0.0, 0.05))


@pytest.mark.parametrize("law", ["impedance", "hybrid"])
def test_controller_holds_the_tcp_with_the_tool_on_both_engines(law, tmp_path):
    """The Panda with a 0.1 m, 0.5 kg tool, task "pose", moves its TCP by (2, −2, 3) cm
    in 0.5 s and holds it with the start orientation: after 1 s it is within 1e-7 m and
    1e-7 rad of the target on both engines (measured: 3e-9 m). A controller whose model
    has the same TCP but not the tool's mass ends 1.9 mm and 5e-3 rad off."""
    robot = kdgc.load_robot("panda", task="pose", tool=PANDA_TOOL, load_visuals=False)
    blind = robot.with_tool(kdgc.Tool((0.0, 0.0, 0.1)))
    s0 = robot.compute(robot.q0, np.zeros(7))
    goal = s0.p + [0.02, -0.02, 0.03]
    law_cls = kdgc.ImpedanceController if law == "impedance" else kdgc.HybridController

    def run(model, engine):
        ref = kdgc.HoldOrientation(kdgc.Quintic(s0.p, goal, 0.5), s0.R)
        ctrl = law_cls(model, None, position=ref, null=kdgc.JointPosture(robot.q0))
        res = kdgc.simulate(robot, ctrl, None, duration=1.0, engine=engine)
        T = robot.tip_placement(res.q[-1])
        return (res, float(np.linalg.norm(T.translation - goal)),
                float(np.linalg.norm(pin.log3(T.rotation @ s0.R.T))))

    for engine in ("kdgc", "mujoco"):
        res, e, eR = run(robot, engine)
        assert e < 1e-7 and eR < 1e-7, (engine, e, eR)
        np.testing.assert_allclose(res.p[-1], goal, atol=1e-7)  # p is the TCP's
        assert res.meta["tool"]["mass"] == 0.5
        assert res.meta["tool"]["flange_frame"] == "panda_hand_tcp"
    path = tmp_path / "run.npz"
    res.save(path)
    assert kdgc.SimulationResult.load(path).meta["tool"] == res.meta["tool"]
    _, e, eR = run(blind, "kdgc")
    assert e > 1e-3 and eR > 1e-3, (e, eR)


# -------------------------------------------------------------- copies of a robot
def test_copies_keep_the_tool_and_with_tool_replaces_it(bare, tooled):
    """with_task, with_joints, a pickle and a deep copy keep the tool and its dynamics;
    with_tool replaces it (no mass left over) and with_tool(None) gives the bare arm."""
    q, v = _configurations(tooled)[1], np.linspace(-0.5, 0.5, 7)
    ref = tooled.compute(q, v)
    for copy_ in (tooled.with_task("position"), tooled.with_joints(),
                  pickle.loads(pickle.dumps(tooled)), copy.deepcopy(tooled)):
        assert copy_.tool == tooled.tool and copy_.flange_frame == "panda_hand_tcp"
        assert copy_.tip_frame == TOOL_FRAME
        s = copy_.compute(q, v)
        np.testing.assert_allclose(s.M, ref.M, atol=1e-15)
        np.testing.assert_allclose(s.h, ref.h, atol=1e-13)
        np.testing.assert_allclose(s.p3, ref.p3, atol=1e-15)
    heavy = tooled.with_joints(armature=0.1)
    assert heavy.tool == tooled.tool and heavy.tip_frame == TOOL_FRAME
    np.testing.assert_allclose(heavy.compute(q, v).M, ref.M + 0.1 * np.eye(7), atol=1e-14)
    none = tooled.with_tool(None)
    assert none.tool is None and none.tip_frame == none.flange_frame == "panda_hand_tcp"
    np.testing.assert_allclose(none.compute(q, v).M, bare.compute(q, v).M, atol=1e-14)
    np.testing.assert_allclose(none.compute(q, v).h, bare.compute(q, v).h, atol=1e-13)
    other = kdgc.Tool((0, 0, 0.05), mass=0.2)
    a = tooled.with_tool(other).with_tool(other)  # replaced, never stacked
    b = bare.with_tool(other)
    np.testing.assert_allclose(a.compute(q, v).M, b.compute(q, v).M, atol=1e-14)
    np.testing.assert_allclose(a.tip_placement(q).homogeneous,
                               b.tip_placement(q).homogeneous, atol=1e-15)
    assert a.model.nframes == tooled.model.nframes  # the TCP frame is reused
    # the original robot is not changed
    np.testing.assert_allclose(tooled.compute(q, v).M, ref.M, atol=0)
    assert "tool on 'panda_hand_tcp' (0.8 kg)" in repr(tooled) and "tool" not in repr(bare)
    assert len(repr(tooled)) < 300


def test_from_urdf_takes_a_tool(bare):
    """Robot.from_urdf(..., tool=) is load_robot's tool (the registry passes it on)."""
    tool = kdgc.Tool(XYZ, mass=0.3)
    a = kdgc.load_robot("panda", tool=tool, load_visuals=False)
    b = kdgc.Robot.from_urdf(bare.urdf_path, tip_frame="panda_hand_tcp", tool=tool,
                             locked_joints=("panda_finger_joint1", "panda_finger_joint2"),
                             q0=bare.q0, load_visuals=False)
    assert b.tool == tool and b.flange_frame == "panda_hand_tcp"
    np.testing.assert_allclose(a.compute(bare.q0, np.zeros(7)).M,
                               b.compute(bare.q0, np.zeros(7)).M, atol=0)


# ------------------------------------------------------------------- bad input
def _msg(cls, fn, *args, **kwargs):
    with pytest.raises(cls) as exc:
        fn(*args, **kwargs)
    assert isinstance(exc.value, kdgc.KdgcError)
    return str(exc.value)


@pytest.mark.parametrize("offset", [(0.0, 0.1), (0, 0, 0, 0), np.eye(3), np.zeros((4, 3)),
                                    [[0, 0], [0]]])
def test_offset_of_a_wrong_shape(offset):
    msg = _msg(kdgc.ShapeError, kdgc.Tool, offset)
    assert "offset" in msg and "(x, y, z" in msg and "4x4" in msg


def test_a_number_as_offset_gets_a_hint():
    msg = _msg(kdgc.ShapeError, kdgc.Tool, 0.1)
    assert "Tool(offset=(0, 0, 0.1))" in msg


@pytest.mark.parametrize("kw, name", [
    ({"offset": (0.0, np.nan, 0.1)}, "offset"), ({"offset": (0, 0, 0.1, 0, np.inf, 0)}, "offset"),
    ({"mass": np.nan}, "mass"), ({"com": (0.0, np.nan, 0.0)}, "com"),
    ({"mass": 1.0, "inertia": np.full((3, 3), np.nan)}, "inertia")])
def test_nan_is_refused(kw, name):
    kw = {"offset": (0, 0, 0.1), **kw}
    msg = _msg(kdgc.NonFiniteError, kdgc.Tool, **kw)
    assert f"'{name}'" in msg


def test_nan_in_an_se3_offset_is_refused():
    M = pin.SE3.Identity()
    M.translation = np.array([0.0, np.nan, 0.0])
    assert "'offset'" in _msg(kdgc.NonFiniteError, kdgc.Tool, M)


@pytest.mark.parametrize("kw, name, shape", [({"com": (0.0, 0.1)}, "com", "(2,)"),
                                             ({"mass": 1.0, "inertia": np.eye(2)}, "inertia",
                                              "(2, 2)"),
                                             ({"mass": (1.0, 2.0)}, "mass", "(2,)")])
def test_wrong_shapes_of_com_inertia_mass(kw, name, shape):
    msg = _msg(kdgc.ShapeError, kdgc.Tool, (0, 0, 0.1), **kw)
    assert name in msg and shape in msg


def test_negative_mass_is_refused():
    msg = _msg(kdgc.ConfigurationError, kdgc.Tool, (0, 0, 0.1), mass=-0.5)
    assert "mass must be >= 0 [kg]" in msg and "-0.5" in msg


def test_a_bool_mass_is_refused():
    assert "bool" in _msg(kdgc.ConfigurationError, kdgc.Tool, (0, 0, 0.1), mass=True)


@pytest.mark.parametrize("inertia, words", [
    (np.diag([1e-3, 1e-3, -1e-4]), "not positive semi-definite"),
    ([[1e-3, 2e-3, 0], [2e-3, 1e-3, 0], [0, 0, 1e-3]], "not positive semi-definite"),
    (np.diag([1e-3, 1e-3, 3e-3]), "triangle inequality"),
    ([[1e-3, 1e-4, 0], [0, 1e-3, 0], [0, 0, 1e-3]], "not symmetric")])
def test_an_inertia_no_body_has_is_refused(inertia, words):
    msg = _msg(kdgc.ConfigurationError, kdgc.Tool, (0, 0, 0.1), mass=1.0, inertia=inertia)
    assert words in msg and "kg m²" in msg


def test_an_inertia_without_mass_is_refused():
    msg = _msg(kdgc.ConfigurationError, kdgc.Tool, (0, 0, 0.1), inertia=np.eye(3) * 1e-3)
    assert "no mass" in msg and "inertia=None" in msg


@pytest.mark.parametrize("make", [
    lambda: np.diag([2.0, 1.0, 1.0, 1.0]),                 # scaled: not a rotation
    lambda: np.diag([1.0, 1.0, -1.0, 1.0]),                # a reflection (det −1)
    lambda: pin.SE3(np.diag([1.0, 2.0, 1.0]), np.zeros(3))])
def test_an_offset_rotation_that_is_not_one_is_refused(make):
    msg = _msg(kdgc.ConfigurationError, kdgc.Tool, make())
    assert "not a rotation matrix" in msg and "rpyToMatrix" in msg


def test_a_homogeneous_matrix_with_a_bad_last_row_is_refused():
    Hb = H.copy()
    Hb[3] = [0.0, 0.0, 0.1, 1.0]
    assert "(0, 0, 0, 1)" in _msg(kdgc.ConfigurationError, kdgc.Tool, Hb)


def test_a_nearly_orthonormal_rotation_is_made_exact():
    Hn = H.copy()
    Hn[:3, :3] += 1e-8
    R = kdgc.Tool(Hn).offset.rotation
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(R, R_RPY, atol=1e-7)


def test_a_tool_on_a_tip_frame_that_does_not_exist():
    msg = _msg(kdgc.UnknownFrameError, kdgc.load_robot, "panda", tip_frame="flange0",
               tool=PANDA_TOOL, load_visuals=False)
    assert "'flange0'" in msg and "panda_link8" in msg and "tool" in msg and "tip_frame" in msg


def test_a_tool_on_the_fixed_base_names_the_flange():
    msg = _msg(kdgc.ConfigurationError, kdgc.load_robot, "panda", tip_frame="panda_link0",
               tool=PANDA_TOOL, load_visuals=False)
    assert "the TCP of the tool on 'panda_link0'" in msg and "fixed base" in msg


def test_a_tool_that_is_not_a_tool(bare):
    msg = _msg(kdgc.ConfigurationError, kdgc.load_robot, "panda", tool=(0, 0, 0.1),
               load_visuals=False)
    assert "kdgc.Tool(offset=" in msg
    assert "kdgc.Tool" in _msg(kdgc.ConfigurationError, bare.with_tool, 0.1)


def test_a_robot_claiming_a_tool_its_model_lacks(bare):
    """Robot(model, tool=...) on a model without the tool's TCP frame is refused: the tool
    is attached by from_urdf / load_robot / with_tool, which put its mass in the model."""
    msg = _msg(kdgc.ConfigurationError, kdgc.Robot, bare.model, bare.tip_frame,
               task="pose", tool=PANDA_TOOL, flange_frame=bare.tip_frame)
    assert "with_tool" in msg and "not the TCP" in msg
    msg = _msg(kdgc.ConfigurationError, kdgc.Robot, bare.model, bare.tip_frame,
               flange_frame="panda_link8")
    assert "no tool" in msg and "with_tool" in msg
