"""A surface task from free space (kdgc.SurfaceTask, docs/surface_tasks.md): its phases
and their times from the first contact, the references of each phase, the compiled step
running it natively with the numpy step's arithmetic (1e-10), its state through reset,
copy and pickle, the issue's acceptance case on both engines (the Panda with a tool wipes
a raster over a ball from 2 cm above it and over a post from 2 cm beside it; shortened to
2 passes here, the full 5 in benchmarks/surface_task.py), the wrist sensor's payload
compensated and not, the impedance law, and bad input."""

from __future__ import annotations

import contextlib
import copy
import io
import pickle
import re
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import kdgc
from kdgc.control import _layout, _task_kernel, numpy_step, patterns
from kdgc.experiments import surface_tasks as st
from kdgc.experiments.plots import phase_spans

APPROACH, PRESS, PATTERN, RETRACT, DONE = range(5)


@pytest.fixture(scope="module")
def panda():
    return st.panda_with_tool()


@pytest.fixture(scope="module")
def panda_position():
    return kdgc.load_robot("panda", task="position", load_visuals=False,
                           tool=kdgc.Tool(st.TOOL_OFFSET, mass=st.TOOL_MASS, com=st.TOOL_COM))


def _ball_task(robot, **kw):
    tip = robot.tip_placement(robot.q0).translation
    ball = kdgc.Sphere(tip - [0.0, 0.0, 0.22], 0.2)
    return kdgc.SurfaceTask(ball, kdgc.Raster(0.04, 0.02, 2, origin=(-0.02, -0.01)),
                            tip - [0.0, 0.0, 0.02], **kw)


def _surfaces(tip):
    return {"plane": kdgc.Plane(tip - [0.0, 0.0, 0.02], [0.0, 0.0, -1.0]),
            "ball": kdgc.Sphere(tip - [0.0, 0.0, 0.22], 0.2),
            "post": kdgc.Cylinder(tip - [0.0, 0.0, 0.12], [0.0, 1.0, 0.0], 0.1)}


def _state_sequence(robot, task, n=40, seed=3):
    """States (t, q, v, f) that take a task through every phase: free space, a contact
    force along the normal from the 6th call, then time jumps to the pattern, the
    retract and past its end."""
    rng = np.random.default_rng(seed)
    n_s = task.normal
    times = np.r_[np.arange(8) * 1e-3, 0.05 + np.arange(6) * 0.06,
                  np.linspace(0.5, task.duration + 1.0, n - 14)]
    out = []
    for k, t in enumerate(times):
        q = robot.q0 + 0.05 * rng.normal(size=robot.nq)
        v = 0.2 * rng.normal(size=robot.nv)
        f = 0.3 * rng.normal(size=robot.task_dim)
        if k >= 5:
            f[:3] += 8.0 * n_s  # pressing: the force along the normal over the threshold
        out.append((float(t), q, v, f))
    return out


# --------------------------------------------------------------- parity, natively
CASES = [("pose", "ball", None, "hybrid"), ("pose", "post", "fixed", "hybrid"),
         ("pose", "plane", None, "impedance"), ("position", "ball", None, "hybrid"),
         ("position", "post", None, "impedance"), ("pose", "ball", "fixed", "impedance")]


