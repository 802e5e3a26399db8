"""Expansion order, sampling determinism, config ids, bucketing and chunk sizing."""
import hashlib
import json
import struct

import numpy as np
import pandas as pd
import pytest

from sweep.compute.buckets import choose_chunk_size, make_buckets
from sweep.input.space import config_ids, expand, unit_sample
from sweep.input.study import parse_study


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


def reference_id(model: str, row: dict) -> str:
    """config_id scheme 2 for one configuration, written out in Python integers (sweep.input.space.config_ids)."""
    mask = 2**64 - 1

    def sha64(text):
        return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "big")

    def mix(z):
        z ^= z >> 30
        z = (z * 0xBF58476D1CE4E5B9) & mask
        z ^= z >> 27
        z = (z * 0x94D049BB133111EB) & mask
        return z ^ (z >> 31)

    def j(v):
        return json.dumps(v, sort_keys=True, separators=(",", ":"))

    h = sha64("sweep.config_id/2:" + j(model))
    for name, v in row.items():
        if isinstance(v, bool):
            tok = int(v) ^ sha64("bool:" + j(name))
        elif isinstance(v, int):
            tok = (v & mask) ^ sha64("int64:" + j(name))
        elif isinstance(v, float):
            tok = struct.unpack("<Q", struct.pack("<d", v + 0.0))[0] ^ sha64("float64:" + j(name))
        else:
            tok = sha64(j(name) + ":" + j(v))
        h = mix(h ^ tok)
    return f"{h:016x}"


def frame(rows: list[dict]) -> pd.DataFrame:
    """A configuration table with the column types expand() makes (lists stay single objects)."""
    cols = {}
    for k in rows[0]:
        vals = [r[k] for r in rows]
        if isinstance(vals[0], list):
            arr = np.empty(len(vals), dtype=object)
            arr[:] = vals
            cols[k] = arr
        else:
            cols[k] = np.asarray(vals)
    return pd.DataFrame(cols)


ROW = {"omega": 2.0, "n": 200, "flag": True, "tag": "a", "schedule": [[0.0, 1.0], [2.0, 3.5]], "case": "calm"}


def test_config_id_changes_with_any_one_parameter():
    changed = {"omega": float(np.nextafter(2.0, 3.0)), "n": 201, "flag": False, "tag": "b",
               "schedule": [[0.0, 1.0], [2.0, 3.25]], "case": "windy"}
    rows = [ROW] + [{**ROW, k: v} for k, v in changed.items()]
    ids = config_ids("m", frame(rows), list(ROW))
    assert len(set(ids)) == len(rows)
    assert list(ids) == [reference_id("m", r) for r in rows]  # the documented scheme, row by row
    assert all(isinstance(x, str) and len(x) == 16 and int(x, 16) >= 0 and x == x.lower() for x in ids)
    assert config_ids("other", frame(rows[:1]), list(ROW))[0] != ids[0]  # the model name is part of it
    # a value moved to another column is another configuration
    assert config_ids("m", frame([{"a": 1.0, "b": 2.0}, {"a": 2.0, "b": 1.0}]), ["a", "b"]).tolist() == \
        [reference_id("m", {"a": 1.0, "b": 2.0}), reference_id("m", {"a": 2.0, "b": 1.0})]


def test_equal_values_give_equal_config_ids_whatever_the_column_type():
    ids = config_ids("m", frame([{**ROW, "omega": 0.0}, {**ROW, "omega": -0.0}]), list(ROW))
    assert ids[0] == ids[1]
    # float32 / int32 / object columns holding the same values as float64 / int64 / str columns
    t = frame([ROW, {**ROW, "omega": 0.5}])
    quirks = t.assign(omega=t["omega"].astype(np.float32), n=t["n"].astype(np.int32),
                      tag=t["tag"].astype(object))
    assert list(config_ids("m", quirks, list(ROW))) == list(config_ids("m", t, list(ROW)))
    # equal lists that are distinct objects, and the same list object in many rows
    same = frame([ROW, {**ROW, "schedule": [[0.0, 1.0], [2.0, 3.5]]}, ROW])
    assert len(set(config_ids("m", same, list(ROW)))) == 1


def test_config_id_is_the_same_however_a_value_is_reached():
    def ids_by(table, col):
        return dict(zip(table[col], table["config_id"]))

    fixed = expand(study("[fixed]\nzeta = 0.3\n"))["config_id"][0]
    assert ids_by(expand(study("[grid]\nzeta = [0.1, 0.3]\n")), "zeta")[0.3] == fixed
    assert ids_by(expand(study("[grid]\nzeta = [0.3, 0.5, 0.7]\n")), "zeta")[0.3] == fixed
    assert expand(study("[[cases]]\nzeta = 0.3\n"))["config_id"][0] == fixed
    # an int-valued float written as an integer, and -0.0
    assert expand(study("[fixed]\nzeta = 1\n"))["config_id"][0] == expand(study("[fixed]\nzeta = 1.0\n"))["config_id"][0]
    assert expand(study("[fixed]\nzeta = -0.0\n"))["config_id"][0] == expand(study("[fixed]\nzeta = 0.0\n"))["config_id"][0]
    # a sampled value, then the same value fixed
    t = expand(study("[sample]\nn = 8\nseed = 4\n[sample.ranges]\nzeta = [0.0, 1.0]\nn_steps = [100, 400]\n"))
    r = t.iloc[5]
    again = expand(study(f"[fixed]\nzeta = {float(r['zeta'])!r}\nn_steps = {int(r['n_steps'])}\n"))
    assert again["config_id"][0] == r["config_id"]


def test_config_id_scheme_known_value():
    """A fixed configuration's id under scheme 2: a change of the scheme must fail here (and then bump
    sweep.input.space.CONFIG_ID_SCHEME, so that folders of the old ids are refused instead of mixed)."""
    t = expand(study("[fixed]\nzeta = 0.25\ntag = 'b'\n"))
    row = {"omega_rad_s": 2.0, "zeta": 0.25, "x0_m": 1.0, "duration_s": 10.0, "n_steps": 200, "tag": "b"}
    assert {c: t[c][0] for c in row} == row
    assert reference_id("oscillator", row) == t["config_id"][0] == "587e1da827c4a733"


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
