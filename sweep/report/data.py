"""The report's data: what the page's figure draws from (one record per column, numbers as base64 typed
arrays, categories as codes), and the facts the first screen states (what was swept, ok / not ok and why,
the headline metrics with their non-finite values counted and explained, the best rows).

Non-finite values are data: they travel unchanged in the typed arrays (IEEE inf and NaN, no JSON number),
are counted per metric with what the model says they mean (Metric.inf_means, ...), and are left out of
every scale and mean; a rank orders an inf where it belongs (beyond every finite value: a critical depth
that is inf is stable up to the search limit, the best), NaN is not ranked.

Rows whose status is not ok (diverged, joint_limit, ...) are no results: their values enter no summary, no
rank and no colour scale; the summaries say how many rows were left out and why (`not_ok_text`).
"""
from __future__ import annotations

import base64
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..figstyle import axis_label, distinct_labels, fmt_sig
from ..model import BETTER

NON_FINITE = ("inf", "-inf", "NaN")
MAX_CATEGORIES = 24  # a text metric with more distinct values is listed, not drawn


@dataclass
class Column:
    name: str
    unit: str
    role: str                      # "param" | "metric" | "status"
    categorical: bool
    auxiliary: bool = False
    doc: str = ""
    non_finite: dict = field(default_factory=dict)   # {"inf": "what it means", ...} as the model declares
    better: str = "none"   # Metric.better: "smaller" | "larger" | "zero" | "none"
    inf_at: str = ""       # Metric.inf_at: the parameter whose value an inf stands for

    def label(self) -> str:
        return axis_label(self.name, {self.name: self.unit})


def column_meta(manifest: dict) -> dict[str, dict]:
    cols = manifest.get("columns", {})
    return {c["name"]: c for role in ("params", "metrics") for c in cols.get(role, [])}


def is_categorical(s: pd.Series) -> bool:
    return s.dtype.kind not in "iuf"


def typed(values, dtype: str = "f4") -> dict:
    """A numeric array as a plotly.js-style typed array: {dtype, bdata (base64), shape}."""
    a = np.ascontiguousarray(np.asarray(values, dtype=np.dtype(dtype)))
    return {"dtype": dtype, "bdata": base64.b64encode(a.tobytes()).decode(), "shape": str(a.size)}


def categories(s: pd.Series, role: str) -> list:
    """The categories of a column in display order: false before true; a parameter's labels in the order
    of the study (its cases as written); ok first for a status; sorted otherwise (numbers by value)."""
    vals = pd.unique(s.dropna())
    if s.dtype.kind == "b":
        return [v for v in (False, True) if v in set(vals.tolist())]
    if role == "param":
        return vals.tolist()
    vals = sorted(vals.tolist(), key=lambda v: (not isinstance(v, (int, float)), v if isinstance(v, (int, float))
                                                 else str(v)))
    if role == "status" and "ok" in vals:
        vals = ["ok"] + [v for v in vals if v != "ok"]
    return vals


def category_text(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v)).lower()
    return str(v)


def non_finite_counts(values: np.ndarray) -> dict[str, int]:
    """{"inf": n, "-inf": n, "NaN": n} for the non-finite values present."""
    v = np.asarray(values, dtype=float)
    got = {"inf": int(np.isposinf(v).sum()), "-inf": int(np.isneginf(v).sum()), "NaN": int(np.isnan(v).sum())}
    return {k: n for k, n in got.items() if n}


def non_finite_text(counts: dict[str, int], meaning: dict[str, str]) -> str:
    """'12 inf (stable up to the search limit), 3 NaN'; '' where there are none."""
    return ", ".join(f"{n:,} {k}" + (f" ({meaning[k]})" if meaning.get(k) else "") for k, n in counts.items())


def columns_of(df: pd.DataFrame, manifest: dict, swept: list[str]) -> list[Column]:
    """The swept parameters (study order), then the metrics (declaration order), then the status."""
    meta = column_meta(manifest)
    out = []
    for n in swept:
        out.append(Column(n, meta.get(n, {}).get("unit", ""), "param", is_categorical(df[n]),
                          doc=meta.get(n, {}).get("doc", "")))
    for c in manifest.get("columns", {}).get("metrics", []):
        n = c["name"]
        if n not in df or n in swept:
            continue
        out.append(Column(n, c.get("unit", ""), "metric", is_categorical(df[n]), bool(c.get("auxiliary")),
                          c.get("doc", ""), dict(c.get("non_finite") or {}), better_of(c),
                          str(c.get("inf_at") or "") if c.get("inf_at") in df else ""))
    if "status" in df:
        out.append(Column("status", "", "status", True, doc="the row's status (ok, or why not)"))
    return out


