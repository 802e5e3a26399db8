"""The acceptance check's own logic (no compile): its sampled table and its comparison rule."""
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from sweep.errors import InputError
from sweep_models.tether.backend import problem as warp_problem
from sweep_models.tether.options import Backend

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import gpu_check  # noqa: E402


def test_table_corners_schedule_rows_and_ranges():
    model, t = gpu_check.make_table({"set": "connect"})
    assert len(t) == 1024 and set(t["bridle"]) == {"connect"} and set(t["duration_s"]) == {30.0}
    assert [tuple(r) for r in t[["damping", "wind_speed", "flight_speed"]].to_numpy()[:4]] == gpu_check.CORNERS
    for k, (lo, hi) in gpu_check.RANGES.items():
        assert t[k].between(lo, hi).all() and t[k].max() - t[k].min() > 0.9 * (hi - lo)
    sched = np.array([np.asarray(s).shape == (5, 3) and np.any(np.asarray(s)) for s in t["schedule"]])
    assert np.flatnonzero(sched).tolist() == list(range(7, 1024, 8))
    s7 = np.asarray(t["schedule"][7])
    assert s7[:, 0].tolist() == [0.0, 6.0, 12.0, 18.0, 24.0] and s7[:, 1].tolist() == [1.0, 3.0, 5.0, 5.0, 2.0]
    assert (t.loc[sched, ["flight_speed", "wind_speed"]] == 0).all().all()
    _, r = gpu_check.make_table({"set": "rigid", "rows": 16})
    assert len(r) == 16 and set(r["bridle"]) == {"rigid"} and set(r["dt_s"]) == {0.005}


def test_compare_passes_within_and_fails_outside_or_on_nan():
    ref = {k: [1.0, 2.0, np.nan] for k in gpu_check.TOLERANCES}
    same = gpu_check.compare(ref, ref)
    assert all(v["pass"] and v["max_abs_diff"] == 0 for v in same.values())
    a_tol = gpu_check.TOLERANCES["pitch_final_deg"][0]
    near = dict(ref, pitch_final_deg=[1.0 + 0.9 * a_tol, 2.0, np.nan])
    far = dict(ref, pitch_final_deg=[1.0 + 1.1 * a_tol, 2.0, np.nan])
    nan = dict(ref, pitch_final_deg=[1.0, np.nan, np.nan])
    assert gpu_check.compare(near, ref)["pitch_final_deg"]["pass"]
    assert not gpu_check.compare(far, ref)["pitch_final_deg"]["pass"]
    c = gpu_check.compare(nan, ref)["pitch_final_deg"]
    assert not c["pass"] and c["worst_row"] == 1


def test_backend_warp_runs_the_float32_sets_only_and_is_judged_on_them(tmp_path):
    sp = gpu_check.specs(tmp_path, reference=False, backend="warp")
    assert [s["name"] for s in sp] == ["connect_float32", "rigid_float32"]
    assert all(s["fixed"] == {"backend": "warp"} for s in sp)
    if warp_problem(Backend.WARP):   # the pinned CPU stack: the table itself is refused, naming the backend
        with pytest.raises(InputError, match="backend = 'warp'"):
            gpu_check.make_table({**sp[1], "rows": 4})
    else:
        _, t = gpu_check.make_table({**sp[1], "rows": 4})
        assert set(t["backend"]) == {"warp"} and set(t["bridle"]) == {"rigid"}
    assert [s["name"] for s in gpu_check.specs(tmp_path, reference=False)] == [
        "connect_float32", "rigid_float32", "connect_float64", "rigid_float64"]
    ref = json.loads(gpu_check.REFERENCE.read_text())["sets"]
    results = []
    for s in sp:   # outputs equal to the reference: a pass on float32 alone
        rows = ref[s["set"]]["float64"]
        np.savez(s["out"], **{k: np.asarray(v, float) for k, v in rows.items()})
        results.append({"name": s["name"], "run_s": 1.0, "not_ok": 0, "rows": 16})
    verdict = gpu_check.judge(results, sp)
    assert verdict["pass"] and verdict["backend"] == "warp"
    assert all("gpu_float64_vs_cpu_float64" not in c for c in verdict["comparisons"].values())
    np.savez(sp[0]["out"], **{k: np.asarray(v, float) + 1.0 for k, v in ref["connect"]["float64"].items()})
    assert not gpu_check.judge(results, sp)["pass"]
