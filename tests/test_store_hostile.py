"""The storage layer against a hostile folder (the probe's classes): files the engine did not write (a user's
file named like a part, figures an edited manifest lists, a tune's names in a folder without a manifest), links
planted before and during a run (hard and symbolic, at run.log, a figure, metrics/ or traces/ swapped for a
link or another directory mid-run), special files (a FIFO or /dev/zero as manifest.json or a part) and huge
values (--chunk, a dotted key of 80,000 parts). Each refusal is one paragraph naming the path, before anything
is written or read without bound; nothing outside the folder is touched, no user's file changes."""
import json
import os
import shutil
import signal
import time
from pathlib import Path

import pytest

from cli_run import cli
import store_faults
import sweep
from test_engine_hostile import BASE, assert_one_paragraph

FIG_BASE = 'figures = "response"\n' + BASE
USER = b"the user's own bytes"


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished run with its figure (2 rows, one chunk), copied by each test that changes it."""
    d = tmp_path_factory.mktemp("finished")
    (d / "s.toml").write_text(FIG_BASE)
    sweep.run(d / "s.toml", out=d / "out", progress=False)
    return d


def copy_of(finished, tmp_path) -> tuple[Path, Path]:
    shutil.copytree(finished / "out", tmp_path / "out", symlinks=True)
    shutil.copy(finished / "s.toml", tmp_path / "s.toml")
    return tmp_path / "s.toml", tmp_path / "out"


@pytest.fixture
def no_hang():
    """A read that waits on a FIFO fails the test instead of blocking the suite."""
    def on_alarm(*_):
        raise TimeoutError("blocked on a special file")
    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(30)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


# ---- files the engine did not write (item 10) ----
def test_a_users_file_named_like_a_part_is_refused_by_name_never_deleted(finished, tmp_path, capsys):
    """A plain run and --force refuse, naming it, a file in metrics/ or traces/ named like a part that the
    engine did not write (no manifest entry, no part metadata of the engine); a FIFO there too. The user's
    bytes stay; nothing of the folder changes. A part of the engine's under another chunk's name is the
    engine's (its content says so): removed as a stray."""
    study, out = copy_of(finished, tmp_path)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    for rel in ("metrics/part-b009-c00000.parquet", "traces/part-b000-c00007.parquet"):
        (out / rel).parent.mkdir(exist_ok=True)
        (out / rel).write_bytes(USER)
        for extra in ([], ["--force"]):
            rc, _, err = cli(capsys, "run", study, "--out", out, "--no-progress", *extra)
            assert_one_paragraph(rc, err, f"holds {rel!r}, named like the engine's parts but not written by it",
                                 "never deletes or overwrites a file it did not write", "move it out")
        assert (out / rel).read_bytes() == USER
        (out / rel).unlink()
    os.mkfifo(out / "metrics" / "part-b001-c00000.parquet")
    rc, _, err = cli(capsys, "run", study, "--out", out, "--no-progress", "--force")
    assert_one_paragraph(rc, err, "'metrics/part-b001-c00000.parquet', named like the engine's parts")
    (out / "metrics" / "part-b001-c00000.parquet").unlink()
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    shutil.copy(out / "metrics" / "part-b000-c00000.parquet", out / "metrics" / "part-b000-c00042.parquet")
    rc, _, err = cli(capsys, "run", study, "--out", out, "--no-progress")
    assert rc == 0 and "repaired metrics/part-b000-c00042.parquet: belongs to no chunk of this plan, removed" in err
    assert not (out / "metrics" / "part-b000-c00042.parquet").exists()


