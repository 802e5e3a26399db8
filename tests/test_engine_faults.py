"""Fault injection: kills at every write step and at random points, a concurrent run, damaged, missing and
foreign parts, a damaged manifest, a full disk, read-only folders. Each test asserts the exact outcome: the
final tables equal an uninterrupted run's, or a one-paragraph error (exit 2) and nothing lost."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cli_run import cli
import store_faults
import sweep
from sweep.cli import main

ROOT = Path(__file__).resolve().parents[1]
STUDY = """
model = "oscillator"
name = "faults"
[fixed]
duration_s = 2.0
[grid]
zeta = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
n_steps = [50, 60]
[output]
traces = 5
"""
N_ROWS, N_CHUNKS = 12, 6  # 2 buckets of 6 rows, chunk 2


class Killed(BaseException):
    """Stands in for SIGKILL: not an Exception, so no cleanup code of the engine catches it."""


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("ref")
    (d / "s.toml").write_text(STUDY)
    df = sweep.run(d / "s.toml", out=d / "out", chunk=2, progress=False)
    return d / "s.toml", df, sweep.load_traces(d / "out")


def same_as_reference(out: Path, reference) -> None:
    _, ref, ref_tr = reference
    pd.testing.assert_frame_equal(sweep.load(out), ref)
    pd.testing.assert_frame_equal(sweep.load_traces(out), ref_tr)
    m = json.loads((out / "manifest.json").read_text())
    assert all(c["state"] == "done" for c in m["chunks"].values()) and len(m["chunks"]) == N_CHUNKS
    leftovers = [p for p in out.rglob("*") if "sweep-tmp-" in p.name]
    assert not leftovers, leftovers
    assert sorted(p.name for p in (out / "metrics").iterdir()) == sorted(
        f"part-{n}.parquet" for n in m["chunks"])


def kill_at(monkeypatch, when):
    """Raise Killed at the first hook call for which when(point, name, count) is true."""
    calls = []

    def hook(point, name):
        calls.append((point, name))
        if when(point, name, len(calls)):
            raise Killed(f"{point} {name}")
    store_faults.install(monkeypatch.setattr, hook)
    return calls


def copy_study(reference, tmp_path) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(STUDY)
    return path


# ---- kills ----
@pytest.mark.parametrize("point, target", [
    ("tmp-written", "traces/part-b000-c00000.parquet"),   # the first part: written, not renamed
    ("tmp-written", "metrics/part-b000-c00001.parquet"),  # its traces part is in place already
    ("renamed", "traces/part-b001-c00000.parquet"),       # traces in place, metrics not written
    ("renamed", "metrics/part-b000-c00001.parquet"),      # both in place, manifest not updated
    ("manifest", "b001-c00002"),                          # the last chunk, before its manifest entry
    ("tmp-written", "manifest.json"),                     # during a manifest update
])
def test_kill_at_a_write_step_then_resume(reference, tmp_path, monkeypatch, point, target):
    path, out = copy_study(reference, tmp_path), tmp_path / "out"
    kill_at(monkeypatch, lambda p, n, k: p == point and n == target and k > 2)
    with pytest.raises(Killed):
        sweep.run(path, out=out, chunk=2, progress=False)
    store_faults.install(monkeypatch.setattr, None)
    sweep.run(path, out=out, progress=False)
    same_as_reference(out, reference)


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_kill_at_random_points_twice_then_resume(reference, tmp_path, monkeypatch, seed):
    path, out = copy_study(reference, tmp_path), tmp_path / "out"
    rng = np.random.default_rng(seed)
    for _ in range(2):  # two kills in a row, the second during the resume of the first
        k_kill = int(rng.integers(1, 30))
        kill_at(monkeypatch, lambda p, n, k: k == k_kill)
        try:
            sweep.run(path, out=out, chunk=2, progress=False)
        except Killed:
            pass
    store_faults.install(monkeypatch.setattr, None)
    sweep.run(path, out=out, progress=False)
    same_as_reference(out, reference)


# ---- concurrent runs ----
def test_a_second_run_on_a_locked_folder_is_refused_and_a_dead_holder_is_taken_over(reference, tmp_path,
                                                                                    capsys):
    path, out = copy_study(reference, tmp_path), tmp_path / "out"
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from sweep.store.folder import Store; "
                               f"Store({str(out)!r}).lock(); print('locked', flush=True); time.sleep(600)"],
                              cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        rc, _, err = cli(capsys, "run", path, "--out", out, "--no-progress")
        assert rc == 2 and "Traceback" not in err and err.count("\n") == 1
        assert f"in use by another sweep run (PID {holder.pid}, started 20" in err
        assert sorted(p.name for p in out.iterdir()) == [".lock"], "nothing written by the refused run"
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    rc, _, err = cli(capsys, "run", path, "--out", out, "--chunk", "2", "--no-progress")
    assert rc == 0, err
    same_as_reference(out, reference)


# ---- damaged, missing, foreign parts ----
def finished_run(reference, tmp_path) -> tuple[Path, Path]:
    path, out = copy_study(reference, tmp_path), tmp_path / "out"
    sweep.run(path, out=out, chunk=2, progress=False)
    return path, out


def damage_traces_deleted(out):
    (out / "traces" / "part-b000-c00001.parquet").unlink()
    return "b000-c00001: traces part missing"


def damage_metrics_swapped(out):
    shutil.copy(out / "metrics" / "part-b000-c00002.parquet", out / "metrics" / "part-b000-c00001.parquet")
    return "b000-c00001: metrics part altered or truncated"


def damage_metrics_truncated(out):
    p = out / "metrics" / "part-b001-c00002.parquet"
    p.write_bytes(p.read_bytes()[:100])
    return "b001-c00002: metrics part altered or truncated"


def damage_stray_part(out):
    shutil.copy(out / "metrics" / "part-b000-c00000.parquet", out / "metrics" / "part-b000-c00099.parquet")
    return "metrics/part-b000-c00099.parquet: belongs to no chunk of this plan, removed"


@pytest.mark.parametrize("damage", [damage_traces_deleted, damage_metrics_swapped, damage_metrics_truncated,
                                    damage_stray_part])
def test_damaged_parts_are_reported_by_show_and_recomputed_by_run(reference, tmp_path, capsys, damage):
    path, out = finished_run(reference, tmp_path)
    expected = damage(out)
    capsys.readouterr()
    rc, shown, err = cli(capsys, "show", out)
    assert rc == 0 and "Traceback" not in err
    if "no chunk of this plan" in expected:
        assert "rows 12 of 12 (verified)" in shown  # a part the manifest does not list is never read
    else:
        chunk = expected.split(":")[0]
        assert "damaged   1 chunks fail verification" in shown and chunk in shown
        assert "rows 12 of 12" not in shown or "traces" in expected
    rc, _, err = cli(capsys, "run", path, "--out", out, "--no-progress")
    assert rc == 0, err
    assert f"sweep: repaired {expected}" in err, err
    same_as_reference(out, reference)
    m = json.loads((out / "manifest.json").read_text())
    assert m["runs"][-1]["repairs"] and m["runs"][-1]["repairs"][0].startswith(expected.split(" altered")[0])


def test_a_foreign_part_renamed_into_place_before_the_manifest_update_is_recomputed(reference, tmp_path,
                                                                                    monkeypatch, capsys):
    """A part a kill left unrecorded is adopted only if its rows are exactly the chunk's configurations."""
    path, out = copy_study(reference, tmp_path), tmp_path / "out"
    kill_at(monkeypatch, lambda p, n, k: p == "renamed" and n == "metrics/part-b000-c00002.parquet")
    with pytest.raises(Killed):
        sweep.run(path, out=out, chunk=2, progress=False)
    store_faults.install(monkeypatch.setattr, None)
    shutil.copy(out / "metrics" / "part-b000-c00000.parquet", out / "metrics" / "part-b000-c00002.parquet")
    sweep.run(path, out=out, progress=False)
    assert "repaired b000-c00002: metrics part holds other configurations than this chunk's" in \
        capsys.readouterr().err
    same_as_reference(out, reference)


