"""The force reference's shape decides what it is, as the README and docs/conventions.md
say where both shapes appear: m values are task coordinates (of which the hybrid law uses
the part along E_F), k values are the force along E_F; m = k reads task coordinates."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import kdgc

ROOT = Path(__file__).resolve().parents[1]


def _tau(robot, surface, force, f_meas, steps=3):
    """τ (steps, n) [N m] of a hybrid controller holding the start tip position."""
    p = robot.compute(robot.q0, np.zeros(robot.nv)).p
    ctrl = kdgc.HybridController(robot, surface, position=kdgc.Quintic(p, p, 1.0),
                                 force=force, tangential=None, dt=1e-3)
    v = np.array([0.1, -0.2, 0.3])
    return np.array([ctrl(k * 1e-3, robot.q0, v, f_meas) for k in range(steps)])


def test_task_coordinates_and_along_E_F_give_the_same_law():
    robot = kdgc.load_robot("planar3", load_visuals=False)
    p = robot.compute(robot.q0, np.zeros(3)).p
    wall = kdgc.Plane(point=p, normal=[1.0, 0.0])   # E_F = +x
    f = np.array([12.0, 1.5])
    along = _tau(robot, wall, kdgc.LSPB([10.0], [50.0], 1.0, 0.2), f)
    task = _tau(robot, wall, kdgc.LSPB([10.0, 0.0], [50.0, 0.0], 1.0, 0.2), f)
    tangential = _tau(robot, wall, kdgc.LSPB([10.0, 7.0], [50.0, 7.0], 1.0, 0.2), f)
    np.testing.assert_allclose(task, along, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(tangential, along, rtol=1e-12, atol=1e-9)  # part dropped
    # a tilted wall: (10, 0) in task coordinates is 10 cos 30° along its normal
    tilt = kdgc.Plane(point=p, normal=[np.cos(np.pi / 6), np.sin(np.pi / 6)])
    c = np.cos(np.pi / 6)
    np.testing.assert_allclose(
        _tau(robot, tilt, kdgc.LSPB([10.0, 0.0], [50.0, 0.0], 1.0, 0.2), f),
        _tau(robot, tilt, kdgc.LSPB([10.0 * c], [50.0 * c], 1.0, 0.2), f),
        rtol=1e-12, atol=1e-9)
    with pytest.raises(kdgc.ConfigurationError, match=r"\(2,\) in task coordinates or "
                                                      r"\(1,\) along E_F"):
        _tau(robot, wall, kdgc.LSPB([1.0, 2.0, 3.0], [1.0, 2.0, 3.0], 1.0, 0.2), f)


def _flat(text: str) -> str:
    return " ".join(text.split())


def test_the_docs_say_which_shape_is_which_where_both_appear():
    readme = (ROOT / "README.md").read_text()
    usage = readme[readme.index("\n## Usage\n"):]
    usage = _flat(usage[:usage.index("\n### ")])
    assert "LSPB(start=[10.0, 0.0]" in usage  # task coordinates here ...
    assert re.search(r"m values.*are a force in task coordinates.*along the surface normal "
                     r"E_F.*k values, one per constraint.*are the force along E_F.*When m = k "
                     r"it is read in task coordinates", usage)
    robustness = readme[readme.index("\n## Robustness\n"):]
    assert "LSPB(start=[10.0], goal=[50.0], duration=1.0, blend=0.2)   # k = 1 value: along " \
           "E_F" in robustness  # ... along E_F there
    conventions = _flat((ROOT / "docs" / "conventions.md").read_text())
    assert re.search(r"\*\*Force reference f_d\.\*\* Its shape says what it is\. A reference "
                     r"of m values is a force in task coordinates.*A reference of k values.*is "
                     r"the force along E_F.*When m = k the reference is read in task "
                     r"coordinates", conventions)
    assert "(10, 0) → (50, 0) N in task coordinates" in conventions
