"""The paper's mode-coupling criterion (spec Eq. 12) and its critical axial depth, in the cutting frame.

Row i of M x'' + C x' + (K - B(phi)) x = 0 with x = A e^{pt} gives a_i p^2 + b_i p + c_i = 0,
a_i = (M A)_i, b_i = (C A)_i, c_i = (K A)_i - (B(phi) A)_i. Eq. 12 is c_i > 0 "with a_i, b_i > 0".

Deformation ratio coefficients A (unit vector; the spec leaves their definition open):
  "deflection" (default): A = K^-1 f / |K^-1 f|, the direction of the static tool-tip deflection under the
      tooth-period-mean cutting force f. Independent of the axial depth (f scales with Z').
  "mode": the lowest structural mode shape (K v = w^2 M v, smallest w), signed so that A . f >= 0.
Both are independent of Z', so c is affine in Z' and the critical depth has a closed form.

Sign convention (static `eq12_sign`): A and -A describe the same vibration but flip the sign of a_i, b_i
and c_i together. "premise" (default) multiplies row i by sign(a_i), i.e. picks the sign of A that makes
the paper's premise a_i > 0 true, so the margin is sign(a_i)·(left - right of Eq. 12). "literal" takes
left minus right as written (with this A a slot cut then reads unstable at zero depth in x and y,
because the mean force points along -X and -Y).
"""
from __future__ import annotations

import jax.numpy as jnp

from .robot import sym_inv3


def _unit(v):
    n = jnp.sqrt(jnp.sum(v * v))
    return v / jnp.where(n > 0, n, 1.0)


def lowest_mode(K, M):
    """Mode shape of the smallest generalised eigenvalue of (K, M), M-orthonormal then unit length."""
    L = jnp.linalg.cholesky(M)
    Linv = jnp.linalg.inv(L)
    S = Linv @ K @ Linv.T
    _, U = jnp.linalg.eigh(0.5 * (S + S.T))
    return Linv.T @ U[:, 0]


def deformation_ratio(K, M, f, kind: str):
    if kind == "deflection":
        Kinv, _ = sym_inv3(K)
        return _unit(Kinv @ f)
    if kind == "mode":
        v = _unit(lowest_mode(K, M))
        return jnp.where(jnp.dot(v, f) >= 0, v, -v)
    raise ValueError(f"deformation must be 'deflection' or 'mode', not {kind!r}")


def row_signs(M, A, convention: str):
    if convention == "literal":
        return jnp.ones(3, A.dtype)
    if convention == "premise":
        return jnp.where(M @ A >= 0, 1.0, -1.0).astype(A.dtype)
    raise ValueError(f"eq12_sign must be 'premise' or 'literal', not {convention!r}")


def margin_terms(K, A, s, B0, B1):
    """c = alpha - Z' beta per tooth angle and row: alpha, beta [..., 3] for B0, B1 [..., 3, 3]."""
    KA = K @ A
    alpha = s * (KA - B0 @ A)
    beta = s * (B1 @ A)
    return alpha, beta


def margins(K, A, s, B0, B1, depth_m):
    """sign-corrected left minus right side of Eq. 12 [N/m] (A is dimensionless), per row."""
    alpha, beta = margin_terms(K, A, s, B0, B1)
    return alpha - depth_m * beta


def depth_limit(alpha, beta):
    """Largest Z' [m] with alpha - Z' beta > 0 for every sample (0 if violated at zero depth, inf if never)."""
    lim = jnp.where(alpha <= 0, 0.0, jnp.where(beta > 0, alpha / jnp.where(beta > 0, beta, 1.0), jnp.inf))
    return jnp.min(lim)


def premise(M, C, A, s):
    """True where the paper's premise holds after the sign choice: a_i > 0 and b_i > 0 for all rows."""
    return jnp.all(s * (M @ A) > 0) & jnp.all(s * (C @ A) > 0)
