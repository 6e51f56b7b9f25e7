"""The compiled step against the numpy reference over a generated set of configurations.

Robots × laws × surfaces (flat, curved, k = 2, Python-evaluated, free space) ×
references (the shipped ones, a user's subclass, a plain callable) × null objectives
(shipped and user-written) × policies (with the tangential estimates), on random states
and on stretched and folded singular poses: the same τ to 1e-10 relative, the same
diagnostics, the same exception types, and after a rejected call the same, unchanged
state.
"""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin
import pytest
from cases import STEP_CASES

import kdgc
from kdgc.control.diagnostics import LAZY


class ShiftedQuintic(kdgc.Quintic):
    """A user's subclass of a shipped reference: its own __call__ must be honoured."""

    def __call__(self, t):
        p, pd, pdd = super().__call__(t)
        return p + 0.05, pd, pdd


class TiltedHold(kdgc.HoldOrientation):
    """A subclass of HoldOrientation that tilts the held rotation."""

    def __call__(self, t):
        M, tw, acc = super().__call__(t)
        return pin.SE3(M.rotation @ pin.exp3(np.array([0.0, 0.05, 0.0])), M.translation), tw, acc


class UserPosture(kdgc.NullObjective):
    """A user objective given by the state (state_field)."""

    def __init__(self, q_ref):
        self.q_ref = np.asarray(q_ref, dtype=float)

    def field(self, s, js):
        return self.state_field(s.q, s.v)

    def state_field(self, q, v):
        return 1.5 * np.sin(self.q_ref - q), -1.5 * np.cos(self.q_ref - q) * v


class UserManipulability(kdgc.Manipulability):
    """A subclass that changes only field(): evaluated by field on every path."""

    def field(self, s, js):
        g, gd = super().field(s, js)
        return 0.5 * g + 0.1, 0.5 * gd


def implicit_sphere(center, radius):
    """A ball given by callables (an ImplicitSurface: φ, ∇φ, ∇²φ from Python)."""
    c = np.asarray(center, dtype=float)

    def phi(p):
        return radius - np.linalg.norm(p - c)

    def grad(p):
        return -(p - c) / np.linalg.norm(p - c)

    def hess(p):
        x = p - c
        r = np.linalg.norm(x)
        return -(np.eye(len(p)) - np.outer(x, x) / r**2) / r

    return kdgc.ImplicitSurface(phi, grad, hess, dim=len(c))


SURFACES = list(STEP_CASES) + [
    ("planar3", "xy", lambda: implicit_sphere([0.7, 0.0], 0.3)),
    ("panda", "position", lambda: implicit_sphere([0.3, 0.0, 0.2], 0.3)),
    ("panda", "pose", lambda: kdgc.Intersection(kdgc.Plane([0, 0, 0.3], [0, 0, -1]),
                                                kdgc.Plane([0.5, 0, 0], [1, 0, 0]))),
]
REFERENCES = ("shipped", "subclass", "callable")
NULLS = ("manipulability", "posture", "none", "user_state", "user_field")
POLICIES = ({},  # (the hybrid law's default tangential estimate: the observer)
            {"singularity": "damped", "torque_limit": 30.0,
             "tangential": kdgc.TangentialEstimate(20.0, observer=False),
             "normal": kdgc.NormalEstimate(3.0)},
            {"force_filter": 60.0, "contact_loss": True, "tangential": None,
             "normal": kdgc.NormalEstimate(2.0)},
            {"torque_limit": 30.0, "force_filter": 60.0,
             "tangential": kdgc.TangentialEstimate(5.0, observer=True)},
            {"contact_loss": True, "normal": kdgc.NormalEstimate(1.0)})
#: call times: one period apart (the force observer runs, then predicts), a gap (it
#: falls back to the sensor and restarts), one period apart again
TIMES = (0.0, 1e-3, 2e-3, 0.2, 0.201, 0.202)

_ROBOTS: dict = {}


def robot_for(name, task):
    if (name, task) not in _ROBOTS:
        _ROBOTS[name, task] = kdgc.load_robot(name, task=task, load_visuals=False)
    return _ROBOTS[name, task]


