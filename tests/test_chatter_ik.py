"""Every IK branch of the spherical-wrist arm, joint limits, and the branch selection rule."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sweep_models.chatter import ik, robot as rb
from sweep.compute.batch import evaluate_rows, metrics_frame
from sweep.registry import get_model

MODEL = get_model("chatter")

R = rb.KR500
TOOL = (0.25, 0.15, math.pi / 2)
TOOL_ROW = dict(spindle_tilt_deg=90.0, tool_offset_m=0.15, tool_length_m=0.25)


def _targets(q):
    tip, Rt = jax.vmap(lambda x: rb.fk(R, x, *TOOL))(jnp.asarray(q))
    flip = not ik.home_x_is_radial(R)
    Rt0 = jax.vmap(lambda t, a: ik.target_rotation(t, a, 0.0, flip))(tip, Rt[:, :, 2])
    ang = jnp.arctan2(jnp.sum(Rt[:, :, 0] * Rt0[:, :, 1], 1), jnp.sum(Rt[:, :, 0] * Rt0[:, :, 0], 1))
    return tip, Rt, ang, flip


def test_all_branches_reach_the_pose_and_one_is_the_original():
    rng = np.random.default_rng(4)
    n = 32
    q = np.deg2rad(np.c_[rng.uniform(-170, 170, n), rng.uniform(-100, 15, n), rng.uniform(-60, 120, n),
                         rng.uniform(-170, 170, n), rng.uniform(-110, 110, n), rng.uniform(-170, 170, n)])
    q = q.astype(np.float32)
    tip, Rt, ang, flip = _targets(q)
    qs, reached, within = jax.jit(jax.vmap(lambda t, a, g: ik.solve_all(R, t, a, g, TOOL, 0, flip)))(
        tip, Rt[:, :, 2], ang)
    qs, reached = np.asarray(qs), np.asarray(reached)
    assert reached.sum(1).min() >= 4            # closed form alone (no polish) reaches them
    d = np.abs(np.mod(qs - q[:, None, :] + np.pi, 2 * np.pi) - np.pi).max(-1)
    assert (d.min(1) < 2e-3).all()              # the posture the target came from is one of the branches
    tip2, Rt2 = jax.vmap(jax.vmap(lambda x: rb.fk(R, x, *TOOL)))(jnp.asarray(qs))
    tip2, Rt2 = np.asarray(tip2), np.asarray(Rt2)
    err = np.linalg.norm(tip2 - np.asarray(tip)[:, None], axis=-1)
    assert (err[reached] < 1e-4).all()
    assert (np.abs(Rt2 - np.asarray(Rt)[:, None])[reached].max(axis=(-1, -2)) < 2e-3).all()
    # distinct branches are distinct postures
    for i in range(n):
        qi = qs[i][reached[i]]
        dd = np.abs(np.mod(qi[:, None] - qi[None] + np.pi, 2 * np.pi) - np.pi).max(-1)
        assert (dd[~np.eye(len(qi), dtype=bool)] > 1e-2).all()


def test_targets_all_around_the_base_are_reachable():
    """The front branch turns q1 towards the target, so targets behind the robot need no extra seed."""
    az = np.radians(np.arange(-170, 180, 20.0))
    rows = [dict(tcp_x_m=1.8 * math.cos(a), tcp_y_m=1.8 * math.sin(a), tcp_z_m=0.6, tool_angle_deg=90.0,
                 **TOOL_ROW) for a in az]
    res = metrics_frame(evaluate_rows(MODEL, rows, posture_mode="tcp"))
    assert res.reachable.all() and (res.status == 0).all()
    assert (res.ik_branch >= 0).all() and (res.ik_branches_ok >= 1).all()
    np.testing.assert_allclose(res.tip_x_m, [r["tcp_x_m"] for r in rows], atol=2e-4)


def test_joint_limits_in_joints_and_tcp_mode():
    """KUKA axis limits A2 -130..20, A3 -100..144 deg are q2 -40..110, q3 -190..54 deg of the DH model
    (A = q + axis_offset_deg); A5 +-120 deg."""
    lo, hi = (np.degrees(np.asarray(x)) for x in ik.limits_rad(R, jnp.float32))
    np.testing.assert_allclose(lo[1:3], [-40, -190], atol=2.5e-5)   # measured 3.8e-6 deg
    np.testing.assert_allclose(hi[1:3], [110, 54], atol=2.5e-5)     # measured 7.6e-6 deg
    res = metrics_frame(evaluate_rows(MODEL, [dict(q2_deg=110.0), dict(q2_deg=111.0), dict(q3_deg=55.0),
                                              dict(q5_deg=121.0), dict(q2_deg=-40.0, q3_deg=-50.0)]))
    assert list(res.status) == [0, 6, 6, 6, 0]
    assert list(res.reachable) == [True, False, False, False, True]
    assert res.margin_x[1:4].isna().all() and res.q2_sol_deg[1] == 111.0
    # out of reach: unreachable; spindle across the flange at tool angle 0 needs |q5| ~ 152 deg: joint_limit
    res = metrics_frame(evaluate_rows(MODEL, [dict(tcp_x_m=6.0, **TOOL_ROW), dict(tcp_x_m=1.8, tcp_z_m=0.6, **TOOL_ROW),
                         dict(tcp_x_m=1.8, tcp_z_m=0.6, tool_angle_deg=90.0, **TOOL_ROW)], posture_mode="tcp"))
    assert list(res.status) == [1, 6, 0] and list(res.reachable) == [False, False, True]
    assert list(res.ik_branch[:2]) == [-1, -1] and list(res.ik_branches_ok[:2]) == [0, 0]
    assert np.isfinite(res.q5_sol_deg[1]) and abs(res.q5_sol_deg[1]) > 120


def _selection_rows():
    rng = np.random.default_rng(8)
    return [dict(tcp_x_m=rng.uniform(1.2, 2.4), tcp_y_m=rng.uniform(-0.8, 0.8), tcp_z_m=rng.uniform(0.3, 1.0),
                 tool_angle_deg=rng.uniform(60, 300), depth_mm=4.0, **TOOL_ROW) for _ in range(12)]


def test_selection_rule_eig_and_reference():
    rows = _selection_rows()
    ref = metrics_frame(evaluate_rows(MODEL, rows, posture_mode="tcp", ik_select="reference"))
    eig = metrics_frame(evaluate_rows(MODEL, rows, posture_mode="tcp", ik_select="eig"))
    ok = (ref.status == 0).to_numpy()
    assert ok.sum() >= 8 and (ref.ik_branches_ok >= 2).any()
    assert set(ref.ik_branch[ok]) <= set(range(8))
    assert (eig.max_real_eig.to_numpy()[ok] <= ref.max_real_eig.to_numpy()[ok] + 1e-6).all()
    home = np.asarray(R.home_deg)
    dq = lambda df: ((df[[f"q{i}_sol_deg" for i in range(1, 7)]].to_numpy() - home) ** 2).sum(1)  # noqa: E731
    assert (dq(ref)[ok] <= dq(eig)[ok] + 1e-3).all()    # 'reference' is the nearest to home


@pytest.mark.slow
def test_selection_rule_margin():
    rows = _selection_rows()
    ref = metrics_frame(evaluate_rows(MODEL, rows, posture_mode="tcp", ik_select="reference"))
    mar = metrics_frame(evaluate_rows(MODEL, rows, posture_mode="tcp", ik_select="margin"))
    ok = (ref.status == 0).to_numpy()
    assert (mar.margin_min.to_numpy()[ok] >= ref.margin_min.to_numpy()[ok] - 1e-3).all()
