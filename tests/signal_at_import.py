"""Run the CLI (`python signal_at_import.py WHEN SIG -- ARGS...`) and send this process SIG at a chosen moment of
an import, in whichever thread imports:

- WHEN = `import:K`: when the K-th module is found (the audit event "import", any thread) after the CLI took
  over SIGTERM (before that Python's own handling applies);
- WHEN = `extension:NAME`: at the first Python call that the initialisation of the compiled extension module
  NAME makes (its C++ calling back into Python), where an exception raised would unwind C++ frames.

It prints `sent MONOTONIC_S` on stderr when it sends the signal (the clock is the machine's, the same in the
test's process), and with WHEN = `import:0` only counts: `imports N` at the end.
"""
from __future__ import annotations

import os
import runpy
import signal
import sys
import time

_sent = []
_count = [0]


def _send(sig: int) -> None:
    if not _sent:
        _sent.append(time.monotonic())
        print(f"sent {_sent[0]:.6f}", file=sys.stderr, flush=True)
        os.kill(os.getpid(), sig)


def at_import(k: int, sig: int):
    def hook(event, args):
        if event == "import" and not _sent and callable(signal.getsignal(signal.SIGTERM)):
            _count[0] += 1
            if _count[0] == k:
                _send(sig)
    return hook


def in_extension(name: str, k: int, sig: int):
    def trace(frame, event, arg):
        if event == "call" and not _sent and not frame.f_code.co_filename.startswith("<frozen importlib"):
            _count[0] += 1
            if _count[0] == k:
                sys.settrace(None)
                _send(sig)
        return None

    def hook(event, args):
        if event == "import" and args[0] == name and not _sent:
            sys.settrace(trace)  # this thread's calls from here on: the extension's init calling Python
    return hook


def main() -> None:
    when, sig, sep, *argv = sys.argv[1:]
    assert sep == "--", sys.argv
    kind, _, what = when.partition(":")
    sig = getattr(signal, sig)
    if kind == "import":
        sys.addaudithook(at_import(int(what), sig))
    else:
        name, _, k = what.partition(":")
        sys.addaudithook(in_extension(name, int(k or 1), sig))
    if kind == "import" and int(what) == 0:  # the CLI ends with os._exit: no atexit
        leave = os._exit

        def counted_exit(rc):
            print(f"imports {_count[0]}", file=sys.stderr, flush=True)
            leave(rc)
        os._exit = counted_exit
    sys.argv = ["sweep", *argv]
    runpy.run_module("sweep.cli", run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    main()
