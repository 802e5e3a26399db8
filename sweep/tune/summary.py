"""`sweep show`, `sweep ls` and `sweep compare` of tune outputs (sweep/summary.py hands tune folders here)."""
from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import InputError
from ..report.table_text import columns_option
from . import output
from .figure import units


def _table_text(df: pd.DataFrame) -> str:
    with pd.option_context("display.width", 160, "display.max_columns", 20, "display.float_format", "{:.6g}".format):
        return df.to_string(index=False)


def _when(stamp) -> str:
    try:
        return _dt.datetime.fromisoformat(str(stamp)).astimezone().strftime("%Y-%m-%d %H:%M")
    except ValueError:
        return str(stamp)


def open_tune(out: Path) -> tuple[dict, pd.DataFrame]:
    """(manifest, history) of a tune output; a clear InputError for anything else."""
    out = Path(out)
    if not out.is_dir():
        raise InputError(f"{str(out)!r} does not exist" if not out.exists() else f"{str(out)!r} is a file, not "
                         f"a tune output directory")
    m = output.read_tune_manifest(out)
    return m, output.read_history(out, m)


def total_steps(m: dict) -> int:
    return int(m["tune"]["steps"]) + 1


def state_text(m: dict) -> str:
    done, total = m.get("steps_done", 0), total_steps(m)
    if m["state"] == "finished":
        return f"finished {m.get('finished_at')} ({done} of {total} steps)"
    if m["state"] == "stopped":
        return f"stopped after {done} of {total} steps (rerun the tune to run it again)"
    return f"not finished: started {m.get('started_at')} and never finished (killed, or still running)"


def timing_text(m: dict) -> str:
    t = m.get("timing") or {}
    if not t:
        return "none recorded"
    parts = [f"trace {t['trace_s']:.1f} s" if "trace_s" in t else "", f"compile {t['compile_s']:.1f} s"
             if "compile_s" in t else "", f"target {t['target_s']:.1f} s" if "target_s" in t else ""]
    if "run_s" in t:
        n = m.get("steps_done", 0)
        parts.append(f"{n} steps {t['run_s']:.1f} s" + (f" ({t['run_s'] / n:.2f} s/step)" if n else ""))
    done = ", ".join(p for p in parts if p)
    if not done:  # stopped before its program was compiled
        return f"wall {t['wall_s']:.1f} s, stopped before its program was compiled" if "wall_s" in t else \
            "none recorded"
    head = f"wall {t['wall_s']:.1f} s: " if "wall_s" in t else ""
    return head + done + f"; {t.get('programs', 1)} compiled program"


def params_frame(m: dict) -> pd.DataFrame:
    """The tuned parameters: unit, start, bounds, log space, best value and the target's (fit_trace)."""
    best = (m.get("result") or {}).get("best", {})
    target = m["tune"].get("target")
    rows = []
    for p in m["tune"]["params"]:
        row = {"parameter": p["name"], "unit": p.get("unit", ""), "init": p["init"], "low": p["low"],
               "high": p["high"], "log": p.get("log", False), "best": best.get(p["name"], np.nan)}
        if isinstance(target, dict):
            row["target"] = float(target[p["name"]]) if p["name"] in target else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def restarts_frame(m: dict, hist: pd.DataFrame) -> pd.DataFrame:
    """Per restart: its start, its last and best loss, the step of the best, the steps skipped."""
    names = [p["name"] for p in m["tune"]["params"]]
    rows = []
    for r, g in hist.groupby("restart"):
        g = g.sort_values("step")
        fin = g[np.isfinite(g["loss"])]
        b = fin.loc[fin["loss"].idxmin()] if len(fin) else None
        rows.append({"restart": int(r), **{f"{n} start": g[n].iloc[0] for n in names},
                     "loss start": g["loss"].iloc[0], "loss last": g["loss"].iloc[-1],
                     "loss best": b["loss"] if b is not None else np.nan,
                     "best step": int(b["step"]) if b is not None else -1,
                     "skipped": int(g["skipped"].astype(bool).sum())})
    return pd.DataFrame(rows)


def result_text(m: dict) -> str:
    r = m.get("result")
    if not r:
        return "none (no finite loss)" if m["state"] == "finished" else "none yet"
    u = units(m)
    vals = ", ".join(f"{n} = {v:.6g}" + (f" {u[n]}" if u.get(n) not in ("", "-", None) else "")
                     for n, v in r["best"].items())
    lu = f" {u['loss']}" if u.get("loss") else ""
    start = f" (from {r['initial_loss']:.4g} at the start)" if r.get("initial_loss") is not None else ""
    return f"{vals}; loss {r['best_loss']:.4g}{lu} at step {r['best_step']}, restart {r['best_restart']}{start}"


