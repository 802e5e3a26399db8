"""Chatter benchmark: Eq. 12 criterion configurations per second (posture x cut, each with the exact worst
case over the tooth angle and the exact critical depth) and rigorous eigen checks per second (posture x cut
systems), JAX (this machine's default device) against the same maths in numpy on all CPU cores (thread
pool over posture chunks), timed in one run.

    python bench/bench_chatter.py                       # small CPU defaults
    python bench/bench_chatter.py --sizes 1024x1024,4096x4096 --eig-sizes 1024x1024,4096x4096 --out gpu.json

Sizes are PxC (postures x cutting parameter sets). Timing: one warm-up call (compile), then the median of
--repeats calls, each ended by block_until_ready. The JAX eigen check runs in lax.map blocks of about
--eig-block-systems systems (postures per block = that / C). The numpy baselines run on a subsample of the
postures (at most --numpy-max criterion configurations, --numpy-eig-max eigen systems): their rate is per
configuration / system, so it is extrapolated to the full size, and the JSON says so
(numpy_extrapolated = true, numpy_P = the postures it ran).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import profiling  # bench/profiling.py: bench/ is on sys.path when a script of it runs
from sweep_models.chatter import grid, robot


# ---------------------------------------------------------------- inputs
def make_inputs(P, C, seed=0):
    rng = np.random.default_rng(seed)
    q = np.c_[rng.uniform(-60, 60, P), rng.uniform(0, 40, P), rng.uniform(0, 40, P), rng.uniform(-40, 40, P),
              rng.uniform(20, 80, P), rng.uniform(-90, 90, P)].astype(np.float32)
    cut = dict(teeth=rng.integers(2, 5, C).astype(np.int32), feed_per_tooth_mm=rng.uniform(0.05, 0.2, C),
               immersion=rng.uniform(0.1, 1.0, C), k_tc=np.full(C, 767.0), k_rc=np.full(C, 168.8),
               k_ac=np.full(C, 222.0))
    cut = {k: (v if v.dtype == np.int32 else v.astype(np.float32)) for k, v in cut.items()}
    depth = rng.uniform(0.5, 8.0, C).astype(np.float32)
    feed = rng.uniform(0, 360, C).astype(np.float32)
    return q, cut, depth, feed


FIRST_CALL_S = {}


def timed(fn, repeats, key=None):
    """Median of `repeats` calls after a warm-up call (whose time, compile included, goes to FIRST_CALL_S)."""
    t0 = time.perf_counter()
    out = fn()
    jax.block_until_ready(out)
    if key is not None:
        FIRST_CALL_S[key] = time.perf_counter() - t0
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def timed_np(fn, repeats):
    fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


# ---------------------------------------------------------------- numpy baseline (same maths)
def np_cuts(cut, up, max_teeth=16):
    """Per cut: the exact pieces (models/chatter/exact.py) and the closed-form means, in numpy float32."""
    teeth = cut["teeth"].astype(np.float32)
    kt, kr, ka = (cut[k].astype(np.float32) * np.float32(1e6) for k in ("k_tc", "k_rc", "k_ac"))
    fz = cut["feed_per_tooth_mm"].astype(np.float32) * np.float32(1e-3)
    w = np.arccos(np.clip(1 - 2 * cut["immersion"], -1, 1)).astype(np.float32)
    e0, e1 = (np.zeros_like(w), w) if up else (np.float32(np.pi) - w, np.full_like(w, np.pi))
    period = np.float32(2 * np.pi) / teeth
    e = np.mod(e0, period)
    L1 = np.mod(e1 - e0, period)
    phi_a = np.stack([e, e + L1], 1)                                                   # [C,2]
    phi_b = np.stack([e + L1, e + period], 1)
    valid = (phi_b - phi_a) > 1e-5
    j = np.arange(max_teeth, dtype=np.float32)
    delta = np.float32(2 * np.pi) * j[None] / teeth[:, None]                          # [C,J]
    phj = np.mod(0.5 * (phi_a + phi_b)[:, :, None] + delta[:, None, :], np.float32(2 * np.pi))   # [C,2,J]
    g = ((phj >= e0[:, None, None]) & (phj < e1[:, None, None]) & (j < teeth[:, None, None])).astype(np.float32)
    n = g.sum(-1)                                                                      # [C,2]
    k = np.array([2.0, 2.0, 1.0], np.float32)
    Ck = np.einsum("cij,rcj->rci", g, np.cos(k[:, None, None] * delta[None]))          # [3,C,2]
    Sk = np.einsum("cij,rcj->rci", g, np.sin(k[:, None, None] * delta[None]))
    h, z = np.float32(0.5), np.zeros_like(kt)
    sin_part = np.stack([np.stack([-h * kr, h * kr, -h * kt], -1), np.stack([h * kt, -h * kt, -h * kr], -1),
                         np.stack([z, z, ka], -1)], 0)                                 # [3,C,3]
    cos_part = np.stack([np.stack([-h * kt, -h * kt, -h * kr], -1), np.stack([-h * kr, -h * kr, h * kt], -1),
                         np.stack([z, ka, z], -1)], 0)

    def summed(t):                                                                     # -> [C,3,2,3]
        a0, ac, as_ = t[..., 0:1], t[..., 1:2], t[..., 2:3]
        out = np.stack([n[None] * a0, ac * Ck + as_ * Sk, as_ * Ck - ac * Sk], -1)     # [3,C,2,3]
        return np.ascontiguousarray(np.swapaxes(out, 0, 1))

    d = e1 - e0
    s2 = np.sin(2 * e1) - np.sin(2 * e0)
    iss, icc = 0.5 * d - 0.25 * s2, 0.5 * d + 0.25 * s2
    isc = 0.5 * (np.sin(e1) ** 2 - np.sin(e0) ** 2)
    i_s, i_c = np.cos(e0) - np.cos(e1), np.sin(e1) - np.sin(e0)
    nn = teeth / (2 * np.pi)
    B1m = np.zeros((len(teeth), 3, 3), np.float32)
    B1m[:, 0, 0], B1m[:, 0, 1] = -kt * isc - kr * iss, -kt * icc - kr * isc
    B1m[:, 1, 0], B1m[:, 1, 1] = kt * iss - kr * isc, kt * isc - kr * icc
    B1m[:, 2, 0], B1m[:, 2, 1] = ka * i_s, ka * i_c
    B1m *= nn[:, None, None]
    f = fz[:, None] * B1m[:, :, 0]
    B0m = np.zeros_like(B1m)
    B0m[:, :, 2] = -f
    pieces = dict(b1x=summed(sin_part), b1y=summed(cos_part), phi_a=phi_a, phi_b=phi_b, valid=valid, fz=fz)
    return pieces, B0m, B1m, f.astype(np.float32)


def np_rot(feed_deg):
    t = np.deg2rad(feed_deg)
    R = np.zeros((len(t), 3, 3), np.float32)
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = np.cos(t), -np.sin(t), np.sin(t), np.cos(t), 1
    return R


def _np_val(c, u):
    return c[..., 0:1] + c[..., 1:2] * np.cos(u) + c[..., 2:3] * np.sin(u)


def np_criterion_block(K, M, V, w2, cuts, depth, feed, thr=0.1):
    """Eq. 12 ('mode' ratios, 'premise' signs, exact over the tooth angle) for a block of postures x all
    cuts: margin_min, depth_lim_mm (the numpy transcription of models/chatter/exact.py)."""
    pc, _, _, f = cuts
    R = np_rot(feed)
    Kc = np.einsum("cji,pjk,ckl->pcil", R, K, R, optimize=True)
    Mc = np.einsum("cji,pjk,ckl->pcil", R, M, R, optimize=True)
    Vc = np.einsum("cji,pjk->pcik", R, V, optimize=True)
    proj = np.einsum("ci,pcik->pck", f, Vc)
    kbest = np.argmax(proj**2 / w2[:, None, :], axis=-1)
    A = np.take_along_axis(Vc, kbest[:, :, None, None], axis=3)[..., 0]
    A /= np.linalg.norm(A, axis=-1, keepdims=True)
    A *= np.where(np.einsum("pci,ci->pc", A, f) >= 0, 1.0, -1.0)[..., None]
    s = np.where(np.einsum("pcij,pcj->pci", Mc, A) >= 0, 1.0, -1.0).astype(np.float32)
    KA = np.einsum("pcij,pcj->pci", Kc, A)
    b1x, b1y = pc["b1x"][None], pc["b1y"][None]                              # [1,C,3,2,3]
    alpha = b1x * (pc["fz"][None, :, None, None, None] * A[:, :, 2, None, None, None])
    alpha[..., 0] += KA[..., None]
    alpha *= s[..., None, None]
    beta = s[..., None, None] * (A[:, :, 0, None, None, None] * b1x + A[:, :, 1, None, None, None] * b1y)
    k = np.array([2.0, 2.0, 1.0], np.float32)[None, None, :, None]
    ua, ub = k * pc["phi_a"][None, :, None, :], k * pc["phi_b"][None, :, None, :]      # [1,C,3,2]
    use = pc["valid"][None, :, None, :]
    two_pi = np.float32(2 * np.pi)
    after = lambda u0: ua + np.mod(u0 - ua, two_pi)  # noqa: E731

    def cmin(c):
        um = after(np.arctan2(c[..., 2], c[..., 1]) + np.float32(np.pi))
        cand = np.stack([ua + 0 * um, ub + 0 * um, um, um + two_pi], -1)
        ins = (cand >= ua[..., None]) & (cand <= ub[..., None])
        return np.where(ins, _np_val(c, cand), np.inf).min(-1)                   # [P,C,3,2]

    c = alpha - (depth * 1e-3)[None, :, None, None, None] * beta
    active = (np.abs(A) >= thr)[..., None] & use
    worst = np.where(active, cmin(c), np.inf).min(axis=(2, 3))
    amin = np.where(active, cmin(alpha), np.inf).min(axis=(2, 3))
    a0, a1, a2 = alpha[..., 0], alpha[..., 1], alpha[..., 2]
    c0, c1, c2 = beta[..., 0], beta[..., 1], beta[..., 2]
    p, q, r = a0 * c1 - a1 * c0, a2 * c0 - a0 * c2, a2 * c1 - a1 * c2
    rho = np.sqrt(p * p + q * q)
    th = np.arctan2(q, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        wv = np.arcsin(np.clip(-r / np.where(rho > 0, rho, 1.0), -1.0, 1.0))
        r1, r2 = after(wv - th), after(np.float32(np.pi) - wv - th)
        cand = np.stack([ua + 0 * r1, ub + 0 * r1, r1, r1 + two_pi, r2, r2 + two_pi], -1)
        ins = (cand >= ua[..., None]) & (cand <= ub[..., None]) & active[..., None]
        av, bv = _np_val(alpha, cand), _np_val(beta, cand)
        ratio = np.where(ins, bv / np.where(av > 0, av, 1.0), -np.inf).max(axis=(2, 3, 4))
        lim = np.where(amin <= 0, 0.0, np.where(ratio > 0, 1.0 / np.where(ratio > 0, ratio, 1.0), np.inf)) * 1e3
    return worst, lim


def np_eig_block(K, M, Cd, cuts, depth, feed):
    _, B0m, B1m, _ = cuts
    R = np_rot(feed)
    rot = lambda X: np.einsum("cji,pjk,ckl->pcil", R, X, R, optimize=True)  # noqa: E731
    Kc, Mc, Cc = rot(K), rot(M), rot(Cd)
    Ks = Kc - (B0m + (depth * 1e-3)[:, None, None] * B1m)[None]
    Minv = np.linalg.inv(Mc)
    n = Kc.shape[:2]
    top = np.concatenate([np.zeros(n + (3, 3), np.float32), np.broadcast_to(np.eye(3, dtype=np.float32), n + (3, 3))], -1)
    bot = np.concatenate([-Minv @ Ks, -Minv @ Cc], -1)
    ev = np.linalg.eigvals(np.concatenate([top, bot], -2))
    return ev.real.max(-1)


def threaded(fn, arrays, P, workers):
    chunk = max(1, math.ceil(P / (4 * workers)))
    idx = [slice(i, min(P, i + chunk)) for i in range(0, P, chunk)]
    with ThreadPoolExecutor(workers) as ex:
        return list(ex.map(lambda sl: fn(*(a[sl] for a in arrays)), idx))


# ---------------------------------------------------------------- main
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="64x64,256x128", help="criterion sizes PxC, comma separated")
    ap.add_argument("--eig-sizes", default="64x64,256x128", help="eigen-check sizes PxC")
    ap.add_argument("--block", type=int, default=256, help="postures per lax.map block of the criterion")
    ap.add_argument("--eig-block-systems", type=float, default=2**20,
                    help="eigen systems per lax.map block (postures per block = this / C)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--numpy-max", type=float, default=2e5, help="numpy criterion configurations per timing")
    ap.add_argument("--numpy-eig-max", type=float, default=2e4, help="numpy eigen systems per timing")
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    ap.add_argument("--out", default=None, help="write results as JSON")
    ap.add_argument("--profile", default="", help="folder: a profiler trace of one call of each kind at the "
                    "largest size (bench/profile_summary.py reads it)")
    args = ap.parse_args(argv)
    dev = jax.devices()[0]
    info = dict(jax=jax.__version__, device=str(dev), platform=dev.platform, cpu_count=os.cpu_count(),
                machine=platform.machine(), numpy=np.__version__, repeats=args.repeats, dtype="float32",
                deformation="mode", eq12_sign="premise", criterion="exact worst case over the tooth angle",
                eig="routh-hurwitz + bisection (24), tooth-period-mean cutting stiffness",
                numpy_eig="numpy.linalg.eigvals of the 6x6 state matrix")
    results = []
    crit = jax.jit(lambda p, c, d, f: grid.criterion_grid(p, c, d, f, block=args.block))
    cuts_fn = jax.jit(lambda c: grid.cuts(c, 4, False))
    post_fn = jax.jit(lambda q: grid.postures_joints(robot.KR500, q))

    def parse(s):
        return [tuple(int(x) for x in t.lower().split("x")) for t in s.split(",") if t]

    for kind, sizes in (("criterion", parse(args.sizes)), ("eig", parse(args.eig_sizes))):
        for P, C in sizes:
            q, cut, depth, feed = make_inputs(P, C)
            t_post, post = timed(lambda: post_fn(jnp.asarray(q)), args.repeats)
            jcut = {k: jnp.asarray(v) for k, v in cut.items()}
            jd, jf = jnp.asarray(depth), jnp.asarray(feed)
            ncuts = np_cuts(cut, False)
            units = P * C
            if kind == "criterion":
                block = args.block
                t_jax, out = timed(lambda: crit(post, cuts_fn(jcut), jd, jf), args.repeats, (kind, P, C))
                Pn = int(max(1, min(P, args.numpy_max // C)))
            else:
                block = int(max(1, min(P, args.eig_block_systems // C)))
                eig = jax.jit(lambda p, c, d, f: grid.eig_grid(p, c, d, f, block=block))
                t_jax, out = timed(lambda: eig(post, cuts_fn(jcut), jd, jf), args.repeats, (kind, P, C))
                Pn = int(max(1, min(P, args.numpy_eig_max // C)))
            K, M, Cd, V, w2 = (np.asarray(x)[:Pn] for x in (post.K, post.M, post.C, post.V, post.w2))
            if kind == "criterion":
                fn = lambda: threaded(lambda K_, M_, V_, w_: np_criterion_block(K_, M_, V_, w_, ncuts, depth, feed),  # noqa: E731
                                      (K, M, V, w2), Pn, args.workers)
                got = fn()
                ref = np.concatenate([g[0] for g in got])
                jx = np.asarray(out["margin_min"])[:Pn]
                check = float(np.nanmax(np.abs(ref - jx) / np.maximum(np.abs(K).max(axis=(1, 2))[:, None], 1)))
            else:
                fn = lambda: threaded(lambda K_, M_, C_: np_eig_block(K_, M_, C_, ncuts, depth, feed),  # noqa: E731
                                      (K, M, Cd), Pn, args.workers)
                ref = np.concatenate(fn())
                jx = np.asarray(out[1])[:Pn]
                check = float(np.nanmax(np.abs(ref - jx)))
            t_np = timed_np(fn, max(1, args.repeats // 2))
            units_np = Pn * C
            r = dict(kind=kind, P=P, C=C, units=units, block_postures=block, jax_s=t_jax, jax_per_s=units / t_jax,
                     jax_first_call_s=FIRST_CALL_S[(kind, P, C)],
                     posture_prep_s=t_post, postures_per_s_prep=P / t_post,
                     numpy_P=Pn, numpy_units=units_np, numpy_s=t_np, numpy_per_s=units_np / t_np,
                     numpy_extrapolated=Pn < P, numpy_s_extrapolated_full=t_np * units / units_np,
                     speedup=(units / t_jax) / (units_np / t_np), max_abs_diff=check)
            results.append(r)
            if args.profile and (P, C) == max(sizes, key=lambda s: s[0] * s[1]):
                call = (lambda: crit(post, cuts_fn(jcut), jd, jf)) if kind == "criterion" else \
                    (lambda: eig(post, cuts_fn(jcut), jd, jf))
                r["profile_trace"] = profiling.profile_call(call, os.path.join(args.profile, kind))
            unit = "criterion configs" if kind == "criterion" else "eigen checks"
            ext = " (numpy rate from a subsample, extrapolated)" if Pn < P else ""
            print(f"{kind:9s} P={P:6d} C={C:5d}: jax {r['jax_per_s']:.3e} {unit}/s ({t_jax:.3f} s)  numpy "
                  f"{r['numpy_per_s']:.3e}/s (P={Pn}){ext}  x{r['speedup']:.1f}  diff {check:.2e}  "
                  f"posture prep {r['postures_per_s_prep']:.2e}/s", flush=True)
    print(f"\n{info['device']} ({info['platform']}), jax {info['jax']}, numpy on {args.workers} threads")
    print(f"{'kind':9s} {'P':>6s} {'C':>5s} {'jax /s':>10s} {'jax s':>8s} {'numpy /s':>10s} {'speedup':>8s}")
    for r in results:
        star = "*" if r["numpy_extrapolated"] else ""
        print(f"{r['kind']:9s} {r['P']:6d} {r['C']:5d} {r['jax_per_s']:10.3e} {r['jax_s']:8.3f} "
              f"{r['numpy_per_s']:10.3e}{star} {r['speedup']:8.1f}")
    print("* numpy rate measured on a subsample of the postures (numpy_P) and extrapolated")
    if args.out:
        Path(args.out).write_text(json.dumps(dict(info=info, results=results), indent=2))
    return results


if __name__ == "__main__":
    main()
