"""Regenerative chatter in milling: stability lobes (spindle speed x axial depth), posture-dependent.

Rows = structure (modes given directly, tool-tip matrices, or a robot posture through the chatter model's
K(q), M(q), C(q)) x cut x spindle speed x axial depth. Methods (static `method`): first-order
semi-discretisation "sd" (Insperger-Stepan; spectral radius of the monodromy matrix) or the zeroth-order
approximation "zoa" (Altintas-Budak). Per structure x cut x speed the critical depth (SD: scan + bisection;
ZOA: roots of the phase condition). See models/lobes/README.md.

Modules: cutting.py (force model, frame), system.py (structure -> state matrices), sd.py (semi-discretisation,
monodromy), spectral.py (spectral radius on the GPU), zoa.py, critical.py (bisection), evaluate.py (one row),
figures.py.
"""
from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from sweep.model import Metric, ModelBase, Output, Param, ParamError, Program
from ..chatter import FRAME_NAMES, JOINT_NAMES, TCP_NAMES, TOOL_NAMES
from ..chatter import MODEL as CHATTER
from ..chatter import evaluate as chatter_ev
from ..chatter import ik as chatter_ik
from ..chatter.frames import feed_rotation
from ..chatter.linalg3 import rot
from ..chatter.robot import resolve_robot
from . import evaluate as ev
from .system import from_matrices

_IS_K = 0.03993 * (2 * math.pi * 922.0) ** 2   # Insperger-Stepan benchmark: m = 0.03993 kg at 922 Hz
_MODE_DEFAULTS = (  # freq_hz, zeta, k_n_per_m, dir_deg (1: the benchmark along the feed, 2: its twin across)
    (922.0, 0.011, _IS_K, 0.0), (922.0, 0.011, _IS_K, 90.0), (1500.0, 0.02, 5e6, 45.0), (2200.0, 0.02, 8e6, 135.0))
MODE_FIELDS = ("freq_hz", "zeta", "k_n_per_m", "m_kg", "dir_deg", "elev_deg")
MATRIX_NAMES = tuple(f"{p}_{k}" for p in ("k", "m", "c") for k in ev.MATRIX_KEYS)
# the chatter model's KR500 home matrices (its matrix-mode defaults), read here as cutting-frame matrices
_MATRIX_DEFAULTS = {n: CHATTER.param(n).default for n in MATRIX_NAMES}
CUT_NAMES = ("teeth", "immersion", "k_tc", "k_rc", "k_ac")
ROBOT_PARAM_NAMES = ("posture_mode", "workpiece_frame", "ik_iters") + JOINT_NAMES + tuple(
    n for n in TCP_NAMES if n not in JOINT_NAMES) + ("feed_dir_deg",)


