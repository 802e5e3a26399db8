"""`sweep tune`: check everything, run the gradient search, write history.parquet, best.json and figures."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from .. import devices as dev
from ..errors import InputError, RunError
from ..space import expand
from ..store import Store, atomic_write_bytes, atomic_write_parquet, check_out_path, now, only_leftovers
from ..study import Study, load_study
from .figure import tune_figures
from .objective import Objective, make_objective
from .optimise import optimise
from .spec import TuneSpec, parse_tune
from .target import load_target_file


def output_dir(study: Study, out) -> Path:
    """--out, or results/<name>; an existing folder must be empty, leftovers only, or a tune output."""
    out = check_out_path(Path(out)) if out is not None else Path("results") / study.name
    if out.exists() and not out.is_dir():
        raise InputError(f"output path {str(out)!r} is a file, not a directory; choose another --out")
    if out.is_dir() and any(out.iterdir()) and not only_leftovers(out) and \
            not any((out / f).is_file() for f in ("best.json", "history.parquet")):
        raise InputError(f"output directory {str(out)!r} exists, is not empty and holds no best.json: it is "
                         f"not a tune output, and the engine never writes into a folder it did not create; "
                         f"choose another --out")
    return out


def tune(study_path, out=None, *, device: str | None = None, progress: bool = True) -> pd.DataFrame:
    """Tune the study's [tune.params] (see the package docstring); returns the history, one row per step
    and restart, also written to <out>/history.parquet."""
    t0 = time.perf_counter()
    study = load_study(study_path)
    spec = parse_tune(study)
    if study.grid or study.cases or study.sample:
        raise InputError(f"{study.path}: a tune study tunes one configuration: give the other parameters in "
                         f"[fixed], not [grid], [[cases]] or [sample]")
    table = expand(study)
    out = output_dir(study, out)
    target_df = None
    if spec.objective == "fit_trace" and isinstance(spec.target, str):
        target_df = load_target_file(spec.target, spec.channels, Path(study.path).parent, study.model.time_trace)
    dev.configure(device, study.precision)
    dev.select_devices(device)
    store = Store(out)
    store.lock()  # one run per folder, for the whole run
    try:
        obj = make_objective(study, spec, table, target_df)
        hist, compile_s = optimise(spec, obj, progress)
        write_results(out, study, spec, obj, hist, compile_s, t0)
        if spec.objective == "steady":
            from .designs import steady_outputs

            steady_outputs(out, study, spec, obj, best_row(hist)[list(spec.names)].to_numpy(float))
        return hist
    finally:
        store.unlock()


def best_row(hist: pd.DataFrame) -> pd.Series:
    finite = hist[np.isfinite(hist["loss"])]
    if finite.empty:
        raise RunError(f"every loss of every restart was non-finite ({len(hist)} steps): the model diverged "
                       f"from every start; the history is in history.parquet. Start closer to the target "
                       f"([tune.params] init), narrow the bounds, or shorten the run")
    return finite.loc[finite["loss"].idxmin()]


def result_record(study: Study, spec: TuneSpec, best: pd.Series, compile_s: float, t0: float) -> dict:
    """best.json's content."""
    import jax

    return {"study": str(study.path), "study_sha256": study.sha256, "model": study.model.name,
            "objective": spec.objective, "channels": list(spec.channels),
            "best": {n: float(best[n]) for n in spec.names}, "best_loss": float(best["loss"]),
            "best_step": int(best["step"]), "best_restart": int(best["restart"]),
            "init": dict(zip(spec.names, spec.init.tolist())),
            "target": spec.target if isinstance(spec.target, (dict, str)) else None,
            "compile_s": round(compile_s, 2), "wall_s": round(time.perf_counter() - t0, 2),
            "versions": dev.versions(), "device": dev.describe(jax.devices()), "jax_flags": dev.jax_flags(),
            "finished_at": now()}


def write_results(out: Path, study: Study, spec: TuneSpec, obj: Objective, hist: pd.DataFrame,
                  compile_s: float, t0: float) -> None:
    import jax.numpy as jnp

    atomic_write_parquet(out / "history.parquet", hist)
    best = best_row(hist)
    result = result_record(study, spec, best, compile_s, t0)
    atomic_write_bytes(out / "best.json", json.dumps(result, indent=1, default=str).encode())
    fitted = {c: np.asarray(v) for c, v in obj.forward(jnp.asarray(list(result["best"].values()))).items()}
    initial = {c: np.asarray(v) for c, v in obj.forward(jnp.asarray(spec.init)).items()}
    target = {c: np.asarray(obj.target[c]) for c in spec.channels} if obj.target is not None else None
    tune_figures(out / "figures", hist, spec, study.model.time_trace, fitted, initial, target)
    print(f"tune: best {', '.join(f'{n} = {v:.6g}' for n, v in result['best'].items())} "
          f"(loss {best['loss']:.4g}, step {int(best['step'])}, restart {int(best['restart'])}) in "
          f"{result['wall_s']:.1f} s (compile {compile_s:.1f} s) -> {out}", file=sys.stderr)
