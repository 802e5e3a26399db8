"""The report as a person reads it: the view it opens on fits the data (a heat map for every full 2-D grid,
facets over a third parameter, a scatter or parallel coordinates for sampled parameters), numbers are
readable (no SI prefixes, the digits that tell values apart), the provenance is a table, and in headless
Chromium the page of every shipped study (its real configuration table; the stored smoke tables, or metric
values made up per the model's declarations, CPU-free) draws its figure, keeps the toolbar off every title
and label, and holds the summary and the figure in the first 1400 x 900 screen. A screenshot per study is
written to .pytest_cache/report-screenshots/ for a person to look at."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from browser import attributes, body_attributes, chromium, overlaps, render_dom
from sweep.figstyle import distinct_labels, fmt_sig
from sweep.report.page import build_html, displayable, provenance_rows, swept_params
from sweep.report.opening_view import default_view
from sweep.store.folder import Store

ROOT = Path(__file__).resolve().parents[1]
SHOTS = ROOT / ".pytest_cache" / "report-screenshots"
GOLDEN = ROOT / "tests" / "golden"
NEEDS_CHROMIUM = pytest.mark.skipif(chromium() is None, reason="no Chromium on this machine (Debian: apt-get "
                                    "install chromium; .ci/run installs it)")


def manifest_for(params: list[tuple[str, str]], metrics: list[dict]) -> dict:
    return {"study": {"name": "t"}, "model": "synthetic", "n_rows": 0,
            "columns": {"params": [{"name": n, "unit": u} for n, u in params], "metrics": metrics}}


def view_of(df: pd.DataFrame, params, metrics=("y",)) -> dict:
    man = manifest_for(params, [{"name": m, "unit": ""} for m in metrics])
    return default_view(df, swept_params(df, man), list(metrics), [])


def grid(**axes) -> pd.DataFrame:
    mesh = np.meshgrid(*axes.values(), indexing="ij")
    return pd.DataFrame({k: m.ravel() for k, m in zip(axes, mesh)})


def test_the_view_opens_on_the_figure_for_the_data():
    p3 = [("a", "m"), ("b", "s"), ("c", "-")]
    one = pd.DataFrame({"a": np.arange(5.0), "b": 1.0, "c": 0.0, "y": np.arange(5.0)})
    assert view_of(one, p3)["kind"] == "lines"
    for shape in ((4, 7), (3, 3), (2, 2)):  # every full 2-D grid: a heat map (the oscillator's 4 x 7 included)
        df = grid(a=np.arange(float(shape[0])), b=np.arange(float(shape[1]))).assign(c=0.0, y=1.0)
        df["y"] = np.arange(len(df), dtype=float)
        v = view_of(df, p3)
        assert v["kind"] == "heatmap" and {v["x"], v["y"]} == {"a", "b"} and v["facet"] is None, shape
    g3 = grid(a=np.arange(9.0), b=np.arange(5.0), c=[0.0, 1.0, 2.0]).assign(y=lambda d: d.a * d.b + d.c)
    v = view_of(g3, p3)
    assert (v["kind"], v["x"], v["y"], v["facet"]) == ("heatmap", "a", "b", "c")
    rng = np.random.default_rng(0)
    sampled = pd.DataFrame({"a": rng.random(30), "b": rng.random(30), "c": 0.0, "y": rng.random(30)})
    assert view_of(sampled, p3)["kind"] == "scatter"
    more = sampled.assign(c=rng.random(30))
    assert view_of(more, p3)["kind"] == "parallel"
    # a full grid of two inside a sampled third: still a heat map of the pair
    inner = pd.concat([grid(a=np.arange(4.0), b=np.arange(3.0)).assign(c=rng.random(12)) for _ in range(2)])
    assert view_of(inner.assign(y=1.0).assign(y=lambda d: d.a + d.c), p3)["kind"] == "heatmap"
    # no facet over a label that only renames the y parameter (a case per method)
    alias = grid(a=np.arange(6.0), b=[0.0, 1.0]).assign(c=lambda d: d.b * 10, y=lambda d: d.a)
    assert view_of(alias, p3)["facet"] is None
    # the metric: the first headline metric that varies; a constant one is skipped
    two = one.assign(flat=1.0)
    assert view_of(two, p3, metrics=("flat", "y"))["metric"] == "y"
    # a yes/no verdict first: a varying boolean headline metric opens as stable / unstable regions
    assert view_of(two.assign(stable=two.a > 2), p3, metrics=("y", "stable"))["metric"] == "stable"


def test_numbers_are_readable():
    assert distinct_labels([0.1, 0.2, 0.25]) == ["0.1", "0.2", "0.25"]
    assert distinct_labels([0.0, 45.0, 135.0, 315.0]) == ["0", "45", "135", "315"]
    assert distinct_labels([1 / 3, 2 / 3]) == ["0.3333", "0.6667"]
    assert distinct_labels([1.00001, 1.00002]) == ["1.00001", "1.00002"]
    assert distinct_labels([0.0006, 0.0012]) == ["0.0006", "0.0012"], "no SI prefix (600μ)"
    assert fmt_sig(26.28480844300003, 3) == "26.3" and fmt_sig(2.27e6) == "2.27e6" and fmt_sig(-0.0) == "0"
    assert fmt_sig(float("inf")) == "inf" and fmt_sig(float("nan")) == "NaN"
    rows = dict(provenance_rows({"timing": {"wall_s": 26.28480844300003, "rows_new": 131072},
                                 "jax_flags": {"x64": False, "platform": "cpu"}}))
    assert rows["timing: wall_s"] == "26.3 s" and rows["timing: rows_new"] == "131,072"
    assert rows["JAX flag: x64"] == "false" and rows["JAX flag: platform"] == "cpu"


def synthetic_page(tmp_path, n_aux=3) -> tuple[str, pd.DataFrame]:
    df = grid(spindle_rpm=np.linspace(1000.0, 8000.0, 15), depth_mm=np.linspace(0.5, 5.0, 10),
              tool_angle_deg=[0.0, 90.0, 180.0])
    crit = 1 + 2 * np.abs(np.sin(df.spindle_rpm / 700)) + df.tool_angle_deg / 90
    df["critical_depth_mm"] = np.where(crit > 3.8, np.inf, crit)
    df["stable"] = df.depth_mm < df.critical_depth_mm
    for i in range(n_aux):
        df[f"shape_x{i:02d}_m"] = 0.1 * i
    df["status"] = np.where(np.arange(len(df)) % 37 == 0, "unreachable", "ok")
    df["config_id"] = [str(i) for i in range(len(df))]
    man = manifest_for([("spindle_rpm", "rev/min"), ("depth_mm", "mm"), ("tool_angle_deg", "deg")],
                       [{"name": "critical_depth_mm", "unit": "mm",
                         "non_finite": {"inf": "stable up to the search limit"}},
                        {"name": "stable", "unit": "-", "dtype": "bool"}] +
                       [{"name": f"shape_x{i:02d}_m", "unit": "m", "auxiliary": True} for i in range(n_aux)])
    man["timing"] = {"wall_s": 26.28480844300003}
    man["jax_flags"] = {"x64": False}
    store = Store(tmp_path)
    store.manifest = man
    return build_html(store, df), df


def test_the_first_screen_states_what_happened(tmp_path):
    page, df = synthetic_page(tmp_path)
    summary = re.search(r"<section id='summary'>(.*?)</section>", page, re.S).group(1)
    assert "<td class='l'>tool_angle_deg</td><td class='l'>deg</td><td>3</td><td class='l'>0, 90, 180</td>" in summary
    assert "450 rows: 437 ok, 13 not ok: unreachable 13." in summary
    head = re.search(r"<table id='headline'>(.*?)</table>", summary, re.S).group(1)
    assert "critical_depth_mm" in head and "stable" in head and "shape_x" not in head, "auxiliary: not headline"
    # over the ok rows only: the 13 unreachable rows are no results (counted where the rows are)
    ok = df[df.status == "ok"]
    n_inf, n_false = int(np.isinf(ok.critical_depth_mm).sum()), int((~ok.stable).sum())
    assert f"{n_inf} inf (stable up to the search limit)" in head and f"false {n_false}, true {len(ok) - n_false}" \
        in head, head
    assert "Over the 437 ok rows; 13 rows not ok left out (unreachable 13)." in summary
    assert "3 auxiliary metrics" in summary
    every = re.search(r"<table id='metrics'>(.*?)</table>", page, re.S).group(1)
    assert all(f"shape_x{i:02d}_m" in every for i in range(3)), "auxiliary metrics are listed"
    assert page.count("<section class='view'") == 1, "one figure, not one per metric"
    prov = re.search(r"<table id='provenance'>(.*?)</table>", page, re.S).group(1)
    assert "26.3 s" in prov and "{" not in prov, "a table, not raw JSON"


# ---- the shipped studies, CPU-free ----
def study_table(name: str):
    """(the study, its table): the stored smoke table where there is one, else the study's real
    configuration table with metric values made up per the model's declarations (seeded): booleans,
    statuses, and inf where the model says what inf means, NaN where it says what NaN means."""
    from sweep.execute.plan import prepare

    study, table, _ = prepare(ROOT / "studies" / f"{name}.toml")
    golden = GOLDEN / f"{name}.metrics.parquet"
    if golden.is_file():
        return study, pd.read_parquet(golden)
    rng = np.random.default_rng(len(name))
    df = table.copy()
    n = len(df)
    for m in study.model.metrics:
        if m.dtype == "bool":
            df[m.name] = rng.random(n) > 0.4
        elif m.dtype == "int":
            df[m.name] = rng.integers(0, 3, n)
        else:
            v = np.exp(rng.normal(0, 2, n)) * np.sign(rng.normal(0, 1, n) + 0.5)
            if m.inf_means:
                v[rng.random(n) < 0.2] = np.inf
            if m.nan_means or m.nan_ok:
                v[rng.random(n) < 0.05] = np.nan
            df[m.name] = v
    labels = list(study.model.status_codes.values())
    df["status"] = np.where(rng.random(n) < 0.85, "ok", rng.choice(labels[1:] or ["diverged"], n))
    return study, df


def study_page(name: str, tmp_path) -> tuple[Path, pd.DataFrame, dict]:
    from sweep.api import column_docs

    study, df = study_table(name)
    man = {"study": {"name": name, "path": f"studies/{name}.toml", "effective": {"description": study.description}},
           "model": study.model.name, "n_rows": len(df), "columns": column_docs(study.model)}
    store = Store(tmp_path / name)
    store.manifest = man
    page = tmp_path / f"{name}.html"
    page.write_text(build_html(store, df))
    return page, df, man


SHIPPED = sorted(p.stem for p in (ROOT / "studies").glob("*.toml") if not p.stem.startswith("tune_"))


@NEEDS_CHROMIUM
@pytest.mark.parametrize("name", SHIPPED)
def test_the_page_of_every_shipped_study(tmp_path, name):
    page, df, man = study_page(name, tmp_path)
    SHOTS.mkdir(parents=True, exist_ok=True)
    dom = render_dom(page, tmp_path / "profile", size="1400,900", shot=SHOTS / f"{name}.png")
    body = body_attributes(dom)
    swept = swept_params(df, man)
    heads = [c["name"] for c in man["columns"]["metrics"] if not c.get("auxiliary")]
    aux = [c["name"] for c in man["columns"]["metrics"] if c.get("auxiliary")]
    want = default_view(displayable(df), swept, heads, aux)
    if want["kind"] is None:  # one configuration: the summary alone, no figure
        assert not swept and body["data-figures-rendered"] == "0/0" and not attributes(dom), body
        assert body["data-first-screen"]["summary"][3] <= 900
        return
    assert body["data-figures-rendered"] == "1/1", body
    (view,) = attributes(dom)
    assert view["data-kind"] == want["kind"], (view, want)
    if want["kind"] == "heatmap":
        assert "heatmap" in view["data-traces"].split(",")
    boxes = view["data-boxes"]
    for bar in boxes["modebar"]:  # the toolbar covers no title or label
        assert not overlaps(bar, boxes["title"]), (bar, boxes["title"])
        for label in boxes["labels"]:
            assert not overlaps(bar, label), (bar, label)
    first = body["data-first-screen"]  # the summary and the figure in the first 1400 x 900 screen
    assert first["summary"][3] <= 900 and first["figure"][3] <= 900 and first["figure"][2] <= 1400, first
    assert (SHOTS / f"{name}.png").stat().st_size > 20_000


@NEEDS_CHROMIUM
def test_booleans_and_statuses_are_categorical_colours(tmp_path):
    page, df, _ = study_page("lobes_smoke", tmp_path)
    for metric in ("stable", "status"):
        (view,) = attributes(render_dom(page, tmp_path / "profile", fragment=f"kind=heatmap&metric={metric}"))
        assert view["data-colour"] == "categorical" and view["data-traces"] == "heatmap", (metric, view)
    (view,) = attributes(render_dom(page, tmp_path / "profile", fragment="kind=lines&metric=stable&group="))
    assert view["data-traces"] == "heatmap", "a boolean against one parameter: a strip, never a line"


@NEEDS_CHROMIUM
def test_a_131072_row_page_draws_its_heat_map(tmp_path):
    """The engine benchmark's size (512 x 256 oscillator grid): the page carries 4 bytes per row and
    column drawn (plus plotly.js) and draws one heat map with no per-cell hover text. The load time
    (data-load-ms: navigation start to the figure drawn) is printed, not asserted."""
    from sweep.api import column_docs
    import sweep_models.oscillator as osc

    om, ze = np.meshgrid(np.linspace(0.5, 4.0, 512), np.linspace(0.0, 2.0, 256), indexing="ij")
    df = pd.DataFrame({"omega_rad_s": om.ravel(), "zeta": ze.ravel(), "x0_m": 1.0, "n_steps": 2000})
    rng = np.random.default_rng(0)
    for m in osc.MODEL.metrics:
        df[m.name] = rng.normal(size=len(df))
    df["status"] = "ok"
    df["config_id"] = [f"{i:08x}" for i in range(len(df))]
    store = Store(tmp_path / "big")
    store.manifest = {"study": {"name": "big"}, "model": "oscillator", "n_rows": len(df),
                      "columns": column_docs(osc.MODEL)}
    page = tmp_path / "big.html"
    text = build_html(store, df)
    page.write_text(text)
    from sweep.report.page import plotly_js

    data_bytes = len(text) - len(plotly_js())
    assert data_bytes < 1.4 * 4 * len(df) * (2 + len(osc.MODEL.metrics)) + len(df) * 1.4 + 200_000
    dom = render_dom(page, tmp_path / "profile")
    body = body_attributes(dom)
    (view,) = attributes(dom)
    assert body["data-figures-rendered"] == "1/1" and view["data-kind"] == "heatmap"
    assert view["data-drawn"] == len(df) and view["data-traces"] == "heatmap"
    print(f"131,072-row page: {len(text) / 1e6:.1f} MB, loaded and drawn {body['data-load-ms']} ms after "
          f"navigation start (draw {body['data-draw-ms']} ms)")
