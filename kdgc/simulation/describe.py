"""What a run is, in words, from what its result carries: the robot, the law, the surface
and the run's name (the figures' titles and the replays' captions read it)."""

from __future__ import annotations

import numpy as np

#: the controller laws, as the figure titles name them
LAW_NAMES = {"hybrid": "hybrid position/force control", "impedance": "impedance control",
             "osc": "operational-space hybrid control"}

def run_law(res) -> str | None:
    """The run's law (a key of :data:`LAW_NAMES`): ``res.meta["law"]``, which
    :func:`kdgc.simulate` records from the controller's ``law``; for results saved before it
    did, ``meta["kind"]`` or ``meta["controller"]``, else the law-specific diagnostics; None
    when nothing tells."""
    for key in ("law", "kind", "controller"):
        law = res.meta.get(key)
        if law in LAW_NAMES:
            return law
    D = res.diagnostics or {}
    if "e_F" in D:
        return "impedance"
    if any(k in D for k in ("in_contact", "rdot_F", "f_d")):
        return "hybrid"
    return None


def _num(x) -> str:
    x = float(x)
    s = f"{0.0 if abs(x) < 1e-9 else x:.3g}"  # (round-off such as -2.7e-16 reads as 0)
    return "0" if s == "-0" else s


def _vec(v) -> str:
    return "(" + ", ".join(_num(x) for x in np.ravel(v)) + ")"


def describe_surface(surface) -> str | None:
    """A short description of a kdgc surface (its kind, placement and material side)."""
    from kdgc.surfaces import Cylinder, HeightField, ImplicitSurface, Intersection, Plane, Sphere

    if surface is None:
        return None
    if isinstance(surface, Plane):
        n = np.asarray(surface.normal, dtype=float)
        axis = np.flatnonzero(np.abs(n) > 1 - 1e-12)
        if axis.size == 1:
            i = int(axis[0])
            name = "xyz"[i] if n.size <= 3 else f"p{i}"
            val = _num(surface.point[i])
            side = ">" if n[i] > 0 else "<"
            return f"plane {name} = {val} m (material at {name} {side} {val} m)"
        return f"plane through {_vec(surface.point)} m, normal {_vec(n)}"
    if isinstance(surface, Sphere):
        kind = "disc" if surface.dim == 2 else "sphere"
        side = "material inside" if surface.inside else "material outside"
        return (f"{kind} of radius {_num(surface.radius)} m at {_vec(surface.center)} m "
                f"({side})")
    if isinstance(surface, Cylinder):
        side = "material inside" if surface.inside else "material outside"
        return (f"cylinder of radius {_num(surface.radius)} m, axis {_vec(surface.axis)} "
                f"through {_vec(surface.point)} m ({side})")
    if isinstance(surface, Intersection):
        parts = [describe_surface(s) or type(s).__name__ for s in surface.surfaces]
        return " ∩ ".join(parts)
    if isinstance(surface, HeightField):
        (x0, x1), (y0, y1) = surface.region
        return (f"height field z = h(x, y) over x in [{_num(x0)}, {_num(x1)}] m, y in "
                f"[{_num(y0)}, {_num(y1)}] m (material {surface.material})")
    if isinstance(surface, ImplicitSurface):
        return f"implicit surface ({surface.k} constraint{'s' if surface.k > 1 else ''})"
    return type(surface).__name__


def _describe_robot(res) -> str | None:
    robot = getattr(res, "robot", None)
    name = getattr(robot, "name", None) or res.meta.get("robot")
    if not name:
        return None
    task = getattr(robot, "task", None) or res.meta.get("task")
    nv = res.v.shape[1] if np.ndim(res.v) == 2 else None
    extra = [f"{nv} joints"] if nv else []
    if task:
        extra.append(f"task {task}")
    return f"{name} ({', '.join(extra)})" if extra else str(name)


def describe_run(res) -> list[str]:
    """The parts of a run's description, from what the result carries: robot, law,
    surface, the Ė ablation flag and the run's name (``res.meta["experiment"]``)."""
    parts = []
    robot = _describe_robot(res)
    if robot:
        parts.append(robot)
    law = run_law(res)
    if law:
        law_txt = LAW_NAMES[law]
        if res.meta.get("use_Edot") is False:
            law_txt += " without the Ė terms (ablation)"
        parts.append(law_txt)
    surface = describe_surface(getattr(res, "surface", None))
    if surface:
        parts.append(surface)
    if res.meta.get("experiment"):
        parts.append(f"run {res.meta['experiment']}")
    return parts


