"""One row = structure (modes, matrices or a robot posture) x cut x spindle speed x axial depth.

`prepare(...)` (once per distinct structure x cut x speed, the engine's shared path): the dynamics in the
cutting frame, the interval / mean force matrices, and the critical depth at that speed (SD bisection or ZOA
roots). `row(...)`: the verdict at the row's depth (SD: spectral radius of the monodromy matrix; ZOA: depth
against the critical depth). Robot postures come from the chatter model's public functions
(sweep_models.chatter.evaluate.posture_joints / posture_tcp, frames.feed_rotation); the Eq. 12 verdict for the
side-by-side comparison is sweep_models.chatter.evaluate.cutting + combine, called as they are.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp

from . import critical, cutting, sd, spectral, system, zoa

# 0-6 are the chatter model's codes (same meaning and labels: robot postures pass theirs through)
OK, UNREACHABLE, SINGULAR, NOT_SPD, NON_FINITE, FRAME_UNDEFINED, JOINT_LIMIT, OUT_OF_RANGE = range(8)
STATUS_CODES = {OK: "ok", UNREACHABLE: "unreachable", SINGULAR: "singular", NOT_SPD: "not_positive_definite",
                NON_FINITE: "non_finite", FRAME_UNDEFINED: "frame_undefined", JOINT_LIMIT: "joint_limit",
                OUT_OF_RANGE: "exponential_out_of_range"}
MAX_MODES = 4
MATRIX_KEYS = ("xx", "xy", "xz", "yy", "yz", "zz")


class Settings(NamedTuple):
    """Static (structural) choices of one program."""
    method: str          # "sd" | "zoa"
    up: bool
    n_intervals: int
    n_square: int
    n_freq: int
    n_scan: int
    n_bisect: int
    find_critical: bool


class Prepared(NamedTuple):
    dyn: system.Dynamics
    A0: jnp.ndarray        # [2n, 2n]
    E: jnp.ndarray         # [k, n, n] per-unit-depth coupling per interval (SD)
    period_s: jnp.ndarray
    crit_m: jnp.ndarray    # critical depth at this speed (inf: none up to depth_max), NaN if not computed
    crit_freq_hz: jnp.ndarray
    status: jnp.ndarray


def modal_dynamics(p, n_modes: int, by_mass: bool) -> system.Dynamics:
    g = lambda name: jnp.stack([p[f"mode{i}_{name}"] for i in range(1, n_modes + 1)])  # noqa: E731
    f = g("freq_hz")
    k = g("m_kg") * (2.0 * math.pi * f) ** 2 if by_mass else g("k_n_per_m")
    return system.from_modes(f, g("zeta"), k, system.direction(g("dir_deg"), g("elev_deg")))


def sym3(p, prefix):
    xx, xy, xz, yy, yz, zz = (p[f"{prefix}_{k}"] for k in MATRIX_KEYS)
    return jnp.stack([jnp.stack([xx, xy, xz]), jnp.stack([xy, yy, yz]), jnp.stack([xz, yz, zz])])


def spd(A, n):
    """Leading principal minors of the n x n block positive (Sylvester)."""
    m1 = A[0, 0]
    m2 = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    ok = (m1 > 0) & (m2 > 0)
    if n == 3:
        ok = ok & (jnp.linalg.det(A) > 0)
    return ok


def guarded(K, M, C, good):
    """Replace a bad structure by a harmless one so the factorisations stay finite (row masked anyway)."""
    eye = jnp.eye(K.shape[0], dtype=K.dtype)
    return (jnp.where(good, K, 1e6 * eye), jnp.where(good, M, eye), jnp.where(good, C, 10.0 * eye))


def cut_matrices(p, st: Settings):
    entry, exit_ = cutting.engagement(p["immersion"], st.up)
    coef = (p["k_tc"] * 1e6, p["k_rc"] * 1e6, p["k_ac"] * 1e6)       # N/mm^2 -> N/m^2
    Hi = cutting.interval_matrices(p["teeth"], entry, exit_, *coef, st.n_intervals)
    Hm = cutting.mean_matrix(p["teeth"], entry, exit_, *coef)
    return Hi, Hm


def rho_at(prep: Prepared, depth_m, n_intervals: int, n_square: int):
    Phi, ok = sd.monodromy(prep.A0, prep.E, depth_m, prep.period_s / n_intervals)
    dom = spectral.dominant(Phi, n_square, block=2 * prep.E.shape[1])   # one complex pair per coordinate
    return dom, ok


def prepare(dyn: system.Dynamics, status, p, st: Settings) -> Prepared:
    Hi, Hm = cut_matrices(p, st)
    A0, Minv = system.state_matrix(dyn)
    E = system.coupling(dyn, Minv, Hi)
    T = sd.period_s(p["spindle_rpm"], p["teeth"].astype(A0.dtype))
    prep = Prepared(dyn, A0, E, T, jnp.asarray(jnp.nan, A0.dtype), jnp.asarray(jnp.nan, A0.dtype), status)
    if not st.find_critical:
        return prep
    dmax = p["depth_max_mm"] * 1e-3
    if st.method == "zoa":
        crit, fc = zoa.critical_depth(zoa.prepare(dyn, Hm, st.n_freq), T)
        crit = jnp.where(crit <= dmax, crit, jnp.inf)
    else:
        def f(a):
            dom, _ = rho_at(prep, a, st.n_intervals, st.n_square)
            return dom.rho, dom.angle
        crit, angle = critical.first_unstable(f, dmax, st.n_scan, st.n_bisect)
        fc = chatter_frequency(angle, T, dyn.f_ref_hz)
        fc = jnp.where(jnp.isfinite(crit), fc, jnp.nan)
    return prep._replace(crit_m=crit, crit_freq_hz=fc)


def chatter_frequency(angle, period_s, f_ref_hz):
    """The alias (+-angle / 2 pi + j) / T [Hz], j integer, nearest to f_ref (the most flexible mode)."""
    ft = 1.0 / period_s
    base = angle / (2.0 * math.pi)                   # in [0, 1/2]
    cands = []
    for sgn in (1.0, -1.0):
        x = sgn * base
        j = jnp.round(f_ref_hz / ft - x)
        cands.append((x + j) * ft)
    c = jnp.stack(cands)
    return c[jnp.argmin(jnp.abs(c - f_ref_hz))]


def row(prep: Prepared, depth_mm, st: Settings) -> dict:
    depth = depth_mm * 1e-3
    T = prep.period_s
    out = {"tooth_freq_hz": 1.0 / T, "ref_freq_hz": prep.dyn.f_ref_hz,
           "critical_depth_mm": prep.crit_m * 1e3, "critical_freq_hz": prep.crit_freq_hz}
    nan = jnp.asarray(jnp.nan, T.dtype)
    if st.method == "sd":
        dom, ok = rho_at(prep, depth, st.n_intervals, st.n_square)
        out.update({
            "rho": dom.rho, "rho_upper": dom.rho_upper, "stable": dom.rho < 1.0,
            "floquet_exponent_1_per_s": jnp.log(dom.rho) / T,
            "multiplier_angle_deg": jnp.rad2deg(dom.angle),
            "flip": dom.converged & (dom.angle > math.pi * (1 - 1e-3)),
            "rho_converged": dom.converged,
            "chatter_freq_hz": jnp.where(dom.converged, chatter_frequency(dom.angle, T, prep.dyn.f_ref_hz), nan),
        })
        status = jnp.where((prep.status == OK) & ~ok, OUT_OF_RANGE, prep.status)
    else:
        stable = depth < prep.crit_m
        out.update({"rho": nan, "rho_upper": nan, "stable": stable, "floquet_exponent_1_per_s": nan,
                    "multiplier_angle_deg": nan, "flip": jnp.zeros((), bool), "rho_converged": jnp.zeros((), bool),
                    "chatter_freq_hz": prep.crit_freq_hz})
        status = prep.status
    out["depth_ratio"] = depth / prep.crit_m
    return out, status.astype(jnp.int32)
