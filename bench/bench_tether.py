"""Tether throughput: MJX sweeps through the engine's own path (plan -> BucketRunner), and scaling.

    python bench/bench_tether.py --batches 256,1024,4096 --duration 2 --out tether.json
    python bench/bench_tether.py --scaling-links 4,8,16,28,44,60 --scaling-batch 1024 --duration 1
    python bench/bench_tether.py --c-baseline --batches 4096 --duration 2     # + MuJoCo C, same run
    python bench/bench_tether.py --variants base,sparse,cg --out levers.json  # levers, see --list

Per batch size: compile seconds, run seconds (warm, after one untimed run when it is short), env-steps/s
(configurations x steps / run seconds), simulated seconds per wall second (configurations x simulated
seconds / run seconds), device memory per configuration (XLA's memory analysis of the compiled program),
and the projection to `--target-duration` (default 60 s simulated). Rows vary damping and wind so no two
configurations are alike. Prints a table; writes JSON.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path


def study_text(n: int, duration: float, n_links: int, extra: str = "") -> str:
    return f"""
model = "tether"
name = "bench"
[fixed]
duration_s = {duration}
n_links = {n_links}
{extra}
[sample]
method = "random"
n = {n}
seed = 0
[sample.ranges]
damping = [5.0, 40.0]
wind_speed = [-8.0, 0.0]   # air along -x: the fin trails (models/tether/README.md)
"""


# Levers on the default paper model (connect bridle, dt 1 ms): name -> (fixed overrides, configs, seconds
# simulated, extra environment). Each is its own compiled program; they compile side by side and run one by one.
VARIANTS = {
    "base": ({}, 4096, 0.5, {}),
    "b1024": ({}, 1024, 0.5, {}),
    "b16384": ({}, 16384, 0.5, {}),
    "high": ({"matmul_precision": "high"}, 4096, 0.5, {}),
    "default_precision": ({"matmul_precision": "default"}, 4096, 0.5, {}),
    "sparse": ({"jacobian": "sparse"}, 4096, 0.5, {}),
    "sparse_default_precision": ({"jacobian": "sparse", "matmul_precision": "default"}, 4096, 0.5, {}),
    "cg": ({"solver": "CG"}, 4096, 0.5, {}),
    "newton1": ({"solver_iterations": 1}, 4096, 0.5, {}),
    "newton2_ls2": ({"solver_iterations": 2, "ls_iterations": 2}, 4096, 0.5, {}),
    "newton1_ls1": ({"solver_iterations": 1, "ls_iterations": 1}, 4096, 0.5, {}),
    "newton1_ls1_b16384": ({"solver_iterations": 1, "ls_iterations": 1}, 16384, 0.5, {}),
    "unroll5": ({"steps_per_iteration": 5}, 4096, 0.5, {}),
    "cmdbuf_loops": ({}, 4096, 0.5, {"XLA_FLAGS": "--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,"
                                                   "CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL"}),
    "profile": ({"duration_s": 0.05, "record_dt_s": 0.05}, 4096, 0.05, {}),
    "rigid5": ({"bridle": "rigid", "dt_s": 0.005}, 4096, 2.0, {}),
    "rigid5_60s": ({"bridle": "rigid", "dt_s": 0.005}, 4096, 60.0, {}),
    "connect_60s": ({}, 4096, 60.0, {}),
    # the structures of bench/accuracy.py (a longer step with the closure scaled, fewer links), timed alone
    "dt2": ({"dt_s": 0.002, "eq_timeconst_s": 0.004}, 4096, 0.5, {}),
    "dt3": ({"dt_s": 0.003, "eq_timeconst_s": 0.006, "record_dt_s": 0.048}, 4096, 0.48, {}),
    "dt5": ({"dt_s": 0.005, "eq_timeconst_s": 0.01}, 4096, 0.5, {}),
    "links8": ({"n_links": 8}, 4096, 0.5, {}),
    "links12": ({"n_links": 12}, 4096, 0.5, {}),
    "links16": ({"n_links": 16}, 4096, 0.5, {}),
    # MuJoCo Warp through MJX (models/tether/backend.py): needs warp-lang; its kernels load on the first run,
    # so these variants run once untimed before the timed run (the "warmup" of bench/jobs.py)
    "warp": ({"backend": "warp"}, 4096, 0.5, {}),
    "warp_b16384": ({"backend": "warp"}, 16384, 0.5, {}),
    "warp_rigid5": ({"backend": "warp", "bridle": "rigid", "dt_s": 0.005}, 4096, 2.0, {}),
}


def variant_specs(names: list[str], work: Path, small: bool = False) -> list[dict]:
    """Job specs (bench/jobs.py) of the named variants; small: 8 configs of a 3-link tether (tests the bench)."""
    out = []
    for name in names:
        if name not in VARIANTS:
            raise SystemExit(f"unknown variant {name!r}; one of {sorted(VARIANTS)}")
        fixed, n, duration, env = VARIANTS[name]
        links = fixed.get("n_links", 28)
        fixed = {k: v for k, v in fixed.items() if k != "n_links"}
        if small:
            rec = fixed.get("record_dt_s", 0.05)
            n, duration, fixed, links = 8, rec, {**fixed, "duration_s": rec, "record_dt_s": rec}, 3
        spec = {"name": name, "table": "bench_tether", "precision": "float32", "n": n, "duration": duration,
                "fixed": fixed, "env": env, "out": str(work / f"{name}.npz"), "n_links": links}
        if name == "profile":
            spec["profile"] = str(work / "profile")
        if fixed.get("backend") == "warp":
            spec["warmup"] = True
        out.append(spec)
    return out


def make_table(spec: dict):
    """(model, table) of a variant: random damping and wind rows on the paper structure."""
    from sweep.input.space import expand
    from sweep.input.study import parse_study

    extra = "\n".join(f"{k} = {json.dumps(v)}" for k, v in spec["fixed"].items() if k != "duration_s")
    study = parse_study(study_text(spec["n"], spec["duration"], spec.get("n_links", 28), extra))
    return study.model, expand(study)


def bench_one(n: int, duration: float, n_links: int, extra: str, repeat_if_under_s: float = 20.0) -> dict:
    import jax
    import numpy as np

    from sweep.compute.buckets import make_buckets
    from sweep.compute.batch import stack_traced
    from sweep.compute.runner import BucketRunner
    from sweep.input.space import expand
    from sweep.input.study import parse_study

    study = parse_study(study_text(n, duration, n_links, extra))
    table = expand(study)
    bucket = make_buckets(study.model, table)[0]
    t = time.perf_counter()
    runner = BucketRunner(study.model, bucket, jax.local_devices())
    build_s = time.perf_counter() - t
    traced = stack_traced(study.model, table)
    out, compile_s, run1 = runner.evaluate(traced)
    run_s = run1
    if run1 < repeat_if_under_s:
        _, _, run_s = runner.evaluate(traced)
    status = np.asarray(out.status)
    pitch = np.asarray(out.metrics["pitch_final_deg"])
    compiled = next(iter(runner.batched.executables.values()))
    mem = None
    try:
        ma = compiled.memory_analysis()
        mem = int(ma.temp_size_in_bytes + ma.argument_size_in_bytes + ma.output_size_in_bytes)
    except Exception:
        pass
    info = runner.program.info or {}
    dt = float(table["dt_s"].iloc[0])
    steps = int(round(duration / dt))
    return {"batch": n, "n_links": n_links, "duration_s": duration, "dt_s": dt, "steps": steps,
            "nv": info.get("nv"), "neq": info.get("neq"), "build_s": round(build_s, 2),
            "compile_s": round(compile_s, 2), "run_first_s": round(run1, 3), "run_s": round(run_s, 3),
            "env_steps_per_s": n * steps / run_s, "sim_s_per_wall_s": n * duration / run_s,
            "bytes_per_config": (mem / n) if mem else None, "diverged": int((status != 0).sum()),
            "finite_pitch": int(np.isfinite(pitch).sum())}


def print_variants(results: list[dict]) -> None:
    print(f"{'variant':>26} {'B':>6} {'steps':>6} {'compile_s':>9} {'run_s':>8} {'Menv-st/s':>9} {'not ok':>7}")
    for r in results:
        if "run_s" not in r:
            print(f"{r['name']:>26} ERROR {r.get('error')}")
            continue
        rate = r["rows"] * r["steps"] / r["run_s"] / 1e6
        print(f"{r['name']:>26} {r['rows']:>6} {r['steps']:>6} {r['compile_s']:>9.1f} {r['run_s']:>8.3f} "
              f"{rate:>9.4f} {r['not_ok']:>7}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batches", default="256,1024,4096")
    ap.add_argument("--duration", type=float, default=2.0, help="simulated seconds per configuration")
    ap.add_argument("--target-duration", type=float, default=60.0)
    ap.add_argument("--n-links", type=int, default=28)
    ap.add_argument("--extra", default="", help="extra [fixed] TOML lines, e.g. 'solver = \"CG\"'")
    ap.add_argument("--scaling-links", default="")
    ap.add_argument("--scaling-batch", type=int, default=1024)
    ap.add_argument("--c-baseline", action="store_true")
    ap.add_argument("--c-configs", type=int, default=0, help="configs for the C baseline (default: 16 x cores)")
    ap.add_argument("--variants", default="", help="comma-separated lever variants (--list), compiled side by "
                    "side and timed one by one")
    ap.add_argument("--list", action="store_true", help="list the variants")
    ap.add_argument("--small", action="store_true", help="variants on 8 configs of a 3-link tether (a test)")
    ap.add_argument("--work", default="", help="folder for the variants' outputs and logs")
    ap.add_argument("--deadline", type=float, default=540.0, help="seconds for all variants together")
    ap.add_argument("--out", default="")
    args = ap.parse_args()
    if args.list:
        for k, (fixed, n, dur, env) in VARIANTS.items():
            print(f"{k:>26}: {n} configs x {dur} s, {fixed or 'defaults'} {env or ''}")
        return
    if args.variants:
        import jobs

        work = Path(args.work or "results/bench_tether")
        res = jobs.run_jobs(variant_specs(args.variants.split(","), work, args.small), work / "logs",
                            args.deadline)
        print_variants(res)
        if args.out:
            Path(args.out).write_text(json.dumps(res, indent=1, default=float))
        return

    from sweep.compute import devices as dev

    dev.configure(None)
    import jax

    res = {"device": str(jax.devices()[0].device_kind), "platform": jax.devices()[0].platform,
           "versions": dev.versions(), "cpu_count": os.cpu_count(), "args": vars(args), "batches": [],
           "scaling": []}
    print(f"device {res['device']} ({res['platform']}), jax {jax.__version__}", flush=True)
    hdr = f"{'B':>6} {'links':>5} {'steps':>6} {'compile_s':>9} {'run_s':>8} {'Menv-st/s':>9} {'sim s/s':>9} " \
          f"{'kB/cfg':>7} {'proj_s@T':>8} {'bad':>4}"

    def row(r):
        proj = r["run_s"] * args.target_duration / r["duration_s"]
        kb = f"{r['bytes_per_config'] / 1e3:7.1f}" if r["bytes_per_config"] else "      -"
        print(f"{r['batch']:>6} {r['n_links']:>5} {r['steps']:>6} {r['compile_s']:>9.1f} {r['run_s']:>8.3f} "
              f"{r['env_steps_per_s'] / 1e6:>9.4f} {r['sim_s_per_wall_s']:>9.1f} {kb} {proj:>8.1f} "
              f"{r['diverged']:>4}", flush=True)
        r["projected_wall_s_at_target"] = proj

    for b in [int(x) for x in args.batches.split(",") if x]:
        if not res["batches"]:
            print(hdr)
        r = bench_one(b, args.duration, args.n_links, args.extra)
        row(r)
        res["batches"].append(r)
    if args.scaling_links:
        print("scaling with link count:\n" + hdr)
        for nl in [int(x) for x in args.scaling_links.split(",")]:
            r = bench_one(args.scaling_batch, args.duration, nl, args.extra)
            row(r)
            res["scaling"].append(r)
    if args.c_baseline:
        from c_baseline import run_c_baseline

        n_cfg = args.c_configs or 16 * (os.cpu_count() or 1)
        c = run_c_baseline(n_cfg, args.duration, args.n_links, args.extra)
        res["c_baseline"] = c
        print(f"MuJoCo C baseline: {c['configs']} configs x {c['steps']} steps on {c['processes']} processes: "
              f"{c['env_steps_per_s'] / 1e6:.4f} M env-steps/s with drag+PID in numpy; "
              f"{c['nodrag_env_steps_per_s'] / 1e6:.4f} M env-steps/s stepping only (mujoco.rollout, "
              f"{c['threads']} threads)", flush=True)
        if res["batches"]:
            best = max(res["batches"], key=lambda r: r["env_steps_per_s"])
            print(f"speed-up of MJX at B={best['batch']}: {best['env_steps_per_s'] / c['env_steps_per_s']:.1f}x "
                  f"(vs C with drag), {best['env_steps_per_s'] / c['nodrag_env_steps_per_s']:.1f}x (vs C stepping only)")
    if args.out:
        Path(args.out).write_text(json.dumps(res, indent=1, default=float))


if __name__ == "__main__":
    main()
