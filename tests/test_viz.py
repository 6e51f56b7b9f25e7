"""kdgc.viz: scene building, the self-contained HTML replay, the live viewer, errors.

Nothing here needs a display or a browser (see test_browser.py for that); only
the live-viewer tests start meshcat's server, and they check it is stopped.
"""

from __future__ import annotations

import base64
import os
import re
from pathlib import Path

import numpy as np
import pytest
import umsgpack

import kdgc
from kdgc import viz
from kdgc.cli import _write_runs, main
from kdgc.experiments import paper_wall
from kdgc.viz import shapes

CMD = re.compile(r'kdgcCommand\("([A-Za-z0-9+/=]*)"\);')


def commands(html: str) -> list[dict]:
    """The meshcat commands embedded in an exported page, decoded."""
    return [umsgpack.unpackb(base64.b64decode(b)) for b in CMD.findall(html)]


def paths(scene: viz.Scene) -> set[str]:
    """Every node path of the recorded scene."""
    out = set()

    def walk(node, prefix):
        for name, child in node.items():
            p = f"{prefix}/{name}"
            out.add(p)
            walk(child, p)

    walk(scene.window.tree, "")
    return out


def server_children() -> list[int]:
    """PIDs of meshcat server processes started by this test process."""
    me = os.getpid()
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ")
            ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        if b"meshcat.servers.zmqserver" in cmd and ppid == me:
            pids.append(int(d.name))
    return pids


@pytest.fixture(scope="module")
def short_run():
    """The paper's hybrid run cut to 0.2 s (robot, wall and reference attached)."""
    return paper_wall("hybrid", duration=0.2)


# ---------------------------------------------------------------- scene building
def test_scene_records_robot_without_server(planar3):
    scene = viz.show(planar3)
    assert not scene.live and scene.url is None
    p = paths(scene)
    names = [g.name for g in planar3.visual_model.geometryObjects]
    for name in names:
        assert f"/meshcat/robot/visuals/{name}" in p
    # every visual has an object and a placement at q0
    for name in names:
        node = scene.window.tree.find(["meshcat", "robot", "visuals", name])
        assert node.object is not None and node.transform is not None
    tip = planar3.tip_placement(planar3.q0).translation
    assert np.allclose(scene.tip(), tip) and abs(scene.plane_z) < 1e-12


def test_display_moves_the_robot(planar3):
    scene = viz.show(planar3)
    node = scene.window.tree.find(["meshcat", "robot", "visuals", "link3_0"])
    before = node.transform
    scene.display(planar3.q0 + 0.3)
    assert node.transform != before
    cmd = umsgpack.unpackb(node.transform)
    M = np.array(cmd["matrix"]).reshape(4, 4).T
    import pinocchio as pin

    data = planar3.model.createData()
    pin.forwardKinematics(planar3.model, data, planar3.q0 + 0.3)
    gm = planar3.visual_model
    gd = gm.createData()
    pin.updateGeometryPlacements(planar3.model, data, gm, gd)
    assert np.allclose(M, gd.oMg[gm.getGeometryId("link3_0")].homogeneous, atol=1e-6)


def test_surfaces_planar(planar3):
    scene = viz.show(planar3)
    wall = kdgc.Plane(point=[0.4, 0.0], normal=[1.0, 0.0])
    parts = shapes.surface_parts(wall, 2, [0.4, 0.0], extent=1.0, thickness=0.03, height=0.1)
    (name, box, T), = parts
    assert box.lengths == [0.03, 1.0, 0.1]
    assert np.allclose(T[:3, 3], [0.415, 0.0, 0.0])  # on the material side x > 0.4
    assert np.allclose(T[:3, 0], [1.0, 0.0, 0.0]) and np.allclose(T[:3, 2], [0.0, 0.0, 1.0])
    disc = kdgc.Sphere(center=[0.7, 0.0], radius=0.3)
    (name, cyl, T), = shapes.surface_parts(disc, 2, [0.4, 0.0])
    assert name == "disc" and cyl.radiusTop == 0.3 and np.allclose(T[:3, 3], [0.7, 0.0, 0.0])
    assert np.allclose(T[:3, :3] @ shapes.EY, shapes.EZ)  # extruded along z
    scene.draw_surface(disc)
    assert "/meshcat/kdgc/surface/disc" in paths(scene)
    scene.draw_surface(wall)  # replaces the previous surface
    p = paths(scene)
    assert "/meshcat/kdgc/surface/plane" in p and "/meshcat/kdgc/surface/disc" not in p


