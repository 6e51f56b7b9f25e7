"""Stability of the sampled control loops against a spring-damper contact.

The laws decouple the closed loop into the motion-controlled, force-controlled
and null spaces (paper eqs. 24-26, 28-30), but the controller runs at a period
dt with zero-order hold, and the force-controlled direction meets the
environment's stiffness through the arm's effective mass along E_F,

    m_F = (E_Fᵀ J M⁻¹ Jᵀ E_F)⁻¹   [kg],

which depends on the arm and its configuration (16 kg on the paper's arm at its
start, a fraction of a kilogram on a light wrist). Each loop is a linear
sampled-data system; this module discretises it exactly (matrix exponential of
the continuous contact dynamics over one period, the controller's difference
equations, a measurement delay of whole samples and the optional low-pass
filter), and its eigenvalues λ give the verdict: the loop is stable iff the
spectral radius ρ = max |λ| < 1, and the margin is the damping ratio ζ of its least
damped mode (s = ln λ / dt). The derivation is in docs/stability.md.

* :func:`effective_mass`: m_F at configurations (its range along a reference);
* :func:`force_loop`, :func:`motion_loop`, :func:`null_loop`: ρ of one loop;
* :func:`force_mode`: the force loop's dominant mode (:class:`Mode`), the design a force
  step's response measured by :func:`step_mode` is compared with;
* :func:`analyse`: the verdict of a controller against a contact model
  (:class:`StabilityReport`);
* :func:`fit_gains` (``HybridGains.fit``,
  ``ImpedanceParams.fit``): gains for stated bandwidths with a stated margin.

The contact is assumed to stay closed (a linearisation about the pressed
state): a loop found unstable here makes the contact ring with a growing
amplitude until the tip bounces off or the run diverges.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np
from scipy.linalg import expm

from kdgc._checks import as_array, as_int, as_scalar
from kdgc.errors import ConfigurationError, KdgcError, SingularConfiguration

#: loops reported, in this order
LOOPS = ("force", "motion", "null")


def effective_mass(robot, surface, configurations) -> np.ndarray:
    """m_F [kg] along each force-controlled direction at each configuration (N, k).

    m_F = eigenvalues of (E_Fᵀ J M⁻¹ Jᵀ E_F)⁻¹, with J the task Jacobian
    (LOCAL_WORLD_ALIGNED at the tip) and E_F the surface's force directions at
    the tip (world axes).

    Args:
        robot: the arm.
        surface: the constraint surface (k ≥ 1 constraints).
        configurations: (N, nq) or one (nq,) configuration [rad].

    Raises:
        SingularConfiguration: at a configuration the tip cannot move along E_F
            (E_Fᵀ J M⁻¹ Jᵀ E_F below ``SINGULAR_RATIO`` of the largest of J M⁻¹ Jᵀ: an
            infinite effective mass).
        ConfigurationError: configurations of another shape, or none.
    """
    from kdgc.dynamics import task_split

    Q = _configurations(robot, configurations)
    out = []
    for q in Q:
        s = robot.compute(q, np.zeros(robot.nv))
        E_F = task_split(surface, s).E_F
        A = s.J @ np.linalg.solve(s.M, s.J.T)  # J M⁻¹ Jᵀ [1/kg], world axes
        lam = np.linalg.eigvalsh(E_F.T @ A @ E_F)
        scale = float(np.linalg.norm(A, 2))
        if not lam[0] > SINGULAR_RATIO * scale:
            raise SingularConfiguration(
                max(float(lam[0]), 0.0), scale,
                what=f"E_Fᵀ J M⁻¹ Jᵀ E_F [1/kg] (against the largest of J M⁻¹ Jᵀ) at the "
                     f"configuration q = {np.round(q, 4).tolist()}",
                hint="the arm is at a singular configuration there: its tip cannot move "
                     "along the surface normal E_F (an infinite effective mass), so no force "
                     "loop can be judged or fitted; move q0 (or the configurations, or the "
                     "position reference followed from q0) away from the singularity")
        out.append(1.0 / lam[::-1])
    return np.array(out)


#: E_Fᵀ J M⁻¹ Jᵀ E_F is taken as singular where its smallest eigenvalue is below this
#: fraction of the largest of J M⁻¹ Jᵀ (an effective mass 1e10 times the lightest)
SINGULAR_RATIO = 1e-10


def _configurations(robot, configurations) -> np.ndarray:
    """``configurations`` as an (N, nq) array with N ≥ 1 [rad], or a ConfigurationError."""
    if configurations is None or isinstance(configurations, str | bytes | dict):
        raise ConfigurationError(
            f"configurations must be one configuration ({robot.nq},) or an (N, {robot.nq}) "
            f"array of them [rad], got {configurations!r:.60}")
    Q = np.atleast_2d(as_array(configurations, (None,) * max(np.ndim(configurations), 1),
                               "configurations"))
    if Q.ndim != 2 or Q.shape[1] != robot.nq or Q.shape[0] < 1:
        raise ConfigurationError(
            f"configurations must be one configuration ({robot.nq},) or an (N, {robot.nq}) "
            f"array of them with N >= 1 [rad], got shape {np.shape(configurations)}")
    return Q


def _span(ref) -> float:
    """How long a reference moves [s] (its t0 + duration where it has them, else 1 s)."""
    parts = getattr(ref, "parts", None)
    if parts:
        return max(_span(p) for p in parts)
    inner = getattr(ref, "position", None)
    if inner is not None and callable(inner):
        return _span(inner)
    return float(getattr(ref, "t0", 0.0)) + float(getattr(ref, "duration", 1.0))


def configurations_along(robot, reference, samples: int = 8, q_start=None) -> np.ndarray:
    """Configurations (N, nq) [rad] that put the tip on a position reference at ``samples``
    times over its motion (inverse kinematics warm-started from ``q_start``, default
    robot.q0; points out of reach are skipped): the range of the effective mass the arm
    meets along a task. For the "pose" task only the position is followed."""
    from kdgc.ik import solve_position

    samples = as_int(samples, "samples", minimum=1)
    q = robot.q0.copy() if q_start is None else as_array(q_start, (robot.nq,), "q_start")
    _position_of(robot, reference, 0.0)  # a reference that is not one fails here, named
    out = [q]
    for t in np.linspace(0.0, _span(reference), samples)[1:]:
        p = _position_of(robot, reference, float(t))
        try:
            q = solve_position(robot, p, q_init=q, tol=1e-9)
        except KdgcError:  # a point out of reach
            continue
        out.append(q)
    return np.array(out)


def _position_of(robot, reference, t: float) -> np.ndarray:
    """The tip position [m] a position reference asks for at t (world axes), or a
    ConfigurationError naming ``reference``."""
    from kdgc.control.references import evaluate, evaluate_pose

    if not callable(reference):
        raise ConfigurationError(
            f"reference must be the task's position reference (a callable t -> (value, "
            f"d/dt, d²/dt²), e.g. kdgc.Quintic), got {reference!r:.60}")
    try:
        if robot.task == "pose":
            return evaluate_pose(reference, t, np.eye(3))[0]
        return evaluate(reference, t, (robot.task_dim,), "reference")[0][:robot.position_dim]
    except Exception as exc:  # a KdgcError of the checks, or a user callable failing
        raise ConfigurationError(
            f"reference is not a position reference of the {robot.task!r} task of "
            f"{robot.name!r} at t = {t:g} s: {exc}") from exc


def _contact_plant(m: float, stiffness: float, damping: float, dt: float):
    """(Φ, Γ) of ẍ = (u − K x − D ẋ)/m over one period with u held: s = (x, ẋ)."""
    A = np.array([[0.0, 1.0], [-stiffness / m, -damping / m]])
    Ab = np.zeros((3, 3))
    Ab[:2, :2] = A
    Ab[1, 2] = 1.0 / m
    E = expm(Ab * dt)
    return E[:2, :2], E[:2, 2]


def force_loop(law: str, gains, m: float, stiffness: float, damping: float, dt: float,
               delay: int = 0, filter_alpha: float | None = None) -> np.ndarray:
    """Eigenvalues of the sampled force-controlled loop, one direction, in contact.

    m ẍ = u − f, f = K x + D ẋ the force the robot applies, u_k the force the law holds
    over the period as its module models it (``gains.force_loop``): the hybrid laws
    (eq. 37) u_k = f_d + K_F(f_d − y_k) + I_F z_k − D_v ẋ_k with z_k = z_{k−1} +
    dt (f_d − y_k); the impedance law (eq. 32) ẍ = a_k + (y_k − f)/m with a_k =
    −(D_F ẋ_k + K_F x_k + y_k)/M_F (the error measured from the virtual trajectory). y_k is
    the measured force: f_{k−delay}, low-pass filtered (y_k = α y_{k−1} + (1 − α) f_{k−delay})
    when α is given.

    Args:
        law: the law's name (``gains.law``); gains: its gains (HybridGains,
            ImpedanceParams, OSCGains).
        m: effective mass along E_F [kg]; stiffness [N/m], damping [N s/m]: contact.
        dt: control period [s]; delay: measurement delay [samples];
        filter_alpha: coefficient of the controller's force filter, or None.
    """
    return _force_loop(gains, m, stiffness, damping, dt, delay, filter_alpha)[0]


def _force_loop(gains, m, stiffness, damping, dt, delay, filter_alpha):
    """(eigenvalues, whether the loop has its integral state) of :func:`force_loop`."""
    Phi, Gam = _contact_plant(m, stiffness, damping, dt)
    C = np.array([stiffness, damping])  # f = C s
    d = int(delay)
    alpha = 0.0 if filter_alpha is None else float(filter_alpha)
    # state X_k = (x_k, ẋ_k, z_{k−1}, f_{k−1}, …, f_{k−d}, y_{k−1}); the map X_k -> X_{k+1}
    nz = 3 + d + 1
    iz, iy = 2, 3 + d
    rows = np.zeros((nz, nz))
    # f_meas,k: C s_k when d = 0, else the stored f_{k−d}
    fm = np.zeros(nz)
    if d == 0:
        fm[:2] = C
    else:
        fm[3 + d - 1] = 1.0
    y = alpha * np.eye(nz)[iy] + (1.0 - alpha) * fm  # y_k as a row over X_k
    z = np.eye(nz)[iz] - dt * y                          # z_k = z_{k−1} + dt (f_d − y_k)
    # the force the law holds over the period, u_k (f_d = 0): the law's own model
    inp, integral = gains.force_loop(np.eye(nz)[0], np.eye(nz)[1], y, z, m)
    rows[:2] = Phi @ np.eye(nz)[:2] + np.outer(Gam, inp)
    rows[iz] = z
    if d > 0:  # shift the delay line: f_k becomes f_{(k+1)−1}
        rows[3] = np.r_[C, np.zeros(nz - 2)]
        for j in range(1, d):
            rows[3 + j] = np.eye(nz)[3 + j - 1]
    rows[iy] = y
    if not integral:  # no integral: drop the unused z state
        keep = [i for i in range(nz) if i != iz]
        rows = rows[np.ix_(keep, keep)]
    return np.linalg.eigvals(rows), bool(integral)


def motion_loop(law: str, gains, dt: float) -> np.ndarray:
    """Eigenvalues of the sampled loop of one motion-controlled coordinate: r̈ = u held
    over the period, u_k = −K e_k − D ė_k − I z_k (z_k = z_{k−1} + dt e_k) with the law's
    (K, D, I) (``gains.motion_loop()``: K_P, D_P, I_P of the hybrid laws, K_P/M_P, D_P/M_P, 0
    of the impedance law in free motion). ``law`` names it (read from ``gains.law``)."""
    KP, DP, IP = gains.motion_loop()
    # state (e_k, ė_k, z_{k−1}); z_k = z_{k−1} + dt e_k
    u = np.array([-KP - IP * dt, -DP, -IP])
    Phi = np.array([[1.0, dt, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    Gam = np.array([0.5 * dt * dt, dt, 0.0])
    rows = Phi + np.outer(Gam, u)
    rows[2] = [dt, 0.0, 1.0]
    return np.linalg.eigvals(rows if IP != 0.0 else rows[:2, :2])


def null_loop(law: str, gains, dt: float) -> np.ndarray:
    """Eigenvalues of the sampled null-velocity loop: q̈_null = u held, u_k = −K ė_k − I z_k
    with the law's (K, I) (``gains.null_loop()``: K_n, I_n of the hybrid laws, K_n/D_n, 0 of
    the impedance law)."""
    K, I = gains.null_loop()
    rows = np.array([[1.0 - dt * (K + I * dt), -dt * I], [dt, 1.0]])  # (ė_k, z_{k−1})
    return np.linalg.eigvals(rows if I != 0.0 else rows[:1, :1])


def damping_ratio(eigenvalues, dt: float) -> float:
    """The smallest damping ratio ζ of the modes s = ln(λ)/dt of a discrete loop (1 for
    real decaying modes, < 0 for growing ones): the stability margin reported."""
    lam = np.asarray(eigenvalues, dtype=complex)
    out = 1.0
    for z in lam:
        if abs(z) == 0.0:
            continue
        sz = np.log(z) / dt
        mag = abs(sz)
        zeta = 1.0 if mag == 0.0 else -sz.real / mag
        out = min(out, zeta)
    return float(out)


@dataclass(frozen=True)
class Mode:
    """One mode e^{st} of a loop, s [1/s] with Im s >= 0: from an eigenvalue λ of a sampled
    loop (s = ln λ / dt, :meth:`of`, as :func:`damping_ratio` reads it), or measured from a
    response (:func:`step_mode`)."""

    s: complex

    @classmethod
    def of(cls, eigenvalue, dt: float) -> Mode:
        """The mode of the eigenvalue λ ≠ 0 of a loop sampled at dt [s]."""
        s = complex(np.log(complex(eigenvalue))) / dt
        return cls(s.conjugate() if s.imag < 0.0 else s)

    @property
    def damping_ratio(self) -> float:
        """ζ = −Re s / |s| [-]: 1 for a real decaying mode, < 0 for a growing one."""
        mag = abs(self.s)
        return 1.0 if mag == 0.0 else float(-self.s.real / mag)

    @property
    def natural_frequency(self) -> float:
        """ω_n = |s| [rad/s]."""
        return float(abs(self.s))

    @property
    def time_constant(self) -> float:
        """τ = −1 / Re s [s] of the envelope (negative for a growing mode, inf for none)."""
        return float(-1.0 / self.s.real) if self.s.real != 0.0 else float("inf")


def force_mode(gains, stiffness: float, damping: float, dt: float = 1e-3, delay: int = 0,
               filter_alpha: float | None = None, m: float | None = None) -> Mode:
    """The dominant mode of the sampled force loop (:func:`force_loop`) at the effective
    mass m [kg], by default the m_F0 scheduled gains are designed at: the design a force
    step's response is compared with (:func:`step_mode`, docs/stability.md "Scheduling the
    force loop").

    It is the least damped mode, the one :func:`damping_ratio` reports (an oscillating
    pair, or a growing mode). Where every mode is real and decays (an overdamped loop), it
    is the slowest of them other than the integral's: with an integral (I_F > 0) the
    slowest mode is the integral's, at about −I_F/(1 + K_F) [1/s], which the zero of the
    hybrid law's (1 + K_F) f_d + I_F ∫f_d nearly cancels in the response to a step of f_d.

    Args:
        gains: the law's gains; stiffness [N/m], damping [N s/m]: the contact.
        dt: control period [s]; delay: measurement delay [samples];
        filter_alpha: the force filter's α, or None.
        m: effective mass along E_F [kg]; required for gains that are not scheduled.

    Raises:
        ConfigurationError: no m for fixed gains, or m not > 0.
    """
    _law_of(gains)
    if m is None:
        if not getattr(gains, "is_scheduled", False):
            raise ConfigurationError(
                "give m, the effective mass [kg] to judge the force loop at: these gains "
                "are not scheduled, so they have no design mass m_F0")
        m = gains.m_F0
    m = as_scalar(m, "m")
    if not m > 0.0:
        raise ConfigurationError(f"m (an effective mass) must be > 0 [kg], got {m}")
    dt = as_scalar(dt, "dt")
    eigs, integral = _force_loop(gains, m, as_scalar(stiffness, "stiffness"),
                                 as_scalar(damping, "damping"), dt,
                                 as_int(delay, "delay", minimum=0), filter_alpha)
    modes = [Mode.of(lam, dt) for lam in eigs if abs(lam) > 0.0]
    least = min(modes, key=lambda md: md.damping_ratio)
    if least.damping_ratio < 1.0:
        return least
    slowest = sorted(modes, key=lambda md: md.s.real, reverse=True)
    return slowest[1] if integral and len(slowest) > 1 else slowest[0]


def step_mode(t, y, t_step: float, duration: float | None = None) -> Mode:
    """The dominant mode of a response y(t) to a step at ``t_step`` [s], measured: a
    second-order response with an unknown final value, y_{k+1} = a₁ y_k + a₂ y_{k−1} + c,
    fitted by least squares to the samples in (t_step, t_step + duration] (linear
    prediction); the roots λ of z² − a₁ z − a₂ are the modes (s = ln λ / dt, as the model's,
    :class:`Mode`). Two complex roots: their mode; two real ones (an overdamped response):
    the slower.

    For the force loop: y the force along E_F (``diagnostics["f_F"][:, j]``) after a small
    step of f_d with the contact closed; compare with :func:`force_mode`. On a moving arm the
    difference with the same run without the step isolates the step's response.

    Args:
        t: (N,) sample times [s], evenly spaced; y: (N,) the response (any unit).
        t_step: the time of the step [s].
        duration: how long after the step to fit [s] (default: to the end of the samples).

    Raises:
        ConfigurationError: times not evenly spaced, fewer than 8 samples in the window, or
            a response without a mode to fit (constant).
    """
    t = as_array(t, (None,), "t")
    y = as_array(y, (len(t),), "y")
    t_step = as_scalar(t_step, "t_step")
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    if not dt > 0.0 or np.ptp(np.diff(t)) > 1e-6 * dt:
        raise ConfigurationError("t must be evenly spaced, increasing sample times [s]")
    end = np.inf if duration is None else t_step + as_scalar(duration, "duration")
    e = y[(t > t_step + 1e-9 * dt) & (t <= end + 1e-9 * dt)]
    if len(e) < 8:
        raise ConfigurationError(
            f"step_mode needs at least 8 samples after the step at t_step = {t_step:g} s "
            f"(within duration), got {len(e)}")
    e = (e - e.mean()) / max(float(np.ptp(e)), np.finfo(float).tiny)  # (conditioning)
    A = np.c_[e[1:-1], e[:-2], np.ones(len(e) - 2)]
    (a1, a2, _), _, rank, _ = np.linalg.lstsq(A, e[2:], rcond=None)
    if rank < 3:
        raise ConfigurationError("the response has no mode to fit after the step (it is "
                                 "constant, or a single exponential)")
    lam = np.roots([1.0, -a1, -a2])
    if np.iscomplexobj(lam) and lam[0].imag != 0.0:  # an oscillating pair
        return Mode.of(lam[0], dt)
    lam = lam.real[np.abs(lam) > 0.0]
    return Mode.of(lam[np.argmax(np.abs(lam))], dt)  # real: the slower


@dataclass(frozen=True)
class StabilityReport:
    """The verdict of :func:`analyse`.

    Attributes:
        law: "hybrid" or "impedance".
        spectral_radius: ρ per loop ("force", "motion", "null"); a loop is stable iff
            ρ < 1. The force loop's is the worst over the effective masses.
        damping_ratio: ζ of each loop's least damped mode (its margin: < 0 unstable,
            the paper's gains ring with ζ ≈ 0.09 against its wall).
        effective_mass: (min, max) of m_F over the configurations [kg] (None in free
            space).
        stiffness, damping: of the contact [N/m, N s/m]; dt [s]; delay [samples].
    """

    law: str
    spectral_radius: dict
    damping_ratio: dict
    effective_mass: tuple | None
    stiffness: float
    damping: float
    dt: float
    delay: int
    notes: tuple = field(default=())
    #: the force loop's least damped configuration: its index in the configurations
    #: judged and its effective mass [kg] (None in free space)
    limiting_configuration: int | None = None
    limiting_mass: float | None = None
    #: the time [s] along the run of each configuration judged, when they are the run's
    #: nominal path (:func:`nominal_path`), else None
    times: tuple | None = None

    @property
    def limiting_time(self) -> float | None:
        """When along the run the force loop's margin is least [s] (None unless the
        configurations were the run's nominal path)."""
        if self.times is None or self.limiting_configuration is None:
            return None
        return float(self.times[self.limiting_configuration])

    @property
    def margin(self) -> float:
        """The smallest damping ratio over the loops (negative: unstable)."""
        return min(self.damping_ratio.values())

    @property
    def stable(self) -> bool:
        """Whether every loop has ρ < 1."""
        return all(r < 1.0 for r in self.spectral_radius.values())

    @property
    def limiting(self) -> str:
        """The loop with the smallest margin."""
        return min(self.damping_ratio, key=self.damping_ratio.get)

    def __str__(self):
        lines = [f"{self.law} law, dt = {self.dt * 1e3:g} ms, delay = {self.delay} samples, "
                 f"contact {self.stiffness:g} N/m, {self.damping:g} N s/m"]
        if self.effective_mass is not None:
            lines.append(f"effective mass along E_F: {self.effective_mass[0]:.3g} to "
                         f"{self.effective_mass[1]:.3g} kg")
            if self.limiting_mass is not None:
                when = ("" if self.limiting_time is None
                        else f" at t = {self.limiting_time:.3g} s of the nominal path")
                lines.append(f"force loop least damped at m_F = {self.limiting_mass:.3g} kg"
                             f"{when}")
        for loop, r in self.spectral_radius.items():
            lines.append(f"  {loop:<7} spectral radius {r:.5f}, least damping ratio "
                         f"{self.damping_ratio[loop]:+.3f}: {'stable' if r < 1 else 'UNSTABLE'}")
        lines += list(self.notes)
        return "\n".join(lines)


