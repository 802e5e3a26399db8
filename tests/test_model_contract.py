"""The parameter contract every registered model keeps (one copy for all models; model tests check only
what is specific to their model): declarations the engine relies on, defaults that pass their own checks,
and a ParamError naming the field for every out-of-range or wrong-kind value, before any compute."""
import math

import pandas as pd
import pytest

from sweep import registry
from sweep.model import Metric, Param, ParamError, Program, missing_members

MODELS = registry.available()
RESERVED = {"config_id", "row", "status", "case", "step"}  # columns the engine adds to the tables


@pytest.fixture(scope="module", params=MODELS)
def model(request):
    return registry.get_model(request.param)


def defaults_table(model) -> pd.DataFrame:
    return pd.DataFrame([{p.name: p.default for p in model.params}])


def test_the_builtin_models_are_registered():
    assert {"chatter", "lobes", "oscillator", "tether"} <= set(MODELS)


def test_interface_is_complete(model):
    assert missing_members(model) == []
    assert isinstance(model.name, str) and model.name and isinstance(model.description, str)
    assert all(isinstance(p, Param) for p in model.params)
    assert all(isinstance(m, Metric) for m in (*model.metrics, *model.traces))
    assert model.static_names == tuple(p.name for p in model.params if p.static)
    assert model.traced_names == tuple(p.name for p in model.params if not p.static)
    for p in model.params:
        assert model.param(p.name) is p
    with pytest.raises(KeyError):
        model.param("no_such_parameter")


def test_defaults_pass_their_own_checks(model):
    for p in model.params:
        value = p.coerce(p.default)
        assert p.coerce(value) == value, p.name  # canonical form is stable
        if p.low is not None and p.high is not None:
            assert p.low < p.high or (p.low == p.high and not (p.low_open or p.high_open)), p.name
        if p.choices is not None:
            assert len(set(p.choices)) == len(p.choices) and value in p.choices, p.name
        if p.kind == "str":
            assert p.static, p.name
    model.check(defaults_table(model))
    assert isinstance(model.plan_warnings(defaults_table(model)), list)


def test_names_are_unique_and_carry_units(model):
    params = [p.name for p in model.params]
    metrics = [m.name for m in model.metrics]
    traces = [m.name for m in model.traces]
    for names in (params, metrics, traces):
        assert len(set(names)) == len(names), names
    assert not set(params) & set(metrics), "a metric column would shadow a parameter column"
    assert not (set(params) | set(metrics)) & RESERVED and not set(traces) & RESERVED
    for d in (*model.params, *model.metrics, *model.traces):
        assert isinstance(d.unit, str) and d.unit.strip(), f"{d.name} declares no unit ('-' if dimensionless)"
    for m in (*model.metrics, *model.traces):
        assert m.dtype in ("float", "int", "bool") and isinstance(m.nan_ok, bool), m.name


def test_status_codes_and_time_trace(model):
    codes = dict(model.status_codes)
    assert codes[0] == "ok"
    assert all(isinstance(k, int) and isinstance(v, str) and v for k, v in codes.items())
    assert len(set(codes.values())) == len(codes)
    if model.traces:
        assert model.time_trace in [m.name for m in model.traces]
    else:
        assert model.time_trace is None


def test_build_of_the_default_structure_returns_a_program(model):
    prog = model.build({name: model.param(name).default for name in model.static_names})
    assert isinstance(prog, Program) and callable(prog.evaluate)
    assert isinstance(prog.bytes_per_config, int) and prog.bytes_per_config > 0
    assert set(prog.shared) <= set(model.traced_names)
    assert (prog.prepare is None) == (not prog.shared)


def test_figure_registry_maps_short_names_to_functions(model):
    figs = model.figure_functions()
    assert all(isinstance(k, str) and k and callable(f) for k, f in figs.items())


