"""GPU-batched parameter sweeps in JAX. `sweep.run("studies/x.toml")` -> pandas DataFrame."""
from .api import load, load_traces, run
from .errors import InputError, Interrupted, RunError
from .study import Study, as_study

__all__ = ["InputError", "Interrupted", "RunError", "Study", "as_study", "load", "load_traces", "run"]