#: what a law's gains provide to be judged and fitted here (kdgc.control.laws.base.Gains)
_LOOP_MODEL = ("motion_loop", "null_loop", "force_loop", "designed", "with_force_gain")


def _law_of(gains) -> str:
    """The law a gains object (or class) belongs to (its ``law`` name), which must carry
    its loop model (the methods of :data:`_LOOP_MODEL`, in the law's module)."""
    law = getattr(gains, "law", None)
    if not isinstance(law, str) or not law or not all(hasattr(gains, a) for a in _LOOP_MODEL):
        raise ConfigurationError("gains must be a kdgc.HybridGains, kdgc.ImpedanceParams or "
                                 f"kdgc.OSCGains, got {type(gains).__name__}")
    return law


def analyse(robot, gains, surface=None, stiffness: float = 0.0, damping: float = 0.0,
            dt: float = 1e-3, delay: int = 0, configurations=None,
            filter_alpha: float | None = None) -> StabilityReport:
    """The stability verdict of a law's gains on an arm against a contact.

    Args:
        robot: the arm; gains: HybridGains or ImpedanceParams (the law follows).
        surface: the constraint surface (None: free space, no force loop).
        stiffness [N/m], damping [N s/m]: the contact (a real robot's: as measured).
        dt: control period [s]; delay: force-measurement delay [samples].
        configurations: (N, nq) configurations the arm passes through [rad] (default
            its q0); the force loop is judged at the smallest and largest m_F.
        filter_alpha: the force filter's α (``LowPass.alpha``), or None.

    Raises:
        SingularConfiguration: a configuration where the tip cannot move along E_F.
    """
    law = _law_of(gains)
    dt = as_scalar(dt, "dt")
    delay = as_int(delay, "delay", minimum=0)
    K, D = as_scalar(stiffness, "stiffness"), as_scalar(damping, "damping")
    radius, zeta = {}, {}
    mass = None

    def judge(name, eig_sets):
        radius[name] = max(float(np.max(np.abs(e))) for e in eig_sets)
        zeta[name] = min(damping_ratio(e, dt) for e in eig_sets)

    limiting = None
    if surface is not None and K > 0.0:
        q = robot.q0 if configurations is None else configurations
        m = effective_mass(robot, surface, q)
        mass = (float(m.min()), float(m.max()))
        if getattr(gains, "is_scheduled", False):  # the gains differ at every mass
            masses = np.unique(m.ravel())
        else:  # fixed gains: the extremes bound the loop (docs/stability.md)
            masses = np.array(mass)
        eigs = [force_loop(law, gains, mm, K, D, dt, delay, filter_alpha) for mm in masses]
        judge("force", eigs)
        worst = float(masses[int(np.argmin([damping_ratio(e, dt) for e in eigs]))])
        rows = np.flatnonzero(np.isclose(m, worst, rtol=0.0, atol=0.0).any(axis=1))
        limiting = (int(rows[0]) if rows.size else None, worst)
    judge("motion", [motion_loop(law, gains, dt)])
    judge("null", [null_loop(law, gains, dt)])
    return StabilityReport(law, radius, zeta, mass, K, D, dt, delay,
                           limiting_configuration=None if limiting is None else limiting[0],
                           limiting_mass=None if limiting is None else limiting[1])


