"""Exactness of the closed loops (paper eqs. 24-26, 28-30, 27) in simulation.

Every check recomputes, at each control sample of a :func:`kdgc.simulate`
run, the joint acceleration the plant actually had,
q̈ = ABA(q, v, τ − Jᵀf) (``robot.forward_dynamics``), and compares the
resulting task/null accelerations with the outer-loop commands computed here
from the references, the gains and the sample history, independently of
``kdgc.control.laws``:

* (a) free space: p̈ = u_P (eq. 24 with E = I) and N q̈_null = N u_null
  (eq. 26, written with the projector of numpy's pinv so it is gauge free);
* (b) impedance: the target impedances (28)-(30) with projected errors;
* (c) hybrid in contact: Ã (r̈_P − u_P; f_F − u_F; q̈_null − u_null) =
  −M J⁺E_F r̈_F, which follows from eq. (18) and the law (22)-(23) without
  assumption (19);
* (d) the torque does not depend on the null basis decompose returns;
* (e) the simulator conserves energy for a passive arm;
* (f) a controller rejects bad input and keeps its state; bad gains.

The integrators are sums of the sampled errors (rectangular rule, current
sample included) kept in world/joint axes, as documented in
:func:`kdgc.control.laws.hybrid_torque`; the tests rebuild them from the samples.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

import kdgc
import kdgc.control.numpy_step
import kdgc.control.policies
from kdgc.decomposition import decompose
from kdgc.simulation.engines import Plant as _Plant

SEED = 9127
DT = 1e-3
#: acceptance tolerance of the closed-loop identities (relative)
TOL = 1e-8


@pytest.fixture(scope="module")
def robots():
    panda = kdgc.load_robot("panda", task="position", load_visuals=False)
    return {
        "planar3": kdgc.load_robot("planar3", load_visuals=False),
        "panda_position": panda,
        "panda_pose": panda.with_task("pose"),
    }


# ------------------------------------------------------------- helpers
def start_snapshot(robot):
    return robot.compute(robot.q0, np.zeros(robot.nv))


def free_reference(robot, offset=0.1):
    """Move the tip by ``offset`` along +y in 1 s from its start (orientation held)."""
    s0 = start_snapshot(robot)
    p0 = s0.p
    goal = p0.copy()
    goal[1] += offset
    if robot.task == "pose":
        return kdgc.HoldOrientation(kdgc.Quintic(p0, goal, 1.0), s0.R)
    return kdgc.Quintic(p0, goal, 1.0)


def perturbed_start(robot, rng, dq=0.05, dv=0.3):
    """A start off the reference (nonzero errors at t = 0)."""
    return robot.q0 + rng.uniform(-dq, dq, robot.nv), rng.uniform(-dv, dv, robot.nv)


def task_errors(robot, s, ref, t, R_hold=None):
    """(e, ė, a_ff) (m,) of the position reference, computed here.

    "pose": e = (p_d − p; log3(R_d Rᵀ)), ė = twist_d − twist (world axes); a
    position-only reference holds the rotation ``R_hold``.
    """
    if robot.task == "pose":
        out = ref(t)
        if isinstance(out[0], pin.SE3):
            M, twist, acc = out
            p_d, R_d = M.translation, M.rotation
        else:
            p_d, R_d = out[0], R_hold
            twist, acc = np.r_[out[1], np.zeros(3)], np.r_[out[2], np.zeros(3)]
        e = np.r_[p_d - s.p, pin.log3(R_d @ s.R.T)]
        return e, twist - s.pdot, np.asarray(acc, dtype=float)
    p, pd, pdd = ref(t)
    return p - s.p, pd - s.pdot, pdd


def task_acceleration(s, qdd):
    return s.J @ qdd + s.Jdot @ s.v


class NullLoop:
    """The null-space outer loop (38) in projector form, computed here.

    N(q̈_null − u_null) = P[q̈ − ġ − J̇ᵀJ⁺ᵀ(q̇ − g) − K(g − q̇) − I z] with
    q̇_null,d = Nᵀg, the transport gauge Ṅ = −J⁺J̇N, and
    z = Σ dt P_j(g_j − q̇_j), P = I − J⁺J from numpy's pinv.
    """

    def __init__(self, robot, null, K, I=0.0):
        self.robot, self.null, self.K, self.I = robot, null, K, I
        self.z = np.zeros(robot.nv)
        if isinstance(null, kdgc.Manipulability):
            null.bind(robot)

    def field(self, s):
        if isinstance(self.null, kdgc.JointPosture):  # written out: g = K(q_ref − q)
            return self.null.gain * (self.null.q_ref - s.q), -self.null.gain * s.v
        return self.null.field(s, decompose(s.J, s.Jdot))

    def residual(self, s, qdd):
        """(residual (n,), scale) at one sample; advances the integrator."""
        n = self.robot.nv
        Jp = np.linalg.pinv(s.J)
        P = np.eye(n) - Jp @ s.J
        g, gd = self.field(s)
        self.z = self.z + DT * (P @ (g - s.v))
        w = qdd - gd - s.Jdot.T @ (Jp.T @ (s.v - g)) - self.K * (g - s.v) - self.I * self.z
        return P @ w, max(1.0, float(np.abs(P @ qdd).max()), float(np.abs(gd).max()))


def make_null(kind, robot):
    if kind == "manipulability":
        return kdgc.Manipulability(kappa=10.0)
    return kdgc.JointPosture(robot.q0 + 0.1, gain=2.0)


def random_orthogonal(rng, r):
    Q, Rr = np.linalg.qr(rng.standard_normal((r, r)))
    Q = Q * np.sign(np.diag(Rr))
    if np.linalg.det(Q) > 0:
        Q[:, 0] *= -1.0
    return Q


# ------------------------------------------------- (a) free space: 24, 26
FREE_CASES = [(name, kind) for name in ("planar3", "panda_position", "panda_pose")
              for kind in ("manipulability", "posture")] + [("panda_pose_plain", "posture")]


def _check_free_space(robot, res, ref, gains, null_loop):
    zP = np.zeros(robot.task_dim)
    worst_p = worst_n = 0.0
    R_hold = None if res.R is None else res.R[0]  # held from the first sample
    for k, t in enumerate(res.t):
        q, v, tau = res.q[k], res.v[k], res.tau[k]
        qdd = robot.forward_dynamics(q, v, tau)
        s = robot.compute(q, v)
        e, e_dot, a_ff = task_errors(robot, s, ref, t, R_hold)
        zP = zP + DT * e
        u_P = a_ff + gains.K_P * e + gains.D_P * e_dot + gains.I_P * zP
        pdd = task_acceleration(s, qdd)
        worst_p = max(worst_p, np.abs(pdd - u_P).max() / max(1.0, np.abs(u_P).max()))
        r, scale = null_loop.residual(s, qdd)
        worst_n = max(worst_n, np.abs(r).max() / scale)
    return worst_p, worst_n


@pytest.mark.parametrize("name, kind", FREE_CASES)
def test_free_space_closed_loop_is_exact(robots, name, kind, record_property):
    """Eqs. (24) and (26): r̈_P = u_P and q̈_null = u_null at every sample."""
    plain = name.endswith("_plain")  # "pose" with a position-only reference
    robot = robots[name.removesuffix("_plain")]
    rng = np.random.default_rng(SEED)
    q0, v0 = perturbed_start(robot, rng)
    ref = free_reference(robot.with_task("position") if plain else robot)
    gains = kdgc.HybridGains(K_P=1000.0, D_P=50.0, I_P=5.0, K_n=100.0, I_n=3.0)
    null = make_null(kind, robot)
    ctrl = kdgc.HybridController(robot, None, gains=gains, position=ref, null=null, dt=DT)
    duration = 0.3 if name == "planar3" else 0.2
    res = kdgc.simulate(robot, ctrl, None, q0=q0, v0=v0, duration=duration)
    assert res.t.shape == (int(round(duration / DT)) + 1,)
    worst_p, worst_n = _check_free_space(robot, res, ref, gains,
                                         NullLoop(robot, null, gains.K_n, gains.I_n))
    record_property("worst_task", worst_p)
    record_property("worst_null", worst_n)
    assert worst_p <= TOL
    assert worst_n <= TOL


@pytest.mark.parametrize("name", ["planar3", "panda_position", "panda_pose"])
def test_feedforward_only_reproduces_the_reference_acceleration(robots, name,
                                                                record_property):
    """With every gain zero the law is pure feedforward: p̈ = p̈_d exactly, and the
    null acceleration follows q̈_null,d."""
    robot = robots[name]
    rng = np.random.default_rng(SEED + 1)
    q0, v0 = perturbed_start(robot, rng)
    ref = free_reference(robot)
    zero = kdgc.HybridGains(K_P=0, D_P=0, I_P=0, K_F=0, I_F=0, K_n=0, I_n=0)
    null = kdgc.Manipulability(kappa=10.0)
    ctrl = kdgc.HybridController(robot, None, gains=zero, position=ref, null=null, dt=DT)
    res = kdgc.simulate(robot, ctrl, None, q0=q0, v0=v0, duration=0.1)
    loop = NullLoop(robot, null, 0.0)
    worst = worst_n = 0.0
    for k, t in enumerate(res.t):
        qdd = robot.forward_dynamics(res.q[k], res.v[k], res.tau[k])
        s = robot.compute(res.q[k], res.v[k])
        a_ff = task_errors(robot, s, ref, t)[2]
        worst = max(worst, np.abs(task_acceleration(s, qdd) - a_ff).max())
        r, scale = loop.residual(s, qdd)
        worst_n = max(worst_n, np.abs(r).max() / scale)
    record_property("worst_abs_pdd", worst)
    assert worst <= 1e-9  # [m/s², rad/s²]; |p̈_d| is up to ~0.6
    assert worst_n <= TOL


# ----------------------------------------------- (b) impedance: 28-30
def _impedance_case(robots, name):
    robot = robots[name]
    s0 = start_snapshot(robot)
    p0 = s0.p
    if name == "planar3":
        surf = kdgc.Sphere(center=[0.75, -0.15], radius=0.1)
        goal = p0 + [0.05, 0.2]
    elif name == "panda_position":
        surf = kdgc.Cylinder(point=p0 + [0.3, 0.0, 0.0], axis=[0.0, 0.3, 1.0], radius=0.1)
        goal = p0 + [0.03, 0.1, -0.05]
    else:
        surf = kdgc.Sphere(center=p0 + [0.0, 0.0, -0.35], radius=0.2)
        goal = p0 + [0.03, 0.1, 0.0]
    traj = kdgc.Quintic(p0, goal, 1.0)
    ref = kdgc.HoldOrientation(traj, s0.R) if robot.task == "pose" else traj
    return robot, surf, ref


def _impedance_residuals(robot, surf, ref, params, res, null):
    worst = {"28": 0.0, "29": 0.0, "30": 0.0}
    for k, t in enumerate(res.t):
        q, v, tau, f = res.q[k], res.v[k], res.tau[k], res.f[k]
        qdd = robot.forward_dynamics(q, v, tau, f)
        model = kdgc.kdgc_model(robot, q, v, surf)
        s, ts, js = model.snapshot, model.split, model.joint
        rdd_P, rdd_F, qdd_null = model.accelerations(qdd)
        e, e_dot, a_ff = task_errors(robot, s, ref, t)
        pdot_d = s.pdot + e_dot
        for key, E, Ed, Mi, Di, Ki in (("28", ts.E_P, ts.E_P_dot, params.M_P, params.D_P,
                                        params.K_P),
                                       ("29", ts.E_F, ts.E_F_dot, params.M_F, params.D_F,
                                        params.K_F)):
            rdd_d = E.T @ a_ff + Ed.T @ pdot_d
            rdd = rdd_P if key == "28" else rdd_F
            terms = (Mi * (rdd_d - rdd), Di * (E.T @ e_dot), Ki * (E.T @ e))
            lhs = E.T @ f  # the force the robot applies, along E
            r = lhs - sum(terms)
            scale = max([1.0, float(np.abs(lhs).max(initial=0))]
                        + [float(np.abs(x).max(initial=0)) for x in terms])
            worst[key] = max(worst[key], float(np.abs(r).max(initial=0)) / scale)
        g, gd = null.field(s, js)
        e_null_dot = js.N.T @ (g - v)
        e_null_ddot = js.Ndot.T @ g + js.N.T @ gd - qdd_null
        terms = (params.D_n * e_null_ddot, params.K_n * e_null_dot)
        scale = max([1.0] + [float(np.abs(x).max()) for x in terms])
        worst["30"] = max(worst["30"], float(np.abs(sum(terms)).max()) / scale)
    return worst


@pytest.mark.parametrize("name", ["planar3", "panda_position", "panda_pose"])
def test_impedance_targets_hold_without_contact(robots, name, record_property):
    """Curved surface present, tip away from it, f = 0: eqs. (28)-(30) at every sample."""
    robot, surf, ref = _impedance_case(robots, name)
    rng = np.random.default_rng(SEED + 2)
    q0, v0 = perturbed_start(robot, rng)
    params = kdgc.ImpedanceParams()  # the paper's values
    null = kdgc.Manipulability(kappa=10.0).bind(robot)
    ctrl = kdgc.ImpedanceController(robot, surf, params=params, position=ref, null=null, dt=DT)
    res = kdgc.simulate(robot, ctrl, None, q0=q0, v0=v0, duration=0.25)
    # the tip never reaches the surface, and the split really moves (curved surface)
    phis = np.array([surf.phi(p)[0] for p in res.p])
    assert phis.max() < -0.02
    assert np.all(res.f == 0)
    edots = [np.linalg.norm(surf.split(p, pd[:len(p)]).E_F_dot)
             for p, pd in zip(res.p, res.pdot, strict=True)]
    assert max(edots) > 0.1
    worst = _impedance_residuals(robot, surf, ref, params, res, null)
    for key, val in worst.items():
        record_property(f"worst_eq{key}", val)
    assert worst["28"] <= TOL
    assert worst["29"] <= TOL
    assert worst["30"] <= TOL


def test_dropping_Edot_breaks_the_impedance_targets(robots, record_property):
    """The same check with the controller's Ė ablation: the residuals of (28)-(29)
    become large, so the check above really sees the Ė terms."""
    robot, surf, ref = _impedance_case(robots, "planar3")
    q0, v0 = perturbed_start(robot, np.random.default_rng(SEED + 2))
    params = kdgc.ImpedanceParams()
    null = kdgc.Manipulability(kappa=10.0).bind(robot)
    ctrl = kdgc.ImpedanceController(robot, surf, params=params, position=ref, null=null, dt=DT,
                                    use_Edot=False)
    res = kdgc.simulate(robot, ctrl, None, q0=q0, v0=v0, duration=0.1)
    worst = _impedance_residuals(robot, surf, ref, params, res, null)
    record_property("ablated_worst", worst)
    assert min(worst["28"], worst["29"]) > 1e-4
    assert worst["30"] <= TOL  # the null loop does not involve Ė


def test_impedance_targets_hold_in_contact(robots, record_property):
    """The paper's impedance run on the wall: (28)-(29) with the measured force."""
    robot = robots["planar3"]
    wall = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
    ref = kdgc.StackedReference(kdgc.LSPB(0.41, 0.46, 1.0, 0.2), kdgc.Quintic(-0.4, 0.4, 1.0))
    params = kdgc.ImpedanceParams()
    null = kdgc.Manipulability(kappa=100.0).bind(robot)
    ctrl = kdgc.ImpedanceController(robot, wall, params=params, position=ref, null=null, dt=DT)
    res = kdgc.simulate(robot, ctrl, kdgc.SpringDamperContact(wall, 1e5, 100.0), duration=0.3)
    assert res.f[:, 0].max() > 20.0  # in contact, pressing
    worst = _impedance_residuals(robot, wall, ref, params, res, null)
    for key, val in worst.items():
        record_property(f"worst_eq{key}", val)
    assert max(worst.values()) <= TOL


