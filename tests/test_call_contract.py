"""What a call of a controller may assume: one thread at a time (a second one is refused),
time going forward (a repeated t is a step at the same instant), and a rejected step's
message naming the entries at fault. Each test failed on the main branch: two threads gave
187 of 6000 wrong τ and nothing refused, Robot.compute from two threads gave wrong tip
positions, t going backwards was integrated again, and the compiled step's overflow said
"at index []"."""

from __future__ import annotations

import copy
import sys
import threading

import numpy as np
import pytest

import kdgc

BACKENDS = ["numba", "numpy"]


def _free_panda(backend="numba"):
    """A Panda controller in free space whose τ depends on (q, v) alone (no integral gain,
    no tangential feed-through): any interleaving of two calls shows in τ."""
    robot = kdgc.load_robot("panda", task="position", load_visuals=False)
    s0 = robot.compute(robot.q0, np.zeros(7))
    ctrl = kdgc.HybridController(robot, None, kdgc.HybridGains(I_P=0.0),
                                 position=kdgc.ConstantReference(s0.p + 0.05),
                                 null=kdgc.Manipulability(10.0), backend=backend)
    return robot, ctrl


@pytest.fixture
def fast_switching():
    """Switch threads every microsecond, so that two threads' calls overlap."""
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    yield
    sys.setswitchinterval(old)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_call_from_a_second_thread_while_one_runs_is_refused(backend):
    robot, ctrl = _free_panda(backend)
    q, v, f = robot.q0, np.zeros(7), np.zeros(3)
    tau = ctrl(0.0, q, v, f)
    before = ctrl._buf.B.copy()
    token = ctrl._token.pop()  # as if another thread were inside a call
    try:
        with pytest.raises(kdgc.ConcurrentCallError, match="own controller"):
            ctrl(1e-3, q, v, f)
        assert issubclass(kdgc.ConcurrentCallError, kdgc.KdgcError)
    finally:
        ctrl._token.append(token)
    np.testing.assert_array_equal(ctrl._buf.B[:ctrl._buf.I[kdgc.control._layout.I_W0]],
                                  before[:ctrl._buf.I[kdgc.control._layout.I_W0]])
    np.testing.assert_array_equal(ctrl(1e-3, q, v, f), tau)  # released: it runs again


