"""A six-axis force-torque sensor at the wrist, and the identification of its payload
(docs/sensors.md).

Frames (docs/sensors.md §1): the sensor frame S is rigidly attached to a frame of the
robot (``frame``, default the flange) through ``offset``; the tip T is the robot's
``tip_frame``. A raw reading is a 6-vector (force [N]; moment about S's origin [N m]) in
S's axes, in the usual F/T sensor convention: the wrench **the part below the sensor
(tool, payload) exerts on the sensor**. A payload of mass m hanging at rest reads its
weight, F = m R_sᵀ g (g the model's gravity, world), and a tool pressed on a surface
reads the surface pushing it back into the sensor.

kdgc's controllers take another wrench at another point: the force (and for the "pose"
task the moment about the tip) the **robot applies** on the environment, in world axes
at the tip (docs/conventions.md §1). :meth:`WristSensor.wrench` turns the first into
the second: the bias off, the payload's weight off, the wrench transported to the tip
with Pinocchio's force transforms, in world axes.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from kdgc._checks import _real_array, as_array, as_int, as_scalar
from kdgc.errors import ConfigurationError, ShapeError, UnknownFrameError
from kdgc.robot import Robot, require_robot

LOCAL = pin.ReferenceFrame.LOCAL

#: the turn of the last joints in :func:`default_poses` about the robot's q0 [rad]
POSE_TURN = 0.8
#: the spread of gravity's direction in the sensor frame below which
#: :func:`identify_payload` refuses the poses: the rms, over the poses, of the unit
#: direction's deviation from its mean along the second most spread axis (sin 2.9°)
MIN_SPREAD = 0.05
#: readings averaged per pose when :func:`identify_payload` reads a simulated WristSensor
#: (a hold of 0.1 s at 1 kHz)
SAMPLES = 100
#: how :func:`kdgc.simulate` treats a WristSensor's payload inertia (WristSensor(inertia=))
INERTIA = ("ignored", "sensed", "compensated")


def placement(offset, name: str = "offset") -> pin.SE3:
    """``offset`` as a pin.SE3: None (identity), (x, y, z) [m], (x, y, z, roll, pitch,
    yaw) [m, rad] (R = Rz(yaw) Ry(pitch) Rx(roll), URDF's fixed-axis rpy), a 4x4
    homogeneous matrix [m] or a pin.SE3.

    Raises:
        ConfigurationError: anything else, a matrix that is not a rigid placement, a
            non-finite entry.
    """
    what = (f"{name} must be (x, y, z) [m], (x, y, z, roll, pitch, yaw) [m, rad], a 4x4 "
            f"homogeneous matrix or a pin.SE3")
    if offset is None:
        return pin.SE3.Identity()
    if isinstance(offset, pin.SE3):
        M = np.array(offset.homogeneous)
    else:
        if isinstance(offset, bool | np.bool_):
            raise ConfigurationError(f"{what}, got {offset!r}")
        try:
            M = np.array(_real_array(offset, (None,), name), dtype=float)
        except ShapeError as exc:
            raise ConfigurationError(f"{what}, got {offset!r:.80} ({exc})") from exc
        if M.shape not in ((3,), (6,), (4, 4)):
            raise ConfigurationError(f"{what}, got an array of shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ConfigurationError(f"{name} must be finite, got {M.tolist()}")
    if M.shape == (3,):
        return pin.SE3(np.eye(3), M.copy())
    if M.shape == (6,):
        return pin.SE3(pin.rpy.rpyToMatrix(*M[3:]), M[:3].copy())
    R = M[:3, :3]
    if (not np.allclose(M[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9)
            or not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0):
        raise ConfigurationError(
            f"{name} is not a rigid placement: its 3x3 block must be a rotation (RᵀR = I to "
            f"1e-6, det R = +1) and its last row (0, 0, 0, 1); got {np.round(M, 6).tolist()}")
    return pin.SE3(R.copy(), M[:3, 3].copy())


def _payload(payload, name: str = "payload") -> tuple[float, np.ndarray]:
    """(mass [kg] >= 0, com (3,) [m]) from a (mass, com) pair or a PayloadEstimate."""
    if isinstance(payload, PayloadEstimate):
        return payload.mass, payload.com.copy()
    if not isinstance(payload, tuple | list) or len(payload) != 2:
        raise ConfigurationError(
            f"{name} must be (mass [kg], com (3,) [m] in the sensor frame), got "
            f"{payload!r:.80}")
    mass = as_scalar(payload[0], f"{name} mass [kg]")
    if mass < 0:
        raise ConfigurationError(f"the {name} mass must be >= 0 [kg], got {mass}")
    return mass, as_array(payload[1], (3,), f"{name} com [m]").copy()


@dataclass(frozen=True, eq=False)
class PayloadEstimate:
    """A payload and bias identified by :func:`identify_payload` (sensor frame).

    Attributes:
        mass: the payload's mass [kg].
        com: its centre of mass (3,) [m] in the sensor frame (zeros when the mass is 0).
        bias: the sensor's bias (6,) [N, N m] (force; moment), sensor frame.
        residual: the root-mean-square residual of the fit per axis (6,) [N, N m].
        poses: the configurations (N, nq) [rad] of the samples.
    """

    mass: float
    com: np.ndarray
    bias: np.ndarray
    residual: np.ndarray = field(default_factory=lambda: np.zeros(6))
    poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @property
    def payload(self) -> tuple[float, np.ndarray]:
        """(mass [kg], com (3,) [m]): the ``payload`` of a :class:`WristSensor`."""
        return self.mass, self.com.copy()

    def __repr__(self):
        return (f"PayloadEstimate(mass={self.mass:.6g} kg, com={np.round(self.com, 6).tolist()}"
                f" m, bias={np.round(self.bias, 6).tolist()} [N, N m], residual rms="
                f"{np.round(self.residual, 6).tolist()} [N, N m], {len(self.poses)} poses)")


class WristSensor:
    """A six-axis force-torque sensor between the wrist and the tool (docs/sensors.md).

    The sensor frame S is ``frame`` composed with ``offset``. Below S hangs a payload
    (the tool and whatever it holds) of mass m with its centre of mass at c (S's axes):
    the sensor reads its weight and, in motion, its inertia, plus the contact wrench at
    the tip, plus a constant bias and Gaussian noise.

    :meth:`reading` gives the raw reading: the wrench the part below the sensor exerts
    on the sensor, in S (force; moment about S's origin) [N, N m]. :meth:`wrench` turns a
    raw reading into kdgc's force (the force the robot applies, world axes at the tip)
    with the sensor's ``estimate`` of its bias and payload; :meth:`tip_wrench` gives all
    six components (what :class:`kdgc.hardware.Franka` takes).

    Args:
        offset: S in ``frame``: None (identity), (x, y, z) [m], (x, y, z, roll, pitch,
            yaw) [m, rad] (URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll)), 4x4 or pin.SE3.
        frame: the robot frame the sensor is mounted on (a frame name), None: the flange
            (``robot.flange_frame`` where the robot has one, else its ``tip_frame``).
        bias: the sensor's constant offset (6,) [N, N m], S's axes.
        payload: (mass [kg], com (3,) [m] in S) of what hangs below the sensor, a point
            mass.
        noise_std: σ of the reading's white Gaussian noise: one number for all six axes
            ([N] on the forces, [N m] on the moments), or six.
        seed: seed of the noise generator (an integer >= 0, reproducible), or None.
        estimate: the bias and payload :meth:`wrench` removes: a :class:`PayloadEstimate`
            (from :func:`identify_payload`) or (mass, com, bias); None: the sensor's own
            ``payload`` and ``bias`` (known exactly). On a robot, where :meth:`reading`
            is not used, give the identified values here.
        inertia: the payload's inertia in :func:`kdgc.simulate`: "ignored" (a
            quasi-static sensor: the reading at q, the payload's weight only; the plant
            need not carry the payload), "sensed" (the reading with the plant's v and a,
            the weight removed, the inertia left in the force the controller gets: a
            robot without an acceleration measurement) or "compensated" (the weight and
            the inertia removed, with the plant's v and a). "sensed" and "compensated"
            are physical when the plant carries the payload: simulate
            :meth:`mount_on` (robot).

    In :func:`kdgc.simulate` (``sensor=WristSensor(...)``) the loop hands the sensor the
    state (``needs_state``): each control sample's true contact force is read through the
    sensor and the controller receives :meth:`wrench` of that reading. The inertia that
    "sensed" leaves in the force goes round the force loop one period late, amplified by
    its gain: the hybrid law's sensor loop diverges when K_F m / Λ_F > 1 (Λ_F the arm's
    mass along E_F; on the Panda's table run, K_F = 10, Λ_F = 5.0 kg: from about 0.5 kg,
    docs/sensors.md §4).
    """

    #: the simulation loop calls ``sensor(t, f, robot, q, v, a)`` (see :meth:`__call__`)
    needs_state = True

    @property
    def needs_acceleration(self) -> bool:
        """Whether the simulation loop computes the plant's acceleration for the sensor
        (not for ``inertia="ignored"``)."""
        return self.inertia != "ignored"

    def __init__(self, offset=None, frame: str | None = None, bias=(0.0,) * 6,
                 payload=(0.0, (0.0, 0.0, 0.0)), noise_std=0.0, seed: int | None = 0,
                 estimate=None, inertia: str = "ignored"):
        self.offset = placement(offset)
        if frame is not None and not isinstance(frame, str):
            raise ConfigurationError(
                f"frame must be the name (str) of a frame of the robot, or None for the "
                f"flange; got {frame!r:.80}")
        self.frame = frame
        self.bias = as_array(bias, (6,), "bias [N, N m]").copy()
        self.mass, self.com = _payload(payload)
        what = "noise_std must be a number or six numbers (forces [N], moments [N m])"
        if isinstance(noise_std, bool | np.bool_):
            raise ConfigurationError(f"{what}, got {noise_std!r}")
        try:
            sd = np.array(_real_array(noise_std, (None,), "noise_std"), dtype=float)
        except ShapeError as exc:
            raise ConfigurationError(f"{what}, got {noise_std!r:.80} ({exc})") from exc
        if sd.shape not in ((), (6,)):
            raise ConfigurationError(f"{what}, got an array of shape {sd.shape}")
        if not np.all(np.isfinite(sd)) or np.any(sd < 0):
            raise ConfigurationError(f"noise_std must be finite and >= 0, got {sd.tolist()}")
        self.noise_std = np.broadcast_to(sd, (6,)).copy()
        self._noisy = bool(self.noise_std.any())
        if seed is not None and not isinstance(seed, np.random.SeedSequence):
            seed = as_int(seed, "WristSensor seed (or None for a fresh random one)", minimum=0)
        self.seed = seed
        self.estimate = self._estimate(estimate)
        if not isinstance(inertia, str) or inertia not in INERTIA:
            raise ConfigurationError(
                f"inertia must be 'ignored' (a quasi-static sensor), 'sensed' (in the reading, "
                f"left in the force) or 'compensated' (in the reading and removed with the "
                f"plant's acceleration), got {inertia!r:.80}")
        self.inertia = inertia
        self._models: dict = {}
        self.reset()

    def _estimate(self, estimate) -> PayloadEstimate:
        if estimate is None:
            return PayloadEstimate(self.mass, self.com.copy(), self.bias.copy())
        if isinstance(estimate, PayloadEstimate):
            return estimate
        if not isinstance(estimate, tuple | list) or len(estimate) != 3:
            raise ConfigurationError(
                f"estimate must be a kdgc.PayloadEstimate (identify_payload's), (mass [kg], "
                f"com (3,) [m], bias (6,) [N, N m]) or None (the sensor's own payload and "
                f"bias), got {estimate!r:.80}")
        mass, com = _payload(tuple(estimate[:2]), "estimate")
        return PayloadEstimate(mass, com, as_array(estimate[2], (6,),
                                                   "estimate bias [N, N m]").copy())

    def with_estimate(self, estimate) -> WristSensor:
        """The same sensor (mounting, payload, bias, noise, seed, inertia) with another
        ``estimate`` (a :class:`PayloadEstimate` or (mass, com, bias); None: exact)."""
        return WristSensor(self.offset, self.frame, self.bias, (self.mass, self.com),
                           self.noise_std, self.seed, estimate, self.inertia)

    def reset(self) -> None:
        """Restart the noise sequence (kdgc.simulate calls it before a run)."""
        self.rng = np.random.default_rng(self.seed)
        self.last_reading = None  # the simulation loop's last raw reading (6,) [N, N m]

    # ----------------------------------------------------------------- frames
    def frame_name(self, robot: Robot) -> str:
        """The name of the frame the sensor is mounted on, on ``robot``."""
        return (self.frame if self.frame is not None
                else getattr(robot, "flange_frame", None) or robot.tip_frame)

    def _model(self, robot: Robot):
        """(data, mounting frame id) for the robot's model (a Pinocchio data of its own)."""
        model = robot.model
        entry = self._models.get(id(model))
        if entry is None or entry[0] is not model:
            name = self.frame_name(robot)
            if not model.existFrame(name):
                raise UnknownFrameError(name, [f.name for f in model.frames])
            entry = (model, model.createData(), model.getFrameId(name))
            self._models[id(model)] = entry
        return entry[1], entry[2]

    def mount_on(self, robot: Robot) -> Robot:
        """``robot`` carrying this sensor's payload: a copy of its model with the point
        mass ``payload`` appended at its centre of mass in the sensor frame (the plant of a
        simulation whose payload inertia the sensor sees, and the controller's model of
        the arm, as a robot's controller knows its load)."""
        robot = require_robot(robot)
        model = pin.Model(robot.model)
        fid = self._model(robot)[1]
        frame = model.frames[fid]
        if self.mass > 0:
            model.appendBodyToJoint(frame.parentJoint,
                                    pin.Inertia(self.mass, self.com, np.zeros((3, 3))),
                                    frame.placement * self.offset)
        return robot._with_model(model)  # (its tool, flange and names kept)

    def _kinematics(self, robot: Robot, q, v=None, a=None):
        """(oMs, tMs, v_s, a_s) at (q, v, a): the sensor's placement in the world and in
        the world-aligned frame at the tip (LOCAL_WORLD_ALIGNED: tMs.act takes a wrench
        in S to world axes and moments about the tip point), and the sensor frame's
        spatial velocity and acceleration (pin.Motion in S; None when v and a are
        None)."""
        model = robot.model
        data, fid = self._model(robot)
        if v is None and a is None:
            pin.forwardKinematics(model, data, q)
            vs = as_ = None
        else:
            pin.forwardKinematics(model, data, q, np.zeros(robot.nv) if v is None else v,
                                  np.zeros(robot.nv) if a is None else a)
            vs = self.offset.actInv(pin.getFrameVelocity(model, data, fid, LOCAL))
            as_ = self.offset.actInv(pin.getFrameAcceleration(model, data, fid, LOCAL))
        oMs = pin.updateFramePlacement(model, data, fid) * self.offset
        tip = pin.updateFramePlacement(model, data, robot.tip_id).translation
        return oMs, pin.SE3(oMs.rotation, oMs.translation - tip), vs, as_

    @staticmethod
    def _carried(robot: Robot, oMs, vs, as_, mass, com) -> np.ndarray:
        """The wrench (6,) in S the wrist applies on the payload (a point mass at com in
        S) to hold it at rest (v_s = a_s = None), −I g_s, or to move it,
        I (a_s − g_s) + v_s ×* I v_s (g_s the gravity in S, as a spatial acceleration)."""
        gs = oMs.rotation.T @ robot.model.gravity.linear
        if vs is None:  # (−m g_s ; −c × m g_s), written out: a fifth of Pinocchio's time
            f = -mass * gs
            return np.array([f[0], f[1], f[2], com[1] * f[2] - com[2] * f[1],
                             com[2] * f[0] - com[0] * f[2], com[0] * f[1] - com[1] * f[0]])
        g = pin.Motion(gs, np.zeros(3))
        inertia = pin.Inertia(mass, com, np.zeros((3, 3)))
        return (inertia * (as_ - g) + vs.cross(inertia * vs)).vector

    @staticmethod
    def _state(robot, q, v, a):
        robot = require_robot(robot)
        q, v0 = robot.check_state(q, np.zeros(robot.nv) if v is None else v)
        v = None if v is None else v0
        a = None if a is None else as_array(a, (robot.nv,), "a (joint acceleration)")
        return robot, q, v, a

    @staticmethod
    def _tip_force(robot: Robot, f_tip) -> np.ndarray:
        """The wrench (6,) the robot applies at the tip from task coordinates (m,)."""
        w = np.zeros(6)
        if f_tip is not None:
            w[robot.rows] = as_array(
                f_tip, (robot.task_dim,),
                f"f_tip (the force the robot applies, task '{robot.task}' coordinates)")
        return w

    # ---------------------------------------------------------- the two directions
    def reading(self, robot: Robot, q, v=None, a=None, f_tip=None) -> np.ndarray:
        """The raw reading (6,) [N, N m] the sensor gives at (q, v, a) with the robot
        applying ``f_tip`` at the tip.

        raw = −X_TSᵀ·w_tip − [I (a_s − g_s) + v_s ×* I v_s] + bias + noise, the wrench
        the part below the sensor exerts on the sensor (force; moment about S's origin),
        in S's axes (docs/sensors.md §2): X_TSᵀ·w_tip is the contact wrench moved from
        the tip to S, the bracket the wrench that holds and moves the payload.

        Args:
            robot: the arm (its model gives the frames and the gravity).
            q: configuration (nq,) [rad].
            v, a: joint velocity (n,) [rad/s] and acceleration (n,) [rad/s²]; None: zero
                (both None: a static pose, the payload's weight only).
            f_tip: what the robot applies on the environment at the tip, in task
                coordinates and world axes (kdgc's f, docs/conventions.md §1): (force;
                moment about the tip) for "pose", the force for "position" (moment 0),
                (fx, fy) for "xy"; None: no contact.

        Raises:
            ShapeError, NonFiniteError: a wrong shape or a non-finite entry.
            UnknownFrameError: the sensor's ``frame`` is not the robot's.
        """
        robot, q, v, a = self._state(robot, q, v, a)
        w = self._tip_force(robot, f_tip)
        return self._reading_at(robot, *self._kinematics(robot, q, v, a), w)

    def _reading_at(self, robot, oMs, tMs, vs, as_, w, noise: bool = True) -> np.ndarray:
        at_s = tMs.actInv(pin.Force(w)).vector  # the contact wrench, moved to S
        raw = -(at_s + self._carried(robot, oMs, vs, as_, self.mass, self.com)) + self.bias
        return raw + self._noise(1)[0] if noise and self._noisy else raw

    def _noise(self, k: int) -> np.ndarray:
        """k draws (k, 6) of the reading's noise [N, N m]."""
        return self.rng.normal(0.0, 1.0, (k, 6)) * self.noise_std

    def tip_wrench(self, robot: Robot, q, reading, v=None, a=None) -> np.ndarray:
        """The wrench (6,) [N, N m] the robot applies at the tip, world axes (force;
        moment about the tip), from a raw reading: the bias and the payload's weight
        removed with ``estimate`` (m̂, ĉ, b̂), then transported to the tip
        (pin.SE3.act on a pin.Force).

        f_S = −(raw − b̂) − Î (a_s − g_s) − v_s ×* Î v_s; with v = a = None (the static
        compensation) f_S = −(raw − b̂) + (m̂ g_s ; ĉ × m̂ g_s). w_tip = X_TS f_S.

        On a robot this is the ``force`` callable of :class:`kdgc.hardware.Franka`:
        ``Franka(address, robot=robot, force=lambda t, q, v: sensor.tip_wrench(robot, q,
        read_ft()))``, ``read_ft()`` your sensor's newest raw 6-vector in S, in this
        class's sign convention (negate one that reports the wrench on the tool).

        Args:
            robot: the arm; q: configuration (nq,) [rad].
            reading: the raw reading (6,) [N, N m], sensor frame.
            v, a: joint velocity [rad/s] and acceleration [rad/s²] to remove the payload's
                inertia too (None, None: the static compensation, its weight only).
        """
        robot, q, v, a = self._state(robot, q, v, a)
        raw = as_array(reading, (6,), "reading (the raw sensor wrench) [N, N m]")
        return self._tip_wrench_at(robot, *self._kinematics(robot, q, v, a), raw)

    def _tip_wrench_at(self, robot, oMs, tMs, vs, as_, raw) -> np.ndarray:
        est = self.estimate
        f_s = -(raw - est.bias) - self._carried(robot, oMs, vs, as_, est.mass, est.com)
        return tMs.act(pin.Force(f_s)).vector

    def wrench(self, robot: Robot, q, reading, v=None, a=None) -> np.ndarray:
        """What the controller takes (m,) [N, N m]: :meth:`tip_wrench` in the task's
        coordinates, world axes, the force the robot applies (force and moment about the
        tip for "pose", the force for "position", (fx, fy) for "xy")."""
        return self.tip_wrench(robot, q, reading, v, a)[require_robot(robot).rows]

    def __call__(self, t: float, f, robot: Robot, q, v, a=None) -> np.ndarray:
        """The simulation loop's sample (``needs_state``): the contact force f (m,)
        [N, N m] the robot applies (task coordinates, world) read by the sensor at the
        state (q, v, a) (at q alone with ``inertia="ignored"``), then :meth:`wrench` of
        that reading: the payload's weight removed, and with ``inertia="compensated"``
        its inertia (at v, a). v, a None: zero. The raw reading is kept in
        ``last_reading``.

        Args:
            t: time [s] (unused).
        """
        as_scalar(t, "t")
        robot, q, v, a = self._state(robot, q, v, a)
        w = self._tip_force(robot, as_array(f, (robot.task_dim,), f"f (the contact force the "
                                            f"robot applies, task '{robot.task}' coordinates)"))
        if self.inertia == "ignored":
            v = a = None
        oMs, tMs, vs, as_ = self._kinematics(robot, q, v, a)
        raw = self._reading_at(robot, oMs, tMs, vs, as_, w)
        self.last_reading = raw
        if self.inertia != "compensated":
            vs = as_ = None
        return self._tip_wrench_at(robot, oMs, tMs, vs, as_, raw)[robot.rows]

    def __repr__(self):
        xyz = np.round(self.offset.translation, 6).tolist()
        rpy = np.round(pin.rpy.matrixToRpy(self.offset.rotation), 6).tolist()
        return (f"WristSensor(frame={self.frame!r}, offset=xyz {xyz} m rpy {rpy} rad, "
                f"payload=({self.mass:g} kg, com {np.round(self.com, 6).tolist()} m), "
                f"bias={np.round(self.bias, 6).tolist()}, noise_std="
                f"{np.round(self.noise_std, 6).tolist()}, inertia={self.inertia!r})")


# ----------------------------------------------------------------- identification
def default_poses(robot: Robot, turn: float = POSE_TURN) -> np.ndarray:
    """Static poses (N, nq) for :func:`identify_payload`: the robot's q0 with its last
    three joints (all of them on a shorter arm) each turned by −turn, 0 or +turn [rad]
    (27 poses on a 7-joint arm), kept 0.05 rad inside finite joint limits."""
    model = robot.model
    k = min(3, robot.nv)
    lo, hi = model.lowerPositionLimit + 0.05, model.upperPositionLimit - 0.05
    bounded = np.isfinite(lo) & np.isfinite(hi) & (lo < hi)
    poses = []
    for turns in itertools.product((-turn, 0.0, turn), repeat=k):
        dq = np.zeros(robot.nv)
        dq[robot.nv - k:] = turns
        q = pin.integrate(model, robot.q0, dq)
        if model.nq == model.nv:
            q = np.where(bounded, np.clip(q, lo, hi), q)
        poses.append(q)
    return np.array(poses)


def _measured(robot: Robot, source):
    """(Q (N, nq), W (N, 6)) from measured samples: a list of (q, raw) or two arrays."""
    what = ("the samples measured on a robot: a list of (q (nq,) [rad], raw (6,) [N, N m]) "
            "pairs or two arrays (Q (N, nq), W (N, 6))")
    if isinstance(source, tuple | list) and len(source) == 2:
        try:
            Q = np.array(_real_array(source[0], (None, None), "Q"), dtype=float)
            W = np.array(_real_array(source[1], (None, None), "W"), dtype=float)
        except ShapeError:
            Q = W = None
        if (Q is not None and Q.ndim == 2 and W.ndim == 2 and Q.shape[1] == robot.nq
                and W.shape[1] == 6):
            if Q.shape[0] != W.shape[0]:
                raise ConfigurationError(
                    f"the samples' Q has {Q.shape[0]} poses but W {W.shape[0]} readings; "
                    f"give one reading per pose")
            return (as_array(Q, Q.shape, "samples Q [rad]"),
                    as_array(W, W.shape, "samples W [N, N m]"))
    if not isinstance(source, tuple | list) or not source:
        raise ConfigurationError(
            f"source must be a kdgc.WristSensor (read in simulation) or {what}; got "
            f"{type(source).__name__}")
    Q, W = [], []
    for i, pair in enumerate(source):
        if not isinstance(pair, tuple | list) or len(pair) != 2:
            raise ConfigurationError(f"sample {i} must be a (q, raw) pair ({what}); got "
                                     f"{pair!r:.80}")
        Q.append(as_array(pair[0], (robot.nq,), f"sample {i} q [rad]"))
        W.append(as_array(pair[1], (6,), f"sample {i} raw wrench [N, N m]"))
    return np.array(Q), np.array(W)


def _skew(u: np.ndarray) -> np.ndarray:
    """[u]×: [u]× x = u × x."""
    return np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])


