"""Gradient search over the tuned parameters: the restarts run side by side (vmapped), every step is one call
of one compiled program (loss, gradient, traces and the optax update together); a non-finite loss or
gradient skips that restart's update (optax.apply_if_finite), and the parameters are projected back into
their bounds after every update (optax.projections.projection_box).

The program is the only one a tune compiles: the target trace and the traces of the figures come out of
it too (its `traces` output), so no separate forward program is compiled."""
from __future__ import annotations

import time
from typing import Callable, NamedTuple

import numpy as np
import pandas as pd

from ..execute import signals
from ..compute.batch import dtypes
from .objective import Objective, StepInputs
from .progress import LossBar
from .spec import TuneSpec

# apply_if_finite applies an update after this many non-finite ones in a row; more than any run's steps, so
# a restart that stays non-finite keeps its parameters for the whole run. A constant, not the run's steps:
# the steps are then no part of the compiled program.
MAX_SKIPS = 2**30


class Step(NamedTuple):
    """One optimiser step of every restart: the new state, and the loss, gradient norm, skip flag and traces
    at the parameters the step started from."""

    u: object          # [restarts, P] parameters in optimisation space
    state: object      # the optimiser state, batched over restarts
    loss: object       # [restarts]
    grad: object       # [restarts, P] gradient of the loss in optimisation space
    grad_norm: object  # [restarts]
    skipped: object    # [restarts] bool: the loss or gradient was non-finite, the update was not applied
    traces: dict       # channel -> [restarts, samples]: the objective's channels and the time channel


def make_optimizer(spec: TuneSpec):
    """The named optax optimizer with its learning rate in the optimiser state (optax.inject_hyperparams:
    a number of the program, not a constant; the host sets it before every step, `learning_rate_at`),
    after a clip of the gradient's global norm to clip_norm (a number of the state too), skipping updates
    whose gradient is non-finite."""
    import optax

    factory = getattr(optax, spec.optimizer)

    def clipped(learning_rate, clip_norm):
        return optax.chain(optax.clip_by_global_norm(clip_norm), factory(learning_rate))

    # no clip_norm: the bound is inf, which passes every finite gradient unchanged (one program either way)
    clip = float("inf") if spec.clip_norm is None else spec.clip_norm
    inner = optax.inject_hyperparams(clipped)(learning_rate=spec.learning_rate, clip_norm=clip)
    return optax.apply_if_finite(inner, max_consecutive_errors=MAX_SKIPS)


def learning_rate_at(spec: TuneSpec, k: int, steps: int | None = None, base: float | None = None) -> float:
    """The learning rate of update k (0 .. steps - 1) under spec.lr_schedule: constant; cosine from base to
    lr_final_fraction base, cos(pi k / (steps - 1)) (the last update at the final rate); exponential, base
    lr_final_fraction^(k / (steps - 1))."""
    import math

    steps = spec.steps if steps is None else steps
    base = spec.learning_rate if base is None else base
    x = min(k / max(steps - 1, 1), 1.0)
    f = spec.lr_final_fraction
    if spec.lr_schedule == "cosine":
        return base * (f + (1.0 - f) * 0.5 * (1.0 + math.cos(math.pi * x)))
    if spec.lr_schedule == "exponential":
        return base * f ** x
    return base


def with_learning_rate(state, lr: float):
    """The batched optimiser state with its learning rate set to lr (apply_if_finite > inject_hyperparams)."""
    import jax.numpy as jnp

    inner = state.inner_state
    old = inner.hyperparams["learning_rate"]
    hyper = {**inner.hyperparams, "learning_rate": jnp.full_like(old, lr)}
    return state._replace(inner_state=inner._replace(hyperparams=hyper))


