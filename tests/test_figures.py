"""What plot_run's figures show, read through matplotlib's objects on short runs:

* panel (a) of an impedance run has a labelled target line (the rest force when the
  run records it, else the depth of the virtual trajectory);
* no legend covers a plotted line (every panel, the twin axis included);
* the title names the robot, the law, the surface and the run;
* panel (b) is a log axis of the error magnitude: no tick reads "0".
"""

from __future__ import annotations

import numpy as np
import pytest

import kdgc
from kdgc.experiments import paper_wall, plot_run
from kdgc.experiments.paper import K_ENV
from kdgc.experiments.plots import ERROR_FLOOR_UM
from kdgc.experiments.validation import table_experiment

DURATION = 0.3  # [s]: the force ringing, the start of the slide and of the force ramp


@pytest.fixture(scope="module")
def runs(experiment_run, panda_position):
    """Short runs: the paper's hybrid and impedance runs (the impedance run records its
    rest force) and the Panda's impedance run on the table (which does not)."""
    return {
        "paper_hybrid": experiment_run("paper_wall", "hybrid", duration=DURATION),
        "paper_impedance": paper_wall("impedance", duration=DURATION),
        "panda_impedance": table_experiment(panda_position,
                                            "impedance", duration=DURATION,
                                            name="panda_table/position/impedance"),
    }


@pytest.fixture(scope="module")
def figures(runs, tmp_path_factory):
    """The figures as the CLI writes them (to a PNG, bare Figure), drawn."""
    out = tmp_path_factory.mktemp("figures")
    figs = {name: plot_run(res, out / f"{name}.png", title=name.replace("_", " "))
            for name, res in runs.items()}
    for fig in figs.values():
        fig.canvas.draw()
    return figs


def panel(fig, letter: str):
    """The main axes of panel ``letter`` ("a" … "f")."""
    (ax,) = [a for a in fig.axes if a.get_title().startswith(f"({letter})")]
    return ax


def companions(fig, ax):
    """``ax`` and the axes drawn in the same place (a twin axis)."""
    box = ax.get_position().bounds
    return [a for a in fig.axes if np.allclose(a.get_position().bounds, box)]


def suptitle(fig) -> str:
    return fig._suptitle.get_text() if fig._suptitle is not None else ""


def line_hits_box(xy_display: np.ndarray, box, step: float = 0.5) -> bool:
    """Whether a polyline (display coordinates) passes through ``box`` (x0, y0, x1, y1):
    every segment sampled every ``step`` pixels."""
    P = xy_display[np.all(np.isfinite(xy_display), axis=1)]
    x0, y0, x1, y1 = box

    def inside(Q):
        return (Q[:, 0] >= x0) & (Q[:, 0] <= x1) & (Q[:, 1] >= y0) & (Q[:, 1] <= y1)

    if inside(P).any():
        return True
    for a, b in zip(P[:-1], P[1:], strict=True):
        n = int(np.ceil(np.linalg.norm(b - a) / step))
        if n > 1:
            s = np.linspace(0.0, 1.0, n + 1)[:, None]
            if inside(a + s * (b - a)).any():
                return True
    return False


# ------------------------------------------------------------------ 1. target line
def test_the_panda_impedance_figure_shows_its_virtual_trajectory(runs, figures):
    res, fig = runs["panda_impedance"], figures["panda_impedance"]
    assert "f_F_d" not in res.diagnostics  # nothing to draw but the virtual trajectory
    group = companions(fig, panel(fig, "a"))
    assert len(group) == 2  # the force axis and the right axis of the target
    dashed = [ln for a in group for ln in a.get_lines()
              if ln.get_linestyle() == "--" and "virtual trajectory" in ln.get_label()]
    assert len(dashed) == 1
    target = dashed[0]
    # the depth φ(p_v) of the virtual trajectory, in mm: ≈ f / (K_F K_env/(K_F+K_env))
    p_v = res.diagnostics["p_d"]
    expect = np.array([res.surface.phi(p)[0] for p in p_v]) * 1e3
    np.testing.assert_allclose(target.get_ydata(), expect, rtol=0, atol=1e-9)
    K_F = 1000.0  # kdgc.ImpedanceParams() default, used by table_experiment
    k_eff = K_F * K_ENV / (K_F + K_ENV)
    # the force ramps from zero (no force step at t = 0), 0 → 30 N (LSPB), so does the depth
    depth = target.get_ydata()
    assert depth[0] == pytest.approx(0.0, abs=1e-9) and depth[-1] > 0.0
    assert np.all(np.diff(depth) >= -1e-12)
    f_ramp = kdgc.LSPB([0.0], [30.0], 1.0, 0.2)
    assert depth[-1] == pytest.approx(f_ramp(res.t[-1])[0][0] / k_eff * 1e3, rel=1e-6)
    # labelled: in the legend and on the right axis
    legend = [a.get_legend() for a in group if a.get_legend() is not None]
    assert len(legend) == 1
    texts = [t.get_text() for t in legend[0].get_texts()]
    assert any("virtual trajectory" in t for t in texts) and any("f_F" in t for t in texts)
    assert any("virtual depth" in a.get_ylabel() and "[mm]" in a.get_ylabel() for a in group)
    # the zero of the force and of the depth at the same height
    (a0, a1), (b0, b1) = (a.get_ylim() for a in group)
    assert a0 / a1 == pytest.approx(b0 / b1)


