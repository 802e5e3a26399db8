"""The rollout: one pure function of the traced parameters (nested lax.scan over mjx.step).

Per MuJoCo step (dt_s):
  inputs   piecewise-constant schedule and the speed profile (profile.py) -> reference flight speed v_ref(t),
           schedule and the 1-cosine gust (gust.py) -> wind w(t) (air velocity, +x)
  aero     drag on every link, the ring and the fin from the state left by the previous step (d.xipos, d.xmat,
           d.cvel of the state at the start of that step, i.e. explicit forces lagged by one step), written to
           d.xfrc_applied (force at the body COM + torque)
  PID      force on the slide dof(s): kp e + ki int(e) - kd dv/dt, e = v_ref - v, clipped at pid_force_max_n
  step     mjx.step (joint damping implicit for implicitfast/Euler)
  feedback (swing_feedback, feedback.py) the top link's swing measured from the new state, delayed, filtered
           and fed back as the next step's offset of v_ref (x; and y with attach_axes = "xyz")
Every `decim = record_dt_s / dt_s` steps one sample of the traces is recorded (inner scan of decim steps), and
the divergence tests run: the first one that trips sets the status and `diverged_at_s`.

Precision: every matmul of the step runs at full float32 precision (`jax.default_matmul_precision`), whatever
the process-wide setting (static parameter `matmul_precision`, default "highest"). JAX's default float32 matmul on NVIDIA GPUs is TF32 (10-bit mantissa); with it the
mass-matrix and constraint algebra of the closed bridle loses enough digits that every connect-bridle
configuration of the paper structure diverges within 0.2 s. With `precision = "float64"` (JAX x64) the whole
rollout runs in float64.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from . import aero, backend, feedback, gust, profile
from .build import G, Built
from .metrics import RAD2DEG, final_mean, overshoot, settling_time, zyx_angles_deg
from .options import AntennaDrag, Backend, DragModel, MatmulPrecision
from .status import GAP_LIMIT_M, QVEL_LIMIT, Status

N_SHAPE = 11      # points along the main tether in the final-shape metrics


def float_dtype():
    """The float type of the rollout: float64 under JAX x64 (precision = "float64"), else float32."""
    return jnp.float64 if jax.config.jax_enable_x64 else jnp.float32


class StepState(NamedTuple):
    """Carry of the inner loop: one MuJoCo step."""
    data: mjx.Data
    pid_integral: jax.Array     # [n_slide] integral of the speed error (m), anti-windup clipped
    slide_vel_prev: jax.Array   # [n_slide] slide velocity at the previous step (m/s), for the D term
    step: jax.Array             # int32 index of the next MuJoCo step
    swing: feedback.FeedbackState | None = None   # the swing-damping law's state (None: no feedback)


class SampleState(NamedTuple):
    """Carry of the outer loop: one recorded sample (decim steps)."""
    inner: StepState
    momentum_prev: jax.Array    # [3] momentum of everything below the drone at the previous sample (kg m/s)
    status: jax.Array           # int32 Status of the first test that tripped (OK while none has)
    diverged_at_s: jax.Array    # time of the sample at which it tripped (NaN while OK)
    gap_max_m: jax.Array        # largest bridle connect gap so far


@dataclass(frozen=True)
class RolloutConfig:
    """The static (structural, never traced) settings of a rollout besides the built structure."""
    dt_s: float                  # MuJoCo time step
    decim: int                   # MuJoCo steps per recorded sample
    n_samples: int               # recorded samples
    unroll: int                  # MuJoCo steps per iteration of the compiled inner loop
    remat: bool                  # jax.checkpoint each MuJoCo step (mj_step_remat)
    drag_model: DragModel
    antenna_drag: AntennaDrag
    matmul_precision: MatmulPrecision
    final_window_s: float        # window of the final means
    fdt: object                  # float dtype of the rollout (float_dtype())
    settle_tol_deg: float = 0.5  # band of the settling time
    backend: Backend = Backend.JAX   # implementation of the MuJoCo step (backend.py)
    swing_feedback: bool = False  # the swing-damping feedback law (feedback.py; static swing_feedback)
    delay_steps: int = 0         # its sensor's delay line: the largest delay in MuJoCo steps

    def arr(self, x):
        return jnp.asarray(x, dtype=self.fdt)


@dataclass(frozen=True)
class Tables:
    """Index tables and constants of one built structure (numpy constants, never traced)."""
    b: Built
    ext_body: int                # body that ext_force_n acts on

    @property
    def n_slide(self) -> int:
        return len(self.b.slide_dofs)

    @property
    def n_swing_axes(self) -> int:
        """Axes the swing feedback acts on: x (the x-z plane's swing), and y (the y-z plane's) with xyz."""
        return min(self.n_slide, 2)

    @property
    def top_ball_dof(self) -> int:
        return int(self.b.ball_dofs[0])        # the first ball joint is the top link's (build.py)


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


def inputs(t, p):
    """(reference flight speed, wind) at time t: flight_speed / wind_speed plus the schedule row in force,
    the reference plus the speed profile's offset (profile.py; 0 from profile_duration_s on), the wind plus
    the gust (gust.py; 0 outside [gust_onset_s, gust_onset_s + gust_duration_s])."""
    s = p["schedule"]
    k = jnp.sum(t >= s[:, 0]) - 1
    row = s[jnp.maximum(k, 0)]
    on = k >= 0
    shaped = profile.offset(t, p["speed_profile"], p["profile_duration_s"], jnp)
    gusted = gust.speed(t, p["gust_amplitude_m_per_s"], p["gust_onset_s"], p["gust_duration_s"], jnp)
    return (p["flight_speed"] + jnp.where(on, row[1], 0.0) + shaped,
            p["wind_speed"] + jnp.where(on, row[2], 0.0) + gusted)


def com_vel(tab: Tables, d):
    """Linear velocity of every body COM and its angular velocity (world frame)."""
    root = d.subtree_com[tab.b.drone_body]
    w = d.cvel[:, :3]
    return d.cvel[:, 3:] + jnp.cross(w, d.xipos - root), w


def _tether_drag(cfg: RolloutConfig, tab: Tables, v_rel, axis, length, p):
    """aero.tether_drag of elements of the tether with the traced coefficients, scaled by tether_drag_scale."""
    return aero.tether_drag(v_rel, axis, length, tab.b.geom.tether_diameter_m, p["air_density"],
                            p["air_viscosity"], p["cd_tether"], p["cf_tether"], cfg.drag_model) \
        * p["tether_drag_scale"]


def aero_forces(cfg: RolloutConfig, tab: Tables, d, p, wind):
    """xfrc_applied [nbody, 6] of the drag on the links, the ring, the fin and the rigid bridle's elements."""
    b, g = tab.b, tab.b.geom
    v, w = com_vel(tab, d)
    air = jnp.array([1.0, 0.0, 0.0], dtype=cfg.fdt) * wind
    links = b.link_body
    axis = jnp.einsum("nij,nj->ni", d.xmat[links], cfg.arr(b.link_axis_local))
    f_link = _tether_drag(cfg, tab, air - v[links], axis, cfg.arr(b.link_len), p)
    # antenna ring (force at the ring centre = body origin) and fin; moments about the body COM
    ant = b.antenna_body
    Ra, com = d.xmat[ant], d.xipos[ant]
    r_c = d.xpos[ant] - com
    f_ant = aero.antenna_drag(air - (v[ant] + jnp.cross(w[ant], r_c)), Ra[:, 2], g.antenna_r_out_m,
                              g.antenna_r_in_m, g.antenna_height_m, p["air_density"], p["air_viscosity"],
                              p["cd_antenna"], cfg.antenna_drag)
    r_fin = r_c + Ra @ cfg.arr([-1.0, 0.0, 0.0]) * p["fin_arm_m"]
    f_fin = aero.fin_force(air - (v[ant] + jnp.cross(w[ant], r_fin)), Ra[:, 1], p["fin_area_m2"],
                           p["fin_lift_slope"], p["cd_fin"], p["air_density"])
    f_a = f_ant + f_fin
    t_a = jnp.cross(r_c, f_ant) + jnp.cross(r_fin, f_fin)
    if len(b.virt_len):
        # rigid bridle: the branch elements move with the antenna body
        r_v = d.xpos[ant] + cfg.arr(b.virt_center) @ Ra.T - com
        f_v = _tether_drag(cfg, tab, air - (v[ant] + jnp.cross(w[ant], r_v)), cfg.arr(b.virt_axis) @ Ra.T,
                           cfg.arr(b.virt_len), p)
        f_a = f_a + jnp.sum(f_v, axis=0)
        t_a = t_a + jnp.sum(jnp.cross(r_v, f_v), axis=0)
    xfrc = jnp.zeros((b.mj.nbody, 6), dtype=cfg.fdt)
    xfrc = xfrc.at[links, :3].set(f_link)
    xfrc = xfrc.at[ant, :3].add(f_a)
    return xfrc.at[ant, 3:].add(t_a)


