"""The "steady" objective: keep trace channels (the tether's antenna pitch and roll) at their steady values
after a manoeuvre, robust over a batch of conditions sampled inside the objective.

    [tune]
    objective = "steady"
    channels = ["pitch_deg", "roll_deg"]
    steady_after_s = 6.0        # the manoeuvre's end: deviations count from here on
    overshoot_weight = 1.0      # weight of the largest squared deviation after steady_after_s
    robust = "mean"             # "mean", "worst" (the largest) or "cvar" (the mean of the worst fraction)
    cvar_fraction = 0.25        # robust = "cvar": the fraction of the batch whose losses are averaged
    baselines = ["step", "zvd"] # designs of the model's own (Model.tune_baselines) evaluated beside the result
    [tune.alone.zvd_feedback]   # a design tuned over some of the tuned parameters alone, from a baseline,
    start = "zvd"               #   the others held at the baseline's values (sweep/tune/alone.py), by the
    params = ["swing_k_angle_m_per_s_per_rad"]   # tune's own program
    steps = 10                  # default: the tune's steps and learning rate
    learning_rate = 0.5
    [tune.holdout]              # a second batch (own seed and ranges), evaluated after the search
    n = 32
    seed = 7
    without = ["gust_amplitude_m_per_s"]   # evaluated again with these sampled parameters at 0
    reference = "zvd"           # each design's measures also relative to this design's (default: zvd)
    [tune.holdout.ranges]       # default: the batch's ranges
    wind_speed = [-7.5, -3.5]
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

and the loss is the mean (robust = "mean"), the largest (robust = "worst") or the CVaR (robust = "cvar": the
mean of the largest cvar_fraction n of the loss_c, the last one weighted by its fraction where cvar_fraction n
is not whole) of the loss_c over the batch. The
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

from ..errors import InputError, whole_number
from ..input.study import Study, check_keys

STEADY_KEYS = {"steady_after_s", "overshoot_weight", "robust", "cvar_fraction", "batch", "baselines", "alone",
               "holdout"}
BATCH_KEYS = {"n", "seed", "ranges"}
HOLDOUT_KEYS = {"n", "seed", "ranges", "without", "reference"}
ALONE_KEYS = {"start", "params", "steps", "learning_rate"}
ROBUST = ("mean", "worst", "cvar")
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
class Holdout:
    """The held-out batch: its own conditions, evaluated as drawn and with the `without` parameters at 0;
    every design's measures are also given relative to those of the design `reference`."""
    batch: Batch
    without: tuple[Key, ...]
    reference: str | None = None


@dataclass(frozen=True)
class Alone:
    """A design tuned over `params` (model parameters among the tuned ones) alone, from the design `start`."""
    label: str
    start: str
    params: tuple[str, ...]
    steps: int | None
    learning_rate: float | None


@dataclass(frozen=True)
class SteadySpec:
    after_s: float
    overshoot_weight: float
    robust: str
    batch: Batch
    baselines: tuple[str, ...]
    cvar_fraction: float = 1.0
    alone: tuple[Alone, ...] = ()
    holdout: Holdout | None = None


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


