"""Damping tuning through the MJX tether rollout (gradient search). CPU-sized: a 3-link tether with a
2-branch bridle, 2 s; one compiled objective shared by the tests."""
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sweep.space import expand
from sweep.study import parse_study
from sweep.tune import make_objective, parse_tune, tune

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
def objective():
    study = parse_study(STUDY)
    spec = parse_tune(study)
    return make_objective(study, spec, expand(study), None)


def test_gradient_matches_central_difference(objective):
    loss = jax.jit(objective.loss)
    grad = jax.jit(jax.grad(objective.loss))
    for d0 in (5.0, 40.0):
        u = objective.to_u(jnp.asarray([d0]))
        g = float(grad(u)[0])
        h = 0.02
        fd = (float(loss(u + h)) - float(loss(u - h))) / (2 * h)
        assert np.isfinite(g) and abs(g) > 1e-4
        assert g == pytest.approx(fd, rel=5e-4), (d0, g, fd)  # measured 5.8e-5 (d0 5), 1.6e-4 (d0 40)


def test_fit_recovers_damping_20_from_5(tmp_path):
    path = tmp_path / "tune.toml"
    path.write_text(STUDY)
    hist = tune(path, tmp_path / "out", progress=False)
    best = json.loads((tmp_path / "out" / "best.json").read_text())
    assert abs(best["best"]["damping"] - 20.0) / 20.0 < 0.03, best  # measured 0.010 (19.80)
    assert hist["loss"].min() < 6e-5 * hist["loss"].iloc[0]  # measured 2.0e-5
    assert not hist["skipped"].any()
    assert (tmp_path / "out" / "figures" / "fit.png").exists()
