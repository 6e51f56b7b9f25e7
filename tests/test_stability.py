"""The stability model of the sampled loops (kdgc.control.stability, docs/stability.md), fitted
gains on arms outside the paper, and the checks simulate runs before a run starts."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import kdgc
from kdgc.control import stability as S
from kdgc.experiments.arms import light_planar

WALL = kdgc.Plane([0.4, 0.0], [1.0, 0.0])


@pytest.fixture(scope="module")
def paper():
    robot, ctrl, contact = kdgc.experiments.paper_setup("hybrid")
    Q = S.configurations_along(robot, ctrl.position)
    return robot, ctrl, contact, Q


def test_effective_mass_is_the_inverse_of_the_task_space_compliance(paper):
    robot, ctrl, _, _ = paper
    s = robot.compute(robot.q0, np.zeros(3))
    m = S.effective_mass(robot, WALL, robot.q0)[0, 0]
    # push the arm along the wall normal with 1 N: the tip accelerates at 1/m_F
    qdd = robot.forward_dynamics(robot.q0, np.zeros(3), np.zeros(3), f=np.array([-1.0, 0.0]))
    assert (s.J @ qdd)[0] == pytest.approx(1.0 / m, rel=1e-10)
    assert 10.0 < m < 20.0


def test_the_model_reproduces_the_paper_arms_force_loop(paper):
    """K_F = 55 stable, 70 unstable at the lightest mass along the run; one sample of
    delay makes the paper's gains unstable, D_v = 2000 N s/m restores them."""
    robot, ctrl, contact, Q = paper

    def rep(**kw):
        return S.analyse(robot, kdgc.HybridGains(**kw), WALL, 1e5, 100.0, 1e-3,
                         configurations=Q)

    base = S.analyse(robot, kdgc.HybridGains(), WALL, 1e5, 100.0, 1e-3, configurations=Q)
    assert base.stable and 0.05 < base.damping_ratio["force"] < 0.12
    assert rep(K_F=55.0).stable and not rep(K_F=70.0).stable
    assert rep(K_F=70.0).limiting == "force"
    delayed = S.analyse(robot, kdgc.HybridGains(), WALL, 1e5, 100.0, 1e-3, delay=1,
                        configurations=Q)
    damped = S.analyse(robot, kdgc.HybridGains(D_v=2000.0), WALL, 1e5, 100.0, 1e-3,
                       delay=1, configurations=Q)
    assert not delayed.stable and damped.stable
    m_min = min(S.effective_mass(robot, WALL, Q).ravel())
    assert base.effective_mass[0] == pytest.approx(m_min)
    assert "force" in str(base) and "kg" in str(base)


def test_the_least_damped_mode_is_the_contact_ringing_of_the_simulation(paper):
    """The model's force mode has the frequency of the simulated ringing after the
    initial force step (about 48 Hz)."""
    robot, ctrl, contact, Q = paper
    m = S.effective_mass(robot, WALL, robot.q0)[0, 0]
    eig = S.force_loop("hybrid", ctrl.gains, m, 1e5, 100.0, 1e-3)
    lam = eig[np.argmax(np.abs(np.angle(eig)))]
    f_model = abs(np.angle(lam)) / (2 * np.pi * 1e-3)
    res = kdgc.simulate(robot, ctrl, contact, duration=0.15)
    f = res.diagnostics["f_F"][:, 0] - res.diagnostics["f_F_d"][:, 0]
    w = (res.t > 0.02) & (res.t < 0.15)
    spec = np.abs(np.fft.rfft(f[w] - f[w].mean(), n=4096))
    f_sim = np.fft.rfftfreq(4096, 1e-3)[np.argmax(spec)]
    assert 40.0 < f_model < 60.0
    assert f_sim == pytest.approx(f_model, rel=0.1)


def test_loops_limited_by_the_period():
    g = kdgc.HybridGains(K_n=1999.0)
    assert np.abs(S.null_loop("hybrid", g, 1e-3)).max() < 1.0
    assert np.abs(S.null_loop("hybrid", kdgc.HybridGains(K_n=2001.0), 1e-3)).max() > 1.0
    assert np.abs(S.motion_loop("hybrid", kdgc.HybridGains(), 1e-3)).max() < 1.0
    assert np.abs(S.motion_loop("hybrid", kdgc.HybridGains(K_P=5e6, D_P=10.0),
                                1e-3)).max() > 1.0
    assert S.damping_ratio([0.5], 1e-3) == 1.0 and S.damping_ratio([1.01], 1e-3) < 0


