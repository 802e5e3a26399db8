"""What produced the rows of a run: a fingerprint of the code that computes a row's values, and the package
versions.

Two hashes, each over the files' paths and bytes:
- the model's code: every `.py` of the model's package (or the single module that defines it);
- the engine's compute path (ENGINE_FILES): the model interface (`sweep/model.py`), the batched program
  (`sweep/batch.py`: vmap, padding, sharding), the runner that turns its outputs into rows and statuses
  (`sweep/runner.py`), the planner that groups rows into compiled programs and chunks (`sweep/plan.py`) and
  the device set-up that fixes precision and XLA flags (`sweep/devices.py`).
Files that only store, verify, summarise or draw rows (store, resume, report, figures, CLI) are not in it:
they cannot change a value in a row. Resuming a run under another fingerprint or other packages would mix
rows of two computations in one table, so `sweep run` compares the manifest's fingerprint with the current
one before resuming.
"""
from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

from ..compute import devices as dev

HERE = Path(__file__).resolve().parents[1]
ENGINE_FILES = tuple(HERE / f for f in ("model.py", "compute/batch.py", "compute/runner.py", "compute/plan.py",
                                        "compute/devices.py"))


def model_files(model) -> list[Path]:
    """The model's package sources (or the single module that defines it, as in tests)."""
    module = sys.modules[type(model).__module__]
    root = Path(module.__file__).resolve().parent
    if Path(module.__file__).name != "__init__.py":
        return [Path(module.__file__).resolve()]
    return sorted(root.rglob("*.py"))


def files_sha256(files) -> str:
    h = hashlib.sha256()
    for f in files:
        f = Path(f)
        h.update(f.name.encode() + b"\0" + str(f.relative_to(f.parents[1])).encode() + b"\0")
        h.update(f.read_bytes() + b"\0")
    return h.hexdigest()


def code_fingerprint(model) -> dict:
    files = model_files(model)
    return {"model": model.name, "model_code_sha256": files_sha256(files), "model_files": len(files),
            "engine_code_sha256": files_sha256(ENGINE_FILES),
            "engine_files": [f"sweep/{f.name}" for f in ENGINE_FILES], "versions": dev.versions()}


def _short(h) -> str:
    return f"{h[:12]}..." if isinstance(h, str) else "not recorded"


def differences(before: dict, now: dict) -> list[str]:
    """Human-readable list of what differs between two fingerprints."""
    out = []
    if before.get("model_code_sha256") != now.get("model_code_sha256"):
        out.append(f"the code of model {now.get('model')!r} (its package's sources: sha256 "
                   f"{_short(before.get('model_code_sha256'))} then, {_short(now.get('model_code_sha256'))} now)")
    if before.get("engine_code_sha256") != now.get("engine_code_sha256"):
        out.append(f"the engine's compute code ({', '.join(now.get('engine_files') or [])}: sha256 "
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
