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
- owned: `--force` deletes only the files a manifest of this engine lists (parts by name and sha256, the
  figures, the report); a folder whose manifest the engine cannot read as its own is refused, never
  cleaned. Temporary files carry the engine's own suffix (`.<name>.sweep-tmp-<pid>`): only those count
  as leftovers.
- inside the folder: the engine never writes, truncates or deletes through a symbolic link (a folder
  with links where it writes is refused) and never follows a link at its lock or temporary files.
"""
from __future__ import annotations

import datetime as _dt
import errno
import fcntl
import hashlib
import json
import os
import re
import stat
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import InputError, RunError
from .manifest_schema import TUNE_FORMAT, manifest_problem, tune_manifest_problem

MANIFEST = "manifest.json"
REPORT = "report.html"
LOCK = ".lock"
FORMAT = 2
PART_RE = re.compile(r"part-[bk]\d{3}-c\d{5}\.parquet")  # b: bucket chunks, k: rows carried over
TMP_SUFFIX = ".sweep-tmp-"
TMP_RE = re.compile(r"\..+\.sweep-tmp-\d+")  # always fullmatch: `$` would match before a final newline
ENGINE_DIRS = ("metrics", "traces", "figures")
ENGINE_FILES = (LOCK, MANIFEST, REPORT, "run.log")
IDS_DIGITS = 32  # hex digits of a chunk's config_id digest in the manifest's chunk_ids
MAX_COMPONENT_BYTES = 255

def now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def table_hash(config_ids) -> str:
    # to a list first: iterating an arrow-backed string column element by element is ~8x slower
    return hashlib.sha256("\n".join(pd.Series(config_ids).tolist()).encode()).hexdigest()


def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}{TMP_SUFFIX}{os.getpid()}")


def is_tmp(name: str) -> bool:
    return TMP_RE.fullmatch(name) is not None


def is_part(name: str) -> bool:
    return PART_RE.fullmatch(name) is not None


def ids_digest(config_ids) -> str:
    """What the manifest records of a chunk's rows: a digest of its config_ids in order."""
    return table_hash(config_ids)[:IDS_DIGITS]


