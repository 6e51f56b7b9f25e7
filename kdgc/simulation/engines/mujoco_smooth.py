"""The tip's contact with a :class:`~kdgc.HeightField` in MuJoCo, from the smooth surface.

**Why.** MuJoCo's height field is a union of triangular prisms, and its narrow phase
for a sphere against it (``mjc_ConvexHField``) makes one contact per prism the
sphere overlaps. Where the tip crosses a facet's edge it touches two to six prisms:
each contact is a full-stiffness soft constraint, so the normal force jumps (6.6 to
20 N for 10 N pressed on a *flat* height field), and a prism's side wall can push the
tip sideways; the normal is a facet's, off the smooth one by about κ · spacing / 2.

**What.** For the height fields the MuJoCo engine builds, the narrow phase of the
pair (height field, tip sphere) is replaced by one that asks kdgc's surface: one
contact at the tip point p, with the penetration kdgc's own contact takes,
δ = φ(p)/‖∇φ(p)‖ [m] (MuJoCo's ``dist`` = −δ), and the normal ∇φ/‖∇φ‖ (MuJoCo's normal
points out of the material, from the height field to the tip: −∇φ/‖∇φ‖). Everything
else is MuJoCo's: the soft constraint and its parameters (the same ``solref``,
``solimp`` and friction as any of the engine's contacts,
:mod:`~kdgc.simulation.engines.mujoco_contact`), the friction cone, the constraint
solver, the integrator. The contact acts at the tip point (kdgc's contact point; MuJoCo's
own contacts sit midway between the surfaces, 0.05 mm away at 0.1 mm depth). The height
field geom stays in the model, drawn; as with MuJoCo's own, there is no contact off its
region (and a step beyond, :meth:`kdgc.HeightField.grid`).

**How.** MuJoCo dispatches its narrow phase through a global table of C function
pointers, ``mjCOLLISIONFUNC[type1][type2]`` (``mujoco.h``, exported by
``libmujoco``). :func:`install` puts a ctypes function in the (height field, sphere)
entry once per process; it serves the pairs :func:`register` names and hands every
other pair, of any model, to MuJoCo's own function, so a model kdgc did not build
behaves as before. The function reads the tip's position from the ``mujoco.MjData``
the engine made (:func:`new_data`); a data made otherwise from a registered model
(``mujoco.MjData(model)``) gets MuJoCo's own prisms, and :func:`fallbacks` counts such
calls. The layout of ``mjPreContact`` (every declaration in it), the signature of
``mjfCollision`` and mjtNum's precision are read from the installed MuJoCo before the
table is touched: a MuJoCo whose ABI differs is refused with
``MuJoCo(height_field="facets")`` as the way out. The function lets no exception out
into MuJoCo (a surface's error, a KeyboardInterrupt: kept, and raised by the engine after
MuJoCo's step, :func:`check`); the entry survives a reload of this module (its state is
kept on the ``mujoco`` module) and is given back to MuJoCo's function at exit.
"""

from __future__ import annotations

import atexit
import ctypes
import glob
import os
import re
import threading
import weakref

import numpy as np

from kdgc.errors import ConfigurationError

#: the fields of mjPreContact this module writes, as the installed header must declare
#: them (name, number of mjtNum)
PRECONTACT_FIELDS = (("dist", 1), ("pos", 3), ("normal", 3), ("tangent", 3))


class PreContact(ctypes.Structure):
    """MuJoCo's ``mjPreContact`` (``mjdata.h``): what a narrow-phase function fills."""

    _fields_ = [(name, ctypes.c_double * n if n > 1 else ctypes.c_double)
                for name, n in PRECONTACT_FIELDS]


#: mjfCollision: int (const mjModel*, mjData*, mjPreContact*, int g1, int g2, mjtNum margin)
COLLISION = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p,
                             ctypes.POINTER(PreContact), ctypes.c_int, ctypes.c_int,
                             ctypes.c_double)

def _shared() -> dict:
    """The module's state, kept on the ``mujoco`` module: a reload of this module (Jupyter's
    autoreload) finds the table entry it installed, the function there and the registries
    that function reads, instead of wrapping its own trampoline as MuJoCo's function.
    (Without mujoco installed, a state of its own: nothing can be installed then, and
    kdgc still imports, as kdgc.simulation.engines.mujoco_model lets it.)"""
    try:
        import mujoco as mj
    except ImportError:  # pragma: no cover - exercised only on a broken install
        mj = None
    home = {} if mj is None else mj.__dict__
    return home.setdefault("_kdgc_smooth_height_field", {
        "lock": threading.Lock(),
        "state": {},  # "table", "index", "original", "function" once installed
        "models": {},  # model address → {(height field geom, tip geom): (surface, box)}
        "errors": {},  # model address → the first error raised in the narrow phase
        "datas": weakref.WeakValueDictionary(),  # data address → its mujoco.MjData
        "fallbacks": [0],
    })


