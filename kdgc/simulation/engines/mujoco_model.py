"""A MuJoCo model of a kdgc :class:`~kdgc.Robot`, built from its Pinocchio model.

The MuJoCo bodies are Pinocchio's joints (its model already merges the links joined
by fixed joints, and the locked joints), so the two models have the same kinematic
tree, the same inertias and the same joint order: q, v and τ are the same vectors
in both (a continuous joint, (cos θ, sin θ) in Pinocchio, is the hinge angle θ in
MuJoCo). Each body is placed by Pinocchio's joint placement and carries Pinocchio's
spatial inertia (mass [kg], centre of mass [m], rotational inertia about it
[kg m²]); joint armature [kg m²], damping [N m s/rad] and friction [N m] are the
URDF's (zero unless it gives them). MuJoCo joint limits are off: kdgc's own engine
does not enforce them either. Gravity is the Pinocchio model's.

The tip carries a small sphere (radius ``tip_radius`` [m]) that touches the contact
surfaces through explicit MuJoCo contact pairs; the surfaces are MuJoCo geoms (a
:class:`~kdgc.HeightField` a MuJoCo height field) shrunk or moved by that radius, so
that MuJoCo's penetration equals kdgc's φ at the tip point (docs/mujoco.md). With
``collisions="all"`` the links' collision geometry (the URDF's ``<collision>``, or its
``<visual>`` where it has none) also collides with the surfaces, except the links that
move rigidly with the tip (the tool).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from kdgc.errors import ConfigurationError, KdgcError
from kdgc.robot import Robot
from kdgc.surfaces import Cylinder, HeightField, Intersection, Plane, Sphere

try:  # mujoco is a dependency of kdgc; a clear error if the install lacks it
    import mujoco
except ImportError:  # pragma: no cover - exercised only on a broken install
    mujoco = None

#: Pinocchio joints MuJoCo represents, by short name: (MuJoCo joint type, angular axis?)
_HINGES = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned",
           "JointModelRUBX", "JointModelRUBY", "JointModelRUBZ",
           "JointModelRevoluteUnboundedUnaligned"}
_SLIDES = {"JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"}
#: the surfaces MuJoCo can represent (convex solids with the material inside, and height
#: fields over their region)
REPRESENTABLE = ("Plane, Sphere(inside=True), Cylinder(inside=True), HeightField (over its "
                 "region) and Intersection of those")
#: half-length [m] of the MuJoCo capsule standing for an infinite kdgc Cylinder
_LONG = 50.0
#: thickness [m] of the solid under a MuJoCo height field's lowest sample (its base)
_HFIELD_BASE = 0.05
#: MuJoCo's elevation scale (size[2]) [m] of a flat height field (it must be > 0)
_HFIELD_FLAT = 1e-9
#: MuJoCo's integrators by kdgc's name, and the collision modes of the engine
INTEGRATORS = {"RK4": "mjINT_RK4", "Euler": "mjINT_EULER", "implicit": "mjINT_IMPLICIT",
               "implicitfast": "mjINT_IMPLICITFAST"}
COLLISIONS = ("tip", "all")
#: the mass [kg] and inertia [kg m²] a massless moving body gets (MuJoCo needs them > 0)
_MIN_MASS, _MIN_INERTIA = 1e-9, 1e-12


def require_mujoco():
    """The ``mujoco`` module, or a KdgcError saying how to install it."""
    if mujoco is None:
        raise KdgcError("the MuJoCo engine needs the 'mujoco' package: pip install mujoco")
    return mujoco


@dataclass
class ModelParts:
    """Names and indices of the kdgc-built parts of a MuJoCo model.

    Attributes:
        tip_geom: id of the tip sphere geom; tip_body: id of its body.
        surface_geoms: ids of the surface geoms, one per kdgc surface primitive.
        link_geoms: geom id → Pinocchio link name of the colliding link geometry.
        height_fields: geom name → the kdgc HeightField a height field geom stands for
            (:mod:`~kdgc.simulation.engines.mujoco_smooth` serves its contact with the tip).
        q_index, angle_index: how Pinocchio's q maps to MuJoCo's qpos (see
            :func:`to_qpos`).
    """

    tip_geom: int = -1
    tip_body: int = -1
    surface_geoms: list = field(default_factory=list)
    link_geoms: dict = field(default_factory=dict)
    surface_names: list = field(default_factory=list)
    link_names: dict = field(default_factory=dict)  # geom name → link name
    link_bodies: dict = field(default_factory=dict)  # geom name → MuJoCo body name
    surface_index: dict = field(default_factory=dict)  # geom name → index of its surface
    height_fields: dict = field(default_factory=dict)  # geom name → its HeightField
    continuous: list = field(default_factory=list)  # (pinocchio idx_q, mujoco qpos idx)
    simple: tuple = ((), ())  # (pinocchio idx_q, mujoco qpos idx) of 1-dof joints


def _quat(R: np.ndarray) -> list:
    """(w, x, y, z) of a rotation matrix."""
    qt = pin.Quaternion(np.asarray(R, dtype=float))
    qt.normalize()
    return [qt.w, qt.x, qt.y, qt.z]


def _embed(x, d: int) -> np.ndarray:
    """A point or direction of the task's position space (d = 2: the xy plane) in 3-D."""
    x = np.asarray(x, dtype=float)
    return x if d == 3 else np.r_[x, 0.0]


