"""The shipped figures of every model, on small hand-made tables (no compile): legend entries name the
parameter and its unit, a value keeps its colour across the figures of a study, a positive field spanning
more than 1.5 decades gets a log colour scale, a figure of some of the runs says so, never a cyclic map for
discrete values; and the engine's report has the per-bucket compile and run time table."""
from __future__ import annotations

import inspect
import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.colors import LogNorm, Normalize, to_rgba

from sweep import figstyle as fs

# legend entries that name a drawn thing, not a run
CATEGORIES = {"stable", "chatter", "critical depth", "tether", "antenna", "fin", "attachment point", "attachment",
              "pitch", "roll", "yaw", "translation velocity (reference)", "translation velocity", "headwind speed",
              "air speed", "never settles (drawn at duration_s)", "Eq.12 stable, eig unstable",
              "Eq.12 unstable, eig stable"}
CATEGORY_PREFIXES = ("both stable:", "both unstable:", "Eq.12 stable, eig unstable (missed):",
                     "Eq.12 unstable, eig stable (false alarm):")
CYCLIC = {"twilight", "twilight_shifted", "hsv"}


class Drawn:
    """What each figure passed to figstyle.save showed: legend entries with their colours, titles, and the
    norm and colour map of every colour field."""

    def __init__(self):
        self.figs: dict[str, dict] = {}

    def record(self, fig, path):
        legends = [lg for ax in fig.axes for lg in ([ax.get_legend()] if ax.get_legend() else [])] + fig.legends
        entries = []
        for lg in legends:
            for text, handle in zip(lg.get_texts(), lg.legend_handles):
                colour = None
                if hasattr(handle, "get_color"):
                    colour = to_rgba(handle.get_color())
                elif hasattr(handle, "get_facecolor"):
                    colour = tuple(np.asarray(handle.get_facecolor()).reshape(-1, 4)[0])
                entries.append((text.get_text(), colour))
        fields = [(type(c.norm), c.cmap.name) for ax in fig.axes for c in ax.collections
                  if getattr(c, "get_array", lambda: None)() is not None and hasattr(c, "norm")
                  and c.get_array().ndim >= 1 and c.__class__.__name__ == "QuadMesh"]
        titles = [ax.get_title() for ax in fig.axes] + [ax.get_title(loc="left") for ax in fig.axes]
        titles += [fig._suptitle.get_text()] if fig._suptitle is not None else []
        self.figs[Path(path).name] = {"legend": entries, "fields": fields, "titles": titles}


@pytest.fixture
def drawn(monkeypatch):
    d = Drawn()
    real = fs.save

    def save(fig, path, dpi=110):
        d.record(fig, path)
        return real(fig, path, dpi=40)

    monkeypatch.setattr(fs, "save", save)
    return d


def check_legends(drawn: Drawn, units: dict) -> int:
    """Every legend entry of a run has 'name = value unit' for each name (the unit where the model declares
    one); returns the number of run entries checked."""
    n = 0
    for name, fig in drawn.figs.items():
        for text, _ in fig["legend"]:
            if text in CATEGORIES or text.startswith(CATEGORY_PREFIXES):
                continue
            n += 1
            assert "=" in text, f"{name}: legend entry {text!r} has no name = value"
            pairs = re.findall(r"(\w+) = (.*?)(?=, \w+ = |; |$)", text)
            assert pairs, f"{name}: {text!r}"
            for key, value in pairs:
                unit = units.get(key)
                if unit not in (None, "", "-"):
                    assert value.endswith(f" {unit}"), f"{name}: {text!r}: {key} without its unit {unit}"
    return n


def colour_of(drawn: Drawn, fig: str, needle: str):
    got = {c for t, c in drawn.figs[fig]["legend"] if needle in t}
    assert len(got) == 1, (fig, needle, drawn.figs[fig]["legend"])
    return got.pop()


# ---- figstyle ----
def test_colour_norm_log_above_one_and_a_half_decades():
    assert isinstance(fs.colour_norm([1.0, 10 ** 1.6]), LogNorm)
    assert type(fs.colour_norm([1.0, 10 ** 1.4])) is Normalize
    assert type(fs.colour_norm([0.0, 1.0, 1e3])) is Normalize, "not positive: linear"
    assert type(fs.colour_norm([-1.0, 1e3])) is Normalize
    n = fs.colour_norm([0.5, 1e3], 0, 2e3)
    assert isinstance(n, LogNorm) and (n.vmin, n.vmax) == (0.5, 2e3), "vmin <= 0 opens at the smallest value"


