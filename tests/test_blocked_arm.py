"""An arm that cannot move (brakes on, drives off, a joint blocked by something the model
does not know): the force estimates stay physical, the torque within the effort limits,
and the stuck-arm detector warns once and flags it (diagnostics, health report) within
0.1 s, on both steps alike. Each test failed on the main branch before the friction cone
and the detector (τ ran away to 3.5e13 N m, or NaN with the normal estimate)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import kdgc
from kdgc.control.laws import friction_cone, normal_band
from kdgc.experiments import paper, validation

BACKENDS = ["numba", "numpy"]


def _run_blocked(robot, ctrl, f, steps):
    """Call ``ctrl`` at the fixed q0 (the arm does not move) for ``steps`` periods: the peak
    |τ|/effort limit, the worst f̂_P/cone ratio, the first time flagged stuck, the
    KdgcWarnings."""
    ratio, cone, first = 0.0, 0.0, None
    E_F = ctrl.surface.k
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for k in range(steps + 1):
            t = k * ctrl.dt
            tau = ctrl(t, robot.q0, np.zeros(robot.nv), f)
            assert np.all(np.isfinite(tau))
            ratio = max(ratio, float(np.max(np.abs(tau) / robot.effort_limit)))
            D = ctrl.diagnostics
            f_n = np.linalg.norm(D["f_F"]) if E_F else 0.0
            f_P = ctrl.f_tangential
            if f_P is not None:
                # the sensor's normal force here is constant: f_F (with a NormalEstimate,
                # f̂_F) is within its band of it
                cone = max(cone, np.linalg.norm(f_P[:robot.position_dim])
                           / np.linalg.norm(f[:robot.position_dim]))
            if first is None and D["stuck"] == 1.0:
                first = t
            assert f_n < 1e3
    stuck_warnings = [w for w in caught if issubclass(w.category, kdgc.KdgcWarning)
                      and "does not move as commanded" in str(w.message)]
    return ratio, cone, first, stuck_warnings


def _paper(backend, torque_limit=None, normal=None):
    robot, ctrl, _ = paper.paper_setup("hybrid", tangential=kdgc.TangentialEstimate(),
                                       backend=backend, normal=normal)
    if torque_limit is not None:
        ctrl = kdgc.HybridController(robot, ctrl.surface, ctrl.gains, position=ctrl.position,
                                     force=ctrl.force, null=ctrl.null, backend=backend,
                                     torque_limit=torque_limit, normal=normal)
    return robot, ctrl


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("torque_limit", [None, "urdf"])
def test_the_issues_blocked_call_stays_bounded_and_is_reported(backend, torque_limit):
    """The issue's call: the paper's planar arm held at q0 for 1 s while the reference
    slides on (main: 3.5e13 N m at 1 s, f̂_P 224 N with torque_limit="urdf")."""
    robot, ctrl = _paper(backend, torque_limit)
    ratio, cone, first, warned = _run_blocked(robot, ctrl, np.array([10.0, 0.0]), 1000)
    assert ratio <= 1.0 + 1e-12  # within the effort limits, with or without torque_limit
    assert cone <= ctrl.tangential.mu_max * (1 + 1e-12)  # f̂_P in its friction cone
    assert first is not None and first <= 0.1
    assert len(warned) == 1  # once
    assert f"t = {first:g} s" in str(warned[0].message)


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_normal_estimate_of_a_blocked_arm_stays_near_the_sensor(backend):
    """With NormalEstimate the blocked call ended in NaN on main; the estimate stays within
    its band of the sensor's 10 N."""
    robot, ctrl = _paper(backend, normal=kdgc.NormalEstimate())
    band = ctrl.normal.band
    f_F = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", kdgc.KdgcWarning)
        for k in range(1001):
            tau = ctrl(k * 1e-3, robot.q0, np.zeros(3), np.array([10.0, 0.0]))
            assert np.all(np.abs(tau) <= robot.effort_limit)
            f_F.append(ctrl.diagnostics["f_F"][0])
    assert np.all(np.abs(np.array(f_F) - 10.0) <= band + 1e-9)
    assert ctrl.diagnostics["stuck"] == 1.0


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("torque_limit", [None, "urdf"])
def test_the_panda_blocked_on_its_table(backend, torque_limit):
    """The Panda of the table experiment held at q0 while its reference slides (main: 17 →
    1258 N m in 0.1 s)."""
    robot = kdgc.load_robot("panda", load_visuals=False)
    # the issue's run: its force starts at 10 N (the experiment now ramps it from zero:
    # then, with no torque_limit, τ reaches 1.11 times a limit at 19 ms, 1 ms before the
    # detector holds it; torque_limit="urdf" bounds it from the first step)
    ctrl, _, _, _ = validation.table_setup(robot, force=(10.0, 30.0))
    ctrl = kdgc.HybridController(robot, ctrl.surface, ctrl.gains, position=ctrl.position,
                                 force=ctrl.force, null=ctrl.null, backend=backend,
                                 torque_limit=torque_limit)
    ratio, cone, first, warned = _run_blocked(robot, ctrl, np.array([0.0, 0.0, -10.0]), 500)
    assert ratio <= 1.0 + 1e-12
    assert cone <= 1.0 + 1e-12
    assert first is not None and first <= 0.1
    assert len(warned) == 1