def parse_batch(study: Study, raw, src: str, table: str = "batch", keys=BATCH_KEYS, default_ranges=None) -> Batch:
    where = f"{src} [tune.{table}]"
    if not isinstance(raw, dict):
        raise InputError(f"{where} must be a table with n, seed and [tune.{table}.ranges]")
    check_keys(raw, keys, where)
    n = whole_number(raw.get("n", 16), f"{where}: n", high=4096, meaning="conditions per loss")
    seed = whole_number(raw.get("seed", 0), f"{where}: seed", low=0)
    ranges_raw = raw.get("ranges")
    if ranges_raw is None and default_ranges is not None:
        return Batch(n, seed, dict(default_ranges))
    if not isinstance(ranges_raw, dict) or not ranges_raw:
        raise InputError(f"{where}: [tune.{table}.ranges] must name at least one parameter, e.g. "
                         f"wind_speed = [-7.0, -3.0]")
    ranges = {}
    for name, r in ranges_raw.items():
        w = f"{src} [tune.{table}.ranges] {name}"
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
    fraction = raw.get("cvar_fraction")
    if fraction is not None and robust != "cvar":
        raise InputError(f"{src}: cvar_fraction = {fraction!r} is for robust = 'cvar' (here {robust!r})")
    fraction = _number(0.25 if fraction is None else fraction, f"{src}: cvar_fraction")
    if not 0.0 < fraction <= 1.0:
        raise InputError(f"{src}: cvar_fraction = {fraction!r} must be in (0, 1] (the fraction of the batch "
                         f"whose worst losses are averaged)")
    if "batch" not in raw:
        raise InputError(f"{src}: objective = 'steady' needs a [tune.batch] table (n, seed, ranges)")
    baselines = raw.get("baselines", [])
    known = sorted(getattr(study.model, "tune_baseline_names", ()))
    if not isinstance(baselines, list) or any(b not in known for b in baselines):
        raise InputError(f"{src}: baselines = {baselines!r} must be a list of the designs of model "
                         f"{study.model.name!r}: {known or 'none (the model offers none)'}")
    batch = parse_batch(study, raw["batch"], src)
    if robust == "cvar" and fraction * batch.n < 1.0:
        raise InputError(f"{src}: cvar_fraction = {fraction!r} of n = {batch.n} conditions is less than one "
                         f"condition; raise it to >= {1.0 / batch.n:.4g} or use robust = 'worst'")
    return SteadySpec(after, weight, robust, batch, tuple(baselines), fraction if robust == "cvar" else 1.0,
                      parse_alone(study, raw, tuple(baselines), src), parse_holdout(study, raw, batch, tuple(baselines), src))


def parse_holdout(study: Study, raw: Mapping, batch: Batch, baselines: tuple[str, ...], src: str) -> Holdout | None:
    """[tune.holdout]: n, seed, ranges (default: the batch's), without (sampled parameters set to 0 in a second
    evaluation); it must differ from the tuning batch in its seed or its ranges."""
    if "holdout" not in raw:
        return None
    h = raw["holdout"]
    held = parse_batch(study, h, src, "holdout", HOLDOUT_KEYS, batch.ranges)
    if held.seed == batch.seed and held.ranges == batch.ranges:
        raise InputError(f"{src} [tune.holdout]: seed = {held.seed} and the ranges are the tuning batch's: the "
                         f"held-out conditions would be tuned on; give another seed or other ranges")
    without = h.get("without", [])
    if not isinstance(without, list) or not all(isinstance(w, str) for w in without):
        raise InputError(f"{src} [tune.holdout]: without = {without!r} must be a list of sampled parameter names")
    keys = []
    for w in without:
        key = parse_key(study, w, f"{src} [tune.holdout] without")
        if key not in held.ranges:
            raise InputError(f"{src} [tune.holdout]: without names {w!r}, which the held-out batch does not "
                             f"sample; it samples {[str(k) for k in held.ranges]}")
        keys.append(key)
    reference = h.get("reference", "zvd" if "zvd" in baselines else (baselines[0] if baselines else None))
    if reference is not None and reference not in (*baselines, "tuned", "start", *(raw.get("alone") or {})):
        raise InputError(f"{src} [tune.holdout]: reference = {reference!r} must name a design of the table: "
                         f"{[*baselines, *(raw.get('alone') or {}), 'tuned']}")
    return Holdout(held, tuple(keys), reference)


def parse_alone(study: Study, raw: Mapping, baselines: tuple[str, ...], src: str) -> tuple[Alone, ...]:
    """[tune.alone.<label>]: a design tuned over some tuned parameters from a baseline (or "start")."""
    tables = raw.get("alone", {})
    if not isinstance(tables, dict):
        raise InputError(f"{src}: [tune.alone] must hold tables [tune.alone.<label>] with start and params")
    tuned = list(raw.get("params") or {})
    out = []
    for label, t in tables.items():
        where = f"{src} [tune.alone.{label}]"
        if not isinstance(t, dict):
            raise InputError(f"{where} must be a table with start and params")
        check_keys(t, ALONE_KEYS, where)
        if label in (*baselines, "tuned", "start"):
            raise InputError(f"{where}: the label {label!r} is taken by a design of the table; choose another")
        start = t.get("start")
        if start not in (*baselines, "start"):
            raise InputError(f"{where}: start = {start!r} must be one of the study's baselines {list(baselines)} "
                             f"or 'start' (the tuned parameters' init)")
        params = t.get("params")
        if not isinstance(params, list) or not params or any(p not in tuned for p in params):
            raise InputError(f"{where}: params = {params!r} must be a non-empty list of the tuned parameters "
                             f"{tuned}")
        steps, lr = t.get("steps"), t.get("learning_rate")
        if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
            raise InputError(f"{where}: steps = {steps!r} must be an integer >= 1")
        if lr is not None and (_number(lr, f"{where}: learning_rate") <= 0):
            raise InputError(f"{where}: learning_rate = {lr!r} must be > 0")
        out.append(Alone(label, start, tuple(params), steps, None if lr is None else float(lr)))
    return tuple(out)


