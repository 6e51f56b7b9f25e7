"""Robot/task/surface cases and null objectives shared by the tests that compare
implementations of one control step (tests/test_fast.py, tests/test_numpy_kernels.py),
and the scenes several test files run."""

from __future__ import annotations

import numpy as np

import kdgc

#: (robot, task, surface factory): flat, curved, k = 2 and free space on three arms
STEP_CASES = [
    ("planar3", "xy", lambda: kdgc.Plane([0.4, 0.0], [1.0, 0.0])),
    ("planar3", "xy", lambda: kdgc.Sphere([0.7, 0.0], 0.3)),
    ("planar3", "xy", lambda: None),
    ("panda", "position", lambda: kdgc.Cylinder([0.5, 0, 0], [0, 0, 1], 0.3)),
    ("panda", "position", lambda: kdgc.Plane([0, 0, 0.3], [0, 0, -1])),
    ("panda", "pose", lambda: kdgc.Plane([0, 0, 0.3], [0, 0, -1])),
    ("panda", "pose", lambda: kdgc.Sphere([0.3, 0, 0.2], 0.3)),
    ("panda", "pose", lambda: None),
    ("xarm7", "position", lambda: kdgc.Intersection(kdgc.Plane([0, 0, 0.4], [0, 0, -1]),
                                                    kdgc.Sphere([0.4, 0, 0.4], 0.3))),
]

#: the shipped null objectives, by name
NULLS = {"manipulability": lambda r: kdgc.Manipulability(10.0),
         "posture": lambda r: kdgc.JointPosture(r.q0, 2.0), "none": lambda r: None}


def step_controllers(name, task, surf, null, law, variants, **extra):
    """The robot and one controller per (backend, diagnostics) in ``variants``, all
    built alike: a short straight reference (the start orientation held for "pose"),
    a force ramp along E_F for the hybrid law, integral null gain and D_v on."""
    import numpy as np

    robot = kdgc.load_robot(name, task=task, load_visuals=False)
    s0 = robot.compute(robot.q0, np.zeros(robot.nv))
    pos = kdgc.Quintic(s0.p, s0.p + 0.05, 1.0)
    if task == "pose":
        pos = kdgc.HoldOrientation(pos, s0.R)

    def build(backend, diagnostics):
        kw = dict(position=pos, null=NULLS[null](robot), diagnostics=diagnostics,
                  backend=backend, **extra)
        if law == "hybrid":
            k = 0 if surf is None else surf.k
            force = kdgc.LSPB([5.0] * k, [15.0] * k, 1.0, 0.2) if k else None
            return kdgc.HybridController(robot, surf, kdgc.HybridGains(I_n=3.0, D_v=100.0),
                                         force=force, **kw)
        return kdgc.ImpedanceController(robot, surf, **kw)

    return robot, [build(b, d) for b, d in variants]


def assert_same_steps(robot, ref, other, seed, steps=6, scale=0.2):
    """Both controllers give the same τ (1e-10 relative) and integrators on random states."""
    import numpy as np

    rng = np.random.default_rng(seed)
    for k in range(steps):
        q = robot.q0 + scale * rng.normal(size=robot.nq)
        v = rng.normal(size=robot.nv)
        f = 5.0 * rng.normal(size=robot.task_dim)
        ta, tb = ref(0.1 * k, q, v, f), other(0.1 * k, q, v, f)
        assert np.linalg.norm(ta - tb) <= 1e-10 * np.linalg.norm(ta)
    for z in ("z_P", "z_F", "z_n"):
        np.testing.assert_allclose(getattr(other, z), getattr(ref, z), rtol=1e-10, atol=1e-14)


#: a point mass on three prismatic joints (x, y, z) with its tip 0.1 m below, as a URDF
#: (``.format(mass=...)``: the z link's mass [kg]); the MuJoCo tests' simplest arm
CARTESIAN = """<?xml version="1.0"?>
<robot name="cartesian">
  <link name="base"/>
  <joint name="x" type="prismatic"><parent link="base"/><child link="lx"/>
    <axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="100" velocity="1"/></joint>
  <link name="lx"><inertial><mass value="1.0"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="y" type="prismatic"><parent link="lx"/><child link="ly"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="100" velocity="1"/></joint>
  <link name="ly"><inertial><mass value="1.0"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="z" type="prismatic"><parent link="ly"/><child link="lz"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="100" velocity="1"/></joint>
  <link name="lz"><inertial><mass value="{mass}"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="tool" type="fixed"><parent link="lz"/><child link="tip"/>
    <origin xyz="0 0 -0.1"/></joint>
  <link name="tip"/>
</robot>
"""


def resting_on_a_table(robot):
    """The tip resting at 0 N on a 1e5 N/m, 100 N s/m table through its start point
    (material below) and a hybrid controller holding it there while it presses 0 -> 10 N
    (LSPB, 0.3 s): (the table's contact, a function making a new controller). The case of
    a force sensor with a bias it is not told (tests/test_report.py, tests/test_hardware.py)."""
    p0 = robot.compute(robot.q0, np.zeros(robot.nv)).p
    table = kdgc.Plane(p0, [0.0, 0.0, -1.0])

    def controller():
        return kdgc.HybridController(robot, table, position=kdgc.ConstantReference(p0),
                                     force=kdgc.LSPB([0.0], [10.0], 0.3, 0.1),
                                     null=kdgc.Manipulability(10.0))

    return kdgc.SpringDamperContact(table, 1e5, 100.0), controller
