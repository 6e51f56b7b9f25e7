"""kdgc.viz scene contents: visible paths and markers, surfaces fitted to the tip path,
the size of a Panda replay, COLLADA meshes the viewer draws whole (the UR5).

All but the last test need no browser; the last one opens a page in headless
Chromium (skipped where Chromium is missing, failing in CI).
"""

from __future__ import annotations

import base64
import os
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import umsgpack

import kdgc
from kdgc import viz
from kdgc.registry import example_robot_data_share
from kdgc.viz import meshes, shapes

CMD = re.compile(r'kdgcCommand\("([A-Za-z0-9+/=]*)"\);')
#: bound on the Panda table replay page (it was 15.1 MB with the original DAE text,
#: 7.7 MB with compact DAE text, 3.3 MB with binary arrays)
PANDA_PAGE_BOUND = 3_900_000


def commands(html: str) -> list[dict]:
    return [umsgpack.unpackb(base64.b64decode(b)) for b in CMD.findall(html)]


def objects(html: str) -> dict[str, dict]:
    """path → the set_object command's object (the last one per path)."""
    return {c["path"]: c["object"] for c in commands(html) if c["type"] == "set_object"}


def buffer(attr) -> np.ndarray:
    """A packed three.js buffer attribute as (N, itemSize)."""
    dtype = {"Float32Array": np.float32, "Uint32Array": np.uint32,
             "Uint16Array": np.uint16}[attr["type"]]
    return np.frombuffer(attr["array"].data, dtype=dtype).reshape(-1, attr["itemSize"])


def mesh_arrays(obj) -> tuple[np.ndarray, np.ndarray]:
    (geom,) = obj["geometries"]
    assert geom["type"] == "BufferGeometry"
    return buffer(geom["data"]["attributes"]["position"]), buffer(geom["data"]["index"])


def material(obj) -> dict:
    (mat,) = obj["materials"]
    return mat


def distance_to_polyline(p: np.ndarray, line: np.ndarray) -> np.ndarray:
    a, b = line[:-1], line[1:]
    ab = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
    s = np.clip(np.einsum("kij,ij->ki", p[:, None, :] - a[None], ab) / L2, 0.0, 1.0)
    d = np.linalg.norm(p[:, None, :] - (a[None] + s[..., None] * ab[None]), axis=2)
    return d.min(axis=1)


@pytest.fixture(scope="module")
def wall_run(experiment_run):
    """The paper's hybrid run, 0.3 s (the run tests/test_figures.py draws)."""
    return experiment_run("paper_wall", "hybrid", duration=0.3)


@pytest.fixture(scope="module")
def table_run(experiment_run):
    """The Panda's hybrid run on the table (the one tests/test_validation.py checks)."""
    return experiment_run("panda_table", "position", "hybrid")


@pytest.fixture(scope="module")
def ur5():
    share = example_robot_data_share()
    urdf = share / "example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"
    return kdgc.Robot.from_urdf(urdf, tip_frame="tool0", task="position", package_dirs=[share])


