"""Figure conventions for models' figure functions (the built-in models use them; so does the report's
colour scale).

- Legend entries name the parameter and its unit (`damping = 5 N·m·s/rad, wind_speed = -5 m/s`); units come
  from the model's Param / Metric declarations.
- A value of a parameter has one colour in every figure of a study: the colours are computed from the
  study's whole metrics table (not from the rows one figure happens to draw). Ordered (numeric) values take a
  sequential map, unordered ones (labels, variants) a categorical one; never a cyclic map.
- A positive colour field spanning more than LOG_DECADES decades gets a log scale.
- A figure that draws only some of the study's runs says so in its title ("8 of 64 runs shown").
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np
import pandas as pd

LOG_DECADES = 1.5
SEQUENTIAL_SPAN = (0.0, 0.85)  # of a sequential map: its lightest end is hard to see on white
LINESTYLES = ("-", "--", "-.", ":", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 3)))


def _mpl():
    """matplotlib with the Agg backend, imported on first use (the rules above need no matplotlib, and its
    import costs a few tenths of a second)."""
    import matplotlib

    matplotlib.use("Agg")
    return matplotlib


def units_of(model) -> dict[str, str]:
    """{name: unit} of every parameter, metric and trace channel a model declares ('-' kept as '-')."""
    out = {}
    for group in (model.params, model.metrics, model.traces):
        for x in group:
            out.setdefault(x.name, x.unit)
    return out


def _has_unit(unit: str | None) -> bool:
    return bool(unit) and unit != "-"


def fmt_value(v) -> str:
    """A parameter value for a label: numbers in %g, vectors as (a, b, c), a JSON list string decoded."""
    if isinstance(v, str):
        s = v.strip()
        if s.startswith("["):
            try:
                return fmt_value(json.loads(s))
            except ValueError:
                return v
        return v
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v)).lower()
    if isinstance(v, (list, tuple, np.ndarray)):
        return "(" + ", ".join(fmt_value(x) for x in v) + ")"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return f"{float(v) + 0.0:g}"  # + 0.0: no "-0"
    return str(v)


def fmt_sig(x: float, digits: int = 4) -> str:
    """x to `digits` significant figures, trailing zeros dropped: positional between 1e-4 and 1e6
    (12500, 0.00125), else 1.25e-7; 'inf', '-inf', 'NaN' as such."""
    x = float(x) + 0.0
    if not math.isfinite(x):
        return "NaN" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if x == 0 or 1e-4 <= abs(x) < 1e6:
        r = float(f"{x:.{digits}g}")
        return np.format_float_positional(r, trim="-")
    m, e = f"{x:.{digits - 1}e}".split("e")
    m = m.rstrip("0").rstrip(".")
    return f"{m}e{int(e)}"


def distinct_labels(values, max_digits: int = 8) -> list[str]:
    """Labels for sorted numbers: 4 significant figures, trailing zeros dropped, more where needed to tell
    them apart: [0.1, 0.2, 0.25] -> ['0.1', '0.2', '0.25'], [135, 1/3] -> ['135', '0.3333'],
    [1.0001, 1.0002] -> ['1.0001', '1.0002']; never an SI prefix (a degree stays a degree)."""
    v = [float(x) + 0.0 for x in values]
    for p in range(4, max_digits + 1):
        out = [fmt_sig(x, p) for x in v]
        if len(set(out)) == len(set(v)):
            return out
    return [repr(x) for x in v]


def with_unit(name: str, value, units: Mapping[str, str]) -> str:
    """`name = value unit` (no unit for a dimensionless one)."""
    unit = units.get(name, "")
    return f"{name} = {fmt_value(value)}" + (f" {unit}" if _has_unit(unit) else "")


def axis_label(name: str, units: Mapping[str, str], text: str | None = None) -> str:
    """`text [unit]` for an axis or a colour bar (text defaults to the name)."""
    unit = units.get(name, "")
    return (text or name) + (f" [{unit}]" if _has_unit(unit) else "")


def run_label(row, names: Iterable[str], units: Mapping[str, str]) -> str:
    """Legend entry of one run: its case label (if any) and `name = value unit` of each name."""
    parts = [with_unit(k, row[k], units) for k in names if k in row and k != "case"]
    case = row["case"] if "case" in row and isinstance(row["case"], str) and row["case"] else ""
    if case:
        return f"{case}; {', '.join(parts)}" if parts else case
    return ", ".join(parts)


def varying(metrics: pd.DataFrame, candidates: Iterable[str]) -> list[str]:
    """The candidates that take more than one value in the table, in the given order."""
    return [k for k in candidates if k in metrics and metrics[k].astype(str).nunique() > 1]


def is_ordered(values: pd.Series) -> bool:
    return values.dtype.kind in "iuf"


def value_colours(values: pd.Series, cmap: str | None = None) -> dict:
    """{value: RGBA} over every value of one parameter in the study's table: a sequential map by rank for
    ordered values, a categorical map in order of first appearance for unordered ones."""
    if is_ordered(values):
        uniq = sorted(pd.unique(values.dropna()).tolist())
        cm = _mpl().colormaps[cmap or "viridis"]
        lo, hi = SEQUENTIAL_SPAN
        n = len(uniq)
        return {v: cm(lo + (hi - lo) * (i / (n - 1) if n > 1 else 0.5)) for i, v in enumerate(uniq)}
    uniq = list(dict.fromkeys(values.astype(str).tolist()))
    cm = _mpl().colormaps[cmap or ("tab10" if len(uniq) <= 10 else "tab20")]
    return {v: cm(i % cm.N) for i, v in enumerate(uniq)}


def colour_of(colours: Mapping, value):
    """The colour of one value in a value_colours map (unordered values are keyed by their text)."""
    if value in colours:
        return colours[value]
    return colours[str(value)]


def linestyles(values: pd.Series) -> dict:
    """{value: line style} over the sorted (or first-seen) values of a second distinguishing parameter."""
    uniq = sorted(pd.unique(values.dropna()).tolist()) if is_ordered(values) else \
        list(dict.fromkeys(values.astype(str).tolist()))
    return {v: LINESTYLES[i % len(LINESTYLES)] for i, v in enumerate(uniq)}


def spans_decades(values, decades: float = LOG_DECADES) -> bool:
    """True where the finite values are all > 0 and span more than `decades` decades."""
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    return bool(len(v)) and v.min() > 0 and math.log10(v.max() / v.min()) > decades


def colour_norm(values, vmin: float | None = None, vmax: float | None = None, decades: float = LOG_DECADES):
    """LogNorm where the finite values are positive and span more than `decades` decades, else a linear
    Normalize. vmin/vmax (None: the data's) bound the scale; a log scale starts at the smallest value where
    vmin is not positive."""
    from matplotlib.colors import LogNorm, Normalize

    _mpl()
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    lo = float(vmin) if vmin is not None else (float(v.min()) if len(v) else 0.0)
    hi = float(vmax) if vmax is not None else (float(v.max()) if len(v) else 1.0)
    if spans_decades(v, decades):
        lo = lo if lo > 0 else float(v.min())
        if hi > lo:
            return LogNorm(lo, hi)
    return Normalize(lo, hi if hi > lo else lo + 1.0)


def discrete_colours(values, cmap: str = "viridis"):
    """(colormap, norm, ticks) for a field that takes a few discrete ordered values (e.g. tool angles): one
    colour per value along a sequential map, a colour bar with one tick per value."""
    uniq = np.unique(np.asarray(values, dtype=float)[np.isfinite(np.asarray(values, dtype=float))])
    if not len(uniq):
        uniq = np.array([0.0])
    from matplotlib.colors import BoundaryNorm, ListedColormap

    cm = _mpl().colormaps[cmap]
    lo, hi = SEQUENTIAL_SPAN
    n = len(uniq)
    listed = ListedColormap([cm(lo + (hi - lo) * (i / (n - 1) if n > 1 else 0.5)) for i in range(n)])
    mids = (uniq[1:] + uniq[:-1]) / 2
    step = (uniq[-1] - uniq[0]) / max(1, n - 1) or 1.0
    bounds = np.r_[uniq[0] - step / 2, mids, uniq[-1] + step / 2]
    return listed, BoundaryNorm(bounds, n), uniq


def shown_note(n_shown: int, n_total: int, what: str = "runs") -> str:
    """'8 of 64 runs shown' where a figure draws only some runs, '' where it draws all."""
    return "" if n_shown >= n_total else f"{n_shown} of {n_total} {what} shown"


def with_note(title: str, *notes: str) -> str:
    notes = [n for n in notes if n]
    return f"{title} ({'; '.join(notes)})" if notes else title


def traced_note(metrics: pd.DataFrame, traces: pd.DataFrame | None) -> str:
    """The shown-runs note of a figure of the traces: how many of the study's runs have traces."""
    n = 0 if traces is None or not len(traces) else int(traces["config_id"].nunique())
    return shown_note(n, len(metrics))


def ok_rows(metrics: pd.DataFrame) -> tuple[pd.DataFrame, str]:
    """The rows whose status is ok, and the note a figure drawing only those carries."""
    ok = metrics[metrics["status"].astype(str) == "ok"]
    return ok, shown_note(len(ok), len(metrics), "runs (status ok)")


def fig_dir(out_dir) -> Path:
    d = Path(out_dir) / "figures"
    d.mkdir(parents=True, exist_ok=True)
    return d


def save(fig, path: Path, dpi: int = 110) -> Path:
    """Draw fig into path as a new file renamed into place (sweep.store.files.replace_bytes): never through a
    link, a hard link or a folder swapped for a link; an OSError names what is refused."""
    import io

    import matplotlib.pyplot as plt

    from .store.files import FIGURE_MARK, replace_bytes

    _mpl()
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format=fmt, dpi=dpi, bbox_inches="tight",
                    metadata={"Software": FIGURE_MARK} if fmt == "png" else None)
    finally:
        plt.close(fig)
    replace_bytes(path, buf.getvalue())
    return path
