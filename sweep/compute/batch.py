"""The one batched path from parameter rows to a model's outputs: the runner, the benchmarks and the tests
all evaluate through it.

    stack_traced(model, rows)            rows -> {traced name: array[N, ...]} (defaults filled in, cast to the
                                         float / int width of the x64 setting)
    batched_program(model, static)       -> BatchedProgram: jit(vmap(evaluate)) of one static combination,
                                         with the shared/prepare step, the batch axis sharded over devices
    shared_program(model, static)        the same, kept for the process: every run and evaluate_rows call of
                                         this (model, static values, x64, devices) gets the one object, so a
                                         shape it has compiled is neither traced nor compiled again
    evaluate_rows(model, rows, **fixed)  rows of any static mix -> Output of host arrays, in row order
    evaluate_one(program, traced)        one unbatched configuration (for jax.grad), prepare step included
    metrics_frame(output)                Output -> DataFrame of the metrics and the status code

A BatchedProgram compiles once per (batch size, padded number of distinct shared combinations, shapes and
dtypes of the traced inputs); `__call__`
pads a batch to a given size (evaluate_rows: a power of two, at least 64 rows, so that calls of varying
sizes reuse a few executables) and cuts the outputs back to the rows given.
"""
from __future__ import annotations

import inspect
import json
import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from ..execute import signals
from ..model import Output

MIN_ROWS_PADDED = 64  # evaluate_rows pads small calls to this many rows: one executable serves them all


def next_pow2(n: int) -> int:
    return 1 << int(np.ceil(np.log2(max(1, n))))


def dtypes() -> tuple[type, type]:
    """(float, int) numpy dtypes of traced values: 64-bit with jax_enable_x64 (precision = "float64"), else
    32-bit."""
    import jax

    return (np.float64, np.int64) if jax.config.jax_enable_x64 else (np.float32, np.int32)


def stack_traced(model, rows) -> dict[str, np.ndarray]:
    """{name: array[N, ...]} of the model's traced parameters over `rows` (a DataFrame, or a sequence of
    dicts of parameter values); a parameter missing from the rows takes its default. Floats and arrays
    are cast to float64/float32 and ints to int64/int32 as jax_enable_x64 is on or off; bools stay bool."""
    fdt, idt = dtypes()
    frame = isinstance(rows, pd.DataFrame)
    if not frame:
        rows = list(rows)
    n = len(rows)
    out = {}
    for p in model.params:
        if p.static:
            continue
        if frame:
            col = rows[p.name] if p.name in rows else pd.Series([p.default] * n, dtype=object)
        else:
            col = pd.Series([r.get(p.name, p.default) for r in rows], dtype=object)
        if p.kind == "array":
            out[p.name] = np.stack([np.asarray(v, dtype=fdt) for v in col]) if n else np.zeros((0,), fdt)
        elif p.kind == "int":
            out[p.name] = col.to_numpy().astype(idt)
        elif p.kind == "bool":
            out[p.name] = col.to_numpy().astype(bool)
        else:
            out[p.name] = col.to_numpy().astype(fdt)
    return out


def evaluate_one(program, traced: Mapping[str, Any]) -> Output:
    """`program.evaluate` of ONE configuration (unbatched; for jax.grad and friends), with its own
    prepare step when the program has one."""
    prepared = None
    if program.prepare is not None:
        prepared = program.prepare({k: traced[k] for k in program.shared})
    return program.evaluate(traced, prepared)


def _normalise(out: Output, n: int) -> Output:
    import jax.numpy as jnp

    status = out.status if out.status is not None else jnp.zeros((n,), jnp.int32)
    return Output(metrics=out.metrics, status=status.astype(jnp.int32), traces=out.traces or {})


@dataclass
class Launched:
    """A batch whose evaluation was started: `wait()` returns its device outputs once they are ready.

    The compiled program is called and waited for in a daemon thread of its own: on the CPU a call can run to
    its end before it returns, and a computation that hangs (a device or a kernel that never finishes) would
    hold the caller forever; the caller's wait has a bound instead (and takes signals while it waits)."""

    compile_s: float
    started: float   # time.perf_counter() when the device got it
    _job: signals.Job | None = None

    @classmethod
    def start(cls, call, compile_s: float) -> "Launched":
        import jax

        launched = cls(compile_s, time.perf_counter())
        launched._job = signals.Job(lambda: jax.block_until_ready(call()), "chunk")
        return launched

    def wait(self, timeout_s: float | None = None) -> Output | None:
        """The outputs once ready (an error of the computation is raised here); None if they are not ready
        within timeout_s. The wait wakes every signals.POLL_S: a signal the OS gave another thread (the
        computation's) interrupts no wait of the main thread, Python runs its handler there only when it wakes."""
        return self._job.wait(timeout_s)


