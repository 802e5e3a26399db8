"""Inverse kinematics of a 6R arm with a spherical wrist, every branch: tool tip position + tool axis +
rotation about the tool axis -> up to 8 joint solutions.

Target orientation (of the tool frame, see robot.frames): z = tool axis (spindle -> tip, unit); x = the
reference direction rotated by `tool_angle` about the axis, where the reference is the horizontal radial
direction from the robot's base axis to the target, projected on the plane normal to the tool axis (base x
when that is degenerate), signed so that the home posture (untilted tool) has tool_angle ~ 0. So
tool_angle is the redundant milling DOF.

Branches (index b = 4 shoulder + 2 elbow + wrist, each bit 0 or 1):
  shoulder: q1 turns the arm towards the wrist centre (0, "front") or away from it (1, "back", reaching over);
  elbow:    the two solutions of the law of cosines in the arm plane (0: the home side, 1: mirrored);
  wrist:    q5 and its flip (q4 + pi, -q5, q6 + pi) (0: the home side of the wrist, 1: flipped).
Each branch is solved in closed form from the robot's own forward kinematics (angles measured between
FK vectors, so any DH offsets and signs are handled), which needs the structure of the KUKA-type arm:
joints 4-6 intersect at the wrist centre, joint 3 is parallel to joint 2, and the wrist centre lies in the
plane of joint 1's rotation (no lateral shoulder offset). Every branch is then polished by damped least
squares (`ik_iters` steps) and accepted only if the pose error is below POS_TOL_M / ROT_TOL_RAD, so a robot
outside that structure gets fewer converged branches, never a wrong one. Joint angles are wrapped into the
joint limits where an equivalent angle (q + 2 pi k) fits.
"""
from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from .linalg3 import unit
from .robot import Robot, frames, link_poses, tool_rotation

POS_TOL_M = 1e-4
ROT_TOL_RAD = 1e-3
MAX_STEP_RAD = 0.3
DAMPING = 1e-3
N_BRANCHES = 8
BRANCH_NAMES = tuple(f"{'front' if b < 4 else 'back'}/{'elbow0' if (b // 2) % 2 == 0 else 'elbow1'}/"
                     f"{'wrist0' if b % 2 == 0 else 'wrist1'}" for b in range(N_BRANCHES))
IK_SELECT = ("reference", "margin", "eig")


def _signed_angle(u, v, axis):
    """Angle rotating u onto v about axis (u, v taken in the plane normal to axis)."""
    return jnp.arctan2(jnp.dot(jnp.cross(u, v), axis), jnp.dot(u, v))


def target_rotation(tip_m, axis, tool_angle_rad, flip_x: bool):
    z = unit(axis)
    radial = jnp.stack([tip_m[0], tip_m[1], jnp.zeros_like(tip_m[0])])
    ref = radial - jnp.dot(radial, z) * z
    alt = jnp.array([1.0, 0.0, 0.0], z.dtype)
    alt = alt - jnp.dot(alt, z) * z
    nr = jnp.sqrt(jnp.sum(ref * ref))
    x0 = unit(jnp.where(nr > 1e-3, ref, alt))
    if flip_x:
        x0 = -x0
    y0 = jnp.cross(z, x0)
    ca, sa = jnp.cos(tool_angle_rad), jnp.sin(tool_angle_rad)
    x = ca * x0 + sa * y0
    return jnp.stack([x, jnp.cross(z, x), z], axis=1)


def home_x_is_radial(robot: Robot) -> bool:
    """Whether x6 points away from the base axis at home (fixes the sign of the tool_angle reference)."""
    q = jnp.asarray(robot.home_deg, jnp.float32) * (math.pi / 180)
    _, _, R6, tip = frames(robot, q)
    radial = np.array([float(tip[0]), float(tip[1]), 0.0])
    return float(np.dot(np.asarray(R6[:, 0]), radial)) >= 0.0


def _flange_target(tip_m, R_t, tool):
    """Flange origin o_6 and rotation R6 for a tool-frame target (inverse of robot.frames' tool mount)."""
    tl, to, tilt = tool
    R6 = R_t @ tool_rotation(jnp.asarray(tilt, R_t.dtype)).T
    o6 = tip_m - to * R6[:, 2] - tl * R_t[:, 2]
    return o6, R6


