"""The report's default figure of one metric against the swept parameters, as a plotly.js figure (data and
layout, plain JSON; the page draws it in the browser: hover shows each point's values, zoom and pan work,
no image is rendered here).

Which figure, by the swept parameters:
- one: the metric against it (a line; a log axis where positive values span more than two decades);
- two on a full grid: lines per value of the parameter with fewer values when it has at most 8 values or
  either is not numeric, else a heat map (the mean over other varying columns, if any);
- two not on a grid (sampled): a scatter of the two, coloured by the metric;
- more: parallel coordinates (one vertical axis per parameter and one for the metric, each scaled to
  [0, 1]; at most MAX_PARALLEL_LINES rows drawn, said in the title).
A positive colour field spanning more than REPORT_LOG_DECADES decades is coloured by its log10 (colour bar
ticks at the powers of ten). Numeric arrays travel as base64 float32 (plotly.js typed arrays), so a
figure of 10^5 cells costs kilobytes of text, not megabytes, and no per-value formatting.
"""
from __future__ import annotations

import base64
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .figstyle import SEQUENTIAL_SPAN, axis_label, spans_decades

# The report's default figures switch to a log colour scale above two decades of positive data (the model
# figures' own threshold is figstyle.LOG_DECADES).
REPORT_LOG_DECADES = 2.0
MAX_PARALLEL_LINES = 2000
MAX_GROUPS = 8
MAX_LOG_TICKS = 8
COLOUR_LEVELS = 16  # parallel coordinates: rows drawn in this many colour bands
SCALE = "Viridis"
WIDTH, HEIGHT = 560, 380


@dataclass
class Swept:
    name: str
    unit: str
    values: list
    numeric: bool

    def label(self) -> str:
        return axis_label(self.name, {self.name: self.unit})


def typed(values) -> dict:
    """A numeric array as a plotly.js typed array (float32; NaN is a gap)."""
    a = np.ascontiguousarray(np.asarray(values, dtype=np.float32))
    return {"dtype": "f4", "bdata": base64.b64encode(a.tobytes()).decode(), "shape": ",".join(map(str, a.shape))}