def reference(robot, kind):
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    start, goal = s0.p, s0.p + 0.05
    if kind == "shipped":
        pos = kdgc.StackedReference(kdgc.LSPB(start[:1], goal[:1], 1.0, 0.3),
                         kdgc.Quintic(start[1:], goal[1:], 1.0))
        return kdgc.HoldOrientation(pos, s0.R) if robot.task == "pose" else pos
    if kind == "subclass":
        if robot.task == "pose":
            return TiltedHold(kdgc.Quintic(start, goal, 1.0), s0.R)
        return ShiftedQuintic(start, goal, 1.0)
    q = kdgc.Quintic(start, goal, 1.0)

    def user(t):  # a plain callable (position only: the pose task holds the orientation)
        p, pd, pdd = q(t)
        return p + 0.01 * np.sin(t), pd + 0.01 * np.cos(t), pdd - 0.01 * np.sin(t)

    return user


def null_objective(robot, kind):
    return {"manipulability": lambda: kdgc.Manipulability(10.0),
            "posture": lambda: kdgc.JointPosture(robot.q0, 2.0), "none": lambda: None,
            "user_state": lambda: UserPosture(robot.q0),
            "user_field": lambda: UserManipulability(5.0)}[kind]()


def build_pair(case, law, ref_kind, null_kind, policy):
    name, task, surf_f = SURFACES[case]
    robot = robot_for(name, task)
    surf = surf_f()
    pos = reference(robot, ref_kind)
    k = 0 if surf is None else surf.k
    kw = dict(position=pos, torque_limit=policy.get("torque_limit"),
              singularity=policy.get("singularity"), force_filter=policy.get("force_filter"))

    def build(backend):
        null = null_objective(robot, null_kind)
        if law == "hybrid":
            force = None
            if k:  # along E_F for k = 1, in task coordinates for k = 2
                force = (kdgc.LSPB([5.0], [15.0], 1.0, 0.2) if k == 1 else
                         kdgc.ConstantReference(
                             np.r_[[4.0, -3.0, 2.0], np.zeros(robot.task_dim - 3)]))
            cl = kdgc.ContactLoss() if (policy.get("contact_loss") and k) else None
            tan = {key: policy[key] for key in ("tangential", "normal") if key in policy}
            return kdgc.HybridController(robot, surf, kdgc.HybridGains(I_n=3.0, D_v=100.0),
                                         force=force, null=null, contact_loss=cl,
                                         backend=backend, **tan, **kw)
        return kdgc.ImpedanceController(robot, surf, null=null, backend=backend, **kw)

    return robot, build("numpy"), build("numba")


def _configs():
    """A covering subset of the product: every surface × law × null objective, with
    the reference kind and the policy cycling through their values."""
    out = []
    for i, (case, law, null) in enumerate(itertools.product(range(len(SURFACES)),
                                                            ("hybrid", "impedance"), NULLS)):
        out.append((case, law, REFERENCES[i % 3], null, i % len(POLICIES)))
    return out


CONFIGS = _configs()


def _allclose(x, y, rtol, atol):
    """Whether np.testing.assert_allclose(x, y, rtol, atol) passes, at no more than its
    bounds (it is ~100 µs a call, most of these tests' time): the same shape, NaN and ±inf
    at the same places, |x − y| ≤ atol + rtol |y| elsewhere."""
    if x.shape != y.shape:
        return False
    fx, fy = np.isfinite(x), np.isfinite(y)
    if not np.array_equal(fx, fy) or not np.array_equal(x[~fx], y[~fy], equal_nan=True):
        return False
    return bool(np.all(np.abs(x[fx] - y[fy]) <= atol + rtol * np.abs(y[fy])))


def assert_same_diagnostics(a, b):
    da, db = a.diagnostics, b.diagnostics
    assert set(da) == set(db)
    for key in da:
        x, y = np.asarray(da[key], dtype=float), np.asarray(db[key], dtype=float)
        tol = 1e-7 if key in LAZY else 1e-9
        atol = tol * (1 + np.abs(y).max(initial=0))
        if not _allclose(x, y, tol, atol):  # (numpy's check, and its message, on a miss)
            np.testing.assert_allclose(x, y, rtol=tol, atol=atol, err_msg=key)


