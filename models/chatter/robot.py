"""Serial robot at the tool tip: DH kinematics, translational Jacobian, Cartesian stiffness, mass and damping.

Standard DH: T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i), theta_i = q_i + offset_i.
Tool mounting: the spindle axis sits `tool_offset_m` out along the flange axis z6 and is tilted by
`spindle_tilt_deg` about the flange y6 axis (0: along z6; 90: perpendicular to the flange, a common
robotic-milling mount); the tip is `tool_length_m` further along the tool axis (spindle -> tip):
    R_tool = R6 Ry(tilt),  tip = o6 + tool_offset z6 + tool_length z_tool.
With tilt 0 and no offset the rotation about the tool axis is joint 6 alone and cannot change K.

    K = (J_v K_theta^-1 J_v^T)^-1     translational Cartesian stiffness (3x3) [N/m]
    C = (J_v C_theta^-1 J_v^T)^-1     the same series-element map for joint damping [N s/m]
    M = (J_v M_q^-1 J_v^T)^-1         translational operational-space (apparent) mass [kg]

J_v is the 3x6 translational Jacobian of the tool tip (closed form: z_{i-1} x (p_tip - o_{i-1})). The 3x3
block of the 6x6 Cartesian stiffness is a different (stiffer) thing and is not used.

Joint-space mass M_q = sum_i m_i J_ci^T J_ci + J_wi^T R_i I_i R_i^T J_wi from each link's mass, centre of mass
r_i (link frame i, i.e. the frame after joint i) and inertia tensor I_i about the centre of mass (link frame
axes), plus a reflected rotor inertia `armature_kgm2` per joint. A user robot without `com_m` falls back
to point masses at the DH segment midpoints with an isotropic inertia m r^2 (r = `gyration_m`).

Built-in KR500 (kinematics, joint stiffness/damping and link masses as in README.md): joint limits (KUKA
axis angles, A = q + axis_offset_deg), centres of mass and inertia tensors from the same public robot
definition, the KUKA KR500 block of
`RobotMillinginteractiveCouplingSimulation/Robot_Model.m` in github.com/GBT-ADL/
Interactive-Coupling-Simulation-for-Robotic-Milling (commit 74cad82d), a Robotics Toolbox SerialLink model.
"""
from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from sweep.model import ParamError
from .linalg3 import sym_inv3


@dataclass(frozen=True)
class Robot:
    name: str
    d: tuple          # m
    a: tuple          # m
    alpha: tuple      # rad
    offset: tuple     # rad, theta_i = q_i + offset_i
    k_theta: tuple    # N m/rad
    c_theta: tuple    # N m s/rad
    mass: tuple       # kg per link
    gyration_m: tuple  # m per link (only without com_m)
    armature_kgm2: tuple  # kg m^2 per joint
    home_deg: tuple   # a comfortable milling posture: default joints and the IK reference posture
    q_min_deg: tuple = (-1e9,) * 6   # joint limits (inclusive), in axis angles A = q + axis_offset_deg
    q_max_deg: tuple = (1e9,) * 6
    axis_offset_deg: tuple = (0.0,) * 6  # controller axis angle minus the model's joint angle q
    com_m: tuple | None = None       # 6 x (x, y, z): centre of mass in link frame i
    inertia_kgm2: tuple | None = None  # 6 x (ixx, iyy, izz, ixy, ixz, iyz) about the centre of mass

    @property
    def n(self) -> int:
        return len(self.d)


