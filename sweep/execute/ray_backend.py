"""`sweep run ... --backend ray [--address ...]`: chunks become Ray tasks (one GPU each where the cluster
has GPUs), each writing its parquet parts into the shared output directory; the driver keeps the
manifest. Resume is the local runner's: chunks whose metrics part exists are skipped. A task whose
worker dies is retried by Ray (max_retries), and the atomic part writes make a retry harmless."""
from __future__ import annotations

import json
import os
import sys

from . import signals
from ..api import RunContext, abort, chunk_info, finish, record_chunk, start, stop_message
from ..errors import InputError, Interrupted
from ..compute.buckets import chunk_name

_RUNNERS: dict = {}  # per worker process: (model, static, precision) -> BucketRunner


def _chunk_task(model_name: str, static: dict, precision: str, out: str, name: str, sub_table,
                chunk_size: int, trace_rows, identity: dict | None = None):
    from pathlib import Path

    import numpy as np

    from ..compute import devices as dev
    from ..store.folder import Store

    dev.configure(None, precision)
    from ..compute.runner import BucketRunner
    from ..compute.buckets import Bucket
    import jax
    from .. import registry

    key = (model_name, json.dumps(static, sort_keys=True), precision)
    runner = _RUNNERS.get(key)
    if runner is None:
        model = registry.get_model(model_name)
        bucket = Bucket(-1, static, np.arange(len(sub_table)), chunk_size)
        runner = _RUNNERS[key] = BucketRunner(model, bucket, list(jax.local_devices()))
    res = runner.run_chunk(sub_table, np.arange(len(sub_table)), chunk_size, trace_rows)
    store = Store(Path(out))
    store.manifest = identity or {}  # the folder's id and study version its parts are written with
    parts = store.write_parts(name, res.metrics, res.traces)
    return name, chunk_info(res), res.compile_s, res.run_s, len(sub_table), parts


def run_ray(study, out=None, *, overrides=None, address: str | None = None, resume: bool | None = None,
            force: bool = False, prune: bool = False, chunk: int | None = None, max_rows=None, progress: bool = True,
            figures: bool = True, report: bool = False, allow_changed_code: bool = False,
            num_cpus: int | None = None, max_retries: int = 3):
    """`sweep.run` with the chunks as Ray tasks: the same study forms (path, dict, Study), overrides,
    resume (resume=True: only resume), growing a study, --force and the report."""
    try:
        import ray
    except ImportError:
        raise InputError("backend = 'ray' needs Ray: pip install -e '.[ray]'") from None
    kwargs = {"max_rows": max_rows} if max_rows else {}
    ctx: RunContext = start(study, out, resume=resume, force=force, prune=prune, chunk=chunk, device="cpu",
                            overrides=overrides, allow_changed_code=allow_changed_code, **kwargs)
    try:
        _run_tasks(ray, ctx, address, progress, num_cpus, max_retries)
        signals.check()
        df = finish(ctx, figures, report)
        signals.check()
        signals.done()
        return df
    except KeyboardInterrupt as e:  # Ctrl-C / SIGTERM: the same one line as the local runner's
        signals.handling()
        stop = e if isinstance(e, signals.Stopped) else (signals.received() or signals.Stopped(2))
        if ctx.store.locked:
            ctx.store.save_manifest()
            abort(ctx, e)
        raise Interrupted(stop.exit_code, stop_message(stop, ctx, ctx.store.out)) from None
    except BaseException as e:
        if ctx.store.locked:
            abort(ctx, e)
        raise


def _run_tasks(ray, ctx: RunContext, address, progress: bool, num_cpus, max_retries: int) -> None:
    if not ray.is_initialized():
        env = {k: v for k, v in os.environ.items() if k.startswith(("SWEEP_", "XLA_", "JAX_"))}
        ray.init(address=address, num_cpus=num_cpus, runtime_env={"env_vars": env}, log_to_driver=False,
                 include_dashboard=False)
    gpus = ray.cluster_resources().get("GPU", 0)
    task = ray.remote(_chunk_task).options(num_gpus=1 if gpus else 0, num_cpus=1, max_retries=max_retries)
    model, out_dir = ctx.study.model, str(ctx.store.out)
    refs = []
    for b, c in ctx.pending():
        rows = b.chunk_rows(c)
        sub = ctx.table.iloc[rows].reset_index(drop=True)
        refs.append(task.remote(model.name, b.static, ctx.study.precision, out_dir, chunk_name(b.index, c), sub,
                                b.chunk_size, ctx.trace_rows,
                                {"folder_id": ctx.store.manifest.get("folder_id"),
                                 "study": {"sha256": ctx.store.manifest["study"].get("sha256")}}))
    from tqdm import tqdm

    with tqdm(total=len(ctx.table), initial=ctx.totals["rows_resumed"], unit="cfg", disable=not progress,
              file=sys.stderr, desc=f"ray ({int(gpus)} GPU)" if gpus else "ray (CPU)") as bar:
        while refs:
            ready, refs = ray.wait(refs, num_returns=1)
            name, info, compile_s, run_s, n, parts = ray.get(ready[0])
            record_chunk(ctx, name, info, compile_s, run_s, n, parts)
            bar.update(n)
    ctx.store.manifest["backend"] = {"name": "ray", "address": address, "gpus": gpus}
