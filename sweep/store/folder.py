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
- owned: the engine deletes or replaces only what it wrote: `--force` deletes the parts a manifest of this
  engine lists (by name and sha256), the figures it lists by a plain name with the sha256 recorded when they
  were drawn (unchanged since), the report; a file named like a part that neither a manifest records nor
  carries the engine's part metadata (a user's file) is refused by name, by a plain run and by --force, and
  never deleted; the new manifest then replaces the old one (a run stopped in between leaves a folder the
  same command accepts); a folder whose manifest the engine cannot read as its own is refused, never cleaned.
  Temporary files carry the engine's own suffix (`.<name>.sweep-tmp-<pid>`): only those count as leftovers.
- inside the folder: every file is a new one (O_EXCL, O_NOFOLLOW) renamed into place through its directory's
  fd, so no write follows a symbolic link or goes through a hard link; metrics/, traces/ and figures/ are
  opened from the folder without following a link and must be the directories the run found or made (one
  swapped for a link or another directory mid-run stops the run, naming it); run.log is appended to only
  as a plain file with one name; a folder with links, special files or a hard-linked log where the engine
  writes is refused before anything is written.
- bounded reads: a manifest or part is read only as a plain file of bounded size (a FIFO, a device or a link
  there is named, never waited on or read without end).
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import re
import stat
import sys
from pathlib import Path

from ..errors import InputError, RunError
from .files import (LOCK, MANIFEST, OWN_DIRS, REPORT, _rmdir_if_empty, atomic_write_bytes, check_out_path, guard_dir,
                    is_tmp, now, only_leftovers, open_plain, pin_dir, refuse_links, write_failed)
from .manifest import read_manifest
from .parts import _hash_problem, is_part, recorded_parts

FIGURE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,200}")  # a figure file the manifest may list
MAX_FIGURE_BYTES = 1 << 30
from .reading import RunReader