KR500 = Robot(
    name="kr500",
    d=(0.479, 0.0, 0.0, -1.025, 0.0, -0.377),
    a=(0.5, 1.3, 0.055, 0.0, 0.0, 0.0),
    alpha=(-math.pi / 2, 0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, math.pi),
    offset=(0.0, -math.pi / 2, math.pi, 0.0, 0.0, math.pi),
    k_theta=(2.3e6, 8.6e6, 2.8e6, 3.0e6, 0.2e6, 0.9e6),
    c_theta=(1.9e3, 1.4e3, 0.6e3, 1.9e3, 1.4e3, 1.4e3),
    mass=(558.0, 485.0, 311.0, 86.0, 48.0, 7.0),
    gyration_m=(0.25,) * 6,
    armature_kgm2=(0.0,) * 6,
    home_deg=(0.0, 20.0, 20.0, 0.0, 50.0, 0.0),
    q_min_deg=(-185.0, -130.0, -100.0, -350.0, -120.0, -350.0),
    q_max_deg=(185.0, 20.0, 144.0, 350.0, 120.0, 350.0),
    # KUKA axis angles: the mastering posture A2 = -90, A3 = +90 deg (upper arm vertical, forearm
    # horizontal) is q2 = q3 = 0 of this DH model, and both turn the same way
    axis_offset_deg=(0.0, -90.0, 90.0, 0.0, 0.0, 0.0),
    com_m=((-0.409, 0.205, 0.035), (-0.847, 0.0, -0.310), (-0.033, -0.010, 0.043),
           (0.0, 0.266, -0.011), (0.0, -0.038, -0.052), (0.0, 0.0, -0.027)),
    inertia_kgm2=((31.479, 59.845, 65.161, -11.062, 9.269, 1.849),
                  (13.322, 113.722, 112.739, 11.567, -0.293, -0.251),
                  (27.449, 25.058, 10.561, -0.109, -0.301, 0.980),
                  (2.783, 3.471, 1.423, 0.0, 0.172, 0.0),
                  (0.700, 0.684, 0.438, 0.0, 0.0, 0.112),
                  (0.018, 0.018, 0.034, 0.0, 0.0, 0.0)),
)

BUILTIN = {"kr500": KR500}

_REQUIRED = ("d", "a", "alpha_deg", "offset_deg", "k_theta", "c_theta", "mass")


def load_robot(path: str | Path, where: str = "") -> Robot:
    """A user robot from a TOML table (see README): DH lists, joint stiffness/damping, link masses."""
    p = Path(path)
    if not p.is_file():
        raise ParamError("robot", str(path), "robot must be 'kr500', 'matrix' or the path of a robot TOML file "
                         "(file not found)", where)
    try:
        text = p.read_text()
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ParamError("robot", str(path), f"robot TOML file must be valid TOML ({e})", where) from None
    tab = data.get("robot", data)
    missing = [k for k in _REQUIRED if k not in tab]
    if missing:
        raise ParamError("robot", str(path), f"robot TOML needs the keys {list(_REQUIRED)}; missing {missing}", where)

    def vec(key, default=None, positive=False):
        v = tab.get(key, default)
        try:
            arr = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise ParamError(f"robot.{key}", v, "must be a list of 6 numbers", str(path)) from None
        if arr.shape != (6,) or not np.isfinite(arr).all():
            raise ParamError(f"robot.{key}", v, "must be a list of 6 finite numbers (6-axis robots only)", str(path))
        if positive and not (arr > 0).all():
            raise ParamError(f"robot.{key}", v, "every entry must be > 0", str(path))
        return tuple(float(x) for x in arr)

    def rows(key, width):
        v = tab.get(key)
        if v is None:
            return None
        try:
            arr = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise ParamError(f"robot.{key}", v, f"must be 6 lists of {width} numbers", str(path)) from None
        if arr.shape != (6, width) or not np.isfinite(arr).all():
            raise ParamError(f"robot.{key}", v, f"must be 6 lists of {width} finite numbers", str(path))
        return tuple(tuple(float(x) for x in r) for r in arr)

    com, inertia = rows("com_m", 3), rows("inertia_kgm2", 6)
    if (com is None) != (inertia is None):
        raise ParamError("robot.com_m", tab.get("com_m"), "com_m and inertia_kgm2 go together (give both or "
                         "neither)", str(path))
    q_min, q_max = vec("q_min_deg", [-1e9] * 6), vec("q_max_deg", [1e9] * 6)
    if not all(lo < hi for lo, hi in zip(q_min, q_max)):
        raise ParamError("robot.q_min_deg", list(q_min), "every joint needs q_min_deg < q_max_deg", str(path))
    return Robot(
        name=str(tab.get("name", p.stem)),
        d=vec("d"), a=vec("a"),
        alpha=tuple(math.radians(x) for x in vec("alpha_deg")),
        offset=tuple(math.radians(x) for x in vec("offset_deg")),
        k_theta=vec("k_theta", positive=True), c_theta=vec("c_theta", positive=True),
        mass=vec("mass", positive=True),
        gyration_m=vec("gyration_m", [0.25] * 6, positive=True),
        armature_kgm2=vec("armature_kgm2", [0.0] * 6),
        home_deg=vec("home_deg", list(KR500.home_deg)),
        q_min_deg=q_min, q_max_deg=q_max, axis_offset_deg=vec("axis_offset_deg", [0.0] * 6),
        com_m=com, inertia_kgm2=inertia,
    )


