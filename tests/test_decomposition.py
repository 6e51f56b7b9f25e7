"""The joint-space split (paper eqs. 1-9) and its analytic time derivatives.

Derivatives are checked against central finite differences along smooth
trajectories q(t) = q_c ⊕ δ(t) (⊕ = pin.integrate, so continuous joints stay
on SO(2)); v(t) = ∂(q_c ⊕ δ)/∂δ · δ̇(t). An SVD basis is never differenced
raw: either a gauge-invariant product (N Nᵀ = P_null) is differenced, or the
neighbouring bases are first rotated onto the basis at t by orthogonal
Procrustes, which removes LAPACK's arbitrary rotation up to O(h²).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

import kdgc
from kdgc.decomposition import procrustes_align
from kdgc.errors import CheckFailed

#: time step of the central differences [s]: ≈ ε^(1/3) for unit-speed motion
H = 5e-6
#: acceptance tolerance of the derivative checks (relative, Frobenius)
FD_TOL = 1e-7
#: sample times along each trajectory [s]
TIMES = (0.0, 0.31, 0.77)
N_PATHS = 3


class SmoothPath:
    """q(t) = q_c ⊕ δ(t), δ_i(t) = a_i (sin(w_i t + φ_i) − sin φ_i)."""

    def __init__(self, robot, q_center, rng, amp=0.4):
        n = robot.nv
        self.model = robot.model
        self.qc = q_center
        self.a = amp * rng.uniform(0.5, 1.0, n) * rng.choice([-1.0, 1.0], n)
        self.w = rng.uniform(1.0, 3.0, n)
        self.phi = rng.uniform(0.0, 2 * np.pi, n)

    def delta(self, t):
        return self.a * (np.sin(self.w * t + self.phi) - np.sin(self.phi))

    def q(self, t):
        return pin.integrate(self.model, self.qc, self.delta(t))

    def v(self, t):
        ddelta = self.a * self.w * np.cos(self.w * t + self.phi)
        Jint = pin.dIntegrate(self.model, self.qc, self.delta(t), pin.ArgumentPosition.ARG1)
        return Jint @ ddelta


def rel(fd, an) -> float:
    return float(np.linalg.norm(fd - an) / np.linalg.norm(an))


def well_conditioned_paths(robot, rng, sample_state, count=N_PATHS, max_condition=200.0):
    """Smooth paths whose task Jacobian stays well conditioned at the sample times."""
    paths = []
    while len(paths) < count:
        qc, _ = sample_state(robot, rng, max_condition=50.0)
        path = SmoothPath(robot, qc, rng)
        conds = [
            kdgc.decompose(robot.compute(path.q(t), path.v(t)).J).condition for t in TIMES
        ]
        if max(conds) < max_condition:
            paths.append(path)
    return paths


def random_orthogonal(rng, r):
    Q, Rr = np.linalg.qr(rng.standard_normal((r, r)))
    Q = Q * np.sign(np.diag(Rr))
    if rng.uniform() < 0.5:  # include reflections
        Q[:, 0] *= -1
    return Q


def central_difference(f, path, t, h=H):
    return (f(path.q(t + h)) - f(path.q(t - h))) / (2 * h)


# --------------------------------------------------------------------- (a)
def test_robot_shapes_match_the_task(arm):
    name, robot, (m, r) = arm
    assert (robot.task_dim, robot.redundancy) == (m, r)
    s = robot.compute(robot.q0, np.zeros(robot.nv))
    n = robot.nv
    assert s.M.shape == (n, n) and s.h.shape == (n,)
    assert s.J.shape == (m, n) and s.Jdot.shape == (m, n) and s.pdot.shape == (m,)
    np.testing.assert_allclose(s.Jdot, 0.0, atol=1e-15)  # v = 0


def test_kinova_has_continuous_joints(kinova):
    assert (kinova.nq, kinova.nv) == (9, 6)


def test_jdot_matches_finite_differences(arm, rng, sample_state, record_property):
    name, robot, _ = arm

    def jac(q):
        return robot.compute(q, np.zeros(robot.nv)).J

    worst = 0.0
    for path in well_conditioned_paths(robot, rng, sample_state):
        for t in TIMES:
            s = robot.compute(path.q(t), path.v(t))
            worst = max(worst, rel(central_difference(jac, path, t), s.Jdot))
            np.testing.assert_allclose(s.pdot, s.J @ path.v(t), atol=1e-14)
    record_property("worst", worst)
    assert worst <= FD_TOL, f"{name}: J̇ relative error {worst:.2e}"


def test_pose_jdot_includes_angular_rows(panda_pose, rng, sample_state):
    """The pose task's J̇ rows 3..5 are not zero (the angular part is really there)."""
    q, v = sample_state(panda_pose, rng)
    s = panda_pose.compute(q, v)
    assert np.linalg.norm(s.Jdot[3:]) > 1e-2
    np.testing.assert_array_equal(s.J, s.J6)


