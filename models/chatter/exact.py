"""Exact worst case of Eq. 12 over the tooth angle, and the exact critical depth.

Within one tooth period every tooth enters at the same folded angle e = entry mod (2 pi / N) and leaves at
x = exit mod (2 pi / N), so the period splits into two intervals, [e, x] and [x, e + period], on each of
which the set of teeth in the cut is fixed. There, with phi_j = phi + 2 pi j / N and (cutting.py)
b1x_i = sum_j K_s,i(phi_j) sin phi_j, b1y_i = sum_j K_s,i(phi_j) cos phi_j, b0z_i = -f_z b1x_i, row i of
Eq. 12 is

    alpha_i(phi) - Z' beta_i(phi),  alpha_i = s_i [(K A)_i + f_z A_Z b1x_i],  beta_i = s_i [A_X b1x_i + A_Y b1y_i]

and each of alpha_i, beta_i is p0 + p1 cos(k phi) + p2 sin(k phi) with k = 2 for the X and Y rows (products
of two first-order terms) and k = 1 for the Z row (K_s,Z = K_ac is constant). Hence, per interval:

  * the worst margin at depth Z' is the minimum of rho cos(u - psi) + const over u = k phi in [u_a, u_b]:
    the end points (the limits at the jumps) or u = psi + pi;
  * the critical depth is 1 / max(beta / alpha) (alpha > 0 everywhere, else 0). The stationary points of
    beta / alpha solve p sin u + q cos u + r = 0 with p = a0 c1 - a1 c0, q = a2 c0 - a0 c2, r = a2 c1 - a1 c2
    (alpha = a0 + a1 cos u + a2 sin u, beta = c0 + c1 cos u + c2 sin u): u = asin(-r / rho) - theta or
    pi - asin(-r / rho) - theta, rho = |(p, q)|, theta = atan2(q, p).

Every candidate is a real tooth angle of the interval, so taking the extreme over a superset of the true
extremum's candidates (the arcsin argument is clipped to [-1, 1]; out-of-interval candidates are masked)
gives the exact value, to float32 round-off. Intervals shorter than MIN_INTERVAL_RAD (a cut arc within
that of a whole number of tooth periods, i.e. float32 noise on the engagement angles) are dropped; their
end points are covered by the neighbouring interval.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp

from .cutting import MAX_TEETH

MIN_INTERVAL_RAD = 1e-5
_K = (2.0, 2.0, 1.0)  # harmonic of rows X, Y, Z


class Pieces(NamedTuple):
    """Posture-independent part: per row [3], interval [2], coefficients (const, cos ku, sin ku) [3]."""
    b1x: jnp.ndarray    # [3,2,3] N/m^2
    b1y: jnp.ndarray    # [3,2,3] N/m^2
    phi_a: jnp.ndarray  # [2] rad, interval start (unwrapped)
    phi_b: jnp.ndarray  # [2] rad, interval end
    valid: jnp.ndarray  # [2] bool


def _per_tooth(k_tc, k_rc, k_ac):
    """Per-tooth (const, cos k phi_j, sin k phi_j) coefficients of K_s,i sin phi_j and K_s,i cos phi_j."""
    h = 0.5
    z = jnp.zeros_like(k_tc)
    sin_part = jnp.stack([jnp.stack([-h * k_rc, h * k_rc, -h * k_tc]),     # X: -kt sc - kr s^2
                          jnp.stack([h * k_tc, -h * k_tc, -h * k_rc]),     # Y:  kt s^2 - kr sc
                          jnp.stack([z, z, k_ac + z])])                    # Z:  ka s (k = 1)
    cos_part = jnp.stack([jnp.stack([-h * k_tc, -h * k_tc, -h * k_rc]),    # X: -kt c^2 - kr sc
                          jnp.stack([-h * k_rc, -h * k_rc, h * k_tc]),     # Y:  kt sc - kr c^2
                          jnp.stack([z, k_ac + z, z])])                    # Z:  ka c
    return sin_part, cos_part


def pieces(teeth, entry, exit_, k_tc, k_rc, k_ac) -> Pieces:
    period = 2.0 * math.pi / teeth
    e = jnp.mod(entry, period)
    L1 = jnp.mod(exit_ - entry, period)
    phi_a = jnp.stack([e, e + L1])
    phi_b = jnp.stack([e + L1, e + period])
    valid = (phi_b - phi_a) > MIN_INTERVAL_RAD
    mid = 0.5 * (phi_a + phi_b)
    j = jnp.arange(MAX_TEETH, dtype=entry.dtype)
    delta = 2.0 * math.pi * j / teeth
    phj = jnp.mod(mid[:, None] + delta[None, :], 2.0 * math.pi)                # [2, J]
    g = ((phj >= entry) & (phj < exit_) & (j < teeth)).astype(entry.dtype)
    n = jnp.sum(g, axis=1)                                                        # [2]
    k = jnp.asarray(_K, entry.dtype)[:, None, None]                              # [3,1,1]
    Ck = jnp.sum(g[None] * jnp.cos(k * delta), axis=-1)                          # [3, 2]
    Sk = jnp.sum(g[None] * jnp.sin(k * delta), axis=-1)
    sin_part, cos_part = _per_tooth(k_tc, k_rc, k_ac)                             # [3 rows, 3 coefs]

    def summed(t):   # sum over teeth of a0 + ac cos(k phi_j) + as sin(k phi_j), as coefficients of phi
        a0, ac, as_ = t[:, 0:1], t[:, 1:2], t[:, 2:3]
        return jnp.stack([n[None] * a0, ac * Ck + as_ * Sk, as_ * Ck - ac * Sk], axis=-1)   # [3, 2, 3]

    return Pieces(summed(sin_part), summed(cos_part), phi_a, phi_b, valid)


def _value(c, u):
    return c[..., 0] + c[..., 1] * jnp.cos(u) + c[..., 2] * jnp.sin(u)


def _ends(pc: Pieces):
    k = jnp.asarray(_K, pc.phi_a.dtype)[:, None]
    return k * pc.phi_a[None], k * pc.phi_b[None]            # [3, 2]


def _first_at_or_after(u0, ua):
    return ua + jnp.mod(u0 - ua, 2.0 * math.pi)


def row_coefficients(pc: Pieces, KA, A, s, f_z):
    """alpha, beta coefficients [3 rows, 2 intervals, 3] of one posture x one cut."""
    # KA in the constant coefficient (index 0): a select, not .at[].set (a scatter: its own kernel on GPU)
    const = jnp.where(jnp.arange(3) == 0, KA[:, None, None], 0.0).astype(pc.b1x.dtype)
    alpha = s[:, None, None] * (const + f_z * A[2] * pc.b1x)
    beta = s[:, None, None] * (A[0] * pc.b1x + A[1] * pc.b1y)
    return alpha, beta


def _candidates_min(c, ua, ub):
    """Minimum of c0 + c1 cos u + c2 sin u over [ua, ub] (per row and interval): ends, and u = psi + pi."""
    um = _first_at_or_after(jnp.arctan2(c[..., 2], c[..., 1]) + math.pi, ua)
    cand = jnp.stack([ua, ub, um, um + 2.0 * math.pi], axis=-1)                   # [3,2,4]
    inside = (cand >= ua[..., None]) & (cand <= ub[..., None])
    vals = _value(c[..., None, :], cand)
    return jnp.min(jnp.where(inside, vals, jnp.inf), axis=-1)


def worst_margin(pc: Pieces, alpha, beta, depth_m):
    """Exact minimum over the tooth angle of alpha - Z' beta, per row [3]."""
    ua, ub = _ends(pc)
    m = _candidates_min(alpha - depth_m * beta, ua, ub)
    return jnp.min(jnp.where(pc.valid[None], m, jnp.inf), axis=1)


