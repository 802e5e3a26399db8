"""Lobes benchmark: first-order semi-discretisation (spectral radius of the monodromy matrix) per (speed,
depth) point of 2-DOF systems, and ZOA critical depths per (system, cut, speed); JAX on this machine's default
device against the same SD maths in numpy/scipy on all host cores (process pool), one run.

    python bench/bench_lobes.py                       # small CPU defaults (10-25 s on a shared 2-core CPU)
    python bench/bench_lobes.py --systems 1000 --speeds 200 --depths 100 --chunk 16384 --budget-s 20 \
        --numpy-budget-s 15 --zoa-systems 1024 --zoa-cuts 16 --zoa-speeds 1024 --repeats 2 --out lobes_gpu.json

SD: `--systems` random 2-DOF modal systems x `--speeds` x `--depths` points (the 2e7-point diagram when
1000 x 200 x 100), k = `--intervals`, float32 with full-precision matmuls, one jitted function of a chunk of
`--chunk` point indices (compiled once on the first chunk). Timed: as many chunks as fit in `--budget-s`
(projected from one warm chunk), dispatched as one asynchronous stream; the rate gives the projected time of
the whole grid (`sd_grid_projected_s`; the grid is run in full when it fits the budget).
numpy baseline: the first chunk's points in numpy/scipy (per point: k scipy expm of the [3n, 3n] augmented
matrix, the same W recursion, numpy.linalg.eigvals of the monodromy) on a spawned process pool with one
worker per core and single-threaded BLAS in each (threaded BLAS in every worker oversubscribes the cores: 150x
slower on a 2-core CPU), as many points as fit in about `--numpy-budget-s` (serial probe first); the result also
checks the JAX rho (float32) against numpy (float64).
ZOA: `--zoa-systems` x `--zoa-cuts` x `--zoa-speeds` critical depths (grid prepared per system x cut, timed
together with the per-speed root search): compile + first call, then the median of `--repeats`.
"""
from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import platform
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import profiling  # bench/profiling.py: bench/ is on sys.path when a script of it runs
from sweep_models.lobes import cutting, sd, spectral, system, zoa

TEETH, KT, KN = 2, 6e8, 2e8
_BLAS_THREADS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def make_systems(P, seed=0):
    rng = np.random.default_rng(seed)
    f = np.stack([rng.uniform(600, 1200, P), rng.uniform(600, 1200, P)], 1)
    z = rng.uniform(0.01, 0.04, (P, 2))
    k = rng.uniform(1e6, 1e7, (P, 2))
    d = np.stack([rng.uniform(-30, 30, P), rng.uniform(60, 120, P)], 1)
    return f, z, k, d


def dyn_of(f, z, k, d):
    return system.from_modes(f, z, k, system.direction(d, jnp.zeros_like(d)))


def timed(fn, repeats, warm=True):
    if warm:
        jax.block_until_ready(fn())
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


# ------------------------------------------------------------------ JAX
def jax_sd(args, f, z, k, d, rpm, depth):
    """A jitted function of one chunk of point indices -> rho [chunk] (one compiled shape for every chunk)."""
    kk = args.intervals
    e0, e1 = cutting.engagement(jnp.float32(args.immersion), up=False)
    Hi = cutting.interval_matrices(jnp.int32(TEETH), e0, e1, KT, KN, 0.0, kk)
    S, D = len(rpm), len(depth)

    def point(i):
        sys_i, r, a = i // (S * D), rpm[(i // D) % S], depth[i % D]
        dyn = dyn_of(f[sys_i], z[sys_i], k[sys_i], d[sys_i])
        A0, Minv = system.state_matrix(dyn)
        E = system.coupling(dyn, Minv, Hi)
        Phi, _ = sd.monodromy(A0, E, a * 1e-3, 60.0 / (r * TEETH) / kk)
        return spectral.dominant(Phi, args.n_square, block=4).rho

    @jax.jit
    def chunk(idx):
        with jax.default_matmul_precision("highest"):
            return jax.vmap(point)(idx)

    return chunk


def sd_flop_per_point(n, kk, n_square, block=4):
    """Arithmetic floor of one SD point (2 flops per multiply-add): phi-functions (TAYLOR products and the
    doublings of [2n, 2n], counted as 20 products), the W recursion, the squarings, the Ritz steps."""
    dim = 2 * n + kk * n
    ns = 2 * n
    phis = kk * 20 * 2 * ns ** 3
    rec = kk * 2 * ns * ns * dim
    squarings = n_square * 2 * dim ** 3
    ritz = 2 * dim * dim * block * 3 + spectral.SMALL_SQUARINGS * 2 * block ** 3
    return phis + rec + squarings + ritz


