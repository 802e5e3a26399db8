"""Physics validation of the tether model on a CPU-small structure (4 main links, 3 one-link branches).

One compiled program (batch of 4) is shared by the tests; one more (batch of 1) checks that a configuration
gives the same row alone. Every expectation is computed without the model (force balance, pendulum theory).
"""
from __future__ import annotations

import math

import jax
import numpy as np
import pytest

from models.tether import MODEL
from models.tether.build import G, Geometry
from sweep.batch import batched_program, stack_traced, static_values

# dt 2 ms (CPU time) with the softer bridle closure: MuJoCo clamps the connect time constant to 2 dt = 4 ms, where
# the default solimp 0.999 is stable only to joint damping ~40 and TRAIL uses 60 (README, "Bridle closure")
STATIC = dict(n_links=4, branch_links=1, n_branches=3, dt_s=0.002, duration_s=20.0, record_dt_s=0.02,
              eq_timeconst_s=0.005, eq_dmax=0.99)
B = 4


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
    full = static_values(MODEL, STATIC)
    expected = pendulum_period(Geometry(**{k: full[k] for k in ("n_links", "branch_links", "n_branches")}))
    assert measured == pytest.approx(expected, rel=0.02), (measured, expected)


def test_trailing_angle_force_balance(physics):
    m = {k: v[1] for k, v in physics.metrics.items()}
    g = Geometry()
    pitch = math.radians(m["pitch_final_deg"])
    # the paper's antenna law (the default): front area 2 Ro h times |cos tilt| (the roll is ~0: tilt = pitch)
    a_front = 2 * g.antenna_r_out_m * g.antenna_height_m
    U = TRAIL["wind_speed"]
    drag = 0.5 * 1.225 * 0.4 * a_front * abs(math.cos(pitch)) * U**2
    weight = (g.antenna_mass_kg + g.tether_mass_per_m * (g.tether_length_m + 3 * g.branch_length_m)) * G
    expected = math.degrees(math.atan(drag / weight))
    # air along -x (a headwind for a drone facing +x): the antenna trails toward -x, the fin downstream
    assert m["top_angle_deg"] == pytest.approx(-expected, rel=0.02), (m["top_angle_deg"], expected)
    assert m["tension_top_n"] == pytest.approx(math.hypot(drag, weight), rel=0.02)
    assert m["pitch_std_final_deg"] < 0.05


def test_energy_decays_with_damping(physics):
    e = physics.traces["energy_j"][2]
    assert e[-1] < e[0] - 0.1            # 5 deg untrimmed hang: about 0.5 J above equilibrium
    assert np.max(np.diff(e)) < 2e-3     # never gains energy (float32 noise of ~140 J totals allowed)
    # and the undamped pendulum keeps most of its energy over the same time
    ep = physics.traces["energy_j"][0]
    assert (ep[0] - ep[-1]) < 0.5 * (e[0] - e[-1])


def test_symmetric_inputs_give_zero_roll_yaw(physics):
    m = {k: v[3] for k, v in physics.metrics.items()}
    assert abs(m["pitch_final_deg"]) > 1.0
    assert abs(m["roll_final_deg"]) < 0.1
    assert abs(m["yaw_final_deg"]) < 0.1
    assert abs(m["lateral_offset_m"]) < 0.005
    assert np.abs(physics.traces["roll_deg"][3]).max() < 0.2
    assert np.abs(physics.traces["yaw_deg"][3]).max() < 0.2
    # flying into the headwind, the antenna trails behind the drone
    assert m["trail_offset_m"] > 0.1
    assert np.abs(physics.traces["attach_speed_m_s"][3][-50:] - 5.0).max() < 0.05


def test_metrics_consistent_with_traces(physics):
    t = physics.traces["t_s"][3]
    p = physics.traces["pitch_deg"][3]
    pf = physics.metrics["pitch_final_deg"][3]
    assert pf == pytest.approx(p[t >= t[-1] - 5.0].mean(), abs=1e-3)
    ts = physics.metrics["settling_time_s"][3]
    if np.isfinite(ts):
        assert np.abs(p[t >= ts] - pf).max() <= 0.5 + 1e-5
        assert np.abs(p[t >= ts - 0.1] - pf).max() > 0.5 or ts == t[0]


def test_batch_neighbours_and_chunking(run4, prog):
    a, b, c, d = ENERGY, SYM, dict(damping=3.0, wind_speed=2.0), dict(damping=40.0, flight_speed=1.0)
    r1 = run4([a, b, c, d])
    r2 = run4([c, a, d, b])
    for k in ("pitch_final_deg", "roll_final_deg", "tension_top_n", "trail_offset_m"):
        np.testing.assert_allclose(r1.metrics[k][[0, 1, 2, 3]], r2.metrics[k][[1, 3, 0, 2]], rtol=1e-5, atol=1e-5)
    alone = host(prog(stack_traced(MODEL, [a])))
    for k in ("pitch_final_deg", "roll_final_deg", "tension_top_n", "settling_time_s"):
        np.testing.assert_allclose(alone.metrics[k][0], r1.metrics[k][0], rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(alone.traces["pitch_deg"][0], r1.traces["pitch_deg"][0], rtol=1e-4, atol=1e-3)


def test_rigid_bridle_matches_connect():
    """The constraint-free rigid bridle against the connect-closed one with straight one-link branches."""
    rows = [dict(init_pitch_deg=5.0), dict(init_pitch_deg=0.0, wind_speed=-5.0, flight_speed=5.0)]
    res = {}
    for bridle in ("connect", "rigid"):
        prog = batched_program(MODEL, {**STATIC, "n_links": 3, "duration_s": 10.0, "bridle": bridle})
        res[bridle] = host(prog(stack_traced(MODEL, rows)))
        assert (res[bridle].status == 0).all()
    c, r = res["connect"].metrics, res["rigid"].metrics
    np.testing.assert_allclose(r["pitch_final_deg"], c["pitch_final_deg"], atol=0.05)
    np.testing.assert_allclose(r["trail_offset_m"], c["trail_offset_m"], atol=0.005)
    np.testing.assert_allclose(r["tension_top_n"], c["tension_top_n"], rtol=2e-3)
    np.testing.assert_allclose(res["rigid"].traces["pitch_deg"], res["connect"].traces["pitch_deg"], atol=0.3)
    assert abs(r["pitch_final_deg"][1]) > 5.0
