"""The health report of a run (kdgc.simulation.report, SimulationResult.report) and simulate's
end-of-run warning: purpose-built runs of the planar arm against the paper's wall,
each putting one checked value out of bounds; every value is held to the number
computed here from the run's own arrays."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from cases import resting_on_a_table

import kdgc
from kdgc.ik import solve_position
from kdgc.simulation.report import DEFAULT_BOUNDS, UNITS, HealthReport, health_report

WALL = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
DT = 1e-3
WINDOW = 0.1  # [s] the report's default


def _robot(limits=None):
    robot = kdgc.load_robot("planar3", load_visuals=False)
    if limits is not None:
        robot.model.effortLimit = np.asarray(limits, dtype=float)
    return robot


@pytest.fixture(scope="module")
def planar3():
    return _robot()


def _hybrid(robot, **kw):
    """The paper's hybrid controller on the wall (Fig. 3), with overrides."""
    return kdgc.HybridController(
        robot, kw.pop("surface", WALL), kw.pop("gains", kdgc.HybridGains()),
        position=kw.pop("position", kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0)),
        force=kw.pop("force", kdgc.LSPB([10.0, 0.0], [50.0, 0.0], 1.0, 0.2)),
        null=kw.pop("null", kdgc.Manipulability(100.0)), dt=DT, **kw)


def _wall(**kw):
    return kdgc.SpringDamperContact(WALL, 1e5, 100.0, **kw)


def _quiet(robot, ctrl, contact, **kw):
    """simulate, failing on any KdgcWarning (pre-flight or end of run)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", kdgc.KdgcWarning)
        return kdgc.simulate(robot, ctrl, contact, **kw)


def _warned(robot, ctrl, contact, **kw):
    """(result, the KdgcWarnings simulate issued)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = kdgc.simulate(robot, ctrl, contact, **kw)
    return res, [w for w in caught if issubclass(w.category, kdgc.KdgcWarning)]


def _after(res, window=WINDOW):
    return res.t >= window - 1e-12


def _first_contact(res):
    threshold = kdgc.simulation.report.CONTACT_THRESHOLD
    return int(np.flatnonzero(res.diagnostics["f_F"][:, 0] > threshold)[0])


def _lost_time(res):
    """Samples after the first contact with f_F,d > 0 and f_F <= threshold, times dt."""
    D = res.diagnostics
    lost = (D["f_F_d"][:, 0] > 0) & (D["f_F"][:, 0] <= kdgc.simulation.report.CONTACT_THRESHOLD)
    lost[:_first_contact(res)] = False
    return lost.sum() * DT


# ------------------------------------------------------------------ runs
@pytest.fixture(scope="module")
def clean(planar3):
    """The paper's hybrid run, first 0.3 s: in contact, every value in bounds."""
    return _quiet(planar3, _hybrid(planar3), _wall(), duration=0.3)


@pytest.fixture(scope="module")
def over_limit():
    """The same run on an arm whose effort limits are 30 N m (it needs about 42 N m)."""
    robot = _robot([30.0, 30.0, 30.0])
    return _warned(robot, _hybrid(robot), _wall(), duration=0.3)


@pytest.fixture(scope="module")
def wall_removed(planar3):
    """The wall disappears at t = 0.2 s; no ContactLoss policy."""
    return _warned(planar3, _hybrid(planar3), _wall(active=lambda t: t < 0.2), duration=0.3)


@pytest.fixture(scope="module")
def approach(planar3):
    """From 2 cm off the wall toward it under ContactLoss (0.05 m/s): the tip touches at
    t ≈ 0.42 s and bounces off once."""
    q0 = solve_position(planar3, [0.38, -0.4])
    ctrl = _hybrid(planar3, position=kdgc.ConstantReference([0.4, -0.4]),
                   force=kdgc.ConstantReference([10.0, 0.0]),
                   contact_loss=kdgc.ContactLoss(approach_speed=0.05))
    return _warned(planar3, ctrl, _wall(), q0=q0, duration=0.6)


