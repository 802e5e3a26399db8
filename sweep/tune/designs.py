"""The steady objective's outputs: the tuned design beside the model's baselines over the same batch of
conditions (steady.csv, figures/steady.png, steady.json), the loss at batches of other seeds, and a study
that runs the tuned design forward through `sweep run` (forward.toml).

    steady.csv      one row per design: loss (the objective's reduction) and its mean and worst, residual
                    swing, overshoot and settling time (mean and worst over the batch), unsettled conditions
    steady.json     the table, the baselines' measurements (the tether's free swing), the tuned loss at the
                    batch of the run's seed and of the next SEED_CHECKS seeds, the batch (ranges, units, seed,
                    each condition's values, the nominal one), the channel, its unit and the settling band
    steady_traces.parquet
                    every design's traces over the batch and at the nominal condition, long format: design,
                    condition ("nominal", "c000" ...), sample, the time channel, the objective's channels and
                    the model's command and condition traces where it names them (Model.tune_command_trace,
                    tune_condition_trace: the tether's reference speed and wind); the report's figure of the
                    designs is drawn from it
    forward.toml    [fixed] = the study's fixed values and the tuned ones, [[cases]] = the batch's conditions
    holdout.csv     with [tune.holdout]: one row per held-out batch (as drawn; with the `without` parameters
                    at 0) and design: the design table's measures over it, the model's limit measures
                    (Model.tune_design_limits: the tether's reference speed peak and its PID's P-term peak
                    against pid_force_max_n) and the ratios of the residual swing to the reference design's
                    (steady.json "holdout" has the same, its conditions and the reference)

The designs of [tune.alone.<label>] (sweep/tune/alone.py) are tuned here, after the search, by its program;
their loss curves are in steady.json ("alone").
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Mapping

import numpy as np
import pandas as pd

from ..figstyle import save
from ..store.files import atomic_write_bytes
from ..store.parts import atomic_write_parquet
from ..input.study import Study
from .objective import Objective
from .output import write_json
from .spec import TuneSpec
from .steady import SETTLE_BAND, Key, batched_traced, condition_loss, design_metrics, design_row, reduce

HOLDOUT = "holdout.csv"

SEED_CHECKS = 3
TRACES = "steady_traces.parquet"


def nominal(traced: Mapping, ranges: Mapping[Key, tuple[float, float]]) -> dict:
    """The configuration with every sampled value at the middle of its range."""
    out = {k: np.array(v) for k, v in traced.items()}
    for key, (lo, hi) in ranges.items():
        if key.index:
            out[key.param][key.index] = 0.5 * (lo + hi)
        else:
            out[key.param] = np.asarray(0.5 * (lo + hi), out[key.param].dtype)
    return out


def _toml(v) -> str:
    """A TOML value of a number, bool, string or (nested) list of them (JSON's spelling is TOML's here)."""
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, np.generic):
        v = v.item()
    return json.dumps(v)


def forward_study(study: Study, spec: TuneSpec, best: Mapping[str, np.ndarray], batch: Mapping[Key, np.ndarray],
                  base: Mapping[str, np.ndarray]) -> str:
    """A study running the tuned values over the batch's conditions (one case each) with traces."""
    lines = [f"# The tuned design of {study.name!r} over its batch of conditions: `sweep run` reproduces the",
             "# tuned loss from these traces (sweep.tune.designs.forward_loss).",
             f"model = {_toml(study.model.name)}", f"name = {_toml(study.name + '_forward')}",
             f"precision = {_toml(study.precision)}", "", "[fixed]"]
    in_cases = {key.param for key in batch}
    lines += [f"{k} = {_toml(v)}" for k, v in study.fixed.items() if k not in in_cases]
    lines += [f"{k} = {_toml(v)}" for k, v in best.items()]
    n = len(next(iter(batch.values())))
    for i in range(n):
        lines += ["", "[[cases]]", f'case = "c{i:03d}"']
        row = {}
        for key, vals in batch.items():
            if key.index:
                arr = row.setdefault(key.param, np.array(base[key.param], dtype=float))
                arr[key.index] = vals[i]
            else:
                row[key.param] = float(vals[i])
        lines += [f"{k} = {_toml(v)}" for k, v in row.items()]
    lines += ["", "[output]", "traces = true", ""]
    return "\n".join(lines)


def forward_loss(traces: pd.DataFrame, spec: TuneSpec, time: str) -> float:
    """The steady loss from a `sweep run` traces table (one row per condition, long format)."""
    import jax.numpy as jnp

    wide = {c: np.stack([g.sort_values("step")[c].to_numpy() for _, g in traces.groupby("row")])
            for c in (time, *spec.channels)}
    losses = condition_loss({k: jnp.asarray(v) for k, v in wide.items()}, spec.channels, time,
                            spec.extra.after_s, spec.extra.overshoot_weight)
    return float(reduce(losses, spec.extra.robust, spec.extra.cvar_fraction))


