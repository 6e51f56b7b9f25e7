"""The policies of the control step (kdgc.control.policies): what the controller does at a
singularity (SingularityPolicy, DampedLeastSquares), when the contact is lost (ContactLoss)
and with a torque limit (torque_limits), in closed loop and as bad input."""

from __future__ import annotations

import numpy as np
import pytest

import kdgc
from kdgc.control.policies import torque_limits
from kdgc.experiments import compute_metrics

WALL = kdgc.Plane([0.4, 0.0], [1.0, 0.0])


@pytest.fixture(scope="module")
def planar3():
    return kdgc.load_robot("planar3", load_visuals=False)


def _paper_hybrid(robot, **kw):
    gains = kw.pop("gains", kdgc.HybridGains())
    return kdgc.HybridController(
        robot, WALL, gains, position=kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0),
        force=kdgc.LSPB([10.0, 0.0], [50.0, 0.0], 1.0, 0.2), null=kdgc.Manipulability(100),
        **kw)


def raises(cls, fn, *args, **kwargs):
    """Call fn, expect ``cls`` (a KdgcError), return (error, message)."""
    with pytest.raises(cls) as exc:
        fn(*args, **kwargs)
    assert isinstance(exc.value, kdgc.KdgcError), type(exc.value)
    return exc.value, str(exc.value)


# ------------------------------------------------------------- singularities

def _to_stretch(robot, mode):
    # the target (0.55, -0.55) m lies beyond the reach 0.75 m: the arm stretches out
    return kdgc.HybridController(robot, None, position=kdgc.Quintic([0.4, -0.4], [0.55, -0.55],
                                                                    1.0),
                                 null=None, singularity=mode)


TAU_BOUND_DAMPED = 800.0  # [N m], measured peak 706 N m (URDF effort limit 1000 N m)


def test_damped_policy_keeps_tau_bounded_at_the_stretched_singularity(planar3):
    res = kdgc.simulate(planar3, _to_stretch(planar3, "damped"), None, duration=1.5)
    D = res.diagnostics
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.tau))
    assert np.abs(res.tau).max() < TAU_BOUND_DAMPED
    assert np.linalg.norm(res.p, axis=1).max() == pytest.approx(0.75, abs=1e-5)  # stretched
    assert D["damped"].max() == 1.0 and D["damping"].max() > 0.0
    assert D["cond_J"].max() > 1e3  # it really got close to the singularity
    assert D["damped"][0] == 0.0  # exact law away from it


def test_default_policy_raises_with_sigma_min(planar3):
    with pytest.raises(kdgc.SingularConfiguration, match=r"sigma_min = [0-9.e+-]+") as info:
        kdgc.simulate(planar3, _to_stretch(planar3, "raise"), None, duration=1.5)
    assert info.value.sigma_min / info.value.sigma_max < 1e-2
    assert "singularity='damped'" in str(info.value)


def test_singularity_policy_validation():
    with pytest.raises(kdgc.ConfigurationError, match="raise, damped"):
        kdgc.SingularityPolicy(mode="ignore")
    with pytest.raises(kdgc.ConfigurationError, match="blend"):
        kdgc.DampedLeastSquares(blend=1.5)


def test_damping_matches_the_exact_pseudo_inverse_away_from_singularities(planar3):
    s = planar3.compute(planar3.q0, np.zeros(3))
    exact = kdgc.decompose(s)
    damped = kdgc.decompose(s.J, s.Jdot, damping=kdgc.DampedLeastSquares())
    assert damped.damping == 0.0
    np.testing.assert_allclose(damped.J_pinv, exact.J_pinv, atol=1e-14)


def test_damped_pseudo_inverse_is_bounded():
    J = np.array([[1.0, 0.0, 0.0], [0.0, 1e-9, 0.0]])
    pol = kdgc.DampedLeastSquares(blend=0.05, max_factor=0.2)
    js = kdgc.decompose(J, np.zeros_like(J), damping=pol)
    assert js.damping == pytest.approx(0.2, rel=1e-6)
    assert np.linalg.norm(js.J_pinv, 2) <= 1.0 / (2 * js.damping) + 1e-12
    with pytest.raises(kdgc.SingularConfiguration):
        kdgc.decompose(J)


