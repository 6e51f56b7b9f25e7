"""Pictures of a sweep: heatmaps of a metric over two swept settings and stability maps,
with the diverged points marked and the stability model's predicted boundary drawn.

* :func:`heatmap`: one metric over (x, y), one panel per value of a third setting
  (``facet``); cells where several points fall (other settings swept) show the median;
* :func:`stability_map`: each cell classified ok / health report flagged / diverged /
  failed;
* :func:`write_all`: what ``kdgc sweep`` writes at the end (the spec's ``[plots]``).

In both, a thick black line follows the cell edges between points the stability model
(:func:`kdgc.control.stability.analyse_controller`, column ``predicted_stable``) finds stable
and points it finds unstable.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from kdgc.errors import ConfigurationError
from kdgc.simulation.report import UNITS as METRIC_UNITS
from kdgc.sweep import tasks as T
from kdgc.sweep.table import load, write_tables

#: metrics drawn by default after the stability metric of the task
DEFAULT_METRICS = ("tangent_err_max", "force_err_max", "peak_force", "effort_limit")

_CLASSES = (("ok", "#4c9f70"), ("health report flagged", "#f2c14e"),
            ("diverged", "#d1495b"), ("raised an error", "#9e9e9e"))


def _label(name: str, df=None) -> str:
    """``name [unit]``: the unit from the task's table (``df.attrs["units"]``, set by
    :func:`write_all` from :func:`kdgc.sweep.tasks.units_of`), else the settings' and the
    metrics' own."""
    units = (df.attrs.get("units") if df is not None else None) or T.UNITS
    unit = units.get(name) or METRIC_UNITS.get(name)
    return f"{name} [{unit}]" if unit else name


def _numeric(values) -> bool:
    return all(isinstance(v, int | float | np.integer | np.floating)
               and not isinstance(v, bool) for v in values)


def _log_axis(name: str, values) -> bool:
    if not _numeric(values):
        return False
    v = np.asarray(values, dtype=float)
    if np.any(v <= 0):
        return False
    return name in T.LOG_SCALE or (len(v) > 2 and v.max() / v.min() >= 50)


def _edges(centers: np.ndarray, log: bool) -> np.ndarray:
    c = np.log10(centers) if log else centers.astype(float)
    if len(c) == 1:
        e = np.array([c[0] - 0.5, c[0] + 0.5])
    else:
        mid = 0.5 * (c[1:] + c[:-1])
        e = np.r_[c[0] - (mid[0] - c[0]), mid, c[-1] + (c[-1] - mid[-1])]
    return 10.0 ** e if log else e


def _value_label(v) -> str:
    """A grid value as a tick label: 5000, 2e4, 1.5e5, 0.001, 1e-5 (short enough for the
    ten values of a decade-spanning axis side by side)."""
    text = f"{v:.4g}"
    if "e" in text:
        mantissa, exponent = text.split("e")
        text = f"{mantissa}e{int(exponent)}"
    return text


def _axis(df, name):
    """(positions of the unique values, edges, log, tick labels, value -> position) of a
    grid axis: a tick at every value, labelled with it (:func:`_ticks`)."""
    vals = list(dict.fromkeys(df[name].tolist()))
    if _numeric(vals):
        vals = sorted(vals)
        log = _log_axis(name, vals)
        centers = np.asarray(vals, dtype=float)
        labels = [_value_label(v) for v in vals]
        steps = np.diff(np.log10(centers) if log else centers)
        if len(vals) < 3 or steps.max() <= (3.0 if log else 1.6) * steps.min():  # ~even
            return centers, _edges(centers, log), log, labels, \
                {v: i for i, v in enumerate(vals)}
        # unevenly spaced: one evenly spaced column per value
    else:
        labels = [str(v) for v in vals]
    centers = np.arange(len(vals), dtype=float)
    return centers, _edges(centers, False), False, labels, {v: i for i, v in enumerate(vals)}


def _scatter_axis(df, sub, name):
    """(positions of ``sub``'s points, log, tick labels or None, tick positions) for a
    scatter: numbers at their values (log where :func:`_log_axis` says so), strings as
    categories."""
    vals = list(dict.fromkeys(df[name].tolist()))
    if _numeric(vals):
        return sub[name].to_numpy(float), _log_axis(name, vals), None, None
    pos = {v: i for i, v in enumerate(vals)}
    return (sub[name].map(pos).to_numpy(float), False, [str(v) for v in vals],
            np.arange(len(vals), dtype=float))