def jax_zoa(args, f, z, k, d, rpm):
    e0, e1 = cutting.engagement(jnp.asarray(np.linspace(0.1, 1.0, args.zoa_cuts), jnp.float32), up=False)

    def per(sys_i, c):
        dyn = dyn_of(f[sys_i], z[sys_i], k[sys_i], d[sys_i])
        Hm = cutting.mean_matrix(jnp.int32(TEETH), e0[c], e1[c], KT, KN, 0.0)
        g = zoa.prepare(dyn, Hm, args.n_freq)
        return jax.vmap(lambda r: zoa.critical_depth(g, 60.0 / (r * TEETH))[0])(rpm)

    P, C = len(f), args.zoa_cuts

    @jax.jit
    def run():
        with jax.default_matmul_precision("highest"):
            pi, ci = jnp.repeat(jnp.arange(P), C), jnp.tile(jnp.arange(C), P)
            return jax.lax.map(lambda b: jax.vmap(per)(b[0], b[1]),
                               (pi.reshape(-1, C), ci.reshape(-1, C)))
    return run


# ------------------------------------------------------------------ numpy/scipy baseline (same method)
def _np_engagement(aD):
    return math.acos(2 * aD - 1), math.pi


def np_interval_h(aD, kk):
    """Exact interval means of H (same closed form as cutting.interval_matrices), [k, 2, 2]."""
    e0, e1 = _np_engagement(aD)
    dphi = 2 * math.pi / (TEETH * kk)

    def prim(p):
        return np.array([0.5 * p - 0.25 * np.sin(2 * p), 0.5 * p + 0.25 * np.sin(2 * p), -0.25 * np.cos(2 * p)])

    H = np.zeros((kk, 2, 2))
    for i in range(kk):
        for j in range(TEETH):
            lo = (i * dphi + 2 * math.pi * j / TEETH) % (2 * math.pi)
            I = np.zeros(3)
            for sh in (0.0, 2 * math.pi):
                a, b = max(lo, e0 + sh), min(lo + dphi, e1 + sh)
                if b > a:
                    I += prim(b) - prim(a)
            ss, cc, sc = I
            H[i] += np.array([[-KT * sc - KN * ss, -KT * cc - KN * sc], [KT * ss - KN * sc, KT * sc - KN * cc]])
    return H / dphi


def np_rho_points(job):
    """rho for a list of (system, rpm, depth) points: scipy expm per interval, W recursion, eigvals."""
    import scipy.linalg
    H, pts = job
    kk = H.shape[0]
    out = []
    for (f, z, k, d, rpm, depth) in pts:
        w = 2 * math.pi * f
        m = k / w ** 2
        Dm = np.stack([np.cos(np.deg2rad(d)), np.sin(np.deg2rad(d))])       # [2, n]
        n = 2
        S = w
        A0 = np.zeros((4, 4))
        A0[:2, 2:] = np.diag(S)
        A0[2:, :2] = -np.diag(k / m) / S[None, :]
        A0[2:, 2:] = -np.diag(2 * z * w)
        dt = 60.0 / (rpm * TEETH) / kk
        dim = 4 + kk * n
        W = np.eye(4, dim)
        pos = []
        for i in range(kk):
            G = Dm.T @ H[i] @ Dm
            aE = depth * 1e-3 * (G / m[:, None]) / S[None, :]
            A = A0.copy()
            A[2:, :2] += aE
            aug = np.zeros((8, 8))
            aug[:4, :4] = A
            aug[2:4, 4:6] = -aE
            aug[4:6, 6:8] = np.eye(2)
            X = scipy.linalg.expm(aug * dt)
            P, I0, I1 = X[:4, :4], X[:4, 4:6], X[:4, 6:8]
            R1 = I1 / dt
            R0 = I0 - R1
            pos.append(W[:n].copy())
            Wn = P @ W
            j0, j1 = kk - i, kk - i - 1
            c0 = 4 + (j0 - 1) * n
            c1 = 0 if j1 == 0 else 4 + (j1 - 1) * n
            Wn[:, c0:c0 + n] += R0
            Wn[:, c1:c1 + n] += R1
            W = Wn
        Phi = np.concatenate([W] + pos[::-1], axis=0)
        out.append(np.max(np.abs(np.linalg.eigvals(Phi))))
    return out


