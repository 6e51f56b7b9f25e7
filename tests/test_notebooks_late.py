"""The longest notebooks run top to bottom (tests/test_notebooks.py runs the others and
checks them all): a file of their own, so that the parallel suite (its workers steal
tests from each other) runs them beside the others."""

from __future__ import annotations

import pytest

pytest.importorskip("nbformat", reason="pip install -e '.[test]' installs nbformat")
pytest.importorskip("nbclient", reason="pip install -e '.[test]' installs nbclient")

from test_notebooks import LATE, PATHS, run_top_to_bottom  # noqa: E402

LATE_PATHS = [p for p in PATHS if p.stem.startswith(LATE)]


def test_the_late_notebooks_are_there():
    assert len(LATE_PATHS) == len(LATE)


@pytest.mark.parametrize("path", LATE_PATHS, ids=[p.stem for p in LATE_PATHS])
def test_runs_top_to_bottom(path):
    run_top_to_bottom(path)