@pytest.mark.parametrize("text", ["[]", '{"format": 2, "kind": "sweep"', '{"format": 2, "kind": "sweep"}', ""])
def test_damaged_manifest_is_a_clear_error_even_with_force(reference, tmp_path, capsys, text):
    """A manifest the engine cannot read as its own is no proof that the files beside it are the engine's:
    run (with or without --force), show and load refuse, name the folder, suggest no --force and delete
    nothing."""
    path, out = finished_run(reference, tmp_path)
    (out / "manifest.json").write_text(text)
    before = sorted(str(p.relative_to(out)) for p in out.rglob("*"))
    capsys.readouterr()
    for args in (("run", path, "--out", out, "--no-progress"), ("run", path, "--out", out, "--force"),
                 ("show", out)):
        rc, _, err = cli(capsys, *args)
        assert rc == 2 and "Traceback" not in err and err.count("\n") == 1, err
        assert f"{str(out / 'manifest.json')!r} is not a manifest this engine can read" in err, err
        assert "--force" not in err and "choose another --out" in err, err
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*")) == before, "nothing deleted"
    with pytest.raises(sweep.InputError, match="not a manifest this engine can read"):
        sweep.load(out)


# ---- full disk, read-only folders (small tmpfs mounts; needs root and mount permission) ----
@pytest.fixture
def tmpfs(tmp_path):
    mounted = []

    def mount(path: Path, size: str = "2m", ro: bool = False) -> Path:
        path.mkdir(parents=True, exist_ok=True)
        opts = f"size={size}" + (",ro" if ro else "")
        p = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)], capture_output=True,
                           text=True)
        if p.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here ({p.stderr.strip() or 'mount failed'}); needs root with "
                        f"mount permission")
        mounted.append(path)
        return path

    yield mount
    for path in reversed(mounted):
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def fill(disk: Path, leave_pages: int = 0) -> Path:
    """Fill a tmpfs to the last byte, then free `leave_pages` pages of 4 KiB."""
    spare = disk / "spare"
    spare.write_bytes(b"s" * 4096 * leave_pages)
    filler = disk / "filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT)
    try:
        for block in (65536, 1):
            while True:
                try:
                    os.write(fd, b"f" * block)
                except OSError:
                    break
    finally:
        os.close(fd)
    spare.unlink()
    return filler


