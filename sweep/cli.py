"""`sweep run | plan | show | ls | compare | report | export | info | tune` (tune: see sweep/tune/)."""
from __future__ import annotations

import argparse
import os
import sys
import threading
import warnings
from pathlib import Path

from .execute import signals  # the standard library only: installed before anything heavy is imported

EPILOG_RUN = """overrides (Hydra-like, validated like the file; the manifest stores the effective study):
  grid.damping=1,5,20        a grid (comma list or TOML [1, 5, 20]); moves the parameter out of [fixed]
  fixed.duration_s=10        a fixed value; fixed.drag_model=crossflow takes a bare string
  sample.n=512  sample.ranges.damping=[1.0,40.0]  output.traces=8  name=other  ~grid.wind_speed (remove)

an earlier run in --out: the same study is resumed (parts verified, damaged ones recomputed); a changed
study keeps every row whose config_id is unchanged and computes only the new ones; the rows it no longer
names stay in --out (out of its view) and come back, not recomputed, when a study names them again;
--prune deletes those, --force deletes and recomputes all.
Ctrl-C / SIGTERM stop with every finished chunk saved (exit 130 / 143); rerun the command to resume."""

EPILOG_TUNE = """overrides (as `sweep run` takes them; the manifest stores the effective study):
  tune.steps=5  tune.learning_rate=0.1  tune.restarts=1     the search
  tune.params.damping.init=10  tune.target.damping=25       one field of a tuned parameter / the target
  tune.batch.n=8  tune.batch.ranges.wind_speed=[-7,-3]      the steady objective's conditions
  fixed.duration_s=2                                        the configuration

--out must be new or empty, or hold a tune of this same study that did not finish (a stopped one: it is
tuned again from the start); a finished tune, or one of another study, is refused unless --force replaces it.

writes <out>/manifest.json, run.log, history.parquet (step, restart, parameters, loss, grad_norm, skipped),
traces.parquet, best.json, figures/{loss,path,fit}.png and report.html; `sweep show`, `ls`, `report` and
`compare` read it. A number changed by an override reuses the compiled program (persistent compile cache);
a changed structure (a static parameter such as duration_s, the tuned names, the restarts) compiles anew.
Ctrl-C / SIGTERM stop with the steps done saved (exit 130 / 143)."""


STACK = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "optax")


def version_text() -> str:
    """`sweep --version`: the package's version and the stack it runs on (read from the installed packages'
    metadata, nothing imported)."""
    from importlib import metadata
    import platform

    def version(pkg):
        try:
            return metadata.version(pkg)
        except metadata.PackageNotFoundError:
            return None

    stack = [f"{pkg} {v}" for pkg in STACK if (v := version(pkg))]
    return f"sweep {version('sweep-engine') or '(not installed)'} (python {platform.python_version()}, " \
           f"{', '.join(stack)})"


