"""`sweep.run(study)`: plan, execute and store a study; returns the metrics table."""
from __future__ import annotations

import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from . import devices as dev
from .errors import InputError, Interrupted, RunError
from .model import DIVERGED
from .plan import TracedRows, chunk_name, choose_chunk_size, make_buckets
from .progress import Progress
from .provenance import code_fingerprint
from .resume import Carried, carry_over, mode_of, reconcile, verify_carried
from .space import CONFIG_ID_SCHEME, DEFAULT_MAX_ROWS, expand
from .store import (FORMAT, Store, check_out_path, git_commit, now, only_leftovers, read_manifest,
                    suggest_output, table_hash)
from .study import Study, as_study, quiet_import


def default_out(study: Study) -> Path:
    return Path("results") / study.name


def trace_rows(study: Study, n: int) -> TracedRows:
    if study.traces is True:
        return TracedRows(n)
    if study.traces is False:
        return TracedRows(0)
    return TracedRows(min(int(study.traces), n))


def prepare(study, out=None, *, max_rows=DEFAULT_MAX_ROWS, overrides=None):
    """Everything about the study that can fail on bad input, before any compute or write."""
    study = as_study(study, overrides)
    if max_rows is not None and (not isinstance(max_rows, int) or isinstance(max_rows, bool) or max_rows < 1):
        raise InputError(f"max_rows = {max_rows!r} must be a positive integer")
    table = expand(study, max_rows=max_rows or DEFAULT_MAX_ROWS)
    out = check_out_path(Path(out)) if out is not None else default_out(study)
    return study, table, out


@dataclass
class RunContext:
    """A planned run: validated study and table, the store (locked, manifest written), buckets with chunk
    sizes."""

    study: Study
    table: pd.DataFrame
    store: Store
    buckets: list
    devices: list
    trace_rows: TracedRows
    programs: list
    t_start: float
    mode: str = "fresh"
    was_complete: bool = False
    repairs: list = field(default_factory=list)
    totals: dict = field(default_factory=lambda: {"rows_new": 0, "rows_resumed": 0, "compile_s": 0.0,
                                                   "run_s": 0.0})

    def pending(self) -> list[tuple]:
        """(bucket, chunk index) of every chunk not done yet."""
        chunks = self.store.manifest["chunks"]
        return [(b, c) for b in self.buckets for c in range(b.n_chunks)
                if chunks[chunk_name(b.index, c)]["state"] != "done"]

    def rows_saved(self) -> int:
        return sum(c["rows"] for c in self.store.manifest["chunks"].values() if c["state"] == "done")


def start(study, out=None, *, resume: bool | None = None, force: bool = False, chunk: int | None = None,
          device: str | None = None, max_rows: int | None = DEFAULT_MAX_ROWS, allow_changed_code: bool = False,
          overrides=None) -> RunContext:
    """Validate everything, lock the output folder, verify what an earlier run left there (resume it, or
    carry its rows over to a changed study), choose chunk sizes, write the manifest. Nothing is computed
    yet; the caller must end with finish() or abort()."""
    t_start = time.perf_counter()
    if chunk is not None and (not isinstance(chunk, int) or isinstance(chunk, bool) or chunk < 1):
        raise InputError(f"chunk = {chunk!r} must be a positive integer (configurations per chunk)")
    study, table, out = prepare(study, out, max_rows=max_rows, overrides=overrides)
    fingerprint = code_fingerprint(study.model)
    previous = Store.check(out, force)
    if not force:
        mode_of(previous, out, study, table, fingerprint, resume, allow_changed_code)
    dev.configure(device, study.precision)
    devices = dev.select_devices(device)

    store = Store(out)
    store.lock()
    try:
        previous = Store.check(out, force)  # again, now that no other run can change it
        if force:
            removed, previous, mode = store.reset(previous), None, "fresh"
            if removed:
                print(f"sweep: --force: removed {len(removed)} files of the earlier run (its parts, manifest "
                      f"and figures)", file=sys.stderr)
        else:
            mode = mode_of(previous, out, study, table, fingerprint, resume, allow_changed_code)
        store.clean_leftovers()
        ctx = _plan(study, table, store, devices, chunk, previous, mode, fingerprint, t_start)
    except BaseException:
        store.unlock()
        raise
    return ctx


