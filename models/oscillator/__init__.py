"""Analytic test model: a damped harmonic oscillator, integrated with RK4 and known in closed form.

    x'' + 2·zeta·omega·x' + omega^2·x = 0,   x(0) = x0_m,  x'(0) = 0

It exists so that the engine's tests can assert exact values (bucketing, padding, ordering, resume).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from sweep.model import Metric, ModelBase, Output, Param, ParamError, Program


def exact_position(omega, zeta, x0, t):
    """Closed-form x(t) for the under-, critically and over-damped cases (zeta >= 0) and growth (zeta < 0)."""
    wd2 = omega**2 * (1.0 - zeta**2)
    wd = jnp.sqrt(jnp.abs(wd2))
    decay = jnp.exp(-zeta * omega * t)
    safe_wd = jnp.where(wd > 1e-9, wd, 1.0)
    under = jnp.cos(wd * t) + zeta * omega / safe_wd * jnp.sin(wd * t)
    over = jnp.cosh(wd * t) + zeta * omega / safe_wd * jnp.sinh(wd * t)
    crit = 1.0 + omega * t
    shape = jnp.where(wd <= 1e-9, crit, jnp.where(wd2 > 0, under, over))
    return x0 * decay * shape


def _rk4_rollout(omega, zeta, x0, duration, n_steps):
    dt = duration / n_steps

    def f(s):
        x, v = s
        return jnp.stack([v, -2.0 * zeta * omega * v - omega**2 * x])

    def step(s, _):
        k1 = f(s)
        k2 = f(s + 0.5 * dt * k1)
        k3 = f(s + 0.5 * dt * k2)
        k4 = f(s + dt * k3)
        s = s + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return s, s[0]

    s0 = jnp.stack([x0, jnp.zeros_like(x0)])
    s, xs = jax.lax.scan(step, s0, None, length=n_steps)
    return s, jnp.concatenate([x0[None], xs])


class Oscillator(ModelBase):
    name = "oscillator"
    figures_module = "figures"
    time_trace = "t_s"
    description = "damped harmonic oscillator (analytic test model)"
    params = (
        Param("omega_rad_s", "rad/s", 2.0, "natural angular frequency", low=0.0, high=1e4, low_open=True),
        Param("zeta", "-", 0.1, "damping ratio (negative: growth, used to test divergence)", low=-10.0, high=10.0),
        Param("x0_m", "m", 1.0, "initial displacement", low=-1e3, high=1e3),
        Param("duration_s", "s", 10.0, "simulated time", low=0.0, high=1e4, low_open=True),
        Param("n_steps", "-", 200, "RK4 steps (structural: scan length and trace length)", kind="int",
              static=True, low=1, high=1_000_000),
        Param("tag", "-", "a", "free label, static (used to test bucketing)", kind="str"),
    )
    metrics = (
        Metric("x_final_m", "m", "x(duration) by RK4", better="none"),
        Metric("x_exact_m", "m", "x(duration) in closed form", better="none"),
        Metric("v_final_m_s", "m/s", "x'(duration) by RK4", better="none"),
        Metric("energy_final_j_per_kg", "J/kg", "0.5·v^2 + 0.5·omega^2·x^2 at the end", better="none"),
        Metric("x_min_m", "m", "smallest x over the run", better="none"),
    )
    traces = (
        Metric("t_s", "s", "time"),
        Metric("x_m", "m", "position"),
    )

    def check(self, table) -> None:
        # RK4 is stable for omega*dt < 2.78; beyond that the numbers would be garbage, not "divergence".
        dt = table["duration_s"] / table["n_steps"]
        bad = table.index[(table["omega_rad_s"] * dt) > 2.5]
        if len(bad):
            i = bad[0]
            raise ParamError("omega_rad_s", float(table.loc[i, "omega_rad_s"]),
                             "omega_rad_s·duration_s/n_steps must be <= 2.5 for RK4 (increase n_steps)",
                             f"row {i}")

    def plan_warnings(self, table) -> list[str]:
        # RK4 on x'' = -omega^2 x multiplies the amplitude by |R(i·h)| per step, h = omega·dt, with
        # R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24: |R(i·h)|^2 = (1 - h^2/2 + h^4/24)^2 + (h - h^3/6)^2
        # = 1 - h^6/72 + h^8/576 (< 1 for the h <= 2.5 `check` allows), so after n_steps the run keeps
        # |R|^n_steps of the amplitude and loses 1 - |R|^n_steps of it: a fraction in [0, 1), ~n h^6/144 when small.
        h = table["omega_rad_s"] * table["duration_s"] / table["n_steps"]
        kept = (1.0 - h**6 / 72.0 + h**8 / 576.0).clip(lower=0.0) ** (table["n_steps"] / 2.0)
        lost = 1.0 - kept
        bad = lost > 1e-3
        if not bad.any():
            return []
        i = lost.idxmax()
        return [f"{int(bad.sum())} rows have omega_rad_s·duration_s/n_steps up to {h[i]:.2f}: RK4 loses about "
                f"{lost[i]:.1%} of the amplitude over the run by its own damping (row {i}: "
                f"{kept[i]:.3g} of it is left); raise n_steps for x_final_m to match x_exact_m"]

    def build(self, static):
        n_steps = int(static["n_steps"])

        def evaluate(p, prepared):  # no prepare step: prepared is None
            omega, zeta, x0, dur = p["omega_rad_s"], p["zeta"], p["x0_m"], p["duration_s"]
            (x, v), xs = _rk4_rollout(omega, zeta, x0, dur, n_steps)
            metrics = {
                "x_final_m": x,
                "x_exact_m": exact_position(omega, zeta, x0, dur),
                "v_final_m_s": v,
                "energy_final_j_per_kg": 0.5 * v**2 + 0.5 * omega**2 * x**2,
                "x_min_m": jnp.min(xs),
            }
            t = jnp.linspace(0.0, 1.0, n_steps + 1) * dur
            return Output(metrics=metrics, traces={"t_s": t, "x_m": xs})

        return Program(evaluate=evaluate, bytes_per_config=64 * (n_steps + 1) + 1024)


MODEL = Oscillator()