@pytest.mark.parametrize("threshold", [None, "a"])
def test_singularity_policy_threshold_of_the_wrong_type(threshold):
    _, msg = raises(kdgc.KdgcError, kdgc.SingularityPolicy, threshold=threshold)
    assert "threshold" in msg


def test_singularity_policy_threshold_message_gives_the_range():
    _, msg = raises(kdgc.ConfigurationError, kdgc.SingularityPolicy, threshold=2.0)
    assert "(0, 1)" in msg and "got 2.0" in msg


def test_singularity_policy_damping_must_be_a_damping():
    _, msg = raises(kdgc.ConfigurationError, kdgc.SingularityPolicy, mode="damped",
                    damping=0.1)
    assert "kdgc.DampedLeastSquares" in msg


def test_damping_blend_of_the_wrong_type():
    _, msg = raises(kdgc.KdgcError, kdgc.DampedLeastSquares, blend="x")
    assert "DampedLeastSquares.blend" in msg and "text" in msg
    _, msg = raises(kdgc.ConfigurationError, kdgc.DampedLeastSquares, blend=2.0)
    assert "0 < blend < 1" in msg and "blend = 2.0" in msg


# ------------------------------------------------------- contact loss, re-contact
APPROACH = 0.05  # [m/s]


RECONTACT_PEAK_BOUND = 100.0  # [N]; measured 82.5 N against f_d = 50 N


@pytest.fixture(scope="module")
def wall_removed(planar3):
    """Wall at 0.4 m removed at t = 0.5 s; another wall at 0.42 m appears at t = 0.6 s."""
    c1 = kdgc.SpringDamperContact(WALL, 1e5, 100.0, active=lambda t: t < 0.5)
    c2 = kdgc.SpringDamperContact(kdgc.Plane([0.42, 0.0], [1.0, 0.0]), 1e5, 100.0,
                                  active=lambda t: t >= 0.6)
    ctrl = _paper_hybrid(planar3, contact_loss=kdgc.ContactLoss(approach_speed=APPROACH))
    with pytest.warns(kdgc.KdgcWarning, match="contact"):  # the run says it lost the contact
        res = kdgc.simulate(planar3, ctrl, kdgc.Contacts(c1, c2), duration=1.5)
    assert "contact_lost" in res.report().flags
    return res


@pytest.mark.slow
def test_contact_loss_bounds_the_approach_speed(wall_removed):
    res = wall_removed
    t, D = res.t, res.diagnostics
    free = (t > 0.5) & (res.f[:, 0] == 0.0)
    assert free.sum() > 100  # it flew free for a while
    assert D["in_contact"][free].max() == 0.0
    t_back = t[(t > 0.6) & (res.f[:, 0] > 0.0)][0]  # first touch of the new wall
    flight = (t > 0.5) & (t < t_back)
    assert D["rdot_F"][flight].max() < APPROACH  # speed along E_F stays below v_app
    assert res.p[t > 0.5, 0].max() < 0.42 + 0.002  # never runs far through the new wall
    assert np.all(np.isfinite(res.tau))


@pytest.mark.slow
def test_recontact_peak_force_is_bounded(wall_removed):
    res = wall_removed
    t = res.t
    back = t >= 0.6
    assert res.f[back, 0].max() > 40.0  # it did touch the new wall
    assert res.f[back, 0].max() < RECONTACT_PEAK_BOUND
    assert res.f[-1, 0] == pytest.approx(50.0, abs=0.1)  # force loop resumed, no wind-up


@pytest.mark.slow
def test_without_contact_loss_policy_the_arm_flies_off(planar3):
    c1 = kdgc.SpringDamperContact(WALL, 1e5, 100.0, active=lambda t: t < 0.5)
    ctrl = _paper_hybrid(planar3)
    try:
        res = kdgc.simulate(planar3, ctrl, c1, duration=0.7)
    except kdgc.SimulationDiverged:
        return
    assert res.diagnostics["rdot_F"][res.t > 0.5].max() > 10 * APPROACH


