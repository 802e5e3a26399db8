"""A model package that lives outside this repository, registered the way an installed package is: a folder
holding the package and its `<dist>.dist-info` (METADATA + entry_points.txt in the group `sweep.models`);
with the folder on sys.path (or PYTHONPATH), importlib.metadata finds the entry point.

The model (`ext_decay`, x(t) = x0 exp(-t / tau_s)) is a plain class, not a ModelBase subclass: it implements
the Model Protocol of sweep.model itself. `ext_broken` is registered too and lacks `build`.

Fault injection for the tests lives here, not in the product: with DIE_ONCE_ENV set to a file path, the
first process that traces the model's program creates that file and exits at once (a worker dying while
compiling); every later trace (Ray's retry) runs normally. With HANG_X0_ENV set to a number, a configuration
whose x0_m equals it never finishes: a host callback inside the computation sleeps (a device or kernel that
hangs). With SLOW_X0_ENV set to a number, such a configuration takes 5 s, its callback waking every 10 ms (a
long chunk still running when the command ends). With SLOW_COMPILE_ENV set to a number N, the program holds
a scan of N steps unrolled (its value adds 0 to x): XLA's compile of it takes seconds (a large model's compile).
"""
from __future__ import annotations

import math
from pathlib import Path

PACKAGE = "ext_decay_model"
NAME = "ext_decay"
DIE_ONCE_ENV = "EXT_DECAY_DIE_ONCE"
HANG_X0_ENV = "EXT_DECAY_HANG_X0"
SLOW_X0_ENV = "EXT_DECAY_SLOW_X0"
SLOW_COMPILE_ENV = "EXT_DECAY_SLOW_COMPILE"

_SOURCE = f'''
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from sweep.model import DEFAULT_STATUS, Metric, Output, Param, Program


def _die_once():
    marker = os.environ.get({DIE_ONCE_ENV!r})
    if not marker:
        return
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return
    os._exit(1)


def _hang_at(x0):
    hang = os.environ.get({HANG_X0_ENV!r})
    if hang is not None and np.any(np.asarray(x0) == float(hang)):
        time.sleep(3600)
    slow = os.environ.get({SLOW_X0_ENV!r})
    if slow is not None and np.any(np.asarray(x0) == float(slow)):
        for _ in range(500):
            time.sleep(0.01)
    return np.asarray(x0)


class Decay:
    name = {NAME!r}
    description = "x(t) = x0 exp(-t / tau_s), sampled at n_steps points"
    params = (Param("x0_m", "m", 1.0, low=-10.0, high=10.0),
              Param("tau_s", "s", 1.0, low=0.0, low_open=True, high=100.0),
              Param("duration_s", "s", 2.0, low=0.0, low_open=True, high=100.0),
              Param("n_steps", "-", 20, kind="int", static=True, low=2, high=10000))
    metrics = (Metric("x_final_m", "m", "x at duration_s"),)
    traces = (Metric("t_s", "s", "time"), Metric("x_m", "m", "x(t)"))
    status_codes = DEFAULT_STATUS
    time_trace = "t_s"

    def param(self, name):
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)

    @property
    def static_names(self):
        return tuple(p.name for p in self.params if p.static)

    @property
    def traced_names(self):
        return tuple(p.name for p in self.params if not p.static)

    def check(self, table):
        return None

    def plan_warnings(self, table):
        return []

    def figure_functions(self):
        return {{}}

    def build(self, static):
        n = int(static["n_steps"])

        def evaluate(traced, prepared=None):
            _die_once()  # at trace time: only when the test sets the variable
            t = jnp.linspace(0.0, 1.0, n) * traced["duration_s"]
            x0 = traced["x0_m"]
            if os.environ.get({HANG_X0_ENV!r}) is not None or os.environ.get({SLOW_X0_ENV!r}) is not None:
                x0 = jax.pure_callback(_hang_at, jax.ShapeDtypeStruct(jnp.shape(x0), x0.dtype), x0,
                                       vmap_method="broadcast_all")
            unrolled = int(os.environ.get({SLOW_COMPILE_ENV!r}, "0"))
            if unrolled:
                c, _ = jax.lax.scan(lambda c, _: (jnp.sin(c) * 1.0001 + 0.001 * jnp.cos(c * c), None), x0, None,
                                    length=unrolled, unroll=unrolled)
                x0 = x0 + jnp.where(jnp.abs(c) > 1e30, c, 0.0)
            x = x0 * jnp.exp(-t / traced["tau_s"])
            return Output(metrics={{"x_final_m": x[-1]}}, traces={{"t_s": t, "x_m": x}})

        return Program(evaluate=evaluate, bytes_per_config=64 * n)


class Broken:
    name = "ext_broken"
    description = "registered, but no build()"
    params = ()
    metrics = ()
    traces = ()
    status_codes = DEFAULT_STATUS
    time_trace = None


MODEL = Decay()
BROKEN = Broken()
'''


def install(folder: Path) -> Path:
    """Write the package and its dist-info into `folder`; returns the folder to put on sys.path."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / PACKAGE).mkdir(exist_ok=True)
    (folder / PACKAGE / "__init__.py").write_text(_SOURCE)
    info = folder / f"{PACKAGE}-0.1.dist-info"
    info.mkdir(exist_ok=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {PACKAGE}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[sweep.models]\n{NAME} = {PACKAGE}:MODEL\n"
                                           f"ext_broken = {PACKAGE}:BROKEN\n")
    return folder


def exact_final(x0_m: float, tau_s: float, duration_s: float) -> float:
    return x0_m * math.exp(-duration_s / tau_s)
