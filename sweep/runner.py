"""Execute buckets: build the program once, compile jit(vmap(evaluate)) once per bucket, feed chunks.

The batch axis of every chunk is sharded over the selected local devices (a 1-D mesh named "batch");
with one device this is the plain single-device program.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
from .model import DIVERGED, Output

from .plan import Bucket
from .study import CASE_LABEL


@dataclass
class ChunkResult:
    metrics: pd.DataFrame
    traces: pd.DataFrame | None
    compile_s: float
    run_s: float


def _next_pow2(n: int) -> int:
    return 1 << int(np.ceil(np.log2(max(1, n))))


def traced_inputs(model, rows: pd.DataFrame) -> dict[str, np.ndarray]:
    x64 = bool(jax.config.jax_enable_x64)
    fdt, idt = (np.float64, np.int64) if x64 else (np.float32, np.int32)
    out = {}
    for p in model.params:
        if p.static:
            continue
        col = rows[p.name]
        if p.kind == "array":
            out[p.name] = np.stack([np.asarray(v, dtype=fdt) for v in col])
        elif p.kind == "int":
            out[p.name] = col.to_numpy().astype(idt)
        elif p.kind == "bool":
            out[p.name] = col.to_numpy().astype(bool)
        else:
            out[p.name] = col.to_numpy().astype(fdt)
    return out


@dataclass
class BucketRunner:
    model: object
    bucket: Bucket
    devices: list
    program: object = None
    compile_s: float = 0.0
    _compiled: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.program is None:
            self.program = self.model.build(dict(self.bucket.static))
        mesh = Mesh(np.array(self.devices), ("batch",))
        self.batch = NamedSharding(mesh, P("batch"))
        self.replicated = NamedSharding(mesh, P())

    # ---- the batched function ----
    def _batched(self):
        prog = self.program

        def normalise(out: Output, n: int) -> Output:
            status = out.status if out.status is not None else jnp.zeros((n,), jnp.int32)
            return Output(metrics=out.metrics, status=status.astype(jnp.int32), traces=out.traces or {})

        if prog.prepare is None:
            def batched(traced):
                n = jax.tree.leaves(traced)[0].shape[0] if traced else 1
                return normalise(jax.vmap(prog.evaluate)(traced), n)
            return batched

        def batched_shared(traced, shared_u, inv):
            prepared = jax.vmap(prog.prepare)(shared_u)
            per_row = jax.tree.map(lambda a: a[inv], prepared)
            return normalise(jax.vmap(prog.evaluate)(traced, per_row), inv.shape[0])
        return batched_shared

    def _compile(self, key, args, shardings):
        if key not in self._compiled:
            t = time.perf_counter()
            fn = jax.jit(self._batched(), in_shardings=shardings, out_shardings=self.batch)
            self._compiled[key] = fn.lower(*args).compile()
            self.compile_s += time.perf_counter() - t
        return self._compiled[key]

    def _prepared(self, traced: dict[str, np.ndarray]):
        """(compiled program, device arguments) for one (padded) chunk; compiles on first use of a shape."""
        if self.program.prepare is None:
            args = (jax.device_put(traced, self.batch),)
            return self._compile(("plain",), args, (self.batch,)), args
        names = list(self.program.shared)
        shared_cols = np.stack([traced[n] for n in names], axis=1)
        uniq, inv = np.unique(shared_cols, axis=0, return_inverse=True)
        n_u = min(_next_pow2(len(uniq)), len(shared_cols))
        uniq = np.concatenate([uniq, np.repeat(uniq[-1:], n_u - len(uniq), axis=0)])
        shared_u = {n: uniq[:, j].astype(traced[n].dtype) for j, n in enumerate(names)}
        args = (jax.device_put(traced, self.batch), jax.device_put(shared_u, self.replicated),
                jax.device_put(inv.reshape(-1).astype(np.int32), self.batch))
        return self._compile(("shared", n_u), args, (self.batch, self.replicated, self.batch)), args

    def compile(self, traced: dict[str, np.ndarray]) -> float:
        """Compile the program for a chunk like `traced` without running it; returns the seconds spent."""
        c0 = self.compile_s
        self._prepared(traced)
        return self.compile_s - c0

    def evaluate(self, traced: dict[str, np.ndarray]) -> tuple[Output, float, float]:
        """Run one (padded) chunk; returns device outputs, compile seconds spent now, run seconds."""
        c0 = self.compile_s
        compiled, args = self._prepared(traced)
        t = time.perf_counter()
        out = jax.block_until_ready(compiled(*args))
        return out, self.compile_s - c0, time.perf_counter() - t

    # ---- one chunk, from table rows to frames ----
    def run_chunk(self, table: pd.DataFrame, rows: np.ndarray, chunk_size: int,
                  trace_rows: set[int] | None) -> ChunkResult:
        n = len(rows)
        padded = np.concatenate([rows, np.repeat(rows[-1:], chunk_size - n)]) if n < chunk_size else rows
        sub = table.iloc[padded]
        out, compile_s, run_s = self.evaluate(traced_inputs(self.model, sub))
        metrics = self._metrics_frame(table.iloc[rows], out, n)
        traces = None
        if trace_rows and out.traces:
            row_ids = table["row"].to_numpy()[rows]
            lanes = np.array([i for i, r in enumerate(row_ids) if int(r) in trace_rows], dtype=np.int64)
            if len(lanes):
                traces = self._traces_frame(table.iloc[rows[lanes]], out.traces, lanes)
        return ChunkResult(metrics, traces, compile_s, run_s)

    def _metrics_frame(self, rows: pd.DataFrame, out: Output, n: int) -> pd.DataFrame:
        model = self.model
        host = jax.device_get((out.metrics, out.status))
        values, status = host
        missing = [m.name for m in model.metrics if m.name not in values]
        if missing:
            raise RuntimeError(f"model {model.name!r} did not return metrics {missing}")
        cols = {"config_id": rows["config_id"].to_numpy(), "row": rows["row"].to_numpy()}
        if CASE_LABEL in rows:
            cols[CASE_LABEL] = rows[CASE_LABEL].to_numpy()
        for p in model.params:
            v = rows[p.name]
            cols[p.name] = v.map(json.dumps).to_numpy() if p.kind == "array" else v.to_numpy()
        codes = np.asarray(status)[:n].astype(np.int64)
        bad = np.zeros(n, dtype=bool)
        for m in model.metrics:
            arr = np.asarray(values[m.name])[:n]
            if m.dtype == "bool":
                cols[m.name] = arr.astype(bool)
            elif m.dtype == "int":
                cols[m.name] = arr.astype(np.int64)
            else:
                arr = arr.astype(np.float64)
                cols[m.name] = arr
                if not m.nan_ok:
                    bad |= ~np.isfinite(arr)
        labels = np.empty(n, dtype=object)
        for c in np.unique(codes):   # per distinct code, not per row
            labels[codes == c] = model.status_codes.get(int(c), f"status_{int(c)}")
        labels[(codes == 0) & bad] = DIVERGED
        cols["status"] = labels
        return pd.DataFrame(cols)

    def _traces_frame(self, rows: pd.DataFrame, traces: dict, lanes: np.ndarray) -> pd.DataFrame:
        chans = [m.name for m in self.model.traces if m.name in traces]
        host = jax.device_get({c: traces[c][lanes] for c in chans})
        t_len = np.asarray(host[chans[0]]).shape[1]
        frame = {"config_id": np.repeat(rows["config_id"].to_numpy(), t_len),
                 "row": np.repeat(rows["row"].to_numpy(), t_len),
                 "step": np.tile(np.arange(t_len, dtype=np.int64), len(lanes))}
        for c in chans:
            frame[c] = np.asarray(host[c], dtype=np.float64).reshape(-1)
        return pd.DataFrame(frame)
