"""Expand a Study into its configuration table: cases x grid x sample, deterministic for a seed.

Row order: cases outermost, then the grid (first key slowest, like itertools.product), then the sample.
Every parameter of the model gets a column (fixed value, swept value or default), plus `case` when the
study labels its cases, `row` (0..n-1) and `config_id` (hash of the resolved configuration).
"""
from __future__ import annotations

import hashlib
import json
import math
import warnings

import numpy as np
import pandas as pd
from .model import ParamError

from .errors import InputError
from .study import CASE_LABEL, Sample, Study

DEFAULT_MAX_ROWS = 1_000_000


def table_size(study: Study) -> int:
    n = max(1, len(study.cases))
    for vals in study.grid.values():
        n *= len(vals)
    if study.sample is not None:
        n *= study.sample.n
    return n


def unit_sample(method: str, n: int, d: int, seed: int) -> np.ndarray:
    """n points in [0, 1)^d; the same for the same (method, n, d, seed)."""
    if method == "random":
        return np.random.default_rng(seed).random((n, d))
    from scipy.stats import qmc

    cls = qmc.Sobol if method == "sobol" else qmc.LatinHypercube
    try:
        engine = cls(d, rng=np.random.default_rng(seed))
    except TypeError:  # scipy < 1.15 spells it `seed`
        engine = cls(d, seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Sobol balance warning for n not a power of two
        return engine.random(n)


def sample_columns(model, sample: Sample) -> dict[str, list]:
    names = list(sample.ranges)
    u = unit_sample(sample.method, sample.n, len(names), sample.seed)
    cols = {}
    for j, name in enumerate(names):
        r, p, uj = sample.ranges[name], model.param(name), u[:, j]
        if r.choices is not None:
            idx = np.minimum((uj * len(r.choices)).astype(int), len(r.choices) - 1)
            cols[name] = [r.choices[i] for i in idx]
            continue
        if r.log:
            vals = np.exp(np.log(r.low) + uj * (np.log(r.high) - np.log(r.low)))
        else:
            span = r.high - r.low + (1 if p.kind == "int" else 0)
            vals = r.low + uj * span
        if p.kind == "int":
            vals = np.clip(np.floor(vals) if not r.log else np.round(vals), r.low, r.high).astype(np.int64)
        else:
            vals = np.clip(vals, r.low, r.high)
        cols[name] = vals.tolist()
    return cols


def _token(value) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def config_ids(model_name: str, table: pd.DataFrame, names: list[str]) -> np.ndarray:
    """Stable 16-hex-digit id per row: sha256 of the model name and every resolved parameter value."""
    token_cols = []
    for name in names:
        col = table[name]
        if col.dtype != object or not any(isinstance(v, list) for v in col.iloc[:1]):
            # one token per distinct value (pd.factorize keeps the first spelling of equal values, as a
            # dict keyed by value would), gathered back to the rows
            codes, uniques = pd.factorize(col, use_na_sentinel=False)
            toks = np.array([f'"{name}":{_token(u)}' for u in np.asarray(uniques, dtype=object).tolist()],
                            dtype=object)
            token_cols.append(toks[codes])
            continue
        cache: dict = {}
        toks = []
        for v in col.tolist():
            key = json.dumps(v)
            t = cache.get(key)
            if t is None:
                t = cache[key] = f'"{name}":{_token(v)}'
            toks.append(t)
        token_cols.append(toks)
    prefix = f'{{"model":{_token(model_name)},'
    sha = hashlib.sha256
    return np.array([sha((prefix + ",".join(parts) + "}").encode()).hexdigest()[:16]
                     for parts in zip(*token_cols)], dtype=object)


def expand(study: Study, max_rows: int = DEFAULT_MAX_ROWS) -> pd.DataFrame:
    model = study.model
    n = table_size(study)
    if n > max_rows:
        parts = [f"{len(study.cases)} cases"] if study.cases else []
        parts += [f"{len(v)} {k}" for k, v in study.grid.items()]
        parts += [f"{study.sample.n} samples"] if study.sample is not None else []
        shape = " x ".join(parts)
        raise InputError(f"{study.path}: the sweep has {n:,} rows ({shape}), more than the limit of "
                         f"{max_rows:,}; shrink it or confirm with --max-rows {n}")
    grid_lens = [len(v) for v in study.grid.values()]
    ng = math.prod(grid_lens)
    ns = study.sample.n if study.sample else 1
    idx = np.arange(n)
    ic, ig, is_ = idx // (ng * ns), (idx // ns) % ng, idx % ns
    grid_idx = np.unravel_index(ig, grid_lens) if grid_lens else ()
    sampled = sample_columns(model, study.sample) if study.sample else {}

    cols: dict[str, object] = {"row": idx}
    if any(CASE_LABEL in c for c in study.cases):
        labels = [c.get(CASE_LABEL, f"case{i + 1}") for i, c in enumerate(study.cases)]
        cols[CASE_LABEL] = np.array(labels, dtype=object)[ic]
    grid_pos = {k: j for j, k in enumerate(study.grid)}
    case_keys = {k for c in study.cases for k in c} - {CASE_LABEL}
    for p in model.params:
        if p.name in study.fixed:
            values, which = [study.fixed[p.name]], np.zeros(n, dtype=int)
        elif p.name in grid_pos:
            values, which = study.grid[p.name], grid_idx[grid_pos[p.name]]
        elif p.name in case_keys:
            values, which = [c.get(p.name, p.default) for c in study.cases], ic
        elif p.name in sampled:
            values, which = sampled[p.name], is_
        else:
            values, which = [p.default], np.zeros(n, dtype=int)
        cols[p.name] = _column(p, values, which)
    table = pd.DataFrame(cols)
    try:
        model.check(table)
    except ParamError as e:
        raise InputError(f"{study.path}: {e}") from None
    table["config_id"] = config_ids(model.name, table, [p.name for p in model.params] +
                                    ([CASE_LABEL] if CASE_LABEL in table else []))
    dup = table["config_id"].duplicated()
    if dup.any():
        j = int(np.flatnonzero(dup.to_numpy())[0])
        i = int(np.flatnonzero((table["config_id"] == table["config_id"].iloc[j]).to_numpy())[0])
        where = ("[sample] drew it twice (sample a discrete parameter over a [grid] instead, or widen "
                 "its range)") if study.sample is not None and not study.cases else \
            "the study lists it twice (duplicate [[cases]] or cases that equal each other once defaults apply)"
        raise InputError(f"{study.path}: rows {i} and {j} are the same configuration "
                         f"(config_id {table['config_id'].iloc[j]}): {where}; every configuration must be "
                         f"distinct")
    return table


def _column(p, values: list, which: np.ndarray):
    if p.kind == "float":
        return np.asarray(values, dtype=np.float64)[which]
    if p.kind == "int":
        return np.asarray(values, dtype=np.int64)[which]
    if p.kind == "bool":
        return np.asarray(values, dtype=bool)[which]
    arr = np.empty(len(values), dtype=object)
    arr[:] = values  # keeps lists as single objects
    return arr[which]
