"""Damping tuning through the MJX tether rollout (gradient search). CPU-sized: a 3-link tether with a
2-branch bridle, 2 s; the tune's one compiled program (loss, gradient, traces, update) shared by the tests
(the command's own path, manifest and figures are tested on the oscillator, test_tune.py)."""
import jax.numpy as jnp
import numpy as np
import pytest

from sweep.compute import devices
from sweep.input.space import expand
from sweep.input.study import parse_study
from sweep.tune import optimise, parse_tune
from sweep.tune.progress import LossBar
from sweep.tune.run import prepare

STUDY = """
model = "tether"
name = "tune_tether_test"
[fixed]
n_links = 3
branch_links = 1
n_branches = 2
attach_radius_m = 0.5
dt_s = 0.004
duration_s = 2.0
record_dt_s = 0.02
final_window_s = 0.5
init_pitch_deg = 10.0
solver_iterations = 1
ls_iterations = 1
remat_steps = true
[tune]
objective = "fit_trace"
channels = ["pitch_deg"]
target = { damping = 20.0 }
learning_rate = 0.2
steps = 25
restarts = 1
[tune.params]
damping = { init = 5.0, low = 0.5, high = 200.0, log = true }
"""


@pytest.fixture(scope="module")
def search():
    """The tune's one compiled program for STUDY (traced and compiled once for this module), its target made."""
    study = parse_study(STUDY)
    devices.configure(None, study.precision)  # the persistent compile cache
    found, *_ = prepare(study, parse_tune(study), expand(study))
    return found


def test_gradient_matches_central_difference(search):
    for d0 in (5.0, 40.0):
        u = float(search.obj.to_u(jnp.asarray([d0]))[0])
        h = 0.02
        at = lambda x: search.at([[x]])  # noqa: E731
        g = float(at(u).grad[0, 0])
        fd = (float(at(u + h).loss[0]) - float(at(u - h).loss[0])) / (2 * h)
        assert np.isfinite(g) and abs(g) > 1e-4
        assert g == pytest.approx(fd, rel=5e-4), (d0, g, fd)  # measured 5.8e-5 (d0 5), 1.6e-4 (d0 40)


def test_fit_recovers_damping_20_from_5(search):
    result = optimise(search, LossBar(False, 0, ""))
    hist = result.history
    best = hist.loc[hist["loss"].idxmin()]
    assert abs(best["damping"] - 20.0) / 20.0 < 0.03, best  # measured 0.010 (19.80)
    assert hist["loss"].min() < 6e-5 * hist["loss"].iloc[0]  # measured 2.0e-5
    assert not hist["skipped"].any()
    assert set(result.best) == {"pitch_deg", "t_s"} and np.all(np.isfinite(result.best["pitch_deg"]))


def test_solver_iterations_above_one_is_a_clear_error(capsys, tmp_path):
    """Reverse mode cannot go through MJX's solver while loop (solver_iterations > 1): exit 2 naming the
    parameter and forward mode (which goes through it: the default for this one tuned number), not a
    traceback."""
    from sweep.cli import main

    path = tmp_path / "t.toml"
    path.write_text(STUDY.replace("solver_iterations = 1", "solver_iterations = 4"))
    rc = main(["tune", str(path), "tune.gradient=reverse", "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err, err
    assert "solver_iterations = 4" in err and "fixed.solver_iterations=1" in err and "tune.gradient=forward" in err
