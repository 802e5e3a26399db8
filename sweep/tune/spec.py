"""The [tune] table of a study, validated into a `TuneSpec` before any compute (the raw table is only read)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from ..errors import InputError
from ..input.study import Study, check_keys, coerce_value, did_you_mean
from .objectives import OBJECTIVES
from .steady import check_no_steady_keys

COMMON_KEYS = {"optimizer", "learning_rate", "steps", "restarts", "seed", "objective", "channels", "params",
               "gradient", "lr_schedule", "lr_final_fraction", "clip_norm"}
# the learning rate over the steps k = 0 .. steps (optimise.learning_rate_at): constant, a cosine from
# learning_rate down to lr_final_fraction of it, or an exponential decay to that fraction
LR_SCHEDULES = ("constant", "cosine", "exponential")
GRADIENTS = ("auto", "forward", "reverse")
# gradient = "auto" is forward mode up to this many tuned numbers: one jvp per number, a program about a
# third the size of reverse mode's, and no slower per step for so few (bench/NOTES.md, "Tune compile time")
FORWARD_MAX_NUMBERS = 2
PARAM_KEYS = {"init", "low", "high", "log", "scale"}
# the optax optimizers a tune may name: factories whose first argument is the learning rate, each checked to
# build, init and update under make_optimizer's wrappers (inject_hyperparams, chain with a clip,
# apply_if_finite); tests/test_tune.py checks the list against the installed optax
OPTIMIZERS = ("adabelief", "adadelta", "adafactor", "adagrad", "adam", "adamax", "adamaxw", "adamw", "adan",
              "amsgrad", "fromage", "lamb", "lars", "lion", "nadam", "nadamw", "novograd", "optimistic_adam",
              "optimistic_gradient_descent", "radam", "rmsprop", "rprop", "sgd", "sign_sgd", "signum", "sm3",
              "yogi")
# bounds of the sizes a tune is given: every restart is a lane of the one compiled program (memory and time
# grow with it), every step a call of it and a row per restart of the history held in memory
MAX_RESTARTS = 1024
MAX_STEPS = 1_000_000
MAX_SEED = 2**32 - 1  # the seed of numpy's default_rng that spreads the restarts' starts


def tune_keys() -> set[str]:
    """The keys a [tune] table may hold: the common ones and every registered objective's own."""
    return COMMON_KEYS.union(*(k.keys for k in OBJECTIVES.values()))


@dataclass(frozen=True)
class TunedParam:
    """One tuned number: its start and bounds (model units), optimised in log space if `log`. `param` and
    `index` name the model parameter it sets: a float parameter (index None) or element `index` of a vector
    parameter (then `name` is `<param>_<index>`, the history's column)."""

    name: str
    init: float
    low: float
    high: float
    log: bool
    param: str = ""
    index: int | None = None
    scale: float = 1.0      # linear parameters: optimised as p / scale (the learning rate's unit is scale)


@dataclass(frozen=True)
class TuneSpec:
    """What to tune and how. Arrays are ordered as `names`; `target` is a file name or a
    {parameter: value} table (fit_trace only)."""

    names: tuple[str, ...]
    init: np.ndarray
    low: np.ndarray
    high: np.ndarray
    log: np.ndarray
    optimizer: str
    learning_rate: float
    steps: int
    restarts: int
    seed: int
    objective: str
    channels: tuple[str, ...]
    target: str | Mapping[str, float] | None
    penalty_weight: float
    settle_to: float | None = None
    elements: tuple[tuple[str, int | None], ...] = ()  # per entry of names: (parameter, element index or
                                                       # None for a float parameter); () = names are floats
    extra: Mapping | None = None  # the validated keys of an objective defined outside this module
    gradient: str = "auto"        # "forward", "reverse" or "auto" (see `gradient_mode`)
    lr_schedule: str = "constant"   # LR_SCHEDULES
    lr_final_fraction: float = 1.0  # the schedule's last learning rate / learning_rate
    clip_norm: float | None = None  # the gradient's global norm (optimisation space) is clipped to this; None: not
    scale: np.ndarray | None = None  # [P] per tuned number: u = p / scale where not log (None: all 1)

    def gradient_mode(self) -> str:
        """The differentiation mode of the tune's program: "forward" (a jvp per tuned number) or "reverse"."""
        if self.gradient != "auto":
            return self.gradient
        return "forward" if len(self.names) <= FORWARD_MAX_NUMBERS else "reverse"

    def element_of(self, i: int) -> tuple[str, int | None]:
        """(model parameter, element index or None) that tuned number i sets."""
        return self.elements[i] if self.elements else (self.names[i], None)


