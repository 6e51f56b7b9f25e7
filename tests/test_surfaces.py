"""Constraint surfaces φ(p) = 0 and the geometrically compatible split (eqs. 10-14).

Every shipped surface is checked at seeded random points:

* the split: [E_P E_F] orthogonal, J_φ E_P = 0, E_F = +∇φ/‖∇φ‖ for k = 1 (φ
  grows along E_F: it points into the environment), J_φ E_F symmetric
  positive definite for k = 2 (the documented E_F = J_φᵀ(J_φJ_φᵀ)^(-1/2));
* ``jacobian()`` and ``hessian()`` against central differences of ``phi()``
  and ``jacobian()``;
* Ė_P and Ė_F against central differences along smooth paths p(t) on curved
  surfaces. Ė_P is the transport-gauge derivative (E_Pᵀ Ė_P = 0), so for
  l > 1 the neighbouring bases E_P(t ± h) are first rotated onto E_P(t) by
  orthogonal Procrustes (which leaves an O(h²) error). For l = 1 and for E_F
  the bases are functions of p and are differenced raw.
"""

from __future__ import annotations

import numpy as np
import pytest

import kdgc
from kdgc.decomposition import procrustes_align
from kdgc.task_space import TaskSplit

SEED = 7351
#: time step of the path differences [s] (≈ ε^(1/3) for unit-speed paths)
H_T = 2e-5
#: step of the spatial differences [m]
H_P = 1e-5
#: acceptance tolerance of every finite-difference check (relative, Frobenius)
FD_TOL = 1e-7
N_POINTS = 12


# --------------------------------------------------------------- surfaces
ELLIPSOID_AXES = np.array([0.3, 0.2, 0.15])
ELLIPSOID_CENTER = np.array([0.5, -0.1, 0.4])


def _ellipsoid(inside: bool = True) -> kdgc.ImplicitSurface:
    """φ = ±(1 − Σ (x_i/a_i)²), an implicit (non-signed-distance) surface."""
    c, a2 = ELLIPSOID_CENTER, ELLIPSOID_AXES**2
    sg = 1.0 if inside else -1.0

    def phi(p):
        return sg * (1.0 - np.sum((p - c) ** 2 / a2))

    def grad(p):
        return sg * (-2.0 * (p - c) / a2)

    def hess(p):
        return sg * np.diag(-2.0 / a2)

    return kdgc.ImplicitSurface(phi, grad, hess, dim=3)


def _ellipse_2d() -> kdgc.ImplicitSurface:
    """A 2-D ellipse as an implicit surface, shapes given with the k axis."""
    c, a2 = np.array([0.6, 0.1]), np.array([0.2, 0.1]) ** 2
    return kdgc.ImplicitSurface(
        lambda p: np.array([1.0 - np.sum((p - c) ** 2 / a2)]),
        lambda p: (-2.0 * (p - c) / a2)[None, :],
        lambda p: np.diag(-2.0 / a2)[None],
        dim=2,
    )


def _surfaces():
    return {
        "plane2d": kdgc.Plane(point=[0.4, 0.0], normal=[1.0, 0.3]),
        "plane3d": kdgc.Plane(point=[0.3, 0.1, 0.2], normal=[0.2, -0.5, 1.0]),
        "circle_in": kdgc.Sphere(center=[0.6, 0.0], radius=0.2),
        "circle_out": kdgc.Sphere(center=[0.6, 0.0], radius=0.2, inside=False),
        "sphere_in": kdgc.Sphere(center=[0.5, 0.1, 0.3], radius=0.25),
        "sphere_out": kdgc.Sphere(center=[0.5, 0.1, 0.3], radius=0.25, inside=False),
        "cylinder_in": kdgc.Cylinder(point=[0.4, 0.0, 0.2], axis=[0.3, 1.0, 0.2], radius=0.15),
        "cylinder_out": kdgc.Cylinder(point=[0.4, 0.0, 0.2], axis=[0.0, 0.0, 1.0], radius=0.15,
                                      inside=False),
        "ellipsoid_in": _ellipsoid(True),
        "ellipsoid_out": _ellipsoid(False),
        "ellipse2d": _ellipse_2d(),
        "sphere_cap_plane": kdgc.Intersection(
            kdgc.Sphere(center=[0.5, 0.1, 0.3], radius=0.25),
            kdgc.Plane(point=[0.5, 0.1, 0.35], normal=[0.1, 0.2, 1.0])),
        "cylinder_cap_plane": kdgc.Cylinder(point=[0.4, 0.0, 0.2], axis=[0.0, 0.0, 1.0],
                                            radius=0.15).intersect(
            kdgc.Plane(point=[0.0, 0.0, 0.3], normal=[0.3, 0.0, 1.0])),
        "ellipsoid_cap_sphere": kdgc.Intersection(
            _ellipsoid(True), kdgc.Sphere(center=[0.65, 0.05, 0.4], radius=0.2)),
    }


