"""bench/cost_model.py's HLO reading on a small program whose costs are known by hand (no MJX compile)."""
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import cost_model  # noqa: E402

N_OUTER, N_INNER, N_WHILE = 5, 7, 3


def program(x):
    """Outer scan of N_OUTER: an inner scan of N_INNER dots (4x4 @ 4x4: 128 flops each) and a while loop of at
    most N_WHILE doublings that stops early on a data-dependent test."""
    w = jnp.arange(16.0).reshape(4, 4)

    def outer(c, _):
        c = jax.lax.scan(lambda c2, _: (c2 @ w, None), c, None, length=N_INNER)[0]
        c = jax.lax.while_loop(lambda s: (s[1] < N_WHILE) & (s[0].sum() < 1e30), lambda s: (s[0] * 2.0, s[1] + 1),
                               (c, 0))[0]
        return c, None

    return jax.lax.scan(outer, x, None, length=N_OUTER)[0]


@pytest.fixture(scope="module")
def compiled():
    return jax.jit(program).lower(jnp.ones((4, 4))).compile()


def test_loops_and_trip_counts(compiled):
    res = cost_model.analyse(compiled.as_text())
    trips = sorted((l["trips"], l["bound"]) for l in res["loops"])
    assert trips == [(N_WHILE, True), (N_OUTER, False), (N_INNER, False)]
    assert res["bound"]


def test_weighted_flops_count_every_trip(compiled):
    res = cost_model.analyse(compiled.as_text())
    dot_flops = 2 * 4 * 4 * 4
    # each loop body once: one dot; weighted: N_OUTER x N_INNER dots (the rest is a few elementwise ops)
    assert res["once"]["flops"] >= dot_flops
    assert N_OUTER * N_INNER * dot_flops <= res["weighted"]["flops"] <= N_OUTER * N_INNER * dot_flops * 1.5 + 2000
    assert res["weighted"]["kernels"] > res["once"]["kernels"]


def test_estimate_once_agrees_with_xla(compiled):
    res = cost_model.analyse(compiled.as_text())
    xla = compiled.cost_analysis()
    xla = xla[0] if isinstance(xla, (list, tuple)) else xla
    assert res["once"]["flops"] == pytest.approx(xla["flops"], rel=0.05)
    assert res["once"]["bytes"] == pytest.approx(xla["bytes accessed"], rel=0.5)


def test_markdown_table_has_every_column():
    r = {"variant": "v", "nv": 22, "dt_s": 0.001, "flops_per_env_step": 1e4, "bytes_per_env_step": 2e4,
         "bytes_per_sim_s": 2e7, "kernels_per_step": 100.0, "bound": False, "compile_s": 3.0,
         "bytes_per_config": 5e3, "est_once": {"flops": 2.0, "bytes": 3.0}, "xla_once": {"flops": 2.0, "bytes": 3.0}}
    md = cost_model.markdown([r]).splitlines()
    assert md[0].count("|") == md[2].count("|") == len(cost_model.COLUMNS) + 1
    assert "1.00/1.00" in md[2]
