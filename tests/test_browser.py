"""A real browser plays the exported HTML replay from disk.

Headless Chromium opens the page with ``file://`` (no server, no network) and
takes a screenshot; the picture must show the robot: it differs clearly from
the same scene exported without the robot, and neither is blank.

Chromium may capture the page at any moment of the looping animation, under load
even before its clock has advanced (frame 0). The checks therefore hold at every
frame: the replayed run starts after the force step (a run starts with f = 0,
where the arrow has zero length), and the arrow's red pixels are counted against
a screenshot of the same page whose arrow has zero length (the legend's red
swatch is in both).

Where Chromium is missing the test skips (install it with
``apt-get install chromium``); in CI (``CI=true``) it fails instead, since
``.ci/run`` installs it.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import kdgc
from kdgc import viz
from kdgc.experiments import paper_wall

WINDOW = (1000, 800)
ARROW_RED = (0.84, 0.16, 0.16)  # the force arrow (and its legend swatch)
INSTALL_HINT = "install it with `apt-get install chromium` (Debian/Ubuntu) to run this test"


def find_chromium() -> str | None:
    """$KDGC_CHROMIUM, else chromium / chromium-browser on PATH, else /usr/bin/chromium."""
    exe = os.environ.get("KDGC_CHROMIUM") or shutil.which("chromium") or \
        shutil.which("chromium-browser")
    if exe is None and Path("/usr/bin/chromium").exists():
        exe = "/usr/bin/chromium"
    return exe


def chromium() -> str:
    """Path of the Chromium binary, or skip (fail in CI) with how to install it."""
    exe = find_chromium()
    if exe is None:
        msg = f"headless Chromium not found; {INSTALL_HINT}"
        if os.environ.get("CI", "").lower() in ("true", "1", "yes"):
            pytest.fail(f"CI=true but {msg} (.ci/run installs it)")
        pytest.skip(msg)
    return exe


def screenshot(page: Path, out: Path, tmp: Path, budget_ms: int = 8000) -> np.ndarray:
    """Open ``page`` from disk in headless Chromium; the screenshot as RGB floats (H, W, 3)."""
    import matplotlib.image

    profile = tmp / f"profile-{out.stem}"
    profile.mkdir()
    cmd = [chromium(), "--headless", "--no-sandbox", "--disable-gpu",
           "--enable-unsafe-swiftshader", f"--virtual-time-budget={budget_ms}",
           f"--screenshot={out}", f"--window-size={WINDOW[0]},{WINDOW[1]}",
           f"--user-data-dir={profile}", "--disable-background-networking",
           "--disable-component-update", "--disable-sync", "--no-first-run",
           page.resolve().as_uri()]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.exists(), f"no screenshot (exit {r.returncode}):\n{r.stderr[-2000:]}"
    img = matplotlib.image.imread(str(out))[..., :3].astype(float)
    assert img.shape[:2] == (WINDOW[1], WINDOW[0])
    return img


def near(img: np.ndarray, rgb, tol: float = 0.12) -> float:
    """Fraction of pixels within ``tol`` (RGB distance, 0..1 scale) of a color."""
    return float(np.mean(np.linalg.norm(img - np.asarray(rgb), axis=2) < tol))


def red_arrow(img: np.ndarray, reference: np.ndarray) -> float:
    """Fraction of the pixels red (the force arrow's colour) in ``img`` but not in
    ``reference`` (the same page with a zero-length arrow: the legend swatch is in both)."""
    def red(x):
        return np.linalg.norm(x - np.asarray(ARROW_RED), axis=2) < 0.15

    return float(np.mean(red(img) & ~red(reference)))


def after(res, t0: float):
    """The run ``res`` from t0 [s] on (same times, robot, surface and references)."""
    k = int(np.searchsorted(res.t, t0 - 1e-9))
    arrays = {n: getattr(res, n)[k:] for n in res._ARRAYS if getattr(res, n) is not None}
    return dataclasses.replace(res, **arrays,
                               diagnostics={n: v[k:] for n, v in res.diagnostics.items()})


def assert_rendered(img: np.ndarray):
    """Not blank: WebGL drew kdgc's background gradient (light top, darker bottom)."""
    assert img.std() > 0.02, "blank screenshot"
    top = np.median(img[30:60, -100:-10], axis=(0, 1))
    bottom = np.median(img[-30:, -100:-10], axis=(0, 1))
    assert top.mean() - bottom.mean() > 0.08, f"no rendered background: {top} vs {bottom}"


def assert_robot_drawn(with_robot: np.ndarray, without: np.ndarray, min_changed: float):
    for img in (with_robot, without):
        assert_rendered(img)
    changed = np.abs(with_robot - without).max(axis=2) > 0.15
    assert changed.mean() > min_changed, f"only {changed.mean():.2%} of the pixels changed"


@pytest.fixture(scope="module")
def hybrid_short():
    """The paper's hybrid run, 0.4 s, replayed from 50 ms: after the force step at t = 0
    (f(0) = 0, no arrow) the force stays above 9 N, so every frame of the animation, and
    the page before it starts, draws the arrow (at least ~1e-3 of the pixels)."""
    res = after(paper_wall("hybrid", duration=0.4), 0.05)
    assert np.linalg.norm(res.f, axis=1).min() > 8.0
    return res


def test_html_replay_draws_the_robot(hybrid_short, tmp_path):
    chromium()
    page = viz.export_html(hybrid_short, tmp_path / "replay.html", speed=0.5)
    empty = viz.export_html(hybrid_short, tmp_path / "empty.html", speed=0.5,
                            robot_visible=False)
    no_arrow = viz.export_html(hybrid_short, tmp_path / "no_arrow.html", speed=0.5,
                               force_scale=1e-9)  # the arrow has zero length in every frame
    a = screenshot(page, tmp_path / "replay.png", tmp_path)
    b = screenshot(empty, tmp_path / "empty.png", tmp_path)
    ref = screenshot(no_arrow, tmp_path / "no_arrow.png", tmp_path)
    assert_robot_drawn(a, b, min_changed=0.01)
    assert_rendered(ref)
    # the links' own colours (planar3.urdf: link1 blue, link2 orange) appear only with the robot
    for rgb in ((0.20, 0.45, 0.75), (0.85, 0.50, 0.15)):
        assert near(a, rgb) > 0.001 and near(b, rgb) < 1e-4, rgb
    # the surface (tan slab) and the force arrow (red) are drawn in both pictures
    for img in (a, b):
        arrow = red_arrow(img, ref)
        assert arrow > 5e-4, f"force arrow: {arrow:.2e} of the pixels red (expected > 5e-4)"
        assert near(img, (0.85, 0.76, 0.62), 0.1) > 1e-3  # wall slab, semi-transparent tan


def test_html_panda_meshes_are_drawn(tmp_path):
    """example-robot-data's package:// DAE meshes end up in the page and render."""
    chromium()
    robot = kdgc.load_robot("panda")
    page = viz.show(robot).save_html(tmp_path / "panda.html")
    empty = viz.Scene(robot, robot_visible=False).save_html(tmp_path / "panda_empty.html")
    a = screenshot(page, tmp_path / "panda.png", tmp_path)
    b = screenshot(empty, tmp_path / "panda_empty.png", tmp_path)
    assert_robot_drawn(a, b, min_changed=0.01)
    dark = (0.15, 0.15, 0.15)  # the Panda's black joint rings (textured DAE meshes)
    assert near(a, dark) > 0.002 and near(b, dark) < 0.001


def test_missing_chromium_skips_locally_and_fails_in_ci(monkeypatch):
    import sys

    module = sys.modules[__name__]
    monkeypatch.setattr(module, "find_chromium", lambda: None)
    monkeypatch.setenv("CI", "false")
    with pytest.raises(pytest.skip.Exception, match="apt-get install chromium"):
        chromium()
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="apt-get install chromium"):
        chromium()
