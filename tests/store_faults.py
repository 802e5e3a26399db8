"""Fault injection into the output store, from the tests' side (the product has no hook for it).

`install(setattr_, hook)` makes the store call hook(point, name) at each step of a write:
  "tmp-written"  a file is written to its dot-file and fsynced, not yet renamed into place,
  "renamed"      it is renamed into place,
  "manifest"     a chunk's parts are written, its manifest entry is not yet updated,
where name is "metrics/part-....parquet", "traces/part-....parquet", "manifest.json" or the chunk's name.
It wraps what the store calls (`os.replace` as sweep.store.files sees it, and `Store.mark_done`); setattr_ is a
pytest monkeypatch's setattr (undone after the test) or the builtin setattr; hook=None stops the faults.
"""
from __future__ import annotations

import os
from pathlib import Path

import sweep.store.files as files_mod
from sweep.store.folder import Store

_MARK_DONE = Store.mark_done


def _label(path: Path) -> str:
    return f"{path.parent.name}/{path.name}" if path.parent.name in ("metrics", "traces") else path.name


class _StoreOs:
    """The os module for sweep.store.files, with replace() reporting the steps around the rename."""

    def __init__(self, hook):
        self._hook = hook

    def __getattr__(self, name):
        return getattr(os, name)

    def replace(self, src, dst, **dir_fds):
        where = dir_fds.get("dst_dir_fd")  # the store renames inside a directory's fd: its name from /proc
        label = _label(Path(os.readlink(f"/proc/self/fd/{where}")) / dst if where is not None else Path(dst))
        self._hook("tmp-written", label)
        os.replace(src, dst, **dir_fds)
        self._hook("renamed", label)


def install(setattr_, hook) -> None:
    if hook is None:
        setattr_(files_mod, "os", os)
        setattr_(Store, "mark_done", _MARK_DONE)
        return

    def mark_done(self, name, info, parts):
        hook("manifest", name)
        return _MARK_DONE(self, name, info, parts)

    setattr_(files_mod, "os", _StoreOs(hook))
    setattr_(Store, "mark_done", mark_done)
