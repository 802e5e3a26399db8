"""The discrete gust: a "1-cosine" pulse of the air velocity along +x added to the wind.

    w_g(t) = A/2 (1 - cos(2 pi (t - t_0) / T_g))   for t_0 <= t <= t_0 + T_g,   0 elsewhere

A = gust_amplitude_m_per_s (the peak, reached at t_0 + T_g / 2; its sign is the direction along x: with the
air along -x, a negative A strengthens the headwind), t_0 = gust_onset_s, T_g = gust_duration_s. The shape
is the discrete gust of aeronautical practice (CS-25.341 and MIL-STD-1797's "1-cosine" gust, given there
over a gradient distance H; here over time, T_g = 2 H / V for a flight at V). It is C1 in t: the air
velocity and its rate are continuous at t_0 and t_0 + T_g, so the drag (explicit, one step lagged) never
sees a jump, and the pulse is differentiable in A, t_0 and T_g. A = 0 adds exactly 0 (every term is a
product with A).
"""
from __future__ import annotations

import numpy as np


def speed(t, amplitude, onset_s, duration_s, xp=np):
    """The gust's air velocity (m/s, along +x) at time t (s)."""
    s = (t - onset_s) / duration_s
    on = (s >= 0) & (s <= 1)
    return xp.where(on, 0.5 * amplitude * (1.0 - xp.cos(2.0 * np.pi * s)), 0.0 * amplitude)
