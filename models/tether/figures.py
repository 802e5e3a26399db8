"""Figure functions of the tether studies: fn(out_dir, metrics, traces) -> [png paths] (called by the engine).
Conventions (legend units, colours per value, shown-runs notes): sweep/figstyle.py."""
from __future__ import annotations


import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from sweep import figstyle as fs
from . import MODEL

UNITS = fs.units_of(MODEL)
T = MODEL.time_trace
PARAM_NAMES = tuple(p.name for p in MODEL.params)
# The parameter whose values carry the colour of a figure: the first of these that varies among the runs it
# draws (a value keeps its colour in every figure of a study: colours come from the whole metrics table).
COLOUR_KEYS = ("case", "wind_speed", "flight_speed", "damping", "n_links", "drag_model", "stiffness")
CMAPS = {"wind_speed": "plasma", "flight_speed": "cividis"}  # other ordered parameters: viridis


def _fig_dir(out_dir):
    return fs.fig_dir(out_dir)


def _save(fig, path):
    return fs.save(fig, path)


def _swept(metrics: pd.DataFrame) -> list[str]:
    """The parameters (and the case label) that vary over the study's table, in declaration order."""
    return fs.varying(metrics, ("case",) + PARAM_NAMES)


def _label(row: pd.Series, metrics: pd.DataFrame) -> str:
    return fs.run_label(row, _swept(metrics), UNITS)


class _Styles:
    """Colour (first varying key) and line style (second) of each run of a figure; colours from the whole
    table."""

    def __init__(self, metrics: pd.DataFrame, shown: pd.DataFrame):
        keys = fs.varying(shown, COLOUR_KEYS)
        keys += [k for k in fs.varying(shown, _swept(metrics)) if k not in keys]
        self.ckey = keys[0] if keys else None
        self.skey = keys[1] if len(keys) > 1 and self.ckey != "case" else None  # a case names its run
        self.colours = fs.value_colours(metrics[self.ckey], CMAPS.get(self.ckey)) if self.ckey else {}
        self.styles = fs.linestyles(metrics[self.skey]) if self.skey else {}

    def colour(self, row, default="C0"):
        return fs.colour_of(self.colours, row[self.ckey]) if self.ckey else default

    def style(self, row):
        if not self.skey:
            return "-"
        v = row[self.skey]
        return self.styles[v] if v in self.styles else self.styles[str(v)]


def _trace_rows(metrics: pd.DataFrame, traces: pd.DataFrame) -> pd.DataFrame:
    """The metrics rows of the traced runs, in the order of the traces."""
    ids = list(dict.fromkeys(traces["config_id"]))
    return metrics.set_index("config_id").loc[ids].reset_index()


def _status_suffix(row) -> str:
    return "" if row["status"] == "ok" else f" [{row['status']}]"


def pitch_over_time(out_dir, metrics, traces, title="Antenna pitch", name="pitch.png", channels=("pitch_deg",)):
    if traces is None or not len(traces):
        return []
    shown = _trace_rows(metrics, traces)
    st = _Styles(metrics, shown)
    fig, axes = plt.subplots(len(channels), 1, figsize=(8, 2.6 * len(channels) + 0.8), sharex=True, squeeze=False)
    by_id = shown.set_index("config_id")
    for ch, ax in zip(channels, axes[:, 0]):
        for cid, tr in traces.groupby("config_id", sort=False):
            row = by_id.loc[cid]
            ax.plot(tr[T], tr[ch], lw=1.2, color=st.colour(row), ls=st.style(row),
                    label=_label(row, metrics) + _status_suffix(row))
        ax.set_ylabel(fs.axis_label(ch, UNITS))
        ax.grid(alpha=0.3)
    axes[0, 0].set_title(fs.with_note(title, fs.traced_note(metrics, traces)))
    axes[-1, 0].set_xlabel(fs.axis_label(T, UNITS, "t"))
    axes[-1, 0].legend(*axes[0, 0].get_legend_handles_labels(), fontsize=7, ncol=2, loc="upper center",
                       bbox_to_anchor=(0.5, -0.2))
    return [_save(fig, _fig_dir(out_dir) / name)]


