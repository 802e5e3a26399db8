"""The tether's speed levers on one GPU, each timed the moment it is compiled, inside one bounded command.

    python bench/gpu_levers.py --out OUTDIR [--levers base,autotune0,...] [--deadline 520] [--parallel 2]
    python bench/gpu_levers.py --list
    python bench/gpu_levers.py --out OUTDIR --small          # the same jobs on a 3-link tether (any machine)

Each lever is its own worker process (bench/jobs.py): it builds its table, traces and lowers the engine's
program (plan -> BucketRunner, the same path as `sweep run`), compiles it with XLA, and waits; the driver runs
the compiled workers on the device one at a time, so every run time has the device to itself. At most
`--parallel` programs compile at once (an MJX compile is a minute or more of multi-threaded host work; more at
once slows each). Levers are started in the order given, most informative first, and none is started with
less than `--start-if-left` seconds of the deadline left. Every finished lever is appended to
OUTDIR/levers.jsonl at once and the table (OUTDIR/levers.md) is rewritten, so a deadline, a kill or a lost
machine leaves every number measured so far. The persistent compilation cache is off in the workers: every
compile time is a cold compile.

Per lever: trace + lowering seconds (Python: MJX traced into StableHLO), XLA compile seconds, the fastest of
`repeats` runs, env-steps/s (configurations x MuJoCo steps / run seconds), the projection to 4096 x 60 s at the
lever's dt, the rows not ok, and for the profiled levers the device kernels per MuJoCo step and device time
per step (a second run under jax.profiler).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path

import jobs  # bench/jobs.py: bench/ is on sys.path when a script of it runs

CMDBUF_ALL = "--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL"
# name -> (fixed overrides, configurations, simulated seconds, XLA_FLAGS, what it answers)
LEVERS = {
    "base": ({}, 4096, 0.5, "", "the paper default (connect, dt 1 ms, Newton 4 x ls 4): step and compile, profiled"),
    "autotune0": ({}, 4096, 0.5, "--xla_gpu_autotune_level=0", "compile without XLA's autotuning (same program)"),
    "newton1_ls1": ({"solver_iterations": 1, "ls_iterations": 1}, 4096, 0.5, "",
                    "one Newton iteration, one line-search step: no solver while-loop"),
    "cmdbuf_loops": ({}, 4096, 0.5, CMDBUF_ALL, "CUDA graphs for the loop bodies too (command buffers)"),
    "b16384": ({}, 16384, 0.5, "", "4x the batch: launch-bound steps grow less than 4x"),
    "rigid1": ({"bridle": "rigid"}, 4096, 0.5, "", "no constraint rows (rigid bridle), dt 1 ms: the smooth "
               "dynamics' share of the step"),
    "links8": ({"n_links": 8}, 4096, 0.5, "", "8 main links: compile and step against the tree depth"),
    "links16": ({"n_links": 16}, 4096, 0.5, "", "16 main links"),
    "cg": ({"solver": "CG"}, 4096, 0.5, "", "conjugate gradient instead of Newton"),
    "sparse": ({"jacobian": "sparse"}, 4096, 0.5, "", "MJX's sparse mass matrix"),
    "unroll5": ({"steps_per_iteration": 5}, 4096, 0.5, "", "5 MuJoCo steps per loop iteration"),
    "no_triton_gemm": ({}, 4096, 0.5, "--xla_gpu_enable_triton_gemm=false", "dots by cuBLAS, no Triton GEMM "
                       "fusions to autotune (compile)"),
    "llvm_o0": ({}, 4096, 0.5, "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true",
                "LLVM without its expensive passes (compile; kernels may be slower)"),
    "newton1_ls1_b16384": ({"solver_iterations": 1, "ls_iterations": 1}, 16384, 0.5, "",
                           "newton1_ls1 at 4x the batch"),
}
PROFILED = {"base", "newton1_ls1"}
SMALL = {"n_links": 3, "branch_links": 1, "n_branches": 3}


def specs(names: list[str], work: Path, small: bool, repeats: int) -> list[dict]:
    out = []
    for name in names:
        if name not in LEVERS:
            raise SystemExit(f"unknown lever {name!r}; one of {', '.join(LEVERS)}")
        fixed, n, duration, flags, _ = LEVERS[name]
        fixed = dict(fixed)
        links = fixed.pop("n_links", 28)
        if small:
            n, duration, links = (64 if n <= 4096 else 256), 0.1, 3
            fixed.update({k: v for k, v in SMALL.items() if k != "n_links"})
        env = {"XLA_FLAGS": " ".join(x for x in (os.environ.get("XLA_FLAGS", ""), flags) if x)} if flags else {}
        spec = {"name": name, "table": "bench_tether", "precision": "float32", "n": n, "duration": duration,
                "fixed": fixed, "n_links": links, "env": env, "out": str(work / f"{name}.npz"),
                "no_cache": True, "repeats": repeats, "xla_flags": flags}
        if name in PROFILED:
            spec["profile"] = str(work / f"profile_{name}")
        out.append(spec)
    return out


def row_of(spec: dict, r: dict) -> dict:
    """One lever's line of the table from its spec and its worker's result."""
    row = {"lever": spec["name"], "configs": spec["n"], "n_links": spec["n_links"],
           "fixed": spec["fixed"], "xla_flags": spec["xla_flags"]}
    for k in ("trace_lower_s", "xla_compile_s", "run_s", "runs_s", "not_ok", "steps", "nv", "neq", "device",
              "bytes_per_config", "profile", "error"):
        if k in r:
            row[k] = r[k]
    if "run_s" in r and r.get("steps"):
        rate = spec["n"] * r["steps"] / r["run_s"]
        dt = float(spec["fixed"].get("dt_s", 0.001))
        row["env_steps_per_s"] = rate
        row["wall_s_4096x60s"] = 4096 * (60.0 / dt) / rate if spec["n"] >= 4096 else None
    elif "error" not in row:
        row["error"] = f"no result (log: work/logs/{spec['name']}.log)"
    return row


def table_md(rows: list[dict], header: str) -> str:
    lines = [header, "",
             "| lever | configs | nv | trace+lower s | XLA compile s | run s | M env-steps/s | 4096 x 60 s (s) | "
             "kernels / step | device us / step | not ok |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]

    def f(x, fmt):
        return format(x, fmt) if isinstance(x, (int, float)) else "-"

    for r in rows:
        if "env_steps_per_s" not in r:
            lines.append(f"| {r['lever']} | {r['configs']} | - | {f(r.get('trace_lower_s'), '.1f')} | "
                         f"{f(r.get('xla_compile_s'), '.1f')} | - | - | - | - | - | {r.get('error', '')} |")
            continue
        p = r.get("profile") or {}
        lines.append(
            f"| {r['lever']} | {r['configs']} | {r.get('nv', '-')} | {r['trace_lower_s']:.1f} | "
            f"{r['xla_compile_s']:.1f} | {r['run_s']:.3f} | {r['env_steps_per_s'] / 1e6:.3f} | "
            f"{f(r.get('wall_s_4096x60s'), '.0f')} | {f(p.get('kernels_per_step'), '.0f')} | "
            f"{f(p.get('device_busy_us_per_step'), '.0f')} | {r.get('not_ok', '-')} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", help="folder for levers.jsonl, levers.md and the workers' logs")
    ap.add_argument("--levers", default="base,autotune0,newton1_ls1,cmdbuf_loops,b16384,rigid1,links8,links16")
    ap.add_argument("--deadline", type=float, default=520.0, help="seconds for all levers together")
    ap.add_argument("--start-if-left", type=float, default=150.0,
                    help="start no lever with fewer seconds than this left (a compile of the paper structure)")
    ap.add_argument("--parallel", type=int, default=2, help="programs compiling at once")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per lever (the fastest is reported)")
    ap.add_argument("--small", action="store_true", help="3-link tether, 64 configurations (a test)")
    ap.add_argument("--list", action="store_true")
    args = ap.parse_args()
    if args.list:
        for k, (fixed, n, dur, flags, what) in LEVERS.items():
            print(f"{k:>20}: {n} x {dur} s {fixed or ''} {flags}  -- {what}")
        return
    if not args.out:
        ap.error("--out is required")
    out = Path(args.out)
    work = out / "work"
    work.mkdir(parents=True, exist_ok=True)
    sp = specs([x for x in args.levers.split(",") if x], work, args.small, args.repeats)
    by_name = {s["name"]: s for s in sp}
    rows: list[dict] = []
    header = (f"Levers ({'small, ' if args.small else ''}deadline {args.deadline:.0f} s, {args.parallel} "
              f"compiling at once, {os.cpu_count()} host cores, started {time.strftime('%Y-%m-%d %H:%M:%S')})")

    def write():
        (out / "levers.md").write_text(table_md(rows, header))

    def on_result(r):
        row = row_of(by_name[r["name"]], r)
        rows.append(row)
        with open(out / "levers.jsonl", "a") as fh:
            fh.write(json.dumps(row, default=float) + "\n")
        write()
        print(table_md(rows[-1:], "").splitlines()[-1], flush=True)

    def stop(signum, _frame):
        write()
        print(table_md(rows, header), flush=True)
        sys.exit(128 + signum)

    signal.signal(signal.SIGTERM, stop)
    results = jobs.run_jobs(sp, work / "logs", args.deadline, max_parallel=args.parallel, on_result=on_result,
                            start_if_left_s=args.start_if_left)
    seen = {r["lever"] for r in rows}
    for r in results:
        if r["name"] not in seen:
            on_result(r)
    write()
    print(table_md(rows, header), flush=True)


if __name__ == "__main__":
    main()
