"""`sweep plan studies/x.toml` (and `sweep run --dry-run`): what a run would do, without computing or
writing anything: rows, buckets with their static values, chunk sizes, device memory, programs compiled
before on this machine, what an earlier run in the output folder contributes, and warnings for traps."""
from __future__ import annotations

import math
from pathlib import Path

from ..compute import devices as dev
from ..store.growth import dropped_text, grow_line, kept_ids
from ..compute.plan import choose_chunk_size, make_buckets
from .progress import differing_static, shared_static
from ..store.provenance import code_fingerprint
from ..store.resume import mode_of
from ..input.space import DEFAULT_MAX_ROWS
from ..store.folder import Store
from ..input.study import quiet_import

MANY_BUCKETS = 4


def plan_study(study, out=None, *, overrides=None, chunk: int | None = None, device: str | None = None,
               max_rows: int | None = DEFAULT_MAX_ROWS, resume: bool | None = None, force: bool = False) -> dict:
    from ..api import prepare, trace_rows

    study, table, out = prepare(study, out, max_rows=max_rows, overrides=overrides)
    model = study.model
    fingerprint = code_fingerprint(model)
    previous = Store.check(out, force)
    mode = "fresh" if force else mode_of(previous, out, study, table, fingerprint, resume, False)
    kept, dropped, dropped_rows = 0, 0, ""
    if mode in ("resume", "grow"):
        store = Store(out)
        store.manifest = previous
        old = store.load_metrics()
        if mode == "grow":
            old_tr = store.load_traces() if model.traces else None
            tr_ids = (set(old_tr["config_id"]) if old_tr is not None else set()) if model.traces else None
            kept = len(kept_ids(old, tr_ids, table, trace_rows(study, len(table))))
            dropped = int((~old["config_id"].isin(set(table["config_id"]))).sum()) if len(old) else 0
            dropped_rows = dropped_text(old, table, [q.name for q in model.params]) if len(old) else ""
        else:
            kept = int(old["config_id"].isin(set(table["config_id"])).sum()) if len(old) else 0
    dev.configure(device, study.precision)
    devices = dev.select_devices(device)
    budget = dev.memory_budget_bytes(devices)
    buckets = make_buckets(model, table)
    rows = []
    for b in buckets:
        prog = quiet_import(model.build, dict(b.static))
        b.chunk_size = choose_chunk_size(len(b.rows), prog.bytes_per_config, budget, len(devices), chunk)
        key = dev.program_key(model.name, b.static, b.chunk_size, devices, fingerprint)
        rows.append({"index": b.index, "static": b.static, "rows": len(b.rows), "chunk_size": b.chunk_size,
                     "chunks": b.n_chunks, "bytes_per_chunk": prog.bytes_per_config * b.chunk_size // len(devices),
                     "compiled_before": dev.compiled_before([key])[0]})
    warnings = study_warnings(study, table, buckets)
    return {"study": study.name, "model": model.name, "out": str(out), "mode": mode, "rows": len(table),
            "kept_rows": kept, "dropped_rows": dropped, "dropped_text": dropped_rows,
            "overrides": list(study.overrides), "traced_rows": len(trace_rows(study, len(table))),
            "device": dev.describe(devices), "budget_bytes": budget, "buckets": rows,
            "differing": differing_static(buckets), "shared": shared_static(buckets), "warnings": warnings}


def study_warnings(study, table, buckets) -> list[str]:
    """The plan's warnings (the engine's traps, then the model's own): `sweep plan` and `sweep run` print them."""
    return trap_warnings(study, table, buckets) + [str(w) for w in (study.model.plan_warnings(table) or [])]


def trap_warnings(study, table, buckets) -> list[str]:
    out = []
    model = study.model
    if len(buckets) >= MANY_BUCKETS:
        for p in model.params:
            if p.static and p.kind in ("int", "float") and table[p.name].nunique() >= MANY_BUCKETS:
                out.append(f"{p.name} is a static (structural) parameter: its {table[p.name].nunique()} values "
                           f"make {table[p.name].nunique()} buckets, each compiled separately; sweep fewer "
                           f"values, or make it traced in the model if it does not change the structure")
    if study.sample is not None:
        for name, r in study.sample.ranges.items():
            if r.choices is None and not r.log and r.low and r.low > 0 and r.high / r.low >= 1000:
                out.append(f"[sample.ranges] {name} = [{r.low:g}, {r.high:g}] spans {math.log10(r.high / r.low):.0f} "
                           f"decades on a linear scale: almost every sample lands in the top decade; "
                           f"add log = true")
    return out


def _mib(n: int) -> str:
    return f"{n / 2**20:,.1f} MiB"


def format_plan(p: dict) -> str:
    d = p["device"]
    done = "already complete, nothing to compute" if p["kept_rows"] == p["rows"] else \
        f"resume: {p['kept_rows']:,} rows already done"
    mode = {"fresh": "a fresh run", "resume": done,
            "grow": "the study changed: " + grow_line(p["kept_rows"], p.get("dropped_rows", 0),
                                                      p["rows"] - p["kept_rows"])}[p["mode"]]
    lines = [f"study     {p['study']} (model {p['model']}) -> {p['out']}: {mode}",
             f"rows      {p['rows']:,} ({p['traced_rows']:,} with traces) in {len(p['buckets'])} bucket{'s' if len(p['buckets']) != 1 else ''}"
             + (f"; overrides: {' '.join(p['overrides'])}" if p["overrides"] else ""),
             f"device    {d['count']}x {d['platform']} ({d['kind']}), memory budget {_mib(p['budget_bytes'])} "
             f"per device per chunk"]
    if p.get("dropped_text"):
        lines.append(f"dropped   {p['dropped_text']}")
    if p["shared"]:
        lines.append(f"structure {p['shared']}")
    hits = sum(b["compiled_before"] for b in p["buckets"])
    lines.append(f"compile   {hits} of {len(p['buckets'])} bucket programs were compiled before on this machine "
                 f"(the persistent cache should hit)")
    lines.append("bucket  rows      chunk  chunks  memory/chunk  cached  " + ", ".join(p["differing"]))
    for b in p["buckets"]:
        vals = ", ".join(f"{k}={b['static'].get(k)}" for k in p["differing"])
        lines.append(f"{b['index'] + 1:>6}  {b['rows']:>8,}  {b['chunk_size']:>5}  {b['chunks']:>6}  "
                     f"{_mib(b['bytes_per_chunk']):>12}  {'yes' if b['compiled_before'] else 'no':>6}  {vals}")
    for w in p["warnings"]:
        lines.append(f"warning   {w}")
    if not p["warnings"]:
        lines.append("warnings  none")
    return "\n".join(lines)


def plan_text(study, out=None, **kw) -> str:
    return format_plan(plan_study(study, None if out is None else Path(out), **kw))