def analyse_controller(controller, contact, delay: int = 0, configurations=None,
                       q_start=None, duration: float | None = None, times=None):
    """:func:`analyse` for a built controller and a :class:`SpringDamperContact`, over the
    run's nominal path (:func:`nominal_path` from ``q_start``, default robot.q0, for
    ``duration`` [s], default the reference's motion) unless ``configurations`` are given
    (with their ``times`` [s] along the run, if they have them): the report then says when
    along the run the force loop's margin is least."""
    gains = getattr(controller, "law_gains", None)
    ff = controller.force_filter
    if configurations is None and controller.surface is not None:
        times, configurations = nominal_path(controller, q_start, duration)
    rep = analyse(controller.robot, gains, controller.surface,
                  getattr(contact, "stiffness", 0.0), getattr(contact, "damping", 0.0),
                  controller.dt, delay, configurations,
                  None if ff is None else ff.alpha)
    return rep if times is None else replace(rep, times=tuple(float(t) for t in times))


#: the nominal path's integration step [s] and its position correction [1/s]
PATH_STEP, PATH_GAIN = 0.02, 10.0


def nominal_path(controller, q_start=None, duration: float | None = None,
                 step: float = PATH_STEP) -> tuple[np.ndarray, np.ndarray]:
    """(times (N,) [s], configurations (N, nq) [rad]) of the run's nominal closed loop: the
    laws' design in rigid contact, where the tip follows the position reference and the
    null velocity is the null objective's, q̇ = J⁺(ṗ_d + PATH_GAIN e) + P_null g (e the
    task error, the null field g of the controller's null objective). Integrated with
    explicit Euler steps of ``step`` [s] on the joints' Lie groups from ``q_start``
    (default robot.q0) for ``duration`` [s] (default the reference's motion, at least one
    step). Unlike :func:`configurations_along` (inverse kinematics along the reference),
    it sees where the null motion takes the arm, and with it the effective mass."""
    import pinocchio as pin

    from kdgc.control.references import evaluate, evaluate_pose

    robot, spec = controller.robot, controller._spec
    q = robot.q0.copy() if q_start is None else as_array(q_start, (robot.nq,), "q_start")
    T = _span(controller.position) if duration is None else as_scalar(duration, "duration")
    steps = max(1, int(np.ceil(T / step)))
    times = np.linspace(0.0, steps * step, steps + 1)
    out = [q.copy()]
    R_hold = None
    for t in times[:-1]:
        s = robot.compute(q, np.zeros(robot.nv))
        js = spec.singularity.split(s)
        e = np.zeros(spec.m)
        if spec.pose:  # (a position-only reference holds the start orientation)
            if R_hold is None:
                R_hold = s.R.copy()
            p_d, R_d, pd_ref, _ = evaluate_pose(spec.position, float(t), R_hold)
            e[3:] = pin.log3(R_d.dot(s.R.T))
        else:
            p_d, pd_ref, _ = evaluate(spec.position, float(t), (spec.m,), "position reference")
        e[:spec.pdim] = p_d - s.p[:spec.pdim]
        g, _ = controller.null.field(s, js)
        qdot = js.J_pinv.dot(pd_ref + PATH_GAIN * e) + js.P_null.dot(g)
        q = pin.integrate(robot.model, q, qdot * step)
        out.append(q.copy())
    return times, np.array(out)


