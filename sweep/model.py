"""The model interface, owned by the engine: what a model declares and the pure functions it hands the engine.
Models depend on this module; the engine never imports a model's code by name (see sweep/registry.py).

A model is a small object with (the `Model` Protocol below lists exactly what the engine uses; subclass
`ModelBase` for the defaults of everything but the declarations and `build`)
  - `name`: the registered name study files use (`model = "..."`),
  - `description`: one line for listings,
  - `params`: a tuple of `Param` (name, unit, default, bounds, static or traced); `param(name)`,
    `static_names` and `traced_names` look them up,
  - `metrics`: a tuple of `Metric` (scalar outputs per configuration, one parquet column each),
  - `traces`: a tuple of `Metric` (time-series channels; may be empty),
  - `status_codes`: code -> label for the `status` column (0 must be "ok"),
  - `time_trace`: the name of the time channel among `traces` (None without traces),
  - `check(table)`: cross-field validation over the whole configuration table, raising `ParamError`,
  - `plan_warnings(table)`: traps in a valid table, shown by `sweep plan` (may be empty),
  - `build(static) -> Program`: the compiled structure for one set of static parameters,
  - `figure_functions()`: {short name: fn(out_dir, metrics, traces) -> [paths]}; a study names figures by
    these short names only (study files import nothing). `ModelBase` reads them from the `FIGURES` dict
    of the module named by `figures_module` inside the model's package.

`Program.evaluate(traced, prepared) -> Output` is a pure function of ONE configuration's traced parameters
(a dict of scalars or fixed-shape arrays) and its slice of the shared/prepare result (None for a program
without a prepare step); the engine wraps it in `jax.jit(jax.vmap(...))` (sweep/compute/batch.py).
Static parameters (structure: link counts, integrators, model variants) pick the program; traced ones
(numbers) flow through `vmap`. The engine never looks inside a model.
"""
from __future__ import annotations

import importlib
import math
import sys
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, NamedTuple, Protocol, Sequence

import numpy as np


class ParamError(ValueError):
    """Bad input, reported before any compute: names the field, the value and what is allowed."""

    def __init__(self, field_name: str, value: Any, allowed: str, where: str = ""):
        self.field_name, self.value, self.allowed, self.where = field_name, value, allowed, where
        loc = f" ({where})" if where else ""
        super().__init__(f"{field_name} = {value!r}{loc}: {allowed}")


KINDS = ("float", "int", "bool", "str", "array")
MAX_STR_CHARS = 256  # a str parameter is a label or a variant name, stored in every row


