"""The steady objective's section of the tune report: the design table and an interactive figure, read from
the tune output's steady.csv, steady.json and steady_traces.parquet (sweep/tune/designs.py).

Table: one row per design (the model's baselines, then the tuned one): the objective's loss over the batch
(its reduction, mean or worst), and the mean and worst over the batch of the overshoot, the settling time and
the residual swing of the first channel, with their units; a design that does not settle in some conditions
says so in place of its settling times (they are NaN then: no number stands for "never").

With [tune.holdout], the held-out tables follow (holdout.csv): per batch (as drawn; with the `without`
parameters at 0) and design the residual swing and overshoot, the ratios to the reference design and the
model's limit measures.

Figure (plotly.js, drawn in the browser, offline): the channel over time of every design at one condition of
the batch, at the nominal one (the middle of every range) or the batch's mean; below, each design's command
and the condition's trace where the model names them (Model.tune_command_trace, tune_condition_trace: the
tether's reference speed, i.e. its speed profile, and its wind, the gust included). A sample that is
not finite is drawn as a gap (JSON has no inf or NaN) and counted under the figure. The figure's element
records what it drew (data-drawn, data-traces, data-condition, data-non-finite) for the page's tests.
"""
from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np
import pandas as pd

from ..report.page import _script_json as script_json
from .designs import TRACES
from .output import from_json_safe

MEAN = "mean"          # the figure's key of the batch mean
DIGITS = 6             # significant digits of the figure's numbers
MEASURES = (("overshoot", "overshoot"), ("settling_time", "settling time"), ("residual_swing", "residual swing"))

DESIGNS_JS = r"""
(function(){
'use strict';
var el=document.getElementById('designs-figure');if(!el||typeof Plotly==='undefined')return;
var D=JSON.parse(document.getElementById('designs-data').textContent);
var sel=document.getElementById('designs-condition'),chSel=document.getElementById('designs-channel');
var PAL=['#1f77b4','#d62728','#2ca02c','#ff7f0e','#9467bd','#8c564b','#e377c2','#7f7f7f'];
function colour(d,i){return d==='tuned'?'#000000':PAL[i%PAL.length];}
function bad(ys){var n=0;for(var i=0;i<ys.length;i++)if(ys[i]===null)n++;return n;}
function draw(){
  var cond=sel.value,ch=chSel?chSel.value:D.channels[0],tr=[],nonFinite=0;
  var rows=1+(D.command?1:0)+(D.condition?1:0);
  var h=rows===1?[0,1]:rows===2?[[0.42,1],[0,0.34]]:[[0.5,1],[0.24,0.44],[0,0.18]];
  D.designs.forEach(function(d,i){
    var c=D.traces[d][cond],line={color:colour(d,i),width:d==='tuned'?3:1.5};
    nonFinite+=bad(c[ch]);
    tr.push({type:'scatter',mode:'lines',x:D.t,y:c[ch],name:d,legendgroup:d,line:line,xaxis:'x',yaxis:'y'});
    if(D.command){nonFinite+=bad(c[D.command]);
      tr.push({type:'scatter',mode:'lines',x:D.t,y:c[D.command],name:d,legendgroup:d,showlegend:false,line:line,
               xaxis:'x',yaxis:'y2'});}
  });
  if(D.condition){var w=D.traces[D.designs[0]][cond][D.condition];nonFinite+=bad(w);
    tr.push({type:'scatter',mode:'lines',x:D.t,y:w,name:D.condition,line:{color:'#777777',width:1.5},xaxis:'x',
             yaxis:'y'+rows});}
  var layout={height:rows===1?420:620,margin:{l:70,r:20,t:30,b:50},legend:{orientation:'h',y:1.08},
    xaxis:{title:{text:D.time_label},anchor:rows===1?'y':'y'+rows,exponentformat:'none'},
    yaxis:{title:{text:D.labels[ch]},domain:rows===1?[0,1]:h[0],exponentformat:'none'},
    shapes:[{type:'line',xref:'x',yref:'paper',x0:D.after_s,x1:D.after_s,y0:0,y1:1,
             line:{color:'#999999',width:1,dash:'dot'}}]};
  if(D.command)layout.yaxis2={title:{text:D.labels[D.command]},domain:h[1],anchor:'x',exponentformat:'none'};
  if(D.condition)layout['yaxis'+rows]={title:{text:D.labels[D.condition]},domain:h[rows-1],anchor:'x',
                                         exponentformat:'none'};
  var note=document.getElementById('designs-note');
  note.textContent=nonFinite?nonFinite+' samples not finite: not drawn (gaps in the lines)':'';
  Plotly.react(el,tr,layout,{displaylogo:false,responsive:true}).then(function(){
    el.setAttribute('data-drawn','1');el.setAttribute('data-traces',String(tr.length));
    el.setAttribute('data-condition',cond);el.setAttribute('data-channel',ch);
    el.setAttribute('data-non-finite',String(nonFinite));
    if(window.tuneFiguresCounted)window.tuneFiguresCounted();});
}
sel.addEventListener('change',draw);if(chSel)chSel.addEventListener('change',draw);draw();
})();
"""


