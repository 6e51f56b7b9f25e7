"""COLLADA (.dae) meshes for meshcat pages: binary :func:`mesh_parts` (what kdgc sends),
compact text :func:`compact_dae` (its fallback).

Why. meshcat's viewer (0.3.x) loads a ``.dae`` with three.js' ColladaLoader and
then merges every mesh of the file into one geometry (``merge_geometries`` in
its ``index.js``). A COLLADA ``<geometry>`` with several primitives (several
``<triangles>`` of different materials, as in the UR5's visual meshes) becomes
a three.js mesh with an *array* of materials, and the merge puts that array as
one entry of the merged material list: three.js cannot draw such a group, so
those parts are missing from the picture and the rest of the link seems to
float apart (the parts that are drawn are in the right place). The files
themselves are also verbose: the Panda's ten visual meshes are 10.5 MB of XML
text, embedded base64 in every page.

What. :func:`compact_dae` rewrites a file as an equivalent COLLADA document
that the viewer draws whole: one geometry per primitive (so every material is
drawn), the node transforms of the scene graph and the ``<unit>`` applied to
the vertices, positions as integers on a grid of 1/9999 of the mesh's size
(≤ 0.1 mm for a 1 m part) with the scale in the node's matrix, normals as
small integers (≤ 1.5° off; the viewer normalises them), vertices and
normals de-duplicated. The materials (``library_effects``,
``library_materials``) are kept as they are. Anything it does not handle
(textures, vertex colours, skinning, triangle strips or fans, ``lookat`` /
``skew`` transforms) returns None, and the original file is used.

Smaller still, :func:`mesh_parts` reads a file the same way and gives one
:class:`Part` per primitive: vertex / index arrays (file units applied) and the
three.js material that the viewer's ColladaLoader would build from the file's
effect (Phong / Lambert / basic; diffuse, specular, shininess, emission,
transparency, double-sided). :class:`MeshParts` sends them as one three.js group
of meshes, the arrays as binary msgpack buffers (about a fifth of the DAE text).
Where the file's normals are its triangles' own (flat shading, as in the Panda's
meshes) no normals are sent: corners are merged and the material is
``flatShading`` (three.js computes the same normals per pixel); other primitives
(smooth normals, as in the UR5's) keep theirs. It returns None where
:func:`compact_dae` would, and for a primitive with no material.

Lengths in m.
"""

from __future__ import annotations

import math
import os
import uuid
import xml.etree.ElementTree as ET

import meshcat.geometry as mg
import numpy as np
import umsgpack

#: positions are stored as integers 0 … POSITION_STEPS along the mesh's largest extent
POSITION_STEPS = 9999
#: normals are stored as integer vectors of about this length
NORMAL_STEPS = 20

_CACHE: dict[tuple, str | None] = {}


class Unsupported(Exception):
    """A COLLADA feature :func:`compact_dae` does not convert (the original is used)."""


