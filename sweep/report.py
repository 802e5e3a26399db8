"""`sweep report results/x`: one self-contained HTML page (figures embedded as PNG data, no network).

What was swept (with units), status and NaN counts, for every metric a default figure against the swept
parameters (a line for one parameter, lines per value of the second for two, a heat map for a full 2-D
grid, a parallel-coordinates view for more), the compile and run time of each bucket (from the manifest), the
model's own figures, the best rows for a chosen metric, and the provenance (versions, device, commit, code
fingerprint, the study as run).
"""
from __future__ import annotations

import base64
import html
import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .store import REPORT, Store, atomic_write_bytes
MAX_VALUES_SHOWN = 12


@dataclass
class Swept:
    name: str
    unit: str
    values: list
    numeric: bool

    def label(self) -> str:
        return f"{self.name} [{self.unit}]" if self.unit and self.unit != "-" else self.name


def units(manifest: dict) -> dict[str, str]:
    cols = manifest.get("columns", {})
    return {c["name"]: c.get("unit", "") for role in ("params", "metrics", "traces") for c in cols.get(role, [])}


def swept_params(df: pd.DataFrame, manifest: dict) -> list[Swept]:
    """Parameters (and the case label) that take more than one value in the table, in study order."""
    u = units(manifest)
    names = (["case"] if "case" in df else []) + [c["name"] for c in manifest.get("columns", {}).get("params", [])]
    out = []
    for n in names:
        if n not in df:
            continue
        col = df[n]
        vals = pd.unique(col)
        if len(vals) < 2:
            continue
        numeric = col.dtype.kind in "if"
        out.append(Swept(n, u.get(n, ""), sorted(vals.tolist()) if numeric else list(vals), numeric))
    return out


def values_text(s: Swept) -> str:
    v = s.values
    fmt = (lambda x: f"{x:g}") if s.numeric else str  # noqa: E731
    if len(v) <= MAX_VALUES_SHOWN:
        return ", ".join(fmt(x) for x in v)
    return f"{len(v)} values in [{fmt(v[0])}, {fmt(v[-1])}]" if s.numeric else f"{len(v)} values"


def metric_names(df: pd.DataFrame, manifest: dict) -> list[str]:
    return [c["name"] for c in manifest.get("columns", {}).get("metrics", []) if c["name"] in df]


def nan_counts(df: pd.DataFrame, metrics: list[str]) -> dict[str, int]:
    return {m: int(df[m].isna().sum()) for m in metrics if df[m].dtype.kind == "f" and df[m].isna().any()}


def best_rows(df: pd.DataFrame, sort: str, k: int, columns: list[str]) -> pd.DataFrame:
    desc = sort.startswith("-")
    key = sort.lstrip("-")
    ok = df[df["status"] == "ok"] if "status" in df else df
    return ok.sort_values(key, ascending=not desc, na_position="last").head(k)[columns]


def bucket_times(manifest: dict) -> pd.DataFrame:
    """Per bucket (one compiled program each): the static values that tell the buckets apart, rows, chunks
    done, and the compile and run time summed over its chunks; rows carried over from an earlier study
    version (not computed in this run) as one last line."""
    u = units(manifest)
    buckets = manifest.get("buckets", [])
    chunks = [c for c in manifest.get("chunks", {}).values() if isinstance(c, dict)]
    statics = [b.get("static", {}) for b in buckets]
    keys = [k for k in dict.fromkeys(k for st in statics for k in st)
            if len({json.dumps(st.get(k), sort_keys=True, default=str) for st in statics}) > 1]
    rows = []
    for b, st in zip(buckets, statics):
        mine = [c for c in chunks if c.get("bucket") == b.get("index") and not c.get("carried")]
        done = [c for c in mine if c.get("state") == "done"]
        n_done = sum(int(c.get("rows", 0)) for c in done)
        run_s = sum(float(c.get("run_s", 0.0)) for c in done)
        row = {"bucket": b.get("index")}
        row.update({(f"{k} [{u[k]}]" if u.get(k) not in (None, "", "-") else k): st.get(k) for k in keys})
        row.update({"rows": b.get("rows"), "chunks done": f"{len(done)}/{b.get('chunks', len(mine))}",
                    "compile_s": sum(float(c.get("compile_s", 0.0)) for c in done), "run_s": run_s,
                    "run_ms_per_row": 1e3 * run_s / n_done if n_done else float("nan")})
        rows.append(row)
    carried = [c for c in chunks if c.get("carried")]
    if carried:
        rows.append({"bucket": "carried", "rows": sum(int(c.get("rows", 0)) for c in carried),
                     "chunks done": f"{len(carried)}/{len(carried)}"})
    return pd.DataFrame(rows)


