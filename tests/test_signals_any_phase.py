"""Ctrl-C and SIGTERM at random moments of `sweep run` and `sweep tune`: in any phase (imports, planning, XLA's
compile, a chunk's computation, writing, the report; a tune's compile and steps) the command stops within
REACT_S of the signal, plus TEARDOWN_S for the process's own end, with one line that names the signal and exit
130 / 143; never a traceback or an abort. The same command run again then completes the folder.

Each trial is a process of its own (`python -m sweep.cli`), signalled a random delay after it has taken over
SIGTERM (read from /proc: before that the interpreter is still starting, Python's own handling applies) or after
its manifest appeared (the later phases); a few run at a time. The test's model (tests/external_model.py) makes
XLA's compile take seconds (an unrolled scan) in half the trials and one chunk compute for 5 s in half the runs,
so that the phases a user waits on are long enough to be hit.
"""
from __future__ import annotations

import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest

import external_model as ext

ROOT = Path(__file__).resolve().parents[1]
REACT_S = 1.0      # the goal: a signal takes effect within this
# The process's own end once its line is printed: the CLI leaves with os._exit (no interpreter teardown), a few
# ms, but on the shared 2-core machine, four trials at once and a load of 5 to 12, a process waits for a core:
# the whole time from the signal to the exit (the stop's own work included: the manifest saved, the line)
# measured 0.02-0.38 s over 5 runs of this test (120 signals); before the fixes it was 2-8.5 s in 14 of 24.
TEARDOWN_S = 0.5
# the random delay after the process took over SIGTERM (imports, planning, ...), after its manifest appeared
# (compile, chunks), or after its first results were written (a run's first part, a tune's history: the
# writing, the figures and the report): together they span its phases
WINDOW_S = {"start": 5.0, "manifest": 3.0, "late": 1.5}
LATE = {"run": "metrics", "tune": "history.parquet"}
AT_ONCE = 4        # trials running side by side
X0 = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
STEPS, RESTARTS = 6, 2

RUN_STUDY = f'''model = "{ext.NAME}"
name = "signals_run"
[fixed]
duration_s = 1.0
[grid]
x0_m = {X0}
'''
TUNE_STUDY = f'''model = "{ext.NAME}"
name = "signals_tune"
[fixed]
duration_s = 2.0
[tune]
learning_rate = 0.1
steps = {STEPS}
restarts = {RESTARTS}
channels = ["x_m"]
target = {{ tau_s = 2.0 }}
[tune.params]
tau_s = {{ init = 0.5, low = 0.1, high = 10.0 }}
'''
STOP_LINE = re.compile(r"^sweep( tune)?: stopped by (Ctrl-C|SIGTERM)\b")
WORDS = {signal.SIGINT: "Ctrl-C", signal.SIGTERM: "SIGTERM"}


@dataclass
class Trial:
    kind: str            # "run" or "tune"
    sig: int
    anchor: str          # "start", "manifest" or "late": what the delay is counted from (WINDOW_S)
    delay_s: float
    slow_compile: bool
    slow_chunk: bool
    out: Path
    rc: int | None = None
    err: str = ""
    signalled: bool = False
    exit_s: float = 0.0  # from the signal to the process's end


