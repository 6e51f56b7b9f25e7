"""The simulated plant (kdgc.simulation.engines.kdgc_engine): the compiled contact force and
RK4 stage.

* the compiled contact force equals ``SpringDamperContact.force`` (≤ 1e-12
  relative) at seeded random points in and out of contact, for every shipped
  surface in 2-D and 3-D, with and without ``clamp_tension``;
* one RK4 step of the plant equals a plain RK4 of (q̇, v̇) = (v, q̈) written
  here with ``pin.aba`` (≤ 1e-12), with and without contact, on three arms;
* several steps at once equal as many single steps (bit for bit), and the
  compiled step equals the Python one it replaces;
* contact models the plant does not compile (a user class, ``Contacts``, an
  ``active`` schedule, an ``ImplicitSurface``) are called from Python, in
  :func:`kdgc.simulate` too.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import kdgc
from kdgc.simulation.engines.kdgc_engine import Plant, encode_contact, fast_contact_force

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
SEED = 4186
N_POINTS = 200
TOL = 1e-12

#: each shipped surface, in 2-D and 3-D, the material inside and outside
SURFACES = {
    "plane2": kdgc.Plane([0.4, 0.0], [1.0, 0.3]),
    "plane3": kdgc.Plane([0.0, 0.0, 0.3], [0.2, 0.1, -1.0]),
    "disc": kdgc.Sphere([0.7, 0.0], 0.3),
    "ring": kdgc.Sphere([0.1, 0.2], 0.5, inside=False),
    "ball": kdgc.Sphere([0.3, 0.0, 0.2], 0.3),
    "bowl": kdgc.Sphere([0.3, 0.0, 0.2], 0.4, inside=False),
    "cylinder": kdgc.Cylinder([0.5, 0.0, 0.0], [0.1, 0.2, 1.0], 0.3),
    "tube": kdgc.Cylinder([0.5, 0.0, 0.0], [0.0, 0.0, 1.0], 0.3, inside=False),
    "corner2": kdgc.Intersection(kdgc.Plane([0.4, 0.0], [1.0, 0.0]),
                                 kdgc.Sphere([0.4, 0.5], 0.5)),
    "line3": kdgc.Intersection(kdgc.Plane([0.0, 0.0, 0.4], [0.0, 0.0, -1.0]),
                               kdgc.Cylinder([0.4, 0.0, 0.0], [0.0, 0.0, 1.0], 0.3)),
    "nested3": kdgc.Intersection(
        kdgc.Intersection(kdgc.Sphere([0.4, 0.0, 0.4], 0.3),
                          kdgc.Plane([0.0, 0.0, 0.4], [0.0, 0.3, -1.0])),
        kdgc.Sphere([0.3, 0.1, 0.3], 0.35)),
}


def _leaves(surface):
    """The planes, spheres and cylinders of a surface."""
    if isinstance(surface, kdgc.Intersection):
        return [leaf for s in surface.surfaces for leaf in _leaves(s)]
    return [surface]


def _points_near(surface, rng, n):
    """Seeded points within about 2 cm of one of the surface's constraints."""
    d = surface.dim
    parts = _leaves(surface)
    out = []
    while len(out) < n:
        p = rng.uniform(-1.0, 1.0, d)
        # pull p onto a constraint along its gradient (Newton), then off by ±2 cm
        part = parts[rng.integers(len(parts))]
        for _ in range(3):
            g = part.jacobian(p)[0]
            p = p - part.phi(p)[0] * g / (g @ g)
        out.append(p + rng.uniform(-0.02, 0.02) * part.jacobian(p)[0]
                   + rng.normal(0.0, 0.01, d))
    return out


