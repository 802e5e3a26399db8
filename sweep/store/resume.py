"""What an earlier run in the output folder means for this one: start fresh, resume, or grow.

- resume: the same study (content hash), table and code: chunks whose parts verify are kept; the folder's
  kept rows (of other studies) are passed on.
- grow: the same study name and model, a changed study (other values, precision, traces): the folder's rows
  the new study names (config_id and precision; with traces where it wants them) become its view, written
  into `carried` parts, and every other row into kept parts (sweep/store/carry.py); only the rows it lacks
  are planned and computed. The manifest lists every study version.
- refused: another code fingerprint (unless allowed), another study or model in the folder, ids of another
  config_id scheme (its rows cannot be matched to this table's).
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from ..compute.buckets import TracedRows, chunk_name
from ..errors import InputError
from ..input.space import CONFIG_ID_SCHEME
from .folder import Store
from .parts import ids_digest, table_hash
from .provenance import differences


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
