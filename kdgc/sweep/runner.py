"""Running a sweep: the points of a spec on Dask (a local cluster by default, or an
existing one), every row stored as it finishes, resumable (docs/sweeps.md)."""

from __future__ import annotations

import asyncio
import json
import logging
import os
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kdgc.errors import ConfigurationError
from kdgc.sweep import spec as S
from kdgc.sweep.store import FILENAME, Store
from kdgc.sweep.table import load, write_tables
from kdgc.sweep.worker import evaluate_point


@dataclass
class SweepResult:
    """What :func:`run` did.

    Attributes:
        out: the sweep folder; points: number of points of the spec.
        stored_before: rows already in the store when the run started (resume).
        ran: points run (and stored) by this call.
        failed: index -> message of points the cluster could not run (a worker lost
            too often, a cancelled task): not stored, run again by ``resume=True``.
        wall_time: the whole call [s]; startup_time: until the workers were ready [s];
            compute_time: from the first point submitted to the last row stored [s].
        workers: number of worker threads the points ran on (0: serial, in-process).
        figures: the pictures written; table: :func:`load` of the folder.
    """

    out: Path
    points: int
    stored_before: int
    ran: int
    failed: dict
    wall_time: float
    startup_time: float
    compute_time: float
    workers: int
    figures: list = field(default_factory=list)
    table: object = None

    @property
    def complete(self) -> bool:
        return self.stored_before + self.ran == self.points


def _spec_text(spec) -> str | None:
    if isinstance(spec, str | os.PathLike) and Path(spec).is_file():
        return Path(spec).read_text()
    if isinstance(spec, str) and "\n" in spec:
        return spec
    return None


def _differences(a: dict, b: dict) -> list:
    out = []
    for k in sorted(set(a) | set(b)):
        if a.get(k) != b.get(k):
            out.append(f"{k}: {json.dumps(a.get(k), default=str)} in the folder, "
                       f"{json.dumps(b.get(k), default=str)} in this spec")
    return out


def _check_stored(spec: S.Spec, out, resume: bool, store: Store, stored) -> None:
    """Refuse a folder holding a sweep without ``resume``, or another spec's. A store of
    the same spec without any row (a start that failed) counts as new."""
    if stored is None:
        return
    mine = json.loads(json.dumps(spec.identity(), default=str))
    theirs = json.loads(json.dumps(stored, default=str))
    n_rows, n_points = store.count(), store.meta().get("points")
    if mine == theirs and n_rows == 0:
        return
    if not resume:
        raise ConfigurationError(
            f"'{out}' already holds a sweep ({n_rows} of {n_points} rows "
            f"stored); pass --resume (resume=True) to continue it, running only the missing "
            f"points, or choose another --out folder")
    if mine != theirs:
        diff = _differences(theirs, mine)
        raise ConfigurationError(
            f"cannot resume in '{out}': it holds a different sweep ({n_rows} rows stored), "
            f"whose spec differs from this one in {'; '.join(diff)}; resuming would mix the "
            f"rows of two sweeps: run this spec with another --out folder, or resume with "
            f"the folder's own spec (its TOML is stored in {store.path.name})")


def check_out(spec: S.Spec, out, resume: bool) -> set:
    """The checks of :func:`open_store`, without creating anything (run before the
    cluster starts, so that a refused folder costs no cluster start), and the refusal of
    a non-empty folder that holds no sweep. Returns the indices stored."""
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise ConfigurationError(f"'{out}' is a file, not a folder; give --out a folder "
                                 f"(it is created when missing)")
    if not (path / FILENAME).is_file():
        # a folder of the user's own files: the sweep's tables and pictures would replace
        # theirs (results.csv, best.md, ...)
        others = sorted(p.name for p in path.iterdir()) if path.is_dir() else []
        if others:
            shown = ", ".join(others[:5]) + (f" and {len(others) - 5} more"
                                             if len(others) > 5 else "")
            raise ConfigurationError(
                f"'{out}' is not empty ({shown}) and holds no sweep (no {FILENAME}): a sweep "
                f"writes its store, results.csv, best.csv, best.md and pictures into its "
                f"folder and would overwrite files of the same names; give --out a new or "
                f"empty folder")
        return set()
    with Store(out, create=False) as store:
        _check_stored(spec, out, resume, store, store.spec_identity())
        return store.done()


