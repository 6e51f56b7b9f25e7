"""The tasks a sweep can run: the paper's wall runs, the Panda on its table, or a user's
own function.

A built-in task is a table of settings addressed by dotted names (``gains.K_F``,
``contact.stiffness``, ``sensor.delay_steps``, ...) with their defaults (the
experiment's own values) and a builder that turns one point's settings into
(robot, controller, contact, sensor, q0) from the same ingredients as
:func:`kdgc.experiments.paper.paper_setup` and
:func:`kdgc.experiments.validation.table_experiment`.

A user's task is ``"package.module:function"``: ``function(settings, seed)`` builds
and simulates a run and returns a :class:`kdgc.SimulationResult`; ``settings`` is a
dict of the point's values by the names written in the spec (with ``duration``), and
``seed`` the point's seed. If the function has a ``defaults`` attribute (a dict name
-> value), the spec's names are checked against it and its values fill the rest.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import sys
from dataclasses import dataclass, fields

import numpy as np

from kdgc.errors import ConfigurationError

#: the built-in task names, in the order they are listed in messages
BUILTIN = ("paper-hybrid", "paper-impedance", "paper-osc", "panda-table",
           "panda-table-impedance", "panda-table-osc")

#: unit of every built-in setting but the gains (axis labels); a task's gains carry theirs
#: as field metadata (:func:`units_of`)
UNITS = {
    "contact.stiffness": "N/m", "contact.damping": "N s/m", "contact.friction": "-",
    "sensor.noise_std": "N", "sensor.bias": "N", "sensor.delay_steps": "samples",
    "sensor.filter": "Hz", "normal.cutoff": "Hz", "dt": "s", "substeps": "-", "kappa": "-",
    "duration": "s",
    "slide_speed": "m/s", "force.start": "N", "force.end": "N", "virtual.start": "m",
    "virtual.end": "m",
}

#: settings swept over decades: drawn on log axes
LOG_SCALE = ("contact.stiffness", "contact.damping", "gains.K_F", "gains.I_F", "gains.K_P",
             "gains.D_v", "sensor.noise_std", "sensor.filter", "normal.cutoff", "dt")


def units_of(task_name: str) -> dict:
    """Unit of every setting of a task: the gains' from their law's field metadata
    (:func:`kdgc.control.gains.gain_units`), the others from :data:`UNITS`; a user task's
    gains have no unit here."""
    from kdgc.control.gains import GAINS, gain_units

    if task_name not in BUILTIN:
        return dict(UNITS)
    law = builtin(task_name).law
    return {**UNITS, **{f"gains.{k}": u for k, u in gain_units(GAINS[law]).items()}}


def _gain_defaults(cls, values=None) -> dict:
    out = {f"gains.{f.name}": float(f.default) for f in fields(cls)}
    out.update({f"gains.{k}": float(v) for k, v in (values or {}).items()})
    return out


_COMMON = {
    "contact.stiffness": 1e5, "contact.damping": 100.0, "contact.friction": 0.0,
    "sensor.noise_std": 0.0, "sensor.bias": 0.0, "sensor.delay_steps": 0,
    "sensor.filter": 0.0, "dt": 1e-3, "substeps": 10, "duration": 1.5, "engine": "kdgc",
}


@dataclass(frozen=True)
class Task:
    """A built-in task: its settings with defaults, the values some take, its builder.

    Attributes:
        name: the name a spec gives (``task = "paper-hybrid"``).
        law: "hybrid", "impedance" or "osc" (a key of kdgc.control.gains.GAINS).
        defaults: dotted name -> default value (the type of the default is the type a
            value must have: int, float or str).
        choices: name -> the values a str setting can take.
        metric: the metric a stability map shows and the best points are ranked by.
        doc: one line for messages and docs.
    """

    name: str
    law: str
    defaults: dict
    choices: dict
    metric: str
    doc: str

    @property
    def names(self) -> list:
        return sorted(self.defaults)


def _paper_task(law: str) -> Task:
    from kdgc.control.gains import GAINS, ImpedanceParams

    if law in ("hybrid", "osc"):  # (the operational-space baseline: the same numbers)
        gains = _gain_defaults(GAINS[law], dict(K_P=1000, D_P=50, I_P=5, K_F=10, I_F=10,
                                                K_n=100, I_n=0))
        extra = {"force.start": 10.0, "force.end": 50.0,
                 **({"normal.cutoff": 0.0} if law == "hybrid" else {})}
    else:
        gains = _gain_defaults(ImpedanceParams, dict(K_P=1000, D_P=22, M_P=1, K_F=1000,
                                                     D_F=100, M_F=5, K_n=100, D_n=1))
        extra = {"virtual.start": 0.41, "virtual.end": 0.46}
    return Task(f"paper-{law}", law, {**gains, **_COMMON, **extra, "kappa": 100.0,
                                      "arm": "planar3"},
                {"arm": ("planar3",), "engine": ("kdgc", "mujoco")},
                "force_err_max" if law != "impedance" else "tangent_err_max",
                f"the paper's {law} run: planar 3-DOF arm along the wall x = 0.4 m")


def _table_task(law: str) -> Task:
    from kdgc.control.gains import GAINS
    from kdgc.experiments.validation import PANDA_KAPPA

    gains = _gain_defaults(GAINS[law])
    suffix = "" if law == "hybrid" else f"-{law}"
    return Task(f"panda-table{suffix}", law,
                {**gains, **_COMMON, "kappa": PANDA_KAPPA, "slide_speed": 0.2,
                 "force.start": 10.0, "force.end": 30.0, "arm": "panda", "task": "position",
                 **({"normal.cutoff": 0.0} if law == "hybrid" else {})},
                {"arm": ("panda", "xarm7"), "task": ("position", "pose"),
                 "engine": ("kdgc", "mujoco")},
                "tangent_err_max",
                f"the Panda table run ({law}): slide along +y on a table pressing 10 -> 30 N")


@functools.cache
def builtin(name: str) -> Task:
    """The built-in task ``name`` (one of :data:`BUILTIN`)."""
    if name.startswith("paper-"):
        return _paper_task(name[len("paper-"):])
    return _table_task("hybrid" if name == "panda-table" else name[len("panda-table-"):])


# ------------------------------------------------------------------ user tasks
def _add_paths(paths) -> None:
    for p in reversed(list(paths or ())):
        if p not in sys.path:
            sys.path.insert(0, p)


def resolve_user(ref: str, paths=()):
    """The function of a ``"package.module:function"`` task (ConfigurationError if it is
    not found or not callable)."""
    module_name, _, func_name = ref.partition(":")
    if not module_name or not func_name or ":" in func_name:
        raise ConfigurationError(
            f"task {ref!r} is neither a built-in task ({', '.join(BUILTIN)}) nor of the form "
            f"'package.module:function'; write task = \"mypkg.tasks:my_run\" for your own "
            f"function")
    _add_paths(paths)
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        raise ConfigurationError(
            f"task {ref!r}: cannot import module {module_name!r} ({exc}); put the module "
            f"next to the spec file or in the current folder, or install its package in "
            f"this environment (the module must be importable on every Dask worker too)"
        ) from exc
    fn = getattr(module, func_name, None)
    if fn is None or not callable(fn):
        funcs = sorted(n for n, v in vars(module).items()
                       if inspect.isfunction(v) and not n.startswith("_"))
        what = "is not callable" if fn is not None else "has no function of that name"
        raise ConfigurationError(
            f"task {ref!r}: module {module_name!r} {what}; its functions are: "
            f"{', '.join(funcs) or '(none)'}; give task = \"{module_name}:<function>\" with "
            f"a function (settings, seed) -> kdgc.SimulationResult")
    return fn


def user_defaults(fn) -> dict | None:
    """The ``defaults`` dict of a user's task function, or None (names not checked)."""
    d = getattr(fn, "defaults", None)
    if d is None:
        return None
    if not isinstance(d, dict):
        raise ConfigurationError(
            f"the 'defaults' attribute of the task function {fn.__name__!r} must be a dict "
            f"name -> value, got {type(d).__name__}")
    return dict(d)


