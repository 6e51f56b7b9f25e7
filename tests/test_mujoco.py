"""MuJoCo as a plant (kdgc.simulate(engine="mujoco")): a real MuJoCo model of the arm,
MuJoCo's own contact solver; compared with kdgc's engine and with closed-form statics."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from cases import CARTESIAN

import kdgc
from kdgc.experiments.paper import ACCEPTANCE_MUJOCO, paper_setup, paper_wall
from kdgc.simulation.engines import MuJoCo, check_dynamics
from kdgc.simulation.engines.mujoco_model import build_spec, compile_model

#: the conftest's session robot that is kdgc.load_robot(name)
SESSION = {"planar3": "planar3", "panda": "panda_position", "xarm7": "xarm7"}


def _free_controller(robot, goal):
    s = robot.compute(robot.q0, np.zeros(robot.nv))
    return kdgc.HybridController(robot, None, position=kdgc.Quintic(s.p, s.p + goal, 0.5),
                                 null=kdgc.Manipulability(10.0))


@pytest.mark.parametrize("name", ["planar3", "panda", "xarm7"])
def test_mujoco_model_has_the_pinocchio_dynamics(request, name):
    """M(q) and h(q, v) of the built MuJoCo model equal Pinocchio's (URDF damping,
    armature and joint friction carried over: the xArm 7's URDF has them)."""
    robot = request.getfixturevalue(SESSION[name])
    spec, parts = build_spec(robot)
    mjm = compile_model(spec, parts)
    check_dynamics(robot, mjm, parts, rtol=1e-9)
    np.testing.assert_allclose(mjm.dof_damping, robot.model.damping)
    np.testing.assert_allclose(mjm.dof_frictionloss, robot.model.friction)


@pytest.mark.parametrize("name, goal", [("planar3", [0.05, 0.1]), ("panda", [0.0, 0.1, -0.05])])
def test_free_space_trajectories_agree(request, name, goal):
    """Same controller, same initial state, no contact, 0.5 s: MuJoCo (RK4) and kdgc's
    engine agree to 1e-6 rad (the arm moves by more than 0.1 rad)."""
    robot = request.getfixturevalue(SESSION[name])
    ctrl = _free_controller(robot, goal)
    a = kdgc.simulate(robot, ctrl, None, duration=0.5)
    b = kdgc.simulate(robot, ctrl, None, duration=0.5, engine="mujoco")
    assert b.meta["engine"] == "mujoco" and a.meta["engine"] == "kdgc"
    assert np.abs(a.q[-1] - a.q[0]).max() > 0.1
    assert np.abs(a.q - b.q).max() <= 1e-6
    # and a different integrator is measurably different (the comparison can fail)
    c = kdgc.simulate(robot, ctrl, None, duration=0.5, engine=MuJoCo(integrator="Euler"))
    assert np.abs(a.q - c.q).max() > 1e-6


