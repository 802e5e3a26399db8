"""The rigorous check: Routh-Hurwitz + spectral abscissa against numpy eigenvalues and the classical
2-DOF mode-coupling closed form."""
import math

import jax
import jax.numpy as jnp
import numpy as np

from sweep_models.chatter import modal

check = jax.jit(jax.vmap(modal.check))


def test_against_numpy_eigenvalues():
    rng = np.random.default_rng(0)
    n = 256
    A = rng.normal(size=(n, 3, 3))
    M = (A @ A.transpose(0, 2, 1) + 2 * np.eye(3)) * rng.uniform(20, 300, (n, 1, 1))
    B = rng.normal(size=(n, 3, 3))
    K = (B @ B.transpose(0, 2, 1) + 0.5 * np.eye(3)) * 1e6
    Kc = rng.normal(size=(n, 3, 3)) * rng.uniform(0, 8e5, (n, 1, 1))
    C = rng.uniform(0, 3e-3, (n, 1, 1)) * K + rng.uniform(0, 20, (n, 1, 1)) * M
    Ks = K + Kc
    st, mre = check(*(jnp.asarray(x, jnp.float32) for x in (M, C, Ks, K)))
    ref = modal.eigvals_numpy(M, C, Ks).real.max(axis=-1)
    w0 = np.sqrt(np.trace(np.linalg.solve(M, K), axis1=1, axis2=2) / 3)
    assert 0.2 < np.mean(ref < 0) < 0.9, "sample should mix stable and unstable systems"
    err = np.abs(np.asarray(mre) - ref) / w0
    assert err.max() < 1e-5, err.max()   # measured 3.3e-6
    clear = np.abs(ref) > 1e-3 * w0
    np.testing.assert_array_equal(np.asarray(st)[clear], (ref < 0)[clear])


def test_two_dof_mode_coupling_closed_form():
    """Tlusty: m x'' + (diag(k1, k2) + kc u n^T) x = 0, u the force direction, n the chip normal.
    lambda = eig(K + kc u n^T); the system flutters (complex lambda) iff tr^2 - 4 det < 0, with growth
    rate max |Im sqrt(lambda/m)|. z is decoupled and stiff; damping is tiny."""
    rng = np.random.default_rng(5)
    n = 400
    m = 100.0
    k1 = rng.uniform(0.5e6, 3e6, n)
    kc = rng.uniform(0.05e6, 1.0e6, n)
    a_u, a_n = rng.uniform(0, 2 * math.pi, n), rng.uniform(0, 2 * math.pi, n)
    u = np.stack([np.cos(a_u), np.sin(a_u)], 1)
    nn = np.stack([np.cos(a_n), np.sin(a_n)], 1)
    # disc = (k1 - k2 + kc (u1 n1 - u2 n2))^2 + 4 kc^2 u1 n2 u2 n1: place k2 near the coupling point
    P = u[:, 0] * nn[:, 1] * u[:, 1] * nn[:, 0]
    k2 = k1 + kc * (u[:, 0] * nn[:, 0] - u[:, 1] * nn[:, 1]) + rng.uniform(-3, 3, n) * kc * np.sqrt(np.abs(P))
    tr = k1 + k2 + kc * np.sum(u * nn, 1)
    det = k1 * k2 + kc * (k2 * u[:, 0] * nn[:, 0] + k1 * u[:, 1] * nn[:, 1])
    disc = tr**2 - 4 * det
    keep = (k2 > 0.2e6) & (tr > 0) & (det > 0) & (np.abs(disc) > 0.01 * (kc * tr))
    K = np.zeros((n, 3, 3))
    K[:, 0, 0], K[:, 1, 1], K[:, 2, 2] = k1, k2, 5e6
    Kc = np.zeros((n, 3, 3))
    Kc[:, :2, :2] = kc[:, None, None] * u[:, :, None] * nn[:, None, :]
    M = np.broadcast_to(m * np.eye(3), (n, 3, 3))
    zeta = 1e-4
    C = 2 * zeta * np.sqrt(m * np.abs(K))  # diagonal, elementwise on a diagonal K
    st, mre = check(*(jnp.asarray(x, jnp.float32) for x in (M, C, K + Kc, K)))
    st, mre = np.asarray(st)[keep], np.asarray(mre)[keep]
    flutter = disc[keep] < 0
    assert keep.sum() > 150 and 0.2 < flutter.mean() < 0.8
    np.testing.assert_array_equal(st, ~flutter)
    lam = 0.5 * (tr[keep][:, None] + np.stack([1, -1]) * np.sqrt(disc[keep].astype(complex))[:, None])
    growth = np.abs(np.sqrt(lam / m).imag).max(axis=1)
    wmax = np.sqrt(np.maximum(k1, k2)[keep] / m)
    # light damping shifts every root left by about zeta * w
    assert np.max(np.abs(mre[flutter] - growth[flutter]) - 2 * zeta * wmax[flutter]) < 1e-3 * wmax.max()


