"""Ctrl-C (SIGINT) and SIGTERM as one exception, at any moment of a command, never lost.

Python runs a signal handler between two bytecodes of the main thread, wherever they are. When that is
inside a garbage-collector callback (JAX registers one, `_xla_gc_callback`), the exception the handler
raises is "ignored" by the collector: printed as an unraisable exception and gone, and the run would go on.
So the handler here both raises `Stopped` and records the signal; the unraisable hook, quiet about a
swallowed `Stopped`, delivers the signal to the main thread again (the handler raises once the callback has
returned); a `Stopped` no one has taken up (`stopped_by`, `handling`) WATCH_S after it was raised was
swallowed elsewhere (a library's broad except) and is delivered again the same way; and `check()` at the
engine's safe points (after a chunk, between the run's steps, before a command returns) raises it again if
it was swallowed all the same. A signal that arrives while the first one is
being handled (the cleanup that saves the manifest) is recorded, not raised into the cleanup.

A handler runs only between bytecodes: while the main thread is inside one long call into C++ (XLA compiling
a program, a computation on the CPU) a signal waits for that call to return, seconds or minutes. Such calls
run in a daemon thread of their own (`in_thread`) while the main thread waits on it, a wait a signal cuts
short: the command stops at once and leaves the call behind (the CLI then ends the process without waiting
for it, sweep/cli.py `leave_now`). `deferred()` holds a signal back over a few lines that must
not be cut in two (a file descriptor redirected and restored).

Nor is anything raised into an import: a compiled extension module's initialisation runs Python code (jaxlib's
MLIR bindings build their enums at import), and an exception raised there unwinds C++ that does not expect
one, which aborts the process (exit -6, a traceback from inside the import). A signal that comes while the
main thread imports is delivered to it again every IMPORT_RETRY_S until the import is over; the CLI imports
what a command needs in a thread of its own while the main thread waits (`in_thread`), so that the wait, not
the import, is where a signal lands.

Only the standard library is imported here: the CLI installs the handlers before it imports anything heavy.
"""
from __future__ import annotations

import _thread
import os
import select
import signal
import sys
import threading
import time
from contextlib import contextmanager

NAMES = {signal.SIGINT: "Ctrl-C", signal.SIGTERM: "SIGTERM"}


class Stopped(KeyboardInterrupt):
    """A SIGINT or SIGTERM; exit code 128 + the signal number (130, 143)."""

    def __init__(self, signum: int):
        super().__init__(NAMES.get(signum, f"signal {signum}"))
        self.signum = signum
        self.name = NAMES.get(signum, f"signal {signum}")
        self.exit_code = 128 + signum


_received: list[int] = []
_state = {"handling": False, "installed": 0, "done": False, "deferred": 0, "pending": False, "taken": True,
          "epoch": 0, "in_hook": False, "watching": None, "releasing": False}
_saved: dict = {}


WATCH_S = 0.4  # a Stopped raised and not taken up by the command (stopped_by) this long after is raised again


def _raise(signum: int):
    """Raise Stopped(signum), watched: if no one takes it up within WATCH_S (something swallowed it: a
    callback, a library's broad except), the signal is delivered to the main thread again."""
    _state["handling"] = True
    _state["taken"] = False

    _later(WATCH_S, signum)
    raise Stopped(signum)


# Deliveries due later, made by one watcher thread per install (`_watch`): the handler only appends to this
# list and writes a byte to the watcher's pipe. It never starts a thread or takes a lock: it runs between two
# bytecodes of the main thread, which may hold a lock the handler would wait for, and it may run nested in
# itself. The watcher sleeps in select() until the next delivery is due or the handler wakes it (a thread
# polling every few ms would take the GIL from the main thread as often, for the whole command).
_due: list[tuple[float, int, str, int]] = []  # (monotonic time, signum, "lost" | "import", epoch)


def _wake() -> None:
    pipe = _saved.get("wake")  # taken out before its ends are closed: a number reused by another file is not it
    if pipe is not None:
        try:
            os.write(pipe[1], b"\0")
        except OSError:  # the pipe is full: the watcher is awake anyway
            pass


