"""Bad input to simulate, the metrics, the plots, the robot's methods, the references,
decompose and the CLI: every case raises a KdgcError that says how to fix it (never a
numpy/Boost/Pinocchio error, a KeyError or a silent truncation). (That every public argument
refuses a value of the wrong type, shape or range at all: tests/test_input_walk.py.)"""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest

import kdgc
from kdgc import errors
from kdgc._checks import as_array, as_scalar
from kdgc.cli import main
from kdgc.control.references import evaluate
from kdgc.experiments import (
    check_acceptance,
    compute_metrics,
    format_table,
    paper_wall,
    plot_run,
)
from kdgc.experiments import metrics as metrics_mod
from kdgc.experiments import paper as paper_mod
from kdgc.experiments import validation as validation_mod

WALL = kdgc.Plane([0.4, 0.0], [1.0, 0.0])


@pytest.fixture(scope="module")
def planar3():
    return kdgc.load_robot("planar3", load_visuals=False)


def _hybrid(robot, **kw):
    kw.setdefault("position", kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0))
    return kdgc.HybridController(
        robot, WALL, force=kdgc.LSPB([10.0, 0.0], [50.0, 0.0], 1.0, 0.2),
        null=kdgc.Manipulability(100.0), **kw)


@pytest.fixture(scope="module")
def short_run(planar3):
    """10 ms of the paper's hybrid run, with diagnostics."""
    return kdgc.simulate(planar3, _hybrid(planar3), kdgc.SpringDamperContact(WALL),
                         duration=0.01)


@pytest.fixture(scope="module")
def run_without_diagnostics(planar3):
    ctrl = _hybrid(planar3, diagnostics=False, backend="numpy")
    return kdgc.simulate(planar3, ctrl, kdgc.SpringDamperContact(WALL), duration=0.01)


def raises(cls, fn, *args, **kwargs):
    """Call fn, expect ``cls`` (a KdgcError), return (error, message)."""
    with pytest.raises(cls) as exc:
        fn(*args, **kwargs)
    assert isinstance(exc.value, kdgc.KdgcError), type(exc.value)
    return exc.value, str(exc.value)


class _FakeController:
    """A callable controller claiming to be built for ``robot``."""

    def __init__(self, robot, dt=1e-3):
        self.robot, self.dt = robot, dt

    def __call__(self, t, q, v, f):
        return np.zeros(self.robot.nv)


# ------------------------------------------------------------ 1. simulate
def test_simulate_contact_surface_of_the_wrong_dimension(planar3):
    contact = kdgc.SpringDamperContact(kdgc.Plane([0.4, 0.0, 0.0], [1.0, 0.0, 0.0]))
    _, msg = raises(kdgc.SurfaceMismatch, kdgc.simulate, planar3, _hybrid(planar3), contact,
                    duration=0.01)
    assert "3-D" in msg and "2 position coordinates" in msg


def test_simulate_controller_built_for_another_arm(planar3, panda_position):
    _, msg = raises(kdgc.ConfigurationError, kdgc.simulate, panda_position, _hybrid(planar3),
                    duration=0.01)
    assert "'planar3'" in msg and "'panda'" in msg
    assert "n = 3" in msg and "n = 7" in msg
    assert "build the controller with the robot you simulate" in msg


def test_simulate_controller_built_for_another_task(panda_position, panda_pose):
    # same arm, same number of joints, different task size m = 3 vs 6
    _, msg = raises(kdgc.ConfigurationError, kdgc.simulate, panda_pose,
                    _FakeController(panda_position), duration=0.01)
    assert "m = 3" in msg and "m = 6" in msg


def test_simulate_controller_for_an_equal_robot_is_accepted(planar3):
    other = kdgc.load_robot("planar3", load_visuals=False)  # another object, same arm
    res = kdgc.simulate(planar3, _FakeController(other), duration=0.002)
    assert res.tau.shape == (3, 3)


def test_controller_returning_tau_of_the_wrong_shape(planar3):
    err, msg = raises(kdgc.ShapeError, kdgc.simulate, planar3, lambda t, q, v, f: np.zeros(2),
                      dt=1e-3, duration=0.01)
    assert not isinstance(err, kdgc.SimulationDiverged)
    assert "reduce the gains" not in msg
    assert err.expected == (3,) and err.got == (2,)
    assert "one torque per joint" in msg