def test_value_colours_sequential_for_numbers_categorical_for_labels():
    c = fs.value_colours(pd.Series([20.0, 5.0, 1.0, 5.0]))
    lum = [0.299 * r + 0.587 * g + 0.114 * b for r, g, b, _ in (c[1.0], c[5.0], c[20.0])]
    assert lum == sorted(lum), "ordered like the values (viridis: dark to light)"
    assert fs.value_colours(pd.Series([5.0, 1.0, 20.0])) == c, "the same values, the same colours"
    cats = fs.value_colours(pd.Series(["b", "a", "b"]))
    assert list(cats) == ["b", "a"] and cats["b"] == to_rgba("tab:blue") and cats["a"] == to_rgba("tab:orange")


def test_labels_carry_names_and_units():
    units = {"damping": "N·m·s/rad", "wind_speed": "m/s", "n_links": "-", "ext_force_n": "N"}
    row = {"damping": 5.0, "wind_speed": -5.0, "n_links": 3, "ext_force_n": "[2.0, 0.0, -0.0]", "case": "c"}
    assert fs.run_label(row, ["damping", "wind_speed", "n_links"], units) == \
        "c; damping = 5 N·m·s/rad, wind_speed = -5 m/s, n_links = 3"
    assert fs.with_unit("ext_force_n", row["ext_force_n"], units) == "ext_force_n = (2, 0, 0) N"
    assert fs.shown_note(8, 64) == "8 of 64 runs shown" and fs.shown_note(64, 64) == ""


def test_models_do_not_read_the_engines_files():
    import sweep_models.chatter.figures as c
    import sweep_models.lobes.figures as lo
    import sweep_models.oscillator.figures as o
    import sweep_models.tether.figures as t

    for mod in (t, c, lo, o):
        assert "manifest" not in inspect.getsource(mod), mod.__name__


# ---- tether ----
def _tether_rows(**grid) -> pd.DataFrame:
    keys = list(grid)
    mesh = np.meshgrid(*[np.asarray(v, dtype=object) for v in grid.values()], indexing="ij")
    df = pd.DataFrame({k: m.ravel().tolist() for k, m in zip(keys, mesh)})
    n = len(df)
    df.insert(0, "row", np.arange(n))
    df.insert(0, "config_id", [f"c{i}" for i in range(n)])
    df["status"] = "ok"
    df["duration_s"] = 10.0
    rng = np.random.default_rng(1)
    for k in ("pitch_final_deg", "roll_final_deg", "yaw_final_deg", "pitch_overshoot_deg"):
        df[k] = rng.normal(0, 2, n)
    df["settling_time_s"] = rng.uniform(1, 9, n)
    for i in range(11):  # a straight hang, 0.5 m per link
        for c, v in zip("xyz", (0.01 * i, 0.0, -0.5 * i)):
            df[f"shape_{c}{i:02d}_m"] = v
    df["antenna_x_m"], df["antenna_y_m"], df["antenna_z_m"] = 0.1, 0.0, -6.0
    return df


def _tether_traces(metrics: pd.DataFrame, rows) -> pd.DataFrame:
    t = np.linspace(0, 10, 21)
    parts = []
    for r in rows:
        m = metrics.iloc[r]
        parts.append(pd.DataFrame({"config_id": m["config_id"], "row": m["row"], "step": np.arange(len(t)), "t_s": t,
                                   "pitch_deg": np.sin(t + r), "roll_deg": 0.1 * t, "yaw_deg": -0.1 * t,
                                   "flight_ref_m_s": 1.0, "attach_speed_m_s": 1.0, "wind_m_s": -2.0}))
    return pd.concat(parts, ignore_index=True)