def test_the_paper_impedance_figure_shows_its_rest_force(runs, figures):
    res, fig = runs["paper_impedance"], figures["paper_impedance"]
    ax = panel(fig, "a")
    rest = [ln for ln in ax.get_lines() if "rest force" in ln.get_label()]
    assert len(rest) == 1
    np.testing.assert_allclose(rest[0].get_ydata(), res.diagnostics["f_F_d"][:, 0])
    assert any("rest force" in t.get_text() for t in ax.get_legend().get_texts())


def test_the_hybrid_figure_shows_the_desired_force(runs, figures):
    res, fig = runs["paper_hybrid"], figures["paper_hybrid"]
    ax = panel(fig, "a")
    assert len(companions(fig, ax)) == 1  # no right axis
    desired = [ln for ln in ax.get_lines() if "f_{F,d}" in ln.get_label()]
    assert len(desired) == 1
    np.testing.assert_allclose(desired[0].get_ydata(), res.diagnostics["f_F_d"][:, 0])


# ------------------------------------------------------------------ 2. legends
@pytest.mark.parametrize("name", ["paper_hybrid", "paper_impedance", "panda_impedance"])
def test_no_legend_covers_a_line(figures, name):
    fig = figures[name]
    renderer = fig.canvas.get_renderer()
    n_legends = 0
    for host in fig.axes:
        legend = host.get_legend()
        if legend is None:
            continue
        n_legends += 1
        bb = legend.get_window_extent(renderer)
        box = (bb.x0, bb.y0, bb.x1, bb.y1)
        # inside the figure and inside its own panel (not over a neighbour)
        fb = fig.bbox
        assert fb.x0 <= bb.x0 and bb.x1 <= fb.x1 and fb.y0 <= bb.y0 and bb.y1 <= fb.y1
        assert host.bbox.contains(bb.x0, bb.y0) and host.bbox.contains(bb.x1, bb.y1)
        for ax in companions(fig, host):
            for line in ax.get_lines():
                xy = line.get_transform().transform(np.asarray(line.get_xydata(), float))
                assert not line_hits_box(xy, box), (
                    f"{name}: the legend of {host.get_title()!r} covers {line.get_label()!r}")
    assert n_legends == 4  # (a) (on its twin axis if it has one), (d), (e), (f)


def test_the_legend_of_many_null_velocities_gets_room(figures):
    """The Panda's four null velocities with their desired values fill the panel: the
    legend moves to where there is no data (the y-range grows, the data stay in view)."""
    fig = figures["panda_impedance"]
    ax = panel(fig, "d")
    assert ax.get_legend() is not None
    lo, hi = ax.get_ylim()
    for line in ax.get_lines():
        y = np.asarray(line.get_ydata(), float)
        assert lo <= np.nanmin(y) and np.nanmax(y) <= hi


# ------------------------------------------------------------------ 3. titles
@pytest.mark.parametrize("name, robot, law, surface", [
    ("paper_hybrid", "planar3", "hybrid position/force control", "plane x = 0.4 m"),
    ("paper_impedance", "planar3", "impedance control", "plane x = 0.4 m"),
    ("panda_impedance", "panda", "impedance control", "plane z = "),
])
def test_the_title_describes_the_run(runs, figures, name, robot, law, surface):
    text = suptitle(figures[name])
    lines = text.split("\n")
    assert lines[0] == name.replace("_", " ")  # the caller's title first
    rest = " ".join(lines[1:])
    for part in (robot, law, surface, runs[name].meta["experiment"]):
        assert part in rest, (part, text)
    assert f"{runs[name].v.shape[1]} joints" in rest


