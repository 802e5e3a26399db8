"""The tether's speed profile (profile.py) and the shaper baselines (shaping.py): numpy and jax.numpy only,
no MJX compile in this file."""
import math

import jax.numpy as jnp
import numpy as np
import pytest

from sweep.model import ParamError
from sweep_models.tether import MODEL, profile, shaping
from sweep_models.tether.rollout import inputs


def params(**over):
    p = {q.name: jnp.asarray(q.default, jnp.float32) for q in MODEL.params if not q.static}
    p.update({k: jnp.asarray(v, jnp.float32) for k, v in over.items()})
    return p


def old_inputs(t, p):
    """The reference and wind of the rollout before the speed profile existed (the schedule alone)."""
    s = p["schedule"]
    k = jnp.sum(t >= s[:, 0]) - 1
    row = s[jnp.maximum(k, 0)]
    on = k >= 0
    return p["flight_speed"] + jnp.where(on, row[1], 0.0), p["wind_speed"] + jnp.where(on, row[2], 0.0)


def test_a_profile_of_zeros_is_the_step_exactly():
    p = params(flight_speed=5.0, wind_speed=-5.0, schedule=[[0.0, 0.0, 0.0], [3.0, 1.5, -2.0]],
               speed_profile=[0.0] * 8, profile_duration_s=4.0)
    import jax

    t = jnp.asarray(np.arange(0, 6000) * 0.001, jnp.float32)
    new = jax.vmap(lambda x: inputs(x, p))(t)
    old = jax.vmap(lambda x: old_inputs(x, p))(t)
    np.testing.assert_array_equal(np.asarray(new[0]), np.asarray(old[0]))
    np.testing.assert_array_equal(np.asarray(new[1]), np.asarray(old[1]))


def test_the_profile_goes_through_its_knots_and_ends_at_flight_speed():
    knots = np.array([-5.0, -3.0, -4.0, -1.0, 0.5])
    T = 2.5
    h = T / len(knots)
    for i, k in enumerate(knots):
        assert profile.offset(i * h, knots, T) == pytest.approx(k, abs=1e-12)
    for t in (T, T + 1e-9, T + 3.0, -1.0):
        assert profile.offset(t, knots, T) == 0.0
    p = params(flight_speed=5.0, speed_profile=knots, profile_duration_s=T)
    assert float(inputs(jnp.float32(0.0), p)[0]) == 0.0          # starts at rest
    assert float(inputs(jnp.float32(T), p)[0]) == 5.0            # flight_speed from T on


def test_the_profile_is_c1_and_linear_in_the_knots():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=6), rng.normal(size=6)
    T, eps = 3.0, 1e-7
    t = np.linspace(0.0, T + 0.5, 401)
    np.testing.assert_allclose(profile.offset(t, 2 * a - 3 * b, T),
                               2 * profile.offset(t, a, T) - 3 * profile.offset(t, b, T), atol=1e-12)
    for j in range(1, 7):          # the slope is continuous at every inner knot and at T (zero slope there)
        tk = j * T / 6
        left = (profile.offset(tk - eps, a, T) - profile.offset(tk - 2 * eps, a, T)) / eps
        right = (profile.offset(tk + 2 * eps, a, T) - profile.offset(tk + eps, a, T)) / eps
        assert left == pytest.approx(right, abs=1e-4), tk


def test_a_sampled_ramp_is_the_ramp_before_the_last_segment():
    v, T, k = 5.0, 4.0, 8
    knots = profile.knots_of(lambda t: -v * (1 - t / T), k, T)
    t = np.linspace(0.0, T * (k - 1) / k, 50)
    np.testing.assert_allclose(profile.offset(t, knots, T), -v * (1 - t / T), atol=1e-12)


def test_profile_parameter_checks():
    with pytest.raises(ParamError) as e:
        MODEL.param("speed_profile").coerce([0.0, -150.0])
    assert e.value.field_name == "speed_profile[1]"
    with pytest.raises(ParamError):
        MODEL.param("profile_duration_s").coerce(0.0)


def damped(t, period, zeta, amp=3.0, offset=1.0):
    wd = 2 * math.pi / period
    wn = wd / math.sqrt(1 - zeta**2)
    return offset + amp * np.exp(-zeta * wn * t) * np.cos(wd * t)


@pytest.mark.parametrize("period, zeta", [(4.0, 0.05), (2.5, 0.15), (5.0, 0.03)])
def test_free_swing_measures_period_and_damping(period, zeta):
    t = np.arange(0, 60.0, 0.02)
    s = shaping.free_swing(t, damped(t, period, zeta))
    assert s.period_s == pytest.approx(period, rel=2e-3)
    assert s.zeta == pytest.approx(zeta, abs=3e-3)


