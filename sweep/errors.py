"""Errors the user can fix: reported as one paragraph and exit code 2, never a traceback."""
from __future__ import annotations

from pathlib import Path

from .model import ParamError


class InputError(ValueError):
    """Bad input (study file, options, output path): what is wrong, the value, and what is allowed."""


class RunError(Exception):
    """A run that started and could not go on (disk full, read-only folder): what was kept, how to go on.
    Not an InputError: the input was fine, the environment failed."""

    def __init__(self, message: str, path: Path | None = None):
        super().__init__(message)
        self.path = path
        self.saved: str = ""


class Stalled(RunError):
    """A chunk that made no progress within its bound (the device or a kernel hangs): the run stops with exit
    code 3; the chunk's rows are not saved, every finished chunk is, and the same command resumes."""

    exit_code = 3


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (exit code 130) or SIGTERM (143) during a run: every finished chunk is saved; the message
    says how many rows and how to resume."""

    def __init__(self, exit_code: int, message: str):
        super().__init__(message)
        self.exit_code = exit_code
        self.message = message


def whole_number(value, name: str, low: int = 1, high: int | None = None, meaning: str = "") -> int:
    """value if it is an int (not a bool) in [low, high]; else an InputError naming it, its value and the
    allowed range (the one check of every count, size and seed the engine takes)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low or (high is not None and value > high):
        allowed = f"in [{low}, {high}]" if high is not None else f">= {low}"
        raise InputError(f"{name} = {value!r} must be an integer {allowed}" + (f" ({meaning})" if meaning else ""))
    return value


SHOWN_CHARS = 60


def shown_value(value) -> str:
    """repr(value), cut to a readable length: a 10 KB override is echoed as its start and its length."""
    r = repr(value)
    return r if len(r) <= 2 * SHOWN_CHARS else f"{r[:SHOWN_CHARS]}...{r[-1]} ({len(r) - 2:,} characters)"


def shorten_value(message: str, value) -> str:
    """message with every echo of repr(value) cut by shown_value."""
    r = repr(value)
    return message.replace(r, shown_value(value)) if len(r) > 2 * SHOWN_CHARS else message


def describe(err: Exception, source: str = "") -> str:
    """One paragraph for the user."""
    where = f"{source}: " if source else ""
    text = str(err).rstrip(".")
    if isinstance(err, RunError):
        return f"Error: {where}{text}. {err.saved or 'Nothing was computed.'}"
    return f"Error: {where}{text}. Nothing was run."


USER_ERRORS = (InputError, ParamError, RunError)