def run_sd(args, res, f, z, k, d, rpm, depth):
    """SD lobe diagram on the JAX device: compile on one chunk, then as many chunks as the time budget allows
    (projected from the second chunk), timed as one asynchronous stream."""
    chunk_fn = jax_sd(args, *(jnp.asarray(x, jnp.float32) for x in (f, z, k, d)), jnp.asarray(rpm),
                      jnp.asarray(depth))
    n = args.systems * args.speeds * args.depths
    c = min(args.chunk, n)
    n_chunks = -(-n // c)
    idx = lambda j: jnp.arange(j * c, (j + 1) * c, dtype=jnp.int32) % n   # noqa: E731
    t0 = time.perf_counter()
    first = np.asarray(jax.block_until_ready(chunk_fn(idx(0))))
    res["sd_compile_plus_first_chunk_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(chunk_fn(idx(min(1, n_chunks - 1))))
    t_chunk = time.perf_counter() - t0
    use = max(1, min(n_chunks, int(args.budget_s / max(t_chunk, 1e-9))))
    t0 = time.perf_counter()
    outs = [chunk_fn(idx(j)) for j in range(use)]
    jax.block_until_ready(outs)
    t = time.perf_counter() - t0
    pts = use * c
    flop = sd_flop_per_point(2, args.intervals, args.n_square)
    res.update(sd_points_grid=n, sd_chunk=c, sd_chunks_timed=use, sd_points_timed=pts, sd_jax_s=t,
               sd_jax_points_per_s=pts / t, sd_flop_per_point=flop, sd_tflops=pts * flop / t / 1e12,
               sd_grid_projected_s=n / (pts / t))
    print(f"SD  JAX   {pts} points ({use}/{n_chunks} chunks of {c}) in {t:.3f} s: {pts / t:.3g} points/s, "
          f"{pts * flop / t / 1e12:.3g} Tflop/s at {flop / 1e6:.1f} Mflop/point; the {n}-point grid: "
          f"{n / (pts / t):.1f} s ({res['device']})", flush=True)
    return first


def run_numpy(args, res, f, z, k, d, rpm, depth, rho_jax):
    """The same points (the first chunk's) in numpy/scipy on a process pool: rounds of points (sized from a
    serial probe) until the time budget is spent."""
    H = np_interval_h(args.immersion, args.intervals)
    n = min(len(rho_jax), args.systems * args.speeds * args.depths)

    def pt(i):
        si, ri, di = i // (args.speeds * args.depths), (i // args.depths) % args.speeds, i % args.depths
        return (f[si], z[si], k[si], d[si], float(rpm[ri]), float(depth[di]))

    np_rho_points((H, [pt(0)]))                                      # imports, first-call costs
    t0 = time.perf_counter()
    np_rho_points((H, [pt(0), pt(1)]))
    per_point = (time.perf_counter() - t0) / 2
    W = max(1, args.workers)
    cap = int(min(n, args.numpy_max))
    per_round = max(1, int(args.numpy_budget_s / (5 * per_point)))   # points per worker per round (~5 rounds)
    rho_np = []
    # one single-threaded BLAS per worker (one worker per core; the spawned children read this at import),
    # and no accelerator in the workers (they import this module, hence jax, but compute with numpy only)
    child_env = {**{v: "1" for v in _BLAS_THREADS}, "JAX_PLATFORMS": "cpu"}
    saved = {v: os.environ.get(v) for v in child_env}
    os.environ.update(child_env)
    with ProcessPoolExecutor(W, mp_context=multiprocessing.get_context("spawn")) as ex:   # no fork of a live device
        list(ex.map(np_rho_points, [(H, [pt(0)])] * W))              # start and warm the workers
        t0 = time.perf_counter()
        while len(rho_np) < cap and time.perf_counter() - t0 < args.numpy_budget_s:
            lo = len(rho_np)
            hi = min(cap, lo + W * per_round)
            pts = [pt(i) for i in range(lo, hi)]
            parts = list(ex.map(np_rho_points, [(H, pts[j::W]) for j in range(W)]))
            got = np.empty(hi - lo)
            for j in range(W):
                got[j::W] = parts[j]
            rho_np.extend(got.tolist())
        tn = time.perf_counter() - t0
    for v, x in saved.items():
        if x is None:
            os.environ.pop(v, None)
        else:
            os.environ[v] = x
    m = len(rho_np)
    rho_np = np.asarray(rho_np)
    diff = float(np.max(np.abs(rho_np - rho_jax[:m]) / rho_np))
    res.update(sd_numpy_points=m, sd_numpy_s=tn, sd_numpy_points_per_s=m / tn, sd_numpy_serial_s_per_point=per_point,
               sd_workers=W, sd_speedup=res["sd_jax_points_per_s"] / (m / tn), sd_max_rel_diff=diff)
    print(f"SD  numpy {m} points in {tn:.3f} s on {W} processes: {m / tn:.3g} points/s; speedup "
          f"{res['sd_speedup']:.1f}x; max rel diff of rho (float32 JAX vs float64 numpy) {diff:.2e}", flush=True)


def run_zoa(args, res):
    fz, zz, kz, dz = (jnp.asarray(x, jnp.float32) for x in make_systems(args.zoa_systems, seed=1))
    zr = jnp.asarray(np.linspace(3000, 30000, args.zoa_speeds), jnp.float32)
    runz = jax_zoa(args, fz, zz, kz, dz, zr)
    nz = args.zoa_systems * args.zoa_cuts * args.zoa_speeds
    t0 = time.perf_counter()
    crit = np.asarray(jax.block_until_ready(runz()))
    res["zoa_compile_plus_first_s"] = time.perf_counter() - t0
    tz = timed(runz, args.repeats, warm=False)
    res.update(zoa_depths=nz, zoa_s=tz, zoa_depths_per_s=nz / tz, zoa_finite_fraction=float(np.isfinite(crit).mean()))
    if args.profile:
        res["zoa_profile_trace"] = profiling.profile_call(runz, os.path.join(args.profile, "zoa"))
    print(f"ZOA JAX   {nz} critical depths in {tz:.3f} s: {nz / tz:.3g} /s (n_freq {args.n_freq}, "
          f"{args.zoa_systems} systems x {args.zoa_cuts} cuts prepared in the timed call)", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--systems", type=int, default=4)
    ap.add_argument("--speeds", type=int, default=16)
    ap.add_argument("--depths", type=int, default=8)
    ap.add_argument("--intervals", type=int, default=40)
    ap.add_argument("--n-square", type=int, default=12)
    ap.add_argument("--immersion", type=float, default=0.5)
    ap.add_argument("--chunk", type=int, default=256)
    ap.add_argument("--budget-s", type=float, default=20.0, help="SD JAX timing: at most this long (chunks)")
    ap.add_argument("--numpy-max", type=int, default=100000)
    ap.add_argument("--numpy-budget-s", type=float, default=10.0, help="numpy baseline: about this long")
    ap.add_argument("--zoa-systems", type=int, default=16)
    ap.add_argument("--zoa-cuts", type=int, default=4)
    ap.add_argument("--zoa-speeds", type=int, default=64)
    ap.add_argument("--n-freq", type=int, default=512)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    ap.add_argument("--skip", type=str, default="", help="comma list of parts to skip: sd, numpy, zoa")
    ap.add_argument("--out", type=str, default="")
    ap.add_argument("--profile", default="", help="folder: a profiler trace of one ZOA call (bench/profile_summary.py)")
    args = ap.parse_args(argv)
    skip = set(filter(None, args.skip.split(",")))

    res = {"device": str(jax.devices()[0]), "jax": jax.__version__, "numpy": np.__version__,
           "platform": platform.platform(), "cpu_count": os.cpu_count(), "args": vars(args)}
    t_all = time.perf_counter()
    f, z, k, d = make_systems(args.systems)
    rpm = np.linspace(5000, 25000, args.speeds).astype(np.float32)
    depth = np.linspace(0.05, 5.0, args.depths).astype(np.float32)

    def save():   # after every part: a run cut short keeps what it measured
        res["total_s"] = time.perf_counter() - t_all
        if args.out:
            Path(args.out).write_text(json.dumps(res, indent=2))

    if "sd" not in skip:
        rho_jax = run_sd(args, res, f, z, k, d, rpm, depth)
        save()
        if "numpy" not in skip:
            run_numpy(args, res, f, z, k, d, rpm, depth, rho_jax)
            save()
    if "zoa" not in skip:
        run_zoa(args, res)
    save()
    print(f"total {res['total_s']:.1f} s", flush=True)
    return res


if __name__ == "__main__":
    main()
