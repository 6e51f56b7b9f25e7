"""Validation of user input shared by all modules (never ``assert``)."""

from __future__ import annotations

import numpy as np

from .errors import NonFiniteError, ShapeError


def as_array(x, shape: tuple, name: str) -> np.ndarray:
    """Return ``x`` as a finite float array of exactly ``shape``.

    ``None`` entries in ``shape`` accept any size along that axis.

    Raises:
        ShapeError: wrong shape.
        NonFiniteError: NaN or inf inside.
    """
    if type(x) is np.ndarray and x.dtype == np.float64 and x.shape == shape:
        # fast path for well-formed arrays: x·x is finite iff every entry is
        # (unless it overflows, then check entry by entry)
        xx = x.ravel() @ x.ravel()
        if xx < np.inf or np.all(np.isfinite(x)):
            return x
        raise NonFiniteError(name, np.flatnonzero(~np.isfinite(x)).tolist())
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ShapeError(name, shape, (type(x).__name__,)) from exc
    if a.ndim != len(shape) or any(
        s is not None and s != g for s, g in zip(shape, a.shape, strict=True)
    ):
        raise ShapeError(name, shape, a.shape)
    if not np.all(np.isfinite(a)):
        raise NonFiniteError(name, np.flatnonzero(~np.isfinite(a)).tolist())
    return a


def as_scalar(x, name: str) -> float:
    """Return ``x`` as a finite float."""
    return float(as_array(x, (), name))
