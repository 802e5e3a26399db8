"""The benchmark's MuJoCo C baseline steps the same physics as the MJX rollout: its numpy port of the drag
and PID gives the same antenna pitch (connect bridle and rigid bridle, small models)."""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from c_baseline import check_against_mjx  # noqa: E402


@pytest.mark.parametrize("static, damping, wind", [
    ({"n_links": 3, "branch_links": 1, "n_branches": 3, "dt_s": 0.002}, 10.0, -5.0),
    ({"n_links": 3, "branch_links": 2, "n_branches": 4, "dt_s": 0.005, "bridle": "rigid"}, 15.0, -6.0),
])
def test_c_port_matches_mjx(static, damping, wind):
    r = check_against_mjx(static, damping=damping, wind=wind, duration=1.0)
    assert r["c_finite"] == 1
    assert abs(r["c_pitch_deg"] - r["mjx_pitch_deg"]) < 1e-3, r  # measured: 2e-5 and 4e-7 deg
    assert abs(r["mjx_pitch_deg"]) > 0.5  # the load moved: not a trivial comparison