def open_store(spec: S.Spec, out, resume: bool, text: str | None) -> Store:
    """The store of ``out`` for ``spec``: a new one, or (``resume``) the one of the same
    spec, whose stored TOML (the [plots] and [best] options) is updated to ``text``.
    Refuses a folder holding a sweep without ``resume``, or another spec's. The spec is
    written atomically (:meth:`Store.claim`): two clients starting in the same fresh
    folder cannot mix two specs."""
    store = Store(out)
    try:
        stored = store.claim(spec, text)
        if stored is not None:
            _check_stored(spec, out, resume, store, stored)
            store.set_options(spec, text)
    except BaseException:
        store.close()
        raise
    return store


def spec_of(out) -> S.Spec:
    """The spec stored in a sweep folder."""
    with Store(out, create=False) as store:
        meta = store.meta()
    ident = json.loads(meta["spec"])
    data = {k: ident[k] for k in ("task", "seed", "engine") if ident.get(k) is not None}
    # (the limit is not part of the identity: the stored sweep's own count passes it)
    data["max_points"] = max(S.MAX_POINTS, int(meta.get("points") or 0))
    if ident.get("duration") is not None:
        data["duration"] = ident["duration"]
    data["fixed"] = ident.get("fixed", {})
    data["grid"] = dict(ident.get("grid", []))
    if ident.get("random"):
        data["random"] = {"samples": ident["samples"], "seed": ident["random_seed"],
                          **dict(ident["random"])}
    spec = S.parse(data, source=meta.get("source") or None)
    if spec.hash != meta.get("hash"):
        raise ConfigurationError(f"the spec stored in '{out}' does not read back as it was "
                                 f"written (hash {spec.hash} != {meta.get('hash')}); was the "
                                 f"store written by another kdgc version?")
    if meta.get("toml"):  # the pictures' options, from the TOML the sweep was started with
        try:
            full = S._parse_text(meta["toml"], meta.get("source") or None, "the stored spec")
            spec.plots, spec.best = full.plots, full.best
        except S.SpecError:
            pass
    return spec


# ------------------------------------------------------------------ Dask
_GUARD = (
    "a local Dask cluster starts its workers as new Python processes (spawn), which "
    "import your script's main module again: a script that calls kdgc.sweep.run at its "
    "top level runs the sweep again in every worker. Put the call under\n\n"
    "    if __name__ == \"__main__\":\n        kdgc.sweep.run(...)\n\n"
    "or pass workers=0 (serial, in this process)")


def _client(workers: int | None, scheduler: str | None):
    """(client, cluster or None) for ``scheduler`` or a new local cluster."""
    import multiprocessing

    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigurationError(
                f"the Dask scheduler address {scheduler!r} is not reachable "
                f"({type(exc).__name__}: {exc}); give it as tcp://HOST:PORT (e.g. "
                f"tcp://10.0.0.1:8786), start a scheduler with 'dask scheduler' and workers "
                f"with 'dask worker ADDRESS', or drop --scheduler to run on a local "
                f"cluster") from exc
        try:
            client.wait_for_workers(1, timeout=60)
        except TimeoutError as exc:
            client.close()
            raise ConfigurationError(
                f"the Dask scheduler at {scheduler!r} has no worker (waited 60 s); start "
                f"some with 'dask worker {scheduler}'") from exc
        return client, None
    n = (os.cpu_count() or 1) if workers is None else int(workers)
    if n < 1:
        raise ConfigurationError(f"workers must be >= 0 (0: serial, in this process), got "
                                 f"{workers}")
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        # (this process is a worker being spawned, importing the main module again)
        raise ConfigurationError(f"kdgc.sweep.run was called while a worker process "
                                 f"started: {_GUARD}")
    try:
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0", scheduler_kwargs={"dashboard": False},
                               silence_logs=logging.ERROR)
    except Exception as exc:  # noqa: BLE001 (reported with its likeliest cause)
        guard = ""
        main = sys.modules.get("__main__")
        if getattr(main, "__file__", None) and multiprocessing.current_process().name \
                == "MainProcess":
            guard = f"; if you called kdgc.sweep.run from a script: {_GUARD}"
        raise ConfigurationError(f"the local Dask cluster of {n} workers did not start "
                                 f"({type(exc).__name__}: {exc}){guard}") from exc
    return Client(cluster), cluster


