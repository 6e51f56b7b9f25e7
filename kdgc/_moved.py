"""Names kept working for one release after they moved or were renamed (0.2.0).

* modules: ``kdgc.stability`` is now ``kdgc.control.stability`` and so on
  (:data:`MODULES`); importing an old path gives the new module with a
  ``DeprecationWarning``;
* top-level names: ``kdgc.Damping``, ``kdgc.Constant`` and ``kdgc.Stack`` are
  :class:`~kdgc.DampedLeastSquares`, :class:`~kdgc.ConstantReference` and
  :class:`~kdgc.StackedReference` (:data:`NAMES`).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

#: old module path -> new module path
MODULES = {
    "kdgc.model": "kdgc.dynamics",
    "kdgc.controllers": "kdgc.control.controllers",
    "kdgc.gains": "kdgc.control.gains",
    "kdgc.policies": "kdgc.control.policies",
    "kdgc.references": "kdgc.control.references",
    "kdgc.null_space": "kdgc.control.null_objectives",
    "kdgc.laws": "kdgc.control.laws",
    "kdgc.step": "kdgc.control.step",
    "kdgc.numpy_step": "kdgc.control.numpy_step",
    "kdgc.fast": "kdgc.control.backend",
    "kdgc.diagnostics": "kdgc.control.diagnostics",
    "kdgc.stability": "kdgc.control.stability",
    "kdgc.result": "kdgc.simulation.result",
    "kdgc.report": "kdgc.simulation.report",
    "kdgc.preflight": "kdgc.simulation.preflight",
    "kdgc.contact": "kdgc.simulation.contact",
    "kdgc.sensing": "kdgc.simulation.sensing",
    "kdgc.plant": "kdgc.simulation.engines.kdgc_engine",
    "kdgc.engines": "kdgc.simulation.engines",
    "kdgc.engines.mujoco_model": "kdgc.simulation.engines.mujoco_model",
    "kdgc.engines.mujoco_plant": "kdgc.simulation.engines.mujoco_plant",
    "kdgc.engines.mujoco_contact": "kdgc.simulation.engines.mujoco_contact",
}

#: old top-level name -> (module, new name)
NAMES = {
    "Damping": ("kdgc.decomposition", "DampedLeastSquares"),
    "Constant": ("kdgc.control.references", "ConstantReference"),
    "Stack": ("kdgc.control.references", "StackedReference"),
}


def _warn(old: str, new: str) -> None:
    warnings.warn(f"{old} is now {new}; the old name goes away in the next release",
                  DeprecationWarning, stacklevel=3)


def name(old: str):
    """The object an old top-level name stands for (with a DeprecationWarning)."""
    module, new = NAMES[old]
    _warn(f"kdgc.{old}", f"kdgc.{new}")
    return getattr(importlib.import_module(module), new)


class _Loader(importlib.abc.Loader):
    def __init__(self, new: str):
        self.new = new

    def create_module(self, spec):
        return importlib.import_module(self.new)

    def exec_module(self, module):
        pass


class _Finder(importlib.abc.MetaPathFinder):
    """Resolves an old module path to the module now at its new path."""

    def find_spec(self, fullname, path=None, target=None):
        new = MODULES.get(fullname)
        if new is None:
            return None
        _warn(fullname, new)
        return importlib.util.spec_from_loader(fullname, _Loader(new))


def install() -> None:
    """Put the finder on ``sys.meta_path`` once."""
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.append(_Finder())
