"""Force-measurement models for the simulator.

A sensor is a callable (t, f_true) ↦ f_measured applied by
:func:`kdgc.simulate` to the contact force before the controller sees it
(both in the controller's convention: the force the robot applies, task
coordinates [N; N m]).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from kdgc._checks import _real_array, as_array, as_int, as_scalar
from kdgc.errors import ConfigurationError, ShapeError


class ForceSensor:
    """Additive Gaussian noise, a constant bias and a delay of whole samples.

    f_meas(t_k) = f_true(t_{k−d}) + bias + w_k, w_k ~ N(0, σ² I), with d =
    ``delay_steps`` (the first d samples repeat the first value).

    Args:
        noise_std: σ [N] ≥ 0.
        bias: constant offset [N], scalar or per coordinate.
        delay_steps: d ≥ 0 control samples.
        seed: seed of the noise generator, an integer >= 0 (the run is reproducible),
            or None for a fresh random one.
    """

    def __init__(self, noise_std: float = 0.0, bias=0.0, delay_steps: int = 0, seed: int = 0):
        self.noise_std = as_scalar(noise_std, "noise_std")
        if self.noise_std < 0:
            raise ConfigurationError("noise_std must be >= 0 [N]")
        try:
            self.bias = np.array(_real_array(bias, ("k",), "bias"), dtype=float)
        except ShapeError as exc:  # None, text, complex, ragged, ...
            raise ConfigurationError(
                f"bias must be a number or one number per force coordinate [N], got {bias!r}"
                f" ({exc})") from exc
        if self.bias.ndim > 1:
            raise ConfigurationError(
                f"bias must be a number or a 1-D array (one value per force coordinate) [N], "
                f"got shape {self.bias.shape}")
        if not np.all(np.isfinite(self.bias)):
            raise ConfigurationError(f"bias must be finite, got {self.bias.tolist()}")
        self.delay_steps = as_int(delay_steps, "delay_steps", minimum=0)
        if seed is not None and not isinstance(seed, np.random.SeedSequence):
            seed = as_int(seed, "ForceSensor seed (or None for a fresh random one)", minimum=0)
        self.seed = seed
        self.reset()

    def reset(self) -> None:
        """Restart the noise sequence and empty the delay line."""
        self.rng = np.random.default_rng(self.seed)
        self.buffer: deque = deque()

    def __call__(self, t: float, f: np.ndarray) -> np.ndarray:
        """The measured force at the control instant t.

        Args:
            t: time [s] (unused: one call per control sample is assumed).
            f: true force (k,) [N] (and [N m] for moments), in the controller's
                convention (the force the robot applies).

        Returns:
            f_meas (k,) [N]: the force ``delay_steps`` calls ago plus bias and noise.

        Raises:
            ShapeError: ``f`` is not 1-D, or the per-coordinate bias has another length.
            NonFiniteError: ``f`` contains NaN or inf.
        """
        as_scalar(t, "t")
        f = as_array(f, (None,), "f").copy()
        if self.bias.ndim == 1 and self.bias.shape != f.shape:
            raise ShapeError(
                "bias", f.shape, self.bias.shape,
                hint=f"the force has {f.shape[0]} coordinates: give the ForceSensor a scalar "
                     f"bias or one value per coordinate")
        self.buffer.append(f)
        while len(self.buffer) > self.delay_steps + 1:
            self.buffer.popleft()
        delayed = self.buffer[0]
        noise = self.rng.normal(0.0, self.noise_std, size=delayed.shape) if self.noise_std else 0.0
        return delayed + self.bias + noise

    def __repr__(self):
        return (f"ForceSensor(noise_std={self.noise_std}, bias={self.bias.tolist()}, "
                f"delay_steps={self.delay_steps})")