def _is_grid(df, x, y) -> bool:
    nx, ny = df[x].nunique(), df[y].nunique()
    return nx * ny <= 2 * len(df) and nx * ny <= 10_000


def _cells(sub, x, y, xpos, ypos, metric):
    """Per cell: median metric, class (worst), share predicted stable; NaN where empty."""
    shape = (len(ypos), len(xpos))
    Z = np.full(shape, np.nan)
    C = np.full(shape, np.nan)
    P = np.full(shape, np.nan)
    for (xv, yv), g in sub.groupby([x, y], sort=False):
        i, j = ypos[yv], xpos[xv]
        if metric is not None:
            vals = g[metric].to_numpy(dtype=float)
            vals = vals[np.isfinite(vals)]
            Z[i, j] = np.median(vals) if vals.size else np.nan
        C[i, j] = max(_class(r) for _, r in g.iterrows())
        pred = g["predicted_stable"].to_numpy(dtype=float)
        pred = pred[np.isfinite(pred)]
        P[i, j] = pred.mean() if pred.size else np.nan
    return Z, C, P


def _class(r) -> int:
    if r["diverged"]:
        return 2
    if r["error"]:
        return 3
    return 0 if r["ok"] else 1


def _boundary(ax, xe, ye, P) -> bool:
    """Draw the cell edges between predicted-stable (≥ 0.5) and unstable cells."""
    from matplotlib.collections import LineCollection

    S = np.where(np.isnan(P), np.nan, (P >= 0.5).astype(float))
    segs = []
    ny, nx = S.shape
    for i in range(ny):
        for j in range(nx):
            if np.isnan(S[i, j]):
                continue
            if j + 1 < nx and not np.isnan(S[i, j + 1]) and S[i, j] != S[i, j + 1]:
                segs.append([(xe[j + 1], ye[i]), (xe[j + 1], ye[i + 1])])
            if i + 1 < ny and not np.isnan(S[i + 1, j]) and S[i, j] != S[i + 1, j]:
                segs.append([(xe[j], ye[i + 1]), (xe[j + 1], ye[i + 1])])
    if not segs:
        return False
    ax.add_collection(LineCollection(segs, colors="white", linewidths=4.5, zorder=4))
    ax.add_collection(LineCollection(segs, colors="black", linewidths=2.2, zorder=5))
    return True


def _mark(ax, xe, ye, C, which: int, **kw) -> bool:
    from matplotlib.patches import Rectangle

    found = False
    for i, j in zip(*np.nonzero(C == which), strict=True):
        ax.add_patch(Rectangle((xe[j], ye[i]), xe[j + 1] - xe[j], ye[i + 1] - ye[i],
                               zorder=3, **kw))
        found = True
    return found


def _check(df, names):
    for n in names:
        if n is not None and n not in df.columns:
            raise ConfigurationError(f"no column {n!r} in the sweep; its columns are: "
                                     f"{', '.join(df.columns)}")


def _norm(values):
    from matplotlib.colors import LogNorm, Normalize

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if not v.size:
        return Normalize(0, 1), False
    pos = v[v > 0]
    if pos.size == v.size and pos.max() / pos.min() > 30:
        return LogNorm(pos.min(), pos.max()), True
    lo, hi = float(v.min()), float(v.max())
    return Normalize(lo, hi if hi > lo else lo + 1.0), False


def _panels(df, facet):
    if facet is None:
        return [(None, df)]
    vals = sorted(dict.fromkeys(df[facet].tolist()), key=lambda v: (str(type(v)), v))
    return [(v, df[df[facet] == v]) for v in vals]


def _layout(df, x, y, facet):
    """What a map over x × y needs before its panels are drawn, computed once for all of
    them: (panels, plt, fig, axes, whether the points form a grid, the x axis, the y
    axis) (:func:`_panels`, :func:`_figure`, :func:`_is_grid`, :func:`_axis`)."""
    panels = _panels(df, facet)
    plt, fig, axes = _figure(len(panels))
    return panels, plt, fig, axes, _is_grid(df, x, y), _axis(df, x), _axis(df, y)


def _figure(n: int):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, n, figsize=(2.4 + 4.4 * n if n == 1 else 1.2 + 4.4 * n, 4.4),
                             squeeze=False, sharey=True, layout="constrained")
    return plt, fig, axes[0]


def _suptitle(fig, text: str) -> None:
    import textwrap

    width = int(fig.get_figwidth() * 10.5)
    fig.suptitle(textwrap.fill(text, width), fontsize=11)