def test_controller_returning_non_finite_tau_still_diverges(planar3):
    _, msg = raises(kdgc.SimulationDiverged, kdgc.simulate, planar3,
                    lambda t, q, v, f: np.full(3, np.nan), dt=1e-3, duration=0.01)
    assert "non-finite" in msg


@pytest.mark.parametrize("substeps", [2.5, 0, -1, "10", True])
def test_substeps_must_be_a_positive_integer(planar3, substeps):
    _, msg = raises(kdgc.ConfigurationError, kdgc.simulate, planar3, _hybrid(planar3),
                    duration=0.01, substeps=substeps)
    assert "substeps must be an integer >= 1" in msg


def test_integral_substeps_still_accepted(planar3):
    res = kdgc.simulate(planar3, _FakeController(planar3), duration=0.002, substeps=np.int64(3))
    assert res.meta["substeps"] == 3


def test_controller_error_notes_the_simulated_time(planar3):
    def ctrl(t, q, v, f):
        if t > 0.0045:
            raise kdgc.ConfigurationError("boom")
        return np.zeros(3)

    err, msg = raises(kdgc.ConfigurationError, kdgc.simulate, planar3, ctrl, dt=1e-3,
                      duration=0.01)
    assert msg == "boom"  # the same exception, re-raised
    assert "raised at t = 0.0050 s of the simulation" in err.__notes__


def test_kdgc_controller_error_notes_the_simulated_time(planar3):
    # a reference that turns bad during the run
    ctrl = _hybrid(planar3, position=lambda t: (np.full(2, np.nan if t > 0.004 else 0.4),
                                                np.zeros(2), np.zeros(2)))
    err, _ = raises(kdgc.NonFiniteError, kdgc.simulate, planar3, ctrl, duration=0.01)
    assert any("raised at t = 0.0050 s" in n for n in err.__notes__)


def test_sensor_output_of_the_wrong_shape(planar3):
    err, _ = raises(kdgc.ShapeError, kdgc.simulate, planar3, _hybrid(planar3),
                    kdgc.SpringDamperContact(WALL), duration=0.01,
                    sensor=lambda t, f: np.zeros(3))
    assert err.expected == (2,) and err.got == (3,)
    assert "sensor output" in err.name  # caught at the sensor, not later by the controller


# ------------------------------------------------------------- 4. metrics
def test_metrics_of_a_run_without_diagnostics(run_without_diagnostics):
    _, msg = raises(kdgc.ConfigurationError, compute_metrics, run_without_diagnostics)
    assert "diagnostics=True" in msg and "'tangent_err'" in msg


def test_empty_metric_windows_are_nan_and_fail_acceptance():
    res = paper_wall("hybrid", duration=0.03)  # shorter than every window
    m = res.meta["metrics"]
    for key in ("y_err_max", "y_err_rms", "f_err_max", "f_err_rms", "null_err_max"):
        assert np.isnan(m[key]), key
    assert np.isfinite(m["f_err_end"]) and np.isfinite(m["null_err_end"])
    acc = res.meta["acceptance"]
    for key in ("y_err_max", "y_err_rms", "f_err_max", "f_err_rms", "null_err_max"):
        assert acc[key]["passed"] is False, key


def test_empty_window_in_impedance_run():
    res = paper_wall("impedance", duration=0.03)
    assert np.isnan(res.meta["metrics"]["y_err_max"])
    assert res.meta["acceptance"]["y_err_max"]["passed"] is False


def test_compute_metrics_documents_which_force_f_F_is():
    doc = compute_metrics.__doc__
    assert "res.f" in doc and "true" in doc and "filter" in doc and "sensor" in doc


def test_f_desired_of_the_wrong_length(short_run):
    err, _ = raises(kdgc.ShapeError, compute_metrics, short_run, f_desired=np.zeros((3, 1)))
    assert err.name == "f_desired"