def test_surfaces_3d(panda_position):
    c = np.array([0.3, 0.0, 0.5])
    table = kdgc.Plane(point=[0.0, 0.0, 0.5], normal=[0.0, 0.0, -1.0])
    (_, box, T), = shapes.surface_parts(table, 3, c + [0.0, 0.1, 0.2], extent=0.6)
    assert box.lengths == [0.6, 0.6, 0.03]
    assert np.allclose(T[:3, 3], [0.3, 0.1, 0.485])  # centred under c, slab below the plane
    assert np.allclose(T[:3, 2], [0.0, 0.0, -1.0])
    ball = kdgc.Sphere(center=c, radius=0.3)
    (_, sph, T), = shapes.surface_parts(ball, 3, c)
    assert sph.radius == 0.3 and np.allclose(T[:3, 3], c)
    cyl = kdgc.Cylinder(point=[0.0, 0.0, 0.0], axis=[1.0, 0.0, 0.0], radius=0.1)
    (_, g, T), = shapes.surface_parts(cyl, 3, [0.5, 0.2, 0.0], extent=0.4)
    assert g.height == 0.4 and np.allclose(T[:3, 3], [0.5, 0.0, 0.0])
    assert np.allclose(T[:3, :3] @ shapes.EY, [1.0, 0.0, 0.0])
    both = table.intersect(cyl)
    assert [n for n, _, _ in shapes.surface_parts(both, 3, c)] == ["plane_0", "cylinder_1"]
    scene = viz.show(panda_position)
    scene.draw_surface(ball)
    scene.frame()
    assert "/meshcat/kdgc/surface/sphere" in paths(scene)


def test_surface_errors(planar3):
    scene = viz.show(planar3)
    implicit = kdgc.ImplicitSurface(lambda p: p[0], lambda p: np.array([1.0, 0.0]),
                                    lambda p: np.zeros((2, 2)))
    with pytest.raises(kdgc.ConfigurationError, match="Plane, Sphere, Cylinder"):
        scene.draw_surface(implicit)
    with pytest.raises(kdgc.SurfaceMismatch, match="3-D"):
        scene.draw_surface(kdgc.Plane(point=[0.4, 0.0, 0.0], normal=[1.0, 0.0, 0.0]))
    with pytest.raises(kdgc.ConfigurationError, match="extent"):
        scene.draw_surface(kdgc.Plane(point=[0.4, 0.0], normal=[1.0, 0.0]), extent=-1.0)


def test_arrow_length_and_direction():
    arrow = shapes.Arrow(width=0.005)
    tip = np.array([0.4, 0.1, 0.0])
    pose = arrow.pose(tip, [0.2, 0.0, 0.0])
    base, quat, _ = pose[""]
    assert np.allclose(base, tip)  # the tail sits on the contact point
    T = shapes.transform_of(base, quat, np.ones(3))
    assert np.allclose(T[:3, :3] @ shapes.EY, [1.0, 0.0, 0.0])  # along f
    head_pos, _, head_scale = pose["head"]
    assert np.isclose(head_pos[1] + 0.5 * arrow.head * head_scale[1], 0.2)  # total length
    shaft_pos, _, shaft_scale = pose["shaft"]
    assert np.isclose(shaft_scale[1], 0.2 - arrow.head)
    # a zero force keeps the last direction and shrinks the arrow
    base0, quat0, _ = arrow.pose(tip, np.zeros(3))[""]
    assert np.allclose(quat0, quat) and arrow.pose(tip, np.zeros(3))["head"][2][1] < 1e-4
    with pytest.raises(kdgc.ConfigurationError):
        shapes.Arrow(width=0.0)