def smoke(out_dir, metrics, traces):
    return pitch_over_time(out_dir, metrics, traces, "smoke: antenna pitch", "smoke_pitch.png")


def _geo(m, key, default):
    v = m.get(key, default) if hasattr(m, "get") else default
    try:
        v = float(v)
    except (TypeError, ValueError):
        return default
    return default if not np.isfinite(v) else v


def _ring(ax, m, n=60):
    """Draw the ring (outer radius) and the fin of the final antenna attitude of metrics row m (3D axes)."""
    R = _rot(m["pitch_final_deg"], m["roll_final_deg"], m["yaw_final_deg"])
    c = np.array([m["antenna_x_m"], m["antenna_y_m"], m["antenna_z_m"]])
    ro = _geo(m, "antenna_r_out_m", 1.2)
    a = np.linspace(0, 2 * np.pi, n)
    ring = np.stack([ro * np.cos(a), ro * np.sin(a), 0 * a], 1) @ R.T + c
    fin = np.array([[-ro, 0, 0], [-ro - 0.3, 0, 0], [-ro - 0.3, 0, 0.2], [-ro, 0, 0.2]]) @ R.T + c
    return ring, fin, c


def _rot(pitch, roll, yaw):
    p, r, y = np.radians([pitch, roll, yaw])
    Rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    Ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    Rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    return Rz @ Ry @ Rx


def _attach_points(m):
    """World attachment points of the bridle on the final antenna (rest geometry of build.Geometry)."""
    n = int(_geo(m, "n_branches", 4))
    r = _geo(m, "attach_radius_m", 0.6)
    h = _geo(m, "antenna_height_m", 0.1)
    az = np.pi / n + 2 * np.pi * np.arange(n) / n
    R = _rot(m["pitch_final_deg"], m["roll_final_deg"], m["yaw_final_deg"])
    c = np.array([m["antenna_x_m"], m["antenna_y_m"], m["antenna_z_m"]])
    return np.stack([r * np.cos(az), r * np.sin(az), np.full(n, h / 2)], 1) @ R.T + c


def _shape(m):
    return np.array([[m[f"shape_{c}{i:02d}_m"] for c in "xyz"] for i in range(11)])


def _case_colours(metrics: pd.DataFrame) -> dict:
    """{config_id: colour} of a figure drawing every run: by case label, else by the colour key."""
    st = _Styles(metrics, metrics)
    return {m["config_id"]: st.colour(m, f"C{i % 10}") for i, (_, m) in enumerate(metrics.iterrows())}


def shapes_3d(out_dir, metrics, title="Final tether shapes", name="shapes_3d.png"):
    colours = _case_colours(metrics)
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    for _, m in metrics.iterrows():
        col = colours[m["config_id"]]
        s = _shape(m)
        ring, fin, c = _ring(ax, m)
        ax.plot(s[:, 0], s[:, 1], s[:, 2], "-o", ms=2, color=col, label=_label(m, metrics) + _status_suffix(m))
        for a in _attach_points(m):
            ax.plot([s[-1, 0], a[0]], [s[-1, 1], a[1]], [s[-1, 2], a[2]], "-", lw=0.8, color=col)
        ax.plot(ring[:, 0], ring[:, 1], ring[:, 2], color=col)
        ax.plot(fin[:, 0], fin[:, 1], fin[:, 2], color=col)
    ax.scatter([0], [0], [0], color="k", marker="s", label="attachment")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    lim = 3.5
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_zlim(-6.5, 0.5)
    ax.set_title(title)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.08, 1.0))
    return [_save(fig, _fig_dir(out_dir) / name)]


PAPER_TESTS = ("Test 1: gravity only", "Test 2: wind 5 m/s", "Test 3: wind and translation 5 m/s (10 m/s air)")


