"""Reading and validating URDF files before Pinocchio sees them.

Pinocchio's URDF parser reports a malformed file with terse messages (or not at
all); kdgc first parses the XML strictly, then lets ``yourdfpy`` validate the
robot description, so a bad file gets a readable reason.
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from pathlib import Path

from .errors import URDFError


def validate_urdf(path) -> Path:
    """Check that ``path`` is a readable, well-formed and complete URDF.

    Args:
        path: file name of the URDF.

    Returns:
        The resolved path.

    Raises:
        URDFError: missing file, XML syntax error (with line and column), or a
            description that ``yourdfpy`` rejects (missing ``<limit>``, a joint
            naming an unknown link, ...).
    """
    p = Path(path).expanduser()
    if not p.exists():
        raise URDFError(p, "file does not exist; check the path (relative paths are "
                           f"taken from the working directory {Path.cwd()})")
    if not p.is_file():
        raise URDFError(p, "is a directory, not a URDF file")
    try:
        root = ET.parse(p).getroot()
    except ET.ParseError as exc:
        line, col = exc.position
        raise URDFError(p, f"XML syntax error at line {line}, column {col}: {exc}") from exc
    except OSError as exc:
        raise URDFError(p, f"cannot be read: {exc}") from exc
    if root.tag != "robot":
        raise URDFError(p, f"the root element is <{root.tag}>, a URDF needs <robot>")
    if root.find("link") is None:
        raise URDFError(p, "the robot has no <link>")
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
    return p.resolve()