def _plan(study, table, store, devices, chunk, previous, mode, fingerprint, t_start) -> RunContext:
    model = study.model
    traces = trace_rows(study, len(table))
    has_traces = bool(model.traces)
    versions = list((previous or {}).get("study_versions", [(previous or {}).get("study")] if previous else []))
    if mode == "grow":
        store.manifest = previous
        carried = carry_over(store, previous, table, traces, has_traces, gen=len(versions))
    elif mode == "resume":
        carried = verify_carried(store, previous)
    else:
        carried = Carried()
    compute = table[~table["config_id"].isin(carried.ids)] if carried.ids else table
    buckets = make_buckets(model, compute) if len(compute) else []
    programs = [quiet_import(model.build, dict(b.static)) for b in buckets]
    prev_sizes = {int(k): v for k, v in (previous or {}).get("chunk_sizes", {}).items()} if mode == "resume" else {}
    budget = dev.memory_budget_bytes(devices)
    if prev_sizes and chunk is not None and any(v != chunk for v in prev_sizes.values()):
        print(f"sweep: resuming with the chunk sizes of the earlier run {sorted(set(prev_sizes.values()))}, "
              f"not --chunk {chunk} (chunk boundaries must match the parts already written)", file=sys.stderr)
    for b, prog in zip(buckets, programs):
        b.chunk_size = prev_sizes.get(b.index) or choose_chunk_size(
            len(b.rows), prog.bytes_per_config, budget, len(devices), chunk)
    chunks, repairs, delete = reconcile(store, buckets, table, traces, has_traces,
                                        (previous or {}).get("chunks", {}) if mode == "resume" else {})
    repairs = carried.repairs + repairs
    run_info = {"started_at": now(), "mode": mode, "git_commit": git_commit(Path(__file__).resolve().parent),
                "fingerprint": fingerprint, "device": dev.describe(devices), "repairs": repairs}
    this_version = {"path": str(study.path), "name": study.name, "sha256": study.sha256, "text": study.text,
                    "overrides": list(study.overrides), "effective": study.raw}
    if mode != "resume":
        versions.append(this_version)
    manifest = {
        "format": FORMAT, "kind": "sweep", "config_id_scheme": CONFIG_ID_SCHEME,
        "study": this_version, "study_versions": versions,
        "model": model.name, "n_rows": len(table), "table_hash": table_hash(table["config_id"]),
        "fingerprint": fingerprint, "versions": fingerprint["versions"], "git_commit": run_info["git_commit"],
        "device": dev.describe(devices), "jax_flags": dev.jax_flags(),
        "started_at": (previous or {}).get("started_at", now()), "resumed_at": now() if previous else None,
        "finished_at": (previous or {}).get("finished_at") if mode == "resume" else None,
        "runs": [*(previous or {}).get("runs", []), run_info],
        "chunk_sizes": {str(b.index): b.chunk_size for b in buckets},
        "buckets": [{"index": b.index, "static": b.static, "rows": len(b.rows), "chunk_size": b.chunk_size,
                     "chunks": b.n_chunks} for b in buckets],
        "carried": {"rows": len(carried.ids), "dropped": carried.dropped, "chunks": sorted(carried.chunks)},
        "columns": column_docs(model),
        "figures": (previous or {}).get("figures", []),
        "chunks": {**carried.chunks, **chunks},
    }
    store.begin(manifest)
    n_repairs = len(repairs)
    for f in delete + store.stray_parts(set(manifest["chunks"])):  # only now: the new manifest is in place
        if f.exists():
            if f not in delete:
                repairs.append(f"{f.parent.name}/{f.name}: belongs to no chunk of this plan, removed")
            f.unlink()
    ctx = RunContext(study, table, store, buckets, devices, traces, programs, t_start, mode,
                     was_complete=mode == "resume" and bool((previous or {}).get("finished_at")), repairs=repairs)
    ctx.totals["rows_resumed"] = ctx.rows_saved()
    if mode == "grow":
        print(f"sweep: the study changed since the run in {str(store.out)!r}: {len(carried.ids):,} rows kept "
              f"(same config_id), {carried.dropped:,} rows no longer in the study dropped, "
              f"{len(table) - len(carried.ids):,} to compute (--force recomputes all)", file=sys.stderr)
    for line in repairs:
        print(f"sweep: repaired {line}", file=sys.stderr)
    if len(repairs) > n_repairs:
        store.save_manifest()
    return ctx


