"""Backend selection and the compiled step.

``backend="auto"`` (the controllers' default) and ``"numba"`` run the compiled
step of :mod:`kdgc.control._compiled` (numba is a dependency of kdgc); ``"numpy"`` runs
the numpy reference of :mod:`kdgc.control.numpy_step`, which is also the fallback where
numba cannot be imported. The compiled step is compiled once per environment
on first use (a message says so) and cached on disk by numba.
"""

from __future__ import annotations

import sys
from functools import lru_cache

from kdgc.errors import ConfigurationError

BACKENDS = ("auto", "numpy", "numba")


@lru_cache(maxsize=1)
def numba_available() -> bool:
    """Whether numba can be imported."""
    try:
        import numba  # noqa: F401
    except Exception:
        return False
    return True


def resolve_backend(backend: str) -> str:
    """"numpy" or "numba" for a backend setting.

    Raises:
        ConfigurationError: unknown name, or "numba" where numba cannot be imported.
    """
    if backend not in BACKENDS:
        raise ConfigurationError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "numba" and not numba_available():
        raise ConfigurationError("backend='numba' needs numba, which kdgc depends on but "
                                 "which cannot be imported here: pip install numba")
    if backend == "auto":
        return "numba" if numba_available() else "numpy"
    return backend


def _compile_notice():
    """A numba event listener that prints, at the first compilation it sees, that the
    step is being compiled (numba emits "numba:compile" only when it compiles, not when it
    loads a function from its disk cache)."""
    from numba.core import event

    class Notice(event.Listener):
        said = False

        def on_start(self, ev):
            if not self.said:
                self.said = True
                print("kdgc: compiling the control step (once per environment, about half a "
                      "minute; numba caches it on disk)", file=sys.stderr, flush=True)

        def on_end(self, ev):
            pass

    return event.install_listener("numba:compile", Notice())


@lru_cache(maxsize=1)
def compiled_step():
    """The compiled step function: imports numba and compiles the step, or loads it from
    numba's on-disk cache. A message says so when numba compiles it (the first time in
    an environment: about half a minute); loading it from the cache prints nothing,
    however long it takes (a second or more while other processes start too, e.g. the
    workers of a sweep)."""
    with _compile_notice():
        from kdgc.control import _compiled
    return _compiled.step


def recompile_stale() -> None:
    """Recompile the compiled step after a cached copy built from another layout."""
    step = compiled_step()
    print("kdgc: the cached compiled step is out of date; recompiling it",
          file=sys.stderr, flush=True)
    step.recompile()
