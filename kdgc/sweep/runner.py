"""Running a sweep: the points of a spec on Dask (a local cluster by default, or an
existing one), every row stored as it finishes, resumable (docs/sweeps.md)."""

from __future__ import annotations

import json
import logging
import os
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ConfigurationError
from . import spec as S
from .store import Store
from .table import load, write_tables
from .worker import evaluate_point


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


def open_store(spec: S.Spec, out, resume: bool, text: str | None) -> Store:
    """The store of ``out`` for ``spec``: a new one, or (``resume``) the one of the same
    spec. Refuses a folder holding a sweep without ``resume``, or another spec's."""
    store = Store(out)
    stored = store.spec_identity()
    if stored is None:
        store.init(spec, text)
        return store
    mine = json.loads(json.dumps(spec.identity(), default=str))
    theirs = json.loads(json.dumps(stored, default=str))
    n_rows, n_points = store.count(), store.meta().get("points")
    if not resume:
        store.close()
        raise ConfigurationError(
            f"'{out}' already holds a sweep ({n_rows} of {n_points} rows "
            f"stored); pass --resume (resume=True) to continue it, running only the missing "
            f"points, or choose another --out folder")
    if mine != theirs:
        diff = _differences(theirs, mine)
        store.close()
        raise ConfigurationError(
            f"cannot resume in '{out}': it holds a different sweep ({n_rows} rows stored), "
            f"whose spec differs from this one in {'; '.join(diff)}; resuming would mix the "
            f"rows of two sweeps: run this spec with another --out folder, or resume with "
            f"the folder's own spec (its TOML is stored in {store.path.name})")
    return store


def spec_of(out) -> S.Spec:
    """The spec stored in a sweep folder."""
    with Store(out, create=False) as store:
        meta = store.meta()
    ident = json.loads(meta["spec"])
    data = {k: ident[k] for k in ("task", "seed", "engine") if ident.get(k) is not None}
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
def _client(workers: int | None, scheduler: str | None):
    """(client, cluster or None) for ``scheduler`` or a new local cluster."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise ConfigurationError(
                f"cannot reach the Dask scheduler at {scheduler!r}: {exc}; start one with "
                f"'dask scheduler' and workers with 'dask worker {scheduler}', or drop "
                f"--scheduler to run on a local cluster") from exc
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
        raise ConfigurationError(f"--workers must be >= 1 (0: serial, in this process), got "
                                 f"{workers}")
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster), cluster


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
            sweep (with ``resume``); the scheduler cannot be reached.
        KeyboardInterrupt: after the rows finished so far are stored and the cluster is
            closed (continue with ``resume=True``).
    """
    t_start = time.perf_counter()
    text = _spec_text(spec)
    spec = S.load(spec)
    if workers is not None and scheduler is not None:
        raise ConfigurationError("give --workers (a local cluster) or --scheduler (an "
                                 "existing one), not both")
    store = open_store(spec, out, resume, text)
    points = spec.points()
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
    client = cluster = None
    n_threads = 0
    try:
        if workers == 0 and scheduler is None:
            startup = time.perf_counter() - t_start
            t0 = time.perf_counter()
            for i in todo:
                row = evaluate_point(spec.task, spec.settings(points[i]), spec.seed_of(i),
                                     spec.paths())
                store_row(i, row)
            compute = time.perf_counter() - t0
        elif todo:
            from dask.distributed import as_completed

            from ._plugin import WarmUp

            client, cluster = _client(workers, scheduler)
            client.register_plugin(WarmUp(spec.task, spec.settings(points[todo[0]]),
                                          spec.paths()), name="kdgc-sweep-warm")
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

            ac = as_completed([submit(i) for _, i in zip(range(window), pending,
                                                         strict=False)])
            for fut in ac:
                i = index_of.pop(fut.key)
                try:
                    row = fut.result()
                except Exception as exc:  # noqa: BLE001 (the cluster lost it: run again)
                    failed[i] = f"{type(exc).__name__}: {exc}"
                else:
                    store_row(i, row)
                fut.release()
                nxt = next(pending, None)
                if nxt is not None:
                    ac.add(submit(nxt))
            compute = time.perf_counter() - t0
    finally:
        bar.close()
        _close(client, cluster)
        store.close()
    figures = []
    if plots:
        from .plots import write_all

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
    if not isinstance(index, int) or not 0 <= index < n:
        raise ConfigurationError(f"the sweep in '{out}' has points 0 to {n - 1}, got "
                                 f"index {index!r}")
    return evaluate_point(spec.task, spec.settings(spec.points()[index]), spec.seed_of(index),
                          spec.paths())