class _Locked:
    """The controller with joint ``j`` held at its start angle by a stiff spring-damper (a
    brake the model does not know)."""

    def __init__(self, ctrl, j, q0, stiffness=1e5, damping=1e3):
        self.ctrl, self.j, self.q_lock, self.K, self.D = ctrl, j, q0[j], stiffness, damping
        self.dt = ctrl.dt
        self.tau, self.f_P, self.f, self.stuck = [], [], [], []

    def reset(self):
        self.ctrl.reset()

    def __call__(self, t, q, v, f):
        tau = self.ctrl(t, q, v, f)
        self.tau.append(tau.copy())
        self.f_P.append(self.ctrl.f_tangential)
        self.f.append(np.asarray(f, dtype=float).copy())
        self.stuck.append(self.ctrl.diagnostics["stuck"])
        out = tau.copy()
        out[self.j] -= self.K * (q[self.j] - self.q_lock) + self.D * v[self.j]
        return out


@pytest.mark.parametrize("torque_limit", [None, "urdf"])
def test_a_simulated_joint_locked_by_a_stiff_spring(torque_limit):
    """The Panda table run with its shoulder (joint 2) locked by a 1e5 N m/rad spring."""
    robot = kdgc.load_robot("panda", load_visuals=False)
    # the issue's run, its force starting at 10 N (ramped from zero, the unexplained force
    # stays below the detector's 20 N until the slide's acceleration grows: flagged at
    # 0.40 s, the torques within the limits all along)
    ctrl, contact, q0, _ = validation.table_setup(robot, force=(10.0, 30.0))
    ctrl = kdgc.HybridController(robot, ctrl.surface, ctrl.gains, position=ctrl.position,
                                 force=ctrl.force, null=ctrl.null, torque_limit=torque_limit)
    locked = _Locked(ctrl, 1, q0)
    with pytest.warns(kdgc.KdgcWarning, match="does not move as commanded"):
        res = kdgc.simulate(robot, locked, contact, q0=q0, duration=0.5)
    tau = np.array(locked.tau)
    assert np.max(np.abs(tau) / robot.effort_limit) <= 1.0 + 1e-12
    for f_P, f in zip(locked.f_P, locked.f, strict=True):  # in the cone of the sensor
        assert np.linalg.norm(f_P) <= ctrl.tangential.mu_max * abs(f[2]) * (1 + 1e-12) + 1e-12
    stuck = np.array(locked.stuck)
    assert stuck.any() and res.t[np.argmax(stuck > 0.5)] <= 0.1  # flagged within 0.1 s


