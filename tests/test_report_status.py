"""Rows whose status is not ok are no results: they enter no headline min / median / max, no best rows, no
heat-map mean or colour scale, and a categorical metric shows them as categories of their own (a chatter row
at a joint limit is not "unstable"); the status figure gives every status its own colour and the colour bar
one label per band; best rows follow the direction each metric declares (Metric.better), and an inf ranks
where it belongs and is drawn at its search limit (Metric.inf_at)."""
from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest

from browser import attributes, body_attributes, chromium, render_dom
from fake_store import FakeStore
from sweep.report.data import best_rows, dataset
from sweep.report.page import build_html, page, view_html
from sweep.store.folder import Store

MANIFEST = {"study": {"name": "status"}, "model": "synthetic", "n_rows": 0,
            "columns": {"params": [{"name": n, "unit": u} for n, u in
                                   (("speed_rpm", "rev/min"), ("depth_mm", "mm"), ("depth_max_mm", "mm"))],
                        "metrics": [{"name": "margin", "unit": "N/m", "better": "larger"},
                                    {"name": "pitch_deg", "unit": "deg", "better": "zero"},
                                    {"name": "freq_hz", "unit": "Hz", "better": "none"},
                                    {"name": "critical_mm", "unit": "mm", "better": "larger", "inf_at": "depth_max_mm",
                                     "non_finite": {"inf": "stable up to the search limit"}},
                                    {"name": "stable", "unit": "-", "dtype": "bool", "better": "none"}]}}
DIVERGED = [3, 11]        # rows whose metric values are garbage: 1e6
JOINT_LIMIT = [5, 6, 17]  # rows whose verdict the model could not give (stable False, as the chatter writes it)
INF = [0, 8, 9]           # ok rows stable up to the search limit


def table() -> pd.DataFrame:
    s, d = np.meshgrid([1000.0, 2000.0, 3000.0, 4000.0, 5000.0], [1.0, 2.0, 3.0, 4.0], indexing="ij")
    df = pd.DataFrame({"speed_rpm": s.ravel(), "depth_mm": d.ravel(), "depth_max_mm": 10.0})
    n = len(df)
    df["margin"] = np.linspace(-2.0, 2.0, n)
    df["pitch_deg"] = np.linspace(-0.34, 3.0, n)
    df.loc[7, "pitch_deg"] = 0.01
    df["freq_hz"] = np.arange(n, dtype=float)
    df["critical_mm"] = np.linspace(1.0, 5.0, n)
    df.loc[INF, "critical_mm"] = np.inf
    df["stable"] = df["margin"] > 0
    status = np.array(["ok"] * n, dtype=object)
    status[DIVERGED] = "diverged"
    status[JOINT_LIMIT] = "joint_limit"
    df["status"] = status
    for c in ("margin", "pitch_deg", "freq_hz", "critical_mm"):
        df.loc[DIVERGED, c] = 1e6
    df.loc[JOINT_LIMIT, "stable"] = False
    df["config_id"] = [str(i) for i in range(n)]
    return df


def page_of(tmp_path, df, **kw) -> str:
    store = Store(tmp_path)
    store.manifest = {**MANIFEST, "n_rows": len(df)}
    return build_html(store, df, **kw)


def test_not_ok_rows_enter_no_headline_and_are_counted_by_status(tmp_path):
    df = table()
    text = page_of(tmp_path, df)
    assert "5 rows not ok left out (joint_limit 3, diverged 2)" in text
    head = re.search(r"<table id='headline'>(.*?)</table>", text, re.S).group(1)
    assert "1e+06" not in head and "1000000" not in head, head
    ok = df[df.status == "ok"]
    row = re.search(r"<tr><td class='l'>margin</td>(.*?)</tr>", head).group(1)
    assert f">{ok.margin.max():.4g}</td>" in row, row


def test_best_rows_follow_the_declared_direction_and_rank_inf_where_it_belongs(tmp_path):
    df = table()
    ok = df[df.status == "ok"]
    cols = ["margin", "pitch_deg", "critical_mm", "status"]
    assert best_rows(df, "margin", "larger", 1, cols)["margin"].iloc[0] == ok.margin.max()
    assert best_rows(df, "pitch_deg", "zero", 1, cols)["pitch_deg"].iloc[0] == 0.01  # not -0.34
    top = best_rows(df, "critical_mm", "larger", 4, cols)["critical_mm"].tolist()
    assert top[:3] == [np.inf] * 3 and top[3] == ok.critical_mm[np.isfinite(ok.critical_mm)].max()
    text = page_of(tmp_path, df)  # the first metric with a direction: margin, larger is better
    assert "<h3>Best rows: largest margin first (larger is better; status ok, NaN not ranked)</h3>" in text
    best = re.search(r"<table id='best'>(.*?)</table>", text, re.S).group(1)
    assert f">{ok.margin.max():.4g}</td>" in best.split("</tr>")[1]
    text = page_of(tmp_path, df, sort="freq_hz")
    assert "Rows ranked: smallest freq_hz first (the model declares no better value" in text
    none = {**MANIFEST, "columns": {**MANIFEST["columns"], "metrics": [
        {**m, "better": "none"} for m in MANIFEST["columns"]["metrics"]]}}
    store = Store(tmp_path)
    store.manifest = none
    assert "id='no-best'" in build_html(store, df) and "<table id='best'>" not in build_html(store, df)


