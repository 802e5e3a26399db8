"""The shape of a manifest this engine writes, checked on every read (`run`, `show`, `load`, `report`).

A manifest whose entries have other types (a hand edit, a file of another program, a damaged copy) is
refused with the path of the first wrong entry, so no reader ever meets a value of an unexpected type.
Keys the engine does not read are not checked; keys it reads are, with their types.

A spec is a type (or a tuple of types; None allows null), a `Rec` of named specs, a `ListOf` or `MapOf`.
"""
from __future__ import annotations

from dataclasses import dataclass

INT = (int,)
NUM = (int, float)


@dataclass(frozen=True)
class Rec:
    required: dict
    optional: dict


@dataclass(frozen=True)
class ListOf:
    item: object


@dataclass(frozen=True)
class MapOf:
    value: object


PART = Rec({"file": str, "rows": INT, "bytes": INT, "sha256": str}, {})
CHUNK = Rec({"state": str}, {"rows": INT, "bucket": (int, None), "parts": Rec({}, {"metrics": (PART, None),
                                                                                  "traces": (PART, None)}),
                              "carried": bool, "kept": bool, "precision": str, "from_version": INT,
                              "compile_s": NUM, "run_s": NUM, "not_ok": INT, "run": INT})
STUDY = Rec({}, {"name": (str, None), "sha256": (str, None), "path": (str, None), "text": (str, None),
                 "overrides": ListOf(str), "effective": dict})
COLUMN = Rec({"name": str}, {"unit": (str, None), "doc": (str, None)})
FINGERPRINT = Rec({}, {"model": (str, None), "model_code_sha256": (str, None), "engine_code_sha256": (str, None),
                       "versions": MapOf((str, None))})
MANIFEST_SPEC = Rec(
    {"study": STUDY, "chunks": MapOf(CHUNK), "buckets": ListOf(Rec({}, {"index": INT, "static": dict, "rows": INT,
                                                                       "chunk_size": INT, "chunks": INT})),
     "n_rows": INT, "table_hash": str, "versions": MapOf((str, None)), "fingerprint": FINGERPRINT},
    {"model": str, "study_versions": ListOf((STUDY, None)), "chunk_sizes": MapOf(INT), "chunk_shapes": MapOf(INT), "chunk_ids": MapOf(str),
     "figures": ListOf(str), "report": (str, None), "steps": MapOf(str), "runs": ListOf(dict),
     "carried": Rec({}, {"rows": INT, "dropped": INT, "chunks": ListOf(str), "kept": INT, "pruned": INT}),
     "kept": MapOf(CHUNK), "folder_id": str, "precision": str,
     "timing": Rec({}, {"rows_new": INT, "rows_resumed": INT, "compile_s": NUM, "run_s": NUM, "wall_s": NUM}),
     "columns": Rec({}, {"params": ListOf(COLUMN), "metrics": ListOf(COLUMN), "traces": ListOf(COLUMN),
                         "time_trace": (str, None), "status": dict}),
     "device": dict, "jax_flags": dict, "git_commit": (str, None), "started_at": (str, None),
     "resumed_at": (str, None), "finished_at": (str, None)})

CHUNK_STATES = ("done", "pending")

# kind "tune" (sweep/tune/output.py); numbers that may be non-finite (the result, the timing) are written as
# "inf", "-inf", "nan" strings, so their tables are checked as tables and read back by tune/output.py
TUNE_FILE = Rec({"file": str, "sha256": str}, {"rows": INT, "bytes": INT})
TUNE_PARAM = Rec({"name": str}, {"param": str, "index": (int, None), "unit": (str, None), "init": NUM, "low": NUM,
                                  "high": NUM, "log": bool})
TUNE_MANIFEST_SPEC = Rec(
    {"format": INT, "kind": str, "study": STUDY, "state": str, "files": MapOf(TUNE_FILE),
     "tune": Rec({"objective": str, "channels": ListOf(str), "params": ListOf(TUNE_PARAM)},
                 {"time": (str, None), "optimizer": str, "learning_rate": NUM, "steps": INT, "restarts": INT,
                  "seed": INT, "gradient": str, "target": (dict, str, None), "units": MapOf((str, None))})},
    {"model": str, "steps_done": INT, "started_at": (str, None), "finished_at": (str, None),
     "figures": ListOf(str), "result": (dict, None), "timing": dict, "xla_messages": ListOf(str),
     "versions": MapOf((str, None)), "fingerprint": FINGERPRINT, "git_commit": (str, None), "device": dict,
     "jax_flags": dict})
