"""The control loop of kdgc.hardware and its safety layer, on kdgc's own engine behind the
robot interface (kdgc.hardware.SimulatedRobot): fast, no network. The Franka over
pylibfranka against franky-sim is in tests/test_franka.py."""

from __future__ import annotations

import time
import warnings

import numpy as np
import pinocchio as pin
import pytest
from cases import resting_on_a_table

import kdgc
from kdgc.hardware import HardwareError, RobotState, Safety, SafetyStop, SimulatedRobot, run


@pytest.fixture(scope="module")
def panda():
    return kdgc.load_robot("panda", task="position", load_visuals=False)


def _hold(robot, move=(0.0, 0.0, 0.0), duration=0.5):
    """An impedance controller moving the tip by ``move`` [m] from the start."""
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    ref = kdgc.Quintic(s0.p, s0.p + np.asarray(move), duration)
    return kdgc.ImpedanceController(robot, None, position=ref,
                                    null=kdgc.JointPosture(robot.q0, 2.0))


class Recording(SimulatedRobot):
    """A simulated robot that records the calls in order, and can fail or skip periods."""

    def __init__(self, *args, fail_read_at=None, skip_at=None, skip=0, adds_gravity=False,
                 adds=None, gravity_model=None, **kw):
        super().__init__(*args, **kw)
        self.events: list[str] = []
        self.fail_read_at, self.skip_at, self.skip = fail_read_at, skip_at, skip
        self.adds_gravity = adds_gravity
        # the model whose gravity the robot adds (its own: kdgc's unless given), and the one
        # it tells the loop of (gravity_model; None tells none)
        self._adds = self.robot.model if adds is None else adds
        self.gravity_model = gravity_model
        self._g = self._adds.createData()
        self.reads = 0

    def read_state(self):
        if self.fail_read_at is not None and self.reads == self.fail_read_at:
            raise ConnectionResetError("the robot's connection was closed")
        if self.skip_at is not None and self.reads == self.skip_at:
            self._k += self.skip  # the robot's clock moved on by `skip` periods unseen
        self.reads += 1
        self.events.append("read")
        return super().read_state()

    def write(self, tau):
        self.events.append("write")
        if self.adds_gravity:  # like a Franka: the robot adds g(q) to what is written
            tau = tau + pin.computeGeneralizedGravity(self._adds, self._g, self.q)
        super().write(tau)

    def stop(self):
        self.events.append("stop")


def _steps_ok(res, rate=1000.0, adds_gravity=False):
    """Every written torque within the rate limit from the first one, which ramps from
    zero on a robot that adds gravity, from g(q0) on one that does not."""
    tw = res.diagnostics["tau_written"]
    start = np.zeros(tw.shape[1]) if adds_gravity else pin.computeGeneralizedGravity(
        res.robot.model, res.robot.model.createData(), res.q[0])
    steps = np.abs(np.diff(np.vstack([start, tw]), axis=0))
    return steps.max() <= rate * res.dt * (1 + 1e-12)


def test_run_defaults_log_written_torque_timing_and_meta(panda):
    res = run(Recording(panda), _hold(panda, (0, 0.03, 0)), 0.3)
    assert isinstance(res, kdgc.SimulationResult) and res.meta["complete"]
    assert len(res.t) == 301 and np.allclose(np.diff(res.t), 1e-3)
    assert res.diagnostics["tau_written"].shape == (301, 7)
    assert _steps_ok(res)
    effort = panda.effort_limit
    assert np.all(np.abs(res.diagnostics["tau_written"]) <= effort + 1e-12)
    timing = res.meta["timing"]
    assert timing["cycles"] == 301 and timing["compute_p50"] > 0
    assert timing["compute_p50"] <= timing["compute_p99"] <= timing["compute_max"]
    assert res.meta["interface"] if "interface" in res.meta else res.meta["engine"] == "kdgc"
    assert "timing (301 cycles" in str(res.report())


def test_the_garbage_collector_is_held_during_a_run_and_restored(panda):
    import gc

    ctrl = _hold(panda, (0, 0.0, 0))
    seen = []

    def watching(t, q, v, f):
        seen.append(gc.isenabled())
        return ctrl(t, q, v, f)

    watching.dt = ctrl.dt
    assert gc.isenabled()
    run(Recording(panda), watching, 0.01)
    assert seen and not any(seen) and gc.isenabled()
    with pytest.raises(SafetyStop):
        run(Recording(panda), lambda t, q, v, f: np.full(7, np.nan), 0.01)
    assert gc.isenabled()


