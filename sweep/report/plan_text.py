"""The text of `sweep plan` (and `sweep run --dry-run`): the plan of sweep/execute/plan.py, one line per
fact and one per bucket."""
from __future__ import annotations

from ..store.growth import folder_line, grow_line


def _mib(n: int) -> str:
    return f"{n / 2**20:,.1f} MiB"


def format_plan(p: dict) -> str:
    d = p["device"]
    done = "already complete, nothing to compute" if p["kept_rows"] == p["rows"] else \
        f"resume: {p['kept_rows']:,} rows already done"
    mode = {"fresh": "a fresh run", "resume": done,
            "grow": "the study changed: " + grow_line(p["kept_rows"], p.get("dropped_rows", 0),
                                                      p["rows"] - p["kept_rows"], p.get("prune", False))}[p["mode"]]
    lines = [f"study     {p['study']} (model {p['model']}) -> {p['out']}: {mode}",
             f"rows      {p['rows']:,} ({p['traced_rows']:,} with traces) in {len(p['buckets'])} bucket{'s' if len(p['buckets']) != 1 else ''}"
             + (f"; overrides: {' '.join(p['overrides'])}" if p["overrides"] else ""),
             f"device    {d['count']}x {d['platform']} ({d['kind']}), memory budget {_mib(p['budget_bytes'])} "
             f"per device per chunk"]
    if p.get("dropped_text"):
        lines.append(f"aside     {p['dropped_text']}")
    if folder_line(p):
        lines.append(f"kept      {folder_line(p)}")
    if p["shared"]:
        lines.append(f"structure {p['shared']}")
    hits = sum(b["compiled_before"] for b in p["buckets"])
    lines.append(f"compile   {hits} of {len(p['buckets'])} bucket programs were compiled before on this machine "
                 f"(the persistent cache should hit)")
    lines.append("bucket  rows      chunk  chunks  memory/chunk  cached  " + ", ".join(p["differing"]))
    for b in p["buckets"]:
        vals = ", ".join(f"{k}={b['static'].get(k)}" for k in p["differing"])
        lines.append(f"{b['index'] + 1:>6}  {b['rows']:>8,}  {b['chunk_size']:>5}  {b['chunks']:>6}  "
                     f"{_mib(b['bytes_per_chunk']):>12}  {'yes' if b['compiled_before'] else 'no':>6}  {vals}")
    for w in p["warnings"]:
        lines.append(f"warning   {w}")
    if not p["warnings"]:
        lines.append("warnings  none")
    return "\n".join(lines)