def test_tether_damping_sweep(drawn, tmp_path):
    import sweep_models.tether.figures as f

    m = _tether_rows(wind_speed=[0.0, -3.0, -6.0], damping=[1.0, 5.0, 20.0, 40.0])
    m.loc[2, "settling_time_s"] = np.nan
    tr = _tether_traces(m, [0, 1, 4, 5, 8, 9, 10, 11])
    f.damping_sweep(tmp_path, m, tr)
    assert set(drawn.figs) == {"damping_sweep.png", "damping_pitch.png"}
    assert check_legends(drawn, f.UNITS) >= 3 + 8
    pitch = drawn.figs["damping_pitch.png"]
    assert "8 of 12 runs shown" in pitch["titles"][0]
    for w in ("0", "-3", "-6"):  # the colour of a wind speed is the same in both figures
        entry = f"wind_speed = {w} m/s"
        sweep_colour = colour_of(drawn, "damping_sweep.png", entry)
        assert {c for t, c in pitch["legend"] if entry in t} == {sweep_colour}


def test_tether_smoke_and_link_count(drawn, tmp_path):
    import sweep_models.tether.figures as f

    m = _tether_rows(damping=[5.0, 20.0], wind_speed=[0.0, -5.0])
    f.smoke(tmp_path, m, _tether_traces(m, range(4)))
    entries = [t for t, _ in drawn.figs["smoke_pitch.png"]["legend"]]
    assert entries[0] == "damping = 5 N·m·s/rad, wind_speed = 0 m/s"
    assert not any(" of " in t for t in drawn.figs["smoke_pitch.png"]["titles"]), "every run is drawn"
    lc = _tether_rows(n_links=[2, 4, 8], wind_speed=[-5.0])
    lc.loc[1, "status"] = "diverged"
    (tmp_path / "manifest.json").write_text("not json: a model does not read it")
    f.link_count(tmp_path, lc, None)
    assert check_legends(drawn, f.UNITS) == 4 + 1
    assert [t for t, _ in drawn.figs["link_count.png"]["legend"]] == ["wind_speed = -5 m/s"]
    assert "2 of 3 runs (status ok) shown" in drawn.figs["link_count.png"]["titles"]


def test_tether_cases_keep_their_colours(drawn, tmp_path):
    import sweep_models.tether.figures as f

    b = _tether_rows(ext_force_n=["[0.0, 0.0, 0.0]", "[2.0, 0.0, 0.0]", "[0.0, 5.0, 0.0]"])
    b["case"] = ["no force", "2 N along x", "5 N along y"]
    b["ext_force_pos"] = 0.5
    f.bending(tmp_path, b, None)
    assert check_legends(drawn, f.UNITS) == 3 + 3
    assert "2 N along x; ext_force_n = (2, 0, 0) N" in [t for t, _ in drawn.figs["bending.png"]["legend"]]
    for case in b["case"]:
        assert colour_of(drawn, "bending.png", case + ";") == colour_of(drawn, "bending_3d.png", case + ";")

    p = _tether_rows(wind_speed=[0.0, -5.0])
    p = pd.concat([p, p.iloc[[1]]], ignore_index=True).assign(config_id=["a", "b", "c"], row=[0, 1, 2],
                                                               case=["1 gravity", "2 wind", "3 flight"],
                                                               flight_speed=[0.0, 0.0, 5.0])
    f.paper_tests(tmp_path, p, _tether_traces(p, [0, 1, 2]))
    assert check_legends(drawn, f.UNITS) > 0
    assert [t for t, _ in drawn.figs["fig8_pitch_three_tests.png"]["legend"]][0] == \
        "Test 1: gravity only; wind_speed = 0 m/s, flight_speed = 0 m/s"
    for test, case in zip(f.PAPER_TESTS, p["case"]):
        assert colour_of(drawn, "fig8_pitch_three_tests.png", test) == \
            colour_of(drawn, "attitude_three_tests.png", case + ";")
    f.step_sequence(tmp_path, p.assign(drag_model=["paper", "crossflow", "paper"]), _tether_traces(p, [0, 1]))
    assert any("2 of 3 runs shown" in t for t in drawn.figs["fig9_step_sequence_row1.png"]["titles"])


# ---- chatter ----
def _chatter_grid(**grid) -> pd.DataFrame:
    mesh = np.meshgrid(*grid.values(), indexing="ij")
    df = pd.DataFrame({k: v.ravel() for k, v in zip(grid, mesh)})
    df["config_id"] = [f"c{i}" for i in range(len(df))]
    df["status"] = "ok"
    rng = np.random.default_rng(2)
    df["margin_min"] = rng.normal(0, 1e6, len(df))
    df["max_real_eig"] = rng.normal(0, 5, len(df))
    return df


