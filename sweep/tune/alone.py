"""Designs tuned over some of the tuned parameters alone ([tune.alone.<label>], steady objective), by the
tune's own compiled program: the start design's traced values are the program's `base`, and every tuned
number outside the subset is held at the start's value by bounds low = high in optimisation space (the
projection after each update keeps it there, and its gradient is zeroed before the update). No second
program is compiled; each step costs what a step of the tune costs.

E.g. the tether's ZVD shaper with the swing-damping gains tuned alone: the feedback's contribution beside
the shaper, against the joint design of the profile and the gains."""
from __future__ import annotations

from typing import Mapping, NamedTuple

import numpy as np
import pandas as pd

from .optimise import Search, learning_rate_at
from .spec import TuneSpec
from .steady import Alone


class AloneResult(NamedTuple):
    best: np.ndarray        # [P] the tuned numbers (the spec's order) at the best loss
    history: pd.DataFrame   # step, loss, grad_norm, the subset's numbers


def numbers_of(spec: TuneSpec, design: Mapping[str, np.ndarray]) -> np.ndarray:
    """[P] the tuned numbers (the spec's order) of a design's traced values."""
    out = []
    for i in range(len(spec.names)):
        param, index = spec.element_of(i)
        v = np.asarray(design[param], float)
        out.append(float(v if index is None else v[index]))
    return np.array(out)


def tune_alone(search: Search, spec: TuneSpec, alone: Alone, start: Mapping[str, np.ndarray]) -> AloneResult:
    """Tune the numbers of the parameters alone.params from the design `start` (traced values), the others
    held at start's values; restart 0 of the program's batch of restarts is reported."""
    import jax.numpy as jnp

    obj = search.obj
    inputs0 = obj.inputs
    p0 = numbers_of(spec, start)
    free = np.array([spec.element_of(i)[0] in alone.params for i in range(len(spec.names))])
    u0 = np.asarray(obj.to_u(jnp.asarray(p0, inputs0.u_low.dtype)), float)
    u_low = np.where(free, np.asarray(inputs0.u_low, float), u0)
    u_high = np.where(free, np.asarray(inputs0.u_high, float), u0)
    u0 = np.clip(u0, u_low, u_high)
    tuned_params = {spec.element_of(i)[0] for i in range(len(spec.names))}   # replaced by p in the program
    base = {k: (v if k in tuned_params else jnp.asarray(start[k], v.dtype)) for k, v in inputs0.base.items()}
    wrong = [k for k, v in base.items() if v.shape != inputs0.base[k].shape]
    if wrong:
        raise ValueError(f"[tune.alone.{alone.label}]: the start design {alone.start!r} has other shapes of "
                         f"{wrong} than the tune's program (the model's tune_base pads them)")
    inputs = inputs0._replace(base=base, u_low=jnp.asarray(u_low, inputs0.u_low.dtype),
                              u_high=jnp.asarray(u_high, inputs0.u_high.dtype))
    steps = alone.steps or spec.steps
    lr = alone.learning_rate or spec.learning_rate
    u = jnp.broadcast_to(jnp.asarray(u0, search.u0.dtype), search.u0.shape)
    state = search.state0
    rows, best, best_loss = [], p0, np.inf
    names = [n for i, n in enumerate(spec.names) if free[i]]
    for k in range(steps + 1):
        p_now, out = search.advance(u, state, inputs, learning_rate_at(spec, k, steps, lr))
        p_now = p_now[0]
        loss = float(np.asarray(out.loss)[0])
        rows.append({"step": k, "loss": loss, "grad_norm": float(np.asarray(out.grad_norm)[0]),
                     **{n: float(p_now[i]) for i, n in zip(np.flatnonzero(free), names)}})
        if np.isfinite(loss) and loss < best_loss:
            best_loss, best = loss, p_now
        u, state = out.u, out.state
    return AloneResult(np.asarray(best, float), pd.DataFrame(rows))
