"""Reading and validating URDF files before Pinocchio sees them.

Pinocchio's URDF parser reports a malformed file with terse messages (or not at
all); kdgc first parses the XML strictly, then lets ``yourdfpy`` validate the
robot description, so a bad file gets a readable reason.

A file that passes every check, with no warning, is remembered by its content (its
SHA-256, with the versions of kdgc and yourdfpy): in this process, and as an empty file
in the verdict cache on disk (:func:`cache_dir`), so that the next process that loads
the same URDF skips yourdfpy, whose import (with trimesh and SciPy) takes 0.7 s of
every ``kdgc`` command, notebook kernel and sweep worker. The cheap checks (the file,
its XML, its root) run every time; a changed file is a new content and is validated
again; a file that fails or warns is never remembered.
"""

from __future__ import annotations

import hashlib
import logging
import os
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from kdgc.errors import URDFError

#: joint types that move (and so need a non-zero <axis>)
MOVABLE_TYPES = ("revolute", "continuous", "prismatic")
#: the checks' revision, part of a verdict's key: change it when the checks change
CHECKS = 1
#: the verdicts of this process (keys of :func:`_verdict`)
_VALID: set[str] = set()


def cache_dir() -> Path:
    """The folder of kdgc's caches on disk: ``$KDGC_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/kdgc``, else ``~/.cache/kdgc`` (it is made when first written; where
    it cannot be, nothing is cached)."""
    env = os.environ.get("KDGC_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base).expanduser() / "kdgc"


def _verdict(data: bytes) -> str:
    """The key of a URDF's verdict: its content with the checks' versions."""
    from importlib.metadata import PackageNotFoundError, version

    from kdgc._version import __version__

    try:
        checker = version("yourdfpy")
    except PackageNotFoundError:  # (no yourdfpy: the validation says so below)
        checker = "none"
    h = hashlib.sha256(data)
    h.update(f"\0kdgc {__version__} yourdfpy {checker} checks {CHECKS}".encode())
    return h.hexdigest()


def _validated(key: str) -> bool:
    """Whether the URDF of ``key`` passed every check before (this process or the cache)."""
    if key in _VALID:
        return True
    try:
        known = (cache_dir() / "urdf-valid" / key).is_file()
    except OSError:
        return False
    if known:
        _VALID.add(key)
    return known


def _remember(key: str) -> None:
    """Keep the verdict of a URDF that passed every check (the disk's copy where it can)."""
    _VALID.add(key)
    try:
        folder = cache_dir() / "urdf-valid"
        folder.mkdir(parents=True, exist_ok=True)
        (folder / key).touch()
    except OSError:  # a read-only home, ...: this process remembers it still
        pass


def as_path(path) -> Path:
    """``path`` (str, bytes or os.PathLike) as a Path; anything else is a URDFError."""
    if isinstance(path, bytes):
        try:
            path = os.fsdecode(path)
        except UnicodeDecodeError as exc:
            raise URDFError(path, f"the file name is not valid text ({exc}); pass a str "
                                  "or a pathlib.Path") from exc
    if not isinstance(path, str | os.PathLike):
        raise URDFError(path, f"the path must be a file name (str or pathlib.Path), got "
                              f"{type(path).__name__}; pass the path of the .urdf file")
    try:
        return Path(path).expanduser()
    except (TypeError, ValueError, RuntimeError) as exc:  # e.g. os.PathLike returning None
        raise URDFError(path, f"is not a usable file name ({exc}); pass the path of the "
                              ".urdf file as a str or pathlib.Path") from exc


def mimic_joints(path) -> dict[str, str]:
    """The joints of a (validated) URDF that carry a ``<mimic>`` tag: name → mimicked joint."""
    root = ET.parse(as_path(path)).getroot()
    out = {}
    for joint in root.iter("joint"):
        mimic = joint.find("mimic")
        if mimic is not None:
            out[joint.get("name")] = mimic.get("joint")
    return out


def validate_urdf(path) -> Path:
    """Check that ``path`` is a readable, well-formed and complete URDF.

    Args:
        path: file name of the URDF.

    Returns:
        The resolved path.

    Raises:
        URDFError: not a file name, missing file, XML syntax error (with line and
            column), a description that ``yourdfpy`` rejects (missing ``<limit>``, a
            joint naming an unknown link, ...), a ``<mimic>`` naming a joint that does
            not exist, a moving joint with a zero ``<axis>``, or a link with a negative
            or non-finite mass or inertia (an inertia matrix that is not positive
            semi-definite only gives a warning).
    """
    p = as_path(path)
    try:
        exists = p.exists()
    except (OSError, ValueError) as exc:  # e.g. a NUL character in the name
        raise URDFError(p, f"cannot be accessed ({exc}); check the path") from exc
    if not exists:
        raise URDFError(p, "file does not exist; check the path (relative paths are "
                           f"taken from the working directory {Path.cwd()})")
    if not p.is_file():
        raise URDFError(p, "is a directory, not a URDF file")
    try:
        data = p.read_bytes()
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        line, col = exc.position
        raise URDFError(p, f"XML syntax error at line {line}, column {col}: {exc}") from exc
    except OSError as exc:
        raise URDFError(p, f"cannot be read: {exc}") from exc
    if root.tag != "robot":
        raise URDFError(p, f"the root element is <{root.tag}>, a URDF needs <robot>")
    if root.find("link") is None:
        raise URDFError(p, "the robot has no <link>")
    key = _verdict(data)
    if _validated(key):  # this content passed every check below before, with no warning
        return p.resolve()
    import yourdfpy

    log = logging.getLogger("yourdfpy")
    level = log.level
    log.setLevel(logging.CRITICAL)  # yourdfpy logs what validate() returns anyway
    try:
        urdf = yourdfpy.URDF.load(str(p), build_scene_graph=False, load_meshes=False)
        ok = urdf.validate()
    except Exception as exc:  # yourdfpy raises many unrelated types
        raise URDFError(p, f"yourdfpy could not read the robot: {exc}") from exc
    finally:
        log.setLevel(level)
    if not ok:
        reasons = "; ".join(f"{type(e).__name__}: {e}" for e in urdf._errors)
        raise URDFError(p, f"invalid robot description ({reasons})")
    links = {link.name for link in urdf.robot.links}
    for joint in urdf.robot.joints:
        for role, link in (("parent", joint.parent), ("child", joint.child)):
            if link not in links:
                raise URDFError(
                    p, f"joint '{joint.name}' names {role} link '{link}', which is not defined"
                )
    children = [j.child for j in urdf.robot.joints]
    dup = sorted({c for c in children if children.count(c) > 1})
    if dup:
        raise URDFError(p, f"links {dup} have more than one parent joint; a URDF must be a tree")
    roots = sorted(links - set(children))
    if len(roots) != 1:
        raise URDFError(
            p, f"the robot must have exactly one root link, found {len(roots)}: {roots}; "
               "connect them with joints"
        )
    _check_joints(p, urdf.robot.joints)
    if not _check_inertials(p, urdf.robot.links):
        _remember(key)
    return p.resolve()


def _check_joints(p: Path, joints) -> None:
    """Mimic tags name existing joints; moving joints have a finite, non-zero axis."""
    names = [j.name for j in joints]
    for joint in joints:
        mimic = getattr(joint, "mimic", None)
        if mimic is not None:
            if mimic.joint not in names or mimic.joint == joint.name:
                raise URDFError(
                    p, f"joint '{joint.name}' mimics joint '{mimic.joint}', which "
                       f"{'is itself' if mimic.joint == joint.name else 'is not defined'}; "
                       f"fix <mimic joint=...> (joints: {', '.join(names)}) or remove the tag"
                )
            for attr in ("multiplier", "offset"):
                val = getattr(mimic, attr, None)
                if val is not None and not np.isfinite(val):
                    raise URDFError(p, f"joint '{joint.name}': <mimic {attr}=...> is {val}; "
                                       "give a finite number")
        if joint.type in MOVABLE_TYPES:
            axis = np.asarray(joint.axis if joint.axis is not None else (1.0, 0.0, 0.0),
                              dtype=float)
            if not np.all(np.isfinite(axis)) or not np.linalg.norm(axis) > 1e-12:
                raise URDFError(
                    p, f"{joint.type} joint '{joint.name}' has the axis "
                       f"xyz=\"{' '.join(f'{a:g}' for a in axis)}\", which does not define a "
                       "direction; give a non-zero <axis xyz=...> (e.g. \"0 0 1\")"
                )


def _check_inertials(p: Path, links) -> bool:
    """Every <inertial> has a finite mass >= 0 and a finite inertia (warn if it is not
    positive semi-definite); returns whether it warned."""
    warned = False
    for link in links:
        inertial = link.inertial
        if inertial is None:
            continue
        mass = float(inertial.mass) if inertial.mass is not None else 0.0
        if not np.isfinite(mass) or mass < 0.0:
            raise URDFError(
                p, f"link '{link.name}' has the mass {mass:g} kg; a mass must be a finite "
                   "number >= 0 [kg]: fix <mass value=...> in its <inertial>"
            )
        if inertial.inertia is None:
            continue
        inertia = np.asarray(inertial.inertia, dtype=float)
        if not np.all(np.isfinite(inertia)):
            raise URDFError(p, f"link '{link.name}' has a non-finite <inertia>; give finite "
                               "ixx ... izz [kg m²]")
        eig = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
        if eig[0] < -1e-9 * max(1e-12, abs(eig[-1])):
            # published URDFs carry such rounding artefacts on tiny links; the robot
            # checks that the joint-space inertia M stays positive definite
            warnings.warn(
                f"{p.name}: link '{link.name}' has an inertia matrix with a negative "
                f"eigenvalue ({eig[0]:.3g} kg m²), which no body has; fix its <inertia> "
                "(the principal moments must be >= 0)", stacklevel=3,
            )
            warned = True
    return warned
