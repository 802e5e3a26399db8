"""The registered models: installed packages declare them in the entry-point group `sweep.models`
(`name = "package.module:MODEL"`), so a model outside this repository installs and runs with no edit here."""
from __future__ import annotations

import sys
from importlib.metadata import entry_points

from .model import ParamError, missing_members

GROUP = "sweep.models"


def _entry_points() -> dict:
    return {ep.name: ep for ep in entry_points(group=GROUP)}


def available() -> list[str]:
    """Names of the registered models (their code is not imported)."""
    return sorted(_entry_points())


def _load(ep):
    """The entry point's object; a module not yet imported is imported in a thread while the caller waits (a
    model's module imports MuJoCo, JAX, ...: a signal meanwhile stops the command at once, never inside an
    import, sweep/execute/signals.py)."""
    if ep.module in sys.modules:
        return ep.load()
    from .execute.signals import in_thread

    return in_thread(ep.load, "import-model")


def get_model(name: str):
    """The MODEL object registered under `name`; a ParamError listing the registered models otherwise."""
    eps = _entry_points()
    if not isinstance(name, str) or name not in eps:
        raise ParamError("model", name, f"model must be one of {sorted(eps)}")
    model = _load(eps[name])
    missing = missing_members(model)
    if missing:
        raise TypeError(f"model {name!r} ({eps[name].value}) lacks {missing} of the model interface "
                        f"(sweep.model.Model; subclass sweep.model.ModelBase for the defaults)")
    if model.name != name:
        raise TypeError(f"model registered as {name!r} ({eps[name].value}) calls itself {model.name!r}; "
                        f"the entry-point name and the model's name must be the same")
    return model
