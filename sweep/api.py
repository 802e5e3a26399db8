"""`sweep.run(study)`: plan, execute and store a study; returns the metrics table."""
from __future__ import annotations

import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from .compute import devices as dev
from .compute.buckets import TracedRows, chunk_name
from .errors import InputError, Interrupted, RunError, Stalled
from .execute import runlog, signals
from .execute.plan import (check_chunk, chunk_shapes, default_out, earlier_chunk_sizes, earlier_shapes, plan_buckets,
                           prepare, say_kept_chunk_sizes, study_warnings, trace_rows)
from .execute.progress import Progress
from .input.space import CONFIG_ID_SCHEME, DEFAULT_MAX_ROWS
from .input.study import Study, as_study
from .model import DIVERGED, ParamError
from .store.files import MANIFEST, REPORT, check_out_arg, now, refuse_links, write_failed
from .store.folder import Store
from .store.manifest import FORMAT, read_manifest
from .store.parts import table_hash
from .store.growth import aside_text, grow_line
from .store.provenance import code_fingerprint, git_commit
from .store.reading import open_run
from .store.carry import Carried, carry_over, kept_rows, settle_kept, verify_carried
from .store.parts import _hash_problem
from .store.resume import mode_of, reconcile


# A chunk still running after the larger of stall_after_s and STALL_FACTOR x the slowest chunk its bucket has
# finished in this run has stalled: the run stops (sweep.errors.Stalled, exit code 3) instead of waiting forever.
DEFAULT_STALL_S = 3600.0
STALL_FACTOR = 20.0
STALL_S_MAX = 7 * 24 * 3600.0


def check_stall(stall_after_s) -> float:
    if isinstance(stall_after_s, bool) or not isinstance(stall_after_s, (int, float)) \
            or not 0 < stall_after_s <= STALL_S_MAX:
        raise InputError(f"stall_after_s = {str(stall_after_s)[:60]!r} must be a number of seconds in (0, "
                         f"{STALL_S_MAX:.0f}] (how long a chunk may run before the run stops as stalled; "
                         f"default {DEFAULT_STALL_S:.0f})")
    return float(stall_after_s)


def check_run_args(**args) -> None:
    """The types `sweep.run` takes, checked as the CLI's parser checks its options (force="no" is a str,
    not a yes)."""
    for name in ("force", "prune", "progress", "figures", "report", "allow_changed_code"):
        if name in args and not isinstance(args[name], bool):
            raise InputError(f"{name} = {str(args[name])[:60]!r} ({type(args[name]).__name__}) must be True or "
                             f"False")
    if "resume" in args and not (args["resume"] is None or isinstance(args["resume"], bool)):
        raise InputError(f"resume = {str(args['resume'])[:60]!r} must be None (whatever the folder holds), True "
                         f"(only resume) or False (only a fresh start)")
    if args.get("device") not in (None, "cpu", "gpu"):
        raise InputError(f"device = {str(args['device'])[:60]!r} must be None, 'cpu' or 'gpu'")
    check_out_arg(args.get("out"))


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
    phase: str = "compute"  # then "finish", "figures", "report", "done": what a stop message reports
    stall_after_s: float = DEFAULT_STALL_S
    slowest_s: dict = field(default_factory=dict)  # bucket index -> the slowest chunk's run seconds so far
    steps: list = field(default_factory=list)  # the steps after the rows this run still has to do

    def pending(self) -> list[tuple]:
        """(bucket, chunk index) of every chunk not done yet."""
        chunks = self.store.manifest["chunks"]
        return [(b, c) for b in self.buckets for c in range(b.n_chunks)
                if chunks[chunk_name(b.index, c)]["state"] != "done"]

    def rows_saved(self) -> int:
        return sum(c["rows"] for c in self.store.manifest["chunks"].values() if c["state"] == "done")


