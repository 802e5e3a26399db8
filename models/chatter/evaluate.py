"""One configuration = posture (prepared once) x cutting parameters (x tooth angles inside).

`posture(...)`  -> Posture: tool-tip K, M, C in the workpiece frame + status (FK/IK/Jacobian work).
`cutting(...)`  -> Cut: B0, B1 at the sampled tooth angles, their exact means and the mean force.
`combine(...)`  -> metrics for one posture and one cut: rotate into the feed (cutting) frame, deformation
                   ratios, Eq. 12 margins (worst over phi and mean), critical depth, rigorous 6x6 check.
The engine calls posture() in Program.prepare and cutting()+combine() per row; bench_chatter.py vmaps
combine over posture[P] x cutting[C] with cutting() done once per C.

Workpiece frame (robot modes): see frames.py (static `workpiece_frame`, "tilt" or "reference"). The feed
direction is the angle feed_dir_deg from x_w about z_w; the cutting frame is (feed, z x feed, z), the
frame cutting.py writes the force model in.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import criterion, cutting as cut_mod, exact, ik, modal
from .frames import feed_rotation, workpiece_frame
from .linalg3 import argmin3, mm, mv, rot, sym_inv3
from .robot import Robot, cartesian

__all__ = ["feed_rotation", "workpiece_frame"]  # re-exported: older callers import them from here


def matmul_precision(precision: str):
    """Decorator: trace fn under jax.default_matmul_precision(precision). The model uses "highest" (float32
    matmuls at full precision): JAX's default lets float32 dots run in TF32 on A100/H100 (10-bit mantissa),
    which would wreck the margins (differences of ~1e6 N/m terms), the singularity test and the 1e-4 m IK
    tolerance. The whole model is traced under it."""
    import functools

    def decorate(fn):
        @functools.wraps(fn)
        def wrapped(*args, **kwargs):
            with jax.default_matmul_precision(precision):
                return fn(*args, **kwargs)
        return wrapped
    return decorate


SINGULAR_CONDITIONING = 1e-4  # 27 det/trace^3 of the compliance ~ 27 lambda_min/lambda_max; float32 keeps ~1e-7

OK, UNREACHABLE, SINGULAR, NOT_SPD, NON_FINITE, FRAME_UNDEFINED, JOINT_LIMIT = 0, 1, 2, 3, 4, 5, 6
STATUS_CODES = {OK: "ok", UNREACHABLE: "unreachable", SINGULAR: "singular",
                NOT_SPD: "not_positive_definite", NON_FINITE: "non_finite", FRAME_UNDEFINED: "frame_undefined",
                JOINT_LIMIT: "joint_limit"}


class Posture(NamedTuple):
    K: jnp.ndarray      # [3,3] N/m, workpiece frame
    M: jnp.ndarray      # [3,3] kg
    C: jnp.ndarray      # [3,3] N s/m
    status: jnp.ndarray  # int32
    q_deg: jnp.ndarray  # [6] joint angles (NaN in matrix mode)
    tip_m: jnp.ndarray  # [3] tool tip in the base frame (NaN in matrix mode)
    Kinv: jnp.ndarray   # [3,3] m/N compliance, workpiece frame
    w2: jnp.ndarray     # [3] (rad/s)^2 structural natural frequencies squared, ascending
    V: jnp.ndarray      # [3,3] M-orthonormal structural mode shapes (columns), workpiece frame


class Cut(NamedTuple):
    b0z: jnp.ndarray    # [3,T] N/m: Z column of B0 (the only non-zero one) at each sampled tooth angle
    b1x: jnp.ndarray    # [3,T] N/m^2: X column of B1 (per unit depth)    (T = 0 unless sampled)
    b1y: jnp.ndarray    # [3,T] N/m^2: Y column of B1
    B0m: jnp.ndarray    # [3,3] tooth-period mean of B0
    B1m: jnp.ndarray    # [3,3]
    f: jnp.ndarray      # [3] mean static force per unit depth [N/m]
    pieces: exact.Pieces  # the tooth-angle dependence in closed form, per engagement interval
    f_z: jnp.ndarray    # m, feed per tooth


def _spd3(A):
    """Sylvester's criterion for a symmetric 3x3 (strict)."""
    m1 = A[0, 0]
    m2 = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    return (m1 > 0) & (m2 > 0) & (sym_inv3(A)[1] > 0)


def tool_of(p):
    return (p["tool_length_m"], p["tool_offset_m"], p["spindle_tilt_deg"] * (math.pi / 180))


def _finish(K, M, C, status, q_deg, tip):
    """Add the posture-only derived quantities (compliance, structural modes); guard non-SPD input so
    the factorisations stay finite (the row is masked by its status anyway)."""
    good = status == OK
    eye = jnp.eye(3, dtype=K.dtype)
    Ks, Ms = jnp.where(good, K, eye), jnp.where(good, M, eye)
    Kinv, _ = sym_inv3(Ks)
    w2, V = criterion.structural_modes(Ks, Ms)
    return Posture(K, M, C, status.astype(jnp.int32), q_deg, tip, Kinv, w2, V)