# ---------------------------------------------- (c) hybrid in contact: 27
def _contact_case(robots, case):
    """(robot, surface, position ref, force ref, gains, null, duration)."""
    paper = kdgc.HybridGains()  # K_P=1000, D_P=50, I_P=5, K_F=10, I_F=10, K_n=100, I_n=0
    if case in ("paper_wall", "paper_wall_no_integrals"):
        gains = paper if case == "paper_wall" else kdgc.HybridGains(I_P=0.0, I_F=0.0)
        return (robots["planar3"], kdgc.Plane([0.4, 0.0], [1.0, 0.0]),
                kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0),
                kdgc.LSPB([10.0, 0.0], [50.0, 0.0], 1.0, 0.2), gains,
                kdgc.Manipulability(kappa=100.0), 0.3)
    if case == "planar_disc":
        # material inside a disc whose leftmost point is the start of the tip
        return (robots["planar3"], kdgc.Sphere([0.7, -0.4], 0.3),
                kdgc.Quintic([0.4, -0.4], [0.43, -0.25], 1.0), kdgc.LSPB([10.0], [30.0], 1.0, 0.2),
                kdgc.HybridGains(I_n=2.0), kdgc.Manipulability(kappa=100.0), 0.3)
    robot = robots["panda_position"]
    p0 = start_snapshot(robot).p
    return (robot, kdgc.Plane(p0, [0.0, 0.0, -1.0]), kdgc.Quintic(p0, p0 + [0, 0.2, 0], 1.0),
            kdgc.LSPB([10.0], [30.0], 1.0, 0.2), paper, kdgc.Manipulability(kappa=10.0), 0.2)


