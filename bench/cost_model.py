"""Cost model of the tether's compiled programs: flops, bytes and kernels per env-step, ranked without a GPU.

    python bench/cost_model.py --batch 4 --out results/cost_model        # every variant (table + JSON + markdown)
    python bench/cost_model.py --variants base,newton1 --batch 4          # some of them (--list)

For each variant (the JAX backend; VARIANTS below) the engine's own program (`jit(vmap(evaluate))` of
sweep/batch.py) is compiled for `--batch` configurations on this machine, and its optimised HLO is read:

- every computation's flops and bytes accessed, estimated per instruction the way XLA's HloCostAnalysis counts
  them (elementwise ops 1 flop per element, transcendentals apart, dot 2 x output x contracted elements, reduce
  1 per input element; bytes: operands + result of every top-level instruction, a fusion counted at its
  boundary, slices at the bytes they move);
- every while loop's trip count: XLA's `known_trip_count` (the scans over samples and steps), else the bound in
  its condition (MJX's solver and line-search loops stop early when converged: their counts are upper bounds,
  the `bound` column says so);
- each computation weighted by how many times it runs (the product of the trip counts of the loops around it;
  a conditional's branches each counted as run), summed, and divided by configurations x env-steps.

The unweighted sum (each loop body once) is set beside XLA's own cost_analysis() of the same program as a check
of the estimate (`xla_once` against `est_once`). Kernels per step: top-level instructions that launch work
(fusions, dots, custom calls, copies, ...), weighted the same way: on a GPU each is a launch, though XLA's GPU
backend fuses differently from its CPU backend. Compile seconds and memory per configuration (XLA's memory
analysis) are of this machine's compile.
"""
from __future__ import annotations

import argparse
import json
import re
import time
from collections import defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path

# name -> [fixed] overrides of the default paper model (connect bridle, 28 + 4x2, dt 1 ms)
VARIANTS = {
    "base": {},
    "newton1": {"solver_iterations": 1},
    "newton1_ls1": {"solver_iterations": 1, "ls_iterations": 1},
    "unroll5": {"steps_per_iteration": 5},
    "sparse": {"jacobian": "sparse"},
    "rigid5": {"bridle": "rigid", "dt_s": 0.005},
    "links8": {"n_links": 8},
    "links12": {"n_links": 12},
    "links16": {"n_links": 16},
    "dt2": {"dt_s": 0.002},
    "dt3": {"dt_s": 0.003},
    "dt5": {"dt_s": 0.005},
}
SMALL = {"n_links": 3, "branch_links": 1, "n_branches": 3}   # --small: the test structure (tests the script)

BYTES = {"pred": 1, "s8": 1, "u8": 1, "s16": 2, "u16": 2, "f16": 2, "bf16": 2, "s32": 4, "u32": 4, "f32": 4,
         "s64": 8, "u64": 8, "f64": 8, "c64": 8, "c128": 16}
SHAPE = re.compile(r"\b(" + "|".join(BYTES) + r")\[([\d,]*)\]")
INSTR = re.compile(r"^\s*(?:ROOT\s+)?%([\w.\-]+) = (.+?) ([a-z][\w\-]*)\((.*)$")
HEADER = re.compile(r"^(?:ENTRY\s+)?%([\w.\-]+) .*\{\s*$")
FREE = {"parameter", "get-tuple-element", "tuple", "constant", "bitcast", "while", "call", "conditional",
        "after-all", "partition-id", "replica-id", "iota", "opt-barrier", "get-dimension-size"}
TRANSCENDENTAL = {"exponential", "log", "sine", "cosine", "tanh", "sqrt", "rsqrt", "power", "atan2", "logistic",
                  "exponential-minus-one", "log-plus-one", "cbrt", "erf", "tan"}
NO_FLOP = FREE | {"copy", "broadcast", "reshape", "transpose", "slice", "dynamic-slice", "dynamic-update-slice",
                  "concatenate", "pad", "gather", "scatter", "reverse", "convert", "fusion", "custom-call",
                  "bitcast-convert", "copy-start", "copy-done", "sort", "rng", "rng-bit-generator"}