def encode(df: pd.DataFrame, col: Column) -> dict | None:
    """One column for the page: numbers as float32 (inf and NaN kept), categories as uint8 codes (255:
    missing) with their labels; None for a text metric with too many distinct values to draw."""
    s = df[col.name]
    rec = {"name": col.name, "unit": col.unit, "label": col.label(), "role": col.role, "aux": col.auxiliary,
           "doc": col.doc, "means": col.non_finite, "better": col.better}
    if col.categorical:
        cats = categories(s, col.role)
        if len(cats) > MAX_CATEGORIES and col.role != "param":
            return None
        pos = {v: i for i, v in enumerate(cats)}
        codes = s.map(lambda v: pos.get(v, 255)).to_numpy(dtype=np.uint16 if len(cats) >= 255 else np.uint8)
        rec.update(kind="cat", data=typed(codes, codes.dtype.str.lstrip("<|=")), cats=[category_text(v) for v in cats])
        return rec
    v = s.to_numpy(float)
    rec.update(kind="num", data=typed(v), non_finite=non_finite_counts(v))
    if col.inf_at and np.isposinf(v).any():  # where an inf is drawn: the row's search limit
        rec.update(inf_at=col.inf_at, inf_at_data=typed(df[col.inf_at].to_numpy(float)))
    if col.role == "param":
        vals = np.unique(v[np.isfinite(v)])
        rec.update(values=vals.tolist(), ticktext=distinct_labels(vals))
    return rec


def dataset(df: pd.DataFrame, manifest: dict, swept: list[str], default: dict) -> dict:
    """Everything one figure view of the page reads: the columns and the view it opens on."""
    cols = [c for c in (encode(df, col) for col in columns_of(df, manifest, swept)) if c is not None]
    return {"n": len(df), "columns": cols, "swept": swept, "view": default}


def better_of(meta: dict) -> str:
    """A metric's declared direction from its manifest entry ("none" where a manifest records none)."""
    b = meta.get("better")
    return b if b in BETTER else "none"


def ok_rows(df: pd.DataFrame) -> pd.DataFrame:
    """The rows whose status is ok: the results (every row where the table has no status)."""
    return df[df["status"].astype(str) == "ok"] if "status" in df else df


def not_ok_text(df: pd.DataFrame) -> str:
    """'3 rows not ok left out (diverged 2, joint_limit 1)'; '' where every row is ok."""
    if "status" not in df:
        return ""
    counts = df["status"].astype(str).value_counts()
    bad = [(k, int(n)) for k, n in counts.items() if k != "ok"]
    if not bad:
        return ""
    n = sum(x for _, x in bad)
    return f"{n:,} row{'s' if n != 1 else ''} not ok left out (" + ", ".join(f"{k} {x:,}" for k, x in bad) + ")"


def headline(df: pd.DataFrame, cols: list[Column]) -> pd.DataFrame:
    """Per headline (non-auxiliary) metric over the ok rows: min, median and max of the finite values and the
    non-finite values counted with their meaning; categorical metrics as counts per category."""
    ok = ok_rows(df)
    rows = []
    for c in cols:
        if c.role != "metric" or c.auxiliary:
            continue
        rows.append(metric_facts(ok[c.name], c))
    return pd.DataFrame(rows)


def metric_facts(s: pd.Series, c: Column) -> dict:
    """min, median and max of the finite values; in `other values` the non-finite ones counted with their
    meaning, or for a categorical metric the rows per category."""
    unit = c.unit if c.unit not in ("", "-") else ""
    if c.categorical:
        counts = s.value_counts()
        text = ", ".join(f"{category_text(k)} {counts[k]:,}" for k in categories(s, c.role) if k in counts)
        return {"metric": c.name, "unit": unit, "min": "", "median": "", "max": "", "other values": text}
    v = s.to_numpy(float)
    fin = v[np.isfinite(v)]
    stats = [fmt_sig(x) for x in ((fin.min(), np.median(fin), fin.max()) if len(fin) else ())] or ["", "", ""]
    return {"metric": c.name, "unit": unit, "min": stats[0], "median": stats[1], "max": stats[2],
            "other values": non_finite_text(non_finite_counts(v), c.non_finite)}


def status_lines(df: pd.DataFrame, manifest: dict) -> tuple[int, list[tuple[str, int, str]]]:
    """(rows ok, [(status, rows, what it means where the manifest says more than the label)] for the
    others, most common first)."""
    if "status" not in df:
        return len(df), []
    counts = df["status"].astype(str).value_counts()
    doc = {k: v for k, v in manifest.get("columns", {}).get("status", {}).items() if not str(k).isdigit()}
    return int(counts.get("ok", 0)), [(k, int(n), doc.get(k, "")) for k, n in counts.items() if k != "ok"]


def rank(df: pd.DataFrame, metric: str, order: str) -> pd.DataFrame:
    """The ok rows ordered by the metric: "smaller" / "larger" first, or "zero" (closest to zero first);
    inf and -inf rank beyond every finite value where they belong, NaN is not ranked; ties keep table order."""
    ok = ok_rows(df)
    v = ok[metric]
    if v.dtype.kind not in "iuf":
        return ok.sort_values(metric, ascending=order != "larger", kind="stable")
    x = v.to_numpy(float)
    ok = ok[~np.isnan(x)]
    key = np.abs(x[~np.isnan(x)]) if order == "zero" else x[~np.isnan(x)]
    idx = np.argsort(-key if order == "larger" else key, kind="stable")
    return ok.iloc[idx]


def best_rows(df: pd.DataFrame, metric: str, order: str, k: int, columns: list[str]) -> pd.DataFrame:
    """The first k ok rows of `rank` (order "smaller", "larger" or "zero")."""
    return rank(df, metric, order).head(k)[columns]


ORDER_WORDS = {"smaller": "smallest", "larger": "largest", "zero": "closest to zero"}