def pid_force(cfg: RolloutConfig, tab: Tables, p, s: StepState, vref, vref_y=None):
    """(slide forces, new integral) of the velocity loop on the slide dof(s); vref_y: the y slide's reference
    (the swing feedback's roll correction with attach_axes = "xyz"; 0 without it)."""
    vel = s.data.qvel[tab.b.slide_dofs]
    ref = jnp.zeros(tab.n_slide, dtype=vel.dtype).at[0].set(vref)
    if vref_y is not None:
        ref = ref.at[1].set(vref_y)
    e = ref - vel
    fmax = p["pid_force_max_n"]
    wind_up = fmax / jnp.maximum(p["pid_ki"], 1e-6)
    integral = jnp.clip(s.pid_integral + e * cfg.dt_s, -wind_up, wind_up)
    f = p["pid_kp"] * e + p["pid_ki"] * integral - p["pid_kd"] * (vel - s.slide_vel_prev) / cfg.dt_s
    if tab.n_slide == 3:
        m_all = tab.b.subtree_mass + tab.b.geom.drone_mass_kg
        f = f.at[2].add(m_all * G)        # weight feed-forward on the vertical slide (unclipped)
    else:
        f = jnp.clip(f, -fmax, fmax)
    return f, integral


def mj_step(cfg: RolloutConfig, tab: Tables, m, p, s: StepState, _=None):
    """One MuJoCo step with the drag, the external force and the PID; returns (state, total applied force)."""
    t = s.step.astype(cfg.fdt) * cfg.dt_s
    vref, wind = inputs(t, p)
    vref_y = None
    if cfg.swing_feedback:
        vref = vref + s.swing.correction[0]
        vref_y = s.swing.correction[1] if tab.n_swing_axes > 1 else None
    # the first step sees the zeroed kinematic fields of make_data: no drag from them
    xfrc = jnp.where(s.step > 0, aero_forces(cfg, tab, s.data, p, wind), 0.0)
    ext_on = (t >= p["ext_force_t_s"]).astype(cfg.fdt)
    xfrc = xfrc.at[tab.ext_body, :3].add(p["ext_force_n"] * ext_on)
    f, integral = pid_force(cfg, tab, p, s, vref, vref_y)
    qfrc = jnp.zeros(tab.b.mj.nv, dtype=cfg.fdt).at[tab.b.slide_dofs].set(f)
    d = mjx.step(m, s.data.replace(xfrc_applied=xfrc, qfrc_applied=qfrc))
    vel = s.data.qvel[tab.b.slide_dofs]
    fb = None
    if cfg.swing_feedback:
        fb = feedback.update(p, s.swing, swing_measurement(tab, d.qpos, d.qvel), s.step + 1, cfg.dt_s,
                             cfg.delay_steps)
    return StepState(d, integral, vel, s.step + 1, fb), jnp.sum(xfrc[:, :3], axis=0)