def test_the_title_without_a_caller_title(runs):
    res = runs["panda_impedance"]
    fig = plot_run(res)
    try:
        text = suptitle(fig)
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)
    assert text.startswith("panda (7 joints, task position)")
    assert "impedance control" in text and "panda_table/position/impedance" in text


def test_a_loaded_run_keeps_its_description(runs, tmp_path):
    """A result read from .npz carries no robot nor surface: the title comes from its
    meta and diagnostics, panel (a) has no target to draw, and nothing fails."""
    path = runs["panda_impedance"].save(tmp_path / "run.npz")
    res = kdgc.SimulationResult.load(path)
    assert res.surface is None
    fig = plot_run(res, tmp_path / "run.png")
    text = suptitle(fig)
    assert "panda" in text and "impedance control" in text
    assert (tmp_path / "run.png").stat().st_size > 10_000


# ------------------------------------------------------------------ 4. error axis
@pytest.mark.parametrize("name", ["paper_hybrid", "paper_impedance", "panda_impedance"])
def test_the_error_axis_has_no_zero_tick(runs, figures, name):
    fig = figures[name]
    ax = panel(fig, "b")
    assert ax.get_yscale() == "log"
    lo, hi = ax.get_ylim()
    assert lo == pytest.approx(ERROR_FLOOR_UM) and hi > lo
    locs = [v for v in ax.yaxis.get_majorticklocs() if lo <= v <= hi]
    assert locs and all(v > 0 for v in locs)
    drawn = [t.get_text() for t in ax.get_yticklabels() if t.get_text()]
    formatted = ax.yaxis.get_major_formatter().format_ticks(locs)
    for label in drawn + list(formatted):
        assert label.strip().replace("$", "") not in ("0", "0.0", "−0", "-0")
        assert float(label.replace("−", "-")) > 0
    # the floor is said on the axis, and the error sits on or above it
    assert "log" in ax.get_ylabel() and f"{ERROR_FLOOR_UM:g} µm" in ax.get_ylabel()
    (line,) = ax.get_lines()
    y = np.asarray(line.get_ydata())
    assert np.nanmin(y) >= ERROR_FLOOR_UM
    err = runs[name].diagnostics["tangent_err"] * 1e6
    big = err > ERROR_FLOOR_UM
    np.testing.assert_allclose(y[big], err[big])


# ------------------------------------------------------------------ torque panel
def test_the_torque_panel_shows_the_effort_limits(runs, figures):
    """Issue 23, item 22: panel (e) did not show the effort limits. Limits within 3x the
    run's peak |τ| are dotted lines ±τ_max in their joint's colour; the others are named
    in the title with the largest |τ|/τ_max."""
    res, fig = runs["panda_impedance"], figures["panda_impedance"]
    ax = panel(fig, "e")
    lim, tau = res.effort_limit, np.abs(res.tau)
    near = lim <= 3.0 * tau.max()
    assert near.any() and not near.all()  # the Panda: 12 N m wrist joints, 87 N m others
    torques = [ln for ln in ax.get_lines() if ln.get_label().startswith("τ")]
    dotted = [ln for ln in ax.get_lines() if ln.get_linestyle() == ":"]
    assert sorted(float(ln.get_ydata()[0]) for ln in dotted) == pytest.approx(
        sorted([s * lim[j] for j in np.flatnonzero(near) for s in (1.0, -1.0)]))
    for ln in dotted:  # in the colour of its joint (one of the joints with that limit)
        joints = [j for j in np.flatnonzero(near) if abs(abs(ln.get_ydata()[0]) - lim[j]) < 1e-9]
        assert ln.get_color() in {torques[j].get_color() for j in joints}
    assert len({ln.get_color() for ln in dotted}) == near.sum()
    ratio = (tau.max(axis=0) / lim)
    j = int(ratio.argmax())
    title = ax.get_title()
    assert "effort limits (dotted)" in title
    assert f"max |τ|/τ_max = {ratio[j]:.2g} (τ{j + 1})" in title
    assert f"limits {lim[~near].min():.3g} N m off the axis" in title
    # every limit line is inside the axis
    lo, hi = ax.get_ylim()
    assert all(lo <= ln.get_ydata()[0] <= hi for ln in dotted)
    # the paper's arm (1000 N m): no line, the limits named
    paper = panel(figures["paper_hybrid"], "e")
    assert not [ln for ln in paper.get_lines() if ln.get_linestyle() == ":"]
    assert "limits 1e+03 N m off the axis" in paper.get_title()
