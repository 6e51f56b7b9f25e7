"""Figures with the panels of the paper's Figs. 3 and 4."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kdgc.errors import KdgcError
from kdgc.experiments.metrics import require_diagnostics
from kdgc.simulation.describe import LAW_NAMES, describe_run, describe_surface, run_law  # noqa: F401
from kdgc.simulation.result import SimulationResult

#: the diagnostics the six panels read
PLOT_DIAGNOSTICS = ("f_F", "tangent_err", "phi", "qdot_null", "qdot_null_d")

#: panel (b) draws |E_Pᵀ(p_d − p)| on a log axis; smaller values are drawn at this floor [µm]
ERROR_FLOOR_UM = 1e-3

#: legend positions tried in this order; the first that covers no plotted data is kept
_LEGEND_LOCS = ("upper right", "lower right", "upper left", "lower left", "center right",
                "upper center", "lower center", "center left", "center")


def _wrap(parts: list[str], width: int = 110) -> list[str]:
    lines, cur = [], ""
    for part in parts:
        nxt = f"{cur} · {part}" if cur else part
        if cur and len(nxt) > width:
            lines.append(cur)
            cur = part
        else:
            cur = nxt
    if cur:
        lines.append(cur)
    return lines


def figure_title(res: SimulationResult, title: str | None = None) -> str:
    """The figure's title: ``title`` (if given) over a line describing the run (robot,
    law, surface, run name); without ``title`` the description alone."""
    parts = describe_run(res)
    if title:  # (what the caller's title says already is not repeated)
        parts = [p for p in parts if p.lower() not in str(title).lower()]
    lines = _wrap(parts)
    if title:
        lines = [str(title)] + lines
    return "\n".join(lines) or "kdgc run"


# ------------------------------------------------------------------ legend placement
def _segments_hit(P: np.ndarray, box) -> bool:
    """Whether the polyline P (N, 2) (display coordinates) enters box (x0, y0, x1, y1)."""
    P = P[np.all(np.isfinite(P), axis=1)]
    if len(P) == 0:
        return False
    x0, y0, x1, y1 = box
    if len(P) == 1:
        return bool(x0 <= P[0, 0] <= x1 and y0 <= P[0, 1] <= y1)
    A, d = P[:-1], np.diff(P, axis=0)
    t0, t1 = np.zeros(len(A)), np.ones(len(A))
    ok = np.ones(len(A), dtype=bool)
    # Liang-Barsky clipping of every segment against the box
    for p, q in ((-d[:, 0], A[:, 0] - x0), (d[:, 0], x1 - A[:, 0]),
                 (-d[:, 1], A[:, 1] - y0), (d[:, 1], y1 - A[:, 1])):
        par = p == 0
        ok &= ~(par & (q < 0))
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(par, 0.0, q / np.where(par, 1.0, p))
        t0 = np.where(~par & (p < 0), np.maximum(t0, r), t0)
        t1 = np.where(~par & (p > 0), np.minimum(t1, r), t1)
    return bool(np.any(ok & (t0 <= t1)))


def legend_covers_data(legend, axes, renderer, pad: float = 2.0) -> bool:
    """Whether ``legend``'s box (grown by ``pad`` pixels) crosses a line of any of ``axes``."""
    bb = legend.get_window_extent(renderer)
    box = (bb.x0 - pad, bb.y0 - pad, bb.x1 + pad, bb.y1 + pad)
    for a in axes:
        for line in a.get_lines():
            if not line.get_visible():
                continue
            xy = np.asarray(line.get_xydata(), dtype=float)
            if xy.size and _segments_hit(line.get_transform().transform(xy), box):
                return True
    return False


def _renderer(fig):
    get = getattr(fig.canvas, "get_renderer", None)
    return get() if get is not None else fig._get_renderer()