@pytest.mark.parametrize(("case", "law", "ref", "null", "policy"), CONFIGS)
def test_compiled_step_equals_reference(case, law, ref, null, policy):
    robot, numpy_ctrl, compiled = build_pair(case, law, ref, null, POLICIES[policy])
    assert numpy_ctrl.step_path == "reference" and compiled.step_path == "compiled"
    rng = np.random.default_rng(1000 + case)
    for t in TIMES:
        q = robot.q0 + 0.15 * rng.normal(size=robot.nq)
        v = rng.normal(size=robot.nv)
        f = 5.0 * rng.normal(size=robot.task_dim)
        outcome = []
        for ctrl in (numpy_ctrl, compiled):
            try:
                outcome.append(ctrl(t, q, v, f))
            except kdgc.KdgcError as exc:
                outcome.append(type(exc))
        ta, tb = outcome
        if isinstance(ta, type) or isinstance(tb, type):
            assert ta == tb, (ta, tb)  # the same error on both
            continue
        assert np.linalg.norm(ta - tb) <= 1e-10 * np.linalg.norm(ta), (ta, tb)
        assert_same_diagnostics(numpy_ctrl, compiled)
    for z in ("z_P", "z_F", "z_n"):
        np.testing.assert_allclose(getattr(compiled, z), getattr(numpy_ctrl, z), rtol=1e-9,
                                   atol=1e-12)
    b_np, b_c = numpy_ctrl._buf, compiled._buf  # the force observer's state
    np.testing.assert_allclose(b_c.obs, b_np.obs, rtol=1e-9,
                               atol=1e-9 * (1 + np.abs(b_np.obs).max(initial=0)))
    for attr in ("R_hold", "f_filtered", "f_tangential", "in_contact"):
        a, b = getattr(numpy_ctrl, attr), getattr(compiled, attr)
        assert (a is None) == (b is None), attr
        if a is not None:
            np.testing.assert_allclose(np.asarray(b, float), np.asarray(a, float), rtol=1e-12)


SINGULAR_POSES = {"stretched": [-0.05, 0.0, 0.0], "folded": [0.3, np.pi, 0.0]}