@pytest.mark.usefixtures("fast_switching")
def test_one_controller_from_two_threads_refuses_or_is_right():
    """Every τ a thread gets is the one the controller gives alone (the overlapping calls,
    if the scheduler made any, were refused: the next test forces one)."""
    robot, ctrl = _free_panda()
    rng = np.random.default_rng(11)
    states = [(robot.q0 + 0.2 * rng.normal(size=7), rng.normal(size=7)) for _ in range(1500)]
    twin = copy.deepcopy(ctrl)
    alone = [twin(0.0, q, v, np.zeros(3)) for q, v in states]
    wrong, refused = [0, 0], [0, 0]

    def run(i):
        for k, (q, v) in enumerate(states):
            try:
                tau = ctrl(0.0, q, v, np.zeros(3))
            except kdgc.ConcurrentCallError:
                refused[i] += 1
                continue
            wrong[i] += not np.array_equal(tau, alone[k])

    threads = [threading.Thread(target=run, args=(i,)) for i in (0, 1)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert wrong == [0, 0]


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_a_call_while_another_runs_is_refused(backend):
    """A second thread calls while the first is inside the step (held there by a user's
    position reference, evaluated in Python): it is refused with ConcurrentCallError, the
    running call completes with the τ of a controller called alone."""
    import threading

    robot = kdgc.load_robot("panda", task="position", load_visuals=False)
    p0 = robot.compute(robot.q0, np.zeros(7)).p + 0.05
    inside, release = threading.Event(), threading.Event()

    def reference(t):
        if t > 0.0:  # (the construction's check at t = 0 runs freely)
            inside.set()
            assert release.wait(10.0)
        return p0, np.zeros(3), np.zeros(3)

    ctrl = kdgc.HybridController(robot, None, kdgc.HybridGains(I_P=0.0), position=reference,
                                 backend=backend)
    twin = kdgc.HybridController(robot, None, kdgc.HybridGains(I_P=0.0),
                                 position=lambda t: (p0, np.zeros(3), np.zeros(3)),
                                 backend=backend)
    out = {}
    first = threading.Thread(target=lambda: out.setdefault("tau", ctrl(1e-3, robot.q0,
                                                                       np.zeros(7),
                                                                       np.zeros(3))))
    first.start()
    assert inside.wait(10.0)
    try:
        with pytest.raises(kdgc.ConcurrentCallError):
            ctrl(1e-3, robot.q0, np.zeros(7), np.zeros(3))
    finally:
        release.set()
        first.join(10.0)
    assert np.array_equal(out["tau"], twin(1e-3, robot.q0, np.zeros(7), np.zeros(3)))


@pytest.mark.usefixtures("fast_switching")
def test_robot_compute_from_two_threads_is_right():
    robot = kdgc.load_robot("panda", task="position", load_visuals=False)
    rng = np.random.default_rng(12)
    qs = [robot.q0 + 0.3 * rng.normal(size=7) for _ in range(4000)]
    alone = np.array([robot.compute(q, np.ones(7)).p for q in qs])
    got = [None, None]

    def run(i):
        got[i] = np.array([robot.compute(q, np.ones(7)).p for q in qs])

    threads = [threading.Thread(target=run, args=(i,)) for i in (0, 1)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for i in (0, 1):
        np.testing.assert_array_equal(got[i], alone)
    # the robot (its lock) still copies and pickles
    import pickle

    for other in (copy.deepcopy(robot), pickle.loads(pickle.dumps(robot))):
        np.testing.assert_array_equal(other.compute(qs[0], np.ones(7)).p, alone[0])


@pytest.mark.parametrize("backend", BACKENDS)
def test_time_going_backwards_is_refused_and_a_repeated_t_is_a_step(backend):
    robot, ctrl = kdgc.experiments.paper.paper_setup("hybrid", backend=backend)[:2]
    q, v, f = robot.q0, np.zeros(3), np.array([10.0, 0.0])
    ctrl(0.0, q, v, f)
    ctrl(0.01, q, v, f)
    before = ctrl._buf.B[:ctrl._buf.I[kdgc.control._layout.I_W0]].copy()
    with pytest.raises(kdgc.ConfigurationError, match=r"t = 0\.005 s is before the previous "
                                                      r"call's t = 0\.01 s"):
        ctrl(0.005, q, v, f)
    np.testing.assert_array_equal(ctrl._buf.B[:ctrl._buf.I[kdgc.control._layout.I_W0]],
                                  before)  # rejected: the state is unchanged
    # a repeated t is another step at the same instant: the integrators advance by dt again
    z0 = ctrl.z_F
    ctrl(0.01, q, v, f)
    z1 = ctrl.z_F
    ctrl(0.01, q, v, f)
    np.testing.assert_allclose(ctrl.z_F - z1, z1 - z0, rtol=1e-12)
    assert np.linalg.norm(z1 - z0) > 0
    ctrl.reset()  # starts again, from any time
    ctrl(0.0, q, v, f)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_simulation_resets_the_clock(backend):
    """simulate() calls reset(): a controller used for one run can run another from t = 0."""
    robot, ctrl, contact = kdgc.experiments.paper.paper_setup("hybrid", backend=backend)
    for _ in range(2):
        kdgc.simulate(robot, ctrl, contact, duration=0.01)


@pytest.mark.filterwarnings("ignore:overflow encountered", "ignore:invalid value encountered")
def test_an_overflowing_torque_names_its_entries_on_both_steps():
    """The compiled step said "at index []"; it now names the entries as the numpy step."""
    msgs = []
    for backend in BACKENDS:
        robot = kdgc.load_robot("planar3", load_visuals=False)
        ctrl = kdgc.HybridController(robot, kdgc.Plane([0.4, 0.0], [1.0, 0.0]),
                                     position=kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0),
                                     force=kdgc.ConstantReference([10.0]), backend=backend)
        with pytest.raises(kdgc.NonFiniteError) as exc:
            ctrl(0.0, robot.q0, np.array([1e200, 0.0, 0.0]), np.zeros(2))
        msgs.append((str(exc.value), exc.value.indices))
    assert msgs[0] == msgs[1]
    assert msgs[0][1] and "index []" not in msgs[0][0]
