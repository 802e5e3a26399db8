"""A tune's output folder, a run like the others (`sweep show`, `ls`, `report`, `compare` read it):

    <out>/manifest.json     kind "tune": the study as run (text, overrides, effective table, sha256), the
                            [tune] settings, state, timing (trace, compile, run, wall), the result, versions,
                            device, JAX flags, git commit, model code fingerprint, the files with their sha256
    <out>/history.parquet   one row per restart and step: step, restart, the tuned parameters, loss,
                            grad_norm, skipped
    <out>/traces.parquet    the traces at the start (restart 0, step 0), at the best loss and the target
                            (fit_trace), long format: curve, sample, the channels
    <out>/best.json         the result alone (best parameters, loss, step, restart)
    <out>/figures/*.png     loss.png (loss over steps), path.png (parameter path), fit.png (traces)
    <out>/report.html       the page `sweep report` writes
    <out>/steady.csv, steady.json, steady_traces.parquet, forward.toml, holdout.csv, figures/steady.png
                            the steady objective's designs (sweep/tune/designs.py)

Every file is written atomically (sweep/store.py); the manifest last, so a reader sees a finished tune's
files only together with the manifest that lists them."""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import InputError
from ..store.manifest_schema import TUNE_FORMAT
from ..store.files import MANIFEST, atomic_write_bytes, only_leftovers, read_plain
from ..store.manifest import MAX_MANIFEST_BYTES, check_own_folder, read_manifest
from ..store.manifest import manifest_kind as store_manifest_kind
from ..store.parts import atomic_write_parquet

KIND = "tune"
FORMAT = TUNE_FORMAT
HISTORY = "history.parquet"
TRACES = "traces.parquet"
BEST = "best.json"
REPORT = "report.html"
FIGURES = ("loss.png", "path.png", "fit.png")
CURVES = ("initial", "best", "target")  # the `curve` column of traces.parquet
# the steady objective's (designs.py; holdout.csv with [tune.holdout])
STEADY_FILES = ("steady.csv", "steady.json", "steady_traces.parquet", "forward.toml", "holdout.csv")


def manifest_kind(out: Path) -> str | None:
    """The `kind` of out's manifest ("sweep", "tune"), None where there is none or it is not readable JSON
    (the sweep readers then say what is wrong with it)."""
    return store_manifest_kind(out)


def is_tune_output(out: Path) -> bool:
    return manifest_kind(out) == KIND


def json_safe(x):
    """x with every non-finite float as a string ("inf", "-inf", "nan"): the manifest is strict JSON."""
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else str(float(x))
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


NON_FINITE = {"inf": np.inf, "-inf": -np.inf, "nan": np.nan}


def from_json_safe(x):
    """json_safe undone for numbers: "inf", "-inf", "nan" back to floats."""
    if isinstance(x, dict):
        return {k: from_json_safe(v) for k, v in x.items()}
    if isinstance(x, list):
        return [from_json_safe(v) for v in x]
    return NON_FINITE.get(x, x) if isinstance(x, str) else x


def write_json(path: Path, obj: dict) -> None:
    atomic_write_bytes(path, json.dumps(json_safe(obj), indent=1, allow_nan=False, default=str).encode())


def same_study(manifest: dict, study) -> bool:
    """Whether an earlier tune's manifest is of this study: the same model and effective table (the file's
    text with its overrides applied)."""
    def canonical(x):
        return json.dumps(json_safe(x), sort_keys=True, default=str)

    earlier = manifest.get("study") if isinstance(manifest.get("study"), dict) else {}
    return manifest.get("model") == study.model.name and canonical(earlier.get("effective")) == canonical(study.raw)


def earlier_tune(out: Path) -> dict | None:
    """The manifest of the tune output in out (None: out is new, empty or holds leftovers only); InputError
    when out holds anything else (a sweep's output, files of no tune): a tune writes only where it can tell
    what it replaces."""
    check_own_folder(out, KIND, "a tune")
    if not out.is_dir() or not any(out.iterdir()) or only_leftovers(out):
        return None
    return json.loads(read_plain(out / MANIFEST, MAX_MANIFEST_BYTES))


