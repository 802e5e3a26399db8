"""Angles and step-response metrics (pure JAX)."""
from __future__ import annotations

import jax.numpy as jnp

RAD2DEG = 57.29577951308232


def zyx_angles_deg(R):
    """(pitch, roll, yaw) in degrees of a world-from-body rotation R = Rz(yaw) Ry(pitch) Rx(roll).
    x is the flight axis, z up; pitch > 0 is a right-hand rotation about +y (tips the +x edge down)."""
    pitch = jnp.arcsin(jnp.clip(-R[..., 2, 0], -1.0, 1.0))
    roll = jnp.arctan2(R[..., 2, 1], R[..., 2, 2])
    yaw = jnp.arctan2(R[..., 1, 0], R[..., 0, 0])
    return pitch * RAD2DEG, roll * RAD2DEG, yaw * RAD2DEG


def final_mean(t, x, window_s):
    """Mean of x over the samples with t >= t_end - window_s."""
    mask = t >= (t[-1] - window_s - 1e-6)
    return jnp.sum(jnp.where(mask, x, 0.0)) / jnp.maximum(jnp.sum(mask), 1)


def overshoot(x, final):
    """Largest excursion past the final value, in the direction of travel from x[0] to final (>= 0)."""
    s = jnp.sign(final - x[0])
    s = jnp.where(s == 0, 1.0, s)
    return jnp.maximum(jnp.max((x - final) * s), 0.0)


def settling_time(t, x, final, tol):
    """First time after which |x - final| <= tol for good; 0 if always inside, NaN if the last sample is
    outside (never settled)."""
    out = jnp.abs(x - final) > tol
    idx = jnp.arange(x.shape[0])
    last_out = jnp.max(jnp.where(out, idx, -1))
    n = x.shape[0]
    ts = jnp.where(last_out < 0, t[0], t[jnp.minimum(last_out + 1, n - 1)])
    return jnp.where(last_out == n - 1, jnp.nan, ts)
