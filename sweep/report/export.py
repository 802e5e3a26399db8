r"""`sweep export RUN --csv [FILE]`: a run's verified metrics (or traces) as one CSV table for a spreadsheet.

Columns as in the parquet tables (config_id, row, [case], every parameter, every metric, status), rows in
table order; NaN is an empty cell, an infinite value is written `inf` / `-inf`; array-valued parameters
are their JSON text. A column with a declared unit is headed `NAME [UNIT]` (`pitch_final_deg [deg]`,
`zeta [-]` for a dimensionless one): a spreadsheet shows it, and pandas reads the names back with
`df.columns.str.replace(r" \[.*\]$", "", regex=True)`. Without FILE (or with `-`) the table goes to standard
output."""
from __future__ import annotations

import sys
from pathlib import Path

from ..errors import InputError
from ..store.reading import open_run


def export_csv(out, dest: str | None = "-", traces: bool = False) -> str | None:
    """Write the table; returns a line for the terminal when it went to a file (None for stdout)."""
    store = open_run(Path(out))
    damaged: dict = {}
    df = store.load_traces(damaged) if traces else store.load_metrics(damaged)
    what = "traces" if traces else "metrics"
    if df is None:
        raise InputError(f"{str(out)!r} holds no traces (the study's [output] traces was false, or the model "
                         f"records none); export its metrics without --traces")
    note = (f"; {len(damaged)} damaged chunks left out (rerun the study to recompute them)" if damaged else "")
    df = with_units(df)
    if dest in (None, "-"):
        df.to_csv(sys.stdout, index=False)
        sys.stdout.flush()
        if note:
            print(f"sweep: {note[2:]}", file=sys.stderr)
        return None
    path = Path(dest)
    if path.is_dir():
        raise InputError(f"--csv {dest!r} is a folder; give a file name (e.g. {str(path / (what + '.csv'))!r})")
    if path.resolve().is_relative_to(store.out.resolve()):
        raise InputError(f"--csv {dest!r} is inside the run's folder {str(store.out)!r}, which the engine owns; "
                         f"write it elsewhere")
    tmp = path.with_name(f".{path.name}.tmp")
    df.to_csv(tmp, index=False)
    tmp.replace(path)
    return f"sweep: {len(df):,} rows of {what} ({len(df.columns)} columns) written to {str(path)!r}{note}"


def with_units(df):
    """The table with every column that declares a unit (DataFrame.attrs["units"]) headed `NAME [UNIT]`."""
    units = df.attrs.get("units") or {}
    return df.rename(columns=lambda c: f"{c} [{units[c]}]" if units.get(c) else c)
