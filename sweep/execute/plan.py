"""The one plan of a run, used by `sweep run` and printed by `sweep plan` (and `sweep run --dry-run`): the
study validated and expanded, what an earlier run in the output folder contributes, the buckets of the rows
to compute with their chunk sizes (reused from the earlier run on a resume), and warnings for traps.
`sweep plan` computes and writes nothing."""
from __future__ import annotations

import json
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
from ..store.carry import kept_rows, left_view, named, read_pool, verify_carried, view_mask
from ..store.files import check_out_arg, check_out_path
from ..store.folder import Store
from ..store.growth import aside_text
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


REUSE_MAX_CHUNKS = 8  # a grow reuses an earlier chunk size (no compile) while its rows fit in this many chunks


def earlier_chunk_sizes(previous: dict | None, mode: str) -> dict[int, int]:
    """A resume keeps the earlier run's chunk sizes (bucket index -> size): the chunk boundaries must match
    the parts already written."""
    if mode != "resume":
        return {}
    return {int(k): v for k, v in (previous or {}).get("chunk_sizes", {}).items()}


def _structure(static: dict) -> str:
    return json.dumps(static, sort_keys=True, default=str)


def earlier_shapes(previous: dict | None, mode: str) -> dict[str, int]:
    """A grow: the chunk size each structure (a bucket's static values) was compiled with in the earlier run,
    so that a study grown from 4 to 8 to 16 rows runs its new rows in the compiled shape."""
    if mode != "grow":
        return {}
    return chunk_shapes(previous, [])


def chunk_shapes(previous: dict | None, buckets: list) -> dict[str, int]:
    """Structure -> the chunk size it was compiled with, over every run of the folder (the manifest's
    `chunk_shapes`, then the buckets of its last run, then `buckets`: this run's)."""
    shapes = dict((previous or {}).get("chunk_shapes") or {})
    for b in (previous or {}).get("buckets", []):
        if isinstance(b.get("static"), dict) and isinstance(b.get("chunk_size"), int) and b["chunk_size"] > 0:
            shapes[_structure(b["static"])] = b["chunk_size"]
    shapes.update({_structure(b.static): b.chunk_size for b in buckets})
    return shapes


def plan_buckets(model, table, devices, chunk: int | None, carried_ids=frozenset(),
                 earlier_sizes: dict[int, int] | None = None, shapes: dict[str, int] | None = None) -> tuple[list, list]:
    """The buckets of the rows to compute (every row not carried over from an earlier study version), each
    with its chunk size, and each bucket's shared program: the one chunk-size decision of `sweep run`,
    `sweep plan` and `--dry-run`. A resume keeps the earlier sizes (earlier_sizes); a grow without --chunk
    reuses the size a structure was compiled with (shapes) while its rows fit in REUSE_MAX_CHUNKS chunks."""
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
        compiled = (shapes or {}).get(_structure(b.static)) if chunk is None else None
        if compiled and (limit is None or compiled <= limit) and compiled % len(devices) == 0 \
                and -(-len(b.rows) // compiled) <= REUSE_MAX_CHUNKS:
            b.chunk_size = compiled
            continue
        b.chunk_size = (earlier_sizes or {}).get(b.index) or choose_chunk_size(
            len(b.rows), prog.program.bytes_per_config, budget, len(devices), chunk, limit)
    return buckets, programs


def say_kept_chunk_sizes(earlier_sizes: dict[int, int], chunk: int | None) -> None:
    if earlier_sizes and chunk is not None and any(v != chunk for v in earlier_sizes.values()):
        print(f"sweep: resuming with the chunk sizes of the earlier run {sorted(set(earlier_sizes.values()))}, "
              f"not --chunk {chunk} (chunk boundaries must match the parts already written)", file=sys.stderr)


def plan_study(study, out=None, *, overrides=None, chunk: int | None = None, device: str | None = None,
               max_rows: int | None = DEFAULT_MAX_ROWS, resume: bool | None = None, force: bool = False,
               prune: bool = False) -> dict:
    """What `sweep run` with the same arguments would do, reading the output folder and writing nothing."""
    check_chunk(chunk)
    study, table, out = prepare(study, out, max_rows=max_rows, overrides=overrides)
    model = study.model
    fingerprint = code_fingerprint(model)
    previous = Store.check(out, force)
    mode = "fresh" if force else mode_of(previous, out, study, table, fingerprint, resume, False)
    traced = trace_rows(study, len(table))
    kept, dropped, dropped_rows, carried, elsewhere = 0, 0, "", set(), 0
    if mode in ("resume", "grow"):
        store = Store(out)
        store.manifest = previous
        if mode == "grow":
            pool = read_pool(store, previous, bool(model.traces))
            mask = view_mask(pool, table, traced, bool(model.traces), study.precision)
            carried = set(pool.metrics["config_id"][mask])  # what the run's carry_over will keep
            kept = len(carried)
            gone = pool.metrics[left_view(pool, table, study.precision)].sort_values("row", kind="stable")
            dropped = len(gone)
            dropped_rows = aside_text(gone, table, [q.name for q in model.params], study.precision, prune)
            elsewhere = int((~named(pool, table, study.precision)).sum())
        else:
            old = store.load_metrics()
            kept = int(old["config_id"].isin(set(table["config_id"])).sum()) if len(old) else 0
            carried = verify_carried(store, previous).ids
            elsewhere = kept_rows(previous)
    elif force and previous is not None:
        elsewhere = kept_rows(previous)
    dev.configure(device, study.precision)
    devices = dev.select_devices(device)
    budget = dev.memory_budget_bytes(devices)
    buckets, programs = plan_buckets(model, table, devices, chunk, carried, earlier_chunk_sizes(previous, mode),
                                     earlier_shapes(previous, mode))
    rows = []
    for b, prog in zip(buckets, programs):
        per_config = prog.program.bytes_per_config
        key = dev.program_key(model.name, b.static, b.chunk_size, devices, fingerprint)
        rows.append({"index": b.index, "static": b.static, "rows": len(b.rows), "chunk_size": b.chunk_size,
                     "chunks": b.n_chunks, "bytes_per_chunk": per_config * b.chunk_size // len(devices),
                     "compiled_before": dev.compiled_before([key])[0]})
    return {"study": study.name, "model": model.name, "out": str(out), "mode": mode, "rows": len(table),
            "kept_rows": kept, "dropped_rows": dropped, "dropped_text": dropped_rows,
            "other_rows": elsewhere, "prune": prune, "force": force,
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