@pytest.mark.parametrize("law", ["hybrid", "impedance"])
def test_fit_gains_on_the_light_arm_are_stable_and_track(law):
    """The light 4-DOF arm diverges with the paper's gains; with fit's it presses and
    slides: force error ≤ 0.05 N at the end, tangential ≤ 1e-4 m, within the limits."""
    robot = light_planar()
    s = robot.compute(robot.q0, np.zeros(robot.nv))
    wall = kdgc.Plane(s.p, [1.0, 0.0])
    contact = kdgc.SpringDamperContact(wall, 1e5, 100.0)
    ref = kdgc.Quintic(s.p, s.p + [0.0, 0.1], 1.0)
    if law == "hybrid":
        gains = kdgc.HybridGains.fit(robot, wall, contact, reference=ref)
        assert S.analyse(robot, gains, wall, 1e5, 100.0, configurations=[robot.q0]).stable
        assert not S.analyse(robot, kdgc.HybridGains(), wall, 1e5, 100.0).stable
        ctrl = kdgc.HybridController(robot, wall, gains, position=ref,
                                     force=kdgc.LSPB([0.0], [30.0], 1.0, 0.2),
                                     null=kdgc.Manipulability(10.0))
    else:
        params = kdgc.ImpedanceParams.fit(robot, wall, contact, reference=ref)
        assert S.analyse(robot, params, wall, 1e5, 100.0).stable
        virtual = kdgc.Quintic(s.p + [0.002, 0.0], s.p + [0.002, 0.1], 1.0)
        ctrl = kdgc.ImpedanceController(robot, wall, params, position=virtual,
                                        null=kdgc.Manipulability(10.0))
    res = kdgc.simulate(robot, ctrl, contact, duration=1.5)
    D = res.diagnostics
    assert D["tangent_err"][res.t >= 0.1].max() <= 1e-4
    assert np.abs(res.tau[res.t >= 0.01]).max() <= robot.effort_limit.min()
    if law == "hybrid":
        assert abs(D["f_F"][-1, 0] - D["f_F_d"][-1, 0]) <= 0.05


def test_fit_says_what_limits_it():
    robot = light_planar()
    s = robot.compute(robot.q0, np.zeros(robot.nv))
    wall = kdgc.Plane(s.p, [1.0, 0.0])
    with pytest.raises(kdgc.ConfigurationError, match="too stiff for this period"):
        kdgc.HybridGains.fit(robot, wall, kdgc.SpringDamperContact(wall, 1e7, 0.0),
                             dt=1e-3, delay=2)
    with pytest.raises(kdgc.ConfigurationError, match="margin"):
        kdgc.HybridGains.fit(robot, wall, kdgc.SpringDamperContact(wall), margin=2.0)


# ------------------------------------------------------------- checks before a run
def _light_run(gains=None, **kw):
    robot = light_planar()
    s = robot.compute(robot.q0, np.zeros(robot.nv))
    wall = kdgc.Plane(s.p, [1.0, 0.0])
    contact = kdgc.SpringDamperContact(kw.pop("contact_surface", wall), 1e5, 100.0)
    ctrl = kdgc.HybridController(robot, kw.pop("surface", wall), gains,
                                 position=kdgc.Quintic(s.p, s.p + [0.0, 0.1], 1.0),
                                 force=kw.pop("force", kdgc.ConstantReference([10.0])),
                                 null=kdgc.Manipulability(10.0))
    return robot, ctrl, contact, wall


def test_simulate_warns_before_an_unstable_run_and_the_suggestion_works():
    """The hand-written light arm with the paper's gains diverged at t = 0.11 s with a
    generic message; now simulate warns at the start with the margin and the gains fit
    picks, and those complete the run."""
    robot, ctrl, contact, wall = _light_run()
    with pytest.warns(kdgc.KdgcWarning, match=r"force loop is unstable.*fit would pick") as w:
        with pytest.raises(kdgc.SimulationDiverged) as diverged:
            kdgc.simulate(robot, ctrl, contact, duration=0.5)
    # the divergence names the loop and the gains, and carries the run up to it
    assert "force loop is unstable" in str(diverged.value)
    assert "HybridGains.fit" in str(diverged.value)
    part = diverged.value.result
    assert part is not None and not part.meta["complete"]
    assert 0 < part.t[-1] <= diverged.value.t + 1e-12 and len(part.q) == len(part.t)
    assert set(part.diagnostics) >= {"f_F", "tangent_err"}
    msg = str(w[0].message)
    assert "0.09" in msg or "kg" in msg
    gains = eval("kdgc." + msg.split("fit would pick: ")[1].split(";")[0])  # noqa: S307
    robot, ctrl, contact, wall = _light_run(gains)
    with warnings.catch_warnings():
        warnings.simplefilter("error", kdgc.KdgcWarning)
        # (the run steps its force to 10 N at t = 0 with the tip on the wall: the health
        # report flags that start-up peak, which is not the stability model's business)
        warnings.filterwarnings("ignore", message="the contact force peaked",
                                category=kdgc.KdgcWarning)
        res = kdgc.simulate(robot, ctrl, contact, duration=0.5)
    assert abs(res.diagnostics["f_F"][-1, 0] - 10.0) < 0.5


