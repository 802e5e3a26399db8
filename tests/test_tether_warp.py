"""backend = "warp" (MuJoCo Warp through MJX) against backend = "jax", and its refusals.

The comparison needs warp-lang (the `warp` and `test` extras); where Warp is not importable it is skipped with
that reason. The refusal where Warp cannot run (an older MJX, no warp-lang) is checked in any environment, with
what is missing simulated. Warp's kernels run on the CPU as well as on CUDA, so the comparison runs on either.

Measured (2-core Intel Xeon CPU, jax 0.11.2, mujoco 4.0.1, mujoco-mjx 3.17.0, warp-lang 1.18.0, float32) on
the rows below: largest |warp - jax| over the traces pitch 1.3e-5 deg, roll 6.5e-5 deg, drone speed 9.5e-6
m/s, bridle gap 4.8e-4 mm, tension 0.0063 N (of 24-70 N; a momentum difference over one sample, the noisiest
trace); final pitch 5.7e-6 deg, overshoot 4.8e-6 deg, final tension 6.9e-4 N. The tolerances are 8-200x those
and 20x below what one joint parameter changes (checked on the JAX rows, so a backend that ignored the
per-configuration damping, stiffness or armature would fail: armature 1e-2 against 1e-4 moves pitch by
0.009 deg, the smallest of the three effects).
"""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sweep.model import ParamError
from sweep_models.tether import MODEL
from sweep_models.tether import backend as tether_backend
from sweep_models.tether.options import Backend

WARP_PROBLEM = tether_backend.problem(Backend.WARP)
needs_warp = pytest.mark.skipif(bool(WARP_PROBLEM), reason=WARP_PROBLEM or "warp importable")

# the default connect bridle and dt (1 ms) on a small structure, 0.2 s
SMALL = dict(n_links=3, branch_links=1, n_branches=3, duration_s=0.2, record_dt_s=0.05)
ROWS = [
    dict(damping=2.0, stiffness=0.0, armature=1e-4, wind_speed=-10.0, flight_speed=10.0),
    dict(damping=20.0, stiffness=0.0, armature=1e-4, wind_speed=-5.0, flight_speed=0.0),
    dict(damping=60.0, stiffness=5.0, armature=1e-2, wind_speed=0.0, flight_speed=5.0),
    dict(damping=60.0, stiffness=0.0, armature=1e-2, wind_speed=0.0, flight_speed=5.0),   # row 2, stiffness 0
    dict(damping=60.0, stiffness=5.0, armature=1e-4, wind_speed=0.0, flight_speed=5.0),   # row 2, armature 1e-4
    dict(damping=8.0, stiffness=1.0, armature=3e-4, wind_speed=-3.0, flight_speed=2.0),
]
TRACE_TOL = {"pitch_deg": 2e-4, "roll_deg": 1e-3, "attach_speed_m_s": 1e-4, "bridle_gap_mm": 5e-3,
             "tension_n": 0.05}
METRIC_TOL = {"pitch_final_deg": 1e-3, "pitch_overshoot_deg": 1e-3, "tension_top_n": 0.01, "antenna_x_m": 1e-5}


def table(backend: str, rows=ROWS) -> pd.DataFrame:
    defaults = {p.name: p.default for p in MODEL.params}
    return pd.DataFrame([{**defaults, **SMALL, "backend": backend, **r} for r in rows])


def run(backend: str):
    import jax

    from sweep.compute.batch import batched_program, stack_traced

    t = table(backend)
    MODEL.check(t)
    program = batched_program(MODEL, {k: t[k].iloc[0] for k in MODEL.static_names})
    return jax.device_get(program(stack_traced(MODEL, t)))


@pytest.mark.parametrize("missing", ["old mjx", "no warp-lang"])
def test_warp_refused_before_compute_naming_the_versions_it_needs(monkeypatch, missing):
    """An environment without what Warp needs (simulated here: an MJX older than 3.17, or no warp-lang)."""
    if missing == "old mjx":
        real = tether_backend._version
        monkeypatch.setattr(tether_backend, "_version", lambda d: "3.3.7" if d == "mujoco-mjx" else real(d))
    else:
        real_find = tether_backend.importlib.util.find_spec
        monkeypatch.setattr(tether_backend.importlib.util, "find_spec",
                            lambda name, *a: None if name == "warp" else real_find(name, *a))
    with pytest.raises(ParamError) as e:
        MODEL.check(table("warp", ROWS[:1]))
    assert e.value.field_name == "backend" and e.value.value == "warp"
    assert "mujoco-mjx >= 3.17" in str(e.value) and "warp-lang" in str(e.value)
    assert ("3.3.7" if missing == "old mjx" else "not importable") in str(e.value)
    MODEL.check(table("jax", ROWS[:1]))


