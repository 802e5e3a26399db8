"""Heavy tether checks (pytest -m slow): the paper structure for 60 s in float32, 64 links, gradients."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sweep_models.tether import MODEL
from sweep.compute.batch import batched_program, evaluate_one, stack_traced

pytestmark = pytest.mark.slow


def run(static, rows):
    return jax.tree_util.tree_map(np.asarray, batched_program(MODEL, static)(stack_traced(MODEL, rows)))


def test_paper_structure_60s_float32_finite():
    out = run({}, [dict(), dict(init_pitch_deg=0.0, wind_speed=-5.0, flight_speed=5.0)])
    assert (out.status == 0).all()
    assert np.isfinite(out.traces["pitch_deg"]).all()
    assert out.metrics["bridle_gap_max_mm"].max() < 5.0


def test_64_links_float32_finite():
    out = run(dict(n_links=64, duration_s=3.0), [dict(init_pitch_deg=5.0), dict(wind_speed=-5.0)])
    assert (out.status == 0).all()
    assert np.isfinite(out.traces["pitch_deg"]).all()


def test_gradient_wrt_damping_matches_finite_difference():
    prog = batched_program(MODEL, dict(n_links=3, branch_links=1, n_branches=3, dt_s=0.002, duration_s=2.0,
                                       record_dt_s=0.02, solver_iterations=1, final_window_s=1.0)).program
    base = {k: jnp.asarray(v[0]) for k, v in stack_traced(MODEL, [{}]).items()}

    def f(c):
        return evaluate_one(prog, {**base, "damping": c}).metrics["pitch_final_deg"]

    g = float(jax.jit(jax.grad(f))(jnp.float32(5.0)))
    fd = (float(jax.jit(f)(jnp.float32(5.5))) - float(jax.jit(f)(jnp.float32(4.5)))) / 1.0
    assert np.isfinite(g)
    # measured (CPU float32): grad -5.599e-3, central difference -5.451e-3 (rel 2.7e-2: the truncation error of
    # the 1.0 step; a 0.2 step gives 6.4e-4, near the float32 noise of the difference); bound 3.7x
    assert g == pytest.approx(fd, rel=0.1)