def shape_elements(text: str) -> list[tuple[int, int]]:
    """(elements, bytes per element) of every array in a shape string (a tuple gives several)."""
    out = []
    for dtype, dims in SHAPE.findall(text):
        n = 1
        for d in filter(None, dims.split(",")):
            n *= int(d)
        out.append((n, BYTES[dtype]))
    return out


def nbytes(text: str) -> int:
    return sum(n * b for n, b in shape_elements(text))


def nelems(text: str) -> int:
    return sum(n for n, _ in shape_elements(text))


@dataclass
class Instr:
    name: str
    shape: str
    op: str
    operands: list[str]
    attrs: str
    args: str = ""


def parse_hlo(text: str) -> tuple[dict[str, list[Instr]], str]:
    """({computation: instructions}, name of the entry computation) of an HLO module's text."""
    comps: dict[str, list[Instr]] = {}
    entry, cur = "", None
    for line in text.splitlines():
        h = HEADER.match(line)
        if h and "=" not in line.split("(")[0]:
            cur = h.group(1)
            comps[cur] = []
            if line.startswith("ENTRY"):
                entry = cur
            continue
        if line.strip() == "}":
            cur = None
            continue
        m = INSTR.match(line)
        if m and cur is not None:
            name, shape, op, rest = m.groups()
            depth, i = 1, 0
            while i < len(rest) and depth:
                depth += {"(": 1, ")": -1}.get(rest[i], 0)
                i += 1
            args, attrs = rest[: i - 1], rest[i:]
            comps[cur].append(Instr(name, shape, op, re.findall(r"%([\w.\-]+)", args), attrs, args))
    return comps, entry


def callees(ins: Instr) -> list[tuple[str, str]]:
    """(role, computation) of the computations an instruction runs."""
    out = []
    for role in ("calls", "to_apply", "body", "condition"):
        m = re.search(role + r"=%([\w.\-]+)", ins.attrs)
        if m:
            out.append((role, m.group(1)))
    m = re.search(r"branch_computations=\{([^}]*)\}", ins.attrs)
    if m:
        out += [("branch", c) for c in re.findall(r"%([\w.\-]+)", m.group(1))]
    for role in ("true_computation", "false_computation"):
        m = re.search(role + r"=%([\w.\-]+)", ins.attrs)
        if m:
            out.append(("branch", m.group(1)))
    return out


def trip_count(ins: Instr, comps) -> tuple[int, bool]:
    """(trip count, is an upper bound) of a while instruction."""
    m = re.search(r'"known_trip_count":\{"n":"(\d+)"', ins.attrs)
    if m:
        return int(m.group(1)), False
    cond = dict(callees(ins)).get("condition")
    # the largest integer constant of the condition (`constant(4)`): MJX's iteration limit
    consts = [int(i.args) for c in [cond] + [x for i in comps.get(cond, []) for _, x in callees(i)]
              for i in comps.get(c, []) if i.op == "constant" and re.fullmatch(r"-?\d+", i.args.strip())]
    return (max(consts) if consts else 1), True


def instr_flops(ins: Instr, shapes: dict[str, str]) -> tuple[float, float]:
    """(flops, transcendentals) of one instruction (fused or not)."""
    if ins.op in TRANSCENDENTAL:
        return 0.0, float(nelems(ins.shape))
    if ins.op == "dot":
        lhs = shapes.get(ins.operands[0], "")
        dims = [int(d) for d in (SHAPE.search(lhs).group(2).split(",") if SHAPE.search(lhs) else []) if d]
        m = re.search(r"lhs_contracting_dims=\{([\d,]*)\}", ins.attrs)
        k = 1
        for c in (m.group(1).split(",") if m and m.group(1) else []):
            k *= dims[int(c)]
        return 2.0 * nelems(ins.shape) * k, 0.0
    if ins.op in ("reduce", "reduce-window"):
        return float(nelems(shapes.get(ins.operands[0], ""))), 0.0
    if ins.op in NO_FLOP:
        return 0.0, 0.0
    return float(nelems(ins.shape)), 0.0