def test_chatter_smoke_and_feed_direction(drawn, tmp_path):
    import sweep_models.chatter.figures as f

    m = _chatter_grid(tcp_x_m=[1.4, 1.9], tool_angle_deg=[0.0, 90.0], depth_mm=[1.0, 4.0])
    m.loc[m.tool_angle_deg == 0.0, "status"] = "unreachable"
    f.smoke(tmp_path, m)
    entries = [t for t, _ in drawn.figs["smoke.png"]["legend"]]
    assert entries == ["tcp_x_m = 1.4 m, tool_angle_deg = 90 deg", "tcp_x_m = 1.9 m, tool_angle_deg = 90 deg"]
    assert any("4 of 8 runs (status ok) shown" in t for t in drawn.figs["smoke.png"]["titles"])

    fd = _chatter_grid(case=np.array(["near", "far"]), feed_dir_deg=np.arange(0.0, 360.0, 45.0),
                       depth_mm=[0.5, 2.0, 8.0])
    fd["tcp_x_m"] = np.where(fd.case == "near", 1.3, 2.2)
    fd["depth_lim_mm"] = np.random.default_rng(3).uniform(0.1, 5, len(fd))
    f.feed_direction(tmp_path, fd)
    assert check_legends(drawn, f.UNITS) == 2 + 3
    assert [t for t, _ in drawn.figs["feed_direction.png"]["legend"]] == \
        ["depth_mm = 0.5 mm", "depth_mm = 2 mm", "depth_mm = 8 mm"]


def test_chatter_posture_map_log_depth_and_discrete_angles(drawn, tmp_path):
    import sweep_models.chatter.figures as f

    m = _chatter_grid(tcp_x_m=np.linspace(1.0, 2.0, 5), tcp_y_m=np.linspace(-1, 1, 4),
                      tool_angle_deg=[0.0, 90.0, 180.0, 270.0], depth_mm=[3.0])
    m["depth_lim_mm"] = np.geomspace(0.01, 30.0, len(m))  # 3.5 decades
    f.posture_map(tmp_path, m)
    fields = drawn.figs["posture_map.png"]["fields"]
    assert [n for n, _ in fields[:4]] == [LogNorm] * 4, "critical depth: log colour scale"
    assert all(n is Normalize for n, _ in fields[4:8]), "signed margin: linear"
    best = drawn.figs["posture_map_best_angle.png"]["fields"]
    assert best and not {c for _, c in best} & CYCLIC
    assert "tool_angle_deg = 90 deg" in drawn.figs["posture_map.png"]["titles"]
    m["depth_lim_mm"] = np.linspace(1.0, 5.0, len(m))  # 0.7 decades: linear
    f.posture_map(tmp_path, m)
    assert all(n is Normalize for n, _ in drawn.figs["posture_map.png"]["fields"][:4])