# --------------------------------------------------------------- 5. plots
def test_plot_run_to_a_file_leaves_the_backend_and_pyplot_alone(short_run, tmp_path,
                                                                monkeypatch):
    import matplotlib
    import matplotlib.pyplot as plt
    from matplotlib.figure import Figure

    calls = []
    monkeypatch.setattr(matplotlib, "use", lambda *a, **k: calls.append(a))

    def no_pyplot(*a, **k):
        raise AssertionError("pyplot used while writing a file")

    monkeypatch.setattr(plt, "subplots", no_pyplot)
    monkeypatch.setattr(plt, "figure", no_pyplot)
    before = plt.get_fignums()
    fig = plot_run(short_run, tmp_path / "run.png")
    assert calls == []
    assert isinstance(fig, Figure)
    assert plt.get_fignums() == before
    assert (tmp_path / "run.png").stat().st_size > 10_000


def test_plot_run_without_path_uses_pyplot(short_run):
    import matplotlib.pyplot as plt

    fig = plot_run(short_run)
    try:
        assert fig.number in plt.get_fignums()
    finally:
        plt.close(fig)


def test_plot_run_without_diagnostics(run_without_diagnostics, tmp_path):
    _, msg = raises(kdgc.ConfigurationError, plot_run, run_without_diagnostics,
                    tmp_path / "x.png")
    assert "diagnostics=True" in msg
    assert not (tmp_path / "x.png").exists()


# ----------------------------------------------------------- 8. robot
def test_energies_accept_lists(planar3):
    q, v = [0.1, 0.2, 0.3], [1.0, 0.0, -0.5]
    assert planar3.kinetic_energy(q, v) == planar3.kinetic_energy(np.array(q), np.array(v))
    assert planar3.potential_energy(q) == planar3.potential_energy(np.array(q))


@pytest.mark.parametrize("call, name", [
    (lambda r: r.kinetic_energy(np.zeros(2), np.zeros(3)), "q"),
    (lambda r: r.kinetic_energy(np.zeros(3), np.zeros(4)), "v"),
    (lambda r: r.potential_energy(np.zeros(4)), "q"),
    (lambda r: r.difference(np.zeros(3), np.zeros(2)), "q1"),
    (lambda r: r.difference([0, 0], np.zeros(3)), "q0"),
    (lambda r: r.integrate(np.zeros(3), np.zeros(2)), "dq"),
    (lambda r: r.integrate(np.zeros(2), np.zeros(3)), "q"),
])
def test_robot_methods_validate_sizes(planar3, call, name):
    err, msg = raises(kdgc.ShapeError, call, planar3)
    assert err.name == name and err.expected == (3,)


def test_difference_and_integrate_with_lists(planar3):
    np.testing.assert_allclose(planar3.difference([0, 0, 0], [1, 2, 3]), [1, 2, 3])
    np.testing.assert_allclose(planar3.integrate([0, 0, 0], [1, 2, 3]), [1, 2, 3])


def test_robot_docstrings_have_units():
    assert "[rad/s]" in kdgc.Robot.forward_dynamics.__doc__
    assert "[N m]" in kdgc.Robot.forward_dynamics.__doc__
    assert "[rad]" in kdgc.Robot.difference.__doc__
    assert "[rad]" in kdgc.Robot.integrate.__doc__


# ----------------------------------------------------------- 9. references
REFERENCES = [
    lambda: kdgc.Quintic([0.0, 0.0], [1.0, 1.0], 1.0),
    lambda: kdgc.LSPB([0.0], [1.0], 1.0, 0.2),
    lambda: kdgc.Arc([0.0, 0.0], 1.0, 0.0, 1.0, 1.0),
    lambda: kdgc.ConstantReference([1.0, 2.0]),
    lambda: kdgc.StackedReference(kdgc.ConstantReference([1.0]), kdgc.ConstantReference([2.0])),
    lambda: kdgc.HoldOrientation(kdgc.ConstantReference([0.1, 0.2, 0.3]), np.eye(3)),
]


@pytest.mark.parametrize("make", REFERENCES)
def test_references_compare_by_identity_and_hash(make):
    a, b = make(), make()
    assert a == a and not (a == b) and a != b
    assert len({a, b, a}) == 2
    assert {a: 1}[a] == 1


def test_reference_returning_a_pair():
    _, msg = raises(kdgc.KdgcError, evaluate, lambda t: (np.zeros(2), np.zeros(2)), 0.0, (2,),
                    "position reference")
    assert "tuple of length 2" in msg and "<class" not in msg


def test_reference_returning_an_array():
    _, msg = raises(kdgc.KdgcError, evaluate, lambda t: np.zeros(2), 0.0, (2,), "position")
    assert "ndarray" in msg and "<class" not in msg


