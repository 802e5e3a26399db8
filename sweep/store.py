"""The output directory: a lock, verified parquet parts written atomically, a JSON manifest, resume.

    <out>/manifest.json           study text and hash, code fingerprint, versions, device, JAX flags, plan,
                                  per chunk its state and its parts (file, rows, bytes, sha256)
    <out>/.lock                   held (flock) by the one run writing here; holds its PID and start time
    <out>/metrics/part-*.parquet  one row per configuration (a dataset: pandas.read_parquet(<out>/metrics))
    <out>/traces/part-*.parquet   time series, long format (config_id, row, step, channels...)
    <out>/figures/*.png           the files the manifest lists under "figures"

Guarantees (what SQLite and parquet writers promise, applied to a folder):
- atomic: every file is written to a dot-file, fsynced and renamed into place, so a reader or a resumed run
  never sees half a file; a killed write leaves only a dot-file, removed by the next run.
- verified: a chunk counts as done only when each of its parts matches the size and sha256 the manifest
  recorded for it, or, for a part written just before a kill (renamed, not yet in the manifest), when its
  rows are exactly the chunk's configurations. Anything else (missing, truncated, altered, foreign) is
  recomputed, and the run says what it repaired.
- locked: one run at a time per folder (an exclusive flock, released by the kernel when the process dies,
  so a dead run's lock is simply taken over).
- owned: the engine deletes only files it wrote (names it knows, figures the manifest lists), never a
  folder it did not create.
"""
from __future__ import annotations

import datetime as _dt
import errno
import fcntl
import hashlib
import json
import os
import re
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from .errors import InputError, RunError

MANIFEST = "manifest.json"
REPORT = "report.html"
LOCK = ".lock"
FORMAT = 2
PART_RE = re.compile(r"^part-[bk]\d{3}-c\d{5}\.parquet$")  # b: bucket chunks, k: rows carried over
TMP_RE = re.compile(r"^\..+\.tmp-\d+$")
ENGINE_DIRS = ("metrics", "traces", "figures")
MAX_COMPONENT_BYTES = 255

def now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def table_hash(config_ids) -> str:
    # to a list first: iterating an arrow-backed string column element by element is ~8x slower
    return hashlib.sha256("\n".join(pd.Series(config_ids).tolist()).encode()).hexdigest()


def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def write_failed(path: Path, err: OSError) -> RunError:
    what = {errno.ENOSPC: "the disk is full", errno.EROFS: "the file system is read-only",
            errno.EACCES: "permission denied", errno.EDQUOT: "the disk quota is exceeded"}.get(
        err.errno, err.strerror or err.__class__.__name__)
    return RunError(f"cannot write {str(path)!r}: {what}", path=path)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write data to path so that path holds either its old content or all of data, never a mix."""
    tmp = _tmp_path(path)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise write_failed(path, e) from None


def parquet_bytes(df: pd.DataFrame) -> bytes:
    """Dictionary encoding only for the text columns (status labels, tags repeat; an attempt on float columns
    of distinct values costs half the write time and saves nothing)."""
    table = pa.Table.from_pandas(df, preserve_index=False)
    text = [f.name for f in table.schema if pa.types.is_string(f.type) or pa.types.is_large_string(f.type)]
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf, use_dictionary=text)
    return buf.getvalue().to_pybytes()


def atomic_write_parquet(path: Path, df: pd.DataFrame) -> dict:
    """Write one parquet file atomically; return what the manifest records of it."""
    data = parquet_bytes(df)
    atomic_write_bytes(path, data)
    return {"file": path.name, "rows": len(df), "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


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


def check_out_path(out: Path) -> Path:
    """A usable output path: no NUL, no component longer than the file system allows."""
    s = str(out)
    if "\x00" in s:
        raise InputError(f"output path {s!r} contains a NUL character")
    for part in Path(s).parts:
        if len(part.encode("utf-8", "surrogateescape")) > MAX_COMPONENT_BYTES:
            raise InputError(f"output path: the component {part[:40]!r}... is {len(part)} characters long; "
                             f"file systems allow {MAX_COMPONENT_BYTES} bytes per name")
    return Path(s)


@dataclass
class PartCheck:
    """Outcome of verifying one chunk on disk: its parts if done, else why not (None: nothing there)."""

    done: bool
    parts: dict | None = None
    problem: str | None = None


def _read_verified(path: Path, entry: dict | None) -> tuple[pa.Table | None, str | None]:
    """(table, None) if the file at path matches entry (size, sha256), else (None, what is wrong)."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None, "missing"
    except OSError as e:
        return None, f"unreadable ({e.strerror})"
    if entry is not None:
        if len(data) != entry.get("bytes") or hashlib.sha256(data).hexdigest() != entry.get("sha256"):
            return None, "altered or truncated (its size or sha256 differs from the manifest's)"
    try:
        return pq.read_table(pa.BufferReader(data)), None
    except (pa.ArrowException, OSError, ValueError) as e:
        return None, f"unreadable as parquet ({e.__class__.__name__})"