def _leaves(surface) -> list:
    """The surfaces making up ``surface``, an Intersection (nested or not) flattened."""
    if isinstance(surface, Intersection):
        return [leaf for s in surface.surfaces for leaf in _leaves(s)]
    return [surface]


def _height_field(s: HeightField, radius: float) -> dict:
    """The MuJoCo height field of a kdgc :class:`HeightField`, its surface moved into the
    material by the tip sphere's radius r along the normal (to first order: each sample
    lowered by r √(1 + |∇h|²) for material below, raised for material above), so that
    MuJoCo's penetration of the tip sphere is kdgc's φ/‖∇φ‖ at the tip point.

    MuJoCo's height field is solid below its surface: for material above, the geom is
    turned upside down (half a turn about x, its rows reversed)."""
    x, y, h, g = s.grid()
    grow = radius * np.sqrt(1.0 + np.einsum("ijk,ijk->ij", g, g))
    if s.material == "below":
        z = h - grow
        top, quat = float(z.min()), [1.0, 0.0, 0.0, 0.0]
        elevation = z - top
    else:  # upside down: local (x, y, z) is world (x, -y, -z) about pos
        z = h + grow
        top, quat = float(z.max()), [0.0, 1.0, 0.0, 0.0]
        elevation = (top - z)[::-1]
    span = float(elevation.max())
    data = elevation / span if span > 0 else np.zeros_like(elevation)
    return {"type": "hfield", "quat": quat,
            "pos": [0.5 * (x[0] + x[-1]), 0.5 * (y[0] + y[-1]), top],
            "size": [0.5 * (x[-1] - x[0]), 0.5 * (y[-1] - y[0]),
                     span if span > 0 else _HFIELD_FLAT, _HFIELD_BASE],
            "nrow": len(y), "ncol": len(x), "data": data}


