"""The direct grid path (benchmark hot path) equals the engine's batched path (sweep.compute.batch)."""
import jax
import jax.numpy as jnp
import numpy as np

from sweep_models.chatter import grid, robot
from sweep.compute.batch import evaluate_rows, metrics_frame
from sweep.registry import get_model

MODEL = get_model("chatter")


def test_grid_equals_per_row():
    rng = np.random.default_rng(0)
    P, C = 5, 7
    q = np.c_[rng.uniform(-60, 60, P), rng.uniform(0, 40, P), rng.uniform(0, 40, P), rng.uniform(-40, 40, P),
              rng.uniform(20, 80, P), rng.uniform(-90, 90, P)].astype(np.float32)
    cut = dict(teeth=jnp.asarray(rng.integers(1, 6, C), jnp.int32), feed_per_tooth_mm=jnp.full(C, 0.1),
               immersion=jnp.asarray(rng.uniform(0.1, 1, C), jnp.float32), k_tc=jnp.full(C, 767.0),
               k_rc=jnp.full(C, 168.8), k_ac=jnp.full(C, 222.0))
    depth = jnp.asarray(rng.uniform(0.5, 8, C), jnp.float32)
    feed = jnp.asarray(rng.uniform(0, 360, C), jnp.float32)
    post = grid.postures_joints(robot.KR500, jnp.asarray(q))
    cu = grid.cuts(cut, 64, False)
    out = jax.jit(lambda p, c, d, f: grid.criterion_grid(p, c, d, f, block=2))(post, cu, depth, feed)
    st, mre = jax.jit(lambda p, c, d, f: grid.eig_grid(p, c, d, f, block=3))(post, cu, depth, feed)
    rows = [dict(**{f"q{i + 1}_deg": float(q[a, i]) for i in range(6)}, teeth=int(cut["teeth"][b]),
                 immersion=float(cut["immersion"][b]), depth_mm=float(depth[b]), feed_dir_deg=float(feed[b]))
            for a in range(P) for b in range(C)]
    df = metrics_frame(evaluate_rows(MODEL, rows))
    # measured: margins (|m| 1.4e4 - 8.4e6 N/m) within 3.5 N/m and 9.7e-6 relative; max_real_eig within
    # 1.9e-4 1/s and 1.9e-5 relative
    np.testing.assert_allclose(np.asarray(out["margin_min"]), df.margin_min.to_numpy().reshape(P, C),
                               rtol=3e-5, atol=10.0)
    np.testing.assert_array_equal(np.asarray(out["stable_eq12"]), df.stable_eq12.to_numpy().reshape(P, C))
    np.testing.assert_allclose(np.asarray(mre), df.max_real_eig.to_numpy().reshape(P, C), rtol=5e-5, atol=5e-4)
    np.testing.assert_array_equal(np.asarray(st), df.stable_eig.to_numpy().reshape(P, C))
