"""Safety policies of the controllers: singularities, contact loss, torque
limits, force filtering. Each is a small frozen dataclass passed to a
controller; ``None`` switches a policy off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kdgc._checks import _real_array, as_scalar
from kdgc.decomposition import DampedLeastSquares, _split
from kdgc.errors import ConfigurationError, KdgcError, ShapeError, SingularConfiguration

SINGULARITY_MODES = ("raise", "damped")


@dataclass(frozen=True)
class SingularityPolicy:
    """What a controller does as J approaches rank loss.

    Attributes:
        mode: "raise" (default, for analysis): raise
            :class:`kdgc.SingularConfiguration` when σ_min/σ_max < ``threshold``;
            "damped": damped least squares blended in below ``damping.blend``
            (τ stays bounded, ``diagnostics["damped"]`` = 1 while active).
        threshold: relative σ_min/σ_max below which "raise" raises.
        damping: the :class:`kdgc.decomposition.DampedLeastSquares` of the "damped" mode.
    """

    mode: str = "raise"
    threshold: float = 1e-2
    damping: DampedLeastSquares = DampedLeastSquares(blend=0.05, max_factor=0.2)

    def __post_init__(self):
        if not isinstance(self.mode, str) or self.mode not in SINGULARITY_MODES:
            raise ConfigurationError(
                f"singularity mode must be one of {', '.join(SINGULARITY_MODES)}, "
                f"got {self.mode!r}")
        threshold = as_scalar(self.threshold, "SingularityPolicy.threshold")
        if not 0.0 < threshold < 1.0:
            raise ConfigurationError(
                f"singularity threshold must be in (0, 1) (a ratio sigma_min/sigma_max), got "
                f"{threshold}; e.g. 1e-2")
        object.__setattr__(self, "threshold", threshold)
        if not isinstance(self.damping, DampedLeastSquares):
            raise ConfigurationError(
                f"SingularityPolicy.damping must be a kdgc.DampedLeastSquares (e.g. "
                f"DampedLeastSquares(blend=0.05, "
                f"max_factor=0.2)), got {type(self.damping).__name__}")

    def split(self, s):
        """J⁺, N, P_null, J̇⁺ at the snapshot ``s`` under this policy (eqs. 1-9), a
        :class:`kdgc.JointSplit`.

        Raises:
            SingularConfiguration: σ_min/σ_max below ``threshold`` ("raise").
        """
        if self.mode == "damped":
            return _split(s.J, s.Jdot, False, 0.0, self.damping)
        try:
            return _split(s.J, s.Jdot, False, self.threshold, None)
        except SingularConfiguration as exc:
            raise self.singular(exc.sigma_min, exc.sigma_max) from exc

    def singular(self, sigma_min: float, sigma_max: float) -> SingularConfiguration:
        """The error of a step rejected at a singular configuration."""
        if self.mode == "damped":  # only J = 0 is singular when damped
            return SingularConfiguration(sigma_min, sigma_max, "J")
        return SingularConfiguration(
            sigma_min, sigma_max, "J",
            hint=f"sigma_min/sigma_max is below the controller's threshold {self.threshold:g}; "
                 "move away from the singular configuration or build the controller with "
                 "singularity='damped'")


@dataclass(frozen=True)
class ContactLoss:
    """Hybrid control when the tip loses contact (force along E_F below ``threshold``).

    While out of contact along a force-controlled direction the force loop is
    suspended there (no force command, its integrator is reset to zero: no
    wind-up) and that direction is velocity-controlled toward the surface at
    ``approach_speed``: r̈_F = K_v (v_app − ṙ_F). On re-contact (measured force
    above the threshold) the force loop resumes from a zero integral, so the
    force rises from the impact toward f_d without the overshoot a wound-up
    integrator would give. The impact force is set by the approach speed
    (≈ (D_env + √(K_env m_eff)) v_app for a spring-damper surface).

    With ``ramp`` = T > 0 the demanded force is blended in after the force loop engages
    (every force direction in contact after a period where one was not, the first
    contact included): along each force direction j,

        f_d,j ← f_0,j + w (f_d,j − f_0,j),   w = 3s² − 2s³,  s = min((t − t_c)/T, 1),

    t_c [s] the period it engaged, f_0,j [N] the largest force the loop has read along j
    since then, at least the threshold and at most f_d,j (it never asks for less than an
    impact pressed, which would pull the tip off again): the reference the force loop
    meets rises smoothly from the force it found at contact to f_d instead of stepping
    to it (a
    step excites the force loop's least damped mode: fitted gains at a damping ratio of
    0.1-0.2 overshoot by 50-70 %). While it blends the contact is lost only below half the
    threshold (the blend starts at the threshold, where a noisy force would end it at
    once). ``diagnostics["f_d"]`` and ``["f_F_d"]`` hold the blended reference. T = 0 (the
    default) leaves f_d and the test as they were.

    Attributes:
        threshold: contact is declared when E_Fᵀ f > threshold [N].
        approach_speed: v_app [m/s] > 0 along E_F (into the surface).
        gain: K_v [1/s] of the approach-velocity loop.
        ramp: T [s] >= 0, the blend of f_d after the force loop engages (0: none).
    """

    threshold: float = 1.0
    approach_speed: float = 0.05
    gain: float = 50.0
    ramp: float = 0.0

    def __post_init__(self):
        for name in ("threshold", "approach_speed", "gain"):
            x = as_scalar(getattr(self, name), name)
            if x <= 0:
                raise ConfigurationError(f"ContactLoss.{name} must be > 0, got {x}")
        x = as_scalar(self.ramp, "ramp")  # (refuses inf and nan)
        if not x >= 0:
            raise ConfigurationError(
                f"ContactLoss.ramp must be a finite number >= 0 [s] (0: no blend of the force "
                f"reference after contact), got {x}")


def loss_threshold(threshold: float, ramp: float, t: float, t_engaged: float,
                   was_in: bool) -> float:
    """The force [N] along E_F below which :class:`ContactLoss` declares the contact lost:
    its threshold, and half of it while the blend of f_d after engaging runs (``was_in``:
    engaged at the last period, t − t_c < ramp): the blend starts at the threshold, where
    the measured force's noise would otherwise end it at once. Written for numba too
    (both steps run this function)."""
    if ramp > 0.0 and was_in and t - t_engaged < ramp:
        return 0.5 * threshold
    return threshold


def blend_reference(E_F, f_loop, f_d, f0, proj, t: float, t_engaged: float,
                    threshold: float, ramp: float, was_in: bool) -> float:
    """ContactLoss.ramp's blend of the force reference, in contact along every force
    direction now; returns t_c [s], the time the loop engaged (t when it was not engaged
    at the last period, ``was_in`` False, else ``t_engaged``).

    In place: f0 (k,) [N], the largest force the loop has read along each direction of E_F
    (m, k) since engaging (``f_loop`` (m,) the force it reads; at least the threshold);
    f_d (m,) [N], along each direction j, f_0,j + w (E_F,jᵀ f_d − f_0,j) with f_0,j at most
    E_F,jᵀ f_d, w = 3s² − 2s³ and s = (t − t_c)/ramp while below 1. ``proj`` (k,) is
    scratch. Written for numba too (both steps run this function)."""
    m, k = E_F.shape
    t_c = t_engaged if was_in else t
    for j in range(k):
        s = 0.0
        for i in range(m):
            s += E_F[i, j] * f_loop[i]
        f0[j] = max(f0[j], s) if was_in else max(threshold, s)
    x = (t - t_c) / ramp
    if x < 1.0:
        w = x * x * (3.0 - 2.0 * x) if x > 0.0 else 0.0
        for j in range(k):
            s = 0.0
            for i in range(m):
                s += E_F[i, j] * f_d[i]
            start = min(f0[j], s)
            proj[j] = start + w * (s - start) - s
        for i in range(m):
            s = 0.0
            for j in range(k):
                s += E_F[i, j] * proj[j]
            f_d[i] += s
    return t_c


def torque_limits(robot, torque_limit) -> np.ndarray | None:
    """Resolve a torque-limit setting to a per-joint array [N m] or None.

    ``"urdf"`` takes the URDF effort limits; a scalar or (n,) array is used as
    given; None disables saturation.
    """
    if torque_limit is None:
        return None
    if isinstance(torque_limit, str):
        if torque_limit != "urdf":
            raise ConfigurationError(f"torque_limit must be 'urdf', an array or None, "
                                     f"got {torque_limit!r}")
        lim = robot.effort_limit
        names = robot.joint_names
        if len(names) != lim.shape[0]:  # joints of several degrees of freedom
            names = [f"v[{i}]" for i in range(lim.shape[0])]
        missing = [name for name, x in zip(names, lim, strict=True)
                   if not (np.isfinite(x) and x > 0)]
        if missing:
            raise ConfigurationError(
                f"torque_limit='urdf' but the URDF gives no (finite, positive) effort limit "
                f"for the joints {', '.join(missing)} (effort limits {lim.tolist()}): add "
                f"<limit effort=...> to those joints, or give torque_limit=[...] in N m, one "
                f"value per joint ({robot.nv} values)")
    else:
        try:
            if isinstance(torque_limit, bool | np.bool_):
                raise TypeError("a bool is not a torque limit")
            lim = _real_array(torque_limit, (robot.nv,), "torque_limit")
        except (TypeError, KdgcError) as exc:
            raise ConfigurationError(
                f"torque_limit must be 'urdf', a number or {robot.nv} numbers (one per joint) "
                f"[N m], or None; got {torque_limit!r}") from exc
        if lim.ndim == 0:
            lim = np.full(robot.nv, float(lim))
        elif lim.shape != (robot.nv,):
            raise ShapeError(
                "torque_limit", (robot.nv,), lim.shape,
                hint=f"give one limit per joint ({robot.nv} values [N m]), a single number for "
                     "all joints, 'urdf' or None")
        else:
            lim = lim.copy()
    if not np.all(np.isfinite(lim)) or np.any(lim <= 0):
        raise ConfigurationError(f"torque limits must be finite and > 0, got {lim}; give "
                                 f"positive limits [N m]")
    return lim


#: the default speed scale v_s [rad/s] of the joint-friction compensation's smoothing
FRICTION_SPEED = 0.01
#: the default cutoff f_c [Hz] of the joint friction observer's low-pass
FRICTION_CUTOFF = 100.0


@dataclass(frozen=True)
class JointFriction:
    """Compensation of the joints' Coulomb friction (docs/conventions.md §2.15): the
    controller's model of the passive joint torques becomes h + D v + τ̂_f, so the law's τ
    supplies what the joints' friction takes.

    Two ways to know τ̂_f (n,) [N m]:

    * the model (``observer=False``, the default): τ̂_f = F_c tanh(v / v_s), the friction
      of a moving joint; zero at rest, as static friction cannot be known from the state;
    * the **friction observer** (``observer=True``): τ̂_f from the joints' residual over
      the last period, the torque the rigid-body model, the joint's damping and the
      measured contact force Jᵀf do not explain,
      r_k = τ_k−1 − ½(h_k + h_k−1) − ½(M_k + M_k−1)(v_k − v_k−1)/Δt − J_kᵀ f_k,
      low-passed at ``cutoff`` and held within ±F_c per joint:
      τ̂_f,k = clip(α τ̂_f,k−1 + (1 − α) r_k, −F_c, F_c), α = exp(−2π f_c dt). It sees the
      friction that holds a joint at rest (stiction) and its sign as the joint breaks
      away, which the model cannot; F_c bounds what it may compensate, so where the arm
      is blocked it adds at most F_c per joint, a physical friction torque.

    Args:
        torque: F_c per joint (n,) [N m], one number for all joints, or "urdf" (the URDF's
            ``<dynamics friction>``, ``robot.model.friction``).
        speed: v_s [rad/s] > 0, the speed below which the model's compensation fades out
            linearly (tanh) (the model only).
        observer: estimate τ̂_f with the friction observer (True) instead of the model.
        cutoff: f_c [Hz] of the observer's low-pass, at most the Nyquist frequency
            1/(2 dt) of the controller (the observer only).

    Compensate only friction the joints have: with the model, F_c above the true friction
    acts as a negative damping F_c / v_s [N m s/rad] near rest; with the observer, F_c
    above it only allows a larger estimate. kdgc's own engine simulates no Coulomb
    friction; MuJoCo simulates the URDF's (``frictionloss``).
    """

    torque: object = "urdf"
    speed: float = FRICTION_SPEED
    observer: bool = False
    cutoff: float = FRICTION_CUTOFF

    def __post_init__(self):
        speed = _nonnegative(self.speed, "JointFriction.speed", " [rad/s]", "give v_s > 0")
        if not speed > 0:
            raise ConfigurationError(f"JointFriction.speed must be > 0 [rad/s], got {speed}")
        object.__setattr__(self, "speed", speed)
        if not isinstance(self.observer, bool | np.bool_):
            raise ConfigurationError(
                f"JointFriction.observer must be True (the friction observer) or False (the "
                f"model F_c tanh(v / v_s)), got {self.observer!r}")
        object.__setattr__(self, "observer", bool(self.observer))
        object.__setattr__(self, "cutoff", _cutoff(
            self.cutoff, "JointFriction.cutoff",
            f"give the friction observer's cutoff frequency f_c > 0 in Hz, e.g. "
            f"JointFriction(observer=True, cutoff={FRICTION_CUTOFF:g})"))
        t = self.torque
        if isinstance(t, str):
            if t != "urdf":
                raise ConfigurationError(f"JointFriction.torque must be 'urdf', a number or "
                                         f"one number per joint [N m], got {t!r}")
            return
        try:
            if isinstance(t, bool | np.bool_):
                raise TypeError("a bool is not a friction torque")
            F = np.array(_real_array(t, (None,) * np.ndim(t), "JointFriction.torque"),
                         dtype=float)
        except (TypeError, KdgcError) as exc:
            raise ConfigurationError(
                f"JointFriction.torque must be 'urdf', a number or one number per joint "
                f"[N m]; got {t!r:.60}") from exc
        if F.ndim > 1 or not np.all(np.isfinite(F)) or np.any(F < 0):
            raise ConfigurationError(f"JointFriction.torque must be finite and >= 0 [N m], a "
                                     f"number or one per joint; got {t!r:.60}")
        object.__setattr__(self, "torque", F if F.ndim else float(F))

    def torques(self, robot) -> np.ndarray:
        """F_c (n,) [N m] on ``robot``, finite and >= 0."""
        if isinstance(self.torque, str):
            F = np.asarray(robot.model.friction, dtype=float).copy()
        else:
            try:
                if isinstance(self.torque, bool | np.bool_):
                    raise TypeError("a bool is not a friction torque")
                F = _real_array(self.torque, (robot.nv,), "JointFriction.torque")
            except (TypeError, KdgcError) as exc:
                raise ConfigurationError(
                    f"JointFriction.torque must be 'urdf', a number or {robot.nv} numbers "
                    f"(one per joint) [N m]; got {self.torque!r}") from exc
            F = np.full(robot.nv, float(F)) if F.ndim == 0 else np.asarray(F, dtype=float)
            if F.shape != (robot.nv,):
                raise ShapeError("JointFriction.torque", (robot.nv,), F.shape,
                                 hint=f"give one friction torque per joint ({robot.nv} "
                                      "values [N m]), one number for all joints, or 'urdf'")
        if not np.all(np.isfinite(F)) or np.any(F < 0):
            raise ConfigurationError(f"joint friction torques must be finite and >= 0 [N m], "
                                     f"got {F}")
        return F

    def alpha(self, dt: float) -> float | None:
        """The friction observer's low-pass coefficient α = exp(−2π f_c dt) at the control
        period dt [s], or None for the model (``observer=False``).

        Raises:
            ConfigurationError: f_c above the Nyquist frequency 1/(2 dt).
        """
        if not self.observer:
            return None
        return LowPass(self.cutoff, dt, "friction observer cutoff (JointFriction.cutoff)").alpha


def joint_friction(robot, friction, dt: float) -> tuple[np.ndarray | None, float, float | None]:
    """(F_c (n,) [N m] or None, v_s [rad/s], the observer's α or None) of a controller's
    ``friction`` setting: None, "urdf" or a :class:`JointFriction`, at the control period
    dt [s]. F_c is None also where every F_c is zero."""
    if friction is None:
        return None, FRICTION_SPEED, None
    if isinstance(friction, str):
        if friction != "urdf":
            raise ConfigurationError(f"friction must be None, 'urdf' or a kdgc.JointFriction, "
                                     f"got {friction!r}")
        friction = JointFriction("urdf")
    if not isinstance(friction, JointFriction):
        raise ConfigurationError(f"friction must be None, 'urdf' or a kdgc.JointFriction, got "
                                 f"{type(friction).__name__}")
    F = friction.torques(robot)
    if not np.any(F > 0):
        return None, friction.speed, None
    return F, friction.speed, friction.alpha(dt)


class LowPass:
    """First-order low-pass filter y ← α y + (1 − α) x, α = exp(−2π f_c dt).

    Args:
        cutoff: f_c [Hz], 0 < f_c ≤ 1/(2 dt) (the Nyquist frequency of the control rate).
        dt: sample period [s].
        name: the controller argument it comes from, for the error messages.

    Raises:
        ConfigurationError: the cutoff is not a finite number in (0, 1/(2 dt)].
    """

    def __init__(self, cutoff: float, dt: float, name: str = "filter cutoff"):
        nyquist = 0.5 / dt
        how = (f"give a cutoff frequency in Hz in (0, {nyquist:g}] (the Nyquist frequency "
               f"1/(2 dt) of dt = {dt:g} s), or None to switch the filter off")
        cutoff = _cutoff(cutoff, name, how, upper=nyquist)
        self.cutoff = cutoff
        self.alpha = float(np.exp(-2.0 * np.pi * cutoff * dt))

    def step(self, y_prev: np.ndarray | None, x: np.ndarray) -> np.ndarray:
        """The next output (no state is kept here; the caller commits it)."""
        if y_prev is None:
            return x.copy()
        return self.alpha * y_prev + (1.0 - self.alpha) * x


@dataclass(frozen=True)
class TangentialEstimate:
    """The tangential force f̂_P the hybrid law feeds through (docs/conventions.md §2.12).

    ``HybridController(tangential=TangentialEstimate(...))``; ``tangential=None`` feeds the
    measured E_PE_Pᵀf through (the paper's law).

    With ``observer=True`` (the default), a model-based estimate of the force the robot
    applies, from the torque of the previous call and the motion since,

        f_obs,k = J⁺ᵀ (τ_k−1 − h̄ − M̄ (v_k − v_k−1) / Δt)   (M̄, h̄: trapezoid averages),

    predicted one period ahead, f_pr,k = 2 f_obs,k − f_obs,k−1, is fused with the
    measured force f by a complementary filter of cutoff f_c:

        f̂_P,k = E_PE_Pᵀ (f_pr,k + s_k),   s_k = E_PE_Pᵀ (α s_k−1 + (1 − α)(f_k − f_pr,k)),

    α = exp(−2π f_c dt): the sensor below f_c (the observer's bias from model errors),
    the observer above (no sensor noise). With ``observer=False``, the low-pass alone on
    the E_P components of f: f̂_P,k = E_PE_Pᵀ (α f̂_P,k−1 + (1 − α) f_k).

    **The estimate stays physical.** A tangential contact force is friction, so f̂_P is
    kept inside the friction cone of the measured normal force f_n = ‖E_Fᵀf‖ [N] (after
    the force filter): its force rows ‖f̂_P[:d]‖ ≤ μ_max f_n [N] and, on the "pose" task,
    its moment rows ‖f̂_P[d:]‖ ≤ μ_max r f_n [N m] (friction over a contact patch of radius
    at most r); a larger estimate is scaled back onto the cone. Without it an arm that
    cannot move (brakes, drives off, an obstacle the model does not know) runs away: the
    observer reads the blocking torque as a tangential force and the law feeds it through
    (a loop of gain one). The observer's stuck-arm detector (docs/conventions.md §2.14)
    switches both estimates to the sensor while the arm does not move as commanded.

    The default, ``TangentialEstimate()``, is :data:`kdgc.control.controllers.TANGENTIAL`.

    Attributes:
        cutoff: f_c [Hz] > 0, at most the Nyquist frequency 1/(2 dt) of the controller
            (default 0.02 Hz, set by the sensor noise it passes: docs/conventions.md §2.12).
        observer: True: the observer fused with the sensor; False: the low-pass alone.
        mu_max: μ_max ≥ 0, the largest friction coefficient the estimate may show
            (default 1.0, above the dry friction of the usual tool/material pairs,
            μ ≈ 0.1-0.8); 0 feeds no tangential force through.
        radius: r [m] ≥ 0, the radius of the contact patch that bounds the moment rows
            of the "pose" task (default 0.05 m; unused by the other tasks).

    Raises:
        ConfigurationError: a cutoff that is not a finite number > 0 [Hz], an observer
            flag that is not True or False, or a μ_max or radius that is not a finite
            number ≥ 0 (the Nyquist bound is checked by the controller, which knows dt).
    """

    cutoff: float = 0.02
    observer: bool = True
    mu_max: float = 1.0
    radius: float = 0.05

    def __post_init__(self):
        object.__setattr__(self, "cutoff", _cutoff(
            self.cutoff, "TangentialEstimate.cutoff",
            "give TangentialEstimate(cutoff=f_c) a finite cutoff frequency f_c > 0 in Hz "
            "(e.g. 0.02 with the observer, 5.0 for the low-pass alone), or pass "
            "tangential=None to the controller for the paper's unfiltered feed-through"))
        if not isinstance(self.observer, bool | np.bool_):
            raise ConfigurationError(
                f"TangentialEstimate.observer must be True (the model-based observer fused "
                f"with the sensor) or False (the low-pass on the sensor alone), got "
                f"{self.observer!r}")
        object.__setattr__(self, "observer", bool(self.observer))
        object.__setattr__(self, "mu_max", _nonnegative(
            self.mu_max, "TangentialEstimate.mu_max", "",
            "give the largest friction coefficient the tangential estimate may show, e.g. "
            "TangentialEstimate(mu_max=1.0)"))
        object.__setattr__(self, "radius", _nonnegative(
            self.radius, "TangentialEstimate.radius", " [m]",
            "give the radius of the contact patch that bounds the estimate's moments on the "
            "'pose' task, e.g. TangentialEstimate(radius=0.05)"))

    def alpha(self, dt: float) -> float:
        """The low-pass coefficient α = exp(−2π f_c dt) at the control period dt [s].

        Raises:
            ConfigurationError: f_c above the Nyquist frequency 1/(2 dt).
        """
        return LowPass(self.cutoff, dt, "tangential cutoff (TangentialEstimate.cutoff)").alpha


@dataclass(frozen=True)
class NormalEstimate:
    """The normal force f̂_F the hybrid law's force loop reads (docs/conventions.md §2.13).

    ``HybridController(normal=NormalEstimate(...))``; ``normal=None`` (the default) is the
    paper's force loop, which reads the measured force: u_F = f_d + K_F(f_d − f) + I_F z_F
    passes a sensor's noise into the force the robot applies almost one to one
    (K_F/(1 + K_F)). With an estimate the loop reads, along E_F,

        f̂_F,k = E_FE_Fᵀ (f_pr,k + s_k),   s_k = E_FE_Fᵀ (α s_k−1 + (1 − α)(f_k − f_pr,k)),

    the tangential estimate's observer f_pr (:class:`TangentialEstimate`: the force the
    robot applied, from the model, predicted half a period ahead) fused with the sensor f
    below the cutoff f_c, α = exp(−2π f_c dt): the sensor's low frequencies (bias-free, so
    the force at rest is the sensor's), the observer's high frequencies (no sensor
    noise). The force integral, the contact-loss test and ``diagnostics["f_F"]`` read f̂_F
    too; the first call after construction or ``reset()`` and calls not one period apart
    read the sensor.

    **It needs a good model.** The observer's error enters the force loop with the gain
    K_F: an unmodelled mass δm at the tip makes f_obs wrong by δm·(tip acceleration), which
    K_F turns into a negative mass K_F·δm along E_F; the loop is lost once that exceeds the
    arm's own effective mass there (the Panda table, K_F = 10, Λ_F = 4.0 kg: an unmodelled
    0.1 kg runs, 0.2 kg diverged within 70 ms before the band below and now spoils the
    force, 0.63 N RMS, where the paper's loop takes 1 kg at 0.05 N). Use it
    with an identified payload and tool, exact joint velocities, and a sensor whose noise
    matters more than that.

    **The estimate stays physical**: along each force direction it is kept within ± ``band``
    [N] of the measured force, |E_Fᵀ(f̂_F − f)| ≤ band: the observer may remove the sensor's
    noise, not contradict the sensor. (Without the bound an arm that cannot move turns the
    loop's own command into its feedback, f̂_F,k+1 ≈ 2u_F,k − u_F,k−1, a loop of gain
    −2K_F that reaches NaN within a second.) The stuck-arm detector (docs/conventions.md
    §2.14) switches the estimate to the sensor while the arm does not move as commanded.

    Attributes:
        cutoff: f_c [Hz] > 0, at most the Nyquist frequency 1/(2 dt) of the controller
            (default 1 Hz: docs/conventions.md §2.13 has the measured trade-off).
        band: the largest deviation from the measured force [N] > 0 (default 5 N, ten
            times the 0.5 N sensor noise of §2.13).

    Raises:
        ConfigurationError: a cutoff that is not a finite number > 0 [Hz], or a band that
            is not a finite number > 0 [N].
    """

    cutoff: float = 1.0
    band: float = 5.0

    def __post_init__(self):
        object.__setattr__(self, "cutoff", _cutoff(
            self.cutoff, "NormalEstimate.cutoff",
            "give NormalEstimate(cutoff=f_c) a finite cutoff frequency f_c > 0 in Hz (e.g. "
            "1.0), or pass normal=None to the controller for the paper's force loop"))
        band = _nonnegative(self.band, "NormalEstimate.band", " [N]",
                            "give the largest deviation of the estimate from the measured "
                            "force in N, e.g. NormalEstimate(band=5.0)")
        if not band > 0.0:
            raise ConfigurationError(f"NormalEstimate.band must be > 0 [N], got {band:g}; give "
                                     "the largest deviation of the estimate from the measured "
                                     "force in N, e.g. NormalEstimate(band=5.0)")
        object.__setattr__(self, "band", band)

    def alpha(self, dt: float) -> float:
        """The fusion coefficient α = exp(−2π f_c dt) at the control period dt [s].

        Raises:
            ConfigurationError: f_c above the Nyquist frequency 1/(2 dt).
        """
        return LowPass(self.cutoff, dt, "normal cutoff (NormalEstimate.cutoff)").alpha


def _cutoff(cutoff, name: str, how: str, upper: float | None = None) -> float:
    """A cutoff frequency f_c [Hz]: a finite number > 0, at most ``upper`` when given (else
    a ConfigurationError naming ``name`` and saying ``how`` to fix it)."""
    if isinstance(cutoff, bool | np.bool_):
        raise ConfigurationError(f"{name} must be a number [Hz], got {cutoff!r}; {how}")
    try:
        cutoff = as_scalar(cutoff, name)
    except KdgcError as exc:
        raise ConfigurationError(f"{name} must be a finite number [Hz], got {cutoff!r}; "
                                 f"{how}") from exc
    if upper is not None and not 0.0 < cutoff <= upper:
        raise ConfigurationError(f"{name} must be in (0, {upper:g}] [Hz], got {cutoff:g};"
                                 f" {how}")
    if not cutoff > 0.0:
        raise ConfigurationError(f"{name} must be > 0 [Hz], got {cutoff:g}; {how}")
    return cutoff


def _nonnegative(x, name: str, unit: str, how: str) -> float:
    """A finite number ≥ 0 (else a ConfigurationError naming ``name`` and saying ``how`` to
    fix it)."""
    if isinstance(x, bool | np.bool_):
        raise ConfigurationError(f"{name} must be a number{unit}, got {x!r}; {how}")
    try:
        x = as_scalar(x, name)
    except KdgcError as exc:
        raise ConfigurationError(f"{name} must be a finite number{unit}, got {x!r}; "
                                 f"{how}") from exc
    if not x >= 0.0:
        raise ConfigurationError(f"{name} must be >= 0{unit}, got {x:g}; {how}")
    return x


#: the stuck-arm detector of the force observer (docs/conventions.md §2.14): the arm is
#: stuck when, at every observer step for STUCK_TIME [s] in a row, the force the observer
#: sees exceeds the measured one by more than STUCK_FORCE [N; N m], ‖f_obs − f‖ >
#: STUCK_FORCE. f_obs − f = J⁺ᵀM̄(q̈_c − q̈) + (f_c − f) when the model is right: the commanded
#: acceleration not realised, and the commanded force the sensor does not see, which is
#: what an arm that cannot move shows (brakes on, drives off, a joint or the tool blocked
#: by something the model does not know). While stuck both force estimates read the sensor
#: (the paper's law) and ``diagnostics["stuck"]`` is 1; the first time, a KdgcWarning.
STUCK_FORCE = 20.0
STUCK_TIME = 0.02


#: the force loop's ringing monitor (docs/stability.md, "Watching the force loop run"): per
#: force direction in contact, the power of the force error's increment δ_k = ε_k − ε_k−1
#: (ε = E_Fᵀ(f_d − f) [N]) averaged over a short and a long time constant [s]. It fires when
#: either of two things lasts:
#:
#: * growth: a growing oscillation keeps the short average above RING_RATIO times the long
#:   one (a growth rate σ above growth_rate(RING_RATIO) = 1.25 1/s), for RING_TIME [s] in a
#:   row with the short average's RMS above RING_FLOOR [N per period];
#: * bounce: the short average's RMS exceeds RING_BOUNCE times the RMS of the demanded force
#:   E_Fᵀf_d over the same time constant (RING_FORCE_MIN [N] where that is smaller), for
#:   RING_BOUNCE_TIME [s] in a row. A force oscillating about f_d with an amplitude A
#:   changes by at most 2A per period, so this takes A > RING_BOUNCE/2 f_d = 1.5 f_d: the
#:   force would have to go below zero, which a contact that cannot pull does not do; the
#:   tip bounces off the surface.
#:
#: The constants are set on the stability grid's runs (benchmarks/stability_grid.py
#: --signals, docs/stability.md has the numbers)
RING_FAST, RING_SLOW = 0.05, 0.5
RING_RATIO = 2.0
RING_FLOOR = 0.05
RING_TIME = 0.1
RING_BOUNCE = 3.0
RING_FORCE_MIN = 1.0
RING_BOUNCE_TIME = 0.005
#: the count of errors in contact the monitor keeps is capped here (a float in its state)
RING_COUNT_CAP = 1e9


def growth_rate(ratio: float, fast: float = RING_FAST, slow: float = RING_SLOW) -> float:
    """The growth rate σ [1/s] of a mode whose power the two averages see at ``ratio``
    (short over long): e^{2σt} averaged over τ is e^{2σt}/(1 + 2στ), so
    ratio = (1 + 2σ τ_slow)/(1 + 2σ τ_fast). Positive: growing (the run will diverge),
    negative: decaying, down to −1/(2 τ_slow) (a faster decay reads as that: the long
    average then holds the past); at most 1e3 where the ratio leaves the range it can
    give. Written for numba too (the compiled step runs this function)."""
    denom = 2.0 * (slow - ratio * fast)
    if denom <= 0.0:
        return 1e3
    return max(min((ratio - 1.0) / denom, 1e3), -1e3)