def swing_measurement(tab: Tables, qpos, qvel):
    """[n_swing_axes, 2] the top link's swing angle (deg) and rate (deg/s) per axis (feedback.measure)."""
    q, v = tab.b.top_ball_qpos, tab.top_ball_dof
    return feedback.measure(qpos[q:q + 4], qvel[v:v + 3], tab.n_swing_axes)


def mj_step_remat(cfg: RolloutConfig, tab: Tables, m, p, s: StepState, _=None):
    """mj_step under jax.checkpoint (static parameter remat_steps). Reverse mode (sweep tune) then keeps only
    each step's input state and recomputes the step in the backward pass, instead of stacking every
    intermediate of mjx.step (about 500 arrays) over the steps of both scans: the XLA compile of the tune's
    program takes a third less CPU time, a step about as long (bench/NOTES.md, "Tune compile time", measured
    before the per-sample jax.checkpoint in `evaluate` existed; the two nest: each sample's checkpoint
    holds its steps' checkpoints). The results are the same; off by default, so the forward programs of
    sweeps keep their lowered text."""
    return jax.checkpoint(lambda m, p, s: mj_step(cfg, tab, m, p, s))(m, p, s)


def momentum(cfg: RolloutConfig, tab: Tables, d):
    v, _ = com_vel(tab, d)
    sub = np.arange(tab.b.drone_body + 1, tab.b.mj.nbody)            # every body below the drone
    return jnp.sum(cfg.arr(tab.b.mj.body_mass[sub])[:, None] * v[sub], axis=0)