@pytest.mark.parametrize("friction", [0.0, 0.3])
@pytest.mark.parametrize("clamp", [False, True])
@pytest.mark.parametrize("name", list(SURFACES))
def test_fast_contact_force_equals_the_model(name, clamp, friction):
    surface = SURFACES[name]
    contact = kdgc.SpringDamperContact(surface, stiffness=1e5, damping=100.0,
                                       clamp_tension=clamp, friction=friction)
    spec = encode_contact(contact, surface.dim)
    assert spec is not None
    rng = np.random.default_rng(SEED)
    touching = free = several = 0
    for p in _points_near(surface, rng, N_POINTS):
        pdot = rng.normal(0.0, 0.5, surface.dim)
        ref = contact.force(p, pdot, 0.0)
        fast = fast_contact_force(spec, p, pdot)
        assert fast.shape == ref.shape
        if np.any(ref != 0.0):
            touching += 1
            several += np.count_nonzero(surface.phi(p) > 0.0) > 1
            assert np.linalg.norm(fast - ref) <= TOL * np.linalg.norm(ref), (p, pdot)
        else:
            free += 1
            assert np.array_equal(fast, np.zeros(surface.dim)), (p, pdot)
    assert touching >= N_POINTS // 10 and free >= N_POINTS // 10, (touching, free)
    if surface.k > 1:  # the forces of several constraints add up
        assert several >= N_POINTS // 10, several


def test_fast_contact_force_where_the_gradient_vanishes(planar3):
    """At the center of a ball the model raises; the compiled force reports it and
    the plant raises the model's error."""
    contact = kdgc.SpringDamperContact(kdgc.Sphere([0.0, 0.0], 2.0))
    spec = encode_contact(contact, 2)
    assert fast_contact_force(spec, np.zeros(2), np.ones(2)) is None
    with pytest.raises(kdgc.SurfaceMismatch):
        contact.force(np.zeros(2), np.ones(2), 0.0)
    # a ball centered on the tip of the arm
    q = planar3.q0
    p = planar3.compute(q, np.zeros(planar3.nv)).p
    plant = Plant(planar3, kdgc.SpringDamperContact(kdgc.Sphere(p, 2.0)))
    assert plant.fast
    with pytest.raises(kdgc.SurfaceMismatch, match="center"):
        plant.tip_force(q, np.zeros(planar3.nv), 0.0)
    with pytest.raises(kdgc.SurfaceMismatch, match="center"):
        plant.rk4(q, np.zeros(planar3.nv), np.zeros(planar3.nv), 1e-4)


class UserContact:
    """A contact model the plant does not compile, counting its calls: ``model``'s
    force, or by hand the paper's wall x > 0.4 m pushing back K δ + D δ̇ along x."""

    def __init__(self, model=None):
        self.model = model
        self.calls = 0

    def force(self, p, pdot, t):
        self.calls += 1
        if self.model is not None:
            return self.model.force(p, pdot, t)
        delta = p[0] - 0.4
        f = np.zeros(p.shape[0])
        if delta > 0.0:
            f[0] = 1e5 * delta + 100.0 * pdot[0]
        return f


def test_which_contacts_are_compiled():
    wall = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
    sd = kdgc.SpringDamperContact(wall)
    assert encode_contact(sd, 2) is not None
    assert encode_contact(sd, 3) is None  # another dimension
    implicit = kdgc.ImplicitSurface(lambda p: p[0] - 0.4, lambda p: np.array([1.0, 0.0]),
                                    lambda p: np.zeros((2, 2)), dim=2)
    for other in (UserContact(), kdgc.Contacts(sd), kdgc.SpringDamperContact(implicit),
                  kdgc.SpringDamperContact(wall, active=lambda t: t < 1.0),
                  kdgc.SpringDamperContact(kdgc.Intersection(wall, implicit))):
        assert encode_contact(other, 2) is None

    class Sub(kdgc.SpringDamperContact):
        pass

    assert encode_contact(Sub(wall), 2) is None


