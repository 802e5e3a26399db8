"""Closed-form 3x3 inverse and the structural modes against numpy."""
import jax
import jax.numpy as jnp
import numpy as np

from sweep_models.chatter import criterion, linalg3


def _spd(n, seed, spread=1e3):
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    lam = np.exp(rng.uniform(0, np.log(spread), (n, 3)))
    return (Q * lam[:, None, :]) @ Q.transpose(0, 2, 1)


def test_sym_inv3():
    A = _spd(200, 1)
    inv, det = jax.vmap(linalg3.sym_inv3)(jnp.asarray(A, jnp.float32))
    np.testing.assert_allclose(np.asarray(inv) @ A, np.broadcast_to(np.eye(3), A.shape), atol=2e-3)
    np.testing.assert_allclose(np.asarray(det), np.linalg.det(A), rtol=2e-3)  # float32, cond up to 1e3


def test_structural_modes_solve_the_generalised_problem():
    K, M = _spd(100, 2) * 1e4, _spd(100, 3, 10.0) * 10
    w2, V = jax.jit(jax.vmap(criterion.structural_modes))(jnp.asarray(K, jnp.float32), jnp.asarray(M, jnp.float32))
    w2, V = np.asarray(w2, np.float64), np.asarray(V, np.float64)
    ref = np.sort(np.linalg.eigvals(np.linalg.solve(M, K)).real, axis=1)
    np.testing.assert_allclose(w2, ref, rtol=3e-4)   # measured 8.5e-5
    res = K @ V - M @ V * w2[:, None, :]
    assert np.abs(res).max() / np.abs(K @ V).max() < 1.5e-6   # measured 4.2e-7
    np.testing.assert_allclose(V.transpose(0, 2, 1) @ M @ V, np.broadcast_to(np.eye(3), V.shape), atol=2e-6)  # 7e-7


def test_argmax3_argmin3_match_jnp_including_ties():
    rng = np.random.default_rng(4)
    x = rng.integers(0, 3, size=(500, 3)).astype(np.float32)     # many ties
    x = np.concatenate([x, rng.normal(size=(500, 3)).astype(np.float32)])
    xs = jnp.asarray(x)
    np.testing.assert_array_equal(np.asarray(jax.vmap(linalg3.argmax3)(xs)), np.argmax(x, axis=1))
    np.testing.assert_array_equal(np.asarray(jax.vmap(linalg3.argmin3)(xs)), np.argmin(x, axis=1))
