"""The five-step run (the paper's Fig. 9) on a CPU-small structure: steady pitch at equal air speed, roll and yaw
decaying from an initial disturbance. pytest -m slow (about a minute on a 2-core CPU)."""
from __future__ import annotations

from functools import partial
import jax
import numpy as np
import pytest

from sweep_models.tether import MODEL
from sweep.compute.batch import batched_program, evaluate_one, stack_traced

pytestmark = pytest.mark.slow

STEP_S = 20.0
# [t_s, flight, wind]: air speed 3, 5, 7, 9, 7 m/s; step 5 has step 3's air speed with another flight/wind split
SCHEDULE = [[0.0, 1.0, -2.0], [STEP_S, 3.0, -2.0], [2 * STEP_S, 5.0, -2.0], [3 * STEP_S, 5.0, -4.0],
            [4 * STEP_S, 3.0, -4.0]]
WINDOW_S = 5.0
# measured (this structure, CPU float32): steps 3 / 5 mean pitch 6.359 / 6.279 deg (difference 0.080; the
# window spans one period of the residual swing), step 4 10.245 deg; largest |roll| 0.0107, |yaw| 0.0024 deg in
# steps 3-5 (the roll is the soft closure's bias, 0.005 s / 0.99 at dt 2 ms)
TOL_STEADY_DEG = 0.25
TOL_ROLL_YAW_DEG = 0.05


@pytest.fixture(scope="module")
def run():
    prog = batched_program(MODEL, dict(n_links=3, branch_links=1, n_branches=3, dt_s=0.002, duration_s=5 * STEP_S,
                                       record_dt_s=0.05, eq_timeconst_s=0.005, eq_dmax=0.99)).program
    row = dict(init_pitch_deg=0.0, init_roll_deg=3.0, init_yaw_deg=10.0, schedule=SCHEDULE)
    p = {k: v[0] for k, v in stack_traced(MODEL, [row]).items()}
    out = jax.tree_util.tree_map(np.asarray, jax.jit(partial(evaluate_one, prog))(p))
    assert int(out.status) == 0
    return out.traces


def step_window(tr, k, ch):
    """Samples of channel ch in the last WINDOW_S of step k (1-based)."""
    t = tr["t_s"]
    return tr[ch][(t > k * STEP_S - WINDOW_S) & (t <= k * STEP_S)]


def test_same_air_speed_same_steady_pitch(run):
    p3, p5 = step_window(run, 3, "pitch_deg").mean(), step_window(run, 5, "pitch_deg").mean()
    p4 = step_window(run, 4, "pitch_deg").mean()
    assert p4 > p3 + 1.0                       # 9 m/s of air pitches the ring more than 7 m/s
    assert abs(p5 - p3) < TOL_STEADY_DEG, (p3, p5)


def test_roll_and_yaw_converge_to_zero(run):
    roll0, yaw0 = np.abs(run["roll_deg"][:20]).max(), np.abs(run["yaw_deg"][:20]).max()
    assert roll0 > 1.0 and yaw0 > 5.0          # the initial disturbance is there
    for k in (3, 4, 5):
        assert np.abs(step_window(run, k, "roll_deg")).max() < TOL_ROLL_YAW_DEG
        assert np.abs(step_window(run, k, "yaw_deg")).max() < TOL_ROLL_YAW_DEG
