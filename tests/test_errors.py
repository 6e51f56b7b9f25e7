"""Every error kdgc raises: its class, its base class and what its message says."""

from __future__ import annotations

import re

import numpy as np
import pytest

import kdgc
from kdgc.errors import CheckFailed
from kdgc.registry import ROBOTS, robots_dir

PLANAR3_URDF = robots_dir() / "planar3" / "planar3.urdf"

ALL_ERRORS = [
    kdgc.URDFError,
    kdgc.UnknownFrameError,
    kdgc.ShapeError,
    kdgc.NonFiniteError,
    kdgc.SingularConfiguration,
    kdgc.ConfigurationError,
    kdgc.SurfaceMismatch,
    kdgc.SimulationDiverged,
    CheckFailed,
]

GOOD_JOINT = """
  <joint name="j1" type="revolute">
    <parent link="a"/><child link="b"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="10" velocity="1"/>
  </joint>"""


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def urdf(body: str) -> str:
    return f'<?xml version="1.0"?>\n<robot name="bad">\n{body}\n</robot>\n'


def raises(cls, fn, *args, **kwargs):
    """Call fn, expect ``cls``, check it is a KdgcError, return the message."""
    with pytest.raises(cls) as exc:
        fn(*args, **kwargs)
    assert isinstance(exc.value, kdgc.KdgcError)
    return exc.value, str(exc.value)


@pytest.mark.parametrize("cls", ALL_ERRORS, ids=lambda c: c.__name__)
def test_every_error_derives_from_kdgc_error(cls):
    assert issubclass(cls, kdgc.KdgcError)
    assert issubclass(kdgc.KdgcError, Exception)


def test_exported_error_classes_derive_from_kdgc_error():
    exported = [getattr(kdgc, n) for n in kdgc.__all__]
    errors = [c for c in exported if isinstance(c, type) and issubclass(c, BaseException)
              and not issubclass(c, Warning)]
    assert len(errors) >= 8
    assert all(issubclass(c, kdgc.KdgcError) for c in errors)
    warns = [c for c in exported if isinstance(c, type) and issubclass(c, Warning)]
    assert warns == [kdgc.KdgcWarning] and issubclass(kdgc.KdgcWarning, UserWarning)


# ------------------------------------------------------------------ URDF
def test_missing_urdf_names_the_file(tmp_path):
    path = tmp_path / "no_such_robot.urdf"
    err, msg = raises(kdgc.URDFError, kdgc.Robot.from_urdf, path, tip_frame="tip")
    assert str(path) in msg
    assert "does not exist" in msg
    assert err.path == str(path)


def test_directory_is_not_a_urdf(tmp_path):
    _, msg = raises(kdgc.URDFError, kdgc.Robot.from_urdf, tmp_path, tip_frame="tip")
    assert str(tmp_path) in msg and "directory" in msg


def test_malformed_xml_reports_line_and_column(tmp_path):
    path = write(tmp_path, "broken.urdf", urdf('<link name="a">\n  </lnk>'))
    err, msg = raises(kdgc.URDFError, kdgc.Robot.from_urdf, path, tip_frame="a")
    # line 1 is the declaration, line 2 <robot>, line 3 <link>, line 4 the bad tag
    assert re.search(r"line 4, column \d+", msg), msg
    assert "broken.urdf" in msg
    assert "XML" in msg


def test_not_a_robot(tmp_path):
    path = write(tmp_path, "scene.urdf", '<?xml version="1.0"?>\n<world name="w"/>\n')
    _, msg = raises(kdgc.URDFError, kdgc.Robot.from_urdf, path, tip_frame="a")
    assert "<robot>" in msg and "<world>" in msg


def test_revolute_joint_without_limit_is_rejected(tmp_path):
    body = """  <link name="a"/>
  <link name="b"/>
  <joint name="j1" type="revolute">
    <parent link="a"/><child link="b"/>
    <axis xyz="0 0 1"/>
  </joint>"""
    path = write(tmp_path, "nolimit.urdf", urdf(body))
    _, msg = raises(kdgc.URDFError, kdgc.Robot.from_urdf, path, tip_frame="b")
    assert "nolimit.urdf" in msg
    assert "<limit>" in msg


def test_joint_naming_an_undefined_link(tmp_path):
    body = '  <link name="a"/>\n  <link name="b"/>\n' + GOOD_JOINT.replace(
        '<child link="b"/>', '<child link="ghost"/>'
    )
    path = write(tmp_path, "ghost.urdf", urdf(body))
    _, msg = raises(kdgc.URDFError, kdgc.Robot.from_urdf, path, tip_frame="b")
    assert "'ghost'" in msg and "'j1'" in msg and "not defined" in msg