def critical_depth(pc: Pieces, alpha, beta, active):
    """Largest Z' [m] with alpha - Z' beta > 0 at every tooth angle of every active row (0 if violated at
    zero depth, inf if no depth violates it)."""
    ua, ub = _ends(pc)
    use = active[:, None] & pc.valid[None]
    amin = jnp.min(jnp.where(use, _candidates_min(alpha, ua, ub), jnp.inf))
    a0, a1, a2 = alpha[..., 0], alpha[..., 1], alpha[..., 2]
    c0, c1, c2 = beta[..., 0], beta[..., 1], beta[..., 2]
    p, q, r = a0 * c1 - a1 * c0, a2 * c0 - a0 * c2, a2 * c1 - a1 * c2
    rho = jnp.sqrt(p * p + q * q)
    th = jnp.arctan2(q, p)
    w = jnp.arcsin(jnp.clip(-r / jnp.where(rho > 0, rho, 1.0), -1.0, 1.0))
    r1 = _first_at_or_after(w - th, ua)
    r2 = _first_at_or_after(math.pi - w - th, ua)
    cand = jnp.stack([ua, ub, r1, r1 + 2.0 * math.pi, r2, r2 + 2.0 * math.pi], axis=-1)   # [3,2,6]
    inside = (cand >= ua[..., None]) & (cand <= ub[..., None]) & use[..., None]
    av = _value(alpha[..., None, :], cand)
    bv = _value(beta[..., None, :], cand)
    ratio = jnp.where(inside, bv / jnp.where(av > 0, av, 1.0), -jnp.inf)
    rmax = jnp.max(ratio)
    lim = jnp.where(rmax > 0, 1.0 / jnp.where(rmax > 0, rmax, 1.0), jnp.inf)
    return jnp.where(amin <= 0, 0.0, lim)
