"""GPU-batched parameter sweeps in JAX. `sweep.run("studies/x.toml")` -> pandas DataFrame."""
from .api import load, load_traces, run
from .errors import InputError

__all__ = ["InputError", "load", "load_traces", "run"]
