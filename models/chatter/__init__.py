"""Posture-dependent mode-coupling chatter in robotic milling (the model: models/chatter/README.md).

Scores the paper's stability criterion (Eq. 12) per configuration = robot posture x cutting parameters,
worst case and mean over the tooth angle swept through one tooth period, with its closed-form critical
axial depth, and the rigorous check the criterion lacks (Routh-Hurwitz + spectral abscissa of the full
6-state linearised system). See models/chatter/README.md for every parameter and metric.

Deformation ratio coefficients (A_X, A_Y, A_Z), static `deformation` (details in criterion.py):
  "mode" (default): the dominant structural mode shape under the cut, i.e. the mode of (K, M) with the
      largest share of the static compliance along the tooth-period-mean cutting force f; signed along f.
  "deflection": the unit direction of the static tool-tip deflection K^-1 f.
  "lowest_mode": the lowest-frequency mode shape of (K, M), signed along f.
Sign convention of each Eq. 12 row, static `eq12_sign`: "premise" (default, row i times sign(a_i) so that
the paper's a_i > 0 holds) or "literal" (left minus right exactly as printed).

Modules: robot.py (DH, Jacobian, K, M, C), ik.py (batched IK), cutting.py (tooth angles, windows,
feedback matrices), criterion.py (Eq. 12, depth limit), modal.py (6x6 check), evaluate.py (one posture x
one cut), figures.py (study figures).
"""
from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from sweep.model import Metric, ModelBase, Output, Param, ParamError, Program
from . import evaluate as ev
from . import ik
from .robot import KR500, resolve_robot, robot_token

JOINT_NAMES = tuple(f"q{i}_deg" for i in range(1, 7))
TOOL_NAMES = ("tool_length_m", "tool_offset_m", "spindle_tilt_deg")
FRAME_NAMES = ("ref_x", "ref_y", "ref_z")
TCP_NAMES = ("tcp_x_m", "tcp_y_m", "tcp_z_m", "axis_x", "axis_y", "axis_z", "tool_angle_deg") + TOOL_NAMES \
    + FRAME_NAMES
MATRIX_NAMES = tuple(f"{p}_{k}" for p in ("k", "m", "c") for k in ev.MATRIX_KEYS)

# KR500 at its home posture, in the workpiece frame, rounded: the defaults of the matrix mode.
_MATRIX_DEFAULTS = {
    "k_xx": 1.07e6, "k_xy": 0.0, "k_xz": -0.79e6, "k_yy": 0.78e6, "k_yz": 0.0, "k_zz": 3.30e6,
    "m_xx": 11.9, "m_xy": -0.1, "m_xz": 0.83, "m_yy": 50.3, "m_yz": 3.43, "m_zz": 199.0,
    "c_xx": 777.0, "c_xy": 0.0, "c_xz": -487.0, "c_yy": 643.0, "c_yz": 0.0, "c_zz": 816.0,
}
_MATRIX_UNITS = {"k": "N/m", "m": "kg", "c": "N·s/m"}
_MATRIX_WHAT = {"k": "stiffness", "m": "mass", "c": "damping"}


@dataclass(frozen=True)
class RobotParam(Param):
    """The `robot` parameter: a robot file's value carries its content hash (robot.robot_token)."""

    def coerce(self, value, where: str = ""):
        return robot_token(super().coerce(value, where), where)