def _test_name(row, i) -> str:
    case = row.get("case", "") if hasattr(row, "get") else ""
    return PAPER_TESTS[i] if i < len(PAPER_TESTS) else str(case)


def _test_label(row, i, metrics) -> str:
    """A paper test's name and the values that make it (the swept parameters other than its case label)."""
    params = ", ".join(fs.with_unit(k, row[k], UNITS) for k in _swept(metrics) if k != "case")
    return f"{_test_name(row, i)}; {params}" if params else _test_name(row, i)


def _draw_hang(ax, m, col):
    s = _shape(m)
    ring, fin, c = _ring(ax, m)
    ax.plot(s[:, 0], s[:, 1], s[:, 2], "-o", ms=2, color=col, label="tether")
    for a in _attach_points(m):
        ax.plot([s[-1, 0], a[0]], [s[-1, 1], a[1]], [s[-1, 2], a[2]], "-", lw=0.8, color=col)
    ax.plot(ring[:, 0], ring[:, 1], ring[:, 2], color="C1", label="antenna")
    ax.plot(fin[:, 0], fin[:, 1], fin[:, 2], color="C0", label="fin")
    ax.scatter([0], [0], [0], color="k", marker="s", label="attachment point")


def fig7_shapes(out_dir, metrics, name="fig7_shapes_three_tests.png"):
    """Fig. 7 of the paper: the 3D shape of the tether and antenna at the end of each test, side by side."""
    rows = list(metrics.iterrows())
    fig = plt.figure(figsize=(4.6 * len(rows), 5.2))
    for i, (_, m) in enumerate(rows):
        ax = fig.add_subplot(1, len(rows), i + 1, projection="3d")
        _draw_hang(ax, m, "0.2")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.set_xlim(-3.5, 3.5)
        ax.set_ylim(-3.5, 3.5)
        ax.set_zlim(-6.5, 0.5)
        ax.view_init(elev=12, azim=-70)
        ax.set_title(f"({'abc'[i] if i < 3 else i}) {_test_name(m, i)}\n"
                     f"{fs.with_unit('pitch_final_deg', round(float(m['pitch_final_deg']), 1), UNITS)}",
                     fontsize=9)
        if i == 0:
            ax.legend(fontsize=7, loc="upper left")
    fig.suptitle("Fig. 7: 3D shape of the tether and antenna in the three tests (final state)")
    return [_save(fig, _fig_dir(out_dir) / name)]


def fig8_pitch(out_dir, metrics, traces, name="fig8_pitch_three_tests.png"):
    """Fig. 8 of the paper: pitch angle of the antenna over time for the three tests."""
    if traces is None or not len(traces):
        return []
    colours = _case_colours(metrics)
    fig, ax = plt.subplots(figsize=(8, 4.2))
    for i, (_, m) in enumerate(metrics.iterrows()):
        tr = traces[traces["config_id"] == m["config_id"]]
        if not len(tr):
            continue
        ax.plot(tr[T], tr["pitch_deg"], lw=1.3, color=colours[m["config_id"]],
                label=_test_label(m, i, metrics) + _status_suffix(m))
    ax.set_xlabel(fs.axis_label(T, UNITS, "time"))
    ax.set_ylabel(fs.axis_label("pitch_deg", UNITS, "pitch angle"))
    ax.set_title(fs.with_note("Fig. 8: pitch angle of the antenna for the three tests",
                              fs.traced_note(metrics, traces)))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.15))
    return [_save(fig, _fig_dir(out_dir) / name)]


def paper_tests(out_dir, metrics, traces):
    out = fig8_pitch(out_dir, metrics, traces)
    out += fig7_shapes(out_dir, metrics)
    out += pitch_over_time(out_dir, metrics, traces, "Antenna attitude in the three tests",
                           "attitude_three_tests.png", channels=("pitch_deg", "roll_deg", "yaw_deg"))
    return out