def energy(cfg: RolloutConfig, tab: Tables, d, p):
    v, w = com_vel(tab, d)
    wl = jnp.einsum("nji,nj->ni", d.ximat, w)            # body-frame angular velocity
    mass, inertia = cfg.arr(tab.b.mj.body_mass), cfg.arr(tab.b.mj.body_inertia)
    ke = 0.5 * jnp.sum(mass * jnp.sum(v * v, -1)) + 0.5 * jnp.sum(inertia * wl * wl)
    ke = ke + 0.5 * p["armature"] * jnp.sum(d.qvel[tab.b.ball_dofs] ** 2)
    return ke - jnp.sum(mass * (d.xipos @ cfg.arr([0.0, 0.0, -G])))


def bridle_gap(cfg: RolloutConfig, tab: Tables, d):
    """Largest distance between a branch end and its attachment point on the antenna (m)."""
    b = tab.b
    if not len(b.branch_end_body):
        return jnp.zeros((), cfg.fdt)
    ends = b.branch_end_body
    p_end = d.xpos[ends] + jnp.einsum("nij,nj->ni", d.xmat[ends], cfg.arr(b.branch_end_local))
    p_att = d.xpos[b.antenna_body] + cfg.arr(b.attach_local) @ d.xmat[b.antenna_body].T
    return jnp.max(_safe_norm(p_end - p_att))


def failed_test(d, gap):
    """Status of the first divergence test that trips for this state (OK if none)."""
    finite = jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel))
    code = jnp.where(gap < GAP_LIMIT_M, Status.OK, Status.BRIDLE_GAP)
    code = jnp.where(jnp.max(jnp.abs(d.qvel)) < QVEL_LIMIT, code, Status.QVEL_LIMIT)
    return jnp.where(finite, code, Status.NONFINITE).astype(jnp.int32)


def record(cfg: RolloutConfig, tab: Tables, m, p, s: SampleState, _=None):
    """decim MuJoCo steps, then one sample of the traces and the divergence tests."""
    b = tab.b
    inner, f_tot = jax.lax.scan(partial(mj_step_remat if cfg.remat else mj_step, cfg, tab, m, p), s.inner,
                                None, length=cfg.decim,
                                unroll=min(cfg.unroll, cfg.decim))
    d = inner.data
    t = inner.step.astype(cfg.fdt) * cfg.dt_s
    P = momentum(cfg, tab, d)
    g_vec = cfg.arr([0.0, 0.0, -G])
    # force of the attachment on the tether: momentum balance of everything below the drone over the sample
    f_top = (P - s.momentum_prev) / (cfg.decim * cfg.dt_s) - b.subtree_mass * g_vec - jnp.mean(f_tot, axis=0)
    pitch, roll, yaw = zyx_angles_deg(d.xmat[b.antenna_body])
    vref, wind = inputs(t, p)
    if cfg.swing_feedback:
        vref = vref + inner.swing.correction[0]     # the reference the next step flies
    gap = bridle_gap(cfg, tab, d)
    code = failed_test(d, gap)
    first = (s.status == Status.OK) & (code != Status.OK)
    top_axis = d.xmat[b.link_body[0]] @ cfg.arr([0.0, 0.0, -1.0])
    ant, drone = b.antenna_body, b.drone_body
    rec = {
        "t_s": t,
        "pitch_deg": pitch, "roll_deg": roll, "yaw_deg": yaw,
        "attach_speed_m_s": d.qvel[b.slide_dofs[0]],
        "flight_ref_m_s": vref,
        "wind_m_s": wind,
        "offset_x_m": d.xpos[ant, 0] - d.xpos[drone, 0],
        "offset_y_m": d.xpos[ant, 1] - d.xpos[drone, 1],
        "tension_n": _safe_norm(f_top),
        "top_angle_deg": jnp.arctan2(top_axis[0], -top_axis[2]) * RAD2DEG,
        "energy_j": energy(cfg, tab, d, p),
        "bridle_gap_mm": gap * 1000.0,
    }
    new = SampleState(inner, P, jnp.where(first, code, s.status), jnp.where(first, t, s.diverged_at_s),
                      jnp.maximum(s.gap_max_m, gap))
    return new, rec


