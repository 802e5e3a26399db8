"""The swing-damping feedback law (models/tether/feedback.py): zero gains reproduce the open-loop rollout bit
for bit (a delay line and a low-pass in the loop included), a positive angle gain damps the swing, the
sensor's rate is the derivative of its angle under MuJoCo's own integration, the delay line and the low-pass
against their formulas, and the parameters' checks before compute. Two forward programs of a 3-link tether
over 6 s (no gradient: the gradient on the gains is tests/test_tune_feedback.py's)."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from sweep.compute.batch import static_values
from sweep.model import ParamError
from sweep_models.tether import MODEL, feedback, geometry
from sweep_models.tether.build import build

STATIC = dict(n_links=3, branch_links=1, n_branches=3, dt_s=0.002, duration_s=6.0, record_dt_s=0.02,
              eq_timeconst_s=0.005, eq_dmax=0.99, solver_iterations=1, ls_iterations=1)
# a hover released from a tilt in a light headwind: the swing of the whole hang about the drone
HOVER = dict(flight_speed=0.0, wind_speed=-3.0, init_pitch_deg=8.0, damping=5.0)


def traced(**over):
    p = {q.name: jnp.asarray(q.default, jnp.float32) for q in MODEL.params if not q.static}
    p.update({k: jnp.asarray(v, jnp.float32) for k, v in over.items()})
    return p


def program(**static):
    prog = MODEL.build(static_values(MODEL, {**STATIC, **static}))
    return jax.jit(lambda p: prog.evaluate(p, None))


@pytest.fixture(scope="module")
def open_loop():
    return program()


@pytest.fixture(scope="module")
def closed_loop():
    return program(swing_feedback=True, sensor_delay_steps=8)


def host(out):
    return jax.tree_util.tree_map(np.asarray, out)


def test_zero_gains_reproduce_the_open_loop_rollout_bit_for_bit(open_loop, closed_loop):
    """With the law on, a delay line of 8 steps, a delay of 3.4 steps and a low-pass in the loop, zero gains
    give every trace and metric of the rollout without the law exactly (a speed profile and a gust in it)."""
    common = dict(HOVER, flight_speed=3.0, speed_profile=[-3.0, -2.0, -1.0], profile_duration_s=1.5,
                  gust_amplitude_m_per_s=-1.0, gust_onset_s=0.5)
    a = host(open_loop(traced(**common)))
    b = host(closed_loop(traced(**common, sensor_delay_s=0.0068, sensor_lowpass_s=0.03, swing_washout_s=2.0)))
    assert (a.status == 0) and (b.status == 0)
    for k in a.traces:
        np.testing.assert_array_equal(b.traces[k], a.traces[k], err_msg=k)
    for k in a.metrics:
        np.testing.assert_array_equal(b.metrics[k], a.metrics[k], err_msg=k)
    assert np.ptp(a.traces["top_angle_deg"]) > 1.0          # the hang swings: the comparison is not vacuous


def test_a_positive_angle_gain_damps_the_swing(closed_loop):
    """A pivot flown at v = k theta accelerates at k theta': theta'' + (k / L) theta' + (g / L) theta = 0 for a
    pendulum of length L, damping for k > 0. The hang's swing from 3 s on (about 0.65 of the free period),
    RMS about its mean, falls to under a fifth with k = 8.6 m/s/rad (zeta ~ 0.5 at L = 5.85 m; measured 0.10
    of the free swing's) and more than doubles with k < 0; the reference stays within the saturation."""
    def swing(k):
        out = host(closed_loop(traced(**HOVER, swing_k_angle_m_per_s_per_rad=k, swing_washout_s=20.0)))
        a = out.traces["top_angle_deg"][out.traces["t_s"] >= 3.0]
        return np.sqrt(np.mean((a - a.mean()) ** 2)), out.traces["flight_ref_m_s"]

    free, ref0 = swing(0.0)
    damped, ref = swing(8.6)
    undamped, _ = swing(-8.6)
    assert damped < 0.2 * free and undamped > 2.0 * free
    assert np.all(ref0 == 0.0) and 0.05 < np.max(np.abs(ref)) <= 2.0


def test_the_sensor_rate_is_the_derivative_of_its_angle():
    """measure() at a tilted, spinning top link against its angle after MuJoCo's own integration of the ball
    joint (mj_integratePos: the convention of the ball's qvel), both planes (attach_axes = "xyz")."""
    b = build(geometry(static_values(MODEL, {**STATIC, "attach_axes": "xyz"})))
    m, rng = b.mj, np.random.default_rng(3)
    q_adr, v_adr = b.top_ball_qpos, int(b.ball_dofs[0])
    for _ in range(3):
        qpos, qvel = m.qpos0.copy(), np.zeros(m.nv)
        quat = np.array([1.0, *rng.normal(scale=0.2, size=3)])
        qpos[q_adr:q_adr + 4] = quat / np.linalg.norm(quat)
        qvel[v_adr:v_adr + 3] = rng.normal(size=3)
        h = 1e-3

        def at(dt):
            q = qpos.copy()
            mujoco.mj_integratePos(m, q, qvel, dt)
            return np.asarray(feedback.measure(jnp.asarray(q[q_adr:q_adr + 4]), jnp.asarray(qvel[v_adr:v_adr + 3]), 2))

        y = at(0.0)
        np.testing.assert_allclose(y[:, 1], (at(h)[:, 0] - at(-h)[:, 0]) / (2 * h), rtol=1e-3, atol=0.02)
        # the angle is the trace top_angle_deg's: atan2 of the link axis R (0, 0, -1)
        data = mujoco.MjData(m)
        data.qpos[:] = qpos
        mujoco.mj_kinematics(m, data)
        axis = data.xmat[b.link_body[0]].reshape(3, 3) @ np.array([0.0, 0.0, -1.0])
        assert y[0, 0] == pytest.approx(np.degrees(np.arctan2(axis[0], -axis[2])), abs=1e-4)
        assert y[1, 0] == pytest.approx(np.degrees(np.arctan2(axis[1], -axis[2])), abs=1e-4)


def law_params(**over):
    p = dict(swing_k_angle_m_per_s_per_rad=0.0, swing_k_rate_m_per_rad=0.0, swing_washout_s=1e4,
             swing_ref_max_m_per_s=2.0, sensor_delay_s=0.0, sensor_lowpass_s=0.0)
    p.update(over)
    return {k: jnp.asarray(v, jnp.float64 if jax.config.jax_enable_x64 else jnp.float32) for k, v in p.items()}


def run_law(p, signal, dt, delay_steps):
    s = feedback.initial(jnp.asarray(signal[0]), delay_steps)
    out = []
    for k in range(1, len(signal)):
        s = feedback.update(p, s, jnp.asarray(signal[k]), k, dt, delay_steps)
        out.append(np.asarray(s.filtered))
    return np.array(out)


def test_the_delay_line_delays_a_ramp_by_the_delay_between_samples():
    dt, n = 0.002, 40
    t = np.arange(n) * dt
    signal = np.stack([np.stack([np.stack([1.0 + 50.0 * ti, -2.0])]) for ti in t])    # [n, 1 axis, 2]
    for delay in (0.0, 0.004, 0.0071, 0.012):
        got = run_law(law_params(sensor_delay_s=delay), signal, dt, 6)[:, 0, 0]
        expect = 1.0 + 50.0 * np.maximum(t[1:] - delay, 0.0)          # the line starts full of the first sample
        np.testing.assert_allclose(got, expect, rtol=1e-5, atol=1e-4)


def test_the_low_pass_and_the_law_against_their_formulas():
    """Backward-Euler first order: y_k = y_{k-1} + dt / (tau + dt) (u - y_{k-1}); the correction is
    c_max tanh((k_angle (angle - washed) + k_rate rate) / c_max)."""
    dt, tau, n = 0.002, 0.02, 30
    signal = np.zeros((n, 1, 2))
    signal[1:, 0, 0], signal[1:, 0, 1] = 4.0, 10.0
    got = run_law(law_params(sensor_lowpass_s=tau), signal, dt, 0)
    a, y, expect = dt / (tau + dt), 0.0, []
    for _ in range(n - 1):
        y = y + a * (4.0 - y)
        expect.append(y)
    np.testing.assert_allclose(got[:, 0, 0], expect, rtol=1e-5)
    p = law_params(swing_k_angle_m_per_s_per_rad=0.3, swing_k_rate_m_per_rad=0.2, swing_ref_max_m_per_s=1.5)
    c = float(feedback.law(p, jnp.asarray([[5.0, -1.0]]), jnp.asarray([1.0]))[0])
    assert c == pytest.approx(1.5 * np.tanh((0.3 * 4.0 + 0.2 * -1.0) / np.degrees(1.0) / 1.5), rel=1e-6)


@pytest.mark.parametrize("row, field, message", [
    (dict(swing_feedback=True, sensor_delay_s=0.01), "sensor_delay_s", r"\[0, 0\] s"),
    (dict(swing_feedback=True, sensor_delay_steps=4, sensor_delay_s=0.01), "sensor_delay_s", r"\[0, 0.008\] s"),
    (dict(swing_k_angle_m_per_s_per_rad=0.1), "swing_k_angle_m_per_s_per_rad", "only with swing_feedback = true"),
    (dict(sensor_lowpass_s=0.05), "sensor_lowpass_s", "only with swing_feedback = true"),
])
def test_relations_of_the_feedback_parameters_are_checked(row, field, message):
    import pandas as pd

    table = pd.DataFrame([{**STATIC, **row}])
    with pytest.raises(ParamError, match=message) as e:
        MODEL.check(table)
    assert e.value.field_name == field


@pytest.mark.parametrize("name, value, interval", [
    ("swing_k_angle_m_per_s_per_rad", 101.0, "[-100.0, 100.0]"),
    ("swing_k_rate_m_per_rad", -200.0, "[-100.0, 100.0]"),
    ("swing_washout_s", 0.0, "(0.0, 10000.0]"),
    ("swing_ref_max_m_per_s", 0.0, "(0.0, 100.0]"),
    ("sensor_delay_s", -0.001, "[0.0, 10.0]"),
    ("sensor_lowpass_s", 11.0, "[0.0, 10.0]"),
    ("sensor_delay_steps", 1001, "[0, 1000]"),
])
def test_each_feedback_parameter_has_its_range(name, value, interval):
    with pytest.raises(ParamError) as e:
        MODEL.param(name).coerce(value)
    assert e.value.field_name == name and interval in str(e.value)
