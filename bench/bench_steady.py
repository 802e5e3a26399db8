"""Cost of one gradient of the steady objective (sweep tune, objective = "steady"): compile seconds, the
compiled program's memory (XLA's buffer assignment: arguments, outputs, temporaries), the process's peak
resident memory (the compiler's included) and, with --run, the seconds of one evaluation; wall and CPU
seconds of each.

    python bench/bench_steady.py                       # 4 links, 20 s at dt 2 ms, 16 winds: compile + memory
    python bench/bench_steady.py --run                 # ... and one value_and_grad
    python bench/bench_steady.py --links 3 --duration 9 --winds 16 --run   # the steady_profile study's size
    python bench/bench_steady.py --duration 2 --jaxpr --remat-steps --xla xla_cpu_parallel_codegen_split_count=1
    python bench/bench_steady.py --links 3 --duration 9 --winds 16 --feedback --run      # the joint design's
    python bench/bench_steady.py --links 3 --duration 9 --winds 16 --feedback --tune gains --gradient forward --run
    python bench/bench_steady.py --links 3 --duration 9 --winds 16 --feedback --gradient none --run  # the loss alone

    python bench/bench_steady.py --links 3 --duration 9 --winds 4 --feedback --optimise 12 \
        --variant constant --variant cosine --variant clip   # loss curves of the optimiser's variants

--optimise N runs N Adam steps (the tune's compiled step, sweep/tune/optimise.py) from the same start once per
--variant: constant (learning_rate throughout), cosine (to lr_final_fraction of it), exponential, clip
(constant, the gradient's global norm clipped to --clip-norm), cosine+clip; the loss of every step is printed.
--feedback is the steady_feedback study's problem (the gust ranges, the swing feedback through its sensor,
the knots and the feedback's gains and washout tuned); --tune gains tunes the feedback's three numbers alone
(the knots fixed: the ZVD + feedback design's search); --gradient none times the loss alone (one forward
evaluation of the batch: what a gradient costs beyond it is the differentiation's).

Resident memory (now, peak) is reported after the objective is built, after the lowering and after the
compile, then again after glibc's malloc_trim (what stays live once the compiler's freed memory is handed
back); --gradient forward differentiates by one jvp per knot instead (sweep/tune/optimise.py).

The gradient is reverse mode through the whole rollout (lax.scan of recorded samples, each a
jax.checkpoint of its decim MuJoCo steps: models/tether/rollout.py), vmapped over the winds.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time


def cpu_s() -> float:
    """CPU seconds of this process so far (all threads: XLA compiles and runs on several): on a shared
    machine the wall time depends on the others' load, the CPU time much less."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def rss_bytes() -> tuple[int, int]:
    """(resident memory now, the process's peak so far), bytes (Linux /proc and getrusage)."""
    now = 0
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                now = int(line.split()[1]) * 1024
    return now, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def malloc_trimmed_rss() -> tuple[int, int]:
    """rss_bytes() after glibc's malloc_trim(0) hands the heap's free pages back: what of the resident memory
    is live (the compiled program, the arrays) and what is freed memory malloc kept (the compiler's)."""
    import ctypes

    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except OSError:
        pass
    return rss_bytes()


FEEDBACK_FIXED = """swing_feedback = true
sensor_delay_steps = 10
sensor_delay_s = 0.02
sensor_lowpass_s = 0.05
gust_duration_s = 2.0
"""
FEEDBACK_RANGES = """gust_amplitude_m_per_s = [-2.0, 0.0]
gust_onset_s = [0.5, 3.0]
"""
FEEDBACK_PARAMS = """swing_k_angle_m_per_s_per_rad = { init = 0.0, low = -20.0, high = 40.0, scale = 10.0 }
swing_k_rate_m_per_rad = { init = 0.0, low = -20.0, high = 20.0, scale = 10.0 }
swing_washout_s = { init = 2.0, low = 0.5, high = 10.0 }
"""


def study_text(a) -> str:
    text = base_study_text(a)
    if a.feedback:
        text = text.replace("[tune]\n", FEEDBACK_FIXED + "[tune]\n").replace(
            "wind_speed = [-7.0, -3.0]\n", "wind_speed = [-7.0, -3.0]\n" + FEEDBACK_RANGES)
        params = FEEDBACK_PARAMS
        if a.tune == "all":
            params += text[text.index("speed_profile = {"):]
        text = text[:text.index("speed_profile = {")] + params
    return text


def base_study_text(a) -> str:
    knots = [round(-5.0 * (1 - i / a.knots), 4) for i in range(a.knots)]
    return f"""
model = "tether"
name = "bench_steady"
[fixed]
n_links = {a.links}
branch_links = {a.branch_links}
n_branches = {a.branches}
dt_s = {a.dt}
eq_timeconst_s = {a.eq_timeconst}
eq_dmax = {a.eq_dmax}
duration_s = {a.duration}
record_dt_s = {a.record_dt}
final_window_s = 2.0
init_pitch_deg = 0.0
solver_iterations = 1
ls_iterations = 1
remat_steps = {str(a.remat_steps).lower()}
flight_speed = 5.0
profile_duration_s = 4.7
[tune]
objective = "steady"
channels = ["pitch_deg"]
steady_after_s = 4.7
overshoot_weight = 0.2
[tune.batch]
n = {a.winds}
[tune.batch.ranges]
wind_speed = [-7.0, -3.0]
[tune.params]
speed_profile = {{ init = {knots}, low = -10.0, high = 5.0 }}
"""