def test_quintic_and_lspb_document_the_units():
    for cls in (kdgc.Quintic, kdgc.LSPB):
        assert "[m] for positions" in cls.__doc__ and "[N] for forces" in cls.__doc__


# ------------------------------------------------------------ 10. checks
def test_as_array_of_none_is_not_nan():
    err, msg = raises(kdgc.ShapeError, as_array, None, (3,), "q")
    assert "None" in msg and "NaN" not in msg
    assert err.got is None and err.expected == (3,)
    _, msg = raises(kdgc.ShapeError, as_scalar, None, "t")
    assert "'t' is None" in msg


def test_controller_called_with_none_time(planar3):
    ctrl = _hybrid(planar3)
    _, msg = raises(kdgc.ShapeError, ctrl, None, planar3.q0, np.zeros(3), np.zeros(2))
    assert "'t' is None" in msg and "NaN" not in msg


def test_non_finite_message_is_neutral():
    _, msg = raises(kdgc.NonFiniteError, as_array, [1.0, np.inf], (2,), "gain")
    assert "check where this value comes from" in msg
    assert "state estimate feeding it" not in msg
    for word in ("sensor", "state estimate", "reference", "parameters"):
        assert word in msg


# -------------------------------------------------------- 11. decompose
def test_decompose_snapshot_with_jdot(planar3):
    s = planar3.compute(planar3.q0, np.zeros(3))
    _, msg = raises(kdgc.ConfigurationError, kdgc.decompose, s, np.zeros((2, 3)))
    assert "either a snapshot" in msg and "J and Jdot" in msg


def test_decompose_wide_task_message():
    err, msg = raises(kdgc.ShapeError, kdgc.decompose, np.ones((3, 2)))
    assert "at most as many rows (task coordinates) as columns (joints)" in msg
    assert "got 3 x 2" in msg
    assert "'m <= n" not in msg
    assert err.got == (3, 2)


def test_decompose_empty_task_message():
    _, msg = raises(kdgc.ShapeError, kdgc.decompose, np.ones((0, 3)))
    assert "got 0 x 3" in msg


