"""fit_trace's target: a measured trace from a file, put on the simulated time samples."""
from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd

from ..errors import InputError

TARGET_SUFFIXES = (".csv", ".parquet", ".pq")


class TargetTrace(NamedTuple):
    """The target per channel on the simulated samples, and a 0/1 mask of the samples the target covers."""

    values: dict
    mask: object


def read_table(path: str, base: Path) -> pd.DataFrame:
    """The file as a table (relative names are tried in the current folder, then next to the study)."""
    if "\x00" in path:
        raise InputError("target: the file name contains a NUL character")
    p = Path(path)
    if p.suffix.lower() not in TARGET_SUFFIXES:
        raise InputError(f"target = {path[:100]!r} must be a {' or '.join(TARGET_SUFFIXES)} file")
    if not p.is_absolute() and not p.exists():
        p = base / p
    if not p.is_file():
        raise InputError(f"target = {path[:100]!r}: file not found")
    try:
        return pd.read_parquet(p) if p.suffix.lower() in (".parquet", ".pq") else pd.read_csv(p)
    except Exception as e:
        raise InputError(f"target = {path[:100]!r} cannot be read as {p.suffix.lower()[1:]} "
                         f"({e.__class__.__name__})") from None


def load_target_file(path: str, channels, base: Path, time: str) -> pd.DataFrame:
    """The measured trace: the time column `time` (strictly increasing) and the channels, as floats.
    Nothing of the file's content goes into an error message (a study file from elsewhere must not be able
    to print the first line of an arbitrary file)."""
    df = read_table(path, base)
    columns = [time, *channels]
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise InputError(f"target = {path[:100]!r} lacks the columns {missing} (it has {len(df.columns)} "
                         f"columns); it needs {time} and {list(channels)}")
    try:
        df = df[columns].astype(float).dropna()
    except (TypeError, ValueError):
        raise InputError(f"target = {path[:100]!r}: the columns {time} and {list(channels)} must hold "
                         f"numbers") from None
    if len(df) < 2 or not np.all(np.diff(df[time].to_numpy()) > 0):
        raise InputError(f"target = {path[:100]!r}: {time} must hold at least two strictly increasing times")
    return df


def resample_target(target_df: pd.DataFrame, t_model: np.ndarray, channels, time: str, name: str,
                    dtype) -> TargetTrace:
    """The file's channels linearly interpolated onto the simulated times; samples outside the file's
    time span are masked out of the loss."""
    tt = target_df[time].to_numpy()
    inside = (t_model >= tt[0]) & (t_model <= tt[-1])
    if inside.sum() < 2:
        raise InputError(f"target = {name!r}: its times [{tt[0]}, {tt[-1]}] s do not overlap the "
                         f"simulated [{t_model[0]}, {t_model[-1]}] s")
    import jax.numpy as jnp

    values = {c: jnp.asarray(np.interp(t_model, tt, target_df[c].to_numpy()), dtype) for c in channels}
    return TargetTrace(values, jnp.asarray(inside, dtype))


def make_target(spec, obj, traces_at, time: str | None, target_df: pd.DataFrame | None) -> TargetTrace:
    """fit_trace's target on the simulated samples. A table of parameter values is simulated with the model
    itself (by the tune's own program: `traces_at(u_rows, inputs)`): the traced parameters it names replace
    the configuration's, a tuned parameter it does not name keeps the configuration's value. A file is put
    on the simulated times (those of a run at the start)."""
    import jax.numpy as jnp

    from ..errors import RunError

    base, fdt = obj.inputs.base, obj.inputs.u_low.dtype
    if target_df is None:
        values = spec.target
        base_t = {**base, **{k: jnp.asarray(v, base[k].dtype) for k, v in values.items()}}
        p_t = jnp.asarray([values.get(n, float(base[n])) for n in spec.names], fdt)
        traces = traces_at(obj.to_u(p_t)[None], obj.inputs._replace(base=base_t))
        target = {c: np.asarray(traces[c][0]) for c in spec.channels}
        bad = [c for c in spec.channels if not np.all(np.isfinite(target[c]))]
        if bad:
            raise RunError(f"the target trace simulated at {values} is not finite in {bad} (the model diverged "
                           f"there); give target values the model runs at, or a target file")
        return TargetTrace({c: jnp.asarray(v, fdt) for c, v in target.items()},
                           jnp.ones_like(jnp.asarray(target[spec.channels[0]], fdt)))
    t_model = traces_at(obj.to_u(jnp.asarray(spec.init, fdt))[None], obj.inputs)[time][0]
    return resample_target(target_df, t_model, spec.channels, time, spec.target, fdt)
