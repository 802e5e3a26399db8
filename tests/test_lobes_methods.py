"""The lobes methods against independent slow references written here (numpy / scipy, plain loops).

References:
  * plain-loop first-order semi-discretisation in the unscaled state [p, p'] with scipy's expm of an
    augmented block matrix and dense monodromy products (Insperger's layout), numpy.linalg.eigvals;
  * plain-loop zeroth-order semi-discretisation exactly as in Insperger & Stepan's published milling
    example (numerical quadrature of h_i, R = (e^{A dt} - I) A^-1 B split 1/2 - 1/2), fine k: an independent
    method for the physics (both converge to the DDE's boundary);
  * the textbook ZOA (Altintas): directional factors alpha_xx..alpha_yy, a0 L^2 + a1 L + 1 = 0,
    a_lim = -2 pi L_R (1 + kappa^2) / (N K_t), eps = pi - 2 atan(kappa), Omega = 60 w / (N (eps + 2 k pi)),
    parametric lobes on a 0.25 Hz grid.
Benchmark: Insperger & Stepan, 2 teeth, K_t 6e8, K_n 2e8 N/m^2, 922 Hz, zeta 0.011, m 0.03993 kg, down
milling, a/D = 1 and 0.05, 5000-25000 rpm.
"""
from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from jax import enable_x64

from sweep_models.lobes import critical, cutting, sd, spectral, system, zoa

KT, KN, FN, ZETA, MASS, TEETH = 6e8, 2e8, 922.0, 0.011, 0.03993, 2
W0 = 2 * math.pi * FN
K_MODAL = MASS * W0 ** 2


# ------------------------------------------------------------------ references (numpy, plain loops)
def ref_engagement(aD, down=True):
    return (math.acos(2 * aD - 1), math.pi) if down else (0.0, math.acos(1 - 2 * aD))


def ref_h(aD, k, intk=200, down=True):
    """Interval means of the 2x2 cutting matrix H (force = a H (r - r_T)), midpoint quadrature."""
    st, ex = ref_engagement(aD, down)
    dphi = 2 * math.pi / TEETH / k
    q = (np.arange(intk) + 0.5) / intk
    H = np.zeros((k, 2, 2))
    for i in range(k):
        for j in range(TEETH):
            phi = ((i + q) * dphi + j * 2 * math.pi / TEETH) % (2 * math.pi)
            g = (st <= phi) & (phi <= ex)
            s, c = np.sin(phi) * g, np.cos(phi) * g
            u = np.stack([-KT * c - KN * s, KT * s - KN * c])           # [2, intk]
            H[i] += u @ np.stack([s, c]).T / intk
    return H


def ref_monodromy_sd1(M, C, K, H, depth, T):
    """First-order SD, unscaled state [p, p'], plain loops; returns the dense monodromy matrix."""
    n = M.shape[0]
    k = H.shape[0]
    ns = 2 * n
    dim = ns + k * n
    dt = T / k
    Minv = np.linalg.inv(M)
    Phi = np.eye(dim)
    for i in range(k):
        A = np.zeros((ns, ns))
        A[:n, n:] = np.eye(n)
        A[n:, :n] = -Minv @ K + depth * Minv @ H[i][:n, :n]
        A[n:, n:] = -Minv @ C
        B = np.zeros((ns, n))
        B[n:, :] = -depth * Minv @ H[i][:n, :n]
        aug = np.zeros((ns + 2 * n, ns + 2 * n))
        aug[:ns, :ns] = A
        aug[:ns, ns:ns + n] = B
        aug[ns:ns + n, ns + n:] = np.eye(n)
        X = scipy.linalg.expm(aug * dt)
        P, I0, I1 = X[:ns, :ns], X[:ns, ns:ns + n], X[:ns, ns + n:]
        R1 = I1 / dt
        R0 = I0 - R1
        G = np.zeros((dim, dim))
        G[:ns, :ns] = P
        # state [y_i, q_{i-1}, ..., q_{i-k}]: block j (1..k) at ns + (j-1) n
        G[:ns, ns + (k - 1) * n:] += R0                       # q_{i-k}
        if k >= 2:
            G[:ns, ns + (k - 2) * n: ns + (k - 1) * n] += R1  # q_{i-k+1}
        else:
            G[:ns, :n] += R1
        G[ns:ns + n, :n] = np.eye(n)                          # q_i = position of y_i
        for j in range(2, k + 1):
            G[ns + (j - 1) * n: ns + j * n, ns + (j - 2) * n: ns + (j - 1) * n] = np.eye(n)
        Phi = G @ Phi
    return Phi


