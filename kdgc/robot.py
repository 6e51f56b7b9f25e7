"""A redundant arm in Pinocchio, with one model pass per control step.

Frames and conventions (written once, here):

* Every Jacobian is the frame Jacobian of the tip frame in
  ``LOCAL_WORLD_ALIGNED`` (origin at the tip, axes of the world frame): its
  linear rows map q̇ to the velocity of the tip point [m/s] in world axes, its
  angular rows to the angular velocity [rad/s] in world axes.
* Task coordinates p: ``"xy"`` = (x, y) of the tip [m] (m = 2); ``"position"``
  = (x, y, z) [m] (m = 3); ``"pose"`` = position plus orientation (m = 6,
  [linear; angular]); its velocity is the twist (v [m/s]; ω [rad/s]) in world
  axes.
* Forces f in task coordinates are what the robot applies on the environment
  [N] (and moment [N m] for ``"pose"``), so that τ = M q̈ + h + Jᵀ f.
"""

from __future__ import annotations

import os
import threading
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from kdgc._checks import as_array, as_scalar
from kdgc.errors import (
    ConfigurationError,
    KdgcError,
    ShapeError,
    UnknownFrameError,
    UnnormalizedConfiguration,
    URDFError,
)
from kdgc.tool import Tool, attach_tool, detach_tool, require_tool
from kdgc.urdf import mimic_joints, validate_urdf

#: rows of the 6-D LOCAL_WORLD_ALIGNED frame Jacobian used by each task kind
TASK_ROWS = {"xy": (0, 1), "position": (0, 1, 2), "pose": (0, 1, 2, 3, 4, 5)}
#: number of position coordinates (the part a constraint surface acts on)
POSITION_DIM = {"xy": 2, "position": 3, "pose": 3}
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: tolerance on |‖u‖² − 1| of the unit-vector part of a configuration (cos θ, sin θ)
UNIT_TOL = 1e-6
#: where the unit vector sits in the configuration of joints with nq ≠ nv: (start, size)
_UNIT_PART = {
    "JointModelRUBX": (0, 2), "JointModelRUBY": (0, 2), "JointModelRUBZ": (0, 2),
    "JointModelRevoluteUnboundedUnaligned": (0, 2), "JointModelPlanar": (2, 2),
    "JointModelSpherical": (0, 4), "JointModelFreeFlyer": (3, 4),
}


def mass_matrix(model: pin.Model, data: pin.Data, q) -> np.ndarray:
    """M(q) (nv, nv) [kg m²], symmetric, a new array: Pinocchio's crba fills the upper
    triangle only (the model's armature included)."""
    M = pin.crba(model, data, q)
    return np.triu(M) + np.triu(M, 1).T


@dataclass(frozen=True, eq=False)
class Snapshot:
    """Kinematics and dynamics of a robot at one state (q, v).

    All Jacobians are expressed in LOCAL_WORLD_ALIGNED at the tip (see module doc).

    Attributes:
        q: configuration (nq,) [rad or m].
        v: joint velocity (n,) [rad/s or m/s].
        M: joint-space inertia matrix (n, n) [kg m²].
        h: all non-inertial joint torques (Coriolis, centrifugal, gravity) (n,) [N m].
        J: task Jacobian (m, n).
        Jdot: its time derivative along v (m, n) [1/s].
        p: tip position (2,) for "xy", else (3,) [m], world frame.
        pdot: task velocity J v (m,) [m/s; rad/s].
        R: tip rotation (3, 3), world from tip.
        J6: full 6-row LOCAL_WORLD_ALIGNED tip Jacobian (6, n) [linear; angular].
        J6dot: its time derivative (6, n).
        task: the task kind.
        p3: tip position in 3-D (3,) [m], world frame.
    """

    q: np.ndarray
    v: np.ndarray
    M: np.ndarray
    h: np.ndarray
    J: np.ndarray
    Jdot: np.ndarray
    p: np.ndarray
    pdot: np.ndarray
    R: np.ndarray
    J6: np.ndarray
    J6dot: np.ndarray
    task: str

    p3: np.ndarray

    @property
    def twist(self) -> np.ndarray:
        """Tip twist (6,) [m/s; rad/s], LOCAL_WORLD_ALIGNED."""
        return self.J6 @ self.v