def test_routh_on_known_polynomials():
    # (s+1)(s+2)(s+3)(s^2+s+4)(s+0.5): stable; flip one root to +0.5: unstable
    stable = np.poly([-1, -2, -3, -0.5 + 1.9365j, -0.5 - 1.9365j, -0.5]).real[::-1]
    unstable = np.poly([-1, -2, -3, -0.5 + 1.9365j, -0.5 - 1.9365j, 0.5]).real[::-1]
    assert bool(modal.routh_stable(jnp.asarray(stable, jnp.float32)))
    assert not bool(modal.routh_stable(jnp.asarray(unstable, jnp.float32)))
    # measured 4.2e-7 and 6.0e-8
    assert abs(float(modal.spectral_abscissa(jnp.asarray(stable, jnp.float32))) + 0.5) < 1.5e-6
    assert abs(float(modal.spectral_abscissa(jnp.asarray(unstable, jnp.float32))) - 0.5) < 1.5e-6


def test_taylor_shift():
    c = jnp.asarray(np.poly([1.0, -2.0, 0.5])[::-1].copy(), jnp.float32)
    shifted = modal.taylor_shift(c, 1.5)
    np.testing.assert_allclose(np.asarray(shifted), np.poly([-0.5, -3.5, -1.0])[::-1], atol=1e-5)


def _np_abscissa(M, C, Ks):
    """Largest real part of the eigenvalues of M x'' + C x' + Ks x = 0 (numpy, float64, 6x6 first-order form)."""
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-Minv @ Ks, -Minv @ C]])
    return float(np.linalg.eigvals(A).real.max())


def test_worst_frozen_angle_option():
    """eig_cut = "worst" is the max over the frozen tooth angles of the spectral abscissa, "mean" the abscissa
    at the tooth-period-mean matrices: both against numpy eigenvalues of the model's own K, M, C, B(phi)."""
    from sweep_models.chatter import evaluate as ev
    from sweep_models.chatter.linalg3 import rot

    p = {f"{a}_{k}": v for a, d in (("k", (1.07e6, 0.2e6, -0.79e6, 0.78e6, 0.1e6, 3.3e6)),
                                     ("m", (24.8, 0.0, -14.7, 77.1, 0.0, 170.8)),
                                     ("c", (777.0, 0.0, -487.0, 643.0, 0.0, 816.0)))
         for k, v in zip(ev.MATRIX_KEYS, d)}
    p = {k: jnp.float32(v) for k, v in p.items()}
    cut_p = dict(teeth=jnp.int32(3), immersion=jnp.float32(0.5), feed_per_tooth_mm=jnp.float32(0.1),
                 k_tc=jnp.float32(767.0), k_rc=jnp.float32(168.8), k_ac=jnp.float32(222.0))

    @jax.jit
    def run(depth, feed):
        post = ev.posture_matrix(p)
        cut = ev.cutting(cut_p, 16, False)
        worst = ev.combine(post, cut, depth, feed, eig_cut="worst")
        mean = ev.combine(post, cut, depth, feed, eig_cut="mean")
        R = ev.feed_rotation(feed)
        K, M, C = (rot(R, X) for X in (post.K, post.M, post.C))
        return worst, mean, (K, M, C, *ev.cut_matrices(cut), cut.B0m, cut.B1m)

    for depth in (0.5, 3.0, 8.0):
        worst, mean, mats = run(jnp.float32(depth), jnp.float32(30.0))
        K, M, C, B0, B1, B0m, B1m = (np.asarray(x, np.float64) for x in mats)
        ref_worst = max(_np_abscissa(M, C, K - (b0 + depth * 1e-3 * b1)) for b0, b1 in zip(B0, B1))
        ref_mean = _np_abscissa(M, C, K - (B0m + depth * 1e-3 * B1m))
        assert abs(ref_worst - ref_mean) > 0.1     # the case tells the options apart (measured 0.21 - 37 1/s)
        for out, ref in ((worst, ref_worst), (mean, ref_mean)):
            # measured |error| <= 7.7e-5 1/s (float32) at |ref| up to 127 1/s
            assert abs(float(out["max_real_eig"]) - ref) < 2.5e-4, (depth, float(out["max_real_eig"]), ref)
            assert bool(out["stable_eig"]) == (ref < 0)