def initial_state(cfg: RolloutConfig, tab: Tables, m, p) -> SampleState:
    b = tab.b
    qpos0 = cfg.arr(b.mj.qpos0)
    q = b.top_ball_qpos
    qpos0 = qpos0.at[q:q + 4].set(_quat_zyx(p["init_yaw_deg"] / RAD2DEG, p["init_pitch_deg"] / RAD2DEG,
                                            p["init_roll_deg"] / RAD2DEG))
    # no mjx.forward here (it would double the compiled graph): the first step sees the zeroed kinematic
    # fields of make_data, so its aero forces are masked to zero (step 0), and its momentum is zero.
    d = backend.make_data(b.mj, m, cfg.backend).replace(qpos=qpos0)
    zeros = jnp.zeros(tab.n_slide, dtype=cfg.fdt)
    fb = None
    if cfg.swing_feedback:
        fb = feedback.initial(swing_measurement(tab, qpos0, jnp.zeros(b.mj.nv, cfg.fdt)), cfg.delay_steps)
    s = tied_to(SampleState(StepState(None, zeros, zeros, jnp.int32(0), fb), jnp.zeros(3, cfg.fdt),
                            jnp.int32(Status.OK), jnp.array(jnp.nan, cfg.fdt), jnp.zeros((), cfg.fdt)),
                p["damping"])
    # MuJoCo Warp's Data keeps some arrays (its contact buffer) unbatched by design: left as it is
    data = d if cfg.backend is Backend.WARP else tied_to(d, p["damping"])
    return s._replace(inner=s.inner._replace(data=data))


def tied_to(tree, x):
    """`tree` with every leaf made to depend on the traced scalar x, its values unchanged bit for bit.

    Under vmap a scan's carry is batched only where its initial value depends on a batched input; vmap finds
    the rest by tracing the body again until the batched set stops growing, at every level of the rollout's
    nested scans. Tied to a per-configuration parameter, the whole initial state is batched from the start, so
    the batched body is traced once per level instead of twice at each (4x fewer passes over the MuJoCo step:
    bench/NOTES.md, "One stack on the CPU and the GPU")."""
    keep = x == x                  # the two branches are the same value: the choice never matters
    # lax.select, not jnp.where: jnp.where returns an empty array as it is, unbatched
    return jax.tree.map(lambda leaf: jax.lax.select(jnp.broadcast_to(keep, jnp.shape(leaf)), leaf, leaf), tree)


def final_shape(cfg: RolloutConfig, tab: Tables, d):
    """[N_SHAPE, 3] points evenly along the main tether, relative to the attachment point."""
    b = tab.b
    main = b.link_body[: b.n_main]
    tip = d.xpos[main[-1]] + d.xmat[main[-1]] @ cfg.arr([0.0, 0.0, -b.geom.main_link_len])
    nodes = jnp.concatenate([d.xpos[main], tip[None]], 0) - d.xpos[b.drone_body]
    s = np.linspace(0.0, float(b.n_main), N_SHAPE)
    i0 = np.clip(np.floor(s).astype(np.int32), 0, b.n_main - 1)
    fr = cfg.arr(s - i0)[:, None]
    return nodes[i0] * (1 - fr) + nodes[i0 + 1] * fr


