"""The plants :func:`kdgc.simulate` runs a controller on (``engine=``).

* ``"kdgc"`` (default): kdgc's own simulator, RK4 on Pinocchio's forward dynamics
  with a :class:`~kdgc.SpringDamperContact` at the tip (:mod:`kdgc.plant`).
* ``"mujoco"`` or :class:`MuJoCo` (options): a MuJoCo model of the same arm, with
  MuJoCo's own contact solver (:mod:`kdgc.engines.mujoco_plant`, docs/mujoco.md).

Both return the same :class:`~kdgc.SimulationResult`.
"""

from __future__ import annotations

from ..errors import ConfigurationError
from .mujoco_plant import ModelMismatch, MuJoCo, MujocoPlant, check_dynamics

ENGINES = ("kdgc", "mujoco")


class Kdgc:
    """kdgc's own engine (:class:`kdgc.plant.Plant`); ``engine="kdgc"``."""

    name = "kdgc"

    def plant(self, robot, contact, dt: float, substeps: int):
        """The :class:`kdgc.plant.Plant` of one run."""
        from ..plant import Plant

        return Plant(robot, contact)

    def describe(self) -> dict:
        """The options, JSON-serialisable (kept in ``SimulationResult.meta``)."""
        return {"engine": "kdgc"}

    def __repr__(self):
        return "Kdgc()"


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


__all__ = ["ENGINES", "Kdgc", "ModelMismatch", "MuJoCo", "MujocoPlant", "check_dynamics",
           "resolve"]