def test_draw_force_and_paths(planar3):
    scene = viz.show(planar3)
    scene.draw_force([50.0, 0.0], scale=0.004)
    node = scene.window.tree.find(["meshcat", "kdgc", "force", "head"])
    M = np.array(umsgpack.unpackb(node.transform)["matrix"]).reshape(4, 4).T
    # head tip 0.2 m from the tool along +x: base translation + head offset
    base = scene.window.tree.find(["meshcat", "kdgc", "force"])
    B = np.array(umsgpack.unpackb(base.transform)["matrix"]).reshape(4, 4).T
    assert np.allclose(B[:3, 3], scene.tip())
    assert np.isclose((B @ M)[0, 3] - scene.tip()[0] + 0.5 * scene._arrow.head, 0.2)
    scene.draw_path([[0.4, -0.4], [0.4, 0.4]], name="desired", label="desired path")
    obj = umsgpack.unpackb(scene.window.tree.find(["meshcat", "kdgc", "desired"]).object)
    assert obj["object"]["object"]["type"] == "Line"
    with pytest.raises(kdgc.ConfigurationError, match="at least 2 points"):
        scene.draw_path([[0.4, 0.0]])
    with pytest.raises(kdgc.ConfigurationError, match="scale"):
        scene.draw_force([1.0, 0.0], scale=0.0)
    with pytest.raises(kdgc.NonFiniteError):
        scene.draw_force([np.nan, 0.0])


def test_camera_frames_the_scene(planar3):
    scene = viz.show(planar3)
    scene.draw_surface(kdgc.Plane(point=[0.4, 0.0], normal=[1.0, 0.0]), center=[0.4, 0.0])
    scene.frame()
    target, position = scene._camera
    assert 0.0 < target[0] < 0.5 and position[2] > target[2] + 0.5  # looking down at the arm
    shift = umsgpack.unpackb(scene.window.tree.find(["meshcat"]).transform)["matrix"]
    assert np.allclose(np.array(shift).reshape(4, 4).T[:3, 3], -target)
    with pytest.raises(kdgc.ConfigurationError):
        scene.set_camera([0, 0, 0], [0, 0, 0])
    with pytest.raises(kdgc.ShapeError):
        scene.set_camera([0, 0], [1, 1, 1])


def test_recording_window_semantics(planar3):
    scene = viz.show(planar3)
    w = scene.window
    node = scene.vis["kdgc/x"]
    node.set_object(shapes.polyline(np.eye(3), 0))
    node.set_property("visible", False)
    assert len(w.tree.find(["meshcat", "kdgc", "x"]).properties) == 1
    node.set_object(shapes.polyline(np.eye(3), 0))  # set_object clears the properties
    assert w.tree.find(["meshcat", "kdgc", "x"]).properties == []
    node.delete()
    assert "x" not in w.tree.find(["meshcat", "kdgc"])


def test_errors(planar3):
    bare = kdgc.load_robot("planar3", load_visuals=False)
    with pytest.raises(kdgc.ConfigurationError, match="load_visuals=True"):
        viz.show(bare)
    with pytest.raises(kdgc.KdgcError, match="kdgc.Robot"):
        viz.show("planar3")
    with pytest.raises(kdgc.ConfigurationError, match="geometry"):
        viz.Scene(planar3, geometry="wireframe")
    scene = viz.show(planar3)
    with pytest.raises(kdgc.ShapeError, match=r"\(3,\)"):
        scene.display([0.0, 0.0])
    with pytest.raises(kdgc.NonFiniteError):
        scene.display([0.0, np.inf, 0.0])