# ------------------------------------------------------------------ a clean run
def test_clean_run_is_ok_and_every_value_is_the_runs_number(clean):
    res, D, after = clean, clean.diagnostics, _after(clean)
    rep = res.report()
    assert isinstance(rep, HealthReport)
    assert rep.ok and rep.flags == ()
    # every value computed, in the documented order (link contacts: MuJoCo runs only)
    assert list(rep.values) == [u for u in UNITS if u != "link_contact_depth"]
    v = rep.values
    assert v["tangent_err_max"] == pytest.approx(D["tangent_err"][after].max(), rel=1e-12)
    fe = np.abs(D["f_F"][:, 0] - D["f_F_d"][:, 0])
    assert v["force_err_max"] == pytest.approx(fe[after].max(), rel=1e-12)
    assert v["force_err_end"] == pytest.approx(fe[-1], rel=1e-12)
    assert v["null_err_max"] == pytest.approx(D["null_err"][after].max(), rel=1e-12)
    assert v["null_err_end"] == pytest.approx(D["null_err"][-1], rel=1e-12)
    fn = np.abs(res.f[:, 0])  # the wall pushes along x only
    assert v["peak_force"] == pytest.approx(fn.max(), rel=1e-12) and v["peak_force"] > 15.0
    i = int(np.flatnonzero(fn > 0)[0])
    assert v["impact_speed"] == pytest.approx(abs(res.pdot[i, 0]), rel=1e-9)  # n = x
    lim = 1000.0  # planar3's URDF effort limit [N m]
    # the effort is judged over the whole run, from t = 0 (no settling window)
    assert v["effort_limit"] == pytest.approx(np.abs(res.tau).max() / lim, rel=1e-12)
    assert v["effort_ratio_max"] == v["effort_limit"]
    assert np.abs(res.tau[after]).max() < np.abs(res.tau).max()  # the start is the peak
    assert v["contact_lost"] == 0.0 and v["saturated_fraction"] == 0.0
    assert v["incomplete"] == 0.0 and res.meta["complete"] is True
    # the bounds used: the defaults, force_err_end max(1 N, 5 % of the demanded force)
    assert rep.bounds["tangent_err_max"] == 1e-3 and rep.bounds["null_err_end"] == 0.1
    assert rep.bounds["effort_limit"] == 1.0 and rep.bounds["contact_lost"] == 0.01
    assert rep.bounds["force_err_end"] == max(1.0, 0.05 * abs(D["f_F_d"][-1, 0]))
    # the peak force: max(5 N, 1.5 x the largest force demanded), over the whole run
    fd_max = np.abs(D["f_F_d"][:, 0]).max()
    assert rep.bounds["peak_force"] == pytest.approx(max(5.0, 1.5 * fd_max), rel=1e-12)
    assert rep.bounds["impact_speed"] is None and rep.bounds["incomplete"] == 0.0
    assert rep.window == WINDOW
    assert rep.units["impact_speed"] == "m/s" and rep.units["contact_lost"] == "s"
    with pytest.raises(dataclasses.FrozenInstanceError):
        rep.ok = False


def test_report_method_is_health_report(clean):
    a, b = clean.report(bounds={"peak_force": 5.0}, window=0.05), health_report(
        clean, bounds={"peak_force": 5.0}, window=0.05)
    assert a == b and a.flags == ("peak_force",) and a.window == 0.05


# ------------------------------------------------------------------ effort limits
def test_over_limit_torque_is_flagged_and_warned(over_limit):
    res, caught = over_limit
    lim = 30.0
    rep = res.report()
    assert rep.flags == ("effort_limit",) and not rep.ok
    ratio = np.abs(res.tau).max() / lim
    assert rep.values["effort_limit"] == pytest.approx(ratio, rel=1e-12) and ratio > 1.2
    assert rep.values["effort_ratio_max"] == rep.values["effort_limit"]
    # one warning, at this file's call of simulate, with the numbers and the remedies
    assert len(caught) == 1
    w = caught[0]
    assert w.filename == __file__
    msg = str(w.message)
    assert "effort limits" in msg and f"{ratio:.3g}" in msg
    k, j = np.unravel_index(np.abs(res.tau).argmax(), res.tau.shape)
    assert f"joint '{res.robot.joint_names[j]}'" in msg and f"at t = {res.t[k]:.4g} s" in msg
    assert "torque_limit='urdf'" in msg and "kdgc.HybridGains.fit" in msg
    assert "lost the contact" not in msg