def _branch(robot: Robot, o6, R6, shoulder: int, elbow: int, wrist: int, home_elbow_sign, home_wrist_sign):
    """Closed-form joint angles [6] (rad) of one branch, and whether the arm-plane triangle closes."""
    dt = o6.dtype
    z = jnp.zeros(6, dt)
    # wrist centre: o_6 minus d6 along the joint-6 axis z_5 = R6 Rx(-alpha6) e_z (independent of q6)
    a6 = robot.alpha[5]
    z5 = R6 @ jnp.asarray([0.0, math.sin(a6), math.cos(a6)], dt)
    w = o6 - robot.d[5] * z5
    # q1: turn the arm plane through the wrist centre (front) or the opposite way (back)
    o0, ax0, _ = link_poses(robot, z)
    w_dir0 = o0[4] - o0[0]                      # wrist centre direction at q = 0
    q1 = jnp.arctan2(w[1], w[0]) - jnp.arctan2(w_dir0[1], w_dir0[0]) + shoulder * math.pi
    # arm plane: o_1, elbow axis z_1 (= z_2); triangle o_1 -> o_2 -> o_4
    o, ax, _ = link_poses(robot, z.at[0].set(q1))
    u0, v0 = o[2] - o[1], o[4] - o[2]
    a2, l3 = jnp.linalg.norm(u0), jnp.linalg.norm(v0)
    n = ax[1]
    s = w - o[1]
    D2 = jnp.dot(s, s)
    cpsi = (D2 - a2 * a2 - l3 * l3) / (2.0 * a2 * l3)
    closes = jnp.abs(cpsi) <= 1.0
    psi = jnp.arccos(jnp.clip(cpsi, -1.0, 1.0)) * jnp.where(elbow == 0, home_elbow_sign, -home_elbow_sign)
    q3 = psi - _signed_angle(u0, v0, n)
    o, _, _ = link_poses(robot, z.at[0].set(q1).at[2].set(q3))
    q2 = _signed_angle(o[4] - o[1], s, n)
    q = z.at[0].set(q1).at[1].set(q2).at[2].set(q3)
    # wrist: z_4 normal to z_3 and z_5 (two signs), then q4, q5, q6 by angles between FK axes
    _, ax, rots = link_poses(robot, q)
    z3 = ax[3]
    c35 = jnp.cross(z3, z5)
    nz = jnp.linalg.norm(c35)
    z4_0 = ax[4]                                               # z_4 at q4 = 0
    z4 = jnp.where(nz > 1e-6, c35 / jnp.where(nz > 0, nz, 1.0), z4_0)
    sign0 = jnp.sign(jnp.dot(jnp.cross(z3, z5), z4_0) + 1e-30) * home_wrist_sign
    z4 = z4 * jnp.where(wrist == 0, sign0, -sign0)
    q4 = _signed_angle(z4_0, z4, z3)
    q = q.at[3].set(q4)
    _, ax, _ = link_poses(robot, q)
    q5 = _signed_angle(ax[5], z5, ax[4])                       # z_5 at q5 = 0 -> target, about z_4
    q = q.at[4].set(q5)
    _, _, rots = link_poses(robot, q)
    q6 = _signed_angle(rots[5][:, 0], R6[:, 0], z5)             # x_6 at q6 = 0 -> target, about z_5
    return q.at[5].set(q6), closes


def _pose_error(robot, q, tool, tip_t, R_t):
    origins, axes, Rt, tip = frames(robot, q, *tool)
    e_pos = tip_t - tip
    e_rot = 0.5 * (jnp.cross(Rt[:, 0], R_t[:, 0]) + jnp.cross(Rt[:, 1], R_t[:, 1]) + jnp.cross(Rt[:, 2], R_t[:, 2]))
    return e_pos, e_rot, origins, axes, tip


def _polish(robot, q0, tool, tip_t, R_t, iters):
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
    return q, ok & jnp.all(jnp.isfinite(q))