# --------------------------------------------------------------------- (b)
def test_split_derivatives_match_finite_differences(arm, rng, sample_state, record_property):
    name, robot, _ = arm
    zero = np.zeros(robot.nv)

    def split(q):
        return kdgc.decompose(robot.compute(q, zero).J)

    worst = dict.fromkeys(("J_pinv_dot", "P_null_dot", "Ndot", "Rdot", "RRt_dot"), 0.0)
    for path in well_conditioned_paths(robot, rng, sample_state):
        for t in TIMES:
            js = kdgc.decompose(robot.compute(path.q(t), path.v(t)))
            sp, sm = split(path.q(t + H)), split(path.q(t - H))
            d = 2 * H

            fd = (sp.J_pinv - sm.J_pinv) / d
            worst["J_pinv_dot"] = max(worst["J_pinv_dot"], rel(fd, js.J_pinv_dot))

            # gauge invariant: d/dt (N Nᵀ) = Ṅ Nᵀ + N Ṅᵀ
            fd = (sp.P_null - sm.P_null) / d
            an = js.Ndot @ js.N.T + js.N @ js.Ndot.T
            worst["P_null_dot"] = max(worst["P_null_dot"], rel(fd, an))
            an = js.Rdot @ js.R.T + js.R @ js.Rdot.T
            worst["RRt_dot"] = max(worst["RRt_dot"], rel(-fd, an))

            # basis: neighbours rotated onto the basis at t. LAPACK's basis is
            # often locally smooth, so the neighbours are also handed over in a
            # random gauge (as LAPACK does at times, see the continuity test):
            # the alignment must undo it.
            for gauge in (False, True):
                Qp, Qm = (random_orthogonal(rng, js.r), random_orthogonal(rng, js.r)) \
                    if gauge else (np.eye(js.r), np.eye(js.r))
                Np, Nm = procrustes_align(sp.N @ Qp, js.N), procrustes_align(sm.N @ Qm, js.N)
                worst["Ndot"] = max(worst["Ndot"], rel((Np - Nm) / d, js.Ndot))
                Qp, Qm = (random_orthogonal(rng, js.m), random_orthogonal(rng, js.m)) \
                    if gauge else (np.eye(js.m), np.eye(js.m))
                Rp, Rm = procrustes_align(sp.R @ Qp, js.R), procrustes_align(sm.R @ Qm, js.R)
                worst["Rdot"] = max(worst["Rdot"], rel((Rp - Rm) / d, js.Rdot))
    for key, val in worst.items():
        record_property(key, val)
    assert max(worst.values()) <= FD_TOL, f"{name}: {worst}"