def abort(ctx: RunContext, err: BaseException | None = None) -> str:
    """A run that stops early: say what is kept, release the lock."""
    saved = (f"{ctx.rows_saved():,} of {len(ctx.table):,} rows are saved in {str(ctx.store.out)!r}")
    if isinstance(err, RunError):
        err.saved = f"{saved}; fix the cause (free space, permissions) and rerun the same command to resume"
    ctx.store.unlock()
    return saved


def finish(ctx: RunContext, figures: bool = True, report: bool = False) -> pd.DataFrame:
    try:
        m = ctx.store.manifest
        complete_before = ctx.was_complete and not ctx.totals["rows_new"] and not ctx.repairs
        if not complete_before:
            m["finished_at"] = now()
            m["timing"] = {**ctx.totals, "wall_s": round(time.perf_counter() - ctx.t_start, 3)}
            ctx.store.save_manifest(indent=1)
        df = ctx.store.load_metrics()
        have_figs = all((ctx.store.figures_dir / f).is_file() for f in m.get("figures", []))
        redraw = not complete_before or not have_figs
        if figures and ctx.study.figures and redraw:
            make_figures(ctx.study, ctx.store, df)
        if report and (redraw or not (ctx.store.out / "report.html").is_file()):
            from .report import write_report

            write_report(ctx.store, df)
        if complete_before:
            print(f"sweep: {str(ctx.store.out)!r} is already complete ({len(df):,} rows of this study version); "
                  f"nothing to compute (--force recomputes every row)", file=sys.stderr)
        else:
            summary(df, ctx.totals, time.perf_counter() - ctx.t_start, ctx.devices, ctx.store.out)
    except BaseException as e:
        abort(ctx, e)
        raise
    ctx.store.unlock()
    return df


class _Terminated(BaseException):
    pass


def _on_sigterm(signum, frame):
    raise _Terminated()