def _contact_identity(robot, surf, pos, frc, gains, null, res):
    """Worst relative residual of Ã(r̈_P − u_P; f_F − u_F; q̈_null − u_null) = −M J⁺E_F r̈_F."""
    m, n = robot.task_dim, robot.nv
    zP, zF, zn = np.zeros(m), np.zeros(m), np.zeros(n)
    worst = 0.0
    for k, t in enumerate(res.t):
        q, v, tau, f = res.q[k], res.v[k], res.tau[k], res.f[k]
        qdd = robot.forward_dynamics(q, v, tau, f)
        model = kdgc.kdgc_model(robot, q, v, surf)
        s, ts, js = model.snapshot, model.split, model.joint
        rdd_P, rdd_F, qdd_null = model.accelerations(qdd)
        e, e_dot, a_ff = task_errors(robot, s, pos, t)
        f_d = np.atleast_1d(frc(t)[0])
        if f_d.shape != (m,):  # given along E_F
            f_d = ts.E_F @ f_d
        # integrators in world/joint axes, current sample included
        zP = zP + DT * (ts.E_P @ (ts.E_P.T @ e))
        zF = zF + DT * (ts.E_F @ (ts.E_F.T @ (f_d - f)))
        g, gd = null.field(s, js)
        zn = zn + DT * (js.P_null @ (g - v))
        # outer loops (36)-(38), projected errors and r̈_P,d = E_Pᵀp̈_d + Ė_Pᵀṗ_d
        u_P = (ts.E_P.T @ a_ff + ts.E_P_dot.T @ (s.pdot + e_dot) + gains.K_P * (ts.E_P.T @ e)
               + gains.D_P * (ts.E_P.T @ e_dot) + gains.I_P * (ts.E_P.T @ zP))
        f_F, f_F_d = ts.E_F.T @ f, ts.E_F.T @ f_d
        u_F = f_F_d + gains.K_F * (f_F_d - f_F) + gains.I_F * (ts.E_F.T @ zF)
        u_n = (js.Ndot.T @ g + js.N.T @ gd + gains.K_n * (js.N.T @ (g - v))
               + gains.I_n * (js.N.T @ zn))
        x = np.concatenate([rdd_P - u_P, f_F - u_F, qdd_null - u_n])
        lhs = model.A_tilde @ x
        rhs = -s.M @ (js.J_pinv @ (ts.E_F @ rdd_F))
        scale = max(np.linalg.norm(rhs), 1e-3 * np.linalg.norm(tau))
        worst = max(worst, float(np.linalg.norm(lhs - rhs) / scale))
    return worst


