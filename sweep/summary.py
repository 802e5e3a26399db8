"""Summaries a person reads: `sweep show` (one run), `sweep ls` (a results folder), `sweep compare a b`."""
from __future__ import annotations

import datetime as _dt
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import InputError
from .report import metric_names, nan_counts, swept_params, units, values_text
from .store import MANIFEST, read_manifest
from .tune.output import is_tune_output
from .tune.summary import ls_row as tune_ls_row


def _table_text(df: pd.DataFrame) -> str:
    with pd.option_context("display.width", 160, "display.max_columns", 20, "display.float_format", "{:.6g}".format):
        return df.to_string(index=False)


def show(out: Path, sort: str | None = None, top: int = 10, columns: str | None = None) -> str:
    from .api import open_run

    store = open_run(out)
    m = store.manifest
    damaged = store.damaged_chunks()
    df = store.load_metrics()
    chunks = m["chunks"]
    done = sum(1 for n, c in chunks.items() if c.get("state") == "done" and n not in damaged)
    dev = m.get("device", {})
    study = m["study"]
    lines = [f"study     {study.get('name')}  ({study.get('path')}"
             + (f" with {' '.join(study.get('overrides'))}" if study.get("overrides") else "")
             + f", sha256 {str(study.get('sha256'))[:12]})",
             f"model     {m.get('model')}   rows {len(df):,} of {m['n_rows']:,} (verified)   chunks {done}/{len(chunks)}"
             + (f"   carried from an earlier version: {m['carried']['rows']:,}" if m.get("carried", {}).get("rows")
                else ""),
             "state     " + ("finished " + str(m.get("finished_at")) if m.get("finished_at") and len(df) == m["n_rows"]
                              else f"not finished ({m['n_rows'] - len(df):,} rows to go: rerun the study to resume)"),
             f"device    {dev.get('count')}x {dev.get('platform')} ({dev.get('kind')})   x64 "
             f"{m.get('jax_flags', {}).get('x64')}   started {m.get('started_at')}"]
    if damaged:
        lines.append(f"damaged   {len(damaged)} chunks fail verification and are left out: " +
                     "; ".join(f"{k} ({v})" for k, v in list(damaged.items())[:5]) +
                     f"; rerun `sweep run {study.get('path')} --out {out}` to recompute them")
    if m.get("timing"):
        t = m["timing"]
        rate = t["rows_new"] / t["run_s"] if t.get("run_s") else 0
        lines.append(f"timing    wall {t['wall_s']:.1f} s, compile {t['compile_s']:.1f} s, run {t['run_s']:.1f} s"
                     f" ({rate:,.0f} cfg/s)")
    if not len(df):
        return "\n".join(lines)
    swept = swept_params(df, m)
    lines.append("swept     " + ("; ".join(f"{s.label()}: {values_text(s)}" for s in swept) if swept else "nothing"))
    lines.append("status    " + ", ".join(f"{k} {v:,}" for k, v in df["status"].value_counts().items()))
    metrics = metric_names(df, m)
    nans = nan_counts(df, metrics)
    lines.append("NaN       " + (", ".join(f"{k} {v:,}" for k, v in nans.items()) if nans else "none"))
    u = units(m)
    if sort is not None:
        key = sort.lstrip("-")
        if key not in df:
            raise InputError(f"--sort {sort!r}: not a column of the table; metrics are {metrics}")
        cols = _columns(columns, df) or [s.name for s in swept] + [key, "status"]
        ok = df[df["status"] == "ok"]
        best = ok.sort_values(key, ascending=not sort.startswith("-"), na_position="last").head(top)
        lines.append(f"top {len(best)} by {key}" + (f" [{u[key]}]" if u.get(key) else "") +
                     (" (largest first)" if sort.startswith("-") else " (smallest first)") + ", status ok:")
        lines.append(_table_text(best[list(dict.fromkeys(cols))]))
    else:
        cols = _columns(columns, df)
        if cols:
            lines.append(_table_text(df[cols].head(top)))
        else:
            with np.errstate(all="ignore"):
                rows = []
                for name in metrics:
                    col = df[name]
                    if col.dtype.kind != "f":
                        continue
                    fin = col[np.isfinite(col)]
                    rows.append({"metric": name, "unit": u.get(name, ""), "min": fin.min() if len(fin) else np.nan,
                                 "median": fin.median() if len(fin) else np.nan,
                                 "max": fin.max() if len(fin) else np.nan, "non-finite": int(len(col) - len(fin))})
            if rows:
                lines.append("metrics (finite values; `--sort METRIC` lists the best rows):")
                lines.append(_table_text(pd.DataFrame(rows)))
    return "\n".join(lines)


