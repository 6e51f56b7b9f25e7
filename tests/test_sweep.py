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
        if m in sweep.METRICS:  # (the report's "incomplete" is 0 for every filled row)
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


def test_rerun_refuses_a_bool_index(reference):
    """rerun(out, True) ran point 1 (a bool is an int to isinstance); a NumPy integer, as
    indexing a table gives, is an index."""
    import numpy as np

    out, res = reference
    for bad in (True, False, 1.0, -1, len(res.table)):
        with pytest.raises(kdgc.ConfigurationError, match="has points 0 to"):
            sweep.rerun(out, bad)
    assert _same(sweep.rerun(out, np.int64(7))["force_err_max"],
                 res.table.at[7, "force_err_max"])


def test_random_sample_and_failing_points_are_rows(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # (the inline spec text has no folder: the cwd's module)
    (tmp_path / "mytask.py").write_text(
        "import kdgc\n"
        "from kdgc.experiments.paper import paper_setup\n"
        "def run(settings, seed):\n"
        "    if settings['gain'] < 0:\n"
        "        raise ValueError('negative gain')\n"
        "    assert settings['other'] == 3\n"
        "    robot, ctrl, contact = paper_setup('hybrid')\n"
        "    return kdgc.simulate(robot, ctrl, contact, duration=settings['duration'])\n"
        "run.defaults = {'gain': 10.0, 'other': 3}\n")
    with pytest.raises(sweep.SpecError, match="did you mean 'gain'"):  # fn.defaults
        sweep.load_spec('task = "mytask:run"\nduration = 0.02\n[grid]\ngian = [1.0]\n'
                        '[fixed]\nother = 3\n')
    spec = tmp_path / "user.toml"
    spec.write_text('task = "mytask:run"\nduration = 0.02\n[grid]\ngain = [1.0, -1.0]\n')
    res = sweep.run(spec, tmp_path / "u", workers=0, progress=False)
    df = res.table
    assert (tmp_path / "u" / "peak_force__gain.png").exists()  # one setting: a line plot
    assert len(df) == 2 and df.at[0, "error"] == "" and df.at[0, "force_err_end"] >= 0
    assert df.at[1, "error"] == "ValueError: negative gain"
    assert math.isnan(df.at[1, "force_err_end"]) and not df.at[1, "diverged"]
    # built-in points that raise (a force filter above the 500 Hz Nyquist frequency of
    # the 1 ms step) or diverge are rows; the random sample is reproducible
    spec = {"task": "paper-hybrid", "duration": 0.2,
            "grid": {"sensor.filter": [0.0, 1000.0]},
            "fixed": {"gains.K_F": 80.0, "contact.stiffness": 1e6, "sensor.delay_steps": 1},
            "random": {"samples": 2, "seed": 3, "contact.friction": [0.0, 0.1]}}
    res = sweep.run(spec, tmp_path / "r", workers=0, progress=False, plots=False)
    df = res.table
    assert len(df) == 4 and list(df.columns[:2]) == ["sensor.filter", "contact.friction"]
    assert df["contact.friction"].between(0.0, 0.1).all()
    unstable = df[df["sensor.filter"] == 0.0]  # each ends in a divergence or a singular arm
    assert unstable["diverged"].any() and (unstable["error"] != "").all()
    assert (unstable[unstable["diverged"]]["t_diverged"] > 0.05).all()
    assert df[df["sensor.filter"] == 1000.0]["error"].str.startswith(
        "ConfigurationError").all()
    from kdgc.sweep import plots

    plots.heatmap(df, "sensor.filter", "contact.friction", "force_err_max", tmp_path / "h.png")
    plots.stability_map(df, "contact.friction", "sensor.filter", tmp_path / "s.png")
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


def _wait_for_rows(proc, out: Path, n: int, timeout: float = 120.0) -> None:
    """Wait until the running sweep ``proc`` has stored at least ``n`` rows in ``out``."""
    deadline = time.monotonic() + timeout
    while len(_rows(out)) < n:
        assert proc.poll() is None, "the sweep ended before it was interrupted"
        assert time.monotonic() < deadline, f"fewer than {n} rows after {timeout:g} s"
        time.sleep(0.01)


def test_kill9_client_then_resume_gives_the_uninterrupted_table(spec_file, reference,
                                                                 tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen([KDGC, "sweep", str(spec_file), "--out", str(out), "--workers",
                             "2", "--no-progress", "--no-plots"], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_for_rows(proc, out, 4)
        os.kill(proc.pid, signal.SIGKILL)  # the client only: its workers are orphaned
        proc.wait(timeout=10)
        killed = time.monotonic()
    except BaseException:
        _signal_group(proc, signal.SIGKILL)
        raise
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
    # the orphaned workers of the killed client (its process group) exit by themselves
    # (not killed here: a SIGKILL would leak their semaphores in /dev/shm)
    deadline = max(killed + 10, time.monotonic() + 1)
    while _group_alive(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    alive = _group_alive(proc.pid)
    if alive:
        _signal_group(proc, signal.SIGKILL)
    assert not alive, "the orphaned workers of a killed client did not exit within 10 s"


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# ------------------------------------------------------------------ a real cluster
class _Address(str):
    """The scheduler's address, with the worker processes (``.workers``)."""

    def __new__(cls, address, workers, scheduler):
        obj = super().__new__(cls, address)
        obj.workers = workers
        obj.scheduler = scheduler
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
        yield _Address(address, procs[1:], procs[0])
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


def _remote_sweep_losing(spec_file, out, address, victim, rows: int, timeout: float):
    """Run the sweep on the cluster at ``address`` and SIGKILL ``victim`` (a process of
    the cluster) once ``rows`` rows are stored: (exit code, stdout, stderr)."""
    proc = subprocess.Popen([KDGC, "sweep", str(spec_file), "--out", str(out), "--scheduler",
                             address, "--no-progress", "--no-plots"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_rows(proc, out, rows)
        _signal_group(victim, signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, stdout, stderr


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
    code, stdout, stderr = _remote_sweep_losing(spec_file, out, dask_cluster,
                                                dask_cluster.workers[0], rows=4, timeout=120)
    assert code == 0, stderr
    assert f"{N_POINTS} run now" in stdout
    _assert_same_table(sweep.load(out), reference[1].table)
    with Client(dask_cluster, timeout="30s") as client:  # the plugin was unregistered
        plugins = client.run_on_scheduler(
            lambda dask_scheduler: list(dask_scheduler.worker_plugins))
    assert "kdgc-sweep-warm" not in plugins
    # the scheduler lost in the middle of a sweep: a clear error, the rows kept
    out = tmp_path / "lost_scheduler"
    code, stdout, stderr = _remote_sweep_losing(spec_file, out, dask_cluster,
                                                dask_cluster.scheduler, rows=2, timeout=60)
    assert code == 2, stderr
    n = len(_rows(out))
    assert f"lost the scheduler at '{dask_cluster}'" in stderr, stderr
    assert f"{n} of {N_POINTS} rows stored" in stderr and "--resume" in stderr
    assert "Traceback" not in stderr, stderr


def test_sweep_cli_is_registered():
    from kdgc import cli

    assert "sweep" in cli.COMMANDS
    text = subprocess.run([KDGC, "sweep", "--help"], capture_output=True, text=True).stdout
    for opt in ("--out", "--workers", "--scheduler", "--resume", "--rerun"):
        assert opt in text


# ------------------------------------------------------------------ checks of the review
def _refused(data, match):
    with pytest.raises(sweep.SpecError, match=match):
        sweep.load_spec(data)


def test_spec_refuses_conflicts_ranges_reserved_names_and_unknown_metrics(tmp_path,
                                                                         monkeypatch):
    base = {"task": "paper-hybrid", "grid": {"gains.K_F": [5.0, 10.0]}}
    _refused({**base, "engine": "mujco"}, "engine must be one of.*did you mean 'mujoco'")
    _refused({**base, "engine": "kdgc", "fixed": {"engine": "mujoco"}},
             "engine is given at the top and as a setting")
    _refused({**base, "best": {"metric": "force_err"}},
             r"\[best\] metric: unknown metric 'force_err' \(did you mean 'force_err_max'")
    _refused({**base, "plots": {"metrics": ["peak_forc"]}}, "did you mean 'peak_force'.*"
             "tangent_err_max")
    _refused({**base, "fixed": {"gains.K_F": 5.0}}, "both in \\[fixed\\] and swept")
    _refused({**base, "grid": {"gains.K_F": [5.0], "gains": {"K_F": [10.0]}}},
             "'gains.K_F' is given twice")
    _refused({**base, "grid": {"duration": [0.1, -0.1]}}, "'duration': -0.1 is out of range")
    _refused({**base, "fixed": {"dt": 0.0}}, "'dt': 0.0 is out of range")
    _refused({**base, "random": {"samples": 2, "dt": [0.0, 1e-3]}}, "out of range")
    # a swept name equal to a row column, a user task without a duration
    monkeypatch.chdir(tmp_path)
    (tmp_path / "plain_task.py").write_text("def run(settings, seed):\n    pass\n")
    _refused({"task": "plain_task:run", "duration": 0.1, "grid": {"peak_force": [1.0]}},
             "cannot be named like a column")
    _refused({"task": "plain_task:run", "duration": 0.1, "random": {"samples": 2,
                                                                    "seed": [0.0, 1.0]}},
             "must be an integer")
    _refused({"task": "plain_task:run", "grid": {"k": [1.0]}}, "needs a duration")
    assert sweep.load_spec({"task": "plain_task:run", "duration": 0.1,
                            "grid": {"k": [1.0]}}).settings({"k": 1.0})["duration"] == 0.1


def test_log_uniform_integers():
    spec = sweep.load_spec({"task": "paper-hybrid", "random": {
        "samples": 400, "seed": 1, "sensor.delay_steps": {"min": 1, "max": 1000, "log": True}}})
    v = [p["sensor.delay_steps"] for p in spec.points()]
    assert all(isinstance(x, int) and 1 <= x <= 1000 for x in v)
    assert 10 < sorted(v)[200] < 100  # the median of a log-uniform draw: ~sqrt(1000)
    assert sum(x < 10 for x in v) > 80  # a third of the decades


def test_store_spec_is_claimed_atomically_and_a_lock_is_reported(tmp_path):
    from kdgc.sweep.runner import open_store
    from kdgc.sweep.store import Store

    a = sweep.load_spec({"task": "paper-hybrid", "duration": 0.01,
                         "grid": {"gains.K_F": [5.0]}})
    b = sweep.load_spec({"task": "paper-hybrid", "duration": 0.02,
                         "grid": {"gains.K_F": [5.0]}})
    s1, s2 = Store(tmp_path / "o"), Store(tmp_path / "o")  # two clients, one fresh folder
    assert s1.claim(a, None) is None
    assert s2.claim(b, None) == json.loads(json.dumps(a.identity()))  # a's, not b's
    s1.db.execute("BEGIN IMMEDIATE")  # another sweep writing
    s2.db.execute("PRAGMA busy_timeout = 50")
    with pytest.raises(kdgc.ConfigurationError, match="another kdgc sweep is using"):
        s2.claim(b, None)
    s1.db.execute("ROLLBACK")
    s1.close()
    s2.close()
    with pytest.raises(kdgc.ConfigurationError, match="different sweep"):
        open_store(b, tmp_path / "o", True, None)
    # a store of the same spec without a row (a start that failed) is run as new
    res = sweep.run(a, tmp_path / "o", workers=0, progress=False, plots=False)
    assert res.ran == 1
    (tmp_path / "f").write_text("")
    with pytest.raises(kdgc.ConfigurationError, match="is a file, not a folder"):
        sweep.run(a, tmp_path / "f", workers=0, progress=False, plots=False)


def test_bad_scheduler_and_workers_are_refused_before_a_store(spec_file, tmp_path):
    r = _cli(spec_file, "--out", tmp_path / "o", "--scheduler", "foo")
    assert r.returncode == 2 and "'foo' is not reachable" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "o").exists()
    r = _cli(spec_file, "--out", tmp_path / "o", "--workers", "-1")
    assert r.returncode == 2 and "must be >= 0" in r.stderr, r.stderr


def test_resume_takes_the_new_plots_and_best_options(tmp_path):
    text = ('task = "paper-hybrid"\nduration = 0.01\n[grid]\n"gains.K_F" = [5.0, 10.0]\n'
            '[best]\nn = 2\n')
    spec = tmp_path / "s.toml"
    spec.write_text(text)
    sweep.run(spec, tmp_path / "o", workers=0, progress=False, plots=False)
    assert sweep.spec_of(tmp_path / "o").best == {"n": 2}
    spec.write_text(text.replace("n = 2", 'n = 1\nmetric = "peak_force"'))
    sweep.run(spec, tmp_path / "o", workers=0, resume=True, progress=False, plots=False)
    assert sweep.spec_of(tmp_path / "o").best == {"n": 1, "metric": "peak_force"}
    best = (tmp_path / "o" / "best.md").read_text()
    assert "by peak_force" in best and "wall_time" not in best


def test_scatter_uses_values_and_one_setting_falls_back_to_a_line_plot():
    import numpy as np
    import pandas as pd

    from kdgc.sweep import plots

    rng = np.random.default_rng(0)
    n = 30
    df = pd.DataFrame({"contact.stiffness": 10 ** rng.uniform(3, 6, n),
                       "contact.friction": rng.uniform(0, 1, n),
                       "force_err_max": rng.uniform(0, 1, n), "predicted_stable": 1.0,
                       "diverged": False, "error": "", "ok": True})
    for fig in (plots.heatmap(df, "contact.stiffness", "contact.friction", "force_err_max"),
                plots.stability_map(df, "contact.stiffness", "contact.friction")):
        ax = fig.axes[0]
        assert ax.get_xscale() == "log" and ax.get_yscale() == "linear"
        lo, hi = ax.get_xlim()
        assert lo <= df["contact.stiffness"].min() and hi >= df["contact.stiffness"].max()
        assert ax.get_ylim()[1] < 2  # values, not ranks
    spec = sweep.load_spec({"task": "paper-hybrid", "grid": {"gains.K_F": [5.0, 10.0]},
                            "plots": {"x": "gains.K_F"}})
    one = pd.DataFrame({"gains.K_F": [5.0, 10.0], "force_err_max": [0.1, 0.2]})
    assert plots.plan(spec, one)["pairs"] == []


# ------------------------------------------------------------------ issue 23 (items 11-15)
def _cli_limited(*args, memory=4 * 2**30, timeout=180):
    """``kdgc sweep ARGS`` with its address space limited to ``memory`` [bytes]: a spec
    built point by point fails fast with a MemoryError instead of taking the machine's
    memory."""
    import resource

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (memory, memory))

    return subprocess.run([KDGC, "sweep", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, preexec_fn=limit)


def test_a_huge_spec_is_refused_from_its_count_before_a_point_is_built(tmp_path,
                                                                       monkeypatch):
    # (just over the limit: on a spec that is not refused, 10^6 points build in seconds)
    axes = {"gains.K_F": [float(v) for v in range(1001)],
            "contact.stiffness": [float(v) for v in range(1000)]}
    with pytest.raises(sweep.SpecError) as exc:
        sweep.load_spec({"task": "paper-hybrid", "grid": axes})
    msg = str(exc.value)
    assert "1,001,000 points (1001 values of gains.K_F × 1000 values of contact.stiffness)" \
        in msg
    assert "max_points = 1,000,000" in msg and "max_points = 1001000 at the top" in msg
    # 8 settings of 60 values, 10^12 samples: refused by the CLI (in a process whose
    # memory is limited to 4 GiB), nothing created
    names = ("K_P", "D_P", "I_P", "K_F", "I_F", "K_n", "I_n", "D_v")
    grid = "".join(f'"gains.{g}" = [{", ".join(f"{v}.0" for v in range(60))}]\n'
                   for g in names)
    for name, text, count in (
            ("grid", f'task = "paper-hybrid"\n[grid]\n{grid}', f"{60 ** 8:,} points (60 "
                                                                f"values of gains.K_P × "),
            ("random", 'task = "paper-hybrid"\n[random]\nsamples = 1000000000000\n'
                       '"contact.friction" = [0.0, 0.5]\n',
             "1,000,000,000,000 points (1000000000000 random samples)")):
        spec = tmp_path / f"{name}.toml"
        spec.write_text(text)
        r = _cli_limited(spec, "--out", tmp_path / name, "--workers", "0")
        assert r.returncode == 2, r.stderr[-2000:]
        assert count in r.stderr and "max_points" in r.stderr
        assert "Traceback" not in r.stderr and not (tmp_path / name).exists()
    # the limit is the user's to raise; it does not define the points (nor the hash)
    small = {"task": "paper-hybrid", "duration": 0.01,
             "grid": {"gains.K_F": [5.0, 10.0, 20.0], "contact.stiffness": [1e4, 1e5]}}
    with pytest.raises(sweep.SpecError, match="6 points .* more than max_points = 5"):
        sweep.load_spec({**small, "max_points": 5})
    with pytest.raises(sweep.SpecError, match="max_points must be an integer >= 1"):
        sweep.load_spec({**small, "max_points": 0})
    assert sweep.load_spec({**small, "max_points": 6}).hash == sweep.load_spec(small).hash
    # a sweep run with a raised limit reads back from its folder (rerun, --plots-only)
    monkeypatch.setattr(sweep.spec, "MAX_POINTS", 4)
    with pytest.raises(sweep.SpecError, match="more than max_points = 4"):
        sweep.load_spec(small)
    out = tmp_path / "raised"
    res = sweep.run({**small, "max_points": 6}, out, workers=0, progress=False, plots=False)
    assert res.ran == 6
    assert sweep.spec_of(out).count == 6
    assert sweep.rerun(out, 5)["peak_force"] == res.table.at[5, "peak_force"]


def test_a_folder_of_other_files_is_not_overwritten(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "results.csv").write_text("my,own\n1,2\n")
    (mine / "best.md").write_text("my notes\n")
    spec = {"task": "paper-hybrid", "duration": 0.01, "grid": {"gains.K_F": [5.0, 10.0]}}
    for resume in (False, True):
        with pytest.raises(kdgc.ConfigurationError) as exc:
            sweep.run(spec, mine, workers=0, progress=False, resume=resume)
        msg = str(exc.value)
        assert "is not empty (best.md, results.csv)" in msg and "holds no sweep" in msg
        assert "new or empty folder" in msg
    assert (mine / "results.csv").read_text() == "my,own\n1,2\n"
    assert sorted(p.name for p in mine.iterdir()) == ["best.md", "results.csv"]
    toml = tmp_path / "s.toml"
    toml.write_text('task = "paper-hybrid"\nduration = 0.01\n[grid]\n"gains.K_F" = [5.0]\n')
    r = _cli(toml, "--out", mine, "--workers", "0", "--no-progress")
    assert r.returncode == 2 and "holds no sweep" in r.stderr, r.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    res = sweep.run(spec, empty, workers=0, progress=False, plots=False)
    assert res.ran == 2 and (empty / "results.csv").exists()


def test_spec_refuses_durations_that_are_not_whole_periods_and_bad_gains():
    base = {"task": "paper-hybrid", "grid": {"gains.K_F": [5.0, 10.0]}}
    _refused({**base, "duration": 0.25, "grid": {"dt": [1e-3, 0.1]}},
             r"point 1: duration = 0.25 s \(duration at the top of the spec\) with dt = 0.1 s "
             r"\(\[grid\] 'dt'\): duration 0.25 s is not a multiple of dt = 0.1 s; every such "
             r"point would be an error row.*\(e.g. 0.2 s\)")
    _refused({**base, "fixed": {"dt": 7e-3}},  # the task's 1.5 s
             r"duration = 1.5 s \(the task's default duration\) with dt = 0.007 s "
             r"\(\[fixed\] 'dt'\)")
    _refused({**base, "grid": {"duration": [0.1, 0.1005]}}, r"\[grid\] 'duration'")
    _refused({**base, "random": {"samples": 3, "duration": [0.1, 0.2]}},
             r"\[random\] 'duration'.*not a multiple")
    _refused({**base, "duration": 5e-4}, r"0.0005 s is not a multiple of dt = 0.001 s")
    _refused({"task": "panda-table", "random": {"samples": 2, "dt": [1e-3, 2e-3]}},
             "not a multiple")
    # gains: the gains class's own range, in every section
    _refused({**base, "grid": {"gains.K_F": [5.0, -1.0]}},
             r"\[grid\] 'gains.K_F': -1.0 is out of range: HybridGains.K_F must be >= 0")
    _refused({**base, "fixed": {"gains.D_P": -50.0}}, r"\[fixed\] 'gains.D_P'.*>= 0 \[1/s\]")
    _refused({**base, "random": {"samples": 2, "gains.I_F": [-1.0, 1.0]}},
             r"\[random\] 'gains.I_F'")
    _refused({"task": "paper-impedance", "grid": {"gains.M_P": [1.0, 0.0]}},
             r"ImpedanceParams.M_P must be > 0 \[kg\]")
    _refused({"task": "panda-table-impedance", "random": {
        "samples": 2, "gains.D_n": {"choices": [1.0, -2.0]}}}, "D_n must be > 0")
    # what divides is accepted (0.3 s is 300 periods of 1 ms and 100 of 3 ms)
    ok = sweep.load_spec({**base, "duration": 0.3, "grid": {"dt": [1e-3, 3e-3],
                                                            "gains.K_F": [0.0, 5.0]}})
    assert ok.count == 4


def test_a_task_calling_sys_exit_is_an_error_row_of_a_serial_sweep(tmp_path):
    (tmp_path / "exiting.py").write_text(
        "import sys\n"
        "import kdgc\n"
        "from kdgc.experiments.paper import paper_setup\n"
        "def run(settings, seed):\n"
        "    if settings['gain'] < 0:\n"
        "        sys.exit(3)\n"
        "    robot, ctrl, contact = paper_setup('hybrid')\n"
        "    return kdgc.simulate(robot, ctrl, contact, duration=settings['duration'])\n")
    spec = tmp_path / "s.toml"
    spec.write_text('task = "exiting:run"\nduration = 0.02\n[grid]\ngain = [-1.0, 1.0]\n')
    r = _cli(spec, "--out", tmp_path / "o", "--workers", "0", "--no-progress")
    assert r.returncode == 0, (r.returncode, r.stderr)
    assert "2 run now (serial)" in r.stdout and "1 raised" in r.stdout
    df = sweep.load(tmp_path / "o")
    assert df.at[0, "error"] == "SystemExit: 3 (the task called sys.exit(3))"
    assert df.at[1, "error"] == "" and df.at[1, "peak_force"] > 0
    assert sweep.rerun(tmp_path / "o", 0)["error"] == df.at[0, "error"]


def test_a_local_cluster_sweep_loads_the_cached_step_quietly_and_keeps_sys_exit_a_row(
        tmp_path):
    """Workers that load the compiled step from numba's cache say nothing about compiling
    (before, a load slower than 1 s, as when workers start together, printed "compiling"
    once per worker); a task's sys.exit() on a worker is the same row as in a serial
    sweep."""
    from kdgc.control.backend import compiled_step

    compiled_step()  # (the cache is written: the workers only load it)
    (tmp_path / "exiting.py").write_text(
        "import sys\n"
        "import kdgc\n"
        "from kdgc.experiments.paper import paper_setup\n"
        "def run(settings, seed):\n"
        "    if settings['gain'] < 0:\n"
        "        sys.exit(3)\n"
        "    robot, ctrl, contact = paper_setup('hybrid')\n"
        "    return kdgc.simulate(robot, ctrl, contact, duration=settings['duration'])\n")
    spec = tmp_path / "s.toml"
    spec.write_text('task = "exiting:run"\nduration = 0.02\n'
                    '[grid]\ngain = [-1.0, 1.0, 2.0, -2.0]\n')
    r = _cli(spec, "--out", tmp_path / "o", "--workers", "2", "--no-progress", "--no-plots")
    assert r.returncode == 0, r.stderr
    assert "4 run now (2 workers)" in r.stdout and "2 raised" in r.stdout
    assert "compiling the control step" not in r.stderr, r.stderr
    df = sweep.load(tmp_path / "o")
    assert df["error"].tolist() == ["SystemExit: 3 (the task called sys.exit(3))", "", "",
                                    "SystemExit: 3 (the task called sys.exit(3))"]


def test_the_compile_notice_is_printed_when_numba_compiles_only(capsys):
    from numba import njit

    from kdgc.control.backend import _compile_notice

    with _compile_notice():
        pass  # nothing compiled (a load from the disk cache compiles nothing either)
    assert capsys.readouterr().err == ""
    with _compile_notice():
        assert njit(lambda x: x + 1)(1) == 2  # compiled now
        assert njit(lambda x: x + 2)(1) == 3
    err = capsys.readouterr().err
    assert err.count("kdgc: compiling the control step") == 1


def _tick_labels(axis):
    return [t.get_text() for t in axis.get_ticklabels()]


def test_grid_axes_have_a_tick_at_every_value():
    import numpy as np
    import pandas as pd

    from kdgc.sweep import plots

    kf = [1.0, 2.0, 3.0, 5.0, 7.0, 10.0, 15.0, 20.0, 30.0, 50.0, 70.0, 100.0, 150.0, 200.0]
    k = [1e3, 1e4, 1e5, 1e6]
    df = pd.DataFrame([{"gains.K_F": a, "contact.stiffness": b, "force_err_max": a * 1e-6 * b,
                        "predicted_stable": 1.0, "diverged": False, "error": "", "ok": True}
                       for a in kf for b in k])
    for fig in (plots.stability_map(df, "contact.stiffness", "gains.K_F"),
                plots.heatmap(df, "contact.stiffness", "gains.K_F", "force_err_max")):
        ax = fig.axes[0]
        assert ax.get_yscale() == "log" and ax.get_xscale() == "log"
        assert np.allclose(ax.get_yticks(), kf) and np.allclose(ax.get_xticks(), k)
        assert _tick_labels(ax.yaxis) == [f"{v:g}" for v in kf]  # every row says its K_F
        assert _tick_labels(ax.xaxis) == ["1000", "1e4", "1e5", "1e6"]
        assert len(ax.yaxis.get_minorticklocs()) == 0  # (no 6×10^1 between the values)
    # less than a decade: the values, not matplotlib's 3×10^1, 4×10^1, 6×10^1
    sub = df[df["gains.K_F"].between(20.0, 70.0)]
    ax = plots.heatmap(sub, "contact.stiffness", "gains.K_F", "force_err_max").axes[0]
    assert _tick_labels(ax.yaxis) == ["20", "30", "50", "70"]
    assert len(ax.yaxis.get_minorticklocs()) == 0
    # a long axis: a tick at each of its 60 values, every third labelled
    many = pd.DataFrame([{"gains.K_F": float(a), "contact.stiffness": b,
                          "force_err_max": 1.0, "predicted_stable": 1.0, "diverged": False,
                          "error": "", "ok": True} for a in range(1, 61) for b in k])
    ax = plots.stability_map(many, "contact.stiffness", "gains.K_F").axes[0]
    labels = _tick_labels(ax.yaxis)
    assert len(ax.get_yticks()) == 60 and labels[::3] == [f"{v:g}" for v in range(1, 61, 3)]
    assert set(labels) - set(labels[::3]) == {""}
    # one swept setting: the line plot's ticks at its values too
    one = pd.DataFrame({"gains.K_F": kf, "force_err_max": np.linspace(0, 1, len(kf)),
                        "diverged": False})
    ax = plots.line_plot(one, "gains.K_F", "force_err_max").axes[0]
    assert _tick_labels(ax.xaxis) == [f"{v:g}" for v in kf]
