"""sweep tune, model-agnostic parts, on the analytic oscillator: recovery of known parameters, gradient vs
finite difference, file targets, the settle optimum against a closed-form search, the optax step (skip of
non-finite steps, bounds), the [tune] table, bad input. (The tether's own tuning tests are in
test_tune_tether.py.) Measured errors are quoted where a tolerance is set (CPU, float32)."""
import copy
import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from browser import attributes, chromium, render_dom, rendered
from sweep.cli import main
from sweep.errors import InputError
from sweep.model import Metric, ModelBase, Param
from sweep.input.space import expand
from sweep.input.study import Study, load_study, parse_study
from sweep.tune import OBJECTIVES, Objective, StepInputs, TuneSpec, parse_tune, tune
from sweep.tune.optimise import make_optimizer, make_step
from sweep.tune.run import prepare

BASE = """
model = "oscillator"
[fixed]
omega_rad_s = 2.0
duration_s = 6.0
n_steps = 300
"""
TUNE = BASE + """
[tune]
learning_rate = 0.1
steps = 60
restarts = 3
channels = ["x_m"]
target = { zeta = 0.3 }
[tune.params]
zeta = { init = 0.05, low = 0.01, high = 2.0 }
"""


def test_fit_recovers_the_target_parameter(write_study, tmp_path):
    hist = tune(write_study(TUNE), tmp_path / "o", progress=False)
    best = json.loads((tmp_path / "o" / "best.json").read_text())
    assert abs(best["best"]["zeta"] - 0.3) < 5e-4  # measured 1.4e-4
    assert set(hist.columns) == {"step", "restart", "zeta", "loss", "grad_norm", "skipped"}
    assert not hist["skipped"].any()
    assert len(hist) == 61 * 3 and hist.groupby("restart")["loss"].first().iloc[0] > 100 * best["best_loss"]
    assert hist.loc[(hist.step == 0) & (hist.restart == 0), "zeta"].item() == pytest.approx(0.05)
    assert (tmp_path / "o" / "figures" / "fit.png").stat().st_size > 1000
    assert (tmp_path / "o" / "figures" / "loss.png").stat().st_size > 1000
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "o" / "history.parquet"), hist)


def test_gradient_matches_central_difference(write_study):
    """The gradient out of the tune's compiled step against central differences of its loss, with the five
    evaluations (u, u ± h e_i) as five restarts of one call."""
    text = TUNE.replace("[tune.params]\nzeta", "[tune.params]\nomega_rad_s = { init = 1.7, low = 0.5, high = 5.0 }\nzeta") \
        .replace("omega_rad_s = 2.0\n", "").replace("restarts = 3", "restarts = 5")
    study = load_study(write_study(text))
    spec = parse_tune(study)
    search, *_ = prepare(study, spec, expand(study))
    u = np.asarray(search.obj.to_u(np.asarray([1.7, 0.12], np.float32)))
    h = 1e-2
    rows = np.stack([u, u + h * np.eye(2)[0], u - h * np.eye(2)[0], u + h * np.eye(2)[1], u - h * np.eye(2)[1]])
    out = search.at(rows)
    loss, g = np.asarray(out.loss, float), np.asarray(out.grad)[0]
    fd = [(loss[1] - loss[2]) / (2 * h), (loss[3] - loss[4]) / (2 * h)]
    np.testing.assert_allclose(g, fd, rtol=1e-3)  # measured 3.6e-4 and 1.8e-5 (the difference's truncation)
    assert np.all(np.abs(g) > 1e-3)


THREE = TUNE.replace("[tune.params]\nzeta", "[tune.params]\nomega_rad_s = { init = 1.7, low = 0.5, high = 5.0 }\n"
                     "x0_m = { init = 0.8, low = 0.1, high = 3.0 }\nzeta").replace("omega_rad_s = 2.0\n", "")


@pytest.mark.parametrize("tuned", [1, 3])
def test_forward_and_reverse_gradients_agree(write_study, tuned):
    """The tune's step in forward mode (a jvp per tuned number, one primal) and in reverse mode give the same
    loss, gradient and traces, for one tuned number (one jvp) and three (vmapped jvps); "auto" is forward
    for up to FORWARD_MAX_NUMBERS tuned numbers and reverse above."""
    from sweep.tune.optimise import Search
    from sweep.tune.objective import make_objective
    from sweep.tune.spec import FORWARD_MAX_NUMBERS

    text = TUNE if tuned == 1 else THREE
    outs = {}
    for mode in ("forward", "reverse", "auto"):
        study = load_study(write_study(text), [f"tune.gradient={mode}"])
        spec = parse_tune(study)
        assert len(spec.names) == tuned and spec.gradient == mode
        search = Search(spec, make_objective(study, spec, expand(study)))
        assert search.gradient == (mode if mode != "auto" else
                                   "forward" if tuned <= FORWARD_MAX_NUMBERS else "reverse")
        # the target at other parameters than the start, so that the loss and the gradient are not zero
        search.obj = search.obj.with_data(target={"x_m": search.at(search.u0 + 0.2).traces["x_m"][0]},
                                          mask=np.ones_like(search.obj.inputs.data["mask"]))
        outs[mode] = search.at(search.u0)
    fwd, rev = outs["forward"], outs["reverse"]
    assert np.all(np.abs(np.asarray(rev.grad)) > 1e-3)
    np.testing.assert_allclose(np.asarray(fwd.loss), np.asarray(rev.loss), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(fwd.grad), np.asarray(rev.grad), rtol=1e-5)  # measured 4.5e-7 (one), 2.1e-6 (three)
    np.testing.assert_array_equal(np.asarray(fwd.traces["x_m"]), np.asarray(rev.traces["x_m"]))
    np.testing.assert_array_equal(np.asarray(outs["auto"].grad),
                                  np.asarray(outs["forward" if tuned <= FORWARD_MAX_NUMBERS else "reverse"].grad))


