"""One traced call of a jitted function: a Perfetto trace, summarised by bench/profile_summary.py (kernels per
call, device busy fraction, the costliest kernels).

    trace = profile_call(fn, "OUTDIR/profile_name")   # fn() returns JAX arrays; compiled and warm already
"""
from __future__ import annotations

import glob
import os

import jax


def profile_call(fn, folder: str) -> str | None:
    """Run fn() once under jax.profiler.trace into `folder`; return the Perfetto trace's path (None if absent)."""
    os.makedirs(folder, exist_ok=True)
    jax.block_until_ready(fn())
    with jax.profiler.trace(folder, create_perfetto_trace=True):
        jax.block_until_ready(fn())
    found = glob.glob(os.path.join(folder, "**", "perfetto_trace.json.gz"), recursive=True)
    return found[0] if found else None