@pytest.mark.parametrize("case", ["paper_wall", "paper_wall_no_integrals", "planar_disc",
                                  "panda_table"])
def test_hybrid_closed_loop_in_contact(robots, case, record_property):
    robot, surf, pos, frc, gains, null, duration = _contact_case(robots, case)
    null.bind(robot)
    # the paper's law: its tangential feed-through E_PE_Pᵀf (the default observer's
    # estimate of the zero tangential force is small, not zero: not identity 24)
    ctrl = kdgc.HybridController(robot, surf, gains=gains, position=pos, force=frc, null=null,
                                 dt=DT, tangential=None)
    res = kdgc.simulate(robot, ctrl, kdgc.SpringDamperContact(surf, 1e5, 100.0),
                        duration=duration)
    assert np.linalg.norm(res.f, axis=1).max() > 5.0  # really in contact
    worst = _contact_identity(robot, surf, pos, frc, gains, null, res)
    record_property("worst_identity", worst)
    assert worst <= TOL


def test_dropping_Edot_breaks_the_contact_identity(robots, record_property):
    robot, surf, pos, frc, gains, null, _ = _contact_case(robots, "planar_disc")
    null.bind(robot)
    ctrl = kdgc.HybridController(robot, surf, gains=gains, position=pos, force=frc, null=null,
                                 dt=DT, use_Edot=False, tangential=None)
    res = kdgc.simulate(robot, ctrl, kdgc.SpringDamperContact(surf, 1e5, 100.0), duration=0.1)
    worst = _contact_identity(robot, surf, pos, frc, gains, null, res)
    record_property("ablated_worst", worst)
    assert worst > 1e-4


