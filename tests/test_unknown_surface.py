"""An unknown surface (kdgc.UnknownSurface, docs/unknown_surface.md): the normal estimated
online from the friction-corrected force and the tip's velocity.

* the compiled step against the numpy reference (τ and the estimate's diagnostics to
  1e-10), both laws, the Panda's "position" and "pose" tasks, over a sequence that goes
  from free space to contact at rest to sliding (and the estimate does move in it);
* the kernel alone: friction along the slip does not bias the estimate (any μ), while the
  raw force is off by atan μ; at rest the estimate holds;
* Ė_F is the estimate's own rate: n̂[k+1] − n̂[k] = dt ṅ̂[k] in a closed-loop run;
* the acceptance runs (kdgc.experiments.unknown_surface): tilted plane at μ = 0.6, the
  cylinder slid around at μ = 0.3, a 20° wrong guess recovered, the flat-plane ablation
  failing, and two runs on MuJoCo (the tilted plane, the sinusoid);
* the configuration errors, and reset().
"""

from __future__ import annotations

import numpy as np
import pytest

import kdgc
from kdgc.control import _normal_kernel as NK
from kdgc.experiments import unknown_surface as US

DT = 1e-3
GUESS = np.array([0.0, 0.0, -1.0])


def _tilted(angle_deg: float, axis=(1.0, 0.0, 0.0)) -> np.ndarray:
    """The guess turned by angle_deg about ``axis`` (unit)."""
    a, u = np.radians(angle_deg), np.asarray(axis, dtype=float)
    return np.cos(a) * GUESS + np.sin(a) * np.cross(u, GUESS)


def _angle(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b))


# ------------------------------------------------------------------ the two steps
_ROBOTS: dict = {}


def _robot(task):
    if task not in _ROBOTS:
        _ROBOTS[task] = kdgc.load_robot("panda", task=task, load_visuals=False)
    return _ROBOTS[task]


def _controller(robot, law, backend, **surface):
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    pos = kdgc.Quintic(s0.p, s0.p + [0.03, -0.02, 0.0], 0.05)
    if robot.task == "pose":
        pos = kdgc.HoldOrientation(pos, s0.R)
    surf = kdgc.UnknownSurface(**surface)
    if law == "hybrid":
        return kdgc.HybridController(robot, surf, kdgc.HybridGains(I_n=3.0, D_v=100.0),
                                     position=pos, force=kdgc.ConstantReference([8.0]),
                                     null=kdgc.Manipulability(10.0), backend=backend)
    return kdgc.ImpedanceController(robot, surf, position=pos,
                                    null=kdgc.Manipulability(10.0), backend=backend)


#: the calls of the parity sequence: t = k dt, with one repeated instant and one late
#: call at the end; the phases: free space (k < 5), contact at rest (5 ≤ k < 9), sliding
FREE, REST = 5, 9
TIMES = [k * DT for k in range(30)] + [29 * DT, 31 * DT, 32 * DT]
#: the force in contact: along a normal 20° off the guess (the estimate has somewhere to go)
N_CONTACT = _tilted(20.0, [0.6, 0.8, 0.0])


def _states(robot, seed):
    """The (t, q, v, f) of the parity sequence (the same for both controllers)."""
    rng = np.random.default_rng(seed)
    out = []
    for k, t in enumerate(TIMES):
        q = robot.q0 + 0.05 * rng.normal(size=robot.nq)
        v = 0.3 * rng.normal(size=robot.nv)
        f = np.zeros(robot.task_dim)
        if k < FREE:
            f[:3] = 0.1 * rng.normal(size=3)  # n̂ᵀf well below the threshold (1 N)
        else:
            f[:3] = 8.0 * N_CONTACT + 0.5 * rng.normal(size=3)
            if k < REST:
                v[:] = 0.0  # in contact at rest: the estimate holds
        if robot.task_dim == 6:
            f[3:] = 0.2 * rng.normal(size=3)
        out.append((t, q, v, f))
    return out