def test_first_command_ramps_from_zero(panda):
    """On a robot that adds gravity the controller's first τ − g(q) jumps (a 2 cm step of
    the reference): the writes climb 1 N m a cycle from zero. A robot that does not add
    gravity starts from g(q0), what holds it."""
    s0 = panda.compute(panda.q0, np.zeros(panda.nv))
    ctrl = kdgc.ImpedanceController(panda, None, position=kdgc.ConstantReference(
        s0.p + [0.0, 0.02, 0.0]), null=kdgc.JointPosture(panda.q0, 2.0))
    res = run(Recording(panda, adds_gravity=True), ctrl, 0.1)
    tw = res.diagnostics["tau_written"]
    data = panda.model.createData()
    g0 = pin.computeGeneralizedGravity(panda.model, data, panda.q0)
    assert np.abs(tw[0]).max() == pytest.approx(1.0)
    assert np.abs(res.tau[0] - g0).max() > 5.0  # the controller asked for more at once
    assert _steps_ok(res, adds_gravity=True)
    res = run(Recording(panda), ctrl, 0.1)
    first = res.diagnostics["tau_written"][0]
    assert np.abs(first - g0).max() == pytest.approx(1.0)


def test_rate_and_effort_limits_bound_what_is_written(panda):
    safety = Safety(rate=200.0, effort=5.0)
    res = run(Recording(panda, adds_gravity=True), _hold(panda, (0, 0.05, 0), 0.1), 0.05,
              safety=safety)
    tw = res.diagnostics["tau_written"]
    assert np.abs(tw).max() <= 5.0 + 1e-12
    assert np.abs(res.tau).max() > 5.0 and np.abs(tw).max() == pytest.approx(5.0)
    assert _steps_ok(res, rate=200.0, adds_gravity=True)


def test_gravity_is_taken_off_where_the_robot_adds_it(panda):
    """A robot that adds g(q) itself gets τ − g(q): the tip holds its place. Counting
    gravity twice (writing τ) or forgetting it (writing τ − 2g) would drop or lift it."""
    ctrl = _hold(panda)
    res = run(Recording(panda, adds_gravity=True), ctrl, 0.6)
    data = panda.model.createData()
    g = np.array([pin.computeGeneralizedGravity(panda.model, data, q).copy() for q in res.q])
    tw = res.diagnostics["tau_written"]
    late = res.t > 0.1  # after the ramp from zero
    assert np.allclose(tw[late][:-1], (res.tau - g)[late][:-1], atol=1e-9)
    assert np.linalg.norm(res.p[-1] - res.p[0]) < 2e-3
    # the same run on a robot that does not add gravity holds as well: the torque is τ
    res2 = run(Recording(panda), ctrl, 0.6)
    assert np.allclose(res2.diagnostics["tau_written"][late][:-1], res2.tau[late][:-1])


def _heavier_hand(robot, extra):
    """``robot``'s pinocchio model with ``extra`` [kg] more on its last link, at its joint."""
    model = pin.Model(robot.model)
    model.inertias[model.njoints - 1] += pin.Inertia(extra, np.zeros(3), np.eye(3) * 1e-4)
    return model


def test_the_robot_s_own_gravity_model_is_what_the_loop_takes_off(panda):
    """A robot that adds its own model's gravity (here 0.3 kg more on the last link than
    kdgc's) gets τ − g_robot(q) when the interface names that model (``gravity_model``),
    and the impedance hold keeps the tip; taking off kdgc's g(q) instead leaves the
    difference on the arm, a steady push the hold's stiffness answers with an offset."""
    own = _heavier_hand(panda, 0.3)
    told = run(Recording(panda, adds_gravity=True, adds=own, gravity_model=own),
               _hold(panda), 0.6)
    data = own.createData()
    g = np.array([pin.computeGeneralizedGravity(own, data, q).copy() for q in told.q])
    late = told.t > 0.1  # after the ramp from zero
    tw = told.diagnostics["tau_written"]
    assert np.allclose(tw[late][:-1], (told.tau - g)[late][:-1], atol=1e-9)
    untold = run(Recording(panda, adds_gravity=True, adds=own), _hold(panda), 0.6)
    off_told = np.linalg.norm(told.p[-1] - told.p[0])
    off_untold = np.linalg.norm(untold.p[-1] - untold.p[0])
    print(f"tip offset: told {off_told:.2e} m, untold {off_untold:.2e} m")
    # measured: told 1.2e-8 m, untold 9.4e-4 m
    assert off_told < 1e-6 and off_untold > 5e-4


