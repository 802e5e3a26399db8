"""A signal while a command imports its modules: the command stops within REACT_S with its one line and exit
130 / 143, never an abort. A compiled extension module's initialisation calls back into Python (jaxlib's MLIR
bindings build enums at import); an exception raised there unwinds C++ that does not expect one and the process
aborts (exit -6, a traceback from inside the import). The signal is sent by the process itself at a chosen
import (tests/signal_at_import.py), in whichever thread imports.
"""
from __future__ import annotations

import random
import re
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

import external_model as ext
from test_signals_any_phase import REACT_S, RUN_STUDY, STOP_LINE, TEARDOWN_S, TUNE_STUDY, child_env

ROOT = Path(__file__).resolve().parents[1]
WRAPPER = Path(__file__).with_name("signal_at_import.py")
MLIR = "jaxlib.mlir._mlir_libs._mlir"  # a nanobind module whose initialisation runs Python (enums)
EXIT = {"SIGINT": 130, "SIGTERM": 143}
WORD = {"SIGINT": "Ctrl-C", "SIGTERM": "SIGTERM"}


@pytest.fixture(scope="module")
def studies(tmp_path_factory):
    folder = tmp_path_factory.mktemp("signal_imports")
    site = ext.install(folder / "site")
    (folder / "run.toml").write_text(RUN_STUDY)
    (folder / "tune.toml").write_text(TUNE_STUDY)
    return folder, site


def launch(folder: Path, site: Path, kind: str, when: str, sig: str, tag: str) -> dict:
    out = folder / f"out-{tag}"
    cmd = [sys.executable, str(WRAPPER), when, sig, "--", kind, str(folder / f"{kind}.toml"), "--out", str(out),
           "--no-progress", "--no-figures", "--no-report"]
    p = subprocess.run(cmd, cwd=ROOT, env=child_env(site, False, False), capture_output=True, text=True,
                       timeout=300)
    ended = time.monotonic()
    sent = re.search(r"^sent ([0-9.]+)$", p.stderr, re.M)
    return {"kind": kind, "when": when, "sig": sig, "rc": p.returncode, "err": p.stderr,
            "after_s": ended - float(sent[1]) if sent else None}


def problems(t: dict) -> list[str]:
    wrong = []
    if t["after_s"] is None:
        return [f"the signal was not sent (no import {t['when']!r}): exit {t['rc']}"]
    for bad in ("Traceback", "FATAL", "terminate called", "Exception ignored"):
        if bad in t["err"]:
            wrong.append(f"{bad!r} in stderr")
    if t["rc"] != EXIT[t["sig"]]:
        wrong.append(f"exit {t['rc']}, not {EXIT[t['sig']]}")
    said = [line for line in t["err"].splitlines() if STOP_LINE.match(line)]
    if len(said) != 1 or WORD[t["sig"]] not in said[0]:
        wrong.append(f"stop lines {said}")
    if t["after_s"] > REACT_S + TEARDOWN_S:
        wrong.append(f"{t['after_s']:.2f} s from the signal to the exit")
    return wrong


def report(trials: list[dict]) -> None:
    lines = [f"{t['kind']:4} {t['sig']:7} at {t['when']:40}: exit {t['rc']}"
             + (f" {t['after_s']:.2f} s after the signal" if t["after_s"] is not None else "")
             + (f"  PROBLEMS {problems(t)}\n{t['err'][-1500:]}" if problems(t) else "") for t in trials]
    print("\n".join(lines), file=sys.__stderr__)
    assert not any(problems(t) for t in trials), "\n".join(line for line in lines if "PROBLEMS" in line)


def test_a_signal_while_an_extension_initialises_stops_the_command_cleanly(studies):
    """Before the fix both aborted (exit -6) at every one of these moments."""
    folder, site = studies
    cases = [("run", f"extension:{MLIR}:2", "SIGINT"), ("tune", f"extension:{MLIR}:40", "SIGTERM")]
    with ThreadPoolExecutor(2) as pool:
        trials = list(pool.map(lambda c: launch(folder, site, *c, tag=f"ext-{c[0]}"), cases))
    report(trials)


def _import_counts(folder: Path, site: Path) -> dict:
    counts = {}
    for kind in ("run", "tune"):
        t = launch(folder, site, kind, "import:0", "SIGTERM", tag=f"count-{kind}")
        assert t["rc"] == 0, t["err"][-2000:]
        counts[kind] = int(re.search(r"^imports (\d+)$", t["err"], re.M)[1])
    return counts


def random_import_trials(studies, n: int, seed: int) -> list[dict]:
    folder, site = studies
    counts = _import_counts(folder, site)
    rng = random.Random(seed)
    cases = [(kind, f"import:{rng.randint(1, counts[kind])}", ("SIGINT", "SIGTERM")[i // 2 % 2])
             for i, kind in enumerate(["run", "tune"] * (n // 2))]
    with ThreadPoolExecutor(2) as pool:
        trials = list(pool.map(lambda ic: launch(folder, site, *ic[1], tag=f"r{ic[0]}"), enumerate(cases)))
    report(trials)
    return trials


def test_signals_at_random_imports_stop_the_command_cleanly(studies):
    random_import_trials(studies, n=6, seed=36)


@pytest.mark.slow
def test_signals_at_random_imports_many(studies):
    random_import_trials(studies, n=40, seed=int(time.time()))


GUARD = f"""
import sys, time
sys.path.insert(0, {str(WRAPPER.parent)!r})
import signal_at_import as s
from sweep.execute import signals
signals.install()
sys.addaudithook(s.in_extension({MLIR!r}, 40, 15))
try:
    import jax
    time.sleep(2)
    print("no stop")
except signals.Stopped as e:
    print("stopped by", e.name, "after the import:", {MLIR!r} in sys.modules and "jax.numpy" in sys.modules)
"""


def test_a_signal_inside_an_import_of_the_main_thread_is_raised_once_the_import_is_over():
    p = subprocess.run([sys.executable, "-c", GUARD], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0 and "Traceback" not in p.stderr, p.stderr[-2000:]
    assert p.stdout.strip() == "stopped by SIGTERM after the import: True", (p.stdout, p.stderr[-1000:])

