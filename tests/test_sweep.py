"""kdgc.sweep: specs, the store, resume after kill -9, a real Dask cluster, re-runs, errors.

Every cluster here is real (a LocalCluster of worker processes, or a ``dask scheduler``
and two ``dask worker`` processes): nothing is mocked. The runs are short (0.3 s).
"""

from __future__ import annotations

import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

import kdgc
import kdgc.sweep as sweep
from kdgc.experiments.paper import paper_setup
from kdgc.sweep.store import FILENAME

BIN = Path(sys.executable).parent
KDGC = str(BIN / "kdgc")
DASK = str(BIN / "dask")

#: 30 points of the paper's hybrid law, noisy half of them (the seeds matter)
SPEC = """\
task = "paper-hybrid"
duration = 0.3
seed = 7
[grid]
"gains.K_F" = [5.0, 10.0, 20.0, 40.0, 80.0]
"contact.stiffness" = [3e4, 1e5, 3e5]
"sensor.noise_std" = [0.0, 0.5]
"""
N_POINTS = 30
COMPARED = [*sweep.METRICS, "ok", "flags", "diverged", "t_diverged", "error",
            "predicted_stable", "stability_margin", "seed", "gains.K_F", "contact.stiffness",
            "sensor.noise_std"]


def _same(a, b) -> bool:
    """Equal, NaN equal to NaN (exact: no tolerance)."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _assert_same_table(df, ref):
    assert list(df.index) == list(ref.index)
    for col in COMPARED:
        for i in ref.index:
            assert _same(df.at[i, col], ref.at[i, col]), (col, i, df.at[i, col],
                                                          ref.at[i, col])


def _cli(*args, timeout=180):
    return subprocess.run([KDGC, "sweep", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def spec_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("spec") / "hybrid.toml"
    path.write_text(SPEC)
    return path


@pytest.fixture(scope="module")
def reference(spec_file, tmp_path_factory):
    """The spec run serially in this process, uninterrupted, with its pictures."""
    out = tmp_path_factory.mktemp("reference")
    res = sweep.run(spec_file, out, workers=0, progress=False)
    return out, res


# ------------------------------------------------------------------ the spec and its table
def test_serial_sweep_table_and_pictures(reference):
    out, res = reference
    df = res.table
    assert res.complete and res.ran == N_POINTS and not res.failed
    assert len(df) == N_POINTS
    assert list(df.columns[:3]) == ["gains.K_F", "contact.stiffness", "sensor.noise_std"]
    assert set(sweep.METRICS) <= set(df.columns)
    assert {"seed", "diverged", "t_diverged", "wall_time", "error"} <= set(df.columns)
    assert len(set(df["seed"])) == N_POINTS  # one seed per point
    # the paper's point (K_F = 10, 1e5 N/m, no noise) as kdgc.simulate gives it
    robot, ctrl, contact = paper_setup("hybrid")
    paper = kdgc.simulate(robot, ctrl, contact, duration=0.3, dt=1e-3).report().values
    row = df[(df["gains.K_F"] == 10.0) & (df["contact.stiffness"] == 1e5)
             & (df["sensor.noise_std"] == 0.0)].iloc[0]
    for m, v in paper.items():
        assert row[m] == v, m
    # a stiff contact with a large K_F is flagged, and predicted unstable
    stiff = df[(df["contact.stiffness"] == 3e5) & (df["gains.K_F"] == 80.0)]
    assert not stiff["ok"].any() and (stiff["predicted_stable"] == 0.0).all()
    for name in ("results.csv", "best.csv", "best.md",
                 "stability__gains.K_F__contact.stiffness.png",
                 "force_err_max__gains.K_F__contact.stiffness.png"):
        path = out / name
        assert path.stat().st_size > 500, name
    assert (out / "stability__gains.K_F__contact.stiffness.png").read_bytes()[:4] == \
        b"\x89PNG"
    best = (out / "best.md").read_text()
    assert "force_err_max" in best and best.count("\n|") >= 10
    assert sweep.load(out).equals(df)


def test_a_row_rerun_alone_gives_the_same_metrics(reference):
    out, res = reference
    df = res.table
    for i in (0, 7, 15, 29):  # noisy and noiseless points, in another order than the sweep
        row = sweep.rerun(out, i)
        for m in (*sweep.METRICS, "diverged", "t_diverged", "predicted_stable"):
            assert _same(row[m], df.at[i, m]), (i, m)
    r = _cli("--out", out, "--rerun", 13)
    assert r.returncode == 0, r.stderr
    assert "same metrics" in r.stdout


def test_random_sample_and_failing_points_are_rows(tmp_path):
    (tmp_path / "mytask.py").write_text(
        "import kdgc\n"
        "from kdgc.experiments.paper import paper_setup\n"
        "defaults = {'gain': 10.0}\n"
        "def run(settings, seed):\n"
        "    if settings['gain'] < 0:\n"
        "        raise ValueError('negative gain')\n"
        "    robot, ctrl, contact = paper_setup('hybrid')\n"
        "    return kdgc.simulate(robot, ctrl, contact, duration=settings['duration'])\n")
    spec = tmp_path / "user.toml"
    spec.write_text('task = "mytask:run"\nduration = 0.02\n[grid]\ngain = [1.0, -1.0]\n')
    res = sweep.run(spec, tmp_path / "u", workers=0, progress=False)
    df = res.table
    assert (tmp_path / "u" / "peak_force__gain.png").exists()  # one setting: a line plot
    assert len(df) == 2 and df.at[0, "error"] == "" and df.at[0, "force_err_end"] >= 0
    assert df.at[1, "error"] == "ValueError: negative gain"
    assert math.isnan(df.at[1, "force_err_end"]) and not df.at[1, "diverged"]
    # built-in points that raise (0.2 s is not a multiple of dt = 3 ms) or diverge are
    # rows; the random sample is reproducible
    spec = {"task": "paper-hybrid", "duration": 0.2,
            "grid": {"dt": [1e-3, 3e-3]},
            "fixed": {"gains.K_F": 80.0, "contact.stiffness": 1e6, "sensor.delay_steps": 1},
            "random": {"samples": 2, "seed": 3, "contact.friction": [0.0, 0.1]}}
    res = sweep.run(spec, tmp_path / "r", workers=0, progress=False, plots=False)
    df = res.table
    assert len(df) == 4 and list(df.columns[:2]) == ["dt", "contact.friction"]
    assert df["contact.friction"].between(0.0, 0.1).all()
    unstable = df[df["dt"] == 1e-3]  # each ends in a divergence or a singular arm
    assert unstable["diverged"].any() and (unstable["error"] != "").all()
    assert (unstable[unstable["diverged"]]["t_diverged"] > 0.05).all()
    assert df[df["dt"] == 3e-3]["error"].str.startswith("ConfigurationError").all()
    from kdgc.sweep import plots

    plots.heatmap(df, "dt", "contact.friction", "force_err_max", tmp_path / "h.png")
    plots.stability_map(df, "contact.friction", "dt", tmp_path / "s.png")  # all failed
    assert (tmp_path / "h.png").stat().st_size > 1000
    again = sweep.load_spec(spec).points()
    assert [p["contact.friction"] for p in again] == df["contact.friction"].tolist()


# ------------------------------------------------------------------ errors
def test_unknown_task_lists_the_tasks():
    with pytest.raises(sweep.SpecError) as exc:
        sweep.load_spec({"task": "paper-hybird"})
    msg = str(exc.value)
    assert isinstance(exc.value, kdgc.ConfigurationError)
    assert "paper-hybrid" in msg and "panda-table" in msg and "package.module:function" in msg


def test_unknown_setting_lists_the_valid_names():
    with pytest.raises(sweep.SpecError) as exc:
        sweep.load_spec({"task": "paper-hybrid", "grid": {"gains.KF": [1.0, 2.0]}})
    msg = str(exc.value)
    assert "'gains.KF'" in msg and "did you mean 'gains.K_F'" in msg
    for name in ("gains.K_F", "contact.stiffness", "sensor.delay_steps", "dt"):
        assert name in msg
    with pytest.raises(sweep.SpecError, match="slide_speed"):  # a table setting
        sweep.load_spec({"task": "paper-hybrid", "grid": {"slide_speed": [0.1]}})
    with pytest.raises(sweep.SpecError, match="not an integer"):
        sweep.load_spec({"task": "paper-hybrid", "grid": {"sensor.delay_steps": [0.5]}})


def test_bad_toml_is_refused_by_the_cli(tmp_path):
    spec = tmp_path / "bad.toml"
    spec.write_text('task = "paper-hybrid"\n[grid]\ngains.K_F = [5.0, 10.0\n')
    r = _cli(spec, "--out", tmp_path / "o", "--workers", "0")
    assert r.returncode == 2
    assert "is not valid TOML" in r.stderr and "kdgc: error" in r.stderr
    assert not (tmp_path / "o" / FILENAME).exists()


def test_user_function_not_found(tmp_path):
    (tmp_path / "tasks_here.py").write_text("def good(settings, seed):\n    pass\n")
    spec = tmp_path / "s.toml"
    spec.write_text('task = "tasks_here:missing"\n[grid]\nx = [1, 2]\n')
    with pytest.raises(sweep.SpecError) as exc:
        sweep.load_spec(spec)
    assert "has no function of that name" in str(exc.value) and "good" in str(exc.value)
    with pytest.raises(sweep.SpecError, match="cannot import module 'no_such_module_xyz'"):
        sweep.load_spec({"task": "no_such_module_xyz:run", "grid": {"x": [1]}})


def test_resume_refuses_another_spec(tmp_path):
    out = tmp_path / "o"
    a = {"task": "paper-hybrid", "duration": 0.01, "grid": {"gains.K_F": [5.0, 10.0]}}
    sweep.run(a, out, workers=0, progress=False, plots=False)
    with pytest.raises(kdgc.ConfigurationError, match="already holds a sweep.*--resume"):
        sweep.run(a, out, workers=0, progress=False, plots=False)
    b = {**a, "grid": {"gains.K_F": [5.0, 20.0]}}
    with pytest.raises(kdgc.ConfigurationError) as exc:
        sweep.run(b, out, workers=0, resume=True, progress=False, plots=False)
    msg = str(exc.value)
    assert "different sweep" in msg and "grid" in msg and "another --out" in msg
    res = sweep.run(a, out, workers=0, resume=True, progress=False, plots=False)
    assert res.ran == 0 and res.stored_before == 2 and len(res.table) == 2


# ------------------------------------------------------------------ kill -9 and resume
def _rows(out: Path) -> dict:
    path = out / FILENAME
    if not path.exists():
        return {}
    try:
        with sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=5) as db:
            return {i: (s, f, r) for i, s, f, r in
                    db.execute("SELECT idx, session, finished, result FROM rows")}
    except sqlite3.OperationalError:  # the table is not created yet
        return {}


def test_kill9_client_then_resume_gives_the_uninterrupted_table(spec_file, reference,
                                                                 tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen([KDGC, "sweep", str(spec_file), "--out", str(out), "--workers",
                             "2", "--no-progress", "--no-plots"], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while len(_rows(out)) < 4:
            assert proc.poll() is None, "the sweep ended before it was killed"
            assert time.monotonic() < deadline, "no rows after 120 s"
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)  # the client only: its workers are orphaned
        proc.wait(timeout=10)
    finally:
        try:  # the orphaned worker processes of its local cluster (its process group)
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    before = _rows(out)
    assert 4 <= len(before) < N_POINTS, len(before)
    r = _cli(spec_file, "--out", out, "--workers", "2", "--resume", "--no-progress",
             "--no-plots")
    assert r.returncode == 0, r.stderr
    assert f"{len(before)} stored before, {N_POINTS - len(before)} run now" in r.stdout
    after = _rows(out)
    assert set(after) == set(range(N_POINTS))
    for i, row in before.items():  # the rows of the killed client are kept, not re-run
        assert after[i] == row
    assert len({after[i][0] for i in after if i not in before}) == 1  # one resume session
    _assert_same_table(sweep.load(out), reference[1].table)


# ------------------------------------------------------------------ a real cluster
class _Address(str):
    """The scheduler's address, with the worker processes (``.workers``)."""

    def __new__(cls, address, workers):
        obj = super().__new__(cls, address)
        obj.workers = workers
        return obj


