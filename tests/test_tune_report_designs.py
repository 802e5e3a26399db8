"""The steady objective's section of the tune report (sweep/tune/report_designs.py) from a tune output's
files, written here by the engine's own writers (designs.traces_table, steady.design_metrics / design_row)
from synthetic traces of five designs over a batch of 3 conditions: a design that never settles in one
condition and a sample that is not finite. No model is compiled; the page is drawn in headless Chromium."""
import json
import re

import numpy as np
import pandas as pd
import pytest

from browser import attributes, chromium, render_dom, rendered

DESIGNS = ("step", "ramp", "zv", "zvd", "tuned")
N, T = 3, 200


def synthetic(k: int) -> dict:
    """[N, T] traces of design k: a decaying swing about 10 deg (zvd: never settles in condition 1, its
    pitch not finite at one sample of condition 2), the reference speed a ramp to 5 m/s, the wind -5 m/s with a gust."""
    t = np.tile(np.arange(T) * 0.05, (N, 1))
    amp = 20.0 / (k + 1) * (1 + 0.2 * np.arange(N))[:, None]
    pitch = 10.0 + amp * np.exp(-t / (1.0 + k)) * np.cos(3 * t)
    if DESIGNS[k] == "zvd":
        pitch[1] = 10.0 + 3.0 * np.cos(3 * t[1])
        pitch[1, -1] = 20.0                       # outside the band at the last sample: never settles
        pitch[2, 150] = np.nan
    ref = np.minimum(5.0, t * (k + 1))
    wind = -5.0 - 1.0 * np.where((t > 2) & (t < 4), 0.5 * (1 - np.cos(np.pi * (t - 2))), 0.0)
    return {"t_s": t, "pitch_deg": pitch, "flight_ref_m_s": ref, "wind_m_s": wind}


@pytest.fixture
def steady_output(tmp_path):
    from sweep.tune.designs import TRACES, condition_label, traces_table
    from sweep.tune.steady import SETTLE_BAND, design_metrics, design_row

    batch = {d: synthetic(k) for k, d in enumerate(DESIGNS)}
    nominal = {d: {c: v[0] for c, v in tr.items()} for d, tr in batch.items()}
    rows = [design_row(d, design_metrics(tr, ["pitch_deg"], "t_s", 4.0, 0.2), "mean", "deg")
            for d, tr in batch.items()]
    pd.DataFrame(rows).to_csv(tmp_path / "steady.csv", index=False)
    traces_table(batch, nominal, ["t_s", "pitch_deg", "flight_ref_m_s", "wind_m_s"]).to_parquet(tmp_path / TRACES)
    winds = [-6.5, -5.0, -3.5]
    record = {"n": N, "seed": 0, "time": "t_s", "command_trace": "flight_ref_m_s", "condition_trace": "wind_m_s",
              "trace_units": {"t_s": "s", "pitch_deg": "deg", "flight_ref_m_s": "m/s", "wind_m_s": "m/s"},
              "robust": "mean", "steady_after_s": 4.0, "channel": "pitch_deg", "unit": "deg",
              "settle_band": SETTLE_BAND, "batch": {"wind_speed": [-7.0, -3.0], "gust_amplitude_m_per_s": [-2.0, 0.0]},
              "batch_units": {"wind_speed": "m/s", "gust_amplitude_m_per_s": "m/s"},
              "nominal": {"wind_speed": -5.0, "gust_amplitude_m_per_s": -1.0},
              "conditions": {condition_label(i): {"wind_speed": w, "gust_amplitude_m_per_s": -1.0}
                             for i, w in enumerate(winds)}}
    (tmp_path / "steady.json").write_text(json.dumps(record))
    manifest = {"files": {f: {} for f in ("steady.csv", "steady.json", TRACES)},
                "tune": {"channels": ["pitch_deg"], "units": {"pitch_deg": "deg", "t_s": "s"}}}
    return tmp_path, manifest, rows


def test_the_design_table_has_every_design_with_units_and_says_never_for_nan(steady_output):
    from sweep.tune.report_designs import design_section

    out, manifest, rows = steady_output
    html, scripts = design_section(out, manifest, "deg²")
    assert re.findall(r"<tr data-design='([^']+)'>", html) == list(DESIGNS)
    for head in ("loss (mean) [deg²]", "overshoot [deg]", "settling time [s]", "residual swing [deg]"):
        assert head in html
    zvd = re.search(r"<tr data-design='zvd'>(.*?)</tr>", html).group(1)
    assert "never settles in 1 of 3 conditions" in zvd and "nan" not in zvd.lower()
    assert zvd.count("<td>not finite</td>") == 5     # the loss, the overshoot and residual swing (mean, worst)
    step = re.findall(r"<td>([^<]*)</td>", re.search(r"<tr data-design='step'>(.*?)</tr>", html).group(1))
    r = rows[0]
    assert [float(x) for x in step] == pytest.approx(
        [r["loss"], r["overshoot_deg_mean"], r["overshoot_deg_worst"], r["settling_time_s_mean"],
         r["settling_time_s_worst"], r["residual_swing_deg_mean"], r["residual_swing_deg_worst"]], rel=1e-3)
    data = re.search(r"<script type='application/json' id='designs-data'>(.*?)</script>", scripts, re.S).group(1)

    def no_constant(name):
        raise AssertionError(f"{name} in the figure's JSON")

    d = json.loads(data, parse_constant=no_constant)
    assert d["designs"] == list(DESIGNS) and set(d["traces"]["zvd"]) == {"mean", "nominal", "c000", "c001", "c002"}
    assert d["traces"]["zvd"]["c002"]["pitch_deg"][150] is None and d["non_finite"] == 2   # c002 and the mean
    mean = np.mean([synthetic(0)["pitch_deg"][i] for i in range(N)], axis=0)
    np.testing.assert_allclose(d["traces"]["step"]["mean"]["pitch_deg"], mean, rtol=1e-5)
    assert "wind_speed [m/s] in [-7, -3]" in html and "c001: wind_speed = -5 m/s" in html


@pytest.mark.skipif(chromium() is None, reason="no Chromium on this machine (Debian: apt-get install chromium)")
def test_the_design_figure_draws_every_design_with_its_speed_profile_and_the_wind(steady_output, tmp_path):
    from sweep.report.page import plotly_js
    from sweep.tune.report import CSS, DRAW_JS
    from sweep.tune.report_designs import design_section

    out, manifest, _ = steady_output
    html, scripts = design_section(out, manifest, "deg²")
    page = out / "page.html"
    page.write_text(f"<!doctype html><html><head><meta charset='utf-8'><style>{CSS}</style><script>{DRAW_JS}"
                    f"</script></head><body>{html}<script>{plotly_js()}</script>{scripts}</body></html>")
    dom = render_dom(page, tmp_path / "profile", size="1400,1400")
    assert rendered(dom) == (1, 1)
    (fig,) = attributes(dom, "data-plot")
    # per design its pitch and its reference speed, and the condition's wind
    assert fig["data-drawn"] == 1 and fig["data-traces"] == 2 * len(DESIGNS) + 1
    assert fig["data-condition"] == "mean" and fig["data-non-finite"] == 1     # zvd's mean at sample 150
    assert len(re.findall(r'class="scatterlayer', dom)) >= 1 and "1 samples not finite" in dom
    assert re.findall(r'<tr data-design="([^"]+)">', dom) == list(DESIGNS)
