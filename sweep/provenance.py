"""What produced the rows of a run: a fingerprint of the model's code and the package versions.

Resuming a run under other code or other packages would mix rows of two computations in one table, so
`sweep run` compares the fingerprint stored in the manifest with the current one before resuming.
"""
from __future__ import annotations

import hashlib
import sys
from pathlib import Path

from . import devices as dev

BASE = Path(__file__).resolve().parent / "model.py"


def model_files(model) -> list[Path]:
    """The model's package sources and the model interface they build on."""
    module = sys.modules[type(model).__module__]
    root = Path(module.__file__).resolve().parent
    if Path(module.__file__).name != "__init__.py":  # a model defined in a single module (tests)
        return [Path(module.__file__).resolve(), BASE]
    return sorted(root.rglob("*.py")) + [BASE]


def code_fingerprint(model) -> dict:
    h = hashlib.sha256()
    files = model_files(model)
    for f in files:
        h.update(f.name.encode() + b"\0" + str(f.relative_to(f.parents[1])).encode() + b"\0")
        h.update(f.read_bytes() + b"\0")
    return {"model": model.name, "model_code_sha256": h.hexdigest(), "model_files": len(files),
            "versions": dev.versions()}


def differences(before: dict, now: dict) -> list[str]:
    """Human-readable list of what differs between two fingerprints."""
    out = []
    if before.get("model_code_sha256") != now.get("model_code_sha256"):
        out.append(f"the code of model {now.get('model')!r} (its package's sources and sweep/model.py: "
                   f"sha256 {str(before.get('model_code_sha256'))[:12]}... then, "
                   f"{str(now.get('model_code_sha256'))[:12]}... now)")
    vb, vn = before.get("versions", {}) or {}, now.get("versions", {}) or {}
    for pkg in sorted(set(vb) | set(vn)):
        if vb.get(pkg) != vn.get(pkg):
            out.append(f"{pkg} {vb.get(pkg, '(absent)')} then, {vn.get(pkg, '(absent)')} now")
    return out