def start(study, out=None, *, resume: bool | None = None, force: bool = False, chunk: int | None = None,
          device: str | None = None, max_rows: int | None = DEFAULT_MAX_ROWS, allow_changed_code: bool = False,
          overrides=None, prune: bool = False) -> RunContext:
    """Validate everything, lock the output folder, verify what an earlier run left there (resume it, or
    carry its rows over to a changed study), choose chunk sizes, write the manifest. Nothing is computed
    yet; the caller must end with finish() or abort()."""
    t_start = time.perf_counter()
    check_run_args(out=out, resume=resume, force=force, prune=prune, device=device,
                   allow_changed_code=allow_changed_code)
    check_chunk(chunk)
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
            rows = (sum(c.get("rows", 0) for c in previous["chunks"].values() if c.get("state") == "done"),
                    kept_rows(previous)) if previous else (0, 0)
            removed, previous, mode = store.reset(previous), None, "fresh"
            if removed:
                print(f"sweep: --force: deleted {len(removed)} files of the earlier run (its parts: {rows[0]:,} rows "
                      f"of its study and {rows[1]:,} rows of other studies kept in the folder; its figures and "
                      f"report); every row of this study is computed again", file=sys.stderr)
        else:
            mode = mode_of(previous, out, study, table, fingerprint, resume, allow_changed_code)
        store.clean_leftovers()
        ctx = _begin(study, table, store, devices, chunk, previous, mode, fingerprint, t_start, prune)
    except BaseException:
        store.abandon()  # a folder this run created and wrote no manifest into is removed; unlocks
        runlog.release()
        raise
    return ctx