@pytest.mark.filterwarnings("ignore:the joint torques exceeded")  # (res.tau has the brake's)
def test_the_health_report_flags_a_stuck_run_and_not_a_good_one():
    robot = kdgc.load_robot("panda", load_visuals=False)
    ctrl, contact, q0, _ = validation.table_setup(robot)

    class Brake(kdgc.HybridController):
        """The Panda's shoulder locked by a stiff spring over 0.2 s ≤ t < 0.3 s (a
        subclass, so that the run keeps the controller's diagnostics)."""

        def __call__(self, t, q, v, f):
            tau = super().__call__(t, q, v, f).copy()
            if 0.2 <= t < 0.3:
                tau[1] -= 1e5 * (q[1] - self.__dict__["_q1"]) + 1e3 * v[1]
            else:
                self.__dict__["_q1"] = q[1]
            return tau

    kw = dict(position=ctrl.position, force=ctrl.force, null=ctrl.null)
    good = kdgc.simulate(robot, kdgc.HybridController(robot, ctrl.surface, ctrl.gains, **kw),
                         contact, q0=q0, duration=0.4)
    rep = good.report()
    assert rep.values["stuck_time"] == 0.0 and "stuck_time" not in rep.flags
    assert np.all(good.diagnostics["stuck"] == 0.0)
    assert np.max(good.diagnostics["f_unexplained"]) < kdgc.control.policies.STUCK_FORCE / 4
    with pytest.warns(kdgc.KdgcWarning, match="does not move as commanded"):
        bad = kdgc.simulate(robot, Brake(robot, ctrl.surface, ctrl.gains, **kw), contact,
                            q0=q0, duration=0.5)
    stuck = bad.diagnostics["stuck"]
    first = bad.t[np.argmax(stuck > 0.5)]
    assert stuck.any() and 0.2 < first <= 0.3  # flagged within 0.1 s of the lock
    # not a latch: once released, the arm moves as commanded and the flag drops
    assert np.all(stuck[bad.t >= 0.4] == 0.0)
    rep = bad.report()
    assert "stuck_time" in rep.flags and not rep.ok
    assert rep.values["stuck_time"] > 0.0 and rep.bounds["stuck_time"] == 0.0
    assert kdgc.simulation.report.UNITS["stuck_time"] == "s"


def test_reset_rearms_the_warning():
    robot, ctrl = _paper("numba")
    f = np.array([10.0, 0.0])
    for _ in range(2):
        with pytest.warns(kdgc.KdgcWarning, match="does not move as commanded"):
            for k in range(100):
                ctrl(k * 1e-3, robot.q0, np.zeros(3), f)
        ctrl.reset()


def test_friction_cone_and_normal_band():
    E_F = np.array([[1.0], [0.0], [0.0], [0.0], [0.0], [0.0]])
    f = np.array([-4.0, 1.0, 0.0, 0.0, 0.0, 0.0])  # |f_n| = 4 N
    f_P = np.array([0.0, 6.0, 8.0, 0.3, 0.0, 0.4])  # 10 N, 0.5 N m
    out = friction_cone(f_P, E_F, f, 0.5, 0.1, 3)
    np.testing.assert_allclose(out[:3], f_P[:3] * 0.2)  # scaled onto ‖·‖ = 0.5·4 N
    np.testing.assert_allclose(out[3:], f_P[3:] * 0.2 / 0.5)  # ‖·‖ = 0.5·0.1 m·4 N
    inside = np.array([0.0, 1.0, 0.0, 0.01, 0.0, 0.0])
    assert friction_cone(inside, E_F, f, 0.5, 0.1, 3) is inside  # unchanged
    np.testing.assert_allclose(friction_cone(f_P, E_F, f, 0.0, 0.1, 3), 0.0)
    out = normal_band(E_F, np.array([-20.0, 0, 0, 0, 0, 0]), f, 5.0)
    np.testing.assert_allclose(out, [-9.0, 0, 0, 0, 0, 0])


@pytest.mark.parametrize(("cls", "kw", "name"), [
    (kdgc.TangentialEstimate, {"mu_max": -0.1}, "mu_max"),
    (kdgc.TangentialEstimate, {"mu_max": float("nan")}, "mu_max"),
    (kdgc.TangentialEstimate, {"mu_max": True}, "mu_max"),
    (kdgc.TangentialEstimate, {"radius": -1.0}, "radius"),
    (kdgc.TangentialEstimate, {"radius": "5 cm"}, "radius"),
    (kdgc.NormalEstimate, {"band": 0.0}, "band"),
    (kdgc.NormalEstimate, {"band": float("inf")}, "band"),
    (kdgc.NormalEstimate, {"band": False}, "band"),
])
def test_bad_bounds_are_refused_by_name(cls, kw, name):
    with pytest.raises(kdgc.ConfigurationError, match=f"{cls.__name__}.{name}"):
        cls(**kw)