def _surface_geoms(surface, d: int, radius: float) -> list[dict]:
    """MuJoCo geom descriptions of ``surface`` (Plane, Sphere, Cylinder, HeightField,
    Intersection).

    Each solid is shrunk (or moved into the material) by the tip sphere's radius, so
    that MuJoCo's penetration of the tip sphere equals kdgc's φ at the tip point; a
    HeightField becomes an "hfield" description (its samples, see :func:`_height_field`).

    Raises:
        ConfigurationError: a surface MuJoCo cannot represent (the error says which can).
    """
    out = []
    for s in _leaves(surface):
        kind = type(s)
        if kind is Plane:
            n = _embed(s.normal, d)
            # MuJoCo's plane: material below z = 0 of its frame; z points out of it
            z = -n
            x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
            x /= np.linalg.norm(x)
            R = np.column_stack([x, np.cross(z, x), z])
            out.append({"type": "plane", "pos": _embed(s.point, d) + radius * n,
                        "quat": _quat(R), "size": [2.0, 2.0, 0.01]})
        elif kind is Sphere and s.inside:
            if s.radius <= radius:
                raise ConfigurationError(
                    f"the Sphere's radius {s.radius} m is not larger than the MuJoCo tip "
                    f"sphere's {radius} m; give the engine a smaller tip_radius")
            if d == 3:
                out.append({"type": "sphere", "pos": s.center, "quat": [1, 0, 0, 0],
                            "size": [s.radius - radius, 0, 0]})
            else:  # a disc of the xy plane: a cylinder along z
                out.append({"type": "capsule", "pos": _embed(s.center, 2),
                            "quat": [1, 0, 0, 0], "size": [s.radius - radius, _LONG, 0]})
        elif kind is Cylinder and s.inside:
            if s.radius <= radius:
                raise ConfigurationError(
                    f"the Cylinder's radius {s.radius} m is not larger than the MuJoCo tip "
                    f"sphere's {radius} m; give the engine a smaller tip_radius")
            z = s.axis
            x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
            x /= np.linalg.norm(x)
            R = np.column_stack([x, np.cross(z, x), z])
            # a capsule: exact against a sphere away from its far ends (±_LONG m)
            out.append({"type": "capsule", "pos": s.point, "quat": _quat(R),
                        "size": [s.radius - radius, _LONG, 0]})
        elif kind is HeightField:
            if d != 3:
                raise ConfigurationError(
                    "a HeightField is a 3-D surface; the MuJoCo engine builds it for the "
                    "'position' and 'pose' tasks only")
            out.append(_height_field(s, radius))
        else:
            what = (f"{kind.__name__}(inside=False)" if kind in (Sphere, Cylinder)
                    else repr(s) if kind in (Plane, Intersection) else kind.__name__)
            raise ConfigurationError(
                f"MuJoCo cannot represent the surface {what}: its geoms are convex solids "
                f"and height fields, so the engine takes {REPRESENTABLE}; simulate this "
                f"surface with engine='kdgc' (kdgc's own contact handles any surface), or "
                f"give a surface z = h(x, y) as a kdgc.HeightField")
    return out


def _link_shapes(robot: Robot):
    """(pinocchio parent joint, link name, placement in the joint frame, geometry) of the
    links' collision geometry (visual geometry for a URDF without collision elements)."""
    for gm in (robot.collision_model, robot.visual_model):
        if gm is not None and gm.ngeoms:
            return [(g.parentJoint, robot.model.frames[g.parentFrame].name, g.placement,
                     g.geometry, g.meshPath, np.asarray(g.meshScale, dtype=float))
                    for g in gm.geometryObjects]
    return []


def _add_shape(spec, body, geometry, mesh_path, scale, placement, name):
    """Add one hpp-fcl shape as a MuJoCo geom on ``body``; None if it has no counterpart."""
    mj = mujoco
    kind = type(geometry).__name__
    pos, quat = placement.translation.copy(), _quat(placement.rotation)
    g = body.add_geom()
    g.name, g.pos, g.quat = name, pos, quat
    if kind == "Box":
        g.type, g.size = mj.mjtGeom.mjGEOM_BOX, np.asarray(geometry.halfSide, dtype=float)
    elif kind == "Sphere":
        g.type, g.size = mj.mjtGeom.mjGEOM_SPHERE, [geometry.radius, 0, 0]
    elif kind == "Cylinder":
        g.type, g.size = mj.mjtGeom.mjGEOM_CYLINDER, [geometry.radius, geometry.halfLength, 0]
    elif kind == "Capsule":
        g.type, g.size = mj.mjtGeom.mjGEOM_CAPSULE, [geometry.radius, geometry.halfLength, 0]
    elif mesh_path and str(mesh_path).lower().endswith((".stl", ".obj", ".dae", ".ply")):
        import trimesh  # (a dependency of yourdfpy)

        tm = trimesh.load(mesh_path, force="mesh")
        mesh = spec.add_mesh()
        mesh.name = name + "_mesh"
        mesh.uservert = (np.asarray(tm.vertices, dtype=float) * scale).ravel().tolist()
        mesh.userface = np.asarray(tm.faces, dtype=int).ravel().tolist()
        g.type, g.meshname = mj.mjtGeom.mjGEOM_MESH, mesh.name
    else:
        spec.delete(g)
        return None
    return g