# --------------------------------------------------------------------- (c)
def test_identities_hold_at_random_states(arm, rng, sample_state, record_property):
    name, robot, _ = arm
    worst = 0.0
    for _ in range(100):
        q, v = sample_state(robot, rng)
        js = kdgc.decompose(robot.compute(q, v))
        res = js.check(tol=1e-12)
        assert {"(3) J+J = R R^T", "(4) I - J+J = N N^T", "(8) R (JR)^-1 = J+"} <= set(res)
        worst = max(worst, max(res.values()))
    record_property("worst", worst)
    assert worst <= 1e-12, f"{name}: {worst:.2e}"


def test_split_against_numpy(arm, rng, sample_state):
    """J⁺, P_null, σ and the bases against independent numpy computations."""
    name, robot, (m, r) = arm
    for _ in range(20):
        q, v = sample_state(robot, rng)
        s = robot.compute(q, v)
        js = kdgc.decompose(s.J, s.Jdot)
        assert js.N.shape == (robot.nv, r) and js.R.shape == (robot.nv, m)
        Jp = np.linalg.pinv(s.J)
        scale = np.linalg.norm(Jp)
        assert np.linalg.norm(js.J_pinv - Jp) <= 1e-12 * scale
        assert np.linalg.norm(js.P_null - (np.eye(robot.nv) - Jp @ s.J)) <= 1e-12
        np.testing.assert_allclose(js.singular_values, np.linalg.svd(s.J, compute_uv=False),
                                   rtol=1e-12)
        np.testing.assert_allclose(js.JJt_inv, np.linalg.inv(s.J @ s.J.T), rtol=1e-10,
                                   atol=1e-12 * np.linalg.norm(js.JJt_inv))
        assert js.manipulability == pytest.approx(np.sqrt(np.linalg.det(s.J @ s.J.T)),
                                                  rel=1e-10)
        # J̇⁺ closed form of docs/conventions.md §2, written independently
        JJt_inv = np.linalg.inv(s.J @ s.J.T)
        Jpd = -Jp @ s.Jdot @ Jp + (np.eye(robot.nv) - Jp @ s.J) @ s.Jdot.T @ JJt_inv
        assert np.linalg.norm(js.J_pinv_dot - Jpd) <= 1e-10 * np.linalg.norm(Jpd)


def test_decompose_accepts_a_snapshot(planar3):
    s = planar3.compute(planar3.q0, np.array([0.3, -0.2, 0.5]))
    a, b = kdgc.decompose(s), kdgc.decompose(s.J, s.Jdot)
    np.testing.assert_array_equal(a.Ndot, b.Ndot)
    np.testing.assert_array_equal(a.J_pinv_dot, b.J_pinv_dot)
    assert kdgc.decompose(s.J).Ndot is None


CORRUPTIONS = {
    "N doubled": lambda js: dataclasses.replace(js, N=2 * js.N),
    "N not null": lambda js: dataclasses.replace(js, N=np.roll(js.N, 1, axis=0)),
    "R not orthonormal": lambda js: dataclasses.replace(js, R=1.01 * js.R),
    "J_pinv off": lambda js: dataclasses.replace(js, J_pinv=js.J_pinv * (1 + 1e-9)),
    "Ndot off": lambda js: dataclasses.replace(js, Ndot=js.Ndot + 1e-8),
    "Ndot sign": lambda js: dataclasses.replace(js, Ndot=-js.Ndot),
    "J_pinv_dot off": lambda js: dataclasses.replace(js, J_pinv_dot=1.001 * js.J_pinv_dot),
    "Rdot not transport": lambda js: dataclasses.replace(js, Rdot=js.Rdot + js.R),
}


@pytest.mark.parametrize("corruption", list(CORRUPTIONS))
def test_check_fails_on_a_corrupted_split(panda_position, rng, sample_state, corruption):
    q, v = sample_state(panda_position, rng)
    js = kdgc.decompose(panda_position.compute(q, v))
    js.check()
    bad = CORRUPTIONS[corruption](js)
    with pytest.raises(CheckFailed) as exc:
        bad.check()
    assert isinstance(exc.value, kdgc.KdgcError)
    assert "identities violated" in str(exc.value)
    assert max(exc.value.residuals.values()) > 1e-12


