"""The output directory: parquet parts written atomically, a JSON manifest, resume.

    <out>/manifest.json           study text and hash, versions, device, JAX flags, plan, per-chunk state
    <out>/metrics/part-*.parquet  one row per configuration (a dataset: pandas.read_parquet(<out>/metrics))
    <out>/traces/part-*.parquet   time series, long format (config_id, row, step, channels...)
    <out>/figures/*.png

A chunk is done when its metrics part exists: parts are written to a dot-file (ignored by parquet
readers) and renamed into place, traces before metrics, so a killed run leaves no half-written part.
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import shutil
import subprocess
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from .errors import InputError

MANIFEST = "manifest.json"
FORMAT = 1


def now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def table_hash(config_ids) -> str:
    return hashlib.sha256("\n".join(config_ids).encode()).hexdigest()


def atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def atomic_write_parquet(path: Path, df: pd.DataFrame) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    pq.write_table(pa.Table.from_pandas(df, preserve_index=False), tmp)
    with open(tmp, "rb+") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)


def git_commit(start: Path) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(start), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5)
        if out.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(start), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return out.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


class Store:
    def __init__(self, out: Path):
        self.out = Path(out)
        self.metrics_dir = self.out / "metrics"
        self.traces_dir = self.out / "traces"
        self.figures_dir = self.out / "figures"
        self.manifest: dict = {}

    # ---- opening: every check happens before anything is written ----
    @classmethod
    def check(cls, out: Path, study_sha: str, tab_hash: str, force: bool) -> dict | None:
        """Validate the output path; return the previous manifest to resume from (None: fresh start)."""
        out = Path(out)
        if out.exists() and not out.is_dir():
            raise InputError(f"output path {str(out)!r} is a file, not a directory; choose another --out")
        for parent in out.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise InputError(f"output path {str(out)!r}: {str(parent)!r} is a file, not a directory")
                if not os.access(parent, os.W_OK):
                    raise InputError(f"output path {str(out)!r}: {str(parent)!r} is not writable")
                break
        if not out.exists() or not any(out.iterdir()):
            return None
        mpath = out / MANIFEST
        if not mpath.exists():
            if force:
                return None
            raise InputError(f"output directory {str(out)!r} exists, is not empty and holds no {MANIFEST}: "
                             f"it is not a sweep output; choose another --out or pass --force to overwrite it")
        try:
            prev = json.loads(mpath.read_text())
        except (OSError, json.JSONDecodeError) as e:
            if force:
                return None
            raise InputError(f"{mpath} cannot be read ({e}); pass --force to start afresh") from None
        if force:
            return None
        if prev.get("study", {}).get("sha256") != study_sha:
            raise InputError(f"output directory {str(out)!r} holds results of a different version of the "
                             f"study ({prev.get('study', {}).get('path')}, sha256 "
                             f"{str(prev.get('study', {}).get('sha256'))[:12]}..., now {study_sha[:12]}...); "
                             f"refusing to mix them: choose another --out, or pass --force to discard them")
        if prev.get("table_hash") != tab_hash:
            raise InputError(f"output directory {str(out)!r}: the study file is unchanged but its configuration "
                             f"table is not (model defaults or code changed since that run); choose another "
                             f"--out, or pass --force to discard the old results")
        return prev

    def reset(self) -> None:
        for sub in (self.metrics_dir, self.traces_dir, self.figures_dir):
            shutil.rmtree(sub, ignore_errors=True)
        (self.out / MANIFEST).unlink(missing_ok=True)

    def begin(self, manifest: dict) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        self.metrics_dir.mkdir(exist_ok=True)
        self.traces_dir.mkdir(exist_ok=True)
        self.manifest = manifest
        self.save_manifest()

    def save_manifest(self) -> None:
        atomic_write_bytes(self.out / MANIFEST, json.dumps(self.manifest, indent=1, default=str).encode())

    # ---- chunks ----
    def part(self, kind: str, name: str) -> Path:
        return (self.metrics_dir if kind == "metrics" else self.traces_dir) / f"part-{name}.parquet"

    def is_done(self, name: str) -> bool:
        return self.part("metrics", name).exists()

    def write_parts(self, name: str, metrics: pd.DataFrame, traces: pd.DataFrame | None) -> None:
        """Traces first, metrics last: the metrics part is what marks the chunk done."""
        if traces is not None and len(traces):
            atomic_write_parquet(self.part("traces", name), traces)
        atomic_write_parquet(self.part("metrics", name), metrics)

    def mark_done(self, name: str, info: dict) -> None:
        self.manifest["chunks"][name].update(state="done", finished_at=now(), **info)
        self.save_manifest()

    # ---- reading ----
    def load_metrics(self) -> pd.DataFrame:
        return load_dataset(self.metrics_dir)

    def load_traces(self) -> pd.DataFrame | None:
        return load_dataset(self.traces_dir) if any(self.traces_dir.glob("part-*.parquet")) else None


def load_dataset(path: Path) -> pd.DataFrame:
    parts = sorted(Path(path).glob("part-*.parquet"))
    if not parts:
        return pd.DataFrame()
    df = pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True)
    return df.sort_values([c for c in ("row", "step") if c in df]).reset_index(drop=True)
