"""The Dask worker plugin of a sweep (imported only when a sweep runs on Dask)."""

from __future__ import annotations

from distributed import WorkerPlugin


class WarmUp(WorkerPlugin):
    """Warm a worker up once for a task (:func:`kdgc.sweep.worker.warm`): on every worker
    of the cluster when registered, and on every worker that joins later. With
    ``ignore_sigint`` (the workers of a local cluster) the worker ignores SIGINT: a
    Ctrl-C in the terminal reaches the whole process group, and the client stops the
    sweep and closes the cluster itself (no worker tracebacks)."""

    name = "kdgc-sweep-warm"

    def __init__(self, task_ref: str, settings: dict, paths=(), ignore_sigint=False):
        self.task_ref = task_ref
        self.settings = dict(settings)
        self.paths = list(paths)
        self.ignore_sigint = ignore_sigint

    def setup(self, worker):
        if self.ignore_sigint:  # (a local cluster: Ctrl-C is the client's to handle)
            import signal
            import threading

            if threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGINT, signal.SIG_IGN)
        from kdgc.sweep.tasks import _add_paths
        from kdgc.sweep.worker import warm

        _add_paths(self.paths)
        warm(self.task_ref, self.settings, self.paths)
