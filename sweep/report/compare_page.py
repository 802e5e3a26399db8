"""`sweep compare a b --report PAGE`: one self-contained page with both runs' metrics on shared axes (one
figure view over the rows of both, the run as a parameter: facets or a line per run, one colour scale)
and the per-row differences b - a over the configurations they share (a second view), beside the table
of differences per metric and the provenance of each run."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .page import _e, page, provenance_rows, swept_params, table_html, units, view_html
from .data import dataset
from .opening_view import default_view
from ..store.files import atomic_write_bytes
from .summary import Pair, difference_table, pair

RUN = "run"


def run_labels(p: Pair) -> tuple[str, str]:
    na, nb = (s.manifest["study"].get("name") for s in (p.sa, p.sb))
    la, lb = f"a: {p.a.name}", f"b: {p.b.name}"
    return (f"{la} ({na})", f"{lb} ({nb})") if na != nb else (la, lb)


def both_runs(p: Pair) -> tuple[pd.DataFrame, dict, list[str]]:
    """The rows of both runs with a `run` column; its manifest (a's columns, `run` first) and swept names."""
    la, lb = run_labels(p)
    df = pd.concat([p.da.assign(**{RUN: la}), p.db.assign(**{RUN: lb})], ignore_index=True)
    man = dict(p.sa.manifest)
    cols = dict(man.get("columns", {}))
    cols["params"] = [{"name": RUN, "unit": "", "doc": "which run"}] + list(cols.get("params", []))
    man["columns"] = cols
    swept = [RUN] + [s.name for s in swept_params(df, man) if s.name != RUN]
    return df, man, swept


def differences(p: Pair) -> tuple[pd.DataFrame, dict, list[str]]:
    """Per shared row: the swept parameters and b - a of every compared metric (named `NAME (b - a)`)."""
    sh = p.shared
    man_a = p.sa.manifest
    params = [c["name"] for c in man_a.get("columns", {}).get("params", [])] + ["case"]
    cols = {"config_id": sh["config_id"].to_numpy()}
    cols.update({n: sh[f"{n}_a"].to_numpy() for n in params if f"{n}_a" in sh})
    u = units(man_a)
    metrics = []
    with np.errstate(all="ignore"):
        for n in p.names:
            d = f"{n} (b - a)"
            cols[d] = sh[f"{n}_b"].to_numpy(float) - sh[f"{n}_a"].to_numpy(float)
            metrics.append({"name": d, "unit": u.get(n, ""), "doc": f"{n} of run b minus run a"})
    sa, sb = sh["status_a"].astype(str), sh["status_b"].astype(str)
    cols["status"] = np.where(sa == sb, sa, sa + " -> " + sb)
    base = pd.DataFrame(cols)
    man = {"columns": {"params": man_a.get("columns", {}).get("params", []), "metrics": metrics,
                       "status": {}}}
    swept = [s.name for s in swept_params(base, man)]
    return base, man, swept


def compare_view(df: pd.DataFrame, man: dict, swept: list[str], by_run: bool) -> dict:
    from .data import columns_of

    cols = columns_of(df, man, swept)
    heads = [c.name for c in cols if c.role == "metric" and not c.auxiliary]
    aux = [c.name for c in cols if c.role == "metric" and c.auxiliary]
    sw = [s for s in swept_params(df, man) if s.name in swept]
    sw.sort(key=lambda s: swept.index(s.name))
    if by_run:
        others = [s for s in sw if s.name != RUN]
        view = default_view(df, others, heads, aux)
        if view["kind"] == "heatmap":
            view["facet"] = RUN
        elif view["kind"] == "lines":
            view["group"] = RUN
        elif view["kind"] is None:
            view.update(kind="lines", x=RUN)
    else:
        view = default_view(df, sw, heads, aux)
    return dataset(df, man, swept, view)


def build_compare_html(p: Pair) -> str:
    both, man_b, swept_b = both_runs(p)
    el1, s1 = view_html("view-data-0", compare_view(both, man_b, swept_b, True))
    la, lb = run_labels(p)
    summary = [f"<h1>compare {_e(p.a.name)} and {_e(p.b.name)} <span class='muted'>"
               f"({_e(p.sa.manifest.get('model'))})</span></h1>",
               "".join(f"<p>{_e(line)}</p>" for line in p.header())]
    body, scripts = [], [s1]
    if len(p.shared):
        summary.append(f"<p>status differs in {p.status_differs():,} shared rows</p>")
        summary += [f"<p>{_e(p.ok_line())}</p>" if p.ok_line() else "",
                    "<h3>Differences b - a over the shared rows ok in both runs</h3>",
                    table_html(difference_table(p.ok_shared(), p.names, units(p.sa.manifest)), "differences",
                               ("metric", "unit"))]
    body.append(f"<div class='top'><section id='summary'>{''.join(summary)}</section>{el1}</div>")
    if len(p.shared) and p.names:
        diff, man_d, swept_d = differences(p)
        el2, s2 = view_html("view-data-1", compare_view(diff, man_d, swept_d, False))
        body += ["<h2>Per-row differences b - a (shared configurations)</h2>", el2]
        scripts.append(s2)
    prov_a, prov_b = dict(provenance_rows(p.sa.manifest)), dict(provenance_rows(p.sb.manifest))
    keys = list(dict.fromkeys(list(prov_a) + list(prov_b)))
    body.append("<h2>Provenance</h2>" + table_html(pd.DataFrame({"": keys, la: [prov_a.get(k, "") for k in keys],
                                                                  lb: [prov_b.get(k, "") for k in keys]}),
                                                    "provenance", ("", la, lb)))
    return page(f"compare {p.a.name} and {p.b.name} - sweep report", body, scripts)


def write_compare_report(a: Path, b: Path, path: Path, metrics: str | None = None) -> Path:
    p = pair(a, b, metrics)
    with np.errstate(all="ignore"):
        text = build_compare_html(p)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, text.encode())
    return path
