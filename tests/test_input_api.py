"""Bad input to surfaces, references, the model, decompose, simulate and the state: each
case raises a KdgcError whose message says how to fix it, instead of a raw numpy/Python
exception or a silent, wrong acceptance. (That every public argument refuses a value of
the wrong type, shape or range at all: tests/test_input_walk.py; the policies' and the
sensor's bad input: tests/test_policies.py, tests/test_sensing.py; SimulationResult.load:
tests/test_result.py.)"""

from __future__ import annotations

import numpy as np
import pytest

import kdgc
from kdgc._checks import as_array, as_scalar

WALL = kdgc.Plane([0.4, 0.0], [1.0, 0.0])


@pytest.fixture(scope="module")
def planar3():
    return kdgc.load_robot("planar3", load_visuals=False)


def raises(cls, fn, *args, **kwargs):
    """Call fn, expect ``cls`` (a KdgcError), return (error, message)."""
    with pytest.raises(cls) as exc:
        fn(*args, **kwargs)
    assert isinstance(exc.value, kdgc.KdgcError), type(exc.value)
    return exc.value, str(exc.value)


def _implicit(**kw):
    """A k = 1 implicit line x = 0.4 in 2-D."""
    return kdgc.ImplicitSurface(lambda p: p[0] - 0.4, lambda p: np.array([1.0, 0.0]),
                                lambda p: np.zeros((2, 2)), **kw)


class _Idle:
    """A callable controller returning zero torque."""

    dt = 1e-3

    def __call__(self, t, q, v, f):
        return np.zeros(3)


# ------------------------------------------- 1. raw exceptions -> KdgcError
def test_implicit_surface_with_zero_constraints_is_refused():
    _, msg = raises(kdgc.ConfigurationError, _implicit, k=0)
    assert "k" in msg and ">= 1" in msg and "got 0" in msg


@pytest.mark.parametrize("k", ["a", None, [1]])
def test_implicit_surface_k_not_an_integer(k):
    _, msg = raises(kdgc.ConfigurationError, _implicit, k=k)
    assert "must be an integer >= 1" in msg


def test_intersection_of_a_non_surface():
    _, msg = raises(kdgc.ConfigurationError, kdgc.Intersection, WALL, 3)
    assert "argument 1" in msg and "kdgc surface" in msg and "int" in msg


def test_arc_with_a_1d_center():
    err, msg = raises(kdgc.ShapeError, kdgc.Arc, center=[0.0], radius=1.0, start_angle=0.0,
                      goal_angle=1.0, duration=1.0)
    assert err.got == (1,) and "(x, y) or (x, y, z)" in msg


def test_empty_stack():
    _, msg = raises(kdgc.ConfigurationError, kdgc.StackedReference)
    assert "at least one reference" in msg


def test_stack_of_a_non_reference():
    _, msg = raises(kdgc.ConfigurationError, kdgc.StackedReference,
                    kdgc.ConstantReference([1.0]), 3.0)
    assert "part 1" in msg


@pytest.mark.parametrize("cls", [kdgc.Quintic, kdgc.LSPB])
def test_segment_of_a_duration_whose_square_underflows(cls):
    _, msg = raises(kdgc.ConfigurationError, cls, [0.0], [1.0], 1e-300)
    assert "too short" in msg and "1e-150" in msg


def test_lspb_blend_whose_acceleration_overflows():
    _, msg = raises(kdgc.ConfigurationError, kdgc.LSPB, [0.0], [1.0], 1.0, blend=1e-320)
    assert "blend" in msg and "too short" in msg


def test_shortest_duration_evaluates_finitely():
    ref = kdgc.Quintic([0.0], [1.0], 1e-150)
    assert all(np.all(np.isfinite(x)) for x in ref(0.5e-150))


def test_reference_called_with_a_bad_time():
    ref = kdgc.Quintic([0.0], [1.0], 1.0)
    _, msg = raises(kdgc.ShapeError, ref, None)
    assert "'t' is None" in msg


def test_kdgc_model_of_a_non_surface(planar3):
    _, msg = raises(kdgc.ConfigurationError, kdgc.kdgc_model, planar3, planar3.q0,
                    np.zeros(3), surface=3)
    assert "kdgc surface" in msg and "None for free space" in msg


