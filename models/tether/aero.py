"""Aerodynamics of tether.md: Reynolds number, a smooth cylinder drag curve, and the drag laws.

All functions are pure JAX and differentiable (smooth |v| with a small epsilon; no branches on data).

Eq. 1   D = 1/2 rho Cd S |V| V        V = air velocity relative to the element (wind - element velocity)
Eq. 2   Re = |V| d / nu
Eq. 3-4 paper model: F_i = xi_i D, xi_i = |cos theta_i|, theta_i the angle between element i and the world
        vertical (a vertical element in a horizontal flow feels the full drag, a horizontal one none)
crossflow model: only the velocity component normal to the element makes pressure drag (Cd from Re of the
        normal component); the tangential component gives skin friction 1/2 rho cf (pi d L) |V_t| V_t.
antenna: the paper's front-surface law (xi of Eq. 3 applied to the ring's tilt) or the projected area.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .options import AntennaDrag, DragModel

EPS_V2 = 1e-8   # (m/s)^2 added under the square root of |V|^2: smooth, differentiable at V = 0

# Cylinder curve: White's correlation Cd = 1 + 10 Re^(-2/3) (sub-critical, 1 < Re < 2e5), blended smoothly
# (logistic in ln Re, centre 3e5, width 0.1) into the post-crisis value 0.35. Values: Re 1e3 -> 1.10,
# Re 1e4 -> 1.02, Re 1e5 -> 1.00, Re 3e5 -> 0.68, Re 4e5 -> 0.39 (paper read 1.4 at 1e3 and 0.4 at 4e5).
RE_CRIT = 3.0e5
RE_WIDTH = 0.1
CD_POST = 0.35


def vnorm(v):
    return jnp.sqrt(jnp.sum(v * v, axis=-1) + EPS_V2)


def reynolds(speed, d, nu):
    return speed * d / nu


def cd_cylinder(re):
    re = jnp.maximum(re, 1.0)
    sub = 1.0 + 10.0 * re ** (-2.0 / 3.0)
    # jax.nn.sigmoid, not 1/(1+exp(-z)): at low Re exp overflows float32 and the gradient becomes inf/inf = NaN
    s = jax.nn.sigmoid((jnp.log(re) - jnp.log(RE_CRIT)) / RE_WIDTH)
    return sub * (1.0 - s) + CD_POST * s


def cd_or_override(re, override):
    """Cd from the curve, unless the override is > 0 (fixed Cd)."""
    return jnp.where(override > 0, override, cd_cylinder(re))


def tether_drag(v_rel, axis, length, d, rho, nu, cd_override, cf, model: DragModel):
    """Drag force on straight tether elements. v_rel [..., 3] air velocity relative to the element centre,
    axis [..., 3] unit element axis, length [...]. Returns [..., 3] forces (N)."""
    if model is DragModel.PAPER:
        speed = vnorm(v_rel)
        cd = cd_or_override(reynolds(speed, d, nu), cd_override)
        xi = jnp.abs(axis[..., 2])                      # |cos(angle to the world vertical)|
        return (0.5 * rho * d * length * cd * xi * speed)[..., None] * v_rel
    if model is DragModel.CROSSFLOW:
        vt_s = jnp.sum(v_rel * axis, axis=-1)
        vt = vt_s[..., None] * axis
        vn = v_rel - vt
        sn = vnorm(vn)
        cd = cd_or_override(reynolds(sn, d, nu), cd_override)
        fn = (0.5 * rho * d * length * cd * sn)[..., None] * vn
        ft = (0.5 * rho * jnp.pi * d * length * cf * jnp.sqrt(vt_s**2 + EPS_V2))[..., None] * vt
        return fn + ft
    raise TypeError(f"tether drag model must be a DragModel, not {model!r}")


def antenna_drag(v_rel, normal, r_out, r_in, height, rho, nu, cd_override, law: AntennaDrag):
    """Drag on the ring, along the flow, at the ring centre (no moment of its own). v_rel [3] air velocity
    relative to the ring centre, normal [3] unit ring axis (world). The ring's Re uses its outer radius.

    paper      the front surface 2 Ro h scaled like a tether element (Eq. 3): xi = |cos theta|, theta the tilt
               of the ring from level (angle between its axis and the world vertical), F = xi D
    projected  the area the flow sees: 2 Ro h sqrt(1 - c^2) + pi (Ro^2 - Ri^2) |c|, c the cosine between the
               flow and the ring axis (the face comes into the flow as the ring pitches)
    """
    speed = vnorm(v_rel)
    a_front = 2.0 * r_out * height
    if law is AntennaDrag.PAPER:
        area = a_front * jnp.abs(normal[..., 2])
    elif law is AntennaDrag.PROJECTED:
        c = jnp.sum(v_rel * normal, axis=-1) / speed
        a_face = jnp.pi * (r_out**2 - r_in**2)
        area = a_front * jnp.sqrt(jnp.maximum(1.0 - c * c, 0.0) + 1e-12) + a_face * jnp.sqrt(c * c + 1e-12)
    else:
        raise TypeError(f"antenna drag law must be an AntennaDrag, not {law!r}")
    cd = cd_or_override(reynolds(speed, r_out, nu), cd_override)
    return (0.5 * rho * cd * area * speed)[..., None] * v_rel


def fin_force(v_rel, normal, area, lift_slope, cd_plate, rho):
    """Normal force on a flat plate (the tail fin): linear lift slope at small incidence plus cross-flow
    drag at large incidence, F = 1/2 rho S (a |V_t| V_n + cd |V_n| V_n) n, V_n = V.n."""
    vn = jnp.sum(v_rel * normal, axis=-1)
    vt = v_rel - vn[..., None] * normal
    st = vnorm(vt)
    f = 0.5 * rho * area * (lift_slope * st * vn + cd_plate * jnp.sqrt(vn * vn + EPS_V2) * vn)
    return f[..., None] * normal