def _press(robot, plant, q, force, steps=4000):
    """Hold τ = Jᵀ F (+ joint damping) on MuJoCo from q until static; (penetration
    along x or -z [m], force measured)."""
    J = robot.compute(q, np.zeros(robot.nv)).J[:robot.position_dim]
    tau = J.T @ force
    v = np.zeros(robot.nv)
    for _ in range(steps // 10):
        f, _ = plant.observe(q, v, 0.0)
        q, v = plant.advance(q, v, tau - 30.0 * v, 1e-4, 0.0, 10)
    f, _ = plant.observe(q, v, 0.0)
    return q, f


@pytest.mark.parametrize("stiffness", [1e4, 1e5])
def test_static_contact_stiffness_matches_the_spring(stiffness):
    """The tip pressed on the paper's wall with 20 N at two configurations: MuJoCo's
    realised stiffness F/δ is within 5 % of the SpringDamperContact's."""
    robot = kdgc.load_robot("planar3")
    wall = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
    contact = kdgc.SpringDamperContact(wall, stiffness, 100.0)
    plant = MuJoCo().plant(robot, contact, 1e-3, 10)
    for y in (-0.3, 0.2):
        q0 = kdgc.ik.solve_position(robot, np.array([0.4, y]), robot.q0)
        q, f = _press(robot, plant, q0, np.array([20.0, 0.0]))
        p = robot.compute(q, np.zeros(3)).p
        depth = p[0] - 0.4
        assert depth > 0
        assert f[0] == pytest.approx(20.0, rel=0.01)
        assert f[0] / depth == pytest.approx(stiffness, rel=0.05)


def test_force_convention_tip_resting_on_a_table(tmp_path):
    """A Cartesian arm whose vertical slide (2.5 kg) rests on a table under gravity, zero
    torque: the force handed to the controller is the force the robot applies, world
    frame: (0, 0, −m g), on both engines."""
    urdf = tmp_path / "cartesian.urdf"
    urdf.write_text(CARTESIAN.format(mass=2.5))
    robot = kdgc.Robot.from_urdf(urdf, tip_frame="tip", task="position")
    g = -robot.model.gravity.linear[2]
    table_z = robot.compute(robot.q0, np.zeros(3)).p[2] - 1e-3
    table = kdgc.Plane([0.0, 0.0, table_z], [0.0, 0.0, -1.0])  # material below
    contact = kdgc.SpringDamperContact(table, 1e5, 500.0)
    seen = []

    def zero(t, q, v, f):
        seen.append(np.array(f))
        return np.zeros(3)

    zero.dt = 1e-3
    for engine in ("kdgc", "mujoco"):
        seen.clear()
        res = kdgc.simulate(robot, zero, contact, duration=0.5, engine=engine)
        np.testing.assert_allclose(res.f[-1], [0.0, 0.0, -2.5 * g], atol=2e-3 * 2.5 * g)
        np.testing.assert_array_equal(seen[-1], res.f[-1])  # what the controller got


def test_pose_task_force_has_the_moment_about_the_tip(panda_table):
    """For the "pose" task the wrench handed over is (force, moment about the tip):
    the contact point is the tip sphere's, so the moment is r × f, tiny but there."""
    res = panda_table("pose", "hybrid", engine="mujoco", friction=0.3)
    late = (res.t > 0.3) & (res.t < 0.9)  # sliding along +y
    f, depth = res.f[late], res.diagnostics["phi"][late, 0]
    # the force ramps 0 -> 30 N (LSPB): 7.5 N at t = 0.3 s
    assert np.abs(f[:, 2]).min() > 7.0 and np.abs(f[:, 1]).min() > 1.0
    # the contact point is (r − δ/2) below the tip (n = −z): moment (r − δ/2) n × f
    lever = MuJoCo().tip_radius - depth / 2
    np.testing.assert_allclose(f[:, 3], lever * f[:, 1], rtol=0.02, atol=1e-6)
    np.testing.assert_allclose(f[:, 4], -lever * f[:, 0], rtol=0.02, atol=1e-6)
    assert np.abs(f[:, 5]).max() < 1e-9


def test_model_check_refuses_a_mismatched_model():
    """An edit of the MuJoCo model that changes the arm's inertia is refused with the
    numbers."""
    robot = kdgc.load_robot("planar3")

    def heavier(spec):
        spec.body("joint2").mass = 12.0  # 10 kg in the URDF

    ctrl = _free_controller(robot, [0.05, 0.1])
    with pytest.raises(kdgc.ModelMismatch, match="mass matrices differ by") as info:
        kdgc.simulate(robot, ctrl, None, duration=0.01, engine=MuJoCo(edit=heavier))
    assert "tolerance" in str(info.value) and isinstance(info.value, kdgc.KdgcError)

    # an edit that leaves the arm alone (scenery) is accepted
    def scenery(spec):
        g = spec.worldbody.add_geom()
        g.type, g.size, g.pos = mujoco.mjtGeom.mjGEOM_BOX, [0.05, 0.05, 0.05], [1.0, 1.0, 0]
        g.contype = g.conaffinity = 0

    kdgc.simulate(robot, ctrl, None, duration=0.01, engine=MuJoCo(edit=scenery))


@pytest.mark.parametrize("surface", [
    kdgc.Sphere([0.6, 0.0], 0.2, inside=False),
    kdgc.Cylinder([0.5, 0.0, 0.0], [0, 0, 1], 0.2, inside=False),
    kdgc.ImplicitSurface(lambda p: np.array([p[0] - 0.4]), lambda p: np.array([[1.0, 0.0]]),
                         lambda p: np.zeros((1, 2, 2)), dim=2),
])
def test_surfaces_mujoco_cannot_represent_are_refused(request, surface):
    robot = request.getfixturevalue(SESSION["planar3" if surface.dim == 2 else "panda"])
    with pytest.raises(kdgc.ConfigurationError, match="MuJoCo cannot represent"):
        build_spec(robot, [surface])


def test_contact_models_mujoco_cannot_take_are_refused():
    robot, ctrl, contact = paper_setup("hybrid")

    class Mine:
        def force(self, p, pdot, t=0.0):
            return np.zeros(2)

    with pytest.raises(kdgc.ConfigurationError, match="SpringDamperContact"):
        kdgc.simulate(robot, ctrl, Mine(), duration=0.01, engine="mujoco")
    sched = kdgc.SpringDamperContact(contact.surface, active=lambda t: t < 1.0)
    with pytest.raises(kdgc.ConfigurationError, match="'active' schedule"):
        kdgc.simulate(robot, ctrl, sched, duration=0.01, engine="mujoco")
    with pytest.raises(kdgc.ConfigurationError, match="unknown engine"):
        kdgc.simulate(robot, ctrl, contact, duration=0.01, engine="bullet")
    with pytest.raises(kdgc.ConfigurationError, match="collisions"):
        MuJoCo(collisions="links")


def test_link_surface_contact_is_reported():
    """The paper's planar arm puts its last joint through the wall during the null
    motion: with collisions="all" the link (link2, whose far end is joint 3) touches the
    wall from about t = 0.57 s; the report flags it and simulate warns. With the default
    (only the tip collides) nothing is reported."""
    robot, ctrl, contact = paper_setup("hybrid")
    with pytest.warns(kdgc.KdgcWarning, match="link2"):
        res = kdgc.simulate(robot, ctrl, contact, duration=1.5, engine=MuJoCo(collisions="all"))
    links = {c["link"]: c for c in res.meta["link_contacts"]}
    assert set(links) == {"link2"}
    assert 0.4 < links["link2"]["first_t"] < 0.8
    assert links["link2"]["max_depth"] > 1e-3
    assert res.diagnostics["link_contact_depth"].max() == pytest.approx(
        links["link2"]["max_depth"])
    assert "link_contact_depth" in res.report().flags
    # kdgc's engine: where the joint went (the same place, through the wall)
    fid = robot.model.getFrameId("joint3")
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, paper_wall("hybrid").q[-1])
    assert data.oMf[fid].translation[0] > 0.42
    quiet = kdgc.simulate(robot, ctrl, contact, duration=0.3, engine="mujoco")
    assert "link_contacts" not in quiet.meta


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["hybrid", "impedance"])
def test_paper_runs_on_mujoco(kind):
    """The paper's runs on MuJoCo's contact, frictionless, meet ACCEPTANCE_MUJOCO (twice
    kdgc paper's bounds; impedance end force within 1 % of the rest force)."""
    res = paper_wall(kind, engine="mujoco")
    assert res.meta["engine"] == "mujoco"
    failed = {k: v for k, v in res.meta["acceptance"].items() if not v["passed"]}
    assert not failed
    assert set(ACCEPTANCE_MUJOCO[kind]) <= set(res.meta["acceptance"])