@pytest.mark.filterwarnings("ignore:the arm does not move as commanded")  # (random states)
@pytest.mark.parametrize("task", ["position", "pose"])
@pytest.mark.parametrize(("law", "surface"), [
    ("hybrid", {}),
    ("hybrid", {"plan_view": False, "settle": 0.005}),
    ("impedance", {}),
    ("impedance", {"guess": [0.2, 0.1, -1.0], "bandwidth": 40.0}),
])
def test_compiled_step_equals_reference(task, law, surface):
    robot = _robot(task)
    ref = _controller(robot, law, "numpy", **surface)
    comp = _controller(robot, law, "numba", **surface)
    assert ref.step_path == "reference" and comp.step_path == "compiled"
    guess = ref.surface.guess
    nh, contact = [], []
    for k, (t, q, v, f) in enumerate(_states(robot, 7)):
        ta, tb = ref(t, q, v, f), comp(t, q, v, f)
        assert np.linalg.norm(ta - tb) <= 1e-10 * np.linalg.norm(ta), k
        da, db = ref.diagnostics, comp.diagnostics
        for key in ("normal_hat", "normal_rate", "normal_confidence"):
            x, y = np.asarray(da[key], float), np.asarray(db[key], float)
            assert x.shape == y.shape
            assert np.linalg.norm(x - y) <= 1e-10 * max(np.linalg.norm(x), 1e-3), (k, key)
        nh.append(np.asarray(da["normal_hat"], float).copy())
        contact.append(float(np.ravel(da["normal_confidence"])[0]))
        s = robot.compute(q, v)
        if k < FREE:  # free space: the guess, no rate
            np.testing.assert_array_equal(da["normal_hat"], guess)
            np.testing.assert_array_equal(da["normal_rate"], 0.0)
        elif k < REST:  # in contact at rest: the estimate holds, no confidence
            assert np.linalg.norm(s.pdot[:3]) == 0.0
            np.testing.assert_allclose(da["normal_hat"], guess, atol=1e-15)
            assert float(np.ravel(da["normal_confidence"])[0]) == 0.0
    nh = np.array(nh)
    # the sequence is not trivial: the estimate leaves the guess once sliding, toward the
    # force's direction (the measurement is the force less its part along a random ṗ)
    assert _angle(nh[-1], guess) > np.radians(2.0)
    assert max(contact) > 0.3
    assert np.all(np.abs(np.linalg.norm(nh, axis=1) - 1.0) < 1e-12)


# ------------------------------------------------------------------ the kernel alone
_start, _estimate, _plan = NK.make(lambda f: f)
#: the true normal of the kernel tests: 25° from the guess
N_TRUE = _tilted(25.0)


