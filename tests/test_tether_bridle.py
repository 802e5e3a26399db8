"""Rest attitude of the connect-closed bridle: the soft connect equalities must not tilt the antenna.

The antenna hangs from branch 0 by a ball joint (exact) and from the other branches by connect equalities
(soft): each leaves a gap g, and the ring tilts by about g / r at attachment radius r. The gap is set by the
solref time constant and the solimp impedance: with 0.005 s / 0.99 it was 0.1-0.3 mm (0.84 deg roll for
2 branches at 0.01 m, 0.14 deg for 3 branches of 2 links at 0.05 m); the defaults 2 dt / 0.999 make it ~6 um.
"""
from __future__ import annotations

from functools import partial
import math

import jax
import mujoco
import numpy as np
import pytest

from sweep_models.tether import MODEL, geometry
from sweep.compute.batch import batched_program, evaluate_one, stack_traced
from sweep_models.tether.build import Geometry, build

TILT_MAX_DEG = 0.05     # the bound the model promises for any feasible bridle at rest


def defaults(static: bool) -> dict:
    return {p.name: p.default for p in MODEL.params if p.static == static}


def rest_c(g: Geometry, duration_s: float):
    """(pitch, roll, largest gap in mm) after duration_s of a level release, float64 C MuJoCo, joint damping and
    armature as the rollout sets them (no aero: no wind, no motion)."""
    b = build(g)
    m = b.mj
    tr = defaults(False)
    m.dof_damping[b.ball_dofs] = tr["damping"] * b.damp_mult
    m.dof_armature[b.ball_dofs] = tr["armature"]
    d = mujoco.MjData(m)
    for _ in range(int(round(duration_s / g.dt_s))):
        mujoco.mj_step(m, d)
    R = d.xmat[b.antenna_body].reshape(3, 3)
    ends = b.branch_end_body
    p_end = d.xpos[ends] + np.einsum("nij,nj->ni", d.xmat[ends].reshape(-1, 3, 3), b.branch_end_local)
    p_att = d.xpos[b.antenna_body] + b.attach_local @ R.T
    gap = np.linalg.norm(p_end - p_att, axis=1).max()
    return math.degrees(math.asin(-R[2, 0])), math.degrees(math.atan2(R[2, 1], R[2, 2])), gap * 1e3


@pytest.mark.parametrize("n_branches", [2, 3, 6])
@pytest.mark.parametrize("attach_radius_m", [0.01, 0.6])
def test_rest_tilt_float64(n_branches, attach_radius_m):
    g = geometry(dict(n_links=4, branch_links=2, n_branches=n_branches, attach_radius_m=attach_radius_m))
    pitch, roll, gap_mm = rest_c(g, 3.0)
    # measured (defaults, dt 1 ms): largest |roll| 0.0151 deg (2 branches at 0.01 m), |pitch| 0.0067 deg, gaps
    # <= 0.0068 mm; bounds 3.3x and 2.9x. With 0.005 s / 0.99: 0.84 deg
    assert abs(pitch) < TILT_MAX_DEG and abs(roll) < TILT_MAX_DEG, (pitch, roll, gap_mm)
    assert gap_mm < 0.02


def test_rest_tilt_small_bridle_mjx_float32():
    """The bridle of the report (3 branches of 2 links at 0.05 m): level at rest in the MJX float32 rollout."""
    prog = batched_program(MODEL, dict(n_links=4, branch_links=2, n_branches=3, attach_radius_m=0.05,
                                       duration_s=6.0, record_dt_s=0.05, final_window_s=2.0)).program
    p = {k: v[0] for k, v in stack_traced(MODEL, [dict(init_pitch_deg=0.0)]).items()}
    out = jax.tree_util.tree_map(np.asarray, jax.jit(partial(evaluate_one, prog))(p))
    assert int(out.status) == 0
    # measured (6 s, as 20 s): final roll 0.0022 deg, pitch -0.0012 deg, largest |roll| 0.0024 deg, gap 0.0067 mm
    # (bounds 4.1x and 3x, well inside the promise TILT_MAX_DEG); with 0.005 s / 0.99: roll 0.142 deg, pitch
    # -0.082 deg, gap 0.25 mm
    assert abs(out.metrics["roll_final_deg"]) < 0.01
    assert abs(out.metrics["pitch_final_deg"]) < 0.01
    assert np.abs(out.traces["roll_deg"]).max() < 0.01
    assert out.metrics["bridle_gap_max_mm"] < 0.02
