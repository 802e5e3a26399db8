"""Figures of the chatter studies: fn(out_dir, metrics, traces) -> list of PNG paths (engine hook).
Conventions (legend units, colours per value, log colour scales, shown-runs notes): sweep/figstyle.py."""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
from matplotlib.colors import LogNorm, Normalize, SymLogNorm
import numpy as np
import pandas as pd

from sweep import figstyle as fs
from . import MODEL

UM = 1e6  # N/m -> N/um
UNITS = fs.units_of(MODEL)
POSTURE_KEYS = ("case", "tcp_x_m", "tcp_y_m", "tcp_z_m", "tool_angle_deg", "axis_x", "axis_y", "axis_z") + \
    tuple(f"q{i}_deg" for i in range(1, 7))


def _posture_label(df: pd.DataFrame, metrics: pd.DataFrame) -> pd.Series:
    """Per row of df: its posture, as `name = value unit` of the posture parameters that vary in the study."""
    keys = fs.varying(metrics, POSTURE_KEYS)
    if not keys:
        return pd.Series(["one posture"] * len(df), index=df.index, dtype=object)
    return pd.Series([fs.run_label(r, keys, UNITS) for _, r in df.iterrows()], index=df.index, dtype=object)


def _posture_colours(metrics: pd.DataFrame) -> dict:
    """{posture label: colour} over every posture of the study (categorical, in table order)."""
    return fs.value_colours(_posture_label(metrics, metrics))


def smoke(out_dir, metrics: pd.DataFrame, traces=None) -> list[Path]:
    """Eq. 12 margin and the eigen check against depth, one line per posture."""
    ok, note = fs.ok_rows(metrics)
    ok = ok.assign(posture=_posture_label(ok, metrics))
    colours = _posture_colours(metrics)
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    for name, g in ok.groupby("posture", sort=False):
        g = g.sort_values("depth_mm")
        col = fs.colour_of(colours, name)
        ax[0].plot(g.depth_mm, g.margin_min / UM, "o-", color=col, label=name)
        ax[1].plot(g.depth_mm, g.max_real_eig, "o-", color=col, label=name)
    for a, yl in zip(ax, ("Eq. 12 margin_min [N/um]", fs.axis_label("max_real_eig", UNITS, "max Re eigenvalue"))):
        a.axhline(0, color="k", lw=0.8)
        a.set_xlabel(fs.axis_label("depth_mm", UNITS, "axial depth"))
        a.set_ylabel(yl)
    ax[1].legend(fontsize=7)
    fig.suptitle(fs.with_note("chatter smoke: Eq. 12 (stable above 0) vs 6x6 eigen check (stable below 0)", note))
    return [fs.save(fig, fs.fig_dir(out_dir) / "smoke.png")]


def _heat(ax, g, value, cmap, vmin=None, vmax=None, title="", norm=None):
    piv = g.pivot_table(index="tcp_y_m", columns="tcp_x_m", values=value, aggfunc="first", dropna=False)
    x, y = piv.columns.to_numpy(), piv.index.to_numpy()
    cm = (plt.get_cmap(cmap) if isinstance(cmap, str) else cmap).with_extremes(bad="0.8")
    scale = dict(norm=norm) if norm is not None else dict(vmin=vmin, vmax=vmax)
    im = ax.pcolormesh(x, y, np.ma.masked_invalid(piv.to_numpy(dtype=float)), cmap=cm, shading="nearest", **scale)
    ax.set_title(title, fontsize=9)
    ax.set_aspect("equal")
    return im