def bounded_int(value, where: str, low: int, high: int) -> int:
    """`value` if it is an integer in [low, high], else InputError naming the field, the value and the range."""
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise InputError(f"{where} = {value!r} must be an integer from {low:,} to {high:,}")
    return value


def number(value, where: str, positive: bool = False, integer: bool = False):
    """`value` if it is a finite number (an int if `integer`, > 0 if `positive`), else InputError."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value)
    if ok and integer:
        ok = isinstance(value, int)
    if not ok or (positive and value <= 0):
        kind = "an integer" if integer else "a number"
        raise InputError(f"{where} = {value!r} must be {kind}{' > 0' if positive else ''}")
    return value


def is_vector(p) -> bool:
    """A traced array parameter of one axis (a vector: tuned element by element)."""
    return p.kind == "array" and not p.static and (p.shape is None or len(p.shape) == 1)


def tunable_names(model) -> list[str]:
    return [p.name for p in model.params if not p.static and (p.kind == "float" or is_vector(p))]


def check_tunable(study: Study, name: str, where: str) -> None:
    """A tuned parameter must be a traced float of the model, not also given in [fixed]."""
    model, tunable = study.model, tunable_names(study.model)
    all_names = [p.name for p in model.params]
    if name not in all_names:
        raise InputError(f"{where}: {name!r} is not a parameter of model {model.name!r}"
                         f"{did_you_mean(name, all_names)}; tunable parameters are {tunable}")
    p = model.param(name)
    if p.static or not (p.kind == "float" or is_vector(p)):
        raise InputError(f"{where}: {name} is a {'static (structural)' if p.static else p.kind} parameter and "
                         f"cannot be tuned by gradient; tunable parameters are {tunable}")
    if name in study.fixed:
        raise InputError(f"{where}: {name} is also in [fixed]; give it in one place only")


def parse_vector(study: Study, name: str, spec, where: str) -> list[TunedParam]:
    """A vector parameter's entry: { init = [...], low = . or [...], high = . or [...] [, log = .] }, one
    TunedParam per element (named <name>_<i>); init is checked like the parameter's value (shape and
    element bounds), low and high (a number for every element, or one per element) element by element."""
    p = study.model.param(name)
    if not isinstance(spec, dict) or not {"init", "low", "high"} <= set(spec) or not set(spec) <= PARAM_KEYS:
        raise InputError(f"{where} = {spec!r} must be {{ init = [...], low = . or [...], high = . or [...] "
                         f"[, log = false] }}")
    init = np.asarray(coerce_value(study.model, name, spec["init"], f"{where}.init"), dtype=float)
    if init.ndim != 1:
        raise InputError(f"{where}.init: {name} is tuned as a vector; give a flat list of numbers")
    k = init.size
    bounds = {}
    for key in ("low", "high"):
        v = spec[key]
        vals = [v] * k if not isinstance(v, list) else v
        if len(vals) != k:
            raise InputError(f"{where}.{key} = {v!r} must be a number or a list of {k} numbers (one per "
                             f"element of init)")
        bounds[key] = np.array([number(x, f"{where}.{key}[{i}]") for i, x in enumerate(vals)], float)
        coerce_value(study.model, name, bounds[key].tolist(), f"{where}.{key}")
    low, high = bounds["low"].tolist(), bounds["high"].tolist()
    init = init.tolist()
    for i in range(k):
        if not low[i] < high[i]:
            raise InputError(f"{where}: low[{i}] = {low[i]!r} must be below high[{i}] = {high[i]!r}")
        if not low[i] <= init[i] <= high[i]:
            raise InputError(f"{where}: init[{i}] = {init[i]!r} is outside its bounds [{low[i]!r}, {high[i]!r}]")
    log = spec.get("log", min(low) > 0)
    if not isinstance(log, bool) or (log and min(low) <= 0):
        raise InputError(f"{where}: log = {log!r}: log space needs low > 0 for every element")
    scale = parse_scale(spec, log, where)
    return [TunedParam(f"{name}_{i}", float(init[i]), float(low[i]), float(high[i]), log, name, i, scale)
            for i in range(k)]


def parse_scale(spec: Mapping, log: bool, where: str) -> float:
    """The optional scale of a linear tuned parameter: it is optimised as p / scale, so that one learning
    rate suits parameters of different magnitudes (a log-space parameter's steps are relative already)."""
    if "scale" not in spec:
        return 1.0
    scale = float(number(spec["scale"], f"{where}.scale", positive=True))
    if log:
        raise InputError(f"{where}: scale = {scale!r} is for a parameter tuned in linear space (log = false)")
    return scale


def parse_param(study: Study, name: str, spec) -> list[TunedParam]:
    """One entry of [tune.params]: { init = ., low = ., high = . [, log = true] } (a vector parameter:
    `parse_vector`)."""
    where = f"{study.path} [tune.params] {name}"
    check_tunable(study, name, where)
    if study.model.param(name).kind == "array":
        return parse_vector(study, name, spec, where)
    if not isinstance(spec, dict) or not {"init", "low", "high"} <= set(spec) or not set(spec) <= PARAM_KEYS:
        raise InputError(f"{where} = {spec!r} must be {{ init = ., low = ., high = . [, log = true] }}")
    init, low, high = (number(spec[k], f"{where}.{k}") for k in ("init", "low", "high"))
    for k, v in (("low", low), ("high", high)):
        coerce_value(study.model, name, v, f"{where}.{k}")
    if not low < high:
        raise InputError(f"{where}: low = {low!r} must be below high = {high!r}")
    if not low <= init <= high:
        raise InputError(f"{where}: init = {init!r} is outside its bounds [{low!r}, {high!r}]")
    log = spec.get("log", low > 0)
    if not isinstance(log, bool) or (log and low <= 0):
        raise InputError(f"{where}: log = {log!r}: log space needs low > 0")
    return [TunedParam(name, init, low, high, log, name, scale=parse_scale(spec, log, where))]


def parse_params(study: Study, params) -> list[TunedParam]:
    if not isinstance(params, dict) or not params:
        raise InputError(f"{study.path} [tune]: [tune.params] must name at least one parameter, e.g. "
                         f"damping = {{ init = 5.0, low = 0.5, high = 100.0 }}")
    return [t for name, spec in params.items() for t in parse_param(study, name, spec)]


def parse_channels(model, channels, src: str) -> tuple[str, ...]:
    """The fitted (fit_trace) or settled (settle: the first) trace channels; by default the model's first
    trace channel that is not its time channel."""
    candidates = [m.name for m in model.traces if m.name != model.time_trace]
    if channels is None:
        channels = candidates[:1]
    if isinstance(channels, str):
        channels = [channels]
    if not isinstance(channels, list) or not channels or any(c not in candidates for c in channels):
        raise InputError(f"{src}: channels = {channels!r} must be a non-empty list of the model's trace "
                         f"channels {candidates}")
    return tuple(channels)


def parse_target(study: Study, raw: Mapping, channels: tuple[str, ...], src: str) -> str | dict | None:
    """fit_trace's target: a file name (kept as given) or a new {traced parameter: coerced value} table."""
    if not OBJECTIVES[raw.get("objective", "fit_trace")].uses_target:
        return raw.get("target")
    target, model = raw.get("target"), study.model
    if isinstance(target, str):
        if model.time_trace is None:
            raise InputError(f"{src}: target = {target[:100]!r}: model {model.name!r} declares no time channel "
                             f"to align a file with; give target as a table of parameter values")
        return target
    if not isinstance(target, dict):
        raise InputError(f"{src}: target = {target!r} must be a CSV/parquet file with {model.time_trace} and "
                         f"{list(channels)} columns, or a table of parameter values such as {{ damping = 20.0 }}")
    values = {k: coerce_value(model, k, v, f"{src}: target") for k, v in target.items()}
    static = [k for k in values if model.param(k).static]
    if static:
        raise InputError(f"{src}: target sets {static}, static (structural) parameters; the target trace is "
                         f"simulated with the study's own structure, so give only traced parameters")
    return values


def parse_optimizer(optimizer, src: str) -> str:
    """One of OPTIMIZERS (a name looked up in optax only once it is on the list)."""
    if not isinstance(optimizer, str) or optimizer not in OPTIMIZERS:
        shown = optimizer if not isinstance(optimizer, str) else optimizer[:100]
        raise InputError(f"{src}: optimizer = {shown!r} must be one of the optax optimizers "
                         f"{', '.join(OPTIMIZERS)}{did_you_mean(shown, OPTIMIZERS) if isinstance(shown, str) else ''}")
    return optimizer


def parse_gradient(gradient, src: str) -> str:
    if gradient not in GRADIENTS:
        raise InputError(f"{src}: gradient = {gradient!r} must be one of {list(GRADIENTS)}")
    return gradient


def parse_schedule(raw: Mapping, src: str) -> tuple[str, float, float | None]:
    """(lr_schedule, lr_final_fraction, clip_norm) of [tune]."""
    schedule = raw.get("lr_schedule", "constant")
    if schedule not in LR_SCHEDULES:
        raise InputError(f"{src}: lr_schedule = {schedule!r} must be one of {list(LR_SCHEDULES)}")
    fraction = raw.get("lr_final_fraction")
    if fraction is not None and schedule == "constant":
        raise InputError(f"{src}: lr_final_fraction = {fraction!r} is for lr_schedule 'cosine' or 'exponential'")
    fraction = float(number(0.1 if fraction is None else fraction, f"{src}: lr_final_fraction", positive=True))
    if fraction > 1.0:
        raise InputError(f"{src}: lr_final_fraction = {fraction!r} must be in (0, 1] (the last learning rate over "
                         f"the first)")
    clip = raw.get("clip_norm")
    if clip is not None:
        clip = float(number(clip, f"{src}: clip_norm", positive=True))
    return schedule, (1.0 if schedule == "constant" else fraction), clip


def parse_objective(model, raw: Mapping, src: str) -> str:
    objective = raw.get("objective", "fit_trace")
    if not isinstance(objective, str) or objective not in OBJECTIVES:
        raise InputError(f"{src}: objective = {objective!r} must be one of {list(OBJECTIVES)}")
    if OBJECTIVES[objective].needs_time and model.time_trace is None:
        raise InputError(f"{src}: objective = {objective!r} weights by time, and model {model.name!r} declares "
                         f"no time channel")
    return objective


def parse_tune(study: Study) -> TuneSpec:
    """The validated [tune] table of `study` (see the package docstring for its keys and defaults)."""
    src, raw = f"{study.path} [tune]", study.tune
    if raw is None:
        raise InputError(f"{study.path}: a tune study needs a [tune] table (see `sweep tune --help` / README)")
    check_keys(raw, tune_keys(), src)
    params = parse_params(study, raw.get("params"))
    objective = parse_objective(study.model, raw, src)
    channels = parse_channels(study.model, raw.get("channels"), src)
    target = parse_target(study, raw, channels, src)
    optimizer = parse_optimizer(raw.get("optimizer", "adam"), src)
    settle_to = raw.get("settle_to")
    kind = OBJECTIVES[objective]
    if objective != "steady":
        check_no_steady_keys(raw, src)
    extra = kind.parse(study, raw, src) if kind.parse else None
    schedule, final_fraction, clip = parse_schedule(raw, src)
    check = getattr(study.model, "tune_check", None)
    if check is not None:
        check(study.fixed, [p.param for p in params])
    return TuneSpec(
        names=tuple(p.name for p in params), elements=tuple((p.param, p.index) for p in params),
        init=np.array([p.init for p in params], float),
        low=np.array([p.low for p in params], float), high=np.array([p.high for p in params], float),
        log=np.array([p.log for p in params]), optimizer=optimizer,
        scale=(np.array([p.scale for p in params], float) if any(p.scale != 1.0 for p in params) else None),
        learning_rate=float(number(raw.get("learning_rate", 0.05), f"{src}: learning_rate", positive=True)),
        steps=bounded_int(raw.get("steps", 50), f"{src}: steps", 1, MAX_STEPS),
        restarts=bounded_int(raw.get("restarts", 1), f"{src}: restarts", 1, MAX_RESTARTS),
        seed=bounded_int(raw.get("seed", 0), f"{src}: seed", 0, MAX_SEED), objective=objective,
        channels=channels, target=target,
        penalty_weight=float(number(raw.get("penalty_weight", 0.0), f"{src}: penalty_weight")),
        settle_to=None if settle_to is None else float(number(settle_to, f"{src}: settle_to")), extra=extra,
        gradient=parse_gradient(raw.get("gradient", "auto"), src), lr_schedule=schedule,
        lr_final_fraction=final_fraction, clip_norm=clip)
