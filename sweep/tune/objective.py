"""The differentiable loss of one configuration as a function of the tuned parameters."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import pandas as pd

from ..plan import make_buckets
from ..batch import dtypes, evaluate_one, stack_traced
from ..study import Study, quiet_import
from .spec import TuneSpec
from .target import TargetTrace, resample_target


def trace_loss(traces: dict, target: dict, mask, channels):
    """Mean squared error over the samples the target covers, averaged over channels (unit^2)."""
    import jax.numpy as jnp

    errs = [jnp.sum(mask * (traces[c] - target[c]) ** 2) / jnp.sum(mask) for c in channels]
    return sum(errs) / len(errs)


def settle_loss(y, t, p, high, weight, settle_to=None):
    """Smooth settling measure of the channel y(t): time-weighted mean squared deviation from the value it
    should settle to, sum(t·(y - y_end)^2) / sum(t), in unit^2 (y_end = settle_to if given, else the mean of
    the last 20 % of samples: an overdamped creep that has not arrived then looks settled, so give settle_to
    where the equilibrium is known, e.g. 0 deg pitch without wind); plus
    weight·sum((p / high)^2), a penalty growing toward each tuned parameter's upper bound, which keeps the
    optimiser from making the tether rigid (huge damping settles fastest but is unphysical)."""
    import jax.numpy as jnp

    n_end = max(1, y.shape[0] // 5)
    y_end = jnp.mean(y[-n_end:]) if settle_to is None else settle_to
    return jnp.sum(t * (y - y_end) ** 2) / jnp.sum(t) + weight * jnp.sum((p / high) ** 2)


@dataclass(frozen=True)
class Objective:
    """loss(u) -> scalar, u = log(p) where the parameter is tuned in log space, else p; forward(p) -> the
    traces at parameters p; target: the fitted target per channel (fit_trace) or None; u_low/u_high: the
    bounds in u."""

    loss: Callable
    to_p: Callable
    to_u: Callable
    forward: Callable
    target: dict | None
    u_low: object
    u_high: object
    sim: "Simulator | None" = None      # the configuration's simulator (the steady objective's designs)
    batch: dict | None = None           # steady: the sampled conditions {Key: array[n]} every loss uses


@dataclass(frozen=True)
class Simulator:
    """The model at the study's one configuration with the tuned parameters replaced."""

    program: object
    base: dict  # traced parameter name -> 0-d (or fixed-shape) array of the configuration
    elements: tuple[tuple[str, int | None], ...]  # per tuned number: (parameter, element index or None)

    def traced(self, p) -> dict:
        """The configuration's traced parameters with the tuned ones (ordered as the spec's names) set to p:
        a float parameter to its number, a vector parameter to the stack of its elements."""
        import jax.numpy as jnp

        out, vectors = dict(self.base), {}
        for i, (name, index) in enumerate(self.elements):
            if index is None:
                out[name] = p[i].astype(self.base[name].dtype)
            else:
                vectors.setdefault(name, []).append(p[i])
        for name, xs in vectors.items():
            out[name] = jnp.stack(xs).astype(self.base[name].dtype)
        return out

    def evaluate(self, traced: dict):
        """The model's Output for one full set of traced parameters (the one call into the model)."""
        return evaluate_one(self.program, traced)

    def __call__(self, p):
        return self.evaluate(self.traced(p))


def simulator(study: Study, spec: TuneSpec, table: pd.DataFrame) -> Simulator:
    import jax.numpy as jnp

    model = study.model
    program = quiet_import(model.build, dict(make_buckets(model, table)[0].static))
    base = {k: jnp.asarray(v[0]) for k, v in stack_traced(model, table.iloc[[0]]).items()}
    return Simulator(program, base, tuple(spec.element_of(i) for i in range(len(spec.names))))


def fit_target(spec: TuneSpec, sim: Simulator, run_traces: Callable, forward: Callable, time: str | None,
               target_df: pd.DataFrame | None) -> TargetTrace:
    """The target on the simulated samples: simulated at the target's parameter values, or the file's."""
    import jax.numpy as jnp

    if target_df is None:
        values = {k: jnp.asarray(v, sim.base[k].dtype) for k, v in spec.target.items()}
        traces = run_traces({**sim.base, **values})
        target = {c: jnp.asarray(traces[c]) for c in spec.channels}
        return TargetTrace(target, jnp.ones_like(target[spec.channels[0]]))
    t_model = np.asarray(forward(jnp.asarray(spec.init))[time])
    return resample_target(target_df, t_model, spec.channels, time, spec.target, dtypes()[0])


def make_objective(study: Study, spec: TuneSpec, table: pd.DataFrame, target_df: pd.DataFrame | None) -> Objective:
    """The loss of the study's one configuration (`table`'s first row) over the tuned parameters; target_df
    is the loaded target file (fit_trace with a file) or None."""
    import jax
    import jax.numpy as jnp

    sim, time = simulator(study, spec, table), study.model.time_trace
    is_log, high = jnp.asarray(spec.log), jnp.asarray(spec.high)
    to_u = lambda p: jnp.where(is_log, jnp.log(p), p)  # noqa: E731
    to_p = lambda u: jnp.where(is_log, jnp.exp(u), u)  # noqa: E731
    run_traces = jax.jit(lambda traced: sim.evaluate(traced).traces)
    forward = lambda p: run_traces(sim.traced(p))  # noqa: E731
    target = None
    if spec.objective == "fit_trace":
        target, mask = fit_target(spec, sim, run_traces, forward, time, target_df)

        def loss(u):
            return trace_loss(sim(to_p(u)).traces, target, mask, spec.channels)
    elif spec.objective == "steady":
        from .steady import batch_loss

        batch = spec.extra.batch.draw()

        def loss(u):
            return batch_loss(lambda tr: sim.evaluate(tr).traces, sim.traced(to_p(u)), batch, spec.extra,
                              spec.channels, time)
        return Objective(loss, to_p, to_u, forward, None, to_u(jnp.asarray(spec.low)), to_u(high), sim, batch)
    else:
        def loss(u):
            p = to_p(u)
            traces = sim(p).traces
            return settle_loss(traces[spec.channels[0]], traces[time], p, high, spec.penalty_weight,
                               spec.settle_to)
    return Objective(loss, to_p, to_u, forward, target, to_u(jnp.asarray(spec.low)), to_u(high), sim)