def _annotate(ax, xc, yc, Z, norm, xlog, ylog) -> None:
    """Write each cell's value in it (small grids)."""
    import matplotlib as mpl

    cmap = mpl.colormaps["viridis"]
    for i, yv in enumerate(yc):
        for j, xv in enumerate(xc):
            if not np.isfinite(Z[i, j]):
                continue
            shade = cmap(float(norm(Z[i, j])))
            light = 0.299 * shade[0] + 0.587 * shade[1] + 0.114 * shade[2] > 0.55
            ax.text(xv, yv, f"{Z[i, j]:.2g}", ha="center", va="center", fontsize=6.5,
                    color="black" if light else "white", zorder=6)


#: most tick labels on an axis: on a longer grid axis every k-th value is labelled
MAX_TICK_LABELS = 20


def _ticks(axis, positions, labels) -> None:
    """Ticks at ``positions`` (a grid's values or columns) labelled ``labels``, and no
    minor ticks (a log axis would label its own, e.g. 6×10^1, between the values)."""
    from matplotlib.ticker import NullLocator

    k = -(-len(labels) // MAX_TICK_LABELS)  # (ceil)
    axis.set_ticks(positions, [lab if i % k == 0 else "" for i, lab in enumerate(labels)])
    axis.set_minor_locator(NullLocator())
    axis.set_tick_params(labelsize=8)


def _plain_log(axis) -> None:
    """Plain numbers (60, not 6×10^1) on a log axis of scattered values."""
    from matplotlib.ticker import LogFormatter

    axis.set_major_formatter(LogFormatter(labelOnlyBase=False))
    axis.set_minor_formatter(LogFormatter(labelOnlyBase=False))


def _frame(ax, df, x, y, facet, fv, xlog, ylog, xt, yt, xc, yc, first):
    if xlog:
        ax.set_xscale("log")
    if ylog:
        ax.set_yscale("log")
    for axis, log, ticks, labels in ((ax.xaxis, xlog, xc, xt), (ax.yaxis, ylog, yc, yt)):
        if labels is not None:
            _ticks(axis, ticks, labels)
        elif log:
            _plain_log(axis)
    ax.set_xlabel(_label(x, df))
    if first:
        ax.set_ylabel(_label(y, df))
    if facet is not None:
        ax.set_title(f"{facet} = {fv:g}" if isinstance(fv, float) else f"{facet} = {fv}",
                     fontsize=10)


def _others(df, x, y, facet, swept):
    return [n for n in swept if n not in (x, y, facet) and n in df.columns
            and df[n].nunique() > 1]


def heatmap(df, x: str, y: str, metric: str, path=None, facet: str | None = None,
            title: str | None = None, swept=None):
    """A heatmap of ``metric`` over the swept settings ``x`` and ``y`` (a panel per value of
    ``facet``), diverged cells hatched, failed ones grey, the predicted stability boundary
    in black; written to ``path`` (PNG) if given. Returns the figure."""
    _check(df, [x, y, metric, facet])
    swept = list(swept or [c for c in df.columns if c not in METRIC_UNITS])
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    panels, plt, fig, axes, grid, x_axis, y_axis = _layout(df, x, y, facet)
    norm, is_log = _norm(df[metric])
    others = _others(df, x, y, facet, swept)
    handles = {}
    mesh = None
    for k, (fv, sub) in enumerate(panels):
        ax = axes[k]
        xc, xe, xlog, xt, xpos = x_axis
        yc, ye, ylog, yt, ypos = y_axis
        if grid:
            Z, C, P = _cells(sub, x, y, xpos, ypos, metric)
            mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(Z), norm=norm, cmap="viridis",
                                 shading="flat")
            if Z.size <= 64:
                _annotate(ax, xc, yc, Z, norm, xlog, ylog)
            if _mark(ax, xe, ye, C, 2, facecolor="#d1495b", edgecolor="black", hatch="xx",
                     linewidth=0.0, alpha=0.85):
                handles["diverged"] = Patch(facecolor="#d1495b", edgecolor="black",
                                            hatch="xx", label="diverged")
            if _mark(ax, xe, ye, C, 3, facecolor="#9e9e9e", edgecolor="white", hatch="..",
                     linewidth=0.0):
                handles["failed"] = Patch(facecolor="#9e9e9e", label="raised an error")
            if _boundary(ax, xe, ye, P):
                handles["boundary"] = Line2D([], [], color="black", lw=2.2,
                                             label="predicted stability boundary "
                                                   "(kdgc.control.stability)")
            ax.set_xlim(xe[0], xe[-1])
            ax.set_ylim(ye[0], ye[-1])
        else:
            xs, xlog, xt, xc = _scatter_axis(df, sub, x)
            ys, ylog, yt, yc = _scatter_axis(df, sub, y)
            pred = sub["predicted_stable"].to_numpy(float)
            edge = np.where(pred < 0.5, "black", "none")
            mesh = ax.scatter(xs, ys, c=sub[metric].to_numpy(float), norm=norm,
                              cmap="viridis", s=36, edgecolors=edge, linewidths=1.2)
            d = sub["diverged"].to_numpy(bool)
            if d.any():
                ax.scatter(xs[d], ys[d], marker="x", color="#d1495b", s=40, zorder=4)
                handles["diverged"] = Line2D([], [], marker="x", color="#d1495b", ls="",
                                             label="diverged")
            if (pred < 0.5).any():
                handles["unstable"] = Line2D([], [], marker="o", mfc="none", mec="black",
                                             ls="", label="predicted unstable")
        _frame(ax, df, x, y, facet, fv, xlog, ylog, xt, yt, xc, yc, k == 0)
    if mesh is not None:
        cb = fig.colorbar(mesh, ax=list(axes), shrink=0.92, pad=0.02)
        cb.set_label(_label(metric, df) + (" (log scale)" if is_log else ""))
    agg = f"; median over {', '.join(others)}" if others else ""
    _suptitle(fig, title or f"{metric} over {x} × {y}{agg}")
    if handles:
        fig.legend(handles=list(handles.values()), loc="outside lower center",
                   ncol=len(handles), fontsize=9, frameon=False)
    if path is not None:
        fig.savefig(path, dpi=100)
        plt.close(fig)
    return fig


