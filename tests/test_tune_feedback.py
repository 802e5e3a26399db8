"""The joint design's tune layer: the CVaR reduction, the learning-rate schedules and the clip, the scaled
parameters, the new [tune] keys' checks ([tune.alone], [tune.holdout], cvar_fraction, lr_schedule,
clip_norm, scale; the swing law's gains tuned without the law) — no compile in these; the whole joint tune
of a tiny tether with a design tuned alone and a held-out batch, its report, and `sweep run` of its
forward.toml reproducing the tuned loss (slow)."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest

from sweep.errors import InputError
from sweep.model import ParamError
from sweep.input.study import parse_study
from sweep.tune.spec import parse_tune
from test_tune_steady import TINY_FEEDBACK

JOINT = TINY_FEEDBACK.replace('overshoot_weight = 0.5\n', '''overshoot_weight = 0.5
robust = "cvar"
cvar_fraction = 0.5
baselines = ["step", "ramp"]
lr_schedule = "cosine"
lr_final_fraction = 0.1
clip_norm = 5.0
''').replace("steps = 1\n", "steps = 2\n").replace("[tune.params]\n", """[tune.alone.ramp_feedback]
start = "ramp"
params = ["swing_k_angle_m_per_s_per_rad", "swing_k_rate_m_per_rad"]
steps = 2
learning_rate = 0.5
[tune.holdout]
n = 3
seed = 5
without = ["gust_amplitude_m_per_s"]
reference = "ramp"
[tune.holdout.ranges]
wind_speed = [-3.5, -1.5]
gust_amplitude_m_per_s = [-1.5, -0.5]
gust_onset_s = [0.2, 0.5]
[tune.params]
""")


def test_cvar_is_the_mean_of_the_worst_fraction():
    import jax
    import jax.numpy as jnp

    from sweep.tune.steady import cvar, reduce_host

    x = np.array([3.0, 9.0, 1.0, 5.0, 7.0, 2.0, 8.0, 4.0])
    assert float(cvar(jnp.asarray(x), 0.25)) == pytest.approx(8.5)            # the worst 2 of 8
    assert float(cvar(jnp.asarray(x), 0.3)) == pytest.approx((9 + 8 + 0.4 * 7) / 2.4)  # a fraction of the 3rd
    assert float(cvar(jnp.asarray(x), 1.0)) == pytest.approx(x.mean())
    assert float(cvar(jnp.asarray(x), 1 / 8)) == pytest.approx(9.0)
    assert reduce_host(x, "cvar", 0.25) == pytest.approx(8.5) and reduce_host(x, "worst") == 9.0
    g = np.asarray(jax.grad(lambda v: cvar(v, 0.25))(jnp.asarray(x)))          # flows to the worst two only
    np.testing.assert_allclose(g, np.where(x >= 8.0, 0.5, 0.0))


def test_learning_rate_schedules():
    from sweep.tune.optimise import learning_rate_at

    spec = parse_tune(parse_study(JOINT))
    assert spec.lr_schedule == "cosine" and spec.lr_final_fraction == 0.1 and spec.clip_norm == 5.0
    lrs = [learning_rate_at(spec, k, 11, 0.2) for k in range(11)]
    assert lrs[0] == pytest.approx(0.2) and lrs[-1] == pytest.approx(0.02) and lrs[5] == pytest.approx(0.11)
    assert all(a > b for a, b in zip(lrs, lrs[1:]))
    exp = parse_tune(parse_study(JOINT.replace('lr_schedule = "cosine"', 'lr_schedule = "exponential"')))
    assert learning_rate_at(exp, 5, 11, 0.2) == pytest.approx(0.2 * 0.1 ** 0.5)
    const = parse_tune(parse_study(TINY_FEEDBACK))
    assert const.lr_schedule == "constant" and learning_rate_at(const, 7) == const.learning_rate


def test_the_optimiser_clips_and_takes_the_host_learning_rate():
    """One Adam update of [30, 40] (norm 50) clipped to clip_norm 5: the first Adam step is lr sign(g)
    whatever the clip, so the clip shows in the second moment (of [3, 4]); the learning rate set on the state
    is the one applied."""
    import jax.numpy as jnp

    from sweep.tune.optimise import make_optimizer, with_learning_rate

    spec = parse_tune(parse_study(JOINT))
    opt = make_optimizer(spec)
    u = jnp.zeros(2)
    state = with_learning_rate(opt.init(u), 0.05)
    upd, state = opt.update(jnp.asarray([30.0, 40.0]), state, u)
    np.testing.assert_allclose(np.asarray(upd), [-0.05, -0.05], rtol=1e-5)
    nu = state.inner_state.inner_state[1][0].nu                    # chain: (clip, adam); adam: (scale_by_adam, ...)
    np.testing.assert_allclose(np.asarray(nu), (1 - 0.999) * np.array([3.0, 4.0]) ** 2, rtol=1e-5)


def test_a_scaled_parameter_is_optimised_in_its_scale():
    from sweep.input.space import expand
    from sweep.tune.objective import make_objective
    import jax.numpy as jnp

    study = parse_study(TINY_FEEDBACK)
    spec = parse_tune(study)
    assert spec.scale.tolist() == [10.0, 10.0, 1.0, 1.0, 1.0]
    obj = make_objective(study, spec, expand(study))           # traced only, nothing compiled
    p = jnp.asarray([5.0, -3.0, 0.5, 0.25, -1.0])
    np.testing.assert_allclose(np.asarray(obj.to_u(p)), [0.5, -0.3, 0.5, 0.25, -1.0], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(obj.to_p(obj.to_u(p))), np.asarray(p), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(obj.inputs.u_low[:2]), [-2.0, -2.0])


@pytest.mark.parametrize("change, message", [
    (('robust = "cvar"\n', 'robust = "mean"\n'), "cvar_fraction = 0.5 is for robust = 'cvar'"),
    (("cvar_fraction = 0.5", "cvar_fraction = 1.5"), r"cvar_fraction = 1.5 must be in \(0, 1\]"),
    (("cvar_fraction = 0.5", "cvar_fraction = 0.2"), "less than one condition"),
    (('lr_schedule = "cosine"', 'lr_schedule = "linear"'), "lr_schedule = 'linear' must be one of"),
    (("lr_final_fraction = 0.1", "lr_final_fraction = 2.0"), r"lr_final_fraction = 2.0 must be in \(0, 1\]"),
    (("clip_norm = 5.0", "clip_norm = -1.0"), "clip_norm = -1.0 must be a number > 0"),
    (('start = "ramp"', 'start = "zvd"'), "start = 'zvd' must be one of the study's baselines"),
    (('params = ["swing_k_angle_m_per_s_per_rad", "swing_k_rate_m_per_rad"]', 'params = ["damping"]'),
     "must be a non-empty list of the tuned parameters"),
    (("[tune.alone.ramp_feedback]", "[tune.alone.ramp]"), "the label 'ramp' is taken"),
    (('reference = "ramp"', 'reference = "zvd"'), "reference = 'zvd' must name a design"),
    (("seed = 5\n", "seed = 0\n"), None),      # the tuning batch's seed, other ranges: still held out
    (('without = ["gust_amplitude_m_per_s"]', 'without = ["damping"]'), "does not sample"),
    (("scale = 10.0 }\nswing_k_rate", "scale = -1.0 }\nswing_k_rate"), "scale = -1.0 must be a number > 0"),
    (("n = 3\nseed = 5", "n = 0\nseed = 5"), r"n = 0 must be an integer in \[1, 4096\]"),
])
def test_bad_joint_design_input(change, message):
    assert change[0] in JOINT
    text = JOINT.replace(*change)
    if message is None:
        parse_tune(parse_study(text))
        return
    with pytest.raises(InputError, match=message):
        parse_tune(parse_study(text))


def test_a_holdout_that_is_the_tuning_batch_is_refused():
    text = JOINT.replace("seed = 5\n", "seed = 0\n").replace("wind_speed = [-3.5, -1.5]", "wind_speed = [-3.0, -1.0]")
    with pytest.raises(InputError, match="would be tuned on"):
        parse_tune(parse_study(text))


def test_tuning_the_gains_without_the_law_is_refused():
    with pytest.raises(ParamError, match="acts only with swing_feedback = true") as e:
        parse_tune(parse_study(JOINT.replace("swing_feedback = true\n", "")))
    assert e.value.field_name == "swing_k_angle_m_per_s_per_rad"


@pytest.mark.slow
def test_the_joint_design_with_a_design_tuned_alone_and_a_holdout(tmp_path):
    """sweep tune of the joint design: the design table has the baselines, the design tuned alone and the
    tuned one; ramp + feedback keeps the ramp's knots and moves only its gains; holdout.csv has both
    held-out batches with the ratios to the ramp; the report shows them; `sweep run` of forward.toml (the knots
    and the gains) gives the best loss again."""
    import pandas as pd

    import sweep
    from sweep.input.study import load_study
    from sweep.tune import tune
    from sweep.tune.designs import forward_loss

    path = tmp_path / "joint.toml"
    path.write_text(JOINT)
    out = tmp_path / "tuned"
    tune(path, out, progress=False)
    best = json.loads((out / "best.json").read_text())
    table = pd.read_csv(out / "steady.csv")
    assert table["design"].tolist() == ["step", "ramp", "ramp_feedback", "tuned"]
    record = json.loads((out / "steady.json").read_text())
    curve = record["alone"]["ramp_feedback"]["history"]
    assert len(curve) == 3 and set(curve[0]) == {"step", "loss", "grad_norm", "swing_k_angle_m_per_s_per_rad",
                                                 "swing_k_rate_m_per_rad"}
    assert curve[0]["swing_k_angle_m_per_s_per_rad"] == 0.0 and curve[-1]["swing_k_angle_m_per_s_per_rad"] != 0.0
    # the ramp's loss over the batch is the alone search's loss at its start (same design, another program)
    assert table.set_index("design").loc["ramp", "loss"] == pytest.approx(curve[0]["loss"], rel=1e-4)
    held = pd.read_csv(out / "holdout.csv")
    assert held["batch"].unique().tolist() == ["holdout", "holdout without gust_amplitude_m_per_s"]
    ramp = held[held["design"] == "ramp"]
    np.testing.assert_allclose(ramp[["residual_swing_mean_ratio", "residual_swing_worst_ratio"]], 1.0)
    assert (held["ref_speed_peak_m_per_s"] > 0).all() and (held["pid_force_max_n_limit"] == 500.0).all()
    assert record["holdout"]["n"] == 3 and len(record["holdout"]["conditions"]) == 3
    page = (out / "report.html").read_text()
    assert len(re.findall(r"<tr data-holdout='holdout' data-design='([^']+)'>", page)) == 4
    run_out = tmp_path / "forward"
    sweep.run(out / "forward.toml", out=run_out, progress=False, figures=False, report=False)
    spec = parse_tune(load_study(path))
    got = forward_loss(sweep.load_traces(run_out), spec, "t_s")
    assert got == pytest.approx(best["best_loss"], rel=1e-4)
