"""The model as the engine sees it: declarations, bad input (errors and per-row status), no silent NaN."""
import numpy as np
import pandas as pd
import pytest

from sweep.compute.batch import batched_program, evaluate_rows, metrics_frame
from sweep.model import ParamError
from sweep.registry import get_model

MODEL = get_model("chatter")


def _table(**cols):
    base = {p.name: p.default for p in MODEL.params}
    n = max((len(v) for v in cols.values() if isinstance(v, list)), default=1)
    data = {k: (cols[k] if isinstance(cols.get(k), list) else [cols.get(k, v)] * n) for k, v in base.items()}
    return pd.DataFrame(data)


def test_immersion_one_is_allowed():
    assert MODEL.param("immersion").coerce(1.0) == 1.0


@pytest.mark.parametrize("robot", ["kuka", "missing_robot.toml"])
def test_unknown_robot(robot):
    with pytest.raises(ParamError, match="robot"):
        MODEL.check(_table(robot=robot))
    with pytest.raises(ParamError, match="robot"):
        batched_program(MODEL, {"robot": robot})


def test_malformed_robot_toml(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("d = [0.4, 0\n")
    with pytest.raises(ParamError, match="valid TOML"):
        MODEL.check(_table(robot=str(bad)))
    short = tmp_path / "short.toml"
    short.write_text("d = [0, 0, 0, 0, 0, 0]\n")
    with pytest.raises(ParamError, match="missing"):
        MODEL.check(_table(robot=str(short)))
    neg = tmp_path / "neg.toml"
    neg.write_text("\n".join(f"{k} = [1, 1, 1, 1, 1, 1]" for k in ("d", "a", "alpha_deg", "offset_deg",
                                                                    "c_theta", "mass"))
                   + "\nk_theta = [1e6, 1e6, -1e6, 1e6, 1e6, 1e6]\n")
    with pytest.raises(ParamError, match="k_theta"):
        MODEL.check(_table(robot=str(neg)))


def test_non_spd_matrix_is_rejected_and_flagged():
    with pytest.raises(ParamError, match="k_xx"):
        MODEL.check(_table(robot="matrix", k_xy=[0.0, 5e6]))
    MODEL.check(_table(robot="matrix"))
    # the program's own guard, on rows the engine refuses at check
    res = metrics_frame(evaluate_rows(MODEL, [dict(k_xy=0.0), dict(k_xy=5e6), dict(m_xz=1e3)], robot="matrix",
                                      check_table=False))
    assert list(res.status) == [0, 3, 3]
    assert res.margin_x[1:].isna().all() and not res.stable_eig[1:].any() and not res.stable_eq12[1:].any()


def test_zero_tool_axis_is_rejected():
    with pytest.raises(ParamError, match="axis"):
        MODEL.check(_table(posture_mode="tcp", axis_x=0.0, axis_y=0.0, axis_z=0.0))


def test_no_nan_passed_off_as_ok():
    rng = np.random.default_rng(7)
    n = 64
    rows = [dict(tcp_x_m=rng.uniform(0.5, 3.5), tcp_y_m=rng.uniform(-1.5, 1.5), tcp_z_m=rng.uniform(0.0, 1.5),
                 tool_angle_deg=rng.uniform(0, 360), teeth=int(rng.integers(1, 9)),
                 immersion=rng.uniform(0.01, 1.0), depth_mm=rng.uniform(0, 20), feed_dir_deg=rng.uniform(0, 360),
                 spindle_tilt_deg=90.0, tool_offset_m=0.15, tool_length_m=0.25) for _ in range(n)]
    res = metrics_frame(evaluate_rows(MODEL, rows, posture_mode="tcp"))
    assert set(res.status) <= set(MODEL.status_codes) and (res.status == 0).any() and (res.status == 1).any()
    ok = res[res.status == 0]
    floats = [m.name for m in MODEL.metrics if m.dtype == "float" and m.name != "depth_lim_mm"]
    assert np.isfinite(ok[floats].to_numpy()).all()
    assert not np.isnan(ok.depth_lim_mm).any()
    bad = res[res.status != 0]
    assert bad[["margin_x", "margin_y", "margin_z", "max_real_eig", "depth_lim_mm"]].isna().all().all()
    assert not bad.stable_eq12.any() and not bad.stable_eig.any()
