"""Physics validation of the tether model on a CPU-small structure (4 main links, 3 one-link branches).

One compiled program (batch of 4) is shared by the tests; one more (batch of 1) checks that a configuration
gives the same row alone. Every expectation is computed without the model (force balance, pendulum theory).
"""
from __future__ import annotations

import math

import jax
import numpy as np
import pytest

from sweep_models.tether import MODEL, geometry
from sweep_models.tether.build import G, Geometry
from sweep.compute.batch import batched_program, stack_traced, static_values

# dt 2 ms (CPU time) with the softer bridle closure: MuJoCo clamps the connect time constant to 2 dt = 4 ms, where
# the default solimp 0.999 is stable only to joint damping ~40 and TRAIL uses 60 (README, "Bridle closure")
STATIC = dict(n_links=4, branch_links=1, n_branches=3, dt_s=0.002, duration_s=20.0, record_dt_s=0.02,
              eq_timeconst_s=0.005, eq_dmax=0.99)
B = 4


def static():
    return static_values(MODEL, STATIC)


def host(out):
    return jax.tree_util.tree_map(np.asarray, out)


@pytest.fixture(scope="module")
def prog():
    return batched_program(MODEL, STATIC)


@pytest.fixture(scope="module")
def run4(prog):
    def run(rows):
        assert len(rows) == B
        return host(prog(stack_traced(MODEL, rows)))
    return run


# ---- the four physics runs share one batch ---------------------------------------------------------------
PEND = dict(damping=0.05, stiffness=0.0, pid_ki=0.0, init_pitch_deg=2.0)
TRAIL = dict(damping=60.0, wind_speed=-6.0, init_pitch_deg=0.0, tether_drag_scale=0.0, cd_antenna=0.4)
ENERGY = dict(damping=20.0, pid_ki=0.0, init_pitch_deg=5.0)
SYM = dict(damping=20.0, flight_speed=5.0, wind_speed=-5.0, init_pitch_deg=0.0)


@pytest.fixture(scope="module")
def physics(run4):
    return run4([PEND, TRAIL, ENERGY, SYM])


def test_all_finite_ok(physics):
    assert (physics.status == 0).all()
    for k, v in physics.traces.items():
        assert np.isfinite(v).all(), k


def _bridle_body(g: Geometry):
    """Mass, COM depth below the split point and inertia about the COM (y axis) of the rigid bridle + antenna."""
    parts = []  # (mass, x, z, Iyy about own centre)
    ia = g.antenna_inertia()
    zc = -(g.branch_drop_m + g.antenna_height_m / 2)
    parts.append((g.antenna_mass_kg, 0.0, zc, ia[0]))
    mb = g.tether_mass_per_m * g.branch_length_m
    for d in g.branch_dirs():
        c = d * g.branch_length_m / 2
        # thin rod along d: Iyy = m L^2/12 * (1 - d_y^2)
        parts.append((mb, c[0], c[2], mb * g.branch_length_m**2 / 12 * (1 - d[1] ** 2)))
    M = sum(p[0] for p in parts)
    x = sum(p[0] * p[1] for p in parts) / M
    z = sum(p[0] * p[2] for p in parts) / M
    Ic = sum(p[3] + p[0] * ((p[1] - x) ** 2 + (p[2] - z) ** 2) for p in parts)
    return M, -z, Ic


def pendulum_period(g: Geometry) -> float:
    """Fundamental period of the linearised double pendulum: main tether as a uniform rod (length L, mass mt)
    pivoting at the attachment, the rigid bridle + antenna hung at its lower end."""
    L = g.tether_length_m
    mt = g.tether_mass_per_m * L
    M, c, Ic = _bridle_body(g)
    Mm = np.array([[mt * L**2 / 3 + M * L**2, M * L * c], [M * L * c, M * c**2 + Ic]])
    K = np.array([[(mt * L / 2 + M * L) * G, 0.0], [0.0, M * G * c]])
    w2 = np.linalg.eigvals(np.linalg.solve(Mm, K)).real
    return 2 * math.pi / math.sqrt(w2.min())