def test_desired_path_matches_reference(short_run):
    from_ref = viz.desired_path(short_run)
    assert from_ref.shape == (len(short_run.t), 2)
    assert np.allclose(from_ref, short_run.diagnostics["p_d"], atol=1e-12)
    loaded = kdgc.SimulationResult(**{k: getattr(short_run, k) for k in
                                      ("t", "q", "v", "tau", "p", "pdot", "f", "energy")},
                                   diagnostics=short_run.diagnostics, meta=short_run.meta)
    assert np.allclose(viz.desired_path(loaded), from_ref)  # falls back to the p_d diagnostic
    assert viz.desired_path(short_run, reference=None) is None
    with pytest.raises(kdgc.ConfigurationError):
        viz.desired_path(short_run, reference="nope")


# ---------------------------------------------------------------- HTML replay
def test_export_html_is_self_contained_and_animated(short_run, tmp_path):
    path = viz.export_html(short_run, tmp_path / "run.html", speed=0.5, fps=20)
    html = path.read_text(encoding="utf-8")
    assert html.startswith("<!DOCTYPE html>") and "new MeshCat.Viewer(" in html
    assert len(html) > 800_000  # meshcat's viewer is inlined
    # no external resource: no script/link/img pointing at http(s), no src= at all
    assert not re.search(r"<script[^>]*\ssrc\s*=", html)
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html)
    # the title names the run: its name, then the robot, the law and the surface
    assert "<title>paper_wall/hybrid · planar3 (3 joints, task xy) · hybrid position/force " \
        "control · plane x = 0.4 m" in html
    cmds = commands(html)
    kinds = [c["type"] for c in cmds]
    assert kinds[-1] == "set_animation" and kinds.count("set_animation") == 1
    assert {"set_object", "set_transform", "set_property"} <= set(kinds)
    anim = cmds[-1]
    assert anim["options"]["play"] is True and anim["options"]["repetitions"] == float("inf")
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    n_frames = int(np.floor(0.2 / 0.5 * 20 + 1e-9)) + 1
    for g in short_run.robot.visual_model.geometryObjects:
        clip = clips[f"/meshcat/robot/visuals/{g.name}"]
        assert clip["fps"] == 20
        tracks = {t["name"]: t for t in clip["tracks"]}
        assert set(tracks) == {".position", ".quaternion"}
        assert len(tracks[".position"]["keys"]) == n_frames
    # the force arrow grows with the measured force
    shaft = {t["name"]: t for t in clips["/meshcat/kdgc/force/shaft"]["tracks"]}
    lengths = [k["value"][1] for k in shaft[".scale"]["keys"]]
    assert lengths[0] < 1e-5 < max(lengths)  # no contact force at t = 0
    assert "/meshcat/kdgc/target" in clips
    drawn = {c["path"] for c in cmds if c["type"] == "set_object"}
    assert {"/meshcat/kdgc/surface/plane", "/meshcat/kdgc/desired",
            "/meshcat/kdgc/trajectory", "/meshcat/kdgc/force/head"} <= drawn


def test_animated_tip_follows_the_run(short_run):
    scene = viz.replay(short_run, speed=1.0, fps=50)
    anim = commands(scene.html())[-1]
    clip = {a["path"]: a["clip"] for a in anim["animations"]}["/meshcat/robot/visuals/tip_0"]
    pos = {t["name"]: t for t in clip["tracks"]}[".position"]["keys"]
    k = int(round(pos[-1]["time"] / 50.0 / short_run.dt))
    assert np.allclose(pos[-1]["value"][:2], short_run.p[k], atol=1e-9)


def test_replay_errors(short_run, tmp_path):
    loaded = kdgc.SimulationResult(**{k: getattr(short_run, k) for k in
                                      ("t", "q", "v", "tau", "p", "pdot", "f", "energy")},
                                   meta=short_run.meta)
    with pytest.raises(kdgc.ConfigurationError, match="robot="):
        viz.replay(loaded)
    scene = viz.replay(loaded, robot=short_run.robot, surface=None, reference=None)
    assert "/meshcat/kdgc/surface" not in paths(scene)
    with pytest.raises(kdgc.ConfigurationError, match="speed"):
        viz.replay(short_run, speed=0.0)
    with pytest.raises(kdgc.ShapeError):
        viz.replay(short_run, robot=kdgc.load_robot("panda"))
    with pytest.raises(kdgc.ConfigurationError, match="live"):
        viz.show(short_run.robot).play(short_run)