def _begin(study, table, store, devices, chunk, previous, mode, fingerprint, t_start, prune=False) -> RunContext:
    """With the lock held: what the earlier run contributes (verified, or carried over to a changed study),
    the plan of the rows left (sweep/execute/plan.py), the manifest written."""
    model = study.model
    traces = trace_rows(study, len(table))
    has_traces = bool(model.traces)
    versions = list((previous or {}).get("study_versions", [(previous or {}).get("study")] if previous else []))
    if mode == "grow":
        store.manifest = previous
        carried = carry_over(store, previous, table, traces, has_traces, gen=len(versions),
                             precision=study.precision, prune=prune)
    elif mode == "resume":
        store.manifest = previous
        carried = verify_carried(store, previous, prune=prune)
    else:
        carried = Carried()
    earlier_sizes = earlier_chunk_sizes(previous, mode)
    say_kept_chunk_sizes(earlier_sizes, chunk)
    buckets, programs = plan_buckets(model, table, devices, chunk, carried.ids, earlier_sizes,
                                     earlier_shapes(previous, mode))
    this_version = {"path": str(study.path), "name": study.name, "sha256": study.sha256, "text": study.text,
                    "overrides": list(study.overrides), "effective": study.raw}
    folder_id = (previous or {}).get("folder_id") or uuid.uuid4().hex
    # the identity this run's parts are written with: an unrecorded part is adopted only with it
    store.manifest = {**(previous or {}), "folder_id": folder_id, "study": this_version}
    chunks, chunk_ids, repairs, delete = reconcile(store, buckets, table, traces, has_traces,
                                                   (previous or {}).get("chunks", {}) if mode == "resume" else {})
    for entry in chunks.values():  # a row's precision is part of its identity: every part records it
        entry.setdefault("precision", study.precision)
    # A grow replaces the earlier version's parts by carried ones: those files are expected, not damage.
    earlier = set((previous or {}).get("chunks", {})) if mode == "grow" else set()
    repairs = carried.repairs + [r for r in repairs if r.split(":", 1)[0] not in earlier]
    run_info = {"started_at": now(), "mode": mode, "git_commit": git_commit(Path(__file__).resolve().parent),
                "fingerprint": fingerprint, "device": dev.describe(devices), "repairs": repairs}
    if mode != "resume":
        versions.append(this_version)
    # every part file the earlier manifest lists that the new one does not (rows carried, kept or pruned):
    # deleted once the new manifest is in place, each only while its size and sha256 are the recorded ones
    listed = {**carried.chunks, **chunks, **carried.kept}
    replaced = [(store.part(kind, name, sec == "kept"), rec) for sec in ("chunks", "kept")
                for name, c in ((previous or {}).get(sec) or {}).items() if name not in listed
                for kind, rec in (c.get("parts") or {}).items() if rec]
    manifest = {
        "format": FORMAT, "kind": "sweep", "config_id_scheme": CONFIG_ID_SCHEME,
        "folder_id": folder_id, "precision": study.precision,
        "study": this_version, "study_versions": versions,
        "model": model.name, "n_rows": len(table), "table_hash": table_hash(table["config_id"]),
        "fingerprint": fingerprint, "versions": fingerprint["versions"], "git_commit": run_info["git_commit"],
        "device": dev.describe(devices), "jax_flags": dev.jax_flags(),
        "started_at": (previous or {}).get("started_at", now()), "resumed_at": now() if previous else None,
        "finished_at": (previous or {}).get("finished_at") if mode == "resume" else None,
        "runs": [*(previous or {}).get("runs", []), run_info],
        "chunk_sizes": {str(b.index): b.chunk_size for b in buckets},
        "chunk_shapes": chunk_shapes(previous, buckets),
        "buckets": [{"index": b.index, "static": b.static, "rows": len(b.rows), "chunk_size": b.chunk_size,
                     "chunks": b.n_chunks} for b in buckets],
        "carried": {"rows": len(carried.ids), "dropped": carried.set_aside, "chunks": sorted(carried.chunks),
                    "kept": carried.kept_rows, "pruned": carried.pruned},
        "columns": column_docs(model),
        "figures": (previous or {}).get("figures", []),
        "report": (previous or {}).get("report"),
        "steps": dict((previous or {}).get("steps", {})) if mode == "resume" else {},
        "chunk_ids": {**carried.ids_digests, **chunk_ids},
        "chunks": {**carried.chunks, **chunks},
        "kept": carried.kept,
    }
    if (previous or {}).get("timing"):
        manifest["timing"] = previous["timing"]   # the last finished run's, until this one finishes
    store.begin(manifest)
    runlog.attach(store.out, f"sweep run {study.path or study.name}" + "".join(f" {o}" for o in study.overrides)
                  + f" --out {store.out} ({mode})")
    n_repairs = len(repairs)
    for f, rec in replaced:  # only now: the new manifest is in place
        if f.is_file() and not f.is_symlink() and _hash_problem(f, rec) is None:
            f.unlink()
    for f in delete + store.stray_parts(set(manifest["chunks"]) | set(manifest["kept"])):
        if f.exists():
            if f not in delete and f.name[5:-8] not in earlier:
                repairs.append(f"{f.parent.name}/{f.name}: belongs to no chunk of this plan, removed")
            f.unlink()
    ctx = RunContext(study, table, store, buckets, devices, traces, programs, t_start, mode,
                     was_complete=mode == "resume" and bool((previous or {}).get("finished_at")), repairs=repairs)
    ctx.totals["rows_resumed"] = ctx.rows_saved()
    if mode == "grow":
        print(f"sweep: the study changed since the run in {str(store.out)!r}: "
              f"{grow_line(len(carried.ids), carried.set_aside, len(table) - len(carried.ids), prune)}"
              + (" (`sweep plan` names them; " if carried.set_aside else " (")
              + "--force recomputes all)", file=sys.stderr)
    if carried.pruned:
        print(f"sweep: --prune: deleted {carried.pruned:,} rows of other studies (other values or precision) "
              f"that were kept in {str(store.out)!r}"
              + (f"; {aside_text(carried.aside, table, [q.name for q in model.params], study.precision, True)}"
                 if carried.set_aside else ""), file=sys.stderr)
    elif carried.kept_rows and mode == "resume":
        print(f"sweep: {carried.kept_rows:,} rows of other studies (other values or precision) stay in "
              f"{str(store.out)!r}, out of this study's view; a study that names them shows them again without "
              f"computing them (--prune deletes them)", file=sys.stderr)
    for w in study_warnings(study, table, buckets):
        print(f"sweep: warning: {w}", file=sys.stderr)
    for line in repairs:
        print(f"sweep: repaired {line}", file=sys.stderr)
    if len(repairs) > n_repairs:
        store.save_manifest()
    return ctx