# ------------------------------------------------------------------ fitting gains
_K_F_GRID = np.geomspace(0.05, 200.0, 60)


def _best_force_gains(law, base, masses, K, D, dt, delay, margin, alpha, bandwidth,
                      m_design=None):
    """The largest force gain (≤ ``bandwidth``) whose loop keeps a damping ratio of at
    least ``margin`` at every mass, with the least damping D_v (hybrid) that gives it;
    None if none does."""
    target = np.inf if bandwidth is None else bandwidth
    for kf in _K_F_GRID[::-1]:
        if kf > target:
            continue
        # the law's candidates, in its order of preference (scheduled at m_design)
        for g in base.with_force_gain(kf, m_design):
            eigs = [force_loop(law, g, m, K, D, dt, delay, alpha) for m in masses]
            if (max(float(np.max(np.abs(e))) for e in eigs) < 1.0
                    and min(damping_ratio(e, dt) for e in eigs) >= margin):
                return g
    return None


#: the largest force gain K_F that fit picks unless asked for another (twice the paper's)
DEFAULT_FORCE_GAIN = 20.0

#: the motion loop's bandwidth ω [rad/s] fit picks by default: min(OMEGA_MAX,
#: DEFAULT_OMEGA_DT/dt); a requested one is at most MAX_OMEGA_DT/dt
OMEGA_MAX, DEFAULT_OMEGA_DT, MAX_OMEGA_DT = 50.0, 0.05, 0.15