def test_target_file(write_study, tmp_path):
    """The target is the closed form at zeta 0.4 on 121 samples; the model is RK4 on 301 samples."""
    from sweep_models.oscillator import exact_position
    t = np.linspace(0, 6, 121)
    pd.DataFrame({"t_s": t, "x_m": np.asarray(exact_position(2.0, 0.4, 1.0, t))}).to_csv(tmp_path / "meas.csv",
                                                                                          index=False)
    text = TUNE.replace("target = { zeta = 0.3 }", 'target = "meas.csv"')
    tune(write_study(text), tmp_path / "o", progress=False)
    best = json.loads((tmp_path / "o" / "best.json").read_text())
    assert abs(best["best"]["zeta"] - 0.4) < 4e-4  # measured 8.2e-5


@pytest.mark.parametrize("change, message", [
    (("zeta = { init", "zetta = { init"), ["zetta", "did you mean 'zeta'"]),
    (("zeta = { init", "n_steps = 5\nzeta = { init"), ["n_steps", "static", "cannot be tuned"]),
    (("init = 0.05", "init = 5.0"), ["init = 5.0", "outside its bounds", "[0.01, 2.0]"]),
    (("low = 0.01", "low = 3.0"), ["low = 3.0", "below high"]),
    (('target = { zeta = 0.3 }', 'target = "nofile.csv"'), ["nofile.csv", "not found"]),
    (('target = { zeta = 0.3 }', 'target = { n_steps = 100 }'), ["target sets ['n_steps']", "static"]),
    (('target = { zeta = 0.3 }', 'target = { zeta = 30.0 }'), ["target", "zeta = 30.0", "[-10.0, 10.0]"]),
    (('channels = ["x_m"]', 'channels = ["pitch_deg"]'), ["channels", "x_m"]),
    (('channels = ["x_m"]', 'channels = ["t_s"]'), ["channels = ['t_s']", "['x_m']"]),
    (('learning_rate = 0.1', 'optimizer = "newton"'), ["optimizer", "newton"]),
    (('steps = 60', 'steps = 0'), ["steps = 0", "must be an integer from 1 to 1,000,000"]),
    (('steps = 60', 'steps = 1000000000'), ["steps = 1000000000", "from 1 to 1,000,000"]),
    (('learning_rate = 0.1', 'optimizer = "__init__"'), ["optimizer = '__init__'", "must be one of", "adabelief, adadelta"]),
    (('learning_rate = 0.1', 'optimizer = "chain"'), ["optimizer = 'chain'", "must be one of"]),
    (('learning_rate = 0.1', 'optimizer = "__class__"'), ["optimizer = '__class__'", "must be one of"]),
    (('learning_rate = 0.1', 'optimizer = "adamm"'), ["optimizer = 'adamm'", "did you mean 'adam'"]),
    (('learning_rate = 0.1', 'optimizer = 3'), ["optimizer = 3", "must be one of"]),
    (('restarts = 3', 'seed = -1'), ["seed = -1", "must be an integer from 0 to 4,294,967,295"]),
    (('restarts = 3', 'seed = 1e3'), ["seed = 1000.0", "an integer"]),
    (('restarts = 3', 'restarts = 100000000'), ["restarts = 100000000", "must be an integer from 1 to 1,024"]),
    (('restarts = 3', 'restarts = 0'), ["restarts = 0", "from 1 to 1,024"]),
    (('steps = 60', 'stepz = 60'), ["unknown key 'stepz'", "did you mean 'steps'"]),
    (('steps = 60', 'steps = 60\ngradient = "backward"'), ["gradient = 'backward'", "['auto', 'forward', 'reverse']"]),
])
def test_bad_tune_input(capsys, write_study, tmp_path, change, message):
    text = TUNE.replace(*change)
    assert text != TUNE
    rc = main(["tune", str(write_study(text)), "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err, err
    for m in message:
        assert m in err, (m, err)
    assert not (tmp_path / "o").exists()


def test_the_optimizers_allowed_are_optax_factories_of_a_learning_rate():
    import inspect

    import optax

    from sweep.tune.spec import OPTIMIZERS

    for name in OPTIMIZERS:
        factory = getattr(optax, name)
        assert callable(factory) and next(iter(inspect.signature(factory).parameters)) == "learning_rate", name


def test_a_second_tune_into_the_same_out_is_refused_and_force_replaces_it(capsys, write_study, tmp_path):
    """A finished tune in --out is neither replaced by the same study nor by another one without --force (the
    message names the folder and the ways on); --force replaces it, saying so; run.log keeps both commands."""
    study, out = write_study(CLI_TUNE), tmp_path / "o"
    cmd = ["tune", str(study), "tune.steps=2", "--out", str(out), "--no-progress", "--no-figures", "--no-report"]
    assert main(cmd) == 0
    capsys.readouterr()
    before = (out / "history.parquet").read_bytes()
    for again in (cmd, [*cmd, "tune.learning_rate=0.2"]):
        assert main(again) == 2
        err = capsys.readouterr().err
        assert f"output directory {str(out)!r} holds an earlier tune (a finished tune of" in err, err
        assert "choose another --out, or pass --force to replace it" in err and "Traceback" not in err, err
        assert (out / "history.parquet").read_bytes() == before
    assert main([*cmd, "tune.learning_rate=0.2", "--force"]) == 0
    err = capsys.readouterr().err
    assert f"tune: --force: the earlier tune in {str(out)!r} (a finished tune of another study, 3 of 3 steps) " \
           f"is replaced" in err, err
    m = json.loads((out / "manifest.json").read_text())
    assert m["state"] == "finished" and m["study"]["overrides"] == ["tune.steps=2", "tune.learning_rate=0.2"]
    log = (out / "run.log").read_text()
    assert log.count("---- sweep tune ") == 2 and log.count("tune: best zeta") == 2 and "--force" in log, log


def test_a_tune_refuses_a_folder_of_files_it_did_not_write(capsys, write_study, tmp_path):
    """best.json and history.parquet without a manifest are someone's files: a tune does not overwrite them."""
    out = tmp_path / "o"
    out.mkdir()
    (out / "best.json").write_text("{}")
    (out / "history.parquet").write_text("mine")
    assert main(["tune", str(write_study(CLI_TUNE)), "--out", str(out), "--no-progress"]) == 2
    assert "holds no manifest.json of a tune" in capsys.readouterr().err
    assert (out / "best.json").read_text() == "{}" and (out / "history.parquet").read_text() == "mine"


def test_target_file_without_columns(capsys, write_study, tmp_path):
    pd.DataFrame({"time": [0, 1], "x": [0, 1]}).to_csv(tmp_path / "bad.csv", index=False)
    rc = main(["tune", str(write_study(TUNE.replace('target = { zeta = 0.3 }', 'target = "bad.csv"'))),
               "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "lacks the columns ['t_s', 'x_m']" in err


def test_parse_builds_new_values_and_leaves_the_study_as_parsed():
    study = parse_study(TUNE.replace("target = { zeta = 0.3 }", "target = { zeta = 1 }"))
    raw_before = copy.deepcopy(study.raw)
    spec = parse_tune(study)
    assert spec.target == {"zeta": 1.0} and isinstance(spec.target["zeta"], float)
    assert study.raw == raw_before and isinstance(study.tune["target"]["zeta"], int)
    assert spec.names == ("zeta",) and spec.channels == ("x_m",) and spec.log.tolist() == [True]


class TimeSecond(ModelBase):
    """Traces listed with the time channel second and under another name: the default channel is the
    first trace that is not the model's time_trace."""

    name = "time_second"
    time_trace = "time_s"
    params = (Param("k", "-", 1.0, low=0.1, high=10.0),)
    traces = (Metric("x_m", "m"), Metric("time_s", "s"), Metric("v_m_s", "m/s"))


def tune_study(model, tune_table: dict) -> Study:
    return Study(path=Path("<test>"), text="", model=model, name="t", tune=tune_table)


def test_default_channel_is_the_first_trace_that_is_not_the_time_channel():
    params = {"k": {"init": 1.0, "low": 0.5, "high": 2.0}}
    spec = parse_tune(tune_study(TimeSecond(), {"target": {"k": 1.5}, "params": params}))
    assert spec.channels == ("x_m",)
    with pytest.raises(InputError, match=r"channels = \['time_s'\] .* \['x_m', 'v_m_s'\]"):
        parse_tune(tune_study(TimeSecond(), {"target": {"k": 1.5}, "channels": ["time_s"], "params": params}))


def test_target_file_columns_follow_the_time_channel(tmp_path):
    from sweep.tune import load_target_file

    pd.DataFrame({"time_s": [0.0, 0.5, 1.0], "x_m": [1.0, 0.5, 0.2]}).to_csv(tmp_path / "m.csv", index=False)
    df = load_target_file("m.csv", ("x_m",), tmp_path, "time_s")
    assert list(df.columns) == ["time_s", "x_m"] and df["x_m"].tolist() == [1.0, 0.5, 0.2]
    with pytest.raises(InputError, match=r"lacks the columns \['t_s'\]"):
        load_target_file("m.csv", ("x_m",), tmp_path, "t_s")


def test_a_model_without_time_channel_refuses_file_targets_and_settle():
    class NoTime(TimeSecond):
        time_trace = None

    params = {"k": {"init": 1.0, "low": 0.5, "high": 2.0}}
    with pytest.raises(InputError, match="declares no time channel"):
        parse_tune(tune_study(NoTime(), {"target": "m.csv", "params": params}))
    with pytest.raises(InputError, match="declares no time channel"):
        parse_tune(tune_study(NoTime(), {"objective": "settle", "params": params}))


def step_fixture(lr=0.3, steps=5):
    """A one-parameter objective in u: (u - 3)^2 below 0.5, +inf above (its gradient there is 0, finite);
    bounds [-1, 0.7]."""
    import jax.numpy as jnp

    value = lambda u, inputs: (jnp.where(u[0] > 0.5, jnp.inf, (u[0] - 3.0) ** 2), {})  # noqa: E731
    ident = lambda u: u  # noqa: E731
    inputs = StepInputs({}, {}, jnp.asarray([-1.0]), jnp.asarray([0.7]))
    obj = Objective(value, ident, ident, inputs, OBJECTIVES["fit_trace"], ())
    spec = TuneSpec(names=("u",), init=np.zeros(1), low=np.asarray([-1.0]), high=np.asarray([0.7]),
                    log=np.asarray([False]), optimizer="adam", learning_rate=lr, steps=steps, restarts=2, seed=0,
                    objective="fit_trace", channels=("y",), target=None, penalty_weight=0.0)
    return obj, make_optimizer(spec)


def test_step_skips_non_finite_losses_keeping_parameters_and_state_and_projects_into_bounds():
    import jax
    import jax.numpy as jnp

    obj, opt = step_fixture()
    step = make_step(obj, opt)
    u = jnp.asarray([[0.0], [0.45]])
    s1 = step(u, jax.vmap(opt.init)(u), obj.inputs)
    # adam's first step has length lr (2e-6 short: its float32 bias correction 1 - 0.999); restart 1
    # overshoots the bound 0.7 and is put on it
    assert s1.skipped.tolist() == [False, False]
    np.testing.assert_allclose(np.asarray(s1.u[:, 0]), [0.3, 0.7], atol=1e-5)
    assert float(s1.u[1, 0]) == np.float32(0.7)
    s2 = step(s1.u, s1.state, obj.inputs)  # restart 1 sits at 0.7 > 0.5: loss inf, gradient 0
    assert s2.skipped.tolist() == [False, True] and np.isinf(float(s2.loss[1]))
    assert float(s2.u[1, 0]) == float(s1.u[1, 0])
    for before, after in zip(jax.tree.leaves(s1.state.inner_state), jax.tree.leaves(s2.state.inner_state)):
        np.testing.assert_array_equal(np.asarray(after)[1], np.asarray(before)[1])
    s3 = step(s2.u, s2.state, obj.inputs)  # restart 0 has crossed 0.5 now
    assert float(s2.u[0, 0]) > 0.5 and s3.skipped.tolist() == [True, True]
    np.testing.assert_array_equal(np.asarray(s3.u), np.asarray(s2.u))
    for before, after in zip(jax.tree.leaves(s2.state.inner_state), jax.tree.leaves(s3.state.inner_state)):
        np.testing.assert_array_equal(np.asarray(after), np.asarray(before))


def test_non_finite_gradient_skips_the_step_and_keeps_the_state(write_study, tmp_path):
    """Restart 0 starts where the loss is non-finite (x0·exp(1.9·30·2) overflows float32): its steps are
    skipped and its parameter stays put; restart 1 (seed 0: starts at zeta -0.09) runs unskipped and its loss
    falls from 2161 to 0.0076 in 30 steps (adam's step stays small after the first, huge gradient)."""
    text = BASE.replace("omega_rad_s = 2.0", "omega_rad_s = 30.0").replace("duration_s = 6.0", "duration_s = 2.0") \
        .replace("n_steps = 300", "n_steps = 2000") + """
[tune]
learning_rate = 0.05
steps = 30
restarts = 2
seed = 0
channels = ["x_m"]
target = { zeta = 0.5 }
[tune.params]
zeta = { init = -1.9, low = -2.0, high = 1.0, log = false }
"""
    hist = tune(write_study(text), tmp_path / "o", progress=False)
    r0 = hist[hist.restart == 0]
    assert r0["skipped"].all() and (r0["zeta"] == np.float32(-1.9)).all()
    assert not np.isfinite(r0["loss"]).any()
    r1 = hist[hist.restart == 1]
    assert not r1["skipped"].any() and r1["loss"].iloc[-1] < 1e-5 * r1["loss"].iloc[0]  # measured 3.5e-6


def settle_optimum(weight: float) -> float:
    """The zeta minimising the settle loss with x from the closed form (float64, underdamped) on the same
    301 samples, by a grid search refined twice: the reference the gradient search must find."""
    t = np.linspace(0.0, 6.0, 301)
    w = 2.0

    def loss(z):
        z = np.asarray(z)[:, None]
        wd = w * np.sqrt(1.0 - z**2)
        x = np.exp(-z * w * t) * (np.cos(wd * t) + z * w / wd * np.sin(wd * t))
        return np.sum(t * x**2, axis=1) / np.sum(t) + weight * (z[:, 0] / 3.0) ** 2

    lo, hi = 0.02, 0.99
    for _ in range(3):
        grid = np.linspace(lo, hi, 1001)
        z = grid[np.argmin(loss(grid))]
        lo, hi = z - 2 * (grid[1] - grid[0]), z + 2 * (grid[1] - grid[0])
    return float(z)


def test_settle_objective_finds_the_closed_form_optimum_with_and_without_penalty(write_study, tmp_path):
    """The settle loss of x'' + 2 zeta w x' + w^2 x = 0 from x = 1 has its optimum at zeta 0.5946 without
    penalty and at 0.1509 with penalty_weight 20 (closed-form grid search above)."""
    def best(weight):
        text = BASE + f"""
[tune]
objective = "settle"
channels = ["x_m"]
settle_to = 0.0
penalty_weight = {weight}
learning_rate = 0.1
steps = 80
[tune.params]
zeta = {{ init = 0.1, low = 0.02, high = 3.0 }}
"""
        out = tmp_path / f"w{weight}"
        tune(write_study(text, f"s{weight}"), out, progress=False)
        return json.loads((out / "best.json").read_text())["best"]["zeta"]

    for weight in (0.0, 20.0):
        assert abs(best(weight) - settle_optimum(weight)) < 3e-4, weight  # measured 6e-6 and 6e-5


def test_every_restart_diverging_is_one_paragraph_not_a_traceback(capsys, write_study, tmp_path):
    """A tune whose every loss is non-finite ends with exit 2, a message saying what to change, and the
    history on disk (the run happened; the input was valid)."""
    from sweep.cli import main

    text = BASE.replace("omega_rad_s = 2.0", "omega_rad_s = 30.0").replace("duration_s = 6.0", "duration_s = 2.0") \
        .replace("n_steps = 300", "n_steps = 2000") + """
[tune]
steps = 3
restarts = 1
channels = ["x_m"]
target = { zeta = 0.5 }
[tune.params]
zeta = { init = -1.9, low = -2.0, high = -1.8, log = false }
"""
    rc = main(["tune", str(write_study(text)), "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "every loss of every restart was non-finite" in err and "Traceback" not in err
    assert (tmp_path / "o" / "history.parquet").is_file()


# ---- tune is a run like the others: overrides, manifest, show / ls / report / compare, the bar ----

CLI_TUNE = BASE.replace("[fixed]", 'name = "osc_tune"\n[fixed]') + """
[tune]
learning_rate = 0.1
steps = 30
restarts = 2
channels = ["x_m"]
target = { zeta = 0.3 }
[tune.params]
zeta = { init = 0.05, low = 0.01, high = 2.0 }
"""


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    """Two tunes through the command line with overrides (results/a: 10 steps, duration 5 s; results/b:
    learning rate 0.2), their stderr, and the study file."""
    import contextlib
    import io

    root = tmp_path_factory.mktemp("tuned")
    study = root / "osc.toml"
    study.write_text(CLI_TUNE)
    err = {}
    for name, over in (("a", ["tune.steps=10", "fixed.duration_s=5.0"]), ("b", ["tune.learning_rate=0.2"])):
        buf = io.StringIO()
        with contextlib.redirect_stderr(buf):
            rc = main(["tune", str(study), *over, "--out", str(root / "results" / name)])
        err[name] = buf.getvalue()
        assert rc == 0, err[name]
    return root, err


def test_tune_takes_overrides_and_writes_a_manifest(tuned):
    root, _ = tuned
    m = json.loads((root / "results" / "a" / "manifest.json").read_text())
    assert m["kind"] == "tune" and m["state"] == "finished" and m["steps_done"] == 11
    assert m["study"]["overrides"] == ["tune.steps=10", "fixed.duration_s=5.0"]
    assert m["study"]["effective"]["tune"]["steps"] == 10 and m["study"]["effective"]["fixed"]["duration_s"] == 5.0
    assert m["timing"]["programs"] == 1 and {"trace_s", "compile_s", "run_s", "wall_s"} <= set(m["timing"])
    assert {f: m["files"][f]["rows"] for f in m["files"]} == {"history.parquet": 22, "traces.parquet": 3 * 301}
    hist = pd.read_parquet(root / "results" / "a" / "history.parquet")
    assert len(hist) == 11 * 2 and m["result"]["best_loss"] == hist["loss"].min()
    traces = pd.read_parquet(root / "results" / "a" / "traces.parquet")
    assert set(traces["curve"]) == {"initial", "best", "target"} and traces["t_s"].max() == pytest.approx(5.0)
    assert sorted(m["figures"]) == ["fit.png", "loss.png", "path.png"]


def test_show_ls_report_and_compare_read_tune_outputs(capsys, tuned):
    import sweep

    root, _ = tuned
    a, b = root / "results" / "a", root / "results" / "b"
    assert main(["show", str(a)]) == 0
    out = capsys.readouterr().out
    assert "with tune.steps=10 fixed.duration_s=5.0" in out and "result    zeta = " in out and "restarts:" in out
    assert main(["show", str(a), "--sort", "loss", "--top", "3"]) == 0
    assert "top 3 steps by loss (smallest first)" in capsys.readouterr().out
    assert main(["ls", str(root / "results")]) == 0
    listing = capsys.readouterr().out
    assert listing.count("finished (tune)") == 2 and "11/11 steps" in listing and "31/31 steps" in listing
    assert main(["report", str(a)]) == 0
    page = (a / "report.html").read_text()
    assert page.count("<img alt=") == 3 and "Parameter path" in page and "id='result'" in page
    assert main(["compare", str(a), str(b)]) == 0
    cmp = capsys.readouterr().out
    assert "tune.learning_rate: 0.1 | 0.2" in cmp and "fixed.duration_s: 5.0 | 6.0" in cmp and "best_loss" in cmp
    with pytest.raises(InputError, match="output of `sweep tune`"):
        sweep.load(a)


def test_compare_of_a_tune_and_a_sweep_is_one_paragraph(capsys, tuned, write_study, tmp_path):
    root, _ = tuned
    assert main(["run", str(write_study(BASE + "[grid]\nzeta = [0.1, 0.2]\n")), "--out", str(tmp_path / "s"),
                 "--no-progress", "--no-report", "--no-figures"]) == 0
    capsys.readouterr()
    assert main(["compare", str(root / "results" / "a"), str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert "is a tune output" in err and "compare needs two sweeps or two tunes" in err and "Traceback" not in err


def test_bar_shows_the_best_loss_so_far_and_the_current_one(tuned):
    """Restart 1 of results/a reaches its lowest loss at step 6 and rises after (adam overshoots): the
    bar's best loss is the history's minimum, its current loss the last step's."""
    import re

    root, err = tuned
    hist = pd.read_parquet(root / "results" / "a" / "history.parquet")
    last = hist[hist.step == hist.step.max()]["loss"].min()
    assert last > 1.5 * hist["loss"].min()  # the loss rose: measured 2.25e-5 after 6.29e-6
    best, current = re.findall(r"best loss ([0-9.e+-]+), this step ([0-9.e+-]+)", err["a"])[-1]
    assert float(best) == pytest.approx(hist["loss"].min(), rel=1e-3)
    assert float(current) == pytest.approx(last, rel=1e-3)


def test_loss_tracker_never_raises_the_best():
    from sweep.tune.progress import LossTracker

    t = LossTracker()
    seen = []
    for losses in ([3.0, 5.0], [2.0, np.inf], [4.0, np.nan], [np.nan, np.nan], [1.0, 7.0]):
        t.update(losses)
        seen.append((t.best, t.current))
    assert [b for b, _ in seen] == [3.0, 2.0, 2.0, 2.0, 1.0]
    assert seen[2][1] == 4.0 and np.isnan(seen[3][1]) and "this step non-finite" in (t.update([np.nan]) or t.text())


def test_numbers_are_arguments_of_the_one_program(write_study):
    """A tune that changes only numbers (learning rate, steps, start, bounds, target, a traced value of the
    configuration) lowers to the same program text: one compile serves them all (and the persistent cache
    keys on it)."""
    import hashlib

    from sweep.tune.optimise import Search
    from sweep.tune.objective import make_objective

    def program_hash(text):
        study = load_study(write_study(text))
        spec = parse_tune(study)
        search = Search(spec, make_objective(study, spec, expand(study)))
        return hashlib.sha256(search.step.lower(search.u0, search.state0, search.obj.inputs).as_text().encode()).hexdigest()

    base = program_hash(TUNE)
    changed = (TUNE.replace("learning_rate = 0.1", "learning_rate = 0.3").replace("steps = 60", "steps = 7")
               .replace("init = 0.05, low = 0.01", "init = 0.5, low = 0.02").replace("zeta = 0.3 }", "zeta = 0.7 }")
               .replace("omega_rad_s = 2.0", "omega_rad_s = 3.0"))
    assert all(x in changed for x in ("learning_rate = 0.3", "steps = 7", "init = 0.5, low = 0.02", "zeta = 0.7 }",
                                      "omega_rad_s = 3.0"))
    assert program_hash(changed) == base
    assert program_hash(TUNE.replace("restarts = 3", "restarts = 2")) != base  # the restarts are structure


def test_xla_alarm_is_kept_off_the_terminal(capfd):
    """XLA's C++ log writes to file descriptor 2; its slow-compile alarm is kept (for the manifest), every
    other line passes."""
    import os

    from sweep.tune.xla_log import XlaMessages

    alarm = ("2026-08-15 06:23:03.016556: E external/xla/xla/service/slow_operation_alarm.cc:73] \n"
             "********************************\n[Compiling module jit_step] Very slow compile? If you want to file "
             "a bug, run with envvar XLA_FLAGS=--xla_dump_to=/tmp/foo and attach the results.\n"
             "********************************\n")
    took = "2026-08-15 06:24:05.368570: E external/xla/xla/service/slow_operation_alarm.cc:140] The operation took 3m2.3s\n"
    x = XlaMessages()
    with x.captured():
        os.write(2, (alarm + "W0000 something else XLA said\n" + took).encode())
    err = capfd.readouterr().err
    assert "Very slow compile" not in err and "operation took" not in err and "*****" not in err
    assert "W0000 something else XLA said" in err
    assert len(x.alarms) == 2 and "Very slow compile" in x.alarms[0] and "3m2.3s" in x.alarms[1]


@pytest.mark.parametrize("stop, at, rc, word", [("ctrl-c", 4, 130, "Ctrl-C"), ("sigterm", 3, 143, "SIGTERM")])
def test_a_stopped_tune_keeps_its_steps_and_says_so(capsys, write_study, tmp_path, monkeypatch, stop, at, rc, word):
    """Ctrl-C (a KeyboardInterrupt) or SIGTERM (signals.Stopped(15), as sweep/signals.py raises it) during the
    steps ends a tune with 130 / 143, saying how many steps are saved; show reads the stopped tune."""
    import signal

    from sweep.execute import signals
    from sweep.tune import progress

    calls = {"n": 0}
    update = progress.LossBar.update

    def stop_at(self, losses):
        calls["n"] += 1
        if calls["n"] == at:
            raise KeyboardInterrupt if stop == "ctrl-c" else signals.Stopped(signal.SIGTERM)
        update(self, losses)

    monkeypatch.setattr(progress.LossBar, "update", stop_at)
    code = main(["tune", str(write_study(CLI_TUNE)), "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == rc and f"stopped by {word}; {at} of 31 steps are saved" in err and "Traceback" not in err
    m = json.loads((tmp_path / "o" / "manifest.json").read_text())
    assert m["state"] == "stopped" and m["steps_done"] == at
    assert len(pd.read_parquet(tmp_path / "o" / "history.parquet")) == at * 2
    assert main(["show", str(tmp_path / "o")]) == 0
    assert f"stopped after {at} of 31 steps" in capsys.readouterr().out
    # the same command again (its line says so) tunes the same study afresh in that folder
    assert main(["tune", str(write_study(CLI_TUNE)), "--out", str(tmp_path / "o"), "--no-progress", "--no-figures",
                 "--no-report"]) == 0
    err = capsys.readouterr().err
    assert f"held a stopped tune of this study, {at} of 31 steps; it is tuned again from the start" in err, err
    assert json.loads((tmp_path / "o" / "manifest.json").read_text())["steps_done"] == 31


def test_overrides_reach_a_tuned_parameter_and_the_target(write_study):
    study = load_study(write_study(CLI_TUNE), ["tune.params.zeta.init=0.2", "tune.target.zeta=0.4", "tune.restarts=1"])
    spec = parse_tune(study)
    assert spec.init.tolist() == [0.2] and spec.target == {"zeta": 0.4} and spec.restarts == 1
    assert study.overrides == ("tune.params.zeta.init=0.2", "tune.target.zeta=0.4", "tune.restarts=1")
    with pytest.raises(InputError, match="zetta"):
        parse_tune(load_study(write_study(CLI_TUNE), ["tune.params.zetta.init=0.2"]))


def test_overrides_reach_the_steady_objectives_batch(write_study):
    from sweep.tune.steady import Key

    study = load_study(write_study(STEADY_OSC), ["tune.batch.n=5", "tune.batch.seed=3",
                                                 "tune.batch.ranges.omega_rad_s=[1.8, 2.2]"])
    batch = parse_tune(study).extra.batch
    assert batch.n == 5 and batch.seed == 3 and batch.ranges == {Key("omega_rad_s"): (1.8, 2.2)}
    with pytest.raises(InputError, match="omega_rad_s"):
        parse_tune(load_study(write_study(STEADY_OSC), ["tune.batch.ranges.omega_rad_s=[2.5, 1.5]"]))


@pytest.mark.parametrize("name", ["tune_damping", "tune_settle"])
def test_shipped_tune_studies_are_valid_with_the_issue_overrides(name):
    """The shipped tune studies parse, with the overrides a CPU-sized try uses (their compile is measured in
    bench/NOTES.md, "Tune compile time")."""
    study = load_study(Path(__file__).resolve().parents[1] / "studies" / f"{name}.toml",
                       ["tune.steps=5", "fixed.duration_s=2"])
    spec = parse_tune(study)
    table = expand(study)
    assert spec.steps == 5 and len(table) == 1 and bool(table["remat_steps"].iloc[0]) is True
    assert float(table["duration_s"].iloc[0]) == 2.0


STEADY_OSC = BASE.replace("[fixed]", 'name = "osc_steady"\n[fixed]').replace("omega_rad_s = 2.0\n", "") + """
[tune]
objective = "steady"
channels = ["x_m"]
steady_after_s = 3.0
overshoot_weight = 0.5
learning_rate = 0.1
steps = 3
[tune.batch]
n = 3
seed = 1
[tune.batch.ranges]
omega_rad_s = [1.5, 2.5]
[tune.params]
zeta = { init = 0.05, low = 0.01, high = 2.0 }
"""


def _steady_reference(obj, spec, u, data):
    """The steady loss as steady.batch_loss computes it (its own vmap over the batch), at u and data."""
    import jax.numpy as jnp

    from sweep.tune.steady import SteadySpec, batch_loss

    steady = SteadySpec(float(data["after_s"]), float(data["overshoot_weight"]), spec.extra.robust,
                        spec.extra.batch, ())
    traced = obj.sim.traced(obj.inputs.base, obj.to_p(jnp.asarray(u)))
    return float(batch_loss(lambda tr: obj.sim.evaluate(tr).traces, traced, data["batch"], steady,
                            spec.channels, "t_s"))


def test_steady_is_an_objective_of_the_one_program_with_its_numbers_as_arguments(write_study):
    """steady is registered; the compiled step's loss equals batch_loss's, and a changed window start
    (after_s) or batch goes into the same compiled program as an argument."""
    import jax.numpy as jnp

    from sweep.tune.optimise import Search

    assert "steady" in OBJECTIVES and OBJECTIVES["steady"].simulate is not None
    study = load_study(write_study(STEADY_OSC))
    spec = parse_tune(study)
    search, _, _, timing = prepare(study, spec, expand(study))
    assert isinstance(search, Search) and timing["programs"] == 1
    u = np.asarray(search.u0)
    data = search.obj.inputs.data
    got = float(search.at(u).loss[0])
    assert got == pytest.approx(_steady_reference(search.obj, spec, u[0], data), rel=1e-5)
    other = {**data, "after_s": jnp.asarray(1.0, data["after_s"].dtype),
             "batch": {k: v * 0.9 for k, v in data["batch"].items()}}
    moved = float(search.at(u, search.obj.inputs._replace(data=other)).loss[0])
    assert moved != pytest.approx(got, rel=1e-3)
    assert moved == pytest.approx(_steady_reference(search.obj, spec, u[0], other), rel=1e-5)


def test_a_steady_tune_writes_a_tune_manifest_that_show_ls_and_report_read(capsys, write_study, tmp_path):
    from sweep.store.manifest import read_manifest

    out = tmp_path / "o"
    assert main(["tune", str(write_study(STEADY_OSC)), "--out", str(out), "--no-progress"]) == 0
    m = read_manifest(out, "tune")
    assert m["tune"]["objective"] == "steady" and m["timing"]["programs"] == 1 and m["state"] == "finished"
    for name in ("history.parquet", "traces.parquet", "steady.csv", "steady.json", "forward.toml"):
        assert name in m["files"] and (out / name).is_file()
    assert "steady.png" in m["figures"] and (out / "figures" / "steady.png").is_file()
    assert "tuned" in (out / "steady.csv").read_text()
    capsys.readouterr()
    assert main(["show", str(out)]) == 0 and "steady" in capsys.readouterr().out
    assert main(["ls", str(tmp_path)]) == 0 and "finished (tune) 4/4 steps" in capsys.readouterr().out
    assert main(["report", str(out)]) == 0 and (out / "report.html").is_file()
    page = (out / "report.html").read_text()
    assert re.findall(r"<tr data-design='([^']+)'>", page) == ["tuned"] and "id='designs-data'" in page
    if chromium() is not None:      # without Chromium the page's HTML is tested alone
        dom = render_dom(out / "report.html", tmp_path / "profile")
        drawn, total = rendered(dom)
        assert drawn == total == 1 + len(m["figures"])          # the design figure and every PNG
        assert re.findall(r'<tr data-design="([^"]+)">', dom) == ["tuned"]
        (fig,) = attributes(dom, "data-plot")
        assert fig["data-drawn"] == 1 and fig["data-traces"] == 1 and fig["data-condition"] == "mean"


def test_a_tune_manifest_is_read_against_the_tune_schema(tuned):
    """store.read_manifest reads a tune's manifest with kind "tune" (the schema of manifest_schema.py), tells
    a sweep reader what the folder is, and names the first wrong entry of a damaged one."""
    import shutil

    from sweep.store.manifest import read_manifest
    from sweep.tune.output import read_tune_manifest

    root, _ = tuned
    out = root / "results" / "a"
    assert read_manifest(out, "tune")["kind"] == "tune"
    with pytest.raises(InputError, match="output of `sweep tune`"):
        read_manifest(out)
    bad = root / "bad_schema"
    shutil.copytree(out, bad)
    m = json.loads((bad / "manifest.json").read_text())
    m["tune"]["params"][0]["init"] = "0.05"
    (bad / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(InputError, match=r"tune\.params\[0\]\.init is string, expected an integer or a number"):
        read_tune_manifest(bad)
    m["tune"]["params"][0]["init"], m["state"] = 0.05, "halfway"
    (bad / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(InputError, match="state is 'halfway'"):
        read_tune_manifest(bad)
