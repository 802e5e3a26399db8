"""`sweep report results/x`: one self-contained HTML page (no network needed: plotly.js and the model's PNG
figures are embedded).

The first screen answers the study's question: what was swept (with units), how many rows are ok and why
the others are not, the headline metrics (the model's non-auxiliary ones: range of the finite values,
non-finite values counted with what they mean), the best rows; beside it one interactive figure with a
selector for the figure kind, the metric and the parameter on each axis (sweep/report/view.js; the view
it opens on: sweep/report/opening_view.py). Below: every metric (auxiliary ones too), the compile and run time
of each bucket, the model's own figures, the provenance (a table: versions, device, commit, code
fingerprint, timing, JAX flags) and the study as run.
"""
from __future__ import annotations

import base64
import functools
import html
import importlib.resources
import importlib.util
import json
from pathlib import Path

import numpy as np
import pandas as pd

from ..figstyle import axis_label, distinct_labels, fmt_sig, fmt_value
from ..model import BETTER
from .data import (ORDER_WORDS, Column, best_rows, columns_of, dataset, headline, metric_facts, not_ok_text, ok_rows,
                   status_lines)
from .opening_view import Swept, default_view
from ..store.files import REPORT, atomic_write_bytes
from ..store.folder import Store

MAX_VALUES_SHOWN = 12
TOP_FIRST_SCREEN = 5


def units(manifest: dict) -> dict[str, str]:
    cols = manifest.get("columns", {})
    return {c["name"]: c.get("unit", "") for role in ("params", "metrics", "traces") for c in cols.get(role, [])}


def swept_params(df: pd.DataFrame, manifest: dict) -> list[Swept]:
    """Parameters (and the case label) that take more than one value in the table, in study order."""
    u = units(manifest)
    df = displayable(df)
    names = (["case"] if "case" in df else []) + [c["name"] for c in manifest.get("columns", {}).get("params", [])]
    out = []
    for n in dict.fromkeys(names):
        if n not in df:
            continue
        col = df[n]
        vals = pd.unique(col)
        if len(vals) < 2:
            continue
        numeric = col.dtype.kind in "iuf"
        out.append(Swept(n, u.get(n, ""), sorted(vals.tolist()) if numeric else list(vals), numeric))
    return out


def displayable(df: pd.DataFrame) -> pd.DataFrame:
    """The table with list or array values (vector parameters) as their text, `(2, 0, 0)`, so that every
    column can be counted, grouped and drawn as categories."""
    out = None
    for c in df.columns:
        if df[c].dtype == object and df[c].map(lambda v: isinstance(v, (list, tuple, np.ndarray))).any():
            out = df.copy() if out is None else out
            out[c] = df[c].map(lambda v: fmt_value(v) if isinstance(v, (list, tuple, np.ndarray)) else v)
    return df if out is None else out


def values_text(s: Swept) -> str:
    v = s.values
    if len(v) > MAX_VALUES_SHOWN:
        return f"{len(v):,} values in [{fmt_sig(v[0])}, {fmt_sig(v[-1])}]" if s.numeric else f"{len(v):,} values"
    return ", ".join(distinct_labels(v)) if s.numeric else "; ".join(str(x) for x in v)


def metric_names(df: pd.DataFrame, manifest: dict) -> list[str]:
    return [c["name"] for c in manifest.get("columns", {}).get("metrics", []) if c["name"] in df]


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


def provenance_rows(m: dict) -> list[tuple[str, str]]:
    """The provenance table: one line per fact; times in s to 3 significant figures, flags one a line."""
    dev = m.get("device", {})
    fp = m.get("fingerprint", {})
    study = m.get("study", {})
    rows = [("device", f"{dev.get('count')}x {dev.get('platform')} ({dev.get('kind')})" if dev else "not recorded"),
            ("git commit", str(m.get("git_commit"))), ("model code sha256", str(fp.get("model_code_sha256"))),
            ("study file", str(study.get("path"))), ("overrides", " ".join(study.get("overrides") or []) or "none"),
            ("study versions", str(len(m.get("study_versions", [])) or 1))]
    for k, v in (m.get("timing") or {}).items():
        rows.append((f"timing: {k}", f"{fmt_sig(v, 3)} s" if k.endswith("_s") and isinstance(v, (int, float))
                     else (f"{v:,}" if isinstance(v, int) else str(v))))
    for k, v in (m.get("jax_flags") or {}).items():
        rows.append((f"JAX flag: {k}", json.dumps(v) if not isinstance(v, str) else v))
    rows += [(f"version: {k}", str(v)) for k, v in (m.get("versions") or {}).items()]
    return rows