def _params():
    P = []
    P += [
        RobotParam("robot", "-", "kr500", "'kr500' (built-in), 'matrix' (tool-tip matrices given directly) or the "
              "path of a robot TOML file", kind="str"),
        Param("posture_mode", "-", "joints", "postures as joint angles or as tool-tip targets through IK",
              kind="str", choices=("joints", "tcp")),
        Param("milling", "-", "down", "down (climb) or up (conventional) milling", kind="str",
              choices=("down", "up")),
        Param("deformation", "-", "mode", "definition of the deformation ratios A", kind="str",
              choices=("mode", "deflection", "lowest_mode")),
        Param("eq12_sign", "-", "premise", "sign convention of the Eq. 12 rows", kind="str",
              choices=("premise", "literal")),
        Param("eig_cut", "-", "mean", "cutting stiffness of the rigorous check: tooth-period mean or the "
              "worst frozen tooth angle", kind="str", choices=("mean", "worst")),
        Param("workpiece_frame", "-", "tilt", "rule for the workpiece x axis: 'tilt' (base frame carried along "
              "with the tool, continuous except for a tool pointing straight up) or 'reference' (the fixed "
              "direction ref_x, ref_y, ref_z projected on the workpiece plane)", kind="str",
              choices=("tilt", "reference")),
        Param("n_phi", "-", 64, "uniform tooth-angle samples per tooth period (plus entry and exit) of the "
              "frozen-angle eigen check eig_cut = 'worst' (Eq. 12's worst case is exact, not sampled)",
              kind="int", static=True, low=4, high=4096),
        Param("ik_iters", "-", 8, "damped-least-squares polish steps after the closed-form IK (per branch; "
              "0: closed form only)", kind="int", static=True, low=0, high=1000),
        Param("ik_select", "-", "reference", "which IK branch a tcp row uses, among those that reach the "
              "target within the joint limits: 'reference' (nearest to the robot's home posture in joint "
              "space), 'margin' (largest Eq. 12 margin_min), 'eig' (smallest max_real_eig)", kind="str",
              choices=ik.IK_SELECT),
    ]
    home = KR500.home_deg
    P += [Param(n, "deg", float(home[i]), f"joint {i + 1} angle (posture_mode = joints)", low=-720, high=720)
          for i, n in enumerate(JOINT_NAMES)]
    P += [
        Param("tcp_x_m", "m", 1.8, "tool tip target x, robot base frame (posture_mode = tcp)", low=-20, high=20),
        Param("tcp_y_m", "m", 0.0, "tool tip target y", low=-20, high=20),
        Param("tcp_z_m", "m", 0.6, "tool tip target z", low=-20, high=20),
        Param("axis_x", "-", 0.0, "tool axis (spindle -> tip) x component, normalised internally",
              low=-1, high=1),
        Param("axis_y", "-", 0.0, "tool axis y component", low=-1, high=1),
        Param("axis_z", "-", -1.0, "tool axis z component", low=-1, high=1),
        Param("tool_angle_deg", "deg", 0.0, "rotation of the flange about the tool axis (the redundant DOF)",
              low=-720, high=720),
        Param("ref_x", "-", 1.0, "reference direction for x_w, base frame (workpiece_frame = reference)",
              low=-1, high=1),
        Param("ref_y", "-", 0.0, "reference direction y component", low=-1, high=1),
        Param("ref_z", "-", 0.0, "reference direction z component", low=-1, high=1),
        Param("tool_length_m", "m", 0.0, "tool tip beyond the spindle mount along the tool axis", low=0, high=3),
        Param("tool_offset_m", "m", 0.0, "spindle axis beyond the flange along z6", low=-3, high=3),
        Param("spindle_tilt_deg", "deg", 0.0, "tool axis tilt from z6 about y6 (90: spindle across the flange)",
              low=-180, high=180),
    ]
    for pre in ("k", "m", "c"):
        for k in ev.MATRIX_KEYS:
            n = f"{pre}_{k}"
            diag = k[0] == k[1]
            P.append(Param(n, _MATRIX_UNITS[pre], _MATRIX_DEFAULTS[n],
                           f"tool-tip {_MATRIX_WHAT[pre]} {k}, workpiece frame (robot = matrix)",
                           low=0.0 if diag else None, low_open=diag))
    P += [
        Param("teeth", "-", 3, "number of teeth", kind="int", low=1, high=16),
        Param("diameter_mm", "mm", 20.0, "tool diameter (only for radial_depth_mm)", low=0, low_open=True,
              high=1000),
        Param("feed_per_tooth_mm", "mm", 0.1, "feed per tooth f_z", low=0, low_open=True, high=10),
        Param("immersion", "-", 0.5, "radial immersion a_e/D", low=0, low_open=True, high=1),
        Param("feed_dir_deg", "deg", 0.0, "feed direction in the workpiece plane, from x_w about z_w",
              low=-720, high=720),
        Param("k_tc", "N/mm^2", 767.0, "tangential cutting coefficient (Al7075-T6, see README)",
              low=0, low_open=True, high=1e5),
        Param("k_rc", "N/mm^2", 168.8, "radial cutting coefficient", low=-1e5, high=1e5),
        Param("k_ac", "N/mm^2", 222.0, "axial cutting coefficient", low=-1e5, high=1e5),
        Param("depth_mm", "mm", 2.0, "axial depth of cut Z'", low=0, high=1000),
        Param("eq12_min_amplitude", "-", 0.1, "Eq. 12 rows whose |A_i| is below this are inactive (carry no "
              "information) in stable_eq12 and depth_lim_mm; 0 uses all three rows", low=0, high=0.5),
    ]
    return tuple(P)


