"""What growing a changed study keeps, computes and drops, said the same way by `sweep plan` and `sweep run`.

A row of the earlier version is kept when its config_id is still in the table and, where the new study
records its traces, the earlier run has them too (sweep/store/carry.py `carry_over` keeps exactly these);
the other rows of the table are computed; earlier rows whose config_id left the table are dropped."""
from __future__ import annotations

import json

import pandas as pd

MAX_LISTED = 5


def grow_line(kept: int, dropped: int, compute: int) -> str:
    return (f"{kept:,} rows kept (same config_id), {dropped:,} rows no longer in the study dropped, "
            f"{compute:,} to compute")


def kept_ids(old: pd.DataFrame, old_trace_ids: set | None, table: pd.DataFrame, traced_rows) -> set:
    """config_ids of the earlier rows a grow keeps (old_trace_ids: None for a model without traces)."""
    if not len(old):
        return set()
    ids = set(old["config_id"]) & set(table["config_id"])
    if old_trace_ids is not None:
        want = {table["config_id"].iat[r] for r in traced_rows}
        ids -= want - old_trace_ids
    return ids


def _text(v) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    return v if isinstance(v, str) else json.dumps(v, default=str)


def dropped_text(old: pd.DataFrame, table: pd.DataFrame, params: list[str]) -> str:
    """Names the earlier rows no longer in the study: the parameter values that left it, and the first rows
    by their earlier row number and swept values."""
    gone = old[~old["config_id"].isin(set(table["config_id"]))]
    if not len(gone):
        return ""
    cols = [p for p in params if p in old and p in table]
    parts = []
    for p in cols:
        left = [v for v in pd.unique(gone[p]) if v not in set(table[p])]
        if left:
            parts.append(f"{p} = {', '.join(_text(v) for v in left[:MAX_LISTED])}"
                         + (f" (+{len(left) - MAX_LISTED} more)" if len(left) > MAX_LISTED else ""))
    swept = [p for p in cols if old[p].nunique() > 1] or cols[:3]
    rows = [f"row {int(r['row'])} ({', '.join(f'{p}={_text(r[p])}' for p in swept)})"
            for _, r in gone.head(MAX_LISTED).iterrows()]
    more = f", and {len(gone) - MAX_LISTED:,} more" if len(gone) > MAX_LISTED else ""
    why = f"values no longer in the study: {'; '.join(parts)}. " if parts else ""
    return f"{len(gone):,} rows of the earlier run are dropped: {why}Rows: {'; '.join(rows)}{more}"
