"""A chunk's parquet parts: encoded, written atomically, recorded (file, rows, bytes, sha256) and verified
against the manifest and the chunk's configurations."""
from __future__ import annotations

import hashlib
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from .files import NotOwnFile, atomic_write_bytes, open_plain

PART_RE = re.compile(r"part-[bk]\d{3}-c\d{5}\.parquet")  # b: bucket chunks, k: rows carried over
IDS_DIGITS = 32  # hex digits of a chunk's config_id digest in the manifest's chunk_ids
# every part the engine writes says so in its parquet metadata ("metrics/b000-c00000"): a file named like a part
# without it (a user's file) is not the engine's to delete or overwrite
PART_KEY = b"sweep.part"
MAX_PART_BYTES = 1 << 34  # what a reader takes of a part no manifest records the size of


def table_hash(config_ids) -> str:
    # to a list first: iterating an arrow-backed string column element by element is ~8x slower
    return hashlib.sha256("\n".join(pd.Series(config_ids).tolist()).encode()).hexdigest()

def is_part(name: str) -> bool:
    return PART_RE.fullmatch(name) is not None

def ids_digest(config_ids) -> str:
    """What the manifest records of a chunk's rows: a digest of its config_ids in order."""
    return table_hash(config_ids)[:IDS_DIGITS]

def part_mark(path: Path) -> str | None:
    """What a part at path says of itself ("metrics/b000-c00000"); None for a file that is no part."""
    return f"{path.parent.name}/{path.name[5:-8]}" if is_part(path.name) else None

def parquet_bytes(df: pd.DataFrame, mark: str | None = None) -> bytes:
    """Dictionary encoding only for the text columns (status labels, tags repeat; an attempt on float columns
    of distinct values costs half the write time and saves nothing). mark: the part's PART_KEY metadata."""
    table = pa.Table.from_pandas(df, preserve_index=False)
    if mark is not None:
        table = table.replace_schema_metadata({**(table.schema.metadata or {}), PART_KEY: mark.encode()})
    text = [f.name for f in table.schema if pa.types.is_string(f.type) or pa.types.is_large_string(f.type)]
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf, use_dictionary=text)
    return buf.getvalue().to_pybytes()