@dataclass(eq=False, repr=False)
class Robot:
    """A robot arm model and the task its tip performs.

    Build one with :meth:`from_urdf` or :func:`kdgc.load_robot`.

    Attributes:
        model: the Pinocchio model (after locking joints).
        tip_frame: name of the frame whose motion is the task.
        task: "xy", "position" or "pose".
        q0: a sensible start configuration (nq,) (see :meth:`configuration` for
            robots with continuous joints, whose nq > n).
        visual_model: Pinocchio geometry model for display, or None.
        name: a short name.
        locked_joints: the joints of the URDF that were locked when loading, name →
            the position they are held at [rad or m] (None for a joint with more than
            one degree of freedom, held at its neutral configuration); empty when none
            were. With ``from_urdf(..., locked_joints="auto")`` these are the joints
            that do not move the tip.
        tool: the :class:`~kdgc.Tool` on the flange, or None. With a tool the tip frame is
            its TCP (``"kdgc_tcp"``, an ``OP_FRAME`` the tool added to the model) and the
            model carries its mass (docs/conventions.md §2.16).
        flange_frame: the frame the tool is mounted on (the tip frame the robot was
            loaded with); the tip frame itself when there is no tool.
    """

    model: pin.Model
    tip_frame: str
    task: str = "position"
    q0: np.ndarray | None = None
    visual_model: pin.GeometryModel | None = None
    collision_model: pin.GeometryModel | None = None
    name: str = "robot"
    urdf_path: str | None = None
    package_dirs: tuple = ()
    locked_joints: dict = field(default_factory=dict)
    tool: Tool | None = None
    flange_frame: str | None = None
    data: pin.Data = field(init=False, repr=False)
    #: the URDF's viscous joint damping D (n,) [N m s/rad] (``<dynamics damping>``), or
    #: None when zero: part of h(q, v) = C(q, v) v + g(q) + D v here and in the plant
    joint_damping: np.ndarray | None = field(init=False, repr=False)

    def __post_init__(self):
        if not isinstance(self.model, pin.Model):
            raise ConfigurationError(
                f"Robot needs a pinocchio.Model, got {type(self.model).__name__}; build a robot "
                "with kdgc.Robot.from_urdf(path, tip_frame=...) or kdgc.load_robot(name)")
        if not isinstance(self.task, str) or self.task not in TASK_ROWS:
            raise ConfigurationError(
                f"unknown task {self.task!r}; valid tasks are: {', '.join(TASK_ROWS)}"
            )
        frames = [f.name for f in self.model.frames]
        if not isinstance(self.tip_frame, str):
            raise ConfigurationError(
                f"tip_frame must be the name (str) of a frame, got {self.tip_frame!r}; "
                f"valid frames are: {', '.join(frames)}"
            )
        if not self.model.existFrame(self.tip_frame):
            raise UnknownFrameError(self.tip_frame, frames)
        self.tip_id = self.model.getFrameId(self.tip_frame)
        self._check_tool()
        self.rows = np.array(TASK_ROWS[self.task])
        self.data = self.model.createData()
        # the robot's own Pinocchio data is shared by its methods: one thread at a time
        self._lock = threading.RLock()
        damping = np.asarray(self.model.damping, dtype=float)
        self.joint_damping = damping.copy() if np.any(damping) else None
        # (joint name, q slice) of the unit-vector coordinates (continuous joints: cos, sin)
        self._unit_parts = []
        for jid in range(1, self.model.njoints):
            joint = self.model.joints[jid]
            if joint.nq != joint.nv:
                start, size = _UNIT_PART.get(joint.shortname(), (0, joint.nq))
                self._unit_parts.append(
                    (self.model.names[jid], slice(joint.idx_q + start, joint.idx_q + start + size)))
        if self.q0 is None:
            self.q0 = pin.neutral(self.model)
        self.q0 = self._check_q(self.q0, "q0").copy()
        if self.task_dim > self.nv:
            raise ConfigurationError(
                f"task '{self.task}' has {self.task_dim} coordinates but the robot has only "
                f"{self.nv} joints; choose a smaller task (e.g. 'position' or 'xy')"
            )
        self._check_tip_moves()

    def _check_tool(self) -> None:
        """``tool`` and ``flange_frame`` describe the model: the tip frame is the TCP a
        kdgc.Tool added on the flange (a Robot built with ``tool=`` from a model that has
        no such frame would claim a tool its dynamics do not carry)."""
        self.tool = require_tool(self.tool)
        if self.tool is None:
            if self.flange_frame not in (None, self.tip_frame):
                raise ConfigurationError(
                    f"flange_frame {self.flange_frame!r} is the frame a tool is mounted on, "
                    f"but the robot has no tool: leave flange_frame out (it is the tip frame "
                    f"{self.tip_frame!r}), or mount a tool with robot.with_tool(kdgc.Tool(...))")
            self.flange_frame = self.tip_frame
            return
        how = ("attach a tool with Robot.from_urdf(..., tool=kdgc.Tool(...)), "
               "kdgc.load_robot(name, tool=...) or robot.with_tool(tool), which add its TCP "
               "frame and its mass to the model")
        if not isinstance(self.flange_frame, str) or not self.model.existFrame(
                self.flange_frame):
            raise ConfigurationError(
                f"a Robot with a tool needs its flange_frame, the frame the tool is mounted on "
                f"(got {self.flange_frame!r}, not a frame of the model); {how}")
        flange = self.model.frames[self.model.getFrameId(self.flange_frame)]
        tip = self.model.frames[self.tip_id]
        expected = flange.placement * self.tool.offset
        if (tip.parentJoint != flange.parentJoint or tip.type != pin.FrameType.OP_FRAME
                or not np.allclose(tip.placement.homogeneous, expected.homogeneous,
                                   rtol=0.0, atol=1e-12)):
            raise ConfigurationError(
                f"the tip frame '{self.tip_frame}' is not the TCP of this tool on "
                f"'{self.flange_frame}' (not at flange placement · offset on the flange's "
                f"joint); {how}")

    def __repr__(self) -> str:
        """Two lines: name, task, sizes, tip frame and URDF (not the Pinocchio model)."""
        model = getattr(self, "model", None)
        nq = getattr(model, "nq", "?")
        nv = getattr(model, "nv", "?")
        m = len(TASK_ROWS.get(self.task, ())) if isinstance(self.task, str) else "?"
        r = nv - m if isinstance(nv, int) and isinstance(m, int) else "?"
        locked = len(getattr(self, "locked_joints", None) or ())
        tool = getattr(self, "tool", None)
        on = (f", tool on {self.flange_frame!r} ({tool.mass:g} kg)" if tool is not None
              else "")
        return (f"Robot({self.name!r}, task={self.task!r}, nq={nq}, nv={nv}, "
                f"tip_frame={self.tip_frame!r}, m={m}, r={r}"
                f"{f', locked={locked}' if locked else ''}{on},\n"
                f"      urdf_path={self.urdf_path!r})")

    def _support_dofs(self, frame_id: int) -> int:
        """Number of joint velocities that move frame ``frame_id``."""
        parent = self.model.frames[frame_id].parentJoint
        return sum(self.model.joints[j].nv for j in self.model.supports[parent] if j > 0)

    def _check_tip_moves(self) -> None:
        """The tip frame must be moved by at least as many joints as the task has
        coordinates (a frame on the fixed base has J ≡ 0)."""
        k = self._support_dofs(self.tip_id)
        if k >= self.task_dim:
            return
        movers = [f.name for i, f in enumerate(self.model.frames)
                  if f.type == pin.FrameType.BODY and self._support_dofs(i) >= self.task_dim]
        if not movers:
            movers = [f.name for i, f in enumerate(self.model.frames)
                      if self._support_dofs(i) >= self.task_dim]
        what = (f"tip frame '{self.tip_frame}'" if self.tool is None else
                f"tip frame '{self.tip_frame}' (the TCP of the tool on '{self.flange_frame}')")
        moved = ("is attached to the fixed base (no joint moves it, its Jacobian is zero)"
                 if k == 0 else f"is moved by only {k} joint velocit{'y' if k == 1 else 'ies'}")
        raise ConfigurationError(
            f"{what} {moved}, but task '{self.task}' has "
            f"{self.task_dim} coordinates, so J would be singular in every configuration; "
            "the tip frame must move with the joints: choose a frame at the end of the arm, "
            f"e.g. {', '.join(repr(n) for n in movers[-5:][::-1])}"
            + ("" if k == 0 else ", or a task with fewer coordinates")
        )

    def _angles_hint(self, layout_only: bool = False) -> str:
        """How to build a configuration (nq,) from joint angles (n,)."""
        layout = []
        parts = dict(self._unit_parts)
        for jid in range(1, self.model.njoints):
            jn, nq = self.model.names[jid], self.model.joints[jid].nq
            if jn not in parts:
                layout.append(f"{jn}: θ")
            elif nq == 2:
                layout.append(f"{jn}: cos θ, sin θ")
            else:
                layout.append(f"{jn}: {nq} coordinates")
        build = (
            f"q has nq = {self.nq} entries for n = {self.nv} joints, laid out as "
            f"({'; '.join(layout)}); build q from the joint angles θ (n,) [rad] with "
            "robot.configuration(θ) (the same as robot.integrate(robot.neutral, θ)); for q0 "
            "when loading, leave it out and set robot.q0 = robot.configuration(θ) afterwards"
        )
        if layout_only:
            return build
        return (
            f"joint(s) {', '.join(repr(n) for n in parts)} have more configuration "
            "coordinates than degrees of freedom (a continuous joint at angle θ is stored as "
            f"(cos θ, sin θ)), so {build}"
        )

    def _check_q(self, q, name: str) -> np.ndarray:
        """``q`` as a float configuration (nq,) whose unit-vector parts are unit vectors."""
        try:
            q = as_array(q, (self.nq,), name)
        except ShapeError as exc:
            if self.nq != self.nv and exc.got == (self.nv,):
                raise ShapeError(name, (self.nq,), exc.got, hint=self._angles_hint()) from None
            raise
        if self._unit_parts:
            bad = {}
            for jn, sl in self._unit_parts:
                u = q[sl]
                n2 = float(u @ u)
                if not abs(n2 - 1.0) <= UNIT_TOL:
                    bad[jn] = n2
            if bad:
                raise UnnormalizedConfiguration(name, bad, hint=self._angles_hint(True))
        return q

    # ------------------------------------------------------------------ build
    @classmethod
    def from_urdf(
        cls,
        path,
        tip_frame: str,
        task: str = "position",
        package_dirs=None,
        locked_joints=(),
        gravity=None,
        q0=None,
        name: str | None = None,
        load_visuals: bool = True,
        tool: Tool | None = None,
    ) -> Robot:
        """Load any URDF arm.

        Args:
            path: the URDF file (str or pathlib.Path).
            tip_frame: frame (link or joint frame) whose motion is the task; it must be
                moved by at least as many joints as the task has coordinates.
            task: "xy" (planar tip position, m = 2), "position" (m = 3) or "pose" (m = 6).
            package_dirs: directories that resolve ``package://`` mesh paths
                (needed for display and for the links' geometry of the MuJoCo engine's
                ``collisions="all"``); one directory may be given as a str.
            locked_joints: names of joints to lock at their neutral position
                (e.g. gripper fingers; one name may be given as a str), or a dict
                name → position [rad or m] (None: neutral). A continuous joint's
                position is its angle θ [rad]. ``"auto"`` locks every joint that does
                not move the tip frame (not on the chain from the base to it: gripper
                fingers, a head, another arm), each at its neutral position, or at its
                nearest joint limit when the neutral position is outside the limits;
                :attr:`locked_joints` of the robot says which (name → position), and a
                dict of them with other positions can be passed instead. Joints on the
                chain are never locked by ``"auto"`` (a finger stays free when the tip
                frame is on that finger).
            gravity: gravity vector (3,) [m/s²] in the world frame; None keeps
                Pinocchio's default (0, 0, −9.81).
            q0: start configuration (nq,) of the reduced model (its joints in the
                order of :attr:`joint_names`); default neutral. A
                robot with continuous joints has nq > n (each is stored as
                (cos θ, sin θ)); joint angles (n,) are refused with a ShapeError, build
                the configuration with :meth:`configuration` instead.
            name: a short name (default: the file's stem).
            load_visuals: also load the visual geometry (needs the meshes).
            tool: a :class:`~kdgc.Tool` mounted on ``tip_frame`` (the flange): its TCP
                becomes the tip frame (the task's point and orientation) and its mass
                part of the dynamics; :attr:`flange_frame` keeps the flange's name.

        Raises:
            URDFError: not a path, missing or malformed file, mimic joints that are
                not locked, a movable joint that moves no mass, a zero joint axis, a
                negative mass, or a joint-space inertia matrix that is not positive
                definite (the reason is in the message).
            UnknownFrameError: ``tip_frame`` or a locked joint does not exist.
            ConfigurationError: bad ``task``, ``locked_joints``, ``name``, ``tool``, or a
                tip frame that the joints do not move (e.g. on the fixed base).
            ShapeError, UnnormalizedConfiguration: bad ``q0``.
        """
        p = validate_urdf(path)
        tool = require_tool(tool)
        if name is not None and not isinstance(name, str):
            raise ConfigurationError(f"name must be a str, got {name!r}")
        auto = isinstance(locked_joints, str) and locked_joints == AUTO_LOCK
        lock_pos = {} if auto else _lock_spec(locked_joints)
        try:
            model = pin.buildModelFromUrdf(str(p))
        except Exception as exc:  # pinocchio raises ValueError/RuntimeError
            raise URDFError(p, f"Pinocchio could not build the model: {exc}") from exc
        if auto:
            lock_pos = auto_locked_joints(model, tip_frame)
        names = list(model.names)[1:]
        for jn in lock_pos:
            if jn not in names:
                raise UnknownFrameError(jn, names, kind="joint")
        held = _held_positions(model, lock_pos)
        mimics = {j: m for j, m in mimic_joints(p).items() if j not in lock_pos}
        if mimics:
            items = ", ".join(f"'{j}' (mimics '{m}')" for j, m in mimics.items())
            raise URDFError(
                p, f"joint(s) {items} carry a <mimic> tag, which kdgc does not support "
                   "(Pinocchio's mimic joints lack forward dynamics and energies); lock them "
                   f"with locked_joints={sorted(mimics)!r} or remove the <mimic> tag to make "
                   "them independent joints"
            )
        if not isinstance(load_visuals, bool | np.bool_):
            raise ConfigurationError(f"load_visuals must be True or False, got {load_visuals!r}")
        if package_dirs is None:
            package_dirs = []
        elif isinstance(package_dirs, str | bytes | os.PathLike):
            package_dirs = [package_dirs]
        if not isinstance(package_dirs, list | tuple):
            raise ConfigurationError(
                f"package_dirs must be a directory or a list of directories (str or "
                f"pathlib.Path), got {type(package_dirs).__name__}")
        try:
            dirs = [os.fsdecode(d) for d in package_dirs]
        except TypeError as exc:
            raise ConfigurationError(
                f"package_dirs must be a directory or a list of directories (str or "
                f"pathlib.Path), got {package_dirs!r}"
            ) from exc
        missing = [d for d in dirs if not os.path.isdir(d)]
        if missing:
            raise ConfigurationError(
                f"package_dirs {missing} are not directories; give the folders that hold the "
                "packages named in the URDF's package:// paths (for example-robot-data: its "
                "share/ folder, kdgc.registry.example_robot_data_share())")
        visual = collision = None
        if load_visuals:
            try:
                visual = pin.buildGeomFromUrdf(model, str(p), pin.GeometryType.VISUAL,
                                               package_dirs=dirs)
                collision = pin.buildGeomFromUrdf(model, str(p), pin.GeometryType.COLLISION,
                                                  package_dirs=dirs)
            except Exception as exc:  # meshes not found: the model still works without display
                warnings.warn(
                    f"{p.name}: geometry not loaded ({exc}); the robot works but cannot be "
                    "displayed; pass package_dirs= to resolve package:// mesh paths",
                    stacklevel=2,
                )
                visual = collision = None
        if lock_pos:
            ids = []
            dq = np.zeros(model.nv)
            for jn, val in lock_pos.items():
                jid = model.getJointId(jn)
                ids.append(jid)
                joint = model.joints[jid]
                if val is None:
                    continue
                if joint.nv != 1:
                    raise ConfigurationError(
                        f"locked joint '{jn}' has {joint.nv} degrees of freedom; give its "
                        "position as None to lock it at its neutral configuration"
                    )
                dq[joint.idx_v] = val
            # from neutral: revolute/prismatic take the value, continuous (cos θ, sin θ)
            qref = pin.integrate(model, pin.neutral(model), dq)
            if visual is not None:
                model, (visual, collision) = pin.buildReducedModel(
                    model, [visual, collision], ids, qref
                )
            else:
                model = pin.buildReducedModel(model, ids, qref)
        if gravity is not None:
            model.gravity.linear = as_array(gravity, (3,), "gravity")
        _check_inertia(model, p)
        flange = tip_frame
        if tool is not None:
            tip_frame = attach_tool(model, flange, tool)
        return cls(
            model=model,
            tip_frame=tip_frame,
            task=task,
            q0=q0,
            visual_model=visual,
            collision_model=collision,
            name=name or p.stem,
            urdf_path=str(p),
            package_dirs=tuple(dirs),
            locked_joints=held,
            tool=tool,
            flange_frame=flange if tool is not None else None,
        )

    def with_task(self, task: str) -> Robot:
        """The same arm with another task kind (shares the Pinocchio model)."""
        return Robot(self.model, self.tip_frame, task, self.q0.copy(), self.visual_model,
                     self.collision_model, self.name, self.urdf_path, self.package_dirs,
                     dict(self.locked_joints), self.tool, self._flange())

    def _flange(self) -> str | None:
        """The flange frame to hand a copy (None without a tool)."""
        return self.flange_frame if self.tool is not None else None

    def with_tool(self, tool: Tool | None) -> Robot:
        """The same arm with ``tool`` on its flange in place of its present tool (None: no
        tool, the tip frame is the flange again); a copy of its Pinocchio model (the
        original is not changed).

        Args:
            tool: a :class:`~kdgc.Tool` (offset from the flange [m, rad], mass [kg], centre
                of mass [m] and inertia [kg m²] in the flange frame), or None.

        Raises:
            ConfigurationError: ``tool`` is not a Tool or None.
        """
        tool = require_tool(tool)
        model = pin.Model(self.model)
        flange = self.flange_frame
        if self.tool is not None:
            detach_tool(model, flange, self.tool)
        tip = flange if tool is None else attach_tool(model, flange, tool)
        return Robot(model, tip, self.task, self.q0.copy(), self.visual_model,
                     self.collision_model, self.name, self.urdf_path, self.package_dirs,
                     dict(self.locked_joints), tool, flange if tool is not None else None)

    def with_joints(self, armature=None, friction=None, damping=None) -> Robot:
        """The same arm with other joint parameters: a copy of its Pinocchio model (the
        original is not changed), each given per joint (n,) or one number for all joints,
        None to keep the model's:

        Args:
            armature: the motor inertia reflected at each joint [kg m²] (added to the
                diagonal of M(q) by Pinocchio, on both engines and in every controller).
            friction: the joints' Coulomb friction F_c [N m] (what MuJoCo simulates as
                ``frictionloss`` and ``JointFriction("urdf")`` compensates).
            damping: the joints' viscous damping D [N m s/rad] (part of h(q, v) = C v + g +
                D v on both engines).

        A robot's own model may leave the motor inertia out (libfranka's does:
        :class:`kdgc.hardware.Franka` checks M(q) without the armature).

        Raises:
            ConfigurationError, ShapeError: a value that is not finite and >= 0, or not one
                per joint.
        """
        model = pin.Model(self.model)
        for name, value in (("armature", armature), ("friction", friction),
                            ("damping", damping)):
            if value is None:
                continue
            if isinstance(value, bool | np.bool_):
                raise ConfigurationError(f"{name} must be a number or {self.nv} numbers, got "
                                         f"{value!r}")
            x = np.asarray(value, dtype=float)
            if x.ndim == 0:
                x = np.full(self.nv, float(x))
            x = as_array(x, (self.nv,), name)
            if np.any(x < 0):
                raise ConfigurationError(f"joint {name} must be >= 0 per joint, got {x}")
            setattr(model, name, x.copy())
        return self._with_model(model)

    def _with_model(self, model: pin.Model) -> Robot:
        """This arm (its frames, task, q0, geometry, names, tool) on ``model``, a modified
        copy of its Pinocchio model (other joint parameters, a payload appended)."""
        return Robot(model, self.tip_frame, self.task, self.q0.copy(), self.visual_model,
                     self.collision_model, self.name, self.urdf_path, self.package_dirs,
                     dict(self.locked_joints), self.tool, self._flange())

    # ------------------------------------------------------------ properties
    @property
    def nq(self) -> int:
        """Size of the configuration vector."""
        return self.model.nq

    @property
    def nv(self) -> int:
        """Number of joints n (size of the velocity vector)."""
        return self.model.nv

    @property
    def task_dim(self) -> int:
        """Number of task coordinates m."""
        return len(self.rows)

    @property
    def position_dim(self) -> int:
        """Number of position coordinates a constraint surface acts on (2 or 3)."""
        return POSITION_DIM[self.task]

    @property
    def redundancy(self) -> int:
        """Degree of redundancy r = n − m."""
        return self.nv - self.task_dim

    @property
    def joint_names(self) -> list[str]:
        """Names of the (unlocked) joints, in velocity order."""
        return list(self.model.names)[1:]

    @property
    def frame_names(self) -> list[str]:
        """Names of all frames of the model."""
        return [f.name for f in self.model.frames]

    @property
    def effort_limit(self) -> np.ndarray:
        """URDF effort limits (n,) [N m or N]."""
        return np.asarray(self.model.effortLimit, dtype=float).copy()

    @property
    def gravity(self) -> np.ndarray:
        """Gravity (3,) [m/s²] in the world frame."""
        return np.asarray(self.model.gravity.linear).copy()

    @property
    def neutral(self) -> np.ndarray:
        """The neutral configuration (nq,): every joint angle zero (pin.neutral)."""
        return pin.neutral(self.model)

    def configuration(self, angles) -> np.ndarray:
        """Configuration q (nq,) from the joint angles θ (n,) [rad] (m for prismatic joints).

        Revolute and prismatic joints keep their value; a continuous joint, stored as
        (cos θ, sin θ), gets that pair. This is
        ``robot.integrate(robot.neutral, angles)`` (``pin.integrate`` from the neutral
        configuration); the inverse is ``robot.difference(robot.neutral, q)``. For a
        robot without continuous joints (nq = n) it returns a copy of ``angles``.

        Args:
            angles: joint angles θ (n,) [rad or m], in velocity order (:attr:`joint_names`).
        """
        angles = as_array(angles, (self.nv,), "angles")
        return pin.integrate(self.model, pin.neutral(self.model), angles)

    # ------------------------------------------------------------- compute
    def check_state(self, q, v) -> tuple[np.ndarray, np.ndarray]:
        """Validate a state and return it as float arrays (nq,), (n,).

        Args:
            q: configuration (nq,) [rad or m]. For a robot with continuous joints
                (nq > n), each of them is the pair (cos θ, sin θ), which must be a unit
                vector (within 1e-6 on cos² + sin²); joint angles (n,) are refused,
                convert them with :meth:`configuration`.
            v: joint velocity (n,) [rad/s or m/s].

        Raises:
            ShapeError: wrong size (joint angles of size n instead of nq get a hint).
            NonFiniteError: NaN or inf inside.
            UnnormalizedConfiguration: a (cos θ, sin θ) pair (or quaternion) is not
                a unit vector.
        """
        return self._check_q(q, "q"), as_array(v, (self.nv,), "v")

    def compute(self, q, v) -> Snapshot:
        """Everything the KDGC model needs at (q, v), in one Pinocchio pass.

        Args:
            q: configuration (nq,) [rad], checked as in :meth:`check_state` (build it
                from joint angles with :meth:`configuration` when nq > n).
            v: joint velocity (n,) [rad/s].

        Returns:
            A :class:`Snapshot` with M, h, J, J̇, p, ṗ (LOCAL_WORLD_ALIGNED at the tip).

        Thread-safe: the pass runs in the robot's own Pinocchio data, one thread at a
        time (a lock; the other methods that use it, :meth:`tip_placement`,
        :meth:`forward_dynamics` and the energies, take it too). Controllers have their
        own data and do not wait for it.
        """
        q, v = self.check_state(q, v)
        return self._compute(q, v)

    def _compute(self, q: np.ndarray, v: np.ndarray) -> Snapshot:
        """:meth:`compute` without input validation (q, v already checked)."""
        with self._lock:  # the robot's data: one pass at a time (thread-safe)
            return self._snapshot(q, v, *self._kinematics(q, v))

    def __getstate__(self):
        return {k: v for k, v in self.__dict__.items() if k != "_lock"}

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._lock = threading.RLock()

    def _snapshot(self, q, v, M, h, J6, J6dot, oMf) -> Snapshot:
        """A Snapshot (owning copies) from the arrays of one Pinocchio pass."""
        J6, J6dot = J6.copy(), J6dot.copy()
        J = J6[self.rows]
        return Snapshot(
            q=q, v=v, M=M.copy(), h=h.copy(), J=J, Jdot=J6dot[self.rows],
            p=oMf.translation[:self.position_dim].copy(),
            pdot=J @ v, R=oMf.rotation.copy(), J6=J6, J6dot=J6dot, task=self.task,
            p3=oMf.translation.copy(),
        )

    def _kinematics(self, q: np.ndarray, v: np.ndarray, data: pin.Data | None = None):
        """The Pinocchio pass of :meth:`compute` into ``data`` (default: the robot's):
        (M, h, J6, J6dot, oMf); M and h are views of the data, valid until the next
        call on it."""
        model = self.model
        data = self.data if data is None else data
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        M = pin.crba(model, data, q)
        h = pin.nonLinearEffects(model, data, q, v)
        if self.joint_damping is not None:  # (a copy: data.nle keeps Pinocchio's h, the
            h = h + self.joint_damping * v   # compiled step adds D v to it itself)
        oMf = pin.updateFramePlacement(model, data, self.tip_id)
        return (M, h, pin.getFrameJacobian(model, data, self.tip_id, LWA),
                pin.getFrameJacobianTimeVariation(model, data, self.tip_id, LWA), oMf)

    def tip_placement(self, q) -> pin.SE3:
        """Placement of the tip frame in the world (pin.SE3) at q."""
        q = self._check_q(q, "q")
        with self._lock:
            pin.framesForwardKinematics(self.model, self.data, q)
            return self.data.oMf[self.tip_id].copy()

    def forward_dynamics(self, q, v, tau, f=None) -> np.ndarray:
        """Joint acceleration q̈ (n,) [rad/s²] under torque τ and tip force f.

        Args:
            q: configuration (nq,) [rad] (m for prismatic joints).
            v: joint velocity (n,) [rad/s] (m/s for prismatic joints).
            tau: joint torques (n,) [N m] (N for prismatic joints).
            f: force the robot applies on the environment in task coordinates
                (m,) [N; N m], or None.
        """
        q, v = self.check_state(q, v)
        tau = as_array(tau, (self.nv,), "tau")
        with self._lock:
            if f is not None:
                f = as_array(f, (self.task_dim,), "f")
                pin.computeJointJacobians(self.model, self.data, q)
                J = pin.getFrameJacobian(self.model, self.data, self.tip_id, LWA)[self.rows]
                tau = tau - J.T @ f
            if self.joint_damping is not None:
                tau = tau - self.joint_damping * v
            return pin.aba(self.model, self.data, q, v, tau).copy()

    def kinetic_energy(self, q, v) -> float:
        """Kinetic energy ½ vᵀ M v [J] at q (nq,) [rad], v (n,) [rad/s]."""
        q, v = self.check_state(q, v)
        with self._lock:
            return float(pin.computeKineticEnergy(self.model, self.data, q, v))

    def potential_energy(self, q) -> float:
        """Gravitational potential energy [J] at q (nq,) [rad] (zero when gravity is off)."""
        q = self._check_q(q, "q")
        with self._lock:
            return float(pin.computePotentialEnergy(self.model, self.data, q))

    def difference(self, q0, q1) -> np.ndarray:
        """Tangent vector (n,) [rad] taking q0 to q1 (pin.difference).

        Args:
            q0, q1: configurations (nq,) [rad] (m for prismatic joints).
        """
        q0 = self._check_q(q0, "q0")
        q1 = self._check_q(q1, "q1")
        return pin.difference(self.model, q0, q1)

    def integrate(self, q, dq) -> np.ndarray:
        """Configuration (nq,) [rad] reached from q along the tangent vector dq (pin.integrate).

        Args:
            q: configuration (nq,) [rad] (m for prismatic joints).
            dq: tangent vector (n,) [rad] (a velocity times a time step, e.g. v·dt).
        """
        q = self._check_q(q, "q")
        dq = as_array(dq, (self.nv,), "dq")
        return pin.integrate(self.model, q, dq)