def test_chatter_criterion_vs_eig_titles(drawn, tmp_path):
    import sweep_models.chatter.figures as f

    rng = np.random.default_rng(4)
    n = 80
    m = pd.DataFrame({"config_id": [f"c{i}" for i in range(n)], "status": "ok",
                      "deformation": np.repeat(["mode", "deflection"], n // 2), "depth_mm": rng.uniform(0.2, 10, n),
                      "stable_eq12": rng.random(n) > 0.5, "stable_eig": rng.random(n) > 0.5,
                      "margin_min": rng.normal(0, 1e6, n), "max_real_eig": rng.normal(0, 5, n),
                      "kc_xx": 1e6, "kc_yy": 2e6, "kc_zz": 1e5})
    f.criterion_vs_eig(tmp_path, m)
    titles = drawn.figs["criterion_vs_eig.png"]["titles"]
    assert "deformation = mode" in titles and "deformation = deflection" in titles
    check_legends(drawn, f.UNITS)


# ---- lobes ----
def _lobes_rows(**grid) -> pd.DataFrame:
    df = _chatter_grid(**grid).drop(columns=["margin_min", "max_real_eig"])
    rng = np.random.default_rng(5)
    df["critical_depth_mm"] = rng.uniform(0.5, 4.0, len(df))
    df["stable"] = df.depth_mm < df.critical_depth_mm
    df["depth_max_mm"] = 10.0
    return df


def test_lobes_figures(drawn, tmp_path):
    import sweep_models.lobes.figures as f

    m = _lobes_rows(case=np.array(["x 1.8 m", "x 1.6 m"]), spindle_rpm=[1000.0, 2000.0, 4000.0],
                    depth_mm=[0.5, 1.0, 2.0])
    m["tcp_x_m"] = np.where(m.case == "x 1.8 m", 1.8, 1.6)
    m["tip_x_m"], m["tip_y_m"], m["tip_z_m"], m["f1_hz"], m["method"] = m.tcp_x_m, 0.0, 0.6, 21.5, "sd"
    f.posture_lobes(tmp_path, m)
    assert set(drawn.figs) == {"lobe_diagram_first_posture.png", "lobes_at_postures.png"}
    assert check_legends(drawn, f.UNITS) == 2
    assert [t for t, _ in drawn.figs["lobes_at_postures.png"]["legend"]][0] == \
        "x 1.8 m; tcp_x_m = 1.8 m, tip = (1.80, 0.00, 0.60) m, f1_hz = 21.5 Hz"

    pm = _lobes_rows(tcp_x_m=np.linspace(1.0, 2.0, 4), tcp_y_m=np.linspace(-1, 1, 3),
                     spindle_rpm=[300.0, 1000.0, 6000.0], depth_mm=[2.0, 4.0])
    pm["critical_depth_mm"] = np.geomspace(0.005, 9.0, len(pm))
    f.posture_map(tmp_path, pm)
    fields = drawn.figs["best_speed_map.png"]["fields"]
    assert fields[0][0] is LogNorm, "best critical depth over > 1.5 decades: log"
    assert fields[1][0] is Normalize, "300-6000 rev/min is 1.3 decades: linear"
    titles = drawn.figs["best_speed_map.png"]["titles"]
    assert any("36 of 72 runs (depth_mm = 2 of 2 depths) shown" in t for t in titles)


# ---- oscillator ----
def test_oscillator_response(drawn, tmp_path):
    import sweep_models.oscillator.figures as f

    m = _chatter_grid(omega_rad_s=[0.5, 1.0], zeta=[0.0, 0.1, 0.5], n_steps=[200, 1000])
    m["row"] = np.arange(len(m))
    m["x_exact_m"] = 0.5
    m["x_final_m"] = 0.5 + np.geomspace(1e-9, 1e-4, len(m))
    t = np.linspace(0, 10, 11)
    tr = pd.concat([pd.DataFrame({"config_id": m.config_id[r], "row": r, "t_s": t, "x_m": np.cos(t)})
                    for r in range(4)])
    f.response(tmp_path, m, tr)
    assert check_legends(drawn, f.UNITS) == 4 + 2
    fig = drawn.figs["response.png"]
    assert "x(t) (4 of 12 runs shown)" in fig["titles"]
    assert fig["legend"][0][0] == "omega_rad_s = 0.5 rad/s, zeta = 0, n_steps = 200"


# ---- the engine's report: compile and run time per bucket ----
def test_report_bucket_times():
    from sweep.report.page import bucket_times

    man = {"columns": {"params": [{"name": "n_links", "unit": "-"}, {"name": "dt_s", "unit": "s"}]},
           "buckets": [{"index": 0, "static": {"n_links": 2, "dt_s": 0.001}, "rows": 3, "chunks": 2},
                       {"index": 1, "static": {"n_links": 8, "dt_s": 0.001}, "rows": 2, "chunks": 1}],
           "chunks": {"b000-c00000": {"bucket": 0, "rows": 2, "state": "done", "compile_s": 1.5, "run_s": 0.2},
                      "b000-c00001": {"bucket": 0, "rows": 1, "state": "pending"},
                      "b001-c00000": {"bucket": 1, "rows": 2, "state": "done", "compile_s": 4.0, "run_s": 0.8},
                      "k001-c00000": {"bucket": None, "carried": True, "rows": 7, "state": "done"}}}
    t = bucket_times(json.loads(json.dumps(man)))
    assert list(t.columns) == ["bucket", "n_links", "rows", "chunks done", "compile_s", "run_s", "run_ms_per_row"]
    assert t["n_links"].tolist()[:2] == [2, 8], "only the static values that differ between buckets"
    assert t["chunks done"].tolist() == ["1/2", "1/1", "1/1"]
    assert t["compile_s"].tolist()[:2] == [1.5, 4.0]
    assert t["run_ms_per_row"].tolist()[:2] == pytest.approx([100.0, 400.0])
    assert t.iloc[2]["bucket"] == "carried" and t.iloc[2]["rows"] == 7