@functools.lru_cache(maxsize=None)
def ref_h_sd0(aD, k, down=True):
    """h_i of the published zeroth-order SD example (Insperger & Stepan): right-endpoint quadrature."""
    st, ex = ref_engagement(aD, down)
    h = np.zeros(k)
    dtr = 2 * math.pi / TEETH / k
    intk = 20
    for i in range(k):
        for j in range(TEETH):
            for q in range(1, intk + 1):
                fi = i * dtr + j * 2 * math.pi / TEETH + q * dtr / intk
                g = 1.0 if st <= fi % (2 * math.pi) <= ex else 0.0
                h[i] += g * (KT * math.cos(fi) + KN * math.sin(fi)) * math.sin(fi) / intk
    return h


def ref_rho_sd0(aD, rpm, depth, k, down=True):
    """Zeroth-order SD of the published 1-DOF example (Insperger & Stepan), plain loops. The published code
    multiplies the dense (k+2) x (k+2) map D_i each step; here the same product is applied row-wise (D_i is
    the 2 x 2 P_i block, the R_i / 2 delay columns and a shift), O(k) per step instead of O(k^3)."""
    h = ref_h_sd0(aD, k, down)
    tau = 60 / rpm / TEETH
    dt = tau / k
    Fi = np.eye(k + 2)
    for i in range(k):
        A = np.array([[0, 1], [-W0 ** 2 - h[i] * depth / MASS, -2 * ZETA * W0]])
        B = np.array([[0, 0], [h[i] * depth / MASS, 0]])
        P = scipy.linalg.expm(A * dt)
        R = (P - np.eye(2)) @ np.linalg.inv(A) @ B
        new = np.empty_like(Fi)
        new[:2] = P @ Fi[:2] + 0.5 * np.outer(R[:, 0], Fi[k] + Fi[k + 1])
        new[2] = Fi[0]                  # x_i enters the delay chain
        new[3:] = Fi[2:k + 1]           # shift
        Fi = new
    return np.max(np.abs(np.linalg.eigvals(Fi)))


def ref_critical(rho_fn, dmax, n_scan=40, n_bis=30):
    grid = np.linspace(dmax / n_scan, dmax, n_scan)
    j = next((i for i, a in enumerate(grid) if rho_fn(a) >= 1), None)
    if j is None:
        return math.inf
    lo, hi = (grid[j - 1] if j else 0.0), grid[j]
    for _ in range(n_bis):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if rho_fn(mid) >= 1 else (mid, hi)
    return 0.5 * (lo + hi)


