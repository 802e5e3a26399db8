"""The tune figures, drawn from what the output folder holds (the manifest, history.parquet and
traces.parquet), so `sweep report` can redraw them: loss.png (loss over steps per restart, the best point
marked, the steps skipped for a non-finite loss counted), path.png (each tuned parameter over steps per restart, its bounds and the
target value), fit.png (the traces at the start and at the best loss against the target)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..figstyle import axis_label, save


def _has_unit(unit) -> bool:
    return bool(unit) and unit != "-"


def loss_unit(manifest: dict) -> str:
    """The loss's unit: the square of the channels' unit (one unit for all, else none)."""
    units = manifest["tune"].get("units", {})
    found = {units.get(c, "") for c in manifest["tune"]["channels"]}
    unit = found.pop() if len(found) == 1 else ""
    return f"{unit}²" if _has_unit(unit) else ""


def units(manifest: dict) -> dict[str, str]:
    """{name: unit} of the tuned parameters, the trace channels and the loss."""
    t = manifest["tune"]
    return {**t.get("units", {}), **{p["name"]: p.get("unit", "") for p in t.get("params", [])},
            "loss": loss_unit(manifest)}


def loss_figure(path: Path, hist: pd.DataFrame, manifest: dict) -> None:
    import matplotlib.pyplot as plt

    u = units(manifest)
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for r, g in hist.groupby("restart"):
        ax.plot(g["step"], g["loss"].where(np.isfinite(g["loss"]) & (g["loss"] > 0)), label=f"restart {r}")
    finite = hist[np.isfinite(hist["loss"]) & (hist["loss"] > 0)]
    if len(finite):
        ax.set_yscale("log")
        b = finite.loc[finite["loss"].idxmin()]
        ax.plot([b["step"]], [b["loss"]], "k*", ms=10, label=f"best {b['loss']:.4g} (step {int(b['step'])})")
    skipped = int(hist["skipped"].astype(bool).sum())
    note = f"; {skipped} skipped steps (non-finite) not drawn" if skipped else ""
    ax.set_xlabel("step")
    ax.set_ylabel(axis_label("loss", u))
    ax.set_title(f"{manifest['tune']['objective']}: loss over steps{note}", fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save(fig, path, dpi=110)  # never through a link or over a file it did not draw


def path_figure(path: Path, hist: pd.DataFrame, manifest: dict) -> None:
    import matplotlib.pyplot as plt

    u = units(manifest)
    params = manifest["tune"]["params"]
    target = manifest["tune"].get("target")
    fig, axes = plt.subplots(len(params), 1, figsize=(6.5, 2.6 * len(params) + 0.6), squeeze=False)
    for ax, p in zip(axes[:, 0], params):
        n = p["name"]
        for r, g in hist.groupby("restart"):
            ax.plot(g["step"], g[n], label=f"restart {r}")
        for b in (p["low"], p["high"]):
            ax.axhline(b, color="0.6", ls=":", lw=1)
        if isinstance(target, dict) and n in target:
            ax.axhline(float(target[n]), color="k", ls="--", lw=1, label=f"target {float(target[n]):g}")
        if p.get("log"):
            ax.set_yscale("log")
        ax.set_ylabel(axis_label(n, u))
        ax.legend(fontsize=7)
    axes[-1, 0].set_xlabel("step")
    axes[0, 0].set_title("parameter path (dotted: the bounds)", fontsize=10)
    fig.tight_layout()
    save(fig, path, dpi=110)  # never through a link or over a file it did not draw


def fit_figure(path: Path, traces: dict, manifest: dict) -> None:
    """One panel per channel against the time channel (the sample index where the model has none)."""
    import matplotlib.pyplot as plt

    u = units(manifest)
    channels, time = manifest["tune"]["channels"], manifest["tune"].get("time")
    fig, axes = plt.subplots(len(channels), 1, figsize=(7, 2.8 * len(channels) + 0.4), squeeze=False)
    styles = {"target": dict(color="k", lw=2.5, alpha=0.4), "initial": dict(color="C1", ls="--", lw=1),
              "best": dict(color="C0", lw=1.2)}
    for ax, c in zip(axes[:, 0], channels):
        for curve in ("target", "initial", "best"):
            tr = traces.get(curve)
            if not tr or c not in tr:
                continue
            x = traces.get("best", tr).get(time) if time else None
            x = np.arange(len(tr[c])) if x is None else x
            ax.plot(x, tr[c], label="best (fitted)" if curve == "best" else curve, **styles[curve])
        ax.set_ylabel(axis_label(c, u))
        ax.legend(fontsize=8)
    axes[-1, 0].set_xlabel(axis_label(time, u) if time else "sample")
    fig.tight_layout()
    save(fig, path, dpi=110)  # never through a link or over a file it did not draw


def tune_figures(fig_dir: Path, manifest: dict, hist: pd.DataFrame, traces: dict) -> list[str]:
    """Draw the figures the data allows into fig_dir; returns their file names."""
    import matplotlib

    matplotlib.use("Agg")
    fig_dir.mkdir(parents=True, exist_ok=True)
    drawn = []
    if len(hist):
        loss_figure(fig_dir / "loss.png", hist, manifest)
        path_figure(fig_dir / "path.png", hist, manifest)
        drawn += ["loss.png", "path.png"]
    if traces:
        fit_figure(fig_dir / "fit.png", traces, manifest)
        drawn.append("fit.png")
    return drawn
