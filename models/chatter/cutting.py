"""Milling force with displacement feedback (the paper's Eqs. 2-5), written in the cutting frame.

Cutting frame (right-handed): X = feed direction, Z = tool axis pointing out of the workpiece
(tip -> spindle), Y = Z x X. The cutter turns clockwise seen from the spindle (a right-hand cutter, M03);
the tooth angle phi is measured from +Y towards +X, so a tooth at phi sits at r = (sin phi, cos phi) from
the tool axis and the nominal chip is h = f_z sin(phi) = (feed vector) . r. Up milling enters at phi = 0
(the +Y side), down milling exits at phi = pi (the -Y side). This is the frame of Altintas' milling
dynamics (feed along X).

The paper writes the same model in its own frame, whose feed axis is +Y_p: the chip normal there is
(-cos phi, sin phi) and h = f_z sin phi hold only with the feed along +Y_p. Its axes are
X_p = -Y, Y_p = X, Z_p = Z (a rotation by -90 deg about Z), i.e. x_paper = P x with
P = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]. Mapped into the cutting frame the paper's terms read

    w   = (Z' sin phi_j, Z' cos phi_j, -h(phi_j))          (paper: (-Z' cos, Z' sin, -h) on x_paper)
    K_s = (-K_tc cos phi_j - K_rc sin phi_j,                 (paper's K_sy, the feed component)
            K_tc sin phi_j - K_rc cos phi_j,                 (minus the paper's K_sx)
            K_ac)

and the displacement-dependent force is F = B(phi) x with B(phi) = sum_j g(phi_j) K_s(phi_j) w(phi_j)^T
(= P^T B_paper P), so the linearised system is M x'' + C x' + (K - B) x = 0. A full slot then has the
classical mean forces: F_X = -N a f_z K_rc / 4 along the feed, F_Y = +N a f_z K_tc / 4 across it.
B is affine in the axial depth: B = B0 + Z' B1 (B1 from the X, Y feedback, B0 from the Z feedback
through h). SI inside: k_* [N/m^2], f_z [m], Z' [m]. Teeth are a traced integer, masked up to MAX_TEETH.
"""
from __future__ import annotations

import math

import jax.numpy as jnp

MAX_TEETH = 16
EDGE_RAD = 1e-4  # the exit sample sits this far inside the cut (the window is half open)

# x_paper = PAPER_FROM_CUTTING @ x_cutting (the paper's frame has its feed along +Y_p)
PAPER_FROM_CUTTING = ((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))


def engagement(immersion, up: bool):
    """Entry and exit angles [rad] for radial immersion a_e/D in (0, 1]: up milling enters at 0,
    down milling exits at pi."""
    width = jnp.arccos(jnp.clip(1.0 - 2.0 * immersion, -1.0, 1.0))
    if up:
        return jnp.zeros_like(width), width
    return math.pi - width, jnp.full_like(width, math.pi)


def tooth_angles(teeth, entry, exit_, n_phi: int):
    """Tooth angles swept through one tooth period: n_phi uniform samples plus the entry and
    (just inside) the exit angle folded into the period, where c(phi) jumps. Shape [n_phi + 2].
    (Only the frozen-angle eigen check samples; Eq. 12's worst case is exact, see exact.py.)"""
    period = 2.0 * math.pi / teeth
    k = jnp.arange(n_phi, dtype=entry.dtype)
    uniform = k * (period / n_phi)
    edges = jnp.stack([jnp.mod(entry, period), jnp.mod(exit_ - EDGE_RAD, period)])
    return jnp.concatenate([uniform, edges])


def force_coefficients(k_tc, k_rc, k_ac, phi):
    """K_s(phi) [3, ...] in the cutting frame, and sin(phi), cos(phi)."""
    s, c = jnp.sin(phi), jnp.cos(phi)
    return jnp.stack([-k_tc * c - k_rc * s, k_tc * s - k_rc * c, jnp.broadcast_to(k_ac, s.shape)]), s, c


def feedback_matrices(phi, teeth, entry, exit_, k_tc, k_rc, k_ac, f_z):
    """(B0, B1) [3,3] each at tooth angle phi (one scalar), summed over the teeth in the cut."""
    j = jnp.arange(MAX_TEETH, dtype=phi.dtype)
    phj = jnp.mod(phi + 2.0 * math.pi * j / teeth, 2.0 * math.pi)
    g = ((phj >= entry) & (phj < exit_) & (j < teeth)).astype(phi.dtype)
    ks, s, c = force_coefficients(k_tc, k_rc, k_ac, phj)     # ks [3, J]
    ksg = ks * g
    zero = jnp.zeros_like(s)
    w1 = jnp.stack([s, c, zero])                             # per unit Z'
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
    and the mean static cutting force per unit axial depth f [N/m] (= mean of h K_s = f_z B1[:, X])."""
    iss, icc, isc, i_s, i_c = _integrals(entry, exit_)
    n = teeth / (2.0 * math.pi)
    # rows: K_s X, Y, Z; columns: w_X/Z' = sin, w_Y/Z' = cos
    b1 = jnp.stack([
        jnp.stack([-k_tc * isc - k_rc * iss, -k_tc * icc - k_rc * isc]),
        jnp.stack([k_tc * iss - k_rc * isc, k_tc * isc - k_rc * icc]),
        jnp.stack([k_ac * i_s, k_ac * i_c]),
    ]) * n
    f = f_z * b1[:, 0]
    zero = jnp.zeros_like(f)
    B1 = jnp.concatenate([b1, zero[:, None]], axis=1)
    B0 = jnp.concatenate([jnp.zeros((3, 2), f.dtype), -f[:, None]], axis=1)
    return B0, B1, f