SURFACES = _surfaces()
CURVED = [name for name in SURFACES if not name.startswith("plane")]
FLAT = [name for name in SURFACES if name.startswith("plane")]


def _dim(surf) -> int:
    return surf.dim


def _anchor(surf) -> np.ndarray:
    """A point the random samples are drawn around (near the surface)."""
    for attr in ("center", "point"):
        if hasattr(surf, attr):
            base = np.asarray(getattr(surf, attr), dtype=float)
            if isinstance(surf, kdgc.Plane):
                return base
            offset = np.zeros_like(base)
            offset[0] = surf.radius
            return base + offset
    if isinstance(surf, kdgc.Intersection):
        return _anchor(surf.surfaces[0])
    if surf.dim == 2:
        return np.array([0.8, 0.1])
    return ELLIPSOID_CENTER + np.array([ELLIPSOID_AXES[0], 0.0, 0.0])


def random_points(surf, rng, count=N_POINTS, spread=0.05):
    """Points around the surface with a well-defined, well-conditioned split."""
    pts = []
    c = _anchor(surf)
    while len(pts) < count:
        p = c + rng.uniform(-spread, spread, _dim(surf))
        G = surf.jacobian(p)
        norms = np.linalg.norm(G, axis=1)
        if norms.min() < 1e-3:
            continue
        # transversal constraints: the unit normals are far from dependent
        if np.linalg.svd(G / norms[:, None], compute_uv=False)[-1] > 0.3:
            pts.append(p)
    return pts


def rel(a, b) -> float:
    """‖a − b‖ / ‖b‖ (Frobenius)."""
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(b))


@pytest.fixture
def rng():
    return np.random.default_rng(SEED)


# ------------------------------------------------------------------ split
@pytest.mark.parametrize("name", list(SURFACES))
def test_split_is_orthonormal_and_complementary(name, rng):
    surf = SURFACES[name]
    d, k = _dim(surf), surf.k
    for p in random_points(surf, rng):
        ts = surf.split(p)
        assert isinstance(ts, TaskSplit)
        assert ts.E_P.shape == (d, d - k) and ts.E_F.shape == (d, k)
        assert ts.k == k and ts.l == d - k
        E = ts.E
        assert np.allclose(E.T @ E, np.eye(d), atol=1e-13, rtol=0)
        assert np.allclose(E @ E.T, np.eye(d), atol=1e-13, rtol=0)
        assert np.abs(ts.E_P.T @ ts.E_F).max() < 1e-14
        G = surf.jacobian(p)
        # E_P spans the tangent space, E_F the row space of J_phi
        assert np.abs(G @ ts.E_P).max() < 1e-13 * np.linalg.norm(G)
        assert np.abs(G.T - ts.E_F @ (ts.E_F.T @ G.T)).max() < 1e-13 * np.linalg.norm(G)
        assert np.allclose(ts.J_phi, G, atol=0, rtol=0)
        assert np.allclose(ts.phi, surf.phi(p), atol=0, rtol=0)
        assert ts.E_P_dot is None and ts.E_F_dot is None  # no velocity given