def test_effort_limits_of_inf_or_zero_are_skipped(over_limit):
    res, _ = over_limit
    tau = np.abs(res.tau)
    other = dataclasses.replace(res, effort_limit=np.array([np.inf, 0.0, 30.0]))
    v = other.report().values
    assert v["effort_ratio_max"] == pytest.approx(tau[:, 2].max() / 30.0, rel=1e-12)
    assert v["effort_limit"] == pytest.approx(tau[:, 2].max() / 30.0, rel=1e-12)
    none = dataclasses.replace(res, robot=_robot([np.inf, 0.0, np.inf]), effort_limit=None)
    rep = none.report()
    assert "effort_limit" not in rep.values and "effort_ratio_max" not in rep.values
    assert rep.ok


def test_a_start_up_spike_over_the_limit_is_flagged_and_named(over_limit):
    """Issue 23, item 6: a joint over its limit only in the first 0.1 s (the force step at
    the start) is flagged (the report used to skip the settling window for the effort),
    and the warning calls it a start-up spike and says to ramp the force from zero."""
    res, _ = over_limit
    tau = np.abs(res.tau)
    after = _after(res)
    # joint 3 exceeds its limit at the start only; joints 1 and 2 never do
    lim = np.array([1e4, 1.02 * tau[:, 1].max(), 0.9 * tau[:, 2].max()])
    assert tau[after, 2].max() < lim[2] < tau[:, 2].max()
    other = dataclasses.replace(res, effort_limit=lim)
    rep = other.report()
    assert rep.flags == ("effort_limit",) and not rep.ok
    assert rep.values["effort_limit"] == pytest.approx(1 / 0.9, rel=1e-12)
    assert rep.span("effort_limit") == "t>=0" and rep.span("tangent_err_max") == "t>=0.1s"
    msg = kdgc.simulation.report.warning_message(other, rep)
    names = res.robot.joint_names
    k = int(tau[:, 2].argmax())
    assert res.t[k] < WINDOW
    assert f"joint '{names[2]}'" in msg and f"'{names[1]}'" not in msg
    assert f"at t = {res.t[k]:.4g} s (joint '{names[2]}'" in msg
    assert "; a start-up spike (" in msg
    assert "ramp the force reference from zero" in msg
    report = res.report(bounds={"effort_limit": None})
    assert kdgc.simulation.report.warning_message(res, report) is None


def test_saturating_at_the_limit_is_not_over_it():
    robot = _robot([30.0, 30.0, 30.0])
    res, caught = _warned(robot, _hybrid(robot, torque_limit="urdf"), _wall(), duration=0.3)
    assert caught == []
    rep = res.report()
    assert rep.values["effort_limit"] == 1.0 and "effort_limit" not in rep.flags
    sat = res.diagnostics["saturated"]
    assert rep.values["saturated_fraction"] == pytest.approx(np.mean(sat > 0), rel=1e-12)
    assert 0.1 < rep.values["saturated_fraction"] < 1.0
    # the share of samples with any clipped joint (not the mean number of joints)
    D = dict(res.diagnostics, saturated=np.where(sat > 0, 3.0, 0.0))
    again = dataclasses.replace(res, diagnostics=D).report()
    assert again.values["saturated_fraction"] == rep.values["saturated_fraction"]
    # clipped torques do not follow the law: the errors show it
    assert "null_err_end" in rep.flags


def test_bounds_override_and_disable(over_limit):
    res, _ = over_limit
    ratio = res.report().values["effort_limit"]
    assert res.report(bounds={"effort_limit": None}).ok
    assert res.report(bounds={"effort_limit": ratio}).ok  # value <= bound is ok
    assert res.report(bounds={"effort_limit": 0.999 * ratio}).flags == ("effort_limit",)
    rep = res.report(bounds={"effort_limit": 2.0, "tangent_err_max": 1e-6})
    assert rep.flags == ("tangent_err_max",) and rep.bounds["effort_limit"] == 2.0
    assert DEFAULT_BOUNDS["effort_limit"] == 1.0  # not changed by an override