def test_small_oscillation_period(physics):
    t = physics.traces["t_s"][0]
    x = physics.traces["offset_x_m"][0]
    x = x - x.mean()
    up = np.where((x[:-1] < 0) & (x[1:] >= 0))[0]
    tc = t[up] - x[up] * (t[up + 1] - t[up]) / (x[up + 1] - x[up])   # linear interpolation of the crossings
    assert len(tc) >= 3
    measured = np.mean(np.diff(tc))
    expected = pendulum_period(geometry(static()))
    # measured: 4.8910 s against 4.8931 s (-4.3e-4: 4 links for the rod, dt 2 ms); bound 4.7x
    assert measured == pytest.approx(expected, rel=2e-3), (measured, expected)


def test_trailing_angle_force_balance(physics):
    m = {k: v[1] for k, v in physics.metrics.items()}
    g = geometry(static())
    pitch = math.radians(m["pitch_final_deg"])
    # the paper's antenna law (the default): front area 2 Ro h times |cos tilt| (the roll is ~0: tilt = pitch)
    a_front = 2 * g.antenna_r_out_m * g.antenna_height_m
    U = TRAIL["wind_speed"]
    drag = 0.5 * 1.225 * 0.4 * a_front * abs(math.cos(pitch)) * U**2
    weight = (g.antenna_mass_kg + g.tether_mass_per_m * (g.tether_length_m + g.n_branches * g.branch_length_m)) * G
    expected = math.degrees(math.atan(drag / weight))
    # air along -x (a headwind for a drone facing +x): the antenna trails toward -x, the fin downstream.
    # measured: top angle -4.9217 deg against -4.9532 (rel -6.4e-3), tension 24.41998 N against 24.41999 (rel -6e-7),
    # pitch std 0.0140 deg; bounds 3.1x, 5x, 3.6x
    assert m["top_angle_deg"] == pytest.approx(-expected, rel=0.02), (m["top_angle_deg"], expected)
    assert m["tension_top_n"] == pytest.approx(math.hypot(drag, weight), rel=3e-6)
    assert m["pitch_std_final_deg"] < 0.05


def test_energy_decays_with_damping(physics):
    e = physics.traces["energy_j"][2]
    assert e[-1] < e[0] - 0.1            # 5 deg untrimmed hang: measured 0.525 J lost
    # never gains energy: measured largest step +3.1e-5 J, 2 float32 ulps of the -140 J total; bound 3.3x
    assert np.max(np.diff(e)) < 1e-4
    # and the undamped pendulum keeps most of its energy over the same time
    ep = physics.traces["energy_j"][0]
    assert (ep[0] - ep[-1]) < 0.5 * (e[0] - e[-1])


def test_symmetric_inputs_give_zero_roll_yaw(physics):
    m = {k: v[3] for k, v in physics.metrics.items()}
    # measured: pitch 12.52 deg; final roll 0.0105, yaw 0.0024 deg, lateral offset 1.3e-5 m; largest |roll|
    # 0.039, |yaw| 0.053 deg (the soft bridle closure's bias and float32); bounds 2.9-4.8x
    assert abs(m["pitch_final_deg"]) > 1.0
    assert abs(m["roll_final_deg"]) < 0.03
    assert abs(m["yaw_final_deg"]) < 0.01
    assert abs(m["lateral_offset_m"]) < 5e-5
    assert np.abs(physics.traces["roll_deg"][3]).max() < 0.15
    assert np.abs(physics.traces["yaw_deg"][3]).max() < 0.2
    # flying into the headwind, the antenna trails behind the drone (measured 1.39 m); the PID holds the
    # reference speed over the last second to 1.7e-4 m/s (bound 3x)
    assert m["trail_offset_m"] > 0.1
    assert np.abs(physics.traces["attach_speed_m_s"][3][-50:] - 5.0).max() < 5e-4


