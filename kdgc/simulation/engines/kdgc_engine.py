"""The simulated plant: q̈ = ABA(q, v, τ − J_posᵀ f_contact), the contact force
evaluated at the tip at every RK4 stage.

A stage costs two Pinocchio calls (``computeFrameJacobian``, which also
places the tip frame, and ``aba``) and, between them, one compiled call that
forms the stage state, the contact force and τ − J_posᵀ f: the RK4 arithmetic
is fused into that call, so a stage allocates nothing but the Jacobian and the
acceleration Pinocchio returns. This compiled path is taken for a
:class:`~kdgc.SpringDamperContact` on the shipped surfaces (:class:`~kdgc.Plane`,
:class:`~kdgc.Sphere`, :class:`~kdgc.Cylinder`, an :class:`~kdgc.Intersection`
of those) without an ``active`` schedule, or without contact, and a vector-space
configuration (nq = n). Any other contact model (:class:`~kdgc.Contacts`, an
:class:`~kdgc.ImplicitSurface` or a :class:`~kdgc.HeightField`, a schedule, a user
model with ``force(p, ṗ, t)``) is called from Python at every stage, as is
``pin.integrate`` for other joints.

The contact model is read once, when the plant is built (the compiled path keeps
its stiffness, damping and surface as an array).
"""

from __future__ import annotations

import functools
import operator

import numpy as np
import pinocchio as pin

from kdgc._surface_kernel import BLOCK, compiled, constraint, encode
from kdgc.errors import KdgcError
from kdgc.robot import LWA, Robot, mass_matrix
from kdgc.simulation.contact import SpringDamperContact
from kdgc.surfaces import Plane, primitives

# ------------------------------------------------------------------ contact encoding
# The array a SpringDamperContact is compiled to ("spec"): a header, then one block
# per constraint of the surface (an Intersection flattened, in the order of its φ).
_K, _STIFF, _DAMP, _CLAMP, _LONE_PLANE, _DIM, _MU, _VSLIP = range(8)  # header entries
_HEAD = 8  # then one block per constraint, as kdgc._surface_kernel encodes them
_constraint = constraint  # compiled (kdgc._surface_kernel.compiled) by _kernels()


def encode_contact(contact, d: int) -> np.ndarray | None:
    """The array the compiled contact force reads, or None when ``contact`` is not a
    :class:`SpringDamperContact` (exactly) on shipped surfaces without an ``active``
    schedule (it is then called from Python).

    Args:
        contact: the contact model.
        d: position dimension of the task (2 or 3).
    """
    if type(contact) is not SpringDamperContact or contact.active is not None:
        return None
    surfaces = primitives(contact.surface)
    if surfaces is None or any(s.dim != d for s in surfaces):
        return None
    spec = np.zeros(_HEAD + BLOCK * len(surfaces))
    spec[_K] = len(surfaces)
    spec[_STIFF], spec[_DAMP] = contact.stiffness, contact.damping
    spec[_CLAMP] = float(contact.clamp_tension)
    spec[_LONE_PLANE] = float(type(contact.surface) is Plane)
    spec[_DIM] = d
    spec[_MU], spec[_VSLIP] = contact.friction, contact.slip_speed
    spec[_HEAD:] = encode(surfaces, d)
    return spec


#: RK4's stability bounds on h |λ| for an undamped oscillating mode (2√2) and a real
#: decaying one (Plant.step_limit)
RK4_OSCILLATING, RK4_DECAYING = 2.0 * np.sqrt(2.0), 2.785


# ------------------------------------------------------------------ compiled kernels
# Plain functions here, compiled by _kernels() (numba is imported there, so that
# `import kdgc` does not load it). They repeat SpringDamperContact.force, the
# surfaces' φ, ∇φ and Plant.rk4 operation for operation, except that the dot
# products (numpy's go to BLAS) are sums in index order: the force agrees to
# rounding, the RK4 arithmetic bit for bit.

# rows of the work array W of the kernels (width max(n, 3)); indexed, not sliced, in
# the kernels (a view costs reference counting)
_Q, _V, _TAU, _A1, _A2, _A3, _QA, _QB, _VS, _TS, _PD, _F = range(12)
_ROWS = 12
# stages: 0 first (state in W), 1..3 the others, 4 first after finishing the previous
# step (a = its a₄), 5 finish only
_FIRST, _FINISH_FIRST, _FINISH = 0, 4, 5


