"""The models that ship with the sweep engine, one sub-package each; each defines `MODEL` and is registered in
the entry-point group `sweep.models` (pyproject.toml)."""
