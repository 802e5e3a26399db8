"""The tune figures: loss over steps per restart (loss.png), and the traces at the start and the best
parameters against the target (fit.png)."""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from .spec import TuneSpec


def loss_figure(path: Path, hist: pd.DataFrame, objective: str) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for r, g in hist.groupby("restart"):
        ax.semilogy(g["step"], g["loss"], label=f"restart {r}")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title(f"{objective}: loss over steps")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fit_figure(path: Path, channels, time: str | None, fitted: dict, initial: dict, target: dict | None) -> None:
    """One panel per channel; the x axis is the time channel (the sample index where the model has none)."""
    import matplotlib.pyplot as plt

    x = (lambda traces: traces[time]) if time else (lambda traces: range(len(traces[channels[0]])))
    fig, axes = plt.subplots(len(channels), 1, figsize=(7, 2.8 * len(channels)), squeeze=False)
    for ax, c in zip(axes[:, 0], channels):
        if target is not None:
            ax.plot(x(fitted), target[c], "k-", lw=2.5, alpha=0.4, label="target")
        ax.plot(x(initial), initial[c], "C1--", lw=1, label="initial")
        ax.plot(x(fitted), fitted[c], "C0-", lw=1.2, label="fitted")
        ax.set_ylabel(c)
        ax.legend(fontsize=8)
    axes[-1, 0].set_xlabel(time or "sample")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def tune_figures(fig_dir: Path, hist: pd.DataFrame, spec: TuneSpec, time: str | None, fitted: dict,
                 initial: dict, target: dict | None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    fig_dir.mkdir(parents=True, exist_ok=True)
    loss_figure(fig_dir / "loss.png", hist, spec.objective)
    fit_figure(fig_dir / "fit.png", spec.channels, time, fitted, initial, target)