def instr_bytes(ins: Instr, shapes: dict[str, str]) -> float:
    """Bytes accessed by one top-level instruction."""
    if ins.op in FREE:
        return 0.0
    out = nbytes(ins.shape)
    if ins.op in ("dynamic-slice", "slice", "gather"):
        return 2.0 * out
    if ins.op in ("dynamic-update-slice", "scatter"):
        upd = nbytes(shapes.get(ins.operands[1 if ins.op == "dynamic-update-slice" else 2], ""))
        return 2.0 * upd
    return float(out + sum(nbytes(shapes.get(o, "")) for o in ins.operands))


def analyse(text: str) -> dict:
    """Weighted (and once-counted) flops, bytes and kernels of an HLO module; its loops."""
    comps, entry = parse_hlo(text)
    weight: dict[str, float] = defaultdict(float)
    fused: set[str] = set()
    loops = []
    bound_any = False

    def visit(c: str, w: float, depth: int = 0):
        nonlocal bound_any
        weight[c] += w
        for ins in comps.get(c, []):
            for role, callee in callees(ins):
                if role == "to_apply" and ins.op not in ("call",):
                    continue   # the scalar combiner of a reduce/scatter/sort: counted by the instruction itself
                if role == "calls" and ins.op == "fusion":
                    fused.add(callee)
                if ins.op == "while" and role in ("body", "condition"):
                    n, bound = trip_count(ins, comps)
                    if role == "body":
                        loops.append({"body": callee, "trips": n, "bound": bound, "depth": depth})
                        bound_any |= bound
                    visit(callee, w * (n if role == "body" else n + 1), depth + 1)
                else:
                    visit(callee, w, depth)

    visit(entry, 1.0)
    tot = {"flops": 0.0, "transcendentals": 0.0, "bytes": 0.0, "kernels": 0.0}
    once = {"flops": 0.0, "transcendentals": 0.0, "bytes": 0.0, "kernels": 0.0}
    for c, ins_list in comps.items():
        w = weight.get(c, 0.0)
        if not w:
            continue
        shapes = {i.name: i.shape for i in ins_list}
        f = t = b = k = 0.0
        for ins in ins_list:
            fi, ti = instr_flops(ins, shapes)
            f, t = f + fi, t + ti
            if c not in fused:
                b += instr_bytes(ins, shapes)
                k += ins.op not in FREE
        for key, v in (("flops", f), ("transcendentals", t), ("bytes", b), ("kernels", k)):
            tot[key] += w * v
            once[key] += v
    return {"weighted": tot, "once": once, "loops": sorted(loops, key=lambda x: x["depth"]), "bound": bound_any}


def table_for(fixed: dict, batch: int, duration: float):
    from sweep.input.space import expand
    from sweep.input.study import parse_study

    lines = "\n".join(f"{k} = {json.dumps(v)}" for k, v in {"duration_s": duration, "record_dt_s": 0.05,
                                                             **fixed}.items())
    study = parse_study(f'model = "tether"\nname = "cost_model"\n[fixed]\n{lines}\n[sample]\nmethod = "random"\n'
                        f'n = {batch}\nseed = 0\n[sample.ranges]\ndamping = [5.0, 40.0]\nwind_speed = [-8.0, 0.0]\n')
    return study.model, expand(study)


def measure(name: str, fixed: dict, batch: int, duration: float) -> dict:
    import jax

    from sweep.compute.batch import batched_program, stack_traced
    from sweep.compute.buckets import make_buckets

    model, table = table_for(fixed, batch, duration)
    bucket = make_buckets(model, table)[0]
    t0 = time.perf_counter()
    prog = batched_program(model, bucket.static)
    traced = stack_traced(model, table)
    lowered = prog.lowered(traced)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    compile_s = time.perf_counter() - t1
    info = prog.program.info or {}
    steps = int(info["n_samples"]) * int(info["decim"])
    est = analyse(compiled.as_text())
    xla = compiled.cost_analysis()
    xla = xla[0] if isinstance(xla, (list, tuple)) else xla
    mem = None
    try:
        ma = compiled.memory_analysis()
        mem = (ma.temp_size_in_bytes + ma.argument_size_in_bytes + ma.output_size_in_bytes) / batch
    except Exception:  # not offered by every backend
        pass
    per = batch * steps
    w = est["weighted"]
    return {"variant": name, "fixed": fixed, "batch": batch, "nv": info.get("nv"), "neq": info.get("neq"),
            "dt_s": float(table["dt_s"].iloc[0]), "steps": steps,
            "flops_per_env_step": w["flops"] / per, "transcendentals_per_env_step": w["transcendentals"] / per,
            "bytes_per_env_step": w["bytes"] / per, "kernels_per_step": w["kernels"] / steps,
            "bytes_per_sim_s": w["bytes"] / per / float(table["dt_s"].iloc[0]),
            "bound": est["bound"], "loops": est["loops"],
            "est_once": est["once"], "xla_once": {"flops": xla.get("flops"), "bytes": xla.get("bytes accessed"),
                                                   "transcendentals": xla.get("transcendentals")},
            "trace_s": round(t1 - t0, 2), "compile_s": round(compile_s, 2), "bytes_per_config": mem,
            "device": str(jax.devices()[0].device_kind), "platform": jax.devices()[0].platform}