class Store(RunReader):
    """A run's folder being written: the checks before anything is written, the lock, the manifest (begun,
    saved after every chunk), --force's reset and the leftovers of killed writes."""

    def __init__(self, out: Path):
        super().__init__(out)
        self._lock_fd: int | None = None
        self._created: list[Path] = []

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
        previous = read_manifest(out)
        foreign = Store(out).foreign_parts(previous)
        if foreign:
            more = f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
            raise InputError(f"output directory {str(out)!r} holds {', '.join(repr(f) for f in foreign[:3])}{more}, "
                             f"named like the engine's parts but not written by it (no manifest entry, no part "
                             f"metadata of the engine, or not a plain file); the engine never deletes or overwrites "
                             f"a file it did not write, and pandas.read_parquet of the folder would read it with the "
                             f"results: move it out of the folder, or choose another --out")
        return previous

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
        self._pin_dirs()

    def _pin_dirs(self) -> None:
        """The engine's folders as this run finds or makes them: its writes go into these directories only."""
        for d in OWN_DIRS:
            pin_dir(self.out / d)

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
        for d in (self.out, self.metrics_dir, self.traces_dir, self.figures_dir):
            if d.is_dir() and not d.is_symlink():
                for f in d.iterdir():
                    if is_tmp(f.name) and (f.is_file() or f.is_symlink()):
                        f.unlink()
                        removed.append(str(f.relative_to(self.out)))
        return removed

    def reset(self, previous: dict | None) -> list[str]:
        """--force: delete what the manifest of this engine lists (its parts, those of the view and the kept
        ones, by name and sha256, its figures, its report); keep everything else. The manifest is left for
        the new run's to replace."""
        removed = []
        if previous is None:
            return removed
        kept = previous.get("kept") or {}
        for name, c in {**previous["chunks"], **kept}.items():
            for kind, rec in (c.get("parts") or {}).items():
                f = self.part(kind, name, name in kept) if is_part(f"part-{name}.parquet") else None
                if rec and f is not None and f.name == rec["file"] and f.is_file() and not f.is_symlink() \
                        and _hash_problem(f, rec) is None:
                    f.unlink()
                    removed.append(str(f.relative_to(self.out)))
        for f, why in self.own_figures(previous):
            if why is None:
                f.unlink()
                removed.append(str(f.relative_to(self.out)))
            else:
                print(f"sweep: --force: left {str(f.relative_to(self.out))!r}: {why}", file=sys.stderr)
        report = self.out / REPORT
        if previous.get("report") == REPORT and report.is_file() and not report.is_symlink():
            report.unlink()
            removed.append(REPORT)
        for d in (self.metrics_dir, self.traces_dir, self.figures_dir, self.kept_dir):
            _rmdir_if_empty(d)
        # the manifest stays until the new run's replaces it (atomically): a run stopped in between leaves a
        # folder of the engine's own that the same command accepts again
        return removed

    def own_figures(self, previous: dict) -> list[tuple[Path, str | None]]:
        """(file, None) for each figure the manifest lists that the engine wrote: a plain name of a plain file
        in figures/ whose size and sha256 are the ones recorded when it was drawn; (file, why not) for the
        others listed that are there (nothing outside figures/ is ever considered)."""
        recorded = previous.get("figure_files")
        recorded = recorded if isinstance(recorded, dict) else {}  # a forged one: no figure is the engine's
        out = []
        for name in previous.get("figures", []):
            if not isinstance(name, str) or not FIGURE_NAME.fullmatch(name):
                continue  # "../figures/notes.md": no figure name; never a path
            f = self.figures_dir / name
            if not f.is_file() or f.is_symlink():
                continue
            rec = recorded.get(name)
            if not isinstance(rec, dict):
                out.append((f, "the manifest records no sha256 of it (not a figure this engine drew)"))
            else:
                out.append((f, _hash_problem(f, rec) and "its content is not what the engine drew (altered since)"))
        return out

    def guard_figures(self) -> None:
        """Figures are drawn over a file in figures/ only where the engine drew it, unchanged since (by the
        manifest's figure_files); a manifest of an engine that recorded no sha256 vouches for its figures by name."""
        files = self.manifest.get("figure_files")
        if isinstance(files, dict):
            own = {k: v["sha256"] for k, v in files.items() if isinstance(v, dict) and isinstance(v.get("sha256"), str)}
        else:
            own = {}
            for name in self.manifest.get("figures") or []:
                f = self.figures_dir / str(name)
                if "figure_files" not in self.manifest and FIGURE_NAME.fullmatch(str(name)) and f.is_file():
                    try:
                        with open_plain(f, MAX_FIGURE_BYTES) as fh:
                            own[str(name)] = hashlib.sha256(fh.read()).hexdigest()
                    except OSError:
                        pass  # not a plain file of a figure's size: not vouched for
        guard_dir(self.figures_dir, own)

    def record_figures(self, names) -> None:
        """The figures this run drew (names in figures/): listed in the manifest with the size and sha256
        of each, so that --force deletes only those, unchanged."""
        files = self.manifest.get("figure_files")
        files = dict(files) if isinstance(files, dict) else {}
        for name in names:
            try:
                with open_plain(self.figures_dir / name, MAX_FIGURE_BYTES) as f:
                    data = f.read()
            except OSError:
                files.pop(name, None)
                continue
            files[name] = {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
        self.manifest["figures"] = sorted(set(self.manifest.get("figures", [])) | set(names))
        self.manifest["figure_files"] = files

    def begin(self, manifest: dict) -> None:
        try:
            for d in (self.metrics_dir, self.traces_dir):
                if not d.exists():
                    d.mkdir()
                    self._created.append(d)
        except OSError as e:
            self.abandon()
            raise write_failed(d, e) from None
        self._pin_dirs()
        self.earlier_parts = recorded_parts(self.manifest)
        drawn = self.manifest.get("figure_files")  # the earlier run's figures this one lists again: their sha256
        if "figure_files" not in manifest and isinstance(drawn, dict):
            manifest["figure_files"] = {k: v for k, v in drawn.items() if k in set(manifest.get("figures") or ())}
        self.manifest = manifest
        self.guard_figures()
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

    def mark_done(self, name: str, info: dict, parts: dict) -> None:
        self.manifest["chunks"][name].update(state="done", finished_at=now(), parts=parts, **info)
        self.save_manifest()