# ---------------------------------------------------------------- 1. paths and markers
def test_paths_are_tubes_of_visible_radius(wall_run):
    scene = viz.replay(wall_run)
    objs = objects(scene.html())
    tips = viz.tip_path(wall_run, wall_run.robot)
    desired = shapes.lift(viz.desired_path(wall_run), scene.plane_z)
    radii = {}
    for name, line in (("desired", desired), ("trajectory", tips)):
        assert objs[f"/meshcat/kdgc/{name}"]["object"]["type"] == "Line"  # the exact polyline
        tube = objs[f"/meshcat/kdgc/{name}/tube"]
        V, F = mesh_arrays(tube)
        assert F.max() < len(V) and len(F) > 0
        d = distance_to_polyline(V.astype(float), line)
        side = d[d > 0.5 * d.max()]  # the tube's wall (not the end caps' centres)
        radii[name] = float(np.median(side))
        assert np.allclose(side, radii[name], rtol=0.05, atol=2e-4)
        assert tube["object"]["renderOrder"] == shapes.ORDER_PATH  # after the surfaces
    size = float(np.max(np.ptp(scene._robot_points, axis=0)))
    # several pixels wide in the default view: ≥ 0.4 % of the scene, ≥ 2 mm
    assert radii["trajectory"] >= max(0.002, 0.004 * size)
    assert np.isclose(radii["desired"], 0.5 * radii["trajectory"], rtol=0.05)
    # the trajectory is translucent, so the desired path shows inside it
    assert material(objs["/meshcat/kdgc/trajectory/tube"])["opacity"] < 0.6
    assert material(objs["/meshcat/kdgc/desired/tube"])["opacity"] == 1.0
    # surfaces do not write depth: paths drawn after them are not hidden by them
    assert material(objs["/meshcat/kdgc/surface/plane"])["depthWrite"] is False


def test_desired_point_is_drawn_over_the_tip(wall_run):
    scene = viz.replay(wall_run)
    objs = objects(scene.html())
    target, tip = objs["/meshcat/kdgc/target"], objs["/meshcat/kdgc/tip"]
    for obj in (target, tip):
        mat = material(obj)
        assert mat["depthTest"] is False and obj["object"]["renderOrder"] == shapes.ORDER_MARKER
    r_target = target["geometries"][0]["radius"]
    r_tip = tip["geometries"][0]["radius"]
    assert r_target > 1.5 * r_tip and material(target)["opacity"] < 1.0  # a halo round the tip
    assert material(target)["color"] != material(tip)["color"]
    anim = commands(scene.html())[-1]
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    for name in ("target", "tip"):
        keys = {t["name"]: t for t in clips[f"/meshcat/kdgc/{name}"]["tracks"]}[".position"]
        assert len(keys["keys"]) > 2
    assert "tip position p(t)" in scene.overlay()


def test_tube_geometry():
    r = 0.004
    line = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.5, 0.3, 0.0]])
    dense = np.vstack([np.linspace(line[0], line[1], 200), np.linspace(line[1], line[2], 100)])
    tube = shapes.tube(dense, r, sides=12)
    rings = (len(tube.vertices) - 2 * 13) // 12
    assert rings == 3  # a dense straight polyline is simplified to its corners
    d = distance_to_polyline(tube.vertices.astype(float)[: rings * 12], line)
    assert np.isclose(d.min(), r, rtol=1e-3)  # no pinch at the bend (a mitred joint) …
    assert d.max() <= r * np.sqrt(2) * (1 + 1e-3)  # … whose outer corner is r / cos 45°
    assert np.allclose(d[:12], r, rtol=1e-3) and np.allclose(d[24:], r, rtol=1e-3)  # ends
    assert np.allclose(np.linalg.norm(tube.normals, axis=1), 1.0, atol=1e-5)
    assert shapes.tube(np.zeros((5, 3)), r) is None  # a path that does not move
    scene = viz.show(kdgc.load_robot("planar3"))
    scene.draw_path([[0.4, 0.0], [0.4, 0.0]], name="still")
    obj = objects(scene.html())["/meshcat/kdgc/still/tube"]
    assert obj["geometries"][0]["type"] == "SphereGeometry"
    with pytest.raises(kdgc.ConfigurationError, match="radius"):
        scene.draw_path([[0.4, 0.0], [0.5, 0.0]], radius=0.0)


