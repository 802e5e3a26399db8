"""Evaluate rows without the engine (tests, notebooks, the benchmark): defaults filled in, one jitted
vmapped program per static combination, batches padded to a power of two to bound recompiles."""
from __future__ import annotations

from functools import lru_cache

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from . import MODEL


def _key(static: dict):
    return tuple(sorted(static.items()))


@lru_cache(maxsize=32)
def _compiled(key):
    prog = MODEL.build(dict(key))
    return jax.jit(jax.vmap(prog.evaluate))


def evaluate_rows(rows, **static) -> pd.DataFrame:
    """rows: list of dicts or a DataFrame of traced parameters (missing ones take their defaults).
    static: static parameters (missing ones take their defaults). Returns metrics + status per row."""
    table = pd.DataFrame(list(rows)) if not isinstance(rows, pd.DataFrame) else rows.reset_index(drop=True)
    st = {p.name: static.get(p.name, p.default) for p in MODEL.params if p.static}
    unknown = set(static) - set(st)
    if unknown:
        raise KeyError(f"not static parameters: {sorted(unknown)}")
    n = len(table)
    m = max(64, 1 << int(np.ceil(np.log2(max(n, 1)))))
    batch = {}
    for p in MODEL.params:
        if p.static:
            continue
        col = table[p.name].fillna(p.default).to_numpy() if p.name in table else np.full(n, p.default)
        col = np.concatenate([col, np.repeat(col[:1], m - n)]) if m > n else col
        batch[p.name] = jnp.asarray(col, jnp.int32 if p.kind == "int" else jnp.float32)
    out = _compiled(_key(st))(batch)
    df = pd.DataFrame({k: np.asarray(v)[:n] for k, v in out.metrics.items()})
    df["status"] = np.asarray(out.status)[:n]
    return df