TUNE_STATES = ("running", "finished", "stopped")
TUNE_FORMAT = 1


def _type_name(value) -> str:
    return {dict: "table", list: "list", str: "string", bool: "boolean", type(None): "null"}.get(
        type(value), type(value).__name__)


def _expected(spec) -> str:
    if isinstance(spec, Rec) or spec is dict:
        return "a table"
    if isinstance(spec, MapOf):
        return "a table"
    if isinstance(spec, ListOf):
        return "a list"
    if isinstance(spec, tuple):
        return " or ".join(dict.fromkeys(_expected(s) for s in spec))
    if spec is None:
        return "null"
    return {str: "a string", int: "an integer", float: "a number", bool: "a boolean"}.get(spec, spec.__name__)


def _fits(value, spec) -> bool:
    if isinstance(spec, tuple):
        return any(_fits(value, s) for s in spec)
    if spec is None:
        return value is None
    if isinstance(spec, (Rec, MapOf)):
        return isinstance(value, dict)
    if isinstance(spec, ListOf):
        return isinstance(value, list)
    if spec in (int, float) and isinstance(value, bool):
        return False
    return isinstance(value, spec)


def problem(value, spec, where: str = "") -> str | None:
    """None if value has the shape spec describes, else 'ENTRY is a X, expected Y' for the first wrong entry."""
    stack = [(value, spec, where)]
    while stack:
        v, s, w = stack.pop()
        if not _fits(v, s):
            return f"{w or 'the manifest'} is {_type_name(v)}, expected {_expected(s)}"
        if isinstance(s, tuple):
            s = next(x for x in s if _fits(v, x))
        if isinstance(s, Rec):
            for key, sub in s.required.items():
                if key not in v:
                    return f"{w + '.' if w else ''}{key} is missing"
            for key, sub in {**s.required, **s.optional}.items():
                if key in v:
                    stack.append((v[key], sub, f"{w + '.' if w else ''}{key}"))
        elif isinstance(s, MapOf):
            stack += [(x, s.value, f"{w}.{str(k)[:40]}") for k, x in v.items()]
        elif isinstance(s, ListOf):
            stack += [(x, s.item, f"{w}[{i}]") for i, x in enumerate(v)]
    return None


def manifest_problem(m: dict) -> str | None:
    """What is wrong with the shape of manifest m (None: a manifest this engine can read)."""
    found = problem(m, MANIFEST_SPEC)
    if found:
        return found
    for name, c in m["chunks"].items():
        if c["state"] not in CHUNK_STATES:
            return f"chunks.{str(name)[:40]}.state is {c['state'][:20]!r}, expected one of {list(CHUNK_STATES)}"
        if c["state"] == "done" and not (isinstance(c.get("parts"), dict) and c["parts"].get("metrics")):
            return f"chunks.{str(name)[:40]} is done but has no parts record"
    for name, c in m.get("kept", {}).items():
        if c["state"] != "done" or not (isinstance(c.get("parts"), dict) and c["parts"].get("metrics")):
            return f"kept.{str(name)[:40]} is not a done part with a parts record"
    for key, size in m.get("chunk_sizes", {}).items():
        if not key.isdigit() or size < 1:
            return f"chunk_sizes.{key[:20]} = {size!r}, expected a bucket number and a positive chunk size"
    if m["n_rows"] < 0:
        return f"n_rows = {m['n_rows']}, expected a count >= 0"
    return None


def tune_manifest_problem(m: dict) -> str | None:
    """What is wrong with the shape of a tune's manifest m (None: one this engine can read)."""
    found = problem(m, TUNE_MANIFEST_SPEC)
    if found:
        return found
    if m["state"] not in TUNE_STATES:
        return f"state is {m['state'][:20]!r}, expected one of {list(TUNE_STATES)}"
    if m.get("steps_done", 0) < 0:
        return f"steps_done = {m['steps_done']}, expected a count >= 0"
    return None
