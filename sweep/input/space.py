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
from ..model import ParamError

from ..errors import InputError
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


CONFIG_ID_SCHEME = 2  # recorded in the manifest; a folder written under another scheme is not resumed
_SCHEME_TAG = "sweep.config_id/2"
_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31 = np.uint64(30), np.uint64(27), np.uint64(31)
# byte -> its two hex digits as two UCS-4 code points in one native uint64, so that 8 bytes of a hash gather
# into the 16 characters of a numpy 'U16' string
_HEX = np.array([[ord(c) for c in f"{i:02x}"] for i in range(256)], dtype=np.uint32).view(np.uint64).ravel()


def _sha64(text: str) -> np.uint64:
    """The first 8 bytes of sha256(text, UTF-8) as a big-endian unsigned integer."""
    return np.uint64(int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "big"))


def _mix(z: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser, in place on a uint64 array (a bijection of 64-bit words; products wrap)."""
    z ^= z >> _S30
    z *= _M1
    z ^= z >> _S27
    z *= _M2
    z ^= z >> _S31
    return z


def _column_tokens(name: str, col: pd.Series) -> np.ndarray:
    """One uint64 token per row of a column (see config_ids)."""
    kind = col.dtype.kind
    if kind in "fiub":
        if kind == "f":
            x = col.to_numpy(dtype=np.float64) + 0.0  # a copy; -0.0 + 0.0 is 0.0
            x[np.isnan(x)] = np.nan  # one NaN bit pattern
            bits = x.view(np.uint64)
        else:
            bits = col.to_numpy().astype(np.uint64)  # a copy; integers modulo 2**64, bools 0 or 1
        tag = {"f": "float64", "b": "bool"}.get(kind, "int64")
        bits ^= _sha64(f"{tag}:{_token(name)}")
        return bits
    try:  # one token per distinct value (pd.factorize keeps the first spelling of equal values)
        codes, uniques = pd.factorize(col, use_na_sentinel=False)
        uniques = np.asarray(uniques, dtype=object).tolist()
    except TypeError:  # unhashable values (array parameters: lists): one per distinct object
        values = col.to_numpy(dtype=object)
        codes, _ = pd.factorize(np.fromiter(map(id, values), dtype=np.int64, count=len(values)))
        first = np.empty(codes.max(initial=-1) + 1, dtype=np.int64)
        first[codes[::-1]] = np.arange(len(codes) - 1, -1, -1)
        uniques = values[first].tolist()
    toks = np.array([_sha64(f"{_token(name)}:{_token(u)}") for u in uniques], dtype=np.uint64)
    return toks[codes]


def config_ids(model_name: str, table: pd.DataFrame, names: list[str]) -> np.ndarray:
    """Stable 16-hex-digit id per row (a str each), a 64-bit hash of the model name and of every resolved
    parameter value, in numpy over all rows at once (scheme 2; the manifest records CONFIG_ID_SCHEME).

    sha64(s) is the first 8 bytes (big-endian) of sha256(s); J(v) the JSON text of v (`_token`); mix the
    splitmix64 finaliser on uint64 (wrapping). Token of a row's value v in column `name`: a float64, int64
    or bool column gives the 64 bits of v (IEEE 754 bits with -0.0 as 0.0 and one NaN; the integer's two's
    complement; 0 or 1) XOR sha64("float64:" | "int64:" | "bool:" + J(name)); any other column (strings,
    array parameters, the case label) gives sha64(J(name) + ":" + J(v)). Then h = sha64("sweep.config_id/2:"
    + J(model_name)), h = mix(h XOR token) for every column in `names` order, and the id is h as 16
    lowercase hex digits. Equal values give equal ids whatever the column's origin; rows that differ in
    one value never share an id (each step is a bijection)."""
    n = len(table)
    h = np.full(n, _sha64(f"{_SCHEME_TAG}:{_token(model_name)}"), dtype=np.uint64)
    with np.errstate(over="ignore"):
        for name in names:
            h ^= _column_tokens(name, table[name])
            _mix(h)
    return np.take(_HEX, h.astype(">u8").view(np.uint8)).view("U16").astype(object)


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