def abort(ctx: RunContext, err: BaseException | None = None) -> str:
    """A run that stops early: say what is kept, release the lock."""
    saved = (f"{ctx.rows_saved():,} of {len(ctx.table):,} rows are saved in {str(ctx.store.out)!r}")
    if isinstance(err, Stalled) and not err.saved:
        err.saved = (f"{saved}; rerun the same command to resume (with a smaller --chunk if the same chunk stalls "
                     f"again, or a larger --stall-after if it only needs longer)")
    if isinstance(err, RunError) and not err.saved:
        todo = "resume" if ctx.rows_saved() < len(ctx.table) else f"make {_steps_text(ctx.steps)}"
        err.saved = f"{saved}; fix the cause (free space, permissions) and rerun the same command to {todo}"
    ctx.store.unlock()
    runlog.release()
    return saved


STEP_WORDS = {"figures": "the figures", "report": "the report"}


def _steps_text(steps) -> str:
    return " and ".join(STEP_WORDS[s] for s in steps) or "finish the run"


def wanted_steps(ctx: RunContext, figures: bool, report: bool) -> list[str]:
    return [s for s, want in (("figures", figures and bool(ctx.study.figures)), ("report", report)) if want]


def _step_undone(ctx: RunContext, step: str) -> bool:
    """Is a step after the rows still to do (never drawn, stopped or failed while drawing, files gone)?"""
    m, store = ctx.store.manifest, ctx.store
    if step == "figures":
        files_there = all((store.figures_dir / f).is_file() for f in m.get("figures", []))
        return m.get("steps", {}).get("figures", "done" if m.get("figures") else "pending") != "done" \
            or not files_there
    return m.get("steps", {}).get("report", "done" if m.get("report") else "pending") != "done" \
        or not (store.out / REPORT).is_file()


def finish(ctx: RunContext, figures: bool = True, report: bool = False) -> pd.DataFrame:
    """The steps after the last chunk, each recorded in the manifest before and after it, so that a run
    stopped (or failing: a full disk) while drawing its figures or report draws them on the next run."""
    try:
        m = ctx.store.manifest
        ctx.phase = "finish"
        wanted = wanted_steps(ctx, figures, report)
        complete_before = ctx.was_complete and not ctx.totals["rows_new"] and not ctx.repairs
        steps = m.setdefault("steps", {})
        if not complete_before:
            steps.update({s: "pending" for s in wanted})
        ctx.steps = [s for s in wanted if not complete_before or _step_undone(ctx, s)]
        if not complete_before:
            m["finished_at"] = now()
            m["timing"] = {**ctx.totals, "wall_s": round(time.perf_counter() - ctx.t_start, 3),
                           "earlier": earlier_timing(m)}
            ctx.store.save_manifest(indent=1)
        signals.check()
        df = ctx.store.load_metrics()
        if m.get("kept") and ctx.totals["rows_new"]:
            _settle_kept(ctx, set(df["config_id"]))
        redrawn = list(ctx.steps)
        for step in list(ctx.steps):
            ctx.phase = step
            if steps.get(step) != "pending":
                steps[step] = "pending"
                ctx.store.save_manifest(indent=1)
            if step == "figures":
                failed = make_figures(ctx.study, ctx.store, df)
                steps["figures"] = "failed" if failed else "done"
            else:
                from .report.page import write_report

                write_report(ctx.store, df)
                m["report"] = REPORT
                steps["report"] = "done"
            ctx.store.save_manifest(indent=1)
            ctx.steps.remove(step)
            signals.check()
        ctx.phase = "done"
        if complete_before:
            drew = f"; made {_steps_text(redrawn)}, which an earlier run left undone" if redrawn else \
                "; nothing to compute (--force recomputes every row)"
            print(f"sweep: {str(ctx.store.out)!r} is already complete ({len(df):,} rows of this study version)"
                  f"{drew}", file=sys.stderr)
        else:
            summary(df, ctx.totals, time.perf_counter() - ctx.t_start, ctx.devices, ctx.store.out)
    except BaseException as e:
        if not isinstance(e, KeyboardInterrupt):
            abort(ctx, e)
        raise
    ctx.store.unlock()
    runlog.release()
    return df