def design_figure(path: Path, nominal_traces: Mapping[str, dict], channel: str, time: str, after_s: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_v, ax_y) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for j, (label, tr) in enumerate(nominal_traces.items()):
        style = dict(lw=2.0 if label == "tuned" else 1.1, color="k" if label == "tuned" else f"C{j}")
        ax_v.plot(tr[time], tr["flight_ref_m_s"] if "flight_ref_m_s" in tr else np.nan * tr[time], label=label,
                  **style)
        ax_y.plot(tr[time], tr[channel], label=label, **style)
    for ax in (ax_v, ax_y):
        ax.axvline(after_s, color="0.6", lw=0.8, ls=":")
    ax_v.set_ylabel("reference speed [m/s]")
    ax_y.set_ylabel(channel)
    ax_y.set_xlabel(f"{time}")
    ax_v.legend(fontsize=8, ncol=3)
    ax_v.set_title("designs at the batch's nominal condition (middle of every range)")
    fig.tight_layout()
    save(fig, path, dpi=120)  # never through a link or over a file it did not draw


def condition_label(i: int) -> str:
    return f"c{i:03d}"


def traces_table(over_batch: Mapping[str, dict], at_nominal: Mapping[str, dict], names) -> pd.DataFrame:
    """Long table of each design's traces (the channels `names`) at the nominal condition and at each
    condition of the batch ([n, T] arrays)."""
    parts = []
    for label, batch in over_batch.items():
        n, n_t = np.shape(batch[names[0]])
        for cond, tr in [("nominal", at_nominal[label]),
                         *((condition_label(i), {c: batch[c][i] for c in names}) for i in range(n))]:
            parts.append(pd.DataFrame({"design": label, "condition": cond, "sample": np.arange(n_t),
                                       **{c: np.asarray(tr[c], float) for c in names}}))
    return pd.concat(parts, ignore_index=True)


def host(traces: Mapping) -> dict:
    return {k: np.asarray(v) for k, v in traces.items()}


def design_programs(sim):
    """(one, over_batch): jitted traces of one configuration, and of a configuration over a batch of
    conditions {Key: [n]} (the design table's forward programs)."""
    import jax

    one = jax.jit(lambda tr: sim.evaluate(tr).traces)
    over_batch = jax.jit(lambda tr, vals: jax.vmap(lambda c: sim.evaluate(c).traces)(batched_traced(tr, vals)))
    return one, over_batch


def design_set(study: Study, spec: TuneSpec, obj: Objective, tuned: Mapping[str, np.ndarray], one, search=None):
    """({label: traced values}, the baselines' measurements, the start's traced values, the [tune.alone]
    loss curves): the model's baselines (designed at the batch's nominal condition from the start), the
    designs tuned alone (by `search`'s program, from their start design), then each tuned design
    {label: tuned numbers in the spec's order}."""
    import jax.numpy as jnp

    from .alone import tune_alone

    sim, steady, base = obj.sim, spec.extra, obj.inputs.base
    start = host(sim.traced(base, jnp.asarray(spec.init)))
    designs, info = {}, {}
    if steady.baselines:
        designs, info = study.model.tune_baselines(steady.baselines, nominal(start, steady.batch.ranges),
                                                   lambda tr: host(one(tr)), spec.channels[0])
    designs = {k: {**start, **v} for k, v in designs.items()}
    curves = {}
    for alone in steady.alone if search is not None else ():
        first = start if alone.start == "start" else designs[alone.start]
        res = tune_alone(search, spec, alone, first)
        designs[alone.label] = host(sim.traced({k: jnp.asarray(v) for k, v in first.items()},
                                               jnp.asarray(res.best)))
        curves[alone.label] = {"start": alone.start, "params": list(alone.params),
                               "history": json.loads(res.history.to_json(orient="records"))}
    designs.update({label: host(sim.traced(base, jnp.asarray(p))) for label, p in tuned.items()})
    return designs, info, start, curves


def zeroed(values: Mapping[Key, np.ndarray], keys) -> dict:
    return {k: (np.zeros_like(v) if k in keys else v) for k, v in values.items()}


def holdout_rows(study: Study, spec: TuneSpec, designs: Mapping[str, dict], over_batch, unit: str) -> tuple:
    """(the held-out table, its record for steady.json): every design over the held-out batch as drawn and
    with the `without` parameters at 0, the limits the model measures, and the ratios to the reference."""
    steady, time = spec.extra, study.model.time_trace
    held = steady.holdout
    drawn = held.batch.draw()
    sets = {"holdout": drawn}
    if held.without:
        sets["holdout without " + ", ".join(str(k) for k in held.without)] = zeroed(drawn, held.without)
    limits = getattr(study.model, "tune_design_limits", None)
    rows = []
    u = unit.replace("/", "_") or "unit"
    for batch_label, values in sets.items():
        for label, traced in designs.items():
            tr = host(over_batch(traced, values))
            m = design_metrics(tr, spec.channels, time, steady.after_s, steady.overshoot_weight)
            row = {"batch": batch_label, **design_row(label, m, steady.robust, u, steady.cvar_fraction)}
            if limits is not None:
                for k, v in limits(tr, traced).items():
                    row[k] = float(np.max(v)) if not k.endswith("_limit") else float(np.min(v))
            rows.append(row)
    table = pd.DataFrame(rows)
    ref = held.reference
    for stat in ("mean", "worst"):
        col = f"residual_swing_{u}_{stat}"
        ratio = []
        for _, r in table.iterrows():
            match = table[(table["batch"] == r["batch"]) & (table["design"] == ref)]
            ratio.append(float(r[col] / match[col].iloc[0]) if len(match) else float("nan"))
        table[f"residual_swing_{stat}_ratio"] = ratio
    record = {"n": held.batch.n, "seed": held.batch.seed, "reference": ref,
              "ranges": {str(k): list(v) for k, v in held.batch.ranges.items()},
              "without": [str(k) for k in held.without],
              "conditions": {condition_label(i): {str(k): float(v[i]) for k, v in drawn.items()}
                             for i in range(held.batch.n)},
              "table": json.loads(table.to_json(orient="records"))}
    return table, record