# --------------------------------------------------------------------- (d)
def gauge_invariants(robot, s, js, u):
    """Torque-level quantities that may depend on N only through the subspace."""
    N, Nd = js.N, js.Ndot
    g = robot.compute(s.q, np.zeros(robot.nv)).h
    g = g if np.linalg.norm(g) > 0 else u[::-1].copy()  # gravity off: any joint vector
    return {
        "M N N^T u": s.M @ N @ (N.T @ u),
        "M Ndot N^T v": s.M @ Nd @ (N.T @ s.v),
        "N N^T g": N @ (N.T @ g),
        "N Ndot^T g": N @ (Nd.T @ g),
        "Ndot N^T + N Ndot^T": Nd @ N.T + N @ Nd.T,
    }


def test_torques_do_not_depend_on_the_null_basis(arm, rng, sample_state, record_property):
    name, robot, _ = arm
    worst = 0.0
    for _ in range(20):
        q, v = sample_state(robot, rng)
        s = robot.compute(q, v)
        js = kdgc.decompose(s)
        Q = random_orthogonal(rng, js.r) if js.r > 1 else -np.eye(1)
        js2 = js.with_null_basis(js.N @ Q)
        assert np.linalg.norm(js2.N - js.N) > 0.1  # a different basis
        assert np.linalg.norm(js2.Ndot - js.Ndot) > 1e-6 * np.linalg.norm(js.Ndot)
        js2.check()
        u = rng.standard_normal(robot.nv)
        a, b = gauge_invariants(robot, s, js, u), gauge_invariants(robot, s, js2, u)
        for key in a:
            scale = max(1.0, np.linalg.norm(a[key]))
            worst = max(worst, np.linalg.norm(a[key] - b[key]) / scale)
    record_property("worst", worst)
    assert worst <= 1e-10, f"{name}: {worst:.2e}"


def test_torques_do_not_depend_on_which_basis_lapack_returns(arm, rng, sample_state,
                                                            record_property):
    """U J has the same null space as J (U orthogonal) but LAPACK returns another N."""
    name, robot, (m, r) = arm
    worst = 0.0
    differs = 0
    for _ in range(20):
        q, v = sample_state(robot, rng)
        s = robot.compute(q, v)
        U = random_orthogonal(rng, m)
        js = kdgc.decompose(s)
        js2 = kdgc.decompose(U @ s.J, U @ s.Jdot)
        differs += np.linalg.norm(js2.N - js.N) > 1e-3
        u = rng.standard_normal(robot.nv)
        a, b = gauge_invariants(robot, s, js, u), gauge_invariants(robot, s, js2, u)
        for key in a:
            scale = max(1.0, np.linalg.norm(a[key]))
            worst = max(worst, np.linalg.norm(a[key] - b[key]) / scale)
    record_property("worst", worst)
    assert worst <= 1e-10, f"{name}: {worst:.2e}"
    if r > 1:  # for r = 1 LAPACK may return the same sign; the test above covers it
        assert differs > 0