def _e(x) -> str:
    return html.escape(str(x))


def has_designs(out: Path, manifest: dict) -> bool:
    return all(f in manifest.get("files", {}) and (Path(out) / f).is_file()
               for f in ("steady.csv", "steady.json", TRACES))


def _num(x) -> str:
    return f"{x:.4g}" if np.isfinite(x) else "not finite"


def _column(table: pd.DataFrame, measure: str, stat: str) -> str:
    """The table's column of a measure (its name carries the channel's unit: overshoot_deg_mean)."""
    name = "settling_time_s" if measure == "settling_time" else next(
        c[: -len(stat) - 1] for c in table.columns if c.startswith(measure + "_") and c.endswith("_" + stat))
    return f"{name}_{stat}"


def design_table(table: pd.DataFrame, record: dict, loss_unit: str) -> str:
    """The design table (HTML), one <tr data-design=...> per design."""
    unit, n = record.get("unit", ""), int(record.get("n", 0))
    units = {"overshoot": unit, "settling_time": "s", "residual_swing": unit}
    head1 = (f"<tr><th rowspan='2'>design</th><th rowspan='2'>loss ({_e(record.get('robust', 'mean'))})"
             f"{' [' + _e(loss_unit) + ']' if loss_unit else ''}</th>" +
             "".join(f"<th colspan='2'>{_e(label)} [{_e(units[m])}]</th>" for m, label in MEASURES) + "</tr>")
    head2 = "<tr>" + "<th>mean</th><th>worst</th>" * len(MEASURES) + "</tr>"
    rows = []
    for _, r in table.iterrows():
        cells = [f"<td style='text-align:left'>{_e(r['design'])}</td>", f"<td>{_num(float(r['loss']))}</td>"]
        for m, _ in MEASURES:
            if m == "settling_time" and int(r.get("unsettled", 0)) > 0:
                cells.append(f"<td colspan='2' class='never'>never settles in {int(r['unsettled'])} of {n} "
                             f"conditions</td>")
                continue
            cells += [f"<td>{_num(float(r[_column(table, m, s)]))}</td>" for s in ("mean", "worst")]
        rows.append(f"<tr data-design='{_e(r['design'])}'>" + "".join(cells) + "</tr>")
    return f"<table id='designs'><thead>{head1}{head2}</thead><tbody>{''.join(rows)}</tbody></table>"


def _series(values: np.ndarray) -> tuple[list, int]:
    """(a JSON list with None for every non-finite value, how many there were)."""
    v = np.asarray(values, float)
    ok = np.isfinite(v)
    return [float(f"{x:.{DIGITS}g}") if f else None for x, f in zip(v, ok)], int((~ok).sum())


def _condition_text(values: dict, units: dict) -> str:
    def one(k, v):
        u = units.get(k, "")
        return f"{k} = {v:.3g}{' ' + u if u and u != '-' else ''}"

    return ", ".join(one(k, v) for k, v in values.items())