def parse(study: Study, raw: Mapping, src: str) -> SteadySpec:
    """The steady objective's TuneSpec.extra; a parameter may be tuned or sampled, not both."""
    steady = parse_steady(study, raw, src)
    tuned = set(raw.get("params") or {})
    sampled = {k.param for k in steady.batch.ranges} | ({k.param for k in steady.holdout.batch.ranges}
                                                         if steady.holdout else set())
    both = sorted(sampled & tuned)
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


def cvar(losses, fraction, xp=None):
    """The mean of the largest fraction n of the losses [n] (the last one weighted by what is left of
    fraction n): the conditional value at risk of the batch; fraction 1 is the mean, 1/n the largest."""
    import jax.numpy as jnp

    xp = jnp if xp is None else xp
    n = losses.shape[-1]
    worst_first = -xp.sort(-losses, axis=-1)
    k = fraction * n
    weights = xp.clip(k - xp.arange(n), 0.0, 1.0)
    return xp.sum(weights * worst_first, axis=-1) / k


def reduce(losses, robust: str, fraction: float = 1.0):
    import jax.numpy as jnp

    if robust == "cvar":
        return cvar(losses, fraction)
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
    return reduce(condition_loss(traces, channels, time, steady.after_s, steady.overshoot_weight), steady.robust,
                  steady.cvar_fraction)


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


def reduce_host(losses: np.ndarray, robust: str, fraction: float = 1.0) -> float:
    """reduce() of host arrays."""
    if robust == "cvar":
        return float(cvar(np.asarray(losses, float), fraction, np))
    return float(np.max(losses) if robust == "worst" else np.mean(losses))


def design_row(label: str, m: Mapping[str, np.ndarray], robust: str, unit: str, fraction: float = 1.0) -> dict:
    """One row of the design table: the objective's loss over the batch, and the mean and worst of each
    measure."""
    loss = m["loss"]
    row = {"design": label, "loss": reduce_host(loss, robust, fraction),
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
    the window, the overshoot weight and the reduction (worst = 1.0: the largest loss; cvar = 1.0: the CVaR
    of cvar_fraction; both 0.0: the mean)."""
    steady = spec.extra
    return {"batch": steady.batch.draw(), "after_s": steady.after_s, "overshoot_weight": steady.overshoot_weight,
            "worst": 1.0 if steady.robust == "worst" else 0.0, "cvar": 1.0 if steady.robust == "cvar" else 0.0,
            "cvar_fraction": steady.cvar_fraction}


def _simulate(evaluate, traced: Mapping, data: Mapping):
    import jax

    return jax.vmap(evaluate)(batched_traced(traced, data["batch"]))


def _loss(ctx, traces: Mapping, p, data: Mapping):
    import jax.numpy as jnp

    losses = condition_loss(traces, ctx.channels, ctx.time, data["after_s"], data["overshoot_weight"])
    return jnp.where(data["worst"] > 0.5, jnp.max(losses),
                     jnp.where(data["cvar"] > 0.5, cvar(losses, data["cvar_fraction"]), jnp.mean(losses)))


def _shown(traces: Mapping) -> dict:
    return {c: v[0] for c, v in traces.items()}


def _register() -> None:
    from .objectives import ObjectiveKind, register

    register(ObjectiveKind(
        "steady", _loss, _data, keys=frozenset(STEADY_KEYS), needs_time=True, parse=parse, simulate=_simulate,
        shown=_shown,
        doc="mean over the window after steady_after_s of the squared deviation from each channel's steady "
            "value, plus overshoot_weight times its largest, per condition of the batch; the mean, worst or "
            "CVaR over the batch (unit^2)"))


_register()