@pytest.mark.parametrize(("task_kind", "surface", "rotation", "law"), CASES)
def test_the_compiled_step_runs_the_task_natively_and_equals_the_numpy_step(
        task_kind, surface, rotation, law, panda, panda_position, monkeypatch):
    robot = panda if task_kind == "pose" else panda_position
    tip = robot.tip_placement(robot.q0)
    surf = _surfaces(tip.translation)[surface]
    R = None
    if rotation == "fixed":  # the tool tilted 10° from the normal, kept so
        probe = kdgc.SurfaceTask(surf, kdgc.Circle([-0.01, 0.0], 0.01), tip.translation)
        R = probe.start_frame @ pin.exp3(np.array([0.17, 0.0, 0.3]))
    task = kdgc.SurfaceTask(surf, kdgc.Circle([-0.01, 0.0], 0.01), tip.translation,
                            rotation=R, approach=kdgc.Approach(align=0.2))
    cls = kdgc.HybridController if law == "hybrid" else kdgc.ImpedanceController
    compiled, ref = cls(robot, surf, task=task), cls(robot, surf, task=task, backend="numpy")
    assert compiled.step_path == "compiled" and ref.step_path == "reference"
    spec = compiled._spec
    assert spec.position_mode == _layout.REF_TASK and not spec.python_parts
    calls = []  # every evaluation of a task or its path in Python goes through these

    def counted(fn):
        def wrapper(*args):
            calls.append(fn)
            return fn(*args)
        return wrapper

    for mod, names in ((numpy_step, ("_task_start", "_task_reference", "_task_commit")),
                       (patterns, ("_evaluate", "_timing"))):
        for name in names:
            monkeypatch.setattr(mod, name, counted(getattr(mod, name)))
    seen = set()
    for t, q, v, f in _state_sequence(robot, task):
        n_before = len(calls)
        tau_c = compiled(t, q, v, f)
        assert len(calls) == n_before  # no Python call for the task
        tau_r = ref(t, q, v, f)
        assert len(calls) > n_before  # (the numpy step runs the same functions)
        assert np.linalg.norm(tau_c - tau_r) <= 1e-10 * np.linalg.norm(tau_r), t
        da, db = compiled.diagnostics, ref.diagnostics
        assert da["phase"] == db["phase"]
        np.testing.assert_allclose(da["p_d"], db["p_d"], rtol=1e-12, atol=1e-15)
        if law == "hybrid":
            np.testing.assert_allclose(da["f_F_d"], db["f_F_d"], rtol=1e-12, atol=1e-14)
            assert da["in_contact"] == db["in_contact"]
        seen.add(int(da["phase"]))
    assert seen == {APPROACH, PRESS, PATTERN, RETRACT, DONE}
    np.testing.assert_allclose(compiled._buf.task_state, ref._buf.task_state, rtol=0,
                               atol=1e-15)
    assert compiled.task_state["times"] == ref.task_state["times"]


# --------------------------------------------------------------- the phases
def _run_steps(ctrl, robot, task, t_contact, t_end, dt=1e-3):
    """Call ``ctrl`` at the robot's q0 at rest, in free space before t_contact and pressing
    along the normal with 5 N from it: the diagnostics of every call."""
    rows = []
    for t in np.arange(0.0, t_end, dt):
        f = np.zeros(robot.task_dim)
        if t >= t_contact - 1e-12:
            f[:3] = 5.0 * task.normal
        ctrl(float(t), robot.q0, np.zeros(robot.nv), f)
        d = ctrl.diagnostics
        rows.append((float(t), int(d["phase"]), d["p_d"].copy(), float(d["f_F_d"][0]),
                     float(d["in_contact"])))
    return rows


def test_the_phases_follow_the_first_contact(panda):
    task = _ball_task(panda)
    # (the arm held at rest: without the force observer, which would call it stuck)
    ctrl = kdgc.HybridController(panda, task.surface, task=task, backend="numpy",
                                 tangential=None)
    t_contact = 0.7123
    rows = _run_steps(ctrl, panda, task, t_contact, task.duration + 1.5)
    times = ctrl.task_state["times"]
    t_c = times["press"]  # the first call whose contact test passed
    assert t_c == pytest.approx(0.713, abs=1e-12)
    assert times["pattern"] == pytest.approx(t_c + task.ramp)  # the alignment (0.5 s) is over
    assert times["retract"] == pytest.approx(times["pattern"] + task.path.duration)
    assert times["done"] == pytest.approx(t_c + task.duration)
    for t, phase, p_d, f_d, in_contact in rows:
        expected = (APPROACH if t <= t_c + 1e-12 else PRESS if t < times["pattern"]
                    else PATTERN if t < times["retract"] else RETRACT if t < times["done"]
                    else DONE)
        assert phase == expected, t
        if phase == APPROACH:  # the guarded move: the threshold demanded, out of contact
            assert f_d == pytest.approx(task.approach.threshold)
        elif phase == PRESS:  # the force ramped from the threshold from t_c
            x = (t - t_c) / task.ramp
            sigma = x**3 * (10 - 15 * x + 6 * x * x)
            assert f_d == pytest.approx(1.0 + 9.0 * sigma, abs=1e-12)
            np.testing.assert_allclose(p_d, task.start, atol=1e-15)
        elif phase == PATTERN:  # the path at t − t_p, the full force
            np.testing.assert_allclose(p_d, task.path(t - times["pattern"])[0], atol=1e-15)
            assert f_d == pytest.approx(task.force)
        elif phase == RETRACT and t < times["retract"] + task.ramp:
            assert task.approach.threshold - 1e-12 <= f_d <= task.force + 1e-12
            assert in_contact == 1.0
        elif phase in (RETRACT, DONE):  # away from the surface: the velocity loop, no force
            assert f_d == 0.0 and in_contact == 0.0
    assert ctrl.task_state["phase"] == "done"
    np.testing.assert_allclose(ctrl.task_state["contact_point"],
                               panda.tip_placement(panda.q0).translation, atol=1e-15)


