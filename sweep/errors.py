"""Errors the user can fix: reported as one paragraph and exit code 2, never a traceback."""
from __future__ import annotations

from models.base import ParamError


class InputError(ValueError):
    """Bad input (study file, options, output path): what is wrong, the value, and what is allowed."""


def describe(err: Exception, source: str = "") -> str:
    """One paragraph for the user."""
    where = f"{source}: " if source else ""
    if isinstance(err, ParamError) and not isinstance(err, InputError):
        return f"Error: {where}{err}. Nothing was run."
    return f"Error: {where}{err} Nothing was run." if str(err).endswith(".") else \
        f"Error: {where}{err}. Nothing was run."


USER_ERRORS = (InputError, ParamError)
