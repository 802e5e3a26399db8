"""Files inside a run's folder: written atomically (a dot-file, fsynced, renamed into place), never
through a symbolic link, with the engine's own temporary names; the path checks before anything is written."""
from __future__ import annotations

import datetime as _dt
import errno
import os
import re
from pathlib import Path

from ..errors import InputError, RunError

LOCK = ".lock"
MANIFEST = "manifest.json"
REPORT = "report.html"
TMP_SUFFIX = ".sweep-tmp-"
TMP_RE = re.compile(r"\..+\.sweep-tmp-\d+")  # always fullmatch: `$` would match before a final newline
OWN_DIRS = ("metrics", "traces", "figures", "kept")
OWN_FILES = (LOCK, MANIFEST, REPORT, "run.log")  # the files of its own the engine writes into a run's folder
MAX_COMPONENT_BYTES = 255


def now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")

def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}{TMP_SUFFIX}{os.getpid()}")

def is_tmp(name: str) -> bool:
    return TMP_RE.fullmatch(name) is not None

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

def check_out_arg(out, name: str = "out") -> None:
    if out is not None and not isinstance(out, (str, os.PathLike)):
        raise InputError(f"{name} = {str(out)[:60]!r} ({type(out).__name__}) must be a path (str or "
                         f"os.PathLike) of an output directory")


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
        if f.name in OWN_DIRS and f.is_dir() and all(is_tmp(g.name) for g in f.iterdir()):
            continue
        return False
    return True

def links_inside(out: Path) -> list[str]:
    """The symbolic links where the engine writes in out: its own files, its folders and what they hold."""
    found = [f.name for f in out.iterdir() if f.is_symlink() and (f.name in OWN_FILES + OWN_DIRS
                                                                   or is_tmp(f.name))]
    for d in OWN_DIRS:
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
