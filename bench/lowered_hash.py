"""Fingerprint of the programs the engine compiles: sha256 of the StableHLO text (no debug info) that a
BucketRunner lowers for one 16-row chunk of the default configuration of each model (a few rows varied so
the shared/prepare step sees several distinct values). Equal fingerprints = equal programs = the same
persistent compilation-cache entries.

    python bench/lowered_hash.py                      # the default configurations (not the tether)
    python bench/lowered_hash.py studies/smoke.toml   # a study: the first 4 rows of each bucket (lowering only)
"""
from __future__ import annotations

import argparse
import hashlib

import numpy as np
import pandas as pd


CASES = [("oscillator", {}), ("chatter", {}), ("lobes", {}), ("chatter", {"posture_mode": "tcp"})]
VARIED = ("depth_mm", "zeta", "omega_rad_s", "spindle_rpm")


def chunk(model, static: dict, n: int = 16) -> pd.DataFrame:
    rows = []
    for i in range(n):
        r = {p.name: p.default for p in model.params} | static
        for name in VARIED:
            if name in r and not model.param(name).static:
                r[name] = r[name] * (1 + 0.01 * (i % 3))
        rows.append(r)
    table = pd.DataFrame(rows)
    table.insert(0, "row", np.arange(n))
    table.insert(0, "config_id", [str(i) for i in range(n)])
    return table


def study_hashes(path: str) -> None:
    import jax

    from sweep.compute.batch import stack_traced
    from sweep.compute.buckets import make_buckets
    from sweep.compute.runner import BucketRunner
    from sweep.input.space import expand
    from sweep.input.study import load_study

    study = load_study(path)
    table = expand(study)
    for b in make_buckets(study.model, table):
        rows = b.rows[:4]
        sub = table.iloc[np.concatenate([rows, np.repeat(rows[-1:], 4 - len(rows))])]
        text = BucketRunner(study.model, b, jax.devices()).batched.lowered(stack_traced(study.model, sub)).as_text()
        print(f"{path} bucket {b.index} ({len(b.rows)} rows) sha256 {hashlib.sha256(text.encode()).hexdigest()[:16]} "
              f"({len(text)} characters)")


def main():
    import jax

    from sweep.compute.batch import stack_traced
    from sweep.compute.buckets import make_buckets
    from sweep.registry import get_model
    from sweep.compute.runner import BucketRunner

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("study", nargs="?", help="a study file: fingerprint its buckets instead of the defaults")
    args = ap.parse_args()
    if args.study:
        return study_hashes(args.study)
    for name, static in CASES:
        model = get_model(name)
        table = chunk(model, static)
        runner = BucketRunner(model, make_buckets(model, table)[0], jax.devices())
        text = runner.batched.lowered(stack_traced(model, table)).as_text()
        print(f"{name:10s} {static!s:28s} sha256 {hashlib.sha256(text.encode()).hexdigest()[:16]} "
              f"({len(text)} characters)")


if __name__ == "__main__":
    main()
