"""Gradient search over the tuned parameters: the restarts run side by side (vmapped), every step is one
compiled call; a non-finite loss or gradient skips that restart's update (optax.apply_if_finite), and the
parameters are projected back into their bounds after every update (optax.projections.projection_box)."""
from __future__ import annotations

import sys
from typing import Callable, NamedTuple

import numpy as np
import pandas as pd

from ..batch import dtypes
from .objective import Objective
from .spec import TuneSpec


class Step(NamedTuple):
    """One optimiser step of every restart: the new state, and the loss, gradient norm and skip flag at the
    parameters the step started from."""

    u: object          # [restarts, P] parameters in optimisation space
    state: object      # the optimiser state, batched over restarts
    loss: object       # [restarts]
    grad_norm: object  # [restarts]
    skipped: object    # [restarts] bool: the loss or gradient was non-finite, the update was not applied


def make_optimizer(spec: TuneSpec):
    """The named optax optimizer, skipping updates whose gradient is non-finite. apply_if_finite applies
    them anyway after max_consecutive_errors skips in a row; steps + 1 (one more than the run calls the
    optimizer) means a restart that stays non-finite keeps its parameters for the whole run."""
    import optax

    inner = getattr(optax, spec.optimizer)(spec.learning_rate)
    return optax.apply_if_finite(inner, max_consecutive_errors=spec.steps + 1)


def make_step(obj: Objective, opt) -> Callable:
    """step(u, state) -> Step, jitted, for a batch of restarts."""
    import jax
    import jax.numpy as jnp
    import optax

    value_and_grad = jax.vmap(jax.value_and_grad(obj.loss))

    def update(g, state, u):
        updates, state = opt.update(g, state, u)
        return optax.projections.projection_box(optax.apply_updates(u, updates), obj.u_low, obj.u_high), state

    @jax.jit
    def step(u, state) -> Step:
        loss, g = value_and_grad(u)
        # a non-finite loss with a finite gradient must not move the parameters either
        g_checked = jnp.where(jnp.isfinite(loss)[:, None], g, jnp.nan)
        u_new, state = jax.vmap(update)(g_checked, state, u)
        return Step(u_new, state, loss, jnp.sqrt(jnp.sum(g**2, axis=1)), ~state.last_finite)

    return step


def initial_u(spec: TuneSpec, obj: Objective) -> np.ndarray:
    """[restarts, P]: restart 0 at init, the others uniform in u (log space where log) inside the bounds."""
    import jax.numpy as jnp

    u0 = np.asarray(obj.to_u(jnp.asarray(spec.init)))[None].repeat(spec.restarts, 0)
    if spec.restarts > 1:
        lo, hi = np.asarray(obj.u_low), np.asarray(obj.u_high)
        rng = np.random.default_rng(spec.seed)
        u0[1:] = lo + rng.random((spec.restarts - 1, len(spec.names))) * (hi - lo)
    return u0


def history_rows(k: int, p_now: np.ndarray, out: Step, names) -> list[dict]:
    loss, grad_norm, skipped = np.asarray(out.loss), np.asarray(out.grad_norm), np.asarray(out.skipped)
    return [{"step": k, "restart": r, **{n: float(p_now[r, i]) for i, n in enumerate(names)},
             "loss": float(loss[r]), "grad_norm": float(grad_norm[r]), "skipped": bool(skipped[r])}
            for r in range(len(loss))]


def optimise(spec: TuneSpec, obj: Objective, progress: bool) -> tuple[pd.DataFrame, float]:
    """Run `spec.steps` updates of every restart; the history has one row per restart and step 0..steps
    (the parameters at that step, and the loss and gradient there). Returns (history, compile seconds)."""
    import time

    import jax
    import jax.numpy as jnp
    from tqdm import tqdm

    opt = make_optimizer(spec)
    u = jnp.asarray(initial_u(spec, obj), dtypes()[0])
    state = jax.vmap(opt.init)(u)
    t_c = time.perf_counter()
    step = make_step(obj, opt).lower(u, state).compile()
    compile_s = time.perf_counter() - t_c
    rows = []
    with tqdm(range(spec.steps + 1), desc=f"tune {','.join(spec.names)}", unit="step", disable=not progress,
              file=sys.stderr) as bar:
        for k in bar:
            p_now = np.asarray(obj.to_p(u))
            out = step(u, state)
            u, state = out.u, out.state
            rows += history_rows(k, p_now, out, spec.names)
            finite = np.asarray(out.loss)[np.isfinite(np.asarray(out.loss))]
            bar.set_postfix_str(f"best loss {finite.min():.4g}" if finite.size else "non-finite loss")
    return pd.DataFrame(rows), compile_s
