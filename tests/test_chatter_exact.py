"""The exact worst case over the tooth angle and the exact critical depth against a dense float64
reference (direct transcription of the cutting-frame force model, windows per tooth)."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sweep_models.chatter import criterion, exact
from sweep.compute.batch import evaluate_rows, metrics_frame
from sweep.registry import get_model

MODEL = get_model("chatter")

N_DENSE = 100_000


def dense_rows(K, A, s, teeth, entry, exit_, kt, kr, ka, fz, n=N_DENSE):
    """alpha, beta [3, n + 4] (float64) on a dense grid of one tooth period plus both sides of the window
    edges (the margin jumps there)."""
    period = 2 * math.pi / teeth
    edges = [(entry - 1e-9) % period, entry % period, (exit_ - 1e-9) % period, exit_ % period]
    phi = np.concatenate([np.arange(n) * (period / n), edges])
    b1x, b1y = np.zeros((3, phi.size)), np.zeros((3, phi.size))
    for j in range(teeth):
        pj = np.mod(phi + 2 * math.pi * j / teeth, 2 * math.pi)
        g = (pj >= entry) & (pj < exit_)
        sj, cj = np.sin(pj), np.cos(pj)
        ks = np.stack([-kt * cj - kr * sj, kt * sj - kr * cj, np.full_like(sj, ka)]) * g
        b1x += ks * sj
        b1y += ks * cj
    b0z = -fz * b1x
    alpha = s[:, None] * ((K @ A)[:, None] - b0z * A[2])
    beta = s[:, None] * (b1x * A[0] + b1y * A[1])
    return alpha, beta


def dense_depth(alpha, beta, active):
    a, b = alpha[active], beta[active]
    if a.min() <= 0:
        return 0.0
    r = (b / a).max()
    return 1.0 / r if r > 0 else math.inf


@jax.jit
def _exact(K, A, s, teeth, entry, exit_, kt, kr, ka, fz, depth, active):
    pc = exact.pieces(teeth, entry, exit_, kt, kr, ka)
    al, be = exact.row_coefficients(pc, K @ A, A, s, fz)
    return exact.worst_margin(pc, al, be, depth), exact.critical_depth(pc, al, be, active)


def _random_case(rng):
    B = rng.normal(size=(3, 3))
    K = (B @ B.T + 0.3 * np.eye(3)) * 1e6
    A = rng.normal(size=3)
    A /= np.linalg.norm(A)
    s = np.where(K @ A >= 0, 1.0, -1.0)   # rows start positive at zero depth, as with the premise signs
    teeth = int(rng.integers(1, 9))
    up = bool(rng.integers(0, 2))
    imm = float(rng.uniform(0.03, 1.0))
    w = math.acos(1 - 2 * imm)
    entry, exit_ = (0.0, w) if up else (math.pi - w, math.pi)
    kt, kr, ka = rng.uniform(200, 2000) * 1e6, rng.uniform(50, 800) * 1e6, rng.uniform(-300, 300) * 1e6
    fz, depth = rng.uniform(0.02, 0.3) * 1e-3, rng.uniform(0, 10) * 1e-3
    active = np.abs(A) >= 0.1
    return K, A, s, teeth, entry, exit_, kt, kr, ka, fz, depth, active


def test_exact_worst_case_and_depth_against_dense_reference():
    rng = np.random.default_rng(11)
    n_depth = 0
    for _ in range(150):
        case = _random_case(rng)
        K, A, s, teeth, entry, exit_, kt, kr, ka, fz, depth, active = case
        al, be = dense_rows(K, A, s, teeth, entry, exit_, kt, kr, ka, fz)
        ref_worst = (al - depth * be).min(axis=1)
        ref_lim = dense_depth(al, be, active)
        args = [jnp.asarray(x, jnp.float32) if np.ndim(x) else jnp.float32(x) for x in case[:-1]]
        worst, lim = (np.asarray(x, np.float64) for x in _exact(*args, jnp.asarray(active)))
        scale = np.abs(K).max() + (kt + kr + abs(ka)) * (depth + fz) * teeth
        np.testing.assert_allclose(worst, ref_worst, atol=2e-7 * scale)   # measured 7e-8
        if np.isfinite(ref_lim) and ref_lim > 0:
            n_depth += 1
            assert lim == pytest.approx(ref_lim, rel=4e-5)                 # measured 1.3e-5
        else:
            assert lim == ref_lim or (ref_lim == 0 and lim == 0)
    assert n_depth > 30


def test_sampling_misses_what_the_exact_minimum_finds():
    """Cases where 32 uniform samples per tooth period (plus both sides of the edges) overestimate the
    critical depth by more than 1 %: the exact one matches the dense reference there."""
    rng = np.random.default_rng(5)
    found = []
    for _ in range(1500):
        case = _random_case(rng)
        K, A, s, teeth, entry, exit_, kt, kr, ka, fz, depth, active = case
        args = [jnp.asarray(x, jnp.float32) if np.ndim(x) else jnp.float32(x) for x in case[:-1]]
        lim = float(_exact(*args, jnp.asarray(active))[1])
        lim64 = dense_depth(*dense_rows(K, A, s, teeth, entry, exit_, kt, kr, ka, fz, n=32), active)
        if not (0 < lim < math.inf and lim64 > 1.01 * lim):
            continue
        ref = dense_depth(*dense_rows(K, A, s, teeth, entry, exit_, kt, kr, ka, fz), active)
        assert lim == pytest.approx(ref, rel=4e-5)
        found.append(lim64 / lim)
    assert len(found) >= 3, found


@pytest.mark.parametrize("deformation,sign", [("mode", "premise"), ("deflection", "literal")])
def test_quoted_cut_through_the_model(deformation, sign):
    """4 teeth, immersion 0.682, f_z 0.174 mm, feed 182 deg, down milling, over random postures: the model's
    worst margins and depth_lim_mm against the dense float64 reference built from its own K (kc_*) and A
    (a_*), all rows active. Row signs: literal, or premise with a mode shape as A (then sign(M A) =
    sign(K A), so the reference knows them without M)."""
    rng = np.random.default_rng(3)
    rows = [dict(q1_deg=rng.uniform(-60, 60), q2_deg=rng.uniform(-20, 15), q3_deg=rng.uniform(0, 40),
                 q4_deg=rng.uniform(-40, 40), q5_deg=rng.uniform(20, 80), q6_deg=rng.uniform(-90, 90),
                 teeth=4, immersion=0.682, feed_per_tooth_mm=0.174, feed_dir_deg=182.0,
                 depth_mm=rng.uniform(0.5, 8.0), eq12_min_amplitude=0.0) for _ in range(24)]
    res = metrics_frame(evaluate_rows(MODEL, rows, deformation=deformation, milling="down", eq12_sign=sign))
    assert (res.status == 0).all()
    w = math.acos(1 - 2 * 0.682)
    n_finite = 0
    for (_, r), row in zip(res.iterrows(), rows):
        K = np.array([[r.kc_xx, r.kc_xy, r.kc_xz], [r.kc_xy, r.kc_yy, r.kc_yz], [r.kc_xz, r.kc_yz, r.kc_zz]])
        A = np.array([r.a_x, r.a_y, r.a_z])
        s = np.array(criterion.PAPER_ROW_SIGN) if sign == "literal" else np.where(K @ A >= 0, 1.0, -1.0)
        al, be = dense_rows(K, A, s, 4, math.pi - w, math.pi,
                            767e6, 168.8e6, 222e6, 0.174e-3)
        ref = (al - row["depth_mm"] * 1e-3 * be).min(axis=1)
        # measured: margins within 3.5e-7 |K| (premise), 9.7e-8 |K| (literal); depth limits within 2.0e-6
        np.testing.assert_allclose([r.margin_x, r.margin_y, r.margin_z], ref, atol=1e-6 * np.abs(K).max())
        lim = dense_depth(al, be, np.ones(3, bool)) * 1e3
        if np.isfinite(lim) and lim > 0:
            n_finite += 1
            assert r.depth_lim_mm == pytest.approx(lim, rel=6e-6)
        else:
            assert r.depth_lim_mm == lim
    # premise: every posture has a finite positive limit; literal with the deflection ratios: every posture
    # reads unstable at zero depth (limit 0), the case the docstring of criterion.py warns about
    assert n_finite == (len(rows) if sign == "premise" else 0)