def test_hybrid_step_by_step_matches_simulate(robots):
    """Driving the controller and the plant by hand gives the samples of simulate,
    so the checks above see exactly what the controller saw."""
    robot, surf, pos, frc, gains, null, _ = _contact_case(robots, "paper_wall")
    contact = kdgc.SpringDamperContact(surf, 1e5, 100.0)
    ctrl = kdgc.HybridController(robot, surf, gains=gains, position=pos, force=frc,
                                 null=null.bind(robot), dt=DT)
    res = kdgc.simulate(robot, ctrl, contact, duration=0.02)
    ctrl.reset()
    plant = _Plant(robot, contact)
    q, v = robot.q0.copy(), np.zeros(robot.nv)
    for k in range(len(res.t)):
        f = plant.tip_force(q, v, k * DT)[0]
        tau = ctrl(k * DT, q, v, f)
        assert np.array_equal(q, res.q[k]) and np.array_equal(v, res.v[k])
        assert np.array_equal(f, res.f[k]) and np.array_equal(tau, res.tau[k])
        for i in range(10):
            q, v = plant.rk4(q, v, tau, DT / 10, k * DT + i * DT / 10)


# --------------------------------------------------- (d) gauge invariance
GAUGE_CASES = [(name, kind) for name in ("planar3", "panda_position", "panda_pose")
               for kind in ("hybrid", "impedance")]


