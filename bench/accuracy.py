"""A longer step and fewer links at the same answer? The acceptance check's sampled rows at other dt and n_links,
against the dt 1 ms float64 CPU reference, with the check's own tolerances.

    python bench/accuracy.py --out acc.json             # on a GPU (every variant; expected 4-6 minutes on one H100)
    python bench/accuracy.py --variants dt1,dt3 --rows 16
    python bench/accuracy.py --small                     # a tiny structure on the CPU: tests the script

The rows: the first `--rows` (default 16) of the check's connect set (bench/gpu_check.py: paper structure,
connect bridle, implicitfast, 30 s, Sobol-sampled damping / wind / flight speed with the corners and the
five-step schedule rows). Each variant changes only what its name says: `dtN` the time step to N ms with the
bridle closure's time constant scaled with it (eq_timeconst_s = 2 dt_s, as the default 0.002 s is at 1 ms: MuJoCo
clamps the connect solref to 2 dt anyway; at 3 ms the samples are 48 ms apart, the multiple nearest to 50 ms),
`linksN` the main tether to N links (its total length and mass
unchanged). Each is compared with the reference `bench/reference/tether_check_cpu.json` (dt 1 ms, 28 + 4x2,
float64, pinned CPU stack) by `gpu_check.compare` and TOLERANCES: a variant passes when every compared metric of
every row is within them and no row diverged. The programs compile side by side (bench/jobs.py, at most 4 at
a time) and run together on the device, so the run seconds are the variant's latency while sharing the device,
not its throughput (bench_tether.py's variants of the same names time that alone).

`--small` runs the check's small structure (3 + 3x1 links, 1 s, 8 rows) at dt 1 / 2 / 5 ms and 2 links on this
machine, against a float64 dt 1 ms run of the same small structure made in the same invocation.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import gpu_check
import jobs

# name -> [fixed] overrides of the check's connect set (dt 1 ms, 28 main links)
VARIANTS = {
    "dt1": {},
    "dt2": {"dt_s": 0.002, "eq_timeconst_s": 0.004},
    "dt3": {"dt_s": 0.003, "eq_timeconst_s": 0.006, "record_dt_s": 0.048},   # 0.05 s is no multiple of 3 ms
    "dt5": {"dt_s": 0.005, "eq_timeconst_s": 0.01},
    "links8": {"n_links": 8},
    "links12": {"n_links": 12},
    "links16": {"n_links": 16},
}
SMALL_VARIANTS = {
    "dt1": {"dt_s": 0.001, "eq_timeconst_s": 0.002},
    "dt2": {"dt_s": 0.002, "eq_timeconst_s": 0.004},
    "dt5": {"dt_s": 0.005, "eq_timeconst_s": 0.01},
    "links2": {"dt_s": 0.001, "eq_timeconst_s": 0.002, "n_links": 2},
}
SMALL_ROWS = 8


def make_table(spec: dict):
    """(model, table) of a variant: the check's connect rows with the variant's overrides (bench/jobs.py)."""
    return gpu_check.make_table({"set": "connect", "rows": spec["rows"], "small": spec.get("small", False),
                                 "fixed": spec["fixed"]})


def specs(names: list[str], work: Path, rows: int, small: bool) -> list[dict]:
    table = SMALL_VARIANTS if small else VARIANTS
    out = []
    for name in names:
        if name not in table:
            raise SystemExit(f"unknown variant {name!r}; one of {list(table)}")
        out.append({"name": f"acc_{name}", "table": "accuracy", "precision": "float32", "together": True,
                    "rows": rows, "small": small, "fixed": table[name], "out": str(work / f"acc_{name}.npz")})
    if small:   # the small structure has no stored reference: a float64 dt 1 ms run of it
        out.append({"name": "acc_reference", "table": "accuracy", "precision": "float64", "together": True,
                    "rows": rows, "small": True, "fixed": SMALL_VARIANTS["dt1"],
                    "out": str(work / "acc_reference.npz")})
    return out


def judge(results: list[dict], sp: list[dict], reference: dict) -> list[dict]:
    """One row per variant: its structure, timing, divergence and largest difference per compared metric."""
    by_name = {r["name"]: r for r in results}
    rows = []
    for s in sp:
        if s["name"] == "acc_reference":
            continue
        r = by_name.get(s["name"], {})
        row = {"variant": s["name"][4:], "fixed": s["fixed"], "dt_s": s["fixed"].get("dt_s", 0.001),
               "nv": r.get("nv"), "rows": r.get("rows"), "compile_s": r.get("compile_s"), "run_s": r.get("run_s"),
               "steps": r.get("steps"), "diverged": r.get("not_ok"), "error": r.get("error")}
        if "run_s" in r:
            row["sim_s_per_wall_s"] = r["rows"] * r["steps"] * row["dt_s"] / r["run_s"]
            got = gpu_check.rows_of(s["out"], s["rows"])
            ref = {k: v[: s["rows"]] for k, v in reference.items()}
            c = gpu_check.compare(got, ref)
            row["compare"] = c
            row["pass"] = bool(r["not_ok"] == 0 and all(v["pass"] for v in c.values()))
        else:
            row["pass"] = False
        rows.append(row)
    return rows


def print_table(rows: list[dict]) -> str:
    keys = list(gpu_check.TOLERANCES)
    head = (f"| variant | dt_s | nv | compile_s | run_s (shared) | sim s / wall s | diverged | "
            + " | ".join(keys) + " | pass |\n|" + "---|" * (8 + len(keys)) + "\n")
    lines = []
    for r in rows:
        if "compare" not in r:
            lines.append(f"| {r['variant']} | {r['dt_s']:g} | - | - | - | - | - | " + " | ".join("-" for _ in keys)
                         + f" | ERROR {r.get('error')} |")
            continue
        cells = [f"{r['compare'][k]['max_abs_diff']:.2e}{'' if r['compare'][k]['pass'] else ' FAIL'}" for k in keys]
        lines.append(f"| {r['variant']} | {r['dt_s']:g} | {r['nv']} | {r['compile_s']:.0f} | {r['run_s']:.1f} | "
                     f"{r['sim_s_per_wall_s']:.1f} | {r['diverged']} | " + " | ".join(cells)
                     + f" | {'yes' if r['pass'] else 'no'} |")
    tol = ", ".join(f"{k} {a:g}" + (f" + {rel:g} rel" if rel else "") for k, (a, rel) in gpu_check.TOLERANCES.items())
    return head + "\n".join(lines) + f"\n\ntolerances (|a - b| <= abs + rel |b|): {tol}\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variants", default="", help="comma-separated (default: all; see --list)")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--rows", type=int, default=0, help=f"rows of the check's connect set (default "
                    f"{gpu_check.N_COMPARE}; --small: {SMALL_ROWS})")
    ap.add_argument("--small", action="store_true", help="the small structure on this machine (tests the script)")
    ap.add_argument("--work", default="", help="folder for the jobs' outputs and logs")
    ap.add_argument("--deadline", type=float, default=420.0, help="seconds for every variant together")
    ap.add_argument("--bench", default="", help="also time these bench_tether.py variants in the same run: compiled "
                    "alongside, timed one by one (the device to themselves) after the variants here ran")
    ap.add_argument("--out", default="", help="JSON file of the table (a .md beside it)")
    args = ap.parse_args(argv)
    table = SMALL_VARIANTS if args.small else VARIANTS
    if args.list:
        for k, v in table.items():
            print(f"{k:>8}: {v or 'the check connect set as it is (dt 1 ms, 28 links)'}")
        return 0
    rows = args.rows or (SMALL_ROWS if args.small else gpu_check.N_COMPARE)
    if not args.small and rows > gpu_check.N_COMPARE:
        raise SystemExit(f"--rows {rows}: the reference holds the first {gpu_check.N_COMPARE} rows")
    work = Path(args.work or (Path(args.out).parent if args.out else gpu_check.ROOT / "results" / "accuracy"))
    work.mkdir(parents=True, exist_ok=True)
    sp = specs(args.variants.split(",") if args.variants else list(table), work, rows, args.small)
    extra = []
    if args.bench:
        import bench_tether

        extra = bench_tether.variant_specs(args.bench.split(","), work, args.small)
    t0 = time.perf_counter()
    results = jobs.run_jobs(sp + extra, work / "logs", args.deadline)
    if extra:
        import bench_tether

        bench_tether.print_variants([r for r in results if r["name"] in {e["name"] for e in extra}])
    if args.small:
        ref_job = next(r for r in results if r["name"] == "acc_reference")
        if "run_s" not in ref_job:
            print(f"reference run failed: {ref_job.get('error')}")
            return 1
        reference = gpu_check.rows_of(sp[-1]["out"], rows)
    else:
        reference = json.loads(gpu_check.REFERENCE.read_text())["sets"]["connect"]["float64"]
    out = judge(results, sp, reference)
    md = print_table(out)
    print(md)
    print(f"accuracy: {sum(r['pass'] for r in out)} of {len(out)} variants within the tolerances "
          f"({time.perf_counter() - t0:.0f} s)")
    if args.out:
        Path(args.out).write_text(json.dumps({"results": out, "jobs": results, "bench": [
            r for r in results if r["name"] in {e["name"] for e in extra}]}, indent=1, default=float))
        Path(args.out).with_suffix(".md").write_text(md)
    return 0 if all("compare" in r for r in out) else 1


if __name__ == "__main__":
    sys.exit(main())
