"""The one plan of a run, used by `sweep run` and printed by `sweep plan` (and `sweep run --dry-run`): the
study validated and expanded, what an earlier run in the output folder contributes, the buckets of the rows
to compute with their chunk sizes (reused from the earlier run on a resume), and warnings for traps.
`sweep plan` computes and writes nothing."""
from __future__ import annotations

import math
import os
import sys
from pathlib import Path

from ..compute import devices as dev
from ..compute.batch import shared_program
from ..compute.buckets import TracedRows, choose_chunk_size, make_buckets
from ..errors import InputError, whole_number
from ..input.space import DEFAULT_MAX_ROWS, expand, table_size
from ..input.study import Study, as_study, quiet_import
from ..report.plan_text import format_plan
from ..store.carry import verify_carried
from ..store.files import check_out_arg, check_out_path
from ..store.folder import Store
from ..store.growth import dropped_text, kept_ids
from ..store.provenance import code_fingerprint
from ..store.resume import mode_of
from .progress import differing_static, shared_static

MANY_BUCKETS = 4


def default_out(study: Study) -> Path:
    return Path("results") / study.name


def trace_rows(study: Study, n: int) -> TracedRows:
    if study.traces is True:
        return TracedRows(n)
    if study.traces is False:
        return TracedRows(0)
    return TracedRows(min(int(study.traces), n))


# a table row in memory while it is built: 8 bytes per column, the config_id (a 16-character str object and
# its 64-byte text form on the way), and a copy of every column when the frame is assembled
TABLE_ROW_BYTES = 160


def available_memory_bytes() -> int | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_table_memory(study: Study, n: int) -> None:
    """Refuse, with the numbers, a table that cannot be built in this machine's memory."""
    need = n * (2 * 8 * (len(study.model.params) + 2) + TABLE_ROW_BYTES)
    avail = available_memory_bytes()
    if avail is not None and need > avail:
        raise InputError(f"{study.path}: the sweep has {n:,} rows; building its table needs about "
                         f"{need / 1e9:,.1f} GB of memory and this machine has {avail / 1e9:,.1f} GB available; "
                         f"shrink the sweep or split it into several studies")


MAX_CHUNK_ARG = 1 << 20  # --chunk: 64x the largest chunk the engine picks itself; checked before any write


def check_chunk(chunk) -> None:
    if chunk is not None:
        whole_number(chunk, "chunk", high=MAX_CHUNK_ARG, meaning="configurations per chunk")


def prepare(study, out=None, *, max_rows=DEFAULT_MAX_ROWS, overrides=None):
    """Everything about the study that can fail on bad input, before any compute or write."""
    check_out_arg(out)
    study = as_study(study, overrides)
    if max_rows is not None:
        whole_number(max_rows, "max_rows")
    n = table_size(study)
    if n <= (max_rows or DEFAULT_MAX_ROWS):
        check_table_memory(study, n)
    table = expand(study, max_rows=max_rows or DEFAULT_MAX_ROWS)
    out = check_out_path(Path(out)) if out is not None else default_out(study)
    return study, table, out


def earlier_chunk_sizes(previous: dict | None, mode: str) -> dict[int, int]:
    """A resume keeps the earlier run's chunk sizes (bucket index -> size): the chunk boundaries must match
    the parts already written."""
    if mode != "resume":
        return {}
    return {int(k): v for k, v in (previous or {}).get("chunk_sizes", {}).items()}


def plan_buckets(model, table, devices, chunk: int | None, carried_ids=frozenset(),
                 earlier_sizes: dict[int, int] | None = None) -> tuple[list, list]:
    """The buckets of the rows to compute (every row not carried over from an earlier study version), each
    with its chunk size, and each bucket's shared program: the one chunk-size decision of `sweep run`,
    `sweep plan` and `--dry-run`."""
    compute = table[~table["config_id"].isin(carried_ids)] if carried_ids else table
    buckets = make_buckets(model, compute) if len(compute) else []
    programs = [quiet_import(lambda b=b: shared_program(model, b.static, devices=devices)) for b in buckets]
    budget = dev.memory_budget_bytes(devices)
    for b, prog in zip(buckets, programs):
        limit = getattr(prog.program, "max_chunk", None)
        if chunk is not None and limit is not None and chunk > limit:
            raise InputError(f"--chunk {chunk} is above what bucket {b.index + 1} runs at once: at most {limit} "
                             f"configurations ({prog.program.info.get('max_chunk_why', 'a limit of the model')}); "
                             f"give --chunk {limit} or less")
        b.chunk_size = (earlier_sizes or {}).get(b.index) or choose_chunk_size(
            len(b.rows), prog.program.bytes_per_config, budget, len(devices), chunk, limit)
    return buckets, programs