def test_a_flipped_controller_surface_is_refused():
    robot = light_planar()
    s = robot.compute(robot.q0, np.zeros(robot.nv))
    flipped = kdgc.Plane(s.p, [-1.0, 0.0])
    gains = kdgc.HybridGains(K_F=1.0, I_F=1.0)
    robot, ctrl, contact, wall = _light_run(gains, surface=flipped)
    with pytest.raises(kdgc.ConfigurationError, match="flipped"):
        kdgc.simulate(robot, ctrl, contact, duration=0.01)


def test_a_force_reference_that_pulls_is_refused():
    gains = kdgc.HybridGains(K_F=1.0, I_F=1.0)
    robot, ctrl, contact, wall = _light_run(gains, force=kdgc.ConstantReference([-5.0]))
    with pytest.raises(kdgc.ConfigurationError, match="pulls"):
        kdgc.simulate(robot, ctrl, contact, duration=0.01)


def test_a_tangential_force_reference_is_a_warning():
    gains = kdgc.HybridGains(K_F=1.0, I_F=1.0)
    robot, ctrl, contact, wall = _light_run(gains, force=kdgc.ConstantReference([10.0, 3.0]))
    with pytest.warns(kdgc.KdgcWarning, match="tangential component of 3 N"):
        kdgc.simulate(robot, ctrl, contact, duration=0.01)


def test_the_kinova_pressing_on_a_ball_warns_and_completes_with_fit_gains(kinova_urdf):
    """The Kinova j2s6s200 (m_F ≈ 0.4-0.7 kg) pressing on a ball failed with the paper's
    gains; simulate now warns at the start, and fit's gains complete the run."""
    robot = kdgc.Robot.from_urdf(kinova_urdf, "j2s6s200_end_effector", task="position",
                                 load_visuals=False)
    robot.q0 = robot.configuration(np.array([4.8, 2.9, 1.0, 4.2, 1.4, 1.3]))
    s = robot.compute(robot.q0, np.zeros(robot.nv))
    ball = kdgc.Sphere(s.p + [0.0, 0.0, -0.15], 0.15)
    contact = kdgc.SpringDamperContact(ball, 1e5, 100.0)
    ref = kdgc.Quintic(s.p, s.p + [0.0, 0.05, 0.0], 1.0)

    def controller(gains):
        return kdgc.HybridController(robot, ball, gains, position=ref,
                                     force=kdgc.LSPB([0.0], [30.0], 1.0, 0.2),
                                     null=kdgc.Manipulability(10.0))

    with pytest.warns(kdgc.KdgcWarning, match="force loop is unstable"):
        with pytest.raises(kdgc.KdgcError):
            kdgc.simulate(robot, controller(None), contact, duration=1.5)
    gains = kdgc.HybridGains.fit(robot, ball, contact, reference=ref)
    with warnings.catch_warnings():
        warnings.simplefilter("error", kdgc.KdgcWarning)
        res = kdgc.simulate(robot, controller(gains), contact, duration=1.5)
    D = res.diagnostics
    assert abs(D["f_F"][-1, 0] - D["f_F_d"][-1, 0]) <= 0.05
    assert D["tangent_err"][res.t >= 0.1].max() <= 5e-4