def posture_map(out_dir, metrics: pd.DataFrame, traces=None) -> list[Path]:
    """Heat maps over the workpiece plane (tcp_x_m, tcp_y_m) per tool angle: Eq. 12 critical depth,
    Eq. 12 margin, max real eigenvalue; and the best tool angle per position by each test.
    Grey: unreachable or singular."""
    d = fs.fig_dir(out_dir)
    df = metrics.copy()
    depths = np.sort(df.depth_mm.unique())
    depth = depths[len(depths) // 2]
    df = df[df.depth_mm == depth]
    depth_note = fs.shown_note(len(df), len(metrics), f"runs (depth_mm = {depth:g} of {len(depths)} depths)")
    angles = np.sort(df.tool_angle_deg.unique())
    bad = df.status.astype(str) != "ok"
    for c in ("margin_min", "depth_lim_mm", "max_real_eig"):
        df.loc[bad, c] = np.nan
    finite = df.depth_lim_mm[np.isfinite(df.depth_lim_mm)]
    cap = float(np.nanpercentile(finite, 95)) if len(finite) else 10.0
    cap = max(cap, 1e-3)
    df["depth_lim_capped"] = df.depth_lim_mm.clip(upper=cap)
    # depth_lim 0 (unstable at any depth) has no place on a log scale: drawn at the 5th percentile of the
    # positive values, which then opens the colour bar
    positive = finite[finite > 0]
    floor = float(np.percentile(positive, 5)) if len(positive) else cap
    clipped = df.depth_lim_capped.clip(lower=floor)
    log_depth = fs.spans_decades(clipped) and floor < cap
    if log_depth:
        df["depth_lim_capped"] = clipped
    df["margin_um"] = df.margin_min / UM
    mlim = float(np.nanpercentile(np.abs(df.margin_um), 95)) if df.margin_um.notna().any() else 1.0
    elim = float(np.nanmax(np.abs(df.max_real_eig))) if df.max_real_eig.notna().any() else 1.0
    elim = max(elim, 1.0)
    depth_norm = LogNorm(floor, cap) if log_depth else Normalize(0, cap)
    scale = f"log, clipped to {floor:.2g}-{cap:.3g}" if log_depth else f"capped {cap:.3g}"
    norms = {"depth_lim_capped": depth_norm,
             "margin_um": Normalize(-mlim, mlim),
             "max_real_eig": SymLogNorm(linthresh=1.0, vmin=-elim, vmax=elim)}
    panels = (("depth_lim_capped", "viridis", f"Eq.12 depth_lim [mm]\n({scale})"),
              ("margin_um", "RdBu", f"Eq.12 margin_min\n[N/um], {depth:g} mm"),
              ("max_real_eig", "RdBu_r", f"max Re eig [1/s], symlog\n{depth:g} mm, >0 unstable"))
    n = len(angles)
    fig, axes = plt.subplots(3, n, figsize=(2.6 * n + 1.5, 8.2), squeeze=False)
    for r, (val, cmap, label) in enumerate(panels):
        for cidx, ang in enumerate(angles):
            im = _heat(axes[r, cidx], df[df.tool_angle_deg == ang], val, cmap,
                       title=fs.with_unit("tool_angle_deg", ang, UNITS) if r == 0 else "", norm=norms[val])
            if cidx:
                axes[r, cidx].set_yticklabels([])
        cb = fig.colorbar(im, ax=axes[r, :].tolist(), shrink=0.85, pad=0.01)
        cb.set_label(label, fontsize=8)
    for a in axes[-1]:
        a.set_xlabel(fs.axis_label("tcp_x_m", UNITS, "tcp_x"))
    for a in axes[:, 0]:
        a.set_ylabel(fs.axis_label("tcp_y_m", UNITS, "tcp_y"))
    fig.suptitle(fs.with_note("posture map on the workpiece plane (grey: not ok: unreachable, joint limit, "
                              "singular)", depth_note))
    paths = [fs.save(fig, d / "posture_map.png")]

    # best tool angle per position: Eq. 12 (largest critical depth, then margin) vs eigen (most damped)
    ok = df[df.status.astype(str) == "ok"].copy()
    if len(ok):
        best_eq = ok.sort_values(["depth_lim_mm", "margin_min"]).groupby(["tcp_x_m", "tcp_y_m"]).tail(1)
        best_eig = ok.loc[ok.groupby(["tcp_x_m", "tcp_y_m"]).max_real_eig.idxmin()]
        # the tool angles are a few discrete values: one colour each along a sequential map (not a cyclic one)
        cm, norm, ticks = fs.discrete_colours(metrics.tool_angle_deg)
        fig, ax = plt.subplots(1, 2, figsize=(10, 4.2))
        for a, b, t in ((ax[0], best_eq, "best tool angle by Eq. 12 (max critical depth)"),
                        (ax[1], best_eig, f"best tool angle by eigen check (min max Re eig, {depth:g} mm)")):
            im = _heat(a, b, "tool_angle_deg", cm, title=t, norm=norm)
            a.set_xlabel(fs.axis_label("tcp_x_m", UNITS, "tcp_x"))
            a.set_ylabel(fs.axis_label("tcp_y_m", UNITS, "tcp_y"))
        cb = fig.colorbar(im, ax=ax.tolist(), label=fs.axis_label("tool_angle_deg", UNITS, "tool angle"),
                          ticks=ticks)
        cb.ax.set_yticklabels([f"{t:g}" for t in ticks])
        if depth_note:
            fig.suptitle(depth_note)
        paths.append(fs.save(fig, d / "posture_map_best_angle.png"))
        table = best_eq[["tcp_x_m", "tcp_y_m", "tool_angle_deg", "depth_lim_mm"]].merge(
            best_eig[["tcp_x_m", "tcp_y_m", "tool_angle_deg", "max_real_eig"]], on=["tcp_x_m", "tcp_y_m"],
            suffixes=("_eq12", "_eig"))
        table.to_csv(d / "posture_map_best_angle.csv", index=False)
    return paths


def feed_direction(out_dir, metrics: pd.DataFrame, traces=None) -> list[Path]:
    """Per posture: Eq. 12 margin and max real eigenvalue against the feed direction (one line per depth),
    and the Eq. 12 critical depth as a polar plot."""
    d = fs.fig_dir(out_dir)
    ok, note = fs.ok_rows(metrics)
    ok = ok.assign(posture=_posture_label(ok, metrics))
    postures = list(dict.fromkeys(ok.posture))
    n = max(len(postures), 1)
    fig = plt.figure(figsize=(13, 3.3 * n))
    depths = np.sort(ok.depth_mm.unique())
    colours = fs.value_colours(metrics.depth_mm, "plasma")
    for i, name in enumerate(postures):
        g = ok[ok.posture == name]
        a1 = fig.add_subplot(n, 3, 3 * i + 1)
        a2 = fig.add_subplot(n, 3, 3 * i + 2)
        a3 = fig.add_subplot(n, 3, 3 * i + 3, projection="polar")
        for dep in depths:
            h = g[g.depth_mm == dep].sort_values("feed_dir_deg")
            col, lab = fs.colour_of(colours, dep), fs.with_unit("depth_mm", dep, UNITS)
            a1.plot(h.feed_dir_deg, h.margin_min / UM, color=col, label=lab)
            a2.plot(h.feed_dir_deg, h.max_real_eig, color=col, label=lab)
        h = g[g.depth_mm == depths[0]].sort_values("feed_dir_deg")
        lim = h.depth_lim_mm.to_numpy(dtype=float)
        finite = lim[np.isfinite(lim)]
        cap = max(float(finite.max()) * 1.1 if len(finite) else 10.0, 1e-3)
        th = np.deg2rad(np.r_[h.feed_dir_deg.to_numpy(), h.feed_dir_deg.to_numpy()[:1]])
        a3.plot(th, np.r_[np.minimum(lim, cap), min(lim[0], cap) if len(lim) else 0], "k-")
        a3.set_title("Eq. 12 critical depth [mm]", fontsize=8)
        for a, yl in ((a1, "Eq. 12 margin_min [N/um]"), (a2, fs.axis_label("max_real_eig", UNITS, "max Re eig"))):
            a.axhline(0, color="k", lw=0.8)
            a.set_xlabel(fs.axis_label("feed_dir_deg", UNITS, "feed direction"))
            a.set_ylabel(yl)
        a1.set_title(name, fontsize=9, loc="left")
        if i == 0:
            a2.legend(fontsize=7, ncol=2)
    if note:
        fig.suptitle(note)
    fig.tight_layout()
    return [fs.save(fig, d / "feed_direction.png")]


def _confusion(g: pd.DataFrame) -> dict:
    eq, eig = g.stable_eq12.astype(bool), g.stable_eig.astype(bool)
    n = len(g)
    return {"rows": n,
            "both_stable": int((eq & eig).sum()), "both_unstable": int((~eq & ~eig).sum()),
            "eq12_stable_eig_unstable": int((eq & ~eig).sum()),
            "eq12_unstable_eig_stable": int((~eq & eig).sum()),
            "agreement": float((eq == eig).mean()) if n else float("nan"),
            "missed_flutter_rate": float((eq & ~eig).sum() / max(1, (~eig).sum())),
            "false_alarm_rate": float((~eq & eig).sum() / max(1, eig.sum()))}


def criterion_vs_eig(out_dir, metrics: pd.DataFrame, traces=None) -> list[Path]:
    """Where Eq. 12 and the rigorous eigen check disagree: confusion table (csv + md) per variant,
    scatter of the two scores, and the disagreement rates against depth."""
    d = fs.fig_dir(out_dir)
    ok, note = fs.ok_rows(metrics)
    keys = [k for k in ("deformation", "milling", "eq12_sign", "eig_cut") if k in ok and ok[k].nunique() > 1]
    rows = []
    for key, g in (ok.groupby(keys) if keys else [((), ok)]):
        key = key if isinstance(key, tuple) else (key,)
        rows.append({**dict(zip(keys, key)), **_confusion(g)})
    table = pd.DataFrame(rows)
    table.to_csv(d / "criterion_vs_eig.csv", index=False)
    with open(d / "criterion_vs_eig.md", "w") as fh:
        fh.write(f"{len(metrics)} rows, {len(ok)} ok (the rest unreachable/singular)\n\n")
        fh.write(table.to_markdown(index=False) if _has_tabulate() else table.to_string(index=False))
        fh.write("\n")

    variants = [dict(zip(keys, k if isinstance(k, tuple) else (k,))) for k, _ in
                (ok.groupby(keys) if keys else [((), ok)])]
    n = len(variants)
    fig, axes = plt.subplots(2, n, figsize=(4.8 * n, 8), squeeze=False)
    for j, v in enumerate(variants):
        g = ok
        for k, val in v.items():
            g = g[g[k] == val]
        eq, eig = g.stable_eq12.astype(bool), g.stable_eig.astype(bool)
        kscale = g[["kc_xx", "kc_yy", "kc_zz"]].abs().max(axis=1)
        x = g.margin_min / kscale
        a = axes[0, j]
        for mask, col, lab in ((eq & eig, "tab:green", "both stable"), (~eq & ~eig, "tab:gray", "both unstable"),
                               (eq & ~eig, "tab:red", "Eq.12 stable, eig unstable (missed)"),
                               (~eq & eig, "tab:orange", "Eq.12 unstable, eig stable (false alarm)")):
            a.scatter(x[mask], g.max_real_eig[mask], s=3, color=col, label=f"{lab}: {int(mask.sum())}", alpha=0.6)
        a.axhline(0, color="k", lw=0.6)
        a.axvline(0, color="k", lw=0.6)
        a.set_xscale("symlog", linthresh=1e-2)
        a.set_yscale("symlog", linthresh=1.0)
        a.set_xlabel("Eq. 12 margin_min / max|k_ii|")
        a.set_ylabel(fs.axis_label("max_real_eig", UNITS, "max Re eig"))
        a.set_title(fs.run_label(v, keys, UNITS) or "all rows", fontsize=9)
        a.legend(fontsize=7, markerscale=3)
        b = axes[1, j]
        bins = np.unique(np.quantile(g.depth_mm, np.linspace(0, 1, 11)))
        idx = np.clip(np.digitize(g.depth_mm, bins[1:-1]), 0, len(bins) - 2)
        mid = 0.5 * (bins[1:] + bins[:-1])
        miss = [((eq & ~eig)[idx == i]).mean() if (idx == i).any() else np.nan for i in range(len(mid))]
        fa = [((~eq & eig)[idx == i]).mean() if (idx == i).any() else np.nan for i in range(len(mid))]
        b.plot(mid, miss, "o-", color="tab:red", label="Eq.12 stable, eig unstable")
        b.plot(mid, fa, "s-", color="tab:orange", label="Eq.12 unstable, eig stable")
        b.set_xlabel(fs.axis_label("depth_mm", UNITS, "axial depth"))
        b.set_ylabel("fraction of rows")
        b.set_ylim(0, 1)
        b.legend(fontsize=7)
    fig.suptitle(fs.with_note("Eq. 12 against the 6x6 eigenvalue check", note))
    fig.tight_layout()
    return [fs.save(fig, d / "criterion_vs_eig.png")]


def _has_tabulate() -> bool:
    try:
        import tabulate  # noqa: F401
        return True
    except ImportError:
        return False


FIGURES = {"smoke": smoke, "posture_map": posture_map, "feed_direction": feed_direction,
           "criterion_vs_eig": criterion_vs_eig}
