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

import warnings
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ._checks import as_array
from .errors import ConfigurationError, KdgcError, UnknownFrameError, URDFError
from .urdf import validate_urdf

#: rows of the 6-D LOCAL_WORLD_ALIGNED frame Jacobian used by each task kind
TASK_ROWS = {"xy": (0, 1), "position": (0, 1, 2), "pose": (0, 1, 2, 3, 4, 5)}
#: number of position coordinates (the part a constraint surface acts on)
POSITION_DIM = {"xy": 2, "position": 3, "pose": 3}
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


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


@dataclass(eq=False)
class Robot:
    """A robot arm model and the task its tip performs.

    Build one with :meth:`from_urdf` or :func:`kdgc.load_robot`.

    Attributes:
        model: the Pinocchio model (after locking joints).
        tip_frame: name of the frame whose motion is the task.
        task: "xy", "position" or "pose".
        q0: a sensible start configuration (nq,).
        visual_model: Pinocchio geometry model for display, or None.
        name: a short name.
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
    data: pin.Data = field(init=False, repr=False)

    def __post_init__(self):
        if self.task not in TASK_ROWS:
            raise ConfigurationError(
                f"unknown task '{self.task}'; valid tasks are: {', '.join(TASK_ROWS)}"
            )
        if not self.model.existFrame(self.tip_frame):
            raise UnknownFrameError(self.tip_frame, [f.name for f in self.model.frames])
        self.tip_id = self.model.getFrameId(self.tip_frame)
        self.rows = np.array(TASK_ROWS[self.task])
        self.data = self.model.createData()
        if self.q0 is None:
            self.q0 = pin.neutral(self.model)
        self.q0 = as_array(self.q0, (self.model.nq,), "q0")
        if self.task_dim > self.nv:
            raise ConfigurationError(
                f"task '{self.task}' has {self.task_dim} coordinates but the robot has only "
                f"{self.nv} joints; choose a smaller task (e.g. 'position' or 'xy')"
            )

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
    ) -> Robot:
        """Load any URDF arm.

        Args:
            path: the URDF file.
            tip_frame: frame (link or joint frame) whose motion is the task.
            task: "xy" (planar tip position, m = 2), "position" (m = 3) or "pose" (m = 6).
            package_dirs: directories that resolve ``package://`` mesh paths
                (only needed for display).
            locked_joints: names of joints to lock at their neutral position
                (e.g. gripper fingers), or a dict name → position [rad or m].
            gravity: gravity vector (3,) [m/s²] in the world frame; None keeps
                Pinocchio's default (0, 0, −9.81).
            q0: start configuration (nq,) of the reduced model; default neutral.
            name: a short name (default: the file's stem).
            load_visuals: also load the visual geometry (needs the meshes).

        Raises:
            URDFError: missing or malformed file (the reason is in the message).
            UnknownFrameError: ``tip_frame`` or a locked joint does not exist.
        """
        p = validate_urdf(path)
        try:
            model = pin.buildModelFromUrdf(str(p))
        except Exception as exc:  # pinocchio raises ValueError/RuntimeError
            raise URDFError(p, f"Pinocchio could not build the model: {exc}") from exc
        dirs = [str(d) for d in (package_dirs or [])]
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
        if isinstance(locked_joints, dict):
            lock_pos = dict(locked_joints)
        else:
            lock_pos = {j: None for j in locked_joints}
        if lock_pos:
            names = list(model.names)[1:]
            ids = []
            qref = pin.neutral(model)
            for jn, val in lock_pos.items():
                if not model.existJointName(jn):
                    raise UnknownFrameError(jn, names, kind="joint")
                jid = model.getJointId(jn)
                ids.append(jid)
                if val is not None:
                    qref[model.joints[jid].idx_q] = float(val)
            if visual is not None:
                model, (visual, collision) = pin.buildReducedModel(
                    model, [visual, collision], ids, qref
                )
            else:
                model = pin.buildReducedModel(model, ids, qref)
        if gravity is not None:
            model.gravity.linear = as_array(gravity, (3,), "gravity")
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
        )

    def with_task(self, task: str) -> Robot:
        """The same arm with another task kind (shares the Pinocchio model)."""
        return Robot(self.model, self.tip_frame, task, self.q0.copy(), self.visual_model,
                     self.collision_model, self.name, self.urdf_path, self.package_dirs)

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

    # ------------------------------------------------------------- compute
    def check_state(self, q, v) -> tuple[np.ndarray, np.ndarray]:
        """Validate a state and return it as float arrays (nq,), (n,)."""
        return as_array(q, (self.nq,), "q"), as_array(v, (self.nv,), "v")

    def compute(self, q, v) -> Snapshot:
        """Everything the KDGC model needs at (q, v), in one Pinocchio pass.

        Args:
            q: configuration (nq,) [rad].
            v: joint velocity (n,) [rad/s].

        Returns:
            A :class:`Snapshot` with M, h, J, J̇, p, ṗ (LOCAL_WORLD_ALIGNED at the tip).
        """
        q, v = self.check_state(q, v)
        return self._compute(q, v)

    def _compute(self, q: np.ndarray, v: np.ndarray) -> Snapshot:
        """:meth:`compute` without input validation (q, v already checked)."""
        return self._snapshot(q, v, *self._kinematics(q, v))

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
        oMf = pin.updateFramePlacement(model, data, self.tip_id)
        return (M, h, pin.getFrameJacobian(model, data, self.tip_id, LWA),
                pin.getFrameJacobianTimeVariation(model, data, self.tip_id, LWA), oMf)

    def tip_placement(self, q) -> pin.SE3:
        """Placement of the tip frame in the world (pin.SE3) at q."""
        q = as_array(q, (self.nq,), "q")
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
        if f is not None:
            f = as_array(f, (self.task_dim,), "f")
            pin.computeJointJacobians(self.model, self.data, q)
            J = pin.getFrameJacobian(self.model, self.data, self.tip_id, LWA)[self.rows]
            tau = tau - J.T @ f
        return pin.aba(self.model, self.data, q, v, tau).copy()

    def kinetic_energy(self, q, v) -> float:
        """Kinetic energy ½ vᵀ M v [J] at q (nq,) [rad], v (n,) [rad/s]."""
        q, v = self.check_state(q, v)
        return float(pin.computeKineticEnergy(self.model, self.data, q, v))

    def potential_energy(self, q) -> float:
        """Gravitational potential energy [J] at q (nq,) [rad] (zero when gravity is off)."""
        q = as_array(q, (self.nq,), "q")
        return float(pin.computePotentialEnergy(self.model, self.data, q))

    def difference(self, q0, q1) -> np.ndarray:
        """Tangent vector (n,) [rad] taking q0 to q1 (pin.difference).

        Args:
            q0, q1: configurations (nq,) [rad] (m for prismatic joints).
        """
        q0 = as_array(q0, (self.nq,), "q0")
        q1 = as_array(q1, (self.nq,), "q1")
        return pin.difference(self.model, q0, q1)

    def integrate(self, q, dq) -> np.ndarray:
        """Configuration (nq,) [rad] reached from q along the tangent vector dq (pin.integrate).

        Args:
            q: configuration (nq,) [rad] (m for prismatic joints).
            dq: tangent vector (n,) [rad] (a velocity times a time step, e.g. v·dt).
        """
        q = as_array(q, (self.nq,), "q")
        dq = as_array(dq, (self.nv,), "dq")
        return pin.integrate(self.model, q, dq)


def require_robot(robot) -> Robot:
    """Raise a clear error if ``robot`` is not a :class:`Robot`."""
    if not isinstance(robot, Robot):
        raise KdgcError(
            f"expected a kdgc.Robot, got {type(robot).__name__}; build one with "
            "kdgc.load_robot(name) or kdgc.Robot.from_urdf(path, tip_frame=...)"
        )
    return robot