# ------------------------------------------------------------------ contact
def test_lost_contact_is_flagged_and_warned(wall_removed):
    res, caught = wall_removed
    rep = res.report()
    # samples t = 0.200 ... 0.300 s without the wall: 101 periods
    assert rep.values["contact_lost"] == pytest.approx(0.101, abs=1e-12)
    assert rep.values["contact_lost"] == pytest.approx(_lost_time(res), abs=1e-12)
    assert "contact_lost" in rep.flags and "effort_limit" not in rep.flags
    assert rep.values["force_err_end"] == pytest.approx(res.diagnostics["f_F_d"][-1, 0])
    assert len(caught) == 1 and caught[0].filename == __file__
    msg = str(caught[0].message)
    assert "lost the contact for 0.101 s" in msg and "t = 0.2 s and 0.3 s" in msg
    assert "contact_loss=kdgc.ContactLoss(" in msg and "effort limits" not in msg
    assert res.report(bounds={"contact_lost": 0.2}).values["contact_lost"] == 0.101
    assert "contact_lost" not in res.report(bounds={"contact_lost": 0.2}).flags


def test_a_small_measured_force_is_no_contact(wall_removed):
    """Out of contact means a measured force along E_F of at most CONTACT_THRESHOLD."""
    res, _ = wall_removed
    D = dict(res.diagnostics)
    f_F = D["f_F"].copy()
    off = res.t >= 0.2 - 1e-12
    f_F[off] = 0.5 * kdgc.simulation.report.CONTACT_THRESHOLD  # a sensor offset, say
    D["f_F"] = f_F
    assert dataclasses.replace(res, diagnostics=D).report().values["contact_lost"] == \
        pytest.approx(0.101, abs=1e-12)
    f_F[off] = 2.0 * kdgc.simulation.report.CONTACT_THRESHOLD
    assert dataclasses.replace(res, diagnostics=D).report().values["contact_lost"] == 0.0


def test_both_flags_give_one_warning():
    robot = _robot([30.0, 30.0, 30.0])
    res, caught = _warned(robot, _hybrid(robot), _wall(active=lambda t: t < 0.2),
                          duration=0.3)
    assert {"effort_limit", "contact_lost"} <= set(res.report().flags)
    assert len(caught) == 1
    msg = str(caught[0].message)
    assert "effort limits" in msg and "lost the contact" in msg


def test_out_of_contact_time_counts_after_the_first_contact(approach):
    res, caught = approach
    rep = res.report()
    i = _first_contact(res)
    assert res.t[i] > 0.4  # the approach: a force demanded, not yet in contact ...
    lost = _lost_time(res)  # ... is not counted; the bounce after the impact is
    assert rep.values["contact_lost"] == pytest.approx(lost, abs=1e-12)
    assert 0.01 < lost < 0.05
    assert "contact_lost" in rep.flags and "effort_limit" not in rep.flags
    assert len(caught) == 1 and "ContactLoss policy took over" in str(caught[0].message)


def test_impact_speed_and_peak_force(approach):
    res, _ = approach
    rep = res.report(bounds={"peak_force": 20.0, "impact_speed": 0.01, "contact_lost": None})
    fn = np.linalg.norm(res.f, axis=1)
    i = int(np.flatnonzero(fn > 0)[0])
    v = rep.values
    assert v["impact_speed"] == pytest.approx(res.diagnostics["rdot_F"][i, 0], rel=1e-12)
    assert v["impact_speed"] == pytest.approx(0.05, abs=2e-3)  # ContactLoss.approach_speed
    assert v["peak_force"] == pytest.approx(fn.max(), rel=1e-12) and v["peak_force"] > 20.0
    assert {"peak_force", "impact_speed"} <= set(rep.flags)
    # without rdot_F (e.g. an impedance run): the wall's normal at the tip, n = x
    diag = {k: a for k, a in res.diagnostics.items() if k != "rdot_F"}
    bare = dataclasses.replace(res, diagnostics=diag)
    assert bare.report().values["impact_speed"] == pytest.approx(res.pdot[i, 0], rel=1e-12)
    # a surface whose gradient is not a unit vector: its normal is normalised
    tilted = kdgc.ImplicitSurface(lambda p: 3.0 * (p[0] + p[1]), lambda p: [3.0, 3.0],
                                  lambda p: np.zeros((2, 2)), dim=2)
    other = dataclasses.replace(bare, surface=tilted)
    expected = abs(res.pdot[i, 0] + res.pdot[i, 1]) / np.sqrt(2.0)
    assert other.report().values["impact_speed"] == pytest.approx(expected, rel=1e-12)