def _params():
    P = [
        Param("structure", "-", "modes", "'modes' (modal parameters given directly), 'matrix' (tool-tip K, M, C "
              "in the cutting frame) or a robot: 'kr500' or the path of a robot TOML file (chatter model)",
              kind="str"),
        Param("method", "-", "sd", "semi-discretisation (first order) or zeroth-order approximation", kind="str",
              choices=("sd", "zoa")),
        Param("milling", "-", "down", "down (climb) or up (conventional) milling", kind="str",
              choices=("down", "up")),
        Param("n_modes", "-", 1, "number of modes (structure = modes)", kind="int", static=True, low=1,
              high=ev.MAX_MODES),
        Param("modal_input", "-", "stiffness", "modes given by modal stiffness (modeN_k_n_per_m) or modal mass "
              "(modeN_m_kg)", kind="str", choices=("stiffness", "mass")),
        Param("n_dof", "-", 3, "degrees of freedom of a matrix / robot structure: 3 (x, y, z) or 2 (the x-y "
              "blocks of K, M, C: z clamped, exact only when z is uncoupled from x and y)",
              kind="int", static=True, low=2, high=3),
        Param("n_intervals", "-", 40, "SD intervals per tooth period", kind="int", static=True, low=4, high=400),
        Param("n_square", "-", 12, "squarings of the monodromy matrix for its spectral radius (m = 2^n)",
              kind="int", static=True, low=4, high=30),
        Param("n_freq", "-", 512, "ZOA chatter-frequency grid points (half uniform, half in windows around "
              "the modes)", kind="int",
              static=True, low=64, high=65536),
        Param("critical_depth", "-", True, "compute the critical depth per structure x cut x speed",
              kind="bool", static=True),
        Param("n_scan", "-", 20, "SD critical depth: uniform depth samples on (0, depth_max_mm]", kind="int",
              static=True, low=2, high=1000),
        Param("n_bisect", "-", 12, "SD critical depth: bisection steps after the scan", kind="int",
              static=True, low=0, high=60),
        Param("compare_eq12", "-", False, "robot structures: add the chatter model's Eq. 12 and averaged "
              "eigenvalue verdicts at the same posture, cut and depth", kind="bool", static=True),
    ]
    for i, (f, z, k, d) in enumerate(_MODE_DEFAULTS, start=1):
        P += [
            Param(f"mode{i}_freq_hz", "Hz", f, f"natural frequency of mode {i}", low=0, low_open=True, high=1e6),
            Param(f"mode{i}_zeta", "-", z, f"damping ratio of mode {i}", low=0, low_open=True, high=1, high_open=True),
            Param(f"mode{i}_k_n_per_m", "N/m", k, f"modal stiffness of mode {i} (modal_input = stiffness)",
                  low=0, low_open=True, high=1e13),
            Param(f"mode{i}_m_kg", "kg", k / (2 * math.pi * f) ** 2, f"modal mass of mode {i} (modal_input = mass)",
                  low=0, low_open=True, high=1e7),
            Param(f"mode{i}_dir_deg", "deg", d, f"direction of mode {i} in the cutting plane, from +x (feed) "
                  "towards +y", low=-720, high=720),
            Param(f"mode{i}_elev_deg", "deg", 0.0, f"tilt of mode {i} out of the cutting plane towards +z",
                  low=-90, high=90),
        ]
    for n in MATRIX_NAMES:
        cp = CHATTER.param(n)
        P.append(Param(n, cp.unit, _MATRIX_DEFAULTS[n], cp.doc.replace("workpiece frame (robot = matrix)",
                                                                        "cutting frame (structure = matrix)"),
                       low=cp.low, low_open=cp.low_open))
    P += [CHATTER.param(n) for n in ROBOT_PARAM_NAMES]
    P += [
        Param("teeth", "-", 2, "number of teeth", kind="int", low=1, high=16),
        Param("immersion", "-", 1.0, "radial immersion a_e/D", low=0, low_open=True, high=1),
        Param("k_tc", "N/mm^2", 600.0, "tangential cutting coefficient (default: the Insperger-Stepan "
              "benchmark, 6e8 N/m^2)", low=0, low_open=True, high=1e5),
        Param("k_rc", "N/mm^2", 200.0, "radial (normal) cutting coefficient", low=-1e5, high=1e5),
        Param("k_ac", "N/mm^2", 0.0, "axial cutting coefficient (3-DOF only)", low=-1e5, high=1e5),
        Param("feed_per_tooth_mm", "mm", 0.1, "feed per tooth (Eq. 12 comparison only; the linear stability does "
              "not depend on it)", low=0, low_open=True, high=10),
        Param("spindle_rpm", "rev/min", 10000.0, "spindle speed", low=0, low_open=True, high=1e6),
        Param("depth_mm", "mm", 1.0, "axial depth of cut", low=0, high=1000),
        Param("depth_max_mm", "mm", 10.0, "upper end of the critical-depth search", low=0, low_open=True,
              high=1000),
    ]
    return tuple(P)