# --------------------------------------------------------------------- (e)
def test_continued_null_basis_is_continuous(panda_position, record_property):
    """1 kHz along a smooth 1.5 s path: LAPACK's basis jumps, the continued one does not."""
    robot = panda_position
    dt, steps = 1e-3, 1500
    a = 0.2 * np.ones(robot.nv)
    w = np.array([1.3, 2.1, 1.7, 2.9, 1.1, 2.3, 3.1])
    cont = kdgc.NullBasisContinuation()
    raw_jump, cont_jump, proj_jump, transport = [], [], [], []
    prev = None
    for k in range(steps + 1):
        t = k * dt
        q = robot.q0 + a * np.sin(w * t)
        v = a * w * np.cos(w * t)
        js = kdgc.decompose(robot.compute(q, v))
        jc = cont(js)
        assert jc.r == 4
        np.testing.assert_allclose(jc.N.T @ jc.N, np.eye(4), atol=1e-12)
        np.testing.assert_allclose(jc.N @ jc.N.T, js.P_null, atol=1e-12)
        np.testing.assert_allclose(jc.Ndot, -js.J_pinv @ js.Jdot @ jc.N, atol=1e-12)
        if prev is not None:
            raw_jump.append(np.linalg.norm(js.N - prev[0].N))
            cont_jump.append(np.linalg.norm(jc.N - prev[1].N))
            proj_jump.append(np.linalg.norm(js.P_null - prev[0].P_null))
            # the continued basis moves by its analytic derivative (midpoint rule)
            step = (jc.N - prev[1].N) / dt
            mid = 0.5 * (jc.Ndot + prev[1].Ndot)
            transport.append(np.linalg.norm(step - mid) / max(np.linalg.norm(mid), 1e-3))
        prev = (js, jc)
    raw_jump, cont_jump = np.array(raw_jump), np.array(cont_jump)
    record_property("raw_max", raw_jump.max())
    record_property("raw_jumps_over_0.5", int(np.sum(raw_jump > 0.5)))
    record_property("cont_max", cont_jump.max())
    record_property("proj_max", max(proj_jump))
    record_property("transport_max", max(transport))
    assert max(proj_jump) <= 0.01  # the null space itself moves smoothly
    assert cont_jump.max() <= 0.01
    assert raw_jump.max() > 0.5  # LAPACK's basis jumps at least once
    assert max(transport) <= 1e-5
    cont.reset()
    assert cont.N_prev is None


def test_continuation_fixes_sign_flips_for_r1(planar3):
    cont = kdgc.NullBasisContinuation()
    js = kdgc.decompose(planar3.compute(planar3.q0, np.zeros(3)))
    first = cont(js)
    flipped = cont(js.with_null_basis(-js.N))
    np.testing.assert_allclose(flipped.N, first.N, atol=1e-15)
    np.testing.assert_allclose(flipped.Ndot, first.Ndot, atol=1e-15)


# --------------------------------------------------------------------- (f)
def test_stretched_planar_arm_is_singular(planar3):
    s = planar3.compute(np.zeros(3), np.zeros(3))
    with pytest.raises(kdgc.SingularConfiguration) as exc:
        kdgc.decompose(s.J, s.Jdot)
    msg = str(exc.value)
    assert "singular" in msg and "sigma_min" in msg
    assert exc.value.sigma_min <= 1e-12
    assert f"{exc.value.sigma_min:.3e}" in msg
    assert exc.value.sigma_max == pytest.approx(np.linalg.norm(s.J, 2), rel=1e-12)


def test_nearly_stretched_arm_is_not_singular(planar3):
    js = kdgc.decompose(planar3.compute(np.array([0.0, 1e-3, 1e-3]), np.zeros(3)).J)
    assert js.singular_values[-1] > 0
    js.check(tol=1e-9)


def test_procrustes_one_direction_is_the_svd_rotation():
    """For r = 1 the orthogonal Procrustes rotation is a sign: the shortcut equals the SVD."""
    rng = np.random.default_rng(5)
    for _ in range(50):
        B = rng.normal(size=(7, 1))
        B /= np.linalg.norm(B)
        B_prev = rng.normal(size=(7, 1))
        W, _, Zt = np.linalg.svd(B.T @ B_prev)
        np.testing.assert_allclose(procrustes_align(B, B_prev), B @ (W @ Zt), atol=1e-15)


def test_procrustes_one_direction_rejects_nan():
    B = np.ones((3, 1)) / np.sqrt(3.0)
    bad = B.copy()
    bad[1, 0] = np.nan
    with pytest.raises(kdgc.NonFiniteError, match="'B_prev'.*index \\[1\\]"):
        procrustes_align(B, bad)