def bad_values(p: Param) -> list:
    """Values outside the bounds or choices of p, and one of the wrong kind."""
    out = []
    if p.choices is not None:
        out.append(p.default + "_not_a_choice" if p.kind == "str" else max(p.choices) + 1)
    if p.kind in ("int", "float"):
        cast = int if p.kind == "int" else float
        if p.low is not None:
            out.append(cast(p.low) if p.low_open else cast(p.low - max(1, abs(p.low))))
        if p.high is not None:
            out.append(cast(p.high) if p.high_open else cast(p.high + max(1, abs(p.high))))
    out.append({"float": "1.0", "int": 2.5, "bool": "yes", "str": 3, "array": "x"}[p.kind])
    if p.kind == "float":
        out.append(math.nan)
    return out


def test_every_bad_value_is_a_param_error_naming_the_field(model):
    checked = 0
    for p in model.params:
        for v in bad_values(p):
            with pytest.raises(ParamError) as e:
                p.coerce(v)
            assert e.value.field_name == p.name and p.name in str(e.value), (p.name, v)
            checked += 1
    assert checked >= len(model.params)


def test_the_tune_hooks_a_model_has_are_of_the_declared_kind(model):
    """The optional members of sweep.model.TuneHooks, where a model has them: baseline names are strings, the
    command and condition traces are trace channels of the model, tune_baselines is callable and comes with
    its names."""
    from sweep.model import TUNE_HOOKS

    has = {h for h in TUNE_HOOKS if hasattr(model, h)}
    if "tune_baseline_names" in has:
        names = model.tune_baseline_names
        assert len(names) and all(isinstance(n, str) and n for n in names), names
    if "tune_baselines" in has:
        assert callable(model.tune_baselines) and "tune_baseline_names" in has
    channels = {m.name for m in model.traces}
    for h in ("tune_command_trace", "tune_condition_trace"):
        if h in has:
            assert getattr(model, h) in channels, (h, getattr(model, h), sorted(channels))


def test_metrics_declare_what_better_is_and_where_an_inf_is_drawn(model):
    from sweep.model import BETTER

    params = {p.name for p in model.params}
    for m in model.metrics:
        assert m.better in BETTER, m.name
        assert m.better == "none" or m.dtype != "bool", f"{m.name}: a bool metric ranks nothing"
        assert not m.inf_at or m.inf_at in params, f"{m.name}: inf_at {m.inf_at!r} is no parameter"


def test_every_builtin_metric_declares_better_explicitly():
    """A direction is a claim: every metric a built-in model declares says it (better=...), "none" included."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "models"
    for name in ("chatter", "lobes", "oscillator", "tether"):
        names = {m.name for m in registry.get_model(name).metrics}
        src = (root / name / "__init__.py").read_text()
        tree = ast.parse(src)
        in_traces = {id(c) for a in ast.walk(tree) if isinstance(a, ast.Assign) and any(
            getattr(t, "id", "").lower() == "traces" for t in a.targets) for c in ast.walk(a.value)}
        calls = [c for c in ast.walk(tree) if isinstance(c, ast.Call) and getattr(c.func, "id", "") == "Metric"
                 and id(c) not in in_traces]
        for c in calls:
            first = ast.get_source_segment(src, c.args[0])
            label = first.strip('"')
            if label in names or first.startswith("f"):  # a metric (f-strings: the shape / joint families)
                if first.startswith("f") and not any(n for n in names if n.startswith(label.split("{")[0])):
                    continue
                assert any(k.arg == "better" for k in c.keywords), f"{name}: Metric {first} declares no better"


def test_metric_docs_name_the_settings_not_their_default_values(model):
    """A metric's doc must hold for every setting: "the last final_window_s", never "the last 5 s" (the
    default), which a run with final_window_s = 1 contradicts."""
    import re

    for p in model.params:
        if p.kind not in ("float", "int") or not p.unit or p.unit == "-":
            continue
        said = re.compile(rf"(?<![\d.]){re.escape(f'{p.default:g}')} ?{re.escape(p.unit)}\b")
        for m in model.metrics:
            assert not said.search(m.doc), f"{m.name}: doc {m.doc!r} states {p.name}'s default ({p.default} {p.unit})"
