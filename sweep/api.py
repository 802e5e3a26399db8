"""`sweep.run(study)`: plan, execute and store a study; returns the metrics table."""
from __future__ import annotations

import importlib
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from . import devices as dev
from .errors import InputError
from .plan import chunk_name, choose_chunk_size, make_buckets
from .space import DEFAULT_MAX_ROWS, expand
from .store import FORMAT, Store, git_commit, now, table_hash
from .study import Study, load_study


def default_out(study: Study) -> Path:
    return Path("results") / study.name


def trace_rows(study: Study, n: int) -> set[int]:
    if study.traces is True:
        return set(range(n))
    if study.traces is False:
        return set()
    return set(range(min(int(study.traces), n)))


def prepare(study_path, out=None, *, force=False, max_rows=DEFAULT_MAX_ROWS):
    """Everything that can fail on bad input, before any compute or write."""
    study = load_study(study_path)
    if max_rows is not None and (not isinstance(max_rows, int) or max_rows < 1):
        raise InputError(f"max_rows = {max_rows!r} must be a positive integer")
    table = expand(study, max_rows=max_rows or DEFAULT_MAX_ROWS)
    out = Path(out) if out is not None else default_out(study)
    previous = Store.check(out, study.sha256, table_hash(table["config_id"]), force)
    return study, table, out, previous


@dataclass
class RunContext:
    """A planned run: validated study and table, the store (manifest written), buckets with chunk sizes."""

    study: Study
    table: pd.DataFrame
    store: Store
    buckets: list
    devices: list
    trace_rows: set
    programs: list
    t_start: float
    totals: dict = field(default_factory=lambda: {"rows_new": 0, "rows_resumed": 0, "compile_s": 0.0,
                                                   "run_s": 0.0})

    def pending(self) -> list[tuple]:
        """(bucket, chunk index) of every chunk whose metrics part is not written yet."""
        return [(b, c) for b in self.buckets for c in range(b.n_chunks)
                if not self.store.is_done(chunk_name(b.index, c))]


def start(study_path, out=None, *, resume: bool | None = None, force: bool = False, chunk: int | None = None,
          device: str | None = None, max_rows: int | None = DEFAULT_MAX_ROWS) -> RunContext:
    """Validate everything, choose chunk sizes, write the manifest. Nothing is computed yet."""
    t_start = time.perf_counter()
    if chunk is not None and (not isinstance(chunk, int) or chunk < 1):
        raise InputError(f"chunk = {chunk!r} must be a positive integer (configurations per chunk)")
    study, table, out, previous = prepare(study_path, out, force=force, max_rows=max_rows)
    if previous is not None and resume is False:
        raise InputError(f"output directory {str(out)!r} holds an earlier run of this study; resume it "
                         f"(--resume), choose another --out, or pass --force to start afresh")
    dev.configure(device, study.precision)
    devices = dev.select_devices(device)
    store = Store(out)
    if force:
        store.reset()
    model = study.model
    buckets = make_buckets(model, table)
    programs = [model.build(dict(b.static)) for b in buckets]
    prev_sizes = {int(k): v for k, v in (previous or {}).get("chunk_sizes", {}).items()}
    budget = dev.memory_budget_bytes(devices)
    if prev_sizes and chunk is not None and any(v != chunk for v in prev_sizes.values()):
        print(f"sweep: resuming with the chunk sizes of the earlier run {sorted(set(prev_sizes.values()))}, "
              f"not --chunk {chunk} (chunk boundaries must match the parts already written)", file=sys.stderr)
    for b, prog in zip(buckets, programs):
        b.chunk_size = prev_sizes.get(b.index) or choose_chunk_size(
            len(b.rows), prog.bytes_per_config, budget, len(devices), chunk)

    manifest = {
        "format": FORMAT, "kind": "sweep",
        "study": {"path": str(study.path), "name": study.name, "sha256": study.sha256, "text": study.text},
        "model": model.name, "n_rows": len(table), "table_hash": table_hash(table["config_id"]),
        "versions": dev.versions(), "git_commit": git_commit(Path(__file__).resolve().parent),
        "device": dev.describe(devices), "jax_flags": dev.jax_flags(),
        "started_at": (previous or {}).get("started_at", now()), "resumed_at": now() if previous else None,
        "finished_at": None,
        "chunk_sizes": {str(b.index): b.chunk_size for b in buckets},
        "buckets": [{"index": b.index, "static": b.static, "rows": len(b.rows), "chunk_size": b.chunk_size,
                     "chunks": b.n_chunks} for b in buckets],
        "columns": column_docs(model),
        "chunks": (previous or {}).get("chunks", {}),
    }
    for b in buckets:  # the parts on disk are the truth: a kill can land between a part and the manifest
        for c in range(b.n_chunks):
            name = chunk_name(b.index, c)
            entry = manifest["chunks"].setdefault(name, {"bucket": b.index, "rows": len(b.chunk_rows(c))})
            done = store.is_done(name)
            if done != (entry.get("state") == "done"):
                entry["state"] = "done" if done else "pending"
    store.begin(manifest)
    ctx = RunContext(study, table, store, buckets, devices, trace_rows(study, len(table)), programs, t_start)
    ctx.totals["rows_resumed"] = len(table) - sum(len(b.chunk_rows(c)) for b, c in ctx.pending())
    return ctx