def test_metrics_consistent_with_traces(physics):
    t = physics.traces["t_s"][3]
    p = physics.traces["pitch_deg"][3]
    pf = physics.metrics["pitch_final_deg"][3]
    # the final mean against numpy's over the same window: measured equal; bound a few float32 ulps of 12.5 deg
    assert pf == pytest.approx(p[t >= t[-1] - 5.0].mean(), abs=1e-5)
    ts = physics.metrics["settling_time_s"][3]
    # the damped step into the headwind settles (measured 13.66 s, the first sample at 0.02 s): within the 0.5 deg
    # band from ts on, outside it in the 0.1 s before
    assert t[0] < ts < t[-1]
    assert np.abs(p[t >= ts] - pf).max() <= 0.5 + 1e-5
    assert np.abs(p[t >= ts - 0.1] - pf).max() > 0.5


def test_batch_neighbours_and_chunking(run4, prog):
    a, b, c, d = ENERGY, SYM, dict(damping=3.0, wind_speed=2.0), dict(damping=40.0, flight_speed=1.0)
    r1 = run4([a, b, c, d])
    r2 = run4([c, a, d, b])
    # the same program on a permuted batch: measured bit-identical rows
    for k in ("pitch_final_deg", "roll_final_deg", "tension_top_n", "trail_offset_m"):
        np.testing.assert_array_equal(r1.metrics[k][[0, 1, 2, 3]], r2.metrics[k][[1, 3, 0, 2]])
    # alone (another compiled batch size, other float32 rounding): measured differences 1.9e-7 deg (pitch),
    # 5.5e-7 deg (roll), 5.7e-6 N of 24.3 N (tension), settling time equal, 2.8e-5 deg along the pitch trace;
    # bounds 3.5-5x
    alone = host(prog(stack_traced(MODEL, [a])))
    for k, atol in (("pitch_final_deg", 2e-6), ("roll_final_deg", 2e-6), ("tension_top_n", 2.5e-5),
                    ("settling_time_s", 0.0)):
        np.testing.assert_allclose(alone.metrics[k][0], r1.metrics[k][0], rtol=0.0, atol=atol, err_msg=k)
    np.testing.assert_allclose(alone.traces["pitch_deg"][0], r1.traces["pitch_deg"][0], rtol=0.0, atol=1e-4)


def test_rigid_bridle_matches_connect():
    """The constraint-free rigid bridle against the connect-closed one with straight one-link branches."""
    rows = [dict(init_pitch_deg=5.0), dict(init_pitch_deg=0.0, wind_speed=-5.0, flight_speed=5.0)]
    res = {}
    for bridle in ("connect", "rigid"):
        prog = batched_program(MODEL, {**STATIC, "n_links": 3, "duration_s": 10.0, "bridle": bridle})
        res[bridle] = host(prog(stack_traced(MODEL, rows)))
        assert (res[bridle].status == 0).all()
    c, r = res["connect"].metrics, res["rigid"].metrics
    # measured differences: final pitch 0.0053 / 0.024 deg, trail offset 2.8e-7 / 1.6e-4 m, tension 3e-7 / 6.4e-6
    # relative, pitch trace 0.013 / 0.142 deg (release / flight into the headwind); bounds 2.1-3.1x
    np.testing.assert_allclose(r["pitch_final_deg"], c["pitch_final_deg"], atol=0.05)
    np.testing.assert_allclose(r["trail_offset_m"], c["trail_offset_m"], atol=5e-4)
    np.testing.assert_allclose(r["tension_top_n"], c["tension_top_n"], rtol=2e-5)
    np.testing.assert_allclose(res["rigid"].traces["pitch_deg"], res["connect"].traces["pitch_deg"], atol=0.3)
    assert abs(r["pitch_final_deg"][1]) > 5.0