def stability_map(df, x: str, y: str, path=None, facet: str | None = None,
                  title: str | None = None, swept=None):
    """Each (x, y) cell as ok / health report flagged / diverged / failed (the worst of
    its points), with the predicted stability boundary; written to ``path`` if given."""
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    _check(df, [x, y, facet])
    swept = list(swept or [])
    panels, plt, fig, axes, grid, x_axis, y_axis = _layout(df, x, y, facet)
    cmap = ListedColormap([c for _, c in _CLASSES])
    norm = BoundaryNorm([-0.5, 0.5, 1.5, 2.5, 3.5], cmap.N)
    seen, drew_boundary = set(), False
    for k, (fv, sub) in enumerate(panels):
        ax = axes[k]
        xc, xe, xlog, xt, xpos = x_axis
        yc, ye, ylog, yt, ypos = y_axis
        if grid:
            _, C, P = _cells(sub, x, y, xpos, ypos, None)
            ax.pcolormesh(xe, ye, np.ma.masked_invalid(C), cmap=cmap, norm=norm,
                          shading="flat", edgecolors="white", linewidth=0.3)
            drew_boundary |= _boundary(ax, xe, ye, P)
            ax.set_xlim(xe[0], xe[-1])
            ax.set_ylim(ye[0], ye[-1])
            seen |= {int(c) for c in C[np.isfinite(C)]}
        else:
            cls = np.array([_class(r) for _, r in sub.iterrows()])
            xs, xlog, xt, xc = _scatter_axis(df, sub, x)
            ys, ylog, yt, yc = _scatter_axis(df, sub, y)
            pred = sub["predicted_stable"].to_numpy(float)
            ax.scatter(xs, ys, c=cls, cmap=cmap, norm=norm, s=36,
                       edgecolors=np.where(pred < 0.5, "black", "none"), linewidths=1.2)
            seen |= set(cls.tolist())
        _frame(ax, df, x, y, facet, fv, xlog, ylog, xt, yt, xc, yc, k == 0)
    handles = [Patch(facecolor=c, label=n) for i, (n, c) in enumerate(_CLASSES) if i in seen]
    if drew_boundary:
        handles.append(Line2D([], [], color="black", lw=2.2,
                              label="predicted stability boundary (kdgc.control.stability)"))
    others = _others(df, x, y, facet, swept)
    agg = f"; worst over {', '.join(others)}" if others else ""
    _suptitle(fig, title or f"stability map over {x} × {y}{agg}")
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=9,
               frameon=False)
    if path is not None:
        fig.savefig(path, dpi=100)
        plt.close(fig)
    return fig


