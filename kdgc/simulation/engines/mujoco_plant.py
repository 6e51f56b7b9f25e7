"""MuJoCo as the plant of :func:`kdgc.simulate` (``engine="mujoco"``).

The control loop is kdgc's: at every control instant t_k the state and the contact
force are sampled, the controller computes τ_k, and τ_k is held (zero-order hold,
MuJoCo's ``qfrc_applied``) while MuJoCo integrates ``substeps`` steps of
dt/substeps with its RK4 integrator (by default). MuJoCo computes the contact with
its own constraint solver; the force sampled at t_k is MuJoCo's contact force at the
state (q_k, v_k) under the torque held over the previous period (zero before the
first).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from kdgc._checks import as_scalar
from kdgc.errors import ConfigurationError, ModelMismatch
from kdgc.robot import LWA, Robot
from kdgc.simulation.contact import Contacts, SpringDamperContact
from kdgc.simulation.engines import mujoco_smooth
from kdgc.simulation.engines.kdgc_engine import tip_views
from kdgc.simulation.engines.mujoco_contact import DEFAULT_IMPEDANCE, contact_params, robot_force
from kdgc.simulation.engines.mujoco_model import (
    add_link_pairs,
    build_spec,
    check_options,
    compile_model,
    from_qpos,
    require_mujoco,
    to_qpos,
)

#: relative tolerance of the start-up comparison of M(q) and h(q, v) with Pinocchio
MODEL_RTOL = 1e-6

#: the most MuJoCo steps per control period a run takes (a timestep of 1e-15 s would ask
#: mj_step for 1e12 steps per period, more than it can count, and would never finish)
MAX_STEPS_PER_PERIOD = 10**6
#: how the MuJoCo engine's tip touches a HeightField (see MuJoCo's height_field)
HEIGHT_FIELDS = ("smooth", "facets")


class MuJoCo:
    """Options of the MuJoCo engine; ``simulate(..., engine=kdgc.MuJoCo(...))``
    (``engine="mujoco"`` is ``MuJoCo()``).

    Args:
        timestep: MuJoCo's step [s] (None: the control period / ``substeps``); a whole
            number of them, at most ``MAX_STEPS_PER_PERIOD`` (1e6), per control period.
        integrator: "RK4" (default, as kdgc's engine), "Euler", "implicit" or
            "implicitfast".
        collisions: "tip" (only the tip touches the surface) or "all" (the links'
            collision geometry too, except the tool that moves rigidly with the tip;
            the result reports every link–surface contact in
            ``meta["link_contacts"]`` and ``diagnostics["link_contact_depth"]``).
        tip_radius: radius of the tip's contact sphere [m].
        impedance: MuJoCo's constraint impedance d ∈ (0, 1) of the contact
            (:mod:`kdgc.simulation.engines.mujoco_contact`).
        friction_damping: slope c [N s/m] of MuJoCo's friction below the cone
            (None: half the contact's damping, see kdgc.simulation.engines.mujoco_contact).
        edit: optional callable ``edit(spec)`` that changes the ``mujoco.MjSpec``
            before it is compiled (add scenery, change solver options). The arm's
            dynamics are checked against Pinocchio after it: an edit that changes them
            is refused.
        check: compare M(q) and h(q, v) with Pinocchio at start-up (default True).
        height_field: how the tip touches a :class:`~kdgc.HeightField`: "smooth"
            (default: one contact at the tip point from the surface itself, its exact
            normal and kdgc's penetration φ/‖∇φ‖, handed to MuJoCo's solver,
            :mod:`kdgc.simulation.engines.mujoco_smooth`) or "facets" (MuJoCo's own
            height field: a contact per prism touched, so the force jumps at the facets'
            edges; docs/mujoco.md "Height fields").
    """

    name = "mujoco"

    def __init__(self, timestep: float | None = None, integrator: str = "RK4",
                 collisions: str = "tip", tip_radius: float = 1e-3,
                 impedance: float = DEFAULT_IMPEDANCE, friction_damping: float | None = None,
                 edit=None, check: bool = True, height_field: str = "smooth"):
        self.timestep = None if timestep is None else as_scalar(timestep, "timestep")
        if self.timestep is not None and not self.timestep > 0:
            raise ConfigurationError(f"timestep must be > 0 [s], got {self.timestep}")
        check_options(integrator, collisions)
        self.integrator, self.collisions = integrator, collisions
        self.tip_radius = as_scalar(tip_radius, "tip_radius")
        self.impedance = as_scalar(impedance, "impedance")
        if not self.tip_radius > 0 or not 0 < self.impedance < 1:
            raise ConfigurationError(
                f"tip_radius must be > 0 [m] and impedance in (0, 1), got tip_radius = "
                f"{self.tip_radius}, impedance = {self.impedance}")
        self.friction_damping = (None if friction_damping is None
                                 else as_scalar(friction_damping, "friction_damping"))
        if self.friction_damping is not None and self.friction_damping < 0:
            raise ConfigurationError(
                f"friction_damping must be >= 0 [N s/m] or None, got {self.friction_damping}")
        if edit is not None and not callable(edit):
            raise ConfigurationError("edit must be a callable edit(spec) or None")
        if not isinstance(check, bool | np.bool_):
            raise ConfigurationError(f"check must be True or False, got {check!r}")
        self.edit, self.check = edit, bool(check)
        if not isinstance(height_field, str) or height_field not in HEIGHT_FIELDS:
            raise ConfigurationError(
                f"height_field must be 'smooth' (the contact from kdgc's surface) or "
                f"'facets' (MuJoCo's own prisms), got {height_field!r}")
        self.height_field = height_field

    def plant(self, robot: Robot, contact, dt: float, substeps: int):
        """The :class:`MujocoPlant` of one run: MuJoCo steps of ``timestep`` (default
        dt/substeps), a whole number of them per control period dt [s]."""
        return MujocoPlant(robot, contact, self, dt, dt / substeps if self.timestep is None
                           else self.timestep)

    def describe(self) -> dict:
        """The options, JSON-serialisable (kept in ``SimulationResult.meta``)."""
        mj = require_mujoco()
        return {"engine": "mujoco", "mujoco_version": mj.__version__,
                "integrator": self.integrator, "collisions": self.collisions,
                "tip_radius": self.tip_radius, "impedance": self.impedance,
                "friction_damping": self.friction_damping, "timestep": self.timestep,
                "edited": self.edit is not None, "height_field": self.height_field}

    def __repr__(self):
        return (f"MuJoCo(integrator={self.integrator!r}, collisions={self.collisions!r}, "
                f"tip_radius={self.tip_radius}, height_field={self.height_field!r})")


def _contact_models(contact) -> list:
    """The SpringDamperContacts of ``contact`` (one, or a Contacts of them)."""
    if contact is None:
        return []
    models = list(contact.models) if isinstance(contact, Contacts) else [contact]
    for model in models:
        if not isinstance(model, SpringDamperContact):
            raise ConfigurationError(
                f"the MuJoCo engine builds its contact from a kdgc.SpringDamperContact "
                f"(stiffness, damping, friction), got {type(model).__name__}; a contact "
                f"model of your own runs on engine='kdgc'")
        if model.active is not None:
            raise ConfigurationError(
                "the MuJoCo engine does not take a contact with an 'active' schedule (its "
                "geometry is fixed for the run); simulate it with engine='kdgc'")
    return models


def check_dynamics(robot: Robot, mjm, parts, rtol: float = MODEL_RTOL, samples: int = 3):
    """Compare MuJoCo's M(q) and bias force with Pinocchio's M(q) and h(q, v) at q0 and
    at random states (seeded).

    Raises:
        ModelMismatch: they differ by more than ``rtol`` (relative to the largest
            entry), with the numbers.
    """
    mj = require_mujoco()
    d = mj.MjData(mjm)
    pdata = robot.model.createData()
    for name, theirs, ours in (("damping [N m s/rad]", mjm.dof_damping, robot.model.damping),
                               ("friction [N m]", mjm.dof_frictionloss, robot.model.friction),
                               ("armature [kg m²]", mjm.dof_armature, robot.model.armature)):
        if mjm.nv == robot.nv and not np.allclose(theirs, ours, rtol=rtol, atol=1e-12):
            raise ModelMismatch(
                f"the MuJoCo model's joint {name} {np.round(theirs, 6).tolist()} differ from "
                f"the URDF's {np.round(ours, 6).tolist()}; leave the arm's joints as built "
                f"(an 'edit' may add scenery, not change the arm)")
    if np.any(mjm.jnt_limited):
        raise ModelMismatch("the MuJoCo model limits joints that the robot's model does "
                            "not (kdgc's engine has no joint limits); leave them unlimited")
    rng = np.random.default_rng(0)
    if mjm.nv != robot.nv:
        raise ModelMismatch(f"the MuJoCo model has {mjm.nv} degrees of freedom, the robot "
                            f"'{robot.name}' {robot.nv}; build the model from the same arm")
    for k in range(samples):
        q = robot.q0.copy()
        if k:
            q = pin.randomConfiguration(robot.model, -np.pi * np.ones(robot.nq),
                                        np.pi * np.ones(robot.nq)) if robot.nq != robot.nv \
                else q + rng.uniform(-1.0, 1.0, robot.nq)
        v = rng.uniform(-1.0, 1.0, robot.nv)
        to_qpos(parts, q, d.qpos)
        d.qvel[:] = v
        mj.mj_forward(mjm, d)
        M = np.zeros((mjm.nv, mjm.nv))
        mj.mj_fullM(mjm, d, M)
        Mp = pin.crba(robot.model, pdata, q)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        hp = pin.nle(robot.model, pdata, q, v)
        scale = max(np.abs(Mp).max(), 1e-12)  # [kg m²]: h is compared at M · 1 rad/s² too
        eM = np.abs(M - Mp).max() / scale
        eh = np.abs(d.qfrc_bias - hp).max() / max(np.abs(hp).max(), scale)
        if eM > rtol or eh > rtol:
            raise ModelMismatch(
                f"the MuJoCo model of '{robot.name}' does not have the robot's dynamics: at "
                f"q = {np.round(q, 4).tolist()} the mass matrices differ by {eM:.3g} and the "
                f"bias forces h(q, v) by {eh:.3g} (relative; tolerance {rtol:g}); largest "
                f"M entry {np.abs(Mp).max():.4g} kg m² in Pinocchio vs "
                f"{np.abs(M).max():.4g} in MuJoCo. Leave the arm's bodies, inertias and "
                f"joints as built (an 'edit' may add scenery, not change the arm)")


class MujocoPlant:
    """The plant of :func:`kdgc.simulate` on MuJoCo (the interface of
    :class:`kdgc.simulation.engines.kdgc_engine.Plant`).

    Attributes:
        mjmodel, mjdata: MuJoCo's model and data.
        tip_translation, tip_rotation: the tip placement at the last observation (world).
        timestep: MuJoCo's step [s]; a whole number of them per control period.
        warnings: MuJoCo's warning messages during the run (not printed).
    """

    trusted_force = True  # the force is computed here, not by a user model

    def __init__(self, robot: Robot, contact, engine: MuJoCo, dt: float, timestep: float):
        mj = require_mujoco()
        self.robot, self.contact, self.engine = robot, contact, engine
        models = _contact_models(contact)
        self.d, self.m, self.dt = robot.position_dim, robot.task_dim, dt
        # Â of each body's contact, from a first build (it depends on the arm, not on the
        # surfaces): MuJoCo computes it from the model at qpos0
        spec, parts = build_spec(robot, (), tip_radius=engine.tip_radius)
        first = compile_model(spec, parts)
        inv_weight = {mj.mj_id2name(first, mj.mjtObj.mjOBJ_BODY, b): float(w[0])
                      for b, w in enumerate(first.body_invweight0)}
        tip_body = mj.mj_id2name(first, mj.mjtObj.mjOBJ_BODY, parts.tip_body)

        def params_of(body: str, k: int) -> dict:
            return contact_params(models[k], inv_weight[body], engine.impedance,
                                  engine.friction_damping)

        spec, parts = build_spec(robot, [c.surface for c in models],
                                 tip_radius=engine.tip_radius, collisions=engine.collisions,
                                 timestep=timestep, integrator=engine.integrator,
                                 contact_params=[params_of(tip_body, k)
                                                 for k in range(len(models))])
        if engine.collisions == "all":
            add_link_pairs(spec, parts, params_of)
        if engine.edit is not None:
            engine.edit(spec)
        self.spec, self.parts = spec, parts
        self.mjmodel = compile_model(spec, parts)
        if engine.check:
            check_dynamics(robot, self.mjmodel, parts)
        # a whole number of MuJoCo steps per control period (an edit may set the timestep)
        self.timestep = float(self.mjmodel.opt.timestep)
        self._nstep = int(round(dt / self.timestep))
        if self._nstep < 1 or abs(self._nstep * self.timestep - dt) > 1e-9 * dt:
            raise ConfigurationError(
                f"MuJoCo's timestep {self.timestep:g} s does not divide the control period "
                f"dt = {dt:g} s; give MuJoCo(timestep=dt / N) for a whole N")
        if self._nstep > MAX_STEPS_PER_PERIOD:
            raise ConfigurationError(
                f"MuJoCo's timestep {self.timestep:g} s makes {self._nstep:.3g} MuJoCo steps "
                f"per control period dt = {dt:g} s, more than {MAX_STEPS_PER_PERIOD:.0e} "
                f"(kdgc.simulation.engines.mujoco_plant.MAX_STEPS_PER_PERIOD); give "
                f"MuJoCo(timestep=...) of at least {dt / MAX_STEPS_PER_PERIOD:g} s (the "
                f"default, dt / substeps, is 1e-4 s at 1 kHz with 10 substeps)")
        self._smooth = engine.height_field == "smooth" and bool(parts.height_fields)
        if self._smooth:
            mujoco_smooth.register(self.mjmodel, {
                (mj.mj_name2id(self.mjmodel, mj.mjtObj.mjOBJ_GEOM, name), parts.tip_geom): leaf
                for name, leaf in parts.height_fields.items()})
        self.mjdata = mujoco_smooth.new_data(self.mjmodel)
        self._mj = mj
        self.model, self.data = robot.model, robot.model.createData()
        self.tip_translation, self.tip_rotation = tip_views(robot, self.data)
        self._links = parts.link_geoms
        self._link_depth: dict = {}  # control sample → deepest link penetration [m]
        self._link_summary: dict = {}  # link name → its contacts' summary
        self._state = None  # the (q, v) MuJoCo holds, as last returned by advance
        self._badqacc = int(mj.mjtWarning.mjWARN_BADQACC)
        self.warnings: list[str] = []  # MuJoCo's warning messages during the run
        self._start = bool(self._links)  # check the links at the first observation

    def _refuse_links_inside(self, q0) -> None:
        """Raise ConfigurationError if a link is already inside a surface at the start
        configuration q0 (kdgc's surfaces are unbounded: a table plane has material under
        the whole arm): MuJoCo would push it out violently."""
        mj, mjd = self._mj, self.mjdata
        to_qpos(self.parts, q0, mjd.qpos)
        mjd.qvel[:] = 0.0
        mj.mj_forward(self.mjmodel, mjd)
        inside: dict = {}
        for i in range(mjd.ncon):
            con = mjd.contact[i]
            link = self._links.get(con.geom[0]) or self._links.get(con.geom[1])
            if link is not None and -con.dist > 1e-9:
                inside[link] = max(inside.get(link, 0.0), -float(con.dist))
        if inside:
            where = ", ".join(f"{k} {v * 1e3:.1f} mm" for k, v in inside.items())
            raise ConfigurationError(
                f"with collisions='all' the links must start outside the surface, but at the "
                f"start configuration "
                f"these are inside it: {where} (kdgc's surfaces are unbounded: a Plane has "
                f"material under the whole arm); use collisions='tip', or replace the "
                f"surface's geom by a finite one with MuJoCo(edit=...)")

    def _load(self, q, v) -> None:
        """Put (q, v) into MuJoCo unless it already holds exactly that state."""
        st = self._state
        if st is None or st[0] is not q or st[1] is not v:
            to_qpos(self.parts, q, self.mjdata.qpos)
            self.mjdata.qvel[:] = v

    def observe(self, q, v, t):
        """(force the robot applies, (m,) task coordinates [N; N m], world; 6-row
        LOCAL_WORLD_ALIGNED tip Jacobian (6, n)) at (q, v), time t [s]."""
        mj, mjm, mjd = self._mj, self.mjmodel, self.mjdata
        if self._start:
            self._start = False
            self._refuse_links_inside(q)
        self._load(q, v)
        mj.mj_forward(mjm, mjd)
        if self._smooth:
            mujoco_smooth.check(mjm)
        J = pin.computeFrameJacobian(self.model, self.data, q, self.robot.tip_id, LWA)
        f = np.zeros(self.m)
        tip = self.parts.tip_geom
        p = self.tip_translation
        for i in range(mjd.ncon):
            con = mjd.contact[i]
            g1, g2 = con.geom
            if g1 == tip or g2 == tip:
                fi, c = robot_force(mj, mjm, mjd, i, tip)
                f[:self.d] += fi[:self.d]
                if self.m == 6:
                    f[3:] += np.cross(c - p, fi)
            elif self._links and (g1 in self._links or g2 in self._links):
                self._link_contact(t, self._links.get(g1) or self._links.get(g2),
                                   -float(con.dist), con.pos)
        return f, J

    def acceleration(self, q, v, tau, t):
        """q̈ (n,) [rad/s²] at (q, v) under the torque τ (n,) [N m] and MuJoCo's contact
        (its ``qacc`` after ``mj_forward``; ``advance`` sets the applied torque anew)."""
        mj, mjm, mjd = self._mj, self.mjmodel, self.mjdata
        self._load(q, v)
        mjd.qfrc_applied[:] = tau
        mj.mj_forward(mjm, mjd)
        return mjd.qacc.copy()

    def _link_contact(self, t: float, link: str, depth: float, point) -> None:
        """Keep a link–surface contact seen at the control instant t [s] (aggregated:
        the deepest per sample and a summary per link, so a long run stays small)."""
        k = int(round(t / self.dt))
        self._link_depth[k] = max(self._link_depth.get(k, 0.0), depth)
        s = self._link_summary.get(link)
        if s is None:
            s = self._link_summary[link] = {"link": link, "first_t": t, "last_t": t,
                                            "samples": 0, "max_depth": depth,
                                            "point": point.tolist(), "_k": -1}
        if s["_k"] != k:
            s["samples"], s["_k"] = s["samples"] + 1, k
        s["last_t"] = t
        if depth > s["max_depth"]:
            s["max_depth"], s["point"] = depth, point.tolist()

    def advance(self, q, v, tau, h, t, steps: int):
        """One control period from (q, v) under the held τ (n,) [N m]: MuJoCo's own
        whole number of steps of ``timestep`` (``h`` and ``steps``, kdgc's engine's
        substeps, are not used: the MuJoCo engine's timestep option sets them)."""
        mj, mjm, mjd = self._mj, self.mjmodel, self.mjdata
        self._load(q, v)
        steps = self._nstep
        mjd.qfrc_applied[:] = tau
        bad = mjd.warning[self._badqacc].number
        # MuJoCo's warnings (printed, and appended to MUJOCO_LOG.TXT in the working folder)
        # are kept in self.warnings instead while it steps; the caller's handler is restored
        previous = mj.get_mju_user_warning()
        mj.set_mju_user_warning(self.warnings.append)
        try:
            mj.mj_step(mjm, mjd, steps)
        finally:
            mj.set_mju_user_warning(previous)
        if self._smooth:
            mujoco_smooth.check(mjm)
        if mjd.warning[self._badqacc].number != bad:
            # MuJoCo met a non-finite acceleration and reset its state to qpos0: the run
            # diverged (simulate raises SimulationDiverged on the non-finite state)
            nan = np.full(self.robot.nv, np.nan)
            return np.full(self.robot.nq, np.nan), nan
        q1 = (mjd.qpos.copy() if not self.parts.continuous
              else from_qpos(self.parts, mjd.qpos, self.robot.nq))
        v1 = mjd.qvel.copy()
        self._state = (q1, v1)
        return q1, v1

    def contact_report(self, t: np.ndarray):
        """({"link_contact_depth": (T,) deepest link penetration at each sample [m]},
        {"link_contacts": one summary per link: first and last time [s], samples, deepest
        penetration [m] and its point (world) [m]}), or ({}, {}) with collisions="tip"."""
        if self.engine.collisions != "all":
            return {}, {}
        depth = np.zeros(len(t))
        for k, dep in self._link_depth.items():
            if k < len(t):
                depth[k] = dep
        summary = [{key: val for key, val in s.items() if key != "_k"}
                   for s in self._link_summary.values()]
        return {"link_contact_depth": depth}, {"link_contacts": summary}
