"""The numpy backend's per-step kernels (used without diagnostics) against the
numpy reference step (used with diagnostics): same τ, same state, same errors.

These run without numba: they bind the default path of a plain install to the
reference laws of kdgc/laws.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from cases import NULLS, STEP_CASES, assert_same_steps, step_controllers

import kdgc
from kdgc import _np_kernels
from kdgc.decomposition import decompose
from kdgc.fast import numba_available


def _pair(name, task, surf, null, law, **extra):
    robot, (ref, lean) = step_controllers(name, task, surf, null, law,
                                          [("numpy", True), ("numpy", False)], **extra)
    assert ref.step_path == "reference" and lean.step_path == "kernels"
    return robot, ref, lean


@pytest.mark.parametrize("law", ["hybrid", "impedance"])
@pytest.mark.parametrize("null", list(NULLS))
@pytest.mark.parametrize("case", range(len(STEP_CASES)))
def test_same_tau_as_reference(case, null, law):
    name, task, surf_f = STEP_CASES[case]
    robot, ref, lean = _pair(name, task, surf_f(), null, law)
    assert_same_steps(robot, ref, lean, case)


@pytest.mark.parametrize("case", [1, 3, 6])
def test_ablation_without_Edot(case):
    name, task, surf_f = STEP_CASES[case]
    robot, ref, lean = _pair(name, task, surf_f(), "manipulability", "hybrid", use_Edot=False)
    assert_same_steps(robot, ref, lean, case)


# every other path against the reference (numba ones only when numba is installed)
_PATHS = [("numpy", False)] + ([("numba", False), ("numba", True)] if numba_available() else [])


@pytest.mark.parametrize(("backend", "diagnostics"), _PATHS)
def test_policies_match_reference(backend, diagnostics):
    """Damping switching on, contact loss, torque limits and the force filter."""
    robot = kdgc.load_robot("planar3", load_visuals=False)
    kw = dict(position=kdgc.Quintic([0.4, -0.4], [0.55, -0.55], 1.0),
              force=kdgc.LSPB([10.0], [50.0], 1.0, 0.2), null=kdgc.Manipulability(100.0),
              singularity="damped", torque_limit=[40.0, 30.0, 20.0], force_filter=80.0,
              contact_loss=kdgc.ContactLoss())
    wall = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
    ref = kdgc.HybridController(robot, wall, backend="numpy", diagnostics=True, **kw)
    other = kdgc.HybridController(robot, wall, backend=backend, diagnostics=diagnostics, **kw)
    rng = np.random.default_rng(7)
    for k in range(20):
        q = robot.q0 * (1 - 0.05 * k)  # toward the stretched arm: damping switches on
        v, f = rng.normal(size=3), np.array([rng.choice([0.0, 20.0]), 0.0])
        np.testing.assert_allclose(other(0.01 * k, q, v, f), ref(0.01 * k, q, v, f),
                                   rtol=1e-10, atol=1e-10)
    assert ref.diagnostics["damped"] == 1.0  # the run reached the damped region
    np.testing.assert_allclose(other.z_F, ref.z_F, rtol=1e-10, atol=1e-14)
    if other.step_path != "compiled":  # the compiled step keeps the filter state packed
        np.testing.assert_allclose(other.f_filtered, ref.f_filtered, rtol=1e-12)


@pytest.mark.parametrize(("backend", "diagnostics"), _PATHS)
def test_damped_at_and_near_the_singularity(backend, diagnostics):
    """Every path switches to the SVD near singularities, as the reference does."""
    robot = kdgc.load_robot("planar3", load_visuals=False)
    kw = dict(position=kdgc.Quintic([0.7, 0.0], [0.75, 0.0], 1.0), singularity="damped")
    ref = kdgc.HybridController(robot, None, diagnostics=True, backend="numpy", **kw)
    other = kdgc.HybridController(robot, None, diagnostics=diagnostics, backend=backend, **kw)
    assert ref.step_path == "reference" and other.step_path != "reference"
    rng = np.random.default_rng(11)
    for scale in (0.0, 1e-12, 1e-8, 1e-4, 1e-2):
        for _ in range(10):
            q, v = scale * rng.normal(size=3), rng.normal(size=3)
            ta, tb = ref(0.1, q, v, np.zeros(2)), other(0.1, q, v, np.zeros(2))
            assert np.all(np.isfinite(tb)) and np.abs(tb).max() < 1e4
            assert np.linalg.norm(ta - tb) <= 1e-9 * max(np.linalg.norm(ta), 1.0)


def _lean_planar():
    robot = kdgc.load_robot("planar3", load_visuals=False)
    ctrl = kdgc.HybridController(robot, kdgc.Plane([0.4, 0.0], [1.0, 0.0]),
                                 position=kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0),
                                 force=kdgc.LSPB([10.0], [50.0], 1.0, 0.2),
                                 null=kdgc.Manipulability(100.0), diagnostics=False,
                                 backend="numpy")
    assert ctrl.step_path == "kernels"
    return robot, ctrl


def test_raises_at_singularity_and_keeps_state():
    robot, ctrl = _lean_planar()
    ctrl(0.0, robot.q0, np.full(3, 0.1), np.array([5.0, 0.0]))
    z = ctrl.z_P.copy(), ctrl.z_F.copy(), ctrl.z_n.copy()
    with pytest.raises(kdgc.SingularConfiguration, match="sigma_min"):
        ctrl(0.001, np.zeros(3), np.zeros(3), np.zeros(2))
    for a, b in zip(z, (ctrl.z_P, ctrl.z_F, ctrl.z_n), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("bad", ["t", "q", "v", "f", "shape", "list"])
def test_rejects_bad_input_and_keeps_state(bad):
    robot, ctrl = _lean_planar()
    q, v, f = robot.q0.copy(), np.zeros(3), np.array([5.0, 0.0])
    ctrl(0.0, q, v, f)
    before = ctrl.z_P.copy(), ctrl.z_F.copy(), ctrl.z_n.copy()
    args = {"t": 0.001, "q": q.copy(), "v": v.copy(), "f": f.copy()}
    if bad == "t":
        args["t"] = float("nan")
    elif bad == "shape":
        args["f"] = np.zeros(3)
    elif bad == "list":  # lists are accepted and converted
        args["q"] = q.tolist()
    else:
        args[bad][1] = np.inf
    if bad == "list":
        assert np.all(np.isfinite(ctrl(args["t"], args["q"], args["v"], args["f"])))
        return
    err = kdgc.ShapeError if bad == "shape" else kdgc.NonFiniteError
    with pytest.raises(err, match=r"'f'" if bad == "shape" else f"'{bad}'"):
        ctrl(args["t"], args["q"], args["v"], args["f"])
    for a, b in zip(before, (ctrl.z_P, ctrl.z_F, ctrl.z_n), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.filterwarnings("ignore:overflow encountered")
def test_overflowing_input_is_not_mistaken_for_nan():
    """x·x overflows for |x| ~ 1e200: the fast finiteness test then checks entry by entry."""
    robot, ctrl = _lean_planar()
    tau = ctrl(0.0, robot.q0, np.zeros(3), np.array([1e200, 0.0]))
    assert np.all(np.isfinite(tau)) and np.abs(tau).max() > 1e199


@pytest.mark.parametrize("name,task", [("planar3", "xy"), ("panda", "position"),
                                       ("panda", "pose"), ("xarm7", "position")])
def test_pinv_parts_equal_the_svd_split(name, task):
    robot = kdgc.load_robot(name, task=task, load_visuals=False)
    rng = np.random.default_rng(3)
    for _ in range(5):
        s = robot.compute(robot.q0 + 0.3 * rng.normal(size=robot.nq), rng.normal(size=robot.nv))
        js = decompose(s)
        Jp, P, Jpd, info = _np_kernels.pinv_parts(s.J, s.Jdot, 0, 1e-2, 0.05, 0.2)
        assert info[3] == 0.0
        np.testing.assert_allclose(Jp, js.J_pinv, atol=1e-12 * np.abs(js.J_pinv).max())
        np.testing.assert_allclose(P, js.P_null, atol=1e-12)
        np.testing.assert_allclose(Jpd, js.J_pinv_dot, atol=1e-10 * np.abs(js.J_pinv_dot).max())
        S = js.singular_values
        assert info[0] <= S[-1] * (1 + 1e-12) and info[1] >= S[0] * (1 - 1e-12)  # bounds
        assert info[4] == pytest.approx(np.prod(S), rel=1e-10)


def test_pinv_parts_exact_branch_near_the_limit():
    """Where the bounds cannot decide, the exact singular values decide (SVD)."""
    robot = kdgc.load_robot("planar3", load_visuals=False)
    for q2 in np.linspace(0.05, 0.002, 25):  # the elbow straightens: σ_min/σ_max → 0
        s = robot.compute(np.array([0.3, q2, 0.0]), np.ones(3))
        S = decompose(s, tol=0.0).singular_values
        rho = S[-1] / S[0]
        Jp, P, Jpd, info = _np_kernels.pinv_parts(s.J, s.Jdot, 0, 1e-2, 0.05, 0.2)
        assert bool(info[3]) == (rho < 1e-2)
        if not info[3]:
            np.testing.assert_allclose(Jp, decompose(s).J_pinv, rtol=1e-9, atol=1e-12)


class _PostureWithOwnField(kdgc.JointPosture):
    """Overrides field only: its inherited state_field no longer describes it."""

    def field(self, s, js):
        g, gdot = super().field(s, js)
        return 2.0 * g, 2.0 * gdot


class _ScaledManipulability(kdgc.Manipulability):
    def field(self, s, js):
        g, gdot = super().field(s, js)
        return 0.5 * g, 0.5 * gdot


@pytest.mark.parametrize("backend", ["numpy", "auto"])
@pytest.mark.parametrize("cls", [_PostureWithOwnField, _ScaledManipulability])
def test_an_overridden_field_is_honoured_on_every_path(cls, backend):
    robot = kdgc.load_robot("panda", task="position", load_visuals=False)
    null = cls(robot.q0, 2.0) if cls is _PostureWithOwnField else cls(10.0)
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    kw = dict(position=kdgc.Quintic(s0.p, s0.p + 0.05, 1.0), null=null)
    ref = kdgc.HybridController(robot, None, diagnostics=True, backend="numpy", **kw)
    other = kdgc.HybridController(robot, None, diagnostics=False, backend=backend, **kw)
    assert other.step_path == "reference" and other.backend == "numpy"
    rng = np.random.default_rng(2)
    for k in range(4):
        q, v = robot.q0 + 0.2 * rng.normal(size=7), rng.normal(size=7)
        np.testing.assert_allclose(other(0.1 * k, q, v, np.zeros(3)),
                                   ref(0.1 * k, q, v, np.zeros(3)), rtol=1e-12)


def test_a_subclass_that_only_changes_state_field_keeps_the_kernels():
    class Half(kdgc.JointPosture):
        def state_field(self, q, v):
            g, gdot = super().state_field(q, v)
            return 0.5 * g, 0.5 * gdot

    robot, ref, lean = _pair("panda", "position", None, "none", "hybrid")
    null = Half(robot.q0, 2.0)
    kw = dict(position=ref.position, null=null, backend="numpy")
    ref = kdgc.HybridController(robot, None, diagnostics=True, **kw)
    lean = kdgc.HybridController(robot, None, diagnostics=False, **kw)
    assert lean.step_path == "kernels"
    assert_same_steps(robot, ref, lean, 4)


@pytest.mark.parametrize("mode", ["raise", "damped"])
def test_small_threshold_keeps_the_kernels_exact_near_the_singularity(mode):
    """With a threshold far below 1e-2 the inverse of JJᵀ would lose digits: the
    kernels take the SVD below σ_min/σ_max = 1e-2 whatever the policy."""
    robot = kdgc.load_robot("planar3", load_visuals=False)
    pol = kdgc.SingularityPolicy(mode=mode, threshold=1e-7)
    kw = dict(position=kdgc.Quintic([0.7, 0.0], [0.75, 0.0], 1.0), singularity=pol,
              backend="numpy")
    ref = kdgc.HybridController(robot, None, diagnostics=True, **kw)
    lean = kdgc.HybridController(robot, None, diagnostics=False, **kw)
    rng = np.random.default_rng(4)
    for q2 in (1e-2, 1e-3, 1e-4, 1e-5, 1e-6):
        q, v = np.array([0.2, q2, 0.0]), rng.normal(size=3)
        ta, tb = ref(0.1, q, v, np.zeros(2)), lean(0.1, q, v, np.zeros(2))
        assert np.linalg.norm(ta - tb) <= 1e-10 * np.linalg.norm(ta), q2


def test_the_shared_contact_mask_is_read_only():
    robot, ctrl = _lean_planar()
    ctrl(0.0, robot.q0, np.zeros(3), np.array([5.0, 0.0]))
    assert ctrl.in_contact.all()
    with pytest.raises(ValueError):
        ctrl.in_contact[:] = False


def test_a_custom_objective_with_a_state_field_keeps_the_kernels():
    class Spin(kdgc.NullObjective):
        """Spin the first joint at 0.3 rad/s (both methods agree)."""

        def field(self, s, js):
            return self.state_field(s.q, s.v)

        def state_field(self, q, v):
            g = np.zeros_like(v)
            g[0] = 0.3
            return g, np.zeros_like(v)

    robot = kdgc.load_robot("panda", task="position", load_visuals=False)
    s0 = robot.compute(robot.q0, np.zeros(7))
    kw = dict(position=kdgc.Quintic(s0.p, s0.p + 0.05, 1.0), null=Spin(), backend="numpy")
    ref = kdgc.HybridController(robot, None, diagnostics=True, **kw)
    lean = kdgc.HybridController(robot, None, diagnostics=False, **kw)
    assert lean.step_path == "kernels"
    assert_same_steps(robot, ref, lean, 6)
