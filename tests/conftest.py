"""Shared fixtures: the robots of the foundation tests and a seeded RNG.

Robots are loaded once per session (loading parses and validates the URDF).
Nothing here touches the network: every URDF is either kdgc's own or comes
from the installed example-robot-data package.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from cases import CARTESIAN

import kdgc
from kdgc.registry import example_robot_data_share

#: seed of every random number generator in the tests
SEED = 20240611

KINOVA_TIP = "j2s6s200_end_effector"

#: names of the robot fixtures the decomposition tests run on, with (m, r)
ARMS = {
    "planar3": (2, 1),
    "panda_position": (3, 4),
    "panda_pose": (6, 1),
    "kinova": (3, 3),
    "xarm7": (3, 4),
}


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh, seeded generator per test (tests do not depend on their order)."""
    return np.random.default_rng(SEED)


@pytest.fixture(scope="session")
def planar3() -> kdgc.Robot:
    """The paper's Table 1 arm, task "xy", horizontal plane (gravity off)."""
    return kdgc.load_robot("planar3")


@pytest.fixture(scope="session")
def planar3_gravity() -> kdgc.Robot:
    """The Table 1 arm with gravity in its plane (−y)."""
    return kdgc.load_robot("planar3", gravity=[0.0, -9.81, 0.0])


@pytest.fixture(scope="session")
def panda_position() -> kdgc.Robot:
    """Panda, fingers locked, 3-D position task (m = 3, r = 4)."""
    return kdgc.load_robot("panda", task="position")


@pytest.fixture(scope="session")
def panda_pose() -> kdgc.Robot:
    """Panda, fingers locked, pose task (m = 6, r = 1)."""
    return kdgc.load_robot("panda", task="pose")


@pytest.fixture(scope="session")
def fr3() -> kdgc.Robot:
    """Franka Research 3 from the registry, position task (m = 3, r = 4)."""
    return kdgc.load_robot("fr3")


@pytest.fixture(scope="session")
def xarm7() -> kdgc.Robot:
    """UFactory xArm 7 from the registry, position task (m = 3, r = 4)."""
    return kdgc.load_robot("xarm7")


@pytest.fixture(scope="session")
def cartesian(tmp_path_factory) -> kdgc.Robot:
    """The Cartesian point mass of tests/cases.py (three prismatic joints, 1 kg), the
    position task: its q is the tip's displacement."""
    urdf = tmp_path_factory.mktemp("cartesian") / "cartesian.urdf"
    urdf.write_text(CARTESIAN.format(mass=1.0))
    return kdgc.Robot.from_urdf(urdf, tip_frame="tip", task="position")


@pytest.fixture(scope="session")
def kinova_urdf():
    """Path of example-robot-data's Kinova Jaco (j2s6s200) URDF."""
    path = (
        example_robot_data_share()
        / "example-robot-data/robots/kinova_description/robots/kinova.urdf"
    )
    assert path.is_file(), path
    return path


@pytest.fixture(scope="session")
def kinova(kinova_urdf) -> kdgc.Robot:
    """Kinova Jaco loaded with Robot.from_urdf directly (not in the registry).

    Three of its joints are continuous (SO(2), two configuration entries each),
    so nq = 9 while nv = 6: states must be built with pin.integrate.
    """
    return kdgc.Robot.from_urdf(
        kinova_urdf,
        tip_frame=KINOVA_TIP,
        task="position",
        package_dirs=[str(example_robot_data_share())],
    )


@pytest.fixture(params=list(ARMS))
def arm(request):
    """(name, robot, (m, r)) for each robot of :data:`ARMS`."""
    return request.param, request.getfixturevalue(request.param), ARMS[request.param]


def random_configuration(robot: kdgc.Robot, rng: np.random.Generator, spread: float = 1.0):
    """A configuration (nq,) around ``robot.q0``, valid on the joints' Lie groups."""
    dq = rng.uniform(-spread, spread, robot.nv)
    return pin.integrate(robot.model, robot.q0, dq)


def random_state(robot: kdgc.Robot, rng: np.random.Generator, spread: float = 1.0,
                 vmax: float = 1.5, max_condition: float = 1e3):
    """A random state (q, v) at which the task Jacobian is well conditioned."""
    for _ in range(1000):
        q = random_configuration(robot, rng, spread)
        v = rng.uniform(-vmax, vmax, robot.nv)
        s = robot.compute(q, v)
        sv = np.linalg.svd(s.J, compute_uv=False)
        if sv[-1] * max_condition > sv[0]:
            return q, v
    raise RuntimeError("no well-conditioned state found")  # pragma: no cover


@pytest.fixture(scope="session")
def sample_state():
    """The function :func:`random_state` (robot, rng, ...) -> (q, v)."""
    return random_state



@pytest.fixture(scope="session")
def experiment_run():
    """A shipped experiment's run, simulated once per session: ``experiment_run(name,
    *args, **kwargs)`` is ``kdgc.experiments.<name>(*args, **kwargs)``, shared by every
    test module that reads the same run (the tests read results, none modifies one)."""
    import kdgc.experiments

    cache = {}

    def run(name, *args, **kwargs):
        key = (name, args, tuple(sorted(kwargs.items())))
        if key not in cache:
            cache[key] = getattr(kdgc.experiments, name)(*args, **kwargs)
        return cache[key]

    return run


@pytest.fixture
def panda_table(request):
    """``panda_table(task="position", controller="hybrid", **kwargs)`` is
    ``kdgc.experiments.validation.panda_table(task, controller, **kwargs)``, the same run
    on the session's Panda (:func:`panda_position` or :func:`panda_pose`): panda_table
    loads the Panda with its meshes on every call (~0.6 s, as long as the 1.5 s run on
    kdgc's engine); no run modifies the robot. The experiment's module is looked up at
    the call, so a test's monkeypatch of it (its HybridController) applies."""
    from kdgc.experiments import validation

    def run(task="position", controller="hybrid", **kwargs):
        robot = request.getfixturevalue(f"panda_{task}")
        return validation.table_experiment(robot, controller,
                                           name=f"panda_table/{task}/{controller}", **kwargs)

    return run


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Recorded properties as plain Python numbers (a NumPy scalar does not cross to the
    controller process of a parallel run, pytest -n)."""
    outcome = yield
    rep = outcome.get_result()
    rep.user_properties = [(k, v.item() if hasattr(v, "item") else v)
                           for k, v in rep.user_properties]


def pytest_configure(config):
    """In the controller of a parallel run (``pytest -n``), compile the control step and
    kdgc's plant kernels once, before the workers start: numba caches them on disk and
    every worker loads them (two workers of a fresh checkout would each compile them)."""
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return
    import warnings

    from kdgc.experiments.paper import paper_setup

    robot, ctrl, contact = paper_setup("hybrid")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        kdgc.simulate(robot, ctrl, contact, duration=0.002)