def limits_rad(robot: Robot, dtype):
    """Joint limits [6] in the model's joint angles q (rad): the axis-angle limits minus axis_offset_deg."""
    off = np.asarray(robot.axis_offset_deg)
    lo = np.radians(np.asarray(robot.q_min_deg) - off)
    hi = np.radians(np.asarray(robot.q_max_deg) - off)
    return jnp.asarray(lo, dtype), jnp.asarray(hi, dtype)


def within_limits(robot: Robot, q_rad):
    lo, hi = limits_rad(robot, q_rad.dtype)
    return jnp.all((q_rad >= lo - 1e-6) & (q_rad <= hi + 1e-6), axis=-1)


def wrap_into_limits(robot: Robot, q_rad):
    """q + 2 pi k per joint: the representative nearest to the middle of the joint's range (to 0 for an
    unlimited joint); (q, within_limits)."""
    lo, hi = limits_rad(robot, q_rad.dtype)
    mid = jnp.where(hi - lo > 1e3, 0.0, 0.5 * (lo + hi))
    q = mid + jnp.mod(q_rad - mid + math.pi, 2 * math.pi) - math.pi
    return q, within_limits(robot, q)


@functools.lru_cache(maxsize=16)
def _home_signs(robot: Robot):
    """Elbow and wrist signs of the home posture, so that branch 0 (front/elbow0/wrist0) is home's side."""
    with jax.ensure_compile_time_eval():
        return _home_signs_eval(robot)


def _home_signs_eval(robot: Robot):
    q = np.radians(np.asarray(robot.home_deg, np.float64)).astype(np.float32)
    qj = jnp.asarray(q)
    o, ax, _ = link_poses(robot, qj)
    e = float(_signed_angle(o[2] - o[1], o[4] - o[2], ax[1]))
    R6 = link_poses(robot, qj)[2][5]
    a6 = robot.alpha[5]
    z5 = R6 @ jnp.asarray([0.0, math.sin(a6), math.cos(a6)], jnp.float32)
    wsig = float(jnp.dot(jnp.cross(ax[3], z5), ax[4]))
    return (1.0 if e >= 0 else -1.0), (1.0 if wsig >= 0 else -1.0)


def solve_all(robot: Robot, tip_m, axis, tool_angle_rad, tool, iters: int = 8, flip_x: bool = False):
    """All 8 branches for one target: q [8, 6] (rad, wrapped into the limits where possible), reached [8]
    (pose error below tolerance) and within_limits [8]. tool = (tool_length_m, tool_offset_m, spindle_tilt_rad)."""
    tool = tuple(tool) if isinstance(tool, (tuple, list)) else (tool, 0.0, 0.0)
    R_t = target_rotation(tip_m, axis, tool_angle_rad, flip_x)
    o6, R6 = _flange_target(tip_m, R_t, tool)
    he, hw = _home_signs(robot)
    b = jnp.arange(N_BRANCHES)

    def one(b):
        q0, closes = _branch(robot, o6, R6, b // 4, (b // 2) % 2, b % 2, he, hw)
        if iters > 0:
            q, ok = _polish(robot, q0, tool, tip_m, R_t, iters)
        else:
            q = q0
            e_pos, e_rot, *_ = _pose_error(robot, q, tool, tip_m, R_t)
            ok = (jnp.sqrt(jnp.sum(e_pos**2)) < POS_TOL_M) & (jnp.sqrt(jnp.sum(e_rot**2)) < ROT_TOL_RAD)
        q, within = wrap_into_limits(robot, q)
        return q, ok & closes & jnp.all(jnp.isfinite(q)), within

    return jax.vmap(one)(b)     # one traced branch, vmapped: 8x less to compile than an unrolled loop


def reference_distance(robot: Robot, q_rad):
    """Squared joint-space distance [..] of q [.., 6] to the robot's home posture (the 'reference' rule)."""
    home = jnp.asarray(robot.home_deg, q_rad.dtype) * (math.pi / 180)
    return jnp.sum((q_rad - home) ** 2, axis=-1)
