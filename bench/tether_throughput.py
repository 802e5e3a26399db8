"""Throughput of the tether rollout: env-steps/s for a batch of configurations (CPU or GPU).

usage: python bench/tether_throughput.py --batch 4096 --n_links 28 --branch_links 2 --bridle connect \
           --dt 0.001 --duration 1.0 [--solver Newton --iterations 4 --ls 4 --record_dt 0.05]
Prints compile time, run time (second call), env-steps/s, and the status counts. Configurations vary in
damping (1-40) and wind (0 to -8 m/s) so that the batch is not degenerate.
"""
import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from models.tether import MODEL

ap = argparse.ArgumentParser()
ap.add_argument("--batch", type=int, default=256)
ap.add_argument("--n_links", type=int, default=28)
ap.add_argument("--branch_links", type=int, default=2)
ap.add_argument("--n_branches", type=int, default=4)
ap.add_argument("--bridle", default="connect")
ap.add_argument("--dt", type=float, default=0.001)
ap.add_argument("--duration", type=float, default=1.0)
ap.add_argument("--record_dt", type=float, default=0.05)
ap.add_argument("--solver", default="Newton")
ap.add_argument("--iterations", type=int, default=4)
ap.add_argument("--ls", type=int, default=4)
ap.add_argument("--jacobian", default="dense")
a = ap.parse_args()

st = {p.name: p.default for p in MODEL.params if p.static}
st.update(n_links=a.n_links, branch_links=a.branch_links, n_branches=a.n_branches, bridle=a.bridle, dt_s=a.dt,
          duration_s=a.duration, record_dt_s=a.record_dt, solver=a.solver, solver_iterations=a.iterations,
          ls_iterations=a.ls, jacobian=a.jacobian)
prog = MODEL.build(st)
base = {p.name: p.default for p in MODEL.params if not p.static}
rng = np.random.default_rng(0)
b = {k: jnp.asarray(np.broadcast_to(np.asarray(v, np.float32), (a.batch,) + np.shape(v)).copy()) for k, v in base.items()}
b["damping"] = jnp.asarray(rng.uniform(1, 40, a.batch), jnp.float32)
b["wind_speed"] = jnp.asarray(rng.uniform(-8, 0, a.batch), jnp.float32)
f = jax.jit(jax.vmap(prog.evaluate))
t0 = time.perf_counter()
c = f.lower(b).compile()
tc = time.perf_counter() - t0
out = jax.block_until_ready(c(b))
t0 = time.perf_counter()
out = jax.block_until_ready(c(b))
tr = time.perf_counter() - t0
steps = prog.info["n_samples"] * prog.info["decim"]
st_ok = int((np.asarray(out.status) == 0).sum())
print(f"device={jax.devices()[0].platform} jax={jax.__version__} nv={prog.info['nv']} neq={prog.info['neq']} "
      f"batch={a.batch} steps={steps} bridle={a.bridle} dt={a.dt} solver={a.solver}/{a.iterations}/{a.ls}")
print(f"compile {tc:.1f} s, run {tr:.2f} s, {a.batch * steps / tr / 1e6:.3f} M env-steps/s, "
      f"{tr / (a.batch * a.duration):.2e} s wall per config per simulated s, ok {st_ok}/{a.batch}")