def handlers_taken(pid: int) -> bool:
    """Whether the process catches SIGTERM (Python catches SIGINT from its start; SIGTERM only once the CLI has
    installed its handlers)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) >> (signal.SIGTERM - 1) & 1)
    except OSError:
        pass
    return False


def child_env(site: Path, slow_compile: bool, slow_chunk: bool) -> dict:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(ROOT), os.environ.get("PYTHONPATH", "")]),
           "SWEEP_CACHE_MIN_COMPILE_S": "1e9"}  # every compile is XLA's own, none read from the cache
    for k in (ext.HANG_X0_ENV, ext.SLOW_X0_ENV, ext.DIE_ONCE_ENV, ext.SLOW_COMPILE_ENV):
        env.pop(k, None)
    if slow_compile:
        env[ext.SLOW_COMPILE_ENV] = "150"  # XLA compiles for 1-2 s (a run's chunk program; a tune's twice that)
    if slow_chunk:
        env[ext.SLOW_X0_ENV] = "5.0"   # the last chunk (x0 5.0, 6.0) computes for 5 s
    return env


def command(t: Trial, study: Path) -> list[str]:
    return [sys.executable, "-m", "sweep.cli", t.kind, str(study), "--out", str(t.out), "--no-progress",
            *(["--chunk", "2"] if t.kind == "run" else [])]


def run_trial(t: Trial, study: Path, site: Path) -> Trial:
    with open(t.out.with_suffix(".err"), "w+") as err:
        p = subprocess.Popen(command(t, study), cwd=ROOT, env=child_env(site, t.slow_compile, t.slow_chunk),
                             stdout=subprocess.DEVNULL, stderr=err)
        while not handlers_taken(p.pid) and p.poll() is None:
            time.sleep(0.002)
        mark = {"start": None, "manifest": t.out / "manifest.json", "late": t.out / LATE[t.kind]}[t.anchor]
        while mark is not None and not (mark.exists() and (mark.is_file() or any(mark.iterdir()))) \
                and p.poll() is None:
            time.sleep(0.002)
        try:
            p.wait(timeout=t.delay_s)
        except subprocess.TimeoutExpired:
            p.send_signal(t.sig)
            sent = time.monotonic()
            t.signalled = True
            p.wait(timeout=120)
            t.exit_s = time.monotonic() - sent
        t.rc = p.returncode
        err.seek(0)
        t.err = err.read()
    return t


def check_trial(t: Trial) -> list[str]:
    """What is wrong with a trial's end (empty: nothing)."""
    problems = []
    said = [line for line in t.err.splitlines() if STOP_LINE.match(line)]
    for bad in ("Traceback", "FATAL", "terminate called", "Exception ignored"):
        if bad in t.err:
            problems.append(f"{bad!r} in stderr")
    finished = t.rc == 0 and not said
    if t.signalled and not finished:
        if t.rc != 128 + t.sig:
            problems.append(f"exit {t.rc}, not {128 + t.sig}")
        if len(said) != 1 or WORDS[t.sig] not in said[0]:
            problems.append(f"stop lines {said}")
        if t.exit_s > REACT_S + TEARDOWN_S:
            problems.append(f"{t.exit_s:.2f} s from the signal to the exit")
    elif t.signalled:  # the command had done its work when the signal came: it changes nothing
        if t.exit_s > REACT_S + TEARDOWN_S:
            problems.append(f"{t.exit_s:.2f} s from the signal to the exit")
    elif t.rc != 0:
        problems.append(f"unsignalled exit {t.rc}")
    return problems


def rerun_completes(t: Trial, study: Path, capsys) -> list[str]:
    """The same command again, in this process: the folder the stopped command left is completed."""
    from sweep.cli import main

    rc = main([t.kind, str(study), "--out", str(t.out), "--no-progress", "--no-figures", "--no-report",
               *(["--chunk", "2"] if t.kind == "run" else [])])
    err = capsys.readouterr().err
    if rc != 0:
        return [f"rerun exit {rc}: {err[-400:]}"]
    m = json.loads((t.out / "manifest.json").read_text())
    if t.kind == "tune":
        return [] if m["state"] == "finished" and m["steps_done"] == STEPS + 1 else [f"rerun left {m['state']}"]
    import sweep

    df = sweep.load(t.out)
    problems = [] if sorted(df["x0_m"]) == X0 and df["config_id"].is_unique else [f"rerun rows {list(df['x0_m'])}"]
    saved = re.search(r"(\d) of 6 rows are saved", t.err)
    if saved and 0 < int(saved[1]) < 6 and f"{6 - int(saved[1])} new, {saved[1]} resumed" not in err:
        problems.append(f"rerun did not resume the {saved[1]} saved rows: {err[-300:]}")
    return problems