# ------------------------------------------------------------------ building runs
@functools.cache
def _robot(arm: str, task: str | None = None):
    """The arm, loaded once per process (a Dask worker reuses it for all its points)."""
    from kdgc.registry import load_robot

    return load_robot(arm, task=task, load_visuals=False)


def _sensor(s: dict, seed: int):
    from kdgc.simulation.sensing import ForceSensor

    if s["sensor.noise_std"] == 0 and s["sensor.bias"] == 0 and s["sensor.delay_steps"] == 0:
        return None
    return ForceSensor(noise_std=s["sensor.noise_std"], bias=s["sensor.bias"],
                       delay_steps=s["sensor.delay_steps"], seed=seed)


def _gains(task: Task, s: dict):
    from kdgc.control.gains import GAINS

    cls = GAINS[task.law]
    return cls(**{f.name: float(s[f"gains.{f.name}"]) for f in fields(cls)})


@dataclass
class Setup:
    """One point, built: what :func:`kdgc.simulate` gets."""

    robot: object
    controller: object
    contact: object
    sensor: object
    q0: np.ndarray
    duration: float
    dt: float
    substeps: int
    engine: str
    delay: int


def build(task: Task, s: dict, seed: int) -> Setup:
    """The run of one point of a built-in task (settings ``s``: every name of the task),
    built by the experiment's own setup (:func:`kdgc.experiments.paper.paper_setup`,
    :func:`kdgc.experiments.validation.table_setup`) with the point's settings."""
    dt = float(s["dt"])
    ff = float(s["sensor.filter"]) or None
    # the hybrid law's normal force estimate: its cutoff [Hz], 0 = off (the sensor)
    nrm = {}
    if task.law == "hybrid" and float(s["normal.cutoff"]) > 0.0:
        from kdgc.control.policies import NormalEstimate

        nrm = {"normal": NormalEstimate(float(s["normal.cutoff"]))}
    gains = _gains(task, s)
    contact_kw = {"stiffness": float(s["contact.stiffness"]),
                  "damping": float(s["contact.damping"]),
                  "friction": float(s["contact.friction"])}
    if task.name.startswith("paper-"):
        from kdgc.experiments.paper import paper_setup

        robot, ctrl, contact = paper_setup(
            task.law, kappa=float(s["kappa"]), gains=gains, dt=dt, force_filter=ff,
            robot=_robot(s["arm"]), **contact_kw, **nrm,
            **({"force": (float(s["force.start"]), float(s["force.end"]))}
               if task.law != "impedance" else
               {"virtual": (float(s["virtual.start"]), float(s["virtual.end"]))}))
        q0 = robot.q0
    else:
        from kdgc.experiments.validation import table_setup

        robot = _robot(s["arm"], s["task"])
        if robot.position_dim != 3:
            raise ConfigurationError(f"the table task needs a 3-D arm, {s['arm']!r} is not")
        ctrl, contact, q0, _ = table_setup(
            robot, task.law, kappa=float(s["kappa"]),
            slide=(0.0, float(s["slide_speed"]) * 1.0, 0.0),  # [m] in the 1 s quintic
            force=(float(s["force.start"]), float(s["force.end"])), gains=gains, dt=dt,
            force_filter=ff, **contact_kw, **nrm)
    return Setup(robot, ctrl, contact, _sensor(s, seed), q0, float(s["duration"]), dt,
                 int(s["substeps"]), str(s["engine"]), int(s["sensor.delay_steps"]))


def simulate_setup(st: Setup):
    """Simulate a built point (``engine`` passed to simulate only when it is not "kdgc")."""
    from kdgc.simulation import simulate

    kw = {} if st.engine == "kdgc" else {"engine": st.engine}
    return simulate(st.robot, st.controller, st.contact, q0=st.q0, duration=st.duration,
                    dt=st.dt, substeps=st.substeps, sensor=st.sensor, **kw)


_CONFIGS: dict = {}


def predicted_stability(task: Task, s: dict, st: Setup) -> tuple[float, float]:
    """(1.0 stable / 0.0 unstable, least damping ratio) of the point by the stability model
    (:func:`kdgc.control.stability.analyse_controller`), the configurations along the reference
    computed once per process and arm/reference."""
    from kdgc.control.stability import analyse_controller, configurations_along

    key = (task.name, s["arm"], s.get("task"), s.get("slide_speed"), s.get("virtual.start"),
           s.get("virtual.end"))
    if key not in _CONFIGS:
        _CONFIGS[key] = configurations_along(st.robot, st.controller.position)
    rep = analyse_controller(st.controller, st.contact, delay=st.delay,
                             configurations=_CONFIGS[key])
    return float(rep.stable), float(rep.margin)
