"""`sweep tune`: check everything, compile the one program, run the gradient search, write the output folder
(sweep/tune/output.py: manifest, history, traces, figures, report)."""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ..compute import devices as dev
from ..execute import runlog, signals
from ..errors import InputError, Interrupted, RunError
from ..store.provenance import code_fingerprint
from ..input.space import expand
from ..store.files import check_out_path, now
from ..store.folder import Store
from ..store.provenance import git_commit
from ..input.study import Study, load_study
from . import output
from .figure import tune_figures
from .objective import make_objective
from .optimise import Result, Search, optimise
from .progress import LossBar
from .spec import TuneSpec, parse_tune
from .target import load_target_file, make_target
from .xla_log import XlaMessages


def output_dir(study: Study, out) -> Path:
    """--out, or results/<name>."""
    return check_out_path(Path(out)) if out is not None else Path("results") / study.name


def tune(study_path, out=None, *, overrides=None, device: str | None = None, progress: bool = True,
         figures: bool = True, report: bool = True, force: bool = False) -> pd.DataFrame:
    """Tune the study's [tune.params] (see the package docstring), with overrides as `sweep run` takes them
    (["tune.steps=5", "fixed.duration_s=2"]); returns the history, one row per step and restart, also
    written to <out>/history.parquet. <out> must be new or empty, or hold a tune of the same study that did
    not finish (it is tuned again); an earlier tune there is replaced only with force=True. What the command
    shows goes to <out>/run.log too. Ctrl-C / SIGTERM raise sweep.Interrupted after saving the steps done."""
    t0 = time.perf_counter()
    study = load_study(study_path, overrides)
    spec = parse_tune(study)
    if study.grid or study.cases or study.sample:
        raise InputError(f"{study.path}: a tune study tunes one configuration: give the other parameters in "
                         f"[fixed], not [grid], [[cases]] or [sample]")
    table = expand(study)
    out = output_dir(study, out)
    output.check_output_dir(out, study, force)
    target_df = None
    if spec.objective == "fit_trace" and isinstance(spec.target, str):
        target_df = load_target_file(spec.target, spec.channels, Path(study.path).parent, study.model.time_trace)
    dev.configure(device, study.precision)
    devices = dev.select_devices(device)
    installed = signals.install()  # Ctrl-C and SIGTERM as signals.Stopped (sweep/signals.py)
    store = Store(out)
    manifest = search = None
    written = False
    try:
        store.lock()  # one run per folder, for the whole run
        earlier = output.earlier_tune(out)  # again, now that no other run can change it
        replaced = output.check_output_dir(out, study, force)
        manifest = first_manifest(study, spec, devices)
        output.write_manifest(out, manifest)
        written = True
        runlog.attach(out, f"sweep tune {study.path}" + "".join(f" {o}" for o in study.overrides)
                      + f" --out {out}" + (" --force" if force else ""))
        if replaced:
            print(replaced, file=sys.stderr)
        if earlier is not None:
            output.remove_earlier(out, earlier)
        # in a thread of its own (tracing, XLA's compile, the small programs of the start and the target):
        # a signal meets the main thread waiting, never inside a call into XLA
        search, target, manifest["xla_messages"], manifest["timing"] = signals.in_thread(
            lambda: prepare(study, spec, table, target_df, progress), "tune compile")
        bar = LossBar(progress, spec.steps + 1, f"tune {','.join(spec.names)}")
        try:
            result = optimise(search, bar)
        finally:
            bar.close()
        signals.check()
        hist = finish(out, manifest, study, spec, search, result, target, t0, figures, report)
        signals.check()
        signals.done()
        return hist
    except Interrupted:
        raise
    except KeyboardInterrupt as e:
        stop = signals.stopped_by(e)
        saved = save_stopped(out, manifest, spec, search, t0) if written else \
            f"before the tune began: nothing was written in {str(out)!r}"
        raise Interrupted(stop.exit_code, f"sweep tune: stopped by {stop.name}; {saved}; rerun the same command "
                          f"to tune again") from None
    finally:
        if not written:
            store.abandon()  # a folder this tune created and wrote no manifest into is removed; unlocks
        store.unlock()
        runlog.release()
        if installed:
            signals.uninstall()


