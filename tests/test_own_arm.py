"""A new user's own arm: ``locked_joints="auto"``, a start pose from ``kdgc.ik`` within the
joint limits, ``kdgc view PATH.urdf`` and the README's "Bring your own arm" recipe."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import numpy as np
import pytest

import kdgc
from kdgc import cli
from kdgc.ik import solve_position
from kdgc.registry import example_robot_data_share

ROOT = Path(__file__).resolve().parents[1]
BOX = '<visual><geometry><box size="0.02 0.02 0.02"/></geometry></visual>'


def _link(name: str, mass: float = 1.0) -> str:
    return (f'  <link name="{name}">{BOX}<inertial><origin xyz="0.1 0 0"/>'
            f'<mass value="{mass}"/><inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" '
            'ixz="0" iyz="0"/></inertial></link>\n')


def _joint(name: str, parent: str, child: str, kind: str = "revolute", axis: str = "0 0 1",
           lower: float = -3.0, upper: float = 3.0, xyz: str = "0.2 0 0", extra: str = "") -> str:
    return (f'  <joint name="{name}" type="{kind}"><parent link="{parent}"/>'
            f'<child link="{child}"/><origin xyz="{xyz}"/><axis xyz="{axis}"/>'
            f'<limit lower="{lower}" upper="{upper}" effort="10" velocity="2"/>{extra}'
            '</joint>\n')


@pytest.fixture(scope="module")
def branched(tmp_path_factory) -> Path:
    """A 3-joint arm ending in frame "tip", with a head on the base and a two-finger
    gripper on the last link; the fingers' limits exclude 0, the second finger mimics
    the first."""
    text = ['<?xml version="1.0"?>\n<robot name="branched">\n  <link name="base"/>\n']
    parent = "base"
    for i in range(3):
        text += [_joint(f"j{i}", parent, f"l{i}", xyz="0 0 0" if i == 0 else "0.2 0 0"),
                 _link(f"l{i}")]
        parent = f"l{i}"
    text += [_joint("head", "base", "head_link", xyz="0 0 0.3", lower=-1.0, upper=1.0),
             _link("head_link", 0.5),
             _joint("finger_a", "l2", "finger_a_link", kind="prismatic", axis="0 1 0",
                    lower=0.01, upper=0.02), _link("finger_a_link", 0.05),
             _joint("finger_b", "l2", "finger_b_link", kind="prismatic", axis="0 1 0",
                    lower=-0.02, upper=-0.01, extra='<mimic joint="finger_a" multiplier="-1"/>'),
             _link("finger_b_link", 0.05),
             '  <joint name="tip_joint" type="fixed"><parent link="l2"/><child link="tip"/>'
             '<origin xyz="0.2 0 0"/></joint>\n  <link name="tip"/>\n</robot>\n']
    path = tmp_path_factory.mktemp("branched") / "branched.urdf"
    path.write_text("".join(text))
    return path


@pytest.fixture(scope="module")
def baxter_urdf() -> Path:
    return (example_robot_data_share() / "example-robot-data" / "robots" / "baxter_description"
            / "urdf" / "baxter.urdf")


BAXTER_OTHERS = ["head_pan", "l_gripper_l_finger_joint", "l_gripper_r_finger_joint",
                 "right_s0", "right_s1", "right_e0", "right_e1", "right_w0", "right_w1",
                 "right_w2", "r_gripper_l_finger_joint", "r_gripper_r_finger_joint"]


# ------------------------------------------------------------------ locked_joints="auto"
def test_auto_locks_the_joints_that_do_not_move_the_tip(branched):
    robot = kdgc.Robot.from_urdf(branched, tip_frame="tip", locked_joints="auto")
    assert robot.joint_names == ["j0", "j1", "j2"]
    # the head at its neutral 0; each finger at the limit nearest 0 (0 is outside them),
    # the mimic finger locked too (it would be refused unlocked)
    assert robot.locked_joints == {"head": 0.0, "finger_a": 0.01, "finger_b": -0.01}
    # the fingers' mass is carried where the locks hold them: the same M as locking
    # them by hand at those positions
    by_hand = kdgc.Robot.from_urdf(branched, tip_frame="tip", locked_joints={
        "head": None, "finger_a": 0.01, "finger_b": -0.01})
    q = np.array([0.3, -0.7, 1.1])
    a, b = robot.compute(q, np.ones(3)), by_hand.compute(q, np.ones(3))
    np.testing.assert_array_equal(a.M, b.M)
    np.testing.assert_array_equal(a.h, b.h)
    assert by_hand.locked_joints == robot.locked_joints


def test_auto_keeps_a_finger_free_when_the_tip_is_on_it(branched):
    robot = kdgc.Robot.from_urdf(branched, tip_frame="finger_a_link", locked_joints="auto")
    assert robot.joint_names == ["j0", "j1", "j2", "finger_a"]
    assert set(robot.locked_joints) == {"head", "finger_b"}


def test_auto_with_a_bad_tip_frame_names_the_frames(branched):
    with pytest.raises(kdgc.UnknownFrameError, match="unknown frame 'nope'.*tip"):
        kdgc.Robot.from_urdf(branched, tip_frame="nope", locked_joints="auto")
    with pytest.raises(kdgc.ConfigurationError, match="tip_frame must be the name"):
        kdgc.Robot.from_urdf(branched, tip_frame=3, locked_joints="auto")


def test_locked_joints_are_reported_by_the_robot(branched):
    robot = kdgc.Robot.from_urdf(branched, tip_frame="tip",
                                 locked_joints={"head": 0.5, "finger_a": 0.015, "finger_b": None})
    assert robot.locked_joints == {"head": 0.5, "finger_a": 0.015, "finger_b": 0.0}
    assert "locked=3" in repr(robot) and len(repr(robot).splitlines()) == 2
    assert robot.with_task("xy").locked_joints == robot.locked_joints
    plain = kdgc.Robot.from_urdf(branched, tip_frame="tip", locked_joints=["finger_b"])
    assert plain.locked_joints == {"finger_b": 0.0}
    assert kdgc.load_robot("planar3").locked_joints == {}
    assert "locked" not in repr(kdgc.load_robot("planar3"))


def test_auto_on_the_panda_locks_the_registry_fingers():
    share = example_robot_data_share()
    urdf = share / "example-robot-data/robots/panda_description/urdf/panda.urdf"
    robot = kdgc.Robot.from_urdf(urdf, tip_frame="panda_hand_tcp", locked_joints="auto",
                                 load_visuals=False)
    ref = kdgc.load_robot("panda", load_visuals=False)
    assert robot.locked_joints == {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}
    assert robot.joint_names == ref.joint_names
    np.testing.assert_array_equal(robot.compute(ref.q0, np.zeros(7)).M,
                                  ref.compute(ref.q0, np.zeros(7)).M)
    # and through the registry: the same locks, the registry's start pose kept
    auto = kdgc.load_robot("panda", locked_joints="auto", load_visuals=False)
    assert auto.locked_joints == robot.locked_joints
    np.testing.assert_array_equal(auto.q0, ref.q0)


def test_auto_on_baxter_locks_the_head_the_fingers_and_the_other_arm(baxter_urdf):
    robot = kdgc.Robot.from_urdf(baxter_urdf, tip_frame="left_gripper", locked_joints="auto",
                                 load_visuals=False)
    assert robot.joint_names == ["left_s0", "left_s1", "left_e0", "left_e1", "left_w0",
                                 "left_w1", "left_w2"]
    assert list(robot.locked_joints) == BAXTER_OTHERS
    assert set(robot.locked_joints.values()) == {0.0}
    by_hand = kdgc.Robot.from_urdf(baxter_urdf, tip_frame="left_gripper",
                                   locked_joints=BAXTER_OTHERS, load_visuals=False)
    q = np.array([0.1, 0.5, -0.2, 1.5, 0.1, 0.5, 0.3])
    a, b = robot.compute(q, np.zeros(7)), by_hand.compute(q, np.zeros(7))
    np.testing.assert_array_equal(a.M, b.M)
    np.testing.assert_array_equal(a.J, b.J)
    right = kdgc.Robot.from_urdf(baxter_urdf, tip_frame="right_gripper",
                                 locked_joints="auto", load_visuals=False)
    assert right.joint_names == [j.replace("left", "right") for j in robot.joint_names]


# ------------------------------------------------------------------ kdgc.ik start pose
def test_ik_refuses_a_start_pose_outside_the_joint_limits(baxter_urdf):
    robot = kdgc.Robot.from_urdf(baxter_urdf, tip_frame="left_gripper", locked_joints="auto",
                                 load_visuals=False)
    target = [0.3, 0.2, -0.4]
    # from the stretched neutral pose Newton's steps wind the joints by several turns
    with pytest.raises(kdgc.KdgcError, match=r"outside the joint limits.*left_s1.*q_init"):
        solve_position(robot, target)
    wound = solve_position(robot, target, within_limits=False)
    assert np.abs(wound).max() > 2 * np.pi
    q = solve_position(robot, target, q_init=robot.configuration([0, 0.5, 0, 1.5, 0, 0.5, 0]))
    lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    assert np.all((lo <= q) & (q <= hi))
    np.testing.assert_allclose(robot.compute(q, np.zeros(7)).p, target, atol=1e-12)


# ------------------------------------------------------------------ kdgc view PATH.urdf
def test_view_takes_a_urdf_path(branched, tmp_path, capsys):
    page = tmp_path / "arm.html"
    assert cli.main(["view", str(branched), "--tip", "tip", "--html", str(page),
                     "--no-wait"]) == 0
    out = capsys.readouterr().out
    assert page.stat().st_size > 10_000 and "no server needed" in out
    assert "3 joints (j0, j1, j2), tip frame 'tip'" in out
    assert "locked 3 joints that do not move the tip: head, finger_a, finger_b" in out


def test_view_of_a_urdf_without_tip_picks_and_names_the_chain_end(branched, tmp_path, capsys):
    page = tmp_path / "arm.html"
    assert cli.main(["view", str(branched), "--html", str(page), "--no-wait",
                     "--lock", "finger_b"]) == 0
    out = capsys.readouterr().out
    # the fingers hang one joint below the last link: the longest chains end there
    assert re.search(r"tip frame 'finger_a_link' \(the end of the longest chain, 4 joints; "
                     r"choose another with --tip FRAME; other chain ends: .*tip \(3 joints\)", out)
    assert "locked 1 joints that were given with --lock: finger_b" in out
    assert page.is_file()


def test_view_of_an_unknown_name_says_what_it_takes(capsys):
    assert cli.main(["view", "nosuchrobot", "--no-wait"]) == 2
    err = capsys.readouterr().err
    assert "not a registry robot" in err and "panda" in err and ".urdf" in err
    assert cli.main(["view", "/no/such/arm.urdf", "--no-wait"]) == 2
    assert "arm.urdf" in capsys.readouterr().err


def test_view_of_a_registry_robot_takes_the_lock_option(tmp_path, capsys):
    page = tmp_path / "panda.html"
    assert cli.main(["view", "panda", "--lock", "auto", "--html", str(page), "--no-wait"]) == 0
    assert page.is_file()


# ------------------------------------------------------------------ README recipe
def _own_arm_block() -> tuple[str, str, str]:
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("\n### Bring your own arm\n"):]
    section = section[:section.index("\n## ", 1)]
    code, shown = re.findall(r"```python\n(.*?)```\s*```\n(.*?)```", section, flags=re.S)[0]
    return section, code, shown


def test_readme_names_where_example_robot_data_is():
    section, code, _ = _own_arm_block()
    assert "kdgc.registry.example_robot_data_share()" in section
    assert 'locked_joints="auto"' in code and "solve_position" in code
    assert "kdgc view PATH.urdf" in section
    assert "LSPB(start=[0.0]" in code  # the force ramps from zero (no start-up step)


@pytest.mark.slow
def test_readme_own_arm_recipe_prints_what_it_shows():
    _, code, shown = _own_arm_block()
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "README.md", "exec"), {})
    assert out.getvalue() == shown
    lines = shown.splitlines()
    assert lines[1].startswith("12 locked: head_pan") and "right_w2" in lines[1]
    ratio = float(re.search(r"limit (\d+\.\d+)", lines[-1]).group(1))
    assert "report ok: True" in lines[-1] and ratio < 1.0


@pytest.mark.parametrize("flag", ["yes", 1, None])
def test_ik_within_limits_must_be_a_bool(flag):
    robot = kdgc.load_robot("planar3", load_visuals=False)
    with pytest.raises(kdgc.ConfigurationError, match="within_limits must be True"):
        solve_position(robot, [0.4, -0.4], within_limits=flag)
