"""GPU acceptance check of the tether model: no divergence over the sampled paper model, and the GPU equal to
the CPU within stated tolerances.

    python bench/gpu_check.py --out check.json          # on a GPU machine (about 5-7 minutes on one H100)
    python bench/gpu_check.py --reference               # on a CPU: (re)write the CPU float64 reference

The sets (paper structure: 28 main links + 4 branches x 2 links, the defaults of the model):
  connect  connect bridle, dt 1 ms, 30 s, 1024 configurations
  rigid    rigid bridle, dt 5 ms, 60 s, 4096 configurations
each a Sobol sample of damping [2, 60] N m s/rad, wind [-10, 0] m/s, flight speed [0, 10] m/s (rows 0-3 are
the corners of the sample that stress it most), where every 8th row (7, 15, ...) instead runs the five-step
schedule of the step_sequence study compressed into the run (steps at 0, 1/5, 2/5, 3/5, 4/5 of the duration;
flight 1 -> 3 -> 5 m/s into a 2 m/s headwind, headwind 4 m/s, flight 2 m/s; released at roll 3 deg, yaw 10
deg). Pass: 0 diverged configurations in every float32 set on the GPU, and for the first 16 rows of each set
the GPU float32 and GPU float64 results within TOLERANCES of the CPU float64 reference stored in
bench/reference/tether_check_cpu.json (made with the pinned CPU stack, see the README's "Versions").
`--backend warp` runs the float32 sets with MuJoCo Warp (models/tether/backend.py) against the same reference
and tolerances; Warp is float32 only, so that check has no float64 jobs.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import jobs  # bench/jobs.py: bench/ is on sys.path when a script of it runs

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "bench" / "reference" / "tether_check_cpu.json"
N_COMPARE = 16
SETS = {
    "connect": {"n": 1024, "fixed": {"duration_s": 30.0}},
    "rigid": {"n": 4096, "fixed": {"duration_s": 60.0, "bridle": "rigid", "dt_s": 0.005}},
}
SMALL = {"duration_s": 1.0, "n_links": 3, "branch_links": 1, "n_branches": 3, "dt_s": 0.005}
RANGES = {"damping": (2.0, 60.0), "wind_speed": (-10.0, 0.0), "flight_speed": (0.0, 10.0)}
CORNERS = [(2.0, -10.0, 10.0), (60.0, -10.0, 10.0), (2.0, 0.0, 0.0), (60.0, 0.0, 10.0)]
STEP_SEQUENCE = [(0.0, 1.0, -2.0), (0.2, 3.0, -2.0), (0.4, 5.0, -2.0), (0.6, 5.0, -4.0), (0.8, 2.0, -4.0)]
SCHEDULE_EVERY = 8
# Compared metrics and their tolerances |a - b| <= abs + rel |b| (b the CPU float64 reference). The CPU float32
# rows of the reference measure what float32 rounding alone does to each metric over these runs (largest
# |float32 - float64| of the 16 rows, connect / rigid): final pitch 0.00097 / 0.0021 deg, overshoot 0.057 /
# 0.038 deg (the fastest transient: damping 2 in 20 m/s of air), settling time 0.000 / 0.050 s (one 50-ms
# sample: a threshold crossing of the 0.5 deg band moves by whole samples), tension 6.1e-6 / 5.7e-6 relative.
# The tolerances are 3-17x those: a GPU float32 run is another float32 rounding of the same trajectories.
TOLERANCES = {
    "pitch_final_deg": (0.01, 0.0),
    "pitch_overshoot_deg": (0.2, 0.0),
    "settling_time_s": (0.15, 0.0),
    "tension_top_n": (0.0, 1e-4),
}


def make_table(spec: dict):
    """(model, configuration table) of a set, or its first `rows` rows."""
    from sweep.input.space import expand
    from sweep.input.study import parse_study

    s = SETS[spec["set"]]
    if spec.get("small"):
        s = {"n": 2 * N_COMPARE, "fixed": {**s["fixed"], **SMALL}}
    s = {**s, "fixed": {**s["fixed"], **spec.get("fixed", {})}}
    fixed = "\n".join(f"{k} = {json.dumps(v)}" for k, v in s["fixed"].items())
    ranges = "\n".join(f"{k} = [{lo}, {hi}]" for k, (lo, hi) in RANGES.items())
    study = parse_study(f'model = "tether"\nname = "gpu_check_{spec["set"]}"\n[fixed]\n{fixed}\n'
                        f'schedule = {json.dumps([[0.0, 0.0, 0.0]] * len(STEP_SEQUENCE))}\n'
                        f'[sample]\nmethod = "sobol"\nn = {s["n"]}\nseed = 0\n[sample.ranges]\n{ranges}\n')
    table = expand(study)
    for i, (c, w, f) in enumerate(CORNERS):
        table.loc[i, ["damping", "wind_speed", "flight_speed"]] = [c, w, f]
    dur = s["fixed"]["duration_s"]
    sched = [[t * dur, f, w] for t, f, w in STEP_SEQUENCE]
    rows = table.index[SCHEDULE_EVERY - 1::SCHEDULE_EVERY]
    table.loc[rows, ["flight_speed", "wind_speed", "init_pitch_deg", "init_roll_deg", "init_yaw_deg"]] = \
        [0.0, 0.0, 0.0, 3.0, 10.0]
    table["schedule"] = [sched if i in set(rows) else v for i, v in zip(table.index, table["schedule"])]
    if spec.get("rows"):
        table = table.iloc[: spec["rows"]].reset_index(drop=True)
    study.model.check(table)
    return study.model, table


def specs(out_dir: Path, reference: bool, small: bool = False, backend: str = "jax") -> list[dict]:
    base = {"table": "gpu_check", "small": small}
    if reference:  # the CPU: the first rows only, both precisions
        return [{**base, "name": f"{s}_{p}", "set": s, "precision": p, "rows": N_COMPARE,
                 "out": str(out_dir / f"{s}_{p}.npz")} for p in ("float64", "float32") for s in SETS]
    if backend != "jax":
        base["fixed"] = {"backend": backend}
    return ([{**base, "name": f"{s}_float32", "set": s, "precision": "float32", "together": True,
              "out": str(out_dir / f"{s}_float32.npz")} for s in SETS]
            + [{**base, "name": f"{s}_float64", "set": s, "precision": "float64", "rows": N_COMPARE,
                "together": True, "out": str(out_dir / f"{s}_float64.npz")} for s in SETS if backend == "jax"])


def rows_of(npz_path: str, n: int) -> dict:
    z = np.load(npz_path)
    return {k: z[k][:n].tolist() for k in z.files}


def compare(got: dict, ref: dict) -> dict:
    """Per metric: largest |difference|, its tolerance, pass."""
    res = {}
    for k, (a_tol, r_tol) in TOLERANCES.items():
        a, b = np.asarray(got[k], float), np.asarray(ref[k], float)
        both, one = np.isnan(a) & np.isnan(b), np.isnan(a) ^ np.isnan(b)   # NaN against a number fails
        diff = np.where(both, 0.0, np.where(one, np.inf, np.abs(a - b)))
        lim = a_tol + r_tol * np.abs(np.nan_to_num(b))
        res[k] = {"max_abs_diff": float(diff.max()), "worst_row": int(np.argmax(diff - lim)),
                  "tolerance": [a_tol, r_tol], "pass": bool(np.all(diff <= lim))}
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reference", action="store_true", help="write the CPU float64 reference (run on a CPU)")
    ap.add_argument("--out", default="", help="JSON file for the full result")
    ap.add_argument("--work", default="", help="folder for the workers' outputs and logs (default: beside --out)")
    ap.add_argument("--deadline", type=float, default=470.0, help="seconds for the whole check")
    ap.add_argument("--bench", default="", help="also time these bench_tether.py variants in the same run, "
                    "after the check (NAME[,NAME...], see bench_tether.py --list)")
    ap.add_argument("--only", default="", help="run only these jobs (e.g. connect_float32): a partial check")
    ap.add_argument("--small", action="store_true", help="a tiny structure and few rows: tests the check itself")
    ap.add_argument("--backend", default="jax", choices=("jax", "warp"), help="the tether's backend for the float32 "
                    "sets (warp: float32 only, so no float64 jobs)")
    ap.add_argument("--judge", default="", help="judge the outputs of an earlier run in this folder again "
                    "(e.g. against a new reference) instead of running")
    args = ap.parse_args(argv)
    if args.judge:
        saved = json.loads((Path(args.judge) / "results.json").read_text())
        for s in saved["specs"]:   # the outputs now lie in the given folder
            s["out"] = str(Path(args.judge) / Path(s["out"]).name)
        return report(judge(saved["results"], saved["specs"]), args.out)
    work = Path(args.work or (Path(args.out).parent if args.out else ROOT / "results" / "gpu_check"))
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if args.reference and args.backend != "jax":
        raise SystemExit("--reference is the CPU float64 reference: backend jax only")
    sp = specs(work, args.reference, args.small, args.backend)
    if args.only:
        sp = [x for x in sp if x["name"] in args.only.split(",")]
    extra = []
    if args.bench:
        import bench_tether

        extra = bench_tether.variant_specs(args.bench.split(","), work, args.small)
    results = jobs.run_jobs(sp + extra, work / "logs", args.deadline, max_parallel=1 if args.reference else 4)
    by_name = {r["name"]: r for r in results}
    for r in results:
        print(f"{r['name']:>16}: " + (f"{r['rows']} rows, compile {r['compile_s']:.0f} s, run {r['run_s']:.1f} s, "
                                      f"not ok {r['not_ok']} {r['status_counts']}" if "run_s" in r
                                      else f"ERROR {r.get('error')}"), flush=True)
    if args.reference:
        from sweep.compute import devices as dev

        ref = {"versions": dev.versions(), "platform": by_name[sp[0]["name"]].get("platform"),
               "device": by_name[sp[0]["name"]].get("device"), "sets": {}}
        for s in sp:
            if "run_s" not in by_name[s["name"]]:
                print(f"reference: {s['name']} failed ({by_name[s['name']].get('error')})")
                if s["precision"] == "float64":
                    return 1
                continue
            ref["sets"].setdefault(s["set"], {})[s["precision"]] = rows_of(s["out"], N_COMPARE)
        for name, per in ref["sets"].items():
            if "float32" in per:   # what float32 rounding alone does: the basis of TOLERANCES
                print(name, "CPU float32 vs float64:", json.dumps(compare(per["float32"], per["float64"])))
        REFERENCE.parent.mkdir(parents=True, exist_ok=True)
        REFERENCE.write_text(json.dumps(ref, indent=1))
        print(f"wrote {REFERENCE.relative_to(ROOT)}")
        return 0

    if extra:
        import bench_tether

        bench_tether.print_variants([r for r in results if r["name"] in {e["name"] for e in extra}])
    (work / "results.json").write_text(json.dumps({"results": results, "specs": sp}, indent=1, default=float))
    verdict = judge(results, sp)
    verdict["wall_s"] = time.perf_counter() - t0
    return report(verdict, args.out)


def judge(results: list[dict], sp: list[dict]) -> dict:
    """The verdict of a GPU run: divergence counts and comparisons with the CPU float64 reference."""
    by_name = {r["name"]: r for r in results}
    ref = json.loads(REFERENCE.read_text()) if REFERENCE.exists() else None
    verdict = {"results": results, "reference_versions": ref and ref["versions"], "comparisons": {}, "pass": True,
               "backend": next((x.get("fixed", {}).get("backend") for x in sp if x.get("fixed")), "jax")}
    for s in SETS:
        # the precisions run for this set (backend warp: float32 only); a set not run at all fails on both
        run = {x["precision"] for x in sp if x["set"] == s}
        precisions = [p for p in ("float32", "float64") if p in run or not run]
        r32 = by_name.get(f"{s}_float32", {})
        ok_div = "run_s" in r32 and r32["not_ok"] == 0
        verdict["comparisons"][s] = {"diverged": r32.get("not_ok"), "rows": r32.get("rows"), "pass_diverged": ok_div}
        verdict["pass"] &= ok_div
        for p in precisions:
            r = by_name.get(f"{s}_{p}", {})
            if "run_s" not in r or ref is None:
                verdict["comparisons"][s][f"gpu_{p}_vs_cpu_float64"] = {
                    "error": r.get("error") if ref else f"no reference file {REFERENCE.relative_to(ROOT)}"}
                verdict["pass"] = False
                continue
            c = compare(rows_of(next(x["out"] for x in sp if x["name"] == r["name"]), N_COMPARE),
                        ref["sets"][s]["float64"])
            verdict["comparisons"][s][f"gpu_{p}_vs_cpu_float64"] = c
            verdict["pass"] &= all(v["pass"] for v in c.values())
    return verdict


def report(verdict: dict, out: str) -> int:
    print(f"\nbackend {verdict.get('backend', 'jax')}")
    print(f"{'set':>8} {'vs CPU float64':>15} " + " ".join(f"{k:>22}" for k in TOLERANCES))
    for s, c in verdict["comparisons"].items():
        for p in [p for p in ("float32", "float64") if f"gpu_{p}_vs_cpu_float64" in c]:
            cc = c[f"gpu_{p}_vs_cpu_float64"]
            cells = [("ERR" if k not in cc else f"{cc[k]['max_abs_diff']:.2e}{'' if cc[k]['pass'] else ' FAIL'}")
                     for k in TOLERANCES]
            print(f"{s:>8} {'GPU ' + p:>15} " + " ".join(f"{x:>22}" for x in cells))
        print(f"{s:>8} diverged (float32, all rows): {c['diverged']} of {c['rows']}")
    print(f"acceptance check: {'PASS' if verdict['pass'] else 'FAIL'}"
          + (f" in {verdict['wall_s']:.0f} s" if "wall_s" in verdict else ""))
    if out:
        Path(out).write_text(json.dumps(verdict, indent=1, default=float))
    return 0 if verdict["pass"] else 1

if __name__ == "__main__":
    sys.exit(main())
