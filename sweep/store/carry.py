"""The rows an earlier run in the folder gives this one, and the rows the folder keeps for other studies.

A folder keeps every row it ever computed, identified by (config_id, precision). The manifest's `chunks`
are the current study's view; its `kept` parts hold the rows that the current study does not name (another
study version's values, the other precision). A grow (`carry_over`) reads them all (the pool: the view's
done chunks and the kept parts, each verified), then writes
- the rows the new table names, in its precision and with the traces it wants, into carried parts (the
  row numbers of the new table): the new view, computed no more;
- every other row into kept parts, unchanged (unless --prune: then they are not written and their files go).
Nothing of the earlier run is deleted before the new manifest lists the new parts. A resume verifies the
carried parts of its own study version and passes the kept parts on. In the engine's code fingerprint.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..compute.buckets import TracedRows
from .folder import Store
from .parts import _read_verified, ids_digest

CARRY_CHUNK = 65536
DEFAULT_PRECISION = "float32"


@dataclass
class Carried:
    chunks: dict = field(default_factory=dict)  # manifest entries of the carried parts (the view)
    ids: set = field(default_factory=set)
    ids_digests: dict = field(default_factory=dict)  # part name -> digest of its config_ids (chunk_ids)
    kept: dict = field(default_factory=dict)  # manifest entries of the kept parts (not in the view)
    kept_rows: int = 0
    aside: pd.DataFrame | None = None  # the earlier view's rows that leave it (for the grow's line)
    pruned: int = 0  # rows --prune deletes
    repairs: list = field(default_factory=list)

    @property
    def set_aside(self) -> int:
        return 0 if self.aside is None else len(self.aside)


def _carried_name(gen: int, c: int) -> str:
    return f"k{gen:03d}-c{c:05d}"


def manifest_precision(m: dict | None) -> str:
    """The precision of a manifest's study (float32 where the study did not say)."""
    m = m or {}
    eff = (m.get("study") or {}).get("effective") or {}
    return m.get("precision") or eff.get("precision") or DEFAULT_PRECISION


def kept_rows(m: dict) -> int:
    return sum(e.get("rows", 0) for e in (m.get("kept") or {}).values())


def verify_carried(store: Store, previous: dict, prune: bool = False) -> Carried:
    """Resume: the carried parts of the current study version, verified (damaged ones are recomputed); the
    kept parts passed on as they are (prune: dropped, their files deleted once the new manifest is in place)."""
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
    digests = previous.get("chunk_ids") or {}
    for name, entry in (previous.get("kept") or {}).items():
        if prune:
            out.pruned += entry.get("rows", 0)
        elif name in digests:
            out.kept[name] = entry
            out.ids_digests[name] = digests[name]
            out.kept_rows += entry.get("rows", 0)
    return out


@dataclass
class Pool:
    """Every verified row of an earlier run's folder: metrics (with `precision` and the part it came
    from, `_part`), their traces, and which parts could not be read."""
    metrics: pd.DataFrame
    traces: pd.DataFrame | None
    repairs: list