@pytest.mark.parametrize("arm", ["planar3", "panda", "xarm7", "kinova", "light4"])
def test_fit_gains_pass_the_table_task_on_five_arms(arm, kinova_urdf):
    """A plane at the start tip, slide 0.1 m, press 0 -> 30 N (ramped from zero: a 10 N
    start, a force step, took the Kinova to 104 % of an effort limit at 1 ms): with fit's
    gains the force error at the end is ≤ 0.05 N, the tangential error ≤ 1e-4 m, and no
    effort limit is exceeded over the whole run."""
    if arm == "kinova":
        robot = kdgc.Robot.from_urdf(kinova_urdf, "j2s6s200_end_effector", task="position",
                                     load_visuals=False)
        robot.q0 = robot.configuration(np.array([4.8, 2.9, 1.0, 4.2, 1.4, 1.3]))
    elif arm == "light4":
        robot = light_planar()
    else:
        robot = kdgc.load_robot(arm, task="xy" if arm == "planar3" else "position",
                                load_visuals=False)
    s = robot.compute(robot.q0, np.zeros(robot.nv))
    planar = robot.position_dim == 2
    surface = kdgc.Plane(s.p, [1.0, 0.0] if planar else [0.0, 0.0, -1.0])
    contact = kdgc.SpringDamperContact(surface, 1e5, 100.0)
    ref = kdgc.Quintic(s.p, s.p + ([0.0, 0.1] if planar else [0.0, 0.1, 0.0]), 1.0)
    gains = kdgc.HybridGains.fit(robot, surface, contact, reference=ref)
    ctrl = kdgc.HybridController(robot, surface, gains, position=ref,
                                 force=kdgc.LSPB([0.0], [30.0], 1.0, 0.2),
                                 null=kdgc.Manipulability(10.0), singularity="damped")
    with warnings.catch_warnings():
        warnings.simplefilter("error", kdgc.KdgcWarning)
        res = kdgc.simulate(robot, ctrl, contact, duration=1.5)
    D = res.diagnostics
    assert abs(D["f_F"][-1, 0] - D["f_F_d"][-1, 0]) <= 0.05
    assert D["tangent_err"][res.t >= 0.1].max() <= 1e-4
    assert res.report().values["effort_limit"] <= 1.0


# ------------------------------------------------ issue 23: pre-flight and gain fitting
def _singular_planar3():
    """The paper's arm with its q0 stretched out along the wall normal (singular along
    E_F of the paper's wall), and the paper's q0."""
    paper_robot = kdgc.load_robot("planar3", load_visuals=False)
    return kdgc.Robot(paper_robot.model, "tip", task="xy", q0=np.zeros(3)), paper_robot.q0


def test_the_preflight_check_judges_the_q0_given_to_simulate():
    """A robot whose q0 is singular, run from another q0: the check followed robot.q0 and
    warned of an unstable motion loop at an infinite effective mass, with numpy warnings;
    it now judges the run's start, and a run started at the singular q0 is told that its
    loops are not checked (and why) instead of judged at an infinite mass."""
    singular, q_run = _singular_planar3()
    robot, ctrl, contact = kdgc.experiments.paper_setup("hybrid", robot=singular)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any KdgcWarning or numpy RuntimeWarning
        # (but the health report's: the paper's 10 N step at t = 0 peaks at 18 N in these
        # 20 ms, above 1.5 times what they demand)
        warnings.filterwarnings("ignore", message="the contact force peaked",
                                category=kdgc.KdgcWarning)
        res = kdgc.simulate(robot, ctrl, contact, q0=q_run, duration=0.02)
    assert res.meta["complete"]
    verdict = kdgc.simulation.preflight.check(robot, ctrl, contact, q_run)
    m = S.effective_mass(robot, WALL, q_run)[0, 0]
    assert verdict.report.effective_mass[0] <= m <= verdict.report.effective_mass[1]
    assert np.isfinite(verdict.report.effective_mass).all()
    with pytest.warns(kdgc.KdgcWarning, match="not checked.*singular configuration"):
        kdgc.simulation.preflight.check(robot, ctrl, contact, singular.q0)


