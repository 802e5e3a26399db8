"""Non-finite values are data: inf, -inf and NaN in a metric never break the report page; every figure
kind draws the finite points and counts the rest, and its scales see the finite values only."""
from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pytest

from browser import chromium, render_dom
from sweep.report import build_html
from sweep.store import Store

MANIFEST = {"study": {"name": "nonfinite"}, "model": "synthetic", "n_rows": 0,
            "columns": {"params": [{"name": n, "unit": u} for n, u in (("a_m", "m"), ("b_s", "s"), ("c", "-"))],
                        "metrics": [{"name": "depth_mm", "unit": "mm"}]}}


def tables() -> dict[str, pd.DataFrame]:
    """One table per default figure kind, its metric holding inf, -inf and NaN besides finite values."""
    rng = np.random.default_rng(0)
    a2, b2 = np.meshgrid(np.arange(4.0), np.arange(3.0))
    a12, b12 = np.meshgrid(np.arange(12.0), np.arange(10.0))
    out = {"line": pd.DataFrame({"a_m": np.arange(6.0), "b_s": 1.0, "c": 0.0}),
           "lines": pd.DataFrame({"a_m": a2.ravel(), "b_s": b2.ravel(), "c": 0.0}),
           "heatmap": pd.DataFrame({"a_m": a12.ravel(), "b_s": b12.ravel(), "c": 0.0}),
           "scatter": pd.DataFrame({"a_m": rng.random(30), "b_s": rng.random(30), "c": 0.0}),
           "parallel": pd.DataFrame({"a_m": rng.random(30), "b_s": rng.random(30), "c": rng.random(30)})}
    for df in out.values():
        y = np.exp(rng.random(len(df)) * 10)  # > 4 decades: a log colour scale where colour is used
        y[:4] = [np.inf, np.inf, -np.inf, np.nan]
        df["depth_mm"] = y
        df["status"] = "ok"
        df["config_id"] = [str(i) for i in range(len(df))]
    return out


def page_of(tmp_path, df) -> str:
    store = Store(tmp_path)
    store.manifest = MANIFEST
    return build_html(store, df)


def figure_specs(page: str) -> dict:
    text = re.search(r"<script type='application/json' id='figure-data'>(.*?)</script>", page, re.S).group(1)
    return json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in the page's JSON"))


@pytest.mark.parametrize("kind", ["line", "lines", "heatmap", "scatter", "parallel"])
def test_every_figure_kind_draws_the_finite_points_and_counts_the_rest(tmp_path, kind):
    page = page_of(tmp_path, tables()[kind])
    assert re.findall(r"data-kind='(\w+)'", page) == [kind.rstrip("s") if kind == "lines" else kind]
    (fig,) = figure_specs(page).values()
    assert "(2 inf, 1 -inf, 1 NaN not drawn)" in fig["layout"]["title"]["text"]
    if chromium() is not None:
        f = tmp_path / "page.html"
        f.write_text(page)
        assert 'data-figures-rendered="1/1"' in render_dom(f, tmp_path / "profile"), kind
