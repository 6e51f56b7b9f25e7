"""The plants :func:`kdgc.simulate` runs a controller on (``engine=``).

* ``"kdgc"`` (default): kdgc's own simulator, RK4 on Pinocchio's forward dynamics
  with a :class:`~kdgc.SpringDamperContact` at the tip (:mod:`kdgc.simulation.engines.kdgc_engine`).
* ``"mujoco"`` or :class:`MuJoCo` (options): a MuJoCo model of the same arm, with
  MuJoCo's own contact solver (:mod:`kdgc.simulation.engines.mujoco_plant`, docs/mujoco.md).

Both return the same :class:`~kdgc.SimulationResult`.
"""

from __future__ import annotations

from kdgc.errors import ConfigurationError
from kdgc.simulation.engines.kdgc_engine import Kdgc, Plant
from kdgc.simulation.engines.mujoco_plant import ModelMismatch, MuJoCo, MujocoPlant, check_dynamics

ENGINES = ("kdgc", "mujoco")


def resolve(engine):
    """The engine object of ``engine``: a name of :data:`ENGINES` or an engine object.

    Raises:
        ConfigurationError: an unknown name or object.
    """
    if isinstance(engine, str):
        if engine == "kdgc":
            return Kdgc()
        if engine == "mujoco":
            return MuJoCo()
    elif isinstance(engine, Kdgc | MuJoCo):
        return engine
    raise ConfigurationError(
        f"unknown engine {engine!r}; choose 'kdgc' (kdgc's own simulator), 'mujoco' "
        f"(MuJoCo's contacts) or give kdgc.MuJoCo(...) options")


__all__ = ["ENGINES", "Kdgc", "Plant", "ModelMismatch", "MuJoCo", "MujocoPlant", "check_dynamics",
           "resolve"]