def test_disk_full_mid_run_keeps_the_saved_rows_and_resumes_once_space_is_back(reference, tmp_path, tmpfs,
                                                                               monkeypatch, capsys):
    disk = tmpfs(tmp_path / "disk", "12m")  # room for the parts and the report (~5 MB: plotly.js)
    path, out = copy_study(reference, tmp_path), disk / "out"
    filled = []

    def hook(point, name):
        if point == "renamed" and name == "manifest.json" and not filled and (out / "metrics").exists() and \
                len(list((out / "metrics").iterdir())) == 2:
            filled.append(fill(disk))
    store_faults.install(monkeypatch.setattr, hook)
    rc, _, err = cli(capsys, "run", path, "--out", out, "--chunk", "2", "--no-progress")
    store_faults.install(monkeypatch.setattr, None)
    assert filled and rc == 2 and "Traceback" not in err and err.count("\n") == 1, err
    assert "the disk is full" in err and "4 of 12 rows are saved" in err and "rerun the same command" in err
    assert not [p for p in out.rglob("*") if "sweep-tmp-" in p.name]
    assert len(sweep.load(out)) == 4
    filled[0].unlink()
    rc, _, err = cli(capsys, "run", path, "--out", out, "--no-progress")
    assert rc == 0, err
    same_as_reference(out, reference)


def test_disk_full_at_the_first_manifest_write_leaves_nothing_and_a_rerun_starts(reference, tmp_path, tmpfs,
                                                                                 capsys):
    disk = tmpfs(tmp_path / "disk", "12m")
    path, out = copy_study(reference, tmp_path), disk / "results" / "out"
    filler = fill(disk, leave_pages=1)  # room for the lock file's page, not for the manifest
    rc, _, err = cli(capsys, "run", path, "--out", out, "--chunk", "2", "--no-progress")
    assert rc == 2 and "the disk is full" in err and "manifest.json" in err and "Traceback" not in err, err
    assert sorted(p.name for p in disk.iterdir()) == ["filler"], "no folder, lock or temporary file left"
    filler.unlink()
    rc, _, err = cli(capsys, "run", path, "--out", out, "--chunk", "2", "--no-progress")
    assert rc == 0, err
    same_as_reference(out, reference)


