"""The sweep spec: a TOML file (or the dict it parses to) naming a task and the points
to run (docs/sweeps.md).

    task = "paper-hybrid"          # or "package.module:function"
    duration = 0.4                 # [s], overrides the task's
    max_points = 1000000           # optional: the most points a spec may have
    seed = 0                       # base of the per-point seeds
    [fixed]                        # settings held for every point
    "sensor.noise_std" = 0.1
    [grid]                         # the Cartesian product of these lists
    "gains.K_F" = [5.0, 10.0, 20.0]
    "contact.stiffness" = [1e4, 1e5]
    [random]                       # samples drawn uniformly (log = true: log-uniformly)
    samples = 50
    seed = 1
    "contact.friction" = [0.0, 0.5]
    "contact.stiffness" = { min = 1e4, max = 1e6, log = true }
    "sensor.delay_steps" = { choices = [0, 1, 2] }
    [plots]                        # optional: which pictures (not part of the identity)
    x = "contact.stiffness"
    y = "gains.K_F"
    facet = "sensor.delay_steps"
    metrics = ["force_err_max", "peak_force"]
    [best]
    metric = "force_err_max"
    n = 10

With both a grid and a random section every grid point is combined with every sample.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kdgc.errors import ConfigurationError
from kdgc.sweep import tasks as T

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

TOP_KEYS = ("task", "duration", "seed", "engine", "max_points", "fixed", "grid", "random",
            "plots", "best")
PLOT_KEYS = ("x", "y", "facet", "metrics", "pairs")
BEST_KEYS = ("metric", "n")
#: the most points a spec may have unless it says ``max_points = N``: the points are
#: built in memory (a dict each) before anything runs, and each is a simulation and a row
MAX_POINTS = 1_000_000
#: the plants of kdgc.simulate(engine=...)
ENGINES = ("kdgc", "mujoco")
#: settings whose values must lie in a range (every section; built-in names, and
#: duration for every task): name -> (lower bound, bound included)
RANGES = {"duration": (0.0, False), "dt": (0.0, False), "substeps": (1, True),
          "contact.stiffness": (0.0, True), "contact.damping": (0.0, True),
          "contact.friction": (0.0, True), "sensor.noise_std": (0.0, True),
          "sensor.delay_steps": (0, True), "sensor.filter": (0.0, True),
          "normal.cutoff": (0.0, True), "kappa": (0.0, True)}


def _reserved() -> tuple:
    """The column names of a row besides the swept settings (a setting cannot be swept
    under one of these names)."""
    from kdgc.sweep.worker import COLUMNS, METRICS

    return ("index", "seed", "session", *METRICS, *(c for c, _, _ in COLUMNS))


class SpecError(ConfigurationError):
    """A sweep spec that cannot be run (bad TOML, unknown task or setting, bad values)."""


def _flatten(d: dict, prefix: str = "", where: str = "") -> dict:
    """{"gains": {"K_F": [..]}} (an unquoted TOML key) -> {"gains.K_F": [..]}; a name
    given twice (quoted and unquoted) is refused."""
    out = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict) and not ({"min", "max", "choices", "log"} & set(v)):
            items = _flatten(v, name + ".", where).items()
        else:
            items = [(name, v)]
        for n, x in items:
            if n in out:
                raise SpecError(f"{where} {n!r} is given twice (as \"{n}\" and as an "
                                f"unquoted dotted key); give it once")
            out[n] = x
    return out


def _close(name: str, valid) -> str:
    import difflib

    near = difflib.get_close_matches(name, list(valid), n=1)
    return f" (did you mean {near[0]!r}?)" if near else ""


@dataclass
class Spec:
    """A parsed, checked sweep spec.

    Attributes:
        task: the task's name ("paper-hybrid", ..., or "package.module:function").
        duration: simulated time of every point [s] (None: the task's).
        seed: base of the per-point seeds.
        fixed: name -> value held for every point.
        grid: name -> list of values (Cartesian product).
        random: name -> distribution ({"min", "max", "log"} or {"choices"}).
        samples: number of random samples; random_seed: their generator's seed.
        max_points: the most points the spec may have (:data:`MAX_POINTS` unless the spec
            gives ``max_points``); not part of its identity.
        plots, best: the picture and best-table options.
        source: the spec file (its folder is importable for a user's task), or None.
    """

    task: str
    duration: float | None = None
    seed: int = 0
    engine: str = "kdgc"
    fixed: dict = field(default_factory=dict)
    grid: dict = field(default_factory=dict)
    random: dict = field(default_factory=dict)
    samples: int = 0
    random_seed: int = 0
    plots: dict = field(default_factory=dict)
    best: dict = field(default_factory=dict)
    source: str | None = None
    max_points: int = MAX_POINTS
    defaults: dict | None = None  # the task's settings (None: a user's task without them)
    _points: list | None = field(default=None, repr=False)

    # -------------------------------------------------------------- identity
    @property
    def swept(self) -> list:
        """The names that vary, as written in the spec (grid first, then random)."""
        return list(self.grid) + [n for n in self.random if n not in self.grid]

    def identity(self) -> dict:
        """What defines the points (the plots and best sections do not)."""
        # (grid and random as [name, values] pairs: their order sets the points' indices)
        return {"task": self.task, "duration": self.duration, "seed": self.seed,
                "engine": self.engine, "fixed": self.fixed,
                "grid": [[n, v] for n, v in self.grid.items()],
                "random": [[n, d] for n, d in self.random.items()], "samples": self.samples,
                "random_seed": self.random_seed}

    @property
    def hash(self) -> str:
        text = json.dumps(self.identity(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def paths(self) -> list:
        """Folders a user's task module is imported from: the spec's folder, the cwd."""
        out = [os.getcwd()]
        if self.source:
            out.insert(0, str(Path(self.source).resolve().parent))
        return out

    # -------------------------------------------------------------- points
    @property
    def count(self) -> int:
        """The number of points, from the spec alone (nothing is built)."""
        return math.prod(len(v) for v in self.grid.values()) * (
            self.samples if self.random else 1)

    def points(self) -> list:
        """One dict name -> value per point, in index order (deterministic).

        Raises:
            SpecError: the spec has more than ``max_points`` points (refused before any
                is built).
        """
        if self._points is None:
            n = self.count
            if n > self.max_points:
                parts = [f"{len(v)} values of {k}" for k, v in self.grid.items()]
                if self.random:
                    parts.append(f"{self.samples} random samples")
                raise SpecError(
                    f"the spec has {n:,} points ({' × '.join(parts)}), more than "
                    f"max_points = {self.max_points:,}: each point is one simulation and one "
                    f"stored row, and the points are built in memory before the sweep "
                    f"starts; sweep fewer values, or raise the limit with max_points = {n} "
                    f"at the top of the spec")
            grid = [dict(zip(self.grid, combo, strict=True))
                    for combo in itertools.product(*self.grid.values())] or [{}]
            samples = [{}]
            if self.random:
                rng = np.random.default_rng(self.random_seed)
                samples = []
                for _ in range(self.samples):
                    samples.append({n: _draw(rng, d, self._kind(n))
                                    for n, d in self.random.items()})
            self._points = [{**g, **r} for g in grid for r in samples]
        return self._points

    def settings(self, point: dict) -> dict:
        """The full settings of a point: the task's defaults, fixed values, duration."""
        s = dict(self.defaults or {})
        if self.duration is not None:  # (else the task's default or a [fixed]/swept one)
            s["duration"] = self.duration
        if self.engine != "kdgc" or "engine" in s:
            s["engine"] = self.engine
        s.update(self.fixed)
        s.update(point)
        return s

    def seed_of(self, index: int) -> int:
        """The seed of point ``index`` (a function of the base seed and the index only)."""
        return int(np.random.SeedSequence([self.seed, index]).generate_state(1)[0])

    def point_key(self, index: int) -> str:
        text = json.dumps([index, self.points()[index], self.seed_of(index)], sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def _kind(self, name: str):
        if self.defaults is None or name not in self.defaults:
            return None
        return type(self.defaults[name])

    @property
    def metric(self) -> str:
        """The metric of the stability map and the best table."""
        if "metric" in self.best:
            return self.best["metric"]
        return T.builtin(self.task).metric if self.task in T.BUILTIN else "tangent_err_max"


def _draw(rng, dist: dict, kind):
    if "choices" in dist:
        return dist["choices"][int(rng.integers(len(dist["choices"])))]
    lo, hi = dist["min"], dist["max"]
    if kind is int:
        if dist.get("log"):  # log-uniform over [lo, hi + 1), rounded down
            v = math.exp(rng.uniform(math.log(lo), math.log(hi + 1)))
            return int(min(hi, max(lo, math.floor(v))))
        return int(rng.integers(int(lo), int(hi) + 1))
    if dist.get("log"):
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    return float(rng.uniform(lo, hi))


def _check_value(name: str, value, kind, choices, where: str):
    """``value`` of the right type for the setting (kind None: anything TOML gives)."""
    if kind is None:
        return value
    fix = f"give {where} {name!r}"
    if kind is str:
        if not isinstance(value, str):
            raise SpecError(f"{where} {name!r}: {value!r} is not a string; {fix} a string")
        if choices and value not in choices:
            raise SpecError(f"{where} {name!r}: {value!r} is not one of {', '.join(choices)}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SpecError(f"{where} {name!r}: {value!r} is not a number; {fix} numbers")
    if kind is int:
        if float(value) != int(value):
            raise SpecError(f"{where} {name!r}: {value!r} is not an integer; {fix} whole "
                            f"numbers (e.g. 0, 1, 2)")
        return int(value)
    if not math.isfinite(value):
        raise SpecError(f"{where} {name!r}: {value!r} is not finite")
    return float(value)


def _check_range(name: str, value, where: str, gains=None):
    """``value`` within the range of setting ``name``: :data:`RANGES`, and for a gain
    (``gains.X``, ``gains`` the task's gains class) the class's own check."""
    if not isinstance(value, int | float) or isinstance(value, bool):
        return value
    if name in RANGES:
        lo, inclusive = RANGES[name]
        if value < lo or (value == lo and not inclusive):
            raise SpecError(f"{where} {name!r}: {value!r} is out of range; it must be "
                            f"{'>=' if inclusive else '>'} {lo}")
    elif gains is not None and name.startswith("gains."):
        try:
            gains(**{name[len("gains."):]: value})
        except ConfigurationError as exc:
            raise SpecError(f"{where} {name!r}: {value!r} is out of range: {exc}") from None
    return value


def _origin(spec: Spec, name: str) -> str:
    """Where the spec sets ``name`` (for messages)."""
    for section in ("grid", "random", "fixed"):
        if name in getattr(spec, section):
            return f"[{section}] {name!r}"
    if name == "duration" and spec.duration is not None:
        return "duration at the top of the spec"
    return f"the task's default {name}"


def _check_periods(spec: Spec) -> None:
    """Every point's duration a whole number of its control periods dt (as
    :func:`kdgc.simulate` requires): checked once per distinct (duration, dt) pair."""
    from kdgc.simulation.control_loop import control_steps

    base = spec.settings({})
    pairs: dict = {(base["duration"], base["dt"]): 0}
    if {"duration", "dt"} & set(spec.swept):  # (else every point has the base pair)
        pairs = {}
        for i, p in enumerate(spec.points()):
            pairs.setdefault((p.get("duration", base["duration"]), p.get("dt", base["dt"])),
                             i)
    for (duration, dt), i in pairs.items():
        try:
            control_steps(float(duration), float(dt))
        except ConfigurationError as exc:
            raise SpecError(
                f"point {i}: duration = {duration:g} s ({_origin(spec, 'duration')}) with "
                f"dt = {dt:g} s ({_origin(spec, 'dt')}): {exc}; every such point would be "
                f"an error row: give durations that are whole multiples of every dt swept "
                f"(e.g. {max(1, round(duration / dt)) * dt:g} s)") from None


def _reserved_check(name: str, reserved, where: str):
    if name in reserved:
        raise SpecError(f"{where} {name!r}: a swept setting cannot be named like a column "
                        f"of the rows ({', '.join(reserved)}); rename it in your task")


def _metric_check(name, where: str):
    from kdgc.sweep.worker import METRICS

    if not isinstance(name, str) or name not in METRICS:
        near = _close(name, METRICS) if isinstance(name, str) else ""
        raise SpecError(f"{where}: unknown metric {name!r}{near}; the metrics are: "
                        f"{', '.join(METRICS)}")


def _names_check(name: str, valid, task: str):
    if valid is not None and name not in valid:
        raise SpecError(
            f"unknown setting {name!r} for task {task!r}{_close(name, valid)}; valid names "
            f"are: {', '.join(sorted(valid))}")


def parse(data: dict, source=None) -> Spec:
    """Check a parsed spec (the dict of a TOML file) and resolve its task.

    Raises:
        SpecError: an unknown task, section, setting or option, a value of the wrong type
            or out of range (a gain its class refuses), a user function that cannot be
            imported, more points than ``max_points`` (counted before any is built), a
            built-in task's point whose duration is not a whole number of its periods dt.
    """
    if not isinstance(data, dict):
        raise SpecError(f"a sweep spec is a TOML table (a dict), got {type(data).__name__}")
    for k in data:
        if k not in TOP_KEYS:
            raise SpecError(f"unknown key {k!r} at the top of the spec{_close(k, TOP_KEYS)}; "
                            f"the spec has: {', '.join(TOP_KEYS)} (settings go in [fixed], "
                            f"[grid] or [random])")
    task = data.get("task")
    if not isinstance(task, str) or not task:
        raise SpecError("the spec needs task = \"...\": one of "
                        f"{', '.join(T.BUILTIN)}, or \"package.module:function\"")
    spec = Spec(task=task, source=None if source is None else str(source))
    if task in T.BUILTIN:
        t = T.builtin(task)
        spec.defaults, choices = dict(t.defaults), t.choices
    elif ":" in task:
        try:
            fn = T.resolve_user(task, spec.paths())
        except SpecError:
            raise
        except ConfigurationError as exc:
            raise SpecError(str(exc)) from exc.__cause__
        spec.defaults, choices = T.user_defaults(fn), {}
    else:
        raise SpecError(f"unknown task {task!r}{_close(task, T.BUILTIN)}; the built-in tasks "
                        f"are: {', '.join(T.BUILTIN)}; for your own function give "
                        f"task = \"package.module:function\"")
    valid = None if spec.defaults is None else set(spec.defaults) | {"duration"}
    kind = spec._kind
    builtin_task = task in T.BUILTIN
    gains = None
    if builtin_task:
        from kdgc.control.gains import GAINS

        gains = GAINS[T.builtin(task).law]

    def check(name, value, where):
        v = _check_value(name, value, kind(name), choices.get(name), where)
        return _check_range(name, v, where, gains) if builtin_task or name == "duration" \
            else v

    if "duration" in data:
        spec.duration = _check_value("duration", data["duration"], float, None, "")
        if spec.duration <= 0:
            raise SpecError(f"duration must be > 0 [s], got {spec.duration}")
    spec.seed = _int(data.get("seed", 0), "seed")
    spec.max_points = _int(data.get("max_points", MAX_POINTS), "max_points", minimum=1)
    engine = data.get("engine", "kdgc")
    if not isinstance(engine, str) or engine not in ENGINES:
        raise SpecError(f"engine must be one of {', '.join(map(repr, ENGINES))}, got "
                        f"{engine!r}{_close(str(engine), ENGINES)}")
    spec.engine = engine

    for section in ("fixed", "grid", "random", "plots", "best"):
        if section in data and not isinstance(data[section], dict):
            raise SpecError(f"[{section}] must be a table, got {type(data[section]).__name__}")
    for name, value in _flatten(data.get("fixed", {}), where="[fixed]").items():
        _names_check(name, valid, task)
        spec.fixed[name] = check(name, value, "[fixed]")
    reserved = _reserved()
    for name, values in _flatten(data.get("grid", {}), where="[grid]").items():
        _names_check(name, valid, task)
        _reserved_check(name, reserved, "[grid]")
        if not isinstance(values, list) or not values:
            raise SpecError(f"[grid] {name!r} must be a non-empty list of values, got "
                            f"{values!r}; write \"{name}\" = [v1, v2, ...]")
        spec.grid[name] = [check(name, v, "[grid]") for v in values]
        if len(set(map(repr, spec.grid[name]))) != len(values):
            raise SpecError(f"[grid] {name!r} lists a value twice: {values!r}")
    rnd = dict(data.get("random", {}))
    if rnd:
        spec.samples = _int(rnd.pop("samples", None), "[random] samples", minimum=1)
        spec.random_seed = _int(rnd.pop("seed", spec.seed), "[random] seed")
        for name, dist in _flatten(rnd, where="[random]").items():
            _names_check(name, valid, task)
            _reserved_check(name, reserved, "[random]")
            d = _dist(name, dist, kind(name), choices.get(name))
            if builtin_task or name == "duration":
                for v in d.get("choices", [d.get("min"), d.get("max")]):
                    _check_range(name, v, "[random]", gains)
            spec.random[name] = d
        if not spec.random:
            raise SpecError("[random] draws no setting: add e.g. \"contact.friction\" = "
                            "[0.0, 0.5] next to samples")
    both = set(spec.grid) & set(spec.random)
    if both:
        raise SpecError(f"{', '.join(sorted(both))} is both in [grid] and in [random]; sweep "
                        f"each setting in one of them")
    twice = set(spec.fixed) & set(spec.swept)
    if twice:
        raise SpecError(f"{', '.join(sorted(twice))} is both in [fixed] and swept "
                        f"([grid] or [random]); give each setting in one section")
    for name, top in (("duration", spec.duration is not None), ("engine", "engine" in data)):
        if top and (name in spec.fixed or name in spec.swept):
            raise SpecError(f"{name} is given at the top and as a setting; give it once")
    if not builtin_task and spec.duration is None and "duration" not in spec.fixed \
            and "duration" not in spec.swept and "duration" not in (spec.defaults or {}):
        raise SpecError(f"task {task!r} needs a duration: give duration = ... [s] at the "
                        f"top of the spec (or \"duration\" in the function's defaults); "
                        f"the task function gets it as settings[\"duration\"]")
    spec.plots = _plots(data.get("plots", {}), spec)
    spec.best = _best(data.get("best", {}))
    if not spec.points():
        raise SpecError("the spec has no points")
    if builtin_task:
        _check_periods(spec)
    return spec


def _int(value, name, minimum=0) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise SpecError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return value


def _dist(name, dist, kind, choices) -> dict:
    where = "[random]"
    if isinstance(dist, list):
        if len(dist) != 2:
            raise SpecError(f"{where} {name!r} = {dist!r}: give a range [min, max], "
                            f"{{ min = .., max = .., log = true }} or {{ choices = [..] }}")
        dist = {"min": dist[0], "max": dist[1]}
    if not isinstance(dist, dict):
        raise SpecError(f"{where} {name!r} = {dist!r}: give a range [min, max], "
                        f"{{ min = .., max = .., log = true }} or {{ choices = [..] }}")
    if "choices" in dist:
        if set(dist) != {"choices"} or not isinstance(dist["choices"], list) \
                or not dist["choices"]:
            raise SpecError(f"{where} {name!r}: {{ choices = [v1, v2, ...] }} takes a "
                            f"non-empty list and nothing else")
        return {"choices": [_check_value(name, v, kind, choices, where)
                            for v in dist["choices"]]}
    extra = set(dist) - {"min", "max", "log"}
    if extra or "min" not in dist or "max" not in dist:
        raise SpecError(f"{where} {name!r}: a range has min, max and optionally log "
                        f"(got {', '.join(sorted(dist))})")
    if kind is str:
        raise SpecError(f"{where} {name!r} is a string setting: give {{ choices = [..] }}")
    lo = _check_value(name, dist["min"], kind or float, None, where)
    hi = _check_value(name, dist["max"], kind or float, None, where)
    log = dist.get("log", False)
    if not isinstance(log, bool):
        raise SpecError(f"{where} {name!r}: log must be true or false")
    if not lo <= hi or (log and lo <= 0):
        raise SpecError(f"{where} {name!r}: need min <= max (and min > 0 with log = true), "
                        f"got min = {lo}, max = {hi}")
    return {"min": lo, "max": hi, "log": log}


def _plots(p: dict, spec: Spec) -> dict:
    for k in p:
        if k not in PLOT_KEYS:
            raise SpecError(f"unknown key {k!r} in [plots]; it takes {', '.join(PLOT_KEYS)}")
    for k in ("x", "y", "facet"):
        if k in p and p[k] not in spec.swept:
            raise SpecError(f"[plots] {k} = {p[k]!r} is not a swept setting; the swept "
                            f"settings are: {', '.join(spec.swept)}")
    pairs = p.get("pairs", [])
    if not isinstance(pairs, list) or any(
            not isinstance(q, list) or len(q) != 2 or any(n not in spec.swept for n in q)
            for q in pairs):
        raise SpecError(f"[plots] pairs must be a list of [x, y] pairs of swept settings "
                        f"({', '.join(spec.swept)}), got {pairs!r}")
    metrics = p.get("metrics", [])
    if not isinstance(metrics, list) or not all(isinstance(m, str) for m in metrics):
        raise SpecError(f"[plots] metrics must be a list of metric names, got {metrics!r}")
    for m in metrics:
        _metric_check(m, "[plots] metrics")
    return dict(p)


def _best(b: dict) -> dict:
    for k in b:
        if k not in BEST_KEYS:
            raise SpecError(f"unknown key {k!r} in [best]; it takes {', '.join(BEST_KEYS)}")
    if "n" in b:
        _int(b["n"], "[best] n", minimum=1)
    if "metric" in b:
        _metric_check(b["metric"], "[best] metric")
    return dict(b)


def load(spec) -> Spec:
    """A :class:`Spec` from a TOML file path, a TOML string holding ``task =``, a dict,
    or a Spec (returned as is).

    Raises:
        SpecError: no such file, bad TOML, or a spec that :func:`parse` refuses.
    """
    if isinstance(spec, Spec):
        return spec
    if isinstance(spec, dict):
        return parse(spec)
    if isinstance(spec, str) and "\n" in spec and "task" in spec:
        return _parse_text(spec, None, "the spec text")
    if not isinstance(spec, str | os.PathLike):
        raise SpecError(f"a sweep spec is a TOML file path, a dict or a Spec, got "
                        f"{type(spec).__name__}")
    path = Path(spec)
    if not path.is_file():
        raise SpecError(f"no sweep spec at '{path}' (no such file); give the path of a TOML "
                        f"file such as sweeps/paper_hybrid.toml")
    return _parse_text(path.read_text(), path, f"'{path}'")


def _parse_text(text: str, path, what: str) -> Spec:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{what} is not valid TOML: {exc}; quote dotted setting names "
                        f"(\"gains.K_F\" = [5.0, 10.0]) and write lists in brackets") from exc
    return parse(data, source=path)