@pytest.mark.parametrize("name", [n for n in SURFACES if SURFACES[n].k == 1])
def test_force_direction_is_the_normalised_gradient_into_the_environment(name, rng):
    surf = SURFACES[name]
    for p in random_points(surf, rng):
        ts = surf.split(p)
        g = surf.jacobian(p)[0]
        assert np.allclose(ts.E_F[:, 0], g / np.linalg.norm(g), atol=1e-15, rtol=0)
        # phi increases along E_F: E_F points into the environment (phi > 0)
        eps = 1e-4
        assert surf.phi(p + eps * ts.E_F[:, 0])[0] > surf.phi(p)[0]
        assert surf.phi(p - eps * ts.E_F[:, 0])[0] < surf.phi(p)[0]


@pytest.mark.parametrize("name", [n for n in SURFACES if SURFACES[n].k == 2])
def test_intersection_force_basis_has_the_documented_sign(name, rng):
    """E_F = J_φᵀ (J_φ J_φᵀ)^(-1/2): J_φ E_F = (J_φJ_φᵀ)^(1/2), symmetric positive definite,
    so each constraint grows along its own force direction."""
    surf = SURFACES[name]
    for p in random_points(surf, rng):
        ts = surf.split(p)
        G = surf.jacobian(p)
        S = G @ ts.E_F
        assert np.allclose(S, S.T, atol=1e-13, rtol=0)
        assert np.linalg.eigvalsh(S).min() > 0
        lam, W = np.linalg.eigh(G @ G.T)
        assert np.allclose(S, (W * np.sqrt(lam)) @ W.T, atol=1e-13, rtol=0)
        eps = 1e-4
        for a in range(2):
            assert surf.phi(p + eps * ts.E_F[:, a])[a] > surf.phi(p)[a]


def test_signs_on_the_shipped_surfaces():
    """Hand-checked normals: material side and force direction."""
    wall = kdgc.Plane(point=[0.4, 0.0], normal=[2.0, 0.0])  # normalised
    assert np.allclose(wall.normal, [1.0, 0.0])
    ts = wall.split([0.4, -0.4])
    assert np.allclose(ts.E_F[:, 0], [1.0, 0.0]) and np.allclose(np.abs(ts.E_P[:, 0]), [0, 1])
    assert wall.phi([0.41, 0.0])[0] == pytest.approx(0.01)
    disc = kdgc.Sphere(center=[0.6, 0.0], radius=0.2)  # material inside
    assert np.allclose(disc.split([0.3, 0.0]).E_F[:, 0], [1.0, 0.0])
    assert disc.phi([0.5, 0.0])[0] == pytest.approx(0.1)
    bowl = kdgc.Sphere(center=[0.6, 0.0], radius=0.2, inside=False)  # material outside
    assert np.allclose(bowl.split([0.7, 0.0]).E_F[:, 0], [1.0, 0.0])
    assert bowl.phi([0.9, 0.0])[0] == pytest.approx(0.1)
    pipe = kdgc.Cylinder(point=[0, 0, 0], axis=[0, 0, 1], radius=0.1, inside=False)
    assert np.allclose(pipe.split([0.05, 0.0, 3.0]).E_F[:, 0], [1.0, 0.0, 0.0])
    assert pipe.phi([0.0, 0.15, -2.0])[0] == pytest.approx(0.05)
    rod = kdgc.Cylinder(point=[0, 0, 0], axis=[0, 0, 1], radius=0.1)
    assert np.allclose(rod.split([0.0, 0.2, 1.0]).E_F[:, 0], [0.0, -1.0, 0.0])