def fit_gains(cls, robot, surface, contact, dt: float = 1e-3, delay: int = 0,
              configurations=None, margin: float = 0.1, force_bandwidth=None,
              motion_bandwidth=None, force_filter=None, reference=None, schedule=True):
    """Gains of the law of ``cls`` (:class:`~kdgc.HybridGains` or
    :class:`~kdgc.ImpedanceParams`) for this arm and contact (``cls.fit``).

    Every gain is set, none is kept from ``cls``'s defaults (the paper's values):

    * motion loop, designed as a PD at a damping ratio ζ = 0.8: K_P = ω², D_P = 2ζω =
      1.6ω with ω = ``motion_bandwidth`` [rad/s], by default min(50, 0.05/dt) (ω dt ≤
      0.05: the sampled PD's poles where the design puts them; faster than the paper's
      ω = √1000, which leaves the start-up transient of a force step, under torque
      saturation, above 1e-4 m at 0.1 s on some arms); I_P = 0, as the laws make
      r̈_P = u_P exactly on the model and a PD then leaves no steady error (an integral
      would add a third, slow pole the design does not place; add one with
      ``dataclasses.replace`` where a load is not modelled, :func:`analyse` judges it).
      At dt = 1e-3 s: ω = 50 rad/s, K_P = 2500 [1/s²], D_P = 80 [1/s], I_P = 0, not the
      paper's 1000, 50, 5. Impedance: K_P = ω² [N/m], D_P = 1.6ω [N s/m], M_P = 1 [kg].
    * null loop: K_n = min(100, 0.3/dt) [1/s] (the paper's 100 at 1 kHz), I_n = 0
      (hybrid); K_n = min(100, 0.3/dt), D_n = 1 (impedance: the rate K_n/D_n).
    * force loop (hybrid): the largest K_F = I_F (a dimensionless gain [-] and [1/s], at
      most ``force_bandwidth``, default ``DEFAULT_FORCE_GAIN`` = 20, twice the paper's
      10; picked on a grid of 60 values from 0.05 to 200, so 18.3 for 20) whose sampled
      loop is stable with its least damped mode at a damping ratio of at least
      ``margin`` at the smallest and the largest effective mass m_F along E_F over
      ``configurations``, with the least damping D_v [N s/m] that gives it (0 without a
      delay; it offsets the negative damping of a delayed measurement). Impedance: the
      target stiffness along E_F K_F = 100·k [N/m] for the largest admissible k (at most
      ``force_bandwidth``), D_F = 2√(K_F M_F) [N s/m] (critically damped) with
      M_F = 1 [kg] (the paper's 1000, 100, 5).

    In free space (``surface=None``) or against a contact without stiffness, the force
    loop is not fitted: K_F, I_F, D_v (hybrid) or K_F, D_F (impedance) keep the class's
    defaults (M_F is 1 kg as above).

    Args:
        cls: :class:`~kdgc.HybridGains` or :class:`~kdgc.ImpedanceParams`.
        robot: the arm (a :class:`kdgc.Robot`).
        surface: the constraint surface of the task (a :class:`kdgc.Surface`), or None.
        contact: the :class:`kdgc.SpringDamperContact` the force loop meets (its
            stiffness [N/m] and damping [N s/m]; for a real robot, as measured), or None
            with ``surface=None``.
        dt: control period [s] > 0.
        delay: force-measurement delay [samples] >= 0.
        configurations: (N, nq) or (nq,) configurations [rad] the force loop is judged
            at; default: along ``reference`` (:func:`configurations_along`, inverse
            kinematics from robot.q0), else robot.q0.
        margin: the least damping ratio of the force loop, in (0, 1).
        force_bandwidth: the largest force gain K_F [-] (hybrid) or k (impedance, K_F =
            100·k [N/m]) fit may pick, >= 0.05; default 20.
        motion_bandwidth: ω [rad/s] of the motion loop, in (0, 0.15/dt].
        force_filter: the controller's force-filter cutoff [Hz] in (0, 1/(2 dt)], or None.
        reference: the task's position reference (as given to the controller's
            ``position``), used for the default ``configurations``.
        schedule: the hybrid law's force gains follow the live effective mass
            (``HybridGains.m_F0`` set to the smallest m_F over the configurations: at m_F
            the step uses 1 + K_F, I_F, D_v scaled by m_F/m_F0, docs/stability.md); the
            margin is judged with the gains scheduled at the smallest and the largest m_F.
            False: fixed gains. (The other laws' gains are not scheduled.)

    Raises:
        ConfigurationError: a bad argument (named in the message), or no force gain
            keeps the margin (the message says what limits it: the contact's stiffness
            against the period and the delay).
        SingularConfiguration: a configuration where the tip cannot move along E_F (an
            infinite effective mass).
    """
    from kdgc.control.policies import LowPass

    law = _law_of(cls)
    robot = _require_robot(robot)
    dt = _number(dt, "dt", "s")
    if not dt > 0:
        raise ConfigurationError(f"dt must be > 0 [s], got {dt}")
    delay = as_int(delay, "delay", minimum=0)
    margin = _number(margin, "margin", "-")
    if not 0.0 < margin < 1.0:
        raise ConfigurationError(f"margin (a damping ratio) must be in (0, 1), got {margin}")
    surface = _check_surface(robot, surface)
    K, D = _check_contact(surface, contact)
    w_max = MAX_OMEGA_DT / dt
    if motion_bandwidth is None:
        w = min(OMEGA_MAX, DEFAULT_OMEGA_DT / dt)
    else:
        w = _number(motion_bandwidth, "motion_bandwidth", "rad/s")
        if not 0.0 < w <= w_max:
            raise ConfigurationError(
                f"motion_bandwidth must be in (0, {w_max:g}] [rad/s] (ω dt <= "
                f"{MAX_OMEGA_DT:g} at dt = {dt:g} s), got {w:g}; None picks "
                f"min({OMEGA_MAX:g}, {DEFAULT_OMEGA_DT:g}/dt)")
    if force_bandwidth is None:
        force_bandwidth = DEFAULT_FORCE_GAIN
    else:
        force_bandwidth = _number(force_bandwidth, "force_bandwidth", "-")
        if not force_bandwidth >= _K_F_GRID[0]:
            raise ConfigurationError(
                f"force_bandwidth (the largest force gain fit may pick [-]) must be >= "
                f"{_K_F_GRID[0]:g}, the smallest gain it tries, got {force_bandwidth:g}; "
                f"None picks at most {DEFAULT_FORCE_GAIN:g}")
    alpha = None if force_filter is None else LowPass(force_filter, dt, "force_filter").alpha
    if reference is not None:
        _position_of(robot, reference, 0.0)
    if configurations is not None:
        configurations = _configurations(robot, configurations)
    # the motion loop: ω², 2ζω with ζ = 0.8; the null loop: K_n = min(100, 0.3/dt)
    w_null = min(100.0, 0.3 / dt)
    base = cls.designed(w, w_null)  # (the law's module: which gains it sets, and how)
    if surface is None or K <= 0.0:
        return base
    if configurations is None:
        configurations = (robot.q0 if reference is None
                          else configurations_along(robot, reference))
    m = effective_mass(robot, surface, configurations)
    masses = (float(m.min()), float(m.max()))
    # (a law whose gains can be scheduled has the field m_F0: the hybrid law's)
    m_design = masses[0] if schedule and "m_F0" in {f.name for f in fields(cls)} else None
    g = _best_force_gains(law, base, masses, K, D, dt, delay, margin, alpha, force_bandwidth,
                          m_design)
    if g is None:
        raise ConfigurationError(
            f"no force gain up to {force_bandwidth:g} keeps a damping ratio of {margin:g} for "
            f"an effective mass of {masses[0]:.3g}-{masses[1]:.3g} kg against {K:g} N/m at "
            f"dt = {dt:g} s with a delay of {delay} samples: the contact is too stiff for this "
            "period; lower the stiffness (a compliant tool), the period or the delay, or ask "
            "for a smaller margin")
    return g


