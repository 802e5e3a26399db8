"""The lobes model through the engine: the smoke study, its columns, statuses and figure; input errors."""
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_smoke_study_through_the_engine(tmp_path):
    import sweep

    df = sweep.run(ROOT / "studies" / "lobes_smoke.toml", out=tmp_path / "out", progress=False)
    assert len(df) == 9 and set(df.status) == {"ok"}
    assert np.isfinite(df.rho).all() and (df.stable == (df.rho < 1)).all()
    # one critical depth per speed, shared by its depth rows; stable below it, unstable just above
    g = df.groupby("spindle_rpm")["critical_depth_mm"].nunique()
    assert (g == 1).all()
    # every depth of the smoke grid is at least 0.059 mm from its speed's critical depth (finite at all three
    # speeds), further than the bisection bracket, so the verdict must follow the critical depth on every row
    assert (np.abs(df.depth_mm - df.critical_depth_mm) > 0.02).all()
    assert (df.stable == (df.depth_mm < df.critical_depth_mm)).all()
    assert (tmp_path / "out" / "figures" / "lobe_diagram.png").stat().st_size > 10_000


def test_zoa_through_the_engine(write_study, tmp_path):
    """method = zoa on the IS benchmark (1 DOF, slotting): one critical depth per speed, the verdict is
    depth < critical depth, the chatter frequency is near the 922 Hz mode (measured 923-1067 Hz); at
    21000 rpm within 3 % of the converged SD / published zeroth-order SD value 2.2567 mm (measured +1.1 %)."""
    import sweep

    p = write_study('model = "lobes"\n[fixed]\nmethod = "zoa"\ndepth_max_mm = 10.0\n[grid]\n'
                    'spindle_rpm = [9000.0, 14000.0, 21000.0]\ndepth_mm = [0.5, 4.0]\n')
    df = sweep.run(p, out=tmp_path / "out", progress=False, figures=False)
    assert set(df.status) == {"ok"}
    assert (df.groupby("spindle_rpm")["critical_depth_mm"].nunique() == 1).all()
    assert (df.stable == (df.depth_mm < df.critical_depth_mm)).all()
    assert df.rho.isna().all() and ((df.critical_freq_hz > 900.0) & (df.critical_freq_hz < 1400.0)).all()
    crit = df[df.spindle_rpm == 21000.0].critical_depth_mm.iloc[0]
    assert abs(crit - 2.2567) < 0.03 * 2.2567, crit


@pytest.mark.parametrize("text, field", [
    ("n_freq = 16", "n_freq"),                                    # below its range (64-65536)
    ("compare_eq12 = true", "compare_eq12"),                      # needs a robot structure
    ('structure = "matrix"\nk_xx = 1e6\nk_yy = 1e6\nk_xy = 2e6', "k_xx"),   # stiffness not positive definite
    ('structure = "kr600"', "structure"),                          # no such robot
])
def test_bad_inputs_name_the_field(write_study, text, field):
    from sweep.input import space, study
    from sweep.errors import InputError

    with pytest.raises(InputError, match=field):    # at load (bounds) or at expand (the model's check)
        space.expand(study.load_study(write_study(f'model = "lobes"\n[fixed]\n{text}\n')))


@pytest.mark.slow
def test_robot_posture_equals_its_matrices(tmp_path, write_study, x64_restored):
    """structure = kr500 (a tcp posture, feed at 30 deg from the workpiece x axis) against structure = matrix
    with that posture's K, M, C rotated into the cutting frame here (chatter model's posture_tcp, the branch
    nearest home, R^T X R), both in float64: same rho and the same critical depth to the bisection bracket.
    (In float32 the two paths round differently: rho 3e-5 apart, the size of float32 eigenvalue errors at
    these conditionings.)"""
    import jax.numpy as jnp
    from jax import enable_x64

    import sweep
    from sweep_models.chatter import TCP_NAMES, ik
    from sweep_models.chatter import evaluate as cev
    from sweep_models.chatter.frames import feed_rotation
    from sweep_models.chatter.linalg3 import rot
    from sweep_models.chatter.robot import resolve_robot
    from sweep_models.lobes import MODEL

    pose = dict(tcp_x_m=1.8, tcp_y_m=0.3, tcp_z_m=0.6, axis_x=0.0, axis_y=0.0, axis_z=-1.0,
                tool_angle_deg=180.0, spindle_tilt_deg=90.0, tool_offset_m=0.15, tool_length_m=0.25)
    feed = 30.0
    with enable_x64(True):
        p = {n: jnp.asarray(float(pose.get(n, MODEL.param(n).default))) for n in TCP_NAMES}
        robot = resolve_robot("kr500", "structure")
        br = cev.posture_tcp(robot, p, 8, not ik.home_x_is_radial(robot), "tilt")
        post, _, _ = cev.select_branch(br, -br.dist)
        assert int(post.status) == cev.OK
        R = feed_rotation(jnp.asarray(feed))
        mats = {pre: np.asarray(rot(R, X)) for pre, X in (("k", post.K), ("m", post.M), ("c", post.C))}
    cut = ("teeth = 3\nimmersion = 0.5\nk_tc = 767.0\nk_rc = 168.8\nn_intervals = 24\nn_scan = 16\n"
           "n_bisect = 10\ndepth_max_mm = 10.0\n")
    grid = "[grid]\nspindle_rpm = [1500.0, 4000.0]\ndepth_mm = [1.0, 3.0]\n"
    robot_text = ('model = "lobes"\nprecision = "float64"\n[fixed]\nstructure = "kr500"\nposture_mode = "tcp"\n' + cut
                  + "".join(f"{k} = {v!r}\n" for k, v in pose.items()) + f"feed_dir_deg = {feed}\n" + grid)
    idx = {"xx": (0, 0), "xy": (0, 1), "xz": (0, 2), "yy": (1, 1), "yz": (1, 2), "zz": (2, 2)}
    matrix_text = ('model = "lobes"\nprecision = "float64"\n[fixed]\nstructure = "matrix"\n' + cut + "".join(
        f"{pre}_{k} = {float(X[i, j])!r}\n" for pre, X in mats.items() for k, (i, j) in idx.items()) + grid)
    a = sweep.run(write_study(robot_text, "robot"), out=tmp_path / "a", progress=False, figures=False)
    b = sweep.run(write_study(matrix_text, "matrix"), out=tmp_path / "b", progress=False, figures=False)
    a, b = (x.sort_values(["spindle_rpm", "depth_mm"]).reset_index(drop=True) for x in (a, b))
    assert set(a.status) == {"ok"} and set(b.status) == {"ok"}
    assert np.allclose(a.rho, b.rho, rtol=1e-10, atol=0), (a.rho, b.rho)
    bracket = 10.0 / (16 * 2 ** 10)
    fin = np.isfinite(a.critical_depth_mm)
    assert (fin == np.isfinite(b.critical_depth_mm)).all()
    assert np.all(np.abs(a.critical_depth_mm[fin] - b.critical_depth_mm[fin]) <= 2 * bracket)
    assert np.allclose(a.f1_hz, b.f1_hz, rtol=1e-10)