@pytest.mark.parametrize("name, kind", GAUGE_CASES)
def test_torque_does_not_depend_on_the_null_basis(robots, name, kind, monkeypatch,
                                                  record_property):
    robot = robots[name]
    s0 = start_snapshot(robot)
    if robot.position_dim == 2:
        surf = kdgc.Sphere(center=[0.6, 0.0], radius=0.2)
    else:
        surf = kdgc.Cylinder(point=s0.p + [0.2, 0.0, 0.0], axis=[0.1, 1.0, 0.3], radius=0.15)
    ref = free_reference(robot, offset=0.05)

    def build(backend="auto"):
        null = kdgc.Manipulability(kappa=10.0)
        if kind == "hybrid":
            force = kdgc.LSPB([5.0], [15.0], 1.0, 0.2)
            gains = kdgc.HybridGains(I_n=4.0)
            return kdgc.HybridController(robot, surf, gains=gains, position=ref, force=force,
                                         null=null, dt=DT, backend=backend)
        return kdgc.ImpedanceController(robot, surf, position=ref, null=null, dt=DT,
                                        backend=backend)

    rng = np.random.default_rng(SEED + 3)
    states = []
    for _ in range(4):
        q, v = perturbed_start(robot, rng, dq=0.3, dv=1.0)
        states.append((q, v, rng.uniform(-20.0, 20.0, robot.task_dim)))
    plain = build()
    taus, null_errs = [], []
    for i, (q, v, f) in enumerate(states):
        taus.append(plain(0.1 * i, q, v, f))
        null_errs.append(plain.diagnostics["null_err"])
    # the numpy reference with LAPACK's null basis rotated at random, against the
    # compiled step (which never forms N)
    orig = kdgc.control.policies._split  # (the split of SingularityPolicy.split)
    qrng = np.random.default_rng(SEED + 4)

    def rotated(*args, **kwargs):
        js = orig(*args, **kwargs)
        js = js.with_null_basis(js.N @ random_orthogonal(qrng, js.r))
        # the projector rebuilt from the new basis (equal up to rounding)
        return dataclasses.replace(js, P_null=js.N @ js.N.T)

    monkeypatch.setattr(kdgc.control.policies, "_split", rotated)
    patched = build(backend="numpy")
    worst = 0.0
    for i, (q, v, f) in enumerate(states):
        tau = patched(0.1 * i, q, v, f)
        worst = max(worst, float(np.linalg.norm(tau - taus[i]) / np.linalg.norm(taus[i])))
        assert patched.diagnostics["null_err"] == pytest.approx(null_errs[i], rel=1e-9,
                                                                abs=1e-12)
    assert np.allclose(patched.z_n, plain.z_n, rtol=1e-10, atol=1e-14)
    record_property("worst_rel_tau", worst)
    assert worst <= 1e-10


# ------------------------------------------------ (e) energy conservation
@pytest.mark.parametrize("name", ["panda", "planar3_gravity"])
def test_passive_arm_conserves_energy(name, record_property):
    if name == "panda":
        robot = kdgc.load_robot("panda", load_visuals=False)  # gravity −z
    else:
        robot = kdgc.load_robot("planar3", gravity=[0.0, -9.81, 0.0], load_visuals=False)
    n = robot.nv
    v0 = np.random.default_rng(SEED + 5).uniform(-1.0, 1.0, n)
    res = kdgc.simulate(robot, lambda t, q, v, f: np.zeros(n), None, q0=robot.q0, v0=v0,
                        duration=1.0, dt=1e-3)
    assert res.energy.shape == res.t.shape == (1001,)
    assert res.meta["substeps"] == 10
    E = res.energy
    kin = np.array([robot.kinetic_energy(q, v) for q, v in zip(res.q, res.v, strict=True)])
    pot = E - kin
    # the arm really moves and gravity really acts
    assert np.ptp(pot) > 1.0 and kin.max() > 1.0
    assert np.allclose(E[0], robot.kinetic_energy(robot.q0, v0) + robot.potential_energy(robot.q0))
    # the URDF's joint damping D (the Panda's: 0.003 N m s/rad) dissipates ∫ vᵀ D v dt
    D = np.zeros(n) if robot.joint_damping is None else robot.joint_damping
    power = np.einsum("ij,j,ij->i", res.v, D, res.v)
    # composite Simpson's rule over pairs of 1 ms periods: the balance at even samples
    pairs = (power[:-2:2] + 4.0 * power[1:-1:2] + power[2::2]) * (2e-3 / 6.0)
    dissipated = np.concatenate([[0.0], np.cumsum(pairs)])
    assert name != "panda" or dissipated[-1] > 1e-4  # (the balance below is not trivial)
    drift = float(np.abs(E[::2] + dissipated - E[0]).max() / max(abs(E[0]), kin.max()))
    record_property("rel_energy_drift", drift)
    assert drift <= 1e-6


# --------------------------------------------------- (f) input validation
def _state_of(ctrl):
    diagnostics = dict(ctrl.diagnostics)  # reading qdot_null continues the null basis
    N_prev = ctrl.continuation.N_prev
    return (ctrl.z_P.copy(), ctrl.z_F.copy(), ctrl.z_n.copy(),
            None if N_prev is None else N_prev.copy(),
            None if ctrl.R_hold is None else ctrl.R_hold.copy(), diagnostics)


