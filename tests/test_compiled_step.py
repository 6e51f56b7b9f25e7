"""The compiled step as a user meets it: every configuration on it, inputs of any kind,
errors with the state kept, retuning, copies, threads, and the five defects it fixes
(each test here failed on the main branch before the one-step redesign)."""

from __future__ import annotations

import copy
import pickle
import threading

import numpy as np
import pytest

import kdgc
from kdgc.control import _layout


def planar(**kw):
    robot = kdgc.load_robot("planar3", load_visuals=False)
    base = dict(position=kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0),
                force=kdgc.LSPB([10.0], [50.0], 1.0, 0.2), null=kdgc.Manipulability(100.0))
    base.update(kw)
    return robot, kdgc.HybridController(robot, kdgc.Plane([0.4, 0.0], [1.0, 0.0]), **base)


def state_of(ctrl):
    return np.r_[ctrl._buf.state, ctrl._buf.record]


# ------------------------------------------------------------- every configuration
@pytest.mark.parametrize("kw", [
    {}, {"diagnostics": False}, {"singularity": "damped", "torque_limit": "urdf"},
    {"force_filter": 30.0, "contact_loss": kdgc.ContactLoss()}, {"tangential": None},
    {"tangential": kdgc.TangentialEstimate(5.0, observer=False)},
    {"position": lambda t: (np.array([0.4, -0.4 + 0.1 * t]), np.array([0.0, 0.1]),
                            np.zeros(2))},
    {"null": kdgc.JointPosture([0.0, 0.5, 0.5])}, {"use_Edot": False}])
def test_every_configuration_runs_the_compiled_step(kw):
    _, ctrl = planar(**kw)
    assert ctrl.step_path == "compiled" and ctrl.compiled_step


def test_numpy_backend_is_the_reference():
    _, ctrl = planar(backend="numpy")
    assert ctrl.step_path == "reference" and not ctrl.compiled_step


# ------------------------------------------------------------- bad input, kept state
@pytest.mark.filterwarnings("ignore:overflow encountered", "ignore:invalid value encountered")
@pytest.mark.parametrize("bad", ["t", "q", "v", "f", "shape", "list", "overflow"])
@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_rejects_bad_input_and_keeps_state(bad, backend):
    robot, ctrl = planar(backend=backend, force_filter=30.0)
    q, v, f = robot.q0.copy(), np.zeros(3), np.array([5.0, 0.0])
    ctrl(0.0, q, v, f)
    before = state_of(ctrl)
    t = 0.001
    if bad == "t":
        t = float("nan")
    elif bad == "shape":
        f = np.zeros(3)
    elif bad == "list":
        q = [0.0, 0.1]
    elif bad == "overflow":  # x·x overflows but every entry is finite: accepted
        v = np.array([1e200, 0.0, 0.0])
    else:
        {"q": q, "v": v, "f": f}[bad][1] = np.inf
    if bad == "overflow":
        with pytest.raises(kdgc.NonFiniteError, match="tau"):  # finite input, τ overflows
            ctrl(t, q, v, f)
    else:
        err = kdgc.ShapeError if bad in ("shape", "list") else kdgc.NonFiniteError
        name = {"shape": "f", "list": "q"}.get(bad, bad)
        with pytest.raises(err, match=f"'{name}'"):
            ctrl(t, q, v, f)
    np.testing.assert_array_equal(state_of(ctrl), before)


def test_raises_at_the_singularity_with_sigma_and_a_fix():
    robot, ctrl = planar()
    with pytest.raises(kdgc.SingularConfiguration, match="sigma_min.*singularity='damped'"):
        ctrl(0.0, np.zeros(3), np.zeros(3), np.zeros(2))


def test_a_reference_that_turns_nan_is_reported_by_name():
    robot, ctrl = planar(position=lambda t: (np.array([0.4, np.nan if t > 0.5 else 0.0]),
                                             np.zeros(2), np.zeros(2)))
    ctrl(0.0, robot.q0, np.zeros(3), np.zeros(2))
    before = state_of(ctrl)
    with pytest.raises(kdgc.NonFiniteError, match="position reference"):
        ctrl(0.6, robot.q0, np.zeros(3), np.zeros(2))
    np.testing.assert_array_equal(state_of(ctrl), before)


def test_a_surface_without_gradient_at_the_tip_is_a_surface_mismatch():
    robot = kdgc.load_robot("planar3", load_visuals=False)
    p0 = robot.compute(robot.q0, np.zeros(3)).p
    ball = kdgc.Sphere(p0, 0.2)  # the tip at the centre: no normal
    for backend in ("numba", "numpy"):
        ctrl = kdgc.HybridController(robot, ball, position=kdgc.ConstantReference(p0),
                                     backend=backend)
        with pytest.raises(kdgc.SurfaceMismatch, match="center"):
            ctrl(0.0, robot.q0, np.zeros(3), np.zeros(2))


