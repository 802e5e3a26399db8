"""Kinematics, Jacobian, Cartesian stiffness and the batched IK."""
import math

import jax
import jax.numpy as jnp
import numpy as np

from sweep_models.chatter import ik, robot as rb
from sweep.compute.batch import evaluate_rows, metrics_frame
from sweep.registry import get_model

MODEL = get_model("chatter")

R = rb.KR500


def _random_q(n, seed):
    rng = np.random.default_rng(seed)
    lo = np.array([-90, -60, -20, -90, 15, -180.0])      # inside the KR500's joint limits
    hi = np.array([90, 15, 60, 90, 110, 180.0])
    return np.deg2rad(rng.uniform(lo, hi, (n, 6))).astype(np.float32)


def test_jacobian_matches_autodiff():
    q = jnp.asarray(_random_q(16, 0))
    jv = jax.jit(jax.vmap(lambda x: rb.jacobian(R, x, 0.2, 0.1, 1.2)[0]))(q)
    ad = jax.jit(jax.vmap(jax.jacfwd(lambda x: rb.fk(R, x, 0.2, 0.1, 1.2)[0])))(q)
    np.testing.assert_allclose(np.asarray(jv), np.asarray(ad), atol=8e-7)   # measured 2.4e-7


def test_stiffness_spd_and_equals_compliance_inverse():
    q = jnp.asarray(_random_q(64, 1))
    K, M, C, axis, tip, cond = jax.jit(jax.vmap(lambda x: rb.cartesian(R, x, 0.1)))(q)
    K, M, C = (np.asarray(x, np.float64) for x in (K, M, C))
    ok = np.asarray(cond) > 1e-4
    assert ok.sum() > 50
    for X in (K, M, C):
        np.testing.assert_allclose(X, X.transpose(0, 2, 1), rtol=1e-6, atol=1e-6 * np.abs(X).max())
        assert (np.linalg.eigvalsh(X[ok])[:, 0] > 0).all()
    Jv = np.asarray(jax.jit(jax.vmap(lambda x: rb.jacobian(R, x, 0.1)[0]))(q), np.float64)
    G = Jv @ np.diag(1 / np.array(R.k_theta)) @ Jv.transpose(0, 2, 1)
    np.testing.assert_allclose(K[ok] @ G[ok], np.broadcast_to(np.eye(3), G[ok].shape), atol=3e-5)  # measured 8.4e-6


def test_ik_round_trip_and_unreachable():
    """Targets made by FK of random postures come back through the model's IK (same compiled program as
    the other tcp tests) to the same tip pose."""
    tool = (0.25, 0.15, math.pi / 2)
    q = _random_q(48, 2)
    fk = jax.jit(jax.vmap(lambda x: rb.fk(R, x, *tool)))
    tip, Rt = fk(jnp.asarray(q))
    axis = Rt[:, :, 2]
    Rt0 = jax.vmap(lambda t, a: ik.target_rotation(t, a, 0.0, False))(tip, axis)
    ang = np.degrees(np.asarray(jnp.arctan2(jnp.sum(Rt[:, :, 0] * Rt0[:, :, 1], 1),
                                            jnp.sum(Rt[:, :, 0] * Rt0[:, :, 0], 1))))
    tip, axis = np.asarray(tip), np.asarray(axis)
    rows = [dict(tcp_x_m=t[0], tcp_y_m=t[1], tcp_z_m=t[2], axis_x=a[0], axis_y=a[1], axis_z=a[2],
                 tool_angle_deg=g, spindle_tilt_deg=90.0, tool_offset_m=0.15, tool_length_m=0.25)
            for t, a, g in zip(tip, axis, ang)] + [dict(tcp_x_m=6.0, spindle_tilt_deg=90.0, tool_offset_m=0.15,
                                                        tool_length_m=0.25)]
    res = metrics_frame(evaluate_rows(MODEL, rows, posture_mode="tcp"))
    assert res.status.iloc[-1] == 1 and not res.reachable.iloc[-1]
    res = res.iloc[:-1]
    good = res.reachable.to_numpy()
    assert good.mean() > 0.8
    qs = np.radians(res[[f"q{i}_sol_deg" for i in range(1, 7)]].to_numpy()[good]).astype(np.float32)
    tip2, Rt2 = fk(jnp.asarray(qs))
    np.testing.assert_allclose(np.asarray(tip2), tip[good], atol=2e-4)
    np.testing.assert_allclose(np.asarray(Rt2), np.asarray(Rt)[good], atol=3e-3)


