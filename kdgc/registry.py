"""The robot registry: ``kdgc.ROBOTS`` and :func:`load_robot`.

Each entry is a frozen :class:`RobotDescription`; the mapping is sorted by name.
URDFs shipped with kdgc live in the top-level ``robots/`` folder of the source
tree, installed as ``kdgc/_robots`` in a wheel; others come from the installed
``example-robot-data`` package.
"""

from __future__ import annotations

import site
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pinocchio as pin

from kdgc.errors import ConfigurationError, KdgcError
from kdgc.robot import AUTO_LOCK, Robot, _lock_spec, auto_locked_joints

#: keyword arguments of :meth:`Robot.from_urdf` that :func:`load_robot` passes on
#: (``task`` and ``gravity`` are arguments of load_robot itself)
OVERRIDABLE = ("tip_frame", "q0", "locked_joints", "package_dirs", "name", "load_visuals",
               "tool")


def robots_dir() -> Path:
    """Folder holding kdgc's own robot descriptions (wheel or source tree)."""
    here = Path(__file__).resolve().parent
    for cand in (here / "_robots", here.parent / "robots"):
        if cand.is_dir():
            return cand
    raise KdgcError(
        f"kdgc's robots folder is missing (looked in {here / '_robots'} and "
        f"{here.parent / 'robots'}); reinstall kdgc"
    )


def example_robot_data_share() -> Path:
    """The ``share/`` folder of the installed example-robot-data package.

    Mesh paths in its URDFs read ``package://example-robot-data/...``, so this
    folder is the ``package_dirs`` entry that resolves them.
    """
    roots = list(sys.path)
    try:
        roots += site.getsitepackages() + [site.getusersitepackages()]
    except AttributeError:  # virtualenv without site.getsitepackages
        pass
    for root in roots:
        cand = Path(root) / "cmeel.prefix" / "share"
        if (cand / "example-robot-data" / "robots").is_dir():
            return cand
    raise KdgcError(
        "example-robot-data is not installed (no cmeel.prefix/share/example-robot-data "
        "on sys.path); install it with: pip install example-robot-data"
    )


@dataclass(frozen=True)
class RobotDescription:
    """How to load one robot of the registry.

    Attributes:
        name: registry key.
        urdf: path of the URDF relative to its source ("kdgc" or "example-robot-data").
        source: "kdgc" (this package's robots/ folder) or "example-robot-data".
        tip_frame: task frame.
        task: default task kind.
        q0: start configuration [rad], in the joint order of the model with
            ``locked_joints`` locked.
        locked_joints: joints locked at zero (e.g. gripper fingers).
        gravity: default gravity [m/s²] in the world frame, None for Pinocchio's.
        doc: one line on what it is.
        meshes: "package/folder" of an installed Python package holding the meshes the
            URDF names relative to itself (not shipped with kdgc), or "".
    """

    name: str
    urdf: str
    source: str
    tip_frame: str
    task: str
    q0: tuple
    locked_joints: tuple = ()
    gravity: tuple | None = None
    doc: str = ""
    tasks: tuple = field(default=("xy", "position", "pose"))
    meshes: str = ""

    def urdf_path(self) -> Path:
        """Absolute path of the URDF file."""
        if self.source == "kdgc":
            return robots_dir() / self.urdf
        return example_robot_data_share() / "example-robot-data" / "robots" / self.urdf

    def package_dirs(self) -> list[str]:
        """Directories resolving the URDF's ``package://`` mesh paths."""
        if self.source == "kdgc":
            return [str(robots_dir())] + _mesh_dirs(self.meshes)
        return [str(example_robot_data_share())]

    def load(self, task: str | None = None, gravity="default", **kwargs) -> Robot:
        """Build the :class:`Robot` (see :func:`load_robot`)."""
        task = task or self.task
        if task not in self.tasks:
            raise ConfigurationError(
                f"robot '{self.name}' supports tasks {', '.join(self.tasks)}, not {task!r}"
            )
        unknown = [k for k in kwargs if k not in OVERRIDABLE]
        if unknown:
            fix = ("; to load another URDF use kdgc.Robot.from_urdf(path, tip_frame=...)"
                   if "path" in unknown else "")
            raise ConfigurationError(
                f"load_robot('{self.name}') got unexpected keyword argument(s) "
                f"{', '.join(repr(k) for k in unknown)}; it accepts task, gravity and "
                f"{', '.join(OVERRIDABLE)}{fix}"
            )
        g = self.gravity if isinstance(gravity, str) and gravity == "default" else gravity
        args = {"tip_frame": self.tip_frame, "package_dirs": self.package_dirs(),
                "locked_joints": self.locked_joints, "q0": np.array(self.q0, dtype=float),
                "name": self.name}
        relock = "locked_joints" in kwargs and "q0" not in kwargs
        if relock:  # the registry's q0 is for its own locks: re-place it by joint name
            start = self._start_positions()
            locks = kwargs["locked_joints"]
            if isinstance(locks, str) and locks == AUTO_LOCK:  # resolved here, by name
                locks = auto_locked_joints(pin.buildModelFromUrdf(str(self.urdf_path())),
                                           kwargs.get("tip_frame", self.tip_frame))
            locks = _lock_spec(locks)
            kwargs["locked_joints"] = {j: start.get(j) if v is None else v
                                       for j, v in locks.items()}
            kwargs["q0"] = None
        args.update(kwargs)
        robot = Robot.from_urdf(self.urdf_path(), task=task, gravity=g, **args)
        if relock:
            dq = np.zeros(robot.nv)
            for jid in range(1, robot.model.njoints):
                joint, jn = robot.model.joints[jid], robot.model.names[jid]
                if jn in start and joint.nv == 1:
                    dq[joint.idx_v] = start[jn]
            robot.q0 = robot.configuration(dq)
        return robot

    def _start_positions(self) -> dict[str, float]:
        """Joint name → start position of :attr:`q0` [rad] (the registry's own locks)."""
        model = pin.buildModelFromUrdf(str(self.urdf_path()))
        free = [n for n in list(model.names)[1:] if n not in self.locked_joints]
        return dict(zip(free, self.q0, strict=True))


