"""Closed-form 3x3 linear algebra for the per-(posture x cut) hot path: elementwise in the entries so that
XLA fuses it on GPU (a batched cusolver call per op would be a separate, slower kernel). Once-per-posture
work (IK, M_q solves, structural modes) uses jnp.linalg instead."""
from __future__ import annotations

import jax.numpy as jnp


def sym_inv3(G):
    """Inverse of a symmetric 3x3 by the adjugate; returns (inverse, det)."""
    a, b, c = G[0, 0], G[0, 1], G[0, 2]
    e, f, i = G[1, 1], G[1, 2], G[2, 2]
    A = e * i - f * f
    B = c * f - b * i
    Cc = b * f - c * e
    E = a * i - c * c
    F = b * c - a * f
    I = a * e - b * b
    det = a * A + b * B + c * Cc
    adj = jnp.stack([jnp.stack([A, B, Cc]), jnp.stack([B, E, F]), jnp.stack([Cc, F, I])])
    return adj / det, det


def unit(v):
    """v / |v|; the zero vector stays zero (no NaN)."""
    n = jnp.sqrt(jnp.sum(v * v))
    return v / jnp.where(n > 0, n, 1.0)


def mm(A, B):
    """A @ B for small matrices as multiply + reduce (fuses on GPU; no cuBLAS call, no TF32)."""
    return jnp.sum(A[..., :, :, None] * B[..., None, :, :], axis=-2)


def mv(A, x):
    """A @ x for a small matrix and vector, as multiply + reduce."""
    return jnp.sum(A * x[..., None, :], axis=-1)


def argmax3(x):
    """jnp.argmax of a 3-vector (the first of equal maxima) as compares and selects: a variadic reduce would
    end the fused kernel on GPU."""
    first = x[1] > x[0]
    return jnp.where(x[2] > jnp.where(first, x[1], x[0]), 2, jnp.where(first, 1, 0)).astype(jnp.int32)


def argmin3(x):
    """jnp.argmin of a 3-vector (the first of equal minima), like argmax3."""
    return argmax3(-x)


def rot(R, X):
    """R^T X R."""
    return mm(jnp.swapaxes(R, -1, -2), mm(X, R))