# ---- the page ----
CSS = """body{font-family:system-ui,sans-serif;margin:12px 16px;color:#222;font-size:14px}
h1{font-size:1.35em;margin:0 0 2px}h2{font-size:1.1em;border-bottom:1px solid #ccc;margin:1.4em 0 .4em}
h3{font-size:.95em;margin:.7em 0 .2em}p{margin:.25em 0}
table{border-collapse:collapse;font-size:.82em}td,th{border:1px solid #ddd;padding:1px 5px;text-align:right}
th{background:#f4f4f4}td.l,th.l{text-align:left}td{white-space:nowrap}td.l{white-space:normal}
.top{display:grid;grid-template-columns:minmax(360px,520px) minmax(0,1fr);
gap:14px;align-items:start}#summary{overflow-x:auto}.figs{display:flex;flex-wrap:wrap;gap:8px}
.fig{border:1px solid #eee;padding:4px}.fig img{max-width:560px}.muted{color:#777}.bad{color:#a40}
.controls{display:flex;flex-wrap:wrap;gap:4px 12px;font-size:.85em;margin-bottom:2px}.controls select{max-width:220px}
.figtitle{font-weight:600;font-size:.95em;margin:4px 0 0}.note{font-size:.8em;color:#555}
pre{background:#f7f7f7;padding:8px;overflow:auto;font-size:.8em}"""


@functools.cache
def plotly_js() -> str:
    """plotly.js as shipped with the plotly package (read once per process)."""
    spec = importlib.util.find_spec("plotly")
    path = Path(next(iter(spec.submodule_search_locations)), "package_data", "plotly.min.js") if spec else None
    if path is None or not path.is_file():
        from ..errors import RunError

        raise RunError("the report needs plotly.js from the plotly package (pip install plotly), which is not "
                       "installed; the results are saved (sweep report rewrites the page)")
    return path.read_text(encoding="utf-8")


@functools.cache
def view_js() -> str:
    """The figure view (sweep/report/view.js, package data), read once per process."""
    return importlib.resources.files(__package__).joinpath("view.js").read_text(encoding="utf-8")


def _e(x) -> str:
    return html.escape(str(x))