def count_eqns(jaxpr) -> int:
    """Equations of a jaxpr, those of its sub-jaxprs (scan and checkpoint bodies) included."""
    from jax.extend.core import ClosedJaxpr, Jaxpr

    n = 0
    for e in jaxpr.eqns:
        n += 1
        for v in e.params.values():
            for j in (v if isinstance(v, (tuple, list)) else [v]):
                if isinstance(j, ClosedJaxpr):
                    n += count_eqns(j.jaxpr)
                elif isinstance(j, Jaxpr):
                    n += count_eqns(j)
    return n


def optimiser_variants(a, spec, obj) -> int:
    """The loss curve of each variant of the optimiser: one compiled step, the same start."""
    import dataclasses

    import jax
    import numpy as np

    from sweep.compute import devices as dev
    from sweep.tune.optimise import Search, learning_rate_at, with_learning_rate

    t, c = time.perf_counter(), cpu_s()
    search = Search(dataclasses.replace(spec, learning_rate=a.learning_rate), obj)
    search.compile()
    out = {"winds": a.winds, "steps": a.optimise, "learning_rate": a.learning_rate, "tuned": list(spec.names),
           "trace_s": round(search.trace_s, 1), "compile_s": round(search.compile_s, 1),
           "compile_cpu_s": round(cpu_s() - c, 1), "variants": {}, "versions": dev.versions(),
           "device": dev.describe(jax.devices())}
    for variant in a.variant or ["constant"]:
        schedule = variant.split("+")[0] if variant != "clip" else "constant"
        v = dataclasses.replace(spec, steps=a.optimise, learning_rate=a.learning_rate, lr_schedule=schedule,
                                lr_final_fraction=a.lr_final_fraction if schedule != "constant" else 1.0)
        clip = a.clip_norm if "clip" in variant else float("inf")
        u, state = search.u0, search.state0
        inner = state.inner_state
        state = state._replace(inner_state=inner._replace(
            hyperparams={**inner.hyperparams, "clip_norm": jax.numpy.full_like(inner.hyperparams["clip_norm"], clip)}))
        losses, norms, lrs = [], [], []
        t, c = time.perf_counter(), cpu_s()
        for k in range(a.optimise + 1):
            lr = learning_rate_at(v, k)
            state = with_learning_rate(state, lr)
            step = search.step(u, state, obj.inputs)
            losses.append(float(np.asarray(step.loss)[0]))
            norms.append(float(np.asarray(step.grad_norm)[0]))
            lrs.append(lr)
            u, state = step.u, step.state
            print(f"{variant} step {k} loss {losses[-1]:.4f} grad_norm {norms[-1]:.3g} lr {lr:.3g}", file=sys.stderr,
                  flush=True)
        best = int(np.argmin(losses))
        out["variants"][variant] = {
            "loss": [round(x, 5) for x in losses], "grad_norm": [round(x, 4) for x in norms],
            "learning_rate": [round(x, 5) for x in lrs], "best_step": best, "best_loss": round(losses[best], 5),
            "last_loss": round(losses[-1], 5),
            "up_steps": int(sum(b > a_ for a_, b in zip(losses, losses[1:]))),
            "largest_rise": round(max([b / a_ for a_, b in zip(losses, losses[1:])] + [0.0]), 3),
            "wall_s": round(time.perf_counter() - t, 1), "cpu_s": round(cpu_s() - c, 1),
            "load_avg_1min": os.getloadavg()[0]}
    print(json.dumps(out, indent=1, default=str))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--links", type=int, default=4, help="main tether links")
    ap.add_argument("--branch-links", type=int, default=1, help="links per bridle branch")
    ap.add_argument("--branches", type=int, default=3, help="bridle branches")
    ap.add_argument("--eq-timeconst", type=float, default=0.005, help="bridle closure time constant, s")
    ap.add_argument("--eq-dmax", type=float, default=0.99, help="bridle closure impedance")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds")
    ap.add_argument("--dt", type=float, default=0.002)
    ap.add_argument("--record-dt", type=float, default=0.02)
    ap.add_argument("--winds", type=int, default=16)
    ap.add_argument("--knots", type=int, default=8)
    ap.add_argument("--run", action="store_true", help="also evaluate the gradient once (timed)")
    ap.add_argument("--gradient", choices=("reverse", "forward", "none"), default="reverse",
                    help="reverse mode (jax.value_and_grad), forward mode (one jvp per tuned number) or none "
                         "(the loss alone)")
    ap.add_argument("--feedback", action="store_true", help="the joint design's problem (steady_feedback): gusts, "
                    "the swing feedback, its gains and washout tuned with the knots")
    ap.add_argument("--tune", choices=("all", "gains"), default="all", help="with --feedback: tune the knots and "
                    "the feedback's numbers, or the feedback's numbers alone")
    ap.add_argument("--repeats", type=int, default=1, help="with --run: timed evaluations (the median is reported)")
    ap.add_argument("--optimise", type=int, default=0, help="run this many optimiser steps per --variant")
    ap.add_argument("--variant", action="append", default=[],
                    choices=("constant", "cosine", "exponential", "clip", "cosine+clip"))
    ap.add_argument("--learning-rate", type=float, default=0.2)
    ap.add_argument("--lr-final-fraction", type=float, default=0.1)
    ap.add_argument("--clip-norm", type=float, default=1.0, help="the clip variants' bound (optimisation space)")
    ap.add_argument("--remat-steps", action="store_true", help="the tether's remat_steps = true (jax.checkpoint "
                    "of each MuJoCo step inside each sample's)")
    ap.add_argument("--xla", action="append", default=[], help="XLA compile option NAME=VALUE (repeatable)")
    ap.add_argument("--jaxpr", action="store_true", help="also count the gradient's jaxpr equations (one more trace)")
    a = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp
    import numpy as np

    from sweep.compute import devices as dev
    from sweep.input.space import expand
    from sweep.input.study import parse_study
    from sweep.tune.objective import make_objective
    from sweep.tune.spec import parse_tune

    study = parse_study(study_text(a))
    spec = parse_tune(study)
    obj = make_objective(study, spec, expand(study))
    if a.optimise:
        return optimiser_variants(a, spec, obj)
    u = obj.to_u(jnp.asarray(spec.init, jnp.float32))
    rss = {"objective": rss_bytes()}
    if a.gradient == "none":
        def gradient(u):
            return obj.loss(u), jnp.zeros_like(u)
    elif a.gradient == "forward":
        from sweep.tune.optimise import forward_value_and_grad

        fvg = forward_value_and_grad(obj.value)

        def gradient(u):
            (loss, _), g = fvg(u, obj.inputs)
            return loss, g
    else:
        gradient = jax.value_and_grad(obj.loss)
    if a.jaxpr:
        rss["jaxpr_eqns"] = count_eqns(jax.make_jaxpr(gradient)(u).jaxpr)
    t, c = time.perf_counter(), cpu_s()
    lowered = jax.jit(gradient).lower(u)
    lower_s, lower_cpu = time.perf_counter() - t, cpu_s() - c
    rss["lowered"] = rss_bytes()
    rss["stablehlo_chars"] = len(lowered.as_text())
    t, c = time.perf_counter(), cpu_s()
    xla = {}
    for kv in a.xla:
        k, _, v = kv.partition("=")
        xla[k] = int(v) if v.lstrip("-").isdigit() else {"true": True, "false": False}.get(v, v)
    compiled = lowered.compile(compiler_options=xla or None)
    compile_s, compile_cpu = time.perf_counter() - t, cpu_s() - c
    rss["compiled"] = rss_bytes()
    rss["compiled_after_malloc_trim"] = malloc_trimmed_rss()
    rss["optimized_hlo_lines"] = len((compiled.as_text() or "").splitlines())
    mem = compiled.memory_analysis()
    out = {"feedback": a.feedback, "tuned": list(spec.names), "links": a.links, "branch_links": a.branch_links, "branches": a.branches, "duration_s": a.duration, "dt_s": a.dt, "winds": a.winds, "knots": a.knots, "gradient": a.gradient,
           "remat_steps": a.remat_steps, "xla": xla,
           "env_steps": int(round(a.duration / a.dt)) * a.winds, "trace_s": round(lower_s, 1),
           "trace_cpu_s": round(lower_cpu, 1), "compile_s": round(compile_s, 1), "compile_cpu_s": round(compile_cpu, 1),
           "temp_bytes": getattr(mem, "temp_size_in_bytes", None),
           "argument_bytes": getattr(mem, "argument_size_in_bytes", None),
           "output_bytes": getattr(mem, "output_size_in_bytes", None),
           "rss_now_peak_bytes": rss,
           "versions": dev.versions(), "device": dev.describe(jax.devices())}
    if a.run:
        walls, cpus = [], []
        for _ in range(a.repeats):
            t, c = time.perf_counter(), cpu_s()
            loss, g = jax.block_until_ready(compiled(u))
            walls.append(time.perf_counter() - t)
            cpus.append(cpu_s() - c)
        out["step_s"], out["step_cpu_s"] = round(float(np.median(walls)), 2), round(float(np.median(cpus)), 2)
        out["step_s_all"] = [round(w, 2) for w in walls]
        out["loss"] = float(loss)
        out["grad"] = np.asarray(g).tolist()
        out["grad_finite"] = bool(jnp.all(jnp.isfinite(g)))
        out["load_avg_1min"] = os.getloadavg()[0]
    out["peak_rss_bytes"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(json.dumps(out, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
