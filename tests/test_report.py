"""The health report of a run (kdgc.simulation.report, SimulationResult.report) and simulate's
end-of-run warning: purpose-built runs of the planar arm against the paper's wall,
each putting one checked value out of bounds; every value is held to the number
computed here from the run's own arrays."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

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
    assert v["effort_ratio_max"] == pytest.approx(np.abs(res.tau).max() / lim, rel=1e-12)
    assert v["effort_limit"] == pytest.approx(np.abs(res.tau[after]).max() / lim, rel=1e-12)
    assert v["effort_limit"] < v["effort_ratio_max"]  # the window excludes the start
    assert v["contact_lost"] == 0.0 and v["saturated_fraction"] == 0.0
    # the bounds used: the defaults, force_err_end max(1 N, 5 % of the demanded force)
    assert rep.bounds["tangent_err_max"] == 1e-3 and rep.bounds["null_err_end"] == 0.1
    assert rep.bounds["effort_limit"] == 1.0 and rep.bounds["contact_lost"] == 0.01
    assert rep.bounds["force_err_end"] == max(1.0, 0.05 * abs(D["f_F_d"][-1, 0]))
    assert rep.bounds["peak_force"] is None and rep.bounds["impact_speed"] is None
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
    ratio = np.abs(res.tau[_after(res)]).max() / lim
    assert rep.values["effort_limit"] == pytest.approx(ratio, rel=1e-12) and ratio > 1.2
    assert rep.values["effort_ratio_max"] == pytest.approx(np.abs(res.tau).max() / lim)
    # one warning, at this file's call of simulate, with the numbers and the remedies
    assert len(caught) == 1
    w = caught[0]
    assert w.filename == __file__
    msg = str(w.message)
    assert "effort limits" in msg and f"{ratio:.3g}" in msg
    j = int(np.abs(res.tau[_after(res)]).max(axis=0).argmax())
    assert f"'{res.robot.joint_names[j]}'" in msg
    assert "torque_limit='urdf'" in msg and "kdgc.HybridGains.fit" in msg
    assert "lost the contact" not in msg


def test_effort_limits_of_inf_or_zero_are_skipped(over_limit):
    res, _ = over_limit
    tau = np.abs(res.tau)
    other = dataclasses.replace(res, robot=_robot([np.inf, 0.0, 30.0]))
    v = other.report().values
    assert v["effort_ratio_max"] == pytest.approx(tau[:, 2].max() / 30.0, rel=1e-12)
    assert v["effort_limit"] == pytest.approx(tau[_after(res), 2].max() / 30.0, rel=1e-12)
    none = dataclasses.replace(res, robot=_robot([np.inf, 0.0, np.inf]))
    rep = none.report()
    assert "effort_limit" not in rep.values and "effort_ratio_max" not in rep.values
    assert rep.ok


def test_the_warning_names_the_joint_over_its_limit_after_the_window(over_limit):
    res, _ = over_limit
    tau = np.abs(res.tau)
    after = _after(res)
    # limits for which the worst joint over the run (the third, at the start) is not the
    # worst after the window (the second)
    lim = np.array([1e4, 0.98 * tau[after, 1].max(), 0.9 * tau[:, 2].max()])
    assert tau[after, 2].max() < lim[2] < tau[:, 2].max()
    other = dataclasses.replace(res, robot=_robot(lim))
    rep = other.report()
    assert rep.flags == ("effort_limit",)
    msg = kdgc.simulation.report.warning_message(other, rep)
    names = res.robot.joint_names
    assert f"joint '{names[1]}'" in msg and f"'{names[2]}'" not in msg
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
    res = _quiet(planar3, ctrl, _wall(), duration=0.03)
    D = res.diagnostics
    rep = res.report()
    assert rep.values["force_err_end"] == pytest.approx(
        abs(D["f_F"][-1, 0] - D["f_F_d"][-1, 0]), rel=1e-12)
    assert rep.bounds["force_err_end"] == pytest.approx(0.05 * D["f_F_d"][-1, 0], rel=1e-12)
    assert rep.bounds["force_err_end"] > 1.9
    assert rep.flags == ("force_err_end",)
    # the run is shorter than the window: the windowed values are not computed (not nan)
    for name in ("tangent_err_max", "force_err_max", "null_err_max", "effort_limit"):
        assert name not in rep.values
    assert "effort_ratio_max" in rep.values
    assert res.report(bounds={"force_err_end": None}).ok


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
    assert set(rep.values) == {"effort_ratio_max", "effort_limit"} and rep.ok
    assert rep.values["effort_limit"] == 0.0
    # a loaded result has no robot and no surface
    loaded = kdgc.SimulationResult.load(clean.save(tmp_path / "run.npz"))
    a, b = loaded.report().values, clean.report().values
    assert set(a) == set(b) - {"effort_ratio_max", "effort_limit"}
    assert all(a[k] == b[k] for k in a)
    empty = dataclasses.replace(res, diagnostics={}, robot=None, surface=None)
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
    assert lines[0] == "health report (window 0.1 s): FLAGGED: effort_limit"
    assert lines[1].split() == ["name", "value", "unit", "bound", "status"]
    rows = {line.split()[0]: line.split() for line in lines[2:]}
    assert list(rows) == list(rep.values)
    for name, val in rep.values.items():
        row = rows[name]
        assert float(row[1]) == pytest.approx(val, rel=1e-3, abs=1e-12)
        assert row[2] == UNITS[name]
        bound = rep.bounds[name]
        if bound is None:
            assert row[3:] == ["-", "-"]
        else:
            assert row[3] == "<=" and float(row[4]) == pytest.approx(bound, rel=1e-3)
            assert row[5] == ("FLAG" if name in rep.flags else "ok")
    assert rows["effort_limit"][5] == "FLAG" and rows["tangent_err_max"][5] == "ok"
    ok = str(res.report(bounds={"effort_limit": None})).splitlines()[0]
    assert ok == "health report (window 0.1 s): ok"
