"""Throughput of the tether rollout: env-steps/s for a batch of configurations (CPU or GPU).

usage: python bench/tether_throughput.py --batch 4096 --n_links 28 --branch_links 2 --bridle connect \
           --dt 0.001 --duration 1.0 [--solver Newton --iterations 4 --ls 4 --record_dt 0.05]
Prints compile time, run time (second call), env-steps/s, and the status counts. Configurations vary in
damping (1-40) and wind (0 to -8 m/s) so that the batch is not degenerate.
"""
import argparse
import sys
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from models.tether import MODEL  # noqa: E402
from sweep.batch import batched_program, stack_traced  # noqa: E402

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

bp = batched_program(MODEL, dict(n_links=a.n_links, branch_links=a.branch_links, n_branches=a.n_branches,
                                 bridle=a.bridle, dt_s=a.dt, duration_s=a.duration, record_dt_s=a.record_dt,
                                 solver=a.solver, solver_iterations=a.iterations, ls_iterations=a.ls,
                                 jacobian=a.jacobian), devices=jax.devices()[:1])
prog = bp.program
rng = np.random.default_rng(0)
damping, wind = rng.uniform(1, 40, a.batch), rng.uniform(-8, 0, a.batch)
b = stack_traced(MODEL, [dict(damping=d, wind_speed=w) for d, w in zip(damping, wind)])
tc = bp.compile(b)
bp.run(b)
out, _, tr = bp.run(b)   # the second call, ended by block_until_ready
steps = prog.info["n_samples"] * prog.info["decim"]
st_ok = int((np.asarray(out.status) == 0).sum())
print(f"device={jax.devices()[0].platform} jax={jax.__version__} nv={prog.info['nv']} neq={prog.info['neq']} "
      f"batch={a.batch} steps={steps} bridle={a.bridle} dt={a.dt} solver={a.solver}/{a.iterations}/{a.ls}")
print(f"compile {tc:.1f} s, run {tr:.2f} s, {a.batch * steps / tr / 1e6:.3f} M env-steps/s, "
      f"{tr / (a.batch * a.duration):.2e} s wall per config per simulated s, ok {st_ok}/{a.batch}")