_F = dict(nan_ok=True)
METRICS = (
    Metric("rho", "-", "spectral radius of the SD monodromy matrix (NaN for ZOA)", **_F,
           nan_means="ZOA (no monodromy matrix)", better="smaller"),
    Metric("rho_upper", "-", "|Phi^m|_F^(1/m), an upper bound of rho (NaN for ZOA)", **_F, auxiliary=True,
           better="smaller"),
    Metric("stable", "-", "SD: rho < 1; ZOA: depth below the critical depth", dtype="bool", better="none"),
    Metric("floquet_exponent_1_per_s", "1/s", "ln(rho) / T: growth rate of the dominant Floquet mode", **_F,
           auxiliary=True, better="smaller"),
    Metric("multiplier_angle_deg", "deg", "angle of the dominant multiplier in [0, 180] (180: flip)", **_F,
           auxiliary=True, better="none"),
    Metric("flip", "-", "dominant multiplier real negative (period doubling)", dtype="bool", better="none"),
    Metric("rho_converged", "-", "the Ritz step found the dominant multiplier (else rho = rho_upper)",
           dtype="bool", auxiliary=True, better="none"),
    Metric("chatter_freq_hz", "Hz", "SD: alias of the dominant multiplier nearest ref_freq_hz; ZOA: at the "
           "critical root", **_F, better="none"),
    Metric("critical_depth_mm", "mm", "smallest unstable depth at this speed (inf: none up to depth_max_mm)", **_F,
           inf_means="stable up to the search limit depth_max_mm", inf_at="depth_max_mm", better="larger"),
    Metric("critical_freq_hz", "Hz", "chatter frequency at the critical depth", **_F, auxiliary=True, better="none"),
    Metric("depth_ratio", "-", "depth / critical depth", **_F, better="smaller"),
    Metric("tooth_freq_hz", "Hz", "tooth passing frequency N rpm / 60", **_F, auxiliary=True, better="none"),
    Metric("ref_freq_hz", "Hz", "natural frequency of the most flexible in-plane mode", **_F, auxiliary=True,
           better="none"),
    Metric("f1_hz", "Hz", "lowest natural frequency of the structure", **_F, auxiliary=True, better="none"),
    Metric("reachable", "-", "the posture exists within the joint limits (always true for modes / matrix)",
           dtype="bool", auxiliary=True, better="none"),
) + tuple(Metric(f"tip_{a}_m", "m", f"tool tip {a}, robot base frame (NaN unless robot)", **_F, auxiliary=True,
                 better="none")
          for a in "xyz") \
  + tuple(Metric(f"q{i}_sol_deg", "deg", f"joint {i} of the posture (NaN unless robot)", **_F, auxiliary=True,
                 better="none")
          for i in range(1, 7))
EQ12_METRICS = (
    Metric("stable_eq12", "-", "chatter model: Eq. 12 verdict at this posture, cut and depth", dtype="bool",
           better="none"),
    Metric("depth_lim_eq12_mm", "mm", "chatter model: Eq. 12 critical depth", **_F,
           inf_means="stable at every depth (Eq. 12 never violated)", better="larger"),
    Metric("stable_eig_mean", "-", "chatter model: averaged-force 6x6 eigenvalue check", dtype="bool", auxiliary=True,
           better="none"),
    Metric("max_real_eig_mean", "1/s", "chatter model: its largest real part", **_F, auxiliary=True, better="smaller"),
)
ALL_METRICS = METRICS + EQ12_METRICS
EQ12_MIN_AMPLITUDE = CHATTER.param("eq12_min_amplitude").default   # the chatter model's default
BOOL_METRICS = frozenset(m.name for m in ALL_METRICS if m.dtype == "bool")
INF_OK = ("critical_depth_mm", "depth_ratio", "depth_lim_eq12_mm")


