"""The differentiable loss of one configuration as a function of the tuned parameters.

Every number the loss reads (the configuration's traced parameters, the bounds, the objective's weights and
target) is an argument of the compiled program (`StepInputs`), never a constant baked into it: the program
depends on the structure alone (the model's static parameters, the tuned names, the number of restarts), so
a tune with another target, start, bound, weight, learning rate or number of steps reuses it (and the
persistent compile cache)."""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable, NamedTuple

import numpy as np
import pandas as pd

from ..compute.batch import dtypes, evaluate_one, stack_traced
from ..compute.buckets import make_buckets
from ..input.study import Study, quiet_import
from .objectives import OBJECTIVES, LossContext, ObjectiveKind
from .spec import TuneSpec


class StepInputs(NamedTuple):
    """The numbers of the tune program (a pytree of arrays, passed as arguments)."""

    base: dict    # traced parameter name -> value of the configuration; the tuned ones are replaced by p
    data: dict    # the objective's numbers (objectives.py); fit_trace: "target" {channel: [T]}, "mask" [T]
    u_low: object   # [P] bounds in optimisation space
    u_high: object  # [P]


@dataclass(frozen=True)
class Simulator:
    """The model at the study's one configuration (its structure compiled in, its numbers given)."""

    program: object
    elements: tuple[tuple[str, int | None], ...]  # per tuned number: (parameter, element index or None)

    def traced(self, base: dict, p) -> dict:
        """base with the tuned numbers (ordered as the spec's names) set to p: a float parameter to its
        number, a vector parameter to the stack of its elements."""
        import jax.numpy as jnp

        out, vectors = dict(base), {}
        for i, (name, index) in enumerate(self.elements):
            if index is None:
                out[name] = p[i].astype(base[name].dtype)
            else:
                vectors.setdefault(name, []).append(p[i])
        for name, xs in vectors.items():
            out[name] = jnp.stack(xs).astype(base[name].dtype)
        return out

    def evaluate(self, traced: dict):
        """The model's Output for one full set of traced parameters (the one call into the model)."""
        return evaluate_one(self.program, traced)


@dataclass(frozen=True)
class Objective:
    """value(u, inputs) -> (loss, traces): the loss at u = log(p) where the parameter is tuned in log space
    (else p), and the traces it was computed from (the objective's channels and the time channel);
    inputs: the StepInputs of this tune."""

    value: Callable
    to_p: Callable
    to_u: Callable
    inputs: StepInputs
    kind: ObjectiveKind
    channels: tuple[str, ...]  # the traces `value` returns
    sim: Simulator | None = None   # the configuration's simulator (the steady objective's designs)

    def loss(self, u, inputs: StepInputs | None = None):
        return self.value(u, self.inputs if inputs is None else inputs)[0]

    def with_data(self, **arrays) -> "Objective":
        """The objective with entries of inputs.data added or replaced (e.g. the target once made)."""
        return replace(self, inputs=self.inputs._replace(data={**self.inputs.data, **arrays}))


def simulator(study: Study, spec: TuneSpec, table: pd.DataFrame) -> tuple[Simulator, dict]:
    """(the simulator, the configuration's traced parameters as 0-d / fixed-shape arrays)."""
    import jax.numpy as jnp

    model = study.model
    program = quiet_import(model.build, dict(make_buckets(model, table)[0].static))
    base = {k: jnp.asarray(v[0]) for k, v in stack_traced(model, table.iloc[[0]]).items()}
    steady = spec.extra if spec.objective == "steady" else None
    if steady is not None and (steady.baselines or steady.alone) and hasattr(model, "tune_base"):
        # the model's baselines may need other shapes of its values (the tether's shapers: a schedule of
        # three rows): the program is compiled with them, so a design tuned alone from one runs in it
        base = {k: jnp.asarray(v) for k, v in model.tune_base(base).items()}
    return Simulator(program, tuple(spec.element_of(i) for i in range(len(spec.names)))), base


def make_objective(study: Study, spec: TuneSpec, table: pd.DataFrame) -> Objective:
    """The loss of the study's one configuration (`table`'s first row) over the tuned parameters. For an
    objective with a target (fit_trace), inputs.data holds zeros of the target's shape until the target is
    made (target.make_target)."""
    import jax
    import jax.numpy as jnp

    kind = OBJECTIVES[spec.objective]
    time = study.model.time_trace
    sim, base = simulator(study, spec, table)
    ctx = LossContext(spec.channels, time)
    channels = tuple(dict.fromkeys([*spec.channels, *([time] if time else [])]))
    is_log = np.asarray(spec.log)
    fdt = dtypes()[0]
    if spec.scale is None:
        to_u = lambda p: jnp.where(is_log, jnp.log(p), p)  # noqa: E731
        to_p = lambda u: jnp.where(is_log, jnp.exp(u), u)  # noqa: E731
    else:  # a linear parameter with a scale is optimised as p / scale
        scale = np.asarray(spec.scale, float)
        to_u = lambda p: jnp.where(is_log, jnp.log(p), p / scale.astype(p.dtype))  # noqa: E731
        to_p = lambda u: jnp.where(is_log, jnp.exp(u), u * scale.astype(u.dtype))  # noqa: E731

    def value(u, inputs: StepInputs):
        p = to_p(u)
        traced = sim.traced(inputs.base, p)
        traces = kind.simulate(evaluate, traced, inputs.data) if kind.simulate else evaluate(traced)
        picked = {c: traces[c] for c in channels}
        return kind.loss(ctx, picked, p, inputs.data), (kind.shown(picked) if kind.shown else picked)

    def evaluate(traced):
        return sim.evaluate(traced).traces

    data = jax.tree_util.tree_map(lambda v: jnp.asarray(v, fdt), kind.data(spec))
    if kind.uses_target:
        shapes = jax.eval_shape(lambda b: sim.evaluate(b).traces, base)
        n = shapes[spec.channels[0]].shape
        data.update(target={c: jnp.zeros(shapes[c].shape, fdt) for c in spec.channels}, mask=jnp.zeros(n, fdt))
    u_low, u_high = (to_u(jnp.asarray(b, fdt)) for b in (spec.low, spec.high))
    return Objective(value, to_p, to_u, StepInputs(base, data, u_low, u_high), kind, channels, sim)