def test_read_only_output_folder_and_parent(reference, tmp_path, tmpfs, capsys):
    path = copy_study(reference, tmp_path)
    ro_out = tmpfs(tmp_path / "parent" / "out", "1m", ro=True)  # a read-only folder in a writable parent
    rc, _, err = cli(capsys, "run", path, "--out", ro_out, "--no-progress")
    assert rc == 2 and "is not writable" in err and "Traceback" not in err and err.count("\n") == 1, err
    ro_parent = tmpfs(tmp_path / "roparent", "1m", ro=True)
    rc, _, err = cli(capsys, "run", path, "--out", ro_parent / "new", "--no-progress")
    assert rc == 2 and "is not writable" in err and "Traceback" not in err, err
    # a finished run on a file system remounted read-only: show still reads it, a rerun says why it cannot
    disk = tmpfs(tmp_path / "disk", "12m")
    sweep.run(path, out=disk / "out", chunk=2, progress=False)
    subprocess.run(["mount", "-o", "remount,ro", str(disk)], check=True)
    capsys.readouterr()
    rc, shown, err = cli(capsys, "show", disk / "out")
    assert rc == 0 and "rows 12 of 12 (verified)" in shown, err
    rc, _, err = cli(capsys, "run", path, "--out", disk / "out", "--no-progress")
    assert rc == 2 and "is not writable" in err, err
    pd.testing.assert_frame_equal(sweep.load(disk / "out"), reference[1])