def read_pool(store: Store, previous: dict, has_traces: bool) -> Pool:
    """The view's done chunks, then the kept parts; a row found twice (the same config_id and precision:
    a row computed again for its traces) is taken once, with traces before without, the view before kept."""
    default = manifest_precision(previous)
    frames, traces, repairs = [], [], []
    sections = [("chunks", previous.get("chunks") or {}), ("kept", previous.get("kept") or {})]
    for order, (section, entries) in enumerate(sections):
        kept = section == "kept"
        for name, entry in sorted(entries.items()):
            if not isinstance(entry, dict) or entry.get("state") != "done":
                continue
            parts = entry.get("parts") or {}
            table, problem = _read_verified(store.part("metrics", name, kept), parts.get("metrics"))
            if problem is None:
                ids = table.column("config_id").to_pylist() if "config_id" in table.column_names else []
                problem = store.ids_problem(name, ids)
            tr = None
            if problem is None and has_traces and parts.get("traces"):
                tr, problem = _read_verified(store.part("traces", name, kept), parts["traces"])
                problem = problem and f"traces part {problem}"
            if problem:
                what = "a chunk of the earlier version" if section == "chunks" else "kept rows of another study"
                repairs.append(f"{name}: {problem} ({what}), its rows recomputed where this study names them")
                continue
            df = table.to_pandas()
            df["precision"] = entry.get("precision") or default
            df["_part"], df["_order"] = name, order
            frames.append(df)
            if tr is not None and tr.num_rows:
                t = tr.to_pandas()
                t["precision"], t["_part"] = df["precision"].iat[0] if len(df) else default, name
                traces.append(t)
    if not frames:
        return Pool(pd.DataFrame(columns=["config_id", "row", "precision", "_part", "_order"]), None, repairs)
    metrics = pd.concat(frames, ignore_index=True)
    tr = pd.concat(traces, ignore_index=True) if traces else None
    has = set(zip(tr["config_id"], tr["_part"])) if tr is not None else set()
    metrics["_traced"] = [(c, p) in has for c, p in zip(metrics["config_id"], metrics["_part"])]
    metrics = metrics.sort_values(["_traced", "_order"], ascending=[False, True], kind="stable")
    metrics = metrics.drop_duplicates(["config_id", "precision"], keep="first").sort_index()
    if tr is not None:
        chosen = set(zip(metrics["config_id"], metrics["_part"]))
        tr = tr[[(c, p) in chosen for c, p in zip(tr["config_id"], tr["_part"])]]
    return Pool(metrics.reset_index(drop=True), tr, repairs)


def view_mask(pool: Pool, table: pd.DataFrame, trace_rows: TracedRows, has_traces: bool,
              precision: str) -> np.ndarray:
    """Which pool rows the new study's view takes: its config_ids in its precision, with traces where it
    wants them (a row without them is computed again; the earlier one stays kept until then)."""
    m = pool.metrics
    mask = (m["precision"] == precision).to_numpy() & m["config_id"].isin(set(table["config_id"])).to_numpy()
    if has_traces:
        want = {table["config_id"].iat[r] for r in trace_rows}
        mask &= ~(m["config_id"].isin(want).to_numpy() & ~m["_traced"].to_numpy(dtype=bool))
    return mask


def left_view(pool: Pool, table: pd.DataFrame, precision: str) -> np.ndarray:
    """The earlier view's rows that the new study does not name (other values, the other precision): set aside.
    (A row it names but computes again for its traces is not among them.)"""
    return (pool.metrics["_order"] == 0).to_numpy() & ~named(pool, table, precision)


def named(pool: Pool, table: pd.DataFrame, precision: str) -> np.ndarray:
    """The pool rows the study names: its config_ids in its precision."""
    m = pool.metrics
    return (m["precision"] == precision).to_numpy() & m["config_id"].isin(set(table["config_id"])).to_numpy()


def _plain_rows(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=[c for c in ("precision", "_part", "_order", "_traced") if c in df])


def _write(store: Store, pool: Pool, rows: pd.DataFrame, name: str, new_row: dict | None,
           traced: set | None = None) -> tuple[dict, list]:  # new_row None: a kept part (kept/)
    """One part of pool rows (new_row: their row numbers in the new table; None: kept as they are). traced:
    the config_ids whose traces the new view wants (None: all that the rows have)."""
    part = _plain_rows(rows).reset_index(drop=True)
    tr = None
    if pool.traces is not None:
        sel = {(c, p) for c, p in zip(rows["config_id"], rows["_part"]) if traced is None or c in traced}
        tr = pool.traces[[(c, p) in sel for c, p in zip(pool.traces["config_id"], pool.traces["_part"])]].copy()
        tr = _plain_rows(tr)
        if new_row is not None:
            tr["row"] = tr["config_id"].map(new_row).astype(np.int64)
        tr = tr.sort_values(["row", "step"]).reset_index(drop=True) if len(tr) else None
    return store.write_parts(name, part, tr, kept=new_row is None), list(part["config_id"])


