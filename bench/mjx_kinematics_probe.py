"""Smallest probe of the CPU regression: jit(mjx.kinematics) on a 6-link ball chain, one config.
python bench/mjx_kinematics_probe.py   (prints jax version, first-call and per-call milliseconds)"""
import json
import time

import jax
import mujoco
from mujoco import mjx

from mjx_cpu_pin import chain_xml

m = mujoco.MjModel.from_xml_string(chain_xml(6))
mx, t = mjx.put_model(m), time.perf_counter()
d = mjx.make_data(mx)
kin = jax.jit(mjx.kinematics)
jax.block_until_ready(kin(mx, d))
first = time.perf_counter() - t
t = time.perf_counter()
for _ in range(10):
    jax.block_until_ready(kin(mx, d))
print(json.dumps({"jax": jax.__version__, "mujoco": mujoco.__version__, "first_call_s": round(first, 2),
                  "kinematics_ms": round((time.perf_counter() - t) / 10 * 1e3, 3)}), flush=True)
