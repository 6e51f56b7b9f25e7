"""SimulationResult (kdgc.simulation.result): save and load give back the run (every array,
the diagnostics, the meta), and what is not a saved run is refused with a KdgcError that
names the file and says what SimulationResult.load reads."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

import kdgc

WALL = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
DT = 1e-3


@pytest.fixture(scope="module")
def planar3():
    return kdgc.load_robot("planar3", load_visuals=False)


def raises(cls, fn, *args, **kwargs):
    """Call fn, expect ``cls`` (a KdgcError), return (error, message)."""
    with pytest.raises(cls) as exc:
        fn(*args, **kwargs)
    assert isinstance(exc.value, kdgc.KdgcError), type(exc.value)
    return exc.value, str(exc.value)


# ------------------------------------------------------------ save / load
def _assert_results_equal(a, b):
    for key in ("t", "q", "v", "tau", "p", "pdot", "f", "energy"):
        x, y = getattr(a, key), getattr(b, key)
        assert x.shape == y.shape and np.array_equal(x, y), key
    if a.R is None:
        assert b.R is None
    else:
        assert np.array_equal(a.R, b.R)
    assert a.diagnostics.keys() == b.diagnostics.keys()
    for key in a.diagnostics:
        assert np.array_equal(a.diagnostics[key], b.diagnostics[key]), key
    assert a.meta == b.meta
    assert a.dt == b.dt


def test_save_load_round_trip(planar3, tmp_path):
    """The paper's hybrid run on the wall, with diagnostics: every array, the diagnostics
    and the meta come back equal."""
    ctrl = kdgc.HybridController(planar3, WALL, gains=kdgc.HybridGains(),
                                 position=kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0),
                                 force=kdgc.LSPB([10.0, 0.0], [50.0, 0.0], 1.0, 0.2),
                                 null=kdgc.Manipulability(kappa=100.0), dt=DT)
    res = kdgc.simulate(planar3, ctrl, kdgc.SpringDamperContact(WALL, 1e5, 100.0),
                        duration=0.05)
    res.meta["note"] = "round trip"
    assert {"e_P", "f_F", "null_err", "qdot_null"} <= set(res.diagnostics)
    path = res.save(tmp_path / "sub" / "run.npz")
    assert path.exists()
    _assert_results_equal(res, kdgc.SimulationResult.load(path))
    assert res.dt == pytest.approx(DT)


def test_save_load_round_trip_pose(tmp_path):
    """A "pose" run: the tip rotations R come back too."""
    robot = kdgc.load_robot("panda", task="pose", load_visuals=False)
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    ref = kdgc.HoldOrientation(kdgc.Quintic(s0.p, s0.p + [0.0, 0.1, 0.0], 1.0), s0.R)
    ctrl = kdgc.HybridController(robot, None, position=ref, null=kdgc.Manipulability(10.0),
                                 dt=DT)
    res = kdgc.simulate(robot, ctrl, None, duration=0.01)
    assert res.R.shape == (11, 3, 3)
    path = res.save(str(tmp_path / "pose.npz"))
    _assert_results_equal(res, kdgc.SimulationResult.load(str(path)))


def test_loading_a_missing_result(tmp_path):
    with pytest.raises(kdgc.KdgcError, match="no simulation result"):
        kdgc.SimulationResult.load(tmp_path / "missing.npz")


# ------------------------------------------------------ what is not a saved run
def test_load_a_text_file(tmp_path):
    path = tmp_path / "notes.npz"
    path.write_text("not an archive")
    _, msg = raises(kdgc.KdgcError, kdgc.SimulationResult.load, path)
    assert str(path) in msg and "SimulationResult.save" in msg


def test_load_a_npy_file(tmp_path):
    path = tmp_path / "a.npy"
    np.save(path, np.zeros(3))
    _, msg = raises(kdgc.KdgcError, kdgc.SimulationResult.load, path)
    assert str(path) in msg and "SimulationResult.save" in msg


def test_load_a_foreign_npz(tmp_path):
    path = tmp_path / "other.npz"
    np.savez(path, x=np.zeros(3))
    _, msg = raises(kdgc.KdgcError, kdgc.SimulationResult.load, path)
    assert str(path) in msg and "missing" in msg


def test_load_a_directory(tmp_path):
    _, msg = raises(kdgc.KdgcError, kdgc.SimulationResult.load, tmp_path)
    assert str(tmp_path) in msg


def _saved(planar3, tmp_path):
    """A short run of a zero-torque controller, saved."""
    res = kdgc.simulate(planar3, lambda t, q, v, f: np.zeros(3), dt=DT, duration=0.005)
    return res.save(tmp_path / "run.npz")


@pytest.mark.parametrize("cut", [10, 0.5, -1])
def test_load_truncated_npz(planar3, tmp_path, cut):
    data = _saved(planar3, tmp_path).read_bytes()
    bad = tmp_path / "cut.npz"
    bad.write_bytes(data[:cut if isinstance(cut, int) else int(len(data) * cut)])
    with pytest.raises(zipfile.BadZipFile):  # what numpy raises, wrapped below
        np.load(bad)
    _, msg = raises(kdgc.KdgcError, kdgc.SimulationResult.load, bad)
    assert "SimulationResult.save" in msg


def test_load_npz_with_a_corrupt_member(planar3, tmp_path):
    path = _saved(planar3, tmp_path)
    data = bytearray(path.read_bytes())
    data[100:300] = bytes(200)  # inside the first compressed member
    path.write_bytes(bytes(data))
    _, msg = raises(kdgc.KdgcError, kdgc.SimulationResult.load, path)
    assert "damaged" in msg and "SimulationResult.save" in msg


def test_load_file_starting_like_a_zip(tmp_path):
    bad = tmp_path / "pk.npz"
    bad.write_bytes(b"PK\x03\x04garbage")
    raises(kdgc.KdgcError, kdgc.SimulationResult.load, bad)
