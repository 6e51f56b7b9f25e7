"""Validation of user input shared by all modules (never ``assert``)."""

from __future__ import annotations

import operator

import numpy as np

from .errors import ConfigurationError, NonFiniteError, ShapeError


def as_array(x, shape: tuple, name: str) -> np.ndarray:
    """Return ``x`` as a finite float array of exactly ``shape``.

    ``None`` entries in ``shape`` accept any size along that axis.

    Raises:
        ShapeError: wrong shape, or ``x`` is None.
        NonFiniteError: NaN or inf inside.
    """
    if x is None:  # np.asarray(None, dtype=float) would be a NaN scalar
        raise ShapeError(name, shape, None, hint=f"pass a value for '{name}'")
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


def as_int(x, name: str, minimum: int | None = None) -> int:
    """Return ``x`` as an int; integral floats (2.0) are accepted, 2.5 or True are not.

    Raises:
        ConfigurationError: not an integer, or below ``minimum``.
    """
    ok = not isinstance(x, bool | np.bool_)
    if ok:
        try:
            i = operator.index(x)
        except TypeError:
            ok = isinstance(x, float | np.floating) and float(x).is_integer()
            i = int(x) if ok else 0
    if not ok:
        raise ConfigurationError(
            f"{name} must be an integer{'' if minimum is None else f' >= {minimum}'}, "
            f"got {x!r}")
    if minimum is not None and i < minimum:
        raise ConfigurationError(f"{name} must be an integer >= {minimum}, got {i}")
    return int(i)
