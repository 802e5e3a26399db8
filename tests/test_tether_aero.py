"""The antenna drag laws of aero.py against the formulas they implement (pure JAX, no MJX)."""
from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

from sweep_models.tether import aero
from sweep_models.tether.options import AntennaDrag

RHO, NU, CD = 1.225, 1.5e-5, 0.4
RO, RI, H = 1.2, 1.1, 0.1


def ring_axis(pitch_deg, roll_deg=0.0):
    """Unit axis (third column of Ry(pitch) Rx(roll)) of a ring pitched and rolled from level."""
    p, r = math.radians(pitch_deg), math.radians(roll_deg)
    return np.array([math.sin(p) * math.cos(r), -math.sin(r), math.cos(p) * math.cos(r)])


def drag(law, v, axis):
    return np.asarray(aero.antenna_drag(jnp.asarray(v, jnp.float32), jnp.asarray(axis, jnp.float32), RO, RI, H,
                                        RHO, NU, CD, law))


@pytest.mark.parametrize("pitch,roll", [(0.0, 0.0), (10.0, 0.0), (30.0, 0.0), (-20.0, 5.0), (60.0, 30.0)])
@pytest.mark.parametrize("speed", [5.0, 10.0])
def test_paper_law_front_area_times_cos_tilt(pitch, roll, speed):
    v = np.array([-speed, 0.0, 0.0])
    n = ring_axis(pitch, roll)
    tilt = math.acos(n[2])
    expected = 0.5 * RHO * CD * (2 * RO * H) * abs(math.cos(tilt)) * speed * v
    # measured: largest relative error 2.5e-8 (the float32 rounding of the inputs); bound: 2 float32 ulps. The
    # force is a scalar times v, so its zero components are exactly zero
    np.testing.assert_allclose(drag(AntennaDrag.PAPER, v, n), expected, rtol=2.4e-7, atol=0.0)


@pytest.mark.parametrize("pitch", [0.0, 10.0, 30.0, 60.0])
def test_projected_law_edge_plus_face(pitch):
    v = np.array([-10.0, 0.0, 0.0])
    p = math.radians(pitch)
    area = 2 * RO * H * abs(math.cos(p)) + math.pi * (RO**2 - RI**2) * abs(math.sin(p))
    # measured: largest relative error 2.9e-6 (level ring: the 1e-12 that keeps sqrt(c^2) differentiable at c = 0
    # adds 1e-6 of the face area); bound 3.4x that
    np.testing.assert_allclose(drag(AntennaDrag.PROJECTED, v, ring_axis(pitch)), 0.5 * RHO * CD * area * 10.0 * v,
                               rtol=1e-5, atol=0.0)


def test_paper_law_falls_and_projected_law_grows_with_pitch():
    """The feedback of the projected law (the face comes into the flow) that the paper's law does not have."""
    v = np.array([-10.0, 0.0, 0.0])
    fp = [-drag(AntennaDrag.PAPER, v, ring_axis(a))[0] for a in (0.0, 15.0, 30.0)]
    fq = [-drag(AntennaDrag.PROJECTED, v, ring_axis(a))[0] for a in (0.0, 15.0, 30.0)]
    assert fp[0] > fp[1] > fp[2] > 0
    assert fq[0] < fq[1] < fq[2]


def test_a_law_given_as_a_string_is_refused():
    """The laws are enums, converted once when the model builds a structure: a string that reaches the drag
    functions would otherwise be compared by identity and fall through."""
    with pytest.raises(TypeError, match="AntennaDrag"):
        drag("paper", [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    with pytest.raises(TypeError, match="DragModel"):
        aero.tether_drag(jnp.ones((1, 3)), jnp.ones((1, 3)), jnp.ones(1), 0.003, RHO, NU, CD, 0.01, "paper")
