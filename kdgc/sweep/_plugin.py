"""The Dask worker plugin of a sweep (imported only when a sweep runs on Dask)."""

from __future__ import annotations

from distributed import WorkerPlugin


class WarmUp(WorkerPlugin):
    """Warm a worker up once for a task (:func:`kdgc.sweep.worker.warm`): on every worker
    of the cluster when registered, and on every worker that joins later."""

    name = "kdgc-sweep-warm"

    def __init__(self, task_ref: str, settings: dict, paths=()):
        self.task_ref = task_ref
        self.settings = dict(settings)
        self.paths = list(paths)

    def setup(self, worker):
        from .tasks import _add_paths
        from .worker import warm

        _add_paths(self.paths)
        warm(self.task_ref, self.settings, self.paths)