def ref_zoa_textbook(aD, rpm, kx, ky, wx, wy, zx, zy, down=True, df_hz=0.25):
    """Critical depth at rpm from the textbook parametric lobes (x, y modes, no cross FRF)."""
    st, ex = ref_engagement(aD, down)
    kr = KN / KT

    def prim(p):
        return np.array([np.cos(2 * p) - 2 * kr * p + kr * np.sin(2 * p),
                         -np.sin(2 * p) - 2 * p + kr * np.cos(2 * p),
                         -np.sin(2 * p) + 2 * p + kr * np.cos(2 * p),
                         -np.cos(2 * p) - 2 * kr * p - kr * np.sin(2 * p)]) * 0.5

    axx, axy, ayx, ayy = prim(ex) - prim(st)
    w = 2 * math.pi * np.arange(600.0, 1600.0, df_hz)
    fx = 1 / (kx * (1 - (w / wx) ** 2 + 2j * zx * w / wx))
    fy = 1 / (ky * (1 - (w / wy) ** 2 + 2j * zy * w / wy))
    a0 = fx * fy * (axx * ayy - axy * ayx)
    a1 = axx * fx + ayy * fy
    best = math.inf
    for sgn in (1, -1):
        lam = np.where(np.abs(a0) > 1e-30, (-a1 + sgn * np.sqrt(a1 * a1 - 4 * a0 + 0j)) / (2 * a0 + 1e-300),
                       -1 / a1)
        kap = lam.imag / lam.real
        alim = -2 * math.pi / (TEETH * KT) * lam.real * (1 + kap ** 2)
        eps = math.pi - 2 * np.arctan(kap)
        for lobe in range(0, 60):
            omega = 60 * w / (TEETH * (eps + 2 * lobe * math.pi))
            s = omega - rpm
            idx = np.nonzero((s[:-1] * s[1:] < 0) & (alim[:-1] > 0) & (alim[1:] > 0))[0]
            for i in idx:
                t = s[i] / (s[i] - s[i + 1])
                best = min(best, (1 - t) * alim[i] + t * alim[i + 1])
    return best


# ------------------------------------------------------------------ the JAX implementation
def benchmark_dyn(n_dof, dtype):
    dirs = system.direction(jnp.array([0.0, 90.0][:n_dof], dtype), jnp.zeros(n_dof, dtype))
    return system.from_modes(jnp.full(n_dof, FN, dtype), jnp.full(n_dof, ZETA, dtype),
                             jnp.full(n_dof, K_MODAL, dtype), dirs)


def jax_parts(aD, n_dof, k, dtype, down=True):
    """(dynamics, A0, per-interval coupling E, mean cutting matrix) of the benchmark, 1 or 2 (twin) DOF."""
    return _parts(jnp.asarray(aD, dtype), n_dof, k, dtype, down)


@functools.partial(jax.jit, static_argnums=(1, 2, 3, 4))
def _parts(aD, n_dof, k, dtype, down):
    e0, e1 = cutting.engagement(aD, up=not down)
    Hi = cutting.interval_matrices(jnp.int32(TEETH), e0, e1, KT, KN, 0.0, k)
    Hm = cutting.mean_matrix(jnp.int32(TEETH), e0, e1, KT, KN, 0.0)
    dyn = benchmark_dyn(n_dof, dtype)
    A0, Minv = system.state_matrix(dyn)
    return dyn, A0, system.coupling(dyn, Minv, Hi), Hm


K_CI = 12   # intervals of every CI-sized check: one compiled shape per dtype (2 DOF)


@jax.jit
def sd_dom(A0, E, depth, dt):
    """(monodromy, its dominant multiplier, exponentials in range) exactly as the model computes them."""
    Phi, ok = sd.monodromy(A0, E, depth, dt)
    return Phi, spectral.dominant(Phi, 12, block=2 * E.shape[1]), ok


_JIT_RHO = jax.jit(lambda A0, E, depth, rpm: spectral.dominant(
    sd.monodromy(A0, E, depth, 60.0 / (rpm * TEETH) / E.shape[0])[0]).rho)


def sd_critical(aD, n_dof, k, rpm, dmax, n_scan=40, n_bis=20):
    """Critical depth by the model's scan + bisection, the rho evaluations jitted (float64)."""
    _, A0, E, _ = jax_parts(aD, n_dof, k, jnp.float64)
    c, _ = critical.first_unstable(lambda a: (_JIT_RHO(A0, E, a, rpm), 0.0), jnp.asarray(dmax), n_scan, n_bis)
    return float(c)


zoa_prepare = jax.jit(zoa.prepare, static_argnums=2)
zoa_critical = jax.jit(zoa.critical_depth)


