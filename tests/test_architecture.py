"""The package's layout (docs/architecture.md): no import circle, no import that runs
back up a layer, old module paths and names that still work (with a warning), and the
heavy subpackages imported only when used."""

from __future__ import annotations

import ast
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

import kdgc

ROOT = Path(kdgc.__file__).resolve().parent

#: layers from the bottom up: a module may import its own layer and the layers below
#: (the package's face, kdgc/__init__.py and the command line, sits above all of them)
LAYERS = {
    "geometry": 0,     # kdgc/*.py: the arm, its split, surfaces, the KDGC model, errors
    "control": 1,      # kdgc/control: laws, controllers, the step, stability
    "simulation": 2,   # kdgc/simulation: the loop, results, contacts, engines
    "viz": 3,          # kdgc/viz: scenes of robots, and replays of runs
    "hardware": 3,     # kdgc/hardware: the robots (a Franka) the control loop drives
    "experiments": 3,  # kdgc/experiments: the paper's and the validation runs
    "sweep": 4,        # kdgc/sweep: parameter sweeps on Dask
    "face": 5,         # kdgc/__init__.py, kdgc/cli.py
}
FACE = ("kdgc", "kdgc.cli")


def _modules() -> dict:
    out = {}
    for f in ROOT.rglob("*.py"):
        parts = list(f.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


def _imports(path: Path, modules: dict) -> set:
    """kdgc modules imported anywhere in ``path`` (module level and inside functions)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                found.add(sub if sub in modules else node.module)
    return {m for m in found if m in modules}


def _layer(module: str) -> str:
    if module in FACE:
        return "face"
    parts = module.split(".")
    if len(parts) == 2 and not (ROOT / parts[1]).is_dir():
        return "geometry"
    return parts[1]


GRAPH = {m: _imports(f, _modules()) - {m} for m, f in _modules().items()}


def test_every_package_has_a_layer():
    unknown = sorted({_layer(m) for m in GRAPH} - set(LAYERS))
    assert not unknown, f"give these packages a layer in LAYERS and docs/architecture.md: {unknown}"


def test_no_import_runs_back_up_a_layer():
    up = [(a, b) for a, bs in GRAPH.items() for b in bs
          if LAYERS[_layer(b)] > LAYERS[_layer(a)]
          or (LAYERS[_layer(b)] == LAYERS[_layer(a)] and _layer(a) != _layer(b))]
    assert not up, f"imports that run back up (or across) a layer: {up}"


def test_no_import_circle():
    index, low, stack, on, circles = {}, {}, [], set(), []

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                circles.append(sorted(comp))

    for v in GRAPH:
        if v not in index:
            visit(v)
    assert not circles, f"import circles: {circles}"


def test_the_graph_is_read_from_the_code():
    # (the checks above would pass on an empty graph)
    assert "kdgc.control.controllers" in GRAPH["kdgc.simulation.preflight"]
    assert "kdgc.control.gains" in GRAPH["kdgc.control.controllers"]
    assert len(GRAPH) > 60


@pytest.mark.parametrize("old, new", [
    ("kdgc.stability", "kdgc.control.stability"),
    ("kdgc.plant", "kdgc.simulation.engines.kdgc_engine"),
    ("kdgc.engines.mujoco_contact", "kdgc.simulation.engines.mujoco_contact"),
    ("kdgc.report", "kdgc.simulation.report"), ("kdgc.model", "kdgc.dynamics")])
def test_an_old_module_path_gives_the_new_module_with_a_warning(old, new):
    code = (f"import warnings, importlib; warnings.simplefilter('error')\n"
            f"try:\n    importlib.import_module({old!r})\nexcept DeprecationWarning as w:\n"
            f"    print('warned', w)\nwarnings.simplefilter('ignore')\n"
            f"import {old} as a, {new} as b\nprint(a is b)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    first = old if old.count(".") == 1 else old.rsplit(".", 1)[0]  # (its package warns first)
    assert f"warned {first} is now " in out and out.strip().endswith("True"), out


@pytest.mark.parametrize("old, new", [("Damping", "DampedLeastSquares"),
                                      ("Constant", "ConstantReference"),
                                      ("Stack", "StackedReference")])
def test_an_old_name_gives_the_new_class_with_a_warning(old, new):
    with pytest.warns(DeprecationWarning, match=f"kdgc.{old} is now kdgc.{new}"):
        cls = getattr(kdgc, old)
    assert cls is getattr(kdgc, new)
    with pytest.raises(AttributeError, match="no attribute 'Nonexistent'"):
        kdgc.Nonexistent  # noqa: B018


def test_all_is_sorted_complete_and_exports_every_error():
    # isort's order: CONSTANTS, then Classes, then functions, each alphabetical
    assert kdgc.__all__ == sorted(kdgc.__all__, key=lambda s: (
        0 if s.isupper() else 1 if s[0].isupper() else 2, s))
    assert len(set(kdgc.__all__)) == len(kdgc.__all__)
    errors = {name for name in dir(kdgc.errors) if isinstance(getattr(kdgc.errors, name), type)
              and issubclass(getattr(kdgc.errors, name), kdgc.KdgcError | kdgc.KdgcWarning)}
    assert errors <= set(kdgc.__all__), sorted(errors - set(kdgc.__all__))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in kdgc.__all__:
            getattr(kdgc, name)


def test_import_kdgc_loads_no_sweep_replay_or_table_library():
    code = ("import sys, kdgc\n"
            "heavy = [m for m in ('pandas', 'dask', 'distributed', 'meshcat', 'matplotlib') "
            "if m in sys.modules]\nprint(heavy)\nimport kdgc.sweep, kdgc.viz\n"
            "print(kdgc.sweep.run.__module__, kdgc.viz.show.__module__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.splitlines()
    assert out[0] == "[]", out
    assert out[1] == "kdgc.sweep.runner kdgc.viz"


def test_every_robot_test_is_in_a_file_make_test_runs_them_from():
    """make test runs the robot-marked tests (a 1 kHz loop against franky-sim in real
    time) alone, from its ROBOT_TESTS files only (tests/test_franka*.py), after the
    parallel run that deselects them: a robot test in another file would run nowhere."""
    import re
    from fnmatch import fnmatch

    tests = Path(__file__).resolve().parent
    mark = re.compile(r"^\s*(pytestmark\s*=.*|@)pytest\.mark\.robot\b", re.M)
    marked = sorted(p.name for p in tests.glob("test_*.py")
                    if mark.search(p.read_text(encoding="utf-8")))
    assert marked and all(fnmatch(name, "test_franka*.py") for name in marked), marked
    assert "$(wildcard tests/test_franka*.py)" in (tests.parent / "Makefile").read_text()