def test_never_touching_has_no_out_of_contact_time(planar3):
    """A force demanded without any contact: not 'lost' (never made) but the force error
    shows it; no end-of-run warning."""
    res = _quiet(planar3, _hybrid(planar3), None, duration=0.15)
    rep = res.report()
    assert "contact_lost" not in rep.values and "peak_force" not in rep.values
    assert rep.values["force_err_end"] == pytest.approx(res.diagnostics["f_F_d"][-1, 0])
    assert "force_err_end" in rep.flags


# ------------------------------------------------------------------ errors
def test_tangential_error_of_a_wrong_reference(planar3):
    # the reference starts 0.1 m along the wall from the tip
    ctrl = _hybrid(planar3, position=kdgc.Quintic([0.4, -0.3], [0.4, 0.4], 1.0))
    res = _quiet(planar3, ctrl, _wall(), duration=0.3)
    tang = res.diagnostics["tangent_err"]
    assert res.report(window=0.0).values["tangent_err_max"] == pytest.approx(0.1, abs=1e-6)
    rep = res.report()
    assert rep.values["tangent_err_max"] == pytest.approx(tang[_after(res)].max(), rel=1e-12)
    assert rep.values["tangent_err_max"] < 0.05  # converging: the window matters
    assert rep.flags == ("tangent_err_max",)
    assert res.report(bounds={"tangent_err_max": 0.01}).ok


def test_force_error_at_the_end(planar3):
    """0.03 s into a 40 N reference: the force is still rising; 5 % of 40 N > 1 N."""
    ctrl = _hybrid(planar3, force=kdgc.LSPB([40.0, 0.0], [50.0, 0.0], 1.0, 0.2))
    res, caught = _warned(planar3, ctrl, _wall(), duration=0.03)
    # a 40 N force step on the wall: the force overshoots to 72 N, 1.5 x 40 N is 60 N
    assert len(caught) == 1 and "the contact force peaked at" in str(caught[0].message)
    D = res.diagnostics
    rep = res.report()
    assert rep.values["force_err_end"] == pytest.approx(
        abs(D["f_F"][-1, 0] - D["f_F_d"][-1, 0]), rel=1e-12)
    assert rep.bounds["force_err_end"] == pytest.approx(0.05 * D["f_F_d"][-1, 0], rel=1e-12)
    assert rep.bounds["force_err_end"] > 1.9
    assert rep.flags == ("force_err_end", "peak_force")
    # the run is shorter than the window: the windowed values are not computed (not nan);
    # the effort is judged from t = 0
    for name in ("tangent_err_max", "force_err_max", "null_err_max"):
        assert name not in rep.values
    assert "effort_ratio_max" in rep.values and "effort_limit" in rep.values
    assert res.report(bounds={"force_err_end": None, "peak_force": None}).ok


def test_null_error_at_the_end(planar3):
    """A null velocity of 1 rad/s and K_n = 0: nothing removes it."""
    js = kdgc.decompose(planar3.compute(planar3.q0, np.zeros(3)))
    ctrl = kdgc.HybridController(planar3, None, kdgc.HybridGains(K_n=0.0),
                                 position=kdgc.ConstantReference([0.4, -0.4]), null=None, dt=DT)
    res = _quiet(planar3, ctrl, None, q0=planar3.q0, v0=js.N[:, 0], duration=0.05)
    rep = res.report()
    assert rep.values["null_err_end"] == pytest.approx(res.diagnostics["null_err"][-1],
                                                       rel=1e-12)
    assert rep.values["null_err_end"] == pytest.approx(1.0, rel=0.05)
    assert rep.flags == ("null_err_end",)
    # free space, no surface: no force, contact or impact values
    for name in ("force_err_end", "force_err_max", "contact_lost", "peak_force",
                 "impact_speed"):
        assert name not in rep.values