def test_force_deletes_only_the_figures_it_drew_unchanged_and_nothing_outside(finished, tmp_path, capsys):
    """Names an edited manifest adds to its figures ('notes.md', '../figures/notes.md', '../../outside.txt',
    an absolute path) are never deleted, nor is a figure whose bytes differ from the sha256 recorded when it
    was drawn; the figure the engine drew, unchanged, is."""
    study, out = copy_of(finished, tmp_path)
    rc, _, err = cli(capsys, "run", study, "--out", out, "--no-progress")  # a resume keeps the figures' sha256
    assert rc == 0 and "is already complete" in err, err
    m = json.loads((out / "manifest.json").read_text())
    assert set(m["figure_files"]) == {"response.png"} and len(m["figure_files"]["response.png"]["sha256"]) == 64
    outside = tmp_path / "outside.txt"
    for f in (out / "figures" / "notes.md", outside, tmp_path / "figures" / "notes.md"):
        f.parent.mkdir(exist_ok=True)
        f.write_bytes(USER)
    m["figures"] += ["notes.md", "../figures/notes.md", "../../outside.txt", str(outside)]
    (out / "manifest.json").write_text(json.dumps(m))
    rc, _, err = cli(capsys, "run", study, "--out", out, "--no-progress", "--force")
    assert rc == 0, err
    assert "left 'figures/notes.md': the manifest records no sha256 of it" in err
    # the part, the figure, the report (the manifest stays until the new run's replaces it)
    assert "--force: deleted 3 files of the earlier run" in err and "its figures and report" in err, err
    for f in (out / "figures" / "notes.md", outside, tmp_path / "figures" / "notes.md"):
        assert f.read_bytes() == USER, f
    assert (out / "figures" / "response.png").stat().st_size > 5000
    m = json.loads((out / "manifest.json").read_text())
    m["figure_files"] = ["response.png"]  # forged: of the wrong type, it makes no file the engine's by sha256
    (out / "manifest.json").write_text(json.dumps(m))
    rc, _, err = cli(capsys, "run", study, "--out", out, "--no-progress", "--force", "--no-report")
    assert "left 'figures/response.png': the manifest records no sha256 of it" in err, err
    assert rc == 0, err  # drawn again over it: the file says it is a figure the engine drew (its PNG text)
    (out / "figures" / "response.png").write_bytes(USER)  # the drawn figure altered: not the engine's any more
    rc, _, err = cli(capsys, "run", study, "--out", out, "--no-progress", "--force", "--no-report")
    assert "left 'figures/response.png': its content is not what the engine drew" in err, err
    assert rc == 2 and f"cannot write {str(out / 'figures' / 'response.png')!r}: a file the engine did not write" \
        in err and "2 of 2 rows are saved" in err, err
    assert (out / "figures" / "response.png").read_bytes() == USER


def test_a_tune_never_writes_over_a_folder_without_its_manifest(tmp_path, capsys, write_study):
    """best.json and history.parquet in a folder without a manifest are not a tune's: refused, unchanged."""
    out = tmp_path / "o"
    out.mkdir()
    for name in ("best.json", "history.parquet"):
        (out / name).write_bytes(USER)
    study = write_study(BASE.split("[grid]")[0] + '[tune]\ntarget = { zeta = 0.3 }\n[tune.params]\n'
                        'zeta = { init = 0.2, low = 0.01, high = 2.0 }\n', "t")
    rc, _, err = cli(capsys, "tune", study, "--out", out, "--no-progress")
    assert_one_paragraph(rc, err, "holds no manifest.json of a tune", "nor over files it did not write")
    assert sorted(p.name for p in out.iterdir()) == ["best.json", "history.parquet"]
    assert all((out / n).read_bytes() == USER for n in ("best.json", "history.parquet"))


