"""Read a TOML study file into a validated `Study` (data only; nothing in it is executed)."""
from __future__ import annotations

import contextlib
import difflib
import hashlib
import io
import json
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import registry
from ..model import Model, ParamError

from ..errors import InputError, shorten_value, shown_value, whole_number
from .overrides import apply_overrides, check_key_parts

TOP_KEYS = {"model", "name", "description", "fixed", "grid", "cases", "sample", "output", "figures",
            "precision", "tune"}
SAMPLE_KEYS = {"method", "n", "seed", "ranges"}
SAMPLE_METHODS = ("random", "sobol", "lhs")
OUTPUT_KEYS = {"traces"}
CASE_LABEL = "case"
MAX_STUDY_BYTES = 1 << 20
MAX_DEPTH = 16  # tables and arrays inside each other; a 3-D array parameter needs 4 with its table
NAME_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,99}")  # fullmatch: `$` matches before a final newline


@dataclass(frozen=True)
class Range:
    low: float | None = None
    high: float | None = None
    log: bool = False
    choices: tuple | None = None


@dataclass(frozen=True)
class Sample:
    method: str
    n: int
    seed: int
    ranges: dict[str, Range]


@dataclass
class Study:
    path: Path
    text: str
    model: Model
    name: str
    description: str = ""
    fixed: dict[str, Any] = field(default_factory=dict)
    grid: dict[str, list] = field(default_factory=dict)
    cases: list[dict[str, Any]] = field(default_factory=list)
    sample: Sample | None = None
    traces: bool | int = False
    figures: tuple[str, ...] = ()
    precision: str = "float32"
    tune: dict | None = None  # the raw [tune] table, validated by sweep.tune
    raw: dict = field(default_factory=dict)  # the effective study (after overrides), as parsed
    overrides: tuple[str, ...] = ()

    @property
    def sha256(self) -> str:
        """Hash of the effective study's content (comments and layout of the file do not count)."""
        return hashlib.sha256(json.dumps(self.raw, sort_keys=True, default=str).encode()).hexdigest()


NOISE = ("Failed to import warp:", "Failed to import mujoco_warp:")


