"""Figures of the lobes studies: fn(out_dir, metrics, traces) -> list of PNG paths (engine hook).
Conventions (legend units, colours per value, log colour scales, shown-runs notes): sweep/figstyle.py."""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from sweep import figstyle as fs
from . import MODEL

UNITS = fs.units_of(MODEL)
PARAM_NAMES = tuple(p.name for p in MODEL.params)


def lobe_diagram(out_dir, metrics, traces=None, title="stability lobes", name="lobe_diagram.png") -> list[Path]:
    """Spindle speed vs depth: stable points shaded, unstable marked, the critical-depth curve on top."""
    d = fs.fig_dir(out_dir)
    ok, note = fs.ok_rows(metrics)
    fig, ax = plt.subplots(figsize=(7, 4))
    st = ok[ok["stable"]]
    un = ok[~ok["stable"]]
    ax.scatter(st.spindle_rpm, st.depth_mm, s=12, c="tab:green", alpha=0.5, label="stable")
    ax.scatter(un.spindle_rpm, un.depth_mm, s=12, c="tab:red", marker="x", label="chatter")
    crit = ok.groupby("spindle_rpm")["critical_depth_mm"].first().sort_index()
    y = np.where(np.isfinite(crit.to_numpy()), crit.to_numpy(), np.nan)
    # inf (stable up to depth_max_mm) shades to the top; steps, so an isolated speed is not interpolated
    ax.fill_between(crit.index, 0, np.nan_to_num(y, nan=float(ok.depth_mm.max())), color="tab:green", alpha=0.15,
                    step="mid")
    ax.plot(crit.index, y, "k.-", lw=1.5, ms=3, label="critical depth")
    ax.set_xlabel(fs.axis_label("spindle_rpm", UNITS, "spindle speed"))
    ax.set_ylabel(fs.axis_label("depth_mm", UNITS, "axial depth"))
    if note or title:
        ax.set_title(fs.with_note(title, note), fontsize=9)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3)
    return [fs.save(fig, d / name)]


def _critical_curve(df):
    """Per spindle speed: critical depth (inf -> NaN) from the rows of one structure."""
    c = df.groupby("spindle_rpm")["critical_depth_mm"].first().sort_index()
    return c.index.to_numpy(), np.where(np.isfinite(c.to_numpy()), c.to_numpy(), np.nan)


def posture_lobes(out_dir, metrics, traces=None) -> list[Path]:
    """Robot postures (or methods) as cases: the lobe diagram of the first case (rows at every speed x depth,
    stable region shaded; skipped with a single depth) and the critical-depth curves of all cases on one
    figure."""
    d = fs.fig_dir(out_dir)
    ok, note = fs.ok_rows(metrics)
    cases = list(dict.fromkeys(metrics["case"])) if "case" in metrics else [None]
    swept = [k for k in fs.varying(metrics, PARAM_NAMES) if k not in ("spindle_rpm", "depth_mm")]
    colours = fs.value_colours(metrics["case"]) if "case" in metrics else {}
    paths = []
    first = ok[ok["case"] == cases[0]] if cases[0] is not None else ok
    if len(first) and first.depth_mm.nunique() > 1:
        what = fs.run_label(first.iloc[0], ["case"] + swept, UNITS) if cases[0] is not None else ""
        paths += lobe_diagram(out_dir, first, title=f"stability lobes of the first case ({what})" if what
                              else "stability lobes", name="lobe_diagram_first_posture.png")
    fig, ax = plt.subplots(figsize=(8, 4.5))
    dmax = float(metrics["depth_max_mm"].max())
    for c in cases:
        sub = ok[ok["case"] == c] if c is not None else ok
        if not len(sub):
            continue
        x, y = _critical_curve(sub)
        r = sub.iloc[0]
        tip = ", ".join(f"{round(float(v), 2) + 0.0:.2f}" for v in (r.tip_x_m, r.tip_y_m, r.tip_z_m))
        what = fs.run_label(r, ["case"] + swept, UNITS) if c is not None else fs.run_label(r, swept, UNITS)
        lab = ", ".join(t for t in (what, f"tip = ({tip}) m", fs.with_unit("f1_hz", round(float(r.f1_hz), 1),
                                                                           UNITS)) if t)
        ax.plot(x, y, ".-", lw=1.4, ms=3, color=fs.colour_of(colours, c) if c is not None else "C0", label=lab)
    ax.set_ylim(0, dmax)
    ax.set_xlabel(fs.axis_label("spindle_rpm", UNITS, "spindle speed"))
    ax.set_ylabel(fs.axis_label("critical_depth_mm", UNITS, "critical axial depth"))
    methods = "/".join(m.upper() for m in dict.fromkeys(metrics["method"])) if "method" in metrics else "SD"
    ax.set_title(fs.with_note(f"stability lobes ({methods}); gaps: stable up to {dmax:g} mm", note))
    ax.legend(fontsize=7)
    paths.append(fs.save(fig, d / "lobes_at_postures.png"))
    return paths


def _grid(df, col):
    xs, ys = np.sort(df.tcp_x_m.unique()), np.sort(df.tcp_y_m.unique())
    Z = np.full((len(ys), len(xs)), np.nan)
    ix, iy = np.searchsorted(xs, df.tcp_x_m), np.searchsorted(ys, df.tcp_y_m)
    Z[iy, ix] = df[col].to_numpy(dtype=float)
    return xs, ys, Z


