"""The steady objective (sweep/tune/steady.py) on a tiny tether over a batch of headwinds with a 1-cosine gust
each: its gradient against central finite differences on the speed-profile knots and the swing feedback's
gains (tuned together), the batch's draws, the
design table's measures, its bad inputs; the whole design run forward through `sweep run` and its report
(slow)."""
import json
import re

import numpy as np
import pytest

from sweep.errors import InputError
from sweep.input.space import expand
from sweep.input.study import parse_study
from sweep.tune.spec import parse_tune

TINY = """
model = "tether"
name = "tiny_steady"
[fixed]
n_links = 1
branch_links = 1
n_branches = 3
dt_s = 0.002
eq_timeconst_s = 0.005
eq_dmax = 0.99
duration_s = 1.2
record_dt_s = 0.02
final_window_s = 0.4
solver_iterations = 1
ls_iterations = 1
flight_speed = 2.0
profile_duration_s = 0.6
gust_duration_s = 0.4
[tune]
objective = "steady"
channels = ["pitch_deg"]
steady_after_s = 0.6
overshoot_weight = 0.5
learning_rate = 0.2
steps = 1
[tune.batch]
n = 2
[tune.batch.ranges]
wind_speed = [-3.0, -1.0]
gust_amplitude_m_per_s = [-1.5, -0.5]
gust_onset_s = [0.2, 0.5]
[tune.params]
speed_profile = { init = [-2.0, -1.0, -0.5], low = -5.0, high = 5.0 }
"""


# the joint design (tether README, "Swing-damping feedback"): the knots and the swing feedback's two gains
# (scaled: optimised in units of 10 m/s/rad), through a sensor with a delay line and a low-pass
TINY_FEEDBACK = TINY.replace("gust_duration_s = 0.4\n", """gust_duration_s = 0.4
swing_feedback = true
sensor_delay_steps = 5
sensor_delay_s = 0.0064
sensor_lowpass_s = 0.02
swing_washout_s = 1.0
""").replace("[tune.params]\n", """[tune.params]
swing_k_angle_m_per_s_per_rad = { init = 0.0, low = -20.0, high = 30.0, scale = 10.0 }
swing_k_rate_m_per_rad = { init = 0.0, low = -20.0, high = 20.0, scale = 10.0 }
""")


@pytest.fixture(scope="module")
def objective():
    from sweep.tune.objective import make_objective

    study = parse_study(TINY_FEEDBACK)
    spec = parse_tune(study)
    return spec, make_objective(study, spec, expand(study))


def test_gradient_matches_central_differences_on_the_knots_and_gains(objective):
    """Over a batch of headwinds with a 1-cosine gust each, at gains of 4 and 3 m/s/rad (u 0.4, 0.3) and
    perturbed knots; the batch (its gusts) is an argument of the programs: zero gust amplitudes make the
    onsets irrelevant, bit for bit (no gust), and the drawn gusts move the loss."""
    import jax
    import jax.numpy as jnp

    from sweep.tune.steady import Key

    spec, obj = objective
    assert spec.names == ("swing_k_angle_m_per_s_per_rad", "swing_k_rate_m_per_rad", "speed_profile_0",
                          "speed_profile_1", "speed_profile_2")
    u = obj.to_u(jnp.asarray(spec.init, jnp.float32)) + jnp.asarray([0.4, 0.3, 0.3, -0.2, 0.1], jnp.float32)
    inputs = obj.inputs
    loss, g = jax.jit(jax.value_and_grad(obj.loss))(u, inputs)
    f = jax.jit(obj.loss)
    h = 0.02
    fd = np.array([(float(f(u.at[i].add(h), inputs)) - float(f(u.at[i].add(-h), inputs))) / (2 * h)
                   for i in range(5)])
    g = np.asarray(g)
    assert np.isfinite(float(loss)) and np.all(np.isfinite(g))
    assert np.abs(g[:2]).min() > 1e-3 and np.abs(g[2:]).max() > 1e-3   # the gains and the knots move the loss
    np.testing.assert_allclose(g, fd, rtol=0.05, atol=0.02 * np.abs(fd).max())

    batch = inputs.data["batch"]
    amp, onset = Key("gust_amplitude_m_per_s"), Key("gust_onset_s")

    def with_batch(values):
        return inputs._replace(data={**inputs.data, "batch": {**batch, **values}})

    calm = float(f(u, with_batch({amp: jnp.zeros_like(batch[amp])})))
    calm_moved = float(f(u, with_batch({amp: jnp.zeros_like(batch[amp]), onset: batch[onset] + 0.3})))
    assert calm_moved == calm and abs(float(loss) - calm) > 1e-3 * abs(calm)


