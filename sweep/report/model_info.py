"""`sweep info MODEL`: what a model declares, for a person choosing a study's parameters: every parameter
(name, unit, default, allowed values, static or traced, meaning), the metrics, the trace channels, the
statuses and the figures a study may name."""
from __future__ import annotations

import json

from ..model import DIVERGED


def bounds_text(p) -> str:
    """The allowed values of one parameter, in interval notation ([a, b] closed, (a, b) open)."""
    if p.choices is not None:
        return " | ".join(str(c) for c in p.choices)
    if p.kind == "bool":
        return "true | false"
    if p.kind == "str":
        return "any string"
    if p.kind == "array":
        return "list of numbers"
    if p.low is None and p.high is None:
        return "any"
    lo = "-inf" if p.low is None else f"{p.low:g}"
    hi = "inf" if p.high is None else f"{p.high:g}"
    lb = "(" if (p.low_open or p.low is None) else "["
    rb = ")" if (p.high_open or p.high is None) else "]"
    return f"{lb}{lo}, {hi}{rb}"


def _default_text(v) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (list, tuple)):
        return json.dumps(v)
    return str(v).lower() if isinstance(v, bool) else str(v)


def _table(rows: list[dict]) -> str:
    """Left-aligned columns, two spaces apart; the last column (the meaning) unpadded."""
    keys = list(rows[0])
    widths = [max(len(k), *(len(str(r[k])) for r in rows)) for k in keys]
    line = lambda vals: "  ".join(str(v).ljust(w) for v, w in zip(vals, widths)).rstrip()  # noqa: E731
    return "\n".join([line(keys)] + [line([r[k] for k in keys]) for r in rows])


def model_info(model) -> str:
    params = [{"parameter": p.name, "unit": p.unit, "default": _default_text(p.default),
               "allowed": bounds_text(p), "role": "static" if p.static else "traced", "meaning": p.doc}
              for p in model.params]
    metrics = [{"metric": m.name, "unit": m.unit, "NaN": "allowed" if m.nan_ok else "diverged",
                "meaning": m.doc} for m in model.metrics]
    lines = [f"model     {model.name}: {model.description}",
             f"params    {len(params)} ({len(model.static_names)} static: each combination of their values is "
             f"one compiled program; {len(model.traced_names)} traced: numbers batched through one program)",
             _table(params), "",
             f"metrics   {len(metrics)} (one column per configuration; NaN 'diverged': a NaN there marks the row "
             f"diverged)", _table(metrics)]
    if model.traces:
        lines += ["", f"traces    {len(model.traces)} channels over time (time channel {model.time_trace!r})",
                  _table([{"channel": t.name, "unit": t.unit, "meaning": t.doc} for t in model.traces])]
    statuses = {**{int(k): v for k, v in model.status_codes.items()}}
    labels = [f"{v} ({k})" for k, v in sorted(statuses.items())]
    if DIVERGED not in statuses.values():
        labels.append(f"{DIVERGED} (set by the engine: a non-finite metric that is not allowed NaN)")
    lines += ["", "statuses  " + ", ".join(labels)]
    figures = model.figure_functions()
    lines.append("figures   " + (", ".join(sorted(figures)) if figures else "none") +
                 " (a study names them in `figures`)")
    return "\n".join(lines)