def test_the_contact_is_latched_once_and_a_later_loss_is_the_policy_s(panda):
    """After the first contact the phases run on its time whatever the force does (a loss
    of contact is the ContactLoss policy's: it approaches again at the approach speed)."""
    task = _ball_task(panda)
    ctrl = kdgc.HybridController(panda, task.surface, task=task, backend="numpy")
    q, v = panda.q0, np.zeros(panda.nv)
    press = np.r_[8.0 * task.normal, np.zeros(3)]
    ctrl(0.0, q, v, np.zeros(6))
    ctrl(0.001, q, v, press)
    t_c = ctrl.task_state["times"]["press"]
    ctrl(0.002, q, v, np.zeros(6))  # contact lost: the phase stays
    assert ctrl.diagnostics["phase"] == PRESS and ctrl.diagnostics["in_contact"] == 0.0
    ctrl(0.003, q, v, press)
    assert ctrl.task_state["times"]["press"] == t_c == 0.001


def test_the_approach_turns_smoothly_from_the_start_pose(panda):
    """At the first step the references are the tip's own pose (no step); over the
    approach's align time they turn onto the approach line and the tool's axis onto the
    normal by the smallest rotation (its spin kept)."""
    tilt = pin.exp3(np.array([0.2, -0.1, 0.4]))
    q0 = kdgc.ik.solve_pose(panda, pin.SE3(panda.tip_placement(panda.q0).rotation @ tilt,
                                           panda.tip_placement(panda.q0).translation
                                           + [0.01, 0.005, 0.0]), panda.q0)
    task = _ball_task(panda)
    ctrl = kdgc.HybridController(panda, task.surface, task=task, backend="numpy")
    M0 = panda.tip_placement(q0)
    ctrl(0.0, q0, np.zeros(7), np.zeros(6))
    n = task.normal
    w0 = M0.translation - task.start - n * n.dot(M0.translation - task.start)
    np.testing.assert_allclose(ctrl.diagnostics["p_d"], task.start + w0, atol=1e-15)
    assert np.linalg.norm(ctrl.diagnostics["e_P"][3:]) < 1e-12  # R_d = R₀
    ctrl(task.approach.align, q0, np.zeros(7), np.zeros(6))
    np.testing.assert_allclose(ctrl.diagnostics["p_d"], task.start, atol=1e-15)
    S = ctrl._buf.task_state
    T = S[_task_kernel.S_TOOL:_task_kernel.S_TOOL + 9].reshape(3, 3)
    R_d = task.start_frame @ T
    np.testing.assert_allclose(R_d[:, 2], n, atol=1e-12)  # the tool's axis on the normal
    # the smallest rotation: its axis is perpendicular to the tool's start axis and n
    turn = pin.log3(R_d @ M0.rotation.T)
    assert abs(turn.dot(M0.rotation[:, 2])) < 1e-10 and abs(turn.dot(n)) < 1e-10
    beta = np.arccos(np.clip(M0.rotation[:, 2].dot(n), -1, 1))
    assert np.linalg.norm(turn) == pytest.approx(beta, rel=1e-10)


@pytest.mark.parametrize(("fixed", "turn"), [(True, 0.0), (True, 1.0), (True, np.pi - 1e-9),
                                              (True, np.pi), (False, 0.0), (False, 0.4),
                                              (False, np.pi - 1e-7), (False, np.pi)])