def test_design_metrics_of_a_known_trace():
    from sweep.tune.steady import design_metrics

    t = np.tile(np.arange(0, 10.0, 0.1), (2, 1))
    y = np.where(t < 4.0, 5.0, 1.0 + 2.0 * np.exp(-(t - 4.0)) * np.cos(3.0 * (t - 4.0)))
    y[1] = 1.0
    m = design_metrics({"t_s": t, "y": y}, ["y"], "t_s", 4.0, 0.0)
    y_ss = y[0, -20:].mean()                          # the steady value: the mean of the last 20 %
    dev = np.abs(y[0] - y_ss)
    assert m["overshoot"][0] == pytest.approx(dev[40:].max(), rel=1e-5) and m["overshoot"][1] == 0.0
    assert m["residual"][0] == pytest.approx(np.sqrt(np.mean(dev[40:] ** 2)), rel=1e-5)
    assert m["residual"][1] == 0.0 and m["settling_time_s"][1] == 0.0
    last_out = t[0][np.flatnonzero(dev > 0.5)[-1]]
    assert m["settling_time_s"][0] == pytest.approx(last_out + 0.1)
    assert m["loss"][0] == pytest.approx(np.mean(dev[40:] ** 2), rel=1e-5)


@pytest.mark.parametrize("change, message", [
    (("[tune.batch]\nn = 2\n", "[tune.batch]\nn = 0\n"), "n = 0"),
    (('robust = "mean"\n', 'robust = "median"\n'), "robust = 'median'"),
    (("wind_speed = [-3.0, -1.0]", "n_links = [1.0, 2.0]"), "static"),
    (("wind_speed = [-3.0, -1.0]", '"schedule[0][5]" = [0.0, 1.0]'), "shape"),
    (("wind_speed = [-3.0, -1.0]", '"speed_profile[0]" = [0.0, 1.0]'), "both tuned and sampled"),
    (("wind_speed = [-3.0, -1.0]", "wind_speed = [-300.0, -1.0]"), "wind_speed"),
    (("gust_onset_s = [0.2, 0.5]", "gust_onset_s = [-0.2, 0.5]"), r"gust_onset_s = -0\.2: .*\[0\.0, 100000\.0\]"),
    (("gust_duration_s = 0.4\n", "gust_duration_s = 0.0\n"),
     r"\[fixed\]: gust_duration_s = 0\.0: .*\(0\.0, 10000\.0\]"),
    (("gust_amplitude_m_per_s = [-1.5, -0.5]", "gust_amplitude_m_per_s = [-80.0, -0.5]"),
     r"gust_amplitude_m_per_s = -80\.0: .*\[-50\.0, 50\.0\]"),
    (('channels = ["pitch_deg"]\n', 'channels = ["pitch_deg"]\nbaselines = ["zvdd"]\n'), "zvdd"),
    (("[tune.batch]\nn = 2\n[tune.batch.ranges]\nwind_speed = [-3.0, -1.0]\ngust_amplitude_m_per_s = [-1.5, -0.5]\n"
      "gust_onset_s = [0.2, 0.5]\n", ""), r"needs a \[tune.batch\]"),
])
def test_bad_steady_input(change, message):
    text = TINY.replace('overshoot_weight = 0.5\n', 'overshoot_weight = 0.5\nrobust = "mean"\n')
    assert change[0] in text
    with pytest.raises(InputError, match=message):
        parse_tune(parse_study(text.replace(*change)))


def test_steady_keys_belong_to_the_steady_objective():
    text = TINY.replace('objective = "steady"', 'objective = "settle"')
    with pytest.raises(InputError, match="belong to objective = 'steady'"):
        parse_tune(parse_study(text))


