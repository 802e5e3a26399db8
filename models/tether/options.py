"""The tether model's structural choices as enums (cheap to import: no JAX).

Study files give them as strings (the Param choices are the enum values); the model converts them once, when
it builds a structure, and the rollout compares enum members, never strings.
"""
from __future__ import annotations

import enum

from sweep.model import ParamError


class AttachAxes(enum.StrEnum):
    """Slide joints of the attachment point (the drone)."""
    X = "x"
    XYZ = "xyz"

    @property
    def axes(self) -> tuple[str, ...]:
        """MJCF axis of each slide joint, in dof order."""
        return ("1 0 0",) if self is AttachAxes.X else ("1 0 0", "0 1 0", "0 0 1")


class Integrator(enum.StrEnum):
    """MuJoCo integrators offered (both treat joint damping implicitly); the value is the MJCF name."""
    IMPLICITFAST = "implicitfast"
    EULER = "Euler"


class Solver(enum.StrEnum):
    NEWTON = "Newton"
    CG = "CG"


class Jacobian(enum.StrEnum):
    DENSE = "dense"
    SPARSE = "sparse"
    AUTO = "auto"


class Bridle(enum.StrEnum):
    CONNECT = "connect"   # flexible branches closed by connect equalities
    RIGID = "rigid"       # bridle + antenna one rigid body on a ball joint at the split point


class DragModel(enum.StrEnum):
    """Tether drag law (aero.tether_drag)."""
    PAPER = "paper"
    CROSSFLOW = "crossflow"


class AntennaDrag(enum.StrEnum):
    """Antenna drag law (aero.antenna_drag)."""
    PAPER = "paper"
    PROJECTED = "projected"


class Backend(enum.StrEnum):
    """Implementation of the MuJoCo step: MJX's own JAX code, or MuJoCo Warp through MJX (models/tether/backend.py)."""
    JAX = "jax"
    WARP = "warp"


class MatmulPrecision(enum.StrEnum):
    """float32 matmul precision of the whole rollout."""
    HIGHEST = "highest"
    HIGH = "high"
    DEFAULT = "default"

    @property
    def jax_precision(self) -> str | None:
        """The argument of jax.default_matmul_precision (None: the platform's own)."""
        return None if self is MatmulPrecision.DEFAULT else self.value


def choices(kind: type[enum.StrEnum]) -> tuple[str, ...]:
    """The Param choices of an option: its values, in declaration order."""
    return tuple(member.value for member in kind)


def option(kind: type[enum.StrEnum], name: str, value) -> enum.StrEnum:
    """The member of `kind` that the value of parameter `name` names (ParamError naming the choices if none)."""
    try:
        return kind(value)
    except ValueError:
        raise ParamError(name, value, f"{name} must be one of {list(choices(kind))}") from None