def write_failed(path: Path, err: OSError) -> RunError:
    what = {errno.ENOSPC: "the disk is full", errno.EROFS: "the file system is read-only",
            errno.EACCES: "permission denied", errno.EDQUOT: "the disk quota is exceeded",
            errno.ELOOP: "it is a symbolic link (the engine never writes through a link)"}.get(
        err.errno, err.strerror or err.__class__.__name__)
    return RunError(f"cannot write {str(path)!r}: {what}", path=path)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write data to path so that path holds either its old content or all of data, never a mix."""
    tmp = _tmp_path(path)
    try:
        tmp.unlink(missing_ok=True)  # a leftover of a dead process with this PID (or a link: removed, not followed)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        with open(fd, "wb") as f:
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
    def check(cls, out: Path, force: bool = False) -> dict | None:
        """Validate the output path; return the previous manifest (None: nothing there, a fresh start).
        A manifest the engine cannot read as its own is an error with or without force: the engine deletes
        only what a manifest of its own lists."""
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
        if not out.exists():
            return None
        refuse_links(out)
        if only_leftovers(out):
            return None
        mpath = out / MANIFEST
        if not mpath.exists():
            raise InputError(f"output directory {str(out)!r} exists, is not empty and holds no {MANIFEST}: "
                             f"it is not a sweep output, and the engine never deletes what it did not write; "
                             f"choose another --out")
        return read_manifest(out)

    def lock(self) -> None:
        """Take the folder's exclusive lock (creating the folder); a held lock is an error naming its holder."""
        for _ in range(5):
            fd = self._open_lock()
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 200, 0).decode(errors="replace").split()
                os.close(fd)
                pid, since = (holder + ["?", "?"])[:2]
                raise InputError(f"output directory {str(self.out)!r} is in use by another sweep run (PID {pid}, "
                                 f"started {since}); wait for it to finish or choose another --out") from None
            # the file locked must still be the one at .lock: a run that gave up removes its own lock file
            # (under the lock), and a run that opened it before that must not hold a lock no one else sees
            try:
                here = os.lstat(self.out / LOCK)
            except FileNotFoundError:
                here = None
            st = os.fstat(fd)
            if here is not None and (here.st_ino, here.st_dev) == (st.st_ino, st.st_dev):
                break
            os.close(fd)
        else:
            raise RunError(f"cannot take the lock {str(self.out / LOCK)!r}: it is removed and created again "
                           f"by other runs", path=self.out / LOCK)
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()} {now()}\n".encode(), 0)
        except OSError as e:
            os.close(fd)
            self.abandon()
            raise write_failed(self.out / LOCK, e) from None
        self._lock_fd = fd

    def _open_lock(self) -> int:
        """Create the missing folders up to out (a folder another run creates meanwhile is simply there) and
        open .lock without following a link; a .lock that is not a plain file of its own is refused."""
        try:
            for p in (*reversed(self.out.parents), self.out):
                if not p.exists():
                    try:
                        p.mkdir()
                        self._created.append(p)
                    except FileExistsError:
                        pass
            refuse_links(self.out)
            fd = os.open(self.out / LOCK, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK,
                         0o644)
        except OSError as e:
            self.abandon()
            raise write_failed(self.out / LOCK, e) from None
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1:
            os.close(fd)
            what = "not a plain file" if not stat.S_ISREG(st.st_mode) else f"a hard link ({st.st_nlink} names)"
            raise InputError(f"output directory {str(self.out)!r}: its {LOCK} is {what}; the engine writes its "
                             f"lock only into a file of its own: remove it or choose another --out")
        return fd

    @property
    def locked(self) -> bool:
        return self._lock_fd is not None

    def unlock(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def abandon(self) -> None:
        """Undo lock()/begin() of a fresh folder whose first manifest could not be written. The lock file
        is removed only by the run that holds it and created the folder (lock() checks for that)."""
        if self._lock_fd is not None and self.out in self._created:
            (self.out / LOCK).unlink(missing_ok=True)
        self.unlock()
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
                    if is_tmp(f.name) and (f.is_file() or f.is_symlink()):
                        f.unlink()
                        removed.append(str(f.relative_to(self.out)))
        return removed

    def reset(self, previous: dict | None) -> list[str]:
        """--force: delete what the manifest of this engine lists (its parts, by name and sha256, its figures,
        its report) and the manifest; keep everything else."""
        removed = []
        if previous is None:
            return removed
        for name, c in previous["chunks"].items():
            for kind, rec in (c.get("parts") or {}).items():
                f = self.part(kind, name) if is_part(f"part-{name}.parquet") else None
                if rec and f is not None and f.name == rec["file"] and f.is_file() and not f.is_symlink() \
                        and _hash_problem(f, rec) is None:
                    f.unlink()
                    removed.append(str(f.relative_to(self.out)))
        listed = [self.figures_dir / Path(str(rel)).name for rel in previous.get("figures", [])]
        listed += [self.out / REPORT] if previous.get("report") == REPORT else []
        for f in listed:
            if f.is_file() and not f.is_symlink():
                f.unlink()
                removed.append(str(f.relative_to(self.out)))
        for d in (self.metrics_dir, self.traces_dir, self.figures_dir):
            _rmdir_if_empty(d)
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
            self.abandon()
            raise write_failed(d, e) from None
        self.manifest = manifest
        try:
            self.save_manifest()
        except RunError:
            if self.out in self._created:
                self.abandon()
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

    def stray_parts(self, names: set[str]) -> list[Path]:
        """Part files in the engine's folders that belong to no chunk of the current plan."""
        out = []
        for d in (self.metrics_dir, self.traces_dir):
            if d.is_dir():
                out += [f for f in sorted(d.iterdir()) if f.name.endswith(".parquet")
                        and is_part(f.name) and f.name[5:-8] not in names]
        return out

    # ---- reading ----
    def part_problem(self, name: str, entry: dict) -> str | None:
        """What is wrong with the recorded parts of a done chunk (None: they verify by size and sha256, and
        its rows are the configurations the plan gave this chunk)."""
        for kind, rec in (entry.get("parts") or {}).items():
            if rec is not None:
                problem = _hash_problem(self.part(kind, name), rec)
                if problem:
                    return f"{kind} part {problem}"
        if (entry.get("parts") or {}).get("metrics"):
            try:
                return self.ids_problem(name, self.part_ids(name))
            except (pa.ArrowException, OSError, KeyError) as e:
                return f"metrics part unreadable as parquet ({e.__class__.__name__})"
        return None

    def ids_problem(self, name: str, config_ids) -> str | None:
        """None if config_ids are the rows the manifest's plan gave chunk `name` (`chunk_ids`: a digest per
        chunk, written with the plan), else what is wrong: a part copied in from another run, even with its
        manifest entry, holds other configurations."""
        expected = self.manifest.get("chunk_ids")
        if expected is None:  # a manifest of an engine that did not record them: the sha256 checks only
            return None
        if name not in expected:
            return "metrics part belongs to no chunk of this run's plan (foreign rows)"
        if ids_digest(config_ids) != expected[name]:
            return "metrics part holds other configurations than this chunk's (foreign rows)"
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
            if problem is None:
                problem = self._rows_problem(name, kind, table)
            if problem:
                damaged[name] = f"{kind} part {problem}"
                continue
            frames.append(table)
        if not frames:
            return (self.empty_metrics() if kind == "metrics" else pd.DataFrame()), damaged
        df = pa.concat_tables(frames, promote_options="default").to_pandas()
        keys = [c for c in ("row", "step") if c in df]
        if kind == "metrics" and df["row"].is_monotonic_increasing:
            return df, damaged
        return df.sort_values(keys).reset_index(drop=True), damaged

    def _rows_problem(self, name: str, kind: str, table: pa.Table) -> str | None:
        """A verified part's rows against the plan's chunk_ids: the metrics part's ids must be the chunk's,
        a traces part's ids among them."""
        ids = table.column("config_id").to_pylist() if "config_id" in table.column_names else []
        if kind == "metrics":
            problem = self.ids_problem(name, ids)
        else:
            try:
                chunk_ids = self.part_ids(name)
            except (pa.ArrowException, OSError, KeyError):
                return "of a chunk whose metrics part is unreadable"
            problem = self.ids_problem(name, chunk_ids)
            if problem is None and not set(ids) <= set(chunk_ids):
                problem = "holds other configurations than this chunk's (foreign rows)"
        return problem and problem.removeprefix("metrics part ")

    def empty_metrics(self) -> pd.DataFrame:
        """The metrics table of a run with no finished chunk: no rows, the declared columns."""
        cols = self.manifest.get("columns", {})
        names = ["config_id", "row"] + [c["name"] for c in cols.get("params", [])] + \
            [c["name"] for c in cols.get("metrics", [])] + ["status"]
        return pd.DataFrame({n: pd.Series(dtype="int64" if n == "row" else object) for n in dict.fromkeys(names)})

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
    folders, the engine's own temporary files of interrupted writes): such a folder is a fresh start."""
    for f in out.iterdir():
        if f.name == LOCK or (is_tmp(f.name) and f.is_file()):
            continue
        if f.name in ENGINE_DIRS and f.is_dir() and all(is_tmp(g.name) for g in f.iterdir()):
            continue
        return False
    return True


def links_inside(out: Path) -> list[str]:
    """The symbolic links where the engine writes in out: its own files, its folders and what they hold."""
    found = [f.name for f in out.iterdir() if f.is_symlink() and (f.name in ENGINE_FILES + ENGINE_DIRS
                                                                   or is_tmp(f.name))]
    for d in ENGINE_DIRS:
        sub = out / d
        if sub.is_dir() and not sub.is_symlink():
            found += [f"{d}/{f.name}" for f in sub.iterdir() if f.is_symlink()]
    return sorted(found)


def refuse_links(out: Path) -> None:
    """An InputError for an output folder with symbolic links where the engine writes (followed, they
    would make it write, truncate or delete files outside the folder)."""
    links = links_inside(out) if out.is_dir() else []
    if links:
        shown = ", ".join(f"{rel!r} -> {os.readlink(out / rel)!r}"[:120] for rel in links[:3])
        more = f" and {len(links) - 3} more" if len(links) > 3 else ""
        raise InputError(f"output directory {str(out)!r} holds symbolic links where the engine writes ({shown}"
                         f"{more}); it writes only plain files inside its folder, never through a link: remove "
                         f"the links or choose another --out")


MAX_MANIFEST_BYTES = 1 << 30
NOT_OURS = ("the engine deletes and overwrites only what a manifest of its own lists, so it leaves this folder "
            "as it is: choose another --out, or move the folder away yourself")


# kind -> (the format this engine reads, its schema check, how a message names it, what to do about another format)
MANIFEST_KINDS = {
    "sweep": (FORMAT, manifest_problem, "manifest", f"this engine reads and writes format {FORMAT} (verified parts)"),
    "tune": (TUNE_FORMAT, tune_manifest_problem, "tune manifest",
             f"this engine reads format {TUNE_FORMAT}; rerun the tune into a new --out"),
}


def read_manifest(out: Path, kind: str = "sweep") -> dict:
    """The manifest of out, checked against the schema this engine writes for `kind` ("sweep" or "tune",
    sweep/manifest_schema.py); a clear InputError otherwise (never a suggestion to --force: a folder whose
    manifest is not the engine's own is not the engine's to clean). A sweep reader given a tune's output is
    told so by kind, before the sweep schema."""
    mpath = Path(out) / MANIFEST

    def damaged(what: str) -> InputError:
        return InputError(f"{str(mpath)!r} is not a manifest this engine can read ({what}); {NOT_OURS}")

    try:
        st = os.lstat(mpath)
        if stat.S_ISLNK(st.st_mode) or not stat.S_ISREG(st.st_mode):
            raise damaged("it is a symbolic link or not a plain file")
        with open(mpath, "rb") as f:
            data = f.read(MAX_MANIFEST_BYTES + 1)
        if len(data) > MAX_MANIFEST_BYTES:
            raise damaged(f"it is larger than {MAX_MANIFEST_BYTES:,} bytes")
        text = data.decode()
    except FileNotFoundError:
        raise InputError(f"{str(out)!r} holds no {MANIFEST}: not a sweep output directory") from None
    except (OSError, UnicodeDecodeError) as e:
        raise damaged(f"it cannot be read: {e.__class__.__name__}") from None
    try:
        m = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as e:
        raise damaged(f"not valid JSON: {str(e)[:80]}") from None
    if kind == "sweep" and isinstance(m, dict) and m.get("kind") == "tune":
        raise InputError(f"{str(out)!r} is the output of `sweep tune`, not of a sweep: `sweep show`, `report` and "
                         f"`compare` read it, and its steps are in {str(Path(out) / 'history.parquet')!r}")
    fmt, problem_of, label, hint = MANIFEST_KINDS[kind]
    if not isinstance(m, dict) or m.get("kind") != kind:
        raise damaged(f"not a {kind} manifest: a JSON {type(m).__name__} without kind = {kind!r}")
    if m.get("format") != fmt:
        raise damaged(f"{label} format {str(m.get('format'))[:20]!r}; {hint}")
    problem = problem_of(m)
    if problem:
        raise damaged(f"damaged: {problem}")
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
