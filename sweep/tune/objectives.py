"""The registry of tune objectives: each is a named, differentiable loss over the traces of one configuration.

An objective declares the [tune] keys it reads beyond the common ones, whether it needs the model's time
channel and whether it compares with a target trace (then the target is made before the search: simulated
at given parameter values or read from a file, sweep/tune/target.py), and two functions:

    data(spec) -> {name: array}             the numbers of the loss (bounds, weights, target), passed to the
                                            compiled program as arguments, so that a changed number reuses
                                            the program (and the persistent compile cache)
    loss(ctx, traces, p, data) -> scalar    the loss; ctx names the channels and the time channel (static)

Optionally an objective parses its own keys (`parse`), simulates more than the one configuration (`simulate`:
the steady objective runs a batch of conditions, its values in data["batch"]) and picks the traces shown
(`shown`).

A new objective is one `register(ObjectiveKind(...))` here (steady.py registers "steady" itself); spec.py
accepts its name and keys from then on.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple


class LossContext(NamedTuple):
    """The static names a loss reads its traces by."""

    channels: tuple[str, ...]  # the fitted (fit_trace) or settled (settle: the first) trace channels
    time: str | None           # the model's time channel


@dataclass(frozen=True)
class ObjectiveKind:
    name: str
    loss: Callable                      # loss(ctx, traces, p, data) -> scalar
    data: Callable                      # data(spec) -> {name: array or float}
    keys: frozenset = frozenset()       # its own [tune] keys
    needs_time: bool = False            # it weights or aligns by the model's time channel
    uses_target: bool = False           # it compares with data["target"] / data["mask"] (made before the search)
    doc: str = ""
    # parse(study, raw, src) -> the objective's validated keys (TuneSpec.extra), or None for none
    parse: Callable | None = None
    # simulate(evaluate, traced, data) -> the traces the loss reads; evaluate(traced) -> one configuration's
    # traces. None: evaluate(traced). The steady objective vmaps evaluate over its batch (data["batch"]).
    simulate: Callable | None = None
    # shown(traces) -> one configuration's traces (the program's traces output: traces.parquet, fit.png);
    # None: the traces themselves
    shown: Callable | None = None


OBJECTIVES: dict[str, ObjectiveKind] = {}


def register(kind: ObjectiveKind) -> ObjectiveKind:
    OBJECTIVES[kind.name] = kind
    return kind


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


def _fit_trace_loss(ctx: LossContext, traces, p, data):
    return trace_loss(traces, data["target"], data["mask"], ctx.channels)


def _settle_loss(ctx: LossContext, traces, p, data):
    import jax.numpy as jnp

    y, t = traces[ctx.channels[0]], traces[ctx.time]
    n_end = max(1, y.shape[0] // 5)
    # settle_to is a program argument: NaN stands for "not given" (the final mean is the reference)
    y_end = jnp.where(jnp.isnan(data["settle_to"]), jnp.mean(y[-n_end:]), data["settle_to"])
    return settle_loss(y, t, p, data["high"], data["penalty_weight"], y_end)


def _fit_trace_data(spec) -> dict:
    return {}  # the target and its mask are added once made (objective.with_target)


def _settle_data(spec) -> dict:
    import numpy as np

    return {"high": np.asarray(spec.high, float), "penalty_weight": float(spec.penalty_weight),
            "settle_to": float("nan") if spec.settle_to is None else float(spec.settle_to)}


register(ObjectiveKind(
    "fit_trace", _fit_trace_loss, _fit_trace_data, keys=frozenset({"target"}), uses_target=True,
    doc="mean squared error of the channels against a target trace (unit^2)"))
register(ObjectiveKind(
    "settle", _settle_loss, _settle_data, keys=frozenset({"penalty_weight", "settle_to"}), needs_time=True,
    doc="time-weighted mean squared deviation of the first channel from settle_to (unit^2), plus "
        "penalty_weight·sum((p / high)^2)"))

from . import steady  # noqa: E402,F401  registers "steady" (after register and ObjectiveKind exist)
