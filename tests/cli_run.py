"""cli(capsys, *args): the `sweep` command line run in this process -> (exit code, stdout, stderr)."""
from __future__ import annotations

from sweep.cli import main


def cli(capsys, *args) -> tuple[int, str, str]:
    rc = main([str(a) for a in args])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err