HASH_SEP = "#sha256="


def robot_token(name: str, where: str = "") -> str:
    """The `robot` parameter's canonical value: a built-in name or 'matrix' as is, a robot file as
    'path#sha256=<first 16 hex digits of its content>', so that the study's configuration ids (and with
    them the check that refuses to resume into old results) change when the file's content does."""
    if not isinstance(name, str) or name in BUILTIN or name == "matrix":
        return name
    path = name.split(HASH_SEP)[0]
    if not path.endswith(".toml"):
        raise ParamError("robot", name, "robot must be 'kr500', 'matrix' or the path of a robot TOML file "
                         "(*.toml)", where)
    p = Path(path)
    if not p.is_file():
        raise ParamError("robot", path, "robot must be 'kr500', 'matrix' or the path of a robot TOML file "
                         "(file not found)", where)
    return f"{path}{HASH_SEP}{hashlib.sha256(p.read_bytes()).hexdigest()[:16]}"


def resolve_robot(name: str, where: str = "") -> Robot:
    if name in BUILTIN:
        return BUILTIN[name]
    if isinstance(name, str) and HASH_SEP in name:
        path, digest = name.split(HASH_SEP)
        now = robot_token(path, where)
        if now != name:
            raise ParamError("robot", name, f"the robot file changed after the study was loaded (content "
                             f"sha256 now {now.split(HASH_SEP)[1]}); load the study again", where)
        return load_robot(path, where)
    if isinstance(name, str) and name.endswith(".toml"):
        return load_robot(name, where)
    raise ParamError("robot", name, "robot must be 'kr500', 'matrix' or the path of a robot TOML file (*.toml)",
                     where)


def _dh(theta, d, a, alpha):
    ct, st = jnp.cos(theta), jnp.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    z, o = jnp.zeros_like(theta), jnp.ones_like(theta)
    return jnp.stack([
        jnp.stack([ct, -st * ca, st * sa, a * ct]),
        jnp.stack([st, ct * ca, -ct * sa, a * st]),
        jnp.stack([z, z + sa, z + ca, z + d]),
        jnp.stack([z, z, z, o]),
    ])


def tool_rotation(tilt_rad):
    c, s = jnp.cos(tilt_rad), jnp.sin(tilt_rad)
    z, o = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.stack([jnp.stack([c, z, s]), jnp.stack([z, o, z]), jnp.stack([-s, z, c])])


def link_poses(robot: Robot, q_rad):
    """Origins o_0..o_6 [7,3], joint axes z_0..z_5 [6,3] and link rotations R_1..R_6 [6,3,3] (base frame)."""
    T = jnp.eye(4, dtype=q_rad.dtype)
    origins, axes, rots = [T[:3, 3]], [], []
    for i in range(robot.n):
        axes.append(T[:3, 2])
        T = T @ _dh(q_rad[i] + robot.offset[i], robot.d[i], robot.a[i], robot.alpha[i])
        origins.append(T[:3, 3])
        rots.append(T[:3, :3])
    return jnp.stack(origins), jnp.stack(axes), jnp.stack(rots)


def frames(robot: Robot, q_rad, tool_length_m=0.0, tool_offset_m=0.0, tilt_rad=0.0):
    """Origins o_0..o_6 [7,3], joint axes z_0..z_5 [6,3], tool rotation R_tool [3,3] (z = tool axis),
    tool tip [3]."""
    origins, axes, rots = link_poses(robot, q_rad)
    R6 = rots[-1]
    Rt = R6 @ tool_rotation(jnp.asarray(tilt_rad, q_rad.dtype))
    tip = origins[-1] + tool_offset_m * R6[:, 2] + tool_length_m * Rt[:, 2]
    return origins, axes, Rt, tip


