"""The rollout: one jitted pure function of the traced parameters (nested lax.scan over mjx.step).

Per MuJoCo step (dt_s):
  inputs   piecewise-constant schedule -> reference flight speed v_ref(t) and wind w(t) (air velocity, +x)
  aero     drag on every link, the ring and the fin from the state left by the previous step (d.xipos, d.xmat,
           d.cvel of the state at the start of that step, i.e. explicit forces lagged by one step), written to
           d.xfrc_applied (force at the body COM + torque)
  PID      force on the slide dof(s): kp e + ki int(e) - kd dv/dt, e = v_ref - v, clipped at pid_force_max_n
  step     mjx.step (joint damping implicit for implicitfast/Euler)
Every `decim = record_dt_s / dt_s` steps one sample of the traces is recorded (inner scan of decim steps).
"""
from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from . import aero
from .build import G, Built
from .metrics import RAD2DEG, final_mean, overshoot, settling_time, zyx_angles_deg

N_SHAPE = 11  # points along the main tether in the final-shape metrics
# Experimental: hide the mjx.Model constants from XLA's constant folder (TETHER_MODEL_BARRIER=1). CPU compile,
# 8 links: 38.7 s -> 29.8 s; 16 links: 82 s -> 104 s (noisy, shared CPU); same results. Off by default.
_BARRIER = __import__("os").environ.get("TETHER_MODEL_BARRIER", "0") == "1"


def _cross(a, b):
    return jnp.cross(a, b)


def _put_model(mj):
    """mjx.put_model with the JAX implementation asked for explicitly where the argument exists (newer MJX may
    default to Warp on CUDA, where Model.replace of traced fields under vmap is not what this rollout needs).
    TETHER_MJX_IMPL overrides it."""
    import inspect
    import os

    impl = os.environ.get("TETHER_MJX_IMPL", "jax")
    if "impl" in inspect.signature(mjx.put_model).parameters:
        return mjx.put_model(mj, impl=impl)
    return mjx.put_model(mj)


def _safe_norm(v):
    """|v| with a finite gradient at v = 0 (reverse mode through the whole rollout)."""
    return jnp.sqrt(jnp.sum(v * v, axis=-1) + 1e-12)


def _qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return jnp.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                      w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def _quat_zyx(yaw, pitch, roll):
    """Quaternion (w, x, y, z) of Rz(yaw) Ry(pitch) Rx(roll)."""
    z = 0.0 * yaw
    qz = (jnp.cos(yaw / 2), z, z, jnp.sin(yaw / 2))
    qy = (jnp.cos(pitch / 2), z, jnp.sin(pitch / 2), z)
    qx = (jnp.cos(roll / 2), jnp.sin(roll / 2), z, z)
    return _qmul(_qmul(qz, qy), qx)


