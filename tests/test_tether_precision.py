"""Precision and divergence reporting of the tether rollout (CPU; small structure).

On NVIDIA GPUs JAX's default float32 matmul is TF32, with which every connect-bridle configuration of the paper
structure diverged; the rollout forces full precision itself. The lowered program is the same on every platform,
so the CPU can check that every matrix product in it asks for HIGHEST precision."""
import re

import jax
import numpy as np
import pytest

from sweep_models.tether import MODEL
from sweep_models.tether.status import LABELS, Status
from sweep.compute.batch import batched_program, stack_traced

SMALL = dict(n_links=3, branch_links=1, n_branches=3, dt_s=0.002, duration_s=0.4, record_dt_s=0.02,
             final_window_s=0.2)


def program(**over):
    return batched_program(MODEL, {**SMALL, **over})


def test_every_matmul_of_the_rollout_is_full_precision():
    text = program().lowered(stack_traced(MODEL, [{}])).as_text()
    dots = re.findall(r"stablehlo\.dot_general.*", text)
    assert len(dots) > 10   # mjx.step is full of them
    assert all("HIGHEST" in d for d in dots), [d for d in dots if "HIGHEST" not in d][:3]
    # the opt-out exists and changes the program
    text_default = program(matmul_precision="default").lowered(stack_traced(MODEL, [{}])).as_text()
    assert "HIGHEST" not in text_default


def test_float64_is_honoured_and_divergence_is_flagged_with_its_test_and_time():
    # rows 0-1: ordinary; row 2: armature 0 makes the float32 mass matrix singular for the twist of the thin
    # links, and the state blows up
    rows = [{"wind_speed": -5.0}, {"init_pitch_deg": 3.0, "damping": 5.0}, {"armature": 0.0}]
    out32 = program()(stack_traced(MODEL, rows))
    jax.config.update("jax_enable_x64", True)
    try:
        out64 = program()(stack_traced(MODEL, rows[:2]))   # float64 inputs: stacked under x64
    finally:
        jax.config.update("jax_enable_x64", False)
    p32, p64 = np.asarray(out32.metrics["pitch_final_deg"])[:2], np.asarray(out64.metrics["pitch_final_deg"])
    assert out64.metrics["pitch_final_deg"].dtype == np.float64 and out64.traces["pitch_deg"].dtype == np.float64
    assert out32.metrics["pitch_final_deg"].dtype == np.float32
    # measured: 3.2e-6 and 1.2e-6 deg apart (pitches 4.80 and 2.86 deg); bound 3.1x
    assert np.all(np.abs(p32 - p64) < 1e-5) and np.any(p32 != p64)
    assert (np.asarray(out64.status) == Status.OK).all()

    status = np.asarray(out32.status)
    at = np.asarray(out32.metrics["diverged_at_s"])
    assert (status[:2] == Status.OK).all() and np.isnan(at[:2]).all()
    # measured: non-finite already at the first recorded sample
    assert status[2] == Status.NONFINITE
    assert at[2] == pytest.approx(SMALL["record_dt_s"], rel=1e-6)
    assert LABELS[Status(int(status[2]))].startswith("diverged: ")
    assert set(MODEL.status_codes) == {int(s) for s in Status}