def _heat(ax, df, col, cmap, lo, hi, title):
    """Heat map of one column over (tcp_x_m, tcp_y_m); colour scale from lo to hi (None: the data's), log
    where the data is positive and spans more than fs.LOG_DECADES decades."""
    xs, ys, Z = _grid(df, col)
    cm = plt.get_cmap(cmap).with_extremes(bad="0.8")
    im = ax.pcolormesh(xs, ys, np.ma.masked_invalid(Z), cmap=cm, norm=fs.colour_norm(Z, lo, hi), shading="nearest")
    ax.set_title(title, fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlabel(fs.axis_label("tcp_x_m", UNITS, "tcp_x"))
    return im


def best_speed_table(metrics):
    """Per tool-tip position: the spindle speed with the largest critical depth (inf counts as depth_max;
    among equal depths the fastest speed, the larger removal rate), that depth, and whether any row of the
    position is ok (rows of every speed at one depth)."""
    df = metrics.copy()
    ok = df.status.astype(str) == "ok"
    crit = df.critical_depth_mm.where(np.isfinite(df.critical_depth_mm), df.depth_max_mm).where(ok)
    df["crit_capped_mm"] = crit
    keys = ["tcp_x_m", "tcp_y_m"]
    pos = df.groupby(keys).agg(any_ok=("status", lambda s: bool((s.astype(str) == "ok").any()))).reset_index()
    good = df[ok]
    best = good.sort_values(["crit_capped_mm", "spindle_rpm"]).groupby(keys).tail(1)[
        keys + ["spindle_rpm", "crit_capped_mm"]]
    best = best.rename(columns={"spindle_rpm": "best_rpm", "crit_capped_mm": "best_depth_mm"})
    return pos.merge(best, on=keys, how="left")


def posture_map(out_dir, metrics, traces=None) -> list[Path]:
    """Over tool-tip positions (tcp_x_m x tcp_y_m, every spindle speed, one depth): the best stable spindle
    speed and its critical depth; and, when the study has compare_eq12, the Eq. 12 / averaged-eigenvalue /
    regenerative (SD) verdicts at the study's depth side by side."""
    d = fs.fig_dir(out_dir)
    depths = np.sort(metrics.depth_mm.unique())
    depth = float(depths[0])
    df = metrics[metrics.depth_mm == depth]
    depth_note = fs.shown_note(len(df), len(metrics), f"runs (depth_mm = {depth:g} of {len(depths)} depths)")
    best = best_speed_table(df)
    best.to_csv(d / "best_speed.csv", index=False)
    rpm = df.spindle_rpm
    dmax = float(df.depth_max_mm.max())
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.4))
    im = _heat(ax[0], best, "best_depth_mm", "viridis", 0, dmax, f"largest critical depth over speeds [mm]\n"
               f"(capped at depth_max {dmax:g} mm)")
    fig.colorbar(im, ax=ax[0], shrink=0.85)
    im = _heat(ax[1], best, "best_rpm", "plasma", float(rpm.min()), float(rpm.max()),
               f"spindle speed of that depth [rev/min]\n(fastest of equal depths; {rpm.nunique()} speeds "
               f"{rpm.min():g}-{rpm.max():g})")
    fig.colorbar(im, ax=ax[1], shrink=0.85)
    ax[0].set_ylabel(fs.axis_label("tcp_y_m", UNITS, "tcp_y"))
    fig.suptitle(fs.with_note("best stable spindle speed over tool-tip positions (SD; grey: unreachable / joint "
                              "limit)", depth_note), y=1.04)
    paths = [fs.save(fig, d / "best_speed_map.png")]

    if "stable_eq12" in df and df.max_real_eig_mean.notna().any():
        ok = df[df.status.astype(str) == "ok"]
        keys = ["tcp_x_m", "tcp_y_m"]
        per = ok.groupby(keys).agg(eq12=("stable_eq12", "first"), eig=("stable_eig_mean", "first"),
                                   sd_frac=("stable", "mean")).reset_index()
        per = best[keys].merge(per, on=keys, how="left")
        for c in ("eq12", "eig"):
            per[c] = per[c].astype(float)
        fig, ax = plt.subplots(1, 3, figsize=(15, 4.4))
        _heat(ax[0], per, "eq12", "RdYlGn", 0, 1, f"Eq. 12 verdict at {depth:g} mm\n(green stable, red chatter)")
        _heat(ax[1], per, "eig", "RdYlGn", 0, 1, f"averaged-force eigenvalue check at {depth:g} mm\n"
              "(no spindle speed, no delay)")
        im = _heat(ax[2], per, "sd_frac", "RdYlGn", 0, 1, f"regenerative (SD): fraction of the {rpm.nunique()} "
                   f"speeds\nstable at {depth:g} mm")
        fig.colorbar(im, ax=ax[2], shrink=0.85)
        ax[0].set_ylabel(fs.axis_label("tcp_y_m", UNITS, "tcp_y"))
        fig.suptitle(fs.with_note("mode coupling (Eq. 12, averaged eigenvalues) vs regenerative chatter (SD), "
                                  "same postures", depth_note), y=1.04)
        per.to_csv(d / "verdicts.csv", index=False)
        paths.append(fs.save(fig, d / "eq12_vs_regenerative.png"))
    return paths


FIGURES = {"lobe_diagram": lobe_diagram, "posture_lobes": posture_lobes, "posture_map": posture_map}
