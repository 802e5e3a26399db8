"""A chunk's parquet parts: encoded, written atomically, recorded (file, rows, bytes, sha256) and verified
against the manifest and the chunk's configurations."""
from __future__ import annotations

import hashlib
import json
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
# every part the engine writes says so in its parquet metadata (its identity: folder, part, study version): a file named like a part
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

def column_units(manifest: dict) -> dict[str, str]:
    """{column: unit} of the parameters, metrics and traces a manifest declares ("-": dimensionless)."""
    cols = manifest.get("columns") if isinstance(manifest, dict) else None
    return {c["name"]: str(c.get("unit") or "") for role in ("params", "metrics", "traces")
            for c in ((cols or {}).get(role) or []) if isinstance(c, dict) and isinstance(c.get("name"), str)}


def parquet_bytes(df: pd.DataFrame, units: dict[str, str] | None = None, identity: dict | None = None) -> bytes:
    """Dictionary encoding only for the text columns (status labels, tags repeat; an attempt on float columns
    of distinct values costs half the write time and saves nothing). units: {column: unit}, stored as each
    field's metadata `unit` (pyarrow: `pq.read_schema(path).field(name).metadata[b"unit"]`); identity:
    recorded in the file's metadata (which folder and part it was written as)."""
    table = pa.Table.from_pandas(df, preserve_index=False)
    if units:
        table = table.cast(pa.schema([f.with_metadata({"unit": units[f.name]}) if units.get(f.name) else f
                                      for f in table.schema], metadata=table.schema.metadata))
    if identity is not None:
        table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                               PART_KEY: json.dumps(identity, sort_keys=True).encode()})
    text = [f.name for f in table.schema if pa.types.is_string(f.type) or pa.types.is_large_string(f.type)]
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf, use_dictionary=text)
    return buf.getvalue().to_pybytes()

def atomic_write_parquet(path: Path, df: pd.DataFrame, units: dict[str, str] | None = None,
                         identity: dict | None = None) -> dict:
    """Write one parquet file atomically; return what the manifest records of it."""
    data = parquet_bytes(df, units, identity)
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
    a parquet file with the PART_KEY metadata (its identity: folder, part, study version)? (A part copied under
    another chunk's name is one: its rows are then checked against the chunk's.) Reads the footer only; a link,
    FIFO or device is none."""
    try:
        with open_plain(path, MAX_PART_BYTES) as f:
            meta = pq.read_schema(f).metadata or {}
        found = json.loads(meta.get(PART_KEY, b"null"))
    except (OSError, pa.ArrowException, ValueError):
        return False
    return isinstance(found, dict) and isinstance(found.get("part"), str)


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
        self.kept_dir = self.out / "kept"  # the rows kept for other studies: kept/{metrics,traces}-<name>.parquet
        self.manifest: dict = {}
        self.earlier_parts: dict[str, dict] = {}  # "metrics/part-....parquet" -> its record in the manifest before

    def part(self, kind: str, name: str, kept: bool = False) -> Path:
        """A part's path: metrics/ and traces/ hold the current study's rows (the view, a parquet dataset each),
        kept/ the rows the folder keeps for other studies."""
        if kept:
            return self.kept_dir / f"{kind}-{name}.parquet"
        return (self.metrics_dir if kind == "metrics" else self.traces_dir) / f"part-{name}.parquet"

    def write_parts(self, name: str, metrics: pd.DataFrame, traces: pd.DataFrame | None,
                    kept: bool = False) -> dict:
        """Traces first, metrics last; returns the parts' manifest entries."""
        parts = {"metrics": None, "traces": None}
        units = column_units(self.manifest)
        identity = self.identity(name)
        if kept:
            self.make_kept_dir()
        if traces is not None and len(traces):
            parts["traces"] = atomic_write_parquet(self.part("traces", name, kept), traces, units, identity)
        parts["metrics"] = atomic_write_parquet(self.part("metrics", name, kept), metrics, units, identity)
        return parts

    def make_kept_dir(self) -> None:
        from .files import refuse_links, write_failed

        refuse_links(self.out)
        try:
            self.kept_dir.mkdir(exist_ok=True)
        except OSError as e:
            raise write_failed(self.kept_dir, e) from None

    def identity(self, name: str) -> dict:
        """What a part records of where it belongs: this folder's id (a new one for every fresh start and
        --force), the part's name and the study version (its sha256: values, precision). A part file the
        manifest does not list yet (renamed into place just before a kill) is adopted only with this
        identity: a part copied in from another computation, or left by another study version of this
        folder at a name of this plan, has another."""
        return {"folder": self.manifest.get("folder_id"), "part": name,
                "study": (self.manifest.get("study") or {}).get("sha256")}

    def identity_problem(self, name: str, table: pa.Table) -> str | None:
        meta = (table.schema.metadata or {}).get(PART_KEY)
        try:
            found = json.loads(meta) if meta else None
        except ValueError:
            found = None
        if self.manifest.get("folder_id") is None or found != self.identity(name):
            return "is not recorded in the manifest and was not written as this folder's part (copied in)"
        return None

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
        if recorded is None and self.identity_problem(name, table):
            return PartCheck(False, problem=f"metrics part {self.identity_problem(name, table)}")
        parts = {"metrics": m_entry or _info(mpath, table), "traces": None}
        t_entry = (recorded or {}).get("traces")
        if (recorded is not None and t_entry is None) or (recorded is None and not trace_ids
                                                          and not tpath.exists()):
            return PartCheck(True, parts)
        ttable, problem = _read_verified(tpath, t_entry)
        if problem is None and t_entry is None:
            problem = self.identity_problem(name, ttable)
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

    def part_ids(self, name: str, kept: bool = False) -> list[str]:
        with open_plain(self.part("metrics", name, kept), MAX_PART_BYTES) as f:
            return pq.read_table(f, columns=["config_id"]).column(0).to_pylist()


def recorded_parts(manifest: dict | None) -> dict[str, dict]:
    """"metrics/part-....parquet" -> its record, for every part a manifest lists."""
    out = {}
    for name, c in ((manifest or {}).get("chunks") or {}).items():
        for kind, rec in ((c.get("parts") or {}) if isinstance(c, dict) else {}).items():
            if isinstance(rec, dict) and kind in ("metrics", "traces"):
                out[f"{kind}/part-{name}.parquet"] = rec
    return out
