"""The registered models: installed packages declare them in the entry-point group `sweep.models`
(`name = "package.module:MODEL"`), so a model outside this repository installs and runs with no edit here."""
from __future__ import annotations

from importlib.metadata import entry_points

from .model import ParamError

GROUP = "sweep.models"


def _entry_points() -> dict:
    return {ep.name: ep for ep in entry_points(group=GROUP)}


def available() -> list[str]:
    """Names of the registered models (their code is not imported)."""
    return sorted(_entry_points())


def get_model(name: str):
    """The MODEL object registered under `name`; a ParamError listing the registered models otherwise."""
    eps = _entry_points()
    if not isinstance(name, str) or name not in eps:
        raise ParamError("model", name, f"model must be one of {sorted(eps)}")
    return eps[name].load()