# ------------------------------------------------------------------ missing data
def test_missing_diagnostics_are_not_computed(planar3, clean, tmp_path):
    res = _quiet(planar3, lambda t, q, v, f: np.zeros(3), None, duration=0.2, dt=DT)
    rep = res.report()
    assert set(rep.values) == {"incomplete", "effort_ratio_max", "effort_limit"} and rep.ok
    assert rep.values["effort_limit"] == 0.0
    # a loaded result has no robot and no surface (but its effort limits: see below)
    loaded = kdgc.SimulationResult.load(clean.save(tmp_path / "run.npz"))
    a, b = loaded.report().values, clean.report().values
    assert set(a) == set(b)
    assert all(a[k] == b[k] for k in a)
    empty = dataclasses.replace(res, diagnostics={}, robot=None, surface=None,
                                effort_limit=None, meta={})
    rep = empty.report()
    assert rep.values == {} and rep.ok
    assert "no value could be computed" in str(rep)


def test_bad_arguments_raise_configuration_errors(clean):
    with pytest.raises(kdgc.ConfigurationError, match="unknown bound 'tangent'.*tangent_err_max"):
        clean.report(bounds={"tangent": 1.0})
    with pytest.raises(kdgc.ConfigurationError, match=r"bounds\['peak_force'\].*\[N\]"):
        clean.report(bounds={"peak_force": "high"})
    with pytest.raises(kdgc.ConfigurationError, match="bounds must be a dict"):
        clean.report(bounds=[("peak_force", 1.0)])
    for bad in (-0.1, float("nan"), True):
        with pytest.raises(kdgc.ConfigurationError, match="window"):
            clean.report(window=bad)
    with pytest.raises(kdgc.ConfigurationError, match="SimulationResult"):
        health_report({"t": clean.t})


# ------------------------------------------------------------------ printing
def test_report_prints_as_a_table(over_limit):
    res, _ = over_limit
    rep = res.report()
    text = str(rep)
    table, timing = text.split("\ntiming (")  # the loop's timing follows the table
    assert timing.startswith(f"{len(res.t)} cycles")
    lines = table.splitlines()
    assert lines[0] == "health report (settling window 0.1 s): FLAGGED: effort_limit"
    assert lines[1].split() == ["name", "value", "unit", "over", "bound", "status"]
    rows = {line.split()[0]: line.split() for line in lines[2:]}
    assert list(rows) == list(rep.values)
    for name, val in rep.values.items():
        row = rows[name]
        assert float(row[1]) == pytest.approx(val, rel=1e-3, abs=1e-12)
        assert row[2] == UNITS[name]
        # the span each value is taken over: the settling window for the tracking errors
        # only, named in the table
        assert row[3] == {"tangent_err_max": "t>=0.1s", "force_err_max": "t>=0.1s",
                          "null_err_max": "t>=0.1s", "force_err_end": "t=end",
                          "null_err_end": "t=end"}.get(name, "t>=0")
        bound = rep.bounds[name]
        if bound is None:
            assert row[4:] == ["-", "-"]
        else:
            assert row[4] == "<=" and float(row[5]) == pytest.approx(bound, rel=1e-3)
            assert row[6] == ("FLAG" if name in rep.flags else "ok")
    assert rows["effort_limit"][6] == "FLAG" and rows["tangent_err_max"][6] == "ok"
    ok = str(res.report(bounds={"effort_limit": None})).splitlines()[0]
    assert ok == "health report (settling window 0.1 s): ok"
    assert "t>=0.05s" in str(res.report(window=0.05))


# ------------------------------------------------------------------ runs that did not end
def _nan_after(ctrl, t_stop):
    """``ctrl`` until ``t_stop`` [s], then NaN torques (a controller blowing up)."""
    def call(t, q, v, f):
        tau = ctrl(t, q, v, f)
        return np.full_like(tau, np.nan) if t >= t_stop - 1e-12 else tau
    call.dt = ctrl.dt
    return call