def first_manifest(study: Study, spec: TuneSpec, devices) -> dict:
    model = study.model
    params = [{"name": n, "param": spec.element_of(i)[0], "index": spec.element_of(i)[1],
               "unit": model.param(spec.element_of(i)[0]).unit, "init": float(spec.init[i]),
               "low": float(spec.low[i]), "high": float(spec.high[i]), "log": bool(spec.log[i])}
              for i, n in enumerate(spec.names)]
    fingerprint = code_fingerprint(model)
    return {
        "format": output.FORMAT, "kind": output.KIND, "model": model.name,
        "study": {"path": str(study.path), "name": study.name, "sha256": study.sha256, "text": study.text,
                  "overrides": list(study.overrides), "effective": study.raw},
        "tune": {"objective": spec.objective, "channels": list(spec.channels), "time": model.time_trace,
                 "optimizer": spec.optimizer, "learning_rate": spec.learning_rate, "steps": spec.steps,
                 "restarts": spec.restarts, "seed": spec.seed, "gradient": spec.gradient_mode(),
                 "target": spec.target if isinstance(spec.target, (dict, str)) else None,
                 "params": params, "units": {c.name: c.unit for c in model.traces}},
        "state": "running", "steps_done": 0, "started_at": now(), "finished_at": None,
        "files": {}, "figures": [], "result": None, "timing": {}, "xla_messages": [],
        "versions": fingerprint["versions"], "fingerprint": fingerprint,
        "git_commit": git_commit(Path(__file__).resolve().parent), "device": dev.describe(devices),
        "jax_flags": dev.jax_flags(),
    }


def prepare(study: Study, spec: TuneSpec, table, target_df=None, progress: bool = False):
    """The compiled search, with the target (fit_trace) made by the same program; returns (search, target
    traces or None, XLA's slow-compile alarms, timing)."""
    obj = make_objective(study, spec, table)
    search = Search(spec, obj)
    if progress:
        print(f"tune: tracing and compiling the program (loss, gradient and update of {spec.restarts} "
              f"restart{'s' if spec.restarts > 1 else ''}; the only one this tune compiles)", file=sys.stderr,
              flush=True)
    xla = XlaMessages()
    try:
        search.compile(xla.captured)
    except ValueError as e:
        if "Reverse-mode differentiation does not work" not in str(e):
            raise
        raise InputError(reverse_mode_problem(study)) from None
    timing = {"trace_s": round(search.trace_s, 2), "compile_s": round(search.compile_s, 2), "programs": 1}
    target = None
    if obj.kind.uses_target:
        t = time.perf_counter()
        made = make_target(spec, obj, search.traces_at, study.model.time_trace, target_df)
        search.obj = obj.with_data(target=made.values, mask=made.mask)
        target = {c: np.asarray(v) for c, v in made.values.items()}
        timing["target_s"] = round(time.perf_counter() - t, 2)
    return search, target, xla.alarms, timing


def reverse_mode_problem(study: Study) -> str:
    """What to change when the model's evaluate holds a loop reverse mode cannot go through (a while loop)."""
    model = study.model
    documented = [p for p in model.params if p.static and "reverse-mode" in (p.doc or "")]
    hint = "; ".join(f"{p.name} = {study.fixed.get(p.name, p.default)!r} ({p.doc})" for p in documented)
    example = f" (e.g. fixed.{documented[0].name}=1)" if documented else ""
    return (f"model {model.name!r} at this configuration runs a loop that reverse-mode gradients cannot go through "
            f"(a lax.while_loop)" + (f"; its parameters say: {hint}; change them in [fixed]{example}" if hint else
                                     "; the model must use lax.scan (a fixed trip count) where gradients flow")
            + "; or differentiate in forward mode, which goes through it: tune.gradient=forward (one jvp per "
              "tuned number)")


def best_row(hist: pd.DataFrame) -> pd.Series | None:
    finite = hist[np.isfinite(hist["loss"])]
    return None if finite.empty else finite.loc[finite["loss"].idxmin()]