def test_batch_elements_and_seeds():
    """Every element of the batch has its own wind, gust amplitude and gust onset; the same seed draws the
    same batch, another seed another."""
    text = TINY.replace("wind_speed = [-3.0, -1.0]", 'wind_speed = [-3.0, -1.0]\n"schedule[0][2]" = [-1.0, 0.0]')
    spec = parse_tune(parse_study(text.replace("[tune.batch]\nn = 2\n", "[tune.batch]\nn = 8\n")))
    batch = spec.extra.batch
    a, b = batch.draw(), batch.draw(1)
    assert [str(k) for k in a] == ["wind_speed", "schedule[0][2]", "gust_amplitude_m_per_s", "gust_onset_s"]
    for k in a:                                      # a different value at every element
        assert len(np.unique(a[k])) == 8
    for k in a:
        lo, hi = batch.ranges[k]
        assert np.all((a[k] >= lo) & (a[k] <= hi)) and not np.array_equal(a[k], b[k])
    again = batch.draw()
    for k in a:                                      # the same seed draws the same batch
        np.testing.assert_array_equal(a[k], again[k])
    import jax
    import jax.numpy as jnp

    from sweep.tune.steady import batched_traced

    assert len(jax.tree.leaves(a)) == 4              # a dict of ranges flattens (its keys are ordered)
    base = {"wind_speed": jnp.float32(0.0), "schedule": jnp.zeros((1, 3), jnp.float32),
            "gust_amplitude_m_per_s": jnp.float32(0.0), "gust_onset_s": jnp.float32(0.0)}
    tr = batched_traced(base, a)
    np.testing.assert_allclose(np.asarray(tr["schedule"][:, 0, 2]), a[next(k for k in a if k.index)], rtol=1e-6)
    assert tr["schedule"].shape == (8, 1, 3) and np.all(np.asarray(tr["schedule"][:, 0, :2]) == 0)


@pytest.mark.slow
def test_the_tuned_design_runs_forward_through_sweep_run_to_the_tuned_loss(tmp_path):
    """sweep tune writes forward.toml (the tuned values, the batch as cases); `sweep run` of it gives the
    best loss of the history again (another compiled program: the batched forward path)."""
    import sweep
    from sweep.input.study import load_study
    from sweep.tune import tune
    from sweep.tune.designs import forward_loss

    path = tmp_path / "tiny.toml"
    path.write_text(TINY.replace('channels = ["pitch_deg"]\n', 'channels = ["pitch_deg"]\nbaselines = ["step", "ramp"]\n'))
    out = tmp_path / "tuned"
    tune(path, out, progress=False)
    best = json.loads((out / "best.json").read_text())
    table = (out / "steady.csv").read_text()
    assert table.splitlines()[0].startswith("design,loss") and "ramp" in table and "tuned" in table
    run_out = tmp_path / "forward"
    sweep.run(out / "forward.toml", out=run_out, progress=False, figures=False, report=False)
    spec = parse_tune(load_study(path))
    got = forward_loss(sweep.load_traces(run_out), spec, "t_s")
    assert got == pytest.approx(best["best_loss"], rel=1e-4)
    # the report of the tune: the design table's rows and the figure (pitch and speed profile per design,
    # the condition's wind)
    from browser import attributes, chromium, render_dom, rendered

    page = (out / "report.html").read_text()
    assert re.findall(r"<tr data-design='([^']+)'>", page) == ["step", "ramp", "tuned"]
    if chromium() is not None:
        dom = render_dom(out / "report.html", tmp_path / "profile")
        drawn, total = rendered(dom)
        assert drawn == total
        (fig,) = attributes(dom, "data-plot")
        assert fig["data-drawn"] == 1 and fig["data-traces"] == 2 * 3 + 1 and fig["data-non-finite"] == 0


def test_the_manifest_of_a_vector_tune_names_its_elements_and_passes_the_tune_schema(tmp_path):
    """The tune manifest's params of a vector parameter: one entry per element with its parameter, index and
    unit (the element names such as speed_profile_0 are no model parameter), readable under the schema."""
    import jax

    from sweep.store.manifest import read_manifest
    from sweep.tune import output
    from sweep.tune.run import first_manifest

    study = parse_study(TINY)
    m = first_manifest(study, parse_tune(study), jax.devices())
    unit = study.model.param("speed_profile").unit
    assert [(p["name"], p["param"], p["index"], p["unit"]) for p in m["tune"]["params"]] == \
        [(f"speed_profile_{i}", "speed_profile", i, unit) for i in range(3)]
    output.write_manifest(tmp_path, m)
    assert read_manifest(tmp_path, "tune")["tune"]["params"][2]["init"] == -0.5