_F = dict(nan_ok=True)
METRICS = (
    Metric("margin_x", "N/m", "Eq. 12 x row, left minus right, worst over the tooth angle", **_F, auxiliary=True,
           better="larger"),
    Metric("margin_y", "N/m", "Eq. 12 y row, worst over the tooth angle", **_F, auxiliary=True, better="larger"),
    Metric("margin_z", "N/m", "Eq. 12 z row, worst over the tooth angle", **_F, auxiliary=True, better="larger"),
    Metric("margin_x_mean", "N/m", "Eq. 12 x row, mean over the tooth period (exact)", **_F, auxiliary=True,
           better="larger"),
    Metric("margin_y_mean", "N/m", "Eq. 12 y row, mean over the tooth period", **_F, auxiliary=True, better="larger"),
    Metric("margin_z_mean", "N/m", "Eq. 12 z row, mean over the tooth period", **_F, auxiliary=True, better="larger"),
    Metric("margin_min", "N/m", "smallest worst-case margin over the active rows (decides stable_eq12)", **_F,
           better="larger"),
    Metric("stable_eq12", "-", "worst-case margins of all active rows > 0 (see eq12_min_amplitude)",
           dtype="bool", better="none"),
    Metric("depth_lim_mm", "mm", "critical axial depth by Eq. 12 (inf: never violated by depth)", **_F,
           inf_means="stable at every depth (Eq. 12 never violated)", better="larger"),
    Metric("limiting_row", "-", "active Eq. 12 row with the smallest margin: 0 x, 1 y, 2 z (-1: row not ok)",
           dtype="int", auxiliary=True, better="none"),
    Metric("a_x", "-", "deformation ratio A_X (unit vector A)", **_F, auxiliary=True, better="none"),
    Metric("a_y", "-", "deformation ratio A_Y", **_F, auxiliary=True, better="none"),
    Metric("a_z", "-", "deformation ratio A_Z", **_F, auxiliary=True, better="none"),
    Metric("kc_xx", "N/m", "tool-tip stiffness xx, cutting frame", **_F, auxiliary=True, better="none"),
    Metric("kc_xy", "N/m", "tool-tip stiffness xy, cutting frame", **_F, auxiliary=True, better="none"),
    Metric("kc_xz", "N/m", "tool-tip stiffness xz, cutting frame", **_F, auxiliary=True, better="none"),
    Metric("kc_yy", "N/m", "tool-tip stiffness yy, cutting frame", **_F, auxiliary=True, better="none"),
    Metric("kc_yz", "N/m", "tool-tip stiffness yz, cutting frame", **_F, auxiliary=True, better="none"),
    Metric("kc_zz", "N/m", "tool-tip stiffness zz, cutting frame", **_F, auxiliary=True, better="none"),
    Metric("eq12_premise", "-", "a_i > 0 and b_i > 0 in all rows (after the sign convention)", dtype="bool",
           auxiliary=True, better="none"),
    Metric("stable_eig", "-", "Routh-Hurwitz: all 6 eigenvalues in the left half plane", dtype="bool", better="none"),
    Metric("max_real_eig", "1/s", "largest real part of the 6 eigenvalues (spectral abscissa)", **_F, better="smaller"),
    Metric("reachable", "-", "the posture exists within the joint limits (status neither unreachable nor "
           "joint_limit; always true in matrix mode)", dtype="bool", auxiliary=True, better="none"),
    Metric("ik_branch", "-", "IK branch the row uses, 0-7 = 4 shoulder + 2 elbow + wrist bits (see README); "
           "-1: not tcp mode, or no branch ok", dtype="int", auxiliary=True, better="none"),
    Metric("ik_branches_ok", "-", "number of IK branches that reach the target within the joint limits and are "
           "ok (tcp mode; 0 otherwise)", dtype="int", auxiliary=True, better="none"),
    Metric("radial_depth_mm", "mm", "immersion x diameter", **_F, auxiliary=True, better="none"),
) + tuple(Metric(f"q{i}_sol_deg", "deg", f"joint {i} of the posture (NaN: matrix mode or unreachable)", **_F,
                 auxiliary=True, better="none")
          for i in range(1, 7)) + tuple(
    Metric(f"tip_{a}_m", "m", f"tool tip {a}, base frame (NaN: matrix mode or unreachable)", **_F,
           auxiliary=True, better="none")
    for a in "xyz")