def line_plot(df, x: str, metric: str, path=None, title: str | None = None):
    """``metric`` against the one swept setting ``x`` (diverged points marked)."""
    _check(df, [x, metric])
    plt, fig, axes = _figure(1)
    ax = axes[0]
    d = df.sort_values(x)
    ax.plot(d[x], d[metric], "o-", color="#2a6f97")
    dv = d[d["diverged"]]
    if len(dv):
        ax.plot(dv[x], np.zeros(len(dv)) if d[metric].isna().all() else
                np.full(len(dv), np.nanmax(d[metric].to_numpy(float))), "x", color="#d1495b",
                label="diverged")
        ax.legend()
    if _log_axis(x, d[x].tolist()):
        ax.set_xscale("log")
    vals = sorted(dict.fromkeys(d[x].tolist()))
    if len(vals) <= MAX_TICK_LABELS and _numeric(vals):  # (a grid: a tick at every value)
        _ticks(ax.xaxis, np.asarray(vals, dtype=float), [_value_label(v) for v in vals])
    elif ax.get_xscale() == "log":
        _plain_log(ax.xaxis)
    ax.set_xlabel(_label(x, df))
    ax.set_ylabel(_label(metric, df))
    _suptitle(fig, title or f"{metric} against {x}")
    if path is not None:
        fig.savefig(path, dpi=100)
        plt.close(fig)
    return fig


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_")


def plan(spec, df) -> dict:
    """What :func:`write_all` draws: {"pairs": [(x, y)], "facet": name or None,
    "metrics": [...]} from the spec's [plots] and the data."""
    swept = [n for n in spec.swept if n in df.columns and df[n].nunique() > 1]
    p = spec.plots
    if p.get("pairs"):
        pairs = [tuple(q) for q in p["pairs"]]
    elif "x" in p or "y" in p:
        x = p.get("x") or next((n for n in swept if n != p.get("y")), None)
        y = p.get("y") or next((n for n in swept if n != x), None)
        pairs = [(x, y)] if x is not None and y is not None and x != y else []
    else:
        pairs = [(swept[0], swept[1])] if len(swept) >= 2 else []
    facet = p.get("facet")
    if facet is None and pairs:
        rest = [n for n in swept if n not in pairs[0]]
        if rest and df[rest[0]].nunique() <= 4:
            facet = rest[0]
    metrics = list(p.get("metrics") or [spec.metric, *DEFAULT_METRICS])
    metrics = [m for m in dict.fromkeys(metrics)
               if m in df.columns and df[m].notna().any()]
    return {"pairs": pairs, "facet": facet, "metrics": metrics, "swept": swept}


def write_all(out, spec) -> list:
    """results.csv, best.csv, best.md, and the pictures of the spec's [plots] in ``out``:
    stability__X__Y.png and METRIC__X__Y.png per pair (or METRIC__X.png with one swept
    setting). Returns the files written."""
    import matplotlib.pyplot as plt

    out = Path(out)
    files = write_tables(out, spec)
    df = load(out)
    if df.empty:
        return files
    pl = plan(spec, df)
    task = spec.task
    df.attrs["units"] = T.units_of(task)
    for x, y in pl["pairs"]:
        facet = pl["facet"] if pl["facet"] not in (x, y) else None
        path = out / f"stability__{_slug(x)}__{_slug(y)}.png"
        stability_map(df, x, y, path, facet=facet, swept=pl["swept"],
                      title=_title(task, "stability map", x, y, df, facet, pl["swept"], "worst"))
        files.append(path)
        for m in pl["metrics"]:
            path = out / f"{_slug(m)}__{_slug(x)}__{_slug(y)}.png"
            heatmap(df, x, y, m, path, facet=facet, swept=pl["swept"],
                    title=_title(task, m, x, y, df, facet, pl["swept"], "median"))
            files.append(path)
    if not pl["pairs"] and len(pl["swept"]) == 1:  # (or [plots] x alone): a line plot
        x = pl["swept"][0]
        for m in pl["metrics"]:
            path = out / f"{_slug(m)}__{_slug(x)}.png"
            line_plot(df, x, m, path, title=f"{task}: {m} against {x}")
            files.append(path)
    plt.close("all")
    return files


def _title(task, what, x, y, df, facet, swept, agg) -> str:
    others = _others(df, x, y, facet, swept)
    tail = f" ({agg} over {', '.join(others)})" if others else ""
    n = len(df)
    return f"{task}: {what} over {x} × {y}, {n} points{tail}"

