"""Non-finite values are data: inf, -inf and NaN in a metric never break the report page, `sweep show`,
`sweep compare` or the parquet tables; every figure kind draws the finite points and counts the rest
(with what the model says they mean), and its colour scale is computed from the finite values only."""
from __future__ import annotations

import json
from html import escape as html_escape
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from browser import attributes, body_attributes, chromium, render_dom
from fake_store import FakeStore
from sweep.report.page import build_html
from sweep.store.folder import Store

MEANS = {"inf": "stable up to the search limit"}
MANIFEST = {"study": {"name": "nonfinite"}, "model": "synthetic", "n_rows": 0,
            "columns": {"params": [{"name": n, "unit": u} for n, u in (("a_m", "m"), ("b_s", "s"), ("c", "-"))],
                        "metrics": [{"name": "depth_mm", "unit": "mm", "non_finite": MEANS, "better": "larger"},
                                    {"name": "other_mm", "unit": "mm"},
                                    {"name": "stable", "unit": "-", "dtype": "bool"}],
                        "status": {"0": "ok", "1": "unreachable"}}}


def grid_table() -> pd.DataFrame:
    """A full 5 x 4 x 2 grid; depth_mm holds 3 inf, 2 -inf and 1 NaN (one cell holds only inf)."""
    a, b, c = np.meshgrid(np.arange(5.0), [0.5, 1.0, 2.0, 4.0], [0.0, 1.0], indexing="ij")
    df = pd.DataFrame({"a_m": a.ravel(), "b_s": b.ravel(), "c": c.ravel()})
    rng = np.random.default_rng(0)
    y = np.exp(rng.random(len(df)) * 8)  # over three decades: a log colour scale
    y[[0, 1, 7]] = np.inf   # rows 0 and 1: the cell (a 0, b 0.5) of both c values holds only inf
    y[[3, 9]] = -np.inf
    y[11] = np.nan
    df["depth_mm"] = y
    df["other_mm"] = rng.normal(size=len(df))
    df["stable"] = df["depth_mm"] > 20
    df["status"] = np.where(np.arange(len(df)) == 5, "unreachable", "ok")
    df["config_id"] = [str(i) for i in range(len(df))]
    return df


def page_of(tmp_path, df, manifest=MANIFEST) -> str:
    store = Store(tmp_path)
    store.manifest = manifest
    return build_html(store, df)


def test_the_page_carries_non_finite_values_inside_typed_arrays_not_json(tmp_path):
    df = grid_table()
    page = page_of(tmp_path, df)
    text = re.search(r"<script type='application/json' id='view-data-0'>(.*?)</script>", page, re.S).group(1)
    data = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in the page's JSON"))
    col = next(c for c in data["columns"] if c["name"] == "depth_mm")
    import base64

    back = np.frombuffer(base64.b64decode(col["data"]["bdata"]), dtype=np.float32)
    np.testing.assert_array_equal(back, df["depth_mm"].to_numpy(np.float32))  # inf, -inf, NaN as they are
    assert col["non_finite"] == {"inf": 3, "-inf": 2, "NaN": 1} and col["means"] == MEANS
    # the first screen counts them, with their meaning, and ranks only finite values
    assert "3 inf (stable up to the search limit), 2 -inf, 1 NaN" in page
    # an inf (stable up to the search limit) is the best of a larger-is-better metric; NaN is not ranked
    best = re.search(r"<table id='best'>(.*?)</table>", page, re.S).group(1)
    assert [r.split("</td>")[0].rsplit(">", 1)[1] for r in best.split("<tr>")[2:]][:3] == ["inf"] * 3, best
    assert "NaN" not in best and "-inf" not in best.split("</tr>")[3]


FRAGMENTS = {  # (kind, the trace types drawn, colour)
    "kind=heatmap&metric=depth_mm&x=a_m&y=b_s&facet=c": ("heatmap", {"heatmap", "scatter"}, "continuous"),
    "kind=heatmap&metric=stable&x=a_m&y=b_s&facet=": ("heatmap", {"heatmap"}, "categorical"),
    "kind=heatmap&metric=status&x=a_m&y=b_s&facet=": ("heatmap", {"heatmap"}, "categorical"),
    "kind=lines&metric=depth_mm&x=a_m&group=b_s": ("lines", {"scatter"}, "sequential"),
    "kind=lines&metric=stable&x=a_m&group=b_s": ("lines", {"heatmap"}, "categorical"),
    "kind=scatter&metric=depth_mm&x=a_m&y=b_s": ("scatter", {"scatter"}, "continuous"),
    "kind=pareto&metric=depth_mm&metric2=other_mm&colour=stable": ("pareto", {"scatter"}, "categorical"),
    "kind=parallel&metric=depth_mm&colour=depth_mm": ("parallel", {"scatter"}, "continuous"),
}


