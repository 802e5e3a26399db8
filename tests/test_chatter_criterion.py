"""Eq. 12 margins against a direct numpy transcription of the paper's equations; closed-form means; critical depth;
invariance to the order of the rows."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sweep_models.chatter import criterion, cutting
from sweep.compute.batch import evaluate_rows, metrics_frame
from sweep.registry import get_model

MODEL = get_model("chatter")


def numpy_margin(K, A, phi, teeth, entry, exit_, kt, kr, ka, fz, depth):
    """The paper's Eq. 12 x/y/z rows, left minus right, literally (loops over teeth), SI units."""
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


P_PAPER = np.array(cutting.PAPER_FROM_CUTTING)   # x_paper = P x_cutting


def test_margin_matches_numpy_transcription():
    """The paper's rows, transcribed in the paper's frame (feed along +Y_p), against the model's rows in the
    cutting frame (feed along +X): c_cutting = P^T c_paper for K, A mapped by P, and the literal sign
    convention gives back the paper's printed rows."""
    rng = np.random.default_rng(1)
    def one(K, A, ph, n, e0, e1, kt, kr, ka, fz, d):
        B0, B1 = cutting.feedback_matrices(ph, n, e0, e1, kt, kr, ka, fz)
        assert B0.shape == (3, 3)
        def margin(s):   # c = alpha - Z' beta, as evaluate.combine and exact.worst_margin form it
            alpha, beta = criterion.margin_terms(K, A, s, B0[:, 2:3], B1[:, 0:1], B1[:, 1:2])
            return (alpha - d * beta)[:, 0]
        return margin(jnp.ones(3)), margin(criterion.row_signs(jnp.eye(3), A, "literal"))

    f = jax.jit(one)
    for _ in range(200):
        B = rng.normal(size=(3, 3))
        Kp = (B @ B.T + 0.3 * np.eye(3)) * 1e6
        Ap = rng.normal(size=3)
        teeth = int(rng.integers(1, 9))
        up = bool(rng.integers(0, 2))
        imm = rng.uniform(0.05, 1.0)
        w = math.acos(1 - 2 * imm)
        entry, exit_ = (0.0, w) if up else (math.pi - w, math.pi)
        phi = rng.uniform(0, 2 * math.pi)
        kt, kr, ka = rng.uniform(200, 2000) * 1e6, rng.uniform(50, 800) * 1e6, rng.uniform(-300, 300) * 1e6
        fz, depth = rng.uniform(0.02, 0.3) * 1e-3, rng.uniform(0, 10) * 1e-3
        ref = numpy_margin(Kp, Ap, phi, teeth, entry, exit_, kt, kr, ka, fz, depth)
        Kc, Ac = P_PAPER.T @ Kp @ P_PAPER, P_PAPER.T @ Ap
        got, lit = (np.asarray(x) for x in f(*(jnp.float32(x) if np.ndim(x) == 0 else jnp.asarray(x, jnp.float32)
                                               for x in (Kc, Ac, phi, teeth, entry, exit_, kt, kr, ka, fz, depth))))
        scale = np.abs(Kp).max() * np.abs(Ap).max() + (kt + kr + abs(ka)) * (depth + fz) * np.abs(Ap).max() * teeth
        np.testing.assert_allclose(P_PAPER @ got, ref, atol=3e-7 * scale)        # measured 1.1e-7 scale
        np.testing.assert_allclose(lit, ref[[1, 0, 2]], atol=3e-7 * scale)


@pytest.mark.parametrize("up", [True, False])
def test_full_slot_mean_forces_closed_form(up):
    """Full slot (immersion 1), N teeth, feed per tooth c, per unit depth: mean force along the feed
    -N c K_rc / 4, across it (Z x feed) +N c K_tc / 4, axial N c K_ac / pi; both from the closed-form
    means and from a dense average of the frozen-angle static force h K_s = -B0[:, Z]."""
    N, c, kt, kr, ka = 3, 0.12e-3, 1000e6, 100e6, 250e6
    e0, e1 = cutting.engagement(jnp.float32(1.0), up)
    _, _, f = cutting.mean_matrices(jnp.float32(N), e0, e1, kt, kr, ka, c)
    want = np.array([-N * c * kr / 4, N * c * kt / 4, N * c * ka / math.pi])
    np.testing.assert_allclose(np.asarray(f), want, rtol=3e-7)   # measured 8.7e-8
    phis = jnp.linspace(0, 2 * math.pi / N, 6000, endpoint=False)
    B0, _ = jax.vmap(lambda p: cutting.feedback_matrices(p, N, e0, e1, kt, kr, ka, c))(phis)
    np.testing.assert_allclose(np.asarray(-B0[:, :, 2].mean(0)), want, rtol=2e-3)