# ------------------------------------------------- derivatives in p (FD)
@pytest.mark.parametrize("name", list(SURFACES))
def test_jacobian_and_hessian_match_finite_differences(name, rng, record_property):
    surf = SURFACES[name]
    d, k = _dim(surf), surf.k
    worst_j = worst_h = 0.0
    for p in random_points(surf, rng):
        G = surf.jacobian(p)
        Hs = surf.hessian(p)
        assert G.shape == (k, d) and Hs.shape == (k, d, d)
        G_fd = np.empty((k, d))
        H_fd = np.empty((k, d, d))
        for i in range(d):
            e = np.zeros(d)
            e[i] = H_P
            G_fd[:, i] = (surf.phi(p + e) - surf.phi(p - e)) / (2 * H_P)
            H_fd[:, :, i] = (surf.jacobian(p + e) - surf.jacobian(p - e)) / (2 * H_P)
        worst_j = max(worst_j, rel(G_fd, G))
        if np.linalg.norm(Hs) == 0.0:
            assert np.linalg.norm(H_fd) < 1e-9
        else:
            worst_h = max(worst_h, rel(H_fd, Hs))
        for a in range(k):
            assert np.allclose(Hs[a], Hs[a].T, atol=1e-12 * np.linalg.norm(Hs[a]), rtol=0)
        pdot = rng.standard_normal(d)
        assert np.allclose(surf.jacobian_dot(p, pdot), Hs @ pdot, atol=1e-15, rtol=0)
    record_property("worst_rel_jacobian", worst_j)
    record_property("worst_rel_hessian", worst_h)
    assert worst_j <= FD_TOL
    assert worst_h <= FD_TOL


# ------------------------------------------------- derivatives in t (FD)
class Path:
    """p(t) = p₀ + a sin(w t + φ) − a sin φ (per axis): smooth, curved."""

    def __init__(self, p0, rng, amp=0.05):
        d = p0.shape[0]
        self.p0 = p0
        self.a = amp * rng.uniform(0.5, 1.0, d) * rng.choice([-1.0, 1.0], d)
        self.w = rng.uniform(1.0, 3.0, d)
        self.ph = rng.uniform(0.0, 2 * np.pi, d)

    def p(self, t):
        return self.p0 + self.a * (np.sin(self.w * t + self.ph) - np.sin(self.ph))

    def pdot(self, t):
        return self.a * self.w * np.cos(self.w * t + self.ph)


def _path_derivative_errors(surf, path, t):
    ts = surf.split(path.p(t), path.pdot(t))
    tp, tm = surf.split(path.p(t + H_T)), surf.split(path.p(t - H_T))
    EP_p, EP_m = tp.E_P, tm.E_P
    if ts.l > 1:  # remove the arbitrary rotation of the tangent basis
        EP_p, EP_m = procrustes_align(EP_p, ts.E_P), procrustes_align(EP_m, ts.E_P)
    EPd_fd = (EP_p - EP_m) / (2 * H_T)
    EFd_fd = (tp.E_F - tm.E_F) / (2 * H_T)
    return ts, EPd_fd, EFd_fd


@pytest.mark.parametrize("name", CURVED)
def test_split_derivatives_match_finite_differences(name, rng, record_property):
    surf = SURFACES[name]
    worst_p = worst_f = 0.0
    for p0 in random_points(surf, rng, count=6):
        path = Path(p0, rng)
        for t in (0.0, 0.23, 0.61):
            ts, EPd_fd, EFd_fd = _path_derivative_errors(surf, path, t)
            # analytic derivatives are of the stated shapes and gauges
            assert ts.E_P_dot.shape == ts.E_P.shape and ts.E_F_dot.shape == ts.E_F.shape
            assert np.abs(ts.E_P.T @ ts.E_P_dot).max() < 1e-12 * np.linalg.norm(ts.E_P_dot)
            assert np.linalg.norm(ts.E_F_dot) > 1e-3  # curved: E really moves
            worst_p = max(worst_p, rel(EPd_fd, ts.E_P_dot))
            worst_f = max(worst_f, rel(EFd_fd, ts.E_F_dot))
            # d/dt (E Eᵀ) = 0 (E stays orthogonal)
            Ed = ts.E_dot
            assert np.abs(Ed.T @ ts.E + ts.E.T @ Ed).max() < 1e-12 * np.linalg.norm(Ed)
    record_property("worst_rel_E_P_dot", worst_p)
    record_property("worst_rel_E_F_dot", worst_f)
    assert worst_p <= FD_TOL
    assert worst_f <= FD_TOL


