"""Force-measurement models for the simulator.

A sensor is a callable (t, f_true) ↦ f_measured applied by
:func:`kdgc.simulate` to the contact force before the controller sees it
(both in the controller's convention: the force the robot applies, task
coordinates [N; N m]).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from ._checks import as_scalar
from .errors import ConfigurationError


class ForceSensor:
    """Additive Gaussian noise, a constant bias and a delay of whole samples.

    f_meas(t_k) = f_true(t_{k−d}) + bias + w_k, w_k ~ N(0, σ² I), with d =
    ``delay_steps`` (the first d samples repeat the first value).

    Args:
        noise_std: σ [N] ≥ 0.
        bias: constant offset [N], scalar or per coordinate.
        delay_steps: d ≥ 0 control samples.
        seed: seed of the noise generator (the run is reproducible).
    """

    def __init__(self, noise_std: float = 0.0, bias=0.0, delay_steps: int = 0, seed: int = 0):
        self.noise_std = as_scalar(noise_std, "noise_std")
        if self.noise_std < 0:
            raise ConfigurationError("noise_std must be >= 0 [N]")
        self.bias = np.asarray(bias, dtype=float)
        if not np.all(np.isfinite(self.bias)):
            raise ConfigurationError("bias must be finite")
        self.delay_steps = int(delay_steps)
        if self.delay_steps < 0:
            raise ConfigurationError("delay_steps must be >= 0")
        self.seed = seed
        self.reset()

    def reset(self) -> None:
        """Restart the noise sequence and empty the delay line."""
        self.rng = np.random.default_rng(self.seed)
        self.buffer: deque = deque()

    def __call__(self, t: float, f: np.ndarray) -> np.ndarray:
        self.buffer.append(np.array(f, dtype=float))
        while len(self.buffer) > self.delay_steps + 1:
            self.buffer.popleft()
        delayed = self.buffer[0]
        noise = self.rng.normal(0.0, self.noise_std, size=delayed.shape) if self.noise_std else 0.0
        return delayed + self.bias + noise

    def __repr__(self):
        return (f"ForceSensor(noise_std={self.noise_std}, bias={self.bias.tolist()}, "
                f"delay_steps={self.delay_steps})")