def test_sigkill_of_a_real_process_mid_write_resumes(reference, tmp_path):
    """The one fault the in-process hooks cannot stand in for: the kernel killing the process (no Python
    unwinding at all), here with the kill landing inside a part write (a stop signal held it there)."""
    path, out = copy_study(reference, tmp_path), tmp_path / "out"
    script = (f"import os, signal, sys\nsys.path.insert(0, {str(ROOT / 'tests')!r})\n"
              "import store_faults, sweep\n"
              "def hook(point, name):\n"
              "    if point == 'tmp-written' and name == 'metrics/part-b001-c00001.parquet':\n"
              "        print('paused', flush=True); os.kill(os.getpid(), signal.SIGSTOP)\n"
              "store_faults.install(setattr, hook)\n"
              f"sweep.run({str(path)!r}, out={str(out)!r}, chunk=2, progress=False)\n")
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    p = subprocess.Popen([sys.executable, "-c", script], cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "paused"
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert list((out / "metrics").glob(".part-b001-c00001.parquet.sweep-tmp-*")), "killed between write and rename"
    sweep.run(path, out=out, progress=False)
    same_as_reference(out, reference)


# ---- the engine's own code, parts copied from another study (issue 23, item 3) ----
def test_a_change_to_the_engines_compute_code_refuses_the_resume(reference, tmp_path, monkeypatch, capsys):
    """A partial run, then an edit of the runner's arithmetic: the resume is refused (exit 2, naming the
    engine's compute code), so no table mixes rows of two computations."""
    import sweep.store.provenance as prov

    path, out = copy_study(reference, tmp_path), tmp_path / "out"
    kill_at(monkeypatch, lambda p, n, k: p == "manifest" and n == "b000-c00001")
    with pytest.raises(Killed):
        sweep.run(path, out=out, chunk=2, progress=False)
    store_faults.install(monkeypatch.setattr, None)
    edited = tmp_path / "engine" / "sweep"
    shutil.copytree(prov.ENGINE, edited, ignore=shutil.ignore_patterns("__pycache__"))
    runner = edited / "compute" / "runner.py"
    text = runner.read_text()
    assert "arr = arr.astype(np.float64)" in text
    runner.write_text(text.replace("arr = arr.astype(np.float64)", "arr = arr.astype(np.float64) * 1.0001"))
    monkeypatch.setattr(prov, "ENGINE", edited)
    rc, _, err = cli(capsys, "run", path, "--out", out, "--no-progress")
    assert rc == 2 and "Traceback" not in err and err.count("\n") == 1, err
    assert "rows computed under other code" in err and "the engine's compute code (sweep/model.py, " \
        "sweep/compute/*.py, sweep/execute/*.py, sweep/input/*.py, sweep/store/*.py, sweep/__init__.py, " \
        "sweep/api.py" in err, err
    assert len(sweep.load(out)) == 2


def test_show_and_load_refuse_a_part_copied_in_with_its_manifest_entry_from_another_study(reference, tmp_path,
                                                                                         capsys):
    """The part verifies by its sha256 (its entry came along), but its rows are another study's: show says
    damaged, load leaves it out, run recomputes it."""
    path, out = finished_run(reference, tmp_path)
    other_path = tmp_path / "other.toml"
    other_path.write_text(STUDY.replace("0.5]", "0.6]"))
    other = tmp_path / "other"
    sweep.run(other_path, out=other, chunk=2, progress=False, figures=False)
    name = "b000-c00002"
    for kind in ("metrics", "traces"):
        if (other / kind / f"part-{name}.parquet").exists():
            shutil.copy(other / kind / f"part-{name}.parquet", out / kind / f"part-{name}.parquet")
    m, theirs = (json.loads((d / "manifest.json").read_text()) for d in (out, other))
    m["chunks"][name] = theirs["chunks"][name]
    (out / "manifest.json").write_text(json.dumps(m))
    capsys.readouterr()
    rc, shown, err = cli(capsys, "show", out)
    assert rc == 0 and "damaged   1 chunks fail verification" in shown and name in shown, shown
    assert "foreign rows" in shown and "rows 10 of 12" in shown, shown
    with pytest.warns(UserWarning, match=f"{name}: metrics part holds other configurations"):
        assert 0.6 not in sweep.load(out)["zeta"].tolist()
    rc, _, err = cli(capsys, "run", path, "--out", out, "--no-progress")
    assert rc == 0 and f"repaired {name}" in err, err
    same_as_reference(out, reference)


# ---- figures and the report are steps of the run (issue 23, item 5; issue 22, item 3) ----
FIG_STUDY = STUDY.replace('name = "faults"', 'name = "faults"\nfigures = "response"')


def test_figures_and_report_a_stopped_or_failed_run_left_undone_are_drawn_by_the_next_run(reference, tmp_path,
                                                                                         monkeypatch, capsys):
    import errno

    import sweep.figstyle as figstyle

    path, out = tmp_path / "s.toml", tmp_path / "out"
    path.write_text(FIG_STUDY)
    real_save = figstyle.save

    def full_disk(fig, p, **kw):
        raise OSError(errno.ENOSPC, "No space left on device", str(p))
    monkeypatch.setattr(figstyle, "save", full_disk)
    rc, _, err = cli(capsys, "run", path, "--out", out, "--chunk", "2", "--no-progress")
    assert rc == 2 and "the disk is full" in err and "12 of 12 rows are saved" in err, err
    assert "rerun the same command to make the figures and the report" in err and err.count("\n") == 1, err
    monkeypatch.setattr(figstyle, "save", real_save)
    rc, _, err = cli(capsys, "run", path, "--out", out, "--no-progress")
    assert rc == 0 and "made the figures and the report, which an earlier run left undone" in err, err
    assert (out / "figures" / "response.png").stat().st_size > 5000 and (out / "report.html").is_file()
    same_as_reference(out, reference)
    rc, _, err = cli(capsys, "run", path, "--out", out, "--no-progress")
    assert rc == 0 and "nothing to compute" in err, err


# ---- Ctrl-C and SIGTERM in every phase (issue 22, item 3) ----
def _signal_at(monkeypatch, phase: str, sig: int) -> None:
    """Send sig to this process at the first moment of `phase`; Python runs the CLI's handler right after."""
    import sweep.api as api
    import sweep.compute.batch as batch
    import sweep.execute.plan as plan
    import sweep.figstyle as figstyle
    import sweep.report.page as report

    sent = []

    def send():
        if not sent:
            sent.append(sig)
            os.kill(os.getpid(), sig)

    def before(obj, name):
        real = getattr(obj, name)

        def wrapper(*a, **kw):
            send()
            return real(*a, **kw)
        monkeypatch.setattr(obj, name, wrapper)

    if phase == "compile":
        batch.forget_programs()  # a program kept from an earlier run would not compile: nothing to stop
    if phase == "compute":
        store_faults.install(monkeypatch.setattr, lambda p, n: send() if (p, n) == ("manifest", "b000-c00001")
                             else None)
    else:
        before(*{"planning": (plan, "make_buckets"), "compile": (batch.BatchedProgram, "_compile"),
                 "after the last chunk": (api, "finish"), "figures": (figstyle, "save"),
                 "report": (report, "build_html")}[phase])


SAVED = {"planning": "before the run started: no row was computed or written",
         "compile": "; 0 of 12 rows are saved in",
         "compute": "; 2 of 12 rows are saved in",
         "after the last chunk": "after the last chunk; all 12 rows are saved in",
         "figures": "while drawing the figures; all 12 rows are saved in",
         "report": "while writing the report; all 12 rows are saved in"}
LEFT = {"after the last chunk": "the figures and the report are not made yet: rerun the same command to make them",
        "figures": "the figures and the report are not made yet: rerun the same command to make them",
        "report": "the report is not made yet: rerun the same command to make it"}
SIGNALS = {signal.SIGINT: (130, "Ctrl-C"), signal.SIGTERM: (143, "SIGTERM")}


def _phase_cases():
    """Each phase once with one signal (alternating); every phase with both signals, 10 times, under slow."""
    for i, phase in enumerate(SAVED):
        for sig in SIGNALS:
            if sig == (signal.SIGINT, signal.SIGTERM)[i % 2]:
                yield pytest.param(phase, sig, 1, id=f"{phase}-{sig.name}")
            yield pytest.param(phase, sig, 10, id=f"{phase}-{sig.name}-x10", marks=pytest.mark.slow)


@pytest.mark.parametrize("phase, sig, reps", list(_phase_cases()))
def test_a_signal_in_every_phase_ends_with_one_truthful_line_and_the_next_run_completes(
        reference, tmp_path, monkeypatch, capsys, phase, sig, reps):
    """Ctrl-C / SIGTERM at planning, compile, compute, after the last chunk, while drawing the figures and
    while writing the report: exit 130 / 143, one line saying what is saved and what is left, no traceback;
    the next run completes the table (identical to an uninterrupted run's) and makes what was left undone.
    By default each phase runs once with one of the two signals; the slow marker runs both, 10 times each."""
    path = tmp_path / "s.toml"
    path.write_text(FIG_STUDY)
    code, word = SIGNALS[sig]
    drawn = phase in LEFT
    handlers = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)  # the default, or SIG_IGN
    # where the test process was started in the background by a shell without job control
    opts = [] if drawn else ["--no-figures", "--no-report"]
    for rep in range(reps):
        out = tmp_path / f"out{rep}"
        with monkeypatch.context() as mp:
            _signal_at(mp, phase, sig)
            rc, _, err = cli(capsys, "run", path, "--out", out, "--chunk", "2", "--no-progress", *opts)
        store_faults.install(monkeypatch.setattr, None)
        assert rc == code and err.count("\n") == 1 and "Traceback" not in err, err
        assert err.startswith(f"sweep: stopped by {word}") and SAVED[phase] in err, err
        assert LEFT.get(phase, "rerun the same command to") in err, err
        rc, _, err = cli(capsys, "run", path, "--out", out, "--chunk", "2", "--no-progress", *opts)
        assert rc == 0, err
        same_as_reference(out, reference)
        if drawn:
            assert (out / "figures" / "response.png").is_file() and (out / "report.html").is_file()
        if phase in ("figures", "report"):
            assert "which an earlier run left undone" in err, err
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == handlers, \
        "the handlers are given back"


