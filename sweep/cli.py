"""`sweep run | show | info | tune` (tune: see sweep/tune.py)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .errors import USER_ERRORS, describe


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="sweep", description="GPU-batched parameter sweeps in JAX")
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run a study file")
    r.add_argument("study", help="studies/<name>.toml")
    r.add_argument("--out", help="output directory (default results/<study name>)")
    r.add_argument("--resume", action="store_true", help="resume a killed run (the default when the "
                   "output directory holds a run of the same study)")
    r.add_argument("--force", action="store_true", help="discard results in --out from another study version")
    r.add_argument("--chunk", type=int, help="configurations per chunk (default: from device memory)")
    r.add_argument("--device", choices=["cpu", "gpu"], help="platform (default: JAX's default)")
    r.add_argument("--max-rows", type=int, default=None, help="confirm a sweep larger than 1,000,000 rows")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--no-figures", action="store_true", help="skip the study's figures")
    r.add_argument("--backend", choices=["local", "ray"], default="local", help="where chunks run")
    r.add_argument("--address", help="Ray cluster address (with --backend ray)")
    s = sub.add_parser("show", help="summary of a finished or partial run")
    s.add_argument("out", help="results/<name>")
    sub.add_parser("info", help="devices, versions, compile cache location")
    t = sub.add_parser("tune", help="tune parameters by gradient search (optax)")
    t.add_argument("study", help="studies/<name>.toml with a [tune] table")
    t.add_argument("--out", help="output directory (default results/<study name>)")
    t.add_argument("--device", choices=["cpu", "gpu"])
    t.add_argument("--no-progress", action="store_true")
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.cmd == "run":
            if args.backend == "ray":
                from .ray_backend import run_ray

                run_ray(args.study, args.out, address=args.address, force=args.force, chunk=args.chunk,
                        max_rows=args.max_rows, progress=not args.no_progress, figures=not args.no_figures)
            else:
                from .api import run

                run(args.study, args.out, resume=True if args.resume else None, force=args.force,
                    chunk=args.chunk, device=args.device, max_rows=args.max_rows,
                    progress=not args.no_progress, figures=not args.no_figures)
        elif args.cmd == "show":
            print(show(Path(args.out)))
        elif args.cmd == "info":
            print(info())
        elif args.cmd == "tune":
            from .tune import tune

            tune(args.study, args.out, device=args.device, progress=not args.no_progress)
    except USER_ERRORS as e:
        print(describe(e), file=sys.stderr)
        return 2
    return 0


def show(out: Path) -> str:
    from .errors import InputError
    from .store import MANIFEST, Store

    mpath = out / MANIFEST
    if not mpath.is_file():
        raise InputError(f"{str(out)!r} holds no {MANIFEST}: not a sweep output directory")
    m = json.loads(mpath.read_text())
    df = Store(out).load_metrics()
    chunks = m.get("chunks", {})
    done = sum(1 for c in chunks.values() if c.get("state") == "done")
    lines = [f"study     {m['study']['name']}  ({m['study']['path']}, sha256 {m['study']['sha256'][:12]})",
             f"model     {m['model']}   rows {len(df):,} of {m['n_rows']:,}   chunks {done}/{len(chunks)}",
             f"device    {m['device']['count']}x {m['device']['platform']} ({m['device']['kind']})   "
             f"x64 {m['jax_flags']['x64']}",
             f"started   {m['started_at']}   finished {m.get('finished_at') or '(not finished)'}"]
    if m.get("timing"):
        t = m["timing"]
        lines.append(f"timing    wall {t['wall_s']:.1f} s, compile {t['compile_s']:.1f} s, run {t['run_s']:.1f} s")
    lines.append("versions  " + ", ".join(f"{k} {v}" for k, v in m["versions"].items()))
    if len(df):
        lines.append("status    " + ", ".join(f"{k}: {v}" for k, v in df["status"].value_counts().items()))
        names = [c["name"] for c in m.get("columns", {}).get("metrics", [])]
        metric_cols = [c for c in names if c in df and df[c].dtype.kind == "f"]
        desc = df[metric_cols].describe().T[["mean", "min", "max"]] if metric_cols else None
        if desc is not None:
            lines.append(desc.to_string())
    return "\n".join(lines)


def info() -> str:
    import jax

    from . import devices as dev

    import models

    devs = jax.devices()
    lines = ["devices   " + ", ".join(f"{d.platform}:{d.id} ({getattr(d, 'device_kind', '')})" for d in devs),
             "versions  " + ", ".join(f"{k} {v}" for k, v in dev.versions().items()),
             f"cache     {dev.cache_dir()}  (set SWEEP_CACHE_DIR to move it)",
             f"models    {', '.join(models.available())}"]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
