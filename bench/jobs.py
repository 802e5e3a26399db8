"""Run several programs of the engine in one go: compile them concurrently, run them on the device in turn.

Each job is one worker process (`<script> --worker '<spec json>'`) that builds its table, compiles its
program through the engine's own path (plan -> BucketRunner), reports READY, waits for GO, runs, saves its
outputs and reports DONE. XLA compilation of an MJX program is CPU work of a minute or more per structure,
so compiling the jobs side by side on the host's cores saves most of the wall time of a multi-program run.
The driver then starts the `together` jobs at once (their timings are not reported as throughput: they share
the device) and the `alone` jobs one at a time (timed with the device to themselves).

A worker spec is a dict: {"name", "table": the bench module whose `make_table(spec) -> (model, table)`
builds its configurations ("gpu_check", "bench_tether"), "precision": "float32"|"float64", "out": path of the
.npz it writes, "together": bool, "env": extra environment variables (e.g. XLA_FLAGS), "profile": folder for a
JAX profiler trace of a second run, "warmup": run once before READY, untimed (MuJoCo Warp loads its kernels on the
first run)}; the rest is for `make_table`.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def worker(spec: dict) -> None:
    """Worker side: compile, say READY, wait for GO on stdin, run, save, say DONE."""
    import importlib

    import numpy as np

    make_table = importlib.import_module(spec["table"]).make_table

    from sweep.compute import devices as dev

    dev.configure(None, spec.get("precision", "float32"))
    import jax

    from sweep.compute.buckets import make_buckets
    from sweep.compute.batch import stack_traced
    from sweep.compute.runner import BucketRunner

    model, table = make_table(spec)
    buckets = make_buckets(model, table)
    if len(buckets) != 1:
        raise SystemExit(f"job {spec['name']}: {len(buckets)} buckets, expected one structure")
    if spec.get("no_cache"):
        jax.config.update("jax_enable_compilation_cache", False)
    t0 = time.perf_counter()
    runner = BucketRunner(model, buckets[0], jax.local_devices())
    traced = stack_traced(model, table)
    build_s = time.perf_counter() - t0
    trace_s, xla_s = runner.batched.compile_split(traced)
    compile_s = trace_s + xla_s
    info = dict(runner.program.info or {})
    info.pop("xml", None)
    ready = {"build_s": build_s, "compile_s": compile_s, "trace_lower_s": trace_s, "xla_compile_s": xla_s}
    if spec.get("warmup"):
        ready["warmup_s"] = runner.evaluate(traced)[2]
    print("READY " + json.dumps(ready), flush=True)
    if sys.stdin.readline().strip() != "GO":
        return
    out, _, run_s = runner.evaluate(traced)
    runs = [run_s]
    for _ in range(int(spec.get("repeats", 1)) - 1):
        runs.append(runner.evaluate(traced)[2])
    run_s = min(runs)
    profile = None
    if spec.get("profile"):
        jax.block_until_ready(runner.evaluate(traced)[0])
        with jax.profiler.trace(spec["profile"], create_perfetto_trace=True):
            jax.block_until_ready(runner.evaluate(traced)[0])
        profile = _profile_figures(spec["profile"], int(info.get("n_samples", 0)) * int(info.get("decim", 0)))
    host = jax.device_get((out.metrics, out.status))
    metrics = {k: np.asarray(v) for k, v in host[0].items()}
    np.savez(spec["out"], status=np.asarray(host[1]), **metrics,
             **{f"param_{c}": table[c].to_numpy() for c in ("damping", "wind_speed", "flight_speed")})
    mem = None
    try:
        ma = next(iter(runner.batched.executables.values())).memory_analysis()
        mem = int(ma.temp_size_in_bytes + ma.argument_size_in_bytes + ma.output_size_in_bytes)
    except Exception:  # memory analysis is not offered by every backend
        pass
    status = np.asarray(host[1])
    print("DONE " + json.dumps({
        "rows": len(table), "run_s": run_s, "build_s": build_s, "compile_s": compile_s,
        "not_ok": int((status != 0).sum()), "status_counts": {str(int(c)): int((status == c).sum())
                                                               for c in np.unique(status)},
        "device": str(jax.devices()[0].device_kind), "platform": jax.devices()[0].platform,
        "bytes_per_config": mem / len(table) if mem else None, "nv": info.get("nv"), "neq": info.get("neq"),
        "steps": int(info.get("n_samples", 0)) * int(info.get("decim", 0)), "runs_s": runs,
        "trace_lower_s": trace_s, "xla_compile_s": xla_s, "profile": profile}), flush=True)


def _profile_figures(folder: str, steps: int) -> dict | None:
    """Kernels and device time per MuJoCo step of the profiled run, and its costliest kernels."""
    import glob

    from profile_summary import device_events, load

    found = glob.glob(str(Path(folder) / "**" / "perfetto_trace.json.gz"), recursive=True)
    if not found or not steps:
        return None
    ev = device_events(load(found[0]))
    if not ev:
        return None
    busy = sum(float(e["dur"]) for e in ev)
    wall = max(float(e["ts"]) + float(e["dur"]) for e in ev) - min(float(e["ts"]) for e in ev)
    by: dict = {}
    for e in ev:
        n, d = by.get(e["name"], (0, 0.0))
        by[e["name"]] = (n + 1, d + float(e["dur"]))
    top = sorted(by.items(), key=lambda kv: -kv[1][1])[:12]
    return {"kernels_per_step": len(ev) / steps, "device_busy_us_per_step": busy / steps,
            "device_wall_us_per_step": wall / steps, "mean_kernel_us": busy / len(ev),
            "distinct_kernels": len(by),
            "top": [{"name": k[:90], "per_step": n / steps, "us_per_step": d / steps} for k, (n, d) in top]}


class _Job:
    def __init__(self, spec: dict, log_dir: Path, env: dict):
        self.spec, self.name = spec, spec["name"]
        self.log = open(log_dir / f"{self.name}.log", "w")
        self.proc = subprocess.Popen([sys.executable, __file__, "--worker", json.dumps(spec)], cwd=ROOT,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.log, text=True,
                                     env={**env, **spec.get("env", {})})
        self.ready = threading.Event()
        self.done = threading.Event()
        self.result: dict = {"name": self.name}
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            if line.startswith("READY "):
                self.result.update(json.loads(line[6:]))
                self.ready.set()
            elif line.startswith("DONE "):
                self.result.update(json.loads(line[5:]))
                self.done.set()
        self.ready.set()
        self.done.set()

    def go(self):
        if self.proc.poll() is None:
            self.proc.stdin.write("GO\n")
            self.proc.stdin.flush()

    def stop(self, why: str):
        if self.proc.poll() is None:
            self.proc.kill()
        self.result.setdefault("error", why)

    def finish(self):
        self.proc.wait()
        if "run_s" not in self.result:
            self.result.setdefault("error", f"worker exited with {self.proc.returncode} (log {self.log.name})")
        self.log.close()


def run_jobs(specs: list[dict], log_dir: Path, deadline_s: float, max_parallel: int = 4,
             echo=print, on_result=None, start_if_left_s: float = 0.0) -> list[dict]:
    """Compile every job concurrently (at most max_parallel processes at once), then run the `together`
    jobs at once and the others one by one. Jobs past the deadline are stopped and reported with an error.
    on_result(result) is called for each `alone` job the moment it has finished; no job is started with
    less than start_if_left_s of the deadline left (it is reported as not started)."""
    t_end = time.monotonic() + deadline_s
    log_dir.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "XLA_PYTHON_CLIENT_PREALLOCATE": "false", "PYTHONUNBUFFERED": "1"}
    pending, jobs = list(specs), []

    def left():
        return max(0.0, t_end - time.monotonic())

    def start_more():
        while pending and sum(not j.ready.is_set() for j in jobs) < max_parallel and left() > start_if_left_s:
            jobs.append(_Job(pending.pop(0), log_dir, env))

    together_started = False
    alone_done: set = set()
    while left() > 0:
        start_more()
        group = [j for j in jobs if j.spec.get("together")] + [s for s in pending if s.get("together")]
        if not together_started and all(isinstance(j, _Job) and j.ready.is_set() for j in group):
            together_started = True
            for j in group:
                echo(f"  compiled {j.name}: {j.result.get('compile_s', float('nan')):.1f} s")
                j.go()
        if together_started and all(j.done.is_set() for j in group):
            nxt = next((j for j in jobs if not j.spec.get("together") and j.ready.is_set()
                        and j.name not in alone_done), None)
            if nxt is not None:
                echo(f"  compiled {nxt.name}: {nxt.result.get('compile_s', float('nan')):.1f} s")
                nxt.go()
                nxt.done.wait(left())
                alone_done.add(nxt.name)
                if "run_s" in nxt.result:
                    echo(f"  ran {nxt.name}: {nxt.result['run_s']:.2f} s")
                if on_result is not None and nxt.done.is_set():
                    on_result(nxt.result)
                continue
        if all(j.done.is_set() for j in jobs) and (not pending or left() <= start_if_left_s):
            break
        time.sleep(0.5)
    for j in jobs:
        if not j.done.is_set():
            j.stop(f"stopped at the deadline of {deadline_s:.0f} s")
        elif j.proc.poll() is None and "run_s" not in j.result:
            j.stop("no result")
        j.finish()
    for s in pending:
        jobs.append(type("Skipped", (), {"result": {"name": s["name"], "error": "not started before the deadline"}}))
    return [j.result for j in jobs]


def main(argv=None) -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="Started by bench/gpu_check.py and bench/bench_tether.py (run_jobs); "
                                        "by hand only to debug one job.")
    ap.add_argument("--worker", required=True, metavar="SPEC_JSON", help="the job's spec as a JSON object")
    worker(json.loads(ap.parse_args(argv).worker))


if __name__ == "__main__":
    main()