def colour_field(values: np.ndarray, label: str) -> tuple[np.ndarray, dict]:
    """(values to colour by, colour bar): log10 of the values where they are positive and span more than
    REPORT_LOG_DECADES decades, the values themselves otherwise."""
    v = np.asarray(values, dtype=float)
    if not spans_decades(v, REPORT_LOG_DECADES):
        return v, {"title": {"text": label, "side": "right"}}
    with np.errstate(all="ignore"):
        lg = np.log10(np.where(v > 0, v, np.nan))
    lo, hi = math.floor(np.nanmin(lg)), math.ceil(np.nanmax(lg))
    ticks = list(range(lo, hi + 1, max(1, -(-(hi - lo) // MAX_LOG_TICKS))))
    return lg, {"title": {"text": f"{label} (log scale)", "side": "right"}, "tickvals": ticks,
                "ticktext": [f"1e{k}" for k in ticks]}


def group_colours(values: list, numeric: bool) -> dict:
    """One colour per value of a grouping parameter, the same in every figure of the report: along the
    sequential map for ordered values (never a cyclic one), a categorical palette otherwise."""
    from plotly.colors import qualitative, sample_colorscale

    n = len(values)
    if not numeric:
        pal = qualitative.D3
        return {v: pal[i % len(pal)] for i, v in enumerate(values)}
    lo, hi = SEQUENTIAL_SPAN
    pos = [lo + (hi - lo) * (i / (n - 1) if n > 1 else 0.5) for i in range(n)]
    return dict(zip(values, sample_colorscale(SCALE, pos)))


def axis_values(df: pd.DataFrame, s: Swept) -> np.ndarray:
    if s.numeric:
        return df[s.name].to_numpy(float)
    pos = {v: i for i, v in enumerate(s.values)}
    return df[s.name].map(pos).to_numpy(float)


def _axis(s: Swept) -> dict:
    ax = {"title": {"text": s.label()}}
    if not s.numeric:
        ax.update(tickmode="array", tickvals=list(range(len(s.values))), ticktext=[str(v)[:16] for v in s.values])
    elif all(v > 0 for v in s.values) and s.values[-1] / s.values[0] > 100:
        ax["type"] = "log"
    return ax


def is_grid(df: pd.DataFrame, swept: list[Swept]) -> bool:
    return int(np.prod([len(s.values) for s in swept])) == len(df.drop_duplicates([s.name for s in swept]))


@dataclass
class FigurePlan:
    """How every metric of one table is drawn (the kind depends on the swept parameters only), with the
    per-row work (orders, groups, grid cells, scaled axes) done once for all metrics."""
    kind: str
    swept: list[Swept]
    x: Swept
    xs: np.ndarray                         # x of every row (a non-numeric parameter: its value's position)
    g: Swept | None = None
    gs: np.ndarray | None = None           # scatter: the second parameter of every row
    order: np.ndarray | None = None        # line: rows sorted along x
    groups: list | None = None             # grouped lines: (value, rows sorted along x) per group value
    cells: np.ndarray | None = None        # heat map: cell of each row (g index * nx + x index)
    cell_rows: np.ndarray | None = None    # heat map: rows per cell
    shape: tuple[int, int] | None = None   # heat map: (ng, nx)
    ticks: tuple | None = None             # heat map: (x values, g values)
    picked: np.ndarray | None = None       # parallel: the rows drawn
    scaled: np.ndarray | None = None       # parallel: the drawn rows' parameter axes scaled to [0, 1]


def plan_figures(df: pd.DataFrame, swept: list[Swept]) -> FigurePlan | None:
    if not swept or not len(df):
        return None
    if len(swept) == 1:
        x = swept[0]
        xs = axis_values(df, x)
        return FigurePlan("line", swept, x, xs, order=np.argsort(xs, kind="stable"))
    if len(swept) == 2 and not is_grid(df, swept):
        x, g = swept
        return FigurePlan("scatter", swept, x, axis_values(df, x), g, axis_values(df, g))
    if len(swept) == 2:
        x, g = sorted(swept, key=lambda s: -len(s.values))
        xs = axis_values(df, x)
        if len(g.values) <= MAX_GROUPS or not (x.numeric and g.numeric):
            gcol = df[g.name].to_numpy()
            groups = []
            for gv in g.values:
                sel = np.flatnonzero(gcol == gv)
                groups.append((gv, sel[np.argsort(xs[sel], kind="stable")]))
            return FigurePlan("line", swept, x, xs, g, groups=groups)
        xi, xu = pd.factorize(df[x.name], sort=True)
        gi, gu = pd.factorize(df[g.name], sort=True)
        cells = gi * len(xu) + xi
        return FigurePlan("heatmap", swept, x, xs, g, cells=cells, shape=(len(gu), len(xu)),
                          cell_rows=np.bincount(cells, minlength=len(gu) * len(xu)),
                          ticks=(np.asarray(xu, dtype=float), np.asarray(gu, dtype=float)))
    step = max(1, -(-len(df) // MAX_PARALLEL_LINES))
    picked = np.arange(0, len(df), step)
    return FigurePlan("parallel", swept, swept[0], axis_values(df, swept[0]), picked=picked,
                      scaled=np.stack([_unit_scale(axis_values(df, s))[picked] for s in swept], axis=1))


def _unit_scale(c: np.ndarray) -> np.ndarray:
    lo, hi = np.nanmin(c), np.nanmax(c)
    return (c - lo) / (hi - lo) if hi > lo else np.full_like(c, 0.5)


def metric_figure(plan: FigurePlan | None, df: pd.DataFrame, metric: str, munit: str) -> dict | None:
    """The plotly figure of one metric, or None if it is constant, all NaN or non-numeric, or nothing is
    swept."""
    y = df[metric].to_numpy(float) if df[metric].dtype.kind in "biuf" else None
    if plan is None or y is None:
        return None
    finite = np.isfinite(y)
    if not finite.any() or np.min(y[finite]) == np.max(y[finite]):
        return None
    # inf, -inf and NaN are data (an infinite critical depth: stable up to the search limit), but not
    # drawable: the finite points are drawn, the rest counted in the title, and scales see finite values only
    skipped = non_finite_note(y)
    y = np.where(finite, y, np.nan)
    ylab = axis_label(metric, {metric: munit})
    draw = {"line": _lines if plan.groups is not None else _line, "scatter": _scatter, "heatmap": _heatmap,
            "parallel": _parallel}[plan.kind]
    data, layout = draw(plan, df, y, ylab)
    note = layout.pop("note", "") + skipped
    layout = {"title": {"text": metric + note, "font": {"size": 13}}, "width": WIDTH, "height": HEIGHT,
              "margin": {"l": 60, "r": 20, "t": 40, "b": 55}, "template": "simple_white", **layout}
    return {"data": data, "layout": layout}


def non_finite_note(y: np.ndarray) -> str:
    """' (2 inf, 1 NaN not drawn)' for the non-finite values of y, '' where all are finite."""
    counts = [(int(np.isposinf(y).sum()), "inf"), (int(np.isneginf(y).sum()), "-inf"), (int(np.isnan(y).sum()), "NaN")]
    said = [f"{n:,} {what}" for n, what in counts if n]
    return f" ({', '.join(said)} not drawn)" if said else ""


def _line(plan: FigurePlan, df, y, ylab):
    data = [{"type": "scatter", "mode": "lines+markers", "x": typed(plan.xs[plan.order]), "y": typed(y[plan.order]),
             "marker": {"size": 5}, "name": ylab}]
    return data, {"xaxis": _axis(plan.x), "yaxis": {"title": {"text": ylab}}}


def _scatter(plan: FigurePlan, df, y, ylab):
    x, z = plan.x, plan.g
    c, bar = colour_field(y, ylab)
    data = [{"type": "scatter", "mode": "markers", "x": typed(plan.xs), "y": typed(plan.gs),
             "marker": {"size": 6, "color": typed(c), "colorscale": SCALE, "showscale": True, "colorbar": bar},
             "customdata": typed(y),
             "hovertemplate": f"{x.name} %{{x}}<br>{z.name} %{{y}}<br>{ylab} %{{customdata:.6g}}<extra></extra>"}]
    return data, {"xaxis": _axis(x), "yaxis": _axis(z)}


def _lines(plan: FigurePlan, df, y, ylab):
    g = plan.g
    colours = group_colours(g.values, g.numeric)
    data = [{"type": "scatter", "mode": "lines+markers", "x": typed(plan.xs[rows]), "y": typed(y[rows]),
             "name": f"{gv:g}" if g.numeric else str(gv), "line": {"color": colours[gv], "width": 1.5},
             "marker": {"size": 5, "color": colours[gv]}} for gv, rows in plan.groups]
    return data, {"xaxis": _axis(plan.x), "yaxis": {"title": {"text": ylab}},
                  "legend": {"title": {"text": g.label()}, "font": {"size": 10}}}


def _heatmap(plan: FigurePlan, df, y, ylab):
    """The mean of the metric per cell (NaN rows left out; a cell without a finite value is blank)."""
    fin = np.isfinite(y)
    n_cells = plan.shape[0] * plan.shape[1]
    if fin.all():
        sums, counts = np.bincount(plan.cells, weights=y, minlength=n_cells), plan.cell_rows
    else:
        sums = np.bincount(plan.cells[fin], weights=y[fin], minlength=n_cells)
        counts = np.bincount(plan.cells[fin], minlength=n_cells)
    with np.errstate(all="ignore"):
        mean = np.where(counts > 0, sums / counts, np.nan).reshape(plan.shape)
    z, bar = colour_field(mean, ylab)
    xv, gv = plan.ticks
    data = [{"type": "heatmap", "x": typed(xv), "y": typed(gv), "z": typed(z), "colorscale": SCALE, "colorbar": bar,
             "hovertemplate": f"{plan.x.name} %{{x}}<br>{plan.g.name} %{{y}}<br>colour %{{z:.4g}}<extra></extra>"}]
    return data, {"xaxis": {"title": {"text": plan.x.label()}}, "yaxis": {"title": {"text": plan.g.label()}}}


def _parallel(plan: FigurePlan, df, y, ylab):
    """Parallel coordinates as plain line traces (SVG, drawn without WebGL): rows in COLOUR_LEVELS colour
    bands, each band one trace of NaN-separated polylines, and an invisible marker trace carrying the colour
    bar."""
    picked = plan.picked
    rows = np.c_[plan.scaled, _unit_scale(y)[picked]]
    cval, bar = colour_field(y, ylab)
    cval = cval[picked]
    finite = np.isfinite(cval)
    lo, hi = (float(np.nanmin(cval)), float(np.nanmax(cval))) if finite.any() else (0.0, 1.0)
    with np.errstate(all="ignore"):
        band = np.clip(((cval - lo) / ((hi - lo) or 1.0) * COLOUR_LEVELS), 0, COLOUR_LEVELS - 1)
    band = np.where(finite, np.nan_to_num(band).astype(int), -1)
    from plotly.colors import sample_colorscale

    colours = sample_colorscale(SCALE, [(k + 0.5) / COLOUR_LEVELS for k in range(COLOUR_LEVELS)])
    n_axes = rows.shape[1]
    xs_one = np.r_[np.arange(n_axes, dtype=float), np.nan]
    data = []
    for k, colour in [(-1, "rgb(180,180,180)")] + list(enumerate(colours)):
        mine = rows[band == k]
        if len(mine):
            data.append({"type": "scatter", "mode": "lines", "x": typed(np.tile(xs_one, len(mine))),
                         "y": typed(np.c_[mine, np.full(len(mine), np.nan)].ravel()), "opacity": 0.6,
                         "line": {"color": colour, "width": 0.7}, "hoverinfo": "skip", "showlegend": False})
    data.append({"type": "scatter", "mode": "markers", "x": [0], "y": [0], "hoverinfo": "skip", "showlegend": False,
                 "marker": {"size": 1, "color": [lo], "cmin": lo, "cmax": hi, "opacity": 0, "colorscale": SCALE,
                            "showscale": True, "colorbar": bar}})
    labels = [s.label() for s in plan.swept] + [ylab]
    note = f" ({len(picked):,} of {len(df):,} rows shown)" if len(picked) < len(df) else ""
    return data, {"note": note,
                  "xaxis": {"tickmode": "array", "tickvals": list(range(n_axes)), "ticktext": labels, "tickangle": -20,
                            "showgrid": True, "gridcolor": "#222", "range": [-0.1, n_axes - 0.9], "zeroline": False},
                  "yaxis": {"tickmode": "array", "tickvals": [0, 1], "ticktext": ["min", "max"],
                            "range": [-0.05, 1.05]}}