def _local_name(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _floats(text) -> np.ndarray:
    return np.array((text or "").split(), dtype=float)


def _ints(text) -> np.ndarray:
    return np.array((text or "").split(), dtype=np.int64)


def _ref(url: str | None) -> str:
    if not url or not url.startswith("#"):
        raise Unsupported(f"external or missing reference {url!r}")
    return url[1:]


def _node_matrix(node) -> np.ndarray:
    """The node's local transform (4, 4), its transform elements in document order."""
    M = np.eye(4)
    for el in node:
        tag = el.tag
        if tag == "matrix":
            v = _floats(el.text)
            if v.size != 16:
                raise Unsupported("matrix without 16 values")
            M = M @ v.reshape(4, 4)
        elif tag == "translate":
            T = np.eye(4)
            T[:3, 3] = _floats(el.text)[:3]
            M = M @ T
        elif tag == "rotate":
            v = _floats(el.text)
            axis, angle = v[:3], math.radians(v[3])
            n = np.linalg.norm(axis)
            if n > 0:
                x, y, z = axis / n
                c, s = math.cos(angle), math.sin(angle)
                C = 1 - c
                R = np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                              [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                              [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])
                T = np.eye(4)
                T[:3, :3] = R
                M = M @ T
        elif tag == "scale":
            M = M @ np.diag(np.concatenate([_floats(el.text)[:3], [1.0]]))
        elif tag in ("lookat", "skew"):
            raise Unsupported(f"<{tag}> transform")
    return M


class _Document:
    def __init__(self, root):
        self.root = root
        self.ids = {el.get("id"): el for el in root.iter() if el.get("id")}

    def get(self, url, tag):
        el = self.ids.get(_ref(url))
        if el is None or el.tag != tag:
            raise Unsupported(f"{url!r} is not a <{tag}>")
        return el

    def source(self, url) -> np.ndarray:
        """A <source>'s values as (count, 3) (the first three parameters)."""
        src = self.get(url, "source")
        arr = src.find("float_array")
        acc = src.find("technique_common/accessor")
        if arr is None or acc is None:
            raise Unsupported("source without float_array / accessor")
        data = _floats(arr.text)
        stride = int(acc.get("stride", 1))
        offset = int(acc.get("offset", 0))
        count = int(acc.get("count", data.size // max(stride, 1)))
        if stride < 3 or count * stride + offset > data.size + (stride - 3):
            raise Unsupported("source is not 3-D")
        data = np.pad(data[offset:], (0, max(0, count * stride - data[offset:].size)))
        return data[: count * stride].reshape(count, stride)[:, :3]


def _primitive_triangles(prim) -> tuple[np.ndarray, dict]:
    """Corner index rows (3 F, stride) of a triangles / polylist / polygons element,
    fan-triangulated like three.js' ColladaLoader, and the inputs (semantic → (offset,
    source))."""
    inputs = {}
    stride = 1
    for inp in prim.findall("input"):
        off = int(inp.get("offset", 0))
        stride = max(stride, off + 1)
        sem = inp.get("semantic")
        if sem in inputs and sem != "TEXCOORD":
            raise Unsupported(f"several {sem} inputs")
        inputs.setdefault(sem, (off, inp.get("source")))
    if "COLOR" in inputs:
        raise Unsupported("vertex colours")
    if "VERTEX" not in inputs:
        raise Unsupported("primitive without VERTEX input")
    tag = prim.tag
    if tag == "triangles":
        idx = np.concatenate([_ints(p.text) for p in prim.findall("p")] or [_ints("")])
        idx = idx[: idx.size - idx.size % (3 * stride)].reshape(-1, stride)
        return idx, inputs
    if tag == "polylist":
        counts = _ints(prim.findtext("vcount"))
        idx = _ints(prim.findtext("p"))
        polys = []
        pos = 0
        for n in counts.tolist():
            polys.append(idx[pos * stride:(pos + n) * stride].reshape(n, stride))
            pos += n
    elif tag == "polygons":
        if prim.find("ph") is not None:
            raise Unsupported("polygons with holes")
        polys = [_ints(p.text).reshape(-1, stride) for p in prim.findall("p")]
    else:
        raise Unsupported(f"<{tag}>")
    rows = []
    for poly in polys:
        for k in range(1, len(poly) - 1):  # fan, as three.js' ColladaLoader does
            rows.extend([poly[0], poly[k], poly[k + 1]])
    return (np.array(rows, dtype=np.int64).reshape(-1, stride) if rows
            else np.zeros((0, stride), dtype=np.int64)), inputs


def _collect(doc: _Document) -> list:
    """Every drawn primitive as (material symbol, material id or None, positions (3F, 3)
    [file units, scene graph applied], normals (3F, 3) or None)."""
    root = doc.root
    inst = root.find("scene/instance_visual_scene")
    if inst is not None:
        scene = doc.get(inst.get("url"), "visual_scene")
    else:
        scene = root.find("library_visual_scenes/visual_scene")
        if scene is None:
            raise Unsupported("no visual scene")
    out = []

    def visit(node, M, depth=0):
        if depth > 64:
            raise Unsupported("node hierarchy too deep (a cycle?)")
        M = M @ _node_matrix(node)
        for el in node:
            if el.tag == "node":
                visit(el, M, depth + 1)
            elif el.tag == "instance_node":
                visit(doc.get(el.get("url"), "node"), M, depth + 1)
            elif el.tag == "instance_geometry":
                geometry(el, M)
            elif el.tag == "instance_controller":
                raise Unsupported("skinned or morphed mesh")

    def geometry(inst_el, M):
        geom = doc.get(inst_el.get("url"), "geometry")
        mesh = geom.find("mesh")
        if mesh is None:
            raise Unsupported("geometry that is not a <mesh>")
        binding = {im.get("symbol"): im.get("target", "")[1:]
                   for im in inst_el.iterfind("bind_material/technique_common/instance_material")}
        vertices = mesh.find("vertices")
        vinputs = {} if vertices is None else {i.get("semantic"): i.get("source")
                                               for i in vertices.findall("input")}
        if "POSITION" not in vinputs:
            raise Unsupported("vertices without POSITION")
        if "COLOR" in vinputs:
            raise Unsupported("vertex colours")
        positions = doc.source(vinputs["POSITION"])
        vnormals = doc.source(vinputs["NORMAL"]) if "NORMAL" in vinputs else None
        R, t = M[:3, :3], M[:3, 3]
        try:
            Rn = np.linalg.inv(R).T
        except np.linalg.LinAlgError as exc:
            raise Unsupported("singular node transform") from exc
        for prim in mesh:
            if prim.tag in ("lines", "linestrips"):
                continue  # meshcat's viewer draws meshes only
            if prim.tag in ("tristrips", "trifans"):
                raise Unsupported(f"<{prim.tag}>")
            if prim.tag not in ("triangles", "polylist", "polygons"):
                continue
            rows, inputs = _primitive_triangles(prim)
            if rows.shape[0] == 0:
                continue
            voff = inputs["VERTEX"][0]
            vi = rows[:, voff]
            if vi.min() < 0 or vi.max() >= positions.shape[0]:
                raise Unsupported("vertex index out of range")
            P = positions[vi] @ R.T + t
            N = None
            if "NORMAL" in inputs:
                noff, nsrc = inputs["NORMAL"]
                normals = doc.source(nsrc)
                ni = rows[:, noff]
                if ni.min() < 0 or ni.max() >= normals.shape[0]:
                    raise Unsupported("normal index out of range")
                N = normals[ni] @ Rn.T
            elif vnormals is not None:
                N = vnormals[vi] @ Rn.T
            sym = prim.get("material")
            out.append((sym, binding.get(sym) or None, P, N))

    visit(scene, np.eye(4))
    return out


def _face_normals(P: np.ndarray) -> np.ndarray:
    tri = P.reshape(-1, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return np.repeat(n, 3, axis=0)


def _unique_by_use(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique rows, the most used first (short indices in the text), and the index
    of each input row."""
    uniq, inv, counts = np.unique(rows, axis=0, return_inverse=True, return_counts=True)
    order = np.argsort(-counts, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return uniq[order], rank[inv.ravel()]


def _join(a) -> str:
    return " ".join(map(str, np.asarray(a).ravel().tolist()))


def _serialize(el) -> str:
    return ET.tostring(el, encoding="unicode", short_empty_elements=True)


def _read(path: str, expected_bounds=None, tol: float = 2e-3):
    """(root, namespace, document, unit [m], primitives (see :func:`_collect`), lo (3,),
    hi (3,) [m]) of a file, checked against Pinocchio's bounds."""
    tree = ET.parse(path)
    root = tree.getroot()
    ns = root.tag[1:].split("}", 1)[0] if root.tag.startswith("{") else \
        "http://www.collada.org/2005/11/COLLADASchema"
    for el in root.iter():
        if isinstance(el.tag, str):
            el.tag = _local_name(el.tag)
    if any(img.find("init_from") is not None for img in root.iter("image")):
        raise Unsupported("textures")
    doc = _Document(root)
    unit_el = root.find("asset/unit")
    unit = float(unit_el.get("meter", 1.0)) if unit_el is not None else 1.0
    prims = _collect(doc)
    if not prims:
        raise Unsupported("nothing to draw")
    allP = np.vstack([P for _, _, P, _ in prims]) * unit
    if not np.all(np.isfinite(allP)):
        raise Unsupported("non-finite vertices")
    lo, hi = allP.min(axis=0), allP.max(axis=0)
    if expected_bounds is not None:  # the same mesh as Pinocchio (coal) loaded it
        elo, ehi = (np.asarray(b, dtype=float) for b in expected_bounds)
        scale = float(max(np.max(hi - lo), np.max(ehi - elo), 1e-9))
        if np.max(np.abs(lo - elo)) > tol * scale or np.max(np.abs(hi - ehi)) > tol * scale:
            raise Unsupported(f"bounds {lo}..{hi} differ from Pinocchio's {elo}..{ehi}")
    return root, ns, doc, unit, prims, lo, hi


def _convert(path: str, expected_bounds=None, tol: float = 2e-3) -> str:
    root, ns, doc, unit, prims, lo, hi = _read(path, expected_bounds, tol)
    step = max(float(np.max(hi - lo)) / POSITION_STEPS, 1e-9)
    up = root.findtext("asset/up_axis") or "Y_UP"
    geoms, nodes = [], []
    for k, (sym, mat, P, N) in enumerate(prims):
        q = np.rint((P * unit - lo) / step).astype(np.int64)
        if N is None:
            N = _face_normals(P)
        norm = np.linalg.norm(N, axis=1, keepdims=True)
        bad = ~(norm[:, 0] > 1e-300) | ~np.all(np.isfinite(N), axis=1)
        N = np.where(bad[:, None], np.array([0.0, 0.0, 1.0]), N / np.where(bad[:, None], 1, norm))
        nq = np.rint(N * NORMAL_STEPS).astype(np.int64)
        upos, pi = _unique_by_use(q)
        unrm, ni = _unique_by_use(nq)
        corners = np.stack([pi.ravel(), ni.ravel()], axis=1)
        g = f"kdgc-g{k}"
        geoms.append(
            f'<geometry id="{g}"><mesh>'
            f'<source id="{g}-p"><float_array id="{g}-pa" count="{upos.size}">{_join(upos)}'
            f'</float_array><technique_common><accessor source="#{g}-pa" count="{len(upos)}" '
            f'stride="3"><param name="X" type="float"/><param name="Y" type="float"/>'
            f'<param name="Z" type="float"/></accessor></technique_common></source>'
            f'<source id="{g}-n"><float_array id="{g}-na" count="{unrm.size}">{_join(unrm)}'
            f'</float_array><technique_common><accessor source="#{g}-na" count="{len(unrm)}" '
            f'stride="3"><param name="X" type="float"/><param name="Y" type="float"/>'
            f'<param name="Z" type="float"/></accessor></technique_common></source>'
            f'<vertices id="{g}-v"><input semantic="POSITION" source="#{g}-p"/></vertices>'
            f'<triangles count="{len(q) // 3}"' + (f' material="{sym}"' if sym else "") + ">"
            f'<input semantic="VERTEX" source="#{g}-v" offset="0"/>'
            f'<input semantic="NORMAL" source="#{g}-n" offset="1"/>'
            f"<p>{_join(corners)}</p></triangles></mesh></geometry>")
        bind = (f'<bind_material><technique_common><instance_material symbol="{sym}" '
                f'target="#{mat}"/></technique_common></bind_material>'
                if sym and mat and mat in doc.ids else "")
        s = f"{step:.9g}"
        m = f"{s} 0 0 {lo[0]:.9g} 0 {s} 0 {lo[1]:.9g} 0 0 {s} {lo[2]:.9g} 0 0 0 1"
        nodes.append(f'<node id="kdgc-n{k}" name="kdgc-n{k}" type="NODE">'
                     f'<matrix sid="transform">{m}</matrix>'
                     f'<instance_geometry url="#{g}">{bind}</instance_geometry></node>')
    libs = "".join(_serialize(el) for el in root
                   if el.tag in ("library_images", "library_effects", "library_materials"))
    return (f'<?xml version="1.0" encoding="utf-8"?>'
            f'<COLLADA xmlns="{ns}" version="{root.get("version", "1.4.1")}">'
            f'<asset><unit name="meter" meter="1"/><up_axis>{up}</up_axis></asset>{libs}'
            f'<library_geometries>{"".join(geoms)}</library_geometries>'
            f'<library_visual_scenes><visual_scene id="kdgc-scene">{"".join(nodes)}'
            f'</visual_scene></library_visual_scenes>'
            f'<scene><instance_visual_scene url="#kdgc-scene"/></scene></COLLADA>')


def compact_dae(path, expected_bounds=None) -> str | None:
    """A compact COLLADA document drawing the same mesh as ``path``, or None.

    Args:
        path: a ``.dae`` file.
        expected_bounds: (lo (3,), hi (3,)) [m], the mesh's bounding box as
            Pinocchio loaded it (without the URDF's mesh scale); a conversion
            that does not match it is refused.

    Returns:
        the document's text, or None where the file uses something not
        converted (see the module's documentation) or cannot be read.
    """
    return _cached(_CACHE, 512, _convert, path, expected_bounds,
                   (Unsupported, ET.ParseError, ValueError, IndexError, OSError))


def _cached(cache: dict, limit: int, convert, path, expected_bounds, errors):
    """``convert(path, expected_bounds)`` once per file version (path, mtime, size) and
    bounds, kept in ``cache`` (at most ``limit`` entries, oldest dropped); None where the
    file cannot be read or ``convert`` raises one of ``errors``."""
    path = os.fspath(path)
    try:
        st = os.stat(path)
    except OSError:
        return None
    key = (path, st.st_mtime_ns, st.st_size,
           None if expected_bounds is None else
           tuple(np.round(np.concatenate([np.ravel(b) for b in expected_bounds]), 7)))
    if key not in cache:
        try:
            cache[key] = convert(path, expected_bounds)
        except errors:
            cache[key] = None
        if len(cache) > limit:
            cache.pop(next(iter(cache)))
    return cache[key]


# ------------------------------------------------------------ binary mesh parts
#: three.js' defaults for what a COLLADA effect leaves out (MeshPhongMaterial)
_PHONG_SPECULAR = 0x111111
_PHONG_SHININESS = 30.0


def _hex_color(rgba) -> int:
    c = np.clip(np.asarray(rgba, dtype=float)[:3], 0.0, 1.0)
    r, g, b = (int(round(255 * v)) for v in c)
    return (r << 16) | (g << 8) | b


def _effect_material(doc: _Document, material_id: str) -> dict:
    """The three.js material JSON (without uuid) three.js' ColladaLoader (r132, in
    meshcat's viewer) builds for a COLLADA material: Phong for ``phong`` / ``blinn``,
    Lambert for ``lambert``, basic otherwise; diffuse, specular, shininess, emission,
    transparency and ``double_sided`` as that loader reads them."""
    mat = doc.get("#" + material_id, "material")
    inst = mat.find("instance_effect")
    if inst is None:
        raise Unsupported("material without an effect")
    effect = doc.get(inst.get("url"), "effect")
    profile = effect.find("profile_COMMON")
    technique = None if profile is None else profile.find("technique")
    shading = None if technique is None else next(
        (el for el in technique if el.tag in ("constant", "lambert", "blinn", "phong")), None)
    kind = "basic" if shading is None else shading.tag
    out = {"type": {"phong": "MeshPhongMaterial", "blinn": "MeshPhongMaterial",
                    "lambert": "MeshLambertMaterial"}.get(kind, "MeshBasicMaterial"),
           "name": mat.get("name") or ""}
    phong = out["type"] == "MeshPhongMaterial"
    if phong:
        out["specular"], out["shininess"] = _PHONG_SPECULAR, _PHONG_SHININESS
    params = {} if shading is None else {el.tag: el for el in shading}

    def color(tag):
        el = params.get(tag)
        c = None if el is None else el.find("color")
        if el is not None and el.find("texture") is not None:
            raise Unsupported("textures")
        return None if c is None else _floats(c.text)

    def number(tag):
        el = params.get(tag)
        f = None if el is None else el.find("float")
        return None if f is None else float(f.text)

    if (c := color("diffuse")) is not None:
        out["color"] = _hex_color(c)
    if phong and (c := color("specular")) is not None:
        out["specular"] = _hex_color(c)
    if phong and number("shininess"):
        out["shininess"] = number("shininess")
    if out["type"] != "MeshBasicMaterial" and (c := color("emission")) is not None:
        out["emissive"] = _hex_color(c)
    opacity = 1.0
    transparent_el, transparency = params.get("transparent"), number("transparency")
    if transparent_el is not None and transparent_el.find("texture") is not None:
        raise Unsupported("textures")
    if transparency is None and transparent_el is not None:
        transparency = 1.0
    if transparent_el is not None or transparency is not None:
        rgba = color("transparent") if transparent_el is not None else None
        rgba = np.ones(4) if rgba is None else np.pad(rgba, (0, 4), constant_values=1.0)[:4]
        mode = transparent_el.get("opaque", "A_ONE") if transparent_el is not None else "A_ONE"
        opacity = {"A_ONE": rgba[3] * transparency, "RGB_ZERO": 1 - rgba[0] * transparency,
                   "A_ZERO": 1 - rgba[3] * transparency,
                   "RGB_ONE": rgba[0] * transparency}.get(mode, 1.0)
    out["opacity"] = float(opacity)
    out["transparent"] = bool(opacity < 1)
    double = None if profile is None else profile.findtext("extra/technique/double_sided")
    out["side"] = 2 if (double or "").strip() == "1" else 0
    return out


#: a primitive is drawn flat-shaded (no normals sent) where the file's normals are
#: within this angle of their triangle's normal [deg] ...
FLAT_TOLERANCE_DEG = 2.0
#: ... except on triangles of at most this fraction of its area (slivers whose own
#: normal is rounding noise)
FLAT_EXCEPTION_AREA = 1e-4


def _flat(P: np.ndarray, N: np.ndarray) -> bool:
    """Whether the corner normals N (3F, 3) (unit) are the triangles' own normals."""
    tri = P.reshape(-1, 3, 3)
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(fn, axis=1)
    scale = float(np.max(np.ptp(P, axis=0))) if len(P) else 0.0
    ok = length > 1e-12 * max(scale, 1e-9) ** 2  # degenerate triangles are not drawn
    if not np.any(ok):
        return False
    d = np.sum(N.reshape(-1, 3, 3)[ok] * (fn[ok] / length[ok, None])[:, None], axis=2)
    off = ~np.all(d > math.cos(math.radians(FLAT_TOLERANCE_DEG)), axis=1)
    return bool(np.sum(length[ok][off]) <= FLAT_EXCEPTION_AREA * np.sum(length[ok]))


def _parts(path: str, expected_bounds=None) -> list:
    _, _, doc, unit, prims, _, _ = _read(path, expected_bounds)
    out = []
    for _sym, mat, P, N in prims:
        if not mat or mat not in doc.ids:
            raise Unsupported("primitive without a material")  # the loader's fallback
        material = _effect_material(doc, mat)
        P = P * unit
        if N is None:
            N = _face_normals(P)
        norm = np.linalg.norm(N, axis=1, keepdims=True)
        bad = ~(norm[:, 0] > 1e-300) | ~np.all(np.isfinite(N), axis=1)
        N = np.where(bad[:, None], np.array([0.0, 0.0, 1.0]), N / np.where(bad[:, None], 1, norm))
        if _flat(P, N):  # three.js computes the same normals per pixel (flatShading)
            uniq, inv = np.unique(P.astype(np.float32), axis=0, return_inverse=True)
            out.append(Part(uniq, inv.reshape(-1, 3), None, dict(material, flatShading=True)))
        else:
            corners = np.hstack([P, N]).astype(np.float32)
            uniq, inv = np.unique(corners, axis=0, return_inverse=True)
            out.append(Part(uniq[:, :3], inv.reshape(-1, 3), uniq[:, 3:], material))
    return out


class Part:
    """One primitive of a mesh file: vertices (N, 3) [m] (file units applied), faces
    (M, 3), unit normals (N, 3) or None (flat-shaded: ``material["flatShading"]``), and
    ``material``, three.js material JSON (no uuid)."""

    def __init__(self, vertices, faces, normals, material: dict):
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float32)
        self.faces = np.ascontiguousarray(faces, dtype=np.uint32)
        self.normals = None if normals is None else np.ascontiguousarray(normals, np.float32)
        self.material = dict(material)


def _pack_index(faces: np.ndarray) -> dict:
    """A three.js index buffer of faces (M, 3): uint16 where the vertices allow (half
    the bytes; msgpack extension 0x14 of meshcat's viewer), else uint32."""
    if faces.size == 0 or int(faces.max()) < 0xFFFF:
        return {"itemSize": 3, "type": "Uint16Array", "normalized": False,
                "array": umsgpack.Ext(0x14, np.ascontiguousarray(faces, "<u2").tobytes())}
    return mg.pack_numpy_array(np.ascontiguousarray(faces, np.uint32).T)


class MeshParts(mg.Object):
    """A meshcat object drawing :class:`Part` s: a three.js group of meshes, one per
    part with its own material, the arrays sent as binary buffers (float32 positions
    and normals, uint16 or uint32 indices)."""

    def __init__(self, parts):
        mg.SceneElement.__init__(self)
        self.parts = list(parts)

    def lower(self):
        geometries, materials, children = [], [], []
        for part in self.parts:
            attributes = {"position": mg.pack_numpy_array(part.vertices.T)}
            if part.normals is not None:
                attributes["normal"] = mg.pack_numpy_array(part.normals.T)
            g, m = str(uuid.uuid1()), str(uuid.uuid1())
            geometries.append({"uuid": g, "type": "BufferGeometry",
                               "data": {"attributes": attributes,
                                        "index": _pack_index(part.faces)}})
            materials.append(dict(part.material, uuid=m))
            children.append({"uuid": str(uuid.uuid1()), "type": "Mesh", "geometry": g,
                             "material": m, "matrix": list(np.eye(4).ravel())})
        return {"metadata": {"version": 4.5, "type": "Object"},
                "geometries": geometries, "materials": materials,
                "object": {"uuid": self.uuid, "type": "Group",
                           "matrix": list(np.eye(4).ravel()), "children": children}}


_PARTS_CACHE: dict[tuple, list | None] = {}


def mesh_parts(path, expected_bounds=None) -> list | None:
    """The parts (:class:`Part`, one per material primitive) meshcat's viewer would
    draw for a COLLADA file, as arrays, or None (as :func:`compact_dae`; also for a
    primitive without a material).

    Args:
        path: a ``.dae`` file.
        expected_bounds: as for :func:`compact_dae`.
    """
    return _cached(_PARTS_CACHE, 64, _parts, path, expected_bounds,
                   (Unsupported, ET.ParseError, ValueError, IndexError, OSError, TypeError))
