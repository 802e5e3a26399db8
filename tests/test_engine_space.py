"""Expansion order, sampling determinism, config ids, bucketing and chunk sizing."""
import numpy as np
import pytest

from sweep.plan import choose_chunk_size, make_buckets
from sweep.space import expand, unit_sample
from sweep.study import parse_study


def study(text):
    return parse_study('model = "oscillator"\n' + text)


def test_order_is_cases_then_grid_then_sample():
    s = study("""
[grid]
zeta = [0.1, 0.2]
x0_m = [1.0, 2.0, 3.0]
[[cases]]
case = "slow"
omega_rad_s = 1.0
[[cases]]
case = "fast"
omega_rad_s = 5.0
[sample]
n = 2
seed = 3
[sample.ranges]
duration_s = [1.0, 2.0]
""")
    t = expand(s)
    assert len(t) == 2 * 2 * 3 * 2
    assert list(t["row"]) == list(range(24))
    assert list(t["case"][:12]) == ["slow"] * 12 and list(t["case"][12:]) == ["fast"] * 12
    assert list(t["omega_rad_s"][:12]) == [1.0] * 12
    # grid: first key slowest, like itertools.product
    assert list(t["zeta"][:12]) == [0.1] * 6 + [0.2] * 6
    assert list(t["x0_m"][:6]) == [1.0, 1.0, 2.0, 2.0, 3.0, 3.0]
    # sample innermost, the same two sampled values in every grid cell
    d = t["duration_s"].to_numpy()
    assert d[0] != d[1] and np.all(d[0::2] == d[0]) and np.all(d[1::2] == d[1])
    assert np.all((d >= 1.0) & (d <= 2.0))
    # defaults fill the rest
    assert set(t["n_steps"]) == {200} and set(t["tag"]) == {"a"}


@pytest.mark.parametrize("method", ["random", "sobol", "lhs"])
def test_sampling_is_deterministic_and_in_range(method):
    a, b, c = (unit_sample(method, 64, 3, seed) for seed in (7, 7, 8))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert a.min() >= 0 and a.max() < 1
    if method == "lhs":  # one point per stratum in every dimension
        assert all(len(set(np.floor(a[:, j] * 64).astype(int))) == 64 for j in range(3))


def test_log_and_int_ranges():
    t = expand(study("""
[fixed]
duration_s = 0.1
[sample]
method = "sobol"
n = 256
seed = 1
[sample.ranges]
omega_rad_s = { low = 0.1, high = 1000.0, log = true }
n_steps = [100, 103]
"""))
    w = t["omega_rad_s"].to_numpy()
    assert w.min() >= 0.1 and w.max() <= 1000.0
    # log-uniform: about a quarter of the points in each decade of the four
    counts = np.histogram(np.log10(w), bins=[-1, 0, 1, 2, 3])[0]
    assert np.all(np.abs(counts - 64) <= 8), counts
    assert set(t["n_steps"]) == {100, 101, 102, 103}
    assert t["n_steps"].dtype == np.int64


def test_config_id_is_stable_and_distinct():
    s = "[grid]\nzeta = [0.1, 0.2, 0.3]\n"
    a, b = expand(study(s)), expand(study(s))
    assert list(a["config_id"]) == list(b["config_id"])
    assert a["config_id"].nunique() == 3
    # the same configuration reached another way has the same id
    c = expand(study("[fixed]\nzeta = 0.2\n"))
    assert c["config_id"][0] == a["config_id"][1]
    assert all(len(x) == 16 for x in a["config_id"])


def test_buckets_follow_static_params_in_first_appearance_order():
    t = expand(study("[grid]\nn_steps = [300, 100]\nzeta = [0.1, 0.2]\ntag = ['x', 'y']\n"))
    buckets = make_buckets(study("").model, t)
    assert [b.static for b in buckets] == [{"n_steps": 300, "tag": "x"}, {"n_steps": 300, "tag": "y"},
                                           {"n_steps": 100, "tag": "x"}, {"n_steps": 100, "tag": "y"}]
    assert [list(b.rows) for b in buckets] == [[0, 2], [1, 3], [4, 6], [5, 7]]


def test_chunk_size():
    assert choose_chunk_size(1000, 1000, 10**9) == 1024  # bucket rounded up to a power of two
    assert choose_chunk_size(10**6, 1000, 10**9) == 16384  # capped
    assert choose_chunk_size(10**6, 10**6, 10**9) == 512  # memory bound, power of two
    assert choose_chunk_size(5, 1000, 10**9, override=3) == 3
    assert choose_chunk_size(1000, 10**6, 10**9, n_devices=3) % 3 == 0