def test_contact_loss_validation():
    with pytest.raises(kdgc.ConfigurationError, match="approach_speed"):
        kdgc.ContactLoss(approach_speed=0.0)
    with pytest.raises(kdgc.ConfigurationError, match="ramp must be a finite number >= 0"):
        kdgc.ContactLoss(ramp=-0.1)
    for bad in (np.inf, np.nan):
        with pytest.raises(kdgc.KdgcError, match="ramp"):
            kdgc.ContactLoss(ramp=bad)
    assert kdgc.ContactLoss().ramp == 0.0


@pytest.mark.slow
def test_a_ramp_after_contact_takes_the_overshoot_out(planar3, wall_removed):
    """The wall removed and another one appearing 2 cm further (the fixture's run), with
    ContactLoss(ramp=0.1): after the re-contact the reference the loop meets is
    f_0 + w (f_d − f_0), w = 3s² − 2s³, f_0 the largest force read since engaging (at
    least the threshold, at most f_d: the recorded reference, to 1e-12), the contact held
    through the blend, and the peak force is the impact's (55.4 N, the tip meeting the
    wall at 5 cm/s) where the step to f_d overshot to 82.5 N; both steps give the same run
    (τ to 1e-10)."""
    c1 = kdgc.SpringDamperContact(WALL, 1e5, 100.0, active=lambda t: t < 0.5)
    c2 = kdgc.SpringDamperContact(kdgc.Plane([0.42, 0.0], [1.0, 0.0]), 1e5, 100.0,
                                  active=lambda t: t >= 0.6)
    cl = kdgc.ContactLoss(approach_speed=APPROACH, ramp=0.1)
    runs = {}
    for backend in ("numpy", "numba"):  # (numba: the compiled step, or an error)
        ctrl = _paper_hybrid(planar3, contact_loss=cl, backend=backend)
        with pytest.warns(kdgc.KdgcWarning, match="contact"):
            runs[backend] = kdgc.simulate(planar3, ctrl, kdgc.Contacts(c1, c2), duration=1.5)
    ref = runs["numpy"].tau  # both steps give the same run
    assert np.abs(runs["numba"].tau - ref).max() <= 1e-10 * np.abs(ref).max()
    res = runs["numba"]
    t, D = res.t, res.diagnostics
    inc = np.ravel(D["in_contact"]) > 0.5
    back = np.flatnonzero(inc[1:] & ~inc[:-1] & (t[1:] >= 0.6))[0] + 1  # the new wall
    assert inc[back:].all()  # engaged from there on
    s = np.clip((t[back:] - t[back]) / cl.ramp, 0.0, 1.0)
    w = s * s * (3.0 - 2.0 * s)
    f_d = np.array([ctrl.force(x)[0][0] for x in t[back:]])  # the reference, along E_F
    f_0 = np.maximum(cl.threshold, np.maximum.accumulate(np.ravel(D["f_F"])[back:]))
    start = np.minimum(f_0, f_d)
    np.testing.assert_allclose(np.ravel(D["f_F_d"])[back:], start + w * (f_d - start),
                               rtol=0, atol=1e-12)
    peak, step = res.f[back:, 0].max(), wall_removed.f[t >= 0.6, 0].max()
    assert peak < 60.0 and step > 75.0  # measured 55.4 N (the impact's), 82.5 N
    assert res.f[-1, 0] == pytest.approx(50.0, abs=0.1)