_SHARED = _shared()
_lock, _state = _SHARED["lock"], _SHARED["state"]
_models, _errors, _datas = _SHARED["models"], _SHARED["errors"], _SHARED["datas"]
_fallbacks = _SHARED["fallbacks"]


def _header_errors(include: str) -> list[str]:
    """What in the installed headers differs from the ABI this module assumes."""
    errors = []
    try:
        with open(os.path.join(include, "mjdata.h")) as fh:
            data_h = fh.read()
        with open(os.path.join(include, "mujoco.h")) as fh:
            mujoco_h = fh.read()
    except OSError as exc:
        return [f"its headers cannot be read ({exc})"]
    body = re.search(r"typedef struct mjPreContact_\s*\{(.*?)\}\s*mjPreContact;", data_h, re.S)
    declared = [] if body is None else [  # every declaration, whatever its type
        (m.group(1), m.group(2), int(m.group(3) or 1))
        for m in re.finditer(r"(\w+)\s+(\w+)\s*(?:\[(\d+)\])?\s*;",
                             re.sub(r"//[^\n]*", "", body.group(1)))]
    expected = [("mjtNum", name, n) for name, n in PRECONTACT_FIELDS]
    if declared != expected:
        errors.append(f"mjPreContact declares {declared or 'nothing'}, not {expected}")
    signature = re.search(r"typedef int \(\*mjfCollision\)\((.*?)\);", data_h, re.S)
    if signature is None or re.sub(r"\s+", " ", signature.group(1)).strip() != (
            "const mjModel* m, mjData* d, mjPreContact* con, int g1, int g2, mjtNum margin"):
        errors.append("mjfCollision's signature differs")
    if "mjfCollision mjCOLLISIONFUNC[mjNGEOMTYPES][mjNGEOMTYPES]" not in mujoco_h:
        errors.append("mjCOLLISIONFUNC is not declared as mjfCollision[mjNGEOMTYPES]"
                      "[mjNGEOMTYPES]")
    return errors


def _library(root: str):
    """MuJoCo's shared library in the package's folder (Linux, macOS, Windows names)."""
    names = sorted(glob.glob(os.path.join(root, "libmujoco.so*"))) + sorted(
        glob.glob(os.path.join(root, "libmujoco*.dylib"))) + sorted(
        glob.glob(os.path.join(root, "mujoco.dll")))
    for name in names:
        try:
            return ctypes.CDLL(name), name
        except OSError:
            continue
    raise OSError(f"no loadable libmujoco in {root} (looked for libmujoco.so*, "
                  f"libmujoco*.dylib, mujoco.dll)")


def install() -> None:
    """Put the smooth narrow phase in MuJoCo's (height field, sphere) entry, once per
    process (idempotent, thread-safe, and a reload of this module keeps the first
    install); the entry is given back to MuJoCo's own function at exit.

    Raises:
        ConfigurationError: the installed MuJoCo's ABI (headers, library, mjtNum's
            precision) is not the one this module was written for; the message says what
            differs and how to go on.
    """
    with _lock:
        if _state:
            return
        import mujoco as mj

        root = os.path.dirname(mj.__file__)
        errors = _header_errors(os.path.join(root, "include", "mujoco"))
        probe = mj.MjData(mj.MjModel.from_xml_string("<mujoco/>"))
        if probe.qpos.dtype != np.float64:  # (a build with mjUSESINGLE)
            errors.append(f"its mjtNum is {probe.qpos.dtype}, not double")
        lib = table = None
        n = int(mj.mjtGeom.mjNGEOMTYPES)
        if not errors:
            try:
                lib, path = _library(root)
                table = (ctypes.c_void_p * (n * n)).in_dll(lib, "mjCOLLISIONFUNC")
            except (OSError, ValueError, AttributeError) as exc:
                errors.append(f"its library does not give mjCOLLISIONFUNC ({exc})")
        if errors:
            raise ConfigurationError(
                f"the MuJoCo engine's smooth height-field contact cannot be installed on "
                f"mujoco {mj.__version__}: {'; '.join(errors)}; give "
                f"kdgc.MuJoCo(height_field='facets') to use MuJoCo's own height field "
                f"(its facets make the force jump at their edges, docs/mujoco.md)")
        index = int(mj.mjtGeom.mjGEOM_HFIELD) * n + int(mj.mjtGeom.mjGEOM_SPHERE)
        address = table[index]
        original = COLLISION(address)
        function = COLLISION(_collide)
        _state.update(table=table, index=index, original=original, function=function,
                      library=lib, address=address)
        table[index] = ctypes.cast(function, ctypes.c_void_p).value
        atexit.register(_uninstall)


