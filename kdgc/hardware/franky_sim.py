"""franky-sim's FR3 in kdgc's model: the arm that franky-sim (a libfranka-protocol server
with an FR3 in MuJoCo, ``pip install franky-sim``) simulates.

franky-sim's MJCF gives the FR3's joints a motor armature (0.195 kg m² on joints 1-4,
0.074 on 5-7), Coulomb friction (1.137 N m on joints 1-4) and damping (0.21 N m s/rad),
none of which its ``load_model()`` reports: a controller on kdgc's plain FR3 model meets an
arm whose last joint is 37 times heavier than it thinks. :func:`robot` is
``kdgc.load_robot("fr3")`` with those joint parameters (``Robot.with_joints``), read from
the installed franky-sim (docs/hardware.md, "franky-sim").
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from kdgc.errors import ConfigurationError


def _mjcf() -> Path:
    try:
        import franky_sim
    except ImportError as exc:
        raise ConfigurationError("franky-sim's FR3 needs franky-sim: pip install "
                                 "'kdgc[franka]'") from exc
    return Path(franky_sim.__file__).parent / "assets" / "fr3.xml"


def joints() -> dict:
    """franky-sim's FR3 joint parameters, read from its MJCF (franky_sim/assets/fr3.xml):
    ``armature`` [kg m²] (the motor inertia, which its ``load_model()`` leaves out, as
    libfranka's does), ``friction`` [N m] (MuJoCo's ``frictionloss``) and ``damping``
    [N m s/rad] of joints 1-7, each (7,): the arguments of :meth:`kdgc.Robot.with_joints`.
    """
    root = ET.parse(_mjcf()).getroot()
    default = next(d for d in root.iter("default") if d.get("class") == "fr3")
    base = default.find("joint").attrib
    named = {j.get("name"): j.attrib for j in root.iter("joint") if j.get("name")}
    return {key: np.array([float(named[f"fr3_joint{i}"].get(attr, base.get(attr, 0.0)))
                           for i in range(1, 8)])
            for key, attr in (("armature", "armature"), ("friction", "frictionloss"),
                              ("damping", "damping"))}


def robot():
    """``kdgc.load_robot("fr3")`` with franky-sim's joint parameters (:func:`joints`)."""
    from kdgc.registry import load_robot

    return load_robot("fr3").with_joints(**joints())