def _slip_direction(n):
    """A unit tangent of n, not along either axis of the tilt."""
    t1 = np.cross(n, [1.0, 0.0, 0.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    return np.cos(0.7) * t1 + np.sin(0.7) * t2


def _slide(mu, steps=1001, speed=0.05, fn=10.0, S=None, P=None, t0=0.0):
    """The kernel over ``steps`` periods of 1 ms: the tip sliding along a tangent of N_TRUE
    at ``speed``, the force the robot applies f = f_n n + μ f_n ṗ/‖ṗ‖ (Coulomb friction
    along the slip). (state, last output, the force)."""
    if P is None:
        P = kdgc.UnknownSurface(guess=GUESS).block()
    u = _slip_direction(N_TRUE)
    pdot = speed * u
    f = fn * N_TRUE + mu * fn * u
    p = np.array([0.45, -0.15, 0.39])
    if S is None:
        S = np.zeros(NK.NSTATE)
        _start(P, 0, S, 0, p)
    out = np.zeros(NK.NOUT)
    for k in range(steps):
        _estimate(P, 0, S, 0, t0 + k * DT, p, pdot, f, DT, out)
        p = p + DT * pdot
    return S, out, f


def test_friction_along_the_slip_does_not_bias_the_estimate():
    S0, _, _ = _slide(0.0)
    assert _angle(S0[NK.S_N:NK.S_N + 3], GUESS) == pytest.approx(np.radians(25.0), abs=1e-5)
    for mu in (0.0, 0.3, 0.6):
        S, out, f = _slide(mu)
        n_hat = S[NK.S_N:NK.S_N + 3]
        assert abs(np.linalg.norm(n_hat) - 1.0) < 1e-12
        assert _angle(n_hat, N_TRUE) < 1e-6, mu  # 1 s at ω = 30 rad/s from 25° off
        # the same estimate as without friction: the correction removes it exactly
        np.testing.assert_allclose(n_hat, S0[NK.S_N:NK.S_N + 3], atol=1e-12)
        assert out[NK.O_IN] == 1.0 and out[NK.O_CONF] > 0.95
        # the raw force is off the normal by atan μ
        assert _angle(f, N_TRUE) == pytest.approx(np.arctan(mu), abs=1e-12)


def test_at_rest_the_estimate_holds():
    P = kdgc.UnknownSurface(guess=GUESS).block()
    S, _, _ = _slide(0.3, steps=40, P=P)  # part way from the guess: C ≠ 0, n̂ moving
    n_before, C_before = S[NK.S_N:NK.S_N + 3].copy(), S[NK.S_C:NK.S_C + 9].copy()
    assert _angle(n_before, GUESS) > np.radians(1.0)
    assert np.abs(C_before).max() > 0.0
    p = np.array([0.45, -0.14, 0.39])
    f = 10.0 * N_TRUE + 3.0 * _slip_direction(N_TRUE)  # static friction: any direction
    out = np.zeros(NK.NOUT)
    for k in range(500):
        _estimate(P, 0, S, 0, 0.04 + k * DT, p, np.zeros(3), f, DT, out)
        np.testing.assert_array_equal(out[NK.O_N:NK.O_N + 3], n_before)
        np.testing.assert_array_equal(out[NK.O_RATE:NK.O_RATE + 3], 0.0)
        assert out[NK.O_CONF] == 0.0 and out[NK.O_IN] == 1.0
    np.testing.assert_array_equal(S[NK.S_N:NK.S_N + 3], n_before)
    np.testing.assert_array_equal(S[NK.S_C:NK.S_C + 9], C_before)


# ------------------------------------------------------------------ closed loop
_RUNS: dict = {}


#: the tilted plane's slide in these tests [m] (0.1 m up the slope, 2.8 s; the full 0.3 m of
#: the issue's matrix is benchmarks/unknown_surface.py)
TILTED_LENGTH = 0.1


def _run(*args, **kwargs):
    """kdgc.experiments.unknown_surface.run, once per module for each set of arguments (the
    tilted plane's slide TILTED_LENGTH long)."""
    if args[0] == "tilted":
        kwargs.setdefault("length", TILTED_LENGTH)
    key = (args, tuple(sorted(kwargs.items())))
    if key not in _RUNS:
        _RUNS[key] = US.run(*args, **kwargs)
    return _RUNS[key]


def _meets(m):
    A = US.ACCEPTANCE
    return {key: (m[key], A[key]) for key in ("angle_mean_deg", "angle_p95_deg",
                                              "force_rms", "distance_max")
            if not m[key] <= A[key]}


#: the runs warn of their impact's force peak (up to 25 N against a bound of 15 N)
RUN_WARNINGS = ("ignore:the contact force peaked", "ignore:the tip lost the contact")


@pytest.mark.slow
@pytest.mark.filterwarnings(*RUN_WARNINGS)
def test_the_estimate_rate_is_its_own_derivative():
    """Ė_F = ṅ̂: in the run, n̂[k+1] = normalize(n̂[k] + dt ṅ̂[k]), so n̂[k+1] − n̂[k] =
    dt ṅ̂[k] up to the normalisation, O(dt² ‖ṅ̂‖²)."""
    res, _ = _run("cylinder_around", 0.3)
    D = res.diagnostics
    nh, rate = np.asarray(D["normal_hat"]), np.asarray(D["normal_rate"])
    inc = np.ravel(D["in_contact"]) > 0.5
    dt = np.diff(res.t)
    np.testing.assert_allclose(dt, DT, rtol=1e-9)
    delta, pred = nh[1:] - nh[:-1], DT * rate[:-1]
    nd, err = np.linalg.norm(delta, axis=1), np.linalg.norm(delta - pred, axis=1)
    # exactly the update: the normalised Euler step
    a = nh[:-1] + DT * rate[:-1]
    np.testing.assert_allclose(nh[1:], a / np.linalg.norm(a, axis=1)[:, None], atol=1e-12)
    # to first order: the rate is the difference quotient (a zero or halved rate: 1, 0.5)
    moving = nd > 1e-7
    assert moving.sum() > 2000  # the estimate turns all along the slide around the cylinder
    assert np.all(err <= 0.51 * np.linalg.norm(pred, axis=1) ** 2 + 1e-13)
    assert np.max(err[moving] / nd[moving]) < 0.02
    assert np.median(err[moving] / nd[moving]) < 1e-3
    # the rate is tangent (ṅ̂ ⊥ n̂) and zero out of contact
    assert np.abs(np.einsum("ij,ij->i", nh, rate)).max() < 1e-9
    np.testing.assert_array_equal(rate[~inc], 0.0)


@pytest.mark.slow
@pytest.mark.filterwarnings(*RUN_WARNINGS)
def test_the_estimate_rate_is_the_surface_normal_rate():
    """Around the cylinder (r = 0.1 m at 5 cm/s in plan) the true normal turns at about
    0.5 rad/s: with a noise-free sensor, ṅ̂ (the Ė_F the law uses) is that rate, carried
    by the learnt shape C ṗ (a zero or halved Ė_F is off by 0.5 or 0.25 rad/s)."""
    res, _ = _run("cylinder_around", 0.3, noise=0.0)
    rate = np.asarray(res.diagnostics["normal_rate"])
    c = US.case("cylinder_around", res.p[0])
    n_true = np.array([c.surface.split(p).E_F[:, 0] for p in res.p])
    true_rate = np.gradient(n_true, DT, axis=0)
    slide = (res.t > 0.6) & (res.t < 2.6)
    speed = np.linalg.norm(true_rate[slide], axis=1)
    assert speed.min() > 0.45
    err = np.linalg.norm(rate[slide] - true_rate[slide], axis=1)
    assert err.max() < 0.15 and np.median(err) < 0.01, (err.max(), np.median(err))


@pytest.mark.slow
@pytest.mark.filterwarnings(*RUN_WARNINGS)
@pytest.mark.parametrize(("name", "mu", "kappa"), [("cylinder_around", 0.3, 10.0),
                                                    ("tilted", 0.6, 0.0)])
def test_the_curvature_is_learnt_from_the_path(name, mu, kappa):
    """diagnostics["curvature"], −ṗᵀCṗ/‖ṗ‖², is the normal curvature along the slide: 1/R
    around a cylinder of radius 0.1 m (within 15 %: it is still learning), 0 on a plane."""
    res, m = _run(name, mu)
    k = np.ravel(res.diagnostics["curvature"])
    length = TILTED_LENGTH if name == "tilted" else US.case(name, res.p[0]).length
    end = length / US.SPEED + US.BLEND
    w = (res.t > m["contact_time"] + 0.5) & (res.t < end - US.BLEND)
    assert w.sum() > 1000
    slow = np.linalg.norm(res.pdot[:, :3], axis=1) < kdgc.UnknownSurface().slip_speed
    assert np.all(k[slow] == 0.0)  # (below the slip speed the direction is the noise's)
    assert abs(np.mean(k[w]) - kappa) < max(0.15 * kappa, 0.05)
    assert np.all(k[np.ravel(res.diagnostics["in_contact"]) < 0.5] == 0.0)


@pytest.mark.slow
@pytest.mark.filterwarnings(*RUN_WARNINGS)
@pytest.mark.parametrize(("name", "mu"), [("tilted", 0.6), ("cylinder_around", 0.3)])
def test_acceptance(name, mu):
    res, m = _run(name, mu)
    assert not _meets(m), _meets(m)
    assert m["force_min"] > 0.0  # no loss of contact
    assert res.meta["complete"]


@pytest.mark.slow
@pytest.mark.filterwarnings(*RUN_WARNINGS)
def test_a_wrong_guess_is_recovered():
    res, m = _run("tilted", 0.3, guess_error=20)
    D = res.diagnostics
    ic = int(np.flatnonzero(np.ravel(D["in_contact"]) > 0.5)[0])
    n_true = US.case("tilted", res.p[0]).surface.split(res.p[ic]).E_F[:, 0]
    assert _angle(D["normal_hat"][ic], n_true) > np.radians(30.0)  # where it started
    assert m["angle_at_settle_deg"] < US.ACCEPTANCE["guess_recovered_deg"]
    assert not _meets(m), _meets(m)


@pytest.mark.slow
@pytest.mark.filterwarnings(*RUN_WARNINGS)
def test_the_flat_ablation_fails():
    """The controller given the guess's flat plane as if it were the surface: the force
    is off (a tilted plane pushed along a horizontal one): run("tilted", 0.3, flat=True)
    over its first 1.5 s (its error is steady from the contact on: 3.9 N RMS)."""
    robot, ctrl, contact, q0, _, c, sensor, guess = US.setup("tilted", 0.3, flat=True)
    assert isinstance(ctrl.surface, kdgc.Plane)
    res = kdgc.simulate(robot, ctrl, contact, q0=q0, duration=1.5, sensor=sensor)
    m = US.metrics(res, c, guess)
    assert m["contact_time"] is not None and "angle_mean_deg" not in m
    assert m["force_rms"] > US.ACCEPTANCE["force_rms"]


@pytest.mark.slow
@pytest.mark.filterwarnings(*RUN_WARNINGS)
def test_acceptance_on_mujoco():
    pytest.importorskip("mujoco")
    res, m = _run("tilted", 0.3, engine="mujoco")
    assert res.meta["engine"] == "mujoco"
    assert not _meets(m), _meets(m)
    assert m["force_min"] > 0.0


@pytest.mark.slow
@pytest.mark.filterwarnings(*RUN_WARNINGS)
def test_the_sinusoid_on_mujoco():
    """The waves (1 cm, 10 cm period; a HeightField, whose contact MuJoCo takes from the
    smooth surface), 12 cm across them at μ = 0.3: within every bound (on MuJoCo's own
    height field, its facets, the contact was lost: docs/unknown_surface.md)."""
    pytest.importorskip("mujoco")
    res, m = _run("sine", 0.3, engine="mujoco", length=0.12)
    assert res.meta["engine"] == "mujoco" and res.meta["height_field"] == "smooth"
    assert not _meets(m), _meets(m)
    assert m["force_min"] > 9.0


# ------------------------------------------------------------------ errors, reset
@pytest.mark.parametrize(("kwargs", "error", "hint"), [
    ({"guess": [0.0, -1.0]}, kdgc.SurfaceMismatch, "3-D"),
    ({"guess": [0.0, 0.0, 0.0]}, kdgc.ConfigurationError, "non-zero"),
    ({"bandwidth": -20.0}, kdgc.ConfigurationError, "> 0"),
    ({"bandwidth": 0.0}, kdgc.ConfigurationError, "> 0"),
    ({"threshold": -1.0}, kdgc.ConfigurationError, "> 0"),
    ({"slip_speed": 0.0}, kdgc.ConfigurationError, "> 0"),
    ({"settle": -0.01}, kdgc.ConfigurationError, ">= 0"),
    ({"bandwidth": True}, kdgc.ConfigurationError, "number"),
    ({"plan_view": 1}, kdgc.ConfigurationError, "True or False"),
    ({"plan_view": "yes"}, kdgc.ConfigurationError, "True or False"),
])
def test_configuration_errors(kwargs, error, hint):
    with pytest.raises(error) as info:
        kdgc.UnknownSurface(**kwargs)
    assert isinstance(info.value, kdgc.KdgcError)
    msg = str(info.value)
    assert "UnknownSurface" in msg and hint in msg and next(iter(kwargs)) in msg


def test_the_planar_task_is_refused():
    robot = kdgc.load_robot("planar3")
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    with pytest.raises(kdgc.SurfaceMismatch, match="3-D") as info:
        kdgc.HybridController(robot, kdgc.UnknownSurface(),
                              position=kdgc.ConstantReference(s0.p),
                              force=kdgc.ConstantReference([5.0]))
    assert isinstance(info.value, kdgc.KdgcError)
    assert "2 position coordinates" in str(info.value)


def test_the_planar_refusal_names_the_tasks_that_work():
    robot = kdgc.load_robot("planar3")
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    with pytest.raises(kdgc.SurfaceMismatch) as info:
        kdgc.HybridController(robot, kdgc.UnknownSurface(),
                              position=kdgc.ConstantReference(s0.p),
                              force=kdgc.ConstantReference([5.0]))
    msg = str(info.value)
    assert "2-D points" not in msg and "'position'" in msg


@pytest.mark.filterwarnings("ignore:the arm does not move as commanded")
@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("law", ["hybrid", "impedance"])
def test_reset_starts_the_estimate_again_from_the_guess(law, backend):
    robot = _robot("position")
    guess = np.array([0.1, -0.2, -1.0]) / np.linalg.norm([0.1, -0.2, -1.0])
    ctrl = _controller(robot, law, backend, guess=guess)
    states = _states(robot, 11)
    for t, q, v, f in states:
        ctrl(t, q, v, f)
    assert _angle(ctrl.diagnostics["normal_hat"], guess) > np.radians(2.0)
    ctrl.reset()
    # the first step after reset, in contact and sliding: the estimate used is the guess
    t, q, v, f = states[-1]
    ctrl(0.0, q, v, f)
    assert float(np.ravel(ctrl.diagnostics["normal_confidence"])[0]) == 0.0  # settle: w = 0
    np.testing.assert_allclose(ctrl.diagnostics["normal_hat"], guess, rtol=0, atol=1e-15)
    # and the run after it repeats the first one
    fresh = _controller(robot, law, backend, guess=guess)
    ctrl.reset()
    for t, q, v, f in states:
        np.testing.assert_array_equal(ctrl(t, q, v, f), fresh(t, q, v, f))
        np.testing.assert_array_equal(ctrl.diagnostics["normal_hat"],
                                      fresh.diagnostics["normal_hat"])


@pytest.mark.slow
@pytest.mark.filterwarnings(*RUN_WARNINGS)
def test_the_cli_runs_a_surface_unknown_and_known(tmp_path, capsys):
    """``kdgc unknown sphere --length 0.05``: the controller given no surface and given the
    ball, each run's files, its acceptance table (the bounds of the issue), and the
    side-by-side figure; a bad --mu is refused before any run."""
    import json

    from kdgc import cli

    assert cli.main(["unknown", "sphere", "--length", "0.05", "--out", str(tmp_path),
                     "--no-html", "--no-progress", "--strict"]) == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert set(metrics) == {"sphere_unknown", "sphere_known"}
    assert metrics["sphere_unknown"]["angle_mean_deg"] <= US.ACCEPTANCE["angle_mean_deg"]
    assert "angle_mean_deg" not in metrics["sphere_known"]
    for name in ("sphere_unknown.png", "sphere_unknown.npz", "sphere_known.png",
                 "sphere_side_by_side.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    res = kdgc.SimulationResult.load(tmp_path / "sphere_unknown.npz")
    assert all(row["passed"] for row in res.meta["acceptance"].values())
    out = capsys.readouterr().out
    assert "angle_p95_deg" in out and "side by side" in out
    assert cli.main(["unknown", "--mu", "-1", "--out", str(tmp_path)]) == 2
    assert "--mu must be" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.filterwarnings(*RUN_WARNINGS)
def test_the_run_figure_draws_the_true_penetration():
    """plot_run's panel (c) of a run on an UnknownSurface: the true surface's penetration
    φ/‖∇φ‖ (1 cm out at the start, 0.1 mm in once pressing), not the estimate's φ (which
    grows with the approach before the first contact)."""
    from kdgc.experiments import plot_run

    res, m = _run("tilted", 0.3, engine="mujoco")
    fig = plot_run(res)
    ax = fig.axes[2]  # (c), below (a)
    assert "the true one" in ax.get_title()
    y = ax.get_lines()[0].get_ydata()  # [mm]
    true = np.array([res.surface.phi(p)[0] / np.linalg.norm(res.surface.jacobian(p)[0])
                     for p in res.p])
    np.testing.assert_allclose(y, 1e3 * true, atol=1e-9)
    assert y[0] < -5.0 and 0.05 < y[-1] < 0.2  # (the estimate's φ was > 0 in the air)
