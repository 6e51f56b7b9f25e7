"""Selection of the compiled fast path (``pip install kdgc[fast]``: numba).

``backend="auto"`` (the controllers' default) uses the compiled kernels of
:mod:`kdgc._kernels` when numba is installed and numpy otherwise (the laws of
:mod:`kdgc.laws`, run by the reference step or, without diagnostics, by the
numpy kernels of :mod:`kdgc._np_kernels`); ``"numpy"`` and ``"numba"`` force
one. The kernels are compiled on first use and cached on disk by numba.
"""

from __future__ import annotations

from functools import lru_cache

from .errors import ConfigurationError

BACKENDS = ("auto", "numpy", "numba")


@lru_cache(maxsize=1)
def numba_available() -> bool:
    """Whether numba can be imported (the kernels compile lazily)."""
    try:
        import numba  # noqa: F401
    except Exception:
        return False
    return True


def resolve_backend(backend: str) -> str:
    """"numpy" or "numba" for a backend setting.

    Raises:
        ConfigurationError: unknown name, or "numba" without numba installed.
    """
    if backend not in BACKENDS:
        raise ConfigurationError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "numba" and not numba_available():
        raise ConfigurationError("backend='numba' needs numba: pip install 'kdgc[fast]'")
    if backend == "auto":
        return "numba" if numba_available() else "numpy"
    return backend


@lru_cache(maxsize=1)
def kernels():
    """The compiled kernels (imports numba): the per-law kernels of
    :mod:`kdgc._kernels` and the whole step of :mod:`kdgc._plan_kernel`."""
    from . import _kernels, _plan_kernel

    class _K:
        pass

    ns = _K()
    for mod in (_kernels, _plan_kernel):
        for name in dir(mod):
            if not name.startswith("__"):
                setattr(ns, name, getattr(mod, name))
    return ns
