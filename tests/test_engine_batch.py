"""sweep/batch.py, the one batched path: stacking with defaults, static grouping, padding, the shared step."""
import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from sweep.compute.batch import (BatchedProgram, batched_program, evaluate_one, evaluate_rows, metrics_frame,
                         stack_traced)
from sweep.model import Metric, ModelBase, Output, Param, ParamError, Program


class Toy(ModelBase):
    """y = scale * h(a) * b + offset, h(a) = sin(a)^2 + a; `shared` computes h once per distinct a."""

    name = "toy_batch"
    params = (Param("a", "-", 1.0), Param("b", "-", 2.0, low=-10.0, high=10.0), Param("k", "-", 3, kind="int"),
              Param("on", "-", True, kind="bool"), Param("v", "-", [1.0, 2.0], kind="array"),
              Param("scale", "-", 1.0, static=True), Param("mode", "-", "plain", kind="str",
                                                          choices=("plain", "shared")))
    metrics = (Metric("y", "-"), Metric("k2", "-", dtype="int"), Metric("vs", "-"))

    def build(self, static):
        s = static["scale"]
        heavy = lambda a: jnp.sin(a) ** 2 + a  # noqa: E731

        def out(p, h):
            return Output({"y": s * h * p["b"] + jnp.where(p["on"], 1.0, 0.0), "k2": 2 * p["k"],
                           "vs": jnp.sum(p["v"])})
        if static["mode"] == "shared":
            return Program(evaluate=lambda p, prep: out(p, prep["h"]), shared=("a",),
                           prepare=lambda q: {"h": heavy(q["a"])})
        return Program(evaluate=lambda p, prep: out(p, heavy(p["a"])))


MODEL = Toy()


def expected(rows):
    y = []
    for r in rows:
        a, b = r.get("a", 1.0), r.get("b", 2.0)
        y.append(r.get("scale", 1.0) * (np.sin(a) ** 2 + a) * b + (1.0 if r.get("on", True) else 0.0))
    return np.array(y)


def test_stack_traced_fills_defaults_and_casts():
    rows = [dict(a=0.5), dict(b=-1.0, k=7, on=False, v=[3.0, 4.0])]
    st = stack_traced(MODEL, rows)
    assert set(st) == {"a", "b", "k", "on", "v"}          # static ones are not traced
    assert st["a"].dtype == np.float32 and st["k"].dtype == np.int32 and st["on"].dtype == bool
    np.testing.assert_array_equal(st["a"], [0.5, 1.0])
    np.testing.assert_array_equal(st["k"], [3, 7])
    np.testing.assert_array_equal(st["v"], [[1.0, 2.0], [3.0, 4.0]])
    frame = stack_traced(MODEL, pd.DataFrame({"a": [0.5, 1.0], "b": [2.0, -1.0]}))   # a DataFrame: same rule
    np.testing.assert_array_equal(frame["b"], [2.0, -1.0])
    np.testing.assert_array_equal(frame["k"], [3, 3])


def test_evaluate_rows_groups_static_values_and_keeps_row_order():
    rows = [dict(a=0.1, b=1.0), dict(a=0.7, scale=2.0), dict(a=2.0, mode="shared", b=-3.0),
            dict(a=0.1, b=4.0, mode="shared", scale=2.0), dict(a=0.7, on=False)]
    out = evaluate_rows(MODEL, rows)
    np.testing.assert_allclose(out.metrics["y"], expected(rows), rtol=1e-6)
    np.testing.assert_array_equal(out.metrics["k2"], [6] * 5)
    np.testing.assert_array_equal(out.status, [0] * 5)
    frame = metrics_frame(out)
    assert list(frame.columns) == ["y", "k2", "vs", "status"] and len(frame) == 5
    fixed = evaluate_rows(MODEL, [dict(a=0.1), dict(a=0.7)], scale=3.0)   # `fixed` applies to every row
    np.testing.assert_allclose(fixed.metrics["y"], expected([dict(a=0.1, scale=3.0), dict(a=0.7, scale=3.0)]),
                               rtol=1e-6)


def test_evaluate_rows_checks_values_before_compute():
    with pytest.raises(ParamError, match="b") as e:
        evaluate_rows(MODEL, [dict(b=1.0), dict(b=11.0)])
    assert e.value.field_name == "b" and e.value.where == "row 1"
    with pytest.raises(ParamError, match="mode"):
        evaluate_rows(MODEL, [dict(mode="other")])
    with pytest.raises(KeyError, match="bb"):
        evaluate_rows(MODEL, [dict(bb=1.0)])


def test_batched_program_pads_and_cuts_back():
    bp = batched_program(MODEL, {"mode": "shared"}, devices=jax.devices()[:1])
    assert isinstance(bp, BatchedProgram)
    rows = [dict(a=a, b=1.0) for a in (0.1, 0.7, 0.1, 2.0, 0.7)]
    out = bp(stack_traced(MODEL, rows), size=8)
    assert out.metrics["y"].shape == (5,) and out.status.shape == (5,)
    np.testing.assert_allclose(np.asarray(out.metrics["y"]), expected(rows), rtol=1e-6)
    bp(stack_traced(MODEL, rows[:3]), size=8)               # same size, two distinct a: 2 shared, not 4
    assert [k[:3] for k in bp.executables] == [("shared", 8, 4), ("shared", 8, 2)]  # then the inputs' shapes
    bp(stack_traced(MODEL, rows[:3]), size=8, n_shared=8)   # n_shared fixed: one executable for any mix
    assert ("shared", 8, 8) in [k[:3] for k in bp.executables]
    with pytest.raises(ValueError, match="size = 4"):
        bp(stack_traced(MODEL, rows), size=4)
    with pytest.raises(KeyError, match="not static"):
        batched_program(MODEL, {"a": 1.0})
    with pytest.raises(TypeError, match="toy_batch.*two arguments"):   # the one signature, said at wrap time
        BatchedProgram(MODEL, Program(evaluate=lambda p: Output({"y": p["a"]})), jax.devices()[:1])


def test_evaluate_one_runs_the_prepare_step():
    prog = MODEL.build({"scale": 1.5, "mode": "shared"})
    traced = {k: jnp.asarray(v[0]) for k, v in stack_traced(MODEL, [dict(a=0.3, b=2.0)]).items()}
    y = float(evaluate_one(prog, traced).metrics["y"])
    assert y == pytest.approx(float(expected([dict(a=0.3, b=2.0, scale=1.5)])[0]), rel=1e-6)
    g = jax.grad(lambda a: evaluate_one(prog, {**traced, "a": a}).metrics["y"])(jnp.float32(0.3))
    assert float(g) == pytest.approx(1.5 * (np.sin(0.6) + 1.0) * 2.0, rel=1e-5)   # d/da (sin^2 a + a) = sin 2a + 1


def test_one_static_combination_compiles_again_for_other_input_shapes():
    """An array parameter's length is not static but shapes the program's inputs: rows of one static
    combination with vectors of two lengths (two buckets, one shared program) get an executable each, and
    a later call with a third length too (one executable served them all before, and failed on the second)."""
    out = evaluate_rows(MODEL, [{"v": [1.0, 2.0]}, {"v": [1.0, 2.0, 3.0]}, {"v": [0.5, 0.5]}])
    assert out.metrics["vs"].tolist() == [3.0, 6.0, 1.0]
    assert evaluate_rows(MODEL, [{"v": [4.0]}]).metrics["vs"].tolist() == [4.0]
