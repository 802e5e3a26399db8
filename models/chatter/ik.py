"""Batched inverse kinematics in JAX: tool tip position + tool axis + rotation about the tool axis -> q.

Target orientation (of the tool frame, see robot.frames): z = tool axis (spindle -> tip, unit); x = the reference direction rotated by
`tool_angle` about the axis, where the reference is the horizontal radial direction from the robot's
base axis to the target, projected on the plane normal to the tool axis (base x when that is degenerate),
signed so that the home posture (untilted tool) has tool_angle ~ 0. So tool_angle is the redundant milling DOF.

Solver: damped least squares (Levenberg-Marquardt with fixed damping) on the 6D pose error, a fixed number
of iterations, step-size clipped, from two seeds: the robot's home posture turned towards the target
(q1 = atan2(y, x)) and its wrist-flipped twin; the first seed that converges wins. Branch-free and
vmappable; a target is `reachable` when the final position error < 1e-4 m and the axis/angle error
< 1e-3 rad (float32 resolution on a 2 m arm is ~1e-7 m, so these are far above round-off).
Joint limits are not modelled.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from .robot import Robot, frames

POS_TOL_M = 1e-4
ROT_TOL_RAD = 1e-3
MAX_STEP_RAD = 0.3
DAMPING = 1e-3


def _unit(v):
    n = jnp.sqrt(jnp.sum(v * v))
    return v / jnp.where(n > 0, n, 1.0)


def target_rotation(tip_m, axis, tool_angle_rad, flip_x: bool):
    z = _unit(axis)
    radial = jnp.stack([tip_m[0], tip_m[1], jnp.zeros_like(tip_m[0])])
    ref = radial - jnp.dot(radial, z) * z
    alt = jnp.array([1.0, 0.0, 0.0], z.dtype)
    alt = alt - jnp.dot(alt, z) * z
    nr = jnp.sqrt(jnp.sum(ref * ref))
    x0 = _unit(jnp.where(nr > 1e-3, ref, alt))
    if flip_x:
        x0 = -x0
    y0 = jnp.cross(z, x0)
    ca, sa = jnp.cos(tool_angle_rad), jnp.sin(tool_angle_rad)
    x = ca * x0 + sa * y0
    return jnp.stack([x, jnp.cross(z, x), z], axis=1)


def home_x_is_radial(robot: Robot) -> bool:
    """Whether x6 points away from the base axis at home (fixes the sign of the tool_angle reference)."""
    import numpy as np
    q = jnp.asarray(robot.home_deg, jnp.float32) * (math.pi / 180)
    _, _, R6, tip = frames(robot, q)
    radial = np.array([float(tip[0]), float(tip[1]), 0.0])
    return float(np.dot(np.asarray(R6[:, 0]), radial)) >= 0.0


def _pose_error(robot, q, tool, tip_t, R_t):
    origins, axes, R6, tip = frames(robot, q, *tool)
    e_pos = tip_t - tip
    e_rot = 0.5 * (jnp.cross(R6[:, 0], R_t[:, 0]) + jnp.cross(R6[:, 1], R_t[:, 1]) + jnp.cross(R6[:, 2], R_t[:, 2]))
    return e_pos, e_rot, origins, axes, tip


def _solve_from(robot, q0, tool, tip_t, R_t, iters):
    def step(q, _):
        e_pos, e_rot, origins, axes, tip = _pose_error(robot, q, tool, tip_t, R_t)
        Jv = jnp.stack([jnp.cross(axes[i], tip - origins[i]) for i in range(robot.n)], axis=1)
        J = jnp.concatenate([Jv, axes.T], axis=0)
        e = jnp.concatenate([e_pos, e_rot])
        dq = J.T @ jnp.linalg.solve(J @ J.T + DAMPING**2 * jnp.eye(6, dtype=q.dtype), e)
        scale = jnp.minimum(1.0, MAX_STEP_RAD / (jnp.max(jnp.abs(dq)) + 1e-30))
        return q + scale * dq, None

    q, _ = jax.lax.scan(step, q0, None, length=iters)
    e_pos, e_rot, *_ = _pose_error(robot, q, tool, tip_t, R_t)
    ok = (jnp.sqrt(jnp.sum(e_pos**2)) < POS_TOL_M) & (jnp.sqrt(jnp.sum(e_rot**2)) < ROT_TOL_RAD)
    ok = ok & jnp.all(jnp.isfinite(q))
    return q, ok


def solve(robot: Robot, tip_m, axis, tool_angle_rad, tool, iters: int = 40, flip_x: bool = False):
    """Joint angles [rad] (wrapped to (-pi, pi]) and a reachable flag for one target.
    tool = (tool_length_m, tool_offset_m, spindle_tilt_rad), see robot.frames."""
    tool = tuple(tool) if isinstance(tool, (tuple, list)) else (tool, 0.0, 0.0)
    R_t = target_rotation(tip_m, axis, tool_angle_rad, flip_x)
    home = jnp.asarray(robot.home_deg, tip_m.dtype) * (math.pi / 180)
    q1 = jnp.arctan2(tip_m[1], tip_m[0]) - robot.offset[0]
    seed_a = home.at[0].set(q1)
    seed_b = seed_a + jnp.asarray([0.0, 0.0, 0.0, math.pi, 0.0, math.pi], tip_m.dtype)
    seed_b = seed_b.at[4].set(-seed_a[4])
    qa, oka = _solve_from(robot, seed_a, tool, tip_m, R_t, iters)
    qb, okb = _solve_from(robot, seed_b, tool, tip_m, R_t, iters)
    q = jnp.where(oka, qa, qb)
    q = jnp.mod(q + math.pi, 2 * math.pi) - math.pi
    return q, oka | okb