def identify_payload(robot: Robot, source, poses=None, mount: WristSensor | None = None,
                     samples: int = SAMPLES) -> PayloadEstimate:
    """The payload (mass, centre of mass) and the bias of a wrist sensor, by linear least
    squares over static poses (docs/sensors.md §3).

    At rest a reading is raw = (m g_s + b_f ; (m c) × g_s + b_t), g_s = R_sᵀ g the
    gravity in the sensor frame: linear in x = (m, m c, b_f, b_t), 10 unknowns and 6
    equations per pose.

    Args:
        robot: the arm (its model gives the frames and the gravity).
        source: a :class:`WristSensor`, read in simulation at ``poses``: each pose is
            static (v = a = 0, no contact, which is what a simulated hold of the pose on
            kdgc's engine gives: tests/test_wrist_sensor.py), its reading averaged over
            ``samples`` draws of the sensor's noise (a hold of ``samples`` periods); or
            the samples measured on a robot at rest: a list of (q (nq,) [rad], raw (6,)
            [N, N m]) pairs, or two arrays (Q (N, nq), W (N, 6)), raw readings in the
            sign convention of :class:`WristSensor`.
        poses: (a WristSensor source) the configurations (N, nq) [rad]; None:
            :func:`default_poses` (the last three joints turned by 0, ±0.8 rad: 27 poses).
        mount: (measured samples) a :class:`WristSensor` whose ``frame`` and ``offset``
            are the sensor's mounting (its payload and bias are not used); None: at the
            flange, no offset.
        samples: (a WristSensor source) readings averaged per pose, an integer >= 1.

    Returns:
        a :class:`PayloadEstimate`; ``WristSensor(..., estimate=it)`` (or
        ``sensor.with_estimate(it)``) compensates with it.

    Raises:
        ConfigurationError: fewer than 3 poses, poses that do not turn the sensor about
            two axes (a degenerate least squares), a robot without gravity, or an
            argument that does not fit ``source``.
    """
    robot = require_robot(robot)
    g = np.asarray(robot.model.gravity.linear, dtype=float)
    gn = float(np.linalg.norm(g))
    if not gn > 0:
        raise ConfigurationError(
            f"robot '{robot.name}' has no gravity: a payload is identified from its weight; "
            f"load the robot with gravity (e.g. gravity=[0, 0, -9.81])")
    if isinstance(source, WristSensor):
        if mount is not None:
            raise ConfigurationError(
                "mount is the mounting of samples measured on a robot; a WristSensor source "
                "is mounted itself: leave mount=None")
        samples = as_int(samples, "samples (readings averaged per pose)", minimum=1)
        if poses is None:
            Q = default_poses(robot)
        else:
            Q = np.array(as_array(poses, (None, robot.nq), "poses (N, nq) [rad]"))
        sensor = source
        W = np.empty((len(Q), 6))
        free = np.zeros(6)  # no contact
        for i, q in enumerate(Q):
            q = robot.check_state(q, np.zeros(robot.nv))[0]
            oMs, tMs, _, _ = sensor._kinematics(robot, q)
            W[i] = (sensor._reading_at(robot, oMs, tMs, None, None, free, noise=False)
                    + sensor._noise(samples).mean(axis=0))
    else:
        if poses is not None:
            raise ConfigurationError(
                "poses are the configurations kdgc reads a simulated WristSensor at; "
                "samples measured on a robot carry their own q: leave poses=None")
        if mount is not None and not isinstance(mount, WristSensor):
            raise ConfigurationError(
                f"mount must be a kdgc.WristSensor (its frame and offset are the sensor's "
                f"mounting) or None (the flange), got {type(mount).__name__}")
        Q, W = _measured(robot, source)
        sensor = WristSensor() if mount is None else mount
        for q in Q:
            robot.check_state(q, np.zeros(robot.nv))
    N = len(Q)
    if N < 3:
        raise ConfigurationError(
            f"{N} pose{'' if N == 1 else 's'} cannot identify the payload: the least squares "
            f"has 10 unknowns (the mass, mass x com, the force and torque biases) and needs "
            f"at least 3 poses with gravity in different directions of the sensor frame "
            f"(kdgc's default set has 27)")
    G = np.array([sensor._kinematics(robot, q)[0].rotation.T @ g for q in Q])
    spread = np.linalg.svd((G - G.mean(axis=0)) / gn, compute_uv=False) / np.sqrt(N)
    if spread[1] < MIN_SPREAD:
        deg = np.degrees(np.arcsin(np.minimum(spread[:2], 1.0)))
        raise ConfigurationError(
            f"the {N} poses do not turn the sensor enough to identify the payload: in the "
            f"sensor frame gravity's direction spreads by {deg[0]:.2f}° and {deg[1]:.2f}° "
            f"(rms) along its two most spread axes, and the least squares needs "
            f"{np.degrees(np.arcsin(MIN_SPREAD)):.1f}° along both (gravity's directions on "
            f"one line, as from one or two orientations or turns about the vertical, leave "
            f"the centre of mass along it and the torque bias apart); turn the wrist about "
            f"a horizontal axis, or two of its joints, or leave poses=None for kdgc's "
            f"default poses")
    A = np.zeros((6 * N, 10))
    for i, gs in enumerate(G):
        r = 6 * i
        A[r:r + 3, 0] = gs
        A[r:r + 3, 4:7] = np.eye(3)
        A[r + 3:r + 6, 1:4] = -_skew(gs)  # (m c) × g_s = −[g_s]× (m c)
        A[r + 3:r + 6, 7:10] = np.eye(3)
    y = W.reshape(-1)
    scale = np.r_[np.full(4, 1.0 / gn), np.ones(6)]  # columns of one size
    x, *_ = np.linalg.lstsq(A * scale, y, rcond=None)
    x = x * scale
    res = (A @ x - y).reshape(N, 6)
    mass = float(x[0])
    com = x[1:4] / mass if abs(mass) > 1e-9 else np.zeros(3)
    return PayloadEstimate(mass, com, x[4:10].copy(), np.sqrt(np.mean(res**2, axis=0)),
                           np.array(Q, dtype=float))