#: the ``locked_joints`` value of :meth:`Robot.from_urdf` that locks every joint not moving
#: the tip
AUTO_LOCK = "auto"


def auto_locked_joints(model: pin.Model, tip_frame: str) -> dict:
    """The joints of ``model`` that do not move frame ``tip_frame``: name → position to
    hold them at [rad or m] (None: the neutral configuration), in the model's order.

    A joint moves the tip when it is on the chain from the base to the tip frame's
    parent joint (Pinocchio's ``model.supports``); every other joint (gripper fingers,
    a head, the other arm of a two-armed robot) is returned. A one-degree-of-freedom
    joint whose neutral position 0 lies outside its finite joint limits is held at the
    nearest limit, so that no locked joint sits outside its range.

    Raises:
        ConfigurationError, UnknownFrameError: ``tip_frame`` is not the name of a frame.
    """
    frames = [f.name for f in model.frames]
    if not isinstance(tip_frame, str):
        raise ConfigurationError(
            f"tip_frame must be the name (str) of a frame, got {tip_frame!r}; "
            f"valid frames are: {', '.join(frames)}")
    if not model.existFrame(tip_frame):
        raise UnknownFrameError(tip_frame, frames)
    chain = set(model.supports[model.frames[model.getFrameId(tip_frame)].parentJoint])
    out = {}
    for jid in range(1, model.njoints):
        if jid in chain:
            continue
        joint, val = model.joints[jid], None
        if joint.nq == 1 and joint.nv == 1:
            lo = float(model.lowerPositionLimit[joint.idx_q])
            hi = float(model.upperPositionLimit[joint.idx_q])
            if np.isfinite(lo) and np.isfinite(hi) and lo <= hi and not lo <= 0.0 <= hi:
                val = lo if lo > 0.0 else hi
        out[model.names[jid]] = val
    return out


