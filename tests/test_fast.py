"""The compiled fast path gives the same τ as the numpy reference implementation."""

from __future__ import annotations

import numpy as np
import pytest
from cases import NULLS, STEP_CASES, assert_same_steps, step_controllers

import kdgc
from kdgc.fast import numba_available, resolve_backend

pytestmark = pytest.mark.skipif(not numba_available(),
                                reason="numba not installed: pip install 'kdgc[fast]'")

CASES = STEP_CASES


@pytest.mark.parametrize("law", ["hybrid", "impedance"])
@pytest.mark.parametrize("null", list(NULLS))
@pytest.mark.parametrize("case", range(len(CASES)))
def test_same_tau_as_numpy(case, null, law):
    name, task, surf_f = CASES[case]
    for diagnostics in (False, True):
        robot, (ref, fast) = step_controllers(name, task, surf_f(), null, law,
                                              [("numpy", diagnostics), ("numba", diagnostics)])
        assert ref.backend == "numpy" and fast.backend == "numba"
        assert_same_steps(robot, ref, fast, case)


def test_backend_selection():
    assert resolve_backend("auto") == "numba"
    with pytest.raises(kdgc.ConfigurationError, match="auto, numpy, numba"):
        resolve_backend("cuda")


PLAN_CASES = [
    ("planar3", "xy", lambda: kdgc.Plane([0.4, 0.0], [1.0, 0.0])),
    ("planar3", "xy", lambda: None),
    ("panda", "position", lambda: kdgc.Plane([0, 0, 0.3], [0, 0, -1])),
    ("panda", "pose", lambda: kdgc.Plane([0, 0, 0.3], [0, 0, -1])),
    ("xarm7", "position", lambda: kdgc.Intersection(kdgc.Plane([0, 0, 0.4], [0, 0, -1]),
                                                    kdgc.Plane([0.4, 0, 0], [1, 0, 0]))),
]


PLAN_PAIRS = [(i, False) for i in range(len(PLAN_CASES))] + [
    (i, True) for i, c in enumerate(PLAN_CASES) if c[1] == "pose"]  # HoldOrientation: pose only


@pytest.mark.parametrize("law", ["hybrid", "impedance"])
@pytest.mark.parametrize("null", list(NULLS))
@pytest.mark.parametrize(("case", "hold"), PLAN_PAIRS)
def test_compiled_step_same_tau_as_numpy(case, hold, null, law):
    """The whole step compiled (no diagnostics): references, policies and law."""
    name, task, surf_f = PLAN_CASES[case]
    robot = kdgc.load_robot(name, task=task, load_visuals=False)
    surf = surf_f()
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    pos = kdgc.Stack(kdgc.LSPB(s0.p[:1], s0.p[:1] + 0.02, 1.0, 0.3),
                     kdgc.Quintic(s0.p[1:], s0.p[1:] + 0.05, 1.0))
    if hold:
        pos = kdgc.HoldOrientation(pos, s0.R)
    k = 0 if surf is None else surf.k

    def build(backend):
        kw = dict(position=pos, null=NULLS[null](robot), diagnostics=False, backend=backend,
                  force_filter=50.0)
        if law == "hybrid":
            return kdgc.HybridController(
                robot, surf, kdgc.HybridGains(I_n=3.0, D_v=50.0),
                force=kdgc.LSPB([5.0] * k, [15.0] * k, 1.0, 0.2) if k else None,
                torque_limit="urdf", contact_loss=kdgc.ContactLoss() if k else None, **kw)
        return kdgc.ImpedanceController(robot, surf, **kw)

    ref, fast = build("numpy"), build("numba")
    assert fast.compiled_step and not ref.compiled_step
    rng = np.random.default_rng(case)
    for step in range(8):
        q = robot.q0 + 0.2 * rng.normal(size=robot.nq)
        v = rng.normal(size=robot.nv)
        f = 5.0 * rng.normal(size=robot.task_dim)
        ta, tb = ref(0.1 * step, q, v, f), fast(0.1 * step, q, v, f)
        assert np.linalg.norm(ta - tb) <= 1e-10 * np.linalg.norm(ta)
    np.testing.assert_allclose(fast.z_P, ref.z_P, rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(fast.z_n, ref.z_n, rtol=1e-10, atol=1e-15)
    fast.reset()
    assert not fast.z_P.any() and not fast.z_n.any()


def _compiled_planar():
    robot = kdgc.load_robot("planar3", load_visuals=False)
    ctrl = kdgc.HybridController(robot, kdgc.Plane([0.4, 0.0], [1.0, 0.0]),
                                 position=kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0),
                                 force=kdgc.LSPB([10.0], [50.0], 1.0, 0.2),
                                 null=kdgc.Manipulability(100.0), diagnostics=False)
    assert ctrl.compiled_step
    return robot, ctrl


@pytest.mark.parametrize("bad", ["t", "q", "v", "f", "shape"])
def test_compiled_step_rejects_bad_input_and_keeps_state(bad):
    robot, ctrl = _compiled_planar()
    q, v, f = robot.q0.copy(), np.zeros(3), np.array([5.0, 0.0])
    ctrl(0.0, q, v, f)
    before = ctrl._plan.S.copy()
    args = {"t": 0.001, "q": q.copy(), "v": v.copy(), "f": f.copy()}
    if bad == "t":
        args["t"] = float("nan")
    elif bad == "shape":
        args["f"] = np.zeros(3)
    else:
        args[bad][1] = np.inf
    err = kdgc.ShapeError if bad == "shape" else kdgc.NonFiniteError
    with pytest.raises(err, match=r"'f'" if bad == "shape" else f"'{bad}'"):
        ctrl(args["t"], args["q"], args["v"], args["f"])
    np.testing.assert_array_equal(ctrl._plan.S, before)