def forward_value_and_grad(value: Callable) -> Callable:
    """value_and_grad(value, has_aux=True) in forward mode: one jax.jvp per tuned number (vmapped over the
    basis vectors; the primal is computed once). No linearisation, residuals or transpose of the rollout's
    scans: a smaller program to trace and compile than reverse mode, and for a few tuned numbers no more work
    per gradient (bench/NOTES.md, "Tune compile time")."""
    import jax
    import jax.numpy as jnp

    def value_and_grad(u, inputs):
        f = lambda u: value(u, inputs)  # noqa: E731
        basis = jnp.eye(u.shape[0], dtype=u.dtype)
        if u.shape[0] == 1:
            loss, dloss, aux = jax.jvp(f, (u,), (basis[0],), has_aux=True)
            return (loss, aux), dloss[None]
        loss, dloss, aux = jax.vmap(lambda t: jax.jvp(f, (u,), (t,), has_aux=True),
                                    out_axes=(None, 0, None))(basis)
        return (loss, aux), dloss

    return value_and_grad


def make_step(obj: Objective, opt, gradient: str = "reverse") -> Callable:
    """step(u, state, inputs) -> Step, jitted, for a batch of restarts (u: [restarts, P]); gradient: "reverse"
    (jax.value_and_grad) or "forward" (forward_value_and_grad)."""
    import jax
    import jax.numpy as jnp
    import optax

    one = (forward_value_and_grad(obj.value) if gradient == "forward"
           else jax.value_and_grad(obj.value, has_aux=True))
    value_and_grad = jax.vmap(one, in_axes=(0, None))

    def update(g, state, u, u_low, u_high):
        g = jnp.where(u_low == u_high, 0.0, g)       # a number held fixed (low = high) has no say in a clip
        updates, state = opt.update(g, state, u)
        return optax.projections.projection_box(optax.apply_updates(u, updates), u_low, u_high), state

    @jax.jit
    def step(u, state, inputs: StepInputs) -> Step:
        (loss, traces), g = value_and_grad(u, inputs)
        # a non-finite loss with a finite gradient must not move the parameters either
        g_checked = jnp.where(jnp.isfinite(loss)[:, None], g, jnp.nan)
        u_new, state = jax.vmap(update, in_axes=(0, 0, 0, None, None))(g_checked, state, u, inputs.u_low,
                                                                        inputs.u_high)
        return Step(u_new, state, loss, g, jnp.sqrt(jnp.sum(g**2, axis=1)), ~state.last_finite, traces)

    return step


class Search:
    """The compiled step of one tune (compiled once, by `compile`), and what it is called with."""

    def __init__(self, spec: TuneSpec, obj: Objective):
        import jax
        import jax.numpy as jnp

        self.spec, self.obj = spec, obj
        self.opt = make_optimizer(spec)
        self.u0 = jnp.asarray(initial_u(spec, obj), dtypes()[0])
        self.state0 = jax.vmap(self.opt.init)(self.u0)
        self.gradient = spec.gradient_mode()
        self.step = make_step(obj, self.opt, self.gradient)
        self.trace_s = self.compile_s = 0.0

    def compile(self, compile_log: Callable | None = None) -> None:
        """Trace and compile the step (the times are kept in trace_s and compile_s); compile_log wraps the
        XLA compile (run.py: it keeps XLA's own messages off the terminal)."""
        import contextlib

        t0 = time.perf_counter()
        lowered = self.step.lower(self.u0, self.state0, self.obj.inputs)
        t1 = time.perf_counter()
        with compile_log() if compile_log else contextlib.nullcontext():
            # a thread of its own: a signal stops the wait at once, the compile is left behind
            self.step = signals.in_thread(lowered.compile, "compile")
        self.trace_s, self.compile_s = t1 - t0, time.perf_counter() - t1

    def call(self, u, state, inputs: StepInputs) -> Step:
        """One step, computed and waited for in a thread of its own (a signal stops the wait at once: a
        call into the compiled program cannot be cut short)."""
        return self.advance(u, state, inputs)[1]

    def advance(self, u, state, inputs: StepInputs, lr: float | None = None) -> tuple[np.ndarray, Step]:
        """(the parameters at u in model units, the step from u with the learning rate set to lr), all of it
        in a thread of its own: the small programs of the host's side (its first calls compile them) as well
        as the step, so that a signal meets the main thread waiting, never inside XLA."""
        import jax

        step, to_p = self.step, self.obj.to_p

        def work():
            p_now = np.asarray(to_p(u))
            st = state if lr is None else with_learning_rate(state, lr)
            return p_now, jax.block_until_ready(step(u, st, inputs))

        return signals.in_thread(work, "tune step")

    def at(self, u_rows, inputs: StepInputs | None = None) -> Step:
        """One call of the step at u_rows ([restarts, P], or [1, P] broadcast to every restart) from the
        initial optimiser state: the loss, gradient and traces there (the update is for the caller to drop)."""
        import jax.numpy as jnp

        u = jnp.broadcast_to(jnp.asarray(u_rows, self.u0.dtype), self.u0.shape)
        return self.call(u, self.state0, self.obj.inputs if inputs is None else inputs)

    def traces_at(self, u_rows, inputs: StepInputs | None = None) -> dict:
        """The traces (host arrays [restarts, samples]) at u_rows under `inputs` (see `at`)."""
        return {c: np.asarray(v) for c, v in self.at(u_rows, inputs).traces.items()}


