"""End to end through the engine: the smoke study, its parquet columns, statuses and figure."""
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
STUDIES = ["chatter_smoke", "chatter_posture_map", "chatter_feed_direction", "chatter_criterion_vs_eig"]


def test_smoke_study_through_the_engine(tmp_path):
    import sweep

    df = sweep.run(ROOT / "studies" / "chatter_smoke.toml", out=tmp_path / "out", progress=False)
    assert len(df) == 18
    assert set(df.status) == {"ok", "unreachable"}
    assert (df.status[df.tcp_x_m == 4.0] == "unreachable").all()
    ok = df[df.status == "ok"]
    assert np.isfinite(ok.margin_x).all() and df.margin_x[df.status != "ok"].isna().all()
    assert {"stable_eq12", "stable_eig", "depth_lim_mm", "max_real_eig", "kc_xx"} <= set(df.columns)
    assert (tmp_path / "out" / "figures" / "smoke.png").stat().st_size > 10_000


@pytest.mark.parametrize("name", STUDIES)
def test_study_files_parse(name):
    from sweep import space, study

    s = study.load_study(ROOT / "studies" / f"{name}.toml")
    table = space.expand(s)
    assert len(table) > 0
    s.model.check(table)
