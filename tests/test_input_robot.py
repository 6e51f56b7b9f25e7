"""Bad robot input (Robot, Robot.from_urdf, load_robot): every case
raises a KdgcError that says how to fix it, or is accepted and gives the right
answer (never a Boost/Pinocchio/Python error, nor a silently wrong model).

The robots are small planar chains written to ``tmp_path``: each link is 1 m long
and turns about z, the tip sits at the end of the last link.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import kdgc
from kdgc.registry import ROBOTS, example_robot_data_share

INERTIAL = ('<inertial><origin xyz="0.5 0 0"/><mass value="{mass}"/>'
            '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="{izz}"/></inertial>')


def chain(types=("revolute",) * 3, masses=(1.0, 1.0, 1.0), axes=("0 0 1",) * 3,
          izz=0.1, mimic: dict | None = None) -> str:
    """A planar chain base - j1 - l1 - j2 - l2 - ... - tip (fixed); ``masses[i] = None``
    leaves link i + 1 without <inertial>; ``mimic`` maps joint -> mimicked joint."""
    links, joints, parent = ['  <link name="base"/>'], [], "base"
    for i, (kind, mass, axis) in enumerate(zip(types, masses, axes, strict=True), 1):
        inertial = "" if mass is None else INERTIAL.format(mass=mass, izz=izz)
        links.append(f'  <link name="l{i}">{inertial}</link>')
        limit = ('<limit effort="10" velocity="1"/>' if kind == "continuous" else
                 '<limit lower="-3" upper="3" effort="10" velocity="1"/>')
        origin = '<origin xyz="1 0 0"/>' if i > 1 else ""
        tag = "" if not mimic or f"j{i}" not in mimic else (
            f'<mimic joint="{mimic[f"j{i}"]}" multiplier="1" offset="0"/>')
        joints.append(f'  <joint name="j{i}" type="{kind}"><parent link="{parent}"/>'
                      f'<child link="l{i}"/>{origin}<axis xyz="{axis}"/>{limit}{tag}</joint>')
        parent = f"l{i}"
    links.append('  <link name="tip"/>')
    joints.append(f'  <joint name="tip_joint" type="fixed"><parent link="{parent}"/>'
                  '<child link="tip"/><origin xyz="1 0 0"/></joint>')
    return '<?xml version="1.0"?>\n<robot name="chain">\n' + "\n".join(links + joints) + (
        "\n</robot>\n")


def write(tmp_path, text, name="chain.urdf"):
    path = tmp_path / name
    path.write_text(text)
    return path


def load(path, **kw):
    kw.setdefault("task", "xy")
    kw.setdefault("load_visuals", False)
    return kdgc.Robot.from_urdf(path, tip_frame=kw.pop("tip_frame", "tip"), **kw)


def raises(cls, fn, *args, **kwargs):
    """Call fn, expect ``cls`` (a KdgcError), return (error, message)."""
    with pytest.raises(cls) as exc:
        fn(*args, **kwargs)
    assert isinstance(exc.value, kdgc.KdgcError), type(exc.value)
    return exc.value, str(exc.value)


def planar_tip(angles) -> np.ndarray:
    """Tip (x, y) [m] of the chain with unit links at joint angles θ."""
    phi = np.cumsum(angles)
    return np.array([np.cos(phi).sum(), np.sin(phi).sum()])


@pytest.fixture
def continuous(tmp_path):
    """Chain with continuous j1 and j3: nq = 5, n = 3."""
    return load(write(tmp_path, chain(types=("continuous", "revolute", "continuous"))))


# ------------------------------------------------- 1. continuous joints
def test_continuous_joint_non_unit_pair_is_refused(continuous):
    q = continuous.configuration([0.3, -0.4, 0.5])
    err, msg = raises(kdgc.errors.UnnormalizedConfiguration, continuous.compute, 3 * q,
                      np.zeros(3))
    assert isinstance(err, kdgc.ConfigurationError)
    assert set(err.joints) == {"j1", "j3"} and err.joints["j1"] == pytest.approx(9.0)
    assert "(cos θ, sin θ)" in msg and "robot.configuration(θ)" in msg
    assert "robot.integrate(robot.neutral, θ)" in msg


def test_continuous_joint_zero_configuration_is_refused(continuous):
    _, msg = raises(kdgc.errors.UnnormalizedConfiguration, continuous.check_state,
                    np.zeros(continuous.nq), np.zeros(3))
    assert "'j1'" in msg and "'j3'" in msg and "squared norm 0" in msg


def test_continuous_joint_pair_tolerance(continuous):
    q = continuous.configuration([0.3, -0.4, 0.5])
    q[:2] *= 1 + 1e-8  # rounding: accepted
    continuous.compute(q, np.zeros(3))
    q[:2] *= 1 + 1e-5  # not a rounding error
    raises(kdgc.errors.UnnormalizedConfiguration, continuous.compute, q, np.zeros(3))


@pytest.mark.parametrize("call", [
    lambda r, q: r.tip_placement(q),
    lambda r, q: r.potential_energy(q),
    lambda r, q: r.kinetic_energy(q, np.zeros(3)),
    lambda r, q: r.forward_dynamics(q, np.zeros(3), np.zeros(3)),
    lambda r, q: r.integrate(q, np.zeros(3)),
    lambda r, q: r.difference(r.q0, q),
])
def test_every_robot_method_refuses_non_unit_pairs(continuous, call):
    raises(kdgc.errors.UnnormalizedConfiguration, call, continuous, 2 * continuous.q0)


def test_configuration_from_angles_gives_the_right_tip(continuous):
    angles = np.array([0.3, -0.4, 0.5])
    q = continuous.configuration(angles)
    assert q.shape == (5,)
    np.testing.assert_allclose(q[[0, 1]], [np.cos(0.3), np.sin(0.3)])
    np.testing.assert_allclose(q[2], -0.4)
    np.testing.assert_allclose(q, continuous.integrate(continuous.neutral, angles))
    np.testing.assert_allclose(continuous.difference(continuous.neutral, q), angles)
    np.testing.assert_allclose(continuous.compute(q, np.zeros(3)).p, planar_tip(angles),
                               atol=1e-12)
    assert "[rad]" in kdgc.Robot.configuration.__doc__
    assert "integrate(robot.neutral" in kdgc.Robot.configuration.__doc__


@pytest.mark.parametrize("call", [
    lambda r, a: r.compute(a, np.zeros(3)),
    lambda r, a: r.check_state(a, np.zeros(3)),
    lambda r, a: r.tip_placement(a),
])
def test_joint_angles_instead_of_a_configuration_get_a_hint(continuous, call):
    err, msg = raises(kdgc.ShapeError, call, continuous, [0.3, -0.4, 0.5])
    assert err.expected == (5,) and err.got == (3,)
    assert "robot.configuration(θ)" in msg
    assert "j1: cos θ, sin θ; j2: θ; j3: cos θ, sin θ" in msg


def test_joint_angles_as_q0_get_a_hint(tmp_path):
    path = write(tmp_path, chain(types=("continuous", "revolute", "continuous")))
    err, msg = raises(kdgc.ShapeError, load, path, q0=[0.3, -0.4, 0.5])
    assert err.name == "q0" and err.expected == (5,)
    assert "robot.q0 = robot.configuration(θ)" in msg
    raises(kdgc.errors.UnnormalizedConfiguration, load, path, q0=np.zeros(5))


def test_joint_angles_in_a_controller_get_a_hint(continuous):
    """The controllers' checked path calls robot.check_state(q, v)."""
    wall = kdgc.Plane([2.5, 0.0], [1.0, 0.0])
    ctrl = kdgc.HybridController(
        continuous, wall, position=kdgc.ConstantReference([2.5, 0.5]),
        force=kdgc.ConstantReference([1.0]), null=kdgc.Manipulability(1.0))
    _, msg = raises(kdgc.ShapeError, ctrl, 0.0, np.array([0.3, -0.4, 0.5]), np.zeros(3),
                    np.zeros(2))
    assert "robot.configuration(θ)" in msg


