"""The rigorous check: stability of M x'' + C x' + K_s x = 0 (K_s = K - B, non-symmetric), 6 states.

GPU-friendly by design (no general eigensolver: `jnp.linalg.eig` is CPU-only in JAX):
  1. the characteristic polynomial det(s^2 I + s D + E) in the scaled variable s = p / w0, with
     D = M^-1 C / w0, E = M^-1 K_s / w0^2 and w0^2 = trace(M^-1 K)/3, expanded in closed form
     (Leibniz over the 3x3 polynomial matrix) -> monic degree-6 coefficients of order one;
  2. stable_eig: the Routh-Hurwitz test (all first-column entries of the Routh array > 0);
  3. max_real_eig: the spectral abscissa alpha = max Re p by bisection on the shift sigma,
     since p(s + sigma) is Hurwitz iff sigma > alpha; Taylor shift + Routh test per step,
     bracket from Fujiwara's root bound. Fixed iteration count, branch-free, float32.
Resolution of max_real_eig: about w0 * 2R / 2^iters (R the root bound, ~3-5 for the KR500 data), below the float32
noise of the Routh test (~1e-6 w0) at 24 iterations; exactly marginal systems (zero damping) sit on the boundary and read as unstable.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .linalg3 import mm, sym_inv3

DEGREE = 6


def _pmul(p, q):
    """Product of ascending coefficient lists."""
    out = [0.0] * (len(p) + len(q) - 1)
    for i, a in enumerate(p):
        for j, b in enumerate(q):
            out[i + j] = out[i + j] + a * b
    return out


def _padd(p, q, sign=1.0):
    n = max(len(p), len(q))
    p = list(p) + [0.0] * (n - len(p))
    q = list(q) + [0.0] * (n - len(q))
    return [a + sign * b for a, b in zip(p, q)]


def char_poly(M, C, Ks, K_ref=None):
    """Ascending coefficients c[0..6] (c[6] = 1) of det(s^2 I + s D + E) and the scale w0 [rad/s]."""
    Minv, _ = sym_inv3(M)
    Kref = Ks if K_ref is None else K_ref
    w0 = jnp.sqrt(jnp.abs(jnp.sum(Minv * Kref.T)) / 3.0)   # trace(Minv Kref)
    w0 = jnp.where(w0 > 0, w0, 1.0)
    D = mm(Minv, C) / w0
    E = mm(Minv, Ks) / w0**2
    P = [[[E[i, j], D[i, j]] + ([1.0] if i == j else []) for j in range(3)] for i in range(3)]
    det = [0.0]
    for (i, j, k), sgn in (((0, 1, 2), 1.0), ((1, 2, 0), 1.0), ((2, 0, 1), 1.0),
                           ((0, 2, 1), -1.0), ((2, 1, 0), -1.0), ((1, 0, 2), -1.0)):
        det = _padd(det, _pmul(_pmul(P[0][i], P[1][j]), P[2][k]), sgn)
    coeffs = jnp.stack([jnp.asarray(c, dtype=M.dtype) * jnp.ones((), M.dtype) for c in det])
    return coeffs, w0


def routh_stable(c):
    """Hurwitz test of a real polynomial with ascending coefficients c[..., 0..n] and c[n] > 0."""
    n = c.shape[-1] - 1
    desc = [c[..., n - i] for i in range(n + 1)]
    r0 = desc[0::2]
    r1 = desc[1::2]
    width = len(r0)
    zero = jnp.zeros_like(desc[0])
    r1 = r1 + [zero] * (width - len(r1))
    ok = (r0[0] > 0) & (r1[0] > 0)
    for _ in range(n - 1):
        piv = jnp.where(r1[0] != 0, r1[0], 1.0)
        r2 = [(r1[0] * r0[i + 1] - r0[0] * r1[i + 1]) / piv for i in range(width - 1)] + [zero]
        ok = ok & (r2[0] > 0)
        r0, r1 = r1, r2
    return ok


def taylor_shift(c, sigma):
    """Coefficients of p(s + sigma) (ascending), by repeated synthetic division."""
    c = [c[..., i] for i in range(c.shape[-1])]
    n = len(c) - 1
    for i in range(n):
        for j in range(n - 1, i - 1, -1):
            c[j] = c[j] + sigma * c[j + 1]
    return jnp.stack(c, axis=-1)


def root_bound(c):
    """Fujiwara's bound on |root| of a monic polynomial (ascending coefficients): 2 max |c_{n-k}|^(1/k),
    with the constant term halved; much tighter than Cauchy's 1 + max |c_k| when the scales differ."""
    n = c.shape[-1] - 1
    terms = [jnp.abs(c[..., n - k]) ** (1.0 / k) for k in range(1, n)]
    terms.append(jnp.abs(0.5 * c[..., 0]) ** (1.0 / n))
    return 2.0 * jnp.max(jnp.stack(terms, axis=-1), axis=-1) * 1.0001 + 1e-6


def spectral_abscissa(c, iters: int = 24):
    """max Re of the roots of a monic polynomial (ascending coefficients), by bisection on [-R, R]."""
    R = root_bound(c)

    def body(_, lohi):
        lo, hi = lohi
        mid = 0.5 * (lo + hi)
        st = routh_stable(taylor_shift(c, mid))
        return jnp.where(st, lo, mid), jnp.where(st, mid, hi)

    lo, hi = jax.lax.fori_loop(0, iters, body, (-R, R))
    return 0.5 * (lo + hi)


def check(M, C, Ks, K_ref=None, iters: int = 24):
    """(stable, max_real_eig [1/s]) of M x'' + C x' + Ks x = 0. K_ref sets the frequency scale."""
    c, w0 = char_poly(M, C, Ks, K_ref)
    return routh_stable(c), w0 * spectral_abscissa(c, iters)


def eigvals_numpy(M, C, Ks):
    """Reference eigenvalues of the 6x6 state matrix (numpy, CPU; tests and the baseline only)."""
    import numpy as np
    M, C, Ks = (np.asarray(x, dtype=np.float64) for x in (M, C, Ks))
    Minv = np.linalg.inv(M)
    n = M.shape[-1]
    top = np.concatenate([np.zeros_like(M), np.broadcast_to(np.eye(n), M.shape)], axis=-1)
    bot = np.concatenate([-Minv @ Ks, -Minv @ C], axis=-1)
    return np.linalg.eigvals(np.concatenate([top, bot], axis=-2))
