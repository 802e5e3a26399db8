"""Figures of the oscillator studies: fn(out_dir, metrics, traces) -> [png paths] (the model's registry).
Conventions (legend units, colours per value, shown-runs notes): sweep/figstyle.py."""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from sweep import figstyle as fs
from . import MODEL

UNITS = fs.units_of(MODEL)
T = MODEL.time_trace
SWEPT = ("omega_rad_s", "zeta", "n_steps")


def response(out_dir, metrics, traces):
    """x(t) of the traced rows, and the RK4 error |x_final - x_exact| against zeta (log scale)."""
    d = fs.fig_dir(out_dir)
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    names = fs.varying(metrics, SWEPT) or list(SWEPT)
    steps_colours = fs.value_colours(metrics["n_steps"], "plasma")
    if traces is not None and len(traces):
        by_row = metrics.set_index("row")
        shown = by_row.loc[list(dict.fromkeys(traces["row"]))]
        # colour: the first parameter that varies among the traced rows; line style: the next one
        keys = fs.varying(shown, SWEPT)
        ckey, skey = (keys + [None, None])[:2]
        colours = fs.value_colours(metrics[ckey], "plasma" if ckey == "n_steps" else None) if ckey else {}
        styles = fs.linestyles(metrics[skey]) if skey else {}
        for row, tr in traces.groupby("row"):
            m = by_row.loc[row]
            ax[0].plot(tr[T], tr["x_m"], lw=1, color=fs.colour_of(colours, m[ckey]) if ckey else "C0",
                       ls=styles[m[skey]] if skey else "-", label=fs.run_label(m, names, UNITS))
        ax[0].legend(fontsize=6)
        ax[0].set_title(fs.with_note("x(t)", fs.shown_note(len(shown), len(metrics))), fontsize=9)
    ax[0].set_xlabel(fs.axis_label(T, UNITS, "t"))
    ax[0].set_ylabel(fs.axis_label("x_m", UNITS, "x"))
    ok, note = fs.ok_rows(metrics)
    err = np.abs(ok["x_final_m"] - ok["x_exact_m"]).clip(lower=1e-12)
    for n, g in ok.assign(err=err).groupby("n_steps"):
        ax[1].semilogy(g["zeta"], g["err"], "o", ms=3, color=fs.colour_of(steps_colours, n),
                       label=fs.with_unit("n_steps", n, UNITS))
    ax[1].set_xlabel(fs.axis_label("zeta", UNITS, "damping ratio zeta"))
    ax[1].set_ylabel(fs.axis_label("x_final_m", UNITS, "|x_final - x_exact|"))
    ax[1].set_title(fs.with_note("RK4 error at the end (floored at 1e-12)", note), fontsize=9)
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    return [fs.save(fig, d / "response.png", dpi=100)]


FIGURES = {"response": response}
