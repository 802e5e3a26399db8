"""Group configuration rows into buckets (one per distinct structure) and cut buckets into chunks.

A bucket is the set of rows sharing every static parameter value (and the shape of every array
parameter): one compiled program each. Chunks have one fixed size per bucket; the last chunk is padded
(by repeating its last row) so a bucket never compiles twice.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pandas as pd

MAX_CHUNK = 16384


@dataclass
class Bucket:
    index: int
    static: dict
    rows: np.ndarray  # table row numbers, in table order
    chunk_size: int = 0

    @property
    def n_chunks(self) -> int:
        return -(-len(self.rows) // self.chunk_size)

    def chunk_rows(self, c: int) -> np.ndarray:
        return self.rows[c * self.chunk_size:(c + 1) * self.chunk_size]

    def label(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.static.items() if not isinstance(v, list)) or "all"


@dataclass(frozen=True)
class TracedRows:
    """The table rows whose time series are kept: the rows numbered below `n` (a study's `traces = N`
    keeps the first N rows' traces, `traces = true` all of them)."""
    n: int

    def __iter__(self):
        return iter(range(self.n))

    def __len__(self) -> int:
        return self.n

    def mask(self, row_numbers: np.ndarray) -> np.ndarray:
        """Which of these row numbers keep their traces."""
        return np.asarray(row_numbers) < self.n


def chunk_name(bucket: int, chunk: int) -> str:
    return f"b{bucket:03d}-c{chunk:05d}"


def make_buckets(model, table: pd.DataFrame) -> list[Bucket]:
    static_names = list(model.static_names)
    array_names = [p.name for p in model.params if p.kind == "array" and not p.static]
    keycols = pd.DataFrame({n: table[n].map(lambda v: json.dumps(v) if isinstance(v, list) else v)
                            if table[n].dtype == object else table[n] for n in static_names})
    for n in array_names:
        keycols[n + ".shape"] = table[n].map(lambda v: str(np.shape(v)))
    if keycols.shape[1] == 0:
        return [Bucket(0, {}, table["row"].to_numpy())]
    groups = keycols.groupby(list(keycols.columns), sort=False, dropna=False).indices
    buckets = []
    for i, (_, idx) in enumerate(sorted(groups.items(), key=lambda kv: kv[1][0])):
        idx = np.sort(idx)
        first = table.iloc[idx[0]]
        static = {n: _plain(first[n]) for n in static_names}
        buckets.append(Bucket(i, static, table["row"].to_numpy()[idx]))
    return buckets


def _plain(v):
    return v.item() if isinstance(v, np.generic) else v


def choose_chunk_size(n_rows: int, bytes_per_config: int, budget_bytes: int, n_devices: int = 1,
                      override: int | None = None, max_chunk: int | None = None) -> int:
    """Override if given; else the largest power of two that fits the memory budget, capped at
    MAX_CHUNK, at the program's own max_chunk and at the bucket size rounded up to a power of two. Always a
    multiple of n_devices."""
    if override is not None:
        size = int(override)
    else:
        fit = max(1, budget_bytes * n_devices // max(1, bytes_per_config))
        size = 1 << int(np.floor(np.log2(min(fit, MAX_CHUNK, max_chunk or MAX_CHUNK))))
        size = min(size, 1 << int(np.ceil(np.log2(max(1, n_rows)))))
    return max(n_devices, -(-size // n_devices) * n_devices)