def test_show_leaves_not_ok_rows_out_and_ranks_inf_first(monkeypatch):
    import sweep.report.summary
    from sweep.report.summary import show

    df = table()
    man = {**MANIFEST, "n_rows": len(df), "chunks": {"c0": {"state": "done", "rows": len(df)}}, "device": {},
           "study": {"name": "status", "path": "s.toml", "sha256": "0" * 64}, "finished_at": "now"}
    monkeypatch.setattr(sweep.report.summary, "open_run", lambda out: FakeStore(df, man))
    text = show("x")
    assert "finite values of the 15 ok rows; 5 rows not ok left out (joint_limit 3, diverged 2)" in text
    assert "1e+06" not in text
    row = next(line.split() for line in text.splitlines() if line.strip().startswith("margin"))
    assert row[1:5] == ["N/m", "-2", f"{df[df.status == 'ok'].margin.median():.6g}", "2"] and row[5] == "larger", row
    top = show("x", sort="-critical_mm", top=4)
    table_lines = top.split("(largest first), status ok:\n")[1].splitlines()[1:]
    assert [ln.split()[2] for ln in table_lines[:3]] == ["inf"] * 3, top
    assert "ranking   critical_mm: larger is better; inf ranks beyond every finite value" in top
    assert "this list puts the worst first" in show("x", sort="margin")


VIEWS = {  # fragment -> what to check
    "kind=heatmap&metric=status&x=speed_rpm&y=depth_mm": "status",
    "kind=heatmap&metric=stable&x=speed_rpm&y=depth_mm": "stable",
    "kind=heatmap&metric=margin&x=speed_rpm&y=depth_mm": "margin",
    "kind=lines&metric=critical_mm&x=speed_rpm": "lines",
    "kind=scatter&metric=margin&x=speed_rpm&y=depth_mm": "scatter",
    "kind=parallel&metric=margin&colour=margin": "parallel",
}


def views_page(tmp_path, df):
    base = {"kind": None, "metric": None, "x": None, "y": None, "group": None, "facet": None, "colour": None,
            "metric2": None}
    els, scripts = [], []
    for k, fragment in enumerate(VIEWS):
        state = {**base, **dict(p.split("=") for p in fragment.split("&"))}
        el, script = view_html(f"view-data-{k}", dataset(df, MANIFEST, ["speed_rpm", "depth_mm"], state))
        els.append(el)
        scripts.append(script)
    f = tmp_path / "views.html"
    f.write_text(page("views", els, scripts))
    return f


@pytest.mark.skipif(chromium() is None, reason="no Chromium on this machine (Debian: apt-get install chromium)")
def test_figures_leave_not_ok_rows_out_colour_each_status_and_draw_inf_at_the_limit(tmp_path):
    df = table()
    dom = render_dom(views_page(tmp_path, df), tmp_path / "profile", size="1400,5000")
    assert body_attributes(dom)["data-figures-rendered"] == f"{len(VIEWS)}/{len(VIEWS)}"
    views = dict(zip(VIEWS.values(), attributes(dom)))
    notes = dict(zip(VIEWS.values(), re.findall(r'<div class="note">(.*?)</div>', dom)))
    # the status figure: a colour per status (ok green, diverged red, joint_limit another), one label a band
    bands = views["status"]["data-bands"]
    assert [b["label"] for b in bands] == ["ok", "diverged", "joint_limit"], bands
    assert [b["colour"] for b in bands] == ["#2ca02c", "#d62728", "#ff7f0e"]
    assert all(b["lo"] < b["tick"] < b["hi"] for b in bands) and len({b["tick"] for b in bands}) == len(bands)
    # a verdict: joint_limit rows are their own category, never "false"
    cells = views["stable"]["data-cells"]
    assert cells.get("not ok: joint_limit") == 3 and cells.get("not ok: diverged") == 2, cells
    assert cells["false"] == int(((df.status == "ok") & ~df.stable).sum()), cells
    # a number: the diverged rows' 1e6 is in no mean and no colour scale; counted under the figure
    assert views["margin"]["data-zrange"][1] < 10 and views["margin"]["data-not-ok"] == 5
    assert "Left out (status not ok, no result): 5 rows (diverged 2, joint_limit 3)" in notes["margin"]
    # inf at the search limit, marked, counted among the rows drawn
    lines = views["lines"]
    assert lines["data-inf-drawn"] == 3 and lines["data-drawn"] == 15, lines
    assert "3 of them inf (stable up to the search limit), drawn at depth_max_mm" in notes["lines"]
    assert views["scatter"]["data-not-ok"] == 5 and "Drawn grey (status not ok: no margin): 5 rows" in notes["scatter"]
    assert "Off the margin axis (status not ok, no result): 5 rows" in notes["parallel"]
