"""Direct grid evaluation, posture[P] x cutting[C] (x tooth angles inside): the hot path the benchmark
times and a fast route for users who want dense maps without the engine's per-row tables.

Posture work (FK, Jacobian, K, M, C, modes) runs once per posture, cutting work (tooth-angle feedback
matrices) once per cut; the [P, C] combination is a nested vmap of `evaluate.combine`, processed in
posture blocks (lax.map) to bound the [block, C, T, 3] intermediates.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from . import evaluate as ev
from . import modal
from .linalg3 import rot
from .robot import Robot


@ev.matmul_precision("highest")
def postures_joints(robot: Robot, q_deg, tool=(0.0, 0.0, 0.0), frame="tilt", reference=(1.0, 0.0, 0.0)):
    """Posture[P] from joint angles [P, 6] in degrees (workpiece frame rule: frames.py)."""
    tl, to, tilt = (float(x) for x in tool)
    rx, ry, rz = (float(x) for x in reference)

    def one(q):
        p = {f"q{i + 1}_deg": q[i] for i in range(6)}
        p.update(tool_length_m=tl, tool_offset_m=to, spindle_tilt_deg=tilt, ref_x=rx, ref_y=ry, ref_z=rz)
        return ev.posture_joints(robot, p, frame)
    return jax.vmap(one)(q_deg)


@ev.matmul_precision("highest")
def cuts(cut: dict, n_phi: int, up: bool):
    """Cut[C] from a dict of [C] arrays: teeth, feed_per_tooth_mm, immersion, k_tc, k_rc, k_ac (the exact
    tooth-angle pieces and means; no frozen-angle samples, n_phi is unused)."""
    return jax.vmap(lambda c: ev.cutting(c, n_phi, up, sampled=False))(cut)


def _blocks(post, block: int):
    P = post.K.shape[0]
    nb = max(1, math.ceil(P / block))
    pad = nb * block - P
    padded = jax.tree.map(lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], pad, 0)]) if pad else a, post)
    return jax.tree.map(lambda a: a.reshape((nb, block) + a.shape[1:]), padded), P


@ev.matmul_precision("highest")
def criterion_grid(post, cut, depth_mm, feed_dir_deg, min_amplitude=0.1, *, deformation="mode",
                   eq12_sign="premise", block: int = 256):
    """Eq. 12 over posture[P] x cut[C]: dict of [P, C] arrays (margins, stable_eq12, depth_lim_mm, ...).
    depth_mm and feed_dir_deg are [C] (part of the cutting parameters)."""
    def pc(p, c, d, f):
        return ev.combine(p, c, d, f, min_amplitude, deformation=deformation, eq12_sign=eq12_sign, full=False)

    over_c = jax.vmap(pc, in_axes=(None, 0, 0, 0))
    over_pc = jax.vmap(over_c, in_axes=(0, None, None, None))
    blocks, P = _blocks(post, min(block, post.K.shape[0]))
    out = jax.lax.map(lambda b: over_pc(b, cut, depth_mm, feed_dir_deg), blocks)
    return jax.tree.map(lambda a: a.reshape((-1,) + a.shape[2:])[:P], out)


@ev.matmul_precision("highest")
def eig_grid(post, cut, depth_mm, feed_dir_deg, block: int = 256):
    """The rigorous check (mean cutting stiffness) over posture[P] x cut[C]: (stable, max_real_eig) [P, C]."""
    def pc(p, c, d, f):
        R = ev.feed_rotation(f)
        K, M, C = (rot(R, X) for X in (p.K, p.M, p.C))
        return modal.check(M, C, K - (c.B0m + d * 1e-3 * c.B1m), K)

    over_pc = jax.vmap(jax.vmap(pc, in_axes=(None, 0, 0, 0)), in_axes=(0, None, None, None))
    blocks, P = _blocks(post, min(block, post.K.shape[0]))
    st, mre = jax.lax.map(lambda b: over_pc(b, cut, depth_mm, feed_dir_deg), blocks)
    return st.reshape((-1,) + st.shape[2:])[:P], mre.reshape((-1,) + mre.shape[2:])[:P]