@pytest.mark.parametrize("cls", [kdgc.HybridGains, kdgc.ImpedanceParams])
def test_fit_at_a_singular_configuration_says_so(cls):
    """At a configuration where the tip cannot move along E_F, HybridGains.fit blamed the
    contact's stiffness and ImpedanceParams.fit raised numpy's LinAlgError."""
    singular, _ = _singular_planar3()
    s = singular.compute(singular.q0, np.zeros(3))
    wall = kdgc.Plane(s.p, [1.0, 0.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(kdgc.SingularConfiguration, match="singular configuration") as e:
            cls.fit(singular, wall, kdgc.SpringDamperContact(wall))
    assert "too stiff" not in str(e.value)
    with pytest.raises(kdgc.SingularConfiguration):
        S.effective_mass(singular, wall, singular.q0)


def _fit_case():
    robot = kdgc.load_robot("planar3", load_visuals=False)
    return robot, WALL, kdgc.SpringDamperContact(WALL)


_CONTACTS = {
    "Contacts": lambda: kdgc.Contacts(kdgc.SpringDamperContact(WALL),
                                      kdgc.SpringDamperContact(WALL)),
    "a surface": lambda: WALL,
    "None": lambda: None,
}


@pytest.mark.parametrize("cls", [kdgc.HybridGains, kdgc.ImpedanceParams])
@pytest.mark.parametrize("arg, bad, match", [
    ("contact", "Contacts", "kdgc.Contacts of 2"),
    ("contact", "a surface", "a surface"),
    ("contact", "None", "contact must be"),
    ("force_bandwidth", NAN := float("nan"), "force_bandwidth"),
    ("force_bandwidth", 0.0, "force_bandwidth"),
    ("force_bandwidth", -1.0, "force_bandwidth"),
    ("force_bandwidth", True, "force_bandwidth"),
    ("motion_bandwidth", 0.0, "motion_bandwidth"),
    ("motion_bandwidth", -5.0, "motion_bandwidth"),
    ("motion_bandwidth", 1e4, "motion_bandwidth"),
    ("motion_bandwidth", NAN, "motion_bandwidth"),
    ("force_filter", 1e9, "force_filter"),
    ("force_filter", 0.0, "force_filter"),
    ("force_filter", True, "force_filter"),
    ("reference", "x", "reference"),
    ("reference", kdgc.ConstantReference([0.4, 0.0, 0.0]), "reference"),
    ("configurations", np.zeros((0, 3)), "configurations"),
    ("configurations", np.zeros((2, 4)), "configurations"),
    ("robot", "planar3", "robot must be a kdgc.Robot.*load_robot"),
    ("surface", "wall", "surface must be"),
    ("dt", True, "dt"),
])
def test_fit_refuses_bad_arguments_by_name(cls, arg, bad, match):
    """Each of these returned the unfitted gains without a word (a Contacts or a surface
    as the contact, a reference that is not one), fitted nonsense (force_bandwidth=nan:
    K_F = 200; motion_bandwidth=0: K_P = D_P = 0; force_filter=1e9), blamed the contact
    (force_bandwidth <= 0) or raised a raw exception (no configurations, a robot name)."""
    robot, wall, contact = _fit_case()
    kwargs = {"robot": robot, "surface": wall, "contact": contact}
    kwargs[arg] = _CONTACTS[bad]() if arg == "contact" else bad
    with pytest.raises(kdgc.ConfigurationError, match=match) as e:
        cls.fit(**kwargs)
    assert "too stiff" not in str(e.value)


def test_fit_says_what_it_does():
    """fit sets every gain: at dt = 1e-3 s the motion loop is K_P = 2500, D_P = 80, I_P = 0
    (not the paper's 1000, 50, 5); its docstrings say so and document every argument
    (`reference`, the one the README uses, was missing), and the README and
    docs/stability.md do not claim it keeps the paper's motion loop."""
    import inspect
    from pathlib import Path

    robot, wall, contact = _fit_case()
    g = kdgc.HybridGains.fit(robot, wall, contact)
    assert (g.K_P, g.D_P, g.I_P, g.K_n, g.I_n) == pytest.approx((2500.0, 80.0, 0.0, 100.0, 0.0))
    p = kdgc.ImpedanceParams.fit(robot, wall, contact)
    assert (p.K_P, p.D_P, p.M_P, p.M_F, p.K_n, p.D_n) == pytest.approx(
        (2500.0, 80.0, 1.0, 1.0, 100.0, 1.0))
    for fn in (kdgc.HybridGains.fit, kdgc.ImpedanceParams.fit, S.fit_gains):
        doc = inspect.getdoc(fn)
        for name in inspect.signature(fn).parameters:
            if name != "cls":
                assert name in doc, (fn.__qualname__, name)
        assert "2500" in doc and "80" in doc, fn.__qualname__
        assert fn.__qualname__ == "ImpedanceParams.fit" or "I_P = 0" in doc, fn.__qualname__
    root = Path(__file__).resolve().parents[1]
    for page in ("README.md", "docs/stability.md"):
        text = " ".join((root / page).read_text().split())
        assert "keep the paper's motion" not in text and "keeps the motion and null loops " \
            "of the paper" not in text, page
        assert "K_P = 2500" in text, page