def test_kdgc_model_of_a_non_robot(planar3):
    _, msg = raises(kdgc.KdgcError, kdgc.kdgc_model, "planar3", planar3.q0, np.zeros(3))
    assert "kdgc.load_robot" in msg


def test_kdgc_model_with_a_non_snapshot(planar3):
    _, msg = raises(kdgc.ConfigurationError, kdgc.kdgc_model, planar3, None, None,
                    snapshot=object())
    assert "robot.compute(q, v)" in msg


def test_task_split_of_a_non_snapshot_names_robot_compute():
    _, msg = raises(kdgc.ConfigurationError, kdgc.task_split, WALL, {"p": [0.4, 0.0]})
    assert "Snapshot" in msg and "robot.compute(q, v)" in msg


@pytest.mark.parametrize("args, kw, name", [
    (([1.0, 2.0, 3.0], [1.0], [1.0]), {}, "rdd_P"),
    (([1.0], [], [1.0]), {}, "rdd_F"),
    (([1.0], [1.0], [[1.0]]), {}, "qdd_null"),
    (([1.0], [1.0], [1.0]), {"f_P": [1.0, 2.0]}, "f_P"),
    (([1.0], [1.0], [1.0]), {"f_F": np.zeros(2)}, "f_F"),
    (([1.0], [1.0], [1.0]), {"tau_null": np.zeros(3)}, "tau_null"),
])
def test_kdgc_model_torque_with_wrong_shapes(planar3, args, kw, name):
    model = kdgc.kdgc_model(planar3, planar3.q0, np.zeros(3), WALL)
    err, msg = raises(kdgc.ShapeError, model.torque, *args, **kw)
    assert err.name == name
    assert "l = 1 motion-controlled" in msg and "r = 1 null" in msg


@pytest.mark.parametrize("duration", [1e7, 1e300])
def test_simulate_absurd_duration(planar3, duration):
    _, msg = raises(kdgc.ConfigurationError, kdgc.simulate, planar3, _Idle(),
                    duration=duration)
    assert "samples" in msg and "GiB" in msg
    assert "shorter duration or use a larger dt" in msg


def test_simulate_absurd_sample_count_from_dt(planar3):
    ctrl = _Idle()
    ctrl.dt = 1e-320  # duration / dt overflows to inf
    _, msg = raises(kdgc.ConfigurationError, kdgc.simulate, planar3, ctrl, duration=1.0)
    assert "inf samples" in msg


def test_simulate_duration_below_one_period(planar3):
    _, msg = raises(kdgc.ConfigurationError, kdgc.simulate, planar3, _Idle(), duration=1e-10)
    assert "one control period" in msg


# ------------------------------------------ 2. accepted although invalid
def test_plane_with_a_huge_normal_is_normalised():
    plane = kdgc.Plane([0.0, 0.0], [1e308, 1e308])
    np.testing.assert_allclose(plane.normal, [2**-0.5, 2**-0.5], rtol=1e-15)


def test_plane_with_a_tiny_normal_is_normalised():
    plane = kdgc.Plane([0.4, 0.0], [1e-200, 0.0])
    np.testing.assert_array_equal(plane.normal, [1.0, 0.0])


def test_plane_with_a_zero_normal():
    _, msg = raises(kdgc.ConfigurationError, kdgc.Plane, [0.4, 0.0], [0.0, 0.0])
    assert "non-zero" in msg and "normalised" in msg


def test_plane_ordinary_normal_unchanged():
    n = np.array([3.0, 4.0])
    np.testing.assert_array_equal(kdgc.Plane([0.0, 0.0], n).normal, n / np.linalg.norm(n))


@pytest.mark.parametrize("scale", [1e-200, 1e200])
def test_decompose_of_a_badly_scaled_jacobian(scale):
    J = np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.3]]) * scale
    _, msg = raises(kdgc.ConfigurationError, kdgc.decompose, J)
    assert ("too small" if scale < 1 else "too large") in msg
    assert "SI units" in msg