def channel_unit(study: Study, spec: TuneSpec) -> str:
    return next((m.unit for m in study.model.traces if m.name == spec.channels[0]), "")


def steady_outputs(out: Path, study: Study, spec: TuneSpec, obj: Objective, best_p: np.ndarray,
                   search=None) -> pd.DataFrame:
    """Evaluate the tuned design, the baselines and the designs tuned alone (by `search`'s program) over the
    batch and the held-out batch; write steady.csv, steady.json, steady_traces.parquet, figures/steady.png,
    forward.toml and holdout.csv. Returns the table."""
    import jax.numpy as jnp

    steady, time = spec.extra, study.model.time_trace
    one, over_batch = design_programs(obj.sim)
    designs, info, start, curves = design_set(study, spec, obj, {"tuned": best_p}, one, search)
    tuned = designs["tuned"]
    unit = channel_unit(study, spec)
    trace_units = {m.name: m.unit for m in study.model.traces}
    inputs = {k: getattr(study.model, f"tune_{k}_trace", None) for k in ("command", "condition")}
    inputs = {k: c if c in trace_units else None for k, c in inputs.items()}
    stored = list(dict.fromkeys([time, *spec.channels, *(c for c in inputs.values() if c)]))
    rows, at_nominal, batch_traces = [], {}, {}
    for label, traced in designs.items():
        tr = host(over_batch(traced, steady.batch.draw()))
        row = design_row(label, design_metrics(tr, spec.channels, time, steady.after_s, steady.overshoot_weight),
                         steady.robust, unit.replace("/", "_") or "unit", steady.cvar_fraction)
        rows.append(row)
        batch_traces[label] = tr
        at_nominal[label] = host(one(nominal(traced, steady.batch.ranges)))
    table = pd.DataFrame(rows)
    seeds = {}
    for s in range(steady.batch.seed, steady.batch.seed + 1 + SEED_CHECKS):
        tr = host(over_batch(tuned, steady.batch.draw(s)))
        losses = condition_loss({k: jnp.asarray(v) for k, v in tr.items()}, spec.channels, time, steady.after_s,
                                steady.overshoot_weight)
        seeds[str(s)] = float(reduce(losses, steady.robust, steady.cvar_fraction))
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out / "steady.csv", table.to_csv(index=False).encode())
    held = None
    if steady.holdout is not None:
        held_table, held = holdout_rows(study, spec, designs, over_batch, unit)
        atomic_write_bytes(out / HOLDOUT, held_table.to_csv(index=False).encode())
    record = {"designs": json.loads(table.to_json(orient="records")), "baselines": info,
              "loss_by_batch_seed": seeds, "robust": steady.robust, "cvar_fraction": steady.cvar_fraction,
              "alone": curves, "holdout": held, "steady_after_s": steady.after_s,
              "batch": {str(k): list(v) for k, v in steady.batch.ranges.items()}, "n": steady.batch.n,
              "seed": steady.batch.seed,
              "batch_units": {str(k): study.model.param(k.param).unit for k in steady.batch.ranges},
              "time": time, "channel": spec.channels[0], "unit": unit, "settle_band": SETTLE_BAND,
              **{f"{k}_trace": c for k, c in inputs.items()}, "trace_units": {c: trace_units[c] for c in stored},
              "nominal": {str(k): 0.5 * (lo + hi) for k, (lo, hi) in steady.batch.ranges.items()},
              "conditions": {condition_label(i): {str(k): float(v[i]) for k, v in steady.batch.draw().items()}
                             for i in range(steady.batch.n)}}
    write_json(out / "steady.json", record)     # strict JSON: a non-finite number is written as a string
    atomic_write_parquet(out / TRACES, traces_table(batch_traces, at_nominal, stored))
    (out / "figures").mkdir(exist_ok=True)
    design_figure(out / "figures" / "steady.png", at_nominal, spec.channels[0], time, steady.after_s)
    best_values = {name: tuned[name] for name, _ in (spec.element_of(i) for i in range(len(spec.names)))}
    text = forward_study(study, spec, best_values, steady.batch.draw(), start)
    atomic_write_bytes(out / "forward.toml", text.encode())
    return table