def test_tcp_mode_through_the_model():
    xs, ys = np.linspace(1.2, 3.6, 5), np.linspace(-0.6, 0.6, 3)
    tool = dict(spindle_tilt_deg=90.0, tool_offset_m=0.15, tool_length_m=0.25)
    rows = [dict(tcp_x_m=x, tcp_y_m=y, tcp_z_m=0.6, tool_angle_deg=a, **tool)
            for x in xs for y in ys for a in (90, 135)]
    res = metrics_frame(evaluate_rows(MODEL, rows, posture_mode="tcp"))
    reach = res.reachable.to_numpy()
    assert reach.any() and not reach.all()          # 3.6 m is out of reach
    assert set(res.status[~reach]) <= {1, 6} and res.margin_x[~reach].isna().all()
    assert not res.stable_eq12[~reach].any()
    ok = res.status == 0
    got = res.loc[ok, ["tip_x_m", "tip_y_m"]].to_numpy()
    want = np.array([[r["tcp_x_m"], r["tcp_y_m"]] for r, o in zip(rows, ok) if o])
    np.testing.assert_allclose(got, want, atol=2e-4)
    K = np.stack([res.loc[ok, ["kc_xx", "kc_xy", "kc_xz"]].to_numpy(), res.loc[ok, ["kc_xy", "kc_yy", "kc_yz"]].to_numpy(),
                  res.loc[ok, ["kc_xz", "kc_yz", "kc_zz"]].to_numpy()], 1)
    assert (np.linalg.eigvalsh(K)[:, 0] > 0).all()
    # the redundant rotation changes the stiffness seen by the cut
    assert np.abs(res.kc_xx[0] - res.kc_xx[1]) > 1e4 and res.status[0] == 0 and res.status[1] == 0


def test_singular_posture_is_flagged():
    """Tool point at the wrist centre (tool_offset_m = d6) and the elbow stretched: the wrist joints no
    longer move the point and the arm's translational Jacobian loses the direction along the arm."""
    stretched = -90 - math.degrees(math.atan2(0.055, 1.025))
    rows = [dict(q2_deg=10.0, q3_deg=stretched, q5_deg=30.0, tool_offset_m=-0.377),
            dict(q2_deg=10.0, q3_deg=stretched + 15, q5_deg=30.0, tool_offset_m=-0.377)]
    res = metrics_frame(evaluate_rows(MODEL, rows))
    assert list(res.status) == [2, 0]
    assert res.margin_x.isna().iloc[0] and np.isfinite(res.margin_x.iloc[1])
    assert bool(res.reachable.iloc[0]) and not bool(res.stable_eig.iloc[0])


def test_user_robot_toml_equals_builtin(tmp_path):
    path = tmp_path / "kr500.toml"
    path.write_text(f"""[robot]
d = {list(R.d)}
a = {list(R.a)}
alpha_deg = {[math.degrees(x) for x in R.alpha]}
offset_deg = {[math.degrees(x) for x in R.offset]}
k_theta = {list(R.k_theta)}
c_theta = {list(R.c_theta)}
mass = {list(R.mass)}
home_deg = {list(R.home_deg)}
com_m = {[list(c) for c in R.com_m]}
inertia_kgm2 = {[list(c) for c in R.inertia_kgm2]}
q_min_deg = {list(R.q_min_deg)}
q_max_deg = {list(R.q_max_deg)}
axis_offset_deg = {list(R.axis_offset_deg)}
""")
    rows = [dict(q1_deg=float(a), depth_mm=3.0) for a in (0, 30, 60)]
    a = metrics_frame(evaluate_rows(MODEL, rows))
    b = metrics_frame(evaluate_rows(MODEL, rows, robot=str(path)))
    cols = ["margin_x", "margin_y", "margin_z", "kc_xx", "max_real_eig"]
    np.testing.assert_allclose(a[cols].to_numpy(), b[cols].to_numpy(), rtol=1e-5)
    limited = metrics_frame(evaluate_rows(MODEL, [dict(q2_deg=111.0)], robot=str(path)))
    assert list(limited.status) == [6]   # the limits came along


def test_inertia_mass_matrix_matches_autodiff_kinetic_energy():
    """M_q from COM and inertia tensors equals the Hessian in qdot of the kinetic energy
    sum_i 0.5 m_i |v_ci|^2 + 0.5 w_i^T R_i I_i R_i^T w_i, with v_ci, w_i from autodiff of the link poses."""
    q = jnp.asarray(_random_q(4, 9))

    def kinetic(qd, q):
        def poses(x):
            o, _, rots = rb.link_poses(R, x)
            com = jnp.stack([o[k + 1] + rots[k] @ jnp.asarray(R.com_m[k]) for k in range(6)])
            return com, rots
        (com, rots), (vcom, drots) = jax.jvp(poses, (q,), (qd,))
        T = 0.0
        for k in range(6):
            W = drots[k] @ rots[k].T                      # skew(w) in the base frame
            w = jnp.stack([W[2, 1], W[0, 2], W[1, 0]])
            I = rots[k] @ jnp.asarray(rb._inertia_matrix(R.inertia_kgm2[k])) @ rots[k].T
            T = T + 0.5 * R.mass[k] * vcom[k] @ vcom[k] + 0.5 * w @ I @ w
        return T

    for qi in q:
        H = jax.hessian(kinetic)(jnp.zeros(6), qi)
        o, ax, rots = rb.link_poses(R, qi)
        Mq = rb.joint_mass_matrix(R, o, ax, rots)
        # measured: every entry within 0.47 % of rtol=2e-4, atol=2e-3 (largest difference 2.4e-4); now 3.2x
        np.testing.assert_allclose(np.asarray(Mq), np.asarray(H), rtol=3e-6, atol=3e-5)
