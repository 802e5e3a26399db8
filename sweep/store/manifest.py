"""The manifest of a run's folder (manifest.json): read back and checked against the schema this engine
writes (sweep/store/manifest_schema.py), or refused with the reason; never a suggestion to clean a folder
that is not the engine's own."""
from __future__ import annotations

import json
from pathlib import Path

from ..errors import InputError
from .files import MANIFEST, NotOwnFile, only_leftovers, read_plain
from .manifest_schema import TUNE_FORMAT, manifest_problem, tune_manifest_problem

FORMAT = 2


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
    sweep/store/manifest_schema.py); a clear InputError otherwise (never a suggestion to --force: a folder whose
    manifest is not the engine's own is not the engine's to clean). A sweep reader given a tune's output is
    told so by kind, before the sweep schema."""
    mpath = Path(out) / MANIFEST

    def damaged(what: str) -> InputError:
        return InputError(f"{str(mpath)!r} is not a manifest this engine can read ({what}); {NOT_OURS}")

    try:
        text = read_plain(mpath, MAX_MANIFEST_BYTES).decode()
    except FileNotFoundError:
        raise InputError(f"{str(out)!r} holds no {MANIFEST}: not a sweep output directory") from None
    except NotOwnFile as e:
        raise damaged(f"it is {e.strerror}; a manifest is a plain file") from None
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

def manifest_kind(out: Path) -> str | None:
    """The `kind` of out's manifest ("sweep", "tune"); None where there is none, or it is no plain file of
    readable JSON (the readers then say what is wrong with it). Never waits on a FIFO or reads without bound."""
    try:
        m = json.loads(read_plain(Path(out) / MANIFEST, MAX_MANIFEST_BYTES))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return None
    return m.get("kind") if isinstance(m, dict) else None


def check_own_folder(out: Path, kind: str, what: str) -> None:
    """An InputError unless out is a folder the engine may write its `kind` output into: none yet, empty,
    only the leftovers of an interrupted start, or an output of that kind (a manifest of its own). Files of
    that output's names without such a manifest are not the engine's: it never overwrites them."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"output path {str(out)!r} is a file, not a directory; choose another --out")
    if not out.is_dir() or not any(out.iterdir()) or only_leftovers(out):
        return
    found = manifest_kind(out)
    if found == kind:
        return
    holds = ("is a sweep's output (sweep run)" if found == "sweep" else f"holds no {MANIFEST} of a {kind}"
             if found is None else f"is the output of a {found}")
    raise InputError(f"output directory {str(out)!r} exists, is not empty and {holds}; the engine never "
                     f"writes into a folder it did not create for {what}, nor over files it did not write; "
                     f"choose another --out")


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
