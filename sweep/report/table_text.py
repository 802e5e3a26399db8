"""Tables and times as the text commands print them (`sweep show`, `ls`, `compare`, of sweeps and tunes)."""
from __future__ import annotations

import datetime as _dt

import pandas as pd

from ..errors import InputError


def table_text(df: pd.DataFrame) -> str:
    with pd.option_context("display.width", 160, "display.max_columns", 20, "display.float_format", "{:.6g}".format):
        return df.to_string(index=False)


def columns_option(columns: str | None, df: pd.DataFrame, what: str = "the table") -> list[str]:
    """The columns named by `--columns a,b,c` (InputError naming those `df` lacks)."""
    if not columns:
        return []
    cols = [c.strip() for c in columns.split(",") if c.strip()]
    missing = [c for c in cols if c not in df]
    if missing:
        raise InputError(f"--columns: {missing} are not columns of {what}; it has {list(df.columns)}")
    return cols


def when(stamp) -> str:
    try:
        return _dt.datetime.fromisoformat(str(stamp)).astimezone().strftime("%Y-%m-%d %H:%M")
    except ValueError:
        return str(stamp)