@pytest.fixture
def dask_cluster(tmp_path):
    """A ``dask scheduler`` and two ``dask worker`` processes (1 thread each)."""
    sched_file = tmp_path / "scheduler.json"
    procs = []
    env = dict(os.environ)

    def start(*args):  # (own process group: a worker is a nanny and its child process)
        procs.append(subprocess.Popen([DASK, *args], stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL, cwd=tmp_path, env=env,
                                      start_new_session=True))

    try:
        start("scheduler", "--scheduler-file", str(sched_file), "--port", "0",
              "--no-dashboard", "--host", "127.0.0.1")
        deadline = time.monotonic() + 60
        while not sched_file.exists():
            assert procs[0].poll() is None and time.monotonic() < deadline
            time.sleep(0.1)
        time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        for _ in range(2):
            start("worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard")
        from dask.distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=90)
        yield _Address(address, procs[1:])
    finally:  # the workers first (they would try to reconnect), then the scheduler
        for group in (procs[1:], procs[:1]):
            for p in group:
                _signal_group(p, signal.SIGTERM)
            for p in group:
                try:
                    p.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    _signal_group(p, signal.SIGKILL)
                    p.wait(timeout=5)
            for p in group:  # a worker's child process left behind
                _signal_group(p, signal.SIGKILL)