@pytest.mark.parametrize("name", CURVED)
def test_gauge_free_projector_derivative(name, rng):
    """d/dt (E_P E_Pᵀ) = Ė_P E_Pᵀ + E_P Ė_Pᵀ, checked without any alignment."""
    surf = SURFACES[name]
    for p0 in random_points(surf, rng, count=4):
        path = Path(p0, rng)
        ts = surf.split(path.p(0.0), path.pdot(0.0))
        Pp = surf.split(path.p(H_T)).E_P
        Pm = surf.split(path.p(-H_T)).E_P
        fd = (Pp @ Pp.T - Pm @ Pm.T) / (2 * H_T)
        an = ts.E_P_dot @ ts.E_P.T + ts.E_P @ ts.E_P_dot.T
        assert rel(fd, an) <= FD_TOL


@pytest.mark.parametrize("name", FLAT)
def test_flat_surface_has_zero_split_derivatives(name, rng):
    surf = SURFACES[name]
    for p in random_points(surf, rng, count=3):
        ts = surf.split(p, rng.standard_normal(_dim(surf)))
        assert np.all(ts.E_P_dot == 0.0) and np.all(ts.E_F_dot == 0.0)


def test_ellipse_derivative_matches_the_closed_form(rng):
    """k = 1: Ė_F = (I − nnᵀ) ∇²φ ṗ / ‖∇φ‖ on the 2-D ellipse, and Ė_P = E_F rotated."""
    surf = SURFACES["ellipse2d"]
    for p in random_points(surf, rng, count=4):
        pdot = rng.standard_normal(2)
        ts = surf.split(p, pdot)
        g = surf.jacobian(p)[0]
        n = g / np.linalg.norm(g)
        expected = (np.eye(2) - np.outer(n, n)) @ (surf.hessian(p)[0] @ pdot) / np.linalg.norm(g)
        assert np.allclose(ts.E_F_dot[:, 0], expected, atol=1e-14, rtol=0)
        rot = np.array([[0.0, -1.0], [1.0, 0.0]])
        assert np.allclose(ts.E_P_dot[:, 0], rot @ ts.E_F_dot[:, 0], atol=1e-14, rtol=0)


# ------------------------------------------------------- pose embedding
@pytest.mark.parametrize("name", ["plane3d", "sphere_in", "cylinder_in", "ellipsoid_in",
                                  "sphere_cap_plane"])
def test_pose_embedding(name, rng):
    surf = SURFACES[name]
    k = surf.k
    for p in random_points(surf, rng, count=3):
        ts = surf.split(p, rng.standard_normal(3))
        te = ts.embed(6)
        l6 = 6 - k
        assert te.E_P.shape == (6, l6) and te.E_F.shape == (6, k)
        assert te.k == k and te.l == l6
        # position rows carry the surface split, orientation rows are motion-controlled
        assert np.array_equal(te.E_P[:3, : ts.l], ts.E_P)
        assert np.array_equal(te.E_P[3:, ts.l:], np.eye(3))
        assert np.all(te.E_P[3:, : ts.l] == 0) and np.all(te.E_P[:3, ts.l:] == 0)
        assert np.array_equal(te.E_F[:3], ts.E_F) and np.all(te.E_F[3:] == 0)
        assert np.allclose(te.E.T @ te.E, np.eye(6), atol=1e-13, rtol=0)
        assert np.array_equal(te.E_P_dot[:3, : ts.l], ts.E_P_dot)
        assert np.all(te.E_P_dot[3:] == 0) and np.all(te.E_P_dot[:, ts.l:] == 0)
        assert np.array_equal(te.E_F_dot[:3], ts.E_F_dot) and np.all(te.E_F_dot[3:] == 0)
        assert ts.embed(3) is ts