def figure_data(traces: pd.DataFrame, record: dict, channels: list[str], time: str, labels: dict) -> dict:
    """The figure's data: per design and condition (the batch mean included) the time series of the channels,
    of the design's command and of the condition's trace (where the model names them)."""
    command, condition = record.get("command_trace"), record.get("condition_trace")
    names = [c for c in dict.fromkeys((*channels, command, condition)) if c and c in traces.columns]
    designs = list(dict.fromkeys(traces["design"]))
    out = {d: {} for d in designs}
    t = None
    non_finite = 0
    for d in designs:
        g = traces[traces["design"] == d]
        series = {cond: {c: gc.sort_values("sample")[c].to_numpy(float) for c in (time, *names)}
                  for cond, gc in g.groupby("condition", sort=True)}
        batch = [v for cond, v in series.items() if cond != "nominal"]
        # the batch mean; a condition that is not finite at a sample makes the mean not finite there
        series[MEAN] = {c: np.mean([v[c] for v in batch], axis=0) for c in (time, *names)}
        for cond, v in series.items():
            if t is None:
                t = _series(v[time])[0]
            out[d][cond] = {}
            for c in names:
                out[d][cond][c], bad = _series(v[c])
                non_finite += bad
    return {"t": t, "designs": designs, "traces": out, "channels": [c for c in channels if c in traces.columns],
            "command": command if command in names else None,
            "condition": condition if condition in names else None,
            "after_s": float(record.get("steady_after_s", 0.0)), "labels": labels,
            "time_label": labels.get(time, time), "non_finite": non_finite}


def _label(name: str, unit: str) -> str:
    return f"{name} [{unit}]" if unit and unit != "-" else name


def holdout_table(table: pd.DataFrame, record: dict) -> str:
    """The held-out tables (HTML), one per batch (as drawn; with the `without` parameters at 0): per design
    the residual swing and overshoot (mean, worst), their ratios to the reference design's, and the limit
    measures the model gives (the tether's reference speed peak and PID P-term peak against its force
    limit); one <tr data-holdout=... data-design=...> per row."""
    unit, ref = record.get("unit", ""), record.get("holdout", {}).get("reference")
    res = [c for c in table.columns if c.startswith("residual_swing_") and not c.endswith("_ratio")]
    over = [c for c in table.columns if c.startswith("overshoot_")]
    limits = [c for c in ("ref_speed_peak_m_per_s", "pid_p_force_peak_n", "pid_force_max_n_limit") if c in table]
    labels = {"ref_speed_peak_m_per_s": "reference speed peak [m/s]", "pid_p_force_peak_n": "PID P-term peak [N]",
              "pid_force_max_n_limit": "PID force limit [N]"}
    parts = []
    for batch, g in table.groupby("batch", sort=False):
        head = ("<tr><th>design</th>" + "".join(f"<th>residual swing {s} [{_e(unit)}]</th>" for s in ("mean", "worst"))
                + "".join(f"<th>/ {_e(ref)} ({s})</th>" for s in ("mean", "worst"))
                + "".join(f"<th>overshoot {s} [{_e(unit)}]</th>" for s in ("mean", "worst"))
                + "".join(f"<th>{_e(labels[c])}</th>" for c in limits) + "</tr>")
        rows = []
        for _, r in g.iterrows():
            cells = [f"<td style='text-align:left'>{_e(r['design'])}</td>"]
            cells += [f"<td>{_num(float(r[c]))}</td>" for c in sorted(res, key=lambda c: not c.endswith('mean'))]
            cells += [f"<td>{_num(float(r[f'residual_swing_{s}_ratio']))}x</td>" for s in ("mean", "worst")]
            cells += [f"<td>{_num(float(r[c]))}</td>" for c in sorted(over, key=lambda c: not c.endswith('mean'))]
            cells += [f"<td>{_num(float(r[c]))}</td>" for c in limits]
            rows.append(f"<tr data-holdout='{_e(batch)}' data-design='{_e(r['design'])}'>" + "".join(cells) + "</tr>")
        parts.append(f"<h3>{_e(batch)}</h3><table class='holdout'><thead>{head}</thead><tbody>{''.join(rows)}"
                     f"</tbody></table>")
    return "".join(parts)