def test_free_swing_without_oscillation_is_an_error():
    t = np.arange(0, 5.0, 0.02)
    with pytest.raises(ValueError, match="zero crossings"):
        shaping.free_swing(t, np.exp(-t))


def residual_vibration(times, amps, period, zeta):
    """Residual amplitude of a damped oscillator after the impulse train (relative to one unit impulse)."""
    wd = 2 * math.pi / period
    wn = wd / math.sqrt(1 - zeta**2)
    tn = times[-1]
    c = np.sum(amps * np.exp(zeta * wn * (times - tn)) * np.cos(wd * times))
    s = np.sum(amps * np.exp(zeta * wn * (times - tn)) * np.sin(wd * times))
    return math.hypot(c, s)


@pytest.mark.parametrize("kind", ["zv", "zvd"])
def test_shapers_cancel_the_measured_mode_and_keep_the_final_speed(kind):
    swing = shaping.Swing(4.2, 0.08, 10)
    times, amps = shaping.shaper(kind, swing)
    assert amps.sum() == pytest.approx(1.0)
    assert residual_vibration(times, amps, 4.2, 0.08) < 1e-12
    assert residual_vibration(times, amps, 4.2 * 1.1, 0.08) > 1e-3     # a mistuned mode is not cancelled
    rows = shaping.staircase(5.0, times, amps)
    assert len(rows) == shaping.SCHEDULE_ROWS and rows[-1][1] == 0.0
    assert rows[0][1] == pytest.approx(-5.0 * (1 - amps[0]))
    if kind == "zvd":   # ZVD is robust: its residual grows with the square of the mistuning, ZV's linearly
        zv_t, zv_a = shaping.shaper("zv", swing)
        assert residual_vibration(times, amps, 4.6, 0.08) < residual_vibration(zv_t, zv_a, 4.6, 0.08) / 2


def test_a_gust_of_zero_amplitude_is_no_gust_exactly():
    """Amplitude 0 (whatever the onset and length) gives the reference and wind of the rollout without the gust
    term, bit for bit: inputs() is where the gust enters the rollout, so its traces are the same too."""
    import jax

    p = params(flight_speed=5.0, wind_speed=-5.0, schedule=[[0.0, 0.0, 0.0], [3.0, 1.5, -2.0]],
               gust_amplitude_m_per_s=0.0, gust_onset_s=1.0, gust_duration_s=2.5)
    t = jnp.asarray(np.arange(0, 6000) * 0.001, jnp.float32)
    new = jax.vmap(lambda x: inputs(x, p))(t)
    old = jax.vmap(lambda x: old_inputs(x, p))(t)
    np.testing.assert_array_equal(np.asarray(new[0]), np.asarray(old[0]))
    np.testing.assert_array_equal(np.asarray(new[1]), np.asarray(old[1]))


def test_the_gust_is_a_smooth_one_minus_cosine_pulse_added_to_the_wind():
    import jax

    from sweep_models.tether import gust

    A, t0, T = -2.0, 1.0, 2.5
    p = params(wind_speed=-5.0, schedule=[[0.0, 0.0, 0.0], [3.0, 0.0, -1.0]], gust_amplitude_m_per_s=A,
               gust_onset_s=t0, gust_duration_s=T)
    t = np.arange(0, 6000) * 0.001
    wind = np.asarray(jax.vmap(lambda x: inputs(x, p))(jnp.asarray(t, jnp.float32))[1], float)
    want = -5.0 - 1.0 * (t >= 3.0) + np.where((t >= t0) & (t <= t0 + T),
                                              0.5 * A * (1 - np.cos(2 * np.pi * (t - t0) / T)), 0.0)
    np.testing.assert_allclose(wind, want, atol=2e-6)
    assert gust.speed(t0 + T / 2, A, t0, T) == pytest.approx(A)            # the peak, half way
    assert gust.speed(t0 - 1e-9, A, t0, T) == 0.0 and gust.speed(t0 + T + 1e-9, A, t0, T) == 0.0
    eps = 1e-6
    for edge in (t0, t0 + T):          # C1: value and slope continuous where the pulse starts and ends
        assert abs(gust.speed(edge, A, t0, T)) < 1e-12
        assert abs(gust.speed(edge + eps, A, t0, T) - gust.speed(edge - eps, A, t0, T)) / (2 * eps) < 1e-4


@pytest.mark.parametrize("name, value, bound", [("gust_amplitude_m_per_s", 60.0, "50"),
                                                ("gust_onset_s", -1.0, "0"), ("gust_duration_s", 0.0, "0")])
def test_gust_parameter_checks_name_the_field_its_value_and_the_range(name, value, bound):
    with pytest.raises(ParamError) as e:
        MODEL.param(name).coerce(value)
    assert e.value.field_name == name and str(value) in str(e.value) and bound in str(e.value)
