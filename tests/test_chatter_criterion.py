"""Eq. 12 margins against a direct numpy transcription of the spec; closed-form means; critical depth;
invariance to the order of the rows."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from models.chatter import criterion, cutting, evaluate as ev
from models.chatter.direct import evaluate_rows


def numpy_margin(K, A, phi, teeth, entry, exit_, kt, kr, ka, fz, depth):
    """Spec Eq. 12 x/y/z rows, left minus right, literally (loops over teeth), SI units."""
    out = np.zeros(3)
    lhs = np.array([K[0, 0] * A[0] + K[1, 0] * A[1] + K[2, 0] * A[2],
                    K[0, 1] * A[0] + K[1, 1] * A[1] + K[2, 1] * A[2],
                    K[0, 2] * A[0] + K[1, 2] * A[1] + K[2, 2] * A[2]])
    rhs = np.zeros(3)
    for j in range(teeth):
        pj = (phi + 2 * math.pi * j / teeth) % (2 * math.pi)
        if not (entry <= pj < exit_):
            continue
        h = fz * math.sin(pj)
        ks = [-kt * math.sin(pj) + kr * math.cos(pj), -kt * math.cos(pj) - kr * math.sin(pj), ka]
        for i in range(3):
            rhs[i] += -depth * A[0] * math.cos(pj) * ks[i] + depth * A[1] * math.sin(pj) * ks[i] - A[2] * h * ks[i]
    out[:] = lhs - rhs
    return out


def test_margin_matches_numpy_transcription():
    rng = np.random.default_rng(1)
    def one(K, A, ph, n, e0, e1, kt, kr, ka, fz, d):
        B0, B1 = cutting.feedback_matrices(ph, n, e0, e1, kt, kr, ka, fz)
        assert B0.shape == (3, 3)
        return criterion.margins(K, A, jnp.ones(3), B0[:, 2:3], B1[:, 0:1], B1[:, 1:2], d)[:, 0]

    f = jax.jit(one)
    for _ in range(200):
        B = rng.normal(size=(3, 3))
        K = (B @ B.T + 0.3 * np.eye(3)) * 1e6
        A = rng.normal(size=3)
        teeth = int(rng.integers(1, 9))
        up = bool(rng.integers(0, 2))
        imm = rng.uniform(0.05, 1.0)
        w = math.acos(1 - 2 * imm)
        entry, exit_ = (0.0, w) if up else (math.pi - w, math.pi)
        phi = rng.uniform(0, 2 * math.pi)
        kt, kr, ka = rng.uniform(200, 2000) * 1e6, rng.uniform(50, 800) * 1e6, rng.uniform(-300, 300) * 1e6
        fz, depth = rng.uniform(0.02, 0.3) * 1e-3, rng.uniform(0, 10) * 1e-3
        ref = numpy_margin(K, A, phi, teeth, entry, exit_, kt, kr, ka, fz, depth)
        got = np.asarray(f(*(jnp.float32(x) if np.ndim(x) == 0 else jnp.asarray(x, jnp.float32)
                             for x in (K, A, phi, teeth, entry, exit_, kt, kr, ka, fz, depth))))
        scale = np.abs(K).max() * np.abs(A).max() + (kt + kr + abs(ka)) * (depth + fz) * np.abs(A).max() * teeth
        np.testing.assert_allclose(got, ref, atol=2e-5 * scale)


@pytest.mark.parametrize("up", [True, False])
def test_closed_form_means_match_dense_average(up):
    teeth, imm = 3, 0.37
    kt, kr, ka, fz = 700e6, 200e6, 150e6, 0.1e-3
    e0, e1 = cutting.engagement(jnp.float32(imm), up)
    phis = jnp.linspace(0, 2 * math.pi / teeth, 20000, endpoint=False)
    B0, B1 = jax.vmap(lambda p: cutting.feedback_matrices(p, teeth, e0, e1, kt, kr, ka, fz))(phis)
    B0m, B1m, f = cutting.mean_matrices(jnp.float32(teeth), e0, e1, kt, kr, ka, fz)
    np.testing.assert_allclose(B1.mean(0), B1m, rtol=2e-3, atol=2e-3 * float(jnp.abs(B1m).max()))
    np.testing.assert_allclose(B0.mean(0), B0m, rtol=2e-3, atol=2e-3 * float(jnp.abs(B0m).max()))
    # mean static force per unit depth = -B0m[:, 2]
    np.testing.assert_allclose(f, -B0m[:, 2], rtol=1e-6)
    # the structure margin_terms relies on: B0 only in its Z column, B1 only in X and Y
    assert float(jnp.abs(B0[:, :, :2]).max()) == 0.0 and float(jnp.abs(B1[:, :, 2]).max()) == 0.0


def test_engagement_angles():
    e0, e1 = cutting.engagement(jnp.float32(0.5), True)
    assert float(e0) == 0.0 and abs(float(e1) - math.pi / 2) < 1e-6
    e0, e1 = cutting.engagement(jnp.float32(0.5), False)
    assert abs(float(e0) - math.pi / 2) < 1e-6 and abs(float(e1) - math.pi) < 1e-6
    e0, e1 = cutting.engagement(jnp.float32(1.0), False)
    assert abs(float(e0)) < 1e-6


def _random_rows(n, seed, **extra):
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(n):
        rows.append(dict(q1_deg=rng.uniform(-60, 60), q2_deg=rng.uniform(0, 40), q3_deg=rng.uniform(0, 40),
                         q4_deg=rng.uniform(-40, 40), q5_deg=rng.uniform(20, 80), q6_deg=rng.uniform(-90, 90),
                         teeth=int(rng.integers(1, 7)), immersion=rng.uniform(0.05, 1.0),
                         feed_dir_deg=rng.uniform(0, 360), depth_mm=rng.uniform(0.2, 8.0),
                         feed_per_tooth_mm=rng.uniform(0.05, 0.3), **extra))
    return rows


@pytest.mark.parametrize("deformation", ["mode", "deflection"])
def test_critical_depth_gives_zero_margin(deformation):
    rows = _random_rows(32, 2, eq12_min_amplitude=0.0)
    base = evaluate_rows(rows, deformation=deformation)
    assert (base.status == 0).all()
    lim = base.depth_lim_mm.to_numpy()
    sel = np.isfinite(lim) & (lim > 0.05) & (lim < 500)
    assert sel.sum() >= 5, "too few rows with a finite critical depth to test"
    at = [dict(r, depth_mm=float(l)) for r, l, s in zip(rows, lim, sel) if s]
    res = evaluate_rows(at, deformation=deformation)
    worst = res[["margin_x", "margin_y", "margin_z"]].min(axis=1).to_numpy()
    kscale = res[["kc_xx", "kc_yy", "kc_zz"]].abs().max(axis=1).to_numpy()
    np.testing.assert_allclose(worst / kscale, 0.0, atol=1e-4)
    below = evaluate_rows([dict(r, depth_mm=0.99 * r["depth_mm"]) for r in at], deformation=deformation)
    assert below.stable_eq12.all()
    above = evaluate_rows([dict(r, depth_mm=1.01 * r["depth_mm"]) for r in at], deformation=deformation)
    assert not above.stable_eq12.any()


def test_margins_invariant_to_row_order():
    rows = _random_rows(24, 3)
    a = evaluate_rows(rows)
    perm = np.random.default_rng(0).permutation(len(rows))
    b = evaluate_rows([rows[i] for i in perm])
    cols = ["margin_x", "margin_y", "margin_z", "margin_x_mean", "depth_lim_mm", "max_real_eig"]
    np.testing.assert_array_equal(a[cols].to_numpy()[perm], b[cols].to_numpy())
    np.testing.assert_array_equal(a.stable_eq12.to_numpy()[perm], b.stable_eq12.to_numpy())


def test_mode_ratios_make_zero_depth_rows_consistent():
    """With a mode shape as A, c_i = w^2 a_i at zero depth and no cut, so every margin is > 0 there."""
    rows = [dict(r, depth_mm=0.0, feed_per_tooth_mm=1e-6) for r in _random_rows(16, 4)]
    res = evaluate_rows(rows, deformation="mode")
    assert (res[["margin_x", "margin_y", "margin_z"]].to_numpy() >= -1e-3 * res.kc_xx.abs().to_numpy()[:, None]).all()


def test_premise_sign_flips_rows_with_negative_inertia_term():
    K = jnp.diag(jnp.array([1e6, 2e6, 3e6]))
    M = jnp.eye(3) * 100.0
    A = jnp.array([-0.8, 0.6, 0.0])
    s = criterion.row_signs(M, A, "premise")
    np.testing.assert_array_equal(np.asarray(s), [-1.0, 1.0, 1.0])
    np.testing.assert_array_equal(np.asarray(criterion.row_signs(M, A, "literal")), [1.0, 1.0, 1.0])
    z = jnp.zeros((3, 1))
    c = criterion.margins(K, A, s, z, z, z, 0.0)
    np.testing.assert_allclose(np.asarray(c)[:, 0], [0.8e6, 1.2e6, 0.0])


def test_workpiece_frame_is_right_handed():
    W = ev.workpiece_frame(jnp.array([0.3, -0.2, -0.9]))
    np.testing.assert_allclose(np.asarray(W.T @ W), np.eye(3), atol=1e-6)
    assert abs(float(jnp.linalg.det(W)) - 1) < 1e-5
