"""The planar arm of Table 1 against a closed-form model derived by hand.

Nothing here uses Pinocchio to build the reference. With absolute link angles
θ_j = q_1 + … + q_j, unit vectors e(θ) = (cos θ, sin θ), e⊥(θ) = (−sin θ, cos θ),
and lever arms d_ij = l_j (j < i), d_ii = r_i, the centre of mass of link i is

    c_i = Σ_{j ≤ i} d_ij e(θ_j),     ∂c_i/∂q_a = Σ_{a ≤ j ≤ i} d_ij e⊥(θ_j),

and the angular velocity of link i is θ̇_i = Σ_{a ≤ i} q̇_a. The Lagrangian
T = ½ Σ_i (m_i |ċ_i|² + I_i θ̇_i²), V = Σ_i m_i g₀ y(c_i) gives

    M_ab = Σ_{i ≥ max(a,b)} [ I_i + m_i Σ_{a ≤ j ≤ i} Σ_{b ≤ k ≤ i} d_ij d_ik cos(θ_j − θ_k) ]
    h_a  = Σ_bc Γ_abc q̇_b q̇_c + ∂V/∂q_a,   Γ_abc = ½ (∂_c M_ab + ∂_b M_ac − ∂_a M_bc)

with ∂M/∂q written out analytically (∂(θ_j − θ_k)/∂q_c = [c ≤ j] − [c ≤ k]).
A second, independent route (Newton–Euler with the c.o.m. accelerations
c̈_i = Σ d_ij (θ̈_j e⊥(θ_j) − θ̇_j² e(θ_j)); ω × Iω = 0 in the plane) checks h.
"""

from __future__ import annotations

import numpy as np
import pytest

# Table 1 of the paper
L = np.array([0.3, 0.25, 0.2])  # link lengths [m]
RC = np.array([0.15, 0.125, 0.1])  # joint-to-c.o.m. distances [m]
MASS = np.array([20.0, 10.0, 10.0])  # [kg]
IZZ = np.array([0.15, 0.0521, 0.0333])  # about the c.o.m. [kg m²]
G0 = 9.81  # [m/s²], gravity along −y when on
NSTATES = 150


def lever(i: int, j: int) -> float:
    """d_ij: how far along link j the point of interest of link i lies."""
    return L[j] if j < i else RC[i]


def angles(q):
    return np.cumsum(q)


def mass_matrix(q) -> np.ndarray:
    th = angles(q)
    M = np.zeros((3, 3))
    for a in range(3):
        for b in range(3):
            for i in range(max(a, b), 3):
                s = IZZ[i]
                for j in range(a, i + 1):
                    for k in range(b, i + 1):
                        s += MASS[i] * lever(i, j) * lever(i, k) * np.cos(th[j] - th[k])
                M[a, b] += s
    return M


def mass_matrix_derivative(q) -> np.ndarray:
    """dM[a, b, c] = ∂M_ab / ∂q_c, analytically."""
    th = angles(q)
    dM = np.zeros((3, 3, 3))
    for a in range(3):
        for b in range(3):
            for c in range(3):
                for i in range(max(a, b), 3):
                    for j in range(a, i + 1):
                        for k in range(b, i + 1):
                            dth = float(c <= j) - float(c <= k)
                            dM[a, b, c] -= (
                                MASS[i] * lever(i, j) * lever(i, k)
                                * np.sin(th[j] - th[k]) * dth
                            )
    return dM


def gravity_torque(q, g0: float) -> np.ndarray:
    """∂V/∂q with V = Σ m_i g0 y(c_i)."""
    th = angles(q)
    g = np.zeros(3)
    for a in range(3):
        for i in range(a, 3):
            for j in range(a, i + 1):
                g[a] += MASS[i] * g0 * lever(i, j) * np.cos(th[j])
    return g


def nonlinear_christoffel(q, v, g0: float) -> np.ndarray:
    dM = mass_matrix_derivative(q)
    gamma = 0.5 * (dM + np.transpose(dM, (0, 2, 1)) - np.transpose(dM, (2, 1, 0)))
    # gamma[a, b, c] = ½ (∂_c M_ab + ∂_b M_ac − ∂_a M_bc)
    return np.einsum("abc,b,c->a", gamma, v, v) + gravity_torque(q, g0)


def nonlinear_newton_euler(q, v, g0: float) -> np.ndarray:
    """h = Σ_i (∂c_i/∂q)ᵀ m_i (c̈_i|_{q̈=0} + g0 ŷ)."""
    th, thd = angles(q), np.cumsum(v)
    h = np.zeros(3)
    for i in range(3):
        acc = np.array([0.0, g0])
        for j in range(i + 1):
            acc -= lever(i, j) * thd[j] ** 2 * np.array([np.cos(th[j]), np.sin(th[j])])
        for a in range(i + 1):
            col = sum(
                lever(i, j) * np.array([-np.sin(th[j]), np.cos(th[j])]) for j in range(a, i + 1)
            )
            h[a] += MASS[i] * col @ acc
    return h


def tip_kinematics(q, v):
    """Tip position, Jacobian and its time derivative along v."""
    th, thd = angles(q), np.cumsum(v)
    e = np.stack([np.cos(th), np.sin(th)])  # (2, 3), column j = e(θ_j)
    eperp = np.stack([-np.sin(th), np.cos(th)])
    p = e @ L
    J = np.zeros((2, 3))
    Jdot = np.zeros((2, 3))
    for a in range(3):
        J[:, a] = eperp[:, a:] @ L[a:]
        Jdot[:, a] = -e[:, a:] @ (L[a:] * thd[a:])
    return p, J, Jdot