def _signal_group(proc, sig):
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def test_sweep_on_a_scheduler_and_two_workers_equals_the_serial_run(spec_file, reference,
                                                                    dask_cluster, tmp_path):
    out = tmp_path / "cluster"
    r = _cli(spec_file, "--out", out, "--scheduler", dask_cluster, "--no-progress",
             "--no-plots")
    assert r.returncode == 0, r.stderr
    assert f"{N_POINTS} run now (2 workers)" in r.stdout
    df = sweep.load(out)
    _assert_same_table(df, reference[1].table)
    from dask.distributed import Client

    from kdgc.sweep.worker import warm_count

    with Client(dask_cluster, timeout="30s") as client:
        counts = client.run(warm_count, "paper-hybrid")
    assert sorted(counts.values()) == [1, 1]  # warmed once per worker, not per point
    assert len(set(df["session"])) == 1
    # a worker lost in the middle of a sweep: Dask runs its points on the other one
    out = tmp_path / "lost"
    proc = subprocess.Popen([KDGC, "sweep", str(spec_file), "--out", str(out), "--scheduler",
                             dask_cluster, "--no-progress", "--no-plots"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while len(_rows(out)) < 4:
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.01)
        _signal_group(dask_cluster.workers[0], signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    assert f"{N_POINTS} run now" in stdout
    _assert_same_table(sweep.load(out), reference[1].table)


def test_sweep_cli_is_registered():
    from kdgc import cli

    assert "sweep" in cli.COMMANDS
    text = subprocess.run([KDGC, "sweep", "--help"], capture_output=True, text=True).stdout
    for opt in ("--out", "--workers", "--scheduler", "--resume", "--rerun"):
        assert opt in text