# ---- figures ----
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> str:
    plt = _plt()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=72, bbox_inches="tight")
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


# The report's default figures switch to a log colour scale above two decades of positive data (the model
# figures' own threshold is figstyle.LOG_DECADES).
REPORT_LOG_DECADES = 2.0


def _norm(values: np.ndarray):
    from . import figstyle

    return figstyle.colour_norm(values, decades=REPORT_LOG_DECADES)


def _group_colours(values: list):
    """One colour per value of a grouping parameter, ordered along a sequential map, the same in every
    figure of the report (a value keeps its colour)."""
    import matplotlib

    cmap = matplotlib.colormaps["viridis"]
    n = len(values)
    return {v: cmap(0.9 * i / max(1, n - 1)) for i, v in enumerate(values)}


def metric_figure(df: pd.DataFrame, metric: str, swept: list[Swept], munit: str) -> tuple[str, str] | None:
    """(kind, base64 PNG) of the default figure of one metric, or None if it is constant or all NaN."""
    y = df[metric].astype(float) if df[metric].dtype.kind in "biuf" else None
    if y is None or not np.isfinite(y).any() or np.nanmax(y) == np.nanmin(y) or not swept:
        return None
    plt = _plt()
    ylab = f"{metric} [{munit}]" if munit and munit != "-" else metric
    fig, ax = plt.subplots(figsize=(5.2, 3.4))
    kind = "line"
    if len(swept) == 1 or (len(swept) == 2 and not _is_grid(df, swept)):
        x = swept[0]
        if len(swept) == 2:
            kind = "scatter"
            sc = ax.scatter(_axis(df, x), _axis(df, swept[1]), c=y, s=14, cmap="viridis", norm=_norm(y.to_numpy()))
            ax.set_ylabel(swept[1].label())
            fig.colorbar(sc, ax=ax, label=ylab)
        else:
            order = np.argsort(_axis(df, x), kind="stable")
            ax.plot(np.asarray(_axis(df, x))[order], y.to_numpy()[order], "o-", ms=3, lw=1.2)
            ax.set_ylabel(ylab)
        ax.set_xlabel(x.label())
        _ticks(ax, x)
    elif len(swept) == 2:
        x, g = sorted(swept, key=lambda s: -len(s.values))
        if len(g.values) <= 8 or not (x.numeric and g.numeric):
            colours = _group_colours(g.values)
            for gv in g.values:
                sub = df[df[g.name] == gv]
                order = np.argsort(_axis(sub, x), kind="stable")
                ax.plot(np.asarray(_axis(sub, x))[order], sub[metric].to_numpy(float)[order], "o-", ms=3, lw=1.2,
                        color=colours[gv], label=f"{gv:g}" if g.numeric else str(gv))
            ax.legend(title=g.label(), fontsize=7, title_fontsize=7, ncol=2 if len(g.values) > 4 else 1)
            ax.set_xlabel(x.label())
            ax.set_ylabel(ylab)
            _ticks(ax, x)
        else:
            kind = "heatmap"
            grid = df.pivot_table(index=g.name, columns=x.name, values=metric, aggfunc="mean")
            # one image rather than a mesh of grid.size quads (the same cells)
            im = ax.imshow(grid.to_numpy(), origin="lower", aspect="auto", interpolation="nearest",
                           extent=(0, grid.shape[1], 0, grid.shape[0]), cmap="viridis",
                           norm=_norm(grid.to_numpy().ravel()))
            for axis, vals in ((ax.xaxis, grid.columns), (ax.yaxis, grid.index)):
                pick = np.unique(np.linspace(0, len(vals) - 1, min(len(vals), 12)).round().astype(int))
                axis.set_ticks(pick + 0.5, [f"{vals[i]:g}" for i in pick], fontsize=6)
            ax.set_xlabel(x.label())
            ax.set_ylabel(g.label())
            fig.colorbar(im, ax=ax, label=ylab)
    else:
        kind = "parallel"
        _parallel(ax, df, swept, y, ylab)
    ax.set_title(metric, fontsize=9)
    return kind, _png(fig)


def _axis(df: pd.DataFrame, s: Swept):
    if s.numeric:
        return df[s.name].to_numpy(float)
    pos = {v: i for i, v in enumerate(s.values)}
    return df[s.name].map(pos).to_numpy(float)


