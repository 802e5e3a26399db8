"""The Ray backend on a local 2-CPU cluster: the local run's table, a killed worker's chunk re-run,
no duplicate rows, resume. The worker is killed by the test's own model package (tests/external_model.py:
the first process that compiles its program exits), so the product carries no fault hook."""
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

import external_model as ext
import sweep

ray = pytest.importorskip("ray")
ROOT = Path(__file__).resolve().parents[1]
STUDY = f"""
model = "{ext.NAME}"
[fixed]
duration_s = 2.0
[grid]
tau_s = [0.5, 1.0, 3.0]
x0_m = [1.0, 2.0, -1.0, 4.0]
n_steps = [10, 12]
[output]
traces = 5
"""
OSC_STUDY = """
model = "oscillator"
[fixed]
duration_s = 2.0
[grid]
omega_rad_s = [1.0, 2.0, 3.0]
zeta = [0.0, 0.2, 0.9, 1.5]
n_steps = [100, 120]
[output]
traces = 5
"""


def test_ray_backend_matches_local_and_survives_a_killed_worker(write_study, tmp_path, monkeypatch):
    site = ext.install(tmp_path / "site")
    monkeypatch.syspath_prepend(str(site))
    path = write_study(STUDY)
    local = sweep.run(path, out=tmp_path / "local", chunk=4, progress=False)
    marker = tmp_path / "worker-died"
    script = (f"import sweep.execute.ray_backend as r, ray; ray.init(num_cpus=2, include_dashboard=False, "
              f"log_to_driver=False, runtime_env={{'env_vars': {{{ext.DIE_ONCE_ENV!r}: {str(marker)!r}}}}}); "
              f"r.run_ray({str(path)!r}, {str(tmp_path / 'ray')!r}, chunk=4, progress=False)")
    # the driver and the workers it starts import this checkout's sweep and find the test's model package
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": os.pathsep.join([str(ROOT), str(site)])}
    p = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert marker.exists(), "a worker died compiling"
    remote = pd.read_parquet(tmp_path / "ray" / "metrics").sort_values("row").reset_index(drop=True)
    assert remote["row"].is_unique and len(remote) == 24
    pd.testing.assert_frame_equal(remote, local)
    pd.testing.assert_frame_equal(sweep.load_traces(tmp_path / "ray"), sweep.load_traces(tmp_path / "local"))
    # a second ray run of the finished study resumes: nothing to do, same table
    p = subprocess.run([sys.executable, "-m", "sweep.cli", "run", str(path), "--out", str(tmp_path / "ray"),
                        "--backend", "ray", "--chunk", "4", "--no-progress", "--resume"], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "is already complete (24 rows of this study version)" in p.stderr


def test_ray_backend_takes_overrides_and_grows_a_study(write_study, tmp_path):
    """`--backend ray` with overrides: the effective study is the overridden one, and adding a grid value
    later computes only the new rows (the same table as a local run of the grown study)."""
    path = write_study(OSC_STUDY)
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}

    def ray_run(*overrides):
        cmd = [sys.executable, "-m", "sweep.cli", "run", str(path), *overrides, "--out", str(tmp_path / "ray"),
               "--backend", "ray", "--chunk", "4", "--no-progress", "--no-figures", "--no-report"]
        p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, p.stderr[-3000:]
        return p.stderr

    ray_run("grid.zeta=0.2,0.9", "fixed.duration_s=1.5")
    assert len(sweep.load(tmp_path / "ray")) == 12
    err = ray_run("grid.zeta=0.2,0.9,1.5", "fixed.duration_s=1.5")
    assert "6 new, 12 resumed" in err, err[-2000:]
    local = sweep.run(path, out=tmp_path / "local", chunk=4, progress=False, figures=False,
                      overrides=["grid.zeta=0.2,0.9,1.5", "fixed.duration_s=1.5"])
    remote = sweep.load(tmp_path / "ray").sort_values("row").reset_index(drop=True)
    assert (remote["duration_s"] == 1.5).all() and len(remote) == 18
    pd.testing.assert_frame_equal(remote, local.sort_values("row").reset_index(drop=True))