def _quiet_distributed():
    """Silence distributed's loggers (until the function returned is called)."""
    loggers = [logging.getLogger(n) for n in ("distributed", "distributed.client",
                                              "distributed.batched")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)

    def restore():
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)

    return restore


def _lost_scheduler(exc: BaseException) -> bool:
    import asyncio
    import concurrent.futures

    from distributed.client import ClosedClientError
    from distributed.comm import CommClosedError

    return isinstance(exc, ClosedClientError | CommClosedError | asyncio.CancelledError
                      | concurrent.futures.CancelledError | OSError | TimeoutError)


def _close(client, cluster) -> None:
    for obj in (client, cluster):
        if obj is None:
            continue
        try:
            obj.close(timeout=10) if obj is client else obj.close(timeout=20)
        except Exception:  # noqa: BLE001 (closing a cluster that is going away)
            pass


def _progress(total: int, initial: int, enabled: bool, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit="pt", disable=not enabled,
                dynamic_ncols=True, smoothing=0.1)


def run(spec, out, workers: int | None = None, scheduler: str | None = None,
        resume: bool = False, progress: bool = True, plots: bool = True) -> SweepResult:
    """Run a sweep: every point of ``spec`` is one simulation, its row stored in
    ``out/sweep.sqlite`` as it finishes.

    Args:
        spec: a TOML file path, a TOML string, a dict or a :class:`kdgc.sweep.Spec`.
        out: the sweep folder (created; it holds the store, results.csv, the best points
            and the pictures).
        workers: worker processes of the local Dask cluster (default: one per core, one
            thread each); 0 runs the points in this process, one after the other.
        scheduler: address of an existing Dask scheduler ("tcp://host:8786"); its
            workers need kdgc (and a user task's module) importable.
        resume: continue the sweep stored in ``out`` (same spec): only the missing points
            run. Without it a folder that holds a sweep is refused.
        progress: show a tqdm progress bar.
        plots: write the heatmaps and the best-points table at the end.

    Raises:
        SpecError: a bad spec (see :func:`kdgc.sweep.spec.parse`).
        ConfigurationError: ``out`` holds a sweep (and not ``resume``), or another spec's
            sweep (with ``resume``), or other files and no sweep; the scheduler cannot be
            reached.
        KeyboardInterrupt: after the rows finished so far are stored and the cluster is
            closed (continue with ``resume=True``).
    """
    t_start = time.perf_counter()
    text = _spec_text(spec)
    spec = S.load(spec)
    if workers is not None and scheduler is not None:
        raise ConfigurationError("give --workers (a local cluster) or --scheduler (an "
                                 "existing one), not both")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 0):
        raise ConfigurationError(f"workers must be an integer >= 0 (0: serial, in this "
                                 f"process), got {workers!r}")
    stored = check_out(spec, out, resume)  # (before the cluster: a refusal is cheap)
    points = spec.points()
    client = cluster = None
    serial = workers == 0 and scheduler is None
    plugin = None
    if not serial and len(stored) < len(points):
        # (the cluster before the store: a failed start leaves no store behind)
        client, cluster = _client(workers, scheduler)
    try:
        store = open_store(spec, out, resume, text)
    except BaseException:
        _close(client, cluster)
        raise
    done = store.done()
    todo = [i for i in range(len(points)) if i not in done]
    session = uuid.uuid4().hex[:12]
    failed: dict = {}
    ran = 0
    bar = _progress(len(points), len(done), progress, f"sweep {spec.task}")
    diverged = 0

    def store_row(i: int, row: dict) -> None:
        nonlocal ran, diverged
        if store.put(i, spec.point_key(i), points[i], spec.seed_of(i), row, session):
            ran += 1
            diverged += bool(row["diverged"])
        bar.update(1)
        bar.set_postfix(diverged=diverged, errors=len(failed), refresh=False)

    startup = compute = 0.0
    n_threads = 0
    quiet = None
    # distributed logs a closed connection with its traceback at INFO ("Batched Comm
    # Closed"), possibly before the sweep sees the scheduler lost: not the user's error
    batched = logging.getLogger("distributed.batched")
    batched_level = batched.level
    batched.setLevel(logging.WARNING)
    try:
        if serial:
            startup = time.perf_counter() - t_start
            t0 = time.perf_counter()
            for i in todo:
                row = evaluate_point(spec.task, spec.settings(points[i]), spec.seed_of(i),
                                     spec.paths())
                store_row(i, row)
            compute = time.perf_counter() - t0
        elif todo:
            from dask.distributed import as_completed

            from kdgc.sweep._plugin import WarmUp

            if client is None:
                client, cluster = _client(workers, scheduler)
            plugin = WarmUp(spec.task, spec.settings(points[todo[0]]), spec.paths(),
                            ignore_sigint=scheduler is None)
            client.register_plugin(plugin, name=plugin.name)
            n_threads = sum(client.nthreads().values())
            startup = time.perf_counter() - t_start
            t0 = time.perf_counter()
            index_of = {}
            pending = iter(todo)
            window = max(8, 4 * n_threads)

            def submit(i):
                fut = client.submit(evaluate_point, spec.task, spec.settings(points[i]),
                                    spec.seed_of(i), spec.paths(), pure=False,
                                    key=f"kdgc-sweep-{spec.hash}-{i}-{session}")
                index_of[fut.key] = i
                return fut

            try:
                ac = as_completed([submit(i) for _, i in zip(range(window), pending,
                                                             strict=False)])
                for fut in ac:
                    i = index_of.pop(fut.key)
                    try:
                        row = fut.result()
                    except Exception as exc:  # noqa: BLE001 (the cluster lost it)
                        if _lost_scheduler(exc) or client.status != "running":
                            raise
                        failed[i] = f"{type(exc).__name__}: {exc}"
                    else:
                        store_row(i, row)
                    fut.release()
                    nxt = next(pending, None)
                    if nxt is not None:
                        ac.add(submit(nxt))
            except (Exception, asyncio.CancelledError) as exc:
                if not (_lost_scheduler(exc) or client.status != "running"):
                    raise
                quiet = _quiet_distributed()  # (the client's reconnect tracebacks)
                where = f"at {scheduler!r}" if scheduler else "(local cluster)"
                raise ConfigurationError(
                    f"lost the scheduler {where} ({type(exc).__name__}: {exc}); "
                    f"{store.count()} of {len(points)} rows stored in '{out}'; resume with "
                    f"--resume (resume=True) once the cluster is back") from exc
            compute = time.perf_counter() - t0
    finally:
        bar.close()
        if plugin is not None and scheduler is not None and client.status == "running":
            try:  # (the cluster is the user's: leave no plugin behind)
                client.unregister_worker_plugin(plugin.name)
            except Exception:  # noqa: BLE001 (the cluster is going away)
                pass
        _close(client, cluster)
        store.close()
        if quiet is not None:
            quiet()
        batched.setLevel(batched_level)
    figures = []
    if plots:
        from kdgc.sweep.plots import write_all

        figures = write_all(out, spec)
    else:
        write_tables(out, spec)
    return SweepResult(Path(out), len(points), len(done), ran, failed,
                       time.perf_counter() - t_start, startup, compute,
                       n_threads, figures, load(out))


def rerun(out, index: int) -> dict:
    """Run point ``index`` of the sweep in ``out`` again, alone, in this process, and return
    its row (its metrics equal the stored ones: the seeds are per point)."""
    spec = spec_of(out)
    n = len(spec.points())
    # (True is not point 1: a bool is refused, as every integer argument)
    if isinstance(index, bool | np.bool_) or not isinstance(index, int | np.integer) \
            or not 0 <= index < n:
        raise ConfigurationError(f"the sweep in '{out}' has points 0 to {n - 1}, got "
                                 f"index {index!r}; give the point's index, an integer")
    return evaluate_point(spec.task, spec.settings(spec.points()[index]), spec.seed_of(index),
                          spec.paths())
