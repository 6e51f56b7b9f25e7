"""Statistics over a run's samples, shared by the health report and the experiments'
metrics: a time window, and the largest, RMS and per-joint peak values (nan where a
window holds no sample, so an empty run never reads as a good one)."""

from __future__ import annotations

import numpy as np


def window_mask(t: np.ndarray, lo: float, hi: float = np.inf) -> np.ndarray:
    """Samples with lo ≤ t ≤ hi [s] (inclusive, to 1e-12 s)."""
    return (t >= lo - 1e-12) & (t <= hi + 1e-12)


def rms_or_nan(x: np.ndarray) -> float:
    """RMS of the samples, nan when there are none."""
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


def max_or_nan(x: np.ndarray) -> float:
    """Largest sample, nan when there are none."""
    return float(x.max()) if x.size else float("nan")


def peak_abs(tau: np.ndarray) -> np.ndarray:
    """Per-joint peak |τ| (n,) of samples (T, n), nan where there is no sample."""
    return np.abs(tau).max(axis=0) if len(tau) else np.full(tau.shape[1], np.nan)