# ------------------------------------------------------------- settings and state
@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_retuning_gains_keeps_the_state_and_acts(backend):
    robot, ctrl = planar(backend=backend)
    _, ref = planar(backend="numpy")
    q, v, f = robot.q0, np.full(3, 0.1), np.array([5.0, 0.0])
    for c in (ctrl, ref):
        c(0.0, q, v, f)
    z = ctrl.z_F
    tau_old = copy.deepcopy(ctrl)(0.001, q, v, f)
    for c in (ctrl, ref):
        c.gains = kdgc.HybridGains(K_F=30.0)
    np.testing.assert_array_equal(ctrl.z_F, z)
    tau = ctrl(0.001, q, v, f)
    assert not np.allclose(tau, tau_old)
    np.testing.assert_allclose(tau, ref(0.001, q, v, f), rtol=1e-10)
    with pytest.raises(kdgc.ConfigurationError, match="fixed at construction"):
        ctrl.position = kdgc.ConstantReference([0.4, 0.0])
    with pytest.raises(kdgc.ConfigurationError, match="HybridGains"):
        ctrl.gains = {"K_F": 3.0}
    with pytest.raises(kdgc.ConfigurationError, match="no setting 'params'"):
        ctrl.params = kdgc.ImpedanceParams()  # a misspelt setting is not silently kept


def test_state_properties_and_reset():
    robot, ctrl = planar(force_filter=50.0, contact_loss=kdgc.ContactLoss(),
                         tangential=kdgc.TangentialEstimate(20.0, observer=False))
    assert ctrl.in_contact is None and ctrl.f_filtered is None and ctrl.diagnostics == {}
    assert ctrl.f_tangential is None
    ctrl(0.0, robot.q0, np.zeros(3), np.array([20.0, 0.0]))
    assert ctrl.in_contact.tolist() == [True] and ctrl.f_filtered.tolist() == [20.0, 0.0]
    assert ctrl.f_tangential.tolist() == [0.0, 0.0]  # the wall's E_P is y
    assert "qdot_null" in ctrl.diagnostics and ctrl.diagnostics["in_contact"] == 1.0
    for k in range(1, 20):  # the filtered force decays below the contact threshold
        ctrl(0.001 * k, robot.q0, np.zeros(3), np.array([0.0, 0.0]))
    assert ctrl.in_contact.tolist() == [False] and ctrl.f_filtered[0] < 1.0
    ctrl.reset()
    assert ctrl.in_contact is None and ctrl.f_filtered is None and ctrl.diagnostics == {}
    assert ctrl.f_tangential is None
    assert not ctrl.z_P.any() and not ctrl.z_F.any() and not ctrl.z_n.any()


def test_diagnostics_keys_are_documented():
    import kdgc.control.diagnostics as D

    _, hyb = planar()
    hyb(0.0, hyb.robot.q0, np.zeros(3), np.zeros(2))
    for key in hyb.diagnostics:
        assert f"\n{key} " in D.__doc__, key
    with pytest.raises(KeyError, match="known"):
        hyb.diagnostics["nope"]


# ------------------------------------------------------------- the five defects
def test_defect1_numpy_backend_at_a_singular_pose_raises_or_damps():
    """numpy backend, no diagnostics, stretched arm: the numpy kernels returned
    τ ≈ 8e7 N m (and no SingularConfiguration) from a wrong σ bound."""
    robot = kdgc.load_robot("planar3", load_visuals=False)
    q, v = np.array([-0.05, 0.0, 0.0]), np.array([0.5, -0.3, 0.2])
    taus = {}
    for backend in ("numpy", "numba"):
        for mode in ("raise", "damped"):
            ctrl = kdgc.HybridController(robot, None, position=kdgc.ConstantReference([0.5, 0.0]),
                                         null=kdgc.Manipulability(10.0), diagnostics=False,
                                         singularity=mode, backend=backend)
            if mode == "raise":
                with pytest.raises(kdgc.SingularConfiguration):
                    ctrl(0.0, q, v, np.zeros(2))
            else:
                taus[backend] = ctrl(0.0, q, v, np.zeros(2))
    assert np.abs(taus["numpy"]).max() < 1e3
    np.testing.assert_allclose(taus["numba"], taus["numpy"], rtol=1e-10)


class Offset(kdgc.ConstantReference):
    def __call__(self, t):
        p, pd, pdd = super().__call__(t)
        return p + 0.05, pd, pdd


def test_defect2_a_subclass_of_a_shipped_reference_is_honoured():
    """encode_reference used isinstance: a subclass's __call__ was ignored (131-204 N m)."""
    robot = kdgc.load_robot("planar3", load_visuals=False)
    q = robot.q0
    p0 = robot.compute(q, np.zeros(3)).p
    taus = [kdgc.HybridController(robot, None, position=ref, diagnostics=d, backend=b)(
        0.0, q, np.zeros(3), np.zeros(2))
        for ref, d, b in ((Offset(p0), False, "numba"), (Offset(p0), True, "numba"),
                          (Offset(p0), True, "numpy"),
                          (kdgc.ConstantReference(p0 + 0.05), True, "numpy"))]
    for tau in taus[1:]:
        np.testing.assert_allclose(taus[0], tau, rtol=1e-10)
    stacked = kdgc.HybridController(robot, None, diagnostics=False, position=kdgc.StackedReference(
        Offset(p0[:1]), kdgc.ConstantReference(p0[1:] + 0.05)))(0.0, q, np.zeros(3), np.zeros(2))
    np.testing.assert_allclose(stacked, taus[0], rtol=1e-10)