def test_task_split_for_the_pose_task_embeds_the_surface():
    robot = kdgc.load_robot("panda", task="pose", load_visuals=False)
    rng = np.random.default_rng(SEED)
    v = rng.uniform(-0.5, 0.5, robot.nv)
    s = robot.compute(robot.q0, v)
    surf = kdgc.Sphere(center=s.p + [0.0, 0.0, -0.3], radius=0.25)
    ts = kdgc.task_split(surf, s)
    direct = surf.split(s.p, s.pdot[:3])
    assert ts.E_P.shape == (6, 5) and ts.E_F.shape == (6, 1)
    assert np.all(ts.E_F[3:] == 0) and np.array_equal(ts.E_F[:3], direct.E_F)
    assert np.array_equal(ts.E_P[3:, 2:], np.eye(3))
    assert np.array_equal(ts.E_F_dot[:3], direct.E_F_dot)
    free = kdgc.task_split(None, s)
    assert np.array_equal(free.E_P, np.eye(6)) and free.E_F.shape == (6, 0)
    assert np.all(free.E_P_dot == 0)


# --------------------------------------------------------------- errors
def test_3d_surface_on_the_planar_task_is_rejected():
    robot = kdgc.load_robot("planar3", load_visuals=False)
    s = robot.compute(robot.q0, np.zeros(3))
    plane3 = kdgc.Plane(point=[0.4, 0.0, 0.0], normal=[1.0, 0.0, 0.0])
    with pytest.raises(kdgc.SurfaceMismatch, match=r"3-D.*2 position") as exc:
        kdgc.task_split(plane3, s)
    assert "Plane" in str(exc.value)
    with pytest.raises(kdgc.SurfaceMismatch, match="3-D"):
        kdgc.kdgc_model(robot, robot.q0, np.zeros(3), plane3)
    with pytest.raises(kdgc.SurfaceMismatch, match="3-D"):
        kdgc.HybridController(robot, plane3,
                              position=kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0))
    with pytest.raises(kdgc.SurfaceMismatch, match="3-D"):
        kdgc.ImpedanceController(robot, kdgc.Sphere([0.6, 0.0, 0.0], 0.2),
                                 position=kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0))
    # and a point of the wrong dimension given to the surface directly
    with pytest.raises(kdgc.SurfaceMismatch, match=r"shape \(2,\)"):
        plane3.split([0.4, 0.0])


def test_2d_surface_on_a_3d_task_is_rejected():
    robot = kdgc.load_robot("panda", task="position", load_visuals=False)
    wall = kdgc.Plane(point=[0.4, 0.0], normal=[1.0, 0.0])
    s = robot.compute(robot.q0, np.zeros(robot.nv))
    with pytest.raises(kdgc.SurfaceMismatch, match=r"2-D.*3 position"):
        kdgc.task_split(wall, s)
    with pytest.raises(kdgc.SurfaceMismatch):
        kdgc.HybridController(robot.with_task("pose"), wall,
                              position=kdgc.Quintic(s.p, s.p, 1.0))


def test_zero_gradient_at_the_sphere_centre():
    for surf in (kdgc.Sphere([0.6, 0.0], 0.2), kdgc.Sphere([0.6, 0.0, 0.1], 0.2, inside=False)):
        with pytest.raises(kdgc.SurfaceMismatch, match="vanishes at its center"):
            surf.split(surf.center)
        with pytest.raises(kdgc.SurfaceMismatch, match="center"):
            surf.jacobian(surf.center.copy())
    cyl = kdgc.Cylinder(point=[0, 0, 0], axis=[0, 0, 1], radius=0.1)
    with pytest.raises(kdgc.SurfaceMismatch, match="axis"):
        cyl.split([0.0, 0.0, 0.7])


def test_zero_gradient_of_an_implicit_surface():
    surf = kdgc.ImplicitSurface(lambda p: 0.0, lambda p: np.zeros(3), lambda p: np.zeros((3, 3)))
    with pytest.raises(kdgc.SurfaceMismatch, match=r"gradient of phi vanishes.*0\.0e\+00"):
        surf.split([0.1, 0.2, 0.3])
    tiny = kdgc.ImplicitSurface(lambda p: 0.0, lambda p: np.full(2, 1e-13),
                                lambda p: np.zeros((2, 2)))
    with pytest.raises(kdgc.SurfaceMismatch, match="ImplicitSurface"):
        tiny.split([0.1, 0.2], [1.0, 0.0])


