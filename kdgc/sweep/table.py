"""A sweep's rows as a table: :func:`load` (a pandas DataFrame), :func:`best` points,
and the CSV / markdown files written next to the store (docs/sweeps.md)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from kdgc.errors import ConfigurationError
from kdgc.sweep.store import Store
from kdgc.sweep.worker import COLUMNS, METRICS

#: results written next to the store
RESULTS_CSV = "results.csv"


def load(out):
    """The rows of a sweep as a pandas DataFrame, indexed by point index: one column per
    swept setting (named as in the spec), ``seed``, one per metric of the health report
    (:data:`kdgc.sweep.worker.METRICS`), then ``ok``, ``flags``, ``diverged``,
    ``t_diverged``, ``error``, ``predicted_stable``, ``stability_margin``,
    ``wall_time``, ``warnings``, ``session``. Points not run yet have no row.
    """
    import pandas as pd

    with Store(out, create=False) as store:
        meta = store.meta()
        rows = store.rows()
    swept = json.loads(meta.get("swept", "[]"))
    records = []
    for idx, _key, params, seed, result, session, _fin in rows:
        rec = {"index": idx}
        rec.update({n: params.get(n) for n in swept})
        rec["seed"] = seed
        rec.update(result)
        rec["session"] = session
        records.append(rec)
    cols = ["index", *swept, "seed", *METRICS, *(c for c, _, _ in COLUMNS), "session"]
    df = pd.DataFrame.from_records(records, columns=cols)
    df = df.set_index("index")
    for m in (*METRICS, "t_diverged", "predicted_stable", "stability_margin", "wall_time"):
        df[m] = df[m].astype(float)
    for b in ("ok", "diverged"):
        df[b] = df[b].astype(bool)
    return df


def best(df, metric: str, n: int = 10):
    """The ``n`` rows with the smallest ``metric`` among those that neither diverged nor
    raised."""
    if metric not in df.columns:
        raise ConfigurationError(f"no metric {metric!r} in the sweep; the metrics are: "
                                 f"{', '.join(METRICS)}")
    ok = df[(~df["diverged"]) & (df["error"] == "") & df[metric].notna()]
    return ok.sort_values(metric, kind="stable").head(n)


def _markdown(df) -> str:
    cols = ["index", *df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]

    def fmt(v):
        if isinstance(v, float):
            return "nan" if math.isnan(v) else f"{v:.4g}"
        return str(v)

    for idx, *vals in df.itertuples(name=None):
        lines.append("| " + " | ".join([str(idx), *(fmt(v) for v in vals)]) + " |")
    return "\n".join(lines) + "\n"


def write_tables(out, spec) -> list:
    """results.csv (every row), best.csv and best.md (the best points; without the wall
    time, so that they are the same on every machine)."""
    out = Path(out)
    df = load(out)
    df.to_csv(out / RESULTS_CSV)
    metric = spec.metric
    if metric not in df.columns:
        metric = "tangent_err_max"
    b = best(df, metric, int(spec.best.get("n", 10)))
    shown = ("tangent_err_max", "force_err_max", "null_err_max", "peak_force", "effort_limit")
    keep = [c for c in (*spec.swept, metric, *(m for m in shown if m != metric),
                        "predicted_stable", "stability_margin", "seed")
            if c in b.columns and (c in spec.swept or c == metric or b[c].notna().any())]
    b = b[keep]
    b.to_csv(out / "best.csv")
    (out / "best.md").write_text(
        f"Best {len(b)} of {len(df)} points of the sweep '{spec.task}' by {metric} "
        f"(smallest first; diverged and failed points left out; every value of every "
        f"point is in {RESULTS_CSV}).\n\n" + _markdown(b))
    return [out / RESULTS_CSV, out / "best.csv", out / "best.md"]