def fk(robot: Robot, q_rad, tool_length_m=0.0, tool_offset_m=0.0, tilt_rad=0.0):
    """Tool tip position [3] and tool rotation [3,3] (columns x, y, z; z = tool axis)."""
    _, _, Rt, tip = frames(robot, q_rad, tool_length_m, tool_offset_m, tilt_rad)
    return tip, Rt


def _jv_point(origins, axes, point, upto):
    """Translational Jacobian [3,6] of a point fixed to link `upto` (joints > upto do not move it)."""
    cols = []
    for i in range(axes.shape[0]):
        c = jnp.cross(axes[i], point - origins[i])
        cols.append(c if i < upto else jnp.zeros_like(c))
    return jnp.stack(cols, axis=1)


def jacobian(robot: Robot, q_rad, tool_length_m=0.0, tool_offset_m=0.0, tilt_rad=0.0):
    """Geometric Jacobian of the tool tip: J_v [3,6] (m/rad), J_w [3,6]."""
    origins, axes, _, tip = frames(robot, q_rad, tool_length_m, tool_offset_m, tilt_rad)
    return _jv_point(origins, axes, tip, robot.n), axes.T


def _inertia_matrix(v):
    ixx, iyy, izz, ixy, ixz, iyz = v
    return ((ixx, ixy, ixz), (ixy, iyy, iyz), (ixz, iyz, izz))


def joint_mass_matrix(robot: Robot, origins, axes, rots=None):
    """M_q [6,6]: links with centre of mass and inertia tensor (or the point-mass fallback), plus armature."""
    n = robot.n
    Mq = jnp.diag(jnp.asarray(robot.armature_kgm2, dtype=origins.dtype))
    for k in range(n):
        Jw = jnp.where(jnp.arange(n) <= k, 1.0, 0.0)[None, :] * axes.T
        if robot.com_m is None:
            com = 0.5 * (origins[k] + origins[k + 1])
            Iw = robot.gyration_m[k] ** 2 * robot.mass[k] * jnp.eye(3, dtype=origins.dtype)
        else:
            R = rots[k]
            com = origins[k + 1] + R @ jnp.asarray(robot.com_m[k], origins.dtype)
            Iw = R @ jnp.asarray(_inertia_matrix(robot.inertia_kgm2[k]), origins.dtype) @ R.T
        Jc = _jv_point(origins, axes, com, k + 1)
        Mq = Mq + robot.mass[k] * (Jc.T @ Jc) + Jw.T @ Iw @ Jw
    return Mq


def conditioning(G):
    """27 det / trace^3 of an SPD 3x3: 1 for isotropic, ~27 lambda_min/lambda_max when ill-conditioned."""
    tr = G[0, 0] + G[1, 1] + G[2, 2]
    _, det = sym_inv3(G)
    return 27.0 * det / tr**3


def cartesian(robot: Robot, q_rad, tool_length_m=0.0, tool_offset_m=0.0, tilt_rad=0.0):
    """Tool-tip K, M, C [3,3] in the robot base frame, the tool axis [3], the tip [3] and the
    conditioning of the compliance J_v K_theta^-1 J_v^T (small: near-singular posture)."""
    origins, axes, rots = link_poses(robot, q_rad)
    _, _, Rt, tip = frames(robot, q_rad, tool_length_m, tool_offset_m, tilt_rad)
    Jv = _jv_point(origins, axes, tip, robot.n)
    kinv = jnp.asarray([1.0 / k for k in robot.k_theta], dtype=q_rad.dtype)
    cinv = jnp.asarray([1.0 / c for c in robot.c_theta], dtype=q_rad.dtype)
    G = (Jv * kinv) @ Jv.T
    H = (Jv * cinv) @ Jv.T
    K, _ = sym_inv3(G)
    C, _ = sym_inv3(H)
    Mq = joint_mass_matrix(robot, origins, axes, rots)
    Minv_JT = jnp.linalg.solve(Mq, Jv.T)
    M, _ = sym_inv3(Jv @ Minv_JT)
    sym = lambda X: 0.5 * (X + X.T)  # noqa: E731
    return sym(K), sym(M), sym(C), Rt[:, 2], tip, conditioning(G)