def test_a_run_that_diverged_at_t0_is_not_ok(planar3):
    """Issue 23, item 4: a controller returning NaN at t = 0; the report said ok."""
    with pytest.raises(kdgc.SimulationDiverged) as exc:
        kdgc.simulate(planar3, lambda t, q, v, f: np.full(3, np.nan), _wall(), dt=DT,
                      duration=0.2)
    res = exc.value.result
    assert len(res.t) == 0 and res.meta["complete"] is False
    rep = res.report()
    assert not rep.ok and rep.flags == ("incomplete",)
    assert rep.values["incomplete"] == pytest.approx(0.2, abs=1e-12)  # nothing simulated
    assert "did not reach its end" in str(rep)
    assert res.dt == DT  # from meta (item 17): no sample to take it from


def test_a_run_that_stopped_midway_is_not_ok(planar3):
    """A kdgc controller blowing up at t = 0.15 s of a 0.3 s run: the samples so far are
    judged (in bounds) and the run is still not ok."""
    ctrl = _hybrid(planar3)
    with pytest.raises(kdgc.SimulationDiverged) as exc:
        kdgc.simulate(planar3, _nan_after(ctrl, 0.15), _wall(), duration=0.3)
    res = exc.value.result
    assert res.meta["complete"] is False and res.t[-1] == pytest.approx(0.149)
    rep = res.report()
    assert rep.flags == ("incomplete",) and not rep.ok
    assert rep.values["incomplete"] == pytest.approx(0.3 - 0.149, abs=1e-12)
    assert res.report(bounds={"incomplete": None}).ok  # the rest of the run was fine
    # the flag does not depend on the duration being known
    meta = {k: v for k, v in res.meta.items() if k != "duration"}
    again = dataclasses.replace(res, meta=meta).report()
    assert again.flags == ("incomplete",) and np.isnan(again.values["incomplete"])


def test_a_result_without_samples_is_judged_not_raised(clean):
    """Issue 23, item 17: a 0-sample result (with a kdgc controller's diagnostics) raised
    IndexError in .report() and in .dt."""
    empty = dataclasses.replace(
        clean, **{k: getattr(clean, k)[:0] for k in kdgc.SimulationResult._ARRAYS
                  if getattr(clean, k) is not None},
        diagnostics={k: v[:0] for k, v in clean.diagnostics.items()},
        meta=dict(clean.meta, complete=False))
    rep = empty.report()
    assert not rep.ok and rep.flags == ("incomplete",)
    assert rep.values == {"incomplete": pytest.approx(0.3, abs=1e-12)}
    assert empty.dt == DT and "0 samples" in repr(empty)
    bare = dataclasses.replace(empty, meta={})  # built by hand: nothing known
    assert bare.report().flags == ("incomplete",) and not bare.report().ok
    with pytest.raises(kdgc.KdgcError, match=r"0 sample\(s\) and no meta\['dt'\]"):
        _ = bare.dt
    one = dataclasses.replace(clean, **{k: getattr(clean, k)[:1] for k in ("t", "q", "v",
                              "tau", "p", "pdot", "f", "energy")}, meta={})
    with pytest.raises(kdgc.KdgcError, match=r"1 sample\(s\)"):
        _ = one.dt


# ------------------------------------------------------------------ saved and loaded
def test_a_loaded_run_keeps_its_effort_limits(over_limit, tmp_path):
    """Issue 23, item 5: the report of a loaded run lost effort_limit (no robot is saved):
    a run flagged only for its effort became ok."""
    res, _ = over_limit
    path = res.save(tmp_path / "over.npz")
    loaded = kdgc.SimulationResult.load(path)
    assert loaded.robot is None
    np.testing.assert_array_equal(loaded.effort_limit, [30.0, 30.0, 30.0])
    a, b = loaded.report(), res.report()
    assert a.flags == b.flags == ("effort_limit",) and not a.ok
    assert a.values == b.values and a.bounds == b.bounds
    # a result built without limits takes its robot's, and saves them
    bare = dataclasses.replace(res, effort_limit=None)
    again = kdgc.SimulationResult.load(bare.save(tmp_path / "bare.npz"))
    np.testing.assert_array_equal(again.effort_limit, res.robot.effort_limit)
    # a file written without them still loads (the effort is then not judged)
    with np.load(path) as z:
        kept = {k: z[k] for k in z.files if k != "effort_limit"}
    np.savez(tmp_path / "old.npz", **kept)
    old = kdgc.SimulationResult.load(tmp_path / "old.npz")
    assert old.effort_limit is None and "effort_limit" not in old.report().values
    # limits that do not fit the run are refused, not skipped
    for bad in ([30.0, 30.0], [30.0, np.nan, 30.0], [30.0, -1.0, 30.0]):
        np.savez(tmp_path / "bad.npz", **dict(kept, effort_limit=np.array(bad)))
        with pytest.raises(kdgc.KdgcError, match="effort_limit has shape"):
            kdgc.SimulationResult.load(tmp_path / "bad.npz")


