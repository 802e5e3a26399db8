"""Workpiece / cutting frames: right-handed, continuous where they claim to be, undefined where they say,
and K, M, C in the cutting frame with X along the physical feed."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sweep_models.chatter import frames, robot as rb
from sweep.compute.batch import evaluate_rows, metrics_frame
from sweep.registry import get_model

MODEL = get_model("chatter")


@pytest.mark.parametrize("kind", ["tilt", "reference"])
def test_frames_are_right_handed(kind):
    rng = np.random.default_rng(0)
    for axis in rng.normal(size=(20, 3)):
        W, ok = frames.workpiece_frame(jnp.asarray(axis, jnp.float32), kind, (1.0, 0.2, 0.0))
        W = np.asarray(W, np.float64)
        assert bool(ok)
        np.testing.assert_allclose(W.T @ W, np.eye(3), atol=1e-6)
        assert abs(np.linalg.det(W) - 1) < 6e-7   # measured 1.8e-7
        np.testing.assert_allclose(W[:, 2], -axis / np.linalg.norm(axis), atol=2e-7)   # measured 6.6e-8


def test_tilt_frame_is_base_frame_for_a_vertical_tool_and_continuous():
    W, ok = frames.workpiece_frame(jnp.array([0.0, 0.0, -1.0]))
    np.testing.assert_allclose(np.asarray(W), np.eye(3), atol=1e-7)
    # the old rule switched its reference from base x to base y at |axis_x| = 0.99; sweep through it
    ax = np.linspace(-0.95, -0.9999, 400)
    axes = np.stack([ax, np.zeros_like(ax), -np.sqrt(1 - ax**2)], 1).astype(np.float32)
    Ws, oks = jax.vmap(frames.workpiece_frame)(jnp.asarray(axes))
    Ws = np.asarray(Ws)
    assert np.asarray(oks).all()
    step = np.abs(np.diff(Ws, axis=0)).max()
    assert step < 5 * np.abs(np.diff(axes, axis=0)).max() + 1e-5


def test_frame_undefined_where_the_rule_fails():
    _, ok = frames.workpiece_frame(jnp.array([0.0, 0.0, 1.0]), "tilt")
    assert not bool(ok)
    _, ok = frames.workpiece_frame(jnp.array([1.0, 0.0, 0.0]), "reference", (1.0, 0.0, 0.0))
    assert not bool(ok)
    _, ok = frames.workpiece_frame(jnp.array([1.0, 0.0, 0.0]), "tilt")
    assert bool(ok)
    # upper arm vertical, forearm horizontal: q5 = +-90 deg points the tool straight up or down
    rows = [dict(q2_deg=0.0, q3_deg=0.0, q5_deg=v) for v in (-90.0, 90.0)]
    axz = [float(rb.cartesian(rb.KR500, jnp.deg2rad(jnp.array([0.0, 0.0, 0.0, 0.0, v, 0.0])))[3][2])
           for v in (-90.0, 90.0)]
    up = int(np.argmax(axz))
    assert axz[up] > 0.999
    res = metrics_frame(evaluate_rows(MODEL, rows))
    assert res.status[up] == 5 and res.status[1 - up] == 0 and res.margin_x.isna()[up]
    res = metrics_frame(evaluate_rows(MODEL, rows, workpiece_frame="reference"))
    assert list(res.status) == [0, 0]


def test_cutting_frame_x_is_the_feed_and_tip_matrices_rotate():
    q = jnp.deg2rad(jnp.array([10.0, 15.0, 25.0, 5.0, 60.0, 20.0]))
    tool = (0.25, 0.15, math.pi / 2)
    K, M, C, axis, tip, cond = rb.cartesian(rb.KR500, q, *tool)
    W, _ = frames.workpiece_frame(axis)
    for deg in (0.0, 30.0, 182.0):
        t = math.radians(deg)
        tm = frames.tip_matrices(rb.KR500, q, jnp.float32(deg), tool)
        feed = math.cos(t) * np.asarray(W[:, 0]) + math.sin(t) * np.asarray(W[:, 1])
        # measured: frame axes within 8.9e-8, K_xx within 1.2e-7 relative, the rotated matrices within
        # 2.2e-7 relative / 6.5e-8 of the largest entry
        np.testing.assert_allclose(np.asarray(tm.frame[:, 0]), feed, atol=3e-7)
        np.testing.assert_allclose(np.asarray(tm.frame[:, 1]), np.cross(np.asarray(W[:, 2]), feed), atol=3e-7)
        np.testing.assert_allclose(float(tm.K[0, 0]), feed @ np.asarray(K) @ feed, rtol=4e-7)
        F = np.asarray(tm.frame)
        for X, Xc in ((K, tm.K), (M, tm.M), (C, tm.C)):
            np.testing.assert_allclose(np.asarray(Xc), F.T @ np.asarray(X) @ F, rtol=7e-7,
                                       atol=2e-7 * np.abs(np.asarray(X)).max())


def test_model_kc_matches_tip_matrices():
    q = [10.0, 15.0, 25.0, 5.0, 60.0, 20.0]
    row = {f"q{i + 1}_deg": v for i, v in enumerate(q)}
    res = metrics_frame(evaluate_rows(MODEL, [dict(row, feed_dir_deg=40.0, spindle_tilt_deg=90.0, tool_offset_m=0.15,
                              tool_length_m=0.25)]))
    tm = frames.tip_matrices(rb.KR500, jnp.deg2rad(jnp.asarray(q)), jnp.float32(40.0), (0.25, 0.15, math.pi / 2))
    got = res[["kc_xx", "kc_xy", "kc_xz", "kc_yy", "kc_yz", "kc_zz"]].to_numpy()[0]
    K = np.asarray(tm.K)
    # measured: within 2.6e-6 relative and 1.5e-7 of the largest entry
    np.testing.assert_allclose(got, [K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2], K[2, 2]], rtol=8e-6,
                               atol=5e-7 * np.abs(K).max())
