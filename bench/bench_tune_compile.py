"""Where a tune's compile time goes: trace (lower) and XLA compile of the tune's one program (loss, gradient,
traces and the optax update of every restart, sweep/tune/optimise.py), and the time of one step, for a study
with overrides, each variant in a fresh process with the persistent compile cache off (CPU seconds of the
process and wall seconds).

    python bench/bench_tune_compile.py studies/tune_damping.toml fixed.duration_s=1.0 \\
        --variants fixed.remat_steps=false fixed.remat_steps=true

A variant is one more override (or "-" for none); --xla NAME=VALUE passes an XLA compile option to every
variant (e.g. xla_backend_optimization_level=0)."""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


def measure(study: str, overrides: list[str], xla: dict) -> dict:
    import jax

    jax.config.update("jax_enable_compilation_cache", False)
    import numpy as np

    from sweep.input.space import expand
    from sweep.input.study import load_study
    from sweep.tune.objective import make_objective
    from sweep.tune.optimise import Search
    from sweep.tune.spec import parse_tune

    s = load_study(study, overrides)
    spec = parse_tune(s)
    search = Search(spec, make_objective(s, spec, expand(s)))
    w0, c0 = time.perf_counter(), time.process_time()
    lowered = search.step.lower(search.u0, search.state0, search.obj.inputs)
    w1, c1 = time.perf_counter(), time.process_time()
    compiled = lowered.compile(compiler_options=xla or None)
    w2, c2 = time.perf_counter(), time.process_time()
    search.step = compiled
    if search.obj.kind.uses_target and isinstance(spec.target, dict):  # the target, as a tune makes it
        from sweep.tune.target import make_target

        made = make_target(spec, search.obj, search.traces_at, s.model.time_trace, None)
        search.obj = search.obj.with_data(target=made.values, mask=made.mask)
    jax.block_until_ready(search.at(search.u0))
    w3 = time.perf_counter()
    out = jax.block_until_ready(search.at(search.u0))
    w4 = time.perf_counter()
    return {"overrides": overrides, "xla": xla, "trace_cpu_s": round(c1 - c0, 1), "trace_wall_s": round(w1 - w0, 1),
            "compile_cpu_s": round(c2 - c1, 1), "compile_wall_s": round(w2 - w1, 1),
            "optimized_hlo_lines": len((compiled.as_text() or "").splitlines()),
            "first_step_s": round(w3 - w2, 2), "step_s": round(w4 - w3, 2),
            "loss": np.asarray(out.loss).tolist(), "grad": np.asarray(out.grad).ravel().tolist()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("study")
    ap.add_argument("overrides", nargs="*")
    ap.add_argument("--variants", nargs="+", default=["-"], help="one more override per variant ('-': none)")
    ap.add_argument("--xla", action="append", default=[], help="XLA compile option NAME=VALUE")
    ap.add_argument("--one", help=argparse.SUPPRESS)  # internal: measure one variant, print JSON
    args = ap.parse_args()
    xla = {}
    for kv in args.xla:
        k, _, v = kv.partition("=")
        xla[k] = int(v) if v.lstrip("-").isdigit() else {"true": True, "false": False}.get(v, v)
    if args.one is not None:
        extra = [] if args.one == "-" else [args.one]
        print("RESULT " + json.dumps(measure(args.study, args.overrides + extra, xla)), flush=True)
        return
    env = {**os.environ, "JAX_PLATFORMS": os.environ.get("JAX_PLATFORMS", "cpu")}
    for v in args.variants:
        cmd = [sys.executable, __file__, args.study, *args.overrides, "--one", v, *sum((["--xla", x] for x in args.xla), [])]
        out = subprocess.run(cmd, capture_output=True, text=True, env=env)
        line = next((x for x in out.stdout.splitlines() if x.startswith("RESULT ")), None)
        print(line[7:] if line else json.dumps({"variant": v, "error": out.stderr[-2000:]}), flush=True)


if __name__ == "__main__":
    main()
