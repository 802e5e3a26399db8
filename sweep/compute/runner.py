"""Execute buckets: build the program once, compile its BatchedProgram once per bucket, feed chunks.

A run passes the process's shared BatchedProgram of each bucket (sweep/compute/batch.py shared_program), so a
structure run before in the same process is neither traced nor compiled again; without one, a fresh
BatchedProgram is made (the benchmarks time compiles so).

The batch axis of every chunk is sharded over the selected local devices (sweep/compute/batch.py).
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass

import jax
import numpy as np
import pandas as pd

from .batch import BatchedProgram, Launched, stack_traced
from ..model import DIVERGED, Output
from .buckets import Bucket, TracedRows
from ..input.study import CASE_LABEL


@dataclass
class ChunkResult:
    metrics: pd.DataFrame
    traces: pd.DataFrame | None
    compile_s: float
    run_s: float
    done_at: float = 0.0   # time.perf_counter() when the chunk was found finished


@dataclass
class PendingChunk:
    """A chunk launched on the device and not collected yet."""

    rows: np.ndarray
    job: Launched


@dataclass
class BucketRunner:
    """One bucket's BatchedProgram (sweep/compute/batch.py) fed chunk by chunk: chunks padded to the bucket's chunk
    size, timed, and turned into metrics / traces frames with status labels. `batched`: a BatchedProgram of
    the bucket's static combination to use (the run's shared one); else one is built from `program` (or
    from the bucket's static values)."""

    model: object
    bucket: Bucket
    devices: list
    program: object = None
    batched: BatchedProgram = None

    def __post_init__(self):
        if self.batched is not None:
            self.program = self.batched.program
            return
        if self.program is None:
            self.program = self.model.build(dict(self.bucket.static))
        self.batched = BatchedProgram(self.model, self.program, self.devices)

    @property
    def compile_s(self) -> float:
        return self.batched.compile_s

    def is_compiled(self, table: pd.DataFrame, rows: np.ndarray, chunk_size: int) -> bool:
        """Whether the chunk of `rows` (padded to chunk_size) runs on an executable compiled before."""
        return self.batched.is_compiled(stack_traced(self.model, table.iloc[self._padded(rows, chunk_size)]))

    def compile(self, traced: dict[str, np.ndarray]) -> float:
        """Compile the program for a chunk like `traced` without running it; returns the seconds spent."""
        return self.batched.compile(traced)

    def evaluate(self, traced: dict[str, np.ndarray]) -> tuple[Output, float, float]:
        """Run one (padded) chunk; returns device outputs, compile seconds spent now, run seconds."""
        return self.batched.run(traced)

    # ---- one chunk, from table rows to frames ----
    def run_chunk(self, table: pd.DataFrame, rows: np.ndarray, chunk_size: int,
                  trace_rows: TracedRows | None) -> ChunkResult:
        return self.collect(self.launch_chunk(table, rows, chunk_size), table, trace_rows)

    def launch_chunk(self, table: pd.DataFrame, rows: np.ndarray, chunk_size: int) -> PendingChunk:
        """Start one chunk (padded to chunk_size) on the device and return at once."""
        padded = self._padded(rows, chunk_size)
        return PendingChunk(rows, self.batched.launch(stack_traced(self.model, table.iloc[padded])))

    @staticmethod
    def _padded(rows: np.ndarray, chunk_size: int) -> np.ndarray:
        n = len(rows)
        return np.concatenate([rows, np.repeat(rows[-1:], chunk_size - n)]) if n < chunk_size else rows

    def collect(self, pending: PendingChunk, table: pd.DataFrame, trace_rows: TracedRows | None,
                device_free_at: float = 0.0, stall_after_s: float | None = None) -> ChunkResult | None:
        """Wait for a launched chunk and turn its outputs into frames. Its run time is from when the device
        could start it (its launch, or device_free_at: when the chunk before it was found finished, if that
        came later) to when it was found finished (ChunkResult.done_at). None if it is not finished
        stall_after_s after the wait began."""
        out = pending.job.wait(stall_after_s)
        if out is None:
            return None
        done = time.perf_counter()
        run_s = done - max(pending.job.started, device_free_at)
        rows, n, compile_s = pending.rows, len(pending.rows), pending.job.compile_s
        metrics = self._metrics_frame(table.iloc[rows], out, n)
        traces = None
        if trace_rows and out.traces:
            lanes = np.flatnonzero(trace_rows.mask(table["row"].to_numpy()[rows]))
            if len(lanes):
                traces = self._traces_frame(table.iloc[rows[lanes]], out.traces, lanes)
        return ChunkResult(metrics, traces, compile_s, run_s, done)

    def _metrics_frame(self, rows: pd.DataFrame, out: Output, n: int) -> pd.DataFrame:
        model = self.model
        host = jax.device_get((out.metrics, out.status))
        values, status = host
        missing = [m.name for m in model.metrics if m.name not in values]
        if missing:
            raise RuntimeError(f"model {model.name!r} did not return metrics {missing}")
        # .array keeps a column's own storage (text stays arrow-backed: no round trip through Python str)
        cols = {"config_id": rows["config_id"].array, "row": rows["row"].to_numpy()}
        if CASE_LABEL in rows:
            cols[CASE_LABEL] = rows[CASE_LABEL].array
        for p in model.params:
            v = rows[p.name]
            cols[p.name] = v.map(json.dumps).to_numpy() if p.kind == "array" else v.array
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