# ---------------------------------------------------------------- 2. surfaces
def test_plane_patch_is_finite_and_fitted_to_the_path():
    table = kdgc.Plane(point=[0.0, 0.0, 0.5], normal=[0.0, 0.0, -1.0])
    path = np.column_stack([np.full(50, 0.3), np.linspace(0.0, 0.2, 50), np.full(50, 0.5)])
    m = shapes.PATCH_MARGIN_3D
    (name, box, T), = shapes.surface_parts(table, 3, path.mean(axis=0), path=path)
    assert name == "plane"
    assert np.allclose(box.lengths[:2], 0.2 + 2 * m) and box.lengths[2] <= 0.03
    assert np.allclose(T[:2, 3], [0.3, 0.1]) and T[2, 3] < 0.5  # centred, slab below
    longer = path * [1.0, 2.0, 1.0]
    (_, box2, _), = shapes.surface_parts(table, 3, path.mean(axis=0), path=longer)
    assert np.isclose(box2.lengths[0], 0.4 + 2 * m)  # the patch grows with the path
    (_, small, _), = shapes.surface_parts(table, 3, path[0], path=path[:1])
    assert np.isclose(small.lengths[0], shapes.PATCH_MIN_SIDE)
    # the planar wall is as long as the path along it
    wall = kdgc.Plane(point=[0.4, 0.0], normal=[1.0, 0.0])
    p2 = np.column_stack([np.full(20, 0.4), np.linspace(-0.3, 0.1, 20)])
    (_, wbox, WT), = shapes.surface_parts(wall, 2, [0.4, 0.0], path=p2)
    assert np.isclose(wbox.lengths[1], 0.4 + 2 * shapes.PATCH_MARGIN_2D)
    assert np.allclose(WT[:2, 3], [0.415, -0.1])