def _settle_kept(ctx: RunContext, view_ids: set) -> None:
    """Kept rows that this run computed again (for their traces) leave the kept parts: no row twice on disk."""
    old = settle_kept(ctx.store, view_ids, ctx.study.precision, gen=len(ctx.store.manifest["study_versions"]) - 1)
    if old:
        ctx.store.save_manifest(indent=1)
        for f, rec in old:
            if f.is_file() and not f.is_symlink() and _hash_problem(f, rec) is None:
                f.unlink()


def stop_message(stop: signals.Stopped, ctx: RunContext | None, out: Path | None) -> str:
    """The one line of a stopped run: what is saved, truthfully for the moment it stopped, and how to go on."""
    head = f"sweep: stopped by {stop.name}"
    if ctx is None:
        on_disk = _rows_on_disk(out) if out is not None else None
        if on_disk is None:
            return f"{head} before the run started: no row was computed or written; rerun the same command to start"
        done, n = on_disk
        return (f"{head} while planning; {done:,} of {n:,} rows are saved in {str(out)!r}; "
                f"rerun the same command to resume")
    saved, n = ctx.rows_saved(), len(ctx.table)
    where = str(ctx.store.out)
    if saved < n:
        return f"{head}; {saved:,} of {n:,} rows are saved in {where!r}; rerun the same command to resume"
    left = ctx.steps
    when = {"compute": "after the last chunk", "finish": "after the last chunk", "figures": "while drawing the "
            "figures", "report": "while writing the report", "done": "at the end"}[ctx.phase]
    if not left:
        return f"{head} {when}; all {n:,} rows are saved in {where!r}; nothing is missing"
    verb = "is" if len(left) == 1 else "are"
    return (f"{head} {when}; all {n:,} rows are saved in {where!r}; {_steps_text(left)} {verb} not made yet: "
            f"rerun the same command to make {'it' if len(left) == 1 else 'them'}")


def _rows_on_disk(out: Path) -> tuple[int, int] | None:
    """(rows saved, rows of the table) by the manifest in out, None where there is none to read."""
    try:
        if not (Path(out) / MANIFEST).is_file():
            return None
        m = read_manifest(out)
    except (InputError, OSError):
        return None
    return sum(c.get("rows", 0) for c in m["chunks"].values() if c["state"] == "done"), m["n_rows"]