def frame_of(p):
    return jnp.stack([p["ref_x"], p["ref_y"], p["ref_z"]])


def posture_robot(robot: Robot, q_rad, tool, status, frame="tilt", reference=(1.0, 0.0, 0.0)):
    K, M, C, axis, tip, cond = cartesian(robot, q_rad, *tool)
    W, frame_ok = workpiece_frame(axis, frame, reference)
    status = jnp.where(status != OK, status, jnp.where(cond > SINGULAR_CONDITIONING, OK, SINGULAR))
    status = jnp.where(status != OK, status, jnp.where(frame_ok, OK, FRAME_UNDEFINED))
    return _finish(rot(W, K), rot(W, M), rot(W, C), status, jnp.rad2deg(q_rad), tip)


def posture_joints(robot: Robot, p, frame="tilt"):
    """The posture at the given joint angles; status joint_limit if they leave the robot's limits."""
    q = jnp.stack([p[f"q{i}_deg"] for i in range(1, 7)]) * (math.pi / 180)
    st = jnp.where(ik.within_limits(robot, q), OK, JOINT_LIMIT).astype(jnp.int32)
    return posture_robot(robot, q, tool_of(p), st, frame, frame_of(p))


class Branches(NamedTuple):
    """All IK branches of one tcp target (leading axis ik.N_BRANCHES) and their distance to the robot's
    reference (home) posture."""
    post: Posture
    dist: jnp.ndarray   # [8] rad^2


def posture_tcp(robot: Robot, p, iters: int, flip_x: bool, frame="tilt") -> Branches:
    """Every IK branch of the tcp target as a posture: status unreachable (pose not reached), joint_limit
    (reached outside the limits), singular, frame_undefined or ok."""
    tip = jnp.stack([p["tcp_x_m"], p["tcp_y_m"], p["tcp_z_m"]])
    axis = jnp.stack([p["axis_x"], p["axis_y"], p["axis_z"]])
    qs, reached, within = ik.solve_all(robot, tip, axis, p["tool_angle_deg"] * (math.pi / 180), tool_of(p),
                                       iters, flip_x)
    st = jnp.where(~reached, UNREACHABLE, jnp.where(within, OK, JOINT_LIMIT)).astype(jnp.int32)
    post = jax.vmap(lambda q, s: posture_robot(robot, q, tool_of(p), s, frame, frame_of(p)))(qs, st)
    return Branches(post, ik.reference_distance(robot, qs))


def select_branch(br: Branches, score):
    """The ok branch with the highest score [8] (NaN ranks below any number); if none is ok, the most
    telling failure: a reached posture's own status (singular, frame_undefined) before joint_limit before
    unreachable. Returns (Posture, branch index (-1: none ok), number of ok branches)."""
    st = br.post.status
    ok = st == OK
    key = jnp.where(ok, jnp.where(jnp.isnan(score), -jnp.finfo(score.dtype).max, score), -jnp.inf)
    rank = jnp.where((st == SINGULAR) | (st == FRAME_UNDEFINED), 1, jnp.where(st == JOINT_LIMIT, 2, 3))
    any_ok = jnp.any(ok)
    idx = jnp.where(any_ok, jnp.argmax(key), jnp.argmin(rank))
    post = jax.tree.map(lambda a: a[idx], br.post)
    return post, jnp.where(any_ok, idx, -1).astype(jnp.int32), jnp.sum(ok).astype(jnp.int32)


def eig_check(post: Posture, cut: Cut, depth_mm, feed_dir_deg):
    """(stable, max_real_eig) of the rigorous check with the tooth-period-mean cutting stiffness."""
    R = feed_rotation(feed_dir_deg)
    K, M, C = (rot(R, X) for X in (post.K, post.M, post.C))
    return modal.check(M, C, K - (cut.B0m + depth_mm * 1e-3 * cut.B1m), K)


MATRIX_KEYS = ("xx", "xy", "xz", "yy", "yz", "zz")


def _sym_from(p, prefix):
    xx, xy, xz, yy, yz, zz = (p[f"{prefix}_{k}"] for k in MATRIX_KEYS)
    return jnp.stack([jnp.stack([xx, xy, xz]), jnp.stack([xy, yy, yz]), jnp.stack([xz, yz, zz])])


def posture_matrix(p):
    K, M, C = _sym_from(p, "k"), _sym_from(p, "m"), _sym_from(p, "c")
    ok = _spd3(K) & _spd3(M) & _spd3(C)
    nan = jnp.full((6,), jnp.nan, K.dtype)
    return _finish(K, M, C, jnp.where(ok, OK, NOT_SPD).astype(jnp.int32), nan, nan[:3])