def say_kept_chunk_sizes(earlier_sizes: dict[int, int], chunk: int | None) -> None:
    if earlier_sizes and chunk is not None and any(v != chunk for v in earlier_sizes.values()):
        print(f"sweep: resuming with the chunk sizes of the earlier run {sorted(set(earlier_sizes.values()))}, "
              f"not --chunk {chunk} (chunk boundaries must match the parts already written)", file=sys.stderr)


def plan_study(study, out=None, *, overrides=None, chunk: int | None = None, device: str | None = None,
               max_rows: int | None = DEFAULT_MAX_ROWS, resume: bool | None = None, force: bool = False) -> dict:
    """What `sweep run` with the same arguments would do, reading the output folder and writing nothing."""
    check_chunk(chunk)
    study, table, out = prepare(study, out, max_rows=max_rows, overrides=overrides)
    model = study.model
    fingerprint = code_fingerprint(model)
    previous = Store.check(out, force)
    mode = "fresh" if force else mode_of(previous, out, study, table, fingerprint, resume, False)
    traced = trace_rows(study, len(table))
    kept, dropped, dropped_rows, carried = 0, 0, "", set()
    if mode in ("resume", "grow"):
        store = Store(out)
        store.manifest = previous
        old = store.load_metrics()
        if mode == "grow":
            old_tr = store.load_traces() if model.traces else None
            tr_ids = (set(old_tr["config_id"]) if old_tr is not None else set()) if model.traces else None
            carried = kept_ids(old, tr_ids, table, traced)  # what the run's carry_over will keep
            kept = len(carried)
            dropped = int((~old["config_id"].isin(set(table["config_id"]))).sum()) if len(old) else 0
            dropped_rows = dropped_text(old, table, [q.name for q in model.params]) if len(old) else ""
        else:
            kept = int(old["config_id"].isin(set(table["config_id"])).sum()) if len(old) else 0
            carried = verify_carried(store, previous).ids
    dev.configure(device, study.precision)
    devices = dev.select_devices(device)
    budget = dev.memory_budget_bytes(devices)
    buckets, programs = plan_buckets(model, table, devices, chunk, carried, earlier_chunk_sizes(previous, mode))
    rows = []
    for b, prog in zip(buckets, programs):
        per_config = prog.program.bytes_per_config
        key = dev.program_key(model.name, b.static, b.chunk_size, devices, fingerprint)
        rows.append({"index": b.index, "static": b.static, "rows": len(b.rows), "chunk_size": b.chunk_size,
                     "chunks": b.n_chunks, "bytes_per_chunk": per_config * b.chunk_size // len(devices),
                     "compiled_before": dev.compiled_before([key])[0]})
    return {"study": study.name, "model": model.name, "out": str(out), "mode": mode, "rows": len(table),
            "kept_rows": kept, "dropped_rows": dropped, "dropped_text": dropped_rows,
            "overrides": list(study.overrides), "traced_rows": len(traced),
            "device": dev.describe(devices), "budget_bytes": budget, "buckets": rows,
            "differing": differing_static(buckets), "shared": shared_static(buckets),
            "warnings": study_warnings(study, table, buckets)}


def study_warnings(study, table, buckets) -> list[str]:
    """The plan's warnings (the engine's traps, then the model's own): `sweep plan` and `sweep run` print them.
    They are of the whole table: buckets that leave out the rows an earlier version keeps are made again."""
    if sum(len(b.rows) for b in buckets) < len(table):
        buckets = make_buckets(study.model, table)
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


def plan_text(study, out=None, **kw) -> str:
    return format_plan(plan_study(study, None if out is None else Path(out), **kw))
