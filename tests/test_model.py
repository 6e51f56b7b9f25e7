"""The KDGC model (paper eqs. 15-27) and the second-order kinematics it needs.

* T and T⁻¹ of eq. (15) are inverse, and q̇ = T (ṙ_P; ṙ_F; q̇_null);
* Ṫ against central differences of T along smooth trajectories q(t). T's
  E_P (l > 1) and N columns are basis dependent: the neighbouring blocks are
  rotated onto those at t by orthogonal Procrustes before differencing (O(h²)
  error); gauge-free products (J⁺E_P E_Pᵀ, N Nᵀ) are also differenced raw;
* eq. (18): KDGCModel.torque(accelerations(q̈), f_P, f_F, τ_null) equals
  M q̈ + h + Jᵀ(E_P f_P + E_F f_F) + N τ_null, and h̃ = M Ṫ x̄̇ + h, on the
  planar arm (circle) and the Panda ("position" on a cylinder, "pose" on a
  sphere);
* Ã of eq. (27): nonsingular at the paper's start, its condition grows toward
  the stretched (singular) arm, and it does not depend on the bases N, E_P;
* ∂J/∂q (kdgc.kinematics.jacobian_hessian) and the manipulability gradient
  with its time derivative against central differences.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

import kdgc
from kdgc.decomposition import procrustes_align
from kdgc.kinematics import jacobian_hessian, manipulability_gradient
from kdgc.registry import example_robot_data_share

SEED = 4412
#: central-difference step in time [s] / in a joint [rad]
H = 5e-6
FD_TOL = 1e-7
EQ18_TOL = 1e-9


@pytest.fixture(scope="module")
def robots():
    """Each robot/task once (visual geometry is not needed)."""
    panda = kdgc.load_robot("panda", task="position", load_visuals=False)
    return {
        "planar3": kdgc.load_robot("planar3", load_visuals=False),
        "panda_position": panda,
        "panda_pose": panda.with_task("pose"),
        "xarm7_position": kdgc.load_robot("xarm7", load_visuals=False),
        # three continuous joints (SO(2)): nq = 9, nv = 6
        "kinova_position": kdgc.Robot.from_urdf(
            example_robot_data_share()
            / "example-robot-data/robots/kinova_description/robots/kinova.urdf",
            tip_frame="j2s6s200_end_effector", task="position", load_visuals=False),
    }


def surface_for(name, p):
    """A curved surface near the tip position p (d,), tip well away from its centre/axis."""
    if name == "planar3":
        return kdgc.Sphere(center=[0.6, 0.0], radius=0.2)
    if name.startswith("panda_position") or name.startswith("xarm7"):
        return kdgc.Cylinder(point=p + [0.25, 0.05, 0.0], axis=[0.2, 1.0, 0.3], radius=0.2)
    return kdgc.Sphere(center=p + [0.1, -0.1, -0.3], radius=0.3)


def rel(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(b))


def random_state(robot, rng, spread=0.8, vmax=1.5, max_condition=200.0):
    """A random state q0 ⊕ δ with a well-conditioned task Jacobian."""
    for _ in range(1000):
        q = pin.integrate(robot.model, robot.q0, rng.uniform(-spread, spread, robot.nv))
        v = rng.uniform(-vmax, vmax, robot.nv)
        sv = np.linalg.svd(robot.compute(q, v).J, compute_uv=False)
        if sv[0] < max_condition * sv[-1]:
            return q, v
    raise RuntimeError("no well-conditioned state")  # pragma: no cover


class Trajectory:
    """q(t) = q_c + a (sin(w t + φ) − sin φ), a smooth joint path (revolute arms)."""

    def __init__(self, qc, rng, amp=0.3):
        n = qc.shape[0]
        self.qc = qc
        self.a = amp * rng.uniform(0.5, 1.0, n) * rng.choice([-1.0, 1.0], n)
        self.w = rng.uniform(1.0, 3.0, n)
        self.ph = rng.uniform(0.0, 2 * np.pi, n)

    def q(self, t):
        return self.qc + self.a * (np.sin(self.w * t + self.ph) - np.sin(self.ph))

    def v(self, t):
        return self.a * self.w * np.cos(self.w * t + self.ph)


ARMS_EQ18 = ["planar3", "panda_position", "panda_pose"]


# -------------------------------------------------------------- eq. (15)
@pytest.mark.parametrize("name", ARMS_EQ18 + ["xarm7_position"])
def test_transform_and_inverse(robots, name):
    robot = robots[name]
    rng = np.random.default_rng(SEED)
    for _ in range(5):
        q, v = random_state(robot, rng)
        s = robot.compute(q, v)
        model = kdgc.kdgc_model(robot, q, v, surface_for(name, s.p))
        n = robot.nv
        assert model.T.shape == (n, n) and model.T_inv.shape == (n, n)
        assert np.abs(model.T_inv @ model.T - np.eye(n)).max() <= 1e-12
        assert np.abs(model.T @ model.T_inv - np.eye(n)).max() <= 1e-12
        rP, rF, qn = model.velocities
        k = model.split.k
        assert rP.shape == (robot.task_dim - k,) and rF.shape == (k,)
        assert qn.shape == (robot.redundancy,)
        assert np.allclose(model.T @ np.concatenate([rP, rF, qn]), v, atol=1e-12, rtol=0)
        # the filtering property: the velocities are T⁻¹ q̇
        assert np.allclose(model.T_inv @ v, np.concatenate([rP, rF, qn]), atol=1e-12, rtol=0)
        # and (ṙ_P; ṙ_F) are the components of ṗ along E
        assert np.allclose(model.split.E @ np.r_[rP, rF], s.pdot, atol=1e-12, rtol=0)


def test_free_space_model_is_the_plain_decomposition(robots):
    robot = robots["panda_position"]
    q, v = random_state(robot, np.random.default_rng(SEED))
    model = kdgc.kdgc_model(robot, q, v, None)
    assert model.split.k == 0 and np.array_equal(model.split.E_P, np.eye(3))
    assert np.allclose(model.T[:, :3], model.joint.J_pinv, atol=0, rtol=0)


# ---------------------------------------------------- Ṫ by differences
def _aligned_T(robot, name, q, v, surf, ref=None):
    """T = [J⁺E_P | J⁺E_F | N] with E_P and N rotated onto those of ``ref``."""
    model = kdgc.kdgc_model(robot, q, v, surf)
    Jp, E_P, E_F, N = model.joint.J_pinv, model.split.E_P, model.split.E_F, model.joint.N
    if ref is not None:
        E_P = procrustes_align(E_P, ref.split.E_P)
        N = procrustes_align(N, ref.joint.N)
    return model, np.hstack([Jp @ E_P, Jp @ E_F, N])


@pytest.mark.parametrize("name", ARMS_EQ18 + ["xarm7_position"])
def test_T_dot_matches_finite_differences(robots, name, record_property):
    robot = robots[name]
    rng = np.random.default_rng(SEED + 1)
    worst = worst_free = 0.0
    for _ in range(3):
        qc, _ = random_state(robot, rng, max_condition=50.0)
        traj = Trajectory(qc, rng)
        surf = surface_for(name, robot.compute(qc, np.zeros(robot.nv)).p)
        for t in (0.0, 0.37):
            model, T = _aligned_T(robot, name, traj.q(t), traj.v(t), surf)
            _, Tp = _aligned_T(robot, name, traj.q(t + H), traj.v(t + H), surf, model)
            _, Tm = _aligned_T(robot, name, traj.q(t - H), traj.v(t - H), surf, model)
            assert np.allclose(T, model.T, atol=1e-13 * np.linalg.norm(T), rtol=0)
            worst = max(worst, rel((Tp - Tm) / (2 * H), model.T_dot))
            # gauge-free products, differenced without alignment
            l = model.split.l
            E_P, E_Pd = model.split.E_P, model.split.E_P_dot
            N, Nd = model.joint.N, model.joint.Ndot

            def gauge_free(q, v, surf=surf, l=l):
                m = kdgc.kdgc_model(robot, q, v, surf)
                Tq = m.T
                return np.hstack([Tq[:, :l] @ m.split.E_P.T, m.joint.N @ m.joint.N.T])

            fd = (gauge_free(traj.q(t + H), traj.v(t + H))
                  - gauge_free(traj.q(t - H), traj.v(t - H))) / (2 * H)
            an = np.hstack([model.T_dot[:, :l] @ E_P.T + model.T[:, :l] @ E_Pd.T,
                            Nd @ N.T + N @ Nd.T])
            worst_free = max(worst_free, rel(fd, an))
    record_property("worst_rel_T_dot", worst)
    record_property("worst_rel_gauge_free", worst_free)
    assert worst <= FD_TOL
    assert worst_free <= FD_TOL


# -------------------------------------------------------------- eq. (18)
@pytest.mark.parametrize("name", ARMS_EQ18)
def test_eq18_identity(robots, name, record_property):
    robot = robots[name]
    rng = np.random.default_rng(SEED + 2)
    worst = worst_h = 0.0
    for _ in range(8):
        q, v = random_state(robot, rng)
        s = robot.compute(q, v)
        model = kdgc.kdgc_model(robot, q, v, surface_for(name, s.p), snapshot=s)
        ts, js = model.split, model.joint
        n, r = robot.nv, robot.redundancy
        qdd = rng.uniform(-5.0, 5.0, n)
        f_P = rng.uniform(-20.0, 20.0, ts.l)
        f_F = rng.uniform(-50.0, 50.0, ts.k)
        tau_null = rng.uniform(-5.0, 5.0, r)
        acc = model.accelerations(qdd)
        assert [a.shape for a in acc] == [(ts.l,), (ts.k,), (r,)]
        tau = model.torque(*acc, f_P, f_F, tau_null)
        expected = s.M @ qdd + s.h + s.J.T @ (ts.E_P @ f_P + ts.E_F @ f_F) + js.N @ tau_null
        worst = max(worst, rel(tau, expected))
        # without external forces: τ = M q̈ + h
        worst = max(worst, rel(model.torque(*acc), s.M @ qdd + s.h))
        # q̈ = T x̄̈ + Ṫ x̄̇ (the accelerations are in the gauge of Ṫ)
        xdot, xdd = np.concatenate(model.velocities), np.concatenate(acc)
        worst = max(worst, rel(model.T @ xdd + model.T_dot @ xdot, qdd))
        # h̃ = M Ṫ x̄̇ + h (eq. 23), and its closed form written with numpy's pinv:
        # M⁻¹(h̃ − h) = J⁺(ĖEᵀṗ − J̇q̇) + (I − J⁺J) J̇ᵀ (JJᵀ)⁻¹ ṗ
        assert rel(model.h_tilde, s.M @ (model.T_dot @ xdot) + s.h) <= 1e-13
        Jp = np.linalg.pinv(s.J)
        E, Ed = ts.E, ts.E_dot
        closed = (Jp @ (Ed @ (E.T @ s.pdot) - s.Jdot @ v)
                  + (np.eye(n) - Jp @ s.J) @ (s.Jdot.T @ np.linalg.solve(s.J @ s.J.T, s.pdot)))
        worst_h = max(worst_h, rel(model.h_tilde, s.M @ closed + s.h))
    record_property("worst_rel_eq18", worst)
    record_property("worst_rel_h_tilde", worst_h)
    assert worst <= EQ18_TOL
    assert worst_h <= EQ18_TOL


@pytest.mark.parametrize("name", ARMS_EQ18)
def test_eq18_holds_in_any_basis(robots, name):
    """Rotating N and E_P (keeping the transport-gauge derivatives) changes the
    decomposed accelerations but not the torque of eq. (18)."""
    robot = robots[name]
    rng = np.random.default_rng(SEED + 3)
    q, v = random_state(robot, rng)
    s = robot.compute(q, v)
    model = kdgc.kdgc_model(robot, q, v, surface_for(name, s.p), snapshot=s)
    Qn = _random_orthogonal(rng, robot.redundancy)
    Qp = _random_orthogonal(rng, model.split.l)
    ts = model.split
    split = dataclasses.replace(ts, E_P=ts.E_P @ Qp, E_P_dot=ts.E_P_dot @ Qp)
    other = kdgc.KDGCModel(s, model.joint.with_null_basis(model.joint.N @ Qn), split)
    qdd = rng.uniform(-5.0, 5.0, robot.nv)
    f_P, f_F = rng.uniform(-5, 5, ts.l), rng.uniform(-5, 5, ts.k)
    a = model.torque(*model.accelerations(qdd), f_P, f_F)
    b = other.torque(*other.accelerations(qdd), Qp.T @ f_P, f_F)
    assert rel(b, a) <= 1e-11
    assert np.abs(other.T_inv @ other.T - np.eye(robot.nv)).max() <= 1e-12


def _random_orthogonal(rng, r):
    Q, Rr = np.linalg.qr(rng.standard_normal((r, r)))
    Q = Q * np.sign(np.diag(Rr))
    if np.linalg.det(Q) > 0:  # always a reflection: a sign flip for r = 1
        Q[:, 0] *= -1.0
    return Q


# -------------------------------------------------------------- eq. (27)
def test_A_tilde_nonsingular_at_the_paper_start(robots):
    robot = robots["planar3"]
    wall = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
    model = kdgc.kdgc_model(robot, robot.q0, np.zeros(3), wall)
    A = model.A_tilde
    assert A.shape == (3, 3)
    sv = np.linalg.svd(A, compute_uv=False)
    assert sv[-1] > 1e-2
    assert 1.0 < model.A_condition < 1e3
    assert model.A_condition == pytest.approx(sv[0] / sv[-1], rel=1e-12)
    # the columns are M J⁺E_P, JᵀE_F, M N
    s, js, ts = model.snapshot, model.joint, model.split
    assert np.allclose(A[:, 0], s.M @ js.J_pinv @ ts.E_P[:, 0], atol=1e-12, rtol=0)
    assert np.allclose(A[:, 1], s.J.T @ ts.E_F[:, 0], atol=1e-12, rtol=0)
    assert np.allclose(A[:, 2], s.M @ js.N[:, 0], atol=1e-12, rtol=0)


@pytest.mark.parametrize("joints", ["2,3", "all"])
def test_A_condition_grows_toward_the_stretched_arm(robots, joints, record_property):
    robot = robots["planar3"]
    wall = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
    conds = []
    for scale in (1.0, 0.5, 0.2, 0.1, 0.03, 0.01, 0.003, 0.001):
        q = robot.q0.copy()
        if joints == "all":
            q = q * scale
        else:
            q[1:] *= scale
        conds.append(kdgc.kdgc_model(robot, q, np.zeros(3), wall).A_condition)
    record_property("A_condition", conds)
    assert all(b > a for a, b in zip(conds[:-1], conds[1:], strict=True)), conds
    assert conds[-1] > 500.0 * conds[0]


@pytest.mark.parametrize("name", ARMS_EQ18)
def test_A_condition_is_gauge_invariant(robots, name):
    robot = robots[name]
    rng = np.random.default_rng(SEED + 4)
    for _ in range(3):
        q, v = random_state(robot, rng)
        s = robot.compute(q, v)
        model = kdgc.kdgc_model(robot, q, v, surface_for(name, s.p), snapshot=s)
        Qn = _random_orthogonal(rng, robot.redundancy)
        other = kdgc.KDGCModel(s, model.joint.with_null_basis(model.joint.N @ Qn), model.split)
        assert not np.allclose(other.A_tilde, model.A_tilde)
        assert other.A_condition == pytest.approx(model.A_condition, rel=1e-10)
        Qp = _random_orthogonal(rng, model.split.l)
        split = dataclasses.replace(model.split, E_P=model.split.E_P @ Qp)
        both = kdgc.KDGCModel(s, other.joint, split)
        assert both.A_condition == pytest.approx(model.A_condition, rel=1e-10)


# ------------------------------------------------------------ kinematics
KIN_ARMS = ["planar3", "panda_position", "panda_pose", "xarm7_position", "kinova_position"]


def _jacobian(robot, q):
    return robot.compute(q, np.zeros(robot.nv)).J


def _plus(robot, q, dq):
    """q ⊕ dq (pin.integrate: continuous joints stay on SO(2))."""
    return pin.integrate(robot.model, q, dq)


@pytest.mark.parametrize("name", KIN_ARMS)
def test_jacobian_hessian_matches_finite_differences(robots, name, record_property):
    robot = robots[name]
    rng = np.random.default_rng(SEED + 5)
    n, m = robot.nv, robot.task_dim
    worst = worst_dot = 0.0
    for _ in range(4):
        q, v = random_state(robot, rng)
        s = robot.compute(q, v)
        Hq, Hd = jacobian_hessian(s)
        assert Hq.shape == (m, n, n) and Hd.shape == (m, n, n)
        H_fd = np.empty((m, n, n))
        for i in range(n):
            dq = np.zeros(n)
            dq[i] = H
            H_fd[:, :, i] = (_jacobian(robot, _plus(robot, q, dq))
                             - _jacobian(robot, _plus(robot, q, -dq))) / (2 * H)
        worst = max(worst, rel(H_fd, Hq))
        # ∂J/∂q · v = J̇
        assert rel(np.einsum("ajk,k->aj", Hq, v), s.Jdot) <= 1e-12
        # Ḣ = d/dt ∂J/∂q along q(t) = q ⊕ v t
        sp, sm = robot.compute(_plus(robot, q, H * v), v), robot.compute(_plus(robot, q, -H * v), v)
        Hd_fd = (jacobian_hessian(sp, with_dot=False)[0]
                 - jacobian_hessian(sm, with_dot=False)[0]) / (2 * H)
        worst_dot = max(worst_dot, rel(Hd_fd, Hd))
        assert jacobian_hessian(s, with_dot=False)[1] is None
    record_property("worst_rel_dJ_dq", worst)
    record_property("worst_rel_dJ_dq_dot", worst_dot)
    assert worst <= FD_TOL
    assert worst_dot <= FD_TOL


def _manipulability(robot, q):
    J = _jacobian(robot, q)
    return float(np.sqrt(np.linalg.det(J @ J.T)))


@pytest.mark.parametrize("name", KIN_ARMS)
def test_manipulability_gradient_matches_finite_differences(robots, name, record_property):
    robot = robots[name]
    rng = np.random.default_rng(SEED + 6)
    n = robot.nv
    worst = worst_dot = 0.0
    for _ in range(4):
        q, v = random_state(robot, rng)
        s = robot.compute(q, v)
        js = kdgc.decompose(s.J, s.Jdot)
        mval, grad, gdot = manipulability_gradient(s, js.J_pinv, js.J_pinv_dot)
        assert mval == pytest.approx(np.prod(js.singular_values), rel=1e-12)
        g_fd = np.empty(n)
        for i in range(n):
            dq = np.zeros(n)
            dq[i] = H
            g_fd[i] = (_manipulability(robot, _plus(robot, q, dq))
                       - _manipulability(robot, _plus(robot, q, -dq))) / (2 * H)
        worst = max(worst, rel(g_fd, grad))

        def grad_at(qq, vv=v):
            ss = robot.compute(qq, vv)
            jj = kdgc.decompose(ss.J, ss.Jdot)
            return manipulability_gradient(ss, jj.J_pinv, jj.J_pinv_dot)[1]

        gd_fd = (grad_at(_plus(robot, q, H * v)) - grad_at(_plus(robot, q, -H * v))) / (2 * H)
        worst_dot = max(worst_dot, rel(gd_fd, gdot))
    record_property("worst_rel_grad_m", worst)
    record_property("worst_rel_grad_m_dot", worst_dot)
    assert worst <= FD_TOL
    assert worst_dot <= FD_TOL