def _assert_same_state(a, b):
    for i, (x, y) in enumerate(zip(a[:5], b[:5], strict=True)):
        if x is None or y is None:
            assert x is None and y is None
        elif i == 3:  # the continued basis, re-aligned to itself on each read
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-12)
        else:
            assert np.array_equal(x, y)
    assert a[5].keys() == b[5].keys()
    for key in a[5]:
        if key in ("qdot_null", "qdot_null_d"):
            np.testing.assert_allclose(a[5][key], b[5][key], rtol=0, atol=1e-12)
        else:
            assert np.array_equal(a[5][key], b[5][key])


def _bad_calls(robot, q, v, f):
    nanq = q.copy()
    nanq[1] = np.nan
    infv = v.copy()
    infv[0] = np.inf
    stretched = np.zeros(robot.nq)
    if robot.nv == 3:
        stretched[0] = q[0]
    return [
        ((0.01, nanq, v, f), kdgc.NonFiniteError, r"'q'.*\[1\]"),
        ((0.01, q, infv, f), kdgc.NonFiniteError, "'v'"),
        ((0.01, q, v, np.zeros(robot.task_dim + 1)), kdgc.ShapeError,
         rf"'f'.*expected shape \({robot.task_dim},\)"),
        ((0.01, q, v, np.full(robot.task_dim, np.nan)), kdgc.NonFiniteError, "'f'"),
        ((np.nan, q, v, f), kdgc.NonFiniteError, "'t'"),
        ((0.01, q[:-1], v, f), kdgc.ShapeError, "'q'"),
        ((0.01, q, np.zeros((robot.nv, 1)), f), kdgc.ShapeError, "'v'"),
        ((0.01, stretched, v, f), kdgc.SingularConfiguration, "singular"),
    ]


@pytest.mark.parametrize("name, kind", [("planar3", "hybrid"), ("planar3", "impedance"),
                                        ("panda_pose", "hybrid")])
def test_rejected_calls_leave_the_state_unchanged(robots, name, kind):
    robot = robots[name]
    s0 = start_snapshot(robot)
    if robot.position_dim == 2:
        surf = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
    else:
        surf = kdgc.Plane(s0.p, [0.0, 0.0, -1.0])
    ref = free_reference(robot)

    def build():
        if kind == "hybrid":
            return kdgc.HybridController(robot, surf, gains=kdgc.HybridGains(I_n=1.0),
                                         position=ref, force=kdgc.LSPB([10.0], [50.0], 1.0, 0.2),
                                         null=kdgc.Manipulability(10.0), dt=DT)
        return kdgc.ImpedanceController(robot, surf, position=ref,
                                        null=kdgc.Manipulability(10.0), dt=DT)

    ctrl, twin = build(), build()
    rng = np.random.default_rng(SEED + 6)
    q, v = perturbed_start(robot, rng)
    f = np.zeros(robot.task_dim)
    f[0] = 3.0
    bad = _bad_calls(robot, q, v, f)
    if robot.task == "pose":  # before the first valid call: nothing is held yet
        for args, err, match in bad[:3]:
            with pytest.raises(err, match=match):
                ctrl(*args)
        assert ctrl.R_hold is None and ctrl.continuation.N_prev is None
    tau0 = ctrl(0.0, q, v, f)
    assert np.array_equal(tau0, twin(0.0, q, v, f))
    before = _state_of(ctrl)
    if kind == "hybrid":
        assert np.any(ctrl.z_P != 0) and np.any(ctrl.z_F != 0)
    assert ctrl.continuation.N_prev is not None
    cases = bad if robot.nv == 3 else bad[:-1]
    for args, err, match in cases:
        with pytest.raises(err, match=match) as exc:
            ctrl(*args)
        assert isinstance(exc.value, kdgc.KdgcError)
        _assert_same_state(_state_of(ctrl), before)
    # (a reference that fails mid-step: tests/test_compiled_step.py)
    # the next valid call gives exactly what a controller that never saw them gives
    q1, v1 = q + 1e-3 * v, v
    assert np.array_equal(ctrl(0.001, q1, v1, f), twin(0.001, q1, v1, f))


