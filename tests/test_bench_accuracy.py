"""bench/accuracy.py on its small structure (CPU): the dt 1 ms float32 rows against a float64 run of the same rows
are within the acceptance check's tolerances, and the table says so; the variants' tables are those the
check compares."""
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import accuracy  # noqa: E402
import gpu_check  # noqa: E402


def test_variants_change_only_their_own_fields():
    _, base = accuracy.make_table({"rows": 16, "fixed": accuracy.VARIANTS["dt1"]})
    _, dt3 = accuracy.make_table({"rows": 16, "fixed": accuracy.VARIANTS["dt3"]})
    _, l12 = accuracy.make_table({"rows": 16, "fixed": accuracy.VARIANTS["links12"]})
    _, check = gpu_check.make_table({"set": "connect", "rows": 16})
    assert base.equals(check)
    assert set(dt3["dt_s"]) == {0.003} and set(dt3["eq_timeconst_s"]) == {0.006}
    assert set(l12["n_links"]) == {12} and set(l12["dt_s"]) == {0.001}
    same = [c for c in check.columns if c not in ("dt_s", "eq_timeconst_s", "n_links", "record_dt_s", "config_id")]
    assert dt3[same].equals(check[same]) and l12[same].equals(check[same])


def test_small_run_dt1_within_the_tolerances_of_float64(tmp_path):
    out = tmp_path / "acc.json"
    rc = accuracy.main(["--small", "--variants", "dt1", "--work", str(tmp_path), "--out", str(out),
                        "--deadline", "1500"])
    assert rc == 0
    (row,) = json.loads(out.read_text())["results"]
    assert row["variant"] == "dt1" and row["diverged"] == 0 and row["pass"]
    assert row["compare"]["pitch_final_deg"]["max_abs_diff"] < gpu_check.TOLERANCES["pitch_final_deg"][0]
    assert "| dt1 | 0.001 |" in out.with_suffix(".md").read_text()
