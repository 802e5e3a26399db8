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
    assert set(df.status) == {"ok", "unreachable", "joint_limit"}
    assert (df.status[df.tcp_x_m == 4.0] == "unreachable").all()
    # spindle across the flange at tool angle 0 needs |q5| ~ 150 deg, beyond A5's 120
    assert (df.status[(df.tcp_x_m < 4.0) & (df.tool_angle_deg == 0.0)] == "joint_limit").all()
    assert (df.status[(df.tcp_x_m < 4.0) & (df.tool_angle_deg == 90.0)] == "ok").all()
    assert (df.ik_branch[df.status == "ok"] >= 0).all()
    ok = df[df.status == "ok"]
    assert np.isfinite(ok.margin_x).all() and df.margin_x[df.status != "ok"].isna().all()
    assert {"stable_eq12", "stable_eig", "depth_lim_mm", "max_real_eig", "kc_xx"} <= set(df.columns)
    assert (tmp_path / "out" / "figures" / "smoke.png").stat().st_size > 10_000


@pytest.mark.parametrize("name", STUDIES)
def test_study_files_parse(name):
    from sweep.input import space, study

    s = study.load_study(ROOT / "studies" / f"{name}.toml")
    table = space.expand(s)
    assert len(table) > 0
    s.model.check(table)


def test_margins_invariant_to_grid_order(tmp_path):
    """The same study with the grid keys and values in another order gives the same row per config_id."""
    import sweep

    src = (ROOT / "studies" / "chatter_smoke.toml").read_text()
    grid = src[src.index("[grid]"):]
    shuffled = src[:src.index("[grid]")] + "[grid]\ndepth_mm = [8.0, 1.0, 4.0]\ntool_angle_deg = [90.0, 0.0]\n" \
        "tcp_x_m = [1.9, 4.0, 1.4]\n"
    assert "tcp_x_m = [1.4, 1.9, 4.0]" in grid
    (tmp_path / "a.toml").write_text(src)
    (tmp_path / "b.toml").write_text(shuffled)
    a = sweep.run(tmp_path / "a.toml", out=tmp_path / "a", progress=False, figures=False).set_index("config_id")
    b = sweep.run(tmp_path / "b.toml", out=tmp_path / "b", progress=False, figures=False).set_index("config_id")
    assert sorted(a.index) == sorted(b.index)
    b = b.loc[a.index]
    cols = ["margin_x", "margin_y", "margin_z", "margin_min", "depth_lim_mm", "max_real_eig", "stable_eq12",
            "stable_eig", "status"]
    assert not (a.row.to_numpy() == b.row.to_numpy()).all()
    for c in cols:
        np.testing.assert_array_equal(a[c].to_numpy(), b[c].to_numpy(), err_msg=c)


def test_robot_file_content_is_part_of_the_configuration(tmp_path):
    """An edited robot file must not resume into the old results: its content hash is in the robot
    parameter's value, hence in every config_id and the table hash the store checks."""
    import sweep

    from sweep_models.chatter.robot import KR500

    def robot_file(k2):
        return "\n".join([
            "[robot]", "d = [0.479, 0, 0, -1.025, 0, -0.377]", "a = [0.5, 1.3, 0.055, 0, 0, 0]",
            "alpha_deg = [-90, 0, -90, 90, -90, 180]", "offset_deg = [0, -90, 180, 0, 0, 180]",
            f"k_theta = [2.3e6, {k2}, 2.8e6, 3.0e6, 0.2e6, 0.9e6]", "c_theta = [1.9e3, 1.4e3, 0.6e3, 1.9e3, 1.4e3, 1.4e3]",
            f"mass = {list(KR500.mass)}", ""])

    rpath = tmp_path / "arm.toml"
    rpath.write_text(robot_file("8.6e6"))
    study = tmp_path / "s.toml"
    study.write_text(f'model = "chatter"\nname = "robot_hash"\n[fixed]\nrobot = "{rpath}"\n'
                     "[grid]\nq1_deg = [0.0, 20.0]\n")
    out = tmp_path / "out"
    a = sweep.run(study, out=out, progress=False, figures=False)
    assert a.robot.str.contains("#sha256=").all()
    sweep.run(study, out=out, progress=False, figures=False, resume=True)        # unchanged: resumes
    rpath.write_text(robot_file("4.3e6"))
    # the edited file makes new configurations: the run in the same folder computes them, reusing nothing
    grown = sweep.run(study, out=out, progress=False, figures=False)
    b = sweep.run(study, out=tmp_path / "out2", progress=False, figures=False)
    assert (b.kc_xx.to_numpy() != a.kc_xx.to_numpy()).all()
    assert set(grown.config_id) == set(b.config_id) and not set(grown.config_id) & set(a.config_id)
    assert np.allclose(grown.sort_values("q1_deg").kc_xx.to_numpy(), b.sort_values("q1_deg").kc_xx.to_numpy())
