"""Progress of a run on stderr: the shared structure once, an overall bar (rows, cfg/s over run time only,
ETA), one bar per bucket labelled with the static values that differ between buckets, compile as a phase.
Where stderr is not a terminal (a log file, a pipe, CI) there are no bars, whose redraws are cursor escape
codes there: plain lines instead, one per bucket start and at most one every PLAIN_EVERY_S seconds. Where the
bars are drawn, the same plain lines go to the run's log (sweep/execute/runlog.py) and the bars to the
terminal only."""
from __future__ import annotations

import datetime as _dt
import json
import sys
import time

from . import runlog

LABEL_CHARS = 60
PLAIN_EVERY_S = 10.0


def is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def differing_static(buckets) -> list[str]:
    """Static parameters whose value differs between buckets (the rest is one shared structure)."""
    if len(buckets) < 2:
        return []
    keys = list(buckets[0].static)
    return [k for k in keys if len({json.dumps(b.static.get(k), default=str) for b in buckets}) > 1]


def bucket_label(bucket, keys) -> str:
    text = ", ".join(f"{k}={_short(bucket.static.get(k))}" for k in keys)
    return text if len(text) <= LABEL_CHARS else text[:LABEL_CHARS - 3] + "..."


def shared_static(buckets) -> str:
    diff = set(differing_static(buckets))
    items = [f"{k}={_short(v)}" for k, v in (buckets[0].static.items() if buckets else ()) if k not in diff]
    return ", ".join(items)


def _short(v) -> str:
    s = f"{v:g}" if isinstance(v, float) else str(v)
    return s if len(s) <= 24 else s[:21] + "..."


def _eta(seconds: float) -> str:
    return str(_dt.timedelta(seconds=int(round(seconds))))


class Progress:
    """Calls from the run loop; prints nothing when disabled."""

    def __init__(self, enabled: bool, buckets, todo_rows: dict, total_rows: int, done_rows: int):
        self.enabled = enabled
        self.buckets = buckets
        self.keys = differing_static(buckets)
        self.todo_rows = todo_rows  # bucket index -> rows still to compute
        self.total, self.done0 = total_rows, done_rows
        self.rows_run, self.run_s, self.compile_s, self.n_compiled = 0, 0.0, 0.0, 0
        self.bar = self.bucket_bar = None
        self.started: set = set()
        if not enabled:
            return
        self.plain = not is_terminal(sys.stderr)
        self._said_at = time.perf_counter()
        n_todo = sum(1 for v in todo_rows.values() if v)
        shared = shared_static(buckets)
        print(f"sweep: {total_rows:,} rows in {len(buckets)} bucket{'s' if len(buckets) != 1 else ''} ({n_todo} to run, one compiled program "
              f"each)" + (f"; shared structure: {shared}" if shared else "") +
              (f"; buckets differ in {', '.join(self.keys)}" if self.keys else ""), file=sys.stderr)
        if self.plain:
            return
        from tqdm import tqdm

        self._tqdm = tqdm
        self._term = runlog.terminal(sys.stderr)
        self.bar = tqdm(total=total_rows, initial=done_rows, desc="sweep", unit="row", file=self._term,
                        dynamic_ncols=True, position=0,
                        bar_format="{desc} {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} rows{postfix}")

    def start_bucket(self, b, n_done: int) -> None:
        self.started.add(b.index)
        if not self.enabled:
            return
        label = bucket_label(b, self.keys)
        desc = f"bucket {b.index + 1}/{len(self.buckets)}" + (f" {label}" if label else "")
        self._t_bucket = time.perf_counter()
        self._say(f"{desc}: {len(b.rows) - n_done:,} of {len(b.rows):,} rows to compute")
        if self.plain:
            return
        self.bucket_bar = self._tqdm(total=len(b.rows), initial=n_done, desc=desc, file=self._term,
                                     dynamic_ncols=True, position=1, leave=False,
                                     bar_format="{desc} {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt}")

    def _say(self, text: str) -> None:
        """A plain progress line: on stderr without bars, in the run's log only with them."""
        if self.plain:
            print(f"sweep: {text}", file=sys.stderr, flush=True)
        else:
            runlog.note(f"sweep: {text}")
        self._said_at = time.perf_counter()

    def compiling(self, b) -> None:
        if not self.enabled:
            return
        self._say(f"compiling bucket {b.index + 1}/{len(self.buckets)}")
        if not self.plain:
            self.bar.set_postfix_str(f"compiling bucket {b.index + 1}/{len(self.buckets)}")

    def reusing(self, b) -> None:
        """The bucket's program was traced and compiled earlier in this process: its compile time is 0 s."""
        if self.enabled:
            self._say(f"bucket {b.index + 1}/{len(self.buckets)}: its program was compiled earlier in this "
                      f"process (compile 0 s)")

    def chunk_done(self, b, n_rows: int, compile_s: float, run_s: float) -> None:
        self.rows_run += n_rows
        self.run_s += run_s
        if compile_s:
            self.compile_s += compile_s
            self.n_compiled += 1
        self.todo_rows[b.index] = max(0, self.todo_rows.get(b.index, 0) - n_rows)
        if not self.enabled:
            return
        done = self.done0 + self.rows_run
        if not self.todo_rows.get(b.index) or time.perf_counter() - self._said_at >= PLAIN_EVERY_S:
            self._say(f"{done:,}/{self.total:,} rows ({100 * done / max(self.total, 1):.0f}%), {self.rate_text()}")
        if self.plain:
            return
        self.bucket_bar.update(n_rows)
        self.bar.update(n_rows)
        self.bar.set_postfix_str(self.rate_text())

    def rate_text(self) -> str:
        rate = self.rows_run / self.run_s if self.run_s > 0 else float("nan")
        left = sum(self.todo_rows.values())
        pending_buckets = sum(1 for i, v in self.todo_rows.items() if v and i not in self.started)
        eta = left / rate if rate == rate and rate > 0 else float("nan")
        if self.n_compiled:
            eta += pending_buckets * self.compile_s / self.n_compiled
        eta_s = _eta(eta) if eta == eta else "?"
        return f"{rate:,.0f} cfg/s run time, ETA {eta_s}" + (
            f", compile {self.compile_s:.1f} s" if self.compile_s else "")

    def end_bucket(self) -> None:
        if self.enabled and self.bucket_bar is not None:
            self.bucket_bar.close()
            self.bucket_bar = None

    def close(self) -> None:
        self.end_bucket()
        if self.enabled and self.bar is not None:
            self.bar.close()