# ---- links planted before and during a run (item 12) ----
@pytest.mark.parametrize("folder", ["metrics", "traces"])
@pytest.mark.parametrize("swap", ["symlink", "directory"])
def test_an_engine_folder_swapped_mid_run_receives_no_part(tmp_path, capsys, monkeypatch, write_study, folder, swap):
    """After the first chunk, metrics/ (or traces/) is moved away and a link to the prober's folder (or the
    prober's folder itself) put in its place: the next part is refused naming the folder, the prober's files
    (named like the parts to come) keep their bytes, and the run says how many rows are saved."""
    study = write_study(BASE.replace("[0.1, 0.2]", "[0.1, 0.2, 0.3]") + "[output]\ntraces = true\n")
    out, prober = tmp_path / "o", tmp_path / "prober"
    prober.mkdir()
    planted = {f"part-b000-c0000{i}.parquet": USER for i in range(3)}
    for name, data in planted.items():
        (prober / name).write_bytes(data)

    def hook(point, name):
        if (point, name) == ("manifest", "b000-c00000"):
            (out / folder).rename(tmp_path / f"{folder}-moved")
            if swap == "symlink":
                (out / folder).symlink_to(prober)
            else:
                prober.rename(out / folder)
    store_faults.install(monkeypatch.setattr, hook)
    rc, _, err = cli(capsys, "run", study, "--out", out, "--chunk", "1", "--no-progress", "--no-report")
    store_faults.install(monkeypatch.setattr, None)
    where = out / folder
    assert rc == 2 and f"cannot write {str(where / 'part-b000-c00001.parquet')!r}" in err, err
    assert ("is a symbolic link, not the run's own folder" if swap == "symlink"
            else "is another directory than the one this run made or found there") in err, err
    assert "1 of 3 rows are saved" in err and "Traceback" not in err, err
    seen = prober if swap == "symlink" else where
    assert {p.name: p.read_bytes() for p in seen.iterdir()} == planted


def test_a_link_planted_at_a_figure_or_run_log_during_a_run_is_never_followed(tmp_path, capsys, monkeypatch,
                                                                             write_study):
    """A symbolic link at figures/response.png planted as figures/ appears, and at run.log planted once .lock is
    taken or once the first manifest is written: the write is refused naming the link, the target keeps its
    bytes. A hard link of the user's file planted at the figure is neither written through nor replaced (a
    file the engine did not write); a hard-linked run.log is refused."""
    import sweep.figstyle as figstyle
    from sweep.store.folder import Store

    study = write_study(FIG_BASE)
    precious = tmp_path / "precious.txt"
    precious.write_bytes(USER)
    real_fig_dir = figstyle.fig_dir

    def plant_figure(kind):
        def fig_dir(out_dir):
            d = real_fig_dir(out_dir)
            (d / "response.png").unlink(missing_ok=True)
            os.symlink(precious, d / "response.png") if kind == "symlink" else os.link(precious, d / "response.png")
            return d
        monkeypatch.setattr(figstyle, "fig_dir", fig_dir)

    plant_figure("symlink")
    rc, _, err = cli(capsys, "run", study, "--out", tmp_path / "a", "--no-progress", "--no-report")
    assert rc == 2 and "cannot write" in err and "figures/response.png" in err and "a symbolic link is there" in err
    assert "2 of 2 rows are saved" in err, err
    plant_figure("hard link")  # a second name of the user's file: neither written through nor replaced
    rc, _, err = cli(capsys, "run", study, "--out", tmp_path / "b", "--no-progress", "--no-report")
    assert rc == 2 and "figures/response.png': a file the engine did not write is there" in err, err
    assert precious.read_bytes() == USER and precious.stat().st_nlink == 2
    (tmp_path / "b" / "figures" / "response.png").unlink()
    monkeypatch.setattr(figstyle, "fig_dir", real_fig_dir)

    for step in ("lock", "begin"):  # planted once .lock is taken / once the first manifest is written
        real = getattr(Store, step)
        for kind in ("symlink", "hard link"):
            def planting(self, *a, kind=kind, real=real):
                real(self, *a)
                (self.out / "run.log").symlink_to(precious) if kind == "symlink" else os.link(precious,
                                                                                              self.out / "run.log")
            monkeypatch.setattr(Store, step, planting)
            out = tmp_path / f"log-{step}-{kind[0]}"
            rc, _, err = cli(capsys, "run", study, "--out", out, "--no-progress", "--no-report")
            must = ("'run.log' is a hard link (" if kind != "symlink" else "'run.log' ->") if step == "lock" \
                else f"cannot write {str(out / 'run.log')!r}: " + ("it is a symbolic link" if kind == "symlink"
                                                                    else "it is a hard link (")
            assert_one_paragraph(rc, err, must)
            assert precious.read_bytes() == USER
        monkeypatch.setattr(Store, step, real)
    rc, _, err = cli(capsys, "run", study, "--out", tmp_path / "log-begin-h", "--no-progress", "--no-report")
    assert_one_paragraph(rc, err, "'run.log' is a hard link (3 names)")  # the precious file and two planted
    assert precious.read_bytes() == USER