def _later(delay_s: float, signum: int, kind: str = "lost") -> None:
    """Deliver signum to the main thread again after delay_s, unless by then the command is done or its
    handlers were given back (`epoch`: a later command's are not this one's), or, for a lost stop, it was
    taken up (`kind` "lost"), for one that came during an import, it was raised meanwhile ("import")."""
    _due.append((time.monotonic() + delay_s, signum, kind, _state["epoch"]))
    _wake()


IMPORT_RETRY_S = 0.02  # a signal that came during an import is delivered again this often until it is over


def _inside_import(frame) -> bool:
    """Whether the main thread is importing a module (frame: where the handler interrupted it)."""
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


def _deliver(signum: int, kind: str, epoch: int) -> None:
    if _state["epoch"] != epoch or not _state["installed"] or _state["done"]:
        return
    if kind == "lost" and not _state["taken"]:
        _state["handling"] = False  # nothing is handling the lost one
        _thread.interrupt_main(signum)
    elif kind == "import" and not _state["handling"]:
        _thread.interrupt_main(signum)


def _watch(epoch: int, wake_fd: int) -> None:
    """The deliveries that come due, until this install's handlers are given back."""
    while _state["watching"] == epoch:
        now = time.monotonic()
        for item in [d for d in _due if d[0] <= now]:
            _due.remove(item)
            _deliver(*item[1:])
        due = [d[0] for d in _due]
        if select.select([wake_fd], [], [], max(0.0, min(due) - now) if due else None)[0]:
            os.read(wake_fd, 4096)


def _handler(signum, frame):
    _received.append(signum)
    if _state["in_hook"] or _state["releasing"]:  # the unraisable hook is arranging the delivery again; the
        return                                    # handlers are being given back
    if _state["deferred"]:
        _state["pending"] = True
        return
    if _state["handling"] or _state["done"]:
        return
    if _inside_import(frame):
        _later(IMPORT_RETRY_S, signum, "import")  # raised once the main thread is out of the import
        return
    _raise(signum)


def _unraisable(hook):
    def quiet(info):
        if isinstance(info.exc_value, Stopped):  # swallowed by a callback: raised again once it has returned
            _state["in_hook"] = True  # a delivery meanwhile only records: a raise in the hook would be lost
            try:
                _again(info.exc_value.signum)
            finally:
                _state["in_hook"] = False
            return
        hook(info)
    quiet.sweep_quiet = True
    return quiet


AGAIN_S = 0.005  # a lost Stopped is delivered again this much later (the collector's callback has returned)


def _again(signum: int) -> None:
    """The handler's Stopped was lost (a garbage-collector callback ran the handler and swallowed what it
    raised): deliver the signal to the main thread once more, a moment later, when the main thread is out of
    the collector, so that the handler raises there instead of at the next safe point (seconds of figures
    away)."""
    if threading.current_thread() is threading.main_thread():
        _later(AGAIN_S, signum)


def install() -> bool:
    """Take over SIGINT and SIGTERM (main thread only; nested calls count). True if installed now."""
    if threading.current_thread() is not threading.main_thread():
        return False
    if _state["installed"] == 0:
        _received.clear()
        _state["handling"] = _state["done"] = _state["pending"] = False
        _state["taken"] = True
        _state["epoch"] += 1
        _due.clear()
        _state["watching"] = _state["epoch"]
        _state["releasing"] = False
        _saved["wake"] = os.pipe()
        os.set_blocking(_saved["wake"][1], False)
        _saved["watcher"] = threading.Thread(target=_watch, args=(_state["epoch"], _saved["wake"][0]),
                                             daemon=True, name="signal deliveries")
        _saved["watcher"].start()
        _saved["int"] = signal.signal(signal.SIGINT, _handler)
        _saved["term"] = signal.signal(signal.SIGTERM, _handler)
        _saved["unraisable"] = sys.unraisablehook
        if not getattr(sys.unraisablehook, "sweep_quiet", False):
            sys.unraisablehook = _unraisable(sys.unraisablehook)
    _state["installed"] += 1
    return True