@pytest.mark.parametrize("pose", list(SINGULAR_POSES))
@pytest.mark.parametrize("mode", ["raise", "damped"])
@pytest.mark.parametrize("law", ["hybrid", "impedance"])
@pytest.mark.parametrize("null", ["manipulability", "posture"])
def test_singular_poses(pose, mode, law, null):
    """At (and near) singular poses both give the same τ or raise the same error, and a
    rejected call leaves the state unchanged on both."""
    robot = robot_for("planar3", "xy")
    pos = kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0)
    wall = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
    kw = dict(position=pos, null=null_objective(robot, null), singularity=mode)

    def build(backend):
        if law == "hybrid":
            return kdgc.HybridController(robot, wall, force=kdgc.ConstantReference([10.0]),
                                         backend=backend, **kw)
        return kdgc.ImpedanceController(robot, wall, backend=backend, **kw)

    ctrls = [build("numpy"), build("numba")]
    q0 = np.array(SINGULAR_POSES[pose])
    v = np.array([0.5, -0.3, 0.2])
    f = np.array([3.0, 0.0])
    for c in ctrls:  # one good step first, so that there is state to keep
        c(0.0, robot.q0, v, f)
    for eps in (0.3, 0.05, 1e-3, 1e-6, 0.0):
        q = q0 + np.array([0.0, eps, -eps])
        before = [np.r_[c._buf.state, c._buf.record] for c in ctrls]
        out = []
        for c in ctrls:
            try:
                out.append(c(0.5, q, v, f))
            except kdgc.KdgcError as exc:
                out.append(type(exc))
        if isinstance(out[0], type) or isinstance(out[1], type):
            assert out[0] == out[1] == kdgc.SingularConfiguration, (eps, out)
            for c, b in zip(ctrls, before, strict=True):
                np.testing.assert_array_equal(np.r_[c._buf.state, c._buf.record], b)  # unchanged
        else:
            assert np.linalg.norm(out[0] - out[1]) <= 1e-10 * np.linalg.norm(out[0]), (eps,
                                                                                         out)
            assert_same_diagnostics(*ctrls)
    if mode == "damped":  # the damped law reached the singularity itself
        assert ctrls[1].diagnostics["damped"] == 1.0


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_rejected_inputs_leave_the_state_unchanged(backend):
    robot = robot_for("panda", "pose")
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    ctrl = kdgc.HybridController(robot, kdgc.Sphere([0.3, 0, 0.2], 0.3),
                                 position=kdgc.Quintic(s0.p, s0.p + 0.05, 1.0),
                                 force=kdgc.ConstantReference([5.0]), force_filter=50.0,
                                 null=kdgc.Manipulability(5.0), backend=backend)
    assert ctrl.tangential.observer  # the default: its state must be left unchanged too
    v, f = np.zeros(robot.nv), np.zeros(6)
    ctrl(0.0, robot.q0, v, f)
    ctrl(1e-3, robot.q0, v, f)  # (one period later: the observer runs)
    before = np.r_[ctrl._buf.state, ctrl._buf.record]
    bad_q = robot.q0.copy()
    bad_q[2] = np.nan
    for args, err in (((0.1, bad_q, v, f), kdgc.NonFiniteError),
                      ((np.inf, robot.q0, v, f), kdgc.NonFiniteError),
                      ((0.1, robot.q0, v, np.full(6, np.nan)), kdgc.NonFiniteError),
                      ((0.1, robot.q0, v[:3], f), kdgc.ShapeError)):
        with pytest.raises(err):
            ctrl(*args)
        np.testing.assert_array_equal(np.r_[ctrl._buf.state, ctrl._buf.record], before)


# ------------------------------------------------- every policy × estimate × surface
#: one case per shipped surface (the hybrid law's force estimates act on a surface only)
SHIPPED_SURFACES = {
    "Plane": ("planar3", "xy", lambda: kdgc.Plane([0.4, 0.0], [1.0, 0.0])),
    "Sphere": ("panda", "pose", lambda: kdgc.Sphere([0.3, 0, 0.2], 0.3)),
    "Cylinder": ("panda", "position", lambda: kdgc.Cylinder([0.5, 0, 0], [0, 0, 1], 0.3)),
    "Intersection": ("xarm7", "position", lambda: kdgc.Intersection(
        kdgc.Plane([0, 0, 0.4], [0, 0, -1]), kdgc.Sphere([0.4, 0, 0.4], 0.3))),
    "ImplicitSurface": ("planar3", "xy", lambda: implicit_sphere([0.7, 0.0], 0.3)),
}
#: every combination: singularity × torque_limit × force_filter × contact_loss × the
#: tangential estimate (none, low-pass, observer) × the normal estimate (none, fused)
POLICY_PRODUCT = list(itertools.product(
    ("raise", "damped"), (None, 30.0), (None, 60.0), (False, True),
    (None, kdgc.TangentialEstimate(5.0, observer=False), kdgc.TangentialEstimate()),
    (None, kdgc.NormalEstimate(5.0))))
#: one period apart (the observer runs and predicts), a gap, one period apart again
PRODUCT_TIMES = tuple(1e-3 * k for k in range(8)) + (0.2, 0.201, 0.202, 0.203)


def _hybrid_pair(name, task, surf_f, sing, lim, filt, cl, tan, nrm):
    robot = robot_for(name, task)
    surf = surf_f()
    force = (kdgc.ConstantReference([5.0]) if surf.k == 1 else
             kdgc.ConstantReference(np.r_[[4.0, -3.0, 2.0], np.zeros(robot.task_dim - 3)]))
    pos = reference(robot, "shipped")

    def build(backend):
        return kdgc.HybridController(
            robot, surf, kdgc.HybridGains(I_n=3.0, D_v=100.0), position=pos, force=force,
            singularity=sing, torque_limit=lim, force_filter=filt,
            contact_loss=kdgc.ContactLoss(threshold=2.0) if cl else None, tangential=tan,
            normal=nrm, backend=backend)

    return robot, build("numpy"), build("numba")


