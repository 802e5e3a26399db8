"""Summaries a person reads: `sweep show` (one run), `sweep ls` (a results folder), `sweep compare a b`."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import InputError
from ..store.files import MANIFEST
from ..store.manifest import read_manifest
from ..store.reading import open_run
from ..tune.output import is_tune_output
from ..tune.summary import ls_row as tune_ls_row
from ..model import BETTER
from .data import best_rows, better_of, column_meta, non_finite_counts, non_finite_text, not_ok_text, ok_rows
from .page import metric_names, swept_params, units, values_text
from .table_text import columns_option, table_text, when


def show(out: Path, sort: str | None = None, top: int = 10, columns: str | None = None) -> str:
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
             *([f"kept      {store.kept_line()}"] if store.kept_line() else []),
             "state     " + ("finished " + str(m.get("finished_at")) if m.get("finished_at") and len(df) == m["n_rows"]
                              else f"not finished ({m['n_rows'] - len(df):,} rows to go: rerun the study to resume)"),
             f"device    {dev.get('count')}x {dev.get('platform')} ({dev.get('kind')})   x64 "
             f"{m.get('jax_flags', {}).get('x64')}   started {m.get('started_at')}"]
    if damaged:
        lines.append(f"damaged   {len(damaged)} chunks fail verification and are left out: " +
                     "; ".join(f"{k} ({v})" for k, v in list(damaged.items())[:5]) +
                     f"; rerun `sweep run {study.get('path')} --out {out}` to recompute them")
    if m.get("timing"):
        lines += timing_lines(m["timing"])
    if not len(df):
        return "\n".join(lines)
    swept = swept_params(df, m)
    lines.append("swept     " + ("; ".join(f"{s.label()}: {values_text(s)}" for s in swept) if swept else "nothing"))
    lines.append("status    " + ", ".join(f"{k} {v:,}" for k, v in df["status"].value_counts().items()))
    metrics = metric_names(df, m)
    meta = column_meta(m)
    ok = ok_rows(df)
    left_out = not_ok_text(df)
    nf = {n: non_finite_text(non_finite_counts(ok[n].to_numpy(float)), meaning(meta, n)) for n in metrics
          if df[n].dtype.kind == "f"}
    nf = {k: v for k, v in nf.items() if v}
    lines.append("non-finite " + (non_finite_line(nf) if nf else "none") + (" (in the ok rows)" if left_out else ""))
    u = units(m)
    if sort is not None:
        key = sort.lstrip("-")
        if key not in df:
            raise InputError(f"--sort {sort!r}: not a column of the table; metrics are {metrics}")
        cols = columns_option(columns, df) or [s.name for s in swept] + [key, "status"]
        largest = sort.startswith("-")
        best = best_rows(df, key, "larger" if largest else "smaller", top, list(dict.fromkeys(cols)))
        nan = int(np.isnan(ok[key].to_numpy(float)).sum()) if df[key].dtype.kind == "f" else 0
        skipped = non_finite_text({"NaN": nan} if nan else {}, meaning(meta, key))
        better = better_of(meta.get(key, {}))
        if key in meta and key in metrics:
            lines.append(f"ranking   {key}: " + (BETTER[better] if better != "none" else
                                                 "the model declares no better value (a ranking, not the best)"
                                                 if "better" in meta[key] else
                                                 "no direction recorded (a manifest of an earlier engine)")
                         + ("; this list puts the worst first" if better in ("smaller", "larger") and
                            (better == "larger") != largest else
                            "; this list is by value (the report's best rows: closest to zero first)"
                            if better == "zero" else "") +
                         ("; inf ranks beyond every finite value" if df[key].dtype.kind == "f" and
                          np.isinf(ok[key].to_numpy(float)).any() else "")
                         + (f"; {left_out}" if left_out else ""))
        lines.append(f"top {len(best)} by {key}" + (f" [{u[key]}]" if u.get(key) else "") +
                     (" (largest first)" if largest else " (smallest first)") + ", status ok" +
                     (f"; not ranked: {skipped}" if skipped else "") + ":")
        lines.append(table_text(best))
    else:
        cols = columns_option(columns, df)
        if cols:
            lines.append(table_text(df[cols].head(top)))
        else:
            with np.errstate(all="ignore"):
                rows = []
                for name in metrics:
                    col = ok[name]
                    if col.dtype.kind != "f":
                        continue
                    fin = col[np.isfinite(col)]
                    better = better_of(meta.get(name, {}))
                    rows.append({"metric": name, "unit": u.get(name, ""), "min": fin.min() if len(fin) else np.nan,
                                 "median": fin.median() if len(fin) else np.nan,
                                 "max": fin.max() if len(fin) else np.nan,
                                 "better": better if better != "none" else "-",
                                 "non-finite": non_finite_text(non_finite_counts(col.to_numpy(float)),
                                                               meaning(meta, name)) or "0"})
            if rows:
                lines.append(f"metrics (finite values of the {len(ok):,} ok rows" + (f"; {left_out}" if left_out else "")
                             + "; better: what the model says a better value is; `--sort [-]METRIC` ranks the rows):")
                lines.append(table_text(pd.DataFrame(rows)))
    return "\n".join(lines)


def timing_lines(t: dict) -> list[str]:
    """The last run's wall time and its parts, and what the rows of earlier runs took in those runs."""
    rate = t["rows_new"] / t["run_s"] if t.get("run_s") else 0
    rest = t["wall_s"] - t["compile_s"] - t["run_s"]
    parts = (f"the rest {rest:.1f} s: planning, writing, figures, report" if rest >= 0 else
             f"compile and run overlap by {-rest:.1f} s: the host compiled a chunk's program while the device "
             f"computed the chunk before")
    lines = [f"timing    last run: {t['rows_new']:,} rows computed in wall {t['wall_s']:.1f} s = compile "
             f"{t['compile_s']:.1f} s + run {t['run_s']:.1f} s ({rate:,.0f} cfg/s), {parts}"]
    e = t.get("earlier") or {}
    if e.get("rows"):
        lines.append(f"          earlier runs ({e['runs']}): {e['rows']:,} rows, compile {e['compile_s']:.1f} s, run "
                     f"{e['run_s']:.1f} s (their chunks' times; not in the wall time above"
                     + (f"; {e['rows_untimed']:,} rows of a stopped run, untimed)" if e.get("rows_untimed") else ")"))
    if e.get("rows_carried"):
        lines.append(f"          {e['rows_carried']:,} rows carried from an earlier version of the study (timed in "
                     f"its runs)")
    return lines