def _columns(columns: str | None, df: pd.DataFrame) -> list[str]:
    if not columns:
        return []
    cols = [c.strip() for c in columns.split(",") if c.strip()]
    missing = [c for c in cols if c not in df]
    if missing:
        raise InputError(f"--columns: {missing} are not columns of the table; it has {list(df.columns)}")
    return cols


def ls(folder: Path) -> str:
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{str(folder)!r} is not a folder")
    rows = []
    for d in sorted(p for p in folder.iterdir() if p.is_dir() and (p / MANIFEST).is_file()):
        if is_tune_output(d):  # a tune's manifest: its own row (sweep/tune/summary.py)
            rows.append(tune_ls_row(d))
            continue
        try:
            m = read_manifest(d)
        except InputError as e:
            rows.append({"run": d.name, "state": "damaged manifest", "rows": "", "model": "",
                         "when": "", "note": str(e)[:60]})
            continue
        done = sum(c.get("rows", 0) for c in m["chunks"].values() if c.get("state") == "done")
        state = "finished" if m.get("finished_at") and done == m["n_rows"] else "partial"
        rows.append({"run": d.name, "state": state, "rows": f"{done:,}/{m['n_rows']:,}", "model": m.get("model"),
                     "when": _when(m.get("finished_at") or m.get("started_at")), "note": m["study"].get("path")})
    if not rows:
        return f"{folder}: no sweep runs (folders with a {MANIFEST})"
    return _table_text(pd.DataFrame(rows))


def _when(stamp) -> str:
    try:
        return _dt.datetime.fromisoformat(str(stamp)).astimezone().strftime("%Y-%m-%d %H:%M")
    except ValueError:
        return str(stamp)


def compare(a: Path, b: Path, metrics: str | None = None) -> str:
    from .api import open_run

    sa, sb = open_run(a), open_run(b)
    da, db = sa.load_metrics(), sb.load_metrics()
    if sa.manifest.get("model") != sb.manifest.get("model"):
        raise InputError(f"{str(a)!r} ran model {sa.manifest.get('model')!r}, {str(b)!r} model "
                         f"{sb.manifest.get('model')!r}: there is nothing to compare")
    schemes = [m.get("config_id_scheme") for m in (sa.manifest, sb.manifest)]
    if schemes[0] != schemes[1]:
        said = [f"scheme {x!r}" if x is not None else "no scheme recorded: the earlier sha256 ids" for x in schemes]
        raise InputError(f"{str(a)!r} and {str(b)!r} were written by engines with other config_id schemes "
                         f"({said[0]}; {said[1]}), so their rows cannot be matched; rerun the older one with "
                         f"--force or into a new --out")
    shared = da.merge(db, on="config_id", suffixes=("_a", "_b"))
    names = [n for n in metric_names(da, sa.manifest) if n in db and da[n].dtype.kind == "f"]
    if metrics:
        want = [x.strip() for x in metrics.split(",")]
        bad = [x for x in want if x not in names]
        if bad:
            raise InputError(f"--metrics: {bad} are not numeric metrics of both runs; they share {names}")
        names = want
    lines = [f"a  {a}: {len(da):,} rows ({sa.manifest['study'].get('name')})",
             f"b  {b}: {len(db):,} rows ({sb.manifest['study'].get('name')})",
             f"shared configurations (same config_id): {len(shared):,}; only in a: {len(da) - len(shared):,}; "
             f"only in b: {len(db) - len(shared):,}"]
    if not len(shared):
        return "\n".join(lines)
    st = (shared["status_a"] != shared["status_b"]).sum()
    lines.append(f"status differs in {st:,} shared rows")
    u = units(sa.manifest)
    rows = []
    with np.errstate(all="ignore"):
        for n in names:
            d = shared[f"{n}_b"] - shared[f"{n}_a"]
            fin = d[np.isfinite(d)]
            scale = np.abs(shared[f"{n}_a"])[np.isfinite(d)]
            rel = (np.abs(fin) / scale.where(scale > 0)).max() if len(fin) else np.nan
            rows.append({"metric": n, "unit": u.get(n, ""), "max |b - a|": np.abs(fin).max() if len(fin) else np.nan,
                         "mean b - a": fin.mean() if len(fin) else np.nan, "max relative": rel,
                         "rows differing": int((d != 0).sum())})
    lines.append(_table_text(pd.DataFrame(rows)))
    return "\n".join(lines)

