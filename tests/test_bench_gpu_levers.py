"""bench/gpu_levers.py: the lever specs, the table from worker results, and the whole harness on a tiny
structure (slow: two CPU compiles)."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
import gpu_levers  # noqa: E402


def test_specs_keep_the_order_asked_and_name_unknown_levers(tmp_path):
    sp = gpu_levers.specs(["newton1_ls1", "base", "autotune0", "links8"], tmp_path, small=False, repeats=3)
    assert [s["name"] for s in sp] == ["newton1_ls1", "base", "autotune0", "links8"]
    by = {s["name"]: s for s in sp}
    assert by["base"]["n"] == 4096 and by["base"]["n_links"] == 28 and by["base"]["no_cache"]
    assert by["links8"]["n_links"] == 8 and "n_links" not in by["links8"]["fixed"]
    assert "--xla_gpu_autotune_level=0" in by["autotune0"]["env"]["XLA_FLAGS"] and not by["base"]["env"]
    assert "profile" in by["base"] and "profile" not in by["autotune0"]
    with pytest.raises(SystemExit, match="unknown lever 'fast'"):
        gpu_levers.specs(["fast"], tmp_path, small=False, repeats=1)


def test_a_row_per_result_with_rate_and_projection_and_failures_named(tmp_path):
    base, rigid = gpu_levers.specs(["base", "rigid1"], tmp_path, small=False, repeats=1)
    ok = gpu_levers.row_of(base, {"name": "base", "run_s": 5.0, "steps": 500, "trace_lower_s": 10.0,
                                  "xla_compile_s": 100.0, "not_ok": 0, "nv": 112,
                                  "profile": {"kernels_per_step": 619.0, "device_busy_us_per_step": 10948.0}})
    assert ok["env_steps_per_s"] == pytest.approx(4096 * 500 / 5.0)
    assert ok["wall_s_4096x60s"] == pytest.approx(4096 * 60000 / ok["env_steps_per_s"])
    failed = gpu_levers.row_of(rigid, {"name": "rigid1", "error": "stopped at the deadline of 530 s"})
    md = gpu_levers.table_md([ok, failed], "Levers")
    assert "| base | 4096 | 112 | 10.0 | 100.0 | 5.000 | 0.410 | 600 | 619 | 10948 | 0 |" in md
    assert "| rigid1 | 4096 | - |" in md and "stopped at the deadline of 530 s" in md
    silent = gpu_levers.row_of(rigid, {"name": "rigid1"})
    assert "no result" in silent["error"] and "rigid1.log" in silent["error"]


@pytest.mark.slow
def test_the_harness_times_each_lever_and_writes_every_result(tmp_path):
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "bench/gpu_levers.py", "--out", str(out), "--small", "--levers",
                        "base,newton1_ls1", "--deadline", "600", "--start-if-left", "30", "--repeats", "2"],
                       cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-2000:]
    rows = [json.loads(line) for line in (out / "levers.jsonl").read_text().splitlines()]
    assert [r["lever"] for r in rows] == ["base", "newton1_ls1"]
    assert all(r["env_steps_per_s"] > 0 and r["not_ok"] == 0 and len(r["runs_s"]) == 2 for r in rows)
    assert "| newton1_ls1 | 64 |" in (out / "levers.md").read_text()