@pytest.mark.slow
@pytest.mark.parametrize("run", ["paper", "panda"])
def test_friction_runs_on_mujoco(panda_table, run):
    """μ = 0.3, hybrid law on MuJoCo's friction: the run completes, tangential error ≤
    5e-4 m after 0.1 s, end force error ≤ 0.05 N."""
    res = (paper_wall("hybrid", friction=0.3, engine="mujoco") if run == "paper"
           else panda_table("position", "hybrid", friction=0.3, engine="mujoco"))
    assert res.meta["complete"]
    assert np.abs(res.f[:, :res.p.shape[1]]).max() > 0
    assert res.diagnostics["tangent_err"][res.t >= 0.1].max() <= 5e-4
    assert res.meta["metrics"]["f_err_end"] <= 0.05
    tangential = np.abs(res.f[res.t > 0.3, 1])  # friction is there (along y)
    assert tangential.max() > 1.0


def test_mujoco_divergence_is_a_simulation_diverged():
    """MuJoCo resets a state whose acceleration blew up; kdgc reports that as a
    divergence (not as whatever the controller makes of the reset state)."""
    robot, ctrl, contact = paper_setup("hybrid", friction=0.3)
    stiff = MuJoCo(friction_damping=3000.0)  # 30x the default: the feed-through bounces
    ctrl = kdgc.HybridController(robot, contact.surface, ctrl.gains, position=ctrl.position,
                                 force=ctrl.force, null=ctrl.null, tangential=None)
    with pytest.raises(kdgc.SimulationDiverged, match="MuJoCo: Nan, Inf or huge value") as info:
        kdgc.simulate(robot, ctrl, contact, duration=1.0, engine=stiff)
    assert info.value.result is not None and info.value.t > 0.0