@dataclass
class BatchedProgram:
    """jit(vmap(program.evaluate)) for one static combination, the batch axis sharded over `devices`
    (a 1-D mesh named "batch"; with one device the plain single-device program).

    With `program.prepare`, the distinct combinations of the `program.shared` columns of a batch are
    found on the host, padded to a power of two (at most the batch size) and prepared once each
    (replicated on every device); each row gets its combination's slice of the result."""

    model: Any
    program: Any
    devices: Sequence
    compile_s: float = 0.0
    trace_s: float = 0.0     # the part of compile_s spent tracing and lowering to StableHLO (the rest is XLA's)
    _compiled: dict = field(default_factory=dict)

    def __post_init__(self):
        from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

        try:
            inspect.signature(self.program.evaluate).bind(None, None)
        except TypeError:
            raise TypeError(f"model {getattr(self.model, 'name', self.model)!r}: Program.evaluate must take two "
                            f"arguments (traced, prepared); prepared is None without a prepare step") from None
        except ValueError:   # no signature to inspect (a builtin): let the call say what is wrong
            pass
        self.devices = list(self.devices)
        mesh = Mesh(np.array(self.devices), ("batch",))
        self.batch = NamedSharding(mesh, P("batch"))
        self.replicated = NamedSharding(mesh, P())

    @property
    def executables(self) -> dict:
        """The compiled executables so far, by (kind, batch size[, distinct shared combinations], the inputs'
        shapes and dtypes)."""
        return dict(self._compiled)

    def _function(self):
        import jax

        prog = self.program
        if prog.prepare is None:
            def batched(traced):
                n = jax.tree.leaves(traced)[0].shape[0] if traced else 1
                return _normalise(jax.vmap(prog.evaluate)(traced, None), n)
            return batched

        def batched_shared(traced, shared_u, inv):
            prepared = jax.vmap(prog.prepare)(shared_u)
            per_row = jax.tree.map(lambda a: a[inv], prepared)
            return _normalise(jax.vmap(prog.evaluate)(traced, per_row), inv.shape[0])
        return batched_shared

    def _compile(self, key, args, shardings):
        if key not in self._compiled:
            def lower_and_compile():
                t0 = time.perf_counter()
                lowered = self._lower(args, shardings)
                t1 = time.perf_counter()
                return lowered.compile(), t1 - t0, time.perf_counter() - t0

            # Tracing, lowering (long stretches of C++ for a large model) and XLA's compile (one long call into
            # C++) cannot be cut short by a signal: they run in a thread of their own, and a signal stops the
            # caller's wait at once (the compile is left behind). The model's own JAX settings apply there too:
            # it sets them inside its evaluate (the tether's matmul precision), as it traces.
            compiled, trace_s, total_s = signals.in_thread(lower_and_compile, "compile")
            self._compiled[key] = compiled
            self.trace_s += trace_s
            self.compile_s += total_s
        return self._compiled[key]

    def _lower(self, args, shardings):
        import jax

        return jax.jit(self._function(), in_shardings=shardings, out_shardings=self.batch).lower(*args)

    def _arguments(self, traced: Mapping[str, np.ndarray], n_shared: int | None = None):
        """(cache key, device arguments, their shardings) of a batch whose size is a multiple of the device
        count; n_shared: the padded number of distinct shared combinations (default: the next power of two
        of the distinct count, at most the batch size)."""
        import jax

        key, shared_u, inv = self._key(traced, n_shared)
        if shared_u is None:
            return key, (jax.device_put(dict(traced), self.batch),), (self.batch,)
        args = (jax.device_put(dict(traced), self.batch), jax.device_put(shared_u, self.replicated),
                jax.device_put(inv, self.batch))
        return key, args, (self.batch, self.replicated, self.batch)

    def _key(self, traced: Mapping[str, np.ndarray], n_shared: int | None = None):
        """(cache key, the padded distinct shared combinations, each row's index into them) of a batch, on
        the host; (key, None, None) without a prepare step. The key holds the shape and dtype of every input:
        an array parameter's length may differ between calls of one static combination."""
        n = len(next(iter(traced.values()))) if traced else 1
        signature = tuple((k, np.shape(v)[1:], np.asarray(v).dtype.str) for k, v in sorted(traced.items()))
        if self.program.prepare is None:
            return ("plain", n, signature), None, None
        names = list(self.program.shared)
        shared_cols = np.stack([np.asarray(traced[k]) for k in names], axis=1)
        uniq, inv = np.unique(shared_cols, axis=0, return_inverse=True)
        n_u = min(next_pow2(len(uniq)), len(shared_cols)) if n_shared is None else int(n_shared)
        if n_u < len(uniq):
            raise ValueError(f"n_shared = {n_u}: the batch has {len(uniq)} distinct shared combinations")
        uniq = np.concatenate([uniq, np.repeat(uniq[-1:], n_u - len(uniq), axis=0)])
        shared_u = {k: uniq[:, j].astype(np.asarray(traced[k]).dtype) for j, k in enumerate(names)}
        return ("shared", n, n_u, signature), shared_u, inv.reshape(-1).astype(np.int32)

    def is_compiled(self, traced: Mapping[str, np.ndarray], n_shared: int | None = None) -> bool:
        """Whether a batch like `traced` runs on an executable compiled before (no trace, no compile)."""
        return self._key(traced, n_shared)[0] in self._compiled

    def _executable(self, traced: Mapping[str, np.ndarray], n_shared: int | None = None):
        """(compiled program, device arguments); compiles on the first use of a shape."""
        key, args, shardings = self._arguments(traced, n_shared)
        return self._compile(key, args, shardings), args

    def lowered(self, traced: Mapping[str, np.ndarray]):
        """The lowered (not compiled) program for a batch like `traced` (size a multiple of the device
        count): `.as_text()` is the StableHLO the engine compiles."""
        _, args, shardings = self._arguments(traced)
        return self._lower(args, shardings)

    def compile_split(self, traced: Mapping[str, np.ndarray]) -> tuple[float, float]:
        """Compile for a batch like `traced`, as compile() does; returns (seconds tracing and lowering to
        StableHLO, seconds in XLA's compiler): (0, 0) when compiled before."""
        t0, c0 = self.trace_s, self.compile_s
        self._executable(traced)
        trace = self.trace_s - t0
        return trace, self.compile_s - c0 - trace

    def compile(self, traced: Mapping[str, np.ndarray]) -> float:
        """Compile for a batch like `traced` (its size a multiple of the device count) without running it;
        returns the seconds spent."""
        c0 = self.compile_s
        self._executable(traced)
        return self.compile_s - c0

    def launch(self, traced: Mapping[str, np.ndarray], n_shared: int | None = None) -> Launched:
        """Start evaluating a batch as given (no padding; its size a multiple of the device count) and return
        at once: the device works on it while the host goes on (JAX's asynchronous dispatch). Compiling on
        the first use of a shape is not asynchronous."""
        c0 = self.compile_s
        compiled, args = self._executable(traced, n_shared)
        return Launched.start(lambda: compiled(*args), self.compile_s - c0)

    def run(self, traced: Mapping[str, np.ndarray], n_shared: int | None = None) -> tuple[Output, float, float]:
        """Evaluate a batch as given (no padding; its size a multiple of the device count): device outputs,
        compile seconds spent now, run seconds (ended by block_until_ready)."""
        job = self.launch(traced, n_shared)
        return job.wait(), job.compile_s, time.perf_counter() - job.started

    def chunk_size(self, n: int, min_rows: int = 1) -> int:
        """A power of two >= max(n, min_rows), rounded up to a multiple of the device count: the padded size
        that lets calls of varying sizes share a few executables."""
        d = len(self.devices)
        return -(-next_pow2(max(n, min_rows)) // d) * d

    def __call__(self, traced_batch: Mapping[str, Any], *, size: int | None = None,
                 n_shared: int | None = None) -> Output:
        """The batched Output of N rows (device arrays with leading axis N). The batch is padded by
        repeating its last row to `size` rows (default: N rounded up to a multiple of the device count;
        `chunk_size(N)` to bound recompiles over varying N) and the outputs are cut back to N.
        n_shared: as in `run` (`size` makes one executable serve any mix of shared values)."""
        import jax

        traced = {k: np.asarray(v) for k, v in traced_batch.items()}
        n = len(next(iter(traced.values()))) if traced else 1
        d = len(self.devices)
        size = -(-n // d) * d if size is None else int(size)
        if size < n or size % d:
            raise ValueError(f"size = {size}: must be at least the {n} rows and a multiple of the {d} devices")
        if size > n:
            traced = {k: np.concatenate([v, np.repeat(v[-1:], size - n, axis=0)]) for k, v in traced.items()}
        out, _, _ = self.run(traced, n_shared)
        return jax.tree.map(lambda a: a[:n], out) if size > n else out


def static_values(model, static: Mapping[str, Any]) -> dict:
    """The full static combination: `static` over the defaults, each value checked by its Param (ParamError);
    a name that is not a static parameter raises KeyError."""
    names = model.static_names
    unknown = sorted(set(static) - set(names))
    if unknown:
        raise KeyError(f"model {model.name!r}: not static parameters: {unknown}; its static parameters are "
                       f"{list(names)}")
    return {k: model.param(k).coerce(static.get(k, model.param(k).default)) for k in names}


def batched_program(model, static: Mapping[str, Any], *, devices=None) -> BatchedProgram:
    """Build the model's program for one static combination (missing names take their defaults) and
    wrap it: `batched_program(model, static)(stack_traced(model, rows))` evaluates the rows."""
    import jax

    program = model.build(static_values(model, static))
    return BatchedProgram(model, program, list(devices) if devices is not None else list(jax.local_devices()))


PROGRAMS_KEPT = 32  # shared_program keeps the most recently used programs (and their executables)


def shared_program(model, static: Mapping[str, Any], *, devices=None) -> BatchedProgram:
    """The process's BatchedProgram of one static combination (missing names take their defaults): one
    object per (model, static values, x64 setting, devices), so that runs and evaluate_rows calls of the same
    structure in one process (a study script calling sweep.run in a loop, a pytest process) trace and compile
    each shape once. A shape compiled before runs at once; its compile time is 0 s, as the run records.
    The PROGRAMS_KEPT most recently used are kept; forget_programs() drops them all."""
    import jax

    devs = tuple(devices) if devices is not None else tuple(jax.local_devices())
    values = static_values(model, static)
    return _cached(model, json.dumps(values, sort_keys=True), bool(jax.config.jax_enable_x64), devs)


@lru_cache(maxsize=PROGRAMS_KEPT)
def _cached(model, static_json: str, x64: bool, devices: tuple) -> BatchedProgram:
    return batched_program(model, json.loads(static_json), devices=devices)


def forget_programs() -> None:
    """Drop every program shared_program keeps: the next run of each structure traces and compiles again
    (from the persistent compilation cache where it holds the executable)."""
    _cached.cache_clear()


def evaluate_rows(model, rows, /, *, devices=None, check_table: bool = True, **fixed) -> Output:
    """Outputs of `rows` (a DataFrame or a sequence of dicts of parameter values, static ones included;
    `fixed` values apply to every row; missing parameters take their defaults) as host arrays in row
    order: metrics {name: array[N]} and traces {name: array[N, T]} in the model's declared order, status
    int32[N] (the model's codes).

    Every value is checked by its Param and (unless check_table=False, to exercise a program's own guards
    on rows the engine refuses) the table by `model.check`, as the engine does. Rows are grouped by their
    static values (the engine's buckets), one shared_program each; a group is padded to a power of
    two of at least 64 rows, and its shared step to the same size, so one executable serves each size."""
    import jax

    from .buckets import make_buckets

    records = rows.to_dict("records") if isinstance(rows, pd.DataFrame) else [dict(r) for r in rows]
    names = {p.name for p in model.params}
    table = []
    for i, r in enumerate(records):
        r = {**r, **fixed}
        unknown = sorted(set(r) - names)
        if unknown:
            raise KeyError(f"row {i}: {unknown} are not parameters of model {model.name!r}")
        table.append({p.name: p.coerce(r.get(p.name, p.default), f"row {i}") for p in model.params})
    n = len(table)
    if n == 0:
        raise ValueError("evaluate_rows: no rows")
    table = pd.DataFrame(table)
    if check_table:
        model.check(table)
    table.insert(0, "row", np.arange(n))
    order, parts = [], []
    for b in make_buckets(model, table):
        prog = shared_program(model, b.static, devices=devices)
        size = prog.chunk_size(len(b.rows), MIN_ROWS_PADDED)
        parts.append(jax.device_get(prog(stack_traced(model, table.iloc[b.rows]), size=size, n_shared=size)))
        order.append(b.rows)
    back = np.argsort(np.concatenate(order), kind="stable")

    def gather(get):
        arrays = [np.asarray(get(o)) for o in parts]
        if len({a.shape[1:] for a in arrays}) > 1:
            raise ValueError("evaluate_rows: outputs of different shapes across static combinations "
                             f"({sorted({a.shape[1:] for a in arrays})}); evaluate them separately")
        return np.concatenate(arrays)[back]

    def declared(names, got):   # the model's declared order first, then anything else it returned
        return [n for n in names if n in got] + sorted(set(got) - set(names))

    metrics = {k: gather(lambda o, k=k: o.metrics[k])
               for k in declared([m.name for m in model.metrics], parts[0].metrics)}
    traces = {k: gather(lambda o, k=k: o.traces[k])
              for k in declared([m.name for m in model.traces], parts[0].traces or {})}
    return Output(metrics=metrics, status=gather(lambda o: o.status), traces=traces)


def metrics_frame(out: Output) -> pd.DataFrame:
    """One row per configuration: the metrics of `out` (host arrays) and its status code."""
    frame = pd.DataFrame({k: np.asarray(v) for k, v in out.metrics.items()})
    frame["status"] = np.asarray(out.status)
    return frame