# ---- special files and huge values (item 14) ----
@pytest.mark.parametrize("where", ["manifest.json", "metrics/part-b000-c00000.parquet"])
@pytest.mark.parametrize("special", ["fifo", "/dev/zero"])
def test_a_fifo_or_dev_zero_as_manifest_or_part_fails_fast(finished, tmp_path, capsys, no_hang, where, special):
    """show, report and export neither wait on a FIFO nor read /dev/zero: a manifest that is one is a
    one-paragraph error, a part that is one is a damaged chunk named with what it is; a run refuses the folder."""
    study, out = copy_of(finished, tmp_path)
    (out / where).unlink()
    os.mkfifo(out / where) if special == "fifo" else (out / where).symlink_to(special)
    what = "a FIFO" if special == "fifo" else "a symbolic link"
    t0 = time.monotonic()
    for args in (("show", out), ("report", out), ("export", out, "--csv", tmp_path / "x.csv")):
        rc, shown, err = cli(capsys, *args)
        if where == "manifest.json":
            assert_one_paragraph(rc, err, "is not a manifest this engine can read", f"it is {what}")
        else:
            assert rc == 0 and "Traceback" not in err, err
            said = {"show": f"b000-c00000 (metrics part refused: it is {what})", "report": "report.html",
                    "export": "0 rows of metrics (14 columns) written"}[args[0]]
            assert said in shown + err, (shown, err)
    rc, _, err = cli(capsys, "run", study, "--out", out, "--no-progress")
    assert rc == 2 and "Traceback" not in err and where.split("/")[-1] in err, err
    assert time.monotonic() - t0 < 20


def test_huge_values_are_refused_before_anything_is_written(tmp_path, capsys, write_study):
    """--chunk beyond its range (an OverflowError and a 7 TiB allocation before) and a dotted key of 80,000
    parts (a 160 KB study, ~24 GB in a TOML parser), in the file and in an override's inline table: one
    paragraph with the field, its value and the range, within a second, no folder made."""
    study = write_study(BASE)
    for chunk in ("100000000000000000000", "999999999999", "0"):
        for cmd in ("run", "plan"):
            rc, _, err = cli(capsys, cmd, study, "--out", tmp_path / "o", "--chunk", chunk, *(
                ["--no-progress"] if cmd == "run" else []))
            assert_one_paragraph(rc, err, f"chunk = {chunk} must be an integer in [1, 1048576]")
    key = ".".join(["a"] * 80_000)
    deep = write_study('model = "oscillator"\n[fixed]\nduration_s = 1.0\n' + f"{key} = 1\n", "deep")
    ok = write_study('model = "oscillator"\ndescription = "' + ".".join(["x"] * 1000) + '" # a.b.c.d.e.f.g.h.i.j.k.l.m.n.o.p.q\n'
                     '[fixed]\nduration_s = 1.0\nn_steps = 20\n', "ok")
    for args, must in (((deep,), "a dotted key of 80,000 parts"),
                       ((study, "fixed.tag={" + key + " = 1}"), "a dotted key of 80,000 parts")):
        t0 = time.monotonic()
        rc, _, err = cli(capsys, "run", *args, "--out", tmp_path / "o", "--no-progress")
        assert time.monotonic() - t0 < 1.0
        assert_one_paragraph(rc, err, must, "a key has at most 16 parts")
        assert len(err) < 600
    assert not (tmp_path / "o").exists()
    rc, _, err = cli(capsys, "plan", ok, "--out", tmp_path / "o")  # dots in strings and comments are no key
    assert rc == 0, err
