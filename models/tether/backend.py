"""The implementation of the MuJoCo step (static parameter `backend`): MJX's JAX code or MuJoCo Warp.

`backend = "warp"` puts the model with `mjx.put_model(mj, impl="warp")`: MJX (3.17 and later) calls the
MuJoCo Warp kernels through XLA's FFI, one kernel per stage over every configuration of the batch, instead of
compiling its JAX code. The same `mjx.step`, `mjx.Model.replace` and `mjx.Data.replace` calls serve both: the
traced per-configuration joint parameters (dof_damping, jnt_stiffness, dof_armature) become batch dimensions of
the Warp model under vmap, and the drag goes through xfrc_applied as with JAX. Warp is float32 only and has no
derivative: the FFI call cannot be differentiated, so reverse-mode gradients (tune) need backend = "jax".

Cheap to import (no JAX, no MuJoCo): `problem()` is what the model's check calls before any compute.
"""
from __future__ import annotations

import importlib.metadata
import importlib.util
import sys

from .options import Backend

MJX_MIN = (3, 17)     # mujoco-mjx that vendors MuJoCo Warp and offers put_model(impl="warp")
NEEDS = ("backend = 'warp' needs mujoco-mjx >= 3.17 with warp-lang (tested: jax 0.11.2, mujoco 4.0.1, "
         "mujoco-mjx 3.17.0, warp-lang 1.18.0: pip install -e '.[warp]')")
LOADED_WITHOUT = ("backend = 'warp': MJX was imported without MuJoCo Warp in this process (a JAX-backend run came "
                  "first, and MJX decides once per process); run the Warp study in a process of its own, e.g. its "
                  "own `sweep run`")
FLOAT64 = "backend = 'warp' runs float32 only (MuJoCo Warp is single precision): precision = 'float64' needs " \
          "backend = 'jax'"
NO_GRADIENT = ("backend = 'warp' has no reverse-mode gradient (MJX's FFI call into MuJoCo Warp cannot be "
               "differentiated): tune and other gradients need backend = 'jax'")


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def _release(version: str) -> tuple[int, ...]:
    out = []
    for part in version.split(".")[:2]:
        digits = "".join(c for c in part if c.isdigit())
        out.append(int(digits or 0))
    return tuple(out)


def problem(backend: Backend) -> str:
    """Why `backend` cannot run in this environment ("" if it can), naming the versions it needs."""
    if backend is not Backend.WARP:
        return ""
    mjx = _version("mujoco-mjx")
    if mjx is None or _release(mjx) < MJX_MIN:
        return f"{NEEDS}; this environment has mujoco-mjx {mjx or 'not installed'}"
    if importlib.util.find_spec("warp") is None:
        return f"{NEEDS}; warp-lang is not importable here (mujoco-mjx {mjx})"
    mjxw = sys.modules.get("mujoco.mjx.warp")
    if mjxw is not None and not getattr(mjxw, "WARP_INSTALLED", True):
        return LOADED_WITHOUT
    return ""


WARP_MAX_CHUNK = 2048    # configurations per evaluation: MuJoCo Warp 3.17 crashed at 4096 on an H100
WARP_MAX_CHUNK_WHY = ("backend = 'warp': MuJoCo Warp through MJX 3.17 ran 256-2048 configurations of the paper "
                      "structure on an H100 and crashed at 4096 (free(): invalid size, then a hang)")
WARP_DENSE_NV_MAX = 60   # MuJoCo Warp refuses opt.jacobian = dense above this nv (its Newton solver's tiles)


def warp_jacobian_note(nv: int, jacobian: str) -> str:
    """What the Warp backend does with a dense Jacobian it cannot take ("" where it can)."""
    if jacobian != "dense" or nv <= WARP_DENSE_NV_MAX:
        return ""
    return (f"backend = 'warp' with nv = {nv} > {WARP_DENSE_NV_MAX}: MuJoCo Warp has no dense Jacobian above "
            f"nv {WARP_DENSE_NV_MAX}, so its sparse one is used (jacobian = 'sparse'; the results are the same "
            "physics, the mass matrix factored in another layout)")


def import_mjx(backend: Backend):
    """Import MJX for a run of `backend`. MJX imports MuJoCo Warp whenever warp-lang is installed, and that
    import defines every Warp kernel (5-12 s of CPU per process); a JAX-backend run does not need it, so MJX is
    then imported with warp-lang hidden (the first import in a process decides; `problem` says so to a Warp
    run that comes later in the same process). warp-lang itself stays importable for other code."""
    if "mujoco.mjx" in sys.modules:
        return
    if backend is Backend.WARP or "warp" in sys.modules:
        import mujoco.mjx  # noqa: F401
        return
    sys.modules["warp"] = None          # makes `import warp` fail inside MJX's import only
    try:
        import mujoco.mjx  # noqa: F401
    finally:
        if sys.modules.get("warp", False) is None:
            del sys.modules["warp"]


def put_model(mj, backend: Backend):
    """The mjx.Model of an MjModel for the backend (JAX asked for explicitly where MJX offers a choice: newer MJX
    may default to Warp on CUDA)."""
    import inspect

    from mujoco import mjx

    if backend is Backend.WARP:
        return mjx.put_model(mj, impl="warp")
    if "impl" in inspect.signature(mjx.put_model).parameters:
        return mjx.put_model(mj, impl="jax")
    return mjx.put_model(mj)


def make_data(mj, m, backend: Backend):
    """A fresh mjx.Data for the model m (Warp builds it from the MjModel mj, JAX from m)."""
    from mujoco import mjx

    if backend is Backend.WARP:
        return mjx.make_data(mj, impl="warp")
    return mjx.make_data(m)


def forward_only(f):
    """f (the rollout of one configuration) with a reverse-mode derivative that fails with NO_GRADIENT, raised
    while the gradient is traced (before any compute), instead of the FFI's own error."""
    import jax

    from sweep.model import ParamError

    g = jax.custom_vjp(f)

    def fwd(p):
        return f(p), None

    def bwd(_, __):
        raise ParamError("backend", Backend.WARP.value, NO_GRADIENT)

    g.defvjp(fwd, bwd)
    return g