def quiet_import(fn, *args):
    """Call fn (an import of model code) without the optional-backend notices third-party packages print
    on stdout (MJX's warp probe); anything else they print is passed through."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        out = fn(*args)
    rest = [line for line in buf.getvalue().splitlines() if not line.startswith(NOISE)]
    if rest:
        print("\n".join(rest))
    return out


def did_you_mean(name: str, options) -> str:
    """' (did you mean 'x'?)' naming the closest of options to a misspelt name, or ''."""
    close = difflib.get_close_matches(name, list(options), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_keys(table: dict, allowed: set, where: str) -> None:
    """InputError at `where` for the first key of table that is not in allowed."""
    for key in table:
        if key not in allowed:
            raise InputError(f"{where}: unknown key {key!r}{did_you_mean(key, allowed)}; "
                             f"allowed keys are {sorted(allowed)}")


def _param(model, name: str, where: str):
    names = [p.name for p in model.params]
    if name not in names:
        raise InputError(f"{where}: {shown_value(name)} is not a parameter of model {model.name!r}"
                         f"{did_you_mean(name, names)}; its parameters are {names}")
    return model.param(name)


def coerce_value(model, name: str, value: Any, where: str) -> Any:
    """The value of model parameter `name` in canonical form; InputError at `where` if it is not allowed."""
    p = _param(model, name, where)
    try:
        return p.coerce(value)
    except ParamError as e:
        raise InputError(shorten_value(f"{where}: {e}", value)) from None


def as_study(source, overrides=None) -> Study:
    """A Study from a path, a dict (the TOML structure) or a Study, with overrides applied."""
    if isinstance(source, Study):
        if not overrides:
            return source
        study = build_study(apply_overrides(source.raw, overrides), source.text, source.path)
    elif isinstance(source, dict):
        if _depth(source) > MAX_DEPTH:  # also ends a circular dict (it is infinitely deep)
            raise InputError(f"<dict>: tables or arrays are nested more than {MAX_DEPTH} deep (or the dict "
                             f"contains itself)")
        _check_keys_are_strings(source)
        text = json.dumps(source, sort_keys=True, default=str)
        study = build_study(apply_overrides(source, overrides), text, Path("<dict>"))
    elif isinstance(source, (str, Path)):
        study = load_study(source, overrides)
    else:
        raise InputError(f"study = {type(source).__name__}: give a path to a .toml file, a dict or a Study")
    study.overrides = tuple(overrides or ())
    return study


def _check_keys_are_strings(obj) -> None:
    """A study dict is the TOML structure: every key of every table is a string."""
    stack = [(obj, "")]
    while stack:
        o, where = stack.pop()
        if isinstance(o, dict):
            for k, v in o.items():
                if not isinstance(k, str):
                    raise InputError(f"<dict>: the key {str(k)[:40]!r} ({type(k).__name__}) "
                                     f"{'of [' + where + '] ' if where else ''}is not a string; a study's keys "
                                     f"are strings, as in a TOML file")
                stack.append((v, f"{where}.{k}" if where else k))
        elif isinstance(o, list):
            stack += [(v, where) for v in o]


def read_limited(path: Path, limit: int) -> bytes:
    """At most limit + 1 bytes of path: a regular file, a device (/dev/zero) or a pipe alike."""
    with open(path, "rb") as f:
        return f.read(limit + 1)


def load_study(path: str | Path, overrides=None) -> Study:
    if "\x00" in str(path):
        raise InputError(f"study file {str(path)!r}: the path contains a NUL character")
    path = Path(path)
    try:
        data = read_limited(path, MAX_STUDY_BYTES)
        if len(data) > MAX_STUDY_BYTES:
            size = path.stat().st_size if path.is_file() else None
            raise InputError(f"study file {str(path)!r} is {f'{size:,} bytes' if size else 'longer than that'}; "
                             f"a study is at most {MAX_STUDY_BYTES:,} bytes (sample large spaces with [sample] "
                             f"instead of listing them)")
        text = data.decode()
    except FileNotFoundError:
        raise InputError(f"study file {str(path)!r} does not exist") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"study file {str(path)!r} cannot be read ({e.__class__.__name__}: {e})") from None
    study = parse_study(text, path, overrides)
    study.overrides = tuple(overrides or ())
    return study


def _depth(obj) -> int:
    """Nesting depth of tables and arrays, without recursion."""
    deepest, stack = 0, [(obj, 0)]
    while stack:
        o, d = stack.pop()
        deepest = max(deepest, d)
        if d > MAX_DEPTH:
            break
        if isinstance(o, dict):
            stack += [(v, d + 1) for v in o.values()]
        elif isinstance(o, list):
            stack += [(v, d + 1) for v in o]
    return deepest


def parse_toml(text: str, src: str) -> dict:
    if len(text.encode()) > MAX_STUDY_BYTES:
        raise InputError(f"{src}: the study is {len(text.encode()):,} bytes; a study is at most "
                         f"{MAX_STUDY_BYTES:,} bytes")
    check_key_parts(text, src)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{src} is not valid TOML: {e}") from None
    except RecursionError:
        raise InputError(f"{src}: tables or arrays are nested too deeply (the limit is {MAX_DEPTH})") from None
    except ValueError as e:  # an integer of more digits than Python converts (4,300)
        raise InputError(f"{src}: a value cannot be read ({str(e)[:80]})") from None
    if _depth(raw) > MAX_DEPTH:
        raise InputError(f"{src}: tables or arrays are nested more than {MAX_DEPTH} deep")
    return raw


def check_name(name, src: str, from_file: bool) -> str:
    """A study name is a plain file name: it becomes the folder results/<name>."""
    if isinstance(name, str) and NAME_RE.fullmatch(name) and name not in (".", ".."):
        return name
    shown = repr(name)[:60] + ("..." if len(repr(name)) > 60 else "")
    hint = (f"the file name {shown} cannot be used as the study name; set name = \"...\" in the file"
            if from_file else f"name = {shown} is not a plain file name")
    raise InputError(f"{src}: {hint} (letters, digits, '_', '.', '-', at most 100 characters, not starting "
                     f"with '.' or '-'; it names the folder results/<name>, use --out for another place)")


def parse_study(text: str, path: Path = Path("<string>"), overrides=None) -> Study:
    src = str(path)
    raw = apply_overrides(parse_toml(text, src), overrides)
    return build_study(raw, text, path)


def build_study(raw: dict, text: str, path: Path) -> Study:
    src = str(path)
    check_keys(raw, TOP_KEYS, src)
    model = _model_of(raw, src)
    study = Study(path=path, text=text, model=model, name=_name_of(raw, path, src),
                  description=_description_of(raw, src), raw=raw)
    claim = _Claims(src)
    study.fixed = _parse_fixed(model, raw.get("fixed", {}), src, claim)
    study.grid = _parse_grid(model, raw.get("grid", {}), src, claim)
    study.cases = _parse_cases(model, raw.get("cases", []), src, claim)
    if "sample" in raw:
        study.sample = _parse_sample(model, raw["sample"], src, claim)
    study.traces = _parse_output(raw.get("output", {}), src)
    study.figures = _parse_figures(model, raw.get("figures"), src)
    precision = raw.get("precision", "float32")
    if precision not in ("float32", "float64"):
        raise InputError(f"{src}: precision = {precision!r} must be 'float32' or 'float64'")
    study.precision = precision
    if "tune" in raw:
        if not isinstance(raw["tune"], dict):
            raise InputError(f"{src}: [tune] must be a table")
        study.tune = raw["tune"]
    return study


def _model_of(raw: dict, src: str):
    if "model" not in raw:
        raise InputError(f"{src}: the key `model` is required; available models are {registry.available()}")
    try:
        return quiet_import(registry.get_model, raw["model"])
    except ParamError as e:
        raise InputError(f"{src}: {e}") from None


def _name_of(raw: dict, path: Path, src: str) -> str:
    if "name" in raw:
        return check_name(raw["name"], src, False)
    if src.startswith("<"):  # a study given as text or a dict has no file name: named by its content, so two
        # different unnamed studies never share (and grow into each other's) results/<name>
        digest = hashlib.sha256(json.dumps(raw, sort_keys=True, default=str).encode()).hexdigest()
        return f"study-{digest[:12]}"
    return check_name(path.stem, src, True)


def _description_of(raw: dict, src: str) -> str:
    description = raw.get("description", "")
    if not isinstance(description, str) or len(description) > 4000:
        raise InputError(f"{src}: description must be a string of at most 4000 characters")
    return description


class _Claims:
    """Each parameter may be given in one section only: claim(name, section) says which."""

    def __init__(self, src: str):
        self.src, self.seen = src, {}

    def __call__(self, name: str, section: str) -> None:
        if name in self.seen and self.seen[name] != section:
            raise InputError(f"{self.src}: parameter {name!r} appears in both [{self.seen[name]}] and "
                             f"[{section}]; give each parameter in one place only")
        self.seen[name] = section


def _parse_fixed(model, fixed, src: str, claim: _Claims) -> dict:
    if not isinstance(fixed, dict):
        raise InputError(f"{src}: [fixed] must be a table of parameter = value")
    out = {}
    for k, v in fixed.items():
        out[k] = coerce_value(model, k, v, f"{src} [fixed]")
        claim(k, "fixed")
    return out


def _parse_grid(model, grid, src: str, claim: _Claims) -> dict:
    if not isinstance(grid, dict):
        raise InputError(f"{src}: [grid] must be a table of parameter = [values]")
    out = {}
    for k, vals in grid.items():
        _param(model, k, f"{src} [grid]")
        if not isinstance(vals, list):
            raise InputError(f"{src} [grid]: {k} = {vals!r} must be a list of values to sweep")
        if not vals:
            raise InputError(f"{src} [grid]: {k} = [] is empty, so the sweep would have no rows; "
                             f"give at least one value")
        out[k] = [coerce_value(model, k, v, f"{src} [grid]") for v in vals]
        seen_vals = {}
        for i, v in enumerate(out[k]):
            key = repr(v)
            if key in seen_vals:
                raise InputError(f"{src} [grid]: {k} lists {v!r} twice (positions {seen_vals[key] + 1} and "
                                 f"{i + 1}); every configuration must be distinct, remove the duplicate")
            seen_vals[key] = i
        claim(k, "grid")
    return out


def _parse_cases(model, cases, src: str, claim: _Claims) -> list:
    if not isinstance(cases, list) or not all(isinstance(c, dict) for c in cases):
        raise InputError(f"{src}: cases must be given as [[cases]] tables")
    out = []
    for i, case in enumerate(cases):
        where = f"{src} [[cases]] #{i + 1}"
        row = {}
        for k, v in case.items():
            if k == CASE_LABEL:
                if not isinstance(v, str):
                    raise InputError(f"{where}: case = {v!r} must be a string label")
                row[k] = v
                continue
            row[k] = coerce_value(model, k, v, where)
            claim(k, "cases")
        out.append(row)
    return out


def _parse_output(out, src: str):
    """[output] traces: true, false or a number of rows."""
    if not isinstance(out, dict):
        raise InputError(f"{src}: [output] must be a table")
    check_keys(out, OUTPUT_KEYS, f"{src} [output]")
    traces = out.get("traces", False)
    if isinstance(traces, bool) or (isinstance(traces, int) and traces >= 0):
        return traces
    raise InputError(f"{src} [output]: traces = {traces!r} must be true, false or a number of rows >= 0")


def _parse_figures(model, figures, src: str) -> tuple[str, ...]:
    """Short names from the model's own registry (models/<name>/figures.py: FIGURES); nothing is imported
    or called by name from the study."""
    if figures is None:
        return ()
    names = [figures] if isinstance(figures, str) else figures
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise InputError(f"{src}: figures = {str(figures)[:60]!r} must be a figure name or a list of them")
    registry = model.figure_functions()
    for n in names:
        if n not in registry:
            avail = sorted(registry) or "none (the model declares no figures)"
            raise InputError(f"{src}: figures = {n[:60]!r} is not a figure of model {model.name!r}"
                             f"{did_you_mean(n, registry)}; its figures are {avail} (figures are named, never "
                             f"imported from a study)")
    return tuple(dict.fromkeys(names))


def _parse_sample(model, sample, src: str, claim) -> Sample:
    where = f"{src} [sample]"
    if not isinstance(sample, dict):
        raise InputError(f"{where} must be a table")
    check_keys(sample, SAMPLE_KEYS, where)
    method = sample.get("method", "random")
    if method not in SAMPLE_METHODS:
        raise InputError(f"{where}: method = {method!r} must be one of {list(SAMPLE_METHODS)}")
    n = whole_number(sample.get("n"), f"{where}: n", meaning="the number of sampled rows")
    seed = whole_number(sample.get("seed", 0), f"{where}: seed", low=0)
    ranges_raw = sample.get("ranges", {})
    if not isinstance(ranges_raw, dict) or not ranges_raw:
        raise InputError(f"{where}: [sample.ranges] must name at least one parameter, "
                         f"e.g. damping = [1.0, 40.0] or damping = {{ low = 1.0, high = 40.0, log = true }}")
    ranges = {}
    for k, spec in ranges_raw.items():
        w = f"{src} [sample.ranges]"
        p = _param(model, k, w)
        claim(k, "sample")
        if isinstance(spec, dict) and "choices" in spec:
            choices = spec["choices"]
            if not isinstance(choices, list) or not choices:
                raise InputError(f"{w}: {k}.choices = {choices!r} must be a non-empty list")
            ranges[k] = Range(choices=tuple(coerce_value(model, k, c, w) for c in choices))
            continue
        if p.kind not in ("float", "int"):
            raise InputError(f"{w}: {k} is a {p.kind} parameter; sample it with {{ choices = [...] }}")
        if isinstance(spec, list) and len(spec) == 2:
            lo, hi, log = spec[0], spec[1], False
        elif isinstance(spec, dict) and {"low", "high"} <= set(spec) and set(spec) <= {"low", "high", "log"}:
            lo, hi, log = spec["low"], spec["high"], spec.get("log", False)
        else:
            raise InputError(f"{w}: {k} = {spec!r} must be [low, high] or {{ low = ., high = ., log = true }}")
        lo, hi = coerce_value(model, k, lo, w), coerce_value(model, k, hi, w)
        if not lo <= hi:
            raise InputError(f"{w}: {k} = [{lo!r}, {hi!r}]: low must not exceed high")
        if not isinstance(log, bool):
            raise InputError(f"{w}: {k}.log = {log!r} must be true or false")
        if log and lo <= 0:
            raise InputError(f"{w}: {k} low = {lo!r} must be > 0 for a log-scale range")
        ranges[k] = Range(low=lo, high=hi, log=log)
    return Sample(method=method, n=n, seed=seed, ranges=ranges)