def test_a_valid_small_urdf_loads(tmp_path):
    """The bad files above differ from this good one only in the defect."""
    inertial = ('<inertial><origin xyz="0.5 0 0"/><mass value="1"/>'
                '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>')
    second = """
  <joint name="j2" type="revolute">
    <parent link="b"/><child link="c"/>
    <origin xyz="1 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="10" velocity="1"/>
  </joint>"""
    body = (f'  <link name="a"/>\n  <link name="b">{inertial}</link>\n'
            f'  <link name="c">{inertial}</link>' + GOOD_JOINT + second)
    path = write(tmp_path, "good.urdf", urdf(body))
    robot = kdgc.Robot.from_urdf(path, tip_frame="c", task="xy", load_visuals=False)
    assert (robot.nv, robot.task_dim, robot.redundancy) == (2, 2, 0)
    assert robot.joint_names == ["j1", "j2"]


# ---------------------------------------------------------------- frames
def test_unknown_tip_frame_lists_valid_frames():
    err, msg = raises(
        kdgc.UnknownFrameError, kdgc.Robot.from_urdf, PLANAR3_URDF, tip_frame="tool0", task="xy"
    )
    assert "'tool0'" in msg
    for frame in ("tip", "link3", "joint2", "base_link"):
        assert frame in err.valid
        assert frame in msg
    assert err.name == "tool0"


def test_unknown_locked_joint_lists_valid_joints():
    err, msg = raises(
        kdgc.UnknownFrameError, kdgc.Robot.from_urdf, PLANAR3_URDF, tip_frame="tip",
        task="xy", locked_joints=("elbow",),
    )
    assert "joint" in msg and "'elbow'" in msg
    assert err.valid == ["joint1", "joint2", "joint3"]
    assert "joint1, joint2, joint3" in msg


# ----------------------------------------------------------------- input
@pytest.mark.parametrize(
    "q, v, name, got",
    [
        (np.zeros(2), np.zeros(3), "q", (2,)),
        (np.zeros((3, 1)), np.zeros(3), "q", (3, 1)),
        (np.zeros(3), np.zeros(4), "v", (4,)),
        (np.zeros(3), 0.0, "v", ()),
    ],
)
def test_wrong_shape_names_the_expected_shape(planar3, q, v, name, got):
    err, msg = raises(kdgc.ShapeError, planar3.compute, q, v)
    assert isinstance(err, ValueError)  # also a ValueError for numpy-style callers
    assert err.name == name and err.expected == (3,) and err.got == got
    assert "expected shape (3,)" in msg and f"'{name}'" in msg


def test_wrong_shape_on_kinova_uses_nq_for_q_and_nv_for_v(kinova):
    _, msg = raises(kdgc.ShapeError, kinova.compute, np.zeros(6), np.zeros(6))
    assert "expected shape (9,)" in msg
    _, msg = raises(kdgc.ShapeError, kinova.compute, kinova.q0, np.zeros(9))
    assert "expected shape (6,)" in msg


def test_non_numeric_input_is_a_shape_error(planar3):
    raises(kdgc.ShapeError, planar3.compute, ["a", "b", "c"], np.zeros(3))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_q_is_rejected(planar3, bad):
    q = np.array([0.1, bad, 0.3])
    err, msg = raises(kdgc.NonFiniteError, planar3.compute, q, np.zeros(3))
    assert err.name == "q" and err.indices == [1]
    assert "NaN or inf" in msg and "'q'" in msg


def test_non_finite_v_is_rejected(planar3):
    err, _ = raises(kdgc.NonFiniteError, planar3.compute, planar3.q0, [0.0, 0.0, np.nan])
    assert err.name == "v" and err.indices == [2]


def test_non_finite_jacobian_is_rejected():
    raises(kdgc.NonFiniteError, kdgc.decompose, np.array([[1.0, np.nan, 0.0]]))


def test_wide_task_is_a_shape_error():
    raises(kdgc.ShapeError, kdgc.decompose, np.ones((3, 2)))


# -------------------------------------------------------------- singular
def test_singular_jacobian_reports_sigma_min(planar3):
    s = planar3.compute(np.zeros(3), np.zeros(3))
    err, msg = raises(kdgc.SingularConfiguration, kdgc.decompose, s)
    assert "singular" in msg and "sigma_min" in msg
    assert err.sigma_min < 1e-12 and err.sigma_max > 0.5
    assert err.what == "J"