def _place_legend(host, group, handles, labels, renderer, ncols=(1,), **kw):
    """A legend on ``host`` where it covers no line of the axes in ``group``.

    Tries the corners and edges (:data:`_LEGEND_LOCS`) with each column count in
    ``ncols``; if every position covers data, makes room above (or below) the data by
    widening the y-range of every axes in the group by the same fraction (so twin
    axes stay aligned), 10 % of the range at a time.
    """
    lims = [a.get_ylim() for a in group]

    def set_room(top: float, bottom: float) -> None:
        for a, (lo, hi) in zip(group, lims, strict=True):
            span = hi - lo
            a.set_ylim(lo - bottom * span, hi + top * span)

    def attempt(locs):
        for ncol in ncols:
            for loc in locs:
                leg = host.legend(handles, labels, loc=loc, ncols=ncol, **kw)
                if not legend_covers_data(leg, group, renderer):
                    return leg
        return None

    leg = attempt(_LEGEND_LOCS)
    if leg is not None:
        return leg
    upper = [loc for loc in _LEGEND_LOCS if loc.startswith("upper")]
    lower = [loc for loc in _LEGEND_LOCS if loc.startswith("lower")]
    for k in range(1, 16):
        set_room(0.1 * k, 0.0)
        leg = attempt(upper)
        if leg is not None:
            return leg
        set_room(0.0, 0.1 * k)
        leg = attempt(lower)
        if leg is not None:
            return leg
    set_room(0.0, 0.0)
    return host.legend(handles, labels, loc="best", ncols=ncols[-1], **kw)


# ------------------------------------------------------------------ panels
def _virtual_depth(res: SimulationResult, D: dict) -> np.ndarray | None:
    """φ(p_v) [m] (T, k) of an impedance run's virtual trajectory, or None if the run
    carries no surface or no reference record."""
    surface = getattr(res, "surface", None)
    p_v = D.get("p_d")
    if surface is None or p_v is None:
        return None
    p_v = np.asarray(p_v, dtype=float).reshape(len(res.t), -1)
    try:
        return np.array([np.atleast_1d(surface.phi(p)) for p in p_v])
    except (KdgcError, ValueError):  # (a reference of another size): no target line
        return None


def _panel_force(ax, res, D, law):
    """(a): measured force and its target; returns (legend host, axes group)."""
    t = res.t
    f_F = D["f_F"].reshape(len(t), -1)
    for i in range(f_F.shape[1]):
        ax.plot(t, f_F[:, i], label=r"$f_F$" + (f" [{i}]" if f_F.shape[1] > 1 else ""))
    ax.set_ylabel("force on the surface [N]")
    ax.set_title("(a) force along $E_F$")
    fd = D.get("f_F_d")
    if fd is not None:
        fd = np.asarray(fd).reshape(len(t), -1)
        lab = (r"rest force $K_F K_{env}/(K_F+K_{env})\,\delta_v$" if law == "impedance"
               else r"desired $f_{F,d}$")
        for i in range(fd.shape[1]):
            ax.plot(t, fd[:, i], "--", color="k", lw=1, label=lab if i == 0 else None)
        return ax, [ax]
    depth = _virtual_depth(res, D) if law == "impedance" else None
    if depth is None:
        return ax, [ax]
    # the impedance law's target: the virtual trajectory pushed δ_v = φ(p_v) into the
    # surface (rest force ≈ K_F K_env/(K_F+K_env) δ_v), on a right axis in mm
    tw = ax.twinx()
    for i in range(depth.shape[1]):
        tw.plot(t, depth[:, i] * 1e3, "--", color="k", lw=1,
                label=r"target: virtual trajectory's depth $\delta_v=\phi(p_v)$ (right axis)"
                if i == 0 else None)
    tw.set_ylabel(r"virtual depth $\delta_v = \phi(p_v)$ [mm]")
    # zero on both axes at the same height, each range from its own data
    (a0, a1), (b0, b1) = ax.get_ylim(), tw.get_ylim()
    lo = min(a0 / a1 if a1 > 0 else -1.0, b0 / b1 if b1 > 0 else -1.0, 0.0)
    a1, b1 = max(a1, 1e-12), max(b1, 1e-12)
    ax.set_ylim(lo * a1, a1)
    tw.set_ylim(lo * b1, b1)
    return tw, [ax, tw]