def run(study, out=None, *, overrides=None, resume: bool | None = None, force: bool = False,
        chunk: int | None = None, device: str | None = None, max_rows: int | None = DEFAULT_MAX_ROWS,
        progress: bool = True, figures: bool = True, report: bool = False,
        allow_changed_code: bool = False) -> pd.DataFrame:
    """Run a study (a .toml path, a dict of the same structure, or a Study) with optional overrides
    (["grid.zeta=0.1,0.2", "fixed.duration_s=5"]); write <out>/metrics, traces, manifest.json, figures
    (and report.html with report=True, the default of `sweep run`); return the metrics table (one row per
    configuration, in table order).

    An earlier run of the same study in <out> is resumed after verifying its parts; of a changed version
    of the study (same name), every row whose config_id is unchanged is kept and only the new rows are
    computed. resume=True accepts only the first case (an InputError otherwise: nothing to resume there),
    resume=False only an empty out. force=True deletes the files the engine wrote there (nothing else)
    and recomputes all.
    Ctrl-C / SIGTERM raise sweep.Interrupted after saving every finished chunk."""
    ctx = start(study, out, resume=resume, force=force, chunk=chunk, device=device, max_rows=max_rows,
                allow_changed_code=allow_changed_code, overrides=overrides)
    main_thread = threading.current_thread() is threading.main_thread()
    old_term = signal.signal(signal.SIGTERM, _on_sigterm) if main_thread else None
    try:
        from .runner import BucketRunner  # imports jax: after configure()

        pending = ctx.pending()
        todo_rows = {b.index: sum(len(b.chunk_rows(c)) for bb, c in pending if bb is b) for b in ctx.buckets}
        prog = Progress(progress and bool(pending), ctx.buckets, todo_rows, len(ctx.table), ctx.rows_saved())
        try:
            for b, program in zip(ctx.buckets, ctx.programs):
                todo = [c for bb, c in pending if bb is b]
                if todo:
                    runner = BucketRunner(ctx.study.model, b, ctx.devices, program=program)
                    _run_bucket(ctx, b, runner, todo, prog)
        finally:
            prog.close()
    except (KeyboardInterrupt, _Terminated) as e:
        try:  # the signal may have landed between a chunk's parts and its manifest entry: record it now
            ctx.store.save_manifest()
        except (RunError, OSError):
            pass
        saved = abort(ctx, e)
        term = isinstance(e, _Terminated)
        raise Interrupted(143 if term else 130, f"sweep: stopped by {'SIGTERM' if term else 'Ctrl-C'}; {saved}; "
                          f"rerun the same command to resume") from None
    except BaseException as e:
        abort(ctx, e)
        raise
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, old_term)
    return finish(ctx, figures, report)


def _run_bucket(ctx: RunContext, b, runner, todo: list[int], prog: Progress) -> None:
    prog.start_bucket(b, len(b.rows) - sum(len(b.chunk_rows(c)) for c in todo))
    key = dev.program_key(ctx.study.model.name, b.static, b.chunk_size, ctx.devices,
                          ctx.store.manifest["fingerprint"])
    # Pipelined: chunk c+1 is launched before chunk c is collected and written, so the device computes
    # while the host builds frames and writes parquet (JAX dispatch is asynchronous).
    pending, device_free_at = None, 0.0
    for c in todo:
        if not runner.batched.executables:
            prog.compiling(b)
        launched = runner.launch_chunk(ctx.table, b.chunk_rows(c), b.chunk_size)
        if pending is not None:
            device_free_at = _store_chunk(ctx, b, runner, *pending, prog, device_free_at)
        pending = (c, launched)
    if pending is not None:
        _store_chunk(ctx, b, runner, *pending, prog, device_free_at)
    prog.end_bucket()
    dev.mark_compiled([key])


def _store_chunk(ctx: RunContext, b, runner, c: int, pending, prog: Progress, device_free_at: float) -> float:
    """Collect a launched chunk, write its parts, record it in the manifest; returns when the device was
    found done with it (where the next chunk's run time starts)."""
    res = runner.collect(pending, ctx.table, ctx.trace_rows, device_free_at)
    name = chunk_name(b.index, c)
    parts = ctx.store.write_parts(name, res.metrics, res.traces)
    record_chunk(ctx, name, chunk_info(res), res.compile_s, res.run_s, len(pending.rows), parts)
    prog.chunk_done(b, len(pending.rows), res.compile_s, res.run_s)
    return res.done_at


def record_chunk(ctx: RunContext, name: str, info: dict, compile_s: float, run_s: float, n_rows: int,
                 parts: dict) -> None:
    """A chunk whose parts are written: mark it done in the manifest and add it to the run's totals."""
    ctx.store.mark_done(name, {**info, "run": len(ctx.store.manifest["runs"]) - 1}, parts)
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
            "metrics": [{**doc(m), "nan_ok": m.nan_ok, "dtype": getattr(m, "dtype", "float"),
                         "auxiliary": getattr(m, "auxiliary", False),
                         "non_finite": {k: v for k, v in (("inf", getattr(m, "inf_means", "")),
                                                          ("-inf", getattr(m, "neg_inf_means", "")),
                                                          ("NaN", getattr(m, "nan_means", ""))) if v}}
                        for m in model.metrics],
            "traces": [doc(m) for m in model.traces],
            "time_trace": model.time_trace,
            "status": {str(k): v for k, v in model.status_codes.items()} | {DIVERGED: "non-finite metric"}}