def atomic_write_parquet(path: Path, df: pd.DataFrame) -> dict:
    """Write one parquet file atomically; return what the manifest records of it."""
    data = parquet_bytes(df, part_mark(path))
    atomic_write_bytes(path, data)
    return {"file": path.name, "rows": len(df), "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}

@dataclass
class PartCheck:
    """Outcome of verifying one chunk on disk: its parts if done, else why not (None: nothing there)."""

    done: bool
    parts: dict | None = None
    problem: str | None = None

def _read_verified(path: Path, entry: dict | None) -> tuple[pa.Table | None, str | None]:
    """(table, None) if the file at path matches entry (size, sha256), else (None, what is wrong)."""
    try:
        with open_plain(path, MAX_PART_BYTES, entry.get("bytes") if entry is not None else None) as f:
            data = f.read()
    except FileNotFoundError:
        return None, "missing"
    except NotOwnFile as e:
        return None, ALTERED if e.size_differs else f"refused: it is {e.strerror}"
    except OSError as e:
        return None, f"unreadable ({e.strerror})"
    if entry is not None:
        if len(data) != entry.get("bytes") or hashlib.sha256(data).hexdigest() != entry.get("sha256"):
            return None, "altered or truncated (its size or sha256 differs from the manifest's)"
    try:
        return pq.read_table(pa.BufferReader(data)), None
    except (pa.ArrowException, OSError, ValueError) as e:
        return None, f"unreadable as parquet ({e.__class__.__name__})"

ALTERED = "altered or truncated (its size or sha256 differs from the manifest's)"

def _hash_problem(path: Path, entry: dict) -> str | None:
    """None if the file at path is a plain file of the entry's size and sha256, else what is wrong (a link, a
    FIFO or a device is refused before it is read)."""
    h = hashlib.sha256()
    try:
        with open_plain(path, MAX_PART_BYTES, entry.get("bytes")) as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
            size = f.tell()
    except FileNotFoundError:
        return "missing"
    except NotOwnFile as e:
        return ALTERED if e.size_differs else f"refused: it is {e.strerror}"
    except OSError as e:
        return f"unreadable ({e.strerror})"
    if size != entry.get("bytes") or h.hexdigest() != entry.get("sha256"):
        return ALTERED
    return None

def written_by_engine(path: Path) -> bool:
    """Is the plain file at path, by its content, a part the engine wrote (recorded in a manifest or not yet):
    a parquet file with the PART_KEY metadata of a part of its folder's kind? (A part copied under another
    chunk's name is one: its rows are then checked against the chunk's.) Reads the footer only; a link, FIFO or
    device is none."""
    try:
        with open_plain(path, MAX_PART_BYTES) as f:
            meta = pq.read_schema(f).metadata or {}
    except (OSError, pa.ArrowException, ValueError):
        return False
    return meta.get(PART_KEY, b"").decode(errors="replace").partition("/")[0] == path.parent.name

def _info(path: Path, table: pa.Table) -> dict:
    with open_plain(path, MAX_PART_BYTES) as f:
        data = f.read()
    return {"file": path.name, "rows": table.num_rows, "bytes": len(data),
            "sha256": hashlib.sha256(data).hexdigest()}


class Parts:
    """The part files of a run's folder: where each chunk's parts are, writing them, verifying them."""

    def __init__(self, out: Path):
        self.out = Path(out)
        self.metrics_dir = self.out / "metrics"
        self.traces_dir = self.out / "traces"
        self.figures_dir = self.out / "figures"
        self.manifest: dict = {}
        self.earlier_parts: dict[str, dict] = {}  # "metrics/part-....parquet" -> its record in the manifest before

    def part(self, kind: str, name: str) -> Path:
        return (self.metrics_dir if kind == "metrics" else self.traces_dir) / f"part-{name}.parquet"

    def write_parts(self, name: str, metrics: pd.DataFrame, traces: pd.DataFrame | None) -> dict:
        """Traces first, metrics last; returns the parts' manifest entries."""
        parts = {"metrics": None, "traces": None}
        if traces is not None and len(traces):
            parts["traces"] = atomic_write_parquet(self.part("traces", name), traces)
        parts["metrics"] = atomic_write_parquet(self.part("metrics", name), metrics)
        return parts

    def verify_chunk(self, name: str, entry: dict | None, config_ids: list[str],
                     trace_ids: list[str]) -> PartCheck:
        """Is chunk `name` done on disk? config_ids: its rows' ids in order; trace_ids: those with traces."""
        recorded = (entry or {}).get("parts") if (entry or {}).get("state") == "done" else None
        mpath, tpath = self.part("metrics", name), self.part("traces", name)
        if recorded is None and not mpath.exists():
            return PartCheck(False)  # at most a traces part of a write a kill interrupted: recomputed
        m_entry = (recorded or {}).get("metrics")
        table, problem = _read_verified(mpath, m_entry if recorded else None)
        if problem:
            return PartCheck(False, problem=f"metrics part {problem}")
        if "config_id" not in table.column_names or table.column("config_id").to_pylist() != list(config_ids):
            return PartCheck(False, problem="metrics part holds other configurations than this chunk's "
                                            "(foreign rows)")
        parts = {"metrics": m_entry or _info(mpath, table), "traces": None}
        t_entry = (recorded or {}).get("traces")
        if (recorded is not None and t_entry is None) or (recorded is None and not trace_ids
                                                          and not tpath.exists()):
            return PartCheck(True, parts)
        ttable, problem = _read_verified(tpath, t_entry)
        if problem:
            return PartCheck(False, problem=f"traces part {problem}")
        have = set(ttable.column("config_id").to_pylist()) if "config_id" in ttable.column_names else None
        if have != set(trace_ids):
            return PartCheck(False, problem="traces part holds other configurations than this chunk's "
                                            "(foreign rows)")
        parts["traces"] = t_entry or _info(tpath, ttable)
        return PartCheck(True, parts)

    def stray_parts(self, names: set[str]) -> list[Path]:
        """Part files in the engine's folders that belong to no chunk of the current plan and that the engine
        wrote (they verify against the earlier manifest's record, or carry the engine's part metadata): the
        ones to delete. Any other file named like a part is left where it is, and the run says so."""
        out = []
        for d in (self.metrics_dir, self.traces_dir):
            if d.is_dir() and not d.is_symlink():
                for f in sorted(d.iterdir()):
                    if not is_part(f.name) or f.name[5:-8] in names:
                        continue
                    rec = self.earlier_parts.get(f"{d.name}/{f.name}")
                    if (rec is not None and _hash_problem(f, rec) is None) or written_by_engine(f):
                        out.append(f)
                    else:
                        print(f"sweep: left {d.name}/{f.name}: named like a part of no chunk of this plan, but not "
                              f"a file the engine wrote (or altered since), so it is not the engine's to delete",
                              file=sys.stderr)
        return out

    def foreign_parts(self, earlier: dict | None) -> list[str]:
        """The files named like parts in the engine's folders that it did not write: neither recorded in the
        earlier manifest (earlier) nor carrying the engine's part metadata (a link, FIFO or device neither)."""
        recorded = set(recorded_parts(earlier))
        out = []
        for d in (self.metrics_dir, self.traces_dir):
            if d.is_dir() and not d.is_symlink():
                out += [f"{d.name}/{f.name}" for f in sorted(d.iterdir()) if is_part(f.name)
                        and (f"{d.name}/{f.name}" not in recorded or not f.is_file() or f.is_symlink())
                        and not written_by_engine(f)]
        return out

    def part_problem(self, name: str, entry: dict) -> str | None:
        """What is wrong with the recorded parts of a done chunk (None: they verify by size and sha256, and
        its rows are the configurations the plan gave this chunk)."""
        for kind, rec in (entry.get("parts") or {}).items():
            if rec is not None:
                problem = _hash_problem(self.part(kind, name), rec)
                if problem:
                    return f"{kind} part {problem}"
        if (entry.get("parts") or {}).get("metrics"):
            try:
                return self.ids_problem(name, self.part_ids(name))
            except (pa.ArrowException, OSError, KeyError) as e:
                return f"metrics part unreadable as parquet ({e.__class__.__name__})"
        return None

    def ids_problem(self, name: str, config_ids) -> str | None:
        """None if config_ids are the rows the manifest's plan gave chunk `name` (`chunk_ids`: a digest per
        chunk, written with the plan), else what is wrong: a part copied in from another run, even with its
        manifest entry, holds other configurations."""
        expected = self.manifest.get("chunk_ids")
        if expected is None:  # a manifest of an engine that did not record them: the sha256 checks only
            return None
        if name not in expected:
            return "metrics part belongs to no chunk of this run's plan (foreign rows)"
        if ids_digest(config_ids) != expected[name]:
            return "metrics part holds other configurations than this chunk's (foreign rows)"
        return None

    def part_ids(self, name: str) -> list[str]:
        with open_plain(self.part("metrics", name), MAX_PART_BYTES) as f:
            return pq.read_table(f, columns=["config_id"]).column(0).to_pylist()


def recorded_parts(manifest: dict | None) -> dict[str, dict]:
    """"metrics/part-....parquet" -> its record, for every part a manifest lists."""
    out = {}
    for name, c in ((manifest or {}).get("chunks") or {}).items():
        for kind, rec in ((c.get("parts") or {}) if isinstance(c, dict) else {}).items():
            if isinstance(rec, dict) and kind in ("metrics", "traces"):
                out[f"{kind}/part-{name}.parquet"] = rec
    return out