@dataclass(frozen=True)
class Param:
    """One model parameter.

    kind: "float" | "int" | "bool" | "str" | "array" (a nested list of numbers of any fixed shape;
    its shape is structural, its values are traced).
    static: True if the value changes the structure/compiled program (str params are always static).
    low/high: inclusive bounds unless low_open/high_open; None means unbounded on that side. For an array
        they bound every element (an element outside is reported by its index, e.g. `speed_profile[3]`).
    choices: allowed values for str (or any) params.
    shape: for an array, the allowed shape: one entry per axis, an int for a fixed length or None for any
        length >= 1 (e.g. (None,) a vector of any length, (None, 3) rows of three); None: any shape.
        The length an array is given with is structural (rows of different shapes fall in different
        buckets); its values are traced.
    """

    name: str
    unit: str
    default: Any
    doc: str = ""
    kind: str = "float"
    static: bool = False
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple | None = None
    shape: tuple | None = None

    def __post_init__(self):
        if self.kind not in KINDS:
            raise TypeError(f"Param {self.name}: kind must be one of {KINDS}")
        if self.shape is not None and (self.kind != "array" or not all(
                n is None or (isinstance(n, int) and n >= 1) for n in self.shape)):
            raise TypeError(f"Param {self.name}: shape is for array parameters: a tuple of lengths >= 1 or None")
        if self.kind == "str" and not self.static:
            object.__setattr__(self, "static", True)

    def allowed(self) -> str:
        """Human-readable description of the allowed values."""
        unit = f" [{self.unit}]" if self.unit and self.unit != "-" else ""
        if self.choices is not None:
            return f"{self.name}{unit} must be one of {list(self.choices)}"
        if self.kind == "array":
            what = "a list of numbers" if self.shape is None else f"an array of shape {self.shape_text()}"
            return f"{self.name}{unit} must be {what}" + (f" ({self.doc})" if self.doc else "")
        if self.kind == "bool":
            return f"{self.name} must be true or false"
        if self.kind == "str":
            return f"{self.name} must be a string" + (f" ({self.doc})" if self.doc else "")
        what = "an integer" if self.kind == "int" else "a number"
        return f"{self.name}{unit} must be {what} in {self.interval()}"

    def interval(self) -> str:
        """The bounds as an interval, e.g. "[0.0, inf)"."""
        lo = "-inf" if self.low is None else repr(self.low)
        hi = "inf" if self.high is None else repr(self.high)
        lb = "(" if (self.low_open or self.low is None) else "["
        rb = ")" if (self.high_open or self.high is None) else "]"
        return f"{lb}{lo}, {hi}{rb}"

    def shape_text(self) -> str:
        """The declared shape with free lengths as K, L, ...: (K,) or (K, 3)."""
        free = iter("KLMN")
        return "(" + ", ".join(str(n) if n is not None else next(free) for n in self.shape) + \
            ("," if len(self.shape) == 1 else "") + ")"

    def _outside(self, x):
        """Mask of the elements of x outside the bounds."""
        bad = np.zeros(np.shape(x), dtype=bool)
        if self.low is not None:
            bad |= (x < self.low) | ((x == self.low) if self.low_open else False)
        if self.high is not None:
            bad |= (x > self.high) | ((x == self.high) if self.high_open else False)
        return bad

    def _coerce_array(self, value, where: str) -> list:
        bad = lambda: ParamError(self.name, value, self.allowed(), where)  # noqa: E731
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise bad() from None
        if arr.ndim == 0 or arr.size == 0:
            raise bad()
        if self.shape is not None and (arr.ndim != len(self.shape) or any(
                n is not None and n != m for n, m in zip(self.shape, arr.shape))):
            raise ParamError(self.name, arr.tolist(), f"{self.allowed()}; got shape {arr.shape}", where)
        bad_elem = ~np.isfinite(arr) | self._outside(arr)
        if bad_elem.any():
            idx = tuple(int(i) for i in np.argwhere(bad_elem)[0])
            elem = f"{self.name}[{']['.join(map(str, idx))}]"
            unit = f" [{self.unit}]" if self.unit and self.unit != "-" else ""
            raise ParamError(elem, float(arr[idx]), f"every element of {self.name}{unit} must be a number in "
                             f"{self.interval()}", where)
        return arr.tolist()

    def coerce(self, value: Any, where: str = "") -> Any:
        """Check type, bounds and choices of one value; return it in canonical Python form."""
        bad = lambda: ParamError(self.name, value, self.allowed(), where)  # noqa: E731
        if self.kind == "bool":
            if not isinstance(value, (bool, np.bool_)):
                raise bad()
            return bool(value)
        if self.kind == "str":
            if not isinstance(value, str):
                raise bad()
            if len(value) > MAX_STR_CHARS or "\x00" in value:
                raise ParamError(self.name, value[:40] + ("..." if len(value) > 40 else ""),
                                 f"{self.name} must be a string of at most {MAX_STR_CHARS} characters "
                                 f"without NUL (got {len(value)} characters)", where)
        elif self.kind == "array":
            return self._coerce_array(value, where)
        elif self.kind == "int":
            if isinstance(value, (bool, np.bool_)):
                raise bad()
            if isinstance(value, (float, np.floating)) and float(value).is_integer():
                value = int(value)
            if not isinstance(value, (int, np.integer)):
                raise bad()
            value = int(value)
        else:  # float
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise bad()
            value = float(value)
            if not math.isfinite(value):
                raise bad()
        if self.choices is not None and value not in self.choices:
            raise bad()
        if self.kind in ("int", "float"):
            if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
                raise bad()
            if self.high is not None and (value > self.high or (self.high_open and value == self.high)):
                raise bad()
        return value