def test_the_alignment_turns_about_one_axis_by_the_right_angle(fixed, turn):
    """The kernel's start latch, for a fixed tool rotation (the log of R_target R₀ᵀ, near
    and at half a turn too) and for the tool's axis turned onto the normal (the smallest
    rotation; half a turn about the tool's x when it points away): mid-way the reference
    is the turn's half about the same axis, at the end the target exactly."""
    start, reference = _task_kernel.make(lambda f: f, (patterns._evaluate,
                                                        patterns._timing))[:2]
    plane = kdgc.Plane([0.0, 0.0, 0.3], [0.0, 0.0, -1.0])
    F_s = np.diag([1.0, -1.0, -1.0])  # the plane's frame: z down, into the material
    axis = np.array([0.3, -0.5, 0.8]) if fixed else np.array([0.6, 0.8, 0.0])
    axis /= np.linalg.norm(axis)
    R_target = F_s @ pin.exp3(np.array([0.0, 0.0, 0.7]))  # the tool's axis on the normal
    R0 = pin.exp3(-turn * axis) @ R_target
    task = kdgc.SurfaceTask(plane, kdgc.Circle([-0.01, 0.0], 0.01), [0.4, 0.0, 0.3],
                            rotation=R_target if fixed else None)
    P = task.block("hybrid")
    S, out = np.zeros(_task_kernel.NSTATE), np.zeros(_task_kernel.NOUT)
    start(P, 0, S, 0, 0.0, np.array([0.4, 0.0, 0.35]), R0)
    o = _task_kernel.O_R
    reference(P, 0, S, 0, task.approach.align, out)
    R_end = out[o:o + 9].reshape(3, 3)
    np.testing.assert_allclose(R_end[:, 2], F_s[:, 2], atol=1e-12)  # the axis on the normal
    if fixed or turn < np.pi:  # (a smallest turn: about z₀ × n, however close to π)
        np.testing.assert_allclose(R_end, R_target, atol=1e-9)
    else:  # half a turn about the tool's x (axis is perpendicular to the normal)
        np.testing.assert_allclose(R_end, pin.exp3(np.pi * R0[:, 0]) @ R0, atol=1e-9)
    reference(P, 0, S, 0, 0.5 * task.approach.align, out)  # σ(½) = ½: half the turn
    half = pin.log3(out[o:o + 9].reshape(3, 3) @ R0.T)
    full = S[_task_kernel.S_ANGLE] * S[_task_kernel.S_AXIS:_task_kernel.S_AXIS + 3]
    np.testing.assert_allclose(half, 0.5 * full, atol=1e-9)
    assert S[_task_kernel.S_ANGLE] == pytest.approx(turn, abs=1e-7)


def test_solve_pose_places_the_tip(panda):
    task = _ball_task(panda)
    target = task.start_pose(0.05)
    q = kdgc.ik.solve_pose(panda, target, panda.q0)
    M = panda.tip_placement(q)
    assert np.linalg.norm(M.translation - target.translation) < 1e-11
    assert np.linalg.norm(pin.log3(M.rotation @ target.rotation.T)) < 1e-11
    np.testing.assert_allclose(kdgc.ik.solve_pose(panda, target.homogeneous, q), q, atol=1e-9)
    with pytest.raises(kdgc.ConfigurationError, match="rotation"):
        kdgc.ik.solve_pose(panda, 2.0 * np.eye(4))
    with pytest.raises(kdgc.ConfigurationError, match="solve_position"):
        kdgc.ik.solve_pose(kdgc.load_robot("planar3", load_visuals=False), target)
    with pytest.raises(kdgc.KdgcError, match="did not converge|outside"):
        kdgc.ik.solve_pose(panda, pin.SE3(np.eye(3), np.array([2.0, 0.0, 0.5])), max_iter=20)


def test_the_state_is_reset_and_survives_a_copy_and_a_pickle(panda):
    task = _ball_task(panda)
    ctrl = kdgc.HybridController(panda, task.surface, task=task)
    seq = _state_sequence(panda, task, n=20)
    for t, q, v, f in seq[:10]:
        ctrl(t, q, v, f)
    others = (copy.deepcopy(ctrl), pickle.loads(pickle.dumps(ctrl)))
    for t, q, v, f in seq[10:14]:
        tau = ctrl(t, q, v, f)
        for other in others:
            np.testing.assert_allclose(other(t, q, v, f), tau, rtol=1e-12)
    for other in others:
        assert other.task_state["times"] == ctrl.task_state["times"]
    ctrl.reset()
    assert ctrl.task_state == {"phase": None, "times": dict.fromkeys(kdgc.control.tasks.PHASES),
                               "start_point": None, "contact_point": None}


