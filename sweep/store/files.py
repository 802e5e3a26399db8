"""Files inside a run's folder: written atomically (a dot-file, fsynced, renamed into place), never
through a symbolic link, with the engine's own temporary names; the path checks before anything is written."""
from __future__ import annotations

import datetime as _dt
import errno
import hashlib
import os
import re
import stat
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


class NotOwnFile(OSError):
    """Something the engine did not write where it writes or reads (a link, a FIFO, a device, a folder swapped
    for a link): the write or read is refused, naming it."""

    size_differs = False

    def __init__(self, path: Path, what: str):
        super().__init__(errno.EPERM, what, str(path))


def file_kind(mode: int) -> str:
    return next((what for test, what in ((stat.S_ISLNK, "a symbolic link"), (stat.S_ISFIFO, "a FIFO"),
                                         (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                                         (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a directory"))
                 if test(mode)), "not a plain file")


# (st_dev, st_ino) of the engine's folders (metrics, traces, figures) of a run's folder, as its run made or found
# them: a write into one that is since another directory (swapped in during the run) is refused
_pinned: dict[str, tuple[int, int]] = {}


def pin_dir(d: Path) -> None:
    """Remember engine folder d (a real directory, not a link) as the one this run writes into (forget it
    where there is none yet)."""
    try:
        st = os.lstat(d)
    except FileNotFoundError:
        st = None
    if st is not None and stat.S_ISDIR(st.st_mode):
        _pinned[os.path.abspath(d)] = (st.st_dev, st.st_ino)
    else:
        _pinned.pop(os.path.abspath(d), None)


def open_dir(d: Path) -> int:
    """An fd of the directory d where the engine writes a file. One of its own folders (metrics, traces,
    figures) is opened from the run's folder without following a link, and must be the directory the run
    pinned: every write then goes through this fd, so a folder swapped for a link (or another directory)
    after this check still cannot receive the file outside."""
    if d.name not in OWN_DIRS:
        return os.open(d, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    top = os.open(d.parent, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        try:
            fd = os.open(d.name, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC, dir_fd=top)
        except OSError as e:
            if e.errno not in (errno.ELOOP, errno.ENOTDIR):
                raise
            what = file_kind(os.stat(d.name, dir_fd=top, follow_symlinks=False).st_mode)
            raise NotOwnFile(d, f"{str(d)!r} is {what}, not the run's own folder (replaced while the run "
                                f"wrote?); the engine writes only inside its folder, never through a link") from None
    finally:
        os.close(top)
    st, want = os.fstat(fd), _pinned.get(os.path.abspath(d))
    if want is not None and (st.st_dev, st.st_ino) != want:
        os.close(fd)
        raise NotOwnFile(d, f"{str(d)!r} is another directory than the one this run made or found there "
                            f"(replaced while the run wrote?); the engine writes only into its own folders")
    return fd


# folders whose existing files the engine replaces only where it wrote them: abspath -> {name: sha256 it wrote}
_guarded: dict[str, dict[str, str]] = {}


def guard_dir(d: Path, written: dict[str, str]) -> None:
    """From now on a file in d is replaced only if it is absent or holds what the engine wrote there
    (written: name -> sha256, as recorded; each write adds its own)."""
    _guarded[os.path.abspath(d)] = dict(written)


# what every figure the engine draws says of itself (a PNG text chunk before the image data): one it drew just
# before a kill, not yet in the manifest, is still its own to draw again
FIGURE_MARK = "sweep engine figure"


def _own_at(dfd: int, name: str, sha256: str | None) -> bool:
    """Does the file name in dfd hold what the engine wrote there (sha256), or a figure it drew (FIGURE_MARK)?"""
    try:
        fd = os.open(name, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, dir_fd=dfd)
    except OSError:
        return False
    h = hashlib.sha256()
    with open(fd, "rb") as f:
        head = f.read(1 << 16)
        if head.startswith(b"\x89PNG") and b"tEXtSoftware\x00" + FIGURE_MARK.encode() in head:
            return True
        h.update(head)
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return sha256 is not None and h.hexdigest() == sha256


def replace_bytes(path: Path, data: bytes) -> None:
    """Write data to path so that path holds either its old content or all of data, never a mix: a new
    temporary file (O_EXCL, never through a link) in path's directory, fsynced and renamed over path, through
    the directory's fd (open_dir). A link, FIFO or device at path is refused, not replaced (the engine
    replaces only files); a hard link is not written through (the rename gives path a new file). An OSError
    (NotOwnFile for what the engine refuses) names the path."""
    tmp = _tmp_path(path).name
    dfd = open_dir(path.parent)
    try:
        try:
            st = os.stat(path.name, dir_fd=dfd, follow_symlinks=False)
        except FileNotFoundError:
            st = None
        if st is not None and not stat.S_ISREG(st.st_mode):
            raise NotOwnFile(path, f"{file_kind(st.st_mode)} is there, not a file the engine wrote; the engine "
                                   f"never writes through or replaces a link or special file: remove it")
        guarded = _guarded.get(os.path.abspath(path.parent))
        if st is not None and guarded is not None and not _own_at(dfd, path.name, guarded.get(path.name)):
            raise NotOwnFile(path, "a file the engine did not write is there (or one changed since it wrote it); "
                                   "the engine never overwrites a file it did not write: move it away")
        try:
            os.unlink(tmp, dir_fd=dfd)  # a leftover of a dead process with this PID (or a link: removed, not followed)
        except FileNotFoundError:
            pass
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644,
                         dir_fd=dfd)
            with open(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path.name, src_dir_fd=dfd, dst_dir_fd=dfd)
            if guarded is not None:
                guarded[path.name] = hashlib.sha256(data).hexdigest()
        except BaseException:
            try:
                os.unlink(tmp, dir_fd=dfd)
            except OSError:
                pass
            raise
    finally:
        os.close(dfd)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """replace_bytes, its OSError a RunError naming the path and the cause."""
    try:
        replace_bytes(path, data)
    except OSError as e:
        raise write_failed(path, e) from None


def open_plain(path: Path, max_bytes: int, expect_bytes: int | None = None):
    """path opened for reading (a binary file object), if it is a plain file of at most max_bytes
    (expect_bytes: of exactly that many), opened without following a link and without waiting on a FIFO;
    a NotOwnFile otherwise, before anything is read (size_differs: only its size is not expect_bytes)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise NotOwnFile(path, "a symbolic link") from None
        raise
    f = open(fd, "rb")
    st = os.fstat(fd)
    problem = None
    if not stat.S_ISREG(st.st_mode):
        problem = file_kind(st.st_mode)
    elif st.st_size > max_bytes:
        problem = f"{st.st_size:,} bytes, more than the {max_bytes:,} a reader takes"
    elif expect_bytes is not None and st.st_size != expect_bytes:
        problem = f"{st.st_size:,} bytes, not the {expect_bytes:,} recorded"
    if problem:
        f.close()
        err = NotOwnFile(path, problem)
        err.size_differs = stat.S_ISREG(st.st_mode) and st.st_size <= max_bytes
        raise err
    return f


def read_plain(path: Path, max_bytes: int) -> bytes:
    """The bytes of a plain file of at most max_bytes (open_plain)."""
    with open_plain(path, max_bytes) as f:
        data = f.read(max_bytes + 1)
    if len(data) > max_bytes:  # grown since it was opened
        raise NotOwnFile(path, f"more than {max_bytes:,} bytes")
    return data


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

def specials_inside(out: Path) -> list[tuple[str, str]]:
    """(name, what) of the files of its own (besides its lock, checked when taken) that are no file of the engine:
    a FIFO, device, socket or directory, or a run.log with a second name (a hard link: appending to it would write
    into the other name's file too)."""
    found = []
    for name in OWN_FILES:
        if name == LOCK:
            continue
        try:
            st = os.lstat(out / name)
        except FileNotFoundError:
            continue
        if stat.S_ISLNK(st.st_mode):
            continue  # refused as a link
        if not stat.S_ISREG(st.st_mode):
            found.append((name, file_kind(st.st_mode)))
        elif name == "run.log" and st.st_nlink > 1:
            found.append((name, f"a hard link ({st.st_nlink} names)"))
    return found

def refuse_links(out: Path) -> None:
    """An InputError for an output folder with symbolic links where the engine writes (followed, they
    would make it write, truncate or delete files outside the folder), or special files or a hard-linked log
    where its own files go."""
    special = specials_inside(out) if out.is_dir() else []
    if special:
        shown = ", ".join(f"{name!r} is {what}" for name, what in special)
        raise InputError(f"output directory {str(out)!r}: {shown}; the engine reads and writes only plain files "
                         f"of its own there: remove it or choose another --out")
    links = links_inside(out) if out.is_dir() else []
    if links:
        shown = ", ".join(f"{rel!r} -> {os.readlink(out / rel)!r}"[:120] for rel in links[:3])
        more = f" and {len(links) - 3} more" if len(links) > 3 else ""
        raise InputError(f"output directory {str(out)!r} holds symbolic links where the engine writes ({shown}"
                         f"{more}); it writes only plain files inside its folder, never through a link: remove "
                         f"the links or choose another --out")