@pytest.mark.parametrize("milling", ["up", "down"])
def test_full_slot_deflection_follows_the_feed_axis(milling):
    """An isotropic check through the whole model: isotropic K, K_tc = 1000, K_rc = 100, K_ac = 0, full slot,
    deformation = deflection: A = unit(mean force) = (-K_rc, K_tc, 0) / |.| in the cutting frame."""
    iso = dict(k_xx=1e6, k_yy=1e6, k_zz=1e6, k_xz=0.0, m_xx=50.0, m_yy=50.0, m_zz=50.0, m_xz=0.0,
               c_xx=500.0, c_yy=500.0, c_zz=500.0, c_xz=0.0)
    rows = [dict(iso, immersion=1.0, k_tc=1000.0, k_rc=100.0, k_ac=0.0, feed_dir_deg=d) for d in (0.0, 37.0)]
    res = metrics_frame(evaluate_rows(MODEL, rows, robot="matrix", deformation="deflection", milling=milling))
    want = np.array([-100.0, 1000.0, 0.0]) / math.hypot(100.0, 1000.0)
    for _, r in res.iterrows():
        np.testing.assert_allclose([r.a_x, r.a_y, r.a_z], want, atol=2e-7)   # measured 6.8e-8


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
    base = metrics_frame(evaluate_rows(MODEL, rows, deformation=deformation))
    assert (base.status == 0).all()
    lim = base.depth_lim_mm.to_numpy()
    sel = np.isfinite(lim) & (lim > 0.05) & (lim < 500)
    assert sel.sum() >= 5, "too few rows with a finite critical depth to test"
    at = [dict(r, depth_mm=float(l)) for r, l, s in zip(rows, lim, sel) if s]
    res = metrics_frame(evaluate_rows(MODEL, at, deformation=deformation))
    worst = res[["margin_x", "margin_y", "margin_z"]].min(axis=1).to_numpy()
    kscale = res[["kc_xx", "kc_yy", "kc_zz"]].abs().max(axis=1).to_numpy()
    np.testing.assert_allclose(worst / kscale, 0.0, atol=4e-7)   # measured 1.1e-7 (mode), 8.1e-8 (deflection)
    def at_depth(f):
        return metrics_frame(evaluate_rows(MODEL, [dict(r, depth_mm=f * r["depth_mm"]) for r in at],
                                           deformation=deformation))
    below = at_depth(0.99)
    assert below.stable_eq12.all()
    above = at_depth(1.01)
    assert not above.stable_eq12.any()


def test_margins_invariant_to_row_order():
    rows = _random_rows(24, 3)
    a = metrics_frame(evaluate_rows(MODEL, rows))
    perm = np.random.default_rng(0).permutation(len(rows))
    b = metrics_frame(evaluate_rows(MODEL, [rows[i] for i in perm]))
    cols = ["margin_x", "margin_y", "margin_z", "margin_x_mean", "depth_lim_mm", "max_real_eig"]
    np.testing.assert_array_equal(a[cols].to_numpy()[perm], b[cols].to_numpy())
    np.testing.assert_array_equal(a.stable_eq12.to_numpy()[perm], b.stable_eq12.to_numpy())


def test_mode_ratios_make_zero_depth_rows_consistent():
    """With a mode shape as A, c_i = w^2 a_i at zero depth and no cut, so every margin is > 0 there."""
    rows = [dict(r, depth_mm=0.0, feed_per_tooth_mm=1e-6) for r in _random_rows(16, 4)]
    res = metrics_frame(evaluate_rows(MODEL, rows, deformation="mode"))
    assert (res[["margin_x", "margin_y", "margin_z"]].to_numpy() >= -1e-3 * res.kc_xx.abs().to_numpy()[:, None]).all()


def test_premise_sign_flips_rows_with_negative_inertia_term():
    K = jnp.diag(jnp.array([1e6, 2e6, 3e6]))
    M = jnp.eye(3) * 100.0
    A = jnp.array([-0.8, 0.6, 0.0])
    s = criterion.row_signs(M, A, "premise")
    np.testing.assert_array_equal(np.asarray(s), [-1.0, 1.0, 1.0])
    np.testing.assert_array_equal(np.asarray(criterion.row_signs(M, A, "literal")), criterion.PAPER_ROW_SIGN)
    z = jnp.zeros((3, 1))
    alpha, _ = criterion.margin_terms(K, A, s, z, z, z)   # zero depth: c = alpha
    np.testing.assert_allclose(np.asarray(alpha)[:, 0], [0.8e6, 1.2e6, 0.0])
