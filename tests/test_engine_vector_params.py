"""Vector-valued traced parameters (a Param of kind "array" with a shape): element-wise bounds with errors
naming the element, every place a study sets a value ([fixed], [[cases]], [grid], overrides,
[tune.params]), the table's column and config_id. No compile in this file."""
import numpy as np
import pytest

from sweep.cli import main
from sweep.errors import InputError
from sweep.model import Param, ParamError
from sweep.compute.buckets import make_buckets
from sweep.input.space import expand
from sweep.input.study import parse_study
from sweep.tune.spec import parse_tune

TETHER = 'model = "tether"\n'
VEC = Param("v", "m/s", [0.0, 0.0], kind="array", shape=(None,), low=-1.0, high=2.0)


def test_element_outside_its_bounds_is_named_by_index():
    with pytest.raises(ParamError) as e:
        VEC.coerce([0.0, 0.5, 2.5])
    assert (e.value.field_name, e.value.value) == ("v[2]", 2.5)
    assert "every element of v [m/s]" in str(e.value) and "[-1.0, 2.0]" in str(e.value)
    with pytest.raises(ParamError) as e:
        VEC.coerce([0.0, float("nan")])
    assert e.value.field_name == "v[1]"
    rows = Param("r", "-", [[0.0, 1.0]], kind="array", shape=(None, 2), low=0.0)
    with pytest.raises(ParamError) as e:
        rows.coerce([[0.0, 1.0], [3.0, -1.0]])
    assert e.value.field_name == "r[1][1]"


def test_shape_is_checked_and_a_free_length_accepts_any():
    assert VEC.coerce([1, 2, -1]) == [1.0, 2.0, -1.0]
    assert VEC.coerce([0.5]) == [0.5]
    for bad in ([[0.0, 1.0]], 1.0, [], "abc"):
        with pytest.raises(ParamError) as e:
            VEC.coerce(bad)
        assert e.value.field_name == "v" and "shape (K,)" in str(e.value)
    fixed = Param("f", "N", [0.0] * 3, kind="array", shape=(3,))
    with pytest.raises(ParamError, match=r"shape \(3,\).*got shape \(2,\)"):
        fixed.coerce([1.0, 2.0])
    with pytest.raises(TypeError):
        Param("x", "-", 1.0, shape=(2,))          # a shape is for arrays only


def test_fixed_cases_grid_and_overrides_set_the_whole_vector(tmp_path):
    s = parse_study(TETHER + "[fixed]\nspeed_profile = [0.0, -1.0, -0.5]\n")
    t = expand(s)
    assert t["speed_profile"][0] == [0.0, -1.0, -0.5]
    s2 = parse_study(TETHER + "[[cases]]\ncase = 'a'\nspeed_profile = [0.0, -1.0]\n"
                     "[[cases]]\ncase = 'b'\nspeed_profile = [0.0, -1.0, -0.5]\n")
    t2 = expand(s2)
    assert t2["speed_profile"].tolist() == [[0.0, -1.0], [0.0, -1.0, -0.5]]
    assert len(make_buckets(s2.model, t2)) == 2            # the length is structural: one bucket per length
    g = expand(parse_study(TETHER + "[grid]\nspeed_profile = [[0.0, 1.0], [0.0, 2.0]]\n"))
    assert g["speed_profile"].tolist() == [[0.0, 1.0], [0.0, 2.0]]
    assert len(make_buckets(s2.model, g)) == 1
    o = expand(parse_study(TETHER, overrides=["fixed.speed_profile=[1.0, 2.0]"]))
    assert o["speed_profile"][0] == [1.0, 2.0]
    with pytest.raises(InputError, match=r"speed_profile\[1\] = 200.0.*\[-100.0, 100.0\]"):
        parse_study(TETHER, overrides=["fixed.speed_profile=[1.0, 200.0]"])
    with pytest.raises(InputError, match=r"\[\[cases\]\] #1: speed_profile\[0\]"):
        parse_study(TETHER + "[[cases]]\nspeed_profile = [-101.0]\n")


def test_config_id_follows_every_element():
    ids = [expand(parse_study(TETHER + f"[fixed]\nspeed_profile = {v}\n"))["config_id"][0]
           for v in ("[0.0, 0.0]", "[0.0, 0.5]", "[0.5, 0.0]", "[0.0, 0.0, 0.0]")]
    assert len(set(ids)) == 4
    same = expand(parse_study(TETHER + "[fixed]\nspeed_profile = [0, 0.5]\n"))["config_id"][0]
    assert same == ids[1]                                   # 0 and 0.0 are the same value


def test_tune_params_take_a_vector_element_by_element():
    s = parse_study(TETHER + "[fixed]\nsolver_iterations = 1\n[tune]\nobjective = 'settle'\n[tune.params]\n"
                    "speed_profile = { init = [0.0, -1.0, 0.5], low = -3.0, high = [1.0, 1.0, 2.0] }\n"
                    "damping = { init = 5.0, low = 1.0, high = 50.0 }\n")
    spec = parse_tune(s)
    assert spec.names == ("speed_profile_0", "speed_profile_1", "speed_profile_2", "damping")
    assert [spec.element_of(i) for i in range(4)] == [("speed_profile", 0), ("speed_profile", 1),
                                                      ("speed_profile", 2), ("damping", None)]
    np.testing.assert_array_equal(spec.init, [0.0, -1.0, 0.5, 5.0])
    np.testing.assert_array_equal(spec.high, [1.0, 1.0, 2.0, 50.0])
    assert spec.log.tolist() == [False, False, False, True]


@pytest.mark.parametrize("entry, message", [
    ("{ init = [0.0, 300.0], low = -3.0, high = 3.0 }", r"speed_profile\[1\] = 300.0"),
    ("{ init = [0.0, 2.0], low = -3.0, high = 1.0 }", r"init\[1\] = 2.0 is outside"),
    ("{ init = [0.0, 0.0], low = -3.0, high = [1.0] }", "a list of 2 numbers"),
    ("{ init = [0.0, 0.0], low = [-3.0, 2.0], high = 1.0 }", r"low\[1\] = 2.0 must be below"),
    ("{ init = [0.0, 0.0], low = -300.0, high = 1.0 }", r"speed_profile\[0\] = -300.0"),
    ("{ init = [0.0, 0.0], low = -3.0, high = 1.0, log = true }", "log space needs low > 0"),
    ("{ init = 0.0, low = -3.0, high = 1.0 }", "shape"),
])
def test_bad_vector_tune_params(entry, message):
    s = parse_study(TETHER + f"[tune]\nobjective = 'settle'\n[tune.params]\nspeed_profile = {entry}\n")
    with pytest.raises(InputError, match=message):
        parse_tune(s)


def test_cli_names_the_element(capsys, tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(TETHER + "[fixed]\nspeed_profile = [0.0, 1.0, 1e3]\n")
    assert main(["run", str(p), "--no-progress", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "speed_profile[2] = 1000.0" in err and "[-100.0, 100.0]" in err
    assert not (tmp_path / "o").exists()
