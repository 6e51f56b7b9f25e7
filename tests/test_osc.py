"""The classical operational-space hybrid law (kdgc.OSCHybridController): its τ against an
independent implementation of Khatib's formulas, both steps alike, bad settings refused,
and the closed loop on the paper's wall and the Panda table against the KDGC hybrid law."""

from __future__ import annotations

import numpy as np
import pytest

import kdgc
from kdgc.control import _layout as L
from kdgc.control.laws.base import names
from kdgc.experiments import comparison

pytestmark = pytest.mark.filterwarnings("ignore::kdgc.KdgcWarning")


def khatib_torque(robot, q, v, f, surface, gains, p_d, pd_d, pdd_d, f_d, g, gdot, z_P, z_F):
    """τ = Jᵀ[Λ(Ω a* − J̇q̇) + Λ J M⁻¹ h + Ω̃ u_F] + (I − Jᵀ J̄ᵀ)(M a0 + h), written from
    the textbook form (Khatib 1987) with numpy's inverses, independently of kdgc's law."""
    s = robot.compute(q, v)
    M, h, J, Jd = s.M, s.h, s.J, s.Jdot
    Mi = np.linalg.inv(M)
    Lam = np.linalg.inv(J @ Mi @ J.T)
    Jbar = Mi @ J.T @ Lam
    ts = kdgc.task_split(surface, s)
    Om, Omt = ts.E_P @ ts.E_P.T, ts.E_F @ ts.E_F.T
    e = np.zeros(robot.task_dim)
    e[:len(p_d)] = p_d - s.p[:len(p_d)]
    a_star = pdd_d + gains.K_P * e + gains.D_P * (pd_d - s.pdot) + gains.I_P * z_P
    u_F = f_d + gains.K_F * (f_d - f) + gains.I_F * z_F - gains.D_v * s.pdot
    a0 = gdot + gains.K_n * (g - v)
    F = Lam @ (Om @ a_star - Jd @ v) + Lam @ J @ Mi @ h + Omt @ u_F
    return J.T @ F + (np.eye(robot.nv) - J.T @ Jbar.T) @ (M @ a0 + h)


CASES = {
    "planar3 wall": ("planar3", None, lambda p: kdgc.Plane([0.4, 0.0], [1.0, 0.0])),
    "panda table": ("panda", "position", lambda p: kdgc.Plane(p, [0.0, 0.0, -1.0])),
    "panda ball": ("panda", "position", lambda p: kdgc.Sphere(p - [0.0, 0.0, 0.3], 0.3)),
    "panda pose table": ("panda", "pose", lambda p: kdgc.Plane(p, [0.0, 0.0, -1.0])),
}


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_tau_matches_an_independent_implementation_of_khatibs_law(request, case, backend):
    name, task, surface_at = CASES[case]
    # kdgc.load_robot(name, task=task), the session's (planar3, panda_position, panda_pose)
    robot = request.getfixturevalue(name if task is None else f"{name}_{task}")
    p0 = robot.compute(robot.q0, np.zeros(robot.nv)).p
    surface = surface_at(p0)
    gains = kdgc.OSCGains(K_P=900.0, D_P=40.0, I_P=0.0, K_F=5.0, I_F=0.0, K_n=30.0, D_v=20.0)
    pdim = 3 if task == "pose" else robot.task_dim
    goal = p0[:pdim] + 0.05
    ref = kdgc.Quintic(start=p0[:pdim], goal=goal, duration=1.0)
    ctrl = kdgc.OSCHybridController(robot, surface, gains, position=ref,
                                    force=kdgc.ConstantReference([12.0]), backend=backend)
    rng = np.random.default_rng(3)
    t = 0.3
    for _ in range(5):
        q = robot.q0 + 0.05 * rng.standard_normal(robot.nq)
        v = 0.3 * rng.standard_normal(robot.nv)
        f = 5.0 * rng.standard_normal(robot.task_dim)
        ctrl.reset()
        tau = ctrl(t, q, v, f)
        p_d, pd_d, pdd_d = ref(t)
        if task == "pose":  # the start orientation held: zero rotation error at the first step
            s = robot.compute(q, v)
            pd_d, pdd_d = np.r_[pd_d, np.zeros(3)], np.r_[pdd_d, np.zeros(3)]
            assert np.allclose(ctrl.R_hold, s.R)
        want = khatib_torque(robot, q, v, f, surface, gains, p_d, pd_d, pdd_d,
                             ctrl.diagnostics["f_d"], np.zeros(robot.nv), np.zeros(robot.nv),
                             np.zeros(robot.task_dim), np.zeros(robot.task_dim))
        assert np.abs(tau - want).max() <= 1e-10 * max(1.0, np.abs(want).max())