# ------------------------------------------------------------------ start-up spikes
@pytest.fixture(scope="module")
def ur10():
    from kdgc.registry import example_robot_data_share

    share = example_robot_data_share()
    return kdgc.Robot.from_urdf(
        share / "example-robot-data/robots/ur_description/urdf/ur10_robot.urdf",
        tip_frame="tool0", task="position", package_dirs=[share],
        q0=[0.0, -1.2, 1.6, -1.97, -1.57, 0.0], load_visuals=False)


def test_a_force_step_on_the_surface_is_flagged_and_the_ramp_is_not(ur10):
    """Issue 23, item 6: a UR10 wiping a table at 15 N, the tip on the table at t = 0 and
    the force reference starting at 15 N: the force overshoots to 25.6 N within 1 ms,
    which the report hid (it skipped the first 0.1 s and did not bound the peak force);
    the table experiment's default ramp from zero (kdgc.experiments.validation) has no
    spike."""
    from kdgc.experiments.validation import table_setup

    ctrl, contact, q0, _ = table_setup(ur10, force=(15.0, 15.0), slide=(0.0, 0.1, 0.0))
    res, caught = _warned(ur10, ctrl, contact, q0=q0, duration=0.3)
    rep = res.report()
    fn = np.linalg.norm(res.f, axis=1)
    k = int(fn.argmax())
    assert res.t[k] < 0.01 and fn[k] > 1.5 * 15.0  # the start-up spike
    assert rep.flags == ("peak_force",) and rep.values["peak_force"] == pytest.approx(fn[k])
    assert rep.bounds["peak_force"] == pytest.approx(22.5)
    assert len(caught) == 1
    msg = str(caught[0].message)
    assert f"peaked at {fn[k]:.4g} N at t = {res.t[k]:.4g} s" in msg
    assert "ramp the force reference from zero" in msg
    # the recipe: the same wipe ramped from zero (table_setup's default start)
    ctrl, contact, q0, _ = table_setup(ur10, force=(0.0, 15.0), slide=(0.0, 0.1, 0.0))
    res = _quiet(ur10, ctrl, contact, q0=q0, duration=0.3)
    rep = res.report()
    assert rep.ok, str(rep)
    ramp = np.linalg.norm(res.f, axis=1)
    assert ramp.max() <= 1.05 * np.abs(res.diagnostics["f_F_d"]).max()
    assert rep.values["effort_limit"] < 0.3


@pytest.mark.slow
def test_a_sensor_bias_is_named_in_the_warning():
    """The Panda on a table, the tip at 0 N on it, a force sensor reading 5 N of pressing
    it does not apply (bias −5 N along z): the hybrid law pulls away, comes back and
    slams the table; the end-of-run warning names the likely cause, the observer's 5 N
    (median) of unexplained force, and the report has it (reported, not checked). The
    same run with an unbiased sensor: no unexplained force, no warning."""
    robot = kdgc.load_robot("panda", task="position", load_visuals=False)
    contact, controller = resting_on_a_table(robot)

    def run(bias):
        ctrl = controller()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            res = kdgc.simulate(robot, ctrl, contact, duration=0.6,
                                sensor=kdgc.ForceSensor(bias=[0.0, 0.0, bias]))
        return res, [str(w.message) for w in caught if issubclass(w.category, kdgc.KdgcWarning)]

    res, said = run(-5.0)
    rep = res.report()
    assert rep.values["force_unexplained"] == pytest.approx(5.0, abs=0.05)
    assert "force_unexplained" not in rep.flags  # (reported, not checked)
    assert any("sensor bias" in s and "5 N (median)" in s for s in said), said
    res, said = run(0.0)
    assert res.report().values["force_unexplained"] < 0.05
    assert not any("sensor bias" in s for s in said)
