"""The swing-damping feedback law: the top link's swing, measured at the attachment point, added to the
reference flight speed (static parameter swing_feedback; README, "Swing-damping feedback").

Per MuJoCo step, after mjx.step (from the new qpos, qvel):
  measure   the top link's angle from the vertical in the x-z plane and its rate (deg, deg/s; > 0 toward +x,
            the trace top_angle_deg's angle), and with attach_axes = "xyz" the same in the y-z plane (roll)
  delay     a ring buffer of the last sensor_delay_steps + 1 measurements read sensor_delay_s back, linearly
            interpolated between the two samples around it (differentiable in the delay)
  low-pass  first order, time constant sensor_lowpass_s (backward Euler: stable for every dt)
  washout   the angle minus its own first-order low-pass of time constant swing_washout_s: a steady trail
            angle (the wind's) gives no steady correction, so the final speed stays flight_speed
  law       c = k_angle (angle - washed) + k_rate rate per axis (gains per rad and per rad/s), saturated smoothly at
            swing_ref_max_m_per_s: correction = c_max tanh(c / c_max)
The correction is the reference offset of the next step (x; y with "xyz"). Zero gains give a correction of
exactly 0, so the reference and the whole rollout equal those without the law bit for bit.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .metrics import RAD2DEG


class FeedbackState(NamedTuple):
    """The sensor's and the law's state between two MuJoCo steps."""
    history: jax.Array | None   # [delay_steps + 1, n_axes, 2] ring buffer of raw (angle, rate); None: no delay line
    filtered: jax.Array         # [n_axes, 2] the low-passed delayed (angle deg, rate deg/s)
    washed: jax.Array           # [n_axes] the washout's slow low-pass of the filtered angle (deg)
    correction: jax.Array       # [n_axes] reference offset the next step adds (m/s): x, then y with "xyz"


def _rotation(q):
    """World-from-body rotation of the unit quaternion (w, x, y, z)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
    ])


def measure(quat, omega_body, n_axes: int):
    """[n_axes, 2] (angle deg, rate deg/s) of the top link from its ball joint's quaternion (the drone body
    does not rotate, so it is the link's world orientation) and angular velocity in the link frame (MuJoCo's
    ball-joint qvel): the link axis a = R (0, 0, -1), angle = atan2(a_x, -a_z) (y-z plane: atan2(a_y, -a_z)),
    rate its time derivative with da/dt = (R omega) x a."""
    R = _rotation(quat / jnp.sqrt(jnp.sum(quat * quat)))
    a = -R[:, 2]
    da = jnp.cross(R @ omega_body, a)
    rows = []
    for k in range(n_axes):          # 0: x-z plane (pitch of the swing), 1: y-z plane (roll)
        h, dh = a[k], da[k]
        v, dv = -a[2], -da[2]
        rate = (v * dh - h * dv) / (h * h + v * v)
        rows.append(jnp.stack([jnp.arctan2(h, v), rate]) * RAD2DEG)
    return jnp.stack(rows)


def initial(y0, delay_steps: int) -> FeedbackState:
    """The state before the first step: the sensor has read y0 for ever (no start transient)."""
    hist = None if delay_steps == 0 else jnp.broadcast_to(y0, (delay_steps + 1,) + y0.shape)
    return FeedbackState(hist, y0, y0[:, 0], jnp.zeros(y0.shape[0], y0.dtype))


def _delayed(hist, y, step, delay_s, dt_s: float, delay_steps: int):
    """(new ring buffer with y at slot step mod n, the measurement delay_s ago, interpolated)."""
    if hist is None:
        return None, y
    n = delay_steps + 1
    hist = jax.lax.dynamic_update_index_in_dim(hist, y, step % n, 0)
    lag = jnp.clip(delay_s / dt_s, 0.0, float(delay_steps))
    i0 = jnp.floor(lag)
    frac = lag - i0
    i0 = i0.astype(jnp.int32)
    i1 = jnp.minimum(i0 + 1, delay_steps)
    y0 = jax.lax.dynamic_index_in_dim(hist, (step - i0) % n, 0, keepdims=False)
    y1 = jax.lax.dynamic_index_in_dim(hist, (step - i1) % n, 0, keepdims=False)
    return hist, (1.0 - frac) * y0 + frac * y1


def law(p, filtered, washed):
    """The saturated reference correction (m/s) per axis."""
    c = (p["swing_k_angle_m_per_s_per_rad"] * (filtered[:, 0] - washed)
         + p["swing_k_rate_m_per_rad"] * filtered[:, 1]) / RAD2DEG          # the measurements are in deg, deg/s
    c_max = p["swing_ref_max_m_per_s"]
    return c_max * jnp.tanh(c / c_max)


def update(p, s: FeedbackState, y, step, dt_s: float, delay_steps: int) -> FeedbackState:
    """The state after the measurement y ([n_axes, 2]) taken at MuJoCo step index `step`."""
    hist, y_d = _delayed(s.history, y, step, p["sensor_delay_s"], dt_s, delay_steps)
    filtered = s.filtered + dt_s / (p["sensor_lowpass_s"] + dt_s) * (y_d - s.filtered)
    washed = s.washed + dt_s / (p["swing_washout_s"] + dt_s) * (filtered[:, 0] - s.washed)
    return FeedbackState(hist, filtered, washed, law(p, filtered, washed))