def _number(x, name: str, unit: str) -> float:
    """``x`` as a finite float, or a ConfigurationError naming ``name`` [unit]."""
    try:
        return as_scalar(x, name)
    except KdgcError as exc:
        raise ConfigurationError(f"{name} must be a finite number [{unit}], got {x!r:.60}"
                                 ) from exc


def _require_robot(robot):
    """``robot`` if it is a :class:`kdgc.Robot`, else a ConfigurationError naming it."""
    from kdgc.robot import Robot

    if isinstance(robot, Robot):
        return robot
    how = (f"load it first: kdgc.load_robot({robot!r})" if isinstance(robot, str)
           else "build one with kdgc.load_robot(name) or kdgc.Robot.from_urdf(path, ...)")
    raise ConfigurationError(f"robot must be a kdgc.Robot, got {type(robot).__name__} "
                             f"{robot!r:.60}; {how}")


def _check_surface(robot, surface):
    """``surface`` if it is None or a surface of the robot's task dimension."""
    from kdgc.surfaces import Surface

    if surface is None:
        return None
    if not isinstance(surface, Surface):
        raise ConfigurationError(
            f"surface must be the task's constraint surface (a kdgc.Surface, e.g. "
            f"kdgc.Plane) or None for free space, got {type(surface).__name__} "
            f"{surface!r:.60}")
    surface.check_dim(robot.position_dim)
    return surface