def test_panda_table_patch_stays_clear_of_the_robot(table_run):
    robot = table_run.robot
    scene = viz.replay(table_run)
    node = scene.window.tree.find(["meshcat", "kdgc", "surface", "plane"])
    geom = umsgpack.unpackb(node.object)["object"]["geometries"][0]
    half = 0.5 * np.array([geom["width"], geom["height"], geom["depth"]])
    T = np.array(umsgpack.unpackb(node.transform)["matrix"]).reshape(4, 4).T
    tips = viz.tip_path(table_run, robot)
    # tied to the tip path: its side is the path's span plus the margins
    assert np.isclose(2 * half[0], np.ptp(tips[:, 1]) + 2 * shapes.PATCH_MARGIN_3D, atol=1e-3)
    # no vertex of the arm's visual meshes inside the slab, except the fingers on the table
    gm, gd, data = robot.visual_model, robot.visual_model.createData(), robot.model.createData()
    for q in table_run.q[:: len(table_run.q) // 6]:
        pin.forwardKinematics(robot.model, data, q)
        pin.updateGeometryPlacements(robot.model, data, gm, gd)
        for i, g in enumerate(gm.geometryObjects):
            if "finger" in g.name:
                continue
            M = gd.oMg[i]
            W = np.asarray(g.geometry.vertices()) @ M.rotation.T + M.translation
            local = (W - T[:3, 3]) @ T[:3, :3]
            assert not np.any(np.all(np.abs(local) <= half, axis=1)), g.name


def test_ball_is_drawn_as_a_cap_around_the_path(experiment_run):
    run = experiment_run("panda_sphere", True)  # (checked by tests/test_validation.py)
    scene = viz.replay(run)
    objs = objects(scene.html())
    cap = objs["/meshcat/kdgc/surface/sphere"]
    assert cap["geometries"][0]["type"] == "BufferGeometry"  # not the whole ball
    assert "/meshcat/kdgc/surface/sphere_lines" in objs
    V, _ = mesh_arrays(cap)
    ball = run.surface
    assert np.allclose(np.linalg.norm(V - ball.center, axis=1), ball.radius, rtol=1e-5)
    tips = viz.tip_path(run, run.robot)
    # a round cap: the path plus the margin, seen from the centre
    u = (tips - ball.center) / np.linalg.norm(tips - ball.center, axis=1, keepdims=True)
    mid = 0.5 * (u.min(axis=0) + u.max(axis=0))
    axis = mid / np.linalg.norm(mid)
    half = np.arccos(np.clip(u @ axis, -1, 1)).max() + shapes.PATCH_MARGIN_3D / ball.radius
    w = (V - ball.center) / ball.radius
    assert np.isclose(np.arccos(np.clip(w @ axis, -1, 1)).max(), half, atol=1e-4)
    assert half < 0.55  # the 0.6 rad arc ± 0.2 rad: a small part of the ball
    # the robot's base (the world origin and the column above it) is far from it
    assert np.linalg.norm(V[:, :2], axis=1).min() > 0.12
    whole = viz.replay(run, surface_extent=0.5)  # an explicit extent draws the whole ball
    assert objects(whole.html())["/meshcat/kdgc/surface/sphere"]["geometries"][0]["type"] \
        == "SphereGeometry"


@pytest.mark.parametrize("material", ["below", "above"])
def test_height_field_is_drawn_over_the_paths_plan_view(material):
    """A HeightField (waves 1 cm high): a mesh over the tip path's plan view plus the
    margin, clipped to its region, its vertices on the surface, its normals out of the
    material, its triangles facing along them; a path outside the region is refused."""
    k = 2 * np.pi / 0.1
    surf = kdgc.HeightField(lambda x, y: 0.3 + 0.01 * np.sin(k * y),
                            lambda x, y: (0.0, 0.01 * k * np.cos(k * y)),
                            lambda x, y: [[0.0, 0.0], [0.0, -0.01 * k**2 * np.sin(k * y)]],
                            region=((0.3, 0.6), (-0.2, 0.2)), material=material)
    path = np.array([[0.4, -0.05, 0.3], [0.45, 0.05, 0.31]])
    parts = dict((name, geom) for name, geom, _ in
                 shapes.surface_parts(surf, 3, path[0], path=path, margin=0.02))
    mesh = parts["height_field"]
    V, F = mesh.vertices.astype(float), mesh.faces
    assert np.allclose(V[:, :2].min(axis=0), [0.38, -0.07])
    assert np.allclose(V[:, :2].max(axis=0), [0.47, 0.07])
    assert np.allclose(V[:, 2], [surf._h_at(x, y) for x, y in V[:, :2]], atol=1e-6)
    n = mesh.normals.astype(float)
    into = np.array([surf.split(v).E_F[:, 0] for v in V[::50]])
    assert np.allclose(n[::50], -into, atol=1e-6)  # out of the material
    tri = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    assert np.all(np.einsum("ij,ij->i", tri, n[F[:, 0]]) > 0)  # facing out
    assert max(mesh.grid) <= shapes.HEIGHT_FIELD_VERTICES
    assert "height_field_lines" in parts
    whole = shapes.surface_parts(surf, 3, path[0])[0][1]  # no path: the whole region
    assert np.allclose(whole.vertices[:, :2].max(axis=0), [0.6, 0.2])
    with pytest.raises(kdgc.ConfigurationError, match="region"):
        shapes.surface_parts(surf, 3, path[0], path=path + [1.0, 0.0, 0.0], margin=0.0)


# ---------------------------------------------------------------- 3. page size
def _in_view(scene, points, aspect=1.25):
    """Whether every point (k, 3) [m] is inside the camera's view (vertical field of view
    CAMERA_FOV_DEG, the frame's aspect), and the view's half-height at the target [m]."""
    from kdgc.viz.scene import CAMERA_FOV_DEG

    target, position = (np.asarray(x, dtype=float) for x in scene._camera)
    u = (position - target) / np.linalg.norm(position - target)
    right = np.cross(-u, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, -u)
    rel = np.asarray(points, dtype=float) - position
    depth = rel @ -u
    tan = np.tan(np.radians(CAMERA_FOV_DEG) / 2)
    inside = (depth > 0) & (np.abs(rel @ up) <= tan * depth + 1e-9) & \
        (np.abs(rel @ right) <= aspect * tan * depth + 1e-9)
    return bool(inside.all()), tan * float(np.linalg.norm(position - target))


def test_the_replay_frames_the_task_not_the_whole_arm(table_run):
    """Issue 23, item 22: the camera framed the whole arm, leaving a small task a spot.
    Now it fits the tip's path, the table patch and the force arrow at every sample."""
    task = viz.replay(table_run, fps=10)
    whole = viz.replay(table_run, fps=10, framing="all")
    try:
        tips = viz.tip_path(table_run, table_run.robot)
        from kdgc.viz.playback import default_force_scale

        scale = default_force_scale(table_run.f, 3)
        arrows = tips + scale * table_run.f[:, :3]
        ok_tips, half_task = _in_view(task, tips)
        ok_arrows, _ = _in_view(task, arrows)
        assert ok_tips and ok_arrows  # the force arrow stays in view
        _, half_whole = _in_view(whole, tips)
        # the task fills the view: about half as tall as the view of the whole arm
        assert half_task < 0.6 * half_whole
        span = np.ptp(np.vstack([tips, arrows]), axis=0).max()
        assert half_task < 2.0 * span
        # the target is inside the task's box
        lo, hi = np.vstack([tips, arrows]).min(axis=0), np.vstack([tips, arrows]).max(axis=0)
        assert np.all(task._camera[0] >= lo - 0.1) and np.all(task._camera[0] <= hi + 0.1)
        # inline() re-frames for its aspect on the same task points
        task.inline(aspect=2.0)
        assert task._framing[2] is not None and _in_view(task, tips)[0]
        assert "panda_table/position/hybrid · panda (7 joints, task position)" in task.title
    finally:
        task.close()
        whole.close()
    with pytest.raises(kdgc.ConfigurationError, match="framing must be 'task'"):
        viz.replay(table_run, framing="arm")


def test_panda_replay_page_size(table_run, tmp_path):
    page = viz.export_html(table_run, tmp_path / "table.html")
    size = page.stat().st_size
    assert size < PANDA_PAGE_BOUND, f"{size / 1e6:.2f} MB"
    html = page.read_text(encoding="utf-8")
    assert not re.search(r"<script[^>]*\ssrc\s*=", html)  # still self-contained
    objs = objects(html)
    robot = {p: o for p, o in objs.items() if p.startswith("/meshcat/robot/visuals/")}
    assert len(robot) == 11 and all(o["object"]["type"] == "Group" for o in robot.values())
    original = sum(Path(g.meshPath).stat().st_size
                   for g in table_run.robot.visual_model.geometryObjects)
    arrays = {p: b"".join(a["array"].data for g in o["geometries"]
                          for a in [*g["data"]["attributes"].values(), g["data"]["index"]])
              for p, o in robot.items()}
    assert sum(len(a) for a in arrays.values()) < 0.2 * original  # binary, not DAE text
    # each mesh is embedded once, not once per animation frame: the animation holds
    # transforms only; the two fingers share finger.dae, so it is there twice (40 kB)
    assert len(commands(html)) < 80
    assert len(set(arrays.values())) == 10
    anim = commands(html)[-1]
    assert anim["type"] == "set_animation" and len(umsgpack.packb(anim)) < 200_000


# ---------------------------------------------------------------- 4. COLLADA meshes
def _viewer_parts(dae_text: str) -> list[tuple[bool, np.ndarray]]:
    """(drawn, vertices (N, 3) with node transforms) per COLLADA geometry instance, as
    meshcat's viewer treats them: a geometry with more than one primitive becomes a
    mesh with a material array, which its merge step cannot draw."""
    root = ET.fromstring(dae_text)
    for el in root.iter():
        el.tag = el.tag.rsplit("}", 1)[-1]
    ids = {el.get("id"): el for el in root.iter() if el.get("id")}
    out = []

    def visit(node, M):
        for el in node:
            if el.tag == "matrix":
                M = M @ np.array(el.text.split(), dtype=float).reshape(4, 4)
            elif el.tag in ("translate", "rotate", "scale", "lookat", "skew"):
                raise AssertionError(f"<{el.tag}> not handled by this test")
        for el in node:
            if el.tag == "node":
                visit(el, M)
            elif el.tag == "instance_geometry":
                mesh = ids[el.get("url")[1:]].find("mesh")
                prims = [p for p in mesh if p.tag in ("triangles", "polylist", "polygons")]
                src = ids[mesh.find("vertices/input[@semantic='POSITION']").get("source")[1:]]
                P = np.array(src.find("float_array").text.split(), dtype=float).reshape(-1, 3)
                out.append((len(prims) == 1, P @ M[:3, :3].T + M[:3, 3]))

    visit(root.find("library_visual_scenes/visual_scene"), np.eye(4))
    return out


def _drawn_centres(robot, q, html) -> dict[str, np.ndarray]:
    """World bounding-box centre of the drawn part of each visual mesh in a page."""
    objs = objects(html)
    cmds = {c["path"]: c for c in commands(html) if c["type"] == "set_transform"}
    out = {}
    for g in robot.visual_model.geometryObjects:
        path = f"/meshcat/robot/visuals/{g.name}"
        obj = objs[path]
        if obj["object"]["type"] == "Group":  # binary parts: one mesh per material
            assert all(isinstance(c["material"], str)  # one material each, placed as is
                       and np.allclose(c["matrix"], np.eye(4).ravel())
                       for c in obj["object"]["children"])
            parts = [(True, buffer(geom["data"]["attributes"]["position"]).astype(float))
                     for geom in obj["geometries"]]
        else:
            parts = _viewer_parts(obj["object"]["data"])
        drawn = [P for ok, P in parts if ok]
        if not drawn:
            out[g.name] = None
            continue
        P = np.vstack(drawn)
        M = np.array(cmds[path]["matrix"]).reshape(4, 4).T
        c = 0.5 * (P.min(axis=0) + P.max(axis=0))
        out[g.name] = M[:3, :3] @ c + M[:3, 3]
    return out


def _collision_centres(robot, q) -> dict[str, np.ndarray]:
    gm, gd, data = robot.collision_model, robot.collision_model.createData(), \
        robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    pin.updateGeometryPlacements(robot.model, data, gm, gd)
    out = {}
    for i, g in enumerate(gm.geometryObjects):
        if not g.meshPath.endswith(".stl"):
            continue
        M = gd.oMg[i]
        W = np.asarray(g.geometry.vertices()) @ M.rotation.T + M.translation
        out[g.name] = 0.5 * (W.min(axis=0) + W.max(axis=0))
    return out


def test_ur5_visual_parts_sit_on_the_collision_parts(ur5, monkeypatch):
    q = np.zeros(ur5.nq)
    coll = _collision_centres(ur5, q)
    assert len(coll) == 7
    drawn = _drawn_centres(ur5, q, viz.show(ur5, q=q).html())
    for name, c in coll.items():
        assert drawn[name] is not None, name
        assert np.linalg.norm(drawn[name] - c) < 0.005, (name, drawn[name], c)
    # the compact DAE text (where a file is not sent as binary parts) is drawn whole too
    monkeypatch.setattr(meshes, "mesh_parts", lambda *a, **k: None)
    compact = _drawn_centres(ur5, q, viz.show(ur5, q=q).html())
    for name, c in coll.items():
        assert compact[name] is not None, name
        assert np.linalg.norm(compact[name] - c) < 0.005, (name, compact[name], c)
    # the check sees the original files' defect: parts the viewer cannot draw
    monkeypatch.setattr(meshes, "compact_dae", lambda *a, **k: None)
    original = _drawn_centres(ur5, q, viz.show(ur5, q=q).html())
    off = [n for n, c in coll.items()
           if original[n] is None or np.linalg.norm(original[n] - c) > 0.005]
    assert len(off) >= 3, off


def test_compact_dae_matches_pinocchio_and_falls_back(ur5, tmp_path):
    for g in ur5.visual_model.geometryObjects:
        g.geometry.computeLocalAABB()
        b = g.geometry.aabb_local
        text = meshes.compact_dae(g.meshPath, (np.asarray(b.min_), np.asarray(b.max_)))
        assert text is not None, g.name
        parts = _viewer_parts(text)
        assert all(ok for ok, _ in parts)  # one primitive per geometry: all drawn
        P = np.vstack([P for _, P in parts])
        assert np.allclose(P.min(axis=0), b.min_, atol=2e-4)
        assert np.allclose(P.max(axis=0), b.max_, atol=2e-4)
        wrong = (np.asarray(b.min_) + 0.1, np.asarray(b.max_) + 0.1)
        assert meshes.compact_dae(g.meshPath, wrong) is None  # refused, original used
    bad = tmp_path / "bad.dae"
    bad.write_text("<COLLADA><not closed")
    assert meshes.compact_dae(bad) is None
    assert meshes.compact_dae(tmp_path / "missing.dae") is None


NS = "http://www.collada.org/2005/11/COLLADASchema"
SMALL_DAE = f"""<?xml version="1.0"?>
<COLLADA xmlns="{NS}" version="1.4.1">
<asset><unit meter="0.01"/><up_axis>Z_UP</up_axis></asset>
<library_effects><effect id="red-fx"><profile_COMMON><technique sid="c"><phong>
<diffuse><color>1 0 0 1</color></diffuse></phong></technique></profile_COMMON></effect>
<effect id="blue-fx"><profile_COMMON><technique sid="c"><phong>
<diffuse><color>0 0 1 1</color></diffuse></phong></technique></profile_COMMON></effect>
</library_effects>
<library_materials><material id="red"><instance_effect url="#red-fx"/></material>
<material id="blue"><instance_effect url="#blue-fx"/></material></library_materials>
<library_geometries><geometry id="g"><mesh>
<source id="g-p"><float_array id="g-pa" count="15">0 0 0 10 0 0 10 10 0 0 10 0 5 5 10</float_array>
<technique_common><accessor source="#g-pa" count="5" stride="3"><param name="X" type="float"/>
<param name="Y" type="float"/><param name="Z" type="float"/></accessor></technique_common></source>
<vertices id="g-v"><input semantic="POSITION" source="#g-p"/></vertices>
<polylist count="1" material="m1"><input semantic="VERTEX" source="#g-v" offset="0"/>
<vcount>4</vcount><p>0 1 2 3</p></polylist>
<triangles count="1" material="m2"><input semantic="VERTEX" source="#g-v" offset="0"/>
<p>0 1 4</p></triangles>
</mesh></geometry></library_geometries>
<library_visual_scenes><visual_scene id="s"><node id="a"><translate>100 0 0</translate>
<rotate>0 0 1 90</rotate><node id="b"><scale>2 2 2</scale>
<instance_geometry url="#g"><bind_material><technique_common>
<instance_material symbol="m1" target="#red"/><instance_material symbol="m2" target="#blue"/>
</technique_common></bind_material></instance_geometry></node></node></visual_scene>
</library_visual_scenes><scene><instance_visual_scene url="#s"/></scene></COLLADA>
"""


def test_compact_dae_applies_the_scene_graph_and_splits_materials(tmp_path):
    path = tmp_path / "small.dae"
    path.write_text(SMALL_DAE)
    text = meshes.compact_dae(path)
    assert text is not None
    parts = _viewer_parts(text)
    assert len(parts) == 2 and all(ok for ok, _ in parts)  # one geometry per material
    root = ET.fromstring(text)
    tri = [el for el in root.iter(f"{{{NS}}}triangles")]
    assert [int(t.get("count")) for t in tri] == [2, 1]  # the quad fanned into 2 triangles
    bound = {im.get("symbol"): im.get("target") for im in root.iter(f"{{{NS}}}instance_material")}
    assert bound == {"m1": "#red", "m2": "#blue"}
    assert len(list(root.iter(f"{{{NS}}}effect"))) == 2  # the materials are kept
    # node transforms and the unit (cm) applied: x' = 1 - 0.02 y, y' = 0.02 x
    P = np.vstack([P for _, P in parts])
    expect = np.array([[1.0, 0.0, 0.0], [1.0, 0.2, 0.0], [0.8, 0.2, 0.0], [0.8, 0.0, 0.0],
                       [0.9, 0.1, 0.2]])
    for e in expect:
        assert np.linalg.norm(P - e, axis=1).min() < 1e-4, e
    # textures are not converted (the original file is used)
    textured = tmp_path / "textured.dae"
    textured.write_text(SMALL_DAE.replace(
        "<library_effects>", '<library_images><image id="i"><init_from>t.png</init_from>'
        "</image></library_images><library_effects>"))
    assert meshes.compact_dae(textured) is None


# ---------------------------------------------------------------- in a browser
def _chromium() -> str:
    exe = os.environ.get("KDGC_CHROMIUM") or shutil.which("chromium") or \
        shutil.which("chromium-browser")
    if exe is None and Path("/usr/bin/chromium").exists():
        exe = "/usr/bin/chromium"
    if exe is None:
        msg = "headless Chromium not found; install it with `apt-get install chromium`"
        if os.environ.get("CI", "").lower() in ("true", "1", "yes"):
            pytest.fail(msg)
        pytest.skip(msg)
    return exe


PROBE = """<script>
setTimeout(function () {
  var T = MeshCat.THREE, out = {};
  viewer.scene.updateMatrixWorld(true);
  viewer.scene.traverse(function (o) {
    if (o.type !== "Mesh") return;
    var p = o.parent;
    while (p && !/_link_0$/.test(p.name)) p = p.parent;
    if (!p) return;
    var mats = Array.isArray(o.material) ? o.material : [o.material];
    var b = new T.Box3().setFromObject(o), c = new T.Vector3();
    b.getCenter(c);
    out[p.name] = {nested: mats.filter(Array.isArray).length,
                          groups: o.geometry.groups.length, centre: [c.x, c.y, c.z]};
  });
  var pre = document.createElement("pre");
  pre.id = "probe"; pre.textContent = JSON.stringify(out); document.body.appendChild(pre);
}, 2000);
</script></body>"""


def test_ur5_meshes_are_drawn_whole_in_a_browser(ur5, tmp_path):
    """In Chromium, no UR5 link mesh has a nested material array (an undrawn part)."""
    import html as _html
    import json

    exe = _chromium()
    page = tmp_path / "ur5.html"
    page.write_text(viz.show(ur5, q=np.zeros(ur5.nq)).html().replace("</body>", PROBE),
                    encoding="utf-8")
    profile = tmp_path / "profile"
    profile.mkdir()
    r = subprocess.run([exe, "--headless", "--no-sandbox", "--disable-gpu",
                        "--enable-unsafe-swiftshader", "--virtual-time-budget=8000",
                        "--dump-dom", f"--user-data-dir={profile}",
                        "--disable-background-networking", "--disable-component-update",
                        "--no-first-run", page.resolve().as_uri()],
                       capture_output=True, text=True, timeout=180)
    m = re.search(r'<pre id="probe">(.*?)</pre>', r.stdout, re.S)
    assert m, r.stderr[-2000:]
    seen = json.loads(_html.unescape(m.group(1)))
    assert len(seen) == 7, sorted(seen)
    for name, info in seen.items():
        assert info["nested"] == 0, (name, info)