def _ticks(ax, s: Swept) -> None:
    if not s.numeric:
        ax.set_xticks(range(len(s.values)), [str(v)[:16] for v in s.values], fontsize=7, rotation=30)
    elif all(v > 0 for v in s.values) and s.values[-1] / s.values[0] > 100:
        ax.set_xscale("log")


def _is_grid(df: pd.DataFrame, swept: list[Swept]) -> bool:
    return int(np.prod([len(s.values) for s in swept])) == len(df.drop_duplicates([s.name for s in swept]))


def _parallel(ax, df, swept: list[Swept], y: pd.Series, ylab: str) -> None:
    """Parallel coordinates: one vertical axis per swept parameter and one for the metric, each scaled to
    [0, 1]; one line per row, coloured by the metric."""
    cols = [_axis(df, s) for s in swept] + [y.to_numpy(float)]
    scaled = []
    for c in cols:
        lo, hi = np.nanmin(c), np.nanmax(c)
        scaled.append((c - lo) / (hi - lo) if hi > lo else np.full_like(c, 0.5))
    data = np.stack(scaled, axis=1)
    norm = _norm(y.to_numpy(float))
    import matplotlib
    from matplotlib.collections import LineCollection

    cmap = matplotlib.colormaps["viridis"]
    step = max(1, len(data) // 2000)
    xs = np.arange(len(cols), dtype=float)
    segs = [np.column_stack([xs, row]) for row in data[::step]]
    vals = y.to_numpy(float)[::step]
    colours = [cmap(norm(v)) if np.isfinite(v) else (0.7, 0.7, 0.7, 1.0) for v in vals]
    ax.add_collection(LineCollection(segs, colors=colours, linewidths=0.6, alpha=0.6))
    ax.set_xlim(-0.1, len(cols) - 0.9)
    ax.set_ylim(-0.05, 1.05)
    labels = [s.label() for s in swept] + [ylab]
    ax.set_xticks(range(len(cols)), labels, fontsize=7, rotation=20)
    ax.set_yticks([0, 1], ["min", "max"], fontsize=7)
    for i in range(len(cols)):
        ax.axvline(i, color="k", lw=0.5)
    sm = matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap)
    ax.figure.colorbar(sm, ax=ax, label=ylab)


# ---- the page ----
CSS = """body{font-family:system-ui,sans-serif;margin:1.5em;max-width:1200px;color:#222}
h1{font-size:1.5em}h2{font-size:1.2em;border-bottom:1px solid #ccc;margin-top:1.6em}
table{border-collapse:collapse;font-size:.85em}td,th{border:1px solid #ddd;padding:2px 6px;text-align:right}
th{background:#f4f4f4}.figs{display:flex;flex-wrap:wrap;gap:8px}.fig{border:1px solid #eee;padding:4px}
.fig img{max-width:560px}.muted{color:#777}pre{background:#f7f7f7;padding:8px;overflow:auto;font-size:.8em}"""
CHECK_JS = """window.addEventListener('load',function(){var im=document.querySelectorAll('img');var ok=0;
for(var i=0;i<im.length;i++){if(im[i].complete&&im[i].naturalWidth>0)ok++;}
document.body.setAttribute('data-figures-rendered',ok+'/'+im.length);});"""


def _e(x) -> str:
    return html.escape(str(x))


