"""Safety policies of the controllers: singularities, contact loss, torque
limits, force filtering. Each is a small frozen dataclass passed to a
controller; ``None`` switches a policy off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kdgc._checks import _real_array, as_scalar
from kdgc.decomposition import DampedLeastSquares
from kdgc.errors import ConfigurationError, KdgcError, ShapeError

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

    Attributes:
        threshold: contact is declared when E_Fᵀ f > threshold [N].
        approach_speed: v_app [m/s] > 0 along E_F (into the surface).
        gain: K_v [1/s] of the approach-velocity loop.
    """

    threshold: float = 1.0
    approach_speed: float = 0.05
    gain: float = 50.0

    def __post_init__(self):
        for name in ("threshold", "approach_speed", "gain"):
            x = as_scalar(getattr(self, name), name)
            if x <= 0:
                raise ConfigurationError(f"ContactLoss.{name} must be > 0, got {x}")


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

    The default, ``TangentialEstimate()``, is :data:`kdgc.control.controllers.TANGENTIAL`.

    Attributes:
        cutoff: f_c [Hz] > 0, at most the Nyquist frequency 1/(2 dt) of the controller
            (default 0.02 Hz, set by the sensor noise it passes: docs/conventions.md §2.12).
        observer: True: the observer fused with the sensor; False: the low-pass alone.

    Raises:
        ConfigurationError: a cutoff that is not a finite number > 0 [Hz], or an observer
            flag that is not True or False (the Nyquist bound is checked by the controller,
            which knows dt).
    """

    cutoff: float = 0.02
    observer: bool = True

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
    0.1 kg runs, 0.2 kg diverges within 70 ms, where the paper's loop takes 1 kg). Use it
    with an identified payload and tool, exact joint velocities, and a sensor whose noise
    matters more than that.

    Attributes:
        cutoff: f_c [Hz] > 0, at most the Nyquist frequency 1/(2 dt) of the controller
            (default 1 Hz: docs/conventions.md §2.13 has the measured trade-off).

    Raises:
        ConfigurationError: a cutoff that is not a finite number > 0 [Hz].
    """

    cutoff: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "cutoff", _cutoff(
            self.cutoff, "NormalEstimate.cutoff",
            "give NormalEstimate(cutoff=f_c) a finite cutoff frequency f_c > 0 in Hz (e.g. "
            "1.0), or pass normal=None to the controller for the paper's force loop"))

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
