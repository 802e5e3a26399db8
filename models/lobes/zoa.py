"""Zeroth-order approximation (Altintas & Budak 1995): the periodic H(t) replaced by its tooth-period mean Hm.

Regeneration at chatter frequency w with a tool-tip receptance Phi(i w) (system.frf_rows):
    F = a (1 - e^{-i w T}) Hm Phi(i w) F
so a non-trivial F needs an eigenvalue lambda of Phi[:2] Hm (2 x 2) with a (1 - e^{-i w T}) lambda = 1, i.e.
(writing theta = w T)
    Re(e^{-i theta/2} lambda) = 0           (phase condition: selects the speeds for a given w)
    a = 1 / (2 Re lambda) > 0              (critical depth at that root).
For a given speed this is solved over a grid of chatter frequencies: the phase function
s(w) = Re(e^{-i w T/2} lambda(w)) = cos(wT/2) Re lambda + sin(wT/2) Im lambda is continuous in w (no atan2 branch),
each sign change between neighbouring grid points (eigenvalue branches matched by nearest distance) is a
root, linearly interpolated; the critical depth is the smallest positive a over the roots (inf: no root on
the grid). Same formulas as the textbook's a_lim = -2 pi Lambda_R (1 + kappa^2) / (N K_t),
Omega = 60 w / (N (eps + 2 k pi)), eps = pi - 2 psi, written with Hm (= N K_t A0 / (4 pi) in its notation).

The grid: half of the n_w points uniform over the search range, the other half shared by the modes, each
mode's share uniform on f_i (1 +- WINDOW zeta_i). A lightly damped mode has a half-power band of 2 zeta_i f_i
only (0.43 Hz for 1 % at 21.5 Hz): a uniform grid over a range set by a heavily damped mode (a robot
tool tip: 1 % and 47 % in one structure, range 15-710 Hz, 512 points = 1.4 Hz steps) stepped over its roots
and reported 3.3 mm where the converged grid gives 1.07 mm.

The lambda grid depends on the structure and the cut only (not on speed or depth): `prepare` once per
(system, cut), then `critical_depth` per speed costs O(n_w) (one complex exponential and a few
multiply-adds per grid point).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .system import Dynamics, frf_rows

WINDOW = 10.0        # dense points on f_i (1 +- WINDOW zeta_i)
MIN_ZETA = 1e-4      # floor of the window's half width (undamped modes)


class ZoaGrid(NamedTuple):
    w: jnp.ndarray         # [n_w] grid frequencies, ascending [rad/s]
    lam: jnp.ndarray       # [2, n_w] complex eigenvalues of Phi[:2] Hm, 1/m
    lam_next: jnp.ndarray  # [2, n_w] the eigenvalue at j+1 matched to branch b at j (last column repeats)


def frequency_range(dyn: Dynamics):
    """Chatter-frequency search range [rad/s]: 0.7 x the lowest natural frequency to the highest times
    min(1 + 50 zeta_max, 4) (a root at w/w_n - 1 = x needs a ~ x / (2 zeta) times the minimum depth)."""
    lo = 0.7 * dyn.f_lo_hz
    hi = dyn.f_hi_hz * jnp.minimum(1.0 + 50.0 * dyn.zeta_max, 4.0)
    return 2.0 * math.pi * lo, 2.0 * math.pi * hi


def frequency_grid(dyn: Dynamics, n_w: int):
    """[n_w] ascending grid [rad/s]: uniform on the range plus a uniform window around each mode."""
    lo, hi = frequency_range(dyn)
    n = dyn.f_modes_hz.shape[0]
    per_mode = (n_w // 2) // n
    uniform = lo + (hi - lo) * jnp.linspace(0.0, 1.0, n_w - n * per_mode, dtype=lo.dtype)
    u = jnp.linspace(-1.0, 1.0, per_mode, dtype=lo.dtype)
    half = WINDOW * jnp.maximum(dyn.zeta_modes, MIN_ZETA)
    dense = 2.0 * math.pi * dyn.f_modes_hz[:, None] * (1.0 + half[:, None] * u[None, :])
    return jnp.sort(jnp.concatenate([uniform, jnp.clip(dense, lo, hi).reshape(-1)]))


def _eig2(G):
    tr = G[..., 0, 0] + G[..., 1, 1]
    det = G[..., 0, 0] * G[..., 1, 1] - G[..., 0, 1] * G[..., 1, 0]
    sq = jnp.sqrt(0.25 * tr * tr - det)
    return jnp.stack([0.5 * tr + sq, 0.5 * tr - sq])


def prepare(dyn: Dynamics, Hm, n_w: int) -> ZoaGrid:
    w = frequency_grid(dyn, n_w)
    G = jax.vmap(lambda wi: frf_rows(dyn, wi) @ Hm.astype(jnp.result_type(Hm.dtype, jnp.complex64)))(w)
    lam = _eig2(G)                                          # [2, n_w]
    a, b = lam[:, :-1], lam[:, 1:]
    straight = jnp.abs(a[0] - b[0]) + jnp.abs(a[1] - b[1])
    swapped = jnp.abs(a[0] - b[1]) + jnp.abs(a[1] - b[0])
    nxt = jnp.where((swapped < straight)[None], b[::-1], b)
    nxt = jnp.concatenate([nxt, lam[:, -1:]], axis=1)
    return ZoaGrid(w, lam, nxt)


def critical_depth(grid: ZoaGrid, period_s):
    """(critical depth [m] (inf if none), chatter frequency [Hz] at it) for tooth period T [s]."""
    n_w = grid.lam.shape[-1]
    w = grid.w
    w1 = jnp.concatenate([w[1:], w[-1:]])
    z = jnp.exp(-1j * w * (0.5 * period_s))                 # e^{-i w_j T/2}
    z1 = jnp.concatenate([z[1:], z[-1:]])
    s0 = jnp.real(z[None] * grid.lam)
    s1 = jnp.real(z1[None] * grid.lam_next)
    root = (s0 * s1 < 0) & (jnp.arange(n_w) < n_w - 1)   # a select, not .at[].set (a scatter kernel on GPU)
    t = s0 / jnp.where(root, s0 - s1, 1.0)
    lr = (1 - t) * jnp.real(grid.lam) + t * jnp.real(grid.lam_next)
    valid = root & (lr > 0)
    depth = jnp.where(valid, 0.5 / jnp.where(valid, lr, 1.0), jnp.inf)
    k = jnp.argmin(depth.reshape(-1))
    j = k % n_w
    wc = w[j] + (w1[j] - w[j]) * t.reshape(-1)[k]
    dmin = depth.reshape(-1)[k]
    return dmin, jnp.where(jnp.isfinite(dmin), wc / (2.0 * math.pi), jnp.nan)