def test_dependent_constraints_are_rejected():
    a = kdgc.Plane(point=[0.0, 0.0, 0.3], normal=[0.0, 0.0, 1.0])
    b = kdgc.Plane(point=[0.0, 0.0, 0.5], normal=[0.0, 0.0, -2.0])
    with pytest.raises(kdgc.SurfaceMismatch, match="dependent") as exc:
        kdgc.Intersection(a, b).split([0.1, 0.2, 0.4])
    assert "transversally" in str(exc.value)
    # a sphere touching a plane is tangent to it at the touching point
    s = kdgc.Sphere(center=[0.0, 0.0, 0.5], radius=0.2)
    with pytest.raises(kdgc.SurfaceMismatch, match="dependent"):
        kdgc.Intersection(s, a).split([0.0, 0.0, 0.3])


def test_as_many_constraints_as_dimensions_is_rejected():
    lines = kdgc.Intersection(kdgc.Plane([0.4, 0.0], [1.0, 0.0]), kdgc.Plane([0.0, 0.1], [0, 1]))
    assert lines.k == 2 and lines.dim == 2
    with pytest.raises(kdgc.SurfaceMismatch, match=r"2 constraints.*no motion-controlled.*2-D"):
        lines.split([0.4, 0.1])
    robot = kdgc.load_robot("planar3", load_visuals=False)
    with pytest.raises(kdgc.SurfaceMismatch, match="no motion-controlled"):
        kdgc.HybridController(robot, lines, position=kdgc.Quintic([0.4, -0.4], [0.4, 0.4], 1.0))
    three = kdgc.Intersection(kdgc.Plane([0, 0, 0], [1, 0, 0]), kdgc.Plane([0, 0, 0], [0, 1, 0]),
                              kdgc.Plane([0, 0, 0], [0, 0, 1]))
    with pytest.raises(kdgc.SurfaceMismatch, match=r"3 constraints.*3-D"):
        three.split([0.1, 0.1, 0.1])


def test_surfaces_of_different_dimensions_cannot_intersect():
    with pytest.raises(kdgc.SurfaceMismatch, match="different dimensions"):
        kdgc.Intersection(kdgc.Plane([0.4, 0.0], [1.0, 0.0]), kdgc.Sphere([0, 0, 0], 0.2))


def test_bad_surface_parameters():
    with pytest.raises(kdgc.ConfigurationError, match="radius"):
        kdgc.Sphere([0.0, 0.0], 0.0)
    with pytest.raises(kdgc.ConfigurationError, match="radius"):
        kdgc.Cylinder([0, 0, 0], [0, 0, 1], -0.1)
    with pytest.raises(kdgc.ConfigurationError, match="normal"):
        kdgc.Plane([0.0, 0.0], [0.0, 0.0])
    with pytest.raises(kdgc.ShapeError):
        kdgc.Plane([0.0, 0.0], [1.0, 0.0, 0.0])
    with pytest.raises(kdgc.ConfigurationError, match="callable"):
        kdgc.ImplicitSurface(1.0, lambda p: p, lambda p: p)
    with pytest.raises(kdgc.ConfigurationError, match="two surfaces"):
        kdgc.Intersection(kdgc.Plane([0.4, 0.0], [1.0, 0.0]))
    bad = kdgc.ImplicitSurface(lambda p: 0.0, lambda p: np.ones(4), lambda p: np.zeros((3, 3)))
    with pytest.raises(kdgc.ShapeError, match="grad"):
        bad.split([0.1, 0.2, 0.3])
    nan = kdgc.ImplicitSurface(lambda p: 0.0, lambda p: np.array([np.nan, 1.0, 0.0]),
                               lambda p: np.zeros((3, 3)))
    with pytest.raises(kdgc.NonFiniteError):
        nan.split([0.1, 0.2, 0.3])