# -------------------------------------------------------------- torque limits
@pytest.mark.slow
def test_torque_saturation_reported():
    robot = kdgc.load_robot("panda", load_visuals=False)
    s = robot.compute(robot.q0, np.zeros(7))
    table = kdgc.Plane(s.p, [0.0, 0.0, -1.0])
    # kappa = 100: the initial null error times K_n exceeds joint 2's effort limit
    # (docs/conventions.md §4)
    ctrl = kdgc.HybridController(robot, table, position=kdgc.Quintic(s.p, s.p + [0, 0.2, 0], 1),
                                 force=kdgc.LSPB([10.0], [30.0], 1.0, 0.2),
                                 null=kdgc.Manipulability(100.0), torque_limit="urdf")
    res = kdgc.simulate(robot, ctrl, kdgc.SpringDamperContact(table), duration=0.2)
    lim = robot.effort_limit
    assert np.all(np.abs(res.tau) <= lim + 1e-12)
    D = res.diagnostics
    assert D["saturated"][0] >= 1 and D["tau_cmd_max"][0] > lim.min()
    m = compute_metrics(res, effort_limit=lim)
    assert 0.0 < m["saturated_fraction"] < 0.5
    assert max(m["tau_limit_ratio"]) <= 1.0 + 1e-12


def test_torque_limit_validation(planar3):
    with pytest.raises(kdgc.ConfigurationError, match="torque limits"):
        _paper_hybrid(planar3, torque_limit=[-1.0, 1.0, 1.0])
    with pytest.raises(kdgc.ConfigurationError, match="'urdf'"):
        _paper_hybrid(planar3, torque_limit="max")


def test_torque_limit_of_the_wrong_length(planar3):
    err, msg = raises(kdgc.ShapeError, torque_limits, planar3, [1.0, 2.0])
    assert err.expected == (3,) and err.got == (2,)
    assert "3 values" in msg and "'torque_limit'" in msg


def test_torque_limit_not_numeric(planar3):
    _, msg = raises(kdgc.ConfigurationError, torque_limits, planar3, [1.0, "x", 2.0])
    assert "torque_limit" in msg and "3 numbers" in msg


def test_torque_limit_scalar_and_per_joint_still_work(planar3):
    np.testing.assert_array_equal(torque_limits(planar3, 5.0), [5.0, 5.0, 5.0])
    np.testing.assert_array_equal(torque_limits(planar3, [1, 2, 3]), [1.0, 2.0, 3.0])


NO_LIMITS_URDF = """<?xml version="1.0"?>
<robot name="nolimits">
  <link name="base"/>
{links}
  <link name="tip"/>
  <joint name="j1" type="continuous"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/></joint>
  <joint name="j2" type="continuous"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.5 0 0"/><axis xyz="0 0 1"/></joint>
  <joint name="j3" type="continuous"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.5 0 0"/><axis xyz="0 0 1"/></joint>
  <joint name="jt" type="fixed"><parent link="l3"/><child link="tip"/>
    <origin xyz="0.2 0 0"/></joint>
</robot>
"""


_LINK = ('  <link name="{}"><inertial><origin xyz="0.2 0 0"/><mass value="1"/><inertia '
         'ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial></link>')


def test_torque_limit_urdf_without_effort_limits(tmp_path):
    path = tmp_path / "nolimits.urdf"
    path.write_text(NO_LIMITS_URDF.format(
        links="\n".join(_LINK.format(f"l{i}") for i in (1, 2, 3))))
    robot = kdgc.Robot.from_urdf(path, tip_frame="tip", task="xy", load_visuals=False)
    assert not np.any(np.isfinite(robot.effort_limit))
    _, msg = raises(kdgc.ConfigurationError, torque_limits, robot, "urdf")
    assert "no (finite, positive) effort limit" in msg and "j1, j2, j3" in msg
    assert "torque_limit=[...] in N m" in msg and "3 values" in msg
    np.testing.assert_array_equal(torque_limits(robot, [1.0, 2.0, 3.0]), [1.0, 2.0, 3.0])


def test_torque_limit_urdf_with_effort_limits_still_works(planar3):
    np.testing.assert_array_equal(torque_limits(planar3, "urdf"), planar3.effort_limit)


@pytest.mark.parametrize("lim", [True, [1.0, 2.0 + 1j, 3.0], {"a": 1}])
def test_torque_limit_of_the_wrong_type(planar3, lim):
    _, msg = raises(kdgc.ConfigurationError, torque_limits, planar3, lim)
    assert "3 numbers (one per joint)" in msg