def _check_contact(surface, contact) -> tuple[float, float]:
    """(stiffness [N/m], damping [N s/m]) of the contact fit is asked to meet: a contact
    model with a ``stiffness`` and a ``damping`` (:class:`kdgc.SpringDamperContact`; read by
    name, the control layer does not import the simulation's contact models)."""
    from kdgc.surfaces import Surface

    if (not isinstance(contact, Surface) and hasattr(contact, "stiffness")
            and hasattr(contact, "damping") and not hasattr(contact, "models")):
        return as_scalar(contact.stiffness, "contact stiffness"), \
            as_scalar(contact.damping, "contact damping")
    if contact is None and surface is None:
        return 0.0, 0.0
    if contact is None:
        how = "give the contact the force loop meets"
    elif hasattr(contact, "models"):
        how = (f"it is a kdgc.Contacts of {len(contact.models)} contact models; give the "
               "one on the task's surface")
    elif isinstance(contact, Surface):
        how = (f"it is a surface ({type(contact).__name__}); give the contact model on it, "
               "kdgc.SpringDamperContact(surface, stiffness=..., damping=...)")
    else:
        how = f"got {type(contact).__name__} {contact!r:.60}"
    raise ConfigurationError(
        "contact must be a kdgc.SpringDamperContact (its stiffness [N/m] and damping "
        f"[N s/m]; a real robot's as measured){' or None in free space' if surface is None else ''}"
        f": {how}")