# ------------------------------------------------------------- one RK4 step
def reference_rk4(robot, contact, q, v, tau, h, t):
    """The classical RK4 of x = (q, v), ẋ = (v, ABA(q, v, τ − J_posᵀ f(p, ṗ, t) − D v)),
    D the URDF's joint damping (the Panda's is 0.003 N m s/rad)."""
    model, data = robot.model, robot.model.createData()
    d = robot.position_dim
    damping = np.asarray(model.damping, dtype=float)

    def acc(q, v, t):
        tau_c = tau - damping * v
        if contact is not None:
            J = pin.computeFrameJacobian(model, data, q, robot.tip_id, LWA)[:d]
            p = data.oMf[robot.tip_id].translation[:d].copy()
            tau_c = tau_c - J.T @ contact.force(p, J @ v, t)
        return pin.aba(model, data, q, v, tau_c).copy()

    k1q, k1v = v, acc(q, v, t)
    k2q = v + 0.5 * h * k1v
    k2v = acc(q + 0.5 * h * k1q, k2q, t + 0.5 * h)
    k3q = v + 0.5 * h * k2v
    k3v = acc(q + 0.5 * h * k2q, k3q, t + 0.5 * h)
    k4q = v + h * k3v
    k4v = acc(q + h * k3q, k4q, t + h)
    return (q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q),
            v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v))


def _pressing_state(robot, surface, rng, depth=2e-3):
    """(q, v, τ) with the tip ``depth`` inside ``surface`` (moved there by
    Gauss-Newton on the tip position) and a random velocity and torque."""
    model, data = robot.model, robot.model.createData()
    d = robot.position_dim
    q = robot.q0.copy()
    p0 = robot.compute(q, np.zeros(robot.nv)).p
    # the target: the closest point of the (first) constraint pushed in by depth
    part = surface
    while isinstance(part, kdgc.Intersection):
        part = part.surfaces[0]
    g = part.jacobian(p0)[0]
    target = p0 - (part.phi(p0)[0] - depth) * g / (g @ g)
    for _ in range(50):
        J = pin.computeFrameJacobian(model, data, q, robot.tip_id, LWA)[:d]
        err = target - data.oMf[robot.tip_id].translation[:d]
        q = q + np.linalg.pinv(J) @ err
    assert np.linalg.norm(err) < 1e-9
    return q, rng.normal(0.0, 0.3, robot.nv), rng.normal(0.0, 5.0, robot.nv)


STEP_CASES = [
    ("planar3", kdgc.Plane([0.4, 0.0], [1.0, 0.0])),
    ("planar3", kdgc.Sphere([0.7, 0.0], 0.3)),
    ("planar3", None),
    ("panda_position", kdgc.Cylinder([0.5, 0.0, 0.0], [0.0, 0.0, 1.0], 0.3)),
    ("panda_position", kdgc.Intersection(kdgc.Plane([0.0, 0.0, 0.4], [0.0, 0.0, -1.0]),
                                         kdgc.Sphere([0.4, 0.0, 0.4], 0.3))),
    ("panda_pose", kdgc.Plane([0.0, 0.0, 0.3], [0.0, 0.0, -1.0])),
    ("panda_pose", kdgc.Sphere([0.3, 0.0, 0.2], 0.3, inside=False)),
]


@pytest.mark.parametrize("name, surface", STEP_CASES,
                         ids=[f"{n}-{type(s).__name__}" for n, s in STEP_CASES])
def test_rk4_step_equals_reference(request, name, surface):
    robot = request.getfixturevalue(name)
    rng = np.random.default_rng(SEED)
    contact = None if surface is None else kdgc.SpringDamperContact(surface, 1e5, 100.0)
    if surface is None:
        q, v, tau = robot.q0 + 0.1, rng.normal(0.0, 0.3, robot.nv), rng.normal(0, 5, robot.nv)
    else:
        q, v, tau = _pressing_state(robot, surface, rng)
    plant = Plant(robot, contact)
    assert plant.fast
    if contact is not None:  # the contact acts at this state
        assert np.linalg.norm(plant.tip_force(q, v, 0.0)[0]) > 10.0
    h, t = 1e-4, 0.25
    q1, v1 = plant.rk4(q, v, tau, h, t)
    qr, vr = reference_rk4(robot, contact, q, v, tau, h, t)
    assert np.linalg.norm(q1 - qr) <= TOL * np.linalg.norm(qr)
    # v changes by h q̈ ≈ 1e-2 rad/s: compare the change (it shows the force)
    assert np.linalg.norm((v1 - v) - (vr - v)) <= TOL * np.linalg.norm(vr - v)
    # the inputs are not modified, the outputs are new arrays
    q1b, v1b = plant.rk4(q, v, tau, h, t)
    assert np.array_equal(q1, q1b) and np.array_equal(v1, v1b) and q1b is not q1

    # several steps at once are the single steps, bit for bit
    qs, vs = q, v
    for i in range(7):
        qs, vs = plant.rk4(qs, vs, tau, h, t + i * h)
    qa, va = plant.advance(q, v, tau, h, t, 7)
    assert np.array_equal(qa, qs) and np.array_equal(va, vs)

    # the compiled step and the Python one (the same model, not compiled)
    slow = Plant(robot, None if contact is None else UserContact(contact))
    if contact is not None:
        assert not slow.fast
        qp, vp = slow.advance(q, v, tau, h, t, 7)
        assert np.linalg.norm(qp - qa) <= TOL * np.linalg.norm(qa)
        assert np.linalg.norm(vp - va) <= TOL * np.linalg.norm(va)
        assert slow.contact.calls == 28