def design_section(out: Path, manifest: dict, loss_unit: str = "") -> tuple[str, str]:
    """(the section's HTML, its data and drawing scripts; plotly.js comes before them on the page)."""
    out = Path(out)
    table = pd.read_csv(out / "steady.csv")
    record = from_json_safe(json.loads((out / "steady.json").read_text()))
    traces = pd.read_parquet(out / TRACES)
    t = manifest["tune"]
    units = {**t.get("units", {}), **record.get("trace_units", {})}
    batch_units = record.get("batch_units", {})
    channels = list(t["channels"])
    time = record["time"]
    labels = {c: _label(c, units.get(c, "")) for c in
              (*channels, time, *(record.get(k) for k in ("command_trace", "condition_trace") if record.get(k)))}
    data = figure_data(traces, record, channels, time, labels)
    batch_text = "; ".join(f"{_label(k, batch_units.get(k, ''))} in [{lo:g}, {hi:g}]"
                           for k, (lo, hi) in record.get("batch", {}).items())
    options = [(MEAN, f"batch mean ({record.get('n')} conditions)"),
               ("nominal", "nominal: " + _condition_text(record.get("nominal", {}), batch_units))]
    options += [(k, f"{k}: {_condition_text(v, batch_units)}") for k, v in (record.get("conditions") or {}).items()]
    options = [(k, v) for k, v in options if k in data["traces"][data["designs"][0]]]
    chooser = "<label>condition <select id='designs-condition'>" + "".join(
        f"<option value='{_e(k)}'>{_e(v)}</option>" for k, v in options) + "</select></label>"
    if len(data["channels"]) > 1:
        chooser += " <label>channel <select id='designs-channel'>" + "".join(
            f"<option value='{_e(c)}'>{_e(c)}</option>" for c in data["channels"]) + "</select></label>"
    band = record.get("settle_band")
    html_ = [
        "<h2>Designs over the batch of conditions</h2>",
        f"<p id='designs-about'>Each design run over the {record.get('n')} conditions of the objective's batch "
        f"({_e(batch_text)}; seed {_e(record.get('seed'))}). Measures of "
        f"{_e(record.get('channel', channels[0]))} after steady_after_s = {record.get('steady_after_s'):g} s, "
        f"from its steady value (the mean of its last 20 % of samples): overshoot = largest deviation, residual "
        f"swing = RMS deviation; settling time = the time (from t = 0) from which it stays within {band:g} "
        f"{_e(record.get('unit', ''))} of it. Mean and worst over the batch; the figure below shows one condition "
        f"or the batch's mean, the dotted line at steady_after_s.</p>" if band is not None else "",
        design_table(table, record, loss_unit),
        f"<div class='figctl'>{chooser}</div>",
        "<div id='designs-figure' data-plot='designs' style='width:100%;min-height:420px'></div>",
        "<div id='designs-note' class='muted'></div>",
    ]
    held = record.get("holdout")
    if held and (out / "holdout.csv").is_file():
        ranges = "; ".join(f"{_label(k, batch_units.get(k, ''))} in [{lo:g}, {hi:g}]"
                           for k, (lo, hi) in held.get("ranges", {}).items())
        html_ += [
            "<h2>Held-out conditions</h2>",
            f"<p id='holdout-about'>Every design over {held.get('n')} conditions not tuned on ({_e(ranges)}; seed "
            f"{_e(held.get('seed'))})" + (f", as drawn and again with {_e(', '.join(held['without']))} at 0"
                                          if held.get("without") else "") +
            f"; the ratios are each design's residual swing over {_e(held.get('reference'))}'s.</p>",
            holdout_table(pd.read_csv(out / "holdout.csv"), record)]
    scripts = [f"<script type='application/json' id='designs-data'>{script_json(data)}</script>",
               f"<script>{DESIGNS_JS}</script>"]
    return "\n".join(h for h in html_ if h), "\n".join(scripts)