def test_kinova_continuous_joints(kinova):
    assert (kinova.nq, kinova.nv) == (9, 6)
    raises(kdgc.errors.UnnormalizedConfiguration, kinova.compute, 3 * kinova.q0, np.zeros(6))
    angles = np.linspace(-0.5, 0.5, 6)
    s = kinova.compute(kinova.configuration(angles), np.zeros(6))
    assert np.all(np.isfinite(s.p))


# ------------------------------------------------------- 2. mimic joints
def test_mimic_joint_is_refused_naming_it(tmp_path):
    path = write(tmp_path, chain(mimic={"j3": "j1"}))
    err, msg = raises(kdgc.URDFError, load, path)
    assert "'j3'" in msg and "mimic" in msg
    assert "locked_joints=['j3']" in msg and "remove the <mimic> tag" in msg


def test_locked_mimic_joint_loads(tmp_path):
    robot = load(write(tmp_path, chain(mimic={"j3": "j1"})), locked_joints=["j3"])
    assert robot.nv == 2 and robot.joint_names == ["j1", "j2"]


@pytest.mark.parametrize("locked", [(), ("j3",)])
def test_mimic_of_a_missing_joint_is_a_urdf_error(tmp_path, locked):
    path = write(tmp_path, chain(mimic={"j3": "ghost"}))
    _, msg = raises(kdgc.URDFError, load, path, locked_joints=locked)
    assert "'j3'" in msg and "'ghost'" in msg and "not defined" in msg