def views_page(tmp_path, df) -> Path:
    """One page with a view per entry of FRAGMENTS (the page's own pieces, one browser load for all)."""
    from sweep.report.page import page, view_html
    from sweep.report.data import dataset

    swept = ["a_m", "b_s", "c"]
    base = {"kind": None, "metric": None, "x": None, "y": None, "group": None, "facet": None, "colour": None,
            "metric2": None}
    els, scripts = [], []
    for k, fragment in enumerate(FRAGMENTS):
        state = {**base, **{key: (v or None) for key, v in (p.split("=") for p in fragment.split("&"))}}
        el, script = view_html(f"view-data-{k}", dataset(df, MANIFEST, swept, state))
        els.append(el)
        scripts.append(script)
    f = tmp_path / "views.html"
    f.write_text(page("views", els, scripts))
    return f


@pytest.mark.skipif(chromium() is None, reason="no Chromium on this machine (Debian: apt-get install chromium)")
def test_every_figure_kind_draws_the_finite_points_and_counts_the_rest(tmp_path):
    df = grid_table()
    dom = render_dom(views_page(tmp_path, df), tmp_path / "profile", size="1400,6000")
    assert body_attributes(dom)["data-figures-rendered"] == f"{len(FRAGMENTS)}/{len(FRAGMENTS)}"
    views = attributes(dom)
    assert len(views) == len(FRAGMENTS)
    notes = re.findall(r'<div class="note">(.*?)</div>', dom)
    for fragment, view, note in zip(FRAGMENTS, views, notes):
        kind, traces, colour = FRAGMENTS[fragment]
        assert view["data-kind"] == kind and set(view["data-traces"].split(",")) == traces, (fragment, view)
        assert view["data-colour"] == colour, fragment
        metric = dict(p.split("=") for p in fragment.split("&"))["metric"]
        if metric == "depth_mm" and kind != "pareto":
            assert view["data-non-finite"] == {"inf": 3, "-inf": 2, "NaN": 1}, fragment
            assert "3 inf (stable up to the search limit)" in note, (fragment, note)
        if kind in ("heatmap", "lines") and metric == "depth_mm":  # and row 5 (unreachable): no result
            assert view["data-drawn"] == len(df) - 6 - 1 and view["data-not-ok"] == 1, fragment
        if kind == "heatmap" and metric == "depth_mm":  # the colour range: finite cell means of ok rows only
            y = df["depth_mm"].where(np.isfinite(df["depth_mm"]) & (df["status"] == "ok"))
            means = y.groupby([df["a_m"], df["b_s"], df["c"]]).mean().dropna()
            np.testing.assert_allclose(view["data-zrange"], [means.min(), means.max()], rtol=1e-5)
        if kind == "pareto":  # rows with a non-finite coordinate are counted, not drawn
            assert view["data-drawn"] == len(df) - 6 - 1 and "Not drawn (no finite position): 6 rows" in note
            assert "Left out (status not ok, no result): 1 row (unreachable 1)" in note, note
    assert "inf: stable up to the search limit (no finite value in the cell)" in dom  # the all-inf cell marked


def run_manifest(n: int) -> dict:
    return {**MANIFEST, "n_rows": n, "chunks": {"c0": {"state": "done", "rows": n}}, "device": {},
            "study": {"name": "nonfinite", "path": "s.toml", "sha256": "0" * 64}, "finished_at": "now",
            "config_id_scheme": 1}


