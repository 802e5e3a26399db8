"""`<out>/run.log`: what a run showed on the terminal (stdout and stderr, warnings included), appended per run
under a header line, without the progress bars' redraws (where the bars are drawn, the log gets plain
progress lines instead).

Output is captured from the start of a `sweep run` (`capture()`), held in memory, and written to the log only
once the run's manifest is in place (`attach(out)`): a run refused before that writes nothing, and a folder
is never made to look used by a log alone. The capture ends with the command, so its last line (the summary,
or why it stopped) is in the log too. From Python (`sweep.run`) `attach` starts the capture itself and
`release` ends it with the run."""
from __future__ import annotations

import datetime as _dt
import io
import os
import re
import sys
from contextlib import contextmanager
from pathlib import Path

LOG = "run.log"
_ESCAPES = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


class _Capture:
    def __init__(self, owner: str):
        self.owner = owner
        self.buffer: list[str] = []
        self.file = None
        self.streams = (sys.stdout, sys.stderr)

    def keep(self, text: str) -> None:
        text = _ESCAPES.sub("", text)
        if self.file is not None:
            self.file.write(text)
            self.file.flush()
        else:
            self.buffer.append(text)


class _Tee(io.TextIOBase):
    """A text stream that writes to `stream` and keeps a copy in the capture."""

    def __init__(self, stream, capture: _Capture):
        self._stream, self._capture = stream, capture

    def write(self, s: str) -> int:
        self._stream.write(s)
        if "\r" not in s:  # a progress bar's redraw: on the terminal only
            self._capture.keep(s)
        return len(s)

    def flush(self) -> None:
        self._stream.flush()

    def isatty(self) -> bool:
        return _isatty(self._stream)

    def fileno(self) -> int:
        return self._stream.fileno()

    @property
    def encoding(self):
        return getattr(self._stream, "encoding", "utf-8")

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


_active: _Capture | None = None


def _install(owner: str) -> _Capture:
    global _active
    cap = _Capture(owner)
    sys.stdout, sys.stderr = _Tee(sys.stdout, cap), _Tee(sys.stderr, cap)
    _active = cap
    return cap


def _uninstall(cap: _Capture) -> None:
    global _active
    sys.stdout, sys.stderr = cap.streams
    if cap.file is not None:
        cap.file.close()
    _active = None


def _last_words(exc: BaseException) -> str:
    from ..errors import USER_ERRORS, Interrupted, describe

    if isinstance(exc, Interrupted):
        return exc.message
    if isinstance(exc, USER_ERRORS):
        return describe(exc)
    if isinstance(exc, KeyboardInterrupt):
        return "sweep: stopped by Ctrl-C"
    return f"sweep: stopped by {exc.__class__.__name__}: {str(exc)[:500]}"


@contextmanager
def capture():
    """Capture the output of one `sweep run` command for its run.log (nothing is written unless the run
    reaches `attach`). An exception ending the command is logged with the line the terminal will show."""
    if _active is not None:  # nested (a run inside a run's command): the outer capture keeps it all
        yield
        return
    cap = _install("command")
    try:
        yield
    except BaseException as e:
        if cap.file is not None:
            cap.keep(_last_words(e).rstrip("\n") + "\n")
        raise
    finally:
        _uninstall(cap)


def attach(out: Path, title: str) -> None:
    """The run's manifest is written: from now on its output goes to <out>/run.log too (what came before,
    from the command's start, first)."""
    cap = _active or _install("run")
    if cap.file is not None:
        return
    stamp = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    cap.file = _open_log(Path(out) / LOG)
    cap.file.write(f"---- {title} at {stamp} (pid {os.getpid()})\n")
    for text in cap.buffer:
        cap.file.write(text)
    cap.buffer.clear()
    cap.file.flush()


def _open_log(path: Path):
    """run.log opened for appending inside the run's folder: a plain file with one name, created or found
    there, never through a link (one planted at run.log while the run starts included), a FIFO or a device; a
    RunError naming it otherwise, before anything is written."""
    import stat

    from ..store.files import NotOwnFile, file_kind, open_dir, write_failed

    try:
        dfd = open_dir(path.parent)
        try:
            fd = os.open(path.name, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK
                         | os.O_CLOEXEC, 0o644, dir_fd=dfd)
        finally:
            os.close(dfd)
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1:
            os.close(fd)
            raise NotOwnFile(path, f"it is {file_kind(st.st_mode)}" if not stat.S_ISREG(st.st_mode) else
                             f"it is a hard link ({st.st_nlink} names): appending would write into the other "
                             f"name's file too")
    except OSError as e:
        raise write_failed(path, e) from None
    return open(fd, "a", encoding="utf-8")


def note(text: str) -> None:
    """A line for the log only (the terminal shows it as a progress bar)."""
    if _active is not None and _active.file is not None:
        _active.keep(text.rstrip("\n") + "\n")


def release() -> None:
    """End a capture that `attach` started (a run from Python); a command's capture ends with the command."""
    if _active is not None and _active.owner == "run":
        _uninstall(_active)


def terminal(stream):
    """The stream under a capture's tee (for progress bars, whose redraws stay off the log)."""
    return stream._stream if isinstance(stream, _Tee) else stream