def step_sequence(out_dir, metrics, traces):
    """Fig. 9 of the paper: pitch, roll and yaw of the antenna in the five-step run, with the inputs."""
    if traces is None or not len(traces):
        return []
    fd = _fig_dir(out_dir)
    paths = []
    note = fs.traced_note(metrics, traces)
    for cid, tr in traces.groupby("config_id", sort=False):
        row = metrics.loc[metrics["config_id"] == cid].iloc[0]
        fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(9, 8.5), sharex=True,
                                         gridspec_kw={"height_ratios": [1.3, 1.0, 1.0]})
        a1.plot(tr[T], tr["pitch_deg"], color="C0", label="pitch")
        a1.set_ylabel(fs.axis_label("pitch_deg", UNITS, "pitch"))
        a2.plot(tr[T], tr["roll_deg"], color="C1", label="roll")
        a2.plot(tr[T], tr["yaw_deg"], color="C2", label="yaw")
        a2.set_ylabel(fs.axis_label("roll_deg", UNITS, "roll, yaw"))
        a3.plot(tr[T], tr["flight_ref_m_s"], "--", color="k", label="translation velocity (reference)")
        a3.plot(tr[T], tr["attach_speed_m_s"], color="C3", label="translation velocity")
        a3.plot(tr[T], -tr["wind_m_s"], color="C4", label="headwind speed")
        a3.plot(tr[T], tr["attach_speed_m_s"] - tr["wind_m_s"], ":", color="C5", label="air speed")
        a3.set_ylabel(f"[{UNITS['wind_m_s']}]")
        a3.set_xlabel(fs.axis_label(T, UNITS, "time"))
        what = _label(row, metrics) or fs.with_unit("drag_model", row.get("drag_model", ""), UNITS)
        a1.set_title(fs.with_note(f"Fig. 9: antenna pitch, roll and yaw in the five-step run\n({what})", note))
        for a in (a1, a2, a3):
            a.grid(alpha=0.3)
            a.legend(fontsize=7, loc="best")
        paths.append(_save(fig, fd / f"fig9_step_sequence_row{int(row['row'])}.png"))
    return paths


def damping_sweep(out_dir, metrics, traces):
    fd = _fig_dir(out_dir)
    ok, note = fs.ok_rows(metrics)
    colours = fs.value_colours(metrics["wind_speed"], CMAPS["wind_speed"])
    fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(13, 4))
    never_drawn = False
    for w, g in ok.groupby("wind_speed"):
        g = g.sort_values("damping")
        lab, col = fs.with_unit("wind_speed", w, UNITS), fs.colour_of(colours, w)
        st = g["settling_time_s"].to_numpy(float)
        a1.plot(g["damping"], np.where(np.isfinite(st), st, np.nan), "-o", ms=3, color=col, label=lab)
        never = g[~np.isfinite(st)]
        if len(never):
            a1.plot(never["damping"], np.full(len(never), float(g["duration_s"].iloc[0])), "x", color=col,
                    ms=7, label=None if never_drawn else "never settles (drawn at duration_s)")
            never_drawn = True
        a2.plot(g["damping"], g["pitch_overshoot_deg"], "-o", ms=3, color=col, label=lab)
        a3.plot(g["damping"], g["pitch_final_deg"], "-o", ms=3, color=col, label=lab)
    a1.set_title("settling time (x: never within 0.5 deg)")
    a1.set_ylabel(fs.axis_label("settling_time_s", UNITS, "settling_time_s"))
    a2.set_title("pitch overshoot")
    a2.set_ylabel(fs.axis_label("pitch_overshoot_deg", UNITS))
    a3.set_title("final pitch")
    a3.set_ylabel(fs.axis_label("pitch_final_deg", UNITS))
    for a in (a1, a2, a3):
        a.set_xlabel(fs.axis_label("damping", UNITS, "joint damping"))
        a.grid(alpha=0.3)
    handles, labels = a1.get_legend_handles_labels()
    order = sorted(range(len(labels)), key=lambda i: labels[i].startswith("never"))  # the marker's entry last
    a1.legend([handles[i] for i in order], [labels[i] for i in order], fontsize=7)
    if note:
        fig.suptitle(note)
    fig.tight_layout()
    out = [_save(fig, fd / "damping_sweep.png")]
    if traces is not None and len(traces):
        out += pitch_over_time(out_dir, metrics, traces, "Pitch for selected damping values", "damping_pitch.png")
    return out