def initial_u(spec: TuneSpec, obj: Objective) -> np.ndarray:
    """[restarts, P]: restart 0 at init, the others uniform in u (log space where log) inside the bounds."""
    import jax.numpy as jnp

    u0 = np.asarray(obj.to_u(jnp.asarray(spec.init))).astype(float)[None].repeat(spec.restarts, 0)
    if spec.restarts > 1:
        lo, hi = np.asarray(obj.inputs.u_low, float), np.asarray(obj.inputs.u_high, float)
        rng = np.random.default_rng(spec.seed)
        u0[1:] = lo + rng.random((spec.restarts - 1, len(spec.names))) * (hi - lo)
    return u0


def history_rows(k: int, p_now: np.ndarray, out: Step, names) -> list[dict]:
    loss, grad_norm, skipped = np.asarray(out.loss), np.asarray(out.grad_norm), np.asarray(out.skipped)
    return [{"step": k, "restart": r, **{n: float(p_now[r, i]) for i, n in enumerate(names)},
             "loss": float(loss[r]), "grad_norm": float(grad_norm[r]), "skipped": bool(skipped[r])}
            for r in range(len(loss))]


class Result(NamedTuple):
    """What the search found: the history (one row per restart and step 0..steps: the parameters at that
    step, and the loss and gradient there), the traces at the start (restart 0, step 0) and at the best
    finite loss (None if there was none), and the run time of the steps (s)."""

    history: pd.DataFrame
    initial: dict
    best: dict | None
    run_s: float


def optimise(search: Search, bar: LossBar) -> Result:
    """Run `spec.steps` updates of every restart with the compiled step. A KeyboardInterrupt leaves the
    steps done so far in `search.partial` (a Result) before it goes on."""
    spec, obj = search.spec, search.obj
    u, state = search.u0, search.state0
    rows, initial, best, best_loss = [], None, None, np.inf
    t0 = time.perf_counter()
    try:
        for k in range(spec.steps + 1):
            p_now, out = search.advance(u, state, obj.inputs, learning_rate_at(spec, k))
            loss = np.asarray(out.loss)
            u, state = out.u, out.state
            rows += history_rows(k, p_now, out, spec.names)
            if k == 0:
                initial = {c: np.asarray(v[0]) for c, v in out.traces.items()}
            finite = np.where(np.isfinite(loss), loss, np.inf)
            r = int(np.argmin(finite))
            if finite[r] < best_loss:
                best_loss, best = finite[r], {c: np.asarray(v[r]) for c, v in out.traces.items()}
            bar.update(loss)
            signals.check()  # a signal a callback swallowed stops the search here
    except KeyboardInterrupt:
        search.partial = Result(pd.DataFrame(rows), initial, best, time.perf_counter() - t0)
        raise
    return Result(pd.DataFrame(rows), initial, best, time.perf_counter() - t0)