def signal_trials(tmp_path, monkeypatch, capsys, n: int, seed: int) -> list[Trial]:
    site = ext.install(tmp_path / "site")
    monkeypatch.syspath_prepend(str(site))
    studies = {"run": tmp_path / "run.toml", "tune": tmp_path / "tune.toml"}
    studies["run"].write_text(RUN_STUDY)
    studies["tune"].write_text(TUNE_STUDY)
    rng = random.Random(seed)
    trials = []
    for i in range(n):
        kind, sig, anchor = ("run", "tune")[i % 2], (signal.SIGINT, signal.SIGTERM)[i // 2 % 2], \
            ("start", "manifest", "late")[i // 4 % 3]
        trials.append(Trial(kind, sig, anchor, rng.uniform(0.0, WINDOW_S[anchor]), rng.random() < 0.5,
                            kind == "run" and rng.random() < 0.5, tmp_path / f"t{i:02d}"))
    t0 = time.monotonic()
    with ThreadPoolExecutor(AT_ONCE) as pool:
        done = list(pool.map(lambda t: run_trial(t, studies[t.kind], site), trials))
    t1 = time.monotonic()
    report = []
    for t in done:
        problems = check_trial(t)
        if not problems and t.out.exists():
            problems += rerun_completes(t, studies[t.kind], capsys)
        said = next((line for line in t.err.splitlines() if STOP_LINE.match(line)), t.err.strip()[-100:])
        line = (f"{t.kind:4} {WORDS[t.sig]:7} {t.delay_s:4.2f} s after {t.anchor:8}"
                f"{' slow compile' if t.slow_compile else ''}{' slow chunk' if t.slow_chunk else ''}: exit {t.rc} "
                f"{t.exit_s:.2f} s after the signal: {said[:110]}"
                + (f"  PROBLEMS {problems}\n{t.err[-1500:]}" if problems else ""))
        report.append((line, bool(problems)))
    report.append((f"{n} trials {t1 - t0:.1f} s, the reruns {time.monotonic() - t1:.1f} s", False))
    print("\n".join(line for line, _ in report), file=sys.__stderr__)
    bad = [line for line, wrong in report if wrong]
    assert not bad, "\n".join(bad)
    return done


def test_signals_at_random_moments_stop_every_phase_at_once(tmp_path, monkeypatch, capsys):
    """22 processes (about 50 CPU seconds: on the 2-core machine 50-65 s at a load of 5-9); a process that
    finished before its moment counts as a trial too (exit 0, no stop line)."""
    trials = signal_trials(tmp_path, monkeypatch, capsys, n=22, seed=34)
    assert sum(t.signalled for t in trials) >= 18


@pytest.mark.slow
def test_signals_at_random_moments_many(tmp_path, monkeypatch, capsys):
    trials = signal_trials(tmp_path, monkeypatch, capsys, n=96, seed=int(time.time()))
    assert sum(t.signalled for t in trials) >= 80


# ---- the mechanisms, in this process ----

def _signal_later(delay_s: float, sig: int = signal.SIGINT, thread_id: int | None = None) -> None:
    """Send sig to this process (or to one of its threads: the OS may deliver a process's signal to any
    thread) after delay_s, from a timer thread."""
    import threading

    def send():
        if thread_id is None:
            os.kill(os.getpid(), sig)
        else:
            signal.pthread_kill(thread_id, sig)

    threading.Timer(delay_s, send).start()




@pytest.fixture
def handlers():
    from sweep.execute import signals

    assert signals.install()
    yield signals
    signals.uninstall()


@pytest.mark.parametrize("to_worker", [False, True])
def test_a_signal_ends_the_wait_for_a_long_call_at_once(handlers, to_worker):
    """in_thread: the call (a stand-in for XLA's compile: seconds without returning to Python in its thread)
    is left behind, the caller stops within signals.POLL_S, also when the OS gave the signal to the worker."""
    import threading

    started = threading.Event()

    def long_call():
        started.set()
        time.sleep(3.0)

    if to_worker:
        def long_call():  # noqa: F811
            _signal_later(0.2, thread_id=threading.get_ident())
            time.sleep(3.0)
    else:
        _signal_later(0.2)
    t = time.monotonic()
    with pytest.raises(handlers.Stopped):
        handlers.in_thread(long_call, "test call")
    assert time.monotonic() - t < 0.2 + handlers.POLL_S + 0.3


def test_a_launched_chunk_wait_takes_a_signal_given_to_the_computations_thread(handlers):
    """A chunk's wait (bounded by --stall-after, an hour by default) wakes for a signal the OS gave the
    computation's thread, not only when the chunk ends."""
    import threading

    from sweep.compute.batch import Launched

    def chunk():
        _signal_later(0.2, thread_id=threading.get_ident())
        time.sleep(3.0)
        return {}

    job = Launched.start(chunk, 0.0)
    t = time.monotonic()
    with pytest.raises(handlers.Stopped):
        job.wait(3600.0)
    assert time.monotonic() - t < 0.2 + handlers.POLL_S + 0.3


def test_stderr_comes_back_when_a_signal_lands_as_xla_messages_are_redirected(handlers, monkeypatch):
    """The signal arrives right as file descriptor 2 is sent to the capture file: the stop must still find
    stderr on the terminal (a SIGTERM once ended a tune with exit 143 and no line)."""
    from sweep.tune import xla_log

    real_dup2 = os.dup2
    before = os.fstat(2)

    def dup2_then_signal(a, b):
        real_dup2(a, b)
        if b == 2 and a != xla_log._redirect.get("saved"):
            signal.raise_signal(signal.SIGTERM)

    monkeypatch.setattr(xla_log.os, "dup2", dup2_then_signal)
    with pytest.raises(handlers.Stopped):
        with xla_log.XlaMessages().captured():
            time.sleep(0.05)
    after = os.fstat(2)
    assert (after.st_dev, after.st_ino) == (before.st_dev, before.st_ino)


def test_a_stop_swallowed_by_a_gc_callback_is_raised_right_after_it(handlers):
    """The handler ran inside a garbage-collector callback (JAX registers one), which swallowed its Stopped: it
    is raised again as soon as the callback has returned, not only at the next safe point (a tune's figures
    and report went on for 4 s so)."""
    import gc

    def callback(phase, info):
        if phase == "start" and not fired:
            fired.append(True)
            os.kill(os.getpid(), signal.SIGINT)
            sum(range(1000))  # bytecode inside the callback: the handler runs (and raises) here
        elif phase == "stop" and len(fired) == 1:
            fired.append(time.monotonic())  # the collection is over
    fired = []
    gc.callbacks.append(callback)
    t = time.monotonic()
    try:
        with pytest.raises(handlers.Stopped):
            gc.collect()
            while time.monotonic() - t < 3.0:  # Python code with no safe point: the figures of a tune
                sum(range(1000))
    finally:
        gc.callbacks.remove(callback)
    assert len(fired) == 2 and time.monotonic() - fired[1] < 0.2


def test_a_stop_swallowed_by_a_broad_except_is_raised_again(handlers):
    """A library that catches BaseException and goes on (no callback, no unraisable report): the stop no one
    took up is delivered again WATCH_S later."""
    _signal_later(0.1)
    t = time.monotonic()
    with pytest.raises(handlers.Stopped):
        try:
            time.sleep(1.0)
        except BaseException:  # noqa: B036  the library's
            pass
        swallowed = time.monotonic()
        while time.monotonic() - t < 3.0:
            sum(range(1000))
    assert swallowed - t < 0.5 and time.monotonic() - swallowed < handlers.WATCH_S + 0.2


def test_a_signal_of_a_finished_command_does_not_stop_later_code():
    """After a command stopped by a signal has given its handlers back, a safe point of other code (a Job's
    wait, check()) must not raise that old signal: under pytest-xdist it ended the worker of the next test
    (a KeyboardInterrupt in a test that sent no signal)."""
    from sweep.execute import signals

    assert signals.install()
    try:
        with pytest.raises(signals.Stopped):
            signal.raise_signal(signal.SIGINT)
            sum(range(1000))
    finally:
        signals.uninstall()
    signals.check()
    assert signals.Job(lambda: 7, "after the command").wait() == 7