def test_continuous_joints_map_to_hinge_angles(tmp_path):
    """The paper's arm with continuous joints (Pinocchio: (cos θ, sin θ), nq = 6 > n = 3;
    MuJoCo: the hinge angle θ): the same free-space trajectory on both engines."""
    from kdgc.registry import ROBOTS

    text = ROBOTS["planar3"].urdf_path().read_text().replace('type="revolute"',
                                                              'type="continuous"')
    urdf = tmp_path / "planar3_continuous.urdf"
    urdf.write_text(text)
    robot = kdgc.Robot.from_urdf(urdf, tip_frame="tip", task="xy", name="planar3c")
    robot.q0 = robot.configuration(kdgc.load_robot("planar3").q0)
    assert robot.nq == 6 and robot.nv == 3
    ctrl = _free_controller(robot, [0.05, 0.1])
    a = kdgc.simulate(robot, ctrl, None, duration=0.3)
    b = kdgc.simulate(robot, ctrl, None, duration=0.3, engine="mujoco")
    assert np.abs(a.q - b.q).max() <= 1e-6 and np.abs(a.v - b.v).max() <= 1e-5


def test_links_inside_the_surface_at_the_start_are_refused(panda_position):
    """kdgc's table is an unbounded plane: with collisions="all" the Panda's lower links
    start inside it, which MuJoCo would blow apart; the engine says so, naming them."""
    from kdgc.experiments.validation import table_setup

    robot = panda_position  # kdgc.load_robot("panda", task="position")
    ctrl, contact, q0, _ = table_setup(robot, "hybrid")
    with pytest.raises(kdgc.ConfigurationError, match="panda_link1") as info:
        kdgc.simulate(robot, ctrl, contact, q0=q0, duration=0.01,
                      engine=MuJoCo(collisions="all"))
    assert "collisions='tip'" in str(info.value)


def test_collisions_all_needs_link_geometry(tmp_path):
    urdf = tmp_path / "cartesian.urdf"
    urdf.write_text(CARTESIAN.format(mass=2.5))
    robot = kdgc.Robot.from_urdf(urdf, tip_frame="tip", task="position")
    table = kdgc.Plane([0.0, 0.0, -1.0], [0.0, 0.0, -1.0])
    with pytest.raises(kdgc.ConfigurationError, match="needs the links' geometry"):
        build_spec(robot, [table], collisions="all")


def test_timestep_option_sets_the_mujoco_steps():
    """MuJoCo(timestep=...) is MuJoCo's step (a whole number per control period); a
    coarser step changes the trajectory, one that does not divide dt is refused."""
    robot = kdgc.load_robot("planar3")
    ctrl = _free_controller(robot, [0.05, 0.1])
    fine = kdgc.simulate(robot, ctrl, None, duration=0.2, engine=MuJoCo(integrator="Euler"))
    coarse = kdgc.simulate(robot, ctrl, None, duration=0.2,
                           engine=MuJoCo(integrator="Euler", timestep=5e-4))
    assert coarse.meta["timestep"] == 5e-4
    assert np.abs(fine.q - coarse.q).max() > 1e-6
    with pytest.raises(kdgc.ConfigurationError, match="does not divide"):
        kdgc.simulate(robot, ctrl, None, duration=0.01, engine=MuJoCo(timestep=3e-4))


