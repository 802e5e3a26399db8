"""MJCF generator for the slung-load tether (tether.md), and the index tables the rollout needs.

Geometry (world z up, x the flight axis; all link bodies are world-aligned at rest, so an antenna at rest has
the identity orientation = zero pitch/roll/yaw):

  drone   body at (0, 0, 0), slide joint(s) along x (and y, z for attach_axes = "xyz"), mass drone_mass_kg
  main    n_links rigid links of length tether_length_m / n_links hanging straight down from the drone,
          each with a ball joint at its upper end
  split   the lower end of the last main link, at z = -tether_length_m
  branch  n_branches chains of branch_links links (branch_length_m in all), from the split point to the
          attachment points on the antenna top, at radius attach_radius_m, azimuths pi/n + 2 pi j / n
          (so the bridle is mirror-symmetric about the x-z plane)
  antenna annulus (mass antenna_mass_kg, radii antenna_r_in_m/antenna_r_out_m, height antenna_height_m;
          1.1/1.2/0.1 m by default, inertia of the annulus), hung from branch 0 by a ball joint
          (the kinematic tree), and held at the other n_branches-1 attachment points by `connect` equalities
          (3 constraint rows each): the bridle closes with 3(n_branches-1) rows and the antenna needs no
          free joint. The tail fin is aerodynamic only (massless, see aero.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sweep.model import ParamError
from .options import AttachAxes, Bridle, Integrator, Jacobian, Solver, option

G = 9.81

ENUM_FIELDS = {"attach_axes": AttachAxes, "integrator": Integrator, "solver": Solver, "jacobian": Jacobian,
               "bridle": Bridle}


@dataclass(frozen=True)
class Geometry:
    """The structure one MjModel is built from. No defaults here: they are the model's Param declarations
    (sweep_models.tether.geometry fills them in). The choices are converted to their enums on construction, and a
    Geometry that cannot be built raises ParamError (the one feasibility test of the model)."""
    n_links: int
    branch_links: int
    n_branches: int
    attach_radius_m: float
    tether_length_m: float
    branch_length_m: float
    tether_diameter_m: float
    tether_mass_per_m: float
    antenna_mass_kg: float
    antenna_r_out_m: float
    antenna_r_in_m: float
    antenna_height_m: float
    drone_mass_kg: float
    attach_axes: AttachAxes
    integrator: Integrator
    dt_s: float
    solver: Solver
    solver_iterations: int
    ls_iterations: int
    eq_timeconst_s: float    # connect solref time constant (MuJoCo clamps it to >= 2 dt_s)
    eq_dmax: float           # connect solimp impedance (dmin = dmax)
    jacobian: Jacobian       # MuJoCo opt.jacobian (MJX "auto": sparse from nv 60)
    bridle: Bridle

    def __post_init__(self):
        for name, kind in ENUM_FIELDS.items():
            object.__setattr__(self, name, option(kind, name, getattr(self, name)))
        bad = bridle_problem(self.attach_radius_m, self.branch_length_m, self.antenna_r_out_m, self.antenna_r_in_m)
        if bad:
            raise ParamError(*bad[1:])

    # ---- derived ----
    @property
    def main_link_len(self) -> float:
        return self.tether_length_m / self.n_links

    @property
    def branch_link_len(self) -> float:
        return self.branch_length_m / self.branch_links

    @property
    def branch_drop_m(self) -> float:
        return math.sqrt(max(self.branch_length_m**2 - self.attach_radius_m**2, 0.0))

    def azimuths(self) -> np.ndarray:
        n = self.n_branches
        return np.pi / n + 2 * np.pi * np.arange(n) / n

    def attach_points_local(self) -> np.ndarray:
        """Attachment points in the antenna frame (origin at the ring centre): on the top face."""
        az = self.azimuths()
        r = self.attach_radius_m
        return np.stack([r * np.cos(az), r * np.sin(az), np.full_like(az, self.antenna_height_m / 2)], 1)

    def branch_dirs(self) -> np.ndarray:
        """Unit vectors from the split point to each attachment point (at rest)."""
        az = self.azimuths()
        r, h, L = self.attach_radius_m, self.branch_drop_m, self.branch_length_m
        return np.stack([r * np.cos(az) / L, r * np.sin(az) / L, np.full_like(az, -h / L)], 1)

    def antenna_center0(self) -> np.ndarray:
        return np.array([0.0, 0.0, -self.tether_length_m - self.branch_drop_m - self.antenna_height_m / 2])

    def antenna_inertia(self) -> np.ndarray:
        m, ro, ri, h = self.antenna_mass_kg, self.antenna_r_out_m, self.antenna_r_in_m, self.antenna_height_m
        izz = 0.5 * m * (ro**2 + ri**2)
        ixx = m * ((ro**2 + ri**2) / 4 + h**2 / 12)
        return np.array([ixx, ixx, izz])


def bridle_problem(attach_radius_m, branch_length_m, antenna_r_out_m, antenna_r_in_m
                   ) -> tuple[int, str, float, str] | None:
    """None if the ring and the bridle can be built, else (index of the first configuration that cannot, field,
    value, reason). Scalars or arrays of one value per configuration (vectorised: a million-row table is
    checked in milliseconds). Only the relations between fields: each field's own range is its Param's."""
    ar, bl, ro, ri = np.broadcast_arrays(*(np.atleast_1d(np.asarray(x, dtype=float)) for x in (
        attach_radius_m, branch_length_m, antenna_r_out_m, antenna_r_in_m)))
    tests = (
        ("antenna_r_in_m", ri, ~(ri < ro), lambda i: f"antenna_r_in_m must be in [0, antenna_r_out_m = {ro[i]})"),
        ("attach_radius_m", ar, ~(ar < bl), lambda i: f"attach_radius_m must be in (0, branch_length_m = {bl[i]}): "
         "a branch cannot reach a point farther than its length"),
        ("attach_radius_m", ar, ar > ro, lambda i: f"attach_radius_m must be <= antenna_r_out_m = {ro[i]}: the "
         "branches attach to the ring"),
    )
    for name, values, bad, reason in tests:
        if bad.any():
            i = int(np.argmax(bad))
            return i, name, values[i].item(), reason(i)
    return None


def _f(x) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.atleast_1d(x))


def _rod_inertial(m: float, L: float, d: float, u: np.ndarray) -> str:
    """Inertial of a thin uniform rod from the body origin along unit u, length L, given as fullinertia
    about its centre in the (world-aligned) body frame."""
    r = d / 2
    i_ax = 0.5 * m * r**2
    i_tr = m * (3 * r**2 + L**2) / 12
    u = np.asarray(u, float)
    I = i_tr * np.eye(3) + (i_ax - i_tr) * np.outer(u, u)
    full = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
    return f'<inertial pos="{_f(u * L / 2)}" mass="{m:.9g}" fullinertia="{_f(full)}"/>'


def rigid_bridle_inertia(g: Geometry):
    """COM, full inertia about it (antenna frame) and mass of the antenna + straight branch rods."""
    split = np.array([0.0, 0.0, g.branch_drop_m + g.antenna_height_m / 2])
    att = g.attach_points_local()
    mb = g.tether_mass_per_m * g.branch_length_m
    parts = [(g.antenna_mass_kg, np.zeros(3), np.diag(g.antenna_inertia()))]
    r = g.tether_diameter_m / 2
    for j in range(g.n_branches):
        u = (att[j] - split) / g.branch_length_m
        i_ax, i_tr = 0.5 * mb * r**2, mb * (3 * r**2 + g.branch_length_m**2) / 12
        parts.append((mb, (split + att[j]) / 2, i_tr * np.eye(3) + (i_ax - i_tr) * np.outer(u, u)))
    M = sum(p[0] for p in parts)
    com = sum(p[0] * p[1] for p in parts) / M
    I = np.zeros((3, 3))
    for m, c, Ic in parts:
        dlt = c - com
        I += Ic + m * (dlt @ dlt * np.eye(3) - np.outer(dlt, dlt))
    return com, [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]], M


@dataclass
class Built:
    geom: Geometry
    xml: str
    mj: object                       # mujoco.MjModel
    link_body: np.ndarray            # body ids of all tether links (main then branches)
    link_axis_local: np.ndarray      # [n_link_bodies, 3] unit axis in the body frame (upper end -> lower end)
    link_len: np.ndarray             # [n_link_bodies]
    n_main: int
    antenna_body: int
    drone_body: int
    slide_dofs: np.ndarray           # dof addresses of the slide joints (x[, y, z])
    ball_dofs: np.ndarray            # dof addresses of every ball joint (3 per ball)
    ball_jnts: np.ndarray            # joint ids of every ball joint
    top_ball_qpos: int               # qpos address of the top ball joint quaternion
    branch_end_body: np.ndarray      # last link body of each branch
    branch_end_local: np.ndarray     # [n_branches, 3] lower end of that link, in its body frame
    attach_local: np.ndarray         # [n_branches, 3] antenna-frame attachment points
    subtree_mass: float              # tether + antenna mass (everything below the drone)
    virt_center: np.ndarray          # [E, 3] rigid-bridle drag elements: centres in the antenna body frame
    virt_axis: np.ndarray            # [E, 3] their unit axes (antenna body frame)
    virt_len: np.ndarray             # [E]
    damp_mult: np.ndarray            # per ball dof: multiplier of `damping` (and per ball joint of stiffness)
    stiff_mult: np.ndarray
    info: dict = field(default_factory=dict)


IND = "  "
DOWN = np.array([0.0, 0.0, -1.0])


def _link_open(name: str, pos, u, L: float, m: float, d: float, depth: int) -> list[str]:
    """Opening lines of one rigid link body (ball joint at its upper end); the caller closes it."""
    p = IND * depth
    return [f'{p}<body name="{name}" pos="{_f(pos)}">',
            f'{p}  <joint name="j_{name}" type="ball"/>',
            f'{p}  {_rod_inertial(m, L, d, u)}',
            f'{p}  <geom type="capsule" size="{d / 2:.6g}" fromto="0 0 0 {_f(u * L)}" rgba="0.2 0.2 0.2 1"/>']


def _antenna_open(g: Geometry, depth: int, pos, joint_pos, inertial: str) -> list[str]:
    """The antenna body with its ball joint, inertial, ring and fin geoms (massless); the caller closes it."""
    p = IND * depth
    return [f'{p}<body name="antenna" pos="{_f(pos)}">',
            f'{p}  <joint name="j_antenna" type="ball" pos="{_f(joint_pos)}"/>',
            f'{p}  {inertial}',
            f'{p}  <geom type="cylinder" size="{g.antenna_r_out_m} {g.antenna_height_m / 2}" '
            f'rgba="0.8 0.5 0.1 0.4" mass="0"/>',
            f'{p}  <geom type="box" size="0.15 0.005 0.1" pos="{-g.antenna_r_out_m - 0.15} 0 0" '
            f'rgba="0.1 0.5 0.8 1" mass="0"/>']


def _rigid_antenna(g: Geometry, depth: int) -> list[str]:
    """Bridle + antenna as one body on a ball joint at the split point (the end of the last main link)."""
    split = np.array([0.0, 0.0, g.branch_drop_m + g.antenna_height_m / 2])   # in the antenna frame
    com, full, mass = rigid_bridle_inertia(g)
    inertial = f'<inertial pos="{_f(com)}" mass="{mass:.9g}" fullinertia="{_f(full)}"/>'
    lines = _antenna_open(g, depth, DOWN * g.main_link_len - split, split, inertial)
    p = IND * depth
    att = g.attach_points_local()
    d = g.tether_diameter_m
    lines += [f'{p}  <geom type="capsule" size="{d / 2:.6g}" fromto="{_f(split)} {_f(att[j])}" '
              f'rgba="0.2 0.2 0.2 1" mass="0"/>' for j in range(g.n_branches)]
    return lines + [f"{p}</body>"]


def _branch(g: Geometry, j: int, depth: int) -> list[str]:
    """Branch j of the connect bridle from the split point; branch 0 carries the antenna (the kinematic tree)."""
    u = g.branch_dirs()[j]
    Lb = g.branch_link_len
    lines = []
    for k in range(g.branch_links):
        lines += _link_open(f"b{j}_{k}", DOWN * g.main_link_len if k == 0 else u * Lb, u, Lb,
                            g.tether_mass_per_m * Lb, g.tether_diameter_m, depth + k)
    if j == 0:
        att0 = g.attach_points_local()[0]
        inertial = (f'<inertial pos="0 0 0" mass="{g.antenna_mass_kg:.9g}" '
                    f'diaginertia="{_f(g.antenna_inertia())}"/>')
        lines += _antenna_open(g, depth + g.branch_links, u * Lb - att0, att0, inertial)
        lines.append(IND * (depth + g.branch_links) + "</body>")
    return lines + [IND * (depth + k) + "</body>" for k in reversed(range(g.branch_links))]


def _connect(g: Geometry, j: int) -> str:
    """The connect equality closing branch j (j >= 1) at its attachment point on the antenna."""
    end = g.branch_dirs()[j] * g.branch_link_len
    return (f'    <connect body1="b{j}_{g.branch_links - 1}" body2="antenna" anchor="{_f(end)}" '
            f'solref="{g.eq_timeconst_s} 1" solimp="{g.eq_dmax} {g.eq_dmax} 0.001 0.5 2"/>')


def make_xml(g: Geometry) -> str:
    depth = 2
    Lm = g.main_link_len
    main = []
    for i in range(g.n_links):
        main += _link_open(f"m{i}", np.zeros(3) if i == 0 else DOWN * Lm, DOWN, Lm, g.tether_mass_per_m * Lm,
                           g.tether_diameter_m, depth + i)
    depth_split = depth + g.n_links
    if g.bridle is Bridle.RIGID:
        main += _rigid_antenna(g, depth_split)
        inner, eqs = [], []
    else:
        inner = [ln for j in range(g.n_branches) for ln in _branch(g, j, depth_split)]
        eqs = [_connect(g, j) for j in range(1, g.n_branches)]
    closes = [IND * (depth + i) + "</body>" for i in reversed(range(g.n_links))]
    slide_xml = "\n".join(f'      <joint name="slide{i}" type="slide" axis="{a}"/>'
                          for i, a in enumerate(g.attach_axes.axes))
    equality = "  <equality>\n" + "\n".join(eqs) + "\n  </equality>" if eqs else ""
    nl = "\n"
    return f"""<mujoco model="tether">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{g.dt_s:.9g}" integrator="{g.integrator}" gravity="0 0 {-G}" solver="{g.solver}"
          iterations="{g.solver_iterations}" ls_iterations="{g.ls_iterations}" cone="pyramidal"
          jacobian="{g.jacobian}">
    <flag contact="disable" frictionloss="disable"/>
  </option>
  <default><geom contype="0" conaffinity="0" density="0"/></default>
  <worldbody>
    <body name="drone" pos="0 0 0">
{slide_xml}
      <inertial pos="0 0 0" mass="{g.drone_mass_kg:.9g}" diaginertia="0.1 0.1 0.1"/>
      <geom type="box" size="0.2 0.2 0.05" rgba="0.3 0.3 0.3 1"/>
{nl.join(main)}
{nl.join(inner)}
{nl.join(closes)}
    </body>
  </worldbody>
{equality}
</mujoco>
"""


def _rigid_drag_elements(g: Geometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centres, unit axes, lengths) in the antenna body frame of the straight branch links that the rigid
    bridle carries for the drag: the same elements as the flexible bridle's links at rest."""
    dirs = g.branch_dirs()
    split = np.array([0.0, 0.0, g.branch_drop_m + g.antenna_height_m / 2])
    pairs = [(j, k) for j in range(g.n_branches) for k in range(g.branch_links)]
    centres = np.array([split + dirs[j] * g.branch_link_len * (k + 0.5) for j, k in pairs]).reshape(-1, 3)
    axes = np.array([dirs[j] for j, _ in pairs]).reshape(-1, 3)
    return centres, axes, np.array([g.branch_link_len] * len(pairs))