def _same_steps(robot, a, b, rng, times, scale=0.15):
    """Both controllers on the same random states: τ to 1e-10 relative or the same error."""
    for t in times:
        q = robot.q0 + scale * rng.normal(size=robot.nq)
        v = rng.normal(size=robot.nv)
        f = 5.0 * rng.normal(size=robot.task_dim)
        out = []
        for ctrl in (a, b):
            try:
                out.append(ctrl(t, q, v, f))
            except kdgc.KdgcError as exc:
                out.append(type(exc))
        ta, tb = out
        if isinstance(ta, type) or isinstance(tb, type):
            assert ta == tb, (t, ta, tb)
            continue
        assert np.linalg.norm(ta - tb) <= 1e-10 * np.linalg.norm(ta), (t, ta, tb)
        assert_same_diagnostics(a, b)


@pytest.mark.filterwarnings("ignore::kdgc.KdgcWarning")  # (a random state looks stuck)
@pytest.mark.parametrize("surface", list(SHIPPED_SURFACES))
def test_every_policy_and_estimate_on_every_shipped_surface(surface):
    name, task, surf_f = SHIPPED_SURFACES[surface]
    rng = np.random.default_rng(77)
    for combo in POLICY_PRODUCT:
        robot, a, b = _hybrid_pair(name, task, surf_f, *combo)
        _same_steps(robot, a, b, rng, PRODUCT_TIMES)
        np.testing.assert_allclose(b._buf.obs, a._buf.obs, rtol=1e-9,
                                   atol=1e-9 * (1 + np.abs(a._buf.obs).max(initial=0)))


@pytest.mark.filterwarnings("ignore::kdgc.KdgcWarning")
def test_the_fuzzed_contact_loss_filter_normal_estimate_sphere_case():
    """The issue's case: Panda "pose", Sphere, ContactLoss(threshold=2), force_filter=100,
    NormalEstimate(5), tangential=None, random steps one period apart. On main the normal
    estimate blew up (1e14 N) and the steps out of contact disagreed by 1e-5 relative (the
    numpy law subtracted E_FaE_Faᵀu_F of a huge u_F from E_FE_Fᵀu_F)."""
    robot, a, b = _hybrid_pair("panda", "pose", SHIPPED_SURFACES["Sphere"][2], "raise", None,
                               100.0, True, None, kdgc.NormalEstimate(5.0))
    _same_steps(robot, a, b, np.random.default_rng(0), [1e-3 * k for k in range(200)])
    assert np.abs(a._buf.obs).max() < 1e6  # the estimate stayed physical


@pytest.mark.filterwarnings("ignore::kdgc.KdgcWarning", "ignore:overflow encountered",
                            "ignore:invalid value encountered")
@pytest.mark.parametrize("size", [1e20, 1e68, 1e160, 1e300])
@pytest.mark.parametrize("estimates", ["tangential", "normal", "both"])
def test_a_blown_up_observer_state_is_handled_alike(size, estimates):
    """An observer state as large as a blown-up estimate leaves (written into both
    buffers): the same τ to 1e-10, or the same error, on both steps. (On main the compiled
    step returned τ ≈ 1e68 where the numpy step raised.)"""
    tan = kdgc.TangentialEstimate() if estimates != "normal" else None
    nrm = kdgc.NormalEstimate(5.0) if estimates != "tangential" else None
    robot, a, b = _hybrid_pair("panda", "pose", SHIPPED_SURFACES["Sphere"][2], "raise", None,
                               100.0, True, tan, nrm)
    rng = np.random.default_rng(3)
    _same_steps(robot, a, b, rng, (0.0, 1e-3))
    for c in (a, b):
        c._buf.obs_s[:] = size * np.linspace(-1.0, 1.0, robot.task_dim)
        c._buf.obs_f[:] = -size * np.linspace(1.0, 2.0, robot.task_dim)
    _same_steps(robot, a, b, rng, (2e-3, 3e-3, 4e-3))