@pytest.mark.parametrize("kind", ["sphere", "cylinder"])
def test_curved_surfaces_press_alike_on_both_engines(panda_position, kind):
    """The Panda presses 10 -> 30 N on a ball and on a cylinder (radius 0.25 m, touching
    the tip at q0 from below; their MuJoCo geoms grown by the tip sphere's radius): tip
    path and force agree with kdgc's engine."""
    robot = panda_position  # kdgc.load_robot("panda", task="position")
    p = robot.compute(robot.q0, np.zeros(7)).p
    down = np.array([0.0, 0.0, -1.0])
    surface = (kdgc.Sphere(p + 0.25 * down, 0.25) if kind == "sphere"
               else kdgc.Cylinder(p + 0.25 * down, [1.0, 0.0, 0.0], 0.25))
    ctrl = kdgc.HybridController(robot, surface, position=kdgc.ConstantReference(p),
                                 force=kdgc.LSPB([10.0], [30.0], 0.3, 0.1),
                                 null=kdgc.Manipulability(10.0))
    contact = kdgc.SpringDamperContact(surface, 1e5, 100.0)
    a = kdgc.simulate(robot, ctrl, contact, duration=0.5)
    b = kdgc.simulate(robot, ctrl, contact, duration=0.5, engine="mujoco")
    assert np.linalg.norm(a.f[-1]) == pytest.approx(30.0, abs=0.05)
    assert np.abs(a.p - b.p).max() < 1e-5
    assert np.abs(a.f - b.f).max() < 0.5
    assert np.linalg.norm(b.f[-1]) == pytest.approx(30.0, abs=0.05)


def test_nested_intersection_and_massless_links_build(panda_position, tmp_path):
    """A corner given as Intersection(Intersection(a, b), c) is three geoms; an
    intermediate link without <inertial> still builds (a negligible mass)."""
    robot = panda_position  # kdgc.load_robot("panda", task="position")
    p = robot.compute(robot.q0, np.zeros(7)).p
    a, b, c = (kdgc.Plane(p + 0.1 * e, e) for e in np.eye(3))
    spec, parts = build_spec(robot, [kdgc.Intersection(kdgc.Intersection(a, b), c)])
    compile_model(spec, parts)
    assert len(parts.surface_names) == 3
    wrist = CARTESIAN.format(mass=1.0).replace(
        '<link name="ly"><inertial><mass value="1.0"/>\n'
        '    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>'
        '</link>', '<link name="ly"/>')
    assert '<link name="ly"/>' in wrist
    urdf = tmp_path / "wrist.urdf"
    urdf.write_text(wrist)
    robot = kdgc.Robot.from_urdf(urdf, tip_frame="tip", task="position")
    spec, parts = build_spec(robot)
    check_dynamics(robot, compile_model(spec, parts), parts)


# ------------------------------------------------------------------ issue 23: its options
def test_a_timestep_mujoco_cannot_step_is_refused_by_name():
    """MuJoCo(timestep=1e-15) raised mj_step's raw TypeError (1e12 steps per period);
    it is now a ConfigurationError naming the timestep and the bound."""
    from kdgc.simulation.engines.mujoco_plant import MAX_STEPS_PER_PERIOD

    robot = kdgc.load_robot("planar3", load_visuals=False)
    hold = kdgc.ConstantReference(robot.compute(robot.q0, np.zeros(3)).p)
    ctrl = kdgc.HybridController(robot, None, position=hold, diagnostics=False)
    with pytest.raises(kdgc.ConfigurationError, match=r"timestep 1e-15 s makes 1e\+12"):
        kdgc.simulate(robot, ctrl, None, duration=0.002, engine=MuJoCo(timestep=1e-15))
    ok = kdgc.simulate(robot, ctrl, None, duration=0.002,
                       engine=MuJoCo(timestep=1e-3 / MAX_STEPS_PER_PERIOD * 1e3))
    assert ok.meta["complete"]


@pytest.mark.parametrize("arg", ["timestep", "tip_radius", "impedance", "friction_damping"])
def test_mujoco_options_refuse_a_bool(arg):
    """MuJoCo(tip_radius=True) was a 1 m tip ball, timestep=True a 1 s step."""
    with pytest.raises(kdgc.ConfigurationError, match=f"'{arg}' must be a number.*bool"):
        MuJoCo(**{arg: True})