class Lobes(ModelBase):
    name = "lobes"
    description = "regenerative chatter stability lobes (SD / ZOA), batched over structures or robot postures"
    params = _params()
    metrics = ALL_METRICS
    traces = ()
    status_codes = ev.STATUS_CODES
    figures_module = "figures"  # FIGURES in models/lobes/figures.py: the short names studies may use

    def check(self, table) -> None:
        for name in table["structure"].unique():
            if name not in ("modes", "matrix"):
                resolve_robot(name, "structure")
        robot_rows = ~table["structure"].isin(["modes", "matrix"])
        if (table.loc[~robot_rows, "compare_eq12"] if "compare_eq12" in table else []).any():
            i = table.index[~robot_rows & table["compare_eq12"]][0]
            raise ParamError("compare_eq12", True, "compare_eq12 needs a robot structure", f"row {i}")
        if robot_rows.any():
            CHATTER.check(table.loc[robot_rows].assign(robot=table.loc[robot_rows, "structure"]))
        mat = table["structure"] == "matrix"
        if mat.any():
            n3 = table.loc[mat, "n_dof"].to_numpy() == 3
            for pre, what in (("k", "stiffness"), ("m", "mass"), ("c", "damping")):
                cols = [f"{pre}_{k}" for k in ev.MATRIX_KEYS]
                v = table.loc[mat, cols].to_numpy(dtype=float)
                xx, xy, xz, yy, yz, zz = v.T
                A = np.stack([np.stack([xx, xy, xz], -1), np.stack([xy, yy, yz], -1), np.stack([xz, yz, zz], -1)], -2)
                lam = np.where(n3, np.linalg.eigvalsh(A)[:, 0], np.linalg.eigvalsh(A[:, :2, :2])[:, 0])
                bad = np.nonzero(~(lam > 1e-9 * np.abs(A).max(axis=(1, 2))))[0]
                if len(bad):
                    i = table.index[mat][bad[0]]
                    raise ParamError(f"{pre}_xx", dict(zip(cols, v[bad[0]].tolist())),
                                     f"the {what} matrix ({pre}_xx ... {pre}_zz, the x-y block when n_dof = 2) "
                                     f"must be symmetric positive definite (smallest eigenvalue {lam[bad[0]]:.3g})",
                                     f"row {i}")

    def build(self, static) -> Program:
        st = ev.Settings(static["method"], static["milling"] == "up", int(static["n_intervals"]),
                         int(static["n_square"]), int(static["n_freq"]), int(static["n_scan"]),
                         int(static["n_bisect"]), bool(static["critical_depth"]))
        structure = static["structure"]
        n_modes, n_dof = int(static["n_modes"]), int(static["n_dof"])
        compare = bool(static["compare_eq12"])
        common = CUT_NAMES + ("spindle_rpm", "depth_max_mm")
        shared, structure_of = structure_source(static, n_modes, n_dof)
        shared = shared + common + (("feed_per_tooth_mm",) if compare else ())

        def prepare(p):
            dyn, status, tip, q_deg, post = structure_of(p)
            prep = ev.prepare(dyn, status, p, st)
            extra = {"tip": tip, "q_deg": q_deg}
            if compare:
                extra["post"] = post
                extra["cut"] = chatter_ev.cutting(p, 64, st.up, sampled=False)   # Eq. 12 is exact, not sampled
            return prep, extra

        def evaluate(p, prepared):
            prep, extra = prepared
            out, status = ev.row(prep, p["depth_mm"], st)
            out["f1_hz"] = prep.dyn.f_lo_hz
            reach = status != ev.UNREACHABLE
            out["reachable"] = reach & (status != ev.JOINT_LIMIT)
            for i, a in enumerate("xyz"):
                out[f"tip_{a}_m"] = jnp.where(reach, extra["tip"][i], jnp.nan)
            for i in range(6):
                out[f"q{i + 1}_sol_deg"] = jnp.where(reach, extra["q_deg"][i], jnp.nan)
            if compare:
                c = chatter_ev.combine(extra["post"], extra["cut"], p["depth_mm"], p["feed_dir_deg"],
                                       EQ12_MIN_AMPLITUDE)
                out.update({"stable_eq12": c["stable_eq12"], "depth_lim_eq12_mm": c["depth_lim_mm"],
                            "stable_eig_mean": c["stable_eig"], "max_real_eig_mean": c["max_real_eig"]})
            else:
                nan = jnp.asarray(jnp.nan, out["rho"].dtype)
                out.update({"stable_eq12": jnp.zeros((), bool), "depth_lim_eq12_mm": nan,
                            "stable_eig_mean": jnp.zeros((), bool), "max_real_eig_mean": nan})
            out, status = mask(out, status, reach)
            return Output(metrics=out, status=status)

        k = st.n_intervals
        dim = (2 + k) * (3 if structure != "modes" and n_dof == 3 else max(n_modes, 2))
        per_row = 4 * dim * dim * 6 + 4096 if st.method == "sd" else 64 * st.n_freq
        if st.find_critical and st.method == "sd":
            per_row *= max(2, st.n_scan // 2)
        full = chatter_ev.matmul_precision("highest")
        return Program(evaluate=full(evaluate), bytes_per_config=per_row, shared=shared, prepare=full(prepare),
                       info={"structure": structure, "method": st.method})


def structure_source(static, n_modes: int, n_dof: int):
    """(the traced names the structure depends on, structure_of(p) -> (dynamics, status, tip, q_deg,
    posture)) for the static structure: modes given directly, mass/stiffness/damping matrices, or a
    robot posture (through the chatter model's posture functions)."""
    structure = static["structure"]
    if structure == "modes":
        by_mass = static["modal_input"] == "mass"
        fields = ("freq_hz", "zeta", "m_kg" if by_mass else "k_n_per_m", "dir_deg", "elev_deg")
        shared = tuple(f"mode{i}_{f}" for i in range(1, n_modes + 1) for f in fields)

        def structure_of(p):
            dyn = ev.modal_dynamics(p, n_modes, by_mass)
            nan = jnp.full((9,), jnp.nan, dyn.M.dtype)
            return dyn, jnp.int32(ev.OK), nan[:3], nan[3:], None
    elif structure == "matrix":
        shared = MATRIX_NAMES

        def structure_of(p):
            K, M, C = ev.sym3(p, "k"), ev.sym3(p, "m"), ev.sym3(p, "c")
            good = ev.spd(K, n_dof) & ev.spd(M, n_dof) & ev.spd(C, n_dof)
            dyn = from_matrices(*ev.guarded(K, M, C, good), n_dof)
            nan = jnp.full((9,), jnp.nan, K.dtype)
            return dyn, jnp.where(good, ev.OK, ev.NOT_SPD).astype(jnp.int32), nan[:3], nan[3:], None
    else:
        robot = resolve_robot(structure, "structure")
        mode, frame = static["posture_mode"], static["workpiece_frame"]
        if mode == "joints":
            shared = JOINT_NAMES + TOOL_NAMES + FRAME_NAMES + ("feed_dir_deg",)
            posture = lambda p: chatter_ev.posture_joints(robot, p, frame)  # noqa: E731
        elif mode == "tcp":
            shared = TCP_NAMES + ("feed_dir_deg",)
            flip, iters = not chatter_ik.home_x_is_radial(robot), int(static["ik_iters"])

            def posture(p):
                # the IK branch nearest to the robot's home posture (the chatter model's ik_select =
                # "reference"), among those that reach the target within the joint limits
                br = chatter_ev.posture_tcp(robot, p, iters, flip, frame)
                return chatter_ev.select_branch(br, -br.dist)[0]
        else:
            raise ParamError("posture_mode", mode, CHATTER.param("posture_mode").allowed())

        def structure_of(p):
            post = posture(p)
            R = feed_rotation(p["feed_dir_deg"])
            K, M, C = (rot(R, X) for X in (post.K, post.M, post.C))
            good = post.status == chatter_ev.OK
            dyn = from_matrices(*ev.guarded(K, M, C, good), n_dof)
            # chatter statuses 1-6 keep their meaning here (same codes and labels)
            return dyn, post.status.astype(jnp.int32), post.tip_m, post.q_deg, post
    return shared, structure_of


def mask(out: dict, status, reach):
    """NaN / False / -1 for rows whose status is not ok; NON_FINITE for an ok row with a non-finite metric
    (inf is legitimate in the critical depths and the depth ratio; NaN where the metric does not apply)."""
    nan_ok = {"rho", "rho_upper", "floquet_exponent_1_per_s", "multiplier_angle_deg", "chatter_freq_hz",
              "critical_depth_mm", "critical_freq_hz", "depth_ratio", "depth_lim_eq12_mm", "max_real_eig_mean",
              "tip_x_m", "tip_y_m", "tip_z_m"} | {f"q{i}_sol_deg" for i in range(1, 7)}
    bad = jnp.zeros((), bool)
    for k in ("tooth_freq_hz", "ref_freq_hz", "f1_hz"):
        bad = bad | ~jnp.isfinite(out[k])
    status = jnp.where((status == ev.OK) & bad, ev.NON_FINITE, status).astype(jnp.int32)
    ok = status == ev.OK
    res = {}
    for k, v in out.items():
        if k in BOOL_METRICS:
            res[k] = (ok & v) if k != "reachable" else v
        elif k in nan_ok and k.startswith(("tip_", "q")):
            res[k] = v
        else:
            res[k] = jnp.where(ok, v, jnp.nan)
    return res, status


MODEL = Lobes()