def show_tune(out: Path, sort: str | None = None, top: int = 10, columns: str | None = None) -> str:
    m, hist = open_tune(out)
    t, study, dev = m["tune"], m["study"], m.get("device", {})
    lines = [f"study     {study.get('name')}  ({study.get('path')}"
             + (f" with {' '.join(study.get('overrides'))}" if study.get("overrides") else "")
             + f", sha256 {str(study.get('sha256'))[:12]})",
             f"model     {m.get('model')}   tune: {t['objective']} of {', '.join(t['channels'])}, {t['optimizer']} "
             f"learning rate {t['learning_rate']:g}, {total_steps(m)} steps x {t['restarts']} restarts",
             f"state     {state_text(m)}",
             f"device    {dev.get('count')}x {dev.get('platform')} ({dev.get('kind')})   x64 "
             f"{m.get('jax_flags', {}).get('x64')}   started {m.get('started_at')}",
             f"timing    {timing_text(m)}",
             f"result    {result_text(m)}",
             "tuned:", _table_text(params_frame(m))]
    if m.get("xla_messages"):
        lines.append(f"XLA       {len(m['xla_messages'])} slow-compile alarms (kept in the manifest, not shown)")
    if not len(hist):
        return "\n".join(lines)
    if sort is not None or columns:
        key = (sort or "loss").lstrip("-")
        if key not in hist:
            raise InputError(f"--sort {sort!r}: not a column of the tune history; it has {list(hist.columns)}")
        cols = columns_option(columns, hist, "the tune history") or [
            "step", "restart", *[p["name"] for p in t["params"]], "loss", "grad_norm", "skipped"]
        if key not in cols:
            cols.append(key)
        desc = bool(sort) and sort.startswith("-")
        best = hist.sort_values(key, ascending=not desc, na_position="last").head(top)
        lines.append(f"top {len(best)} steps by {key}" + (" (largest first)" if desc else " (smallest first)") + ":")
        lines.append(_table_text(best[cols]))
    else:
        lines.append("restarts:")
        lines.append(_table_text(restarts_frame(m, hist)))
    return "\n".join(lines)


def ls_row(d: Path) -> dict:
    """The `sweep ls` row of a tune output."""
    try:
        m = output.read_tune_manifest(d)
    except InputError as e:
        return {"run": d.name, "state": "damaged manifest", "rows": "", "model": "", "when": "", "note": str(e)[:60]}
    state = {"finished": "finished", "stopped": "stopped"}.get(m["state"], "partial")
    return {"run": d.name, "state": f"{state} (tune)", "rows": f"{m.get('steps_done', 0)}/{total_steps(m)} steps",
            "model": m.get("model"), "when": _when(m.get("finished_at") or m.get("started_at")),
            "note": m["study"].get("path")}


def _flat(d, prefix="") -> dict:
    out = {}
    for k, v in (d or {}).items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flat(v, key + "."))
        else:
            out[key] = v
    return out


def settings_differ(ma: dict, mb: dict) -> list[str]:
    """The effective study entries that differ (name and description left out), `key: a | b`."""
    fa, fb = (_flat({k: v for k, v in (m["study"].get("effective") or {}).items() if k not in ("name", "description")})
              for m in (ma, mb))
    text = lambda v: "(absent)" if v is None else json.dumps(v, default=str)  # noqa: E731
    return [f"{k}: {text(fa.get(k))} | {text(fb.get(k))}" for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)]


def compare_tune(a: Path, b: Path, metrics: str | None = None) -> str:
    """Two tune outputs: what differs in their settings, their results side by side."""
    (ma, ha), (mb, hb) = open_tune(a), open_tune(b)
    if ma.get("model") != mb.get("model"):
        raise InputError(f"{str(a)!r} tuned model {ma.get('model')!r}, {str(b)!r} model {mb.get('model')!r}: "
                         f"there is nothing to compare")
    ra, rb = ma.get("result") or {}, mb.get("result") or {}
    names = list(dict.fromkeys([*ra.get("best", {}), *rb.get("best", {})])) + ["best_loss"]
    if metrics:
        want = [x.strip() for x in metrics.split(",") if x.strip()]
        bad = [x for x in want if x not in names]
        if bad:
            raise InputError(f"--metrics: {bad} are not results of these tunes; they have {names}")
        names = want
    u = {**units(ma), "best_loss": units(ma).get("loss", "")}
    rows = []
    for n in names:
        va = ra.get("best", {}).get(n, ra.get(n, np.nan)) if ra else np.nan
        vb = rb.get("best", {}).get(n, rb.get(n, np.nan)) if rb else np.nan
        va, vb = float(va), float(vb)
        with np.errstate(all="ignore"):
            rel = abs(vb - va) / abs(va) if va else np.nan
        rows.append({"result": n, "unit": u.get(n, ""), "a": va, "b": vb, "b - a": vb - va, "relative": rel})
    diff = settings_differ(ma, mb)
    head = lambda x, m: (f"{x}: {m['study'].get('name')}, tune of {', '.join(p['name'] for p in m['tune']['params'])} "  # noqa: E731
                         f"({m['tune']['objective']}); {state_text(m)}")
    lines = [f"a  {head(a, ma)}", f"b  {head(b, mb)}",
             "settings that differ: " + ("none" if not diff else ""), *[f"  {d}" for d in diff],
             _table_text(pd.DataFrame(rows)),
             f"timing a: {timing_text(ma)}", f"timing b: {timing_text(mb)}"]
    return "\n".join(lines)
