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

Joint-space mass M_q: each link is a point mass at the midpoint of its DH segment o_{i-1} -> o_i plus an
isotropic rotational inertia m_i r_i^2 (r_i = `gyration_m`, default 0.25 m) and a reflected rotor inertia
`armature_kgm2` per joint. The spec gives link masses only, so this is a deliberately crude stand-in; a
user robot can set its own gyration radii and armature.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from ..base import ParamError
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
    gyration_m: tuple  # m per link
    armature_kgm2: tuple  # kg m^2 per joint
    home_deg: tuple   # a comfortable milling posture: default joints and the IK seed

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
        data = tomllib.loads(p.read_text())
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
    )


def resolve_robot(name: str, where: str = "") -> Robot:
    if name in BUILTIN:
        return BUILTIN[name]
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


def frames(robot: Robot, q_rad, tool_length_m=0.0, tool_offset_m=0.0, tilt_rad=0.0):
    """Origins o_0..o_6 [7,3], joint axes z_0..z_5 [6,3], tool rotation R_tool [3,3] (z = tool axis),
    tool tip [3]."""
    T = jnp.eye(4, dtype=q_rad.dtype)
    origins, axes = [T[:3, 3]], []
    for i in range(robot.n):
        axes.append(T[:3, 2])
        T = T @ _dh(q_rad[i] + robot.offset[i], robot.d[i], robot.a[i], robot.alpha[i])
        origins.append(T[:3, 3])
    R6 = T[:3, :3]
    Rt = R6 @ tool_rotation(jnp.asarray(tilt_rad, q_rad.dtype))
    tip = T[:3, 3] + tool_offset_m * R6[:, 2] + tool_length_m * Rt[:, 2]
    return jnp.stack(origins), jnp.stack(axes), Rt, tip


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


def joint_mass_matrix(robot: Robot, origins, axes):
    """M_q [6,6] from point masses at link midpoints, isotropic link inertia and armature."""
    n = robot.n
    Mq = jnp.diag(jnp.asarray(robot.armature_kgm2, dtype=origins.dtype))
    for k in range(n):
        com = 0.5 * (origins[k] + origins[k + 1])
        Jc = _jv_point(origins, axes, com, k + 1)
        Jw = jnp.where(jnp.arange(n) <= k, 1.0, 0.0)[None, :] * axes.T
        Mq = Mq + robot.mass[k] * (Jc.T @ Jc + robot.gyration_m[k] ** 2 * (Jw.T @ Jw))
    return Mq


def conditioning(G):
    """27 det / trace^3 of an SPD 3x3: 1 for isotropic, ~27 lambda_min/lambda_max when ill-conditioned."""
    tr = G[0, 0] + G[1, 1] + G[2, 2]
    _, det = sym_inv3(G)
    return 27.0 * det / tr**3


def cartesian(robot: Robot, q_rad, tool_length_m=0.0, tool_offset_m=0.0, tilt_rad=0.0):
    """Tool-tip K, M, C [3,3] in the robot base frame, the tool axis [3], the tip [3] and the
    conditioning of the compliance J_v K_theta^-1 J_v^T (small: near-singular posture)."""
    origins, axes, Rt, tip = frames(robot, q_rad, tool_length_m, tool_offset_m, tilt_rad)
    Jv = _jv_point(origins, axes, tip, robot.n)
    kinv = jnp.asarray([1.0 / k for k in robot.k_theta], dtype=q_rad.dtype)
    cinv = jnp.asarray([1.0 / c for c in robot.c_theta], dtype=q_rad.dtype)
    G = (Jv * kinv) @ Jv.T
    H = (Jv * cinv) @ Jv.T
    K, _ = sym_inv3(G)
    C, _ = sym_inv3(H)
    Mq = joint_mass_matrix(robot, origins, axes)
    Minv_JT = jnp.linalg.solve(Mq, Jv.T)
    M, _ = sym_inv3(Jv @ Minv_JT)
    sym = lambda X: 0.5 * (X + X.T)  # noqa: E731
    return sym(K), sym(M), sym(C), Rt[:, 2], tip, conditioning(G)
