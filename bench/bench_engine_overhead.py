"""Engine overhead on an oscillator sweep: rows/s of `sweep.run` with and without the progress bars and the
HTML report, and with its chunk loop not pipelined (the baseline of the pipelined loop), against the bare compute of the same chunks (inputs to device, jit(vmap(evaluate)), back), all
in one process, interleaved, compile excluded (each variant's compile_s is subtracted; the bare loop runs
precompiled programs).

    SWEEP_CACHE_MIN_COMPILE_S=0 python bench/bench_engine_overhead.py [--rows 262144] [--steps 2000]
        [--repeats 3] [--cpu-time]

(SWEEP_CACHE_MIN_COMPILE_S=0: every run after the first loads its programs from the persistent cache.)
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

CPU = False


def study(rows: int, steps: int) -> dict:
    n_zeta = rows // 256
    return {"model": "oscillator", "name": "overhead",
            "fixed": {"duration_s": 10.0, "n_steps": steps, "omega_rad_s": 2.0},
            "grid": {"zeta": [round(-0.5 + i / n_zeta, 9) for i in range(n_zeta)],
                     "x0_m": [round(0.01 * (i + 1), 6) for i in range(256)]},
            "output": {"traces": 8}}


def bare(raw: dict, runners_cache: dict) -> tuple[float, int]:
    """Seconds of pure compute for every chunk of the study (programs compiled beforehand)."""
    import jax

    from sweep.compute import devices as dev
    from sweep.compute.buckets import choose_chunk_size, make_buckets
    from sweep.compute.batch import stack_traced
    from sweep.compute.runner import BucketRunner
    from sweep.input.space import expand
    from sweep.input.study import as_study

    s = as_study(raw)
    table = expand(s)
    devices = jax.devices()
    total = 0.0
    for b in make_buckets(s.model, table):
        prog = s.model.build(dict(b.static))
        b.chunk_size = choose_chunk_size(len(b.rows), prog.bytes_per_config, dev.memory_budget_bytes(devices))
        runner = runners_cache.setdefault(b.chunk_size, BucketRunner(s.model, b, devices, program=prog))
        for c in range(b.n_chunks):
            rows = b.chunk_rows(c)
            padded = rows if len(rows) == b.chunk_size else \
                __import__("numpy").concatenate([rows, rows[-1:].repeat(b.chunk_size - len(rows))])
            t = time.process_time() if CPU else time.perf_counter()
            out, _, _ = runner.evaluate(stack_traced(s.model, table.iloc[padded]))
            jax.device_get((out.metrics, out.status))
            total += (time.process_time() if CPU else time.perf_counter()) - t
    return total, len(table)


def sequential_run_bucket(ctx, b, runner, todo, prog) -> None:
    """The engine's chunk loop without pipelining (each chunk computed, then collected and written, before
    the next is launched): the baseline of the pipelined loop in sweep/api.py."""
    from sweep import api
    from sweep.compute import devices as dev

    prog.start_bucket(b, len(b.rows) - sum(len(b.chunk_rows(c)) for c in todo))
    key = dev.program_key(ctx.study.model.name, b.static, b.chunk_size, ctx.devices,
                          ctx.store.manifest["fingerprint"])
    for c in todo:
        api._store_chunk(ctx, b, runner, c, runner.launch_chunk(ctx.table, b.chunk_rows(c), b.chunk_size), prog,
                         0.0)
    prog.end_bucket()
    dev.mark_compiled([key])


def engine(raw: dict, progress: bool, report: bool, root: Path, k: int,
           pipelined: bool = True) -> tuple[float, float]:
    """(wall seconds, compile seconds) of one sweep.run into a fresh folder."""
    import io
    from contextlib import redirect_stderr

    import sweep

    out = root / f"run{k}"
    t = time.process_time() if CPU else time.perf_counter()
    from sweep import api

    pipelined_loop = api._run_bucket
    if not pipelined:
        api._run_bucket = sequential_run_bucket
    try:
        with redirect_stderr(io.StringIO()):  # bars are drawn (tqdm writes them) into a buffer, not a terminal
            sweep.run(raw, out=out, progress=progress, report=report, figures=False)
    finally:
        api._run_bucket = pipelined_loop
    wall = (time.process_time() if CPU else time.perf_counter()) - t
    import json

    compile_s = json.loads((out / "manifest.json").read_text())["timing"]["compile_s"]
    return wall, compile_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rows", type=int, default=262144, help="configurations (rounded down to a multiple of 256)")
    ap.add_argument("--steps", type=int, default=2000, help="RK4 steps per configuration")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved runs of every variant (median reported)")
    ap.add_argument("--cpu-time", action="store_true", help="measure process CPU seconds (all threads) "
                    "instead of wall time: steadier on a shared machine")
    a = ap.parse_args()
    global CPU
    CPU = a.cpu_time
    raw = study(a.rows, a.steps)
    from sweep.compute import devices as dev

    dev.configure(None)
    cache: dict = {}
    bare(raw, cache)  # compile the bare programs
    variants = {"engine, chunks not pipelined": (False, False, False),
                "engine, no bar, no report": (False, False, True), "engine + progress bar": (True, False, True),
                "engine + bar + report": (True, True, True)}
    res = {"bare compute": []} | {k: [] for k in variants}
    with tempfile.TemporaryDirectory() as tmp:
        k = 0
        for _ in range(a.repeats):
            res["bare compute"].append(bare(raw, cache)[0])
            for name, (p, r, pipe) in variants.items():
                wall, comp = engine(raw, p, r, Path(tmp), k, pipe)
                res[name].append(wall - comp)
                k += 1
    n = (a.rows // 256) * 256
    base = statistics.median(res["bare compute"])
    print(f"oscillator sweep: {n:,} rows x {a.steps} RK4 steps, chunked by device memory; medians of "
          f"{a.repeats} interleaved runs, compile excluded; {'process CPU' if CPU else 'wall'} seconds")
    for name, ts in res.items():
        med = statistics.median(ts)
        print(f"  {name:28s} {med:7.2f} s  {n / med:10,.0f} rows/s  overhead {100 * (med / base - 1):+5.1f} %  "
              f"(runs: {', '.join(f'{t:.2f}' for t in ts)})")


if __name__ == "__main__":
    main()