def test_a_gravity_model_that_is_not_the_arm_s_is_refused(panda):
    for bad, match in ((np.zeros(7), "pinocchio.Model"),
                       (kdgc.load_robot("planar3").model, "nq = 3")):
        with pytest.raises(kdgc.KdgcError, match=match):
            run(Recording(panda, adds_gravity=True, gravity_model=bad), _hold(panda), 0.01)


class _NaNAfter:
    """A reference that returns NaN from t_bad on (a user's bug)."""

    def __init__(self, inner, t_bad):
        self.inner, self.t_bad = inner, t_bad
        self.dim = getattr(inner, "dim", None)

    def __call__(self, t):
        p, v, a = self.inner(t)
        if t >= self.t_bad:
            return np.full_like(p, np.nan), v, a
        return p, v, a


def test_nan_reference_is_a_safety_stop_after_the_damped_stop(panda):
    s0 = panda.compute(panda.q0, np.zeros(panda.nv))
    ref = _NaNAfter(kdgc.Quintic(s0.p, s0.p + [0.0, 0.05, 0.0], 0.5), 0.25)
    ctrl = kdgc.ImpedanceController(panda, None, position=ref,
                                    null=kdgc.JointPosture(panda.q0, 2.0))
    arm = Recording(panda)
    with pytest.raises(SafetyStop) as err:
        run(arm, ctrl, 0.5)
    e = err.value
    assert e.t == pytest.approx(0.25)
    assert "position reference" in e.cause  # the NonFiniteError names the reference
    # damped and stopped before the error reached us: stop was the last call
    assert arm.events[-1] == "stop" and arm.events.count("stop") == 1
    assert np.abs(arm.v).max() <= 0.05 + 1e-12
    assert e.result.meta["stop"]["damping_cycles"] >= 1
    assert len(e.result.t) == 250 and e.result.t[-1] == pytest.approx(0.249)
    assert np.all(np.isfinite(e.result.tau))


def test_controller_exception_is_a_safety_stop(panda):
    inner = _hold(panda)

    def ctrl(t, q, v, f):
        if t >= 0.1:
            raise RuntimeError("a bug in the user's controller")
        return inner(t, q, v, f)

    ctrl.dt = 1e-3
    arm = Recording(panda)
    with pytest.raises(SafetyStop, match="RuntimeError: a bug") as err:
        run(arm, ctrl, 0.3)
    assert isinstance(err.value.__cause__, RuntimeError)
    assert arm.events[-1] == "stop"
    assert len(err.value.result.t) == 100


def test_stall_once_is_counted_late_and_the_run_goes_on(panda):
    inner = _hold(panda)
    stalled = []

    def ctrl(t, q, v, f):
        if t >= 0.05 and not stalled:
            stalled.append(t)
            time.sleep(5e-3)
        return inner(t, q, v, f)

    ctrl.dt = 1e-3
    res = run(Recording(panda), ctrl, 0.1)
    assert res.meta["complete"] and res.meta["timing"]["late"] >= 1
    assert res.diagnostics["compute_time"].max() >= 5e-3


def test_missed_periods_are_counted_and_too_many_stop(panda):
    calm = Safety(budget=1.0)  # (no late cycle on a loaded machine: only the misses count)
    res = run(Recording(panda, skip_at=30, skip=4), _hold(panda), 0.1, safety=calm)
    assert res.meta["timing"]["missed"] == 4 and res.meta["timing"]["longest_missed_run"] == 4
    arm = Recording(panda, skip_at=30, skip=30)
    with pytest.raises(SafetyStop, match="watchdog: 30 periods"):
        run(arm, _hold(panda), 0.2, safety=calm)
    assert arm.events[-1] == "stop"


