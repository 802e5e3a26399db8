"""XLA's own messages during a compile: its C++ log writes straight to file descriptor 2, past Python. When one
compile takes over two minutes XLA prints its slow-compile alarm (a banner of asterisks, "Very slow compile?
If you want to file a bug...", then "The operation took ..."): advice for XLA's developers, not something a
user can act on. `XlaMessages.captured` keeps such alarms off the terminal (they are kept for the manifest)
and passes every other line through to stderr."""
from __future__ import annotations

import contextlib
import os
import sys
import tempfile

from ..execute import signals

ALARM_SOURCE = "slow_operation_alarm"
ALARM_TEXT = ("Very slow compile?", "Slow compile?", "The operation took", "[Compiling module")


def split_alarms(text: str) -> tuple[str, list[str]]:
    """(the text without XLA's slow-operation alarms, the alarms, one string each)."""
    kept, alarms, block = [], [], None
    for line in text.splitlines(keepends=True):
        stripped = line.strip()
        if ALARM_SOURCE in line:
            if block:
                alarms.append("".join(block).strip())
            block = [line]
        elif block is not None and (not stripped or set(stripped) == {"*"} or
                                    any(a in stripped for a in ALARM_TEXT)):
            block.append(line)
        else:
            if block:
                alarms.append("".join(block).strip())
                block = None
            kept.append(line)
    if block:
        alarms.append("".join(block).strip())
    return "".join(kept), alarms


_redirect: dict = {}  # "saved": the descriptor file descriptor 2 had before an open `captured` block


def restore_stderr() -> None:
    """File descriptor 2 back where a `captured` block found it, if one is still open: a stop's one line must
    reach the terminal even when the signal landed inside the block's own set-up or clean-up."""
    saved = _redirect.pop("saved", None)
    if saved is not None:
        os.dup2(saved, 2)
        os.close(saved)


class XlaMessages:
    """`with x.captured(): ...` sends file descriptor 2 to a temporary file for the block; afterwards the
    alarms are in x.alarms and the rest is written to sys.stderr. A signal is held back while the descriptor
    is redirected and while it is restored (signals.deferred), so it cannot leave stderr in the file."""

    def __init__(self):
        self.alarms: list[str] = []

    @contextlib.contextmanager
    def captured(self):
        try:
            sys.stderr.flush()
        except (OSError, ValueError):
            pass
        with tempfile.TemporaryFile() as tmp:
            try:
                with signals.deferred():
                    try:
                        saved = os.dup(2)
                    except OSError:  # no file descriptor 2 to redirect (embedded interpreters)
                        saved = None
                    if saved is not None:
                        _redirect["saved"] = saved
                        os.dup2(tmp.fileno(), 2)
                yield
            finally:
                with signals.deferred():
                    if _redirect:
                        try:
                            sys.stderr.flush()
                        except (OSError, ValueError):
                            pass
                        restore_stderr()
                        tmp.seek(0)
                        kept, alarms = split_alarms(tmp.read().decode("utf-8", errors="replace"))
                        self.alarms += alarms
                        if kept:
                            sys.stderr.write(kept)
                            sys.stderr.flush()