def test_the_impedance_law_presses_its_virtual_point_delta_below_the_surface(panda):
    task = _ball_task(panda, ramp=0.2)
    params = kdgc.ImpedanceParams()
    ctrl = kdgc.ImpedanceController(panda, task.surface, task=task, backend="numpy")
    q, v = panda.q0, np.zeros(7)
    ctrl(0.0, q, v, np.zeros(6))
    ctrl(0.001, q, v, np.r_[5.0 * task.normal, np.zeros(3)])  # the contact
    t_p = ctrl.task_state["times"]["pattern"]
    ctrl(t_p + 0.3, q, v, np.zeros(6))
    p_v = ctrl.diagnostics["p_d"]
    F = task.path.frame(0.3)[0]
    depth = task.force / params.K_F
    np.testing.assert_allclose(p_v, task.path(0.3)[0] + depth * F[:, 2], atol=1e-15)
    ctrl.params = kdgc.ImpedanceParams(K_F=2000.0)  # δ = F/K_F follows the gains
    ctrl(t_p + 0.3, q, v, np.zeros(6))
    np.testing.assert_allclose(ctrl.diagnostics["p_d"],
                               task.path(0.3)[0] + 0.5 * depth * F[:, 2], atol=1e-15)


# --------------------------------------------------------------- closed loop
PASSES = 2  # (the full raster of 5 passes: benchmarks/surface_task.py)


@pytest.mark.parametrize("engine", ["kdgc", "mujoco"])
@pytest.mark.parametrize("surface", ["ball", "post"])
def test_the_panda_wipes_a_raster_from_free_space(surface, engine, record_property):
    """The issue's acceptance: after the first contact + 0.2 s to the pattern's end, the
    tip within 1e-4 m of the pattern along the surface, the normal force within 0.1 N of
    10 N, the tool axis within 0.2° of the normal; the peak force (the impact and the
    press) at most 15 N and |τ| within the effort limits over the whole run; the report
    clean. Measured (2 passes; 5 passes in docs/surface_tasks.md): tracking 4.0-9.1 µm,
    force within 0.0020 N, axis 0.0010-0.0029°, impact 2.7-3.4 N, peak 10.3-10.45 N (the
    press's ramp), effort 0.39-0.42."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", kdgc.KdgcWarning)  # clean: no health warning, ringing
        res = st.wipe(surface, engine, passes=PASSES)
    m = res.meta["task_metrics"]
    for key, value in m.items():
        record_property(key, value)
    assert m["tracking_max"] <= 1e-4
    assert m["force_err_max"] <= 0.1
    assert m["axis_angle_max_deg"] <= 0.2
    assert m["peak_force"] <= 15.0 and m["impact_peak"] <= 15.0
    assert m["effort_ratio_max"] <= 1.0 and m["effort_ratio_first"] <= 1.0
    assert m["landing_offset"] <= 1e-4  # it landed on the pattern's start
    assert m["reference_gap"] <= 1e-12  # the step's p_d is the path at t − t_p
    assert res.report().ok, res.report()
    assert set(res.meta["phases"]) == set(kdgc.control.tasks.PHASES)
    assert [s[0] for s in phase_spans(res.t, res.diagnostics["phase"])] == [0, 1, 2, 3, 4]
    assert "surface task phases" in str(res.report())


def test_a_task_run_is_saved_with_its_phases_and_plotted_with_them(tmp_path):
    from kdgc.experiments import plot_run

    robot, ctrl, contact, q0, _, task = st.wipe_setup("ball", passes=1)
    res = kdgc.simulate(robot, ctrl, contact, q0=q0, duration=2.5)
    assert res.meta["phases"]["press"] is not None and res.meta["phases"]["done"] > 2.5
    assert res.reference is None  # (the replay draws the p_d diagnostic: the real timing)
    loaded = kdgc.SimulationResult.load(res.save(tmp_path / "task.npz"))
    assert loaded.meta["phases"] == res.meta["phases"]
    np.testing.assert_array_equal(loaded.diagnostics["phase"], res.diagnostics["phase"])
    fig = plot_run(res, tmp_path / "task.png")
    assert "phases (shaded): approach 0–" in fig._suptitle.get_text()
    assert (tmp_path / "task.png").stat().st_size > 10_000


@pytest.fixture(scope="module")
def identified(panda):
    return st.identified_sensor(panda)


def test_the_wrist_sensor_s_payload_compensated_meets_the_force_bound(identified):
    """The tool's weight (0.5 kg) and the sensor's 2 N bias identified under noise and
    removed: the raster meets the 0.1 N bound (measured within 0.0042 N on the ball);
    without compensation the sensor passes 4.9 N of weight and 2 N of bias for contact
    force, and the arm presses 16.3-16.9 N where 10 N is measured."""
    est = identified.estimate
    assert est.mass == pytest.approx(st.TOOL_MASS, rel=0.01)
    good = st.wipe("ball", passes=1, sensor=identified).meta["task_metrics"]
    assert good["force_err_max"] <= 0.1 and good["tracking_max"] <= 1e-4
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (the peak force is flagged: 17 N)
        bad = st.wipe("ball", passes=1, sensor=st.uncompensated_sensor()).meta["task_metrics"]
    weight = st.TOOL_MASS * 9.81
    assert bad["force_min"] > 10.0 + 0.8 * (weight + st.SENSOR_BIAS[2])  # several newtons


def test_the_impedance_law_runs_the_task_in_closed_loop():
    """The impedance law lands too and presses about 10 N through its target impedance
    (its force is the law's: K_F K/(K_F + K) δ at rest, its tangential error the
    friction's lag f_t/K_P, millimetres: notebook 05)."""
    res = st.wipe("ball", passes=1, law="impedance", ramp=0.5)
    m = res.meta["task_metrics"]
    assert m["landing_offset"] <= 1e-4
    t_r = res.meta["phases"]["retract"]
    last = (res.t > t_r - 0.2) & (res.t <= t_r)
    n = res.p[last] - res.surface.center
    n /= -np.linalg.norm(n, axis=1)[:, None]  # into the ball
    f_n = np.einsum("ij,ij->i", res.f[last, :3], n)
    assert 9.5 < f_n.mean() < 10.1, f_n.mean()
    assert m["peak_force"] < 15.0


def test_the_readme_example_prints_what_it_shows():
    """The README's "Surface tasks" example runs and prints the output shown below it."""
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme[readme.index("\n### Surface tasks\n"):]
    section = section[:section.index("\n## ", 1)]
    code, shown = re.findall(r"```python\n(.*?)```\s*```\n(.*?)```", section, flags=re.S)[0]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "README.md", "exec"), {})
    assert out.getvalue() == shown


