"""Fault injection: kills at every write step and at random points, a concurrent run, damaged, missing and
foreign parts, a damaged manifest, a full disk, read-only folders. Each test asserts the exact outcome: the
final tables equal an uninterrupted run's, or a one-paragraph error (exit 2) and nothing lost."""
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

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


def run_cli(capsys, *args):
    rc = main([str(a) for a in args])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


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
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from sweep.store import Store; "
                               f"Store({str(out)!r}).lock(); print('locked', flush=True); time.sleep(600)"],
                              cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        rc, _, err = run_cli(capsys, "run", path, "--out", out, "--no-progress")
        assert rc == 2 and "Traceback" not in err and err.count("\n") == 1
        assert f"in use by another sweep run (PID {holder.pid}, started 20" in err
        assert sorted(p.name for p in out.iterdir()) == [".lock"], "nothing written by the refused run"
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    rc, _, err = run_cli(capsys, "run", path, "--out", out, "--chunk", "2", "--no-progress")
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
    rc, shown, err = run_cli(capsys, "show", out)
    assert rc == 0 and "Traceback" not in err
    if "no chunk of this plan" in expected:
        assert "rows 12 of 12 (verified)" in shown  # a part the manifest does not list is never read
    else:
        chunk = expected.split(":")[0]
        assert "damaged   1 chunks fail verification" in shown and chunk in shown
        assert "rows 12 of 12" not in shown or "traces" in expected
    rc, _, err = run_cli(capsys, "run", path, "--out", out, "--no-progress")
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
        rc, _, err = run_cli(capsys, *args)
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
    rc, _, err = run_cli(capsys, "run", path, "--out", out, "--chunk", "2", "--no-progress")
    store_faults.install(monkeypatch.setattr, None)
    assert filled and rc == 2 and "Traceback" not in err and err.count("\n") == 1, err
    assert "the disk is full" in err and "4 of 12 rows are saved" in err and "rerun the same command" in err
    assert not [p for p in out.rglob("*") if "sweep-tmp-" in p.name]
    assert len(sweep.load(out)) == 4
    filled[0].unlink()
    rc, _, err = run_cli(capsys, "run", path, "--out", out, "--no-progress")
    assert rc == 0, err
    same_as_reference(out, reference)


def test_disk_full_at_the_first_manifest_write_leaves_nothing_and_a_rerun_starts(reference, tmp_path, tmpfs,
                                                                                 capsys):
    disk = tmpfs(tmp_path / "disk", "12m")
    path, out = copy_study(reference, tmp_path), disk / "results" / "out"
    filler = fill(disk, leave_pages=1)  # room for the lock file's page, not for the manifest
    rc, _, err = run_cli(capsys, "run", path, "--out", out, "--chunk", "2", "--no-progress")
    assert rc == 2 and "the disk is full" in err and "manifest.json" in err and "Traceback" not in err, err
    assert sorted(p.name for p in disk.iterdir()) == ["filler"], "no folder, lock or temporary file left"
    filler.unlink()
    rc, _, err = run_cli(capsys, "run", path, "--out", out, "--chunk", "2", "--no-progress")
    assert rc == 0, err
    same_as_reference(out, reference)


def test_read_only_output_folder_and_parent(reference, tmp_path, tmpfs, capsys):
    path = copy_study(reference, tmp_path)
    ro_out = tmpfs(tmp_path / "parent" / "out", "1m", ro=True)  # a read-only folder in a writable parent
    rc, _, err = run_cli(capsys, "run", path, "--out", ro_out, "--no-progress")
    assert rc == 2 and "is not writable" in err and "Traceback" not in err and err.count("\n") == 1, err
    ro_parent = tmpfs(tmp_path / "roparent", "1m", ro=True)
    rc, _, err = run_cli(capsys, "run", path, "--out", ro_parent / "new", "--no-progress")
    assert rc == 2 and "is not writable" in err and "Traceback" not in err, err
    # a finished run on a file system remounted read-only: show still reads it, a rerun says why it cannot
    disk = tmpfs(tmp_path / "disk", "12m")
    sweep.run(path, out=disk / "out", chunk=2, progress=False)
    subprocess.run(["mount", "-o", "remount,ro", str(disk)], check=True)
    capsys.readouterr()
    rc, shown, err = run_cli(capsys, "show", disk / "out")
    assert rc == 0 and "rows 12 of 12 (verified)" in shown, err
    rc, _, err = run_cli(capsys, "run", path, "--out", disk / "out", "--no-progress")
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
