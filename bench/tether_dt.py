"""Effect of dt_s (and of the bridle representation) on the tether results, CPU float32.

usage: python bench/tether_dt.py n_links branch_links bridle dt1,dt2,...
"""
import sys
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from models.tether import MODEL  # noqa: E402
from sweep.batch import batched_program, stack_traced  # noqa: E402

nl, bl, bridle = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
dts = [float(x) for x in sys.argv[4].split(",")]
rows = {"gravity": dict(init_pitch_deg=5.0), "wind5": dict(init_pitch_deg=0.0, wind_speed=-5.0),
        "flight10": dict(init_pitch_deg=0.0, wind_speed=-5.0, flight_speed=5.0)}
b = stack_traced(MODEL, list(rows.values()))
keys = ("pitch_final_deg", "pitch_overshoot_deg", "settling_time_s", "trail_offset_m", "tension_top_n")
for dt in dts:
    bp = batched_program(MODEL, dict(n_links=nl, branch_links=bl, n_branches=4, dt_s=dt, duration_s=30.0,
                                     record_dt_s=0.05, bridle=bridle), devices=jax.devices()[:1])
    prog = bp.program
    tc = bp.compile(b)
    out, _, tr = bp.run(b)
    o = jax.tree_util.tree_map(np.asarray, out)
    print(f"n_links={nl} branch_links={bl} bridle={bridle} dt={dt}: nv={prog.info['nv']} compile {tc:.1f}s "
          f"run {tr:.1f}s (3 cfg x 30 s), status {o.status.tolist()}")
    for i, name in enumerate(rows):
        print(f"  {name:9s} " + "  ".join(f"{k}={o.metrics[k][i]:.4f}" for k in keys))
