"""The gains of the two laws: units as field metadata (read by the sweeps' labels and
``str``), the law each names, reprs that evaluate back, and bad values refused."""

from __future__ import annotations

import dataclasses

import pytest

import kdgc
from kdgc.control.gains import GAINS, gain_units
from kdgc.sweep import tasks


@pytest.mark.parametrize("cls, law", [(kdgc.HybridGains, "hybrid"),
                                      (kdgc.ImpedanceParams, "impedance")])
def test_each_gains_class_names_its_law_and_every_field_has_a_unit(cls, law):
    assert cls.law == law and GAINS[law] is cls
    units = gain_units(cls)
    assert set(units) == {f.name for f in dataclasses.fields(cls)}
    assert all(isinstance(u, str) and u for u in units.values())
    assert "law" not in units  # a class attribute, not a gain


def test_the_units_follow_the_laws_equations():
    h, z = gain_units(kdgc.HybridGains), gain_units(kdgc.ImpedanceParams)
    # hybrid: accelerations from errors (eqs. 36-38); impedance: forces (eqs. 28-30)
    assert (h["K_P"], h["D_P"], h["I_P"], h["K_F"], h["I_F"], h["D_v"]) == \
        ("1/s²", "1/s", "1/s³", "-", "1/s", "N s/m")
    assert (z["K_P"], z["D_P"], z["M_P"], z["K_F"], z["D_F"], z["M_F"]) == \
        ("N/m", "N s/m", "kg", "N/m", "N s/m", "kg")


@pytest.mark.parametrize("task", tasks.BUILTIN)
def test_sweep_labels_carry_the_units_of_their_tasks_law(task):
    law = tasks.builtin(task).law
    units = tasks.units_of(task)
    for name, unit in gain_units(GAINS[law]).items():
        assert units[f"gains.{name}"] == unit
    if law == "impedance":
        assert units["gains.K_P"] == "N/m" and units["gains.K_F"] == "N/m"


def test_a_user_task_has_no_gain_units_to_guess():
    assert not any(k.startswith("gains.") for k in tasks.units_of("mymodule:my_task"))


@pytest.mark.parametrize("gains", [kdgc.HybridGains(K_F=2.5, D_v=100.0),
                                   kdgc.ImpedanceParams(K_F=123.0, M_F=2.0)])
def test_repr_evaluates_back_and_str_shows_the_units(gains):
    assert eval(repr(gains), {type(gains).__name__: type(gains)}) == gains  # noqa: S307
    text = str(gains)
    for name, unit in gain_units(gains).items():
        assert f"{name} = " in text and f"[{unit}]" in text


@pytest.mark.parametrize("cls", [kdgc.HybridGains, kdgc.ImpedanceParams])
@pytest.mark.parametrize("value, match", [(True, "a bool"), (-1.0, ">= 0"),
                                          (float("nan"), "NaN"), ("x", "text")])
def test_a_bad_gain_is_refused_naming_it(cls, value, match):
    with pytest.raises(kdgc.KdgcError, match=match) as info:
        cls(K_P=value)
    assert "K_P" in str(info.value)


def test_the_controllers_name_their_law_and_gains():
    robot = kdgc.load_robot("planar3")
    wall = kdgc.Plane(point=[0.4, 0.0], normal=[1.0, 0.0])
    ref = kdgc.Quintic(start=[0.4, -0.4], goal=[0.4, 0.0], duration=1.0)
    h = kdgc.HybridController(robot, wall, position=ref, backend="numpy")
    z = kdgc.ImpedanceController(robot, wall, position=ref, backend="numpy")
    assert (h.law, h.law_gains) == ("hybrid", h.gains)
    assert (z.law, z.law_gains) == ("impedance", z.params)
    with pytest.raises(kdgc.ConfigurationError, match="kdgc.ImpedanceParams"):
        z.params = kdgc.HybridGains()