def test_defect3_two_controllers_on_one_robot_in_two_threads():
    """The fast paths read robot.data, which the other thread overwrote."""
    robot = kdgc.load_robot("panda", task="position", load_visuals=False)
    s0 = robot.compute(robot.q0, np.zeros(7))
    ctrls = [kdgc.HybridController(robot, None, position=kdgc.ConstantReference(s0.p + dp),
                                   null=kdgc.Manipulability(10.0))
             for dp in (0.0, 0.05)]
    rng = np.random.default_rng(5)
    states = [(robot.q0 + 0.2 * rng.normal(size=7), rng.normal(size=7)) for _ in range(300)]
    twins = [copy.deepcopy(c) for c in ctrls]
    alone = [[c(0.0, q, v, np.zeros(3)) for q, v in states] for c in twins]
    got = [[], []]

    def run(i):
        for q, v in states:
            got[i].append(ctrls[i](0.0, q, v, np.zeros(3)))

    threads = [threading.Thread(target=run, args=(i,)) for i in (0, 1)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for i in (0, 1):
        np.testing.assert_array_equal(np.array(got[i]), np.array(alone[i]))


def test_defect4_controllers_deepcopy_and_pickle_and_continue_alike():
    """deepcopy raised TypeError (a module in the state); a copy sharing the plan gave 0."""
    robot, ctrl = planar(force_filter=40.0)  # (the default tangential observer)
    assert ctrl.tangential.observer
    rng = np.random.default_rng(2)
    inputs = [(0.001 * k, robot.q0 + 0.05 * rng.normal(size=3), rng.normal(size=3),
               np.array([20.0 * rng.random(), rng.normal()])) for k in range(12)]
    for args in inputs[:5]:
        ctrl(*args)
    copies = [copy.deepcopy(ctrl), pickle.loads(pickle.dumps(ctrl))]
    for args in inputs[5:]:
        tau = ctrl(*args)
        assert np.abs(tau).max() > 0
        for c in copies:
            np.testing.assert_array_equal(c(*args), tau)
    assert copies[0]._data is not ctrl._data and copies[0]._buf.B is not ctrl._buf.B
    assert ctrl._buf.obs[1] == 1.0 and ctrl._buf.obs[0] == 1.0  # the observer ran
    for c in copies:
        np.testing.assert_array_equal(c.f_tangential, ctrl.f_tangential)


@pytest.mark.parametrize("kind", ["readonly", "column", "float32", "list", "fortran"])
def test_defect5_inputs_of_any_layout_are_converted_not_compiled_for(kind):
    """np.frombuffer (read-only) or a column slice made numba compile again (6-12 s)."""
    from kdgc.control.backend import compiled_step

    robot, ctrl = planar()
    q = robot.q0
    ref = ctrl(0.0, q, np.zeros(3), np.zeros(2))
    ctrl.reset()
    if kind == "readonly":
        q2 = np.frombuffer(q.tobytes(), dtype=np.float64)
    elif kind == "column":
        q2 = np.column_stack([q, q])[:, 0]
    elif kind == "float32":
        q2 = q.astype(np.float32)
    elif kind == "list":
        q2 = q.tolist()
    else:
        q2 = np.asfortranarray(np.column_stack([q, q]))[:, 1]
    n_sig = len(compiled_step().signatures)
    tau = ctrl(0.0, q2, np.zeros(3), np.zeros(2))
    assert len(compiled_step().signatures) == n_sig == 1  # nothing compiled
    np.testing.assert_allclose(tau, ref, rtol=1e-4 if kind == "float32" else 1e-15)


def test_a_stale_cached_step_is_recompiled(monkeypatch, capsys):
    """A cached compiled step built from another layout is detected and rebuilt."""
    robot, ctrl = planar()
    q = robot.q0
    tau = ctrl(0.0, q, np.zeros(3), np.zeros(2))
    ctrl.reset()
    ctrl._I[_layout.I_STAMP] += 1  # as if the cached machine code had another stamp
    calls = []
    monkeypatch.setattr("kdgc.control.controllers.recompile_stale",
                        lambda: (calls.append(1), ctrl._I.__setitem__(_layout.I_STAMP,
                                                                      _layout.LAYOUT_STAMP)))
    np.testing.assert_array_equal(ctrl(0.0, q, np.zeros(3), np.zeros(2)), tau)
    assert calls == [1]


@pytest.mark.filterwarnings("ignore:overflow encountered", "ignore:invalid value encountered")
@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_a_force_reference_that_overflows_the_torque_is_named(backend):
    robot, ctrl = planar(force=kdgc.ConstantReference([1e308]), backend=backend)
    with pytest.raises(kdgc.NonFiniteError, match="force reference's value"):
        ctrl(0.0, robot.q0, np.zeros(3), np.zeros(2))