def test_panda_mimic_finger_must_stay_locked():
    _, msg = raises(kdgc.URDFError, kdgc.load_robot, "panda", locked_joints=["panda_joint7"],
                    load_visuals=False)
    assert "'panda_finger_joint2'" in msg and "locked_joints" in msg


# ----------------------------------------------------- 3. locked joints
def test_locked_joints_accepts_a_single_name(tmp_path):
    robot = load(write(tmp_path, chain()), locked_joints="j3")
    assert robot.joint_names == ["j1", "j2"]


@pytest.mark.parametrize("value", ["abc", "0.1", float("nan"), float("inf"), [0.1, 0.2],
                                   object()])
def test_locked_joint_position_must_be_a_finite_number(tmp_path, value):
    path = write(tmp_path, chain())
    _, msg = raises(kdgc.ConfigurationError, load, path, locked_joints={"j3": value})
    assert "'j3'" in msg and "finite number" in msg


@pytest.mark.parametrize("locked", [3, [3], {1: 0.0}])
def test_locked_joints_of_the_wrong_type(tmp_path, locked):
    path = write(tmp_path, chain())
    _, msg = raises(kdgc.ConfigurationError, load, path, locked_joints=locked)
    assert "joint name" in msg


def test_locked_joints_universe_or_unknown(tmp_path):
    path = write(tmp_path, chain())
    for name in ("universe", "j9"):
        err, _ = raises(kdgc.UnknownFrameError, load, path, locked_joints=[name])
        assert err.valid == ["j1", "j2", "j3"]


def test_locked_joint_positions_are_used(tmp_path):
    # a continuous joint is locked at its angle θ, i.e. (cos θ, sin θ), not (θ, 0)
    path = write(tmp_path, chain(types=("continuous", "revolute", "revolute")))
    robot = load(path, locked_joints={"j1": np.pi / 2})
    assert robot.joint_names == ["j2", "j3"]
    np.testing.assert_allclose(robot.compute([0.2, -0.1], np.zeros(2)).p,
                               planar_tip([np.pi / 2, 0.2, -0.1]), atol=1e-12)
    robot = load(path, locked_joints={"j3": 0.5})
    q = robot.configuration([0.3, 0.2])
    np.testing.assert_allclose(robot.compute(q, np.zeros(2)).p, planar_tip([0.3, 0.2, 0.5]),
                               atol=1e-12)


