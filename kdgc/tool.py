"""A tool on the arm's flange: its tool centre point (TCP) and its mass (docs/conventions.md
§2.16).

The flange is the tip frame the robot is loaded with (``tip_frame=`` of
:meth:`kdgc.Robot.from_urdf` and :func:`kdgc.load_robot`). A :class:`Tool` given as
``tool=`` adds a frame at the TCP to the Pinocchio model (an ``OP_FRAME`` named
:data:`TOOL_FRAME` on the flange's parent joint, placed at flange placement · offset),
adds the tool's spatial inertia to the body of that joint, and makes the TCP the robot's
tip frame: the task, the Jacobians, the contact point (both engines) are the TCP's, and
M(q), h(q, v) and g(q) carry the tool's mass everywhere the model is used (both engines,
the controllers, the stability model).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from kdgc._checks import _real_array, as_array, as_scalar
from kdgc.errors import ConfigurationError, NonFiniteError, ShapeError, UnknownFrameError

#: name of the TCP frame a tool adds to the Pinocchio model
TOOL_FRAME = "kdgc_tcp"
#: tolerance on ‖RᵀR − I‖ (max entry) of an offset's rotation and on its last row [-]
ROTATION_TOL = 1e-6
#: relative tolerance of the inertia checks (symmetry, eigenvalues, triangle inequality)
INERTIA_TOL = 1e-9

_OFFSET_FORMS = ("(x, y, z) [m], (x, y, z, roll, pitch, yaw) [m, rad], a 4x4 homogeneous "
                 "matrix or a pinocchio.SE3")


def _rotation(R: np.ndarray, what: str) -> np.ndarray:
    """``R`` projected on SO(3) (the nearest rotation), or a ConfigurationError when it is
    not one within :data:`ROTATION_TOL`."""
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if not (err <= ROTATION_TOL and det > 0.0):
        raise ConfigurationError(
            f"{what} is not a rotation matrix (max |RᵀR − I| = {err:.3g}, det R = {det:.3g}; "
            f"it must be orthonormal with det +1 within {ROTATION_TOL:g}): give a proper "
            "rotation, e.g. pinocchio.rpy.rpyToMatrix(roll, pitch, yaw), or the offset as "
            "(x, y, z, roll, pitch, yaw)")
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt


def _offset(offset) -> pin.SE3:
    """The flange → TCP placement from any of the accepted forms."""
    if isinstance(offset, pin.SE3):
        H = np.array(offset.homogeneous, dtype=float)
        if not np.all(np.isfinite(H)):
            raise NonFiniteError("offset", np.flatnonzero(~np.isfinite(H)).tolist())
        return pin.SE3(_rotation(H[:3, :3], "the offset's rotation"), H[:3, 3].copy())
    try:
        a = _real_array(offset, (None,), "offset")
    except ShapeError as exc:  # ragged, text, complex, None inside
        raise ShapeError("offset", (3,), exc.got, message=(
            f"'offset' must be {_OFFSET_FORMS}; got {type(offset).__name__} {offset!r:.60}, "
            "which is not an array of real numbers (give real numbers, nested evenly)")
        ) from exc
    if a.shape not in ((3,), (6,), (4, 4)):
        hint = (f" (a {float(a):g} m tool along the flange's z axis is "
                f"Tool(offset=(0, 0, {float(a):g})))" if a.shape == () and
                np.isfinite(a) else "")
        raise ShapeError("offset", (3,), a.shape, message=(
            f"'offset' has shape {a.shape}, expected {_OFFSET_FORMS}{hint}"))
    a = as_array(a, a.shape, "offset")
    if a.shape == (3,):
        return pin.SE3(np.eye(3), a.copy())
    if a.shape == (6,):
        return pin.SE3(pin.rpy.rpyToMatrix(float(a[3]), float(a[4]), float(a[5])), a[:3].copy())
    bottom = float(np.abs(a[3] - [0.0, 0.0, 0.0, 1.0]).max())
    if bottom > ROTATION_TOL:
        raise ConfigurationError(
            f"the offset's last row is {a[3].tolist()}, a homogeneous matrix's is (0, 0, 0, 1): "
            "give [[R, p], [0, 0, 0, 1]] with R the rotation and p the translation [m]")
    return pin.SE3(_rotation(a[:3, :3], "the offset's rotation (its upper-left 3x3 block)"),
                   a[:3, 3].copy())


def _inertia(inertia, mass: float) -> np.ndarray:
    """The rotational inertia (3, 3) [kg m²] checked: symmetric, positive semi-definite,
    principal moments obeying the triangle inequality, zero without mass."""
    if inertia is None:
        return np.zeros((3, 3))
    I = as_array(inertia, (3, 3), "inertia").copy()
    scale = max(float(np.abs(I).max()), 1e-300)
    asym = float(np.abs(I - I.T).max())
    if asym > INERTIA_TOL * scale:
        raise ConfigurationError(
            f"the tool's inertia is not symmetric (max |I − Iᵀ| = {asym:.3g} kg m²): give "
            "the 3x3 rotational inertia [kg m²] about the centre of mass, which is symmetric "
            "([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])")
    I = 0.5 * (I + I.T)
    if mass == 0.0 and np.any(I != 0.0):
        raise ConfigurationError(
            "the tool has an inertia but no mass: a body without mass has no rotational "
            "inertia; give its mass [kg] > 0, or leave inertia=None")
    eig = np.linalg.eigvalsh(I)
    if eig[0] < -INERTIA_TOL * scale:
        raise ConfigurationError(
            f"the tool's inertia is not positive semi-definite (principal moments "
            f"{np.round(eig, 9).tolist()} kg m²): a rotational inertia about the centre of "
            "mass has moments >= 0; check its signs (the products of inertia are "
            "Ixy = -∫xy dm, as in a URDF's <inertia>), or give None for a point mass")
    if eig[0] + eig[1] < eig[2] - INERTIA_TOL * scale:
        raise ConfigurationError(
            f"the tool's principal moments of inertia {np.round(eig, 9).tolist()} kg m² "
            "violate the triangle inequality (each must be at most the sum of the other two; "
            "no rigid body has these, and MuJoCo refuses them): check the values, or give "
            "None for a point mass")
    return I


class Tool:
    """A tool mounted on the arm's flange: its tool centre point (TCP) and its mass.

    The flange is the robot's tip frame as loaded (``tip_frame=``; the registry's by
    default, e.g. ``panda_hand_tcp`` for the Panda, between its fingers, ``link_eef``
    for the xArm 7): pass ``tool=Tool(...)`` to :func:`kdgc.load_robot` or
    :meth:`kdgc.Robot.from_urdf`, or call :meth:`kdgc.Robot.with_tool`. The TCP becomes
    the robot's tip frame (:data:`TOOL_FRAME`), the task's point and orientation, and
    the tool's mass becomes part of M(q), h(q, v) and g(q).

    Args:
        offset: the TCP's placement in the flange frame (flange → TCP): (x, y, z) [m] in
            the flange's axes (the TCP's axes are the flange's); (x, y, z, roll, pitch,
            yaw) [m, rad], the TCP's axes rotated by R = Rz(yaw) Ry(pitch) Rx(roll)
            (``pinocchio.rpy.rpyToMatrix``: roll about the flange's x, then pitch about
            its y, then yaw about its z, fixed axes); a 4×4 homogeneous matrix
            [[R, p], [0, 0, 0, 1]] (p [m]); or a ``pinocchio.SE3``. R maps TCP axes to
            flange axes.
        mass: the tool's mass [kg], >= 0 (0: a frame only, no dynamics).
        com: the tool's centre of mass [m] in the **flange** frame (as libfranka's and
            Franka Desk's load, ``F_x_Cload``: it does not move when the TCP is
            redefined).
        inertia: the tool's rotational inertia (3, 3) [kg m²] about its centre of mass,
            in the flange's axes (symmetric, positive semi-definite, principal moments
            obeying the triangle inequality); None: a point mass (zero).

    Attributes:
        offset: flange → TCP (``pinocchio.SE3``, a copy).
        mass: [kg]; com: (3,) [m], flange frame; inertia: (3, 3) [kg m²] about the
            centre of mass, flange axes (read-only arrays).

    Raises:
        ShapeError: an offset that is not one of the four forms, a com that is not 3
            numbers, an inertia that is not 3×3.
        NonFiniteError: NaN or inf in any of them.
        ConfigurationError: a rotation that is not one, a negative mass, an inertia that
            is not symmetric, not positive semi-definite, not a rigid body's (triangle
            inequality), or without mass.
    """

    __slots__ = ("_H", "_com", "_inertia", "_mass")

    def __init__(self, offset, mass=0.0, com=(0.0, 0.0, 0.0), inertia=None):
        placement = _offset(offset)
        mass = as_scalar(mass, "mass")
        if mass < 0.0:
            raise ConfigurationError(
                f"the tool's mass must be >= 0 [kg], got {mass:g}; give its mass in kg (0 for "
                "a TCP without dynamics)")
        com = as_array(com, (3,), "com").copy()
        I = _inertia(inertia, mass)
        self._H = np.array(placement.homogeneous, dtype=float)
        self._mass, self._com, self._inertia = float(mass), com, I
        for a in (self._H, self._com, self._inertia):
            a.flags.writeable = False

    @property
    def offset(self) -> pin.SE3:
        """The TCP's placement in the flange frame (flange → TCP), a copy."""
        return pin.SE3(self._H.copy())

    @property
    def mass(self) -> float:
        """The tool's mass [kg]."""
        return self._mass

    @property
    def com(self) -> np.ndarray:
        """The tool's centre of mass (3,) [m], flange frame (read-only)."""
        return self._com

    @property
    def inertia(self) -> np.ndarray:
        """The tool's rotational inertia (3, 3) [kg m²] about its centre of mass, flange
        axes (read-only)."""
        return self._inertia

    def spatial_inertia(self) -> pin.Inertia:
        """The tool's spatial inertia in the flange frame (``pinocchio.Inertia``)."""
        return pin.Inertia(self._mass, self._com.copy(), self._inertia.copy())

    def to_dict(self) -> dict:
        """The tool as JSON-serialisable lists: offset (4×4) [m], mass [kg], com [m],
        inertia [kg m²] (a run's ``meta["tool"]``)."""
        return {"offset": self._H.tolist(), "mass": self._mass, "com": self._com.tolist(),
                "inertia": self._inertia.tolist()}

    def __eq__(self, other) -> bool:
        if not isinstance(other, Tool):
            return NotImplemented
        return (self._mass == other._mass and np.array_equal(self._H, other._H)
                and np.array_equal(self._com, other._com)
                and np.array_equal(self._inertia, other._inertia))

    __hash__ = None

    def __getstate__(self):
        return {"H": self._H, "mass": self._mass, "com": self._com, "inertia": self._inertia}

    def __setstate__(self, state):
        self._H, self._mass = np.array(state["H"]), float(state["mass"])
        self._com, self._inertia = np.array(state["com"]), np.array(state["inertia"])
        for a in (self._H, self._com, self._inertia):
            a.flags.writeable = False

    def __repr__(self) -> str:
        M = pin.SE3(self._H.copy())
        xyz = np.round(M.translation, 6).tolist()
        rpy = np.round(pin.rpy.matrixToRpy(M.rotation), 6).tolist()
        off = xyz if not any(rpy) else xyz + rpy
        text = f"Tool(offset={tuple(off)}, mass={self._mass:g}"
        if self._mass:
            text += f", com={tuple(np.round(self._com, 6).tolist())}"
        if np.any(self._inertia):
            text += f", inertia={np.round(self._inertia, 9).tolist()}"
        return text + ")"


