"""Chunks are sharded over all local devices; the table is identical to the one-device run.
Runs in a subprocess with 4 fake CPU devices (--xla_force_host_platform_device_count)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
STUDY = """
model = "oscillator"
[fixed]
duration_s = 3.0
[grid]
omega_rad_s = [1.0, 2.0, 3.0]
zeta = [0.0, 0.1, 0.4, 1.0, 2.0]
n_steps = [150, 300]
[output]
traces = 3
"""


def run(path, out, n_devices, *extra):
    env = {**os.environ, "XLA_FLAGS": f"--xla_force_host_platform_device_count={n_devices}",
           "JAX_PLATFORMS": "cpu"}
    p = subprocess.run([sys.executable, "-m", "sweep.cli", "run", str(path), "--out", str(out), "--no-progress",
                        *extra], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    return pd.read_parquet(out / "metrics").sort_values("row").reset_index(drop=True), \
        json.loads((out / "manifest.json").read_text())


def test_four_fake_devices_give_the_one_device_table(write_study, tmp_path):
    path = write_study(STUDY)
    one, m1 = run(path, tmp_path / "one", 1, "--chunk", "4")
    four, m4 = run(path, tmp_path / "four", 4, "--chunk", "6")  # 6 is rounded up to a multiple of 4
    assert m1["device"]["count"] == 1 and m4["device"]["count"] == 4
    assert m4["chunk_sizes"] == {"0": 8, "1": 8}
    pd.testing.assert_frame_equal(one, four)
    t1 = pd.read_parquet(tmp_path / "one" / "traces").sort_values(["row", "step"]).reset_index(drop=True)
    t4 = pd.read_parquet(tmp_path / "four" / "traces").sort_values(["row", "step"]).reset_index(drop=True)
    pd.testing.assert_frame_equal(t1, t4)