def cutting(p, n_phi: int, up: bool, sampled: bool = True) -> Cut:
    """Tooth-angle feedback for one set of cutting parameters (SI inside): the closed-form pieces that
    Eq. 12 uses, the exact means, and (sampled=True) the n_phi + 2 frozen angles of eig_cut = "worst"."""
    teeth = p["teeth"].astype(p["immersion"].dtype)
    kt, kr, ka = p["k_tc"] * 1e6, p["k_rc"] * 1e6, p["k_ac"] * 1e6   # N/mm^2 -> N/m^2
    fz = p["feed_per_tooth_mm"] * 1e-3
    entry, exit_ = cut_mod.engagement(p["immersion"], up)
    B0m, B1m, f = cut_mod.mean_matrices(teeth, entry, exit_, kt, kr, ka, fz)
    pc = exact.pieces(teeth, entry, exit_, kt, kr, ka)
    if sampled:
        phis = cut_mod.tooth_angles(teeth, entry, exit_, n_phi)
        B0, B1 = jax.vmap(lambda ph: cut_mod.feedback_matrices(ph, teeth, entry, exit_, kt, kr, ka, fz))(phis)
        cols = B0[:, :, 2].T, B1[:, :, 0].T, B1[:, :, 1].T
    else:
        cols = (jnp.zeros((3, 0), f.dtype),) * 3
    return Cut(*cols, B0m, B1m, f, pc, fz)


def cut_matrices(cut: Cut):
    """Full B0, B1 [T,3,3] back from the stored columns (for the frozen-angle eigen check)."""
    z = jnp.zeros_like(cut.b0z)
    B0 = jnp.stack([z, z, cut.b0z], axis=-1)
    B1 = jnp.stack([cut.b1x, cut.b1y, z], axis=-1)
    return jnp.swapaxes(B0, 0, 1), jnp.swapaxes(B1, 0, 1)


def combine(post: Posture, cut: Cut, depth_mm, feed_dir_deg, min_amplitude=0.1, *, deformation="mode",
            eq12_sign="premise", eig_cut="mean", full=True):
    """Metrics of one posture x one cut. full=False returns only the criterion (for the bench)."""
    R = feed_rotation(feed_dir_deg)
    K, M, C, Kinv = (rot(R, X) for X in (post.K, post.M, post.C, post.Kinv))
    depth = depth_mm * 1e-3
    A = criterion.deformation_ratio(Kinv, post.w2, mm(R.T, post.V), cut.f, deformation)
    s = criterion.row_signs(M, A, eq12_sign)
    alpha, beta = exact.row_coefficients(cut.pieces, mv(K, A), A, s, cut.f_z)   # [3 rows, 2 intervals, 3]
    worst = exact.worst_margin(cut.pieces, alpha, beta, depth)
    am, bm = criterion.margin_terms(K, A, s, cut.B0m[:, 2:3], cut.B1m[:, 0:1], cut.B1m[:, 1:2])
    mean = (am - depth * bm)[:, 0]
    active = jnp.abs(A) >= min_amplitude            # rows whose amplitude carries information
    big = jnp.asarray(jnp.inf, worst.dtype)
    lim_mm = exact.critical_depth(cut.pieces, alpha, beta, active) * 1e3
    worst_active = jnp.where(active, worst, big)
    out = {
        "margin_x": worst[0], "margin_y": worst[1], "margin_z": worst[2],
        "margin_x_mean": mean[0], "margin_y_mean": mean[1], "margin_z_mean": mean[2],
        "margin_min": jnp.min(worst_active),
        "stable_eq12": jnp.min(worst_active) > 0, "depth_lim_mm": lim_mm,
        "limiting_row": argmin3(worst_active),
    }
    if not full:
        return out
    if eig_cut == "mean":
        stable, mre = modal.check(M, C, K - (cut.B0m + depth * cut.B1m), K)
    elif eig_cut == "worst":
        B0, B1 = cut_matrices(cut)
        st_t, mre_t = jax.vmap(lambda b0, b1: modal.check(M, C, K - (b0 + depth * b1), K))(B0, B1)
        stable, mre = jnp.all(st_t), jnp.max(mre_t)
    else:
        raise ValueError(f"eig_cut must be 'mean' or 'worst', not {eig_cut!r}")
    out.update({
        "a_x": A[0], "a_y": A[1], "a_z": A[2],
        "kc_xx": K[0, 0], "kc_xy": K[0, 1], "kc_xz": K[0, 2], "kc_yy": K[1, 1], "kc_yz": K[1, 2],
        "kc_zz": K[2, 2],
        "eq12_premise": criterion.premise(M, C, A, s),
        "stable_eig": stable, "max_real_eig": mre,
    })
    return out


def mask_status(out: dict, status, bool_names, nan_ok_inf=("depth_lim_mm",)):
    """NaN for every float metric of a row whose status is not ok; status NON_FINITE if an ok row
    still produced a non-finite number (inf is legitimate only in depth_lim_mm)."""
    bad = jnp.zeros((), bool)
    for k, v in out.items():
        if k in bool_names or v.dtype == jnp.int32:
            continue
        fin = jnp.isfinite(v) | (jnp.isposinf(v) & (k in nan_ok_inf))
        bad = bad | ~fin
    status = jnp.where((status == OK) & bad, NON_FINITE, status).astype(jnp.int32)
    ok = status == OK
    masked = {}
    for k, v in out.items():
        if k in bool_names:
            masked[k] = ok & v
        elif v.dtype == jnp.int32:
            masked[k] = jnp.where(ok, v, -1)
        else:
            masked[k] = jnp.where(ok, v, jnp.nan)
    return masked, status
