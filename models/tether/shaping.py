"""Baseline speed commands for the steady objective (sweep tune), at the same final speed: the step, a linear
ramp over profile_duration_s, and the ZV and ZVD input shapers (Singer and Seering 1990) designed from the
frequency and damping of a free swing of the same model.

Free swing: the configuration released from its initial tilt, hovering (flight_speed 0) in the air flow it
meets in steady flight (wind_speed - flight_speed: only the relative air velocity enters the drag; no gust), recorded
over its duration. The channel's deviation from its final value gives the damped period Td (the median
time between every other zero crossing) and the damping ratio from the logarithmic decrement of successive half-cycle
peaks, ln(a_k / a_{k+1}) = zeta pi / sqrt(1 - zeta^2) (a least-squares line through ln a_k).

Shapers (K = exp(-zeta pi / sqrt(1 - zeta^2))): ZV impulses [1, K] / (1 + K) at [0, Td/2]; ZVD
[1, 2K, K^2] / (1 + K)^2 at [0, Td/2, Td]. The command is the step convolved with them: a staircase of the
reference speed, put into the schedule (flight offsets, 3 rows). Their manoeuvre times are Td/2 and Td.
Every baseline, and the free swing, is open loop: the swing feedback's gains are 0 in them.
"""
from __future__ import annotations

import math
from typing import Callable, Mapping, NamedTuple

import numpy as np

from sweep.model import ParamError
from . import profile

NAMES = ("step", "ramp", "zv", "zvd")
OPEN_LOOP_ZEROS = ("swing_k_angle_m_per_s_per_rad", "swing_k_rate_m_per_rad")   # every baseline is open loop
SCHEDULE_ROWS = 3          # every baseline's schedule has this many rows (one compiled program for all)


class Swing(NamedTuple):
    period_s: float     # damped period Td
    zeta: float         # damping ratio
    crossings: int      # zero crossings the estimate used


def _crossings(t, dev):
    s = np.sign(dev)
    idx = np.flatnonzero(s[1:] * s[:-1] < 0)
    return idx, t[idx] - dev[idx] * (t[idx + 1] - t[idx]) / (dev[idx + 1] - dev[idx])   # linear interpolation


