"""The laws' modules (docs/architecture.md, "A law is one module"): each law carries its
gains, reference, compiled kernel, flags and loop model, and the compiled step's cache
stamp covers every kernel's source."""

from __future__ import annotations

import inspect
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

import kdgc
from kdgc.control import _layout as L
from kdgc.control.laws import GAINS, KERNELS, LAWS, code, osc_joint_acceleration
from kdgc.control.laws.base import Gains, names, packed


@pytest.mark.parametrize("name", list(LAWS))
def test_each_law_module_carries_its_whole_law(name):
    law = LAWS[name]
    assert law.NAME == name and code(name) == list(LAWS).index(name)
    assert issubclass(law.GAINS, Gains) and law.GAINS.law == name and GAINS[name] is law.GAINS
    assert law.JOINT_MAP in L.JOINT_MAPS and law.kernel in KERNELS
    assert inspect.getmodule(law.kernel) is law  # (its own kernel, in its own module)
    assert isinstance(law.FORCE, bool)
    g = law.GAINS()
    assert packed(g) == [float(getattr(g, f)) for f in names(g)]
    # every field has a unit and a meaning; the loop model is the law's own
    assert all(f.metadata["unit"] and f.metadata["meaning"] for f in fields(g))
    assert len(g.motion_loop()) == 3 and len(g.null_loop()) == 2
    row, integral = g.force_loop(np.eye(3)[0], np.eye(3)[1], np.eye(3)[2], np.zeros(3), 2.0)
    assert row.shape == (3,) and isinstance(integral, bool)
    base = law.GAINS.designed(30.0, 100.0)
    assert base.motion_loop()[0] == pytest.approx(900.0 / getattr(base, "M_P", 1.0))
    assert all(type(c) is law.GAINS for c in base.with_force_gain(5.0))
    # the reference and the kernel take the same inputs in every law
    assert "G" in inspect.signature(law.reference).parameters
    assert list(inspect.signature(law.kernel).parameters) == list(
        inspect.signature(KERNELS[0]).parameters)


def test_the_force_laws_are_the_ones_that_command_a_force():
    assert {n for n, law in LAWS.items() if law.FORCE} == {"hybrid", "osc"}
    assert kdgc.HybridController.law == "hybrid" and kdgc.OSCHybridController.law == "osc"


def test_the_compiled_steps_stamp_covers_every_kernel_source():
    """numba reloads a cached step when _compiled.py is unchanged, whatever the laws'
    modules did: the stamp the step checks must change with every source compiled in."""
    sources = {Path(p).resolve() for p in L._KERNEL_SOURCES}
    compiled_in = {Path(inspect.getsourcefile(f)).resolve()
                   for f in (*KERNELS, osc_joint_acceleration)}
    assert compiled_in <= sources, compiled_in - sources


def test_the_stamp_changes_with_a_kernel_source(monkeypatch):
    before = L._stamp()
    target = Path(inspect.getsourcefile(KERNELS[0])).resolve()
    original = Path.read_bytes

    def edited(self):
        data = original(self)
        return data + b"\n# edited" if self.resolve() == target else data

    monkeypatch.setattr(Path, "read_bytes", edited)
    assert L._stamp() != before
