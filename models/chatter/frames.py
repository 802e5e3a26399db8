"""Workpiece and cutting frames, and the tool-tip matrices K, M, C in the cutting frame (public API).

Workpiece frame (columns x_w, y_w, z_w in base coordinates): z_w = -tool axis (out of the workpiece).
No rule can give every tool axis a continuous x_w (a tangent field on the sphere has a zero somewhere),
so the frame is a choice (static `workpiece_frame`):

  "tilt" (default): the base frame carried along with the tool. x_w = R x_base, where R is the shortest
      rotation taking the vertical tool (axis straight down, z_w = base z) onto the actual one. Continuous
      for every tool axis except pointing straight up (axis_z -> +1, z_w = -base z), where it is
      undefined; within FRAME_TOL of that the posture gets status `frame_undefined`. For a vertical
      tool x_w = base x.
  "reference": x_w = the study-fixed reference direction (ref_x, ref_y, ref_z; default base x) projected
      on the plane normal to z_w. Continuous except where the tool axis is parallel to the reference
      (status `frame_undefined` within FRAME_TOL).

The cutting frame (see cutting.py) is (feed, z_w x feed, z_w), with the feed at the angle feed_dir_deg
from x_w about z_w.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp

from .linalg3 import rot, unit
from .robot import Robot, cartesian

WORKPIECE_FRAMES = ("tilt", "reference")
FRAME_TOL = 1e-4  # "tilt": 1 + cos(angle to straight up) below this; "reference": |ref x z_w|^2 below this


def workpiece_frame(axis, kind: str = "tilt", reference=(1.0, 0.0, 0.0)):
    """(W, ok): W [3,3] with columns x_w, y_w, z_w in base coordinates for a tool axis (spindle -> tip);
    ok False where the chosen rule is undefined (see the module docstring)."""
    z = -unit(axis)
    if kind == "tilt":
        # shortest rotation e_z -> z applied to e_x (Rodrigues): x = e_x + v x e_x + v x (v x e_x) / (1 + c)
        c = z[2]
        v = jnp.stack([-z[1], z[0], jnp.zeros_like(c)])          # e_z x z
        ok = (1.0 + c) > FRAME_TOL
        den = jnp.where(ok, 1.0 + c, 1.0)
        ex = jnp.array([1.0, 0.0, 0.0], z.dtype)
        x = ex + jnp.cross(v, ex) + jnp.cross(v, jnp.cross(v, ex)) / den
    elif kind == "reference":
        ref = unit(jnp.asarray(reference, z.dtype))
        x = ref - jnp.dot(ref, z) * z
        ok = jnp.sum(x * x) > FRAME_TOL
    else:
        raise ValueError(f"workpiece_frame must be one of {WORKPIECE_FRAMES}, not {kind!r}")
    x = unit(x - jnp.dot(x, z) * z)
    return jnp.stack([x, jnp.cross(z, x), z], axis=1), ok


def feed_rotation(feed_dir_deg):
    """Rz(feed_dir): columns feed, z x feed, z in workpiece coordinates."""
    t = feed_dir_deg * (math.pi / 180)
    c, s = jnp.cos(t), jnp.sin(t)
    z, o = jnp.zeros_like(t), jnp.ones_like(t)
    return jnp.stack([jnp.stack([c, -s, z]), jnp.stack([s, c, z]), jnp.stack([z, z, o])])


def cutting_frame(axis, feed_dir_deg, kind: str = "tilt", reference=(1.0, 0.0, 0.0)):
    """(F, ok): F [3,3] with columns X = feed, Y = Z x X, Z = out of the workpiece, in base coordinates."""
    W, ok = workpiece_frame(axis, kind, reference)
    return W @ feed_rotation(feed_dir_deg), ok


class TipMatrices(NamedTuple):
    K: jnp.ndarray        # [3,3] N/m, cutting frame
    M: jnp.ndarray        # [3,3] kg, cutting frame
    C: jnp.ndarray        # [3,3] N s/m, cutting frame
    frame: jnp.ndarray    # [3,3] columns X (feed), Y, Z of the cutting frame in base coordinates
    tip_m: jnp.ndarray    # [3] tool tip, base frame
    conditioning: jnp.ndarray  # 27 det / trace^3 of J_v K_theta^-1 J_v^T (below 1e-4: near singular)
    frame_ok: jnp.ndarray      # bool: the workpiece frame is defined for this tool axis


def tip_matrices(robot: Robot, q_rad, feed_dir_deg, tool=(0.0, 0.0, 0.0), kind: str = "tilt",
                 reference=(1.0, 0.0, 0.0)) -> TipMatrices:
    """Posture-dependent tool-tip stiffness, mass and damping in the cutting frame for joint angles q [6]
    (rad), tool = (tool_length_m, tool_offset_m, spindle_tilt_rad). One posture; jax.vmap it for batches.
    Trace under evaluate.matmul_precision("highest") on GPU (TF32 matmuls would spoil K)."""
    K, M, C, axis, tip, cond = cartesian(robot, q_rad, *tool)
    F, ok = cutting_frame(axis, feed_dir_deg, kind, reference)
    return TipMatrices(rot(F, K), rot(F, M), rot(F, C), F, tip, cond, ok)
