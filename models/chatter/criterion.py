"""The paper's mode-coupling criterion (its Eq. 12) and its critical axial depth, in the cutting frame.

Row i of M x'' + C x' + (K - B(phi)) x = 0 with x = A e^{pt} gives a_i p^2 + b_i p + c_i = 0,
a_i = (M A)_i, b_i = (C A)_i, c_i = (K A)_i - (B(phi) A)_i. Eq. 12 is c_i > 0 "with a_i, b_i > 0".

Deformation ratio coefficients A (unit vector, signed so that A . f >= 0; the paper leaves them open),
f = the tooth-period-mean cutting force direction:
  "mode" (default): the dominant structural mode under the cut: of the three mode shapes v_k of
      K v = w^2 M v (M-normalised), the one with the largest share (v_k . f)^2 / w_k^2 of the static
      compliance along f. Being a mode shape, every row of Eq. 12 gives the same p^2 = -w_k^2 at zero
      depth, so the rows are consistent (c_i = w_k^2 a_i) and the margins start positive.
  "deflection": A = K^-1 f / |K^-1 f|, the direction of the static tool-tip deflection under f. Not a mode
      shape: with cross stiffness, a row can read unstable at zero depth (c_i and a_i of opposite sign).
  "lowest_mode": the lowest-frequency structural mode shape.
All three are independent of the axial depth Z' (f scales with Z'), so c is affine in Z' and the
critical depth has a closed form. (A dominant mode of the *coupled* system would depend on Z'.)

Sign convention (static `eq12_sign`): A and -A describe the same vibration but flip the sign of a_i, b_i
and c_i together. "premise" (default) multiplies row i by sign(a_i), i.e. picks the sign of A that makes
the paper's premise a_i > 0 true, so the margin is sign(a_i)·(left - right of Eq. 12). "literal" takes
left minus right as printed, in the paper's frame (feed along +Y_p, X_p = -Y of the cutting frame): the
cutting frame's X row is the paper's y row, its Y row minus the paper's x row (PAPER_ROW_SIGN). Rows are
labelled by the cutting-frame axis (X feed, Y across, Z axial) in both conventions.
"""
from __future__ import annotations

import jax.numpy as jnp

from .linalg3 import argmax3, mv, unit



DEFORMATIONS = ("mode", "deflection", "lowest_mode")


def structural_modes(K, M):
    """Squared natural frequencies w^2 [3] (ascending) and M-orthonormal mode shapes (columns) of (K, M).
    Posture-only work (done once per posture in Program.prepare; rotating the frame rotates V)."""
    L = jnp.linalg.cholesky(M)
    Linv = jnp.linalg.inv(L)
    S = Linv @ K @ Linv.T
    w2, U = jnp.linalg.eigh(0.5 * (S + S.T))
    return w2, Linv.T @ U


def deformation_ratio(Kinv, w2, V, f, kind: str):
    """A (unit, A . f >= 0) from the compliance Kinv and the modes (w2, V), all in the cutting frame."""
    if kind == "deflection":
        return unit(mv(Kinv, f))
    if kind in ("mode", "lowest_mode"):
        if kind == "lowest_mode":
            v = V[:, 0]
        else:
            share = jnp.sum(f[:, None] * V, axis=0) ** 2 / w2
            v = mv(V, (jnp.arange(3) == argmax3(share)).astype(V.dtype))
        v = unit(v)
        return jnp.where(jnp.sum(v * f) >= 0, v, -v)   # not jnp.dot: a batched dot is a library call on GPU
    raise ValueError(f"deformation must be one of {DEFORMATIONS}, not {kind!r}")


# The paper's rows in cutting-frame terms: its x row is minus our Y row (X_p = -Y), its y row our X row.
PAPER_ROW_SIGN = (1.0, -1.0, 1.0)


def row_signs(M, A, convention: str):
    if convention == "literal":
        return jnp.asarray(PAPER_ROW_SIGN, A.dtype)
    if convention == "premise":
        return jnp.where(mv(M, A) >= 0, 1.0, -1.0).astype(A.dtype)
    raise ValueError(f"eq12_sign must be 'premise' or 'literal', not {convention!r}")


def margin_terms(K, A, s, b0z, b1x, b1y):
    """c = alpha - Z' beta per row and tooth angle (the sign-corrected left minus right side of Eq. 12 [N/m],
    A dimensionless): alpha, beta [3, T].

    The feedback matrices are passed by their non-zero columns (cutting.py): B0 has only its Z column
    b0z (feedback of Z through h), B1 only its X and Y columns b1x, b1y; each [3, T], T minor so that the
    reductions over the tooth angle run along contiguous memory (5x faster on CPU than [T, 3])."""
    KA = mv(K, A)
    alpha = s[:, None] * (KA[:, None] - b0z * A[2])
    beta = s[:, None] * (b1x * A[0] + b1y * A[1])
    return alpha, beta


def premise(M, C, A, s):
    """True where the paper's premise holds after the sign choice: a_i > 0 and b_i > 0 for all rows."""
    return jnp.all(s * mv(M, A) > 0) & jnp.all(s * mv(C, A) > 0)
