"""Validation beyond the paper: the Panda on a table, curved surfaces, another arm."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kdgc.cli import main
from kdgc.experiments.validation import (
    other_arm_table,
    panda_sphere,
    planar_arc,
)

pytestmark = pytest.mark.slow


def _window(res, lo, hi=np.inf):
    return (res.t >= lo - 1e-12) & (res.t <= hi + 1e-12)


@pytest.fixture(scope="module")
def panda_runs(experiment_run):
    """panda_table(task, law), each run simulated once for the session (the position
    hybrid run is also tests/test_viz_scene.py's)."""
    return lambda task, law: experiment_run("panda_table", task, law)


@pytest.fixture(params=["position", "pose"])
def panda_run(request, panda_runs):
    return panda_runs(request.param, "hybrid")


def test_panda_table_hybrid(panda_run):
    res = panda_run
    D = res.diagnostics
    r = 4 if res.meta["task"] == "position" else 1
    assert D["qdot_null"].shape[1] == r
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.tau))
    # in-plane position error after 0.05 s
    assert D["tangent_err"][_window(res, 0.05)].max() <= 3e-5
    fe = np.abs(D["f_F"][:, 0] - D["f_F_d"][:, 0])
    assert fe[_window(res, 0.1)].max() <= 0.02
    assert fe[-1] <= 2e-3
    assert D["null_err"][_window(res, 0.1)].max() <= 5e-4
    # the tool pushes down on the table: E_F = -z, f_z < 0 at the end
    assert res.f[-1, 2] == pytest.approx(-30.0, abs=2e-3)
    # slid 0.2 m along +y
    assert res.p[-1, 1] - res.p[0, 1] == pytest.approx(0.2, abs=3e-5)
    # torque within the URDF effort limits after the first 10 ms
    assert max(res.meta["metrics"]["tau_limit_ratio_after"]) < 1.0
    assert all(v["passed"] for v in res.meta["acceptance"].values()), res.meta["acceptance"]
    if res.meta["task"] == "pose":  # orientation held
        m = res.meta["metrics"]
        assert m["ori_err_deg_max"] <= 0.01  # after 0.05 s, the window of the position error
        assert m["ori_err_deg_max_all"] < 0.1  # the force step at t = 0 tilts the tool briefly


def test_panda_table_impedance(panda_runs):
    res = panda_runs("position", "impedance")
    m = res.meta["metrics"]
    assert m["y_err_max"] <= 5e-5 and m["null_err_max"] <= 5e-3
    assert abs(m["f_end"] - 30.0) < 0.5  # rest force of the virtual depth
    assert max(m["tau_limit_ratio_after"]) < 1.0


def test_curved_planar_arc_needs_Edot():
    with_e, without = planar_arc(True), planar_arc(False)
    a, b = with_e.meta["metrics"]["y_err_max"], without.meta["metrics"]["y_err_max"]
    assert a <= 2e-4
    # dropping the Ė terms makes the tangential error several times larger (measured ~9x)
    assert b >= 5.0 * a, (a, b)
    fe = np.abs(with_e.diagnostics["f_F"][:, 0] - with_e.diagnostics["f_F_d"][:, 0])
    assert fe[-1] < 0.01


def test_curved_panda_sphere_needs_Edot(experiment_run):
    # (the run with Ė is also the one tests/test_viz_scene.py draws)
    with_e, without = experiment_run("panda_sphere", True), panda_sphere(False)
    a, b = with_e.meta["metrics"]["y_err_max"], without.meta["metrics"]["y_err_max"]
    assert a <= 2e-4
    assert b >= 5.0 * a, (a, b)  # measured ~14x
    assert max(with_e.meta["metrics"]["tau_limit_ratio_after"]) < 1.0


def test_other_arm_xarm7(tmp_path):
    res = other_arm_table()
    assert res.meta["robot"] == "xarm7"
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.tau))
    m = res.meta["metrics"]
    assert m["f_err_end"] <= 0.05
    assert max(m["tau_limit_ratio_after"]) < 1.0
    res.save(tmp_path / "x.npz")
    (tmp_path / "metrics.json").write_text(json.dumps({"xarm7": m}))
    assert json.loads((tmp_path / "metrics.json").read_text())["xarm7"]["f_err_end"] <= 0.05


def test_cli_panda(panda_runs, tmp_path, monkeypatch):
    """``kdgc panda pose`` writes the runs panda_table gives (the module's runs, handed to
    the CLI instead of simulating the pose hybrid run a second time; the calls are
    checked)."""
    import kdgc.experiments.validation

    calls = []

    def same_run(task, law, progress=True, engine=None):
        calls.append((task, law, progress, engine))
        return panda_runs(task, law)

    monkeypatch.setattr(kdgc.experiments.validation, "panda_table", same_run)
    assert main(["panda", "pose", "--out", str(tmp_path), "--no-progress", "--strict"]) == 0
    assert calls == [("pose", "hybrid", False, "kdgc"), ("pose", "impedance", False, "kdgc")]
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert set(metrics) == {"pose_hybrid", "pose_impedance"}
    assert "tau_limit_ratio" in metrics["pose_hybrid"]
    assert (tmp_path / "pose_hybrid.png").exists() and (tmp_path / "pose_hybrid.npz").exists()