BOOL_METRICS = frozenset(m.name for m in METRICS if m.dtype == "bool")
CUT_NAMES = ("teeth", "feed_per_tooth_mm", "immersion", "k_tc", "k_rc", "k_ac")


def _require_nonzero(table, rows, cols, allowed: str) -> None:
    """ParamError naming the first of `rows` whose vector of columns `cols` is (near) zero."""
    if not rows.any():
        return
    norm = np.sqrt(sum(table.loc[rows, c] ** 2 for c in cols))
    bad = norm.index[norm.to_numpy() < 1e-6]
    if len(bad):
        i = bad[0]
        raise ParamError(cols[0], [float(table.loc[i, c]) for c in cols], allowed, f"row {i}")


class Chatter(ModelBase):
    name = "chatter"
    figures_module = "figures"  # FIGURES in models/chatter/figures.py: the short names studies may use
    description = "posture-dependent mode-coupling chatter criterion (Eq. 12) with a rigorous eigenvalue check"
    params = _params()
    metrics = METRICS
    traces = ()
    status_codes = ev.STATUS_CODES

    def check(self, table) -> None:
        for name in table["robot"].unique():
            if name != "matrix":
                resolve_robot(name, "robot")
        if "posture_mode" in table:
            _require_nonzero(table, (table["robot"] != "matrix") & (table["posture_mode"] == "tcp"),
                             ("axis_x", "axis_y", "axis_z"), "the tool axis (axis_x, axis_y, axis_z) must be a "
                             "non-zero vector")
        if "workpiece_frame" in table:
            _require_nonzero(table, (table["robot"] != "matrix") & (table["workpiece_frame"] == "reference"),
                             ("ref_x", "ref_y", "ref_z"), "the reference direction (ref_x, ref_y, ref_z) of "
                             "workpiece_frame = 'reference' must be a non-zero vector")
        mat = table["robot"] == "matrix"
        if mat.any():
            sub = table.loc[mat]
            for pre, what in (("k", "stiffness"), ("m", "mass"), ("c", "damping")):
                cols = [f"{pre}_{k}" for k in ev.MATRIX_KEYS]
                v = sub[cols].to_numpy(dtype=float)
                xx, xy, xz, yy, yz, zz = v.T
                A = np.stack([np.stack([xx, xy, xz], -1), np.stack([xy, yy, yz], -1),
                              np.stack([xz, yz, zz], -1)], -2)
                lam = np.linalg.eigvalsh(A)[:, 0]
                bad = np.nonzero(~(lam > 1e-9 * np.abs(A).max(axis=(1, 2))))[0]
                if len(bad):
                    i = sub.index[bad[0]]
                    raise ParamError(f"{pre}_xx", dict(zip(cols, v[bad[0]].tolist())),
                                     f"the tool-tip {what} matrix ({pre}_xx ... {pre}_zz) must be symmetric "
                                     f"positive definite (smallest eigenvalue {lam[bad[0]]:.3g})", f"row {i}")

    def build(self, static) -> Program:
        robot_name = static["robot"]
        mode = "matrix" if robot_name == "matrix" else static["posture_mode"]
        robot = None if robot_name == "matrix" else resolve_robot(robot_name, "robot")
        up = static["milling"] == "up"
        n_phi, iters = int(static["n_phi"]), int(static["ik_iters"])
        frame = static["workpiece_frame"]
        opts = dict(deformation=static["deformation"], eq12_sign=static["eq12_sign"], eig_cut=static["eig_cut"])

        if mode == "matrix":
            shared = MATRIX_NAMES
            prepare = ev.posture_matrix
        elif mode == "joints":
            shared = JOINT_NAMES + TOOL_NAMES + FRAME_NAMES
            prepare = lambda p: ev.posture_joints(robot, p, frame)  # noqa: E731
        elif mode == "tcp":
            shared = TCP_NAMES
            flip = not ik.home_x_is_radial(robot)
            prepare = lambda p: ev.posture_tcp(robot, p, iters, flip, frame)  # noqa: E731
        else:
            raise ParamError("posture_mode", mode, self.param("posture_mode").allowed())

        select = static["ik_select"]

        def branch_score(br, cut, p):
            if select == "reference":
                return -br.dist
            if select == "margin":
                return jax.vmap(lambda po: ev.combine(po, cut, p["depth_mm"], p["feed_dir_deg"],
                                                      p["eq12_min_amplitude"], full=False, **crit_opts)
                                ["margin_min"])(br.post)
            return -jax.vmap(lambda po: ev.eig_check(po, cut, p["depth_mm"], p["feed_dir_deg"])[1])(br.post)

        crit_opts = dict(deformation=opts["deformation"], eq12_sign=opts["eq12_sign"])

        def evaluate(p, post):
            cut = ev.cutting(p, n_phi, up, sampled=opts["eig_cut"] == "worst")
            if mode == "tcp":
                post, branch, n_ok = ev.select_branch(post, branch_score(post, cut, p))
            else:
                branch, n_ok = jnp.int32(-1), jnp.int32(0)
            out = ev.combine(post, cut, p["depth_mm"], p["feed_dir_deg"], p["eq12_min_amplitude"], **opts)
            out, status = ev.mask_status(out, post.status, BOOL_METRICS)
            reached = post.status != ev.UNREACHABLE
            out["reachable"] = reached & (post.status != ev.JOINT_LIMIT)
            out["ik_branch"] = branch
            out["ik_branches_ok"] = n_ok
            out["radial_depth_mm"] = p["immersion"] * p["diameter_mm"]
            for i in range(6):
                out[f"q{i + 1}_sol_deg"] = jnp.where(reached, post.q_deg[i], jnp.nan)
            for i, a in enumerate("xyz"):
                out[f"tip_{a}_m"] = jnp.where(reached, post.tip_m[i], jnp.nan)
            return Output(metrics=out, status=status)

        full = ev.matmul_precision("highest")
        per_row = 8192 + (1024 * (n_phi + 2) if opts["eig_cut"] == "worst" else 0)
        return Program(evaluate=full(evaluate), bytes_per_config=per_row, shared=shared, prepare=full(prepare),
                       info={"mode": mode, "n_phi": n_phi})


MODEL = Chatter()