def make_rollout(b: Built, *, n_samples: int, decim: int, drag_model: str, ext_link: int,
                 final_window_s: float, settle_tol_deg: float = 0.5):
    g = b.geom
    mj = b.mj
    mx = _put_model(mj)
    dt = float(g.dt_s)
    nb = mj.nbody
    n_sl = len(b.slide_dofs)
    links = jnp.asarray(b.link_body)
    ax_local = jnp.asarray(b.link_axis_local, dtype=jnp.float32)
    link_len = jnp.asarray(b.link_len, dtype=jnp.float32)
    ant = int(b.antenna_body)
    drone = int(b.drone_body)
    sub = jnp.asarray(np.arange(drone + 1, nb))            # every body below the drone
    body_mass = jnp.asarray(mj.body_mass, dtype=jnp.float32)
    body_inertia = jnp.asarray(mj.body_inertia, dtype=jnp.float32)
    m_sub = float(b.subtree_mass)
    m_all = m_sub + float(g.drone_mass_kg)
    slide_dofs = jnp.asarray(b.slide_dofs)
    ball_dofs = jnp.asarray(b.ball_dofs)
    ball_jnts = jnp.asarray(b.ball_jnts)
    ends = jnp.asarray(b.branch_end_body)
    ends_local = jnp.asarray(b.branch_end_local, dtype=jnp.float32)
    att_local = jnp.asarray(b.attach_local, dtype=jnp.float32)
    main = jnp.asarray(b.link_body[: b.n_main])
    a_edge = 2.0 * g.antenna_r_out_m * g.antenna_height_m
    a_face = math.pi * (g.antenna_r_out_m**2 - g.antenna_r_in_m**2)
    ant_ref = g.antenna_r_out_m    # Re reference length (paper: Re 4e5 at 5 m/s)
    d_t = g.tether_diameter_m
    top_q = b.top_ball_qpos
    ext_body = int(b.link_body[ext_link])
    g_vec = jnp.array([0.0, 0.0, -G], dtype=jnp.float32)
    z_axis_idx = 2 if n_sl == 3 else None
    n_virt = len(b.virt_len)
    virt_c = jnp.asarray(b.virt_center, dtype=jnp.float32)
    virt_a = jnp.asarray(b.virt_axis, dtype=jnp.float32)
    virt_l = jnp.asarray(b.virt_len, dtype=jnp.float32)
    damp_mult = jnp.asarray(b.damp_mult, dtype=jnp.float32)
    stiff_mult = jnp.asarray(b.stiff_mult, dtype=jnp.float32)
    n_ends = len(b.branch_end_body)

    def inputs(t, p):
        s = p["schedule"]
        k = jnp.sum(t >= s[:, 0]) - 1
        row = s[jnp.maximum(k, 0)]
        on = k >= 0
        vref = p["flight_speed"] + jnp.where(on, row[1], 0.0)
        wind = p["wind_speed"] + jnp.where(on, row[2], 0.0)
        return vref, wind

    def com_vel(d):
        """Linear velocity of every body COM and its angular velocity (world frame)."""
        root = d.subtree_com[drone]
        w = d.cvel[:, :3]
        v = d.cvel[:, 3:] + _cross(w, d.xipos - root)
        return v, w

    def forces(d, p, wind):
        v, w = com_vel(d)
        air = jnp.array([1.0, 0.0, 0.0]) * wind
        # tether links
        R = d.xmat[links]
        axis = jnp.einsum("nij,nj->ni", R, ax_local)
        v_rel = air - v[links]
        f_link = aero.tether_drag(v_rel, axis, link_len, d_t, p["air_density"], p["air_viscosity"],
                                  p["cd_tether"], p["cf_tether"], drag_model) * p["tether_drag_scale"]
        # antenna ring (force at the ring centre = body origin) and fin; moments about the body COM
        Ra = d.xmat[ant]
        com = d.xipos[ant]
        r_c = d.xpos[ant] - com
        f_ant = aero.antenna_drag(air - (v[ant] + _cross(w[ant], r_c)), Ra[:, 2], a_edge, a_face, ant_ref,
                                  p["air_density"], p["air_viscosity"], p["cd_antenna"])
        r_fin = r_c + Ra @ jnp.array([-1.0, 0.0, 0.0]) * p["fin_arm_m"]
        v_fin = v[ant] + _cross(w[ant], r_fin)
        f_fin = aero.fin_force(air - v_fin, Ra[:, 1], p["fin_area_m2"], p["fin_lift_slope"], p["cd_fin"],
                               p["air_density"])
        f_a = f_ant + f_fin
        t_a = _cross(r_c, f_ant) + _cross(r_fin, f_fin)
        if n_virt:
            # rigid bridle: the branch elements move with the antenna body
            r_v = d.xpos[ant] + virt_c @ Ra.T - com
            ax_v = virt_a @ Ra.T
            f_v = aero.tether_drag(air - (v[ant] + _cross(w[ant], r_v)), ax_v, virt_l, d_t, p["air_density"],
                                   p["air_viscosity"], p["cd_tether"], p["cf_tether"], drag_model) \
                * p["tether_drag_scale"]
            f_a = f_a + jnp.sum(f_v, axis=0)
            t_a = t_a + jnp.sum(_cross(r_v, f_v), axis=0)
        xfrc = jnp.zeros((nb, 6), dtype=f_link.dtype)
        xfrc = xfrc.at[links, :3].set(f_link)
        xfrc = xfrc.at[ant, :3].add(f_a)
        xfrc = xfrc.at[ant, 3:].add(t_a)
        return xfrc, v

    def substep(p, m, carry, _):
        d, integ, v_prev, k = carry
        t = k.astype(jnp.float32) * dt
        vref, wind = inputs(t, p)
        xfrc, _ = forces(d, p, wind)
        xfrc = jnp.where(k > 0, xfrc, 0.0)
        ext_on = (t >= p["ext_force_t_s"]).astype(xfrc.dtype)
        xfrc = xfrc.at[ext_body, :3].add(p["ext_force_n"] * ext_on)
        # PID velocity loop on the slide dof(s)
        vel = d.qvel[slide_dofs]
        ref = jnp.zeros(n_sl, dtype=vel.dtype).at[0].set(vref)
        e = ref - vel
        fmax = p["pid_force_max_n"]
        integ = jnp.clip(integ + e * dt, -fmax / jnp.maximum(p["pid_ki"], 1e-6), fmax / jnp.maximum(p["pid_ki"], 1e-6))
        f = p["pid_kp"] * e + p["pid_ki"] * integ - p["pid_kd"] * (vel - v_prev) / dt
        if z_axis_idx is not None:
            f = f.at[z_axis_idx].add(m_all * G)        # weight feed-forward on the vertical slide
        f = jnp.clip(f, -fmax, fmax) if z_axis_idx is None else f
        qfrc = jnp.zeros(mj.nv, dtype=vel.dtype).at[slide_dofs].set(f)
        d = d.replace(xfrc_applied=xfrc, qfrc_applied=qfrc)
        d = mjx.step(m, d)
        f_ext_total = jnp.sum(xfrc[:, :3], axis=0)
        return (d, integ, vel, k + 1), f_ext_total

    def momentum(d):
        v, _ = com_vel(d)
        return jnp.sum(body_mass[sub, None] * v[sub], axis=0)

    def energy(d, p):
        v, w = com_vel(d)
        wl = jnp.einsum("nji,nj->ni", d.ximat, w)            # body-frame angular velocity
        ke = 0.5 * jnp.sum(body_mass * jnp.sum(v * v, -1)) + 0.5 * jnp.sum(body_inertia * wl * wl)
        ke = ke + 0.5 * p["armature"] * jnp.sum(d.qvel[ball_dofs] ** 2)
        pe = -jnp.sum(body_mass * (d.xipos @ g_vec))
        return ke + pe

    def sample(p, m, carry, _):
        d, integ, v_prev, k, P_prev, ok, gap_max = carry
        (d, integ, v_prev, k), f_tot = jax.lax.scan(partial(substep, p, m), (d, integ, v_prev, k), None,
                                                    length=decim)
        t = k.astype(jnp.float32) * dt
        P = momentum(d)
        f_mean = jnp.mean(f_tot, axis=0)
        f_top = (P - P_prev) / (decim * dt) - m_sub * g_vec - f_mean      # force of the drone on the tether
        Ra = d.xmat[ant]
        pitch, roll, yaw = zyx_angles_deg(Ra)
        vref, wind = inputs(t, p)
        if n_ends:
            p_end = d.xpos[ends] + jnp.einsum("nij,nj->ni", d.xmat[ends], ends_local)
            p_att = d.xpos[ant] + att_local @ Ra.T
            gap = jnp.max(_safe_norm(p_end - p_att))
        else:
            gap = jnp.float32(0.0)
        finite = jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel)) & (jnp.max(jnp.abs(d.qvel)) < 1e4)
        ok = ok & finite & (gap < 0.1)
        top_axis = d.xmat[main[0]] @ jnp.array([0.0, 0.0, -1.0])
        rec = {
            "t_s": t,
            "pitch_deg": pitch, "roll_deg": roll, "yaw_deg": yaw,
            "attach_speed_m_s": d.qvel[slide_dofs[0]],
            "flight_ref_m_s": vref,
            "wind_m_s": wind,
            "offset_x_m": d.xpos[ant, 0] - d.xpos[drone, 0],
            "offset_y_m": d.xpos[ant, 1] - d.xpos[drone, 1],
            "tension_n": _safe_norm(f_top),
            "top_angle_deg": jnp.arctan2(top_axis[0], -top_axis[2]) * RAD2DEG,
            "energy_j": energy(d, p),
            "bridle_gap_mm": gap * 1000.0,
        }
        return (d, integ, v_prev, k, P, ok, jnp.maximum(gap_max, gap)), rec

    def evaluate(p):
        p = {k: jnp.asarray(v, dtype=jnp.float32) for k, v in p.items()}
        m0 = jax.lax.optimization_barrier(mx) if _BARRIER else mx
        m = m0.replace(
            dof_damping=m0.dof_damping.at[ball_dofs].set(p["damping"] * damp_mult),
            jnt_stiffness=m0.jnt_stiffness.at[ball_jnts].set(p["stiffness"] * stiff_mult),
            dof_armature=m0.dof_armature.at[ball_dofs].set(p["armature"]),
        )
        qpos0 = jnp.asarray(mj.qpos0, dtype=jnp.float32)
        qpos0 = qpos0.at[top_q:top_q + 4].set(_quat_zyx(p["init_yaw_deg"] / RAD2DEG, p["init_pitch_deg"] / RAD2DEG,
                                                         p["init_roll_deg"] / RAD2DEG))
        d = mjx.make_data(m)
        d = d.replace(qpos=qpos0)
        # no mjx.forward here (it would double the compiled graph): the first step sees the zeroed kinematic
        # fields of make_data, so its aero forces are masked to zero (k == 0), and its momentum is zero.
        integ = jnp.zeros(n_sl, dtype=jnp.float32)
        v0 = jnp.zeros(n_sl, dtype=jnp.float32)
        carry = (d, integ, v0, jnp.int32(0), jnp.zeros(3, jnp.float32), jnp.array(True), jnp.float32(0.0))
        carry, tr = jax.lax.scan(partial(sample, p, m), carry, None, length=n_samples)
        d_end, ok, gap_max = carry[0], carry[5], carry[6]
        t = tr["t_s"]
        W = final_window_s
        pf = final_mean(t, tr["pitch_deg"], W)
        # final shape of the main tether, relative to the attachment point
        nodes = jnp.concatenate([d_end.xpos[main], (d_end.xpos[main[-1]] + d_end.xmat[main[-1]] @
                                                    jnp.array([0.0, 0.0, -g.main_link_len]))[None]], 0)
        nodes = nodes - d_end.xpos[drone]
        s = jnp.linspace(0.0, float(b.n_main), N_SHAPE)
        i0 = jnp.clip(jnp.floor(s).astype(jnp.int32), 0, b.n_main - 1)
        fr = (s - i0)[:, None]
        shape = nodes[i0] * (1 - fr) + nodes[i0 + 1] * fr
        ant_rel = d_end.xpos[ant] - d_end.xpos[drone]
        metrics = {
            "pitch_final_deg": pf,
            "roll_final_deg": final_mean(t, tr["roll_deg"], W),
            "yaw_final_deg": final_mean(t, tr["yaw_deg"], W),
            "pitch_overshoot_deg": overshoot(jnp.concatenate([p["init_pitch_deg"][None], tr["pitch_deg"]]), pf),
            "settling_time_s": settling_time(t, tr["pitch_deg"], pf, settle_tol_deg),
            "trail_offset_m": -final_mean(t, tr["offset_x_m"], W),
            "lateral_offset_m": final_mean(t, tr["offset_y_m"], W),
            "tension_top_n": final_mean(t, tr["tension_n"], W),
            "top_angle_deg": final_mean(t, tr["top_angle_deg"], W),
            "pitch_std_final_deg": jnp.sqrt(jnp.maximum(final_mean(t, tr["pitch_deg"] ** 2, W) - pf**2, 0.0)),
            "bridle_gap_max_mm": gap_max * 1000.0,
            "antenna_x_m": ant_rel[0], "antenna_y_m": ant_rel[1], "antenna_z_m": ant_rel[2],
        }
        for i in range(N_SHAPE):
            for c, name in enumerate("xyz"):
                metrics[f"shape_{name}{i:02d}_m"] = shape[i, c]
        status = jnp.where(ok & jnp.all(jnp.isfinite(tr["pitch_deg"])), 0, 1).astype(jnp.int32)
        return metrics, status, tr

    return evaluate, mx