def make_figures(study: Study, store: Store, metrics: pd.DataFrame) -> list[Path]:
    """The study's figures, from its model's registry; the manifest lists every file they wrote (the only
    figures --force may delete)."""
    registry = study.model.figure_functions()
    fig_dir = store.figures_dir
    fig_dir.mkdir(exist_ok=True)
    before = {f.name: f.stat().st_mtime_ns for f in fig_dir.iterdir() if f.is_file()}
    traces = store.load_traces()
    made: list[Path] = []
    for name in study.figures:
        try:
            made += [Path(p) for p in (registry[name](store.out, metrics, traces) or [])]
        except Exception as e:  # a figure bug must not cost the run: the data is saved and verified
            print(f"sweep: figure {name!r} of model {study.model.name!r} failed "
                  f"({e.__class__.__name__}: {str(e)[:200]}); the results are saved", file=sys.stderr)
    written = {f.name for f in fig_dir.iterdir() if f.is_file() and before.get(f.name) != f.stat().st_mtime_ns}
    written |= {p.name for p in made if p.parent.resolve() == fig_dir.resolve()}
    store.manifest["figures"] = sorted(set(store.manifest.get("figures", [])) | written)
    store.save_manifest(indent=1)
    return made


def summary(df: pd.DataFrame, totals: dict, wall_s: float, devices, out: Path) -> None:
    d = dev.describe(devices)
    bad = int((df["status"] != "ok").sum()) if len(df) else 0
    rate = totals["rows_new"] / totals["run_s"] if totals["run_s"] > 0 else 0.0
    print(f"sweep: {len(df):,} rows ({totals['rows_new']:,} new, {totals['rows_resumed']:,} resumed, "
          f"{bad:,} not ok) in {wall_s:.1f} s: compile {totals['compile_s']:.1f} s, run {totals['run_s']:.1f} s "
          f"({rate:,.0f} cfg/s) on {d['count']}x {d['platform']} ({d['kind']}) -> {out}", file=sys.stderr)


def open_run(out) -> Store:
    """The store of a finished or partial run, its manifest checked; a clear error for anything else."""
    out = check_out_path(Path(out))
    if not out.is_dir():
        raise InputError(f"{str(out)!r} does not exist{suggest_output(out)}" if not out.exists()
                         else f"{str(out)!r} is a file, not a sweep output directory")
    if only_leftovers(out) and not (out / "manifest.json").exists():
        raise InputError(f"{str(out)!r} holds no manifest.json: not a sweep output directory (or a run that "
                         f"stopped before its first write)")
    store = Store(out)
    store.manifest = read_manifest(out)
    return store


def _warn_damaged(out, damaged: dict) -> None:
    if damaged:
        import warnings

        warnings.warn(f"{out}: {len(damaged)} chunks failed verification and are left out "
                      f"({'; '.join(f'{k}: {v}' for k, v in list(damaged.items())[:3])}); "
                      f"rerun the study to recompute them", stacklevel=3)


def load(out) -> pd.DataFrame:
    """The metrics table of a finished or partial run (verified parts only)."""
    damaged: dict = {}
    df = open_run(out).load_metrics(damaged)
    _warn_damaged(out, damaged)
    return df


def load_traces(out) -> pd.DataFrame | None:
    damaged: dict = {}
    df = open_run(out).load_traces(damaged)
    _warn_damaged(out, damaged)
    return df
