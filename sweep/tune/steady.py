"""The "steady" objective: keep trace channels (the tether's antenna pitch and roll) at their steady values
after a manoeuvre, robust over a batch of conditions sampled inside the objective.

    [tune]
    objective = "steady"
    channels = ["pitch_deg", "roll_deg"]
    steady_after_s = 6.0        # the manoeuvre's end: deviations count from here on
    overshoot_weight = 1.0      # weight of the largest squared deviation after steady_after_s
    robust = "mean"             # "mean" or "worst" (the largest) loss over the batch
    baselines = ["step", "zvd"] # designs of the model's own (Model.tune_baselines) evaluated beside the result
    [tune.batch]                # the conditions, drawn once per run (Sobol, seed) and shared by every step
    n = 16
    seed = 0
    [tune.batch.ranges]         # traced parameters, or one element of an array parameter: name[i][j]
    wind_speed = [-7.0, -3.0]
    gust_amplitude_m_per_s = [-2.0, 0.0]   # the tether's 1-cosine gust: its peak and onset per condition
    gust_onset_s = [0.5, 3.0]
    "schedule[0][2]" = [-1.0, 0.0]

Per condition c and channel y, with y_ss the mean of y over its last 20 % of samples and A the samples
at t >= steady_after_s:

    loss_c = sum_y [ mean_A (y - y_ss)^2 + overshoot_weight max_A (y - y_ss)^2 ]     (unit^2)

and the loss is the mean (robust = "mean") or the largest (robust = "worst") loss_c over the batch. The
manoeuvre time and the final speed are the model's to hold by construction (the tether's speed profile ends
at profile_duration_s at flight_speed); `steady_after_s` says where the objective starts looking.

The objective is registered in sweep/tune/objectives.py (`_register` below) and runs in the tune's one
compiled program: the batch's values, steady_after_s, overshoot_weight and the reduction are numbers of
it (its data), the batch simulated by a vmap inside it. Its traces output (traces.parquet, fit.png) is the
batch's first condition.

Reported per design and condition (`design_table`): the residual swing (RMS of y - y_ss over A, the first
channel), the overshoot (largest |y - y_ss| over A) and the settling time (the first sample from which
|y - y_ss| stays within SETTLE_BAND, from t = 0; NaN where the last sample is outside). A model offers its
baseline designs (`tune_baseline_names`, `tune_baselines`) and may name the traces of a design's command and
of the condition it meets (`tune_command_trace`, `tune_condition_trace`: the tether's reference speed and
wind), stored and drawn beside the channels (sweep/tune/designs.py; the report: sweep/tune/report_designs.py).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from ..errors import InputError
from ..input.study import Study, check_keys

STEADY_KEYS = {"steady_after_s", "overshoot_weight", "robust", "batch", "baselines"}
BATCH_KEYS = {"n", "seed", "ranges"}
ROBUST = ("mean", "worst")
SETTLE_BAND = 0.5      # settling band of the design table, in the first channel's unit (deg for the tether)
TAIL = 0.2             # y_ss: the mean over this last fraction of the samples
ELEMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])+)?$")


@dataclass(frozen=True, order=True)   # ordered: JAX sorts the keys of a dict it flattens
class Key:
    """What a batch range sets: a traced parameter, or one element (`index`) of an array parameter."""
    param: str
    index: tuple[int, ...] = ()

    def __str__(self) -> str:
        return self.param + "".join(f"[{i}]" for i in self.index)


@dataclass(frozen=True)
class Batch:
    n: int
    seed: int
    ranges: Mapping[Key, tuple[float, float]]

    def draw(self, seed: int | None = None) -> dict[Key, np.ndarray]:
        """n conditions in the ranges: a scrambled Sobol sequence of the seed (the batch's own by default)."""
        from ..input.space import unit_sample

        keys = list(self.ranges)
        u = unit_sample("sobol", self.n, len(keys), self.seed if seed is None else seed)
        return {k: lo + u[:, j] * (hi - lo) for j, (k, (lo, hi)) in enumerate(self.ranges.items())}


@dataclass(frozen=True)
class SteadySpec:
    after_s: float
    overshoot_weight: float
    robust: str
    batch: Batch
    baselines: tuple[str, ...]


def _number(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise InputError(f"{where} = {v!r} must be a number")
    return float(v)


def parse_key(study: Study, text: str, where: str) -> Key:
    """A batch range's name: a traced float parameter, or name[i]... an element inside an array parameter's
    value in the study (its [fixed] value or default)."""
    m = ELEMENT.match(text) if isinstance(text, str) else None
    names = [p.name for p in study.model.params]
    if m is None or m.group(1) not in names:
        raise InputError(f"{where}: {text!r} must be a traced parameter of model {study.model.name!r} or an "
                         f"element of one, e.g. schedule[0][2]")
    p, index = study.model.param(m.group(1)), tuple(int(i) for i in re.findall(r"\d+", m.group(2) or ""))
    if p.static:
        raise InputError(f"{where}: {p.name} is a static (structural) parameter; the batch varies traced ones")
    if p.kind == "array":
        value = np.asarray(study.fixed.get(p.name, p.default), dtype=float)
        if len(index) != value.ndim or any(i >= n for i, n in zip(index, value.shape)):
            raise InputError(f"{where}: {text!r}: {p.name} has shape {value.shape} in this study; name one "
                             f"element with {value.ndim} indices inside it")
    elif p.kind != "float" or index:
        raise InputError(f"{where}: {text!r}: only float parameters and elements of array parameters can be "
                         f"sampled")
    if p.name in study.fixed and p.kind != "array":
        raise InputError(f"{where}: {p.name} is also in [fixed]; give it in one place only")
    return Key(p.name, index)


def parse_batch(study: Study, raw, src: str) -> Batch:
    where = f"{src} [tune.batch]"
    if not isinstance(raw, dict):
        raise InputError(f"{where} must be a table with n, seed and [tune.batch.ranges]")
    check_keys(raw, BATCH_KEYS, where)
    n, seed = raw.get("n", 16), raw.get("seed", 0)
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 4096:
        raise InputError(f"{where}: n = {n!r} must be an integer in [1, 4096] (conditions per loss)")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"{where}: seed = {seed!r} must be an integer >= 0")
    ranges_raw = raw.get("ranges")
    if not isinstance(ranges_raw, dict) or not ranges_raw:
        raise InputError(f"{where}: [tune.batch.ranges] must name at least one parameter, e.g. "
                         f"wind_speed = [-7.0, -3.0]")
    ranges = {}
    for name, r in ranges_raw.items():
        w = f"{src} [tune.batch.ranges] {name}"
        key = parse_key(study, name, w)
        if not isinstance(r, list) or len(r) != 2:
            raise InputError(f"{w} = {r!r} must be [low, high]")
        lo, hi = _number(r[0], f"{w}[0]"), _number(r[1], f"{w}[1]")
        if not lo <= hi:
            raise InputError(f"{w} = [{lo!r}, {hi!r}]: low must not exceed high")
        p = study.model.param(key.param)
        for v in (lo, hi):   # each element is checked against the parameter's own bounds
            try:
                p.coerce(v) if p.kind == "float" else p.coerce([v])
            except Exception as e:
                raise InputError(f"{w}: {e}") from None
        ranges[key] = (lo, hi)
    return Batch(n, seed, ranges)


def parse_steady(study: Study, raw: Mapping, src: str) -> SteadySpec:
    """The steady objective's keys of [tune] (the rest of [tune] is parse_tune's)."""
    after = _number(raw.get("steady_after_s", 0.0), f"{src}: steady_after_s")
    if after < 0:
        raise InputError(f"{src}: steady_after_s = {after!r} must be >= 0")
    weight = _number(raw.get("overshoot_weight", 0.0), f"{src}: overshoot_weight")
    if weight < 0:
        raise InputError(f"{src}: overshoot_weight = {weight!r} must be >= 0")
    robust = raw.get("robust", "mean")
    if robust not in ROBUST:
        raise InputError(f"{src}: robust = {robust!r} must be one of {list(ROBUST)}")
    if "batch" not in raw:
        raise InputError(f"{src}: objective = 'steady' needs a [tune.batch] table (n, seed, ranges)")
    baselines = raw.get("baselines", [])
    known = sorted(getattr(study.model, "tune_baseline_names", ()))
    if not isinstance(baselines, list) or any(b not in known for b in baselines):
        raise InputError(f"{src}: baselines = {baselines!r} must be a list of the designs of model "
                         f"{study.model.name!r}: {known or 'none (the model offers none)'}")
    return SteadySpec(after, weight, robust, parse_batch(study, raw["batch"], src), tuple(baselines))


def parse(study: Study, raw: Mapping, src: str) -> SteadySpec:
    """The steady objective's TuneSpec.extra; a parameter may be tuned or sampled, not both."""
    steady = parse_steady(study, raw, src)
    tuned = set(raw.get("params") or {})
    both = sorted({k.param for k in steady.batch.ranges} & tuned)
    if both:
        raise InputError(f"{src}: {both} are both tuned and sampled in [tune.batch.ranges]")
    return steady


def check_no_steady_keys(raw: Mapping, src: str) -> None:
    extra = sorted(set(raw) & STEADY_KEYS)
    if extra:
        raise InputError(f"{src}: {extra} belong to objective = 'steady'")


# ---- the loss (JAX) ----

def deviations(y, t, after_s):
    """(y - y_ss, mask of t >= after_s) of one condition's channel."""
    import jax.numpy as jnp

    n_tail = max(1, int(round(y.shape[-1] * TAIL)))
    y_ss = jnp.mean(y[..., -n_tail:], axis=-1, keepdims=True)
    return y - y_ss, (t >= after_s).astype(y.dtype)


def condition_loss(traces: Mapping, channels, time: str, after_s: float, weight: float):
    """loss_c of one condition (or of a batch: traces [n, T] -> [n])."""
    import jax.numpy as jnp

    total = 0.0
    for c in channels:
        dev, mask = deviations(traces[c], traces[time], after_s)
        sq = dev * dev
        total = total + jnp.sum(mask * sq, -1) / jnp.maximum(jnp.sum(mask, -1), 1.0) + \
            weight * jnp.max(jnp.where(mask > 0, sq, 0.0), -1)
    return total


def reduce(losses, robust: str):
    import jax.numpy as jnp

    return jnp.max(losses) if robust == "worst" else jnp.mean(losses)


def batched_traced(base: Mapping, values: Mapping[Key, np.ndarray]) -> dict:
    """{name: array[n, ...]}: the configuration's traced parameters repeated over the batch, the sampled
    values (or elements) set."""
    import jax.numpy as jnp

    n = len(next(iter(values.values())))
    out = {k: jnp.broadcast_to(v, (n,) + jnp.shape(v)) for k, v in base.items()}
    for key, vals in values.items():
        vals = jnp.asarray(vals, out[key.param].dtype)
        out[key.param] = vals if not key.index else out[key.param].at[(slice(None),) + key.index].set(vals)
    return out


def batch_loss(simulate, traced: Mapping, values: Mapping[Key, np.ndarray], steady: SteadySpec, channels,
               time: str):
    """The robust loss of the configuration `traced` over the batch `values`; simulate(traced) -> traces of
    one configuration (vmapped here)."""
    import jax

    traces = jax.vmap(simulate)(batched_traced(traced, values))
    return reduce(condition_loss(traces, channels, time, steady.after_s, steady.overshoot_weight), steady.robust)


# ---- the design table (numpy, from traces) ----

def design_metrics(traces: Mapping, channels, time: str, after_s: float, weight: float) -> dict:
    """Per condition (traces [n, T], host arrays): loss, residual swing, overshoot and settling time of the
    first channel (in its unit; s)."""
    import jax.numpy as jnp

    t = np.asarray(traces[time])
    y = np.asarray(traces[channels[0]], dtype=float)
    dev, mask = (np.asarray(a) for a in deviations(jnp.asarray(y), jnp.asarray(t), after_s))
    mask = mask > 0
    resid = np.sqrt(np.sum(np.where(mask, dev**2, 0.0), -1) / np.maximum(mask.sum(-1), 1))
    over = np.max(np.where(mask, np.abs(dev), 0.0), -1)
    outside = np.abs(dev) > SETTLE_BAND
    n_t, rows = outside.shape[-1], np.arange(len(y))
    last = n_t - 1 - np.argmax(outside[:, ::-1], -1)          # the last sample outside the band
    t2 = np.broadcast_to(t, y.shape)
    settle = np.where(~outside.any(-1), t2[:, 0],
                      np.where(last < n_t - 1, t2[rows, np.minimum(last + 1, n_t - 1)], np.nan))
    loss = np.asarray(condition_loss({k: jnp.asarray(v) for k, v in traces.items()}, channels, time, after_s,
                                     weight))
    return {"loss": loss, "residual": resid, "overshoot": over, "settling_time_s": settle}


def design_row(label: str, m: Mapping[str, np.ndarray], robust: str, unit: str) -> dict:
    """One row of the design table: the objective's loss over the batch, and the mean and worst of each
    measure."""
    loss = m["loss"]
    row = {"design": label, "loss": float(np.max(loss) if robust == "worst" else np.mean(loss)),
           "loss_mean": float(np.mean(loss)), "loss_worst": float(np.max(loss))}
    for k, name in (("residual", f"residual_swing_{unit}"), ("overshoot", f"overshoot_{unit}")):
        row[f"{name}_mean"], row[f"{name}_worst"] = float(np.mean(m[k])), float(np.max(m[k]))
    st = m["settling_time_s"]
    row["settling_time_s_mean"] = float(np.mean(st)) if np.isfinite(st).all() else float("nan")
    row["settling_time_s_worst"] = float(np.max(st)) if np.isfinite(st).all() else float("nan")
    row["unsettled"] = int((~np.isfinite(st)).sum())
    return row


# ---- the objective in the registry (objectives.py): one program, the batch and weights as arguments ----

def _data(spec) -> dict:
    """The numbers of the steady loss: the batch's conditions {Key: [n]} (drawn once per run), the start of
    the window, the overshoot weight and the reduction (worst = 1.0: the largest loss, 0.0: the mean)."""
    steady = spec.extra
    return {"batch": steady.batch.draw(), "after_s": steady.after_s, "overshoot_weight": steady.overshoot_weight,
            "worst": 1.0 if steady.robust == "worst" else 0.0}


def _simulate(evaluate, traced: Mapping, data: Mapping):
    import jax

    return jax.vmap(evaluate)(batched_traced(traced, data["batch"]))


def _loss(ctx, traces: Mapping, p, data: Mapping):
    import jax.numpy as jnp

    losses = condition_loss(traces, ctx.channels, ctx.time, data["after_s"], data["overshoot_weight"])
    return jnp.where(data["worst"] > 0.5, jnp.max(losses), jnp.mean(losses))


def _shown(traces: Mapping) -> dict:
    return {c: v[0] for c, v in traces.items()}


def _register() -> None:
    from .objectives import ObjectiveKind, register

    register(ObjectiveKind(
        "steady", _loss, _data, keys=frozenset(STEADY_KEYS), needs_time=True, parse=parse, simulate=_simulate,
        shown=_shown,
        doc="mean over the window after steady_after_s of the squared deviation from each channel's steady "
            "value, plus overshoot_weight times its largest, per condition of the batch; the mean or worst "
            "over the batch (unit^2)"))


_register()
