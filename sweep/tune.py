"""`sweep tune`: fit traced parameters of a model by gradient search (optax) through its evaluate().

The study's [fixed] table gives the one configuration; [tune] names what to tune:

    [tune]
    optimizer = "adam"          # any optax factory taking learning_rate: adam, adamw, sgd, ...
    learning_rate = 0.05
    steps = 60
    restarts = 4                # run in parallel (vmapped); restart 0 starts at init, the others spread
    seed = 0                    #   uniformly (in log space where log = true) inside the bounds
    objective = "fit_trace"     # or "settle"
    channels = ["pitch_deg"]    # trace channels compared (fit_trace) / settled (settle: the first)
    target = "data/flight.csv"  # file with t_s and the channels, or a table of parameter values:
    # target = { damping = 20.0 }  which simulates the target trace with the model itself
    penalty_weight = 0.0        # settle: weight of sum((p / high)^2), see `settle_loss`
    settle_to = 0.0             # settle: the value the channel should settle to (default: its final mean)
    [tune.params]
    damping = { init = 5.0, low = 0.5, high = 100.0, log = true }

Parameters are optimised in log space where log = true (the default for positive bounds) and projected
back into [low, high] after every step. A non-finite loss or gradient skips that restart's update (its
parameters and optimiser state are kept, the history row says `skipped`) instead of corrupting the state.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from . import devices as dev
from .errors import InputError
from .space import expand
from .store import Store, atomic_write_bytes, atomic_write_parquet, check_out_path, now, only_leftovers
from .study import Study, _coerce, _suggest, load_study, quiet_import

TUNE_KEYS = {"optimizer", "learning_rate", "steps", "restarts", "seed", "objective", "channels", "target",
             "penalty_weight", "settle_to", "params"}
OBJECTIVES = ("fit_trace", "settle")


@dataclass
class TuneSpec:
    names: list[str]
    init: np.ndarray
    low: np.ndarray
    high: np.ndarray
    log: np.ndarray
    optimizer: str
    learning_rate: float
    steps: int
    restarts: int
    seed: int
    objective: str
    channels: list[str]
    target: str | dict
    penalty_weight: float
    settle_to: float | None = None


def _num(v, where, positive=False, integer=False):
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
    if ok and integer:
        ok = isinstance(v, int)
    if not ok or (positive and v <= 0):
        kind = "an integer" if integer else "a number"
        raise InputError(f"{where} = {v!r} must be {kind}{' > 0' if positive else ''}")
    return v


def parse_tune(study: Study) -> TuneSpec:
    src = f"{study.path} [tune]"
    raw = study.tune
    if raw is None:
        raise InputError(f"{study.path}: a tune study needs a [tune] table (see `sweep tune --help` / README)")
    for k in raw:
        if k not in TUNE_KEYS:
            raise InputError(f"{src}: unknown key {k!r}{_suggest(k, TUNE_KEYS)}; allowed keys are {sorted(TUNE_KEYS)}")
    model = study.model
    params = raw.get("params")
    if not isinstance(params, dict) or not params:
        raise InputError(f"{src}: [tune.params] must name at least one parameter, e.g. "
                         f"damping = {{ init = 5.0, low = 0.5, high = 100.0 }}")
    names, init, low, high, log = [], [], [], [], []
    traced_float = [p.name for p in model.params if not p.static and p.kind == "float"]
    for name, spec in params.items():
        w = f"{study.path} [tune.params] {name}"
        all_names = [p.name for p in model.params]
        if name not in all_names:
            raise InputError(f"{w}: {name!r} is not a parameter of model {model.name!r}"
                             f"{_suggest(name, all_names)}; tunable parameters are {traced_float}")
        p = model.param(name)
        if p.static or p.kind != "float":
            raise InputError(f"{w}: {name} is a {'static (structural)' if p.static else p.kind} parameter and "
                             f"cannot be tuned by gradient; tunable parameters are {traced_float}")
        if name in study.fixed:
            raise InputError(f"{w}: {name} is also in [fixed]; give it in one place only")
        if not isinstance(spec, dict) or not {"init", "low", "high"} <= set(spec) \
                or not set(spec) <= {"init", "low", "high", "log"}:
            raise InputError(f"{w} = {spec!r} must be {{ init = ., low = ., high = . [, log = true] }}")
        i0, lo, hi = (_num(spec[k], f"{w}.{k}") for k in ("init", "low", "high"))
        for k, v in (("low", lo), ("high", hi)):
            _coerce(model, name, v, f"{w}.{k}")
        if not lo < hi:
            raise InputError(f"{w}: low = {lo!r} must be below high = {hi!r}")
        if not lo <= i0 <= hi:
            raise InputError(f"{w}: init = {i0!r} is outside its bounds [{lo!r}, {hi!r}]")
        lg = spec.get("log", lo > 0)
        if not isinstance(lg, bool) or (lg and lo <= 0):
            raise InputError(f"{w}: log = {lg!r}: log space needs low > 0")
        names.append(name), init.append(i0), low.append(lo), high.append(hi), log.append(lg)
    objective = raw.get("objective", "fit_trace")
    if objective not in OBJECTIVES:
        raise InputError(f"{src}: objective = {objective!r} must be one of {list(OBJECTIVES)}")
    trace_names = [m.name for m in model.traces]
    channels = raw.get("channels", [trace_names[1]] if len(trace_names) > 1 else [])
    if isinstance(channels, str):
        channels = [channels]
    if not isinstance(channels, list) or not channels or any(c not in trace_names or c == "t_s" for c in channels):
        raise InputError(f"{src}: channels = {channels!r} must be a non-empty list of the model's trace channels "
                         f"{[c for c in trace_names if c != 't_s']}")
    target = raw.get("target")
    if objective == "fit_trace":
        if isinstance(target, dict):
            for k, v in target.items():
                target[k] = _coerce(model, k, v, f"{src}: target")
        elif not isinstance(target, str):
            raise InputError(f"{src}: target = {target!r} must be a CSV/parquet file with t_s and "
                             f"{channels} columns, or a table of parameter values such as {{ damping = 20.0 }}")
    optimizer = raw.get("optimizer", "adam")
    import optax

    if not isinstance(optimizer, str) or not callable(getattr(optax, optimizer, None)):
        raise InputError(f"{src}: optimizer = {optimizer!r} is not an optax optimizer (adam, adamw, sgd, ...)")
    return TuneSpec(names, np.array(init, float), np.array(low, float), np.array(high, float), np.array(log),
                    optimizer, float(_num(raw.get("learning_rate", 0.05), f"{src}: learning_rate", positive=True)),
                    int(_num(raw.get("steps", 50), f"{src}: steps", positive=True, integer=True)),
                    int(_num(raw.get("restarts", 1), f"{src}: restarts", positive=True, integer=True)),
                    int(_num(raw.get("seed", 0), f"{src}: seed", integer=True)), objective, channels, target,
                    float(_num(raw.get("penalty_weight", 0.0), f"{src}: penalty_weight")),
                    None if raw.get("settle_to") is None else float(_num(raw["settle_to"], f"{src}: settle_to")))


TARGET_SUFFIXES = (".csv", ".parquet", ".pq")


def load_target_file(path: str, channels: list[str], base: Path) -> pd.DataFrame:
    """The measured trace. Nothing of the file's content goes into an error message (a study file from
    elsewhere must not be able to print the first line of an arbitrary file)."""
    if "\x00" in path:
        raise InputError("target: the file name contains a NUL character")
    p = Path(path)
    if p.suffix.lower() not in TARGET_SUFFIXES:
        raise InputError(f"target = {path[:100]!r} must be a {' or '.join(TARGET_SUFFIXES)} file")
    if not p.is_absolute() and not p.exists():
        p = base / p
    if not p.is_file():
        raise InputError(f"target = {path[:100]!r}: file not found")
    try:
        df = pd.read_parquet(p) if p.suffix.lower() in (".parquet", ".pq") else pd.read_csv(p)
    except Exception as e:
        raise InputError(f"target = {path[:100]!r} cannot be read as {p.suffix.lower()[1:]} "
                         f"({e.__class__.__name__})") from None
    missing = [c for c in ["t_s", *channels] if c not in df.columns]
    if missing:
        raise InputError(f"target = {path[:100]!r} lacks the columns {missing} (it has {len(df.columns)} "
                         f"columns); it needs t_s and {channels}")
    try:
        df = df[["t_s", *channels]].astype(float).dropna()
    except (TypeError, ValueError):
        raise InputError(f"target = {path[:100]!r}: the columns t_s and {channels} must hold numbers") from None
    if len(df) < 2 or not np.all(np.diff(df["t_s"].to_numpy()) > 0):
        raise InputError(f"target = {path[:100]!r}: t_s must hold at least two strictly increasing times")
    return df


def trace_loss(traces: dict, target: dict, mask, channels):
    """Mean squared error over the samples the target covers, averaged over channels (unit^2)."""
    import jax.numpy as jnp

    errs = [jnp.sum(mask * (traces[c] - target[c]) ** 2) / jnp.sum(mask) for c in channels]
    return sum(errs) / len(errs)


def settle_loss(traces: dict, channel: str, p, high, weight, settle_to=None):
    """Smooth settling measure: time-weighted mean squared deviation of the channel from the value it should
    settle to, sum(t·(y - y_end)^2) / sum(t), in unit^2 (y_end = settle_to if given, else the mean of the
    last 20 % of samples: an overdamped creep that has not arrived then looks settled, so give settle_to
    where the equilibrium is known, e.g. 0 deg pitch without wind); plus
    weight·sum((p / high)^2), a penalty growing toward each tuned parameter's upper bound, which keeps the
    optimiser from making the tether rigid (huge damping settles fastest but is unphysical)."""
    import jax.numpy as jnp

    y, t = traces[channel], traces["t_s"]
    n_end = max(1, y.shape[0] // 5)
    y_end = jnp.mean(y[-n_end:]) if settle_to is None else settle_to
    return jnp.sum(t * (y - y_end) ** 2) / jnp.sum(t) + weight * jnp.sum((p / high) ** 2)


@dataclass
class Objective:
    loss: object  # u [P] -> scalar; u = log(p) where log, else p
    to_p: object
    to_u: object
    forward: object  # jitted p [P] -> traces dict
    target: dict | None
    u_low: object
    u_high: object


def make_objective(study: Study, spec: TuneSpec, table: pd.DataFrame, target_df: pd.DataFrame | None) -> Objective:
    """The differentiable loss of one configuration as a function of the tuned parameters."""
    import jax
    import jax.numpy as jnp

    from .plan import make_buckets
    from .batch import evaluate_one, stack_traced

    model = study.model
    program = quiet_import(model.build, dict(make_buckets(model, table)[0].static))
    base = {k: jnp.asarray(v[0]) for k, v in stack_traced(model, table.iloc[[0]]).items()}
    names = spec.names
    is_log = jnp.asarray(spec.log)
    to_u = lambda p: jnp.where(is_log, jnp.log(p), p)  # noqa: E731
    to_p = lambda u: jnp.where(is_log, jnp.exp(u), u)  # noqa: E731
    high = jnp.asarray(spec.high)

    def simulate(p):
        traced = dict(base)
        for i, n in enumerate(names):
            traced[n] = p[i].astype(base[n].dtype)
        return evaluate_one(program, traced)

    forward = jax.jit(lambda p: simulate(p).traces)
    t_model = np.asarray(forward(jnp.asarray(spec.init))["t_s"])
    target = None
    if spec.objective == "fit_trace":
        if target_df is None:
            traced = {**base, **{k: jnp.asarray(v, base[k].dtype) for k, v in spec.target.items() if k in base}}
            tgt = jax.jit(lambda tr: evaluate_one(program, tr).traces)(traced)
            target = {c: jnp.asarray(tgt[c]) for c in spec.channels}
            mask = jnp.ones_like(target[spec.channels[0]])
        else:
            tt = target_df["t_s"].to_numpy()
            inside = (t_model >= tt[0]) & (t_model <= tt[-1])
            if inside.sum() < 2:
                raise InputError(f"target = {spec.target!r}: its times [{tt[0]}, {tt[-1]}] s do not overlap the "
                                 f"simulated [{t_model[0]}, {t_model[-1]}] s")
            fdt = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32   # precision = "float64"
            target = {c: jnp.asarray(np.interp(t_model, tt, target_df[c].to_numpy()), fdt) for c in spec.channels}
            mask = jnp.asarray(inside, fdt)

        def loss(u):
            return trace_loss(simulate(to_p(u)).traces, target, mask, spec.channels)
    else:
        def loss(u):
            p = to_p(u)
            return settle_loss(simulate(p).traces, spec.channels[0], p, high, spec.penalty_weight, spec.settle_to)
    return Objective(loss, to_p, to_u, forward, target, to_u(jnp.asarray(spec.low)), to_u(high))


def tune(study_path, out=None, *, device: str | None = None, progress: bool = True) -> pd.DataFrame:
    t0 = time.perf_counter()
    study = load_study(study_path)
    spec = parse_tune(study)
    if study.grid or study.cases or study.sample:
        raise InputError(f"{study.path}: a tune study tunes one configuration: give the other parameters in "
                         f"[fixed], not [grid], [[cases]] or [sample]")
    table = expand(study)
    out = check_out_path(Path(out)) if out is not None else Path("results") / study.name
    if out.exists() and not out.is_dir():
        raise InputError(f"output path {str(out)!r} is a file, not a directory; choose another --out")
    if out.is_dir() and any(out.iterdir()) and not only_leftovers(out) and \
            not any((out / f).is_file() for f in ("best.json", "history.parquet")):
        raise InputError(f"output directory {str(out)!r} exists, is not empty and holds no best.json: it is "
                         f"not a tune output, and the engine never writes into a folder it did not create; "
                         f"choose another --out")
    target_df = None
    if spec.objective == "fit_trace" and isinstance(spec.target, str):
        target_df = load_target_file(spec.target, spec.channels, Path(study.path).parent)
    dev.configure(device, study.precision)
    dev.select_devices(device)
    store = Store(out)
    store.lock()  # one run per folder, for the whole run
    try:
        return _tune(study, spec, table, target_df, out, t0, progress)
    finally:
        store.unlock()


def _tune(study, spec, table, target_df, out, t0, progress) -> pd.DataFrame:
    import jax
    import jax.numpy as jnp
    import optax

    obj = make_objective(study, spec, table, target_df)
    loss, to_p, to_u, forward, target = obj.loss, obj.to_p, obj.to_u, obj.forward, obj.target
    names, u_low, u_high = spec.names, obj.u_low, obj.u_high

    opt = getattr(optax, spec.optimizer)(spec.learning_rate)
    vg = jax.vmap(jax.value_and_grad(loss))

    def guarded_update(g, state, u, ok):
        # a non-finite loss or gradient skips the step: parameters and optimiser state stay as they were
        updates, new_state = opt.update(jnp.where(ok, g, 0.0), state, u)
        u_new = jnp.clip(optax.apply_updates(u, updates), u_low, u_high)
        keep = lambda new, old: jnp.where(ok, new, old)  # noqa: E731
        return jnp.where(ok, u_new, u), jax.tree.map(keep, new_state, state)

    @jax.jit
    def step(u, state):
        val, g = vg(u)
        ok = jnp.isfinite(val) & jnp.all(jnp.isfinite(g), axis=1)
        u_new, state = jax.vmap(guarded_update)(g, state, u, ok)
        return u_new, state, val, jnp.sqrt(jnp.sum(g**2, axis=1)), ok

    rng = np.random.default_rng(spec.seed)
    u0 = np.asarray(to_u(jnp.asarray(spec.init)))[None].repeat(spec.restarts, 0)
    if spec.restarts > 1:
        lo, hi = np.asarray(u_low), np.asarray(u_high)
        u0[1:] = lo + rng.random((spec.restarts - 1, len(names))) * (hi - lo)
    u = jnp.asarray(u0, jnp.float64 if jax.config.jax_enable_x64 else jnp.float32)   # precision = "float64"
    state = jax.vmap(opt.init)(u)
    t_c = time.perf_counter()
    step_c = step.lower(u, state).compile()
    compile_s = time.perf_counter() - t_c
    from tqdm import tqdm

    rows = []
    with tqdm(range(spec.steps + 1), desc=f"tune {','.join(names)}", unit="step", disable=not progress,
              file=sys.stderr) as bar:
        for k in bar:
            p_now = np.asarray(to_p(u))
            u, state, val, gn, ok = step_c(u, state)
            val, gn, ok = np.asarray(val), np.asarray(gn), np.asarray(ok)
            for r in range(spec.restarts):
                rows.append({"step": k, "restart": r, **{n: float(p_now[r, i]) for i, n in enumerate(names)},
                             "loss": float(val[r]), "grad_norm": float(gn[r]), "skipped": bool(~ok[r])})
            finite_val = val[np.isfinite(val)]
            bar.set_postfix_str(f"best loss {finite_val.min():.4g}" if finite_val.size else "non-finite loss")
    hist = pd.DataFrame(rows)
    finite = hist[np.isfinite(hist["loss"])]
    if finite.empty:
        raise RuntimeError("every loss was non-finite: the model diverged for all restarts")
    best = finite.loc[finite["loss"].idxmin()]
    best_p = {n: float(best[n]) for n in names}
    result = _write_results(out, study, spec, hist, best, best_p, compile_s, t0, forward, target)
    print(f"tune: best {', '.join(f'{n} = {v:.6g}' for n, v in best_p.items())} (loss {best['loss']:.4g}, "
          f"step {int(best['step'])}, restart {int(best['restart'])}) in {result['wall_s']:.1f} s "
          f"(compile {compile_s:.1f} s) -> {out}", file=sys.stderr)
    return hist


def _write_results(out, study, spec, hist, best, best_p, compile_s, t0, forward, target) -> dict:
    import jax
    import jax.numpy as jnp

    names = spec.names
    atomic_write_parquet(out / "history.parquet", hist)
    result = {"study": str(study.path), "study_sha256": study.sha256, "model": study.model.name,
              "objective": spec.objective, "channels": spec.channels, "best": best_p,
              "best_loss": float(best["loss"]), "best_step": int(best["step"]), "best_restart": int(best["restart"]),
              "init": dict(zip(names, spec.init.tolist())), "target": spec.target if isinstance(spec.target, (dict, str)) else None,
              "compile_s": round(compile_s, 2), "wall_s": round(time.perf_counter() - t0, 2),
              "versions": dev.versions(), "device": dev.describe(jax.devices()), "jax_flags": dev.jax_flags(),
              "finished_at": now()}
    atomic_write_bytes(out / "best.json", json.dumps(result, indent=1, default=str).encode())
    fitted = {c: np.asarray(v) for c, v in forward(jnp.asarray([best_p[n] for n in names])).items()}
    initial = {c: np.asarray(v) for c, v in forward(jnp.asarray(spec.init)).items()}
    tgt_np = {c: np.asarray(target[c]) for c in spec.channels} if spec.objective == "fit_trace" else None
    _figures(out / "figures", hist, spec, fitted, initial, tgt_np)
    return result


def _figures(fig_dir: Path, hist: pd.DataFrame, spec: TuneSpec, fitted, initial, target) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 4))
    for r, g in hist.groupby("restart"):
        ax.semilogy(g["step"], g["loss"], label=f"restart {r}")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title(f"{spec.objective}: loss over steps")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(fig_dir / "loss.png", dpi=120)
    plt.close(fig)
    fig, axes = plt.subplots(len(spec.channels), 1, figsize=(7, 2.8 * len(spec.channels)), squeeze=False)
    for ax, c in zip(axes[:, 0], spec.channels):
        if target is not None:
            ax.plot(fitted["t_s"], target[c], "k-", lw=2.5, alpha=0.4, label="target")
        ax.plot(initial["t_s"], initial[c], "C1--", lw=1, label="initial")
        ax.plot(fitted["t_s"], fitted[c], "C0-", lw=1.2, label="fitted")
        ax.set_ylabel(c)
        ax.legend(fontsize=8)
    axes[-1, 0].set_xlabel("t_s")
    fig.tight_layout()
    fig.savefig(fig_dir / "fit.png", dpi=120)
    plt.close(fig)