def test_condition_at_an_exact_singularity_is_inf_without_warning():
    js = kdgc.decompose(np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))
    singular = dataclasses.replace(js, singular_values=np.array([1.0, 0.0]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert singular.condition == float("inf")
    assert js.condition == 1.0


# ------------------------------------------------------- 12. CheckFailed
def test_check_failed_is_exported():
    assert kdgc.CheckFailed is errors.CheckFailed
    assert "CheckFailed" in kdgc.__all__
    assert issubclass(kdgc.CheckFailed, kdgc.KdgcError)


# ------------------------------------------------------------- 13. CLI
def test_acceptance_at_least_bound():
    rows = check_acceptance({"a": 3.0, "b": 1.0, "c": float("nan")},
                            {"a": (">=", 2.0), "b": (">=", 2.0), "c": (">=", 0.0),
                             "d": (">=", 0.0)})
    assert rows["a"] == (3.0, ">= 2", True)
    assert rows["b"][2] is False and rows["c"][2] is False and rows["d"][2] is False


def test_unknown_acceptance_kind():
    _, msg = raises(kdgc.ConfigurationError, check_acceptance, {"a": 1.0}, {"a": ("<", 2.0)})
    assert "'>='" in msg and "'<='" in msg


def _fake_result(**meta):
    z = np.zeros((2, 1))
    return kdgc.SimulationResult(t=np.array([0.0, 1e-3]), q=z, v=z, tau=z, p=z, pdot=z, f=z,
                                 energy=np.zeros(2), meta=dict(meta))


def _arc_metrics(y):
    return {"y_err_max": y, "tau_limit_ratio_after_max": 0.5}


def test_ablation_passes_when_it_shows_the_degradation():
    ref = _fake_result(experiment="planar_arc/with_Edot", metrics=_arc_metrics(1e-4))
    worse = _fake_result(metrics=_arc_metrics(9e-4),
                         acceptance={"y_err_max": {"measured": 9e-4, "required": "<= 0.0002",
                                                   "passed": False}})
    validation_mod.ablation_acceptance(worse, ref)
    acc = worse.meta["acceptance"]
    assert acc["y_err_max"]["passed"] is True
    assert acc["y_err_max"]["required"] == ">= 0.0005"
    assert acc["tau_limit_ratio_after_max"]["passed"] is True
    assert worse.meta["ablation_of"]["experiment"] == "planar_arc/with_Edot"
    rows = {k: (v["measured"], v["required"], v["passed"]) for k, v in acc.items()}
    assert "NO" not in format_table("planar_arc_no_Edot", rows)


def test_ablation_fails_without_the_degradation():
    ref = _fake_result(metrics=_arc_metrics(1e-4))
    same = _fake_result(metrics=_arc_metrics(2e-4))
    validation_mod.ablation_acceptance(same, ref)
    assert same.meta["acceptance"]["y_err_max"]["passed"] is False


def test_cli_curved_judges_the_ablations_and_has_no_progress(monkeypatch, tmp_path):
    calls = []

    def arc(use_Edot=True, kappa=100.0, progress=False, engine="kdgc"):
        assert engine == "kdgc"
        calls.append(("arc", use_Edot, progress))
        return _fake_result(experiment=f"arc/{use_Edot}",
                            metrics=_arc_metrics(1e-4 if use_Edot else 1e-3))

    def sphere(use_Edot=True, kappa=10.0, progress=False, engine="kdgc"):
        calls.append(("sphere", use_Edot, progress))
        return _fake_result(metrics=_arc_metrics(1e-4 if use_Edot else 1.5e-3))

    def other(progress=False, engine="kdgc"):
        calls.append(("other", progress))
        return _fake_result(metrics={})

    written = {}

    def write_runs(runs, out, title_of, html=True, replay_speed=0.5):
        written.update(runs)
        return all(v["passed"] for r in runs.values()
                   for v in r.meta.get("acceptance", {}).values())

    monkeypatch.setattr(validation_mod, "planar_arc", arc)
    monkeypatch.setattr(validation_mod, "panda_sphere", sphere)
    monkeypatch.setattr(validation_mod, "other_arm_table", other)
    monkeypatch.setattr("kdgc.cli._write_runs", write_runs)
    assert main(["curved", "--out", str(tmp_path), "--no-progress", "--strict"]) == 0
    assert all(c[-1] is False for c in calls)  # no progress bars
    for name in ("planar_arc_no_Edot", "panda_sphere_no_Edot"):
        row = written[name].meta["acceptance"]["y_err_max"]
        assert row["passed"] is True and row["required"] == ">= 0.0005"


@pytest.mark.parametrize("command", [["paper", "hybrid"], ["panda", "position"], ["curved"]])
def test_cli_unwritable_out_fails_before_simulating(command, tmp_path, monkeypatch, capsys):
    def no_run(*a, **k):
        raise AssertionError("a simulation ran before --out was checked")

    monkeypatch.setattr(paper_mod, "paper_wall", no_run)
    monkeypatch.setattr("kdgc.experiments.paper_wall", no_run)
    for name in ("panda_table", "planar_arc", "panda_sphere", "other_arm_table"):
        monkeypatch.setattr(validation_mod, name, no_run)
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    out = blocker / "results"
    assert main([*command, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "cannot write the results to --out" in err and str(out) in err
    assert "choose a folder you can write to" in err


# ------------------------------------------------------------ 14. helper
def test_acceptance_meta_helper():
    rows = {"a": (1.0, "<= 2", True), "b": (None, "near", False)}
    meta = metrics_mod.acceptance_meta(rows)
    assert meta == {"a": {"measured": 1.0, "required": "<= 2", "passed": True},
                    "b": {"measured": None, "required": "near", "passed": False}}
    json.dumps(meta)


def test_experiments_store_acceptance_through_the_helper(monkeypatch, short_run, planar3):
    sentinel = {"from": "acceptance_meta"}
    monkeypatch.setattr(paper_mod, "acceptance_meta", lambda rows: sentinel)
    monkeypatch.setattr(validation_mod, "acceptance_meta", lambda rows: sentinel)
    assert paper_wall("hybrid", duration=0.01).meta["acceptance"] is sentinel
    run = dataclasses.replace(short_run, meta=dict(short_run.meta))
    res = validation_mod._finish(run, planar3, "check", {"y_err_max": ("<=", 1.0)})
    assert res.meta["acceptance"] is sentinel