def free_swing(t: np.ndarray, y: np.ndarray, tail: float = 0.2) -> Swing:
    """Damped period and damping ratio of the decaying oscillation y(t) about its final value: the mean of
    the last `tail` of the samples, then (once a period is known) the mean over the whole periods inside
    the last third of the run, which an undecayed swing does not bias."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    final = np.mean(y[-max(1, int(len(y) * tail)):])
    for _ in range(2):
        idx, tc = _crossings(t, y - final)
        if len(idx) < 3:
            raise ValueError(f"free swing: {len(idx)} zero crossings in {t[-1]:.1f} s, too few to measure a "
                             f"period (lengthen duration_s or lower the damping)")
        period = float(np.median(tc[2:] - tc[:-2]))   # whole periods: no bias from the offset
        whole = [c for c in tc if c >= t[-1] - max(period, (t[-1] - t[0]) / 3)]
        if len(whole) >= 3:
            n = (len(whole) - 1) // 2 * 2        # an even number of half periods
            inside = (t >= whole[0]) & (t < whole[n])
            final = float(np.mean(y[inside]))
    dev = y - final
    idx, tc = _crossings(t, dev)
    period = float(np.median(tc[2:] - tc[:-2]))   # whole periods: no bias from the offset
    peaks = np.array([np.max(np.abs(dev[a:b + 1])) for a, b in zip(idx[:-1], idx[1:])])
    peaks = peaks[peaks > 0]
    if len(peaks) >= 2:
        slope = np.polyfit(np.arange(len(peaks)), np.log(peaks), 1)[0]
        d = max(-float(slope), 0.0)
        zeta = d / math.sqrt(math.pi ** 2 + d * d)
    else:
        zeta = 0.0
    return Swing(period, zeta, len(idx))


def shaper(kind: str, swing: Swing) -> tuple[np.ndarray, np.ndarray]:
    """(times s, amplitudes summing to 1) of the ZV or ZVD shaper."""
    z = min(swing.zeta, 0.99)
    k = math.exp(-z * math.pi / math.sqrt(1 - z * z))
    td = swing.period_s
    if kind == "zv":
        return np.array([0.0, td / 2]), np.array([1.0, k]) / (1 + k)
    return np.array([0.0, td / 2, td]), np.array([1.0, 2 * k, k * k]) / (1 + k) ** 2


def staircase(v: float, times: np.ndarray, amps: np.ndarray) -> list[list[float]]:
    """Schedule rows [t_s, flight offset, 0] making the reference v * (sum of the impulses so far), padded to
    SCHEDULE_ROWS rows by repeating the last."""
    done = np.cumsum(amps)
    rows = [[float(t), float(-v * (1.0 - c)), 0.0] for t, c in zip(times, done)]
    rows[-1][1] = 0.0            # the full speed from the last impulse on, exactly
    return rows + [rows[-1]] * (SCHEDULE_ROWS - len(rows))


def designs(names, traced: Mapping[str, np.ndarray], simulate: Callable[[dict], dict],
            channel: str) -> tuple[dict, dict]:
    """({label: traced parameter values}, {what was measured}) of the named baselines for the configuration
    `traced` (numpy values); simulate(traced) -> traces of one configuration (host arrays)."""
    traced = {k: np.asarray(v) for k, v in traced.items()}
    sched = traced["schedule"]
    if np.any(sched != 0):
        raise ParamError("schedule", sched.tolist(), "the baseline designs put their staircases into the schedule: "
                         "leave it at its default [[0, 0, 0]] in a study with baselines")
    v, k, T = float(traced["flight_speed"]), traced["speed_profile"].shape[0], float(traced["profile_duration_s"])
    zeros = np.zeros((SCHEDULE_ROWS, 3), dtype=sched.dtype)
    flat = np.zeros_like(traced["speed_profile"])
    # open-loop commands: the swing feedback's gains at 0 (its correction is then exactly 0)
    open_loop = {g: np.zeros_like(traced[g]) for g in OPEN_LOOP_ZEROS if g in traced}
    out, info = {}, {}
    if "step" in names:
        out["step"] = {"speed_profile": flat, "schedule": zeros, **open_loop}
    if "ramp" in names:
        out["ramp"] = {"speed_profile": profile.knots_of(lambda t: -v * (1 - t / T), k, T).astype(flat.dtype),
                       "schedule": zeros, **open_loop}
    if {"zv", "zvd"} & set(names):
        free = {**traced, "flight_speed": np.asarray(0.0, traced["flight_speed"].dtype),
                "wind_speed": np.asarray(traced["wind_speed"] - v, traced["wind_speed"].dtype),
                "speed_profile": flat, "schedule": zeros, **open_loop,
                "gust_amplitude_m_per_s": np.zeros_like(traced["gust_amplitude_m_per_s"])}
        tr = simulate(free)
        try:
            swing = free_swing(tr["t_s"], tr[channel])
        except ValueError as e:
            raise ParamError("duration_s", float(tr["t_s"][-1]), f"the ZV/ZVD baselines measure a free swing over "
                             f"the run: {e}") from None
        info = {"free_swing_period_s": swing.period_s, "free_swing_zeta": swing.zeta,
                "free_swing_crossings": swing.crossings, "free_swing_air_m_s": float(traced["wind_speed"] - v)}
        for kind in ("zv", "zvd"):
            if kind in names:
                times, amps = shaper(kind, swing)
                out[kind] = {"speed_profile": flat, "schedule": np.asarray(staircase(v, times, amps), sched.dtype),
                             **open_loop}
                info[f"{kind}_duration_s"] = float(times[-1])
    return {n: out[n] for n in names}, info