def require_tool(tool) -> Tool | None:
    """``tool`` if it is a :class:`Tool` or None, else a ConfigurationError."""
    if tool is None or isinstance(tool, Tool):
        return tool
    raise ConfigurationError(
        f"tool must be a kdgc.Tool or None, got {type(tool).__name__}; describe it as "
        "kdgc.Tool(offset=(x, y, z) [m], mass=[kg], com=(x, y, z) [m], inertia=3x3 [kg m²])")


def attach_tool(model: pin.Model, flange: str, tool: Tool) -> str:
    """Add ``tool`` to ``model`` (in place) on frame ``flange``: the TCP frame (an
    ``OP_FRAME`` :data:`TOOL_FRAME` on the flange's parent joint, at flange placement ·
    offset; a TCP frame kdgc added before is moved there) and the tool's spatial inertia,
    added to the parent joint's body (expressed in the joint frame). Returns the TCP
    frame's name.

    Raises:
        UnknownFrameError: ``flange`` is not a frame of the model.
        ConfigurationError: the model has a frame named :data:`TOOL_FRAME` that kdgc
            did not add.
    """
    frames = [f.name for f in model.frames]
    if not isinstance(flange, str):
        raise ConfigurationError(
            f"tip_frame must be the name (str) of a frame, got {flange!r}; the tool is "
            f"mounted on it (its flange); valid frames are: {', '.join(frames)}")
    if not model.existFrame(flange):
        err = UnknownFrameError(flange, frames)
        err.args = (f"{err}; the tool is mounted on the robot's tip frame (its flange): "
                    "give tip_frame= one of these",)
        raise err
    fid = model.getFrameId(flange)
    frame = model.frames[fid]
    joint = frame.parentJoint
    placement = frame.placement * tool.offset
    tcp = pin.Frame(TOOL_FRAME, joint, fid, placement, pin.FrameType.OP_FRAME)
    if model.existFrame(TOOL_FRAME):
        tid = model.getFrameId(TOOL_FRAME)
        if model.frames[tid].type != pin.FrameType.OP_FRAME:
            raise ConfigurationError(
                f"the model already has a frame named '{TOOL_FRAME}' (from the URDF), the "
                "name of the frame a kdgc.Tool adds; rename that link or joint in the URDF")
        model.frames[tid] = tcp
    else:
        model.addFrame(tcp, False)
    if tool.mass > 0.0:
        model.inertias[joint] = model.inertias[joint] + frame.placement.act(
            tool.spatial_inertia())
    return TOOL_FRAME


def detach_tool(model: pin.Model, flange: str, tool: Tool) -> None:
    """Take ``tool``'s spatial inertia off the body of ``flange``'s parent joint (in
    place; the inverse of :func:`attach_tool` up to rounding, the TCP frame stays)."""
    frame = model.frames[model.getFrameId(flange)]
    if tool.mass > 0.0:
        model.inertias[frame.parentJoint] = (model.inertias[frame.parentJoint]
                                             - frame.placement.act(tool.spatial_inertia()))