def run(study, out=None, *, overrides=None, resume: bool | None = None, force: bool = False,
        chunk: int | None = None, device: str | None = None, max_rows: int | None = DEFAULT_MAX_ROWS,
        progress: bool = True, figures: bool = True, report: bool = False,
        allow_changed_code: bool = False, stall_after_s: float = DEFAULT_STALL_S, prune: bool = False) -> pd.DataFrame:
    """Run a study (a .toml path, a dict of the same structure, or a Study) with optional overrides
    (["grid.zeta=0.1,0.2", "fixed.duration_s=5"]); write <out>/metrics, traces, manifest.json, figures
    (and report.html with report=True, the default of `sweep run`); return the metrics table (one row per
    configuration, in table order).

    An earlier run of the same study in <out> is resumed after verifying its parts; of a changed version
    of the study (same name), every row the folder holds with a config_id and precision of the new table is
    taken (computed no more) and only the others are computed; the folder's rows the new study does not name
    stay on disk, out of its view, until a study names them again (README "Results you can trust").
    prune=True deletes those. resume=True accepts only the first case (an InputError otherwise: nothing to
    resume there), resume=False only an empty out. force=True deletes the files the engine's manifest there
    lists (nothing else: every kept row too) and recomputes all. A study without a name (a dict or text) is named by its content.
    Ctrl-C / SIGTERM at any moment raise sweep.Interrupted (exit code 130 / 143, a message that says what is
    saved): finished chunks are kept; figures or a report it stopped are drawn by the next run. A chunk still
    running after the larger of stall_after_s and 20x the slowest chunk of its bucket so far raises
    sweep.errors.Stalled (exit code 3): its rows are not saved, the finished chunks are."""
    check_run_args(out=out, resume=resume, force=force, prune=prune, device=device, progress=progress,
                   figures=figures, report=report, allow_changed_code=allow_changed_code)
    stall_after_s = check_stall(stall_after_s)
    installed = signals.install()
    ctx = None
    try:
        ctx = start(study, out, resume=resume, force=force, chunk=chunk, device=device, max_rows=max_rows,
                    allow_changed_code=allow_changed_code, overrides=overrides, prune=prune)
        ctx.steps = wanted_steps(ctx, figures, report)
        ctx.stall_after_s = stall_after_s
        signals.check()
        _compute(ctx, progress)
        signals.check()
        df = finish(ctx, figures, report)
        signals.check()
        signals.done()
        return df
    except Interrupted:
        raise
    except KeyboardInterrupt as e:
        stop = signals.stopped_by(e)
        if ctx is not None and ctx.store.locked:
            try:  # the signal may have landed between a chunk's parts and its manifest entry: record it now
                ctx.store.save_manifest()
            except (RunError, OSError):
                pass
            abort(ctx, e)
        raise Interrupted(stop.exit_code, stop_message(stop, ctx, _out_of(ctx, study, out, overrides))) from None
    finally:
        if installed:
            signals.uninstall()


def _out_of(ctx, study, out, overrides) -> Path | None:
    if ctx is not None:
        return ctx.store.out
    if out is not None:
        return Path(out)
    try:
        return default_out(as_study(study, overrides))
    except (InputError, ParamError, OSError, TypeError, ValueError):
        return None


def _compute(ctx: RunContext, progress: bool) -> None:
    """Every pending chunk, bucket by bucket; a stop or failure leaves every finished chunk saved."""
    try:
        from .compute.runner import BucketRunner  # imports jax: after configure()

        pending = ctx.pending()
        todo_rows = {b.index: sum(len(b.chunk_rows(c)) for bb, c in pending if bb is b) for b in ctx.buckets}
        prog = Progress(progress and bool(pending), ctx.buckets, todo_rows, len(ctx.table), ctx.rows_saved())
        try:
            for b, program in zip(ctx.buckets, ctx.programs):
                todo = [c for bb, c in pending if bb is b]
                if todo:
                    runner = BucketRunner(ctx.study.model, b, ctx.devices, batched=program)
                    _run_bucket(ctx, b, runner, todo, prog)
        finally:
            prog.close()
    except BaseException as e:
        if not isinstance(e, KeyboardInterrupt):
            abort(ctx, e)
        raise


def _run_bucket(ctx: RunContext, b, runner, todo: list[int], prog: Progress) -> None:
    prog.start_bucket(b, len(b.rows) - sum(len(b.chunk_rows(c)) for c in todo))
    key = dev.program_key(ctx.study.model.name, b.static, b.chunk_size, ctx.devices,
                          ctx.store.manifest["fingerprint"])
    # Pipelined: chunk c+1 is launched before chunk c is collected and written, so the device computes
    # while the host builds frames and writes parquet (JAX dispatch is asynchronous).
    pending, device_free_at = None, 0.0
    # Every chunk of a bucket is padded to its chunk size: one executable, compiled before the first chunk
    # runs unless this process compiled it earlier (shared_program).
    if runner.is_compiled(ctx.table, b.chunk_rows(todo[0]), b.chunk_size):
        prog.reusing(b)
    else:
        prog.compiling(b)
    for c in todo:
        launched = runner.launch_chunk(ctx.table, b.chunk_rows(c), b.chunk_size)
        if pending is not None:
            device_free_at = _store_chunk(ctx, b, runner, *pending, prog, device_free_at)
            signals.check()
        pending = (c, launched)
    if pending is not None:
        _store_chunk(ctx, b, runner, *pending, prog, device_free_at)
        signals.check()
    prog.end_bucket()
    dev.mark_compiled([key])


