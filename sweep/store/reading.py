"""A run read back: the metrics and traces of its done chunks whose parts verify (size, sha256 and the
configurations the plan gave them); the damaged ones left out and named. The rows of the current study (the
manifest's chunks) are the view; the rows the folder keeps for other studies (its kept parts) are read only
when asked for."""
from __future__ import annotations

from pathlib import Path

import pandas as pd
import pyarrow as pa

from ..errors import InputError
from .files import MANIFEST, check_out_arg, check_out_path, only_leftovers
from .manifest import read_manifest, suggest_output
from .parts import Parts, _read_verified, column_units


class RunReader(Parts):
    """The verified rows of a run's folder, by its manifest (`open_run` opens one)."""

    def damaged_chunks(self) -> dict[str, str]:
        """{name: problem} of the done chunks whose recorded parts do not verify (size and sha256)."""
        bad = {}
        for name, entry in self.manifest.get("chunks", {}).items():
            if entry.get("state") == "done":
                problem = self.part_problem(name, entry)
                if problem:
                    bad[name] = problem
        return bad

    def kept_rows(self) -> int:
        """How many rows the folder keeps outside the current study's view (other studies' values or
        precision; README "Results you can trust")."""
        return sum(e.get("rows", 0) for e in (self.manifest.get("kept") or {}).values())

    def kept_line(self) -> str:
        """One line on the kept rows ('' for none), as `sweep show` and the report say it."""
        n = self.kept_rows()
        if not n:
            return ""
        return (f"{n:,} more rows of other studies (other values or precision) are kept in this folder, out of "
                f"this study's view: a study that names them shows them again without computing them; "
                f"sweep.load(out, kept=True) reads them, `sweep run ... --prune` deletes them")

    def _load(self, kind: str, kept: bool = False) -> tuple[pd.DataFrame, dict[str, str]]:
        frames, damaged = [], {}
        section = (self.manifest.get("kept") or {}) if kept else self.manifest.get("chunks", {})
        default = self.manifest.get("precision") or "float32"
        for name, entry in sorted(section.items()):
            rec = (entry.get("parts") or {}).get(kind) if entry.get("state") == "done" else None
            if rec is None:
                continue
            table, problem = _read_verified(self.part(kind, name, kept), rec)
            if problem is None:
                problem = self._rows_problem(name, kind, table, kept)
            if problem:
                damaged[name] = f"{kind} part {problem}"
                continue
            if kept:
                table = table.append_column("precision", pa.array([entry.get("precision") or default]
                                                                  * table.num_rows, pa.string()))
            frames.append(table)
        if not frames:
            return (self.empty_metrics() if kind == "metrics" else pd.DataFrame()), damaged
        df = pa.concat_tables(frames, promote_options="default").to_pandas()
        if kept:
            keys = ["config_id", "precision"] + (["step"] if "step" in df else [])
            return df.sort_values(keys).reset_index(drop=True), damaged
        keys = [c for c in ("row", "step") if c in df]
        if kind == "metrics" and df["row"].is_monotonic_increasing:
            return df, damaged
        return df.sort_values(keys).reset_index(drop=True), damaged

    def _rows_problem(self, name: str, kind: str, table: pa.Table, kept: bool = False) -> str | None:
        """A verified part's rows against the plan's chunk_ids: the metrics part's ids must be the chunk's,
        a traces part's ids among them."""
        ids = table.column("config_id").to_pylist() if "config_id" in table.column_names else []
        if kind == "metrics":
            problem = self.ids_problem(name, ids)
        else:
            try:
                chunk_ids = self.part_ids(name, kept)
            except (pa.ArrowException, OSError, KeyError):
                return "of a chunk whose metrics part is unreadable"
            problem = self.ids_problem(name, chunk_ids)
            if problem is None and not set(ids) <= set(chunk_ids):
                problem = "holds other configurations than this chunk's (foreign rows)"
        return problem and problem.removeprefix("metrics part ")

    def empty_metrics(self) -> pd.DataFrame:
        """The metrics table of a run with no finished chunk: no rows, the declared columns."""
        cols = self.manifest.get("columns", {})
        names = ["config_id", "row"] + [c["name"] for c in cols.get("params", [])] + \
            [c["name"] for c in cols.get("metrics", [])] + ["status"]
        return pd.DataFrame({n: pd.Series(dtype="int64" if n == "row" else object) for n in dict.fromkeys(names)})

    def load_metrics(self, damaged: dict | None = None) -> pd.DataFrame:
        df, bad = self._load("metrics")
        if damaged is not None:
            damaged.update(bad)
        df.attrs["units"] = {c: u for c, u in column_units(self.manifest).items() if c in df}
        return df

    def load_kept(self, damaged: dict | None = None) -> pd.DataFrame:
        """The rows the folder keeps outside the current study's view, with their precision."""
        df, bad = self._load("metrics", kept=True)
        if damaged is not None:
            damaged.update(bad)
        if "precision" not in df:
            df["precision"] = pd.Series(dtype=object)
        return df

    def load_traces(self, damaged: dict | None = None, kept: bool = False) -> pd.DataFrame | None:
        df, bad = self._load("traces", kept=kept)
        if damaged is not None:
            damaged.update(bad)
        df.attrs["units"] = {c: u for c, u in column_units(self.manifest).items() if c in df}
        return df if len(df) else None


def open_run(out) -> RunReader:
    """A finished or partial run to read, its manifest checked; a clear error for anything else."""
    if out is None:
        raise InputError("out = None: give the output directory of a run (str or os.PathLike)")
    check_out_arg(out)
    out = check_out_path(Path(out))
    if not out.is_dir():
        raise InputError(f"{str(out)!r} does not exist{suggest_output(out)}" if not out.exists()
                         else f"{str(out)!r} is a file, not a sweep output directory")
    if only_leftovers(out) and not (out / MANIFEST).exists():
        raise InputError(f"{str(out)!r} holds no manifest.json: not a sweep output directory (or a run that "
                         f"stopped before its first write)")
    reader = RunReader(out)
    reader.manifest = read_manifest(out)
    return reader