def _uninstall() -> None:
    """Give the (height field, sphere) entry back to MuJoCo's own function (at exit: the
    ctypes function is freed with the interpreter)."""
    with _lock:
        if _state:
            _state["table"][_state["index"]] = _state["address"]
            _state.clear()


def installed() -> bool:
    """Whether :func:`install` has put the smooth narrow phase in MuJoCo's table."""
    return bool(_state)


def register(mjm, pairs: dict) -> None:
    """Serve the pairs ``{(height field geom id, tip geom id): kdgc surface}`` of the
    model ``mjm`` (a ``mujoco.MjModel``) from the surfaces; forgotten with the model.
    Installs the narrow phase first (:func:`install`)."""
    if not pairs:
        return
    install()
    key = mjm._address
    with _lock:
        _models[key] = {pair: (surface, _box(surface)) for pair, surface in pairs.items()}
    weakref.finalize(mjm, _forget, key)


def _box(surface):
    """(x_min, x_max, y_min, y_max) [m], world, where the engine builds a HeightField (its
    region and a step beyond: HeightField.grid), or None for a surface without one."""
    region, step = getattr(surface, "region", None), getattr(surface, "spacing", 0.0)
    if region is None:
        return None
    (x0, x1), (y0, y1) = region
    return (x0 - step, x1 + step, y0 - step, y1 + step)


def _forget(key: int) -> None:
    _models.pop(key, None)
    _errors.pop(key, None)


def check(mjm) -> None:
    """Raise the error a registered surface raised in the narrow phase of ``mjm`` since
    the last check (MuJoCo's step cannot carry it: the contact was dropped there).

    Raises:
        ConfigurationError: the surface's message.
        BaseException: a KeyboardInterrupt or SystemExit caught in the narrow phase, as
            it came.
    """
    exc = _errors.pop(mjm._address, None)
    if exc is not None and not isinstance(exc, Exception):
        raise exc  # (a KeyboardInterrupt, a SystemExit: as it came)
    if exc is not None:
        raise ConfigurationError(
            f"the MuJoCo engine's smooth height field could not evaluate the surface at "
            f"the tip: {exc}; the surface's callables must be defined (finite) wherever "
            f"the tip goes in its region") from exc


def new_data(mjm):
    """A ``mujoco.MjData`` of ``mjm`` whose registered pairs the surfaces serve."""
    import mujoco as mj

    data = mj.MjData(mjm)
    if mjm._address in _models:
        _datas[data._address] = data
    return data


def fallbacks() -> int:
    """How many calls on a registered pair went to MuJoCo's own prisms because the data
    was not made by :func:`new_data` (since the process started)."""
    return _fallbacks[0]


def contact(surface, p: np.ndarray):
    """(dist [m], normal (3,) out of the material, world) of the tip point ``p`` (3,) [m],
    world frame, against ``surface``: dist = −φ(p)/‖∇φ(p)‖ (negative: penetration)."""
    phi = float(surface._phi(p)[0])
    grad = surface._jacobian(p)[0]
    norm = float(np.sqrt(grad.dot(grad)))
    return -phi / norm, -grad / norm


def _collide(m, d, con, g1, g2, margin):
    """The narrow phase of the (height field g1, sphere g2) entry (MuJoCo orders a pair
    by geom type: the height field comes first, and the normal points from it to the
    sphere). It never lets an exception out (ctypes would print it and hand MuJoCo an
    undefined contact count): any, a KeyboardInterrupt included, is kept for
    :func:`check` and the call makes no contact."""
    try:
        pairs = _models.get(m)
        served = None if pairs is None else pairs.get((g1, g2))
        if served is None:
            return _state["original"](m, d, con, g1, g2, margin)
        data = _datas.get(d)
        if data is None:
            _fallbacks[0] += 1
            return _state["original"](m, d, con, g1, g2, margin)
        surface, box = served
        p = data.geom_xpos[g2]
        if box is not None and not (box[0] <= p[0] <= box[1] and box[2] <= p[1] <= box[3]):
            return 0  # off the height field's region: MuJoCo has no surface there
        dist, normal = contact(surface, p)
        if not dist < margin:
            return 0
        out = con[0]
        out.dist = dist
        for i in range(3):
            out.pos[i] = p[i]  # the tip point, where kdgc's own contact acts
            out.normal[i] = normal[i]
            out.tangent[i] = 0.0  # MuJoCo completes the frame from the normal
        return 1
    except BaseException as exc:  # noqa: BLE001 (kept for check(), raised after the step)
        _errors.setdefault(m, exc)
        return 0
