"""Measure MJX on the CPU under the installed jax: the data behind the version pin.

A 12-link ball-joint chain (the shape of the tether), 64 configurations vmapped, N steps of `mjx.step`
inside one jitted `lax.scan`; baseline: MuJoCo C `rollout` on the same model in the same process.
Run it once per candidate environment:  python bench/mjx_cpu_pin.py [--steps 1000]
"""
import argparse
import json
import os
import time

import jax
import mujoco
import numpy as np
from mujoco import mjx


def chain_xml(n_links: int, link_m: float = 0.14) -> str:
    body = ""
    for i in range(n_links):
        body += (f'<body name="l{i}" pos="0 0 {-link_m if i else 0}"><joint type="ball" damping="20" '
                 f'armature="1e-4"/><geom type="capsule" fromto="0 0 0 0 0 {-link_m}" size="0.0015" mass="0.0014"/>')
    body += "</body>" * n_links
    return (f'<mujoco><option timestep="0.001" integrator="implicitfast"/><worldbody>{body}'
            f'</worldbody></mujoco>')


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--links", type=int, default=12)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--steps", type=int, default=1000)
    args = ap.parse_args()
    m = mujoco.MjModel.from_xml_string(chain_xml(args.links))
    mx = mjx.put_model(m)
    d0 = mjx.make_data(mx)
    qpos = np.tile(np.asarray(m.qpos0), (args.batch, 1))
    rng = np.random.default_rng(0)
    qpos[:, :4] = np.array([np.cos(0.1), np.sin(0.1), 0, 0]) + 1e-3 * rng.standard_normal((args.batch, 4))
    qpos[:, :4] /= np.linalg.norm(qpos[:, :4], axis=1, keepdims=True)
    batch = jax.vmap(lambda q: d0.replace(qpos=q))(qpos)

    kin = jax.jit(mjx.kinematics)
    jax.block_until_ready(kin(mx, d0))
    t = time.perf_counter()
    for _ in range(20):
        jax.block_until_ready(kin(mx, d0))
    kin_ms = (time.perf_counter() - t) / 20 * 1e3
    print(json.dumps({"jax": jax.__version__, "kinematics_ms": round(kin_ms, 3)}), flush=True)

    @jax.jit
    def roll(d):
        def body(d, _):
            return jax.vmap(mjx.step, in_axes=(None, 0))(mx, d), None
        return jax.lax.scan(body, d, None, length=args.steps)[0]

    t = time.perf_counter()
    roll_c = roll.lower(batch).compile()
    compile_s = time.perf_counter() - t
    t = time.perf_counter()
    out = jax.block_until_ready(roll_c(batch))
    run_s = time.perf_counter() - t
    finite = bool(np.isfinite(np.asarray(out.qpos)).all())

    from mujoco import rollout
    datas = [mujoco.MjData(m) for _ in range(2)]
    state0 = np.zeros((args.batch, mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
    for i in range(args.batch):
        d = mujoco.MjData(m)
        d.qpos[:] = qpos[i]
        mujoco.mj_getState(m, d, state0[i], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    t = time.perf_counter()
    rollout.rollout([m] * args.batch, datas, state0, nstep=args.steps)
    c_s = time.perf_counter() - t

    res = dict(jax=jax.__version__, mujoco=mujoco.__version__, links=args.links, batch=args.batch,
               steps=args.steps, kinematics_ms=round(kin_ms, 3), compile_s=round(compile_s, 2),
               mjx_env_steps_per_s=round(args.batch * args.steps / run_s, 1), mjx_finite=finite,
               c_rollout_2threads_env_steps_per_s=round(args.batch * args.steps / c_s, 1),
               cpu_count=os.cpu_count())
    print(json.dumps(res))


if __name__ == "__main__":
    main()