def non_finite_line(nf: dict[str, str]) -> str:
    """{metric: '776 NaN'} as one line, metrics with the same counts named together:
    'depth_lim_mm: 83 inf (stable ...), 776 NaN; margin_x, margin_y: 776 NaN'."""
    by_text: dict[str, list[str]] = {}
    for name, text in nf.items():
        by_text.setdefault(text, []).append(name)
    parts = []
    for text, names in by_text.items():
        shown = ", ".join(names) if len(names) <= 4 else f"{len(names)} metrics ({', '.join(names[:3])}, ...)"
        parts.append(f"{shown}: {text}")
    return "; ".join(parts)


def meaning(meta: dict, name: str) -> dict:
    """What the model says the non-finite values of a metric mean ({"inf": "...", ...})."""
    return dict(meta.get(name, {}).get("non_finite") or {})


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
                     "when": when(m.get("finished_at") or m.get("started_at")), "note": m["study"].get("path")})
    if not rows:
        return f"{folder}: no sweep runs (folders with a {MANIFEST})"
    return table_text(pd.DataFrame(rows))


@dataclass
class Pair:
    """Two runs of one model, matched by config_id: their stores and tables, the shared rows (columns
    NAME_a, NAME_b) and the numeric metrics compared."""
    a: Path
    b: Path
    sa: object
    sb: object
    da: pd.DataFrame
    db: pd.DataFrame
    shared: pd.DataFrame
    names: list[str]

    def header(self) -> list[str]:
        return [f"a  {self.a}: {len(self.da):,} rows ({self.sa.manifest['study'].get('name')})",
                f"b  {self.b}: {len(self.db):,} rows ({self.sb.manifest['study'].get('name')})",
                f"shared configurations (same config_id): {len(self.shared):,}; only in a: "
                f"{len(self.da) - len(self.shared):,}; only in b: {len(self.db) - len(self.shared):,}"]

    def status_differs(self) -> int:
        return int((self.shared["status_a"] != self.shared["status_b"]).sum())

    def ok_shared(self) -> pd.DataFrame:
        """The shared rows ok in both runs: the only ones whose values are results to compare (a diverged
        or otherwise not-ok row holds no result)."""
        sh = self.shared
        if "status_a" not in sh or "status_b" not in sh:
            return sh
        return sh[(sh["status_a"].astype(str) == "ok") & (sh["status_b"].astype(str) == "ok")]

    def ok_line(self) -> str:
        """What the differences are taken over, and the shared rows left out by status ('' when none is)."""
        ok = self.ok_shared()
        left = len(self.shared) - len(ok)
        if not left:
            return ""
        sh = self.shared.drop(ok.index)
        pairs = (sh["status_a"].astype(str) + " -> " + sh["status_b"].astype(str)).value_counts()
        return (f"differences over the {len(ok):,} shared rows ok in both runs; {left:,} shared rows not ok in "
                f"a or b left out (" + ", ".join(f"{k} {n:,}" for k, n in sorted(pairs.items(), key=lambda kv: (-kv[1], kv[0]))) + ")")


def pair(a: Path, b: Path, metrics: str | None = None) -> Pair:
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
    return Pair(Path(a), Path(b), sa, sb, da, db, shared, names)


def compare(a: Path, b: Path, metrics: str | None = None) -> str:
    p = pair(a, b, metrics)
    lines = p.header()
    if not len(p.shared):
        return "\n".join(lines)
    lines.append(f"status differs in {p.status_differs():,} shared rows")
    lines += [p.ok_line()] if p.ok_line() else []
    lines.append(table_text(difference_table(p.ok_shared(), p.names, units(p.sa.manifest))))
    return "\n".join(lines)


def difference_table(shared: pd.DataFrame, names: list[str], u: dict) -> pd.DataFrame:
    """Per metric over the shared rows (columns NAME_a, NAME_b): the largest and mean b - a and the largest
    relative difference over rows finite in both; rows differing counts a row once unless both runs hold
    the same value there (the same infinity, or NaN in both, is no difference); rows where exactly one run
    is finite, or the infinities differ, are counted apart."""
    rows = []
    with np.errstate(all="ignore"):
        for n in names:
            a, b = shared[f"{n}_a"].to_numpy(float), shared[f"{n}_b"].to_numpy(float)
            both = np.isfinite(a) & np.isfinite(b)
            same = (a == b) | (np.isnan(a) & np.isnan(b))
            d = (b - a)[both]
            scale = np.abs(a[both])
            rel = np.abs(d)[scale > 0] / scale[scale > 0]
            rows.append({"metric": n, "unit": u.get(n, ""), "max |b - a|": np.abs(d).max() if len(d) else np.nan,
                         "mean b - a": d.mean() if len(d) else np.nan,
                         "max relative": rel.max() if len(rel) else np.nan,
                         "rows differing": int((~same).sum()), "non-finite differing": int((~same & ~both).sum())})
    return pd.DataFrame(rows)
