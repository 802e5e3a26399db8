"""Which figure the report's view opens on, from the swept parameters (the page's selectors change it;
sweep/report/view.js draws it):

- nothing swept: no figure;
- one parameter, or cases that set every other swept parameter: the headline metric against it (lines;
  markers only against a label);
- two or more on a full grid of two of them (each of at most MAX_GRID_VALUES values, each repeated, not
  drawn together with another parameter from a sample): a
  heat map of the pair with the most values (a full 2-D grid inside a larger grid counts), with facets
  over a third parameter of at most MAX_FACETS values (the case label first, else the one with the most
  values), the mean over any others, where no cell averages more than MAX_ROWS_PER_CELL rows;
- otherwise (sampled): a scatter of the two parameters coloured by the metric for two, parallel
  coordinates for more.

The metric is the first boolean headline (non-auxiliary) metric that varies (a verdict such as `stable`:
drawn as stable / unstable regions in categorical colours), else the first headline metric that varies.
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np
import pandas as pd

from ..figstyle import axis_label

MAX_FACETS = 8
MAX_GRID_VALUES = 1024  # a heat-map axis of more values is not drawn by default
MAX_ROWS_PER_CELL = 8  # a heat map whose cells would each average more rows hides the data: not the default


@dataclass
class Swept:
    name: str
    unit: str
    values: list
    numeric: bool

    def label(self) -> str:
        return axis_label(self.name, {self.name: self.unit})


def is_grid(df: pd.DataFrame, names: list[str]) -> bool:
    """Every combination of the columns' values occurs in the table."""
    n = int(np.prod([df[c].nunique(dropna=False) for c in names]))
    return n == len(df[names].drop_duplicates())


def determined(df: pd.DataFrame, name: str, by: str) -> bool:
    """Each value of `by` goes with one value of `name` (a label that only renames another parameter,
    e.g. a case per method): faceting over it would leave most panels empty."""
    return len(df[[by, name]].drop_duplicates()) == df[by].nunique()


def co_sampled(df: pd.DataFrame, name: str, names: list[str]) -> bool:
    """The parameter's values each go with one value of another parameter of many values: both are drawn
    together from a sample (tcp_x_m with tcp_y_m), so neither is a grid axis."""
    return any(o != name and df[o].nunique() > 12 and determined(df, o, name) for o in names)


def varies(s: pd.Series) -> bool:
    if s.dtype.kind == "f":
        v = s.to_numpy(float)
        fin = v[np.isfinite(v)]
        return len(np.unique(fin)) + len({str(x) for x in v[~np.isfinite(v)]}) > 1
    return s.astype(str).nunique() > 1


def default_metric(df: pd.DataFrame, headline: list[str], others: list[str]) -> str | None:
    """A yes/no verdict first (a boolean headline metric such as `stable`: the stable / unstable regions),
    else the first headline metric that varies."""
    for name in headline:
        if name in df and df[name].dtype.kind == "b" and varies(df[name]):
            return name
    for name in headline + others:
        if name in df and varies(df[name]):
            return name
    return (headline + others + ["status"])[0] if headline + others else ("status" if "status" in df else None)


def default_view(df: pd.DataFrame, swept: list[Swept], headline: list[str], others: list[str]) -> dict:
    """The view the page opens on: {kind, metric, x, y, group, facet, colour, metric2}."""
    metric = default_metric(df, headline, others)
    view = {"kind": None, "metric": metric, "x": None, "y": None, "group": None, "facet": None,
            "colour": metric, "metric2": None}
    names = [s.name for s in swept]
    if not names or not len(df):
        return view
    by_size = sorted(names, key=lambda n: -len(next(s for s in swept if s.name == n).values))
    if len(names) == 1:
        return {**view, "kind": "lines", "x": names[0]}
    if "case" in names and all(determined(df, n, "case") for n in names if n != "case"):
        return {**view, "kind": "lines", "x": "case"}  # the cases name every configuration: a value per case
    axes = [n for n in by_size if df[n].nunique() <= min(MAX_GRID_VALUES, len(df) // 2)
            and not co_sampled(df, n, names)]
    pair = next((p for p in combinations(axes, 2) if is_grid(df, list(p))), None)
    if pair is not None:
        x, y = pair
        rest = [n for n in names if n not in pair]
        # the facets: the case label where there is one (it names the configurations), else the parameter
        # with the most values that fit, so that the fewest rows are averaged per cell
        facets = sorted((n for n in rest if df[n].nunique() <= MAX_FACETS and not determined(df, n, x)
                         and not determined(df, n, y)), key=lambda n: (n != "case", -df[n].nunique()))
        facet = facets[0] if facets else None
        per_cell = df.groupby([x, y] + ([facet] if facet else []), dropna=False).size().max()
        if per_cell <= MAX_ROWS_PER_CELL:
            return {**view, "kind": "heatmap", "x": x, "y": y, "facet": facet}
    x, y = by_size[:2]
    return {**view, "kind": "scatter" if len(names) == 2 else "parallel", "x": x, "y": y}