def _store_chunk(ctx: RunContext, b, runner, c: int, pending, prog: Progress, device_free_at: float) -> float:
    """Collect a launched chunk, write its parts, record it in the manifest; returns when the device was
    found done with it (where the next chunk's run time starts)."""
    name = chunk_name(b.index, c)
    slowest = ctx.slowest_s.get(b.index, 0.0)
    bound = max(ctx.stall_after_s, STALL_FACTOR * slowest)
    res = runner.collect(pending, ctx.table, ctx.trace_rows, device_free_at, stall_after_s=bound)
    if res is None:
        why = (f"the larger of stall_after_s = {ctx.stall_after_s:g} s and {STALL_FACTOR:g}x the slowest chunk of "
               f"its bucket, {slowest:.3g} s" if slowest else f"stall_after_s = {ctx.stall_after_s:g} s: no chunk of "
               f"its bucket had finished yet")
        raise Stalled(f"chunk {name} ({len(pending.rows)} rows, bucket {b.index + 1}) made no progress in "
                      f"{bound:.0f} s ({why}): the run is stopped, the device or one of its kernels may hang; "
                      f"that chunk's rows are not saved")
    ctx.slowest_s[b.index] = max(slowest, res.run_s)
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


def earlier_timing(m: dict) -> dict:
    """What the rows this run did not compute cost in the runs that did (their chunks' own compile and run
    seconds), and how many rows came from an earlier study version (carried; timed in that version's runs)."""
    this = len(m["runs"]) - 1
    done = [c for c in m["chunks"].values() if c.get("state") == "done"]
    # a chunk without a run number was adopted from parts an interrupted run renamed into place
    mine = [c for c in done if not c.get("carried") and c.get("run", -1) < this]
    return {"rows": sum(c["rows"] for c in mine), "runs": this,
            "rows_untimed": sum(c["rows"] for c in mine if "run" not in c),
            "compile_s": round(sum(c.get("compile_s", 0.0) for c in mine), 3),
            "run_s": round(sum(c.get("run_s", 0.0) for c in mine), 4),
            "rows_carried": sum(c["rows"] for c in done if c.get("carried"))}


def chunk_info(res) -> dict:
    return {"compile_s": round(res.compile_s, 3), "run_s": round(res.run_s, 4),
            "not_ok": int((res.metrics["status"] != "ok").sum())}


def column_docs(model) -> dict:
    """Unit and meaning of every output column, by role."""
    doc = lambda x: {"name": x.name, "unit": x.unit, "doc": x.doc}  # noqa: E731
    return {"params": [{**doc(p), "static": p.static, "kind": p.kind} for p in model.params],
            "metrics": [{**doc(m), "nan_ok": m.nan_ok, "dtype": getattr(m, "dtype", "float"),
                         "auxiliary": getattr(m, "auxiliary", False), "better": getattr(m, "better", "none"),
                         "inf_at": getattr(m, "inf_at", ""),
                         "non_finite": {k: v for k, v in (("inf", getattr(m, "inf_means", "")),
                                                          ("-inf", getattr(m, "neg_inf_means", "")),
                                                          ("NaN", getattr(m, "nan_means", ""))) if v}}
                        for m in model.metrics],
            "traces": [doc(m) for m in model.traces],
            "time_trace": model.time_trace,
            "status": {str(k): v for k, v in model.status_codes.items()} | {DIVERGED: "non-finite metric"}}


