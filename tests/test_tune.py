"""sweep tune, model-agnostic parts, on the analytic oscillator: recovery, gradient vs finite
difference, file targets, bad input. (The tether's own tuning tests are in test_tune_tether.py.)"""
import json

import numpy as np
import pandas as pd
import pytest

from sweep.cli import main
from sweep.space import expand
from sweep.study import load_study
from sweep.tune import make_objective, parse_tune, tune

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
    assert abs(best["best"]["zeta"] - 0.3) < 0.003
    assert set(hist.columns) == {"step", "restart", "zeta", "loss", "grad_norm", "skipped"}
    assert not hist["skipped"].any()
    assert len(hist) == 61 * 3 and hist.groupby("restart")["loss"].first().iloc[0] > 100 * best["best_loss"]
    assert hist.loc[(hist.step == 0) & (hist.restart == 0), "zeta"].item() == pytest.approx(0.05)
    assert (tmp_path / "o" / "figures" / "fit.png").stat().st_size > 1000
    assert (tmp_path / "o" / "figures" / "loss.png").exists()
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "o" / "history.parquet"), hist)


def test_gradient_matches_central_difference(write_study):
    import jax
    import jax.numpy as jnp

    study = load_study(write_study(TUNE.replace("[tune.params]\nzeta", "[tune.params]\nomega_rad_s = { init = 1.7, low = 0.5, high = 5.0 }\nzeta").replace("omega_rad_s = 2.0\n", "")))
    spec = parse_tune(study)
    obj = make_objective(study, spec, expand(study), None)
    u = obj.to_u(jnp.asarray([1.7, 0.12]))
    g = np.asarray(jax.grad(obj.loss)(u))
    h = 1e-2
    fd = [(float(obj.loss(u + h * e)) - float(obj.loss(u - h * e))) / (2 * h) for e in np.eye(2, dtype=np.float32)]
    np.testing.assert_allclose(g, fd, rtol=2e-2)
    assert np.all(np.abs(g) > 1e-3)


def test_target_file(write_study, tmp_path):
    from models.oscillator import exact_position
    t = np.linspace(0, 6, 121)
    pd.DataFrame({"t_s": t, "x_m": np.asarray(exact_position(2.0, 0.4, 1.0, t))}).to_csv(tmp_path / "meas.csv",
                                                                                          index=False)
    text = TUNE.replace("target = { zeta = 0.3 }", 'target = "meas.csv"')
    tune(write_study(text), tmp_path / "o", progress=False)
    best = json.loads((tmp_path / "o" / "best.json").read_text())
    assert abs(best["best"]["zeta"] - 0.4) < 0.01


@pytest.mark.parametrize("change, message", [
    (("zeta = { init", "zetta = { init"), ["zetta", "did you mean 'zeta'"]),
    (("zeta = { init", "n_steps = 5\nzeta = { init"), ["n_steps", "static", "cannot be tuned"]),
    (("init = 0.05", "init = 5.0"), ["init = 5.0", "outside its bounds", "[0.01, 2.0]"]),
    (("low = 0.01", "low = 3.0"), ["low = 3.0", "below high"]),
    (('target = { zeta = 0.3 }', 'target = "nofile.csv"'), ["nofile.csv", "not found"]),
    (('channels = ["x_m"]', 'channels = ["pitch_deg"]'), ["channels", "x_m"]),
    (('learning_rate = 0.1', 'optimizer = "newton"'), ["optimizer", "newton"]),
    (('steps = 60', 'steps = 0'), ["steps = 0", "> 0"]),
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


def test_target_file_without_columns(capsys, write_study, tmp_path):
    pd.DataFrame({"time": [0, 1], "x": [0, 1]}).to_csv(tmp_path / "bad.csv", index=False)
    rc = main(["tune", str(write_study(TUNE.replace('target = { zeta = 0.3 }', 'target = "bad.csv"'))),
               "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "lacks the columns ['t_s', 'x_m']" in err


def test_non_finite_gradient_skips_the_step_and_keeps_the_state(write_study, tmp_path):
    """Restart 0 starts where the loss is non-finite (x0·exp(1.9·30·2) overflows float32): its steps are
    skipped and its parameter stays put; restart 1 (seed 0: starts at zeta -0.09) still converges."""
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
    assert r0["skipped"].all() and np.allclose(r0["zeta"], -1.9)
    r1 = hist[hist.restart == 1]
    assert not r1["skipped"].iloc[-5:].any() and r1["loss"].iloc[-1] < r1["loss"].iloc[0]


def test_settle_objective_finds_near_critical_damping_and_the_penalty_pulls_it_down(write_study, tmp_path):
    """ITSE of x(t) to 0 for x'' + 2 zeta w x' + w^2 x = 0 is smallest near zeta ~ 0.7 (classical result:
    the ITSE-optimal second-order system has zeta about 0.7); a heavy penalty on zeta lowers the optimum."""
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

    z0, z1 = best(0.0), best(20.0)
    assert 0.55 < z0 < 0.9, z0
    assert z1 < z0 - 0.05, (z0, z1)