def _hash_problem(path: Path, entry: dict) -> str | None:
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
            size = f.tell()
    except FileNotFoundError:
        return "missing"
    except OSError as e:
        return f"unreadable ({e.strerror})"
    if size != entry.get("bytes") or h.hexdigest() != entry.get("sha256"):
        return "altered or truncated (its size or sha256 differs from the manifest's)"
    return None


def _info(path: Path, table: pa.Table) -> dict:
    data = path.read_bytes()
    return {"file": path.name, "rows": table.num_rows, "bytes": len(data),
            "sha256": hashlib.sha256(data).hexdigest()}


class Store:
    def __init__(self, out: Path):
        self.out = Path(out)
        self.metrics_dir = self.out / "metrics"
        self.traces_dir = self.out / "traces"
        self.figures_dir = self.out / "figures"
        self.manifest: dict = {}
        self._lock_fd: int | None = None
        self._created: list[Path] = []

    # ---- opening: every check happens before anything is written ----
    @classmethod
    def check(cls, out: Path, force: bool) -> dict | None:
        """Validate the output path; return the previous manifest (None: nothing there, a fresh start).
        With force a damaged manifest also means a fresh start (its parts are then discarded)."""
        out = check_out_path(out)
        if out.exists() and not out.is_dir():
            raise InputError(f"output path {str(out)!r} is a file, not a directory; choose another --out")
        for parent in out.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise InputError(f"output path {str(out)!r}: {str(parent)!r} is a file, not a directory")
                break
        writable_probe = out if out.exists() else next((p for p in out.parents if p.exists()), Path("."))
        if not os.access(writable_probe, os.W_OK | os.X_OK):
            raise InputError(f"output path {str(out)!r}: {str(writable_probe)!r} is not writable "
                             f"(read-only file system or no permission); choose another --out")
        if not out.exists() or only_leftovers(out):
            return None
        mpath = out / MANIFEST
        if not mpath.exists():
            raise InputError(f"output directory {str(out)!r} exists, is not empty and holds no {MANIFEST}: "
                             f"it is not a sweep output, and the engine never deletes what it did not write; "
                             f"choose another --out")
        try:
            return read_manifest(out)
        except InputError:
            if force:
                return None
            raise

    def lock(self) -> None:
        """Take the folder's exclusive lock (creating the folder); a held lock is an error naming its holder."""
        try:
            missing = [p for p in (*reversed(self.out.parents), self.out) if not p.exists()]
            for p in missing:
                p.mkdir()
                self._created.append(p)
            fd = os.open(self.out / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            self._remove_created()
            raise write_failed(self.out / LOCK, e) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").split()
            os.close(fd)
            pid, since = (holder + ["?", "?"])[:2]
            raise InputError(f"output directory {str(self.out)!r} is in use by another sweep run (PID {pid}, "
                             f"started {since}); wait for it to finish or choose another --out") from None
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()} {now()}\n".encode(), 0)
        except OSError as e:
            os.close(fd)
            self._remove_created()
            raise write_failed(self.out / LOCK, e) from None
        self._lock_fd = fd

    def unlock(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def _remove_created(self) -> None:
        """Undo lock()/begin() of a fresh folder whose first manifest could not be written."""
        self.unlock()
        if self._created:
            (self.out / LOCK).unlink(missing_ok=True)
        for sub in (self.metrics_dir, self.traces_dir):
            if sub in self._created:
                _rmdir_if_empty(sub)
        for p in reversed(self._created):
            _rmdir_if_empty(p)
        self._created = []

    def clean_leftovers(self) -> list[str]:
        """Remove dot-files of writes that a kill interrupted (we hold the lock: no writer is active)."""
        removed = []
        for d in (self.out, self.metrics_dir, self.traces_dir):
            if d.is_dir():
                for f in d.iterdir():
                    if TMP_RE.match(f.name) and f.is_file():
                        f.unlink()
                        removed.append(str(f.relative_to(self.out)))
        return removed

    def reset(self, previous: dict | None) -> list[str]:
        """--force: delete what the engine wrote here (parts, listed figures, the manifest); keep the rest."""
        removed = []
        for d in (self.metrics_dir, self.traces_dir):
            if d.is_dir():
                for f in d.iterdir():
                    if PART_RE.match(f.name) or TMP_RE.match(f.name):
                        f.unlink()
                        removed.append(str(f.relative_to(self.out)))
        for rel in (previous or {}).get("figures", []) or []:
            f = self.out / "figures" / Path(str(rel)).name
            if f.is_file():
                f.unlink()
                removed.append(str(f.relative_to(self.out)))
        for d in (self.metrics_dir, self.traces_dir, self.figures_dir):
            _rmdir_if_empty(d)
        if (self.out / REPORT).is_file():
            (self.out / REPORT).unlink()
            removed.append(REPORT)
        if (self.out / MANIFEST).exists():
            (self.out / MANIFEST).unlink()
            removed.append(MANIFEST)
        return removed

    def begin(self, manifest: dict) -> None:
        try:
            for d in (self.metrics_dir, self.traces_dir):
                if not d.exists():
                    d.mkdir()
                    self._created.append(d)
        except OSError as e:
            self._remove_created()
            raise write_failed(d, e) from None
        self.manifest = manifest
        try:
            self.save_manifest()
        except RunError:
            if self.out in self._created:
                self._remove_created()
            raise
        self._created = []

    def save_manifest(self, indent: int | None = None) -> None:
        """Compact while chunks are being recorded (it is rewritten after every chunk; json's indenting
        encoder is several times slower); the finished run's manifest is written indented."""
        text = json.dumps(self.manifest, indent=indent, default=str, separators=None if indent else (",", ":"))
        atomic_write_bytes(self.out / MANIFEST, text.encode())

    # ---- chunks ----
    def part(self, kind: str, name: str) -> Path:
        return (self.metrics_dir if kind == "metrics" else self.traces_dir) / f"part-{name}.parquet"

    def write_parts(self, name: str, metrics: pd.DataFrame, traces: pd.DataFrame | None) -> dict:
        """Traces first, metrics last; returns the parts' manifest entries."""
        parts = {"metrics": None, "traces": None}
        if traces is not None and len(traces):
            parts["traces"] = atomic_write_parquet(self.part("traces", name), traces)
        parts["metrics"] = atomic_write_parquet(self.part("metrics", name), metrics)
        return parts

    def mark_done(self, name: str, info: dict, parts: dict) -> None:
        self.manifest["chunks"][name].update(state="done", finished_at=now(), parts=parts, **info)
        self.save_manifest()

    def verify_chunk(self, name: str, entry: dict | None, config_ids: list[str],
                     trace_ids: list[str]) -> PartCheck:
        """Is chunk `name` done on disk? config_ids: its rows' ids in order; trace_ids: those with traces."""
        recorded = (entry or {}).get("parts") if (entry or {}).get("state") == "done" else None
        mpath, tpath = self.part("metrics", name), self.part("traces", name)
        if recorded is None and not mpath.exists():
            return PartCheck(False)  # at most a traces part of a write a kill interrupted: recomputed
        m_entry = (recorded or {}).get("metrics")
        table, problem = _read_verified(mpath, m_entry if recorded else None)
        if problem:
            return PartCheck(False, problem=f"metrics part {problem}")
        if "config_id" not in table.column_names or table.column("config_id").to_pylist() != list(config_ids):
            return PartCheck(False, problem="metrics part holds other configurations than this chunk's "
                                            "(foreign rows)")
        parts = {"metrics": m_entry or _info(mpath, table), "traces": None}
        t_entry = (recorded or {}).get("traces")
        if (recorded is not None and t_entry is None) or (recorded is None and not trace_ids
                                                          and not tpath.exists()):
            return PartCheck(True, parts)
        ttable, problem = _read_verified(tpath, t_entry)
        if problem:
            return PartCheck(False, problem=f"traces part {problem}")
        have = set(ttable.column("config_id").to_pylist()) if "config_id" in ttable.column_names else None
        if have != set(trace_ids):
            return PartCheck(False, problem="traces part holds other configurations than this chunk's "
                                            "(foreign rows)")
        parts["traces"] = t_entry or _info(tpath, ttable)
        return PartCheck(True, parts)

    def remove_chunk(self, name: str) -> None:
        for kind in ("metrics", "traces"):
            self.part(kind, name).unlink(missing_ok=True)

    def stray_parts(self, names: set[str]) -> list[Path]:
        """Part files in the engine's folders that belong to no chunk of the current plan."""
        out = []
        for d in (self.metrics_dir, self.traces_dir):
            if d.is_dir():
                out += [f for f in sorted(d.iterdir()) if f.name.endswith(".parquet")
                        and PART_RE.match(f.name) and f.name[5:-8] not in names]
        return out

    # ---- reading ----
    def part_problem(self, name: str, entry: dict) -> str | None:
        """What is wrong with the recorded parts of a done chunk (None: they verify by size and sha256)."""
        for kind, rec in (entry.get("parts") or {}).items():
            if rec is not None:
                problem = _hash_problem(self.part(kind, name), rec)
                if problem:
                    return f"{kind} part {problem}"
        return None

    def part_ids(self, name: str) -> list[str]:
        return pq.read_table(self.part("metrics", name), columns=["config_id"]).column(0).to_pylist()

    def damaged_chunks(self) -> dict[str, str]:
        """{name: problem} of the done chunks whose recorded parts do not verify (size and sha256)."""
        bad = {}
        for name, entry in self.manifest.get("chunks", {}).items():
            if entry.get("state") == "done":
                problem = self.part_problem(name, entry)
                if problem:
                    bad[name] = problem
        return bad

    def _load(self, kind: str) -> tuple[pd.DataFrame, dict[str, str]]:
        frames, damaged = [], {}
        for name, entry in sorted(self.manifest.get("chunks", {}).items()):
            rec = (entry.get("parts") or {}).get(kind) if entry.get("state") == "done" else None
            if rec is None:
                continue
            table, problem = _read_verified(self.part(kind, name), rec)
            if problem:
                damaged[name] = f"{kind} part {problem}"
                continue
            frames.append(table)
        if not frames:
            return pd.DataFrame(), damaged
        df = pa.concat_tables(frames, promote_options="default").to_pandas()
        keys = [c for c in ("row", "step") if c in df]
        if kind == "metrics" and df["row"].is_monotonic_increasing:
            return df, damaged
        return df.sort_values(keys).reset_index(drop=True), damaged

    def load_metrics(self, damaged: dict | None = None) -> pd.DataFrame:
        df, bad = self._load("metrics")
        if damaged is not None:
            damaged.update(bad)
        return df

    def load_traces(self, damaged: dict | None = None) -> pd.DataFrame | None:
        df, bad = self._load("traces")
        if damaged is not None:
            damaged.update(bad)
        return df if len(df) else None


def _rmdir_if_empty(d: Path) -> None:
    try:
        d.rmdir()
    except OSError:
        pass


def only_leftovers(out: Path) -> bool:
    """True if out holds nothing but what a run leaves before its first manifest (lock, empty engine
    folders, dot-files of interrupted writes): such a folder is a fresh start."""
    for f in out.iterdir():
        if f.name == LOCK or (TMP_RE.match(f.name) and f.is_file()):
            continue
        if f.name in ENGINE_DIRS and f.is_dir() and all(TMP_RE.match(g.name) for g in f.iterdir()):
            continue
        return False
    return True


def read_manifest(out: Path) -> dict:
    """The manifest of out, checked for the shape this engine writes; a clear InputError otherwise."""
    mpath = Path(out) / MANIFEST
    how = "rerun with --force to discard the results in it and start afresh, or choose another --out"
    try:
        text = mpath.read_text()
    except FileNotFoundError:
        raise InputError(f"{str(out)!r} holds no {MANIFEST}: not a sweep output directory") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{str(mpath)!r} cannot be read ({e.__class__.__name__}); {how}") from None
    try:
        m = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as e:
        raise InputError(f"{str(mpath)!r} is damaged (not valid JSON: {str(e)[:80]}); {how}") from None
    if isinstance(m, dict) and m.get("kind") == "tune":
        raise InputError(f"{str(out)!r} is the output of `sweep tune`, not of a sweep: `sweep show`, `report` and "
                         f"`compare` read it, and its steps are in {str(Path(out) / 'history.parquet')!r}")
    if not isinstance(m, dict) or m.get("kind") != "sweep":
        raise InputError(f"{str(mpath)!r} is damaged (not a sweep manifest: a JSON "
                         f"{type(m).__name__} without kind = 'sweep'); {how}")
    if m.get("format") != FORMAT:
        raise InputError(f"{str(mpath)!r} was written in manifest format {m.get('format')!r}, this engine "
                         f"writes format {FORMAT} (verified parts); {how}")
    shape = {"study": dict, "chunks": dict, "buckets": list, "n_rows": int, "table_hash": str, "versions": dict,
             "fingerprint": dict}
    for key, typ in shape.items():
        if not isinstance(m.get(key), typ):
            raise InputError(f"{str(mpath)!r} is damaged (its {key!r} entry is missing or not a "
                             f"{typ.__name__}); {how}")
    for name, c in m["chunks"].items():
        if not isinstance(c, dict) or (c.get("state") == "done" and not isinstance(c.get("parts"), dict)):
            raise InputError(f"{str(mpath)!r} is damaged (chunk {str(name)[:40]!r} has no parts record); {how}")
    return m


def suggest_output(out: Path) -> str:
    """' (did you mean ...?)' for a mistyped results folder, from its siblings that hold a manifest."""
    import difflib

    parent = Path(out).parent
    try:
        sibs = [p.name for p in parent.iterdir() if (p / MANIFEST).is_file()]
    except OSError:
        return ""
    close = difflib.get_close_matches(Path(out).name, sibs, n=1)
    return f" (did you mean {str(parent / close[0])!r}?)" if close else ""