# ------------------------------------------------------------------ tests
def test_interval_means_match_quadrature():
    with enable_x64(True):
        for aD in (1.0, 0.05):
            e0, e1 = cutting.engagement(jnp.asarray(aD), up=False)
            Hi = np.asarray(cutting.interval_matrices(jnp.int32(TEETH), e0, e1, KT, KN, 0.0, 40))
            ref = ref_h(aD, 40, intk=400)
            # midpoint quadrature of a step function: error <= jump x one sub-step
            assert np.max(np.abs(Hi[:, :2, :2] - ref)) < 4e8 / 400 * 2.5, aD


@pytest.mark.parametrize("aD", [1.0, 0.05])
def test_sd_matches_plain_loop_reference(aD):
    """Batched SD (scaled state, Taylor + doubling phi-functions, W_i recursion, squaring spectral radius)
    against the plain-loop reference (unscaled state, scipy expm, dense products, numpy eigvals)."""
    k = K_CI
    with enable_x64(True):
        dyn, A0, E, _ = jax_parts(aD, 2, k, jnp.float64)
        Href = np.zeros((k, 2, 2))
        e0, e1 = cutting.engagement(jnp.asarray(aD), up=False)
        Href[:] = np.asarray(cutting.interval_matrices(jnp.int32(TEETH), e0, e1, KT, KN, 0.0, k))[:, :2, :2]
        M, C, K = (np.asarray(x) for x in (dyn.M, dyn.C, dyn.K))
        for rpm, depth in ((5000.0, 0.3e-3), (12000.0, 1.0e-3), (21000.0, 2.0e-3), (25000.0, 5e-3)):
            _, dom, ok = sd_dom(A0, E, depth, 60.0 / (rpm * TEETH) / k)
            ref = ref_monodromy_sd1(M, C, K, Href, depth, 60.0 / (rpm * TEETH))
            rho_ref = np.max(np.abs(np.linalg.eigvals(ref)))
            assert bool(ok) and bool(dom.converged)
            # measured at most 1.6e-11 relative
            assert abs(float(dom.rho) - rho_ref) < 5e-11 * rho_ref, (rpm, depth, float(dom.rho), rho_ref)


