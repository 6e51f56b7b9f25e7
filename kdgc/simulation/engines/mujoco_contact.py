"""From a :class:`~kdgc.SpringDamperContact` to MuJoCo's soft contact, and back.

**The mapping** (docs/mujoco.md derives it). MuJoCo's contact is a soft constraint:
with impedance d (``solimp = [d, d, …]``, constant) and a negative
``solref = [−s₀, −s₁]``, the constraint force in a static contact is
f = s₀ δ / ((1 − d) Â), and its damping s₁ / ((1 − d) Â), where Â is MuJoCo's
approximation of the inverse effective mass of the contact, computed once from the
model at ``qpos0`` (``body_invweight0`` of the tip's body, [1/kg]). So a physical
stiffness K [N/m] and damping D [N s/m] are

    s₀ = K (1 − d) Â,    s₁ = D (1 − d) Â,

whatever the arm's configuration (Â is a constant of the model, not the real
effective mass). The contact then behaves as kdgc's spring-damper on a tip whose
effective mass is raised by the factor 1/(1 − d_eff), d_eff = A d / (A d + (1 − d) Â)
with A the true inverse effective mass: a small d (default 1e-3) keeps that under 2 %
on the shipped arms.

**Friction**: with μ > 0 the contact has three dimensions and an elliptic cone
(``condim = 3``, ``friction = μ``). MuJoCo's friction is soft as well: below the
cone it is a damper f_t = c v_t [N], with c = s₁,f / ((1 − d) Â) set by
``solreffriction = [−1, −s₁,f]``; above, Coulomb's μ f_n. By default
c = :data:`FRICTION_DAMPING_RATIO` · D. MuJoCo's own choice, friction rows with the
normal's ``solref`` (c = D), makes its soft cone push the paper's tip off the wall
while it slides fast (a normal force ≈ 0.84 μ c ‖v_t‖ that kdgc's contact does not
have); half of it does not, and still reaches μ f_n at the shipped runs' slide
speeds. A stiffer c (closer to kdgc's regularised friction, slope μ f_n / v_s) makes
the hybrid law's feed-through of the measured friction bounce the tip at the start
(docs/mujoco.md).

**The force handed to the controller** is MuJoCo's contact force between the tip
sphere and the surface, turned into kdgc's convention: the force the robot applies
on the environment [N], world axes, and for the "pose" task its moment about the tip
point [N m] (docs/conventions.md §1).
"""

from __future__ import annotations

import numpy as np

#: impedance d of MuJoCo's contact (solimp = [d, d, …]): small keeps the tip's mass
DEFAULT_IMPEDANCE = 1e-3
#: MuJoCo's friction damping c below the cone, as a fraction of the contact's damping D
FRICTION_DAMPING_RATIO = 0.5


def contact_params(contact, inv_weight: float, impedance: float = DEFAULT_IMPEDANCE,
                   friction_damping: float | None = None) -> dict:
    """MuJoCo parameters of a :class:`~kdgc.SpringDamperContact`.

    Args:
        contact: the kdgc contact (stiffness K [N/m], damping D [N s/m], friction μ,
            slip speed v_s [m/s]).
        inv_weight: Â, MuJoCo's inverse effective mass of the contact [1/kg].
        impedance: d ∈ (0, 1) (see the module doc).
        friction_damping: c [N s/m] of MuJoCo's friction below the cone (None:
            FRICTION_DAMPING_RATIO · D).

    Returns:
        dict with "solref", "solimp", "condim", and with friction "mu", "solreffriction".
    """
    scale = (1.0 - impedance) * inv_weight
    params = {"solref": [-contact.stiffness * scale, -contact.damping * scale],
              "solimp": [impedance, impedance, 1e-3, 0.5, 2.0],
              "condim": 1}
    if contact.friction > 0:
        c = (FRICTION_DAMPING_RATIO * contact.damping if friction_damping is None
             else friction_damping)
        params.update(condim=3, mu=contact.friction, solreffriction=[-1.0, -c * scale])
    return params


def robot_force(mj, mjm, mjd, contact_id: int, tip_geom: int) -> tuple[np.ndarray, np.ndarray]:
    """(force the robot applies (3,) [N], contact point (3,) [m]), world axes, of one
    MuJoCo contact involving the tip geom (``mj``: the mujoco module)."""
    f6 = np.zeros(6)
    mj.mj_contactForce(mjm, mjd, contact_id, f6)
    con = mjd.contact[contact_id]
    frame = con.frame.reshape(3, 3)  # rows: normal (geom1 → geom2), two tangents
    on_geom2 = frame.T.dot(f6[:3])   # the force geom1 applies on geom2
    # the robot applies on the environment minus the force the environment applies on it
    f = -on_geom2 if con.geom[1] == tip_geom else on_geom2
    return f, con.pos.copy()