def test_the_phase_diagnostic_is_documented():
    import kdgc.control.diagnostics as D

    assert "\nphase " in D.__doc__


# --------------------------------------------------------------- bad input
def test_bad_task_settings_are_refused_with_how_to_fix(panda):
    task = _ball_task(panda)
    with pytest.raises(kdgc.ConfigurationError, match="either task= or position="):
        kdgc.HybridController(panda, task.surface, task=task, position=task.path)
    with pytest.raises(kdgc.ConfigurationError, match="not the SurfaceTask's"):
        kdgc.HybridController(panda, kdgc.Sphere([0, 0, 0], 0.1), task=task)
    with pytest.raises(kdgc.ConfigurationError, match="task 'position' or 'pose'"):
        kdgc.HybridController(kdgc.load_robot("planar3", load_visuals=False), task=task)
    with pytest.raises(kdgc.ConfigurationError, match="needs origin="):
        kdgc.SurfaceTask(task.surface, task.pattern, force=10.0)
    with pytest.raises(kdgc.ConfigurationError, match="not above the approach's"):
        kdgc.SurfaceTask(task.surface, task.pattern, task.origin, force=0.5)
    with pytest.raises(kdgc.ConfigurationError, match="Plane, Sphere or Cylinder"):
        kdgc.SurfaceTask(kdgc.Intersection(kdgc.Plane([0, 0, 0], [0, 0, 1]),
                                           kdgc.Plane([0, 0, 0], [1, 0, 0])),
                         task.pattern, task.origin)
    with pytest.raises(kdgc.ConfigurationError, match="fixed at construction"):
        kdgc.HybridController(panda, task=task).task = task