def states(rng, n=NSTATES):
    for _ in range(n):
        yield rng.uniform(-np.pi, np.pi, 3), rng.uniform(-3.0, 3.0, 3)


def rel(a, b) -> float:
    return float(np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b))))


def test_reference_model_is_self_consistent(rng):
    """The two hand derivations of h agree, and M is symmetric positive definite."""
    worst = 0.0
    for q, v in states(rng, 50):
        M = mass_matrix(q)
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-15)
        assert np.linalg.eigvalsh(M)[0] > 0
        for g0 in (0.0, G0):
            worst = max(worst, rel(nonlinear_christoffel(q, v, g0),
                                   nonlinear_newton_euler(q, v, g0)))
    assert worst <= 1e-12


def test_reference_mass_matrix_at_stretched_pose():
    """Spot values worked out by hand at q = 0 (all links along x)."""
    M = mass_matrix(np.zeros(3))
    # M_33 = I3 + m3 r3²; M_11 = Σ I + m1 r1² + m2 (l1 + r2)² + m3 (l1 + l2 + r3)²
    assert M[2, 2] == pytest.approx(0.0333 + 10 * 0.1**2, abs=1e-15)
    m11 = 0.15 + 0.0521 + 0.0333 + 20 * 0.15**2 + 10 * 0.425**2 + 10 * 0.65**2
    assert M[0, 0] == pytest.approx(m11, abs=1e-13)


def test_mass_matrix_and_nonlinear_effects_gravity_off(planar3, rng, record_property):
    assert np.allclose(planar3.gravity, 0.0)
    worst_M = worst_h = 0.0
    for q, v in states(rng):
        s = planar3.compute(q, v)
        worst_M = max(worst_M, float(np.max(np.abs(s.M - mass_matrix(q)))))
        worst_h = max(worst_h, rel(s.h, nonlinear_christoffel(q, v, 0.0)))
    record_property("M_abs", worst_M)
    record_property("h_rel", worst_h)
    assert worst_M <= 1e-12
    assert worst_h <= 1e-12


def test_mass_matrix_and_nonlinear_effects_gravity_in_plane(planar3_gravity, rng,
                                                            record_property):
    np.testing.assert_array_equal(planar3_gravity.gravity, [0.0, -9.81, 0.0])
    worst_M = worst_h = worst_g = 0.0
    for q, v in states(rng):
        s = planar3_gravity.compute(q, v)
        worst_M = max(worst_M, float(np.max(np.abs(s.M - mass_matrix(q)))))
        worst_h = max(worst_h, rel(s.h, nonlinear_christoffel(q, v, G0)))
        s0 = planar3_gravity.compute(q, np.zeros(3))
        worst_g = max(worst_g, rel(s0.h, gravity_torque(q, G0)))
    record_property("M_abs", worst_M)
    record_property("h_rel", worst_h)
    record_property("g_rel", worst_g)
    assert worst_M <= 1e-12
    assert worst_h <= 1e-12
    assert worst_g <= 1e-12


def test_gravity_actually_acts(planar3, planar3_gravity):
    """With the arm horizontal, gravity in the plane loads every joint."""
    q = np.zeros(3)
    h_off = planar3.compute(q, np.zeros(3)).h
    h_on = planar3_gravity.compute(q, np.zeros(3)).h
    np.testing.assert_allclose(h_off, 0.0, atol=1e-14)
    # joint 3 carries link 3 only: m3 g r3
    assert h_on[2] == pytest.approx(10 * 9.81 * 0.1, rel=1e-12)
    assert np.all(h_on > 1.0)


def test_tip_kinematics(planar3, rng, record_property):
    worst = {"p": 0.0, "J": 0.0, "Jdot": 0.0, "pdot": 0.0}
    for q, v in states(rng):
        s = planar3.compute(q, v)
        p, J, Jdot = tip_kinematics(q, v)
        assert s.J.shape == (2, 3) and s.Jdot.shape == (2, 3) and s.p.shape == (2,)
        worst["p"] = max(worst["p"], float(np.max(np.abs(s.p - p))))
        worst["J"] = max(worst["J"], float(np.max(np.abs(s.J - J))))
        worst["Jdot"] = max(worst["Jdot"], float(np.max(np.abs(s.Jdot - Jdot))))
        worst["pdot"] = max(worst["pdot"], float(np.max(np.abs(s.pdot - J @ v))))
        assert abs(s.p3[2]) <= 1e-15
    for key, val in worst.items():
        record_property(key, val)
    assert max(worst.values()) <= 1e-12, worst


def test_start_configuration_touches_the_wall(planar3):
    """docs/conventions.md §3: q0 puts the tip at (0.4, −0.4) m (1.6e-8 m outside the wall)."""
    q0 = np.deg2rad([-90.0, 54.9928, 47.5458])
    np.testing.assert_allclose(planar3.q0, q0, rtol=0, atol=1e-15)
    p, _, _ = tip_kinematics(q0, np.zeros(3))
    np.testing.assert_allclose(planar3.compute(q0, np.zeros(3)).p, p, atol=1e-15)
    np.testing.assert_allclose(p, [0.4, -0.4], atol=1e-6)
