"""Validation of user input shared by all modules (never ``assert``)."""

from __future__ import annotations

import operator

import numpy as np

from kdgc.errors import ConfigurationError, KdgcError, NonFiniteError, ShapeError


def as_array(x, shape: tuple, name: str) -> np.ndarray:
    """Return ``x`` as a finite float array of exactly ``shape``.

    ``None`` entries in ``shape`` accept any size along that axis.

    Raises:
        ShapeError: wrong shape, or ``x`` is None.
        NonFiniteError: NaN or inf inside.
    """
    if x is None:  # np.asarray(None, dtype=float) would be a NaN scalar
        raise ShapeError(name, shape, None, hint=f"pass a value for '{name}'",
                         message=f"'{name}' is None, expected a number" if shape == () else None)
    if type(x) is np.ndarray and x.dtype == np.float64 and x.shape == shape:
        # fast path for well-formed arrays: x·x is finite iff every entry is
        # (unless it overflows, then check entry by entry)
        xx = x.ravel() @ x.ravel()
        if xx < np.inf or np.all(np.isfinite(x)):
            return x
        raise NonFiniteError(name, np.flatnonzero(~np.isfinite(x)).tolist())
    a = _real_array(x, shape, name)
    if a.ndim != len(shape) or any(
        s is not None and s != g for s, g in zip(shape, a.shape, strict=True)
    ):
        raise ShapeError(name, shape, a.shape, message=(
            f"'{name}' must be a single number, got an array of shape {a.shape}"
            if shape == () else None))
    if not np.all(np.isfinite(a)):
        raise NonFiniteError(name, np.flatnonzero(~np.isfinite(a)).tolist())
    return a


def _expected(shape: tuple) -> str:
    """What ``shape`` asks for, in words."""
    return "a real number" if tuple(shape) == () else f"real numbers of shape {tuple(shape)}"


def _a(word: str) -> str:
    """``word`` with its indefinite article ("a list", "an object")."""
    return ("an " if word[:1].lower() in "aeiou" else "a ") + word


def _real_array(x, shape: tuple, name: str) -> np.ndarray:
    """``x`` as a float array (any shape), or a ShapeError saying what it is instead:
    complex numbers and text are refused rather than converted (NumPy would drop the
    imaginary part, or parse the text)."""
    try:
        a = np.asarray(x)
    except (TypeError, ValueError) as exc:  # ragged nesting, ...
        raise ShapeError(
            name, shape, (type(x).__name__,),
            message=f"'{name}' is {_a(type(x).__name__)} that is not an array of numbers "
                    f"({exc}), expected {_expected(shape)}",
            hint="give real numbers, nested evenly") from exc
    kind = a.dtype.kind
    if kind == "c":
        raise ShapeError(
            name, shape, a.shape,
            message=f"'{name}' is complex (dtype {a.dtype}, shape {a.shape}), expected "
                    f"{_expected(shape)}",
            hint="pass real values (np.real(x) if the imaginary part is meant to be zero)")
    if kind in "USa":
        raise ShapeError(
            name, shape, a.shape,
            message=f"'{name}' is text ({x!r:.60}), expected {_expected(shape)}",
            hint="pass numbers, not strings")
    if kind == "O" and any(e is None for e in a.flat):
        raise ShapeError(
            name, shape, a.shape,
            message=f"'{name}' contains None (shape {a.shape}), expected {_expected(shape)}",
            hint="give a number for every entry")
    try:
        return a.astype(float, copy=False)
    except (TypeError, ValueError, OverflowError) as exc:
        what = _a(type(x).__name__) + ("" if a.ndim == 0 else f" of shape {a.shape}")
        raise ShapeError(
            name, shape, (type(x).__name__,),
            message=f"'{name}' is {what} that does not convert to real numbers ({exc}), "
                    f"expected {_expected(shape)}",
            hint="give real numbers (floats, ints or a float array)") from exc


def as_scalar(x, name: str) -> float:
    """Return ``x`` as a finite float.

    Raises:
        ShapeError: not a single real number.
        ConfigurationError: True or False (NumPy would read them as 1 and 0:
            ``tip_radius=True`` is not a radius of 1 m).
        NonFiniteError: NaN or inf.
    """
    if type(x) is float:  # fast path: a Python float is its own value
        if x - x == 0.0:  # finite (inf - inf and NaN - NaN are NaN)
            return x
        raise NonFiniteError(name, [0])
    if isinstance(x, bool | np.bool_):
        raise ConfigurationError(f"'{name}' must be a number, got {x!r} (a bool, which NumPy "
                                 "would read as 1 or 0); give the value as a number")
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


def as_number(x, name: str, what: str, positive: bool = True) -> float:
    """A finite number (> 0, or ≥ 0 with ``positive`` False), else a ConfigurationError
    naming ``name`` and saying what it is (``what``)."""
    if isinstance(x, bool | np.bool_):  # (as_scalar refuses it too, less plainly)
        raise ConfigurationError(f"'{name}' must be a number {what}, got {x!r}")
    try:
        x = as_scalar(x, name)
    except KdgcError as exc:
        raise ConfigurationError(f"'{name}' must be a finite number {what}, got {x!r}") from exc
    if positive and not x > 0.0:
        raise ConfigurationError(f"'{name}' must be > 0 {what}, got {x:g}")
    if not positive and not x >= 0.0:
        raise ConfigurationError(f"'{name}' must be >= 0 {what}, got {x:g}")
    return x
