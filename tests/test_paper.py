"""The paper's experiment end to end: the acceptance thresholds of the wall runs."""

from __future__ import annotations

import json

import numpy as np
import pytest

import kdgc
from kdgc.cli import main
from kdgc.experiments import ACCEPTANCE, paper_wall
from kdgc.experiments.paper import wall_static_force

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs():
    return {k: paper_wall(k) for k in ("hybrid", "impedance")}


@pytest.mark.parametrize("kind", ["hybrid", "impedance"])
def test_thresholds(runs, kind):
    res = runs[kind]
    acc = res.meta["acceptance"]
    assert set(ACCEPTANCE[kind]) <= set(acc)
    failed = {k: v for k, v in acc.items() if not v["passed"]}
    assert not failed, failed


def test_hybrid_metric_values(runs):
    m = runs["hybrid"].meta["metrics"]
    assert m["y_err_max"] <= 5e-5 and m["y_err_rms"] <= 2e-5
    assert m["f_err_max"] <= 1.5 and m["f_err_rms"] <= 0.2 and m["f_err_end"] <= 0.01
    assert m["null_err_max"] <= 0.05 and m["null_err_end"] <= 1e-4
    assert abs(m["f_end"] - 50.0) <= 0.01
    assert len(m["tau_peak"]) == 3


def test_impedance_rest_force(runs):
    res = runs["impedance"]
    expected = float(wall_static_force(1000.0, 0.46))
    assert abs(expected - 1000 * 1e5 / (1000 + 1e5) * 0.06) < 1e-12
    assert abs(res.meta["metrics"]["f_end"] - expected) <= 0.05
    assert res.meta["metrics"]["y_err_max"] <= 5e-5
    assert res.meta["metrics"]["null_err_max"] <= 5e-3


def test_samples_and_initial_state(runs):
    res = runs["hybrid"]
    assert res.t[0] == 0.0 and res.t[-1] == pytest.approx(1.5) and len(res.t) == 1501
    np.testing.assert_allclose(res.p[0], [0.4, -0.4], atol=1e-6)
    assert res.f[0, 0] == 0.0  # the tip starts 1.6e-8 m outside the wall: a force step
    assert res.diagnostics["f_F_d"][0, 0] == pytest.approx(10.0)


def test_the_papers_force_step_is_kept_and_judged_from_t0(runs):
    """The paper starts its force at 10 N with the tip on the wall (Figs. 3-4): a force
    step, kept. The health report judges the effort and the peak force from t = 0 and
    finds both runs in bounds (docs/conventions.md §3)."""
    res = runs["hybrid"]
    rep = res.report()
    assert rep.ok, str(rep)
    assert rep.span("effort_limit") == rep.span("peak_force") == "t>=0"
    fn, start = np.abs(res.f[:, 0]), res.t < 0.1
    assert res.diagnostics["f_F_d"][0, 0] == pytest.approx(10.0)
    assert 17.5 < fn[start].max() < 18.5  # the step's overshoot, at t = 10 ms
    assert res.t[start][fn[start].argmax()] == pytest.approx(0.01, abs=1.5e-3)
    assert rep.values["peak_force"] == pytest.approx(fn.max()) == pytest.approx(50.0, abs=0.01)
    assert rep.bounds["peak_force"] == pytest.approx(75.0, abs=0.01)
    tau = np.abs(res.tau) / res.effort_limit
    assert rep.values["effort_limit"] == pytest.approx(tau.max()) and tau.max() < 0.06
    assert tau[start].max() < 0.05
    imp = runs["impedance"].report()
    assert imp.ok, str(imp)
    assert imp.values["peak_force"] == pytest.approx(60.3, abs=0.1)
    assert imp.bounds["peak_force"] == pytest.approx(1.5 * wall_static_force(1000.0, 0.46),
                                                     rel=1e-9)


def test_force_ringing_decays(runs):
    """The initial force step rings at about 47-50 Hz and decays within ~0.2 s
    (docs/conventions.md §3)."""
    res = runs["hybrid"]
    t = res.t
    err = np.abs(res.diagnostics["f_F"][:, 0] - res.diagnostics["f_F_d"][:, 0])
    early, late = err[(t > 0.0) & (t < 0.05)].max(), err[(t > 0.3) & (t < 1.0)].max()
    assert early > 3.0 and late < 0.05 * early
    seg = res.diagnostics["f_F"][(t >= 0.005) & (t <= 0.1), 0] - \
        res.diagnostics["f_F_d"][(t >= 0.005) & (t <= 0.1), 0]
    crossings = np.count_nonzero(np.diff(np.sign(seg)) != 0)
    freq = crossings / 2 / 0.095
    assert 35.0 < freq < 65.0


def test_cli_writes_outputs(runs, tmp_path, capsys, monkeypatch):
    """What ``kdgc paper hybrid`` writes, for the run paper_wall("hybrid") gives: that run is
    the module's (its numbers are checked above), handed to the CLI instead of being
    simulated a second time; the CLI's call is checked."""
    import kdgc.experiments

    calls = []

    def same_run(kind, progress=True, engine=None):
        calls.append((kind, progress, engine))
        return runs[kind]

    monkeypatch.setattr(kdgc.experiments, "paper_wall", same_run)
    assert main(["paper", "hybrid", "--out", str(tmp_path), "--no-progress", "--strict"]) == 0
    assert calls == [("hybrid", False, "kdgc")]
    out = capsys.readouterr().out
    assert "y_err_max" in out and "<= 5e-05" in out
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert set(metrics) == {"hybrid"}
    for key in ("y_err_max", "y_err_rms", "f_err_max", "f_err_rms", "f_err_end", "f_end",
                "null_err_max", "null_err_end", "tau_peak"):
        assert key in metrics["hybrid"]
    assert (tmp_path / "hybrid.png").stat().st_size > 20_000
    res = kdgc.SimulationResult.load(tmp_path / "hybrid.npz")
    assert res.meta["metrics"]["y_err_max"] == metrics["hybrid"]["y_err_max"]


def test_unknown_experiment():
    with pytest.raises(kdgc.ConfigurationError, match="hybrid, impedance"):
        paper_wall("admittance")
