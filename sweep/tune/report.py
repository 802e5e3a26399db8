"""`sweep report` of a tune output: one self-contained HTML page (figures embedded as PNG) with the result,
the loss history, the parameter path and the fit (figures redrawn from the stored history and traces), for
the steady objective its designs over the batch (a table and an interactive plotly.js figure, embedded:
sweep/tune/report_designs.py), the restarts, the timing, the best steps and the provenance (versions,
device, commit, the study as run)."""
from __future__ import annotations

import base64
import html
import json
from pathlib import Path

import numpy as np
import pandas as pd

from ..store.files import atomic_write_bytes
from . import output
from ..report.page import plotly_js
from .figure import loss_unit, tune_figures
from .report_designs import design_section, has_designs
from .summary import open_tune, params_frame, restarts_frame, result_text, state_text, timing_text

CSS = """body{font-family:system-ui,sans-serif;margin:1.5em;max-width:1200px;color:#222}
h1{font-size:1.5em}h2{font-size:1.2em;border-bottom:1px solid #ccc;margin-top:1.6em}
table{border-collapse:collapse;font-size:.85em}td,th{border:1px solid #ddd;padding:2px 6px;text-align:right}
th{background:#f4f4f4}td.never{text-align:center;color:#a33}.figctl{margin:.6em 0}
.figs{display:flex;flex-wrap:wrap;gap:8px}.fig{border:1px solid #eee;padding:4px}
.fig img{max-width:600px}.muted{color:#777}pre{background:#f7f7f7;padding:8px;overflow:auto;font-size:.8em}"""
# records on <body> how many figures decoded, as the sweep report does (data-figures-rendered="drawn/total")
# (images decoded, plotly figures drawn: their element's data-drawn, set once plotly drew it)
DRAW_JS = """window.tuneFiguresCounted=function(){var im=document.querySelectorAll('img'),
pl=document.querySelectorAll('[data-plot]'),ok=0,i;
for(i=0;i<im.length;i++){if(im[i].complete&&im[i].naturalWidth>0)ok++;}
for(i=0;i<pl.length;i++){if(pl[i].getAttribute('data-drawn')==='1')ok++;}
document.body.setAttribute('data-figures-rendered',ok+'/'+(im.length+pl.length));};
window.addEventListener('load',window.tuneFiguresCounted);"""
FIGURE_TITLES = {"loss.png": "Loss over steps", "path.png": "Parameter path", "fit.png": "The fit"}


def _e(x) -> str:
    return html.escape(str(x))


def _table(df: pd.DataFrame, table_id: str) -> str:
    return df.to_html(index=False, table_id=table_id, na_rep="", float_format=lambda x: f"{x:.6g}")


def build_tune_html(out: Path, manifest: dict, hist: pd.DataFrame, figures: list[str], top: int = 10) -> str:
    m, study = manifest, manifest["study"]
    t = m["tune"]
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{_e(study.get('name'))} - tune report"
             f"</title><style>{CSS}</style><script>{DRAW_JS}</script></head><body>",
             f"<h1>{_e(study.get('name'))} <span class='muted'>(tune, {_e(m.get('model'))})</span></h1>"]
    desc = (study.get("effective") or {}).get("description")
    if desc:
        parts.append(f"<p>{_e(desc)}</p>")
    parts.append(f"<p>{_e(t['objective'])} of {_e(', '.join(t['channels']))}; {_e(t['optimizer'])}, learning rate "
                 f"{t['learning_rate']:g}, {int(t['steps']) + 1} steps x {t['restarts']} restarts; "
                 f"{_e(state_text(m))}.</p>")
    parts.append(f"<h2>Result</h2><p id='result'>{_e(result_text(m))}</p>" + _table(params_frame(m), "params"))
    scripts = []
    if has_designs(out, m):
        section, script = design_section(out, m, loss_unit(m))
        parts.append(section)
        scripts = [f"<script>{plotly_js()}</script>", script]   # plotly.js before the figure's script
    if figures:
        parts.append("<h2>Figures</h2><div class='figs'>")
        for name in figures:
            b64 = base64.b64encode((out / "figures" / name).read_bytes()).decode()
            parts.append(f"<div class='fig' data-figure='{_e(name)}'><div>{_e(FIGURE_TITLES.get(name, name))}</div>"
                         f"<img alt='{_e(name)}' src='data:image/png;base64,{b64}'></div>")
        parts.append("</div>")
    if len(hist):
        parts.append("<h2>Restarts</h2>" + _table(restarts_frame(m, hist), "restarts"))
        best = hist.sort_values("loss", na_position="last").head(top)
        parts.append(f"<h2>Best {len(best)} steps (smallest loss)</h2>" + _table(best, "best"))
    parts.append(f"<h2>Timing</h2><p id='timing'>{_e(timing_text(m))}</p>")
    dev, fp = m.get("device", {}), m.get("fingerprint", {})
    prov = [("device", f"{dev.get('count')}x {dev.get('platform')} ({dev.get('kind')})"),
            ("git commit", m.get("git_commit")), ("model code sha256", fp.get("model_code_sha256")),
            ("JAX flags", json.dumps(m.get("jax_flags", {}))), ("study file", study.get("path")),
            ("overrides", " ".join(study.get("overrides") or []) or "none"),
            ("target", json.dumps(t.get("target"))), ("XLA slow-compile alarms", len(m.get("xla_messages", [])))]
    prov += [(k, v) for k, v in (m.get("versions") or {}).items()]
    parts.append("<h2>Provenance</h2><table id='provenance'>" + "".join(
        f"<tr><th style='text-align:left'>{_e(k)}</th><td style='text-align:left'>{_e(v)}</td></tr>"
        for k, v in prov) + "</table>")
    parts.append(f"<details><summary>study file as run</summary><pre>{_e(study.get('text', ''))}</pre></details>")
    parts += [*scripts, "</body></html>"]
    return "\n".join(parts)


def write_tune_report(out: Path, top: int = 10) -> Path:
    """Redraw the figures from the stored data and write <out>/report.html; returns its path."""
    out = Path(out)
    m, hist = open_tune(out)
    with np.errstate(all="ignore"):
        # the objective's own figures (steady.png: drawn by designs.py from its own evaluations) are kept
        kept = [f for f in m.get("figures", []) if f not in output.FIGURES and (out / "figures" / f).is_file()]
        figures = tune_figures(out / "figures", m, hist, output.read_traces(out, m)) + kept
        if figures != m.get("figures"):
            m["figures"] = figures
            output.write_manifest(out, m)
        page = build_tune_html(out, m, hist, figures, top)
    path = out / output.REPORT
    atomic_write_bytes(path, page.encode())
    return path