def test_warp_refuses_float64():
    import jax

    from sweep.compute.batch import static_values

    with jax.enable_x64(True), pytest.raises(ParamError, match="float32 only"):
        MODEL.build(static_values(MODEL, {**SMALL, "backend": "warp"}))


def test_unknown_backend_names_the_choices():
    with pytest.raises(ParamError, match="jax.*warp"):
        MODEL.param("backend").coerce("cuda")


@needs_warp
def test_warp_matches_jax_with_per_configuration_joint_parameters():
    warp, jax_ = run("warp"), run("jax")
    assert (warp.status == 0).all() and (jax_.status == 0).all()
    for k, tol in TRACE_TOL.items():
        assert np.abs(warp.traces[k] - jax_.traces[k]).max() <= tol, k
    for k, tol in METRIC_TOL.items():
        assert np.abs(warp.metrics[k] - jax_.metrics[k]).max() <= tol, k
    pitch = jax_.traces["pitch_deg"]
    # each per-configuration joint parameter moves the result far beyond the tolerance
    assert np.abs(pitch[2] - pitch[3]).max() > 20 * TRACE_TOL["pitch_deg"]   # stiffness
    assert np.abs(pitch[2] - pitch[4]).max() > 20 * TRACE_TOL["pitch_deg"]   # armature
    assert np.abs(pitch[0] - pitch[1]).max() > 20 * TRACE_TOL["pitch_deg"]   # damping, wind, flight


@needs_warp
def test_warp_refuses_reverse_mode_gradients_naming_the_backend():
    import jax
    import jax.numpy as jnp

    from sweep.compute.batch import batched_program, evaluate_one, stack_traced

    t = table("warp", ROWS[:1])
    program = batched_program(MODEL, {k: t[k].iloc[0] for k in MODEL.static_names}).program
    base = {k: jnp.asarray(v[0]) for k, v in stack_traced(MODEL, t).items()}
    loss = lambda damping: evaluate_one(program, {**base, "damping": damping}).metrics["pitch_final_deg"]  # noqa: E731
    with pytest.raises(ParamError, match="no reverse-mode gradient") as e:
        jax.grad(loss)(jnp.float32(20.0))
    assert e.value.field_name == "backend"


@needs_warp
def test_warp_above_nv_60_uses_the_sparse_jacobian_and_the_plan_says_so():
    from sweep.compute.batch import static_values

    paper = {"backend": "warp", "duration_s": 0.05}           # 28 + 4x2 links: nv 112
    rows = pd.DataFrame([{**{p.name: p.default for p in MODEL.params}, **paper}])
    warnings = MODEL.plan_warnings(rows)
    assert any("nv = 112 > 60" in w and "sparse" in w for w in warnings), warnings
    assert not any("nv =" in w for w in MODEL.plan_warnings(table("warp", ROWS[:1]))), "nv 16: dense is kept"
    assert not any("nv =" in w for w in MODEL.plan_warnings(rows.assign(backend="jax")))
    program = MODEL.build(static_values(MODEL, paper))
    assert program.info["nv"] == 112 and program.info["jacobian"] == "sparse"


@needs_warp
def test_warp_chunks_stay_at_or_below_2048_and_a_larger_chunk_is_refused(tmp_path):
    from sweep.errors import InputError
    from sweep.execute.plan import plan_study

    study = {"model": "tether", "name": "warp_chunks", "fixed": {**SMALL, "backend": "warp"},
             "sample": {"method": "random", "n": 4096, "seed": 0, "ranges": {"damping": [5.0, 40.0]}}}
    plan = plan_study(study, tmp_path / "out", device="cpu")
    assert [b["chunk_size"] for b in plan["buckets"]] == [2048], plan["buckets"]
    with pytest.raises(InputError, match=r"--chunk 4096 is above what bucket 1 runs at once: at most 2048 .*"
                                         r"crashed at 4096"):
        plan_study(study, tmp_path / "out", device="cpu", chunk=4096)
    jax_plan = plan_study({**study, "fixed": {**SMALL, "backend": "jax"}}, tmp_path / "out", device="cpu")
    assert jax_plan["buckets"][0]["chunk_size"] == 4096