def test_cli_write_runs_adds_replays(short_run, tmp_path, capsys, monkeypatch):
    _write_runs({"hybrid": short_run}, tmp_path, lambda n: f"title {n}")
    out = capsys.readouterr().out
    html = (tmp_path / "hybrid.html").read_text(encoding="utf-8")
    assert "replay:" in out and "<title>title hybrid</title>" in html
    assert commands(html)[-1]["type"] == "set_animation"
    # html=False: no replay (the figure, drawn above, is not drawn a second time)
    import kdgc.experiments

    monkeypatch.setattr(kdgc.experiments, "plot_run", lambda res, path, title=None: None)
    _write_runs({"again": short_run}, tmp_path / "no", str, html=False)
    assert (tmp_path / "no" / "again.npz").is_file()
    assert not (tmp_path / "no" / "again.html").exists()


def test_cli_view_html(tmp_path, capsys):
    path = tmp_path / "panda.html"
    assert main(["view", "panda", "--html", str(path), "--no-wait"]) == 0
    html = path.read_text(encoding="utf-8")
    objects = [c for c in commands(html) if c["type"] == "set_object"]
    meshes = [c for c in objects if c["path"].startswith("/meshcat/robot/visuals/")]
    # every link's DAE mesh, package:// paths resolved, sent as binary arrays: a group
    # of meshes (one per material) holding the file's triangles (as Pinocchio read them)
    panda = kdgc.load_robot("panda")
    tris = {f"/meshcat/robot/visuals/{g.name}": g.geometry.num_tris
            for g in panda.visual_model.geometryObjects}
    assert len(meshes) == 11 and {c["path"] for c in meshes} == set(tris)
    for c in meshes:
        obj = c["object"]
        assert obj["object"]["type"] == "Group" and obj["geometries"], c["path"]
        assert len(obj["object"]["children"]) == len(obj["geometries"]) == len(obj["materials"])
        n = 0
        for g in obj["geometries"]:
            pos, index = g["data"]["attributes"]["position"], g["data"]["index"]
            assert pos["type"] == "Float32Array" and len(pos["array"].data) > 0
            assert index["type"] in ("Uint16Array", "Uint32Array")
            n += len(index["array"].data) // (6 if index["type"] == "Uint16Array" else 12)
        assert abs(n - tris[c["path"]]) <= 1e-3 * tris[c["path"]], (c["path"], n)
    assert "no server" in capsys.readouterr().out
    assert main(["view", "nonexistent", "--no-wait"]) == 2


# ---------------------------------------------------------------- live viewer
def test_live_viewer_starts_mirrors_and_stops(planar3, short_run):
    before = set(server_children())
    with viz.view(planar3) as scene:
        proc = scene._live.server_proc
        assert scene.live and scene.url.startswith("http://127.0.0.1:")
        assert proc.poll() is None and proc.pid in set(server_children()) - before
        scene.play(short_run, speed=20.0)
        served = scene._live.get_scene()  # the server's own copy of the scene
        tip = scene.window.tree.find(["meshcat", "robot", "visuals", "tip_0"]).transform
        assert base64.b64encode(tip).decode("ascii") in served  # the last pose was mirrored
    assert proc.poll() is not None  # stopped when the block ends
    assert set(server_children()) <= before
    scene.close()  # closing twice is harmless


def test_cli_view_no_wait_stops_the_server(capsys):
    before = set(server_children())
    assert main(["view", "planar3", "--no-wait"]) == 0
    out = capsys.readouterr().out
    assert "http://127.0.0.1:" in out
    assert set(server_children()) <= before


def test_viz_needs_no_display(tmp_path):
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    code = ("import kdgc, kdgc.viz as v; s = v.show(kdgc.load_robot('planar3')); "
            f"s.save_html({str(tmp_path / 'x.html')!r}); "
            "import sys; sys.exit(1 if v.Scene(kdgc.load_robot('planar3')).live else 0)")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "x.html").stat().st_size > 800_000
