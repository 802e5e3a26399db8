"""What growing a changed study takes into its view, computes and sets aside, said the same way by `sweep plan`
and `sweep run`.

A row of the folder is in the new view when its config_id is in the table, in the study's precision, and,
where the new study records its traces, with traces (sweep/store/carry.py `view_mask`); the other rows of the
table are computed; the earlier view's rows the table no longer names are set aside: kept on disk (deleted
only with --prune) and taken back, without a recompute, by a study that names them again."""
from __future__ import annotations

import json

import pandas as pd

MAX_LISTED = 5


def grow_line(kept: int, aside: int, compute: int, prune: bool = False) -> str:
    gone = "deleted (--prune)" if prune else "set aside (kept in the folder)"
    return (f"{kept:,} rows kept (same config_id), {aside:,} rows no longer in the study {gone}, "
            f"{compute:,} to compute")


def _key(v):
    """A value as a hashable key: lists (vector parameters) by their JSON text."""
    return json.dumps(v, default=str) if isinstance(v, (list, dict)) else v


def _text(v) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    return v if isinstance(v, str) else json.dumps(v, default=str)


def aside_text(gone: pd.DataFrame | None, table: pd.DataFrame, params: list[str], precision: str,
               prune: bool = False) -> str:
    """Names the earlier view's rows no longer in the study: the parameter values that left it, and the first
    rows by their earlier row number and swept values."""
    if gone is None or not len(gone):
        return ""
    cols = [p for p in params if p in gone and p in table]
    parts, leaving = [], set()
    for p in cols:
        now = {_key(v) for v in table[p]}
        left = list(dict.fromkeys(_key(v) for v in gone[p] if _key(v) not in now))
        if left:
            leaving.add(p)
            parts.append(f"{p} = {', '.join(_text(v) for v in left[:MAX_LISTED])}"
                         + (f" (+{len(left) - MAX_LISTED} more)" if len(left) > MAX_LISTED else ""))
    if "precision" in gone and (gone["precision"] != precision).any():
        parts.append(f"precision = {', '.join(sorted(set(gone['precision']) - {precision}))} (this study computes "
                     f"{precision}: a row's precision is part of its identity)")
    swept = [p for p in cols if p in leaving or gone[p].map(_key).nunique() > 1] or cols[:3]
    rows = [f"row {int(r['row'])} ({', '.join(f'{p}={_text(r[p])}' for p in swept)})"
            for _, r in gone.head(MAX_LISTED).iterrows()]
    more = f", and {len(gone) - MAX_LISTED:,} more" if len(gone) > MAX_LISTED else ""
    why = f"values no longer in the study: {'; '.join(parts)}. " if parts else ""
    fate = "are deleted (--prune)" if prune else \
        "stay in the folder, out of this study's view (a study that names them again shows them, no recompute)"
    return f"{len(gone):,} rows of the earlier run {fate}: {why}Rows: {'; '.join(rows)}{more}"


def folder_line(p: dict) -> str:
    """The plan's line on the rows the folder holds outside the study's view after the run ('' for none)."""
    n = p.get("other_rows", 0)
    if not n:
        return ""
    if p.get("force"):
        return f"--force deletes all rows of the folder, those of this study and {n:,} rows of other studies"
    if p.get("prune"):
        return f"--prune deletes {n:,} rows of other studies (other values or precision) kept in the folder"
    return (f"{n:,} rows of other studies (other values or precision) stay in the folder, out of this view "
            f"(--prune deletes them)")