def _mesh_dirs(where: str) -> list[str]:
    """[the folder ``where`` = "package/folder" of an installed package], or [] when the
    package is not installed (the robot then loads without its visual geometry)."""
    if not where:
        return []
    import importlib.util

    package, _, folder = where.partition("/")
    spec = importlib.util.find_spec(package)  # (does not import the package)
    if spec is None or not spec.origin:
        return []
    path = Path(spec.origin).parent / folder
    return [str(path)] if path.is_dir() else []


_DESCRIPTIONS = [
    RobotDescription(
        name="fr3",
        urdf="fr3/fr3.urdf",
        source="kdgc",
        tip_frame="fr3_hand_tcp",
        task="position",
        q0=(0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785),
        locked_joints=("fr3_finger_joint1", "fr3_finger_joint2"),
        gravity=None,
        doc="Franka Research 3, 7 joints with its hand (fingers locked), tool pointing down; "
            "the model franky-sim serves (robots/fr3/README.md)",
        meshes="franky_sim/assets",
    ),
    RobotDescription(
        name="panda",
        urdf="panda_description/urdf/panda.urdf",
        source="example-robot-data",
        tip_frame="panda_hand_tcp",
        task="position",
        q0=(0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4),
        locked_joints=("panda_finger_joint1", "panda_finger_joint2"),
        gravity=None,
        doc="Franka Emika Panda, 7 joints (fingers locked), tool pointing down",
    ),
    RobotDescription(
        name="planar3",
        urdf="planar3/planar3.urdf",
        source="kdgc",
        tip_frame="tip",
        task="xy",
        q0=tuple(np.deg2rad([-90.0, 54.9928, 47.5458])),
        gravity=(0.0, 0.0, 0.0),
        doc="the paper's planar 3-DOF arm (Table 1), horizontal plane, tip at (0.4, -0.4) m",
        tasks=("xy",),
    ),
    RobotDescription(
        name="xarm7",
        urdf="xarm_description/urdf/xarm7.urdf",
        source="example-robot-data",
        tip_frame="link_eef",
        task="position",
        q0=(0.0, -0.3, 0.0, 0.9, 0.0, 1.2, 0.0),
        gravity=None,
        doc="UFactory xArm 7, 7 joints, a second redundant arm",
    ),
]

#: name → :class:`RobotDescription`, sorted by name
ROBOTS: Mapping[str, RobotDescription] = MappingProxyType(
    {d.name: d for d in sorted(_DESCRIPTIONS, key=lambda d: d.name)}
)


def load_robot(name: str | None = None, /, task: str | None = None, gravity="default",
               **kwargs) -> Robot:
    """Load a robot of the registry.

    Args:
        name: a key of :data:`ROBOTS` ("panda", "planar3", ...), given first
            (``load_robot(name="panda")`` also works when no other ``name`` is given;
            a ``name=`` keyword next to the robot sets the Robot's short name).
        task: task kind; default the robot's own (planar3: "xy", panda: "position").
        gravity: gravity vector (3,) [m/s²]; "default" keeps the registry's
            choice (planar3: off, i.e. a horizontal plane), None Pinocchio's −z.
        **kwargs: passed to :meth:`Robot.from_urdf`, overriding the registry's
            choice: ``tip_frame``, ``q0`` (nq,), ``locked_joints``, ``package_dirs``,
            ``name``, ``load_visuals`` (e.g. ``load_visuals=False``) and ``tool`` (a
            :class:`~kdgc.Tool` on the tip frame, which becomes its TCP). When
            ``locked_joints`` is given without ``q0``, the registry's start angles are
            kept for the joints that remain, and the newly locked joints are held at
            their start angle (unless a dict gives their position); with
            ``locked_joints="auto"`` (every joint that does not move the tip, see
            :meth:`Robot.from_urdf`) those without a start angle are held where
            ``"auto"`` holds them.

    Raises:
        ConfigurationError: unknown name (the valid names are listed), task or keyword
            argument.
    """
    if name is None:
        if "name" not in kwargs:
            raise ConfigurationError(
                f"load_robot needs the name of a robot; valid robots are: {', '.join(ROBOTS)}"
            )
        name = kwargs.pop("name")
    if not isinstance(name, str) or name not in ROBOTS:
        raise ConfigurationError(
            f"unknown robot {name!r}; valid robots are: {', '.join(ROBOTS)} "
            "(pass one name as a str, e.g. load_robot('panda'))"
        )
    return ROBOTS[name].load(task=task, gravity=gravity, **kwargs)