def test_rank_deficient_matrix_is_singular():
    J = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0]])
    err, msg = raises(kdgc.SingularConfiguration, kdgc.decompose, J)
    assert err.sigma_min < 1e-12 * err.sigma_max
    assert "sigma_min" in msg


# -------------------------------------------------------------- registry
def test_unknown_robot_lists_valid_names():
    err, msg = raises(kdgc.ConfigurationError, kdgc.load_robot, "ur5e")
    assert "'ur5e'" in msg
    assert {"panda", "planar3", "xarm7"} <= set(ROBOTS)
    for name in ROBOTS:
        assert name in msg
    assert list(ROBOTS) == sorted(ROBOTS)


def test_unknown_task_kind_in_load_robot():
    _, msg = raises(kdgc.ConfigurationError, kdgc.load_robot, "panda", task="orientation")
    assert "'orientation'" in msg and "position" in msg and "pose" in msg


def test_task_the_robot_does_not_support():
    _, msg = raises(kdgc.ConfigurationError, kdgc.load_robot, "planar3", task="pose")
    assert "'pose'" in msg and "xy" in msg


def test_unknown_task_kind_in_from_urdf():
    _, msg = raises(
        kdgc.ConfigurationError, kdgc.Robot.from_urdf, PLANAR3_URDF, tip_frame="tip",
        task="joint", load_visuals=False,
    )
    assert "'joint'" in msg
    for task in ("xy", "position", "pose"):
        assert task in msg


def test_task_larger_than_the_robot():
    _, msg = raises(
        kdgc.ConfigurationError, kdgc.Robot.from_urdf, PLANAR3_URDF, tip_frame="tip",
        task="pose", load_visuals=False,
    )
    assert "6" in msg and "3 joints" in msg


def test_bad_gravity_shape():
    err, _ = raises(
        kdgc.ShapeError, kdgc.load_robot, "planar3", gravity=[0.0, -9.81], load_visuals=False
    )
    assert err.name == "gravity" and err.expected == (3,)


def test_two_root_links_named(tmp_path):
    path = tmp_path / "two_roots.urdf"
    path.write_text(
        "<robot name='x'><link name='a'/><link name='b'/><link name='c'/>"
        "<joint name='j' type='fixed'><parent link='a'/><child link='b'/></joint></robot>"
    )
    with pytest.raises(kdgc.URDFError, match=r"exactly one root link.*\['a', 'c'\]"):
        kdgc.Robot.from_urdf(path, tip_frame="b")


def test_a_valid_urdf_is_remembered_by_its_content_a_bad_one_never(tmp_path, monkeypatch):
    """kdgc.urdf's verdict cache: a URDF that passed every check is not handed to yourdfpy
    again (here made unimportable, as in a new process that has not imported it), in this
    process or another (the cache on disk: KDGC_CACHE_DIR); the same name with another
    content is validated again, and a file that only warns is warned of every time."""
    import sys
    import warnings

    from kdgc import urdf as U

    monkeypatch.setenv("KDGC_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(U, "_VALID", set())
    link = ('<link name="b"><inertial><mass value="1"/>'
            '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>')
    good = write(tmp_path, "arm.urdf", urdf('  <link name="a"/>\n  ' + link + GOOD_JOINT))
    assert U.validate_urdf(good) == good.resolve()
    assert len(list((tmp_path / "cache" / "urdf-valid").iterdir())) == 1
    monkeypatch.setattr(U, "_VALID", set())  # (another process: only the disk knows it)
    monkeypatch.setitem(sys.modules, "yourdfpy", None)  # (import yourdfpy: ImportError)
    assert U.validate_urdf(good) == good.resolve()
    # the same file, now with a joint that names a link it does not define: checked again
    good.write_text(urdf('  <link name="a"/>' + GOOD_JOINT))
    with pytest.raises(ImportError):  # (it reaches yourdfpy: no verdict for this content)
        U.validate_urdf(good)
    monkeypatch.delitem(sys.modules, "yourdfpy")
    _, msg = raises(kdgc.URDFError, U.validate_urdf, good)
    assert "'b'" in msg
    # an inertia with a negative eigenvalue loads with a warning, every time
    odd = write(tmp_path, "odd.urdf", urdf('  <link name="a"/>\n  ' + link.replace(
        'ixx="0.01" ixy="0"', 'ixx="0.01" ixy="0.05"') + GOOD_JOINT))
    for _ in range(2):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            U.validate_urdf(odd)
        assert any("negative" in str(w.message) for w in caught)
    assert len(list((tmp_path / "cache" / "urdf-valid").iterdir())) == 1