def _friction(spec, W, n0, n1, n2, mag, d):
    """W[_F] += μ f_n v_t / √(‖v_t‖² + v_s²) (SpringDamperContact._friction)."""
    vn = n0 * W[_PD, 0] + n1 * W[_PD, 1]
    if d == 3:
        vn += n2 * W[_PD, 2]
    t0 = W[_PD, 0] - n0 * vn
    t1 = W[_PD, 1] - n1 * vn
    t2 = W[_PD, 2] - n2 * vn if d == 3 else 0.0
    c = spec[_MU] * max(mag, 0.0) / np.sqrt(t0 * t0 + t1 * t1 + t2 * t2 + spec[_VSLIP] ** 2)
    W[_F, 0] += c * t0
    W[_F, 1] += c * t1
    if d == 3:
        W[_F, 2] += c * t2


def _force(spec, p, W):
    """SpringDamperContact.force of the encoded contact at p, ṗ = W[_PD] into W[_F]
    (first d entries); returns 1 where the force needs a ∇φ that does not exist (the
    Python model raises there), else 0."""
    k, d = int(spec[_K]), int(spec[_DIM])
    stiff, damp, clamp = spec[_STIFF], spec[_DAMP], spec[_CLAMP] != 0.0
    for i in range(d):
        W[_F, i] = 0.0
    if spec[_LONE_PLANE] != 0.0:  # the unit normal is the gradient
        n = _HEAD + 3
        phi = 0.0
        vn = 0.0
        for i in range(d):
            phi += spec[n + i] * p[i]
            vn += spec[n + i] * W[_PD, i]
        phi -= spec[_HEAD + 2]
        if not phi > 0.0:
            return 0
        mag = stiff * phi + damp * vn
        if clamp and mag < 0.0:
            mag = 0.0
        for i in range(d):
            W[_F, i] = mag * spec[n + i]
        if spec[_MU] > 0.0:
            _friction(spec, W, spec[n], spec[n + 1], spec[n + 2] if d == 3 else 0.0, mag, d)
        return 0
    touching = False
    for a in range(k):
        if _constraint(spec, _HEAD + BLOCK * a, p, p, d)[0] > 0.0:
            touching = True
    if not touching:
        return 0
    for a in range(k):
        phi, g0, g1, g2, _, _, _, ok = _constraint(spec, _HEAD + BLOCK * a, p, p, d)
        if not ok:
            return 1
        if not phi > 0.0:
            continue
        ng = np.sqrt(g0 * g0 + g1 * g1 + g2 * g2) if d == 3 else np.sqrt(g0 * g0 + g1 * g1)
        n0, n1, n2 = g0 / ng, g1 / ng, g2 / ng
        vn = n0 * W[_PD, 0] + n1 * W[_PD, 1]
        if d == 3:
            vn += n2 * W[_PD, 2]
        mag = stiff * phi / ng + damp * vn
        if clamp and mag < 0.0:
            mag = 0.0
        W[_F, 0] += mag * n0
        W[_F, 1] += mag * n1
        if d == 3:
            W[_F, 2] += mag * n2
        if spec[_MU] > 0.0:
            _friction(spec, W, n0, n1, n2, mag, d)
    return 0


def _tip_force(spec, J, p, W, n):
    """ṗ = J_pos v (v = W[_VS], n entries) into W[_PD] and the contact force into
    W[_F] (the status of _force)."""
    d = int(spec[_DIM])
    for i in range(d):
        s = 0.0
        for j in range(n):
            s += J[i, j] * W[_VS, j]
        W[_PD, i] = s
    return _force(spec, p, W)