def test_contact_force_beyond_the_bound_stops():
    robot = kdgc.load_robot("planar3")
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    wall = kdgc.Plane([s0.p[0] + 0.002, 0.0], [1.0, 0.0])
    contact = kdgc.SpringDamperContact(wall, stiffness=5e3, damping=50.0)
    ctrl = kdgc.HybridController(robot, wall, position=kdgc.ConstantReference(s0.p),
                                 force=kdgc.LSPB([5.0], [40.0], 0.5, 0.1))
    arm = Recording(robot, contact)
    with pytest.raises(SafetyStop, match="contact force .* beyond the bound max_force = 20 N"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", kdgc.KdgcWarning)
            run(arm, ctrl, 1.0, safety=Safety(max_force=20.0))
    assert arm.events[-1] == "stop"


def test_the_guard_kernel_is_numpys_bounds_bit_for_bit_and_its_checks():
    """The loop's one compiled call per cycle (kdgc.simulation.safety.guard_kernel): the
    bounds equal numpy's np.minimum(np.maximum(...)) bit for bit (ties, signed zeros,
    neutral bounds), a non-finite τ is refused before anything is written, and the force
    bound is ‖f[:d]‖ ≤ max_force (a NaN force is beyond it)."""
    from kdgc.simulation import safety as sf

    kernel = sf.guard_kernel()
    assert kernel is not sf._guard_into_numpy  # (numba is installed by the test extra)
    rng = np.random.default_rng(3)
    for trial in range(300):
        n = 7
        tau = rng.normal(0, 30, n)
        tau[rng.random(n) < 0.2] = 0.0 if trial % 2 else -0.0
        offset = rng.normal(0, 5, n) if trial % 3 else np.zeros(n)
        prev = rng.normal(0, 30, n)
        low, high = -np.abs(rng.normal(20, 5, n)), np.abs(rng.normal(20, 5, n))
        step = np.abs(rng.normal(1, 0.5, n))
        if trial % 5 == 0:  # neutral bounds
            low, high, step = np.full(n, -np.inf), np.full(n, np.inf), np.full(n, np.inf)
        if np.isfinite(step[0]):
            tau[0] = prev[0] + step[0] + offset[0]  # a tie at the rate bound
        f = rng.normal(0, 10, 6)
        bound = float(np.linalg.norm(f[:3])) * (1.0 + (-1e-9 if trial % 4 == 0 else 1e-9))
        out_c, out_n = np.full(n, 7.0), np.full(n, 7.0)
        args = (tau, offset, prev, low, high, step, f, 3, bound, 0.5, 1.0, 0.0, 0.02)
        status_c, status_n = kernel(*args, out_c), sf._guard_into_numpy(*args, out_n)
        assert status_c == status_n == (sf.GUARD_FORCE if trial % 4 == 0 else sf.GUARD_OK)
        assert np.array_equal(out_c.view(np.int64), out_n.view(np.int64))
    for bad in (np.nan, np.inf, -np.inf):
        tau = np.ones(7)
        tau[4] = bad
        out = np.full(7, 7.0)
        z, inf = np.zeros(7), np.full(7, np.inf)
        assert (kernel(tau, z, z, -inf, inf, inf, np.zeros(6), 3, 1.0, 0.0, 1.0, 0.0, 1.0, out)
                == sf.GUARD_NONFINITE)
        assert np.all(out == 7.0)  # nothing written
    f = np.array([np.nan, 0, 0, 0, 0, 0])
    assert kernel(np.ones(7), z, z, -inf, inf, inf, f, 3, 1e9, 0.0, 1.0, 0.0, 1.0,
                  out) == sf.GUARD_FORCE
    assert kernel(np.ones(7), z, z, -inf, inf, inf, f, 0, 1e9, 0.0, 1.0, 0.0, 1.0,
                  out) == sf.GUARD_OK
    # the tip speed against its bound (inf: none; NaN: beyond)
    for speed, bound, status in ((1.0, 1.0, sf.GUARD_OK), (1.0 + 1e-12, 1.0, sf.GUARD_SPEED),
                                 (np.nan, 1.0, sf.GUARD_SPEED), (1e9, np.inf, sf.GUARD_OK)):
        args = (np.ones(7), z, z, -inf, inf, inf, np.zeros(6), 3, 1e9, speed, bound, 0.0, 1.0)
        assert kernel(*args, out) == sf._guard_into_numpy(*args, out) == status
    # the tip's penetration against its bound (inf: none; -inf: nothing to bound; NaN: beyond)
    for depth, bound, status in ((0.02, 0.02, sf.GUARD_OK), (0.02 + 1e-12, 0.02, sf.GUARD_DEPTH),
                                 (np.nan, 0.02, sf.GUARD_DEPTH), (-np.inf, 0.02, sf.GUARD_OK),
                                 (1e9, np.inf, sf.GUARD_OK)):
        args = (np.ones(7), z, z, -inf, inf, inf, np.zeros(6), 3, 1e9, 0.0, 1.0, depth, bound)
        assert kernel(*args, out) == sf._guard_into_numpy(*args, out) == status


class _ReturnsNaN:
    """A plain controller whose τ (returned, not raised) is NaN from ``t_bad`` on."""

    def __init__(self, inner, t_bad):
        self.inner, self.t_bad, self.dt = inner, t_bad, inner.dt

    def __call__(self, t, q, v, f):
        tau = self.inner(t, q, v, f)
        return np.full_like(tau, np.nan) if t >= self.t_bad else tau


def test_a_returned_nan_torque_is_a_damped_stop_and_never_written(panda):
    arm = Recording(panda, adds_gravity=True)
    with pytest.raises(SafetyStop, match="non-finite torque") as err:
        run(arm, _ReturnsNaN(_hold(panda), 0.1), 0.3)
    res = err.value.result
    assert arm.events[-1] == "stop" and len(res.t) == 100
    assert np.all(np.isfinite(res.diagnostics["tau_written"]))
    # without the safety layer (Safety.off() on a robot that adds gravity): the loop's
    # SimulationDiverged, with the run up to the bad sample
    arm = Recording(panda, adds_gravity=True)
    with pytest.raises(kdgc.SimulationDiverged) as err:
        run(arm, _ReturnsNaN(_hold(panda), 0.1), 0.3, safety=Safety.off())
    assert len(err.value.result.t) == 100 and arm.events[-1] == "stop"


class _BiasedSensor(SimulatedRobot):
    """A simulated arm whose force sensor reads ``bias`` [N] (world, added to the true
    force the robot applies): a wrist sensor not zeroed."""

    def __init__(self, *args, bias, **kw):
        super().__init__(*args, **kw)
        self.bias, self.true_force = np.asarray(bias, float), []

    def read_state(self):
        state = super().read_state()
        self.true_force.append(state.wrench[:3].copy())
        state.wrench = state.wrench + np.r_[self.bias, np.zeros(3)][:state.wrench.shape[0]]
        return state


def test_a_runaway_off_a_biased_sensor_is_stopped_before_it_strikes(panda):
    """The Panda resting on a table at 0 N, its sensor reading 5 N of pressing it does not
    apply, the force reference ramped 0 -> 10 N: the hybrid law pulls the tip off to bring
    the reading to 0 and brings it back at 3 m/s (701.6 N in kdgc.simulate). The safety
    layer's tip-speed bound (Safety.max_speed, 1 m/s) stops it in the air: no force above
    the bias's; without that bound the strike comes, stopped only by the force bound."""
    contact, controller = resting_on_a_table(panda)

    def attempt(safety):
        ctrl = controller()
        arm = _BiasedSensor(panda, contact, bias=[0.0, 0.0, -5.0])  # (pressing: -z)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", kdgc.KdgcWarning)
            with pytest.raises(SafetyStop) as err:
                run(arm, ctrl, 0.6, safety=safety)
        strike = max(np.linalg.norm(f) for f in arm.true_force)
        return err.value, strike, arm

    stop, strike, arm = attempt(Safety())
    assert "tip speed" in stop.cause and "max_speed = 1 m/s" in stop.cause, stop.cause
    assert strike < 1.0  # (the tip never came back onto the table)
    res = stop.result
    speed = np.linalg.norm(res.pdot[:, :3], axis=1)
    assert speed[:-1].max() <= 1.0 < speed[-1] + 0.05  # stopped at the first period past it
    assert arm.q is not None and np.abs(arm.v).max() <= Safety().stop_speed + 1e-12
    assert res.meta["safety"]["max_speed"] == 1.0
    stop, strike, _ = attempt(Safety(max_speed=None))
    assert "contact force" in stop.cause and strike > 100.0  # the strike


class _Watched(SimulatedRobot):
    """A simulated robot that keeps the highest contact force and the lowest tip height
    of every state it reads, the damped stop's included."""

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.peak, self.lowest = 0.0, np.inf

    def read_state(self):
        state = super().read_state()
        if state.wrench is not None:
            self.peak = max(self.peak, float(np.linalg.norm(state.wrench[:3])))
        tip = self.robot.compute(np.asarray(state.q), np.zeros(self.robot.nv)).p
        self.lowest = min(self.lowest, float(tip[2]))
        return state


def test_a_dive_into_a_surface_that_is_not_there_is_stopped_before_it_strikes(panda):
    """The Panda's table task told of a table through its tip where the real one is 8 cm
    lower: no force comes, the hybrid law pushes the tip on down, faster and faster. The
    penetration bound (Safety.max_penetration, 0.01 m, the kdgc step's own φ) stops it at
    1 cm, and the damped stop leaves it 4 cm down, the real table untouched; the speed
    bound alone stops it at 1 m/s, too late: the brake does not hold it before the table
    (806.6 N measured)."""
    contact, controller = resting_on_a_table(panda)
    p0 = panda.compute(panda.q0, np.zeros(panda.nv)).p
    lower = kdgc.SpringDamperContact(kdgc.Plane(p0 - [0.0, 0.0, 0.08], [0.0, 0.0, -1.0]),
                                     contact.stiffness, contact.damping)

    def attempt(safety):
        arm = _Watched(panda, lower)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", kdgc.KdgcWarning)
            with pytest.raises(SafetyStop) as err:
                run(arm, controller(), 1.0, safety=safety)
        return err.value, arm

    stop, arm = attempt(Safety())
    assert "inside the surface" in stop.cause and "max_penetration = 0.01 m" in stop.cause
    assert "with 0 N of contact force measured" in stop.cause, stop.cause
    phi = stop.result.diagnostics["phi"][:, 0]
    assert phi[:-1].max() <= 0.01 < phi[-1] + 1e-3  # stopped at the first period past it
    print(f"stopped at t = {stop.result.t[-1]:.3f} s; at rest {p0[2] - arm.lowest:.4f} m "
          f"down, the table's peak force {arm.peak:.1f} N")
    assert arm.peak == 0.0 and p0[2] - arm.lowest < 0.06  # (measured: 0.0405 m)
    assert stop.result.meta["safety"]["max_penetration"] == 0.01
    stop, arm = attempt(Safety(max_penetration=None))
    assert "tip speed" in stop.cause and arm.peak > 100.0, (stop.cause, arm.peak)
    # the penetration a kdgc step reports (its info block, O_DEPTH, both steps): the surface's
    # φ at the tip, the deepest over the force directions; -inf in free space
    rng = np.random.default_rng(1)
    table = contact.surface
    for backend in ("numba", "numpy"):
        ctrl = kdgc.HybridController(panda, table, position=kdgc.ConstantReference(p0),
                                     force=kdgc.ConstantReference([5.0]), backend=backend)
        free = kdgc.ImpedanceController(panda, None, position=kdgc.ConstantReference(p0),
                                        backend=backend)
        for i in range(5):
            q = panda.q0 + rng.normal(0, 0.1, 7)
            ctrl(1e-3 * i, q, np.zeros(7), np.zeros(3))
            free(1e-3 * i, q, np.zeros(7), np.zeros(3))
            p = panda.compute(q, np.zeros(7)).p
            assert ctrl._buf.info[kdgc.control._layout.O_DEPTH] == pytest.approx(
                float(table.phi(p)[0]), rel=1e-12, abs=1e-15)
            assert free._buf.info[kdgc.control._layout.O_DEPTH] == -np.inf


def test_the_tip_speed_is_bounded_for_any_controller_and_a_kdgc_steps_own(panda):
    """A plain callable controller (no step of kdgc's) throwing the arm: the loop computes
    the tip's speed from q, v and stops it past the bound. A kdgc controller's own speed
    (its step's info, both steps) is the tip's ‖J v‖."""
    g_data = panda.model.createData()

    def throw(t, q, v, f):
        return pin.computeGeneralizedGravity(panda.model, g_data, q) + [0, 30.0, 0, 0, 0, 0, 0]

    throw.dt = 1e-3
    arm = Recording(panda)
    with pytest.raises(SafetyStop, match="tip speed .* max_speed = 0.5 m/s") as err:
        run(arm, throw, 1.0, safety=Safety(max_speed=0.5, effort=None))
    speed = np.linalg.norm(err.value.result.pdot, axis=1)
    assert speed[:-1].max() <= 0.5 < speed[-1] + 0.05 and arm.events[-1] == "stop"
    rng = np.random.default_rng(0)
    data = panda.model.createData()
    for backend in ("compiled", "numpy"):
        ctrl = _hold(panda)
        if backend == "numpy":
            ctrl = kdgc.ImpedanceController(panda, None, position=ctrl.position,
                                            null=kdgc.JointPosture(panda.q0, 2.0),
                                            backend="numpy")
        for i in range(5):
            q = panda.q0 + rng.normal(0, 0.2, 7)
            v = rng.normal(0, 0.5, 7)
            ctrl(1e-3 * i, q, v, np.zeros(3))
            J = pin.computeFrameJacobian(panda.model, data, q, panda.tip_id,
                                         pin.LOCAL_WORLD_ALIGNED)
            assert ctrl._buf.info[kdgc.control._layout.O_SPEED] == pytest.approx(
                np.linalg.norm(J[:3] @ v), rel=1e-12, abs=1e-15)


class _Late(SimulatedRobot):
    """A simulated arm that applies each command a period late, as a Franka does (from its
    next 1 kHz cycle), reporting what it applied (``tau_applied``, Franka's tau_J_d) or
    not."""

    def __init__(self, *args, report: bool, **kw):
        super().__init__(*args, **kw)
        self.report, self.held, self.used = report, None, None

    def read_state(self):
        state = super().read_state()
        if self.report and self.used is not None:
            state.tau_applied = self.used.copy()
        return state

    def write(self, tau):
        self.used = np.array(tau) if self.held is None else self.held
        self.held = np.array(tau)
        super().write(self.used)


def test_a_command_applied_a_period_late_is_told_to_the_controller():
    """franky-sim's FR3 on MuJoCo, the table task with the friction observer, every command
    applied one period late: told the torque applied (RobotState.tau_applied, before its
    step), the controller tracks as without the delay; told the torque written, its
    residual observers read the difference as friction and the loop rings (the tip leaves
    its path by 0.6 mm). The same reporting took franky-sim
    runs from ringing in 2 of 3 to 7 of 7 on their path (docs/hardware.md)."""
    pytest.importorskip("franky_sim")
    from kdgc.experiments.validation import table_setup
    from kdgc.hardware import franky_sim

    fr3 = franky_sim.robot()
    task = dict(q0=fr3.q0, slide=(0.0, 0.1, 0.0), force=(0.0, 30.0), stiffness=1e4,
                damping=100.0, friction_compensation=kdgc.JointFriction(observer=True))
    out = {}
    for report in (True, False):
        ctrl, contact, _, _ = table_setup(fr3, "hybrid", **task)
        arm = _Late(fr3, contact, engine="mujoco", q0=fr3.q0, report=report)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", kdgc.KdgcWarning)
            res = run(arm, ctrl, 1.5, safety=Safety(max_force=None, max_speed=None))
        out[report] = (res.diagnostics["tangent_err"][res.t >= 0.1].max(),
                       bool(res.diagnostics["ringing"].any()))
    assert out[True][0] < 1e-4 and not out[True][1]  # (measured 6.9e-5 m)
    assert out[False][0] > 3e-4  # (6.3e-4 m; the ringing monitor fires at about 2 s)


def test_interface_failure_is_a_hardware_error_with_the_log(panda):
    arm = Recording(panda, fail_read_at=40)
    with pytest.raises(HardwareError, match="ConnectionResetError") as err:
        run(arm, _hold(panda), 0.1)
    assert len(err.value.result.t) == 40
    assert arm.events[-1] == "stop"


def test_simulate_is_the_loop_with_the_pass_through_safety():
    """kdgc.simulate and run(SimulatedRobot, safety=Safety.off()) are one loop: the
    same samples bit for bit; with the defaults on the paper's hybrid run (its torques
    stay within the planar arm's limits and rates) nothing is clipped either."""
    from kdgc.experiments.paper import paper_setup

    robot, ctrl, contact = paper_setup("hybrid")
    a = kdgc.simulate(robot, ctrl, contact, duration=0.2, dt=1e-3, substeps=10)
    b = run(SimulatedRobot(robot, contact, dt=1e-3, substeps=10), ctrl, 0.2,
            safety=Safety.off())
    for key in ("q", "v", "tau", "p", "pdot", "f", "energy"):
        assert np.array_equal(getattr(a, key), getattr(b, key)), key
    assert "tau_written" not in a.diagnostics and "timing" in a.meta
    assert a.diagnostics["compute_time"].shape == (201,)


def test_simulate_keeps_raising_simulation_diverged_on_nan_torque():
    robot = kdgc.load_robot("planar3")

    def ctrl(t, q, v, f):
        return np.full(3, np.nan) if t >= 0.01 else np.zeros(3)

    with pytest.raises(kdgc.SimulationDiverged) as err:
        kdgc.simulate(robot, ctrl, duration=0.05, dt=1e-3)
    assert len(err.value.result.t) == 10


@pytest.mark.parametrize("kw, match", [
    (dict(rate=-1.0), "rate must be finite and > 0"),
    (dict(effort="max"), "effort must be 'urdf'"),
    (dict(max_force=0.0), "max_force must be > 0"),
    (dict(max_missed=1.5), "max_missed must be an integer"),
    (dict(damping=[1.0, np.nan]), "damping must be finite"),
    (dict(damping="viscous"), "damping must be 'inertia'"),
    (dict(brake_time=0.0), "brake_time must be > 0"),
    (dict(max_speed=-1.0), "max_speed must be > 0"),
])
def test_bad_safety_settings_are_refused(kw, match):
    with pytest.raises(kdgc.ConfigurationError, match=match):
        Safety(**kw)


def test_bad_run_arguments_are_refused(panda):
    with pytest.raises(kdgc.ConfigurationError, match="robot interface"):
        run(object(), _hold(panda), 0.1)
    with pytest.raises(kdgc.ConfigurationError, match="not a multiple of dt"):
        run(Recording(panda), _hold(panda), 0.0105)
    with pytest.raises(kdgc.ConfigurationError, match="safety must be"):
        run(Recording(panda), _hold(panda), 0.1, safety={"rate": 1.0})

    class Wrong(Recording):
        def read_state(self):
            s = super().read_state()
            return RobotState(s.t, s.q, s.v, None, np.zeros(6), "tool")

    with pytest.raises(kdgc.ConfigurationError, match="frame 'tool'"):
        run(Wrong(panda), _hold(panda), 0.1)


def test_a_rate_limited_start_is_no_stuck_arm_for_the_observer(fr3):
    """The FR3 table task on MuJoCo behind the interface, Franka's rate limit on: the loop
    tells the controller the torque it let through (ctrl.applied), so the force observer
    does not read the limiter's clipping as a contact force (17 N of it at the first
    cycles without, 20 N for 20 ms is a stuck arm)."""
    from kdgc.experiments.validation import table_setup

    kw = dict(slide=(0.0, 0.1, 0.0), force=(0.0, 30.0), stiffness=1e4, damping=100.0)
    ctrl, contact, q0, _ = table_setup(fr3, "hybrid", **kw)
    res = run(SimulatedRobot(fr3, contact, engine="mujoco", q0=q0), ctrl, 0.3,
              safety=Safety())
    assert res.meta["complete"] and not res.diagnostics["stuck"].any()
    assert res.diagnostics["f_unexplained"].max() < 5.0

    class Deaf(type(ctrl)):  # the same law, not told what the limiter let through
        def applied(self, tau):
            pass

    deaf, contact, q0, _ = table_setup(fr3, "hybrid", **kw)
    deaf.__class__ = Deaf
    res = run(SimulatedRobot(fr3, contact, engine="mujoco", q0=q0), deaf, 0.3,
              safety=Safety())
    assert res.diagnostics["f_unexplained"].max() > 10.0