def _set_contact(pair, params: dict) -> None:
    """Contact parameters ("solref", "solimp", "solreffriction", "condim", "mu") on an
    explicit contact pair (the surfaces are touched through pairs only)."""
    for key in ("solref", "solimp", "solreffriction", "condim"):
        if key in params:
            setattr(pair, key, params[key])
    if "mu" in params:  # sliding in both tangent directions; no spin or roll
        pair.friction = [float(params["mu"]), float(params["mu"]), 0.0, 0.0, 0.0]


def check_options(integrator, collisions) -> None:
    """Raise ConfigurationError unless ``integrator`` is one of :data:`INTEGRATORS` and
    ``collisions`` one of :data:`COLLISIONS`."""
    if not isinstance(collisions, str) or collisions not in COLLISIONS:
        raise ConfigurationError(
            f"collisions must be 'tip' (only the tip touches the surface) or 'all' (the "
            f"links too), got {collisions!r}")
    if not isinstance(integrator, str) or integrator not in INTEGRATORS:
        raise ConfigurationError(f"unknown MuJoCo integrator {integrator!r}; choose one of "
                                 f"{', '.join(INTEGRATORS)}")


def build_spec(robot: Robot, surfaces=(), *, tip_radius: float = 1e-3,
               collisions: str = "tip", timestep: float = 1e-4, integrator: str = "RK4",
               contact_params=None):
    """The MuJoCo model specification (``mujoco.MjSpec``) of ``robot`` and ``surfaces``.

    Args:
        robot: the arm.
        surfaces: kdgc surfaces (each Plane, Sphere, Cylinder, HeightField or an
            Intersection of those), in the task's position space.
        tip_radius: radius of the contact sphere at the tip [m].
        collisions: "tip" (only the tip touches the surfaces) or "all" (the links too).
        timestep: MuJoCo's integration step [s].
        integrator: MuJoCo's integrator name ("RK4", "Euler", "implicit", "implicitfast").
        contact_params: one dict per surface with the MuJoCo contact parameters
            ("solref", "solimp", "solreffriction", "condim", "mu"), see
            :mod:`kdgc.simulation.engines.mujoco_contact`; None: MuJoCo's defaults.

    Returns:
        (spec, parts): the specification and its :class:`ModelParts` names.

    Raises:
        ConfigurationError: a joint or a surface MuJoCo cannot represent, a bad option.
    """
    mj = require_mujoco()
    model = robot.model
    d = robot.position_dim
    check_options(integrator, collisions)
    spec = mj.MjSpec()
    spec.modelname = robot.name or "kdgc_robot"
    spec.compiler.inertiafromgeom = mj.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.compiler.autolimits = False
    spec.option.timestep = timestep
    spec.option.integrator = getattr(mj.mjtIntegrator, INTEGRATORS[integrator])
    spec.option.gravity = np.asarray(model.gravity.linear, dtype=float)
    spec.option.cone = mj.mjtCone.mjCONE_ELLIPTIC
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    parts = ModelParts()
    bodies = {0: spec.worldbody}
    simple_q, simple_qpos, qpos = [], [], 0
    for i in range(1, model.njoints):
        jm = model.joints[i]
        short = jm.shortname()
        if short not in _HINGES | _SLIDES:
            raise ConfigurationError(
                f"joint '{model.names[i]}' is a {short}: the MuJoCo engine takes revolute, "
                f"continuous and prismatic joints (simulate this arm with engine='kdgc')")
        placement = model.jointPlacements[i]
        body = bodies[model.parents[i]].add_body()
        body.name = model.names[i]
        body.pos, body.quat = placement.translation.copy(), _quat(placement.rotation)
        inertia = model.inertias[i]
        I = np.asarray(inertia.inertia, dtype=float)
        mass = float(inertia.mass)
        if mass < _MIN_MASS or np.linalg.eigvalsh(I).min() < _MIN_INERTIA:
            # a massless link between joints (Pinocchio takes it, MuJoCo refuses moving
            # bodies without mass and inertia): a negligible one, far below the check's
            # tolerance on M(q)
            mass = max(mass, _MIN_MASS)
            I = I + _MIN_INERTIA * np.eye(3)
        body.explicitinertial = True
        body.mass, body.ipos = mass, inertia.lever.copy()
        body.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
        S = np.asarray(data.joints[i].S, dtype=float).reshape(6)
        joint = body.add_joint()
        joint.name = model.names[i]
        if short in _HINGES:
            joint.type, axis = mj.mjtJoint.mjJNT_HINGE, S[3:]
        else:
            joint.type, axis = mj.mjtJoint.mjJNT_SLIDE, S[:3]
        joint.axis = axis / np.linalg.norm(axis)
        joint.limited = mj.mjtLimited.mjLIMITED_FALSE
        iv = jm.idx_v
        joint.armature = float(model.armature[iv])
        joint.damping = [float(model.damping[iv]), 0.0, 0.0]  # (linear coefficient first)
        joint.frictionloss = float(model.friction[iv])
        if jm.nq == 2:
            parts.continuous.append((jm.idx_q, qpos))
        else:
            simple_q.append(jm.idx_q)
            simple_qpos.append(qpos)
        qpos += 1
        bodies[i] = body
    parts.simple = (np.array(simple_q, dtype=int), np.array(simple_qpos, dtype=int))
    # the tip: a site (its frame) and the contact sphere
    frame = model.frames[robot.tip_id]
    tip_body = bodies[frame.parentJoint]
    site = tip_body.add_site()
    site.name = "kdgc_tip"
    site.pos, site.quat = frame.placement.translation.copy(), _quat(frame.placement.rotation)
    tip = tip_body.add_geom()
    tip.name, tip.type = "kdgc_tip", mj.mjtGeom.mjGEOM_SPHERE
    tip.size, tip.pos = [tip_radius, 0, 0], frame.placement.translation.copy()
    tip.contype, tip.conaffinity = 0, 0  # it touches the surfaces through explicit pairs
    tip.rgba = [0.9, 0.2, 0.2, 1.0]
    # the surfaces, and one contact pair (tip, surface geom) each
    surface_names = parts.surface_names
    for k, surface in enumerate(surfaces):
        params = (contact_params or [{}] * len(surfaces))[k]
        for j, (desc, leaf) in enumerate(zip(_surface_geoms(surface, d, tip_radius),
                                             _leaves(surface), strict=True)):
            g = spec.worldbody.add_geom()
            g.name = f"kdgc_surface_{k}_{j}"
            g.type = {"plane": mj.mjtGeom.mjGEOM_PLANE, "sphere": mj.mjtGeom.mjGEOM_SPHERE,
                      "capsule": mj.mjtGeom.mjGEOM_CAPSULE,
                      "hfield": mj.mjtGeom.mjGEOM_HFIELD}[desc["type"]]
            g.pos, g.quat = desc["pos"], desc["quat"]
            if desc["type"] == "hfield":  # its asset: the samples, normalised to [0, 1]
                hf = spec.add_hfield()
                hf.name = g.name + "_hfield"
                hf.nrow, hf.ncol, hf.size = desc["nrow"], desc["ncol"], desc["size"]
                hf.userdata = desc["data"].ravel().tolist()
                g.hfieldname = hf.name
                parts.height_fields[g.name] = leaf
            else:
                g.size = desc["size"]
            g.contype, g.conaffinity = 0, 0  # touched through explicit pairs only
            g.rgba = [0.6, 0.6, 0.65, 0.5]
            pair = spec.add_pair()
            pair.name = f"kdgc_tip_{g.name}"
            pair.geomname1, pair.geomname2 = tip.name, g.name
            _set_contact(pair, params)
            surface_names.append(g.name)
            parts.surface_index[g.name] = k
    link_names = parts.link_names
    if collisions == "all":
        shapes = _link_shapes(robot)
        if not shapes:
            raise ConfigurationError(
                f"collisions='all' needs the links' geometry, but '{robot.name}' was loaded "
                f"without any (no <collision> or <visual> elements were read: give "
                f"Robot.from_urdf the package_dirs of its meshes, or load_visuals=True)")
        for idx, (joint_id, link, placement, geometry, path, scale) in enumerate(shapes):
            if joint_id == 0 or joint_id == frame.parentJoint:
                continue  # the fixed base, and the tool that moves with the tip
            name = f"kdgc_link_{idx}_{link}"
            g = _add_shape(spec, bodies[joint_id], geometry, path, scale, placement, name)
            if g is None:
                continue
            # the links touch the surfaces through explicit pairs too (parameters per link
            # body, see add_link_pairs), not one another
            g.contype, g.conaffinity = 0, 0
            link_names[name] = link
            parts.link_bodies[name] = model.names[joint_id]
    return spec, parts