def result_record(spec: TuneSpec, hist: pd.DataFrame, best: pd.Series) -> dict:
    """best.json's content, also the manifest's "result"."""
    first = hist[(hist["step"] == 0) & (hist["restart"] == 0)]
    return {"best": {n: float(best[n]) for n in spec.names}, "best_loss": float(best["loss"]),
            "best_step": int(best["step"]), "best_restart": int(best["restart"]),
            "init": dict(zip(spec.names, spec.init.tolist())),
            "initial_loss": float(first["loss"].iloc[0]) if len(first) else None}


def finish(out: Path, manifest: dict, study: Study, spec: TuneSpec, search: Search, result: Result, target,
           t0: float, figures: bool, report: bool) -> pd.DataFrame:
    hist = result.history
    output.write_history(out, manifest, hist)
    output.write_traces(out, manifest, {"initial": result.initial, "best": result.best, "target": target})
    best = best_row(hist)
    manifest.update(state="finished", steps_done=spec.steps + 1, finished_at=now())
    manifest["timing"].update(run_s=round(result.run_s, 2), wall_s=round(time.perf_counter() - t0, 2))
    if best is None:
        output.write_manifest(out, manifest)
        raise RunError(f"every loss of every restart was non-finite ({len(hist)} steps): the model diverged "
                       f"from every start; the history is in history.parquet. Start closer to the target "
                       f"([tune.params] init), narrow the bounds, or shorten the run")
    manifest["result"] = result_record(spec, hist, best)
    output.write_json(out / output.BEST, {"study": str(study.path), "study_sha256": study.sha256,
                                          "model": study.model.name, "objective": spec.objective,
                                          "channels": list(spec.channels), **manifest["result"],
                                          "timing": manifest["timing"], "finished_at": manifest["finished_at"]})
    signals.check()  # safe points between the long steps of the end: a swallowed signal stops here at the latest
    if figures:
        manifest["figures"] = tune_figures(out / "figures", manifest, hist, output.read_traces(out, manifest))
        signals.check()
    if spec.objective == "steady":
        from .designs import steady_outputs

        best_p = np.array([manifest["result"]["best"][n] for n in spec.names], float)
        steady_outputs(out, study, spec, search.obj, best_p, search)
        manifest["files"].update(output.listed(out, output.STEADY_FILES))
        manifest["figures"] = [*manifest["figures"], *(["steady.png"] if (out / "figures" / "steady.png").is_file()
                                                       else [])]
    output.write_manifest(out, manifest)
    signals.check()
    if report:
        from .report import write_tune_report

        write_tune_report(out)
    r, t = manifest["result"], manifest["timing"]
    print(f"tune: best {', '.join(f'{n} = {v:.6g}' for n, v in r['best'].items())} "
          f"(loss {r['best_loss']:.4g}, step {r['best_step']}, restart {r['best_restart']}) in {t['wall_s']:.1f} s "
          f"(trace {t['trace_s']:.1f} s, compile {t['compile_s']:.1f} s, {spec.steps + 1} steps "
          f"{t['run_s']:.1f} s) -> {out}", file=sys.stderr)
    return hist


def save_stopped(out: Path, manifest: dict, spec: TuneSpec, search: Search | None, t0: float) -> str:
    """The steps done before a stop, saved with a manifest that says so; returns what was saved."""
    partial = getattr(search, "partial", None)
    try:
        manifest.update(state="stopped", finished_at=None)
        manifest["timing"]["wall_s"] = round(time.perf_counter() - t0, 2)
        if partial is not None and len(partial.history):
            output.write_history(out, manifest, partial.history)
            output.write_traces(out, manifest, {"initial": partial.initial, "best": partial.best})
            manifest["steps_done"] = int(partial.history["step"].max()) + 1
            best = best_row(partial.history)
            manifest["result"] = result_record(spec, partial.history, best) if best is not None else None
        output.write_manifest(out, manifest)
    except (RunError, OSError):
        return f"nothing could be saved in {str(out)!r}"
    done = manifest["steps_done"]
    return (f"{done} of {spec.steps + 1} steps are saved in {str(out)!r} (sweep show {out})" if done else
            f"before the first step (nothing computed; {str(out)!r} holds a manifest saying so)")
