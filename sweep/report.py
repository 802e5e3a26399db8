"""`sweep report results/x`: one self-contained HTML page (no network needed: plotly.js and the model's PNG
figures are embedded).

What was swept (with units), status and NaN counts, for every metric a default figure against the swept
parameters (sweep/report_figures.py: a line for one parameter, lines per value of the second for two, a
heat map for a full 2-D grid, a parallel-coordinates view for more; interactive, drawn by plotly.js in the
browser), the compile and run time of each bucket (from the manifest), the model's own figures, the best
rows for a chosen metric, and the provenance (versions, device, commit, code fingerprint, the study as run).
"""
from __future__ import annotations

import base64
import functools
import html
import importlib.util
import json
from pathlib import Path

import numpy as np
import pandas as pd

from .figstyle import axis_label
from .report_figures import Swept, metric_figure, plan_figures
from .store import REPORT, Store, atomic_write_bytes

MAX_VALUES_SHOWN = 12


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
        row.update({axis_label(k, u): st.get(k) for k in keys})
        row.update({"rows": b.get("rows"), "chunks done": f"{len(done)}/{b.get('chunks', len(mine))}",
                    "compile_s": sum(float(c.get("compile_s", 0.0)) for c in done), "run_s": run_s,
                    "run_ms_per_row": 1e3 * run_s / n_done if n_done else float("nan")})
        rows.append(row)
    carried = [c for c in chunks if c.get("carried")]
    if carried:
        rows.append({"bucket": "carried", "rows": sum(int(c.get("rows", 0)) for c in carried),
                     "chunks done": f"{len(carried)}/{len(carried)}"})
    return pd.DataFrame(rows)


# ---- the page ----
CSS = """body{font-family:system-ui,sans-serif;margin:1.5em;max-width:1200px;color:#222}
h1{font-size:1.5em}h2{font-size:1.2em;border-bottom:1px solid #ccc;margin-top:1.6em}
table{border-collapse:collapse;font-size:.85em}td,th{border:1px solid #ddd;padding:2px 6px;text-align:right}
th{background:#f4f4f4}.figs{display:flex;flex-wrap:wrap;gap:8px}.fig{border:1px solid #eee;padding:4px}
.fig img{max-width:560px}.muted{color:#777}pre{background:#f7f7f7;padding:8px;overflow:auto;font-size:.8em}"""
# Draws the figures, then records on <body> how many figures (plots and images) rendered: a plot counts
# when plotly.js drew its traces, an image when it decoded.
DRAW_JS = """window.addEventListener('load',function(){
var specs=JSON.parse(document.getElementById('figure-data').textContent);var cfg={displaylogo:false};
var jobs=Object.keys(specs).map(function(id){var f=specs[id];
return Plotly.newPlot(id,f.data,f.layout,cfg).then(function(div){
return div.querySelector('.main-svg')&&div.querySelector('.scatterlayer .trace path, .heatmaplayer image')?1:0;},
function(){return 0;});});
Promise.all(jobs).then(function(drawn){var ok=drawn.reduce(function(a,b){return a+b;},0);
var im=document.querySelectorAll('img');for(var i=0;i<im.length;i++){if(im[i].complete&&im[i].naturalWidth>0)ok++;}
document.body.setAttribute('data-figures-rendered',ok+'/'+(drawn.length+im.length));});});"""


@functools.cache
def plotly_js() -> str:
    """plotly.js as shipped with the plotly package (read once per process)."""
    spec = importlib.util.find_spec("plotly")
    path = Path(next(iter(spec.submodule_search_locations)), "package_data", "plotly.min.js") if spec else None
    if path is None or not path.is_file():
        from .errors import RunError

        raise RunError("the report needs plotly.js from the plotly package (pip install plotly), which is not "
                       "installed; the results are saved (sweep report rewrites the page)")
    return path.read_text(encoding="utf-8")


def _e(x) -> str:
    return html.escape(str(x))


def _script_json(obj) -> str:
    """JSON safe inside a <script> element."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")


def build_html(store: Store, df: pd.DataFrame, sort: str | None = None, top: int = 10) -> str:
    m = store.manifest
    u = units(m)
    swept = swept_params(df, m)
    metrics = metric_names(df, m)
    study = m.get("study", {})
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{_e(study.get('name'))} - sweep report"
             f"</title><style>{CSS}</style><script>{DRAW_JS}</script></head><body>",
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
    flat, specs = [], {}
    plan = plan_figures(df, swept)
    for name in metrics:
        fig = metric_figure(plan, df, name, u.get(name, ""))
        if fig is None:
            flat.append(name)
            continue
        fid = f"fig-{len(specs)}"
        specs[fid] = fig
        parts.append(f"<div class='fig' data-kind='{plan.kind}' data-metric='{_e(name)}'><div id='{fid}'></div></div>")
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
    parts.append(f"<script type='application/json' id='figure-data'>{_script_json(specs)}</script>")
    parts.append(f"<script>{plotly_js() if specs else 'var Plotly=null;'}</script>")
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