def _script_json(obj) -> str:
    """JSON safe inside a <script> element (no inf or NaN: those travel inside the typed arrays)."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")


def table_html(df: pd.DataFrame, table_id: str, left: tuple[str, ...] = ()) -> str:
    """A table with text cells as given and numbers to 4 significant figures (inf / NaN said as such)."""
    def cell(v):
        if isinstance(v, (float, np.floating)):
            return fmt_sig(v, 4)
        if isinstance(v, (bool, np.bool_)):
            return str(bool(v)).lower()
        return str(v)
    head = "".join(f"<th class='{'l' if c in left else ''}'>{_e(c)}</th>" for c in df.columns)
    body = "".join("<tr>" + "".join(f"<td class='{'l' if c in left else ''}'>{_e(cell(v))}</td>"
                                    for c, v in zip(df.columns, row)) + "</tr>"
                   for row in df.itertuples(index=False))
    return f"<table id='{table_id}'><tr>{head}</tr>{body}</table>"


def status_html(df: pd.DataFrame, m: dict) -> str:
    ok, others = status_lines(df, m)
    bad = sum(n for _, n, _ in others)
    why = "; ".join(f"{_e(k)} {n:,}" + (f" ({_e(d)})" if d else "") for k, n, d in others)
    rows = f"<tr><td class='l'>ok</td><td>{ok:,}</td></tr>" + "".join(
        f"<tr><td class='l bad'>{_e(k)}</td><td>{n:,}</td></tr>" for k, n, _ in others)
    text = f"{ok:,} ok" + (f", {bad:,} not ok: {why}" if bad else ", none failed")
    return f"<p id='status-line'>{len(df):,} rows: {text}.</p><table id='status' hidden>{rows}</table>"


def swept_html(swept: list[Swept]) -> str:
    if not swept:
        return "<p>One configuration (nothing varies).</p>"
    rows = "".join(f"<tr><td class='l'>{_e(s.name)}</td><td class='l'>{_e(s.unit if s.unit != '-' else '')}</td>"
                   f"<td>{len(s.values)}</td><td class='l'>{_e(values_text(s))}</td></tr>" for s in swept)
    return f"<table id='swept'><tr><th class='l'>parameter</th><th class='l'>unit</th><th>n</th>" \
           f"<th class='l'>values</th></tr>{rows}</table>"


def sort_metric(df: pd.DataFrame, cols: list[Column], sort: str | None) -> tuple[str | None, str]:
    """(metric, order) of the best-rows table: `--sort [-]METRIC` as given (largest first with '-'),
    else the first headline metric (then auxiliary) that declares what better is and has a ranked value
    among the ok rows, in its declared order; (None, "") where no metric says what better is."""
    if sort:
        return sort.lstrip("-"), "larger" if sort.startswith("-") else "smaller"
    ok = ok_rows(df)
    for aux in (False, True):
        for c in cols:
            if c.role == "metric" and c.auxiliary == aux and not c.categorical and c.better != "none" and \
                    (~np.isnan(ok[c.name].to_numpy(float))).any():
                return c.name, c.better
    return None, ""


def best_html(df, swept, cols, sort, top, table_id) -> str:
    key, order = sort_metric(df, cols, sort)
    if key is None:
        return ("<p class='muted' id='no-best'>No best rows: no metric of this model declares what a better value "
                "is (`sweep report --sort [-]METRIC` ranks the rows by one).</p>" if table_id == "best" else "")
    columns = list(dict.fromkeys([key] + [s.name for s in swept] + [c for c in ("status",) if c in df]))
    best = best_rows(df, key, order, top, columns)
    col = next((c for c in cols if c.name == key), None)
    better = col.better if col is not None else "none"
    declared = BETTER[better] if better != "none" else "the model declares no better value"
    what = "Best rows" if better == order else "Rows ranked"
    return (f"<h3>{what}: {ORDER_WORDS[order]} {_e(key)} first ({_e(declared)}; status ok, NaN not ranked)</h3>"
            + table_html(best, table_id, ("status",)))


def view_html(view_id: str, data: dict) -> tuple[str, str]:
    """(the view's element, its data script)."""
    return (f"<section class='view' data-view='{view_id}'></section>",
            f"<script type='application/json' id='{view_id}'>{_script_json(data)}</script>")


def page(title: str, body: list[str], scripts: list[str]) -> str:
    return "\n".join([f"<!doctype html><html><head><meta charset='utf-8'><title>{_e(title)}</title>"
                      f"<style>{CSS}</style></head><body>", *body, *scripts,
                      f"<script>{plotly_js()}</script>", f"<script>{view_js()}</script>", "</body></html>"])


def build_html(store: Store, df: pd.DataFrame, sort: str | None = None, top: int = 10) -> str:
    m = store.manifest
    df = displayable(df)
    swept = swept_params(df, m)
    names = [s.name for s in swept]
    cols = columns_of(df, m, names)
    study = m.get("study", {})
    head_cols = [c.name for c in cols if c.role == "metric" and not c.auxiliary]
    aux_cols = [c.name for c in cols if c.role == "metric" and c.auxiliary]
    view = default_view(df, swept, head_cols, aux_cols)
    # one configuration (nothing swept): no figure, the tables say it all
    el, data_script = view_html("view-data-0", dataset(df, m, names, view)) if view["kind"] else ("", "")
    desc = (study.get("effective") or {}).get("description")
    heads = headline(df, cols)
    summary = [f"<h1>{_e(study.get('name'))} <span class='muted'>({_e(m.get('model'))})</span></h1>",
               f"<p>{_e(desc)}</p>" if desc else "",
               f"<p class='muted'>{len(df):,} of {m.get('n_rows', 0):,} rows; finished "
               f"{_e(m.get('finished_at') or '(not finished)')}</p>",
               f"<p class='muted'>{_e(store.kept_line())}</p>" if store.kept_line() else "",
               "<h3>What was swept</h3>", swept_html(swept), "<h3>Rows</h3>", status_html(df, m)]
    left_out = not_ok_text(df)
    if len(heads):
        shown = heads.drop(columns=[c for c in ("other values",) if not (heads[c] != "").any()])
        summary += ["<h3>Headline metrics</h3>",
                    f"<p class='muted' id='headline-rows'>Over the {len(ok_rows(df)):,} ok rows"
                    + (f"; {_e(left_out)}" if left_out else "") + ".</p>",
                    table_html(shown, "headline", ("metric", "unit", "other values"))]
    if aux_cols:
        summary.append(f"<p class='muted'>{len(aux_cols)} auxiliary metrics (listed below, in the figure's "
                       f"metric selector).</p>")
    summary.append(best_html(df, swept, cols, sort, min(top, TOP_FIRST_SCREEN), "best"))
    body = [f"<div class='top'><section id='summary'>{''.join(summary)}</section>{el}</div>" if el else
            f"<section id='summary'>{''.join(summary)}</section>"]
    ok = ok_rows(df)
    body.append("<h2>Every metric</h2>" + (f"<p class='muted'>Over the {len(ok):,} ok rows; {_e(left_out)}.</p>"
                                            if left_out else "") + table_html(
        pd.DataFrame([{**metric_facts(ok[c.name], c), "role": "auxiliary" if c.auxiliary else "headline",
                       "better": c.better if c.better != "none" else "", "meaning": c.doc}
                      for c in cols if c.role == "metric"]),
        "metrics", ("metric", "unit", "other values", "role", "better", "meaning")))
    times = bucket_times(m)
    if len(times):
        body.append("<h2>Compile and run time per bucket</h2><p class='muted'>One bucket per combination of "
                    "static parameters (one compiled program); times summed over its chunks done, from the "
                    "manifest.</p>" + table_html(times, "buckets", ("chunks done",)))
    model_figs = [store.figures_dir / f for f in m.get("figures", []) if f.endswith(".png")]
    model_figs = [f for f in model_figs if f.is_file()]
    if model_figs:
        body.append("<h2>The model's figures</h2><div class='figs'>")
        for f in model_figs:
            b64 = base64.b64encode(f.read_bytes()).decode()
            body.append(f"<div class='fig'><img alt='{_e(f.name)}' src='data:image/png;base64,{b64}'></div>")
        body.append("</div>")
    if top > TOP_FIRST_SCREEN:
        body.append(best_html(df, swept, cols, sort, top, "best-all").replace("<h3>", "<h2>").replace("</h3>",
                                                                                                      "</h2>"))
    body.append("<h2>Provenance</h2><table id='provenance'>" + "".join(
        f"<tr><th class='l'>{_e(k)}</th><td class='l'>{_e(v)}</td></tr>" for k, v in provenance_rows(m)) + "</table>")
    body.append(f"<details><summary>study file as run</summary><pre>{_e(study.get('text', ''))}</pre></details>")
    return page(f"{study.get('name')} - sweep report", body, [data_script] if data_script else [])


def write_report(store: Store, df: pd.DataFrame | None = None, sort: str | None = None, top: int = 10) -> Path:
    df = store.load_metrics() if df is None else df
    if sort is not None and sort.lstrip("-") not in df:
        from ..errors import InputError

        raise InputError(f"--sort {sort!r}: not a column of the table; metrics are {metric_names(df, store.manifest)}")
    path = store.out / REPORT
    with np.errstate(all="ignore"):
        html_text = build_html(store, df, sort, top)
    atomic_write_bytes(path, html_text.encode())
    return path