@dataclass(frozen=True)
class Metric:
    """One output column (scalar metric or trace channel). nan_ok: NaN is a legitimate value
    (e.g. a settling time that never happens) and does not by itself mark the row diverged.

    For the report: auxiliary metrics (e.g. coordinates of a shape) are listed and drawn on demand, the
    others are the headline; inf_means / neg_inf_means / nan_means say what a non-finite value of this
    metric means (e.g. inf_means="stable up to the search limit"), shown wherever such values are counted;
    inf_at names the parameter whose value an inf stands for (the search limit, e.g. depth_max_mm): figures
    draw an inf there, marked.

    better: what a better value is, for the best rows of `sweep show` and the report (BETTER): "smaller",
    "larger", "zero" (closer to zero: a residual, an offset) or "none" (no better value: a frequency, a
    coordinate; such a metric has no best rows). The default is "none": a direction is a claim the model makes."""

    name: str
    unit: str
    doc: str = ""
    nan_ok: bool = False
    dtype: str = "float"  # "float" | "int" | "bool"
    auxiliary: bool = False
    inf_means: str = ""
    neg_inf_means: str = ""
    nan_means: str = ""
    inf_at: str = ""
    better: str = "none"

    def __post_init__(self):
        if self.better not in BETTER:
            raise TypeError(f"Metric {self.name}: better = {self.better!r}; allowed: "
                            + "; ".join(f"{k!r} ({v})" for k, v in BETTER.items()))
        if self.better != "none" and self.dtype == "bool":
            raise TypeError(f"Metric {self.name}: a bool metric ranks nothing; its better must be 'none'")


# What a better value of a metric is (Metric.better): the order of its best rows.
BETTER = {"smaller": "smaller is better", "larger": "larger is better", "zero": "closer to zero is better",
          "none": "no value is better than another"}


class Output(NamedTuple):
    """What `Program.evaluate` returns for one configuration (a pytree; vmapped by the engine).

    metrics: {name: scalar} for every declared metric.
    status: int32 scalar code from `Model.status_codes` (0 = ok), or None to let the engine decide
            (ok unless a metric that is not nan_ok is non-finite, then "diverged").
    traces: {name: array[T]} for every declared trace channel (same T for all), or None.
    """

    metrics: dict
    status: Any = None
    traces: dict | None = None


@dataclass(frozen=True)
class Program:
    """The compiled structure for one set of static parameters.

    evaluate: pure function (traced-params dict, prepared) -> Output, for ONE configuration; always called
        with two arguments, prepared = None when the program has no prepare step.
    bytes_per_config: rough device-memory need of one configuration while evaluating (for chunk sizing).
    max_chunk (optional): the most configurations one evaluation may take, where the implementation has a
        known limit (chunks are sized at most this; a larger --chunk is refused, naming it).
    shared / prepare (optional): work that depends only on the traced parameters named in `shared`
        (e.g. robot posture) is done once per distinct combination in a chunk instead of once per row:
        the engine calls `prepare({name: value for name in shared}) -> pytree` on the distinct
        combinations (vmapped), gathers the result back to the rows, and calls
        `evaluate(traced, prepared)` with the row's slice of that pytree.
    """

    evaluate: Callable[..., Output]
    bytes_per_config: int = 1 << 16
    shared: tuple[str, ...] = ()
    prepare: Callable[[Mapping[str, Any]], Any] | None = None
    info: Mapping[str, Any] = field(default_factory=dict)
    max_chunk: int | None = None


