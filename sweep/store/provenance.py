"""What produced the rows of a run: a fingerprint of the code that computes a row's values, and the package
versions.

Two hashes, each over the files' paths and bytes:
- the model's code: every `.py` of the model's package (or the single module that defines it);
- the engine's code (`engine_code_files`), found by folder so that a new file is covered without a list to
  keep: every `.py` of the `sweep` package except the folders and modules that only read and draw what is
  stored or parse the command line into a study (`report/`: pages, tables and figures of stored rows;
  `tune/`: `sweep tune`, which writes no sweep rows; `cli.py`: arguments into a study and options, which
  the manifest records; `figstyle.py`: figure style). Everything else computes or stores values: the model
  interface, `compute/` (buckets, the batched program, the runner, devices and precision), `input/` (the
  table and its config_ids: a changed expansion gives other values under the same id), `store/` (the
  parts' encoding, carried and kept rows, what a resume adopts), `execute/` (the plan and its chunk
  sizes, the Ray backend's rows), `api.py` (the run that writes the chunks) and the package's other modules.
Resuming a run under another fingerprint or other packages would mix rows of two computations in one table,
so `sweep run` compares the manifest's fingerprint with the current one before resuming.
"""
from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

from ..compute import devices as dev

ENGINE = Path(__file__).resolve().parents[1]  # the folder `sweep`
NOT_VALUES = ("report", "tune", "cli.py", "figstyle.py")  # read and draw, or parse arguments: see above


def engine_code_files(engine: Path | None = None) -> list[Path]:
    """Every .py of the engine except those of NOT_VALUES: sweep/model.py first, then by path."""
    engine = Path(engine or ENGINE)
    files = [f for f in sorted(engine.rglob("*.py"))
             if "__pycache__" not in f.parts and f.relative_to(engine).parts[0] not in NOT_VALUES]
    return sorted(files, key=lambda f: (f.name != "model.py" or f.parent != engine, f.relative_to(engine).as_posix()))


def engine_code_text(files: list[str]) -> str:
    """The fingerprint's engine files as a person reads them: by folder."""
    tops = [f for f in files if f.count("/") == 1]
    dirs = dict.fromkeys(f.split("/")[1] for f in files if f.count("/") > 1)
    return ", ".join(tops[:1] + [f"sweep/{d}/*.py" for d in dirs] + tops[1:])


def model_files(model) -> list[Path]:
    """The model's package sources (or the single module that defines it, as in tests)."""
    module = sys.modules[type(model).__module__]
    root = Path(module.__file__).resolve().parent
    if Path(module.__file__).name != "__init__.py":
        return [Path(module.__file__).resolve()]
    return sorted(root.rglob("*.py"))


def files_sha256(files, root: Path | None = None) -> str:
    """sha256 over each file's name, its path relative to root (default: its grandparent folder) and bytes."""
    h = hashlib.sha256()
    for f in files:
        f = Path(f)
        h.update(f.name.encode() + b"\0" + str(f.relative_to(root or f.parents[1])).encode() + b"\0")
        h.update(f.read_bytes() + b"\0")
    return h.hexdigest()


def code_fingerprint(model) -> dict:
    files = model_files(model)
    engine = engine_code_files()
    return {"model": model.name, "model_code_sha256": files_sha256(files), "model_files": len(files),
            "engine_code_sha256": files_sha256(engine, engine[0].parent.parent),
            "engine_files": [f.relative_to(engine[0].parent.parent).as_posix() for f in engine],
            "versions": dev.versions()}


def _short(h) -> str:
    return f"{h[:12]}..." if isinstance(h, str) else "not recorded"


def differences(before: dict, now: dict) -> list[str]:
    """Human-readable list of what differs between two fingerprints."""
    out = []
    if before.get("model_code_sha256") != now.get("model_code_sha256"):
        out.append(f"the code of model {now.get('model')!r} (its package's sources: sha256 "
                   f"{_short(before.get('model_code_sha256'))} then, {_short(now.get('model_code_sha256'))} now)")
    if before.get("engine_code_sha256") != now.get("engine_code_sha256"):
        out.append(f"the engine's compute code ({engine_code_text(now.get('engine_files') or [])}: sha256 "
                   f"{_short(before.get('engine_code_sha256'))} then, {_short(now.get('engine_code_sha256'))} now)")
    vb, vn = before.get("versions", {}) or {}, now.get("versions", {}) or {}
    for pkg in sorted(set(vb) | set(vn)):
        if vb.get(pkg) != vn.get(pkg):
            out.append(f"{pkg} {vb.get(pkg, '(absent)')} then, {vn.get(pkg, '(absent)')} now")
    return out


def git_commit(start: Path) -> str | None:
    """The commit of the checkout that holds `start` ("+dirty" with uncommitted changes), None outside one."""
    try:
        out = subprocess.run(["git", "-C", str(start), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5)
        if out.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(start), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return out.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None