def _stage(W, a, J, p, spec, stage, h):
    """One RK4 stage between the Pinocchio calls.

    ``a`` is the acceleration ABA returned for the previous stage and J, p the tip
    Jacobian and position at this stage's configuration (W[_Q] for the first,
    W[_QA], W[_QB], W[_QA] for the others). Writes this stage's velocity W[_VS] and
    torque W[_TS] (τ − J_posᵀ f, f the contact force at J, p, W[_VS]) for ABA, and
    the next stage's configuration (the new q after the fourth stage, into W[_Q]);
    the new v is formed when the next step starts (or at stage _FINISH). The RK4
    step is the one of Plant.rk4 (same operations in the same order). Returns the
    status of the contact force (1: ∇φ does not exist at p).
    """
    n = a.shape[0]
    hh, h2 = 0.5 * h, h * h
    if stage >= _FINISH_FIRST:  # v ← v + h/6 (a₁ + 2(a₂ + a₃) + a₄)
        c = h / 6.0
        for j in range(n):
            W[_V, j] = W[_V, j] + c * (W[_A1, j] + 2.0 * (W[_A2, j] + W[_A3, j]) + a[j])
        if stage == _FINISH:
            return 0
    if stage == _FIRST or stage == _FINISH_FIRST:  # q₂ = q + h/2 v
        for j in range(n):
            W[_VS, j] = W[_V, j]
            W[_QA, j] = W[_Q, j] + hh * W[_V, j]
    elif stage == 1:  # a₁; v₂ = v + h/2 a₁; q₃ = q + (h/2 v + h²/4 a₁)
        c = 0.25 * h2
        for j in range(n):
            W[_A1, j] = a[j]
            W[_VS, j] = W[_V, j] + hh * a[j]
            W[_QB, j] = W[_Q, j] + (hh * W[_V, j] + c * a[j])
    elif stage == 2:  # a₂; v₃ = v + h/2 a₂; q₄ = q + (h v + h²/2 a₂)
        c = 0.5 * h2
        for j in range(n):
            W[_A2, j] = a[j]
            W[_VS, j] = W[_V, j] + hh * a[j]
            W[_QA, j] = W[_Q, j] + (h * W[_V, j] + c * a[j])
    else:  # a₃; v₄ = v + h a₃; q ← q + (h v + h²/6 (a₁ + a₂ + a₃))
        c = h2 / 6.0
        for j in range(n):
            W[_A3, j] = a[j]
            W[_VS, j] = W[_V, j] + h * a[j]
            W[_Q, j] = W[_Q, j] + (h * W[_V, j] + c * (W[_A1, j] + W[_A2, j] + a[j]))
    if spec[_K] == 0.0:
        for j in range(n):
            W[_TS, j] = W[_TAU, j]
        return 0
    status = _tip_force(spec, J, p, W, n)
    d = int(spec[_DIM])
    for j in range(n):
        s = 0.0
        for i in range(d):
            s += J[i, j] * W[_F, i]
        W[_TS, j] = W[_TAU, j] - s
    return status


@functools.lru_cache(maxsize=1)
def _kernels():
    """Compile the kernels above (numba caches them on disk) and rebind the module's
    names to them, callees first: a kernel finds its callees among this module's
    globals when it is compiled. The callees are inlined into _stage (a call would
    cost reference counting of the arrays it passes)."""
    from numba import njit

    g = globals()
    g["_constraint"] = compiled()
    for name in ("_friction", "_force", "_tip_force"):
        g[name] = njit(cache=True, inline="always")(g[name])
    g["_stage"] = njit(cache=True)(g["_stage"])
    return g["_tip_force"], g["_stage"]


def fast_contact_force(spec: np.ndarray, p, pdot) -> np.ndarray | None:
    """The compiled contact force (d,) [N] of an encoded contact (see
    :func:`encode_contact`) at p (d,) [m], ṗ (d,) [m/s]; None where it needs a ∇φ
    that does not exist (SpringDamperContact.force raises there)."""
    _kernels()
    d = int(spec[_DIM])
    W, p3 = np.zeros((_ROWS, 3)), np.zeros(3)
    p3[:d], W[_PD, :d] = p, pdot
    return None if _force(spec, p3, W) else W[_F, :d].copy()


# ------------------------------------------------------------------------- plant
def tip_views(robot: Robot, data: pin.Data):
    """Views (translation (3,), rotation (3, 3)) of the tip placement in ``data``, taken
    once: ``data.oMf[i].translation`` costs about 0.7 µs a call, and Pinocchio returns the
    placement's entries by reference, so the views follow every later kinematics call.

    Raises:
        KdgcError: this Pinocchio returns copies (the plants need references).
    """
    tip = data.oMf[robot.tip_id]
    translation, rotation = tip.translation, tip.rotation
    pin.framesForwardKinematics(robot.model, data, robot.q0)
    if not np.array_equal(translation, data.oMf[robot.tip_id].translation):
        raise KdgcError("this Pinocchio returns copies of data.oMf[i]: the plant needs "
                        "its entries by reference (as Pinocchio 3 and 4 do)")
    return translation, rotation


