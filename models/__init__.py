"""Models of the sweep engine. A model is a sub-package `models/<name>/` whose `__init__` defines `MODEL`;
the registered name is the folder name, so adding a model needs no edit anywhere else."""
from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path

from .base import Metric, ModelBase, Output, Param, ParamError, Program

__all__ = ["Metric", "ModelBase", "Output", "Param", "ParamError", "Program", "available", "get_model"]


def available() -> list[str]:
    """Names of the model packages under models/ (no import of their code)."""
    return sorted(m.name for m in pkgutil.iter_modules([str(Path(__file__).parent)]) if m.ispkg)


def get_model(name: str):
    """The MODEL object of `models/<name>/`; a ParamError listing the available models otherwise."""
    names = available()
    if not isinstance(name, str) or name not in names:
        raise ParamError("model", name, f"model must be one of {names}")
    return importlib.import_module(f"{__name__}.{name}").MODEL