class _Version(argparse.Action):
    def __init__(self, option_strings, dest, **kw):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        print(version_text(), flush=True)
        parser.exit()


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="sweep", description="GPU-batched parameter sweeps in JAX")
    ap.add_argument("--version", action=_Version, help="the package's version and its stack (jax, mujoco, ...)")
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run a study file", epilog=EPILOG_RUN,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    _study_args(r)
    r.add_argument("--dry-run", action="store_true", help="print the plan (as `sweep plan`) and stop")
    r.add_argument("--resume", action="store_true", help="only resume: exit 2, running nothing, unless "
                   "--out holds an earlier run of this same study version (without it: resume such a run, "
                   "grow a changed study's run, or start fresh in an empty --out)")
    r.add_argument("--force", action="store_true", help="start afresh: delete the files an earlier run wrote in "
                   "--out (its parts, manifest, report and listed figures; nothing else) and recompute every row")
    r.add_argument("--prune", action="store_true", help="delete the rows the folder keeps for other studies "
                   "(rows this study does not name: other values or precision), saying what it deletes; without "
                   "it they stay in --out and come back, not recomputed, when a study names them again")
    r.add_argument("--allow-changed-code", action="store_true", help="resume although the model's code or "
                   "the package versions changed since the rows in --out were computed (recorded in the "
                   "manifest)")
    r.add_argument("--stall-after", type=float, default=3600.0, metavar="S", help="stop the run (exit 3, the "
                   "finished chunks kept) when a chunk is still running after the larger of S seconds and 20x "
                   "the slowest chunk of its bucket so far: a device or kernel that hangs (default 3600; the "
                   "local backend: Ray retries its own tasks)")
    r.add_argument("--no-progress", action="store_true", help="no progress bars")
    r.add_argument("--no-figures", action="store_true", help="skip the study's figures")
    r.add_argument("--no-report", action="store_true", help="skip <out>/report.html")
    r.add_argument("--backend", choices=["local", "ray"], default="local", help="where chunks run")
    r.add_argument("--address", help="Ray cluster address (with --backend ray)")
    p = sub.add_parser("plan", help="what a run would do (rows, buckets, chunk sizes, memory, cached "
                       "programs, warnings), computing and writing nothing", epilog=EPILOG_RUN,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    _study_args(p)
    s = sub.add_parser("show", help="summary of a finished or partial run")
    s.add_argument("out", help="results/<name>")
    s.add_argument("--sort", help="metric to rank rows by (prefix '-' for largest first)")
    s.add_argument("--top", type=int, default=10, help="rows listed with --sort (default 10)")
    s.add_argument("--columns", help="comma-separated columns of the listed rows (default: swept "
                   "parameters, the sort metric, status)")
    ls = sub.add_parser("ls", help="the runs in a results folder: state, rows, when")
    ls.add_argument("folder", nargs="?", default="results")
    c = sub.add_parser("compare", help="two runs: the configurations they share and the metric differences")
    c.add_argument("a")
    c.add_argument("b")
    c.add_argument("--metrics", help="comma-separated metrics (default: all numeric)")
    c.add_argument("--report", nargs="?", const="", metavar="PAGE",
                   help="also write one HTML page: both runs on shared axes and the per-row differences "
                   "(default PAGE: compare_A_B.html in the current folder)")
    rp = sub.add_parser("report", help="write <out>/report.html (self-contained: figures embedded)")
    rp.add_argument("out")
    rp.add_argument("--sort", help="metric of the best-rows table (prefix '-' for largest first)")
    rp.add_argument("--top", type=int, default=10)
    e = sub.add_parser("export", help="a run's table as CSV for a spreadsheet (verified rows only)")
    e.add_argument("out", help="results/<name>")
    e.add_argument("--csv", nargs="?", const="-", default="-", metavar="FILE",
                   help="write the CSV to FILE (without FILE, or with '-': to standard output)")
    e.add_argument("--traces", action="store_true", help="the time series (long format) instead of the metrics")
    i = sub.add_parser("info", help="devices, versions, compile cache location and the models; with MODEL: its "
                       "parameters (unit, default, allowed values, static or traced), metrics and statuses")
    i.add_argument("model", nargs="?", help="a registered model (see `sweep info`)")
    t = sub.add_parser("tune", help="tune parameters by gradient search (optax)", epilog=EPILOG_TUNE,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    t.add_argument("study", help="studies/<name>.toml with a [tune] table")
    t.add_argument("overrides", nargs="*", help="section.key=value changes of the study (see below)")
    t.add_argument("--out", help="output directory (default results/<study name>): new or empty, or holding a "
                   "tune of this study that did not finish (it is tuned again); an earlier tune there is refused "
                   "unless --force")
    t.add_argument("--force", action="store_true", help="replace the earlier tune in --out (its files: "
                   "history, traces, best.json, figures, report; nothing else)")
    t.add_argument("--device", choices=["cpu", "gpu"], help="platform (default: JAX's default)")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.add_argument("--no-figures", action="store_true", help="skip figures/{loss,path,fit}.png")
    t.add_argument("--no-report", action="store_true", help="skip <out>/report.html")
    return ap


def _study_args(p) -> None:
    p.add_argument("study", help="studies/<name>.toml")
    p.add_argument("overrides", nargs="*", help="section.key=value changes of the study (see below)")
    p.add_argument("--out", help="output directory (default results/<study name>)")
    p.add_argument("--chunk", type=int, help="configurations per chunk (default: from device memory)")
    p.add_argument("--device", choices=["cpu", "gpu"], help="platform (default: JAX's default)")
    p.add_argument("--max-rows", type=int, default=None, help="confirm a sweep larger than 1,000,000 rows")


VALUE_OPTIONS = ("--sort",)


def join_dash_values(argv: list[str]) -> list[str]:
    """`--sort -METRIC` as `--sort=-METRIC`: argparse takes a value that starts with '-' for an option."""
    out, i = [], 0
    while i < len(argv):
        a = argv[i]
        if a in VALUE_OPTIONS and i + 1 < len(argv) and argv[i + 1].startswith("-") \
                and not argv[i + 1].startswith("--") and len(argv[i + 1]) > 1:
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def main(argv=None) -> int:
    """The command line; Ctrl-C and SIGTERM at any moment end with one line and exit 130 / 143."""
    installed = signals.install()
    try:
        rc = _main(argv)
    except KeyboardInterrupt as e:  # before the command's own handling began (imports, parsing)
        rc = _stopped(e, argv)
    finally:
        if installed:
            signals.uninstall()
        if argv is None:  # the program itself: its command is done (the line is printed), and a signal
            signals.ignore_until_exit()  # while Python shuts down would only end it with -2 / -15
    if argv is None:
        leave_now(rc)
    return rc


def leave_now(rc: int) -> None:
    """End the process of the command line at once, its command done (its files written and closed, its line
    printed), instead of through the interpreter's own end: that tears down every module of JAX, XLA and
    pandas, seconds on a loaded machine during which a Ctrl-C does nothing, and it ends a computation's thread
    still running (a chunk or a compile left behind by a signal or a stall) by unwinding it through XLA's C++
    frames, which aborts the process (exit -6, "FATAL: exception not rethrown") after the line. A Ray driver
    (--backend ray) ends normally unless a computation's thread runs: Ray ends its local cluster at the exit."""
    computing = any(t.daemon and t.is_alive() for t in threading.enumerate() if t is not threading.main_thread())
    if computing or "ray" not in sys.modules:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(rc)


def stderr_back() -> None:
    """File descriptor 2 back on the terminal if a signal stopped a block that had redirected it (XLA's
    messages of a tune's compile, sweep/tune/xla_log.py), before the command's last line is printed."""
    xla_log = sys.modules.get("sweep.tune.xla_log")
    if xla_log is not None:
        xla_log.restore_stderr()


def _stopped(e: KeyboardInterrupt, argv) -> int:
    stop = signals.stopped_by(e)
    stderr_back()
    cmd = next((a for a in (sys.argv[1:] if argv is None else argv) if not str(a).startswith("-")), "")
    what = {"run": "before the run started: no row was computed or written; rerun the same command to start",
            "tune": "before the tune started: nothing was written; rerun the same command to start",
            "report": "; report.html is not rewritten (the one before, if any, is unchanged)"}.get(
        str(cmd), "; nothing was written")
    sep = " " if what.startswith("before") else ""
    print(f"sweep: stopped by {stop.name}{sep}{what}", file=sys.stderr)
    return stop.exit_code


def _main(argv) -> int:
    from .errors import USER_ERRORS, Interrupted, Stalled, describe

    ap = _parser()
    argv = join_dash_values([str(a) for a in (sys.argv[1:] if argv is None else argv)])
    args, extra = ap.parse_known_args(argv)
    if extra:  # overrides after an option (`run x.toml --out o grid.a=1`) are left over by argparse
        unknown = [a for a in extra if a.startswith("-") and not a.startswith("~")]
        if unknown or args.cmd not in ("run", "plan", "tune"):
            ap.error(f"unrecognized arguments: {' '.join(unknown or extra)}")
        args.overrides = [*args.overrides, *extra]
    warnings.filterwarnings("ignore", message="Failed to import warp")
    try:
        signals.in_thread(lambda: import_for(args), "imports")
        rc = _dispatch(args)
        signals.check()  # a signal a callback swallowed still ends the command as stopped
        return rc
    except Stalled as e:  # its computation's thread is left running: main() ends the process at once
        print(describe(e), file=sys.stderr)
        return e.exit_code
    except USER_ERRORS as e:
        print(describe(e), file=sys.stderr)
        return 2
    except Interrupted as e:
        stderr_back()
        print(e.message, file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt as e:
        return _stopped(e, [args.cmd])
    except BrokenPipeError:  # `sweep show ... | head`: the reader left; not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as e:
        where = f" {e.filename!r}" if getattr(e, "filename", None) else ""
        print(f"Error: {e.strerror or e.__class__.__name__}{where}. The results already written are kept; "
              f"fix the cause and rerun the same command.", file=sys.stderr)
        return 2


# What each command imports (the engine's modules and through them JAX, pandas, ...): imported first in a thread
# of their own while the main thread waits, so that a signal meanwhile stops the command at once (a signal is
# never raised into an import, sweep/execute/signals.py; seconds of imports would hold it back)
COMMAND_MODULES = {
    "run": (".api", ".execute.runlog"),
    "plan": (".execute.plan",),
    "tune": (".tune", ".tune.output", ".execute.runlog"),
    "show": (".report.summary", ".tune.output", ".tune.summary"),
    "ls": (".report.summary",),
    "compare": (".report.summary", ".tune.output", ".tune.summary"),
    "report": (".report.page", ".store.reading", ".tune.output", ".tune.report", "matplotlib.pyplot"),
    "export": (".report.export",),
    "info": (".report.model_info", ".registry", ".compute.devices", "jax"),
}


def import_for(args) -> None:
    import importlib

    draws = args.cmd in ("run", "tune") and not (args.no_figures and args.no_report) and not (
        args.cmd == "run" and args.dry_run)
    for name in (*COMMAND_MODULES.get(args.cmd, ()), *(("matplotlib.pyplot",) if draws else ())):
        importlib.import_module(name, __package__)


def _dispatch(args) -> int:
    if args.cmd in ("run", "plan"):
        if args.cmd == "plan" or args.dry_run:
            from .execute.plan import plan_text

            print(plan_text(args.study, args.out, overrides=args.overrides, chunk=args.chunk, device=args.device,
                            max_rows=args.max_rows, force=getattr(args, "force", False),
                            prune=getattr(args, "prune", False),
                            resume=True if getattr(args, "resume", False) else None), flush=True)
        else:
            common = dict(overrides=args.overrides, resume=True if args.resume else None, force=args.force,
                          prune=args.prune,
                          chunk=args.chunk, max_rows=args.max_rows, progress=not args.no_progress,
                          figures=not args.no_figures, report=not args.no_report,
                          allow_changed_code=args.allow_changed_code)
            from .execute import runlog

            with runlog.capture():  # <out>/run.log: what this command shows, once the run's manifest is written
                if args.backend == "ray":
                    from .execute.ray_backend import run_ray

                    run_ray(args.study, args.out, address=args.address, **common)
                else:
                    from .api import run

                    run(args.study, args.out, device=args.device, stall_after_s=args.stall_after, **common)
    elif args.cmd in ("show", "report", "compare") and _tune_outputs(args):
        _dispatch_tune_output(args)
    elif args.cmd == "show":
        from .report.summary import show

        print(show(Path(args.out), sort=args.sort, top=args.top, columns=args.columns), flush=True)
    elif args.cmd == "ls":
        from .report.summary import ls

        print(ls(Path(args.folder)), flush=True)
    elif args.cmd == "compare":
        from .report.summary import compare

        print(compare(Path(args.a), Path(args.b), metrics=args.metrics), flush=True)
        if args.report is not None:
            from .report.compare_page import write_compare_report

            page = Path(args.report or f"compare_{Path(args.a).name}_{Path(args.b).name}.html")
            print(write_compare_report(Path(args.a), Path(args.b), page, metrics=args.metrics), flush=True)
    elif args.cmd == "report":
        from .report.page import write_report
        from .store.reading import open_run

        print(write_report(open_run(Path(args.out)), sort=args.sort, top=args.top), flush=True)
    elif args.cmd == "export":
        from .report.export import export_csv

        said = export_csv(Path(args.out), args.csv, traces=args.traces)
        if said:
            print(said, flush=True)
    elif args.cmd == "info":
        if args.model:
            from .report.model_info import model_info
            from .registry import get_model

            print(model_info(get_model(args.model)), flush=True)
        else:
            print(info(), flush=True)
    elif args.cmd == "tune":
        from .execute import runlog
        from .tune import tune

        with runlog.capture():  # <out>/run.log, as a run writes it
            tune(args.study, args.out, overrides=args.overrides, device=args.device,
                 progress=not args.no_progress, figures=not args.no_figures, report=not args.no_report,
                 force=args.force)
    return 0


def _tune_outputs(args) -> bool:
    """show / report / compare of tune outputs (sweep/tune/summary.py, report.py read those)."""
    from .tune.output import is_tune_output

    paths = [args.a, args.b] if args.cmd == "compare" else [args.out]
    kinds = [is_tune_output(Path(p)) for p in paths]
    if any(kinds) and not all(kinds):
        from .errors import InputError

        raise InputError(f"{paths[kinds.index(True)]!r} is a tune output and {paths[kinds.index(False)]!r} is "
                         f"not: compare needs two sweeps or two tunes")
    return all(kinds)


def _dispatch_tune_output(args) -> None:
    from .tune import summary

    if args.cmd == "show":
        print(summary.show_tune(Path(args.out), sort=args.sort, top=args.top, columns=args.columns), flush=True)
    elif args.cmd == "compare":
        print(summary.compare_tune(Path(args.a), Path(args.b), metrics=args.metrics), flush=True)
    else:
        from .tune.report import write_tune_report

        if args.sort is not None:
            from .errors import InputError

            raise InputError(f"--sort {args.sort!r}: a tune report lists its steps by loss; --sort is for sweeps")
        print(write_tune_report(Path(args.out), top=args.top), flush=True)


def info() -> str:
    import jax

    from .compute import devices as dev

    from . import registry

    devs = jax.devices()
    lines = ["devices   " + ", ".join(f"{d.platform}:{d.id} ({getattr(d, 'device_kind', '')})" for d in devs),
             "versions  " + ", ".join(f"{k} {v}" for k, v in dev.versions().items()),
             f"cache     {dev.cache_dir()}  (set SWEEP_CACHE_DIR to move it)",
             f"models    {', '.join(registry.available())}  (`sweep info MODEL`: its parameters, metrics, statuses)"]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