def uninstall() -> None:
    """Undo one install(); the last one gives the handlers back (a signal that comes while it does is only
    recorded: received())."""
    if _state["installed"] == 0:
        return
    _state["installed"] -= 1
    if _state["installed"] == 0:
        # no delivery after the handlers are given back (it would reach the caller's handler: a KeyboardInterrupt
        # in whatever runs next): the watcher ends first, and one it has just made is only recorded
        _state["releasing"] = True
        _state["watching"] = None
        _wake()
        _saved.pop("watcher").join()
        for fd in _saved.pop("wake"):
            os.close(fd)
        sum(range(10))  # bytecodes: a delivery already made runs the handler here
        signal.signal(signal.SIGINT, _saved.pop("int"))
        signal.signal(signal.SIGTERM, _saved.pop("term"))
        sys.unraisablehook = _saved.pop("unraisable")


def received() -> Stopped | None:
    """The first signal received since install(), as a Stopped (None: none)."""
    return Stopped(_received[0]) if _received else None


def check() -> None:
    """A safe point: raise the signal received (and perhaps swallowed by a callback) as Stopped (not into an
    import: it is delivered again once that is over). Outside install() .. uninstall() it does nothing: a
    signal of an earlier command is not this caller's."""
    if _state["installed"] and _received and not _state["done"] and not _inside_import(sys._getframe(1)):
        _raise(_received[0])


def done() -> None:
    """The command's work is complete and its line printed: a signal from here on changes nothing."""
    _state["done"] = True
    _state["taken"] = True


def handling() -> None:
    """From here on a further signal is only recorded (the cleanup after the first one must finish)."""
    _state["handling"] = True
    _state["taken"] = True


def stopped_by(e: KeyboardInterrupt) -> Stopped:
    """The stop a caught KeyboardInterrupt stands for (the handler's Stopped, else the signal recorded, else a
    plain Ctrl-C), with further signals only recorded from here on while the caller saves what it has."""
    handling()
    return e if isinstance(e, Stopped) else (received() or Stopped(2))


def ignore_until_exit() -> None:
    """For the moments between a finished command and the process's exit (main thread only)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)


@contextmanager
def deferred():
    """A block a signal must not cut in two: a signal arriving inside it is recorded, and raised as Stopped
    when the block has ended (unless the command is already stopping or done). Only the main thread's blocks
    (the handler runs there); elsewhere it changes nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _state["deferred"] += 1
    try:
        yield
    finally:
        _state["deferred"] -= 1
    if not _state["deferred"] and _state["pending"]:
        _state["pending"] = False
        if _received and not _state["handling"] and not _state["done"]:
            _raise(_received[0])


# A wait of the main thread wakes this often: a signal the OS delivers to another thread (a computation's)
# does not interrupt it, and Python runs the handler only once the main thread runs again; check() then also
# raises a signal a callback swallowed meanwhile.
POLL_S = 0.2


class Job:
    """call() started in a daemon thread of its own; wait() gives its value (its exception raised there). The
    wait wakes every POLL_S and takes signals meanwhile: a signal ends it at once (Stopped) and leaves the
    call running in its thread, which holds nothing the command still needs (the process does not wait for
    it at its exit)."""

    def __init__(self, call, name: str):
        self._done = threading.Event()
        self._box: dict = {}

        def work():
            try:
                self._box["value"] = call()
            except BaseException as e:  # handed to the waiting caller
                self._box["error"] = e
            finally:
                self._done.set()

        threading.Thread(target=work, daemon=True, name=name).start()

    def wait(self, timeout_s: float | None = None):
        """The call's value once it has returned; None if it has not within timeout_s."""
        end = None if timeout_s is None else time.monotonic() + timeout_s
        while not self._done.wait(POLL_S if end is None else max(0.0, min(POLL_S, end - time.monotonic()))):
            check()
            if end is not None and time.monotonic() >= end:
                return None
        if "error" in self._box:
            raise self._box["error"]
        return self._box["value"]


def in_thread(call, name: str):
    """call() in a daemon thread while the caller waits (a Job waited for without a bound)."""
    return Job(call, name).wait()