def test_compiled_step_raises_at_singularity():
    robot, ctrl = _compiled_planar()
    with pytest.raises(kdgc.SingularConfiguration, match="sigma_min"):
        ctrl(0.0, np.zeros(3), np.zeros(3), np.zeros(2))


def test_custom_reference_falls_back_to_glue():
    robot = kdgc.load_robot("planar3", load_visuals=False)
    ctrl = kdgc.HybridController(robot, None, position=lambda t: (np.array([0.4, -0.4]),
                                                                  np.zeros(2), np.zeros(2)),
                                 diagnostics=False)
    assert ctrl.backend == "numba" and not ctrl.compiled_step
    assert np.all(np.isfinite(ctrl(0.0, robot.q0, np.zeros(3), np.zeros(2))))


@pytest.mark.parametrize("diagnostics", [False, True])
@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_retuning_gains_acts_on_every_backend(backend, diagnostics):
    robot = kdgc.load_robot("planar3", load_visuals=False)
    wall = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
    q, v, f = robot.q0, np.full(3, 0.1), np.array([5.0, 0.0])

    def run(backend):
        ctrl = kdgc.HybridController(robot, wall, position=kdgc.Quintic([0.4, -0.4], [0.4, 0.4],
                                                                        1.0),
                                     force=kdgc.LSPB([10.0], [50.0], 1.0, 0.2), backend=backend,
                                     diagnostics=diagnostics)
        ctrl(0.0, q, v, f)
        z = ctrl.z_F.copy()
        ctrl.gains = kdgc.HybridGains(K_F=30.0)
        np.testing.assert_array_equal(ctrl.z_F, z)  # the state survives the retune
        return ctrl, ctrl(0.001, q, v, f)

    ctrl, tau = run(backend)
    _, tau_ref = run("numpy")
    untuned = kdgc.HybridController(robot, wall, position=ctrl.position, force=ctrl.force,
                                    backend="numpy")
    untuned(0.0, q, v, f)
    assert not np.allclose(untuned(0.001, q, v, f), tau)  # the new gains act
    np.testing.assert_allclose(tau, tau_ref, rtol=1e-10)  # as on the reference path
    with pytest.raises(kdgc.ConfigurationError, match="fixed at construction"):
        ctrl.position = kdgc.Constant([0.4, 0.0])
    with pytest.raises(kdgc.ConfigurationError, match="HybridGains"):
        ctrl.gains = {"K_F": 3.0}
    with pytest.raises(kdgc.ConfigurationError, match="cannot be changed"):
        wall.normal = np.array([0.0, 1.0])


def test_compiled_step_reports_the_state_of_the_reference_path():
    """R_hold, f_filtered and in_contact read the same on the compiled step."""
    robot = kdgc.load_robot("planar3", load_visuals=False)
    wall = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
    kw = dict(position=kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0),
              force=kdgc.LSPB([10.0], [50.0], 1.0, 0.2), force_filter=50.0,
              contact_loss=kdgc.ContactLoss())
    ref = kdgc.HybridController(robot, wall, backend="numpy", **kw)
    fast = kdgc.HybridController(robot, wall, diagnostics=False, **kw)
    assert fast.step_path == "compiled"
    assert fast.in_contact is None and fast.f_filtered is None and fast.R_hold is None
    rng = np.random.default_rng(3)
    for k in range(8):
        q, v = robot.q0 + 0.05 * rng.normal(size=3), rng.normal(size=3)
        f = np.array([0.0 if k % 3 == 0 else 20.0, 0.0])  # in and out of contact
        fast(0.01 * k, q, v, f), ref(0.01 * k, q, v, f)
        np.testing.assert_array_equal(fast.in_contact, ref.in_contact)
        np.testing.assert_allclose(fast.f_filtered, ref.f_filtered, rtol=1e-12)
    fast.reset()
    assert fast.in_contact is None and fast.f_filtered is None

    panda = kdgc.load_robot("panda", task="pose", load_visuals=False)
    s0 = panda.compute(panda.q0, np.zeros(7))
    for pos in (kdgc.Quintic(s0.p, s0.p + 0.05, 1.0),  # position only: the start is held
                kdgc.HoldOrientation(kdgc.Quintic(s0.p, s0.p + 0.05, 1.0), s0.R)):
        ref = kdgc.HybridController(panda, None, position=pos, backend="numpy")
        fast = kdgc.HybridController(panda, None, position=pos, diagnostics=False)
        assert fast.step_path == "compiled"
        for c in (ref, fast):
            c(0.0, panda.q0 + 0.01, np.zeros(7), np.zeros(6))
        if isinstance(pos, kdgc.HoldOrientation):
            assert ref.R_hold is None and fast.R_hold is None
        else:
            np.testing.assert_array_equal(fast.R_hold, ref.R_hold)
            assert fast.R_hold is not None
