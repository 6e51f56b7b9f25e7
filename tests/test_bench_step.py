"""benchmarks/bench_step.py times each controller as it runs in a loop (t advancing by dt
every call), not at a repeated t (where the default tangential observer would restart on
the sensor in every timed call)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

import kdgc

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_step.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_step", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class Recorder:
    """A controller stand-in that records the times it is called at."""

    def __init__(self, dt):
        self.dt, self.times = dt, []

    def __call__(self, t, q, v, f):
        self.times.append(t)
        return np.zeros(3)


def test_timed_calls_advance_t_by_dt(bench):
    fast, slow = Recorder(1e-3), Recorder(4e-3)
    cases = {"a": (fast, np.zeros(2), None), "b": (slow, np.zeros(2), lambda: None)}
    fns, own = bench.step_fns(cases, np.zeros(3), np.zeros(3), t0=0.5)
    assert set(fns) == {"a", "b", "b (the callable alone)"}
    assert own == {"b": "b (the callable alone)"}
    for _ in range(1000):
        fns["a"]()
    for _ in range(5):
        fns["b"]()
    for rec in (fast, slow):
        t = np.array(rec.times)
        assert t[0] == 0.5  # the compile call
        np.testing.assert_allclose(np.diff(t), rec.dt, rtol=1e-9)  # one period each call


def test_the_default_controller_is_timed_on_its_observer(bench):
    """Stepped by the benchmark, the paper's controller gives the τ of a control loop at
    t_k = t0 + k dt: the tangential observer runs (at a fixed t it would not)."""
    robot, ctrl, _ = kdgc.experiments.paper_setup("hybrid", tangential=kdgc.TangentialEstimate())
    _, loop, _ = kdgc.experiments.paper_setup("hybrid", tangential=kdgc.TangentialEstimate())
    _, sensor, _ = kdgc.experiments.paper_setup("hybrid", tangential=None)
    q, v, f = robot.q0, np.array([0.1, -0.2, 0.3]), np.array([12.0, 3.0])
    fns, _ = bench.step_fns({"c": (ctrl, f, None)}, q, v, t0=0.5)
    timed = [fns["c"]() for _ in range(5)]
    looped = [loop(0.5 + k * 1e-3, q, v, f) for k in range(6)][1:]
    raw = [sensor(0.5 + k * 1e-3, q, v, f) for k in range(6)][1:]
    np.testing.assert_array_equal(timed, looped)
    assert np.abs(np.array(timed[1:]) - np.array(raw[1:])).max() > 1e-6  # not the sensor
