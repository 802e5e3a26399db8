"""Milling force with displacement feedback (spec Eqs. 2-5), in the cutting frame.

Cutting frame: X = feed direction, Z = tool axis pointing out of the workpiece (tip -> spindle),
Y = Z x X. Tooth angle phi as in the spec (chip thickness h = f_z sin(phi); a tooth cuts while
entry <= phi < exit). SI inside: k_* [N/m^2], f_z [m], Z' [m].

Tooth j of N sits at phi_j = phi + 2 pi j / N. The displacement-dependent force is F = B(phi) x with

    B(phi) = sum_j g(phi_j) K_s(phi_j) w(phi_j)^T,   w = (-Z' cos phi_j, Z' sin phi_j, -h(phi_j))
    K_s = (-K_tc sin + K_rc cos, -K_tc cos - K_rc sin, K_ac)

so the linearised system is M x'' + C x' + (K - B) x = 0. B is affine in the axial depth:
B = B0 + Z' B1 (B1 from the X, Y feedback, B0 from the Z feedback through h).
Teeth are a traced integer, handled by masking up to MAX_TEETH.
"""
from __future__ import annotations

import math

import jax.numpy as jnp

MAX_TEETH = 16
EDGE_RAD = 1e-4  # the exit sample sits this far inside the cut (the window is half open)


def engagement(immersion, up: bool):
    """Entry and exit angles [rad] for radial immersion a_e/D in (0, 1]: up milling enters at 0,
    down milling exits at pi."""
    width = jnp.arccos(jnp.clip(1.0 - 2.0 * immersion, -1.0, 1.0))
    if up:
        return jnp.zeros_like(width), width
    return math.pi - width, jnp.full_like(width, math.pi)


def tooth_angles(teeth, entry, exit_, n_phi: int):
    """Tooth angles swept through one tooth period: n_phi uniform samples plus the entry and
    (just inside) the exit angle folded into the period, where c(phi) jumps. Shape [n_phi + 2]."""
    period = 2.0 * math.pi / teeth
    k = jnp.arange(n_phi, dtype=entry.dtype)
    uniform = k * (period / n_phi)
    edges = jnp.stack([jnp.mod(entry, period), jnp.mod(exit_ - EDGE_RAD, period)])
    return jnp.concatenate([uniform, edges])


def _coefficients(k_tc, k_rc, k_ac, phi):
    s, c = jnp.sin(phi), jnp.cos(phi)
    return jnp.stack([-k_tc * s + k_rc * c, -k_tc * c - k_rc * s, jnp.broadcast_to(k_ac, s.shape)]), s, c


def feedback_matrices(phi, teeth, entry, exit_, k_tc, k_rc, k_ac, f_z):
    """(B0, B1) [3,3] each at tooth angle phi (one scalar), summed over the teeth in the cut."""
    j = jnp.arange(MAX_TEETH, dtype=phi.dtype)
    phj = jnp.mod(phi + 2.0 * math.pi * j / teeth, 2.0 * math.pi)
    g = ((phj >= entry) & (phj < exit_) & (j < teeth)).astype(phi.dtype)
    ks, s, c = _coefficients(k_tc, k_rc, k_ac, phj)          # ks [3, J]
    ksg = ks * g
    zero = jnp.zeros_like(s)
    w1 = jnp.stack([-c, s, zero])                            # per unit Z'
    w0 = jnp.stack([zero, zero, -f_z * s])
    return ksg @ w0.T, ksg @ w1.T


def _integrals(entry, exit_):
    """Integrals over [entry, exit] of sin^2, cos^2, sin cos, sin, cos."""
    d = exit_ - entry
    s2 = jnp.sin(2 * exit_) - jnp.sin(2 * entry)
    iss = 0.5 * d - 0.25 * s2
    icc = 0.5 * d + 0.25 * s2
    isc = 0.5 * (jnp.sin(exit_) ** 2 - jnp.sin(entry) ** 2)
    i_s = jnp.cos(entry) - jnp.cos(exit_)
    i_c = jnp.sin(exit_) - jnp.sin(entry)
    return iss, icc, isc, i_s, i_c


def mean_matrices(teeth, entry, exit_, k_tc, k_rc, k_ac, f_z):
    """Tooth-period averages of B0, B1 (closed form: N/(2 pi) times the integral over the cut arc)
    and the mean static cutting force per unit axial depth f [N/m] (= mean of h K_s)."""
    iss, icc, isc, i_s, i_c = _integrals(entry, exit_)
    n = teeth / (2.0 * math.pi)
    # rows: K_sx, K_sy, K_sz; columns: w_x/Z' = -cos, w_y/Z' = sin, w_z = -f_z sin
    b1 = jnp.stack([
        jnp.stack([k_tc * isc - k_rc * icc, -k_tc * iss + k_rc * isc]),
        jnp.stack([k_tc * icc + k_rc * isc, -k_tc * isc - k_rc * iss]),
        jnp.stack([-k_ac * i_c, k_ac * i_s]),
    ]) * n
    f = n * f_z * jnp.stack([-k_tc * iss + k_rc * isc, -k_tc * isc - k_rc * iss, k_ac * i_s])
    zero = jnp.zeros_like(f)
    B1 = jnp.concatenate([b1, zero[:, None]], axis=1)
    B0 = jnp.concatenate([jnp.zeros((3, 2), f.dtype), -f[:, None]], axis=1)
    return B0, B1, f
