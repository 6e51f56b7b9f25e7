"""Every notebook in notebooks/ runs top to bottom (its cells assert the numbers
they show) and is stored without outputs."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat", reason="pip install -e '.[test]' installs nbformat")
nbclient = pytest.importorskip("nbclient", reason="pip install -e '.[test]' installs nbclient")

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
PATHS = sorted(NOTEBOOKS.glob("*.ipynb"))
EXPECTED = {"01_quickstart", "02_paper_hybrid", "03_paper_impedance",
            "04_panda_table_and_curved", "05_mujoco_and_friction", "06_surface_task",
            "07_unknown_surface"}
#: the notebooks run by tests/test_notebooks_late.py (the longest, in a file of their own so
#: that the parallel suite, its workers stealing tests from each other, runs them beside these)
LATE = ("05_", "06_", "07_")
EARLY = [p for p in PATHS if not p.stem.startswith(LATE)]


def test_the_notebooks_are_there():
    assert EXPECTED <= {p.stem for p in PATHS}


@pytest.mark.parametrize("path", PATHS, ids=[p.stem for p in PATHS])
def test_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    assert nb.cells[0].cell_type == "markdown"  # explains the symbols before the code
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, cell.source[:60]
    assert any("assert" in c.source for c in nb.cells if c.cell_type == "code")


#: a name bound to a clock reading (t0 = time.perf_counter(), dt = time.time() - t0, ...)
CLOCK = re.compile(r"^\s*(\w+)\s*=\s*.*\btime\.(?:perf_counter|time|monotonic|process_time)"
                   r"(?:_ns)?\(\)", re.M)


@pytest.mark.parametrize("path", PATHS, ids=[p.stem for p in PATHS])
def test_no_assertion_on_the_notebook_s_own_run_time(path):
    """How long a notebook takes depends on the machine and its load: it may print it,
    but an assertion on it fails on a busy machine with nothing wrong."""
    nb = nbformat.read(path, as_version=4)
    code = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    clocks = set(CLOCK.findall(code))
    for line in code.splitlines():
        if line.lstrip().startswith("assert"):
            assert not clocks & set(re.findall(r"\w+", line)), line


@pytest.mark.parametrize("path", EARLY, ids=[p.stem for p in EARLY])
def test_runs_top_to_bottom(path):
    run_top_to_bottom(path)


def run_top_to_bottom(path):
    """Execute the notebook at ``path``: no error, the inline viewer and the figures shown."""
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOKS)}})
    client.execute()  # raises CellExecutionError with the failing cell's traceback
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if o.output_type == "error"]
    assert not errors
    shown = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
             if o.output_type in ("display_data", "execute_result")]
    kinds = {k for o in shown for k in o.get("data", {})}
    assert "text/html" in kinds  # the inline meshcat viewer
    if path.stem != "01_quickstart":
        assert "image/png" in kinds  # the figures
