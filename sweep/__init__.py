"""GPU-batched parameter sweeps in JAX. `sweep.run("studies/x.toml")` -> pandas DataFrame.

The names below are imported on first use, so that `sweep.cli` can take over Ctrl-C and SIGTERM before
the engine's heavy imports (numpy, pandas, JAX) begin."""
from __future__ import annotations

import importlib

_NAMES = {"load": "api", "load_traces": "api", "run": "api", "InputError": "errors", "Interrupted": "errors",
          "RunError": "errors", "Study": "input.study", "as_study": "input.study"}

__all__ = ["InputError", "Interrupted", "RunError", "Study", "as_study", "load", "load_traces", "run"]


def __getattr__(name: str):
    if name in _NAMES:
        value = getattr(importlib.import_module(f".{_NAMES[name]}", __name__), name)
        globals()[name] = value
        return value
    try:
        return importlib.import_module(f".{name}", __name__)
    except ModuleNotFoundError as e:
        if e.name != f"{__name__}.{name}":
            raise
        raise AttributeError(f"module 'sweep' has no attribute {name!r}") from None