def test_a_signal_swallowed_by_a_garbage_collector_callback_still_stops_the_run(reference, tmp_path,
                                                                               monkeypatch, capsys):
    """The race of JAX's `_xla_gc_callback`: Ctrl-C handled while a gc callback runs is ignored by the
    collector; the run must stop anyway (at its next safe point), quietly, with exit 130."""
    import gc

    path, out = copy_study(reference, tmp_path), tmp_path / "out"

    def callback(phase, info):
        if phase == "start" and fired == [True]:
            fired.append(True)
            os.kill(os.getpid(), signal.SIGINT)
            sum(range(1000))  # bytecode inside the callback: the handler runs (and raises) here
    fired = []

    def hook(point, name):
        if (point, name) == ("manifest", "b000-c00000") and not fired:
            fired.append(True)
            gc.callbacks.append(callback)
            gc.collect()
            gc.callbacks.remove(callback)
    store_faults.install(monkeypatch.setattr, hook)
    rc, _, err = cli(capsys, "run", path, "--out", out, "--chunk", "2", "--no-progress", "--no-report")
    store_faults.install(monkeypatch.setattr, None)
    assert len(fired) == 2, "the signal was handled inside the callback"
    assert rc == 130 and err.count("\n") == 1 and "Exception ignored" not in err, err
    assert "sweep: stopped by Ctrl-C; 2 of 12 rows are saved in" in err, err