def test_both_steps_agree_along_a_run_with_the_null_objective():
    robot, _, contact = kdgc.experiments.paper_setup("hybrid")
    wall = contact.surface
    ref = kdgc.Quintic(start=[0.4, -0.4], goal=[0.4, 0.4], duration=1.0)
    force = kdgc.LSPB(start=[0.0, 0.0], goal=[30.0, 0.0], duration=1.0, blend=0.2)
    kw = dict(position=ref, force=force, null=kdgc.Manipulability(100.0),
              gains=kdgc.OSCGains(I_n=3.0), torque_limit="urdf", force_filter=200.0)
    a = kdgc.OSCHybridController(robot, wall, backend="numpy", **kw)
    b = kdgc.OSCHybridController(robot, wall, backend="numba", **kw)
    assert (a.step_path, b.step_path) == ("reference", "compiled")
    rng = np.random.default_rng(0)
    q, v = robot.q0.copy(), np.zeros(3)
    for k in range(40):
        f = np.array([20.0, 0.0]) + rng.standard_normal(2)
        ta, tb = a(k * 1e-3, q, v, f), b(k * 1e-3, q, v, f)
        assert np.abs(ta - tb).max() <= 1e-10 * np.abs(ta).max()
        q, v = q + 1e-3 * v, v + 0.01 * rng.standard_normal(3)
    assert np.allclose(a.z_F, b.z_F, rtol=1e-10, atol=1e-14)
    for key in ("f_F_d", "tangent_err", "f_F", "in_contact"):
        assert np.allclose(a.diagnostics[key], b.diagnostics[key], rtol=1e-10, atol=1e-14)


def test_bad_settings_are_refused():
    robot = kdgc.load_robot("planar3")
    wall = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
    ref = kdgc.Quintic(start=[0.4, -0.4], goal=[0.4, 0.4], duration=1.0)
    with pytest.raises(kdgc.ConfigurationError, match="OSCGains"):
        kdgc.OSCHybridController(robot, wall, kdgc.HybridGains(), position=ref)
    with pytest.raises(kdgc.ConfigurationError, match="no damped mode"):
        kdgc.OSCHybridController(robot, wall, position=ref, singularity="damped")
    with pytest.raises(kdgc.ConfigurationError, match="needs a position reference"):
        kdgc.OSCHybridController(robot, wall)
    with pytest.raises(kdgc.ConfigurationError, match="needs a constraint surface"):
        kdgc.OSCHybridController(robot, None, position=ref,
                                 force=kdgc.ConstantReference([1.0, 0.0]))
    c = kdgc.OSCHybridController(robot, wall, position=ref)
    with pytest.raises(kdgc.ConfigurationError, match="kdgc.OSCGains"):
        c.gains = kdgc.HybridGains()
    c.gains = kdgc.OSCGains(K_F=3.0)  # the gains can be retuned, like the other laws'
    I, B = c._buf.I, c._buf.B  # the packed block the kernel reads
    assert B[I[L.I_OGAIN] + names(kdgc.OSCGains).index("K_F")] == 3.0
    assert c.law_gains.K_F == 3.0


@pytest.mark.parametrize("scenario", ["wall", "table"])
def test_on_a_frictionless_surface_its_tangential_error_is_within_twice_the_kdgc_laws(
        scenario):
    rows = {law: comparison.run(scenario, law, friction=0.0) for law in ("kdgc", "osc")}
    for law, row in rows.items():
        assert row["complete"], (law, row)
        assert row["force_err_rms"] < 1.0, (law, row)
    assert rows["osc"]["tangent_err_max"] <= 2.0 * rows["kdgc"]["tangent_err_max"], rows
    # the classical law's null motion is not the KDGC law's q̇_null,d = Nᵀg: it tracks g
    # through the dynamically consistent projector, so its null error stays larger
    assert rows["osc"]["null_err_end"] > rows["kdgc"]["null_err_end"]
