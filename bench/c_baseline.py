"""MuJoCo C baseline for the tether benchmark: the same MjModel (sweep_models.tether.build), the same dt,
integrator and solver, the same drag laws and PID (ported to numpy, vectorised over the configurations a
process holds), stepped by `mujoco.mj_step` in a process pool over all CPU cores. Also times the bare
stepping cost with `mujoco.rollout` (no drag, multi-threaded C), an upper bound for any C baseline.

The numpy port follows models/tether/rollout.py (`forces`, `substep`): paper drag law on the links (and on the
rigid bridle's elements), the ring's projected-area drag at its centre, the fin's normal force, PID on the
slide, all from the state left by the previous step. `check_against_mjx` compares the two on a small model.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

EPS_V2 = 1e-8


def _vnorm(v):
    return np.sqrt(np.sum(v * v, axis=-1) + EPS_V2)


def _cd(re, override):
    re = np.maximum(re, 1.0)
    sub = 1.0 + 10.0 * re ** (-2.0 / 3.0)
    s = 1.0 / (1.0 + np.exp(-(np.log(re) - np.log(3.0e5)) / 0.1))
    cd = sub * (1.0 - s) + 0.35 * s
    return np.where(override > 0, override, cd)


def _setup(static: dict):
    from sweep.registry import get_model
    from sweep_models.tether import geometry
    from sweep_models.tether.build import build

    model = get_model("tether")
    full = {**{p.name: p.default for p in model.params if p.static}, **static}
    return build(geometry(full)), {p.name: p.default for p in model.params if not p.static}, full


def _worker(job):
    static, damping, wind, n_steps = job
    import mujoco

    b, p, full = _setup(static)
    g = b.geom
    ring_law = full["antenna_drag"]
    K = len(damping)
    models_, datas = [], []
    for k in range(K):
        m = mujoco.MjModel.from_xml_string(b.xml)
        m.dof_damping[b.ball_dofs] = damping[k] * b.damp_mult
        m.dof_armature[b.ball_dofs] = p["armature"]
        d = mujoco.MjData(m)
        a = math.radians(p["init_pitch_deg"])
        d.qpos[b.top_ball_qpos:b.top_ball_qpos + 4] = [math.cos(a / 2), 0, math.sin(a / 2), 0]
        models_.append(m), datas.append(d)
    links, ant, drone = b.link_body, b.antenna_body, b.drone_body
    ax_local, L = b.link_axis_local, b.link_len
    a_edge = 2.0 * g.antenna_r_out_m * g.antenna_height_m
    a_face = math.pi * (g.antenna_r_out_m ** 2 - g.antenna_r_in_m ** 2)
    rho, nu, dt = p["air_density"], p["air_viscosity"], g.dt_s
    air = np.zeros((K, 3))
    air[:, 0] = wind
    sl = b.slide_dofs[0]
    integ, v_prev = np.zeros(K), np.zeros(K)
    nb = models_[0].nbody
    t0 = time.perf_counter()
    for step in range(n_steps):
        cvel = np.stack([d.cvel for d in datas])                     # [K, nb, 6]
        xipos = np.stack([d.xipos for d in datas])
        xmat = np.stack([d.xmat for d in datas]).reshape(K, nb, 3, 3)
        root = np.stack([d.subtree_com[drone] for d in datas])
        w = cvel[:, :, :3]
        v = cvel[:, :, 3:] + np.cross(w, xipos - root[:, None])
        axis = np.einsum("knij,nj->kni", xmat[:, links], ax_local)
        v_rel = air[:, None] - v[:, links]
        speed = _vnorm(v_rel)
        cd = _cd(speed * g.tether_diameter_m / nu, p["cd_tether"])
        f_link = (0.5 * rho * g.tether_diameter_m * L * cd * np.abs(axis[..., 2]) * speed)[..., None] * v_rel
        Ra = xmat[:, ant]
        com = xipos[:, ant]
        r_c = np.stack([d.xpos[ant] for d in datas]) - com
        va = air - (v[:, ant] + np.cross(w[:, ant], r_c))
        sa = _vnorm(va)
        c = np.sum(va * Ra[:, :, 2], -1) / sa
        if ring_law == "paper":   # front surface scaled by |cos tilt| (models/tether/aero.py)
            area = a_edge * np.abs(Ra[:, 2, 2])
        else:
            area = a_edge * np.sqrt(np.maximum(1 - c * c, 0) + 1e-12) + a_face * np.sqrt(c * c + 1e-12)
        f_ant = (0.5 * rho * _cd(sa * g.antenna_r_out_m / nu, p["cd_antenna"]) * area * sa)[:, None] * va
        r_fin = r_c + Ra @ np.array([-1.0, 0, 0]) * p["fin_arm_m"]
        vf = air - (v[:, ant] + np.cross(w[:, ant], r_fin))
        n_f = Ra[:, :, 1]
        vn = np.sum(vf * n_f, -1)
        st = _vnorm(vf - vn[:, None] * n_f)
        f_fin = (0.5 * rho * p["fin_area_m2"] * (p["fin_lift_slope"] * st * vn + p["cd_fin"] *
                                                 np.sqrt(vn * vn + EPS_V2) * vn))[:, None] * n_f
        f_a = f_ant + f_fin
        t_a = np.cross(r_c, f_ant) + np.cross(r_fin, f_fin)
        if len(b.virt_len):  # rigid bridle: branch elements fixed in the antenna body
            r_v = (np.stack([d.xpos[ant] for d in datas])[:, None] + np.einsum("kij,ej->kei", Ra, b.virt_center)
                   - com[:, None])
            ax_v = np.einsum("kij,ej->kei", Ra, b.virt_axis)
            vv = air[:, None] - (v[:, ant][:, None] + np.cross(w[:, ant][:, None], r_v))
            sv = _vnorm(vv)
            cdv = _cd(sv * g.tether_diameter_m / nu, p["cd_tether"])
            f_v = (0.5 * rho * g.tether_diameter_m * b.virt_len * cdv * np.abs(ax_v[..., 2]) * sv)[..., None] * vv
            f_a = f_a + f_v.sum(1)
            t_a = t_a + np.cross(r_v, f_v).sum(1)
        on = 1.0 if step > 0 else 0.0
        vel = np.array([d.qvel[sl] for d in datas])
        e = p["flight_speed"] - vel
        lim = p["pid_force_max_n"] / max(p["pid_ki"], 1e-6)
        integ = np.clip(integ + e * dt, -lim, lim)
        f = np.clip(p["pid_kp"] * e + p["pid_ki"] * integ - p["pid_kd"] * (vel - v_prev) / dt,
                    -p["pid_force_max_n"], p["pid_force_max_n"])
        v_prev = vel
        for k, (m, d) in enumerate(zip(models_, datas)):
            d.xfrc_applied[:] = 0
            d.xfrc_applied[links, :3] = on * f_link[k]
            d.xfrc_applied[ant, :3] += on * f_a[k]
            d.xfrc_applied[ant, 3:] += on * t_a[k]
            d.qfrc_applied[sl] = f[k]
            mujoco.mj_step(m, d)
    wall = time.perf_counter() - t0
    # MuJoCo resets a configuration whose accelerations blow up (and warns): count those as not finite
    bad = int(mujoco.mjtWarning.mjWARN_BADQACC)
    finite = sum(bool(np.isfinite(d.qpos).all()) and d.warning[bad].number == 0 for d in datas)
    pitch = [math.degrees(math.asin(-d.xmat[ant].reshape(3, 3)[2, 0])) for d in datas]
    return wall, finite, pitch


def check_against_mjx(static: dict, damping: float, wind: float, duration: float) -> dict:
    """Final antenna pitch of one configuration: this numpy/C port against the MJX rollout (engine path)."""
    import jax

    from sweep.compute.buckets import make_buckets
    from sweep.compute.batch import stack_traced
    from sweep.compute.runner import BucketRunner
    from sweep.input.space import expand
    from sweep.input.study import parse_study

    fixed = {**static, "duration_s": duration, "record_dt_s": static["dt_s"], "damping": damping,
             "wind_speed": wind}
    study = parse_study('model = "tether"\n[fixed]\n' + "\n".join(f"{k} = {v!r}" for k, v in fixed.items()))
    table = expand(study)
    runner = BucketRunner(study.model, make_buckets(study.model, table)[0], jax.local_devices())
    out, _, _ = runner.evaluate(stack_traced(study.model, table))
    b, _, _ = _setup(static)
    n_steps = int(round(duration / b.geom.dt_s))
    _, finite, pitch = _worker((static, np.array([damping]), np.array([wind]), n_steps))
    mjx_pitch = float(np.asarray(out.traces["pitch_deg"])[0, -1])
    return {"mjx_pitch_deg": mjx_pitch, "c_pitch_deg": pitch[0], "c_finite": finite}


def _nodrag(b, n_cfg, n_steps, threads):
    import mujoco
    from mujoco import rollout

    m = b.mj
    state = np.zeros((n_cfg, mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
    d = mujoco.MjData(m)
    mujoco.mj_getState(m, d, state[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    state[:] = state[0]
    datas = [mujoco.MjData(m) for _ in range(threads)]
    t = time.perf_counter()
    rollout.rollout(m, datas, state, nstep=n_steps)
    return time.perf_counter() - t


def run_c_baseline(n_cfg: int, duration: float, n_links: int, extra: str = "", processes: int | None = None) -> dict:
    import tomllib

    static = {"n_links": n_links, **tomllib.loads(extra)} if extra else {"n_links": n_links}
    b, _, full = _setup(static)
    n_steps = int(round(duration / b.geom.dt_s))
    procs = processes or os.cpu_count() or 1
    rng = np.random.default_rng(0)
    damping, wind = rng.uniform(5, 40, n_cfg), rng.uniform(-8, 0, n_cfg)
    slabs = np.array_split(np.arange(n_cfg), procs)
    jobs = [(static, damping[s], wind[s], n_steps) for s in slabs if len(s)]
    t = time.perf_counter()
    with ProcessPoolExecutor(len(jobs)) as ex:
        res = list(ex.map(_worker, jobs))
    wall = time.perf_counter() - t
    step_wall = max(r[0] for r in res)   # the slowest process's stepping loop (model set-up excluded)
    nd = _nodrag(b, n_cfg, n_steps, procs)
    return {"configs": n_cfg, "steps": n_steps, "processes": len(jobs), "threads": procs,
            "wall_s_incl_setup": wall, "step_wall_s": step_wall, "env_steps_per_s": n_cfg * n_steps / step_wall,
            "finite": int(sum(r[1] for r in res)), "nodrag_wall_s": nd,
            "nodrag_env_steps_per_s": n_cfg * n_steps / nd, "nv": int(b.mj.nv), "neq": int(b.mj.neq)}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog='example: python bench/c_baseline.py --configs 256 --duration 2 '
                                        '--extra $\'bridle = "rigid"\\ndt_s = 0.005\' --out c_rigid_dt5.json')
    ap.add_argument("--configs", type=int, default=4, help="configurations (damping, wind sampled at random)")
    ap.add_argument("--duration", type=float, default=0.2, help="simulated seconds per configuration")
    ap.add_argument("--n-links", type=int, default=28, help="main tether links (28: the paper structure)")
    ap.add_argument("--extra", default="", help="other static parameters as TOML lines, e.g. 'dt_s = 0.005'")
    ap.add_argument("--processes", type=int, default=None, help="worker processes (default: all CPU cores)")
    ap.add_argument("--out", default="", help="also write the result as JSON to this file")
    a = ap.parse_args(argv)
    r = run_c_baseline(a.configs, a.duration, a.n_links, a.extra, a.processes)
    print(json.dumps(r, indent=1))
    if a.out:
        with open(a.out, "w") as f:
            json.dump(r, f, indent=1)


if __name__ == "__main__":
    main()
