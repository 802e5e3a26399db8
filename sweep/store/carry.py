"""The rows an earlier run in the folder gives this one: a grow writes the earlier version's rows that the
changed study still has into carried parts (their row numbers those of the new table); a resume verifies
the carried parts of its own study version. In the engine's code fingerprint: it writes row values."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..compute.buckets import TracedRows
from .folder import Store
from .parts import ids_digest


CARRY_CHUNK = 65536

@dataclass
class Carried:
    chunks: dict = field(default_factory=dict)  # manifest entries of the carried parts
    ids: set = field(default_factory=set)
    ids_digests: dict = field(default_factory=dict)  # chunk name -> digest of its config_ids (chunk_ids)
    dropped: int = 0  # rows of the earlier version no longer in the study
    repairs: list = field(default_factory=list)

def _carried_name(gen: int, c: int) -> str:
    return f"k{gen:03d}-c{c:05d}"

def verify_carried(store: Store, previous: dict) -> Carried:
    """Resume: the carried parts of the current study version, verified; damaged ones are recomputed."""
    out = Carried()
    for name, entry in previous["chunks"].items():
        if not (isinstance(entry, dict) and entry.get("carried")):
            continue
        problem = store.part_problem(name, entry)
        if problem:
            out.repairs.append(f"{name}: carried {problem}, its rows recomputed")
            continue
        ids = store.part_ids(name)
        out.chunks[name] = entry
        out.ids |= set(ids)
        out.ids_digests[name] = ids_digest(ids)
    return out

def carry_over(store: Store, previous: dict, table: pd.DataFrame, trace_rows: TracedRows, has_traces: bool,
               gen: int) -> Carried:
    """Grow: write the rows of the earlier version that the new table still has into carried parts
    (row numbers of the new table), before anything of the earlier run is deleted."""
    out = Carried()
    old = store.load_metrics()
    if not len(old):
        return out
    old_tr = store.load_traces() if has_traces else None
    new_row = dict(zip(table["config_id"], table["row"]))
    keep = old[old["config_id"].isin(new_row)].copy()
    out.dropped = len(old) - len(keep)
    if has_traces:
        want = {table["config_id"].iat[r] for r in trace_rows}
        have = set(old_tr["config_id"]) if old_tr is not None else set()
        keep = keep[~keep["config_id"].isin(want - have)]
    keep["row"] = keep["config_id"].map(new_row).astype(np.int64)
    keep = keep.sort_values("row").reset_index(drop=True)
    traces = None
    if has_traces and old_tr is not None:
        want_ids = set(keep["config_id"]) & {table["config_id"].iat[r] for r in trace_rows}
        traces = old_tr[old_tr["config_id"].isin(want_ids)].copy()
        traces["row"] = traces["config_id"].map(new_row).astype(np.int64)
    for c, start in enumerate(range(0, len(keep), CARRY_CHUNK)):
        part = keep.iloc[start:start + CARRY_CHUNK].reset_index(drop=True)
        tr = None
        if traces is not None:
            tr = traces[traces["config_id"].isin(set(part["config_id"]))]
            tr = tr.sort_values(["row", "step"]).reset_index(drop=True)
        name = _carried_name(gen, c)
        parts = store.write_parts(name, part, tr)
        out.chunks[name] = {"bucket": None, "carried": True, "from_version": gen - 1, "rows": len(part),
                            "state": "done", "parts": parts}
        out.ids |= set(part["config_id"])
        out.ids_digests[name] = ids_digest(part["config_id"])
    return out