class Plant:
    """q̈ = ABA(q, v, τ − J_posᵀ f_contact − D v) with the contact at the tip and the
    URDF's joint damping D [N m s/rad] (zero unless the URDF gives ``<dynamics
    damping>``; its joint ``friction`` is not modelled).

    Args:
        robot: the arm (its own Pinocchio data is used, not ``robot.data``).
        contact: a contact model with ``force(p, ṗ, t)``, or None.

    Attributes:
        fast: whether the compiled stage runs (see the module doc).
        tip_translation, tip_rotation: the tip placement (3,), (3, 3) in the world
            at the configuration of the last call (views of the Pinocchio data).
    """

    def __init__(self, robot: Robot, contact):
        self.robot, self.contact = robot, contact
        # a SpringDamperContact's unchecked force (the plant's p, ṗ are its own arrays);
        # any other contact model through its public force(p, pdot, t)
        self._contact_force = getattr(contact, "_force", None) or getattr(contact, "force", None)
        self.model, self.data = robot.model, robot.model.createData()
        self.d = robot.position_dim
        self.nv = robot.nv
        # vector-space configuration (revolute/prismatic joints): q ⊕ dq = q + dq
        self.euclidean = robot.model.nq == robot.model.nv
        self._integrate = (operator.add if self.euclidean
                           else functools.partial(pin.integrate, self.model))
        self.tip_translation, self.tip_rotation = tip_views(robot, self.data)
        # the URDF's joint damping [N m s/rad] (<dynamics damping>), a passive torque
        # −D v that Pinocchio's ABA leaves out (MuJoCo applies it too); None when zero
        self._damping = robot.joint_damping
        self.spec = None if contact is None else encode_contact(contact, self.d)
        self.fast = self.euclidean and (contact is None or self.spec is not None)
        if self.spec is not None or self.fast:
            self._tip_force_k, self._stage_k = _kernels()
            self._W = np.zeros((_ROWS, max(self.nv, 3)))  # the kernels' work array
            self._rows = [self._W[r, :self.nv] for r in range(_ROWS)]
            self._a0 = np.zeros(self.nv)
            self._J0 = np.zeros((6, self.nv))
            self._none = np.zeros(_HEAD)  # the encoding of "no contact"

    @property
    def trusted_force(self) -> bool:
        """Whether the contact force is computed here (compiled), not by a user model."""
        return self.spec is not None

    def observe(self, q, v, t):
        """(force the robot applies (d,), 6-row LOCAL_WORLD_ALIGNED tip Jacobian (6, n))
        at the state (q, v), time t [s]; also places the tip (``tip_translation``,
        ``tip_rotation``)."""
        J = pin.computeFrameJacobian(self.model, self.data, q, self.robot.tip_id, LWA)
        d = self.d
        if self.contact is None:
            return np.zeros(d), J
        if self.spec is not None:
            W = self._W
            self._rows[_VS][:] = v
            if self._tip_force_k(self.spec, J, self.tip_translation, W, self.nv):
                self._raise_no_gradient()
            return W[_F, :d].copy(), J
        p = self.tip_translation[:d].copy()
        return self._contact_force(p, J[:d].dot(v), t), J

    def tip_force(self, q, v, t):
        """(force the robot applies (d,), linear tip Jacobian (d, n)) at time t [s]."""
        f, J = self.observe(q, v, t)
        return f, J[: self.d]

    def acceleration(self, q, v, tau, t):
        """q̈ (n,) [rad/s²] at (q, v) under the torque τ and the contact at time t [s]."""
        if self.contact is not None:
            f, J = self.tip_force(q, v, t)
            tau = tau - J.T.dot(f)
        if self._damping is not None:
            tau = tau - self._damping * v
        return pin.aba(self.model, self.data, q, v, tau)

    def rk4(self, q, v, tau, h, t=0.0):
        """One classical RK4 step of (q̇, v̇) = (v, a(q, v)), written for this
        second-order system: the stage velocities are v + c·a, so the position
        update h/6 (v + 2v₂ + 2v₃ + v₄) is h v + h²/6 (a₁ + a₂ + a₃)."""
        if self.fast:
            return self._advance_fast(q, v, tau, h, 1)
        return self._rk4_python(q, v, tau, h, t)

    def advance(self, q, v, tau, h, t, steps: int):
        """``steps`` RK4 steps of h [s] from (q, v) at time t [s] under the held τ:
        the same as ``steps`` calls of :meth:`rk4` at t, t + h, …"""
        if steps < 1:
            return np.array(q, dtype=float), np.array(v, dtype=float)
        if self.fast:
            return self._advance_fast(q, v, tau, h, steps)
        for i in range(steps):
            q, v = self._rk4_python(q, v, tau, h, t + i * h)
        return q, v

    def _rk4_python(self, q, v, tau, h, t):
        integrate = self._integrate
        hh, h2 = 0.5 * h, h * h
        a1 = self.acceleration(q, v, tau, t)
        q2 = integrate(q, hh * v)
        a2 = self.acceleration(q2, v + hh * a1, tau, t + hh)
        a3 = self.acceleration(integrate(q, hh * v + (0.25 * h2) * a1), v + hh * a2,
                               tau, t + hh)
        hv = h * v
        a4 = self.acceleration(integrate(q, hv + (0.5 * h2) * a2), v + h * a3, tau, t + h)
        q_new = integrate(q, hv + (h2 / 6.0) * (a1 + a2 + a3))
        v_new = v + (h / 6.0) * (a1 + 2.0 * (a2 + a3) + a4)
        return q_new, v_new

    def _advance_fast(self, q, v, tau, h, steps):
        """The RK4 steps with the compiled stage (see :func:`_stage`)."""
        model, data, rid = self.model, self.data, self.robot.tip_id
        W, rows, p = self._W, self._rows, self.tip_translation
        rq, rqa, rqb, rvs, rts = rows[_Q], rows[_QA], rows[_QB], rows[_VS], rows[_TS]
        rq[:], rows[_V][:], rows[_TAU][:] = q, v, tau
        stage, aba, a = self._stage_k, pin.aba, self._a0
        # each stage: the tip Jacobian at its configuration (for the contact), the
        # compiled stage, ABA at that configuration
        jac = None if self.spec is None else pin.computeFrameJacobian
        spec = self._none if jac is None else self.spec
        J = self._J0
        damping = self._damping
        order = ((_FIRST, rq), (1, rqa), (2, rqb), (3, rqa))
        later = ((_FINISH_FIRST, rq),) + order[1:]
        for k in range(steps):
            for which, cfg in (later if k else order):
                if jac is not None:
                    J = jac(model, data, cfg, rid, LWA)
                if stage(W, a, J, p, spec, which, h):
                    self._raise_no_gradient()
                a = aba(model, data, cfg, rvs, rts if damping is None else rts - damping * rvs)
        stage(W, a, self._J0, p, self._none, _FINISH, h)
        return rq.copy(), rows[_V].copy()

    def step_limit(self, q, v, h: float, forces, demand: float = 0.0) -> str | None:
        """What of the contact the RK4 step h [s] cannot integrate at the state (q, v),
        for the message of a run that diverged, or None.

        Along each contact normal n (world axes) the tip meets the contact's stiffness K
        and damping D through its effective mass m_n = (nᵀ J M⁻¹ Jᵀ n)⁻¹ [kg]; along the
        tangent plane the regularised friction μ f_n v_t / √(‖v_t‖² + v_s²) is, near
        v_t = 0, a damping of slope c = μ f_n / v_s [N s/m] against the lightest
        tangential mass m_t. RK4 is stable for h ω ≤ 2√2 on an oscillating mode
        (ω = √(K/m_n)) and h λ ≤ 2.785 on a decaying one (λ = D/m_n, c/m_t).

        Args:
            q, v: the last finite state [rad, rad/s].
            h: the RK4 step [s] (dt / substeps).
            forces: (N, ≥ d) forces the robot applied at the samples so far [N] (world
                axes, task coordinates).
            demand: the largest normal force the controller asked for so far [N] (a
                contact made and lost within a period leaves no sample): f_n is the
                largest of it and the sampled forces along n.
        """
        from kdgc.simulation.contact import Contacts

        contact = self.contact
        models = contact.models if isinstance(contact, Contacts) else (contact,)
        d = self.d
        J = pin.computeFrameJacobian(self.model, self.data, q, self.robot.tip_id, LWA)[:d]
        M = mass_matrix(self.model, self.data, q)
        A = J @ np.linalg.solve(M, J.T)  # J M⁻¹ Jᵀ [1/kg]
        p = self.tip_translation[:d].copy()
        F = np.asarray(forces, dtype=float)[:, :d]
        said, fixes = [], set()
        for model in models:
            if not isinstance(model, SpringDamperContact):
                continue
            try:
                N = np.atleast_2d(model.surface.jacobian(p))
            except KdgcError:
                continue
            N = N / np.linalg.norm(N, axis=1, keepdims=True)
            P = np.eye(d) - N.T @ np.linalg.pinv(N.T)  # onto the tangent plane
            for n in N:
                inv_m = float(n @ A @ n)
                if not inv_m > 0.0:  # (a singular configuration: no motion along n)
                    continue
                m_n = 1.0 / inv_m
                if h * np.sqrt(model.stiffness / m_n) > RK4_OSCILLATING:
                    said.append(
                        f"the contact's stiffness {model.stiffness:g} N/m against the tip's "
                        f"effective mass of {m_n:.3g} kg along its normal (h ω = "
                        f"{h * np.sqrt(model.stiffness / m_n):.3g} > {RK4_OSCILLATING:.3f})")
                    fixes.add("soften the contact")
                if h * model.damping / m_n > RK4_DECAYING:
                    said.append(
                        f"the contact's damping {model.damping:g} N s/m against {m_n:.3g} kg "
                        f"(h D/m = {h * model.damping / m_n:.3g} > {RK4_DECAYING})")
                    fixes.add("lower the contact's damping")
            mu = model.friction
            lam_t = float(np.linalg.eigvalsh(P @ A @ P)[-1])
            if not mu or not lam_t > 0.0:
                continue
            m_t = 1.0 / lam_t
            f_n = max(float(np.max(np.abs(F @ N.T), initial=0.0)), float(demand))
            c = mu * f_n / model.slip_speed
            if h * c / m_t > RK4_DECAYING:
                said.append(
                    f"the contact's friction: its regularised slope μ f_n / v_s = {mu:g} × "
                    f"{f_n:.3g} N / {model.slip_speed:g} m/s = {c:.3g} N s/m against the "
                    f"tip's tangential effective mass of {m_t:.3g} kg (h c/m = "
                    f"{h * c / m_t:.3g} > {RK4_DECAYING}; RK4 integrates this friction up "
                    f"to a normal force of {RK4_DECAYING * m_t * model.slip_speed / (mu * h):.3g}"
                    f" N)")
                fixes.add("lower the friction coefficient or raise slip_speed")
        if not said:
            return None
        how = ", ".join(["increase 'substeps' (a smaller h)", *sorted(fixes)])
        return (f"kdgc's plant cannot integrate, at its RK4 step h = dt/substeps = {h:g} s, "
                f"{'; nor '.join(said)}; {how}")

    def _raise_no_gradient(self):
        """The compiled force met a ∇φ that does not exist: raise the Python model's error."""
        d = self.d
        self.contact.force(self.tip_translation[:d].copy(), self._W[_PD, :d].copy(), 0.0)
        raise KdgcError(  # not reached: the model raises SurfaceMismatch there
            f"the contact surface has no gradient at the tip {self.tip_translation[:d]}")


class Kdgc:
    """kdgc's own engine (:class:`kdgc.simulation.engines.kdgc_engine.Plant`); ``engine="kdgc"``."""

    name = "kdgc"

    def plant(self, robot, contact, dt: float, substeps: int):
        """The :class:`kdgc.simulation.engines.kdgc_engine.Plant` of one run."""
        return Plant(robot, contact)

    def describe(self) -> dict:
        """The options, JSON-serialisable (kept in ``SimulationResult.meta``)."""
        return {"engine": "kdgc"}

    def __repr__(self):
        return "Kdgc()"