def carry_over(store: Store, previous: dict, table: pd.DataFrame, trace_rows: TracedRows, has_traces: bool,
               gen: int, precision: str, prune: bool = False) -> Carried:
    """Grow: the new view's rows into carried parts (row numbers of the new table), every other row into kept
    parts (prune: left out), before anything of the earlier run is deleted."""
    out = Carried()
    pool = read_pool(store, previous, has_traces)
    out.repairs = pool.repairs
    if not len(pool.metrics):
        return out
    mask = view_mask(pool, table, trace_rows, has_traces, precision)
    aside = pool.metrics[left_view(pool, table, precision)].sort_values("row", kind="stable")
    out.aside = aside.drop(columns=[c for c in aside if c.startswith("_")])
    new_row = dict(zip(table["config_id"], table["row"]))
    view = pool.metrics[mask].copy()
    view["row"] = view["config_id"].map(new_row).astype(np.int64)
    view = view.sort_values("row")
    # the view keeps the traces of the rows it traces; a row it does not trace comes without them
    traced = {table["config_id"].iat[r] for r in trace_rows} if has_traces else set()
    c = 0
    for start in range(0, len(view), CARRY_CHUNK):
        rows, name = view.iloc[start:start + CARRY_CHUNK], _carried_name(gen, c)
        parts, ids = _write(store, pool, rows, name, new_row, traced)
        out.chunks[name] = {"bucket": None, "carried": True, "from_version": gen - 1, "rows": len(rows),
                            "state": "done", "parts": parts, "precision": precision}
        out.ids |= set(ids)
        out.ids_digests[name] = ids_digest(ids)
        c += 1
    rest = pool.metrics[~mask]
    if prune:
        out.pruned = len(rest)
        return out
    for p, group in rest.groupby("precision", sort=True):
        for start in range(0, len(group), CARRY_CHUNK):
            rows, name = group.iloc[start:start + CARRY_CHUNK], _carried_name(gen, c)
            parts, ids = _write(store, pool, rows, name, None)
            out.kept[name] = {"bucket": None, "kept": True, "rows": len(rows), "state": "done", "parts": parts,
                              "precision": str(p)}
            out.ids_digests[name] = ids_digest(ids)
            out.kept_rows += len(rows)
            c += 1
    return out


def settle_kept(store: Store, view_ids: set, precision: str, gen: int) -> list[str]:
    """After a run: kept rows of this precision that the view now holds (computed again for their traces)
    are removed from the kept parts, so that no row is on disk twice. Returns the part files to delete
    (the manifest no longer lists them)."""
    m = store.manifest
    kept = m.get("kept") or {}
    names = [n for n, e in kept.items() if (e.get("precision") or manifest_precision(m)) == precision]
    old, taken = [], {int(n.split("-c")[1]) for n in kept if n.startswith(f"k{gen:03d}-")} | \
        {int(n.split("-c")[1]) for n in m["chunks"] if n.startswith(f"k{gen:03d}-")}
    for name in names:
        entry = kept[name]
        table, problem = _read_verified(store.part("metrics", name, True), entry["parts"]["metrics"])
        if problem or not (set(table.column("config_id").to_pylist()) & view_ids):
            continue
        df = table.to_pandas()
        df = df[~df["config_id"].isin(view_ids)]
        tr = None
        if entry["parts"].get("traces"):
            ttable, problem = _read_verified(store.part("traces", name, True), entry["parts"]["traces"])
            if problem:
                continue
            t = ttable.to_pandas()
            tr = t[t["config_id"].isin(set(df["config_id"]))].reset_index(drop=True)
        old += [(store.part(k, name, True), rec) for k, rec in entry["parts"].items() if rec]
        del kept[name]
        m["chunk_ids"].pop(name, None)
        if len(df):
            c = max(taken, default=-1) + 1
            taken.add(c)
            new = _carried_name(gen, c)
            parts = store.write_parts(new, df.reset_index(drop=True), tr if tr is not None and len(tr) else None,
                                      kept=True)
            kept[new] = {**entry, "rows": len(df), "parts": parts}
            m["chunk_ids"][new] = ids_digest(df["config_id"])
    m["kept"] = kept
    return old

