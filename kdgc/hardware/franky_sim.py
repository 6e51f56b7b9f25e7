"""franky-sim's FR3 in kdgc's model: the arm that franky-sim (a libfranka-protocol server
with an FR3 in MuJoCo, ``pip install franky-sim``) simulates.

franky-sim's MJCF gives the FR3's joints a motor armature (0.195 kg m² on joints 1-4,
0.074 on 5-7), Coulomb friction (1.137 N m on joints 1-4) and damping (0.21 N m s/rad),
none of which its ``load_model()`` reports: a controller on kdgc's plain FR3 model meets an
arm whose last joint is 37 times heavier than it thinks. Its links' inertias are those of
its MJCF too, which differ from the FR3's URDF: the hand and its fingers (0.76 kg on
joint 7, where kdgc's URDF has 0.71 kg), the principal axes of every link; M(q) differs
by 0.4 % (relative, Frobenius). :func:`robot` is ``kdgc.load_robot("fr3")`` with those
joint parameters (``Robot.with_joints``) and the links' inertias (:func:`links`), read
from the installed franky-sim (docs/hardware.md, "franky-sim"): the arm franky-sim
simulates, to its own M(q).

What franky-sim adds to every torque it is sent is the gravity of another model, as a real
Franka adds its own model's: Pinocchio on its ``fr3_clean.urdf`` with its default
end-effector load (``RobotParameters``: 0.73 kg). :func:`gravity_model` is that model, for
``kdgc.hardware.Franka(gravity=...)``: its g(q) differs from the simulated arm's by up to
0.14 N m (joint 2 at the start pose), a steady disturbance the force loop's integral works
off only over seconds.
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


def _pose(body) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), p (3,)) of an MJCF element's ``quat`` (w x y z) and ``pos`` attributes."""
    import pinocchio as pin

    w, x, y, z = (float(c) for c in body.get("quat", "1 0 0 0").split())
    R = pin.Quaternion(w, x, y, z).normalized().matrix()
    return R, np.array([float(c) for c in body.get("pos", "0 0 0").split()])


def _inertia(body):
    """The spatial inertia (pinocchio.Inertia) of an MJCF body's ``inertial``, in the
    body's frame: mass [kg], centre of mass ``pos`` [m], principal moments
    ``diaginertia`` [kg m²] along the axes ``quat``."""
    import pinocchio as pin

    el = body.find("inertial")
    R, c = _pose(el)
    if el.get("fullinertia") is not None:
        xx, yy, zz, xy, xz, yz = (float(v) for v in el.get("fullinertia").split())
        I = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    else:
        I = R @ np.diag([float(v) for v in el.get("diaginertia").split()]) @ R.T
    return pin.Inertia(float(el.get("mass")), c, I)


def links() -> list:
    """franky-sim's FR3 link inertias (7 ``pinocchio.Inertia``, each in its joint's frame,
    the URDF's link frames), read from its MJCF: links 1-6 as they are, joint 7's the
    link with the hand and its two fingers rigidly on it, the fingers at franky-sim's
    initial opening (its hand controller holds them there)."""
    import pinocchio as pin

    root = ET.parse(_mjcf()).getroot()
    bodies = {b.get("name"): b for b in root.iter("body")}
    out = [_inertia(bodies[f"fr3_link{i}"]) for i in range(1, 8)]
    hand = bodies["hand"]
    R, p = _pose(hand)
    to_link7 = pin.SE3(R, p)
    total = out[6] + to_link7.act(_inertia(hand))
    try:
        from franky_sim import constants
        width = float(constants.DEFAULT_HAND_INITIAL_WIDTH)
    except (ImportError, AttributeError):  # (another franky-sim: the fingers closed)
        width = 0.0
    for name, side in (("left_finger", 1.0), ("right_finger", 1.0)):
        finger = bodies[name]
        Rf, pf = _pose(finger)
        slide = np.array([float(c) for c in finger.find("joint").get("axis", "0 1 0").split()])
        # (each finger slides half the opening along its joint's axis, in its own frame)
        at = pin.SE3(Rf, pf + Rf @ (side * 0.5 * width * slide))
        total = total + to_link7.act(at.act(_inertia(finger)))
    out[6] = total
    return out


def robot():
    """``kdgc.load_robot("fr3")`` with franky-sim's joint parameters (:func:`joints`) and
    link inertias (:func:`links`): the arm franky-sim simulates."""
    import pinocchio as pin

    from kdgc.registry import load_robot

    arm = load_robot("fr3").with_joints(**joints())
    model = pin.Model(arm.model)
    for i, inertia in enumerate(links(), start=1):
        model.inertias[i] = inertia
    return arm._with_model(model)


def gravity_model():
    """The ``pinocchio.Model`` whose gravity torque franky-sim adds to every command (its
    ``BaseRobot.torque_control``): its ``fr3_clean.urdf`` with its ``RobotParameters``'
    end-effector load (mass [kg], centre of mass [m] and inertia [kg m²] at link8) on the
    last joint, the gravity vector of those parameters [m/s²]. It holds while no
    ``set_load`` is sent to the server (kdgc sends none)."""
    import pinocchio as pin

    _mjcf()  # (franky-sim installed, or the error that says how)
    try:
        from franky_sim.base_simulator import RobotParameters
        from franky_sim.urdf import URDF_PATH
    except ImportError as exc:
        raise ConfigurationError(
            f"this franky-sim has no franky_sim.urdf.URDF_PATH or "
            f"franky_sim.base_simulator.RobotParameters ({exc}): its gravity model cannot be "
            f"read; leave Franka(gravity=None)") from exc
    par = RobotParameters()
    model = pin.buildModelFromUrdf(str(URDF_PATH))
    flange = model.frames[model.getFrameId("link8")]
    load = pin.Inertia(float(par.ee_mass), np.array(par.ee_com, dtype=float),
                       np.array(par.ee_inertia, dtype=float).reshape((3, 3), order="F"))
    model.inertias[flange.parentJoint] += flange.placement.act(load)
    model.gravity.linear = np.array(par.gravity, dtype=float)
    return model