PAUSE_AT_IMPORT = """
import os, signal, sys
class Pause:
    def find_spec(self, name, path=None, target=None):
        if name == "numpy":
            sys.meta_path.remove(self)
            print("importing", flush=True)
            os.kill(os.getpid(), signal.SIGSTOP)
        return None
sys.meta_path.insert(0, Pause())
from sweep.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _state(pid: int) -> str:
    """The process's state letter (/proc/PID/stat: R running, S sleeping, T stopped, ...)."""
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]


@pytest.mark.parametrize("sig", list(SIGNALS))
def test_a_signal_during_the_imports_ends_with_one_line(reference, tmp_path, sig):
    """The CLI takes over the signals before its heavy imports: a process held at its first `import numpy`
    and signalled there says it stopped before the run started (exit 130 / 143), without a traceback."""
    path, out = copy_study(reference, tmp_path), tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-c", PAUSE_AT_IMPORT, "run", str(path), "--out", str(out),
                          "--no-progress"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "importing"
    while _state(p.pid) != "T":  # it has stopped itself (a SIGCONT before that would be lost)
        time.sleep(0.005)
    p.send_signal(sig)
    p.send_signal(signal.SIGCONT)
    _, err = p.communicate(timeout=120)
    code, word = SIGNALS[sig]
    assert p.returncode == code and err == f"sweep: stopped by {word} before the run started: no row was " \
        f"computed or written; rerun the same command to start\n", err
    assert not out.exists()


@pytest.mark.slow
@pytest.mark.parametrize("sig", list(SIGNALS))
def test_signals_at_random_moments_of_a_real_run(reference, tmp_path, sig):
    """10 real processes per signal, each signalled at a random moment from its start to its end (imports,
    planning, compile, compute, figures, report): every one ends with exit 0 (signalled too late) or 130 /
    143 and one line, and a rerun completes the identical table."""
    rng = np.random.default_rng(sig)
    path = tmp_path / "s.toml"
    path.write_text(FIG_STUDY)
    code, _ = SIGNALS[sig]
    cmd = [sys.executable, "-m", "sweep.cli", "run", str(path), "--chunk", "2", "--no-progress"]

    t0 = time.perf_counter()
    subprocess.run(cmd + ["--out", str(tmp_path / "timing")], cwd=ROOT, capture_output=True, check=True)
    whole = time.perf_counter() - t0
    for rep in range(10):
        out = tmp_path / f"out{rep}"
        p = subprocess.Popen(cmd + ["--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
        time.sleep(float(rng.uniform(0, whole)))
        p.send_signal(sig)
        _, err = p.communicate(timeout=300)
        assert p.returncode in (0, code) and "Traceback" not in err and "Exception ignored" not in err, err
        if p.returncode == code:
            assert err.count("\n") == 1, err
        assert main(["run", str(path), "--out", str(out), "--chunk", "2", "--no-progress"]) == 0
        same_as_reference(out, reference)
