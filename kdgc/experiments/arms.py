"""Arms for experiments beyond the registry: written here, loaded through
:meth:`kdgc.Robot.from_urdf` like any user's URDF."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from kdgc.robot import Robot

_URDF = """<?xml version="1.0"?>
<robot name="light{n}">
  <link name="base"/>{links}
</robot>
"""


def light_planar(n: int = 4, length: float = 0.15, mass: float = 0.3, directory=None) -> Robot:
    """A light planar arm of n revolute z joints (links of ``length`` [m] along x, rods of
    ``mass`` [kg]), task "xy", gravity off, tip frame "tip", bent start configuration:
    its effective mass along a wall normal is about 0.1 kg, a hundred times less than the
    paper's arm, so the paper's force gains are unstable on it against a stiff contact.

    The URDF is written to ``directory`` (default: a new temporary folder).
    """
    parts = []
    parent = "base"
    for i in range(n):
        parts.append(f"""
  <joint name="j{i}" type="revolute">
    <parent link="{parent}"/><child link="l{i}"/>
    <origin xyz="{0.0 if i == 0 else length} 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" effort="20" velocity="5"/>
  </joint>
  <link name="l{i}">
    <inertial><origin xyz="{length / 2} 0 0"/><mass value="{mass}"/>
      <inertia ixx="1e-5" iyy="{mass * length**2 / 12}" izz="{mass * length**2 / 12}"
               ixy="0" ixz="0" iyz="0"/></inertial>
  </link>""")
        parent = f"l{i}"
    parts.append(f"""
  <joint name="tip_joint" type="fixed"><parent link="{parent}"/><child link="tip"/>
    <origin xyz="{length} 0 0"/></joint>
  <link name="tip"/>""")
    folder = Path(directory) if directory is not None else Path(tempfile.mkdtemp())
    path = folder / f"light{n}.urdf"
    path.write_text(_URDF.format(n=n, links="".join(parts)))
    q0 = np.resize(np.array([-0.9, 0.8, 0.7, 0.6]), n)
    return Robot.from_urdf(path, "tip", task="xy", q0=q0, gravity=[0.0, 0.0, 0.0],
                           load_visuals=False, name=f"light{n}")