def test_non_euclidean_configuration_uses_the_python_step(kinova):
    """Continuous joints (nq ≠ n): the step integrates on the Lie group; the
    compiled contact force is still used at each stage."""
    rng = np.random.default_rng(SEED)
    surface = kdgc.Sphere([0.0, 0.0, 0.0], 5.0)  # the arm is inside a big ball: f ≠ 0
    contact = kdgc.SpringDamperContact(surface, 1e3, 10.0)
    plant = Plant(kinova, contact)
    assert not plant.fast and plant.spec is not None
    q, v, tau = kinova.q0, rng.normal(0.0, 0.3, kinova.nv), rng.normal(0.0, 1.0, kinova.nv)
    f, _ = plant.tip_force(q, v, 0.0)
    p = plant.tip_translation.copy()
    J = pin.computeFrameJacobian(kinova.model, kinova.model.createData(), q, kinova.tip_id,
                                 LWA)[:3]
    assert np.linalg.norm(f - contact.force(p, J @ v, 0.0)) <= TOL * np.linalg.norm(f)
    q1, v1 = plant.rk4(q, v, tau, 1e-4)
    assert q1.shape == (kinova.nq,) and np.all(np.isfinite(v1))
    assert pin.isNormalized(kinova.model, q1, 1e-12)  # the unit-complex entries stay unit


# ------------------------------------------------------------- in simulate
def _push_into_wall(robot):
    """A joint PD about q0 plus the torque J(q0)ᵀ (30 N, 0) pressing the tip in +x."""
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    tau0 = s0.J.T @ np.array([30.0, 0.0])

    def controller(t, q, v, f):
        return tau0 - 20.0 * (q - robot.q0) - 2.0 * v

    return controller


def test_user_contact_model_in_simulate(planar3):
    """A user model with force(p, ṗ, t) runs in simulate (called from Python) and
    gives the run of the compiled contact it reproduces."""
    wall = kdgc.Plane([0.4, 0.0], [1.0, 0.0])  # the tip of planar3 starts on it
    compiled = kdgc.SpringDamperContact(wall, 1e5, 100.0)
    user = UserContact()
    ctrl = _push_into_wall(planar3)
    a = kdgc.simulate(planar3, ctrl, compiled, duration=0.05, dt=1e-3)
    b = kdgc.simulate(planar3, ctrl, user, duration=0.05, dt=1e-3)
    assert user.calls == 51 + 50 * 10 * 4  # the samples and every RK4 stage
    assert np.max(a.f[:, 0]) > 5.0  # it pressed
    for key in ("q", "v", "tau", "f", "p", "pdot", "energy"):
        x, y = getattr(a, key), getattr(b, key)
        assert np.max(np.abs(x - y)) <= 1e-9 * np.max(np.abs(y)), key

    # time-dependent models get the stage times: a wall removed at t = 20 ms
    gone = kdgc.SpringDamperContact(wall, 1e5, 100.0, active=lambda t: t < 0.02)
    c = kdgc.simulate(planar3, ctrl, gone, duration=0.05, dt=1e-3)
    assert np.array_equal(c.q[:20], a.q[:20])  # the same run until the wall goes
    assert np.all(c.f[21:] == 0.0) and np.max(np.abs(c.f[:20])) > 5.0