class Model(Protocol):
    """Everything the engine reads or calls on a model; `ModelBase` is one implementation, any object
    with these members is another (see MODEL_MEMBERS and `missing_members`)."""

    name: str
    description: str
    params: Sequence[Param]
    metrics: Sequence[Metric]
    traces: Sequence[Metric]
    status_codes: Mapping[int, str]
    time_trace: str | None

    @property
    def static_names(self) -> tuple[str, ...]:
        """Names of the static (structural) parameters, in declaration order."""

    @property
    def traced_names(self) -> tuple[str, ...]:
        """Names of the traced (numeric) parameters, in declaration order."""

    def param(self, name: str) -> Param:
        """The Param called `name`; KeyError for any other name."""

    def check(self, table) -> None:
        """Cross-field checks over the resolved configuration table (a pandas DataFrame with one
        column per parameter). Raise ParamError naming field, value and allowed range."""

    def plan_warnings(self, table) -> list[str]:
        """Traps in a valid configuration table for `sweep plan`: one sentence each."""

    def build(self, static: Mapping[str, Any]) -> Program:
        """Build the program for one combination of static parameters."""

    def figure_functions(self) -> Mapping[str, Callable]:
        """{short name: fn(out_dir, metrics, traces) -> [paths]}; empty for a model without figures."""


class TuneHooks(Protocol):
    """Optional members of a model that `sweep tune`'s steady objective reads with getattr
    (sweep/tune/steady.py, designs.py); a model without them has no baseline designs of its own and its
    design outputs store no command or condition trace. Any of them may be left out (TUNE_HOOKS)."""

    tune_baseline_names: Sequence[str]
    """The baseline designs a study's `[tune] baselines` may name (the tether: step, ramp, zv, zvd)."""

    tune_command_trace: str
    """The trace channel of a design's command (the tether: its reference speed, flight_ref_m_s)."""

    tune_condition_trace: str
    """The trace channel of the condition a design meets (the tether: the wind, wind_m_s)."""

    def tune_baselines(self, names: Sequence[str], traced: Mapping[str, Any], simulate: Callable,
                       channel: str) -> tuple[dict, dict]:
        """({label: traced values} of the named baseline designs, {label: measured facts}) at the nominal
        traced values; `simulate(traced) -> traces` runs one configuration."""


TUNE_HOOKS = ("tune_baseline_names", "tune_baselines", "tune_command_trace", "tune_condition_trace")


MODEL_MEMBERS = ("name", "description", "params", "metrics", "traces", "status_codes", "time_trace",
                 "static_names", "traced_names", "param", "check", "plan_warnings", "build", "figure_functions")
_METHODS = ("param", "check", "plan_warnings", "build", "figure_functions")


def missing_members(obj) -> list[str]:
    """The members of the Model interface that `obj` lacks (a method that is not callable counts as missing)."""
    missing = [m for m in MODEL_MEMBERS if not hasattr(obj, m)]
    return missing + [m for m in _METHODS if m not in missing and not callable(getattr(obj, m))]


# The engine's label for a row whose model reported status 0 while a metric that is not nan_ok is non-finite.
DIVERGED = "diverged"
DEFAULT_STATUS = {0: "ok", 1: DIVERGED}


class ModelBase:
    """Convenience base: defaults for the optional parts of the interface."""

    name = ""
    description = ""
    params: Sequence[Param] = ()
    metrics: Sequence[Metric] = ()
    traces: Sequence[Metric] = ()
    status_codes: Mapping[int, str] = DEFAULT_STATUS
    time_trace: str | None = None
    figures_module: str | None = None

    def figure_functions(self) -> dict[str, Callable]:
        """The model's figure registry: {short name: fn(out_dir, metrics, traces) -> [paths]}."""
        if not self.figures_module:
            return {}
        package = sys.modules[type(self).__module__].__package__
        registry = getattr(importlib.import_module(f".{self.figures_module}", package), "FIGURES", None)
        if not isinstance(registry, Mapping) or not all(callable(f) for f in registry.values()):
            raise TypeError(f"model {self.name!r}: {package}.{self.figures_module}.FIGURES must be a dict of "
                            f"short name -> figure function")
        return dict(registry)

    def check(self, table) -> None:  # noqa: D401 - default: nothing to cross-check
        return None

    def plan_warnings(self, table) -> list[str]:
        """Traps in a valid configuration table that `sweep plan` should point out (e.g. an averaging
        window longer than the run): one sentence each, naming the parameter and the value."""
        return []

    def build(self, static: Mapping[str, Any]) -> Program:
        raise NotImplementedError

    def param(self, name: str) -> Param:
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)

    @property
    def static_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params if p.static)

    @property
    def traced_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params if not p.static)