def finish(ctx: RunContext, figures: bool = True) -> pd.DataFrame:
    m = ctx.store.manifest
    m["finished_at"] = now()
    m["timing"] = {**ctx.totals, "wall_s": round(time.perf_counter() - ctx.t_start, 3)}
    ctx.store.save_manifest()
    df = ctx.store.load_metrics()
    if figures and ctx.study.figures:
        make_figures(ctx.study.figures, ctx.store)
    summary(df, ctx.totals, time.perf_counter() - ctx.t_start, ctx.devices, ctx.store.out)
    return df


def run(study_path, out=None, *, resume: bool | None = None, force: bool = False, chunk: int | None = None,
        device: str | None = None, max_rows: int | None = DEFAULT_MAX_ROWS, progress: bool = True,
        figures: bool = True) -> pd.DataFrame:
    """Run a study file; write <out>/metrics, traces, manifest.json, figures; return the metrics table
    (one row per configuration, in table order). A matching earlier run in <out> is resumed (resume=None
    or True); resume=False with an existing matching run is refused unless force=True."""
    ctx = start(study_path, out, resume=resume, force=force, chunk=chunk, device=device, max_rows=max_rows)
    from .runner import BucketRunner  # imports jax: after configure()

    pending = ctx.pending()
    for b, prog in zip(ctx.buckets, ctx.programs):
        todo = [c for bb, c in pending if bb is b]
        runner = BucketRunner(ctx.study.model, b, ctx.devices, program=prog)
        _run_bucket(ctx, b, runner, todo, progress)
    return finish(ctx, figures)


def _run_bucket(ctx: RunContext, b, runner, todo: list[int], progress: bool) -> None:
    from tqdm import tqdm

    done_rows = len(b.rows) - sum(len(b.chunk_rows(c)) for c in todo)
    bar = tqdm(total=len(b.rows), initial=done_rows, unit="cfg", disable=not progress, file=sys.stderr,
               desc=f"bucket {b.index + 1}/{len(ctx.buckets)} [{b.label()}]", dynamic_ncols=True)
    with bar:
        for c in todo:
            if not runner._compiled:
                bar.set_postfix_str("compiling")
            rows = b.chunk_rows(c)
            res = runner.run_chunk(ctx.table, rows, b.chunk_size, ctx.trace_rows)
            name = chunk_name(b.index, c)
            ctx.store.write_parts(name, res.metrics, res.traces)
            record_chunk(ctx, name, chunk_info(res), res.compile_s, res.run_s, len(rows))
            bar.set_postfix_str(f"compile {runner.compile_s:.1f}s")
            bar.update(len(rows))


def record_chunk(ctx: RunContext, name: str, info: dict, compile_s: float, run_s: float, n_rows: int) -> None:
    """A chunk whose parts are written: mark it done in the manifest and add it to the run's totals."""
    ctx.store.mark_done(name, info)
    ctx.totals["compile_s"] += compile_s
    ctx.totals["run_s"] += run_s
    ctx.totals["rows_new"] += n_rows


def chunk_info(res) -> dict:
    return {"compile_s": round(res.compile_s, 3), "run_s": round(res.run_s, 4),
            "not_ok": int((res.metrics["status"] != "ok").sum())}


def column_docs(model) -> dict:
    """Unit and meaning of every output column, by role."""
    doc = lambda x: {"name": x.name, "unit": x.unit, "doc": x.doc}  # noqa: E731
    return {"params": [{**doc(p), "static": p.static, "kind": p.kind} for p in model.params],
            "metrics": [doc(m) for m in model.metrics],
            "traces": [doc(m) for m in model.traces],
            "status": {str(k): v for k, v in model.status_codes.items()} | {"diverged": "non-finite metric"}}


def make_figures(spec: str, store: Store) -> list[Path]:
    mod_name, fn_name = spec.split(":", 1)
    try:
        fn = getattr(importlib.import_module(mod_name), fn_name)
    except (ImportError, AttributeError) as e:
        raise InputError(f"figures = {spec!r}: cannot import it ({e})") from None
    store.figures_dir.mkdir(exist_ok=True)
    return list(fn(store.out, store.load_metrics(), store.load_traces()) or [])


def summary(df: pd.DataFrame, totals: dict, wall_s: float, devices, out: Path) -> None:
    d = dev.describe(devices)
    bad = int((df["status"] != "ok").sum()) if len(df) else 0
    print(f"sweep: {len(df):,} rows ({totals['rows_new']:,} new, {totals['rows_resumed']:,} resumed, "
          f"{bad:,} not ok) in {wall_s:.1f} s: compile {totals['compile_s']:.1f} s, run {totals['run_s']:.1f} s "
          f"on {d['count']}x {d['platform']} ({d['kind']}) -> {out}", file=sys.stderr)


def load(out) -> pd.DataFrame:
    """The metrics table of a finished or partial run."""
    return Store(Path(out)).load_metrics()


def load_traces(out) -> pd.DataFrame | None:
    return Store(Path(out)).load_traces()
