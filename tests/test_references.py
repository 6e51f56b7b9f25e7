"""Reference trajectories t ↦ (value, d/dt, d²/dt²): Quintic, LSPB, StackedReference,
HoldOrientation, ConstantReference, and their input validation."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import kdgc
from kdgc.control.references import evaluate, evaluate_pose

#: central-difference step [s] and tolerance (relative to the derivative's scale)
H = 1e-6
FD_TOL = 1e-7


def _fd_check(ref, times, scale_v, scale_a):
    """Worst relative mismatch of d/dt value vs first and d/dt first vs second."""
    worst = 0.0
    for t in times:
        x, xd, xdd = ref(t)
        xp, xdp, _ = ref(t + H)
        xm, xdm, _ = ref(t - H)
        worst = max(worst, np.abs((xp - xm) / (2 * H) - xd).max() / scale_v,
                    np.abs((xdp - xdm) / (2 * H) - xdd).max() / scale_a)
    return worst


QUINTICS = [
    kdgc.Quintic(start=[0.4, -0.4], goal=[0.4, 0.4], duration=1.0),
    kdgc.Quintic(start=[0.1, 0.2, -0.3], goal=[-0.2, 0.5, 0.1], duration=2.5, t0=0.3),
    kdgc.Quintic(start=1.0, goal=-2.0, duration=0.4, t0=-0.1),
]


@pytest.mark.parametrize("ref", QUINTICS)
def test_quintic_derivatives_are_consistent(ref, record_property):
    rng = np.random.default_rng(3)
    T, d = ref.duration, ref.goal - ref.start
    times = ref.t0 + T * rng.uniform(0.01, 0.99, 25)
    # peak |ṡ| = 15/(8T), peak |s̈| = 10/(√3 T²)
    worst = _fd_check(ref, times, np.abs(d).max() / T, np.abs(d).max() / T**2)
    record_property("worst_rel_fd", worst)
    assert worst <= FD_TOL


@pytest.mark.parametrize("ref", QUINTICS)
def test_quintic_boundary_conditions(ref):
    T = ref.duration
    for t, end in ((ref.t0, ref.start), (ref.t0 + T, ref.goal)):
        x, xd, xdd = ref(t)
        assert np.allclose(x, end, atol=1e-15, rtol=0)
        assert np.all(xd == 0) and np.all(xdd == 0)
    # held outside the interval
    for t, end in ((ref.t0 - 1.0, ref.start), (ref.t0 + T + 3.0, ref.goal)):
        x, xd, xdd = ref(t)
        assert np.allclose(x, end, atol=1e-15, rtol=0)
        assert np.all(xd == 0) and np.all(xdd == 0)
    # the scaling itself: s(½) = ½, peak velocity 15/(8T) at the middle, symmetric
    s, sd, sdd = ref.scaling(ref.t0 + T / 2)
    assert s == pytest.approx(0.5) and sd == pytest.approx(15 / (8 * T)) and sdd == 0.0
    s1, sd1, sdd1 = ref.scaling(ref.t0 + 0.3 * T)
    s2, sd2, sdd2 = ref.scaling(ref.t0 + 0.7 * T)
    assert s1 + s2 == pytest.approx(1.0) and sd1 == pytest.approx(sd2)
    assert sdd1 == pytest.approx(-sdd2)
    x, _, _ = ref(ref.t0 + 0.3 * T)
    assert np.allclose(x, ref.start + s1 * (ref.goal - ref.start))


def test_quintic_shapes_and_types():
    ref = QUINTICS[2]
    x, xd, xdd = ref(0.05)
    assert x.shape == xd.shape == xdd.shape == (1,)
    assert x.dtype == float
    a, _, _ = QUINTICS[0](np.float64(0.5))
    assert a.shape == (2,)


LSPBS = [
    kdgc.LSPB(start=[10.0, 0.0], goal=[50.0, 0.0], duration=1.0, blend=0.2),
    kdgc.LSPB(start=[0.41], goal=[0.46], duration=1.0, blend=0.5, t0=0.2),  # triangular
    kdgc.LSPB(start=[1.0, -1.0, 0.5], goal=[-1.0, 2.0, 0.5], duration=3.0, blend=0.7, t0=-0.5),
]


@pytest.mark.parametrize("ref", LSPBS)
def test_lspb_derivatives_are_consistent_inside_each_segment(ref, record_property):
    rng = np.random.default_rng(4)
    T, tb = ref.duration, ref.blend
    d = np.abs(ref.goal - ref.start).max()
    V = d / (T - tb)
    edges = [0.0, tb, T - tb, T]
    times = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        if hi - lo > 1e-3:  # stay away from the knots where s̈ jumps
            times += list(ref.t0 + rng.uniform(lo + 1e-4, hi - 1e-4, 8))
    worst = _fd_check(ref, times, V, V / tb)
    record_property("worst_rel_fd", worst)
    assert worst <= FD_TOL


@pytest.mark.parametrize("ref", LSPBS)
def test_lspb_boundaries_and_continuity(ref):
    T, tb, t0 = ref.duration, ref.blend, ref.t0
    delta = ref.goal - ref.start
    V = 1.0 / (T - tb)
    a = V / tb
    # end values, zero velocity at both ends, held outside
    x, xd, _ = ref(t0)
    assert np.allclose(x, ref.start, atol=1e-15, rtol=0) and np.all(xd == 0)
    x, xd, _ = ref(t0 + T)
    assert np.allclose(x, ref.goal, atol=1e-14, rtol=0) and np.allclose(xd, 0, atol=1e-15)
    for t, end in ((t0 - 2.0, ref.start), (t0 + T + 1.0, ref.goal)):
        x, xd, xdd = ref(t)
        assert np.allclose(x, end, atol=1e-14, rtol=0)
        assert np.all(xd == 0) and np.all(xdd == 0)
    # blend accelerations ±a, cruise velocity V, zero acceleration while cruising
    assert np.allclose(ref(t0 + 0.5 * tb)[2], a * delta)
    assert np.allclose(ref(t0 + T - 0.5 * tb)[2], -a * delta)
    if T - 2 * tb > 1e-6:
        assert np.allclose(ref(t0 + T / 2)[1], V * delta)
        assert np.all(ref(t0 + T / 2)[2] == 0)
    # value and velocity are continuous at the knots (acceleration may jump)
    eps = 1e-9
    for knot in (t0 + tb, t0 + T - tb):
        lo, hi = ref(knot - eps), ref(knot + eps)
        assert np.allclose(lo[0], hi[0], atol=1e-8 * np.abs(delta).max(), rtol=0)
        assert np.allclose(lo[1], hi[1], atol=1e-7 * V * np.abs(delta).max(), rtol=0)
    # symmetry: s(t) + s(T − t) = 1
    for u in (0.1, 0.25, 0.4):
        s1 = ref.scaling(t0 + u * T)[0]
        s2 = ref.scaling(t0 + (1 - u) * T)[0]
        assert s1 + s2 == pytest.approx(1.0, abs=1e-14)


def test_lspb_paper_force_profile():
    """(10, 0) → (50, 0) N in 1 s with 0.2 s blends: 20 N/0.5 s at the middle."""
    frc = LSPBS[0]
    assert np.allclose(frc(0.5)[0], [30.0, 0.0])
    assert np.allclose(frc(0.5)[1], [50.0, 0.0])  # 40 N / 0.8 s
    assert np.allclose(frc(0.1)[0], [10.0 + 0.5 * 250.0 * 0.01, 0.0])  # a = 50/0.2 N/s²


ARCS = [
    kdgc.Arc(center=[0.7, -0.4], radius=0.3, start_angle=np.pi, goal_angle=0.6 * np.pi,
             duration=1.0),
    kdgc.Arc(center=[0.3, 0.0, 0.5], radius=0.1, start_angle=0.2, goal_angle=-1.5,
             duration=2.0, u=[0.0, 1.0, 0.0], w=[0.0, 0.0, 1.0], t0=0.5),
]


@pytest.mark.parametrize("ref", ARCS)
def test_arc(ref, record_property):
    rng = np.random.default_rng(5)
    T, R = ref.duration, ref.radius
    times = ref.t0 + T * rng.uniform(0.01, 0.99, 20)
    span = abs(ref.goal_angle - ref.start_angle)
    worst = _fd_check(ref, times, R * span / T, R * span / T**2 + R * (span / T) ** 2)
    record_property("worst_rel_fd", worst)
    assert worst <= FD_TOL
    for t in list(times) + [ref.t0 - 1.0, ref.t0 + T + 1.0]:
        p, pd, _ = ref(t)
        assert np.linalg.norm(p - ref.center) == pytest.approx(R, rel=1e-14)  # on the circle
        assert abs((p - ref.center) @ pd) <= 1e-14  # velocity tangent to it
    for t, th in ((ref.t0, ref.start_angle), (ref.t0 + T, ref.goal_angle)):
        p, pd, pdd = ref(t)
        assert np.allclose(p, ref.center + R * (np.cos(th) * ref.u + np.sin(th) * ref.w),
                           atol=1e-15, rtol=0)
        assert np.all(pd == 0) and np.allclose(pdd, 0, atol=1e-15)


@pytest.mark.parametrize("kwargs, err", [
    ({"radius": 0.0}, kdgc.ConfigurationError),
    ({"u": [1.0, 1.0, 0.0], "w": [0.0, 0.0, 1.0], "center": [0, 0, 0]}, kdgc.ConfigurationError),
    ({"u": [1.0, 0.0, 0.0]}, kdgc.ShapeError),
    ({"duration": 0.0}, kdgc.ConfigurationError),
])
def test_bad_arc(kwargs, err):
    args = {"center": [0.0, 0.0], "radius": 0.2, "start_angle": 0.0, "goal_angle": 1.0,
            "duration": 1.0} | kwargs
    with pytest.raises(err):
        kdgc.Arc(**args)


def test_stack_concatenates_parts():
    x_ref = kdgc.LSPB(0.41, 0.46, 1.0, 0.2)
    y_ref = kdgc.Quintic(-0.4, 0.4, 1.0)
    stack = kdgc.StackedReference(x_ref, y_ref)
    for t in (0.0, 0.15, 0.5, 0.9, 1.2):
        out = stack(t)
        for i in range(3):
            assert out[i].shape == (2,)
            assert out[i][0] == x_ref(t)[i][0] and out[i][1] == y_ref(t)[i][0]
    three = kdgc.StackedReference(kdgc.ConstantReference([1.0, 2.0]), y_ref)
    x, xd, xdd = three(0.3)
    assert x.shape == (3,) and np.array_equal(x[:2], [1.0, 2.0])
    assert np.all(xd[:2] == 0) and np.all(xdd[:2] == 0)
    # a Stack is itself a reference that passes validation
    evaluate(stack, 0.4, (2,), "stack")


def test_stack_with_a_bad_part():
    with pytest.raises(kdgc.KdgcError, match="StackedReference part 1"):
        kdgc.StackedReference(kdgc.ConstantReference([1.0]), "not a reference")(0.0)
    with pytest.raises(kdgc.KdgcError, match="tuple"):
        kdgc.StackedReference(kdgc.ConstantReference([1.0]), lambda t: np.zeros(1))(0.0)


def test_constant():
    c = kdgc.ConstantReference([1.0, -2.0])
    x, xd, xdd = c(5.0)
    assert np.array_equal(x, [1.0, -2.0]) and np.all(xd == 0) and np.all(xdd == 0)
    x[0] = 99.0  # the returned value is a copy
    assert c(0.0)[0][0] == 1.0


def test_hold_orientation():
    R0 = pin.rpy.rpyToMatrix(0.1, -0.2, 0.3)
    pos = kdgc.Quintic([0.3, 0.0, 0.5], [0.3, 0.1, 0.5], 1.0)
    ref = kdgc.HoldOrientation(pos, R0)
    for t in (0.0, 0.3, 0.8, 1.5):
        M, twist, acc = ref(t)
        p, pd, pdd = pos(t)
        assert isinstance(M, pin.SE3)
        assert np.array_equal(M.rotation, R0) and np.allclose(M.translation, p)
        assert twist.shape == (6,) and acc.shape == (6,)
        assert np.allclose(twist[:3], pd) and np.all(twist[3:] == 0)
        assert np.allclose(acc[:3], pdd) and np.all(acc[3:] == 0)
        p_d, R_d, tw, ac = evaluate_pose(ref, t, np.eye(3))
        assert np.allclose(p_d, p) and np.array_equal(R_d, R0)
    # a plain position reference holds the given rotation
    p_d, R_d, tw, ac = evaluate_pose(pos, 0.5, R0)
    assert np.array_equal(R_d, R0) and np.allclose(tw[:3], pos(0.5)[1]) and np.all(tw[3:] == 0)
    with pytest.raises(kdgc.ShapeError, match=r"\(3,\)"):
        kdgc.HoldOrientation(kdgc.Quintic([0.0, 0.0], [1.0, 0.0], 1.0), R0)(0.5)


# ----------------------------------------------------------- bad inputs
@pytest.mark.parametrize("make, err, match", [
    (lambda: kdgc.LSPB([0.0], [1.0], 1.0, blend=0.6), kdgc.ConfigurationError, "blend"),
    (lambda: kdgc.LSPB([0.0], [1.0], 1.0, blend=0.0), kdgc.ConfigurationError, "blend"),
    (lambda: kdgc.LSPB([0.0], [1.0], 1.0, blend=-0.1), kdgc.ConfigurationError, "blend"),
    (lambda: kdgc.LSPB([0.0], [1.0], 0.0), kdgc.ConfigurationError, "duration"),
    (lambda: kdgc.Quintic([0.0], [1.0], 0.0), kdgc.ConfigurationError, "duration"),
    (lambda: kdgc.Quintic([0.0], [1.0], -1.0), kdgc.ConfigurationError, "duration"),
    (lambda: kdgc.Quintic([0.0, 0.0], [1.0, 0.0, 0.0], 1.0), kdgc.ShapeError, "goal"),
    (lambda: kdgc.LSPB([10.0, 0.0], [50.0], 1.0, 0.2), kdgc.ShapeError, "goal"),
    (lambda: kdgc.Quintic([0.0, np.nan], [1.0, 0.0], 1.0), kdgc.NonFiniteError, "start"),
    (lambda: kdgc.Quintic([0.0], [1.0], np.inf), kdgc.NonFiniteError, "duration"),
    (lambda: kdgc.LSPB([0.0], [1.0], 1.0, blend=np.nan), kdgc.NonFiniteError, "blend"),
    (lambda: kdgc.Quintic(["a"], [1.0], 1.0), kdgc.ShapeError, "start"),
    # a 2-D start (one row) is refused, not evaluated to (1, 2)-shaped values
    (lambda: kdgc.Quintic([[0.4, -0.4]], [[0.4, 0.4]], 1.0), kdgc.ShapeError,
     r"'start' has shape \(1, 2\), expected shape \('k',\); .*np.ravel\(start\)"),
    (lambda: kdgc.Quintic([0.4, -0.4], [[0.4, 0.4]], 1.0), kdgc.ShapeError, "'goal'"),
    (lambda: kdgc.LSPB([[10.0], [0.0]], [[50.0], [0.0]], 1.0, 0.2), kdgc.ShapeError, "start"),
    (lambda: kdgc.ConstantReference([[10.0, 0.0]]), kdgc.ShapeError, "'value'"),
])
def test_bad_reference_inputs(make, err, match):
    with pytest.raises(err, match=match) as exc:
        make()
    assert isinstance(exc.value, kdgc.KdgcError)


def test_evaluate_rejects_bad_references():
    with pytest.raises(kdgc.KdgcError, match="callable"):
        evaluate(3.0, 0.0, (2,), "position reference")
    with pytest.raises(kdgc.KdgcError, match="tuple"):
        evaluate(lambda t: (np.zeros(2), np.zeros(2)), 0.0, (2,), "position reference")
    with pytest.raises(kdgc.ShapeError, match=r"\(2,\)"):
        evaluate(kdgc.Quintic([0.0] * 3, [1.0] * 3, 1.0), 0.0, (2,), "position reference")
    with pytest.raises(kdgc.NonFiniteError):
        evaluate(lambda t: (np.zeros(2), np.full(2, np.nan), np.zeros(2)), 0.0, (2,), "ref")
    with pytest.raises(kdgc.KdgcError, match="callable"):
        evaluate_pose(None, 0.0, np.eye(3))