def add_link_pairs(spec, parts: ModelParts, params_of) -> None:
    """One contact pair per (link geom, surface geom) with the parameters
    ``params_of(link_body_name, surface_index)`` (a dict as :func:`_set_contact` takes)."""
    for gname in parts.link_names:
        for sname in parts.surface_names:
            pair = spec.add_pair()
            pair.name = f"{gname}__{sname}"
            pair.geomname1, pair.geomname2 = gname, sname
            _set_contact(pair, params_of(parts.link_bodies[gname],
                                         parts.surface_index[sname]))


def compile_model(spec, parts: ModelParts):
    """Compile ``spec`` and fill the geom and body ids of ``parts``.

    Raises:
        KdgcError: MuJoCo refuses the model (its message is given).
    """
    mj = require_mujoco()
    try:
        mjm = spec.compile()
    except Exception as exc:  # mujoco raises ValueError with the compiler's message
        raise KdgcError(f"MuJoCo could not compile the model built from the robot: {exc}; "
                        f"check the URDF's inertias (MuJoCo needs positive masses and "
                        f"inertias satisfying the triangle inequality)") from exc
    surface_names, link_names = parts.surface_names, parts.link_names
    parts.tip_geom = mj.mj_name2id(mjm, mj.mjtObj.mjOBJ_GEOM, "kdgc_tip")
    parts.tip_body = int(mjm.geom_bodyid[parts.tip_geom])
    parts.surface_geoms = [mj.mj_name2id(mjm, mj.mjtObj.mjOBJ_GEOM, n) for n in surface_names]
    parts.link_geoms = {mj.mj_name2id(mjm, mj.mjtObj.mjOBJ_GEOM, n): link
                        for n, link in link_names.items()}
    return mjm


def to_qpos(parts: ModelParts, q: np.ndarray, out: np.ndarray) -> None:
    """Write Pinocchio's configuration q into MuJoCo's ``qpos`` (``out``) [rad, m]."""
    iq, iqpos = parts.simple
    out[iqpos] = q[iq]
    for i, j in parts.continuous:
        out[j] = np.arctan2(q[i + 1], q[i])


def from_qpos(parts: ModelParts, qpos: np.ndarray, nq: int) -> np.ndarray:
    """Pinocchio's configuration (nq,) from MuJoCo's ``qpos``."""
    iq, iqpos = parts.simple
    q = np.empty(nq)
    q[iq] = qpos[iqpos]
    for i, j in parts.continuous:
        q[i], q[i + 1] = np.cos(qpos[j]), np.sin(qpos[j])
    return q