COLUMNS = [("variant", "{}"), ("nv", "{}"), ("dt_s", "{:g}"), ("flops_per_env_step", "{:.3g}"),
           ("bytes_per_env_step", "{:.3g}"), ("bytes_per_sim_s", "{:.3g}"), ("kernels_per_step", "{:.0f}"),
           ("bound", "{}"), ("compile_s", "{:.0f}"), ("bytes_per_config", "{:.3g}"), ("check", "{}")]


def check_cell(r: dict) -> str:
    """est_once / xla_once for flops and bytes: how close the per-instruction estimate is to XLA's."""
    e, x = r["est_once"], r["xla_once"]
    f = e["flops"] / x["flops"] if x.get("flops") else float("nan")
    b = e["bytes"] / x["bytes"] if x.get("bytes") else float("nan")
    return f"{f:.2f}/{b:.2f}"


def markdown(results: list[dict]) -> str:
    head = "| " + " | ".join(c for c, _ in COLUMNS) + " |\n|" + "---|" * len(COLUMNS) + "\n"
    rows = []
    for r in results:
        r = {**r, "check": check_cell(r)}
        rows.append("| " + " | ".join(fmt.format(r[c]) if r.get(c) is not None else "-" for c, fmt in COLUMNS)
                    + " |")
    return head + "\n".join(rows) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--batch", type=int, default=4, help="configurations of the compiled program")
    ap.add_argument("--duration", type=float, default=0.1, help="simulated seconds (the loops' trip counts)")
    ap.add_argument("--small", action="store_true", help="the 3 + 3x1 test structure (tests the script)")
    ap.add_argument("--fast-compile", action="store_true", help="LLVM at -O0 (XLA_FLAGS): the HLO, and so every "
                    "cost column, is the same; only compile_s is then not the normal compile time")
    ap.add_argument("--out", default="", help="folder for cost_model.json and cost_model.md")
    args = ap.parse_args(argv)
    if args.fast_compile:
        import os

        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0"
                                   " --xla_llvm_disable_expensive_passes=true").strip()
    if args.list:
        for k, v in VARIANTS.items():
            print(f"{k:>12}: {v or 'defaults'}")
        return 0
    from sweep.compute import devices as dev

    dev.configure(None)
    results = []
    for name in args.variants.split(","):
        if name not in VARIANTS:
            raise SystemExit(f"unknown variant {name!r}; one of {list(VARIANTS)}")
        fixed = {**VARIANTS[name], **(SMALL if args.small and "n_links" not in VARIANTS[name] else {})}
        if args.small and "n_links" in VARIANTS[name]:
            fixed = {**SMALL, "n_links": max(2, VARIANTS[name]["n_links"] // 4)}
        r = measure(name, fixed, args.batch, args.duration)
        results.append(r)
        print(markdown([r]).splitlines()[-1] if len(results) > 1 else markdown([r]), end="\n", flush=True)
    md = markdown(results)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "cost_model.json").write_text(json.dumps({"versions": dev.versions(), "fast_compile": args.fast_compile,
                                                          "results": results},
                                                         indent=1, default=float))
        (out / "cost_model.md").write_text(md)
    print("\n" + md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