def make_figures(study: Study, store: Store, metrics: pd.DataFrame) -> list[str]:
    """The study's figures, from its model's registry; the manifest lists every file they wrote (the only
    figures --force may delete). Returns the names of the figures that failed with a bug of their own (the
    run goes on, the next run tries them again); a figure that cannot be written (a full disk, a read-only
    folder) is a RunError."""
    registry = study.model.figure_functions()
    fig_dir = store.figures_dir
    refuse_links(store.out)
    try:
        fig_dir.mkdir(exist_ok=True)
    except OSError as e:
        raise write_failed(fig_dir, e) from None
    before = {f.name: f.stat().st_mtime_ns for f in fig_dir.iterdir() if f.is_file()}
    traces = store.load_traces()
    made: list[Path] = []
    failed: list[str] = []

    def record() -> None:
        written = {f.name for f in fig_dir.iterdir() if f.is_file() and before.get(f.name) != f.stat().st_mtime_ns}
        written |= {p.name for p in made if p.parent.resolve() == fig_dir.resolve()}
        store.record_figures(written)  # with each file's sha256: --force deletes only those, unchanged

    try:
        for name in study.figures:
            try:
                made += [Path(p) for p in (registry[name](store.out, metrics, traces) or [])]
            except OSError as e:
                raise write_failed(Path(e.filename) if e.filename else fig_dir / name, e) from None
            except Exception as e:  # a figure bug must not cost the run: the data is saved and verified
                failed.append(name)
                print(f"sweep: figure {name!r} of model {study.model.name!r} failed "
                      f"({e.__class__.__name__}: {str(e)[:200]}); the results are saved", file=sys.stderr)
            signals.check()
    finally:
        record()  # also for a figure cut short: a half-written file is the engine's to redraw or delete
    return failed


def summary(df: pd.DataFrame, totals: dict, wall_s: float, devices, out: Path) -> None:
    d = dev.describe(devices)
    bad = int((df["status"] != "ok").sum()) if len(df) else 0
    rate = totals["rows_new"] / totals["run_s"] if totals["run_s"] > 0 else 0.0
    print(f"sweep: {len(df):,} rows ({totals['rows_new']:,} new, {totals['rows_resumed']:,} resumed, "
          f"{bad:,} not ok) in {wall_s:.1f} s: compile {totals['compile_s']:.1f} s, run {totals['run_s']:.1f} s "
          f"({rate:,.0f} cfg/s) on {d['count']}x {d['platform']} ({d['kind']}) -> {out}", file=sys.stderr)


def _warn_damaged(out, damaged: dict) -> None:
    if damaged:
        import warnings

        warnings.warn(f"{out}: {len(damaged)} chunks failed verification and are left out "
                      f"({'; '.join(f'{k}: {v}' for k, v in list(damaged.items())[:3])}); "
                      f"rerun the study to recompute them", stacklevel=3)


def load(out, kept: bool = False) -> pd.DataFrame:
    """The metrics table of a finished or partial run (verified parts only): the rows of the folder's current
    study; a run with no finished chunk gives no rows and the declared columns. `df.attrs["kept_rows"]` says
    how many other rows the folder keeps (of other studies: other values or precision); kept=True gives
    those instead, with their `precision` (their `row` numbers are of the study that computed them)."""
    if not isinstance(kept, bool):
        raise InputError(f"kept = {str(kept)[:60]!r} must be True or False")
    damaged: dict = {}
    reader = open_run(out)
    df = reader.load_kept(damaged) if kept else reader.load_metrics(damaged)
    _warn_damaged(out, damaged)
    df.attrs["kept_rows"] = reader.kept_rows()
    return df


def load_traces(out, kept: bool = False) -> pd.DataFrame | None:
    """The traces of load(out) (kept=True: of the kept rows); None where there are none."""
    if not isinstance(kept, bool):
        raise InputError(f"kept = {str(kept)[:60]!r} must be True or False")
    damaged: dict = {}
    reader = open_run(out)
    df = reader.load_traces(damaged, kept=kept)
    _warn_damaged(out, damaged)
    if df is not None:
        df.attrs["kept_rows"] = reader.kept_rows()
    return df
