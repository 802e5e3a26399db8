"""The speed profile: K knots over [0, T] (T = profile_duration_s) added to the reference flight speed.

    offset(t) = sum_i k_i B_i(t)   for 0 <= t < T,   0 from T on

The knots k_0 .. k_{K-1} sit at t_i = i h, h = T / K, and the offset is 0 (with zero slope) at t_K = T, so
the reference reaches flight_speed (plus the schedule) at T and stays there: the manoeuvre time is T and the
final speed flight_speed, whatever the knots. Between knots the offset is a cubic Hermite segment with
Catmull-Rom slopes m_i = (k_{i+1} - k_{i-1}) / 2h (one-sided (k_1 - k_0) / h at t_0, 0 at t_K): C1 in t, and
linear in the knots, so the loss depends on the knots through a fixed linear map (clean gradients, a
well-conditioned finite-difference check). A monotone cubic (Fritsch-Carlson) would clip the slopes with a
limiter that is not differentiable in the knots and would forbid what shapers do on purpose (slow down
before the final speed); a profile of zeros is the step of the reference at t = 0, exactly (every term is a
product with a zero knot).
"""
from __future__ import annotations

import numpy as np


def hermite_weights(s):
    """(h00, h10, h01, h11) of the cubic Hermite segment at the fraction s in [0, 1]."""
    s2, s3 = s * s, s * s * s
    return 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2


def slopes(knots, h, xp=np):
    """Catmull-Rom slopes at t_0 .. t_K of the values knots + [0] (the last value, at T, is 0, its slope 0)."""
    y = xp.concatenate([knots, xp.zeros((1,), dtype=knots.dtype)])
    if knots.shape[0] == 1:
        return xp.stack([(y[1] - y[0]) / h, y[1] * 0.0])
    first = (y[1] - y[0]) / h
    inner = (y[2:] - y[:-2]) / (2 * h)
    return xp.concatenate([first[None], inner, xp.zeros((1,), dtype=knots.dtype)])


def offset(t, knots, duration_s, xp=np):
    """The profile's offset (m/s) at time t (s) for the knots (m/s) over [0, duration_s]."""
    k = knots.shape[0]
    h = duration_s / k
    u = t / h
    i = xp.clip(xp.floor(u), 0, k - 1).astype(np.int32)
    s = xp.clip(u - i, 0.0, 1.0)
    y = xp.concatenate([knots, xp.zeros((1,), dtype=knots.dtype)])
    m = slopes(knots, h, xp)
    h00, h10, h01, h11 = hermite_weights(s)
    v = h00 * y[i] + h10 * h * m[i] + h01 * y[i + 1] + h11 * h * m[i + 1]
    return xp.where((t >= 0) & (t < duration_s), v, 0.0 * v)


def knots_of(fn, k: int, duration_s: float) -> np.ndarray:
    """The K knots sampling a reference offset fn(t) (m/s, numpy) at t_i = i T / K: e.g. a linear ramp from
    rest, fn(t) = -v (1 - t / T)."""
    return np.asarray([fn(i * duration_s / k) for i in range(k)], dtype=float)
