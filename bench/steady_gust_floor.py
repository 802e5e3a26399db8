"""The gust's own residual swing in a steady design (objective "steady"): each design of one or more tune
outputs (their tuned profiles and the study's baselines) over a batch of conditions, once as sampled and once
with the gust's amplitude set to 0 (everything else equal). The difference of the two pitch traces is the
gust's part of the swing, the trace without the gust the manoeuvre's own part.

    python bench/steady_gust_floor.py results/steady_profile                  # the tune's own batch
    python bench/steady_gust_floor.py results/s0 results/s1 --seed 7 --n 16   # a held-out batch, 2 tunes
    python bench/steady_gust_floor.py results/s0 --json gust_floor.json

Per design and batch (mean and worst over the conditions, and per condition), in the first channel's unit:
the residual swing (RMS of y - y_ss after steady_after_s, the design table's definition) with the gust,
without it and of the gust's part; how design-independent the gust's part is (RMS over the window and the
batch of its difference from the designs' mean gust part, relative to that mean's RMS); and the batch spread
of the gust's part (sqrt of the mean over the conditions of the mean square of its deviation from the
batch's mean gust part). With a linear response and a manoeuvre part the same in every condition, the mean
over the batch of RMS^2 (manoeuvre + gust) is smallest when the manoeuvre part cancels the batch's mean gust
part, and then equals spread^2: what one open-loop profile cannot remove (compare it with the quadratic
mean over the batch of the residual swing with the gust, "rms"). Ratios to the baseline
`--reference` (zvd) of the residual swing with and without the gust.

The first output names the study (structure, batch ranges, baselines); every other one must share its
[fixed] table and tuned names. The batch is the first output's (its n and seed) unless --seed / --n say
otherwise.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

GUST = "gust_amplitude_m_per_s"


def load_tune(out: Path):
    """(study, spec, best tuned numbers in the spec's order) of a finished steady tune's output folder."""
    from sweep.errors import InputError
    from sweep.input.study import parse_study
    from sweep.tune.output import read_tune_manifest
    from sweep.tune.spec import parse_tune

    try:
        m = read_tune_manifest(out)
    except InputError as e:
        raise InputError(f"{out}: not a finished tune output ({e})") from None
    if m["state"] != "finished" or not m.get("result"):
        raise InputError(f"{out}: not a finished tune output (its state is {m['state']!r})")
    study = parse_study(m["study"]["text"], Path(m["study"]["path"]), m["study"]["overrides"])
    spec = parse_tune(study)
    if spec.objective != "steady":
        raise InputError(f"{out}: objective = {spec.objective!r}; this script reads steady tunes")
    return study, spec, np.array([m["result"]["best"][n] for n in spec.names], float)


def stats(x: np.ndarray) -> dict:
    """Over the batch: the mean, the largest and the quadratic mean (compare with the batch spread)."""
    return {"mean": float(np.mean(x)), "worst": float(np.max(x)), "rms": float(np.sqrt(np.mean(np.square(x))))}


def gust_floor(study, spec, obj, tuned: dict, values: dict, without: str = GUST,
               reference: str = "zvd") -> dict:
    """{design: measures} over the batch `values` {Key: [n]} (see the module's docstring); tuned = {label:
    tuned numbers}."""
    from sweep.errors import InputError
    from sweep.tune.designs import design_programs, design_set, host
    from sweep.tune.steady import Key, deviations, design_metrics

    steady, time, ch = spec.extra, study.model.time_trace, spec.channels[0]
    key = next((k for k in values if k.param == without and not k.index), None)
    if key is None:
        raise InputError(f"--without {without}: not a range of [tune.batch.ranges] ({[str(k) for k in values]})")
    calm = {**values, key: np.zeros_like(values[key])}
    one, over_batch = design_programs(obj.sim)
    designs, _, _, _ = design_set(study, spec, obj, tuned, one)   # no search: no designs tuned alone
    out, parts = {}, {}
    for label, traced in designs.items():
        w, c = host(over_batch(traced, values)), host(over_batch(traced, calm))
        gust = {time: w[time], ch: w[ch] - c[ch]}
        resid = {name: design_metrics(tr, [ch], time, steady.after_s, 0.0)["residual"]
                 for name, tr in (("with_gust", w), ("without_gust", c), ("gust_part", gust))}
        out[label] = {**{name: stats(r) for name, r in resid.items()},
                      "per_condition": {name: r.tolist() for name, r in resid.items()}}
        dev, mask = (np.asarray(a) for a in deviations(gust[ch], gust[time], steady.after_s))
        parts[label] = dev[:, mask[0] > 0]                         # [n, samples after steady_after_s]
    mean_part = np.mean(list(parts.values()), axis=0)
    scale = np.sqrt(np.mean(mean_part**2))
    for label, part in parts.items():
        out[label]["gust_part_vs_designs"] = float(np.sqrt(np.mean((part - mean_part) ** 2)) / scale) \
            if scale > 0 else 0.0
        out[label]["gust_part_batch_spread"] = float(np.sqrt(np.mean((part - part.mean(0)) ** 2)))
    if reference in out:
        ref = out[reference]
        for m in out.values():
            m[f"ratio_to_{reference}"] = {f"{part}_{s}": m[part][s] / ref[part][s]
                                          for part in ("with_gust", "without_gust") for s in ("mean", "worst")}
    return out


def table(result: dict, unit: str, reference: str) -> str:
    head = (f"| design | with gust mean / worst ({unit}) | without gust | gust's part | gust part vs designs "
            f"(rel.) | with gust, RMS over the batch ({unit}) | gust part batch spread ({unit}) | /{reference} with "
            f"| /{reference} without |")
    lines = [head, "|" + "---|" * 9]

    def pair(d: dict) -> str:
        return f"{d['mean']:.3f} / {d['worst']:.3f}"

    for label, m in result.items():
        r = m.get(f"ratio_to_{reference}")
        ratios = [f"{r[p + '_mean']:.2f}x / {r[p + '_worst']:.2f}x" if r else ""
                  for p in ("with_gust", "without_gust")]
        cells = [label, pair(m["with_gust"]), pair(m["without_gust"]), pair(m["gust_part"]),
                 f"{m['gust_part_vs_designs']:.3f}", f"{m['with_gust']['rms']:.3f}",
                 f"{m['gust_part_batch_spread']:.3f}", *ratios]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("outputs", nargs="+", type=Path, help="finished steady tune output folders")
    ap.add_argument("--seed", type=int, help="the batch's Sobol seed (default: the first output's)")
    ap.add_argument("--n", type=int, help="conditions in the batch (default: the first output's)")
    ap.add_argument("--without", default=GUST, help="the sampled parameter set to 0 in the second evaluation")
    ap.add_argument("--reference", default="zvd", help="the design the ratios divide by")
    ap.add_argument("--json", type=Path, help="write the result here")
    a = ap.parse_args(argv)

    from sweep.compute import devices as dev
    from sweep.errors import InputError
    from sweep.input.space import expand
    from sweep.tune.designs import channel_unit
    from sweep.tune.objective import make_objective
    from sweep.tune.output import write_json

    try:
        tunes = [load_tune(p) for p in a.outputs]
        study, spec, _ = tunes[0]
        for p, (s, sp, _) in zip(a.outputs[1:], tunes[1:]):
            if s.fixed != study.fixed or sp.names != spec.names:
                raise InputError(f"{p}: its [fixed] table or tuned names differ from {a.outputs[0]}'s")
        batch = replace(spec.extra.batch, **{k: v for k, v in (("n", a.n), ("seed", a.seed)) if v is not None})
        if not 1 <= batch.n <= 4096 or batch.seed < 0:
            raise InputError(f"--n {batch.n} must be in [1, 4096] and --seed {batch.seed} >= 0")
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    dev.configure(None, study.precision)
    import jax

    obj = make_objective(study, spec, expand(study))
    names = [p.name for p in a.outputs]
    names = names if len(set(names)) == len(names) else [str(p) for p in a.outputs]
    labels = ["tuned"] if len(tunes) == 1 else [f"tuned {n}" for n in names]
    values = batch.draw()
    try:
        result = gust_floor(study, spec, obj, {lab: t[2] for lab, t in zip(labels, tunes)}, values, a.without,
                            a.reference)
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    unit = channel_unit(study, spec)
    record = {"outputs": [str(p) for p in a.outputs], "channel": spec.channels[0], "unit": unit,
              "steady_after_s": spec.extra.after_s, "without": a.without, "reference": a.reference,
              "batch": {"n": batch.n, "seed": batch.seed, "ranges": {str(k): list(r) for k, r in batch.ranges.items()},
                        "conditions": [{str(k): float(v[i]) for k, v in values.items()} for i in range(batch.n)]},
              "designs": result, "versions": dev.versions(), "device": dev.describe(jax.devices())}
    print(f"residual swing of {spec.channels[0]} after {spec.extra.after_s} s over {batch.n} conditions "
          f"(seed {batch.seed}); {a.without} = 0 without the gust")
    print(table(result, unit, a.reference))
    if a.json:
        write_json(a.json, record)      # strict JSON: a non-finite number is written as a string
    return 0


if __name__ == "__main__":
    sys.exit(main())