def _held_positions(model: pin.Model, lock_pos: dict) -> dict:
    """Locked joint name → the position it is held at [rad or m], for the full ``model``
    (a joint given as None is at its neutral position, 0; one of several degrees of
    freedom keeps None)."""
    out = {}
    for jn, val in lock_pos.items():
        one = model.joints[model.getJointId(jn)].nv == 1
        out[jn] = (0.0 if val is None else float(val)) if one else None
    return out


def _lock_spec(locked_joints) -> dict:
    """``locked_joints`` (None, a name, names, or a dict name → position) as a dict
    name → finite position [rad or m] or None."""
    if locked_joints is None:
        return {}
    if isinstance(locked_joints, str):
        locked_joints = (locked_joints,)
    if isinstance(locked_joints, Mapping):
        items = list(locked_joints.items())
    else:
        try:
            items = [(j, None) for j in locked_joints]
        except TypeError:
            raise ConfigurationError(
                f"locked_joints must be a joint name, a list of joint names or a dict "
                f"name -> position [rad or m], got {locked_joints!r}"
            ) from None
    out = {}
    for jn, val in items:
        if not isinstance(jn, str):
            raise ConfigurationError(
                f"locked_joints: joint names must be str, got {jn!r}; pass e.g. "
                "locked_joints=['finger_joint'] or {'finger_joint': 0.0}"
            )
        if val is not None:
            if isinstance(val, str | bytes):
                ok = False
            else:
                try:
                    val = as_scalar(val, f"locked_joints['{jn}']")
                    ok = True
                except KdgcError:
                    ok = False
            if not ok:
                raise ConfigurationError(
                    f"locked_joints['{jn}'] = {val!r}: the position of a locked joint must be "
                    "a finite number [rad or m] (or None for its neutral position)"
                )
        out[jn] = val
    return out


