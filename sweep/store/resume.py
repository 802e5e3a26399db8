"""What an earlier run in the output folder means for this one: start fresh, resume, or grow.

- resume: the same study (content hash), table and code: chunks whose parts verify are kept.
- grow: the same study name and model, a changed study: every row whose config_id is still in the table
  (and has its traces where the new study wants them) is carried over into `carried` parts; only the
  other rows are planned and computed. The manifest lists every study version.
- refused: another code fingerprint (unless allowed), another study or model in the folder, ids of another
  config_id scheme (its rows cannot be matched to this table's).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import InputError
from ..compute.plan import TracedRows, chunk_name
from .provenance import differences
from ..input.space import CONFIG_ID_SCHEME
from .folder import Store
from .parts import ids_digest, table_hash

CARRY_CHUNK = 65536


@dataclass
class Carried:
    chunks: dict = field(default_factory=dict)  # manifest entries of the carried parts
    ids: set = field(default_factory=set)
    ids_digests: dict = field(default_factory=dict)  # chunk name -> digest of its config_ids (chunk_ids)
    dropped: int = 0  # rows of the earlier version no longer in the study
    repairs: list = field(default_factory=list)


def mode_of(previous: dict | None, out: Path, study, table: pd.DataFrame, fingerprint: dict,
            resume: bool | None, allow_changed_code: bool) -> str:
    """'fresh', 'resume' or 'grow'; an InputError where the folder must not be used.

    resume=None: whatever the folder holds (nothing: fresh; this study: resume; a changed version: grow).
    resume=True (`--resume`): only 'resume'; False: only 'fresh'. Anything else is an error, before any
    compute or write."""
    if previous is None:
        if resume is True:
            raise InputError(f"--resume: output directory {str(out)!r} holds no earlier run to resume; check "
                             f"--out, or leave out --resume to start a fresh run")
        return "fresh"
    if resume is False:
        raise InputError(f"output directory {str(out)!r} holds an earlier run of this study; resume it "
                         f"(resume=None or True), choose another out, or pass force=True to start afresh")
    prev_study = previous["study"]
    if prev_study.get("name") != study.name or previous.get("model") != study.model.name:
        raise InputError(f"output directory {str(out)!r} holds results of study {prev_study.get('name')!r} "
                         f"(model {previous.get('model')!r}), not of {study.name!r} (model "
                         f"{study.model.name!r}); choose another --out, or pass --force to discard them")
    scheme = previous.get("config_id_scheme")
    if scheme != CONFIG_ID_SCHEME:
        which = "no scheme recorded: the sha256 ids of earlier engines" if scheme is None else f"scheme {scheme!r}"
        raise InputError(f"output directory {str(out)!r} holds results written by an engine with another "
                         f"config_id scheme ({which}; this engine writes scheme {CONFIG_ID_SCHEME}), so its rows "
                         f"cannot be matched to this study's configurations: rerun with --force to discard them "
                         f"and start afresh, or choose a new --out")
    changed = differences(previous["fingerprint"], fingerprint)
    if changed and not allow_changed_code:
        raise InputError(f"output directory {str(out)!r} holds rows computed under other code or packages: "
                         f"{'; '.join(changed)}. Resuming would mix rows of two computations in one table: "
                         f"rerun afresh with --force, choose another --out, or pass --allow-changed-code to "
                         f"resume anyway (the manifest then records both)")
    same = prev_study.get("sha256") == study.sha256 and previous["table_hash"] == table_hash(table["config_id"])
    if not same and resume is True:
        raise InputError(f"--resume: the study changed since the run in {str(out)!r} (another version of "
                         f"{study.name!r}), so there is nothing to resume; leave out --resume to keep its rows "
                         f"whose config_id is unchanged and compute the new ones, or pass --force to recompute all")
    return "resume" if same else "grow"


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


def reconcile(store: Store, buckets: list, table: pd.DataFrame, trace_rows: TracedRows, has_traces: bool,
              prev_chunks: dict) -> tuple[dict, dict, list[str], list[Path]]:
    """Per planned chunk: done (its parts verified) or pending. Returns the manifest's chunks, the digest of
    each chunk's config_ids (the manifest's chunk_ids), one line per repair, and the files to delete once the
    new manifest is written (never before: until then the earlier manifest may still need them)."""
    chunks, chunk_ids, repairs, delete = {}, {}, [], []
    ids = table["config_id"].to_numpy(dtype=object)
    for b in buckets:
        for c in range(b.n_chunks):
            name, rows = chunk_name(b.index, c), b.chunk_rows(c)
            cids = ids[rows].tolist()
            chunk_ids[name] = ids_digest(cids)
            tids = ids[rows[trace_rows.mask(rows)]].tolist() if has_traces else []
            entry = prev_chunks.get(name) if isinstance(prev_chunks.get(name), dict) else None
            check = store.verify_chunk(name, entry, cids, tids)
            new = {"bucket": b.index, "rows": len(rows)}
            if check.done:
                keep = {k: v for k, v in (entry or {}).items() if k not in ("bucket", "rows", "state", "parts")}
                new.update(keep, state="done", parts=check.parts)
            else:
                if check.problem:
                    repairs.append(f"{name}: {check.problem}, recomputed")
                delete += [store.part(k, name) for k in ("metrics", "traces")]
                new["state"] = "pending"
            chunks[name] = new
    return chunks, chunk_ids, repairs, delete
