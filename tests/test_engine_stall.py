"""A chunk that hangs stops the run within its bound (exit 3, one paragraph), every finished chunk kept; the same
command then resumes and computes only the rest. The hang is injected by the test's own model package
(tests/external_model.py: a host callback that sleeps inside the computation, as a device or kernel that never
finishes would)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import external_model as ext
from sweep.api import check_stall
from sweep.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
STUDY = f'''model = "{ext.NAME}"
name = "stall"
[fixed]
duration_s = 1.0
[grid]
x0_m = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
'''


def sweep_run(study: Path, out: Path, site: Path, *extra, hang: str | None = None, timeout: float = 240):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(ROOT), os.environ.get("PYTHONPATH", "")])}
    env.pop(ext.HANG_X0_ENV, None)
    if hang is not None:
        env[ext.HANG_X0_ENV] = hang
    t = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "sweep.cli", "run", str(study), "--out", str(out), "--chunk", "2",
                        "--no-progress", "--no-report", "--no-figures", *extra], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=timeout)
    return p.returncode, p.stderr, time.monotonic() - t


def test_a_hanging_chunk_stops_the_run_and_the_rerun_resumes(tmp_path):
    site = ext.install(tmp_path / "site")
    study = tmp_path / "stall.toml"
    study.write_text(STUDY)
    out = tmp_path / "out"
    # rows 2 and 3 (x0 3.0 and 4.0) are the second chunk: the first finishes, the second hangs
    rc, err, wall = sweep_run(study, out, site, "--stall-after", "3", hang="3.0")
    assert rc == 3, err
    assert "chunk b000-c00001 (2 rows, bucket 1) made no progress in 3 s" in err, err
    assert "2 of 6 rows are saved" in err and "rerun the same command to resume" in err, err
    assert "Traceback" not in err
    assert wall < 120, wall     # the process start and the first chunk's compile, then 3 s
    m = json.loads((out / "manifest.json").read_text())
    states = {k: c["state"] for k, c in m["chunks"].items()}
    assert states["b000-c00000"] == "done" and states["b000-c00001"] != "done", states

    rc, err, _ = sweep_run(study, out, site)
    assert rc == 0, err
    assert "4 new, 2 resumed" in err, err
    import pandas as pd

    df = pd.concat([pd.read_parquet(f) for f in sorted((out / "metrics").glob("*.parquet"))])
    assert sorted(df["x0_m"]) == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0] and df["config_id"].is_unique


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), float("inf"), True, "60", 1e9])
def test_stall_bound_outside_its_range_is_refused_naming_it(bad):
    with pytest.raises(InputError, match=r"stall_after_s = .* must be a number of seconds in \(0, 604800\]"):
        check_stall(bad)


@pytest.mark.parametrize("sig, code, word", [(signal.SIGINT, 130, "Ctrl-C"), (signal.SIGTERM, 143, "SIGTERM")])
def test_a_signal_while_a_chunk_still_computes_ends_the_process_cleanly(tmp_path, sig, code, word):
    """The chunk's thread is still inside the computation when the command has saved its rows and printed its
    line: the process ends with the signal's code, never with an abort of that thread at the interpreter's exit."""
    site = ext.install(tmp_path / "site")
    study = tmp_path / "stall.toml"
    study.write_text(STUDY)
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(ROOT), os.environ.get("PYTHONPATH", "")]),
           ext.SLOW_X0_ENV: "3.0"}
    env.pop(ext.HANG_X0_ENV, None)
    p = subprocess.Popen([sys.executable, "-m", "sweep.cli", "run", str(study), "--out", str(out), "--chunk", "2",
                          "--no-progress", "--no-report", "--no-figures"], cwd=ROOT, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 240
    while time.time() < deadline and not _chunk_done(out, "b000-c00000"):
        time.sleep(0.05)
    time.sleep(0.5)    # the second chunk (x0 3.0) is inside its 5 s callback
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == code, err
    assert f"sweep: stopped by {word}" in err and "2 of 6 rows are saved" in err, err
    assert "terminate called" not in err and "FATAL" not in err and "Traceback" not in err, err


def _chunk_done(out: Path, name: str) -> bool:
    try:
        return json.loads((out / "manifest.json").read_text())["chunks"][name]["state"] == "done"
    except (OSError, ValueError, KeyError):
        return False
