"""Sweeps: one task run over many gains, contacts, delays or frictions, on Dask.

* :func:`run` (``kdgc sweep SPEC.toml --out DIR``): the points of a spec
  (:mod:`kdgc.sweep.spec`), each one simulation, on a local Dask cluster (one worker
  process per core) or an existing one; each row stored in ``DIR/sweep.sqlite`` as it
  finishes; ``resume=True`` runs only the missing points;
* :func:`load`: the rows as a pandas DataFrame; :func:`rerun`: one point again, alone;
* :mod:`kdgc.sweep.plots`: heatmaps and stability maps (PNG).

See docs/sweeps.md.
"""

from kdgc.sweep.runner import SweepResult, rerun, run, spec_of
from kdgc.sweep.spec import Spec, SpecError
from kdgc.sweep.spec import load as load_spec
from kdgc.sweep.table import best, load
from kdgc.sweep.worker import METRICS

__all__ = ["METRICS", "Spec", "SpecError", "SweepResult", "best", "load", "load_spec",
           "rerun", "run", "spec_of"]