def check_output_dir(out: Path, study=None, force: bool = False) -> str | None:
    """Whether a tune of `study` may write into out: yes where it is new, empty or leftovers only (None);
    where it holds an earlier tune, only with force, or when that tune is of the same study and did not
    finish (the rerun its stop line asks for): then the line saying what is replaced. Every other earlier tune
    is an InputError naming the folder and the ways on (another --out, or --force)."""
    m = earlier_tune(out)
    if m is None:
        return None
    state, done = m.get("state", "?"), m.get("steps_done", 0)
    steps = ((m.get("tune") or {}).get("steps") or 0) + 1
    what = f"a {state} tune of {'this' if study is not None and same_study(m, study) else 'another'} study, " \
           f"{done} of {steps} steps"
    if force:
        return f"tune: --force: the earlier tune in {str(out)!r} ({what}) is replaced"
    if study is not None and same_study(m, study) and state != "finished":
        return f"tune: {str(out)!r} held {what}; it is tuned again from the start"
    raise InputError(f"output directory {str(out)!r} holds an earlier tune ({what}; `sweep show {out}` reads "
                     f"it); a second tune would replace it: choose another --out, or pass --force to replace it")


def read_tune_manifest(out: Path) -> dict:
    """The manifest of a tune output, checked against the tune schema (store.read_manifest(out, "tune")), with
    the non-finite numbers of its result and timing read back."""
    m = read_manifest(out, KIND)
    for key in ("result", "timing"):  # the numbers written as strings where not finite
        m[key] = from_json_safe(m.get(key))
    return m


def read_history(out: Path, manifest: dict) -> pd.DataFrame:
    """history.parquet (empty with the columns where the tune stopped before its first step)."""
    if HISTORY not in manifest["files"]:
        names = [p["name"] for p in manifest["tune"].get("params", [])]
        return pd.DataFrame(columns=["step", "restart", *names, "loss", "grad_norm", "skipped"])
    try:
        return pd.read_parquet(Path(out) / HISTORY)
    except (OSError, ValueError) as e:
        raise InputError(f"{str(Path(out) / HISTORY)!r} cannot be read ({e.__class__.__name__}); rerun the "
                         f"tune") from None


def read_traces(out: Path, manifest: dict) -> dict[str, dict[str, np.ndarray]]:
    """curve -> channel -> values, from traces.parquet (empty where there is none)."""
    if TRACES not in manifest["files"]:
        return {}
    try:
        df = pd.read_parquet(Path(out) / TRACES)
    except (OSError, ValueError) as e:
        raise InputError(f"{str(Path(out) / TRACES)!r} cannot be read ({e.__class__.__name__}); rerun the "
                         f"tune") from None
    channels = [c for c in df.columns if c not in ("curve", "sample")]
    return {curve: {c: g.sort_values("sample")[c].to_numpy() for c in channels if g[c].notna().any()}
            for curve, g in df.groupby("curve", sort=False)}


def traces_frame(curves: dict[str, dict | None]) -> pd.DataFrame:
    """Long table of the named curves (None ones left out)."""
    parts = []
    for name, tr in curves.items():
        if not tr:
            continue
        n = len(next(iter(tr.values())))
        parts.append(pd.DataFrame({"curve": name, "sample": np.arange(n), **{c: np.asarray(v, float)
                                                                             for c, v in tr.items()}}))
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=["curve", "sample"])


def write_history(out: Path, manifest: dict, hist: pd.DataFrame) -> None:
    manifest["files"][HISTORY] = atomic_write_parquet(out / HISTORY, hist)


def write_traces(out: Path, manifest: dict, curves: dict) -> None:
    manifest["files"][TRACES] = atomic_write_parquet(out / TRACES, traces_frame(curves))


def listed(out: Path, names) -> dict:
    """What the manifest records of files written already (bytes, sha256), by name; absent ones left out."""
    import hashlib

    found = {}
    for name in names:
        if (out / name).is_file():
            data = (out / name).read_bytes()
            found[name] = {"file": name, "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    return found


def write_manifest(out: Path, manifest: dict) -> None:
    write_json(out / MANIFEST, manifest)


def remove_earlier(out: Path, earlier: dict) -> None:
    """The files of the earlier tune `earlier` (its manifest) in out, once the new tune's first manifest is
    written: only names this engine writes, only regular files (never a link or a special file), and a file
    the manifest records a sha256 for only where its content still has it."""
    import hashlib
    import stat

    listed_files = earlier.get("files") if isinstance(earlier.get("files"), dict) else {}
    for path in [out / n for n in (HISTORY, TRACES, BEST, REPORT, *STEADY_FILES)] + \
            [out / "figures" / n for n in (*FIGURES, "steady.png")]:
        try:
            st = os.lstat(path)
        except OSError:
            continue
        if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1:
            continue
        want = (listed_files.get(path.name) or {}).get("sha256") if path.parent == out else None
        if want is not None and hashlib.sha256(path.read_bytes()).hexdigest() != want:
            continue
        path.unlink(missing_ok=True)