def test_pose_controller_holds_the_first_accepted_orientation(robots):
    """A position-only reference on the "pose" task holds the tip rotation of the
    first *accepted* call; a rejected call does not set it, reset() clears it."""
    robot = robots["panda_pose"]
    ref = free_reference(robot.with_task("position"))
    ctrl = kdgc.HybridController(robot, None, position=ref, null=kdgc.Manipulability(10.0))
    rng = np.random.default_rng(SEED + 7)
    (q1, v1), (q2, v2) = perturbed_start(robot, rng, 0.2), perturbed_start(robot, rng, 0.2)
    bad = q1.copy()
    bad[0] = np.nan
    with pytest.raises(kdgc.NonFiniteError):
        ctrl(0.0, bad, v1, np.zeros(6))
    assert ctrl.R_hold is None
    ctrl(0.0, q1, v1, np.zeros(6))
    R1 = robot.compute(q1, v1).R
    assert np.array_equal(ctrl.R_hold, R1)
    ctrl(0.001, q2, v2, np.zeros(6))
    e_rot = ctrl.diagnostics["e_P"][3:]  # free space: E_P = I
    assert np.allclose(e_rot, pin.log3(R1 @ robot.compute(q2, v2).R.T), atol=1e-14, rtol=0)
    assert np.linalg.norm(e_rot) > 1e-2
    ctrl.reset()
    assert ctrl.R_hold is None and ctrl.continuation.N_prev is None
    assert np.all(ctrl.z_P == 0) and np.all(ctrl.z_n == 0)


@pytest.mark.parametrize("make, match", [
    (lambda: kdgc.HybridGains(K_P=-1.0), "K_P"),
    (lambda: kdgc.HybridGains(D_P=-0.5), "D_P"),
    (lambda: kdgc.HybridGains(I_F=-10.0), "I_F"),
    (lambda: kdgc.HybridGains(K_n=-1.0), "K_n"),
    (lambda: kdgc.ImpedanceParams(K_F=-1000.0), "K_F"),
    (lambda: kdgc.ImpedanceParams(M_P=0.0), r"M_P must be > 0"),
    (lambda: kdgc.ImpedanceParams(M_F=-5.0), "M_F"),
    (lambda: kdgc.ImpedanceParams(D_n=0.0), "D_n"),
])
def test_bad_gains_are_configuration_errors(make, match):
    with pytest.raises(kdgc.ConfigurationError, match=match):
        make()


def test_bad_controller_settings(robots):
    robot = robots["planar3"]
    wall = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
    ref = kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0)
    with pytest.raises(kdgc.NonFiniteError):
        kdgc.HybridGains(K_P=np.nan)
    with pytest.raises(kdgc.ConfigurationError, match="HybridGains"):
        kdgc.HybridController(robot, wall, gains={"K_P": 1.0}, position=ref)
    with pytest.raises(kdgc.ConfigurationError, match="ImpedanceParams"):
        kdgc.ImpedanceController(robot, wall, params=kdgc.HybridGains(), position=ref)
    with pytest.raises(kdgc.ConfigurationError, match="position reference"):
        kdgc.HybridController(robot, wall)
    with pytest.raises(kdgc.ConfigurationError, match="dt"):
        kdgc.HybridController(robot, wall, position=ref, dt=0.0)
    with pytest.raises(kdgc.ConfigurationError, match="surface"):
        kdgc.HybridController(robot, "wall", position=ref)
    with pytest.raises(kdgc.ConfigurationError, match="force"):
        kdgc.HybridController(robot, wall, position=ref, force=10.0)
    with pytest.raises(kdgc.ConfigurationError, match="force reference has shape"):
        kdgc.HybridController(robot, wall, position=ref,
                              force=kdgc.ConstantReference([1.0, 2.0, 3.0]))
    with pytest.raises(kdgc.ConfigurationError, match="does not match"):
        kdgc.simulate(robot, kdgc.HybridController(robot, wall, position=ref), None,
                      duration=0.01, dt=2e-3)
    for bad in (-1.0, 0.0, np.nan, np.inf, "5", [5.0], True):
        with pytest.raises(kdgc.ConfigurationError, match="TangentialEstimate.cutoff"):
            kdgc.TangentialEstimate(cutoff=bad)
    with pytest.raises(kdgc.ConfigurationError, match="tangential cutoff"):  # 500 Hz: Nyquist
        kdgc.HybridController(robot, wall, position=ref,
                              tangential=kdgc.TangentialEstimate(500.1))
    for bad in (5.0, "observer", [5.0], True):
        with pytest.raises(kdgc.ConfigurationError, match="tangential must be a kdgc"):
            kdgc.HybridController(robot, wall, position=ref, tangential=bad)
    with pytest.raises(kdgc.ConfigurationError, match=r"\(0, 50\]"):
        kdgc.HybridController(robot, wall, position=ref, dt=1e-2,
                              tangential=kdgc.TangentialEstimate(60.0, observer=False))
    assert kdgc.HybridController(robot, wall, position=ref, tangential=kdgc.TangentialEstimate(
        500.0, observer=False)).tangential.cutoff == 500.0
    with pytest.raises(TypeError):  # the impedance law has no tangential feed-through
        kdgc.ImpedanceController(robot, wall, position=ref,
                                 tangential=kdgc.TangentialEstimate())