def test_decompose_without_tolerance_at_an_exact_singularity():
    J = np.array([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    raises(kdgc.SingularConfiguration, kdgc.decompose, J, tol=0.0)


def test_decompose_damping_given_as_a_number():
    # (tol and with_R of the wrong type or range: tests/test_input_walk.py, "decompose-*")
    raises(kdgc.KdgcError, kdgc.decompose, np.eye(2, 3), damping=0.05)


def test_decompose_at_ordinary_scales_is_finite():
    J = np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.3]])
    for scale in (1e-100, 1e-3, 1.0, 1e3, 1e100):
        js = kdgc.decompose(J * scale)
        assert np.all(np.isfinite(js.J_pinv)) and np.all(np.isfinite(js.JJt_inv))
        np.testing.assert_allclose((J * scale) @ js.J_pinv, np.eye(2), atol=1e-12)


def test_implicit_surface_fractional_k():
    _, msg = raises(kdgc.ConfigurationError, _implicit, k=1.7)
    assert "got 1.7" in msg
    assert _implicit(k=1.0).k == 1  # an integral float is an integer (as elsewhere)


@pytest.mark.parametrize("dim", [5, "x", 1, True, 2.5])
def test_implicit_surface_bad_dim(dim):
    _, msg = raises(kdgc.ConfigurationError, _implicit, dim=dim)
    assert "None (any), 2" in msg and "or 3" in msg


def test_implicit_surface_good_dims():
    assert _implicit().dim is None and _implicit(dim=2).dim == 2 and _implicit(dim=3.0).dim == 3


def test_complex_state_is_refused(planar3):
    _, msg = raises(kdgc.ShapeError, planar3.compute, planar3.q0 + 1j, np.zeros(3))
    assert "'q' is complex" in msg and "np.real" in msg


def test_complex_state_into_a_controller_is_refused(planar3):
    ctrl = kdgc.HybridController(planar3, WALL, position=kdgc.Quintic([0.4, -0.4], [0.4, 0.4],
                                                                      1.0))
    _, msg = raises(kdgc.ShapeError, ctrl, 0.0, planar3.q0.astype(complex), np.zeros(3),
                    np.zeros(2))
    assert "complex" in msg


@pytest.mark.parametrize("make", [
    lambda: kdgc.ConstantReference([1.0 + 1j]),
    lambda: kdgc.Quintic(np.array([0.0, 1.0 + 0j]), [1.0, 2.0], 1.0),
    lambda: kdgc.LSPB([0.0], [1.0], 1.0 + 0j),
    lambda: kdgc.Arc([0.1, 0.2j], 0.1, 0.0, 1.0, 1.0),
])
def test_complex_reference_is_refused(make):
    _, msg = raises(kdgc.ShapeError, make)
    assert "complex" in msg


def test_user_reference_returning_complex_is_refused():
    from kdgc.control.references import evaluate

    _, msg = raises(kdgc.ShapeError, evaluate,
                    lambda t: ([1.0 + 1j, 0.0], [0.0, 0.0], [0.0, 0.0]), 0.0, (2,), "position")
    assert "complex" in msg


def test_plane_complex_point_says_complex():
    _, msg = raises(kdgc.ShapeError, kdgc.Plane, [0.4 + 1j, 0.0], [1.0, 0.0])
    assert "'point' is complex" in msg and "('list',)" not in msg


def test_complex_tip_position_is_not_reported_as_a_dimension_mismatch():
    err, msg = raises(kdgc.ShapeError, WALL.phi, np.array([0.4, 0.0], dtype=complex))
    assert not isinstance(err, kdgc.SurfaceMismatch) and "complex" in msg


def test_as_array_refuses_complex_text_and_none_entries():
    for x, word in (([1.0, 1j], "complex"), (np.array([1.0 + 0j]), "complex"),
                    ("1.5", "text"), ([1.0, None], "None")):
        _, msg = raises(kdgc.ShapeError, as_array, x, (None,), "x")
        assert word in msg
    _, msg = raises(kdgc.ShapeError, as_scalar, 1j, "gain")
    assert "'gain' is complex" in msg and "a real number" in msg


def test_as_array_fast_path_returns_the_input():
    x = np.arange(3.0)
    assert as_array(x, (3,), "x") is x
    y = np.arange(3)  # ints are converted, as before
    assert as_array(y, (3,), "y").dtype == np.float64
    assert as_scalar(0.25, "t") == 0.25 and as_scalar(np.float32(0.5), "t") == 0.5
