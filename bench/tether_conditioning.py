"""Effect of the conditioning choices of the tether model on its results (CPU, float32).

usage: python bench/tether_conditioning.py [n_links] [branch_links] [n_branches] [dt_s] [duration_s]
Runs one compiled program over armature values (traced) for three scenarios and prints the metrics.
"""
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from models.tether import MODEL  # noqa: E402
from sweep.batch import batched_program, stack_traced  # noqa: E402

nl, bl, nb = (int(a) for a in (sys.argv[1:4] if len(sys.argv) > 3 else (4, 1, 3)))
dt = float(sys.argv[4]) if len(sys.argv) > 4 else 0.002
dur = float(sys.argv[5]) if len(sys.argv) > 5 else 20.0
bp = batched_program(MODEL, dict(n_links=nl, branch_links=bl, n_branches=nb, dt_s=dt, duration_s=dur,
                                 record_dt_s=0.05 if dt <= 0.05 else dt), devices=jax.devices()[:1])
prog = bp.program
scen = {"gravity": dict(init_pitch_deg=5.0), "wind5": dict(init_pitch_deg=0.0, wind_speed=-5.0),
        "flight10": dict(init_pitch_deg=0.0, wind_speed=-5.0, flight_speed=5.0)}
arms = [0.0, 1e-5, 1e-4, 1e-3]
rows = [(s, a) for s in scen for a in arms]
batch = stack_traced(MODEL, [{**scen[s], "armature": a} for s, a in rows])
t0 = time.time()
out = jax.tree_util.tree_map(np.asarray, bp(batch))
print(f"n_links={nl} branch_links={bl} n_branches={nb} nv={prog.info['nv']} dt={dt} duration={dur}: "
      f"{time.time() - t0:.1f} s incl. compile")
keys = ("pitch_final_deg", "pitch_overshoot_deg", "settling_time_s", "trail_offset_m", "tension_top_n",
        "bridle_gap_max_mm")
print("scenario  armature  status  " + "  ".join(keys))
for i, (s, a) in enumerate(rows):
    print(f"{s:9s} {a:8.0e}  {int(out.status[i])}  " + "  ".join(f"{out.metrics[k][i]:10.4f}" for k in keys))