def build_html(store: Store, df: pd.DataFrame, sort: str | None = None, top: int = 10) -> str:
    m = store.manifest
    u = units(m)
    swept = swept_params(df, m)
    metrics = metric_names(df, m)
    study = m.get("study", {})
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{_e(study.get('name'))} - sweep report"
             f"</title><style>{CSS}</style><script>{CHECK_JS}</script></head><body>",
             f"<h1>{_e(study.get('name'))} <span class='muted'>({_e(m.get('model'))})</span></h1>"]
    desc = (study.get("effective") or {}).get("description")
    if desc:
        parts.append(f"<p>{_e(desc)}</p>")
    parts.append(f"<p>{len(df):,} of {m.get('n_rows', 0):,} rows; started {_e(m.get('started_at'))}, finished "
                 f"{_e(m.get('finished_at') or '(not finished)')}.</p>")
    parts.append("<h2>What was swept</h2>")
    if swept:
        rows = "".join(f"<tr><td style='text-align:left'>{_e(s.name)}</td><td>{_e(s.unit)}</td>"
                       f"<td>{len(s.values)}</td><td style='text-align:left'>{_e(values_text(s))}</td></tr>"
                       for s in swept)
        parts.append(f"<table id='swept'><tr><th>parameter</th><th>unit</th><th>values</th><th></th></tr>{rows}"
                     f"</table>")
    else:
        parts.append("<p>One configuration (nothing varies).</p>")
    counts = df["status"].value_counts() if "status" in df else pd.Series(dtype=int)
    nans = nan_counts(df, metrics)
    parts.append("<h2>Status</h2><table id='status'><tr><th>status</th><th>rows</th></tr>" +
                 "".join(f"<tr><td style='text-align:left'>{_e(k)}</td><td>{v:,}</td></tr>" for k, v in counts.items())
                 + "</table>")
    if nans:
        parts.append("<p>NaN values: " + ", ".join(f"{_e(k)} {v:,}" for k, v in nans.items()) + "</p>")
    times = bucket_times(m)
    if len(times):
        parts.append("<h2>Compile and run time per bucket</h2><p class='muted'>One bucket per combination of "
                     "static parameters (one compiled program); times summed over its chunks done, from the "
                     "manifest.</p>" + times.to_html(index=False, table_id="buckets", na_rep="",
                                                      float_format=lambda x: f"{x:.4g}"))
    parts.append("<h2>Metrics against the swept parameters</h2><div class='figs'>")
    flat = []
    for name in metrics:
        fig = metric_figure(df, name, swept, u.get(name, ""))
        if fig is None:
            flat.append(name)
            continue
        kind, png = fig
        parts.append(f"<div class='fig' data-kind='{kind}'><img alt='{_e(name)}' "
                     f"src='data:image/png;base64,{png}'></div>")
    parts.append("</div>")
    if flat:
        parts.append("<p class='muted'>Constant, non-numeric or all-NaN (no figure): " +
                     ", ".join(_e(f) for f in flat) + "</p>")
    model_figs = [store.figures_dir / f for f in m.get("figures", []) if f.endswith(".png")]
    model_figs = [f for f in model_figs if f.is_file()]
    if model_figs:
        parts.append("<h2>The model's figures</h2><div class='figs'>")
        for f in model_figs:
            b64 = base64.b64encode(f.read_bytes()).decode()
            parts.append(f"<div class='fig'><img alt='{_e(f.name)}' src='data:image/png;base64,{b64}'></div>")
        parts.append("</div>")
    sort = sort or next((n for n in metrics if df[n].dtype.kind == "f"), None)
    if sort and sort.lstrip("-") in df:
        cols = [s.name for s in swept] + [sort.lstrip("-")] + [c for c in ("status", "config_id") if c in df]
        best = best_rows(df, sort, top, list(dict.fromkeys(cols)))
        order = "largest" if sort.startswith("-") else "smallest"
        parts.append(f"<h2>Best rows: {order} {_e(sort.lstrip('-'))}</h2>" +
                     best.to_html(index=False, table_id="best", float_format=lambda x: f"{x:.6g}"))
    parts.append("<h2>Provenance</h2><table id='provenance'>")
    dev = m.get("device", {})
    fp = m.get("fingerprint", {})
    prov = [("device", f"{dev.get('count')}x {dev.get('platform')} ({dev.get('kind')})"),
            ("git commit", m.get("git_commit")), ("model code sha256", fp.get("model_code_sha256")),
            ("JAX flags", json.dumps(m.get("jax_flags", {}))), ("study file", study.get("path")),
            ("overrides", " ".join(study.get("overrides") or []) or "none"),
            ("study versions", len(m.get("study_versions", [])) or 1),
            ("timing", json.dumps(m.get("timing", {})))]
    prov += [(k, v) for k, v in (m.get("versions") or {}).items()]
    parts.append("".join(f"<tr><th style='text-align:left'>{_e(k)}</th><td style='text-align:left'>{_e(v)}</td></tr>"
                         for k, v in prov) + "</table>")
    parts.append(f"<details><summary>study file as run</summary><pre>{_e(study.get('text', ''))}</pre></details>")
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(store: Store, df: pd.DataFrame | None = None, sort: str | None = None, top: int = 10) -> Path:
    df = store.load_metrics() if df is None else df
    if sort is not None and sort.lstrip("-") not in df:
        from .errors import InputError

        raise InputError(f"--sort {sort!r}: not a column of the table; metrics are {metric_names(df, store.manifest)}")
    path = store.out / REPORT
    with np.errstate(all="ignore"):
        page = build_html(store, df, sort, top)
    atomic_write_bytes(path, page.encode())
    return path