# -------------------------------------------------------- 4. load_robot
def test_load_robot_overrides_registry_arguments(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = kdgc.load_robot("panda", q0=np.zeros(7), tip_frame="panda_link7", name="arm",
                            package_dirs=[], load_visuals=False)
    assert r.tip_frame == "panda_link7" and r.name == "arm"
    np.testing.assert_array_equal(r.q0, np.zeros(7))
    r = kdgc.load_robot("planar3", package_dirs=[str(tmp_path)], load_visuals=False)
    assert r.package_dirs == (str(tmp_path),)
    with pytest.raises(kdgc.ConfigurationError, match="not directories"):
        kdgc.load_robot("planar3", package_dirs=["/nonexistent"], load_visuals=False)


def test_load_robot_locked_joints_override_keeps_the_start_angles():
    default = kdgc.load_robot("panda", load_visuals=False)
    r = kdgc.load_robot("panda", load_visuals=False, locked_joints=[
        "panda_finger_joint1", "panda_finger_joint2", "panda_joint7"])
    assert r.nv == 6 and "panda_joint7" not in r.joint_names
    np.testing.assert_allclose(r.q0, default.q0[:6])
    # joint 7 is held at its start angle: the tool is where it was
    np.testing.assert_allclose(r.tip_placement(r.q0).homogeneous,
                               default.tip_placement(default.q0).homogeneous, atol=1e-12)


@pytest.mark.parametrize("kw", [{"path": "arm.urdf"}, {"tip": "tool0"}, {"gravity_": 0}])
def test_load_robot_unknown_keyword(kw):
    _, msg = raises(kdgc.ConfigurationError, kdgc.load_robot, "planar3", **kw)
    assert repr(next(iter(kw))) in msg and "tip_frame" in msg and "locked_joints" in msg


def test_load_robot_path_keyword_points_to_from_urdf():
    _, msg = raises(kdgc.ConfigurationError, kdgc.load_robot, "planar3", path="arm.urdf")
    assert "Robot.from_urdf" in msg


@pytest.mark.parametrize("name", [["panda"], ("panda",), None, 3, b"panda"])
def test_load_robot_name_not_a_string(name):
    _, msg = raises(kdgc.ConfigurationError, kdgc.load_robot, name)
    for robot in ROBOTS:
        assert robot in msg


def test_load_robot_name_as_keyword_still_works():
    assert kdgc.load_robot(name="planar3", load_visuals=False).name == "planar3"


# ------------------------------------------ 5. raw exceptions on bad types
@pytest.mark.parametrize("tip", [None, 3, b"tip", ["tip"]])
def test_tip_frame_not_a_string(tmp_path, tip):
    _, msg = raises(kdgc.ConfigurationError, load, write(tmp_path, chain()), tip_frame=tip)
    assert "tip_frame must be the name" in msg and "tip" in msg and "l3" in msg


@pytest.mark.parametrize("path", [None, 3, 2.5, ["a.urdf"]])
def test_urdf_path_of_the_wrong_type(path):
    _, msg = raises(kdgc.URDFError, kdgc.Robot.from_urdf, path, tip_frame="tip")
    assert "str or pathlib.Path" in msg


def test_urdf_path_as_bytes_loads(tmp_path):
    path = write(tmp_path, chain())
    assert load(bytes(path)).nv == 3


@pytest.mark.parametrize("task", [["xy"], None, 2])
def test_task_not_a_string(tmp_path, task):
    _, msg = raises(kdgc.ConfigurationError, load, write(tmp_path, chain()), task=task)
    assert "valid tasks are: xy, position, pose" in msg


def test_package_dirs_as_one_string_and_wrong_type(tmp_path):
    path = write(tmp_path, chain())
    assert load(path, package_dirs=str(tmp_path)).package_dirs == (str(tmp_path),)
    raises(kdgc.ConfigurationError, load, path, package_dirs=3)


# ------------------------------------------------------ 6. bad inertias
def test_link_without_inertia_is_refused(tmp_path):
    path = write(tmp_path, chain(masses=(1.0, 1.0, None)))
    _, msg = raises(kdgc.URDFError, load, path)
    assert "'j3'" in msg and "'l3'" in msg and "locked_joints=['j3']" in msg
    assert load(path, locked_joints="j3").nv == 2  # the fix it suggests works


def test_negative_mass_is_refused(tmp_path):
    _, msg = raises(kdgc.URDFError, load, write(tmp_path, chain(masses=(1.0, -1.0, 1.0))))
    assert "'l2'" in msg and "mass" in msg


def test_nan_mass_is_refused(tmp_path):
    _, msg = raises(kdgc.URDFError, load, write(tmp_path, chain(masses=(1.0, "nan", 1.0))))
    assert "'l2'" in msg


def test_zero_joint_axis_is_refused(tmp_path):
    path = write(tmp_path, chain(axes=("0 0 1", "0 0 0", "0 0 1")))
    _, msg = raises(kdgc.URDFError, load, path)
    assert "'j2'" in msg and "axis" in msg


def test_mass_on_the_joint_axis_only_is_refused(tmp_path):
    """Mass but no inertia about the axis of the last joint: M is singular."""
    text = chain(izz=0.0).replace('<origin xyz="0.5 0 0"/><mass value="1.0"/>',
                                  '<origin xyz="0 0 0"/><mass value="1.0"/>')
    text = text.replace('iyy="0.1"', 'iyy="0.0"').replace('ixx="0.01"', 'ixx="0.0"')
    _, msg = raises(kdgc.URDFError, load, write(tmp_path, text))
    assert "not positive definite" in msg and "<inertial>" in msg


def test_shipped_robots_still_load(kinova):
    for name in ROBOTS:
        kdgc.load_robot(name, load_visuals=False)
    share = example_robot_data_share()
    ur5 = kdgc.Robot.from_urdf(
        share / "example-robot-data/robots/ur_description/urdf/ur5_robot.urdf",
        tip_frame="tool0", task="position", load_visuals=False,
        q0=[0.0, -0.5, 0.6, -1.2, -1.57, 0.0])
    assert ur5.nv == 6 and kinova.nv == 6


# ------------------------------------------------ 7. tip on the fixed base
@pytest.mark.parametrize("tip", ["universe", "base"])
def test_tip_frame_on_the_fixed_base(tmp_path, tip):
    _, msg = raises(kdgc.ConfigurationError, load, write(tmp_path, chain()), tip_frame=tip)
    assert f"'{tip}'" in msg and "fixed base" in msg
    assert "must move with the joints" in msg and "'tip'" in msg


def test_tip_frame_moved_by_too_few_joints(tmp_path):
    path = write(tmp_path, chain())
    _, msg = raises(kdgc.ConfigurationError, load, path, tip_frame="l1")
    assert "only 1 joint" in msg and "'tip'" in msg
    assert load(path, tip_frame="l2").tip_frame == "l2"  # two joints for two coordinates


def test_panda_tip_on_its_base():
    _, msg = raises(kdgc.ConfigurationError, kdgc.load_robot, "panda",
                    tip_frame="panda_link0", load_visuals=False)
    assert "'panda_hand_tcp'" in msg or "'panda_link7'" in msg