def _random_monodromies(n, dtype, seed=0):
    """(Phi, dominant) of SD monodromies (twin-mode benchmark, 2 DOF, k = K_CI) at random immersions, speeds
    and depths."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        aD = float(rng.uniform(0.05, 1.0))
        rpm = float(rng.uniform(3000, 30000))
        depth = float(rng.uniform(0.02e-3, 0.3e-3))
        _, A0, E, _ = jax_parts(aD, 2, K_CI, dtype)
        Phi, d, _ = sd_dom(A0, E, jnp.asarray(depth, dtype), jnp.asarray(60.0 / (rpm * TEETH) / K_CI, dtype))
        out.append((Phi, d))
    return out


def test_spectral_radius_against_numpy_eigvals():
    """The GPU-friendly spectral radius against numpy.linalg.eigvals on 40 SD monodromies of the twin-mode
    benchmark (two complex pairs often within 0.01 % in modulus: the block Ritz step). float64: < 1e-14
    relative (measured 2.7e-15), angle < 1e-14 (measured 2.3e-15). float32 with full-precision matmuls:
    within 3 eps |Phi|_2 s / rho, a first-order perturbation bound for a backward error of 3 eps |Phi|
    (s: condition number of the dominant eigenvalue, up to 433 here; measured at most 1.23 eps |Phi| s / rho,
    max error 1.9e-4 at s = 433, < 4e-7 where s < 5)."""
    with enable_x64(True):
        for Phi, d in _random_monodromies(20, jnp.float64):
            ev = np.linalg.eigvals(np.asarray(Phi))
            r = np.max(np.abs(ev))
            assert bool(d.converged)
            assert abs(float(d.rho) - r) < 1e-14 * r, (float(d.rho), r)
            assert float(d.rho_upper) >= r * (1 - 1e-12)
            ang = np.abs(np.angle(ev[np.abs(ev) > r * (1 - 1e-9)]))
            assert np.min(np.abs(ang - float(d.angle))) < 1e-14
    eps = np.finfo(np.float32).eps
    with jax.default_matmul_precision("highest"):
        for Phi, d in _random_monodromies(20, jnp.float32, seed=1):
            P = np.asarray(Phi, np.float64)
            w, V = np.linalg.eig(P)
            i = np.argmax(np.abs(w))
            left = np.linalg.inv(V)[i]
            s = np.linalg.norm(V[:, i]) * np.linalg.norm(left) / abs(left @ V[:, i])
            r = abs(w[i])
            assert bool(d.converged)
            assert abs(float(d.rho) - r) < 3 * eps * np.linalg.norm(P, 2) * s, (float(d.rho), r, s)


def test_spectral_radius_batched_random_matrices():
    """vmapped over general random matrices with a planted dominant complex pair or real eigenvalue."""
    rng = np.random.default_rng(3)
    mats = []
    for i in range(40):
        n = 30
        lam = rng.uniform(0.0, 0.9, n)
        D = np.diag(lam)
        r, th = rng.uniform(0.5, 2.0), rng.uniform(0, math.pi)
        if i % 2:
            D[:2, :2] = r * np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
        else:
            D[0, 0] = r * (-1) ** (i // 2)
        V = rng.normal(size=(n, n))
        mats.append(V @ D @ np.linalg.inv(V))
    with enable_x64(True):
        d = jax.vmap(spectral.dominant)(jnp.asarray(np.stack(mats)))
    # the distinct moduli, largest first (a complex pair counts once)
    moduli = np.array([np.unique(np.round(np.abs(np.linalg.eigvals(m)), 12))[::-1][:2] for m in mats])
    ref = moduli[:, 0]
    err = np.abs(np.asarray(d.rho) - ref) / ref
    # The planted eigenvalue is not always the largest (r may fall below the bulk's 0.9): 6 of the 40 have
    # their two largest distinct moduli within 1 % (0.05 % to 0.62 % apart). Where they are apart, the
    # dominant one is found to 1e-8 (measured 4.0e-9 here, 2.7e-9 on another CPU). Within such a cluster
    # of a non-normal matrix the accepted Ritz value (residual < RITZ_TOL) can belong to the runner-up: on
    # one CPU all six came out within 2.7e-9, on another (AMD EPYC) two did not (2.6e-4 on the 0.05 % pair,
    # 3.2e-3 on a 0.32 % pair, i.e. the second eigenvalue); what holds is that the estimate lies in the
    # cluster, between the runner-up and the largest (the model README states this limit).
    tie = moduli[:, 1] / moduli[:, 0] > 0.99
    assert tie.sum() == 6
    assert np.all(err[~tie] < 1e-8), err[~tie].max()
    rho = np.asarray(d.rho)
    assert np.all((rho[tie] > moduli[tie, 1] * (1 - spectral.RITZ_TOL)) &
                  (rho[tie] < moduli[tie, 0] * (1 + spectral.RITZ_TOL))), (rho[tie], moduli[tie])


BENCH_TOL = 0.005   # measured |ours - reference| / reference: at most 0.15 % (a/D 0.05, 11000 rpm)


@pytest.mark.slow
@pytest.mark.parametrize("aD, speeds", [(1.0, (9000.0, 14000.0, 21000.0)), (0.05, (11000.0, 18000.0, 24000.0))])
def test_insperger_stepan_benchmark_critical_depths(aD, speeds):
    """First-order SD (k = 160, the model's scan + bisection) against the published zeroth-order SD example
    (k = 240, plain loops, independent method and code): the reference is stable at 8 depths up to
    (1 - BENCH_TOL) x our critical depth and unstable at (1 + BENCH_TOL) x it, i.e. its stability boundary
    lies within BENCH_TOL of ours. Both methods converge to the same limit (README: k = 40 is 5-7 % high
    at 5000 and 14000 rpm, slotting); measured |ours - reference| / reference at these k: 0.003-0.04 %
    (a/D 1), 0.09-0.15 % (a/D 0.05)."""
    with enable_x64(True):
        for rpm in speeds:
            crit = sd_critical(aD, 1, 160, rpm, 10e-3, 40, 20)
            assert math.isfinite(crit), rpm
            ref = lambda a: ref_rho_sd0(aD, rpm, a, 240)   # noqa: E731
            below = np.linspace(crit / 8, crit, 8) * (1 - BENCH_TOL)
            assert all(ref(a) < 1 for a in below), (rpm, crit)
            assert ref(crit * (1 + BENCH_TOL)) > 1, (rpm, crit)


@pytest.mark.slow
def test_convergence_in_the_number_of_intervals():
    """Critical depth error against k = 320 falls with every doubling of k (10 -> 80); measured errors
    3.9 / 3.8 / 0.90 / 0.19 % (a/D 1, 9000 rpm) and 31 / 3.3 / 1.1 / 0.33 % (a/D 0.05, 18000 rpm)."""
    with enable_x64(True):
        for aD, rpm in ((1.0, 9000.0), (0.05, 18000.0)):
            crits = {k: sd_critical(aD, 1, k, rpm, 10e-3, 40, 24) for k in (10, 20, 40, 80, 320)}
            err = [abs(crits[k] - crits[320]) / crits[320] for k in (10, 20, 40, 80)]
            print(aD, rpm, crits, err)
            assert all(e1 < e0 for e0, e1 in zip(err, err[1:])), (aD, err)
            # second order in the asymptotic range (first order would halve the error): measured 40 -> 80
            # ratios 4.8 (a/D 1) and 3.4 (a/D 0.05)
            assert err[2] / err[3] > 2.5, (aD, err)


def test_zoa_against_textbook_formulas():
    """ZOA critical depth (eigenvalues of Phi[:2] Hm on a 2048-point grid, phase-function roots) against
    the textbook parametric lobes (0.25 Hz grid), 2-DOF (x and y modes, different), half and full immersion:
    within 0.1 % (measured at most 0.031 %)."""
    kx, ky = K_MODAL, 1.3 * K_MODAL
    wx, wy = W0, 2 * math.pi * 1010.0
    with enable_x64(True):
        f = jnp.array([FN, 1010.0])
        dyn = system.from_modes(f, jnp.array([ZETA, 0.015]), jnp.array([kx, ky]),
                                system.direction(jnp.array([0.0, 90.0]), jnp.zeros(2)))
        for aD in (1.0, 0.5):
            e0, e1 = cutting.engagement(jnp.asarray(aD), up=False)
            g = zoa_prepare(dyn, cutting.mean_matrix(jnp.int32(TEETH), e0, e1, KT, KN, 0.0), 2048)
            for rpm in (6000.0, 9500.0, 13000.0, 17000.0, 22000.0):
                mine, fc = zoa_critical(g, 60.0 / (rpm * TEETH))
                ref = ref_zoa_textbook(aD, rpm, kx, ky, wx, wy, ZETA, 0.015)
                assert abs(float(mine) - ref) < 1e-3 * ref, (aD, rpm, float(mine), ref)   # measured 3.1e-4
                assert 800 < float(fc) < 1600


@pytest.mark.slow
def test_zoa_agrees_with_sd_at_full_immersion():
    """2-DOF symmetric slotting (where ZOA is known to be accurate): ZOA within 6 % of SD."""
    with enable_x64(True):
        dyn, A0, E, Hm = jax_parts(1.0, 2, 40, jnp.float64)
        g = zoa_prepare(dyn, Hm, 2048)
        for rpm in (10000.0, 18000.0, 20000.0):
            c_sd = sd_critical(1.0, 2, 40, rpm, 2e-3, 40, 16)
            c_z, _ = zoa_critical(g, 60.0 / (rpm * TEETH))
            assert abs(float(c_z) - c_sd) < 0.06 * c_sd, (rpm, c_sd, float(c_z))


def test_modes_and_matrices_give_the_same_multipliers():
    """The same 2-DOF structure entered as modes and as cutting-frame matrices (rotated modes -> full
    K, M, C) gives the same spectral radius."""
    with enable_x64(True):
        ang = 30.0
        f, z, k = jnp.array([FN, 1100.0]), jnp.array([0.011, 0.02]), jnp.array([K_MODAL, 2e6])
        dyn_m = system.from_modes(f, z, k, system.direction(jnp.array([ang, ang + 90.0]), jnp.zeros(2)))
        V = dyn_m.D[:2]                                  # columns: orthonormal mode directions
        Km = V @ dyn_m.K @ V.T
        Mm = V @ dyn_m.M @ V.T
        Cm = V @ dyn_m.C @ V.T
        pad = lambda X: jnp.eye(3).at[:2, :2].set(X)     # noqa: E731
        dyn_x = system.from_matrices(pad(Km), pad(Mm), pad(Cm), 2)
        e0, e1 = cutting.engagement(jnp.asarray(0.3), up=True)
        Hi = cutting.interval_matrices(jnp.int32(3), e0, e1, KT, KN, 0.0, K_CI)
        rhos = []
        for dyn in (dyn_m, dyn_x):
            A0, Minv = system.state_matrix(dyn)
            _, d, _ = sd_dom(A0, system.coupling(dyn, Minv, Hi), 1e-3, 60 / (9000 * 3) / K_CI)
            rhos.append(float(d.rho))
        assert abs(rhos[1] - rhos[0]) < 1e-14, rhos                 # measured 2.9e-15 (rho 1.55)
        assert abs(float(dyn_x.f_ref_hz) - FN) < 1e-9                # measured 0 (float64, a few ulps allowed)


# a KR500 tool tip in the cutting frame (tcp (1.8, 0, 0.6) m, lobes studies' set-up), rounded to 6 digits:
# modes 21.5 / 47.6 / 177.5 Hz, zeta 0.014 / 0.093 / 0.47, x-z coupled
ROBOT_K = [[4.71722e6, 0.0, -2.55316e6], [0.0, 6.61714e5, 0.0], [-2.55316e6, 0.0, 1.89248e6]]
ROBOT_M = [[242.588, 7.64686e-2, -113.611], [7.64686e-2, 0.531841, -3.72306e-2], [-113.611, -3.72306e-2, 59.2633]]
ROBOT_C = [[943.194, 0.0, -581.216], [0.0, 554.893, 0.0], [-581.216, 0.0, 675.850]]


@pytest.mark.slow
def test_sd_tends_to_zoa_at_high_speed_for_a_coupled_3dof_tool_tip():
    """Averaging is exact as the tooth period -> 0: SD and ZOA critical depths of a coupled 3-DOF structure
    (3 teeth, a/D 0.5, K_ac on z) agree within 0.5 % at 12000 (k = 40) and 20000 rev/min (k = 80), where the
    tooth frequency is 3.4 and 5.6 x the highest mode (measured 0.08 % and 0.07 %). Not asserted: at 4000
    rev/min (tooth frequency ~ 21.5 + 177.5 Hz) they differ by 2.7x (SD 2.37, ZOA 0.87 mm)."""
    with enable_x64(True):
        dyn = system.from_matrices(*(jnp.asarray(X) for X in (ROBOT_K, ROBOT_M, ROBOT_C)), 3)
        e0, e1 = cutting.engagement(jnp.asarray(0.5), up=False)
        coef = (767e6, 168.8e6, 222e6)
        g = zoa_prepare(dyn, cutting.mean_matrix(jnp.int32(3), e0, e1, *coef), 4096)
        A0, Minv = system.state_matrix(dyn)
        for k, rpm in ((40, 12000.0), (80, 20000.0)):
            E = system.coupling(dyn, Minv, cutting.interval_matrices(jnp.int32(3), e0, e1, *coef, k))
            T = 60.0 / (rpm * 3)
            c_sd, _ = critical.first_unstable(lambda a: (sd_dom(A0, E, a, T / k)[1].rho, 0.0), jnp.asarray(10e-3),
                                              40, 16)
            c_z, _ = zoa_critical(g, T)
            assert abs(float(c_sd) - float(c_z)) < 5e-3 * float(c_z), (rpm, float(c_sd), float(c_z))