def test_simulate_records_one_pass_quantities(planar3, panda_pose):
    """p, ṗ, R and the energy recorded by simulate are the robot's own at each sample."""
    wall = kdgc.SpringDamperContact(kdgc.Plane([0.4, 0.0], [1.0, 0.0]))
    for robot, ctrl, contact in ((planar3, _push_into_wall(planar3), wall),
                                 (panda_pose, lambda t, q, v, f: -2.0 * v, None)):
        res = kdgc.simulate(robot, ctrl, contact, duration=0.01, dt=1e-3)
        for k in (0, 5, 10):
            s = robot.compute(res.q[k], res.v[k])
            assert np.allclose(res.p[k], s.p, rtol=0, atol=1e-14)
            assert np.allclose(res.pdot[k], s.pdot, rtol=0, atol=1e-13)
            if robot.task == "pose":
                assert np.allclose(res.R[k], s.R, rtol=0, atol=1e-14)
            e = robot.kinetic_energy(res.q[k], res.v[k]) + robot.potential_energy(res.q[k])
            assert res.energy[k] == e


def test_the_hybrid_law_rejects_friction(planar3):
    """The hybrid law feeds the measured tangential force through: with μ = 0.3 on the
    paper's wall the tangential error stays ≤ 5e-5 m after 0.1 s and the end force error
    ≤ 0.01 N (kdgc's engine)."""
    robot, ctrl, contact = kdgc.experiments.paper_setup("hybrid")
    dry = kdgc.SpringDamperContact(contact.surface, contact.stiffness, contact.damping,
                                   friction=0.3)
    res = kdgc.simulate(robot, ctrl, dry, duration=1.5)
    D = res.diagnostics
    assert D["tangent_err"][res.t >= 0.1].max() <= 5e-5
    assert abs(D["f_F"][-1, 0] - D["f_F_d"][-1, 0]) <= 0.01
    assert np.abs(res.f[res.t > 0.3, 1]).max() > 1.0  # friction really acted


# ------------------------------------------------------- what the plant cannot step
def test_a_divergence_from_the_friction_names_the_friction():
    """friction=1e9 on the paper's wall diverged at 3 ms with advice about the gains and
    the stiffness; the message now names the friction, its regularised slope μ f_n / v_s
    against the tip's tangential mass, and what changes it."""
    from kdgc.experiments.paper import paper_setup

    robot, ctrl, contact = paper_setup("hybrid", friction=1e9)
    with pytest.raises(kdgc.SimulationDiverged) as e:
        kdgc.simulate(robot, ctrl, contact, duration=0.01)
    msg = str(e.value)
    assert "friction" in msg and "μ f_n / v_s = 1e+09 × 10 N / 0.001 m/s = 1e+13 N s/m" in msg
    assert "slip_speed" in msg and "substeps" in msg and "reduce the gains" not in msg
    assert e.value.result is not None and not e.value.result.meta["complete"]


def test_the_plant_names_only_what_its_step_cannot_integrate(planar3):
    """step_limit is silent on the paper's wall (RK4 at h = 1e-4 s is far inside its
    bounds) and names the stiffness when h ω exceeds 2√2."""
    wall = kdgc.Plane([0.4, 0.0], [1.0, 0.0])
    q, v = planar3.q0, np.zeros(3)
    f = np.array([[10.0, 0.0]])
    assert Plant(planar3, kdgc.SpringDamperContact(wall, friction=0.3)).step_limit(
        q, v, 1e-4, f, 10.0) is None
    m_n = _normal_mass(planar3, wall, q)
    K = (3.0 / 1e-3) ** 2 * m_n  # h ω = 3 at h = 1e-3 s
    said = Plant(planar3, kdgc.SpringDamperContact(wall, stiffness=K)).step_limit(
        q, v, 1e-3, f, 10.0)
    assert said is not None and "stiffness" in said and "h ω = 3 " in said
    assert Plant(planar3, kdgc.SpringDamperContact(wall, stiffness=K)).step_limit(
        q, v, 0.9e-3, f, 10.0) is None


def _normal_mass(robot, surface, q):
    from kdgc.control.stability import effective_mass

    return float(effective_mass(robot, surface, q)[0, 0])