def test_show_and_compare_count_and_explain_non_finite_values(monkeypatch):
    import sweep.report.summary
    from sweep.report.summary import compare, show

    a = grid_table()
    b = a.copy()
    b.loc[0, "depth_mm"] = 5.0        # inf -> finite: a difference of a non-finite value
    b.loc[12, "depth_mm"] += 1.0      # finite -> finite
    runs = {"a": FakeStore(a, run_manifest(len(a))), "b": FakeStore(b, run_manifest(len(b)))}
    monkeypatch.setattr(sweep.report.summary, "open_run", lambda out: runs[str(out)])
    text = show("a")
    assert "depth_mm: 3 inf (stable up to the search limit), 2 -inf, 1 NaN" in text
    top = show("a", sort="-depth_mm", top=3)
    # inf is the largest value (stable up to the search limit): ranked first; NaN alone is not ranked
    assert "not ranked: 1 NaN" in top, top
    assert [line.split()[3] for line in top.split("not ranked: 1 NaN:\n")[1].splitlines()[1:]] == ["inf"] * 3, top
    cmp = compare("a", "b")
    row = next(line for line in cmp.splitlines() if line.strip().startswith("depth_mm"))
    # the same inf, -inf or NaN in both runs is no difference: 2 rows differ, one of them non-finite
    assert row.split()[-2:] == ["2", "1"], cmp


def test_compare_takes_its_differences_over_the_rows_ok_in_both_runs(monkeypatch, tmp_path):
    """A row that diverged in b holds no result: its value (1e6 here) enters no difference; the rows left
    out are counted by their pair of statuses, in the text and on the page."""
    import sweep.report.summary
    from sweep.report.compare_page import build_compare_html
    from sweep.report.summary import compare, pair

    a = grid_table()
    b = a.copy()
    b.loc[20, ["status", "other_mm"]] = ["diverged", 1e6]
    b.loc[12, "other_mm"] += 0.5
    runs = {"a": FakeStore(a, run_manifest(len(a))), "b": FakeStore(b, run_manifest(len(b)))}
    monkeypatch.setattr(sweep.report.summary, "open_run", lambda out: runs[str(out)])
    cmp = compare("a", "b")
    said = ("differences over the 38 shared rows ok in both runs; 2 shared rows not ok in a or b left out "
            "(ok -> diverged 1, unreachable -> unreachable 1)")
    assert said in cmp, cmp
    row = next(line for line in cmp.splitlines() if line.strip().startswith("other_mm"))
    assert "1e+06" not in row and row.split()[2] == "0.5", cmp
    html = build_compare_html(pair(Path("a"), Path("b")))
    assert html_escape(said) in html and "over the shared rows ok in both runs" in html


def test_parquet_tables_keep_non_finite_values(tmp_path):
    """The engine's part writer (sweep/store.py) and a plain parquet reader see the same inf, -inf, NaN."""
    import io

    from sweep.store.parts import atomic_write_parquet, parquet_bytes

    df = grid_table()
    back = pd.read_parquet(io.BytesIO(parquet_bytes(df)))
    np.testing.assert_array_equal(back["depth_mm"].to_numpy(), df["depth_mm"].to_numpy())
    atomic_write_parquet(tmp_path / "part.parquet", df)
    np.testing.assert_array_equal(pd.read_parquet(tmp_path / "part.parquet")["depth_mm"].to_numpy(),
                                  df["depth_mm"].to_numpy())


def test_compare_report_is_one_page_with_both_runs_and_the_differences(monkeypatch, tmp_path, capsys):
    import sweep.report.summary
    from sweep.cli import main

    a = grid_table()
    b = a.copy()
    b["depth_mm"] = b["depth_mm"] * 1.5
    b.loc[0, "depth_mm"] = 5.0
    runs = {"ra": FakeStore(a, run_manifest(len(a))), "rb": FakeStore(b, run_manifest(len(b)))}
    monkeypatch.setattr(sweep.report.summary, "open_run", lambda out: runs[Path(out).name])
    page = tmp_path / "cmp.html"
    assert main(["compare", str(tmp_path / "ra"), str(tmp_path / "rb"), "--report", str(page)]) == 0
    out = capsys.readouterr().out
    assert out.strip().endswith(str(page)) and page.is_file()
    text = page.read_text()
    assert text.count("<section class='view'") == 2 and "<table id='differences'>" in text
    if chromium() is None:
        return
    dom = render_dom(page, tmp_path / "profile")
    assert body_attributes(dom)["data-figures-rendered"] == "2/2"
    both, diff = attributes(dom)
    # both runs on shared axes: the run is a facet of one heat map (one colour scale)
    assert both["data-kind"] == "heatmap" and both["data-traces"].count("heatmap") == 2, both
    assert diff["data-kind"] == "heatmap" and diff["data-metric"] == "depth_mm (b - a)", diff
    # b - a: finite where both are finite (inf - inf is NaN, inf -> 5 is -inf)
    assert diff["data-non-finite"] == {"NaN": 5, "-inf": 1}, diff