def build(g: Geometry) -> Built:
    import mujoco

    xml = make_xml(g)
    mj = mujoco.MjModel.from_xml_string(xml)
    bid = lambda n: mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
    jid = lambda n: mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_JOINT, n)  # noqa: E731
    rigid = g.bridle is Bridle.RIGID
    nbr = 0 if rigid else g.n_branches
    names = [f"m{i}" for i in range(g.n_links)] + [f"b{j}_{k}" for j in range(nbr) for k in range(g.branch_links)]
    dirs = g.branch_dirs()
    axes = [DOWN] * g.n_links + [dirs[j] for j in range(nbr) for _ in range(g.branch_links)]
    lens = [g.main_link_len] * g.n_links + [g.branch_link_len] * (nbr * g.branch_links)
    ball_jnts = np.array([jid(f"j_{n}") for n in names] + [jid("j_antenna")])
    ball_dofs = np.concatenate([mj.jnt_dofadr[j] + np.arange(3) for j in ball_jnts])
    slide_dofs = np.array([mj.jnt_dofadr[jid(f"slide{i}")] for i in range(len(g.attach_axes.axes))])
    # the antenna's ball joint replaces the n_branches parallel branch-top joints of the flexible bridle
    mult = np.ones(len(ball_jnts))
    if rigid:
        mult[-1] = g.n_branches
        virt = _rigid_drag_elements(g)
    else:
        virt = np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    drone = bid("drone")
    return Built(
        geom=g, xml=xml, mj=mj,
        link_body=np.array([bid(n) for n in names]),
        link_axis_local=np.array(axes), link_len=np.array(lens), n_main=g.n_links,
        antenna_body=bid("antenna"), drone_body=drone,
        slide_dofs=slide_dofs, ball_dofs=ball_dofs, ball_jnts=ball_jnts,
        top_ball_qpos=int(mj.jnt_qposadr[jid("j_m0")]),
        branch_end_body=np.array([bid(f"b{j}_{g.branch_links - 1}") for j in range(1, nbr)]),
        branch_end_local=np.array([dirs[j] * g.branch_link_len for j in range(1, nbr)]).reshape(-1, 3),
        attach_local=g.attach_points_local()[1:nbr].reshape(-1, 3),
        subtree_mass=float(mj.body_subtreemass[drone] - mj.body_mass[drone]),
        virt_center=virt[0], virt_axis=virt[1], virt_len=virt[2],
        damp_mult=np.repeat(mult, 3), stiff_mult=mult,
        info={"nq": mj.nq, "nv": mj.nv, "nbody": mj.nbody, "neq": mj.neq},
    )