def _panel_error(ax, res, D):
    """(b): |E_Pᵀ(p_d − p)| on a log axis with a floor (no zero tick)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    err = np.abs(np.asarray(D["tangent_err"], dtype=float).reshape(len(res.t), -1)) * 1e6
    finite = err[np.isfinite(err)]
    top = float(finite.max()) if finite.size else 0.0
    floor = ERROR_FLOOR_UM
    if 0.0 < top < 10 * floor:  # a run far more precise than the floor: keep 3 decades
        floor = 10.0 ** np.floor(np.log10(top / 1e3))
    for i in range(err.shape[1]):
        ax.plot(res.t, np.maximum(err[:, i], floor))
    ax.set_yscale("log")
    ax.set_ylim(floor, max(top, 10 * floor) * 2.0)
    ax.yaxis.set_major_locator(LogLocator(base=10.0, numticks=12))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_ylabel(r"$|E_P^T(p_d - p)|$ [µm]" + f"\nlog scale, floored at {floor:g} µm")
    ax.set_title("(b) tangential position error")


#: panel (e) draws a joint's effort limit as a line when it is at most this many times the
#: largest |τ| of the run (a farther limit would flatten the torques; it is written instead)
LIMIT_IN_VIEW = 3.0


def _effort_limits(res: SimulationResult) -> np.ndarray | None:
    lim = getattr(res, "effort_limit", None)
    if lim is None and getattr(res, "robot", None) is not None:
        lim = res.robot.effort_limit
    if lim is None:
        return None
    lim = np.asarray(lim, dtype=float).ravel()
    return lim if lim.shape == (res.tau.shape[1],) else None


def _panel_torque(ax, res: SimulationResult) -> None:
    """(e): the joint torques and their effort limits ±τ_max (dotted, the joint's colour)
    where they are within :data:`LIMIT_IN_VIEW` times the peak |τ|; the largest
    |τ|/τ_max of the run is written in the panel."""
    t, tau = res.t, res.tau
    lines = [ax.plot(t, tau[:, j], label=f"τ{j + 1}")[0] for j in range(tau.shape[1])]
    ax.set_ylabel("joint torque [N m]")
    ax.set_title("(e) joint torques")
    lim = _effort_limits(res)
    has = np.zeros(tau.shape[1], bool) if lim is None else np.isfinite(lim) & (lim > 0)
    if not has.any():
        return
    peak = np.abs(tau).max(axis=0) if len(t) else np.zeros(tau.shape[1])
    ratio = np.where(has, peak / np.where(has, lim, 1.0), np.nan)
    shown = has & (lim <= LIMIT_IN_VIEW * max(float(peak.max()), 1e-300))
    label = "effort limits ±τ_max"
    for j in np.flatnonzero(shown):
        for sign in (1.0, -1.0):
            ax.axhline(sign * lim[j], color=lines[j].get_color(), ls=":", lw=1.2,
                       label=label)
            label = None
    j = int(np.nanargmax(ratio))
    note = f"max |τ|/τ_max = {ratio[j]:.2g} (τ{j + 1})"
    if not shown.all():
        off = lim[has & ~shown]
        note += (f"; limits {off.min():.3g}" + (f"–{off.max():.3g}" if off.max() > off.min()
                                                 else "") + " N m off the axis")
    head = "(e) joint torques and effort limits (dotted)" if shown.any() else "(e) joint torques"
    ax.set_title(f"{head}\n{note}", fontsize=9)


#: a surface task's phases (``diagnostics["phase"]``): name and shading colour of each code
PHASE_STYLE = (("approach", "#1f77b4"), ("press", "#d62728"), ("pattern", "#2ca02c"),
               ("retract", "#9467bd"), ("done", "#7f7f7f"))
#: the shading's opacity
PHASE_ALPHA = 0.08


def phase_spans(t: np.ndarray, phase: np.ndarray) -> list:
    """A surface task's phases as spans [(code, t_start, t_end)] of consecutive samples of
    one phase (``diagnostics["phase"]``; t [s])."""
    phase = np.asarray(phase, dtype=float).ravel()
    if len(t) == 0 or phase.shape[0] != len(t):
        return []
    cuts = np.flatnonzero(np.diff(phase) != 0.0) + 1
    starts, ends = np.r_[0, cuts], np.r_[cuts, len(t)]
    return [(int(phase[a]), float(t[a]), float(t[min(b, len(t) - 1)]))
            for a, b in zip(starts, ends, strict=True)]


def shade_phases(ax, res: SimulationResult) -> list:
    """Shade a surface task's phases on ``ax`` (no label: the title names them); returns the
    spans (:func:`phase_spans`), empty for a run without a task."""
    phase = (res.diagnostics or {}).get("phase")
    if phase is None:
        return []
    spans = phase_spans(res.t, phase)
    for code, a, b in spans:
        if 0 <= code < len(PHASE_STYLE) and b > a:
            ax.axvspan(a, b, color=PHASE_STYLE[code][1], alpha=PHASE_ALPHA, lw=0, zorder=0)
    return spans


def phase_line(spans: list) -> str:
    """The phases of a run, for a figure's title: "phases (shaded): approach 0-2.005 s
    (blue), press ... (red), ..."."""
    colours = {"#1f77b4": "blue", "#d62728": "red", "#2ca02c": "green", "#9467bd": "purple",
               "#7f7f7f": "grey"}
    parts = [f"{PHASE_STYLE[c][0]} {a:.4g}–{b:.4g} s ({colours[PHASE_STYLE[c][1]]})"
             for c, a, b in spans if 0 <= c < len(PHASE_STYLE)]
    return "phases (shaded): " + ", ".join(parts) if parts else ""


def plot_run(res: SimulationResult, path=None, title: str | None = None):
    """Six panels: force vs its target, tangential position error, penetration,
    null velocity vs desired, joint torques with their effort limits, joint velocities
    (time in s).

    A surface task's run (``diagnostics["phase"]``) has its phases shaded in every panel
    (approach, press, pattern, retract, done; named with their times in the title).

    Panel (a) draws the force's target: the desired force of a hybrid run, the rest
    force of an impedance run that records it (``diagnostics["f_F_d"]``, as
    :func:`~kdgc.experiments.paper_wall` does), else the depth φ(p_v) of the impedance
    run's virtual trajectory on a right axis. Panel (b) is a log axis of the error
    magnitude, values below :data:`ERROR_FLOOR_UM` drawn at the floor. Legends are
    placed where they cover no plotted line (the y-range grows if needed).

    Args:
        res: a run with the controller's diagnostics.
        path: write the figure there (PNG) if given. The figure is then built
            without pyplot (a bare ``matplotlib.figure.Figure``): the process's
            backend is left alone (inline plots in notebooks keep working) and
            no pyplot figure is left open.
        title: first line of the figure title; a line describing the run (robot,
            law, surface, run name: :func:`figure_title`) follows it, or stands
            alone when ``title`` is None.

    Returns:
        The matplotlib figure.

    Raises:
        ConfigurationError: the run has no controller diagnostics (its controller
            was built with ``diagnostics=False``).
    """
    D = require_diagnostics(res, PLOT_DIAGNOSTICS, "plot_run's panels")
    t = res.t
    if path is not None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(11, 9.5))
        FigureCanvasAgg(fig)  # a renderer to place the legends (no pyplot, no backend change)
        axs = fig.subplots(3, 2, sharex=True)
    else:
        import matplotlib.pyplot as plt

        fig, axs = plt.subplots(3, 2, figsize=(11, 9.5), sharex=True)
    law = run_law(res)
    legends = []  # (host axes, axes whose lines the legend must not cover, columns)

    host, group = _panel_force(axs[0, 0], res, D, law)
    legends.append((host, group, (1,)))

    _panel_error(axs[0, 1], res, D)

    ax = axs[1, 0]
    phi = D["phi"].reshape(len(t), -1)
    panel = "(c) penetration into the surface"
    surface = getattr(res, "surface", None)
    if "normal_hat" in D and surface is not None and len(t):
        # an UnknownSurface: its φ is the estimate's (n̂ᵀ(p − p_c), p_c unknown before the
        # first contact); the true surface's penetration φ/‖∇φ‖ at the tip is drawn instead
        phi = np.array([surface.phi(p) / np.linalg.norm(surface.jacobian(p), axis=1)
                        for p in np.asarray(res.p)])
        panel += " (the true one; the controller had none)"
    for i in range(phi.shape[1]):
        ax.plot(t, phi[:, i] * 1e3)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_ylabel(r"penetration $\phi(p)$ [mm]")
    ax.set_title(panel)

    ax = axs[1, 1]
    qn = D["qdot_null"].reshape(len(t), -1)
    qnd = D["qdot_null_d"].reshape(len(t), -1)
    for i in range(qn.shape[1]):
        ax.plot(t, qn[:, i], label=r"$\dot q_{null}$" + (f"[{i}]" if qn.shape[1] > 1 else ""))
    for i in range(qn.shape[1]):
        ax.plot(t, qnd[:, i], "--", color="k", lw=1,
                label=r"$\dot q_{null,d} = \kappa N^T\nabla m$" if i == 0 else None)
    ax.set_ylabel("null velocity [rad/s]")
    ax.set_title(r"(d) null velocity vs desired (continued basis $N$)")
    legends.append((ax, [ax], (1, 2, 3)))

    _panel_torque(axs[2, 0], res)
    legends.append((axs[2, 0], [axs[2, 0]], (2, 4)))

    ax = axs[2, 1]
    for j in range(res.v.shape[1]):
        ax.plot(t, res.v[:, j], label=rf"$\dot q_{j + 1}$")
    ax.set_ylabel("joint velocity [rad/s]")
    ax.set_title("(f) joint velocities")
    legends.append((ax, [ax], (2, 4)))

    spans = []
    for a in axs.flat:
        a.grid(True, alpha=0.3)
        spans = shade_phases(a, res)
    for a in axs[-1]:
        a.set_xlabel("time t [s]")
    for a in axs[:-1].flat:
        a.tick_params(labelbottom=True)
        a.set_xlabel("time t [s]")
    suptitle = figure_title(res, title)
    if spans:
        import textwrap

        suptitle += "\n" + "\n".join(textwrap.wrap(phase_line(spans), 110))
    fig.suptitle(suptitle)
    fig.tight_layout()

    renderer = _renderer(fig)
    entries = []
    for host, group, ncols in legends:
        handles, labels = [], []
        for a in group:
            h, lab = a.get_legend_handles_labels()
            handles += h
            labels += lab
        entries.append((host, group, ncols, handles, labels, [a.get_ylim() for a in group]))
    # place, lay out again (a wider y-range can change the tick labels), check, repeat
    for _ in range(3):
        for host, group, ncols, handles, labels, lims in entries:
            if handles:
                for a, lim in zip(group, lims, strict=True):
                    a.set_ylim(lim)
                _place_legend(host, group, handles, labels, renderer, ncols=ncols,
                              fontsize=8, framealpha=0.9)
        fig.tight_layout()
        if not any(e[0].get_legend() is not None
                   and legend_covers_data(e[0].get_legend(), e[1], renderer) for e in entries):
            break
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
    return fig