def link_count(out_dir, metrics, traces):
    """Final pitch and settling time against the number of main-tether links (the compile and run time per
    n_links bucket is in the engine's report)."""
    fd = _fig_dir(out_dir)
    ok, note = fs.ok_rows(metrics)
    ok = ok.sort_values("n_links")
    keys = [c for c in ("wind_speed", "flight_speed") if c in ok]
    ckey = next(iter(fs.varying(metrics, keys)), None)
    colours = fs.value_colours(metrics[ckey], CMAPS.get(ckey)) if ckey else {}
    fig, axes = plt.subplots(1, 2, figsize=(9.5, 4))
    never_drawn = False
    for key, g in (ok.groupby(keys) if keys else [((), ok)]):
        key = key if isinstance(key, tuple) else (key,)
        lab = fs.run_label(dict(zip(keys, key)), keys, UNITS)
        col = fs.colour_of(colours, g[ckey].iloc[0]) if ckey else "C0"
        axes[0].plot(g["n_links"], g["pitch_final_deg"], "-o", ms=3, color=col, label=lab)
        axes[1].plot(g["n_links"], g["settling_time_s"], "-o", ms=3, color=col, label=lab)
        never = g[~np.isfinite(g["settling_time_s"].to_numpy(float))]
        if len(never):
            axes[1].plot(never["n_links"], never["duration_s"].astype(float), "x", color=col, ms=7,
                         label=None if never_drawn else "never settles (drawn at duration_s)")
            never_drawn = True
    axes[0].set_title("final pitch")
    axes[0].set_ylabel(fs.axis_label("pitch_final_deg", UNITS))
    axes[1].set_title("settling time (x: never within 0.5 deg)")
    axes[1].set_ylabel(fs.axis_label("settling_time_s", UNITS))
    for a in axes:
        a.set_xlabel("n_links (main-tether links)")
        a.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    if never_drawn:
        axes[1].legend(fontsize=7)
    if note:
        fig.suptitle(note)
    fig.tight_layout()
    return [_save(fig, fd / "link_count.png")]


def bending(out_dir, metrics, traces):
    fd = _fig_dir(out_dir)
    colours = _case_colours(metrics)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 5))
    for _, m in metrics.iterrows():
        s = _shape(m)
        lab, col = _label(m, metrics) + _status_suffix(m), colours[m["config_id"]]
        a1.plot(s[:, 0], s[:, 2], "-o", ms=2, label=lab, color=col)
        a1.plot([s[-1, 0], m["antenna_x_m"]], [s[-1, 2], m["antenna_z_m"]], ":", color=col)
        a2.plot(s[:, 1], s[:, 2], "-o", ms=2, label=lab, color=col)
    for a, x in ((a1, "x"), (a2, "y")):
        a.set_xlabel(f"{x} [m]")
        a.set_ylabel("z [m]")
        a.set_xlim(-1.5, 3.0)
        a.set_ylim(-6.2, 0.3)
        a.set_aspect("equal")
        a.grid(alpha=0.3)
    a1.set_title("main tether under an external force (x-z)")
    a2.set_title("(y-z); dotted: to the antenna centre")
    a1.legend(fontsize=7, loc="lower right")
    out = [_save(fig, fd / "bending.png")]
    out += shapes_3d(out_dir, metrics, "Bent tether shapes", "bending_3d.png")
    return out


FIGURES = {"smoke": smoke, "paper_tests": paper_tests, "step_sequence": step_sequence,
           "damping_sweep": damping_sweep, "link_count": link_count, "bending": bending}