def _check_inertia(model: pin.Model, path) -> None:
    """Every movable joint moves some mass and M is positive definite (at neutral)."""
    bodies = {}
    for f in model.frames:
        if f.type == pin.FrameType.BODY:
            bodies.setdefault(f.parentJoint, []).append(f.name)
    for jid in range(1, model.njoints):
        if model.joints[jid].nv == 0:
            continue
        sub = list(model.subtrees[jid])
        mass = sum(model.inertias[k].mass for k in sub)
        if not mass > 0.0:
            jn = model.names[jid]
            links = [b for k in sub for b in bodies.get(k, [])]
            raise URDFError(
                path, f"joint '{jn}' moves no mass (links {links} have no <inertial> or "
                      "zero mass), so the joint-space inertia M is singular; give these "
                      f"links an <inertial> with a positive mass, or lock the joint with "
                      f"locked_joints=['{jn}']"
            )
    if model.nv == 0:
        return
    data = model.createData()
    M = mass_matrix(model, data, pin.neutral(model))
    eig, vec = np.linalg.eigh(M)
    if not eig[0] > 1e-12 * max(abs(eig[-1]), 1e-300):
        vmax = int(np.argmax(np.abs(vec[:, 0])))
        jid = next(j for j in range(1, model.njoints)
                   if model.joints[j].idx_v <= vmax < model.joints[j].idx_v + model.joints[j].nv)
        jn = model.names[jid]
        links = [b for k in model.subtrees[jid] for b in bodies.get(k, [])]
        raise URDFError(
            path, f"the joint-space inertia matrix M is not positive definite at the "
                  f"neutral configuration (smallest eigenvalue {eig[0]:.3g}, largest "
                  f"{eig[-1]:.3g}), mostly along joint '{jn}'; check the <inertial> (mass "
                  f">= 0, principal moments >= 0, not all mass on the joint axis) of the links "
                  f"it moves: {links}"
        )


def require_robot(robot) -> Robot:
    """Raise a clear error if ``robot`` is not a :class:`Robot`."""
    if not isinstance(robot, Robot):
        raise KdgcError(
            f"expected a kdgc.Robot, got {type(robot).__name__}; build one with "
            "kdgc.load_robot(name) or kdgc.Robot.from_urdf(path, tip_frame=...)"
        )
    return robot