def final_metrics(cfg: RolloutConfig, tab: Tables, p, end: SampleState, tr) -> dict:
    b = tab.b
    d = end.inner.data
    t, W = tr["t_s"], cfg.final_window_s
    pf = final_mean(t, tr["pitch_deg"], W)
    shape = final_shape(cfg, tab, d)
    ant_rel = d.xpos[b.antenna_body] - d.xpos[b.drone_body]
    metrics = {
        "pitch_final_deg": pf,
        "roll_final_deg": final_mean(t, tr["roll_deg"], W),
        "yaw_final_deg": final_mean(t, tr["yaw_deg"], W),
        "pitch_overshoot_deg": overshoot(jnp.concatenate([p["init_pitch_deg"][None], tr["pitch_deg"]]), pf),
        "settling_time_s": settling_time(t, tr["pitch_deg"], pf, cfg.settle_tol_deg),
        "trail_offset_m": -final_mean(t, tr["offset_x_m"], W),
        "lateral_offset_m": final_mean(t, tr["offset_y_m"], W),
        "tension_top_n": final_mean(t, tr["tension_n"], W),
        "top_angle_deg": final_mean(t, tr["top_angle_deg"], W),
        "pitch_std_final_deg": jnp.sqrt(jnp.maximum(final_mean(t, tr["pitch_deg"] ** 2, W) - pf**2, 0.0)),
        "bridle_gap_max_mm": end.gap_max_m * 1000.0,
        "diverged_at_s": end.diverged_at_s,
        "antenna_x_m": ant_rel[0], "antenna_y_m": ant_rel[1], "antenna_z_m": ant_rel[2],
    }
    for i in range(N_SHAPE):
        for c, name in enumerate("xyz"):
            metrics[f"shape_{name}{i:02d}_m"] = shape[i, c]
    return metrics


def with_joint_params(cfg: RolloutConfig, tab: Tables, mx, p):
    """The mjx.Model with the traced joint damping, stiffness and armature set."""
    b = tab.b
    return mx.replace(
        dof_damping=mx.dof_damping.at[b.ball_dofs].set(p["damping"] * cfg.arr(b.damp_mult)),
        jnt_stiffness=mx.jnt_stiffness.at[b.ball_jnts].set(p["stiffness"] * cfg.arr(b.stiff_mult)),
        dof_armature=mx.dof_armature.at[b.ball_dofs].set(p["armature"]),
    )


def evaluate(cfg: RolloutConfig, tab: Tables, mx, p):
    """(metrics, status, traces) of one configuration: p maps every traced parameter to its value."""
    with jax.default_matmul_precision(cfg.matmul_precision.jax_precision):
        p = {k: jnp.asarray(v, dtype=cfg.fdt) for k, v in p.items()}
        m = with_joint_params(cfg, tab, mx, p)
        # jax.checkpoint of each recorded sample: reverse mode keeps one SampleState per sample and recomputes
        # the decim steps inside it on the way back (memory ~ n_samples + decim states, not n_samples x decim);
        # forward runs are unchanged by it
        sample = jax.checkpoint(partial(record, cfg, tab, m, p), prevent_cse=False)
        end, tr = jax.lax.scan(sample, initial_state(cfg, tab, m, p), None, length=cfg.n_samples)
        metrics = final_metrics(cfg, tab, p, end, tr)
        status = jnp.where((end.status == Status.OK) & ~jnp.all(jnp.isfinite(tr["pitch_deg"])),
                           Status.NONFINITE, end.status).astype(jnp.int32)
        return metrics, status, tr


def make_rollout(b: Built, cfg: RolloutConfig, ext_link: int):
    """(evaluate(traced params) -> (metrics, status, traces) for one configuration, the mjx.Model)."""
    mx = backend.put_model(b.mj, cfg.backend)
    tab = Tables(b=b, ext_body=int(b.link_body[ext_link]))
    run = partial(evaluate, cfg, tab, mx)
    return (backend.forward_only(run) if cfg.backend is Backend.WARP else run), mx
